"""The frame-job engine: every dataset (defocus series, sequences) is rendered by one loop.

:func:`run_frame_job` renders a list of :class:`FrameTask` into a dataset folder: N single-threaded
Dr.Jit worker processes (or this process, for the cheap deterministic reference renderer), at most
two frames per worker in flight, every frame written atomically and recorded in the dataset's frame
journal (the manifest rewritten at checkpoints and at the end: :class:`vtcsuite.datasets.FrameIndex`),
resumption (frames complete and valid are kept), a tqdm progress bar on stderr.

Crash safety. Every check of the input runs before the output folder is created (the callers
validate textures, variant and the work bound, :func:`run_frame_job` the output path and its lock).
The job holds ``OUT/.vtcsuite.lock`` (:func:`vtcsuite.datasets.dataset_lock`) from before its first write to
its end, so a second writer is refused. On SIGTERM (the CLI raises ``SystemExit(143)``), SIGINT
(``KeyboardInterrupt``) or any error, no new frame is submitted and every worker process is
terminated and joined before the exception goes on: committed frames stay valid, nothing is left
running. A SIGKILL of this process leaves at most temporaries, removed at the next run; the workers
die with it (``PR_SET_PDEATHSIG``). The kill points of :func:`vtcsuite.datasets.kill_point` make
these crashes reproducible in tests.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Hashable
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

import vtcsuite
from vtcsuite.errors import WorkerLostError
from vtcsuite.datasets import (
    FORMAT,
    FrameIndex,
    check_output,
    dataset_lock,
    defocus_frame_truth,
    frame_is_complete,
    frame_key,
    frame_relpath,
    kill_point,
    manifest_records,
    prepare_output,
    continued_spec,
)
from vtcsuite.imaging import BLUR_MARGIN, blur_to_offset, margin_distance_mm
from vtcsuite.provenance import method_id, method_record, renders_auto
from vtcsuite.scenes.kinds import SPEC_KINDS
from vtcsuite.scenes.spec import MAX_FRAMES, MAX_PIXELS, frame_count, parse_spec
from vtcsuite.scenes import texture_store
from vtcsuite.scenes.textures import (TEXTURES, check_texture, load_texture_image, texture_contrast_warning,
                                      texture_files)

from .convergence import auto_header, render_until_converged
from .mitsuba_renderer import choose_variant, mitsuba_version, render_mitsuba, render_mitsuba_seeds
from .reference import render_reference

__all__ = ["MAX_FRAMES_PER_JOB", "MAX_PIXELS_PER_FRAME", "FrameTask", "blur_margin_warning", "check_textures",
           "check_work_bound", "frame_seed", "is_auto", "render_dataset", "renders_in_process", "render_frame", "run_frame_job", "stop_pool", "worker_pool"]

#: The most frames one job may ask for (more is a typo, e.g. ``--step-mm 1e-6``); the spec
#: loader's bound, checked again here for every job kind.
MAX_FRAMES_PER_JOB = MAX_FRAMES
#: The most pixels one frame may have (64 Mpx: 256 MiB per float32 channel); the spec loader's bound.
MAX_PIXELS_PER_FRAME = MAX_PIXELS


def frame_seed(spec_seed: int, texture: str, index: int) -> int:
    """Per-frame sampler seed: independent noise per frame, stable under texture-list changes."""
    h = hashlib.sha256(f"{spec_seed}:{texture}:{index}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


# -- checks before any write ----------------------------------------------------------------------
def check_work_bound(n_frames: int, width_px: int, height_px: int, *, source: str, frames_field: str,
                     pixels_field: str = "camera.resolution_px") -> None:
    """Refuse (``ValueError`` naming the field and the limit) a job beyond :data:`MAX_FRAMES_PER_JOB`
    frames or :data:`MAX_PIXELS_PER_FRAME` pixels per frame, before anything is allocated."""
    if n_frames > MAX_FRAMES_PER_JOB:
        raise ValueError(f"{source}: {frames_field} asks for {n_frames} frames; the limit is {MAX_FRAMES_PER_JOB} "
                         "frames per dataset")
    if width_px * height_px > MAX_PIXELS_PER_FRAME:
        raise ValueError(f"{source}: {pixels_field} = [{width_px}, {height_px}] is {width_px * height_px} px per "
                         f"frame; the limit is {MAX_PIXELS_PER_FRAME} px ({MAX_PIXELS_PER_FRAME // 2**20} Mpx)")


def check_textures(names) -> None:
    """Every texture exists and decodes (a file is read once here; the library's are built in)."""
    for name in names:
        check_texture(name)  # FileNotFoundError names the texture
        if name not in TEXTURES:
            try:
                load_texture_image(name)
            except (OSError, ValueError):
                raise
            except Exception as exc:  # noqa: BLE001 - the image readers raise many types for a non-image
                raise ValueError(f"texture file {name!r} cannot be decoded as an image "
                                 f"({type(exc).__name__}: {exc})") from None


def _defocus_frame_count(spec) -> int:
    """Frames of a defocus spec, from the trajectory alone (the same rule as ``Spec.distances_mm``)."""
    t = spec.trajectory
    return frame_count(t.start_mm, t.stop_mm, t.step_mm) * len(spec.textures)


def render_frame(spec, texture_name: str, index: int, *, variant: str | None = None, texture=None):
    """Render frame ``index`` of ``texture_name``; returns ``((Y, extra_channels), attributes)``.

    ``extra_channels`` holds ``Y_a`` and ``Y_b`` (the two half-budget renders whose mean is ``Y``)
    when the spec asks for ``split_halves``, else nothing. With ``render.spp = "auto"`` the halves
    are rendered in rounds until the debiased IQM has converged
    (:func:`vtcsuite.render.convergence.render_until_converged`); the header then records ``spp``
    (total used), ``spp_requested = "auto"``, ``target_iqm_bias``, ``iqm_bias_estimate``,
    ``iqm_bias_exponent``, ``converged`` (1/0) and ``rounds``.
    """

    ren = spec.render
    R = spec.kinematics()[index][1]
    tex = load_texture_image(texture_name) if texture is None else texture
    place = {"tiling": spec.texture_tiling(texture_name), "offset_mm": spec.offset_mm}
    seed = frame_seed(ren.seed, texture_name, index)
    if ren.renderer == "mitsuba" and ren.spp == "auto":
        variant = variant or choose_variant(ren.variant)
        Ya, Yb, info = render_until_converged(spec, tex, R, texture_name=texture_name, index=index, variant=variant,
                                              **place)
        Y = 0.5 * (Ya + Yb)
        halves = {"Y_a": Ya, "Y_b": Yb}
        renderer = {"renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_name": "mitsuba",
                    "renderer_version": mitsuba_version(), "renderer_variant": variant, "sampler": ren.sampler,
                    **auto_header(info)}
    elif ren.renderer == "mitsuba":
        variant = variant or choose_variant(ren.variant)
        spp = int(ren.spp)
        if ren.split_halves:
            half = max(1, spp // 2)
            seed_b = frame_seed(ren.seed + 7919, texture_name, index)
            (Ya, Yb), info = render_mitsuba_seeds(spec, tex, R, seeds=[seed, seed_b], variant=variant, spp=half,
                                                  **place)
            Y = 0.5 * (Ya + Yb)
            info = {"spp": 2 * info["spp"]}
            halves = {"Y_a": Ya, "Y_b": Yb}
        else:
            Y, info = render_mitsuba(spec, tex, R, seed=seed, variant=variant, return_info=True, **place)
            halves = {}
        renderer = {"renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_name": "mitsuba",
                    "renderer_version": mitsuba_version(), "renderer_variant": variant,
                    "spp": info["spp"], "spp_requested": int(ren.spp), "sampler": ren.sampler}
    else:
        Y = render_reference(spec, tex, R, **place)
        halves = {}
        renderer = {"renderer": f"reference {vtcsuite.__version__} analytic", "renderer_name": "reference",
                    "renderer_version": vtcsuite.__version__, "renderer_variant": "analytic", "spp": 0, "sampler": "none"}
    attrs = {**defocus_frame_truth(spec, texture_name, index, spec_digest=spec.digest),
             "seed": int(seed), "vtcsuite_version": vtcsuite.__version__, **renderer,
             "renderer_method": method_id(ren.renderer, auto=is_auto(spec))}
    return (Y, halves), attrs


# -- worker processes -----------------------------------------------------------------------------
def _worker_init(parent_pid: int | None = None):
    """Initializer of every worker: on Linux, SIGKILL when the parent dies, so a killed job leaves no worker
    behind (set first, before the slow imports: a parent killed while this worker was still starting would
    otherwise leave it orphaned; one already gone by then, ``parent_pid`` no longer our parent, ends it here);
    Dr.Jit single-threaded (bit-identical frames, see :func:`render_dataset`); SIGINT ignored (the parent stops
    the workers, so a Ctrl-C in a terminal, sent to the whole process group, does not make each worker print a
    traceback)."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl
            pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)  # the job died before the signal was armed
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import drjit as dr

    dr.set_thread_count(1)


_SINGLE_THREADED = False


def _with_texture_files(files: dict, render_fn, *args):
    """A frame task whose file textures resolve to ``files`` (a dataset's stored copies) in the worker."""
    with texture_files(files):
        return render_fn(*args)


def _in_external_worker(render_fn, *args):
    """A frame task on an external executor's worker (a Dask worker process): the first task of each
    process sets Dr.Jit single-threaded, as :func:`_worker_init` does for the engine's own pool (the
    same bit-identical frames); signals and the process's lifetime stay the cluster's business."""
    global _SINGLE_THREADED
    if not _SINGLE_THREADED:
        import drjit as dr

        dr.set_thread_count(1)
        _SINGLE_THREADED = True
    return render_fn(*args)


def worker_pool(n: int) -> ProcessPoolExecutor:
    """``n`` spawned worker processes (spawn: no fork of a process that holds Dr.Jit threads)."""
    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))


def stop_pool(pool: ProcessPoolExecutor, *, join_s: float = 10.0) -> None:
    """Cancel the queued work of ``pool``, terminate and join every worker process.

    ``shutdown(cancel_futures=True)`` drops the queued calls but waits for the running ones, and a
    Mitsuba frame can take minutes; there is no public API for the processes, so those of
    ``pool._processes`` (a stdlib attribute, stable since Python 3.2) are sent SIGTERM, joined, and
    killed if they have not ended after ``join_s``. Then the executor's manager thread is joined.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(join_s)
        if p.is_alive():  # pragma: no cover - a worker that ignores SIGTERM
            p.kill()
            p.join()
    pool.shutdown(wait=True)


# -- the engine -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameTask:
    """One frame of a job: its manifest ``key``, path ``rel`` below the dataset root, a progress
    ``label``, and the arguments of the job's ``render_fn`` (picklable when rendered by workers)."""

    key: Hashable
    rel: str
    label: str
    args: tuple


def _progress_bar(total: int, initial: int, stream, enabled: bool):
    tty = bool(getattr(stream, "isatty", lambda: False)())
    # a terminal: a live bar; a log file: one line per tenth of the job, not one per frame
    return tqdm(total=total, initial=initial, file=stream, disable=not enabled, unit="frame", dynamic_ncols=tty,
                ncols=None if tty else 100, mininterval=0.1 if tty else 0.0,
                miniters=None if tty else max(1, total // 10), leave=True)


def run_frame_job(out, spec, new_manifest: Callable[[], dict], tasks, render_fn: Callable[..., Any], *,
                  entry_key: Callable[[dict], Hashable], overwrite: bool = False, progress: bool = True,
                  stream=None, workers: int | None = None, in_process: bool = False,
                  max_frames: int | None = None,
                  on_frame_committed: Callable[[FrameTask, dict], None] | None = None,
                  executor: Executor | None = None, note: str | None = None) -> dict:
    """Render ``tasks`` (a list of :class:`FrameTask`, in manifest order) into the dataset ``out``.

    ``render_fn(*task.args)`` returns ``(Y, extra_channels, attributes)``; it runs in ``workers``
    spawned single-threaded Dr.Jit processes (default: one per core), or in this process when
    ``in_process``. ``new_manifest()`` gives the first manifest of a new dataset; ``entry_key(entry)``
    the task key of a manifest entry. Frames complete and valid are kept; ``max_frames`` stops after
    that many newly rendered frames (tests of resumption); ``on_frame_committed(task, entry)`` runs
    after each commit. Refuses (``DatasetError``) a folder locked by another job, or holding another
    spec's dataset unless ``overwrite``. Returns ``{"out", "rendered", "skipped", "total", "seconds"}``.

    ``executor`` (a :class:`concurrent.futures.Executor` this job does not own, e.g. a Dask client's
    ``get_executor()``) renders the frames instead of the engine's own pool, ``workers`` being its
    number of worker processes; each task first sets Dr.Jit single-threaded in its process. On an
    error or interrupt the job cancels its pending frames and leaves the executor's workers running.

    ``note``: a line printed on ``stream`` once the job holds the folder and has accepted it (the note of
    :func:`vtcsuite.datasets.continued_spec`: a refusal of the folder is not preceded by it).
    """
    out = Path(out)
    tasks = list(tasks)
    check_output(out, spec, overwrite=overwrite, planned=[t.rel for t in tasks])  # the last check before a write
    t0 = time.perf_counter()
    with dataset_lock(out, overwrite=overwrite) as folder:
        manifest = prepare_output(folder, spec, new_manifest, overwrite=overwrite)
        if note:
            print(note, file=stream or sys.stderr, flush=True)
        index = FrameIndex(folder, manifest, [t.key for t in tasks], entry_key)  # a killed run's journal read in
        entries = index.entries
        todo = [t for t in tasks if not frame_is_complete(out, entries.get(t.key), t.rel)]
        skipped = len(tasks) - len(todo)
        if max_frames is not None:
            todo = todo[:max_frames]
        rendered = 0
        bar = _progress_bar(len(tasks), skipped, stream or sys.stderr, progress)

        def commit(task, result):
            nonlocal rendered
            Y, extra, attrs = result
            index.commit(task.key, task.rel, Y, attrs, extra)  # EXR, journal line, a manifest checkpoint when due
            rendered += 1
            bar.set_postfix_str(task.label, refresh=False)
            bar.update(1)
            if on_frame_committed is not None:
                on_frame_committed(task, entries[task.key])
            kill_point("frame-committed", rendered)

        # Frames read their file textures from the dataset's own copies (stored by prepare_output, each checked
        # against the spec's digest), never from the source path again: a source image edited while the job
        # runs cannot leak into later frames, whose spec digest names the content that was stored.
        stored = texture_store.stored_files(out)
        try:
            if in_process:
                with texture_files(stored):
                    _run_here(render_fn, todo, commit)
            elif todo:
                fn = functools.partial(_with_texture_files, stored, render_fn) if stored else render_fn
                _run_in_pool(fn, todo, max(1, min(workers or os.cpu_count() or 1, len(todo))), commit,
                             executor=executor)
        except BaseException:
            bar.close()
            index.close(failing=True)  # a clean stop still leaves the manifest complete and no journal
            raise
        bar.close()
        index.close()
    return {"out": str(out), "rendered": rendered, "skipped": skipped, "total": len(tasks),
            "seconds": time.perf_counter() - t0}


#: Frames rendered in this process that may wait for the writer thread (:func:`_run_here`).
WRITE_QUEUE_FRAMES = 2


def _run_here(render_fn, todo, commit, *, queue_frames: int = WRITE_QUEUE_FRAMES) -> None:
    """Render ``todo`` in this process, one frame after another, and ``commit`` each on one writer thread while
    the next frame renders: the reference renderer and a GPU variant use one core, and the commit's waits (the
    fsyncs, the file system, the SHA-256) leave the interpreter lock to the render. OpenEXR's binding holds the
    lock while it encodes and the index's Python holds it too, so about half of the frame-write cost stays on
    the render's path (docs/datasets.md, "The frame index"; benchmarks/bench_index.py --felt). One writer in task
    order: the same files, journal and manifest as committing in line. At most ``queue_frames`` rendered frames
    wait; a commit that fails stops the renders (at most one more frame is rendered) and its exception is
    raised here, after the frames before it are committed. An exception in this thread (a render's error,
    Ctrl-C, SIGTERM's SystemExit) lets the commit in progress finish and writes none of the frames still
    waiting (a resume renders them again), then propagates; this thread returns only once the writer has
    ended, so nothing is written after the job's own clean-up (a signal during that wait is raised after it)."""
    import queue
    import threading

    frames: queue.Queue = queue.Queue(maxsize=max(1, int(queue_frames)))
    failed: list = []
    stop, ended = threading.Event(), threading.Event()

    def writer():
        try:
            while True:
                item = frames.get()
                if item is None:
                    return
                if not failed and not stop.is_set():  # after a failure or a stop the rest is drained, not written
                    try:
                        commit(*item)
                    except BaseException as exc:  # noqa: BLE001 - raised again in the rendering thread
                        failed.append(exc)
        finally:
            ended.set()

    thread = threading.Thread(target=writer, name="vtcsuite-frame-writer", daemon=True)
    thread.start()
    late = None
    try:
        for task in todo:
            if failed:
                break
            frames.put((task, render_fn(*task.args)))
    except BaseException:
        stop.set()
        raise
    finally:
        late = _end_writer(frames, ended, stop)
    if late is not None:
        raise late
    if failed:
        raise failed[0]


def _end_writer(frames, ended, stop):
    """Hand the writer of :func:`_run_here` its end mark and wait until it has ended (``ended`` set), whatever
    arrives meanwhile: a signal's exception (Ctrl-C, SIGTERM) during the wait stops the writer after its current
    commit and is returned, to be raised once the writer is gone (the job's clean-up must not run beside a
    commit). The wait is on an Event, not ``Thread.join``: in Python 3.11 a join interrupted by a signal marks a
    thread that is still running as ended (``_wait_for_tstate_lock`` releases its lock)."""
    late, sent = None, False
    while True:
        try:
            if not sent:
                frames.put(None)  # the writer takes every frame before it, so this never waits for long
                sent = True
            while not ended.wait(0.1):
                pass
            return late
        except BaseException as exc:  # noqa: BLE001 - kept and raised by the caller after the writer has ended
            stop.set()
            late = late or exc


def _run_in_pool(render_fn, todo, n_workers: int, commit, *, executor: Executor | None = None) -> None:
    """Render ``todo`` on ``n_workers`` processes, at most two frames per worker in flight, and
    ``commit`` each in this process as it arrives (only this process writes files). Any exit,
    normal or not (an error, SIGTERM's SystemExit, KeyboardInterrupt), stops and reaps the workers;
    with an external ``executor``, it cancels the pending frames instead (the workers are not ours)."""
    pool = worker_pool(n_workers) if executor is None else executor
    pending = {}
    workers: dict = {}

    def lost(in_flight):
        return WorkerLostError(_lost_message(workers.values(), in_flight, pool if executor is None else None))

    try:
        queue = list(reversed(todo))
        broken = False  # a worker died between two submits (the pool knew before a result said so)
        while (queue and not broken) or pending:
            while queue and not broken and len(pending) < 2 * n_workers:
                task = queue[-1]
                try:
                    fut = (pool.submit(render_fn, *task.args) if executor is None else
                           pool.submit(_in_external_worker, render_fn, *task.args))
                except BrokenProcessPool:
                    broken = True  # the frames in flight that did finish are committed below, then the loss raised
                    break
                queue.pop()
                # the worker processes, kept here: a broken pool forgets them before we can ask how they died
                workers.update(getattr(pool, "_processes", None) or {})
                pending[fut] = task
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            # the frames that finished are committed before a lost one is reported (a resume keeps them)
            for fut in sorted(done, key=lambda f: f.cancelled() or f.exception() is not None):
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    raise lost(list(pending.values())) from None  # those left: the lost worker's and the queued
                commit(pending.pop(fut), result)
        if broken:
            raise lost([])
    except BaseException:
        if executor is None:
            stop_pool(pool)
        else:
            for fut in pending:
                fut.cancel()
        raise
    if executor is None:
        pool.shutdown(wait=True)


def _lost_message(processes, in_flight, pool=None) -> str:
    """One line: which worker died, how (its exit status), and the frames in flight.

    The pool's manager thread reaps the dead worker itself (``terminate_broken`` joins every process);
    reading the exit status while it does races with its ``waitpid`` (the loser gets ECHILD and sees no
    status, which CI hit once). So the manager thread is joined first (it ends right after the join),
    then each status is polled for a bounded time; a live worker is not waited for long."""
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(timeout=5.0)
    how = "killed by the system"
    codes = []
    deadline = time.monotonic() + 2.0
    for p in list(processes):
        try:
            while True:
                p.join(timeout=0.05)
                code = p.exitcode
                if code is not None or time.monotonic() > deadline:
                    break
            if code not in (None, 0):
                codes.append(code)
        except Exception:  # noqa: BLE001 - the pool's internals are best effort
            pass
    if codes and codes[0] < 0:
        name = signal.Signals(-codes[0]).name
        how = f"killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")
    elif codes:
        how = f"exited with status {codes[0]}"
    labels = ", ".join(t.label for t in in_flight)
    where = f"while rendering one of: {labels}" if labels else "between frames"
    return (f"a worker process was {how} {where}; the frames committed before are valid: "
            "rerun the same command to resume")


def _worker_render(spec_data, source, texture, index, variant):
    (Y, extra), attrs = render_frame(parse_spec(spec_data, source=source), texture, index, variant=variant)
    return Y, extra, attrs


def _reference_render(spec, texture, index):
    (Y, extra), attrs = render_frame(spec, texture, index)
    return Y, extra, attrs


def _new_manifest(spec) -> dict:
    return {"format": FORMAT, "spec": spec.data, "spec_digest": spec.digest, "spec_source": spec.source,
            **manifest_records(spec, SPEC_KINDS["defocus"]), "renderer_method": renderer_method_record(spec),
            "frames": []}


def renderer_method_record(spec) -> dict:
    """The renderer method a new dataset of ``spec`` records (:func:`vtcsuite.provenance.method_record`):
    the method and its version, the suite's version, and for Mitsuba its version and sampler."""
    ren = spec.render
    extra = {"vtcsuite_version": vtcsuite.__version__}
    if ren.renderer == "mitsuba":
        extra.update(mitsuba_version=mitsuba_version(), sampler=ren.sampler, variant_requested=ren.variant)
    return method_record(ren.renderer, auto=is_auto(spec), **extra)


def is_auto(spec) -> bool:
    """Whether ``spec``'s frames are convergence-controlled: :func:`vtcsuite.provenance.renders_auto` of its
    render table (their method id carries the convergence rule's part)."""
    return renders_auto(spec.data["render"])


def blur_margin_warning(spec) -> str | None:
    """One line when more than half of the spec's path has a blur radius below the IQM-VTC margin
    (``BLUR_MARGIN x max(Lc, Lr)``, see :data:`vtcsuite.imaging.BLUR_MARGIN`), naming the spec's
    numbers and the distance where the blur reaches the margin; ``None`` otherwise."""
    q = spec.iqm
    R = spec.distances_mm
    b = blur_to_offset([spec.blur_radius_px(r) for r in R], q.Lc, q.Lr)
    thr = BLUR_MARGIN * max(q.Lc, q.Lr)
    below = int((b * max(q.Lc, q.Lr) < thr - 1e-9).sum())
    if 2 * below <= len(R):
        return None
    R0, k = spec.focus_distance_mm, spec.camera_k_px_mm
    Rm = margin_distance_mm(R0, k, thr)
    reach = (f"the blur reaches {thr:g} px at R = {Rm:.0f} mm" if Rm != float("inf") else
             f"the blur never reaches {thr:g} px (at most {k / R0:.2f} px, at infinity)")
    return (f"{spec.source}: the blur radius is below the IQM-VTC margin ({BLUR_MARGIN:g} x max(Lc, Lr) = {thr:g} px) "
            f"on {below} of {len(R)} frames ({below / len(R):.0%} of the path {min(R):g}-{max(R):g} mm), where the link "
            f"is not expected: camera aperture radius {spec.aperture_radius_mm:g} mm, f_px = {spec.focal_length_px:.1f}, "
            f"R0 = {R0:g} mm; {reach} (a larger aperture or a path farther from R0 widens the valid range)")


def renders_in_process(variant: str | None, executor=None) -> bool:
    """Whether a job renders its frames in this process rather than in worker processes: the reference
    renderer (cheap, deterministic) and a GPU variant (``cuda_*``: one device renders one frame at a
    time, and N processes each holding a CUDA context on one GPU would only contend for it). On a GPU
    the film accumulates samples with atomic adds in a varying order, so frames are not bit-identical
    run to run (a few pixels by an ulp); the CPU workers' single-threaded frames are. An external
    ``executor`` (a Dask cluster) always gets the frames."""
    if executor is not None:
        return False
    return variant is None or str(variant).startswith("cuda")


def render_dataset(spec, out_dir, *, overwrite: bool = False, progress: bool = True, stream=None,
                   max_frames: int | None = None, workers: int | None = None,
                   on_frame_committed=None, executor=None) -> dict:
    """Render every frame of ``spec`` into ``out_dir`` with :func:`run_frame_job`; returns its summary
    plus ``variant``.

    Every check of the input (work bound, textures exist and decode, Mitsuba variant works, output
    folder) runs before anything is written, so a bad input leaves no folder that would block the
    corrected rerun. The reference renderer runs in this process (cheap, deterministic). A spec that
    leaves more than half of its path with a blur radius below the IQM-VTC margin gets one
    ``warning: ...`` line on ``stream`` first (:func:`blur_margin_warning`); it is not an error.

    Mitsuba frames are rendered by ``workers`` processes (default: one per core), each running Dr.Jit
    single-threaded: a multi-threaded Mitsuba render accumulates samples with atomic adds in a
    varying order, which changes a few pixels by an ulp from run to run; one thread per process
    makes every frame bit-identical for the same spec and seed at the same throughput. Only this
    process writes files, so a killed worker cannot damage the dataset. With an ``executor`` (see
    :func:`run_frame_job`: a Dask cluster's, ``workers`` its size), every frame, the reference
    renderer's too, is a task on it.
    """
    spec, note = continued_spec(out_dir, spec, overwrite=overwrite)  # moved with its project: its own spec
    check_work_bound(_defocus_frame_count(spec), spec.width_px, spec.height_px, source=spec.source,
                     frames_field=f"trajectory.step_mm = {spec.trajectory.step_mm!r} with "
                                  f"{len(spec.textures)} texture(s)")
    check_textures(spec.textures)
    for warning in [blur_margin_warning(spec), *(texture_contrast_warning(t) for t in spec.textures)]:
        if warning:
            print(f"warning: {warning}", file=stream or sys.stderr, flush=True)
    use_mitsuba = spec.render.renderer == "mitsuba"
    variant = choose_variant(spec.render.variant) if use_mitsuba else None
    dist = spec.distances_mm
    tasks = []
    for tex, i in spec.frame_ids():
        label = f"{tex} {dist[i]:.0f} mm"
        args = (spec.data, spec.source, tex, i, variant) if use_mitsuba else (spec, tex, i)
        tasks.append(FrameTask((tex, i), frame_relpath(tex, i, dist[i]), label, args))
    summary = run_frame_job(
        out_dir, spec, lambda: _new_manifest(spec), tasks, _worker_render if use_mitsuba else _reference_render,
        entry_key=lambda e: frame_key(e, SPEC_KINDS["defocus"].reader_keys), overwrite=overwrite,
        progress=progress, stream=stream, workers=workers, in_process=renders_in_process(variant, executor),
        max_frames=max_frames, on_frame_committed=on_frame_committed, executor=executor, note=note)
    return {**summary, "variant": variant}
