"""The IQM-against-blur exponent (analysis/exponent.py) and its experiment (experiments/exponent.py).

Closed forms: exact power laws, a broken power law, Gaussian noise on log IQM (the OLS standard
error against the spread of many simulated draws), Student-t intervals (scipy's own, and their
coverage over many simulated sets of realisations). The experiment is tested as the main job's
experiments are (tests/test_experiments.py): on synthetic analyses with known exponents.
"""

import numpy as np
import pytest
from scipy import stats

from vtcsuite.analysis.exponent import fit_exponent, local_exponent, realisation_interval
from vtcsuite.experiments import exponent as X
from vtcsuite.experiments import paper as P
from vtcsuite.reporting import Table

SIGMA = np.linspace(3.0, 15.0, 35)  # px, the blur radii of a quick-profile path


class TestFitExponent:
    @pytest.mark.parametrize("s", [0.3, 1.0, 2.7])
    @pytest.mark.parametrize("A", [1e-3, 0.5, 40.0])
    def test_exact_power_law(self, s, A):
        f = fit_exponent(SIGMA, A * SIGMA**-s)
        assert f.s == pytest.approx(s, abs=1e-12)
        assert f.log_amplitude == pytest.approx(np.log(A), abs=1e-11)
        assert f.stderr < 1e-12 and f.rms_residual < 1e-12 and f.n_frames == SIGMA.size

    def test_sign_convention_and_signed_blur(self):
        """An IQM that falls with the blur has s > 0; the blur is used by magnitude (Eq. A4 is signed)."""
        assert fit_exponent(SIGMA, SIGMA**-1.5).s == pytest.approx(1.5, abs=1e-12)
        assert fit_exponent(SIGMA, SIGMA**0.5).s == pytest.approx(-0.5, abs=1e-12)
        assert fit_exponent(-SIGMA, SIGMA**-1.5).s == pytest.approx(1.5, abs=1e-12)

    def test_mask_selects_frames(self):
        """Outside the mask the series is no power law at all; inside it is one."""
        q = SIGMA**-2.0
        q[:10] = 7.0
        m = np.arange(SIGMA.size) >= 10
        f = fit_exponent(SIGMA, q, mask=m)
        assert f.s == pytest.approx(2.0, abs=1e-12) and f.n_frames == m.sum()
        assert abs(fit_exponent(SIGMA, q).s - 2.0) > 0.1

    def test_unusable_frames_are_left_out(self):
        q = SIGMA**-1.2
        q[[0, 5]] = np.nan, 0.0
        f = fit_exponent(SIGMA, q)
        assert f.s == pytest.approx(1.2, abs=1e-12) and f.n_frames == SIGMA.size - 2

    def test_too_few_frames_give_nan(self):
        assert np.isnan(fit_exponent([2.0], [1.0]).s)
        two = fit_exponent([2.0, 4.0], [1.0, 0.25])
        assert two.s == pytest.approx(2.0) and np.isnan(two.stderr)
        assert np.isnan(fit_exponent([3.0, 3.0, 3.0], [1.0, 2.0, 3.0]).s)  # the blur does not vary

    @pytest.mark.parametrize("args, match", [
        (([[1.0, 2.0]], [1.0, 2.0]), "1-D"),
        (([1.0, 2.0, 3.0], [1.0, 2.0]), "same length"),
    ])
    def test_bad_shapes(self, args, match):
        with pytest.raises(ValueError, match=match):
            fit_exponent(*args)

    def test_bad_mask(self):
        with pytest.raises(ValueError, match="length 3"):
            fit_exponent([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], mask=[True, False])
        with pytest.raises(ValueError, match="boolean"):
            fit_exponent([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], mask=np.array([1, 0, 1]))

    def test_standard_error_matches_the_spread_of_simulated_draws(self):
        """log IQM = log A - s log sigma + N(0, e^2): over M draws, the RMS of the reported standard
        errors equals the standard deviation of the fitted s. Both are estimated from M = 4000 draws:
        the relative sampling error of each is about 1/sqrt(2 M) = 1.1 %, so 5 % is over 3 sigma
        of their difference. The theoretical value e / sqrt(Sxx) is checked the same way."""
        rng = np.random.default_rng(7)
        M, s, e = 4000, 1.3, 0.05
        x = np.log(SIGMA)
        draws = np.exp(np.log(2.0) - s * x + e * rng.standard_normal((M, x.size)))
        fits = [fit_exponent(SIGMA, d) for d in draws]
        shat = np.array([f.s for f in fits])
        se = np.array([f.stderr for f in fits])
        exact = e / np.sqrt(np.sum((x - x.mean()) ** 2))
        assert np.sqrt(np.mean(se**2)) == pytest.approx(np.std(shat, ddof=1), rel=0.05)
        assert np.std(shat, ddof=1) == pytest.approx(exact, rel=0.05)
        assert np.mean(shat) == pytest.approx(s, abs=4 * exact / np.sqrt(M))  # unbiased


class TestLocalExponent:
    def test_exact_power_law_everywhere_but_the_ends(self):
        loc = local_exponent(SIGMA, 3.0 * SIGMA**-0.8, window=5)
        assert np.all(np.isnan(loc[:2])) and np.all(np.isnan(loc[-2:]))
        np.testing.assert_allclose(loc[2:-2], 0.8, atol=1e-12)

    @pytest.mark.parametrize("window", [3, 5, 7])
    def test_broken_power_law_follows_each_branch(self, window):
        """IQM = sigma^-s1 below the break sigma_b, continuous sigma_b^(s2-s1) sigma^-s2 above it: the
        local exponent is s1 (s2) wherever the whole window lies below (above) the break, and in
        between for the windows that straddle it."""
        s1, s2, sb = 0.5, 2.2, 8.0
        q = np.where(SIGMA <= sb, SIGMA**-s1, sb ** (s2 - s1) * SIGMA**-s2)
        loc = local_exponent(SIGMA, q, window=window)
        h = window // 2
        idx = np.arange(SIGMA.size)
        lo_edge = np.clip(idx - h, 0, None)
        hi_edge = np.clip(idx + h, None, SIGMA.size - 1)
        inner = (idx >= h) & (idx < SIGMA.size - h)
        below = inner & (SIGMA[hi_edge] <= sb)
        above = inner & (SIGMA[lo_edge] >= sb)
        assert below.sum() >= 5 and above.sum() >= 5
        np.testing.assert_allclose(loc[below], s1, atol=1e-12)
        np.testing.assert_allclose(loc[above], s2, atol=1e-12)
        mid = inner & ~below & ~above
        assert np.all((loc[mid] > s1) & (loc[mid] < s2))

    def test_matches_fit_exponent_on_each_window(self):
        rng = np.random.default_rng(3)
        q = SIGMA**-1.1 * np.exp(0.1 * rng.standard_normal(SIGMA.size))
        loc = local_exponent(SIGMA, q, window=7)
        for i in range(3, SIGMA.size - 3):
            assert loc[i] == pytest.approx(fit_exponent(SIGMA[i - 3:i + 4], q[i - 3:i + 4]).s, abs=1e-12)

    def test_a_bad_frame_blanks_its_windows_only(self):
        q = SIGMA**-1.0
        q[10] = np.nan
        loc = local_exponent(SIGMA, q, window=5)
        assert np.all(np.isnan(loc[8:13]))
        np.testing.assert_allclose(loc[2:8], 1.0, atol=1e-12)
        np.testing.assert_allclose(loc[13:-2], 1.0, atol=1e-12)

    def test_short_series_and_bad_windows(self):
        assert np.all(np.isnan(local_exponent([1.0, 2.0], [1.0, 0.5], window=3)))
        for w in (4, 1, 2.0, True):
            with pytest.raises(ValueError, match="window"):
                local_exponent(SIGMA, SIGMA, window=w)


class TestRealisationInterval:
    def test_against_scipy(self):
        v = np.array([2.15, 2.23, 2.18, 2.20])
        r = realisation_interval(v)
        lo, hi = stats.t.interval(0.95, v.size - 1, loc=v.mean(), scale=stats.sem(v))
        assert (r.lo, r.hi) == pytest.approx((lo, hi), abs=1e-12)
        assert r.mean == pytest.approx(v.mean()) and r.std == pytest.approx(np.std(v, ddof=1)) and r.n == 4
        assert r.half_width == pytest.approx((hi - lo) / 2)
        assert r.contains(2.19) and not r.contains(1.0)

    def test_coverage_over_many_simulated_sets(self):
        """For normal realisations the 95 % interval covers the true mean in 95 % of sets: over 4000
        sets the binomial standard error is 0.34 %, so 1.5 % is over 4 of them."""
        rng = np.random.default_rng(11)
        for n in (2, 4, 8):
            cover = np.mean([realisation_interval(1.7 + 0.05 * rng.standard_normal(n)).contains(1.7)
                             for _ in range(4000)])
            assert cover == pytest.approx(0.95, abs=0.015), n

    def test_nan_values_and_small_n(self):
        r = realisation_interval([1.0, np.nan, 3.0])
        assert r.n == 2 and r.mean == 2.0
        one = realisation_interval([1.5])
        assert one.n == 1 and one.mean == 1.5 and np.isnan(one.half_width) and not one.contains(1.5)
        assert realisation_interval([]).n == 0

    def test_bad_input(self):
        with pytest.raises(ValueError, match="1-D"):
            realisation_interval(np.ones((2, 2)))
        with pytest.raises(ValueError, match="level"):
            realisation_interval([1.0, 2.0], level=95)


# -- the experiment -------------------------------------------------------------------------------------------
R_MM = np.linspace(900.0, 220.0, 35)
EV = [320.0, 780.0]


@pytest.fixture(scope="module")
def ctx():
    return P.Context.make("paper", "quick")


def _sigma(ctx):
    return np.array([float(ctx.reference.blur_radius_px(R)) for R in R_MM])


def _entry(sigma, s, *, A=0.3, ratio=1.0, beta=1.0, garbage_outside=True, link=None):
    """A texture entry whose IQM is A sigma^-s inside the evaluation range and nonsense outside it."""
    q = A * sigma**-s
    inside = (R_MM >= EV[0]) & (R_MM <= EV[1])
    if garbage_outside:
        q = np.where(inside, q, 5.0 + np.arange(R_MM.size))
    e = {"beta": beta, "range_mm": R_MM, "blur_radius_px": sigma, "iqm": q, "metrics": {"vtc_ratio_median": ratio}}
    if link is not None:
        e["link_expected"] = link
    return e


def _analyses(ctx, s_by_tex, ratios=None):
    """Synthetic analyses of every realisation: ``s_by_tex[tex][k]`` the exponent of realisation k."""
    sig = _sigma(ctx)
    n = X.ExponentConfig().n_realisations
    out = {}
    for k, lab in enumerate(X.realisation_labels(n)):
        tex = {t: _entry(sig, s[k], ratio=(ratios or {}).get(t, [1.0] * n)[k]) for t, s in s_by_tex.items()}
        out[lab] = {"config": {"eval_range_mm": EV}, "textures": tex}
    return out


def test_needs_are_reference_datasets_at_distinct_offsets(ctx):
    needs = X.needs(ctx)
    n = X.ExponentConfig().n_realisations
    assert [nd.label for nd in needs] == [f"exponent_offset{k}" for k in range(1, n)]
    offs = X.realisation_offsets_mm(ctx.reference, n)
    assert offs[0] == (0.0, 0.0) and len(set(offs)) == n
    base = ctx.reference.data
    for nd, off in zip(needs, offs[1:]):
        d = nd.spec.data
        assert d["render"]["renderer"] == "reference" and d["target"]["textures"] == base["target"]["textures"]
        assert list(d["target"]["offset_mm"]) == list(off)
        # nothing else changes
        d2 = {k: dict(v) if isinstance(v, dict) else v for k, v in d.items()}
        d2["target"]["offset_mm"] = base["target"]["offset_mm"]
        assert d2 == base
    # the offsets spread over the smallest non-periodic image (the photographs' 512 texels), not beyond it
    side = 512 * ctx.reference.texel["texel_mm"]
    span = np.ptp(np.array(offs), axis=0)
    assert np.all(span <= 0.8 * side + 0.1) and np.all(span >= 0.2 * side)
    # the main job's plan accepts them beside its own datasets
    assert X.SECTION in P.EXPERIMENTS
    plan = P.plan(P.EXPERIMENTS, ctx)
    assert {nd.label for nd in needs} <= {nd.label for nd in plan}


def test_offsets_refuse_a_bad_count(ctx):
    for n in (0, 2.0, True):
        with pytest.raises(ValueError, match="n_realisations"):
            X.realisation_offsets_mm(ctx.reference, n)


def test_compute_recovers_known_exponents_over_the_evaluation_frames(ctx):
    n = X.ExponentConfig().n_realisations
    s_true = {"a": 1.0 + 0.02 * (np.arange(n) - 0.3 * n), "b": 2.2 + 0.05 * np.sin(np.arange(n))}
    ratios = {"a": [0.6, 1.4, 0.9, 1.1, 1.0, 0.8, 1.2, 1.3][:n]}
    r = X.compute(_analyses(ctx, s_true, ratios), ctx, {})
    assert r["labels"][0] == "reference" and r["n_realisations"] == n
    for t, s in s_true.items():
        e = r["textures"][t]
        assert e["s_reference"] == pytest.approx(s[0], abs=1e-12)
        assert e["s_reference_stderr"] < 1e-12
        np.testing.assert_allclose(e["s_realisations"], s, atol=1e-12)
        iv = realisation_interval(s)
        assert e["s"]["mean"] == pytest.approx(s.mean(), abs=1e-12) and e["s"]["n"] == n
        assert (e["s"]["lo"], e["s"]["hi"]) == pytest.approx((iv.lo, iv.hi), abs=1e-12)
        assert e["s"]["lo"] <= s.mean() <= e["s"]["hi"]
        assert e["implied_ratio"] == pytest.approx(s.mean()) and e["s_minus_1"] == pytest.approx(s.mean() - 1)
        inside = (R_MM >= EV[0]) & (R_MM <= EV[1])
        assert e["n_frames"] == inside.sum() and e["local"]["used"] == inside.tolist()
        assert e["fit_range_mm"] == [R_MM[inside].min(), R_MM[inside].max()]
        assert e["claim_within_interval"] is bool(iv.lo <= 1.0 <= iv.hi)
    assert r["textures"]["a"]["claim_within_interval"] is True  # s spreads on both sides of 1
    assert r["textures"]["b"]["claim_within_interval"] is False
    assert r["textures"]["a"]["ratio_median_reference"] == 0.6
    assert r["textures"]["a"]["ratio_median"]["std"] == pytest.approx(np.std(ratios["a"], ddof=1))


def test_local_exponent_band_inside_the_range(ctx):
    n = X.ExponentConfig().n_realisations
    s = np.linspace(1.5, 1.8, n)
    r = X.compute(_analyses(ctx, {"a": s}), ctx, {})["textures"]["a"]["local"]
    R = np.array(r["range_mm"])
    w = X.ExponentConfig().window // 2
    idx = np.arange(R.size)
    inside = (R >= EV[0]) & (R <= EV[1])
    deep = np.array([inside[max(0, i - w):i + w + 1].all() and w <= i < R.size - w for i in idx])
    np.testing.assert_allclose(np.array(r["mean"])[deep], s.mean(), atol=1e-12)
    np.testing.assert_allclose(np.array(r["min"])[deep], s.min(), atol=1e-12)
    np.testing.assert_allclose(np.array(r["max"])[deep], s.max(), atol=1e-12)
    assert np.all(np.isnan(np.array(r["mean"])[:w]))


def test_link_expected_flag_replaces_the_range(ctx):
    """Where the analysis marks frames (link_expected), those frames are the fit's, not the range's."""
    sig = _sigma(ctx)
    link = (R_MM >= 500.0) & (R_MM <= 700.0)
    q = np.where(link, 0.3 * sig**-1.7, 0.3 * sig**-0.4)  # another exponent over the rest of the range
    e = {"range_mm": R_MM, "blur_radius_px": sig, "iqm": q, "link_expected": link}
    np.testing.assert_array_equal(X.frames_used(e, {"eval_range_mm": EV}), link)
    assert fit_exponent(sig, q, mask=X.frames_used(e, {"eval_range_mm": EV})).s == pytest.approx(1.7, abs=1e-12)
    del e["link_expected"]
    assert X.frames_used(e, {"eval_range_mm": EV}).sum() == ((R_MM >= EV[0]) & (R_MM <= EV[1])).sum()
    assert not X.frames_used(e, {"eval_range_mm": None}).any()


def test_compute_names_missing_realisations(ctx):
    a = _analyses(ctx, {"a": [1.0] * X.ExponentConfig().n_realisations})
    del a["exponent_offset1"]
    with pytest.raises(ValueError, match="exponent_offset1"):
        X.compute(a, ctx, {})


def test_format_metrics_and_figure(ctx, tmp_path):
    n = X.ExponentConfig().n_realisations
    r = X.compute(_analyses(ctx, {"a": 1.0 + 0.02 * (np.arange(n) - 0.5 * (n - 1)), "b": np.full(n, 2.0)}), ctx, {})
    blocks = X.format(r, ctx)
    tables = [b for b in blocks if isinstance(b, Table)]
    assert len(tables) == 1
    md = "\n".join(tables[0].to_markdown())
    assert "| a |" in md and "| yes |" in md and "| no |" in md  # b: s = 2 exactly, the interval is [2, 2]
    assert any(getattr(b, "path", None) == X.FIGURE for b in blocks)
    m = X.metrics(r)
    assert "local" not in m["textures"]["a"] and m["textures"]["a"]["s"] == r["textures"]["a"]["s"]
    png = X.figures(r, ctx, tmp_path)
    assert png == tmp_path / X.FIGURE and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_end_to_end_on_tiny_reference_renders(ctx, tmp_path):
    """needs -> render -> analyse -> compute on a tiny reference dataset (2 realisations, 8 frames, 96 px):
    the offset datasets show other patches (another IQM series), and the base's s is the fit of its own
    analysis."""
    from types import SimpleNamespace

    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.render.job import render_dataset

    ref = ctx.reference.with_overrides(resolution=96, step_mm=100.0, textures=["noise_b100"])
    small = P.Context(ctx.mitsuba, ref, SimpleNamespace(exponent=X.ExponentConfig(n_realisations=2)))
    needs = X.needs(small)
    assert [n.label for n in needs] == ["exponent_offset1"]
    analyses = {}
    for label, spec in [("reference", ref)] + [(n.label, n.spec) for n in needs]:
        render_dataset(spec, tmp_path / label, progress=False)
        analyses[label] = analyze_dataset(tmp_path / label, alt_method=None, write=False)
    r = X.compute(analyses, small, {})["textures"]["noise_b100"]
    q0 = analyses["reference"]["textures"]["noise_b100"]["iqm"]
    q1 = analyses["exponent_offset1"]["textures"]["noise_b100"]["iqm"]
    assert np.max(np.abs(q1 / q0 - 1)) > 1e-3  # another patch of the texture
    e0 = analyses["reference"]["textures"]["noise_b100"]
    direct = fit_exponent(e0["blur_radius_px"], e0["iqm"], mask=X.frames_used(e0, analyses["reference"]["config"]))
    assert r["s_reference"] == direct.s and r["s"]["n"] == 2 and r["n_frames"] == direct.n_frames >= 3
    assert all(0 < s < 5 for s in r["s_realisations"])
