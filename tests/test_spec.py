"""Spec loading and validation: every bad input names the file, the key and the value."""

import math
from pathlib import Path

import pytest
from pydantic import ValidationError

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


# -- typed specs: attribute access, .data, JSON Schema ------------------------------------------------
def test_attribute_access_and_data_keep_todays_structure():
    s = spec()
    assert s.camera.focus_distance_mm == 200.0 and s.render.spp == 64 and s.iqm.Lc == 5
    d = s.data
    assert d["render"]["spp"] == 64 and d["target"]["slant_deg"] == [0.0, 0.0]
    assert "fov_x_deg" in d["camera"] and "f_number" not in d["camera"]  # not given: absent, as before
    assert set(d) == {"name", "description", "camera", "target", "trajectory", "render", "iqm"}
    d["render"]["spp"] = 1  # .data is a copy: the spec cannot be changed through it
    assert s.data["render"]["spp"] == 64
    assert parse_spec(s.data, source="again").digest == s.digest  # round trip through .data (as manifests do)
    with pytest.raises(ValidationError):
        s.render.spp = 3  # frozen


def test_json_schema_describes_the_spec_file():
    import jsonschema

    from vtcsuite.scenes.spec import Spec, read_toml

    schema = Spec.json_schema()
    assert schema["additionalProperties"] is False and {"camera", "target", "trajectory"} <= set(schema["required"])
    raw, _ = read_toml("paper")
    jsonschema.validate(raw, schema)
    bad = {**raw, "camera": {**raw["camera"], "zoom": 2}}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


@pytest.mark.parametrize("patch,match", [
    ({"camera__fov_x_deg": True}, r"camera.fov_x_deg must be a number, got True"),  # bool is not a number
    ({"camera__resolution_px": ["96", 96]}, r"camera.resolution_px must be a \[width, height\] of integers, got \['96', 96\]"),
    ({"camera__resolution_px": [96.0, 96]}, r"camera.resolution_px must be a \[width, height\] of integers"),
    ({"trajectory__start_mm": "900"}, r"trajectory.start_mm must be a number, got '900'"),
    ({"target__textures": "grass"}, r"target.textures must be a list of strings, got 'grass'"),
])
def test_strict_types_no_coercion(patch, match):
    with pytest.raises(SpecError, match=match):
        spec(**patch)


def test_int_accepted_where_a_float_is_meant_and_kept_as_given():
    s = spec(trajectory__start_mm=900, camera__aperture_radius_mm=8)
    assert s.data["trajectory"]["start_mm"] == 900 and isinstance(s.data["trajectory"]["start_mm"], int)
    assert s.distances_mm == spec().distances_mm


# -- finite numbers and bounds ------------------------------------------------------------------------
NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("dotted,value", [
    ("camera__focus_distance_mm", NAN), ("camera__fov_x_deg", INF), ("camera__aperture_radius_mm", INF),
    ("target__size_mm", INF), ("target__texel_mm", NAN), ("target__radiance", INF),
    ("trajectory__start_mm", INF), ("trajectory__stop_mm", -INF), ("trajectory__step_mm", NAN),
    ("trajectory__speed_mm_s", INF), ("trajectory__accel_mm_s2", NAN),
])
def test_non_finite_numbers_refused(dotted, value):
    table, key = dotted.split("__")
    with pytest.raises(SpecError, match=rf"test.toml: {table}.{key} must be a finite number, got -?{value!r}"):
        spec(**{dotted: value})


def test_non_finite_items_and_iqm():
    with pytest.raises(SpecError, match=r"target.slant_deg\[1\] must be a finite number, got nan"):
        spec(target__slant_deg=[0.0, NAN])
    with pytest.raises(SpecError, match=r"iqm.window_fraction must be a finite number, got inf"):
        parse_spec({**BASE, "iqm": {"window_fraction": INF}}, source="test.toml")


def test_non_finite_in_a_toml_file_names_the_file(tmp_path):
    p = tmp_path / "nan.toml"
    p.write_text("name = 't'\n[camera]\nresolution_px = [96, 96]\nfov_x_deg = 30\naperture_radius_mm = 8\n"
                 "focus_distance_mm = 200\n[target]\ntextures = ['noise_b100']\n[trajectory]\nstart_mm = 900\n"
                 "stop_mm = 300\nstep_mm = 100\nspeed_mm_s = 50\naccel_mm_s2 = nan\n")
    with pytest.raises(SpecError, match=rf"{p}: trajectory.accel_mm_s2 must be a finite number, got nan"):
        load_spec(p)


@pytest.mark.parametrize("patch,match", [
    ({"camera__resolution_px": [16385, 96]}, r"camera.resolution_px\[0\] must be <= 16384, got 16385"),
    ({"camera__resolution_px": [200000, 200000]}, r"camera.resolution_px\[0\] must be <= 16384, got 200000"),
    ({"camera__resolution_px": [16384, 8192]}, r"camera.resolution_px must have at most 67108864 px per frame"),
    ({"camera__resolution_px": [0, 96]}, r"camera.resolution_px\[0\] must be >= 1, got 0"),
    ({"target__texel_mm": 1e300}, r"target.texel_mm must be <= 1000, got 1e\+300"),
    ({"target__texel_mm": 1e-5}, r"target.texel_mm must be >= 0.0001, got 1e-05"),
    ({"target__size_mm": 2e6}, r"target.size_mm must be <= 1e\+06, got 2000000.0"),
    ({"target__radiance": 1e7}, r"target.radiance must be <= 1e\+06"),
    ({"trajectory__speed_mm_s": 1e7}, r"trajectory.speed_mm_s must be <= 1e\+06"),
    ({"trajectory__accel_mm_s2": -1e7}, r"trajectory.accel_mm_s2 must be >= -1e\+06"),
    ({"trajectory__start_mm": 1e8}, r"trajectory.start_mm must be <= 1e\+07"),
    ({"trajectory__speed_mm_s": None, "trajectory__dt_s": 1e5}, r"trajectory.dt_s must be <= 10000"),
    ({"camera__aperture_radius_mm": 1e5}, r"camera.aperture_radius_mm must be <= 10000"),
])
def test_bounds_are_stated(patch, match):
    with pytest.raises(SpecError, match=match):
        spec(**patch)


def test_frames_per_dataset_bounded_before_any_list_is_built():
    import time

    t0 = time.perf_counter()
    with pytest.raises(SpecError, match=r"trajectory.step_mm = 1e-06 gives 600000001 distances x 1 textures = "
                                        r"600000001 frames; at most 100000 per dataset"):
        spec(trajectory__step_mm=1e-6)
    assert time.perf_counter() - t0 < 1.0
    # the bound is on textures x distances: 7 distances x 12 textures is fine, 0.01 mm x 12 is not
    assert len(spec(target__textures=[f"noise_b{b:03d}" for b in (50, 75, 100, 125, 150)]).frame_ids()) == 35
    with pytest.raises(SpecError, match=r"60001 distances x 2 textures = 120002 frames"):
        spec(trajectory__step_mm=0.01, target__textures=["grass", "brick"])
    with pytest.raises(SpecError, match=r"render.spp must be <= 1048576"):
        parse_spec({**BASE, "render": {"spp": 1 << 21}}, source="x.toml")


def test_with_overrides_step_mm_is_bounded_too():
    with pytest.raises(SpecError, match=r"at most 100000 per dataset"):
        spec().with_overrides(step_mm=1e-6)


# -- spec files of the wrong kind -------------------------------------------------------------------------
def test_bad_spec_file_kinds_name_the_path(tmp_path, monkeypatch):
    with pytest.raises(SpecError, match=rf"spec '{tmp_path}' is a folder, not a TOML file"):
        load_spec(tmp_path)
    with pytest.raises(SpecError, match=r"spec '/dev/null' is not a regular file"):
        load_spec("/dev/null")
    b = tmp_path / "x.toml"
    b.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(SpecError, match=rf"spec '{b}' is a binary file, not TOML text"):
        load_spec(b)
    b.write_bytes(b"name = 't'\x00\n")  # valid UTF-8 but a NUL byte: binary too
    with pytest.raises(SpecError, match=rf"spec '{b}' is a binary file"):
        load_spec(b)
    e = tmp_path / "empty.toml"
    e.write_text("  \n")
    with pytest.raises(SpecError, match=rf"spec '{e}' is empty"):
        load_spec(e)
    p = tmp_path / "locked.toml"
    p.write_text("name = 't'\n")
    real = Path.read_bytes

    def denied(self):
        if self == p:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", denied)  # chmod 000 does not stop root, which runs CI here
    with pytest.raises(SpecError, match=rf"spec '{p}' cannot be read: Permission denied"):
        load_spec(p)


def test_toml_syntax_error_names_file_and_line(tmp_path):
    p = tmp_path / "syntax.toml"
    p.write_text("name = 't'\n[camera\n")
    with pytest.raises(SpecError, match=rf"{p}: not valid TOML: .*line 2"):
        load_spec(p)


def test_sequence_spec_given_to_load_spec():
    from vtcsuite.scenes.spec import builtin_spec_path
    with pytest.raises(SpecError, match=r"ttc_poster.toml: a time-to-collision sequence spec \(kind = .sequence.\); use .vtcsuite ttc."):
        load_spec(builtin_spec_path("ttc_poster"))


def test_a_spec_of_another_kind_gets_one_refusal_from_the_parser_and_from_render(capsys):
    """load_spec (the Python route) and `vtcsuite render` (the command line) refuse a sequence spec with
    the same line: what it is, its kind, the command and the Python loader that read it."""
    from vtcsuite.cli import main
    from vtcsuite.scenes.spec import builtin_spec_path

    path = builtin_spec_path("ttc_poster")
    want = (f"{path}: a time-to-collision sequence spec (kind = 'sequence'); use `vtcsuite ttc` "
            "(in Python: vtcsuite.scenes.sequence.load_sequence_spec)")
    with pytest.raises(SpecError) as exc:
        load_spec(path)
    assert str(exc.value) == want
    assert main(["render", str(path), "--out", "unused", "--quiet"]) == 2
    assert want in capsys.readouterr().err


# -- overrides ------------------------------------------------------------------------------------------------
def test_one_override_mechanism_dotted_and_convenience():
    s = spec()
    assert s.source == "test.toml"
    a = s.with_overrides({"render.spp": 32, "camera.resolution_px": [120, 120]})
    assert a.render.spp == 32 and a.width_px == 120
    assert a.source == "test.toml (with overrides: render.spp=32, camera.resolution_px=[120, 120])"
    b = s.with_overrides(spp=32, resolution=120)
    assert b.data == a.data and b.digest == a.digest
    assert s.with_overrides(spp=None).source == "test.toml"  # nothing overridden: no label
    assert a.with_overrides(seed=3).source == ("test.toml (with overrides: render.spp=32, "
                                               "camera.resolution_px=[120, 120], render.seed=3)")
    wide = parse_spec({**BASE, "camera": {**BASE["camera"], "resolution_px": [192, 96]}}, source="w")
    assert wide.with_overrides(resolution=200).camera.resolution_px == [200, 100]  # aspect ratio kept
    f = spec(camera__aperture_radius_mm=None, camera__fov_x_deg=None, camera__focal_length_mm=25.0,
             camera__sensor_width_mm=13.4, camera__f_number=2.0)
    g = f.with_overrides(aperture_radius_mm=3.0)
    assert g.aperture_radius_mm == 3.0 and "f_number" not in g.data["camera"]


def test_overrides_revalidated_and_unknown_keys_named():
    s = spec()
    with pytest.raises(SpecError, match=r"test.toml: unknown override 'render.spq' \(known: name, description, "):
        s.with_overrides({"render.spq": 3})
    with pytest.raises(SpecError, match=r"unknown override 'lens'"):
        s.with_overrides({"lens": 3})
    with pytest.raises(SpecError, match=r"unknown override 'zoom'"):
        s.with_overrides(zoom=2)
    with pytest.raises(SpecError, match=r"test.toml \(with overrides: render.spp=0\): render.spp must be >= 1, got 0"):
        s.with_overrides(spp=0)
    with pytest.raises(SpecError, match=r"render.seed must be an integer, got 'x'"):
        s.with_overrides(seed="x")


# -- textures: identity, content, keys ------------------------------------------------------------------------
def _png(path, seed=0, shape=(16, 16)):
    import numpy as np
    import skimage.io
    img = (np.random.default_rng(seed).random(shape) * 255).astype(np.uint8)
    skimage.io.imsave(path, img, check_contrast=False)
    return str(path)


def test_digest_covers_texture_content(tmp_path):
    p = _png(tmp_path / "tex.png", seed=0)
    d0 = spec(target__textures=[p]).digest
    assert spec(target__textures=[p]).digest == d0
    _png(p, seed=1)  # same name and size, other pixels
    d1 = spec(target__textures=[p]).digest
    assert d1 != d0
    _png(p, seed=0)
    assert spec(target__textures=[p]).digest == d0
    # the sequence spec too
    from vtcsuite.scenes.sequence import load_sequence_spec
    q = load_sequence_spec("ttc_poster").with_overrides({"target.texture": p})
    _png(p, seed=2)
    assert load_sequence_spec("ttc_poster").with_overrides({"target.texture": p}).digest != q.digest


def test_texture_keys_unique_per_identity(tmp_path, monkeypatch):
    from vtcsuite.datasets import frame_relpath
    from vtcsuite.scenes.textures import texture_key
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = _png(tmp_path / "a" / "tex.png"), _png(tmp_path / "b" / "tex.png", seed=1)
    g = _png(tmp_path / "a" / "grass.png")
    assert texture_key("grass") == "grass"
    keys = {texture_key(t) for t in ("grass", g, a, b)}
    assert len(keys) == 4 and all(k.startswith(("grass", "tex-")) for k in keys)
    s = spec(target__textures=["grass", g, a, b])
    paths = {frame_relpath(t, 0, 900.0) for t in s.textures}
    assert len(paths) == 4
    # the same file under two spellings: one key (normalised path) or one resolved file -> refused, naming both
    with pytest.raises(SpecError, match=rf"target.textures '{a}' and '{tmp_path}/a//tex.png' would share the frame"):
        spec(target__textures=[a, f"{tmp_path}/a//tex.png"])
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SpecError, match=rf"target.textures '{a}' and 'a/tex.png' are the same file"):
        spec(target__textures=[a, "a/tex.png"])


def test_text_file_as_texture_is_refused_at_spec_load(tmp_path):
    from vtcsuite.scenes.textures import check_texture
    t = tmp_path / "notes.png"
    t.write_text("this is not an image\n")
    with pytest.raises(ValueError, match=rf"texture file '{t}' cannot be decoded as an image: \w+"):
        check_texture(str(t))
    p = tmp_path / "s.toml"
    p.write_text("name = 't'\n[camera]\nresolution_px = [96, 96]\nfov_x_deg = 30\naperture_radius_mm = 8\n"
                 f"focus_distance_mm = 200\n[target]\ntextures = ['grass', '{t}']\n[trajectory]\nstart_mm = 900\n"
                 "stop_mm = 300\nstep_mm = 100\nspeed_mm_s = 50\n")
    with pytest.raises(SpecError, match=rf"{p}: texture '{t}': texture file '{t}' cannot be decoded"):
        load_spec(p)
    with pytest.raises(SpecError, match=r"texture 'no/such.png': texture 'no/such.png' is neither"):
        spec().with_overrides(textures=["no/such.png"])


# -- sequence specs: same validation, one override mechanism ------------------------------------------------------
def test_sequence_spec_typed_and_validated():
    from vtcsuite.scenes.sequence import SequenceSpec, load_sequence_spec, parse_sequence_spec
    s = load_sequence_spec("ttc_poster")
    assert s.motion.frames == s.data["motion"]["frames"] and s.kind == "sequence"
    assert "principal_point_px" not in s.data["camera"]
    a = s.with_overrides({"render.spp": 8})
    assert a.source.endswith("ttc_poster.toml (with overrides: render.spp=8)") and a.render.spp == 8
    assert s.with_overrides({("render", "spp"): 8}).digest == a.digest  # (table, key) read as the dotted key
    assert a.digest != s.digest
    for patch, match in [
        ({"motion.velocity_mm_s": [0.0, 0.0, NAN]}, r"motion.velocity_mm_s\[2\] must be a finite number, got nan"),
        ({"motion.dt_s": INF}, r"motion.dt_s must be a finite number, got inf"),
        ({"render.noise_std": NAN}, r"render.noise_std must be a finite number, got nan"),
        ({"analysis.kalman_q": INF}, r"analysis.kalman_q must be a finite number, got inf"),
        ({"camera.fx_px": NAN}, r"camera.fx_px must be a finite number"),
        ({"camera.principal_point_px": [INF, 0.0]}, r"camera.principal_point_px\[0\] must be a finite number"),
        ({"motion.step_pattern": [1.0, NAN]}, r"motion.step_pattern\[1\] must be a finite number"),
        ({"motion.frames": 100001}, r"motion.frames must be <= 100000, got 100001"),
        ({"camera.resolution_px": [20000, 64]}, r"camera.resolution_px\[0\] must be <= 16384"),
        ({"target.texel_mm": 1e300}, r"target.texel_mm must be <= 1000"),
        ({"motion.rotation_deg_s": [0, 0, 1e5]}, r"motion.rotation_deg_s\[2\] must be <= 3600"),
        ({"motion.frames": True}, r"motion.frames must be an integer, got True"),
        ({"motion.speed": 3}, r"unknown override 'motion.speed'"),
    ]:
        with pytest.raises(SpecError, match=match):
            s.with_overrides(patch)
    with pytest.raises(SpecError, match=r"x.toml: kind must be a string 'sequence', got 'defocus'"):
        parse_sequence_spec({**s.data, "kind": "defocus"}, source="x.toml")
    assert SequenceSpec.json_schema()["properties"]["motion"]["$ref"].endswith("Motion")


# -- closed-form poses --------------------------------------------------------------------------------------
def rk4_poses(spec, substeps=64):
    """The RK4 integration the suite used before the closed form (kept here as the independent route):
    ``dO/dt = s_k (T0 + a t) + Omega x O``, ``dM/dt = [Omega]x M`` (exact rotation per substep)."""
    import numpy as np
    m = spec.data["motion"]
    O, M = spec.initial_pose()
    T0, a = np.array(m["velocity_mm_s"], float), np.array(m["accel_mm_s2"], float)
    Om = np.radians(np.array(m["rotation_deg_s"], float))
    Wx = np.array([[0, -Om[2], Om[1]], [Om[2], 0, -Om[0]], [-Om[1], Om[0], 0]])
    pattern, dt = m["step_pattern"], float(m["dt_s"])
    out = [(O.copy(), M.copy())]
    for k in range(m["frames"] - 1):
        scale = pattern[k % len(pattern)]
        h = dt / substeps
        for j in range(substeps):
            t = k * dt + j * h

            def f(tt, O_, scale=scale):
                return scale * (T0 + a * tt) + Wx @ O_

            k1 = f(t, O)
            k2 = f(t + h / 2, O + h / 2 * k1)
            k3 = f(t + h / 2, O + h / 2 * k2)
            k4 = f(t + h, O + h * k3)
            O = O + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            th = np.linalg.norm(Om) * h
            if th > 0:
                kx = Wx / np.linalg.norm(Om)
                M = (np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx) @ M
        out.append((O.copy(), M.copy()))
    return out


@pytest.mark.parametrize("name,patch", [
    ("ttc_poster", {}), ("ttc_nasa", {}), ("ttc_van", {}),
    ("ttc_nasa", {"motion.rotation_deg_s": [3.0, -5.0, 20.0], "motion.accel_mm_s2": [10.0, -20.0, 50.0]}),
    ("ttc_poster", {"motion.rotation_deg_s": [0.0, 0.01, 0.0]}),  # tiny rotation: the Taylor branch
    ("ttc_poster", {"motion.rotation_deg_s": [40.0, 90.0, -30.0], "motion.step_pattern": [1.0, 0.3, 2.0]}),
])
def test_closed_form_poses_match_rk4(name, patch):
    import numpy as np

    from vtcsuite.scenes.sequence import load_sequence_spec
    s = load_sequence_spec(name).with_overrides(patch) if patch else load_sequence_spec(name)
    exact, rk4 = s.poses(), rk4_poses(s)
    assert len(exact) == len(rk4) == s.motion.frames
    for (O, M), (O4, M4) in zip(exact, rk4, strict=True):
        np.testing.assert_allclose(O, O4, rtol=0, atol=1e-9 * np.abs(O4).max())
        np.testing.assert_allclose(M, M4, rtol=0, atol=1e-9)


def test_closed_form_pure_translation_and_pure_rotation_by_hand():
    import numpy as np

    from vtcsuite.scenes.sequence import load_sequence_spec
    base = load_sequence_spec("ttc_poster")
    # pure translation, constant acceleration, saw-tooth pattern: O_{k+1} = O_k + s_k (T0 dt + a (t_k dt + dt^2/2))
    s = base.with_overrides({"motion.velocity_mm_s": [10.0, -20.0, -250.0], "motion.accel_mm_s2": [0.0, 5.0, 40.0],
                             "motion.rotation_deg_s": [0.0, 0.0, 0.0], "motion.step_pattern": [1.0, 0.5],
                             "motion.frames": 5, "motion.dt_s": 0.1})
    O = np.array([0.0, 0.0, s.motion.start_distance_mm])
    T0, a, dt = np.array([10.0, -20.0, -250.0]), np.array([0.0, 5.0, 40.0]), 0.1
    for k, (Ok, Mk) in enumerate(s.poses()):
        np.testing.assert_allclose(Ok, O, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(Mk, s.initial_pose()[1], atol=1e-15)
        O = O + (1.0, 0.5)[k % 2] * (T0 * dt + a * (k * dt * dt + dt * dt / 2))
    # pure rotation about the optical axis at 90 deg/s, no translation: a quarter turn per second
    r = base.with_overrides({"motion.velocity_mm_s": [0.0, 0.0, 0.0], "motion.rotation_deg_s": [0.0, 0.0, 90.0],
                             "motion.frames": 5, "motion.dt_s": 0.5, "target.slant_deg": [0.0, 0.0]})
    poses = r.poses()
    O2, M2 = poses[2]  # t = 1 s: rotated by 90 deg about z
    np.testing.assert_allclose(M2, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(O2, [0.0, 0.0, r.motion.start_distance_mm], atol=1e-12)  # on the axis: fixed
    # an off-axis point under pure rotation with translation along x: dO/dt = T + w z x O, solved by hand
    q = r.with_overrides({"motion.velocity_mm_s": [30.0, 0.0, 0.0]})
    w, t = np.radians(90.0), 1.0
    # O(t) = exp(W t) O0 + integral_0^t exp(W v) T dv; for rotation about z: x = 30 sin(wt)/w, y = 30 (1 - cos(wt))/w
    np.testing.assert_allclose(q.poses()[2][0], [30 * np.sin(w * t) / w, 30 * (1 - np.cos(w * t)) / w,
                                                 q.motion.start_distance_mm], rtol=1e-13, atol=1e-12)


def test_translation_integrals_against_augmented_matrix_exponential():
    """G1, G2 of the closed form against scipy's expm of the augmented system [O, u, 1]."""
    import numpy as np
    from scipy.linalg import expm

    from vtcsuite.scenes.sequence import rotation_matrix, translation_integrals
    rng = np.random.default_rng(3)
    for Om, h in [(rng.normal(size=3), 0.3), (np.array([0, 0, 1e-5]), 0.1), (np.array([2.0, -1.0, 0.5]), 1.7)]:
        c, d = rng.normal(size=3), rng.normal(size=3)
        W = np.array([[0, -Om[2], Om[1]], [Om[2], 0, -Om[0]], [-Om[1], Om[0], 0]])
        A = np.zeros((5, 5))
        A[:3, :3], A[:3, 3], A[:3, 4], A[3, 4] = W, d, c, 1.0  # dO = W O + d u + c; du = 1
        z = expm(A * h) @ np.array([0, 0, 0, 0.0, 1.0])
        G1, G2 = translation_integrals(Om, h)
        np.testing.assert_allclose(G1 @ (c + d * h) - G2 @ d, z[:3], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(rotation_matrix(Om, h), expm(W * h), atol=1e-14)
