"""Datasets: one EXR per frame plus a JSON manifest, written atomically and resumably.

Layout of a dataset folder::

    DIR/manifest.json            spec (full, defaults filled), spec digest, frame list
    DIR/frames/<texture>/<index:03d>_R<range>mm.exr

Each EXR holds a float32 luminance channel ``Y`` and header attributes for every ground-truth
value and setting (:data:`FRAME_ATTRIBUTES`). The manifest lists every completed frame with its
attributes and the SHA-256 of its file. Writes are atomic: a frame goes to a temporary file in
the same folder, is fsynced and renamed; the manifest likewise. A frame counts as complete when
its file exists and its checksum matches the manifest entry, so a crash at any point leaves
either a complete frame or none (an orphan file without a manifest entry is re-rendered).

The reader API, :func:`open_dataset`, gives frames as numpy arrays with their metadata.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

__all__ = ["Dataset", "DatasetError", "FRAME_ATTRIBUTES", "commit_frame", "frame_is_complete", "frame_relpath",
           "open_dataset", "prepare_output", "read_exr", "sha256_file", "write_exr", "write_json_atomic"]

MANIFEST = "manifest.json"
FORMAT = "vtcsuite-dataset/1"

#: Header attributes every frame carries (more may be present).
FRAME_ATTRIBUTES = (
    "range_mm", "range_rate_mm_s", "range_accel_mm_s2", "time_s", "focus_distance_mm", "aperture_radius_mm",
    "focal_length_px", "blur_radius_px", "texture", "spp", "sampler", "seed", "renderer", "frame_index",
    "spec_digest",
)


class DatasetError(ValueError):
    """A dataset is missing, corrupt, or does not belong to the requested spec."""


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_UMASK = os.umask(0)
os.umask(_UMASK)


def _atomic_target(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp creates 0600; datasets are ordinary files
    os.close(fd)
    return Path(tmp)


def _commit(tmp: Path, path: Path):
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - some file systems refuse directory fsync
        pass


def write_json_atomic(path, obj):
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")
        _commit(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_exr(path, Y: np.ndarray, attributes: dict, *, extra_channels: dict | None = None):
    """Write a float32 ``Y`` channel (and ``extra_channels``) and header ``attributes`` atomically."""
    import OpenEXR

    path = Path(path)
    Y = np.ascontiguousarray(Y, dtype=np.float32)
    if Y.ndim != 2:
        raise ValueError(f"Y must be 2-D, got shape {Y.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in attributes.items():
        header[k] = float(v) if isinstance(v, (float, np.floating)) else (int(v) if isinstance(v, (bool, np.integer)) else v)
    channels = {"Y": Y}
    for name, arr in (extra_channels or {}).items():
        channels[name] = np.ascontiguousarray(arr, dtype=np.float32)
    tmp = _atomic_target(path)
    try:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))
        _commit(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_exr(path, *, channels: tuple = ("Y",)):
    """``(Y, attributes)`` of a dataset EXR; raises :class:`DatasetError` if unreadable.

    With ``channels`` naming several, the first element is a dict name -> array instead.
    """
    import OpenEXR

    want = tuple(channels)

    path = Path(path)
    try:
        with OpenEXR.File(str(path)) as f:
            header = dict(f.header())  # copy inside the block: the binding empties it on exit
            chans = f.channels()
            missing = [c for c in want if c not in chans]
            if missing:
                raise DatasetError(f"{path}: no {missing[0]!r} channel (has {sorted(chans)})")
            arrays = {c: np.array(chans[c].pixels, dtype=np.float32) for c in want}
    except DatasetError:
        raise
    except Exception as exc:  # the binding raises several types for damaged files
        raise DatasetError(f"{path}: not a readable EXR ({type(exc).__name__}: {exc})") from None
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in header.items()}
    return (arrays["Y"] if want == ("Y",) else arrays), attrs


def prepare_output(out, spec, new_manifest, *, overwrite: bool = False) -> dict:
    """The manifest of the dataset folder ``out`` for ``spec`` (resumed, or created by ``new_manifest()``).

    Refuses (``DatasetError``) a path that is a file, a folder holding a dataset of a different spec
    (unless ``overwrite``, which deletes its frames and manifest), and a non-empty folder holding no
    dataset. Shared by the defocus and the sequence jobs.
    """
    import shutil

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {str(out)!r} exists and is not a folder")
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is not None and manifest.get("spec_digest") != spec.digest:
        if not overwrite:
            raise DatasetError(
                f"{out} holds a dataset made from a different spec ({manifest.get('spec_source')}, digest "
                f"{str(manifest.get('spec_digest'))[:12]}; requested {spec.digest[:12]}). Use another --out, or "
                "--overwrite to replace it")
        shutil.rmtree(out / "frames", ignore_errors=True)
        (out / MANIFEST).unlink()
        manifest = None
    if manifest is None:
        if out.is_dir() and any(p.name != ".DS_Store" for p in out.iterdir()) and not overwrite:
            raise DatasetError(f"{out} is not empty and holds no dataset; refusing to write into it "
                               "(use an empty or new folder, or --overwrite)")
        manifest = new_manifest()
        write_json_atomic(out / MANIFEST, manifest)
    return manifest


def frame_is_complete(out, entry, rel) -> bool:
    """Whether the frame at ``out/rel`` is on disk and matches its manifest ``entry`` (checksum)."""
    path = Path(out) / rel
    return entry is not None and entry["path"] == rel and path.is_file() and sha256_file(path) == entry["sha256"]


def commit_frame(out, rel, Y, attrs, extra_channels, entries, key, manifest, order):
    """Write one frame atomically, then the manifest listing ``entries`` in ``order`` (keys)."""
    out = Path(out)
    write_exr(out / rel, Y, attrs, extra_channels=extra_channels)
    entries[key] = {"path": rel, "sha256": sha256_file(out / rel), "attributes": attrs}
    manifest["frames"] = [entries[k] for k in order if k in entries]
    write_json_atomic(out / MANIFEST, manifest)


def frame_relpath(texture: str, index: int, R_mm: float) -> str:
    safe = "".join(c if (c.isalnum() or c in "-_") else "_" for c in Path(texture).stem)
    return f"frames/{safe}/{index:03d}_R{R_mm:07.2f}mm.exr"


@dataclass
class Frame:
    texture: str
    index: int
    path: Path
    attributes: dict

    def load(self, channels: tuple = ("Y",)):
        """The frame's ``Y`` array, or a dict of the named channels."""
        return read_exr(self.path, channels=channels)[0]

    @property
    def has_halves(self) -> bool:
        return bool(self.attributes.get("split_halves", 0))


class Dataset:
    """A dataset folder opened for reading (see :func:`open_dataset`)."""

    def __init__(self, root, manifest: dict):
        self.root = Path(root)
        self.manifest = manifest

    @property
    def spec_data(self) -> dict:
        return self.manifest["spec"]

    @property
    def spec(self):
        from vtcsuite.scenes.spec import parse_spec

        return parse_spec(self.manifest["spec"], source=str(self.root / MANIFEST))

    @property
    def textures(self) -> list:
        return list(self.manifest["spec"]["target"]["textures"])

    def frames(self, texture: str | None = None) -> list:
        out = []
        for entry in self.manifest["frames"]:
            if texture is None or entry["attributes"]["texture"] == texture:
                out.append(Frame(entry["attributes"]["texture"], entry["attributes"]["frame_index"],
                                 self.root / entry["path"], entry["attributes"]))
        return sorted(out, key=lambda f: (self.textures.index(f.texture) if f.texture in self.textures else 0, f.index))

    def series(self, texture: str):
        """``(images, attributes)``: stacked float32 frames ``(n, H, W)`` and their attribute dicts."""
        frames = self.frames(texture)
        if not frames:
            raise DatasetError(f"{self.root}: no frames for texture {texture!r} (have {self.textures})")
        return np.stack([f.load() for f in frames]), [f.attributes for f in frames]

    def __iter__(self) -> Iterator[Frame]:
        return iter(self.frames())

    def verify(self):
        """``(missing, corrupt)`` lists of frame paths relative to the root.

        Missing: expected by the spec but absent from the manifest or from disk. Corrupt: present
        but its checksum does not match the manifest (a matching file is byte for byte the EXR that
        was written, so it is not read again).
        """
        from vtcsuite.scenes.spec import parse_spec

        spec = parse_spec(self.manifest["spec"], source=str(self.root / MANIFEST))
        listed = {(e["attributes"]["texture"], int(e["attributes"]["frame_index"])): e for e in self.manifest["frames"]}
        missing, corrupt = [], []
        dist = spec.distances_mm
        for tex, i in spec.frame_ids():
            rel = frame_relpath(tex, i, dist[i])
            e = listed.get((tex, i))
            p = self.root / rel
            if e is None or not p.is_file():
                missing.append(rel)
                continue
            if sha256_file(p) != e["sha256"]:  # same bytes as written (and read back) by write_exr
                corrupt.append(rel)
        return missing, corrupt


def read_manifest(root) -> dict | None:
    p = Path(root) / MANIFEST
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: unreadable manifest ({exc})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise DatasetError(f"{p}: not a vtcsuite dataset manifest (format {m.get('format') if isinstance(m, dict) else None!r})")
    return m


def open_dataset(root) -> Dataset:
    """Open a dataset folder for reading; raises :class:`DatasetError` if it holds none."""
    m = read_manifest(root)
    if m is None:
        raise DatasetError(f"{root}: no {MANIFEST} (not a dataset folder)")
    return Dataset(root, m)
