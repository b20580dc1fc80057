r"""Closed-loop local navigation on the VTC and TVTC (``shared/seeds/000``, Section 4.2, Figure 5).

``run_world(world, controller)`` drives an observer through a world spec (``kind = "world"``,
:mod:`vtcsuite.scenes.world`) for ``control.steps`` control steps and records everything a user
needs to ask "would a robot steering on these cues, measured this way, have hit the wall?".

One control step (see ``docs/navigation.md``): saccade and fixate.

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

Here: the records, the closed loop and a run's files (:func:`write_run`, :func:`read_run`). A run's
metrics are :mod:`vtcsuite.analysis.navigation_metrics`, its plan geometry
:mod:`vtcsuite.analysis.plan_geometry`; the figures :mod:`vtcsuite.experiments.navigation_figures`; the
report (``reports/navigation/``, :func:`vtcsuite.experiments.navigation_report.write_navigation_report`)
:mod:`vtcsuite.experiments.navigation_report`.
"""

from __future__ import annotations

import csv
import io
import json
import math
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
    ControllerParams,
    Thresholds,
    TTCParams,
    decide,
    decide_ttc,
    fixated_divergence_ttc_s,
    ttc_threshold_s_for_clearance,
)
from vtcsuite.analysis.navigation_metrics import run_metrics, wall_segments
from vtcsuite.analysis.pipeline import debiased_iqm
from vtcsuite.analysis.plan_geometry import contact_fraction, segment_distance_mm, wrap_deg
from vtcsuite.analysis.ttc import estimate_affine, ttc_two_over_div
from vtcsuite.fileio import to_jsonable, write_json_atomic, write_text_atomic
from vtcsuite.imaging import Intrinsics
from vtcsuite.render.job import stop_pool, worker_pool
from vtcsuite.render.world import FixationRenderer
from vtcsuite.scenes.world import Pose, fixation_hits, fixation_truth, load_world_spec, wall_distances_mm

__all__ = [
    "CONTROLLERS",
    "DERIVATIVE",
    "WORLDS",
    "FixationRecord",
    "NavigationRun",
    "StepRecord",
    "controller_params",
    "frame_seed",
    "measure_cues",
    "measure_ttc",
    "read_run",
    "rendering_runs",
    "run_document",
    "run_metrics",
    "run_world",
    "ttc_params",
    "view_iqm",
    "write_run",
]

#: The controllers of :func:`run_world`.
CONTROLLERS = ("vtc", "oracle", "ttc")
#: The built-in worlds of the report (``scenes/NAME.toml``).
WORLDS = ("world_corridor", "world_obstacle", "world_oblique", "world_lowcontrast")
#: The measured cues' estimator (:func:`measure_cues`): causal least-squares polynomials in time over the
#: step's K+1 frames, fitted to ln IQM: degree 1 (the VTC, its slope), degree 2 (the TVTC, its curvature).
DERIVATIVE = {"method": "causal_window", "vtc_order": 1, "tvtc_order": 2, "of": "ln IQM"}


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

# -- spec access --------------------------------------------------------------------------------------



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
    walls = wall_segments(world)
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
            fr = {i: contact_fraction(p0, p1, walls[i][0], walls[i][1], radius) for i in hit}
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
                direction_deg=float(d), world_direction_deg=wrap_deg(pose.heading_deg + d),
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
        pose = Pose(float(p1[0]), float(p1[1]), wrap_deg(pose.heading_deg + dec.turn_deg))
        speed = float(dec.speed_mm_s)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    run.wall_time_s = time.perf_counter() - t_start
    return run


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


def _run_task(world_name: str, overrides: dict, controller: str) -> NavigationRun:
    """One closed-loop run in a worker process (module level, so that a spawned worker can import it)."""
    world = load_world_spec(world_name)
    if overrides:
        world = world.with_overrides(overrides)
    return run_world(world, controller, progress=False)


def rendering_runs(worlds, controllers, overrides, *, workers: int, progress: bool) -> dict:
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

