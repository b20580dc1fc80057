"""The frame index that scales: the journal, checkpoints, kills, the verified stamp and snapshots.

References come from independent routes: the bytes a dataset had when the manifest was rewritten after
every frame (``commit_frame`` in a loop, the old route), an uninterrupted render of the same spec, the
constant arrays a toy render wrote, and a brute-force replay of the checkpoint rule. The per-frame
overhead's flatness is a benchmark (``benchmarks/bench_index.py``), not a test.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vtcsuite.datasets as ds
from vtcsuite.datasets import (
    CHECKPOINT_FRACTION,
    FORMAT,
    JOURNAL,
    LOCK,
    DatasetError,
    commit_frame,
    dataset_lock,
    prepare_output,
    read_journal,
    read_manifest,
    stamp_path,
    verify_dataset,
    write_manifest,
)
from vtcsuite.fileio import sha256_file, to_jsonable
from vtcsuite.outputs import INVENTORY, foreign_files, output_folder
from vtcsuite.reader import open_frames
from vtcsuite.render.job import FrameTask, render_dataset, run_frame_job
from vtcsuite.scenes.spec import load_spec, parse_spec

REPO = Path(__file__).resolve().parents[1]

TOY_SPEC = {"name": "toy", "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                                      "focus_distance_mm": 200.0},
            "target": {"textures": ["checker"]},
            "trajectory": {"start_mm": 900.0, "stop_mm": 500.0, "step_mm": 200.0, "speed_mm_s": 10.0},
            "render": {"renderer": "reference"}}
TOY = parse_spec(copy.deepcopy(TOY_SPEC), source="toy")


def toy_manifest():
    return {"format": FORMAT, "kind": "sequence", "spec": TOY.data, "spec_digest": TOY.digest, "spec_source": "toy",
            "frames": []}


def toy_render(k):
    attrs = {**dict.fromkeys(ds.SEQUENCE_FRAME_ATTRIBUTES, 0.0), "frame_index": k, "texture": "toy",
             "spec_digest": TOY.digest, "value": float(k) + 0.5, "not_finite": float("nan"),
             "numpy_value": np.float32(k / 3), "label": "fr\u00e9quence \u2713"}
    return np.full((8, 8), k + 0.5, np.float32), {}, attrs


def toy_tasks(n):
    return [FrameTask(k, f"frames/{k:04d}.exr", f"toy {k}", (k,)) for k in range(n)]


def toy_job(out, n, **kw):
    return run_frame_job(out, TOY, toy_manifest, toy_tasks(n), toy_render,
                         entry_key=lambda e: e["attributes"]["frame_index"], progress=False, in_process=True, **kw)


def files(root):
    """Every file below ``root`` and its SHA-256, the lock excepted (it holds a pid)."""
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(Path(root).rglob("*"))
            if p.is_file() and p.name != LOCK}


def old_route(out, n):
    """The same toy dataset written the old way: the whole manifest rewritten after every frame."""
    with dataset_lock(out) as folder:
        manifest = prepare_output(folder, TOY, toy_manifest)
        entries, order = {}, list(range(n))
        for k in order:
            Y, extra, attrs = toy_render(k)
            commit_frame(out, f"frames/{k:04d}.exr", Y, attrs, extra, entries, k, manifest, order)


def checkpoints_listed(n):
    """Brute-force replay of the checkpoint rule: after each commit, the frames manifest.json lists."""
    listed, since, out = 0, 0, []
    for k in range(1, n + 1):
        since += 1
        if since >= max(1, int(CHECKPOINT_FRACTION * listed)):
            listed, since = k, 0
        out.append(listed)
    return out


class TestJournal:
    def test_one_line_a_frame_checkpoints_and_the_old_bytes_at_the_end(self, tmp_path):
        """During the run: the journal gains one line a frame, the manifest follows the checkpoint rule; at the
        end: no journal, and every file (frames, manifest, inventory) is byte-identical to the old route's."""
        n = 40
        seen = []

        def look(task, entry):
            j = read_journal(tmp_path / "new")
            seen.append((len(j.entries), j.torn, j.problems, len(read_manifest(tmp_path / "new")["frames"])))
            assert j.entries[-1] == to_jsonable(entry)  # NaN as null, numpy as numbers

        toy_job(tmp_path / "new", n, on_frame_committed=look)
        assert [s[0] for s in seen] == list(range(1, n + 1))
        assert all(not torn and not problems for _, torn, problems, _ in seen)
        listed = [s[3] for s in seen]
        assert listed == checkpoints_listed(n) and listed[-1] < n  # the manifest lags the journal by design
        assert not (tmp_path / "new" / JOURNAL).exists()
        old_route(tmp_path / "old", n)
        assert files(tmp_path / "new") == files(tmp_path / "old")

    def test_total_bytes_over_a_run_are_linear(self):
        """The checkpoint rule writes O(n) manifest entries over a run (the old route: n(n+1)/2)."""
        for n in (100, 1000, 10000):
            listed = checkpoints_listed(n)
            written = sum(b for a, b in zip([0] + listed, listed) if b != a) + n  # each checkpoint + the last
            assert written < 7 * n, (n, written)

    def test_an_interrupt_leaves_a_complete_manifest_and_no_journal(self, tmp_path):
        def stop(task, entry):
            if task.key == 11:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            toy_job(tmp_path, 20, on_frame_committed=stop)
        assert [e["attributes"]["frame_index"] for e in read_manifest(tmp_path)["frames"]] == list(range(12))
        assert not (tmp_path / JOURNAL).exists() and foreign_files(tmp_path) == []

    def test_a_damaged_journal_line_is_refused_on_resume_and_named_by_verify(self, tmp_path):
        """A complete line whose digest does not match (an edit) is not a torn line: no resume from it."""
        out = tmp_path / "ds"
        j = out / JOURNAL
        out.mkdir()
        spec = _small_spec(tmp_path, frames=5)
        render_dataset(spec, out, progress=False)
        # a journal as a killed run leaves it, then one line edited
        entry = read_manifest(out)["frames"][0]
        lines = [ds._journal_line("header", {"format": ds.JOURNAL_FORMAT, "spec_digest": spec.digest}),
                 ds._journal_line("entry", entry).replace(b'"sha256":"', b'"sha256":"0', 1)]
        j.write_bytes(b"".join(lines))
        r = verify_dataset(out)
        assert any("line 2 is damaged" in p for p in r.problems)
        inv = out / INVENTORY  # make the edited journal the suite's in the inventory, so only the content speaks
        inv.write_text(inv.read_text() + json.dumps({"path": JOURNAL, "size": j.stat().st_size,
                                                    "sha256": sha256_file(j)}) + "\n")
        with pytest.raises(DatasetError, match="line 2 is damaged.*refusing to resume"):
            render_dataset(spec, out, progress=False)


class TestAppendFile:
    def test_a_torn_append_is_the_suites_and_an_edit_is_not(self, tmp_path):
        class Stop(Exception):
            pass

        def tear():
            raise Stop

        with output_folder(tmp_path / "o") as folder:
            f = folder.open_append(tmp_path / "o" / "log.jsonl")
            f.append(b'{"a":1}\n')
            f.append(b'{"b":2}\n')
            with pytest.raises(Stop):
                f.append(b'{"c":3}\n', midway=tear)
            p = tmp_path / "o" / "log.jsonl"
            assert p.read_bytes() == b'{"a":1}\n{"b":2}\n{"c"'
            assert foreign_files(tmp_path / "o") == []  # the inventory on disk says: a torn append of ours
            data = p.read_bytes()
            p.write_bytes(b"X" + data[1:])  # a user's edit of what the suite had written before
            assert foreign_files(tmp_path / "o") == [p]
            p.write_bytes(data)
            f.close()
        assert foreign_files(tmp_path / "o") == []

    @pytest.mark.parametrize("size", [8, 100_000])
    def test_bytes_appended_after_a_torn_append_are_the_users(self, tmp_path, size):
        """The review's case: a run killed inside an append (the inventory's pending line on disk), then a user
        appends to the file: what follows the suite's bytes is longer than the append, or not a prefix of
        it, so the file is the user's (--overwrite keeps it); the torn tail alone, or the whole append, is
        still the suite's. A long append (whose bytes the line does not hold) is accepted only whole."""
        class Stop(Exception):
            pass

        def tear():
            raise Stop

        p = tmp_path / "o" / "log.jsonl"
        line = b'{"c":' + b"3" * size + b"}\n"
        with output_folder(tmp_path / "o") as folder:
            f = folder.open_append(p)
            f.append(b'{"a":1}\n')
            with pytest.raises(Stop):
                f.append(line, midway=tear)
            torn = p.read_bytes()
            assert torn == b'{"a":1}\n' + line[:len(line) // 2]
            assert foreign_files(tmp_path / "o") == ([] if size == 8 else [p])  # a partial tail: bytes known?
            p.write_bytes(b'{"a":1}\n' + line)
            assert foreign_files(tmp_path / "o") == []  # the whole append: its digest is the pending line's
            for user in (torn + b"u" * 100_000, torn + b"u", b'{"a":1}\n' + line + b"u",
                         b'{"a":1}\n' + line[:-1] + b"u"):
                p.write_bytes(user)
                assert foreign_files(tmp_path / "o") == [p], len(user)
            p.write_bytes(torn)
            f.close()


# -- kills at the new points: a real `vtcsuite render` process, resumed in this one -------------------------
def _small_spec(tmp_path, frames=13):
    stop = 900.0 - 50.0 * (frames - 1)
    p = tmp_path / f"spec{frames}.toml"
    p.write_text(f'name = "idx"\n[camera]\nresolution_px = [32, 32]\nfov_x_deg = 30.0\naperture_radius_mm = 8.0\n'
                 f'focus_distance_mm = 200.0\n[target]\ntextures = ["noise_b100"]\n[trajectory]\nstart_mm = 900.0\n'
                 f'stop_mm = {stop}\nstep_mm = 50.0\nspeed_mm_s = 10.0\n[render]\nrenderer = "reference"\n'
                 '[iqm]\nwindow_fraction = 0.5\n')
    return load_spec(p)


@pytest.fixture(scope="module")
def reference13(tmp_path_factory):
    base = tmp_path_factory.mktemp("index_ref")
    spec = _small_spec(base)
    render_dataset(spec, base / "ds", progress=False)
    return spec, files(base / "ds")


def killed_render(spec, out, **hooks):
    env = {k: v for k, v in os.environ.items() if not k.startswith("VTCSUITE_TEST_")}
    env.update({f"VTCSUITE_TEST_{k}": str(v) for k, v in hooks.items()})
    proc = subprocess.run([sys.executable, "-m", "vtcsuite", "render", spec.source, "--out", str(out), "--quiet"],
                          env=env, cwd=REPO, capture_output=True, text=True, timeout=300)
    return proc.returncode


class TestKills:
    def test_a_torn_journal_line_its_frame_rendered_again_and_the_resume_byte_identical(self, tmp_path, reference13):
        """SIGKILL halfway through the 11th journal line: the 11th frame's EXR is in place, its line torn; the
        manifest lists the last checkpoint's 10 frames, the journal 10 complete lines; verify counts 10 valid
        frames and warns of the journal; the resumed dataset equals an uninterrupted one byte for byte."""
        spec, reference = reference13
        out = tmp_path / "ds"
        assert killed_render(spec, out, KILL_AT="journal-torn:11") == -signal.SIGKILL
        j = read_journal(out)
        assert j.torn and not j.problems and len(j.entries) == 10
        assert len(read_manifest(out)["frames"]) == checkpoints_listed(10)[-1] == 10
        assert len(list((out / "frames").rglob("*.exr"))) == 11
        assert foreign_files(out) == []  # the torn journal is still the suite's
        r = verify_dataset(out)
        assert r.n_valid == 10 and len(r.missing) == 3 and not r.corrupt
        assert any("journal" in w and "torn" in w for w in r.warnings)
        render_dataset(spec, out, progress=False)
        assert files(out) == reference

    def test_kill_after_frames_beyond_the_checkpoint_then_snapshot_and_resume(self, tmp_path, reference13):
        """SIGKILL after the 11th commit (the manifest lists 10, the journal 11): nothing is lost: verify and a
        snapshot see 11 frames; the resume renders only the 2 others and equals the uninterrupted dataset."""
        spec, reference = reference13
        out = tmp_path / "ds"
        assert killed_render(spec, out, KILL_AFTER=11) == -signal.SIGKILL
        assert len(read_manifest(out)["frames"]) == 10 and len(read_journal(out).entries) == 11
        r = verify_dataset(out)
        assert r.n_valid == 11 and len(r.missing) == 2 and len(r.problems) == 2  # the two missing frames only
        snap = open_frames(out, snapshot=True)
        assert len(snap) == 11 and snap.snapshot and snap.verify_result is None
        with pytest.raises(DatasetError, match="does not verify"):
            open_frames(out)  # not at rest: the default reader refuses it
        summary = render_dataset(spec, out, progress=False)
        assert (summary["rendered"], summary["skipped"]) == (2, 11)
        assert files(out) == reference

    def test_a_damaged_frame_the_journal_lists_is_rendered_again_in_place_as_one_the_manifest_lists(
            self, tmp_path, reference13):
        """After a SIGKILL past the 11th commit (the manifest lists 10, the journal 11) the 11th frame is damaged
        (cut to half its bytes). verify names it; the resume renders it again in place: the journal proves the
        frame the suite's, so the inventory's record of other bytes does not block it (before, only the
        manifest's frames were repairable and the resume refused it as a file the suite did not write), with the
        two never rendered, and the dataset equals the uninterrupted one."""
        spec, reference = reference13
        out = tmp_path / "ds"
        assert killed_render(spec, out, KILL_AFTER=11) == -signal.SIGKILL
        listed = {e["path"] for e in read_manifest(out)["frames"]}
        unsynced = [e["path"] for e in read_journal(out).entries if e["path"] not in listed]
        assert len(listed) == checkpoints_listed(11)[-1] == 10 and len(unsynced) == 1
        short = out / unsynced[0]
        short.write_bytes(short.read_bytes()[: short.stat().st_size // 2])
        r = verify_dataset(out)
        assert r.n_valid == 10 and not r.clean
        summary = render_dataset(spec, out, progress=False)
        assert (summary["rendered"], summary["skipped"]) == (3, 10)  # the short one and the two never rendered
        assert files(out) == reference and verify_dataset(out).clean

    @pytest.mark.slow
    def test_kill_between_a_checkpoints_temporary_and_its_rename(self, tmp_path, reference13):
        spec, reference = reference13
        out = tmp_path / "ds"
        assert killed_render(spec, out, KILL_AT="checkpoint:9") == -signal.SIGKILL
        assert len(read_manifest(out)["frames"]) == 8 and len(read_journal(out).entries) == 10  # 9th at frame 10
        render_dataset(spec, out, progress=False)
        assert files(out) == reference


class TestSnapshot:
    def test_a_reader_while_the_writer_holds_the_lock(self, tmp_path):
        """Inside the writer (its lock held): the default reader is refused naming the reason and the option;
        a snapshot gives every frame committed so far, the journal's beyond the checkpoint too, with the
        arrays the render wrote."""
        out = tmp_path / "ds"
        got = {}

        def read(task, entry):
            if task.key == 10:
                with pytest.raises(DatasetError, match=r"being written by pid .*snapshot=True"):
                    open_frames(out)
                got["listed"] = len(read_manifest(out)["frames"])
                r = open_frames(out, snapshot=True)
                got["keys"] = r.keys
                got["values"] = [float(s["Y"][0, 0]) for s in r]

        toy_job(out, 16, on_frame_committed=read)
        assert got["listed"] == checkpoints_listed(11)[-1] < 11
        assert got["keys"] == [(k,) for k in range(11)]
        assert got["values"] == [k + 0.5 for k in range(11)]

    def test_a_snapshot_refuses_a_frame_that_does_not_match_its_digest(self, tmp_path):
        out = tmp_path / "ds"
        toy_job(out, 3)
        f = out / "frames/0001.exr"
        f.write_bytes(f.read_bytes()[:-1] + b"\0")
        with pytest.raises(DatasetError, match=r"0001\.exr: sha256 = "):
            open_frames(out, snapshot=True)


# -- the verified stamp ----------------------------------------------------------------------------------
@pytest.fixture
def stamped(tmp_path, monkeypatch):
    monkeypatch.setenv("VTCSUITE_CACHE_DIR", str(tmp_path / "cache"))
    spec = _small_spec(tmp_path, frames=5)
    out = tmp_path / "ds"
    render_dataset(spec, out, progress=False)
    return out


def no_full_verify(monkeypatch):
    def refuse(root):
        raise AssertionError("a full verify ran")
    monkeypatch.setattr(ds, "verify_dataset", refuse)


class TestStamp:
    def test_a_reopen_skips_the_checksums_and_writes_nothing_into_the_dataset(self, stamped, monkeypatch):
        before = files(stamped)
        r1 = open_frames(stamped)
        assert not r1.verify_result.from_stamp and stamp_path(stamped).is_file()
        no_full_verify(monkeypatch)
        r2 = open_frames(stamped)
        assert r2.verify_result.from_stamp and r2.verify_result.clean and r2.verify_result.n_expected == 5
        assert len(r2) == 5 and files(stamped) == before  # the stamp lives in the cache, not in the folder

    def test_a_frame_touched_or_a_manifest_changed_voids_it(self, stamped, monkeypatch):
        open_frames(stamped)
        frame = sorted((stamped / "frames").rglob("*.exr"))[2]
        st = frame.stat()
        os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
        assert not open_frames(stamped).verify_result.from_stamp  # mtime moved: verified in full, stamped anew
        assert open_frames(stamped).verify_result.from_stamp
        m = read_manifest(stamped)
        m["spec_source"] = m["spec_source"] + " (moved)"
        write_manifest(stamped, m)  # a valid manifest with another content digest
        assert not open_frames(stamped).verify_result.from_stamp

    def test_same_size_and_mtime_is_trusted_and_full_finds_it(self, stamped):
        """The documented limit: bytes changed in place, size and mtime restored, pass the stamp; "full" reads them."""
        open_frames(stamped)
        frame = sorted((stamped / "frames").rglob("*.exr"))[1]
        st = frame.stat()
        data = bytearray(frame.read_bytes())
        data[-1] ^= 0xFF
        with open(frame, "r+b") as f:  # in place: same inode
            f.write(bytes(data))
        os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns))
        assert open_frames(stamped).verify_result.from_stamp
        with pytest.raises(DatasetError, match="does not verify"):
            open_frames(stamped, verify="full")
        assert not stamp_path(stamped).exists()  # the failed full verify removed it: the next open verifies in full
        with pytest.raises(DatasetError, match="does not verify"):
            open_frames(stamped)

    def test_no_writable_cache_still_opens(self, stamped, monkeypatch, tmp_path):
        (tmp_path / "afile").write_text("")
        monkeypatch.setenv("VTCSUITE_CACHE_DIR", str(tmp_path / "afile" / "below"))
        for _ in range(2):
            r = open_frames(stamped)
            assert not r.verify_result.from_stamp and r.verify_result.clean

    def test_an_empty_cache_variable_means_no_stamps(self, stamped, monkeypatch):
        monkeypatch.setenv("VTCSUITE_CACHE_DIR", "")
        assert stamp_path(stamped) is None
        for _ in range(2):
            assert not open_frames(stamped).verify_result.from_stamp

    def test_a_bad_verify_value_is_named(self, stamped):
        with pytest.raises(ValueError, match=r"verify='fast'"):
            open_frames(stamped, verify="fast")


def test_a_stamp_written_by_another_suite_version_is_not_honoured(stamped, monkeypatch):
    """The stamp's key holds the suite's version (and method versions): the same folder, untouched, opened by
    another version verifies in full; back on this version, its own stamp is honoured again."""
    import vtcsuite
    import vtcsuite.provenance as prov
    open_frames(stamped)
    assert open_frames(stamped).verify_result.from_stamp
    monkeypatch.setattr(vtcsuite, "__version__", vtcsuite.__version__ + ".post1")
    assert not open_frames(stamped).verify_result.from_stamp
    monkeypatch.undo()
    monkeypatch.setenv("VTCSUITE_CACHE_DIR", str(stamped.parent / "cache"))
    open_frames(stamped)
    assert open_frames(stamped).verify_result.from_stamp
    bumped = {k: {**v, "version": v["version"] + 1} for k, v in prov.METHODS.items()}
    monkeypatch.setattr(prov, "METHODS", bumped)
    assert not ds.verified_by_stamp(stamped)


def test_an_altered_stored_texture_gets_its_own_way_out(tmp_path, monkeypatch):
    """A dataset whose stored copy of a file texture was altered: the refusal does not send the user to
    `vtcsuite render` (which refuses the changed copy as foreign, --overwrite too: checked here) but says to
    restore the copy or move it away and render again, and that route works; with the source gone too, no
    line says the dataset stores no copy of it. (Here, not in test_portable.py: another engineer's file.)"""
    import shutil

    from vtcsuite.cli import main
    from vtcsuite.datasets import require_verified
    monkeypatch.setenv("VTCSUITE_CACHE_DIR", str(tmp_path / "cache"))
    src = tmp_path / "proj" / "tex.png"
    src.parent.mkdir()
    rng = np.random.default_rng(1)
    import skimage.io
    skimage.io.imsave(str(src), (rng.random((32, 32)) * 255).astype(np.uint8), check_contrast=False)
    p = tmp_path / "proj" / "spec.toml"
    _small_spec(tmp_path, frames=3)  # writes spec3.toml
    p.write_text((tmp_path / "spec3.toml").read_text().replace('"noise_b100"', '"tex.png"'))
    out = tmp_path / "ds"
    render_dataset(load_spec(p), out, progress=False)
    (stored,) = [q for q in (out / "textures").iterdir() if q.name != "index.json"]
    good = stored.read_bytes()
    stored.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
    rel = f"textures/{stored.name}"
    with pytest.raises(DatasetError) as e:
        require_verified(out)
    assert rel in str(e.value) and "altered" in str(e.value) and "move it out" in str(e.value)
    assert "`vtcsuite render` to repair it" not in str(e.value)
    for extra in ([], ["--overwrite"]):  # what the old hint said: refused both ways
        assert main(["render", str(p), "--out", str(out), "--quiet", *extra]) == 2
    src.rename(tmp_path / "src.png")
    lines = verify_dataset(out).problems
    assert any(rel in line and "altered" in line for line in lines), lines
    assert not any("stores no copy" in line for line in lines), lines
    (tmp_path / "src.png").rename(src)
    shutil.move(stored, tmp_path / "altered.png")  # the hint's route: move it away, render again
    assert main(["render", str(p), "--out", str(out), "--quiet"]) == 0
    assert stored.read_bytes() == good and require_verified(out).clean
