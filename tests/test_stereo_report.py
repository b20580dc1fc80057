"""The stereo report (``reports/stereo``): its registry of sections, the committed numbers recomputed from
the committed ``results.json`` by independent routes, the key results against ``metrics.json``, and a
section added by a newcomer.

Independent routes: binomial intervals from scipy's ``binomtest`` (not the suite's own interval code); the
range-noise law ``sigma_Z = Z^2 sigma_d / (f B)`` with ``f`` from the field of view written out here; the
expected false-alarm count as the window count times the pooled rate ``k / n``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest
from scipy import stats

from vtcsuite.experiments.stereo_report import (
    DEFINITION,
    ORDER,
    PROFILES,
    SECTIONS,
    StereoContext,
    StereoInputs,
    stereo_definition,
)
from vtcsuite.experiments.stereo_text import NEAR_FIELD_MM
from vtcsuite.reporting import ALL, ReportDefinition, ReportSection, Table, write_report

REPORT = Path(__file__).resolve().parents[1] / "reports" / "stereo"
RESULTS = json.loads((REPORT / "results.json").read_text())
METRICS = json.loads((REPORT / "metrics.json").read_text())


def _cp(k, n):
    ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
    return ci.low, ci.high


def _matchers():
    for lv in RESULTS["levels"]:
        for m, r in lv["matchers"].items():
            yield lv, m, r


# -- the definition ------------------------------------------------------------------------------------
def test_the_definition_is_the_registered_one_and_consistent():
    from vtcsuite.experiments.reports import definition

    assert definition("stereo") is DEFINITION
    keys = [s.key for s in DEFINITION.sections]
    assert sorted(DEFINITION.order) == sorted(keys) and len(set(keys)) == len(keys)
    shown = [DEFINITION.section(k) for k in DEFINITION.order]
    # figures first, then tables, then the collapsed findings
    kinds = ["collapsed" if s.collapsed else ("figure" if s.figures is not None else "table") for s in shown]
    assert kinds == sorted(kinds, key=["figure", "table", "collapsed"].index)
    assert all(s.title.startswith("Finding") for s in shown if s.collapsed)
    # exactly one section writes the summary figure, and at most six key results come out
    assert DEFINITION.summary_figure == "summary.png"
    assert sum(1 for s in SECTIONS if s.key_results is not None) <= 6


def test_an_order_that_misses_a_section_is_an_error_at_construction():
    with pytest.raises(ValueError, match="not shown"):
        ReportDefinition("stereo", "t", sections=SECTIONS, order=ORDER[:-1])
    with pytest.raises(ValueError, match="declare no metrics"):
        stereo_definition(extra=(ReportSection(key="x", title="x", compute=lambda i, c, r: 1, format=lambda r, c: []),))


# -- committed numbers, recomputed ---------------------------------------------------------------------
def test_committed_false_alarm_rates_and_counts_recompute():
    for lv, m, r in _matchers():
        fa = r["false_alarms"]
        k, n = fa["fires"], fa["trials"]
        assert (fa["rate"]["k"], fa["rate"]["n"]) == (k, n)
        assert fa["rate"]["rate"] == pytest.approx(k / n, rel=1e-12)
        assert (fa["rate"]["lo"], fa["rate"]["hi"]) == pytest.approx(_cp(k, n), abs=1e-9)
        N = lv["n_windows_counted"]
        assert fa["expected_fa"] == pytest.approx(N * k / n, rel=1e-12)
        assert fa["expected_fa_interval"] == pytest.approx([N * x for x in _cp(k, n)], rel=1e-8, abs=1e-12)
        assert sum(b["fires"] for b in fa["by_distance"]) == k  # the distance bins partition the windows
        mm = METRICS["levels"][f"{lv['rows_px']} x {lv['cols_px']}"]["matchers"][m]
        assert mm["p_fa"] == fa["rate"]["rate"] and mm["expected_fa"] == fa["expected_fa"]
        assert mm["sigma_d_mode_px"] == r["disparity"]["sigma_d_mode_px"]


def test_committed_detection_rates_recompute():
    for lv, m, r in _matchers():
        det = METRICS["levels"][f"{lv['rows_px']} x {lv['cols_px']}"]["matchers"][m]["detection"]
        for ob in r["obstacles"]:
            d = ob["detected"]
            assert d["n"] == lv["realisations"]
            assert (d["lo"], d["hi"]) == pytest.approx(_cp(d["k"], d["n"]), abs=1e-9)
            key = f"{ob['height_mm']:.0f}mm@{ob['distance_mm']:.0f}mm"
            assert det[key]["rate"] == pytest.approx(d["k"] / d["n"], rel=1e-12)


def test_committed_range_noise_follows_the_law():
    rig = RESULTS["spec"]["data"]["rig"]
    fov, B = math.radians(rig["fov_deg"]), rig["baseline_mm"]
    for lv, m, r in _matchers():
        f = (lv["cols_px"] / 2) / math.tan(fov / 2)
        assert lv["f_px"] == pytest.approx(f, rel=1e-9)
        for b in r["range_noise"]:
            Z = b["depth_mm"]
            assert b["sigma_z_model_local_mm"] == pytest.approx(Z ** 2 * b["sigma_d_median_px"] / (f * B), rel=1e-9)
            assert b["sigma_z_model_seed_mm"] == pytest.approx(Z ** 2 * 0.05 / (f * B), rel=1e-9)


def test_committed_range_law_ratio_and_seed_band_in_metrics():
    ratios = [b["sigma_z_measured_mm"] / b["sigma_z_model_local_mm"] for _, _, r in _matchers()
              for b in r["range_noise"] if b["distance_mm"] <= NEAR_FIELD_MM]
    assert METRICS["range_noise"]["ratio_range"] == pytest.approx([min(ratios), max(ratios)], rel=1e-12)
    for row in METRICS["seed_checks"]["rows"]:
        lv = next(x for x in RESULTS["levels"] if f"{x['rows_px']} x {x['cols_px']}" == row["resolution"])
        band = lv["matchers"][row["matcher"]]["false_alarms"]["seed_band"]
        assert row["false_alarms"]["expected_fa"] == pytest.approx(band["n_windows"] * band["fires"] / band["trials"])


def test_the_seed_arithmetic_in_metrics_is_the_models():
    from vtcsuite.analysis.stereo_model import SEED_EXAMPLE, seed_example_assumptions

    a = seed_example_assumptions()
    arith = METRICS["seed_arithmetic"]
    assert arith["sigma_d_px"] == pytest.approx(a.sigma_d_px, rel=1e-9)
    assert arith["seed_p_d"] == list(SEED_EXAMPLE.p_d) and arith["seed_expected_fa"] == list(SEED_EXAMPLE.expected_fa)


# -- the page's key results against metrics.json -----------------------------------------------------------
def _key_results() -> list:
    md = (REPORT / "README.md").read_text()
    block = md.split("## Key results", 1)[1].split("\n## ", 1)[0]
    return [line for line in block.splitlines() if line.startswith("- ")]


def _g3(v) -> str:
    return "0" if v == 0 else (f"{v:.2e}" if abs(v) < 0.01 or abs(v) >= 1e5 else f"{v:.3g}")


def test_the_page_opens_with_its_key_results_and_summary_figure():
    md = (REPORT / "README.md").read_text()
    assert md.index("## Key results") < md.index("![") and "(summary.png)" in md.split("\n## ", 2)[1]
    keys = _key_results()
    assert 1 <= len(keys) <= 6
    card = json.loads((REPORT / "report.json").read_text())
    assert [k["verdict"] for k in card["key_results"]] == [re.search(r"\*\*(.+?)\*\*", k).group(1) for k in keys]
    html = (REPORT / "index.html").read_text()
    assert html.count("<details>") == sum(1 for s in SECTIONS if s.collapsed)


def test_key_result_numbers_are_the_metrics():
    text = "\n".join(_key_results())
    arith = METRICS["seed_arithmetic"]
    assert f"{arith['sigma_d_px']:.3f} px" in text and f"{arith['sigma_d_ratio']:.1f} x" in text
    for res, lv in METRICS["levels"].items():
        for m, x in lv["matchers"].items():
            assert f"{_g3(x['p_fa'])}" in text, (res, m)
            if m == "ssd":  # the continuous matcher's modes are quoted with their resolution
                assert f"ssd {_g3(x['sigma_d_mode_px'])} px at {res}" in text
    lo, hi = METRICS["range_noise"]["ratio_range"]
    assert f"{lo:.2f}-{hi:.2f}" in text
    for row in METRICS["seed_checks"]["rows"]:
        fa = row["false_alarms"]
        assert f"{_g3(fa['expected_fa'])} [{_g3(fa['expected_fa_interval'][0])}, " in text
        assert f"{row['measured_p_d']['k']}/{row['measured_p_d']['n']}" in text


# -- a newcomer's section -----------------------------------------------------------------------------------
def _search_range(inputs, ctx, results) -> dict:
    return {f"{lv['rows_px']} x {lv['cols_px']}": lv["max_disparity_px"] for lv in inputs.levels}


def _search_range_format(result, ctx) -> list:
    return [Table(["resolution", "search range (px)"], list(result.items()))]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The committed results re-reported with one extra section (no render: the figures are redrawn from
    results.json; the example pair, which needs the maps, is copied)."""
    from vtcsuite.experiments.stereo_study import as_stereo_spec

    out = tmp_path_factory.mktemp("stereo-report")
    shutil.copy(REPORT / "example_pair.png", out / "example_pair.png")
    extra = ReportSection(key="search_range", title="Disparity search range per level", compute=_search_range,
                          format=_search_range_format, metrics=ALL)
    d = stereo_definition(extra=(extra,))
    ctx = StereoContext(spec=as_stereo_spec("stereo_gravel").with_overrides(PROFILES["quick"]))
    computed = d.compute(StereoInputs(RESULTS, {}), ctx, out_dir=out)
    write_report(d, d.report(computed, ctx), out, markdown_name="README.md")
    return d, computed, out


def test_a_section_added_by_one_entry_appears_in_the_page_and_the_metrics(written):
    d, computed, out = written
    metrics = d.metrics(computed)
    assert metrics["search_range"] == {f"{lv['rows_px']} x {lv['cols_px']}": lv["max_disparity_px"]
                                       for lv in RESULTS["levels"]}
    md = (out / "README.md").read_text()
    assert "## Disparity search range per level" in md
    # shown after the tables, before the collapsed findings
    assert md.index("## Disparity noise per matcher") < md.index("## Disparity search range") < md.index("## Finding")
    for lv in RESULTS["levels"]:
        assert f"| {lv['rows_px']} x {lv['cols_px']} | {lv['max_disparity_px']} |" in md
    assert "Disparity search range per level" in (out / "index.html").read_text()
    assert (out / "summary.png").is_file()


def test_recomputing_from_the_committed_results_gives_the_committed_page(written):
    """The sections are pure functions of results.json: the committed page's sections, from the first figure
    section on, come back word for word (the intro carries the run's wall time and is left out)."""
    _, _, out = written
    committed = (REPORT / "README.md").read_text()
    again = "\n## ".join(c for c in (out / "README.md").read_text().split("\n## ")
                          if not c.startswith("Disparity search range per level"))
    first = f"## {DEFINITION.section(DEFINITION.order[0]).title}"
    assert again[again.index(first):] == committed[committed.index(first):]
    def head(md):  # the key results and the summary figure
        block = md.split("\n## ", 2)[1]
        return block[:block.index("(summary.png)")]

    assert head(again) == head(committed)
