r"""Disparity from a rectified stereo pair, and the statistics of disparity over realisations.

The stereo study of ``shared/seeds/001`` (Matthies and Grandjean's line of work) measures range
noise per pixel over many stereo pairs of one scene: the sample standard deviation of disparity
(its *mode* over the image, "below 0.05 pixels"), spatially correlated errors and systematic
errors. This module estimates disparity with three interchangeable matchers and reduces a stack
of disparity maps against the ground truth:

- :func:`match_sgbm`: OpenCV's semi-global block matcher (Hirschmuller 2008, with the
  Birchfield-Tomasi cost and a Sobel pre-filter), the standard, well-kept reference;
- :func:`match_bm`: OpenCV's block matcher (sum of absolute differences over a window on
  pre-filtered images, Konolige 1997);
- :func:`match_ssd`: the correlation matcher in the style of the seed: band-pass filter, sum of
  squared differences over a square window at integer disparities, integer minimum, sub-pixel
  parabola fit, left-right consistency check;
- :data:`MATCHERS`: name -> matcher, and :func:`match` the dispatcher;
- :func:`disparity_statistics`: per-pixel sample standard deviation, its mode and histogram, the
  systematic error, the spatial autocorrelation of the error field, the valid fraction.

Conventions (those of :mod:`vtcsuite.analysis.stereo_model`). Images are 2-D ``(rows, cols)`` luminance arrays of
a *rectified* pair, left image the reference. Disparity ``d = x_left - x_right > 0`` in pixels, a
scene point seen at column ``x`` of the left image is seen at column ``x - d`` of the right image,
on the same row. Every matcher returns a ``float64`` map of the left image's shape with ``NaN``
where it has no valid disparity (occluded, out of the search range, rejected by a check). Depth
from disparity is :func:`vtcsuite.analysis.stereo_model.triangulate_depth_mm`, not repeated here.

Arrays in, arrays or dicts out; nothing here reads a file or renders (the experiment layer does).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy import ndimage

__all__ = [
    "MATCHERS",
    "MIN_SAMPLES_FOR_MODE",
    "OPENCV_DISP_SCALE",
    "UINT8_LEVELS",
    "bandpass",
    "disparity_quantum_px",
    "disparity_statistics",
    "match",
    "match_bm",
    "match_sgbm",
    "match_ssd",
    "quantize_pair_uint8",
    "sample_std_steps_px",
]

#: OpenCV's fixed-point disparity scale: StereoBM / StereoSGBM return ``int16`` disparities times 16
#: (4 fractional bits), so their sub-pixel resolution is 1/16 px.
OPENCV_DISP_SCALE = 16
#: The fewest samples a pixel's sample std needs to enter the modal std (see :func:`disparity_statistics`).
MIN_SAMPLES_FOR_MODE = 3
#: Grey levels of the 8-bit input OpenCV's stereo matchers take (0..255).
UINT8_LEVELS = 256


# -- input checks ---------------------------------------------------------------------------------
def _check_pair(left, right):
    left = np.asarray(left)
    right = np.asarray(right)
    if left.ndim != 2:
        raise ValueError(f"left must be a 2-D (rows, cols) image, got {left.ndim}-D with shape {left.shape}")
    if right.shape != left.shape:
        raise ValueError(f"left and right must have the same shape, got left {left.shape} and right {right.shape}")
    if min(left.shape) < 2:
        raise ValueError(f"left and right must be at least 2 x 2 pixels, got shape {left.shape}")
    return left, right


def _check_range(max_disparity_px, min_disparity_px, cols):
    """Integer search range ``[d_min, d_max]``; ``max_disparity_px`` is rounded up."""
    try:
        d_max = float(max_disparity_px)
        d_min = float(min_disparity_px)
    except (TypeError, ValueError):
        raise ValueError(f"max_disparity_px and min_disparity_px must be numbers, got max_disparity_px="
                         f"{max_disparity_px!r}, min_disparity_px={min_disparity_px!r}") from None
    if not math.isfinite(d_max) or d_max <= 0:
        raise ValueError(f"max_disparity_px must be a positive number of pixels, got max_disparity_px={max_disparity_px!r}")
    if not math.isfinite(d_min) or d_min != int(d_min):
        raise ValueError(f"min_disparity_px must be an integer number of pixels, got min_disparity_px={min_disparity_px!r}")
    d_max_i = math.ceil(d_max)
    d_min_i = int(d_min)
    if d_max_i <= d_min_i:
        raise ValueError(f"max_disparity_px must exceed min_disparity_px, got max_disparity_px={max_disparity_px!r}, "
                         f"min_disparity_px={min_disparity_px!r}")
    if d_max_i >= cols:
        raise ValueError(f"max_disparity_px must be smaller than the image width ({cols} px), "
                         f"got max_disparity_px={max_disparity_px!r}")
    return d_min_i, d_max_i


def _check_odd(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum or value % 2 == 0:
        raise ValueError(f"{name} must be an odd integer >= {minimum}, got {name}={value!r}")
    return int(value)


# -- OpenCV matchers ------------------------------------------------------------------------------
def quantize_pair_uint8(left, right, *, intensity_range=None):
    r"""Both images of a pair mapped by one affine map to 8 bits, as OpenCV's matchers need.

    .. math:: q = \mathrm{clip}\left(\mathrm{round}\left(255\,\frac{I - I_{lo}}{I_{hi} - I_{lo}}\right),
              0, 255\right)

    Parameters
    ----------
    left, right : (rows, cols) array
        Float images (luminance in [0, 1] in this suite) or ``uint8`` images (returned unchanged).
    intensity_range : (float, float) or None
        ``(I_lo, I_hi)`` in image units, mapped to 0 and 255. ``None`` (default): the joint minimum
        and maximum of the two images, so a dim rendering uses all 256 levels; the same map is
        applied to both images (brightness constancy between them is kept). Pass ``(0.0, 1.0)`` to
        model an 8-bit camera with a fixed gain.

    Returns
    -------
    (left_u8, right_u8) : two ``uint8`` arrays.

    Notes
    -----
    Rounding to ``Q = (I_hi - I_lo) / 255`` adds a quantisation error, uniform on ``[-Q/2, Q/2]``
    for a texture that spans many levels, of standard deviation ``Q / sqrt(12)`` (0.0011 for the
    range ``(0, 1)``), independent between the images: it acts as sensor noise of that size added
    to the pair and sets a floor on the disparity noise of the OpenCV matchers.
    """
    left, right = _check_pair(left, right)
    if left.dtype == np.uint8 and right.dtype == np.uint8 and intensity_range is None:
        return left, right
    lf = left.astype(np.float64)
    rf = right.astype(np.float64)
    if not (np.all(np.isfinite(lf)) and np.all(np.isfinite(rf))):
        raise ValueError("left and right must be finite to quantise them to 8 bits (found NaN or inf)")
    if intensity_range is None:
        lo = min(lf.min(), rf.min())
        hi = max(lf.max(), rf.max())
    else:
        lo, hi = (float(v) for v in intensity_range)
    if not hi > lo:
        if intensity_range is not None:
            raise ValueError(f"intensity_range must be (lo, hi) with hi > lo, got intensity_range={intensity_range!r}")
        hi = lo + 1.0  # a constant pair: every pixel maps to 0
    scale = (UINT8_LEVELS - 1) / (hi - lo)
    q = [np.clip(np.rint((a - lo) * scale), 0, UINT8_LEVELS - 1).astype(np.uint8) for a in (lf, rf)]
    return q[0], q[1]


def _opencv_disparity(matcher, left_u8, right_u8, d_min, d_max, num_disparities):
    """Run an OpenCV matcher with the left border padded, decode its fixed-point output.

    OpenCV leaves the ``min_disparity + num_disparities`` leftmost columns invalid (there the
    right pixel of the largest disparity lies outside the image). Both images are padded on the
    left by that many constant (zero, textureless) columns, which are cut off again, so every
    column gets a disparity; columns whose true match lies outside the right image get whatever
    the search finds (the left-right check usually rejects them).
    """
    pad = max(d_min + num_disparities, 0)
    if pad:
        left_u8 = cv2.copyMakeBorder(left_u8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
        right_u8 = cv2.copyMakeBorder(right_u8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    raw = matcher.compute(np.ascontiguousarray(left_u8), np.ascontiguousarray(right_u8))[:, pad:]
    d = raw.astype(np.float64) / OPENCV_DISP_SCALE
    # invalid code (min_disparity - 1) * 16; also drop disparities outside the requested range
    # (numDisparities is rounded up to a multiple of 16, so OpenCV searches further than asked)
    d[(raw < d_min * OPENCV_DISP_SCALE) | (d > d_max)] = np.nan
    return d


def _num_disparities(d_min, d_max):
    """``numDisparities``: OpenCV searches ``d_min .. d_min + numDisparities - 1`` and needs a multiple of 16."""
    return int(math.ceil((d_max - d_min + 1) / 16) * 16)


def match_sgbm(left, right, *, max_disparity_px, block_px=5, min_disparity_px=0, P1=None, P2=None,
               disp12_max_diff_px=1, uniqueness_ratio=10, pre_filter_cap=63, speckle_window_px=0,
               speckle_range_px=1, mode="sgbm", intensity_range=None, **opencv_params):
    r"""Disparity by OpenCV's semi-global block matching (``cv2.StereoSGBM``).

    Energy (Hirschmuller 2008, Eq. 11), minimised along 5 (``mode="sgbm"``) or 8 (``"hh"``)
    directions through every pixel:

    .. math:: E(D) = \sum_p C(p, D_p) + \sum_{q \in N_p} P_1 [|D_p - D_q| = 1] + P_2 [|D_p - D_q| > 1]

    with ``C`` the Birchfield-Tomasi dissimilarity summed over a ``block_px`` square on the image
    and its x-Sobel derivative (clipped at ``pre_filter_cap``).

    Parameters
    ----------
    left, right : (rows, cols) array
        Rectified pair, left image the reference. Float images (luminance, [0, 1]) are mapped to
        8 bits by :func:`quantize_pair_uint8` (``intensity_range``); ``uint8`` images are used as
        they are. OpenCV's StereoSGBM takes 8-bit input only (16-bit and float are refused).
    max_disparity_px : float
        Largest disparity searched, px (rounded up to an integer).
    block_px : int
        Matched block size, odd, px (OpenCV ``blockSize``).
    min_disparity_px : int
        Smallest disparity searched, px (``minDisparity``).
    P1, P2 : int or None
        Smoothness penalties for disparity changes of 1 px and of more; ``None``: the values OpenCV's
        documentation suggests, ``8 block_px^2`` and ``32 block_px^2`` (one channel).
    disp12_max_diff_px : int
        Left-right consistency tolerance, px (``disp12MaxDiff``; negative disables the check).
    uniqueness_ratio : int
        Percent by which the best cost must beat the second best (``uniquenessRatio``; 0 disables).
    pre_filter_cap : int
        Clip of the x-derivative pre-filter (``preFilterCap``).
    speckle_window_px : int
        Largest connected region (px) of similar disparity treated as a speckle and invalidated
        (``speckleWindowSize``; 0, the default, disables the speckle filter, so it does not edit
        the per-pixel noise statistics).
    speckle_range_px : int
        Largest disparity step within a connected region, px (``speckleRange``, passed as
        ``16 * speckle_range_px`` since OpenCV compares its fixed-point values).
    mode : {"sgbm", "hh", "sgbm_3way", "hh4"}
        OpenCV's ``mode``.
    intensity_range : (float, float) or None
        Passed to :func:`quantize_pair_uint8`.
    **opencv_params
        Further ``cv2.StereoSGBM.create`` keyword arguments (camelCase), overriding the above.

    Returns
    -------
    (rows, cols) float64 array
        Disparity, px; ``NaN`` where OpenCV marks it invalid (its code ``(minDisparity - 1) * 16``)
        or outside ``[min_disparity_px, max_disparity_px]``.

    Notes
    -----
    OpenCV returns ``int16`` disparities times 16: the sub-pixel step (a parabola through the
    aggregated costs at ``d - 1, d, d + 1``) is rounded to 1/16 px, a quantisation of standard
    deviation ``1/(16 sqrt 12) = 0.018`` px. A per-pixel standard deviation over realisations well
    below that is not resolved: a pixel whose estimate stays on one code has sample std 0, one that
    flips between two codes has ~0.03 px. ``numDisparities`` is ``max - min + 1`` rounded up to a
    multiple of 16; disparities found beyond ``max_disparity_px`` are set to ``NaN``. The left
    border, which OpenCV leaves invalid over ``min + numDisparities`` columns, is recovered by
    padding (see the source of ``_opencv_disparity``).
    """
    left, right = _check_pair(left, right)
    d_min, d_max = _check_range(max_disparity_px, min_disparity_px, left.shape[1])
    block_px = _check_odd("block_px", block_px, 1)
    modes = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
             "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh4": cv2.STEREO_SGBM_MODE_HH4}
    if mode not in modes:
        raise ValueError(f"mode must be one of {sorted(modes)}, got mode={mode!r}")
    nd = _num_disparities(d_min, d_max)
    params = {"minDisparity": d_min, "numDisparities": nd, "blockSize": block_px,
              "P1": int(8 * block_px**2 if P1 is None else P1), "P2": int(32 * block_px**2 if P2 is None else P2),
              "disp12MaxDiff": int(disp12_max_diff_px), "preFilterCap": int(pre_filter_cap),
              "uniquenessRatio": int(uniqueness_ratio), "speckleWindowSize": int(speckle_window_px),
              "speckleRange": int(OPENCV_DISP_SCALE * speckle_range_px), "mode": modes[mode]}
    if not params["P2"] > params["P1"] >= 0:
        raise ValueError(f"the penalties must satisfy P2 > P1 >= 0, got P1={params['P1']}, P2={params['P2']}")
    params.update(opencv_params)
    lq, rq = quantize_pair_uint8(left, right, intensity_range=intensity_range)
    return _opencv_disparity(cv2.StereoSGBM.create(**params), lq, rq, d_min, d_max, params["numDisparities"])


def match_bm(left, right, *, max_disparity_px, block_px=9, min_disparity_px=0, disp12_max_diff_px=1,
             uniqueness_ratio=15, texture_threshold=10, pre_filter="xsobel", pre_filter_size_px=9,
             pre_filter_cap=31, speckle_window_px=0, speckle_range_px=1, intensity_range=None):
    r"""Disparity by OpenCV's block matcher (``cv2.StereoBM``).

    .. math:: \hat d(x, y) = \arg\min_d \sum_{(u, v) \in W} |\tilde L(x + u, y + v) - \tilde R(x + u - d, y + v)|

    on pre-filtered images ``~L, ~R`` (x-Sobel, or normalised response), with OpenCV's sub-pixel step
    (a symmetric "equiangular" fit through the sums at ``d - 1, d, d + 1``), a texture threshold, a
    uniqueness ratio and a left-right check.

    Parameters
    ----------
    left, right : (rows, cols) array
        Rectified pair (see :func:`match_sgbm`: 8-bit input only, floats are quantised).
    max_disparity_px : float
        Largest disparity searched, px.
    block_px : int
        Window size, odd, >= 5 (OpenCV's limit), px.
    min_disparity_px : int
        Smallest disparity searched, px.
    disp12_max_diff_px : int
        Left-right consistency tolerance, px (negative disables it).
    uniqueness_ratio : int
        Percent margin of the best SAD over the second best.
    texture_threshold : int
        Minimum summed pre-filtered response in the window; below it the pixel is invalid.
    pre_filter : {"xsobel", "normalized"}
        OpenCV's ``preFilterType``.
    pre_filter_size_px : int
        Size of the normalised-response pre-filter, odd, 5..255.
    pre_filter_cap : int
        Clip of the pre-filtered values, 1..63.
    speckle_window_px, speckle_range_px : int
        Speckle filter (see :func:`match_sgbm`; off by default).
    intensity_range : (float, float) or None
        Passed to :func:`quantize_pair_uint8`.

    Returns
    -------
    (rows, cols) float64 array
        Disparity, px, 1/16 px resolution, ``NaN`` where invalid (see :func:`match_sgbm`).

    Notes
    -----
    OpenCV's fit ``16 d0 + 16 (n - p) / (p + n - 2 c + |p - n|)`` (``c, p, n``: sums at ``d0``,
    ``d0 + 1``, ``d0 - 1``) is exact for a V-shaped cost and biased by at most
    ``max_f [2f/(1+2f) - f] = 0.086`` px on a parabolic one. Its rounding to 1/16 px, ``(x + 15) >> 4``
    on a 1/256 px value, rounds up: a constant offset of ``(15/16 - 1/2) / 16 = +0.027`` px (measured
    +0.02 to +0.03 px on analytic textures).
    """
    left, right = _check_pair(left, right)
    d_min, d_max = _check_range(max_disparity_px, min_disparity_px, left.shape[1])
    block_px = _check_odd("block_px", block_px, 5)
    types = {"xsobel": cv2.STEREO_BM_PREFILTER_XSOBEL, "normalized": cv2.STEREO_BM_PREFILTER_NORMALIZED_RESPONSE}
    if pre_filter not in types:
        raise ValueError(f"pre_filter must be one of {sorted(types)}, got pre_filter={pre_filter!r}")
    pre_filter_size_px = _check_odd("pre_filter_size_px", pre_filter_size_px, 5)
    nd = _num_disparities(d_min, d_max)
    bm = cv2.StereoBM.create(numDisparities=nd, blockSize=block_px)
    bm.setMinDisparity(d_min)
    bm.setDisp12MaxDiff(int(disp12_max_diff_px))
    bm.setUniquenessRatio(int(uniqueness_ratio))
    bm.setTextureThreshold(int(texture_threshold))
    bm.setPreFilterType(types[pre_filter])
    bm.setPreFilterSize(pre_filter_size_px)
    bm.setPreFilterCap(int(pre_filter_cap))
    bm.setSpeckleWindowSize(int(speckle_window_px))
    bm.setSpeckleRange(int(OPENCV_DISP_SCALE * speckle_range_px))
    lq, rq = quantize_pair_uint8(left, right, intensity_range=intensity_range)
    return _opencv_disparity(bm, lq, rq, d_min, d_max, nd)


# -- the seed-style SSD matcher -------------------------------------------------------------------
def bandpass(image, sigma_px):
    r"""The band-pass pre-filter of :func:`match_ssd`.

    - ``(sigma_1, sigma_2)`` with ``sigma_1 < sigma_2``: difference of Gaussians
      ``G_{sigma_1} * I - G_{sigma_2} * I``, transfer function
      ``exp(-sigma_1^2 w^2 / 2) - exp(-sigma_2^2 w^2 / 2)`` (``w`` in rad/px);
    - a single ``sigma``: the negated Laplacian of Gaussian ``-nabla^2 (G_sigma * I)``,
      transfer ``w^2 exp(-sigma^2 w^2 / 2)``;
    - ``None``: no filter (the image as float64).

    Gaussians are ``scipy.ndimage`` sampled kernels truncated at 4 sigma, reflected borders.
    Sigmas in px of the image the filter is applied to.
    """
    image = np.asarray(image, dtype=np.float64)
    if sigma_px is None:
        return image
    sig = np.atleast_1d(np.asarray(sigma_px, dtype=np.float64))
    if sig.ndim != 1 or sig.size not in (1, 2) or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError(f"bandpass_sigma_px must be None, a positive sigma (LoG) or (sigma_1, sigma_2) with "
                         f"0 < sigma_1 < sigma_2 (DoG), px, got bandpass_sigma_px={sigma_px!r}")
    if sig.size == 1:
        return -ndimage.gaussian_laplace(image, float(sig[0]), mode="reflect")
    if not sig[0] < sig[1]:
        raise ValueError(f"bandpass_sigma_px = (sigma_1, sigma_2) needs sigma_1 < sigma_2, got {sigma_px!r}")
    return (ndimage.gaussian_filter(image, float(sig[0]), mode="reflect")
            - ndimage.gaussian_filter(image, float(sig[1]), mode="reflect"))


def _box_sum_valid(a, w):
    """Sums of ``a`` over every ``w x w`` window lying wholly inside it: shape ``(rows - w + 1, cols - w + 1)``."""
    c = np.cumsum(a, axis=0)
    s = c[w - 1:].copy()
    s[1:] -= c[:-w]
    c = np.cumsum(s, axis=1)
    out = c[:, w - 1:].copy()
    out[:, 1:] -= c[:, :-w]
    return out


class _RunningMinimum:
    """Running arg-minimum over disparity of a cost map, with the costs at ``d - 1`` and ``d + 1``."""

    def __init__(self, shape):
        self.best = np.full(shape, np.inf)
        self.d = np.full(shape, -1, dtype=np.int64)
        self.c_minus = np.full(shape, np.inf)
        self.c_plus = np.full(shape, np.inf)
        self.prev = np.full(shape, np.inf)

    def update(self, cost, d):
        np.copyto(self.c_plus, cost, where=self.d == d - 1)
        better = cost < self.best
        np.copyto(self.best, cost, where=better)
        np.copyto(self.d, d, where=better)
        np.copyto(self.c_minus, self.prev, where=better)
        np.copyto(self.c_plus, np.inf, where=better)  # filled at d + 1
        self.prev, cost = cost, self.prev  # the caller refills the returned buffer
        return cost

    def subpixel(self):
        r"""Parabola through ``(d-1, C-), (d, C0), (d+1, C+)``: ``d + (C- - C+) / (2 (C- - 2 C0 + C+))``."""
        ok = np.isfinite(self.c_minus) & np.isfinite(self.c_plus) & np.isfinite(self.best)
        c_m, c_0, c_p = self.c_minus[ok], self.best[ok], self.c_plus[ok]
        denom = c_m - 2.0 * c_0 + c_p
        flat = ~(denom > 0)
        delta = (c_m - c_p) / (2.0 * np.where(flat, 1.0, denom))
        out = np.full(self.best.shape, np.nan)
        out[ok] = np.where(flat, np.nan, self.d[ok] + delta)
        return out


def match_ssd(left, right, *, max_disparity_px, window_px=7, bandpass_sigma_px=(1.0, 4.0), lr_check_px=1.0,
              min_disparity_px=0, return_right=False):
    r"""Disparity by the seed-style correlation matcher: band-pass, SSD, parabola, left-right check.

    For every integer disparity ``d`` of ``[min_disparity_px, ceil(max_disparity_px)]``:

    .. math:: C(x, y; d) = \sum_{|u|, |v| \le h} \left[\tilde L(x + u, y + v) - \tilde R(x + u - d, y + v)\right]^2,
              \qquad h = (\mathrm{window\_px} - 1)/2

    on the band-pass filtered images ``~L, ~R`` (:func:`bandpass`); ``C`` is defined only where the
    whole window lies inside both images. The integer minimum ``d0 = argmin_d C`` is refined by the
    parabola through ``d0 - 1, d0, d0 + 1``:

    .. math:: \hat d = d_0 + \frac{C(d_0 - 1) - C(d_0 + 1)}{2\,[C(d_0 - 1) - 2 C(d_0) + C(d_0 + 1)]}

    The same costs give the right-referenced map ``d_R(x_r) = argmin_d C(x_r + d, y; d)`` (refined
    alike) and the left-right check keeps ``|d_L(x) - d_R(x - round(d_L(x)))| <= lr_check_px``.

    Parameters
    ----------
    left, right : (rows, cols) float array
        Rectified pair, left image the reference, any units (luminance in this suite).
    max_disparity_px : float
        Largest disparity searched, px (rounded up to an integer; must be < cols).
    window_px : int
        Side of the square SSD window, odd, px.
    bandpass_sigma_px : (float, float), float or None
        Band-pass pre-filter (:func:`bandpass`): DoG ``(sigma_1, sigma_2)``, LoG ``sigma`` or none, px.
    lr_check_px : float or None
        Left-right consistency tolerance, px; ``None`` disables the check.
    min_disparity_px : int
        Smallest disparity searched, px.
    return_right : bool
        Also return the right-referenced disparity map (indexed by the right image's columns).

    Returns
    -------
    (rows, cols) float64 array, or (left_map, right_map) with ``return_right``
        Disparity, px; ``NaN`` where the window leaves an image, where the minimum lies on the end
        of the search range (no neighbour on one side: not a true minimum), where the costs are flat
        (``C(d0 - 1) = C(d0) = C(d0 + 1)``) or where the left-right check fails.

    Notes
    -----
    *Sub-pixel bias ("pixel locking", Shimizu and Okutomi 2001).* For a texture whose windowed SSD
    behaves as ``C(d) ~ sum_w P(w) [1 - cos(w (d - d*))]`` (``P`` the filtered power spectrum, ``w``
    the horizontal angular frequency), a single frequency gives the estimate
    ``d0 + tan(w f) / (2 tan(w / 2))`` for a true fraction ``f = d* - d0``: unbiased at ``f = 0`` and
    ``f = 1/2`` and, for small ``w``, biased by ``f w^2 (f^2/3 - 1/12)``, at most ``0.016 w^2`` px
    (at ``|f| = 0.29``), pulling estimates towards integers. Band-limiting (the DoG) keeps ``w``
    small and the bias to a few hundredths of a pixel.

    *Noise.* To first order, for white image noise of standard deviation ``sigma_n`` in both images
    and no pre-filter, ``var(d) = 2 sigma_n^2 / sum_W I_x^2`` (the Lucas-Kanade / Cramer-Rao form);
    with the pre-filter, ``I_x`` and ``sigma_n`` are those of the filtered images and the noise is
    correlated over the filter's support.

    Cost: one pass over the image per disparity (a separable box sum of the squared difference by
    cumulative sums), memory ``O(rows cols)``: no cost volume is stored.
    """
    left, right = _check_pair(left, right)
    rows, cols = left.shape
    d_min, d_max = _check_range(max_disparity_px, min_disparity_px, cols)
    w = _check_odd("window_px", window_px, 1)
    h = w // 2
    if w > rows or w > cols:
        raise ValueError(f"window_px must fit in the image {left.shape}, got window_px={window_px!r}")
    if lr_check_px is not None and not (math.isfinite(float(lr_check_px)) and float(lr_check_px) >= 0):
        raise ValueError(f"lr_check_px must be None or a non-negative number of pixels, got lr_check_px={lr_check_px!r}")
    fl = bandpass(left, bandpass_sigma_px)
    fr = bandpass(right, bandpass_sigma_px)
    run_l = _RunningMinimum((rows, cols))
    run_r = _RunningMinimum((rows, cols))
    cost_l = np.empty((rows, cols))
    cost_r = np.empty((rows, cols))
    for d in range(d_min, d_max + 1):
        cost_l.fill(np.inf)
        cost_r.fill(np.inf)
        # columns j of the overlap: left x = j + d, right x = j (negative d: left x = j, right x = j - d)
        lo, hi = max(d, 0), cols + min(d, 0)
        n = hi - lo
        if n >= w:
            diff = fl[:, lo:hi] - fr[:, lo - d:hi - d]
            s = _box_sum_valid(diff * diff, w)  # centred at overlap column j in [h, n - h)
            cost_l[h:rows - h, lo + h:hi - h] = s
            cost_r[h:rows - h, lo - d + h:hi - d - h] = s
        cost_l = run_l.update(cost_l, d)
        cost_r = run_r.update(cost_r, d)
    d_left = run_l.subpixel()
    d_right = run_r.subpixel()
    if lr_check_px is not None:
        yy, xx = np.nonzero(np.isfinite(d_left))
        xr = np.rint(xx - d_left[yy, xx]).astype(np.int64)
        inside = (xr >= 0) & (xr < cols)
        agree = np.zeros(yy.shape, dtype=bool)
        agree[inside] = np.abs(d_left[yy[inside], xx[inside]] - d_right[yy[inside], xr[inside]]) <= float(lr_check_px)
        d_left[yy[~agree], xx[~agree]] = np.nan
    return (d_left, d_right) if return_right else d_left


#: Matcher name -> function ``(left, right, *, max_disparity_px, ...) -> disparity (NaN invalid)``.
MATCHERS = {"sgbm": match_sgbm, "bm": match_bm, "ssd": match_ssd}


def match(method, left, right, *, max_disparity_px, **kwargs):
    """Dispatch to :data:`MATCHERS` ``[method]``; ``kwargs`` go to the matcher."""
    if method not in MATCHERS:
        raise ValueError(f"matcher must be one of {sorted(MATCHERS)}, got matcher={method!r}")
    return MATCHERS[method](left, right, max_disparity_px=max_disparity_px, **kwargs)


# -- statistics over realisations -----------------------------------------------------------------
def _log_kde_mode(values, grid_points=2048):
    r"""Mode of the density of positive ``values`` from a Gaussian KDE on ``ln(values)``.

    Silverman's bandwidth on ``t = ln(s)``, ``h = 0.9 min(sd, IQR / 1.349, SHORTH / 1.349) N^{-1/5}``
    (``SHORTH``: the length of the shortest interval holding half the sample, Rousseeuw and Leroy
    1988, which follows the dominant population of a mixture, so a tail of mismatched pixels does
    not oversmooth the peak; all three equal the sd for a Gaussian sample); the density of
    ``s`` is ``p_s(s) = p_t(ln s) / s`` (the Jacobian), and its maximum over a grid is returned. The
    KDE is evaluated by linear binning on ``grid_points`` bins and a Gaussian convolution (exact up
    to the binning, which is far finer than ``h``).
    """
    t = np.sort(np.log(values))
    n = t.size
    sd = t.std(ddof=1) if n > 1 else 0.0
    q75, q25 = np.percentile(t, [75, 25])
    half = n // 2 + 1
    shorth = float(np.min(t[half - 1:] - t[:n - half + 1]))  # length of the shortest half of the sample
    spread = min(v for v in (sd, (q75 - q25) / 1.349, shorth / 1.349) if v > 0) if sd > 0 else 0.0
    if not spread > 0:
        return float(values[0])
    bw = 0.9 * spread * n ** -0.2
    lo, hi = t.min() - 4 * bw, t.max() + 4 * bw
    step = (hi - lo) / (grid_points - 1)
    grid = lo + step * np.arange(grid_points)
    pos = (t - lo) / step
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, grid_points - 2)
    frac = pos - i0
    counts = np.bincount(i0, weights=1.0 - frac, minlength=grid_points) + np.bincount(
        i0 + 1, weights=frac, minlength=grid_points)
    p_t = ndimage.gaussian_filter1d(counts, bw / step, mode="constant", truncate=5.0)
    p_s = p_t / np.exp(grid)
    return float(np.exp(grid[int(np.argmax(p_s))]))


def _histogram(values, hist_range_px, max_bins):
    """Freedman-Diaconis histogram of ``values`` over ``hist_range_px`` (default ``[0, 99th percentile]``)."""
    if hist_range_px is None:
        hist_range_px = (0.0, float(np.percentile(values, 99)))
    lo, hi = (float(v) for v in hist_range_px)
    if not hi > lo:
        hi = lo + max(abs(lo), 1e-12)
    inside = values[(values >= lo) & (values <= hi)]
    if inside.size > 1:
        q75, q25 = np.percentile(inside, [75, 25])
        width = 2.0 * (q75 - q25) * inside.size ** (-1.0 / 3.0)
    else:
        width = 0.0
    n_bins = int(np.clip(math.ceil((hi - lo) / width) if width > 0 else 10, 10, max_bins))
    counts, edges = np.histogram(inside, bins=n_bins, range=(lo, hi))
    return edges, counts, int(values.size - inside.size)


def _autocorrelation(e, ok, max_lag, axis):
    """Pooled correlation coefficient of ``e`` with itself shifted by ``0..max_lag`` along ``axis`` (2 = x, 1 = y)."""
    e0 = np.where(ok, e, 0.0)
    m = ok.astype(np.float64)
    out = np.full(max_lag + 1, np.nan)
    n_pairs = np.zeros(max_lag + 1, dtype=np.int64)
    size = e.shape[axis]
    for lag in range(max_lag + 1):
        if lag >= size:
            break
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis] = slice(0, size - lag)
        b[axis] = slice(lag, size)
        ea, eb = e0[tuple(a)], e0[tuple(b)]
        both = m[tuple(a)] * m[tuple(b)]
        n = both.sum()
        n_pairs[lag] = int(n)
        if n < 2:
            continue
        num = np.sum(ea * eb * both)
        den = math.sqrt(np.sum(ea * ea * both) * np.sum(eb * eb * both))
        out[lag] = num / den if den > 0 else np.nan
    return out, n_pairs


def disparity_statistics(disparities, truth, valid=None, *, min_samples=None, max_lag_px=None,
                         hist_range_px=None, max_bins=256):
    r"""Per-pixel statistics of disparity over realisations, against the ground truth.

    For each pixel ``p`` with ``n_p`` finite estimates ``d_{r,p}`` over realisations ``r``:

    .. math::
        s_p = \sqrt{\frac{1}{n_p - 1} \sum_r (d_{r,p} - \bar d_p)^2}, \qquad
        b_p = \bar d_p - d^{\mathrm{true}}_p, \qquad
        \rho(\Delta) = \frac{\sum e_{r,p} e_{r,p+\Delta}}{\sqrt{\sum e_{r,p}^2 \sum e_{r,p+\Delta}^2}},
        \quad e_{r,p} = d_{r,p} - \bar d_p

    (``s``: sample standard deviation, ddof = 1; ``b``: systematic error; ``rho``: spatial
    autocorrelation of the random part of the error, pooled over realisations and over the pixel
    pairs at lag ``Delta`` (px, along x and along y) where both estimates are finite).

    Parameters
    ----------
    disparities : (n_realisations, rows, cols) array
        Disparity maps, px, ``NaN`` = invalid.
    truth : (rows, cols) array
        True disparity, px (``NaN`` where there is none: such pixels are excluded).
    valid : (rows, cols) bool array or None
        Pixels to analyse (e.g. not occluded, away from the borders); default all with finite truth.
    min_samples : int or None
        Fewest finite estimates a pixel needs to get ``s`` and ``b`` (>= :data:`MIN_SAMPLES_FOR_MODE` = 3:
        the sample std of 2 draws, ``|x_1 - x_2| / sqrt 2``, is half-normal with its density's peak at 0,
        so pixels with 2 samples would pull the mode to 0 whatever sigma); default
        ``max(3, ceil(n_realisations / 2))``. ``disparities`` needs at least 3 realisations.
    max_lag_px : int or None
        Largest lag of the autocorrelation, px; default ``min(10, cols // 4, rows // 4)``.
    hist_range_px : (float, float) or None
        Range of the std histogram, px; default ``[0, 99th percentile of s]`` (the rest is counted
        in ``std_histogram_overflow``).
    max_bins : int
        Cap on the number of Freedman-Diaconis bins.

    Returns
    -------
    dict with
        ``std_px`` (rows, cols) map of ``s`` (NaN where not analysed or too few samples);
        ``n_valid`` (rows, cols) count of finite estimates; ``std_mode_px``: the mode of ``s`` over
        the analysed pixels (Gaussian KDE of ``ln s``, density transformed back to ``s``: see Notes);
        ``std_median_px``; ``std_histogram_edges_px``, ``std_histogram_counts``,
        ``std_histogram_overflow``; ``mean_error_px`` (rows, cols) map of ``b``; ``systematic`` dict:
        ``mean_px``, ``median_px``, ``rms_px``, ``mean_abs_px`` of ``b`` over the analysed pixels,
        ``rms_debiased_px`` = ``sqrt(mean(b^2) - mean(s^2 / n_p))`` (the RMS of the systematic error
        with the noise of each pixel's mean, ``s^2 / n_p``, removed) and ``rms_total_px`` of all
        errors ``d - d_true``; ``lags_px``, ``autocorr_x``, ``autocorr_y``
        (correlation coefficients, 1 at lag 0), ``autocorr_pairs_x``, ``autocorr_pairs_y``;
        ``valid_fraction`` (finite estimates over realisations x analysed pixels),
        ``valid_fraction_map``; ``n_pixels`` (pixels with ``s``), ``n_realisations``.

    Notes
    -----
    *The mode estimator.* The seed quotes the "modal value of the sample standard deviation". A
    histogram peak depends on the bin width; here the density of ``s`` is a Gaussian kernel density
    estimate on ``t = ln s`` (Silverman's bandwidth; the log makes the bandwidth scale-free and
    robust to the long tail of mismatches), transformed back to ``s`` with the Jacobian,
    ``p_s(s) = p_t(ln s) / s``, and its maximum is the mode. For pixels sharing one true standard
    deviation ``sigma`` and Gaussian errors, ``s`` follows ``sigma chi_k / sqrt(k)`` with ``k = n - 1``
    and its mode is ``sigma sqrt((n - 2)/(n - 1))``, below ``sigma``: report that relation when
    comparing a mode with a model's ``sigma_d``.

    *Removing each pixel's mean* before the autocorrelation removes the systematic error (which is
    spatially correlated by itself) and leaves the correlation coefficient of independent
    realisations unchanged (the variance and the covariance both shrink by ``(n - 1) / n``).
    """
    D = np.asarray(disparities, dtype=np.float64)
    if D.ndim != 3:
        raise ValueError(f"disparities must be (n_realisations, rows, cols), got {D.ndim}-D with shape {D.shape}")
    n_real, rows, cols = D.shape
    if n_real < MIN_SAMPLES_FOR_MODE:
        raise ValueError(f"disparities needs at least {MIN_SAMPLES_FOR_MODE} realisations, got n_realisations={n_real}: "
                         "the sample std of 2 draws is half-normal, its mode 0 whatever the noise, so the modal "
                         "sample std needs 3")
    truth = np.asarray(truth, dtype=np.float64)
    if truth.shape != (rows, cols):
        raise ValueError(f"truth must have the shape of one disparity map {(rows, cols)}, got truth {truth.shape}")
    mask = np.isfinite(truth)
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != (rows, cols):
            raise ValueError(f"valid must have the shape {(rows, cols)}, got valid {valid.shape}")
        mask &= valid.astype(bool)
    lo = MIN_SAMPLES_FOR_MODE
    if min_samples is None:
        min_samples = max(lo, math.ceil(n_real / 2))
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) or not lo <= min_samples <= n_real:
        raise ValueError(f"min_samples must be an integer in [{lo}, n_realisations = {n_real}], got "
                         f"min_samples={min_samples!r} (a pixel's sample std enters the mode: with 2 samples it is "
                         "half-normal, mode 0)")
    if max_lag_px is None:
        max_lag_px = max(1, min(10, cols // 4, rows // 4))
    if isinstance(max_lag_px, bool) or not isinstance(max_lag_px, (int, np.integer)) or max_lag_px < 0:
        raise ValueError(f"max_lag_px must be a non-negative integer, got max_lag_px={max_lag_px!r}")

    finite = np.isfinite(D) & mask[None]
    n_valid = finite.sum(axis=0)
    enough = mask & (n_valid >= min_samples)
    Dm = np.where(finite, D, 0.0)
    mean = np.full((rows, cols), np.nan)
    mean[enough] = Dm.sum(axis=0)[enough] / n_valid[enough]
    resid = np.where(finite & enough[None], D - np.where(enough, mean, 0.0)[None], 0.0)
    std = np.full((rows, cols), np.nan)
    std[enough] = np.sqrt((resid * resid).sum(axis=0)[enough] / (n_valid[enough] - 1))
    bias = mean - truth

    s = std[enough]
    positive = s[s > 0]
    mode = _log_kde_mode(positive) if positive.size >= 2 else (float(positive[0]) if positive.size else math.nan)
    if s.size:
        edges, counts, overflow = _histogram(s, hist_range_px, max_bins)
    else:
        edges, counts, overflow = np.array([]), np.array([], dtype=np.int64), 0

    b = bias[enough]
    err = (D - truth[None])[finite]
    systematic = {
        "mean_px": float(b.mean()) if b.size else math.nan,
        "median_px": float(np.median(b)) if b.size else math.nan,
        "rms_px": float(np.sqrt(np.mean(b * b))) if b.size else math.nan,
        "mean_abs_px": float(np.mean(np.abs(b))) if b.size else math.nan,
        "rms_debiased_px": (math.sqrt(max(float(np.mean(b * b) - np.mean(std[enough] ** 2 / n_valid[enough])), 0.0))
                            if b.size else math.nan),
        "rms_total_px": float(np.sqrt(np.mean(err * err))) if err.size else math.nan,
    }
    ok = finite & enough[None]
    ac_x, pairs_x = _autocorrelation(resid, ok, max_lag_px, axis=2)
    ac_y, pairs_y = _autocorrelation(resid, ok, max_lag_px, axis=1)
    n_mask = int(mask.sum())
    vf_map = np.where(mask, n_valid / n_real, np.nan)
    return {
        "std_px": std,
        "n_valid": n_valid,
        "std_mode_px": mode,
        "std_median_px": float(np.median(s)) if s.size else math.nan,
        "std_histogram_edges_px": edges,
        "std_histogram_counts": counts,
        "std_histogram_overflow": overflow,
        "mean_error_px": bias,
        "systematic": systematic,
        "lags_px": np.arange(max_lag_px + 1),
        "autocorr_x": ac_x,
        "autocorr_y": ac_y,
        "autocorr_pairs_x": pairs_x,
        "autocorr_pairs_y": pairs_y,
        "valid_fraction": float(n_valid[mask].sum() / (n_real * n_mask)) if n_mask else math.nan,
        "valid_fraction_map": vf_map,
        "n_pixels": int(enough.sum()),
        "n_realisations": n_real,
    }


def disparity_quantum_px(disparities, *, tol: float = 1e-6) -> float | None:
    r"""The step ``q`` (px) every finite disparity is an integer multiple of, measured on the data; None if
    there is none (a continuous, sub-pixel estimate such as :func:`match_ssd`'s parabola fit).

    ``q`` is the smallest positive difference between the distinct finite values, accepted when every value
    ``d`` has ``|d / q - round(d / q)| <= tol`` (OpenCV's ``raw / 16`` is exact in floating point; on
    continuous estimates the smallest difference is tiny and the ratios are not integers). :func:`match_sgbm` and :func:`match_bm` give ``1 / OPENCV_DISP_SCALE = 1/16`` px.

    Why it matters: a quantised estimate's per-pixel sample std over ``n`` realisations takes only the
    values :math:`q \sqrt{j / (n (n - 1))}` for integers ``j`` (``n \sum k^2 - (\sum k)^2`` of the
    codes ``k``): one realisation one code off gives :math:`q / \sqrt n`, a pixel flipping between two
    adjacent codes half the time :math:`q \sqrt{n / (4 (n - 1))}`. Where noise is below about a quantum
    the sample std measures the code flips, not the continuous error, and its mode does not resolve
    differences smaller than a few of these steps.
    """
    d = np.asarray(disparities, dtype=np.float64)
    v = np.unique(d[np.isfinite(d)])
    if v.size < 2:
        return None
    steps = np.diff(v)
    q = float(steps.min())
    if not q > 0:
        return None
    k = v / q
    if float(np.max(np.abs(k - np.rint(k)))) > tol:
        return None
    return q


def sample_std_steps_px(quantum_px: float, n: int) -> dict:
    r"""The smallest non-zero sample stds (ddof = 1) of ``n`` values on a lattice of step ``q``:
    ``one_flip_px`` :math:`q/\sqrt n` (one value one step off) and ``two_codes_px``
    :math:`q \sqrt{m (n - m) / (n (n - 1))}`, :math:`m = \lfloor n/2 \rfloor` (the values split as evenly as
    they can between two adjacent codes; :math:`q \sqrt{n / (4 (n - 1))}` for even ``n``), see
    :func:`disparity_quantum_px`."""
    q, n = float(quantum_px), int(n)
    if n < 2:
        raise ValueError(f"n must be >= 2 for a sample std, got n={n!r}")
    m = n // 2
    two = q * math.sqrt((n * m - m * m) / (n * (n - 1)))  # m values at one code, n - m at the next
    return {"one_flip_px": q / math.sqrt(n), "two_codes_px": two}
