"""Per-frame write overhead of the frame index (EXR write + journal + manifest checkpoints) against frames.

Runs :func:`vtcsuite.render.job.run_frame_job` in this process with a trivial render function (constant
128 x 128 arrays, the header attributes of a real reference frame, so each manifest entry has a real
frame's size) at 100, 1,000 and 10,000 frames, and prints the wall time a frame (everything but the render,
which costs nothing here: the overhead), the bytes of manifest written over the run, and that overhead as a
fraction of one reference-renderer frame at 128 px (median of 5, timed before and after each row: on a
loaded machine the load moves between rows). "steady" is commit to commit (no job start or end). With ``--old`` the
same jobs through the route before the journal (``commit_frame``: the whole manifest after every frame) at
the sizes given, for comparison.

    .venv/bin/python benchmarks/bench_index.py                       # 100, 1000, 10000 frames
    .venv/bin/python benchmarks/bench_index.py --sizes 100,1000 --old 100,1000

The targets (issue 22): flat within 20 % from 100 to 10,000 frames; under 10 % of a reference frame.
Timings on a loaded machine swing; compare the ratios within one run.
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

import numpy as np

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
_Y = np.full((128, 128), 0.25, np.float32)


def trivial_render(k):
    return _Y, {}, {**_TEMPLATE, "frame_index": int(k)}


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
    ap.add_argument("--dir", default=None, help="scratch folder (default: a temporary folder, removed)")
    args = ap.parse_args(argv)
    spec = parse_spec(copy.deepcopy(SPEC), source="bench_index")
    (_, _), attrs = render_frame(spec, "noise_b100", 0)  # the first pays the texture and the compilation
    _TEMPLATE.update(attrs)
    ref_s = before = _ref_frame_s(spec)
    scratch = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="bench_index."))
    print(f"reference frame, 128 px: {ref_s * 1e3:.1f} ms (median of 5)")
    print(f"{'route':6s} {'frames':>7s} {'ms/frame':>9s} {'vs ref':>7s} {'steady ms':>10s} {'vs ref':>7s} "
          f"{'manifest MB written':>20s}")
    rows = []
    try:
        run_new(spec, scratch / "warm-up", 10)  # the process's first EXR write, imports, caches: not per frame
        for route, sizes, fn in (("new", args.sizes, run_new), ("old", args.old, run_old)):
            for n in [int(s) for s in sizes.split(",") if s.strip()]:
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
        if not args.dir:
            shutil.rmtree(scratch, ignore_errors=True)
    new = [per for route, _, per in rows if route == "new"]
    if len(new) > 1:
        print(f"new route, steady state: largest / smallest per-frame overhead = {max(new) / min(new):.2f} "
              "(target: within 1.20)")
    print(f"reference frame, 128 px, at the end: {_ref_frame_s(spec) * 1e3:.1f} ms (each row's ratio uses the mean of "
          "the "
          "reference frame timed before and after it: the machine's load moves)")


if __name__ == "__main__":
    main()
