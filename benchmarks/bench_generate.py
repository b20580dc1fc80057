"""Throughput of `vtcsuite generate`: a small random set rendered on 1 and on 2 single-threaded workers
(scenes/s, frames/s, the strong-scaling ratio), the measured per-scene cost, and the plan for 10,000
scenes of 5 focus slices at 128 px with depth, CoC and all-in-focus.

    .venv/bin/python benchmarks/bench_generate.py [--spec dfd_random] [--n 6] [--seed 1] [--workers 1,2]

The set is ``scenes/dfd_random.toml`` by default (focal stacks of 5 slices at 128 px, 0-2 occluders,
slanted backgrounds, library textures, every channel: Y, depth.Z, coc_px, aif.Y), the same N scenes
(seed S) for every worker count, each run into a fresh folder. A run's wall time includes starting the
cluster (the workers' imports, Mitsuba's kernel compilation on each worker's first frame, the library
textures each worker loads once), as a user's run does; the per-scene cost is the 1-worker run's
steady-state worker-seconds per scene (frames after the first commit over the time from the first to
the last commit); the end-to-end figure, start-up amortised over N scenes, is printed beside it. Run
it alone: other work on the machine's cores changes every number.

By default each run's workers start with an empty Dr.Jit kernel cache (``--kernel-cache cold``): Dr.Jit
compiles a kernel for each scene and focus distance (their values are in the kernel), about half of a
frame's time here, and a new set pays it for every frame. Until 2026-12-21 the runs used the machine's
``~/.drjit``, filled by earlier runs of the same seed, so the rate was a re-render's, about 2x a new set's
(a new user's trial: 2.2 frames/s for new scenes against 4.9 for the same scenes again).

The 64-worker figure assumes: each worker a core as fast as this machine's; the per-scene cost as
measured here (the same spec and spp); no loss of scaling beyond what 1 -> 2 workers measured here
(Dask's per-task round trip is milliseconds against seconds per frame). The one client process, which
runs the local scheduler and commits every frame (EXR write, index), is measured too (its CPU time per
frame): the 64-worker figure is the larger of the workers' time and the client's.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

from vtcsuite.experiments.generate import cold_kernel_cache, generate
from vtcsuite.scenes.distribution import load_scene_set, scene_seed

TARGET_SCENES = 10_000
TARGET_SLICES = 5
TARGET_PX = 128


@contextlib.contextmanager
def _kernel_cache(mode: str, tmp: str):
    """For ``cold``, the workers started in the body get an empty Dr.Jit kernel cache
    (:func:`vtcsuite.experiments.generate.cold_kernel_cache` in ``tmp/home``); ``warm``: the machine's."""
    if mode != "cold":
        yield
        return
    home = Path(tmp) / "home"
    home.mkdir()
    with cold_kernel_cache(home):
        yield


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="dfd_random")
    ap.add_argument("--n", type=int, default=6, help="scenes per run (default 6)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--kernel-cache", choices=("cold", "warm"), default="cold",
                    help="cold (default): each run's workers start with an empty Dr.Jit kernel cache, as for a set "
                         "never rendered on this machine (every frame compiles its kernel); warm: the machine's "
                         "~/.drjit, which earlier runs of the same scenes filled")
    args = ap.parse_args()
    sset = load_scene_set(args.spec)
    counts = [int(w) for w in args.workers.split(",")]
    first = sset.draw(0, scene_seed(args.seed, 0)).spec
    print(f"set {sset.name} ({sset.source}): {args.n} scenes, seed {args.seed}; scene 0: "
          f"{len(first.focus_distances_mm)} slices at {first.width_px} x {first.height_px} px, channels "
          f"{', '.join(first.channels())}, renderer {first.render.renderer} at {first.render.spp} spp")
    print(f"Dr.Jit kernel cache: {args.kernel_cache}")
    runs = {}
    for w in counts:
        with tempfile.TemporaryDirectory(prefix="vtcsuite-bench-generate-") as tmp, _kernel_cache(args.kernel_cache, tmp):
            stamps = []
            cpu0 = time.process_time()
            t0 = time.perf_counter()
            doc = generate(sset, Path(tmp) / "set", n=args.n, seed=args.seed, workers=w, progress=False,
                           on_frame_committed=lambda *_, st=stamps: st.append(time.perf_counter()))
            wall = time.perf_counter() - t0
            client_cpu = time.process_time() - cpu0
        r = doc["run"]
        # steady state: the frames after the first commit over the time from the first to the last commit
        steady = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 2 else r["total"] / wall
        runs[w] = {"wall_s": wall, "frames": r["total"], "scenes": r["scenes"], "steady_fps": steady,
                   "first_s": stamps[0] - t0 if stamps else None, "client_cpu_per_frame": client_cpu / r["total"]}
        fps_scene = len(first.frame_ids())
        print(f"{w} worker(s): {r['scenes']} scenes, {r['total']} frames in {wall:.1f} s: "
              f"{r['scenes'] / wall:.3f} scenes/s, {r['total'] / wall:.2f} frames/s with start-up "
              f"(first frame after {runs[w]['first_s']:.1f} s); steady state {steady:.3f} frames/s, "
              f"{steady / fps_scene:.4f} scenes/s; this process (client, scheduler, commits): "
              f"{1e3 * client_cpu / r['total']:.0f} ms CPU per frame")
    base = runs[counts[0]]
    per_frame = counts[0] / base["steady_fps"]
    per_scene = per_frame * len(first.frame_ids())
    print(f"per-scene cost: {per_scene:.2f} worker-s ({per_frame:.3f} worker-s per frame; the {counts[0]}-worker "
          f"run's steady state; with its start-up amortised over {base['scenes']} scenes: "
          f"{base['wall_s'] * counts[0] / base['scenes']:.2f} worker-s)")
    if len(counts) > 1:
        a, b = counts[0], counts[-1]
        ratio = runs[b]["steady_fps"] / runs[a]["steady_fps"]
        print(f"strong scaling {a} -> {b} workers: {ratio:.2f}x in steady state, "
              f"{runs[a]['wall_s'] / runs[b]['wall_s']:.2f}x end to end (ideal {b / a:.0f}x; steady-state "
              f"efficiency {ratio / (b / a):.0%})")
    else:
        ratio, a, b = 1.0, counts[0], counts[0]
    frames_target = TARGET_SCENES * TARGET_SLICES
    scale = (TARGET_SLICES / len(first.focus_distances_mm)) * (TARGET_PX ** 2 / (first.width_px * first.height_px))
    eff = ratio / (b / a) if len(counts) > 1 else 1.0
    here_w = b
    here_h = TARGET_SCENES * per_scene * scale / (here_w * eff) / 3600
    h64_workers = TARGET_SCENES * per_scene * scale / (64 * eff) / 3600
    client = min(v["client_cpu_per_frame"] for v in runs.values())  # one core of client time per frame
    h64_client = frames_target * client / 3600
    h64 = max(h64_workers, h64_client)
    print(f"plan: {TARGET_SCENES} scenes x {TARGET_SLICES} slices at {TARGET_PX} px = {frames_target} frames "
          f"(this spec's per-scene cost scaled by slices and pixels: x{scale:.2f})")
    print(f"  this machine ({here_w} workers, the measured scaling): {here_h:.1f} h "
          f"({'under' if here_h < 8 else 'over'} the 8 h target)")
    print(f"  64 workers: {h64:.2f} h: the workers alone {h64_workers:.2f} h (each a core like this one, the {a} -> "
          f"{b} steady-state efficiency {eff:.0%} held to 64), the one client {h64_client:.2f} h at "
          f"{1e3 * client:.0f} ms CPU per frame (it must commit {frames_target / (h64_workers * 3600):.1f} frames/s "
          f"to keep up; at most {1 / client:.1f} frames/s on one core); "
          f"{'client-bound: split the set into --scenes ranges run by several clients into separate folders' if h64_client > h64_workers else 'worker-bound'}")


if __name__ == "__main__":
    main()
