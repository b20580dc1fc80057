"""Per-frame cost of writing a frame (EXR write + journal + manifest checkpoints), and what a user feels of it.

1. The index's scaling: :func:`vtcsuite.render.job.run_frame_job` in this process with a render function
   that costs nothing (it hands out real reference frames at 128 x 128, rendered before, with their real
   header attributes, so each EXR compresses and syncs like a real one and each manifest entry has a real
   frame's size) at 100, 1,000 and 10,000 frames: the wall time a frame (all of it the writing), the bytes of
   manifest written over the run, and that cost as a fraction of one reference-renderer frame at 128 px
   (median of 5, timed before and after each row: on a loaded machine the load moves between rows).
   "steady" is commit to commit (no job start or end). With ``--old`` the same jobs through the route before
   the journal (``commit_frame``: the whole manifest after every frame) at the sizes given, for comparison.
2. What a user feels (``--felt REPS``, default 8): :func:`vtcsuite.render.job.render_dataset` of a 121-frame
   128 px reference-renderer spec, with frames committed on the writer thread while the next renders (the
   engine's route) and committed in line (the route before), against the same frames rendered without
   writing, in alternating repetitions. The overhead is the extra wall time a frame, steady state. Two
   diagnostic routes take parts of the writing away to show where the overhead comes from: the writer
   thread without the EXR encoder (the channels' raw bytes written through the same atomic commit), and
   with the engine's bookkeeping only (no EXR, no journal line; the manifest checkpoints stay). Each route's
   render thread's own CPU time a frame is printed too, against the bare renders': what the writing costs the
   render by sharing the machine (caches, memory, the host) rather than by making it wait.
3. The writing's share of a training-set frame (``--scenes N``, default 6): ``dfd_random`` scenes (128 px, 5
   slices, 6 channels: Y, Y_a, Y_b, depth, CoC, all-in-focus; Mitsuba on one thread), commits in line, the
   render and the commit timed apart.

    .venv/bin/python benchmarks/bench_index.py                       # 100, 1000, 10000 frames; 8 reps felt
    .venv/bin/python benchmarks/bench_index.py --sizes 100,1000 --old 100,1000 --felt 0 --scenes 0

The targets (issue 22): flat within 20 % from 100 to 10,000 frames; under 10 % of a reference frame.
Timings on a loaded machine swing; compare the ratios within one run.

Until 2026-12-21 the function handed out one constant frame, which ZIP shrinks to about 1 kB: that
under-stated the cost of a real frame (about 60 kB to encode and sync) by about half.
"""

from __future__ import annotations

import argparse
import copy
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vtcsuite.datasets import FORMAT, MANIFEST, commit_frame, dataset_lock, prepare_output  # noqa: E402
from vtcsuite.render.job import FrameTask, render_frame, run_frame_job  # noqa: E402
from vtcsuite.scenes.spec import parse_spec  # noqa: E402

SPEC = {"name": "bench_index", "camera": {"resolution_px": [128, 128], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                                          "focus_distance_mm": 200.0},
        "target": {"textures": ["noise_b100"]},
        "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 50.0, "speed_mm_s": 10.0},
        "render": {"renderer": "reference"}}

_TEMPLATE: dict = {}
_FRAMES: list = []  # real reference frames of SPEC, handed out in turn


def trivial_render(k):
    return _FRAMES[k % len(_FRAMES)], {}, {**_TEMPLATE, "frame_index": int(k)}


def manifest_factory(spec):
    return lambda: {"format": FORMAT, "spec": spec.data, "spec_digest": spec.digest, "spec_source": spec.source,
                    "frames": []}


def tasks(n):
    return [FrameTask(k, f"frames/{k // 1000:02d}/{k:05d}.exr", str(k), (k,)) for k in range(n)]


class ManifestBytes:
    """Counts the bytes of manifest.json written (by watching its size after each commit)."""

    def __init__(self, root):
        self.root, self.total, self.last = Path(root), 0, None
        self.times = []

    def __call__(self, task, entry):
        self.times.append(time.perf_counter())
        st = os.stat(self.root / MANIFEST)
        key = (st.st_ino, st.st_mtime_ns)
        if key != self.last:
            self.total += st.st_size
            self.last = key


def run_new(spec, root, n):
    count = ManifestBytes(root)
    t0 = time.perf_counter()
    run_frame_job(root, spec, manifest_factory(spec), tasks(n), trivial_render,
                  entry_key=lambda e: e["attributes"]["frame_index"],
                  progress=False, in_process=True, on_frame_committed=count)
    per = (time.perf_counter() - t0) / n
    steady = (count.times[-1] - count.times[0]) / (len(count.times) - 1)  # commit to commit: no job start or end
    count(None, None)  # the last manifest, written when the job ends
    return per, steady, count.total


def run_old(spec, root, n):
    t0 = time.perf_counter()
    total = 0
    with dataset_lock(root) as folder:
        manifest = prepare_output(folder, spec, manifest_factory(spec))
        entries, order = {}, list(range(n))
        for t in tasks(n):
            Y, extra, attrs = trivial_render(t.key)
            commit_frame(root, t.rel, Y, attrs, extra, entries, t.key, manifest, order)
            total += (root / MANIFEST).stat().st_size
    per = (time.perf_counter() - t0) / n
    return per, per, total


def _ref_frame_s(spec, n: int = 5) -> float:
    times = []
    for i in range(1, n + 1):
        t0 = time.perf_counter()
        render_frame(spec, "noise_b100", i)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="100,1000,10000", help="frame counts (comma-separated)")
    ap.add_argument("--old", default="", help="frame counts to run through the old route too (comma-separated)")
    ap.add_argument("--dir", default=None, help="folder to make the scratch folders in (default: the system's "
                                                "temporary folder); only those are removed")
    ap.add_argument("--rounds", type=int, default=2, help="rounds over the sizes (new route), interleaved so that the "
                                                          "machine's drift falls on every size alike (default 2)")
    ap.add_argument("--felt", type=int, default=8, help="repetitions of what a user feels (0: not run)")
    ap.add_argument("--felt-px", type=int, default=128, help="the felt spec's frame size in pixels (default 128; "
                                                                 "the paper's spec renders 256)")
    ap.add_argument("--scenes", type=int, default=6, help="dfd_random scenes for the writing's share of a "
                                                          "training-set frame (0: not run)")
    args = ap.parse_args(argv)
    spec = parse_spec(copy.deepcopy(SPEC), source="bench_index")
    (_, _), attrs = render_frame(spec, "noise_b100", 0)  # the first pays the texture and the compilation
    _TEMPLATE.update(attrs)
    _FRAMES.extend(render_frame(spec, "noise_b100", i)[0][0] for i in range(len(spec.distances_mm)))
    ref_s = before = _ref_frame_s(spec)
    # a folder of our own, inside --dir when given: only what this run created is removed
    scratch = Path(tempfile.mkdtemp(prefix="bench_index.", dir=args.dir))
    print(f"reference frame, 128 px: {ref_s * 1e3:.1f} ms (median of 5)")
    print(f"{'route':6s} {'frames':>7s} {'ms/frame':>9s} {'vs ref':>7s} {'steady ms':>10s} {'vs ref':>7s} "
          f"{'manifest MB written':>20s}")
    rows = []
    try:
        run_new(spec, scratch / "warm-up", 10)  # the process's first EXR write, imports, caches: not per frame
        plan = [("new", n, run_new) for _ in range(max(1, args.rounds)) for n in _sizes(args.sizes)]
        plan += [("old", n, run_old) for n in _sizes(args.old)]
        for route, n, fn in plan:
            root = scratch / f"{route}-{n}"
            shutil.rmtree(root, ignore_errors=True)
            per, steady, written = fn(spec, root, n)
            after = _ref_frame_s(spec)  # the reference frame timed again beside each row
            ref_s, before = 0.5 * (before + after), after
            rows.append((route, n, steady))
            print(f"{route:6s} {n:7d} {per * 1e3:9.2f} {per / ref_s:7.1%} {steady * 1e3:10.2f} "
                  f"{steady / ref_s:7.1%} "
                  f"{written / 1e6:20.2f}", flush=True)
            shutil.rmtree(root, ignore_errors=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    med = {n: statistics.median(per for route, m, per in rows if route == "new" and m == n)
           for n in dict.fromkeys(n for route, n, _ in rows if route == "new")}
    if len(med) > 1:
        print("new route, steady state, median over the rounds: "
              + ", ".join(f"{n} frames {v * 1e3:.2f} ms" for n, v in med.items())
              + f"; largest / smallest = {max(med.values()) / min(med.values()):.2f} (target: within 1.20)")
    print(f"reference frame, 128 px, at the end: {_ref_frame_s(spec) * 1e3:.1f} ms (each row's ratio uses the mean of "
          "the "
          "reference frame timed before and after it: the machine's load moves)")
    if args.felt > 0:
        felt(args.felt, args.dir, args.felt_px)
    if args.scenes > 0:
        scene_share(args.scenes, args.dir)


def _sizes(text: str) -> list:
    return [int(x) for x in text.split(",") if x.strip()]


_RENDER_CPU: list = []  # thread CPU seconds of each reference render while :class:`_RenderCPU` is on


class _RenderCPU:
    """Within the block, each reference render records its own thread's CPU time (:data:`_RENDER_CPU`): a render
    slowed by waiting (for the interpreter lock) takes longer on the wall clock only; one slowed by the machine
    (the other core's work sharing caches, memory and the host) takes more CPU too."""

    def __enter__(self):
        from vtcsuite.render import job as J

        self._saved = J._reference_render

        def timed(*a):
            c = time.thread_time()
            try:
                return self._saved(*a)
            finally:
                _RENDER_CPU.append(time.thread_time() - c)

        J._reference_render = timed
        return self

    def __exit__(self, *exc):
        from vtcsuite.render import job as J

        J._reference_render = self._saved


def _cpu_mean() -> float:
    v = statistics.fmean(_RENDER_CPU) if _RENDER_CPU else float("nan")
    _RENDER_CPU.clear()
    return v


def _bare_s(spec) -> float:
    """Seconds a frame of ``spec``'s reference frames rendered one after another, nothing written."""
    from vtcsuite.render.job import _reference_render

    n = len(spec.distances_mm)
    t0 = time.perf_counter()
    for i in range(n):
        _reference_render(spec, spec.textures[0], i)
    return (time.perf_counter() - t0) / n


def _job_s(spec, root: Path, in_line: bool) -> float:
    """Seconds a frame, commit to commit, of ``render_dataset(spec)`` into ``root`` (removed after); ``in_line``
    commits each frame before the next renders (the engine's route before the writer thread)."""
    from vtcsuite.render import job as J

    times = []
    here = J._run_here
    if in_line:
        J._run_here = lambda fn, todo, commit, **kw: [commit(t, fn(*t.args)) for t in todo]
    try:
        J.render_dataset(spec, root, progress=False, on_frame_committed=lambda t, e: times.append(time.perf_counter()))
    finally:
        J._run_here = here
        shutil.rmtree(root, ignore_errors=True)
    return (times[-1] - times[0]) / (len(times) - 1)


def _no_encode(path, channels, attributes, *, sync_folder=True):
    """``write_exr_file`` without the EXR encoder: the channels' raw bytes written, fsynced and renamed
    through the same atomic commit (a diagnostic route: what the index and the file costs are without it)."""
    from vtcsuite.fileio import atomic_path, commit_atomic

    path = Path(path)
    tmp = atomic_path(path)
    try:
        with open(tmp, "wb") as f:
            for a in channels.values():
                f.write(memoryview(a).cast("B") if a.flags.c_contiguous else a.tobytes())
        return commit_atomic(tmp, path, sync_folder=sync_folder)
    finally:
        tmp.unlink(missing_ok=True)


class _Route:
    """One way of committing the frames of ``render_dataset``, set for the length of a ``with``: ``in_line``
    (each frame committed before the next renders), ``encode`` (False: :func:`_no_encode`), ``index`` (False:
    no EXR and no journal line either, only the engine's bookkeeping and the manifest checkpoints)."""

    def __init__(self, name, *, in_line=False, encode=True, index=True):
        self.name, self.in_line, self.encode, self.index = name, in_line, encode, index

    def __enter__(self):
        from vtcsuite import datasets as D
        from vtcsuite.render import job as J

        self._saved = (J._run_here, D.write_exr_file, D.FrameIndex._append)
        if self.in_line:
            J._run_here = lambda fn, todo, commit, **kw: [commit(t, fn(*t.args)) for t in todo]
        if not self.encode:
            D.write_exr_file = _no_encode
        if not self.index:
            D.write_exr_file = lambda path, channels, attributes, **kw: "0" * 64
            D.FrameIndex._append = lambda self, entry: None
        return self

    def __exit__(self, *exc):
        from vtcsuite import datasets as D
        from vtcsuite.render import job as J

        J._run_here, D.write_exr_file, D.FrameIndex._append = self._saved


ROUTES = [_Route("writer thread"), _Route("in line", in_line=True), _Route("thread, no EXR encode", encode=False),
          _Route("thread, bookkeeping only", index=False)]


def felt(reps: int, parent: str | None = None, px: int = 128) -> None:
    """Each repetition: the frames rendered bare, then through each of :data:`ROUTES` (their order rotated from
    one repetition to the next), then bare again; a route's overhead is its time a frame over the mean of the
    two bare runs around it. Short runs (121
    frames) and many repetitions: the machine's drift (10-20 % between runs a minute apart here) falls on
    every route alike, and the medians are taken over the repetitions."""
    spec = parse_spec(copy.deepcopy(SPEC), source="bench_index").with_overrides(
        {"trajectory.step_mm": 5.0, "camera.resolution_px": [px, px]})
    scratch = Path(tempfile.mkdtemp(prefix="bench_index_felt.", dir=parent))  # ours: removed after
    print(f"\nwhat a user feels: render_dataset of {len(spec.distances_mm)} reference frames at {px} px, steady state "
          "(ms a frame; overhead = extra over the same frames rendered without writing, in the same repetition)")
    print(f"{'rep':>3s} {'bare':>6s} " + " ".join(f"{r.name:>26s}" for r in ROUTES))
    over = {r.name: [] for r in ROUTES}
    cpu_over = {r.name: [] for r in ROUTES}
    try:
        with _RenderCPU():
            _bare_s(spec)  # warm: the texture, the kernels
            _cpu_mean()
            for k in range(reps):
                b1 = _bare_s(spec)
                c1 = _cpu_mean()
                got, cpu = {}, {}
                for r in ROUTES[k % len(ROUTES):] + ROUTES[:k % len(ROUTES)]:  # rotated: no route always runs first
                    with r:
                        got[r.name] = _job_s(spec, scratch / f"{k}-{len(got)}", in_line=False)
                    cpu[r.name] = _cpu_mean()
                got = {r.name: got[r.name] for r in ROUTES}
                b = 0.5 * (b1 + _bare_s(spec))
                c = 0.5 * (c1 + _cpu_mean())
                for name, t in got.items():
                    over[name].append(t / b - 1)
                    cpu_over[name].append(cpu[name] / c - 1)
                print(f"{k:3d} {b * 1e3:6.2f} " + " ".join(f"{f'{t * 1e3:.2f} ms {t / b - 1:+7.1%}':>26s}"
                                                        for t in got.values()), flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print("median overhead: " + ", ".join(f"{n} {statistics.median(v):+.1%}" for n, v in over.items())
          + " (target for the writer thread: under 10 %)")
    print("of which the render's own CPU time a frame (the same frames rendered bare: "
          f"{c * 1e3:.2f} ms in the last repetition), median: "
          + ", ".join(f"{n} {statistics.median(v):+.1%}" for n, v in cpu_over.items())
          + " (the rest is waiting: for the interpreter lock, for the writer)")


def scene_share(n_scenes: int, parent: str | None = None) -> None:
    """The writing's share of a training-set frame: ``n_scenes`` scenes of ``dfd_random`` (128 px, 5 focus
    slices, depth, CoC and all-in-focus; Mitsuba), each rendered into its own dataset in this process on one
    thread with the commits in line, the render and the commit (the EXR of every channel, the journal line,
    the checkpoints) timed apart."""
    import drjit as dr

    from vtcsuite import datasets as D
    from vtcsuite.experiments.generate import draw_scenes
    from vtcsuite.render import job as J
    from vtcsuite.render import scene as S
    from vtcsuite.scenes.distribution import load_scene_set

    spent = {"render": [], "commit": []}
    saved = (S._in_process, D.FrameIndex.commit, J._run_here)

    def timed(key, fn):
        def g(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key].append(time.perf_counter() - t)
        return g

    scratch = Path(tempfile.mkdtemp(prefix="bench_index_scenes.", dir=parent))  # ours: removed after
    threads = dr.thread_count()
    try:
        dr.set_thread_count(1)
        S._in_process = timed("render", saved[0])
        D.FrameIndex.commit = timed("commit", saved[1])
        J._run_here = lambda fn, todo, commit, **kw: [commit(t, fn(*t.args)) for t in todo]
        for d in draw_scenes(load_scene_set("dfd_random"), 11, list(range(n_scenes))):
            S.render_scene_dataset(d.spec, scratch / f"scene-{d.index}", progress=False, in_process=True)
    finally:
        S._in_process, D.FrameIndex.commit, J._run_here = saved
        dr.set_thread_count(threads)
        shutil.rmtree(scratch, ignore_errors=True)
    r, c = statistics.fmean(spent["render"][1:]), statistics.fmean(spent["commit"][1:])  # the first: set-up
    print(f"\ntraining-set frames (dfd_random, {n_scenes} scenes, {len(spent['render'])} frames, 128 px, 6 channels, "
          f"one thread, the first frame left out): render {r * 1e3:.1f} ms a frame, writing {c * 1e3:.2f} ms a frame "
          f"= {c / r:.1%} of a frame (committed in line)")


if __name__ == "__main__":
    main()
