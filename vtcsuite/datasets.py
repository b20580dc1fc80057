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

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from vtcsuite.errors import DatasetError
from vtcsuite.fileio import read_exr_file, sha256_file, write_exr_file, write_json_atomic
from vtcsuite.scenes.sequence import parse_sequence_spec
from vtcsuite.scenes.spec import parse_spec

__all__ = ["Dataset", "DatasetError", "FORMAT", "FRAME_ATTRIBUTES", "MANIFEST", "SEQUENCE_FORMAT", "commit_frame",
           "frame_is_complete", "frame_relpath", "open_dataset", "open_sequence", "prepare_output", "read_exr",
           "read_manifest", "sequence_frame_relpath", "verify_sequence", "write_exr"]

MANIFEST = "manifest.json"
FORMAT = "vtcsuite-dataset/1"

#: Header attributes every frame carries (more may be present).
FRAME_ATTRIBUTES = (
    "range_mm", "range_rate_mm_s", "range_accel_mm_s2", "time_s", "focus_distance_mm", "aperture_radius_mm",
    "focal_length_px", "blur_radius_px", "texture", "spp", "sampler", "seed", "renderer", "frame_index",
    "spec_digest",
)


def write_exr(path, Y: np.ndarray, attributes: dict, *, extra_channels: dict | None = None):
    """Write a float32 ``Y`` channel (and ``extra_channels``) and header ``attributes`` atomically."""
    Y = np.asarray(Y)
    if Y.ndim != 2:
        raise ValueError(f"Y must be 2-D, got shape {Y.shape}")
    return write_exr_file(path, {"Y": Y, **(extra_channels or {})}, attributes)


def read_exr(path, *, channels: tuple = ("Y",)):
    """``(Y, attributes)`` of a dataset EXR; raises :class:`DatasetError` if unreadable.

    With ``channels`` naming several, the first element is a dict name -> array instead.
    """
    want = tuple(channels)
    try:
        arrays, attrs = read_exr_file(path, want)
    except ValueError as exc:
        raise DatasetError(str(exc)) from None
    return (arrays["Y"] if want == ("Y",) else arrays), attrs


def prepare_output(out, spec, new_manifest, *, overwrite: bool = False) -> dict:
    """The manifest of the dataset folder ``out`` for ``spec`` (resumed, or created by ``new_manifest()``).

    Refuses (``DatasetError``) a path that is a file, a folder holding a dataset of a different spec
    (unless ``overwrite``, which deletes its frames and manifest), and a non-empty folder holding no
    dataset. Shared by the defocus and the sequence jobs.
    """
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


# -- sequence datasets (kind = "sequence") -------------------------------------------------------
SEQUENCE_FORMAT = "vtcsuite-sequence/1"


def sequence_frame_relpath(index: int) -> str:
    return f"frames/{index:04d}.exr"


def open_sequence(root):
    """``(spec, frames, manifest)``: the sequence spec, per frame ``(path, attributes)`` in frame
    order, and the manifest."""
    m = read_manifest(root)
    if m is None or m.get("kind") != "sequence":
        raise DatasetError(f"{root}: not a sequence dataset")
    spec = parse_sequence_spec(m["spec"], source=str(Path(root) / MANIFEST))
    frames = [(Path(root) / e["path"], e["attributes"])
              for e in sorted(m["frames"], key=lambda e: e["attributes"]["frame_index"])]
    return spec, frames, m


def verify_sequence(root):
    """``(missing, corrupt)`` frame paths of a sequence dataset (checksums against the manifest)."""
    spec, _, m = open_sequence(root)
    entries = {e["attributes"]["frame_index"]: e for e in m["frames"]}
    missing, corrupt = [], []
    for k in range(spec.data["motion"]["frames"]):
        rel = sequence_frame_relpath(k)
        if k not in entries or not (Path(root) / rel).is_file():
            missing.append(rel)
        elif not frame_is_complete(root, entries[k], rel):
            corrupt.append(rel)
    return missing, corrupt
