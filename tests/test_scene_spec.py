"""Scene specs (kind = "scene"): validation messages, the plates they imply and the scene geometry."""

import math

import numpy as np
import pytest

from vtcsuite.errors import SpecError
from vtcsuite.scenes.geometry import (
    Plate,
    coc_map,
    depth_derivatives,
    depth_map,
    intersect,
    pixel_rays,
    slant_rotation,
)
from vtcsuite.scenes.scene import CHANNELS, load_scene_spec, parse_scene_spec


def base(**tables):
    raw = {"name": "t", "kind": "scene",
           "camera": {"resolution_px": [64, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0,
                      "focus_distance_mm": 200.0},
           "background": {"texture": "noise_b100", "distance_mm": 600.0},
           "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]}}
    for k, v in tables.items():
        if isinstance(v, dict) and isinstance(raw.get(k), dict):
            raw[k] = {**raw[k], **v}
        else:
            raw[k] = v
    return raw


def parse(**tables):
    return parse_scene_spec(base(**tables), source="t.toml")


def error(**tables) -> str:
    with pytest.raises(SpecError) as e:
        parse(**tables)
    return str(e.value)


# -- bad inputs: clear errors naming the key and the value -------------------------------------------
def test_focus_list_empty_unsorted_and_both_forms():
    cam = {"focus_distance_mm": None}
    assert "camera.focus_distances_mm must list at least one" in error(camera={**cam, "focus_distances_mm": []})
    m = error(camera={**cam, "focus_distances_mm": [200.0, 300.0, 250.0]})
    assert "camera.focus_distances_mm must be strictly increasing (item 2, 250.0, follows 300.0)" in m
    assert "strictly increasing" in error(camera={**cam, "focus_distances_mm": [200.0, 200.0]})
    m = error(camera={"focus_distances_mm": [200.0, 300.0]})
    assert "give exactly one of camera.focus_distance_mm, camera.focus_distances_mm" in m
    assert "got focus_distance_mm, focus_distances_mm" in m


def test_background_that_does_not_cover_the_view():
    m = error(background={"size_mm": [50.0, 50.0]})
    assert m.startswith("t.toml: background.size_mm = [50.0, 50.0] does not cover the view plus blur")
    # turned nearly edge-on and far off-axis, the corner rays miss the plane's front
    m = error(background={"slant_deg": [0.0, 79.0], "distance_mm": 300.0},
              camera={"fov_x_deg": 60.0})
    assert "background.slant_deg = [0.0, 79.0]" in m and "does not cover the view" in m


def test_occluder_behind_the_background_and_reached_by_the_camera():
    occ = {"texture": "pebbles", "distance_mm": 700.0, "size_mm": [40.0, 40.0]}
    m = error(occluders=[occ])
    assert "occluders[0].distance_mm = 700.0 is behind the background, which is at 600 mm" in m
    # a slanted background: the check is along the occluder's corner rays, not at its centre
    m = error(occluders=[{**occ, "distance_mm": 580.0, "centre_mm": [60.0, 0.0]}],
              background={"slant_deg": [0.0, 30.0]})
    assert "occluders[0].distance_mm = 580.0 is behind the background" in m
    m = error(occluders=[{**occ, "distance_mm": 100.0}], motion={"frames": 3, "step_mm": 50.0, "speed_mm_s": 10.0})
    assert "occluders[0].distance_mm = 100.0: the camera reaches it" in m


def test_channel_names_and_groups():
    m = error(output={"channels": ["Y", "depht.Z"]})
    assert "output.channels[1] must be one of " + ", ".join(CHANNELS) + ", got 'depht.Z'" in m
    assert "must include 'Y'" in error(output={"channels": ["depth.Z"]})
    assert "must give R, G, B together (got R, G)" in error(output={"channels": ["Y", "R", "G"]})


def test_unknown_keys_in_tables_and_arrays_of_tables():
    assert "unknown key background.slant = " in error(background={"slant": [0, 1]})
    m = error(occluders=[{"texture": "pebbles", "distance_mm": 300.0, "size_mm": [40.0, 40.0], "colour": 1}])
    assert "unknown key occluders[0].colour = 1 (known in [[occluders]]: texture," in m
    m = error(occluders=[{"texture": "pebbles", "distance_mm": -3.0, "size_mm": [40.0, 40.0]}])
    assert "occluders[0].distance_mm must be > 0, got -3.0" in m
    assert "missing required key occluders[0].size_mm" in error(occluders=[{"texture": "pebbles",
                                                                            "distance_mm": 300.0}])


def test_motion_reference_and_windows():
    assert "motion.frames = 3 needs motion.step_mm > 0" in error(motion={"frames": 3})
    assert "give exactly one of motion.speed_mm_s, motion.dt_s" in error(motion={"frames": 3, "step_mm": 5.0})
    m = error(render={"renderer": "reference"}, background={"slant_deg": [0.0, 20.0]})
    assert "render.renderer = 'reference' renders one fronto-parallel background" in m
    m = error(iqm={"grid": [20, 2]})
    assert "iqm.grid = [20, 2]:" in m and "smaller than one set of offsets" in m
    m = error(iqm={"windows_px": [[0, 0, 30, 30]]})
    assert "iqm.windows_px = [[0, 0, 30, 30]]: window 'w0'" in m and "3 px past the left edge" in m


def test_builtin_scene_specs_load():
    for name in ("dfd_slanted", "dfd_occlusion", "dfd_focal_stack"):
        s = load_scene_spec(name)
        assert s.frame_ids() and s.windows()


# -- what a spec implies -------------------------------------------------------------------------------
def test_kinematics_closed_form_with_acceleration():
    s = parse(motion={"frames": 5, "step_mm": 10.0, "speed_mm_s": 20.0, "accel_mm_s2": 8.0})
    for i, (t, z, v, a) in enumerate(s.kinematics()):
        assert z == pytest.approx(10.0 * i)
        assert 20.0 * t + 4.0 * t * t == pytest.approx(z, abs=1e-9)  # s = v0 t + a t^2 / 2
        assert v == pytest.approx(20.0 + 8.0 * t) and a == 8.0


def test_default_background_covers_the_padded_view_at_every_frame():
    s = parse(background={"slant_deg": [10.0, 35.0]}, motion={"frames": 4, "step_mm": 60.0, "speed_mm_s": 10.0})
    plates = s.plates()
    for _, z, _, _ in s.kinematics():
        Z, _ = depth_map(plates, s.width_px, s.height_px, s.focal_length_px, camera_z_mm=z)
        pad = math.ceil(float(np.max(np.abs(s.coc_px(Z, 200.0)))) + 0.5) + 1  # the blur margin, px
        Z, idx = depth_map(plates, s.width_px, s.height_px, s.focal_length_px, camera_z_mm=z, pad_px=pad)
        assert np.all(idx == 0) and np.all(np.isfinite(Z))
        # and the default is tight: 10 % to spare, so a 30 % wider margin already reaches the edge
        Z, idx = depth_map(plates, s.width_px, s.height_px, s.focal_length_px, camera_z_mm=z,
                           pad_px=pad + int(0.3 * s.width_px))
    assert np.any(idx == -1)


def test_focal_stack_frame_ids_and_scene_type():
    s = parse(camera={"focus_distance_mm": None, "focus_distances_mm": [150.0, 300.0, 900.0]})
    assert s.scene_type == "focal stack" and s.frame_ids() == [(0, 0), (0, 1), (0, 2)]


# -- geometry against brute force ------------------------------------------------------------------------
def test_depth_map_against_a_per_pixel_loop():
    R = slant_rotation(15.0, -25.0)
    bg = Plate("bg", "noise_b100", (5.0, -3.0, 500.0), tuple(map(tuple, R)), (400.0, 400.0), 0.5)
    occ = Plate("occ", "pebbles", (-20.0, 10.0, 300.0), tuple(map(tuple, np.eye(3))), (25.0, 15.0), 0.5)
    W, H, f = 24, 18, 30.0
    Z, idx = depth_map([bg, occ], W, H, f, camera_z_mm=40.0)
    for r in range(H):
        for c in range(W):
            d = np.array([(c + 0.5 - W / 2) / f, (r + 0.5 - H / 2) / f, 1.0])
            best, who = math.inf, -1
            for k, p in enumerate((bg, occ)):
                n = np.asarray(p.rotation)[:, 2]
                centre = np.array(p.centre_mm) - [0, 0, 40.0]
                t = n.dot(centre) / n.dot(d)
                q = t * d - centre
                ex, ey = np.asarray(p.rotation)[:, 0], np.asarray(p.rotation)[:, 1]
                if t > 0 and abs(q.dot(ex)) <= p.half_size_mm[0] and abs(q.dot(ey)) <= p.half_size_mm[1] and t < best:
                    best, who = t, k
            assert idx[r, c] == who
            assert Z[r, c] == pytest.approx(best, rel=1e-12)
    assert (idx == 1).any() and (idx == 0).any()


def test_positive_about_y_brings_the_right_side_nearer():
    p = Plate("bg", "noise_b100", (0.0, 0.0, 500.0), tuple(map(tuple, slant_rotation(0.0, 30.0))), (900.0, 900.0), 1.0)
    Z, _ = depth_map([p], 32, 32, 40.0)
    assert Z[16, -1] < Z[16, 0]
    q = Plate("bg", "noise_b100", (0.0, 0.0, 500.0), tuple(map(tuple, slant_rotation(30.0, 0.0))), (900.0, 900.0), 1.0)
    Z, _ = depth_map([q], 32, 32, 40.0)
    assert Z[-1, 16] > Z[0, 16]  # positive about_x: the bottom side farther


def test_depth_rates_against_finite_differences():
    p = Plate("bg", "noise_b100", (0.0, 0.0, 500.0), tuple(map(tuple, slant_rotation(20.0, 40.0))), (900.0, 900.0), 1.0)
    d = pixel_rays(40, 30, 35.0, cols=np.array([3.5, 20.0, 37.2]), rows=np.array([2.5, 15.0, 28.0]))
    v, a, t, h = 30.0, -4.0, 2.0, 1e-4
    s = lambda tt: v * tt + 0.5 * a * tt * tt  # noqa: E731
    Z, Zd, Zdd, _ = depth_derivatives([p], d, camera_z_mm=s(t), speed_mm_s=v + a * t, accel_mm_s2=a)
    Zp, _ = intersect([p], d, camera_z_mm=s(t + h))
    Zm, _ = intersect([p], d, camera_z_mm=s(t - h))
    np.testing.assert_allclose(Zd, (Zp - Zm) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(Zdd, (Zp - 2 * Z + Zm) / h**2, rtol=1e-3)


def test_coc_sign_and_value():
    c = coc_map(np.array([100.0, 200.0, 400.0]), aperture_radius_mm=5.0, f_px=300.0, focus_distance_mm=200.0)
    np.testing.assert_allclose(c, 5.0 * 300.0 * (1 / 200.0 - 1 / np.array([100.0, 200.0, 400.0])))
    assert c[0] < 0 and c[1] == 0 and c[2] > 0


def test_occluder_out_of_view_or_coplanar_overlap_is_refused():
    occ = {"texture": "pebbles", "distance_mm": 300.0, "size_mm": [40.0, 40.0]}
    m = error(occluders=[{**occ, "centre_mm": [5000.0, 0.0]}])
    assert "occluders[0] (centre_mm = [5000.0, 0.0]" in m and "is outside the view at every frame" in m
    m = error(occluders=[occ, {**occ, "centre_mm": [10.0, 5.0]}])
    assert "occluders[0] and occluders[1] overlap at the same distance_mm = 300.0" in m
    parse(occluders=[occ, {**occ, "centre_mm": [10.0, 5.0], "distance_mm": 280.0}])  # nearer: fine
    parse(occluders=[occ, {**occ, "centre_mm": [41.0, 0.0]}])  # same distance, disjoint: fine


def test_plates_are_computed_once_per_spec():
    s = parse(background={"slant_deg": [0.0, 30.0]}, motion={"frames": 50, "step_mm": 5.0, "speed_mm_s": 5.0})
    assert s.plates()[0] is s.plates()[0]  # cached: a frame's render does not redo the per-frame sizing
