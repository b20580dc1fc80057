r"""Stereo range-noise and obstacle-detectability models (seed 001, first part).

Source: the closing summary that opens ``shared/seeds/001`` (Matthies and Grandjean's line of work):
models of the quality of stereo range data, and from them a model of a simple obstacle detector that
predicts the probability of detection and of false alarm against obstacle size and distance, sensor
resolution and range noise. ``docs/stereo.md`` derives every equation here and reproduces (or shows
inconsistent) the seed's numbers; :data:`SEED_EXAMPLE` and :func:`seed_example_assumptions` carry them.

Conventions (shared by the stereo modules):

- Camera frame: OpenCV (x right, y down, z forward), lengths in mm. Left camera at the rig origin,
  right camera at ``+baseline_mm`` along x; rectified (parallel optical axes), both pitched down by
  ``pitch_deg`` about x; the ground plane lies ``camera_height_mm`` below the cameras.
- ``Z`` is the depth along the optical axis (not the horizontal distance; :func:`ground_depth_mm`
  converts), disparity ``d = f_px B / Z > 0`` (left image x minus right image x).
- ``f_px = (cols / 2) / tan(fov / 2)`` from the horizontal field of view: it halves per pyramid level.
- Pixel rows are indices ``i`` whose centre lies at image coordinate ``i + 0.5`` (the convention of
  :func:`vtcsuite.scenes.geometry.pixel_rays`); the principal point is the image centre at full
  resolution (``level = 0``) and ``(1 - 2^-l) / 2`` px right of and below it at pyramid level ``l``
  (:func:`vtcsuite.imaging.pyramid_reduce` centres reduced pixel ``i`` on full-resolution pixel ``2^l i``):
  the functions that place a row take ``level``.
- Singular inputs of a formula (``d <= 0``, ``Z <= 0``, NaN) give NaN, silently. Bad parameters (a
  non-positive focal length, baseline, noise, window...) raise ``ValueError`` naming the argument and
  its value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq
from scipy.special import erfc, erfcinv, log_ndtr

from vtcsuite.imaging import focal_length_px

__all__ = ["ROW_EXPECTED_FA", "ROW_LOOKAHEAD", "ROW_P_D", "ROW_P_D_SEED_SIGMA", "ROW_SIGMA_Z", "seed_row", 
    "SEED_EXAMPLE",
    "STANDARD_GRAVITY_MM_S2",
    "SeedAssumptions",
    "SeedExample",
    "SeedRow",
    "depth_bias_mm",
    "depth_sigma_mm",
    "detect_obstacles",
    "detection_model",
    "disparity_px_for",
    "effective_n",
    "expected_false_alarms",
    "focal_length_px_for",
    "gaussian_tail",
    "ground_depth_mm",
    "height_above_ground_mm",
    "height_sigma_mm",
    "independent_windows",
    "p_any_false_alarm",
    "p_detection",
    "p_false_alarm",
    "principal_row_px",
    "reaction_time_for_s",
    "row_ray",
    "seed_example_assumptions",
    "stopping_distance_mm",
    "threshold_for_false_alarms_mm",
    "triangulate_depth_mm",
]

#: Standard gravity in mm/s^2 (decelerations quoted in g).
STANDARD_GRAVITY_MM_S2 = 9806.65


# ----------------------------------------------------------------------------------------------- checks
def _positive(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    bad = ~(a > 0) | ~np.isfinite(a)
    if np.any(bad):
        raise ValueError(f"{name} must be finite and > 0, got {name}={a[bad].ravel()[0]!r}")
    return a


def _non_negative(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    bad = ~(a >= 0) | ~np.isfinite(a)
    if np.any(bad):
        raise ValueError(f"{name} must be finite and >= 0, got {name}={a[bad].ravel()[0]!r}")
    return a


def _finite(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    bad = ~np.isfinite(a)
    if np.any(bad):
        raise ValueError(f"{name} must be finite, got {name}={a[bad].ravel()[0]!r}")
    return a


def _pitch(pitch_deg) -> float:
    p = float(_finite("pitch_deg", pitch_deg))
    if not -90.0 < p < 90.0:
        raise ValueError(f"pitch_deg must lie in (-90, 90) deg, got pitch_deg={pitch_deg!r}")
    return math.radians(p)


def _count(name: str, value) -> int:
    if isinstance(value, bool) or not float(value).is_integer() or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {name}={value!r}")
    return int(value)


def _window(window_px) -> tuple[int, int]:
    """``window_px``: an int (square) or (rows, cols), each a positive integer."""
    if np.ndim(window_px) == 0:
        w = _count("window_px", window_px)
        return w, w
    if len(window_px) != 2:
        raise ValueError(f"window_px must be an int or (rows, cols), got window_px={window_px!r}")
    return _count("window_px[0] (rows)", window_px[0]), _count("window_px[1] (cols)", window_px[1])


def _out(x: np.ndarray):
    return x[()] if x.ndim == 0 else x


# ----------------------------------------------------------------------------------------- triangulation
def focal_length_px_for(cols_px, fov_deg) -> float:
    r"""Focal length in pixels of a horizontal field of view.

    .. math:: f_{px} = \frac{\mathrm{cols}/2}{\tan(\mathrm{fov}/2)}

    Parameters
    ----------
    cols_px : int
        Image width in pixels (> 0). A pyramid level k of a ``cols`` image has ``cols / 2**k``, so
        ``f_px`` halves per level.
    fov_deg : float
        Horizontal field of view in degrees, in (0, 180).

    Returns
    -------
    float
        ``f_px`` in pixels. 40 deg: 87.92 px at 64 columns, 175.84 px at 128.
    """
    cols = float(_positive("cols_px", cols_px))
    fov = float(_positive("fov_deg", fov_deg))
    if not fov < 180.0:
        raise ValueError(f"fov_deg must lie in (0, 180), got fov_deg={fov_deg!r}")
    return focal_length_px(cols, fov)


def triangulate_depth_mm(disparity_px, f_px, baseline_mm):
    r"""Depth along the optical axis from disparity, rectified pinhole pair.

    .. math:: Z = \frac{f_{px} B}{d}

    Parameters
    ----------
    disparity_px : array_like
        Disparity ``d`` (left x minus right x) in pixels; ``d <= 0`` or NaN give NaN (no finite depth;
        invalid matches are NaN by the matchers' convention).
    f_px : float
        Focal length in pixels (> 0).
    baseline_mm : float
        Baseline ``B`` in mm (> 0).

    Returns
    -------
    ndarray or float
        ``Z`` in mm.
    """
    f = _positive("f_px", f_px)
    B = _positive("baseline_mm", baseline_mm)
    d = np.asarray(disparity_px, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        Z = np.where(d > 0, f * B / np.where(d > 0, d, 1.0), np.nan)
    return _out(np.asarray(Z, dtype=float))


def disparity_px_for(Z_mm, f_px, baseline_mm):
    r"""Disparity of a point at depth ``Z``: :math:`d = f_{px} B / Z` (px); ``Z <= 0`` gives NaN."""
    return triangulate_depth_mm(Z_mm, f_px, baseline_mm)  # the same hyperbola, d <-> Z


def depth_sigma_mm(Z_mm, sigma_d_px, f_px, baseline_mm):
    r"""Standard deviation of triangulated depth from disparity noise, to first order.

    .. math:: \sigma_Z = \left|\frac{\partial Z}{\partial d}\right| \sigma_d
              = \frac{f_{px} B}{d^2}\,\sigma_d = \frac{Z^2\,\sigma_d}{f_{px} B}

    Parameters
    ----------
    Z_mm : array_like
        Depth along the optical axis in mm; ``Z <= 0`` or NaN give NaN.
    sigma_d_px : array_like
        Standard deviation of disparity in pixels (>= 0), at the resolution whose ``f_px`` is given.
    f_px : float
        Focal length in pixels (> 0).
    baseline_mm : float
        Baseline in mm (> 0).

    Returns
    -------
    ndarray or float
        ``sigma_Z`` in mm.

    Notes
    -----
    Assumptions: rectified pinhole pair (``Z = f B / d`` exactly); disparity error zero-mean with
    standard deviation ``sigma_d``, independent of the true disparity; ``sigma_d / d`` small, so the
    linearisation holds (the relative error of this first-order sigma is of order
    ``(sigma_d / d)^2``). The second-order mean bias is :func:`depth_bias_mm`. Seed 001: 40 deg over 64
    columns (``f_px = 87.92``), ``B = 350``, ``sigma_d = 0.05``: ``sigma_Z(20 m) = 650 mm``; at 128
    columns 325 mm.

    Warnings
    --------
    ``sigma_d_px`` is in pixels of the resolution of ``f_px``: a disparity noise quoted at one pyramid
    level is twice as many pixels one level down in resolution (the range noise doubles).
    """
    f = _positive("f_px", f_px)
    B = _positive("baseline_mm", baseline_mm)
    s = _non_negative("sigma_d_px", sigma_d_px)
    Z = np.asarray(Z_mm, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(Z > 0, Z**2 * s / (f * B), np.nan)
    return _out(np.asarray(out, dtype=float))


def depth_bias_mm(Z_mm, sigma_d_px, f_px, baseline_mm):
    r"""Second-order mean bias of triangulated depth from zero-mean disparity noise.

    .. math:: E[Z] - Z \approx \frac{1}{2}\frac{\partial^2 Z}{\partial d^2}\sigma_d^2
              = \frac{f_{px} B}{d^3}\sigma_d^2 = \frac{Z^3\,\sigma_d^2}{(f_{px} B)^2}
              = Z \left(\frac{\sigma_d}{d}\right)^2

    Positive: ``Z = f B / d`` is convex in ``d``, so noise lengthens the mean range (Jensen). Same
    arguments and conventions as :func:`depth_sigma_mm`; result in mm (NaN where ``Z <= 0``).
    """
    f = _positive("f_px", f_px)
    B = _positive("baseline_mm", baseline_mm)
    s = _non_negative("sigma_d_px", sigma_d_px)
    Z = np.asarray(Z_mm, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(Z > 0, Z**3 * s**2 / (f * B) ** 2, np.nan)
    return _out(np.asarray(out, dtype=float))


# ------------------------------------------------------------------------------- ground-plane geometry
def ground_depth_mm(distance_mm, camera_height_mm, pitch_deg, point_height_mm=0.0):
    r"""Depth along the optical axis of a point ``distance_mm`` ahead (horizontally) of the camera.

    .. math:: Z = D\cos\theta + (H - h)\sin\theta

    ``D``: horizontal distance (mm), ``H``: camera height above the ground (mm, > 0), ``theta``: pitch
    down (deg), ``h``: the point's height above the ground (mm, default 0: on the ground).
    """
    H = float(_positive("camera_height_mm", camera_height_mm))
    th = _pitch(pitch_deg)
    D = np.asarray(distance_mm, dtype=float)
    h = np.asarray(point_height_mm, dtype=float)
    return _out(np.asarray(D * math.cos(th) + (H - h) * math.sin(th), dtype=float))


def principal_row_px(rows_px, level=0) -> float:
    r"""Row coordinate of the principal point of an image ``rows_px`` high at pyramid level ``level``.

    .. math:: c_y = \frac{\mathrm{rows}}{2} + \frac{1 - 2^{-l}}{2}

    (continuous coordinates, pixel centres at ``i + 0.5``): REDUCE keeps full-resolution pixels
    ``0, 2^l, 2 \cdot 2^l, ...`` (:func:`vtcsuite.imaging.pyramid_reduce`), so the full-resolution centre
    ``R / 2`` maps to ``(R / 2 + (2^l - 1) / 2) / 2^l``, below the reduced frame's centre. ``rows_px`` is
    the height *at that level*.
    """
    rows = _count("rows_px", rows_px)
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level < 0:
        raise ValueError(f"level must be an integer >= 0 (a pyramid level), got level={level!r}")
    return 0.5 * rows + 0.5 * (1.0 - 2.0 ** -int(level))


def row_ray(row_px, rows_px, f_px, *, level=0):
    r"""Normalised ray ``(x/z, y/z) = (0, y_n)`` of pixel row index ``row_px`` (centre at ``row + 0.5``).

    .. math:: y_n = \frac{(\mathrm{row} + 0.5) - c_y}{f_{px}}

    ``c_y``: :func:`principal_row_px` of ``rows_px`` at ``level`` (``rows / 2`` at full resolution).
    ``rows_px`` and ``f_px`` are those of the level. Returns ``y_n`` (dimensionless, positive below the
    principal point).
    """
    cy = principal_row_px(rows_px, level)
    f = float(_positive("f_px", f_px))
    r = np.asarray(row_px, dtype=float)
    return _out(np.asarray((r + 0.5 - cy) / f, dtype=float))


def _down_component(ray_y, ray_z, pitch_rad):
    """Downward (world-vertical) component of the camera-frame vector (., y, z) for a pitch down."""
    return ray_y * math.cos(pitch_rad) + ray_z * math.sin(pitch_rad)


def height_above_ground_mm(disparity_px, y_n, f_px, baseline_mm, camera_height_mm, pitch_deg):
    r"""Height above the ground plane of the point seen at normalised row ``y_n`` with disparity ``d``.

    The point is :math:`P = Z\,(x_n, y_n, 1)` with :math:`Z = f_{px} B / d`; the world's downward unit
    vector in the frame of a camera pitched down by :math:`\theta` is :math:`(0, \cos\theta, \sin\theta)`, so

    .. math:: h = H - Z\,(y_n\cos\theta + \sin\theta) = H - \frac{f_{px} B}{d}\,g, \qquad
              g = y_n\cos\theta + \sin\theta

    Parameters: ``disparity_px`` (px, ``<= 0`` gives NaN), ``y_n`` (:func:`row_ray`), ``f_px``,
    ``baseline_mm``, ``camera_height_mm`` (``H``, mm), ``pitch_deg``. Returns ``h`` in mm.
    """
    H = float(_positive("camera_height_mm", camera_height_mm))
    th = _pitch(pitch_deg)
    Z = np.asarray(triangulate_depth_mm(disparity_px, f_px, baseline_mm), dtype=float)
    g = _down_component(np.asarray(y_n, dtype=float), 1.0, th)
    return _out(np.asarray(H - Z * g, dtype=float))


def effective_n(window_px, correlation=None) -> float:
    r"""Effective number of independent samples in the mean over a window of correlated errors.

    For ``n`` errors of equal variance :math:`\sigma^2` and correlations :math:`\rho_{ij}`,

    .. math:: \operatorname{var}\Big(\frac{1}{n}\sum_i e_i\Big) = \frac{\sigma^2}{n^2}\sum_{ij}\rho_{ij}
              = \frac{\sigma^2}{n_{\mathrm{eff}}}, \qquad n_{\mathrm{eff}} = \frac{n^2}{\sum_{ij}\rho_{ij}}

    Parameters
    ----------
    window_px : int or (int, int)
        Window size, square or (rows, cols); ``n = rows * cols``.
    correlation : None, float or (array_like, array_like)
        ``None`` or 0: independent errors, ``n_eff = n``. A float ``rho`` in [0, 1]: every pair equally
        correlated, ``n_eff = n / (1 + (n - 1) rho)`` (``rho = 1``: no averaging gain). A pair
        ``(rho_x, rho_y)``: a separable autocorrelation of the error field, ``rho_x[k]`` the
        correlation at a lag of ``k`` columns (``rho_x[0] = 1``), ``rho_y[k]`` at ``k`` rows, zero beyond
        the arrays' ends (as measured by the matchers' ``disparity_statistics``); then
        :math:`\sum_{ij}\rho_{ij} = \big(\sum_{|k|<c}(c-|k|)\rho_x[|k|]\big)\big(\sum_{|l|<r}(r-|l|)\rho_y[|l|]\big)`.

    Returns
    -------
    float
        ``n_eff`` in [1, n] for non-negative correlations.
    """
    r, c = _window(window_px)
    n = r * c
    if correlation is None:
        return float(n)
    if np.isscalar(correlation) or (isinstance(correlation, np.ndarray) and correlation.ndim == 0):
        rho = float(correlation)
        if not 0.0 <= rho <= 1.0:
            raise ValueError(f"correlation must lie in [0, 1] (a scalar), got correlation={correlation!r}")
        return n / (1.0 + (n - 1) * rho)
    if len(correlation) != 2:
        raise ValueError(f"correlation must be None, a float or (rho_x, rho_y), got correlation={correlation!r}")

    def pair_sum(name, rho, m):
        rho = np.asarray(rho, dtype=float).ravel()
        if rho.size == 0 or not np.all(np.isfinite(rho)) or abs(rho[0] - 1.0) > 1e-9 or np.any(np.abs(rho) > 1):
            raise ValueError(f"{name} must start with 1 and hold finite values in [-1, 1], got {name}={rho!r}")
        lags = np.arange(m)
        k = np.zeros(m)
        k[: min(m, rho.size)] = rho[:m]
        return float(m * k[0] + 2.0 * np.sum((m - lags[1:]) * k[1:]))

    s = pair_sum("correlation[0] (rho_x)", correlation[0], c) * pair_sum("correlation[1] (rho_y)", correlation[1], r)
    if not s > 0:
        raise ValueError(f"correlation gives a non-positive variance of the window mean: {correlation!r}")
    return n * n / s


def height_sigma_mm(Z_mm, sigma_d_px, f_px, baseline_mm, camera_height_mm, pitch_deg, row_px=None, *,
                    rows_px=None, y_n=None, point_height_mm=0.0, window_px=1, correlation=None, level=0):
    r"""Noise of the detector's quantity: height above the ground plane, averaged over a window.

    Differentiating :func:`height_above_ground_mm`, :math:`h = H - (f_{px} B / d)\,g`, along a fixed
    pixel ray (``g = y_n cos(theta) + sin(theta)``, the downward component of the ray per unit depth):

    .. math:: \frac{\partial h}{\partial d} = \frac{f_{px} B}{d^2}\,g = \frac{Z^2 g}{f_{px} B},
              \qquad \sigma_h = \frac{Z^2 g}{f_{px} B}\,\sigma_d = g\,\sigma_Z

    For the point at height ``h_p`` on that ray, :math:`g = (H - h_p)/Z`, so
    :math:`\sigma_h = (H - h_p)\,\sigma_d / d = Z (H - h_p)\sigma_d / (f_{px} B)`: the range noise times the
    tangent of the ray's depression (grazing rays carry little height noise). The window mean over ``n``
    pixels with correlated disparity errors has :math:`\sigma_h/\sqrt{n_{\mathrm{eff}}}`
    (:func:`effective_n`).

    Parameters
    ----------
    Z_mm : array_like
        Depth of the point along the optical axis (mm); ``Z <= 0`` gives NaN.
    sigma_d_px, f_px, baseline_mm :
        As :func:`depth_sigma_mm`.
    camera_height_mm : float
        ``H``, mm above the ground plane (> 0).
    pitch_deg : float
        Pitch down of both optical axes (deg); enters only through the ray of ``row_px`` / ``y_n``.
    row_px : array_like, optional
        Pixel row index (needs ``rows_px``): the ray is that row's (``g`` from its ``y_n`` and the pitch),
        whatever the point's height. Without ``row_px`` or ``y_n``: ``g = (H - point_height_mm) / Z``.
    rows_px : int, optional
        Image height in pixels (for ``row_px``), at ``level``.
    level : int
        Pyramid level of ``row_px`` (its principal point: :func:`principal_row_px`; default 0).
    y_n : array_like, optional
        Normalised ray row coordinate (instead of ``row_px``).
    point_height_mm : array_like
        Height of the point above the ground (mm) when no ray is given; 0 = a ground pixel.
    window_px, correlation :
        The averaging window and the errors' correlation, as :func:`effective_n`.

    Returns
    -------
    ndarray or float
        ``sigma_h`` in mm, first order (same assumptions as :func:`depth_sigma_mm`; the window's
        pixels are taken to share the centre pixel's ``g`` and ``Z``, exact for a window one row high on
        the ground, first-order otherwise).
    """
    H = float(_positive("camera_height_mm", camera_height_mm))
    th = _pitch(pitch_deg)
    sigma_Z = np.asarray(depth_sigma_mm(Z_mm, sigma_d_px, f_px, baseline_mm), dtype=float)
    Z = np.asarray(Z_mm, dtype=float)
    if row_px is not None and y_n is not None:
        raise ValueError(f"give row_px or y_n, not both (row_px={row_px!r}, y_n={y_n!r})")
    if row_px is not None:
        if rows_px is None:
            raise ValueError(f"row_px needs rows_px (the image height), got row_px={row_px!r}, rows_px=None")
        y_n = row_ray(row_px, rows_px, f_px, level=level)
    if y_n is not None:
        g = _down_component(np.asarray(y_n, dtype=float), 1.0, th)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            g = (H - np.asarray(point_height_mm, dtype=float)) / np.where(Z > 0, Z, np.nan)
    n_eff = effective_n(window_px, correlation)
    return _out(np.asarray(np.abs(g) * sigma_Z / math.sqrt(n_eff), dtype=float))


# ----------------------------------------------------------------------------------- detection theory
def gaussian_tail(x):
    r"""Upper tail of the standard normal distribution, :math:`Q(x) = \frac{1}{2}\operatorname{erfc}(x/\sqrt 2)`."""
    return _out(np.asarray(0.5 * erfc(np.asarray(x, dtype=float) / math.sqrt(2.0)), dtype=float))


def p_detection(obstacle_height_mm, threshold_mm, sigma_mm):
    r"""Probability that a window on an obstacle fires: its measured mean height exceeds the threshold.

    The measured window mean is Gaussian around the true mean height ``h`` with standard deviation
    ``sigma`` (:func:`height_sigma_mm` on the obstacle's pixels):

    .. math:: P_D = P(\hat h > t) = Q\!\left(\frac{t - h}{\sigma}\right)
              = \Phi\!\left(\frac{h - t}{\sigma}\right)

    Parameters: ``obstacle_height_mm`` ``h`` (the window's true mean height above the ground, mm),
    ``threshold_mm`` ``t`` (mm), ``sigma_mm`` (> 0, mm). Returns a probability in [0, 1].
    """
    s = _positive("sigma_mm", sigma_mm)
    h = np.asarray(obstacle_height_mm, dtype=float)
    t = np.asarray(threshold_mm, dtype=float)
    return gaussian_tail((t - h) / s)


def p_false_alarm(threshold_mm, sigma_mm):
    r"""Probability that a window on flat ground fires: :math:`P_{FA} = Q(t / \sigma)`.

    The true height of a ground window is 0, its measured mean Gaussian with ``sigma_mm`` (> 0, mm)
    (:func:`height_sigma_mm` of a ground pixel); ``threshold_mm`` ``t`` in mm.
    """
    s = _positive("sigma_mm", sigma_mm)
    return gaussian_tail(np.asarray(threshold_mm, dtype=float) / s)


def expected_false_alarms(n_windows, p_fa):
    r"""Expected number of false alarms over ``n_windows`` ground windows: :math:`E[N_{FA}] = N\,P_{FA}`.

    Linearity of expectation: it holds whatever the correlation between windows. ``n_windows`` >= 0 (a
    count, may be fractional as an average); ``p_fa`` in [0, 1]. For the number of *independent*
    windows of an image region use :func:`independent_windows`.
    """
    N = _non_negative("n_windows", n_windows)
    p = np.asarray(p_fa, dtype=float)
    bad = ~((p >= 0) & (p <= 1))
    if np.any(bad):
        raise ValueError(f"p_fa must lie in [0, 1], got p_fa={p[bad].ravel()[0]!r}")
    return _out(np.asarray(N * p, dtype=float))


def p_any_false_alarm(n_windows, p_fa):
    r"""Probability of at least one false alarm among ``n_windows`` independent windows: :math:`1 - (1 - P_{FA})^N`."""
    N = _non_negative("n_windows", n_windows)
    p = np.asarray(expected_false_alarms(1.0, p_fa), dtype=float)  # validates p_fa
    return _out(np.asarray(-np.expm1(N * np.log1p(-np.minimum(p, 1.0 - 1e-300))), dtype=float))


def threshold_for_false_alarms_mm(sigma_mm, n_windows, expected_fa):
    r"""Threshold that gives ``expected_fa`` false alarms over ``n_windows``: :math:`t = \sigma\,Q^{-1}(E/N)`."""
    s = _positive("sigma_mm", sigma_mm)
    N = _positive("n_windows", n_windows)
    E = _positive("expected_fa", expected_fa)
    p = E / N
    if np.any(p >= 1):
        raise ValueError(f"expected_fa must be < n_windows, got expected_fa={expected_fa!r}, n_windows={n_windows!r}")
    return _out(np.asarray(s * math.sqrt(2.0) * erfcinv(2.0 * p), dtype=float))


def independent_windows(region_px, window_px) -> int:
    r"""Number of non-overlapping windows that tile an image region: :math:`\lfloor R/r\rfloor\lfloor C/c\rfloor`.

    ``region_px``: (rows, cols) of the region (the seed's "image window"); ``window_px``: int or
    (rows, cols). Sliding windows overlap and their false alarms come in clusters; the tiling count is
    the number of (nearly) independent trials when the errors' correlation length is below a window.
    """
    if np.ndim(region_px) != 1 or len(region_px) != 2:
        raise ValueError(f"region_px must be (rows, cols), got region_px={region_px!r}")
    R = _count("region_px[0] (rows)", region_px[0])
    C = _count("region_px[1] (cols)", region_px[1])
    r, c = _window(window_px)
    return (R // r) * (C // c)


# ------------------------------------------------------------------------------------------ kinematics
def stopping_distance_mm(speed_mm_s, reaction_time_s, deceleration_mm_s2):
    r"""Distance to stop: travel at constant speed for the reaction time, then brake uniformly.

    .. math:: s = v\,t_r + \frac{v^2}{2a}

    Parameters: ``speed_mm_s`` ``v`` (>= 0), ``reaction_time_s`` ``t_r`` (>= 0: perception, planning
    and actuation latency), ``deceleration_mm_s2`` ``a`` (> 0). Returns mm. 10 km/h = 2777.8 mm/s.
    """
    v = _non_negative("speed_mm_s", speed_mm_s)
    t = _non_negative("reaction_time_s", reaction_time_s)
    a = _positive("deceleration_mm_s2", deceleration_mm_s2)
    return _out(np.asarray(v * t + v**2 / (2.0 * a), dtype=float))


def reaction_time_for_s(distance_mm, speed_mm_s, deceleration_mm_s2):
    r"""Reaction time that makes :func:`stopping_distance_mm` equal ``distance_mm``: :math:`t_r = (s - v^2/2a)/v`.

    NaN where braking alone needs more than ``distance_mm``.
    """
    s = _non_negative("distance_mm", distance_mm)
    v = _positive("speed_mm_s", speed_mm_s)
    a = _positive("deceleration_mm_s2", deceleration_mm_s2)
    t = (s - v**2 / (2.0 * a)) / v
    return _out(np.asarray(np.where(t >= 0, t, np.nan), dtype=float))


# ----------------------------------------------------------------------------------- the whole model
def detection_model(Z_mm, obstacle_height_mm, *, rows_px, cols_px, fov_deg, baseline_mm, sigma_d_px,
                    camera_height_mm, pitch_deg, threshold_mm, window_px, n_windows, correlation=None,
                    signal_fraction=1.0, level=0) -> dict:
    r"""Detection and false-alarm model of the simple detector at depth ``Z``.

    A window fires where its mean height above the ground exceeds ``threshold_mm`` (:func:`detect_obstacles`).
    On the ground at depth ``Z`` the window's noise is :func:`height_sigma_mm` with ``g = H / Z``; on an
    obstacle of height ``h`` whose window's true mean height is ``signal = signal_fraction * h``, it is
    the same with ``g = (H - signal) / Z``. Then :math:`P_D = \Phi((s - t)/\sigma_{obst})`,
    :math:`P_{FA} = Q(t / \sigma_h)`, :math:`E[N_{FA}] = N P_{FA}`.

    Parameters
    ----------
    Z_mm : array_like
        Depth of the obstacle's base (and of the ground windows) along the optical axis, mm
        (:func:`ground_depth_mm` converts a horizontal distance).
    obstacle_height_mm : array_like
        ``h``, mm.
    rows_px, cols_px : int
        The resolution analysed (``f_px`` from ``cols_px`` and ``fov_deg``; ``rows_px`` places the row).
    fov_deg, baseline_mm, sigma_d_px, camera_height_mm, pitch_deg :
        Rig and disparity noise (``sigma_d_px`` in pixels of this resolution).
    threshold_mm : float
        Detector threshold on the window-mean height (mm).
    window_px : int or (int, int)
        Detector window.
    n_windows : float
        Ground windows in the image region over which false alarms are counted.
    correlation :
        Error correlation, as :func:`effective_n`.
    signal_fraction : float
        Fraction of ``h`` that is the window's true mean height on the obstacle: 1 for a window within the
        obstacle's top rows, 0.5 for a window spanning its vertical face from base to top.
    level : int
        Pyramid level that ``rows_px`` x ``cols_px`` is (default 0): places ``row_px`` relative to the
        level's principal point (:func:`principal_row_px`); the probabilities do not depend on it.

    Returns
    -------
    dict
        ``p_d``, ``p_fa``, ``expected_fa``, ``p_any_fa`` (independent windows), ``sigma_h_mm`` (ground
        window), ``sigma_h_obstacle_mm``, ``sigma_z_mm`` (one pixel), ``f_px``, ``disparity_px``,
        ``n_eff``, ``row_px`` (row index where the ground at ``Z`` is imaged; outside ``[-0.5, rows -
        0.5]`` it is not in view), ``in_view``.
    """
    rows = _count("rows_px", rows_px)
    f = focal_length_px_for(_count("cols_px", cols_px), fov_deg)
    H = float(_positive("camera_height_mm", camera_height_mm))
    th = _pitch(pitch_deg)
    h = _non_negative("obstacle_height_mm", obstacle_height_mm)
    frac = float(_non_negative("signal_fraction", signal_fraction))
    if frac > 1:
        raise ValueError(f"signal_fraction must lie in [0, 1], got signal_fraction={signal_fraction!r}")
    Z = np.asarray(Z_mm, dtype=float)
    common = {"window_px": window_px, "correlation": correlation}
    sigma_g = np.asarray(height_sigma_mm(Z, sigma_d_px, f, baseline_mm, H, pitch_deg, **common), dtype=float)
    signal = frac * h
    sigma_o = np.asarray(height_sigma_mm(Z, sigma_d_px, f, baseline_mm, H, pitch_deg, point_height_mm=signal,
                                         **common), dtype=float)
    t = _finite("threshold_mm", threshold_mm)
    p_d = p_detection(signal, t, sigma_o)
    p_fa = p_false_alarm(t, sigma_g)
    with np.errstate(divide="ignore", invalid="ignore"):
        y_n = (H / Z - math.sin(th)) / math.cos(th)
    row = principal_row_px(rows, level) + f * y_n - 0.5  # the row index i whose centre i + 0.5 sees y_n
    return {
        "p_d": _out(np.asarray(p_d)), "p_fa": _out(np.asarray(p_fa)),
        "expected_fa": expected_false_alarms(n_windows, p_fa), "p_any_fa": p_any_false_alarm(n_windows, p_fa),
        "sigma_h_mm": _out(sigma_g), "sigma_h_obstacle_mm": _out(sigma_o),
        "sigma_z_mm": depth_sigma_mm(Z, sigma_d_px, f, baseline_mm), "f_px": f,
        "disparity_px": disparity_px_for(Z, f, baseline_mm), "n_eff": effective_n(window_px, correlation),
        "row_px": _out(np.asarray(row)), "in_view": _out(np.asarray((row >= -0.5) & (row <= rows - 0.5))),
    }


# ------------------------------------------------------------------------------------------ the detector
def detect_obstacles(height_map_mm, valid_mask=None, *, threshold_mm, window_px, min_valid_fraction=1.0,
                     tiled=False) -> np.ndarray:
    r"""The simple detector on range data: a window fires where its mean height above ground exceeds the threshold.

    .. math:: \mathrm{fire}(W) = \Big[\frac{1}{|W_v|}\sum_{p \in W_v} h(p) > t\Big], \qquad
              |W_v| \ge \mathrm{min\_valid\_fraction}\cdot|W|

    ``W_v``: the window's valid pixels.

    Parameters
    ----------
    height_map_mm : (rows, cols) array_like
        Measured height above the ground plane per pixel (mm); NaN = no range.
    valid_mask : (rows, cols) bool array_like, optional
        Pixels with valid range; default: the finite entries. Non-finite heights are never valid.
    threshold_mm : float
        Threshold ``t`` (mm).
    window_px : int or (int, int)
        Window (rows, cols).
    min_valid_fraction : float
        A window with fewer valid pixels than this fraction of its size never fires (in (0, 1]).
    tiled : bool
        False: sliding windows; the result has the map's shape and ``out[i, j]`` is the window whose
        top-left pixel is ``(i - (r - 1) // 2, j - (c - 1) // 2)`` (centred for odd sizes); windows that do
        not fit in the map are False. True: non-overlapping tiles from the top-left corner; the result
        has shape ``(rows // r, cols // c)``.

    Returns
    -------
    ndarray of bool
    """
    h = np.asarray(height_map_mm, dtype=float)
    if h.ndim != 2:
        raise ValueError(f"height_map_mm must be 2-D (rows, cols), got {h.ndim}-D shape {h.shape}")
    valid = np.isfinite(h)
    if valid_mask is not None:
        m = np.asarray(valid_mask)
        if m.shape != h.shape:
            raise ValueError(f"valid_mask must have the height map's shape {h.shape}, got {m.shape}")
        valid &= m.astype(bool)
    t = float(_finite("threshold_mm", threshold_mm))
    frac = float(_positive("min_valid_fraction", min_valid_fraction))
    if frac > 1:
        raise ValueError(f"min_valid_fraction must lie in (0, 1], got min_valid_fraction={min_valid_fraction!r}")
    r, c = _window(window_px)
    R, C = h.shape
    vals = np.where(valid, h, 0.0)
    need = frac * r * c - 1e-9
    if tiled:
        nr, nc = R // r, C // c
        s = vals[: nr * r, : nc * c].reshape(nr, r, nc, c).sum(axis=(1, 3))
        n = valid[: nr * r, : nc * c].reshape(nr, r, nc, c).sum(axis=(1, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            return (n >= need) & (n > 0) & (s > t * n)
    out = np.zeros(h.shape, dtype=bool)
    if r > R or c > C:
        return out

    def box_sum(a):
        S = np.zeros((R + 1, C + 1))
        S[1:, 1:] = np.cumsum(np.cumsum(a, axis=0), axis=1)
        return S[r:, c:] - S[:-r, c:] - S[r:, :-c] + S[:-r, :-c]  # (R - r + 1, C - c + 1), by top-left

    s, n = box_sum(vals), np.rint(box_sum(valid.astype(float)))
    fire = (n >= need) & (n > 0) & (s > t * n)
    i0, j0 = (r - 1) // 2, (c - 1) // 2
    out[i0: i0 + fire.shape[0], j0: j0 + fire.shape[1]] = fire
    return out


# ------------------------------------------------------------------------------------- the seed's numbers
@dataclass(frozen=True)
class SeedExample:
    """The numbers the seed states (``shared/seeds/001``, first part), in the suite's units."""

    full_resolution_px: tuple = (480, 512)
    resolutions_px: tuple = ((60, 64), (120, 128))  # (rows, cols), pyramid levels 3 and 2
    n_stereo_pairs: int = 850
    sigma_d_modal_max_px: float = 0.05      # "modal value of the sample standard deviation ... less than 0.05 px"
    fov_deg: float = 40.0
    baseline_mm: float = 350.0
    sigma_range_mm: tuple = (250.0, 500.0)  # "between 25 and 50 cm"
    sigma_range_at_mm: float = 20000.0      # "at a distance of 20 m"
    speed_km_h: float = 10.0
    obstacle_height_mm: float = 300.0
    lookahead_mm: float = 8400.0
    p_d: tuple = (0.89, 0.99)               # per resolutions_px
    expected_fa: tuple = (9.0, 0.03)        # "over a reasonably sized image window"

    @property
    def speed_mm_s(self) -> float:
        return self.speed_km_h * 1e6 / 3600.0


#: The seed's stated numbers.
SEED_EXAMPLE = SeedExample()


#: The stable keys of the rows of :func:`seed_example_assumptions` (their labels are formatted from
#: :data:`SEED_EXAMPLE`, so a reader looks a row up by key and resolution, never by its label).
ROW_SIGMA_Z, ROW_LOOKAHEAD, ROW_P_D, ROW_EXPECTED_FA, ROW_P_D_SEED_SIGMA = (
    "sigma_z_at_range", "lookahead", "p_d", "expected_fa", "p_d_seed_sigma_d")


@dataclass(frozen=True)
class SeedRow:
    """One line of a "seed says / model gives" table."""

    quantity: str
    resolution: str        # "60x64", "120x128" or "-"
    seed: str              # as the seed states it
    model: float           # what the model gives under `assumption`
    unit: str
    assumption: str
    agrees: bool           # model within the seed's stated rounding or bounds
    key: str = ""          # one of the ROW_* keys


def seed_row(rows, key: str, resolution: str):
    """The row ``key`` at ``resolution`` of a seed table (SeedRows or their dicts); a ``KeyError`` naming
    both when there is none (a silent None would drop a finding from the report)."""
    for r in rows:
        k, res = (r["key"], r["resolution"]) if isinstance(r, dict) else (r.key, r.resolution)
        if k == key and res.replace(" ", "") == resolution.replace(" ", ""):
            return r
    raise KeyError(f"the seed table has no row {key!r} at {resolution!r}")


@dataclass(frozen=True)
class SeedAssumptions:
    """Assumptions that reproduce the seed's example (:func:`seed_example_assumptions`)."""

    camera_height_mm: float
    pitch_deg: float
    window_px: int
    signal_fraction: float
    windows_ratio: float                # n_windows(120x128) / n_windows(60x64)
    threshold_mm: float
    sigma_d_px: float                   # effective disparity noise the detection numbers need (both levels)
    n_windows: tuple                    # per resolution
    Z_mm: float                         # depth of the look-ahead point
    reaction_time_s: float
    deceleration_mm_s2: float
    rows: tuple = field(default_factory=tuple)
    alternatives: dict = field(default_factory=dict)


def _seed_level(rows_px: int) -> int:
    """The pyramid level of the seed's full frame that is ``rows_px`` high (480 -> 0, 120 -> 2, 60 -> 3)."""
    return round(math.log2(SEED_EXAMPLE.full_resolution_px[0] / rows_px))


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def seed_example_assumptions(*, camera_height_mm: float = 2000.0, pitch_deg: float | None = None,
                             window_px: int = 1, signal_fraction: float = 1.0, windows_ratio: float = 4.0,
                             deceleration_mm_s2: float = 0.5 * STANDARD_GRAVITY_MM_S2) -> SeedAssumptions:
    r"""The assumptions that reproduce :data:`SEED_EXAMPLE`, fitted where the seed leaves them open.

    - Range noise at 20 m: computed from the seed's own parameters (``sigma_d = 0.05`` px, 40 deg, 35 cm)
      at both resolutions; no fit (the rows show whether 25-50 cm follows).
    - Look-ahead 8.4 m at 10 km/h: ``deceleration_mm_s2`` adopted (default 0.5 g), the reaction time
      solved from :func:`stopping_distance_mm`.
    - Detection: the model of :func:`detection_model` with ``camera_height_mm``, ``pitch_deg`` (default:
      the optical axis meets the ground at 20 m), ``window_px`` and ``signal_fraction`` given;
      ``n_windows(120x128) = windows_ratio * n_windows(60x64)`` (4: the same image region tiled by
      windows of the same size in pixels). Three unknowns are solved from three of the seed's numbers
      (P_D and E[FA] at 60x64, E[FA] at 120x128): one threshold in mm for both resolutions, the window
      count, and the effective disparity noise ``sigma_d`` (pixels at each level, the same value at both).
      The fourth number, P_D at 120x128, is then a check (the model's ``sigma_h`` halves per level).
    """
    S = SEED_EXAMPLE
    H = float(_positive("camera_height_mm", camera_height_mm))
    if pitch_deg is None:
        pitch_deg = math.degrees(math.atan2(H, S.sigma_range_at_mm))
    _pitch(pitch_deg)
    h = S.obstacle_height_mm
    k = float(_positive("windows_ratio", windows_ratio))
    rows: list[SeedRow] = []
    labels = [f"{r}x{c}" for r, c in S.resolutions_px]
    fpx = [focal_length_px_for(c, S.fov_deg) for _, c in S.resolutions_px]

    # 1. range noise at 20 m from the seed's own parameters
    lo, hi = S.sigma_range_mm
    for lab, f in zip(labels, fpx):
        sz = float(depth_sigma_mm(S.sigma_range_at_mm, S.sigma_d_modal_max_px, f, S.baseline_mm))
        need = [x * f * S.baseline_mm / S.sigma_range_at_mm**2 for x in (lo, hi)]
        cm = f"{lo / 10:g}-{hi / 10:g} cm"
        rows.append(SeedRow(f"sigma_Z at {S.sigma_range_at_mm / 1000:g} m", lab, cm, sz, "mm",
                            f"sigma_d = {S.sigma_d_modal_max_px:g} px, f_px = {f:.2f} ({S.fov_deg:g} deg over the "
                            f"columns), B = {S.baseline_mm:g} mm; {cm} needs sigma_d = {need[0]:.4f}-{need[1]:.4f} px "
                            "here", bool(lo <= sz <= hi), key=ROW_SIGMA_Z))

    # 2. the look-ahead
    v = S.speed_mm_s
    t_r = float(reaction_time_for_s(S.lookahead_mm, v, deceleration_mm_s2))
    s = float(stopping_distance_mm(v, t_r, deceleration_mm_s2))
    rows.append(SeedRow(f"look-ahead (stopping distance) at {S.speed_km_h:g} km/h", "-", f"{S.lookahead_mm / 1000:g} m",
                        s, "mm", f"reaction time {t_r:.3f} s (solved), deceleration {deceleration_mm_s2 / 1000:.3f} "
                        f"m/s^2 ({deceleration_mm_s2 / STANDARD_GRAVITY_MM_S2:.2f} g, adopted)",
                        abs(s - S.lookahead_mm) < 50, key=ROW_LOOKAHEAD))
    alternatives = {
        "reaction_time_s for deceleration_g": {g: float(reaction_time_for_s(S.lookahead_mm, v,
                                                                          g * STANDARD_GRAVITY_MM_S2))
                                               for g in (0.1, 0.2, 0.3, 0.5, 0.7, 1.0)},
        "deceleration_mm_s2 for reaction_time_s": {tr: float(v**2 / (2 * (S.lookahead_mm - v * tr)))
                                                   for tr in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5)},
        "travel time over the look-ahead at constant speed (s)": S.lookahead_mm / v,
    }

    # 3. detection: solve threshold, window count and sigma_d
    Z = float(ground_depth_mm(S.lookahead_mm, H, pitch_deg))
    pd60, (fa60, fa120) = S.p_d[0], S.expected_fa
    frac = float(signal_fraction)
    signal = frac * h
    a60 = math.sqrt(2.0) * float(erfcinv(2.0 * (1.0 - pd60)))  # Phi^-1(P_D)
    ratio_sigma = fpx[1] / fpx[0]  # sigma_h(60) / sigma_h(120) = 2: sigma_h ~ 1/f at a fixed pixel window

    def solve_b(kk):  # b = t / sigma_g(60x64) from E_FA(60) / E_FA(120) = Q(b) / (kk Q(2 b))
        return brentq(lambda x: float(log_ndtr(-x) - log_ndtr(-ratio_sigma * x)) - math.log(kk * fa60 / fa120),
                      1e-9, 30.0)

    b = solve_b(k)
    n60 = fa60 / float(gaussian_tail(b))
    # h_s - t = a60 sigma_o, sigma_o = sigma_g (H - h_s)/H, t = b sigma_g
    sigma_g60 = signal / (b + a60 * (H - signal) / H)
    t = b * sigma_g60
    unit = float(height_sigma_mm(Z, 1.0, fpx[0], S.baseline_mm, H, pitch_deg, window_px=window_px))
    sigma_d = sigma_g60 / unit
    n_windows = (n60, k * n60)
    common = {"fov_deg": S.fov_deg, "baseline_mm": S.baseline_mm, "sigma_d_px": sigma_d, "camera_height_mm": H,
              "pitch_deg": pitch_deg, "threshold_mm": t, "window_px": window_px, "signal_fraction": frac}
    how = (f"H = {H:.0f} mm, pitch {pitch_deg:.2f} deg, Z = {Z:.0f} mm, window {window_px} px, threshold "
           f"{t:.1f} mm, sigma_d = {sigma_d:.4f} px (fitted)")
    for (r_, c_), lab, N, pd, fa in zip(S.resolutions_px, labels, n_windows, S.p_d, S.expected_fa):
        m = detection_model(Z, h, rows_px=r_, cols_px=c_, n_windows=N, level=_seed_level(r_), **common)
        rows.append(SeedRow(f"P_D ({S.obstacle_height_mm / 10:g} cm at {S.lookahead_mm / 1000:g} m)", lab, f"{pd}",
                            float(m["p_d"]), "", how, abs(float(m["p_d"]) - pd) <= 0.005 + 1e-12, key=ROW_P_D))
        rows.append(SeedRow("expected false alarms", lab, f"{fa}", float(m["expected_fa"]), "",
                            f"{N:.1f} ground windows (fitted; ratio {k:g} between levels)",
                            abs(float(m["expected_fa"]) - fa) <= 0.5 * 10 ** math.floor(math.log10(fa)) + 1e-12,
                            key=ROW_EXPECTED_FA))
    # what the seed's own sigma_d would give with the same threshold and windows
    for (r_, c_), lab, N in zip(S.resolutions_px, labels, n_windows):
        m = detection_model(Z, h, rows_px=r_, cols_px=c_, n_windows=N,
                            **{**common, "sigma_d_px": S.sigma_d_modal_max_px})
        pd = S.p_d[S.resolutions_px.index((r_, c_))]
        rows.append(SeedRow(f"P_D if sigma_d were the seed's {S.sigma_d_modal_max_px:g} px", lab, f"{pd}",
                            float(m["p_d"]), "", f"same H, threshold and windows; sigma_h = "
                            f"{float(m['sigma_h_mm']):.1f} mm, E[FA] = {_fmt(float(m['expected_fa']))}",
                            abs(float(m["p_d"]) - pd) <= 0.005, key=ROW_P_D_SEED_SIGMA))
    H_needed = sigma_g60 / float(height_sigma_mm(Z, S.sigma_d_modal_max_px, fpx[0], S.baseline_mm, 1.0, pitch_deg,
                                                 window_px=window_px))
    alternatives["camera height for the fitted ground sigma_h with sigma_d = 0.05 px (mm)"] = H_needed
    alternatives["sigma_h of a ground window at 60x64 (mm)"] = sigma_g60
    alternatives["threshold / obstacle height"] = t / h
    alternatives["t / sigma_h at 60x64"] = b
    for kk in (1.0, 4.0):
        bb = solve_b(kk)
        alternatives[f"windows_ratio {kk:g}: t / sigma_h(60x64), n_windows(60x64)"] = (bb, fa60 / float(
            gaussian_tail(bb)))
    return SeedAssumptions(camera_height_mm=H, pitch_deg=float(pitch_deg), window_px=window_px,
                           signal_fraction=frac, windows_ratio=k, threshold_mm=t, sigma_d_px=sigma_d,
                           n_windows=n_windows, Z_mm=Z, reaction_time_s=t_r, deceleration_mm_s2=deceleration_mm_s2,
                           rows=tuple(rows), alternatives=alternatives)
