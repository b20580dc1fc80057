r"""Camera and imaging constants shared by specs, renderers and analysis (layer 0).

Nothing here imports from the rest of the suite, so that the spec layer, the renderers and the
analysis can all use one definition of:

- the pinhole focal length in pixels, ``f_px = (width / 2) / tan(fov_x / 2)``;
- the thin-lens blur-circle radius of Eq. A4 (``shared/seeds/000``, Appendix A),

  .. math:: \sigma_{px} = a f_{px} \left(\frac{1}{R_0} - \frac{1}{R}\right)

  (``k = a f_px``: aperture *radius* ``a`` and ranges in one unit, mm in the suite);
- the Rec. 709 luminance of linear RGB (the datasets' ``Y`` channel, what the IQM reads);
- pinhole intrinsics in pixels (Meyer's convention, ``shared/seeds/001``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Intrinsics", "LUMINANCE_WEIGHTS", "blur_radius", "focal_length_px", "luminance"]

#: Rec. ITU-R BT.709 / sRGB luminance weights (linear RGB -> Y), as used by Mitsuba's
#: ``luminance()`` and by the datasets' ``Y`` channel.
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels: focal lengths ``fx``, ``fy`` and principal point ``xc``, ``yc``."""

    fx: float
    fy: float
    xc: float
    yc: float


def focal_length_px(width_px: float, fov_x_deg: float) -> float:
    """``f_px = (width / 2) / tan(fov_x / 2)``: the focal length in pixels of a horizontal field of view."""
    return 0.5 * float(width_px) / math.tan(math.radians(0.5 * float(fov_x_deg)))


def blur_radius(R, R0, k):
    r"""Radius of the blur circle of a fixed-focus thin lens, Eq. A4.

    .. math:: \sigma = k \left(\frac{1}{R_0} - \frac{1}{R}\right)

    Parameters
    ----------
    R : array_like
        Range to the surface (length).
    R0 : array_like
        Focus distance (length), > 0.
    k : array_like
        Camera constant ``F v0 / f`` (paper) in (image length) x (length). For a thin lens
        with aperture radius ``a`` and focal length in pixels ``f_px``, ``k = a * f_px`` gives
        ``sigma`` in pixels when ``a`` and ``R`` share a unit (this is Mitsuba's ``thinlens``).

    Returns
    -------
    ndarray
        Signed blur radius: positive for ``R > R0``, negative in front of the focal plane. Take
        ``abs`` for the geometric radius. Defined for every ``R > 0``; NaN for ``R <= 0``.

    Raises
    ------
    ValueError
        If any ``R0 <= 0`` (or NaN).

    Warnings
    --------
    ``k = a * f_px`` uses the aperture *radius*, not its diameter, and ``R``, ``R0`` and ``a``
    in the same unit (mm throughout the suite; Mitsuba scenes are in metres).
    """
    R0 = np.asarray(R0, dtype=float)
    bad = ~(R0 > 0)  # also catches NaN
    if np.any(bad):
        raise ValueError(f"R0 must be > 0 (the focus distance / clearance), got R0={R0[bad].ravel()[0]!r}")
    R, R0, k = np.broadcast_arrays(np.asarray(R, dtype=float), R0, np.asarray(k, dtype=float))
    out = np.full(R.shape, np.nan)
    with np.errstate(invalid="ignore"):
        m = R > 0
    out[m] = k[m] * (1.0 / R0[m] - 1.0 / R[m])
    return out[()] if out.ndim == 0 else out


def luminance(image) -> np.ndarray:
    """Linear luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` of an ``(H, W, 3)`` image.

    A 2-D array is returned unchanged (as an array). Anything else raises ``ValueError``.
    """
    a = np.asarray(image)
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[2] == 3:
        w = np.asarray(LUMINANCE_WEIGHTS, dtype=np.float64 if a.dtype == np.float64 else np.float32)
        return np.tensordot(a.astype(w.dtype, copy=False), w, axes=([2], [0]))
    raise ValueError(f"image must be 2-D (H, W) or RGB (H, W, 3), got shape {a.shape}")
