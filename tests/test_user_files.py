"""The suite never deletes or replaces a file it did not write.

Fault injection: every command that writes runs into folders holding a user's files (dot files,
``*.tmp`` files, names that collide with the suite's outputs, sub-folders, symlinks to files and
folders outside), without and with ``--overwrite``; every user file must survive byte-identical
(checked by hash) and every symlink keep its target. Without ``--overwrite`` the command must
refuse before writing anything, naming the first foreign file. With it, the command runs, keeps the
user's files and never writes onto one (a colliding name is refused). The quick commands run here
in full; the long report commands (``reproduce``, ``dfd-report``, ``ttc-report``, ``stereo-report``,
``navigation-report``) are refused in CI at their first check and run in full under ``slow``.

Below the matrix: the inventory itself (journal, kill, compaction, forged manifests), the
containment rule (an output folder is never an input dataset, inside one or around one) and the
write guard every file write goes through.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import verify_dataset
from vtcsuite.errors import UsageError
from vtcsuite.fileio import require_output_scope, write_text_atomic
from vtcsuite.outputs import (
    INVENTORY,
    LOCK,
    ForeignFileError,
    check_not_inside_inputs,
    foreign_files,
    output_folder,
    read_inventory,
)

REPO = Path(__file__).resolve().parents[1]

SPEC = """name = "userfiles"
[camera]
resolution_px = [32, 24]
fov_x_deg = 30.0
aperture_radius_mm = 8.0
focus_distance_mm = 250.0
[target]
textures = ["checker"]
[trajectory]
start_mm = 900.0
stop_mm = 300.0
step_mm = 150.0
speed_mm_s = 100.0
[render]
renderer = "reference"
[iqm]
window_fraction = 0.5
Lc = 1
Lr = 1
"""
SEQ = """name = "seq"
kind = "sequence"
[camera]
resolution_px = [64, 48]
fx_px = 75.0
fy_px = 75.0
[target]
texture = "pebbles"
texel_mm = 0.5
[motion]
start_distance_mm = 1000.0
frames = 6
dt_s = 0.05
velocity_mm_s = [0.0, 0.0, -200.0]
[render]
renderer = "reference"
supersample = 1
[analysis]
levels = 2
"""
STUDY = """kind = "study"
name = "tiny"
base = "paper"
[overrides]
trajectory.step_mm = 200.0
trajectory.stop_mm = 500.0
iqm.Lc = 1
iqm.Lr = 1
render.renderer = "reference"
[grid]
textures = ["checker"]
aperture_radius_mm = [8.0]
resolution_px = [32]
"""

def digest_tree(root: Path) -> dict:
    """Every entry under ``root``: files by SHA-256, symlinks by target (not followed), folders as such."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        for name in dirnames + filenames:
            p = d / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = "link:" + os.readlink(p)
            elif p.is_file():
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                out[rel] = "dir"
    return out


def plant(folder: Path, outside: Path, *, collide=()) -> dict:
    """A user's files in ``folder``: the issue's dot ``*.tmp`` files, a README, a photo in a sub-folder,
    symlinks to a file and a folder outside, and files at the names in ``collide``; returns their
    digests (and the outside folder's, which must not change either)."""
    folder.mkdir(parents=True, exist_ok=True)
    outside.mkdir(parents=True, exist_ok=True)
    (outside / "precious.txt").write_text("outside, reached only through a symlink")
    files = {".thesis.tex.tmp": "a", "drafts/.chapter2.tmp": "b", "README.txt": "my notes",
             "mine/photo.jpg": "\xff\xd8 not really", ".hidden": "dot file",
             ".manifest.json.abcd1234.tmp": "looks like an old temporary"}
    for rel in collide:
        files[rel] = f"the user's own {rel}"
    for rel, text in files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    (folder / "link.txt").symlink_to(outside / "precious.txt")
    (folder / "linkdir").symlink_to(outside, target_is_directory=True)
    return {**{k: v for k, v in digest_tree(folder).items()}, "<outside>": digest_tree(outside)}


def intact(folder: Path, outside: Path, before: dict) -> list:
    """The user entries of ``before`` that changed or vanished."""
    now = digest_tree(folder)
    bad = [rel for rel, d in before.items() if rel != "<outside>" and now.get(rel) != d]
    if digest_tree(outside) != before["<outside>"]:
        bad.append("<outside>")
    return bad


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Spec files and an analysed dataset every command of the matrix reads."""
    base = tmp_path_factory.mktemp("inputs")
    (base / "spec.toml").write_text(SPEC)
    (base / "seq.toml").write_text(SEQ)
    (base / "study.toml").write_text(STUDY)
    ds = base / "ds"
    assert main(["render", str(base / "spec.toml"), "--out", str(ds), "--quiet"]) == 0
    assert main(["analyze", str(ds)]) == 0
    return base


#: command -> (argv builder given (inputs, out), an output name it writes, runs in CI in full)
COMMANDS = {
    "render": (lambda i, o: ["render", str(i / "spec.toml"), "--out", str(o), "--quiet"], "manifest.json", True),
    "report": (lambda i, o: ["report", str(i / "ds"), "--out", str(o)], "index.html", True),
    "export": (lambda i, o: ["export", str(i / "ds"), "--out", str(o)], "export.json", True),
    "ttc": (lambda i, o: ["ttc", str(i / "seq.toml"), "--out", str(o)], "ttc.json", True),
    "theory": (lambda i, o: ["theory", "--out", str(o)], "index.html", True),
    "predict": (lambda i, o: ["predict", str(i / "spec.toml"), "--out", str(o), "--no-cost"], "predict.json", True),
    "reports-index": (lambda i, o: ["reports-index", str(o)], "index.html", True),
    "study": (lambda i, o: ["study", str(i / "study.toml"), "--out", str(o), "--workers", "1", "--quiet"],
              "study.json", True),
    "navigate": (lambda i, o: ["navigate", "world_obstacle", "--out", str(o), "--controller", "oracle", "--steps", "1",
                               "--quiet"], "run.json", True),
    "validate-renderer": (lambda i, o: ["validate-renderer", "--out", str(o), "--quick"], "README.md", False),
    "stereo": (lambda i, o: ["stereo", "stereo_gravel", "--out", str(o), "--realisations", "3", "--quiet"],
               "results.json", False),
    "reproduce": (lambda i, o: ["reproduce", "--out", str(o / "work"), "--report", str(o), "--quiet"], "summary.md",
                  False),
    "dfd-report": (lambda i, o: ["dfd-report", "--out", str(o), "--data", str(o / "work"), "--quiet"], "README.md",
                   False),
    "ttc-report": (lambda i, o: ["ttc-report", "--out", str(o), "--data", str(o / "work")], "summary.md", False),
    "stereo-report": (lambda i, o: ["stereo-report", "--out", str(o), "--data", str(o / "work"), "--quiet"],
                      "README.md", False),
    "navigation-report": (lambda i, o: ["navigation-report", "--out", str(o), "--data", str(o / "work"), "--quiet"],
                          "README.md", False),
}


def _quick(name):
    return [pytest.param(name, marks=()) if COMMANDS[name][2] else pytest.param(name, marks=pytest.mark.slow)]


@pytest.mark.parametrize("name", list(COMMANDS))
def test_refused_without_overwrite_and_nothing_written(name, inputs, tmp_path, capsys):
    """Every writing command refuses a folder of the user's files at its first check: exit 2, one line
    naming a user file, not one entry added, changed or removed."""
    out, outside = tmp_path / "out", tmp_path / "outside"
    plant(out, outside)
    before = digest_tree(out)
    assert main(COMMANDS[name][0](inputs, out)) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"vtcsuite {name}: error: ") and "holds files the suite did not write" in err, err
    assert digest_tree(out) == before


@pytest.mark.parametrize("name", [n for c in COMMANDS for n in _quick(c)])
def test_overwrite_keeps_every_user_file(name, inputs, tmp_path, capsys):
    """With --overwrite the command runs; every user file survives byte-identical, symlinks keep their
    targets and nothing outside is touched; the command says what it kept. Then a second run (the suite's
    files replaced, the user's kept) leaves them as well."""
    out, outside = tmp_path / "out", tmp_path / "outside"
    before = plant(out, outside)
    argv = COMMANDS[name][0](inputs, out) + ["--overwrite"]
    assert main(argv) == 0, capsys.readouterr().err
    assert "kept" in capsys.readouterr().err
    assert intact(out, outside, before) == []
    assert (out / INVENTORY).is_file()
    if COMMANDS[name][2]:  # a second run of the quick ones: the suite's files replaced, the user's kept
        assert main(argv) == 0
        assert intact(out, outside, before) == []
    # what the suite wrote is exactly what the inventory lists (the user's files are not in it)
    assert not set(read_inventory(out)) & {k for k in before if k != "<outside>"}


@pytest.mark.parametrize("name", [n for c in COMMANDS for n in _quick(c)])
def test_a_user_file_at_an_output_name_is_never_replaced(name, inputs, tmp_path, capsys):
    """A user's file where the command writes one of its outputs: refused with --overwrite too (exit 2,
    naming it), the file byte-identical."""
    out, outside = tmp_path / "out", tmp_path / "outside"
    before = plant(out, outside, collide=(COMMANDS[name][1],))
    assert main(COMMANDS[name][0](inputs, out) + ["--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert COMMANDS[name][1] in err and ("not written by the suite" in err or "was not written" in err), err
    assert intact(out, outside, before) == []


def test_analyze_keeps_the_users_files_in_the_dataset(inputs, tmp_path):
    """``analyze`` writes into the dataset: a user's README, an annotation beside a frame and their own
    ``analysis/my_fit.csv`` survive it, and a user's file at an analysis CSV's name is refused."""
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(inputs / "ds", ds, symlinks=True)
    mine = {ds / "README.txt": "x", ds / "analysis" / "my_fit.csv": "a,b\n", ds / "notes" / "frame0.txt": "seen"}
    for p, t in mine.items():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(t)
    assert main(["analyze", str(ds)]) == 0
    assert {p: p.read_text() for p in mine} == mine
    (ds / "analysis" / "checker.csv").unlink()  # the suite's, removed; the user puts their own there
    (ds / "analysis" / "checker.csv").write_text("mine")
    assert main(["analyze", str(ds)]) == 2
    assert (ds / "analysis" / "checker.csv").read_text() == "mine"


def test_the_issues_render_case(tmp_path):
    """The audit's case: dot ``*.tmp`` files under --out were deleted by a render and by its resume."""
    x = tmp_path / "x"
    (x / "drafts").mkdir(parents=True)
    (x / ".thesis.tex.tmp").write_text("a")
    (x / "drafts" / ".chapter2.tmp").write_text("b")
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    assert main(["render", str(spec), "--out", str(x), "--quiet"]) == 2
    assert main(["render", str(spec), "--out", str(x), "--quiet", "--overwrite"]) == 0
    assert main(["render", str(spec), "--out", str(x), "--quiet", "--overwrite"]) == 0  # a resume
    assert (x / ".thesis.tex.tmp").read_text() == "a" and (x / "drafts" / ".chapter2.tmp").read_text() == "b"
    assert verify_dataset(x).clean


def test_overwrite_of_another_specs_dataset_removes_only_the_suites_files(inputs, tmp_path):
    """The audit's case: --overwrite over another spec's dataset removed all of frames/ and every
    analysis CSV, the user's README, photo, annotation and fit included."""
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(inputs / "ds", ds, symlinks=True)
    mine = {ds / "README.txt": "x", ds / "frames" / "mine" / "photo.jpg": "p",
            ds / "frames" / "checker" / "000.note": "annotation", ds / "analysis" / "my_fit.csv": "a,b\n"}
    for p, t in mine.items():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(t)
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("step_mm = 150.0", "step_mm = 300.0"))
    assert main(["render", str(other), "--out", str(ds), "--quiet"]) == 2  # another spec: refused
    assert main(["render", str(other), "--out", str(ds), "--quiet", "--overwrite"]) == 0
    assert {p: p.read_text() for p in mine} == mine
    assert not (ds / "analysis.json").exists() and not (ds / "analysis" / "checker.csv").exists()
    assert len(json.loads((ds / "manifest.json").read_text())["frames"]) == 3


@pytest.mark.parametrize("where", ["itself", "symlink", "frames", "parent"])
def test_report_out_is_never_the_dataset_inside_it_or_around_it(inputs, tmp_path, where, capsys):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(inputs / "ds", ds, symlinks=True)
    before = digest_tree(ds)
    out = {"itself": ds, "symlink": tmp_path / "link", "frames": ds / "frames", "parent": tmp_path}[where]
    if where == "symlink":
        out.symlink_to(ds, target_is_directory=True)
    for extra in ([], ["--overwrite"]):
        assert main(["report", str(ds), "--out", str(out), *extra]) == 2
        assert "input dataset" in capsys.readouterr().err
    assert digest_tree(ds) == before and verify_dataset(ds).clean


def test_containment_through_symlinks(tmp_path):
    ds = tmp_path / "ds"
    (ds / "frames").mkdir(parents=True)
    (tmp_path / "alias").symlink_to(ds, target_is_directory=True)
    for out in (ds, tmp_path / "alias", tmp_path / "alias" / "frames", tmp_path):
        with pytest.raises(UsageError, match="input dataset"):
            check_not_inside_inputs(out, [("dir", ds)])
    check_not_inside_inputs(tmp_path / "beside", [("dir", ds)])


# -- the inventory and the guard ------------------------------------------------------------------------
def test_guard_refuses_a_user_file_and_records_the_suites(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "theirs.txt").write_text("theirs")
    with output_folder(out, overwrite=True):
        write_text_atomic(out / "ours.txt", "ours")
        with pytest.raises(ForeignFileError, match="theirs.txt was not written by the suite"):
            write_text_atomic(out / "theirs.txt", "replaced?")
        write_text_atomic(out / "ours.txt", "ours again")  # the suite's own: replaced
    assert (out / "theirs.txt").read_text() == "theirs"
    inv = read_inventory(out)
    assert set(inv) == {"ours.txt"} and inv["ours.txt"]["sha256"] == hashlib.sha256(b"ours again").hexdigest()
    lines = (out / INVENTORY).read_text().splitlines()
    assert json.loads(lines[0]) == {"format": "vtcsuite-inventory/1"} and len(lines) == 2  # compacted


def test_an_edited_suite_file_becomes_the_users(tmp_path):
    out = tmp_path / "o"
    with output_folder(out):
        write_text_atomic(out / "index.html", "<p>ours</p>")
    (out / "index.html").write_text("<p>my edit</p>")
    assert foreign_files(out) == [out / "index.html"]
    with pytest.raises(UsageError, match="index.html"):
        with output_folder(out):
            pass
    with output_folder(out, overwrite=True):
        with pytest.raises(ForeignFileError, match="changed since the suite wrote it"):
            write_text_atomic(out / "index.html", "<p>ours</p>")
    assert (out / "index.html").read_text() == "<p>my edit</p>"


def test_a_write_killed_between_journal_and_rename_stays_the_suites(tmp_path):
    """A pending journal line (written before the rename, with the previous and the new digest) keeps the
    file the suite's after a kill, if it holds one of them; edited since, it is the user's. A torn last
    line is ignored; the next open compacts the journal to the same bytes as an uninterrupted run."""
    out = tmp_path / "o"
    with output_folder(out):
        write_text_atomic(out / "a.txt", "a")
    clean = (out / INVENTORY).read_bytes()
    new = hashlib.sha256(b"b").hexdigest()
    with open(out / INVENTORY, "ab") as f:  # killed: b.txt renamed into place, its record never written
        f.write(json.dumps({"path": "b.txt", "pending": True, "prev": None, "new": new}).encode() + b'\n{"path": "c.tx')
    (out / "b.txt").write_text("b")
    assert foreign_files(out) == []
    (out / "b.txt").write_text("the user's edit after the crash")
    assert foreign_files(out) == [out / "b.txt"]
    with output_folder(out, overwrite=True):
        with pytest.raises(ForeignFileError, match="changed since the suite wrote it"):
            write_text_atomic(out / "b.txt", "b")
    assert (out / "b.txt").read_text() == "the user's edit after the crash"
    (out / "b.txt").unlink()
    with output_folder(out):
        pass
    assert (out / INVENTORY).read_bytes() == clean


def test_inventory_paths_outside_the_folder_are_ignored(tmp_path):
    """A received folder whose inventory names ``../sibling.txt`` (with its digest) or an absolute path
    must not make the suite remove that file."""
    (tmp_path / "sibling.txt").write_text("s")
    out = tmp_path / "o"
    out.mkdir()
    sha = hashlib.sha256(b"s").hexdigest()
    lines = [{"format": "vtcsuite-inventory/1"}, {"path": "../sibling.txt", "sha256": sha, "size": 1},
             {"path": str(tmp_path / "sibling.txt"), "sha256": sha, "size": 1}]
    (out / INVENTORY).write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    with output_folder(out, overwrite=True) as f:
        f.remove_owned()
    assert (tmp_path / "sibling.txt").read_text() == "s"


def test_nothing_is_removed_or_hashed_through_a_symlinked_folder(tmp_path):
    """A dataset whose ``frames`` is a symlink to the user's folder: its manifest lists ``frames/t/000.exr``;
    the file behind the link is neither adopted nor removed, by --overwrite or by analyze's open."""
    from vtcsuite.datasets import FORMAT, stamp_manifest

    user = tmp_path / "user"
    (user / "t").mkdir(parents=True)
    (user / "t" / "000.exr").write_text("mine")
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "frames").symlink_to(user, target_is_directory=True)
    sha = hashlib.sha256(b"mine").hexdigest()
    (ds / "manifest.json").write_text(json.dumps(stamp_manifest({"format": FORMAT, "frames": [
        {"path": "frames/t/000.exr", "sha256": sha}]})))
    with output_folder(ds, overwrite=True) as f:
        f.remove_owned()
    assert (user / "t" / "000.exr").read_text() == "mine"
    assert "frames/t/000.exr" not in read_inventory(ds)


def test_a_symlinked_lock_or_inventory_is_never_written_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    for name in (LOCK, INVENTORY):
        out = tmp_path / name.strip(".")
        out.mkdir()
        (out / name).symlink_to(victim)
        assert foreign_files(out) == [out / name]
        with pytest.raises(UsageError, match="not a regular file"):
            with output_folder(out, overwrite=True):
                pass
    assert victim.read_text() == "precious"


def test_a_failed_open_never_removes_another_writers_lock(tmp_path):
    """Two writers into one new folder: the one refused by the lock removes nothing of the holder's."""
    out = tmp_path / "new"
    with output_folder(out):
        write_text_atomic(out / "a.md", "a")
        with pytest.raises(UsageError, match="is being written by"):
            with output_folder(out, independent=True):  # a second writer (its own lock, as another process)
                pass
        assert (out / LOCK).is_file() and (out / INVENTORY).is_file()
    assert set(read_inventory(out)) == {"a.md"}


def test_a_temporary_in_a_folder_whose_first_write_died_is_the_suites(tmp_path):
    """A write killed in a folder it had just created (the first frame of a texture): the folder was
    journalled first, so its temporary is recognised and cleaned, and the resume is not refused."""
    from vtcsuite.outputs import stale_temporaries

    out = tmp_path / "o"
    with output_folder(out) as f:
        f.note_folder(out / "frames" / "new")
        (out / "frames" / "new").mkdir(parents=True)
        (out / "frames" / "new" / ".000.exr.abcd1234.vtcsuite.tmp").write_bytes(b"half")
    assert foreign_files(out) == []
    assert stale_temporaries(out) == [out / "frames" / "new" / ".000.exr.abcd1234.vtcsuite.tmp"]


def test_a_symlinked_output_root_is_read_where_it_points(tmp_path):
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("n")
    (tmp_path / "out").symlink_to(user, target_is_directory=True)
    assert foreign_files(tmp_path / "out") == [tmp_path / "out" / "notes.txt"]
    with pytest.raises(UsageError, match="notes.txt"):
        with output_folder(tmp_path / "out"):
            pass


def test_symlinked_folders_are_never_followed(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("k")
    out = tmp_path / "o"
    with output_folder(out):
        write_text_atomic(out / "sub" / "ours.txt", "o")
    (out / "sub" / "link").symlink_to(outside, target_is_directory=True)
    assert foreign_files(out) == [out / "sub" / "link"]
    with output_folder(out, overwrite=True) as f:
        f.remove_owned()
    assert (outside / "keep.txt").read_text() == "k" and (out / "sub" / "link").is_symlink()


def test_a_forged_manifest_cannot_vouch_for_files_outside_frames(tmp_path):
    """A dataset's manifest proves its frames (datasets made before inventories); a forged one listing
    ``../thesis.tex`` or ``README.txt`` proves nothing outside ``frames/``."""
    from vtcsuite.datasets import FORMAT, stamp_manifest

    (tmp_path / "thesis.tex").write_text("t")
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "README.txt").write_text("r")
    m = stamp_manifest({"format": FORMAT, "frames": [{"path": "../thesis.tex"}, {"path": "README.txt"},
                                                     {"path": "frames/../../thesis.tex"}]})
    (ds / "manifest.json").write_text(json.dumps(m))
    assert foreign_files(ds) == [ds / "README.txt"]
    with output_folder(ds, overwrite=True) as f:
        f.remove_owned()
    assert (tmp_path / "thesis.tex").read_text() == "t" and (ds / "README.txt").read_text() == "r"


def test_a_users_dot_lock_is_not_the_suites(tmp_path):
    """The lock is ``.vtcsuite.lock``; a user's ``.lock`` (the old name) outside a dataset is theirs,
    never truncated."""
    out = tmp_path / "o"
    out.mkdir()
    (out / ".lock").write_text("my lock")
    with output_folder(out, overwrite=True):
        pass
    assert (out / ".lock").read_text() == "my lock" and (out / LOCK).is_file()


def test_strict_mode_refuses_a_write_outside_every_output_folder(tmp_path):
    require_output_scope(True)
    try:
        with pytest.raises(RuntimeError, match="outside every open output folder"):
            write_text_atomic(tmp_path / "stray.txt", "x")
        with output_folder(tmp_path / "o"):
            write_text_atomic(tmp_path / "o" / "fine.txt", "x")
    finally:
        require_output_scope(False)
    assert not (tmp_path / "stray.txt").exists()


def test_a_report_may_hold_the_dataset_its_own_command_made(inputs, tmp_path):
    """``reproduce --full`` (and ``--out X/work --report X``) writes its datasets inside its report folder: the
    library's report writer accepts a folder around the dataset (only the command line, whose dataset is the
    user's input, refuses it), never the dataset itself or a folder inside it; the dataset still verifies."""
    import shutil

    from vtcsuite.experiments.defocus_report import write_report

    ds = tmp_path / "rep" / "work" / "ds"
    shutil.copytree(inputs / "ds", ds, symlinks=True)
    write_report(ds, tmp_path / "rep")
    assert (tmp_path / "rep" / "index.html").is_file() and verify_dataset(ds).clean
    for bad in (ds, ds / "frames"):
        with pytest.raises(UsageError, match="input dataset"):
            write_report(ds, bad)
