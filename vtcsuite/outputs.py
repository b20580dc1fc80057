"""Output folders: the suite deletes or replaces only the files it can prove it wrote (layer 0).

Every folder a command writes (a dataset, an analysis, a report, a study, a navigation or stereo
run, an export) carries an **inventory**, ``.vtcsuite-inventory.jsonl``: one JSON line per file
the suite wrote there, with its size and SHA-256. While a command runs the inventory is a journal
(a line is appended before a file is replaced, ``pending``, and after, with its digest), so a
process killed at any point leaves an inventory that still names every file it was writing; when
the command ends it is compacted to one sorted line per file, so the same outputs give the same
bytes (committed reports regenerate bit for bit).

The rules, enforced by :class:`OutputFolder` and by :func:`vtcsuite.fileio.commit_atomic` (every
file the suite writes goes through it):

- A file is the suite's when the inventory lists it and its size and digest still match (or it is
  ``pending``: the suite was writing it when it stopped), when it is one of the suite's own
  temporaries (:data:`TEMPORARY_PATTERN`) in a folder the suite writes, or when a registered
  *prover* vouches for it (a dataset's manifest proves its frames by their checksums, which covers
  datasets written before inventories existed; :func:`register_prover`).
- Any other file, symlink or folder is the user's. A folder holding one is refused (naming the
  first) unless ``overwrite`` is given; with ``overwrite`` the user's files are kept, never
  replaced, and the command says so. A write onto a user's file is refused whatever the flags
  (:class:`ForeignFileError`), as is a write onto a suite file changed since (it is now the
  user's edit).
- An output folder may not be, contain, or lie inside one of the command's input datasets
  (symlinks resolved).
- A folder with an inventory of its own inside an output folder (a dataset inside a study) is
  governed by that inventory.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import hashlib
import json
import os
import re
import shlex
import sys
from pathlib import Path
from typing import Callable, Iterator

from vtcsuite import fileio
from vtcsuite.errors import UsageError, VtcsuiteError

__all__ = ["INVENTORY", "INVENTORY_FORMAT", "LOCK", "LEGACY_LOCK", "AppendFile", "ForeignFileError", "OutputFolder",
           "check_not_inside_inputs", "check_not_locked", "foreign_files", "is_suite_temporary", "lock_holder",
           "output_folder", "owned_files", "preflight", "read_inventory", "register_prover", "remove_stale_temporaries",
           "stale_temporaries"]

#: The inventory file of an output folder (a journal while a command runs, sorted when it ends).
INVENTORY = ".vtcsuite-inventory.jsonl"
INVENTORY_FORMAT = "vtcsuite-inventory/1"
#: The advisory lock of an output folder (``fcntl.flock``; holds the writer's pid and command line).
LOCK = ".vtcsuite.lock"
#: The lock name of datasets written before inventories: the suite's only inside a dataset folder
#: whose manifest proves itself (a user's own ``.lock`` elsewhere is never touched).
LEGACY_LOCK = ".lock"
#: The suite's temporaries: ``.NAME.XXXXXXXX.vtcsuite.tmp`` (see :func:`vtcsuite.fileio.atomic_path`).
TEMPORARY_PATTERN = re.compile(r"^\..+\.[A-Za-z0-9_]{8}" + re.escape(fileio.TMP_SUFFIX) + r"$")
#: Files an operating system's file browser drops into any folder; neither the user's work nor ours.
_IGNORED = {".DS_Store", "Thumbs.db"}


class ForeignFileError(VtcsuiteError):
    """A write or a removal would touch a file the suite did not write (exit 2 at the command line)."""


def is_suite_temporary(name: str) -> bool:
    """Whether a file name follows the suite's temporary pattern (:data:`TEMPORARY_PATTERN`)."""
    return bool(TEMPORARY_PATTERN.match(name))


# -- paths: relative, inside the root, through no symlink --------------------------------------------
def _safe_rel(rel) -> bool:
    """A relative path an inventory or a prover may name: no absolute path, no ``..`` or ``.`` part."""
    if not isinstance(rel, str) or not rel or "\\" in rel or "\0" in rel:
        return False
    p = Path(rel)
    return not p.is_absolute() and all(part not in ("..", ".", "") for part in p.parts)


def _is_plain(root: Path, rel: str, *, folder: bool = False) -> bool:
    """Whether ``root/rel`` is a regular file (a folder, with ``folder``) reached through no symlink below
    ``root``."""
    p = root
    for part in Path(rel).parts:
        p = p / part
        if p.is_symlink():
            return False
    return p.is_dir() if folder else p.is_file()


# -- provers: other layers vouch for files they can prove (a dataset's manifest and its frames) ---
_PROVERS: list[Callable[[Path], dict]] = []


def register_prover(fn: Callable[[Path], dict]) -> None:
    """Register ``fn(root) -> {relpath: (sha256, repairable)}``: the files under ``root`` it can prove the
    suite wrote, with the digest they had when written (``repairable``: a damaged copy is still at the
    suite's path, e.g. a dataset frame, which ``render`` re-renders in place; it is never *removed*
    unless its digest matches). Called by :mod:`vtcsuite.datasets` at import."""
    if fn not in _PROVERS:
        _PROVERS.append(fn)


def read_inventory(root) -> dict:
    """``{relpath: entry}`` of the inventory of ``root`` (replayed: later lines win, ``removed`` drops an
    entry, a torn last line of a killed writer is ignored, a path that is absolute or climbs out with
    ``..`` is ignored). An entry is ``{"size", "sha256"}``, or ``{"pending", "prev", "new"}`` for a
    file the suite was replacing when it stopped (either digest is the suite's). A symlinked inventory
    is no inventory."""
    path = Path(root) / INVENTORY
    files: dict = {}
    if path.is_symlink():
        return files
    try:
        data = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        return files
    for line in data.split(b"\n"):
        try:
            rec = json.loads(line)
        except (ValueError, RecursionError):
            continue  # a torn line of a killed writer, or the blank end
        if not isinstance(rec, dict) or not _safe_rel(rec.get("path")):
            continue
        rel = rec["path"]
        if rec.get("folder"):
            files.setdefault(_FOLDERS, set()).add(rel)
        elif rec.get("removed"):
            files.pop(rel, None)
        elif rec.get("pending"):
            files[rel] = {"pending": True, "prev": rec.get("prev"), "new": rec.get("new")}
            for k in ("append_from", "append_len"):
                if isinstance(rec.get(k), int) and not isinstance(rec[k], bool):
                    files[rel][k] = rec[k]
            for k in ("append_sha256", "append_b64"):
                if isinstance(rec.get(k), str):
                    files[rel][k] = rec[k]
        elif isinstance(rec.get("sha256"), str) and isinstance(rec.get("size"), int):
            files[rel] = {"size": rec["size"], "sha256": rec["sha256"]}
    return files


#: The key under which :func:`read_inventory` returns the folders the suite created (journal lines
#: ``{"folder": true}``: a folder made for a file whose first write was killed still holds only the
#: suite's temporary).
_FOLDERS = "\0folders"


def _self_governed(folder: Path) -> bool:
    """Whether ``folder`` is an output folder of its own: it has an inventory or a lock of its own, or is a
    dataset (a manifest that a prover reads)."""
    return any((folder / n).is_file() and not (folder / n).is_symlink() for n in (INVENTORY, LOCK, "manifest.json"))


def _proven(root: Path) -> dict:
    out = {}
    for prover in _PROVERS:
        for rel, (sha, repairable) in prover(root).items():
            if _safe_rel(rel):
                out[rel] = {"proven": sha, "repairable": bool(repairable)}
    return out


def _owned(root: Path) -> tuple[dict, set, bool]:
    """``(owned, folders, proven_any)`` of ``root``: the inventory's entries (marked ``repairable`` where a
    prover says so) merged with the provers' (``{"proven": sha256}``), the folders the inventory names, and
    whether a prover vouched for anything. The inventory is read and the provers run once."""
    owned = read_inventory(root)
    folders = owned.pop(_FOLDERS, set())
    proven = _proven(root)
    for rel, e in proven.items():
        owned[rel] = {**owned[rel], "repairable": e["repairable"]} if rel in owned else e
    return owned, folders, bool(proven)


def owned_files(root) -> dict:
    """Every file under ``root`` the suite can prove it wrote, ``{relpath: entry}``: the inventory's
    entries (marked ``repairable`` where a prover says so), then the provers' (``{"proven": sha256}``)."""
    return _owned(Path(root))[0]


def _entry_matches(root: Path, rel: str, entry: dict, *, repair: bool = False, sha: str | None = None) -> bool:
    """Whether ``root/rel`` is still what the suite wrote: a regular file reached through no symlink whose
    digest is the entry's (a ``pending`` one: its previous or its new digest). With ``repair``, a
    ``repairable`` path (a dataset frame) matches whatever it holds: the suite may write it again.
    ``sha``: the file's digest when the caller has it already."""
    if not _is_plain(root, rel):
        return False
    if repair and entry.get("repairable"):
        return True
    path = root / rel
    if "size" in entry and not entry.get("pending"):
        try:
            if path.stat().st_size != entry["size"]:
                return False
        except OSError:
            return False
    sha = sha or fileio.sha256_file(path)
    if entry.get("pending"):
        return sha in {entry.get("prev"), entry.get("new")} - {None} or _torn_append(path, entry)
    if "proven" in entry:
        return entry["proven"] is not None and sha == entry["proven"]
    return sha == entry["sha256"]


#: An append up to this many bytes journals its bytes (base64) in its pending line, so that a torn tail
#: is checked byte for byte as a prefix of them; a longer one journals its length and digest only.
APPEND_BYTES_JOURNALED = 4096


def _append_line(prev: str, new: str, size: int, data: bytes) -> dict:
    """The pending inventory line of an append of ``data`` to a file of ``size`` bytes and digest ``prev``."""
    rec = {"pending": True, "prev": prev, "new": new, "append_from": int(size), "append_len": len(data),
           "append_sha256": hashlib.sha256(data).hexdigest()}
    if len(data) <= APPEND_BYTES_JOURNALED:
        rec["append_b64"] = base64.b64encode(data).decode("ascii")
    return rec


_APPEND_KEYS = ("append_from", "append_len", "append_sha256", "append_b64")


def _torn_append(path: Path, entry: dict) -> bool:
    """Whether ``path`` is a suite file whose last append was cut short (a ``pending`` entry with
    ``append_from`` and ``append_len``, see :class:`AppendFile`): its first ``append_from`` bytes are
    what the suite had written before (digest ``prev``), and what follows is no longer than the append
    and a prefix of its bytes (checked byte for byte where the line holds them, ``append_b64``; for a
    longer append only a tail of its full length and digest, ``append_sha256``, is accepted before a
    prefix of unknown bytes). A line without the append's length (an older inventory) accepts nothing:
    a tail a user appended is the user's."""
    n, prev, length = entry.get("append_from"), entry.get("prev"), entry.get("append_len")
    if not isinstance(n, int) or not isinstance(prev, str) or not isinstance(length, int) or n < 0 or length < 0:
        return False
    appended = None
    if isinstance(entry.get("append_b64"), str):
        try:
            appended = base64.b64decode(entry["append_b64"], validate=True)
        except ValueError:
            return False
        if len(appended) != length:
            return False
    try:
        size = path.stat().st_size
        if not n <= size <= n + length:
            return False
        h = hashlib.sha256()
        with open(path, "rb") as f:
            left = n
            while left:
                chunk = f.read(min(left, 1 << 20))
                if not chunk:
                    return False
                h.update(chunk)
                left -= len(chunk)
            if h.hexdigest() != prev:
                return False
            tail = f.read(length + 1)
    except OSError:
        return False
    if len(tail) != size - n:
        return False
    if appended is not None:
        return appended[:len(tail)] == tail
    if len(tail) == length:
        return hashlib.sha256(tail).hexdigest() == entry.get("append_sha256")
    return False  # a partial tail of an append whose bytes the line does not hold: not provably the suite's


def foreign_files(root, *, check_content: bool = True) -> list[Path]:
    """The files, symlinks and special files under ``root`` the suite did not write, sorted (paths below
    ``root`` as given; a suite file changed since it was written counts as foreign, a dataset frame
    listed by its manifest does not: ``render`` repairs it). Reads only; follows no symlink below
    ``root`` (a symlinked ``root`` is read where it points); a sub-folder that is an output folder of its
    own is judged by its own inventory."""
    root = Path(root)
    real = Path(os.path.realpath(root))
    if not real.is_dir():
        return []
    out: list[Path] = []
    _scan(real, out, check_content)
    return sorted(root / p.relative_to(real) for p in out)


def _suite_dirs(root: Path, owned: dict, folders) -> set:
    dirs = {root}
    for rel in [*owned, *folders]:
        p = root / rel
        dirs.update(q for q in [p, *p.parents] if q == root or root in q.parents)
    return dirs


def _scan(root: Path, out: list, check_content: bool) -> None:
    owned, folders, legacy_lock_ok = _owned(root)  # legacy .lock: a dataset whose manifest proves itself
    suite_dirs = _suite_dirs(root, owned, folders)
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        keep = []
        for name in sorted(dirnames):
            sub = d / name
            if sub.is_symlink():
                out.append(sub)  # a link is the user's; never followed
            elif _self_governed(sub):
                _scan(sub, out, check_content)  # a dataset (or other output) inside: its own inventory rules
            else:
                keep.append(name)
        dirnames[:] = keep
        for name in sorted(filenames):
            p = d / name
            rel = str(p.relative_to(root))
            plain = p.is_file() and not p.is_symlink()
            if name in _IGNORED and plain:
                continue
            if d == root and name in (INVENTORY, LOCK) and plain:
                continue
            if d == root and name == LEGACY_LOCK and legacy_lock_ok and plain:
                continue
            if d in suite_dirs and is_suite_temporary(name) and plain:
                continue
            e = owned.get(rel)
            if e is not None and plain and (not check_content or _entry_matches(root, rel, e, repair=True)):
                continue
            out.append(p)


def stale_temporaries(root) -> list[Path]:
    """The suite's temporaries (:data:`TEMPORARY_PATTERN`) left by killed writes in the folders of
    ``root`` the suite writes (the root, the folders of its files and those it created; not a sub-folder
    that is an output folder of its own), sorted. A user's ``*.tmp`` file never matches."""
    root = Path(root)
    if not root.is_dir():
        return []
    owned, folders, _ = _owned(root)
    found = []
    for d in sorted(_suite_dirs(root, owned, folders)):
        if d != root and (_self_governed(d) or not _is_plain(root, str(d.relative_to(root)), folder=True)):
            continue
        try:
            names = os.listdir(d)
        except OSError:
            continue
        for name in names:
            p = d / name
            if is_suite_temporary(name) and p.is_file() and not p.is_symlink():
                found.append(p)
    return sorted(found)


def remove_stale_temporaries(root) -> list[Path]:
    """Remove :func:`stale_temporaries` of ``root`` (call it holding the folder's lock); returns them."""
    gone = []
    for p in stale_temporaries(root):
        p.unlink(missing_ok=True)
        gone.append(p)
    return gone


def _resolved(p) -> Path:
    return Path(os.path.realpath(p))


def check_not_inside_inputs(out, inputs, *, option: str = "--out", allow_containing: bool = False) -> None:
    """Refuse (``UsageError``) an output folder that is, contains or lies inside one of ``inputs``
    (``(option, path)`` pairs of the command's input datasets), after resolving symlinks. With
    ``allow_containing``, a folder that holds an input dataset (a dataset the same command made inside its
    output folder, which its own inventory governs) is accepted."""
    o = _resolved(out)
    for in_option, path in inputs:
        if path is None:
            continue
        i = _resolved(path)
        if o == i:
            raise UsageError(f"{option} {str(out)!r} is the input dataset {in_option} {str(path)!r}; choose another folder")
        if i in o.parents:
            raise UsageError(f"{option} {str(out)!r} lies inside the input dataset {in_option} {str(path)!r}; "
                             "writing there would damage it: choose a folder outside it")
        if o in i.parents and not allow_containing:
            raise UsageError(f"{option} {str(out)!r} contains the input dataset {in_option} {str(path)!r}; choose a "
                             "folder that does not hold it")


# -- the lock -------------------------------------------------------------------------------------
def lock_holder(root) -> str:
    """Who holds (or last held) the lock of ``root``: ``pid N (command line)``."""
    try:
        lines = (Path(root) / LOCK).read_text(errors="replace").splitlines()
    except OSError:
        lines = []
    if lines and lines[0].strip().isdigit():
        cmd = lines[1].strip() if len(lines) > 1 else "?"
        return f"pid {lines[0].strip()} ({cmd[:200]})"
    return "another process (pid not yet recorded)"


def _locked_message(root: Path, error_type) -> VtcsuiteError:
    return error_type(f"{root} is being written by {lock_holder(root)}; wait for that job to end, or use another "
                      "--out")


def check_not_locked(root, *, error_type=UsageError) -> None:
    """Raise ``error_type`` naming the holder when another job holds the lock of ``root`` (no write)."""
    root = Path(root)
    try:
        fd = os.open(root / LOCK, os.O_RDONLY)
    except (FileNotFoundError, NotADirectoryError):
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _locked_message(root, error_type) from None
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


# -- the output folder ----------------------------------------------------------------------------
class OutputFolder:
    """An output folder while a command writes it: its lock, its inventory journal, the write guard.

    Use :func:`output_folder` (a context manager). Every atomic write of the suite
    (:func:`vtcsuite.fileio.commit_atomic`) under ``root`` while it is open calls :meth:`guard` and
    :meth:`record`; :meth:`remove_owned` removes only inventoried files that are unchanged.
    """

    def __init__(self, root: Path, *, parent: "OutputFolder | None" = None):
        self.root = root
        self.parent = parent
        self._fd_lock: int | None = None
        self._fd_journal: int | None = None
        self._files: dict = {}
        self._folders: set = set()
        self._created_lock = self._created_inventory = False
        self._writes = 0
        self.kept: list[Path] = []

    # the inventory ------------------------------------------------------------------------------
    def _top(self) -> "OutputFolder":
        return self.parent._top() if self.parent is not None else self

    def _rel(self, path: Path) -> str:
        return str(Path(os.path.abspath(path)).relative_to(self._top().root))

    def _append(self, rec: dict) -> None:
        top = self._top()
        line = (json.dumps(rec, sort_keys=True) + "\n").encode()
        os.write(top._fd_journal, line)

    def note_folder(self, folder) -> None:
        """Journal a folder the suite is about to create a file in (before its first temporary), so that a
        write killed there leaves a temporary the next run recognises as the suite's."""
        top = self._top()
        try:
            rel = self._rel(folder)
        except ValueError:
            return
        if rel != "." and rel not in top._folders:
            top._folders.add(rel)
            self._append({"path": rel, "folder": True})

    def _why_not(self, path: Path, rel: str, *, repair: bool, sha: str | None = None) -> str | None:
        """Why the suite may not replace (``repair``) or remove the file at ``path``; None when it may."""
        top = self._top()
        p = top.root
        for part in Path(rel).parts:
            p = p / part
            if p.is_symlink():
                return "is a symlink" if p == path else f"lies below a symlink ({p})"
        if not path.exists():
            return None
        if not path.is_file():
            return "is not a regular file"
        e = top._files.get(rel)
        if e is None:
            return "was not written by the suite"
        if not _entry_matches(top.root, rel, e, repair=repair, sha=sha):
            return "changed since the suite wrote it"
        return None

    def owns(self, path) -> bool:
        """Whether the suite may replace the file at ``path`` (absent counts as free)."""
        path = Path(os.path.abspath(path))
        return self._why_not(path, self._rel(path), repair=True) is None

    def guard(self, path, new_sha256: str | None = None) -> None:
        """Before replacing ``path`` with a file of digest ``new_sha256``: refuse a file the suite did not
        write; journal the intent (the previous and the new digest, either of which is the suite's if the
        process dies before :meth:`record`)."""
        path = Path(os.path.abspath(path))
        rel = self._rel(path)
        prev = fileio.sha256_file(path) if path.is_file() and not path.is_symlink() else None
        why = self._why_not(path, rel, repair=True, sha=prev)
        if why:
            raise ForeignFileError(f"{path} {why}; refusing to replace it (move it away, or choose another --out)")
        top = self._top()
        top._writes += 1
        top._files[rel] = {"pending": True, "prev": prev, "new": new_sha256,
                           **({"repairable": True} if top._files.get(rel, {}).get("repairable") else {})}
        self._append({"path": rel, "pending": True, "prev": prev, "new": new_sha256})

    def record(self, path, sha256: str, size: int) -> None:
        """After ``path`` was written: journal its size and digest."""
        rel = self._rel(path)
        top = self._top()
        e = {"size": int(size), "sha256": sha256}
        if top._files.get(rel, {}).get("repairable"):
            e["repairable"] = True
        top._files[rel] = e
        self._append({"path": rel, "size": int(size), "sha256": sha256})

    def open_append(self, path) -> "AppendFile":
        """Open the suite's append-only file at ``path`` (created if absent) for :meth:`AppendFile.append`:
        a journal written line by line, whose inventory entry follows each append in O(1) (see
        :class:`AppendFile`). A file there that the suite did not write is refused (:class:`ForeignFileError`)."""
        return AppendFile(self, Path(os.path.abspath(path)))

    def remove_owned(self, paths=None) -> list[Path]:
        """Remove the suite's files under this folder (or those of ``paths``) that are still what it
        wrote (digest checked; a changed file, even a dataset frame, is kept and listed in :attr:`kept`).
        Empties folders left empty. Returns the removed paths."""
        top = self._top()
        here = Path(os.path.abspath(self.root))
        gone = []
        for trel, e in sorted(top._files.items()):
            p = top.root / trel
            if not (p == here or here in p.parents):
                continue
            if paths is not None and p not in paths:
                continue
            if not p.exists() and not p.is_symlink():
                continue
            if self._why_not(p, trel, repair=False) is not None:
                self.kept.append(p)
                continue
            p.unlink()
            gone.append(p)
            del top._files[trel]
            self._append({"path": trel, "removed": True})
        for d in sorted({q.parent for q in gone}, key=lambda q: -len(q.parts)):
            while d != here and here in d.parents:
                try:
                    d.rmdir()  # only when empty: a user's file inside keeps it
                except OSError:
                    break
                d = d.parent
        return gone

    # open / close -------------------------------------------------------------------------------
    def _open(self, *, lock: bool, error_type=UsageError) -> None:
        root = self.root
        root.mkdir(parents=True, exist_ok=True)
        for name in (LOCK, INVENTORY):
            if (root / name).is_symlink() or ((root / name).exists() and not (root / name).is_file()):
                raise error_type(f"{root / name} is not a regular file (a symlink?); the suite will not write "
                                 "through it: move it away")
        if lock:
            try:
                fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666)
                created = True
            except FileExistsError:
                fd = os.open(root / LOCK, os.O_RDWR | os.O_NOFOLLOW)
                created = False
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise _locked_message(root, error_type) from None
            self._fd_lock, self._created_lock = fd, created
            os.ftruncate(fd, 0)
            cmd = shlex.join(getattr(sys, "orig_argv", sys.argv)).replace("\n", "\\n")
            os.write(fd, f"{os.getpid()}\n{cmd}\n".encode())
        self._created_inventory = not (root / INVENTORY).exists()
        self._files, folders, _ = _owned(root)
        self._folders = set(folders)
        self._compact()
        self._fd_journal = os.open(root / INVENTORY, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW)

    def _compact(self) -> None:
        """Rewrite the inventory as one sorted line per file that is still there and still the suite's
        (drops ``removed`` and absent files; a proven file enters with its proven digest if it has it)."""
        lines = [json.dumps({"format": INVENTORY_FORMAT}, sort_keys=True)]
        root = self.root
        for rel in sorted(self._files):
            e = self._files[rel]
            rep = {"repairable": True} if e.get("repairable") else {}
            if not _is_plain(root, rel):
                if "proven" not in e:
                    del self._files[rel]
                continue
            if "proven" in e:
                if e["proven"] is None or fileio.sha256_file(root / rel) != e["proven"]:
                    continue  # kept in memory (a damaged frame stays repairable) but not recorded as the suite's
                e = {"size": (root / rel).stat().st_size, "sha256": e["proven"], **rep}
                self._files[rel] = e
            if e.get("pending"):
                line = {"pending": True, "prev": e.get("prev"), "new": e.get("new"),
                        **{k: e[k] for k in _APPEND_KEYS if k in e}}
            else:
                line = {"size": e["size"], "sha256": e["sha256"]}
            lines.append(json.dumps({"path": rel, **line}, sort_keys=True))
        inside = {str(p) for rel in self._files for p in Path(rel).parents}
        for rel in sorted(self._folders):
            # only a folder that holds a temporary of a write that died there needs its line
            if rel not in inside and _is_plain(root, rel, folder=True) and any(
                    is_suite_temporary(n) for n in os.listdir(root / rel)):
                lines.append(json.dumps({"path": rel, "folder": True}, sort_keys=True))
        data = ("\n".join(lines) + "\n").encode()
        path = root / INVENTORY
        try:
            if path.read_bytes() == data:
                return
        except OSError:
            pass
        tmp = fileio.atomic_path(path, note=False)
        try:
            tmp.write_bytes(data)
            fileio.commit_atomic(tmp, path, guarded=False)
        finally:
            tmp.unlink(missing_ok=True)

    def _settle_pending(self) -> None:
        """A file still ``pending`` when the command ends was being written when it stopped: it is the
        suite's if it holds the previous or the new digest, else (changed since) it is no longer listed."""
        for rel, e in list(self._files.items()):
            if not e.get("pending"):
                continue
            p = self.root / rel
            sha = fileio.sha256_file(p) if _is_plain(self.root, rel) else None
            if sha is not None and (sha in {e.get("prev"), e.get("new")} or _torn_append(p, e)):
                self._files[rel] = {"size": p.stat().st_size, "sha256": sha,
                                    **({"repairable": True} if e.get("repairable") else {})}
            else:
                del self._files[rel]

    def _close(self, *, undo: bool = False) -> None:
        """End the command: settle and compact the journal, release the lock. With ``undo`` (the command
        failed before writing anything), remove the lock and inventory this open created instead."""
        if self._fd_journal is not None:
            os.close(self._fd_journal)
            self._fd_journal = None
            if undo and self._created_inventory:
                (self.root / INVENTORY).unlink(missing_ok=True)
            else:
                self._settle_pending()
                self._compact()
        if self._fd_lock is not None:
            if undo and self._created_lock:
                (self.root / LOCK).unlink(missing_ok=True)  # still held: no second writer holds this file
            os.close(self._fd_lock)  # releases the lock; a kept file is not unlinked (a second writer races it)
            self._fd_lock = None


_EMPTY_SHA256 = hashlib.sha256(b"").hexdigest()


class AppendFile:
    """A file the suite writes by appending (a dataset's frame journal), inside an open :class:`OutputFolder`.

    Each :meth:`append` costs O(size of the append), whatever the file's length: the running SHA-256 of the
    whole file is kept in memory (``hashlib``'s ``copy``), so the inventory is told the file's new size and
    digest without reading it again. Before the bytes go out, the inventory journals a ``pending`` line with
    ``append_from`` (the size before), ``append_len`` and the digest of the appended bytes (and the bytes
    themselves, base64, up to :data:`APPEND_BYTES_JOURNALED`), and the digest before and after; a process
    killed in the middle of an append leaves a file whose first ``append_from`` bytes hash to the digest
    before, followed by a prefix of the append, which the inventory accepts as the suite's
    (:func:`_torn_append`): a torn last line is the suite's to repair or remove; a user's edit of the
    earlier bytes, or bytes a user appended after the torn line, are not. Every append is fsynced before it returns.
    """

    def __init__(self, folder: OutputFolder, path: Path):
        self.folder = folder
        self.path = path
        top = folder._top()
        rel = folder._rel(path)
        why = folder._why_not(path, rel, repair=False)
        if why:
            raise ForeignFileError(f"{path} {why}; refusing to append to it (move it away, or choose another --out)")
        h = hashlib.sha256()
        size = 0
        if path.exists():
            with open(path, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
                    size += len(chunk)
        else:
            top._writes += 1
            top._files[rel] = {"pending": True, "prev": None, "new": _EMPTY_SHA256}
            folder._append({"path": rel, "pending": True, "prev": None, "new": _EMPTY_SHA256})
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)  # the umask applies
        self._hash, self.size = h, size
        if size == 0:
            folder.record(path, _EMPTY_SHA256, 0)

    def append(self, data: bytes, *, midway=None) -> str:
        """Append ``data``, fsync, record the file's new size and digest; returns the digest. ``midway()``,
        when given, runs after the first half of ``data`` is written (a test hook: a torn append)."""
        if self._fd is None:
            raise ValueError(f"{self.path}: closed")
        top = self.folder._top()
        rel = self.folder._rel(self.path)
        prev = self._hash.hexdigest()
        h = self._hash.copy()
        h.update(data)
        new = h.hexdigest()
        top._writes += 1
        rec = _append_line(prev, new, self.size, bytes(data))
        top._files[rel] = rec
        self.folder._append({"path": rel, **rec})
        view = memoryview(data)
        half = len(data) // 2 if midway is not None else len(data)
        for part in (view[:half], view[half:]):
            while part:
                n = os.write(self._fd, part)
                part = part[n:]
            if midway is not None and half:
                os.fsync(self._fd)
                midway()
                midway = None
        os.fsync(self._fd)
        self._hash, self.size = h, self.size + len(data)
        self.folder.record(self.path, new, self.size)
        return new

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def preflight(root, *, overwrite: bool = False, inputs=(), option: str = "--out", joined: bool = False,
              error_type=UsageError, allow_containing: bool = False) -> list[Path]:
    """Every check of an output folder that needs no write: not a file nor below one, writable, not
    locked by another job, not an input dataset (nor inside or around one), and holding no file the
    suite did not write unless ``overwrite`` (then those are returned: they will be kept).
    Raises ``error_type`` (default ``UsageError``) naming the first foreign file."""
    root = Path(root)
    problem = fileio.output_folder_problem(root)
    if problem:
        raise error_type(f"{option} {str(root)!r} {problem}")
    try:
        check_not_inside_inputs(root, inputs, option=option, allow_containing=allow_containing)
    except UsageError as exc:
        raise error_type(str(exc)) from None
    if not root.is_dir():
        return []
    if joined:
        return []  # part of an output folder this command already checked and holds
    check_not_locked(root, error_type=error_type)
    foreign = foreign_files(root)
    if foreign and not overwrite:
        first = foreign[0]
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        raise error_type(f"{option} {str(root)!r} holds files the suite did not write, e.g. "
                         f"{str(first.relative_to(root))!r}{more}; refusing to write there: use an empty or new folder, "
                         "or --overwrite (which keeps them and replaces only the suite's own files)")
    return foreign


@contextlib.contextmanager
def output_folder(root, *, overwrite: bool = False, inputs=(), option: str = "--out", lock: bool = True,
                  independent: bool = False, stream=None, error_type=UsageError,
                  allow_containing: bool = False) -> Iterator[OutputFolder]:
    """Open ``root`` as an output folder for the body (see the module docstring); creates it.

    Runs :func:`preflight`, takes the lock (unless ``lock=False``), loads the inventory and guards every
    suite write under ``root``. A folder inside an output folder already open in this process joins
    it (same inventory and lock) unless ``independent`` (a dataset: it keeps an inventory of its own, so it
    stays valid when moved). With ``overwrite``, the user's files found are kept and one line
    on ``stream`` (default stderr) says so. On exit the inventory is compacted.
    """
    root = Path(os.path.abspath(root))
    parent = None if independent else fileio.active_output_for(root)
    foreign = preflight(root, overwrite=overwrite, inputs=inputs, option=option, joined=parent is not None,
                        error_type=error_type, allow_containing=allow_containing)
    if foreign:
        first = foreign[0]
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        print(f"note: kept {len(foreign)} file(s) in {root} that the suite did not write ({first.relative_to(root)}"
              f"{more}); only the suite's own files are replaced", file=stream or sys.stderr, flush=True)
    f = OutputFolder(root, parent=parent)
    f.kept = list(foreign)
    created = [q for q in [root, *root.parents] if not q.exists()]  # the folders this open creates
    if parent is not None:
        root.mkdir(parents=True, exist_ok=True)
        try:
            yield f
        except BaseException:
            _remove_created(created)
            raise
        return
    ok = False
    opened = False
    try:
        f._open(lock=lock, error_type=error_type)
        opened = True
        fileio.push_active_output(f)
        try:
            yield f
            ok = True
        finally:
            fileio.pop_active_output(f)
    finally:
        undo = opened and not ok and f._writes == 0
        f._close(undo=undo)
        if undo:  # a command that failed before its first write leaves no folder behind
            _remove_created(created)


def _remove_created(created: list) -> None:
    """Remove the folders an open created (innermost first) while they are empty."""
    for d in created:
        try:
            d.rmdir()
        except OSError:
            return  # not empty: something else is there now
