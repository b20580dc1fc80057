"""Training sets of scene datasets: a loader (:class:`TrainingSet`) and WebDataset tar shards.

Depth-from-defocus networks train on focal stacks with exact depth. A scene dataset (``kind =
"scene"``, ``docs/datasets.md``) holds, per camera position (``frame_index``) and focus slice
(``slice_index``), the image, its depth, its signed CoC and the all-in-focus image; a training
*sample* is one scene at one camera position: the whole focal stack with its ground truth.

:class:`TrainingSet` is a plain Python sequence of such samples over one scene dataset, a list of
them, or a folder of them (``vtcsuite generate``'s output, a study's, any folder: see
:func:`find_scene_datasets`). It is a map-style PyTorch ``Dataset`` by duck typing (``len``,
integer ``getitem``, picklable for ``DataLoader`` workers, an optional ``transform``) without
importing torch, and reads through :func:`vtcsuite.reader.open_frames` (verified by default).

:func:`export_shards` (``vtcsuite export DIR --format shards``) writes a set into WebDataset-style
tar shards: per sample one ``.npy`` per array and one ``.json``, ``--shard-size`` samples or bytes
per shard, and an index (``shards.json``) listing the shards, their sample counts, sizes and
SHA-256 and the dtype, shape, unit and scaling of every array (:data:`SAMPLE_ARRAYS`).

Why tar shards written with ``webdataset`` (and not a chunked ``zarr`` store): a tar of ``.npy``
files is readable by the standard library's ``tarfile`` and ``numpy.load`` alone (the tests read
the shards that way), streams sequentially (large sequential reads, what training from object
stores and network file systems needs), and is the layout the DfD generators and loaders already
use (Kubric, BlenderProc, ``webdataset.WebDataset(...).decode()``); scenes of different sizes or
stack depths sit in one shard without padding. ``webdataset`` (maintained by NVIDIA's AI
infrastructure group, on PyPI since 2020, 1.0 in 2025) adds only ``braceexpand`` to the suite's
dependencies and supplies the naming convention (``KEY.EXT`` members grouped by key) and the
encoders; ``zarr`` 3 needs Python >= 3.12 (the suite supports 3.11) and brings its codec stack. The
loader needs neither: only the export imports ``webdataset``.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import math
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import vtcsuite
from vtcsuite.errors import DatasetError, UsageError
from vtcsuite.fileio import atomic_path, commit_atomic, dumps_strict, sha256_file, write_json_atomic
from vtcsuite.outputs import foreign_files, output_folder, preflight
from vtcsuite.datasets import location_free
from vtcsuite.reader import open_frames
from vtcsuite.scenes.textures import is_file_texture

__all__ = ["GENERATE_INDEX", "SAMPLE_ARRAYS", "SAMPLE_SCALARS", "SHARD_FORMAT", "SHARD_INDEX", "TrainingSet",
           "export_shards", "find_scene_datasets", "parse_shard_size", "shard_tar_size"]

#: The index file of ``vtcsuite generate``'s output folder (its ``scenes`` list gives the order).
GENERATE_INDEX = "generate.json"
#: The index file of a shard export.
SHARD_INDEX = "shards.json"
#: The value of ``format`` in :data:`SHARD_INDEX`.
SHARD_FORMAT = "vtcsuite-shards/1"
#: How deep below a folder :func:`find_scene_datasets` looks for datasets (DIR/a/manifest.json is depth 1).
MAX_DEPTH = 2
#: The default ``--shard-size``: samples per shard.
DEFAULT_SHARD_SAMPLES = 256

_RADIANCE = ("linear radiance relative to the spec's target.radiance (1 = a white texel under it): raw float32 "
             "as rendered, no tone map, gamma, clipping or normalisation")
#: Every array of a sample: name -> dtype, shape, unit and scaling, source channel (S slices, H x W pixels).
SAMPLE_ARRAYS = {
    "stack": {"dtype": "float32", "shape": "(S, H, W); colour: (S, H, W, 3) in R, G, B order",
              "unit": _RADIANCE,
              "source": "EXR channel Y of each slice (the Rec. 709 luminance of the rendered RGB for a colour scene); "
                        "colour: R, G, B"},
    "focus_distances_mm": {"dtype": "float64", "shape": "(S,)", "unit": "mm",
                           "source": "focus_distance_mm of each slice (camera.focus_distances_mm), slice order"},
    "depth_mm": {"dtype": "float32", "shape": "(H, W)", "unit": "mm",
                 "source": "EXR channel depth.Z: z depth along the optical axis of the first surface through each "
                           "pixel centre (exact, closed form), the same for every slice"},
    "coc_px": {"dtype": "float32", "shape": "(S, H, W)", "unit": "px",
               "source": "EXR channel coc_px of each slice: signed blur-circle radius a f_px (1/R0 - 1/Z), > 0 "
                         "behind the focal plane"},
    "aif": {"dtype": "float32", "shape": "(H, W); colour: (H, W, 3)", "unit": _RADIANCE,
            "source": "EXR channel aif.Y (colour: aif.R, aif.G, aif.B) of slice 0: the scene through a pinhole, "
                      "noise-free and the same in every slice (aif_source = reference, aif_method in the slices' "
                      "truth; an older dataset's Mitsuba pinhole, aif_source = mitsuba, differs by its noise)"},
    "resolution_px": {"dtype": "int64", "shape": "(2,)", "unit": "px", "source": "(width_px, height_px)"},
}
#: Every scalar of a sample: name -> unit and meaning.
SAMPLE_SCALARS = {
    "scene_id": ("-", "the scene dataset's folder relative to the set's folder (its name for one dataset)"),
    "scene_index": ("-", "the scene's position in the set"),
    "frame_index": ("-", "the camera position along the scene's path (motion.frames)"),
    "f_px": ("px", "focal length in pixels (focal_length_px)"),
    "aperture_radius_mm": ("mm", "lens aperture radius a"),
    "camera_z_mm": ("mm", "camera position along its optical axis (0 at frame 0)"),
    "time_s": ("s", "time of the frame"),
    "fov_x_deg": ("deg", "horizontal field of view"),
}
_CAMERA_KEYS = (("f_px", "focal_length_px", float), ("aperture_radius_mm", "aperture_radius_mm", float),
                ("camera_z_mm", "camera_z_mm", float), ("time_s", "time_s", float),
                ("fov_x_deg", "fov_x_deg", float))


# -- finding the scene datasets of a set -----------------------------------------------------------------
def _manifest_summary(folder: Path) -> tuple:
    """``(kind, motion frames)`` of the dataset in ``folder`` from its manifest (kind ``defocus`` when absent;
    the frames from the recorded spec's ``motion.frames``, 1 when absent): one JSON read, no verification."""
    p = folder / "manifest.json"
    try:
        m = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: unreadable manifest ({' '.join(str(exc).split())})") from None
    if not isinstance(m, dict):
        raise DatasetError(f"{p}: not a vtcsuite dataset manifest")
    kind = str(m.get("kind", "defocus"))
    frames = 0
    if kind == "scene":
        motion = (m.get("spec") or {}).get("motion") or {}
        frames = motion.get("frames", 1)
        if not isinstance(frames, int) or isinstance(frames, bool) or frames < 1:
            raise DatasetError(f"{p}: spec.motion.frames = {frames!r} is not a positive integer")
    return kind, frames


def _holds_colour(folder: Path) -> bool:
    """Whether every frame the manifest in ``folder`` lists holds R, G, B and aif.R, aif.G, aif.B (its entries'
    ``channel_list``): one JSON read, no frame opened."""
    try:
        m = json.loads((Path(folder) / "manifest.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return True  # unreadable: opening the scene names the problem
    need = {"R", "G", "B", "aif.R", "aif.G", "aif.B"}
    frames = m.get("frames") if isinstance(m, dict) else None
    if not frames:
        return True  # no frames: opening the scene names the problem
    return all(need <= set(str((e.get("attributes") or {}).get("channel_list", "")).split(","))
               for e in frames if isinstance(e, dict))


def _generate_order(root: Path) -> list | None:
    """``[(folder, status)]``: the scene folders ``root/generate.json`` lists (``scenes``: objects with
    ``folder``, as ``vtcsuite generate`` writes, or ``path``, or plain paths; relative to ``root``), in its
    order, each with its ``status`` (None where the entry has none); None without the file."""
    p = root / GENERATE_INDEX
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: unreadable ({' '.join(str(exc).split())})") from None
    scenes = doc.get("scenes") if isinstance(doc, dict) else None
    if not isinstance(scenes, list):
        raise DatasetError(f"{p}: no 'scenes' list (the scene folders of the set, in order)")
    out = []
    for i, s in enumerate(scenes):
        rel = (s.get("folder", s.get("path")) if isinstance(s, dict) else s)
        if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise DatasetError(f"{p}: scenes[{i}] = {s!r}: not a folder relative to {str(root)!r}")
        status = s.get("status") if isinstance(s, dict) else None
        out.append((root / rel, status))
    return out


def generate_listing(root) -> list | None:
    """``[(scene folder, status)]`` of a set ``vtcsuite generate`` made (its ``generate.json``, in order; status
    ``None`` where the entry has none), None where ``root`` holds no ``generate.json``."""
    return _generate_order(Path(root))


def _walk(root: Path, depth: int, found: list, skipped: list) -> None:
    try:
        subs = sorted(d for d in root.iterdir() if d.is_dir() and not d.name.startswith("."))
    except OSError:
        return
    for d in subs:
        if (d / "manifest.json").is_file():
            kind, frames = _manifest_summary(d)
            (found if kind == "scene" else skipped).append((d, kind, frames))
        elif depth < MAX_DEPTH:
            _walk(d, depth + 1, found, skipped)


def find_scene_datasets(source) -> list[Path]:
    """The scene datasets of ``source``: a dataset folder, or a folder of them.

    A folder holding ``manifest.json`` is one dataset (it must be of kind ``scene``). Any other folder
    is searched for subfolders holding a ``manifest.json`` of kind ``scene`` down to depth
    :data:`MAX_DEPTH` (``DIR/scene-00000/``, a study's ``DIR/datasets/<point>/``), sorted by path;
    datasets of other kinds there are skipped. Where the folder has ``generate.json`` (``vtcsuite
    generate``), the set is exactly the scenes its ``scenes`` list names, in its order: each must have its
    dataset, and an entry's ``status`` (where it has one) must be ``complete``; scene datasets below the
    folder that it does not list (left by an earlier ``generate --overwrite`` with another seed or fewer
    scenes) are ignored, with one warning naming how many and the first ones.

    Raises
    ------
    vtcsuite.errors.DatasetError
        ``source`` missing, a dataset of another kind, a folder without any scene dataset (naming what
        it holds), or a scene ``generate.json`` lists without its dataset or not ``complete``.
    """
    return [p for p, _ in _find(source)]


def _find(source) -> list:
    """:func:`find_scene_datasets` with each dataset's number of motion frames: ``[(path, frames)]``."""
    root = Path(source)
    if not root.is_dir():
        why = "is not a folder" if root.exists() else "no such folder"
        raise DatasetError(f"{str(root)!r}: {why} (give a scene dataset or a folder of them)")
    if (root / "manifest.json").is_file():
        kind, frames = _manifest_summary(root)
        if kind != "scene":
            raise DatasetError(f"{str(root)!r}: a {kind} dataset; a training set is made of scene datasets "
                               "(kind = \"scene\": focal stacks with depth, CoC and all-in-focus)")
        return [(root, frames)]
    found, skipped = [], []
    _walk(root, 1, found, skipped)
    listed = _generate_order(root)
    if listed is not None:
        for p, status in listed:
            if status is not None and status != "complete":
                raise DatasetError(f"{root / GENERATE_INDEX}: lists {str(p.relative_to(root))!r} with status "
                                   f"{status!r}, not complete: the set is incomplete (finish it with vtcsuite "
                                   "generate, which resumes)")
        listed = [p for p, _ in listed]
        missing = [p for p in listed if not (p / "manifest.json").is_file()]
        if missing:
            raise DatasetError(f"{root / GENERATE_INDEX}: lists {len(missing)} scene(s) without a dataset, e.g. "
                               f"{str(missing[0].relative_to(root))!r}: the set is incomplete (finish it with "
                               "vtcsuite generate, which resumes)")
        known = {d.resolve(): (k, f) for d, k, f in found + skipped}
        out = []
        for p in listed:
            kind, frames = known.get(p.resolve()) or _manifest_summary(p)
            if kind != "scene":
                raise DatasetError(f"{root / GENERATE_INDEX}: lists {str(p.relative_to(root))!r}, a {kind} dataset")
            out.append((p, frames))
        seen = {p.resolve() for p in listed}
        unlisted = [d for d, _, _ in found if d.resolve() not in seen]
        if unlisted:
            first = ", ".join(repr(str(d.relative_to(root))) for d in unlisted[:3])
            warnings.warn(f"{root}: ignoring {len(unlisted)} scene dataset(s) that {GENERATE_INDEX} does not list "
                          f"({first}{', ...' if len(unlisted) > 3 else ''}): left from an earlier generate, or "
                          f"put there by hand; the set is the {len(listed)} scene(s) {GENERATE_INDEX} lists, in its "
                          "order", stacklevel=3)
        return out
    if not found:
        what = (f"only datasets of other kinds ({', '.join(sorted({k for _, k, _ in skipped}))}), e.g. "
                f"{str(skipped[0][0].relative_to(root))!r}" if skipped else "no dataset")
        raise DatasetError(f"{str(root)!r}: no manifest.json and no scene dataset below it (depth <= {MAX_DEPTH}): "
                           f"it holds {what}; give a scene dataset or a folder of them")
    return [(d, f) for d, _, f in found]


def _scene_id(path: Path, root: Path | None) -> str:
    if root is not None and path != root:
        return path.relative_to(root).as_posix()
    return path.name


# -- the training set ------------------------------------------------------------------------------------
class TrainingSet(Sequence):
    """Samples of one or more scene datasets: one sample per scene and camera position (motion frame).

    Parameters
    ----------
    source : str, pathlib.Path, or a list of them
        A scene dataset, a folder of them (:func:`find_scene_datasets`), or a list of either.
    colour : bool
        ``stack`` and ``aif`` from the R, G, B channels, shape ``(S, H, W, 3)`` and ``(H, W, 3)``
        (every scene must be colour), instead of luminance ``Y``, ``(S, H, W)`` and ``(H, W)``.
    transform : callable, optional
        Applied to each sample dict by ``set[i]`` (what a PyTorch ``Dataset``'s transform does).
    verify : bool or "full"
        Verify each dataset when it is first opened (default; :func:`vtcsuite.reader.open_frames`, whose
        verified stamp may stand for the checksums on a re-open; ``"full"`` checks every frame's checksum).
    trust_damaged : bool
        Read a dataset that does not verify (forensic use).

    A sample (``set[i]``) is a dict (see :data:`SAMPLE_ARRAYS`, :data:`SAMPLE_SCALARS`): ``stack``
    (the focal stack), ``focus_distances_mm``, ``depth_mm``, ``coc_px``, ``aif``, ``resolution_px``,
    the camera's ``f_px``, ``aperture_radius_mm``, ``camera_z_mm``, ``time_s``, ``fov_x_deg``, and
    ``scene_id``, ``scene_index``, ``frame_index``. :meth:`truths` gives each slice's manifest
    attributes. Construction finds the datasets and reads each manifest once (its ``kind`` and its
    spec's ``motion.frames``, which give ``len``); each dataset is opened with
    :func:`~vtcsuite.reader.open_frames` (verified) when one of its samples is first read, once per
    process, or all at once by :meth:`open`.
    Pickling keeps the dataset list and the index, not the open readers: a ``DataLoader`` worker
    re-opens the datasets it reads (fast where :func:`~vtcsuite.reader.open_frames` re-opens from a
    verified stamp).
    """

    def __init__(self, source, *, colour: bool = False, transform=None, verify: bool = True,
                 trust_damaged: bool = False):
        sources = list(source) if isinstance(source, (list, tuple)) else [source]
        if not sources:
            raise DatasetError("a training set needs at least one scene dataset or folder of them")
        if transform is not None and not callable(transform):
            raise TypeError(f"transform={transform!r} is not callable")
        paths, ids, counts = [], [], []
        for s in sources:
            root = Path(s)
            found = _find(root)
            single = len(found) == 1 and found[0][0] == root
            for p, frames in found:
                paths.append(p)
                ids.append(_scene_id(p, None if single else root))
                counts.append(frames)
        dup = [p for i, p in enumerate(paths) if p.resolve() in {q.resolve() for q in paths[:i]}]
        if dup:
            raise DatasetError(f"{str(dup[0])!r}: the same scene dataset is given twice")
        self.datasets = tuple(paths)
        self.scene_ids = tuple(ids)
        self.colour = bool(colour)
        if self.colour:  # every scene must hold R, G, B: found here, not at the first grey scene's sample
            grey = [i for p, i in zip(paths, ids) if not _holds_colour(p)]
            if grey:
                raise DatasetError(f"colour=True needs every scene colour (R, G, B and a colour all-in-focus image); "
                                   f"{len(grey)} of the {len(paths)} scenes are grey or hold no aif.R, aif.G, aif.B "
                                   f"({', '.join(grey[:5])}"
                                   f"{', ...' if len(grey) > 5 else ''}): leave colour off, or use the colour scenes "
                                   "only")
        self.transform = transform
        self.verify = verify if verify == "full" else bool(verify)
        self.trust_damaged = bool(trust_damaged)
        self._scenes: dict = {}     # scene index -> its open reader and frames (per process; not pickled)
        # sample -> (scene index, frame_index), from each manifest's spec (motion.frames): no dataset opened yet
        self._index = [(k, fi) for k, n in enumerate(counts) for fi in range(n)]
        self._frames = tuple(counts)

    # -- opening ---------------------------------------------------------------------------------------
    @property
    def image_channels(self) -> tuple:
        return ("R", "G", "B") if self.colour else ("Y",)

    @property
    def aif_channels(self) -> tuple:
        return ("aif.R", "aif.G", "aif.B") if self.colour else ("aif.Y",)

    def _scene(self, k: int) -> dict:
        """Scene ``k`` opened: its reader, its frames (frame_index -> manifest positions in slice order)."""
        got = self._scenes.get(k)
        if got is not None:
            return got
        path = self.datasets[k]
        reader = open_frames(path, trust_damaged=self.trust_damaged, verify=self.verify, command="export")
        if reader.kind != "scene":
            raise DatasetError(f"{str(path)!r}: a {reader.kind} dataset; a training set is made of scene datasets")
        if len(reader) == 0:
            raise DatasetError(f"{str(path)!r}: the manifest lists no frames")
        n_slices = len(reader.manifest["spec"]["camera"].get("focus_distances_mm")
                       or [reader.manifest["spec"]["camera"].get("focus_distance_mm")])
        frames: dict = {}
        for pos, (frame_index, slice_index) in enumerate(reader.keys):
            frames.setdefault(int(frame_index), {})[int(slice_index)] = pos
        if sorted(frames) != list(range(self._frames[k])):
            raise DatasetError(f"{str(path)!r}: holds frames {', '.join(str(f) for f in sorted(frames))} of the "
                               f"{self._frames[k]} its spec's motion.frames names: the dataset is incomplete "
                               "(vtcsuite render resumes it)")
        for fi, slices in sorted(frames.items()):
            if sorted(slices) != list(range(n_slices)):
                have = ", ".join(str(s) for s in sorted(slices))
                raise DatasetError(f"{str(path)!r}: frame {fi} has slices {have} of {n_slices}: the dataset is "
                                   "incomplete (vtcsuite render resumes it)")
        need = (*self.image_channels, "depth.Z", "coc_px", *self.aif_channels)
        avail = reader.available_channels
        absent = [c for c in need if c not in avail]
        if absent:
            hint = ("render it with a colour texture, or leave colour off" if self.colour and
                    any(c in absent for c in ("R", "aif.R")) else "add it to the spec's output.channels")
            raise DatasetError(f"{str(path)!r}: the frames hold no {absent[0]!r} channel (they hold "
                               f"{', '.join(avail)}); a training sample needs {', '.join(need)}: {hint}")
        first = reader.select(channels=[*self.image_channels, "coc_px", "depth.Z", *self.aif_channels])
        rest = reader.select(channels=[*self.image_channels, "coc_px"])
        got = {"reader": reader, "first": first, "rest": rest,
               "frames": {fi: [s[j] for j in range(n_slices)] for fi, s in sorted(frames.items())}}
        self._scenes[k] = got
        return got

    def _build_index(self) -> list:
        return self._index

    def open(self) -> TrainingSet:
        """Open (verify) every scene now rather than at its first sample (what ``export_shards`` does before
        it writes); returns the set."""
        for k in range(len(self.datasets)):
            self._scene(k)
        return self

    # -- the sequence ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._build_index())

    def __getitem__(self, i):
        if isinstance(i, slice):
            raise TypeError("index a training set with an integer")
        index = self._build_index()
        n = len(index)
        j = int(i)
        if not -n <= j < n:
            raise IndexError(f"sample {i} out of range ({n} samples)")
        k, fi = index[j % n]
        sample = self.sample(k, fi)
        return self.transform(sample) if self.transform is not None else sample

    @property
    def keys(self) -> list:
        """``(scene_id, frame_index)`` of every sample, in order."""
        return [(self.scene_ids[k], fi) for k, fi in self._build_index()]

    def truths(self, i: int) -> list:
        """Sample ``i``'s per-slice manifest attributes (every header key: ``focus_distance_mm``, ``range_mm``,
        ``blur_radius_px``, ...), in slice order; reads no pixels."""
        k, fi = self._build_index()[int(i)]
        sc = self._scene(k)
        return [sc["reader"][p].truth for p in sc["frames"][fi]]

    def sample(self, k: int, frame_index: int) -> dict:
        """The sample of scene ``k`` (its position in the set) at camera position ``frame_index`` (no transform)."""
        sc = self._scene(k)
        positions = sc["frames"][frame_index]
        slices = [sc["first"][positions[0]], *(sc["rest"][p] for p in positions[1:])]
        path = self.datasets[k]

        def image(s, names):
            a = [s.channels[c] for c in names]
            return a[0] if len(a) == 1 else np.stack(a, axis=-1)

        stack = np.stack([image(s, self.image_channels) for s in slices])
        t0 = slices[0].truth
        for s in slices[1:]:
            for key in ("focal_length_px", "aperture_radius_mm", "camera_z_mm", "width_px", "height_px"):
                if s.truth.get(key) != t0.get(key):
                    raise DatasetError(f"{s.path}: {key} = {s.truth.get(key)!r} differs from slice 0's "
                                       f"{t0.get(key)!r} at frame {frame_index} of {str(path)!r}")
        out = {
            "stack": stack.astype(np.float32, copy=False),
            "focus_distances_mm": np.array([s.truth["focus_distance_mm"] for s in slices], dtype=np.float64),
            "depth_mm": np.asarray(slices[0].channels["depth.Z"], dtype=np.float32),
            "coc_px": np.stack([s.channels["coc_px"] for s in slices]).astype(np.float32, copy=False),
            "aif": image(slices[0], self.aif_channels).astype(np.float32, copy=False),
            "resolution_px": np.array([int(t0["width_px"]), int(t0["height_px"])], dtype=np.int64),
            "scene_id": self.scene_ids[k],
            "scene_index": int(k),
            "frame_index": int(frame_index),
        }
        for name, key, conv in _CAMERA_KEYS:
            out[name] = conv(t0[key]) if key in t0 else math.nan
        return out

    # -- pickling (DataLoader workers) -----------------------------------------------------------------
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_scenes"] = {}  # open readers stay in their process; a worker re-opens what it reads
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return (f"TrainingSet({len(self.datasets)} scene dataset(s), {len(self._index)} samples, "
                f"{len(self._scenes)} opened, colour={self.colour})")


# -- shards ----------------------------------------------------------------------------------------------
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(B|KB|MB|GB|KIB|MIB|GIB)?\s*$", re.IGNORECASE)
_UNITS = {"B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "KIB": 2**10, "MIB": 2**20, "GIB": 2**30}


def parse_shard_size(text) -> dict:
    """``--shard-size``: ``N`` samples per shard (a positive integer), or bytes per shard with a unit
    (``500MB``, ``1GiB``, ``65536B``): ``{"samples": N}`` or ``{"bytes": N}``. Raises ``UsageError``
    naming the option and the value."""
    if isinstance(text, int) and not isinstance(text, bool):
        text = str(text)
    m = _SIZE.match(str(text)) if isinstance(text, str) else None
    why = None
    if m is None:
        why = "not a number of samples (e.g. 256) or of bytes with a unit (e.g. 500MB, 1GiB)"
    else:
        number, unit = m.group(1), (m.group(2) or "").upper()
        if not unit:
            if "." in number:
                why = "a number of samples must be an integer"
            elif int(number) <= 0:
                why = "must be at least 1 sample"
            else:
                return {"samples": int(number)}
        else:
            n = int(float(number) * _UNITS[unit])
            if n <= 0:
                why = "must be a positive number of bytes"
            else:
                return {"bytes": n}
    raise UsageError(f"--shard-size {text!r}: {why}")


def _round_up(n: int, block: int) -> int:
    return -(-n // block) * block


def shard_tar_size(member_sizes) -> int:
    """The exact size in bytes of a tar (ustar, as ``tarfile`` writes it) holding members of these sizes: a
    512-byte header and the data padded to 512 per member, two zero blocks, padded to a 10240-byte record."""
    body = sum(512 + _round_up(int(s), 512) for s in member_sizes)
    return _round_up(body + 1024, 20 * 512)


def _webdataset():
    try:
        import webdataset
    except ImportError:  # a dependency of the project: missing only where it was left out on purpose
        raise UsageError("--format shards needs the webdataset package (pip install webdataset); the loader "
                         "vtcsuite.training.TrainingSet does not") from None
    return webdataset


def _sample_key(sample: dict) -> str:
    # WebDataset splits a member name at its first dot: a key holds none (scene ids may)
    return f"s{sample['scene_index']:06d}_f{sample['frame_index']:04d}"


def _sample_frames(ts: TrainingSet, i: int) -> list:
    """``[(frame file, manifest entry)]`` of sample ``i``'s slices, in slice order."""
    k, fi = ts._build_index()[int(i)]
    sc = ts._scene(k)
    reader = sc["reader"]
    return [(reader.root / e["path"], e) for _, e in (reader._entries[p] for p in sc["frames"][fi])]


def _check_frame_bytes(frames: list) -> None:
    """Hash every frame file of a sample and compare with its manifest entry's sha256: a frame changed in place
    (its size and mtime kept, which a verified stamp cannot see) is refused, naming it."""
    for path, e in frames:
        got = sha256_file(path)
        if got != e.get("sha256"):
            raise DatasetError(f"{path}: sha256 {got} differs from the manifest's {e.get('sha256')}: the frame changed "
                               "since it was rendered (its size and mtime kept, so the verified stamp still matched); "
                               "vtcsuite verify names the damage and vtcsuite render repairs it")


def _sample_json(ts: TrainingSet, i: int, sample: dict, frames: list) -> str:
    # location-free (the shards of a moved copy are the same bytes): the scene's id in the set and the digests;
    # the datasets' absolute paths are in shards.json only
    k = sample["scene_index"]
    reader = ts._scene(k)["reader"]
    # a file texture is named by its recorded (absolute) path in the frames' attributes: here by its content
    files = {name: rec["sha256"] for name, rec in (reader.manifest.get("textures") or {}).items()
             if isinstance(rec, dict) and isinstance(rec.get("sha256"), str) and is_file_texture(name)}
    doc = {n: sample[n] for n in SAMPLE_SCALARS}
    doc.update({"resolution_px": [int(v) for v in sample["resolution_px"]],
                "focus_distances_mm": [float(v) for v in sample["focus_distances_mm"]],
                "colour": ts.colour,
                "source": {"scene_id": ts.scene_ids[k], "content_digest": reader.content_digest,
                           "spec_digest": reader.manifest.get("spec_digest"),
                           "frames": [{"path": e["path"], "sha256": e["sha256"]} for _, e in frames]},
                "slices": location_free(ts.truths(i), files)})
    return dumps_strict(doc, indent=None)


class _ShardWriter:
    """One shard: written into a temporary beside its final name (:meth:`finish` completes it there),
    committed over the final name (atomically, guarded) by :meth:`commit` once every shard is complete."""

    def __init__(self, wds, path: Path):
        self.path = path
        self.tmp = atomic_path(path)
        self.file = open(self.tmp, "wb")  # noqa: SIM115 - open across samples, closed by close() or abandon()
        # an int mtime (a float one makes tarfile add a pax header to every member): reproducible shards whose
        # size shard_tar_size predicts
        self.tar = wds.TarWriter(self.file, encoder=False, mtime=0, user="vtcsuite", group="vtcsuite", mode=0o444)
        self.keys: list = []

    def write(self, key: str, members: dict) -> None:
        self.tar.write({"__key__": key, **members})
        self.keys.append(key)

    def finish(self) -> None:
        """End the tar in the temporary and close it (nothing at the final name yet)."""
        self.tar.close()
        self.file.close()

    def commit(self) -> dict:
        """Rename the finished temporary over the final name; the shard's entry in the index."""
        try:
            sha = commit_atomic(self.tmp, self.path)
        finally:
            self.tmp.unlink(missing_ok=True)
        return {"path": self.path.name, "n_samples": len(self.keys), "size_bytes": self.path.stat().st_size,
                "sha256": sha, "keys": list(self.keys)}

    def discard(self) -> None:
        """Drop this shard and its temporary. The tar stream is closed before its file (a stream left open
        writes its end into the closed file when collected: "Exception ignored in _Stream.__del__")."""
        with contextlib.suppress(Exception):  # the stream of a failed write: it is discarded anyway
            self.tar.close()
        try:
            self.file.close()
        finally:
            self.tmp.unlink(missing_ok=True)


def _shard_name(name: str) -> bool:
    return fnmatch.fnmatchcase(name, "shard-*.tar") or name == SHARD_INDEX


def _refuse_foreign_shards(out: Path) -> None:
    """Refuse (with or without ``overwrite``) an output folder holding a file named like a shard or the
    index that the suite did not write, or that changed since it did: it would be kept beside the new
    export, and a loader that globs ``shard-*.tar`` would train on it."""
    if not out.is_dir():
        return
    bad = [p for p in foreign_files(out) if p.parent == out and _shard_name(p.name)]
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise UsageError(f"--out {str(out)!r} holds {bad[0].name!r}{more}, which the suite did not write (or which "
                         f"changed since it did) and is named like a shard export's files (shard-*.tar, {SHARD_INDEX}): "
                         "kept beside a new export, a loader globbing shard-*.tar would train on it; refusing to "
                         "write there, with or without --overwrite: move it away or rename it, or choose another --out")


def export_shards(source, out, *, shard_size="256", colour: bool = False, overwrite: bool = False,
                  trust_damaged: bool = False, progress=None) -> dict:
    """Write the training set of ``source`` (a scene dataset, a folder of them, or a list) into tar shards in ``out``.

    Parameters
    ----------
    source : str, pathlib.Path or list
        As :class:`TrainingSet`'s.
    out : str or pathlib.Path
        The shard folder (created; holding no file the suite did not write unless ``overwrite``).
    shard_size : str or int
        Samples per shard (``"256"``), or bytes per shard (``"500MB"``): :func:`parse_shard_size`. A shard
        closes when the next sample would pass the byte limit; a sample larger than the limit is a shard
        of its own.
    colour : bool
        RGB stacks (see :class:`TrainingSet`).
    overwrite, trust_damaged : bool
        As ``vtcsuite export``'s.
    progress : callable, optional
        Called with ``(done, total)`` after each sample.

    Each sample is ``KEY.stack.npy``, ``KEY.focus_distances_mm.npy``, ``KEY.depth_mm.npy``,
    ``KEY.coc_px.npy``, ``KEY.aif.npy``, ``KEY.resolution_px.npy`` (``numpy.lib.format``) and ``KEY.json``
    (the scalars, the source dataset and every slice's manifest attributes), ``KEY =
    s<scene_index:06d>_f<frame_index:04d>``, in the set's order, in ``shard-<n:06d>.tar``. ``shards.json``,
    written last, lists the shards (path, n_samples, size_bytes, sha256, keys), the source datasets and
    every array's dtype, shape and unit (:data:`SAMPLE_ARRAYS`). Every check (the size, the sources and
    their verification, every scene's channels, the folder, a file named like a shard that the suite did
    not write) runs before the first write. ``KEY.json`` names no absolute path (a moved copy of the set
    gives the same shard bytes). Every frame file is hashed as it is read and compared with its manifest
    entry's ``sha256``. The shards are written complete under temporary names; then the earlier
    ``shards.json`` goes, the shards are renamed into place, the new index is written and the earlier
    export's other files (the suite's only) go: a failure before that leaves an earlier export as it was.

    Returns
    -------
    dict
        ``shards.json``'s contents plus ``out``.
    """
    size = parse_shard_size(shard_size)
    wds = _webdataset()
    out = Path(out)
    ts = TrainingSet(source, colour=colour, trust_damaged=trust_damaged)
    inputs = tuple(("dir", d) for d in ts.datasets)
    _refuse_foreign_shards(out)  # before preflight, whose advice (--overwrite) would not help here
    preflight(out, overwrite=overwrite, inputs=inputs)
    n = len(ts.open())  # opens (verifies) every scene and checks its frames and channels
    encode = wds.writer.make_encoder(True)
    with output_folder(out, overwrite=overwrite, inputs=inputs) as folder:
        here = Path(folder.root)
        # every shard is written complete into a temporary first: a failure on the way (a damaged frame, a full
        # disk) removes this run's temporaries and leaves an earlier export here as it was
        done, cur, cur_sizes = [], None, []
        try:
            for i in range(n):
                frames = _sample_frames(ts, i)
                _check_frame_bytes(frames)  # the bytes about to be decoded (from the page cache) are the manifest's
                sample = ts[i]
                members = encode({f"{name}.npy": sample[name] for name in SAMPLE_ARRAYS})
                members["json"] = _sample_json(ts, i, sample, frames).encode()
                sizes = [len(v) for v in members.values()]
                if cur is not None and (
                        ("samples" in size and len(cur.keys) >= size["samples"]) or
                        ("bytes" in size and shard_tar_size(cur_sizes + sizes) > size["bytes"])):
                    cur.finish()
                    done.append(cur)
                    cur = None
                if cur is None:
                    cur, cur_sizes = _ShardWriter(wds, here / f"shard-{len(done):06d}.tar"), []
                cur.write(_sample_key(sample), members)
                cur_sizes += sizes
                if progress is not None:
                    progress(i + 1, n)
            if cur is not None:
                cur.finish()
                done.append(cur)
                cur = None
        except BaseException:
            for w in [*done, *([cur] if cur is not None else [])]:
                w.discard()
            raise
        # commit: the earlier index goes first (a folder is never an index beside shards it does not list), the
        # shards are renamed into place, the new index last; then the earlier export's other files (the suite's
        # only, by the inventory) go, so none outlives this one
        shards = []
        try:
            folder.remove_owned([here / SHARD_INDEX])
            for w in done:
                shards.append(w.commit())
        finally:
            for w in done:
                w.tmp.unlink(missing_ok=True)
        doc = _index_doc(ts, size, shards)
        write_json_atomic(here / SHARD_INDEX, doc)
        keep = {here / s["path"] for s in shards} | {here / SHARD_INDEX}
        if overwrite:
            stale = [Path(d) / f for d, _, files in os.walk(here) for f in files]
        else:
            stale = list(here.glob("shard-*.tar"))
        folder.remove_owned([p for p in stale if p not in keep])
    return {**doc, "out": str(out)}


def _index_doc(ts: TrainingSet, size: dict, shards: list) -> dict:
    per_scene: dict = {}
    for k, _ in ts._build_index():
        per_scene[k] = per_scene.get(k, 0) + 1
    sources = []
    for k, path in enumerate(ts.datasets):
        r = ts._scene(k)["reader"]
        sources.append({"scene_id": ts.scene_ids[k], "scene_index": k, "path": str(path.resolve()),
                        "kind": r.kind, "content_digest": r.content_digest, "spec_digest": r.manifest.get("spec_digest"),
                        "verified": bool(r.verify_result is not None and r.verify_result.clean),
                        "n_samples": per_scene.get(k, 0)})
    arrays = {k: dict(v) for k, v in SAMPLE_ARRAYS.items()}
    if ts.colour:
        arrays["stack"]["source"] = "EXR channels R, G, B of each slice"
        arrays["aif"]["source"] = arrays["aif"]["source"].replace("aif.Y (colour: aif.R, aif.G, aif.B)",
                                                                  "aif.R, aif.G, aif.B")
    return {
        "format": SHARD_FORMAT,
        "vtcsuite_version": vtcsuite.__version__,
        "layout": "WebDataset tar shards: members KEY.<array>.npy (numpy .npy) and KEY.json, grouped by KEY "
                  "(the member name up to its first dot), samples in the set's order",
        "colour": ts.colour,
        "shard_size": size,
        "n_samples": sum(s["n_samples"] for s in shards),
        "n_shards": len(shards),
        "shards": shards,
        "arrays": arrays,
        "scalars": {k: {"unit": u, "meaning": m} for k, (u, m) in SAMPLE_SCALARS.items()},
        "json_member": "KEY.json: the scalars, resolution_px, focus_distances_mm, colour, source (scene_id, the "
                       "manifest's content_digest and spec_digest, each slice frame's dataset-relative path and "
                       "sha256) and slices (every slice's manifest attributes, slice order; a file texture named "
                       "sha256:<its content digest>)",
        "sources": sources,
    }
