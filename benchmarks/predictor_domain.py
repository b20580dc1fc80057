"""The spectral predictor's validated domain, measured against the reference renderer.

For a grid of cameras (blur-radius band along the path x texels per pixel x IQM offsets) and several
textures (1/f^beta noise, photographs, a periodic weave, cellular pebbles), render the path with the
noise-free reference renderer at four texture offsets (four realisations of the texture), fit the
exponent ``s`` of ``IQM ~ sigma^-s`` over the path, and compare it with the predictor's ``s``
(:func:`vtcsuite.analysis.spectral.predict_path`, model ``"reference"``: the renderer's own kernel).
A cell is *within* when the predicted ``s`` is within ``TOL`` of every realisation's (a user renders one
realisation: the window's sampling of the texture is part of what the prediction must survive).

Writes ``vtcsuite/data/predictor_domain.json`` (package data: ``vtcsuite predict`` reads it to say
whether a camera and texture lie inside the domain where the predictor was measured within
``TOL`` = 0.1 of the renderer) and prints one line per cell and the summary table.

Camera: 96 x 96 px, 30 deg (f = 179 px), R0 = 200 mm, 12 frames from R_near to 900 mm, the
aperture chosen per band so that the blur radius spans the band exactly (sigma(900) = hi,
sigma(R_near) = lo); texel size so that the texels per pixel at the path's geometric centre is
the grid value (it varies by sqrt(900 / R_near) either way along the path).

Usage: ``python benchmarks/predictor_domain.py [--quick] [--out PATH]`` (about 5 min on 2 cores;
``--quick``: two textures, one offset, a few seconds, for a smoke run).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from vtcsuite.analysis.iqm import iqm
from vtcsuite.analysis.spectral import predict_path, texture_spectrum
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.experiments.predict import domain_family
from vtcsuite.fileio import write_text_atomic
from vtcsuite.outputs import output_folder
from vtcsuite.scenes.textures import load_texture

SIGMA_BANDS_PX = ((0.5, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 20.0))
TEXELS_PER_PX = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)
OFFSETS = ((1, 1), (3, 2), (5, 4))
TEXTURES_USED = ("noise_b050", "noise_b100", "noise_b150", "grass", "brick", "weave", "pebbles")
TOL = 0.1
#: Texture patches (offsets) per cell: the spread of one render's exponent about the texture's is estimated from
#: them (``vtcsuite predict`` bounds one render's miss by the Student prediction interval over these).
N_REALISATIONS = 4
R0_MM, R_FAR_MM, N_FRAMES, RES_PX, FOV_DEG = 200.0, 900.0, 12, 96, 30.0
#: Side of the IQM window (px): ``window_fraction`` 0.9 of the 96 px frame. A cell's texels across the window
#: (``texels_per_px x WINDOW_PX``) is the axis ``vtcsuite predict`` compares a camera with: how much of the
#: texture the measurement sees, whatever the resolution.
WINDOW_PX = 0.9 * RES_PX
OUT = Path(__file__).resolve().parents[1] / "vtcsuite" / "data" / "predictor_domain.json"


def cell_spec(texture, band, m, offsets, offset_mm=(0.0, 0.0)):
    f_px = (RES_PX / 2) / math.tan(math.radians(FOV_DEG / 2))
    lo, hi = band
    k = hi / (1 / R0_MM - 1 / R_FAR_MM)
    r_near = 1.0 / (1 / R0_MM - lo / k)
    R = np.geomspace(R_FAR_MM, r_near, N_FRAMES)
    centre = math.sqrt(R_FAR_MM * r_near)
    d = {"name": "predictor-domain", "camera": {"resolution_px": [RES_PX, RES_PX], "fov_x_deg": FOV_DEG,
                                                "aperture_radius_mm": k / f_px, "focus_distance_mm": R0_MM},
         "target": {"textures": [texture], "texel_mm": centre / (f_px * m), "offset_mm": list(offset_mm)},
         "trajectory": {"start_mm": R_FAR_MM, "stop_mm": float(R[-1]), "step_mm": 50.0, "speed_mm_s": 50.0},
         "render": {"renderer": "reference"}, "iqm": {"Lc": offsets[0], "Lr": offsets[1], "window_fraction": 0.9}}
    return parse_spec(d, source="benchmarks/predictor_domain.py"), R


def measure_cell(texture, tile, spectrum, band, m, offsets, n_offsets):
    spec, R = cell_spec(texture, band, m, offsets)
    size_mm = spec.texture_record(texture)["size_mm"]
    s_meas = []
    for j in range(n_offsets):
        off = (0.0, 0.0) if j == 0 else (0.37 * j * float(size_mm[0]), 0.21 * j * float(size_mm[1]))
        sp = spec.with_overrides({"target.offset_mm": list(off)}) if j else spec
        q = iqm_series(sp, texture, tile, R, offsets)
        sigma = sp.aperture_radius_mm * sp.focal_length_px * (1 / R0_MM - 1 / R)
        s_meas.append(-float(np.polyfit(np.log(sigma), np.log(q), 1)[0]))
    p = predict_path(spectrum, R, -50.0, focal_length_px=spec.focal_length_px, texel_mm=spec.texel["texel_mm"],
                     aperture_radius_mm=spec.aperture_radius_mm, focus_distance_mm=R0_MM, Lc=offsets[0],
                     Lr=offsets[1], model="reference")
    s_pred = -p["exponent_fit"]
    mean = float(np.mean(s_meas))
    worst = max(abs(s_pred - v) for v in s_meas)
    return {"texture": texture, "family": domain_family(texture), "offsets": list(offsets), "sigma_band_px": list(band),
            "texels_per_px": m, "window_texels": m * WINDOW_PX, "s_predicted": s_pred, "s_measured": s_meas,
            "s_measured_mean": mean, "diff": s_pred - mean, "max_abs_diff": worst,
            "spread": float(np.ptp(s_meas)) if len(s_meas) > 1 else None, "within": bool(worst <= TOL)}


def iqm_series(spec, texture, tile, R, offsets):
    place = {"tiling": spec.texture_tiling(texture), "offset_mm": spec.offset_mm}
    return np.array([iqm(render_reference(spec, tile, float(r), **place), Lc=offsets[0], Lr=offsets[1], window=0.9)
                     for r in R])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two textures, one offset (a smoke run; writes nothing)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    textures = ("noise_b100", "grass") if args.quick else TEXTURES_USED
    n_off = 1 if args.quick else N_REALISATIONS
    bands = SIGMA_BANDS_PX[1:3] if args.quick else SIGMA_BANDS_PX
    ms = (0.3, 3.0) if args.quick else TEXELS_PER_PX
    t0 = time.perf_counter()
    cells = []
    for tex in textures:
        tile = load_texture(tex)
        spectrum = texture_spectrum(tile)
        for band in bands:
            for m in ms:
                for off in OFFSETS:
                    c = measure_cell(tex, tile, spectrum, band, m, off, n_off)
                    cells.append(c)
                    print(f"{tex:>11} sigma {band[0]:>4g}-{band[1]:<4g} px  m {m:>4g}  L {off}: s pred {c['s_predicted']:+.3f} "
                          f"meas {c['s_measured_mean']:+.3f} (spread {c['spread'] if c['spread'] is not None else 0:.3f})"
                          f"  diff {c['diff']:+.3f}  {'ok' if c['within'] else 'MISS'}", flush=True)
    secs = time.perf_counter() - t0
    print(f"{len(cells)} cells in {secs:.0f} s; within {TOL}: {sum(c['within'] for c in cells)}")
    print(summary_table(cells))
    if not args.quick:
        doc = {"format": "vtcsuite-predictor-domain/1", "made_by": "python benchmarks/predictor_domain.py",
               "tol": TOL, "model": "reference", "seconds": round(secs, 1),
               "camera": {"resolution_px": [RES_PX, RES_PX], "fov_x_deg": FOV_DEG, "focus_distance_mm": R0_MM,
                          "far_mm": R_FAR_MM, "frames": N_FRAMES},
               "grid": {"sigma_bands_px": [list(b) for b in SIGMA_BANDS_PX], "texels_per_px": list(TEXELS_PER_PX),
                        "offsets": [list(o) for o in OFFSETS], "textures": list(TEXTURES_USED), "realisations": n_off},
               "cells": cells}
        with output_folder(Path(args.out).parent, overwrite=True):  # package data: inventoried, never a user's file
            write_text_atomic(Path(args.out), json.dumps(doc, indent=1, sort_keys=True) + "\n")
        print(args.out)
    return 0


def summary_table(cells) -> str:
    """Per family and sigma band (rows) x texels per pixel (columns): the largest |predicted - measured s| over
    textures, offsets and realisations."""
    fams = sorted({c["family"] for c in cells})
    bands = sorted({tuple(c["sigma_band_px"]) for c in cells})
    ms = sorted({c["texels_per_px"] for c in cells})
    lines = ["family      sigma (px) | " + " ".join(f"m={m:<6g}" for m in ms),
             "(texels across the window: " + ", ".join(f"{m * WINDOW_PX:.0f}" for m in ms) + ")"]
    for f in fams:
        for b in bands:
            row = []
            for m in ms:
                d = [c["max_abs_diff"] for c in cells if c["family"] == f and tuple(c["sigma_band_px"]) == b
                     and c["texels_per_px"] == m]
                row.append(f"{max(d):<8.3f}" if d else "   -    ")
            lines.append(f"{f:<11} {b[0]:>4g}-{b[1]:<5g} | " + " ".join(row))
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
