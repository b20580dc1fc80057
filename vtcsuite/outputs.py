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

import contextlib
import fcntl
import json
import os
import re
import shlex
import sys
from pathlib import Path
from typing import Callable, Iterator

from vtcsuite import fileio
from vtcsuite.errors import UsageError, VtcsuiteError

__all__ = ["INVENTORY", "INVENTORY_FORMAT", "LOCK", "LEGACY_LOCK", "ForeignFileError", "OutputFolder",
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


# -- provers: other layers vouch for files they can prove (a dataset's manifest and its frames) ---
_PROVERS: list[Callable[[Path], dict]] = []


def register_prover(fn: Callable[[Path], dict]) -> None:
    """Register ``fn(root) -> {relpath: sha256 or None}``: the files under ``root`` it can prove the
    suite wrote (``None``: proven whatever the content, e.g. a frame listed by a self-proving manifest,
    which ``render`` repairs when damaged). Called by :mod:`vtcsuite.datasets` at import."""
    if fn not in _PROVERS:
        _PROVERS.append(fn)


def read_inventory(root) -> dict:
    """``{relpath: {"size", "sha256"} | {"pending": True}}`` of the inventory of ``root`` (replayed:
    later lines win, ``removed`` drops an entry, a torn last line of a killed writer is ignored)."""
    path = Path(root) / INVENTORY
    files: dict = {}
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return files
    for line in data.split(b"\n"):
        try:
            rec = json.loads(line)
        except (ValueError, RecursionError):
            continue  # a torn line of a killed writer, or the blank end
        if not isinstance(rec, dict) or not isinstance(rec.get("path"), str):
            continue
        rel = rec["path"]
        if rec.get("removed"):
            files.pop(rel, None)
        elif rec.get("pending"):
            files[rel] = {"pending": True}
        elif isinstance(rec.get("sha256"), str) and isinstance(rec.get("size"), int):
            files[rel] = {"size": rec["size"], "sha256": rec["sha256"]}
    return files


def _self_governed(folder: Path) -> bool:
    """Whether ``folder`` has an inventory of its own (or is a dataset: a manifest that a prover reads)."""
    return (folder / INVENTORY).is_file() or (folder / "manifest.json").is_file()


def owned_files(root) -> dict:
    """Every file under ``root`` the suite can prove it wrote (its inventory, then the provers):
    ``{relpath: entry}``, an entry being an inventory record or ``{"proven": sha256 or None}``."""
    root = Path(root)
    owned = {rel: e for rel, e in read_inventory(root).items()}
    for prover in _PROVERS:
        for rel, sha in prover(root).items():
            if sha is None:  # proven whatever its content (a dataset's frame: damage is repaired, not kept)
                owned[rel] = {**owned[rel], "any": True} if rel in owned else {"proven": None}
            else:
                owned.setdefault(rel, {"proven": sha})
    return owned


def _entry_matches(path: Path, entry: dict) -> bool:
    """Whether the file at ``path`` is still what the suite wrote (``pending`` and ``proven=None``
    entries match whatever is there)."""
    if entry.get("pending") or entry.get("any"):
        return True
    if "proven" in entry:
        return entry["proven"] is None or fileio.sha256_file(path) == entry["proven"]
    try:
        if path.stat().st_size != entry["size"]:
            return False
    except OSError:
        return False
    return fileio.sha256_file(path) == entry["sha256"]


def foreign_files(root, *, check_content: bool = True) -> list[Path]:
    """The files, symlinks and special files under ``root`` the suite did not write, sorted (absolute
    paths; a suite file changed since it was written counts as foreign). Reads only; follows no
    symlink; a sub-folder with an inventory of its own is judged by it."""
    root = Path(root)
    if not root.is_dir() or root.is_symlink():
        return []
    out: list[Path] = []
    _scan(root, out, check_content)
    return sorted(out)


def _scan(root: Path, out: list, check_content: bool) -> None:
    owned = owned_files(root)
    legacy_lock_ok = any("proven" in e for e in owned.values())
    suite_dirs = {"."} | {str(Path(rel).parent) for rel in owned} | {
        str(p) for rel in owned for p in Path(rel).parents}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        rel_dir = "." if d == root else str(d.relative_to(root))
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
            if name in _IGNORED and not p.is_symlink():
                continue
            if d == root and name in (INVENTORY, LOCK):
                continue
            if d == root and name == LEGACY_LOCK and legacy_lock_ok:
                continue
            if rel_dir in suite_dirs and is_suite_temporary(name) and p.is_file() and not p.is_symlink():
                continue
            e = owned.get(rel)
            if e is not None and not p.is_symlink() and p.is_file():
                if not check_content or _entry_matches(p, e):
                    continue
            out.append(p)


def stale_temporaries(root) -> list[Path]:
    """The suite's temporaries (:data:`TEMPORARY_PATTERN`) left by killed writes in the folders of
    ``root`` the suite writes (the root and the folders of its files; not a sub-folder with an
    inventory of its own), sorted. A user's ``*.tmp`` file never matches."""
    root = Path(root)
    if not root.is_dir():
        return []
    owned = owned_files(root)
    suite_dirs = {root} | {(root / rel).parent for rel in owned}
    found = []
    for d in sorted(suite_dirs):
        if d != root and (_self_governed(d) or d.is_symlink()):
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


def check_not_inside_inputs(out, inputs, *, option: str = "--out") -> None:
    """Refuse (``UsageError``) an output folder that is, contains or lies inside one of ``inputs``
    (``(option, path)`` pairs of the command's input datasets), after resolving symlinks."""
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
        if o in i.parents:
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
    :meth:`record`; :meth:`remove_owned` removes only inventoried files.
    """

    def __init__(self, root: Path, *, parent: "OutputFolder | None" = None):
        self.root = root
        self.parent = parent
        self._fd_lock: int | None = None
        self._fd_journal: int | None = None
        self._files: dict = {}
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

    def owns(self, path) -> bool:
        """Whether the suite may replace or remove the file at ``path`` (absent counts as free)."""
        path = Path(path)
        if not path.exists() and not path.is_symlink():
            return True
        if path.is_symlink() or not path.is_file():
            return False
        top = self._top()
        rel = self._rel(path)
        e = top._files.get(rel)
        return e is not None and _entry_matches(path, e)

    def guard(self, path) -> None:
        """Before replacing ``path``: refuse a file the suite did not write; journal the intent."""
        path = Path(os.path.abspath(path))
        if not self.owns(path):
            what = ("is a symlink" if path.is_symlink() else "is not a regular file" if not path.is_file() else
                    "changed since the suite wrote it" if self._rel(path) in self._top()._files else
                    "was not written by the suite")
            raise ForeignFileError(f"{path} {what}; refusing to replace it (move it away, or choose another --out)")
        rel = self._rel(path)
        top = self._top()
        if top._files.get(rel, {}).get("pending"):
            return
        top._files[rel] = {"pending": True}
        self._append({"path": rel, "pending": True})

    def record(self, path, sha256: str, size: int) -> None:
        """After ``path`` was written: journal its size and digest."""
        rel = self._rel(path)
        e = {"size": int(size), "sha256": sha256}
        self._top()._files[rel] = e
        self._append({"path": rel, **e})

    def remove_owned(self, paths=None) -> list[Path]:
        """Remove the suite's files under this folder (or those of ``paths``) that are still what it
        wrote; others are kept (:attr:`kept`). Empties suite folders left empty. Returns the removed."""
        top = self._top()
        here = Path(os.path.abspath(self.root))
        owned = owned_files(here) if self.parent is None else {}
        owned.update({str(Path(top.root, r).relative_to(here)): e for r, e in top._files.items()
                      if Path(top.root, r).is_relative_to(here)})
        gone = []
        for rel, e in sorted(owned.items()):
            p = here / rel
            if paths is not None and p not in paths:
                continue
            if not p.is_file() or p.is_symlink():
                continue
            if not _entry_matches(p, e):
                self.kept.append(p)
                continue
            p.unlink()
            gone.append(p)
            trel = self._rel(p)
            if trel in top._files:
                del top._files[trel]
                self._append({"path": trel, "removed": True})
        for d in sorted({q.parent for q in gone}, key=lambda q: -len(q.parts)):
            while d != here and d.is_relative_to(here):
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
        if lock:
            fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise _locked_message(root, error_type) from None
            os.ftruncate(fd, 0)
            cmd = shlex.join(getattr(sys, "orig_argv", sys.argv)).replace("\n", "\\n")
            os.write(fd, f"{os.getpid()}\n{cmd}\n".encode())
            self._fd_lock = fd
        self._files = {rel: e for rel, e in read_inventory(root).items()}
        for rel, e in owned_files(root).items():
            if e.get("any") or "proven" in e:
                self._files[rel] = e
        self._compact()
        self._fd_journal = os.open(root / INVENTORY, os.O_WRONLY | os.O_APPEND)

    def _compact(self) -> None:
        """Rewrite the inventory as one sorted line per file (drops ``removed`` and absent files)."""
        lines = [json.dumps({"format": INVENTORY_FORMAT}, sort_keys=True)]
        for rel in sorted(self._files):
            e = self._files[rel]
            p = self.root / rel
            if "proven" in e:
                if not p.is_file():
                    continue
                e = {"size": p.stat().st_size, "sha256": fileio.sha256_file(p)} if e["proven"] is None else \
                    {"size": p.stat().st_size, "sha256": e["proven"]}
                self._files[rel] = e
            elif e.get("pending"):
                if not p.is_file():
                    del self._files[rel]
                    continue
                e = {"pending": True}
            elif not p.is_file():
                del self._files[rel]
                continue
            lines.append(json.dumps({"path": rel, **{k: v for k, v in e.items() if k != "any"}}, sort_keys=True))
        data = ("\n".join(lines) + "\n").encode()
        path = self.root / INVENTORY
        try:
            if path.read_bytes() == data:
                return
        except OSError:
            pass
        tmp = fileio.atomic_path(path)
        try:
            tmp.write_bytes(data)
            fileio.commit_atomic(tmp, path, guarded=False)
        finally:
            tmp.unlink(missing_ok=True)

    def _close(self) -> None:
        if self._fd_journal is not None:
            os.close(self._fd_journal)
            self._fd_journal = None
            # pending entries of finished writes are resolved: a file still pending was being written when
            # an error stopped the command; its content is the suite's either way
            for rel, e in list(self._files.items()):
                p = self.root / rel
                if e.get("pending") and p.is_file():
                    self._files[rel] = {"size": p.stat().st_size, "sha256": fileio.sha256_file(p)}
            self._compact()
        if self._fd_lock is not None:
            os.close(self._fd_lock)  # releases the lock; the file is kept (unlinking races a second writer)
            self._fd_lock = None


def preflight(root, *, overwrite: bool = False, inputs=(), option: str = "--out", joined: bool = False,
              error_type=UsageError) -> list[Path]:
    """Every check of an output folder that needs no write: not a file nor below one, writable, not
    locked by another job, not an input dataset (nor inside or around one), and holding no file the
    suite did not write unless ``overwrite`` (then those are returned: they will be kept).
    Raises ``error_type`` (default ``UsageError``) naming the first foreign file."""
    root = Path(root)
    problem = fileio.output_folder_problem(root)
    if problem:
        raise error_type(f"{option} {str(root)!r} {problem}")
    try:
        check_not_inside_inputs(root, inputs, option=option)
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
                  independent: bool = False, stream=None, error_type=UsageError) -> Iterator[OutputFolder]:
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
                        error_type=error_type)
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
            _remove_created(created, [])
            raise
        return
    ok = False
    try:
        f._open(lock=lock, error_type=error_type)
        fileio.push_active_output(f)
        try:
            yield f
            ok = True
        finally:
            fileio.pop_active_output(f)
    finally:
        wrote = bool(f._files)
        f._close()
        if not ok and not wrote:  # a command that failed before its first write leaves no folder behind
            _remove_created(created, [root / INVENTORY, root / LOCK])


def _remove_created(created: list, ours: list) -> None:
    """Remove the folders an open created (innermost first) when they hold nothing but ``ours``."""
    if not created:
        return
    for p in ours:
        try:
            p.unlink()
        except OSError:
            pass
    for d in created:
        try:
            d.rmdir()
        except OSError:
            return  # not empty: something else is there now
