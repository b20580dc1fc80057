r"""Time-to-collision from first-order models of the motion field (Meyer, ``shared/seeds/001``).

Conventions (Meyer, Section II). Pinhole camera at the origin, optical axis Z, image coordinates
``x = f_x X/Z + x_c``, ``y = f_y Y/Z + y_c`` (pixels; y grows downwards with row index). A planar
patch ``Z = Z0 + Z_X X + Z_Y Y`` moves *relative to the camera* with translation ``T = (U, V, W)``
and rotation ``Omega = (A, B, C)``: ``dP/dt = T + Omega x P``. The time-to-collision of a point is
``tau_c = -Z / W`` (positive while approaching, ``W < 0``), Eq. 6:

.. math:: \tau_c(x, y) = -\frac{Z_0}{W}\, \frac{1}{1 - Z_X \tilde x - Z_Y \tilde y},
          \qquad \tilde x = \frac{x - x_c}{f_x},\ \tilde y = \frac{y - y_c}{f_y}

First-order coefficients (Eq. 4): ``u0 = U/Z0 + B``, ``u_x = -Z_X U/Z0 - W/Z0``,
``u_y = -Z_Y U/Z0 - C``, ``v0 = V/Z0 - A``, ``v_x = -Z_X V/Z0 + C``... (see
:func:`first_order_coefficients`). The affine model of the image flow (Eq. 7) in pixels per second,
with pixel coordinates taken from the principal point (``x' = x - x_c``, ``y' = y - y_c``), is
``u = a1 + a2 x' + a3 y'``, ``v = a4 + a5 x' + a6 y'`` with (Eq. 8)
``a1 = f_x u0, a2 = u_x, a3 = (f_x/f_y) u_y, a4 = f_y v0, a5 = (f_y/f_x) v_x, a6 = v_y``.
(The paper prints ``a4 = f_x [...]``; the derivation from Eq. 3 gives ``f_y``.)

Pipeline: :func:`estimate_affine` (coarse-to-fine, Eqs. 9-10, Fig. 2) per frame pair ->
:func:`kalman_cv` per coefficient (state ``(a_i, da_i/dt)``, Section III) ->
:func:`coefficients_from_affine` (Eq. 8 inverted) -> :func:`recover_v0` (closed form for V = 0,
Section II-B) -> :func:`ttc_from_structure` (Eq. 6). Baselines: :func:`ttc_two_over_div` and
:func:`ttc_direct_horn` (Horn, Fang and Masaki 2007, case of a fronto-parallel plane approached
along the optical axis).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from vtcsuite.imaging import Intrinsics

__all__ = ["Intrinsics", "coefficients_from_affine", "affine_from_coefficients", "estimate_affine",
           "first_order_coefficients", "gaussian_pyramid", "kalman_cv", "recover_v0", "ttc_direct_horn",
           "ttc_from_structure", "ttc_two_over_div", "warp_affine"]


def first_order_coefficients(U, V, W, A, B, C, Z0, Z_X, Z_Y):
    """Eq. 4: ``(u0, v0, u_x, u_y, v_x, v_y)`` (1/s) from the 3-D motion and the plane."""
    u0 = U / Z0 + B
    v0 = V / Z0 - A
    u_x = -Z_X * U / Z0 - W / Z0
    u_y = -Z_Y * U / Z0 - C
    v_x = -Z_X * V / Z0 + C
    v_y = -Z_Y * V / Z0 - W / Z0
    return u0, v0, u_x, u_y, v_x, v_y


def u0_dot(U, V, W, A, B, C, Z0, Z_X, Z_Y):
    """Time derivative of ``u0`` for constant motion (Subbarao & Waxman, quoted by Meyer):
    ``u0' = -(U/Z0) (W/Z0 - Z_X (B + U/Z0) + Z_Y (A - V/Z0))``."""
    return -(U / Z0) * (W / Z0 - Z_X * (B + U / Z0) + Z_Y * (A - V / Z0))


def affine_from_coefficients(c, K: Intrinsics):
    """Eq. 8 with coordinates from the principal point: ``a1..a6`` from ``(u0, v0, u_x, u_y, v_x, v_y)``."""
    u0, v0, u_x, u_y, v_x, v_y = c
    return np.array([K.fx * u0, u_x, K.fx / K.fy * u_y, K.fy * v0, K.fy / K.fx * v_x, v_y], dtype=float)


def coefficients_from_affine(a, K: Intrinsics):
    """Eq. 8 inverted: ``(u0, v0, u_x, u_y, v_x, v_y)`` from ``a`` (last axis of length 6)."""
    a = np.asarray(a, dtype=float)
    return (a[..., 0] / K.fx, a[..., 3] / K.fy, a[..., 1], a[..., 2] * K.fy / K.fx, a[..., 4] * K.fx / K.fy, a[..., 5])


def recover_v0(u0, v0, u_x, u_y, v_x, v_y, u0_rate, *, eps=1e-12):
    """Closed-form 3-D recovery for ``V = 0`` (Section II-B, after Subbarao and Waxman).

    Returns a dict with ``U_over_Z0``, ``W_over_Z0``, ``Z_X``, ``Z_Y`` (arrays broadcast).

    Degenerate cases named by the paper: ``W = 0`` (``v_y = 0``): ``U/Z0``, ``Z_X`` and ``Z_Y``
    cannot be recovered; they are NaN and ``W/Z0 = 0`` (infinite time-to-collision).
    ``U = 0`` (denominator ``D = u0' + u0 (u_x - v_y) + v0 (v_x + u_y)`` vanishes): the motion is
    recovered (``U/Z0 = 0``, ``W/Z0``) but the orientation is not: ``Z_X``, ``Z_Y`` are NaN.
    """
    u0, v0, u_x, u_y, v_x, v_y, u0_rate = np.broadcast_arrays(*map(lambda x: np.asarray(x, float),
                                                                   (u0, v0, u_x, u_y, v_x, v_y, u0_rate)))
    D = u0_rate + u0 * (u_x - v_y) + v0 * (v_x + u_y)
    with np.errstate(divide="ignore", invalid="ignore"):
        U = np.where(np.abs(v_y) > eps, D / v_y, np.nan)
        ZX = np.where((np.abs(D) > eps) & (np.abs(v_y) > eps), (v_y - u_x) * v_y / D, np.nan)
        ZY = np.where((np.abs(D) > eps) & (np.abs(v_y) > eps), -(v_x + u_y) * v_y / D, np.nan)
    return {"U_over_Z0": U, "W_over_Z0": -v_y, "Z_X": ZX, "Z_Y": ZY}


def ttc_from_structure(W_over_Z0, Z_X, Z_Y, x_tilde=0.0, y_tilde=0.0):
    """Eq. 6: ``tau_c = -(Z0/W) / (1 - Z_X x~ - Z_Y y~)`` in seconds; ``inf`` where ``W = 0``.

    At the principal point (``x~ = y~ = 0``) this is ``-Z0/W = 1 / v_y`` whatever the slant.
    Where ``Z_X``/``Z_Y`` are NaN (U = 0) and the point is off-centre, the result is NaN.
    """
    W = np.asarray(W_over_Z0, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        base = np.where(W != 0, -1.0 / W, np.inf)
        xt, yt = np.asarray(x_tilde, float), np.asarray(y_tilde, float)
        corr = 1.0 - np.where(xt != 0, Z_X * xt, 0.0) - np.where(yt != 0, Z_Y * yt, 0.0)
        return base / corr


def ttc_two_over_div(u_x, v_y):
    """Baseline ``2 / div``, ``div = u_x + v_y`` (s): exact only for a plane parallel to the image."""
    with np.errstate(divide="ignore"):
        return 2.0 / (np.asarray(u_x, float) + np.asarray(v_y, float))


def _d5(a, axis):
    # five-point central difference, error O(h^4): a 3-point one underestimates the gradient of
    # fine texture by a few per cent, which biases every gradient-based estimate here.
    return (8 * (np.roll(a, -1, axis) - np.roll(a, 1, axis)) - (np.roll(a, -2, axis) - np.roll(a, 2, axis))) / 12.0


def _derivatives(I0, I1):
    """Spatial derivatives of the pair's mean (five-point) and the temporal difference."""
    Im = 0.5 * (I0 + I1)
    return _d5(Im, 1), _d5(Im, 0), I1 - I0


def ttc_direct_horn(I0, I1, dt_s, K: Intrinsics, *, roi=None, presmooth_px: float = 1.5):
    """Direct time to contact (Horn, Fang and Masaki 2007), fronto-parallel plane, translation along
    the optical axis: ``1/TTC = -sum(G E_t) / sum(G^2)``, ``G = x E_x + y E_y`` with ``x, y`` from
    the principal point, ``E_t`` per second. Both frames are low-passed first (Gaussian,
    ``presmooth_px``) so that the brightness-constancy linearisation holds for motions of a pixel or
    more. ``roi = (r0, r1, c0, c1)`` (default: all but a border of 3 sigma). Returns the TTC in
    seconds at the mid-time of the pair. Other motions (lateral translation, slant) violate the
    case's assumptions and bias it, which the experiments show."""
    I0, I1 = np.asarray(I0, float), np.asarray(I1, float)
    if presmooth_px > 0:
        I0 = ndimage.gaussian_filter(I0, presmooth_px, mode="nearest")
        I1 = ndimage.gaussian_filter(I1, presmooth_px, mode="nearest")
    Ex, Ey, Et = _derivatives(I0, I1)
    H, W = I0.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x, y = xx + 0.5 - K.xc, yy + 0.5 - K.yc
    b = int(np.ceil(3 * presmooth_px)) + 2
    r0, r1, c0, c1 = roi or (b, H - b, b, W - b)
    G = (x * Ex + y * Ey)[r0:r1, c0:c1]
    Et = Et[r0:r1, c0:c1] / dt_s
    inv = -np.sum(G * Et) / np.sum(G * G)
    with np.errstate(divide="ignore"):
        return float(1.0 / inv)


def gaussian_pyramid(img, levels: int):
    """``levels`` images, finest first: Gaussian low-pass (sigma 1 px) and decimation by 2."""
    out = [np.asarray(img, float)]
    for _ in range(levels - 1):
        out.append(ndimage.gaussian_filter(out[-1], 1.0, mode="nearest")[::2, ::2])
    return out


def warp_affine(img, a, xc, yc):
    """``img(x + u(x), y + v(x))`` for the affine flow ``a`` (pixel units, coordinates from
    ``(xc, yc)``), bilinear, edges clamped: the second frame pulled back onto the first."""
    H, W = img.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x, y = xx + 0.5 - xc, yy + 0.5 - yc
    u = a[0] + a[1] * x + a[2] * y
    v = a[3] + a[4] * x + a[5] * y
    return ndimage.map_coordinates(img, [yy + v, xx + u], order=1, mode="nearest")


def estimate_affine(I0, I1, K: Intrinsics, *, levels: int = 3, iterations: int = 4, roi_fraction: float = 0.8):
    """Affine flow ``a`` (pixels per frame) from frame ``I0`` to ``I1``, coarse to fine (Fig. 2).

    At each pyramid level the second image is warped by the current estimate and an increment is
    solved by least squares from ``grad I . v + I_t = 0`` (Eqs. 9-10) over the central
    ``roi_fraction`` of the frame; translations double from one level to the next finer one.
    Multiply by the frame rate for pixels per second.
    """
    P0, P1 = gaussian_pyramid(I0, levels), gaussian_pyramid(I1, levels)
    a = np.zeros(6)
    for lev in range(levels - 1, -1, -1):
        s = 2.0**lev
        xc, yc = K.xc / s, K.yc / s
        J0, J1 = P0[lev], P1[lev]
        H, W = J0.shape
        mr, mc = int(H * (1 - roi_fraction) / 2) + 1, int(W * (1 - roi_fraction) / 2) + 1
        yy, xx = np.mgrid[0:H, 0:W].astype(float)
        x, y = (xx + 0.5 - xc)[mr:H - mr, mc:W - mc].ravel(), (yy + 0.5 - yc)[mr:H - mr, mc:W - mc].ravel()
        for _ in range(iterations):
            Jw = warp_affine(J1, a, xc, yc)
            Ex, Ey, Et = (d[mr:H - mr, mc:W - mc].ravel() for d in _derivatives(J0, Jw))
            M = np.column_stack([Ex, Ex * x, Ex * y, Ey, Ey * x, Ey * y])
            da, *_ = np.linalg.lstsq(M, -Et, rcond=None)
            a = a + da
            if np.max(np.abs(da[[0, 3]])) < 1e-3 and np.max(np.abs(da[[1, 2, 4, 5]])) < 1e-5:
                break
        if lev > 0:
            a = a.copy()
            a[[0, 3]] *= 2.0  # translations in the finer level's pixels; gradients unchanged
    return a


def kalman_cv(t_s, z, *, q: float, r: float, x0=None, p0=None, return_state: bool = False):
    """Kalman filter with a constant-velocity model for one coefficient (Section III).

    State ``(a, da/dt)``, transition ``[[1, dt], [0, 1]]``, process noise of spectral density ``q``
    (white acceleration: ``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``), measurement ``a + noise`` of
    variance ``r``. Returns ``(a_hat, a_dot_hat)`` filtered at each ``t_s`` (causal). Non-finite
    measurements are skipped (prediction only). Hand-written on purpose: the filter is an object of
    study here, and its steady state is tested against the discrete algebraic Riccati equation.

    With ``return_state=True`` it returns ``(a_hat, a_dot_hat, gain, P_prior, P_post)``: per step the
    gain ``K`` (shape ``(n, 2)``, NaN where the measurement was skipped), and the covariance after
    the prediction and after the update (``(n, 2, 2)``; at ``k = 0`` the prior is ``p0``).
    """
    t = np.asarray(t_s, float)
    z = np.asarray(z, float)
    x = np.array([z[np.isfinite(z)][0] if x0 is None else x0[0], 0.0 if x0 is None else x0[1]])
    P = np.diag([r, 1e6 * max(r, 1e-30)]) if p0 is None else np.asarray(p0, float)
    out = np.zeros((t.size, 2))
    if return_state:
        gains = np.full((t.size, 2), np.nan)
        priors, posts = np.zeros((t.size, 2, 2)), np.zeros((t.size, 2, 2))
    for k in range(t.size):
        if k > 0:
            dt = t[k] - t[k - 1]
            F = np.array([[1.0, dt], [0.0, 1.0]])
            Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            x = F @ x
            P = F @ P @ F.T + Q
        if return_state:
            priors[k] = P
        if np.isfinite(z[k]):
            S = P[0, 0] + r
            Kg = P[:, 0] / S
            x = x + Kg * (z[k] - x[0])
            P = P - np.outer(Kg, P[0, :])
            if return_state:
                gains[k] = Kg
        if return_state:
            posts[k] = P
        out[k] = x
    if return_state:
        return out[:, 0], out[:, 1], gains, priors, posts
    return out[:, 0], out[:, 1]
