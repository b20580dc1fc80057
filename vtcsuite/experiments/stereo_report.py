"""The stereo report (``vtcsuite stereo-report``, ``reports/stereo/``) as a registry of sections.

:func:`write_stereo_report` runs the study (:func:`vtcsuite.experiments.stereo_study.measure_stereo`) on
``scenes/stereo_gravel.toml`` (profile ``quick`` or ``full``: :data:`PROFILES`) and writes the report
through :data:`DEFINITION`: one :class:`~vtcsuite.reporting.ReportSection` per section, each a pure
``compute(inputs, ctx, results)`` over the measured :class:`StereoInputs`, a ``format`` that quotes only
numbers of its result or of the spec (:class:`StereoContext`), its ``metrics`` view and, where it has one,
its figures and key results.

The page: "Key results" (one bullet per finding, with the summary figure ``summary.png``), the made-by
intro, the figure sections, the table sections, then one collapsed section per finding.

Adding a section is one set of functions and one entry: write ``compute``/``format`` (and ``figures``,
``key_results`` if it has them), make a :class:`~vtcsuite.reporting.ReportSection` and build the definition
with :func:`stereo_definition` (``extra=(section,)``, shown after the tables unless ``order`` says
otherwise), or add it to :data:`SECTIONS` and :data:`ORDER` here. Its metrics land in ``metrics.json``
under its key, its blocks on the page under its title.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtcsuite.analysis.stereo_model import SEED_EXAMPLE, depth_sigma_mm, ground_depth_mm, p_detection
from vtcsuite.analysis.stereo_statistics import CONFIDENCE, log_interp_within
from vtcsuite.experiments.stereo_figures import (
    correlation_figure,
    curves_figure,
    example_figure,
    histogram_figure,
    range_noise_figure,
    summary_figure,
)
from vtcsuite.experiments.stereo_study import GROSS_ERROR_PX, as_stereo_spec, measure_stereo
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.reporting import (
    ALL,
    Column,
    FigureRef,
    KeyResult,
    ReportDefinition,
    ReportSection,
    Table,
    fmt,
    write_metrics,
    write_report,
)

__all__ = ["DEFINITION", "NEAR_FIELD_MM", "ORDER", "PROFILES", "QUANTA_UNRESOLVED", "RANGE_LAW_TOLERANCE", "SECTIONS",
           "StereoContext", "StereoInputs", "inside_interval", "run_metrics", "stereo_definition", "write_stereo_report"]

#: The report's profiles: overrides of the spec (``quick``: the spec's own spp, fewer realisations).
PROFILES = {"quick": {"render.realisations": 8}, "full": {"render.realisations": 48}}
#: A quantised matcher's modal sample std within this many quanta (``quantum_px``) does not resolve a bound of
#: that size: its sample std takes only a few lattice values there (code flips), see
#: :func:`vtcsuite.analysis.stereo_matching.disparity_quantum_px`.
QUANTA_UNRESOLVED = 3.0
#: The near field (horizontal distance, mm) where the range-noise law is checked; the far field (distance bins
#: that start beyond it) is where the false alarms are counted apart.
NEAR_FIELD_MM = 10000.0
#: The range-noise law "holds" where every measured / predicted ratio in the near field is within this of 1.
RANGE_LAW_TOLERANCE = 0.2
#: The gross-error size (px) the report quotes (one of :data:`~vtcsuite.experiments.stereo_study.GROSS_ERROR_PX`).
GROSS_QUOTED_PX = 1.0
assert GROSS_QUOTED_PX in GROSS_ERROR_PX


@dataclass(frozen=True)
class StereoInputs:
    """What the sections compute from: the study's ``results`` (``results.json``) and, per level, the first
    realisation's maps (``arrays``, for the example figure; empty when recomputing from ``results.json``)."""

    results: dict
    arrays: dict

    @property
    def levels(self) -> list:
        return self.results["levels"]


@dataclass(frozen=True)
class StereoContext:
    """The report's context: the spec measured (overrides applied), the profile and how it was made."""

    spec: object
    profile: str = "quick"
    made_by: str = ""


# -- formatting of numbers ----------------------------------------------------------------------------
def _num(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    v = float(v)
    if v == 0:
        return "0"
    if abs(v) < 10 ** -(digits - 1) or abs(v) >= 10 ** (digits + 2):
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def _rate(r, digits=2) -> str:
    """``0.89 [0.52, 1.00] (8/9)``: a binomial rate with its interval and counts (``digits`` significant
    digits for rates below 0.1)."""
    if r is None or r.get("rate") is None:
        return "n/a"
    if max(r["rate"], r["hi"]) < 0.1:
        return f"{_num(r['rate'], digits)} [{_num(r['lo'], digits)}, {_num(r['hi'], digits)}] ({r['k']}/{r['n']})"
    return f"{r['rate']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}] ({r['k']}/{r['n']})"


def _efa(fa) -> str:
    """Expected false alarms with its interval."""
    if fa is None or fa.get("expected_fa") is None:
        return "n/a"
    lo, hi = fa["expected_fa_interval"]
    return f"{_num(fa['expected_fa'])} [{_num(lo)}, {_num(hi)}]"


def _res(lv) -> str:
    return f"{lv['rows_px']} x {lv['cols_px']}"


def _gross(d) -> float | None:
    return d["ground_error_above_px"].get(f"{GROSS_QUOTED_PX:g}")


def _km(mm) -> str:
    return f"{mm / 1000:g} m"


def inside_interval(value, r) -> bool | None:
    """Is ``value`` inside the interval ``[r["lo"], r["hi"]]`` of a rate (None when either is missing)."""
    if value is None or r is None or r.get("lo") is None:
        return None
    return r["lo"] <= value <= r["hi"]


def _agreement(model_p, rate) -> str:
    a = inside_interval(model_p, rate)
    return "inside the measured interval" if a else ("outside the measured interval" if a is False else "n/a")


def _sigma_z_at(rn, distance_mm):
    """Measured std of range at ``distance_mm``, interpolated (log) between distance bins; None outside them."""
    return log_interp_within(distance_mm, [b["distance_mm"] for b in rn], [b["sigma_z_measured_mm"] for b in rn])


def _and(parts) -> str:
    return "; ".join(parts)


# -- run-level metrics ---------------------------------------------------------------------------------
def run_metrics(results: dict) -> dict:
    """The run's own entries of ``metrics.json`` (the sections add theirs): config, spec, realisations, timing."""
    return to_jsonable({"config": results["config"],
                        "spec": {k: results["spec"][k] for k in ("name", "source", "digest")},
                        "realisations": results["levels"][0]["realisations"] if results["levels"] else 0,
                        "timing": results["timing"]})


# -- section: at a glance (metrics "levels", the summary figure) -----------------------------------------
def _levels_compute(inputs: StereoInputs, ctx, results) -> dict:
    """Per level and matcher: modal and median sigma_d, systematic error, valid fraction, the flat-ground
    false-alarm rate and expected count, the detection rate per obstacle (``metrics.json``'s ``levels``)."""
    lv_out = {}
    for lv in inputs.levels:
        ms = {}
        for m, r in lv["matchers"].items():
            fa = r["false_alarms"]
            ms[m] = {"sigma_d_mode_px": r["disparity"]["sigma_d_mode_px"],
                     "sigma_d_median_px": r["disparity"]["sigma_d_median_px"],
                     "systematic_median_px": r["disparity"]["systematic"]["median_px"],
                     "valid_fraction": r["disparity"]["valid_fraction"],
                     "p_fa": fa["rate"]["rate"], "p_fa_interval": [fa["rate"]["lo"], fa["rate"]["hi"]],
                     "fires": fa["fires"], "trials": fa["trials"],
                     "expected_fa": fa["expected_fa"], "expected_fa_interval": fa["expected_fa_interval"],
                     "detection": {f"{o['height_mm']:.0f}mm@{o['distance_mm']:.0f}mm": {
                         "rate": o["detected"]["rate"], "interval": [o["detected"]["lo"], o["detected"]["hi"]],
                         "k": o["detected"]["k"], "n": o["detected"]["n"],
                         "model_p_d": (o["model"]["sigma_d_measured"] or {}).get("p_d")} for o in r["obstacles"]}}
        lv_out[_res(lv)] = {"level": lv["level"], "n_windows_counted": lv["n_windows_counted"], "matchers": ms}
    return to_jsonable(lv_out)


def _levels_format(result, ctx) -> list:
    rows = []
    for res, lv in result.items():
        for m, x in lv["matchers"].items():
            det = x["detection"]
            rows.append({"res": res, "m": m, "mode": _num(x["sigma_d_mode_px"]), "median": _num(x["sigma_d_median_px"]),
                         "bias": _num(x["systematic_median_px"]), "valid": fmt(x["valid_fraction"], pct=True),
                         "pfa": _rate({"rate": x["p_fa"], "lo": x["p_fa_interval"][0], "hi": x["p_fa_interval"][1],
                                       "k": x["fires"], "n": x["trials"]}, 3),
                         "efa": _efa(x), "det": f"{sum(d['k'] for d in det.values())}/{sum(d['n'] for d in det.values())}"})
    region = _and(f"{lv['n_windows_counted']:.0f} windows at {res}" for res, lv in result.items())
    return [("Per level and matcher, over all flat-ground windows (the figures and tables below break these down "
             f"by distance and obstacle); counted region {region}:"),
            Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                   Column("modal sigma_d (px)", "mode"), Column("median sigma_d (px)", "median"),
                   Column("median systematic error (px)", "bias"), Column("valid", "valid"),
                   Column("P_FA per window [95 %] (k/n)", "pfa"), Column("E[FA] over the counted region [95 %]", "efa"),
                   Column("obstacle detections, all obstacles (k/n)", "det")], rows)]


# -- figure sections ------------------------------------------------------------------------------------
def _view(inputs: StereoInputs, ctx, results) -> dict:
    """The part of the run's results a figure or table section draws (no numbers of its own)."""
    r = inputs.results
    return {"levels": r["levels"], "curves": r.get("curves", {}), "config": r["config"], "arrays": inputs.arrays}


def _curves_format(result, ctx) -> list:
    det = result["config"]["detector"]
    return [FigureRef("model_curves.png", "model P_D and expected false alarms against distance, measured points"),
            (f"Top: P_D per obstacle height against distance, threshold {det['threshold_mm']:.0f} mm; the model with "
             "each matcher's modal sigma_d and with the seed's "
             f"{result['config']['sigma_d_seed_px']:g} px, the measured rates with their {100 * CONFIDENCE:.0f} % "
             "intervals. Bottom: expected false alarms on flat ground per distance bin over the counted region. "
             f"Dotted: the look-ahead {det['lookahead_mm'] / 1000:.4g} m.")]


def _curves_figures(result, ctx, out_dir):
    curves_figure(Path(out_dir) / "model_curves.png", result)


def _noise_figures_format(result, ctx) -> list:
    return [FigureRef("sigma_d_histogram.png", "histogram of the per-pixel sample std of disparity"),
            FigureRef("error_correlation.png", "spatial correlation of the disparity errors"),
            FigureRef("range_noise.png", "range noise on the ground against distance"),
            FigureRef("example_pair.png", "an example pair, its disparity map, truth and error")]


def _noise_figures(result, ctx, out_dir):
    out = Path(out_dir)
    histogram_figure(out / "sigma_d_histogram.png", result)
    correlation_figure(out / "error_correlation.png", result)
    range_noise_figure(out / "range_noise.png", result, ctx.spec)
    if result["arrays"]:
        example_figure(out / "example_pair.png", result, result["arrays"])


# -- section: the seed's example table ------------------------------------------------------------------
def _seed_compute(inputs: StereoInputs, ctx, results) -> dict:
    """Seed says / model gives / measured per resolution, with the range noise at the seed's 20 m (the model's
    ``Z^2 sigma_d / (f B)`` at the seed's and each matcher's modal sigma_d, and the measured std interpolated
    between distance bins); ``by_resolution``: ``metrics.json``'s ``seed_example``."""
    S, spec = SEED_EXAMPLE, ctx.spec
    ex = inputs.results["seed_example"]
    fitted = {(r["quantity"], r["resolution"].replace("x", " x ")): r["model"] for r in ex["seed_assumptions"]["rows"]}
    Z20 = float(ground_depth_mm(S.sigma_range_at_mm, spec.camera_height_mm, spec.pitch_deg))
    levels, by_res = [], {}
    for lv in inputs.levels:
        res, e = _res(lv), ex["levels"][str(lv["level"])]
        f_px = lv["f_px"]
        ms = {}
        for m, em in e["matchers"].items():
            mode = em["sigma_d_mode_px"]
            ms[m] = {"sigma_d_mode_px": mode, "model": em["model"], "measured_p_d": em["measured_p_d"],
                     "measured_false_alarms": em["measured_false_alarms"],
                     "sigma_z_20m_model_mm": float(depth_sigma_mm(Z20, mode, f_px, spec.baseline_mm)) if mode else None,
                     "sigma_z_20m_measured_mm": _sigma_z_at(lv["matchers"][m]["range_noise"], S.sigma_range_at_mm)}
        levels.append({"resolution": res, "n_windows": lv["n_windows_counted"], "seed": e["seed"],
                       "model_seed_sigma": e["model_seed_sigma"],
                       "fit": {"sigma_z_20m": fitted.get(("sigma_Z at 20 m", res)),
                               "p_d": fitted.get(("P_D (30 cm at 8.4 m)", res)),
                               "expected_fa": fitted.get(("expected false alarms", res))},
                       "sigma_z_20m_seed_sigma_mm": float(depth_sigma_mm(Z20, S.sigma_d_modal_max_px, f_px,
                                                                         spec.baseline_mm)),
                       "matchers": ms})
        by_res[res] = {"seed": e["seed"], "model_seed_sigma": e["model_seed_sigma"],
                       "matchers": {m: {"sigma_d_mode_px": v["sigma_d_mode_px"], "model": v["model"],
                                        "measured_p_d": v["measured_p_d"],
                                        "measured_false_alarms": None if v["measured_false_alarms"] is None else {
                                            k: v["measured_false_alarms"][k] for k in
                                            ("rate", "expected_fa", "expected_fa_interval", "n_windows")}}
                                    for m, v in e["matchers"].items()}}
    a = ex["seed_assumptions"]
    return to_jsonable({"levels": levels, "by_resolution": by_res, "lookahead_mm": ex["lookahead_mm"],
                        "stopping_distance_mm": ex["stopping_distance_mm"], "reaction_time_s": a["reaction_time_s"],
                        "deceleration_mm_s2": a["deceleration_mm_s2"],
                        "lookahead_band": inputs.results["config"]["detector"]["lookahead_band"],
                        "matchers": inputs.results["config"]["matchers"]})


def _seed_format(result, ctx) -> list:
    S = SEED_EXAMPLE
    matchers, sd = result["matchers"], S.sigma_d_modal_max_px
    ahead = result["lookahead_mm"]
    at = f"{ahead / 1000:.3g} m" + ("" if abs(ahead - S.lookahead_mm) < 0.5 else f" (seed: {S.lookahead_mm / 1000:.3g} m)")
    lo, hi = S.sigma_range_mm
    rows = []
    for lv in result["levels"]:
        base = {"resolution": lv["resolution"]}
        seed, mss = lv["seed"] or {}, lv["model_seed_sigma"] or {}
        r_sd = {**base, "quantity": "modal sigma_d (px)", "seed": f"< {sd:g}", "fit": "-", "rig_seed": f"{sd:g} (assumed)"}
        r_sz = {**base, "quantity": f"sigma_Z at {_km(S.sigma_range_at_mm)} (mm)", "seed": f"{lo:.0f}-{hi:.0f}",
                "fit": _num(lv["fit"]["sigma_z_20m"]), "rig_seed": _num(lv["sigma_z_20m_seed_sigma_mm"])}
        r_pd = {**base, "quantity": f"P_D, {S.obstacle_height_mm / 10:g} cm at {at}", "seed": _num(seed.get("p_d")),
                "fit": _num(lv["fit"]["p_d"]), "rig_seed": _num(mss.get("p_d"))}
        r_fa = {**base, "quantity": f"E[FA] over {lv['n_windows']:.0f} windows at {at}",
                "seed": _num(seed.get("expected_fa")), "fit": _num(lv["fit"]["expected_fa"]),
                "rig_seed": _num(mss.get("expected_fa"))}
        for m in matchers:
            em = lv["matchers"][m]
            mod = em["model"] or {}
            r_sd[f"model {m}"], r_sd[f"meas {m}"] = "-", _num(em["sigma_d_mode_px"])
            r_sz[f"model {m}"] = _num(em["sigma_z_20m_model_mm"])
            r_sz[f"meas {m}"] = _num(em["sigma_z_20m_measured_mm"])
            r_pd[f"model {m}"], r_pd[f"meas {m}"] = _num(mod.get("p_d")), _rate(em["measured_p_d"])
            r_fa[f"model {m}"], r_fa[f"meas {m}"] = _num(mod.get("expected_fa")), _efa(em["measured_false_alarms"])
        rows += [r_sd, r_sz, r_pd, r_fa]
    rows.append({"quantity": f"look-ahead at {S.speed_km_h:g} km/h (mm)", "resolution": "-",
                 "seed": f"{S.lookahead_mm:.0f}",
                 "fit": f"{result['stopping_distance_mm']:.0f} (reaction {result['reaction_time_s']:.2f} s, "
                        f"{result['deceleration_mm_s2'] / 1000:.2f} m/s^2)", "rig_seed": "-",
                 **{f"model {m}": "-" for m in matchers}, **{f"meas {m}": "-" for m in matchers}})
    cols = [Column("quantity", align="left"), Column("resolution", align="left"), Column("seed says", "seed"),
            Column("model, seed's fitted assumptions", "fit"), Column(f"model, this rig, {sd:g} px", "rig_seed")]
    cols += [Column(f"model, this rig, {m}'s sigma_d", f"model {m}") for m in matchers]
    cols += [Column(f"measured, {m} [{100 * CONFIDENCE:.0f} %]", f"meas {m}") for m in matchers]
    return [("Seed says / model gives / measured. 'Model, seed's fitted assumptions': the assumptions of "
             "`seed_example_assumptions()` that reproduce the seed's numbers (its own rig and a fitted effective "
             "sigma_d, docs/stereo.md). 'Model, this rig': the same model with this scene's rig, at the measured "
             f"modal sigma_d of each matcher or at the seed's {sd:g} px. Measured: the spec's obstacle nearest the "
             f"seed's example, and flat-ground windows within {100 * result['lookahead_band']:.3g} % of the detector's "
             f"look-ahead, {ahead / 1000:.4g} m."),
            Table(cols, rows)]


# -- table sections over the run's results ----------------------------------------------------------------
def _detection_format(result, ctx) -> list:
    sd = SEED_EXAMPLE.sigma_d_modal_max_px
    rows = []
    for lv in result["levels"]:
        for m, r in lv["matchers"].items():
            for ob in r["obstacles"]:
                mo = ob["model"]
                rows.append({"res": _res(lv), "m": m, "h": f"{ob['height_mm']:.0f}", "D": f"{ob['distance_mm'] / 1000:.1f}",
                             "px": ob["visible_pixels"], "meas": _rate(ob["detected"]),
                             "zone": _rate(ob["detected_in_zone"]), "chance": _num(ob["chance_from_false_alarms"], 2),
                             "mod": _num((mo["sigma_d_measured"] or {}).get("p_d")),
                             "hw": _num(ob["window_true_height_max_mm"]),
                             "modw": _num((mo.get("sigma_d_measured_window_height") or {}).get("p_d")),
                             "mods": _num((mo["sigma_d_seed"] or {}).get("p_d"))})
    return [("Per obstacle (a detection: a window holding one of the obstacle's pixels fires in that realisation; "
             "'in its zone': any window within the zone margin of its pixels; 'by chance': 1 - (1 - p)^n, the "
             "probability that one of its n windows fires at the flat-ground false-alarm rate p of its distance):"),
            Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                   Column("height (mm)", "h"), Column("distance (m)", "D"), Column("obstacle pixels", "px"),
                   Column(f"measured P_D [{100 * CONFIDENCE:.0f} %] (k/n)", "meas"), Column("in its zone", "zone"),
                   Column("by chance", "chance"), Column("model P_D, modal sigma_d", "mod"),
                   Column("highest true window height (mm)", "hw"), Column("model P_D at that height", "modw"),
                   Column(f"model P_D, {sd:g} px", "mods")], rows)]


def _false_alarm_format(result, ctx) -> list:
    sd = SEED_EXAMPLE.sigma_d_modal_max_px
    rows = []
    for lv in result["levels"]:
        for m, r in lv["matchers"].items():
            fa = r["false_alarms"]
            for b in fa["by_distance"] + [dict(fa, distance_lo_mm=None)]:
                whole = b.get("distance_lo_mm") is None
                mo = b["model"] if not whole else None
                rows.append({"res": _res(lv), "m": m,
                             "D": "all" if whole else f"{b['distance_lo_mm'] / 1000:.1f}-{b['distance_hi_mm'] / 1000:.1f}",
                             "win": b["windows"] if not whole else fa["windows_per_realisation"],
                             "rate": _rate(b["rate"]), "efa": _efa(b),
                             "real": "n/a" if b["over_realisations"]["lo"] is None else
                             f"{_num(b['over_realisations']['mean'])} [{_num(b['over_realisations']['lo'])}, "
                             f"{_num(b['over_realisations']['hi'])}]",
                             "mod": "-" if whole else _num((mo["sigma_d_measured"] or {}).get("p_fa")),
                             "modl": "-" if whole else _num((mo["sigma_d_local"] or {}).get("p_fa")),
                             "modp": _num(b["model_per_pixel"]["p_fa"]),
                             "mods": "-" if whole else _num((mo["sigma_d_seed"] or {}).get("p_fa"))})
    c = f"{100 * CONFIDENCE:.0f} %"
    return [("Flat ground, per distance bin (windows of ground pixels only, outside every obstacle zone, with a "
             "range at every pixel):"),
            Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                   Column("distance (m)", "D"), Column("ground windows", "win"),
                   Column(f"measured P_FA per window [{c}] (k/n)", "rate"),
                   Column(f"E[FA] over the counted region [{c}]", "efa"),
                   Column(f"P_FA, mean over realisations [{c} t]", "real"),
                   Column("model P_FA, modal sigma_d", "mod"), Column("model P_FA, local median sigma_d", "modl"),
                   Column("model P_FA, each pixel's sigma_d and bias", "modp"),
                   Column(f"model P_FA, {sd:g} px", "mods")], rows)]


def _disparity_format(result, ctx) -> list:
    rows = []
    lag = None
    for lv in result["levels"]:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            c = d["correlation"]
            lag = c["lags_px"][1] if len(c["lags_px"]) > 1 else lag
            rows.append({"res": _res(lv), "m": m, "mode": _num(d["sigma_d_mode_px"]),
                         "q": "-" if not d.get("quantum_px") else f"{_num(d['quantum_px'])} "
                              f"({_num(d['mode_in_quanta'], 2)} q)",
                         "median": _num(d["sigma_d_median_px"]), "valid": fmt(d["valid_fraction"], pct=True),
                         "bias": _num(d["systematic"]["median_px"]), "brms": _num(d["systematic"]["rms_px"]),
                         "bad1": fmt(_gross(d), pct=True, pct_digits=1),
                         "rx": _num(c["x"][1] if len(c["x"]) > 1 else None, 2),
                         "ry": _num(c["y"][1] if len(c["y"]) > 1 else None, 2), "px": d["n_pixels"]})
    at = "n/a" if lag is None else f"{lag:g} px"
    return [Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                   Column("pixels", "px"), Column("modal sigma_d (px)", "mode"),
                   Column("disparity quantum (px; the mode in quanta)", "q"), Column("median sigma_d (px)", "median"),
                   Column("valid", "valid"), Column("median systematic error (px)", "bias"),
                   Column("rms systematic error (px)", "brms"), Column(f"ground errors > {GROSS_QUOTED_PX:g} px", "bad1"),
                   Column(f"error correlation at {at}, x", "rx"), Column(f"at {at}, y", "ry")], rows)]


def _levels_only(inputs: StereoInputs, ctx, results) -> dict:
    return {"levels": inputs.levels}


# -- finding: the seed's own arithmetic -------------------------------------------------------------------
def _arith_compute(inputs: StereoInputs, ctx, results) -> dict | None:
    """What the seed's example needs: the fitted effective sigma_d against the seed's modal bound, and what
    the model gives with the bound (P_D; the ground's height noise on the fitted rig and on this one)."""
    S = SEED_EXAMPLE
    ex = inputs.results["seed_example"]
    sa = ex["seed_assumptions"]
    rows = {(r["quantity"], r["resolution"]): r for r in sa["rows"]}
    pd05 = [rows.get(("P_D if sigma_d were the seed's 0.05 px", f"{r}x{c}")) for r, c in S.resolutions_px]
    if not all(pd05):
        return None
    per_level = []
    for lv in inputs.levels:
        mss = ex["levels"][str(lv["level"])]["model_seed_sigma"]
        v = ex["seed_rig_at_seed_sigma"].get(_res(lv))
        if v is not None and mss:
            per_level.append({"resolution": _res(lv), "sigma_h_seed_rig_mm": v["sigma_h_mm"],
                              "sigma_h_this_rig_mm": mss["sigma_h_mm"]})
    return to_jsonable({
        "resolutions": [f"{r} x {c}" for r, c in S.resolutions_px], "seed_p_d": list(S.p_d),
        "seed_expected_fa": list(S.expected_fa), "seed_sigma_d_px": S.sigma_d_modal_max_px,
        "sigma_d_px": sa["sigma_d_px"], "sigma_d_ratio": sa["sigma_d_px"] / S.sigma_d_modal_max_px,
        "camera_height_mm": sa["camera_height_mm"], "pitch_deg": sa["pitch_deg"], "window_px": sa["window_px"],
        "threshold_mm": sa["threshold_mm"], "n_windows": sa["n_windows"],
        "p_d_at_seed_sigma": [r["model"] for r in pd05], "agrees_at_seed_sigma": [bool(r["agrees"]) for r in pd05],
        "seed_lookahead_mm": S.lookahead_mm, "lookahead_mm": ex["lookahead_mm"], "per_level": per_level,
        "rig_camera_height_mm": ctx.spec.camera_height_mm, "rig_pitch_deg": ctx.spec.pitch_deg})


def _slash(values, f=lambda v: f"{v:g}") -> str:
    return " / ".join(f(v) for v in values)


def _arith_format(r, ctx) -> list:
    if r is None:
        return ["The seed's fitted assumptions lack a row for one of its resolutions."]
    text = (f"The model reproduces P_D {_slash(r['seed_p_d'])} and E[FA] {_slash(r['seed_expected_fa'])} "
            f"({_slash(r['resolutions'], str)}) only with an effective sigma_d of {r['sigma_d_px']:.3f} px "
            f"per pixel ({r['sigma_d_ratio']:.1f} times the seed's modal {r['seed_sigma_d_px']:g} px; fitted with "
            f"H = {r['camera_height_mm']:.0f} mm, pitch {r['pitch_deg']:.2f} deg, {r['window_px']} px windows, "
            f"threshold {r['threshold_mm']:.0f} mm, {_slash(r['n_windows'], lambda v: f'{v:.0f}')} windows); "
            f"with {r['seed_sigma_d_px']:g} px the same model gives P_D {_slash(r['p_d_at_seed_sigma'], _num)} "
            "(docs/stereo.md). ")
    text += "At " + "; at ".join(
        f"{x['resolution']} the ground's height noise with {r['seed_sigma_d_px']:g} px is {x['sigma_h_seed_rig_mm']:.1f} "
        f"mm on the seed's fitted rig at {r['seed_lookahead_mm'] / 1000:.3g} m and {_num(x['sigma_h_this_rig_mm'])} mm "
        f"on this one at the detector's look-ahead {r['lookahead_mm'] / 1000:.3g} m (cameras "
        f"{r['rig_camera_height_mm']:g} mm up, pitched {r['rig_pitch_deg']:g} deg)" for x in r["per_level"]) + "."
    return [text]


def _arith_key(r, ctx) -> list:
    if r is None:
        return []
    verdict = "consistent" if all(r["agrees_at_seed_sigma"]) else "the seed's numbers disagree"
    return [KeyResult(f"The seed's P_D {_slash(r['seed_p_d'])} and E[FA] {_slash(r['seed_expected_fa'])} "
                      f"({_slash(r['resolutions'], str)}) need an effective sigma_d of {r['sigma_d_px']:.3f} px, "
                      f"{r['sigma_d_ratio']:.1f} x its own modal {r['seed_sigma_d_px']:g} px (which gives P_D "
                      f"{_slash(r['p_d_at_seed_sigma'], _num)})", verdict)]


# -- finding: disparity noise against the seed's bound ------------------------------------------------------
def _noise_compute(inputs: StereoInputs, ctx, results) -> dict:
    """Every modal sigma_d against the seed's bound: which modes resolve it (continuous matchers, or quantised
    ones above :data:`QUANTA_UNRESOLVED` quanta), their ratio to it, and the sample-std statistics of ``n``
    realisations (scatter ``1 / sqrt(2 (n - 1))``, Gaussian mode at ``sqrt((n - 2)/(n - 1))`` sigma)."""
    bound = SEED_EXAMPLE.sigma_d_modal_max_px
    n = inputs.levels[0]["realisations"]
    modes = []
    for lv in inputs.levels:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            mode, q = d["sigma_d_mode_px"], d.get("quantum_px")
            st = d.get("std_steps_px") or {}
            modes.append({"matcher": m, "resolution": _res(lv), "mode_px": mode, "quantum_px": q,
                          "mode_in_quanta": d.get("mode_in_quanta"),
                          "resolved": None if mode is None else not (q and mode <= QUANTA_UNRESOLVED * q),
                          "ratio": None if mode is None else mode / bound,
                          "below": None if mode is None else bool(mode < bound),
                          "one_flip_px": st.get("one_flip_px"), "two_codes_px": st.get("two_codes_px")})
    return {"realisations": n, "bound_px": bound, "quanta_unresolved": QUANTA_UNRESOLVED, "modes": modes,
            "sample_std_scatter": 1 / math.sqrt(2 * (n - 1)), "gaussian_mode_factor": math.sqrt((n - 2) / (n - 1))}


def _noise_format(r, ctx) -> list:
    n, bound = r["realisations"], r["bound_px"]
    modes = r["modes"]
    resolved = [x for x in modes if x["resolved"]]
    unresolved = [x for x in modes if x["resolved"] is False]
    listed = _and(f"{x['matcher']} at {x['resolution']}: {_num(x['mode_px'])} px" for x in modes)
    text = (f"Modal per-pixel sample std of disparity over {n} realisations: {listed}. "
            f"The seed reports a mode below {bound:g} px at both resolutions. ")
    if resolved:
        below = [x for x in resolved if x["below"]]
        text += ("Compared with the modes that resolve it ("
                 + _and(f"{x['matcher']} at {x['resolution']} {_num(x['mode_px'])} px = {x['ratio']:.2g} x {bound:g}"
                        + ("" if not x["quantum_px"] else f", {x['mode_in_quanta']:.1f} quanta") for x in resolved)
                 + f"), {len(below)} of {len(resolved)} are below it"
                 + ("." if below else ": the claim is not reproduced by the continuous (sub-pixel fitted) matcher "
                    "on this scene."))
    else:
        text += "No matcher's mode resolves it (each is within a few quanta of its disparity quantum)."
    by_m: dict = {}
    for x in unresolved:
        by_m.setdefault(x["matcher"], []).append(x)
    for m, items in by_m.items():
        q = items[0]["quantum_px"]
        n_b = sum(1 for x in items if x["below"])
        text += (f" {m}'s disparity is quantised: every estimate is a multiple of {_num(q)} px (measured on its "
                 f"maps; 1/{1 / q:.0f} px), so its per-pixel sample std over {n} realisations takes only the "
                 f"values q sqrt(j / (n (n - 1))), j an integer: one realisation one code off gives "
                 f"{_num(items[0]['one_flip_px'])} px, a pixel flipping between two adjacent codes "
                 f"{_num(items[0]['two_codes_px'])} px. Its modes ("
                 + ", ".join(f"{_num(x['mode_px'])} px at {x['resolution']} = {x['mode_in_quanta']:.2f} quanta"
                             for x in items)
                 + f") lie within {r['quanta_unresolved']:g} quanta, as does the seed's {bound:g} px "
                 f"({bound / q:.2f} quanta): they count code flips rather than measure a continuous noise, and "
                 f"the {n_b} of {len(items)} below {bound:g} px neither confirm nor refute the seed.")
    text += (f" With {n} realisations one pixel's sample std scatters by about "
             f"{100 * r['sample_std_scatter']:.0f} % and the mode of Gaussian pixels' sample stds lies at "
             f"sqrt((n - 2)/(n - 1)) = {r['gaussian_mode_factor']:.2f} of their sigma "
             "(disparity_statistics, Notes). The median is above the mode everywhere: the noise varies across the "
             "image (it grows with distance, see the range-noise figure), so one sigma_d is a coarse summary.")
    return [text]


def _noise_key(r, ctx) -> list:
    bound = r["bound_px"]
    resolved = [x for x in r["modes"] if x["resolved"]]
    unresolved = [x for x in r["modes"] if x["resolved"] is False]
    below = [x for x in resolved if x["below"]]
    if not resolved:
        verdict = "unresolved"
    else:
        verdict = "reproduced" if len(below) == len(resolved) else ("not reproduced" if not below else "partly")
    text = (f"Modal sigma_d against the seed's < {bound:g} px: "
            + _and(f"{x['matcher']} {_num(x['mode_px'])} px at {x['resolution']}" for x in resolved))
    if unresolved:
        text += ("; " + ", ".join(sorted({x["matcher"] for x in unresolved})) + " "
                 + ", ".join(f"{_num(x['mode_px'])} px" for x in unresolved)
                 + f", within {r['quanta_unresolved']:g} quanta of its disparity code (unresolved)")
    return [KeyResult(text, verdict)]


# -- finding: systematic and gross errors, correlation ------------------------------------------------------
def _errors_compute(inputs: StereoInputs, ctx, results) -> dict:
    out = []
    for lv in inputs.levels:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            c = d["correlation"]
            out.append({"matcher": m, "resolution": _res(lv), "median_px": d["systematic"]["median_px"],
                        "rms_px": d["systematic"]["rms_px"], "gross_fraction": _gross(d),
                        "lag_px": c["lags_px"][1] if len(c["x"]) > 1 else None,
                        "corr_x": c["x"][1] if len(c["x"]) > 1 else None,
                        "corr_y": c["y"][1] if len(c["y"]) > 1 else None})
    return {"gross_px": GROSS_QUOTED_PX, "rows": out}


def _errors_format(r, ctx) -> list:
    g = r["gross_px"]
    parts = [f"{x['matcher']} at {x['resolution']}: median {_num(x['median_px'])} px (rms {_num(x['rms_px'])} px), "
             f"{fmt(x['gross_fraction'], pct=True, pct_digits=1)} of ground estimates off by more than {g:g} px"
             for x in r["rows"]]
    corr = [f"{x['matcher']} at {x['resolution']}: {_num(x['corr_x'], 2)} (x), {_num(x['corr_y'], 2)} (y)"
            for x in r["rows"] if x["corr_x"] is not None]
    lags = {x["lag_px"] for x in r["rows"] if x["lag_px"] is not None}
    lag = f"{lags.pop():g} px" if len(lags) == 1 else "one step"
    return ["Systematic error (each pixel's mean minus the truth): " + _and(parts)
            + f". Correlation of the random disparity errors at a lag of {lag}: " + _and(corr)
            + ". The errors are spatially correlated, as the seed found: the pooled binomial "
            "intervals on false alarms (windows as independent trials) are too narrow, and the interval over "
            "realisations beside them in the false-alarm table is the robust one."]


# -- finding: range noise ---------------------------------------------------------------------------------
def _range_compute(inputs: StereoInputs, ctx, results) -> dict:
    """The range-noise law on the ground in the near field (measured / predicted with each bin's median
    sigma_d) and the range noise at the seed's 20 m: the model with the seed's sigma_d, the measured std."""
    S, spec = SEED_EXAMPLE, ctx.spec
    Z20 = float(ground_depth_mm(S.sigma_range_at_mm, spec.camera_height_mm, spec.pitch_deg))
    sa_rows = {(r["quantity"], r["resolution"]): r for r in inputs.results["seed_example"]["seed_assumptions"]["rows"]}
    law, at20 = [], []
    for lv in inputs.levels:
        meas = []
        for m, r in lv["matchers"].items():
            rn = r["range_noise"]
            near = [b for b in rn if b["distance_mm"] <= NEAR_FIELD_MM]
            if near:
                q = np.array([b["sigma_z_measured_mm"] / b["sigma_z_model_local_mm"] for b in near])
                law.append({"matcher": m, "resolution": _res(lv), "ratio_min": float(q.min()), "ratio_max": float(q.max())})
            v = _sigma_z_at(rn, S.sigma_range_at_mm)
            far = min(rn, key=lambda b: abs(b["distance_mm"] - S.sigma_range_at_mm)) if rn else None
            meas.append({"matcher": m, "measured_mm": v,
                         "sigma_d_median_px": None if (v is None or far is None) else far["sigma_d_median_px"]})
        at20.append({"resolution": _res(lv), "model_seed_sigma_mm": float(depth_sigma_mm(
            Z20, S.sigma_d_modal_max_px, lv["f_px"], spec.baseline_mm)), "measured": meas})
    seed_rig = [{"resolution": f"{r} x {c}", "sigma_z_mm": sa_rows[("sigma_Z at 20 m", f"{r}x{c}")]["model"],
                 "agrees": bool(sa_rows[("sigma_Z at 20 m", f"{r}x{c}")]["agrees"])}
                for r, c in S.resolutions_px if ("sigma_Z at 20 m", f"{r}x{c}") in sa_rows]
    ratios = [x for d in law for x in (d["ratio_min"], d["ratio_max"])]
    return {"near_field_mm": NEAR_FIELD_MM, "at_mm": S.sigma_range_at_mm, "seed_range_mm": list(S.sigma_range_mm),
            "seed_sigma_d_px": S.sigma_d_modal_max_px, "law": law, "at": at20, "seed_rig": seed_rig,
            "ratio_range": [min(ratios), max(ratios)] if ratios else None, "tolerance": RANGE_LAW_TOLERANCE}


def _range_format(r, ctx) -> list:
    lo, hi = r["seed_range_mm"]
    at = _km(r["at_mm"])
    law = [f"{x['matcher']} at {x['resolution']} {x['ratio_min']:.2f}-{x['ratio_max']:.2f}" for x in r["law"]]
    at20 = []
    for a in r["at"]:
        meas = [f"{x['matcher']}: no valid range bin reaches {at}" if x["measured_mm"] is None else
                f"{x['matcher']}: {x['measured_mm']:.0f} mm (median sigma_d {x['sigma_d_median_px']:.2f} px there)"
                for x in a["measured"]]
        at20.append(f"at {a['resolution']} {r['seed_sigma_d_px']:g} px gives {a['model_seed_sigma_mm']:.0f} mm, measured "
                    + ", ".join(meas))
    fits = [x["resolution"] for x in r["seed_rig"] if x["agrees"]]
    seed_own = " and ".join(f"{x['sigma_z_mm']:.0f} mm at {x['resolution']}" for x in r["seed_rig"])
    fit_text = (f"fits {' and '.join(fits)}" + (" only" if len(fits) < len(r["seed_rig"]) else "")) if fits else \
        "fits neither"
    return ["sigma_Z = Z^2 sigma_d / (f B) holds where it is fed the local disparity noise: "
            f"measured over predicted (each distance bin's median sigma_d) on the ground within {_km(r['near_field_mm'])}: "
            + _and(law) + f". At {at} (seed: {lo:.0f}-{hi:.0f} mm): " + _and(at20)
            + f". The seed's own numbers give {seed_own}, so {lo / 10:g}-{hi / 10:g} cm {fit_text} (docs/stereo.md); "
            f"here {at} lies in the top rows of the image, where the road is seen at a grazing angle and the "
            "pyramid has averaged its texture away, and the matchers' noise there is many times their mode."]


def _range_key(r, ctx) -> list:
    if r["ratio_range"] is None:
        return []
    a, b = r["ratio_range"]
    tol = r["tolerance"]
    verdict = "holds" if (1 - tol <= a and b <= 1 + tol) else "fails"
    lo, hi = r["seed_range_mm"]
    meas = [f"{x['matcher']} {x['measured_mm']:.0f} mm at {a_['resolution']}" for a_ in r["at"] for x in a_["measured"]
            if x["measured_mm"] is not None]
    return [KeyResult(f"Range noise Z^2 sigma_d / (f B) with the local sigma_d: measured / predicted {a:.2f}-{b:.2f} "
                      f"on the ground within {_km(r['near_field_mm'])} (holds: within {100 * tol:.0f} % of 1); "
                      f"at {_km(r['at_mm'])} measured " + (", ".join(meas) or "n/a")
                      + f" against the seed's {lo:.0f}-{hi:.0f} mm", verdict)]


# -- finding: the seed's example, model against measurement ---------------------------------------------------
def _checks_compute(inputs: StereoInputs, ctx, results) -> dict:
    """Per level and matcher at the seed's example: the measured P_D of the nearest obstacle and the flat-ground
    false alarms of the look-ahead band, against the model (modal, band-median and per-pixel sigma_d), with
    which of the models fall inside the measured intervals."""
    res = inputs.results
    ex, det = res["seed_example"], res["config"]["detector"]
    out = []
    for lv in inputs.levels:
        e = ex["levels"][str(lv["level"])]
        for m, em in e["matchers"].items():
            mod, r = em["model"] or {}, lv["matchers"][m]
            pd, fa = em["measured_p_d"], em["measured_false_alarms"]
            if pd is None:
                continue
            ob = r["obstacles"][ex["obstacle_index"]]
            row = {"resolution": _res(lv), "matcher": m, "height_mm": ob["height_mm"], "distance_mm": ob["distance_mm"],
                   "sigma_d_mode_px": em["sigma_d_mode_px"], "sigma_h_obstacle_mm": mod.get("sigma_h_obstacle_mm"),
                   "measured_p_d": pd, "model_p_d": mod.get("p_d"), "p_d_inside": inside_interval(mod.get("p_d"), pd),
                   "window_true_height_max_mm": ob["window_true_height_max_mm"],
                   "model_p_d_window_height": (ob["model"].get("sigma_d_measured_window_height") or {}).get("p_d"),
                   "visible_pixels": ob["visible_pixels"], "false_alarms": None}
            if fa is not None:
                fm, pp = fa["model"], fa["model_per_pixel"]
                row["false_alarms"] = {
                    "rate": fa["rate"], "n_windows": fa["n_windows"], "expected_fa": fa["expected_fa"],
                    "expected_fa_interval": fa["expected_fa_interval"],
                    "model_modal": (fm["sigma_d_measured"] or {}).get("expected_fa"),
                    "model_local": (fm["sigma_d_local"] or {}).get("expected_fa"),
                    "sigma_d_median_px": fa["sigma_d_median_px"], "model_per_pixel": pp["expected_fa"],
                    "modal_inside": inside_interval((fm["sigma_d_measured"] or {}).get("p_fa"), fa["rate"]),
                    "per_pixel_inside": inside_interval(pp["p_fa"], fa["rate"]),
                    "gross_fraction": _gross(r["disparity"])}
            out.append(row)
    noise = results.get("disparity_noise") or {}
    return {"threshold_mm": det["threshold_mm"], "lookahead_band": det["lookahead_band"],
            "lookahead_mm": det["lookahead_mm"], "realisations": inputs.levels[0]["realisations"],
            "gross_px": GROSS_QUOTED_PX, "rows": out, "modes": noise.get("modes", []),
            "bound_px": SEED_EXAMPLE.sigma_d_modal_max_px, "quanta_unresolved": QUANTA_UNRESOLVED}


def _checks_figures(r, ctx, out_dir):
    summary_figure(Path(out_dir) / "summary.png", r)


def _checks_format(r, ctx) -> list:
    n_real = r["realisations"]
    out = []
    for x in r["rows"]:
        s = (f"**Seed example at {x['resolution']}, {x['matcher']}** ({x['height_mm'] / 10:g} cm at "
             f"{x['distance_mm'] / 1000:g} m, threshold {r['threshold_mm']:.0f} mm, modal sigma_d "
             f"{_num(x['sigma_d_mode_px'])} px, model sigma_h {_num(x['sigma_h_obstacle_mm'])} mm): measured P_D "
             f"{_rate(x['measured_p_d'])}, the model's {_num(x['model_p_d'])} is "
             f"{_agreement(x['model_p_d'], x['measured_p_d'])}")
        if x["p_d_inside"] is False:
            s += (f" (the highest true window height on the obstacle is {_num(x['window_true_height_max_mm'])} mm, "
                  f"where the model gives {_num(x['model_p_d_window_height'])}; "
                  f"matching over support windows mixes its {x['visible_pixels']} pixels with the ground)")
        fa = x["false_alarms"]
        if fa is not None:
            s += (f". Flat ground within {100 * r['lookahead_band']:.3g} % of {r['lookahead_mm'] / 1000:.3g} m: P_FA "
                  f"{_rate(fa['rate'])} per window, E[FA] over the {fa['n_windows']:.0f}-window region {_efa(fa)}; the "
                  f"model gives {_num(fa['model_modal'])} with the modal sigma_d, {_num(fa['model_local'])} with the "
                  f"band's median sigma_d ({_num(fa['sigma_d_median_px'])} px) and {_num(fa['model_per_pixel'])} with "
                  "each pixel's measured sigma_d and systematic error")
            modal, per_pixel = fa["modal_inside"], fa["per_pixel_inside"]
            if modal and per_pixel is False:
                s += (": the modal-sigma_d model agrees; the per-pixel Gaussian model over-predicts, likely because "
                      f"a few gross errors among {n_real} realisations inflate a pixel's std and bias (the errors are "
                      "not Gaussian per pixel)")
            elif modal:
                s += ": the model agrees"
            if modal is False:
                if per_pixel:
                    s += (": the modal-sigma_d model disagrees, and the per-pixel Gaussian model agrees, so the "
                          "cause is the one-sigma_d assumption (noise and bias vary from pixel to pixel), not the "
                          "Gaussian tail")
                else:
                    s += (": the model disagrees even with each pixel's own sigma_d and bias, so the false alarms "
                          "come from errors outside a Gaussian of the pixel's scatter: gross mismatches ("
                          f"{fmt(fa['gross_fraction'], pct=True, pct_digits=1)} of ground estimates off by more than "
                          f"{r['gross_px']:g} px) that a per-pixel std over {n_real} realisations does not capture")
        out.append(s + ".")
    return [b for s in out for b in (s, "")][:-1]


def _checks_key(r, ctx) -> list:
    rows = r["rows"]
    if not rows:
        return []
    x0 = rows[0]
    pd_in = sum(1 for x in rows if x["p_d_inside"])
    counts = {f"{x['measured_p_d']['k']}/{x['measured_p_d']['n']}" for x in rows}
    measured = (f"{counts.pop()} for every matcher and level" if len(counts) == 1 else
                _and(f"{x['matcher']} at {x['resolution']} {x['measured_p_d']['k']}/{x['measured_p_d']['n']}"
                     for x in rows))
    keys = [KeyResult(f"P_D of the {x0['height_mm'] / 10:g} cm box at {x0['distance_mm'] / 1000:g} m: measured {measured}; "
                      f"the model is inside the {100 * CONFIDENCE:.0f} % interval in {pd_in} of {len(rows)}",
                      "model agrees" if pd_in == len(rows) else f"model outside in {len(rows) - pd_in} of {len(rows)}")]
    fas = [x for x in rows if x["false_alarms"] is not None]
    if fas:
        modal_bad = sorted({x["matcher"] for x in fas if x["false_alarms"]["modal_inside"] is False})
        pp_in = sum(1 for x in fas if x["false_alarms"]["per_pixel_inside"])
        verdict = ("modal-sigma_d model holds" if not modal_bad else
                   f"modal-sigma_d model fails for {', '.join(modal_bad)}")
        by_m: dict = {}
        for x in fas:
            by_m.setdefault(x["matcher"], []).append(x)
        parts = [f"{m} " + " and ".join(f"{_efa(x['false_alarms'])} at {x['resolution']}" for x in xs)
                 + " (modal model " + " and ".join(_num(x["false_alarms"]["model_modal"]) for x in xs) + ")"
                 for m, xs in by_m.items()]
        keys.append(KeyResult(f"E[FA] near the look-ahead {r['lookahead_mm'] / 1000:.3g} m: " + _and(parts)
                              + f"; the per-pixel model is inside the interval in {pp_in} of {len(fas)}", verdict))
    return keys


# -- finding: an obstacle as tall as the threshold -----------------------------------------------------------
def _threshold_compute(inputs: StereoInputs, ctx, results) -> dict:
    t = inputs.results["config"]["detector"]["threshold_mm"]
    rows = [{"resolution": _res(lv), "matcher": m, "detected": ob["detected"], "windows": ob["windows"],
             "chance": ob["chance_from_false_alarms"]}
            for lv in inputs.levels for m, r in lv["matchers"].items() for ob in r["obstacles"]
            if abs(ob["height_mm"] - t) <= 0.05 * t]
    return {"model_p_d": float(p_detection(t, t, 1.0)), "rows": rows}


def _threshold_format(r, ctx) -> list:
    if not r["rows"]:
        return ["No obstacle of the spec is as tall as the threshold."]
    return [f"Model P_D {r['model_p_d']:g} whatever the noise; measured "
            + _and(f"{x['matcher']} at {x['resolution']} {_rate(x['detected'])} (chance from false alarms on its "
                   f"{x['windows']} windows {_num(x['chance'], 2)})" for x in r["rows"])
            + ". Where the chance is small, the matcher lowers the box's top edge (its support window averages "
            "it with the ground behind) and a box at the threshold is missed; where it is large, false alarms "
            "on the box's windows make the 'detections'."]


# -- finding: resolution ------------------------------------------------------------------------------------
def _resolution_compute(inputs: StereoInputs, ctx, results) -> dict | None:
    levels = inputs.levels
    if len(levels) < 2:
        return None
    fine, coarse = max(levels, key=lambda lv: lv["cols_px"]), min(levels, key=lambda lv: lv["cols_px"])
    per_matcher = []
    for m in fine["matchers"]:
        a, b = fine["matchers"][m]["false_alarms"]["rate"], coarse["matchers"][m]["false_alarms"]["rate"]
        per_matcher.append({"matcher": m, "fine": a, "coarse": b, "lower": bool(a["hi"] < b["lo"])})
    far = []
    for lv in (fine, coarse):
        for m, r in lv["matchers"].items():
            fa = r["false_alarms"]
            k_far = sum(b["fires"] for b in fa["by_distance"] if b["distance_lo_mm"] >= NEAR_FIELD_MM)
            far.append({"matcher": m, "resolution": _res(lv), "far_share": k_far / fa["fires"] if fa["fires"] else None})
    return {"fine": _res(fine), "coarse": _res(coarse), "per_matcher": per_matcher, "far": far,
            "near_field_mm": NEAR_FIELD_MM}


def _resolution_format(r, ctx) -> list:
    if r is None:
        return ["One level only: nothing to compare."]
    parts = [f"{x['matcher']}: {_rate(x['fine'], 3)} at {r['fine']} against {_rate(x['coarse'], 3)} at {r['coarse']} "
             f"({'lower, as predicted' if x['lower'] else 'not lower: the prediction fails'})" for x in r["per_matcher"]]
    far = [f"{x['matcher']} at {x['resolution']} {fmt(x['far_share'], pct=True)}" for x in r["far"]]
    return ["The model's height noise halves per pyramid level up (f_px doubles), so it predicts "
            "fewer false alarms per window at the finer level. Over all flat-ground windows: "
            + _and(parts) + f". Share of the false alarms in the distance bins that start beyond {_km(r['near_field_mm'])}: "
            + _and(far) + ": the far field, where the road is foreshortened and the matchers' noise is many times their "
            "mode, decides the count."]


def _resolution_key(r, ctx) -> list:
    if r is None:
        return []
    held = [x["matcher"] for x in r["per_matcher"] if x["lower"]]
    verdict = ("holds" if len(held) == len(r["per_matcher"]) else
               (f"holds for {', '.join(held)} only" if held else "fails"))
    return [KeyResult(f"Fewer false alarms per window at {r['fine']} than at {r['coarse']} (the model's prediction): "
                      + _and(f"{x['matcher']} {_num(x['fine']['rate'])} against {_num(x['coarse']['rate'])}"
                             for x in r["per_matcher"]), verdict)]


# -- the registry ---------------------------------------------------------------------------------------------
SECTIONS = (
    ReportSection(key="levels", title="At a glance: each level and matcher", compute=_levels_compute,
                  format=_levels_format, metrics=ALL),
    ReportSection(key="curves", title="Detection and false alarms against distance", compute=_view,
                  format=_curves_format, metrics=None, figures=_curves_figures),
    ReportSection(key="noise_figures", title="Disparity and range noise", compute=_view, format=_noise_figures_format,
                  metrics=None, figures=_noise_figures),
    ReportSection(key="seed_example", title=(f"The seed's example: {SEED_EXAMPLE.speed_km_h:g} km/h, "
                                             f"{SEED_EXAMPLE.obstacle_height_mm / 10:g} cm, "
                                             f"{SEED_EXAMPLE.lookahead_mm / 1000:g} m"),
                  compute=_seed_compute, format=_seed_format, metrics=lambda r: r["by_resolution"]),
    ReportSection(key="detection", title="Detection per obstacle", compute=_levels_only, format=_detection_format,
                  metrics=None),
    ReportSection(key="false_alarms", title="False alarms on flat ground, per distance bin", compute=_levels_only,
                  format=_false_alarm_format, metrics=None),
    ReportSection(key="disparity", title="Disparity noise per matcher", compute=_levels_only, format=_disparity_format,
                  metrics=None),
    ReportSection(key="seed_arithmetic", title="Finding: the seed's example needs more noise than the seed measured",
                  compute=_arith_compute, format=_arith_format, metrics=ALL, key_results=_arith_key, collapsed=True),
    ReportSection(key="disparity_noise", title="Finding: disparity noise against the seed's bound",
                  compute=_noise_compute, format=_noise_format, metrics=ALL, key_results=_noise_key, collapsed=True),
    ReportSection(key="errors", title="Finding: systematic and gross errors, correlation", compute=_errors_compute,
                  format=_errors_format, metrics=ALL, collapsed=True),
    ReportSection(key="range_noise", title="Finding: range noise", compute=_range_compute, format=_range_format,
                  metrics=ALL, key_results=_range_key, collapsed=True),
    ReportSection(key="seed_checks", title="Finding: the seed's example, model against measurement",
                  compute=_checks_compute, format=_checks_format, metrics=ALL, key_results=_checks_key,
                  figures=_checks_figures, collapsed=True),
    ReportSection(key="threshold_obstacle", title="Finding: an obstacle as tall as the threshold",
                  compute=_threshold_compute, format=_threshold_format, metrics=ALL, collapsed=True),
    ReportSection(key="resolution", title="Finding: resolution", compute=_resolution_compute,
                  format=_resolution_format, metrics=ALL, key_results=_resolution_key, collapsed=True),
)
#: Display order: figures, tables, then the findings (collapsed).
ORDER = ("curves", "noise_figures", "levels", "seed_example", "detection", "false_alarms", "disparity",
         "seed_arithmetic", "disparity_noise", "errors", "range_noise", "seed_checks", "threshold_obstacle",
         "resolution")
_TITLE = "Stereo range noise and obstacle detectability (seed 001, first part)"


def stereo_definition(extra=(), order=None) -> ReportDefinition:
    """The stereo report's definition: :data:`SECTIONS` plus ``extra`` sections (computed after them, so they
    may read every result), shown in ``order`` (default :data:`ORDER` with the extra sections after the tables,
    before the collapsed findings)."""
    extra = tuple(extra)
    if order is None:
        i = ORDER.index("disparity") + 1
        order = ORDER[:i] + tuple(s.key for s in extra) + ORDER[i:]
    return ReportDefinition("stereo", _TITLE, sections=SECTIONS + extra, order=tuple(order),
                            summary_figure="summary.png",
                            summary_alt="modal disparity noise against the seed's bound, and false alarms near the "
                                        "look-ahead, measured and modelled")


#: The stereo report (:data:`vtcsuite.experiments.reports.REPORTS` names it).
DEFINITION = stereo_definition()


def _intro(results: dict, ctx: StereoContext, wall: float, data_dir) -> list:
    s = ctx.spec
    rig, rend = s.rig, s.render
    obst = ", ".join(f"{o.height_mm / 10:g} cm at {o.distance_mm / 1000:g} m" for o in s.obstacles)
    det = results["config"]["detector"]
    lv_text = ", ".join(f"level {lv['level']} ({_res(lv)}, f = {lv['f_px']:.1f} px, {lv['n_windows_counted']:.0f} "
                        "counted windows)" for lv in results["levels"])
    t = results["timing"]
    return [
        (f"Made by `{ctx.made_by}` ({ctx.profile} profile: {rend.realisations} realisations, {rend.spp} spp, "
         f"{rig.rows_px} x {rig.cols_px} px reduced to {lv_text}). Wall time of this invocation {wall:.0f} s on this "
         f"machine (rendering {t['render_s']:.0f} s, reduction and analysis {t['reduce_s'] + t['analysis_s']:.0f} s); "
         f"the frame headers record {np.nansum(t['render_seconds_per_pair']):.0f} s of rendering for the "
         f"{len(t['render_seconds_per_pair'])} pairs ({np.nanmean(t['render_seconds_per_pair']):.1f} s per pair, "
         f"one single-threaded worker per core); the dataset is kept in `{data_dir}/` and resumed by a second "
         "run. Seed 001's stereo study (first part of "
         "`shared/seeds/001`): a rectified pair over a gravel road with box obstacles, rendered with Mitsuba "
         "(pinhole, noise-free render plus white sensor noise), disparity by OpenCV's SGBM and a seed-style SSD "
         "matcher, per-pixel disparity noise over realisations against the exact truth, and the simple "
         "detector (a window fires where its mean height above the ground exceeds a threshold) measured "
         "against the model of `vtcsuite.analysis.stereo_model` (equations: [docs/stereo.md](../../docs/stereo.md))."),
        "",
        (f"Scene `{s.source}`: baseline {rig.baseline_mm:g} mm, cameras {rig.camera_height_mm:g} mm above the "
         f"ground, pitched down {rig.pitch_deg:g} deg, {rig.fov_deg:g} deg horizontal field of view; ground "
         f"`{s.ground.texture}` at {s.ground.texel_mm:g} mm per texel; obstacles (brick boxes): {obst}; sensor "
         f"noise {s.noise.sigma_dn:g} (of the [0, 1] image) at full resolution. Detector: threshold "
         f"{det['threshold_mm']:.1f} mm on the mean height of {det['window_px']} x {det['window_px']} px windows "
         f"tiling the frame, false alarms counted over {100 * det['region_fraction']:.1f} % of the frame (the "
         f"seed's 'image window'), flat-ground windows within {100 * det['lookahead_band']:.3g} % of the look-ahead "
         f"{det['lookahead_mm'] / 1000:.4g} m make the seed-example band; all from {det['source']} (the values "
         f"that `seed_example_assumptions()` fits to the seed's example, docs/stereo.md). Intervals: {100 * CONFIDENCE:.0f} % "
         f"{results['config']['interval_method']} (binomial over realisations for detection, over "
         "windows x realisations for false alarms)."),
    ]


def write_stereo_report(out_dir="reports/stereo", spec="stereo_gravel", quick: bool = True, *,
                        data_dir="out/stereo-report", matchers=("sgbm", "ssd"), progress: bool = True,
                        overrides: dict | None = None, definition: ReportDefinition | None = None) -> Path:
    """Run the study (:func:`~vtcsuite.experiments.stereo_study.measure_stereo`) on ``spec`` (profile ``quick``
    or ``full``: :data:`PROFILES`, then ``overrides``), the dataset in ``data_dir`` (resumable); write the
    sections of ``definition`` (default :data:`DEFINITION`) into ``out_dir``: ``README.md``, ``index.html``,
    ``report.json``, ``metrics.json``, ``results.json`` and the figures. Returns the README's path."""
    t0 = time.perf_counter()
    definition = definition or DEFINITION
    profile = "quick" if quick else "full"
    s = as_stereo_spec(spec).with_overrides({**PROFILES[profile], **(overrides or {})})
    out = Path(out_dir)
    made_by = f"vtcsuite stereo-report --out {out_dir}" + ("" if quick else " --full")
    results, arrays = measure_stereo(s, out, matchers=matchers, progress=progress,
                                     data_dir=Path(data_dir) / f"{s.name}-{profile}", made_by=made_by)
    ctx = StereoContext(spec=s, profile=profile, made_by=made_by)
    out.mkdir(parents=True, exist_ok=True)
    computed = definition.compute(StereoInputs(results, arrays), ctx, out_dir=out)
    write_json_atomic(out / "results.json", results)
    wall = time.perf_counter() - t0
    report = definition.report(computed, ctx, intro=_intro(results, ctx, wall, data_dir))
    path = write_report(definition, report, out, markdown_name="README.md", command=made_by)
    write_metrics(out / "metrics.json", {**run_metrics(results), **definition.metrics(computed), "wall_s": wall,
                                         "profile": profile})
    return path
