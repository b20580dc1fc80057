"""The IQM (Eq. 3) against a brute-force loop over every pixel and offset, and by its properties."""

import numpy as np
import pytest
from scipy import ndimage

from vtcsuite.analysis import LUMINANCE_WEIGHTS, iqm, iqm_reference
from vtcsuite.analysis.iqm import resolve_window


def brute_force_iqm(img, Lc, Lr, rows, cols):
    """Eq. 3 literally: four nested sums in pure Python, divided by the number of terms."""
    img = np.asarray(img, dtype=float)
    total, n = 0.0, 0
    for y in range(rows[0], rows[1]):
        for x in range(cols[0], cols[1]):
            for p in range(-Lc, Lc + 1):
                for q in range(-Lr, Lr + 1):
                    total += abs(img[y, x] - img[y + q, x + p])  # p: columns (x), q: rows (y)
                    n += 1
    return total / n


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.mark.parametrize("shape,Lc,Lr,window", [
    ((13, 17), 5, 4, None),
    ((11, 19), 2, 3, None),            # Lc != Lr, non-square
    ((16, 12), 1, 5, None),
    ((20, 25), 5, 4, (5, 12, 6, 18)),  # explicit, non-square window
    ((20, 25), 3, 2, (2, 18, 3, 9)),
    ((9, 14), 0, 3, None),             # vertical offsets only
    ((9, 14), 4, 0, None),             # horizontal offsets only
])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8, np.int32])
def test_matches_brute_force(rng, shape, Lc, Lr, window, dtype):
    img = (rng.random(shape) * 250).astype(dtype)
    r0, r1, c0, c1 = resolve_window(shape, Lc=Lc, Lr=Lr, window=window)
    expected = brute_force_iqm(img, Lc, Lr, (r0, r1), (c0, c1))
    assert iqm(img, Lc=Lc, Lr=Lr, window=window) == pytest.approx(expected, rel=1e-6)


def test_default_window_is_largest_that_fits():
    assert resolve_window((480, 640), Lc=5, Lr=4) == (4, 476, 5, 635)


def test_fraction_window_is_centred():
    assert resolve_window((100, 200), window=0.5) == (25, 75, 50, 150)


def test_exact_on_frame_size(rng):
    """640x480 float32 (the benchmark frame) within 1e-6 of the float64 definition."""
    img = rng.random((480, 640), dtype=np.float32)
    assert iqm(img) == pytest.approx(iqm_reference(img), rel=1e-6)
    smooth = ndimage.gaussian_filter(img, 3.0) + 100.0  # small differences on a large pedestal
    assert iqm(smooth) == pytest.approx(iqm_reference(smooth), rel=1e-6)


@pytest.mark.parametrize("a,b", [(3.0, 0.0), (0.25, 17.0), (-2.0, 5.0), (1e3, -40.0)])
def test_affine_intensity_scaling(rng, a, b):
    img = rng.random((30, 40))
    assert iqm(a * img + b) == pytest.approx(abs(a) * iqm(img), rel=1e-10)


def test_zero_on_constant_image():
    assert iqm(np.full((20, 30), 7.5, np.float32)) == 0.0
    assert iqm(np.full((20, 30), 3, np.uint8)) == 0.0


def test_transpose_and_swap_offsets(rng):
    img = rng.random((23, 31))
    assert iqm(img.T, Lc=4, Lr=5) == pytest.approx(iqm(img, Lc=5, Lr=4), rel=1e-12)
    img = rng.random((30, 40))
    assert iqm(img.T, Lc=2, Lr=6, window=(8, 30, 4, 20)) == pytest.approx(
        iqm(img, Lc=6, Lr=2, window=(4, 20, 8, 30)), rel=1e-12)


def test_monotone_under_increasing_blur(rng):
    """A focus measure: more blur, lower IQM (uniform discs of growing radius)."""
    img = rng.random((96, 96))
    values = []
    for radius in (0, 1, 2, 4, 8):
        yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
        disc = (xx**2 + yy**2 <= radius**2).astype(float)
        values.append(iqm(ndimage.convolve(img, disc / disc.sum(), mode="reflect")))
    assert all(a > b for a, b in zip(values, values[1:]))


def test_step_edge_hand_value():
    """A vertical step of height 1: only pairs straddling the edge differ, by exactly 1."""
    img = np.zeros((9, 12))
    img[:, 6:] = 1.0
    # window rows [1, 8), cols [2, 10) with Lc = 2, Lr = 1; for column x the number of
    # horizontal offsets p in [-2, 2] that cross the edge at 5.5 is: x=4:1, 5:2, 6:2, 7:1.
    crossing = {4: 1, 5: 2, 6: 2, 7: 1}
    per_row = sum(crossing.values()) * 3  # times the 3 vertical offsets
    expected = per_row * 7 / (5 * 3 * 7 * 8)
    assert iqm(img, Lc=2, Lr=1) == pytest.approx(expected, rel=1e-12)


def test_rgb_uses_luminance_weights(rng):
    rgb = rng.random((20, 24, 3))
    Y = rgb @ np.array(LUMINANCE_WEIGHTS)
    assert iqm(rgb) == pytest.approx(iqm(Y), rel=1e-12)
    assert sum(LUMINANCE_WEIGHTS) == pytest.approx(1.0)


def test_offsets_never_wrap(rng):
    """Changing pixels outside window + offsets must not change the IQM."""
    img = rng.random((30, 30))
    win = (8, 20, 9, 21)
    before = iqm(img, Lc=3, Lr=2, window=win)
    img2 = img.copy()
    img2[:6, :] = 1e6          # rows above 8 - 2
    img2[22:, :] = -1e6        # rows from 20 + 2
    img2[:, :6] = 5e5          # cols left of 9 - 3
    img2[:, 24:] = 9e5         # cols from 21 + 3
    assert iqm(img2, Lc=3, Lr=2, window=win) == before


class TestBadInput:
    def test_too_small_image_says_by_how_much(self):
        with pytest.raises(ValueError, match=r"short by 2 rows, 1 columns"):
            iqm(np.zeros((7, 10)), Lc=5, Lr=4)

    def test_window_too_close_to_edge_says_by_how_much(self):
        with pytest.raises(ValueError, match=r"3 px past the top edge.*2 px past the right edge"):
            iqm(np.zeros((40, 40)), Lc=5, Lr=4, window=(1, 10, 10, 37))

    def test_fraction_one_does_not_fit(self):
        with pytest.raises(ValueError, match=r"past the top edge"):
            iqm(np.zeros((40, 40)), window=1.0)

    @pytest.mark.parametrize("window", [(5, 5, 6, 20), (10, 4, 6, 20), (1, 2, 3), "centre", 0.0, 1.5])
    def test_bad_windows(self, window):
        with pytest.raises(ValueError, match="window"):
            iqm(np.zeros((40, 40)), window=window)

    @pytest.mark.parametrize("shape", [(10,), (3, 10, 10), (10, 10, 4), (2, 3, 4, 5)])
    def test_bad_shapes(self, shape):
        with pytest.raises(ValueError, match="shape"):
            iqm(np.zeros(shape))

    @pytest.mark.parametrize("kw", [{"Lc": -1}, {"Lr": 2.5}, {"Lc": True}])
    def test_bad_offsets(self, kw):
        with pytest.raises(ValueError, match="L[cr]"):
            iqm(np.zeros((40, 40)), **kw)

    def test_non_finite_pixel_located(self):
        img = np.zeros((20, 20))
        img[7, 9] = np.nan
        with pytest.raises(ValueError, match=r"non-finite value at \(row, col\)=\(7, 9\)"):
            iqm(img)

    def test_non_numeric(self):
        with pytest.raises(ValueError, match="dtype"):
            iqm(np.zeros((20, 20), dtype=bool))
