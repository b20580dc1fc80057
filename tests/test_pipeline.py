"""analyze / report on small reference-renderer datasets, and the metric helpers."""

import json

import numpy as np
import pytest

from vtcsuite.analysis import measured_vtc, vtc
from vtcsuite.analysis.pipeline import analyze_dataset, cue_metrics, hypothesis_ratio, load_analysis, validity_range
from vtcsuite.experiments.defocus_report import write_report
from vtcsuite.cli import main
from vtcsuite.render.job import render_dataset
from vtcsuite.scenes.spec import parse_spec

SPEC = {
    "name": "pipe",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 16.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100", "noise_b150"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 220.0, "step_mm": 20.0, "speed_mm_s": 20.0},
    "render": {"renderer": "reference"},
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "ds"
    render_dataset(parse_spec(SPEC), out, progress=False)
    return out


@pytest.fixture(scope="module")
def analysis(dataset):
    return analyze_dataset(dataset)


def test_validity_range_hand_example():
    R = np.array([900, 800, 700, 600, 500, 400, 300.0])
    ratio = np.array([0.5, 0.9, 1.1, 0.95, 1.5, 1.0, 1.19])
    assert validity_range(R, ratio) == [600.0, 800.0]
    assert validity_range(R, np.full(7, 3.0)) is None
    assert validity_range(R, np.array([1, 1, np.nan, 1, 1, 1, 5.0])) == [400.0, 600.0]


def test_hypothesis_ratio_values():
    R, Rd = np.array([400.0, 900.0]), np.array([-10.0, -10.0])
    np.testing.assert_allclose(hypothesis_ratio(1.0, R, Rd, 200.0), 1.0)
    # beta = 0.5: 1.5 + 0.5 (R - R0) / R0 ; beta = 1.5: 0.5 - 0.5 (R - R0) / R0
    np.testing.assert_allclose(hypothesis_ratio(0.5, R, Rd, 200.0), [2.0, 3.25])
    np.testing.assert_allclose(hypothesis_ratio(1.5, R, Rd, 200.0), [0.0, -1.25])


def test_cue_metrics_on_exact_cues():
    R = np.linspace(900, 250, 40)
    v = vtc(R, -10.0, 200.0)
    m = cue_metrics(R, v, v, v * 0 + 1, v * 0 + 2, eval_range_mm=(250.0, 850.0))
    assert m["vtc_ratio_median_abs_err"] == 0 and m["vtc_ratio_p90_abs_err"] == 0
    assert m["vtc_valid_range_mm"] == [250.0, 900.0]  # over all frames, not only the evaluation range
    assert m["tvtc_sign_agreement"] == 1.0 and m["vtc_correlation"] == pytest.approx(1.0)


def test_analysis_schema_and_independent_theory(dataset, analysis):
    d = load_analysis(dataset)
    assert d["format"] == "vtcsuite-analysis/1" and set(d["textures"]) == {"noise_b100", "noise_b150"}
    for tex, e in d["textures"].items():
        n = len(e["range_mm"])
        assert n == 35
        for k in ("iqm", "vtc_measured", "vtc_theory", "tvtc_measured", "tvtc_theory"):
            assert len(e[k]) == n
        # theory from the stored ground truth, by Eq. 1 directly
        np.testing.assert_allclose(e["vtc_theory"], 200.0 * 20.0 / (e["range_mm"] * (e["range_mm"] - 200.0)),
                                   rtol=1e-12)
        # the measured VTC is measured_vtc of the stored IQM series with the paper's method
        np.testing.assert_allclose(e["vtc_measured"], measured_vtc(e["time_s"], e["iqm"]), rtol=1e-9, equal_nan=True)
        assert e["iqm_source"] == "raw" and e["iqm_debiased"] is None
        for key in ("vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_valid_range_mm", "vtc_correlation",
                    "tvtc_sign_agreement", "tvtc_median_rel_err", "beta", "hypothesis_ratio_median"):
            assert key in e["metrics"]
    csv_lines = (dataset / "analysis" / "noise_b100.csv").read_text().splitlines()
    assert csv_lines[0].startswith("range_mm,time_s") and len(csv_lines) == 36


def test_report_files(dataset, analysis, tmp_path):
    out = write_report(dataset, tmp_path / "rep", reference_dir=dataset)
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["textures"]) == {"noise_b100", "noise_b150"} and "config" in m
    for t in m["textures"].values():
        for k in ("beta", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_valid_range_mm",
                  "tvtc_sign_agreement", "tvtc_median_rel_err"):
            assert k in t
    html = (out / "index.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and 'src="http' not in html
    assert (out / "figures" / "noise_b150.png").stat().st_size > 10_000
    assert "| noise_b100 |" in (out / "summary.md").read_text()


def test_illumination_scale_leaves_reference_vtc_unchanged(dataset, analysis, tmp_path):
    """The IQM is linear in the radiance, so the relative rate is exactly invariant (reference)."""
    d = dict(SPEC, target={"textures": ["noise_b100"], "radiance": 4.0})
    render_dataset(parse_spec(d), tmp_path / "x4", progress=False)
    e4 = analyze_dataset(tmp_path / "x4")["textures"]["noise_b100"]
    e1 = analysis["textures"]["noise_b100"]
    np.testing.assert_allclose(e4["iqm"], 4.0 * e1["iqm"], rtol=1e-5)
    np.testing.assert_allclose(e4["vtc_measured"], e1["vtc_measured"], rtol=1e-4, atol=1e-9, equal_nan=True)


def test_cli_analyze_and_report(dataset, tmp_path, capsys):
    assert main(["analyze", str(dataset)]) == 0
    assert main(["report", str(dataset), "--out", str(tmp_path / "r")]) == 0
    assert main(["analyze", str(dataset), "--method", "nope"]) == 2
    assert "unknown cue estimator 'nope'" in capsys.readouterr().err


def test_analyze_refuses_incomplete_dataset(dataset, tmp_path, capsys):
    import shutil
    broken = tmp_path / "broken"
    shutil.copytree(dataset, broken)
    next((broken / "frames").rglob("*.exr")).unlink()
    assert main(["analyze", str(broken)]) == 2
    assert "dataset incomplete (1 missing" in capsys.readouterr().err
