"""The decision layer (analysis/navigation.py) against closed forms of Eqs. 1, 2 and B7, brute-force
root finds and loops over analysis.cues, and hand-built fixation configurations."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vtcsuite.analysis.cues import point_kinematics, tvtc, vtc, zero_tvtc_angle
from vtcsuite.analysis.navigation import (
    ControllerParams,
    Decision,
    Thresholds,
    TTCParams,
    Zone,
    classify,
    classify_ttc,
    clearance_for_vtc_threshold,
    decide,
    decide_ttc,
    fixated_divergence_ttc_s,
    iso_vtc_range_mm,
    threat_half_angle_deg,
    ttc_threshold_s_for_clearance,
    tvtc_threshold_for_cone,
    vtc_threshold_for_clearance,
    zone_field,
)
from vtcsuite.analysis.ttc import first_order_coefficients, ttc_two_over_div

R0, V, D = 200.0, 100.0, 400.0  # clearance sphere (mm), speed (mm/s), reaction clearance dead ahead (mm)


def cues_at(R, theta_deg, v=V, R0=R0):
    """True VTC, TVTC of a static point at range R, angle theta from the heading (uniform translation)."""
    R_dot, R_ddot = point_kinematics(R, theta_deg, v)
    return float(vtc(R, R_dot, R0)), float(tvtc(R, R_dot, R_ddot, R0))


def params(max_turn_deg=20.0, **kw):
    return ControllerParams(Thresholds.from_clearance(D, R0, V), max_turn_deg=max_turn_deg,
                            cruise_speed_mm_s=V, min_speed_mm_s=10.0, **kw)


def fixations(points):
    """(directions, vtc, tvtc) for a list of (direction_deg, range_mm) fixation points."""
    d = np.array([p[0] for p in points], dtype=float)
    c = np.array([cues_at(r, abs(a)) for a, r in points])
    return d, c[:, 0], c[:, 1]


class TestThresholdReadings:
    def test_worked_example(self):
        # R0 = 200 mm, v = 100 mm/s, D = 400 mm: 200 * 100 / (400 * 200) = 0.25 1/s
        assert vtc_threshold_for_clearance(400.0, 200.0, 100.0) == pytest.approx(0.25, rel=1e-15)
        assert ttc_threshold_s_for_clearance(400.0, 100.0) == pytest.approx(4.0, rel=1e-15)

    @pytest.mark.parametrize("D", [200.5, 250.0, 400.0, 1000.0, 5000.0])
    @pytest.mark.parametrize("v", [10.0, 100.0, 750.0])
    def test_threshold_is_vtc_dead_ahead_and_round_trips(self, D, v):
        thr = vtc_threshold_for_clearance(D, R0, v)
        assert thr == pytest.approx(float(vtc(D, -v, R0)), rel=1e-12)
        assert clearance_for_vtc_threshold(thr, R0, v) == pytest.approx(D, rel=1e-12)
        assert vtc_threshold_for_clearance(clearance_for_vtc_threshold(thr, R0, v), R0, v) == pytest.approx(thr,
                                                                                                          rel=1e-12)

    def test_ttc_threshold_is_ttc_dead_ahead(self):
        R_dot, _ = point_kinematics(D, 0.0, V)
        assert ttc_threshold_s_for_clearance(D, V) == pytest.approx(-D / float(R_dot), rel=1e-15)

    @pytest.mark.parametrize("vtc_per_s", [0.05, 0.25, 2.0, -0.25])
    def test_iso_vtc_range_against_root_find(self, vtc_per_s):
        thetas = np.array([0.0, 10.0, 35.0, 60.0, 85.0]) if vtc_per_s > 0 else np.array([95.0, 120.0, 180.0])
        got = iso_vtc_range_mm(vtc_per_s, thetas, R0, V)
        for th, R in zip(thetas, got):
            f = lambda r, th=th: float(vtc(r, point_kinematics(r, th, V)[0], R0)) - vtc_per_s
            ref = brentq(f, R0 * (1 + 1e-12), 1e7, xtol=1e-12, rtol=1e-14)
            assert R == pytest.approx(ref, rel=1e-10)

    def test_iso_vtc_no_surface_on_the_wrong_side(self):
        assert np.all(np.isnan(iso_vtc_range_mm(0.25, [100.0, 180.0], R0, V)))
        assert np.all(np.isnan(iso_vtc_range_mm(-0.25, [0.0, 45.0], R0, V)))

    def test_iso_vtc_dead_ahead_is_the_clearance(self):
        thr = vtc_threshold_for_clearance(D, R0, V)
        assert iso_vtc_range_mm(thr, 0.0, R0, V) == pytest.approx(D, rel=1e-14)

    def test_zero_tvtc_threshold_is_the_B7_cone(self):
        for R in [250.0, 400.0, 1e4]:
            th0 = float(zero_tvtc_angle(R, R0))
            scale = cues_at(R, 0.0)[1]  # TVTC dead ahead at that range
            assert abs(tvtc_threshold_for_cone(th0, R, R0, V)) <= 1e-9 * scale
            assert float(threat_half_angle_deg(0.0, R, R0, V)) == pytest.approx(th0, rel=1e-12)

    @pytest.mark.parametrize("angle", [5.0, 30.0, 50.0, 70.0])
    def test_cone_threshold_round_trips(self, angle):
        tau = tvtc_threshold_for_cone(angle, D, R0, V)
        assert float(threat_half_angle_deg(tau, D, R0, V)) == pytest.approx(angle, rel=1e-9)
        # the cone narrows as the threshold grows
        assert float(threat_half_angle_deg(tau + 1e-4, D, R0, V)) < angle

    def test_nonzero_tvtc_threshold_cone_depends_on_speed(self):
        tau = tvtc_threshold_for_cone(30.0, D, R0, V)
        assert float(threat_half_angle_deg(tau, D, R0, V / 2)) != pytest.approx(30.0, abs=1.0)
        assert float(threat_half_angle_deg(0.0, D, R0, V / 2)) == pytest.approx(
            float(threat_half_angle_deg(0.0, D, R0, V)), rel=1e-14)


class TestZones:
    th = Thresholds.from_clearance(D, R0, V)

    def test_point_on_heading(self):
        R = 300.0
        vt, tv = cues_at(R, 0.0)
        assert vt == pytest.approx(R0 * V / (R * (R - R0)), rel=1e-14)
        assert tv > 0
        assert classify(vt, tv, self.th) == Zone.THREAT
        # beyond the clearance dead ahead: below the threshold
        assert classify(*cues_at(D * 1.01, 0.0), self.th) == Zone.SAFE

    def test_point_abeam(self):
        vt, tv = cues_at(300.0, 90.0)
        assert abs(vt) <= 1e-15 * R0 * V / (300.0 * 100.0)
        assert classify(vt, tv, self.th) == Zone.SAFE

    @pytest.mark.parametrize("R", [260.0, 350.0])
    def test_zero_tvtc_cone_separates_passing_from_threat(self, R):
        th0 = float(zero_tvtc_angle(R, R0))
        vt, tv = cues_at(R, th0)
        scale = cues_at(R, 0.0)[1]
        assert abs(tv) <= 1e-9 * scale
        th = Thresholds(0.5 * vt)  # the point lies inside the danger surface, so the TVTC decides
        assert classify(vt, 0.0, th) == Zone.PASSING  # TVTC == threshold is PASSING
        assert classify(*cues_at(R, th0 - 0.5), th) == Zone.THREAT
        assert classify(*cues_at(R, th0 + 0.5), th) == Zone.PASSING

    def test_undefined_and_nan_tvtc(self):
        z = classify([np.nan, 0.1, 1.0, 1.0], [1.0, np.nan, np.nan, -1.0], self.th)
        assert list(z) == [Zone.UNDEFINED, Zone.SAFE, Zone.THREAT, Zone.PASSING]

    def test_classify_broadcasts(self):
        assert classify(np.ones((3, 1)), np.array([-1.0, 1.0]), self.th).shape == (3, 2)

    def test_zone_field_against_loop_over_cues(self):
        x, y = np.meshgrid(np.linspace(-900, 900, 37), np.linspace(-700, 700, 29))
        got = zone_field(x, y, V, R0, self.th)
        for (i, j), z in np.ndenumerate(got):
            R, th = math.hypot(x[i, j], y[i, j]), math.degrees(math.atan2(abs(y[i, j]), x[i, j]))
            if R <= R0:
                assert z == Zone.UNDEFINED
                continue
            vt, tv = cues_at(R, th)
            if vt <= self.th.vtc_per_s:
                ref = Zone.SAFE
            else:
                ref = Zone.THREAT if tv > 0 else Zone.PASSING
            assert z == ref, (x[i, j], y[i, j])
        assert {int(z) for z in np.unique(got)} == {-1, 0, 1, 2}

    def test_ttc_zones(self):
        z = classify_ttc([np.nan, -1.0, 0.0, 1.0, 4.0, np.inf], 4.0)
        assert list(z) == [Zone.UNDEFINED, Zone.SAFE, Zone.SAFE, Zone.THREAT, Zone.SAFE, Zone.SAFE]


class TestDecide:
    def test_turns_toward_lower_vtc_asymmetric(self):
        # obstacle dead ahead at 300 mm (THREAT); the left point is farther than the right one
        d, vt, tv = fixations([(-45.0, 400.0), (0.0, 300.0), (45.0, 700.0)])
        dec = decide(d, vt, tv, params(max_turn_deg=20.0), V)
        assert isinstance(dec, Decision)
        assert dec.zones[1] == Zone.THREAT and dec.ranking[0] == 1
        assert dec.target_index == 2 and dec.turn_deg == 20.0
        # mirrored world: mirrored decision
        d2, vt2, tv2 = fixations([(-45.0, 700.0), (0.0, 300.0), (45.0, 400.0)])
        dec2 = decide(d2, vt2, tv2, params(max_turn_deg=20.0), V)
        assert dec2.turn_deg == -20.0 and dec2.target_index == 0

    def test_turn_limited_and_not_overshooting(self):
        d, vt, tv = fixations([(-30.0, 400.0), (0.0, 300.0), (30.0, 900.0)])
        assert decide(d, vt, tv, params(max_turn_deg=10.0), V).turn_deg == 10.0
        assert decide(d, vt, tv, params(max_turn_deg=90.0), V).turn_deg == 30.0

    def test_lowest_vtc_wins_over_the_nearer_direction(self):
        # the far-off direction (70 deg) has the lower VTC even though 20 deg needs less turn
        d, vt, tv = fixations([(0.0, 300.0), (20.0, 500.0), (70.0, 500.0)])
        assert vt[2] < vt[1]
        dec = decide(d, vt, tv, params(max_turn_deg=90.0), V)
        assert dec.target_index == 2 and dec.turn_deg == 70.0

    def test_symmetric_tie_goes_left_whatever_the_order(self):
        pts = [(-40.0, 600.0), (0.0, 300.0), (40.0, 600.0)]
        for order in ([0, 1, 2], [2, 1, 0], [1, 0, 2]):
            d, vt, tv = fixations([pts[i] for i in order])
            dec = decide(d, vt, tv, params(), V)
            assert dec.turn_deg == 20.0 and d[dec.target_index] == 40.0

    def test_all_safe_keeps_heading_and_cruises(self):
        d, vt, tv = fixations([(-30.0, 3000.0), (0.0, 5000.0), (30.0, 3000.0)])
        dec = decide(d, vt, tv, params(), 50.0)
        assert np.all(dec.zones == Zone.SAFE)
        assert dec.turn_deg == 0.0 and dec.target_index == -1 and dec.ranking == ()
        assert dec.speed_mm_s == V  # speeds up to cruise

    def test_passing_only_steers_only_on_request(self):
        R = 230.0  # close, at 80 deg: above the VTC threshold, outside the cone
        d, vt, tv = fixations([(0.0, 5000.0), (-80.0, R)])
        assert vt[1] > params().thresholds.vtc_per_s
        dec = decide(d, vt, tv, params(), V)
        assert dec.zones[1] == Zone.PASSING and dec.turn_deg == 0.0 and dec.ranking == (1,)
        dec = decide(d, vt, tv, params(steer_on_passing=True), V)
        assert dec.target_index == 0 and dec.turn_deg == 0.0  # straight ahead is the lowest VTC
        d, vt, tv = fixations([(-20.0, 5000.0), (-80.0, R), (30.0, 5000.0)])
        assert decide(d, vt, tv, params(steer_on_passing=True), V).turn_deg == 20.0  # tie: left

    def test_free_direction_is_preferred(self):
        d, vt, tv = fixations([(-30.0, 2000.0), (0.0, 300.0), (30.0, 2000.0)])
        vt[2], tv[2] = np.nan, np.nan
        dec = decide(d, vt, tv, params(), V, has_point=np.array([True, True, False]))
        assert dec.zones[2] == Zone.SAFE and dec.target_index == 2 and dec.turn_deg == 20.0

    def test_undefined_is_worst_and_avoided(self):
        d, vt, tv = fixations([(-30.0, 2000.0), (0.0, 1500.0), (30.0, 2500.0)])
        vt[2], tv[2] = np.nan, np.nan  # a point inside the clearance sphere
        dec = decide(d, vt, tv, params(), V)
        assert dec.zones[2] == Zone.UNDEFINED and dec.ranking[0] == 2
        assert dec.target_index == 0 and dec.turn_deg == -20.0
        assert dec.speed_mm_s == params().min_speed_mm_s

    def test_ranking_threat_before_passing_then_by_vtc(self):
        d, vt, tv = fixations([(85.0, 205.0), (0.0, 350.0), (10.0, 300.0), (-80.0, 5000.0)])
        dec = decide(d, vt, tv, params(), V)
        assert dec.zones[0] == Zone.PASSING and vt[0] > vt[2] > vt[1]
        assert dec.ranking == (2, 1, 0)

    def test_speed_puts_worst_vtc_at_the_threshold(self):
        p = params()
        pts = [(-30.0, 600.0), (0.0, 330.0), (30.0, 800.0)]
        d, vt, tv = fixations(pts)
        dec = decide(d, vt, tv, p, V)
        assert p.min_speed_mm_s < dec.speed_mm_s < p.cruise_speed_mm_s
        new_worst = max(cues_at(r, abs(a), v=dec.speed_mm_s)[0] for a, r in pts)
        assert new_worst == pytest.approx(p.thresholds.vtc_per_s, rel=1e-12)

    def test_speed_monotone_in_worst_vtc(self):
        p = params()
        speeds = [decide([0.0], [w], [1.0], p, V).speed_mm_s for w in np.linspace(-0.5, 5.0, 200)]
        assert np.all(np.diff(speeds) <= 0)
        assert speeds[0] == p.cruise_speed_mm_s and speeds[-1] == p.min_speed_mm_s

    def test_speed_law_keeps_the_clearance_dead_ahead(self):
        # v = VTC* R (R - R0) / R0 makes (R - R0)/R decay as exp(-VTC* t): R never crosses R0
        p = ControllerParams(Thresholds.from_clearance(D, R0, V), 10.0, V, 1e-9)
        R, v, dt = 350.0, V, 1e-3
        for _ in range(3000):
            v = decide([0.0], [cues_at(R, 0.0, v)[0]], [0.0], p, v).speed_mm_s
            R -= v * dt
        t = 3000 * dt
        ref = (350.0 - R0) / 350.0 * math.exp(-p.thresholds.vtc_per_s * t)
        assert (R - R0) / R == pytest.approx(ref, rel=5e-3)
        assert R > R0

    def test_limits_hold_on_random_cues(self):
        rng = np.random.default_rng(12)
        p = params(max_turn_deg=7.5)
        for _ in range(200):
            n = int(rng.integers(1, 8))
            d = rng.uniform(-120, 120, n)
            vt = rng.normal(0.3, 0.5, n)
            vt[rng.random(n) < 0.1] = np.nan
            dec = decide(d, vt, rng.normal(0, 1, n), p, rng.uniform(1, 200))
            assert abs(dec.turn_deg) <= 7.5
            assert p.min_speed_mm_s <= dec.speed_mm_s <= p.cruise_speed_mm_s
            assert set(dec.ranking) == {i for i in range(n) if dec.zones[i] != Zone.SAFE}


class TestDecideTTC:
    def test_head_on_wall(self):
        # a wall perpendicular to the heading at L: direction phi sees R = L / cos(phi), TTC = L / (v cos^2 phi)
        L = 300.0
        d = np.array([-40.0, -20.0, 0.0, 20.0, 40.0])
        R = L / np.cos(np.radians(d))
        R_dot, _ = point_kinematics(R, d, V)
        ttc = -R / R_dot
        assert ttc == pytest.approx(L / (V * np.cos(np.radians(d)) ** 2), rel=1e-12)
        p = TTCParams(ttc_threshold_s_for_clearance(D, V), max_turn_deg=25.0, cruise_speed_mm_s=V,
                      min_speed_mm_s=10.0)
        dec = decide_ttc(d, ttc, p, V)
        # threats where cos^2 phi > L / D = 0.75, i.e. |phi| < 30 deg
        assert list(dec.zones) == [Zone.SAFE, Zone.THREAT, Zone.THREAT, Zone.THREAT, Zone.SAFE]
        assert dec.ranking[0] == 2 and set(dec.ranking[1:]) == {1, 3}
        assert dec.turn_deg == 25.0 and dec.target_index == 4  # largest TTC, tie -> left
        assert dec.speed_mm_s == pytest.approx(V * L / D, rel=1e-12)  # smallest TTC L/v at the threshold D/v

    def test_vtc_controller_on_the_same_wall_agrees(self):
        L = 300.0
        d = np.array([-40.0, -20.0, 0.0, 20.0, 40.0])
        R = L / np.cos(np.radians(d))
        vt, tv = np.array([cues_at(r, abs(a)) for a, r in zip(d, R)]).T
        dec = decide(d, vt, tv, params(max_turn_deg=25.0), V)
        assert dec.zones[2] == Zone.THREAT and dec.turn_deg == 25.0

    def test_no_hit_and_receding_are_free(self):
        p = TTCParams(4.0, 30.0, V, 10.0)
        dec = decide_ttc([-20.0, 0.0, 20.0], [-5.0, 1.0, np.nan], p, V, has_point=np.array([True, True, False]))
        assert dec.target_index == 2 and dec.turn_deg == 20.0  # no point beats receding only by |dir| tie -> left
        assert dec.speed_mm_s == pytest.approx(V * 1.0 / 4.0)

    def test_undefined_ttc_min_speed(self):
        dec = decide_ttc([0.0, 10.0], [np.nan, 10.0], TTCParams(4.0, 30.0, V, 10.0), V)
        assert dec.zones[0] == Zone.UNDEFINED and dec.speed_mm_s == 10.0 and dec.target_index == 1


class TestValidation:
    @pytest.mark.parametrize("call, name", [
        (lambda: vtc_threshold_for_clearance(200.0, 200.0, 100.0), "clearance_mm"),
        (lambda: vtc_threshold_for_clearance(400.0, 0.0, 100.0), "R0_mm"),
        (lambda: vtc_threshold_for_clearance(400.0, 200.0, -1.0), "speed_mm_s"),
        (lambda: vtc_threshold_for_clearance(np.nan, 200.0, 1.0), "clearance_mm"),
        (lambda: clearance_for_vtc_threshold(0.0, 200.0, 100.0), "vtc_per_s"),
        (lambda: iso_vtc_range_mm(0.0, 0.0, 200.0, 100.0), "vtc_per_s"),
        (lambda: iso_vtc_range_mm(0.1, 0.0, -200.0, 100.0), "R0_mm"),
        (lambda: ttc_threshold_s_for_clearance(400.0, 0.0), "speed_mm_s"),
        (lambda: Thresholds(-0.1), "vtc_per_s"),
        (lambda: Thresholds(0.1, np.inf), "tvtc_per_s2"),
        (lambda: ControllerParams(Thresholds(0.1), 0.0, 100.0, 10.0), "max_turn_deg"),
        (lambda: ControllerParams(Thresholds(0.1), 10.0, 100.0, 0.0), "min_speed_mm_s"),
        (lambda: ControllerParams(Thresholds(0.1), 10.0, 100.0, 200.0), "min_speed_mm_s"),
        (lambda: TTCParams(0.0, 10.0, 100.0, 10.0), "threshold_s"),
        (lambda: zone_field(0.0, 0.0, 100.0, 0.0, Thresholds(0.1)), "R0_mm"),
        (lambda: decide([0.0, 1.0], [0.1], [0.1, 0.1], params(), 100.0), "vtc_per_s"),
        (lambda: decide([0.0, 1.0], [0.1, 0.1], [0.1], params(), 100.0), "tvtc_per_s2"),
        (lambda: decide([0.0, np.nan], [0.1, 0.1], [0.1, 0.1], params(), 100.0), "directions_deg"),
        (lambda: decide([], [], [], params(), 100.0), "directions_deg"),
        (lambda: decide([0.0], [0.1], [0.1], params(), 0.0), "speed_mm_s"),
        (lambda: decide([0.0], [0.1], [0.1], params(), 100.0, has_point=[1]), "has_point"),
        (lambda: decide_ttc([0.0, 1.0], [1.0], TTCParams(4.0, 10.0, 100.0, 10.0), 100.0), "ttc_s"),
        (lambda: decide_ttc([np.inf], [1.0], TTCParams(4.0, 10.0, 100.0, 10.0), 100.0), "directions_deg"),
    ])
    def test_value_errors_name_the_argument(self, call, name):
        with pytest.raises(ValueError, match=name):
            call()

    def test_wrong_params_type(self):
        with pytest.raises(TypeError, match="ControllerParams"):
            decide([0.0], [0.1], [0.1], TTCParams(4.0, 10.0, 100.0, 10.0), 100.0)


class TestSteering:
    """The two steering rules of decide (ControllerParams.steering) on hand-built configurations."""

    D5 = (-40.0, -20.0, 0.0, 20.0, 40.0)

    def side_threat(self, sign=1.0):
        # a THREAT 40 deg to the right (sign=1) at 300 mm; the heading's ray is the clearest (3000 mm);
        # the left side's points are farther than the right's but nearer than the one ahead
        pts = [(-40.0 * sign, 300.0), (-20.0 * sign, 1200.0), (0.0, 3000.0), (20.0 * sign, 2000.0),
               (40.0 * sign, 1800.0)]
        return fixations(pts)

    def test_threat_on_one_side_turns_away_from_it(self):
        d, vt, tv = self.side_threat()
        p_side, p_low = params(max_turn_deg=30.0), params(max_turn_deg=30.0, steering="lowest")
        assert p_side.steering == "side"  # the default
        thr = p_side.thresholds.vtc_per_s
        assert vt[0] > thr and tv[0] > 0 and np.argmin(vt) == 2 and np.all(vt[1:] <= thr)
        low = decide(d, vt, tv, p_low, V)
        assert low.zones[0] == Zone.THREAT and low.target_index == 2 and low.turn_deg == 0.0  # the old rule keeps it
        dec = decide(d, vt, tv, p_side, V)
        left = [i for i in range(5) if d[i] > 0]
        best = min(left, key=lambda i: vt[i])  # brute force: the lowest VTC on the left
        assert dec.target_index == best and dec.turn_deg == min(30.0, d[best]) > 0
        assert vt[dec.target_index] <= thr and "left" in dec.reason
        # mirrored world: mirrored decision
        d2, vt2, tv2 = self.side_threat(-1.0)
        dec2 = decide(d2, vt2, tv2, p_side, V)
        assert d2[dec2.target_index] == -d[dec.target_index] and dec2.turn_deg == -dec.turn_deg

    def test_symmetric_tie_goes_left_whatever_the_order(self):
        pts = [(-40.0, 900.0), (-20.0, 600.0), (0.0, 320.0), (20.0, 600.0), (40.0, 900.0)]
        for order in ([0, 1, 2, 3, 4], [4, 3, 2, 1, 0], [2, 0, 4, 1, 3]):
            d, vt, tv = fixations([pts[i] for i in order])
            dec = decide(d, vt, tv, params(max_turn_deg=30.0), V)
            assert dec.zones[list(d).index(0.0)] == Zone.THREAT
            assert d[dec.target_index] == 40.0 and dec.turn_deg == 30.0

    def test_equal_worst_is_decided_by_the_next_worst(self):
        thr = params().thresholds.vtc_per_s
        d = np.array(self.D5)
        # both sides' worst is the same THREAT; the right's second worst is lower: turn right
        vt = np.array([2 * thr, 0.2 * thr, 0.1 * thr, 0.5 * thr, 2 * thr])
        tv = np.ones(5)
        dec = decide(d, vt, tv, params(max_turn_deg=30.0), V)
        assert d[dec.target_index] == -20.0 and dec.turn_deg == -20.0

    def test_never_a_direction_above_the_threshold_while_one_is_below(self):
        thr = params().thresholds.vtc_per_s
        d = np.array(self.D5)
        # the left is the safer side but every left direction is in the danger zone; the heading's ray is free
        vt = np.array([5 * thr, 4 * thr, 0.5 * thr, 1.5 * thr, 2 * thr])
        dec = decide(d, vt, np.ones(5), params(max_turn_deg=30.0), V)
        assert dec.target_index == 2 and dec.turn_deg == 0.0 and "no free side" in dec.reason
        # nothing below the threshold anywhere: the rig's lowest VTC (the old rule)
        vt = np.array([5 * thr, 4 * thr, 3 * thr, 1.5 * thr, 2 * thr])
        dec = decide(d, vt, np.ones(5), params(max_turn_deg=30.0), V)
        assert dec.target_index == 3 and dec.turn_deg == 20.0
        assert dec.target_index == decide(d, vt, np.ones(5), params(max_turn_deg=30.0, steering="lowest"), V).target_index

    def test_undefined_side_is_the_worst_and_free_space_is_the_best(self):
        thr = params().thresholds.vtc_per_s
        d = np.array(self.D5)
        vt = np.array([0.08 * thr, 0.1 * thr, 0.05 * thr, 0.2 * thr, np.nan])  # +40 inside the clearance sphere
        hp = np.array([True, True, True, False, True])  # +20: no wall within range (cost 0)
        dec = decide(d, vt, np.ones(5), params(max_turn_deg=30.0), V, has_point=hp)
        assert dec.zones[4] == Zone.UNDEFINED and dec.target_index == 0 and dec.turn_deg == -30.0
        # the old rule steers into the free +20 direction, beside the UNDEFINED point
        assert decide(d, vt, np.ones(5), params(max_turn_deg=30.0, steering="lowest"), V,
                      has_point=hp).target_index == 3

    def test_a_rig_on_one_side_only(self):
        thr = params().thresholds.vtc_per_s
        d = np.array([0.0, 20.0, 40.0])
        vt = np.array([2 * thr, 0.5 * thr, 0.3 * thr])
        dec = decide(d, vt, np.ones(3), params(max_turn_deg=30.0), V)
        assert dec.target_index == 2 and dec.turn_deg == 30.0

    @pytest.mark.parametrize("steering", ["side", "lowest"])
    def test_no_threat_keeps_heading(self, steering):
        d, vt, tv = fixations([(-40.0, 700.0), (-20.0, 2000.0), (0.0, 3000.0), (20.0, 5000.0), (40.0, 5000.0)])
        p = params(steering=steering)
        assert np.all(vt <= p.thresholds.vtc_per_s)
        dec = decide(d, vt, tv, p, V)
        assert np.all(dec.zones == Zone.SAFE) and dec.turn_deg == 0.0 and dec.target_index == -1

    def test_bad_steering_names_the_field(self):
        with pytest.raises(ValueError, match="steering='nearest'"):
            params(steering="nearest")


def ttc_params(max_turn_deg=20.0, **kw):
    return TTCParams(ttc_threshold_s_for_clearance(D, V), max_turn_deg=max_turn_deg, cruise_speed_mm_s=V,
                     min_speed_mm_s=10.0, **kw)


def ttc_fixations(points, v=V):
    """(directions, TTC) for a list of (direction_deg, range_mm) static points: TTC = -R / R_dot (Appendix B's
    R_dot = -v cos theta)."""
    d = np.array([p[0] for p in points], dtype=float)
    R = np.array([p[1] for p in points], dtype=float)
    R_dot, _ = point_kinematics(R, np.abs(d), v)
    with np.errstate(divide="ignore"):
        return d, -R / R_dot


class TestSteeringTTC:
    """The two steering rules of decide_ttc (TTCParams.steering), mirroring TestSteering."""

    D5 = (-40.0, -20.0, 0.0, 20.0, 40.0)

    def side_threat(self, sign=1.0):
        # a THREAT 40 deg to the right (sign=1) at 300 mm (TTC 300 / (v cos 40) < D / v); the heading's ray has the
        # largest TTC (3000 mm); the left side's points are farther than the right's but nearer than the one ahead
        return ttc_fixations([(-40.0 * sign, 300.0), (-20.0 * sign, 1200.0), (0.0, 3000.0), (20.0 * sign, 2000.0),
                              (40.0 * sign, 1800.0)])

    def test_threat_on_one_side_turns_away_from_it(self):
        d, t = self.side_threat()
        p_side, p_big = ttc_params(max_turn_deg=30.0), ttc_params(max_turn_deg=30.0, steering="largest")
        assert p_side.steering == "side"  # the default, as ControllerParams
        thr = p_side.threshold_s
        assert 0 < t[0] < thr and np.argmax(t) == 2 and np.all(t[1:] >= thr)
        big = decide_ttc(d, t, p_big, V)
        assert big.zones[0] == Zone.THREAT and big.target_index == 2 and big.turn_deg == 0.0  # the old rule keeps it
        dec = decide_ttc(d, t, p_side, V)
        left = [i for i in range(5) if d[i] > 0]
        best = max(left, key=lambda i: t[i])  # brute force: the largest TTC on the left
        assert dec.target_index == best and dec.turn_deg == min(30.0, d[best]) > 0
        assert t[dec.target_index] >= thr and "left" in dec.reason and "TTC" in dec.reason
        d2, t2 = self.side_threat(-1.0)  # mirrored world: mirrored decision
        dec2 = decide_ttc(d2, t2, p_side, V)
        assert d2[dec2.target_index] == -d[dec.target_index] and dec2.turn_deg == -dec.turn_deg

    def test_symmetric_tie_goes_left_whatever_the_order(self):
        pts = [(-40.0, 900.0), (-20.0, 600.0), (0.0, 320.0), (20.0, 600.0), (40.0, 900.0)]
        for order in ([0, 1, 2, 3, 4], [4, 3, 2, 1, 0], [2, 0, 4, 1, 3]):
            d, t = ttc_fixations([pts[i] for i in order])
            dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V)
            assert dec.zones[list(d).index(0.0)] == Zone.THREAT
            assert d[dec.target_index] == 40.0 and dec.turn_deg == 30.0

    def test_equal_smallest_ttc_is_decided_by_the_next_smallest(self):
        thr = ttc_params().threshold_s
        d = np.array(self.D5)
        # both sides' smallest TTC is the same THREAT; the right's next smallest is larger: turn right, toward its
        # largest TTC
        t = np.array([0.5 * thr, 5.0 * thr, 10.0 * thr, 2.0 * thr, 0.5 * thr])
        dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V)
        assert d[dec.target_index] == -20.0 and dec.turn_deg == -20.0

    def test_never_a_direction_below_the_threshold_while_one_is_beyond(self):
        thr = ttc_params().threshold_s
        d = np.array(self.D5)
        # the left is the safer side but every left TTC is below the threshold; the heading's ray is free
        t = np.array([0.2 * thr, 0.25 * thr, 2.0 * thr, 0.7 * thr, 0.5 * thr])
        dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V)
        assert dec.target_index == 2 and dec.turn_deg == 0.0 and "no free side" in dec.reason
        # nothing at or beyond the threshold anywhere: the rig's largest TTC (the old rule)
        t = np.array([0.2 * thr, 0.25 * thr, 0.3 * thr, 0.7 * thr, 0.5 * thr])
        dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V)
        assert dec.target_index == 3 and dec.turn_deg == 20.0
        assert dec.target_index == decide_ttc(d, t, ttc_params(max_turn_deg=30.0, steering="largest"), V).target_index

    def test_undefined_side_is_the_worst_and_free_space_is_the_best(self):
        thr = ttc_params().threshold_s
        d = np.array(self.D5)
        t = np.array([9.0 * thr, -3.0, 20.0 * thr, 5.0 * thr, np.nan])  # -20: receding (free); +40: no TTC
        hp = np.array([True, True, True, False, True])  # +20: no wall within range (free)
        dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V, has_point=hp)
        # the right side: a receding point and 9 T*; the free receding one at -20 beats 9 T* (cost 0)
        assert dec.zones[4] == Zone.UNDEFINED and dec.target_index == 1 and dec.turn_deg == -20.0
        # the old rule steers into the free +20 direction, beside the UNDEFINED point (free ties: smallest |dir|, left)
        assert decide_ttc(d, t, ttc_params(max_turn_deg=30.0, steering="largest"), V,
                          has_point=hp).target_index == 3

    def test_a_rig_on_one_side_only(self):
        thr = ttc_params().threshold_s
        d = np.array([0.0, 20.0, 40.0])
        t = np.array([0.5 * thr, 2.0 * thr, 3.0 * thr])
        dec = decide_ttc(d, t, ttc_params(max_turn_deg=30.0), V)
        assert dec.target_index == 2 and dec.turn_deg == 30.0

    @pytest.mark.parametrize("steering", ["side", "largest"])
    def test_no_threat_keeps_heading(self, steering):
        d, t = ttc_fixations([(-40.0, 700.0), (-20.0, 2000.0), (0.0, 3000.0), (20.0, 5000.0), (40.0, 5000.0)])
        p = ttc_params(steering=steering)
        assert np.all(t >= p.threshold_s)
        dec = decide_ttc(d, t, p, V)
        assert np.all(dec.zones == Zone.SAFE) and dec.turn_deg == 0.0 and dec.target_index == -1

    def test_bad_steering_names_the_field(self):
        with pytest.raises(ValueError, match="steering='lowest'"):
            ttc_params(steering="lowest")


class TestFixatedDivergence:
    """2/div of a fixating camera looking at a plane (fixated_divergence_ttc_s) against finite differences of the
    projected flow, against Meyer's Eq. 4 (analysis.ttc.first_order_coefficients) in the camera frame, and the
    fronto-parallel and corridor-wall special cases."""

    @staticmethod
    def camera(E, P, up=(0.0, 0.0, 1.0)):
        """World-to-camera rotation (rows: camera x, y, z) of a camera at E looking at P (OpenCV: z forward)."""
        z = (P - E) / np.linalg.norm(P - E)
        x = np.cross(z, up)
        x /= np.linalg.norm(x)
        return np.array([x, np.cross(z, x), z])

    def flow_divergence_fd(self, E, v, P, n, h_s=1e-4, dx=1e-4):
        """div of the projected flow at the image centre by central differences in time and image position: the
        plane point seen at normalised image (x, y) at t = 0 (ray cast onto the plane), projected by the cameras
        fixating P from E -+ v h (each looks at P: the fixation's rotation)."""
        R0 = self.camera(E, P)
        cams = [(E + s * h_s * v, self.camera(E + s * h_s * v, P)) for s in (-1.0, 1.0)]

        def flow(x, y):
            ray = R0.T @ np.array([x, y, 1.0])
            X = E + ray * (n @ (P - E)) / (n @ ray)  # the plane point on that ray
            proj = []
            for Ec, Rc in cams:
                c = Rc @ (X - Ec)
                proj.append(c[:2] / c[2])
            return (proj[1] - proj[0]) / (2 * h_s)

        ux = (flow(dx, 0.0)[0] - flow(-dx, 0.0)[0]) / (2 * dx)
        vy = (flow(0.0, dx)[1] - flow(0.0, -dx)[1]) / (2 * dx)
        return ux + vy

    @pytest.mark.parametrize("case", range(6))
    def test_against_finite_differences_of_the_projected_flow(self, case):
        rng = np.random.default_rng(case)
        E = rng.uniform(-500, 500, 3)
        P = E + rng.uniform(800, 2000) * np.array([1.0, rng.uniform(-0.7, 0.7), rng.uniform(-0.3, 0.3)])
        u = (P - E) / np.linalg.norm(P - E)
        n = -u + rng.uniform(-0.8, 0.8, 3)  # slanted up to ~50 deg
        v = rng.uniform(100, 300) * (u + rng.uniform(-1.0, 1.0, 3))  # with a lateral part
        fd = self.flow_divergence_fd(E, v, P, n)
        tau = fixated_divergence_ttc_s(E, v, P, n)
        assert tau == pytest.approx(2.0 / fd, rel=1e-6)
        assert fixated_divergence_ttc_s(E, v, P, -3.0 * n) == pytest.approx(tau, rel=1e-12)  # n's length and sign
        # and it is not the point's TTC -R / R_dot = R / (v . u) unless the plane faces the ray
        assert abs(tau - np.linalg.norm(P - E) / (v @ u)) > 1e-3 * abs(tau)

    def test_against_meyer_eq4_in_the_camera_frame(self):
        rng = np.random.default_rng(7)
        for _ in range(20):
            E, P = rng.uniform(-500, 500, 3), rng.uniform(-500, 500, 3) + np.array([2000.0, 0, 0])
            n, v = rng.normal(size=3), rng.normal(size=3) * 200
            Rc = self.camera(E, P)
            T, nc, Z0 = Rc @ (-v), Rc @ n, np.linalg.norm(P - E)
            _, _, u_x, _, _, v_y = first_order_coefficients(*T, 0.3, -0.2, 0.1, Z0, -nc[0] / nc[2], -nc[1] / nc[2])
            assert fixated_divergence_ttc_s(E, v, P, n) == pytest.approx(ttc_two_over_div(u_x, v_y), rel=1e-10)

    def test_special_cases_in_the_plan_view(self):
        E, P = np.zeros(2), np.array([1000.0, 0.0])
        v = 100.0 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
        tau_p = 1000.0 / v[0]
        # a plane parallel to the image (n along the ray): 2/div is the point's TTC, whatever the lateral motion
        assert fixated_divergence_ttc_s(E, v, P, (1.0, 0.0)) == pytest.approx(tau_p, rel=1e-12)
        # motion along the ray: 2/div is the point's TTC, whatever the slant
        assert fixated_divergence_ttc_s(E, (80.0, 0.0), P, (1.0, 0.7)) == pytest.approx(1000.0 / 80.0, rel=1e-12)
        # a wall parallel to the motion (a corridor's side wall): 2/3 of the point's TTC
        n = np.array([-v[1], v[0]])
        assert fixated_divergence_ttc_s(E, v, P, n) == pytest.approx(2.0 * tau_p / 3.0, rel=1e-12)
        # the plan-view form div = (v / R) (2 cos theta - sin theta tan alpha), angles from the ray
        for th, al in ((30.0, 20.0), (-25.0, 50.0), (60.0, -35.0)):
            vv = 100.0 * np.array([math.cos(math.radians(th)), math.sin(math.radians(th))])
            nn = np.array([math.cos(math.radians(al)), math.sin(math.radians(al))])
            div = 0.1 * (2 * math.cos(math.radians(th)) - math.sin(math.radians(th)) * math.tan(math.radians(al)))
            assert fixated_divergence_ttc_s(E, vv, P, nn) == pytest.approx(2.0 / div, rel=1e-12)
        assert math.isnan(fixated_divergence_ttc_s(E, v, P, (0.0, 1.0)))  # the ray in the plane
