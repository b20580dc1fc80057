"""Strong scaling of `vtcsuite study` on a local Dask cluster: one small fixed Mitsuba study rendered on
1 and on 2 single-threaded workers (frames/s, speed-up), the scheduler's round trip per task, and
what a 32-worker cluster would do for the full paper sweep from those numbers.

    .venv/bin/python benchmarks/bench_study.py [--resolution 64] [--spp 32] [--frames 6]

The study: 2 textures (noise_b100, pebbles) x 2 apertures (4, 8 mm) of the paper's camera, FRAMES
frames each (900 mm down in 100 mm steps), 2 x SPP/2 spp. Each run renders into a fresh folder;
its wall time includes starting the cluster (the workers' imports, Mitsuba's kernel compilation
on each worker's first frame), as a user's run does. Run it alone: other work on the machine's
cores changes both numbers.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from vtcsuite.experiments.study import dask_cluster, render_study
from vtcsuite.scenes.study import parse_study

#: The issue's measurement of the full profile on one core: 11.9 s per frame at 256 px, 2 x 528 spp.
PAPER_FRAME_S = 11.9
PAPER_FRAMES = 840  # 12 textures x 70 distances, Mitsuba


def small_study(resolution: int, spp: int, frames: int):
    return parse_study({
        "name": "bench", "base": "paper",
        "overrides": {"trajectory": {"step_mm": 100.0, "stop_mm": 900.0 - 100.0 * (frames - 1)},
                      "iqm": {"Lc": 2, "Lr": 2}, "render": {"spp": spp}},
        "grid": {"textures": ["noise_b100", "pebbles"], "aperture_radius_mm": [4.0, 8.0],
                 "resolution_px": [resolution]}}, source="bench_study")


def task_round_trip_s(n_tasks: int = 200) -> float:
    """Seconds per no-op task through a 1-worker cluster's executor (submit, run, result)."""
    with dask_cluster(workers=1) as (client, _):
        ex = client.get_executor(pure=False)
        ex.submit(int, 0).result()
        t0 = time.perf_counter()
        futs = [ex.submit(int, k) for k in range(n_tasks)]
        for f in futs:
            f.result()
        return (time.perf_counter() - t0) / n_tasks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--frames", type=int, default=6)
    args = ap.parse_args()
    plan = small_study(args.resolution, args.spp, args.frames)
    n_frames = sum(len(p.spec.frame_ids()) for p in plan.points)
    print(f"study: {len(plan.points)} datasets, {n_frames} Mitsuba frames at {args.resolution} px, "
          f"{args.spp} spp (2 halves)")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, 2):
            r = render_study(plan, Path(tmp) / f"w{w}", workers=w, progress=False)
            results[w] = r["seconds"]
            print(f"{w} worker(s): {r['seconds']:.1f} s, {n_frames / r['seconds']:.2f} frames/s, "
                  f"{w * r['seconds'] / n_frames:.2f} worker-s per frame")
    speedup = results[1] / results[2]
    eff = speedup / 2
    rt = task_round_trip_s()
    print(f"speed-up 2 vs 1 workers: {speedup:.2f} (parallel efficiency {eff:.0%}); scheduler round trip "
          f"{1e3 * rt:.1f} ms per task")
    waves = math.ceil(PAPER_FRAMES / 32)
    ideal = PAPER_FRAMES * PAPER_FRAME_S / 32
    print()
    print(f"On paper, 32 workers: the full paper sweep is {PAPER_FRAMES} Mitsuba frames at {PAPER_FRAME_S} s each on "
          f"one core (the issue's measurement, 256 px, 2 x 528 spp), {PAPER_FRAMES * PAPER_FRAME_S / 3600:.1f} "
          f"core-hours. 32 single-threaded workers take {PAPER_FRAMES} / 32 = {PAPER_FRAMES / 32:.2f} frames each: "
          f"{ideal / 60:.1f} min if perfectly balanced, {waves * PAPER_FRAME_S / 60:.1f} min with the last partial "
          f"wave ({waves} waves of {PAPER_FRAME_S} s); at the parallel efficiency measured here for 2 workers "
          f"({eff:.0%}), about {ideal / eff / 60:.1f} min. The scheduler's {1e3 * rt:.1f} ms per task and the "
          f"client's commit (one EXR and one manifest rewrite per frame, {32 / PAPER_FRAME_S:.1f} frames/s at 32 "
          "workers) are far below a frame's cost, so the client is not the bottleneck; the workers' first "
          "frames add Mitsuba's kernel compilation once per worker. A study's other points (apertures, focus "
          "distances, seeds) multiply the frame count and the time linearly, with the tail paid once per study, "
          "since several points run at once.")


if __name__ == "__main__":
    main()
