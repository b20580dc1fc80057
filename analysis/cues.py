"""Theory of the Visual Threat Cue (VTC) and its temporal variation (TVTC).

Source: "Novel active-vision-based motion cues for local navigation" (``shared/seeds/000``),
Eqs. 1 and 2, Appendix A (blur circle, Eqs. A4-A6) and Appendix B (zero-TVTC cone, Eq. B7).

Conventions used throughout:

- ``R`` is the range between the observer and the surface point, ``R0`` the clearance (the
  distance the fixed-focus camera is focused at). Both in the same length unit (the suite uses
  millimetres, ``_mm``); only their ratio matters for the cues.
- ``R_dot`` and ``R_ddot`` are the first and second time derivatives of ``R`` (length/time and
  length/time^2). ``R_dot < 0`` while approaching, which makes the VTC positive.
- The cues are defined for ``R > R0`` only. Entries with ``R <= R0`` (and NaN inputs) give NaN,
  silently: they are the singular side of the formula, not an error. ``R0 <= 0`` is an error.
- All functions broadcast their arguments like numpy ufuncs and return ``float64`` arrays (0-d
  arrays become Python-float-compatible numpy scalars).
"""

from __future__ import annotations

import numpy as np

from vtcsuite.imaging import blur_radius  # Eq. A4, shared with the spec layer and the renderers

__all__ = [
    "blur_radius",
    "blur_radius_rate",
    "blur_relative_rate",
    "point_kinematics",
    "tvtc",
    "tvtc_field",
    "vtc",
    "vtc_field",
    "zero_tvtc_angle",
]


def _check_R0(R0) -> np.ndarray:
    R0 = np.asarray(R0, dtype=float)
    bad = ~(R0 > 0)  # also catches NaN
    if np.any(bad):
        raise ValueError(f"R0 must be > 0 (the focus distance / clearance), got R0={R0[bad].ravel()[0]!r}")
    return R0


def _beyond_clearance(R, R0):
    """Mask of entries where the cue is defined (R > R0); NaN-safe, warning-free."""
    with np.errstate(invalid="ignore"):
        return R > R0


def _scalar_or_array(x: np.ndarray):
    return x[()] if x.ndim == 0 else x


def vtc(R, R_dot, R0):
    r"""Visual Threat Cue, Eq. 1.

    .. math:: \mathrm{VTC} = -R_0 \frac{\dot R}{R (R - R_0)}, \qquad R > R_0

    Parameters
    ----------
    R : array_like
        Range to the surface point (length, e.g. mm).
    R_dot : array_like
        Range rate dR/dt (length/time, e.g. mm/s); negative while approaching.
    R0 : array_like
        Clearance / focus distance (same length unit as ``R``), > 0.

    Returns
    -------
    ndarray
        VTC in 1/time (e.g. 1/s). NaN where ``R <= R0``.

    Raises
    ------
    ValueError
        If any ``R0 <= 0`` (or NaN).

    Notes
    -----
    Equivalently ``VTC = -sigma_dot / sigma`` for the blur radius of Eq. A4 (see
    :func:`blur_relative_rate`): the cue is free of the camera constant ``k``.
    """
    R0 = _check_R0(R0)
    R, R_dot = np.asarray(R, dtype=float), np.asarray(R_dot, dtype=float)
    R, R_dot, R0 = np.broadcast_arrays(R, R_dot, R0)
    out = np.full(R.shape, np.nan)
    m = _beyond_clearance(R, R0)
    out[m] = -R0[m] * R_dot[m] / (R[m] * (R[m] - R0[m]))
    return _scalar_or_array(out)


def tvtc(R, R_dot, R_ddot, R0):
    r"""Temporal variation of the Visual Threat Cue, Eq. 2 (``d VTC / dt``).

    .. math::
        \mathrm{TVTC} = \frac{2 R R_0 \dot R^2 + R R_0^2 \ddot R - R_0 R^2 \ddot R
                              - R_0^2 \dot R^2}{R^2 (R - R_0)^2}, \qquad R > R_0

    Parameters
    ----------
    R, R_dot, R_ddot : array_like
        Range (length), its rate (length/time) and acceleration (length/time^2).
    R0 : array_like
        Clearance / focus distance (length), > 0.

    Returns
    -------
    ndarray
        TVTC in 1/time^2. NaN where ``R <= R0``.

    Notes
    -----
    With constant speed (``R_ddot = 0``) this reduces to
    ``R0 R_dot^2 (2R - R0) / (R^2 (R - R0)^2)``, which is positive: at constant speed the
    threat always grows, whether approaching or receding.
    """
    R0 = _check_R0(R0)
    R, R_dot, R_ddot, R0 = np.broadcast_arrays(
        np.asarray(R, dtype=float), np.asarray(R_dot, dtype=float), np.asarray(R_ddot, dtype=float), R0
    )
    out = np.full(R.shape, np.nan)
    m = _beyond_clearance(R, R0)
    r, rd, rdd, r0 = R[m], R_dot[m], R_ddot[m], R0[m]
    num = 2 * r * r0 * rd**2 + r * r0**2 * rdd - r0 * r**2 * rdd - r0**2 * rd**2
    out[m] = num / (r**2 * (r - r0) ** 2)
    return _scalar_or_array(out)


def blur_radius_rate(R, R_dot, k):
    r"""Time derivative of the blur radius, Eq. A5: :math:`\dot\sigma = k \dot R / R^2`.

    Units: ``k``'s image unit per time. NaN for ``R <= 0``.
    """
    R, R_dot, k = np.broadcast_arrays(np.asarray(R, dtype=float), np.asarray(R_dot, dtype=float),
                                      np.asarray(k, dtype=float))
    out = np.full(R.shape, np.nan)
    with np.errstate(invalid="ignore"):
        m = R > 0
    out[m] = k[m] * R_dot[m] / R[m] ** 2
    return _scalar_or_array(out)


def blur_relative_rate(R, R_dot, R0):
    r"""Relative rate of the blur radius, Eq. A6, free of the camera constant ``k``.

    .. math:: \frac{\dot\sigma}{\sigma} = \frac{\dot R / R^2}{1/R_0 - 1/R} = -\mathrm{VTC}

    Units 1/time; NaN where ``R <= R0``.
    """
    return -vtc(R, R_dot, R0)


def zero_tvtc_angle(R, R0):
    r"""Half-angle of the zero-TVTC cone around the heading, Eq. B7, in degrees.

    For an observer translating with constant velocity, a point at range ``R`` and angle
    ``theta`` from the heading has ``TVTC = 0`` where

    .. math:: \cos\theta = \pm\sqrt{\frac{1 - \kappa}{3 - 2\kappa}}, \qquad \kappa = R_0 / R

    (the paper writes ``k`` for ``R0/R``). The result is the root in [0, 90] deg; the other is
    ``180 - theta``. For ``R >> R0``, ``theta -> arccos(1/sqrt(3)) = 54.7356 deg``. The cone
    does not depend on the speed.

    Parameters
    ----------
    R, R0 : array_like
        Range and clearance (same length unit), ``R0 > 0``.

    Returns
    -------
    ndarray
        Angle in degrees, NaN where ``R <= R0`` (``R = inf`` gives the limit 54.7356 deg).
    """
    R0 = _check_R0(R0)
    R, R0 = np.broadcast_arrays(np.asarray(R, dtype=float), R0)
    out = np.full(R.shape, np.nan)
    m = _beyond_clearance(R, R0)
    kappa = R0[m] / R[m]
    out[m] = np.degrees(np.arccos(np.sqrt((1.0 - kappa) / (3.0 - 2.0 * kappa))))
    return _scalar_or_array(out)


def point_kinematics(R, theta_deg, v):
    r"""Range rate and acceleration of a static point seen by an observer in uniform translation.

    For a point at range ``R`` and angle ``theta`` from the heading, with speed ``v``:

    .. math:: \dot R = -v\cos\theta, \qquad \ddot R = \frac{v^2 \sin^2\theta}{R}

    (Appendix B, Eqs. B2-B4 with zero acceleration).

    Parameters
    ----------
    R : array_like
        Range (length), > 0.
    theta_deg : array_like
        Angle between the heading and the line of sight, degrees.
    v : array_like
        Observer speed (length/time), >= 0.

    Returns
    -------
    (R_dot, R_ddot) : tuple of ndarray
        In length/time and length/time^2.
    """
    R, th, v = np.broadcast_arrays(np.asarray(R, dtype=float), np.radians(np.asarray(theta_deg, dtype=float)),
                                   np.asarray(v, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        R_ddot = v**2 * np.sin(th) ** 2 / R
    return _scalar_or_array(-v * np.cos(th)), _scalar_or_array(R_ddot)


def _polar(x, y):
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    return np.hypot(x, y), np.degrees(np.arctan2(np.abs(y), x))


def vtc_field(x, y, v, R0):
    """VTC over a plane around an observer at the origin moving along +x with speed ``v``.

    ``x``, ``y`` (length) are point positions in the observer frame; the field is symmetric about
    the heading. Gives the iso-VTC curves of Figure 1 and the sign regions of Figure 4a.
    Returns VTC in 1/time, NaN inside the clearance circle ``R <= R0``.
    """
    R, th = _polar(x, y)
    R_dot, _ = point_kinematics(R, th, v)
    return vtc(R, R_dot, R0)


def tvtc_field(x, y, v, R0):
    """TVTC over a plane around an observer at the origin moving along +x with speed ``v``.

    Uses ``R_ddot = v^2 sin^2(theta) / R`` (uniform translation). Gives the iso-TVTC curves of
    Figure 3 and the sign regions of Figure 4b. Returns 1/time^2, NaN where ``R <= R0``.
    """
    R, th = _polar(x, y)
    R_dot, R_ddot = point_kinematics(R, th, v)
    return tvtc(R, R_dot, R_ddot, R0)
