"""Throughput against the sample count: Mitsuba camera samples/s for one paper frame as the spp
changes, per sampler, single-threaded (as the dataset workers run), kernel compile timed apart.

One run measured 8.7, 5.8, 5.7 and 10.9 M samples/s at 2 x 256, 2 x 528, 2 x 576 and 2 x 1024
spp in the workers; this separates the sampler from the rest. Timings are of this machine at this
moment: compare the ratios within one run.

Run: .venv/bin/python benchmarks/bench_spp.py [--resolution 256] [--spp 256,512,528,576,1024]
     [--samplers multijitter,independent,stratified] [--repeats 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vtcsuite.render.mitsuba_renderer import build_scene, choose_variant, set_variant
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import load_texture


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--spp", default="256,512,528,576,1024")
    ap.add_argument("--samplers", default="multijitter,independent")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="Dr.Jit threads (the workers use 1)")
    a = ap.parse_args(argv)
    import drjit as dr

    dr.set_thread_count(a.threads)
    spec = load_spec("paper").with_overrides(resolution=a.resolution)
    variant = choose_variant("auto")
    mi = set_variant(variant)
    tex = load_texture("noise_b100")
    print(f"{variant}, {a.threads} Dr.Jit thread(s), {spec.width_px} x {spec.height_px} px, R = 600 mm")
    print(f"{'sampler':>12} {'spp asked':>9} {'spp used':>8} {'load s':>7} {'1st render s':>12} {'render s':>9} "
          f"{'M samples/s':>11}")
    for sampler in a.samplers.split(","):
        for spp in (int(s) for s in a.spp.split(",")):
            s2 = spec.with_overrides(sampler=sampler)
            t0 = time.perf_counter()
            scene = mi.load_dict(build_scene(s2, tex, 600.0, variant=variant, seed=1, spp=spp))
            t1 = time.perf_counter()
            np.array(mi.render(scene, seed=1))
            t2 = time.perf_counter()
            times = []
            for r in range(a.repeats):
                t3 = time.perf_counter()
                np.array(mi.render(scene, seed=2 + r))
                times.append(time.perf_counter() - t3)
            used = int(scene.sensors()[0].sampler().sample_count())
            best = min(times)
            rate = spec.width_px * spec.height_px * used / best / 1e6
            print(f"{sampler:>12} {spp:>9} {used:>8} {t1 - t0:>7.2f} {t2 - t1:>12.2f} {best:>9.2f} {rate:>11.2f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
