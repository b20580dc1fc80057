"""File primitives shared by every layer (layer 0): atomic writes, strict JSON, EXR, checksums.

- Atomic writes: a file goes to a temporary sibling (``.NAME.XXXXXXXX.vtcsuite.tmp``, a name no
  user file is expected to have), is fsynced and renamed over its target, and the folder is
  fsynced; a crash leaves either the old file or the new one, plus at most a temporary file that
  the next writer of that output folder removes (:mod:`vtcsuite.outputs`).
- Guarded writes: every rename goes through :func:`commit_atomic`, which asks the output folder
  open around the target (:func:`push_active_output`, kept by :mod:`vtcsuite.outputs`) whether the
  file there may be replaced and records what was written; in strict mode (the command line) a
  write outside any open output folder is an internal error.
- Strict JSON: :func:`to_jsonable` turns numpy arrays and scalars into lists and numbers and every
  non-finite float into ``null``; :func:`dumps_strict` refuses ``NaN``/``Infinity`` tokens
  (``allow_nan=False``), so every JSON file the suite writes is standard JSON.
- EXR: float32 channels and typed header attributes through the OpenEXR binding (imported
  lazily: it is only needed by the code paths that touch EXR files).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = ["TMP_SUFFIX", "write_cache_file", "active_output_for", "active_outputs", "atomic_path", "commit_atomic", "dumps_strict",
           "fsync_folder", "output_folder_problem", "pop_active_output", "push_active_output", "read_exr_file", "require_output_scope",
           "sha256_bytes", "sha256_file", "to_jsonable", "write_bytes_atomic", "write_exr_file", "write_json_atomic",
           "write_text_atomic"]

TMP_SUFFIX = ".vtcsuite.tmp"

# -- the open output folders of this process (objects with ``root``, ``guard(path)``, ``record(path, sha, size)``)
_ACTIVE: list = []
_ACTIVE_LOCK = threading.Lock()  # a study's point jobs open and close their datasets from several threads
_STRICT = [False]


def push_active_output(folder) -> None:
    """Register an open output folder: writes under ``folder.root`` are guarded and recorded by it."""
    with _ACTIVE_LOCK:
        _ACTIVE.append(folder)


def pop_active_output(folder) -> None:
    with _ACTIVE_LOCK:
        _ACTIVE.remove(folder)


def active_outputs() -> list:
    with _ACTIVE_LOCK:
        return list(_ACTIVE)


def active_output_for(path):
    """The innermost open output folder whose root is ``path`` or contains it, or None."""
    path = Path(os.path.abspath(path))
    best = None
    for f in active_outputs():
        if path == f.root or f.root in path.parents:
            if best is None or len(f.root.parts) > len(best.root.parts):
                best = f
    return best


def require_output_scope(strict: bool = True) -> None:
    """Strict mode (set by the command line): a write outside every open output folder raises."""
    _STRICT[0] = bool(strict)

_UMASK = os.umask(0)
os.umask(_UMASK)


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def atomic_path(path: Path, *, note: bool = True) -> Path:
    """A new, empty temporary file beside ``path`` (same folder, so the rename is atomic). With ``note``,
    the open output folder around ``path`` then journals the folder as the suite's (so that a write killed
    in a folder it had just created leaves a temporary the next run recognises)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp creates 0600; outputs are ordinary files
    os.close(fd)
    owner = active_output_for(path) if note else None
    if owner is not None:
        owner.note_folder(path.parent)
    return Path(tmp)


def commit_atomic(tmp: Path, path: Path, *, guarded: bool = True, sync_folder: bool = True,
                  sha256: str | None = None) -> str:
    """fsync ``tmp``, rename it over ``path``, fsync the folder; returns the file's SHA-256.

    ``sha256``: the digest of ``tmp`` as the caller has just computed it from the bytes there (a copy checked
    against its source's digest), so that a large file is not read a second time: it is recorded and returned
    as given, not checked; otherwise it is computed here.

    ``sync_folder=False`` leaves the folder's fsync to the caller (a dataset's frame index syncs the frame
    folders once per manifest checkpoint: a frame whose rename a power loss undid is absent, which its
    checksum check finds and a resume renders again).

    With ``guarded`` (the default), the open output folder around ``path`` first checks that the
    file there may be replaced (it raises, naming the file, for a file the suite did not write) and
    afterwards records the new file's size and digest."""
    with open(tmp, "rb") as f:
        if sha256 is None:
            h = hashlib.sha256()
            size = 0
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
                size += len(chunk)
            digest = h.hexdigest()
        else:
            digest, size = sha256, os.fstat(f.fileno()).st_size
        os.fsync(f.fileno())
    owner = active_output_for(path) if guarded else None
    if owner is None and guarded and _STRICT[0]:
        raise RuntimeError(f"write outside every open output folder: {path}")
    if owner is not None:
        owner.guard(path, digest)
    os.replace(tmp, path)
    if owner is not None:
        owner.record(path, digest, size)
    if sync_folder:
        fsync_folder(Path(path).parent)
    return digest


def fsync_folder(folder) -> None:
    """fsync a folder (its entries: a rename into it made durable); a file system that refuses is let be."""
    try:
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - some file systems refuse directory fsync
        pass


def output_folder_problem(path) -> str | None:
    """Why ``path`` cannot be an output folder (it exists and is not a folder, lies below a file, or
    the nearest existing folder is not writable, e.g. immutable even for root), or None. Reads only."""
    p = Path(path)
    for q in [p, *p.parents]:
        if q.exists():
            if not q.is_dir():
                return "exists and is not a folder" if q == p else f"lies below {str(q)!r}, which is a file"
            if not os.access(q, os.W_OK | os.X_OK):
                return "is not writable" if q == p else f"cannot be created: {str(q)!r} is not writable"
            return None
    return None


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary sibling, fsync, rename)."""
    path = Path(path)
    tmp = atomic_path(path)
    try:
        tmp.write_bytes(data)
        commit_atomic(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_cache_file(path, data: bytes) -> bool:
    """Write ``data`` to ``path`` in a per-machine cache (outside every output folder, so no inventory): a
    unique temporary beside it renamed into place (concurrent writers of one entry each write whole bytes),
    the folder made if needed. Returns False, leaving nothing behind, where the cache cannot be written: a
    cache is an optimisation, never a requirement."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        return False
    return True


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes_atomic(path, text.encode())


def to_jsonable(x):
    """Plain JSON types from dicts, lists, tuples, numpy arrays and scalars; NaN/inf become None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [to_jsonable(v) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (float, np.floating)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, Path):
        return str(x)
    return x


def dumps_strict(obj, *, indent=1) -> str:
    """Standard JSON (sorted keys, no ``NaN``/``Infinity`` tokens) of ``to_jsonable(obj)``."""
    return json.dumps(to_jsonable(obj), indent=indent, sort_keys=True, allow_nan=False) + "\n"


def write_json_atomic(path, obj) -> Path:
    """Write ``obj`` as strict JSON (see :func:`dumps_strict`), atomically."""
    return write_text_atomic(path, dumps_strict(obj))


def _header_value(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def write_exr_file(path, channels: dict, attributes: dict, *, sync_folder: bool = True) -> str:
    """Write float32 ``channels`` (name -> 2-D array) and header ``attributes`` atomically (ZIP);
    returns the file's SHA-256 (``sync_folder``: see :func:`commit_atomic`)."""
    import OpenEXR

    path = Path(path)
    chans = {}
    shape = None
    for name, arr in channels.items():
        a = np.ascontiguousarray(arr, dtype=np.float32)
        if a.ndim != 2:
            raise ValueError(f"EXR channel {name!r} must be 2-D, got shape {a.shape}")
        if shape is not None and a.shape != shape:
            raise ValueError(f"EXR channel {name!r} has shape {a.shape}, the others {shape}")
        shape = a.shape
        chans[name] = a
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in attributes.items():
        header[k] = _header_value(v)
    tmp = atomic_path(path)
    try:
        with OpenEXR.File(header, chans) as f:
            f.write(str(tmp))
        digest = commit_atomic(tmp, path, sync_folder=sync_folder)
    finally:
        tmp.unlink(missing_ok=True)
    return digest


def read_exr_file(path, channels=None):
    """``(arrays, attributes)`` of an EXR file: ``arrays`` maps channel name -> float32 array.

    ``channels`` (a sequence of names) restricts and checks the channels read; ``None`` reads all.
    Raises ``ValueError`` naming the file when it cannot be decoded or lacks a channel.
    """
    import OpenEXR

    path = Path(path)
    missing = None
    try:
        # separate_channels: by default the binding merges R, G, B (and aif.R, aif.G, aif.B) into one
        # (H, W, 3) "RGB" ("aif") array; the suite reads every channel by its own name
        with OpenEXR.File(str(path), separate_channels=True) as f:
            header = dict(f.header())  # copy inside the block: the binding empties it on exit
            chans = f.channels()
            names = list(chans) if channels is None else list(channels)
            absent = [c for c in names if c not in chans]
            if absent:
                missing = (absent[0], sorted(chans))
            else:
                arrays = {c: np.array(chans[c].pixels, dtype=np.float32) for c in names}
    except Exception as exc:  # the binding raises several types for damaged files
        raise ValueError(f"{path}: not a readable EXR ({type(exc).__name__}: {exc})") from None
    if missing is not None:
        raise ValueError(f"{path}: no {missing[0]!r} channel (has {missing[1]})")
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in header.items()}
    return arrays, attrs
