"""The stereo report (``vtcsuite stereo-report``, ``reports/stereo/``) as a registry of sections.

:func:`write_stereo_report` runs the study (:func:`vtcsuite.experiments.stereo_study.measure_stereo`) on
``scenes/stereo_gravel.toml`` (profile ``quick`` or ``full``: :data:`PROFILES`) and writes the report
through :data:`DEFINITION`: one :class:`~vtcsuite.reporting.ReportSection` per section, each a pure
``compute(inputs, ctx, results)`` over the measured :class:`StereoInputs`, a ``format`` that quotes only
numbers of its result or of the spec (:class:`StereoContext`), its ``metrics`` view and, where it has one,
its figures and key results.

The page: "Key results" (one bullet per finding, with the summary figure ``summary.png``), the made-by
intro, the figure sections, the table sections, then one collapsed section per finding.

The findings' computations and sentences live in :mod:`vtcsuite.experiments.stereo_findings`, the shared
inputs, thresholds and number formatting in :mod:`vtcsuite.experiments.stereo_text`.

Adding a section is one set of functions and one entry: write ``compute``/``format`` (and ``figures``,
``key_results`` if it has them), make a :class:`~vtcsuite.reporting.ReportSection` and build the definition
with :func:`stereo_definition` (``extra=(section,)``, shown after the tables unless ``order`` says
otherwise), or add it to :data:`SECTIONS` and :data:`ORDER` here. Its metrics land in ``metrics.json``
under its key, its blocks on the page under its title.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vtcsuite.analysis.stereo_model import (ROW_EXPECTED_FA, ROW_P_D, ROW_SIGMA_Z, SEED_EXAMPLE, depth_sigma_mm,
                                            ground_depth_mm, seed_row)
from vtcsuite.analysis.stereo_statistics import CONFIDENCE
from vtcsuite.experiments.stereo_figures import (
    correlation_figure,
    curves_figure,
    example_figure,
    histogram_figure,
    range_noise_figure,
)
from vtcsuite.experiments.stereo_findings import (
    disparity_noise_compute,
    disparity_noise_format,
    disparity_noise_key_results,
    errors_compute,
    errors_format,
    range_noise_compute,
    range_noise_format,
    range_noise_key_results,
    resolution_compute,
    resolution_format,
    resolution_key_results,
    seed_arithmetic_compute,
    seed_arithmetic_format,
    seed_arithmetic_key_results,
    seed_checks_compute,
    seed_checks_figures,
    seed_checks_format,
    seed_checks_key_results,
    threshold_obstacle_compute,
    threshold_obstacle_format,
)
from vtcsuite.experiments.stereo_study import as_stereo_spec, measure_stereo
from vtcsuite.experiments.stereo_text import (
    GROSS_QUOTED_PX,
    StereoContext,
    StereoInputs,
    efa_text,
    gross_fraction,
    join_parts,
    km_text,
    num,
    rate_text,
    res_label,
    sigma_z_at,
)
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.reporting import (
    ALL,
    Column,
    FigureRef,
    ReportDefinition,
    ReportSection,
    Table,
    fmt,
    write_metrics,
    write_report,
)

__all__ = ["DEFINITION", "ORDER", "PROFILES", "SECTIONS", "StereoContext", "StereoInputs", "run_metrics",
           "stereo_definition", "write_stereo_report"]

#: The report's profiles: overrides of the spec (``quick``: the spec's own spp, fewer realisations).
PROFILES = {"quick": {"render.realisations": 8}, "full": {"render.realisations": 48}}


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
        lv_out[res_label(lv)] = {"level": lv["level"], "n_windows_counted": lv["n_windows_counted"], "matchers": ms}
    return to_jsonable(lv_out)


def _levels_format(result, ctx) -> list:
    rows = []
    for res, lv in result.items():
        for m, x in lv["matchers"].items():
            det = x["detection"]
            rows.append({"res": res, "m": m, "mode": num(x["sigma_d_mode_px"]), "median": num(x["sigma_d_median_px"]),
                         "bias": num(x["systematic_median_px"]), "valid": fmt(x["valid_fraction"], pct=True),
                         "pfa": rate_text({"rate": x["p_fa"], "lo": x["p_fa_interval"][0], "hi": x["p_fa_interval"][1],
                                       "k": x["fires"], "n": x["trials"]}, 3),
                         "efa": efa_text(x), "det": f"{sum(d['k'] for d in det.values())}/{sum(d['n'] for d in det.values())}"})
    region = join_parts(f"{lv['n_windows_counted']:.0f} windows at {res}" for res, lv in result.items())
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
    rows = ex["seed_assumptions"]["rows"]
    Z20 = float(ground_depth_mm(S.sigma_range_at_mm, spec.camera_height_mm, spec.pitch_deg))
    levels, by_res = [], {}
    for lv in inputs.levels:
        res, e = res_label(lv), ex["levels"][str(lv["level"])]
        f_px = lv["f_px"]
        ms = {}
        for m, em in e["matchers"].items():
            mode = em["sigma_d_mode_px"]
            ms[m] = {"sigma_d_mode_px": mode, "model": em["model"], "measured_p_d": em["measured_p_d"],
                     "measured_false_alarms": em["measured_false_alarms"],
                     "sigma_z_20m_model_mm": float(depth_sigma_mm(Z20, mode, f_px, spec.baseline_mm)) if mode else None,
                     "sigma_z_20m_measured_mm": sigma_z_at(lv["matchers"][m]["range_noise"], S.sigma_range_at_mm)}
        levels.append({"resolution": res, "n_windows": lv["n_windows_counted"], "seed": e["seed"],
                       "model_seed_sigma": e["model_seed_sigma"],
                       "fit": {"sigma_z_20m": seed_row(rows, ROW_SIGMA_Z, res)["model"],
                               "p_d": seed_row(rows, ROW_P_D, res)["model"],
                               "expected_fa": seed_row(rows, ROW_EXPECTED_FA, res)["model"]},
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
        r_sz = {**base, "quantity": f"sigma_Z at {km_text(S.sigma_range_at_mm)} (mm)", "seed": f"{lo:.0f}-{hi:.0f}",
                "fit": num(lv["fit"]["sigma_z_20m"]), "rig_seed": num(lv["sigma_z_20m_seed_sigma_mm"])}
        r_pd = {**base, "quantity": f"P_D, {S.obstacle_height_mm / 10:g} cm at {at}", "seed": num(seed.get("p_d")),
                "fit": num(lv["fit"]["p_d"]), "rig_seed": num(mss.get("p_d"))}
        r_fa = {**base, "quantity": f"E[FA] over {lv['n_windows']:.0f} windows at {at}",
                "seed": num(seed.get("expected_fa")), "fit": num(lv["fit"]["expected_fa"]),
                "rig_seed": num(mss.get("expected_fa"))}
        for m in matchers:
            em = lv["matchers"][m]
            mod = em["model"] or {}
            r_sd[f"model {m}"], r_sd[f"meas {m}"] = "-", num(em["sigma_d_mode_px"])
            r_sz[f"model {m}"] = num(em["sigma_z_20m_model_mm"])
            r_sz[f"meas {m}"] = num(em["sigma_z_20m_measured_mm"])
            r_pd[f"model {m}"], r_pd[f"meas {m}"] = num(mod.get("p_d")), rate_text(em["measured_p_d"])
            r_fa[f"model {m}"], r_fa[f"meas {m}"] = num(mod.get("expected_fa")), efa_text(em["measured_false_alarms"])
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
                rows.append({"res": res_label(lv), "m": m, "h": f"{ob['height_mm']:.0f}", "D": f"{ob['distance_mm'] / 1000:.1f}",
                             "px": ob["visible_pixels"], "meas": rate_text(ob["detected"]),
                             "zone": rate_text(ob["detected_in_zone"]), "chance": num(ob["chance_from_false_alarms"], 2),
                             "mod": num((mo["sigma_d_measured"] or {}).get("p_d")),
                             "hw": num(ob["window_true_height_max_mm"]),
                             "modw": num((mo.get("sigma_d_measured_window_height") or {}).get("p_d")),
                             "mods": num((mo["sigma_d_seed"] or {}).get("p_d"))})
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
                rows.append({"res": res_label(lv), "m": m,
                             "D": "all" if whole else f"{b['distance_lo_mm'] / 1000:.1f}-{b['distance_hi_mm'] / 1000:.1f}",
                             "win": b["windows"] if not whole else fa["windows_per_realisation"],
                             "rate": rate_text(b["rate"]), "efa": efa_text(b),
                             "real": "n/a" if b["over_realisations"]["lo"] is None else
                             f"{num(b['over_realisations']['mean'])} [{num(b['over_realisations']['lo'])}, "
                             f"{num(b['over_realisations']['hi'])}]",
                             "mod": "-" if whole else num((mo["sigma_d_measured"] or {}).get("p_fa")),
                             "modl": "-" if whole else num((mo["sigma_d_local"] or {}).get("p_fa")),
                             "modp": num(b["model_per_pixel"]["p_fa"]),
                             "mods": "-" if whole else num((mo["sigma_d_seed"] or {}).get("p_fa"))})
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
            rows.append({"res": res_label(lv), "m": m, "mode": num(d["sigma_d_mode_px"]),
                         "q": "-" if not d.get("quantum_px") else f"{num(d['quantum_px'])} "
                              f"({num(d['mode_in_quanta'], 2)} q)",
                         "median": num(d["sigma_d_median_px"]), "valid": fmt(d["valid_fraction"], pct=True),
                         "bias": num(d["systematic"]["median_px"]), "brms": num(d["systematic"]["rms_px"]),
                         "bad1": fmt(gross_fraction(d), pct=True, pct_digits=1),
                         "rx": num(c["x"][1] if len(c["x"]) > 1 else None, 2),
                         "ry": num(c["y"][1] if len(c["y"]) > 1 else None, 2), "px": d["n_pixels"]})
    at = "n/a" if lag is None else f"{lag:g} px"
    return [Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                   Column("pixels", "px"), Column("modal sigma_d (px)", "mode"),
                   Column("disparity quantum (px; the mode in quanta)", "q"), Column("median sigma_d (px)", "median"),
                   Column("valid", "valid"), Column("median systematic error (px)", "bias"),
                   Column("rms systematic error (px)", "brms"), Column(f"ground errors > {GROSS_QUOTED_PX:g} px", "bad1"),
                   Column(f"error correlation at {at}, x", "rx"), Column(f"at {at}, y", "ry")], rows)]


def _levels_only(inputs: StereoInputs, ctx, results) -> dict:
    return {"levels": inputs.levels}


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
                  compute=seed_arithmetic_compute, format=seed_arithmetic_format, metrics=ALL, key_results=seed_arithmetic_key_results, collapsed=True),
    ReportSection(key="disparity_noise", title="Finding: disparity noise against the seed's bound",
                  compute=disparity_noise_compute, format=disparity_noise_format, metrics=ALL, key_results=disparity_noise_key_results, collapsed=True),
    ReportSection(key="errors", title="Finding: systematic and gross errors, correlation", compute=errors_compute,
                  format=errors_format, metrics=ALL, collapsed=True),
    ReportSection(key="range_noise", title="Finding: range noise", compute=range_noise_compute, format=range_noise_format,
                  metrics=ALL, key_results=range_noise_key_results, collapsed=True),
    ReportSection(key="seed_checks", title="Finding: the seed's example, model against measurement",
                  compute=seed_checks_compute, format=seed_checks_format, metrics=ALL, key_results=seed_checks_key_results,
                  figures=seed_checks_figures, collapsed=True),
    ReportSection(key="threshold_obstacle", title="Finding: an obstacle as tall as the threshold",
                  compute=threshold_obstacle_compute, format=threshold_obstacle_format, metrics=ALL, collapsed=True),
    ReportSection(key="resolution", title="Finding: resolution", compute=resolution_compute,
                  format=resolution_format, metrics=ALL, key_results=resolution_key_results, collapsed=True),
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
    lv_text = ", ".join(f"level {lv['level']} ({res_label(lv)}, f = {lv['f_px']:.1f} px, {lv['n_windows_counted']:.0f} "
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
