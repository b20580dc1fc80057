"""Benchmark: camera samples/s, frames/s and the split between scene build, render and EXR write,
for the paper spec at its default size and at 512x512, and the same for the reference renderer.

Run: .venv/bin/python benchmarks/bench_render.py [--frames N]
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from vtcsuite.datasets import write_exr
from vtcsuite.render.mitsuba_renderer import set_variant, build_scene, choose_variant
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.textures import load_texture
from vtcsuite.scenes.spec import load_spec


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4)
    args = ap.parse_args()
    base = load_spec("paper")
    variant = choose_variant(base.data["render"]["variant"])
    mi = set_variant(variant)
    tex = load_texture("noise_b100")
    distances = np.linspace(900, 300, args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        for res in (base.width_px, 512):
            spec = base.with_overrides(resolution=res)
            spp = spec.data["render"]["spp"]
            t_build = t_render = t_write = 0.0
            for i, R in enumerate(distances):
                t0 = time.perf_counter()
                scene = mi.load_dict(build_scene(spec, tex, R, variant=variant, seed=i))
                t1 = time.perf_counter()
                img = np.array(mi.render(scene, seed=i), dtype=np.float32)[..., 0]
                t2 = time.perf_counter()
                write_exr(Path(tmp) / f"m{res}_{i}.exr", img, {"range_mm": float(R)})
                t3 = time.perf_counter()
                if i:  # the first frame includes JIT compilation; report steady state
                    t_build += t1 - t0; t_render += t2 - t1; t_write += t3 - t2
            n = len(distances) - 1
            total = t_build + t_render + t_write
            samples = spec.width_px * spec.height_px * spp * n
            print(f"mitsuba {variant} {spec.width_px}x{spec.height_px} {spp} spp: {samples / t_render / 1e6:.1f} M camera "
                  f"samples/s, {n / total:.2f} frames/s; per frame build {1e3 * t_build / n:.0f} ms, render "
                  f"{1e3 * t_render / n:.0f} ms, EXR write {1e3 * t_write / n:.1f} ms")
            t_ref = t_w = 0.0
            for i, R in enumerate(distances):
                t0 = time.perf_counter()
                img = render_reference(spec, tex, R)
                t1 = time.perf_counter()
                write_exr(Path(tmp) / f"r{res}_{i}.exr", img, {"range_mm": float(R)})
                t_ref += t1 - t0; t_w += time.perf_counter() - t1
            n = len(distances)
            print(f"reference {spec.width_px}x{spec.height_px}: {n / (t_ref + t_w):.1f} frames/s; per frame render "
                  f"{1e3 * t_ref / n:.0f} ms, EXR write {1e3 * t_w / n:.1f} ms")


if __name__ == "__main__":
    main()
