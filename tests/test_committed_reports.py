"""The committed reports as users open them: every report's index.html embeds every image its Markdown
source references and shows no raw Markdown (tables, bold, image links); the landing page is what the
reports' cards give; and where recomputing a number from the committed data is cheap, the number."""

import re
from pathlib import Path

import pytest

REPORTS = Path(__file__).resolve().parents[1] / "reports"
PAGES = sorted(p for p in REPORTS.rglob("index.html") if p.parent != REPORTS)  # the landing page links, below


def _source(page: Path) -> Path:
    for name in ("summary.md", "README.md"):
        if (page.parent / name).is_file():
            return page.parent / name
    raise AssertionError(f"{page} has no Markdown source beside it")


def test_every_report_folder_has_a_page():
    names = {p.parent.relative_to(REPORTS).as_posix() for p in PAGES}
    assert {"paper", "ttc", "theory", "renderer", "datasets", "navigation", "stereo"} <= names
    assert not (REPORTS / "paper" / "ttc").exists()  # one TTC report folder, linked from the paper report


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.parent.relative_to(REPORTS).as_posix())
def test_page_embeds_every_figure_and_has_no_raw_markdown(page):
    md = _source(page).read_text()
    html = page.read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert html.count('src="data:image/png;base64,') == len(images)
    for ref in images:
        assert (page.parent / ref).is_file(), ref
    text = re.sub(r"<[^>]+>", " ", re.sub(r'src="data:[^"]+"', "", html))
    assert "**" not in text and "![" not in text and "|---" not in text


#: The committed folders the suite's commands write (reports/architecture is drawn by tools/import_graph.py).
SUITE_FOLDERS = ["paper", "paper-full", "ttc", "theory", "renderer", "datasets", "navigation", "stereo"]


@pytest.mark.parametrize("name", SUITE_FOLDERS)
def test_committed_report_folders_list_every_file_the_suite_wrote(name):
    """Each committed report folder has an inventory that lists every file in it with its current digest, so
    the command that regenerates it replaces them (a file it did not list would be refused as the user's)."""
    from vtcsuite.outputs import INVENTORY, foreign_files

    folder = REPORTS / name
    assert (folder / INVENTORY).is_file()
    assert foreign_files(folder) == []


# -- the landing page and the reports' key results ----------------------------------------------------
def _key_result_lines(md: str) -> list:
    """The bullets under "## Key results" of a report's Markdown."""
    part = md.split("## Key results", 1)[1].split("\n## ", 1)[0]
    return [line for line in part.splitlines() if line.startswith("- ")]


def test_landing_page_is_what_the_committed_cards_give():
    from vtcsuite.experiments.reports import REPORTS as ENTRIES
    from vtcsuite.experiments.reports import landing_page_html, read_cards

    assert (REPORTS / "index.html").read_text() == landing_page_html(REPORTS)
    folders = [f for f, _ in read_cards(REPORTS)]
    assert [e.folder for e in ENTRIES] == [f for f in folders if f in {e.folder for e in ENTRIES}]
    assert {e.folder for e in ENTRIES} <= set(folders)


@pytest.mark.parametrize("folder", ["paper", "ttc", "theory", "renderer", "datasets", "navigation", "stereo"])
def test_each_report_opens_with_the_key_results_of_its_card(folder):
    import json

    from vtcsuite.reporting import MAX_KEY_RESULTS, KeyResult

    card = json.loads((REPORTS / folder / "report.json").read_text())
    md = _source(REPORTS / folder / "index.html").read_text()
    lines = _key_result_lines(md)
    assert 1 <= len(lines) <= MAX_KEY_RESULTS
    assert lines == [KeyResult(k["text"], k["verdict"]).to_markdown() for k in card["key_results"]]
    assert md.index("## Key results") < md.index("Made by")
    fig = card["summary_figure"]
    assert fig and (REPORTS / folder / fig).is_file() and f"]({fig})" in md.split("Made by", 1)[0]


def _paper():
    import json

    return json.loads((REPORTS / "paper" / "metrics.json").read_text())


def test_paper_verdicts_recomputed_from_the_committed_reference_metrics():
    """The verdict rule of PaperConfig applied by hand to the reference renderer's committed metrics, and the
    counts the first key result quotes."""
    from vtcsuite.experiments.paper import PaperConfig

    m, c = _paper(), PaperConfig()
    counts = {"holds": 0, "partly": 0, "fails": 0}
    for tex, r in m["reference"].items():
        err, vr = r["vtc_ratio_median_abs_err"], r["vtc_valid_range_mm"]
        span = vr[1] - vr[0] if vr else 0.0
        v = ("holds" if err is not None and err <= c.hold_max_err and span >= c.hold_min_span_mm else
             "partly" if err is not None and err <= c.partly_max_err else "fails")
        assert m["verdicts"][tex]["verdict"] == v, tex
        counts[v] += 1
    first = _key_result_lines((REPORTS / "paper" / "summary.md").read_text())[0]
    n = len(m["reference"])
    assert f"for {counts['holds']} of {n} textures" in first and f"fails for {counts['fails']}" in first
    assert f"partly (median err <= 50 %) for {counts['partly']}" in first


def test_paper_exponent_and_predictor_flags_recomputed_from_their_numbers():
    """'s = 1 inside the interval' from the committed interval bounds, 'explained' from the committed exponent
    difference and tolerance, and the counts the key results quote."""
    m = _paper()
    inside = 0
    for tex, r in m["exponent"]["textures"].items():
        s = r["s"]
        assert r["claim_within_interval"] == (s["lo"] <= 1.0 <= s["hi"]), tex
        assert r["s_minus_1"] == pytest.approx(s["mean"] - 1.0)
        inside += r["claim_within_interval"]
    p = m["predictor"]
    explained = 0
    for tex, r in p["textures"].items():
        assert r["exponent_diff"] == pytest.approx(r["exponent_predicted"] - r["exponent_measured"]), tex
        assert r["explained"] == (abs(r["exponent_diff"]) <= p["explain_tol"]), tex
        explained += r["explained"]
    lines = _key_result_lines((REPORTS / "paper" / "summary.md").read_text())
    n = len(m["exponent"]["textures"])
    assert any(f"**s = 1 for {inside} of {n}**" in line for line in lines)
    assert any(f"**explains {explained} of {len(p['textures'])}**" in line for line in lines)


def test_paper_iqm_bias_key_result_is_the_median_of_the_committed_biases():
    import numpy as np

    m = _paper()
    med = {t: b["debiased_median"] for t, b in m["iqm_bias"].items()}
    line = [x for x in _key_result_lines((REPORTS / "paper" / "summary.md").read_text()) if "debiased IQM bias" in x][0]
    assert f"{100 * float(np.median(list(med.values()))):.1f} %" in line
    worst = max(med, key=lambda t: abs(med[t]))
    assert f"worst {worst} {100 * med[worst]:.1f} %" in line
    assert f"for {sum(abs(v) <= 0.1 for v in med.values())} of {len(med)}" in line
    assert m["verdicts"][worst]["mitsuba_debiased_bias_median"] == med[worst]


def test_ttc_key_results_quote_the_committed_ttc_metrics():
    import json

    t = json.loads((REPORTS / "ttc" / "metrics.json").read_text())
    lines = _key_result_lines((REPORTS / "ttc" / "summary.md").read_text())
    for name in ("poster", "nasa", "van"):
        k = t["experiments"][name]["affine_kalman"]
        line = [x for x in lines if x.startswith(f"- {name}:")][0]
        assert f"median rel err {100 * k['median_rel_err']:.1f} %" in line
        assert f"settled after {k['settled_after_frames']} pairs" in line
    # the paper report quotes the same numbers from the same folder
    paper_line = [x for x in _key_result_lines((REPORTS / "paper" / "summary.md").read_text()) if "Meyer" in x][0]
    for name, e in t["experiments"].items():
        assert f"{name} {100 * e['affine_kalman']['median_rel_err']:.1f} %" in paper_line
