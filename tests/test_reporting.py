"""The report engine: tables in three formats from one source, HTML from the Markdown, figures
without pyplot, and the real defocus report on a tiny reference-renderer dataset."""

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest

from vtcsuite.reporting import (
    Column,
    FigureRef,
    Report,
    Section,
    Table,
    fmt,
    markdown_to_html,
    new_figure,
    save_figure,
    write_metrics,
)

REPO = Path(__file__).resolve().parents[1]
DATA_URI = re.compile(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"')


def _png(path: Path, colour: str = "tab:blue") -> Path:
    fig = new_figure(figsize=(1, 1))
    fig.subplots().plot([0, 1], [1, 0], color=colour)
    return save_figure(fig, path, dpi=30)


def _table():
    return Table([Column("name", align="left"), Column("x"), Column("share", key="p", fmt=lambda v: fmt(v, True)),
                  Column("ok", fmt=lambda v: "yes" if v else "NO", align="center")],
                 [{"name": "a", "x": 1.234, "p": 0.5, "ok": True},
                  {"name": "b", "x": float("nan"), "p": None, "ok": False},
                  ("c", 2, 0.125, True)])


class TestTable:
    def test_markdown_is_a_pipe_table(self):
        assert _table().to_markdown() == [
            "| name | x | share | ok |",
            "|---|---:|---:|:--:|",
            "| a | 1.23 | 50 % | yes |",
            "| b | n/a | n/a | NO |",
            "| c | 2 | 12 % | yes |",
        ]

    def test_caption_and_pipes_in_cells(self):
        t = Table([Column("a|b", align="left")], [{"a|b": "x|y"}], caption="The caption.")
        assert t.to_markdown() == ["The caption.", "", r"| a\|b |", "|---|", r"| x\|y |"]

    def test_csv_has_raw_values(self, tmp_path):
        path = _table().to_csv(tmp_path / "t.csv")
        assert path.read_bytes() == (b"name,x,p,ok\r\n"
                                     b"a,1.234,0.5,True\r\n"
                                     b"b,nan,,False\r\n"
                                     b"c,2,0.125,True\r\n")
        assert not list(tmp_path.glob(".*.tmp"))  # written atomically, no temporary left

    def test_csv_float_format_and_key_order(self, tmp_path):
        t = Table([Column("v"), Column("w")], [{"v": 1 / 3, "w": "s"}])
        t.to_csv(tmp_path / "a.csv", keys=["w", "v"])
        assert (tmp_path / "a.csv").read_text() == "w,v\n" "s,0.333333\n"
        t.to_csv(tmp_path / "b.csv", float_format=".9g")
        assert (tmp_path / "b.csv").read_text() == "v,w\n" "0.333333333,s\n"

    def test_html(self):
        t = Table([Column("name", align="left"), Column("x")], [{"name": "a**b**", "x": 1.0}])
        assert t.to_html() == ("<table>\n<thead>\n<tr>\n<th>name</th>\n<th style=\"text-align:right\">x</th>\n"
                               "</tr>\n</thead>\n<tbody>\n<tr>\n<td>a<strong>b</strong></td>\n"
                               "<td style=\"text-align:right\">1.00</td>\n</tr>\n</tbody>\n</table>\n")

    def test_bad_input_is_a_clear_error(self):
        with pytest.raises(ValueError, match="'middle'"):
            Column("a", align="middle")
        with pytest.raises(ValueError, match="2 cells, the table 3 columns"):
            Table([Column("a"), Column("b"), Column("c")], [(1, 2)])


def _report(tmp_path):
    _png(tmp_path / "ttc" / "poster.png")
    _png(tmp_path / "figures" / "a.png", "tab:red")
    return Report("A **report**", intro=["Some **bold** text and a [link](https://example.org).", _table()],
                  sections=[Section("Images", ["Text before.", FigureRef("ttc/poster.png", "poster")]),
                            ("Lines", ["line one", "", "| k | v |", "|---|---:|", "| x | 1 |"])],
                  figures=[FigureRef("figures/a.png", "a")])


class TestReport:
    def test_markdown_layout(self, tmp_path):
        md = _report(tmp_path).markdown()
        assert md.startswith("# A **report**\n\nSome **bold** text")
        assert "\n\n## Images\n\nText before.\n\n![poster](ttc/poster.png)\n\n## Lines\n\nline one\n\n| k | v |\n" in md
        assert md.endswith("\n\n## Figures\n\n![a](figures/a.png)\n")

    def test_html_has_no_raw_markdown_and_embeds_every_image(self, tmp_path):
        report = _report(tmp_path)
        md_path = report.write(tmp_path)
        md = md_path.read_text()
        assert md_path == tmp_path / "summary.md" and md == report.markdown()
        page = (tmp_path / "index.html").read_text()
        body = page.split("<body>", 1)[1]
        for raw in ("**", "![", "|---", "](", "## "):
            assert raw not in body, raw
        assert "<strong>bold</strong>" in body and '<a href="https://example.org">link</a>' in body
        assert body.count("<table>") == 2 and body.count("<h2>") == 3
        refs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
        embedded = DATA_URI.findall(page)
        assert len(refs) == 2 and len(embedded) == len(refs)
        assert [base64.b64decode(e) for e in embedded] == [(tmp_path / r).read_bytes() for r in refs]

    def test_other_file_names(self, tmp_path):
        _report(tmp_path).write(tmp_path, markdown_name="README.md", html_name="page.html")
        assert (tmp_path / "README.md").is_file() and (tmp_path / "page.html").is_file()
        assert not (tmp_path / "summary.md").exists()

    def test_missing_image_is_refused_before_anything_is_written(self, tmp_path):
        r = Report("t", sections=[("s", [FigureRef("ttc/missing.png", "missing")])])
        with pytest.raises(ValueError, match=r"'ttc/missing.png'.*does not exist"):
            r.write(tmp_path)
        assert list(tmp_path.iterdir()) == []

    def test_remote_image_is_refused(self, tmp_path):
        with pytest.raises(ValueError, match="not a local file"):
            markdown_to_html("![x](https://example.org/x.png)\n", base_dir=tmp_path)

    def test_bad_block_is_a_clear_error(self):
        with pytest.raises(TypeError, match="block of type int"):
            Report("t", intro=[3]).markdown()


class TestFigures:
    def test_no_global_backend_change_and_deterministic_png(self, tmp_path):
        before = (matplotlib.get_backend(), dict.__getitem__(matplotlib.rcParams, "backend"))
        a = _png(tmp_path / "a.png").read_bytes()
        b = _png(tmp_path / "sub" / "b.png").read_bytes()
        assert (matplotlib.get_backend(), dict.__getitem__(matplotlib.rcParams, "backend")) == before
        assert a[:8] == b"\x89PNG\r\n\x1a\n" and a == b
        assert b"Matplotlib" not in a  # no version string in the metadata

    def test_pyplot_never_imported(self):
        """In a fresh interpreter, making and saving a figure loads neither pyplot nor a backend switch."""
        code = ("import sys, tempfile, os, matplotlib\n"
                "raw = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
                "from vtcsuite.reporting import new_figure, save_figure\n"
                "fig = new_figure(figsize=(2, 2)); ax = fig.subplots(); ax.plot([0, 1]); fig.tight_layout()\n"
                "save_figure(fig, os.path.join(tempfile.mkdtemp(), 'x.png'), dpi=20)\n"
                "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
                "assert dict.__getitem__(matplotlib.rcParams, 'backend') == raw, 'backend changed'\n"
                "print('OK')\n")
        env = {k: v for k, v in __import__("os").environ.items() if k != "MPLBACKEND"}
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env,
                           check=False)
        assert r.returncode == 0 and r.stdout.strip() == "OK", r.stderr

    @pytest.mark.parametrize("module", ["vtcsuite/reporting.py", "vtcsuite/experiments/defocus_report.py",
                                        "vtcsuite/experiments/ttc_report.py", "vtcsuite/experiments/theory_report.py",
                                        "vtcsuite/experiments/renderer_validation.py"])
    def test_report_writers_use_no_pyplot(self, module):
        text = (REPO / module).read_text()
        for bad in ("import matplotlib.pyplot", "from matplotlib import pyplot", "plt.", "matplotlib.use("):
            assert bad not in text, f"{module}: {bad}"
        if not module.endswith("reporting.py"):
            assert ".savefig(" not in text, f"{module}: figures are written by vtcsuite.reporting.save_figure"


def test_write_metrics_is_strict_json(tmp_path):
    path = write_metrics(tmp_path / "metrics.json", {"b": float("nan"), "a": [1.5, float("inf")]})
    text = path.read_text()
    assert json.loads(text) == {"a": [1.5, None], "b": None}
    assert "NaN" not in text and "Infinity" not in text and text.index('"a"') < text.index('"b"')


# -- the real defocus report ------------------------------------------------------------------

SPEC = {
    "name": "rep",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 16.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 220.0, "step_mm": 20.0, "speed_mm_s": 20.0},
    "render": {"renderer": "reference"},
}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.render.job import render_dataset
    from vtcsuite.scenes.spec import parse_spec

    out = tmp_path_factory.mktemp("rep") / "ds"
    render_dataset(parse_spec(SPEC), out, progress=False)
    analyze_dataset(out)
    return out


def test_defocus_report_html_embeds_every_figure(tiny_dataset, tmp_path):
    from vtcsuite.experiments.defocus_report import write_report

    out = tmp_path / "rep"
    _png(out / "ttc" / "poster.png")  # a figure of another section, in a subfolder (as the TTC section's)
    extra = [("Extra", ["Some **bold** line.", "", "| a | b |", "|---|---:|", "| x | 1 |",
                        Table([Column("k", align="left")], [{"k": "v"}])]),
             ("Time to collision", ["Figures:", "", "![poster](ttc/poster.png)"])]
    write_report(tiny_dataset, out, reference_dir=tiny_dataset, command="test", extra_sections=extra)
    md = (out / "summary.md").read_text()
    page = (out / "index.html").read_text()
    refs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert sorted(refs) == ["figures/noise_b100.png", "ttc/poster.png"]
    embedded = DATA_URI.findall(page)
    assert sorted(base64.b64decode(e) for e in embedded) == sorted((out / r).read_bytes() for r in refs)
    body = page.split("<body>", 1)[1]
    for raw in ("**", "![", "|---", "](", "## "):
        assert raw not in body, raw
    assert "<strong>bold</strong>" in body and body.count("<table>") == 4  # main, savgol, two in Extra
    m = json.loads((out / "metrics.json").read_text())
    assert f"| noise_b100 | {m['textures']['noise_b100']['beta']:.2f} |" in md  # the main table's row
    assert set(m["textures"]) == {"noise_b100"} and m["config"]["made_by"] == "test"
