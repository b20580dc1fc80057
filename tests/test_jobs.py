"""The frame-job engine (:mod:`vtcsuite.render.job`): locks, crash safety, checks before any write,
the work bound, progress, interruption (workers stopped and reaped), and bit-identical frames for
any number of workers.

Every test that starts processes ends them all: subprocesses run in their own session and their
process group is killed in a ``finally``; worker pools are checked through
``multiprocessing.active_children`` and ``/proc``.
"""

import copy
import io
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import (
    FORMAT,
    LOCK,
    SEQUENCE_FRAME_ATTRIBUTES,
    DatasetError,
    dataset_lock,
    open_dataset,
    read_exr,
    read_manifest,
    sha256_file,
)
from vtcsuite.outputs import INVENTORY, foreign_files, stale_temporaries
from vtcsuite.render.job import (
    MAX_FRAMES_PER_JOB,
    MAX_PIXELS_PER_FRAME,
    FrameTask,
    check_work_bound,
    render_dataset,
    run_frame_job,
)
from vtcsuite.scenes.spec import parse_spec

REPO = Path(__file__).resolve().parents[1]

SMALL = {
    "name": "jobs",
    "camera": {"resolution_px": [32, 32], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["checker"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 200.0, "speed_mm_s": 100.0},
    "render": {"renderer": "reference", "seed": 3},
    "iqm": {"window_fraction": 0.5},  # lets a 32 px frame pass the IQM-window check
}


SPEC_TOML = ('name = "jobs"\n[camera]\nresolution_px = [32, 32]\nfov_x_deg = 30.0\naperture_radius_mm = 8.0\n'
             'focus_distance_mm = 200.0\n[target]\ntextures = ["TEXTURE"]\n[trajectory]\nstart_mm = 900.0\n'
             'stop_mm = 500.0\nstep_mm = 200.0\nspeed_mm_s = 10.0\n[render]\nrenderer = "reference"\n'
             '[iqm]\nwindow_fraction = 0.5\n')


def small(textures=None, **trajectory):
    d = copy.deepcopy(SMALL)
    d["trajectory"].update(trajectory)
    if textures is not None:
        d["target"]["textures"] = textures
    return parse_spec(d, source="jobs")


def no_children_left(timeout_s=15.0) -> bool:
    """Whether this process has no worker left, waiting up to ``timeout_s`` for the ones being reaped
    (on a loaded machine a terminated spawn worker can take a moment to be collected); a leaked
    worker stays and fails the check."""
    t_end = time.monotonic() + timeout_s
    while True:
        if multiprocessing.active_children() == [] and children_of(os.getpid()) == []:
            return True
        if time.monotonic() > t_end:
            return False
        time.sleep(0.1)


def children_of(pid):
    """Live (non-zombie) processes whose parent is ``pid``, read from ``/proc/*/stat``; not counted:
    multiprocessing's resource tracker, one per parent process, which ends when its parent ends."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat[stat.rindex(")") + 2:].split()[:2]
        if int(ppid) == pid and state != "Z":
            try:
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if b"resource_tracker" not in cmd:
                found.append(int(d.name))
    return found


HOLD_LOCK = """import sys
from vtcsuite.datasets import dataset_lock
with dataset_lock(sys.argv[1]):
    print('locked', flush=True)
    sys.stdin.read()
"""


class TestLock:
    def test_second_writer_refused_naming_the_holder(self, tmp_path):
        out = tmp_path / "ds"
        with dataset_lock(out):
            with pytest.raises(DatasetError, match=f"is being written by pid {os.getpid()} "):
                render_dataset(small(), out, progress=False)
            assert sorted(p.name for p in out.iterdir()) == [INVENTORY, LOCK]  # the refused job wrote nothing
        assert render_dataset(small(), out, progress=False)["rendered"] == 4  # released: the job runs

    def test_lock_of_a_killed_process_does_not_block_and_a_live_one_does(self, tmp_path, capsys):
        """Two writers with different specs into one new folder: while the first (a subprocess holding
        the lock) lives, the second is refused at once, naming its pid; once it is SIGKILLed, its lock
        file is left behind but no longer blocks."""
        out = tmp_path / "ds"
        holder = subprocess.Popen(
            [sys.executable, "-c", HOLD_LOCK, str(out)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, start_new_session=True, cwd=REPO)
        try:
            assert holder.stdout.readline().strip() == "locked"
            spec = tmp_path / "s.toml"
            spec.write_text(SPEC_TOML.replace("TEXTURE", "checker"))
            t0 = time.perf_counter()
            assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 2
            assert time.perf_counter() - t0 < 10  # refused at once, not after waiting
            err = capsys.readouterr().err
            assert f"is being written by pid {holder.pid} (" in err and "dataset_lock" in err
            assert read_manifest(out) is None
        finally:
            os.killpg(holder.pid, signal.SIGKILL)
            holder.wait()
        assert (out / LOCK).read_text().split()[0] == str(holder.pid)  # the dead holder's file is still there
        assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 0
        assert open_dataset(out).verify() == ([], [])


class TestCrashSafety:
    def test_only_the_lock_and_the_suites_own_temporaries_count_as_the_suites(self, tmp_path):
        (tmp_path / LOCK).write_text("123\nx\n")
        (tmp_path / ".manifest.json.abc123_9.vtcsuite.tmp").write_text("{")
        assert foreign_files(tmp_path) == []
        (tmp_path / "frames" / "checker").mkdir(parents=True)
        # a temporary-looking name in a folder the suite never wrote is the user's, as is any other .tmp
        user = [tmp_path / "frames" / "checker" / ".000_R0900.00mm.exr.q1abcdef.vtcsuite.tmp",
                tmp_path / ".thesis.tex.tmp", tmp_path / "notes.txt"]
        for p in user:
            p.write_text("mine")
        assert foreign_files(tmp_path) == sorted(user)

    def test_render_into_a_folder_left_by_a_killed_first_write(self, tmp_path):
        out = tmp_path / "ds"
        out.mkdir()
        (out / LOCK).write_text("999999\nvtcsuite render (killed)\n")
        (out / ".manifest.json.k1ll3d00.vtcsuite.tmp").write_text('{"format": ')
        assert render_dataset(small(), out, progress=False)["rendered"] == 4
        assert stale_temporaries(out) == []
        assert open_dataset(out).verify() == ([], [])

    def test_resume_removes_temporaries_of_killed_frame_writes(self, tmp_path):
        out = tmp_path / "ds"
        render_dataset(small(), out, progress=False, max_frames=2)
        junk = out / "frames" / "checker" / ".002_R0500.00mm.exr.dead0000.vtcsuite.tmp"
        mine = out / "frames" / "checker" / ".002_R0500.00mm.exr.tmp"  # a user's file, whatever it looks like
        junk.write_bytes(b"half a frame")
        mine.write_text("mine")
        with pytest.raises(DatasetError, match="holds files the suite did not write"):
            render_dataset(small(), out, progress=False)  # the user's file: refused without --overwrite
        r = render_dataset(small(), out, progress=False, overwrite=True)
        assert (r["rendered"], r["skipped"]) == (2, 2)
        assert not junk.exists() and stale_temporaries(out) == [] and mine.read_text() == "mine"

    def test_a_folder_of_someone_else_is_still_refused(self, tmp_path):
        (tmp_path / "thesis.tex").write_text("\\begin{document}")
        with pytest.raises(DatasetError, match="holds files the suite did not write, e.g. 'thesis.tex'"):
            render_dataset(small(), tmp_path, progress=False)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]  # no lock file either


class TestChecksBeforeAnyWrite:
    def test_missing_texture_creates_nothing_and_the_corrected_rerun_succeeds(self, tmp_path, capsys):
        spec = tmp_path / "s.toml"
        out = tmp_path / "new" / "ds"
        spec.write_text(SPEC_TOML.replace("TEXTURE", str(tmp_path / "missing.png")))
        assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 2
        assert "missing.png" in capsys.readouterr().err
        assert not (tmp_path / "new").exists()
        spec.write_text(SPEC_TOML.replace("TEXTURE", "checker"))
        assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 0  # no --overwrite needed

    def test_undecodable_texture_file_creates_nothing(self, tmp_path):
        bad = tmp_path / "notes.png"
        bad.write_text("this is text, not an image\n")
        out = tmp_path / "ds"
        with pytest.raises((ValueError, OSError), match="notes.png"):
            render_dataset(small(textures=[str(bad)]), out, progress=False)
        assert not out.exists()

    def test_out_below_a_file(self, tmp_path):
        (tmp_path / "f").write_text("x")
        with pytest.raises(DatasetError, match=r"--out '.*f/ds' lies below '.*f', which is a file"):
            render_dataset(small(), tmp_path / "f" / "ds", progress=False)

    def test_work_bound_of_the_engine(self):
        """The engine's own bound (the spec loader applies the same constants earlier)."""
        check_work_bound(MAX_FRAMES_PER_JOB, 8192, 8192, source="s.toml", frames_field="motion.frames")
        with pytest.raises(ValueError, match=rf"s.toml: motion.frames asks for {MAX_FRAMES_PER_JOB + 1} frames; "
                                             rf"the limit is {MAX_FRAMES_PER_JOB} frames"):
            check_work_bound(MAX_FRAMES_PER_JOB + 1, 8, 8, source="s.toml", frames_field="motion.frames")
        with pytest.raises(ValueError, match=rf"camera.resolution_px = \[8193, 8192\] is 67117056 px per frame; "
                                             rf"the limit is {MAX_PIXELS_PER_FRAME} px"):
            check_work_bound(1, 8193, 8192, source="s.toml", frames_field="motion.frames")

    @pytest.mark.parametrize("args,message", [
        (["--step-mm", "1e-6"], "100000"),  # 6e8 frames: listing them would hang
        (["--resolution", "100000"], "camera.resolution_px"),
    ])
    def test_cli_unbounded_work_is_one_line_exit_2_and_creates_nothing(self, tmp_path, capsys, args, message):
        t0 = time.perf_counter()
        assert main(["render", "paper", "--out", str(tmp_path / "p"), "--quiet", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err
        assert time.perf_counter() - t0 < 10 and not (tmp_path / "p").exists()


def _toy_render(k, scale):
    """A picklable frame of the toy jobs: a constant image and the worker's pid."""
    attrs = {**dict.fromkeys(SEQUENCE_FRAME_ATTRIBUTES, 0.0), "frame_index": k, "texture": "toy",
             "spec_digest": TOY.digest, "pid": os.getpid()}
    return np.full((8, 8), scale * k, np.float32), {}, attrs


def _slow_toy_render(k, scale):
    if k >= 1:
        time.sleep(300)  # a frame that would take minutes: the interrupted job must not wait for it
    return _toy_render(k, scale)


def toy_tasks(n, fn_args=(1.0,)):
    return [FrameTask(k, f"frames/{k:04d}.exr", f"toy {k}", (k, *fn_args)) for k in range(n)]


TOY = parse_spec(copy.deepcopy(SMALL), source="toy")


def toy_manifest():
    """A sequence-kind manifest (the kind whose frames need no texture list) for the toy jobs."""
    return {"format": FORMAT, "kind": "sequence", "spec": TOY.data, "spec_digest": TOY.digest,
            "spec_source": "toy", "frames": []}


def toy_job(out, tasks, fn=_toy_render, **kw):
    return run_frame_job(out, TOY, toy_manifest, tasks, fn, entry_key=lambda e: e["attributes"]["frame_index"],
                         progress=False, **kw)


class TestEngine:
    def test_commits_in_manifest_order_resumes_and_calls_the_hook(self, tmp_path):
        seen = []
        r = toy_job(tmp_path, toy_tasks(6), in_process=True, max_frames=4,
                    on_frame_committed=lambda t, e: seen.append((t.key, e["sha256"])))
        assert (r["rendered"], r["skipped"], r["total"]) == (4, 0, 6)
        m = read_manifest(tmp_path)
        assert [e["attributes"]["frame_index"] for e in m["frames"]] == [0, 1, 2, 3]
        assert seen == [(k, sha256_file(tmp_path / f"frames/{k:04d}.exr")) for k in range(4)]
        r = toy_job(tmp_path, toy_tasks(6), in_process=True)
        assert (r["rendered"], r["skipped"]) == (2, 4)
        np.testing.assert_array_equal(read_exr(tmp_path / "frames/0005.exr")[0], 5.0)

    def test_workers_render_and_this_process_writes(self, tmp_path):
        r = toy_job(tmp_path, toy_tasks(5), workers=2)
        assert r["rendered"] == 5
        m = read_manifest(tmp_path)
        pids = {e["attributes"]["pid"] for e in m["frames"]}
        assert os.getpid() not in pids and 1 <= len(pids) <= 2
        assert [e["attributes"]["frame_index"] for e in m["frames"]] == list(range(5))
        assert no_children_left()

    @pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit])
    def test_interrupt_stops_and_reaps_workers_and_keeps_committed_frames(self, tmp_path, exc):
        """An interrupt (KeyboardInterrupt, or SIGTERM's SystemExit(143)) while two workers are busy
        with minute-long frames: the job ends within seconds, no worker is left, the committed frame
        is valid and the lock is free for the resumed run."""

        def interrupt(task, entry):
            raise exc(143) if exc is SystemExit else exc()

        t0 = time.perf_counter()
        with pytest.raises(exc):
            toy_job(tmp_path, toy_tasks(6), fn=_slow_toy_render, workers=2, on_frame_committed=interrupt)
        assert time.perf_counter() - t0 < 60  # not the 300 s a running frame would take
        assert no_children_left()
        m = read_manifest(tmp_path)
        assert [e["attributes"]["frame_index"] for e in m["frames"]] == [0]
        assert sha256_file(tmp_path / "frames/0000.exr") == m["frames"][0]["sha256"]
        r = toy_job(tmp_path, toy_tasks(6), in_process=True)
        assert (r["rendered"], r["skipped"]) == (5, 1)

    def test_worker_error_stops_the_job_and_reaps(self, tmp_path):
        with pytest.raises(ZeroDivisionError):
            toy_job(tmp_path, [FrameTask(0, "frames/0000.exr", "bad", (0, "x"))] + toy_tasks(3)[1:],
                    fn=_bad_render, workers=2)
        assert no_children_left()

    def test_progress_on_a_log_stream_is_a_few_lines_and_quiet_is_silent(self, tmp_path):
        stream = io.StringIO()
        run_frame_job(tmp_path / "a", TOY, toy_manifest, toy_tasks(40), _toy_render,
                      entry_key=lambda e: e["attributes"]["frame_index"], in_process=True, stream=stream)
        text = stream.getvalue()
        assert "40/40" in text and text.count("\r") + text.count("\n") <= 14  # about one per tenth
        quiet = io.StringIO()
        run_frame_job(tmp_path / "b", TOY, toy_manifest, toy_tasks(3), _toy_render, progress=False,
                      entry_key=lambda e: e["attributes"]["frame_index"], in_process=True, stream=quiet)
        assert quiet.getvalue() == ""


def _bad_render(k, scale):
    if k == 0:
        return 1 / 0
    return _toy_render(k, scale)


def _killed_render(k, scale):
    """Frame 2 kills its own worker, as the kernel's out-of-memory killer would."""
    if k == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return _toy_render(k, scale)


def test_a_worker_killed_by_the_system_is_one_line_naming_the_frame(tmp_path):
    """The audit's case: a worker killed mid-run (the OOM killer) surfaced as "BrokenProcessPool" (exit 1).
    Now: WorkerLostError (exit 4 at the command line) naming the signal and the frames in flight; every
    frame committed before is valid, no worker is left, and the rerun resumes."""
    from vtcsuite.errors import WorkerLostError

    with pytest.raises(WorkerLostError, match=r"killed by SIGKILL \(out of memory\?\) while rendering one of: .*toy 2") as e:
        toy_job(tmp_path, toy_tasks(5), fn=_killed_render, workers=1)
    assert "\n" not in str(e.value) and "rerun the same command to resume" in str(e.value)
    assert no_children_left()
    m = read_manifest(tmp_path)
    done = [en["attributes"]["frame_index"] for en in m["frames"]]
    assert 2 not in done and all(sha256_file(tmp_path / en["path"]) == en["sha256"] for en in m["frames"])
    r = toy_job(tmp_path, toy_tasks(5), in_process=True)
    assert r["rendered"] + r["skipped"] == 5 and r["skipped"] == len(done)


def test_a_pool_found_broken_at_submit_is_the_same_one_line(tmp_path, monkeypatch):
    """CI once saw the worker's death reach the pool between two submits: ``submit`` itself raised
    BrokenProcessPool, which escaped as a traceback. A pool that breaks at its third submit gives the same
    WorkerLostError, after the two frames already in flight have finished and been committed (a resume keeps
    them: none is lost to the error), with no frame in flight ("between frames"); the rerun renders the rest."""
    from vtcsuite.errors import WorkerLostError
    from vtcsuite.render import job as job_mod

    real = job_mod.worker_pool

    class BreaksAtThirdSubmit:
        def __init__(self, n):
            self.pool, self.calls = real(n), 0

        def submit(self, *a, **kw):
            self.calls += 1
            if self.calls == 3:
                raise job_mod.BrokenProcessPool("a child process terminated abruptly")
            return self.pool.submit(*a, **kw)

        def __getattr__(self, name):
            return getattr(self.pool, name)

    made = []
    monkeypatch.setattr(job_mod, "worker_pool", lambda n: made.append(BreaksAtThirdSubmit(n)) or made[-1])
    real_stop = job_mod.stop_pool
    monkeypatch.setattr(job_mod, "stop_pool", lambda p: real_stop(p.pool))
    with pytest.raises(WorkerLostError, match=r"killed by the system between frames; the frames") as e:
        toy_job(tmp_path, toy_tasks(5), workers=1)
    assert "\n" not in str(e.value) and "rerun the same command to resume" in str(e.value)
    assert no_children_left()
    m = read_manifest(tmp_path)
    assert sorted(en["attributes"]["frame_index"] for en in m["frames"]) == [0, 1]
    assert all(sha256_file(tmp_path / en["path"]) == en["sha256"] for en in m["frames"])
    r = toy_job(tmp_path, toy_tasks(5), in_process=True)
    assert (r["rendered"], r["skipped"]) == (3, 2)


@pytest.mark.mitsuba
def test_mitsuba_sequence_identical_on_one_and_two_workers(tmp_path, mitsuba_variant):
    """The same Mitsuba sequence spec on 1 and on 2 single-threaded workers: byte-identical Y."""
    from vtcsuite.render.sequence import render_sequence
    from vtcsuite.scenes.sequence import load_sequence_spec
    s = load_sequence_spec("ttc_poster").with_overrides({
        ("render", "renderer"): "mitsuba", ("render", "spp"): 8, ("render", "variant"): mitsuba_variant,
        ("camera", "resolution_px"): [48, 36], ("camera", "fx_px"): 56.0, ("camera", "fy_px"): 56.0,
        ("motion", "frames"): 4})
    render_sequence(s, tmp_path / "w1", progress=False, workers=1)
    render_sequence(s, tmp_path / "w2", progress=False, workers=2)
    assert children_of(os.getpid()) == []
    for k in range(4):
        a = read_exr(tmp_path / "w1" / f"frames/{k:04d}.exr")[0]
        b = read_exr(tmp_path / "w2" / f"frames/{k:04d}.exr")[0]
        assert a.tobytes() == b.tobytes() and a.std() > 0


def test_gpu_variants_and_the_reference_render_in_process():
    """A GPU renders one frame at a time in this process (N workers would share one device); CPU Mitsuba
    variants use the single-threaded workers; an external executor (Dask) always gets the frames."""
    from vtcsuite.render.job import renders_in_process

    assert renders_in_process(None) and renders_in_process("cuda_ad_rgb")
    assert not renders_in_process("llvm_ad_rgb") and not renders_in_process("scalar_rgb")
    assert not renders_in_process("cuda_ad_rgb", executor=object()) and not renders_in_process(None, object())


def test_a_worker_whose_job_died_while_it_started_ends_itself():
    """The worker arms its parent-death signal first, then checks the job that started it is still its
    parent: a job SIGKILLed while a worker was still importing must not leave that worker orphaned."""
    import os
    import subprocess
    import sys

    code = "import sys; from vtcsuite.render.job import _worker_init; _worker_init(int(sys.argv[1])); print('ok')"
    gone = subprocess.run([sys.executable, "-c", code, str(os.getpid() + 10**6)], capture_output=True, text=True)
    assert gone.returncode == 1 and "ok" not in gone.stdout  # not its parent: it ends before any work
    alive = subprocess.run([sys.executable, "-c", code, str(os.getpid())], capture_output=True, text=True)
    assert alive.returncode == 0 and alive.stdout.strip() == "ok", alive.stderr


# -- the in-process writer thread ---------------------------------------------------------------------------------
def _tasks(n):
    return [FrameTask(k, f"frames/{k}.exr", str(k), (k,)) for k in range(n)]


def test_in_process_frames_are_committed_while_the_next_renders_in_task_order():
    """The commit of frame k runs while frame k + 1 renders: frame 0's commit waits until frame 1's render
    has begun, which deadlocks (and fails on the timeout) if the two ran one after the other."""
    import threading

    from vtcsuite.render.job import _run_here

    next_started = threading.Event()
    committed, threads = [], set()

    def render(k):
        if k == 1:
            next_started.set()
        return k

    def commit(task, result):
        if task.key == 0:
            assert next_started.wait(timeout=10), "frame 1 did not start rendering while frame 0 was committed"
        committed.append((task.key, result))
        threads.add(threading.current_thread().name)

    _run_here(render, _tasks(6), commit)
    assert committed == [(k, k) for k in range(6)]
    assert threads == {"vtcsuite-frame-writer"}


def test_a_failing_commit_stops_the_renders_and_is_raised():
    from vtcsuite.render.job import _run_here

    rendered, committed = [], []

    def render(k):
        rendered.append(k)
        time.sleep(0.01)
        return k

    def commit(task, result):
        if task.key == 2:
            raise DatasetError("frame 2: refused")
        committed.append(task.key)

    with pytest.raises(DatasetError, match="frame 2: refused"):
        _run_here(render, _tasks(50), commit, queue_frames=1)
    assert committed == [0, 1]  # nothing after the failed one is written
    assert len(rendered) <= 2 + 3  # the failed frame, the queue's one and the one rendering when it failed


def test_an_interrupt_in_a_render_ends_the_commit_in_progress_and_writes_no_waiting_frame():
    """Ctrl-C while frame 3 renders, the writer still committing frame 0 (a slow commit) and frames 1 and 2
    waiting: frame 0 is finished, 1 and 2 are not written (a resume renders them), and nothing is committed
    after _run_here has raised (the job's clean-up never runs beside a commit)."""
    import threading

    from vtcsuite.render.job import _run_here

    committed, busy = [], threading.Event()

    def render(k):
        if k == 3:
            raise KeyboardInterrupt
        return k

    def commit(task, result):
        busy.set()
        time.sleep(0.3)
        committed.append(task.key)

    with pytest.raises(KeyboardInterrupt):
        _run_here(render, _tasks(10), commit)
    assert busy.is_set() and committed == [0]
    time.sleep(0.5)
    assert committed == [0]


def test_a_signal_while_waiting_for_the_writer_is_raised_after_it_has_ended():
    """SIGINT arrives while the last frame is still being committed (this thread waiting for the writer): the
    wait goes on until the writer has ended, then the KeyboardInterrupt is raised; the frame is complete."""
    import threading

    from vtcsuite.render.job import _run_here

    committed = []

    def commit(task, result):
        if task.key == 1:
            threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT)).start()
            time.sleep(0.5)
        committed.append(task.key)

    with pytest.raises(KeyboardInterrupt):
        _run_here(lambda k: k, _tasks(2), commit)
    assert committed == [0, 1]
