"""The stereo report's findings: one ``compute`` (the numbers, from the study's results and the spec),
one ``format`` (sentences quoting only those numbers) and, where the finding is a headline, its
``key_results``, per finding. :mod:`vtcsuite.experiments.stereo_report` registers each as a collapsed section.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vtcsuite.analysis.stereo_model import (ROW_P_D_SEED_SIGMA, ROW_SIGMA_Z, SEED_EXAMPLE, depth_sigma_mm, ground_depth_mm,
                                            p_detection, seed_row)
from vtcsuite.analysis.stereo_statistics import CONFIDENCE
from vtcsuite.experiments.stereo_figures import summary_figure
from vtcsuite.experiments.stereo_text import (
    GROSS_QUOTED_PX,
    NEAR_FIELD_MM,
    QUANTA_UNRESOLVED,
    RANGE_LAW_TOLERANCE,
    StereoInputs,
    agreement_text,
    efa_text,
    gross_fraction,
    inside_interval,
    join_parts,
    km_text,
    num,
    rate_text,
    res_label,
    sigma_z_at,
)
from vtcsuite.fileio import to_jsonable
from vtcsuite.reporting import KeyResult, fmt

__all__ = ["disparity_noise_compute", "disparity_noise_format", "disparity_noise_key_results", "errors_compute", "errors_format", "range_noise_compute", "range_noise_format", "range_noise_key_results", "resolution_compute", "resolution_format", "resolution_key_results", "seed_arithmetic_compute", "seed_arithmetic_format", "seed_arithmetic_key_results", "seed_checks_compute", "seed_checks_figures", "seed_checks_format", "seed_checks_key_results", "threshold_obstacle_compute", "threshold_obstacle_format"]


# -- finding: the seed's own arithmetic -------------------------------------------------------------------
def seed_arithmetic_compute(inputs: StereoInputs, ctx, results) -> dict | None:
    """What the seed's example needs: the fitted effective sigma_d against the seed's modal bound, and what
    the model gives with the bound (P_D; the ground's height noise on the fitted rig and on this one)."""
    S = SEED_EXAMPLE
    ex = inputs.results["seed_example"]
    sa = ex["seed_assumptions"]
    pd05 = [seed_row(sa["rows"], ROW_P_D_SEED_SIGMA, f"{r}x{c}") for r, c in S.resolutions_px]
    per_level = []
    for lv in inputs.levels:
        mss = ex["levels"][str(lv["level"])]["model_seed_sigma"]
        v = ex["seed_rig_at_seed_sigma"].get(res_label(lv))
        if v is not None and mss:
            per_level.append({"resolution": res_label(lv), "sigma_h_seed_rig_mm": v["sigma_h_mm"],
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


def seed_arithmetic_format(r, ctx) -> list:
    if r is None:
        return ["The seed's fitted assumptions lack a row for one of its resolutions."]
    text = (f"The model reproduces P_D {_slash(r['seed_p_d'])} and E[FA] {_slash(r['seed_expected_fa'])} "
            f"({_slash(r['resolutions'], str)}) only with an effective sigma_d of {r['sigma_d_px']:.3f} px "
            f"per pixel ({r['sigma_d_ratio']:.1f} times the seed's modal {r['seed_sigma_d_px']:g} px; fitted with "
            f"H = {r['camera_height_mm']:.0f} mm, pitch {r['pitch_deg']:.2f} deg, {r['window_px']} px windows, "
            f"threshold {r['threshold_mm']:.0f} mm, {_slash(r['n_windows'], lambda v: f'{v:.0f}')} windows); "
            f"with {r['seed_sigma_d_px']:g} px the same model gives P_D {_slash(r['p_d_at_seed_sigma'], num)} "
            "(docs/stereo.md). ")
    text += "At " + "; at ".join(
        f"{x['resolution']} the ground's height noise with {r['seed_sigma_d_px']:g} px is {x['sigma_h_seed_rig_mm']:.1f} "
        f"mm on the seed's fitted rig at {r['seed_lookahead_mm'] / 1000:.3g} m and {num(x['sigma_h_this_rig_mm'])} mm "
        f"on this one at the detector's look-ahead {r['lookahead_mm'] / 1000:.3g} m (cameras "
        f"{r['rig_camera_height_mm']:g} mm up, pitched {r['rig_pitch_deg']:g} deg)" for x in r["per_level"]) + "."
    return [text]


def seed_arithmetic_key_results(r, ctx) -> list:
    if r is None:
        return []
    verdict = "consistent" if all(r["agrees_at_seed_sigma"]) else "the seed's numbers disagree"
    return [KeyResult(f"The seed's P_D {_slash(r['seed_p_d'])} and E[FA] {_slash(r['seed_expected_fa'])} "
                      f"({_slash(r['resolutions'], str)}) need an effective sigma_d of {r['sigma_d_px']:.3f} px, "
                      f"{r['sigma_d_ratio']:.1f} x its own modal {r['seed_sigma_d_px']:g} px (which gives P_D "
                      f"{_slash(r['p_d_at_seed_sigma'], num)})", verdict)]


# -- finding: disparity noise against the seed's bound ------------------------------------------------------
def disparity_noise_compute(inputs: StereoInputs, ctx, results) -> dict:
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
            modes.append({"matcher": m, "resolution": res_label(lv), "mode_px": mode, "quantum_px": q,
                          "mode_in_quanta": d.get("mode_in_quanta"),
                          "resolved": None if mode is None else not (q and mode <= QUANTA_UNRESOLVED * q),
                          "ratio": None if mode is None else mode / bound,
                          "below": None if mode is None else bool(mode < bound),
                          "one_flip_px": st.get("one_flip_px"), "two_codes_px": st.get("two_codes_px")})
    return {"realisations": n, "bound_px": bound, "quanta_unresolved": QUANTA_UNRESOLVED, "modes": modes,
            "sample_std_scatter": 1 / math.sqrt(2 * (n - 1)), "gaussian_mode_factor": math.sqrt((n - 2) / (n - 1))}


def disparity_noise_format(r, ctx) -> list:
    n, bound = r["realisations"], r["bound_px"]
    modes = r["modes"]
    resolved = [x for x in modes if x["resolved"]]
    unresolved = [x for x in modes if x["resolved"] is False]
    listed = join_parts(f"{x['matcher']} at {x['resolution']}: {num(x['mode_px'])} px" for x in modes)
    text = (f"Modal per-pixel sample std of disparity over {n} realisations: {listed}. "
            f"The seed reports a mode below {bound:g} px at both resolutions. ")
    if resolved:
        below = [x for x in resolved if x["below"]]
        text += ("Compared with the modes that resolve it ("
                 + join_parts(f"{x['matcher']} at {x['resolution']} {num(x['mode_px'])} px = {x['ratio']:.2g} x {bound:g}"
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
        text += (f" {m}'s disparity is quantised: every estimate is a multiple of {num(q)} px (measured on its "
                 f"maps; 1/{1 / q:.0f} px), so its per-pixel sample std over {n} realisations takes only the "
                 f"values q sqrt(j / (n (n - 1))), j an integer: one realisation one code off gives "
                 f"{num(items[0]['one_flip_px'])} px, a pixel flipping between two adjacent codes "
                 f"{num(items[0]['two_codes_px'])} px. Its modes ("
                 + ", ".join(f"{num(x['mode_px'])} px at {x['resolution']} = {x['mode_in_quanta']:.2f} quanta"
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


def disparity_noise_key_results(r, ctx) -> list:
    bound = r["bound_px"]
    resolved = [x for x in r["modes"] if x["resolved"]]
    unresolved = [x for x in r["modes"] if x["resolved"] is False]
    below = [x for x in resolved if x["below"]]
    if not resolved:
        verdict = "unresolved"
    else:
        verdict = "reproduced" if len(below) == len(resolved) else ("not reproduced" if not below else "partly")
    text = (f"Modal sigma_d against the seed's < {bound:g} px: "
            + join_parts(f"{x['matcher']} {num(x['mode_px'])} px at {x['resolution']}" for x in resolved))
    if unresolved:
        text += ("; " + ", ".join(sorted({x["matcher"] for x in unresolved})) + " "
                 + ", ".join(f"{num(x['mode_px'])} px" for x in unresolved)
                 + f", within {r['quanta_unresolved']:g} quanta of its disparity code (unresolved)")
    return [KeyResult(text, verdict)]


# -- finding: systematic and gross errors, correlation ------------------------------------------------------
def errors_compute(inputs: StereoInputs, ctx, results) -> dict:
    out = []
    for lv in inputs.levels:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            c = d["correlation"]
            out.append({"matcher": m, "resolution": res_label(lv), "median_px": d["systematic"]["median_px"],
                        "rms_px": d["systematic"]["rms_px"], "gross_fraction": gross_fraction(d),
                        "lag_px": c["lags_px"][1] if len(c["x"]) > 1 else None,
                        "corr_x": c["x"][1] if len(c["x"]) > 1 else None,
                        "corr_y": c["y"][1] if len(c["y"]) > 1 else None})
    return {"gross_px": GROSS_QUOTED_PX, "rows": out}


def errors_format(r, ctx) -> list:
    g = r["gross_px"]
    parts = [f"{x['matcher']} at {x['resolution']}: median {num(x['median_px'])} px (rms {num(x['rms_px'])} px), "
             f"{fmt(x['gross_fraction'], pct=True, pct_digits=1)} of ground estimates off by more than {g:g} px"
             for x in r["rows"]]
    corr = [f"{x['matcher']} at {x['resolution']}: {num(x['corr_x'], 2)} (x), {num(x['corr_y'], 2)} (y)"
            for x in r["rows"] if x["corr_x"] is not None]
    lags = {x["lag_px"] for x in r["rows"] if x["lag_px"] is not None}
    lag = f"{lags.pop():g} px" if len(lags) == 1 else "one step"
    return ["Systematic error (each pixel's mean minus the truth): " + join_parts(parts)
            + f". Correlation of the random disparity errors at a lag of {lag}: " + join_parts(corr)
            + ". The errors are spatially correlated, as the seed found: the pooled binomial "
            "intervals on false alarms (windows as independent trials) are too narrow, and the interval over "
            "realisations beside them in the false-alarm table is the robust one."]


# -- finding: range noise ---------------------------------------------------------------------------------
def range_noise_compute(inputs: StereoInputs, ctx, results) -> dict:
    """The range-noise law on the ground in the near field (measured / predicted with each bin's median
    sigma_d) and the range noise at the seed's 20 m: the model with the seed's sigma_d, the measured std."""
    S, spec = SEED_EXAMPLE, ctx.spec
    Z20 = float(ground_depth_mm(S.sigma_range_at_mm, spec.camera_height_mm, spec.pitch_deg))
    sa_rows = inputs.results["seed_example"]["seed_assumptions"]["rows"]
    law, at20 = [], []
    for lv in inputs.levels:
        meas = []
        for m, r in lv["matchers"].items():
            rn = r["range_noise"]
            near = [b for b in rn if b["distance_mm"] <= NEAR_FIELD_MM]
            if near:
                q = np.array([b["sigma_z_measured_mm"] / b["sigma_z_model_local_mm"] for b in near])
                law.append({"matcher": m, "resolution": res_label(lv), "ratio_min": float(q.min()), "ratio_max": float(q.max())})
            v = sigma_z_at(rn, S.sigma_range_at_mm)
            far = min(rn, key=lambda b: abs(b["distance_mm"] - S.sigma_range_at_mm)) if rn else None
            meas.append({"matcher": m, "measured_mm": v,
                         "sigma_d_median_px": None if (v is None or far is None) else far["sigma_d_median_px"]})
        at20.append({"resolution": res_label(lv), "model_seed_sigma_mm": float(depth_sigma_mm(
            Z20, S.sigma_d_modal_max_px, lv["f_px"], spec.baseline_mm)), "measured": meas})
    seed_rig = [{"resolution": f"{r} x {c}", "sigma_z_mm": seed_row(sa_rows, ROW_SIGMA_Z, f"{r}x{c}")["model"],
                 "agrees": bool(seed_row(sa_rows, ROW_SIGMA_Z, f"{r}x{c}")["agrees"])} for r, c in S.resolutions_px]
    ratios = [x for d in law for x in (d["ratio_min"], d["ratio_max"])]
    return {"near_field_mm": NEAR_FIELD_MM, "at_mm": S.sigma_range_at_mm, "seed_range_mm": list(S.sigma_range_mm),
            "seed_sigma_d_px": S.sigma_d_modal_max_px, "law": law, "at": at20, "seed_rig": seed_rig,
            "ratio_range": [min(ratios), max(ratios)] if ratios else None, "tolerance": RANGE_LAW_TOLERANCE}


def range_noise_format(r, ctx) -> list:
    lo, hi = r["seed_range_mm"]
    at = km_text(r["at_mm"])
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
            f"measured over predicted (each distance bin's median sigma_d) on the ground within {km_text(r['near_field_mm'])}: "
            + join_parts(law) + f". At {at} (seed: {lo:.0f}-{hi:.0f} mm): " + join_parts(at20)
            + f". The seed's own numbers give {seed_own}, so {lo / 10:g}-{hi / 10:g} cm {fit_text} (docs/stereo.md); "
            f"here {at} lies in the top rows of the image, where the road is seen at a grazing angle and the "
            "pyramid has averaged its texture away, and the matchers' noise there is many times their mode."]


def range_noise_key_results(r, ctx) -> list:
    if r["ratio_range"] is None:
        return []
    a, b = r["ratio_range"]
    tol = r["tolerance"]
    law = "law holds" if (1 - tol <= a and b <= 1 + tol) else "law fails"
    lo, hi = r["seed_range_mm"]
    vals = [x["measured_mm"] for a_ in r["at"] for x in a_["measured"] if x["measured_mm"] is not None]
    meas = [f"{x['matcher']} {x['measured_mm']:.0f} mm at {a_['resolution']}" for a_ in r["at"] for x in a_["measured"]
            if x["measured_mm"] is not None]
    seed = ("the seed's figure not measured" if not vals else
            "the seed's figure reproduced" if all(lo <= v <= hi for v in vals) else "the seed's figure not reproduced")
    verdict = f"{law}; {seed}"
    return [KeyResult(f"Range noise Z^2 sigma_d / (f B) with the local sigma_d: measured / predicted {a:.2f}-{b:.2f} "
                      f"on the ground within {km_text(r['near_field_mm'])} (tolerance {100 * tol:.0f} %); "
                      f"at {km_text(r['at_mm'])} measured " + (", ".join(meas) or "n/a")
                      + f" against the seed's {lo:.0f}-{hi:.0f} mm", verdict)]


# -- finding: the seed's example, model against measurement ---------------------------------------------------
def seed_checks_compute(inputs: StereoInputs, ctx, results) -> dict:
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
            row = {"resolution": res_label(lv), "matcher": m, "height_mm": ob["height_mm"], "distance_mm": ob["distance_mm"],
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
                    "gross_fraction": gross_fraction(r["disparity"])}
            out.append(row)
    noise = results.get("disparity_noise") or {}
    return {"threshold_mm": det["threshold_mm"], "lookahead_band": det["lookahead_band"],
            "lookahead_mm": det["lookahead_mm"], "realisations": inputs.levels[0]["realisations"],
            "gross_px": GROSS_QUOTED_PX, "rows": out, "modes": noise.get("modes", []),
            "bound_px": SEED_EXAMPLE.sigma_d_modal_max_px, "quanta_unresolved": QUANTA_UNRESOLVED}


def seed_checks_figures(r, ctx, out_dir):
    summary_figure(Path(out_dir) / "summary.png", r)


def seed_checks_format(r, ctx) -> list:
    n_real = r["realisations"]
    out = []
    for x in r["rows"]:
        s = (f"**Seed example at {x['resolution']}, {x['matcher']}** ({x['height_mm'] / 10:g} cm at "
             f"{x['distance_mm'] / 1000:g} m, threshold {r['threshold_mm']:.0f} mm, modal sigma_d "
             f"{num(x['sigma_d_mode_px'])} px, model sigma_h {num(x['sigma_h_obstacle_mm'])} mm): measured P_D "
             f"{rate_text(x['measured_p_d'])}, the model's {num(x['model_p_d'])} is "
             f"{agreement_text(x['model_p_d'], x['measured_p_d'])}")
        if x["p_d_inside"] is False:
            s += (f" (the highest true window height on the obstacle is {num(x['window_true_height_max_mm'])} mm, "
                  f"where the model gives {num(x['model_p_d_window_height'])}; "
                  f"matching over support windows mixes its {x['visible_pixels']} pixels with the ground)")
        fa = x["false_alarms"]
        if fa is not None:
            s += (f". Flat ground within {100 * r['lookahead_band']:.3g} % of {r['lookahead_mm'] / 1000:.3g} m: P_FA "
                  f"{rate_text(fa['rate'])} per window, E[FA] over the {fa['n_windows']:.0f}-window region {efa_text(fa)}; the "
                  f"model gives {num(fa['model_modal'])} with the modal sigma_d, {num(fa['model_local'])} with the "
                  f"band's median sigma_d ({num(fa['sigma_d_median_px'])} px) and {num(fa['model_per_pixel'])} with "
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


def seed_checks_key_results(r, ctx) -> list:
    rows = r["rows"]
    if not rows:
        return []
    x0 = rows[0]
    pd_in = sum(1 for x in rows if x["p_d_inside"])
    counts = {f"{x['measured_p_d']['k']}/{x['measured_p_d']['n']}" for x in rows}
    measured = (f"{counts.pop()} for every matcher and level" if len(counts) == 1 else
                join_parts(f"{x['matcher']} at {x['resolution']} {x['measured_p_d']['k']}/{x['measured_p_d']['n']}"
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
        parts = [f"{m} " + " and ".join(f"{efa_text(x['false_alarms'])} at {x['resolution']}" for x in xs)
                 + " (modal model " + " and ".join(num(x["false_alarms"]["model_modal"]) for x in xs) + ")"
                 for m, xs in by_m.items()]
        keys.append(KeyResult(f"E[FA] near the look-ahead {r['lookahead_mm'] / 1000:.3g} m: " + join_parts(parts)
                              + f"; the per-pixel model is inside the interval in {pp_in} of {len(fas)}", verdict))
    return keys


# -- finding: an obstacle as tall as the threshold -----------------------------------------------------------
def threshold_obstacle_compute(inputs: StereoInputs, ctx, results) -> dict:
    t = inputs.results["config"]["detector"]["threshold_mm"]
    rows = [{"resolution": res_label(lv), "matcher": m, "detected": ob["detected"], "windows": ob["windows"],
             "chance": ob["chance_from_false_alarms"]}
            for lv in inputs.levels for m, r in lv["matchers"].items() for ob in r["obstacles"]
            if abs(ob["height_mm"] - t) <= 0.05 * t]
    return {"model_p_d": float(p_detection(t, t, 1.0)), "rows": rows}


def threshold_obstacle_format(r, ctx) -> list:
    if not r["rows"]:
        return ["No obstacle of the spec is as tall as the threshold."]
    return [f"Model P_D {r['model_p_d']:g} whatever the noise; measured "
            + join_parts(f"{x['matcher']} at {x['resolution']} {rate_text(x['detected'])} (chance from false alarms on its "
                   f"{x['windows']} windows {num(x['chance'], 2)})" for x in r["rows"])
            + ". Where the chance is small, the matcher lowers the box's top edge (its support window averages "
            "it with the ground behind) and a box at the threshold is missed; where it is large, false alarms "
            "on the box's windows make the 'detections'."]


# -- finding: resolution ------------------------------------------------------------------------------------
def resolution_compute(inputs: StereoInputs, ctx, results) -> dict | None:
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
            far.append({"matcher": m, "resolution": res_label(lv), "far_share": k_far / fa["fires"] if fa["fires"] else None})
    return {"fine": res_label(fine), "coarse": res_label(coarse), "per_matcher": per_matcher, "far": far,
            "near_field_mm": NEAR_FIELD_MM}


def resolution_format(r, ctx) -> list:
    if r is None:
        return ["One level only: nothing to compare."]
    parts = [f"{x['matcher']}: {rate_text(x['fine'], 3)} at {r['fine']} against {rate_text(x['coarse'], 3)} at {r['coarse']} "
             f"({'lower, as predicted' if x['lower'] else 'not lower: the prediction fails'})" for x in r["per_matcher"]]
    far = [f"{x['matcher']} at {x['resolution']} {fmt(x['far_share'], pct=True)}" for x in r["far"]]
    return ["The model's height noise halves per pyramid level up (f_px doubles), so it predicts "
            "fewer false alarms per window at the finer level. Over all flat-ground windows: "
            + join_parts(parts) + f". Share of the false alarms in the distance bins that start beyond {km_text(r['near_field_mm'])}: "
            + join_parts(far) + ": the far field, where the road is foreshortened and the matchers' noise is many times their "
            "mode, decides the count."]


def resolution_key_results(r, ctx) -> list:
    if r is None:
        return []
    held = [x["matcher"] for x in r["per_matcher"] if x["lower"]]
    verdict = ("holds" if len(held) == len(r["per_matcher"]) else
               (f"holds for {', '.join(held)} only" if held else "fails"))
    return [KeyResult(f"Fewer false alarms per window at {r['fine']} than at {r['coarse']} (the model's prediction): "
                      + join_parts(f"{x['matcher']} {num(x['fine']['rate'])} against {num(x['coarse']['rate'])}"
                             for x in r["per_matcher"]), verdict)]
