r"""Smoothed values and first and second time derivatives of a measured series.

The measured cues of Section 5.3 of ``shared/seeds/000`` are relative rates of the IQM:

.. math::
    \mathrm{VTC}_m = \frac{\dot{\mathrm{IQM}}}{\mathrm{IQM}}, \qquad
    \mathrm{TVTC}_m = \frac{d}{dt}\frac{\dot{\mathrm{IQM}}}{\mathrm{IQM}}
        = \frac{\ddot{\mathrm{IQM}}}{\mathrm{IQM}} - \left(\frac{\dot{\mathrm{IQM}}}{\mathrm{IQM}}\right)^2

so they need ``IQM``, ``IQM'`` and ``IQM''`` at each instant. Estimators, selectable by name
through :data:`DERIVATIVE_METHODS`:

``"causal_poly"`` (the paper's, Section 7 and Appendix C)
    At each instant ``t_i`` a least-squares polynomial of degree ``order`` (default 6) is fitted to
    *all* samples measured up to and including ``t_i`` (growing window; pass ``window`` to keep only
    the last ``window`` samples) and evaluated, with its derivatives, at ``t_i``. It needs
    ``order + 1`` samples to determine the polynomial: the first ``order`` instants are reported
    as NaN (``valid`` False). Time is mapped affinely onto [-1, 1] over each fit's span before
    fitting (a degree-6 Vandermonde matrix on raw times is numerically singular); the fit itself is
    ``numpy.polynomial.polynomial.polyfit``.
``"causal_window"``
    The same causal fit with a short sliding window: degree ``order`` (default 2) over the last
    ``window`` samples (default 9). Less lag and less variance growth at the end of a long series
    than the paper's growing high-order fit, at the cost of more noise. NaN for the first
    ``window - 1`` instants.
``"savgol"``
    Centred (non-causal) Savitzky-Golay filter, ``scipy.signal.savgol_filter``, window
    ``window`` (odd, default 11) and degree ``order`` (default 3); uniform time steps required.
    The ``(window - 1) / 2`` samples at each end are NaN (no extrapolated edge fits). Useful as
    an offline reference: zero lag.
``"local_poly"`` (the default alternative of ``vtcsuite analyze``)
    Centred local polynomial regression in time: at each instant ``t_i`` a least-squares
    polynomial of degree ``order`` (default 3) is fitted to the ``window`` samples (odd, default 11)
    centred on sample ``i``, *in the actual times* (no uniform-step assumption), and evaluated with
    its derivatives at ``t_i`` itself. Same support and NaN edges as ``savgol``; on uniform steps it
    is the Savitzky-Golay filter (equal to rounding), on non-uniform steps (a spec with
    ``accel_mm_s2 != 0``, jittered clocks) it stays exact on polynomials of degree ``order``.

All estimators take ``t`` (time, any unit; derivatives come out per that unit) and ``y``, and
return a :class:`DerivativeEstimate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from vtcsuite.registry import Registry

__all__ = [
    "DERIVATIVE_METHODS",
    "DerivativeEstimate",
    "as_estimate",
    "register_estimator",
    "causal_polynomial",
    "estimate_derivatives",
    "local_polynomial",
    "measured_tvtc",
    "measured_vtc",
    "savitzky_golay",
    "sliding_polynomial",
]


@dataclass(frozen=True)
class DerivativeEstimate:
    """Smoothed value ``y`` and derivatives ``dy`` (per time unit) and ``d2y`` at each sample.

    ``valid`` is False where the estimator reports nothing yet (start-up) or at all; those
    entries of ``y``, ``dy`` and ``d2y`` are NaN.
    """

    y: np.ndarray
    dy: np.ndarray
    d2y: np.ndarray
    valid: np.ndarray
    method: str
    params: dict


def _check_series(t, y):
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.ndim != 1:
        raise ValueError(f"t and y must be 1-D, got t.ndim={t.ndim}, y.ndim={y.ndim}")
    if t.shape != y.shape:
        raise ValueError(f"t and y must have the same length, got {t.size} and {y.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t holds non-finite values")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        i = int(np.argmax(~(np.diff(t) > 0)))
        raise ValueError(f"t must be strictly increasing, got t[{i}]={float(t[i])!r} >= t[{i + 1}]={float(t[i + 1])!r}")
    return t, y


def _check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {name}={value!r}")
    return int(value)


def _fit_at_end(ts, ys, order):
    """Least-squares polynomial of degree ``order`` through (ts, ys), evaluated at ts[-1].

    Time is mapped affinely onto u in [-1, 1] over the fit's span (ts[-1] -> u = 1 exactly), the
    fit is ``numpy.polynomial.polynomial.polyfit`` (column-scaled Vandermonde, SVD least squares),
    and value, d/dt = (d/du) / half and d2/dt2 = (d2/du2) / half^2 are taken at u = 1.

    Notes: on the IQM series of a reference dataset (12 textures, orders 2-8) this route and a
    ``Polynomial.fit(ts, ys, order)`` both agree with the exact (rational-arithmetic) least-squares
    fit to rounding; this one was the closer of the two (max relative VTC error 7e-11 against 6e-10).
    """
    half = 0.5 * (ts[-1] - ts[0])
    centre = 0.5 * (ts[-1] + ts[0])
    c = P.polyfit((ts - centre) / half, ys, order)
    return (P.polyval(1.0, c), P.polyval(1.0, P.polyder(c, 1)) / half,
            P.polyval(1.0, P.polyder(c, 2)) / half**2)


def _causal_fits(t, y, order, window, first):
    n = t.size
    out = np.full((3, n), np.nan)
    for i in range(first, n):
        lo = 0 if window is None else max(0, i - window + 1)
        ts, ys = t[lo : i + 1], y[lo : i + 1]
        if not np.all(np.isfinite(ys)):
            continue
        out[:, i] = _fit_at_end(ts, ys, order)
    return out


def causal_polynomial(t, y, *, order: int = 6, window: int | None = None) -> DerivativeEstimate:
    """The paper's causal least-squares polynomial (Section 7, Appendix C). See module notes.

    Parameters
    ----------
    t, y : array_like, 1-D
        Sample times (strictly increasing) and values.
    order : int
        Polynomial degree, >= 1 (paper: 6).
    window : int or None
        ``None`` (paper): fit all samples up to each instant. Otherwise the number of most recent
        samples to fit, ``>= order + 1``.

    Start-up: the first ``order`` instants (fewer than ``order + 1`` samples) are NaN.
    """
    t, y = _check_series(t, y)
    order = _check_int("order", order, 1)
    if window is not None:
        window = _check_int("window", window, order + 1)
    out = _causal_fits(t, y, order, window, first=order)
    return _estimate(out, "causal_poly", {"order": order, "window": window})


def sliding_polynomial(t, y, *, order: int = 2, window: int = 9) -> DerivativeEstimate:
    """Causal sliding-window polynomial: degree ``order`` over the last ``window`` samples.

    Start-up: the first ``window - 1`` instants are NaN (every reported value uses a full window).
    """
    t, y = _check_series(t, y)
    order = _check_int("order", order, 1)
    window = _check_int("window", window, order + 1)
    out = _causal_fits(t, y, order, window, first=window - 1)
    return _estimate(out, "causal_window", {"order": order, "window": window})


def savitzky_golay(t, y, *, order: int = 3, window: int = 11) -> DerivativeEstimate:
    """Centred Savitzky-Golay smoothing and derivatives (non-causal), uniform steps only.

    The ``(window - 1) // 2`` samples at each end are NaN.
    """
    t, y = _check_series(t, y)
    order = _check_int("order", order, 1)
    window = _check_int("window", window, order + 2)
    if window % 2 == 0:
        raise ValueError(f"window must be odd for savgol, got window={window}")
    n = t.size
    out = np.full((3, n), np.nan)
    if n >= window:
        dt = np.diff(t)
        if not np.allclose(dt, dt[0], rtol=1e-6, atol=0):
            raise ValueError("savgol needs uniformly spaced times; use local_poly (the same fit in the actual times), causal_poly or causal_window")
        h = (window - 1) // 2
        for k in range(3):
            from scipy.signal import savgol_filter  # here, not at import: scipy.signal is most of a command's start-up

            out[k] = savgol_filter(y, window, order, deriv=k, delta=float(dt[0]), mode="interp")
        out[:, :h] = np.nan
        out[:, n - h :] = np.nan
    return _estimate(out, "savgol", {"order": order, "window": window})


def local_polynomial(t, y, *, order: int = 3, window: int = 11) -> DerivativeEstimate:
    r"""Centred local polynomial regression in time (non-causal), any time steps.

    At each sample ``i`` with ``h = (window - 1) / 2`` samples on either side, the least-squares
    polynomial

    .. math:: p_i(t) = \sum_{j=0}^{\mathrm{order}} c_j \left(\frac{t - t_i}{s_i}\right)^j,
        \qquad s_i = \max(t_i - t_{i-h},\; t_{i+h} - t_i)

    is fitted to ``(t[i-h : i+h+1], y[i-h : i+h+1])`` and evaluated at ``t_i``: value ``c_0``,
    derivative ``c_1 / s_i``, second derivative ``2 c_2 / s_i^2`` (per unit of ``t``). The
    centring on ``t_i`` and the scaling by ``s_i`` keep the Vandermonde matrix well conditioned
    whatever the time origin; the fit is ``numpy.polynomial.polynomial.polyfit`` (SVD least squares).

    Parameters
    ----------
    t, y : array_like, 1-D
        Sample times (strictly increasing, any spacing) and values.
    order : int
        Polynomial degree, >= 1 (default 3).
    window : int
        Samples per fit, odd, ``>= order + 2`` (default 11).

    The ``h`` samples at each end (where the centred window does not fit) are NaN, and so is every
    sample whose window holds a non-finite value.

    Notes
    -----
    On uniform steps this is the Savitzky-Golay filter with the same ``window`` and ``order``
    (``scipy.signal.savgol_filter(..., deriv=k, delta=dt)``): the same least-squares problem,
    solved here per sample instead of as one convolution.
    """
    t, y = _check_series(t, y)
    order = _check_int("order", order, 1)
    window = _check_int("window", window, order + 2)
    if window % 2 == 0:
        raise ValueError(f"window must be odd for local_poly, got window={window}")
    n = t.size
    h = (window - 1) // 2
    out = np.full((3, n), np.nan)
    for i in range(h, n - h):
        ts, ys = t[i - h : i + h + 1], y[i - h : i + h + 1]
        if not np.all(np.isfinite(ys)):
            continue
        s = max(t[i] - ts[0], ts[-1] - t[i])
        c = P.polyfit((ts - t[i]) / s, ys, order)
        out[:, i] = (c[0], c[1] / s, 2.0 * c[2] / s**2 if order >= 2 else 0.0)
    return _estimate(out, "local_poly", {"order": order, "window": window})


def _estimate(out, method, params):
    valid = np.all(np.isfinite(out), axis=0)
    out[:, ~valid] = np.nan
    return DerivativeEstimate(out[0], out[1], out[2], valid, method, params)


def as_estimate(out, n: int, name: str, params: dict | None = None) -> DerivativeEstimate:
    """An estimator's output as a :class:`DerivativeEstimate` of ``n`` samples: a
    :class:`DerivativeEstimate`, or a tuple ``(y, dy, d2y)`` of arrays (NaN where the estimator reports
    nothing). Anything else, or arrays of another length, is a :class:`~vtcsuite.errors.PluginError`
    naming the estimator."""
    from vtcsuite.errors import PluginError

    if isinstance(out, DerivativeEstimate):
        arrays = (out.y, out.dy, out.d2y)
        params = out.params if params is None else params
    elif isinstance(out, (tuple, list)) and len(out) == 3:
        arrays = out
    else:
        raise PluginError(f"cue estimator {name!r} returned {type(out).__name__}; it must return a DerivativeEstimate "
                          "or a tuple (y, dy, d2y) of arrays, one value per sample")
    try:
        stacked = np.array([np.asarray(a, dtype=float).reshape(-1) for a in arrays])
    except (TypeError, ValueError) as exc:
        raise PluginError(f"cue estimator {name!r} returned arrays that are not numbers of one length: {exc}") from None
    if stacked.shape != (3, n):
        raise PluginError(f"cue estimator {name!r} returned arrays of shape {stacked.shape[1:]} for {n} samples")
    return _estimate(stacked, name, dict(params or {}))


def _check_estimator(plugin) -> dict:
    """The cue-estimator contract: ``fn(t, y, **params)`` on 40 samples of ``exp(-t)`` (non-uniform
    times) returns a :class:`DerivativeEstimate` or ``(y, dy, d2y)`` of 40 values with at least one
    finite instant; built-ins are trusted (their tests check them)."""
    from vtcsuite.errors import PluginError

    if plugin.builtin:
        return {}
    t = np.linspace(0.0, 2.0, 40) ** 1.1
    try:
        out = plugin.obj(t, np.exp(-t))
    except Exception as exc:
        raise PluginError(f"cue estimator {plugin.name!r} ({plugin.origin}) raised {type(exc).__name__} on a 40-sample "
                          f"check series: {exc} (an estimator takes (t, y, **params))") from exc
    est = as_estimate(out, t.size, plugin.name)
    if not est.valid.any():
        raise PluginError(f"cue estimator {plugin.name!r} ({plugin.origin}) gave no finite estimate on a 40-sample "
                          "smooth check series")
    return {}


#: Name -> estimator (a :class:`vtcsuite.registry.Registry`: the built-ins, estimators registered with
#: :func:`register_estimator`, installed plug-ins of the entry-point group ``vtcsuite.estimators``, or
#: ``MODULE:FUNCTION`` references). Each takes ``(t, y, **params)`` and returns a
#: :class:`DerivativeEstimate` (a plug-in may return ``(y, dy, d2y)``).
DERIVATIVE_METHODS = Registry("cue estimator", "vtcsuite.estimators", check=_check_estimator)
for _name, _fn in (("causal_poly", causal_polynomial), ("causal_window", sliding_polynomial),
                   ("savgol", savitzky_golay), ("local_poly", local_polynomial)):
    DERIVATIVE_METHODS.register(_name, _fn, builtin=True)


def register_estimator(name: str, fn=None, *, replace: bool = False):
    """Register a cue estimator ``fn(t, y, **params)`` (value and first two time derivatives of a series
    in its own times) under ``name`` for every analysis of this process; usable as a decorator."""
    return DERIVATIVE_METHODS.register(name, fn, replace=replace)


def estimate_derivatives(t, y, *, method: str = "causal_poly", **params) -> DerivativeEstimate:
    """Dispatch to an estimator of :data:`DERIVATIVE_METHODS` by name or ``MODULE:FUNCTION`` reference; a
    plug-in's failure is a :class:`~vtcsuite.errors.PluginError` naming it."""
    from vtcsuite.errors import PluginError

    p = DERIVATIVE_METHODS.resolve(method)
    if p.builtin:
        return p.obj(t, y, **params)
    t = np.asarray(t, dtype=float)
    try:
        out = p.obj(t, np.asarray(y, dtype=float), **params)
    except Exception as exc:
        raise PluginError(f"cue estimator {p.name!r} ({p.origin}) raised {type(exc).__name__}: {exc}") from exc
    return as_estimate(out, t.size, p.name, params)


def measured_vtc(t, iqm, *, method: str = "causal_poly", **params) -> np.ndarray:
    r"""Measured VTC, :math:`\dot{\mathrm{IQM}} / \mathrm{IQM}` (Section 5.3), in 1/(unit of t).

    Both the rate and the value come from the same estimator (the smoothed IQM, not the raw
    sample, is the denominator). NaN where the estimator reports nothing.
    """
    est = estimate_derivatives(t, iqm, method=method, **params)
    with np.errstate(divide="ignore", invalid="ignore"):
        return est.dy / est.y


def measured_tvtc(t, iqm, *, method: str = "causal_poly", **params) -> np.ndarray:
    r"""Measured TVTC, :math:`\ddot{\mathrm{IQM}}/\mathrm{IQM} - (\dot{\mathrm{IQM}}/\mathrm{IQM})^2`,
    in 1/(unit of t)^2, from the same estimator as :func:`measured_vtc`."""
    est = estimate_derivatives(t, iqm, method=method, **params)
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = est.dy / est.y
        return est.d2y / est.y - r1**2
