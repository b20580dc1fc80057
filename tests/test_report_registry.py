"""The section registry every report goes through, and the landing page built from the reports' cards."""

import json
from pathlib import Path

import pytest

from vtcsuite.reporting import (ALL, MAX_KEY_RESULTS, REPORT_CARD, KeyResult, Report, ReportDefinition,
                                ReportSection, Section, write_report)


def _section(key, **kw):
    base = dict(key=key, title=key.title(), compute=lambda inputs, ctx, results: {"n": inputs[key]},
                format=lambda r, ctx: [f"{key}: {r['n']}"], metrics=ALL)
    base.update(kw)
    return ReportSection(**base)


def test_a_definition_computes_in_order_and_shows_in_its_own_order():
    seen = []
    a = _section("a", compute=lambda inputs, ctx, results: seen.append("a") or {"n": 1})
    b = _section("b", compute=lambda inputs, ctx, results: seen.append("b") or {"n": results["a"]["n"] + 1},
                 key_results=lambda r, ctx: [KeyResult(f"b is {r['n']}", "ok")])
    c = _section("c", metrics=None, collapsed=True)
    d = ReportDefinition("demo", "Demo", sections=(a, b, c), order=("c", "b", "a"))
    results = d.compute({"c": 7}, None)
    assert seen == ["a", "b"] and results["b"] == {"n": 2}
    assert d.metrics(results) == {"a": {"n": 1}, "b": {"n": 2}}  # c declared no metrics
    md = d.report(results, None).markdown()
    assert md.index("## Key results") < md.index("## C") < md.index("## B") < md.index("## A")
    assert "- b is 2: **ok**" in md


@pytest.mark.parametrize("kw, match", [
    (dict(order=("a",)), r"not shown: \['b'\]"),
    (dict(order=("a", "b", "x")), r"unknown: \['x'\]"),
    (dict(order=("a", "b", "b")), r"twice: \['b'\]"),
    (dict(key_order=("zz",)), "key_order names unknown"),
])
def test_an_order_that_misses_or_invents_a_section_is_an_error_at_definition(kw, match):
    secs = (_section("a"), _section("b", key_results=lambda r, c: []))
    with pytest.raises(ValueError, match=match):
        ReportDefinition("demo", "Demo", sections=secs, **{"order": ("a", "b"), **kw})


def test_a_section_without_a_metrics_declaration_or_a_repeated_key_is_an_error():
    no_metrics = ReportSection(key="a", title="A", compute=lambda i, c, r: 1, format=lambda r, c: ["x"])
    with pytest.raises(ValueError, match=r"section\(s\) \['a'\] declare no metrics"):
        ReportDefinition("demo", "Demo", sections=(no_metrics,), order=("a",))
    with pytest.raises(ValueError, match=r"\['a'\] declared twice"):
        ReportDefinition("demo", "Demo", sections=(_section("a"), _section("a")), order=("a",))
    with pytest.raises(ValueError, match="key_order leaves out"):
        ReportDefinition("demo", "Demo", sections=(_section("a", key_results=lambda r, c: []), _section("b")),
                         order=("a", "b"), key_order=("b",))


def test_more_than_six_key_results_is_refused():
    many = _section("a", key_results=lambda r, c: [KeyResult(f"n{k}", "v") for k in range(MAX_KEY_RESULTS + 1)])
    d = ReportDefinition("demo", "Demo", sections=(many,), order=("a",))
    with pytest.raises(ValueError, match=f"{MAX_KEY_RESULTS + 1} key results, at most {MAX_KEY_RESULTS}"):
        d.key_results(d.compute({"a": 1}, None), None)


def test_collapsed_sections_are_closed_details_and_the_page_opens_with_key_results(tmp_path):
    r = Report("T", key_results=[KeyResult("x is 3", "holds")], intro=["intro"],
               sections=[Section("Open", ["body one"]), Section("Long prose", ["body two"], collapsed=True)])
    html = r.html(tmp_path)
    assert html.index("Key results") < html.index("intro") < html.index("body one")
    assert "<details>\n<summary><h2>Long prose</h2></summary>" in html
    assert html.index("<details>") < html.index("body two") < html.index("</details>")
    assert "<details>" not in html[:html.index("Long prose") - 30]


def test_every_registered_report_resolves_to_a_definition():
    from vtcsuite.experiments.reports import REPORTS, definition

    assert len({e.name for e in REPORTS}) == len(REPORTS) == len({e.folder for e in REPORTS})
    for e in REPORTS:
        d = definition(e.name)
        assert isinstance(d, ReportDefinition) and d.name == e.name, e


def _card(folder: Path, title, verdict, text, fig=None):
    folder.mkdir(parents=True)
    d = ReportDefinition(folder.name, title, sections=(_section("a"),), order=("a",), summary_figure=fig)
    rep = Report(title, key_results=[KeyResult(text, verdict)])
    from vtcsuite.outputs import output_folder

    with output_folder(folder):
        if fig:
            from vtcsuite.fileio import write_bytes_atomic

            write_bytes_atomic(folder / fig, b"\x89PNG fake")
        write_report(d, rep, folder, command=f"make {folder.name}")


def test_landing_page_lists_each_card_and_is_refreshed_only_where_the_suite_wrote_one(tmp_path):
    from vtcsuite.experiments.reports import LANDING_PAGE, refresh_landing_page, write_landing_page

    _card(tmp_path / "stereo", "Stereo study", "detects 9 of 10", "P_D 0.9 at 20 m", fig="s.png")
    _card(tmp_path / "paper", "Paper", "fails for 10 of 12", "the claim")
    card = json.loads((tmp_path / "paper" / REPORT_CARD).read_text())
    assert card["headline"] == {"verdict": "fails for 10 of 12", "text": "the claim"}
    # no landing page of the suite's there: a report command creates none
    assert refresh_landing_page(tmp_path / "paper") is None and not (tmp_path / LANDING_PAGE).exists()
    page = write_landing_page(tmp_path)
    html = page.read_text()
    assert html.index("Paper") < html.index("Stereo study")  # the REPORTS order
    assert 'href="stereo/index.html"' in html and 'src="stereo/s.png"' in html and "detects 9 of 10" in html
    assert "make paper" in html
    # a new headline reaches the page through the refresh
    (tmp_path / "paper" / REPORT_CARD).unlink()
    _card(tmp_path / "ttc", "TTC", "within", "2 %")
    assert refresh_landing_page(tmp_path / "ttc") == page and "TTC" in page.read_text()


def test_a_users_index_html_is_never_replaced(tmp_path):
    from vtcsuite.experiments.reports import refresh_landing_page, write_landing_page
    from vtcsuite.errors import UsageError
    from vtcsuite.outputs import ForeignFileError

    _card(tmp_path / "paper", "Paper", "v", "t")
    (tmp_path / "index.html").write_text("mine")
    assert refresh_landing_page(tmp_path / "paper") is None
    with pytest.raises(UsageError, match="holds files the suite did not write"):
        write_landing_page(tmp_path)
    with pytest.raises(ForeignFileError):
        write_landing_page(tmp_path, overwrite=True)
    assert (tmp_path / "index.html").read_text() == "mine"


def test_a_reports_own_index_html_is_never_taken_for_a_landing_page(tmp_path):
    """A report folder's index.html is the suite's too (inventoried): a report written inside it (a TTC
    report in REPORT/ttc) or `reports-index` on it must not replace it with a landing page."""
    from vtcsuite.errors import UsageError
    from vtcsuite.experiments.paper import default_ttc_dir
    from vtcsuite.experiments.reports import has_landing_page, refresh_landing_page, write_landing_page
    from vtcsuite.outputs import output_folder

    report = tmp_path / "paper"
    _card(report, "Paper", "v", "t")
    with output_folder(report):
        from vtcsuite.fileio import write_text_atomic

        write_text_atomic(report / "index.html", "the report's page")
    _card(report / "ttc", "TTC", "w", "u")
    assert not has_landing_page(report) and default_ttc_dir(report) == report / "ttc"
    assert refresh_landing_page(report / "ttc") is None
    with pytest.raises(UsageError, match="this is a report folder"):
        write_landing_page(report, overwrite=True)
    assert (report / "index.html").read_text() == "the report's page"


def test_a_landing_page_that_cannot_be_refreshed_is_a_note_not_a_failure(tmp_path):
    import io

    from vtcsuite.experiments.reports import refresh_landing_page, write_landing_page

    _card(tmp_path / "paper", "Paper", "v", "t")
    page = write_landing_page(tmp_path)
    page.write_text(page.read_text() + "<!-- the user's edit -->")
    err = io.StringIO()
    assert refresh_landing_page(tmp_path / "paper", stream=err) is None
    assert "<!-- the user's edit -->" in page.read_text()
    assert err.getvalue().startswith(f"note: the landing page {page} was not refreshed: ")


def test_ttc_report_folder_over_the_report_or_out_is_refused_before_any_work(tmp_path):
    from vtcsuite.cli import main
    from vtcsuite.errors import UsageError
    from vtcsuite.experiments.paper import check_ttc_dir

    r, o = tmp_path / "r", tmp_path / "o"
    for bad in (r, o, tmp_path):
        with pytest.raises(UsageError, match="would be written over it"):
            check_ttc_dir(bad, r, o, "quick")
    check_ttc_dir(r / "ttc", r, o, "quick")  # inside the report folder: its own folder there
    with pytest.raises(UsageError, match="runs no TTC"):
        check_ttc_dir(tmp_path / "t", r, o, "smoke", given=True)
    assert main(["reproduce", "--quick", "--out", str(o), "--report", str(r), "--ttc-report", str(r)]) == 2
    assert main(["reproduce", "--smoke", "--out", str(o), "--report", str(r), "--ttc-report", str(tmp_path / "t")]) == 2
    assert not r.exists() and not o.exists()


def test_ttc_key_results_say_na_where_no_pair_is_finite():
    from vtcsuite.experiments.ttc_report import DEFINITION, _MetricsContext

    none = {"median_rel_err": None, "settled_after_frames": None}
    ok = {"median_rel_err": 0.02, "settled_after_frames": 3}
    exps = {"poster": {"affine_kalman": none, "affine_raw": ok}, "poster_mitsuba": {"affine_kalman": none}}
    cfg = {"settle_tol": {"ttc_poster": 0.1}}
    bullets = DEFINITION.section("experiments").key_results(exps, _MetricsContext(cfg, config=cfg))
    assert [b.verdict for b in bullets] == ["n/a (no finite pair)", "n/a (no finite pair)"]
    assert "best method affine_raw 2.0 %" in bullets[0].text
