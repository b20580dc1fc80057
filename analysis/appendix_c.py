"""Appendix C of ``shared/seeds/000``: which polynomial order smooths the blur-circle model?

The paper simulates ``sigma = k (1/R0 - 1/R)`` along its trajectory, fits causal least-squares
polynomials in time of increasing order, and concludes that "the order of the polynomial has to be
at least six". This module repeats the study with the suite's own estimator
(:func:`vtcsuite.analysis.derivatives.causal_polynomial`), with and without measurement noise, and
scores each order against the exact ``sigma``, ``sigma'`` and ``sigma''`` (Eqs. A4, A5 and the
derivative of A5), and against the exact VTC recovered from the fitted quantity.

Two fitted quantities are studied:

- ``"sigma"``: the blur radius itself, as the paper describes;
- ``"iqm_model"``: ``1/sigma``, the paper's model of the IQM (Appendix C: "only ... (IQM)^-1 is
  measurable"), which is what the pipeline actually fits. It diverges at ``R0``, so its
  trajectory stops one step short of ``R0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cues import vtc
from .derivatives import causal_polynomial

__all__ = ["OrderStudyRow", "order_study", "paper_trajectory", "study_range_mm"]


def paper_trajectory(*, R_start_mm=900.0, R_stop_mm=200.0, step_mm=10.0, dt_s=1.0):
    """The paper's Section 6 trajectory: constant speed from 900 to 200 mm in 10 mm steps.

    Returns ``(t_s, R_mm, R_dot_mm_s, R_ddot_mm_s2)``; ``dt_s`` per step (the paper gives no time
    base; every relative error below is independent of it).
    """
    n = int(round((R_start_mm - R_stop_mm) / step_mm)) + 1
    t = np.arange(n) * dt_s
    R = R_start_mm - step_mm * np.arange(n)
    R_dot = np.full(n, -step_mm / dt_s)
    return t, R, R_dot, np.zeros(n)


def _sigma_model(R, R_dot, R_ddot, R0, k):
    s = k * (1 / R0 - 1 / R)
    s1 = k * R_dot / R**2
    s2 = k * (R_ddot / R**2 - 2 * R_dot**2 / R**3)
    return s, s1, s2


def _nrmse(est, exact):
    return float(np.sqrt(np.mean((est - exact) ** 2)) / np.sqrt(np.mean(exact**2)))


@dataclass(frozen=True)
class OrderStudyRow:
    quantity: str
    order: int
    noise_rel: float
    err_value: float  # normalised RMS error of the smoothed value
    err_d1: float  # ... of the first derivative
    err_d2: float  # ... of the second derivative
    vtc_median_abs_err: float  # median |VTC_est / VTC - 1|


def study_range_mm(R_mm, R0_mm, orders, *, near_R0=1.25) -> tuple:
    """The distances the order study scores: from ``near_R0 * R0`` (away from the zero of sigma at
    R0) to the range at which the highest order has started (the causal fit of order n needs n + 1
    samples, so its first estimate is at sample n)."""
    R = np.asarray(R_mm, float)
    n = min(max(orders), R.size - 1)
    return (float(near_R0 * R0_mm), float(R[n]))


def order_study(*, orders=range(1, 9), noise_levels=(0.0, 0.001, 0.01), n_trials=20, R0_mm=200.0,
                k=1.0, eval_range_mm=None, seed=0, trajectory=None):
    """Score causal polynomial fits of each order on the sigma model.

    Noise is multiplicative Gaussian, ``y * (1 + noise_rel * N(0, 1))``, the form a relative
    measurement error of the IQM takes. ``trajectory`` is ``(t_s, R_mm, R_dot_mm_s, R_ddot_mm_s2)``
    (default: :func:`paper_trajectory`). Errors are evaluated at instants with ``R`` inside
    ``eval_range_mm`` (default :func:`study_range_mm`: every order past its start-up and ``sigma``
    away from its zero at R0), median over ``n_trials`` noise realisations (one when noise-free).

    Returns a list of :class:`OrderStudyRow`.
    """
    rng = np.random.default_rng(seed)
    rows = []
    t, R, R_dot, R_ddot = (np.asarray(a, float) for a in (trajectory if trajectory is not None else paper_trajectory()))
    if eval_range_mm is None:
        eval_range_mm = study_range_mm(R, R0_mm, orders)
    for quantity in ("sigma", "iqm_model"):
        sel = slice(None) if quantity == "sigma" else R > R0_mm  # 1/sigma diverges at R0
        tq, Rq, Rdq, Rddq = t[sel], R[sel], R_dot[sel], R_ddot[sel]
        s, s1, s2 = _sigma_model(Rq, Rdq, Rddq, R0_mm, k)
        if quantity == "sigma":
            y, y1, y2 = s, s1, s2
            vtc_of = lambda v, d1: -d1 / v  # noqa: E731  VTC = -sigma'/sigma
        else:
            y, y1, y2 = 1 / s, -s1 / s**2, 2 * s1**2 / s**3 - s2 / s**2
            vtc_of = lambda v, d1: d1 / v  # noqa: E731  VTC = IQM'/IQM
        vtc_exact = vtc(Rq, Rdq, R0_mm)
        ev = (Rq >= eval_range_mm[0]) & (Rq <= eval_range_mm[1])
        for noise in noise_levels:
            trials = 1 if noise == 0 else n_trials
            for order in orders:
                errs = []
                for _ in range(trials):
                    ym = y * (1 + noise * rng.standard_normal(y.size)) if noise else y
                    est = causal_polynomial(tq, ym, order=order)
                    with np.errstate(divide="ignore", invalid="ignore"):
                        v = vtc_of(est.y, est.dy)
                    errs.append((
                        _nrmse(est.y[ev], y[ev]),
                        _nrmse(est.dy[ev], y1[ev]),
                        _nrmse(est.d2y[ev], y2[ev]),
                        float(np.median(np.abs(v[ev] / vtc_exact[ev] - 1))),
                    ))
                med = np.median(np.array(errs), axis=0)
                rows.append(OrderStudyRow(quantity, int(order), float(noise), *map(float, med)))
    return rows
