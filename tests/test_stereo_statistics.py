"""The pure numerics split out of the stereo experiment: the over-realisation interval, the log interpolation of
range noise (vtcsuite.analysis.stereo_statistics), and the detector's windows and the rig geometry
(vtcsuite.analysis.stereo_geometry), on tiny inputs with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from vtcsuite.analysis.stereo_geometry import (
    ground_distance_mm,
    height_from_depth_mm,
    tile_all,
    tile_any,
    tile_mean,
    tiles,
    visible_in_right,
)
from vtcsuite.analysis.stereo_model import ground_depth_mm
from vtcsuite.analysis.stereo_statistics import expected_count_interval, log_interp_within, rate_over_realisations


def test_rate_over_realisations_is_the_student_interval_of_the_rates():
    r = rate_over_realisations([1, 2, 3, 7], [10, 10, 10, 0])  # the last realisation had no trial: left out
    rates = np.array([0.1, 0.2, 0.3])
    lo, hi = stats.t.interval(0.95, 2, loc=rates.mean(), scale=stats.sem(rates))
    assert r["realisations"] == 3
    assert r["mean"] == pytest.approx(0.2)
    assert (r["lo"], r["hi"]) == pytest.approx((max(lo, 0.0), hi))


def test_rate_over_realisations_clips_and_needs_two():
    assert rate_over_realisations([0, 0, 1], [5, 5, 5])["lo"] == 0.0
    one = rate_over_realisations([2], [4])
    assert one["mean"] == 0.5 and one["lo"] is None and one["hi"] is None
    assert rate_over_realisations([], [])["mean"] is None


def test_log_interp_is_geometric_between_points_and_never_extrapolates():
    assert log_interp_within(2.0, [1.0, 3.0], [10.0, 1000.0]) == pytest.approx(100.0)
    assert log_interp_within(3.0, [1.0, 3.0], [10.0, 1000.0]) == pytest.approx(1000.0)
    assert log_interp_within(3.5, [1.0, 3.0], [10.0, 1000.0]) is None
    assert log_interp_within(1.0, [], []) is None


def test_expected_count_interval_scales_the_rate_interval():
    assert expected_count_interval((0.01, 0.03), 200) == pytest.approx((2.0, 6.0))


def test_tiles_and_their_reductions_by_hand():
    a = np.arange(16.0).reshape(4, 4)
    assert tiles(a, 2).shape == (2, 2, 4)
    assert tile_mean(a, 2) == pytest.approx(np.array([[2.5, 4.5], [10.5, 12.5]]))
    b = a.copy()
    b[0, 0] = np.nan
    assert tile_mean(b, 2)[0, 0] == pytest.approx((1 + 4 + 5) / 3)  # NaN left out
    m = np.zeros((4, 5), bool)  # the fifth column lies outside every 2 x 2 window
    m[1, 1] = m[:, 4] = True
    assert tile_any(m, 2).tolist() == [[True, False], [False, False]]
    assert tile_all(np.ones((4, 4), bool), 2).all() and not tile_all(m, 2).any()


@pytest.mark.parametrize("pitch", [0.0, 10.0, 22.0])
def test_ground_distance_inverts_ground_depth(pitch):
    D = np.array([2000.0, 8400.0, 20000.0])
    Z = ground_depth_mm(D, 1500.0, pitch)
    assert ground_distance_mm(Z, 1500.0, pitch) == pytest.approx(D)


def test_height_along_the_ray():
    g = np.array([[0.1, 0.2]])
    assert height_from_depth_mm([[1000.0, np.nan]], g, 1500.0)[0, 0] == pytest.approx(1400.0)
    assert math.isnan(height_from_depth_mm([[1000.0, np.nan]], g, 1500.0)[0, 1])


def test_visible_in_right_on_a_constant_disparity():
    """Disparity 2 px everywhere, one surface: the two leftmost columns map outside the right image; a right
    pixel of another surface (an occluder) hides the left pixel that maps onto it."""
    d = np.full((3, 6), 2.0)
    ids = np.full((3, 6), -1)
    left = {"disparity_px": d, "obstacle_id": ids}
    right = {"disparity_px": d.copy(), "obstacle_id": ids.copy()}
    v = visible_in_right(left, right)
    assert not v[:, :2].any() and v[:, 2:].all()
    right["obstacle_id"][1, 3] = 0  # left pixel (1, 5) sees the ground where the right camera sees a box
    v = visible_in_right(left, right)
    assert not v[1, 5] and v[0, 5]
