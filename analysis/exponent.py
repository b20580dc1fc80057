r"""The exponent of the IQM against the blur radius: the number the paper's claim is about.

Source: "Novel active-vision-based motion cues for local navigation" (``shared/seeds/000``),
Section 5.3 and Appendix A. The theoretical cue is :math:`\mathrm{VTC} = -\dot\sigma/\sigma` (Eq. A6
with the blur-circle radius :math:`\sigma` of Eq. A4). If the IQM follows a power law of the blur,

.. math:: \mathrm{IQM} = A\,\sigma^{-s}
          \quad\Rightarrow\quad
          \frac{\dot{\mathrm{IQM}}}{\mathrm{IQM}} = -s\,\frac{\dot\sigma}{\sigma} = s\,\mathrm{VTC},

so the measured VTC is exactly ``s`` times the theoretical one, whatever the trajectory: ``s = 1``
is the paper's claim, and ``s`` is the ratio measured/theory that a power law implies.

Sign convention: this module reports ``s`` as the **positive** exponent of ``IQM ~ sigma^-s`` (the
IQM falls as the blur grows, so ``s > 0`` for every texture seen so far). The slope of
``log IQM`` against ``log sigma`` is ``-s``.

- :func:`fit_exponent`: ``s`` over a set of frames by least squares of ``log IQM`` on
  ``log sigma``, with its standard error;
- :func:`local_exponent`: ``s`` along the path, the same fit in a sliding window of frames;
- :func:`realisation_interval`: mean, standard deviation and Student-t interval of a statistic
  over texture realisations (several texture offsets or seeds).

Arrays in, small results out; no file is read here (the experiment layer does that).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ExponentFit", "RealisationInterval", "fit_exponent", "local_exponent", "realisation_interval"]


@dataclass(frozen=True)
class ExponentFit:
    """Result of :func:`fit_exponent`.

    ``s``: the positive exponent of ``IQM ~ sigma^-s`` (dimensionless); ``stderr``: its ordinary
    least-squares standard error (NaN with fewer than 3 frames); ``log_amplitude``: ``log A`` of
    ``IQM = A sigma^-s`` (natural log, ``A`` in IQM units at ``sigma = 1 px``); ``n_frames``: the
    frames used; ``rms_residual``: RMS of the log residuals (0 for an exact power law).
    """

    s: float
    stderr: float
    log_amplitude: float
    n_frames: int
    rms_residual: float

    def as_dict(self) -> dict:
        return {"s": self.s, "stderr": self.stderr, "log_amplitude": self.log_amplitude, "n_frames": self.n_frames,
                "rms_residual": self.rms_residual}


@dataclass(frozen=True)
class RealisationInterval:
    """Result of :func:`realisation_interval`: ``mean``, ``std`` (ddof = 1), the two-sided Student-t
    interval ``[lo, hi]`` of the mean at ``level``, its ``half_width`` and ``n`` (finite values)."""

    mean: float
    std: float
    lo: float
    hi: float
    half_width: float
    n: int
    level: float

    def as_dict(self) -> dict:
        return {"mean": self.mean, "std": self.std, "lo": self.lo, "hi": self.hi, "half_width": self.half_width,
                "n": self.n, "level": self.level}

    def contains(self, value: float) -> bool:
        """Whether ``lo <= value <= hi`` (False where the interval is undefined)."""
        return bool(np.isfinite(self.lo) and self.lo <= value <= self.hi)


def _series(sigma_px, iqm, what: str):
    sigma = np.asarray(sigma_px, dtype=float)
    q = np.asarray(iqm, dtype=float)
    if sigma.ndim != 1 or q.ndim != 1:
        raise ValueError(f"{what}: sigma_px and iqm must be 1-D series, got {sigma.ndim}-D and {q.ndim}-D")
    if sigma.shape != q.shape:
        raise ValueError(f"{what}: sigma_px and iqm must have the same length, got {sigma.size} and {q.size}")
    # usable frames: finite, positive blur magnitude and IQM (the logs exist)
    sig = np.abs(sigma)
    ok = np.isfinite(sig) & np.isfinite(q) & (sig > 0) & (q > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(ok, np.log(np.where(ok, sig, 1.0)), np.nan)
        y = np.where(ok, np.log(np.where(ok, q, 1.0)), np.nan)
    return x, y, ok


def fit_exponent(sigma_px, iqm, mask=None) -> ExponentFit:
    r"""Exponent ``s`` of ``IQM ~ sigma^-s`` by least squares of ``log IQM`` on ``log sigma``.

    .. math:: \log \mathrm{IQM}_i = \log A - s \log \sigma_i + \varepsilon_i, \qquad
              \mathrm{se}(s) = \sqrt{\frac{\sum_i \hat\varepsilon_i^2 / (n - 2)}{\sum_i (\log\sigma_i - \overline{\log\sigma})^2}}

    Parameters
    ----------
    sigma_px : 1-D array
        Blur-circle radius per frame (px, Eq. A4). Used by magnitude: Eq. A4 is signed in front of R0.
    iqm : 1-D array
        IQM per frame (Eq. 3; any constant normaliser cancels in ``s``).
    mask : 1-D bool array, optional
        Frames to use (for instance the evaluation range, or the frames where the IQM-VTC link is
        expected). Frames whose blur or IQM is not finite and positive are left out in any case.

    Returns
    -------
    ExponentFit
        ``s`` positive for an IQM that falls with the blur. NaN (never an error) when fewer than 2
        usable frames remain or the blur does not vary; ``stderr`` NaN with fewer than 3.

    Notes
    -----
    ``stderr`` is the textbook OLS error: it assumes independent residuals of equal variance. The
    residuals of a rendered series are neither (they are the texture's deviation from a power law,
    correlated from frame to frame), so it states the precision of the fit to *this* realisation,
    not the spread over textures; :func:`realisation_interval` over texture offsets gives that.

    Warnings
    --------
    ``s`` is the exponent against the blur **radius** in px; against the diameter or in mm the
    exponent is the same (a constant factor only moves ``log A``).
    """
    x, y, ok = _series(sigma_px, iqm, "fit_exponent")
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != ok.shape:
            raise ValueError(f"fit_exponent: mask must have the series' length {ok.size}, got shape {m.shape}")
        if m.dtype != bool:
            raise ValueError(f"fit_exponent: mask must be boolean, got dtype {m.dtype}")
        ok = ok & m
    n = int(ok.sum())
    nan = ExponentFit(float("nan"), float("nan"), float("nan"), n, float("nan"))
    if n < 2:
        return nan
    x, y = x[ok], y[ok]
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    if not sxx > 0:
        return nan
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = float(ym - slope * xm)
    resid = y - (intercept + slope * x)
    rss = float(np.sum(resid**2))
    se = float(np.sqrt(rss / (n - 2) / sxx)) if n > 2 else float("nan")
    return ExponentFit(-slope, se, intercept, n, float(np.sqrt(rss / n)))


def local_exponent(sigma_px, iqm, window: int = 5) -> np.ndarray:
    """``s`` along the path: :func:`fit_exponent` over a centred sliding window of ``window`` frames.

    Entry ``i`` is the exponent fitted to frames ``i - h .. i + h`` (``h = window // 2``); it is
    NaN for the first and last ``h`` frames, and where a frame in the window has no usable blur or
    IQM (not finite and positive) or the blur does not vary in the window.

    Parameters
    ----------
    sigma_px, iqm : 1-D arrays
        As for :func:`fit_exponent` (blur radius in px, IQM), in frame order.
    window : int
        Odd number of frames, at least 3.

    Returns
    -------
    ndarray, float64, the series' length
        The positive exponent (``IQM ~ sigma^-s`` locally). For an exact broken power law it equals
        each branch's exponent wherever the window lies inside that branch.
    """
    x, y, ok = _series(sigma_px, iqm, "local_exponent")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 3 or window % 2 == 0:
        raise ValueError(f"local_exponent: window must be an odd integer >= 3 (frames), got {window!r}")
    n = x.size
    out = np.full(n, np.nan)
    if n < window:
        return out
    h = window // 2
    xs = np.lib.stride_tricks.sliding_window_view(np.where(ok, x, 0.0), window)
    ys = np.lib.stride_tricks.sliding_window_view(np.where(ok, y, 0.0), window)
    good = np.lib.stride_tricks.sliding_window_view(ok, window).all(axis=1)
    xc = xs - xs.mean(axis=1, keepdims=True)
    yc = ys - ys.mean(axis=1, keepdims=True)
    sxx = np.sum(xc * xc, axis=1)
    sxy = np.sum(xc * yc, axis=1)
    good &= sxx > 0
    slope = np.full(sxx.shape, np.nan)
    slope[good] = sxy[good] / sxx[good]
    out[h:n - h] = -slope
    return out


def realisation_interval(values, level: float = 0.95) -> RealisationInterval:
    r"""Mean, standard deviation and Student-t interval of a statistic over texture realisations.

    .. math:: \bar v \pm t_{(1+\ell)/2,\,n-1}\; \frac{s_v}{\sqrt n}

    with ``s_v`` the sample standard deviation (ddof = 1) of the ``n`` finite values and ``l`` the
    ``level``. The interval covers the mean over realisations (the texture's statistic, as the
    number of realisations grows) with probability ``level`` when the values are independent and
    normal. Non-finite values (a failed fit) are left out and ``n`` counts the rest; with ``n < 2``
    the spread and the interval are NaN.

    Parameters
    ----------
    values : 1-D array
        One value per realisation (e.g. :func:`fit_exponent`'s ``s`` per texture offset).
    level : float
        Two-sided confidence level in (0, 1).
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1:
        raise ValueError(f"realisation_interval: values must be 1-D (one per realisation), got {v.ndim}-D")
    if not (isinstance(level, (float, int)) and 0 < level < 1):
        raise ValueError(f"realisation_interval: level must be in (0, 1), got {level!r}")
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return RealisationInterval(*(float("nan"),) * 5, 0, float(level))
    mean = float(v.mean())
    if n < 2:
        return RealisationInterval(mean, float("nan"), float("nan"), float("nan"), float("nan"), n, float(level))
    std = float(v.std(ddof=1))
    from scipy import stats  # lazy: scipy.stats costs start-up time
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * std / np.sqrt(n))
    return RealisationInterval(mean, std, mean - half, mean + half, half, n, float(level))
