"""The navigation report: its pure pieces against independent references, its section registry, and the
numbers of the committed ``reports/navigation`` recomputed from its own data files.

Independent routes: binomial intervals against the binomial CDF (the interval's defining tail
probabilities) and closed forms at k = 0 and k = n; plan geometry against dense sampling; the
cross-world comparisons against hand-built world entries; the committed metrics against results.csv
(written from the same runs by another path, at 6 significant digits), the confusion matrices' traces,
the VTC threshold's closed-form inverse, and the Markdown page's key results and table cells.
"""

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from vtcsuite.analysis.navigation import vtc_threshold_for_clearance
from vtcsuite.analysis.navigation_metrics import (
    CLAIMED_GAIN,
    across_worlds,
    gain_through_origin,
)
from vtcsuite.analysis.plan_geometry import (
    contact_fraction,
    crossing_fraction,
    nearest_point_on_segment,
    point_segment_distance_mm,
    segment_distance_mm,
    segments_cross,
    wrap_deg,
)
from vtcsuite.analysis.stats import binomial_rate, clopper_pearson_interval, wilson_interval
from vtcsuite.experiments.navigation import WORLDS
from vtcsuite.experiments.navigation_report import (
    DEFINITION,
    SUMMARY_FIGURE,
    definition,
    key_results,
)
from vtcsuite.reporting import MAX_KEY_RESULTS, KeyResult, ReportDefinition

REPORT = Path(__file__).resolve().parents[1] / "reports" / "navigation"


# -- binomial intervals ------------------------------------------------------------------------------------
class TestBinomialIntervals:
    @pytest.mark.parametrize("k,n", [(0, 4), (1, 4), (3, 4), (4, 4), (7, 16), (0, 1), (1, 1), (37, 120)])
    @pytest.mark.parametrize("conf", [0.95, 0.9])
    def test_clopper_pearson_ends_have_the_tail_probabilities_that_define_them(self, k, n, conf):
        lo, hi = clopper_pearson_interval(k, n, confidence=conf)
        a = 1 - conf
        if k > 0:  # P(X >= k | p = lo) = alpha / 2
            assert stats.binom.sf(k - 1, n, lo) == pytest.approx(a / 2, rel=1e-7)
        else:
            assert lo == 0.0
        if k < n:  # P(X <= k | p = hi) = alpha / 2
            assert stats.binom.cdf(k, n, hi) == pytest.approx(a / 2, rel=1e-7)
        else:
            assert hi == 1.0
        assert lo <= k / n <= hi

    @pytest.mark.parametrize("n", [1, 2, 4, 10])
    def test_clopper_pearson_closed_forms_at_the_ends(self, n):
        # k = n: P(X = n | p) = p^n = alpha / 2; k = 0: (1 - p)^n = alpha / 2
        assert clopper_pearson_interval(n, n)[0] == pytest.approx(0.025 ** (1 / n), rel=1e-10)
        assert clopper_pearson_interval(0, n)[1] == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-10)

    @pytest.mark.parametrize("k,n", [(1, 4), (7, 16), (37, 120)])
    def test_wilson_ends_solve_the_score_equation(self, k, n):
        # (p_hat - p)^2 = z^2 p (1 - p) / n at both ends
        z = stats.norm.ppf(0.975)
        for p in wilson_interval(k, n):
            assert (k / n - p) ** 2 == pytest.approx(z * z * p * (1 - p) / n, rel=1e-9)

    def test_rate_record_and_refusals(self):
        r = binomial_rate(3, 4)
        assert (r["k"], r["n"], r["rate"], r["method"]) == (3, 4, 0.75, "clopper-pearson")
        assert binomial_rate(0, 0)["rate"] is None and binomial_rate(0, 0)["lo"] == 0.0
        with pytest.raises(ValueError, match="0 <= k <= n, got k = 5, n = 4"):
            binomial_rate(5, 4)
        with pytest.raises(ValueError, match="must be integers"):
            binomial_rate(1.5, 4)
        with pytest.raises(ValueError, match="interval method 'exact'"):
            binomial_rate(1, 4, method="exact")
        with pytest.raises(ValueError, match="confidence must lie in"):
            clopper_pearson_interval(1, 4, confidence=1.0)


# -- plan geometry -------------------------------------------------------------------------------------------
SEGMENTS = [((0.0, 0.0), (1000.0, 0.0), (500.0, 400.0), (500.0, -400.0)),   # crossing
            ((0.0, 0.0), (1000.0, 200.0), (0.0, 500.0), (1000.0, 500.0)),    # apart
            ((0.0, 0.0), (1000.0, 0.0), (1200.0, -300.0), (1200.0, 300.0)),  # ahead, beyond the end
            ((0.0, 0.0), (600.0, 600.0), (300.0, 500.0), (900.0, 500.0))]    # crossing obliquely


@pytest.mark.parametrize("p0,p1,a,b", SEGMENTS)
def test_nearest_point_and_distance_against_dense_sampling(p0, p1, a, b):
    s = np.linspace(0, 1, 200001)
    pts = np.asarray(a) + s[:, None] * (np.subtract(b, a))
    for p in (p0, p1, (250.0, 120.0)):
        d = np.hypot(*(pts - np.asarray(p)).T)
        assert point_segment_distance_mm(p, a, b) == pytest.approx(d.min(), abs=1e-6)
        assert np.allclose(nearest_point_on_segment(p, a, b), pts[int(np.argmin(d))], atol=0.01)


@pytest.mark.parametrize("p0,p1,a,b", SEGMENTS)
@pytest.mark.parametrize("radius", [150.0, 350.0])
def test_contact_fraction_is_the_first_sample_within_the_radius(p0, p1, a, b, radius):
    s = np.linspace(0, 1, 100001)
    d = np.array([point_segment_distance_mm(np.asarray(p0) + t * np.subtract(p1, p0), a, b) for t in s])
    inside = np.nonzero(d <= radius)[0]
    if inside.size == 0:  # no contact: the segments stay farther apart than the radius
        assert segment_distance_mm(p0, p1, a, b) > radius
        return
    assert contact_fraction(p0, p1, a, b, radius) == pytest.approx(s[inside[0]], abs=2e-5)


def test_crossing_fraction_and_crossing_test():
    # p0 -> p1 along y = 0 meets the vertical line x = 500 half-way; it touches, not crosses, a wall ending on it
    assert segments_cross((0, 0), (1000, 0), (500, 400), (500, -400))
    assert crossing_fraction((0, 0), (1000, 0), (500, 400), (500, -400)) == pytest.approx(0.5)
    assert not segments_cross((0, 0), (1000, 0), (500, 0), (500, -400))
    assert not segments_cross((0, 0), (1000, 0), (0, 500), (1000, 500))


@pytest.mark.parametrize("a", [-540.0, -180.0, -179.0, 0.0, 179.9, 180.0, 359.0, 725.0])
def test_wrap_deg_is_in_range_and_the_same_direction(a):
    w = wrap_deg(a)
    assert -180.0 <= w < 180.0
    assert math.cos(math.radians(w)) == pytest.approx(math.cos(math.radians(a)), abs=1e-12)
    assert math.sin(math.radians(w)) == pytest.approx(math.sin(math.radians(a)), abs=1e-12)


def test_gain_through_origin_is_the_least_squares_slope():
    rng = np.random.default_rng(3)
    t = rng.uniform(0.2, 2.0, 50)
    m = 0.7 * t + rng.normal(0, 0.05, 50)
    ref = np.linalg.lstsq(t[:, None], m, rcond=None)[0][0]
    assert gain_through_origin(t, m) == pytest.approx(ref, rel=1e-12)
    assert math.isnan(gain_through_origin([], []))


# -- across the worlds, on hand-built world entries ----------------------------------------------------------
def _run(collision, min_mm, acc, conf):
    return {"collision": collision, "min_clearance_mm": min_mm, "zone_accuracy": acc, "clearance_target_mm": 600.0,
            "confusion": conf, "confusion_order": ["UNDEFINED", "SAFE", "PASSING", "THREAT"]}


def _world(segments, contrast, gain, runs, missed=1, danger=3, bands=()):
    return {"segments_mm": segments, "min_contrast": contrast, "settings": {"noise_std": 0.001},
            "controllers": runs, "cue_errors": {"gain": gain, "missed": missed, "danger": danger,
                                                "by_incidence": list(bands)}}


def test_across_worlds_counts_twins_and_incidence_on_hand_built_entries():
    c1 = [[0, 0, 0, 0], [0, 50, 1, 2], [0, 1, 2, 0], [0, 3, 0, 4]]  # danger rows: PASSING + THREAT = 10, SAFE col 4
    c2 = [[0, 0, 0, 0], [0, 40, 0, 0], [0, 0, 0, 0], [0, 2, 0, 1]]  # danger 3, missed 2
    def band(lo, hi, g, n):
        return {"band_deg": [lo, hi], "gain": g, "n_gain": n}

    worlds = {
        "a": _world([[0, 1]], 1.0, 0.8, {"vtc": _run(False, 400.0, 0.9, c1), "oracle": _run(False, 450.0, 1.0, c2)},
                    bands=[band(0, 30, 1.0, 10), band(30, 60, 0.7, 9), band(60, 90, 0.1, 2)]),
        "b": _world([[0, 1]], 0.1, 0.3, {"vtc": _run(True, 120.0, 0.8, c2), "oracle": _run(False, 430.0, 1.0, c2)}),
        "c": _world([[5, 5]], 1.0, 1.1, {"vtc": _run(False, 380.0, 0.95, c1), "oracle": _run(False, 470.0, 1.0, c1)}),
    }
    a = across_worlds(worlds)
    v = a["controllers"]["vtc"]
    assert v["collided_in"] == ["b"] and (v["collision_free"]["k"], v["collision_free"]["n"]) == (2, 3)
    assert v["min_clearance_mm"] == [120.0, 400.0] and v["zone_accuracy"] == [0.8, 0.95]
    assert (v["missed"], v["danger"]) == (4 + 2 + 4, 10 + 3 + 10)
    assert a["controllers"]["oracle"]["collision_free"]["lo"] == pytest.approx(0.025 ** (1 / 3))
    assert "ttc" not in a["controllers"]
    assert a["gains"] == [["b", 0.3], ["a", 0.8], ["c", 1.1]] and a["below_claim"] == 2
    assert a["lowest_gain_contrast"] == 0.1
    assert [(t["world"], t["twin"], t["gain"], t["twin_gain"]) for t in a["contrast_twins"]] == [("b", "a", 0.3, 0.8)]
    # the band with 2 fixations is below MIN_FIXATIONS: the fall is from 0-30 to 30-60 deg
    assert [(f["world"], f["first"]["band_deg"], f["last"]["band_deg"]) for f in a["incidence_falls"]] == \
        [("a", [0, 30], [30, 60])]
    kr = key_results(a)
    assert len(kr) == 2 + 1 + 1 <= MAX_KEY_RESULTS
    assert kr[0].verdict == "collided in 1 of 3" and "no collision in 2 of 3 worlds" in kr[0].text
    assert kr[1].verdict == "collision-free" and "430-470 mm" in kr[1].text
    assert kr[2].verdict == "below the claim in 2 of 3 worlds" and "0.30 (b) to 1.10 (c)" in kr[2].text
    assert kr[3].verdict == "low contrast lowers the gain" and "gain 0.80 -> 0.30" in kr[3].text


# -- the registry --------------------------------------------------------------------------------------------
def test_definition_shows_every_section_once_and_declares_its_metrics():
    keys = [s.key for s in DEFINITION.sections]
    assert sorted(DEFINITION.order) == sorted(keys) and len(set(keys)) == len(keys)
    assert set(WORLDS) <= set(keys)
    assert DEFINITION.summary_figure == SUMMARY_FIGURE
    with_metrics = {s.key for s in DEFINITION.sections if s.metrics is not None}
    assert with_metrics == {"config", "worlds", "across", "timing"}
    # figures before tables, tables before prose, the per-world prose last and collapsed
    order = list(DEFINITION.order)
    assert order.index("figures") < order.index("worlds") < order.index("across")
    assert order[-len(WORLDS):] == list(WORLDS)
    assert all(DEFINITION.section(w).collapsed for w in WORLDS)
    sub = definition(["world_obstacle"])
    assert "world_corridor" not in sub.order and "world_obstacle" in sub.order
    # a section left out of the order is an error when the definition is made
    with pytest.raises(ValueError, match="not shown"):
        ReportDefinition(name="x", title="x", sections=DEFINITION.sections, order=tuple(order[:-1]))


# -- the committed report: numbers recomputed from its own files ------------------------------------------------
@pytest.fixture(scope="module")
def committed():
    metrics = json.loads((REPORT / "metrics.json").read_text())
    with open(REPORT / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    readme = (REPORT / "README.md").read_text()
    card = json.loads((REPORT / "report.json").read_text())
    return metrics, rows, readme, card


def _num(s):
    return math.nan if s == "" else float(s)


def test_committed_metrics_match_results_csv(committed):
    metrics, rows, _, _ = committed
    assert {(r["world"], r["controller"]) for r in rows} == {
        (w, c) for w, d in metrics["worlds"].items() for c in d["controllers"]}
    for r in rows:
        m = metrics["worlds"][r["world"]]["controllers"][r["controller"]]
        assert (r["collision"] == "True") == m["collision"]
        for k in ("min_clearance_mm", "mean_clearance_mm", "below_target_fraction", "zone_accuracy",
                  "oracle_agreement", "mean_abs_turn_error_deg", "path_length_mm", "heading_change_total_deg"):
            assert _num(r[k]) == pytest.approx(m[k], rel=1e-5, abs=1e-9), (r["world"], r["controller"], k)
        assert int(r["steps"]) == m["steps"] and int(r["heading_changes"]) == m["heading_changes"]
        conf = np.array(m["confusion"])
        assert m["zone_accuracy"] == pytest.approx(np.trace(conf) / conf.sum(), rel=1e-12)
    per = metrics["timing"]["per_world_s"]
    for w in metrics["worlds"]:
        ref = sum(_num(r["wall_time_s"]) for r in rows if r["world"] == w)
        assert per[w] == pytest.approx(ref, rel=1e-4)


def test_committed_across_worlds_recomputed_from_the_csv(committed):
    metrics, rows, _, _ = committed
    a = metrics["across"]
    for c, s in a["controllers"].items():
        mine = [r for r in rows if r["controller"] == c]
        free = sum(r["collision"] == "False" for r in mine)
        assert (s["collision_free"]["k"], s["collision_free"]["n"]) == (free, len(mine))
        lo, hi, n = s["collision_free"]["lo"], s["collision_free"]["hi"], len(mine)
        # the interval's ends by their tail probabilities (alpha / 2 = 0.025 each)
        assert lo == 0.0 if free == 0 else stats.binom.sf(free - 1, n, lo) == pytest.approx(0.025, rel=1e-7)
        assert hi == 1.0 if free == n else stats.binom.cdf(free, n, hi) == pytest.approx(0.025, rel=1e-7)
        mins = [_num(r["min_clearance_mm"]) for r in mine]
        assert s["min_clearance_mm"] == pytest.approx([min(mins), max(mins)], rel=1e-5)
    gains = sorted((d["cue_errors"]["gain"], w) for w, d in metrics["worlds"].items())
    assert [w for _, w in gains] == [w for w, _ in a["gains"]]
    assert a["below_claim"] == sum(g < CLAIMED_GAIN for g, _ in gains)


def test_committed_effective_clearance_is_the_inverse_of_the_threshold(committed):
    """D with VTC*(D) = threshold / gain, from Eq. 1 dead ahead solved as a quadratic; the page quotes it."""
    metrics, _, readme, _ = committed
    for d in metrics["worlds"].values():
        e, s = d["cue_errors"], d["settings"]
        R0, v, g = s["R0_mm"], s["cruise_speed_mm_s"], e["gain"]
        if not 0 < g < 1:
            continue
        D = 0.5 * (R0 + math.sqrt(R0 * R0 + 4 * R0 * v * g / e["threshold_per_s"]))
        assert vtc_threshold_for_clearance(D, R0, v) == pytest.approx(e["threshold_per_s"] / g, rel=1e-9)
        assert e["effective_clearance_mm"] == pytest.approx(D, rel=1e-9)
        assert f"threshold only at {D:.0f} mm instead of {s['clearance_mm']:g} mm" in readme


def test_committed_key_results_quote_the_metrics(committed):
    metrics, rows, readme, card = committed
    head = readme.split("## Key results", 1)[1].split("\n## ", 1)[0]
    bullets = [line for line in head.splitlines() if line.startswith("- ")]
    assert 1 <= len(bullets) <= MAX_KEY_RESULTS
    assert (REPORT / SUMMARY_FIGURE).is_file() and f"]({SUMMARY_FIGURE})" in head
    a = metrics["across"]
    names = {"vtc": "VTC controller", "ttc": "TTC baseline", "oracle": "oracle"}
    for c, s in a["controllers"].items():
        b = next(x for x in bullets if names[c] in x)
        free = sum(r["collision"] == "False" for r in rows if r["controller"] == c)
        n = sum(r["controller"] == c for r in rows)
        assert f"no collision in {free} of {n} worlds" in b
        lo = round(100 * s["collision_free"]["lo"])
        assert re.search(rf"collision-free rate: {lo}-100 %", b) if free == n else True
        mins = [_num(r["min_clearance_mm"]) for r in rows if r["controller"] == c]
        assert f"minimum clearance {min(mins):.0f}-{max(mins):.0f} mm" in b
        assert f"{s['missed']} of {s['danger']} danger fixations measured SAFE" in b
    (wl, gl), (wh, gh) = a["gains"][0], a["gains"][-1]
    assert any(f"{gl:.2f} ({wl}) to {gh:.2f} ({wh})" in b for b in bullets)
    t = a["contrast_twins"][0]
    assert any(f"gain {t['twin_gain']:.2f} -> {t['gain']:.2f}" in b for b in bullets)
    # the landing page's card carries the same bullets, the first as the headline
    assert card["headline"] == card["key_results"][0]
    assert [KeyResult(k["text"], k["verdict"]).to_markdown() for k in card["key_results"]] == bullets


def test_committed_results_table_cells_are_the_csv_values(committed):
    _, rows, readme, _ = committed
    for r in rows:
        line = next(x for x in readme.splitlines() if x.startswith(f"| {r['world']} | {r['controller']} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[3] == f"{_num(r['min_clearance_mm']):.0f}" and cells[4] == f"{_num(r['mean_clearance_mm']):.0f}"
        assert cells[7] == f"{100 * _num(r['zone_accuracy']):.0f} %"
