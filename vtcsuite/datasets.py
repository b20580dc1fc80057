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

The frame index while a job writes (:class:`FrameIndex`). Each committed frame is one line appended
to the journal ``DIR/frames.jsonl`` (its manifest entry and the SHA-256 of the line), fsynced after
the frame's EXR is renamed into place; ``manifest.json`` is rewritten only at checkpoints (once the
frames committed since the last one reach a quarter of those it lists, or a minute has passed) and
at the end, when the journal is removed. Over a run that is O(n) bytes (the whole manifest after
every frame was O(n^2): 130 MB a frame at 100,000 frames). An append-only journal rather than an
embedded database (``sqlite3``): the manifest stays the one record readers read (the journal only
bridges a run's last checkpoint and a kill), an append is one ``write`` + ``fsync`` whose torn tail
is recognisable without a database's own recovery, the journal is plain JSON lines like the
inventory it sits beside (whose running digest follows each append in O(1),
:class:`vtcsuite.outputs.AppendFile`), and nothing of it outlives a run that ends: a finished
dataset holds exactly the files and bytes it held when the manifest was rewritten every frame. A
killed run leaves the journal; the next run (or ``verify``, or a snapshot reader) reads the manifest
plus the journal's complete lines (a torn last line is ignored: its frame is rendered again).

Integrity chain. The manifest carries ``content_digest``, the SHA-256 of its own canonical
contents (:func:`manifest_canonical`); every frame header carries the spec digest and the frame's
ground truth. :func:`verify_dataset` trusts nothing: it checks the manifest against its schema
(:data:`MANIFEST_SCHEMA`) and its digest, the spec against ``spec_digest``, the per-frame ground
truth and texture information against what the spec implies, the frame list, every file against
its checksum and every header against its manifest entry. ``analyze``, ``report`` and ``ttc``
refuse a dataset that does not verify unless told ``trust_damaged`` (forensic use).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import jsonschema
import numpy as np

from vtcsuite.errors import DatasetError, SpecError
from vtcsuite.provenance import method_id, renders_auto, stale_reason
from vtcsuite.scenes.kinds import SPEC_KINDS, SpecKind, dataset_kind_of, kind_of_spec, wrong_dataset_kind
from vtcsuite.fileio import (
    atomic_path,
    commit_atomic,
    dumps_strict,
    fsync_folder,
    read_exr_file,
    sha256_bytes,
    sha256_file,
    to_jsonable,
    write_cache_file,
    write_exr_file,
    write_json_atomic,
)
from vtcsuite.outputs import INVENTORY
from vtcsuite.outputs import LOCK as OUTPUT_LOCK
from vtcsuite.outputs import check_not_locked as outputs_check_not_locked
from vtcsuite.outputs import (
    output_folder,
    owned_files,
    preflight,
    register_prover,
    remove_stale_temporaries,
    stale_temporaries,
)
from vtcsuite.scenes.geometry import coc_map, depth_derivatives, depth_map, pixel_rays
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.scenes.textures import is_file_texture, texture_key
from vtcsuite.scenes import texture_store

__all__ = ["Dataset", "DatasetError", "defocus_frame_truth", "sequence_frame_truth", "FORMAT", "FRAME_ATTRIBUTES", "MANIFEST", "SEQUENCE_FORMAT", "LOCK",
           "analysis_output", "check_not_locked", "check_output", "commit_frame", "dataset_lock", "frame_is_complete",
           # the frame index of a job (journal + checkpoints), snapshots, the verified stamp
           "CHECKPOINT_FRACTION", "CHECKPOINT_S", "FrameIndex", "JOURNAL", "JOURNAL_FORMAT", "JournalRead",
           "STAMP_FORMAT", "CACHE_DIR_ENV", "dataset_snapshot", "read_journal", "journalled_entries", "stamp_path", "verified_by_stamp",
           "write_verified_stamp",
           "kill_point", "frame_relpath", "open_dataset", "open_sequence", "prepare_output", "read_exr",
           "read_manifest", "sequence_frame_relpath", "verify_sequence", "write_exr",
           # the integrity chain: manifest format, verification, derived outputs
           "DERIVED_OUTPUTS", "MANIFEST_SCHEMA", "SEQUENCE_FRAME_ATTRIBUTES", "TRUST_DAMAGED_HELP", "VerifyResult",
           "check_analysis_matches", "manifest_canonical", "manifest_content_digest", "read_exr_header",
           "remove_derived_outputs", "require_verified", "schema_error_message", "stamp_manifest", "verify_dataset",
           "write_manifest",
           # one skeleton for every kind: its frames, manifest records, opening and verification
           "MANIFEST_RECORDS", "defocus_expected_frames", "frame_key", "manifest_records", "open_kind",
           "scene_expected_frames", "sequence_expected_frames", "stereo_expected_frames", "verify_manifest",
           # scene datasets (kind = "scene")
           "SCENE_FRAME_ATTRIBUTES", "open_scene", "scene_frame_relpath", "scene_frame_truth",
           # stereo datasets (kind = "stereo")
           "STEREO_FRAME_ATTRIBUTES", "STEREO_TRUTH_CHANNELS", "open_stereo", "stereo_frame_relpath",
           "stereo_frame_truth"]

MANIFEST = "manifest.json"
FORMAT = "vtcsuite-dataset/1"

#: Header attributes every frame carries (more may be present).
FRAME_ATTRIBUTES = (
    "range_mm", "range_rate_mm_s", "range_accel_mm_s2", "time_s", "focus_distance_mm", "aperture_radius_mm",
    "focal_length_px", "blur_radius_px", "texture", "spp", "sampler", "seed", "renderer", "frame_index",
    "spec_digest",
)


def write_exr(path, Y: np.ndarray, attributes: dict, *, extra_channels: dict | None = None,
              sync_folder: bool = True):
    """Write a float32 ``Y`` channel (and ``extra_channels``) and header ``attributes`` atomically;
    returns the file's SHA-256 (``sync_folder``: :func:`vtcsuite.fileio.commit_atomic`)."""
    Y = np.asarray(Y)
    if Y.ndim != 2:
        raise ValueError(f"Y must be 2-D, got shape {Y.shape}")
    return write_exr_file(path, {"Y": Y, **(extra_channels or {})}, attributes, sync_folder=sync_folder)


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


# -- writing: the output folder, its lock and crash safety (used by the frame-job engine) ----------
#: The advisory lock file of a dataset folder (holds the writer's pid and command line); see
#: :mod:`vtcsuite.outputs` for the inventory that says which files of the folder the suite wrote.
LOCK = OUTPUT_LOCK

#: Test hooks, read by :func:`kill_point` (crash tests set them; never set them in production):
#: ``VTCSUITE_TEST_KILL_AFTER=k`` signals this process right after the k-th frame a job commits
#: (counted from 1 in that run); ``VTCSUITE_TEST_KILL_AT=first-manifest`` between writing the
#: temporary first manifest and renaming it; ``VTCSUITE_TEST_KILL_AT=journal-torn:k`` halfway through
#: writing the k-th journal line of the run (the frame's EXR is in place, its line torn);
#: ``VTCSUITE_TEST_KILL_AT=checkpoint:k`` between writing the temporary of the run's k-th manifest
#: checkpoint and renaming it; ``VTCSUITE_TEST_KILL_SIGNAL`` = ``KILL`` (default), ``TERM`` or ``INT``
#: picks the signal.
KILL_AFTER_ENV = "VTCSUITE_TEST_KILL_AFTER"
KILL_AT_ENV = "VTCSUITE_TEST_KILL_AT"
KILL_SIGNAL_ENV = "VTCSUITE_TEST_KILL_SIGNAL"


def kill_point(point: str, committed: int | None = None) -> None:
    """Test hook: signal this process at ``point`` when the environment asks for it (see above).

    ``point`` is ``"frame-committed"`` (with ``committed``, the frames committed so far),
    ``"first-manifest"``, or ``"journal-torn"`` / ``"checkpoint"`` (with ``committed``, the count of
    journal lines or checkpoints of the run, matched by ``KILL_AT=point:count``). Deterministic kill
    tests need a kill at a known moment, not a timer.
    """
    if point == "frame-committed":
        hit = committed is not None and os.environ.get(KILL_AFTER_ENV, "").strip() == str(committed)
    else:
        at = os.environ.get(KILL_AT_ENV, "").strip()
        hit = bool(at) and (at == point if committed is None else at == f"{point}:{committed}")
    if hit:
        name = os.environ.get(KILL_SIGNAL_ENV, "KILL").strip().upper()
        os.kill(os.getpid(), getattr(signal, "SIG" + name.removeprefix("SIG")))


def _safe_frame_path(rel) -> bool:
    """A manifest's frame path the prover may vouch for: relative, below ``frames/``, no ``..``."""
    if not isinstance(rel, str) or not rel.startswith("frames/") or "\\" in rel:
        return False
    parts = Path(rel).parts
    return not Path(rel).is_absolute() and ".." not in parts and "." not in parts


def _prove_dataset(root: Path) -> dict:
    """The files of a dataset folder its manifest proves the suite wrote, ``{relpath: (sha256, repairable)}``:
    the manifest itself, when its ``content_digest`` matches its contents, and the frames it lists below
    ``frames/`` with their recorded checksums, and those its frame journal lists (an intact journal of the same
    spec: every frame committed since the run, or its resume, started; repairable: a damaged frame is rendered again in place by ``render``; it is removed only
    while it still has its checksum). This vouches for datasets written before output folders had
    inventories. Reads only."""
    p = Path(root) / MANIFEST
    if not p.is_file() or p.is_symlink():
        return {}
    try:
        m = json.loads(p.read_bytes())
    except (OSError, ValueError, RecursionError):
        return {}
    if not isinstance(m, dict) or m.get("format") != FORMAT or not isinstance(m.get("frames"), list):
        return {}
    try:
        if m.get("content_digest") != manifest_content_digest(m):
            return {}
    except (TypeError, ValueError):
        return {}
    proven = {MANIFEST: (sha256_file(p), False)}
    for e in [*m["frames"], *journalled_entries(root, m)]:
        if isinstance(e, dict) and _safe_frame_path(e.get("path")) and isinstance(e.get("sha256"), str):
            proven[e["path"]] = (e["sha256"], True)  # repairable: render writes a damaged frame again
    return proven


register_prover(_prove_dataset)


def check_not_locked(out) -> None:
    """Raise ``DatasetError`` naming the holder when another job holds the lock of ``out`` (no write)."""
    outputs_check_not_locked(out, error_type=DatasetError)


def _manifest_to_resume(out: Path, spec, overwrite: bool) -> dict | None:
    """The manifest of ``out`` if it holds ``spec``'s dataset, None if the job may start afresh;
    raises ``DatasetError`` when it must refuse. Reads only."""
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is not None and manifest.get("spec_digest") != spec.digest:
        if not overwrite:
            raise DatasetError(
                f"{out} holds a dataset made from a different spec ({manifest.get('spec_source')}, digest "
                f"{str(manifest.get('spec_digest'))[:12]}; requested {spec.digest[:12]}). Use another --out, or "
                "--overwrite to replace it (only the files the suite wrote are removed)")
        return None
    if manifest is not None and manifest.get("content_digest") != manifest_content_digest(manifest):
        # Resuming would re-stamp the damaged manifest and launder it; replacing it would replace a file the
        # suite cannot prove it wrote (its digest no longer matches): refuse either way.
        raise DatasetError(
            f"{out / MANIFEST} was changed after it was written (its content_digest does not match its "
            f"contents); refusing to resume from it or to replace it. Run `vtcsuite verify {out}` for the details; "
            "move the folder away to render the dataset anew")
    stale = dataset_stale_reason(manifest) if manifest is not None else None
    if stale and not overwrite:
        # resuming would mix frames of two methods in one dataset
        raise DatasetError(f"{out} holds this spec's dataset, {stale.partition('; `vtcsuite render')[0]}; refusing to "
                           "add frames of the current method to it. Use another --out, or --overwrite to re-render it")
    if stale:
        return None
    if manifest is None and out.is_dir():
        others = sorted(rel for rel in owned_files(out) if rel not in (LOCK,))
        if others and not overwrite:
            raise DatasetError(f"{out} holds no dataset but other outputs of the suite (e.g. {others[0]!r}); refusing "
                               "to write a dataset there (use an empty or new folder, or --overwrite to replace them)")
    return manifest


def location_free(data, file_sha256: dict):
    """``data`` (a spec table) with every file texture name (a key of ``file_sha256``) replaced by its content
    digest: what is left of a spec once where its files were is taken out."""
    if isinstance(data, dict):
        return {k: location_free(v, file_sha256) for k, v in data.items()}
    if isinstance(data, list):
        return [location_free(v, file_sha256) for v in data]
    if isinstance(data, str) and data in file_sha256:
        return f"sha256:{file_sha256[data]}"
    return data


def continued_spec(out, spec, *, overwrite: bool = False):
    """``(spec to render, note or None)``: the spec a job into ``out`` continues: ``spec``, except where ``out``
    holds the dataset of the same spec made at another place. A project folder moved or copied with its dataset
    (``/a/proj`` to ``/b/proj``) resolves its relative texture paths to the new place, and the recorded spec names
    each file texture by its old path (the spec digest and the frame folders follow the names): the requested spec
    would be another spec's. When the recorded spec differs from ``spec`` only in those names, each file at the same
    place in the spec with the same content (the dataset's stored copy), the recorded spec is returned, its file
    textures bound to the stored copies, with one ``note:`` line saying so (a dataset job prints it once it holds
    the folder, so that a refusal after this decision is not preceded by it); the job then resumes (or finds
    complete) the dataset it is. With ``overwrite`` (the user asked for ``spec``'s dataset in place of whatever is
    there) and for a dataset of an older method (its frames are not resumed), ``spec`` is returned as it is.
    Anything else returns ``spec`` and the usual checks decide."""
    out = Path(out)
    if overwrite:
        return spec, None
    try:
        manifest = read_manifest(out) if out.is_dir() else None
    except DatasetError:
        return spec, None  # the usual checks name the problem
    if manifest is None or manifest.get("spec_digest") == spec.digest or dataset_stale_reason(manifest):
        return spec, None
    kind = kind_of_spec(spec)
    try:
        if dataset_kind_of(manifest) is not kind:
            return spec, None
        index = texture_store.read_index(out) or {}
        recorded = kind.part("parser")(manifest["spec"], source=spec.source)
        now = {t: d for t, d in spec.textures_sha256.items() if is_file_texture(t)}
        then = {t: e["sha256"] for t, e in index.items() if is_file_texture(t)}
        if not now or set(then) != {t for t in recorded.texture_names() if is_file_texture(t)}:
            return spec, None
        if location_free(recorded.data, then) != location_free(spec.data, now):
            return spec, None
        recorded = texture_store.bind(recorded, out)
        if recorded.digest != manifest["spec_digest"]:  # a stored copy missing or altered: verify's business
            return spec, None
        read = {t: d for t, d in recorded.textures_sha256.items() if is_file_texture(t)}  # the bytes, not the index
        if location_free(recorded.data, read) != location_free(spec.data, now):
            return spec, None
    except (SpecError, DatasetError, OSError, ValueError, KeyError, TypeError):
        return spec, None
    return recorded, (f"note: {out} holds the dataset of this spec made at another place "
                      f"({manifest.get('spec_source')}): its file textures have the same content (the dataset's "
                      "stored copies); continuing it under its recorded texture paths")


def check_not_inside_dataset(out, *, option: str = "--out") -> None:
    """Refuse (``DatasetError``) an output folder below a dataset's folder (a folder above ``out`` holds a
    dataset manifest): a dataset or set written there would sit among another dataset's files, where that
    dataset's ``verify`` does not look and its own overwrite would not expect it."""
    p = Path(os.path.realpath(out))  # where it really lands (a link into a dataset is inside it)
    for q in p.parents:
        if read_manifest_format(q) is not None:
            raise DatasetError(f"{option} {str(out)!r} lies inside the dataset {str(q)!r}; write it elsewhere "
                               "(beside it, not in it)")
        if not (q / "generate.json").is_file():
            continue
        # a scene folder of a set this process is generating (a run that grows the set): no index read
        if p.parent == q and str(q) in _SETS_BEING_GENERATED and re.fullmatch(r"scene-\d{5,}", p.name):
            continue
        listed = _generated_set_folders(q)
        if listed is not None and not (p.parent == q and p.name in listed):  # the set's own listed scenes: allowed
            raise DatasetError(f"{option} {str(out)!r} lies inside the set of scenes {str(q)!r} that vtcsuite "
                               "generate made (its generate.json), which would read it as part of the set; write it "
                               "elsewhere (beside the set, not in it)")


#: Real paths of the sets :func:`vtcsuite.experiments.generate.generate` is writing in this process: their scene
#: folders (``scene-NNNNN``) may be written before the set's index lists them.
_SETS_BEING_GENERATED: set = set()
_SET_FOLDERS_READ: dict = {}  # generate.json path -> ((size, mtime_ns), its listed folders or None)


@contextlib.contextmanager
def generating_set(out):
    """Within the block, ``out`` is a set this process is generating (:func:`check_not_inside_dataset`)."""
    key = os.path.realpath(out)
    _SETS_BEING_GENERATED.add(key)
    try:
        yield
    finally:
        _SETS_BEING_GENERATED.discard(key)


def _generated_set_folders(folder: Path) -> set | None:
    """The scene folders ``folder/generate.json`` lists when it is the index of a set ``vtcsuite generate`` made
    (its ``format`` is ``vtcsuite-generate/...``), else None (no such file, or a user's file of that name). Read
    once per version of the file (its size and mtime): a set's scenes are each checked against it."""
    p = Path(folder) / "generate.json"
    try:
        st = p.stat()
    except OSError:
        return None
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _SET_FOLDERS_READ.get(str(p))
    if hit is not None and hit[0] == stamp:
        return hit[1]
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
            if b"vtcsuite-generate/" not in head:  # its keys are sorted: the format is near the start
                got = None
            else:
                doc = json.loads(head + f.read())
                got = ({str(e["folder"]) for e in doc.get("scenes") or [] if isinstance(e, dict) and e.get("folder")}
                       if isinstance(doc, dict) and str(doc.get("format", "")).startswith("vtcsuite-generate/")
                       else None)
    except (OSError, UnicodeDecodeError, ValueError):
        got = None
    _SET_FOLDERS_READ[str(p)] = (stamp, got)
    return got


def read_manifest_format(folder) -> str | None:
    """The format of the dataset manifest in ``folder`` (:data:`FORMAT`), or None where it holds none (no
    ``manifest.json``, or one that is not a dataset manifest: a user's file of that name). Reads only; a large
    foreign file is not parsed (a dataset manifest names its format near its start: its keys are sorted)."""
    m = Path(folder) / MANIFEST
    try:
        if not m.is_file():
            return None
        with open(m, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None
    if b'"format"' not in head or FORMAT.encode() not in head:
        return None
    try:
        doc = json.loads(m.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return FORMAT if isinstance(doc, dict) and doc.get("format") == FORMAT else None


def check_output(out, spec, *, overwrite: bool = False, planned=()) -> None:
    """Every check of the output folder that needs no write, run before anything is created.

    ``out`` must be a folder or creatable (no file on the way, the nearest existing folder
    writable), not locked by another job, hold no file the suite did not write (unless
    ``overwrite``: then those are kept, and none may sit at a path in ``planned``, the frames to
    write), and hold ``spec``'s dataset, no dataset, or (with ``overwrite``) another spec's.
    Raises ``DatasetError`` or ``UsageError``.
    """
    out = Path(out)
    check_not_inside_dataset(out)
    foreign = preflight(out, overwrite=overwrite, error_type=DatasetError)
    if foreign:
        clash = sorted(set(foreign) & {Path(os.path.abspath(out / rel)) for rel in planned} |
                       {f for f in foreign if f.name == MANIFEST and f.parent == Path(os.path.abspath(out))})
        if clash:
            raise DatasetError(f"{clash[0]} was not written by the suite and sits where this dataset writes; "
                               "refusing to replace it (move it away, or choose another --out)")
    if out.is_dir():
        _manifest_to_resume(out, spec, overwrite)


@contextlib.contextmanager
def dataset_lock(out, *, overwrite: bool = False):
    """Open the dataset folder ``out`` for writing for the body (:func:`vtcsuite.outputs.output_folder`,
    with an inventory of its own): its lock ``OUT/.vtcsuite.lock`` (a second writer is refused at
    once, naming the holder's pid and command line), its inventory, the write guard. Creates ``OUT``."""
    with output_folder(out, overwrite=overwrite, independent=True, error_type=DatasetError) as folder:
        yield folder


@contextlib.contextmanager
def analysis_output(root):
    """The dataset folder ``root`` opened for its derived outputs (``analysis.json``, its CSVs,
    ``ttc.json``): its lock and inventory, like a render's. A user's file in the folder is kept (and
    named on stderr); one at the path of an output is never replaced."""
    with dataset_lock(root, overwrite=True) as folder:
        yield folder


def _write_first_manifest(out: Path, manifest: dict) -> None:
    path = out / MANIFEST
    tmp = atomic_path(path)
    try:
        tmp.write_text(dumps_strict(stamp_manifest(manifest)))
        kill_point("first-manifest")
        commit_atomic(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def prepare_output(folder, spec, new_manifest, *, overwrite: bool = False) -> dict:
    """The manifest of the dataset folder ``folder`` (an open :class:`~vtcsuite.outputs.OutputFolder`, from
    :func:`dataset_lock`) for ``spec``: resumed, or created by ``new_manifest()``.

    Refuses (``DatasetError``) a folder holding a dataset of a different spec unless ``overwrite``,
    which removes that dataset's files (frames, manifest, analysis: the files the suite wrote; any
    other file is kept and named). Removes the suite's temporaries of killed writes, then writes the
    first manifest atomically before any frame. Shared by every frame job.
    """
    out = folder.root
    manifest = _manifest_to_resume(out, spec, overwrite)
    if manifest is None and overwrite:
        folder.remove_owned()  # another spec's dataset (or other suite outputs), replaced on request
    remove_stale_temporaries(out)  # safe: the lock says no other writer is running
    texture_store.store_textures(out, spec)  # the file textures' own copies, before any frame: a portable dataset
    if manifest is None:
        manifest = new_manifest()
        _write_first_manifest(out, manifest)
    return manifest


def frame_is_complete(out, entry, rel) -> bool:
    """Whether the frame at ``out/rel`` is on disk and matches its manifest ``entry`` (checksum)."""
    path = Path(out) / rel
    return entry is not None and entry["path"] == rel and path.is_file() and sha256_file(path) == entry["sha256"]


def commit_frame(out, rel, Y, attrs, extra_channels, entries, key, manifest, order):
    """Write one frame atomically, then the whole manifest listing ``entries`` in ``order`` (keys).

    O(frames) bytes a call: a job commits through :class:`FrameIndex` instead (a journal line a frame)."""
    out = Path(out)
    digest = write_exr(out / rel, Y, attrs, extra_channels=extra_channels)
    entries[key] = {"path": rel, "sha256": digest, "attributes": attrs}
    manifest["frames"] = [entries[k] for k in order if k in entries]
    write_manifest(out, manifest)


# -- the frame index of a job: the journal, checkpoints of the manifest ----------------------------
#: The frame journal of a dataset while a job writes it (removed when the job ends).
JOURNAL = "frames.jsonl"
JOURNAL_FORMAT = "vtcsuite-frames/1"
#: A manifest checkpoint is written once the frames committed since the last one reach this fraction of
#: the frames it lists (at least one frame: the first frames each get one, which is cheap while the
#: manifest is small), so that the bytes written over a run stay O(n) ...
CHECKPOINT_FRACTION = 0.25
#: ... or once this many seconds have passed since the last one (slow frames), unless the last checkpoint
#: took more than a twentieth of that time.
CHECKPOINT_S = 60.0


def _canonical_json(obj) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _journal_line(field_name: str, body: dict, text: str | None = None) -> bytes:
    """One journal line: ``{"<field>": body, "sha256": <digest of body's canonical JSON>}`` and a newline
    (``text``: that canonical JSON, when the caller has it)."""
    text = _canonical_json(body) if text is None else text
    return ('{"' + field_name + '":' + text + ',"sha256":"' + sha256_bytes(text.encode()) + '"}\n').encode()


_FRAMES_MARK = "\0frames\0"


def _entry_texts(entry: dict) -> tuple[str, str]:
    """A manifest entry as it appears in ``manifest.json`` (:func:`dumps_strict`, at its depth inside the frame
    list) and in :func:`manifest_canonical` (compact): each computed once per frame, not once per checkpoint."""
    plain = to_jsonable(entry)
    pretty = json.dumps(plain, indent=1, sort_keys=True, allow_nan=False).replace("\n", "\n  ")
    return pretty, json.dumps(plain, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _manifest_text(manifest: dict, texts: list) -> str:
    """``dumps_strict(stamp_manifest(manifest))`` (and the stamp set in ``manifest``), its frames taken from
    ``texts`` (their :func:`_entry_texts`, in the order of ``manifest["frames"]``): the same bytes, in time
    O(bytes) rather than O(JSON values) of Python's indenting encoder."""
    if not texts:
        return dumps_strict(stamp_manifest(manifest))
    body = {k: v for k, v in manifest.items() if k not in ("content_digest", "frames")}
    mark = json.dumps(_FRAMES_MARK)
    canon = json.dumps({**to_jsonable(body), "frames": [_FRAMES_MARK]}, sort_keys=True, separators=(",", ":"),
                       allow_nan=False)
    canon = canon.replace(mark, ",".join(c for _, c in texts), 1)
    manifest["content_digest"] = sha256_bytes(canon.encode())
    head = dumps_strict({**body, "content_digest": manifest["content_digest"], "frames": [_FRAMES_MARK]})
    return head.replace(mark, ",\n  ".join(p for p, _ in texts), 1)


@dataclass
class JournalRead:
    """What :func:`read_journal` found: the ``header`` (``format``, ``spec_digest``), the manifest
    ``entries`` of its complete lines in order, whether the last line was ``torn`` (a writer killed in the
    middle of it: ignored), and ``problems``, one line per damaged complete line."""

    path: Path
    header: dict | None
    entries: list
    torn: bool = False
    problems: list = field(default_factory=list)


def read_journal(root) -> JournalRead | None:
    """The frame journal of the dataset folder ``root`` (None when it has none, or it is a symlink)."""
    path = Path(root) / JOURNAL
    if path.is_symlink() or not path.is_file():
        return None
    try:
        data = path.read_bytes()
    except OSError as exc:
        return JournalRead(path, None, [], problems=[f"{path}: unreadable ({_one_line(exc)})"])
    lines = data.split(b"\n")
    torn = lines[-1] != b""  # every line is written with its newline: a tail without one was cut short
    header, entries, problems = None, [], []
    for n, raw in enumerate(lines[:-1], start=1):
        try:
            rec = json.loads(raw)
            name = "header" if n == 1 else "entry"
            body = rec[name]
            good = isinstance(body, dict) and rec.get("sha256") == sha256_bytes(_canonical_json(body).encode())
        except (ValueError, RecursionError, TypeError, KeyError):
            good = False
        if not good:
            problems.append(f"{path}: line {n} is damaged (not a {'header' if n == 1 else 'frame'} line whose "
                            "sha256 matches its contents)")
            continue
        if n == 1:
            header = body
            if body.get("format") != JOURNAL_FORMAT:
                problems.append(f"{path}: format {body.get('format')!r}, expected {JOURNAL_FORMAT!r}")
        elif not (isinstance(body.get("attributes"), dict) and isinstance(body.get("sha256"), str)
                  and _safe_frame_path(body.get("path"))):
            problems.append(f"{path}: line {n} is not a frame entry (path below frames/, sha256, attributes)")
        else:
            entries.append(body)
    if header is None and not problems and lines[:-1]:
        problems.append(f"{path}: no header line")
    return JournalRead(path, header, entries, torn, problems)


def journalled_entries(root, manifest: dict) -> list:
    """The frame entries of the journal of ``root`` that continue ``manifest`` (an intact journal, its header
    naming the manifest's spec digest): the frames a run that did not end committed after its last checkpoint,
    which a resume keeps; [] when there is no such journal."""
    j = read_journal(root)
    ok = (j is not None and j.header is not None and not j.problems and manifest.get("spec_digest") is not None
          and j.header.get("spec_digest") == manifest.get("spec_digest"))
    return j.entries if ok else []


def _merged_frames(frames: list, extra: list, key_of) -> list:
    """``frames`` (the manifest's) with the journal's ``extra`` entries over them: an entry of a key already
    listed replaces it in place (a frame rendered again), a new key is appended; keys as ``key_of(entry)``."""
    out = list(frames)
    where = {}
    for i, e in enumerate(out):
        where.setdefault(key_of(e), i)
    for e in extra:
        k = key_of(e)
        if k in where:
            out[where[k]] = e
        else:
            where[k] = len(out)
            out.append(e)
    return out


def _write_manifest_at(out: Path, manifest: dict, point: str, count: int | None = None, texts=None) -> None:
    """:func:`write_manifest` with the kill point ``point`` between the temporary and the rename (``texts``:
    the frames' :func:`_entry_texts`, see :func:`_manifest_text`)."""
    path = out / MANIFEST
    tmp = atomic_path(path)
    try:
        tmp.write_text(_manifest_text(manifest, texts) if texts else dumps_strict(stamp_manifest(manifest)))
        kill_point(point, count)
        commit_atomic(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class FrameIndex:
    """The frame record of a dataset while a job writes it: the manifest in memory, its journal, its checkpoints.

    Opened by the frame-job engine (:func:`vtcsuite.render.job.run_frame_job`) after
    :func:`prepare_output`, inside the folder's lock. A journal left by a killed run is read first: its
    complete lines go into the manifest (a torn last line is dropped; its frame is not listed, so it is
    rendered again), a checkpoint is written and the old journal removed. Then :meth:`commit` writes each
    frame (EXR, renamed into place), appends its line to a fresh journal (fsynced), and writes a checkpoint
    when one is due (:data:`CHECKPOINT_FRACTION`, :data:`CHECKPOINT_S`); :meth:`close` writes the last
    manifest and removes the journal. The manifest lists frames in ``order`` (task keys), as it always has,
    so a finished dataset is byte-identical whatever the kills, resumes and worker count on the way.
    """

    def __init__(self, folder, manifest: dict, order, entry_key):
        self.folder = folder
        self.out = Path(folder.root)
        self.manifest = manifest
        self.order = list(order)
        self.entry_key = entry_key
        self.entries = {entry_key(e): e for e in manifest["frames"]}
        self._journal = None
        self._texts: dict = {}  # key -> (entry, its manifest text, its canonical text)
        self._unsynced: set = set()  # frame folders renamed into since the last checkpoint
        self._lines = self._checkpoints = self._since = 0
        self._listed = len(manifest["frames"])
        self._last = time.monotonic()
        self._cost = 0.0
        self._recover()

    def _recover(self) -> None:
        j = read_journal(self.out)
        if j is None:
            return
        digest = (j.header or {}).get("spec_digest")
        problems = j.problems + ([] if j.header is None or digest == self.manifest.get("spec_digest") else
                                 [f"{j.path}: spec_digest {str(digest)[:12]}, the manifest's "
                                  f"{str(self.manifest.get('spec_digest'))[:12]}"])
        if problems:
            raise DatasetError(f"{problems[0]}; refusing to resume from a damaged frame journal. Run `vtcsuite verify "
                               f"{self.out}` for the details; move the folder away to render the dataset anew")
        for e in j.entries:
            self.entries[self.entry_key(e)] = e
        self.checkpoint()
        self.folder.remove_owned([j.path])
        if j.path.exists():
            raise DatasetError(f"{j.path} changed since the suite wrote it; refusing to replace it (move it away)")

    def _append(self, entry: dict) -> None:
        if self._journal is None:
            self._journal = self.folder.open_append(self.out / JOURNAL)
            if self._journal.size == 0:
                self._journal.append(_journal_line("header", {"format": JOURNAL_FORMAT,
                                                              "spec_digest": self.manifest.get("spec_digest")}))
        self._lines += 1
        n = self._lines
        tear = (lambda: kill_point("journal-torn", n)) if os.environ.get(KILL_AT_ENV) else None
        self._journal.append(_journal_line("entry", entry, self._text(self.entry_key(entry), entry)[1]), midway=tear)

    def _text(self, key, entry: dict) -> tuple[str, str]:
        got = self._texts.get(key)
        if got is None or got[0] is not entry:
            got = self._texts[key] = (entry, *_entry_texts(entry))
        return got[1], got[2]

    def commit(self, key, rel: str, Y, attrs: dict, extra_channels=None) -> dict:
        """Write frame ``key`` at ``rel`` (EXR, atomically), journal it, checkpoint when due; returns its entry."""
        # the frame's folder is fsynced at the next checkpoint, before a manifest lists it (a journal line whose
        # frame a power loss took is a frame absent, found by its checksum, rendered again)
        digest = write_exr(self.out / rel, Y, attrs, extra_channels=extra_channels, sync_folder=False)
        self._unsynced.add((self.out / rel).parent)
        entry = {"path": rel, "sha256": digest, "attributes": attrs}
        self.entries[key] = entry
        self._texts[key] = (entry, *_entry_texts(entry))
        self._append(entry)
        self._since += 1
        now = time.monotonic()
        if (self._since >= max(1, int(CHECKPOINT_FRACTION * self._listed))
                or now - self._last >= max(CHECKPOINT_S, 20.0 * self._cost)):
            self.checkpoint()
        return entry

    def checkpoint(self) -> None:
        """Write the manifest listing every frame committed so far (atomically, with its content digest)."""
        t0 = time.monotonic()
        keys = [k for k in self.order if k in self.entries]
        self.manifest["frames"] = [self.entries[k] for k in keys]
        for folder in sorted(self._unsynced):
            fsync_folder(folder)
        self._unsynced.clear()
        self._checkpoints += 1
        _write_manifest_at(self.out, self.manifest, "checkpoint", self._checkpoints,
                           texts=[self._text(k, self.entries[k]) for k in keys])
        self._listed, self._since = len(self.manifest["frames"]), 0
        self._last = time.monotonic()
        self._cost = self._last - t0

    def close(self, *, failing: bool = False) -> None:
        """End of the job: the last manifest (when frames were committed since the last checkpoint), then the
        journal removed. With ``failing`` (the job is stopping on an error or a signal) an error here is
        swallowed: the journal stays, and the next run recovers from it."""
        try:
            if self._since:
                self.checkpoint()
            if self._journal is not None:
                self._journal.close()
                self._journal = None
                self.folder.remove_owned([self.out / JOURNAL])
        except Exception:
            if not failing:
                raise


def frame_relpath(texture: str, index: int, R_mm: float) -> str:
    """``frames/<texture_key>/<index>_R<range>mm.exr``: one folder per texture identity (a file's stem
    plus a digest of its path, so that two files of one stem never share frames)."""
    return f"frames/{texture_key(texture)}/{index:03d}_R{R_mm:07.2f}mm.exr"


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
        # file textures read from the dataset's stored copies (no source file needed)
        return texture_store.bind(parse_spec(self.manifest["spec"], source=str(self.root / MANIFEST)), self.root)

    @property
    def textures(self) -> list:
        return list(self.manifest["spec"]["target"]["textures"])

    def frames(self, texture: str | None = None) -> list:
        """The frames listed in the manifest (of ``texture``), in texture then frame order; a frame
        listed twice (a damaged manifest, see :func:`verify_dataset`) counts once, as first listed."""
        out, seen = [], set()
        for entry in self.manifest["frames"]:
            key = (entry["attributes"]["texture"], entry["attributes"]["frame_index"])
            if key in seen:
                continue
            seen.add(key)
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
        """``(missing, corrupt)`` lists of frame paths relative to the root (see :meth:`verify_report`).

        Missing: expected by the spec but absent from the manifest or from disk. Corrupt: present
        but its checksum does not match the manifest.
        """
        r = self.verify_report()
        return r.missing, r.corrupt

    def verify_report(self) -> VerifyResult:
        """Every link of the integrity chain checked (see :func:`verify_dataset`)."""
        return verify_manifest(self.root, self.manifest, SPEC_KINDS["defocus"])


# -- the manifest: schema, canonical contents, content digest -------------------------------------
_HEX64 = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
_NUM = {"type": "number"}
#: Frame attributes a sequence frame carries (in its header and in its manifest entry).
SEQUENCE_FRAME_ATTRIBUTES = (
    "frame_index", "time_s", "Z0_mm", "Z_X", "Z_Y", "U_mm_s", "V_mm_s", "W_mm_s", "A_rad_s", "B_rad_s", "C_rad_s",
    "ttc_centre_s", "texture", "spec_digest",
)


#: Frame attributes a scene frame carries (in its header and in its manifest entry; more are present).
SCENE_FRAME_ATTRIBUTES = (
    "frame_index", "slice_index", "time_s", "camera_z_mm", "focus_distance_mm", "range_mm", "range_rate_mm_s",
    "blur_radius_px", "depth_min_mm", "depth_max_mm", "texture", "channel_list", "spec_digest",
)


#: Frame attributes a stereo frame (one realisation) carries (in its header and its manifest entry; more are present).
STEREO_FRAME_ATTRIBUTES = (
    "realisation", "baseline_mm", "camera_height_mm", "pitch_deg", "focal_length_px", "ground_offset_x_mm",
    "ground_offset_z_mm", "seed_left", "seed_right", "noise_seed", "channel_list", "spec_digest",
)
#: The truth channels of a stereo frame (left camera, full resolution), after ``Y`` (left) and ``right.Y``.
STEREO_TRUTH_CHANNELS = ("depth.Z", "disparity_px", "height_mm", "obstacle_id")


def _entry_schema(required_attributes) -> dict:
    return {"type": "object", "required": ["path", "sha256", "attributes"],
            "properties": {"path": {"type": "string"}, "sha256": _HEX64,
                           "attributes": {"type": "object", "required": list(required_attributes),
                                          "properties": {"frame_index": {"type": "integer", "minimum": 0},
                                                         "spec_digest": _HEX64, "texture": {"type": "string"},
                                                         "range_mm": _NUM, "range_rate_mm_s": _NUM, "time_s": _NUM,
                                                         "blur_radius_px": _NUM, "Z0_mm": _NUM,
                                                         "ttc_centre_s": {"type": ["number", "null"]}}}}}


#: JSON Schema (draft 2020-12) of ``manifest.json``, checked by :func:`read_manifest`.
MANIFEST_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://vtcsuite.invalid/schemas/manifest.json",
    "title": "vtcsuite dataset manifest",
    "type": "object",
    "required": ["format", "spec", "spec_digest", "frames"],
    "properties": {
        "format": {"const": FORMAT},
        "kind": {"enum": [k.kind for k in SPEC_KINDS.values() if k.kind is not None and k.makes_datasets]},
        "plates": {"type": "array", "items": {"type": "object"}},
        "spec": {"type": "object"},
        "spec_digest": _HEX64,
        "spec_source": {"type": "string"},
        "content_digest": _HEX64,
        "textures": {"type": "object", "additionalProperties": {"type": "object"}},
        "texel": {"type": "object", "required": ["texel_mm"]},
        "frames": {"type": "array"},
    },
    # per kind: the manifest records verify compares (the kind's manifest_records) and the frame attributes
    "allOf": [
        {"if": ({"required": ["kind"], "properties": {"kind": {"const": k.kind}}} if k.kind is not None
                else {"not": {"required": ["kind"]}}),
         "then": {"required": list(k.manifest_records),
                  "properties": {"frames": {"items": _entry_schema(attributes)}}}}
        for k, attributes in ((SPEC_KINDS["sequence"], SEQUENCE_FRAME_ATTRIBUTES),
                              (SPEC_KINDS["scene"], SCENE_FRAME_ATTRIBUTES),
                              (SPEC_KINDS["stereo"], STEREO_FRAME_ATTRIBUTES),
                              (SPEC_KINDS["defocus"], FRAME_ATTRIBUTES))
    ],
}
_MANIFEST_VALIDATOR = jsonschema.Draft202012Validator(MANIFEST_SCHEMA)


def schema_error_message(path, what: str, validator, doc) -> str | None:
    """One line naming the file, the key and the problem of the first schema violation, or None."""
    errors = sorted(validator.iter_errors(doc), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if not errors:
        return None
    e = errors[0]
    where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in e.absolute_path).lstrip(".") or "the top level"
    if e.validator == "required":
        key = e.message.split("'")[1] if "'" in e.message else e.message
        full = f"{where}.{key}" if e.absolute_path else key
        return f"{path}: {what} lacks the key {full!r}"
    return f"{path}: {what}: {where}: {e.message}"


def manifest_canonical(manifest: dict) -> bytes:
    """The canonical contents of a manifest: sorted-key compact strict JSON of every field but
    ``content_digest`` (non-finite floats as ``null``, as written)."""
    body = {k: v for k, v in manifest.items() if k != "content_digest"}
    return json.dumps(to_jsonable(body), sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def manifest_content_digest(manifest: dict) -> str:
    """SHA-256 of :func:`manifest_canonical`: the manifest's digest of its own contents."""
    return sha256_bytes(manifest_canonical(manifest))


def stamp_manifest(manifest: dict) -> dict:
    """Stamp ``manifest`` (in place, and return it) with its ``content_digest``; every writer of a
    manifest calls this just before writing."""
    manifest["content_digest"] = manifest_content_digest(manifest)
    return manifest


def write_manifest(out, manifest: dict) -> Path:
    """Write ``manifest`` atomically into ``out`` with its ``content_digest`` stamped."""
    return write_json_atomic(Path(out) / MANIFEST, stamp_manifest(manifest))


def read_manifest(root) -> dict | None:
    """The manifest of the dataset folder ``root`` (None when it has none), checked against
    :data:`MANIFEST_SCHEMA`: a missing key is a :class:`DatasetError` naming the key and the file."""
    p = Path(root) / MANIFEST
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: unreadable manifest ({_one_line(exc)})") from None
    except RecursionError:
        raise DatasetError(f"{p}: unreadable manifest (nested deeper than a JSON reader allows)") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise DatasetError(f"{p}: not a vtcsuite dataset manifest (format {m.get('format') if isinstance(m, dict) else None!r})")
    msg = schema_error_message(p, "manifest", _MANIFEST_VALIDATOR, m)
    if msg:
        raise DatasetError(msg)
    return m


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def open_dataset(root) -> Dataset:
    """Open a defocus dataset folder for reading; raises :class:`DatasetError` if it holds none (a
    dataset of another kind: :func:`open_kind`, or :func:`vtcsuite.reader.open_frames` for any kind)."""
    m = _read_kind_manifest(root, SPEC_KINDS["defocus"])
    return Dataset(root, m)


def _read_kind_manifest(root, kind: SpecKind) -> dict:
    """The manifest of the dataset folder ``root``, refused unless it is of ``kind``."""
    m = read_manifest(root)
    if m is None:
        raise DatasetError(f"{root}: no {MANIFEST} (not a dataset folder)")
    found = dataset_kind_of(m, f"{Path(root) / MANIFEST}")
    if found is not kind:
        raise wrong_dataset_kind(root, found, (kind,))
    return m


def frame_key(entry: dict, names: tuple):
    """The key of manifest frame ``entry``: the values of its attributes ``names`` (a kind's
    :attr:`~vtcsuite.scenes.kinds.SpecKind.reader_keys`), numbers as ``int``; one name gives the
    value itself, several a tuple (``("pebbles", 12)``, ``(3, 1)``)."""
    a = entry["attributes"]
    values = tuple(a[n] if isinstance(a[n], str) else int(a[n]) for n in names)
    return values[0] if len(values) == 1 else values


def open_kind(root, name: str):
    """``(spec, frames, manifest)`` of a dataset of kind ``name`` (``"scene"``, ``"sequence"``,
    ``"stereo"``, ``"defocus"``): its spec, per frame ``(key, path, attributes)`` in key order
    (:func:`frame_key`), and the manifest; a frame listed twice (a damaged manifest) counts once,
    as first listed. A folder of another kind is refused (:func:`~vtcsuite.scenes.kinds.wrong_dataset_kind`)."""
    kind = SPEC_KINDS[name]
    m = _read_kind_manifest(root, kind)
    spec = texture_store.bind(kind.part("parser")(m["spec"], source=str(Path(root) / MANIFEST)), Path(root))
    by_key = {}
    for e in m["frames"]:
        by_key.setdefault(frame_key(e, kind.reader_keys), e)
    return spec, [(k, Path(root) / e["path"], e["attributes"]) for k, e in sorted(by_key.items())], m


# -- sequence datasets (kind = "sequence") -------------------------------------------------------
SEQUENCE_FORMAT = "vtcsuite-sequence/1"


def sequence_frame_relpath(index: int) -> str:
    return f"frames/{index:04d}.exr"


def open_sequence(root):
    """``(spec, frames, manifest)`` of a sequence dataset: :func:`open_kind` with frames as
    ``(path, attributes)`` in frame order."""
    spec, frames, m = open_kind(root, "sequence")
    return spec, [(path, a) for _, path, a in frames], m


def verify_sequence(root):
    """``(missing, corrupt)`` frame paths of a sequence dataset (see :func:`verify_dataset`)."""
    r = verify_dataset(root)
    return r.missing, r.corrupt


# -- verification: the integrity chain ------------------------------------------------------------
@dataclass
class VerifyResult:
    """What :func:`verify_dataset` found. ``problems``: one line each, naming the frame or field,
    what was expected and what was found; ``warnings``: stale temporary files of killed writes;
    ``notes``: facts about valid data that a user should know, which do not make it unclean (frames
    of ``render.spp = "auto"`` that reached the ceiling before their bias target).

    ``stale``: the dataset was made by an older renderer method than this vtcsuite's (its frames are
    intact and valid for that method, but a fresh render of the same spec would differ; one line
    naming what changed, :func:`vtcsuite.provenance.stale_reason`). Stale data stays ``clean``: readers
    accept it, ``report --reference`` refuses to compare against it unless told.

    ``ok``: nothing wrong with the data. ``clean``: ``ok`` and no warnings (a temporary file means
    a write was killed or is in progress: the folder is not at rest, and the readers refuse it).
    """

    root: Path
    n_expected: int = 0
    missing: list = field(default_factory=list)
    corrupt: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    stale: list = field(default_factory=list)
    #: True when this result comes from the verified stamp (:func:`verified_by_stamp`): a full verify found
    #: the dataset clean, and nothing it read has changed size, mtime or inode since.
    from_stamp: bool = False
    _tags: dict = field(default_factory=dict, repr=False)  # problem index -> kind (default "invalid")

    def add(self, kind: str, line: str) -> None:
        """Record a problem of kind ``missing``, ``corrupt``, ``stray`` or ``invalid``."""
        self._tags[len(self.problems)] = kind
        self.problems.append(line)

    def tagged(self) -> list:
        """``(kind, line)`` of every problem, then ``("warning", line)`` of every warning, then
        ``("note", line)`` of every note, then ``("stale", line)``."""
        return ([(self._tags.get(i, "invalid"), line) for i, line in enumerate(self.problems)]
                + [("warning", w) for w in self.warnings] + [("note", n) for n in self.notes]
                + [("stale", s) for s in self.stale])

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def clean(self) -> bool:
        return not self.problems and not self.warnings

    @property
    def n_valid(self) -> int:
        return self.n_expected - len(self.missing) - len(self.corrupt)

    def lines(self) -> list:
        """Every problem, then every warning (``warning: ...``), then every note (``note: ...``), one line each."""
        return (list(self.problems) + [f"warning: {w}" for w in self.warnings] + [f"note: {n}" for n in self.notes]
                + [f"stale: {s}" for s in self.stale])

    def summary(self) -> str:
        s = (f"{self.root}: {self.n_valid}/{self.n_expected} frames complete and valid, {len(self.missing)} missing, "
             f"{len(self.corrupt)} corrupt")
        other = len(self.problems) - len(self.missing) - len(self.corrupt)
        if other:
            s += f", {other} other problem{'s' * (other != 1)}"
        if self.warnings:
            s += f", {len(self.warnings)} warning{'s' * (len(self.warnings) != 1)}"
        if self.notes:
            s += f", {len(self.notes)} note{'s' * (len(self.notes) != 1)}"
        if self.stale:
            s += ", made by an older renderer method (stale)"
        return s


def read_exr_header(path) -> dict:
    """The header attributes of an EXR file, without its pixels; :class:`DatasetError` if unreadable."""
    import OpenEXR  # imported lazily, as in vtcsuite.fileio: only the code paths touching EXR need it

    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            header = dict(f.header())
    except Exception as exc:  # the binding raises several types for damaged files
        raise DatasetError(f"{path}: not a readable EXR ({type(exc).__name__}: {exc})") from None
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in header.items()}


def _fmt_value(v) -> str:
    return repr(v) if not isinstance(v, str) or len(v) < 40 else repr(v[:12] + "...")


def _same(expected, found, *, float32=False) -> bool:
    """Equal values; numbers to the last bit of the stored precision (float32 in EXR headers), a
    non-finite expected number matching JSON's ``null``."""
    num = (int, float, np.integer, np.floating)
    if expected is None and isinstance(found, num) and not isinstance(found, bool):
        return not math.isfinite(float(found))  # JSON's null stands for a non-finite number (strict JSON)
    if isinstance(expected, num) and not isinstance(expected, bool):
        if found is None:
            return not math.isfinite(float(expected))
        if not isinstance(found, num) or isinstance(found, bool):
            return False
        e, f = float(expected), float(found)
        if float32:
            e, f = float(np.float32(e)), float(np.float32(f))
        if not (math.isfinite(e) and math.isfinite(f)):
            return e == f or (math.isnan(e) and math.isnan(f))
        return e == f or math.isclose(e, f, rel_tol=1e-12, abs_tol=1e-12)
    return expected == found


def _check_fields(where: str, expected: dict, found: dict, what_found: str, what_expected: str, problems: list,
                  *, float32=False):
    for key, ev in expected.items():
        if key not in found:
            problems.append(f"{where}: {key} absent from the {what_found}, {what_expected} {_fmt_value(ev)}")
        elif not _same(ev, found[key], float32=float32):
            problems.append(f"{where}: {key} = {_fmt_value(found[key])} in the {what_found}, "
                            f"{what_expected} {_fmt_value(ev)}")


def _check_manifest_itself(root: Path, m: dict, spec, problems: list):
    """Content digest, and the spec against its digest (which covers the textures' content, so a
    texture file changed since rendering shows here too)."""
    mp = root / MANIFEST
    if "content_digest" not in m:
        problems.append(f"{mp}: content_digest absent (a manifest written before vtcsuite kept one, or edited); "
                        "render the dataset again")
    else:
        d = manifest_content_digest(m)
        if d != m["content_digest"]:
            problems.append(f"{mp}: content_digest = {m['content_digest'][:16]}..., the manifest's contents hash to "
                            f"{d[:16]}... (the manifest was edited after it was written)")
    d = spec.digest
    if d != m["spec_digest"]:
        problems.append(f"{mp}: spec_digest = {m['spec_digest'][:16]}..., the manifest's spec hashes to {d[:16]}... "
                        "(the spec was edited after rendering, or a texture file changed)")
    return m["spec_digest"]


def _check_frames(root: Path, listed: dict, expected: dict, duplicates: list, r: VerifyResult, frame_dir="frames"):
    """The frame list, every file against its checksum, every header against its manifest entry.

    ``listed``: key -> manifest entry; ``expected``: key -> ``(relpath, attributes the spec implies)``.
    """
    for key, rel in duplicates:
        r.problems.append(f"{root / MANIFEST}: frames lists frame {key} more than once (again as {rel})")
    for key in sorted(set(listed) - set(expected), key=str):
        r.problems.append(f"{root / MANIFEST}: frames lists frame {key} ({listed[key]['path']}), which the spec "
                          "does not have")
    paths = set()
    for key, (rel, want) in expected.items():
        e = listed.get(key)
        p = root / rel
        if e is None:
            r.missing.append(rel)
            r.add("missing", f"{rel}: frame {key} not listed in the manifest")
            continue
        paths.add(e["path"])
        if e["path"] != rel:
            r.problems.append(f"{rel}: frame {key} is listed with path {e['path']!r}, expected {rel!r}")
        _check_fields(rel, want, e["attributes"], "manifest entry", "the spec implies", r.problems)
        if not p.is_file():
            r.missing.append(rel)
            r.add("missing", f"{rel}: listed in the manifest, absent from disk")
            continue
        found = sha256_file(p)
        if found != e["sha256"]:
            r.corrupt.append(rel)
            r.add("corrupt", f"{rel}: sha256 = {found[:16]}..., the manifest says {e['sha256'][:16]}...")
            continue
        # Same bytes as written; the header must still agree with the manifest entry (and so with the spec).
        try:
            header = read_exr_header(p)
        except DatasetError as exc:
            r.corrupt.append(rel)
            r.add("corrupt", f"{rel}: {exc}")
            continue
        _check_fields(rel, e["attributes"], header, "frame header", "the manifest says", r.problems, float32=True)
    tmp = set(stale_temporaries(root))
    for w in sorted(tmp):
        r.warnings.append(f"{w.relative_to(root)}: stale temporary file of a killed or unfinished write "
                          "(`vtcsuite render` again removes it)")
    fdir = root / frame_dir
    if fdir.is_dir():
        listed_paths = {e["path"] for e in listed.values()} | {rel for rel, _ in expected.values()}
        for f in sorted(fdir.rglob("*")):
            if f.is_file() and f not in tmp and str(f.relative_to(root)) not in listed_paths:
                r.add("stray", f"{f.relative_to(root)}: stray file, not a frame of the manifest")


def _index_entries(frames: list, key_of):
    listed, duplicates = {}, []
    for e in frames:
        k = key_of(e)
        if k in listed:
            duplicates.append((k, e["path"]))
        else:
            listed[k] = e
    return listed, duplicates


def defocus_frame_truth(spec, texture: str, index: int, *, spec_digest: str) -> dict:
    """The header attributes of defocus frame ``index`` of ``texture`` that its spec implies: ground truth
    (range, rate, acceleration, time, blur radius), camera, target and texture placement, and the spec
    digest. The renderer adds what only the render knows (seeds used, sample count, versions); ``verify``
    checks every header against this same function."""
    t_s, R, Rd, Rdd = spec.kinematics()[index]
    ren, tgt = spec.render, spec.target
    return {
        "range_mm": float(R), "range_rate_mm_s": float(Rd), "range_accel_mm_s2": float(Rdd), "time_s": float(t_s),
        "blur_radius_px": float(spec.blur_radius_px(R)), "texture": texture, "frame_index": int(index),
        "focus_distance_mm": spec.focus_distance_mm, "aperture_radius_mm": spec.aperture_radius_mm,
        "focal_length_px": spec.focal_length_px, "fov_x_deg": spec.fov_x_deg, "width_px": spec.width_px,
        "height_px": spec.height_px, "texel_mm": spec.texel["texel_mm"], "plane_size_mm": spec.size_mm,
        "illumination": tgt.illumination, "radiance_scale": float(tgt.radiance),
        "slant_x_deg": float(tgt.slant_deg[0]), "slant_y_deg": float(tgt.slant_deg[1]),
        "pixel_filter": spec.camera.pixel_filter, "spec_seed": int(ren.seed), "renderer_name": ren.renderer,
        "split_halves": int(bool(ren.split_halves)) if ren.renderer == "mitsuba" else 0,
        "spec_digest": spec_digest, **spec.texture_frame_attributes(texture)}


def defocus_expected_frames(spec, spec_digest: str) -> dict:
    """Per ``(texture, index)``: the frame's path and the attributes its spec implies (the defocus
    kind's ``frames``, :mod:`vtcsuite.scenes.kinds`)."""
    dist = spec.distances_mm
    return {(tex, i): (frame_relpath(tex, i, dist[i]), defocus_frame_truth(spec, tex, i, spec_digest=spec_digest))
            for tex, i in spec.frame_ids()}


def _parse_or_problem(parse, m, mp, problems):
    """The recorded spec, its file textures bound to the dataset's stored copies; None (the problems
    said) for a spec that does not parse, a stored copy missing or altered, or a texture with no file."""
    try:
        spec = parse(m["spec"], source=str(mp))
    except SpecError as exc:
        problems.append(f"{mp}: spec: {exc}")
        return None
    root = Path(mp).parent
    bad = texture_store.check_stored(root)
    spec = texture_store.bind(spec, root)
    altered = _altered_stored_textures(root)  # a copy there but altered: not "the dataset stores no copy"
    bad += [f"{mp}: {line}" for line in texture_store.missing_sources(root, spec)
            if not any(line.startswith(f"texture {name!r}: ") for name in altered)]
    problems.extend(bad)
    return None if bad else spec


def _altered_stored_textures(root: Path) -> dict:
    """``{name: relpath}`` of the dataset's stored texture copies that are there (plain files) but no longer
    hash to their names (:func:`~vtcsuite.scenes.texture_store.check_stored` says so, naming each)."""
    try:
        index = texture_store.read_index(root) or {}
    except DatasetError:
        return {}
    intact = texture_store.stored_files(root)
    out = {}
    for name, e in index.items():
        p = root / e["file"]
        if name not in intact and Path(e["file"]).parts[:1] == (texture_store.TEXTURES_DIR,) \
                and p.is_file() and not p.is_symlink():
            out[name] = e["file"]
    return out


def _check_texture_records(mp, want: dict, listed: dict, problems: list) -> None:
    """The manifest's ``textures`` against the records the texture library gives for the spec's textures:
    each present with the same fields, none the spec does not use."""
    for t, rec in want.items():
        got = listed.get(t)
        if got is None:
            problems.append(f"{mp}: textures lists no {t!r}")
        else:
            _check_fields(f"{mp}: textures.{t}", rec, got, "manifest", "the texture library says", problems)
    for t in sorted(set(listed) - set(want)):
        problems.append(f"{mp}: textures lists {t!r}, which the spec does not use")


def dataset_stale_reason(m: dict) -> str | None:
    """One line when the manifest ``m``'s frames were made by a renderer method other than this vtcsuite's
    (:mod:`vtcsuite.provenance`), naming the method recorded and the current one; None when current."""
    dkind = dataset_kind_of(m)
    if not dkind.records_method:
        return None
    kind = dkind.name  # a kind with its own method part (provenance.KIND_METHODS: scene) is checked too
    render = (m.get("spec") or {}).get("render", {})
    renderer = render.get("renderer")
    auto = renders_auto(render)  # the convergence rule's part (OPTION_METHODS)
    recorded = sorted({str(e.get("attributes", {}).get("renderer_method")) for e in m.get("frames", [])
                       if e.get("attributes", {}).get("renderer_method") is not None})
    missing = any(e.get("attributes", {}).get("renderer_method") is None for e in m.get("frames", []))
    if not m.get("frames"):
        rec = (m.get("renderer_method") or {}).get("method")
        return stale_reason(renderer, rec, kind, auto=auto) if renderer else None
    reasons = [stale_reason(renderer, r, kind, auto=auto) for r in recorded] + (
        [stale_reason(renderer, None, kind, auto=auto)] if missing else [])
    reasons = [r for r in reasons if r]
    if not reasons:
        return None
    return reasons[0] + (f" (and frames of {len(reasons) - 1} other method(s))" if len(reasons) > 1 else "") + \
        f"; `vtcsuite render --overwrite` re-renders it with {method_id(renderer, kind, auto=auto)}"


def _check_plate_records(mp, want: list, listed: list, problems: list) -> None:
    """The manifest's ``plates`` against the spec's: as many, each with the same fields."""
    if len(listed) != len(want):
        problems.append(f"{mp}: plates lists {len(listed)} plates, the spec has {len(want)}")
    for k, (want_p, got_p) in enumerate(zip(want, listed)):
        _check_fields(f"{mp}: plates[{k}]", want_p, got_p, "manifest", "the spec implies", problems)


def _check_texel_record(mp, want: dict, listed: dict, problems: list) -> None:
    _check_fields(f"{mp}: texel", want, listed, "manifest", "the spec implies", problems)


#: A manifest table besides ``frames`` (a kind's ``manifest_records``, :mod:`vtcsuite.scenes.kinds`) ->
#: ``(what the spec implies it holds, the check of the manifest's against it)``.
MANIFEST_RECORDS = {
    "textures": (lambda spec: spec.texture_records(), _check_texture_records),
    "texel": (lambda spec: spec.texel, _check_texel_record),
    "plates": (lambda spec: spec.plate_records(), _check_plate_records),
}


def manifest_records(spec, kind: SpecKind) -> dict:
    """The manifest tables besides ``frames`` that a dataset of ``spec`` holds: what the renderer writes
    and ``verify`` compares (:data:`MANIFEST_RECORDS`)."""
    return {name: MANIFEST_RECORDS[name][0](spec) for name in kind.manifest_records}


def _unconverged_notes(m: dict) -> list:
    """One note per frame of ``render.spp = "auto"`` that reached the sample ceiling before its bias
    target (valid data, flagged)."""
    notes = []
    for e in m["frames"]:
        a = e["attributes"]
        if a.get("converged") == 0:
            est = a.get("iqm_bias_estimate")
            est = f"{est:+.2%}" if isinstance(est, (int, float)) else "not finite"
            notes.append(f"{e['path']}: did not converge: estimated IQM bias {est} against render.target_iqm_bias "
                         f"= {a.get('target_iqm_bias')!r} at {a.get('spp')} spp (render.spp_max = {a.get('spp_max')})")
    return notes


def verify_manifest(root, m: dict, kind: SpecKind) -> VerifyResult:
    """Verify the dataset at ``root`` of manifest ``m`` and kind ``kind`` (see :func:`verify_dataset`).

    The same chain for every kind; what differs is the kind's data (:mod:`vtcsuite.scenes.kinds`): its
    spec ``parser``, its ``manifest_records``, its ``frames`` (path and implied header of every frame),
    its ``reader_keys`` (a frame's key) and whether it ``records_method`` (stale data).
    """
    root = Path(root)
    mp = root / MANIFEST
    r = VerifyResult(root)
    spec = _parse_or_problem(kind.part("parser"), m, mp, r.problems)
    if spec is None:
        return r
    digest = _check_manifest_itself(root, m, spec, r.problems)
    for name, want in manifest_records(spec, kind).items():
        MANIFEST_RECORDS[name][1](mp, want, m[name], r.problems)
    expected = kind.part("frames")(spec, digest)
    r.n_expected = len(expected)
    key_of = lambda e: frame_key(e, kind.reader_keys)  # noqa: E731
    listed, dup = _index_entries(m["frames"], key_of)
    j = read_journal(root)
    if j is not None:  # a run that did not end: its frames committed after the last checkpoint count too
        m = {**m, "frames": _merged_frames(m["frames"], j.entries, key_of)}
        new = 0
        for e in j.entries:
            try:
                k = key_of(e)
            except (KeyError, TypeError, ValueError):
                r.problems.append(f"{j.path}: a frame entry lacks the attributes {kind.reader_keys} ({e.get('path')})")
                continue
            new += listed.get(k) != e
            listed[k] = e
        r.problems.extend(j.problems)
        if j.header is not None and j.header.get("spec_digest") != digest:
            r.problems.append(f"{j.path}: spec_digest {str(j.header.get('spec_digest'))[:16]}..., the manifest's "
                              f"{str(digest)[:16]}...")
        r.warnings.append(f"{JOURNAL}: the frame journal of a render that did not end ({new} frame(s) committed after "
                          f"the manifest's last checkpoint{'; its last line torn' if j.torn else ''}); `vtcsuite "
                          "render` again completes the manifest and removes it")
    _check_frames(root, listed, expected, dup, r)
    stale = dataset_stale_reason(m)
    if stale:
        r.stale.append(stale)
    r.notes.extend(_unconverged_notes(m))
    return r


def sequence_frame_truth(spec, index: int, truth: dict, *, spec_digest: str) -> dict:
    """The header attributes of sequence frame ``index`` that its spec implies (``truth``: its row of
    ``spec.ground_truth()``): pose, relative motion, true TTC, intrinsics, texture and render settings.
    The renderer adds its name and sample count; ``verify`` checks every header against this function."""
    K = spec.intrinsics
    ren, tgt = spec.render, spec.target
    g = truth
    return {"frame_index": int(index), **{n: g[n] for n in SEQUENCE_FRAME_ATTRIBUTES if n in g},
            "ttc_centre_s": float(g["ttc_centre_s"]), "fx_px": K.fx, "fy_px": K.fy, "xc_px": K.xc, "yc_px": K.yc,
            "texture": tgt.texture, "texel_mm": float(tgt.texel_mm), "supersample": int(ren.supersample),
            "noise_std": float(ren.noise_std), "seed": int(ren.seed), "spec_digest": spec_digest,
            "plane_origin_mm": ",".join(f"{v:.9g}" for v in g["plane_origin_mm"]),
            "plane_axes": ",".join(f"{v:.9g}" for row in g["plane_axes"] for v in row)}


def sequence_expected_frames(spec, spec_digest: str) -> dict:
    """Per frame index: the frame's path and the attributes its spec implies (the sequence kind's ``frames``)."""
    return {k: (sequence_frame_relpath(k), sequence_frame_truth(spec, k, g, spec_digest=spec_digest))
            for k, g in enumerate(spec.ground_truth())}


def scene_frame_relpath(index: int, slice_index: int, focus_distance_mm: float) -> str:
    """``frames/<index>_s<slice>_F<focus>mm.exr``."""
    return f"frames/{index:03d}_s{slice_index:02d}_F{focus_distance_mm:08.2f}mm.exr"


def scene_frame_truth(spec, index: int, slice_index: int, *, spec_digest: str, plates=None) -> dict:
    """The header attributes of scene frame ``(index, slice_index)`` that its spec implies: the camera's
    advance, speed and focus, the range seen at the image centre with its exact rates
    (:func:`vtcsuite.scenes.geometry.depth_derivatives`), the depth and signed blur ranges over the
    frame's pixel centres, the channel list and the settings. ``verify`` checks every header against it."""
    t_s, s, v, a = spec.kinematics()[index]
    R0 = spec.focus_distances_mm[slice_index]
    plates = spec.plates() if plates is None else plates
    W, H, f = spec.width_px, spec.height_px, spec.focal_length_px
    centre = pixel_rays(W, H, f, cols=[0.5 * W], rows=[0.5 * H])
    Zc, Zd, Zdd, idx = depth_derivatives(plates, centre, camera_z_mm=s, speed_mm_s=v, accel_mm_s2=a)
    Z, _ = depth_map(plates, W, H, f, camera_z_mm=s)
    coc = coc_map(Z, aperture_radius_mm=spec.aperture_radius_mm, f_px=f, focus_distance_mm=R0)
    ren = spec.render
    chans = spec.channels() + (["Y_a", "Y_b"] if ren.split_halves and ren.renderer == "mitsuba" else [])
    coc_c = float(spec.coc_px(Zc[0], R0))
    return {
        "frame_index": int(index), "slice_index": int(slice_index), "time_s": float(t_s), "camera_z_mm": float(s),
        "camera_speed_mm_s": float(v), "camera_accel_mm_s2": float(a), "focus_distance_mm": float(R0),
        "range_mm": float(Zc[0]), "range_rate_mm_s": float(Zd[0]), "range_accel_mm_s2": float(Zdd[0]),
        "blur_radius_px": abs(coc_c), "coc_centre_px": coc_c, "centre_plate": plates[int(idx[0])].name,
        "depth_min_mm": float(Z.min()), "depth_max_mm": float(Z.max()), "coc_min_px": float(coc.min()),
        "coc_max_px": float(coc.max()), "aperture_radius_mm": spec.aperture_radius_mm, "focal_length_px": f,
        "fov_x_deg": spec.fov_x_deg, "width_px": W, "height_px": H, "texture": spec.background.texture,
        "scene_type": spec.scene_type, "n_plates": len(plates), "channel_list": ",".join(chans),
        "pixel_filter": spec.camera.pixel_filter, "spec_seed": int(ren.seed), "renderer_name": ren.renderer,
        "split_halves": int(bool(ren.split_halves)) if ren.renderer == "mitsuba" else 0,
        "spec_digest": spec_digest}


def scene_expected_frames(spec, spec_digest: str) -> dict:
    """Per ``(index, slice_index)``: the frame's path and the attributes its spec implies (the scene kind's ``frames``)."""
    plates = spec.plates()
    focus = spec.focus_distances_mm
    return {(i, j): (scene_frame_relpath(i, j, focus[j]), scene_frame_truth(spec, i, j, spec_digest=spec_digest,
                                                                          plates=plates))
            for i, j in spec.frame_ids()}


def open_scene(root):
    """``(spec, frames, manifest)`` of a scene dataset: the spec, per frame ``((index, slice), path,
    attributes)`` in frame then slice order, and the manifest (:func:`open_kind`)."""
    return open_kind(root, "scene")


# -- stereo datasets (kind = "stereo") ---------------------------------------------------------------
def stereo_frame_relpath(realisation: int) -> str:
    """``frames/r<realisation:04d>.exr``."""
    return f"frames/r{int(realisation):04d}.exr"


def stereo_frame_truth(spec, realisation: int, *, spec_digest: str) -> dict:
    """The header attributes of stereo realisation ``realisation`` that its spec implies: the rig, the
    ground texture's offset, the seeds of both renders and of the sensor noise, the channels, the
    settings. ``verify`` checks every header against it."""
    dx, dz = spec.ground_offset_mm(realisation)
    chans = ("Y", "right.Y") + STEREO_TRUTH_CHANNELS
    return {"realisation": int(realisation), "baseline_mm": spec.baseline_mm,
            "camera_height_mm": spec.camera_height_mm, "pitch_deg": spec.pitch_deg, "fov_deg": spec.fov_deg,
            "focal_length_px": spec.focal_length_px(0), "rows_px": spec.rows_px, "cols_px": spec.cols_px,
            "ground_offset_x_mm": float(dx), "ground_offset_z_mm": float(dz),
            "seed_left": spec.render_seed(realisation, "left"), "seed_right": spec.render_seed(realisation, "right"),
            "noise_seed": spec.noise_seed(realisation), "sigma_dn": float(spec.noise.sigma_dn),
            "spp_requested": int(spec.render.spp), "sampler": spec.render.sampler, "texture": spec.ground.texture,
            "n_obstacles": len(spec.obstacles), "channel_list": ",".join(chans), "spec_digest": spec_digest}


def stereo_expected_frames(spec, spec_digest: str) -> dict:
    """Per realisation: the frame's path and the attributes its spec implies (the stereo kind's ``frames``)."""
    return {i: (stereo_frame_relpath(i), stereo_frame_truth(spec, i, spec_digest=spec_digest))
            for i in range(int(spec.render.realisations))}


def open_stereo(root):
    """``(spec, frames, manifest)`` of a stereo dataset: the spec, per realisation ``(realisation, path,
    attributes)`` in order, and the manifest (:func:`open_kind`)."""
    return open_kind(root, "stereo")


def verify_dataset(root) -> VerifyResult:
    """Check every link of a dataset's integrity chain; never trusts the manifest.

    1. the manifest against its schema (else :class:`DatasetError`) and against itself: its
       ``content_digest`` is the SHA-256 of its canonical contents (:func:`manifest_canonical`);
    2. its spec against ``spec_digest`` (recomputed with the recorded texture-file digests);
    3. its texture information and per-frame ground truth against what the spec implies
       (kinematics, blur radius, camera, texel; for sequences the poses and relative motion);
    4. its frame list: every frame of the spec listed once, at its path, no stray files;
    5. every frame file against its SHA-256, and every header against its manifest entry (to
       float32, the header's precision; a header read costs about 0.1 ms).

    Stale temporary files are warnings; frames of ``render.spp = "auto"`` that did not converge are
    notes (valid data, flagged). One chain for every dataset kind (:func:`verify_manifest`).
    """
    m = read_manifest(root)
    if m is None:
        raise DatasetError(f"{root}: no {MANIFEST} (not a dataset folder)")
    return verify_manifest(root, m, dataset_kind_of(m, f"{Path(root) / MANIFEST}"))


#: The override every reader names when it refuses a dataset that does not verify.
TRUST_DAMAGED_HELP = "forensic use: analyse a dataset that does not verify"


def require_verified(root, *, trust_damaged: bool = False, command: str = "analyze", stamp: bool = False,
                     manifest: dict | None = None) -> VerifyResult:
    """:func:`verify_dataset`, raising :class:`DatasetError` (naming the first problems and the
    override) unless the dataset verifies cleanly or ``trust_damaged`` is given.

    With ``stamp=True``, a matching verified stamp (:func:`verified_by_stamp`) stands for the full verify;
    with ``stamp=True`` or ``"refresh"`` (a full verify whatever the stamp says), a full verify that finds the
    dataset clean writes the stamp and one that does not removes it (``manifest``: the one already read)."""
    key = None
    stamp = stamp if stamp_path(root) is not None else False  # VTCSUITE_CACHE_DIR set empty: no stamps
    if stamp:
        r = verified_by_stamp(root, manifest) if stamp is True else None
        if r is not None:
            return r
        key = _stamp_key(root, manifest)  # taken before the verify: a change while it runs voids the stamp
    r = verify_dataset(root)
    if key is not None and r.clean:
        write_verified_stamp(root, r, key=key)
    elif stamp and not r.clean:
        with contextlib.suppress(OSError):
            stamp_path(root).unlink(missing_ok=True)
    if r.clean or trust_damaged:
        return r
    lines = r.lines()
    more = f" (and {len(lines) - 3} more)" if len(lines) > 3 else ""
    what = (f"dataset incomplete ({len(r.missing)} missing, {len(r.corrupt)} corrupt frames)" if r.missing or r.corrupt
            else f"{len(r.problems)} problem{'s' * (len(r.problems) != 1)}, {len(r.warnings)} warning"
                 f"{'s' * (len(r.warnings) != 1)}")
    altered = _altered_stored_textures(Path(root))
    if altered:  # render refuses a changed suite file (even with --overwrite): its own way out
        files = ", ".join(sorted(set(altered.values())))
        repair = (f"the dataset's stored texture copy {files} was altered: restore it, or move it out of the "
                  "dataset and run `vtcsuite render` again with the texture's source file at its path (render "
                  "stores a fresh copy)")
    else:
        repair = "`vtcsuite render` to repair it"
    raise DatasetError(f"{root} does not verify, {what}: {'; '.join(lines[:3])}{more}. Run `vtcsuite verify {root}` for the "
                       f"list, {repair}, or `vtcsuite {command} --trust-damaged` ({TRUST_DAMAGED_HELP})")


# -- the verified stamp: a re-open without the per-frame checksums -------------------------------------
#: A verified stamp records that a full :func:`verify_dataset` found a dataset clean, keyed by what that
#: verify read: the folder's real path, the manifest's ``content_digest``, and the size, mtime and inode of
#: every file below the folder (frames, manifest, the dataset's own textures, temporaries; not the lock, the
#: inventory or the derived outputs of ``analyze``), of every texture file the manifest names, and this
#: vtcsuite's version, dataset formats and method versions (a stamp written by another version is void). Stamps
#: live in the user's cache (``$VTCSUITE_CACHE_DIR``, else ``$XDG_CACHE_HOME/vtcsuite``, else
#: ``~/.cache/vtcsuite``; ``verified/<digest of the path>.json``), never in the dataset folder: opening a
#: dataset (an input of ``export`` or ``analyze``, a committed report's example) never writes into it, and
#: a read-only dataset gets one as well. A cache that cannot be written just means a full verify every open.
#: What a stamp cannot see: bytes changed in place with the size and mtime restored; ``verify`` (and
#: ``open_frames(verify="full")``) always reads every byte.
STAMP_FORMAT = "vtcsuite-verified/1"
CACHE_DIR_ENV = "VTCSUITE_CACHE_DIR"
#: The most stamps the cache keeps (the oldest go first): a few hundred bytes each.
STAMP_LIMIT = 4096
_STAMP_SKIP = {OUTPUT_LOCK, INVENTORY, "analysis.json", "ttc.json"}


def _stamp_dir() -> Path | None:
    """The stamps' folder: ``$VTCSUITE_CACHE_DIR/verified`` (set but empty: no stamps, as no texture cache,
    :func:`vtcsuite.scenes.textures.texture_cache_dir`), else below ``$XDG_CACHE_HOME`` or ``~/.cache``."""
    env = os.environ.get(CACHE_DIR_ENV)
    if env is not None and not env.strip():
        return None
    base = env or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                               "vtcsuite")
    return Path(base) / "verified"


def stamp_path(root) -> Path | None:
    """Where the verified stamp of the dataset folder ``root`` lives (see :data:`STAMP_FORMAT`); None: no stamps."""
    folder = _stamp_dir()
    return None if folder is None else folder / (sha256_bytes(os.path.realpath(root).encode())[:40] + ".json")


def _stamp_key(root, manifest: dict | None = None) -> str | None:
    """The digest of everything a full verify of ``root`` reads, by size, mtime and inode (None: no manifest)."""
    real = os.path.realpath(root)
    try:
        m = manifest if manifest is not None else read_manifest(real)
    except DatasetError:
        return None
    if m is None:
        return None
    files = []
    for dirpath, dirnames, filenames in os.walk(real):
        rel_dir = os.path.relpath(dirpath, real)
        if rel_dir == ".":
            dirnames[:] = [d for d in dirnames if d != "analysis"]
        for name in sorted(filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]):
            rel = name if rel_dir == "." else f"{rel_dir}/{name}"
            if rel in _STAMP_SKIP:
                continue
            try:
                st = os.lstat(os.path.join(dirpath, name))
            except OSError:
                continue
            files.append([rel, st.st_size, st.st_mtime_ns, st.st_ino, st.st_mode])
    textures = []
    for name in sorted((m.get("textures") or {}) if isinstance(m.get("textures"), dict) else {}):
        p = os.path.abspath(name)
        if os.path.isfile(p):
            st = os.stat(p)
            textures.append([p, st.st_size, st.st_mtime_ns, st.st_ino])
    body = {"format": STAMP_FORMAT, "root": real, "content_digest": m.get("content_digest"), "files": sorted(files),
            "textures": textures, "suite": _stamp_suite()}
    return sha256_bytes(_canonical_json(body).encode())


def _stamp_suite() -> dict:
    """What of this vtcsuite a stamp is keyed by: its version, the dataset formats and every method
    version (a stamp another version wrote says nothing about what this one's verify would find)."""
    import vtcsuite  # the package's root imports this module: its version is read at call time
    from vtcsuite.provenance import METHODS, PART_METHODS
    return {"version": vtcsuite.__version__, "formats": [FORMAT, SEQUENCE_FORMAT, JOURNAL_FORMAT],
            "methods": sorted(method_id(r) for r in METHODS),
            "kind_methods": sorted(f"{k}/{v['version']}" for k, v in PART_METHODS.items())}


def verified_by_stamp(root, manifest: dict | None = None) -> VerifyResult | None:
    """The clean :class:`VerifyResult` a matching verified stamp stands for, or None (no stamp, or anything
    it is keyed by has changed: then a full verify is due). Notes and the stale line are recomputed from
    the manifest (they depend on this vtcsuite's methods, not on the bytes)."""
    path = stamp_path(root)
    if path is None:
        return None
    try:
        rec = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != STAMP_FORMAT or not isinstance(rec.get("n_expected"), int):
        return None
    try:
        m = manifest if manifest is not None else read_manifest(root)
    except DatasetError:
        return None
    if m is None or rec.get("key") != _stamp_key(root, m):
        return None
    r = VerifyResult(Path(root), n_expected=rec["n_expected"], from_stamp=True)
    stale = dataset_stale_reason(m)
    if stale:
        r.stale.append(stale)
    r.notes.extend(_unconverged_notes(m))
    return r


def write_verified_stamp(root, result: VerifyResult, *, key: str | None = None) -> Path | None:
    """Record that ``result`` (a clean full verify of ``root``) holds while nothing it read changes; ``key``:
    :func:`_stamp_key` as taken before the verify. Returns the stamp's path, or None when it could not be
    written (the cache is not writable: opens then verify in full) or ``result`` is not clean."""
    if not result.clean or result.from_stamp or stamp_path(root) is None:
        return None
    key = key or _stamp_key(root)
    if key is None or key != _stamp_key(root):
        return None  # the folder changed while it was verified
    path = stamp_path(root)
    data = _canonical_json({"format": STAMP_FORMAT, "root": os.path.realpath(root), "key": key,
                            "n_expected": int(result.n_expected)}).encode()
    if not write_cache_file(path, data):
        return None
    try:
        _prune_stamps(path.parent)
    except OSError:
        return None
    return path


def _prune_stamps(folder: Path) -> None:
    """Keep the :data:`STAMP_LIMIT` newest stamps of the cache (only files named as stamps are touched)."""
    names = [n for n in os.listdir(folder) if len(n) == 45 and n.endswith(".json")
             and all(c in "0123456789abcdef" for c in n[:40])]
    if len(names) <= STAMP_LIMIT:
        return
    by_age = sorted(names, key=lambda n: os.stat(folder / n).st_mtime_ns)
    for n in by_age[:len(names) - STAMP_LIMIT]:
        with contextlib.suppress(OSError):
            os.unlink(folder / n)


# -- a snapshot: the frames committed so far, while a writer may be running ---------------------------
def dataset_snapshot(root) -> tuple[dict, list]:
    """``(manifest, frames)``: the manifest and every frame committed so far (its entries, and those of the
    frame journal of a job that is running or was killed), each frame file checked against its SHA-256.

    Reads without the lock (a writer may be running): the journal first, then the manifest (the writer removes
    the journal only after it has written the last manifest, so the two together list every frame committed
    when the journal was read); a torn last journal line (a line being written) is ignored. Raises
    :class:`DatasetError` naming the file for a manifest whose digest does not match its contents, a damaged
    journal line, or a frame whose file does not match its digest. The spec, the ground truth and the frames
    not yet committed are not checked here: a full verify does that when the dataset is at rest."""
    root = Path(root)
    j = read_journal(root)
    m = read_manifest(root)
    if m is None:
        raise DatasetError(f"{root}: no {MANIFEST} (not a dataset folder)")
    if m.get("content_digest") != manifest_content_digest(m):
        raise DatasetError(f"{root / MANIFEST}: its content_digest does not match its contents (edited after it was "
                           f"written); run `vtcsuite verify {root}`")
    kind = dataset_kind_of(m, f"{root / MANIFEST}")
    frames = m["frames"]
    if j is not None:
        if j.problems:
            raise DatasetError(f"{j.problems[0]}; run `vtcsuite verify {root}`")
        if j.header is not None and j.header.get("spec_digest") == m.get("spec_digest"):
            frames = _merged_frames(frames, j.entries, lambda e: frame_key(e, kind.reader_keys))
    for e in frames:
        p = root / e["path"]
        if not _safe_frame_path(e["path"]) or not p.is_file() or p.is_symlink():
            raise DatasetError(f"{p}: listed as committed, absent from disk (or not a plain file below frames/)")
        found = sha256_file(p)
        if found != e["sha256"]:
            raise DatasetError(f"{p}: sha256 = {found[:16]}..., its entry says {e['sha256'][:16]}...")
    return m, frames


# -- outputs derived from a dataset ---------------------------------------------------------------
#: What ``vtcsuite analyze`` (and ``vtcsuite ttc``) write into a dataset folder.
DERIVED_OUTPUTS = ("analysis.json", "analysis/*.csv", "ttc.json")


def remove_derived_outputs(folder) -> list:
    """Remove the analysis outputs (:data:`DERIVED_OUTPUTS`) the suite wrote into the dataset folder of
    ``folder`` (an open :class:`~vtcsuite.outputs.OutputFolder`); a user's file of the same pattern
    is kept. Returns the removed paths."""
    out = folder.root
    paths = {out / "analysis.json", out / "ttc.json", *(out / "analysis").glob("*.csv")}
    return folder.remove_owned(paths)


def check_analysis_matches(dataset_dir, analysis: dict, *, reference_dir=None, reference: dict | None = None,
                           trust_damaged: bool = False):
    """What a report checks before it writes anything; raises :class:`DatasetError` unless

    - the dataset (and the reference dataset) verify (:func:`require_verified`; ``trust_damaged``
      skips this, for forensic use),
    - ``analysis`` was made from the dataset at ``dataset_dir`` as it is now: its
      ``dataset_content_digest`` is the manifest's ``content_digest`` (likewise the reference),
    - a reference has the same textures and frames (ranges) as the dataset.
    """
    pairs = [(dataset_dir, analysis)] + ([(reference_dir, reference)] if reference is not None else [])
    for d, a in pairs:
        require_verified(d, trust_damaged=trust_damaged, command="report")
        m = read_manifest(d)
        if m is None:
            raise DatasetError(f"{d}: no {MANIFEST} (not a dataset folder)")
        got, want = a.get("dataset_content_digest"), m.get("content_digest")
        if got != want:
            raise DatasetError(f"{Path(d) / 'analysis.json'} was not made from the dataset in {d} (dataset_content_digest "
                               f"{str(got)[:16]}, the manifest's content_digest {str(want)[:16]}): run `vtcsuite analyze "
                               f"{d}` again")
    if reference is None:
        return
    ta, tr = list(analysis["textures"]), list(reference["textures"])
    if ta != tr:
        raise DatasetError(f"--reference {reference_dir}: textures {tr}, the dataset {dataset_dir} has {ta}")
    for t in ta:
        ra = [float(v) for v in analysis["textures"][t]["range_mm"]]
        rr = [float(v) for v in reference["textures"][t]["range_mm"]]
        if ra != rr:
            raise DatasetError(f"--reference {reference_dir}: texture {t!r} has frames at {_ranges(rr)} mm, the dataset "
                               f"{dataset_dir} at {_ranges(ra)} mm")


def _ranges(r):
    return f"{len(r)} ranges {r[0]:g}..{r[-1]:g}" if len(r) > 3 else str(r)
