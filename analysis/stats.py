r"""Binomial proportions and their confidence intervals, shared by the experiments that count outcomes
(collision-free runs, correctly classified fixations, detections).

- :func:`clopper_pearson_interval`: the exact interval (Clopper and Pearson 1934), conservative: its
  coverage is at least the confidence level for every true proportion.
- :func:`wilson_interval`: the Wilson score interval (Wilson 1927), coverage near the level on average.
- :func:`binomial_rate`: ``k / n`` with its interval by name (:data:`INTERVAL_METHODS`).

Counts are integers ``0 <= k <= n``; anything else raises ``ValueError`` naming the values. ``n = 0``
gives the interval ``(0, 1)`` (no trials, no information) and a rate of None.
"""

from __future__ import annotations

import math


__all__ = ["CONFIDENCE", "INTERVAL_METHODS", "binomial_rate", "clopper_pearson_interval", "wilson_interval"]

#: The default confidence level of an interval.
CONFIDENCE = 0.95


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


def clopper_pearson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    r"""The exact (Clopper-Pearson) interval of a binomial proportion from ``k`` successes in ``n`` trials.

    .. math::

        p_{lo} = B^{-1}(\alpha/2;\ k, n - k + 1), \qquad p_{hi} = B^{-1}(1 - \alpha/2;\ k + 1, n - k)

    with :math:`B^{-1}` the beta quantile and :math:`\alpha = 1 -` ``confidence``; ``p_lo = 0`` for ``k = 0``
    and ``p_hi = 1`` for ``k = n``. For ``k = n`` the lower end is ``(alpha / 2)^(1/n)`` (4 of 4 at 95 %: 0.398).
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    a = 1.0 - _check_confidence(confidence)
    from scipy import stats  # lazy: scipy.stats costs start-up time
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def wilson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    r"""The Wilson score interval of a binomial proportion (no continuity correction).

    .. math::

        \frac{\hat p + z^2 / 2n \pm z \sqrt{\hat p (1 - \hat p) / n + z^2 / 4 n^2}}{1 + z^2 / n},
        \qquad \hat p = k / n,\ z = \Phi^{-1}(1 - \alpha / 2)
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    from scipy import stats  # lazy: scipy.stats costs start-up time
    z = float(stats.norm.ppf(1 - (1.0 - _check_confidence(confidence)) / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


#: Binomial interval methods: name -> function ``(k, n, *, confidence) -> (lo, hi)``.
INTERVAL_METHODS = {"clopper-pearson": clopper_pearson_interval, "wilson": wilson_interval}


def binomial_rate(k: int, n: int, *, method: str = "clopper-pearson", confidence: float = CONFIDENCE) -> dict:
    """``{"k", "n", "rate", "lo", "hi", "method", "confidence"}``: the proportion ``k / n`` (None for ``n = 0``)
    with its interval by ``method`` (a key of :data:`INTERVAL_METHODS`)."""
    if method not in INTERVAL_METHODS:
        raise ValueError(f"interval method {method!r}: choose one of {sorted(INTERVAL_METHODS)}")
    k, n = _check_counts(k, n)
    lo, hi = INTERVAL_METHODS[method](k, n, confidence=confidence)
    return {"k": k, "n": n, "rate": k / n if n else None, "lo": lo, "hi": hi, "method": method,
            "confidence": confidence}
