r"""A band-limited spectral predictor of the IQM (Eq. 3 of ``shared/seeds/000``) from a texture's
measured power spectrum: for which textures ``(dIQM/dt)/IQM ~= VTC`` holds, and why.

Image formation
---------------
A fronto-parallel plane at range ``R`` carries a tile ``T[j]`` of texels of side ``texel_mm``,
interpolated bilinearly (Mitsuba's ``bitmap`` and the reference renderer alike):
``t(u) = sum_j T[j] Lambda(u - j - 1/2)`` in texel coordinates ``u``, ``Lambda`` the unit tent
(transfer function ``sinc^2`` per axis in texel frequency ``nu``, cycles/texel). The pinhole maps
the plane to the image with magnification

.. math:: m = \frac{R}{f_{px}\, \mathrm{texel\_mm}} \quad \text{texels per pixel},

(one texel covers ``1/m = texel_mm f_px / R`` px), so a texture component of frequency ``nu``
(cycles/texel) lands at ``rho = m nu`` (cycles/px). The thin lens convolves the pinhole image
with the uniform disc of radius ``sigma_px = a f_px |1/R0 - 1/R|`` (Eq. A4), whose transfer
function is

.. math:: H_{disc}(\rho) = \frac{2 J_1(2\pi\sigma|\rho|)}{2\pi\sigma|\rho|},

and the box pixel integrates over its unit square: ``H_px(rho) = sinc(rho_x) sinc(rho_y)``
(``sinc(x) = sin(pi x)/(pi x)``). Writing the tile as its Fourier series
``T[j] - mean = sum_k c_k exp(2 pi i nu_k . j)`` (``c_k = FFT(T)_k / (N0 N1)``, ``P_k = |c_k|^2``,
``sum_k P_k`` = the tile's variance), the rendered image is a sum of plane waves of frequencies
``rho_k = m nu_k`` and powers ``w_k = P_k |H(rho_k)|^2``, with, per renderer (``model``):

- ``"thin_lens"`` (Mitsuba: continuous disc, then the pixel box, then point sampling):
  ``H = sinc^2(nu_x) sinc^2(nu_y) * H_disc(rho) * H_px(rho)``;
- ``"reference"`` (:mod:`vtcsuite.render.reference`, method 2 of :mod:`vtcsuite.provenance`): the
  integrals of the pinhole image over sub-pixel squares (``s = 2`` per pixel side: transfer
  ``sinc(rho_x / s) sinc(rho_y / s)``), convolved on that grid with the disc's exact transfer function
  (which the grid sees at ``rho`` folded into ``[-s/2, s/2)``), then the mean of each pixel's ``s x s``
  sub-pixels (transfer ``D_s(rho) = sin(pi rho) / (s sin(pi rho / s))`` per axis). Since
  ``sinc(x / s) D_s(x) = sinc(x)`` exactly, the two boxes make one pixel box, and
  ``H = sinc^2(nu_x) sinc^2(nu_y) * H_px(rho) * H_disc(fold_s(rho))``: the thin lens but for the
  fold, which only components above 1 cycle/px (minified textures) feel. At ``sigma = 0`` the disc
  is the identity in both the renderer and here.
- ``"reference_v1"`` (method 1, for datasets rendered before it was corrected): the pixel integrals
  convolved on the pixel grid with the disc's per-cell areas ``k[i] = (disc * box)(i)``:
  ``H = sinc^2(nu_x) sinc^2(nu_y) * H_px(rho) * K(rho)``, ``K(rho) = sum_n H_disc(rho + n) H_px(rho + n)``
  (a second pixel box), summed over ``n`` in ``{-1, 0, 1}^2`` after folding ``rho`` into ``[-1/2, 1/2)``.

The texel grid's own images (``nu + n``, ``n != 0``) land at ``|rho| >= m/2 >= 1`` cycle/px
(the texel is at most half a pixel at the nearest distance), where ``sinc^4(nu + n)`` and the
pixel box leave less than 1e-4 of the power: they are left out.

From the spectrum to the IQM
----------------------------
The IQM (:func:`vtcsuite.analysis.iqm.iqm`) is the mean over offsets ``d = (p, q)``,
``p in [-Lc, Lc]`` (columns), ``q in [-Lr, Lr]`` (rows), of the window mean of
``|I(x) - I(x + d)|``. The difference ``D_d(x) = I(x) - I(x + d)`` has mean 0 and, averaged over
positions (Wiener-Khinchin; exact over whole periods of the tile, the sampling at integer pixels
does not alias ``cos(2 pi rho . d)`` for integer ``d``),

.. math:: V(d) = \langle D_d^2 \rangle = 2 \sum_k w_k \,(1 - \cos 2\pi \rho_k \cdot d)
          = 2 \int P_I(\rho)\,(1 - \cos 2\pi \rho\cdot d)\, d\rho .

For a Gaussian stationary texture ``D_d`` is Gaussian, so ``E|D_d| = sqrt(2/pi) sqrt(V(d))``,
and

.. math:: \widehat{\mathrm{IQM}}(R) = \frac{s}{(2L_c+1)(2L_r+1)} \sum_{p,q}
          \sqrt{\tfrac{2}{\pi}}\, \sqrt{V(p, q)}

with ``s`` the radiance scale (the zero offset included, contributing 0, as in :func:`iqm`).

Non-Gaussian textures (photographs, pebbles, weave, checker). ``E|D|/sqrt(E D^2)`` is then not
``sqrt(2/pi) = 0.798``: it is larger for near-binary differences (a checker's edges give up to 1)
and smaller for heavy-tailed ones (sparse edges in a photograph). The predictor uses the Gaussian
factor anyway: a constant factor would cancel in the exponent and in the ratio; what it misses is
how that factor changes with blur (the disc makes every image more Gaussian as it widens, by the
central limit theorem, so a non-Gaussian texture's factor drifts along the path). The report says
where that fails. A second assumption is stationarity: the prediction is the average over the
whole tile, the measurement over the window the camera sees (photographs: a 2 x 2 mirrored tile,
so the window at the nearest distances sees one part of one photograph).

Exponent and ratio
------------------
Along the path, the local exponent is ``s(R) = d ln IQM / d ln sigma = (d ln IQM/dR) / (d ln
sigma/dR)`` with ``d ln sigma/dR = R0 / (R (R - R0))``, and the fitted exponent is the slope of
``ln IQM`` on ``ln sigma`` over the evaluation range. The frame-by-frame ratio is
``((dIQM/dt)/IQM) / VTC = R_dot (d ln IQM/dR) / VTC(R, R_dot)``; since ``VTC = -R_dot d ln
sigma/dR`` (Eq. 1, A6), it equals ``-s(R)`` whatever the kinematics: the paper's claim is
``s = -1``. Derivatives in ``R`` are central differences of the prediction at ``R (1 +- 1e-4)``
(the prediction is smooth in ``R``; the step's error is below 1e-7).

The measured spectrum: 2-D, compressed
--------------------------------------
The predictor uses the tile's 2-D power spectrum ``|FFT|^2``, not its radial average: the library
holds anisotropic textures (``oriented_b100``, ``weave``, ``checker``, the brick's courses) and
the IQM's offsets are anisotropic (``Lc != Lr``). To be fast it bins the half-plane of the
spectrum (``rfft2``) in log-polar cells of relative radial width ``rel_width`` and ``n_angles``
angles over 180 deg, each cell represented by its total power at its power-weighted centroid
(frequency scaling by ``m`` is exact on that representation, and the centroid cancels the first
order of the within-cell error: what is left is second order in the cell's phase spread,
measured at most 4e-4 of the IQM on the library textures against the unbinned sum at the
defaults ``rel_width = 0.05``, ``n_angles = 36``; 3e-5 at 0.03 and 60). A 2048^2 tile takes about
0.8 s to transform and bin (2 cores shared); each distance then costs about 4 ms, three
evaluations per frame with the derivative: about 0.4 s for a 35-frame path.

Warnings
--------
``sigma_px`` is the blur *radius* in pixels; ``texel_mm``, ranges and the aperture radius are in
mm; frequencies are in cycles/texel (``nu``) or cycles/px (``rho``). For ``R <= R0`` the
derivative quantities are NaN (the cues are defined for ``R > R0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import j1

from vtcsuite.provenance import REFERENCE_SUPERSAMPLE

__all__ = ["GAUSSIAN_MAD_FACTOR", "SPECTRAL_MODELS", "TextureSpectrum", "bilinear_transfer", "box_transfer",
           "difference_variance", "disc_transfer", "fit_exponent", "image_components", "predict_iqm",
           "predict_path", "texture_spectrum"]

#: ``E|X| / sqrt(E X^2)`` for a zero-mean Gaussian ``X``.
GAUSSIAN_MAD_FACTOR = float(np.sqrt(2.0 / np.pi))
#: Renderer models of the image transfer function (see the module notes).
SPECTRAL_MODELS = ("reference", "thin_lens", "reference_v1")
_DERIV_STEP = 1e-4  # relative step in R of the central differences


def disc_transfer(rho, sigma_px):
    r"""Transfer function of the uniform disc of radius ``sigma_px``: ``2 J1(x) / x``, ``x = 2 pi sigma |rho|``.

    ``rho`` in cycles/px (any shape, or the modulus of a 2-D frequency); 1 at ``x = 0``.
    """
    x = 2.0 * np.pi * float(sigma_px) * np.abs(np.asarray(rho, dtype=float))
    out = np.ones_like(x)
    nz = x > 1e-8
    out[nz] = 2.0 * j1(x[nz]) / x[nz]
    return out[()] if out.ndim == 0 else out


def box_transfer(f):
    """Transfer function of the unit box (a pixel, along one axis): ``sinc(f) = sin(pi f) / (pi f)``."""
    return np.sinc(np.asarray(f, dtype=float))


def bilinear_transfer(nu):
    """Transfer function of bilinear (tent) interpolation along one axis: ``sinc^2(nu)``, nu in cycles/texel."""
    return np.sinc(np.asarray(nu, dtype=float)) ** 2


@dataclass(frozen=True)
class TextureSpectrum:
    """A tile's power spectrum on the half-plane, as (frequency, power) pairs.

    ``nu_x``, ``nu_y``: frequencies in cycles/texel (x along columns, y along rows); ``power``:
    the power at each (both members of a conjugate pair together, so that ``power.sum()`` is the
    tile's variance, ``variance``). ``shape``: the tile's (rows, columns). ``binned``: whether
    the pairs are log-polar cell centroids or the FFT's own frequencies.
    """

    nu_x: np.ndarray
    nu_y: np.ndarray
    power: np.ndarray
    variance: float
    shape: tuple
    binned: bool


def texture_spectrum(texture, *, rel_width: float | None = 0.05, n_angles: int = 36) -> TextureSpectrum:
    """The measured power spectrum of a periodic tile, compressed into log-polar cells.

    ``texture``: 2-D array (the tile, values in radiance units before the spec's scale).
    ``rel_width``: relative radial width of a cell (``None``: no binning, every FFT frequency
    kept: exact, slower). ``n_angles``: cells over 180 deg. The mean is removed (the IQM ignores
    it). Raises ``ValueError`` for a non-2-D or non-finite tile, or a bad ``rel_width`` /
    ``n_angles``.
    """
    t = np.asarray(texture, dtype=np.float64)
    if t.ndim != 2 or min(t.shape) < 2:
        raise ValueError(f"texture must be a 2-D tile of at least 2x2 texels, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("texture holds non-finite values (nan or inf)")
    if rel_width is not None and not (0 < rel_width < 1):
        raise ValueError(f"rel_width must be in (0, 1) or None, got rel_width={rel_width!r}")
    if int(n_angles) < 1:
        raise ValueError(f"n_angles must be >= 1, got n_angles={n_angles!r}")
    n0, n1 = t.shape
    F = np.fft.rfft2(t - t.mean()) / (n0 * n1)
    P = F.real**2 + F.imag**2
    # rfft2 keeps columns 0 .. n1 // 2: every column but 0 (and n1/2 for even n1) stands for a pair.
    P[:, 1:(n1 + 1) // 2] *= 2.0
    fy = np.broadcast_to(np.fft.fftfreq(n0)[:, None], P.shape)
    fx = np.broadcast_to(np.fft.rfftfreq(n1)[None, :], P.shape)
    keep = P > 0
    keep[0, 0] = False
    P, fx, fy = P[keep], fx[keep], fy[keep]
    variance = float(P.sum())
    if rel_width is None:
        return TextureSpectrum(fx.copy(), fy.copy(), P, variance, (n0, n1), False)
    r = np.hypot(fx, fy)
    ir = np.floor(np.log(r / r.min()) / rel_width).astype(np.int64)
    theta = np.arctan2(fy, fx)  # in [-pi/2, pi/2] on the half-plane fx >= 0
    ia = np.minimum((n_angles * (theta + 0.5 * np.pi) / np.pi).astype(np.int64), n_angles - 1)
    cell = ir * n_angles + ia
    _, inv = np.unique(cell, return_inverse=True)
    pw = np.bincount(inv, P)
    cx = np.bincount(inv, P * fx) / pw
    cy = np.bincount(inv, P * fy) / pw
    return TextureSpectrum(cx, cy, pw, variance, (n0, n1), True)


def _fold(rho, period):
    """``rho`` folded into ``[-period/2, period/2)``: the frequency a grid of ``period`` samples per unit sees."""
    return rho - period * np.round(rho / period)


def _subpixel_disc(rx, ry, sigma_px, supersample):
    """The reference renderer's disc (method 2): the exact transfer function applied on a grid of
    ``supersample`` sub-pixels per pixel, so at the frequency that grid sees."""
    if sigma_px < 1e-6:
        return np.ones_like(rx)
    s = float(supersample)
    return disc_transfer(np.hypot(_fold(rx, s), _fold(ry, s)), sigma_px)


def _kernel_dtft(rx, ry, sigma_px):
    """DTFT of the reference renderer's method-1 disc kernel (per-cell disc areas), 3 x 3 alias terms."""
    if sigma_px < 1e-6:
        return np.ones_like(rx)
    fx = rx - np.round(rx)
    fy = ry - np.round(ry)
    sx = [np.sinc(fx + n) for n in (-1.0, 0.0, 1.0)]
    sy = [np.sinc(fy + n) for n in (-1.0, 0.0, 1.0)]
    K = np.zeros_like(fx)
    for i, nx in enumerate((-1.0, 0.0, 1.0)):
        for j, ny in enumerate((-1.0, 0.0, 1.0)):
            K += disc_transfer(np.hypot(fx + nx, fy + ny), sigma_px) * sx[i] * sy[j]
    return K


def image_components(spectrum: TextureSpectrum, *, texels_per_px: float, sigma_px: float, model: str = "reference"):
    """Image frequencies ``(rho_x, rho_y)`` (cycles/px) and powers ``w`` of the rendered plane.

    ``texels_per_px`` is the magnification ``m = R / (f_px texel_mm)``; ``sigma_px`` the blur
    radius; ``model`` one of :data:`SPECTRAL_MODELS` (see the module notes). ``w.sum()`` is the
    variance of the image (radiance scale 1).
    """
    if model not in SPECTRAL_MODELS:
        raise ValueError(f"model must be one of {', '.join(SPECTRAL_MODELS)}, got model={model!r}")
    m = float(texels_per_px)
    if not (m > 0 and np.isfinite(m)):
        raise ValueError(f"texels_per_px must be a positive finite number, got texels_per_px={texels_per_px!r}")
    sigma = abs(float(sigma_px))
    rx, ry = m * spectrum.nu_x, m * spectrum.nu_y
    H2 = (bilinear_transfer(spectrum.nu_x) * bilinear_transfer(spectrum.nu_y)) ** 2
    H2 = H2 * (box_transfer(rx) * box_transfer(ry)) ** 2
    if model == "thin_lens":
        H2 = H2 * disc_transfer(np.hypot(rx, ry), sigma) ** 2
    elif model == "reference":
        H2 = H2 * _subpixel_disc(rx, ry, sigma, REFERENCE_SUPERSAMPLE) ** 2
    else:
        H2 = H2 * _kernel_dtft(rx, ry, sigma) ** 2
    return rx, ry, spectrum.power * H2


def _offsets(Lc: int, Lr: int):
    for name, val in (("Lc", Lc), ("Lr", Lr)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {name}={val!r}")
    return np.arange(-int(Lc), int(Lc) + 1), np.arange(-int(Lr), int(Lr) + 1)


def _powers(rho, L):
    """``exp(2 pi i rho n)`` for n = -L .. L, columns in that order, by repeated multiplication."""
    e1 = np.exp(2j * np.pi * rho)
    out = np.empty((rho.size, 2 * L + 1), complex)
    out[:, L] = 1.0
    for n in range(1, L + 1):
        out[:, L + n] = out[:, L + n - 1] * e1
        out[:, L - n] = np.conj(out[:, L + n])
    return out


def difference_variance(rho_x, rho_y, w, *, Lc: int = 5, Lr: int = 4) -> np.ndarray:
    r"""``V(p, q) = 2 sum_k w_k (1 - cos 2 pi (rho_x p + rho_y q))`` for every IQM offset.

    Returns a ``(2 Lr + 1, 2 Lc + 1)`` array indexed ``[q + Lr, p + Lc]`` (rows: row offsets ``q``;
    columns: column offsets ``p``): the mean square of ``I(x) - I(x + d)`` of an image with
    components of power ``w`` at frequencies ``rho`` (cycles/px).
    """
    _offsets(Lc, Lr)  # validates Lc, Lr
    w = np.asarray(w, float)
    EX = _powers(np.asarray(rho_x, float), int(Lc))  # (n, 2Lc+1): exp(2 pi i rho_x p)
    EY = _powers(np.asarray(rho_y, float), int(Lr))
    C = ((EY * w[:, None]).T @ EX).real  # C[q, p] = sum_k w cos(2 pi (rho_x p + rho_y q))
    V = np.maximum(2.0 * (w.sum() - C), 0.0)
    # The zero offset differs from itself by nothing: exactly 0, not the rounding of w.sum() - C[0, 0]
    # (summed in two orders), whose square root would add ~sqrt(eps) of the IQM and break its symmetries.
    V[int(Lr), int(Lc)] = 0.0
    return V


def _iqm_from_variance(V) -> float:
    return GAUSSIAN_MAD_FACTOR * float(np.sqrt(V).mean())


def predict_iqm(spectrum: TextureSpectrum, R_mm, *, focal_length_px: float, texel_mm: float,
                aperture_radius_mm: float, focus_distance_mm: float, Lc: int = 5, Lr: int = 4,
                radiance: float = 1.0, model: str = "reference") -> np.ndarray:
    """Predicted IQM (Gaussian texture assumption) of the plane at each range ``R_mm``.

    Camera: focal length in px, aperture *radius* and focus distance ``R0`` in mm (blur radius
    ``sigma = a f_px |1/R0 - 1/R|``); ``texel_mm`` the texel size on the plane; ``Lc``, ``Lr``
    the IQM offsets; ``radiance`` the spec's scale. Same unit and normaliser as
    :func:`vtcsuite.analysis.iqm.iqm`.
    """
    R = np.atleast_1d(np.asarray(R_mm, dtype=float))
    if np.any(~(R > 0)):
        raise ValueError(f"R_mm must be > 0, got {R[~(R > 0)][0]!r}")
    for name, v in (("focal_length_px", focal_length_px), ("texel_mm", texel_mm), ("focus_distance_mm", focus_distance_mm)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {name}={v!r}")
    k = float(aperture_radius_mm) * float(focal_length_px)
    out = np.empty(R.shape)
    for i, r in enumerate(R.ravel()):
        sigma = k * abs(1.0 / focus_distance_mm - 1.0 / r)
        rx, ry, w = image_components(spectrum, texels_per_px=r / (focal_length_px * texel_mm), sigma_px=sigma,
                                     model=model)
        out.ravel()[i] = radiance * _iqm_from_variance(difference_variance(rx, ry, w, Lc=Lc, Lr=Lr))
    return out if np.ndim(R_mm) else out[0]


def fit_exponent(sigma_px, iqm_values, select=None) -> float:
    """Least-squares slope of ``ln IQM`` on ``ln sigma`` (over ``select``, a boolean mask); NaN
    when fewer than 2 finite, positive points remain."""
    s = np.asarray(sigma_px, float)
    y = np.asarray(iqm_values, float)
    ok = np.isfinite(s) & np.isfinite(y) & (s > 0) & (y > 0)
    if select is not None:
        ok &= np.asarray(select, bool)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(s[ok]), np.log(y[ok]), 1)[0])


def predict_path(spectrum: TextureSpectrum, R_mm, R_dot_mm_s, *, focal_length_px: float, texel_mm: float,
                 aperture_radius_mm: float, focus_distance_mm: float, Lc: int = 5, Lr: int = 4,
                 radiance: float = 1.0, model: str = "reference", eval_range_mm=None) -> dict:
    """The predicted IQM along a path, its local exponent, ratio and fitted exponent.

    ``R_mm``, ``R_dot_mm_s``: the frames' ranges and range rates (the spec's kinematics). Returns
    ``{"iqm", "dlnI_dR" (1/mm), "sigma_px", "exponent_local", "vtc_predicted" (1/s: the predicted
    (dIQM/dt)/IQM), "vtc_theory" (Eq. 1), "ratio" (their quotient, = -exponent_local),
    "exponent_fit" (slope of ln IQM on ln sigma over ``eval_range_mm``, all frames with
    R > R0 when None), "ratio_median" (over the same frames)}``. NaN where ``R <= R0``.
    """
    R = np.asarray(R_mm, dtype=float)
    Rd = np.broadcast_to(np.asarray(R_dot_mm_s, dtype=float), R.shape)
    R0 = float(focus_distance_mm)
    kw = {"focal_length_px": focal_length_px, "texel_mm": texel_mm, "aperture_radius_mm": aperture_radius_mm,
              "focus_distance_mm": R0, "Lc": Lc, "Lr": Lr, "radiance": radiance, "model": model}
    I = predict_iqm(spectrum, R, **kw)
    hi = predict_iqm(spectrum, R * (1 + _DERIV_STEP), **kw)
    lo = predict_iqm(spectrum, R * (1 - _DERIV_STEP), **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        dlnI = (np.log(hi) - np.log(lo)) / (2 * _DERIV_STEP * R)
        beyond = R > R0
        dln_sigma = np.where(beyond, R0 / (R * (R - R0)), np.nan)
        s_local = np.where(beyond, dlnI / dln_sigma, np.nan)
        v_pred = Rd * dlnI
        v_theory = np.where(beyond, -R0 * Rd / (R * (R - R0)), np.nan)
        ratio = v_pred / v_theory
    sigma = float(aperture_radius_mm) * float(focal_length_px) * np.abs(1.0 / R0 - 1.0 / R)
    sel = beyond.copy()
    if eval_range_mm is not None:
        sel &= (R >= eval_range_mm[0]) & (R <= eval_range_mm[1])
    fin = sel & np.isfinite(ratio)
    return {"iqm": I, "dlnI_dR": dlnI, "sigma_px": sigma, "exponent_local": s_local, "vtc_predicted": v_pred,
            "vtc_theory": v_theory, "ratio": ratio, "exponent_fit": fit_exponent(sigma, I, sel),
            "ratio_median": float(np.median(ratio[fin])) if fin.any() else float("nan")}
