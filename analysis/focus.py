r"""Focus (image-sharpness) measures beside the IQM, with the IQM's interface.

Every measure is ``measure(image, *, window=None, **params) -> float``:

- ``image``: a 2-D float or integer array, or ``(H, W, 3)`` RGB, converted to linear luminance by
  :func:`vtcsuite.imaging.luminance` (Rec. 709), then evaluated in float64;
- ``window``: the pixels the measure is computed from, with the semantics of
  :func:`vtcsuite.analysis.iqm.resolve_window` (``None``: the largest window whose operator
  neighbours stay inside the image; a fraction ``f`` in (0, 1]: a centred window of ``round(f H)``
  x ``round(f W)`` pixels; ``(row_start, row_stop, col_start, col_stop)``, half-open). A local
  operator (Sobel, Laplacian, differences) is *evaluated at* every window pixel and reads its
  neighbours outside the window where it needs them, never wrapping; a window whose neighbours
  leave the image is a ``ValueError``. The margin each measure reads is :data:`MARGINS_PX`.
- the result is a *mean over the window's pixels* (``N = Nrows x Ncols`` terms), as the IQM is
  normalised by its number of terms: values do not grow with the window size.

All measures grow with sharpness (they fall as the defocus blur grows), so the Visual Threat Cue
from a measure is ``M' / M`` with the IQM's sign (Section 5.3 of ``shared/seeds/000``).

Measures (:data:`FOCUS_MEASURES`, dispatched by :func:`focus_measure`), with ``I`` the luminance,
``W`` the window, ``N = |W|`` and ``(x, y)`` = (column, row):

``"iqm"``
    The IQM of Eq. 3, :func:`vtcsuite.analysis.iqm.iqm` (parameters ``Lc``, ``Lr``). Linear in gain.
``"tenengrad"`` (Krotkov 1987; Tenenbaum's gradient, Pertuz et al. 2013 "GRA7"/"TENG")
    Sobel gradient energy above a magnitude threshold. Quadratic in gain.
``"laplacian_variance"`` (Pech-Pacheco et al. 2000; Pertuz et al. 2013 "LAPV")
    Variance over ``W`` of the 4-neighbour Laplacian. Quadratic in gain.
``"brenner"`` (Brenner et al. 1976; Groen, Young & Ligthart 1985)
    Squared grey-level difference two pixels apart. Quadratic in gain.
``"sum_modified_laplacian"`` (Nayar & Nakagawa 1994)
    Sum of absolute second differences along x and y. Linear in gain.
``"variance"`` (Groen, Young & Ligthart 1985)
    Grey-level variance over ``W``. Quadratic in gain.
``"normalized_variance"`` (Groen, Young & Ligthart 1985)
    Variance over the mean. Linear in gain (for a positive gain); NaN where the mean is <= 0.
``"dct_energy"`` (high-frequency DCT energy; the DCT family of Pertuz et al. 2013, Shen & Chen 2006)
    Energy of the orthonormal 2-D DCT-II coefficients of the window above a radial frequency
    cutoff. Quadratic in gain.

:data:`GAIN_EXPONENTS` says how each scales with a gain ``g > 0``: ``M(g I) = g^n M(I)`` (with
thresholds scaled by ``g`` too where the measure has one, ``g^2`` for squared ones). Every measure
except the normalised variance is invariant to an added constant and zero on a constant image.

References
----------
- Brenner, J. F., et al. (1976). An automated microscope for cytologic research. J. Histochem.
  Cytochem. 24(1), 100-111.
- Groen, F. C. A., Young, I. T., Ligthart, G. (1985). A comparison of different focus functions for
  use in autofocus algorithms. Cytometry 6(2), 81-91.
- Krotkov, E. (1987). Focusing. Int. J. Computer Vision 1(3), 223-237.
- Nayar, S. K., Nakagawa, Y. (1994). Shape from focus. IEEE Trans. PAMI 16(8), 824-831.
- Pech-Pacheco, J. L., Cristobal, G., Chamorro-Martinez, J., Fernandez-Valdivia, J. (2000). Diatom
  autofocusing in brightfield microscopy: a comparative study. Proc. ICPR 2000, vol. 3, 314-317.
- Shen, C.-H., Chen, H. H. (2006). Robust focus measure for low-contrast images. Proc. ICCE 2006.
- Pertuz, S., Puig, D., Garcia, M. A. (2013). Analysis of focus measure operators for
  shape-from-focus. Pattern Recognition 46(5), 1415-1432.
"""

from __future__ import annotations

import math
from functools import partial
from collections.abc import Mapping
from typing import Dict, Sequence, Union

import numpy as np
from scipy.fft import dctn

from vtcsuite.imaging import luminance
from vtcsuite.registry import Registry

from .iqm import iqm, resolve_window

__all__ = ["BUILTIN_MEASURES", "FOCUS_MEASURES", "GAIN_EXPONENTS", "MARGINS_PX", "brenner", "dct_energy", "focus_measure",
           "call_measure", "focus_window", "laplacian_variance", "normalized_variance", "register_measure", "sum_modified_laplacian",
           "tenengrad",
           "variance"]

Window = Union[None, float, Sequence[int]]


# -- input handling -------------------------------------------------------------------------------
def _as_luminance(image, name: str) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype == bool or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"{name}: image must hold real numbers (float or integer), got dtype {a.dtype}")
    try:
        a = luminance(a)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    return a.astype(np.float64, copy=False)


def focus_window(shape, *, margin_px: int, window: Window = None, name: str = "focus measure"):
    """Window bounds ``(r0, r1, c0, c1)`` of a measure whose operator reads ``margin_px`` pixels
    beyond each window pixel (:func:`~vtcsuite.analysis.iqm.resolve_window` with
    ``Lc = Lr = margin_px``). The ``ValueError`` names the measure, the window and the shortfall."""
    try:
        return resolve_window(shape, Lc=margin_px, Lr=margin_px, window=window)
    except ValueError as exc:
        raise ValueError(f"{name} (operator margin {margin_px} px): {exc}") from None


def _region(image, name: str, margin: int, window: Window):
    """The luminance of the window plus ``margin`` pixels on each side, checked finite, and the
    window's shape."""
    a = _as_luminance(image, name)
    r0, r1, c0, c1 = focus_window(a.shape, margin_px=margin, window=window, name=name)
    reg = a[r0 - margin: r1 + margin, c0 - margin: c1 + margin]
    if not np.all(np.isfinite(reg)):
        bad = np.argwhere(~np.isfinite(reg))[0] + (r0 - margin, c0 - margin)
        raise ValueError(f"{name}: image holds a non-finite value at (row, col)={tuple(int(v) for v in bad)}")
    return reg, (r1 - r0, c1 - c0)


def _nonneg_threshold(name: str, threshold) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: threshold must be a number >= 0, got threshold={threshold!r}")
    t = float(threshold)
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"{name}: threshold must be finite and >= 0, got threshold={threshold!r}")
    return t


def _positive_int(name: str, key: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: {key} must be an integer >= 1, got {key}={value!r}")
    return int(value)


def _shift(reg, m: int, dy: int, dx: int) -> np.ndarray:
    """The view of ``reg`` (window + margin ``m``) offset by (dy, dx) rows/columns from the window."""
    H, W = reg.shape
    return reg[m + dy: H - m + dy, m + dx: W - m + dx]


# -- the measures ---------------------------------------------------------------------------------
def tenengrad(image, *, window: Window = None, threshold: float = 0.0) -> float:
    r"""Tenengrad: mean Sobel gradient energy over the window (Krotkov 1987).

    .. math::
        T = \frac{1}{N} \sum_{(x, y) \in W,\ G(x, y) > t} G_x(x, y)^2 + G_y(x, y)^2, \qquad
        G = \sqrt{G_x^2 + G_y^2}

    with the (unnormalised) Sobel operators
    ``Gx = I * [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]]`` (x: columns, increasing to the right) and
    ``Gy`` its transpose, evaluated at every window pixel (neighbours one pixel beyond the window
    are read).

    Parameters
    ----------
    image : array_like, (H, W) or (H, W, 3)
    window : see the module notes (margin 1 px).
    threshold : float, optional
        ``t`` in the image's intensity unit per pixel (a gradient magnitude): pixels with
        ``G <= t`` are left out of the sum, but ``N`` stays the window's pixel count. Default 0
        (every pixel; ``G = 0`` contributes nothing either way).

    Returns
    -------
    float
        In intensity^2 (the Sobel weights sum to 4 per side: a unit step gives ``Gx = 4``).

    Notes
    -----
    ``T(g I + b) = g^2 T(I)`` with the threshold scaled by ``|g|``; equal on the transposed image
    and window. Krotkov's definition sums over the pixels; divide by nothing else to compare (here
    divided by ``N``). Pertuz et al. (2013) call it TENG.
    """
    name = "tenengrad"
    t = _nonneg_threshold(name, threshold)
    reg, _ = _region(image, name, 1, window)
    s = partial(_shift, reg, 1)
    gx = (s(-1, 1) + 2 * s(0, 1) + s(1, 1)) - (s(-1, -1) + 2 * s(0, -1) + s(1, -1))
    gy = (s(1, -1) + 2 * s(1, 0) + s(1, 1)) - (s(-1, -1) + 2 * s(-1, 0) + s(-1, 1))
    g2 = gx * gx + gy * gy
    if t > 0:
        g2 = np.where(g2 > t * t, g2, 0.0)
    return float(g2.sum() / g2.size)


def laplacian_variance(image, *, window: Window = None) -> float:
    r"""Variance of the Laplacian over the window (Pech-Pacheco et al. 2000).

    .. math::
        L(x, y) = I(x-1, y) + I(x+1, y) + I(x, y-1) + I(x, y+1) - 4 I(x, y), \qquad
        V_L = \frac{1}{N} \sum_{W} (L - \bar L)^2, \quad \bar L = \frac{1}{N} \sum_W L

    (the 4-neighbour kernel ``[[0, 1, 0], [1, -4, 1], [0, 1, 0]]``, population variance, ``ddof =
    0``; neighbours one pixel beyond the window are read).

    Returns
    -------
    float
        In intensity^2. ``V_L(g I + b) = g^2 V_L(I)``; zero on any linear ramp (``L = 0``); equal on
        the transposed image. Pertuz et al. (2013): LAPV.
    """
    reg, _ = _region(image, "laplacian_variance", 1, window)
    s = partial(_shift, reg, 1)
    lap = s(0, -1) + s(0, 1) + s(-1, 0) + s(1, 0) - 4 * s(0, 0)
    return float(np.var(lap))


_DIRECTIONS = ("x", "y", "both")


def brenner(image, *, window: Window = None, direction: str = "x", threshold: float = 0.0) -> float:
    r"""Brenner gradient: squared difference of pixels two apart (Brenner et al. 1976; Groen et al. 1985).

    .. math::
        B = \frac{1}{N} \sum_{(x, y) \in W,\ |D_x| \ge t} D_x(x, y)^2, \qquad
        D_x(x, y) = I(x+1, y) - I(x-1, y)

    for ``direction="x"`` (along columns, the original); ``"y"`` uses
    ``D_y = I(x, y+1) - I(x, y-1)``, ``"both"`` sums the two terms (each with its own threshold
    test).

    The difference is *centred* on the window pixel: Brenner's term ``[I(x+2) - I(x)]^2`` anchored
    at ``x - 1``. Summed over a window this is the same measure on a window shifted by one pixel,
    and it reads one pixel on each side instead of two on one side, so that the window semantics
    are those of every other measure here (margin 1 px).

    Parameters
    ----------
    direction : {"x", "y", "both"}
    threshold : float, optional
        ``t``: differences with ``|D| < t`` are left out (``N`` stays the window's pixel count).
        Default 0 (all).

    Returns
    -------
    float
        In intensity^2. ``B(g I + b) = g^2 B(I)`` (threshold scaled by ``|g|``);
        ``brenner(I.T, direction="y") == brenner(I, direction="x")`` with the window transposed.
    """
    name = "brenner"
    if direction not in _DIRECTIONS:
        raise ValueError(f"{name}: direction must be one of {_DIRECTIONS}, got direction={direction!r}")
    t = _nonneg_threshold(name, threshold)
    reg, (h, w) = _region(image, name, 1, window)
    s = partial(_shift, reg, 1)
    total = 0.0
    for axis in ("x", "y"):
        if direction in (axis, "both"):
            d = s(0, 1) - s(0, -1) if axis == "x" else s(1, 0) - s(-1, 0)
            d2 = d * d
            if t > 0:
                d2 = np.where(np.abs(d) >= t, d2, 0.0)
            total += d2.sum()
    return float(total / (h * w))


def sum_modified_laplacian(image, *, window: Window = None, step: int = 1, threshold: float = 0.0) -> float:
    r"""Sum-modified Laplacian (Nayar & Nakagawa 1994), as a mean over the window.

    .. math::
        ML(x, y) = |2 I(x, y) - I(x-s, y) - I(x+s, y)| + |2 I(x, y) - I(x, y-s) - I(x, y+s)|,
        \qquad SML = \frac{1}{N} \sum_{(x, y) \in W,\ ML(x, y) \ge T_1} ML(x, y)

    Parameters
    ----------
    step : int, optional
        ``s``, the pixel spacing of the second differences (Nayar's "step"); default 1. The
        operator reads ``s`` pixels beyond the window.
    threshold : float, optional
        ``T_1`` (intensity unit): terms below it are left out (``N`` stays the window's pixel
        count). Default 0.

    Returns
    -------
    float
        In intensity. ``SML(g I + b) = |g| SML(I)`` (threshold scaled by ``|g|``); equal on the
        transposed image. Nayar & Nakagawa's focus measure sums ``ML`` over a small neighbourhood
        of each point for a depth map; over one window it is this sum (times ``N``).
    """
    name = "sum_modified_laplacian"
    s_ = _positive_int(name, "step", step)
    t = _nonneg_threshold(name, threshold)
    reg, _ = _region(image, name, s_, window)
    s = partial(_shift, reg, s_)
    c2 = 2 * s(0, 0)
    ml = np.abs(c2 - s(0, -s_) - s(0, s_)) + np.abs(c2 - s(-s_, 0) - s(s_, 0))
    if t > 0:
        ml = np.where(ml >= t, ml, 0.0)
    return float(ml.sum() / ml.size)


def variance(image, *, window: Window = None) -> float:
    r"""Grey-level variance over the window (Groen, Young & Ligthart 1985).

    .. math::
        V = \frac{1}{N} \sum_W (I - \mu)^2, \qquad \mu = \frac{1}{N} \sum_W I

    Population variance (``ddof = 0``); reads only window pixels (margin 0, so ``window=None`` is
    the whole image). In intensity^2; ``V(g I + b) = g^2 V(I)``; equal on the transposed image.
    """
    reg, _ = _region(image, "variance", 0, window)
    return float(np.var(reg))


def normalized_variance(image, *, window: Window = None) -> float:
    r"""Normalised grey-level variance (Groen, Young & Ligthart 1985): variance over mean.

    .. math::
        V_n = \frac{1}{N \mu} \sum_W (I - \mu)^2, \qquad \mu = \frac{1}{N} \sum_W I

    Returns
    -------
    float
        In intensity (variance / mean). ``V_n(g I) = g V_n(I)`` for ``g > 0``; not invariant to an
        added constant (the mean is the normaliser). A constant positive image gives 0.
        **NaN where the mean is <= 0** (an all-zero image included): the normaliser compensates
        for the brightness of a non-negative image and has no meaning there; documented, not an
        error.
    """
    reg, _ = _region(image, "normalized_variance", 0, window)
    mu = float(reg.mean())
    if not mu > 0:
        return float("nan")
    return float(np.mean((reg - mu) ** 2) / mu)


def dct_energy(image, *, window: Window = None, cutoff: float = 0.25) -> float:
    r"""High-frequency DCT energy of the window, per pixel.

    The window's pixels (only those: margin 0) are transformed by the orthonormal 2-D DCT-II
    (``scipy.fft.dctn(..., type=2, norm="ortho")``), and the squared coefficients above a radial
    frequency cutoff are summed:

    .. math::
        C(u, v) = \mathrm{DCT}_{II}[I|_W](u, v), \qquad
        \rho(u, v) = \sqrt{(u / N_r)^2 + (v / N_c)^2}, \qquad
        E = \frac{1}{N} \sum_{\rho(u, v) \ge \rho_c} C(u, v)^2

    ``u`` (rows) and ``v`` (columns) run from 0; coefficient ``u`` has the frequency ``u / (2 N_r)``
    cycles/px, so ``rho`` is the radial frequency as a fraction of the Nyquist frequency (0.5
    cycles/px). The DCT extends the window evenly (mirror) at its borders: no wrap-around edge
    enters, unlike the DFT.

    Parameters
    ----------
    cutoff : float, optional
        ``rho_c``, fraction of Nyquist, in [0, sqrt(2)]. Default 0.25: the band above 1/8
        cycles/px, the scales of the first zero of the disc blur's transfer function (``0.61 /
        sigma`` cycles/px) for blur radii up to about 5 px and its side lobes beyond.

    Returns
    -------
    float
        In intensity^2. By Parseval, ``cutoff = 0`` gives the mean of ``I^2`` over the window and a
        cutoff in ``(0, min(1/N_r, 1/N_c)]`` gives the grey-level variance (only the DC term is
        left out). ``E(g I) = g^2 E(I)``; ``E(I + b) = E(I)`` for ``cutoff > 0``; equal on the
        transposed image.

    Notes
    -----
    The DCT-energy measures of the focus literature (Shen & Chen 2006's energy ratio, the block
    DCT measures of Pertuz et al. 2013) work on 8 x 8 blocks and divide by the DC energy; this one
    takes the window as one block and keeps the energy itself, so that it behaves like the other
    contrast measures under a gain. It is an energy of high-frequency coefficients, not a ratio.
    """
    name = "dct_energy"
    if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float, np.integer, np.floating)) \
            or not (0.0 <= float(cutoff) <= math.sqrt(2.0)):
        raise ValueError(f"{name}: cutoff must be a fraction of Nyquist in [0, sqrt(2)], got cutoff={cutoff!r}")
    reg, (h, w) = _region(image, name, 0, window)
    c = dctn(reg, type=2, norm="ortho")
    rho2 = (np.arange(h)[:, None] / h) ** 2 + (np.arange(w)[None, :] / w) ** 2
    return float(np.sum(c[rho2 >= float(cutoff) ** 2] ** 2) / (h * w))


def _test_image() -> np.ndarray:
    """The fixed image every measure is checked on: 48 x 48 px of smooth band-limited noise in
    [0.2, 0.8] (seeded, so a measured gain exponent is the same on every machine)."""
    rng = np.random.default_rng(20261220)
    f = np.fft.fft2(rng.standard_normal((48, 48)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(48), np.fft.fftfreq(48)))
    img = np.fft.ifft2(f * np.exp(-(k / 0.12) ** 2)).real
    img = (img - img.min()) / np.ptp(img)
    return 0.2 + 0.6 * img


def call_measure(plugin, image, *, window=None, params=None, where: str) -> float:
    """``plugin``'s value on ``image`` as a float. A user's measure that raises, returns something that is not
    a number, or a non-finite number is a :class:`~vtcsuite.errors.PluginError` naming it and ``where`` (the
    check image, a frame); a built-in's own errors pass through (and the normalised variance may be NaN)."""
    from vtcsuite.errors import PluginError

    name = f"focus measure {plugin.name!r} ({plugin.origin})"
    try:
        v = plugin.obj(image, window=window, **(params or {}))
    except Exception as exc:
        if plugin.builtin:
            raise
        raise PluginError(f"{name} raised {type(exc).__name__} on {where}: {exc}") from exc
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise PluginError(f"{name} returned {type(v).__name__} {v!r}, not a number ({where})") from None
    if not math.isfinite(v) and not plugin.builtin:
        raise PluginError(f"{name} returned {v!r} on {where} (a measure must be finite)")
    return v


def _check_measure(plugin) -> dict:
    """The focus-measure contract (see the module notes), checked once per measure: it accepts
    ``(image, *, window=None)`` and returns a finite real number on :func:`_test_image`; its gain
    exponent ``n`` is the declared one (``gain_exponent=`` at registration, or a ``vtcsuite_meta``
    attribute), else measured as ``log2(M(2 I) / M(I))`` on that image (an integer when within 0.02
    of one). Returns ``{"gain_exponent", "gain_exponent_source"}``."""
    import inspect

    from vtcsuite.errors import PluginError

    name = f"focus measure {plugin.name!r} ({plugin.origin})"
    img = _test_image()
    try:
        inspect.signature(plugin.obj).bind(img, window=None)
    except TypeError as exc:
        raise PluginError(f"{name}: wrong signature, a measure takes (image, *, window=None, **params) and returns a "
                          f"float: {exc}") from None
    except ValueError:  # no signature to inspect (a builtin): the call below tells
        pass

    where = "the 48 x 48 check image"
    v1, v2 = call_measure(plugin, img, where=where), call_measure(plugin, 2.0 * img, where=where)
    n = plugin.meta.get("gain_exponent")
    source = plugin.meta.get("gain_exponent_source", "declared")
    if n is None:
        if not (v1 > 0 and v2 > 0):
            raise PluginError(f"{name}: cannot measure its gain exponent (M = {v1!r} on the check image, {v2!r} at "
                              "twice the gain); declare it: register_measure(..., gain_exponent=n)")
        n, source = math.log2(v2 / v1), "measured"
        if abs(n - round(n)) <= 0.02:
            n = round(n)
    try:
        n = float(n)
    except (TypeError, ValueError):
        raise PluginError(f"{name}: gain exponent {n!r} is not a number") from None
    if not math.isfinite(n) or abs(n) < 0.05:
        raise PluginError(f"{name}: gain exponent {n:g} ({source}): a measure that does not scale with the image's "
                          "contrast gives no relative rate to compare; declare a non-zero exponent if it is wrong")
    return {"gain_exponent": int(n) if n.is_integer() else n, "gain_exponent_source": source}


#: Name -> measure (a :class:`vtcsuite.registry.Registry`: the built-ins below, measures registered at
#: run time with :func:`register_measure`, and installed plug-ins of the entry-point group
#: ``vtcsuite.measures``); every one takes ``(image, *, window=None, **params)`` and returns a float.
FOCUS_MEASURES = Registry("focus measure", "vtcsuite.measures", check=_check_measure)
_BUILTINS = (("iqm", iqm, 1, "(Lr, Lc)"), ("tenengrad", tenengrad, 2, 1),
             ("laplacian_variance", laplacian_variance, 2, 1), ("brenner", brenner, 2, 1),
             ("sum_modified_laplacian", sum_modified_laplacian, 1, "step"),
             ("variance", variance, 2, 0), ("normalized_variance", normalized_variance, 1, 0),
             ("dct_energy", dct_energy, 2, 0))
for _name, _fn, _n, _margin in _BUILTINS:
    FOCUS_MEASURES.register(_name, _fn, builtin=True, gain_exponent=_n, margin_px=_margin)


def register_measure(name: str, fn=None, *, gain_exponent=None, replace: bool = False):
    """Register a focus measure ``fn(image, *, window=None, **params) -> float`` under ``name``, for
    every analysis of this process (``analyze --measure``, the report's focus-measure section, the
    regression): it goes through exactly the built-ins' path (debiasing by the two halves, the cue
    metrics, the ranking, the exponent). ``gain_exponent``: ``n`` in ``M(g I) = g^n M(I)``; measured
    on a check image when not given. Usable as a decorator: ``@register_measure("dog")``."""
    meta = {} if gain_exponent is None else {"gain_exponent": gain_exponent}
    return FOCUS_MEASURES.register(name, fn, replace=replace, **meta)


class _MetaView(Mapping):
    """Read-only name -> one metadata value of the registry's measures (resolved on access)."""

    def __init__(self, key):
        self._key = key

    def __getitem__(self, name):
        if name not in FOCUS_MEASURES:
            raise KeyError(name)
        return FOCUS_MEASURES.resolve(name).meta[self._key]

    def __iter__(self):
        return iter(FOCUS_MEASURES)

    def __len__(self):
        return len(FOCUS_MEASURES)


#: ``n`` in ``M(g I) = g^n M(I)`` for a gain ``g > 0`` (thresholds scaled with the image), per measure of
#: the registry: declared for the built-ins, declared or measured for a plug-in (a read-only view).
GAIN_EXPONENTS: Mapping = _MetaView("gain_exponent")
#: Pixels each built-in measure reads beyond the window at its default parameters (the IQM: ``Lc``
#: columns, ``Lr`` rows; the sum-modified Laplacian: ``step``).
MARGINS_PX: Dict[str, object] = {name: margin for name, _, _, margin in _BUILTINS}
#: The suite's own measures, in table order (the IQM first).
BUILTIN_MEASURES = tuple(name for name, _, _, _ in _BUILTINS)


def focus_measure(image, method: str = "iqm", *, window: Window = None, **params) -> float:
    """Dispatch to a measure of :data:`FOCUS_MEASURES` by name or ``MODULE:FUNCTION`` reference (``params``: the
    measure's own); an unknown one is a :class:`~vtcsuite.errors.PluginError` listing the known ones."""
    return FOCUS_MEASURES.resolve(method).obj(image, window=window, **params)
