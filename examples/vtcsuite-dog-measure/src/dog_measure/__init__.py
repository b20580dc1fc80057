"""An example vtcsuite plug-in: one focus measure and one cue estimator.

- :func:`dog_energy`, a focus measure (``image, *, window=None, **params -> float``): the mean squared
  difference-of-Gaussians response over the window, a band-pass energy. It scales with the square of
  the image gain (declared below, so vtcsuite does not need to measure it).
- :func:`global_quadratic`, a cue estimator (``t, y, **params -> (y, dy, d2y)``): one quadratic in time
  through the whole series. Deliberately simple: it shows the contract, and how the suite ranks a
  poor estimator.

Declared to vtcsuite in ``pyproject.toml`` under the entry-point groups ``vtcsuite.measures`` and
``vtcsuite.estimators``.
"""

import numpy as np
from numpy.polynomial import polynomial as P
from scipy.ndimage import gaussian_filter

from vtcsuite.analysis.focus import focus_window

__all__ = ["dog_energy", "global_quadratic"]


def dog_energy(image, *, window=None, sigma1=1.0, sigma2=2.0):
    """Mean squared difference-of-Gaussians response (``sigma1``, ``sigma2`` in px) over ``window``."""
    y = np.asarray(image, dtype=float)
    if y.ndim == 3:
        y = y @ np.array([0.2126, 0.7152, 0.0722])
    d = gaussian_filter(y, sigma1, mode="reflect") - gaussian_filter(y, sigma2, mode="reflect")
    r0, r1, c0, c1 = focus_window(y.shape, margin_px=0, window=window)
    return float(np.mean(d[r0:r1, c0:c1] ** 2))


#: What vtcsuite reads of the measure: its gain exponent n in M(g I) = g^n M(I).
dog_energy.vtcsuite_meta = {"gain_exponent": 2}


def global_quadratic(t, y):
    """Value, first and second time derivative of one least-squares quadratic through ``(t, y)``."""
    t = np.asarray(t, dtype=float)
    c = P.polyfit(t - t.mean(), np.asarray(y, dtype=float), 2)
    u = t - t.mean()
    return P.polyval(u, c), P.polyval(u, P.polyder(c)), P.polyval(u, P.polyder(c, 2))
