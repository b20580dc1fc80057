"""Benchmark: the all-in-focus image of scene frames, the noise-free reference against the Mitsuba
pinhole it replaced (scene method 1 -> 2, :data:`vtcsuite.provenance.KIND_METHODS`).

Part 1, frame cost. For ``dfd_slanted`` and ``dfd_occlusion`` (their own 128 px, their spp) it renders
``--frames`` distinct frames (the camera walks through the spec's path, as a dataset does: Dr.Jit bakes
each frame's plate transforms into its kernels, so every new frame compiles) with
:func:`vtcsuite.render.scene.render_scene_frame` (after: the reference all-in-focus image), and in
the same pass times the two all-in-focus routes of that frame alone: the reference
(:func:`~vtcsuite.render.plates_reference.reference_aif`) and the route of scene method 1 (a Mitsuba
pinhole at ``render.aif_spp`` as two halves of one loaded scene, where a plate is not fronto-parallel;
the exact reference otherwise). Before = after - reference + Mitsuba pinhole. Dr.Jit single-threaded,
as the dataset workers run; the ratios are within one run.

Part 2, agreement (64 px). For a slanted plate (35 deg), an occluder over a slanted background and a
colour texture on a slanted plate (the cases of ``tests/test_scene_aif.py``, with textures written
here) and for ``dfd_slanted``'s own plate at 64 px, Mitsuba's pinhole at ``--spp`` samples in all
(``--seeds`` renders, split into two halves A, B for the noise of their mean, RMS((A - B)/2)) against
the reference at grids of 4, 8, 16 and 32: the mean difference and the RMS difference over that
noise (sqrt(1 + (e / noise)^2) for a reference error e, 1 when it is exact), and the quadrature error
of each grid (RMS against the 32 grid) over the noise of Mitsuba's pinhole at aif_spp = 64 (two
32-spp renders), the figure the default grid was chosen by.

Measured (2 cores shared with other jobs, load 7-8: seconds inflated, ratios within the run): dfd_slanted
1.30 s/frame before, 1.04 after (1.25x; the Mitsuba pinhole was 40 % of a frame, the reference grid is
21 %); dfd_occlusion unchanged (fronto plates: the exact reference before and after). At 4224 spp the
8 x 8 grid's RMS difference is 3.3-5.4 noise levels of that render (mean difference within 0.26 of
one), the 32 x 32 grid's 1.02-1.03 (slanted, colour, dfd_slanted) and 1.76 (the fronto occluder's
edges, which a grid resolves as 1/n); the 8 x 8 grid's own error is 0.26-0.47 of the noise of Mitsuba's
pinhole at aif_spp = 64 (16 x 16: 0.05-0.20, four times the cost).

Run: .venv/bin/python benchmarks/bench_aif.py [--frames N] [--spp TOTAL] [--seeds N] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def frame_cost(spec_name: str, n_frames: int, variant: str) -> dict:
    from vtcsuite.render.plates_mitsuba import render_plates
    from vtcsuite.render.plates_reference import reference_aif
    from vtcsuite.render.scene import render_scene_frame
    from vtcsuite.scenes.scene import load_scene_spec

    spec = load_scene_spec(spec_name)
    if spec.motion.frames < 2:  # a still scene: advance the camera so every frame is new
        spec = spec.with_overrides({"motion.frames": n_frames + 1, "motion.step_mm": 10.0, "motion.speed_mm_s": 10.0})
    plates = spec.plates()
    W, H, f = spec.width_px, spec.height_px, spec.focal_length_px
    ren = spec.render
    fronto = all(p.fronto for p in plates)
    rows = []
    frames = [round(i * (spec.motion.frames - 1) / max(1, n_frames - 1)) for i in range(n_frames)]
    for i in frames:
        s = spec.kinematics()[i][1]
        _, t_frame = _timed(lambda i=i: render_scene_frame(spec, i, 0, variant=variant))
        _, t_ref = _timed(lambda s=s: reference_aif(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=s))
        if fronto:
            t_old = t_ref  # method 1 used the exact reference here too
        else:
            _, t_old = _timed(lambda s=s: render_plates(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=s,
                                                    spp=max(1, int(ren.aif_spp) // 2), seeds=[11, 12], pinhole=True,
                                                    variant=variant, sampler=ren.sampler))
        rows.append((i, t_frame, t_ref, t_old))
    a = np.array([r[1:] for r in rows])
    after = a[:, 0]
    before = a[:, 0] - a[:, 1] + a[:, 2]
    return {"spec": spec_name, "frames": frames, "fronto": fronto, "after_s": after, "before_s": before,
            "ref_s": a[:, 1], "old_aif_s": a[:, 2]}


def _textures(d: Path) -> dict:
    import skimage.io

    rng = np.random.default_rng(5)
    out = {}
    for name, arr in (("noise", rng.integers(20, 250, (40, 56))), ("noise2", rng.integers(10, 200, (24, 32))),
                      ("colour", rng.integers(10, 250, (24, 20, 3)))):
        out[name] = str(d / f"{name}.png")
        skimage.io.imsave(out[name], arr.astype(np.uint8), check_contrast=False)
    return out


def agreement(cases: dict, *, spp_total: int, n_seeds: int, variant: str, grids=(4, 8, 16, 32)) -> list:
    from vtcsuite.render.plates_mitsuba import render_plates
    from vtcsuite.render.plates_reference import supersampled_pinhole

    out = []
    per = max(1, spp_total // n_seeds)
    for name, (plates, rgb, cam) in cases.items():
        imgs, info = render_plates(plates, **cam, spp=per, seeds=range(1000, 1000 + n_seeds), variant=variant,
                                   rgb=rgb, pinhole=True)
        S = np.stack(imgs).astype(np.float64)
        A, B = S[: n_seeds // 2].mean(axis=0), S[n_seeds // 2:].mean(axis=0)
        mean = 0.5 * (A + B)
        noise = float(np.sqrt(np.mean(((A - B) / 2) ** 2)))
        (a64, b64), _ = render_plates(plates, **cam, spp=32, seeds=[7, 8], variant=variant, rgb=rgb, pinhole=True)
        noise_64 = float(np.sqrt(np.mean(((a64.astype(np.float64) - b64) / 2) ** 2)))
        refs = {n: supersampled_pinhole(plates, **cam, rgb=rgb, supersample=n).astype(np.float64) for n in grids}
        fine = refs[max(grids)]
        for n in grids:
            d = mean - refs[n]
            out.append({"case": name, "grid": n, "spp": n_seeds * int(info["spp"]), "noise": noise,
                        "mean_diff_over_noise": float(d.mean()) / noise,
                        "rms_diff_over_noise": float(np.sqrt(np.mean(d ** 2))) / noise,
                        "quad_err_over_noise64": float(np.sqrt(np.mean((refs[n] - fine) ** 2))) / noise_64,
                        "noise_64": noise_64})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--spp", type=int, default=4096, help="total Mitsuba samples per pixel of the agreement check")
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--quick", action="store_true", help="2 frames, 1024 spp in 16 seeds")
    args = ap.parse_args(argv)
    if args.quick:
        args.frames, args.spp, args.seeds = 2, 1024, 16
    import drjit as dr

    from vtcsuite.render.mitsuba_renderer import choose_variant
    from vtcsuite.scenes.geometry import Plate, slant_rotation
    from vtcsuite.scenes.scene import load_scene_spec

    dr.set_thread_count(1)
    variant = choose_variant("auto")
    print(f"Mitsuba variant {variant}, Dr.Jit single-threaded; seconds are this machine's, ratios within this run")
    print("\n1. Frame cost (128 px, distinct frames, compile included)")
    print(f"{'spec':<14} {'frames':>7} {'before s/frame':>15} {'after s/frame':>14} {'ratio':>6} "
          f"{'old aif share':>14} {'new aif share':>14}")
    for name in ("dfd_slanted", "dfd_occlusion"):
        r = frame_cost(name, args.frames, variant)
        b, a = float(np.median(r["before_s"])), float(np.median(r["after_s"]))
        print(f"{name:<14} {len(r['frames']):>7} {b:>15.3f} {a:>14.3f} {b / a:>6.2f} "
              f"{float(np.median(r['old_aif_s'] / r['before_s'])):>14.1%} "
              f"{float(np.median(r['ref_s'] / r['after_s'])):>14.1%}"
              + ("   (all fronto: the exact reference before and after)" if r["fronto"] else ""))
    with tempfile.TemporaryDirectory() as d:
        tex = _textures(Path(d))
        fr = tuple(tuple(r) for r in np.eye(3))

        def rot(ax, ay):
            return tuple(tuple(float(x) for x in row) for row in slant_rotation(ax, ay))

        cam = {"width_px": 64, "height_px": 64, "f_px": 80.0, "camera_z_mm": 20.0}
        spec = load_scene_spec("dfd_slanted").with_overrides({"camera.resolution_px": [64, 64]})
        cases = {
            "slanted 35 deg": ([Plate("bg", tex["noise"], (4.0, -3.0, 700.0), rot(0, 35), (900.0, 700.0), 4.7,
                                      "repeat", (1.0, 2.0))], False, cam),
            "occluder over slanted": ([Plate("bg", tex["noise"], (0.0, 0.0, 800.0), rot(10, -30), (1200.0, 900.0), 5.3,
                                             "mirror", (0.0, 0.0)),
                                       Plate("occ", tex["noise2"], (-9.3, 6.1, 300.0), fr, (70.3, 51.7), 3.1, "repeat",
                                             (0.5, -1.2))], False, cam),
            "colour slanted": ([Plate("bg", tex["colour"], (0.0, 0.0, 600.0), rot(-25, 20), (900.0, 900.0), 4.1,
                                      "mirror", (0.0, 0.0))], True, cam),
            "dfd_slanted 64 px": (spec.plates(), False, {"width_px": 64, "height_px": 64,
                                                          "f_px": spec.focal_length_px, "camera_z_mm": 0.0}),
        }
        rows = agreement(cases, spp_total=args.spp, n_seeds=args.seeds, variant=variant)
    print(f"\n2. Agreement with Mitsuba's pinhole (64 px, {rows[0]['spp']} spp in {args.seeds} seeds; noise = RMS of "
          "(A - B)/2 of the two halves)")
    print(f"{'case':<24} {'grid':>5} {'noise':>9} {'mean diff/noise':>16} {'RMS diff/noise':>15} "
          f"{'grid err/noise@64spp':>21}")
    for r in rows:
        print(f"{r['case']:<24} {r['grid']:>5} {r['noise']:>9.2e} {r['mean_diff_over_noise']:>16.3f} "
              f"{r['rms_diff_over_noise']:>15.3f} {r['quad_err_over_noise64']:>21.3f}")
    print("RMS diff/noise is sqrt(1 + (e/noise)^2) for a reference error e (1: no error the seeds can see); "
          "grid err/noise@64spp: RMS against the 32 grid over the noise of Mitsuba's pinhole at aif_spp = 64")
    return 0


if __name__ == "__main__":
    sys.exit(main())
