"""GPU benchmark: on a machine where Mitsuba's ``cuda_ad_rgb`` variant works,
camera samples/s of one paper frame at several sample counts, and per library texture the spp the
convergence control (``render.spp = "auto"``, target 1 %) reaches within a fixed time per frame.

Run: .venv/bin/python benchmarks/bench_gpu.py [--resolution 256] [--seconds 10] [--textures a,b]

Without a working CUDA variant it says why and exits 2 (nothing to measure); the CPU figures are
``benchmarks/bench_spp.py`` and ``benchmarks/bench_convergence.py``. On a GPU, frames are rendered
one at a time in one process (``vtcsuite.render.job.renders_in_process``); the film's atomic
accumulation makes them equal run to run only to an ulp in a few pixels, unlike the CPU workers'.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from vtcsuite.render.convergence import render_until_converged
from vtcsuite.render.mitsuba_renderer import build_scene, probe_variant, set_variant
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import TEXTURES, load_texture


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--spp", default="256,1024,4096")
    ap.add_argument("--seconds", type=float, default=10.0, help="time budget per frame for the 1 %% search")
    ap.add_argument("--textures", default=",".join(TEXTURES))
    ap.add_argument("--distance-mm", type=float, default=600.0)
    a = ap.parse_args(argv)
    ok, why = probe_variant("cuda_ad_rgb")
    if not ok:
        print(f"no GPU benchmark: Mitsuba's cuda_ad_rgb does not work here ({why})", file=sys.stderr)
        return 2
    mi = set_variant("cuda_ad_rgb")
    spec = load_spec("paper").with_overrides(resolution=a.resolution, variant="cuda_ad_rgb")
    tex = load_texture("noise_b100")
    print(f"cuda_ad_rgb, {spec.width_px} x {spec.height_px} px, R = {a.distance_mm:g} mm")
    print(f"{'spp':>6} {'first s':>8} {'render s':>9} {'M samples/s':>12}")
    for spp in (int(s) for s in a.spp.split(",")):
        scene = mi.load_dict(build_scene(spec, tex, a.distance_mm, variant="cuda_ad_rgb", seed=1, spp=spp))
        t0 = time.perf_counter()
        np.array(mi.render(scene, seed=1))
        t1 = time.perf_counter()
        np.array(mi.render(scene, seed=2))
        t2 = time.perf_counter()
        used = int(scene.sensors()[0].sampler().sample_count())
        print(f"{used:>6} {t1 - t0:>8.3f} {t2 - t1:>9.3f} {spec.width_px * spec.height_px * used / (t2 - t1) / 1e6:>12.1f}")
    print(f"\nspp reached for 1 % estimated IQM bias within {a.seconds:g} s per frame (target 1 %)")
    print(f"{'texture':>14} {'spp':>7} {'seconds':>8} {'estimate':>9} {'converged':>9}")
    for name in a.textures.split(","):
        auto = spec.with_overrides({"render.spp": "auto", "render.target_iqm_bias": 0.01, "render.spp_max": 1 << 20,
                                    "textures": [name]})
        start = time.perf_counter()
        # the round loop stops at the target; the time budget is checked between its checks via spp_max steps
        best = None
        for spp_max in (512, 2048, 8192, 32768, 131072, 1 << 20):
            s2 = auto.with_overrides({"render.spp_max": spp_max})
            _, _, info = render_until_converged(s2, load_texture(name), a.distance_mm, texture_name=name, index=0,
                                                variant="cuda_ad_rgb")
            best = info
            if info["converged"] or time.perf_counter() - start > a.seconds:
                break
        print(f"{name:>14} {best['spp']:>7} {best['seconds']:>8.2f} {100 * best['iqm_bias_estimate']:>+8.2f}% "
              f"{'yes' if best['converged'] else 'no':>9}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
