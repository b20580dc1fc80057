"""Binomial and over-realisation intervals of the stereo detection experiment (pure numerics).

A detection rate is a binomial proportion over realisations, a false-alarm rate one over windows x
realisations; :func:`binomial_rate` (from :mod:`vtcsuite.analysis.stats`, re-exported here) gives either
with its interval (:data:`INTERVAL_METHODS`: exact Clopper-Pearson or Wilson), :func:`expected_count_interval` maps it onto an expected count over a region of
windows, and :func:`rate_over_realisations` gives the Student-t interval over the per-realisation rates
(robust to correlation between the windows of one realisation). :func:`log_interp_within` reads a
positive quantity (range noise) between measured distance bins.
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.analysis.stats import CONFIDENCE, INTERVAL_METHODS, binomial_rate, clopper_pearson_interval, wilson_interval

__all__ = ["CONFIDENCE", "INTERVAL_METHODS", "binomial_rate", "clopper_pearson_interval", "expected_count_interval",
           "log_interp_within", "rate_over_realisations", "wilson_interval"]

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
    from scipy import stats  # lazy: scipy.stats costs start-up time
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
