"""Stereo range-noise and detectability models (analysis/stereo_model.py) against independent routes:
scipy.stats.norm, Monte Carlo with fixed seeds (tolerances from the binomial / sample standard error),
finite differences of triangulation and of an explicit rotation-matrix ground-plane geometry, kinematics
integrated step by step, brute-force loops over detector windows, and hand arithmetic of the seed's numbers."""

import math

import numpy as np
import pytest
from scipy.stats import norm

from vtcsuite.analysis.stereo_model import (
    SEED_EXAMPLE,
    STANDARD_GRAVITY_MM_S2,
    depth_bias_mm,
    depth_sigma_mm,
    detect_obstacles,
    detection_model,
    disparity_px_for,
    effective_n,
    expected_false_alarms,
    focal_length_px_for,
    ground_depth_mm,
    height_above_ground_mm,
    height_sigma_mm,
    independent_windows,
    p_any_false_alarm,
    p_detection,
    p_false_alarm,
    reaction_time_for_s,
    row_ray,
    seed_example_assumptions,
    stopping_distance_mm,
    threshold_for_false_alarms_mm,
    triangulate_depth_mm,
)

B_MM, FOV = 350.0, 40.0


class TestFocalAndTriangulation:
    def test_focal_length_hand_value_and_halving(self):
        f64 = focal_length_px_for(64, FOV)
        assert f64 == pytest.approx(32.0 / math.tan(math.radians(20.0)), rel=1e-14)
        assert f64 == pytest.approx(87.92, abs=5e-3)
        for k in range(1, 4):
            assert focal_length_px_for(512 / 2**k, FOV) == pytest.approx(focal_length_px_for(512, FOV) / 2**k)

    def test_triangulation_round_trip_and_invalid(self):
        f = focal_length_px_for(128, FOV)
        Z = np.array([1000.0, 8400.0, 20000.0])
        assert np.allclose(triangulate_depth_mm(disparity_px_for(Z, f, B_MM), f, B_MM), Z, rtol=1e-14)
        out = triangulate_depth_mm(np.array([0.0, -1.0, np.nan, 2.0]), f, B_MM)
        assert np.all(np.isnan(out[:3])) and out[3] == pytest.approx(f * B_MM / 2.0)

    @pytest.mark.parametrize("cols", [64, 128])
    @pytest.mark.parametrize("Z", [2000.0, 8400.0, 20000.0])
    def test_sigma_Z_is_the_finite_difference_slope(self, cols, Z):
        f, s = focal_length_px_for(cols, FOV), 0.05
        d = f * B_MM / Z
        eps = 1e-4 * d
        slope = (triangulate_depth_mm(d + eps, f, B_MM) - triangulate_depth_mm(d - eps, f, B_MM)) / (2 * eps)
        assert depth_sigma_mm(Z, s, f, B_MM) == pytest.approx(abs(slope) * s, rel=1e-7)

    def test_first_order_sigma_and_second_order_bias_by_monte_carlo(self):
        # sigma_d / d = 0.05: the first-order sigma is off by O(0.05^2); bias = Z (sigma_d/d)^2 + O(3 (sigma_d/d)^4)
        f, Z = focal_length_px_for(64, FOV), 8400.0
        d = f * B_MM / Z
        s = 0.05 * d
        rng = np.random.default_rng(1234)
        n = 400_000
        z = triangulate_depth_mm(d + s * rng.standard_normal(n), f, B_MM)
        se_mean = z.std(ddof=1) / math.sqrt(n)
        bias = depth_bias_mm(Z, s, f, B_MM)
        assert bias == pytest.approx(Z * 0.05**2, rel=1e-12)
        assert z.mean() - Z == pytest.approx(bias, abs=4 * se_mean + 3 * 0.05**4 * Z)
        # sample std: var(1/(1+e)) = s^2 + 8 s^4 + O(s^6), so std = sigma_Z (1 + 4 (sigma_d/d)^2): 1 % here;
        # relative SE of a sample std ~ 1/sqrt(2n)
        first = depth_sigma_mm(Z, s, f, B_MM)
        assert z.std(ddof=1) / first - 1 == pytest.approx(4 * 0.05**2, abs=5 / math.sqrt(2 * n) + 50 * 0.05**4)

    def test_seed_20m_arithmetic(self):
        # 20000^2 * 0.05 / (87.92 * 350) = 650 mm at 60x64; half of it at 120x128
        s60 = depth_sigma_mm(20000.0, 0.05, focal_length_px_for(64, FOV), B_MM)
        s120 = depth_sigma_mm(20000.0, 0.05, focal_length_px_for(128, FOV), B_MM)
        assert s60 == pytest.approx(20000.0**2 * 0.05 / (32 / math.tan(math.radians(20)) * 350), rel=1e-14)
        assert s60 == pytest.approx(649.95, abs=0.01) and s120 == pytest.approx(s60 / 2, rel=1e-14)


def world_height(Z_mm, y_n, H, pitch_deg):
    """Independent route: rotate the camera-frame point into a world frame (y down) and read its height."""
    th = math.radians(pitch_deg)
    # columns: the camera's x, y, z axes in a world frame with y down, z forward-horizontal; pitched down
    # by th, the optical axis (camera z) points to (0, sin th, cos th) and camera y to (0, cos th, -sin th)
    R = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(th), math.sin(th)], [0.0, -math.sin(th), math.cos(th)]])
    P = R @ np.array([0.0, y_n * Z_mm, Z_mm])
    return H - P[1]


class TestHeightSigma:
    H, PITCH = 1500.0, 8.0

    @pytest.mark.parametrize("row", [33, 40, 47, 59])
    def test_height_sigma_against_finite_differences_of_geometry(self, row):
        rows, cols, s = 60, 64, 0.07
        f = focal_length_px_for(cols, FOV)
        y_n = (row + 0.5 - rows / 2) / f
        assert row_ray(row, rows, f) == pytest.approx(y_n)
        # the ground point on this ray, from the independent geometry: h(Z) = 0
        Zg = self.H / (y_n * math.cos(math.radians(self.PITCH)) + math.sin(math.radians(self.PITCH)))
        assert world_height(Zg, y_n, self.H, self.PITCH) == pytest.approx(0.0, abs=1e-9)
        d = f * B_MM / Zg
        eps = 1e-5 * d
        dh = (world_height(f * B_MM / (d + eps), y_n, self.H, self.PITCH)
              - world_height(f * B_MM / (d - eps), y_n, self.H, self.PITCH)) / (2 * eps)
        got = height_sigma_mm(Zg, s, f, B_MM, self.H, self.PITCH, row, rows_px=rows)
        assert got == pytest.approx(abs(dh) * s, rel=1e-6)
        # the ray-free form for a ground point (g = H / Z) is the same number; and h(d) agrees with the geometry
        assert height_sigma_mm(Zg, s, f, B_MM, self.H, self.PITCH) == pytest.approx(got, rel=1e-12)
        assert height_above_ground_mm(d, y_n, f, B_MM, self.H, self.PITCH) == pytest.approx(0.0, abs=1e-8)
        assert got == pytest.approx(self.H * s / d, rel=1e-12)  # sigma_h = H sigma_d / d

    def test_obstacle_point_has_less_height_noise(self):
        f, Z, s = focal_length_px_for(128, FOV), 8400.0, 0.05
        g = height_sigma_mm(Z, s, f, B_MM, self.H, self.PITCH)
        o = height_sigma_mm(Z, s, f, B_MM, self.H, self.PITCH, point_height_mm=300.0)
        assert o == pytest.approx(g * (self.H - 300.0) / self.H, rel=1e-12)

    def test_window_averaging_monte_carlo_with_correlated_errors(self):
        # an AR(1) field along columns (rho_x[k] = a^k), independent rows: the window mean's std
        rng = np.random.default_rng(7)
        a, (r, c), n_real = 0.6, (2, 5), 40_000
        e = np.empty((n_real, r, c))
        e[..., 0] = rng.standard_normal((n_real, r))
        for j in range(1, c):
            e[..., j] = a * e[..., j - 1] + math.sqrt(1 - a**2) * rng.standard_normal((n_real, r))
        means = e.reshape(n_real, -1).mean(axis=1)
        rho_x = a ** np.arange(c)
        n_eff = effective_n((r, c), (rho_x, [1.0]))
        se_rel = 1 / math.sqrt(2 * (n_real - 1))
        assert means.std(ddof=1) == pytest.approx(1 / math.sqrt(n_eff), rel=4 * se_rel)
        assert 1 < n_eff < r * c

    @pytest.mark.parametrize("window", [1, 3, (2, 4), (5, 3)])
    def test_effective_n_against_brute_force_covariance(self, window):
        r, c = (window, window) if np.ndim(window) == 0 else window
        rho_x, rho_y = np.array([1.0, 0.5, 0.2]), np.array([1.0, 0.3])
        ii, jj = np.meshgrid(np.arange(r), np.arange(c), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        lag = lambda rho, k: rho[k] if k < rho.size else 0.0
        cov = np.array([[lag(rho_y, abs(i1 - i2)) * lag(rho_x, abs(j1 - j2)) for i2, j2 in zip(ii, jj)]
                        for i1, j1 in zip(ii, jj)])
        n = r * c
        assert effective_n(window, (rho_x, rho_y)) == pytest.approx(n * n / cov.sum(), rel=1e-12)
        equi = np.full((n, n), 0.25) + 0.75 * np.eye(n)
        assert effective_n(window, 0.25) == pytest.approx(n * n / equi.sum(), rel=1e-12)
        assert effective_n(window) == n and effective_n(window, 1.0) == pytest.approx(1.0)
        s1 = height_sigma_mm(8000.0, 0.05, 100.0, B_MM, self.H, 0.0)
        assert height_sigma_mm(8000.0, 0.05, 100.0, B_MM, self.H, 0.0, window_px=window,
                               correlation=(rho_x, rho_y)) == pytest.approx(s1 * math.sqrt(cov.sum()) / n)


class TestGaussianTails:
    @pytest.mark.parametrize("sigma", [5.0, 40.0, 120.0])
    def test_against_scipy_norm(self, sigma):
        t = np.linspace(-300.0, 600.0, 37)
        assert np.allclose(p_false_alarm(t, sigma), norm.sf(t / sigma), rtol=1e-12, atol=1e-300)
        assert np.allclose(p_detection(300.0, t, sigma), norm.cdf((300.0 - t) / sigma), rtol=1e-12, atol=1e-300)
        # far tail: relative accuracy where 1 - cdf would cancel
        assert p_false_alarm(30 * sigma, sigma) == pytest.approx(norm.sf(30.0), rel=1e-10)

    def test_monte_carlo(self):
        rng = np.random.default_rng(2024)
        n, sigma, h, t = 200_000, 90.0, 300.0, 200.0
        ground = sigma * rng.standard_normal(n)
        obst = h + sigma * rng.standard_normal(n)
        for got, p in (((ground > t).mean(), p_false_alarm(t, sigma)), ((obst > t).mean(), p_detection(h, t, sigma))):
            assert got == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / n))

    def test_expected_false_alarms_scale_with_window_count(self):
        p = p_false_alarm(200.0, 96.0)
        for k in (1, 2, 7, 100):
            assert expected_false_alarms(k * 483, p) == pytest.approx(k * expected_false_alarms(483, p), rel=1e-14)
        assert p_any_false_alarm(10, 0.1) == pytest.approx(1 - 0.9**10, rel=1e-14)
        t = threshold_for_false_alarms_mm(96.0, 483, 9.0)
        assert expected_false_alarms(483, p_false_alarm(t, 96.0)) == pytest.approx(9.0, rel=1e-10)

    def test_independent_windows_tiling(self):
        assert independent_windows((60, 64), 1) == 3840
        assert independent_windows((60, 64), (4, 5)) == 15 * 12
        assert independent_windows((7, 9), 3) == 2 * 3

    def test_false_alarm_count_of_the_detector_on_noisy_ground(self):
        # end to end: iid noise per pixel, tiled windows of 2x3, mean height over a window has sigma / sqrt(6)
        rng = np.random.default_rng(99)
        sigma, t, win, region, n_real = 60.0, 45.0, (2, 3), (20, 30), 300
        N = independent_windows(region, win)
        counts = [detect_obstacles(sigma * rng.standard_normal(region), None, threshold_mm=t, window_px=win,
                                   tiled=True).sum() for _ in range(n_real)]
        p = p_false_alarm(t, sigma / math.sqrt(effective_n(win)))
        expect = expected_false_alarms(N, p)
        se = math.sqrt(N * p * (1 - p) / n_real)  # binomial: the tiles are independent
        assert np.mean(counts) == pytest.approx(expect, abs=4 * se)


class TestStopping:
    @pytest.mark.parametrize("v_km_h,t_r,a_g", [(10.0, 2.74, 0.5), (10.0, 1.0, 0.07), (36.0, 0.5, 0.8)])
    def test_against_step_integration(self, v_km_h, t_r, a_g):
        v0, a = v_km_h * 1e6 / 3600, a_g * STANDARD_GRAVITY_MM_S2
        dt, x, v, t = 1e-4, 0.0, v0, 0.0
        while v > 0:
            acc = 0.0 if t < t_r else -a
            v_new = max(v + acc * dt, 0.0)
            x += 0.5 * (v + v_new) * dt  # trapezoid: exact for piecewise constant acceleration away from switches
            v, t = v_new, t + dt
        assert stopping_distance_mm(v0, t_r, a) == pytest.approx(x, abs=2 * v0 * dt)

    def test_seed_look_ahead(self):
        v = SEED_EXAMPLE.speed_mm_s
        assert v == pytest.approx(10_000_000 / 3600)
        for a in (0.1 * STANDARD_GRAVITY_MM_S2, 0.5 * STANDARD_GRAVITY_MM_S2):
            assert stopping_distance_mm(v, reaction_time_for_s(8400.0, v, a), a) == pytest.approx(8400.0)
        assert np.isnan(reaction_time_for_s(100.0, v, 1000.0))  # braking alone needs 3.9 m


def brute_force_detect(h, valid, t, r, c, frac, tiled):
    R, C = h.shape
    if tiled:
        out = np.zeros((R // r, C // c), dtype=bool)
        for I in range(R // r):
            for J in range(C // c):
                vals = [h[I * r + i, J * c + j] for i in range(r) for j in range(c) if valid[I * r + i, J * c + j]]
                out[I, J] = len(vals) >= frac * r * c - 1e-9 and len(vals) > 0 and sum(vals) / len(vals) > t
        return out
    out = np.zeros((R, C), dtype=bool)
    for i0 in range(R - r + 1):
        for j0 in range(C - c + 1):
            vals = [h[i0 + i, j0 + j] for i in range(r) for j in range(c) if valid[i0 + i, j0 + j]]
            out[i0 + (r - 1) // 2, j0 + (c - 1) // 2] = (len(vals) >= frac * r * c - 1e-9 and len(vals) > 0
                                                         and sum(vals) / len(vals) > t)
    return out


class TestDetector:
    @pytest.fixture
    def scene(self):
        rng = np.random.default_rng(5)
        h = 20.0 * rng.standard_normal((24, 31))
        h[10:15, 12:18] += 300.0  # a box
        h[rng.random(h.shape) < 0.1] = np.nan  # no range
        mask = rng.random(h.shape) > 0.05
        return h, mask

    @pytest.mark.parametrize("window", [1, 3, (2, 4), (5, 3)])
    @pytest.mark.parametrize("frac", [1.0, 0.6])
    @pytest.mark.parametrize("tiled", [False, True])
    def test_against_brute_force(self, scene, window, frac, tiled):
        h, mask = scene
        r, c = (window, window) if np.ndim(window) == 0 else window
        valid = np.isfinite(h) & mask
        got = detect_obstacles(h, mask, threshold_mm=150.0, window_px=window, min_valid_fraction=frac, tiled=tiled)
        assert np.array_equal(got, brute_force_detect(h, valid, 150.0, r, c, frac, tiled))

    def test_box_found_and_ground_quiet(self, scene):
        h, _ = scene
        h = np.nan_to_num(h, nan=0.0)
        got = detect_obstacles(h, None, threshold_mm=150.0, window_px=3)
        assert got[12, 14] and got[11:14, 13:17].all()
        assert not got[:8].any() and not got[17:].any()


class TestDetectionModel:
    def test_ground_row_and_probabilities(self):
        kw = {"rows_px": 120, "cols_px": 128, "fov_deg": FOV, "baseline_mm": B_MM, "sigma_d_px": 0.2,
              "camera_height_mm": 1500.0, "pitch_deg": 6.0, "threshold_mm": 150.0, "window_px": 2, "n_windows": 500}
        Z = ground_depth_mm(8000.0, 1500.0, 6.0)
        m = detection_model(Z, 300.0, **kw)
        f = focal_length_px_for(128, FOV)
        # the row returned images the ground at Z: zero height there by the geometry
        y_n = row_ray(m["row_px"], 120, f)
        assert world_height(Z, y_n, 1500.0, 6.0) == pytest.approx(0.0, abs=1e-6) and m["in_view"]
        sg = height_sigma_mm(Z, 0.2, f, B_MM, 1500.0, 6.0, window_px=2)
        assert m["sigma_h_mm"] == pytest.approx(sg)
        assert m["p_fa"] == pytest.approx(norm.sf(150.0 / sg))
        assert m["p_d"] == pytest.approx(norm.cdf((300.0 - 150.0) / (sg * 1200.0 / 1500.0)))
        assert m["expected_fa"] == pytest.approx(500 * m["p_fa"])

    def test_horizontal_distance_to_depth(self):
        # the ground point D ahead, in camera coordinates, has depth Z
        H, p, D = 1800.0, 10.0, 9000.0
        Z = ground_depth_mm(D, H, p)
        th = math.radians(p)
        y_n = (H / Z - math.sin(th)) / math.cos(th)
        assert world_height(Z, y_n, H, p) == pytest.approx(0.0, abs=1e-9)
        assert Z * (math.cos(th) - y_n * math.sin(th)) == pytest.approx(D)  # forward horizontal distance


class TestSeedExample:
    def test_rows_reproduce_the_fitted_numbers(self):
        a = seed_example_assumptions()
        by = {(r.quantity, r.resolution): r for r in a.rows}
        assert by[("P_D (30 cm at 8.4 m)", "60x64")].model == pytest.approx(0.89, abs=1e-9)
        assert by[("expected false alarms", "60x64")].model == pytest.approx(9.0, rel=1e-9)
        assert by[("expected false alarms", "120x128")].model == pytest.approx(0.03, rel=1e-9)
        # the check, not fitted: sigma_h halves per level with one threshold, so P_D(120) = Phi(2 Phi^-1(0.89))
        assert by[("P_D (30 cm at 8.4 m)", "120x128")].model == pytest.approx(norm.cdf(2 * norm.ppf(0.89)), rel=1e-9)
        assert by[("P_D (30 cm at 8.4 m)", "120x128")].agrees
        assert by[("look-ahead (stopping distance) at 10 km/h", "-")].model == pytest.approx(8400.0)
        assert not by[("sigma_Z at 20 m", "60x64")].agrees and by[("sigma_Z at 20 m", "120x128")].agrees
        assert a.n_windows[1] == pytest.approx(4 * a.n_windows[0])

    def test_fitted_values_reproduce_through_detection_model(self):
        a = seed_example_assumptions(camera_height_mm=1700.0, window_px=3, windows_ratio=1.0)
        for (rows, cols), N, pd, fa in zip(SEED_EXAMPLE.resolutions_px, a.n_windows, SEED_EXAMPLE.p_d,
                                           SEED_EXAMPLE.expected_fa):
            m = detection_model(a.Z_mm, 300.0, rows_px=rows, cols_px=cols, fov_deg=FOV, baseline_mm=B_MM,
                                sigma_d_px=a.sigma_d_px, camera_height_mm=1700.0, pitch_deg=a.pitch_deg,
                                threshold_mm=a.threshold_mm, window_px=3, n_windows=N)
            assert m["expected_fa"] == pytest.approx(fa, rel=1e-8)
            assert m["p_d"] == pytest.approx(pd, abs=0.005)


class TestValidation:
    @pytest.mark.parametrize("call,name", [
        (lambda: focal_length_px_for(0, 40), "cols_px"),
        (lambda: focal_length_px_for(64, 180), "fov_deg"),
        (lambda: triangulate_depth_mm(1.0, -1.0, 350), "f_px"),
        (lambda: depth_sigma_mm(1000.0, 0.05, 80.0, 0.0), "baseline_mm"),
        (lambda: depth_sigma_mm(1000.0, -0.05, 80.0, 350.0), "sigma_d_px"),
        (lambda: height_sigma_mm(1000.0, 0.05, 80.0, 350.0, -5.0, 0.0), "camera_height_mm"),
        (lambda: height_sigma_mm(1000.0, 0.05, 80.0, 350.0, 1500.0, 95.0), "pitch_deg"),
        (lambda: height_sigma_mm(1000.0, 0.05, 80.0, 350.0, 1500.0, 5.0, 10), "rows_px"),
        (lambda: effective_n(0), "window_px"),
        (lambda: effective_n((3, 2.5)), "window_px"),
        (lambda: effective_n(3, 1.5), "correlation"),
        (lambda: effective_n(3, ([0.5, 0.2], [1.0])), "rho_x"),
        (lambda: p_detection(300.0, 100.0, 0.0), "sigma_mm"),
        (lambda: p_false_alarm(100.0, np.nan), "sigma_mm"),
        (lambda: expected_false_alarms(-1, 0.1), "n_windows"),
        (lambda: expected_false_alarms(10, 1.5), "p_fa"),
        (lambda: stopping_distance_mm(-1.0, 1.0, 1000.0), "speed_mm_s"),
        (lambda: stopping_distance_mm(1000.0, -1.0, 1000.0), "reaction_time_s"),
        (lambda: stopping_distance_mm(1000.0, 1.0, 0.0), "deceleration_mm_s2"),
        (lambda: detect_obstacles(np.zeros(5), None, threshold_mm=1.0, window_px=1), "height_map_mm"),
        (lambda: detect_obstacles(np.zeros((5, 5)), np.ones((4, 5)), threshold_mm=1.0, window_px=1), "valid_mask"),
        (lambda: detect_obstacles(np.zeros((5, 5)), None, threshold_mm=np.nan, window_px=1), "threshold_mm"),
        (lambda: detect_obstacles(np.zeros((5, 5)), None, threshold_mm=1.0, window_px=2, min_valid_fraction=0),
         "min_valid_fraction"),
        (lambda: independent_windows((10,), 2), "region_px"),
        (lambda: detection_model(8000.0, 300.0, rows_px=60, cols_px=64, fov_deg=40, baseline_mm=350,
                                 sigma_d_px=0.05, camera_height_mm=2000, pitch_deg=5, threshold_mm=150,
                                 window_px=1, n_windows=10, signal_fraction=1.5), "signal_fraction"),
    ])
    def test_error_names_the_argument(self, call, name):
        with pytest.raises(ValueError, match=name):
            call()

    def test_singular_inputs_give_nan_silently(self, recwarn):
        assert np.isnan(depth_sigma_mm(-1.0, 0.05, 80.0, 350.0))
        assert np.isnan(height_sigma_mm(0.0, 0.05, 80.0, 350.0, 1500.0, 5.0))
        assert np.isnan(triangulate_depth_mm(0.0, 80.0, 350.0))
        assert len(recwarn) == 0


# -- pyramid levels: the principal point moves by (1 - 2^-l) / 2 px (REDUCE keeps pixels 0, 2^l, ...) ------
@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_rows_at_a_pyramid_level_match_the_scenes_rays(level):
    """row_ray, height_sigma_mm(row_px) and detection_model's row_px at a reduced level against S2's
    camera_rays (an independent construction: full-resolution ray through the reduced pixel's centre)."""
    from vtcsuite.scenes.stereo_spec import camera_rays, load_stereo_spec, rig_rotation, stereo_truth

    spec = load_stereo_spec("stereo_gravel").with_overrides({"rig.rows_px": 96, "rig.cols_px": 128,
                                                             "rig.levels": [1, 2, 3], "obstacles": []})
    rows, cols = spec.level_shape(level)
    f = spec.focal_length_px(level)
    _, dirs = camera_rays(spec, level)
    d_cam = dirs @ rig_rotation(spec.pitch_deg)  # back to the camera frame (R^T d per row)
    y_n = d_cam[:, 0, 1] / d_cam[:, 0, 2]
    i = np.arange(rows)
    assert row_ray(i, rows, f, level=level) == pytest.approx(y_n, abs=1e-12)
    if level:  # without the level the rows are off by (1 - 2^-l) / 2 px
        assert np.abs(row_ray(i, rows, f) - y_n).max() == pytest.approx((1 - 2.0 ** -level) / 2 / f, rel=1e-9)
    H, p = spec.camera_height_mm, spec.pitch_deg
    g = d_cam[:, 0, 1] * math.cos(math.radians(p)) + math.sin(math.radians(p))  # down per mm of depth
    Z = np.full(rows, 9000.0)
    assert height_sigma_mm(Z, 0.1, f, B_MM, H, p, i, rows_px=rows, level=level) == pytest.approx(
        np.abs(g) * depth_sigma_mm(Z, 0.1, f, B_MM), rel=1e-12)
    # the model places the ground at depth Z on the row whose truth has that depth
    t = stereo_truth(spec, level)
    col = cols // 2
    m = detection_model(t["depth_mm"][:, col], 300.0, rows_px=rows, cols_px=cols, fov_deg=spec.fov_deg,
                        baseline_mm=spec.baseline_mm, sigma_d_px=0.1, camera_height_mm=H, pitch_deg=p,
                        threshold_mm=200.0, window_px=1, n_windows=100, level=level)
    assert m["row_px"] == pytest.approx(i, abs=1e-9) and np.all(m["in_view"])
    with pytest.raises(ValueError, match="level"):
        row_ray(i, rows, f, level=-1)


def test_seed_rows_are_found_by_key_and_their_labels_come_from_the_seed_example():
    """A reader looks a row up by its key (a label typed twice could drift and drop a finding silently);
    the labels quote SEED_EXAMPLE, and a missing row is a KeyError naming it."""
    import dataclasses

    from vtcsuite.analysis.stereo_model import (ROW_P_D, ROW_SIGMA_Z, SEED_EXAMPLE, seed_example_assumptions,
                                                seed_row)

    a = seed_example_assumptions()
    assert all(r.key for r in a.rows)
    r = seed_row(a.rows, ROW_P_D, "60 x 64")
    assert r.quantity == f"P_D ({SEED_EXAMPLE.obstacle_height_mm / 10:g} cm at {SEED_EXAMPLE.lookahead_mm / 1000:g} m)"
    d = seed_row([dataclasses.asdict(x) for x in a.rows], ROW_SIGMA_Z, "120x128")
    assert d["quantity"] == f"sigma_Z at {SEED_EXAMPLE.sigma_range_at_mm / 1000:g} m" and d["agrees"]
    with pytest.raises(KeyError, match="no row 'p_d' at '30x32'"):
        seed_row(a.rows, ROW_P_D, "30x32")
