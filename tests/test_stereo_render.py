"""Stereo specs, closed-form truth, the pyramid and the Mitsuba stereo renderer (scenes/stereo_spec.py,
render/stereo_pair.py, vtcsuite.imaging.pyramid_reduce).

Independent routes: Mitsuba's own ray casting (``mi.Scene.ray_intersect``) for the closed-form depth,
disparity and surface ids; a direct convolution loop for REDUCE; the rendered right image against the
left shifted by the true disparity (rectification and sign); the pyramid of the full-resolution
disparity against the closed form at the reduced pixel centres (planes have affine disparity).
"""

from __future__ import annotations

import numpy as np
import pytest

from vtcsuite.datasets import verify_dataset
from vtcsuite.errors import SpecError
from vtcsuite.imaging import PYRAMID_KERNEL, pyramid_reduce
from vtcsuite.scenes.geometry import TO_MITSUBA
from vtcsuite.scenes.stereo_spec import camera_rays, load_stereo_spec, parse_stereo, stereo_truth

mitsuba = pytest.mark.mitsuba  # with the mitsuba_variant fixture (conftest.py), which skips where none renders


@pytest.fixture(scope="module")
def gravel():
    return load_stereo_spec("stereo_gravel")


@pytest.fixture(scope="module")
def tiny(gravel):
    """The built-in rig at 96 x 128 px (levels 1, 2), the four obstacles that stay in its view, few spp."""
    return gravel.with_overrides({"rig.rows_px": 96, "rig.cols_px": 128, "rig.levels": [1, 2],
                                  "obstacles": gravel.data["obstacles"][:4], "render.spp": 16,
                                  "render.realisations": 3, "noise.sigma_dn": 0.01})


# -- spec errors --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("override, key", [
    ({"rig.baseline_mm": 0}, "rig.baseline_mm"),
    ({"rig.baseline_mm": -350.0}, "rig.baseline_mm"),
    ({"rig.camera_height_mm": 0}, "rig.camera_height_mm"),
    ({"rig.camera_height_mm": -1500.0}, "rig.camera_height_mm"),
    ({"rig.rows_px": 500}, "rig.rows_px = 500"),
    ({"rig.levels": [2, 8]}, "rig.levels = [2, 8]"),
    ({"render.spp": 0}, "render.spp"),
    ({"render.realisations": 0}, "render.realisations"),
    ({"render.realisations": 2}, "render.realisations must be >= 3"),
    ({"ground.texture": "no_such_texture"}, "ground.texture = 'no_such_texture'"),
    ({"rig.pitch_deg": 5.0}, "rig.pitch_deg = 5.0"),
])
def test_bad_rig_and_settings_name_the_key(gravel, override, key):
    with pytest.raises(SpecError) as exc:
        gravel.with_overrides(override)
    assert key in str(exc.value)
    assert repr(next(iter(override.values()))) in str(exc.value)


@pytest.mark.parametrize("change, key", [
    ({"height_mm": -300.0}, "obstacles[0].height_mm = -300.0"),
    ({"elevation_mm": -10.0}, "obstacles[0].elevation_mm = -10.0"),
    ({"distance_mm": -8400.0}, "behind the left camera"),
    ({"lateral_mm": -9000.0}, "outside the field of view"),
    ({"colour": 3}, "unknown key obstacles[0].colour"),
    ({"texture": "nope"}, "obstacles[0].texture = 'nope'"),
])
def test_bad_obstacles_name_the_key(gravel, change, key):
    obstacles = [dict(gravel.data["obstacles"][0], **change)]
    with pytest.raises(SpecError) as exc:
        gravel.with_overrides({"obstacles": obstacles})
    assert key in str(exc.value)


def test_overlapping_obstacles_and_wrong_kind_are_refused(gravel):
    o = gravel.data["obstacles"][0]
    with pytest.raises(SpecError, match=r"obstacles\[0\] and obstacles\[1\] overlap"):
        gravel.with_overrides({"obstacles": [o, o]})
    with pytest.raises(SpecError, match="kind = 'scene'"):
        parse_stereo({**gravel.data, "kind": "scene"})


def test_realisations_below_three_say_why(gravel):
    """The modal sample std needs 3 realisations: the message names the key, the value and the reason."""
    with pytest.raises(SpecError) as exc:
        gravel.with_overrides({"render.realisations": 2})
    msg = str(exc.value)
    assert "render.realisations" in msg and "got 2" in msg and ">= 3" in msg and "mode" in msg


@pytest.mark.filterwarnings("ignore:The legacy `DICOM` plugin:DeprecationWarning")  # imageio tries every reader
@pytest.mark.parametrize("key", ["ground.texture", "obstacles[1].texture"])
def test_undecodable_texture_file_names_its_key(gravel, tmp_path, key):
    """A texture file that is no image (a text file) is refused naming the key that gives it."""
    bad = tmp_path / "notes.png"
    bad.write_text("not an image\n")
    if key == "ground.texture":
        over = {"ground.texture": str(bad)}
    else:
        obstacles = gravel.data["obstacles"]
        obstacles[1]["texture"] = str(bad)
        over = {"obstacles": obstacles}
    with pytest.raises(SpecError) as exc:
        gravel.with_overrides(over)
    assert f"{key} = {str(bad)!r}" in str(exc.value) and "cannot be decoded" in str(exc.value)


@pytest.mark.parametrize("kind, hint", [(None, "vtcsuite render"), ("scene", "vtcsuite render"),
                                        ("world", "vtcsuite navigate")])
def test_spec_of_another_kind_is_named_first(gravel, kind, hint):
    """kind is checked before any table: a missing or other kind, not an unknown key, whatever the tables."""
    data = {k: v for k, v in gravel.data.items() if k != "kind"}
    data["render"]["renderer"] = "mitsuba"  # a defocus spec's key: must not be what the message is about
    if kind is not None:
        data["kind"] = kind
    with pytest.raises(SpecError) as exc:
        parse_stereo(data, source="x.toml")
    msg = str(exc.value)
    shown = "missing" if kind is None else repr(kind)
    assert msg.startswith(f"x.toml: kind = {shown} is not a stereo spec") and hint in msg
    assert "unknown key" not in msg


def test_wrong_kind_through_the_cli(capsys, tmp_path):
    """`vtcsuite stereo paper` and `vtcsuite navigate <a stereo spec>`: exit 2 naming the kind and the command."""
    from vtcsuite.cli import main

    assert main(["stereo", "paper", "--out", str(tmp_path / "a"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kind = missing is not a stereo spec" in err[0] and "vtcsuite render" in err[0]
    assert "unknown key" not in err[0]
    assert main(["navigate", "scenes/stereo_gravel.toml", "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scenes/stereo_gravel.toml: kind = 'stereo' is not a world spec" in err[0]
    assert "vtcsuite stereo" in err[0] and "unknown key" not in err[0]
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_detector_table_is_validated_and_kept_out_of_the_digest(gravel):
    """[detector]: its keys named in errors; one look-ahead form; not part of the dataset's digest."""
    assert gravel.detector is not None and gravel.detector.window_px == 1
    other = gravel.with_overrides({"detector.threshold_mm": 300.0})
    assert other.detector.threshold_mm == 300.0 and other.digest == gravel.digest
    assert "detector.threshold_mm=300.0" in other.source
    for over, words in [({"detector.threshold_mm": 0.0}, "detector.threshold_mm must be > 0"),
                        ({"detector.region_fraction": 1.5}, "detector.region_fraction"),
                        ({"detector.lookahead_mm": 8400.0}, "give one form"),
                        ({"detector.reaction_time_s": None}, "missing: reaction_time_s"),
                        ({"detector.window_px": 61}, "detector.window_px = 61"),
                        ({"detector.size": 3}, "unknown key detector.size")]:
        with pytest.raises(SpecError) as exc:
            gravel.with_overrides(over)
        assert words in str(exc.value)
    bare = gravel.with_overrides({"detector": None})
    assert bare.detector is None and bare.digest == gravel.digest


def test_builtin_spec_geometry(gravel):
    """The seed's rig and a view that holds 8.4 m and 20 m of road, no sky."""
    assert (gravel.rows_px, gravel.cols_px, gravel.levels) == (480, 512, [2, 3])
    assert gravel.level_shape(2) == (120, 128) and gravel.level_shape(3) == (60, 64)
    assert gravel.focal_length_px(3) == pytest.approx(256 / np.tan(np.radians(20)) / 8, rel=1e-12)
    g = gravel.describe()
    assert g["ground_distance_bottom_row_mm"] < 8400 and g["ground_distance_top_row_mm"] > 20000
    t = stereo_truth(gravel, 0)
    assert np.all(np.isfinite(t["depth_mm"]))  # every pixel sees a surface
    for i in range(len(gravel.obstacles)):
        assert np.any(t["obstacle_id"] == i), f"obstacles[{i}] is not visible"
    assert gravel.level_for_resolution(60, 64) == 3
    with pytest.raises(ValueError, match="100 x 128 px is not a pyramid level"):
        gravel.level_for_resolution(100, 128)


# -- closed-form truth -----------------------------------------------------------------------------------------
@mitsuba
@pytest.mark.parametrize("camera", ["left", "right"])
def test_truth_matches_mitsuba_ray_casting(tiny, camera, mitsuba_variant):
    """Depth, disparity and surface ids at 400 random rays (and the reduced pixel centres of level 2)
    against Mitsuba's intersection of the scene the renderer builds (relative error < 1e-5)."""
    import mitsuba as mi

    from vtcsuite.render.stereo_pair import build_stereo_scene
    from vtcsuite.scenes.stereo_spec import intersect_stereo_scene

    scene = mi.load_dict(build_stereo_scene(tiny, 0, variant=mitsuba_variant))
    rng = np.random.default_rng(5)
    u = rng.uniform(0, tiny.cols_px, 400)
    v = rng.uniform(0, tiny.rows_px, 400)
    # rays through the obstacles too: the centres of the level-2 pixels
    t2 = stereo_truth(tiny, 2, camera=camera)
    uu, vv = np.meshgrid(4 * np.arange(t2["depth_mm"].shape[1]) + 0.5, 4 * np.arange(t2["depth_mm"].shape[0]) + 0.5)
    u, v = np.concatenate([u, uu.ravel()]), np.concatenate([v, vv.ravel()])
    W, H, f = tiny.cols_px, tiny.rows_px, tiny.focal_length_px(0)
    d_cam = np.stack([(u - W / 2) / f, (v - H / 2) / f, np.ones_like(u)], axis=-1)
    norm = np.linalg.norm(d_cam, axis=1)
    d_mi = (d_cam @ TO_MITSUBA.T) / norm[:, None]
    ox = -tiny.baseline_mm * 1e-3 if camera == "right" else 0.0
    ray = mi.Ray3f(mi.Point3f(np.full(len(u), ox), np.zeros(len(u)), np.zeros(len(u))),
                   mi.Vector3f(d_mi[:, 0], d_mi[:, 1], d_mi[:, 2]))
    si = scene.ray_intersect(ray)
    Z_mi = np.array(si.t, dtype=np.float64) * 1e3 / norm  # metres along the unit ray -> depth (mm)
    valid = np.array(si.is_valid())
    assert valid.all()
    # the closed form along the same rays
    origin, dirs = camera_rays(tiny, camera=camera, cols=u, rows=v)
    Z, ids = intersect_stereo_scene(tiny, origin, dirs)
    np.testing.assert_allclose(Z, Z_mi, rtol=1e-5)
    disp = tiny.focal_length_px(0) * tiny.baseline_mm / Z
    np.testing.assert_allclose(disp, tiny.focal_length_px(0) * tiny.baseline_mm / Z_mi, rtol=1e-5)
    # the hit points: Mitsuba's (metres, its world) back in the ground frame, against the closed form's
    q = np.array(si.p, dtype=np.float64).reshape(3, -1).T @ TO_MITSUBA.T * 1e3  # the left camera's frame, mm
    q[:, 0] -= -ox * 1e3  # the hit in this camera's own frame (the right camera is B along x)
    p_mi = origin + q @ tiny.rotation.T
    p_cf = origin + Z[:, None] * dirs
    np.testing.assert_allclose(p_mi, p_cf, rtol=0, atol=1e-5 * np.max(Z))
    height_mi = tiny.camera_height_mm - p_mi[:, 1]
    box = ids >= 0
    assert box.sum() > 10 and (~box).sum() > 100
    assert np.all(np.abs(height_mi[~box]) < 1e-5 * Z[~box])  # ground hits lie on the plane
    # the level-2 truth is the closed form at its pixel centres
    n2 = uu.size
    np.testing.assert_allclose(t2["depth_mm"].ravel(), Z[-n2:], rtol=1e-12)
    np.testing.assert_allclose(t2["disparity_px"].ravel(), disp[-n2:] / 4, rtol=1e-12)
    np.testing.assert_array_equal(t2["obstacle_id"].ravel(), ids[-n2:])


def test_reduced_truth_is_the_pyramid_of_the_full_truth_on_planes(tiny):
    """Disparity is affine on planes, REDUCE is symmetric with unit sum: away from mixed support and
    the reflected borders, REDUCE^k of the full-resolution disparity / 2^k is the closed form at the
    reduced pixel centres."""
    d0 = stereo_truth(tiny, 0)["disparity_px"]
    for k in (1, 2):
        tk = stereo_truth(tiny, k)
        red = pyramid_reduce(d0, k) / 2 ** k
        inner = ~tk["support_mixed"]
        inner[:2, :] = inner[-2:, :] = False
        inner[:, :2] = inner[:, -2:] = False
        assert inner.mean() > 0.5
        np.testing.assert_allclose(red[inner], tk["disparity_px"][inner], rtol=1e-9)
        assert tk["support_mixed"].any()  # the boxes' outlines
        # height: 0 on the ground, the box top's height on its top face
        assert np.all(tk["height_mm"][tk["obstacle_id"] == -1] == 0)
        for i, o in enumerate(tiny.obstacles):
            h = tk["height_mm"][tk["obstacle_id"] == i]
            assert h.size and h.max() <= o.height_mm + 1e-9 and h.min() >= -1e-9


# -- pyramid -----------------------------------------------------------------------------------------------------
def _reduce_loop(g):
    w = np.asarray(PYRAMID_KERNEL)
    R, C = g.shape
    out = np.zeros(((R + 1) // 2, (C + 1) // 2))

    def refl(i, n):
        return -i if i < 0 else (2 * (n - 1) - i if i > n - 1 else i)

    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = sum(w[m + 2] * w[n + 2] * g[refl(2 * i + m, R), refl(2 * j + n, C)]
                            for m in range(-2, 3) for n in range(-2, 3))
    return out


def test_pyramid_reduce_against_a_convolution_loop():
    rng = np.random.default_rng(1)
    g = rng.random((24, 30))
    np.testing.assert_allclose(pyramid_reduce(g, 1), _reduce_loop(g), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(pyramid_reduce(g, 2), _reduce_loop(_reduce_loop(g)), rtol=1e-13, atol=1e-15)
    odd = rng.random((9, 7))
    np.testing.assert_allclose(pyramid_reduce(odd, 1), _reduce_loop(odd), rtol=1e-13, atol=1e-15)
    assert pyramid_reduce(np.zeros((480, 512), np.float32), 3).shape == (60, 64)
    assert pyramid_reduce(np.zeros((480, 512), np.float32), 2).dtype == np.float32
    stack = rng.random((2, 16, 16))
    np.testing.assert_allclose(pyramid_reduce(stack, 1)[1], _reduce_loop(stack[1]), rtol=1e-13)
    assert np.allclose(pyramid_reduce(np.full((16, 16), 0.3), 2), 0.3)  # unit gain
    np.testing.assert_array_equal(pyramid_reduce(g, 0), g)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="levels"):
            pyramid_reduce(g, bad)
    with pytest.raises(ValueError, match="cannot be reduced"):
        pyramid_reduce(np.zeros((8, 8)), 3)


# -- rendering ------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_pair(tiny, mitsuba_variant):
    from vtcsuite.render.stereo_pair import render_stereo_pair

    return render_stereo_pair(tiny.with_overrides({"render.spp": 64}), 0)


@mitsuba
def test_right_image_is_left_shifted_by_the_true_disparity(tiny, tiny_pair):
    """On the ground the disparity is constant along a row (the plane's 1/Z depends on v only): the
    right row sampled at u - d(v) matches the left row, the best shift is within 0.05 px of the truth,
    and the opposite sign does not match (the rig is rectified, the sign is right)."""
    left, right = tiny_pair
    t = stereo_truth(tiny, 0)
    ground_rows = [r for r in range(tiny.rows_px) if np.all(t["obstacle_id"][max(0, r - 2):r + 3] == -1)]
    assert len(ground_rows) > 20
    u = np.arange(tiny.cols_px) + 0.5
    deltas = np.linspace(-0.5, 0.5, 101)
    score = np.zeros_like(deltas)
    wrong = []
    for r in ground_rows:
        d = float(t["disparity_px"][r, 0])
        assert np.allclose(t["disparity_px"][r], d, rtol=1e-12)
        ok = (u - d > 4) & (u - d < tiny.cols_px - 4) & (u > 4) & (u < tiny.cols_px - 4)
        for k, dd in enumerate(deltas):
            shifted = np.interp(u[ok] - d + dd - 0.5, np.arange(tiny.cols_px), right[r])
            score[k] += np.corrcoef(shifted, left[r, ok])[0, 1] / len(ground_rows)
        ok2 = (u + d < tiny.cols_px - 4)
        wrong.append(np.corrcoef(np.interp(u[ok2] + d - 0.5, np.arange(tiny.cols_px), right[r]), left[r, ok2])[0, 1])
    best = deltas[np.argmax(score)]
    assert abs(best) <= 0.05, (best, score.max())
    assert score.max() > 3 * abs(np.mean(wrong))


@mitsuba
def test_realisations_are_deterministic_and_differ(tiny, tiny_pair):
    from vtcsuite.render.stereo_pair import add_sensor_noise, render_stereo_pair, stereo_realisation

    spec64 = tiny.with_overrides({"render.spp": 64})
    left, right = render_stereo_pair(spec64, 0)
    np.testing.assert_allclose(left, tiny_pair[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(right, tiny_pair[1], rtol=0, atol=1e-6)
    assert spec64.ground_offset_mm(0) != spec64.ground_offset_mm(1)
    assert spec64.render_seed(0, "left") != spec64.render_seed(0, "right") != spec64.render_seed(1, "left")
    a = stereo_realisation(spec64, 0, 1, pair=tiny_pair)
    b = stereo_realisation(spec64, 0, 1, pair=tiny_pair)
    np.testing.assert_array_equal(a[0], b[0])
    c = stereo_realisation(spec64, 1, 1, pair=tiny_pair)
    assert not np.array_equal(a[0], c[0])
    assert a[0].shape == (48, 64)
    # the noise is at the sensor: its full-resolution std is sigma_dn (a chi-square bound, 2 x 12288 px)
    nl, nr = add_sensor_noise(spec64, 0, *tiny_pair)
    n = np.concatenate([(nl - tiny_pair[0]).ravel(), (nr - tiny_pair[1]).ravel()]).astype(np.float64)
    sigma = spec64.noise.sigma_dn
    assert abs(n.std() / sigma - 1) < 5 / np.sqrt(2 * n.size)
    # and the reduced noise is the pyramid of it
    np.testing.assert_allclose(a[0] - pyramid_reduce(tiny_pair[0], 1), pyramid_reduce(nl - tiny_pair[0], 1), atol=1e-6)


@mitsuba
def test_dataset_writes_verifies_resumes_and_opens(tiny, tmp_path, mitsuba_variant):
    from vtcsuite.render.stereo_pair import open_stereo_dataset, render_stereo_dataset, stereo_realisation

    spec = tiny.with_overrides({"rig.rows_px": 48, "rig.cols_px": 64, "rig.levels": [1],
                                "obstacles": tiny.data["obstacles"][:2], "render.spp": 4})
    out = tmp_path / "stereo"
    path = render_stereo_dataset(spec, out, progress=False, in_process=True)
    assert path.endswith("manifest.json")
    r = verify_dataset(out)
    assert r.ok and r.clean, r.lines()
    again = render_stereo_dataset(spec, out, progress=False, in_process=True)
    assert again == path
    spec2, frames = open_stereo_dataset(out)
    assert spec2.digest == spec.digest and [f.realisation for f in frames] == [0, 1, 2]
    d = frames[1].load()
    t = stereo_truth(spec, 0)
    np.testing.assert_array_equal(d["depth_mm"], t["depth_mm"].astype(np.float32))
    np.testing.assert_array_equal(d["obstacle_id"], t["obstacle_id"])
    assert d["left"].shape == (48, 64) and not np.array_equal(d["left"], frames[0].load()["left"])
    left, right = stereo_realisation(spec2, 1, 1, pair=frames[1].pair())
    assert left.shape == (24, 32)
    # a damaged frame is caught
    f0 = out / "frames" / "r0000.exr"
    f0.write_bytes(f0.read_bytes()[:-10] + b"0123456789")
    assert not verify_dataset(out).ok
