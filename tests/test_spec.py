"""Spec loading and validation: every bad input names the file, the key and the value."""

import math

import pytest

from vtcsuite.scenes.spec import SpecError, load_spec, parse_spec

BASE = {
    "name": "t",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 100.0, "speed_mm_s": 50.0},
}


def spec(**patch):
    import copy
    d = copy.deepcopy(BASE)
    for dotted, v in patch.items():
        table, key = dotted.split("__")
        if v is None:
            d[table].pop(key, None)
        else:
            d[table][key] = v
    return parse_spec(d, source="test.toml")


def test_paper_spec_loads_and_is_the_paper_experiment():
    s = load_spec("paper")
    assert s.focus_distance_mm == 200.0
    assert s.distances_mm[0] == 900.0 and s.distances_mm[-1] == 210.0 and len(s.distances_mm) == 70
    assert len(s.textures) >= 12
    assert s.focal_length_px == pytest.approx(128 / math.tan(math.radians(15)))
    # the blur radius stays above the IQM offsets over most of the path (documented in the spec)
    above = [R for R in s.distances_mm if s.blur_radius_px(R) > 5]
    assert len(above) / len(s.distances_mm) > 0.85


def test_kinematics_constant_speed_and_acceleration():
    s = spec()
    k = s.kinematics()
    assert [r for _, r, _, _ in k] == [900.0, 800.0, 700.0, 600.0, 500.0, 400.0, 300.0]
    assert all(rd == -50.0 and rdd == 0.0 for _, _, rd, rdd in k)
    assert k[3][0] == pytest.approx(6.0)
    a = spec(trajectory__accel_mm_s2=10.0).kinematics()
    for t, R, Rd, Rdd in a:  # R(t) = 900 - (50 t + 5 t^2), exact
        assert R == pytest.approx(900 - 50 * t - 5 * t * t, abs=1e-9)
        assert Rd == pytest.approx(-(50 + 10 * t)) and Rdd == -10.0


def test_alternative_camera_parametrisations():
    s = spec(camera__fov_x_deg=None, camera__focal_length_mm=25.0, camera__sensor_width_mm=13.4,
             camera__aperture_radius_mm=None, camera__f_number=2.0)
    assert s.aperture_radius_mm == pytest.approx(6.25)
    assert s.fov_x_deg == pytest.approx(math.degrees(2 * math.atan(6.7 / 25)))


def test_digest_changes_with_any_setting():
    assert spec().digest != spec(camera__aperture_radius_mm=7.0).digest
    assert spec().digest == spec().digest


@pytest.mark.parametrize("patch,match", [
    ({"camera__fov": 30}, r"test.toml: unknown key camera.fov = 30"),
    ({"camera__focus_distance_mm": 0.0}, r"camera.focus_distance_mm must be > 0, got 0.0"),
    ({"camera__focus_distance_mm": -3}, r"camera.focus_distance_mm must be > 0, got -3"),
    ({"camera__aperture_radius_mm": 0.0}, r"camera.aperture_radius_mm must be > 0, got 0.0"),
    ({"camera__resolution_px": [96, "x"]}, r"camera.resolution_px must be a \[width, height\]"),
    ({"camera__resolution_px": [20, 20]}, r"too small for the IQM"),
    ({"trajectory__start_mm": 0.0}, r"trajectory.start_mm must be > 0, got 0.0"),
    ({"trajectory__stop_mm": 150.0}, r"trajectory.stop_mm = 150.0 must be > camera.focus_distance_mm"),
    ({"trajectory__stop_mm": 200.0}, r"trajectory.stop_mm = 200.0 must be > camera.focus_distance_mm"),
    ({"trajectory__step_mm": -1.0}, r"trajectory.step_mm must be > 0, got -1.0"),
    ({"trajectory__dt_s": 1.0}, r"give exactly one of trajectory.speed_mm_s, trajectory.dt_s"),
    ({"target__textures": []}, r"target.textures must be non-empty"),
    ({"target__illumination": "sun"}, r"target.illumination must be one of emissive, diffuse, got 'sun'"),
])
def test_bad_values_name_key_and_value(patch, match):
    with pytest.raises(SpecError, match=match):
        spec(**patch)


def test_unknown_table_and_top_level_key():
    with pytest.raises(SpecError, match=r"unknown key 'lens'"):
        parse_spec({**BASE, "lens": {}}, source="x.toml")


@pytest.mark.parametrize("spp", [0, -4])
def test_non_positive_spp(spp):
    with pytest.raises(SpecError, match=rf"render.spp must be >= 1, got {spp}"):
        parse_spec({**BASE, "render": {"spp": spp}}, source="x.toml")


def test_toml_file_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = 'x'\n[camera]\nresolution_px = [96, 96]\nfov_x_deg = 30\naperture_radius_mm = 8\n"
                 "focus_distance_mm = 200\nzoom = 2\n")
    with pytest.raises(SpecError, match=r"bad.toml: unknown key camera.zoom = 2"):
        load_spec(p)
    p.write_text("name = [")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(p)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_spec(tmp_path / "nope.toml")
