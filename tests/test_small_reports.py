"""The committed theory, renderer and datasets reports: their numbers recomputed from their own CSVs by
an independent route (argmins, tolerance rules, thin-lens radii by hand), so a wrong number in a page
fails, and each report's section registry (``DEFINITION``) consistent with the committed folder."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import pytest

from vtcsuite.experiments.reports import REPORTS, definition
from vtcsuite.reporting import MAX_KEY_RESULTS, KeyResult, ReportDefinition

ROOT = Path(__file__).resolve().parents[1]
REPORT_DIR = ROOT / "reports"
SMALL = ("theory", "renderer", "datasets")


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _json(path: Path):
    return json.loads(path.read_text())


def _bullets(folder: str) -> list[tuple[str, str]]:
    """``(verdict, text)`` of each "Key results" bullet of a committed report (its card), each checked to
    stand in the README's "Key results" block."""
    card = _json(REPORT_DIR / folder / "report.json")
    text = (REPORT_DIR / folder / "README.md").read_text()
    block = text.split("## Key results", 1)[1].split("\n## ", 1)[0]
    out = [(k["verdict"], k["text"]) for k in card["key_results"]]
    for verdict, line in out:
        assert KeyResult(line, verdict).to_markdown() in block.splitlines(), (folder, line)
    return out


# -- theory: Appendix C ---------------------------------------------------------------------------------
COLUMNS = ("err_value", "err_d1", "err_d2", "vtc_median_abs_err")
LABELS = ("value", "d1", "d2", "VTC")
#: seed 000, Appendix C: "the order of the polynomial has to be at least six".
PAPER_ORDER = 6


def _best_orders_from_csv() -> dict:
    rows = _csv(REPORT_DIR / "theory" / "appendix_c.csv")
    best = {}
    for r in rows:
        key = (r["quantity"], float(r["noise_rel"]))
        for c in COLUMNS:
            cur = best.setdefault(key, {}).get(c)
            if cur is None or float(r[c]) < cur[1]:
                best[key][c] = (int(r["order"]), float(r[c]))
    return {k: {c: v[0] for c, v in cols.items()} for k, cols in best.items()}


def test_theory_best_orders_in_metrics_are_the_csv_argmins():
    best = _best_orders_from_csv()
    metrics = _json(REPORT_DIR / "theory" / "metrics.json")["appendix_c"]["best_order"]
    assert {(q, float(n)) for q, by in metrics.items() for n in by} == set(best)
    for (q, n), cols in best.items():
        assert metrics[q][f"{n:g}"] == cols, (q, n)


def test_theory_key_results_quote_the_csv_best_orders_and_judge_them_against_the_paper():
    best = _best_orders_from_csv()
    bullets = _bullets("theory")
    noise_levels = sorted({n for _, n in best})
    assert len(bullets) == len(noise_levels)
    for (verdict, text), n in zip(bullets, noise_levels):
        label = "noise-free" if n == 0 else f"noise {100 * n:g} %"
        assert text.startswith(f"Appendix C, {label}:"), text
        for q, part in zip(("sigma", "iqm_model"), text.split(";")):
            quoted = dict(re.findall(r"(value|d1|d2|VTC) (\d+)", part))
            assert {c: int(quoted[lab]) for c, lab in zip(COLUMNS, LABELS)} == best[(q, n)], (q, n, part)
        holds = [best[(q, n)]["vtc_median_abs_err"] >= PAPER_ORDER for q in ("sigma", "iqm_model")]
        assert ("holds" in verdict and "below" not in verdict) == any(holds), verdict
        assert verdict.endswith("only") == (any(holds) and not all(holds)), verdict


def test_theory_noise_free_errors_fall_with_every_order():
    """Without noise a higher order always fits better (the argmin is the highest order, 8)."""
    best = _best_orders_from_csv()
    for q in ("sigma", "iqm_model"):
        assert set(best[(q, 0.0)].values()) == {8}


def test_theory_cone_and_regions():
    m = _json(REPORT_DIR / "theory" / "metrics.json")
    assert m["tvtc_cone"]["cone_far_deg"] == pytest.approx(math.degrees(math.acos(1 / math.sqrt(3))), abs=1e-9)
    assert m["tvtc_cone"]["relative"] < 1e-6  # Eq. B7 lies on TVTC = 0
    shares = m["regions"]
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-12)
    readme = (REPORT_DIR / "theory" / "README.md").read_text()
    for name, v in shares.items():
        assert f"{name} {100 * v:.0f} %" in readme


# -- renderer: knife edge and IQM bias --------------------------------------------------------------------
def _thin_lens_px(a_mm: float, R_mm: float) -> float:
    """a f_px |1/R0 - 1/R| with f_px from the paper spec's field of view and width, written out here."""
    from vtcsuite.scenes.spec import load_spec

    s = load_spec("paper")
    f_px = 0.5 * s.width_px / math.tan(math.radians(0.5 * s.fov_x_deg))
    return a_mm * f_px * abs(1 / s.focus_distance_mm - 1 / R_mm)


def test_knife_edge_csv_pass_flags_follow_the_tolerance_rule():
    rows = _csv(REPORT_DIR / "renderer" / "knife_edge.csv")
    assert len(rows) == 8
    n_pass = 0
    for r in rows:
        expected, measured = float(r["expected_px"]), float(r["measured_px"])
        assert expected == pytest.approx(_thin_lens_px(float(r["aperture_radius_mm"]), float(r["range_mm"])), rel=1e-5)
        tol = 0.1 if expected < 5 else 0.02 * expected  # 0.1 px below 5 px of blur, else 2 %
        assert float(r["tolerance_px"]) == pytest.approx(tol, rel=1e-5)
        assert float(r["error_px"]) == pytest.approx(measured - expected, abs=1e-4)  # 6 significant digits each
        ok = abs(measured - expected) <= tol
        assert (r["pass"] == "True") == ok, r
        n_pass += ok
    metrics = _json(REPORT_DIR / "renderer" / "metrics.json")["knife_edge"]
    assert (metrics["n_pass"], metrics["n"]) == (n_pass, len(rows))
    verdict, text = _bullets("renderer")[0]
    assert f"within tolerance at {n_pass} of {len(rows)}" in text
    assert verdict == ("within tolerance" if n_pass == len(rows) else f"out of tolerance at {len(rows) - n_pass}")
    worst = max(rows, key=lambda r: abs(float(r["error_px"])))
    assert f"largest error {float(worst['error_px']):+.3f} px" in text


def test_iqm_bias_csv_ranks_and_numbers_in_the_key_results():
    rows = _csv(REPORT_DIR / "renderer" / "iqm_bias.csv")
    top = max(int(r["spp"]) for r in rows)
    samplers = list(dict.fromkeys(r["sampler"] for r in rows))
    mean_top = {s: sum(float(r["iqm_bias"]) for r in rows if r["sampler"] == s and int(r["spp"]) == top)
                / sum(1 for r in rows if r["sampler"] == s and int(r["spp"]) == top) for s in samplers}
    rank = {s: k + 1 for k, s in enumerate(sorted(samplers, key=mean_top.get))}
    bullets = {re.match(r"IQM bias of (\w+)", t).group(1): (v, t) for v, t in _bullets("renderer")
               if t.startswith("IQM bias of")}
    assert set(bullets) == set(samplers)
    words = {1: "lowest", 2: "2nd lowest", 3: "3rd lowest"}
    for s in samplers:
        verdict, text = bullets[s]
        assert verdict == f"{words.get(rank[s], f'{rank[s]}th lowest')} of {len(samplers)} samplers"
        for r in (r for r in rows if r["sampler"] == s):
            assert f"{100 * float(r['iqm_bias']):+.1f}" in text


def test_iqm_bias_mean_difference_and_rms():
    rows = _csv(REPORT_DIR / "renderer" / "iqm_bias.csv")
    z = [abs(float(r["mean_diff"])) / float(r["mean_diff_stderr"]) for r in rows]
    m = _json(REPORT_DIR / "renderer" / "metrics.json")["iqm_bias"]
    assert m["n_unbiased"] == sum(v <= m["z_max"] for v in z) and m["n"] == len(rows)
    assert m["max_abs_z"] == pytest.approx(max(z), rel=1e-4)
    # four times the samples: at most about half the RMS difference (Monte Carlo), never more
    for R in {r["range_mm"] for r in rows}:
        for s in {r["sampler"] for r in rows}:
            rms = [float(r["rms_diff"]) for r in sorted((r for r in rows if r["range_mm"] == R and r["sampler"] == s),
                                                       key=lambda r: int(r["spp"]))]
            assert all(b < 0.6 * a for a, b in zip(rms, rms[1:])), (R, s, rms)


# -- datasets: windows ---------------------------------------------------------------------------------
def test_windows_csv_matches_metrics_and_key_results():
    rows = _csv(REPORT_DIR / "datasets" / "windows.csv")
    m = _json(REPORT_DIR / "datasets" / "metrics.json")
    windows = [r for r in rows if r["window"] != "whole frame"]
    assert set(m["slanted_windows"]) == {r["window"] for r in windows}
    for r in windows:
        w = m["slanted_windows"][r["window"]]
        assert float(r["vtc_ratio_median"]) == pytest.approx(w["vtc_ratio_median"], rel=1e-5)
        assert float(r["ctl_ratio"]) == pytest.approx(m["fronto_control_windows"][r["window"]]["vtc_ratio_median"],
                                                      rel=1e-5, abs=1e-7)
        assert int(r["n_frames"]) == w["n_frames"]
    whole = next(r for r in rows if r["window"] == "whole frame")
    near = sum(abs(float(r["vtc_ratio_median"]) - 1) <= 0.1 for r in windows)
    near_ctl = sum(abs(float(r["ctl_ratio"]) - 1) <= 0.1 for r in windows)
    text = {v: t for v, t in _bullets("datasets")}
    joined = " ".join(text.values())
    assert f"median VTC ratio {float(whole['vtc_ratio_median']):.2f} on the slanted plane" in joined
    assert f"{float(whole['ctl_ratio']):.2f} on the noise-free fronto control" in joined
    assert f"{near} of {len(windows)} within 10 % of 1" in joined
    assert f"{near_ctl} of {len(windows)} windows within 10 % of 1" in joined
    lo, hi = min(float(r["vtc_ratio_median"]) for r in windows), max(float(r["vtc_ratio_median"]) for r in windows)
    assert f"median ratios {lo:.2f}-{hi:.2f}" in joined
    agree = [float(r["tvtc_sign_agreement"]) for r in windows]
    assert f"{100 * min(agree):.0f} %-{100 * max(agree):.0f} %" in joined


def test_example_coc_channel_check_in_metrics_is_what_the_files_hold():
    """Recompute the CoC-channel check of the committed focal stack from its files."""
    import numpy as np

    from vtcsuite.datasets import open_scene, read_exr

    m = _json(REPORT_DIR / "datasets" / "metrics.json")["examples"]["focal_stack"]
    spec, frames, _ = open_scene(REPORT_DIR / "datasets" / "examples" / "focal_stack")
    worst = 0.0
    for _, path, attrs in frames:
        ch = read_exr(path, channels=("depth.Z", "coc_px"))[0]
        Z = ch["depth.Z"].astype(np.float64)
        want = spec.aperture_radius_mm * spec.focal_length_px * (1 / attrs["focus_distance_mm"] - 1 / Z)
        worst = max(worst, float(np.max(np.abs(ch["coc_px"] - want))))
    assert m["coc_max_abs_err_px"] == pytest.approx(worst, rel=1e-3, abs=1e-9)
    assert worst < 1e-3


# -- the three registries ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SMALL)
def test_definition_is_consistent_with_its_committed_folder(name):
    entry = next(e for e in REPORTS if e.name == name)
    d = definition(name)
    assert isinstance(d, ReportDefinition) and d.name == name
    folder = REPORT_DIR / entry.folder
    assert sorted(d.order) == sorted(s.key for s in d.sections)
    assert (folder / d.summary_figure).is_file()
    card = _json(folder / "report.json")
    bullets = _bullets(entry.folder)
    assert 1 <= len(bullets) <= MAX_KEY_RESULTS
    assert [(k["verdict"], k["text"]) for k in card["key_results"]] == bullets
    assert card["summary_figure"] == d.summary_figure
    metric_keys = {s.key for s in d.sections if s.metrics is not None}
    assert metric_keys <= set(_json(folder / "metrics.json"))
    readme = (folder / "README.md").read_text()
    assert readme.index("## Key results") < readme.index(f"]({d.summary_figure})") < readme.index("Made by")
    for s in d.sections:
        if s.collapsed:  # a collapsed section is a closed <details> in the page
            assert f"<summary><h2>{s.title}</h2></summary>" in (folder / "index.html").read_text()
