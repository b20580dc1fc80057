"""The evaluation range is derived from the dataset's own frames (blur against the IQM offsets,
estimator start-up), never the paper's 250-850 mm; checked against a brute-force loop."""

import numpy as np
import pytest

from vtcsuite.analysis.derivatives import estimate_derivatives
from vtcsuite.analysis.pipeline import cue_metrics, evaluation_range
from vtcsuite.imaging import blur_radius


def _brute(R, sigma, t, thr, method):
    """Frame by frame: blur at least thr, and the estimator's estimate at that frame is finite."""
    probe = estimate_derivatives(t, 1.0 + np.arange(t.size) ** 2 * 1e-3, method=method)
    keep = [float(R[i]) for i in range(len(R)) if abs(sigma[i]) >= thr and np.isfinite(probe.dy[i])]
    return [min(keep), max(keep)] if keep else None


@pytest.mark.parametrize("R0, k, start, stop, n, Lc, Lr, method", [
    (200.0, 2866.0, 900.0, 220.0, 35, 5, 4, "causal_poly"),    # the quick profile's camera
    (200.0, 2866.0, 900.0, 220.0, 35, 5, 4, "savgol"),
    (100.0, 900.0, 600.0, 110.0, 50, 3, 3, "causal_poly"),     # another focus distance and aperture
    (200.0, 2866.0, 220.0, 900.0, 35, 5, 4, "causal_poly"),    # receding: the start-up is at the near end
    (150.0, 4000.0, 1000.0, 160.0, 40, 2, 6, "causal_window"),
])
def test_matches_a_brute_force_loop(R0, k, start, stop, n, Lc, Lr, method):
    R = np.linspace(start, stop, n)
    t = np.abs(R - start) / 50.0
    if method != "savgol":  # savgol needs uniform steps; the others are given an accelerating time base
        t = t + 0.001 * np.abs(R - start) ** 1.5 / 50
    sigma = blur_radius(R, R0, k)
    got = evaluation_range(R, sigma, t, Lc=Lc, Lr=Lr, method=method)
    want = _brute(R, sigma, t, max(Lc, Lr), method)
    assert got["eval_range_mm"] == want
    assert got["blur_threshold_px"] == max(Lc, Lr)


def test_quick_paper_camera_numbers():
    """192 px, 30 deg, a = 8 mm, R0 = 200 mm: blur = 5 px at 307 mm; the causal fit starts at frame 6."""
    R = np.linspace(900.0, 220.0, 35)
    f_px = 96 / np.tan(np.radians(15))
    sigma = blur_radius(R, 200.0, 8.0 * f_px)
    r = evaluation_range(R, sigma, (900 - R) / 100.0, Lc=5, Lr=4)
    assert r["startup_frames"] == 6
    assert r["eval_range_mm"] == [320.0, 780.0]
    assert "5 px" in r["why"]


def test_no_qualifying_frame_gives_none_and_empty_metrics():
    R = np.linspace(300.0, 210.0, 10)
    sigma = blur_radius(R, 200.0, 100.0)  # tiny aperture: under 0.2 px everywhere
    r = evaluation_range(R, sigma, np.arange(10.0), Lc=5, Lr=4)
    assert r["eval_range_mm"] is None and "no frame qualifies" in r["why"]
    v = np.ones(10)
    m = cue_metrics(R, v, v, v, v, eval_range_mm=None)
    assert m["n_frames"] == 0 and m["vtc_ratio_median"] is None and m["eval_range_mm"] is None
