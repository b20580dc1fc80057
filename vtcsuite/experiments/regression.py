"""Regression tests on cue accuracy: a small fixed configuration against a committed baseline.

The configuration (:data:`REGRESSION_SPEC`): three textures of different spectral slope, 96 px,
25 mm steps, a 16 mm aperture radius (so that the blur exceeds the IQM offsets at this small
size), rendered by the reference renderer and by Mitsuba (2 x 144 spp, debiased IQM). Its metrics
(the paper-method cue metrics, the Savitzky-Golay median ratio, and the log-log slope of IQM
against the thin-lens blur radius) are compared with ``vtcsuite/data/cue_regression.json`` (package data).

Tolerances come from the measured run-to-run spread: the baseline is made from Mitsuba runs with
several seeds; each metric's tolerance is ``4 x`` its standard deviation over those seeds (plus a
floor of 1e-3 for metrics that did not move). The reference renderer has no seed; its metrics must
match to 1e-6 (rounding across machines).

``vtcsuite regression --write-baseline`` regenerates the baseline on purpose; it refuses to replace
an existing file without ``--overwrite``.
"""

from __future__ import annotations

import copy
import json
import tempfile
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import analyze_dataset
from vtcsuite.analysis.ttc_pipeline import METHODS, analyze_sequence
from vtcsuite.render.job import render_dataset
from vtcsuite.render.sequence import render_sequence
from vtcsuite.scenes.sequence import load_sequence_spec
from vtcsuite.fileio import write_text_atomic
from vtcsuite.outputs import output_folder
from vtcsuite.scenes.spec import parse_spec

__all__ = ["BASELINE_PATH", "METRICS", "REGRESSION_SPEC", "compare", "load_baseline", "make_baseline", "run_all",
           "run_config", "run_ttc_config", "write_baseline"]

#: Shipped with the package (package data), so that any installation can run the regression.
BASELINE_PATH = Path(__file__).resolve().parents[1] / "data" / "cue_regression.json"
METRICS = ("vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_correlation",
           "tvtc_sign_agreement", "savgol_vtc_ratio_median", "iqm_log_slope")
BASELINE_SEEDS = (1, 2, 3, 4, 5)
SIGMA_FACTOR = 4.0
TOL_FLOOR = 1e-3
REFERENCE_TOL = 1e-6

REGRESSION_SPEC = {
    "name": "cue-regression",
    "description": "fixed small configuration for cue-accuracy regression tests",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 16.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b050", "noise_b100", "grass"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 225.0, "step_mm": 25.0, "speed_mm_s": 25.0},
    "render": {"renderer": "mitsuba", "spp": 288, "sampler": "multijitter", "seed": 1},
    "iqm": {"Lc": 5, "Lr": 4, "window_fraction": 0.9},
}


def run_config(renderer: str, seed: int = 1, *, workdir=None, spec_overrides=None, eval_range_mm=None) -> dict:
    """Render and analyse the regression configuration; returns ``{texture: {metric: value}}``.

    ``eval_range_mm`` forces the evaluation range (default: derived from the spec, as ``analyze`` does)."""
    d = copy.deepcopy(REGRESSION_SPEC)
    d["render"]["renderer"] = renderer
    d["render"]["seed"] = int(seed)
    for (table, key), v in (spec_overrides or {}).items():
        d[table][key] = v
    spec = parse_spec(d, source="vtcsuite.experiments.regression.REGRESSION_SPEC")
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        render_dataset(spec, Path(tmp) / "ds", progress=False)
        a = analyze_dataset(Path(tmp) / "ds", alt_method="savgol", eval_range_mm=eval_range_mm)
    out = {}
    for t, e in a["textures"].items():
        m = {k: e["metrics"][k] for k in METRICS[:5]}
        m["savgol_vtc_ratio_median"] = e["estimators"]["savgol"]["metrics"]["vtc_ratio_median"]
        ev = a["config"]["eval_range_mm"]
        sel = (e["range_mm"] >= ev[0]) & (e["range_mm"] <= ev[1])
        # d log IQM / d log sigma over the evaluation range: -1 for the paper's model IQM ~ 1/sigma
        m["iqm_log_slope"] = float(np.polyfit(np.log(e["blur_radius_px"][sel]), np.log(e["iqm"][sel]), 1)[0])
        out[t] = m
    return out


#: Time-to-collision regression: the poster-like sequence at 128 x 96 px, 16 frames, with seeded
#: sensor noise (sigma 0.01) so that seeds give a measurable spread.
TTC_OVERRIDES = {("camera", "resolution_px"): [128, 96], ("camera", "fx_px"): 150.0, ("camera", "fy_px"): 150.0,
                 ("motion", "frames"): 16, ("motion", "dt_s"): 0.1, ("render", "noise_std"): 0.01,
                 ("render", "supersample"): 2}
TTC_METRICS = ("median_rel_err",)


def run_ttc_config(seed: int = 1, *, workdir=None) -> dict:
    """Render and analyse the TTC regression sequence; ``{method: {metric: value}}``."""

    spec = load_sequence_spec("ttc_poster").with_overrides({**TTC_OVERRIDES, ("render", "seed"): int(seed)})
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        render_sequence(spec, Path(tmp) / "seq", progress=False)
        r = analyze_sequence(Path(tmp) / "seq")
    return {m: {k: r["metrics"][m][k] for k in TTC_METRICS} for m in METHODS if m != "direct_horn"}


def _spread(runs, names) -> dict:
    """Per key of the runs and per metric: the first seed's value, mean, std and the tolerance."""
    out = {}
    for key in runs[0]:
        out[key] = {}
        for k in names:
            vals = np.array([r[key][k] for r in runs], float)
            out[key][k] = {"value": float(vals[0]), "mean": float(vals.mean()), "std": float(vals.std(ddof=1)),
                           "tol": float(max(SIGMA_FACTOR * vals.std(ddof=1), TOL_FLOOR)), "seeds": list(map(float, vals))}
    return out


def make_baseline(seeds=BASELINE_SEEDS) -> dict:
    ref = run_config("reference")
    mit = _spread([run_config("mitsuba", s) for s in seeds], METRICS)
    ttc = _spread([run_ttc_config(s) for s in seeds], TTC_METRICS)
    return {"about": "made by `vtcsuite regression --write-baseline`; tolerances = "
                     f"{SIGMA_FACTOR:g} x std over Mitsuba seeds {list(seeds)} (floor {TOL_FLOOR:g}); "
                     f"reference tolerance {REFERENCE_TOL:g}",
            "spec": REGRESSION_SPEC, "seed": seeds[0], "reference": ref, "mitsuba": mit,
            "ttc_overrides": {f"{t}.{k}": v for (t, k), v in TTC_OVERRIDES.items()}, "ttc": ttc}


def compare(measured: dict, baseline_part: dict, *, reference: bool, metrics_names=METRICS) -> list:
    """Failures as strings: ``texture.metric: measured vs baseline (tol)``."""
    bad = []
    for tex, metrics in baseline_part.items():
        for k in metrics_names:
            m = measured[tex][k]
            if reference:
                b, tol = metrics[k], REFERENCE_TOL * max(1.0, abs(metrics[k] or 0))
            else:
                b, tol = metrics[k]["value"], metrics[k]["tol"]
            if m is None or b is None:
                if m != b:
                    bad.append(f"{tex}.{k}: {m} vs baseline {b}")
                continue
            if abs(m - b) > tol:
                bad.append(f"{tex}.{k}: {m:.6g} vs baseline {b:.6g} (tolerance {tol:.3g})")
    return bad


def write_baseline(path=BASELINE_PATH, *, overwrite=False) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass --overwrite to regenerate the baseline on purpose")
    b = make_baseline()
    with output_folder(path.parent, overwrite=True):  # the suite replaces only a baseline it wrote
        write_text_atomic(path, json.dumps(b, indent=1, sort_keys=True) + "\n")
    return path


def run_all(path=BASELINE_PATH) -> list:
    """Run every part of the regression against the baseline; the failures as strings."""
    base = load_baseline(path)
    bad = compare(run_config("reference"), base["reference"], reference=True)
    bad += compare(run_config("mitsuba", base["seed"]), base["mitsuba"], reference=False)
    bad += compare(run_ttc_config(base["seed"]), base["ttc"], reference=False, metrics_names=TTC_METRICS)
    return bad


def load_baseline(path=BASELINE_PATH) -> dict:
    return json.loads(Path(path).read_text())
