"""``vtcsuite study SPEC``: a study's datasets rendered as Dask tasks, analysed, and a validity map.

:func:`run_study` takes a loaded study (:func:`vtcsuite.scenes.study.load_study`: a base defocus
spec, or a scene spec, and a grid, one dataset per grid point) and

1. checks every point before anything is written (spec, work bound, textures, Mitsuba variant,
   each dataset folder: empty, the same spec's dataset to resume, or refused);
2. renders every frame of every point as one task on a Dask cluster: a
   ``dask.distributed.LocalCluster`` with one single-threaded worker process per core by default
   (``workers``), or an existing cluster (``scheduler`` address). Each point is the one frame-job
   engine's job (:func:`vtcsuite.render.job.render_dataset`, or for a scene base
   :func:`vtcsuite.render.scene.render_scene_dataset`, with the cluster as its executor), so
   frames are committed atomically by this process only, the manifest is rewritten after each,
   and a rerun resumes; several points run at once (threads of this process, each holding its own
   dataset's lock) so that the workers stay busy across dataset boundaries; one tqdm bar counts
   every frame of the study. The cluster is closed in ``finally``; an error or interrupt cancels
   the pending frames first.
3. (defocus points) analyses each dataset (:func:`vtcsuite.analysis.pipeline.analyze_dataset`, as ``vtcsuite
   analyze``; an analysis already made from the dataset as it is now is reused) and aggregates the
   **validity map** (:func:`validity_map`, :func:`validity_summary`): per grid point and texture the
   median VTC ratio and median ``|ratio - 1|`` over the point's evaluation range, against texture,
   aperture (so the blur-to-offset ratio) and range; written as ``OUT/validity_map.{csv,json}``,
   ``OUT/validity_summary.csv``, two figures and ``OUT/README.md`` / ``OUT/index.html``.

Pixels do not depend on where a frame runs: every worker process runs Dr.Jit single-threaded (the
engine's :func:`~vtcsuite.render.job.run_frame_job` sets it once per process), and a frame's seed
is a function of its spec, texture and index, so a study point's frames are bit-identical to
``vtcsuite render`` of the same spec, on any number of workers, after a worker is killed (Dask
reschedules its frame) and after the client is killed (the rerun keeps the committed frames).

Not computed here: the blur exponent per texture (``vtcsuite reproduce`` fits it over five texture
realisations; a study's seeds vary the sampler, not the texture).
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Executor, ThreadPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import VALID_TOL, analyze_dataset, load_analysis
from vtcsuite.datasets import (
    DatasetError,
    check_output,
    frame_is_complete,
    frame_key,
    journalled_entries,
    read_manifest,
    continued_spec,
)
from vtcsuite.errors import UsageError
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.imaging import BLUR_MARGIN
from vtcsuite.outputs import output_folder, preflight
from vtcsuite.render.job import blur_margin_warning, check_textures, check_work_bound, render_dataset
from vtcsuite.render.mitsuba_renderer import choose_variant
from vtcsuite.render.scene import check_scene_job, render_scene_dataset
from vtcsuite.reporting import Column, FigureRef, Report, Section, Table, fmt, new_figure, save_figure
from vtcsuite.scenes.kinds import SPEC_KINDS
from vtcsuite.scenes.study import StudyPlan
from vtcsuite.scenes.textures import TEXTURES

__all__ = ["KILL_WORKER_ONCE_ENV", "STUDY_FORMAT", "ClusterExecutor", "check_scheduler", "dask_cluster",
           "default_workers", "run_datasets_in_flight", "run_study", "study_report", "validity_map",
           "validity_summary"]

STUDY_FORMAT = "vtcsuite-study/1"
#: Test hook: the path of a marker file. The first frame task that creates it SIGKILLs its own
#: worker process (once per study, whichever worker it is), so a test can show that Dask
#: reschedules the frame and the pixels do not change.
KILL_WORKER_ONCE_ENV = "VTCSUITE_TEST_KILL_WORKER_ONCE"


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _gpu_study(plan) -> bool:
    """Whether the study's Mitsuba points render on a GPU variant (``cuda_*``)."""
    variants = {choose_variant(p.spec.render.variant) for p in plan.points if p.spec.render.renderer == "mitsuba"}
    return any(v.startswith("cuda") for v in variants)


# -- the cluster ----------------------------------------------------------------------------------
@contextmanager
def dask_cluster(*, workers: int | None = None, scheduler: str | None = None, timeout_s: float = 60.0):
    """``(client, n_workers)`` of a Dask cluster, closed on exit (whatever the exit).

    Without ``scheduler``: a ``LocalCluster`` of ``workers`` (default: one per core) worker
    processes with one thread each (Mitsuba renders single-threaded per process; see the module
    notes), no dashboard. With ``scheduler`` (``tcp://host:port``): a client of that cluster, whose
    workers are left running; ``n_workers`` counts its worker threads (at least one must join
    within ``timeout_s``). An address that cannot be reached is an ``OSError`` naming it.
    """
    import logging

    from dask.distributed import Client, LocalCluster  # deferred: heavy, and only studies need it

    cluster = client = None
    tornado_log = logging.getLogger("tornado.application")
    tornado_log.addFilter(_drop_cancellations)  # the frames a stopping job cancels: not errors to report
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=f"{timeout_s:g}s")
            except (OSError, TimeoutError) as exc:
                raise OSError(f"--scheduler {scheduler!r}: cannot connect ({type(exc).__name__}: {exc})") from None
            client.wait_for_workers(1, timeout=timeout_s)
        else:
            # no dashboard; the scheduler's HTTP server (its metrics) on a free local port: on Dask's default
            # (8787) a second study or set running on the machine printed a warning that the port was taken
            cluster = LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
                                   dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            client = Client(cluster)
            from vtcsuite.experiments.dask_plugins import QuietWorkers

            client.register_plugin(QuietWorkers(), name=QuietWorkers.name)
        yield client, max(1, sum(client.nthreads().values()))
    finally:
        # closed on an error or a signal, the cluster logs its farewells (workers removed with tasks they had
        # computed, futures cancelled): a user who pressed Ctrl-C sees them as warnings about their data
        try:
            with _quiet_cluster_logs(sys.exc_info()[0] is not None):
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
        finally:
            tornado_log.removeFilter(_drop_cancellations)


def _drop_cancellations(record) -> bool:
    """A logging filter: False (dropped) for a record of an exception that is a cancellation. The client's executor
    logs, through tornado, an error with a traceback for each future the job cancels when it stops (a Ctrl-C, a
    failed frame); the frames are rendered again on the next run, and the job says it stopped in one line."""
    import asyncio
    import concurrent.futures

    exc = record.exc_info[1] if record.exc_info else None
    return not isinstance(exc, (asyncio.CancelledError, concurrent.futures.CancelledError))


@contextmanager
def _quiet_cluster_logs(quiet: bool):
    """Within the block, with ``quiet``, the in-process loggers of ``distributed`` (the local scheduler's, the
    client's) report errors only; their levels are restored after."""
    import logging

    if not quiet:
        yield
        return
    loggers = [logging.getLogger(n) for n in ("distributed", "distributed.scheduler", "distributed.client",
                                              "distributed.core", "distributed.deploy", "distributed.nanny",
                                              "distributed.worker")]
    saved = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, saved):
            lg.setLevel(level)


def _study_task(fn, *args):
    """A frame task as the cluster runs it: :data:`KILL_WORKER_ONCE_ENV`'s hook, then ``fn(*args)``."""
    marker = os.environ.get(KILL_WORKER_ONCE_ENV, "").strip()
    if marker:
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            pass
        else:
            os.kill(os.getpid(), signal.SIGKILL)
    return fn(*args)


class ClusterExecutor(Executor):
    """The cluster's executor as the frame jobs of one study (or one generated scene set) see it:
    remembers its futures, so that :meth:`stop` cancels every pending frame of every dataset at once
    (and refuses new ones); each frame runs through :data:`KILL_WORKER_ONCE_ENV`'s test hook."""

    def __init__(self, inner: Executor):
        self._inner = inner
        self._futures: set = set()
        self._lock = threading.Lock()
        self._stopped = False

    def submit(self, fn, /, *args, **kwargs):
        with self._lock:
            if self._stopped:
                raise RuntimeError("the study is stopping; no new frame is submitted")
            fut = self._inner.submit(_study_task, fn, *args, **kwargs)
            self._futures.add(fut)
        fut.add_done_callback(self._forget)
        return fut

    def _forget(self, fut):
        with self._lock:
            self._futures.discard(fut)

    @property
    def stopping(self) -> bool:
        """Whether :meth:`stop` was called (the frames still running are cancelled, none is submitted)."""
        return self._stopped

    def stop(self):
        with self._lock:
            self._stopped = True
            pending = list(self._futures)
        for fut in pending:
            fut.cancel()


# -- checks and planning --------------------------------------------------------------------------
def run_datasets_in_flight(job, items, *, executor, n_workers: int, min_frames: int, parallel: int | None = None,
                           name: str = "dataset") -> None:
    """``job(item)`` for every item (one dataset each, rendering on the shared cluster ``executor``: a
    :class:`ClusterExecutor`) on threads of this process, enough datasets in flight that the workers stay busy
    across dataset boundaries (``parallel``, default: twice the workers' frames over the smallest dataset's
    frame count, plus one, at least 2). The first error stops the run: the cluster's pending frames are
    cancelled, the other threads' datasets stop at their next frame, and the error goes on."""
    k = parallel or max(2, math.ceil(2 * n_workers / max(1, min_frames)) + 1)
    k = max(1, min(k, len(items) or 1))
    threads = ThreadPoolExecutor(max_workers=k, thread_name_prefix=name)
    futures = {}
    try:
        futures = {threads.submit(job, item): item for item in items}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for f in done:
                f.result()  # one dataset's error stops the run
    except BaseException:
        executor.stop()
        threads.shutdown(wait=False, cancel_futures=True)
        wait([f for f in futures if not f.cancelled()], timeout=60)
        raise
    finally:
        threads.shutdown(wait=True)


def _frames_done(folder: Path, spec) -> int:
    """Frames of ``spec`` already committed and intact in ``folder`` (what a resumed job keeps): the manifest's and,
    after a killed run, those its frame journal lists beyond the last checkpoint (a journal the resume would refuse
    counts none of its frames)."""
    m = read_manifest(folder) if folder.is_dir() else None
    if not m or m.get("spec_digest") != spec.digest:
        return 0
    kind = SPEC_KINDS["scene" if _is_scene(spec) else "defocus"]
    # a later entry of a key replaces an earlier one, as the resume merges the journal into the manifest
    entries = {frame_key(e, kind.reader_keys): e for e in [*m.get("frames", []), *journalled_entries(folder, m)]}
    return sum(frame_is_complete(folder, entries.get(key), rel)
               for key, (rel, _) in kind.part("frames")(spec, spec.digest).items())


def _is_scene(spec) -> bool:
    return getattr(spec, "kind", None) == "scene"


def check_scheduler(address: str, *, timeout_s: float = 5.0) -> None:
    """Refuse (``UsageError`` naming ``--scheduler``) an address that is not ``SCHEME://HOST:PORT`` or, for
    ``tcp://``, where nothing accepts a connection within ``timeout_s``: before the study writes anything."""
    import socket
    from urllib.parse import urlsplit

    try:
        u = urlsplit(address)
        port = u.port
    except ValueError:
        u, port = None, None
    if u is None or not u.scheme or not u.hostname or port is None:
        raise UsageError(f"--scheduler {address!r} is not an address of the form tcp://HOST:PORT")
    if u.scheme != "tcp":
        return
    try:
        socket.create_connection((u.hostname, port), timeout=timeout_s).close()
    except OSError as exc:
        raise UsageError(f"--scheduler {address!r}: cannot connect ({exc.strerror or type(exc).__name__}); start the "
                         "scheduler first (`dask scheduler`), or leave --scheduler out for a local cluster") from None


def check_study(plan: StudyPlan, out, *, overwrite: bool = False, scheduler: str | None = None) -> list:
    """Every check that needs no write, for every point (``ValueError``/``SpecError``/``DatasetError``
    naming the point); returns the blur-margin warnings (one line per point that has one)."""
    out = Path(out)
    preflight(out, overwrite=overwrite, error_type=DatasetError)
    if scheduler:
        check_scheduler(scheduler)
    warnings = []
    variants = {p.spec.render.variant for p in plan.points if p.spec.render.renderer == "mitsuba"}
    for v in sorted(variants):
        choose_variant(v)  # ValueError naming render.variant
    for p in plan.points:
        s = p.spec
        try:
            if _is_scene(s):
                check_scene_job(s)
            else:
                check_work_bound(len(s.frame_ids()), s.width_px, s.height_px, source=s.source,
                                 frames_field=f"trajectory.step_mm = {s.trajectory.step_mm!r}")
                check_textures(s.textures)
            check_output(out / "datasets" / p.slug, s, overwrite=overwrite)
        except (ValueError, OSError) as exc:
            raise type(exc)(f"{plan.source}: grid point {p.id}: {exc}") from None
        w = None if _is_scene(s) else blur_margin_warning(s)
        if w:
            warnings.append(f"{p.id}: {w}")
    return warnings


def _study_doc(plan: StudyPlan, out: Path) -> dict:
    return {"format": STUDY_FORMAT, "name": plan.study.name, "description": plan.study.description,
            "source": plan.source, "digest": plan.digest, "study": plan.study.model_dump(mode="json"),
            "points": [{"id": p.id, "slug": p.slug, "values": p.values, "dataset": f"datasets/{p.slug}",
                        "spec_digest": p.spec.digest, "frames": len(p.spec.frame_ids())} for p in plan.points]}


# -- rendering ------------------------------------------------------------------------------------
def render_study(plan: StudyPlan, out, *, workers: int | None = None, scheduler: str | None = None,
                 overwrite: bool = False, progress: bool = True, stream=None, parallel_points: int | None = None,
                 on_frame_committed=None) -> dict:
    """Render every point's dataset into ``OUT/datasets/<slug>`` on a Dask cluster (see the module
    notes); returns ``{"rendered", "kept", "total", "seconds", "workers", "scheduler", "warnings"}``.

    ``parallel_points``: how many points' jobs run at once (default: enough for every worker to have
    two frames queued, at least 2). ``on_frame_committed(point, task, entry)`` runs after each commit.
    When every frame is already committed, no cluster is started.
    """
    from tqdm import tqdm

    out = Path(out)
    warnings = check_study(plan, out, overwrite=overwrite, scheduler=scheduler)
    stream = stream or sys.stderr
    for w in warnings:
        print(f"warning: {w}", file=stream, flush=True)
    total = sum(len(p.spec.frame_ids()) for p in plan.points)
    kept = 0 if overwrite else sum(_frames_done(out / "datasets" / p.slug, p.spec) for p in plan.points)
    t0 = time.perf_counter()
    with output_folder(out, overwrite=overwrite, error_type=DatasetError):  # a second study writer is refused
        write_json_atomic(out / "study.json", to_jsonable({**_study_doc(plan, out), "status": "rendering"}))
        if kept == total:  # every frame is there: no cluster to start
            return {"rendered": 0, "kept": kept, "total": total, "seconds": time.perf_counter() - t0, "workers": 0,
                    "scheduler": "none (every frame was there)", "warnings": warnings}
        if workers is None and scheduler is None and _gpu_study(plan):
            workers = 1  # one GPU: one worker process renders its frames one at a time
        with dask_cluster(workers=workers, scheduler=scheduler) as (client, n):
            executor = ClusterExecutor(client.get_executor(pure=False))
            tty = bool(getattr(stream, "isatty", lambda: False)())
            bar = tqdm(total=total, initial=kept, file=stream, disable=not progress, unit="frame", desc="study",
                       dynamic_ncols=tty, ncols=None if tty else 100, mininterval=0.1 if tty else 0.0,
                       miniters=None if tty else max(1, total // 10))
            bar_lock = threading.Lock()
            rendered = [0]

            def job(point):
                def committed(task, entry):
                    with bar_lock:
                        rendered[0] += 1
                        bar.set_postfix_str(f"{point.id} {task.label}", refresh=False)
                        bar.update(1)
                    if on_frame_committed is not None:
                        on_frame_committed(point, task, entry)

                render = render_scene_dataset if _is_scene(point.spec) else render_dataset
                return render(point.spec, out / "datasets" / point.slug, overwrite=overwrite, progress=False,
                              stream=io.StringIO(), workers=n, on_frame_committed=committed, executor=executor)

            min_frames = min(len(p.spec.frame_ids()) for p in plan.points)
            try:
                run_datasets_in_flight(job, plan.points, executor=executor, n_workers=n, min_frames=min_frames,
                                       parallel=parallel_points, name="study-point")
            finally:
                bar.close()
    return {"rendered": rendered[0], "kept": kept, "total": total, "seconds": time.perf_counter() - t0,
            "workers": n, "scheduler": scheduler or "LocalCluster", "warnings": warnings}


# -- analysis and the validity map ----------------------------------------------------------------
def analyze_point(folder: Path, *, measures=None, method: str = "causal_poly") -> dict:
    """The dataset's analysis: ``analysis.json`` when it was made from the dataset as it is now (same
    ``content_digest``) with the same estimator and focus measures, else :func:`analyze_dataset` (which
    verifies the dataset first) with ``method`` and ``measures`` (names or ``MODULE:FUNCTION``)."""
    m = read_manifest(folder)
    want = sorted(["iqm", *[x for x in (measures or []) if x != "iqm"]]) if measures else None
    if (folder / "analysis.json").is_file() and m is not None:
        try:
            a = load_analysis(folder)
        except (OSError, ValueError, DatasetError):
            a = None
        have = sorted((a.get("measures") or {}).get("measures", {})) or None if a is not None else None
        if a is not None and a.get("dataset_content_digest") == m.get("content_digest") and a.get("dataset_verified") \
                and a["config"]["method"] == method and have == want:
            return a
    return analyze_dataset(folder, method=method, measures=measures)


def _family(name: str) -> str:
    return TEXTURES[name].family if name in TEXTURES else "file"


def _f(v):
    return None if v is None or not np.isfinite(float(v)) else float(v)


def validity_map(points: list, analyses: dict) -> list:
    """Rows of the validity map: one per grid point and texture.

    ``points``: dicts with ``id``, ``slug`` and ``values`` (grid axis -> value), as in ``study.json``;
    ``analyses``: slug -> analysis dict (:func:`analyze_dataset`). Each row has the point's grid
    values, the dataset's aperture, focus distance, resolution, renderer and spp (from the
    analysis config), the texture with its family and beta, the evaluation range (mm), the
    blur-to-offset ratio ``b = sigma / max(Lc, Lr)`` over it (``b_min``, ``b_median``, ``b_max``),
    the median VTC ratio and median ``|ratio - 1|`` over it, its 90th percentile, the validity
    range (longest run within ``VALID_TOL``) and the fraction of frames where the link is expected.
    """
    rows = []
    for p in points:
        a = analyses[p["slug"]]
        c = a["config"]
        lo_hi = c.get("eval_range_mm")
        for tex, e in a["textures"].items():
            m = e["metrics"]
            R = np.asarray(e["range_mm"], float)
            b = np.asarray(e["blur_to_offset"], float)
            sel = (R >= lo_hi[0]) & (R <= lo_hi[1]) if lo_hi else np.zeros(R.shape, bool)
            rows.append({
                "point": p["id"], "slug": p["slug"], "texture": tex, "family": _family(tex), "beta": _f(e.get("beta")),
                "aperture_radius_mm": float(c["aperture_radius_mm"]),
                "focus_distance_mm": float(c["focus_distance_mm"]),
                "resolution_px": int(c["resolution_px"][0]), "seed": p["values"].get("seeds"),
                "renderer": c["renderer"], "spp": c["spp"], "iqm_source": e.get("iqm_source"),
                "eval_lo_mm": lo_hi[0] if lo_hi else None, "eval_hi_mm": lo_hi[1] if lo_hi else None,
                "n_frames": int(m["n_frames"]),
                "b_min": _f(b[sel].min()) if sel.any() else None,
                "b_median": _f(np.median(b[sel])) if sel.any() else None,
                "b_max": _f(b[sel].max()) if sel.any() else None,
                "vtc_ratio_median": _f(m["vtc_ratio_median"]), "abs_err_median": _f(m["vtc_ratio_median_abs_err"]),
                "abs_err_p90": _f(m["vtc_ratio_p90_abs_err"]),
                "valid_range_mm": m["vtc_valid_range_mm"],
                "link_expected_fraction": m.get("link_expected_fraction"),
            })
    return rows


def _median(vals):
    vals = [v for v in vals if v is not None]
    return float(np.median(vals)) if vals else None


def validity_summary(rows: list) -> list:
    """The map aggregated over every other grid axis (seeds, focus distances, resolutions, ...): one
    row per texture and aperture with the median of the points' median VTC ratio and median
    ``|ratio - 1|``, their spread (min, max over the points), the points counted, and the
    blur-to-offset range and evaluation range covered."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["texture"], r["aperture_radius_mm"]), []).append(r)
    out = []
    for (tex, a), rs in groups.items():
        errs = [r["abs_err_median"] for r in rs if r["abs_err_median"] is not None]
        ratios = [r["vtc_ratio_median"] for r in rs if r["vtc_ratio_median"] is not None]
        bmins = [r["b_min"] for r in rs if r["b_min"] is not None]
        bmaxs = [r["b_max"] for r in rs if r["b_max"] is not None]
        los = [r["eval_lo_mm"] for r in rs if r["eval_lo_mm"] is not None]
        his = [r["eval_hi_mm"] for r in rs if r["eval_hi_mm"] is not None]
        out.append({"texture": tex, "family": rs[0]["family"], "beta": rs[0]["beta"], "aperture_radius_mm": a,
                    "points": len(rs), "vtc_ratio_median": _median(ratios), "abs_err_median": _median(errs),
                    "abs_err_min": min(errs) if errs else None, "abs_err_max": max(errs) if errs else None,
                    "b_min": min(bmins) if bmins else None, "b_max": max(bmaxs) if bmaxs else None,
                    "eval_lo_mm": min(los) if los else None, "eval_hi_mm": max(his) if his else None,
                    "holds": None if not errs else bool(_median(errs) <= VALID_TOL)})
    return sorted(out, key=lambda r: (r["texture"], r["aperture_radius_mm"]))


def _heatmap(path: Path, summary: list) -> Path:
    textures = sorted({r["texture"] for r in summary})
    apertures = sorted({r["aperture_radius_mm"] for r in summary})
    grid = np.full((len(textures), len(apertures)), np.nan)
    for r in summary:
        if r["abs_err_median"] is not None:
            grid[textures.index(r["texture"]), apertures.index(r["aperture_radius_mm"])] = r["abs_err_median"]
    fig = new_figure(figsize=(1.6 + 1.1 * len(apertures), 1.2 + 0.45 * len(textures)), layout="constrained")
    ax = fig.add_subplot()
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis_r", vmin=0.0, vmax=max(0.5, np.nanmax(grid) if
                                                                                  np.isfinite(grid).any() else 0.5),
                   aspect="auto")
    for i in range(len(textures)):
        for j in range(len(apertures)):
            ax.text(j, i, "n/a" if not np.isfinite(grid[i, j]) else f"{grid[i, j]:.2f}", ha="center", va="center",
                    fontsize=8, color="w" if np.isfinite(grid[i, j]) and grid[i, j] > 0.25 else "k")
    ax.set_xticks(range(len(apertures)), [f"{a:g}" for a in apertures])
    ax.set_yticks(range(len(textures)), textures)
    ax.set_xlabel("aperture radius a (mm)")
    ax.set_title("median |VTC ratio - 1| (median over points)", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    return save_figure(fig, path, dpi=110)


def _ratio_figure(path: Path, points: list, analyses: dict) -> Path:
    textures = sorted({t for a in analyses.values() for t in a["textures"]})
    apertures = sorted({float(a["config"]["aperture_radius_mm"]) for a in analyses.values()})
    cmap_vals = {a: i / max(1, len(apertures) - 1) for i, a in enumerate(apertures)}
    n = len(textures)
    cols = min(3, n)
    rows_ = math.ceil(n / cols)
    fig = new_figure(figsize=(3.6 * cols, 2.8 * rows_), layout="constrained")
    from matplotlib import colormaps  # deferred with the figure

    cmap = colormaps["plasma"]
    for k, tex in enumerate(textures):
        ax = fig.add_subplot(rows_, cols, k + 1)
        ax.axhspan(1 - VALID_TOL, 1 + VALID_TOL, color="0.9", zorder=0)
        ax.axhline(1.0, color="0.4", lw=0.8)
        ax.axvline(BLUR_MARGIN, color="0.6", lw=0.8, ls=":")
        seen = set()
        for p in points:
            a = analyses[p["slug"]]
            e = a["textures"].get(tex)
            if e is None:
                continue
            ap = float(a["config"]["aperture_radius_mm"])
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.asarray(e["vtc_measured"], float) / np.asarray(e["vtc_theory"], float)
            b = np.asarray(e["blur_to_offset"], float)
            R = np.asarray(e["range_mm"], float)
            lo_hi = a["config"].get("eval_range_mm")
            sel = (R >= lo_hi[0]) & (R <= lo_hi[1]) & np.isfinite(ratio) if lo_hi else np.zeros(R.shape, bool)
            ok = np.isfinite(ratio)
            colour = cmap(0.1 + 0.75 * cmap_vals[ap])
            ax.plot(b[ok], ratio[ok], color=colour, lw=0.6, alpha=0.35)
            ax.plot(b[sel], ratio[sel], "o", ms=2.5, color=colour, label=None if ap in seen else f"a = {ap:g} mm")
            seen.add(ap)
        ax.set_ylim(0.0, 2.0)
        ax.set_title(tex, fontsize=9)
        ax.set_xlabel("blur-to-offset ratio b = sigma / max(Lc, Lr)", fontsize=8)
        ax.set_ylabel("VTC ratio measured / theory", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, path, dpi=110)


def _g(v) -> str:
    return "n/a" if v is None else f"{v:g}"


def study_report(out, doc: dict, rows: list, summary: list, analyses: dict) -> Path:
    """Write the validity map (CSV, JSON), the figures and ``README.md`` / ``index.html`` into ``out``."""
    out = Path(out)
    Table.from_records(rows).to_csv(out / "validity_map.csv", keys=[k for k in rows[0] if k != "valid_range_mm"])
    Table.from_records(summary).to_csv(out / "validity_summary.csv")
    write_json_atomic(out / "validity_map.json", to_jsonable({"format": STUDY_FORMAT, "study": doc["name"],
                                                              "digest": doc["digest"], "rows": rows,
                                                              "summary": summary}))
    (out / "figures").mkdir(exist_ok=True)
    _heatmap(out / "figures" / "validity_heatmap.png", summary)
    _ratio_figure(out / "figures" / "ratio_vs_blur.png", doc["points"], analyses)
    t = doc.get("timing", {})
    axes = ", ".join(f"{a} ({len(v)}: {', '.join(map(str, v))})" for a, v in
                     doc["study"]["grid"].items() if v is not None) or "none (one dataset)"
    intro = [f"Study `{doc['name']}` from `{doc['source']}`: {doc['description']}", "",
             (f"Base spec `{doc['study']['base']}`; grid axes {axes}; {len(doc['points'])} datasets in `datasets/`, "
             f"{t.get('total_frames', 'n/a')} frames. Rendering: {t.get('frames_rendered', 'n/a')} frames rendered and "
             f"{t.get('frames_kept', 'n/a')} kept from an earlier run, on {t.get('workers', 'n/a')} Dask worker(s) "
             f"({t.get('scheduler', 'n/a')}) in {fmt(t.get('render_s'), digits=1)} s; analysis "
             f"{fmt(t.get('analysis_s'), digits=1)} s.")]
    summary_table = Table([Column("texture", align="left"), Column("family", align="left"), Column("beta"),
                           Column("a (mm)", "aperture_radius_mm", _g), Column("points"),
                           Column("median ratio", "vtc_ratio_median"),
                           Column("median abs(ratio - 1)", "abs_err_median"),
                           Column("spread over points", lambda r: "n/a" if r["abs_err_min"] is None else
                                  f"{r['abs_err_min']:.2f}-{r['abs_err_max']:.2f}"),
                           Column("b over the range", lambda r: "n/a" if r["b_min"] is None else
                                  f"{r['b_min']:.2f}-{r['b_max']:.2f}"),
                           Column("range (mm)", lambda r: fmt(None if r["eval_lo_mm"] is None else
                                                             [r["eval_lo_mm"], r["eval_hi_mm"]])),
                           Column("holds", lambda r: "n/a" if r["holds"] is None else ("yes" if r["holds"] else "no"),
                                  align="center")], summary)
    point_table = Table([Column("point", align="left"), Column("texture", align="left"),
                         Column("median ratio", "vtc_ratio_median"), Column("median abs(ratio - 1)", "abs_err_median"),
                         Column("p90 abs(ratio - 1)", "abs_err_p90"),
                         Column("b median", "b_median"), Column("frames", "n_frames"),
                         Column("range (mm)", lambda r: fmt(None if r["eval_lo_mm"] is None else
                                                           [r["eval_lo_mm"], r["eval_hi_mm"]])),
                         Column("valid range (mm)", lambda r: fmt(r["valid_range_mm"]))], rows)
    notes = [(f"The VTC ratio is the measured VTC (the IQM relative rate, the dataset's IQM source: debiased from the "
             f"split halves where the frames have them) over the theory, per frame; each point's medians are over "
             f"its evaluation range (frames whose blur radius is at least {BLUR_MARGIN:g} x max(Lc, Lr) and where "
             f"the estimator has started, as `vtcsuite analyze` derives it). b = sigma / max(Lc, Lr) is the "
             f"blur-to-offset ratio. 'holds': median |ratio - 1| <= {VALID_TOL:g}. The summary takes the median "
             "over every other grid axis (seeds, focus distances, resolutions); the per-point table and "
             "`validity_map.csv` keep every point."), "",
             ("Not computed: the blur exponent per texture (see `vtcsuite reproduce`; it needs texture "
             "realisations, which a study's seeds, varying the sampler only, are not).")]
    if doc.get("warnings"):
        notes += ["", f"{len(doc['warnings'])} point(s) have most of their path below the blur margin (`render`'s "
                      "warning), so few frames are evaluated: " + "; ".join(w.split(":")[0] for w in doc["warnings"])]
    report = Report(f"Study {doc['name']}: validity map", intro=intro,
                    sections=[Section("Validity map (texture x aperture)", [summary_table, "", *notes]),
                              Section("Every point", [point_table])],
                    figures=[FigureRef("figures/validity_heatmap.png", "median |VTC ratio - 1|, texture x aperture"),
                             FigureRef("figures/ratio_vs_blur.png", "VTC ratio against the blur-to-offset ratio")])
    return report.write(out, markdown_name="README.md")


# -- the composition ------------------------------------------------------------------------------
def plan_to_continue(plan: StudyPlan, out, *, overwrite: bool = False, stream=None) -> StudyPlan:
    """``plan`` with each point's spec replaced by :func:`vtcsuite.datasets.continued_spec` of its dataset
    (a study folder moved or copied with its project: the points' recorded specs, whose file textures are the
    same content at another path); one ``note:`` line on ``stream`` counts them. ``plan`` itself when none is."""
    out = Path(out)
    points, moved = [], 0
    for p in plan.points:
        s, _ = continued_spec(out / "datasets" / p.slug, p.spec, overwrite=overwrite)  # one note for the study
        moved += s is not p.spec
        points.append(p if s is p.spec else dataclasses.replace(p, spec=s))
    if not moved:
        return plan
    print(f"note: {moved} of the {len(points)} point datasets in {out} were made from this study at another place "
          "(their file textures have the same content): continuing them under their recorded texture paths",
          file=stream or sys.stderr, flush=True)
    return dataclasses.replace(plan, points=tuple(points))


def run_study(plan: StudyPlan, out, *, workers: int | None = None, scheduler: str | None = None,
              overwrite: bool = False, progress: bool = True, stream=None, analysis: bool | None = None,
              measures=None, method: str = "causal_poly") -> dict:
    """Render (:func:`render_study`), analyse and report a study into ``out``; returns the study
    document also written to ``OUT/study.json`` (points, timing, ``readme`` path when analysed).
    ``analysis`` overrides the study's ``[study] analysis``; ``method`` and ``measures`` are the cue
    estimator and the focus measures each point's analysis uses (names or ``MODULE:FUNCTION``; checked
    before anything renders)."""
    from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS
    from vtcsuite.analysis.measures import resolve_measures

    DERIVATIVE_METHODS.resolve(method)
    if measures:
        resolve_measures(measures)
    out = Path(out)
    stream = stream or sys.stderr
    plan = plan_to_continue(plan, out, overwrite=overwrite, stream=stream)  # moved with its project: its points' specs
    r = render_study(plan, out, workers=workers, scheduler=scheduler, overwrite=overwrite, progress=progress,
                     stream=stream)
    doc = {**_study_doc(plan, out), "status": "rendered", "warnings": r["warnings"],
           "timing": {"render_s": r["seconds"], "frames_rendered": r["rendered"], "frames_kept": r["kept"],
                      "total_frames": r["total"], "workers": r["workers"], "scheduler": r["scheduler"]}}
    do_analysis = (plan.analysis if analysis is None else analysis) and not plan.is_scene
    if plan.is_scene:
        doc["analysis"] = ("not run: the points are scene datasets (the validity map is the defocus cue's); "
                           "`vtcsuite analyze DATASET` analyses one by its windows")
    with output_folder(out, overwrite=True, error_type=DatasetError, stream=io.StringIO()):  # checked above
        if do_analysis:
            t0 = time.perf_counter()
            analyses = {}
            for p in plan.points:
                if progress:
                    print(f"analysing {p.id}", file=stream, flush=True)
                analyses[p.slug] = analyze_point(out / "datasets" / p.slug, measures=measures, method=method)
            doc["timing"]["analysis_s"] = time.perf_counter() - t0
            rows = validity_map(doc["points"], analyses)
            summary = validity_summary(rows)
            doc["status"] = "analysed"
            doc["readme"] = str(study_report(out, doc, rows, summary, analyses))
        write_json_atomic(out / "study.json", to_jsonable(doc))
    return doc

