"""The stereo detection experiment (layer 5): intervals, the counting of detections and false
alarms, one tiny rendered run, and the command line's bad-spec exits.

Independent routes: the intervals against scipy's ``binomtest`` and the binomial distribution itself
(coverage summed over every outcome, and the defining tail equations of the exact interval); the
experiment's false-alarm counts against the exact probability that a Gaussian disparity error lifts a
ground pixel's triangulated height over the threshold (closed form per pixel, no linearisation); the
detection bookkeeping against a noise-free matcher (the true disparity: every window above the threshold
fires, none on flat ground).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import ndimage, stats

from vtcsuite.cli import main
from vtcsuite.analysis.stereo_geometry import ray_down_factor
from vtcsuite.analysis.stereo_statistics import binomial_rate, clopper_pearson_interval, wilson_interval
from vtcsuite.experiments.stereo_study import DetectorConfig, analyse_level, run_stereo, seed_example
from vtcsuite.scenes.stereo_spec import camera_rays, parse_stereo, stereo_truth

#: A small rig (96 x 128 px, levels 1 and 2) over the gravel, one box far taller than the threshold.
TINY = {
    "name": "tiny_stereo", "kind": "stereo",
    "rig": {"baseline_mm": 350.0, "camera_height_mm": 1500.0, "pitch_deg": 22.0, "fov_deg": 40.0,
            "rows_px": 96, "cols_px": 128, "levels": [1, 2]},
    "ground": {"texture": "gravel", "texel_mm": 1.0},
    "obstacles": [{"distance_mm": 4000.0, "lateral_mm": 0.0, "height_mm": 600.0, "width_mm": 800.0,
                   "depth_mm": 300.0, "texture": "brick"}],
    "noise": {"sigma_dn": 0.005},
    "render": {"spp": 4, "seed": 0, "realisations": 3},
    "detector": {"threshold_mm": 200.0, "window_px": 1, "region_fraction": 0.1, "lookahead_mm": 8400.0},
}
#: The detector of the counting tests: 1 px windows (as the seed's fitted assumptions), threshold 200 mm.
DETECTOR = DetectorConfig(threshold_mm=200.0, window_px=1, region_fraction=0.1)


@pytest.fixture(scope="module")
def tiny():
    return parse_stereo(TINY)


# -- intervals --------------------------------------------------------------------------------------
CASES = [(0, 1), (1, 1), (0, 5), (3, 5), (5, 5), (7, 40), (1, 850), (849, 850), (12, 13)]


@pytest.mark.parametrize("k, n", CASES)
def test_intervals_match_scipy(k, n):
    r = stats.binomtest(k, n)
    exact, wilson = r.proportion_ci(0.95, method="exact"), r.proportion_ci(0.95, method="wilson")
    assert clopper_pearson_interval(k, n) == pytest.approx((exact.low, exact.high), abs=1e-9)
    assert wilson_interval(k, n) == pytest.approx((wilson.low, wilson.high), abs=1e-12)


@pytest.mark.parametrize("k, n", [(1, 5), (3, 5), (7, 40), (39, 40)])
def test_clopper_pearson_solves_its_tail_equations(k, n):
    """The exact interval's ends are where the observed count becomes a 2.5 % tail."""
    lo, hi = clopper_pearson_interval(k, n)
    assert stats.binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-7)  # P(X >= k | lo)
    assert stats.binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-7)     # P(X <= k | hi)


@pytest.mark.parametrize("n", [4, 8, 30])
def test_coverage_by_brute_force(n):
    """Coverage summed over all n + 1 outcomes: Clopper-Pearson never below 95 %; Wilson near it on average."""
    ks = np.arange(n + 1)
    cp = np.array([clopper_pearson_interval(int(k), n) for k in ks])
    wi = np.array([wilson_interval(int(k), n) for k in ks])
    p = np.linspace(0.005, 0.995, 397)
    pmf = stats.binom.pmf(ks[None, :], n, p[:, None])
    cover_cp = (pmf * ((cp[:, 0] <= p[:, None]) & (p[:, None] <= cp[:, 1]))).sum(axis=1)
    cover_wi = (pmf * ((wi[:, 0] <= p[:, None]) & (p[:, None] <= wi[:, 1]))).sum(axis=1)
    assert cover_cp.min() >= 0.95 - 1e-9
    assert cover_cp.mean() < 0.995  # not trivially wide
    assert 0.92 < cover_wi[(p > 0.1) & (p < 0.9)].mean() < 0.97


def test_rate_and_bad_counts():
    r = binomial_rate(3, 4)
    assert (r["k"], r["n"], r["rate"]) == (3, 4, 0.75) and r["lo"] < 0.75 < r["hi"]
    assert binomial_rate(0, 0)["rate"] is None
    for k, n in [(5, 4), (-1, 4), (1.5, 4)]:
        with pytest.raises(ValueError, match="k = "):
            binomial_rate(k, n)
    with pytest.raises(ValueError, match="interval method"):
        binomial_rate(1, 2, method="bayes")


# -- geometry -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("level", [1, 2])
def test_ray_factor_is_the_truths_ray(tiny, level):
    """The downward ray component of a reduced pixel (REDUCE's principal point) against S2's rays and truth."""
    rows, cols = tiny.level_shape(level)
    g = ray_down_factor(rows, cols, tiny.focal_length_px(level), tiny.pitch_deg, level=level)
    assert g == pytest.approx(camera_rays(tiny, level)[1][..., 1], abs=1e-12)
    t = stereo_truth(tiny, level)
    ground = t["obstacle_id"] == -1
    assert (tiny.camera_height_mm - t["depth_mm"] * g)[ground] == pytest.approx(0.0, abs=1e-6)


# -- counting detections and false alarms (no rendering: a matcher that returns truth + noise) ----------
def _truth_matcher(spec, level, sigma_px, seed=1):
    d = stereo_truth(spec, level)["disparity_px"]
    rng = np.random.default_rng(seed)

    def match(left, right, *, max_disparity_px):
        return d + (rng.standard_normal(d.shape) * sigma_px if sigma_px else 0.0)
    return match, d


def _pairs(spec, level, n):
    shape = spec.level_shape(level)
    return [(np.zeros(shape, np.float32), np.zeros(shape, np.float32))] * n


def test_noise_free_matcher_detects_the_tall_box_and_never_false_alarms(tiny):
    """With the true disparity every window above the threshold fires and no flat-ground window does. (On
    rendered pairs a zero sensor noise does not give zero false alarms: the matchers' own errors, gross
    mismatches in the foreshortened far field, remain; the rendered run below measures them.)"""
    level = 1
    match, _ = _truth_matcher(tiny, level, 0.0)
    res, _ = analyse_level(tiny, level, _pairs(tiny, level, 4), matchers={"truth": match}, detector=DETECTOR)
    r = res["matchers"]["truth"]
    ob = r["obstacles"][0]
    assert ob["window_true_height_max_mm"] > 2 * DETECTOR.threshold_mm  # "much taller than the threshold"
    assert (ob["detected"]["k"], ob["detected"]["n"]) == (4, 4)
    fa = r["false_alarms"]
    assert fa["fires"] == 0 and fa["trials"] == 4 * fa["windows_per_realisation"] > 0
    assert fa["rate"]["hi"] == pytest.approx(1 - 0.025 ** (1 / fa["trials"]))  # exact bound for k = 0
    assert r["disparity"]["sigma_d_mode_px"] is None or r["disparity"]["sigma_d_mode_px"] == 0


def test_false_alarm_count_against_the_exact_gaussian_probability(tiny):
    """A ground pixel fires when H - g f B / (d + e) > t, i.e. e > f B g / (H - t) - d: with Gaussian e the
    expected count is a sum of exact tails; the measured count must agree within binomial scatter."""
    level, n_real, sigma = 2, 6, 0.6
    match, d = _truth_matcher(tiny, level, sigma, seed=7)
    res, arrays = analyse_level(tiny, level, _pairs(tiny, level, n_real), matchers={"truth+noise": match},
                                detector=DETECTOR)
    fa = res["matchers"]["truth+noise"]["false_alarms"]
    # the same ground windows the experiment counts: ground pixels, analysed, outside the obstacle's zone
    t = stereo_truth(tiny, level)
    g = camera_rays(tiny, level)[1][..., 1]
    fB = tiny.focal_length_px(level) * tiny.baseline_mm
    H, thr = tiny.camera_height_mm, DETECTOR.threshold_mm
    m = res["zone_margin_px"]
    zone = ndimage.binary_dilation(t["obstacle_id"] == 0, structure=np.ones((2 * m + 1, 2 * m + 1), bool))
    ground = (t["obstacle_id"] == -1) & arrays["analysed"] & ~zone
    assert int(ground.sum()) == fa["windows_per_realisation"]
    p = stats.norm.sf((fB * g[ground] / (H - thr) - d[ground]) / sigma)
    expected, var = n_real * p.sum(), n_real * (p * (1 - p)).sum()
    assert expected > 20  # a test that can fail
    assert abs(fa["fires"] - expected) < 4 * math.sqrt(var)
    # a pixel with d + e <= 0 has no range: not a trial; expected number n_real sum Phi(-d / sigma)
    q = stats.norm.cdf(-d[ground] / sigma)
    lost = n_real * ground.sum() - fa["trials"]
    assert abs(lost - n_real * q.sum()) < 4 * math.sqrt(n_real * (q * (1 - q)).sum()) + 1
    # the distance bins partition the windows and the fires
    assert sum(b["windows"] for b in fa["by_distance"]) == fa["windows_per_realisation"]
    assert sum(b["fires"] for b in fa["by_distance"]) == fa["fires"]


# -- one tiny rendered run -------------------------------------------------------------------------------
def test_run_writes_consistent_results(tiny, tmp_path):
    r = run_stereo(tiny, tmp_path / "run", matchers=("sgbm",), progress=False, in_process=True)
    doc = json.loads((tmp_path / "run" / "results.json").read_text())
    assert [lv["level"] for lv in doc["levels"]] == [1, 2]
    for name in r["figures"]:
        assert (tmp_path / "run" / name).stat().st_size > 1000
    for lv in doc["levels"]:
        assert lv["realisations"] == 3
        assert lv["truth_check"]["height_from_depth_max_abs_err_mm"] < 1e-6
        x = lv["matchers"]["sgbm"]
        fa = x["false_alarms"]
        assert fa["trials"] == sum(fa["trials_per_realisation"]) <= 3 * fa["windows_per_realisation"]
        assert fa["fires"] == sum(fa["fires_per_realisation"]) == fa["rate"]["k"] <= fa["trials"]
        assert fa["expected_fa"] == pytest.approx(fa["n_windows"] * fa["fires"] / fa["trials"])
        assert sum(b["fires"] for b in fa["by_distance"]) == fa["fires"]
        for ob in x["obstacles"]:
            assert ob["detected"]["n"] == 3 and 0 <= ob["detected"]["k"] <= ob["detected_in_zone"]["k"] <= 3
        d = x["disparity"]
        assert sum(d["histogram"]["counts"]) + d["histogram"]["overflow"] == d["n_pixels"]
        assert 0 < d["sigma_d_mode_px"] < 5
    tall = doc["levels"][0]["matchers"]["sgbm"]["obstacles"][0]  # 600 mm at 4 m, three times the threshold
    assert tall["detected"]["k"] == 3
    ex = doc["seed_example"]
    assert set(ex["levels"]) == {"1", "2"} and ex["lookahead_mm"] == 8400.0


# -- the command line: a bad stereo spec exits 2 with its message -------------------------------------
def _toml(d: dict) -> str:
    """A TOML text of a stereo spec dict (tables, one array of tables, scalars and lists)."""
    def v(x):
        return json.dumps(x) if not isinstance(x, bool) else str(x).lower()
    lines = [f"{k} = {v(x)}" for k, x in d.items() if not isinstance(x, (dict, list))]
    for k, x in d.items():
        if isinstance(x, dict):
            lines += [f"[{k}]"] + [f"{a} = {v(b)}" for a, b in x.items()]
        elif isinstance(x, list):
            for item in x:
                lines += [f"[[{k}]]"] + [f"{a} = {v(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


BAD = [
    ("zero baseline", ("rig", "baseline_mm", 0.0), "rig.baseline_mm"),
    ("obstacle below the ground", ("obstacles", "elevation_mm", -100.0), "obstacles[0].elevation_mm"),
    ("camera under the ground", ("rig", "camera_height_mm", -1500.0), "rig.camera_height_mm"),
    ("not a pyramid level", ("rig", "levels", [1, 6]), "rig.levels"),
]


@pytest.mark.parametrize("what, change, key", BAD, ids=[b[0] for b in BAD])
def test_bad_stereo_spec_exits_2_naming_the_key(tmp_path, capsys, what, change, key):
    d = json.loads(json.dumps(TINY))
    table, field, value = change
    if table == "obstacles":
        d["obstacles"][0][field] = value
    else:
        d[table][field] = value
    path = tmp_path / "bad.toml"
    path.write_text(_toml(d))
    out = tmp_path / "out"
    assert main(["stereo", str(path), "--out", str(out), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1  # one line, no traceback or warnings
    assert lines[0].startswith("vtcsuite stereo: error: ") and key in lines[0] and str(path) in lines[0]
    assert not out.exists()


def test_cli_option_errors(tmp_path, capsys):
    for n in ("1", "2"):  # the modal sample std needs 3
        assert main(["stereo", "stereo_gravel", "--out", str(tmp_path / "o"), "--realisations", n]) == 2
        err = capsys.readouterr().err
        assert "--realisations" in err and f"got '{n}'" in err and ">= 3" in err and "mode" in err
    assert main(["stereo", "stereo_gravel", "--out", str(tmp_path / "o"), "--matcher", "nope"]) == 2
    assert "--matcher" in capsys.readouterr().err


# -- the detector comes from the spec's [detector] table ------------------------------------------------
def test_detector_is_read_from_the_spec():
    """DetectorConfig.from_spec: the table's threshold, window, region and look-ahead; the kinematic form's
    look-ahead is v t + v^2 / (2 a) (computed here by hand); a spec without the table is refused."""
    d = DetectorConfig.from_spec(parse_stereo(TINY))
    assert (d.threshold_mm, d.window_px, d.region_fraction, d.lookahead_mm) == (200.0, 1, 0.1, 8400.0)
    assert d.band_mm == pytest.approx((0.9 * 8400.0, 1.1 * 8400.0))
    v, t, a = 2000.0, 1.5, 3000.0
    kin = {"threshold_mm": 250.0, "window_px": 2, "region_fraction": 0.2, "speed_mm_s": v, "reaction_time_s": t,
           "deceleration_mm_s2": a, "lookahead_band": 0.2}
    d2 = DetectorConfig.from_spec(parse_stereo({**TINY, "detector": kin}))
    assert d2.lookahead_mm == pytest.approx(v * t + v * v / (2 * a))
    assert d2.band_mm == pytest.approx((0.8 * d2.lookahead_mm, 1.2 * d2.lookahead_mm))
    assert d2.n_windows(48, 64) == pytest.approx(0.2 * 48 * 64 / 4)
    with pytest.raises(ValueError, match=r"no \[detector\] table"):
        DetectorConfig.from_spec(parse_stereo({k: v for k, v in TINY.items() if k != "detector"}))


def test_another_threshold_and_lookahead_change_the_band_and_the_counts():
    """Two specs that differ only in [detector] (threshold 200 -> 300 mm, look-ahead 8.4 -> 5 m): the
    seed-example band moves to the new look-ahead (its windows all within 10 % of it, by the truth's
    distance), the seed example is evaluated there, and the false alarms of the same noisy disparities
    follow the exact Gaussian probability of each threshold."""
    level, n_real, sigma = 2, 6, 0.6
    out = {}
    for thr, ahead in ((200.0, 8400.0), (300.0, 5000.0)):
        spec = parse_stereo({**TINY, "detector": {**TINY["detector"], "threshold_mm": thr, "lookahead_mm": ahead}})
        det = DetectorConfig.from_spec(spec)
        match, d = _truth_matcher(spec, level, sigma, seed=7)  # the same disparities for both specs
        res, arrays = analyse_level(spec, level, _pairs(spec, level, n_real), matchers={"m": match}, detector=det)
        fa = res["matchers"]["m"]["false_alarms"]
        band = fa["seed_band"]
        assert (band["distance_lo_mm"], band["distance_hi_mm"]) == pytest.approx((0.9 * ahead, 1.1 * ahead))
        assert 0.9 * ahead <= band["distance_mm"] <= 1.1 * ahead and band["windows"] > 0
        # the exact expectation of the fires over all flat-ground windows at this threshold
        t = stereo_truth(spec, level)
        g = camera_rays(spec, level)[1][..., 1]
        fB = spec.focal_length_px(level) * spec.baseline_mm
        m = res["zone_margin_px"]
        zone = ndimage.binary_dilation(t["obstacle_id"] == 0, structure=np.ones((2 * m + 1, 2 * m + 1), bool))
        ground = (t["obstacle_id"] == -1) & arrays["analysed"] & ~zone
        p = stats.norm.sf((fB * g[ground] / (spec.camera_height_mm - thr) - d[ground]) / sigma)
        expected, var = n_real * p.sum(), n_real * (p * (1 - p)).sum()
        assert abs(fa["fires"] - expected) < 4 * math.sqrt(var)
        ex = seed_example(spec, [res], det)
        assert ex["lookahead_mm"] == ahead and ex["band_mm"] == pytest.approx([0.9 * ahead, 1.1 * ahead])
        out[thr] = (fa["fires"], expected, var, band["windows"])
    (f2, e2, v2, _), (f3, e3, v3, _) = out[200.0], out[300.0]
    assert e2 - e3 > 4 * math.sqrt(v2 + v3) and f3 < f2  # a higher threshold: fewer false alarms, as predicted
