"""The navigation report (``reports/navigation/``): every built-in world with the three controllers of
:mod:`vtcsuite.experiments.navigation`, as a registry of sections (:class:`vtcsuite.reporting.ReportSection`).

:func:`write_navigation_report` runs the worlds (the only part that renders or writes the runs), then
:data:`DEFINITION` (built by :func:`definition` for the worlds run) computes every section from the runs:
the world entries of ``metrics.json`` (:func:`vtcsuite.analysis.navigation_metrics.world_entry`), the
comparisons across the worlds (:func:`~vtcsuite.analysis.navigation_metrics.across_worlds`), the figures
(:mod:`vtcsuite.experiments.navigation_figures`), the tables and the sentences. Every number the text
quotes is formatted from a section's result or from the world specs (:class:`NavigationContext`).

The page: "Key results" (the collision-free runs per controller with their interval, the measured VTC's
gain, the contrast twin) with the summary figure, the made-by line, the figures, the tables, the
comparisons across the worlds, then the method and the findings per world in collapsed sections.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from vtcsuite.analysis.navigation import STEERING
from vtcsuite.analysis.navigation_metrics import (
    CLAIMED_GAIN,
    GAIN_BAND,
    HEADING_EPS_DEG,
    MIN_FIXATIONS,
    NOISE_BELOW,
    TTC_BAND,
    across_worlds,
    world_entry,
)
from vtcsuite.experiments.navigation import (
    CONTROLLERS,
    DERIVATIVE,
    WORLDS,
    controller_params,
    rendering_runs,
    run_world,
    ttc_params,
    write_run,
)
from vtcsuite.experiments.navigation_figures import DPI, cues_figure, summary_figure, world_figure
from vtcsuite.reporting import (
    ALL,
    Column,
    FigureRef,
    KeyResult,
    ReportDefinition,
    ReportSection,
    Table,
    fmt,
    save_figure,
    write_metrics,
    write_report,
)
from vtcsuite.scenes.world import load_world_spec

__all__ = [
    "DEFINITION",
    "PROFILES",
    "RESULT_KEYS",
    "SUMMARY_FIGURE",
    "NavigationContext",
    "NavigationInputs",
    "across_findings",
    "confusion_table",
    "definition",
    "intro_blocks",
    "key_results",
    "reach_sentence",
    "results_table",
    "shortfall_sentence",
    "world_findings",
    "write_navigation_report",
]

#: Profiles of the report: overrides applied to every world. ``quick``: the worlds as written (their
#: frame size and samples are sized for this machine); ``full``: four times the samples per pixel.
PROFILES = {"quick": {}, "full": {"render.spp": 64}}
#: The summary figure's file (shown under "Key results" and on the landing page).
SUMMARY_FIGURE = "navigation_summary.png"
#: How the interval methods of :func:`vtcsuite.analysis.stats.binomial_rate` are named in the text.
INTERVAL_NAMES = {"clopper-pearson": "Clopper-Pearson", "wilson": "Wilson"}
#: How each controller is named in the sentences and the key results.
CONTROLLER_NAMES = {"oracle": "The oracle (true cues)", "vtc": "The VTC controller (measured IQM)",
                    "ttc": "The TTC baseline (2/div)"}


@dataclass(frozen=True)
class NavigationContext:
    """What the sections read besides the runs: the world specs as run (overrides applied), by name, in
    the report's order; the controllers; the profile and its overrides; the command that made the report
    and the folder of the runs."""

    specs: dict
    controllers: tuple = CONTROLLERS
    profile: str = "quick"
    overrides: dict = field(default_factory=dict)
    made_by: str = "vtcsuite navigation-report"
    data_dir: str = "out/navigation"


@dataclass(frozen=True)
class NavigationInputs:
    """The measured runs: ``runs`` world -> controller -> :class:`~vtcsuite.experiments.navigation.NavigationRun`
    (in the context's controller order), ``oracle_alternative`` world -> the oracle's run under the other
    steering rule, ``run_time_s`` the wall time of all of them."""

    runs: dict
    oracle_alternative: dict
    run_time_s: float


# -- sentences and tables (every number from a result or a spec) ------------------------------------------

def _article(word: str) -> str:
    return "an" if word[:1].upper() in "AEIOU" else "a"


def _threat_text(t) -> str:
    where = f"`{t['wall']}`" if t["wall"] else "no wall"
    a = _article(t["zone"])
    if t["miss_mm"] is None:
        return f"{a} {t['zone']} at {t['direction_deg']:+g} deg ({where}, R = {t['R_mm']:.0f} mm, now abeam or behind)"
    return (f"{a} {t['zone']} at {t['direction_deg']:+g} deg ({where}, R = {t['R_mm']:.0f} mm; on the new heading it "
            f"lies {t['phi_deg']:+.0f} deg off and passes at R sin(theta) = {t['miss_mm']:.0f} mm)")


def shortfall_sentence(what: str, world, sf: dict) -> str:
    """One finding from :func:`clearance_shortfall`: where the minimum clearance was and what was decided then
    (``what``: the controller's name opening the sentence; empty: the sentence follows one that gave the minimum)."""
    D = float(world.control.clearance_mm)
    lead = (f"{what}: its minimum clearance, {sf['min_mm']:.0f} mm against the target {D:g} mm, came at step" if what
            else "That minimum came at step")
    s = (f"{lead} {sf['step']} (t = {sf['t_s']:.2f} s) to `{sf['wall']}`, whose nearest point then lay "
         f"{sf['nearest_bearing_deg']:+.0f} deg from the heading at {sf['nearest_range_mm']:.0f} mm")
    if sf["nearest_in_rig"]:
        s += f" (within the rig's {sf['rig_deg'][0]:+g} to {sf['rig_deg'][1]:+g} deg"
    else:
        s += f" (outside the rig's {sf['rig_deg'][0]:+g} to {sf['rig_deg'][1]:+g} deg"
    if math.isfinite(sf["nearest_vtc_per_s"]):
        s += (f"; its true VTC {fmt(round(sf['nearest_vtc_per_s'], 3) + 0.0, digits=3)} 1/s against the threshold "
              f"{sf['vtc_threshold_per_s']:.3g} 1/s)")
    else:
        s += f"; inside the clearance sphere R0 = {float(world.camera.focus_distance_mm):g} mm, where Eq. 1 has no value)"
    s += (", still falling when the run ended." if sf["last_step"] and sf["falling_at_end"] else ".")
    dec = sf["decision"]
    if dec is None:
        s += " That heading was the start heading."
        return s
    if abs(dec["turn_deg"]) <= HEADING_EPS_DEG:
        act = (f"kept its heading (the direction it chose was its own {dec['target_direction_deg']:+g} deg ray)"
               if dec["target_direction_deg"] is not None else "kept its heading (nothing above the threshold)")
    else:
        act = f"turned {dec['turn_deg']:+g} deg" + (f" toward the {dec['target_direction_deg']:+g} deg fixation"
                                                     if dec["target_direction_deg"] is not None else "")
    s += f" The heading it drove was set at step {dec['step']}: it {act}"
    if dec["threats"]:
        s += " while it saw " + "; ".join(_threat_text(t) for t in dec["threats"])
    else:
        s += ", no fixation in the danger zone"
    s += f" (decision: \"{dec['reason']}\")."
    return s


def reach_sentence(sf: dict, world) -> str:
    """Why the target is a dead-ahead range and not a lateral clearance (:func:`lateral_reach_mm`)."""
    D = float(world.control.clearance_mm)
    return (f"The danger zone's lateral reach explains the rest: at the cruise speed a point seen "
            f"{sf['reach_outer_deg']:g} deg off the heading (the rig's outermost direction) is above the VTC threshold "
            f"only if it would pass within R sin(theta) = {sf['reach_outer_mm']:.0f} mm, and at any angle within "
            f"{sf['reach_max_mm']:.0f} mm (at {sf['reach_max_deg']:.0f} deg; Eq. 1's iso-VTC surface R (R - R0) = "
            f"R0 v cos(theta) / VTC*). A wall that passes alongside between that and {D:g} mm never becomes a threat: "
            f"the target clearance is the range at which a point dead ahead triggers, not a distance the VTC "
            f"keeps from walls to the side.")


#: The raw columns of ``results.csv``.
RESULT_KEYS = ("world", "controller", "collision", "collision_step", "collision_wall", "min_clearance_mm",
               "mean_clearance_mm", "clearance_target_mm", "below_target_fraction", "zone_accuracy",
               "oracle_agreement", "mean_abs_turn_error_deg", "path_length_mm", "heading_changes",
               "heading_change_total_deg", "steps", "wall_time_s")


def _collision_text(m) -> str:
    return "no" if not m["collision"] else f"step {m['collision_step']} ({m['collision_wall']})"


def results_table(metrics_by_world) -> Table:
    """One row per world and controller."""
    rows = [{"world": w, **m} for w, d in metrics_by_world.items() for m in d["controllers"].values()]
    return Table([Column("world", align="left"), Column("controller", align="left"),
                  Column("collision", key=_collision_text, align="left"),
                  Column("min clearance (mm)", key="min_clearance_mm", fmt=lambda v: fmt(v, digits=0)),
                  Column("mean clearance (mm)", key="mean_clearance_mm", fmt=lambda v: fmt(v, digits=0)),
                  Column("target (mm)", key="clearance_target_mm", fmt=lambda v: fmt(v, digits=0)),
                  Column("frames below target", key="below_target_fraction", fmt=_pct),
                  Column("zone accuracy", key="zone_accuracy", fmt=_pct),
                  Column("turn agrees with oracle", key="oracle_agreement", fmt=_pct),
                  Column("mean abs turn error (deg)", key="mean_abs_turn_error_deg", fmt=lambda v: fmt(v, digits=1)),
                  Column("path (mm)", key="path_length_mm", fmt=lambda v: fmt(v, digits=0)),
                  Column("heading changes", key=lambda r: f"{r['heading_changes']} ({r['heading_change_total_deg']:.0f} deg)"),
                  Column("steps", key="steps"),
                  Column("wall time (s)", key="wall_time_s", fmt=lambda v: fmt(v, digits=1))], rows)


def confusion_table(m, caption) -> Table:
    """The 4x4 confusion matrix of one run's metrics: rows true zone, columns measured zone."""
    names = m["confusion_order"]
    rows = [{"true zone": names[i], **{names[j]: m["confusion"][i][j] for j in range(len(names))}}
            for i in range(len(names))]
    return Table([Column("true zone", align="left")] + [Column(f"measured {n}", key=n) for n in names], rows,
                 caption=caption)


def _n(v, digits=2) -> str:
    return fmt(v, digits=digits)


def _pct(v) -> str:
    return fmt(v, True)


def _signed_pct(v) -> str:
    return "n/a" if not math.isfinite(v) else f"{100.0 * v:+.0f} %"



def m_steering(d: dict) -> str:
    """The steering rule a world's runs used (``settings.steering`` of its metrics entry)."""
    return str(d["settings"].get("steering", ""))


def world_findings(name: str, world, d: dict) -> list:
    """Sentences on one world, every number from its runs (``d``: the world's entry of ``metrics.json``)."""
    out = []
    cm = d["controllers"]
    D = float(world.control.clearance_mm)
    for c in ("oracle", "vtc", "ttc"):
        if c not in cm:
            continue
        m = cm[c]
        what = {"oracle": "The oracle (true cues)", "vtc": "The VTC controller (measured IQM)",
                "ttc": "The TTC baseline (2/div)"}[c]
        if m["collision"]:
            out.append(f"{what} hit `{m['collision_wall']}` at step {m['collision_step']} of {world.control.steps}.")
        else:
            out.append(f"{what} did not collide: minimum clearance {m['min_clearance_mm']:.0f} mm, mean "
                       f"{m['mean_clearance_mm']:.0f} mm against the target {D:g} mm "
                       f"({_pct(m['below_target_fraction'])} of the frames below it).")
        sf = d.get("shortfall", {}).get(c)
        if sf:
            out.append(shortfall_sentence("" if not m["collision"] else what, world, sf))
        alt = d.get("oracle_alternative")
        if c == "oracle" and alt:
            a = alt["metrics"]
            out.append(f"With the other steering rule (`{alt['steering']}` instead of `{m_steering(d)}`) the oracle "
                       + (f"would hit `{a['collision_wall']}` at step {a['collision_step']}" if a["collision"] else
                          f"would keep a minimum clearance of {a['min_clearance_mm']:.0f} mm, mean "
                          f"{a['mean_clearance_mm']:.0f} mm ({_pct(a['below_target_fraction'])} of the frames below "
                          "the target)") + ".")
    first = next((sf for sf in d.get("shortfall", {}).values() if sf), None)
    if first:
        out.append(reach_sentence(first, world))
    if "vtc" in cm:
        e = d["cue_errors"]
        thr = e["threshold_per_s"]
        s = (f"Why the VTC controller acts as it does: over the {e['n_gain']} fixations whose true VTC lies between "
             f"{GAIN_BAND[0]:g} and {GAIN_BAND[1]:g} times the threshold ({thr:.3g} 1/s) the measured VTC is "
             f"{_n(e['gain'])} times the truth (least squares through the origin; the paper's claim is "
             f"{CLAIMED_GAIN:g}), and where "
             f"the true VTC is below {NOISE_BELOW:g} times the threshold it scatters by {_n(e['noise_per_s'], 3)} 1/s "
             f"({_n(e['noise_per_s'] / thr if math.isfinite(e['noise_per_s']) else math.nan)} times the threshold).")
        g = e["gain"]
        if math.isfinite(g) and 0 < g < CLAIMED_GAIN:
            s += (f" With that gain a point dead ahead at cruise speed reaches the threshold only at "
                  f"{e['effective_clearance_mm']:.0f} mm "
                  f"instead of {D:g} mm: the controller reacts late.")
        elif math.isfinite(g) and g <= 0:
            s += " The measured VTC does not follow the truth at all (no positive gain): the decisions are noise."
        out.append(s)
        out.append(f"Of {e['danger']} fixations in the danger zone (true VTC above the threshold) it measured "
                   f"{e['missed']} as SAFE (missed); of {e['safe']} SAFE ones it flagged {e['false_alarms']} "
                   f"(false alarms); where both the true and the measured VTC exceed the threshold the measured TVTC "
                   f"has the true sign in {_pct(e['tvtc_sign_agreement'])} of {e['n_tvtc']} cases. Its heading "
                   f"change agrees in sign with the oracle's on the same state in {_pct(cm['vtc']['oracle_agreement'])} "
                   f"of the steps; it turned in {cm['vtc']['turns_oracle_would_not_make']} steps where the oracle "
                   f"would have kept its heading (turns on measurement errors) and kept its heading in "
                   f"{cm['vtc']['oracle_turns_missed']} of the {cm['vtc']['oracle_turn_steps']} steps where the oracle "
                   f"would have turned.")
        walls = [(int(k), b) for k, b in e["by_wall"].items() if b["n_gain"] >= MIN_FIXATIONS
                 and math.isfinite(b["gain"])]
        if len(walls) > 1:
            walls.sort(key=lambda kb: kb[1]["gain"])
            parts = [f"`{world.walls[k].name}` ({world.walls[k].texture}, contrast {float(world.walls[k].contrast):g}) "
                     f"{_n(b['gain'])} ({b['n_gain']} fixations)" for k, b in walls]
            out.append("Gain per wall, lowest first: " + "; ".join(parts) + ".")
        bands = [b for b in e["by_incidence"] if b["n_gain"] >= MIN_FIXATIONS and math.isfinite(b["gain"])]
        if len(bands) > 1:
            out.append("Gain by incidence of the fixation ray on the wall (0 = head on, 90 = grazing): " + "; ".join(
                f"{b['band_deg'][0]:g}-{b['band_deg'][1]:g} deg {_n(b['gain'])} ({b['n_gain']} fixations)"
                for b in bands) + ".")
    if "ttc" in cm:
        te = d["ttc_errors"]
        out.append(f"The TTC baseline's 2/div on the same defocused views: median relative error "
                   f"{_pct(te['median_rel_err'])} against the fixated point's TTC -R/R_dot over {te['n']} fixations "
                   f"with a true TTC below {TTC_BAND:g} times its threshold ({te['threshold_s']:.3g} s), "
                   f"{_pct(te['negative_fraction'])} of them seen as receding; its zone accuracy against the point "
                   f"TTC's zones is {_pct(cm['ttc']['zone_accuracy'])}. Part of that error is the cue's, not the "
                   f"estimator's: on a wall slanted to the line of sight, with the observer moving across it, even an "
                   f"exact 2/div of the view measures 2 tau_p tau_w / (3 tau_w - tau_p) (tau_p the point's TTC, tau_w "
                   f"the eye's time to the wall's plane; 2/3 of tau_p on a wall parallel to the motion), whose median "
                   f"departure from the point's TTC over these fixations is {_signed_pct(te['model_median_rel_bias'])} "
                   f"({_pct(te['model_not_approaching'])} not approaching at all); an exact 2/div would have zone "
                   f"accuracy {_pct(te['exact_div_zone_accuracy'])}. Against that exact 2/div the estimator's median "
                   f"relative error is {_pct(te['median_rel_err_div'])} (over {te['n_div']}).")
    return out



def across_findings(a: dict) -> list:
    """Bullets across the worlds, from :func:`~vtcsuite.analysis.navigation_metrics.across_worlds`."""
    out = []
    for c in ("oracle", "vtc", "ttc"):
        if c not in a["controllers"]:
            continue
        hit, n = a["controllers"][c]["collided_in"], a["controllers"][c]["worlds"]
        out.append(f"- {c}: collided in {len(hit)} of {n} worlds" + (f" ({', '.join(hit)})" if hit else "") + ".")
    gains = a["gains"]
    if gains:
        out.append("- Gain of the measured VTC against the truth, per world (lowest first): "
                   + ", ".join(f"{w} {g:.2f}" for w, g in gains) + f"; the lowest is {gains[0][0]}, whose walls have "
                   f"contrast {a['lowest_gain_contrast']:g} at the least.")
    for t in a["contrast_twins"]:  # the same walls at two contrasts: what the contrast alone does
        out.append(f"- {t['world']} has the walls of {t['twin']} at contrast {t['contrast']:g} instead of "
                   f"{t['twin_contrast']:g}: the measured VTC's gain falls from {_n(t['twin_gain'])} to "
                   f"{_n(t['gain'])} and the VTC controller misses {t['missed']} of {t['danger']} danger fixations "
                   f"(against {t['twin_missed']} of {t['twin_danger']}). The rendered radiance and its Monte Carlo "
                   f"noise scale with the contrast, which the IQM's relative rate does not see; the additive sensor "
                   f"noise (render.noise_std = {t['noise_std']:g}, the same in both) does not: it adds "
                   "dissimilarity that does not change with the range and is a larger part of the IQM at low "
                   "contrast, so the IQM's relative rate, the measured VTC, shrinks toward zero.")
    for f in a["incidence_falls"]:
        first, last = f["first"], f["last"]
        out.append(f"- {f['world']}: the gain falls from {_n(first['gain'])} for fixations seen within "
                   f"{first['band_deg'][1]:g} deg of the wall's normal to {_n(last['gain'])} at "
                   f"{last['band_deg'][0]:g}-{last['band_deg'][1]:g} deg (a likely reason, not tested here: on "
                   "a wall seen obliquely the window holds a range of depths and blurs, and the fixated point's "
                   "range is only one of them).")
    return out


def _pct_range(r) -> str:
    lo, hi = (fmt(v, True) for v in r)
    return lo if lo == hi else f"{lo.removesuffix(' %')}-{hi}"


def _mm_range(r) -> str:
    lo, hi = (fmt(v, digits=0) for v in r)
    return f"{lo} mm" if lo == hi else f"{lo}-{hi} mm"


def key_results(a: dict, ctx=None) -> list:
    """The report's key results, from :func:`~vtcsuite.analysis.navigation_metrics.across_worlds`: per
    controller (VTC, TTC, oracle) the collision-free worlds with the Clopper-Pearson interval of that rate,
    the minimum clearance and zone accuracy over the worlds and the danger fixations measured SAFE; the
    measured VTC's gain against the claim; the first contrast twin."""
    out = []
    for c, s in a["controllers"].items():
        r = s["collision_free"]
        free = r["k"] == r["n"]
        text = (f"{CONTROLLER_NAMES[c].removeprefix('The ')}: no collision in {r['k']} of {r['n']} worlds "
                f"({fmt(r['confidence'], True)} {INTERVAL_NAMES.get(r['method'], r['method'])} interval of the "
                f"collision-free rate: {_pct_range((r['lo'], r['hi']))}); minimum clearance {_mm_range(s['min_clearance_mm'])} against the target "
                + " / ".join(f"{t:g}" for t in s["clearance_target_mm"]) + " mm; zone accuracy "
                f"{_pct_range(s['zone_accuracy'])}; {s['missed']} of {s['danger']} danger fixations measured SAFE")
        out.append(KeyResult(text, "collision-free" if free else f"collided in {r['n'] - r['k']} of {r['n']}"))
    gains = a["gains"]
    if gains:
        (wl, gl), (wh, gh) = gains[0], gains[-1]
        text = (f"measured VTC / true VTC (the gain; the paper's claim: {a['claimed_gain']:g}): {gl:.2f} ({wl}) "
                f"to {gh:.2f} ({wh})")
        out.append(KeyResult(text, f"below the claim in {a['below_claim']} of {len(gains)} worlds"))
    for t in a["contrast_twins"][:1]:
        text = (f"{t['world']} (wall contrast {t['contrast']:g}) against {t['twin']} (contrast {t['twin_contrast']:g}): "
                f"gain {_n(t['twin_gain'])} -> {_n(t['gain'])}, danger fixations missed {t['twin_missed']} of "
                f"{t['twin_danger']} -> {t['missed']} of {t['danger']}")
        if not (math.isfinite(t["gain"]) and math.isfinite(t["twin_gain"])):
            verdict = "no gain measured"
        else:
            verdict = "low contrast lowers the gain" if t["gain"] < t["twin_gain"] else "contrast does not lower the gain"
        out.append(KeyResult(text, verdict))
    return out


def intro_blocks(results: dict, ctx: NavigationContext) -> list:
    """The made-by line: the command, the profile's camera and sampling, the worlds and controllers, the
    wall time of the runs and where they are."""
    cfg, timing = results["config"], results["timing"]
    s0 = next(iter(results["worlds"].values()))["settings"]
    return [(f"Made by `{cfg['made_by']}` ({cfg['profile']} profile: {s0['width_px']} x {s0['height_px']} px, "
            f"{s0['spp']} spp Mitsuba thin lens, aperture radius {s0['aperture_radius_mm']:g} mm, R0 {s0['R0_mm']:g} mm; "
            f"{s0['frames_per_step'] + 1} frames per fixation per control step of {s0['frames_per_step']} x "
            f"{s0['dt_s']:g} s; {len(s0['directions_deg'])} fixation directions "
            f"{', '.join(f'{d:+g}' for d in s0['directions_deg'])} deg). {len(results['worlds'])} worlds x "
            f"{len(cfg['controllers'])} controllers in {timing['total_s']:.0f} s wall time on this machine; runs in "
            f"`{ctx.data_dir}/WORLD/CONTROLLER/`.")]


def method_blocks(config: dict, ctx: NavigationContext) -> list:
    """How the runs were made: the loop, the three controllers, collision, zone accuracy and agreement
    (the steering rules and the body radius from the first world's spec)."""
    world = next(iter(ctx.specs.values()))
    return [
        ("Saccade and fixate (Section 4.2, Figure 5): at each control step the rig fixates the first wall point "
         "along each body-relative direction, the observer moves straight for one step while each camera keeps its "
         "point on the optical axis, and the controller decides at the step's last frame. `vtc`: the IQM (Eq. 3) of "
         "the central window of each fixation's rendered frames, debiased (each frame is two half-budget renders of "
         "one exposure: 2 IQM(mean) - mean of the halves' IQMs removes the Monte Carlo inflation and keeps the "
         f"sensor noise's), VTC = slope of {config['derivative']['of']} (a line through the step's "
         f"frames), TVTC = curvature of {config['derivative']['of']} (a quadratic), then the Figure 5 decision "
         f"(steering rule `{controller_params(world).steering}`: see docs/navigation.md). `oracle`: the same decision "
         "on the true cues (Eqs. 1-2 from the exact range, range rate and acceleration of the fixated point). `ttc`: "
         "the time-to-collision baseline of seed 001, 2/div of the affine flow between the step's first and last "
         "frames (the same defocused renders and seeds: brightness constancy ignores the change of defocus, and a "
         "slanted wall biases the divergence), then the same decision structure on the TTC (steering rule "
         f"`{ttc_params(world).steering}`, the VTC controller's). Collision: the body (radius "
         f"{float(world.observer.body_radius_mm):g} mm) touches a wall; the run stops there. Zone accuracy: measured "
         "against true zones per fixation (for `ttc`, against the zones its own rule gives the true TTC); agreement: "
         "the sign of the heading change (left, none, right) against the oracle's decision on the same state."),
    ]


# -- the sections --------------------------------------------------------------------------------------------


def _config(inputs, ctx: NavigationContext, results) -> dict:
    return {"made_by": ctx.made_by, "profile": ctx.profile, "overrides": dict(ctx.overrides),
            "controllers": list(ctx.controllers), "derivative": dict(DERIVATIVE), "gain_band": list(GAIN_BAND),
            "noise_below": NOISE_BELOW, "ttc_band": TTC_BAND}


def _worlds(inputs: NavigationInputs, ctx: NavigationContext, results) -> dict:
    return {name: world_entry(spec, inputs.runs[name], oracle_alternative=inputs.oracle_alternative.get(name))
            for name, spec in ctx.specs.items()}


def _timing(inputs: NavigationInputs, ctx, results) -> dict:
    return {"total_s": float(inputs.run_time_s),
            "per_world_s": {w: sum(m["wall_time_s"] for m in d["controllers"].values())
                            for w, d in results["worlds"].items()}}


def _figures_result(inputs: NavigationInputs, ctx, results) -> dict:
    return {"worlds": results["worlds"], "across": results["across"], "runs": inputs.runs}


def _write_figures(r: dict, ctx: NavigationContext, out_dir: Path) -> None:
    save_figure(summary_figure(r["worlds"], r["across"]), out_dir / SUMMARY_FIGURE, dpi=DPI)
    for name, runs in r["runs"].items():
        save_figure(world_figure(ctx.specs[name], runs), out_dir / f"{name}_paths.png", dpi=DPI)
        if "vtc" in runs:
            save_figure(cues_figure(runs["vtc"]), out_dir / f"{name}_cues.png", dpi=DPI)


def _figure_blocks(r: dict, ctx) -> list:
    out = []
    for name, runs in r["runs"].items():
        out += [f"### {name}", FigureRef(f"{name}_paths.png", f"{name}: top-down paths and zones")]
        if "vtc" in runs:
            out.append(FigureRef(f"{name}_cues.png", f"{name}: measured against true VTC and TVTC"))
        out.append([])
    return out


def _results_blocks(worlds: dict, ctx) -> list:
    return [results_table(worlds)]


def _confusion_blocks(worlds: dict, ctx) -> list:
    out = []
    for name, d in worlds.items():
        out.append(f"### {name}")
        for c in ("vtc", "ttc"):
            if c in d["controllers"]:
                what = "true VTC zone" if c == "vtc" else "zone of the true TTC"
                out.append(confusion_table(d["controllers"][c], f"{c}: fixations by {what} (rows) and measured "
                                           "zone (columns)"))
    return out


def _timing_blocks(t: dict, ctx) -> list:
    rows = [{"world": w, "s": s} for w, s in t["per_world_s"].items()]
    return [Table([Column("world", align="left"),
                   Column("wall time of its runs (s)", key="s", fmt=lambda v: fmt(v, digits=1))], rows,
                  caption=f"All runs, the oracle's alternative steering included: {t['total_s']:.0f} s.")]


def _world_section(name: str) -> ReportSection:
    def compute(inputs, ctx, results):
        return results["worlds"][name]

    def fmt_world(d, ctx):
        world = ctx.specs[name]
        return [f"{world.description} (`{Path(world.source).name}`).", "", " ".join(world_findings(name, world, d))]

    return ReportSection(key=name, title=f"{name}: findings", compute=compute, format=fmt_world, metrics=None,
                         collapsed=True)


def definition(worlds=WORLDS) -> ReportDefinition:
    """The report's sections for ``worlds`` (one collapsed section of findings per world)."""
    worlds = tuple(worlds)
    sections = (
        ReportSection(key="config", title="How the runs were made", compute=_config, format=method_blocks,
                      metrics=ALL, collapsed=True),
        ReportSection(key="worlds", title="Results per world and controller", compute=_worlds,
                      format=_results_blocks, metrics=ALL),
        ReportSection(key="across", title="Across the worlds", compute=lambda i, c, r: across_worlds(r["worlds"]),
                      format=lambda a, c: across_findings(a), metrics=ALL, key_results=key_results),
        ReportSection(key="figures", title="Paths and cues per world", compute=_figures_result,
                      format=_figure_blocks, metrics=None, figures=_write_figures),
        ReportSection(key="confusion", title="Zone confusion per world", compute=lambda i, c, r: r["worlds"],
                      format=_confusion_blocks, metrics=None),
        ReportSection(key="timing", title="Wall time", compute=_timing, format=_timing_blocks, metrics=ALL),
        *(_world_section(w) for w in worlds),
    )
    order = ("figures", "worlds", "confusion", "timing", "across", "config", *worlds)
    return ReportDefinition(name="navigation", title="Closed-loop local navigation on the VTC and TVTC",
                            sections=sections, order=order, summary_figure=SUMMARY_FIGURE,
                            summary_alt="minimum clearance per world and controller against the target, and the "
                                        "measured VTC's gain against the claim")


#: The report over the built-in worlds.
DEFINITION = definition(WORLDS)


# -- running it -----------------------------------------------------------------------------------------------


def run_all(specs: dict, controllers, overrides: dict, *, workers: int, progress: bool) -> NavigationInputs:
    """Every run of the report: the rendering controllers in ``workers`` processes
    (:func:`~vtcsuite.experiments.navigation.rendering_runs`), the oracle here, and the oracle under the
    steering rule it does not use by default."""
    t0 = time.perf_counter()
    rendered = rendering_runs(list(specs), list(controllers), overrides, workers=workers, progress=progress)
    runs, alt = {}, {}
    for name, world in specs.items():
        runs[name] = {c: rendered[(name, c)] if (name, c) in rendered else run_world(world, c, progress=False)
                      for c in controllers}
        if "oracle" in runs[name]:  # the oracle under the other steering rule: what the default was chosen against
            other = next(st for st in STEERING if st != runs[name]["oracle"].settings["steering"])
            alt[name] = run_world(world, "oracle", progress=False, steering=other)
    return NavigationInputs(runs=runs, oracle_alternative=alt, run_time_s=time.perf_counter() - t0)


def write_navigation_report(out_dir="reports/navigation", *, worlds=WORLDS, quick=True,
                            data_dir="out/navigation", controllers=CONTROLLERS, progress=False,
                            overrides=None, workers: int | None = None) -> Path:
    """Run every world of ``worlds`` with every controller, write the runs (``data_dir/WORLD/CONTROLLER/``:
    ``run.json``, ``path.csv``) and the report into ``out_dir``: ``README.md``, ``index.html``,
    ``report.json``, ``metrics.json``, ``results.csv``, the summary figure, ``WORLD_paths.png`` and
    ``WORLD_cues.png`` per world. ``quick``: the profile of :data:`PROFILES` (``quick`` or ``full``);
    ``overrides``: extra overrides for every world (tests). ``workers``: processes for the rendering runs
    (default: one per core, at most 2 here); the runs and the report do not depend on it. Returns the path
    of ``README.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    profile = "quick" if quick else "full"
    ov = {**PROFILES[profile], **(overrides or {})}
    specs = {}
    for name in worlds:
        world = load_world_spec(name)
        specs[name] = world.with_overrides(ov) if ov else world
    made_by = f"vtcsuite navigation-report --out {out_dir}" + ("" if quick else " --full")
    ctx = NavigationContext(specs=specs, controllers=tuple(controllers), profile=profile, overrides=ov,
                            made_by=made_by, data_dir=str(data_dir))
    n_workers = max(1, min(os.cpu_count() or 1, 2)) if workers is None else int(workers)
    inputs = run_all(specs, controllers, ov, workers=n_workers, progress=progress)
    for name, runs in inputs.runs.items():
        for c, run in runs.items():
            write_run(run, Path(data_dir) / name / c)
    defn = DEFINITION if tuple(worlds) == WORLDS else definition(worlds)
    results = defn.compute(inputs, ctx, out_dir=out)
    results_table(results["worlds"]).to_csv(out / "results.csv", keys=RESULT_KEYS)
    write_metrics(out / "metrics.json", defn.metrics(results))
    report = defn.report(results, ctx, intro=intro_blocks(results, ctx))
    return write_report(defn, report, out, markdown_name="README.md", command=made_by)
