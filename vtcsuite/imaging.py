r"""Camera and imaging constants shared by specs, renderers and analysis (layer 0).

Nothing here imports from the rest of the suite, so that the spec layer, the renderers and the
analysis can all use one definition of:

- the pinhole focal length in pixels, ``f_px = (width / 2) / tan(fov_x / 2)``;
- the thin-lens blur-circle radius of Eq. A4 (``shared/seeds/000``, Appendix A),

  .. math:: \sigma_{px} = a f_{px} \left(\frac{1}{R_0} - \frac{1}{R}\right)

  (``k = a f_px``: aperture *radius* ``a`` and ranges in one unit, mm in the suite);
- the Rec. 709 luminance of linear RGB (the datasets' ``Y`` channel, what the IQM reads);
- pinhole intrinsics in pixels (Meyer's convention, ``shared/seeds/001``);
- the validity precondition of the IQM-VTC link, the blur radius against the IQM offsets
  (:data:`BLUR_MARGIN`, :func:`blur_to_offset`, :func:`margin_distance_mm`), shared by the
  analysis (which marks the frames) and the render job (which warns at start);
- the Gaussian pyramid's REDUCE (:func:`pyramid_reduce`), which the stereo renderer and the
  stereo analysis share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["BLUR_MARGIN", "Intrinsics", "LUMINANCE_WEIGHTS", "PYRAMID_KERNEL", "blur_radius", "blur_to_offset",
           "focal_length_px", "luminance", "margin_distance_mm", "pyramid_reduce"]

#: Blur-to-offset margin of the IQM-VTC link: a frame is expected to show the link when its blur
#: radius is at least ``BLUR_MARGIN * max(Lc, Lr)`` px (the IQM compares pixels up to Lc, Lr apart;
#: with less blur it measures the texture at the offsets' scale, not the defocus).
#: Measured by ``benchmarks/validity_margin.py`` (reference renderer, 128 px, paper camera, R0 = 200 mm,
#: Lc = 5, Lr = 4, apertures 1.5-48 mm so that b = sigma / max(Lc, Lr) varies independently of R,
#: 2 texture patches). The blur's own exponent s = -dlog IQM/dlog sigma at fixed R, normalised by
#: its median over 2 <= b < 4, per bin of b (0.25-0.5 / 0.5-0.75 / 0.75-1 / 1-1.25 / 1.25-1.5 / >= 1.5):
#: noise_b100 0.50 / 0.74 / 0.87 / 0.94 / 0.98 / 0.99-1.01; oriented_b100 0.45 / 0.66 / 0.78 / 0.87 /
#: 0.91 / 0.99-1.01; grass 0.53 / 0.80 / 0.96 / 1.03 / 1.06 / 1.01-1.07. Within 20 % of the large-blur
#: value from b = 0.75 (noise_b100, grass) and b = 1.0 (oriented_b100): the margin is 1.0, the
#: largest of the three (within 13 % for all three from there, within 10 % from b = 1.5). The
#: "about 2" first guessed is not needed for the blur itself. The path ratio measured/theory of
#: the same frames agrees for noise_b100 (within 20 % from b = 0.75), but one realisation scatters by
#: +-20-30 % even at large blur (oriented_b100 0.70-1.17 over 0.75 <= b < 4), and grass's ratio
#: departs up to b = 2.5 because of its R-dependent magnification term (see the hypothesis ratio),
#: not of the offsets: its blur exponent is flat from b = 0.75.
BLUR_MARGIN = 1.0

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


def blur_to_offset(blur_radius_px, Lc, Lr):
    """``b = |sigma_px| / max(Lc, Lr)``: the blur radius in units of the largest IQM offset (Eq. 3).

    The IQM-VTC link is expected where ``b >= BLUR_MARGIN``. ``Lc``, ``Lr`` in px, >= 1.
    """
    L = max(Lc, Lr)
    if not L >= 1:
        raise ValueError(f"the IQM offsets must be >= 1 px, got Lc={Lc!r}, Lr={Lr!r}")
    return np.abs(np.asarray(blur_radius_px, dtype=float)) / float(L)


def margin_distance_mm(R0, k, threshold_px):
    r"""The distance beyond the focus where the blur radius (Eq. A4) reaches ``threshold_px``.

    .. math:: R_m = \left(\frac{1}{R_0} - \frac{\sigma_m}{k}\right)^{-1}

    ``R0`` in mm, ``k = a f_px`` in px mm. ``inf`` when the blur never reaches the threshold
    (``sigma_m >= k / R0``, the blur radius of a plane at infinity).
    """
    inv = 1.0 / float(R0) - float(threshold_px) / float(k)
    return 1.0 / inv if inv > 0 else math.inf


#: The 5-tap generating kernel of Burt & Adelson's Gaussian pyramid with ``a = 0.375``:
#: ``w = [1/4 - a/2, 1/4, a, 1/4, 1/4 - a/2] = [1, 4, 6, 4, 1] / 16``.
PYRAMID_KERNEL = (1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0)


def pyramid_reduce(img, levels: int) -> np.ndarray:
    r"""``levels`` steps of REDUCE (Burt & Adelson 1983, the Gaussian pyramid), reflect borders.

    One step convolves the last two axes (rows, columns) with the separable kernel
    :data:`PYRAMID_KERNEL` (``a = 0.375``) and keeps every second row and column, starting at 0:

    .. math:: g_{l}(i, j) = \sum_{m=-2}^{2} \sum_{n=-2}^{2} w(m) w(n) \, g_{l-1}(2i + m, 2j + n)

    Borders are reflected without repeating the edge sample (numpy's ``"reflect"``:
    ``g(-1) = g(1)``). Reduced pixel ``(i, j)`` of level ``l`` is centred on full-resolution pixel
    ``(2^l i, 2^l j)``: in continuous pixel coordinates (pixel centres at ``+0.5``)
    ``u_0 = 2^l u_l - (2^l - 1) / 2``, so a disparity (a difference of ``u``) scales by exactly
    ``2^-l``, and the principal point of level ``l`` sits ``(1 - 2^-l) / 2`` px right of and below
    the reduced frame's centre.

    Parameters
    ----------
    img : array_like
        ``(..., rows, cols)``: an image or a stack of them (leading axes are carried along).
    levels : int
        Number of REDUCE steps, >= 0 (0 returns a float copy).

    Returns
    -------
    ndarray
        ``(..., ceil(rows / 2^levels), cols ...)`` (exactly ``rows / 2^levels`` when it divides);
        float32 for float32 input, float64 otherwise.

    Raises
    ------
    ValueError
        For ``levels`` < 0 or not an integer, an input of fewer than 2 dimensions, or a side that
        falls below 3 px before a step (the kernel's reflection needs 3 samples).
    """
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 0:
        raise ValueError(f"levels must be an integer >= 0, got {levels!r}")
    a = np.asarray(img)
    if a.ndim < 2:
        raise ValueError(f"img must be at least 2-D (rows, cols), got shape {a.shape}")
    dtype = np.float32 if a.dtype == np.float32 else np.float64
    out = a.astype(dtype, copy=True)
    w = [dtype(v) for v in PYRAMID_KERNEL]
    for step in range(int(levels)):
        rows, cols = out.shape[-2:]
        if min(rows, cols) < 3:
            raise ValueError(f"img of {a.shape[-2]} x {a.shape[-1]} px cannot be reduced {levels} times: "
                             f"{rows} x {cols} px before step {step + 1} (REDUCE needs at least 3 px per side)")
        for axis in (-2, -1):
            n = out.shape[axis]
            pad = [(0, 0)] * out.ndim
            pad[axis] = (2, 2)
            p = np.pad(out, pad, mode="reflect")
            m = (n + 1) // 2  # outputs at input samples 0, 2, ..., 2 (m - 1)

            def tap(k, p=p, axis=axis, m=m):
                idx = [slice(None)] * p.ndim
                idx[axis] = slice(k, k + 2 * m - 1, 2)
                return p[tuple(idx)]

            out = w[0] * tap(0) + w[1] * tap(1) + w[2] * tap(2) + w[3] * tap(3) + w[4] * tap(4)
    return out
