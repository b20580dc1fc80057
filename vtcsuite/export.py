"""``vtcsuite export``: a dataset as a plain folder (16-bit PNG or NumPy ``.npz``, plus CSV and JSON).

For users without an EXR stack. The folder holds, for a dataset of any kind:

- ``png``: one 16-bit greyscale PNG per frame and channel, ``<frame path>.<channel>.png`` (the
  frame's path in the dataset with ``.exr`` replaced, e.g. ``frames/pebbles/012_R0300.00mm.Y.png``),
  each decoded by the affine map ``value = offset + scale * png_value`` stated per channel in
  ``export.json`` (see :func:`png_scaling`); the quantisation step is ``scale``, so a decoded value
  is within ``scale / 2`` of the EXR's.
- ``npz``: one ``<frame path>.npz`` per frame holding every exported channel as an exact float32
  array (``np.load(f)["depth.Z"]``).
- ``frames.csv``: one row per frame: the source EXR, the exported files, and every manifest
  attribute of the frame (ground truth and settings; numbers written exactly, ``repr``).
- ``export.json``: format, the scaling of every channel with its unit and quantisation step, the
  source dataset's path, kind and manifest ``content_digest``, and the vtcsuite version.

Every check runs before anything is written: the format, the output folder (creatable, empty
unless ``overwrite``, neither inside the dataset nor holding it), the dataset (it must verify,
see :func:`vtcsuite.reader.open_frames`), the channels, and for PNG that every value is finite.
Every file is written atomically; ``export.json`` is written last, so a folder holding it is a
complete export.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

import vtcsuite
from vtcsuite.errors import DatasetError
from vtcsuite.fileio import write_bytes_atomic, write_json_atomic, write_text_atomic
from vtcsuite.outputs import output_folder, preflight
from vtcsuite.reader import open_frames

__all__ = ["EXPORT_FORMAT", "EXPORT_FORMATS", "PNG_MAX", "RADIANCE_CHANNELS", "SIGNED_CHANNELS", "channel_unit",
           "check_export_output", "decode_png_value", "encode_png_values", "export_dataset", "png_scaling"]

#: The value of ``format`` in ``export.json``.
EXPORT_FORMAT = "vtcsuite-export/1"
EXPORT_FORMATS = ("png", "npz")
#: The largest 16-bit PNG value.
PNG_MAX = 65535
#: Channels holding radiance (relative to the spec's ``target.radiance``): they share one scale.
RADIANCE_CHANNELS = ("Y", "Y_a", "Y_b", "R", "G", "B", "aif.Y", "aif.R", "aif.G", "aif.B")
#: Channels holding a signed quantity: their PNG code 32768 is exactly zero.
SIGNED_CHANNELS = ("coc_px",)


def channel_unit(name: str) -> str:
    """The unit of a channel, from its name (the suite's naming rule: ``_px``, ``_s``, ``_mm``)."""
    if name in RADIANCE_CHANNELS:
        return "relative radiance (1 = the spec's target.radiance on a white texel)"
    if name.startswith("depth.") or name.endswith("_mm"):
        return "mm"
    for suffix, unit in (("_px", "px"), ("_s", "s"), ("_deg", "deg")):
        if name.endswith(suffix):
            return unit
    return "as in the dataset"


def png_scaling(name: str, lo: float, hi: float, *, radiance_lo: float | None = None,
                radiance_hi: float | None = None) -> dict:
    """The affine PNG scaling of channel ``name`` whose values span ``[lo, hi]`` over the export.

    ``value = offset + scale * png_value``, ``png_value`` an integer in ``[0, 65535]``:

    - radiance channels (:data:`RADIANCE_CHANNELS`) share one scale over all of them
      (``radiance_lo``, ``radiance_hi``): ``offset = 0`` (so ratios of values survive; the
      offset is the minimum instead if a value is negative), ``scale = max / 65535``;
    - signed channels (:data:`SIGNED_CHANNELS`, e.g. the signed CoC radius in px):
      ``scale = max|value| / 32767``, ``offset = -32768 scale``: code 32768 is exactly 0 (in focus);
    - any other channel (depth in mm, ...): ``offset = lo``, ``scale = (hi - lo) / 65535``.

    A channel of one value gets ``scale = 1 / 65535`` (every code 0 decodes to it exactly).
    Returns a dict with ``kind``, ``offset``, ``scale``, ``quantisation_step`` (= ``scale``, in the
    channel's unit), ``max_abs_error`` (``scale / 2``), ``min`` and ``max``.
    """
    if name in RADIANCE_CHANNELS:
        kind = "radiance"
        rlo = lo if radiance_lo is None else radiance_lo
        rhi = hi if radiance_hi is None else radiance_hi
        offset = 0.0 if rlo >= 0 else float(rlo)
        span = float(rhi) - offset
    elif name in SIGNED_CHANNELS:
        kind = "signed"
        m = max(abs(float(lo)), abs(float(hi)))
        scale = m / 32767 if m > 0 else 1.0 / PNG_MAX
        return {"kind": kind, "offset": -32768 * scale, "scale": scale, "quantisation_step": scale,
                "max_abs_error": scale / 2, "min": float(lo), "max": float(hi), "zero_code": 32768}
    else:
        kind = "offset"
        offset = float(lo)
        span = float(hi) - offset
    scale = span / PNG_MAX if span > 0 else 1.0 / PNG_MAX
    return {"kind": kind, "offset": offset, "scale": scale, "quantisation_step": scale, "max_abs_error": scale / 2,
            "min": float(lo), "max": float(hi)}


def encode_png_values(a: np.ndarray, scaling: dict) -> np.ndarray:
    """uint16 codes of float values ``a`` under ``scaling`` (:func:`png_scaling`): nearest code, clipped."""
    q = np.rint((np.asarray(a, dtype=np.float64) - scaling["offset"]) / scaling["scale"])
    return np.clip(q, 0, PNG_MAX).astype(np.uint16)


def decode_png_value(codes: np.ndarray, scaling: dict) -> np.ndarray:
    """float64 values of PNG codes: ``offset + scale * png_value`` (what a user of the export computes)."""
    return scaling["offset"] + scaling["scale"] * np.asarray(codes, dtype=np.float64)


def _png_bytes(codes: np.ndarray) -> bytes:
    from PIL import Image  # lazily, as matplotlib elsewhere: only the PNG export needs it

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(codes, dtype=np.uint16)).save(buf, format="PNG")  # mode "I;16"
    return buf.getvalue()


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()})
    return buf.getvalue()


def check_export_output(dataset, out, *, overwrite: bool = False) -> None:
    """Every check of the export folder ``out`` that needs no write; raises ``UsageError``.

    ``out`` must be creatable (:func:`~vtcsuite.fileio.output_folder_problem`), neither the dataset
    folder, nor inside it, nor holding it, and hold no file the suite did not write unless
    ``overwrite`` (those are kept: :func:`vtcsuite.outputs.preflight`).
    """
    preflight(out, overwrite=overwrite, inputs=(("dir", dataset),))


def _csv_value(v) -> str:
    if isinstance(v, float):
        return repr(v)  # exact: float(repr(v)) == v; nan and inf as 'nan', 'inf'
    return str(v)


def _frames_csv(rows: list, columns: list) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_csv_value(row.get(c, "")) for c in columns])
    return buf.getvalue()


def export_dataset(dataset, out, *, fmt: str = "png", channels=None, overwrite: bool = False,
                   trust_damaged: bool = False, progress=None) -> dict:
    """Export the dataset folder ``dataset`` into ``out`` as 16-bit PNG or npz, plus CSV and JSON.

    Parameters
    ----------
    dataset : str or pathlib.Path
        A dataset folder of any kind; it must verify (unless ``trust_damaged``).
    out : str or pathlib.Path
        The export folder (created; must be empty unless ``overwrite``).
    fmt : {"png", "npz"}
        16-bit greyscale PNG with a stated affine scaling per channel, or exact float32 npz.
    channels : sequence of str, optional
        The channels to export (default: every channel all frames hold).
    overwrite : bool
        Write into a non-empty folder, replacing the files an export writes and keeping any other.
    trust_damaged : bool
        Export a dataset that does not verify (forensic use).
    progress : callable, optional
        Called with ``(done, total)`` after each frame.

    Returns
    -------
    dict
        The contents of ``export.json`` plus ``out`` (the folder) and ``files`` (how many were written).

    Raises
    ------
    vtcsuite.errors.DatasetError or ValueError
        Bad format, output folder, dataset, channel or (PNG) a non-finite value: nothing is written.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"--format {fmt!r}: unknown export format; choose one of {', '.join(EXPORT_FORMATS)}")
    dataset, out = Path(dataset), Path(out)
    check_export_output(dataset, out, overwrite=overwrite)
    reader = open_frames(dataset, trust_damaged=trust_damaged, command="export")
    return _export(dataset, out, reader, fmt, channels, progress, overwrite)


def _export(dataset: Path, out: Path, reader, fmt, channels, progress, overwrite: bool) -> dict:
    if len(reader) == 0:
        raise DatasetError(f"{dataset}: the manifest lists no frames; nothing to export")
    try:
        reader = reader.select(channels=list(channels)) if channels is not None else reader
    except ValueError as exc:
        raise ValueError(f"--channels: {exc}") from None
    names = reader.channels
    if not names:
        raise DatasetError(f"{dataset}: the frames hold no channel in common; nothing to export")

    scalings = None
    if fmt == "png":  # first pass: each channel's span over the whole export, every value finite
        lo = {c: math.inf for c in names}
        hi = {c: -math.inf for c in names}
        for s in reader:
            for c, a in s.channels.items():
                bad = int(np.count_nonzero(~np.isfinite(a)))
                if bad:
                    raise ValueError(f"{s.path}: channel {c!r} holds {bad} non-finite values, which a PNG cannot "
                                     "encode; export with --format npz, or leave the channel out with --channels")
                lo[c], hi[c] = min(lo[c], float(a.min())), max(hi[c], float(a.max()))
        rad = [c for c in names if c in RADIANCE_CHANNELS]
        rlo = min((lo[c] for c in rad), default=None)
        rhi = max((hi[c] for c in rad), default=None)
        scalings = {c: {**png_scaling(c, lo[c], hi[c], radiance_lo=rlo, radiance_hi=rhi), "unit": channel_unit(c)}
                    for c in names}

    with output_folder(out, overwrite=overwrite, inputs=(("dir", dataset),)) as folder:  # every check done
        if overwrite:
            folder.remove_owned()  # an earlier export's files (the suite's only): none of it outlives this one
        return _write_export(dataset, out, reader, fmt, names, scalings, progress)


def _write_export(dataset, out, reader, fmt, names, scalings, progress) -> dict:
    rows, n_files, total = [], 0, len(reader)
    for i, s in enumerate(reader):
        rel = str(s.path.relative_to(reader.root))
        row = {"source": rel}
        if fmt == "png":
            for c in names:
                name = f"{rel.removesuffix('.exr')}.{c}.png"
                write_bytes_atomic(out / name, _png_bytes(encode_png_values(s.channels[c], scalings[c])))
                row[f"file_{c}"] = name
                n_files += 1
        else:
            name = f"{rel.removesuffix('.exr')}.npz"
            write_bytes_atomic(out / name, _npz_bytes(s.channels))
            row["file"] = name
            n_files += 1
        row.update(s.truth)
        rows.append(row)
        if progress is not None:
            progress(i + 1, total)
    file_cols = [f"file_{c}" for c in names] if fmt == "png" else ["file"]
    attrs = list(reader.attribute_names)
    write_text_atomic(out / "frames.csv", _frames_csv(rows, ["source", *file_cols, *attrs]))
    doc = {
        "format": EXPORT_FORMAT,
        "vtcsuite_version": vtcsuite.__version__,
        "export_format": fmt,
        "source": {"path": str(dataset.resolve()), "kind": reader.kind,
                   "content_digest": reader.content_digest, "spec_digest": reader.manifest.get("spec_digest"),
                   "verified": bool(reader.verify_result is not None and reader.verify_result.clean)},
        "n_frames": total,
        "channel_names": list(names),  # in the reader's order (the JSON object's keys are sorted)
        "frames_csv": "frames.csv",
        "csv_columns": {"source": "the frame's EXR, relative to the dataset folder",
                        **({f"file_{c}": f"the PNG of channel {c}" for c in names} if fmt == "png"
                           else {"file": "the frame's .npz (one float32 array per channel)"})},
        "csv_attribute_columns": attrs,
        "channels": ({c: {**scalings[c], "encoding": "16-bit greyscale PNG (Pillow mode I;16)",
                          "decode": "value = offset + scale * png_value"} for c in names} if fmt == "png"
                     else {c: {"unit": channel_unit(c), "encoding": "float32 array in the frame's .npz (exact)"}
                           for c in names}),
    }
    write_json_atomic(out / "export.json", doc)
    return {**doc, "out": str(out), "files": n_files + 2}
