"""World specs (vtcsuite.scenes.world) and fixation views (vtcsuite.render.world).

Each geometric function is checked against an independent route: cast_ray against a linear solve per wall,
fixation_truth against finite differences of the range along a straight path, wall_distances_mm against dense
sampling of each segment, view_plates against cast_ray through geometry.intersect; the renderer against its
own slow path (a scene per view from view_plates), defocus against a near-pinhole aperture, and determinism.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from vtcsuite.errors import SpecError
from vtcsuite.scenes.geometry import intersect
from vtcsuite.scenes.world import (
    Pose,
    cast_ray,
    check_pose,
    fixation_hits,
    fixation_points,
    fixation_truth,
    heading_velocity,
    load_world_spec,
    parse_world,
    view_plates,
    wall_distances_mm,
)

BUILTINS = ("world_corridor", "world_obstacle", "world_oblique", "world_lowcontrast")


def small_world(changes=None) -> dict:
    """A two-wall world as a dict (cheap textures), with ``changes`` as {(table, key): value} or {table: value}."""
    d = {
        "kind": "world",
        "world": {"name": "test"},
        "walls": [
            {"name": "front", "start_mm": [1000.0, -800.0], "end_mm": [1000.0, 800.0], "height_mm": 1000.0,
             "texture": "gravel"},
            {"name": "side", "start_mm": [-200.0, 500.0], "end_mm": [900.0, 500.0], "height_mm": 1000.0,
             "bottom_mm": 100.0, "texture": "gravel", "offset_mm": [40.0, 0.0]},
        ],
        "observer": {"start_mm": [0.0, 0.0], "heading_deg": 0.0, "speed_mm_s": 200.0, "eye_height_mm": 500.0,
                     "body_radius_mm": 100.0},
        "camera": {"resolution_px": [40, 32], "fov_x_deg": 30.0, "aperture_radius_mm": 15.0,
                   "focus_distance_mm": 250.0},
        "fixations": {"directions_deg": [-30.0, 0.0, 30.0], "window_px": [20, 16], "max_range_mm": 2500.0},
        "control": {"dt_s": 0.1, "frames_per_step": 3, "steps": 4, "clearance_mm": 400.0, "max_turn_deg": 30.0,
                    "min_speed_mm_s": 50.0},
        "render": {"spp": 8, "seed": 3},
    }
    for key, v in (changes or {}).items():
        if isinstance(key, tuple):
            table, sub = key
            if isinstance(table, tuple):  # (("walls", i), key)
                d[table[0]][table[1]][sub] = v
            else:
                d[table][sub] = v
        else:
            d[key] = v
    return d


# -- spec validation -------------------------------------------------------------------------------------------
class TestSpec:
    def test_builtins_load(self):
        for name in BUILTINS:
            w = load_world_spec(name)
            assert w.name == name and w.source == f"scenes/{name}.toml"
            assert w.width_px != w.height_px  # non-square frames
            check_pose(w, w.start_pose)

    def test_overrides(self):
        w = load_world_spec("world_corridor")
        assert w.with_overrides({"control.steps": 5}).control.steps == 5
        w2 = w.with_overrides({"walls[1].contrast": 0.25})
        assert w2.walls[1].contrast == 0.25 and w2.walls[0].contrast == 1.0
        with pytest.raises(SpecError, match="control.stepz"):
            w.with_overrides({"control.stepz": 5})
        with pytest.raises(SpecError, match=r"walls\[0\]\.height_mm must be > 0, got 0"):
            w.with_overrides({"walls[0].height_mm": 0.0})

    @pytest.mark.parametrize("changes, pattern", [
        ({("observer", "start_mm"): [990.0, 0.0]}, (r"observer\.start_mm = \[990, 0\] is 10 mm from walls\[0\] "
                                                     r"\('front'\), within observer\.body_radius_mm = 100")),
        ({("observer", "start_mm"): [1000.0, 0.0]}, r"observer\.start_mm = \[1000, 0\] is 0 mm from walls\[0\]"),
        ({("fixations", "directions_deg"): []}, r"fixations\.directions_deg must list at least one fixation"),
        ({(("walls", 1), "height_mm"): 0.0}, r"walls\[1\]\.height_mm must be > 0, got 0"),
        ({(("walls", 1), "end_mm"): [-200.0, 500.0]}, (r"walls\[1\]\.end_mm = \[-200\.0, 500\.0\] equals "
                                                        r"walls\[1\]\.start_mm: a wall of zero length")),
        ({(("walls", 1), "colour"): "red"}, r"unknown key walls\[1\]\.colour = 'red'"),
        ({("observer", "eyes"): 2}, r"unknown key observer\.eyes = 2"),
        ({"floor": {}}, r"unknown key 'floor'"),
        ({(("walls", 0), "texture"): "no_such_texture"}, r"walls\[0\]\.texture = 'no_such_texture'"),
        ({("observer", "eye_height_mm"): 1500.0}, r"observer\.eye_height_mm = 1500\.0 is above every wall's top"),
        ({("observer", "eye_height_mm"): 50.0, (("walls", 0), "bottom_mm"): 100.0},
         r"observer\.eye_height_mm = 50\.0 is below every wall's bottom"),
        ({("camera", "focus_distance_mm"): 0.0}, r"camera\.focus_distance_mm must be > 0, got 0"),
        ({("camera", "focus_distance_mm"): -5.0}, r"camera\.focus_distance_mm must be > 0, got -5"),
        ({("control", "dt_s"): 0.0}, r"control\.dt_s must be > 0, got 0"),
        ({("control", "frames_per_step"): 0}, r"control\.frames_per_step must be >= 1, got 0"),
        ({("control", "steps"): -1}, r"control\.steps must be >= 1, got -1"),
        ({("fixations", "window_px"): [40, 16]}, r"fixations\.window_px = \[40, 16\] with iqm\.Lc = 2"),
        ({("control", "clearance_mm"): 200.0}, r"control\.clearance_mm = 200\.0 must be > camera\.focus_distance_mm"),
        ({"kind": "scene"}, r"kind = 'scene' is not a world spec \(a scene spec\? use `vtcsuite render`"),
        ({"walls": []}, r"walls"),
    ])
    def test_bad_world(self, changes, pattern):
        with pytest.raises(SpecError, match=pattern) as exc:
            parse_world(small_world(changes), "bad.toml")
        assert str(exc.value).startswith("bad.toml: ")

    def test_check_pose(self):
        w = parse_world(small_world(), "w.toml")
        check_pose(w, Pose(500.0, 0.0, 0.0))
        with pytest.raises(SpecError, match=r"w\.toml: pose = \[500, 450\] is 50 mm from walls\[1\] \('side'\)"):
            check_pose(w, Pose(500.0, 450.0, 0.0), key="pose")


# -- plan geometry ------------------------------------------------------------------------------------------------
def random_world(rng, n=6):
    d = small_world()
    walls = []
    for i in range(n):
        a = rng.uniform(-2000, 2000, 2)
        b = a + rng.uniform(-1500, 1500, 2)
        bottom = float(rng.choice([0.0, 700.0])) if i else 0.0  # some walls lie above the eye (500 mm)
        walls.append({"name": f"w{i}", "start_mm": a.tolist(), "end_mm": b.tolist(), "height_mm": 900.0,
                      "bottom_mm": bottom, "texture": "gravel"})
    d["walls"] = walls
    d["observer"]["body_radius_mm"] = 1e-3
    d["fixations"]["max_range_mm"] = 3000.0
    return parse_world(d, "random")


def brute_cast(world, o, ang_deg):
    """The nearest hit by solving o + t d = a + s (b - a) for (t, s) per wall with a linear solve."""
    d = np.array([math.cos(math.radians(ang_deg)), math.sin(math.radians(ang_deg))])
    best = (math.inf, -1)
    e = world.observer.eye_height_mm
    for i, w in enumerate(world.walls):
        a, b = np.array(w.start_mm), np.array(w.end_mm)
        M = np.column_stack([d, a - b])
        if abs(np.linalg.det(M)) < 1e-12 or not (w.bottom_mm <= e <= w.bottom_mm + w.height_mm):
            continue
        t, s = np.linalg.solve(M, a - o)
        if t > 0 and 0 <= s <= 1 and t <= world.fixations.max_range_mm and t < best[0]:
            best = (t, i)
    return best


def test_cast_ray_matches_linear_solve():
    rng = np.random.default_rng(12)
    hits = 0
    for _ in range(6):
        world = random_world(rng)
        for _ in range(60):
            o = rng.uniform(-1500, 1500, 2)
            ang = rng.uniform(-180, 180)
            t, i = brute_cast(world, o, ang)
            h = cast_ray(world, o[0], o[1], ang)
            assert h.wall_index == i
            if i < 0:
                assert h.range_mm == math.inf and math.isnan(h.point_mm[0])
                continue
            hits += 1
            assert h.range_mm == pytest.approx(t, rel=1e-9, abs=1e-9)
            d = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
            np.testing.assert_allclose(h.point_mm, o + t * d, atol=1e-7)
            w = world.walls[i]
            e = np.subtract(w.end_mm, w.start_mm)
            # incidence: the angle between the ray and the wall's normal = 90 deg - angle to the wall itself
            along = abs(d @ e) / np.linalg.norm(e)
            assert h.incidence_deg == pytest.approx(90.0 - math.degrees(math.acos(min(1.0, along))), abs=1e-6)
    assert hits > 50  # the random rays did meet walls


def test_fixation_points_follow_the_heading():
    w = parse_world(small_world(), "w")
    pose = Pose(100.0, -50.0, 10.0)
    pts = fixation_points(w, pose)
    for d, p, h in zip(w.directions_deg, pts, fixation_hits(w, pose)):
        assert p == (h.point_mm if h.wall_index >= 0 else None)
        ref = cast_ray(w, pose.x_mm, pose.y_mm, pose.heading_deg + d)
        assert ref == h
    assert pts[1] is not None and pts[1][0] == pytest.approx(1000.0)


def test_fixation_truth_matches_finite_differences():
    rng = np.random.default_rng(5)
    for _ in range(20):
        E0, P = rng.uniform(-1000, 1000, 2), rng.uniform(-1000, 1000, 2)
        v = heading_velocity(rng.uniform(-180, 180), rng.uniform(50, 500))
        R, Rd, Rdd = fixation_truth(E0, v, P)
        h = 1e-3  # s
        r = [float(np.linalg.norm(P - (E0 + v * t))) for t in (-h, 0.0, h)]
        assert R == pytest.approx(r[1], rel=1e-12)
        assert Rd == pytest.approx((r[2] - r[0]) / (2 * h), rel=1e-6, abs=1e-6)
        assert Rdd == pytest.approx((r[2] - 2 * r[1] + r[0]) / h ** 2, rel=1e-4, abs=1e-3)
    # broadcasting over points
    Rs, _, _ = fixation_truth([0.0, 0.0], [100.0, 0.0], [[300.0, 400.0], [0.0, 5.0]])
    np.testing.assert_allclose(Rs, [500.0, 5.0])


def test_wall_distances_match_dense_sampling():
    rng = np.random.default_rng(7)
    world = random_world(rng)
    s = np.linspace(0.0, 1.0, 40001)
    for _ in range(20):
        p = rng.uniform(-2500, 2500, 2)
        got = wall_distances_mm(world, p[0], p[1])
        for i, w in enumerate(world.walls):
            a, b = np.array(w.start_mm), np.array(w.end_mm)
            pts = a[None] + s[:, None] * (b - a)[None]
            brute = np.min(np.hypot(*(pts - p).T))
            step = np.linalg.norm(b - a) / (len(s) - 1)
            assert brute - 0.5 * step - 1e-9 <= got[i] <= brute + 1e-9


@pytest.mark.parametrize("name", ["world_corridor", "world_obstacle", "world_oblique"])
def test_view_plates_agree_with_cast_ray(name):
    world = load_world_spec(name)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(25):
        pose = Pose(rng.uniform(-200, 1500), rng.uniform(-400, 400), rng.uniform(-60, 60))
        for h in fixation_hits(world, pose):
            if h.wall_index < 0:
                continue
            plates = view_plates(world, (pose.x_mm, pose.y_mm), h.point_mm)
            # the optical axis (pixel ray (0, 0, 1)) meets the fixated wall at the plan range
            Z, idx = intersect(plates, np.array([0.0, 0.0, 1.0]))
            assert int(idx) == h.wall_index and float(Z) == pytest.approx(h.range_mm, rel=1e-9)
            # a horizontal ray delta deg to the left of the axis: direction (-tan delta, 0, 1), depth R cos delta
            axis = math.degrees(math.atan2(h.point_mm[1] - pose.y_mm, h.point_mm[0] - pose.x_mm))
            for delta in (-12.0, 7.0):
                ref = cast_ray(world, pose.x_mm, pose.y_mm, axis + delta)
                Z, idx = intersect(plates, np.array([-math.tan(math.radians(delta)), 0.0, 1.0]))
                if ref.wall_index >= 0:
                    assert int(idx) == ref.wall_index
                    assert float(Z) == pytest.approx(ref.range_mm * math.cos(math.radians(delta)), rel=1e-9)
            for p in plates:  # every plate faces the camera: the normal points away from it
                assert np.dot(p.normal, p.centre_mm) > 0
            checked += 1
    assert checked > 20


# -- rendering ---------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def front_world():
    """One fronto wall 1000 mm ahead (gravel: a photograph, cheap to load)."""
    d = small_world()
    d["walls"] = d["walls"][:1]
    return parse_world(d, "front")


def _central_iqm(world, img):
    from vtcsuite.analysis.iqm import iqm
    H, W = img.shape
    ww, wh = world.fixations.window_px
    return iqm(img, Lc=world.iqm.Lc, Lr=world.iqm.Lr, window=((H - wh) // 2, (H + wh) // 2, (W - ww) // 2,
                                                               (W + ww) // 2))


def test_render_is_sharp_at_R0_and_blurred_beyond(front_world):
    """The thin-lens/near-pinhole ratio of the central window's debiased IQM (two half-budget renders, which
    cancels the Monte Carlo inflation): ~1 with the fixated point at R0, falling as the range grows (the blur
    radius a f_px (1/R0 - 1/R) grows: 0, 2.2, 3.1 px here)."""
    from vtcsuite.analysis.pipeline import debiased_iqm
    from vtcsuite.render.world import FixationRenderer
    w = front_world.with_overrides({"render.spp": 128})
    R0 = w.focus_distance_mm
    lens, pinhole = FixationRenderer(w), FixationRenderer(w.with_overrides({"camera.aperture_radius_mm": 1e-3}))

    def diqm(r, eye):
        a, b = r.render_halves(eye, (1000.0, 0.0), seed=1)
        assert a.dtype == np.float32 and a.shape == (w.height_px, w.width_px)
        return float(debiased_iqm(_central_iqm(w, 0.5 * (a + b)), _central_iqm(w, a), _central_iqm(w, b)))

    ratios = []
    for R in (R0, 2 * R0, 3.6 * R0):
        eye = (1000.0 - R, 0.0)
        ratios.append(diqm(lens, eye) / diqm(pinhole, eye))
    assert ratios[0] == pytest.approx(1.0, abs=0.1)
    assert ratios[0] > ratios[1] > ratios[2]
    assert ratios[2] < 0.7 * ratios[0]


def test_render_deterministic_and_matches_per_view_scene(front_world):
    from vtcsuite.render.world import FixationRenderer
    w = copy.deepcopy(front_world).with_overrides({"render.noise_std": 0.01})
    r = FixationRenderer(w)
    eye, look = (150.0, -120.0), (1000.0, 200.0)  # an oblique view: 20.6 deg off the wall's normal
    a, b, c = r.render(eye, look, seed=4), r.render(eye, look, seed=4), r.render(eye, look, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    ha, hb = r.render_halves(eye, look, seed=4)
    np.testing.assert_array_equal(ha, r.render_halves(eye, look, seed=4)[0])
    assert not np.array_equal(ha, hb)
    # the slow path (a scene built from view_plates in the camera frame) renders the same view: compared with a
    # near-pinhole aperture (the thin lens's sample streams differ between the two scenes), where a mirrored or
    # misplaced texture would decorrelate the images
    g = w.with_overrides({"render.noise_std": 0.0, "render.spp": 256, "camera.aperture_radius_mm": 1e-3})
    slow = FixationRenderer(g, mode="reload").render(eye, look, seed=4)
    fast = FixationRenderer(g).render(eye, look, seed=4)
    assert np.corrcoef(slow.ravel(), fast.ravel())[0, 1] > 0.99
    assert np.corrcoef(slow.ravel(), fast[:, ::-1].ravel())[0, 1] < 0.5
    assert float(np.mean(np.abs(slow - fast))) < 0.01 * float(np.mean(slow))


def test_halves_share_one_exposure_of_sensor_noise(front_world):
    """render_halves: independent Monte Carlo, the same sensor noise in both halves (one exposure), so the
    debiased IQM removes the renderer's inflation and keeps the camera's. Against the same halves rendered
    without sensor noise: both differ from them by one and the same noise field, of the spec's std."""
    from vtcsuite.render.world import FixationRenderer
    sd = 0.02
    eye, look = (150.0, -120.0), (1000.0, 200.0)
    noisy = FixationRenderer(front_world.with_overrides({"render.noise_std": sd})).render_halves(eye, look, seed=7)
    clean = FixationRenderer(front_world.with_overrides({"render.noise_std": 0.0})).render_halves(eye, look, seed=7)
    na, nb = (n.astype(np.float64) - c for n, c in zip(noisy, clean))
    np.testing.assert_allclose(na, nb, atol=1e-6)
    assert np.std(na) == pytest.approx(sd, rel=0.1)
    assert not np.array_equal(clean[0], clean[1])  # the Monte Carlo halves are independent
