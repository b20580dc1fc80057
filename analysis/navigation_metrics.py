r"""Metrics of closed-loop navigation runs (:mod:`vtcsuite.experiments.navigation`): pure functions of a
run's records and its world spec, no files, no rendering.

- :func:`run_metrics`: collision, clearance against the target, the zone confusion matrix, agreement
  of the heading changes with the oracle's on the same state.
- :func:`cue_errors`: the measured VTC against the truth (a gain through the origin over a band of true
  VTCs, the noise where the true VTC is small, missed danger fixations and false alarms, per wall and
  per incidence band).
- :func:`ttc_errors`: the TTC baseline's 2/div against the point's TTC and against an exact 2/div.
- :func:`clearance_shortfall`: where and why a run's minimum clearance fell below the target.
- :func:`world_entry` (one world's entry of the report's ``metrics.json``) and :func:`across_worlds`
  (the comparisons across worlds: collision-free runs with their binomial intervals, gains, the
  contrast twin, the incidence trend).

A run is any object with the attributes of :class:`vtcsuite.experiments.navigation.NavigationRun`
(``steps`` of step records with their fixation records, ``settings``, ``collision``, ``wall_time_s``,
``path_xy_mm()``). Lengths in mm, times in s, angles in degrees (+ = left).
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.analysis import cues
from vtcsuite.analysis.navigation import Zone, classify_ttc, clearance_for_vtc_threshold, lateral_reach_mm
from vtcsuite.analysis.plan_geometry import (
    nearest_point_on_segment,
    point_segment_distance_mm,
    segment_distance_mm,
    wrap_deg,
)
from vtcsuite.analysis.stats import binomial_rate

__all__ = [
    "CLAIMED_GAIN",
    "GAIN_BAND",
    "HEADING_EPS_DEG",
    "INCIDENCE_BANDS_DEG",
    "MIN_FIXATIONS",
    "NOISE_BELOW",
    "SHORTFALL_SAMPLES",
    "SUMMARY_CONTROLLERS",
    "TTC_BAND",
    "ZONE_ORDER",
    "across_worlds",
    "clearance_shortfall",
    "confusion_matrix",
    "cue_errors",
    "gain_through_origin",
    "run_metrics",
    "ttc_errors",
    "turn_class",
    "wall_segments",
    "world_entry",
]

#: Zone order of the confusion matrix rows (true) and columns (measured).
ZONE_ORDER = (Zone.UNDEFINED, Zone.SAFE, Zone.PASSING, Zone.THREAT)
#: A heading change smaller than this (deg) counts as none (decisions are exact zeros when nothing threatens).
HEADING_EPS_DEG = 1e-9


def confusion_matrix(true_zones, measured_zones) -> np.ndarray:
    """4x4 counts, rows the true zone and columns the measured one, in :data:`ZONE_ORDER`
    (UNDEFINED, SAFE, PASSING, THREAT)."""
    idx = {int(z): k for k, z in enumerate(ZONE_ORDER)}
    m = np.zeros((len(ZONE_ORDER), len(ZONE_ORDER)), int)
    for a, b in zip(true_zones, measured_zones):
        m[idx[int(a)], idx[int(b)]] += 1
    return m



def turn_class(t) -> int:
    """-1 (right), 0 (none: ``|t| <= HEADING_EPS_DEG``) or +1 (left) for a heading change ``t`` (deg)."""
    return 0 if abs(t) <= HEADING_EPS_DEG else (1 if t > 0 else -1)


def run_metrics(run) -> dict:
    """Metrics of one run (plain numbers; NaN where a quantity does not exist).

    ``collision`` and ``collision_step``; ``min_clearance_mm`` (the exact minimum plan distance to any
    wall along the driven path), ``mean_clearance_mm`` (mean over the frames reached, each step's
    first frame counted once: the start, then frames 1..K of every step), ``clearance_target_mm``,
    ``below_target_fraction`` (of those frames); ``confusion`` (:func:`confusion_matrix` over every
    fixation of every decided step) and ``zone_accuracy`` (its trace over its total);
    ``oracle_agreement``: the fraction of decided steps whose heading change has the oracle's sign
    (left / none / right, :data:`HEADING_EPS_DEG`) on the same state, ``mean_abs_turn_error_deg``
    against the oracle, ``turns_oracle_would_not_make`` (a turn where the oracle keeps its heading),
    ``oracle_turns_missed`` (the heading kept where the oracle turns) of ``oracle_turn_steps``; ``path_length_mm``; ``heading_changes`` (decided steps with a turn) and
    ``heading_change_total_deg`` (sum of |turn|); ``steps`` driven, ``wall_time_s``, ``render_s``.
    """
    steps = run.steps
    decided = [s for s in steps if s.turn_deg is not None]
    fd = []
    for k, s in enumerate(steps):
        fd.extend(s.frame_distances_mm if k == 0 else s.frame_distances_mm[1:])
    fd = np.asarray(fd, float)
    target = float(run.settings["clearance_mm"])
    zt = [f.zone_true for s in decided for f in s.fixations]
    zm = [f.zone for s in decided for f in s.fixations]
    conf = confusion_matrix(zt, zm)
    agree = [turn_class(s.turn_deg) == turn_class(s.oracle_turn_deg) for s in decided]
    own = [turn_class(s.turn_deg) != 0 and turn_class(s.oracle_turn_deg) == 0 for s in decided]
    missed = [turn_class(s.turn_deg) == 0 and turn_class(s.oracle_turn_deg) != 0 for s in decided]
    terr = [abs(s.turn_deg - s.oracle_turn_deg) for s in decided]
    path = run.path_xy_mm()
    turns = [abs(s.turn_deg) for s in decided]
    return {
        "world": run.world, "controller": run.controller,
        "collision": run.collision is not None,
        "collision_step": None if run.collision is None else int(run.collision["step"]),
        "collision_wall": None if run.collision is None else run.collision["wall"],
        "steps": len(steps), "decided_steps": len(decided),
        "min_clearance_mm": float(min(s.min_distance_mm for s in steps)) if steps else math.nan,
        "mean_clearance_mm": float(np.mean(fd)) if fd.size else math.nan,
        "clearance_target_mm": target,
        "below_target_fraction": float(np.mean(fd < target)) if fd.size else math.nan,
        "confusion": conf.tolist(),
        "confusion_order": [z.name for z in ZONE_ORDER],
        "zone_accuracy": float(np.trace(conf) / conf.sum()) if conf.sum() else math.nan,
        "oracle_agreement": float(np.mean(agree)) if agree else math.nan,
        "turns_oracle_would_not_make": int(sum(own)), "oracle_turns_missed": int(sum(missed)),
        "oracle_turn_steps": int(sum(turn_class(s.oracle_turn_deg) != 0 for s in decided)),
        "mean_abs_turn_error_deg": float(np.mean(terr)) if terr else math.nan,
        "path_length_mm": float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0,
        "heading_changes": int(sum(t > HEADING_EPS_DEG for t in turns)),
        "heading_change_total_deg": float(sum(turns)),
        "wall_time_s": float(run.wall_time_s),
        "render_s": float(sum(s.render_s for s in steps)),
    }


#: True-VTC band, in units of the VTC threshold, over which the measured VTC's gain is fitted.
GAIN_BAND = (0.5, 4.0)
#: Below this fraction of the threshold the true VTC is "small": the measured VTC's spread there is its noise.
NOISE_BELOW = 0.5
#: A gain per wall or per incidence band is stated only over at least this many fixations.
MIN_FIXATIONS = 5
#: Incidence bands (deg between the fixation ray and the wall's normal; 90 = grazing) for the gain by incidence.
INCIDENCE_BANDS_DEG = ((0.0, 30.0), (30.0, 60.0), (60.0, 90.0))


def gain_through_origin(true, meas) -> float:
    """Least-squares gain through the origin, ``sum(m t) / sum(t^2)`` (1: the paper's claim); NaN for no samples."""
    t, m = np.asarray(true, float), np.asarray(meas, float)
    return float(np.sum(m * t) / np.sum(t * t)) if t.size else math.nan


def cue_errors(run) -> dict:
    """How the measured VTC of a ``"vtc"`` run compares with the truth, over every fixation with a point.

    ``gain``: :func:`gain_through_origin` of measured against true VTC where the true VTC lies in :data:`GAIN_BAND`
    times the threshold; ``noise_per_s``: the standard deviation of measured minus true where the true
    VTC is below :data:`NOISE_BELOW` times the threshold; ``missed``/``danger``: fixations whose true
    zone is PASSING or THREAT measured SAFE, of all such; ``false_alarms``/``safe``: true SAFE measured
    PASSING or THREAT; ``tvtc_sign_agreement``: where both VTCs exceed the threshold, the fraction
    whose measured TVTC has the true one's sign; ``by_wall`` and ``by_incidence`` (bands of
    :data:`INCIDENCE_BANDS_DEG`): the gain, the noise and the counts per wall / band.
    """
    thr = float(run.settings["vtc_threshold_per_s"])
    fx = [f for s in run.steps for f in s.fixations if f.point_mm is not None and math.isfinite(f.vtc_true_per_s)]
    t = np.array([f.vtc_true_per_s for f in fx], float)
    m = np.array([f.vtc_per_s for f in fx], float)
    ok = np.isfinite(m)

    def stats(sel):
        band = sel & ok & (t >= GAIN_BAND[0] * thr) & (t <= GAIN_BAND[1] * thr)
        small = sel & ok & (t < NOISE_BELOW * thr)
        return {"gain": gain_through_origin(t[band], m[band]), "n_gain": int(band.sum()),
                "noise_per_s": float(np.std(m[small] - t[small])) if small.sum() > 1 else math.nan,
                "n_noise": int(small.sum()), "n": int(sel.sum())}

    allsel = np.ones(t.size, bool)
    out = stats(allsel)
    zt = np.array([f.zone_true for f in fx], int)
    zm = np.array([f.zone for f in fx], int)
    danger = np.isin(zt, (int(Zone.PASSING), int(Zone.THREAT)))
    safe = zt == int(Zone.SAFE)
    out.update(missed=int(np.sum(danger & (zm == int(Zone.SAFE)))), danger=int(danger.sum()),
               false_alarms=int(np.sum(safe & np.isin(zm, (int(Zone.PASSING), int(Zone.THREAT))))),
               safe=int(safe.sum()))
    both = ok & (t > thr) & (m > thr)
    at = np.array([f.tvtc_true_per_s2 for f in fx], float)
    am = np.array([f.tvtc_per_s2 for f in fx], float)
    both &= np.isfinite(at) & np.isfinite(am)
    out["tvtc_sign_agreement"] = float(np.mean(np.sign(at[both]) == np.sign(am[both]))) if both.any() else math.nan
    out["n_tvtc"] = int(both.sum())
    wall = np.array([f.wall_index for f in fx], int)
    out["by_wall"] = {str(k): stats(wall == k) for k in sorted(set(wall.tolist()))}
    inc = np.array([f.incidence_deg for f in fx], float)
    out["by_incidence"] = [{"band_deg": list(b), **stats((inc >= b[0]) & (inc < b[1] if b[1] < 90 else inc <= b[1]))}
                           for b in INCIDENCE_BANDS_DEG]
    out["threshold_per_s"] = thr
    return out


#: TTC errors are summarised over fixations whose true TTC is positive and below this many TTC thresholds.
TTC_BAND = 4.0


def ttc_errors(run) -> dict:
    """The TTC baseline's errors over the fixations of a run whose true (point) TTC ``tau_p = -R/R_dot`` lies in
    ``(0, TTC_BAND x threshold]`` and whose measured TTC is finite (``n``).

    ``median_rel_err``: median ``|TTC_m - tau_p| / tau_p`` (the cue's error as the decision reads it);
    ``negative_fraction``: of those, measured as receding; ``median_rel_err_div``: median
    ``|TTC_m - tau_div| / tau_div`` against what an exact 2/div of the view gives (``ttc_div_true_s``,
    :func:`~vtcsuite.analysis.navigation.fixated_divergence_ttc_s`), over the ``n_div`` of them with a positive
    finite ``tau_div``: the estimator's own error (defocus, noise, the finite frame pair);
    ``model_median_rel_bias``: median of ``(tau_div - tau_p) / tau_p`` over the same (signed: negative, an
    exact 2/div reads the point sooner than it is), and ``model_not_approaching``: the fraction of the ``n``
    where ``tau_div`` is not positive and finite. ``exact_div_zone_accuracy``: over every fixation of the
    decided steps (those of the confusion matrix), the fraction whose zone from ``tau_div``
    (:func:`~vtcsuite.analysis.navigation.classify_ttc`; no point: SAFE) equals the zone of ``tau_p`` (the
    ``zone_true``): the most an exact 2/div could reach. Works on any run (the truths are recorded for every
    controller); the measured errors need a ``"ttc"`` run.
    """
    thr = float(run.settings["ttc_threshold_s"])
    fx = [f for s in run.steps for f in s.fixations if f.point_mm is not None and 0 < f.ttc_true_s <= TTC_BAND * thr]
    t = np.array([f.ttc_true_s for f in fx], float)
    m = np.array([f.ttc_s for f in fx], float)
    q = np.array([f.ttc_div_true_s for f in fx], float)
    ok = np.isfinite(m)
    okd = ok & np.isfinite(q) & (q > 0)
    decided = [f for s in run.steps if s.turn_deg is not None for f in s.fixations]
    zdiv = [int(Zone.SAFE) if f.point_mm is None else int(classify_ttc(f.ttc_div_true_s, thr)) for f in decided]
    # a NaN tau_div (the ray in the wall's plane) classifies UNDEFINED: an exact 2/div has no value there
    agree = [a == f.zone_true for a, f in zip(zdiv, decided)]
    return {"median_rel_err": float(np.median(np.abs(m[ok] - t[ok]) / t[ok])) if ok.any() else math.nan,
            "negative_fraction": float(np.mean(m[ok] < 0)) if ok.any() else math.nan, "n": int(ok.sum()),
            "median_rel_err_div": float(np.median(np.abs(m[okd] - q[okd]) / q[okd])) if okd.any() else math.nan,
            "n_div": int(okd.sum()),
            "model_median_rel_bias": float(np.median((q[okd] - t[okd]) / t[okd])) if okd.any() else math.nan,
            "model_not_approaching": float(np.mean(~(np.isfinite(q[ok]) & (q[ok] > 0)))) if ok.any() else math.nan,
            "exact_div_zone_accuracy": float(np.mean(agree)) if agree else math.nan,
            "threshold_s": thr}


#: Samples along a step's straight segment used to locate where its minimum wall distance was reached.
SHORTFALL_SAMPLES = 401


def wall_segments(world) -> list:
    """``[(start, end, name)]`` of every wall of a world spec, in plan (mm)."""
    return [(seg[0], seg[1], str(w.name)) for seg, w in zip(world.segments, world.walls)]


def clearance_shortfall(world, run) -> dict | None:
    """Where and why a run's minimum clearance fell below ``control.clearance_mm`` (None when it did not).

    The step ``k`` whose straight segment came nearest a wall, the wall, the point of the path where
    that happened (:data:`SHORTFALL_SAMPLES` samples along the segment), and the nearest wall point's
    bearing from the heading there (deg, + = left), its range and its true VTC (Eq. 1 with
    ``R_dot = -v cos(bearing)``), and whether that bearing lies within the rig's directions. Then the
    decision that set the heading driven in step ``k`` (the one made at the end of step ``k - 1``; none
    for ``k = 0``): its turn, target direction and reason, and each fixation then in the danger zone
    or UNDEFINED (``threats``): body-relative direction, wall, zone, true range ``R`` and, on the
    heading after the decision, the point's bearing ``phi`` and straight-line miss distance
    ``R |sin phi|`` (``None`` when the point is already abeam or behind, ``|phi| >= 90 deg``);
    ``last_step`` and ``falling_at_end``: the minimum is the run's last step and the distance was still
    falling at its last frame (the run ended before the closest approach).
    Also the danger zone's lateral reach (:func:`lateral_reach_mm`) at the cruise speed, along the
    rig's outermost direction and its maximum over all directions.
    """
    D = float(world.control.clearance_mm)
    steps = run.steps
    if not steps:
        return None
    k = int(np.argmin([s.min_distance_mm for s in steps]))
    sk = steps[k]
    if not sk.min_distance_mm < D:
        return None
    walls = wall_segments(world)
    p0, p1 = np.array([sk.x_mm, sk.y_mm]), np.array([sk.end_x_mm, sk.end_y_mm])
    iw = int(np.argmin([segment_distance_mm(p0, p1, a, b) for a, b, _ in walls]))
    a, b = walls[iw][0], walls[iw][1]
    fr = np.linspace(0.0, 1.0, SHORTFALL_SAMPLES)
    pts = p0[None, :] + fr[:, None] * (p1 - p0)[None, :]
    j = int(np.argmin([point_segment_distance_mm(q, a, b) for q in pts]))
    q = pts[j]
    near = nearest_point_on_segment(q, a, b)
    Rn = float(np.hypot(*(near - q)))
    bearing = wrap_deg(math.degrees(math.atan2(near[1] - q[1], near[0] - q[0])) - sk.heading_deg)
    R0, v = float(world.camera.focus_distance_mm), float(sk.speed_mm_s)
    vtc_near = float(cues.vtc(Rn, -v * math.cos(math.radians(bearing)), R0)) if Rn > R0 else math.nan
    dirs = [float(d) for d in run.settings["directions_deg"]]
    thr = float(run.settings["vtc_threshold_per_s"])
    vc = float(run.settings["cruise_speed_mm_s"])
    outer = max(abs(d) for d in dirs)
    grid = np.linspace(0.0, 89.9, 900)
    reach = lateral_reach_mm(thr, grid, R0, vc)
    out = {"step": sk.step, "t_s": float(sk.t_s + fr[j] * float(run.settings["frames_per_step"])
                                          * float(run.settings["dt_s"])), "min_mm": float(sk.min_distance_mm),
           "wall": walls[iw][2], "wall_index": iw, "at_mm": [float(q[0]), float(q[1])],
           "heading_deg": float(sk.heading_deg), "speed_mm_s": v, "nearest_point_mm": [float(near[0]), float(near[1])],
           "nearest_range_mm": Rn, "nearest_bearing_deg": bearing, "nearest_vtc_per_s": vtc_near,
           "nearest_in_rig": bool(min(dirs) <= bearing <= max(dirs)), "rig_deg": [min(dirs), max(dirs)],
           "vtc_threshold_per_s": thr, "reach_outer_mm": float(lateral_reach_mm(thr, outer, R0, vc)),
           "reach_outer_deg": outer, "reach_max_mm": float(np.nanmax(reach)),
           "reach_max_deg": float(grid[int(np.nanargmax(reach))]), "decision": None,
           "last_step": k == len(steps) - 1,
           "falling_at_end": bool(len(sk.frame_distances_mm) > 1
                                  and sk.frame_distances_mm[-1] < sk.frame_distances_mm[-2])}
    if k > 0 and steps[k - 1].turn_deg is not None:
        sd = steps[k - 1]
        new_h = sd.heading_deg + float(sd.turn_deg)
        e = np.array([sd.end_x_mm, sd.end_y_mm])
        threats = []
        for f in sd.fixations:
            if f.point_mm is None or f.zone not in (int(Zone.THREAT), int(Zone.PASSING), int(Zone.UNDEFINED)):
                continue
            P = np.asarray(f.point_mm, float)
            R = float(np.hypot(*(P - e)))
            phi = wrap_deg(math.degrees(math.atan2(P[1] - e[1], P[0] - e[0])) - new_h)
            threats.append({"direction_deg": f.direction_deg, "wall": walls[f.wall_index][2] if f.wall_index >= 0 else None,
                            "zone": Zone(f.zone).name, "R_mm": R, "phi_deg": phi,
                            "miss_mm": R * abs(math.sin(math.radians(phi))) if abs(phi) < 90 else None})
        tgt = sd.fixations[sd.target_index].direction_deg if 0 <= sd.target_index < len(sd.fixations) else None
        out["decision"] = {"step": sd.step, "turn_deg": float(sd.turn_deg), "target_direction_deg": tgt,
                           "reason": sd.reason, "threats": threats}
    return out


#: The gain of the measured VTC against the truth that the paper's claim implies (``(dIQM/dt)/IQM ~= VTC``).
CLAIMED_GAIN = 1.0
#: The controllers summarised across the worlds, in the order of the report.
SUMMARY_CONTROLLERS = ("vtc", "ttc", "oracle")


def world_entry(world, runs: dict, *, oracle_alternative=None) -> dict:
    """One world's entry of the report's ``metrics.json``: the spec's source and description, the first
    run's settings, :func:`run_metrics` and :func:`clearance_shortfall` per controller (``runs``:
    controller -> run, in the report's order), the least wall contrast, the wall segments; with
    ``oracle_alternative`` (the oracle under the other steering rule) its metrics; :func:`cue_errors` of
    the ``"vtc"`` run (with ``effective_clearance_mm``: the range at which a point dead ahead at cruise speed
    reaches the threshold with the measured gain, NaN unless ``0 < gain <`` :data:`CLAIMED_GAIN`) and
    :func:`ttc_errors` of the ``"ttc"`` run where they ran."""
    d = {"source": world.source, "description": world.description, "settings": next(iter(runs.values())).settings,
         "controllers": {c: run_metrics(r) for c, r in runs.items()},
         "min_contrast": min(float(w.contrast) for w in world.walls), "segments_mm": world.segments.tolist()}
    d["shortfall"] = {c: clearance_shortfall(world, r) for c, r in runs.items()}
    if oracle_alternative is not None:
        d["oracle_alternative"] = {"steering": oracle_alternative.settings["steering"],
                                   "metrics": run_metrics(oracle_alternative)}
    if "vtc" in runs:
        e = d["cue_errors"] = cue_errors(runs["vtc"])
        g = e["gain"]
        # with a gain below the claim a point dead ahead at cruise speed reaches the threshold only nearer
        e["effective_clearance_mm"] = (clearance_for_vtc_threshold(e["threshold_per_s"] / g,
                                                                   float(world.camera.focus_distance_mm),
                                                                   float(world.observer.speed_mm_s))
                                       if math.isfinite(g) and 0 < g < CLAIMED_GAIN else math.nan)
    if "ttc" in runs:
        d["ttc_errors"] = ttc_errors(runs["ttc"])
    return d


def _danger_counts(m: dict) -> tuple[int, int]:
    """``(missed, danger)`` of one run's confusion matrix: fixations whose true zone is PASSING or THREAT, and
    those of them measured SAFE."""
    names = list(m["confusion_order"])
    conf = np.asarray(m["confusion"], int)
    rows = [names.index(Zone.PASSING.name), names.index(Zone.THREAT.name)]
    return int(conf[rows, names.index(Zone.SAFE.name)].sum()), int(conf[rows, :].sum())


def across_worlds(worlds: dict) -> dict:
    """What the report compares across the worlds (``worlds``: name -> :func:`world_entry`).

    ``controllers``: per controller of :data:`SUMMARY_CONTROLLERS` that ran, the worlds it collided in, the
    collision-free runs as a binomial rate with its Clopper-Pearson interval
    (:func:`vtcsuite.analysis.stats.binomial_rate`, one trial per world), the least and largest minimum
    clearance and zone accuracy over the worlds, the clearance target(s), and the danger fixations (true
    zone PASSING or THREAT) measured SAFE, summed over the worlds (``missed`` of ``danger``).
    ``gains``: ``[world, gain]`` of the measured VTC (:func:`cue_errors`), lowest first, with ``below_claim``
    the number below :data:`CLAIMED_GAIN` and ``lowest_gain_contrast`` the least wall contrast of the lowest.
    ``contrast_twins``: pairs of worlds with the same walls where one has a lower least contrast: both gains and
    danger counts, and the sensor noise. ``incidence_falls``: worlds whose gain falls from the first to the last
    incidence band with at least :data:`MIN_FIXATIONS` fixations.
    """
    ctrl = {}
    for c in SUMMARY_CONTROLLERS:
        ran = {w: d["controllers"][c] for w, d in worlds.items() if c in d["controllers"]}
        if not ran:
            continue
        hit = [w for w, m in ran.items() if m["collision"]]
        clear = [m["min_clearance_mm"] for m in ran.values()]
        acc = [m["zone_accuracy"] for m in ran.values() if math.isfinite(m["zone_accuracy"])]
        counts = [_danger_counts(m) for m in ran.values()]
        ctrl[c] = {"worlds": len(ran), "collided_in": hit,
                   "collision_free": binomial_rate(len(ran) - len(hit), len(ran)),
                   "min_clearance_mm": [float(min(clear)), float(max(clear))],
                   "zone_accuracy": [float(min(acc)), float(max(acc))] if acc else [math.nan, math.nan],
                   "clearance_target_mm": sorted({float(m["clearance_target_mm"]) for m in ran.values()}),
                   "missed": int(sum(k for k, _ in counts)), "danger": int(sum(n for _, n in counts))}
    gains = sorted(([w, float(d["cue_errors"]["gain"])] for w, d in worlds.items() if "cue_errors" in d
                    and math.isfinite(d["cue_errors"]["gain"])), key=lambda wg: wg[1])
    twins = []
    for w, d in worlds.items():
        for v, e in worlds.items():
            if (v != w and e["segments_mm"] == d["segments_mm"] and e["min_contrast"] > d["min_contrast"]
                    and "cue_errors" in e and "cue_errors" in d):
                a, b = d["cue_errors"], e["cue_errors"]
                twins.append({"world": w, "twin": v, "contrast": d["min_contrast"], "twin_contrast": e["min_contrast"],
                              "gain": a["gain"], "twin_gain": b["gain"], "missed": a["missed"], "danger": a["danger"],
                              "twin_missed": b["missed"], "twin_danger": b["danger"],
                              "noise_std": d["settings"]["noise_std"]})
    falls = []
    for w, d in worlds.items():
        bands = [b for b in d.get("cue_errors", {}).get("by_incidence", []) if b["n_gain"] >= MIN_FIXATIONS
                 and math.isfinite(b["gain"])]
        if len(bands) > 1 and bands[-1]["gain"] < bands[0]["gain"]:
            falls.append({"world": w, "first": bands[0], "last": bands[-1]})
    return {"controllers": ctrl, "gains": gains, "claimed_gain": CLAIMED_GAIN,
            "below_claim": int(sum(g < CLAIMED_GAIN for _, g in gains)),
            "lowest_gain_contrast": worlds[gains[0][0]]["min_contrast"] if gains else None,
            "contrast_twins": twins, "incidence_falls": falls}
