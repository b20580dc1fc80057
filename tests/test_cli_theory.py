"""The `vtcsuite theory` command and the committed reports/theory outputs."""

import csv
from pathlib import Path

import pytest

from vtcsuite.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def theory_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("theory")
    assert main(["theory", "--out", str(out)]) == 0
    return out


def test_writes_every_figure_and_table(theory_dir):
    for name in ("fig1_vtc_field.png", "fig3_tvtc_field.png", "fig4_regions.png", "appendix_c.png",
                 "appendix_c.csv", "appendix_c.md"):
        path = theory_dir / name
        assert path.is_file() and path.stat().st_size > 500, name
        if name.endswith(".png"):
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert path.stat().st_size < 300_000  # small, committed


def test_appendix_c_table_covers_orders_and_noise(theory_dir):
    rows = list(csv.DictReader(open(theory_dir / "appendix_c.csv")))
    orders = {(r["quantity"], float(r["noise_rel"])): set() for r in rows}
    for r in rows:
        orders[(r["quantity"], float(r["noise_rel"]))].add(int(r["order"]))
    assert all(v == set(range(1, 9)) for v in orders.values())
    assert {q for q, _ in orders} == {"sigma", "iqm_model"}
    # noise-free: every extra order reduces the error of sigma' (the paper's observation)
    d1 = [float(r["err_d1"]) for r in rows if r["quantity"] == "sigma" and float(r["noise_rel"]) == 0]
    assert all(a > b for a, b in zip(d1, d1[1:]))


def test_committed_tables_are_what_the_command_writes(theory_dir):
    """reports/theory/appendix_c.{csv,md}, metrics.json and the README are regenerated, byte for byte, by
    `vtcsuite theory` (the README up to the folder it names)."""
    for name in ("appendix_c.csv", "appendix_c.md", "metrics.json"):
        assert (REPO / "reports" / "theory" / name).read_text() == (theory_dir / name).read_text(), name
    assert ((REPO / "reports" / "theory" / "README.md").read_text()
            == (theory_dir / "README.md").read_text().replace(str(theory_dir), "reports/theory"))


def test_unknown_subcommand_exits_2(capsys):
    assert main(["no-such-command"]) == 2
    assert "invalid choice: 'no-such-command'" in capsys.readouterr().err
