"""A dataset's own copies of its file textures: portable datasets.

When a dataset is created (before its first frame), every file texture of its spec is copied, byte for
byte, into ``DATASET/textures/<sha256><ext>`` (content-addressed: the SHA-256 of the file's bytes, the
extension lower-cased, which picks the decoder), written atomically through the open output folder, so
the suite's inventory (:mod:`vtcsuite.outputs`) lists it as the suite's. ``DATASET/textures/index.json``
maps each texture as the spec names it (the path recorded in the manifest's spec) to its digest and file.

When a dataset's recorded spec is parsed (verify, open, analyse), :func:`bind` points the spec's texture
look-ups at those copies (:meth:`~vtcsuite.scenes.spec.SpecBase.bind_texture_files`), so a dataset needs no
source file: copied or moved anywhere it stays valid, and removing or changing the source image changes
nothing. A stored copy whose bytes no longer hash to its name is a verify error naming the file.

Each dataset keeps its own copies: a texture used by many datasets is stored in each (portability beats
deduplication: any one dataset folder can be copied alone); many distinct files in one dataset each get
one file, and two names of the same content share one.

Datasets written before the store (no ``textures/`` folder) resolve their textures as they always did
(the recorded path, so the source file is needed); :func:`missing_sources` says why when it is gone.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

from vtcsuite.errors import DatasetError
from vtcsuite.fileio import atomic_path, commit_atomic, dumps_strict, sha256_file, write_text_atomic

from .textures import file_sha256, is_file_texture, register_texture_files, resolved_texture_path

__all__ = ["INDEX", "TEXTURES_DIR", "bind", "check_stored", "missing_sources", "read_index", "store_textures",
           "stored_files"]

#: The folder of a dataset that holds its texture files, and its index.
TEXTURES_DIR = "textures"
INDEX = "index.json"
INDEX_FORMAT = "vtcsuite-textures/1"
_STORED_NAME = re.compile(r"^[0-9a-f]{64}(\.[a-z0-9]{1,8})?$")


def _ext(path: str) -> str:
    suffix = Path(path).suffix.lower()
    return suffix if re.fullmatch(r"\.[a-z0-9]{1,8}", suffix) else ""


def read_index(root) -> dict | None:
    """``{name: {"sha256", "file"}}`` of the dataset at ``root``, or None when it stores no textures (a
    dataset written before the store, or one of library textures only). ``DatasetError`` for an index that
    is no such table."""
    path = Path(root) / TEXTURES_DIR / INDEX
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a texture index ({exc})") from None
    entries = doc.get("textures") if isinstance(doc, dict) else None
    if not isinstance(entries, dict) or not all(
            isinstance(e, dict) and isinstance(e.get("sha256"), str) and isinstance(e.get("file"), str)
            for e in entries.values()):
        raise DatasetError(f"{path}: not a texture index (expected {{\"textures\": {{name: {{\"sha256\", \"file\"}}}}}})")
    return entries


def store_textures(root, spec) -> dict:
    """Copy every file texture of ``spec`` into ``root/textures/`` (see the module docstring); returns
    ``{name: stored path}``. A copy already there with the right content is kept (a resumed dataset). The
    bytes copied must hash to the digest the spec was checked on (``spec.textures_sha256``): a source file
    changed since is a ``DatasetError`` naming it, and nothing is stored for it. Call it inside the
    dataset's open output folder (:func:`vtcsuite.datasets.dataset_lock`), so each write is guarded and
    inventoried."""
    root = Path(root)
    names = [t for t in spec.texture_names() if is_file_texture(t)]
    if not names:
        return {}
    want = spec.textures_sha256
    folder = root / TEXTURES_DIR
    index = read_index(root) or {}
    out, changed = {}, False
    for name in names:
        sha = want[name]
        src = resolved_texture_path(name)
        rel = f"{TEXTURES_DIR}/{sha}{_ext(src)}"
        dst = root / rel
        if not (dst.is_file() and not dst.is_symlink() and sha256_file(dst) == sha):
            tmp = atomic_path(dst)
            try:
                shutil.copyfile(src, tmp)
                got = sha256_file(tmp)
                if got != sha:
                    raise DatasetError(f"texture {name!r}: {src} changed since the spec was checked (its bytes hash to "
                                       f"{got[:16]}..., the spec was checked on {sha[:16]}...): render again")
                commit_atomic(tmp, dst, sha256=got)  # read once: got is the digest of tmp's bytes
            finally:
                tmp.unlink(missing_ok=True)
        out[name] = str(dst)
        if index.get(name) != {"sha256": sha, "file": rel}:
            index[name] = {"sha256": sha, "file": rel}
            changed = True
    if changed:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(folder / INDEX, dumps_strict({"format": INDEX_FORMAT, "textures": index}))
    return out


def _stored(root: Path) -> tuple:
    """``(files, problems)``: the intact stored copies ``{name: path}`` and one line per copy that is
    missing, altered (its bytes no longer hash to its name) or not one of the index's files."""
    problems, files = [], {}
    try:
        index = read_index(root)
    except DatasetError as exc:
        return {}, [str(exc)]
    for name, e in (index or {}).items():
        rel = e["file"]
        parts = Path(rel).parts
        if len(parts) != 2 or parts[0] != TEXTURES_DIR or not _STORED_NAME.match(parts[1]) \
                or not parts[1].startswith(e["sha256"]):
            problems.append(f"{root / TEXTURES_DIR / INDEX}: texture {name!r}: {rel!r} is not a stored texture file name")
            continue
        path = root / rel
        if not path.is_file() or path.is_symlink():
            problems.append(f"{path}: the stored copy of texture {name!r} is missing")
            continue
        got = file_sha256(path)
        if got != e["sha256"]:
            problems.append(f"{path}: the stored copy of texture {name!r} was altered: its bytes hash to {got[:16]}..., "
                            f"its name says {e['sha256'][:16]}...")
            continue
        files[name] = str(path)
    return files, problems


def stored_files(root) -> dict:
    """``{name: path}`` of the intact stored textures of the dataset at ``root`` (empty when it stores none)."""
    return _stored(Path(root))[0]


def check_stored(root) -> list:
    """One line per stored texture of the dataset at ``root`` that is missing or altered (empty: all intact)."""
    return _stored(Path(root))[1]


def bind(spec, root):
    """``spec`` (a dataset's recorded spec) with its file textures read from the dataset's stored copies
    (the intact ones; a name without one keeps its recorded path). The copies are also registered for the
    rest of this process, for readers outside the spec's own look-ups, where the recorded path names no
    file. Returns the spec."""
    files = stored_files(root)
    if files:
        spec.bind_texture_files(files)
        register_texture_files(files)
    return spec


def missing_sources(root, spec) -> list:
    """One line per file texture of ``spec`` (bound by :func:`bind`) that resolves to no file: the dataset
    stores no copy of it and its recorded path names none (a dataset written before datasets kept their
    textures, or whose ``textures/`` was removed)."""
    bound = spec.texture_files
    legacy = read_index(root) is None
    out = []
    for name in spec.texture_names():
        if not is_file_texture(name) or name in bound:
            continue
        if os.path.isfile(name):
            continue
        why = ("the dataset was written before datasets kept their textures (it has no textures/ folder), so it "
               "needs its source file" if legacy else "the dataset stores no copy of it")
        out.append(f"texture {name!r}: no such file, and {why}: put the file back at that path, or render the "
                   "dataset again")
    return out
