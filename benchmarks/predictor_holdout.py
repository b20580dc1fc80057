"""Hold-out check of the predictor's domain: cameras that are not the grid's, predicted, then rendered.

``benchmarks/predictor_domain.py`` measures the predictor on one camera (96 px, 30 deg, R0 = 200 mm, a
fixed path per blur band). A user's camera differs in R0, field of view, frame size, offsets, path and
texel size, and the coupling of magnification and blur along the path ((R - R0) / R0) differs with
them. This script asks, for such cameras, what the domain promises: for every (camera, texture) it
runs ``vtcsuite predict``'s verdict, renders the path with the reference renderer, fits the exponent over
the same evaluation range, and counts how often an *inside* verdict held (|s_predicted - s_measured| <=
0.1) and how far the *outside* ones missed.

Writes ``vtcsuite/data/predictor_holdout.json`` (``vtcsuite predict`` quotes its summary beside each
verdict) and prints one line per case and the summary. About 2 minutes on 2 cores.

Usage: ``python benchmarks/predictor_holdout.py [--out PATH]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vtcsuite.analysis.exponent import fit_exponent
from vtcsuite.analysis.iqm import iqm
from vtcsuite.experiments.predict import DOMAIN_TOL, predict_texture
from vtcsuite.fileio import write_text_atomic
from vtcsuite.outputs import output_folder
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.scenes.textures import load_texture

OUT = Path(__file__).resolve().parents[1] / "vtcsuite" / "data" / "predictor_holdout.json"
#: name, resolution, fov (deg), aperture radius (mm), R0 (mm), path start/stop/step (mm), (Lc, Lr), texel (mm or None)
CAMERAS = (
    ("wide-500", [320, 240], 60.0, 3.0, 500.0, (3000.0, 1000.0, 100.0), (1, 1), 0.18),
    ("wide-500-coarse", [320, 240], 60.0, 3.0, 500.0, (3000.0, 1000.0, 100.0), (1, 1), None),
    ("tele-800", [256, 192], 25.0, 6.0, 800.0, (3000.0, 1000.0, 100.0), (2, 2), 0.5),
    ("near-300", [200, 150], 45.0, 10.0, 300.0, (1200.0, 400.0, 40.0), (3, 2), None),
    ("near-300-fine", [200, 150], 45.0, 10.0, 300.0, (1200.0, 400.0, 40.0), (3, 2), 0.05),
    ("paper-like-250", [160, 120], 35.0, 12.0, 250.0, (900.0, 300.0, 30.0), (5, 4), None),
)
TEXTURES = ("noise_b050", "noise_b100", "weave", "grass", "brick", "PHOTO")


def _photo(folder: Path) -> str:
    """A user's colour photograph: scikit-image's bundled ``coffee`` (600 x 400 RGB), as a PNG file."""
    import imageio.v3 as iio
    import skimage.data

    p = folder / "coffee.png"
    iio.imwrite(p, skimage.data.coffee())
    return str(p)


def case(camera, texture: str) -> dict:
    name, res, fov, a, R0, (start, stop, step), (Lc, Lr), texel = camera
    d = {"name": f"holdout-{name}", "camera": {"resolution_px": res, "fov_x_deg": fov, "aperture_radius_mm": a,
                                               "focus_distance_mm": R0},
         "target": {"textures": [texture], **({"texel_mm": texel} if texel else {})},
         "trajectory": {"start_mm": start, "stop_mm": stop, "step_mm": step, "speed_mm_s": step},
         "render": {"renderer": "reference"}, "iqm": {"Lc": Lc, "Lr": Lr, "window_fraction": 0.9}}
    spec = parse_spec(d, source=f"benchmarks/predictor_holdout.py:{name}")
    p = predict_texture(spec, texture)
    out = {"camera": name, "texture": texture if not texture.endswith(".png") else "coffee.png (file)",
           "verdict": p["verdict"], "inside": bool(p["domain"]["inside"]), "bound": p["domain"].get("worst_bound"),
           "s_predicted": p["s_predicted"], "s_measured": None, "diff": None}
    if p["s_predicted"] is None:
        return out
    tile = load_texture(texture)
    place = {"tiling": spec.texture_tiling(texture), "offset_mm": spec.offset_mm}
    R = np.asarray(p["range_mm"])
    q = np.array([iqm(render_reference(spec, tile, float(r), **place), Lc=Lc, Lr=Lr, window=0.9) for r in R])
    ev = p["eval_range_mm"]
    sel = (R >= ev[0]) & (R <= ev[1])
    s = fit_exponent(p["blur_radius_px"], q, sel).s
    out.update(s_measured=float(s), diff=float(p["s_predicted"] - s))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        photo = _photo(Path(tmp))
        for cam in CAMERAS:
            for tex in TEXTURES:
                r = case(cam, photo if tex == "PHOTO" else tex)
                rows.append(r)
                d = "n/a" if r["diff"] is None else f"{r['diff']:+.3f}"
                print(f"{r['camera']:>15} {r['texture']:>18}: {'inside ' if r['inside'] else 'outside'} "
                      f"(bound {r['bound'] if r['bound'] is None else round(r['bound'], 3)}) diff {d}  {r['verdict']}",
                      flush=True)
    ins = [r for r in rows if r["inside"] and r["diff"] is not None]
    held = [r for r in ins if abs(r["diff"]) <= DOMAIN_TOL]
    outs = [abs(r["diff"]) for r in rows if not r["inside"] and r["diff"] is not None]
    summary = {"cases": len(rows), "inside": len(ins), "inside_held": len(held),
               "inside_max_abs_diff": max((abs(r["diff"]) for r in ins), default=None),
               "outside_with_exponent": len(outs), "outside_median_abs_diff": float(np.median(outs)) if outs else None,
               "outside_within_tol": int(sum(v <= DOMAIN_TOL for v in outs)), "tol": DOMAIN_TOL,
               "cameras": len(CAMERAS), "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(summary, indent=1))
    doc = {"format": "vtcsuite-predictor-holdout/1", "made_by": "python benchmarks/predictor_holdout.py",
           "summary": summary, "cameras": [list(map(str, c)) for c in CAMERAS], "cases": rows}
    with output_folder(Path(args.out).parent, overwrite=True):  # package data: inventoried, never a user's file
        write_text_atomic(Path(args.out), json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
