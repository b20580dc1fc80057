# ruff: noqa: E741  (I is the image, the papers' symbol)
"""Focus measures beside the IQM (``vtcsuite.analysis.focus``) and their experiment
(``vtcsuite.experiments.focus_measures``).

Each measure is checked against a brute-force Python loop written from its formula (exact to
1e-10), on a hand-computed single bright pixel, and by its properties (zero on a constant image,
gain exponent, monotone under Gaussian and disc blur, transpose symmetry, the window reading its
neighbours and nothing else); the experiment's compute on tiny reference-renderer datasets, where
the IQM row must equal the pipeline's own IQM analysis and a radiance gain of 4 must show as a
"bias" of exactly 4^n - 1.
"""

import json
import math

import numpy as np
import pytest
from scipy import ndimage

from vtcsuite.analysis import focus as F
from vtcsuite.analysis.iqm import iqm_reference
from vtcsuite.imaging import luminance

RNG = np.random.default_rng(20240610)
CONTRAST = [m for m in F.FOCUS_MEASURES if m != "normalized_variance"]


# -- brute-force definitions: one pixel at a time, straight from the docstrings ----------------------
def _win(shape, margin, window):
    return F.focus_window(shape, margin_px=margin, window=window)


SOBEL_X = [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]]


def bf_tenengrad(I, window=None, threshold=0.0):
    r0, r1, c0, c1 = _win(I.shape, 1, window)
    tot = 0.0
    for y in range(r0, r1):
        for x in range(c0, c1):
            gx = sum(SOBEL_X[j + 1][i + 1] * I[y + j, x + i] for j in (-1, 0, 1) for i in (-1, 0, 1))
            gy = sum(SOBEL_X[i + 1][j + 1] * I[y + j, x + i] for j in (-1, 0, 1) for i in (-1, 0, 1))
            if math.sqrt(gx * gx + gy * gy) > threshold:
                tot += gx * gx + gy * gy
    return tot / ((r1 - r0) * (c1 - c0))


def bf_laplacian_variance(I, window=None):
    r0, r1, c0, c1 = _win(I.shape, 1, window)
    L = [I[y, x - 1] + I[y, x + 1] + I[y - 1, x] + I[y + 1, x] - 4 * I[y, x]
         for y in range(r0, r1) for x in range(c0, c1)]
    mean = sum(L) / len(L)
    return sum((v - mean) ** 2 for v in L) / len(L)


def bf_brenner_anchored(I, window=None, direction="x", threshold=0.0):
    """Brenner's own form, [I(x+2) - I(x)]^2 anchored one pixel before each window pixel."""
    r0, r1, c0, c1 = _win(I.shape, 1, window)
    tot = 0.0
    for y in range(r0, r1):
        for x in range(c0, c1):
            if direction in ("x", "both"):
                d = I[y, x - 1 + 2] - I[y, x - 1]
                tot += d * d if abs(d) >= threshold else 0.0
            if direction in ("y", "both"):
                d = I[y - 1 + 2, x] - I[y - 1, x]
                tot += d * d if abs(d) >= threshold else 0.0
    return tot / ((r1 - r0) * (c1 - c0))


def bf_sml(I, window=None, step=1, threshold=0.0):
    r0, r1, c0, c1 = _win(I.shape, step, window)
    tot = 0.0
    for y in range(r0, r1):
        for x in range(c0, c1):
            ml = abs(2 * I[y, x] - I[y, x - step] - I[y, x + step]) + abs(2 * I[y, x] - I[y - step, x] - I[y + step, x])
            tot += ml if ml >= threshold else 0.0
    return tot / ((r1 - r0) * (c1 - c0))


def _pixels(I, window):
    r0, r1, c0, c1 = _win(I.shape, 0, window)
    return [I[y, x] for y in range(r0, r1) for x in range(c0, c1)]


def bf_variance(I, window=None):
    p = _pixels(I, window)
    mu = sum(p) / len(p)
    return sum((v - mu) ** 2 for v in p) / len(p)


def bf_normalized_variance(I, window=None):
    p = _pixels(I, window)
    mu = sum(p) / len(p)
    return sum((v - mu) ** 2 for v in p) / len(p) / mu


def bf_dct_energy(I, window=None, cutoff=0.25):
    """The orthonormal DCT-II written out as a sum of cosines."""
    r0, r1, c0, c1 = _win(I.shape, 0, window)
    A = I[r0:r1, c0:c1]
    Nr, Nc = A.shape
    e = 0.0
    for u in range(Nr):
        for v in range(Nc):
            if math.hypot(u / Nr, v / Nc) < cutoff:
                continue
            au = math.sqrt((1 if u == 0 else 2) / Nr)
            av = math.sqrt((1 if v == 0 else 2) / Nc)
            c = au * av * sum(A[y, x] * math.cos(math.pi * (2 * y + 1) * u / (2 * Nr))
                              * math.cos(math.pi * (2 * x + 1) * v / (2 * Nc)) for y in range(Nr) for x in range(Nc))
            e += c * c
    return e / (Nr * Nc)


BRUTE = {
    "tenengrad": bf_tenengrad, "laplacian_variance": bf_laplacian_variance, "brenner": bf_brenner_anchored,
    "sum_modified_laplacian": bf_sml, "variance": bf_variance, "normalized_variance": bf_normalized_variance,
    "dct_energy": bf_dct_energy,
    "iqm": lambda I, window=None, Lc=5, Lr=4: iqm_reference(I, window=window, Lc=Lc, Lr=Lr),
}
PARAMS = {  # parameter sets each measure is checked with (defaults first)
    "tenengrad": [{}, {"threshold": 2.0}], "laplacian_variance": [{}],
    "brenner": [{}, {"direction": "y"}, {"direction": "both", "threshold": 0.4}],
    "sum_modified_laplacian": [{}, {"step": 2}, {"threshold": 1.0}], "variance": [{}], "normalized_variance": [{}],
    "dct_energy": [{}, {"cutoff": 0.6}, {"cutoff": 0.0}], "iqm": [{"Lc": 2, "Lr": 1}],
}
WINDOWS = [None, 0.5, (3, 8, 2, 11)]


# -- exactness -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
@pytest.mark.parametrize("window", WINDOWS, ids=["none", "frac", "box"])
def test_against_brute_force_loop(name, window):
    I = RNG.random((11, 13)) * 3.0 + 0.5
    for p in PARAMS[name]:
        got = F.focus_measure(I, name, window=window, **p)
        want = BRUTE[name](I, window=window, **p)
        assert got == pytest.approx(want, rel=1e-10, abs=1e-12), (name, window, p)


def test_thresholds_change_the_value():
    """The threshold sets above really exclude terms (else the brute-force check proves little)."""
    I = RNG.random((11, 13)) * 3.0
    assert F.tenengrad(I, threshold=2.0) < F.tenengrad(I)
    assert F.brenner(I, direction="both", threshold=0.4) < F.brenner(I, direction="both")
    assert F.sum_modified_laplacian(I, threshold=1.0) < F.sum_modified_laplacian(I)


@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
def test_rgb_is_read_as_luminance_and_integers_exactly(name):
    rgb = RNG.random((12, 12, 3)) + 0.1
    p = PARAMS[name][0]
    assert F.focus_measure(rgb, name, **p) == pytest.approx(F.focus_measure(luminance(rgb), name, **p), rel=1e-12)
    u8 = RNG.integers(0, 256, (12, 12)).astype(np.uint8)
    assert F.focus_measure(u8, name, **p) == pytest.approx(BRUTE[name](u8.astype(float), **p), rel=1e-10)


class TestSingleBrightPixel:
    """A 5 x 5 image, zero but for 1 at the centre (2, 2); window None (margin-1 measures: the 3 x 3
    interior, N = 9; margin 0: all 25 pixels). Values worked out by hand in the comments."""

    I = np.zeros((5, 5))
    I[2, 2] = 1.0

    def test_tenengrad(self):
        # Gx over the 3 x 3 window is the Sobel kernel itself (mirrored): squares 1, 0, 1 / 4, 0, 4 /
        # 1, 0, 1 sum to 12; Gy the same: (12 + 12) / 9.
        assert F.tenengrad(self.I) == pytest.approx(24 / 9, rel=1e-15)
        # G^2 is 4 at the four edge neighbours (G = 2), 2 at the corners (G = 1.41), 0 at the centre:
        # threshold 1.5 keeps the edge neighbours only; 2 drops them too (Krotkov's strict G > t).
        assert F.tenengrad(self.I, threshold=1.5) == pytest.approx(4 * 4 / 9, rel=1e-15)
        assert F.tenengrad(self.I, threshold=2.0) == 0.0

    def test_laplacian_variance(self):
        # L = -4 at the centre, 1 at the four edge neighbours, 0 at the corners: mean 0, variance 20/9.
        assert F.laplacian_variance(self.I) == pytest.approx(20 / 9, rel=1e-15)

    def test_brenner(self):
        # D_x = +1 at (2, 1), -1 at (2, 3): 2/9; both directions: 4/9.
        assert F.brenner(self.I) == pytest.approx(2 / 9, rel=1e-15)
        assert F.brenner(self.I, direction="both") == pytest.approx(4 / 9, rel=1e-15)

    def test_sum_modified_laplacian(self):
        # ML = 2 + 2 at the centre, 1 at each of the four edge neighbours: 8/9.
        assert F.sum_modified_laplacian(self.I) == pytest.approx(8 / 9, rel=1e-15)

    def test_variances(self):
        # mean 1/25, variance 1/25 - 1/625 = 24/625, over the mean: 24/25.
        assert F.variance(self.I) == pytest.approx(24 / 625, rel=1e-14)
        assert F.normalized_variance(self.I) == pytest.approx(24 / 25, rel=1e-14)

    def test_dct_energy(self):
        # C(u, v) = a(u) a(v) cos(pi u / 2) cos(pi v / 2): nonzero for even u, v, with C^2 = 1/25, 2/25
        # or 4/25 (a(0)^2 = 1/5, a(k)^2 = 2/5). rho >= 0.5 keeps (0,4), (4,0) (2/25 each) and (2,2),
        # (2,4), (4,2), (4,4) (4/25 each): 20/25, over N = 25.
        assert F.dct_energy(self.I, cutoff=0.5) == pytest.approx(20 / 625, rel=1e-13)
        assert F.dct_energy(self.I, cutoff=0.0) == pytest.approx(1 / 25, rel=1e-13)  # Parseval: mean of I^2
        assert F.dct_energy(self.I, cutoff=0.2) == pytest.approx(24 / 625, rel=1e-13)  # DC out: the variance


# -- properties ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
def test_constant_image(name):
    c = np.full((16, 16), 0.7)
    assert F.focus_measure(c, name, **PARAMS[name][0]) == pytest.approx(0.0, abs=1e-13)


def test_normalized_variance_of_zero_or_negative_mean_is_nan():
    assert math.isnan(F.normalized_variance(np.zeros((8, 8))))
    assert math.isnan(F.normalized_variance(-RNG.random((8, 8))))


@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
def test_gain_exponent_and_offset(name):
    """M(g I + b) = g^n M(I) (n = GAIN_EXPONENTS, thresholds scaled by g); the normalised variance has
    no offset invariance (its mean moves), and takes g alone."""
    I = RNG.random((20, 24)) + 0.5
    g, n = 3.7, F.GAIN_EXPONENTS[name]
    for p in PARAMS[name]:
        q = {k: (v * g if k == "threshold" else v) for k, v in p.items()}
        base = F.focus_measure(I, name, **p)
        assert F.focus_measure(g * I, name, **q) == pytest.approx(g**n * base, rel=1e-12), p
        if name != "normalized_variance" and p.get("cutoff") != 0.0:  # cutoff 0 keeps the DC term
            assert F.focus_measure(g * I + 5.0, name, **q) == pytest.approx(g**n * base, rel=1e-9), p
    if name == "normalized_variance":
        assert F.normalized_variance(I + 5.0) < F.normalized_variance(I)


def _disc_blur(I, r):
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    k = (x * x + y * y <= r * r).astype(float)
    return ndimage.convolve(I, k / k.sum(), mode="wrap")


@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
def test_monotone_decrease_under_blur(name):
    """White noise blurred by growing Gaussians and discs: every measure falls strictly."""
    I = RNG.random((64, 64)) + 1.0
    p = PARAMS[name][0]
    gauss = [F.focus_measure(ndimage.gaussian_filter(I, s, mode="wrap"), name, window=0.75, **p)
             for s in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)]
    disc = [F.focus_measure(_disc_blur(I, r), name, window=0.75, **p) for r in (1, 2, 3, 4, 6)]
    sharp = F.focus_measure(I, name, window=0.75, **p)
    assert np.all(np.diff([sharp] + gauss) < 0), gauss
    assert np.all(np.diff([sharp] + disc) < 0), disc


@pytest.mark.parametrize("name", list(F.FOCUS_MEASURES))
def test_transpose_symmetry(name):
    I = RNG.random((14, 19))
    w, wt = (3, 10, 4, 16), (4, 16, 3, 10)
    for p in PARAMS[name]:
        q = dict(p)
        if name == "iqm":
            q = {"Lc": p["Lr"], "Lr": p["Lc"]}
        if name == "brenner":
            q["direction"] = {"x": "y", "y": "x", "both": "both"}[p.get("direction", "x")]
        assert F.focus_measure(I.T, name, window=wt, **q) == pytest.approx(F.focus_measure(I, name, window=w, **p),
                                                                           rel=1e-12), p


@pytest.mark.parametrize("name, margin", [(n, m) for n, m in F.MARGINS_PX.items() if isinstance(m, int)])
def test_window_reads_its_margin_and_nothing_else(name, margin):
    """A window's value equals the measure of the crop (window + margin) with window None; a pixel just
    beyond the margin changes nothing, one inside the margin changes the value (no wrapping)."""
    I = RNG.random((20, 22))
    w = (5, 13, 6, 15)
    v = F.focus_measure(I, name, window=w)
    crop = I[w[0] - margin:w[1] + margin, w[2] - margin:w[3] + margin]
    assert F.focus_measure(crop, name) == pytest.approx(v, rel=1e-12)
    J = I.copy()
    J[w[0] - margin - 1, w[2] + 2] += 10.0  # outside what the operator reads
    J[w[1] + margin, w[3] - 2] += 10.0
    assert F.focus_measure(J, name, window=w) == v
    if margin:
        K = I.copy()
        K[w[0] + 2, w[2] - 1] += 10.0  # inside the margin (the column left of the window), outside it
        assert F.focus_measure(K, name, window=w) != pytest.approx(v, rel=1e-6)


def test_quadratic_measures_are_debiased_exactly_in_expectation():
    """For a quadratic measure Q and halves A, B with independent zero-mean noise, E[2 Q((A+B)/2) -
    (Q(A) + Q(B))/2] = Q(S): the noise variance terms cancel (the IQM estimator of the pipeline).
    Checked on the grey-level variance by a z-test over 2000 noise realisations."""
    S = RNG.random((12, 12))
    vals = []
    for _ in range(2000):
        A, B = S + 0.3 * RNG.standard_normal(S.shape), S + 0.3 * RNG.standard_normal(S.shape)
        vals.append(2 * F.variance((A + B) / 2) - 0.5 * (F.variance(A) + F.variance(B)))
    vals = np.array(vals)
    z = (vals.mean() - F.variance(S)) / (vals.std(ddof=1) / math.sqrt(vals.size))
    assert abs(z) < 4.0, z
    raw = F.variance(S + 0.3 * RNG.standard_normal(S.shape))  # one noisy image: biased by about 0.09
    assert raw - F.variance(S) > 0.04


# -- bad input --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("call, match", [
    (lambda I: F.tenengrad(I, threshold=-1.0), r"threshold=-1\.0"),
    (lambda I: F.tenengrad(I, threshold=float("nan")), r"threshold=nan"),
    (lambda I: F.brenner(I, direction="z"), r"direction='z'"),
    (lambda I: F.sum_modified_laplacian(I, step=0), r"step=0"),
    (lambda I: F.sum_modified_laplacian(I, step=1.5), r"step=1\.5"),
    (lambda I: F.dct_energy(I, cutoff=2.0), r"cutoff=2\.0"),
    (lambda I: F.tenengrad(I, window=(0, 5, 1, 5)), r"tenengrad .*1 px past the top edge"),
    (lambda I: F.variance(I, window=1.5), r"window=1\.5"),
    (lambda I: F.laplacian_variance(I, window=(4, 4, 1, 5)), r"empty"),
    (lambda I: F.focus_measure(I, "nope"), r"unknown focus measure 'nope'"),
    (lambda I: F.variance(I[None]), r"shape \(1, 10, 10\)"),
    (lambda I: F.brenner(I > 0.5), r"dtype bool"),
])
def test_bad_input_names_the_value(call, match):
    with pytest.raises(ValueError, match=match):
        call(RNG.random((10, 10)))


def test_non_finite_pixel_inside_the_read_region_is_named():
    I = RNG.random((10, 10))
    I[0, 4] = np.nan  # in the margin of the default window
    with pytest.raises(ValueError, match=r"non-finite value at \(row, col\)=\(0, 4\)"):
        F.tenengrad(I)
    assert math.isfinite(F.tenengrad(I, window=(2, 8, 2, 8)))  # not read there


# -- the experiment ---------------------------------------------------------------------------------------
from vtcsuite.experiments import focus_measures as X  # noqa: E402


class _Frame:
    def __init__(self, Y, A=None, B=None):
        self._ch = {"Y": Y, "Y_a": A, "Y_b": B}
        self.has_halves = A is not None

    def load(self, channels=("Y",)):
        return self._ch["Y"] if channels == ("Y",) else {c: self._ch[c] for c in channels}


def test_frame_series_debiases_every_measure():
    params = X.measure_params({"Lc": 2, "Lr": 1})
    frames = [_Frame(*(RNG.random((16, 16)) for _ in range(3))) for _ in range(3)]  # window 12 x 12
    raw, deb = X.frame_series(frames, params=params, window=0.75)
    for m, p in params.items():
        fn = F.FOCUS_MEASURES[m]
        for i, f in enumerate(frames):
            Y, A, B = (f._ch[c] for c in ("Y", "Y_a", "Y_b"))
            assert raw[m][i] == fn(Y, window=0.75, **p)
            assert deb[m][i] == pytest.approx(2 * fn(Y, window=0.75, **p) - (fn(A, window=0.75, **p) +
                                                                            fn(B, window=0.75, **p)) / 2, rel=1e-14)
    raw2, deb2 = X.frame_series([_Frame(f._ch["Y"]) for f in frames], params=params, window=0.75)
    assert deb2 is None and all(np.array_equal(raw2[m], raw[m]) for m in params)


def test_power_law_exponent_is_exact_on_a_power_law():
    sigma = np.linspace(2.0, 15.0, 20)
    sel = sigma > 4.0
    assert X.power_law_exponent(sigma, 3.0 * sigma**-2.25, sel) == pytest.approx(-2.25, abs=1e-12)
    assert X.power_law_exponent(sigma, sigma**-1.0, sigma > 14.9) is None  # one frame only
    v = sigma**-1.5
    v[~sel] = -1.0  # frames outside the selection are not read
    assert X.power_law_exponent(sigma, v, sel) == pytest.approx(-1.5, abs=1e-12)


def _paper_entry():
    from vtcsuite.experiments.paper import Context

    spec = Context.make("paper", "quick").reference
    kin = spec.kinematics()
    t, R, Rd, Rdd = (np.array([k[i] for k in kin]) for i in range(4))
    sigma = np.array([spec.blur_radius_px(r) for r in R])
    entry = {"time_s": t, "range_mm": R, "range_rate_mm_s": Rd, "range_accel_mm_s2": Rdd, "blur_radius_px": sigma}
    config = {"eval_range_mm": [320.0, 780.0], "method": "causal_poly", "alt_method": "causal_window",
              "focus_distance_mm": spec.focus_distance_mm}
    return entry, config


def test_series_cues_are_exact_on_a_cubic_in_time():
    """M = (t + 5)^3: the paper's degree-6 causal fit reproduces it exactly, so M'/M = 3 / (t + 5) at every
    started frame, the ratio is that over the theoretical VTC, and the per-gain metrics (n = 3) are those of
    1 / (t + 5), M^(1/3)'s relative rate."""
    from vtcsuite.analysis.cues import vtc

    entry, config = _paper_entry()
    t, R = entry["time_s"], entry["range_mm"]
    c = X.series_cues(entry, config, (t + 5.0) ** 3, gain_exponent=3)
    v = c["vtc_measured"]
    started = np.isfinite(v)
    assert started.sum() == t.size - 6
    np.testing.assert_allclose(v[started], 3.0 / (t[started] + 5.0), rtol=1e-9)
    sel = (R >= 320.0) & (R <= 780.0)
    theory = vtc(R, entry["range_rate_mm_s"], config["focus_distance_mm"])
    assert c["metrics"]["vtc_ratio_median"] == pytest.approx(np.median(3.0 / (t[sel] + 5.0) / theory[sel]), rel=1e-9)
    assert c["metrics_per_gain"]["vtc_ratio_median"] == pytest.approx(np.median(1.0 / (t[sel] + 5.0) / theory[sel]),
                                                                      rel=1e-9)
    assert set(c["estimators"]) == {"causal_poly", "causal_window"}


def test_series_cues_exponent_on_a_power_law():
    entry, config = _paper_entry()
    sigma = entry["blur_radius_px"]
    c = X.series_cues(entry, config, 7.0 * sigma**-2.0, gain_exponent=2)
    assert c["exponent"] == pytest.approx(-2.0, abs=1e-12)
    # M'/M = -2 sigma'/sigma = 2 VTC: the ratio is 2 to the causal fit's truncation error (measured 1.4e-3)
    assert 1.99 < c["metrics"]["vtc_ratio_median"] < 2.01
    assert c["metrics_per_gain"]["vtc_ratio_median"] == pytest.approx(c["metrics"]["vtc_ratio_median"] / 2, rel=1e-14)


SPEC = {
    "name": "focus",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 16.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100", "grass"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 250.0, "step_mm": 50.0, "speed_mm_s": 50.0},
    "render": {"renderer": "reference"},
}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.render.job import render_dataset
    from vtcsuite.scenes.spec import parse_spec

    root = tmp_path_factory.mktemp("focus")
    out = {}
    for label, radiance in (("x1", 1.0), ("x4", 4.0)):
        render_dataset(parse_spec({**SPEC, "target": {**SPEC["target"], "radiance": radiance}}), root / label,
                       progress=False)
        out[label] = analyze_dataset(root / label, write=False)
    return out


@pytest.fixture(scope="module")
def ctx():
    from vtcsuite.experiments.paper import Context

    return Context.make("paper", "quick")


def test_compute_iqm_row_equals_the_pipeline_and_self_bias_is_zero(datasets, ctx):
    a = datasets["x1"]
    r = X.compute({"mitsuba": a, "reference": a}, ctx, {})
    assert X.needs(ctx) == []
    assert set(r["measures"]) == set(F.FOCUS_MEASURES) and r["eval_range_mm"] == a["config"]["eval_range_mm"]
    for tex, e in a["textures"].items():
        assert e["metrics"]["n_frames"] > 0  # the evaluation range is not empty
        row = r["measures"]["iqm"]["textures"][tex]
        np.testing.assert_allclose(row["series"]["reference"], e["iqm"], rtol=1e-12)
        for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_valid_range_mm", "n_frames"):
            want = e["metrics"][k]
            assert (row["metrics"][k] is None) if want is None else row["metrics"][k] == pytest.approx(want, rel=1e-12)
        for m in F.FOCUS_MEASURES:
            t = r["measures"][m]["textures"][tex]
            assert t["mc_bias_median"] == 0.0 and t["mc_bias_raw_median"] == 0.0 and t["mitsuba_source"] == "raw"
            assert t["exponent"] < 0  # every measure falls with the blur
    assert r["best"] in F.FOCUS_MEASURES and r["ranking"][0] == r["best"]
    errs = [r["measures"][m]["summary"]["abs_err_median"] for m in r["ranking"]]
    assert errs == sorted(errs)


def test_compute_a_gain_of_four_shows_as_bias_4_to_the_n_and_leaves_the_cue(datasets, ctx):
    """Radiance x4 against x1 (both noise-free): every measure's 'bias' is 4^n - 1 (float32 frames: 1e-5),
    except the normalised variance (4 - 1 as well: n = 1); the ratios do not move."""
    r = X.compute({"mitsuba": datasets["x4"], "reference": datasets["x1"]}, ctx, {})
    for m in F.FOCUS_MEASURES:
        for tex, t in r["measures"][m]["textures"].items():
            assert t["mc_bias_median"] == pytest.approx(4.0 ** F.GAIN_EXPONENTS[m] - 1, rel=1e-5), (m, tex)
            assert t["mitsuba_ratio_median"] == pytest.approx(t["ratio_median"], rel=1e-4, abs=1e-6), (m, tex)


def test_format_and_metrics(datasets, ctx):
    from vtcsuite.fileio import to_jsonable
    from vtcsuite.reporting import Table

    a = datasets["x1"]
    r = X.compute({"mitsuba": a, "reference": a}, ctx, {})
    blocks = X.format_result(r, ctx)
    tables = [b for b in blocks if isinstance(b, Table)]
    assert len(tables) == 2
    assert [row["measure"] for row in tables[0].rows] == list(F.FOCUS_MEASURES)
    assert [c.header for c in tables[1].columns[1:]] == list(a["textures"])
    text = " ".join(b for b in blocks if isinstance(b, str))
    assert f"**{r['best']}** tracks the VTC best" in text and f"**{r['per_gain']['best']}**" in text
    m = X.metrics(r)
    s = json.dumps(to_jsonable(m), allow_nan=False)
    assert "series" not in s and "vtc_measured" not in s
    assert m["measures"]["tenengrad"]["summary"]["gain_exponent"] == 2
