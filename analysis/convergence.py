r"""Convergence of the IQM under Monte Carlo noise: how much bias is left after n samples per pixel.

The IQM (Eq. 3) is a mean of absolute differences. Pixel noise of variance ``v`` (per-pixel variance
of the mean of ``m`` samples: ``v = s^2 / m``) inflates it: where a difference ``d`` is large against
the noise, ``E|d + e| - |d| ~ v / |d|`` (bias ~ 1/m); where it is small (heavily blurred or
low-contrast frames), ``E|e| ~ sqrt(v)`` (bias ~ m^{-1/2}). A frame mixes both, so the IQM at a budget
of ``m`` samples is modelled locally as a power law

.. math:: I(m) = I_\infty + c\, m^{-p}, \qquad 1/2 \lesssim p \lesssim 1 .

The two-half debiased IQM of the analysis (:func:`vtcsuite.analysis.pipeline.debiased_iqm`),
``D = 2 I(n) - I(n/2)``, cancels the term exactly when ``p = 1`` and leaves

.. math:: E[D] - I_\infty = c\, n^{-p} (2 - 2^p)

otherwise (``p = 1/2``: 0.59 of the raw bias ``c n^{-p}`` remains).

Estimator (no reference needed). Render in rounds: round ``j`` gives two independent images
``a_j``, ``b_j`` of ``r`` samples each. After an even number ``k >= 2`` of rounds, ``A`` = mean of
the ``a``'s, ``B`` = mean of the ``b``'s, ``Y = (A + B)/2`` (``n = 2 k r`` samples), and ``A1``,
``A2``, ``B1``, ``B2`` the means of the ``a``'s and ``b``'s of the even and of the odd rounds
(quarter images); three budgets are measured on the same samples (:func:`budget_iqms`):

- ``I(n) = IQM(Y)``, ``I(n/2) = (IQM(A) + IQM(B))/2``, ``I(n/4)`` = the mean IQM of the four quarter
  images.

The differences ``I(n/4) - I(n/2) = c (n/2)^{-p} (2^p - 1)`` and ``I(n/2) - I(n) = c (n/2)^{-p}
(1 - 2^{-p})`` have the ratio ``2^p`` (:func:`budget_ratio` with ``k = 2``; the general
:func:`iqm_budget_fit` takes a low budget ``n/(2k)``, e.g. the single images, and solves for ``p``
by bisection in ``[0.25, 2]``), then ``c n^{-p} = (I(n/2) - I(n)) / (2^p - 1)`` and ``I_inf``; the
remaining relative bias of ``D`` is :func:`remaining_bias`. Where the ratio is not positive or the
differences are not above the IQM's own noise (twice the standard error of the low budget's IQM,
from the spread of its images), ``p = 1/2`` is taken: the largest remaining bias the noise physics
allows, so the estimate stays conservative.

Why this estimator: with ``p = 1`` the raw bias ``c n^{-p}`` it uses is exactly the halves
estimator ``(IQM(A) + IQM(B))/2 - IQM(Y)``: ``A = Y + (A - B)/2``, ``B = Y - (A - B)/2``, and the
noise field ``(A - B)/2`` has the variance of ``Y``'s noise, so each half carries twice the noise
variance of ``Y`` (under a 1/m law, twice its bias). The third budget costs no samples and measures
whether the law is 1/m or slower, which the two halves alone cannot tell: for the low-contrast
photographs the 1/m assumption leaves 33-55 % of bias at 2 x 64 spp. Why quarters and not the single
images: the local exponent grows with the budget (from 1/2 where the noise hides the differences
towards 1, with a logarithmic correction, where it does not), and ``D``'s bias depends on the exponent
between ``n/2`` and ``n``; the nearer the third budget, the nearer the fitted exponent. On Gaussian
noise (``tests/test_convergence.py``) the single-image budget over-estimated the remaining bias by
2.9-6.5x at 8 rounds, the quarters by 2.4-2.9x, at about twice the scatter. Either way the exponent
is under-estimated where it is still growing, so the estimate errs on the safe side (too many
samples, not too few).

Warnings: the budgets count *independent images averaged*, so the law is in units of replicates of
``r`` samples; a stratified sampler's single image of ``m`` samples is less noisy than ``m / r``
averaged replicates, and the fit says nothing about it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CONSERVATIVE_EXPONENT", "EXPONENT_RANGE", "BudgetFit", "budget_iqms", "budget_ratio", "iqm_budget_fit",
           "remaining_bias"]

#: The exponent taken when the three budgets do not determine one (pure noise: bias ~ m^{-1/2}).
CONSERVATIVE_EXPONENT = 0.5
#: The bisection interval of the exponent ``p``.
EXPONENT_RANGE = (0.25, 2.0)


def budget_ratio(p, k: int = 2):
    r"""``(I(n/(2k)) - I(n/2)) / (I(n/2) - I(n))`` under ``I(m) = I_inf + c m^{-p}``:

    .. math:: \rho(p) = \frac{k^p - 1}{1 - 2^{-p}}

    dimensionless; ``rho = 2^p`` for ``k = 2`` (budgets ``n/4``, ``n/2``, ``n``). Increasing in ``p``
    for ``k >= 2``.
    """
    p = np.asarray(p, float)
    return (float(k) ** p - 1.0) / (1.0 - 2.0 ** (-p))


@dataclass(frozen=True)
class BudgetFit:
    """The power law ``I(m) = iqm_limit + c m^-exponent`` through the three budgets of
    :func:`iqm_budget_fit` (IQM in the image's intensity unit, ``m`` in samples per pixel).

    ``bias_full`` is ``c n^-p``, the raw bias of ``I(n) = IQM(Y)`` (absolute, IQM units);
    ``exponent_source`` is ``"fit"`` or why the conservative exponent was taken."""

    iqm_low: float
    iqm_half: float
    iqm_full: float
    k: int
    exponent: float
    exponent_source: str
    bias_full: float
    iqm_limit: float


def iqm_budget_fit(iqm_low: float, iqm_half: float, iqm_full: float, *, k: int = 2,
                   iqm_low_se: float = 0.0) -> BudgetFit:
    """Fit ``I(m) = I_inf + c m^-p`` through ``I(n/(2k))``, ``I(n/2)``, ``I(n)`` (see the module notes).

    Parameters
    ----------
    iqm_low, iqm_half, iqm_full : float
        ``I(n/(2k))`` (mean IQM of the ``2k`` images of ``n/(2k)`` samples each: the four quarter
        images with ``k = 2``, or the ``2k`` single images of ``k`` rounds), ``I(n/2)`` (mean of
        ``IQM(A)``, ``IQM(B)``), ``I(n)`` (``IQM((A + B)/2)``), in the image's intensity unit.
    k : int, optional
        ``>= 2``: the low budget is ``n/(2k)`` samples per pixel (default 2: ``n/4``).
    iqm_low_se : float, optional
        Standard error of ``iqm_low`` (the spread of its images' IQMs over ``sqrt(2k)``);
        differences not above twice it count as noise.

    Returns
    -------
    BudgetFit
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"k must be an integer >= 2 (three distinct budgets), got k={k!r}")
    k = int(k)
    vals = (iqm_low, iqm_half, iqm_full, iqm_low_se)
    if not all(math.isfinite(float(v)) for v in vals):
        raise ValueError(f"IQM values must be finite, got {vals!r}")
    d1, d2 = float(iqm_low) - float(iqm_half), float(iqm_half) - float(iqm_full)
    floor = 2.0 * float(iqm_low_se)
    lo, hi = EXPONENT_RANGE
    if d1 <= 0 or d2 <= 0:
        p, why = CONSERVATIVE_EXPONENT, "differences not positive (noise-dominated)"
    elif d1 <= floor or d2 <= floor:
        p, why = CONSERVATIVE_EXPONENT, "differences below the IQM's own noise"
    else:
        rho = d1 / d2
        if rho <= budget_ratio(lo, k):
            p = lo
        elif rho >= budget_ratio(hi, k):
            p = hi
        else:
            a, b = lo, hi
            for _ in range(60):  # |b - a| < 1.75 * 2^-60
                mid = 0.5 * (a + b)
                a, b = (mid, b) if budget_ratio(mid, k) < rho else (a, mid)
            p = 0.5 * (a + b)
        why = "fit"
    bias_full = d2 / (2.0 ** p - 1.0)
    return BudgetFit(float(iqm_low), float(iqm_half), float(iqm_full), k, float(p), why, float(bias_full),
                     float(iqm_full) - float(bias_full))


def remaining_bias(fit: BudgetFit) -> float:
    r"""Estimated relative bias of the debiased IQM ``D = 2 I(n) - I(n/2)``:

    .. math:: e = \frac{c\, n^{-p} (2 - 2^p)}{I_\infty}

    dimensionless (0.01 = 1 %); positive when ``D`` is too large. ``I_inf <= 0`` (the fitted noise
    term is all of ``I(n)``: the frame does not resolve the signal's IQM) gives ``+-inf``, the sign of
    the bias: no finite bound holds there. (This used to return ``e`` relative to ``I(n)``, which is
    the noise's IQM, not the signal's: at paper scale, weave at 600 mm, 2 x 64 spp, that said 64 %
    where ``D`` measured against the noise-free reference was 1175 % too large; see
    ``tests/test_convergence.py``.) A constant image (all IQMs 0) gives 0.
    """
    b = fit.bias_full * (2.0 - 2.0 ** fit.exponent)
    if fit.iqm_limit > 0:
        return float(b / fit.iqm_limit)
    return 0.0 if b == 0 else math.copysign(math.inf, b)


def budget_iqms(quarter_iqms, iqm_a: float, iqm_b: float, iqm_mean: float) -> dict:
    """The three budgets of :func:`iqm_budget_fit` from the IQMs of one frame's images.

    ``quarter_iqms``: the IQM of each of the four quarter images ``A1, A2, B1, B2`` (``n/4`` samples
    each; with a list of ``2k`` single images instead, pass ``k = len / 2`` to the fit: see
    :func:`iqm_budget_fit`); ``iqm_a``, ``iqm_b``: of ``A``, ``B``; ``iqm_mean``: of ``(A + B)/2``.
    Returns ``{"iqm_low", "iqm_half", "iqm_full", "iqm_low_se", "k"}``, the keyword arguments of
    :func:`iqm_budget_fit`.
    """
    s = np.asarray(quarter_iqms, float)
    if s.ndim != 1 or s.size < 4 or s.size % 2:
        raise ValueError(f"quarter_iqms must hold 4 (or 2k >= 4 single-image) values, got shape {s.shape}")
    return {"iqm_low": float(s.mean()), "iqm_half": 0.5 * (float(iqm_a) + float(iqm_b)),
            "iqm_full": float(iqm_mean), "iqm_low_se": float(s.std(ddof=1) / math.sqrt(s.size)),
            "k": s.size // 2}
