r"""Local navigation decisions from the Visual Threat Cue and its temporal variation.

Source: "Novel active-vision-based motion cues for local navigation" (``shared/seeds/000``),
Section 4 (4.1: demarcation of space into zones, Figures 2a, 2b, 4a-c; 4.2: the decision flow of
Figure 5), Eqs. 1-2 and Appendix B (the zero-TVTC cone, Eq. B7), and the conclusions (a VTC-only
controller for collision avoidance and maintenance of clearance). A time-to-collision baseline
(paper ``001``) makes the same decision from the TTC of the same fixations.

Every threshold is a parameter with a physical reading; ``docs/navigation.md`` derives them.

- The **VTC threshold** is the VTC of a point dead ahead at the clearance ``D`` at speed ``v``
  (Eq. 1 with ``R_dot = -v``): ``VTC* = R0 v / (D (D - R0))``
  (:func:`vtc_threshold_for_clearance`, inverse :func:`clearance_for_vtc_threshold`). At an angle
  ``theta`` from the heading the same VTC is met on the iso-VTC surface
  ``R (R - R0) = R0 v cos(theta) / VTC*`` (:func:`iso_vtc_range_mm`, Figures 1 and 2a): the danger
  zone is the inside of that surface, outside the clearance sphere ``R = R0``.
- The **TVTC threshold** 0 is the natural one: at constant velocity ``TVTC = 0`` on the cone of
  Eq. B7, whose half-angle does not depend on the speed (Eq. B6). Inside the cone (towards the
  heading) the VTC grows: a genuine THREAT; outside it the VTC of the fixated point falls, the point
  drifts away from the heading: PASSING. A nonzero threshold ``tau`` is speed dependent (TVTC scales
  with ``v^2``): it narrows (``tau > 0``) or widens the cone at each range, and is best given as a
  half-angle at a stated range and speed (:func:`tvtc_threshold_for_cone`).
- The **TTC threshold** of the baseline is the TTC of a point dead ahead at the clearance:
  ``T* = D / v`` (:func:`ttc_threshold_s_for_clearance`).

Conventions: lengths in mm, times in s, directions in degrees, body relative, 0 = heading,
+ = to the LEFT (counter-clockwise seen from above). All functions are pure and deterministic.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from vtcsuite.analysis.cues import point_kinematics, tvtc, tvtc_field, vtc_field

__all__ = [
    "STEERING",
    "TTC_STEERING",
    "ControllerParams",
    "Decision",
    "TTCParams",
    "Thresholds",
    "Zone",
    "classify",
    "classify_ttc",
    "clearance_for_vtc_threshold",
    "decide",
    "decide_ttc",
    "fixated_divergence_ttc_s",
    "iso_vtc_range_mm",
    "lateral_reach_mm",
    "threat_half_angle_deg",
    "ttc_threshold_s_for_clearance",
    "tvtc_threshold_for_cone",
    "vtc_threshold_for_clearance",
    "zone_field",
]


class Zone(enum.IntEnum):
    """Zone of a fixation point (Section 4.1, Figures 2a, 2b and 4c).

    UNDEFINED
        The cue has no value: NaN (inside the clearance sphere ``R <= R0``, where Eq. 1 has no
        value, or a cue the estimator could not give). Treated as the worst case by :func:`decide`.
    SAFE
        ``VTC <= threshold`` (outside the danger iso-VTC surface), or no fixation point at all.
    PASSING
        ``VTC > threshold`` and ``TVTC <= tvtc threshold``: in the danger zone, but outside the
        zero-TVTC cone: its VTC falls, the point drifts away from the heading.
    THREAT
        ``VTC > threshold`` and ``TVTC > tvtc threshold`` (or TVTC NaN): a genuine threat.
    """

    UNDEFINED = -1
    SAFE = 0
    PASSING = 1
    THREAT = 2


# ----------------------------------------------------------------------------------------- validation


def _positive(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {name}={value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number, got {name}={value!r}")
    return x


def _finite(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {name}={value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {name}={value!r}")
    return x


def _directions(directions_deg) -> np.ndarray:
    d = np.asarray(directions_deg, dtype=float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"directions_deg must be a non-empty 1-D sequence of degrees, got shape {d.shape}")
    bad = ~np.isfinite(d)
    if np.any(bad):
        raise ValueError(f"directions_deg must be finite, got directions_deg[{int(np.argmax(bad))}]="
                         f"{d[bad][0]!r}")
    return d


def _per_fixation(name: str, values, n: int) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have one value per fixation direction ({n}), got shape {a.shape}")
    return a


def _has_point(has_point, n: int) -> np.ndarray:
    if has_point is None:
        return np.ones(n, dtype=bool)
    h = np.asarray(has_point)
    if h.shape != (n,) or h.dtype != bool:
        raise ValueError(f"has_point must be {n} booleans (one per fixation direction), got "
                         f"{h.dtype} shape {h.shape}")
    return h


# ------------------------------------------------------------------------------- threshold readings


def vtc_threshold_for_clearance(clearance_mm, R0_mm, speed_mm_s) -> float:
    r"""VTC threshold whose danger surface passes through the point dead ahead at ``clearance_mm``.

    Eq. 1 with ``R_dot = -v`` (a point on the heading):

    .. math:: \mathrm{VTC}^* = \frac{R_0 v}{D (D - R_0)}, \qquad D > R_0

    Parameters
    ----------
    clearance_mm : float
        Range ``D`` of the point dead ahead at which the observer should react (mm), ``> R0_mm``.
    R0_mm : float
        Focus distance / minimum clearance ``R0`` (mm), > 0.
    speed_mm_s : float
        Observer speed ``v`` (mm/s), > 0.

    Returns
    -------
    float
        Threshold in 1/s. Example: ``R0 = 200 mm``, ``v = 100 mm/s``, ``D = 400 mm`` give 0.25 1/s.

    Notes
    -----
    The threshold is a rate: at a lower speed the same threshold is met closer (its surface
    shrinks as ``D (D - R0) = R0 v / VTC*``). ``1 / VTC*`` is ``D / R0`` times the time the
    observer needs to reach the clearance sphere from ``D`` (``(D - R0) / v``).
    """
    R0 = _positive("R0_mm", R0_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    D = _finite("clearance_mm", clearance_mm)
    if not D > R0:
        raise ValueError(f"clearance_mm must exceed R0_mm={R0!r} (the cue is defined only beyond the "
                         f"clearance sphere), got clearance_mm={clearance_mm!r}")
    return R0 * v / (D * (D - R0))


def clearance_for_vtc_threshold(vtc_per_s, R0_mm, speed_mm_s) -> float:
    r"""Inverse of :func:`vtc_threshold_for_clearance`: the range dead ahead where the VTC is ``vtc_per_s``.

    .. math:: D = \frac{R_0 + \sqrt{R_0^2 + 4 R_0 v / \mathrm{VTC}^*}}{2}

    (the root ``> R0`` of ``D^2 - R0 D - R0 v / VTC* = 0``). Units: mm from 1/s, mm, mm/s.
    """
    V = _positive("vtc_per_s", vtc_per_s)
    R0 = _positive("R0_mm", R0_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    return 0.5 * (R0 + math.sqrt(R0 * R0 + 4.0 * R0 * v / V))


def iso_vtc_range_mm(vtc_per_s, theta_deg, R0_mm, speed_mm_s):
    r"""Range of the iso-VTC surface at angle ``theta_deg`` from the heading (Figures 1 and 2a).

    Eq. 1 with ``R_dot = -v cos(theta)`` (uniform translation, Appendix B) set equal to ``VTC``:

    .. math:: R (R - R_0) = \frac{R_0 v \cos\theta}{\mathrm{VTC}}, \qquad
              R = \frac{R_0 + \sqrt{R_0^2 + 4 R_0 v \cos\theta / \mathrm{VTC}}}{2}

    Parameters
    ----------
    vtc_per_s : array_like
        VTC value (1/s), finite and non-zero.
    theta_deg : array_like
        Angle from the heading (deg); the surface is symmetric about the heading.
    R0_mm, speed_mm_s : float
        Clearance (mm) and speed (mm/s), both > 0.

    Returns
    -------
    ndarray or float
        Range in mm, ``> R0``; NaN where ``cos(theta) / VTC <= 0`` (a positive VTC is met only in
        front, ``|theta| < 90 deg``; a negative one only behind).
    """
    R0 = _positive("R0_mm", R0_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    V = np.asarray(vtc_per_s, dtype=float)
    if np.any(~np.isfinite(V) | (V == 0)):
        bad = V[~np.isfinite(V) | (V == 0)].ravel()[0]
        raise ValueError(f"vtc_per_s must be finite and non-zero, got vtc_per_s={bad!r}")
    c = np.cos(np.radians(np.asarray(theta_deg, dtype=float)))
    q = c / V
    out = np.full(np.broadcast(q).shape, np.nan)
    with np.errstate(invalid="ignore"):
        m = q > 0
    q = np.broadcast_to(q, out.shape)
    out[m] = 0.5 * (R0 + np.sqrt(R0 * R0 + 4.0 * R0 * v * q[m]))
    return out[()] if out.ndim == 0 else out


def tvtc_threshold_for_cone(half_angle_deg, range_mm, R0_mm, speed_mm_s) -> float:
    r"""TVTC threshold whose THREAT cone has half-angle ``half_angle_deg`` at range ``range_mm``.

    The TVTC (Eq. 2) of a point at range ``R`` and angle ``theta`` at constant velocity
    (``R_dot = -v cos theta``, ``R_ddot = v^2 sin^2 theta / R``, Appendix B):

    .. math:: \mathrm{TVTC} = \frac{R_0 v^2 \left[(3R - 2R_0)\cos^2\theta - (R - R_0)\right]}
                                    {R^2 (R - R_0)^2}

    With ``half_angle_deg`` equal to :func:`analysis.cues.zero_tvtc_angle` (Eq. B7) this is 0.
    A larger threshold narrows the cone. Units 1/s^2.

    Notes
    -----
    The result scales with ``v^2`` and depends on the range: a nonzero TVTC threshold gives a
    cone that changes with speed and range (:func:`threat_half_angle_deg`). Only 0 gives the
    speed-free cone of Eq. B6.
    """
    R0 = _positive("R0_mm", R0_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    R = _finite("range_mm", range_mm)
    if not R > R0:
        raise ValueError(f"range_mm must exceed R0_mm={R0!r}, got range_mm={range_mm!r}")
    th = _finite("half_angle_deg", half_angle_deg)
    if not 0.0 <= th <= 90.0:
        raise ValueError(f"half_angle_deg must lie in [0, 90], got half_angle_deg={half_angle_deg!r}")
    R_dot, R_ddot = point_kinematics(R, th, v)
    return float(tvtc(R, R_dot, R_ddot, R0))


def threat_half_angle_deg(tvtc_per_s2, range_mm, R0_mm, speed_mm_s):
    r"""Half-angle of the cone ``TVTC = tvtc_per_s2`` at range ``range_mm`` (constant velocity).

    Solving the constant-velocity TVTC (see :func:`tvtc_threshold_for_cone`) for ``cos^2 theta``:

    .. math:: \cos^2\theta = \frac{\tau R^2 (R - R_0)^2 / (R_0 v^2) + (R - R_0)}{3R - 2R_0}

    ``tau = 0`` gives Eq. B7. Returns degrees in [0, 90]; 0 where ``cos^2 >= 1`` (no point at that
    range exceeds ``tau``), 90 where ``cos^2 <= 0``; NaN where ``R <= R0``.
    """
    R0 = _positive("R0_mm", R0_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    tau = _finite("tvtc_per_s2", tvtc_per_s2)
    R = np.asarray(range_mm, dtype=float)
    out = np.full(R.shape, np.nan)
    with np.errstate(invalid="ignore"):
        m = R > R0
    r = R[m]
    c2 = (tau * r**2 * (r - R0) ** 2 / (R0 * v * v) + (r - R0)) / (3.0 * r - 2.0 * R0)
    out[m] = np.degrees(np.arccos(np.sqrt(np.clip(c2, 0.0, 1.0))))
    return out[()] if out.ndim == 0 else out


def lateral_reach_mm(vtc_per_s: float, theta_deg, R0_mm: float, speed_mm_s: float):
    r"""Largest straight-line miss distance of a point in the danger zone seen at ``theta_deg`` (mm).

    A static point at angle ``theta`` from the heading is in the danger zone when it lies inside the
    iso-VTC surface ``R (R - R0) = R0 v cos(theta) / VTC*`` (:func:`iso_vtc_range_mm`);
    if the heading is kept it passes at ``R sin(theta)``. So the danger zone along ``theta`` holds
    only points that would pass within

    .. math:: m(\theta) = R_{iso}(\theta) \sin\theta

    A wall point seen along ``theta`` whose miss distance exceeds ``m(theta)`` never has a VTC above the
    threshold there, whatever the steering rule.
    """
    th = np.asarray(theta_deg, float)
    return iso_vtc_range_mm(vtc_per_s, th, R0_mm, speed_mm_s) * np.abs(np.sin(np.radians(th)))



def ttc_threshold_s_for_clearance(clearance_mm, speed_mm_s) -> float:
    r"""TTC threshold: the time to collision of a point dead ahead at ``clearance_mm``.

    .. math:: T^* = D / v

    At an angle ``theta`` the fixated point's TTC is ``-R / R_dot = R / (v cos theta)``, so the
    surface ``TTC = T*`` is the circle ``R = v T* cos theta`` (diameter ``D`` through the observer).
    Units s from mm and mm/s.
    """
    D = _positive("clearance_mm", clearance_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    return D / v


def fixated_divergence_ttc_s(eye_mm, velocity_mm_s, point_mm, normal):
    r"""``2 / div`` of the first-order flow at the image centre of a camera fixating a point of a plane.

    A camera at the eye ``E`` moving at ``v`` (no matter how it rotates: rotation adds nothing to
    the divergence at first order) looks along ``u = (P - E) / R``, ``R = |P - E|``, at the point
    ``P`` of a plane with normal ``n``. In the camera frame (Meyer, ``shared/seeds/001``, Eq. 4:
    :func:`vtcsuite.analysis.ttc.first_order_coefficients`) the plane is ``Z = Z0 + Z_X X + Z_Y Y``
    with ``Z0 = R``, ``(Z_X, Z_Y) = -(n_X, n_Y) / n_Z``, and the scene moves at ``T = -v``, so
    ``W = -v . u`` and ``(U, V) = -(v - (v . u) u)``. The divergence
    ``u_x + v_y = -(2 W + Z_X U + Z_Y V) / Z0`` becomes, with ``Z_X U + Z_Y V = (n . v)/(n . u) - v . u``:

    .. math:: \mathrm{div} = \frac{3\, v\cdot u - (n\cdot v)/(n\cdot u)}{R}
              = \frac{3}{\tau_p} - \frac{1}{\tau_w}, \qquad
              \frac{2}{\mathrm{div}} = \frac{2 \tau_p \tau_w}{3 \tau_w - \tau_p}

    with ``tau_p = R / (v . u) = -R / R_dot`` the fixated point's time to collision and
    ``tau_w = R (n . u) / (n . v)`` the time for the eye to reach the plane (its distance to the
    plane over its speed toward it). ``2 / div = tau_p`` only when ``tau_w = tau_p``: ``n`` along
    ``u`` (a plane parallel to the image), or no lateral motion (``v`` along ``u``). A wall parallel
    to the motion (a corridor's side wall, ``n . v = 0``) gives ``2 / div = 2 tau_p / 3``. In the plan
    view, with the heading at angle ``theta`` and the wall's normal at angle ``alpha`` from the ray
    (both counter-clockwise), ``div = (v / R) (2 cos(theta) - sin(theta) tan(alpha))``.

    Parameters
    ----------
    eye_mm, velocity_mm_s, point_mm, normal : array_like, shape (..., k)
        Eye position (mm), eye velocity (mm/s), fixated point (mm) and the plane's normal (any
        length, either sign), in one frame, ``k`` = 2 (plan view) or 3; broadcast.

    Returns
    -------
    ndarray or float
        ``2 / div`` in s: ``inf`` where the divergence is 0, negative where it is negative;
        NaN where the ray lies in the plane (``n . u = 0``).
    """
    E, v, P, n = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (eye_mm, velocity_mm_s, point_mm,
                                                                                normal)))
    rel = P - E
    R = np.sqrt(np.sum(rel * rel, axis=-1))
    u = rel / R[..., None]
    nu, nv, vu = (np.sum(a * b, axis=-1) for a, b in ((n, u), (n, v), (v, u)))
    with np.errstate(divide="ignore", invalid="ignore"):
        div = (3.0 * vu - nv / nu) / R
        out = np.where(nu != 0, 2.0 / div, np.nan)
    return out[()] if out.ndim == 0 else out


# ------------------------------------------------------------------------------------------- zones


@dataclass(frozen=True)
class Thresholds:
    """The two thresholds of Figure 5.

    Attributes
    ----------
    vtc_per_s : float
        VTC threshold (1/s), > 0; reading: :func:`vtc_threshold_for_clearance`.
    tvtc_per_s2 : float
        TVTC threshold (1/s^2), finite; 0 = the zero-TVTC cone of Eq. B7 (the natural choice).
    """

    vtc_per_s: float
    tvtc_per_s2: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "vtc_per_s", _positive("vtc_per_s", self.vtc_per_s))
        object.__setattr__(self, "tvtc_per_s2", _finite("tvtc_per_s2", self.tvtc_per_s2))

    @classmethod
    def from_clearance(cls, clearance_mm, R0_mm, speed_mm_s, tvtc_per_s2=0.0) -> Thresholds:
        """Thresholds whose VTC surface passes through the point dead ahead at ``clearance_mm``."""
        return cls(vtc_threshold_for_clearance(clearance_mm, R0_mm, speed_mm_s), tvtc_per_s2)


def classify(vtc_per_s, tvtc_per_s2, thresholds: Thresholds) -> np.ndarray:
    """Zones (:class:`Zone` values) of points with the given cues; broadcasts like a ufunc.

    The Figure 5 tests: NaN VTC -> UNDEFINED; ``VTC <= vtc threshold`` -> SAFE (the TVTC is not
    consulted, so it may be NaN); otherwise ``TVTC > tvtc threshold`` -> THREAT, ``<=`` ->
    PASSING, and a NaN TVTC -> THREAT (it cannot rule the threat out: the safe side).

    Returns
    -------
    ndarray of int8
    """
    if not isinstance(thresholds, Thresholds):
        raise TypeError(f"thresholds must be a Thresholds, got {type(thresholds).__name__}")
    V, T = np.broadcast_arrays(np.asarray(vtc_per_s, dtype=float), np.asarray(tvtc_per_s2, dtype=float))
    out = np.full(V.shape, int(Zone.SAFE), dtype=np.int8)
    with np.errstate(invalid="ignore"):
        danger = V > thresholds.vtc_per_s
        passing = danger & (T <= thresholds.tvtc_per_s2)
    out[danger] = int(Zone.THREAT)
    out[passing] = int(Zone.PASSING)
    out[np.isnan(V)] = int(Zone.UNDEFINED)
    return out


def classify_ttc(ttc_s, threshold_s) -> np.ndarray:
    """Zones of the TTC baseline: THREAT where ``0 < TTC < threshold_s``, UNDEFINED where NaN, else SAFE.

    (A negative TTC is a receding point, ``inf`` a point abeam: both SAFE.) Returns int8.
    """
    T = _positive("threshold_s", threshold_s)
    t = np.asarray(ttc_s, dtype=float)
    out = np.full(t.shape, int(Zone.SAFE), dtype=np.int8)
    with np.errstate(invalid="ignore"):
        out[(t > 0) & (t < T)] = int(Zone.THREAT)
    out[np.isnan(t)] = int(Zone.UNDEFINED)
    return out


def zone_field(x_mm, y_mm, speed_mm_s, R0_mm, thresholds: Thresholds) -> np.ndarray:
    """Zones around an observer at the origin heading +x at ``speed_mm_s`` (Figure 4c with thresholds).

    Uses :func:`analysis.cues.vtc_field` and :func:`analysis.cues.tvtc_field` (uniform
    translation). UNDEFINED inside the clearance circle ``R <= R0``. Returns int8, the broadcast
    shape of ``x_mm`` and ``y_mm``.
    """
    v = _positive("speed_mm_s", speed_mm_s)
    R0 = _positive("R0_mm", R0_mm)
    return classify(vtc_field(x_mm, y_mm, v, R0), tvtc_field(x_mm, y_mm, v, R0), thresholds)


# ------------------------------------------------------------------------------------ decisions

#: The steering rules of :func:`decide` (``ControllerParams.steering``).
STEERING = ("side", "lowest")


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of :func:`decide`, each with a physical reading.

    Attributes
    ----------
    thresholds : Thresholds
        VTC threshold (a clearance dead ahead at a speed) and TVTC threshold (the cone).
    max_turn_deg : float
        Largest heading change per control step (deg), in (0, 180]: with control period ``T`` the
        largest yaw rate is ``max_turn_deg / T``.
    cruise_speed_mm_s : float
        Speed when nothing is in the danger zone (mm/s), > 0.
    min_speed_mm_s : float
        Lowest commanded speed (mm/s), in (0, cruise]. Below it the VTC (proportional to the
        speed) would vanish into the measurement noise; the speed law cannot stop the observer, the
        turn must.
    steer_on_passing : bool
        Also turn when the only danger points are PASSING (default False: Figure 5 steers on
        genuine threats only; True reacts to walls alongside, e.g. a wall approached at a grazing angle).
    steering : str
        Which direction the heading turns toward when it turns (:data:`STEERING`; see :func:`decide`).
        ``"side"`` (default): away from the side (left / right of the heading) whose worst VTC is the
        larger, toward the lowest-VTC direction on the other side whose own VTC is at most the
        threshold. ``"lowest"``: toward the lowest-VTC direction of the whole rig (the first
        implementation; it keeps the heading whenever the heading's own ray is the lowest, even with
        a THREAT beside it). The default was chosen on the oracle's clearance in the four built-in
        worlds (``docs/navigation.md``).
    """

    thresholds: Thresholds
    max_turn_deg: float
    cruise_speed_mm_s: float
    min_speed_mm_s: float
    steer_on_passing: bool = False
    steering: str = "side"

    def __post_init__(self):
        if not isinstance(self.thresholds, Thresholds):
            raise TypeError(f"thresholds must be a Thresholds, got {type(self.thresholds).__name__}")
        if self.steering not in STEERING:
            raise ValueError(f"steering must be one of {', '.join(map(repr, STEERING))}, got "
                             f"steering={self.steering!r}")
        _check_limits(self)


def _check_limits(p) -> None:
    turn = _positive("max_turn_deg", p.max_turn_deg)
    if turn > 180.0:
        raise ValueError(f"max_turn_deg must be <= 180, got max_turn_deg={p.max_turn_deg!r}")
    cruise = _positive("cruise_speed_mm_s", p.cruise_speed_mm_s)
    vmin = _positive("min_speed_mm_s", p.min_speed_mm_s)
    if vmin > cruise:
        raise ValueError(f"min_speed_mm_s must not exceed cruise_speed_mm_s={cruise!r}, got "
                         f"min_speed_mm_s={p.min_speed_mm_s!r}")


@dataclass(frozen=True)
class Decision:
    """What a controller decided at the end of one control step.

    Attributes
    ----------
    zones : ndarray of int
        :class:`Zone` value per fixation.
    ranking : tuple of int
        Fixation indices above the VTC threshold (and UNDEFINED ones with a point), most
        threatening first (the order is documented in :func:`decide`).
    turn_deg : float
        Heading change to apply now (deg, + = left), ``|turn_deg| <= max_turn_deg``.
    speed_mm_s : float
        Speed for the next step (mm/s), in [min_speed, cruise].
    reason : str
        One line saying why.
    target_index : int
        Fixation the heading turns toward, -1 when it does not turn.
    """

    zones: np.ndarray
    ranking: tuple
    turn_deg: float
    speed_mm_s: float
    reason: str
    target_index: int = -1


def _argmin_direction(cost: np.ndarray, directions: np.ndarray) -> int:
    """Index of the lowest cost; ties: the smallest |direction|, then the left (+) one, then the lower index."""
    order = sorted(range(cost.size), key=lambda i: (cost[i], abs(directions[i]), -directions[i], i))
    return order[0]


def _turn_toward(direction_deg: float, max_turn_deg: float) -> float:
    return float(np.clip(direction_deg, -max_turn_deg, max_turn_deg))


def _side_worst(cost: np.ndarray) -> tuple:
    """A side's threat key: its costs (VTCs) sorted descending, compared lexicographically (worst first)."""
    return tuple(sorted((float(c) for c in cost), reverse=True))


def _side_target(cost: np.ndarray, directions: np.ndarray, threshold: float, *, cue: str = "VTC",
                 best: str = "lowest", show=None) -> tuple[int, str]:
    """The ``"side"`` steering rule of :func:`decide` and :func:`decide_ttc`: ``(target index, the side's reason)``.

    The sides are the directions left (``> 0``) and right (``< 0``) of the heading (the heading's
    own direction belongs to neither); a side without any rig direction is not a candidate. The
    safer side is the one whose worst (largest) cost is the smaller, ties broken by the next worst
    and so on; a full tie goes left (the tie rule of :func:`_argmin_direction`). Within it the
    candidates are the directions whose cost is at most ``threshold`` (outside the danger
    surface: a free direction); the target is the lowest cost among them (ties as
    :func:`_argmin_direction`). Fallbacks, in order, when the safer side has no candidate: every
    direction of the rig at most the threshold; then the lowest cost of the rig.

    ``cue``, ``best`` and ``show`` only word the reason: the cue's name, the word for its best
    value ("lowest" VTC, "largest" TTC) and a function giving a cost's text (default ``"%.3g 1/s"``).
    """
    show = show or (lambda c: f"{c:.3g} 1/s")
    left, right = directions > 0, directions < 0
    sides = [(name, m) for name, m in (("left", left), ("right", right)) if m.any()]
    if sides:
        keys = {name: _side_worst(cost[m]) for name, m in sides}
        # the side with the smaller worst cost; a full tie goes left (listed first)
        name, m = min(sides, key=lambda nm: keys[nm[0]])
        other = [k for k in keys if k != name]
        worst = "smallest" if best == "largest" else "worst"
        why = (f"the {name} side's {worst} {cue} {show(keys[name][0])}"
               + (f" vs {show(keys[other[0]][0])} on the {other[0]}" if other else ""))
        ok = m & (cost <= threshold)
        if ok.any():
            idx = np.flatnonzero(ok)
            return int(idx[_argmin_direction(cost[idx], directions[idx])]), f"{best} {cue} on {why}"
    ok = cost <= threshold
    if ok.any():
        idx = np.flatnonzero(ok)
        return (int(idx[_argmin_direction(cost[idx], directions[idx])]),
                f"{best} {cue} beyond the threshold (no free side)" if best == "largest"
                else f"{best} {cue} below the threshold (no free side)")
    return (_argmin_direction(cost, directions),
            f"{best} {cue} (every direction " + ("below" if best == "largest" else "above") + " the threshold)")


def decide(directions_deg, vtc_per_s, tvtc_per_s2, params: ControllerParams, speed_mm_s, *,
           has_point=None) -> Decision:
    r"""The Figure 5 procedure over N fixations, with a VTC-only speed command.

    1. **Zones** (:func:`classify`): the VTC of every fixation is compared with the threshold;
       the TVTC is consulted only for those above it (THREAT or PASSING). A fixation without a
       point (``has_point`` False: the ray hit nothing within range) is SAFE whatever its cues;
       one with a point and a NaN VTC is UNDEFINED (inside the clearance ``R <= R0``, or a cue the
       estimator could not give).
    2. **Ranking** ("closeness to the thresholds", Section 4.2): the fixations above the VTC
       threshold, plus the UNDEFINED ones, ordered by (UNDEFINED, then THREAT, then PASSING; then
       the VTC margin ``VTC / VTC*`` descending; then the TVTC margin ``TVTC - tau`` descending,
       NaN first; then the index). The margin reads as time: for a point dead ahead
       ``1 / VTC = (R / R0) (R - R0) / v``, ``R/R0`` times its time to the clearance sphere.
    3. **Turn**: when a THREAT or an UNDEFINED fixation exists (or, with
       ``params.steer_on_passing``, a PASSING one), the heading turns toward a lower-VTC fixation
       direction, by at most ``max_turn_deg``: ``turn = clip(direction, +-max_turn_deg)``.
       Cost per direction: its VTC; 0 for a direction without a point (the limit of Eq. 1 as
       ``R -> inf``: free space); ``+inf`` for UNDEFINED (never steer into the clearance sphere).
       Which direction (``params.steering``):

       ``"side"``
           Compare the sides: the directions left (``> 0``) and right (``< 0``) of the heading,
           by their worst (largest) cost, then the next worst, and so on; a full tie goes left.
           The heading turns toward the lowest-cost direction on the safer side among those
           whose cost is at most the VTC threshold (outside the danger surface); if there is
           none, toward the lowest-cost direction of the rig at most the threshold, else the
           lowest of the rig. Reading: the worst VTC of a side is its soonest obstacle (the VTC
           margin above); turning away from it moves that point off the heading, lowering its
           VTC as ``cos(theta)`` (Eq. 1 with ``R_dot = -v cos theta``). The heading's own
           direction is never the target while a side is free: a THREAT beside the heading makes
           the observer turn away from it even when the heading's ray is the clearest.
       ``"lowest"``
           Toward the lowest-cost direction of the whole rig (ties: the smallest ``|direction|``,
           the least turn, then the left one, then the lower index).

       Otherwise the heading is kept (turn 0).
    4. **Speed** (VTC only, the conclusions' maintenance of clearance): the VTC of every point
       scales with the speed (Eq. 1, ``R_dot = -v cos theta``), so the speed at which the worst
       VTC would sit at the threshold is ``v VTC* / max VTC``; the command is that, clipped to
       ``[min_speed, cruise]`` (cruise when no VTC is positive); ``min_speed`` when any fixation
       is UNDEFINED. Dead ahead, this law is ``v = VTC* R (R - R0) / R0``: the range then falls as
       ``dR/dt = -VTC* R (R - R0) / R0``, approaching the clearance sphere exponentially at rate
       ``VTC*`` without crossing it (until ``min_speed`` clips).

    Parameters
    ----------
    directions_deg : array_like, shape (N,)
        Fixation directions, body relative (deg, 0 = heading, + = left), finite.
    vtc_per_s, tvtc_per_s2 : array_like, shape (N,)
        Cues per fixation (1/s, 1/s^2); NaN where there is none.
    params : ControllerParams
    speed_mm_s : float
        Speed at which the cues were measured (mm/s), > 0.
    has_point : array_like of bool, shape (N,), optional
        Whether each direction has a fixation point; default all True.

    Returns
    -------
    Decision
    """
    if not isinstance(params, ControllerParams):
        raise TypeError(f"params must be a ControllerParams, got {type(params).__name__}")
    d = _directions(directions_deg)
    n = d.size
    V = _per_fixation("vtc_per_s", vtc_per_s, n)
    T = _per_fixation("tvtc_per_s2", tvtc_per_s2, n)
    hp = _has_point(has_point, n)
    v = _positive("speed_mm_s", speed_mm_s)
    th = params.thresholds

    zones = classify(V, T, th)
    zones[~hp] = int(Zone.SAFE)
    undefined = zones == int(Zone.UNDEFINED)
    threat = zones == int(Zone.THREAT)
    passing = zones == int(Zone.PASSING)

    rank_class = {int(Zone.UNDEFINED): 0, int(Zone.THREAT): 1, int(Zone.PASSING): 2}
    ranked = [i for i in range(n) if zones[i] in rank_class]

    def tvtc_margin(i):
        t = T[i] - th.tvtc_per_s2
        return -math.inf if math.isnan(t) else -t

    ranking = tuple(sorted(ranked, key=lambda i: (rank_class[int(zones[i])],
                                                  -V[i] if not undefined[i] else -math.inf,
                                                  tvtc_margin(i), i)))

    steer = bool(np.any(threat) or np.any(undefined) or (params.steer_on_passing and np.any(passing)))
    target, turn, why_target = -1, 0.0, ""
    if steer:
        cost = np.where(hp, V, 0.0)
        cost[undefined] = math.inf
        if params.steering == "side":
            target, why_target = _side_target(cost, d, th.vtc_per_s)
        else:
            target, why_target = _argmin_direction(cost, d), "lowest VTC"
        turn = _turn_toward(d[target], params.max_turn_deg)

    defined = hp & ~undefined
    worst = float(np.max(V[defined])) if np.any(defined) else -math.inf
    if np.any(undefined):
        speed = params.min_speed_mm_s
        why_speed = "a fixation is UNDEFINED (no cue: inside the clearance?), min speed"
    elif worst > 0:
        speed = float(np.clip(v * th.vtc_per_s / worst, params.min_speed_mm_s, params.cruise_speed_mm_s))
        why_speed = f"worst VTC {worst:.4g} 1/s vs threshold {th.vtc_per_s:.4g} 1/s"
    else:
        speed = params.cruise_speed_mm_s
        why_speed = "no approaching point, cruise"
    counts = f"{int(threat.sum())} threat, {int(passing.sum())} passing, {int(undefined.sum())} undefined"
    if steer:
        why_turn = f"turn {turn:+.3g} deg toward fixation {target} ({d[target]:+.3g} deg, {why_target})"
    else:
        why_turn = "keep heading"
    return Decision(zones=zones, ranking=ranking, turn_deg=float(turn), speed_mm_s=float(speed),
                    reason=f"{counts}; {why_turn}; {why_speed}", target_index=int(target))


#: The steering rules of :func:`decide_ttc` (``TTCParams.steering``).
TTC_STEERING = ("side", "largest")


@dataclass(frozen=True)
class TTCParams:
    """Parameters of the time-to-collision baseline :func:`decide_ttc`.

    Attributes
    ----------
    threshold_s : float
        TTC threshold (s), > 0; reading: :func:`ttc_threshold_s_for_clearance` (``D / v``).
    max_turn_deg, cruise_speed_mm_s, min_speed_mm_s : float
        As in :class:`ControllerParams`.
    steering : str
        Which direction the heading turns toward (:data:`TTC_STEERING`; see :func:`decide_ttc`).
        ``"side"`` (default, the rule of :func:`decide` on the same fixations, so that the two cues
        are compared under one steering rule): away from the side whose smallest positive TTC is
        the smaller, toward the largest-TTC direction on the other side among those at or beyond
        the threshold. ``"largest"``: toward the largest TTC of the whole rig (the first
        implementation; it keeps the heading whenever the heading's own ray has the largest TTC,
        even with a THREAT beside it).
    """

    threshold_s: float
    max_turn_deg: float
    cruise_speed_mm_s: float
    min_speed_mm_s: float
    steering: str = "side"

    def __post_init__(self):
        object.__setattr__(self, "threshold_s", _positive("threshold_s", self.threshold_s))
        if self.steering not in TTC_STEERING:
            raise ValueError(f"steering must be one of {', '.join(map(repr, TTC_STEERING))}, got "
                             f"steering={self.steering!r}")
        _check_limits(self)


def _ttc_text(cost: float) -> str:
    """A TTC cost (``1/TTC``, see :func:`decide_ttc`) as the TTC it stands for."""
    if math.isinf(cost):
        return "undefined"
    return "none approaching" if cost <= 0 else f"{1.0 / cost:.3g} s"


def decide_ttc(directions_deg, ttc_s, params: TTCParams, speed_mm_s, *, has_point=None) -> Decision:
    r"""The time-to-collision baseline's decision on the same fixations, with the structure of :func:`decide`.

    1. **Zones** (:func:`classify_ttc`): THREAT where ``0 < TTC < threshold_s``; UNDEFINED where a
       point has a NaN TTC; SAFE otherwise (receding, abeam ``inf``, or no point). No PASSING zone:
       the TTC has no second-order test.
    2. **Ranking**: UNDEFINED first, then the THREATs by increasing TTC, then the index.
    3. **Turn** (when a THREAT or UNDEFINED exists), by at most ``max_turn_deg``. Cost per
       direction: the inverse TTC ``1 / TTC = -R_dot / R`` (1/s) of an approaching point
       (``0 < TTC < inf``); 0 for a direction with no point, a receding point (``TTC <= 0``) or
       ``TTC = inf`` (no collision ahead, the limit of ``1/TTC``); ``+inf`` for UNDEFINED. A
       direction is free (outside the danger surface ``TTC = T*``) when its cost is at most
       ``1 / threshold_s``, i.e. ``TTC >= T*`` or not approaching. Which direction
       (``params.steering``):

       ``"side"``
           The rule of :func:`decide` on this cost: the safer side (left ``> 0`` / right ``< 0``
           of the heading) is the one whose worst threat is the less severe, its smallest positive
           TTC the larger (then the next smallest, and so on; a full tie goes left); the heading
           turns toward the largest-TTC direction on that side among the free ones; if there is
           none, toward the largest-TTC free direction of the rig, else the largest TTC of the rig.
           Reading: the inverse TTC is the VTC without its clearance factor (Eq. 1:
           ``VTC = (R0 / (R - R0)) (-R_dot / R)``), so the two controllers differ only in the cue.
       ``"largest"``
           Toward the largest TTC of the whole rig (ties: the smallest ``|direction|``, then the
           left one, then the lower index).

    4. **Speed**: the TTC scales as ``1/v``, so the speed at which the smallest positive TTC would
       sit at the threshold is ``v TTC_min / threshold_s``, clipped to ``[min_speed, cruise]``;
       ``min_speed`` when any fixation is UNDEFINED, cruise when no TTC is positive.

    Parameters
    ----------
    directions_deg : array_like, shape (N,)
    ttc_s : array_like, shape (N,)
        Time to collision per fixation (s), ``-R / R_dot``; NaN where there is none.
    params : TTCParams
    speed_mm_s : float
        Speed at which the TTCs were measured (mm/s), > 0.
    has_point : array_like of bool, optional
    """
    if not isinstance(params, TTCParams):
        raise TypeError(f"params must be a TTCParams, got {type(params).__name__}")
    d = _directions(directions_deg)
    n = d.size
    t = _per_fixation("ttc_s", ttc_s, n)
    hp = _has_point(has_point, n)
    v = _positive("speed_mm_s", speed_mm_s)

    zones = classify_ttc(t, params.threshold_s)
    zones[~hp] = int(Zone.SAFE)
    undefined = zones == int(Zone.UNDEFINED)
    threat = zones == int(Zone.THREAT)
    ranking = tuple(sorted([i for i in range(n) if undefined[i] or threat[i]],
                           key=lambda i: (0 if undefined[i] else 1, 0.0 if undefined[i] else t[i], i)))

    steer = bool(np.any(threat) or np.any(undefined))
    target, turn, why_target = -1, 0.0, ""
    if steer:
        with np.errstate(invalid="ignore", divide="ignore"):
            approaching = hp & (t > 0) & np.isfinite(t)
            cost = np.where(approaching, 1.0 / np.where(approaching, t, 1.0), 0.0)  # lowest cost = largest TTC
        cost[undefined] = math.inf
        if params.steering == "side":
            target, why_target = _side_target(cost, d, 1.0 / params.threshold_s, cue="TTC", best="largest",
                                              show=_ttc_text)
        else:
            target, why_target = _argmin_direction(cost, d), "largest TTC"
        turn = _turn_toward(d[target], params.max_turn_deg)

    with np.errstate(invalid="ignore"):
        approaching = hp & ~undefined & (t > 0) & np.isfinite(t)
    if np.any(undefined):
        speed = params.min_speed_mm_s
        why_speed = "a fixation is UNDEFINED (no TTC), min speed"
    elif np.any(approaching):
        tmin = float(np.min(t[approaching]))
        speed = float(np.clip(v * tmin / params.threshold_s, params.min_speed_mm_s, params.cruise_speed_mm_s))
        why_speed = f"smallest TTC {tmin:.4g} s vs threshold {params.threshold_s:.4g} s"
    else:
        speed = params.cruise_speed_mm_s
        why_speed = "no approaching point, cruise"
    counts = f"{int(threat.sum())} threat, {int(undefined.sum())} undefined"
    why_turn = (f"turn {turn:+.3g} deg toward fixation {target} ({d[target]:+.3g} deg, {why_target})" if steer
                else "keep heading")
    return Decision(zones=zones, ranking=ranking, turn_deg=float(turn), speed_mm_s=float(speed),
                    reason=f"{counts}; {why_turn}; {why_speed}", target_index=int(target))
