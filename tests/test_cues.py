"""Cue theory (Eqs. 1, 2, A4-A6, B7) against independent routes: finite differences of Eq. 1,
numerical roots, hand-computed values, and the closed-form special cases."""

import numpy as np
import pytest
from scipy.optimize import brentq

from vtcsuite.analysis import (blur_radius, blur_radius_rate, blur_relative_rate, point_kinematics, tvtc,
                               tvtc_field, vtc, vtc_field, zero_tvtc_angle)


def trajectory(t, R_init, v0, a):
    """R(t) = R_init + v0 t + a t^2 / 2 and its exact derivatives."""
    return R_init + v0 * t + 0.5 * a * t**2, v0 + a * t, np.full_like(t, a)


class TestVTC:
    def test_hand_value(self):
        # R = 400, R0 = 200, Rdot = -10: VTC = 200*10 / (400*200) = 0.025 1/s
        assert vtc(400.0, -10.0, 200.0) == pytest.approx(0.025, rel=1e-15)

    def test_sign_approach_and_recede(self):
        assert vtc(500.0, -1.0, 200.0) > 0
        assert vtc(500.0, +1.0, 200.0) < 0

    def test_nan_at_and_inside_clearance(self):
        out = vtc(np.array([100.0, 200.0, 200.0 + 1e-9, 300.0]), -10.0, 200.0)
        assert np.isnan(out[0]) and np.isnan(out[1])
        assert np.isfinite(out[2]) and np.isfinite(out[3])

    def test_no_warnings_for_singular_entries(self, recwarn):
        vtc(np.array([0.0, 200.0, np.nan, np.inf]), -1.0, 200.0)
        tvtc(np.array([0.0, 200.0, np.nan]), -1.0, 0.0, 200.0)
        zero_tvtc_angle(np.array([0.0, 200.0, np.nan]), 200.0)
        assert len(recwarn) == 0

    @pytest.mark.parametrize("R0", [0.0, -5.0, np.nan])
    def test_bad_R0_names_the_value(self, R0):
        with pytest.raises(ValueError, match="R0"):
            vtc(400.0, -1.0, R0)
        with pytest.raises(ValueError, match="R0"):
            tvtc(400.0, -1.0, 0.0, R0)
        with pytest.raises(ValueError, match="R0"):
            zero_tvtc_angle(400.0, R0)

    def test_broadcasting_nd(self):
        R = np.linspace(250, 900, 24).reshape(2, 3, 4)
        Rd = np.array([-5.0, -10.0, -20.0, 3.0])
        out = vtc(R, Rd, 200.0)
        assert out.shape == (2, 3, 4)
        assert out[1, 2, 3] == pytest.approx(-200 * 3.0 / (R[1, 2, 3] * (R[1, 2, 3] - 200)))

    def test_inf_range_gives_zero(self):
        assert vtc(np.inf, -10.0, 200.0) == 0.0

    def test_scalar_in_scalar_out(self):
        assert np.ndim(vtc(300.0, -1.0, 200.0)) == 0

    def test_equals_minus_relative_blur_rate(self):
        R = np.linspace(210, 2000, 50)
        Rd = -np.linspace(1, 30, 50)
        k = 37.5
        ratio = blur_radius_rate(R, Rd, k) / blur_radius(R, 200.0, k)  # Eq. A5 / Eq. A4
        np.testing.assert_allclose(vtc(R, Rd, 200.0), -ratio, rtol=1e-12)
        np.testing.assert_allclose(blur_relative_rate(R, Rd, 200.0), ratio, rtol=1e-12)


class TestTVTC:
    @pytest.mark.parametrize("a", [0.0, 3.0, -4.0, 25.0])
    def test_matches_finite_difference_of_vtc(self, a):
        """Eq. 2 equals d/dt of Eq. 1 along R(t) with non-zero acceleration (central differences)."""
        R0 = 200.0
        t = np.linspace(0.0, 8.0, 81)
        R, Rd, Rdd = trajectory(t, 900.0, -60.0, a)
        assert np.all(R > R0)
        h = 1e-4
        Rp, Rdp, _ = trajectory(t + h, 900.0, -60.0, a)
        Rm, Rdm, _ = trajectory(t - h, 900.0, -60.0, a)
        fd = (vtc(Rp, Rdp, R0) - vtc(Rm, Rdm, R0)) / (2 * h)
        np.testing.assert_allclose(tvtc(R, Rd, Rdd, R0), fd, rtol=1e-6, atol=1e-12)

    def test_constant_speed_special_case(self):
        R0 = 200.0
        R = np.linspace(201, 5000, 300)
        Rd = -17.0
        expected = R0 * Rd**2 * (2 * R - R0) / (R**2 * (R - R0) ** 2)
        np.testing.assert_allclose(tvtc(R, Rd, 0.0, R0), expected, rtol=1e-12)
        assert np.all(tvtc(R, Rd, 0.0, R0) > 0)

    def test_nan_inputs_propagate(self):
        out = tvtc(np.array([400.0, np.nan, 400.0]), np.array([-1.0, -1.0, np.nan]), 0.0, 200.0)
        assert np.isfinite(out[0]) and np.isnan(out[1]) and np.isnan(out[2])


class TestBlur:
    def test_hand_values(self):
        # a = 4 mm, f_px = 500 px: k = 2000 px mm; R = 400, R0 = 200: sigma = 2000 * (1/200 - 1/400) = 5 px
        assert blur_radius(400.0, 200.0, 4 * 500) == pytest.approx(5.0)
        assert blur_radius(200.0, 200.0, 2000) == 0.0
        assert blur_radius(100.0, 200.0, 2000) == pytest.approx(-10.0)  # in front of the focal plane
        assert blur_radius(np.inf, 200.0, 2000) == pytest.approx(10.0)

    def test_rate_matches_finite_difference(self):
        t = np.linspace(0, 5, 11)
        R, Rd, _ = trajectory(t, 900.0, -50.0, 7.0)
        h = 1e-5
        fd = (blur_radius(trajectory(t + h, 900.0, -50.0, 7.0)[0], 200.0, 123.0)
              - blur_radius(trajectory(t - h, 900.0, -50.0, 7.0)[0], 200.0, 123.0)) / (2 * h)
        np.testing.assert_allclose(blur_radius_rate(R, Rd, 123.0), fd, rtol=1e-7)

    def test_relative_rate_free_of_k(self):
        R, Rd = np.linspace(300, 900, 7), -10.0
        r1 = blur_radius_rate(R, Rd, 1.0) / blur_radius(R, 200.0, 1.0)
        r2 = blur_radius_rate(R, Rd, 1e4) / blur_radius(R, 200.0, 1e4)
        np.testing.assert_allclose(r1, r2, rtol=1e-12)


class TestZeroTVTCAngle:
    def test_limit(self):
        """R >> R0: theta = arccos(1/sqrt(3)) = 54.7356 deg (Appendix B)."""
        assert zero_tvtc_angle(np.inf, 200.0) == pytest.approx(54.73561, abs=1e-5)
        assert zero_tvtc_angle(1e9, 200.0) == pytest.approx(54.7356, abs=1e-4)

    @pytest.mark.parametrize("R", [201.0, 250.0, 400.0, 900.0, 5000.0])
    def test_matches_numerical_root_on_circle(self, R):
        """Root of TVTC(theta) = 0 along a circle of radius R around an observer in uniform motion."""
        R0, v = 200.0, 35.0

        def f(theta_deg):
            Rd, Rdd = point_kinematics(R, theta_deg, v)
            return tvtc(R, Rd, Rdd, R0)

        root = brentq(f, 1e-6, 90.0, xtol=1e-12)
        assert zero_tvtc_angle(R, R0) == pytest.approx(root, abs=1e-8)
        # and the mirror root behind the observer
        assert brentq(f, 90.0, 180.0 - 1e-6, xtol=1e-12) == pytest.approx(180.0 - root, abs=1e-8)

    def test_independent_of_speed(self):
        R0, R, th = 200.0, 600.0, zero_tvtc_angle(600.0, 200.0)
        for v in (0.1, 1.0, 1000.0):
            Rd, Rdd = point_kinematics(R, th, v)
            assert abs(tvtc(R, Rd, Rdd, R0)) < 1e-12 * v**2

    def test_nan_inside_and_nd(self):
        out = zero_tvtc_angle(np.array([[100.0, 400.0], [np.nan, 1e6]]), 200.0)
        assert out.shape == (2, 2)
        assert np.isnan(out[0, 0]) and np.isnan(out[1, 0])
        # the cone opens from 90 deg at R0 towards 54.7356 deg far away
        assert 90 > out[0, 1] > out[1, 1] > 54.7356


class TestVisualFields:
    def test_kinematics_match_finite_differences_of_geometry(self):
        """R_dot, R_ddot of a static point seen from an observer moving along +x at speed v."""
        v, P = 40.0, np.array([300.0, 420.0])
        rng = lambda t: np.hypot(P[0] - v * t, P[1])  # noqa: E731
        h = 1e-3
        R = rng(0.0)
        th = np.degrees(np.arctan2(P[1], P[0]))
        Rd, Rdd = point_kinematics(R, th, v)
        assert Rd == pytest.approx((rng(h) - rng(-h)) / (2 * h), rel=1e-8)
        assert Rdd == pytest.approx((rng(h) - 2 * R + rng(-h)) / h**2, rel=1e-5)

    def test_field_symmetry_and_signs(self):
        x = np.linspace(-900, 900, 61)
        X, Y = np.meshgrid(x, x)
        V, T = vtc_field(X, Y, 100.0, 200.0), tvtc_field(X, Y, 100.0, 200.0)
        np.testing.assert_array_equal(np.isnan(V), np.hypot(X, Y) <= 200.0)
        np.testing.assert_allclose(V, V[::-1, :], equal_nan=True)  # symmetric about the heading
        ahead, behind = (X > 0) & (np.hypot(X, Y) > 200), (X < 0) & (np.hypot(X, Y) > 200)
        assert np.all(V[ahead] > 0) and np.all(V[behind] < 0)
        # TVTC is positive along the heading axis, negative abeam (Figure 4b)
        assert tvtc_field(600.0, 0.0, 100.0, 200.0) > 0 and tvtc_field(-600.0, 0.0, 100.0, 200.0) > 0
        assert tvtc_field(0.0, 600.0, 100.0, 200.0) < 0
        assert np.nanmax(np.abs(T - T[::-1, :])) == 0
