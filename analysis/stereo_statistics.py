"""Binomial and over-realisation intervals of the stereo detection experiment (pure numerics).

A detection rate is a binomial proportion over realisations, a false-alarm rate one over windows x
realisations; :func:`binomial_rate` gives either with its interval (:data:`INTERVAL_METHODS`: exact
Clopper-Pearson or Wilson), :func:`expected_count_interval` maps it onto an expected count over a region of
windows, and :func:`rate_over_realisations` gives the Student-t interval over the per-realisation rates
(robust to correlation between the windows of one realisation). :func:`log_interp_within` reads a
positive quantity (range noise) between measured distance bins.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["CONFIDENCE", "INTERVAL_METHODS", "binomial_rate", "clopper_pearson_interval", "expected_count_interval",
           "log_interp_within", "rate_over_realisations", "wilson_interval"]

#: The confidence level of every interval in the experiment.
CONFIDENCE = 0.95
#: Binomial interval methods: name -> function ``(k, n, *, confidence) -> (lo, hi)``.
INTERVAL_METHODS: dict = {}
def clopper_pearson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion from ``k`` successes in ``n`` trials.

    .. math::

        p_{lo} = B^{-1}(\\alpha/2;\\ k, n - k + 1), \\qquad p_{hi} = B^{-1}(1 - \\alpha/2;\\ k + 1, n - k)

    with :math:`B^{-1}` the beta quantile, :math:`\\alpha = 1 -` ``confidence``, ``p_lo = 0`` for ``k = 0`` and
    ``p_hi = 1`` for ``k = n`` (Clopper and Pearson 1934). Its coverage is at least ``confidence`` for every
    true proportion (conservative). ``n = 0`` gives ``(0, 1)``: no trials, no information.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    a = 1.0 - _check_confidence(confidence)
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def wilson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (no continuity correction).

    .. math::

        \\frac{\\hat p + z^2 / 2n \\pm z \\sqrt{\\hat p (1 - \\hat p) / n + z^2 / 4 n^2}}{1 + z^2 / n},
        \\qquad \\hat p = k / n,\\ z = \\Phi^{-1}(1 - \\alpha / 2)

    (Wilson 1927). Its coverage is close to ``confidence`` on average over the proportion, below it at some
    proportions. ``n = 0`` gives ``(0, 1)``.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    z = float(stats.norm.ppf(1 - (1.0 - _check_confidence(confidence)) / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


INTERVAL_METHODS.update({"clopper-pearson": clopper_pearson_interval, "wilson": wilson_interval})


def _check_counts(k, n) -> tuple[int, int]:
    if isinstance(k, bool) or isinstance(n, bool) or int(k) != k or int(n) != n:
        raise ValueError(f"binomial counts must be integers, got k = {k!r}, n = {n!r}")
    k, n = int(k), int(n)
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"binomial counts need 0 <= k <= n, got k = {k}, n = {n}")
    return k, n


def _check_confidence(confidence) -> float:
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return c


def binomial_rate(k: int, n: int, *, method: str = "clopper-pearson", confidence: float = CONFIDENCE) -> dict:
    """``{"k", "n", "rate", "lo", "hi", "method", "confidence"}``: the proportion ``k / n`` (None for ``n = 0``)
    with its interval by ``method`` (a key of :data:`INTERVAL_METHODS`)."""
    if method not in INTERVAL_METHODS:
        raise ValueError(f"interval method {method!r}: choose one of {sorted(INTERVAL_METHODS)}")
    k, n = _check_counts(k, n)
    lo, hi = INTERVAL_METHODS[method](k, n, confidence=confidence)
    return {"k": k, "n": n, "rate": k / n if n else None, "lo": lo, "hi": hi, "method": method,
            "confidence": confidence}


def expected_count_interval(p_interval: tuple[float, float], n_windows: float) -> tuple[float, float]:
    """The interval of an expected count ``n_windows p`` from the interval ``(lo, hi)`` of ``p``.

    ``n_windows p`` is monotone in ``p``, so the interval maps through: ``(n lo, n hi)``, at the same
    confidence (it inherits the binomial interval's assumption of independent windows).
    """
    lo, hi = p_interval
    return float(n_windows) * float(lo), float(n_windows) * float(hi)



def rate_over_realisations(counts, trials, confidence: float = CONFIDENCE) -> dict:
    """Mean of the per-realisation rates ``counts / trials`` (realisations with no trial left out) with a
    Student-t interval over realisations, clipped to [0, 1]:

    .. math:: \\bar r \\pm t_{1 - \\alpha/2,\\ n - 1}\\, s_r / \\sqrt{n}

    Unlike the pooled binomial interval it does not assume the windows of one realisation independent.
    ``{"mean", "lo", "hi", "realisations"}``; ``lo`` and ``hi`` are None below two realisations.
    """
    c, n = np.asarray(counts, float), np.asarray(trials, float)
    ok = n > 0
    r = c[ok] / n[ok]
    if r.size < 2:
        return {"mean": float(r.mean()) if r.size else None, "lo": None, "hi": None, "realisations": int(r.size)}
    half = float(stats.t.ppf(0.5 + confidence / 2, r.size - 1)) * float(r.std(ddof=1)) / math.sqrt(r.size)
    return {"mean": float(r.mean()), "lo": max(0.0, float(r.mean()) - half), "hi": min(1.0, float(r.mean()) + half),
            "realisations": int(r.size)}


def log_interp_within(x: float, xs, ys) -> float | None:
    """``y`` at ``x``, interpolated linearly in ``log y`` between the points ``(xs, ys)`` (``xs`` increasing,
    ``ys > 0``); None when ``x`` lies outside ``[min xs, max xs]`` or there are no points (no extrapolation)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    if xs.size == 0 or not xs.min() <= x <= xs.max():
        return None
    return float(np.exp(np.interp(x, xs, np.log(ys))))
