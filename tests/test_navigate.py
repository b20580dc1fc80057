"""The closed loop of vtcsuite.experiments.navigation, the metrics of its runs and the `navigate` command.

Independent routes: the straight path's collision by brute-force sampling of wall distances; the
metrics against a hand-built run with hand-computed values; the measured cues against a closed-form
ln IQM; the segment distance against dense sampling; determinism by running twice.
"""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.analysis.cues import vtc
from vtcsuite.analysis.navigation import Zone, lateral_reach_mm, vtc_threshold_for_clearance
from vtcsuite.analysis.navigation_metrics import clearance_shortfall, confusion_matrix, run_metrics
from vtcsuite.analysis.plan_geometry import segment_distance_mm
from vtcsuite.cli import main
from vtcsuite.experiments.navigation import (
    WORLDS,
    FixationRecord,
    NavigationRun,
    StepRecord,
    measure_cues,
    read_run,
    run_world,
    write_run,
)
from vtcsuite.experiments.navigation_report import shortfall_sentence
from vtcsuite.scenes.world import heading_velocity, load_world_spec, wall_distances_mm

SCENES = Path(__file__).resolve().parents[1] / "scenes"
#: A tiny vtc setting: 3 fixations, 32 x 24 px, 4 spp, 2 steps (30 renders).
TINY = {"camera.resolution_px": [32, 24], "fixations.window_px": [16, 12], "render.spp": 4,
        "fixations.directions_deg": [-20.0, 0.0, 20.0], "control.steps": 2}


# -- the oracle must avoid the obstacle that the straight path hits ------------------------------------
def test_oracle_avoids_the_obstacle_that_driving_straight_hits():
    world = load_world_spec("world_obstacle")
    ob = world.observer
    run = run_world(world, "oracle", progress=False)
    m = run_metrics(run)
    # driving straight at the cruise speed for as far as the oracle drove (brute force, 1 mm samples)
    length = m["path_length_mm"]
    s = np.arange(0.0, length + 1.0, 1.0)
    v = heading_velocity(ob.heading_deg, 1.0)
    d = [float(np.min(wall_distances_mm(world, ob.start_mm[0] + si * v[0], ob.start_mm[1] + si * v[1]))) for si in s]
    hit = int(np.argmax(np.array(d) < ob.body_radius_mm))
    assert d[hit] < ob.body_radius_mm, "the straight path must collide within the oracle's path length"
    nearest = int(np.argmin(wall_distances_mm(world, ob.start_mm[0] + s[hit] * v[0], ob.start_mm[1] + s[hit] * v[1])))
    assert world.walls[nearest].name == "obstacle"
    # the oracle turns away and never comes within the body radius of any wall
    assert not m["collision"] and run.collision is None
    assert m["steps"] == world.control.steps
    assert m["heading_changes"] >= 1 and m["min_clearance_mm"] > ob.body_radius_mm
    # its recorded minimum is the true minimum along the driven segments (dense sampling)
    p = run.path_xy_mm()
    dense = min(float(np.min(wall_distances_mm(world, *(a + f * (b - a))))) for a, b in itertools.pairwise(p)
                for f in np.linspace(0, 1, 41))
    assert m["min_clearance_mm"] <= dense + 1e-9
    assert m["min_clearance_mm"] == pytest.approx(dense, abs=1.0)
    # the oracle's recorded zones from the geometry alone: the fixated point's range and range rate at the step's
    # last eye, VTC by Eq. 1 written out, TVTC by a central difference of that VTC along the straight motion
    R0 = world.camera.focus_distance_mm
    thr = vtc_threshold_for_clearance(world.control.clearance_mm, R0, ob.speed_mm_s)
    K, dt = world.control.frames_per_step, world.control.dt_s
    checked = {int(z): 0 for z in Zone}

    def vtc_at(P, e, vel):
        R = float(np.hypot(*(P - e)))
        return math.nan if R <= R0 else R0 * (vel @ (P - e) / R) / (R * (R - R0))

    for st in run.steps:
        vel = heading_velocity(st.heading_deg, st.speed_mm_s)
        e = np.array([st.x_mm, st.y_mm]) + vel * K * dt
        assert np.allclose(e, (st.end_x_mm, st.end_y_mm), rtol=0, atol=1e-9)
        for f in st.fixations:
            if f.point_mm is None:
                assert f.zone == Zone.SAFE
                continue
            P = np.asarray(f.point_mm)
            h = 1e-3
            V0, Vm, Vp = (vtc_at(P, e + s_ * h * vel, vel) for s_ in (0.0, -1.0, 1.0))
            if math.isnan(V0):
                want = Zone.UNDEFINED
            elif V0 <= thr:
                want = Zone.SAFE
            else:
                want = Zone.THREAT if (Vp - Vm) / (2 * h) > 0 else Zone.PASSING
            if abs(V0 - thr) < 1e-9 * thr or (want != Zone.SAFE and abs(Vp - Vm) < 1e-9 * abs(V0)):
                continue  # on a boundary to rounding: either zone is right
            assert f.zone == f.zone_true == want, (st.step, f.direction_deg)
            checked[int(want)] += 1
    # the run exercised the THREAT and SAFE branches at least (a run that never sees a threat proves nothing here)
    assert checked[int(Zone.THREAT)] > 0 and checked[int(Zone.SAFE)] > 0


def test_a_straight_run_into_the_obstacle_is_a_collision_and_stops():
    # max_turn_deg tiny: the controller can barely steer; the run must stop at the contact point
    world = load_world_spec("world_obstacle").with_overrides({"control.max_turn_deg": 1e-6, "control.min_speed_mm_s":
                                                              250.0})
    run = run_world(world, "oracle", progress=False)
    assert run.collision is not None and run.collision["wall"] == "obstacle"
    c = run.collision
    assert float(np.min(wall_distances_mm(world, c["x_mm"], c["y_mm"]))) == pytest.approx(world.observer.body_radius_mm,
                                                                                            abs=1e-6)
    assert run.steps[-1].turn_deg is None and len(run.steps) == c["step"] + 1
    m = run_metrics(run)
    assert m["collision"] and m["collision_step"] == c["step"] and m["decided_steps"] == c["step"]
    # path length: start to the contact point, straight (the turns are below a micro-degree)
    assert m["path_length_mm"] == pytest.approx(math.hypot(c["x_mm"] - world.observer.start_mm[0],
                                                           c["y_mm"] - world.observer.start_mm[1]), rel=1e-9)


# -- determinism -----------------------------------------------------------------------------------------
def test_vtc_run_is_bit_identical_across_reruns_and_depends_on_the_seed(mitsuba_variant):
    world = load_world_spec("world_obstacle").with_overrides(TINY)
    a, b = (run_world(world, "vtc", progress=False) for _ in range(2))
    assert np.array_equal(a.path_xy_mm(), b.path_xy_mm())
    ca = np.array([[f.vtc_per_s, f.tvtc_per_s2] + list(f.iqm) for s in a.steps for f in s.fixations], float)
    cb = np.array([[f.vtc_per_s, f.tvtc_per_s2] + list(f.iqm) for s in b.steps for f in s.fixations], float)
    assert np.array_equal(ca, cb, equal_nan=True)
    assert [s.turn_deg for s in a.steps] == [s.turn_deg for s in b.steps]
    other = run_world(world.with_overrides({"render.seed": 2, "control.steps": 1}), "vtc", progress=False)
    co = np.array([list(f.iqm) for s in other.steps for f in s.fixations], float)
    assert co.shape[0] > 0 and not np.array_equal(co, ca[: co.shape[0], 2:])


# -- metrics on a hand-built run ------------------------------------------------------------------------------
def _fix(zone_true, zone, vtc_true=0.1, vtc=0.1):
    return FixationRecord(direction_deg=0.0, world_direction_deg=0.0, point_mm=(1.0, 0.0), wall_index=0,
                          incidence_deg=0.0, R_mm=1.0, R_dot_mm_s=-1.0, R_ddot_mm_s2=0.0, vtc_true_per_s=vtc_true,
                          tvtc_true_per_s2=0.0, vtc_per_s=vtc, tvtc_per_s2=0.0, ttc_true_s=1.0, ttc_s=1.0,
                          zone_vtc_true=zone_true, zone_true=zone_true, zone=zone)


def _step(i, xy, end, turn, oracle_turn, fd, dmin, fixes):
    return StepRecord(step=i, t_s=float(i), x_mm=xy[0], y_mm=xy[1], heading_deg=0.0, speed_mm_s=100.0,
                      end_x_mm=end[0], end_y_mm=end[1], fixations=tuple(fixes), turn_deg=turn, new_speed_mm_s=100.0,
                      ranking=(), reason="", oracle_turn_deg=oracle_turn, oracle_speed_mm_s=100.0, oracle_zones=(),
                      wall_distances_mm=(fd[-1],), frame_distances_mm=tuple(fd), min_distance_mm=dmin)


def test_metrics_of_a_hand_built_run():
    U, S, P, T = (int(z) for z in (Zone.UNDEFINED, Zone.SAFE, Zone.PASSING, Zone.THREAT))
    steps = [
        _step(0, (0, 0), (100, 0), 90.0, 90.0, (500, 450, 400), 390.0, [_fix(S, S), _fix(T, T)]),
        _step(1, (100, 0), (100, 100), -90.0, 45.0, (400, 350, 300), 290.0, [_fix(T, S), _fix(P, T)]),
        _step(2, (100, 100), (200, 100), 0.0, 0.0, (300, 320, 340), 295.0, [_fix(U, U), _fix(S, S)]),
    ]
    run = NavigationRun(world="hand", controller="vtc", source="<test>", settings={"clearance_mm": 420.0},
                        steps=steps, wall_time_s=1.5)
    m = run_metrics(run)
    assert m["path_length_mm"] == 300.0
    assert m["heading_changes"] == 2 and m["heading_change_total_deg"] == 180.0
    assert m["oracle_agreement"] == pytest.approx(2 / 3)          # +/+, -/+, 0/0
    assert m["mean_abs_turn_error_deg"] == pytest.approx(135 / 3)
    frames = [500, 450, 400, 350, 300, 320, 340]                    # each step's first frame counted once
    assert m["mean_clearance_mm"] == pytest.approx(sum(frames) / 7)
    assert m["below_target_fraction"] == pytest.approx(5 / 7)
    assert m["min_clearance_mm"] == 290.0
    expected = np.zeros((4, 4), int)                                # rows true U, S, P, T; columns measured
    for t, z in ((S, S), (T, T), (T, S), (P, T), (U, U), (S, S)):
        expected[t + 1, z + 1] += 1
    assert m["confusion"] == expected.tolist()
    assert m["zone_accuracy"] == pytest.approx(4 / 6)
    assert not m["collision"] and m["collision_step"] is None and m["wall_time_s"] == 1.5
    assert np.array_equal(confusion_matrix([S, T], [T, T]), [[0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 1]])


def test_write_run_is_strict_json_and_a_csv_row_per_step(tmp_path):
    S = int(Zone.SAFE)
    steps = [_step(0, (0, 0), (100, 0), 0.0, 0.0, (500, 450), 450.0, [_fix(S, S, vtc=math.nan)])]
    run = NavigationRun(world="hand", controller="vtc", source="<test>", settings={"clearance_mm": 420.0}, steps=steps)
    write_run(run, tmp_path)
    doc = json.loads((tmp_path / "run.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    assert doc["steps"][0]["fixations"][0]["vtc_per_s"] is None
    assert len((tmp_path / "path.csv").read_text().strip().split("\n")) == 2
    back = read_run(tmp_path)
    assert math.isnan(back.steps[0].fixations[0].vtc_per_s)
    assert json.dumps(run_metrics(back), sort_keys=True) == json.dumps(run_metrics(run), sort_keys=True)


# -- the pieces ------------------------------------------------------------------------------------------------
def test_measured_cues_are_the_slope_and_curvature_of_ln_iqm():
    t = np.arange(5) * 0.08
    a, b = 0.7, -1.9                                                # ln IQM = c + a t + b t^2 / 2
    q = 0.03 * np.exp(a * t + 0.5 * b * t**2)
    vtc, tvtc = measure_cues(t, q)
    assert vtc == pytest.approx(a + b * t.mean(), rel=1e-9)          # the line's slope: the rate at mid-step
    assert tvtc == pytest.approx(b, rel=1e-9)
    assert measure_cues(t[:2], q[:2])[1] != measure_cues(t[:2], q[:2])[1]  # NaN TVTC from two samples
    assert all(math.isnan(v) for v in measure_cues(t, np.zeros(5)))


@pytest.mark.parametrize("p0,p1,a,b", [((0, 0), (10, 0), (5, -1), (5, 1)), ((0, 0), (10, 0), (12, 3), (15, 7)),
                                       ((0, 0), (3, 4), (-2, 5), (8, 5)), ((1, 1), (2, 2), (0, 3), (3, 0))])
def test_segment_distance_against_dense_sampling(p0, p1, a, b):
    p0, p1, a, b = (np.array(v, float) for v in (p0, p1, a, b))
    f = np.linspace(0, 1, 2001)
    P = p0 + f[:, None] * (p1 - p0)
    Q = a + f[:, None] * (b - a)
    brute = float(np.min(np.hypot(*(P[:, None, :] - Q[None, :, :]).transpose(2, 0, 1))))
    assert segment_distance_mm(p0, p1, a, b) == pytest.approx(brute, abs=1e-2)


# -- the command line ----------------------------------------------------------------------------------------
def _bad_world(tmp_path, old, new, count=1):
    text = (SCENES / "world_obstacle.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, count))
    return path


@pytest.mark.parametrize("old,new,key", [
    ("start_mm = [0.0, 0.0]", "start_mm = [1300.0, 0.0]", "observer.start_mm"),
    ("directions_deg = [-40.0, -20.0, 0.0, 20.0, 40.0]", "directions_deg = []", "fixations.directions_deg"),
    ("end_mm = [1300.0, 450.0]", "end_mm = [1300.0, -250.0]", "walls[0].end_mm"),
    ("height_mm = 1200.0", "height_mm = 0.0", "height_mm"),
])
def test_navigate_exits_2_on_a_bad_world_naming_the_key(tmp_path, capsys, old, new, key):
    rc = main(["navigate", str(_bad_world(tmp_path, old, new)), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert key in err and "bad.toml" in err
    assert not (tmp_path / "out").exists()


def test_navigate_writes_run_json(tmp_path, capsys):
    out = tmp_path / "nav"
    rc = main(["navigate", "world_obstacle", "--out", str(out), "--controller", "oracle", "--steps", "3", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "run.json").read_text())
    assert doc["controller"] == "oracle" and len(doc["steps"]) == 3 and doc["metrics"]["steps"] == 3
    assert len((out / "path.csv").read_text().strip().split("\n")) == 4
    assert str(out / "run.json") in capsys.readouterr().out


# -- steering rules on the oracle, and the clearance shortfall finding ------------------------------------
def test_side_steering_keeps_more_clearance_than_lowest_on_every_world():
    """The measured reason for the default: on the oracle, the "side" rule never collides and keeps at least the
    "lowest" rule's minimum clearance in every built-in world (strictly more in world_obstacle)."""
    for name in WORLDS:
        world = load_world_spec(name)
        m = {st: run_metrics(run_world(world, "oracle", progress=False, steering=st)) for st in ("side", "lowest")}
        assert not m["side"]["collision"], name
        assert m["side"]["min_clearance_mm"] >= m["lowest"]["min_clearance_mm"], name
        if name == "world_obstacle":
            assert m["side"]["min_clearance_mm"] > m["lowest"]["min_clearance_mm"] + world.observer.body_radius_mm


def test_lateral_reach_against_a_brute_force_scan():
    # the farthest point along theta whose VTC (Eq. 1, R_dot = -v cos theta) exceeds the threshold, times sin theta
    R0, v, thr = 300.0, 250.0, 0.4
    for th in (10.0, 40.0, 62.0, 80.0):
        R = np.linspace(R0 + 1e-3, 5000.0, 200001)
        inside = vtc(R, -v * np.cos(np.radians(th)), R0) > thr
        ref = R[inside].max() * np.sin(np.radians(th))
        assert lateral_reach_mm(thr, th, R0, v) == pytest.approx(ref, abs=0.05)


def test_clearance_shortfall_finds_the_step_wall_and_decision():
    world = load_world_spec("world_obstacle")
    run = run_world(world, "oracle", progress=False, steering="lowest")
    sf = clearance_shortfall(world, run)
    mins = [s.min_distance_mm for s in run.steps]
    k = int(np.argmin(mins))
    assert sf["step"] == k and sf["min_mm"] == mins[k] < world.control.clearance_mm
    # the wall nearest the driven path at that step, by dense sampling
    s = run.steps[k]
    pts = [(s.x_mm + f * (s.end_x_mm - s.x_mm), s.y_mm + f * (s.end_y_mm - s.y_mm)) for f in np.linspace(0, 1, 101)]
    near = int(np.argmin(np.min([wall_distances_mm(world, *p) for p in pts], axis=0)))
    assert sf["wall"] == world.walls[near].name
    assert sf["nearest_range_mm"] == pytest.approx(sf["min_mm"], abs=1.0)
    dec = sf["decision"]
    assert dec["step"] == k - 1 and dec["turn_deg"] == run.steps[k - 1].turn_deg
    for t in dec["threats"]:  # the miss distance on the new heading, by the cross product
        f = next(f for f in run.steps[k - 1].fixations if f.direction_deg == t["direction_deg"])
        h = math.radians(run.steps[k - 1].heading_deg + dec["turn_deg"])
        rel = np.asarray(f.point_mm) - (run.steps[k - 1].end_x_mm, run.steps[k - 1].end_y_mm)
        along, across = rel @ (math.cos(h), math.sin(h)), rel @ (-math.sin(h), math.cos(h))
        if along > 0:
            assert t["miss_mm"] == pytest.approx(abs(across), rel=1e-9)
    text = shortfall_sentence("The oracle", world, sf)
    assert f"step {k}" in text and f"`{sf['wall']}`" in text
    # a run against a target equal to its own minimum clearance: no shortfall (the default rule's run: its
    # minimum lies beyond R0, as a target must)
    side = run_world(world, "oracle", progress=False)
    m = run_metrics(side)["min_clearance_mm"]
    assert m > world.camera.focus_distance_mm
    assert clearance_shortfall(world.with_overrides({"control.clearance_mm": m}), side) is None
    assert clearance_shortfall(world.with_overrides({"control.clearance_mm": m + 1.0}), side)["min_mm"] == m


def test_recorded_divergence_ttc_is_the_fixated_walls_2_over_div():
    """ttc_div_true_s of every fixation of a corridor run (no rendering) against the plan-view form
    div = (v / R) (2 cos theta - sin theta tan alpha), theta and alpha the heading's and the wall normal's angles from
    the ray at the step's last eye; on the straight start, a side wall parallel to the motion gives 2/3 of -R/R_dot."""
    world = load_world_spec("world_corridor").with_overrides({"control.steps": 8})
    run = run_world(world, "oracle", progress=False)
    K, dt = world.control.frames_per_step, world.control.dt_s
    n = 0
    for st in run.steps:
        vel = heading_velocity(st.heading_deg, st.speed_mm_s)
        e = np.array([st.x_mm, st.y_mm]) + vel * K * dt
        for f in st.fixations:
            if f.point_mm is None:
                continue
            rel = np.asarray(f.point_mm) - e
            R, ray = float(np.hypot(*rel)), math.atan2(rel[1], rel[0])
            a, b = world.segments[f.wall_index]
            theta = math.atan2(vel[1], vel[0]) - ray
            alpha = math.atan2(b[0] - a[0], -(b[1] - a[1])) - ray  # the wall's normal (either sign: tan is periodic)
            div = st.speed_mm_s / R * (2 * math.cos(theta) - math.sin(theta) * math.tan(alpha))
            assert f.ttc_div_true_s == pytest.approx(2.0 / div, rel=1e-9)
            if st.step == 0 and f.direction_deg != 0.0:  # heading along the corridor: side walls parallel to v
                assert f.ttc_div_true_s == pytest.approx(2.0 * f.ttc_true_s / 3.0, rel=1e-9)
            n += 1
    assert n > 10


def test_renders_run_single_threaded_and_restore_the_thread_count(mitsuba_variant, monkeypatch):
    """Bit-identical runs need one Dr.Jit thread per render (on two, two runs of world_obstacle at 64 x 48 px
    differed in the IQM's last bits from the first step on, measured): the renderer switches to 1 thread for
    the render and restores the caller's count after it."""
    import drjit as dr

    from vtcsuite.render.world import FixationRenderer

    world = load_world_spec("world_obstacle").with_overrides(TINY)
    seen = []
    r = FixationRenderer(world)
    real = r._mi.render

    def spy(*a, **k):
        seen.append(dr.thread_count())
        return real(*a, **k)

    monkeypatch.setattr(r._mi, "render", spy)
    before = dr.thread_count()
    r.render((0.0, 0.0), (1300.0, 0.0), seed=1)
    assert seen == [1] and dr.thread_count() == before
    with pytest.raises(ValueError, match="threads must be None or an integer >= 1, got 0"):
        FixationRenderer(world, threads=0)


def test_report_runs_are_the_same_in_worker_processes_and_here(mitsuba_variant):
    """The report's rendering runs in two spawned workers equal the same runs made in this process, bit for
    bit (paths and measured IQMs), and the workers are gone afterwards."""
    import multiprocessing
    import time

    from vtcsuite.experiments.navigation import rendering_runs

    before = {p.pid for p in multiprocessing.active_children()}
    ov = {**TINY, "control.steps": 2}
    here = rendering_runs(["world_obstacle"], ["vtc", "ttc"], ov, workers=1, progress=False)
    there = rendering_runs(["world_obstacle"], ["vtc", "ttc"], ov, workers=2, progress=False)
    assert here.keys() == there.keys() == {("world_obstacle", "vtc"), ("world_obstacle", "ttc")}
    for k in here:
        assert np.array_equal(here[k].path_xy_mm(), there[k].path_xy_mm())
        a = np.array([list(f.iqm) + [f.ttc_s] for s in here[k].steps for f in s.fixations], float)
        b = np.array([list(f.iqm) + [f.ttc_s] for s in there[k].steps for f in s.fixations], float)
        assert np.array_equal(a, b, equal_nan=True)
    def new_children():
        return [p for p in multiprocessing.active_children() if p.pid not in before]

    t_end = time.monotonic() + 15.0  # a terminated spawn worker can take a moment to be collected when loaded
    while new_children() and time.monotonic() < t_end:
        time.sleep(0.1)
    assert new_children() == []
