"""Convergence-controlled rendering (``render.spp = "auto"``) validated against the exact reference.

For every library texture at three distances of the paper camera (128 px, a = 8 mm, R0 = 200 mm),
one frame is rendered in rounds (:func:`vtcsuite.render.convergence.render_until_converged`, target
1 %, ceiling ``--spp-max``) and, at every check, the estimated remaining bias ``e`` of the debiased
IQM ``D = 2 IQM(Y) - (IQM(A) + IQM(B))/2`` is set against the bias of that ``D`` measured with the
noise-free reference renderer (``D / IQM(reference) - 1``). One table row per frame: the spp and
seconds at which ``|e|`` first fell below 2 % and 1 %, ``e`` and the measured bias there, and whether
``|e|`` bounds ``|measured|`` within twice the measured bias's Monte Carlo standard error ("-" where
the target was not reached below the ceiling; the last check is then shown). The measured bias of
one frame carries that frame's Monte Carlo error (shown as ``± se``: ``|D_even - D_odd| / 2``, D of
the even rounds against D of the odd ones, one degree of freedom) and the reference's own error
(its disc convolution: within 0.5 % of a brute force, ``bench_reference.py --accuracy``).

Near R0 the reference and Mitsuba used to disagree beyond any Monte Carlo error (measured at 128 px
with D at 2 x 2070 spp: grass +2.41 %, brick +1.65 %, noise_b150 +0.65 % at 300 mm): that floor was
the reference's disc convolution on the pixel grid, since corrected (render/reference.py: a 2x
sub-pixel grid and the disc's exact transfer; ``benchmarks/bench_reference.py --accuracy``).
``--floor-spp N`` still measures what remains per frame (D of a long render against the reference)
and compares the estimate with the measured bias above it.

Run: .venv/bin/python benchmarks/bench_convergence.py [--quick] [--textures a,b] [--spp-max 4096] [--floor-spp N]
(``--quick``: 2 textures, 900 mm, 64 px, ceiling 512; about 5 s.)
"""

from __future__ import annotations

import argparse
import sys
import time

from vtcsuite.analysis import iqm
from vtcsuite.render.convergence import render_until_converged
from vtcsuite.render.mitsuba_renderer import choose_variant, render_mitsuba_seeds
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import load_texture_image

#: Distances of the full table (mm): far (heavily blurred), middle, near R0.
DISTANCES_MM = (900.0, 550.0, 300.0)
#: The estimated-bias levels the table reports (relative).
LEVELS = (0.02, 0.01)


def first_below(history, level):
    """The first check of ``history`` whose ``|estimate| < level``, or None."""
    return next((h for h in history if abs(h["estimate"]) < level), None)


def run(textures, distances_mm, *, resolution: int, spp_max: int, window_fraction=None, floor_spp: int = 0,
        stream=sys.stdout):
    """Render, compare and print the table; returns its rows (dicts). ``floor_spp > 0`` adds the
    column ``floor``: D of an independent two-seed render of ``floor_spp`` samples in all against the
    reference (the renderer-reference disagreement plus D's own bias at that budget); ``bounds`` then
    compares ``|measured - floor|`` with ``|e|``."""
    over = {"render.spp": "auto", "render.target_iqm_bias": min(LEVELS), "render.spp_max": spp_max}
    if window_fraction is not None:
        over["iqm.window_fraction"] = window_fraction
    spec = load_spec("paper").with_overrides(over, resolution=resolution, textures=list(textures))
    variant = choose_variant(spec.data["render"]["variant"])
    q = spec.data["iqm"]
    w = {"Lc": q["Lc"], "Lr": q["Lr"], "window": q["window_fraction"]}
    print(f"paper camera at {spec.width_px} px, render.spp = 'auto' (rounds of 2 x {spec.render.spp_round_resolved} "
          f"spp, target {min(LEVELS):.0%}, ceiling {spp_max} spp), Mitsuba {variant}; measured = D / IQM(reference) - 1",
          file=stream)
    head = ["texture", "R_mm", "spp@2%", "s@2%", "e@2%", "meas@2%", "spp@1%", "s@1%", "e@1%", "meas@1%",
            *(["floor"] if floor_spp else []), "bounds", "exponent"]
    print("| " + " | ".join(head) + " |", file=stream)
    print("|" + "|".join("---" for _ in head) + "|", file=stream)
    rows = []
    for name in spec.textures:
        tex = load_texture_image(name)
        place = {"tiling": spec.texture_tiling(name), "offset_mm": spec.offset_mm}
        for R in distances_mm:
            index = min(range(len(spec.distances_mm)), key=lambda i: abs(spec.distances_mm[i] - R))
            R = spec.distances_mm[index]
            ref = iqm(render_reference(spec, tex, R, **place), **w)
            t0 = time.perf_counter()
            _, _, info = render_until_converged(spec, tex, R, texture_name=name, index=index, variant=variant, **place)
            row = {"texture": name, "R_mm": R, "iqm_reference": ref, "seconds_total": time.perf_counter() - t0,
                   "converged": info["converged"], "spp_final": info["spp"]}
            floor = 0.0
            if floor_spp:
                (a, b), _ = render_mitsuba_seeds(spec, tex, R, seeds=[10007 + index, 20011 + index], variant=variant,
                                                 spp=max(1, floor_spp // 2), **place)
                d_big = 2 * iqm(0.5 * (a + b), **w) - 0.5 * (iqm(a, **w) + iqm(b, **w))
                floor = row["floor"] = d_big / ref - 1
            cells = [name, f"{R:.0f}"]
            bounds = []
            for level in LEVELS:
                h = first_below(info["history"], level)
                shown = h or info["history"][-1]
                meas = shown["iqm_debiased"] / ref - 1
                se = shown["iqm_debiased_se"] / ref
                row[level] = {"reached": h is not None, "spp": shown["spp"], "seconds": shown["seconds"],
                              "estimate": shown["estimate"], "measured": meas, "measured_se": se}
                if h is None:
                    cells += [f">{shown['spp']}", "-"]
                else:
                    cells += [str(h["spp"]), f"{h['seconds']:.2f}"]
                cells += [f"{100 * shown['estimate']:+.2f} %", f"{100 * meas:+.2f} ± {100 * se:.2f} %"]
                bounds.append(abs(meas - floor) <= abs(shown["estimate"]) + 2 * se)
            row["bounds"] = all(bounds)
            cells += [f"{100 * floor:+.2f} %"] if floor_spp else []
            cells += ["yes" if all(bounds) else "no (" + ", ".join(
                f"{lv:.0%}" for lv, b in zip(LEVELS, bounds) if not b) + ")", f"{info['iqm_bias_exponent']:.2f}"]
            print("| " + " | ".join(cells) + " |", file=stream, flush=True)
            rows.append(row)
    n_b = sum(r["bounds"] for r in rows)
    n_c = sum(r["converged"] for r in rows)
    print(f"{n_c}/{len(rows)} frames reached 1 % below the ceiling; the estimate bounds the measured bias in "
          f"{n_b}/{len(rows)}", file=stream)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 textures, 900 mm, 64 px, ceiling 512 (a test runs it)")
    ap.add_argument("--textures", help="comma-separated texture names (default: every library texture)")
    ap.add_argument("--spp-max", type=int, default=None, help="ceiling, total spp (default 4096; --quick 512)")
    ap.add_argument("--floor-spp", type=int, default=0, help="add the renderer-reference floor column, measured "
                    "with an independent render of this many spp (e.g. 8192; default: none)")
    args = ap.parse_args(argv)
    if args.quick:
        textures = (args.textures or "noise_b150,grass").split(",")
        run(textures, (900.0,), resolution=64, spp_max=args.spp_max or 512, window_fraction=0.8)
    else:
        textures = args.textures.split(",") if args.textures else load_spec("paper").textures
        run(textures, DISTANCES_MM, resolution=128, spp_max=args.spp_max or 4096, floor_spp=args.floor_spp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
