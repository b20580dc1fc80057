"""Stereo matchers and disparity statistics against routes independent of the matchers.

Pairs are made by sampling one continuous analytic texture (a sum of sinusoids, band-limited well
below Nyquist) at shifted coordinates: the right image is ``T(x + d, y)`` for a constant ``d`` or
``T(x_l(x_r, y), y)`` for a planar disparity field, so the true disparity, the image derivative and
the texture's spectrum are known exactly. Expected values come from theory: the pixel-locking bias of
the parabola fit predicted from the texture's spectrum, the V-shaped / parabolic cost bounds of the
sub-pixel fits, the first-order (Lucas-Kanade) disparity noise, the chi distribution of a sample
standard deviation, the autocorrelation of a field smoothed by a known kernel.
"""

import math
import warnings

import numpy as np
import pytest
from scipy import ndimage

from vtcsuite.analysis.stereo_matching import (
    MATCHERS,
    OPENCV_DISP_SCALE,
    bandpass,
    disparity_statistics,
    match,
    match_bm,
    match_sgbm,
    match_ssd,
    quantize_pair_uint8,
)

BAND_CYCLES_PER_PX = (0.04, 0.3)  # radial frequency band of the texture, well below Nyquist (0.5)
N_WAVES = 200
AMPLITUDE = 0.1  # texture standard deviation, image units (mean 0.5)


class Texture:
    """``T(x, y) = 0.5 + sum_j a cos(kx_j x + ky_j y + phi_j)`` with random directions and phases."""

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        k = 2 * np.pi * rng.uniform(*BAND_CYCLES_PER_PX, N_WAVES)
        theta = rng.uniform(0, np.pi, N_WAVES)
        self.k, self.kx, self.ky = k, k * np.cos(theta), k * np.sin(theta)
        self.phi = rng.uniform(0, 2 * np.pi, N_WAVES)
        self.a = AMPLITUDE * math.sqrt(2.0 / N_WAVES)

    def _arg(self, X, Y):
        return self.kx[:, None, None] * X[None] + self.ky[:, None, None] * Y[None] + self.phi[:, None, None]

    def __call__(self, X, Y):
        return 0.5 + self.a * np.cos(self._arg(X, Y)).sum(axis=0)

    def dx(self, X, Y):
        return (-self.a * self.kx[:, None, None] * np.sin(self._arg(X, Y))).sum(axis=0)


def grid(rows, cols):
    y, x = np.mgrid[0:rows, 0:cols].astype(float)
    return x, y


def constant_pair(rows, cols, d_px, seed=0):
    tex = Texture(seed)
    x, y = grid(rows, cols)
    return tex(x, y), tex(x + d_px, y), tex


def planar_pair(rows, cols, A, B, C, seed=0):
    """Disparity ``d = A + B x_l + C y`` at left pixel ``x_l``; the right pixel ``x_r = x_l - d`` sees
    ``T(x_l)``, so ``R(x_r, y) = T((x_r + A + C y) / (1 - B), y)``."""
    tex = Texture(seed)
    x, y = grid(rows, cols)
    return tex(x, y), tex((x + A + C * y) / (1 - B), y), A + B * x + C * y


def interior(d, d_true, margin_px):
    """Errors on the pixels whose window and match lie inside both images (left border: the disparity)."""
    m = margin_px
    left = math.ceil(np.nanmax(d_true)) + m + 1
    return (d - d_true)[m:-m, left:-m]


def parabola_bias_predicted(f, tex, sigma_px):
    """Pixel-locking bias of the SSD parabola fit, from the texture's spectrum (Notes of match_ssd).

    Over a window the expected SSD at integer offset ``k`` from the integer part of the disparity is
    ``C(k) = sum_j |H(k_j)|^2 (1 - cos(kx_j (k - f)))`` (cross terms between waves average out),
    ``H`` the DoG transfer function; the parabola through ``C(-1), C(0), C(1)`` gives the estimate.
    """
    H = np.exp(-sigma_px[0] ** 2 * tex.k ** 2 / 2) - np.exp(-sigma_px[1] ** 2 * tex.k ** 2 / 2)
    C = [np.sum(H ** 2 * (1 - np.cos(tex.kx * (k - f)))) for k in (-1, 0, 1)]
    return (C[0] - C[2]) / (2 * (C[0] - 2 * C[1] + C[2])) - f


# -- sub-pixel accuracy on a constant shift -------------------------------------------------------------
@pytest.mark.parametrize("f", [0.0, 0.15, 0.3, 0.45])
def test_ssd_pixel_locking_matches_the_spectral_prediction(f):
    """Mean error of SSD + parabola at a fraction ``f``: the predicted locking bias (a few 0.01 px,
    pulling towards integers), within 0.005 px. Integer-only output would be off by ``f``; a
    linear or sign-flipped sub-pixel step by ``~f`` as well."""
    d0 = 6 + f
    sigma = (1.0, 4.0)
    L, R, tex = constant_pair(60, 64, d0)
    d = match_ssd(L, R, max_disparity_px=16, window_px=7, bandpass_sigma_px=sigma)
    e = interior(d, np.full(L.shape, d0), 3)
    assert np.isfinite(e).mean() > 0.95
    predicted = parabola_bias_predicted(f, tex, sigma)
    assert abs(predicted) < 0.1  # the Notes' bound for a band-limited texture
    assert np.nanmean(e) == pytest.approx(predicted, abs=0.005)
    assert np.nanmax(np.abs(e)) < 0.25  # no mismatches on a noise-free textured pair


@pytest.mark.parametrize("f", [0.15, 0.3, 0.45])
def test_opencv_matchers_sub_pixel_on_a_constant_shift(f):
    """StereoBM's equiangular fit is exact on a V-shaped (SAD) cost and biased by at most
    ``max_f [2f/(1+2f) - f] = 0.086`` px on a parabolic one; its output is rounded to 1/16 px (+1/32).
    StereoSGBM's parabola on path-aggregated costs locks harder (measured up to ~0.13 px): asserted is
    that it recovers more than half of the fraction (integer-only output recovers none)."""
    d0 = 6 + f
    L, R, _ = constant_pair(60, 64, d0)
    truth = np.full(L.shape, d0)
    e_bm = interior(match_bm(L, R, max_disparity_px=16), truth, 5)
    good = np.abs(e_bm) < 0.5
    assert good.sum() > 0.9 * np.isfinite(e_bm).sum() > 0.5 * e_bm.size
    v_bound = max(2 * g / (1 + 2 * g) - g for g in np.linspace(0, 0.5, 501))
    assert v_bound == pytest.approx((math.sqrt(2) - 1) * (1 / math.sqrt(2) - 0.5), abs=1e-5)  # at f = (sqrt 2 - 1)/2
    assert abs(np.mean(e_bm[good])) < v_bound + 0.5 / OPENCV_DISP_SCALE

    d_sgbm = match_sgbm(L, R, max_disparity_px=16)
    e_sgbm = interior(d_sgbm, truth, 2)
    good = np.abs(e_sgbm) < 0.5
    assert good.sum() > 0.9 * e_sgbm.size
    assert abs(np.mean(e_sgbm[good])) < min(f, 1 - f) / 2 + 0.5 / OPENCV_DISP_SCALE
    # the fixed-point output: every valid value is a multiple of 1/16 px
    q = d_sgbm[np.isfinite(d_sgbm)] * OPENCV_DISP_SCALE
    np.testing.assert_array_equal(q, np.rint(q))


@pytest.mark.parametrize("name", sorted(MATCHERS))
def test_planar_disparity_field_is_recovered(name):
    """A slanted plane, ``d = 4 + 0.05 x + 0.02 y`` (4..13 px over 120 x 128): no gross errors; the
    mean error near 0, since the locking bias is odd about half-integers and the fractions are
    spread uniformly; the RMS error below the largest locking bias plus the 1/16 quantum."""
    L, R, truth = planar_pair(120, 128, 4.0, 0.05, 0.02)
    d = match(name, L, R, max_disparity_px=24)
    e = interior(d, truth, 5)
    assert np.isfinite(e).mean() > 0.95
    ef = e[np.isfinite(e)]
    assert np.mean(np.abs(ef) > 0.5) < 0.01
    assert abs(np.mean(ef)) < 0.03
    assert np.sqrt(np.mean(ef ** 2)) < (0.1 if name == "ssd" else 0.15)


def test_ssd_matches_a_brute_force_loop():
    """The vectorised cost (cumulative-sum box filter) against explicit window sums on a tiny pair:
    same integer minimum, same parabola, same NaN where the window or d +- 1 leaves the image."""
    rng = np.random.default_rng(7)
    L = ndimage.gaussian_filter(rng.standard_normal((12, 20)), 1.0)
    R = np.roll(L, -3, axis=1) + 0.01 * rng.standard_normal(L.shape)
    w, h, dmax = 5, 2, 6
    got = match_ssd(L, R, max_disparity_px=dmax, window_px=w, bandpass_sigma_px=None, lr_check_px=None)
    want = np.full(L.shape, np.nan)
    for y in range(h, 12 - h):
        for x in range(h, 20 - h):
            C = np.full(dmax + 1, np.inf)
            for d in range(dmax + 1):
                if x - h - d >= 0:
                    C[d] = np.sum((L[y - h:y + h + 1, x - h:x + h + 1] - R[y - h:y + h + 1, x - h - d:x + h + 1 - d]) ** 2)
            d0 = int(np.argmin(C))
            if 0 < d0 < dmax and np.isfinite(C[d0 + 1]):
                want[y, x] = d0 + (C[d0 - 1] - C[d0 + 1]) / (2 * (C[d0 - 1] - 2 * C[d0] + C[d0 + 1]))
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=0, atol=1e-9)


def test_ssd_left_right_check_rejects_an_occlusion():
    """A strip visible in the left image only (the right image shows something else there): the
    left-right check invalidates most of it, and leaves the matched background."""
    L, R, _ = constant_pair(60, 64, 5.0)
    R2 = R.copy()
    other, _, _ = constant_pair(60, 64, 0.0, seed=11)
    R2[:, 30:38] = other[:, 30:38]  # right columns 30..37 <-> left columns 35..42 no longer match
    d = match_ssd(L, R2, max_disparity_px=16)
    d_off = match_ssd(L, R2, max_disparity_px=16, lr_check_px=None)
    strip = np.s_[10:-10, 37:41]
    assert np.isnan(d[strip]).mean() > 0.5 > np.isnan(d_off[strip]).mean()
    assert np.isfinite(d[10:-10, 48:-4]).mean() > 0.95


# -- noise ------------------------------------------------------------------------------------------
def pixel_std(stack):
    """Per-pixel sample std over axis 0 (ddof = 1), NaN where fewer than 2 finite values, no warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanstd(stack, axis=0, ddof=1)


def noisy_stack(matcher, L, R, sigma_n, n, seed, **kw):
    rng = np.random.default_rng(seed)
    return np.stack([matcher(L + sigma_n * rng.standard_normal(L.shape), R + sigma_n * rng.standard_normal(L.shape),
                             max_disparity_px=16, **kw) for _ in range(n)])


def test_ssd_noise_follows_the_first_order_prediction():
    """No pre-filter: ``var(d) = 2 sigma_n^2 / sum_W I_x^2`` (I_x analytic). DoG pre-filter: the same
    with the filtered derivative ``g`` and the filtered (correlated) noise,
    ``var(d) = 2 sigma_n^2 sum (K g_W)^2 / (sum_W g^2)^2``, ``K`` the (symmetric) filter, ``g_W`` the
    filtered derivative inside the window, zero outside. Median ratio measured / predicted within 20%."""
    d0, sigma_n, n, w = 6.3, 0.01, 30, 7
    L, R, tex = constant_pair(60, 64, d0)
    x, y = grid(60, 64)
    Ix = tex.dx(x, y)
    sl = np.s_[10:-10, 20:-10]
    s_plain = pixel_std(noisy_stack(match_ssd, L, R, sigma_n, n, 1, bandpass_sigma_px=None))
    pred_plain = np.sqrt(2 * sigma_n ** 2 / (ndimage.uniform_filter(Ix ** 2, w) * w * w))
    assert np.median(s_plain[sl] / pred_plain[sl]) == pytest.approx(1.0, abs=0.2)

    sigma = (1.0, 4.0)
    s_dog = pixel_std(noisy_stack(match_ssd, L, R, sigma_n, n, 2, bandpass_sigma_px=sigma))
    g = bandpass(Ix, sigma)
    ratios = []
    for yy in range(15, 45, 6):
        for xx in range(22, 54, 6):
            gw = np.zeros_like(g)
            gw[yy - 3:yy + 4, xx - 3:xx + 4] = g[yy - 3:yy + 4, xx - 3:xx + 4]
            pred = math.sqrt(2 * sigma_n ** 2 * np.sum(bandpass(gw, sigma) ** 2)) / np.sum(gw ** 2)
            ratios.append(s_dog[yy, xx] / pred)
    assert np.median(ratios) == pytest.approx(1.0, abs=0.2)


@pytest.mark.parametrize("name", sorted(MATCHERS))
def test_disparity_noise_grows_with_image_noise(name):
    """Median per-pixel std over 20 realisations strictly increases with sigma_n (0.005, 0.01, 0.02
    of a texture of std 0.1); above the 1/16 px quantum it grows roughly in proportion (ratio per
    doubling between 1.3 and 2.7)."""
    L, R, _ = constant_pair(60, 64, 6.3)
    med = []
    for i, sn in enumerate((0.005, 0.01, 0.02)):
        s = pixel_std(noisy_stack(MATCHERS[name], L, R, sn, 20, 10 + i))[10:-10, 20:-10]
        med.append(np.nanmedian(s))
    assert med[0] < med[1] < med[2]
    assert 1.3 < med[2] / med[1] < 2.7


# -- 8-bit conversion -------------------------------------------------------------------------------
def test_quantize_pair_uint8_maps_the_joint_range():
    L = np.linspace(0.2, 0.4, 64).reshape(8, 8)
    R = L[::-1] - 0.15
    lq, rq = quantize_pair_uint8(L, R)
    assert lq.dtype == np.uint8 and lq.max() == 255 and rq.min() == 0  # joint max in L, joint min in R
    lo, hi = R.min(), L.max()
    np.testing.assert_array_equal(lq, np.rint(255 * (L - lo) / (hi - lo)).astype(np.uint8))
    lq2, _ = quantize_pair_uint8(L, R, intensity_range=(0.0, 1.0))
    np.testing.assert_array_equal(lq2, np.rint(255 * L).astype(np.uint8))
    with pytest.raises(ValueError, match="intensity_range"):
        quantize_pair_uint8(L, R, intensity_range=(1.0, 1.0))


# -- disparity statistics ---------------------------------------------------------------------------
def test_statistics_recover_std_mode_and_systematic_error():
    """Gaussian draws: 70% of pixels with sigma = 0.03 px, 30% with 0.2 px, a known bias map. The
    sample std (n = 20) of the first group follows ``sigma chi_19 / sqrt(19)``, whose mode is
    ``sigma sqrt(18/19)``: the KDE mode recovers it within 4% (its spread over seeds is 1.3%), while the
    median is pulled up by the second group. The mean error map recovers the bias within 4.5 standard
    errors ``sigma / sqrt(n)`` everywhere; ``E[s^2] = sigma^2`` (ddof = 1)."""
    rng = np.random.default_rng(5)
    n, rows, cols = 20, 64, 64
    sigma = np.where(rng.random((rows, cols)) < 0.7, 0.03, 0.2)
    x, y = grid(rows, cols)
    bias = 0.05 + 0.1 * np.sin(x / 9.0) * np.cos(y / 13.0)
    truth = 4.0 + 0.03 * x
    D = truth + bias + sigma * rng.standard_normal((n, rows, cols))
    s = disparity_statistics(D, truth)
    assert s["std_mode_px"] == pytest.approx(0.03 * math.sqrt((n - 2) / (n - 1)), rel=0.04)
    assert s["std_median_px"] > 1.05 * 0.03
    assert np.mean(s["std_px"] ** 2 / sigma ** 2) == pytest.approx(1.0, abs=4 * math.sqrt(2 / (n - 1) / D[0].size))
    z = (s["mean_error_px"] - bias) / (sigma / math.sqrt(n))
    assert np.max(np.abs(z)) < 4.5
    se_mean = math.sqrt(np.mean(sigma ** 2) / n / D[0].size)
    assert s["systematic"]["mean_px"] == pytest.approx(bias.mean(), abs=4 * se_mean)
    # the map's RMS holds the estimation noise sigma^2 / n; the debiased RMS removes it
    noise2 = np.mean(sigma ** 2) / n
    assert s["systematic"]["rms_px"] == pytest.approx(math.sqrt(np.mean(bias ** 2) + noise2), rel=0.03)
    assert s["systematic"]["rms_debiased_px"] == pytest.approx(math.sqrt(np.mean(bias ** 2)), rel=0.03)
    assert s["valid_fraction"] == 1.0 and s["n_pixels"] == rows * cols
    assert s["std_histogram_counts"].sum() + s["std_histogram_overflow"] == rows * cols
    assert np.all(np.diff(s["std_histogram_edges_px"]) > 0)


def cyclic_autocorrelation(k, size, max_lag):
    kk = np.zeros(size)
    kk[:k.size] = k
    return np.array([np.sum(kk * np.roll(kk, lag)) / np.sum(kk * kk) for lag in range(max_lag + 1)])


def test_statistics_recover_a_known_spatial_correlation():
    """Errors = white noise smoothed (cyclically) by Gaussian kernels of 1.5 px along x and 3 px along
    y, plus a systematic map (removed by subtracting each pixel's mean): the autocorrelation vs lag
    is the kernel's own normalised autocorrelation, ``sum_i k_i k_{i+lag} / sum_i k_i^2``, per axis,
    within 5 standard errors (Bartlett: ``se^2 ~ sum_lags rho^2 / N``)."""
    rng = np.random.default_rng(9)
    n, rows, cols, max_lag = 20, 64, 64, 8

    def kernel(s):
        i = np.arange(-int(4 * s), int(4 * s) + 1)
        k = np.exp(-i ** 2 / (2 * s * s))
        return k / k.sum()

    kx, ky = kernel(1.5), kernel(3.0)
    W = rng.standard_normal((n, rows, cols))
    F = ndimage.correlate1d(ndimage.correlate1d(W, kx, axis=2, mode="wrap"), ky, axis=1, mode="wrap")
    F *= 0.05 / F.std()
    x, _y = grid(rows, cols)
    D = 3.0 + 0.2 * np.sin(x / 5.0) + F
    s = disparity_statistics(D, np.full((rows, cols), 3.0), max_lag_px=max_lag)
    rho_x = cyclic_autocorrelation(kx, cols, max_lag)
    rho_y = cyclic_autocorrelation(ky, rows, max_lag)
    rho_2d = np.outer(cyclic_autocorrelation(ky, rows, rows // 2), cyclic_autocorrelation(kx, cols, cols // 2))
    se = math.sqrt(4 * np.sum(rho_2d ** 2) / D.size)  # 4: both signs of both lags
    np.testing.assert_array_equal(s["lags_px"], np.arange(max_lag + 1))
    np.testing.assert_allclose(s["autocorr_x"], rho_x, atol=5 * se)
    np.testing.assert_allclose(s["autocorr_y"], rho_y, atol=5 * se)
    assert abs(rho_x[3] - rho_y[3]) > 10 * se  # the axes are told apart


def test_statistics_nan_handling():
    """Invalid estimates (NaN), pixels without truth and a pixel never valid: counted, excluded,
    no warnings (pytest turns vtcsuite RuntimeWarnings into errors)."""
    rng = np.random.default_rng(2)
    n, rows, cols = 8, 16, 20
    D = 2.0 + 0.1 * rng.standard_normal((n, rows, cols))
    drop = rng.random(D.shape) < 0.2
    D[drop] = np.nan
    D[:, 0, 0] = np.nan
    D[:5, 1, 1] = np.nan  # 3 valid < min_samples = 4
    D[5:, 1, 1] = 2.0 + 0.1 * rng.standard_normal(3)
    truth = np.full((rows, cols), 2.0)
    truth[-1, :] = np.nan
    s = disparity_statistics(D, truth)
    mask = np.isfinite(truth)
    assert s["valid_fraction"] == pytest.approx(np.isfinite(D)[:, mask].mean())
    assert np.isnan(s["std_px"][0, 0]) and np.isnan(s["std_px"][1, 1]) and np.all(np.isnan(s["std_px"][-1]))
    assert s["n_valid"][1, 1] == 3 and np.isnan(s["valid_fraction_map"][-1, 0])
    k = (2, 3)
    vals = D[:, k[0], k[1]]
    assert s["std_px"][k] == pytest.approx(np.std(vals[np.isfinite(vals)], ddof=1))
    assert s["n_pixels"] == int(np.sum(mask & (np.isfinite(D).sum(0) >= 4)))
    valid = np.ones((rows, cols), bool)
    valid[:, :10] = False
    s2 = disparity_statistics(D, truth, valid)
    assert np.all(np.isnan(s2["std_px"][:, :10])) and s2["n_pixels"] < s["n_pixels"]


# -- input validation -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(MATCHERS))
def test_matchers_refuse_bad_input(name):
    L, R, _ = constant_pair(24, 32, 3.0)
    m = MATCHERS[name]
    with pytest.raises(ValueError, match=r"left and right.*\(24, 32\).*\(24, 31\)"):
        m(L, R[:, :31], max_disparity_px=8)
    with pytest.raises(ValueError, match="left must be a 2-D"):
        m(L[None], R[None], max_disparity_px=8)
    for bad in (0, -3, float("nan")):
        with pytest.raises(ValueError, match="max_disparity_px"):
            m(L, R, max_disparity_px=bad)
    with pytest.raises(ValueError, match="max_disparity_px.*image width"):
        m(L, R, max_disparity_px=32)
    with pytest.raises(ValueError, match="matcher must be one of"):
        match("census", L, R, max_disparity_px=8)


def test_matcher_specific_options_are_checked():
    L, R, _ = constant_pair(24, 32, 3.0)
    with pytest.raises(ValueError, match="window_px"):
        match_ssd(L, R, max_disparity_px=8, window_px=4)
    with pytest.raises(ValueError, match="bandpass_sigma_px"):
        match_ssd(L, R, max_disparity_px=8, bandpass_sigma_px=(4.0, 1.0))
    with pytest.raises(ValueError, match="lr_check_px"):
        match_ssd(L, R, max_disparity_px=8, lr_check_px=-1)
    with pytest.raises(ValueError, match="block_px"):
        match_bm(L, R, max_disparity_px=8, block_px=3)
    with pytest.raises(ValueError, match="block_px"):
        match_sgbm(L, R, max_disparity_px=8, block_px=6)
    with pytest.raises(ValueError, match="mode"):
        match_sgbm(L, R, max_disparity_px=8, mode="fast")


def test_statistics_refuse_bad_input():
    D = np.zeros((4, 8, 8))
    with pytest.raises(ValueError, match="disparities must be"):
        disparity_statistics(D[0], np.zeros((8, 8)))
    for n in (1, 2):  # the sample std of 2 draws is half-normal: its mode is 0 whatever sigma
        with pytest.raises(ValueError, match="at least 3 realisations"):
            disparity_statistics(D[:n], np.zeros((8, 8)))
    with pytest.raises(ValueError, match=r"min_samples must be an integer in \[3, .*min_samples=2"):
        disparity_statistics(D, np.zeros((8, 8)), min_samples=2)
    with pytest.raises(ValueError, match=r"truth.*\(8, 7\)"):
        disparity_statistics(D, np.zeros((8, 7)))
    with pytest.raises(ValueError, match="valid"):
        disparity_statistics(D, np.zeros((8, 8)), np.ones((7, 8), bool))
    with pytest.raises(ValueError, match="min_samples"):
        disparity_statistics(D, np.zeros((8, 8)), min_samples=5)


def test_two_draws_have_no_mode_but_three_do():
    """Why 3: over pixels of one sigma, the KDE mode of 2-draw sample stds collapses towards 0 (half-normal
    density peaks at 0), while with n = 3 it sits near sigma sqrt((n - 2)/(n - 1)) = 0.71 sigma."""
    rng = np.random.default_rng(11)
    sigma, shape = 0.1, (48, 48)
    draws = sigma * rng.standard_normal((3,) + shape)
    two, three = np.std(draws[:2], axis=0, ddof=1), np.std(draws, axis=0, ddof=1)
    near0, near07 = (0.0, 0.2 * sigma), (0.6 * sigma, 0.8 * sigma)
    count = [[np.count_nonzero((s_ >= lo) & (s_ < hi)) for lo, hi in (near0, near07)] for s_ in (two, three)]
    assert count[0][0] > count[0][1] and count[1][0] < count[1][1]  # 2 draws: densest at 0; 3 draws: not
    s3 = disparity_statistics(draws, np.zeros(shape))
    assert s3["std_mode_px"] == pytest.approx(sigma * math.sqrt(1 / 2), rel=0.2)


def test_quantum_of_opencv_and_continuous_matchers():
    """SGBM and BM return multiples of 1/16 px (OpenCV's fixed point), the SSD matcher's parabola fit does
    not; the sample-std lattice of a quantised value (one flip, two codes) against a brute-force std."""
    from vtcsuite.analysis.stereo_matching import OPENCV_DISP_SCALE, disparity_quantum_px, sample_std_steps_px

    L, R, _ = constant_pair(40, 64, 5.3)
    for name in ("sgbm", "bm"):
        d = MATCHERS[name](L, R, max_disparity_px=16)
        assert disparity_quantum_px(d) == pytest.approx(1 / OPENCV_DISP_SCALE, abs=1e-12)
    assert disparity_quantum_px(match_ssd(L, R, max_disparity_px=16)) is None
    q = 1 / OPENCV_DISP_SCALE
    for n in (3, 7, 8):
        st = sample_std_steps_px(q, n)
        assert st["one_flip_px"] == pytest.approx(np.std(q * np.r_[np.zeros(n - 1), 1.0], ddof=1))
        m = n // 2
        assert st["two_codes_px"] == pytest.approx(np.std(q * np.r_[np.zeros(n - m), np.ones(m)], ddof=1))
