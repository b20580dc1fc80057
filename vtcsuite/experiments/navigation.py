r"""Closed-loop local navigation on the VTC and TVTC (``shared/seeds/000``, Section 4.2, Figure 5).

``run_world(world, controller)`` drives an observer through a world spec (``kind = "world"``,
:mod:`vtcsuite.scenes.world`) for ``control.steps`` control steps and records everything a user
needs to ask "would a robot steering on these cues, measured this way, have hit the wall?".

One control step (the lead's design, see ``docs/navigation.md``): saccade and fixate.

1. The rig picks the fixation points: the first wall hit along each body-relative direction of
   ``fixations.directions_deg`` at eye height (:func:`vtcsuite.scenes.world.fixation_points`).
2. The observer moves straight at constant speed ``v`` and heading for ``K = control.frames_per_step``
   frame intervals of ``dt = control.dt_s``; each fixation's camera stays at the eye and turns to
   keep its point on the optical axis. Frame ``j`` (``j = 0..K``, ``t_j = j dt``) of fixation ``i``
   has the exact point kinematics of Appendix B (:func:`vtcsuite.scenes.world.fixation_truth`):
   ``R = |P_i - e_j|``, ``R_dot = -v . u``, ``R_ddot = (v^2 - R_dot^2) / R``, and the true cues
   ``VTC = -R0 R_dot / (R (R - R0))`` (Eq. 1) and TVTC (Eq. 2) (:mod:`vtcsuite.analysis.cues`).
3. The controller decides at the step's last frame (``t_K``):

   ``"vtc"``
       The K+1 fixation views are rendered (Mitsuba thin lens, :class:`vtcsuite.render.world.FixationRenderer`),
       the IQM (Eq. 3) of the central ``fixations.window_px`` window of each is measured, and the
       measured cues are the suite's Section 5.3 relative rates, ``VTC_m = IQM'/IQM = (ln IQM)'``
       and ``TVTC_m = (ln IQM)''``, from causal least-squares fits to ``ln IQM`` over the step's K+1
       samples (:func:`measure_cues`: the slope of a line for the VTC, the curvature of a quadratic
       for the TVTC; why, there). Then :func:`vtcsuite.analysis.navigation.decide`.
   ``"oracle"``
       The same :func:`~vtcsuite.analysis.navigation.decide` fed the true cues at ``t_K``, no
       rendering: the best the decision layer can do.
   ``"ttc"``
       The time-to-collision baseline of ``shared/seeds/001`` on the same views (the same defocused
       thin-lens renders, same seeds): per fixation, the affine flow between the step's first and
       last frames (:func:`vtcsuite.analysis.ttc.estimate_affine`, coarse to fine), ``TTC = 2 / div``
       (:func:`~vtcsuite.analysis.ttc.ttc_two_over_div`, exact for a plane parallel to the image),
       which refers to the pair's mid-time and is carried to ``t_K`` by ``- K dt / 2`` (a head-on
       approach at constant speed: dTTC/dt = -1), then
       :func:`~vtcsuite.analysis.navigation.decide_ttc` (the same ``"side"`` steering rule as the VTC
       controller). Caveats, stated in the report: the views are defocused and the defocus changes
       between the two frames, which brightness constancy ignores; a slanted wall adds
       ``-(Z_X U + Z_Y V)/Z0`` to the divergence, so that even an exact 2/div measures
       ``2 / div = 2 tau_p tau_w / (3 tau_w - tau_p)`` (``tau_p = -R/R_dot`` the fixated point's TTC,
       ``tau_w`` the eye's time to the wall's plane;
       :func:`~vtcsuite.analysis.navigation.fixated_divergence_ttc_s`), recorded as ``ttc_div_true_s``.
       The TTC zones' truth stays the point's TTC (the threshold ``D / v`` is a time to contact
       with the point, as the VTC's truth is the point's kinematics); the report gives the
       estimator's error against both and the zone accuracy an exact 2/div would have.

4. The observer moves to the step's end, the decision's heading change is applied at once and its
   speed becomes the next step's. A collision (plan distance to a wall below
   ``observer.body_radius_mm`` anywhere along the step's segment, checked in closed form) ends the
   run at the contact point.

Determinism: every render seed is derived from ``render.seed``, the step, the fixation and the
frame (:func:`frame_seed`), and every render runs on one Dr.Jit thread (on two, the film's accumulation
order varies and the IQM with it, in the last bits); the loop has no other randomness, so a spec gives
bit-identical paths, serially or in the report's worker processes.

Metrics (:func:`run_metrics`), files (:func:`write_run`), figures and the report
(:func:`write_navigation_report`, ``reports/navigation/``) follow.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from vtcsuite.analysis import cues
from vtcsuite.analysis.derivatives import estimate_derivatives
from vtcsuite.analysis.iqm import iqm
from vtcsuite.analysis.navigation import (
    STEERING,
    ControllerParams,
    Thresholds,
    TTCParams,
    Zone,
    classify_ttc,
    clearance_for_vtc_threshold,
    decide,
    decide_ttc,
    fixated_divergence_ttc_s,
    iso_vtc_range_mm,
    ttc_threshold_s_for_clearance,
    zone_field,
)
from vtcsuite.analysis.pipeline import debiased_iqm
from vtcsuite.analysis.ttc import estimate_affine, ttc_two_over_div
from vtcsuite.fileio import to_jsonable, write_json_atomic, write_text_atomic
from vtcsuite.imaging import Intrinsics
from vtcsuite.render.job import stop_pool, worker_pool
from vtcsuite.render.world import FixationRenderer
from vtcsuite.reporting import Column, FigureRef, Report, Section, Table, fmt, new_figure, save_figure, write_metrics
from vtcsuite.scenes.world import Pose, fixation_hits, fixation_truth, load_world_spec, wall_distances_mm

__all__ = [
    "CONTROLLERS",
    "DERIVATIVE",
    "PROFILES",
    "WORLDS",
    "FixationRecord",
    "NavigationRun",
    "StepRecord",
    "clearance_shortfall",
    "confusion_matrix",
    "confusion_table",
    "controller_params",
    "cue_errors",
    "cues_figure",
    "frame_seed",
    "lateral_reach_mm",
    "measure_cues",
    "measure_ttc",
    "read_run",
    "results_table",
    "run_document",
    "run_metrics",
    "run_world",
    "segment_distance_mm",
    "ttc_errors",
    "ttc_params",
    "world_figure",
    "write_navigation_report",
    "write_run",
]

#: The controllers of :func:`run_world`.
CONTROLLERS = ("vtc", "oracle", "ttc")
#: The built-in worlds of the report (``scenes/NAME.toml``).
WORLDS = ("world_corridor", "world_obstacle", "world_oblique", "world_lowcontrast")
#: The measured cues' estimator (:func:`measure_cues`): causal least-squares polynomials in time over the
#: step's K+1 frames, fitted to ln IQM: degree 1 (the VTC, its slope), degree 2 (the TVTC, its curvature).
DERIVATIVE = {"method": "causal_window", "vtc_order": 1, "tvtc_order": 2, "of": "ln IQM"}
#: Zone order of the confusion matrix rows (true) and columns (measured).
ZONE_ORDER = (Zone.UNDEFINED, Zone.SAFE, Zone.PASSING, Zone.THREAT)
#: A heading change smaller than this (deg) counts as none (decisions are exact zeros when nothing threatens).
HEADING_EPS_DEG = 1e-9
#: The quick setting of the report: overrides applied to every world (frame size, samples, steps).
QUICK: dict = {}
#: Figure resolution.
DPI = 90


# -- records ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FixationRecord:
    """One fixation of one step, at the step's last frame (cues) unless said otherwise.

    ``direction_deg`` body-relative (+ = left), ``world_direction_deg`` from +X; ``point_mm`` the
    fixated wall point (None: no hit within ``fixations.max_range_mm``), ``wall_index`` its wall
    (-1: none), ``incidence_deg`` the angle between the ray and the wall's normal at the step's start
    (0 head on, 90 grazing); ``R_mm``, ``R_dot_mm_s``, ``R_ddot_mm_s2`` the true kinematics;
    ``vtc_true_per_s``/``tvtc_true_per_s2`` the true cues; ``vtc_per_s``/``tvtc_per_s2`` the
    controller's cues (measured for vtc, the truth for the oracle, NaN for the TTC baseline);
    ``ttc_true_s`` (``-R/R_dot``, ``-inf`` while receding) and ``ttc_s`` (measured, TTC baseline);
    ``ttc_div_true_s`` what an exact 2/div of the fixated view's first-order flow gives (the wall's
    slant and the lateral motion change it: :func:`~vtcsuite.analysis.navigation.fixated_divergence_ttc_s`);
    ``iqm`` the K+1 IQM values (vtc). Zones (:class:`~vtcsuite.analysis.navigation.Zone` values):
    ``zone_vtc_true`` the zone of the true VTC/TVTC (the oracle's), ``zone_true`` the zone the
    controller's own rule gives the truth (the VTC zone; for the TTC baseline its zone of the true
    TTC), ``zone`` the controller's zone from its measured cue.
    """

    direction_deg: float
    world_direction_deg: float
    point_mm: tuple | None
    wall_index: int
    incidence_deg: float
    R_mm: float
    R_dot_mm_s: float
    R_ddot_mm_s2: float
    vtc_true_per_s: float
    tvtc_true_per_s2: float
    vtc_per_s: float
    tvtc_per_s2: float
    ttc_true_s: float
    ttc_s: float
    zone_vtc_true: int
    zone_true: int
    zone: int
    iqm: tuple = ()
    ttc_div_true_s: float = math.nan


@dataclass(frozen=True)
class StepRecord:
    """One control step: the pose and speed it was driven with (``x_mm, y_mm, heading_deg`` at its
    start), its end point, the fixations, the controller's decision and the oracle's decision on the
    same state, and the wall distances (``wall_distances_mm`` at the end, one per wall;
    ``frame_distances_mm`` the nearest wall at each frame reached; ``min_distance_mm`` the exact
    minimum along the segment; ``target_index`` the fixation the decision turned toward, -1: none). A
    collision step has no fixations and no decision."""

    step: int
    t_s: float
    x_mm: float
    y_mm: float
    heading_deg: float
    speed_mm_s: float
    end_x_mm: float
    end_y_mm: float
    fixations: tuple
    turn_deg: float | None
    new_speed_mm_s: float | None
    ranking: tuple
    reason: str
    oracle_turn_deg: float | None
    oracle_speed_mm_s: float | None
    oracle_zones: tuple
    wall_distances_mm: tuple
    frame_distances_mm: tuple
    min_distance_mm: float
    render_s: float = 0.0
    target_index: int = -1


@dataclass
class NavigationRun:
    """A closed-loop run: ``steps`` (:class:`StepRecord`), ``collision`` (None, or a dict with
    ``step``, ``t_s``, ``x_mm``, ``y_mm``, ``wall``, ``wall_index``), the settings it ran with and
    its wall time."""

    world: str
    controller: str
    source: str
    settings: dict
    steps: list = field(default_factory=list)
    collision: dict | None = None
    wall_time_s: float = 0.0

    def path_xy_mm(self) -> np.ndarray:
        """``(n, 2)``: every step's start, then the last step's end (the contact point after a collision)."""
        pts = [(s.x_mm, s.y_mm) for s in self.steps]
        if self.steps:
            pts.append((self.steps[-1].end_x_mm, self.steps[-1].end_y_mm))
        return np.array(pts, float).reshape(-1, 2)


# -- pieces of one step -----------------------------------------------------------------------------


def frame_seed(base_seed: int, step: int, fixation: int, frame: int) -> int:
    """The render seed (uint32) of frame ``frame`` of fixation ``fixation`` in step ``step``.

    ``numpy.random.SeedSequence([base_seed, step, fixation, frame])``'s first 32-bit word: a pure
    function of its four non-negative integers, well mixed (neighbouring frames get unrelated seeds).
    """
    return int(np.random.SeedSequence([int(base_seed), int(step), int(fixation), int(frame)])
               .generate_state(1, dtype=np.uint32)[0])


def view_iqm(a, b, *, Lc: int, Lr: int, window) -> float:
    """The debiased IQM of one view rendered as two half-budget images ``a``, ``b`` of one exposure
    (:meth:`vtcsuite.render.world.FixationRenderer.render_halves`): ``2 IQM((a+b)/2) - (IQM(a) + IQM(b))/2``
    (:func:`vtcsuite.analysis.pipeline.debiased_iqm`), which removes the renderer's Monte Carlo inflation of
    the IQM (at 64 spp it roughly halved the measured VTC) and keeps the sensor noise's. Can be <= 0 where the
    signal is below the noise: the cues of such a series are NaN (measure_cues)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(debiased_iqm(iqm((a + b) / 2, Lc=Lc, Lr=Lr, window=window), iqm(a, Lc=Lc, Lr=Lr, window=window),
                              iqm(b, Lc=Lc, Lr=Lr, window=window)))


def measure_cues(t_s, iqm_values) -> tuple[float, float]:
    r"""Measured VTC (1/s) and TVTC (1/s^2) of one fixation's IQM series over one control step.

    The Section 5.3 cues are the first two time derivatives of ``ln IQM``:

    .. math:: \mathrm{VTC}_m = \frac{\dot I}{I} = \frac{d \ln I}{dt}, \qquad
              \mathrm{TVTC}_m = \frac{\ddot I}{I} - \left(\frac{\dot I}{I}\right)^2 = \frac{d^2 \ln I}{dt^2}

    estimated with the suite's causal least-squares polynomials (:data:`DERIVATIVE`,
    :func:`vtcsuite.analysis.derivatives.estimate_derivatives`, ``causal_window`` with ``window`` =
    the series' length) on ``ln IQM``: the VTC is the slope of the degree-1 fit (log-linear), the TVTC
    the second derivative of the degree-2 fit (log-quadratic), both over all the step's samples.

    Notes
    -----
    Why these fits: a saccade starts a new series every step, so a series is K+1 samples long.
    The slope of a line through n equally spaced samples has variance ``12 s^2 / (n (n^2 - 1) h^2)``
    (``s`` the relative IQM noise, ``h`` the frame interval); the end-point derivative of a
    quadratic, which would give the VTC at the last frame itself, has ``(1/10 + 16/14)`` against
    ``1/10`` (in units of ``s^2/h^2``) for n = 5: about 3.5 times the standard deviation. The line's
    slope is the mean rate over the step, i.e. the VTC at the step's mid-time: it lags the last
    frame by ``K dt / 2``, an error of about ``TVTC K dt / 2`` (low while the VTC grows). The TVTC
    needs degree 2. The paper's growing degree-6 fit (``causal_poly``) needs at least 7 samples, and
    the centred ``local_poly``/``savgol`` give nothing at a series' end. Fitting ``ln IQM`` rather
    than the IQM makes the cues exactly invariant to the IQM's scale (the texture's contrast, the
    normaliser of Eq. 3). Fewer than 2 samples, or a non-positive IQM: NaN for both; 2 samples: NaN TVTC.
    """
    t = np.asarray(t_s, float)
    y = np.asarray(iqm_values, float)
    if t.size < 2 or not np.all(np.isfinite(y)) or not np.all(y > 0):
        return math.nan, math.nan
    ln = np.log(y)
    v = float(estimate_derivatives(t, ln, method=DERIVATIVE["method"], order=DERIVATIVE["vtc_order"],
                                   window=t.size).dy[-1])
    if t.size < DERIVATIVE["tvtc_order"] + 1:
        return v, math.nan
    a = float(estimate_derivatives(t, ln, method=DERIVATIVE["method"], order=DERIVATIVE["tvtc_order"],
                                   window=t.size).d2y[-1])
    return v, a


def measure_ttc(I0, I1, interval_s: float, K: Intrinsics, *, levels: int = 3) -> float:
    r"""TTC (s) at the time of ``I1`` from the pair ``(I0, I1)`` taken ``interval_s`` apart.

    .. math:: \tau = \frac{2}{u_x + v_y} - \frac{\Delta t}{2}

    ``u_x, v_y`` (1/s) from the affine flow of :func:`vtcsuite.analysis.ttc.estimate_affine`
    (pixels per pair, divided by ``interval_s``), :func:`~vtcsuite.analysis.ttc.ttc_two_over_div`,
    which estimates the TTC at the pair's mid-time; ``- interval_s / 2`` carries it to the time of
    ``I1`` under a head-on constant-velocity approach (``d tau / dt = -1``). Negative while receding.
    """
    a = estimate_affine(np.asarray(I0, float), np.asarray(I1, float), K, levels=levels)
    mid = float(ttc_two_over_div(a[1] / interval_s, a[5] / interval_s))
    return mid - 0.5 * interval_s if math.isfinite(mid) else math.nan


def _point_segment_mm(p, a, b) -> float:
    p, a, b = (np.asarray(v, float) for v in (p, a, b))
    d = b - a
    L2 = float(d @ d)
    s = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ d) / L2))
    return float(np.hypot(*(p - (a + s * d))))


def _segments_cross(p0, p1, a, b) -> bool:
    def orient(u, v, w):
        return (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0])
    o1, o2 = orient(p0, p1, a), orient(p0, p1, b)
    o3, o4 = orient(a, b, p0), orient(a, b, p1)
    return o1 * o2 < 0 and o3 * o4 < 0


def segment_distance_mm(p0, p1, a, b) -> float:
    """Plan distance (mm) between the segments ``p0 -> p1`` (a motion) and ``a -> b`` (a wall).

    Zero where they cross; otherwise the least of the four end-point-to-segment distances (the
    minimum of the distance between two non-crossing segments in the plane lies at an end point).
    """
    if _segments_cross(p0, p1, a, b):
        return 0.0
    return min(_point_segment_mm(p0, a, b), _point_segment_mm(p1, a, b),
               _point_segment_mm(a, p0, p1), _point_segment_mm(b, p0, p1))


def _contact_fraction(p0, p1, a, b, radius_mm: float) -> float:
    """Smallest s in [0, 1] with dist(p0 + s (p1 - p0), wall) <= radius_mm (the distance along a line
    to a segment is convex in s: bisection on its decreasing part, to 1e-12)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)

    def dist(s):
        return _point_segment_mm(p0 + s * (p1 - p0), a, b)
    if dist(0.0) <= radius_mm:
        return 0.0
    # the minimiser of the convex distance: ternary search, then bisection on [0, s_min]
    lo, hi = 0.0, 1.0
    for _ in range(100):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if dist(m1) <= dist(m2):
            hi = m2
        else:
            lo = m1
    s_min = 0.5 * (lo + hi)
    if _segments_cross(p0, p1, a, b):  # crossing: the minimum is 0 at the crossing
        s_min = _crossing_fraction(p0, p1, a, b)
    lo, hi = 0.0, s_min
    for _ in range(60):
        m = 0.5 * (lo + hi)
        if dist(m) <= radius_mm:
            hi = m
        else:
            lo = m
    return hi


def _crossing_fraction(p0, p1, a, b) -> float:
    p0, p1, a, b = (np.asarray(v, float) for v in (p0, p1, a, b))
    d, e = p1 - p0, b - a
    den = d[0] * e[1] - d[1] * e[0]
    w = a - p0
    return float((w[0] * e[1] - w[1] * e[0]) / den)


# -- spec access --------------------------------------------------------------------------------------


def _walls(world):
    return [(seg[0], seg[1], str(w.name)) for seg, w in zip(world.segments, world.walls)]


def _R0(world) -> float:
    return float(world.camera.focus_distance_mm)


def controller_params(world, *, steering: str | None = None) -> ControllerParams:
    """The VTC controller's parameters from the spec: the VTC threshold of a point dead ahead at
    ``control.clearance_mm`` at the cruise speed ``observer.speed_mm_s`` (Eq. 1), TVTC threshold 0
    (the zero-TVTC cone of Appendix B), ``control.max_turn_deg``, ``control.min_speed_mm_s``;
    ``steering``: the steering rule (:data:`vtcsuite.analysis.navigation.STEERING`; None: the
    decision layer's default)."""
    c, o = world.control, world.observer
    th = Thresholds.from_clearance(float(c.clearance_mm), _R0(world), float(o.speed_mm_s))
    extra = {} if steering is None else {"steering": steering}
    return ControllerParams(thresholds=th, max_turn_deg=float(c.max_turn_deg),
                            cruise_speed_mm_s=float(o.speed_mm_s), min_speed_mm_s=float(c.min_speed_mm_s), **extra)


def ttc_params(world) -> TTCParams:
    """The TTC baseline's parameters: the TTC of a point dead ahead at ``control.clearance_mm`` at the
    cruise speed, and the same turn and speed limits as the VTC controller."""
    c, o = world.control, world.observer
    return TTCParams(threshold_s=ttc_threshold_s_for_clearance(float(c.clearance_mm), float(o.speed_mm_s)),
                     max_turn_deg=float(c.max_turn_deg), cruise_speed_mm_s=float(o.speed_mm_s),
                     min_speed_mm_s=float(c.min_speed_mm_s))


def _intrinsics(world) -> Intrinsics:
    W, H = int(world.width_px), int(world.height_px)
    f = float(world.focal_length_px)
    return Intrinsics(f, f, 0.5 * W, 0.5 * H)


def _window(world):
    """Central IQM window ``(r0, r1, c0, c1)`` (half-open) of ``fixations.window_px = [width, height]``."""
    W, H = int(world.width_px), int(world.height_px)
    ww, wh = (int(v) for v in world.fixations.window_px)
    r0, c0 = (H - wh) // 2, (W - ww) // 2
    return r0, r0 + wh, c0, c0 + ww


def _settings(world, controller, steering=None) -> dict:
    c, r = world.control, world.render
    return {"controller": controller, "steering": controller_params(world, steering=steering).steering,
            "ttc_steering": ttc_params(world).steering, "width_px": int(world.width_px), "height_px": int(world.height_px),
            "spp": int(r.spp), "seed": int(r.seed), "dt_s": float(c.dt_s), "frames_per_step": int(c.frames_per_step),
            "steps": int(c.steps), "clearance_mm": float(c.clearance_mm), "R0_mm": _R0(world),
            "vtc_threshold_per_s": controller_params(world).thresholds.vtc_per_s,
            "tvtc_threshold_per_s2": controller_params(world).thresholds.tvtc_per_s2,
            "ttc_threshold_s": ttc_params(world).threshold_s, "max_turn_deg": float(c.max_turn_deg),
            "min_speed_mm_s": float(c.min_speed_mm_s), "aperture_radius_mm": float(world.aperture_radius_mm),
            "focal_length_px": float(world.focal_length_px), "noise_std": float(r.noise_std),
            "body_radius_mm": float(world.observer.body_radius_mm), "cruise_speed_mm_s": float(world.observer.speed_mm_s),
            "directions_deg": [float(d) for d in world.fixations.directions_deg], "window": list(_window(world)),
            "Lc": int(world.iqm.Lc), "Lr": int(world.iqm.Lr), "derivative": dict(DERIVATIVE)}


def _nan_if_none(v) -> float:
    return math.nan if v is None else float(v)


# -- the closed loop ----------------------------------------------------------------------------------


def run_world(world, controller: str, *, progress: bool = True, renderer=None,
              steering: str | None = None) -> NavigationRun:
    """Drive the observer of ``world`` (a :class:`~vtcsuite.scenes.world.WorldSpec` or a built-in
    name / TOML path) for ``control.steps`` steps with ``controller`` (one of :data:`CONTROLLERS`).

    ``renderer``: a :class:`~vtcsuite.render.world.FixationRenderer` of this world to reuse (else one
    is made when the controller renders). ``steering``: the VTC decision's steering rule
    (``ControllerParams.steering``; None: its default), for the vtc and oracle controllers and the
    oracle's decision recorded on every step. Returns a :class:`NavigationRun`; a collision ends it early.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got controller={controller!r}")
    if isinstance(world, (str, Path)):
        world = load_world_spec(world)
    t_start = time.perf_counter()
    c, o = world.control, world.observer
    K, dt = int(c.frames_per_step), float(c.dt_s)
    R0 = _R0(world)
    radius = float(o.body_radius_mm)
    directions = np.asarray(world.fixations.directions_deg, float)
    params, tparams = controller_params(world, steering=steering), ttc_params(world)
    walls = _walls(world)
    Lc, Lr = int(world.iqm.Lc), int(world.iqm.Lr)
    window = _window(world)
    seed = int(world.render.seed)
    needs_render = controller in ("vtc", "ttc")
    if needs_render and renderer is None:
        renderer = FixationRenderer(world)
    Kint = _intrinsics(world) if controller == "ttc" else None
    times = np.arange(K + 1) * dt

    run = NavigationRun(world=str(world.world.name), controller=controller, source=str(world.source),
                        settings=_settings(world, controller, steering))
    pose = Pose(float(o.start_mm[0]), float(o.start_mm[1]), float(o.heading_deg))
    speed = float(o.speed_mm_s)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=int(c.steps), desc=f"{run.world} {controller}", unit="step", leave=False)
    for step in range(int(c.steps)):
        h = math.radians(pose.heading_deg)
        vel = np.array([speed * math.cos(h), speed * math.sin(h)])
        p0 = np.array([pose.x_mm, pose.y_mm])
        p1 = p0 + vel * (K * dt)
        seg = [segment_distance_mm(p0, p1, a, b) for a, b, _ in walls]
        eyes = p0[None, :] + times[:, None] * vel[None, :]
        hit = [i for i, d in enumerate(seg) if d < radius]
        if hit:  # contact during this step: stop at the first contact point
            fr = {i: _contact_fraction(p0, p1, walls[i][0], walls[i][1], radius) for i in hit}
            iw = min(fr, key=fr.get)
            pc = p0 + fr[iw] * (p1 - p0)
            reached = eyes[times <= fr[iw] * K * dt]
            fd = tuple(float(np.min(wall_distances_mm(world, *e))) for e in reached)
            run.steps.append(StepRecord(step, step * K * dt, pose.x_mm, pose.y_mm, pose.heading_deg, speed,
                                        float(pc[0]), float(pc[1]), (), None, None, (), "collision", None, None, (),
                                        tuple(float(v) for v in wall_distances_mm(world, *pc)), fd, float(min(seg))))
            run.collision = {"step": step, "t_s": step * K * dt + fr[iw] * K * dt, "x_mm": float(pc[0]),
                             "y_mm": float(pc[1]), "wall_index": int(iw), "wall": walls[iw][2]}
            break
        hits = fixation_hits(world, pose)
        has_point = np.array([hh.wall_index >= 0 for hh in hits])
        fixes, t_render = [], 0.0
        nan = np.full(directions.size, np.nan)
        vtc_c, tvtc_c, ttc_c, vtc_t, tvtc_t, ttc_t = (nan.copy() for _ in range(6))
        for i, (d, hh) in enumerate(zip(directions, hits)):
            rec = {"R": math.nan, "Rd": math.nan, "Rdd": math.nan, "iqm": (), "P": None, "div": math.nan}
            if hh.wall_index >= 0:
                P = (float(hh.point_mm[0]), float(hh.point_mm[1]))
                R, Rd, Rdd = fixation_truth(eyes, vel, P)
                vt, at = cues.vtc(R, Rd, R0), cues.tvtc(R, Rd, Rdd, R0)
                rec.update(R=float(R[-1]), Rd=float(Rd[-1]), Rdd=float(Rdd[-1]), P=P)
                vtc_t[i], tvtc_t[i] = float(vt[-1]), float(at[-1])
                ttc_t[i] = float(R[-1] / -Rd[-1]) if Rd[-1] < 0 else -math.inf
                a, b = world.segments[hh.wall_index]
                rec["div"] = float(fixated_divergence_ttc_s(eyes[-1], vel, P, (a[1] - b[1], b[0] - a[0])))
                if controller == "oracle":
                    vtc_c[i], tvtc_c[i] = vtc_t[i], tvtc_t[i]
                elif controller == "vtc":
                    t0 = time.perf_counter()
                    halves = [renderer.render_halves(tuple(e), P, seed=frame_seed(seed, step, i, j))
                              for j, e in enumerate(eyes)]
                    t_render += time.perf_counter() - t0
                    q = [view_iqm(a, b, Lc=Lc, Lr=Lr, window=window) for a, b in halves]
                    rec["iqm"] = tuple(float(v) for v in q)
                    vtc_c[i], tvtc_c[i] = measure_cues(times, q)
                else:  # ttc: the first and last frames, with the seeds the vtc controller gives them
                    t0 = time.perf_counter()
                    I0 = np.mean(renderer.render_halves(tuple(eyes[0]), P, seed=frame_seed(seed, step, i, 0)), axis=0)
                    IK = np.mean(renderer.render_halves(tuple(eyes[-1]), P, seed=frame_seed(seed, step, i, K)), axis=0)
                    t_render += time.perf_counter() - t0
                    ttc_c[i] = measure_ttc(I0, IK, K * dt, Kint)
            fixes.append((d, hh, rec))
        oracle = decide(directions, vtc_t, tvtc_t, params, speed, has_point=has_point)
        if controller == "ttc":
            dec = decide_ttc(directions, ttc_c, tparams, speed, has_point=has_point)
            # the TTC rule's own truth: its zones on the true TTC of the same fixations
            ztrue = decide_ttc(directions, ttc_t, tparams, speed, has_point=has_point).zones
        elif controller == "oracle":
            dec = oracle
            ztrue = oracle.zones
        else:
            dec = decide(directions, vtc_c, tvtc_c, params, speed, has_point=has_point)
            ztrue = oracle.zones
        zv = np.asarray(oracle.zones, int)
        zt = np.asarray(ztrue, int)
        zm = np.asarray(dec.zones, int)
        frs = []
        for i, (d, hh, rec) in enumerate(fixes):
            frs.append(FixationRecord(
                direction_deg=float(d), world_direction_deg=_wrap_deg(pose.heading_deg + d),
                point_mm=rec["P"], wall_index=int(hh.wall_index), incidence_deg=float(hh.incidence_deg),
                R_mm=rec["R"], R_dot_mm_s=rec["Rd"], R_ddot_mm_s2=rec["Rdd"],
                vtc_true_per_s=float(vtc_t[i]), tvtc_true_per_s2=float(tvtc_t[i]),
                vtc_per_s=float(vtc_c[i]), tvtc_per_s2=float(tvtc_c[i]),
                ttc_true_s=float(ttc_t[i]), ttc_s=float(ttc_c[i]), zone_vtc_true=int(zv[i]), zone_true=int(zt[i]),
                zone=int(zm[i]), iqm=rec["iqm"], ttc_div_true_s=rec["div"]))
        fd = tuple(float(np.min(wall_distances_mm(world, *e))) for e in eyes)
        run.steps.append(StepRecord(
            step, step * K * dt, pose.x_mm, pose.y_mm, pose.heading_deg, speed, float(p1[0]), float(p1[1]),
            tuple(frs), float(dec.turn_deg), float(dec.speed_mm_s), tuple(int(k) for k in dec.ranking), str(dec.reason),
            float(oracle.turn_deg), float(oracle.speed_mm_s), tuple(int(z) for z in zv),
            tuple(float(v) for v in wall_distances_mm(world, *p1)), fd, float(min(seg)), t_render,
            int(dec.target_index)))
        pose = Pose(float(p1[0]), float(p1[1]), _wrap_deg(pose.heading_deg + dec.turn_deg))
        speed = float(dec.speed_mm_s)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    run.wall_time_s = time.perf_counter() - t_start
    return run


def _wrap_deg(a: float) -> float:
    """An angle in [-180, 180) deg."""
    return float((float(a) + 180.0) % 360.0 - 180.0)


# -- metrics --------------------------------------------------------------------------------------------


def confusion_matrix(true_zones, measured_zones) -> np.ndarray:
    """4x4 counts, rows the true zone and columns the measured one, in :data:`ZONE_ORDER`
    (UNDEFINED, SAFE, PASSING, THREAT)."""
    idx = {int(z): k for k, z in enumerate(ZONE_ORDER)}
    m = np.zeros((len(ZONE_ORDER), len(ZONE_ORDER)), int)
    for a, b in zip(true_zones, measured_zones):
        m[idx[int(a)], idx[int(b)]] += 1
    return m


def _turn_class(t) -> int:
    return 0 if abs(t) <= HEADING_EPS_DEG else (1 if t > 0 else -1)


def run_metrics(run: NavigationRun) -> dict:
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
    agree = [_turn_class(s.turn_deg) == _turn_class(s.oracle_turn_deg) for s in decided]
    own = [_turn_class(s.turn_deg) != 0 and _turn_class(s.oracle_turn_deg) == 0 for s in decided]
    missed = [_turn_class(s.turn_deg) == 0 and _turn_class(s.oracle_turn_deg) != 0 for s in decided]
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
        "oracle_turn_steps": int(sum(_turn_class(s.oracle_turn_deg) != 0 for s in decided)),
        "mean_abs_turn_error_deg": float(np.mean(terr)) if terr else math.nan,
        "path_length_mm": float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0,
        "heading_changes": int(sum(t > HEADING_EPS_DEG for t in turns)),
        "heading_change_total_deg": float(sum(turns)),
        "wall_time_s": float(run.wall_time_s),
        "render_s": float(sum(s.render_s for s in steps)),
    }


# -- files ----------------------------------------------------------------------------------------------


PATH_COLUMNS = ("step", "t_s", "x_mm", "y_mm", "heading_deg", "speed_mm_s", "turn_deg", "new_speed_mm_s",
                "oracle_turn_deg", "min_distance_mm", "nearest_wall_end_mm", "reason")


def _path_rows(run: NavigationRun):
    for s in run.steps:
        yield {"step": s.step, "t_s": s.t_s, "x_mm": s.x_mm, "y_mm": s.y_mm, "heading_deg": s.heading_deg,
               "speed_mm_s": s.speed_mm_s, "turn_deg": s.turn_deg, "new_speed_mm_s": s.new_speed_mm_s,
               "oracle_turn_deg": s.oracle_turn_deg, "min_distance_mm": s.min_distance_mm,
               "nearest_wall_end_mm": min(s.wall_distances_mm) if s.wall_distances_mm else None, "reason": s.reason}


def run_document(run: NavigationRun) -> dict:
    """The run as a JSON-able dict: world, controller, source, settings, metrics, collision, steps."""
    return to_jsonable({"world": run.world, "controller": run.controller, "source": run.source,
                        "settings": run.settings, "metrics": run_metrics(run), "collision": run.collision,
                        "steps": [asdict(s) for s in run.steps]})


def _float(v) -> float:
    return math.nan if v is None else float(v)


def read_run(path) -> NavigationRun:
    """A :class:`NavigationRun` from a ``run.json`` of :func:`write_run` (a file or its folder); JSON nulls of
    float fields come back as NaN (``ttc_true_s`` of a receding point, stored as null, comes back as NaN)."""
    p = Path(path)
    doc = json.loads((p / "run.json" if p.is_dir() else p).read_text())
    fkeys = {f.name: f.type for f in fields(FixationRecord)}
    steps = []
    for sd in doc["steps"]:
        fixes = []
        for fd in sd["fixations"]:
            kw = {}
            for k, v in fd.items():
                if k == "point_mm":
                    kw[k] = None if v is None else tuple(float(x) for x in v)
                elif k == "iqm":
                    kw[k] = tuple(_float(x) for x in v)
                elif fkeys[k] in ("int", int):
                    kw[k] = int(v)
                else:
                    kw[k] = _float(v)
            fixes.append(FixationRecord(**kw))
        kw = dict(sd)
        kw["fixations"] = tuple(fixes)
        for k in ("ranking", "oracle_zones", "wall_distances_mm", "frame_distances_mm"):
            kw[k] = tuple(kw[k])
        for k in ("min_distance_mm",):
            kw[k] = _float(kw[k])
        steps.append(StepRecord(**kw))
    return NavigationRun(world=doc["world"], controller=doc["controller"], source=doc["source"],
                         settings=doc["settings"], steps=steps, collision=doc["collision"],
                         wall_time_s=float(doc["metrics"]["wall_time_s"]))


def write_run(run: NavigationRun, out_dir) -> Path:
    """Write ``run.json`` (strict JSON: NaN/inf as null) and ``path.csv`` (one row per step) into
    ``out_dir``; returns ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "run.json", run_document(run))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=PATH_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in _path_rows(run):
        w.writerow({k: ("" if v is None else (repr(v) if isinstance(v, float) else v)) for k, v in row.items()})
    write_text_atomic(out / "path.csv", buf.getvalue())
    return out


# -- cue errors (what the findings explain failures with) ------------------------------------------------

#: True-VTC band, in units of the VTC threshold, over which the measured VTC's gain is fitted.
GAIN_BAND = (0.5, 4.0)
#: Below this fraction of the threshold the true VTC is "small": the measured VTC's spread there is its noise.
NOISE_BELOW = 0.5
#: A gain per wall or per incidence band is stated only over at least this many fixations.
MIN_FIXATIONS = 5
#: Incidence bands (deg between the fixation ray and the wall's normal; 90 = grazing) for the gain by incidence.
INCIDENCE_BANDS_DEG = ((0.0, 30.0), (30.0, 60.0), (60.0, 90.0))


def _gain(true, meas) -> float:
    """Least-squares gain through the origin, ``sum(m t) / sum(t^2)`` (1: the paper's claim)."""
    t, m = np.asarray(true, float), np.asarray(meas, float)
    return float(np.sum(m * t) / np.sum(t * t)) if t.size else math.nan


def cue_errors(run: NavigationRun) -> dict:
    """How the measured VTC of a ``"vtc"`` run compares with the truth, over every fixation with a point.

    ``gain``: :func:`_gain` of measured against true VTC where the true VTC lies in :data:`GAIN_BAND`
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
        return {"gain": _gain(t[band], m[band]), "n_gain": int(band.sum()),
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


# -- figures ------------------------------------------------------------------------------------------------

#: Colour and line style of each controller's path.
STYLE = {"vtc": ("tab:blue", "-"), "oracle": ("black", "--"), "ttc": ("tab:orange", "-.")}
#: Instants (fractions of the reference run's steps) at which the zones are drawn.
ZONE_INSTANTS = (0.0, 0.4, 0.75)


def _local_to_world(x_l, y_l, x0, y0, heading_deg):
    h = math.radians(heading_deg)
    c, s = math.cos(h), math.sin(h)
    return x0 + c * x_l - s * y_l, y0 + s * x_l + c * y_l


def _draw_zones(ax, world, step: StepRecord, thresholds: Thresholds, *, label: bool):
    """The zones (:func:`~vtcsuite.analysis.navigation.zone_field`) around the observer at ``step``'s
    start, its iso-VTC threshold curve, the zero-TVTC cone and its clearance circles."""
    R0 = _R0(world)
    v = float(step.speed_mm_s)
    theta = np.linspace(-89.5, 89.5, 181)
    Riso = iso_vtc_range_mm(thresholds.vtc_per_s, theta, R0, v)
    ext = 1.15 * float(np.nanmax(Riso))
    g = np.linspace(-ext, ext, 161)
    XL, YL = np.meshgrid(g, g)
    Z = zone_field(XL, YL, v, R0, thresholds)
    XW, YW = _local_to_world(XL, YL, step.x_mm, step.y_mm, step.heading_deg)
    for zone, colour in ((Zone.THREAT, "tab:red"), (Zone.PASSING, "gold")):
        m = (Z == int(zone)).astype(float)
        if m.any():
            ax.contourf(XW, YW, m, levels=[0.5, 1.5], colors=[colour], alpha=0.16)
    th = np.radians(theta)
    xw, yw = _local_to_world(Riso * np.cos(th), Riso * np.sin(th), step.x_mm, step.y_mm, step.heading_deg)
    ax.plot(xw, yw, "-", color="tab:red", lw=0.9, label="iso-VTC = threshold" if label else None)
    Rc = np.linspace(1.001 * R0, float(np.nanmax(Riso)), 60)
    tc = np.radians(cues.zero_tvtc_angle(Rc, R0))
    for sgn in (1, -1):
        xw, yw = _local_to_world(Rc * np.cos(sgn * tc), Rc * np.sin(sgn * tc), step.x_mm, step.y_mm, step.heading_deg)
        ax.plot(xw, yw, ":", color="tab:purple", lw=1.0, label="zero-TVTC cone" if (label and sgn == 1) else None)
    a = np.linspace(0, 2 * np.pi, 90)
    D = float(world.control.clearance_mm)
    ax.plot(step.x_mm + D * np.cos(a), step.y_mm + D * np.sin(a), "--", color="0.45", lw=0.7,
            label="target clearance" if label else None)
    rb = float(world.observer.body_radius_mm)
    ax.plot(step.x_mm + rb * np.cos(a), step.y_mm + rb * np.sin(a), "-", color="0.2", lw=0.8,
            label="body radius" if label else None)


def world_figure(world, runs: dict):
    """Top-down view of ``world`` with every run of ``runs`` (controller -> :class:`NavigationRun`)."""
    fig = new_figure(figsize=(10.0, 7.0))
    ax = fig.subplots()
    th = controller_params(world).thresholds
    ref = runs.get("vtc") or next(iter(runs.values()))
    decided = [s for s in ref.steps if s.turn_deg is not None] or ref.steps
    picks = sorted({min(len(decided) - 1, round(f * (len(decided) - 1))) for f in ZONE_INSTANTS})
    for k, i in enumerate(picks):
        _draw_zones(ax, world, decided[i], th, label=k == 0)
    for seg, w in zip(world.segments, world.walls):
        shade = str(round(0.15 + 0.6 * (1.0 - float(w.contrast)), 2))
        ax.plot(seg[:, 0], seg[:, 1], "-", color=shade, lw=5, solid_capstyle="butt", zorder=3)
        mx, my = seg.mean(axis=0)
        ax.annotate(f"{w.name} ({w.texture}" + (f", contrast {float(w.contrast):g}" if float(w.contrast) != 1 else "")
                    + ")", (mx, my), fontsize=7, color="0.1", ha="center", va="center", zorder=4,
                    xytext=(0, 9), textcoords="offset points")
    for c, run in runs.items():
        colour, ls = STYLE[c]
        p = run.path_xy_mm()
        m = run_metrics(run)
        lab = f"{c}: " + (f"collision at step {m['collision_step']}" if m["collision"] else
                          f"min clearance {m['min_clearance_mm']:.0f} mm")
        ax.plot(p[:, 0], p[:, 1], ls, color=colour, lw=1.8, label=lab, zorder=5)
        ax.plot(p[:, 0], p[:, 1], "o", color=colour, ms=2.2, zorder=5)
        if run.collision is not None:
            ax.plot(run.collision["x_mm"], run.collision["y_mm"], "X", color=colour, ms=11, mec="k", zorder=6)
        else:
            ax.plot(p[-1, 0], p[-1, 1], "s", color=colour, ms=6, mec="k", zorder=6)
        if c != "oracle":
            bad = [f.point_mm for s in run.steps for f in s.fixations if f.point_mm is not None and f.zone != f.zone_true]
            if bad:
                b = np.array(bad)
                ax.plot(b[:, 0], b[:, 1], "x", color=colour, ms=5, mew=1.2, zorder=6,
                        label=f"{c}: measured zone != true zone ({len(bad)} fixations)")
    ax.set_aspect("equal")
    seg = world.segments.reshape(-1, 2)
    pad = 0.06 * float(np.ptp(seg, axis=0).max())
    ax.set_xlim(seg[:, 0].min() - pad, seg[:, 0].max() + pad)
    ax.set_ylim(seg[:, 1].min() - pad, seg[:, 1].max() + pad)
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    s = ref.settings
    ax.set_title(f"{ref.world}: paths (square: end, X: collision)\nzones around the VTC controller at steps "
                 f"{', '.join(str(decided[i].step) for i in picks)} (red THREAT, yellow PASSING, white: R <= R0)\nVTC threshold {s['vtc_threshold_per_s']:.3g} 1/s "
                 f"(clearance {s['clearance_mm']:g} mm at {s['cruise_speed_mm_s']:g} mm/s), R0 {s['R0_mm']:g} mm",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.25)
    fig.subplots_adjust(left=0.08, right=0.67, bottom=0.08, top=0.91)
    return fig


def cues_figure(run: NavigationRun):
    """Measured against true cues of a ``"vtc"`` run: (a) the VTC per step and fixation direction, (b) measured
    against true VTC over every fixation with the fitted gain, (c) the same for the TVTC."""
    import matplotlib
    fig = new_figure(figsize=(10.0, 7.5))
    gs = fig.add_gridspec(2, 2, height_ratios=(1.0, 1.1))
    ax = fig.add_subplot(gs[0, :])
    dirs = run.settings["directions_deg"]
    cmap = matplotlib.colormaps["viridis"]
    thr = run.settings["vtc_threshold_per_s"]
    decided = [s for s in run.steps if s.fixations]
    t = np.array([s.t_s + run.settings["frames_per_step"] * run.settings["dt_s"] for s in decided])
    tv = np.array([[f.vtc_true_per_s for f in s.fixations] for s in decided], float).reshape(len(decided), -1)
    mv = np.array([[f.vtc_per_s for f in s.fixations] for s in decided], float).reshape(len(decided), -1)
    top, lo = 3.0 * thr, -1.5 * thr
    for i, d in enumerate(dirs):
        col = cmap(i / max(1, len(dirs) - 1))
        ax.plot(t, np.clip(tv[:, i], lo, top), "-", color=col, lw=1.4, label=f"{d:+g} deg true")
        y = mv[:, i]
        inside = (y >= lo) & (y <= top)
        ax.plot(t[inside], y[inside], "o", color=col, ms=3.5, mfc="none", label=f"{d:+g} deg measured")
        out = np.isfinite(y) & ~inside
        if out.any():
            ax.plot(t[out], np.clip(y[out], lo, top), "^", color=col, ms=4)
    ax.axhline(thr, color="tab:red", lw=0.9, ls="--", label="VTC threshold")
    ax.set_ylim(lo, top)
    ax.set_ylabel("VTC (1/s)")
    ax.set_xlabel("time of the step's last frame (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    e = cue_errors(run)
    ax.set_title(f"(a) {run.world}, vtc controller: measured (circles; triangles: beyond the axis, true lines clipped) "
                 "and true VTC per fixation direction", fontsize=9)
    fx = [f for s in decided for f in s.fixations if f.point_mm is not None]
    for k, (tk, mk, name, unit) in enumerate((("vtc_true_per_s", "vtc_per_s", "VTC", "1/s"),
                                               ("tvtc_true_per_s2", "tvtc_per_s2", "TVTC", "1/s^2"))):
        bx = fig.add_subplot(gs[1, k])
        x = np.array([getattr(f, tk) for f in fx], float)
        y = np.array([getattr(f, mk) for f in fx], float)
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        lim = 4.0 * thr if name == "VTC" else max(float(np.percentile(np.abs(x), 90)) * 2.0 if x.size else 1.0, 1e-9)
        bx.plot(np.clip(x, -lim, lim), np.clip(y, -lim, lim), "o", ms=3, mfc="none", color="tab:blue", alpha=0.7)
        bx.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="measured = true")
        if name == "VTC" and math.isfinite(e["gain"]):
            bx.plot([-lim, lim], [-lim * e["gain"], lim * e["gain"]], "-", color="tab:orange", lw=1.2,
                    label=f"fitted gain {e['gain']:.2f} ({e['n_gain']} fixations)")
            bx.axvline(thr, color="tab:red", lw=0.8, ls="--", label="threshold")
            bx.axhline(thr, color="tab:red", lw=0.8, ls="--")
            bx.axvspan(GAIN_BAND[0] * thr, GAIN_BAND[1] * thr, color="tab:orange", alpha=0.08,
                       label="band of the gain fit")
        bx.set_xlim(-lim if name == "TVTC" else -0.5 * thr, lim)
        bx.set_ylim(-lim, lim)
        bx.set_xlabel(f"true {name} ({unit})")
        bx.set_ylabel(f"measured {name} ({unit})")
        bx.grid(alpha=0.3)
        bx.legend(fontsize=6.5, loc="upper left")
        extra = (f"noise {e['noise_per_s']:.3f} 1/s where the true VTC < {NOISE_BELOW:g} x threshold" if name == "VTC"
                 else f"sign agrees in {fmt(e['tvtc_sign_agreement'], True)} of {e['n_tvtc']} where both VTCs > threshold")
        bx.set_title(f"({'bc'[k]}) {name} of every fixation (beyond the axes: at the edge)\n{extra}", fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.84, bottom=0.08, top=0.95, hspace=0.45, wspace=0.28)
    return fig


# -- the report ----------------------------------------------------------------------------------------------

#: Profiles of the report: overrides applied to every world. ``quick``: the worlds as written (their
#: frame size and samples are sized for this machine); ``full``: four times the samples per pixel.
PROFILES = {"quick": {}, "full": {"render.spp": 64}}
#: TTC errors are summarised over fixations whose true TTC is positive and below this many TTC thresholds.
TTC_BAND = 4.0


def ttc_errors(run: NavigationRun) -> dict:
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


def lateral_reach_mm(vtc_per_s: float, theta_deg, R0_mm: float, speed_mm_s: float):
    r"""Largest straight-line miss distance of a point in the danger zone seen at ``theta_deg`` (mm).

    A static point at angle ``theta`` from the heading is in the danger zone when it lies inside the
    iso-VTC surface ``R (R - R0) = R0 v cos(theta) / VTC*`` (:func:`~vtcsuite.analysis.navigation.iso_vtc_range_mm`);
    if the heading is kept it passes at ``R sin(theta)``. So the danger zone along ``theta`` holds
    only points that would pass within

    .. math:: m(\theta) = R_{iso}(\theta) \sin\theta

    A wall point seen along ``theta`` whose miss distance exceeds ``m(theta)`` never has a VTC above the
    threshold there, whatever the steering rule.
    """
    th = np.asarray(theta_deg, float)
    return iso_vtc_range_mm(vtc_per_s, th, R0_mm, speed_mm_s) * np.abs(np.sin(np.radians(th)))


def clearance_shortfall(world, run: NavigationRun) -> dict | None:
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
    walls = _walls(world)
    p0, p1 = np.array([sk.x_mm, sk.y_mm]), np.array([sk.end_x_mm, sk.end_y_mm])
    iw = int(np.argmin([segment_distance_mm(p0, p1, a, b) for a, b, _ in walls]))
    a, b = walls[iw][0], walls[iw][1]
    fr = np.linspace(0.0, 1.0, SHORTFALL_SAMPLES)
    pts = p0[None, :] + fr[:, None] * (p1 - p0)[None, :]
    j = int(np.argmin([_point_segment_mm(q, a, b) for q in pts]))
    q = pts[j]
    ab = np.asarray(b, float) - np.asarray(a, float)
    u = 0.0 if float(ab @ ab) == 0 else min(1.0, max(0.0, float((q - a) @ ab) / float(ab @ ab)))
    near = np.asarray(a, float) + u * ab
    Rn = float(np.hypot(*(near - q)))
    bearing = _wrap_deg(math.degrees(math.atan2(near[1] - q[1], near[0] - q[0])) - sk.heading_deg)
    R0, v = _R0(world), float(sk.speed_mm_s)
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
            phi = _wrap_deg(math.degrees(math.atan2(P[1] - e[1], P[0] - e[0])) - new_h)
            threats.append({"direction_deg": f.direction_deg, "wall": walls[f.wall_index][2] if f.wall_index >= 0 else None,
                            "zone": Zone(f.zone).name, "R_mm": R, "phi_deg": phi,
                            "miss_mm": R * abs(math.sin(math.radians(phi))) if abs(phi) < 90 else None})
        tgt = sd.fixations[sd.target_index].direction_deg if 0 <= sd.target_index < len(sd.fixations) else None
        out["decision"] = {"step": sd.step, "turn_deg": float(sd.turn_deg), "target_direction_deg": tgt,
                           "reason": sd.reason, "threats": threats}
    return out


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
        R0 = float(world.camera.focus_distance_mm)
        v = float(world.observer.speed_mm_s)
        s = (f"Why the VTC controller acts as it does: over the {e['n_gain']} fixations whose true VTC lies between "
             f"{GAIN_BAND[0]:g} and {GAIN_BAND[1]:g} times the threshold ({thr:.3g} 1/s) the measured VTC is "
             f"{_n(e['gain'])} times the truth (least squares through the origin; the paper's claim is 1), and where "
             f"the true VTC is below {NOISE_BELOW:g} times the threshold it scatters by {_n(e['noise_per_s'], 3)} 1/s "
             f"({_n(e['noise_per_s'] / thr if math.isfinite(e['noise_per_s']) else math.nan)} times the threshold).")
        g = e["gain"]
        if math.isfinite(g) and 0 < g < 1:
            Deff = clearance_for_vtc_threshold(thr / g, R0, v)
            s += (f" With that gain a point dead ahead at cruise speed reaches the threshold only at {Deff:.0f} mm "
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


def summary_findings(metrics) -> list:
    """Sentences across the worlds."""
    worlds = metrics["worlds"]
    out = []
    for c in ("oracle", "vtc", "ttc"):
        hit = [w for w, d in worlds.items() if c in d["controllers"] and d["controllers"][c]["collision"]]
        n = sum(c in d["controllers"] for d in worlds.values())
        out.append(f"- {c}: collided in {len(hit)} of {n} worlds" + (f" ({', '.join(hit)})" if hit else "") + ".")
    gains = [(w, d["cue_errors"]["gain"]) for w, d in worlds.items() if "cue_errors" in d
             and math.isfinite(d["cue_errors"]["gain"])]
    if gains:
        gains.sort(key=lambda x: x[1])
        out.append("- Gain of the measured VTC against the truth, per world (lowest first): "
                   + ", ".join(f"{w} {g:.2f}" for w, g in gains) + f"; the lowest is {gains[0][0]}, whose walls have "
                   f"contrast {worlds[gains[0][0]]['min_contrast']:g} at the least.")
    # the same walls at two contrasts: what the contrast alone does
    for w, d in worlds.items():
        twin = [v for v, e in worlds.items() if v != w and e["segments_mm"] == d["segments_mm"]
                and e["min_contrast"] > d["min_contrast"] and "cue_errors" in e and "cue_errors" in d]
        for v in twin:
            a, b = d["cue_errors"], worlds[v]["cue_errors"]
            out.append(f"- {w} has the walls of {v} at contrast {d['min_contrast']:g} instead of "
                       f"{worlds[v]['min_contrast']:g}: the measured VTC's gain falls from {_n(b['gain'])} to "
                       f"{_n(a['gain'])} and the VTC controller misses {a['missed']} of {a['danger']} danger fixations "
                       f"(against {b['missed']} of {b['danger']}). The rendered radiance and its Monte Carlo noise scale "
                       f"with the contrast, which the IQM's relative rate does not see; the additive sensor noise "
                       f"(render.noise_std = {d['settings']['noise_std']:g}, the same in both) does not: it adds "
                       "dissimilarity that does not change with the range and is a larger part of the IQM at low "
                       "contrast, so the IQM's relative rate, the measured VTC, shrinks toward zero.")
    for w, d in worlds.items():
        bands = [b for b in d.get("cue_errors", {}).get("by_incidence", []) if b["n_gain"] >= MIN_FIXATIONS
                 and math.isfinite(b["gain"])]
        if len(bands) > 1 and bands[-1]["gain"] < bands[0]["gain"]:
            out.append(f"- {w}: the gain falls from {_n(bands[0]['gain'])} for fixations seen within "
                       f"{bands[0]['band_deg'][1]:g} deg of the wall's normal to {_n(bands[-1]['gain'])} at "
                       f"{bands[-1]['band_deg'][0]:g}-{bands[-1]['band_deg'][1]:g} deg (a likely reason, not tested here: on "
                       "a wall seen obliquely the window holds a range of depths and blurs, and the fixated point's "
                       "range is only one of them).")
    return out


def _run_task(world_name: str, overrides: dict, controller: str) -> NavigationRun:
    """One closed-loop run in a worker process (module level, so that a spawned worker can import it)."""
    world = load_world_spec(world_name)
    if overrides:
        world = world.with_overrides(overrides)
    return run_world(world, controller, progress=False)


def _rendering_runs(worlds, controllers, overrides, *, workers: int, progress: bool) -> dict:
    """``{(world, controller): NavigationRun}`` of the controllers that render (vtc, ttc), run in ``workers``
    spawned single-threaded worker processes (:func:`vtcsuite.render.job.worker_pool`: every worker stops with
    the parent) or, with ``workers <= 1``, here. The renders are single-threaded either way
    (:class:`~vtcsuite.render.world.FixationRenderer`), so the runs are bit-identical serially and in parallel."""
    jobs = [(w, c) for w in worlds for c in controllers if c in ("vtc", "ttc")]
    if workers <= 1 or len(jobs) <= 1:
        return {(w, c): _run_task(w, overrides, c) for w, c in jobs}
    out = {}
    pool = worker_pool(min(workers, len(jobs)))
    try:
        futures = {pool.submit(_run_task, w, overrides, c): (w, c) for w, c in jobs}
        for k, fut in enumerate(as_completed(futures), 1):
            out[futures[fut]] = fut.result()
            if progress:
                print(f"[navigation-report] {k}/{len(jobs)} runs done ({'/'.join(futures[fut])})", file=sys.stderr,
                      flush=True)
    finally:
        stop_pool(pool)
    return out


def write_navigation_report(out_dir="reports/navigation", *, worlds=WORLDS, quick=True,
                            data_dir="out/navigation", controllers=CONTROLLERS, progress=False,
                            overrides=None, workers: int | None = None) -> Path:
    """Run every world of ``worlds`` with every controller, write the runs (``data_dir/WORLD/CONTROLLER/``:
    ``run.json``, ``path.csv``) and the report into ``out_dir``: ``README.md``, ``index.html``,
    ``metrics.json``, ``results.csv``, ``WORLD_paths.png`` and ``WORLD_cues.png`` per world. ``quick``:
    the profile of :data:`PROFILES` (``quick`` or ``full``); ``overrides``: extra overrides for every
    world (tests). ``workers``: processes for the rendering runs (default: one per core, at most 2 here);
    the runs and the report do not depend on it. Returns the path of ``README.md``."""
    t_all = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    profile = "quick" if quick else "full"
    ov = {**PROFILES[profile], **(overrides or {})}
    metrics = {"config": {"made_by": f"vtcsuite navigation-report --out {out_dir}" + ("" if quick else " --full"),
                          "profile": profile, "overrides": ov, "controllers": list(controllers),
                          "derivative": dict(DERIVATIVE), "gain_band": list(GAIN_BAND), "noise_below": NOISE_BELOW,
                          "ttc_band": TTC_BAND}, "worlds": {}}
    sections, specs, runs_all = [], {}, {}
    n_workers = max(1, min(os.cpu_count() or 1, 2)) if workers is None else int(workers)
    rendered = _rendering_runs(list(worlds), list(controllers), ov, workers=n_workers, progress=progress)
    for name in worlds:
        world = load_world_spec(name)
        if ov:
            world = world.with_overrides(ov)
        specs[name] = world
        runs = {}
        for c in controllers:
            runs[c] = rendered[(name, c)] if (name, c) in rendered else run_world(world, c, progress=False)
            write_run(runs[c], Path(data_dir) / name / c)
        runs_all[name] = runs
        d = {"source": world.source, "description": world.description, "settings": runs[controllers[0]].settings,
             "controllers": {c: run_metrics(r) for c, r in runs.items()},
             "min_contrast": min(float(w.contrast) for w in world.walls), "segments_mm": world.segments.tolist()}
        d["shortfall"] = {c: clearance_shortfall(world, r) for c, r in runs.items()}
        if "oracle" in runs:  # the oracle under the other steering rule: what the default was chosen against
            other = next(st for st in STEERING if st != runs["oracle"].settings["steering"])
            d["oracle_alternative"] = {"steering": other, "metrics": run_metrics(
                run_world(world, "oracle", progress=False, steering=other))}
        if "vtc" in runs:
            d["cue_errors"] = cue_errors(runs["vtc"])
        if "ttc" in runs:
            d["ttc_errors"] = ttc_errors(runs["ttc"])
        metrics["worlds"][name] = d
        save_figure(world_figure(world, runs), out / f"{name}_paths.png", dpi=DPI)
        figs = [FigureRef(f"{name}_paths.png", f"{name}: top-down paths and zones")]
        if "vtc" in runs:
            save_figure(cues_figure(runs["vtc"]), out / f"{name}_cues.png", dpi=DPI)
            figs.append(FigureRef(f"{name}_cues.png", f"{name}: measured against true VTC and TVTC"))
        blocks = [f"{world.description} (`{Path(world.source).name}`)."]
        blocks += ["", " ".join(world_findings(name, world, d))]
        for c in ("vtc", "ttc"):
            if c in d["controllers"]:
                what = "true VTC zone" if c == "vtc" else "zone of the true TTC"
                blocks.append(confusion_table(d["controllers"][c], f"{c}: fixations by {what} (rows) and measured "
                                              "zone (columns)"))
        blocks += figs
        sections.append(Section(name, blocks))
    wall = time.perf_counter() - t_all
    s0 = next(iter(metrics["worlds"].values()))["settings"]
    metrics["timing"] = {"total_s": wall, "per_world_s": {w: sum(m["wall_time_s"] for m in d["controllers"].values())
                                                          for w, d in metrics["worlds"].items()}}
    table = results_table(metrics["worlds"])
    intro = [
        (f"Made by `{metrics['config']['made_by']}` ({profile} profile: {s0['width_px']} x {s0['height_px']} px, "
         f"{s0['spp']} spp Mitsuba thin lens, aperture radius {s0['aperture_radius_mm']:g} mm, R0 {s0['R0_mm']:g} mm; "
         f"{s0['frames_per_step'] + 1} frames per fixation per control step of {s0['frames_per_step']} x "
         f"{s0['dt_s']:g} s; {len(s0['directions_deg'])} fixation directions "
         f"{', '.join(f'{d:+g}' for d in s0['directions_deg'])} deg). {len(worlds)} worlds x {len(controllers)} "
         f"controllers in {wall:.0f} s wall time on this machine; runs in `{data_dir}/WORLD/CONTROLLER/`."),
        "",
        ("Saccade and fixate (Section 4.2, Figure 5): at each control step the rig fixates the first wall point "
         "along each body-relative direction, the observer moves straight for one step while each camera keeps its "
         "point on the optical axis, and the controller decides at the step's last frame. `vtc`: the IQM (Eq. 3) of "
         "the central window of each fixation's rendered frames, debiased (each frame is two half-budget renders of "
         "one exposure: 2 IQM(mean) - mean of the halves' IQMs removes the Monte Carlo inflation and keeps the "
         "sensor noise's), VTC = slope of ln IQM (a line through the step's "
         "frames), TVTC = curvature of ln IQM (a quadratic), then the Figure 5 decision (steering rule "
         f"`{s0['steering']}`: see docs/navigation.md). `oracle`: the same decision "
         "on the true cues (Eqs. 1-2 from the exact range, range rate and acceleration of the fixated point). `ttc`: "
         "the time-to-collision baseline of seed 001, 2/div of the affine flow between the step's first and last "
         "frames (the same defocused renders and seeds: brightness constancy ignores the change of defocus, and a "
         "slanted wall biases the divergence), then the same decision structure on the TTC (steering rule "
         f"`{s0['ttc_steering']}`, the VTC controller's). Collision: the body "
         "(radius "
         f"{s0['body_radius_mm']:g} mm) touches a wall; the run stops there. Zone accuracy: measured against true "
         "zones per fixation (for `ttc`, against the zones its own rule gives the true TTC); agreement: the sign of "
         "the heading change (left, none, right) against the oracle's decision on the same state."),
        table,
        "",
        *summary_findings(metrics),
    ]
    report = Report("Closed-loop local navigation on the VTC and TVTC", intro=intro, sections=sections)
    table.to_csv(out / "results.csv", keys=RESULT_KEYS)
    write_metrics(out / "metrics.json", metrics)
    return report.write(out, markdown_name="README.md")
