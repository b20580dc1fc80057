"""Validity preconditions of the IQM-VTC link: per-frame flags (blur against the IQM offsets)
checked against a brute-force loop, the margin distance against Eq. A4, and the start-of-render
warning (present for a tiny aperture, absent for the paper's spec)."""

import io
import json
import math

import numpy as np
import pytest

from vtcsuite.analysis.pipeline import BLUR_MARGIN, analyze_dataset, evaluation_range, link_expected, load_analysis
from vtcsuite.experiments.paper import PROFILES
from vtcsuite.imaging import blur_radius, margin_distance_mm
from vtcsuite.render.job import blur_margin_warning, render_dataset
from vtcsuite.scenes.spec import load_spec, parse_spec


def spec_dict(aperture_mm, *, start=900.0, stop=240.0, step=60.0, Lc=5, Lr=4):
    return {
        "name": "validity",
        "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": aperture_mm,
                   "focus_distance_mm": 200.0},
        "target": {"textures": ["noise_b100"]},
        "trajectory": {"start_mm": start, "stop_mm": stop, "step_mm": step, "speed_mm_s": 10.0},
        "render": {"renderer": "reference"},
        "iqm": {"Lc": Lc, "Lr": Lr},
    }


def brute_flags(R_mm, a_mm, f_px, R0, Lc, Lr, margin):
    """Frame by frame, from Eq. A4 written out: sigma = a f_px (1/R0 - 1/R), b = sigma / max(Lc, Lr)."""
    b, flags = [], []
    for R in R_mm:
        sigma = a_mm * f_px * (1.0 / R0 - 1.0 / R)
        b.append(sigma / max(Lc, Lr))
        flags.append(sigma >= margin * max(Lc, Lr) - 1e-9)
    return b, flags


@pytest.mark.parametrize("Lc, Lr", [(5, 4), (2, 6), (3, 3)])
def test_link_expected_matches_a_loop(Lc, Lr):
    rng = np.random.default_rng(2)
    R = np.sort(rng.uniform(205.0, 1500.0, 200))
    k = 5000.0  # 0.6 px at 205 mm, 21.7 px at 1500 mm
    sigma = blur_radius(R, 200.0, k)
    for margin in (0.5, 1.0, BLUR_MARGIN, 2.5):
        flags, b = link_expected(sigma, Lc=Lc, Lr=Lr, blur_margin=margin)
        want_b, want = brute_flags(R, 1.0, k, 200.0, Lc, Lr, margin)
        np.testing.assert_allclose(b, want_b, rtol=1e-12)
        assert flags.tolist() == want
        assert 0 < flags.sum() < R.size  # the margin falls inside the sampled range


def test_frame_exactly_at_the_margin_counts():
    L = 5
    flags, _ = link_expected(np.array([BLUR_MARGIN * L - 1e-6, BLUR_MARGIN * L, BLUR_MARGIN * L + 1e-6]), Lc=L, Lr=4)
    assert flags.tolist() == [False, True, True]


def test_margin_distance_is_where_eq_a4_reaches_the_threshold():
    for R0, k, thr in ((200.0, 3822.0, 5.0), (200.0, 3822.0, 10.0), (100.0, 900.0, 3.0), (350.0, 9000.0, 12.5)):
        Rm = margin_distance_mm(R0, k, thr)
        assert Rm > R0
        assert blur_radius(Rm, R0, k) == pytest.approx(thr, rel=1e-12)
    assert margin_distance_mm(200.0, 3822.0, 5.0) == pytest.approx(270.87, abs=0.01)  # paper.toml: "5 px at 271 mm"
    assert math.isinf(margin_distance_mm(200.0, 100.0, 5.0))  # k / R0 = 0.5 px: never reached


@pytest.fixture(scope="module")
def crossing_dataset(tmp_path_factory):
    """A path over which the blur crosses the margin (a = 16 mm, 96 px: 2.4 px at 240 mm, 11.1 px at 900 mm)."""
    out = tmp_path_factory.mktemp("validity") / "ds"
    render_dataset(parse_spec(spec_dict(16.0)), out, progress=False, stream=io.StringIO())
    return out


def test_analysis_flags_match_a_loop(crossing_dataset):
    a = analyze_dataset(crossing_dataset)
    spec = parse_spec(spec_dict(16.0))
    e = a["textures"]["noise_b100"]
    want_b, want = brute_flags(e["range_mm"], 16.0, spec.focal_length_px, 200.0, 5, 4, BLUR_MARGIN)
    np.testing.assert_allclose(e["blur_to_offset"], want_b, rtol=1e-9)
    assert e["link_expected"].tolist() == want
    assert 0 < sum(want) < len(want)
    assert e["metrics"]["link_expected_fraction"] == pytest.approx(sum(want) / len(want), abs=0)
    assert a["config"]["blur_margin"] == BLUR_MARGIN
    # the evaluation range is the flagged frames where the causal fit has started
    kin = spec.kinematics()
    rule = evaluation_range([k[1] for k in kin], [spec.blur_radius_px(k[1]) for k in kin], [k[0] for k in kin], Lc=5, Lr=4)
    started = np.arange(len(want)) >= rule["startup_frames"]
    R_ok = [R for R, f, s in zip(e["range_mm"], want, started) if f and s]
    assert e["metrics"]["eval_range_mm"] == ([min(R_ok), max(R_ok)] if R_ok else None)


def test_flags_written_and_read_back(crossing_dataset):
    analyze_dataset(crossing_dataset)
    raw = json.loads((crossing_dataset / "analysis.json").read_text())["textures"]["noise_b100"]
    assert all(isinstance(v, bool) for v in raw["link_expected"])
    back = load_analysis(crossing_dataset)["textures"]["noise_b100"]
    assert back["link_expected"].dtype == bool and back["link_expected"].tolist() == raw["link_expected"]
    header = (crossing_dataset / "analysis" / "noise_b100.csv").read_text().splitlines()[0].split(",")
    assert "blur_to_offset" in header and "link_expected" in header


def test_render_warns_for_a_tiny_aperture(tmp_path):
    spec = parse_spec(spec_dict(0.5))  # k = 0.5 mm x 179 px: at most 0.45 px of blur
    msg = blur_margin_warning(spec)
    assert msg is not None
    for part in ("aperture radius 0.5 mm", f"f_px = {spec.focal_length_px:.1f}", "R0 = 200 mm", "never reaches",
                 f"{BLUR_MARGIN * 5:g} px"):
        assert part in msg, (part, msg)
    stream = io.StringIO()
    render_dataset(spec, tmp_path / "tiny", progress=False, stream=stream)
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("warning:")]
    assert lines == [f"warning: {msg}"]


def test_warning_names_the_margin_distance():
    """An aperture whose blur reaches the margin late in a far path: the distance is named."""
    thr = BLUR_MARGIN * 5
    f_px = 48.0 / math.tan(math.radians(15.0))
    a_mm = thr / (1 / 200.0 - 1 / 700.0) / f_px  # Eq. A4 solved for the aperture: the margin at 700 mm
    spec = parse_spec(spec_dict(a_mm, start=900.0, stop=220.0, step=20.0))
    Rm = margin_distance_mm(200.0, spec.camera_k_px_mm, thr)
    assert Rm == pytest.approx(700.0, rel=1e-9)
    below = sum(spec.blur_radius_px(r) < thr for r in spec.distances_mm)
    assert 2 * below > len(spec.distances_mm), "the case must leave most of the path below the margin"
    msg = blur_margin_warning(spec)
    assert msg is not None and f"at R = {Rm:.0f} mm" in msg and f"on {below} of {len(spec.distances_mm)} frames" in msg


def test_no_warning_for_the_paper_spec():
    spec = load_spec("paper")
    assert blur_margin_warning(spec) is None
    # the quick profile (192 px, 20 mm steps): warned exactly when most of its frames are below the margin
    quick = spec.with_overrides(**PROFILES["quick"].overrides)
    b = [quick.blur_radius_px(r) / 5 for r in quick.distances_mm]
    assert (blur_margin_warning(quick) is None) == (2 * sum(x < BLUR_MARGIN for x in b) <= len(b))
