"""The all-in-focus image of any scene (the supersampled pinhole through each plate's homography) and
``render.spp = "auto"`` for scene specs.

References from independent routes: a per-sample Python loop for the texture look-up; the exact
box-filter integral of fronto-parallel plates (:func:`reference_pinhole`) for the quadrature; Mitsuba's
pinhole (a second renderer, many seeds) for slanted, occluded and colour scenes, with the tolerance
from the seeds' own Monte Carlo error; the synthetic noise model of ``tests/test_convergence.py`` for
the per-window stop rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import skimage.io

from vtcsuite.provenance import KIND_METHODS, SCENE_AIF_SUPERSAMPLE, method_id, method_record, stale_reason
from vtcsuite.render.plates_mitsuba import render_plates
from vtcsuite.render.plates_reference import bilinear_lookup, reference_aif, reference_pinhole, supersampled_pinhole
from vtcsuite.scenes.geometry import Plate, slant_rotation

FRONTO = tuple(tuple(r) for r in np.eye(3))


def _rot(about_x, about_y):
    return tuple(tuple(float(x) for x in r) for r in slant_rotation(about_x, about_y))


@pytest.fixture(scope="module")
def tex(tmp_path_factory):
    d = tmp_path_factory.mktemp("aif_textures")
    rng = np.random.default_rng(5)
    out = {}

    def save(name, arr):
        out[name] = str(d / f"{name}.png")
        skimage.io.imsave(out[name], arr, check_contrast=False)

    save("noise", rng.integers(20, 250, (40, 56)).astype(np.uint8))
    save("noise2", rng.integers(10, 200, (24, 32)).astype(np.uint8))
    save("colour", rng.integers(10, 250, (24, 20, 3)).astype(np.uint8))
    return out


# --------------------------------------------------------------------------------------------------
# The look-up and the quadrature
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_bilinear_lookup_equals_a_per_sample_loop(wrap):
    rng = np.random.default_rng(1)
    T = rng.random((5, 7))
    col, row = rng.uniform(-9, 16, 200), rng.uniform(-8, 13, 200)
    got = bilinear_lookup(T, col, row, wrap)
    for c, r, g in zip(col, row, got):
        x, y = c - 0.5, r - 0.5
        i, j = math.floor(x), math.floor(y)
        fx, fy = x - i, y - j

        def at(jj, ii):
            if wrap == "repeat":
                return T[jj % 5, ii % 7]
            return T[min(max(jj, 0), 4), min(max(ii, 0), 6)]
        want = ((1 - fy) * ((1 - fx) * at(j, i) + fx * at(j, i + 1))
                + fy * ((1 - fx) * at(j + 1, i) + fx * at(j + 1, i + 1)))
        assert g == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("case", ["slanted_35deg", "occluder_over_slanted", "colour_slanted", "clamped"])
def test_compiled_loop_equals_the_vectorised_route(tex, case):
    """The numba loop against the numpy route (geometry.intersect, the look-up tested above): the same
    sums, to float rounding; plates seen partly (and rays that meet none) included."""
    if case == "clamped":
        plates, rgb = [Plate("bg", tex["noise2"], (30.0, 10.0, 400.0), _rot(20, 30), (150.0, 120.0), 6.0, "none",
                             (3.0, -2.0))], False
    else:
        plates, rgb = _scenes(tex)[case]
    kw = {"width_px": 21, "height_px": 17, "f_px": 25.0, "camera_z_mm": 12.0, "rgb": rgb, "supersample": 5}
    a = supersampled_pinhole(plates, **kw)
    b = supersampled_pinhole(plates, engine="numpy", **kw)
    if case == "clamped":
        assert (a == 0).any() and (a > 0).any()  # the plate does not cover the view
    np.testing.assert_allclose(a, b, rtol=0, atol=2e-6)


def test_supersampled_converges_to_the_exact_integral_of_fronto_plates(tex):
    """Fronto plates (an occluder with fractional-pixel borders over a background, sub-pixel texels): the
    grid's error against the exact box integral falls as the grid refines (measured RMS 0.0166, 0.0025,
    0.00044 at 2, 8, 24: at least as fast as 1/n, the rate of a sampled edge)."""
    W, H, f = 40, 32, 50.0
    plates = [Plate("bg", tex["noise"], (3.0, -2.0, 900.0), FRONTO, (600.0, 500.0), 9.1, "repeat", (1.0, 2.0)),
              Plate("occ", tex["noise2"], (-7.3, 4.1, 300.0), FRONTO, (60.3, 41.7), 4.3, "mirror", (0.5, -1.2))]
    exact = reference_pinhole(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=25.0).astype(np.float64)
    err = {n: float(np.sqrt(np.mean((supersampled_pinhole(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=25.0,
                                                          supersample=n) - exact) ** 2))) for n in (2, 8, 24)}
    assert err[24] < err[8] < err[2], err
    assert err[8] < 0.25 * err[2] and err[24] < 0.34 * err[8], err


def test_reference_aif_picks_the_exact_integral_for_fronto_scenes(tex):
    fronto = [Plate("bg", tex["noise"], (0.0, 0.0, 500.0), FRONTO, (400.0, 400.0), 5.0)]
    img, how = reference_aif(fronto, width_px=16, height_px=12, f_px=20.0)
    assert how == {"aif_method": "exact", "aif_supersample": 0}
    assert np.array_equal(img, reference_pinhole(fronto, width_px=16, height_px=12, f_px=20.0))
    slanted = [Plate("bg", tex["noise"], (0.0, 0.0, 500.0), _rot(0, 35), (900.0, 400.0), 5.0)]
    img, how = reference_aif(slanted, width_px=16, height_px=12, f_px=20.0)
    assert how == {"aif_method": "supersampled", "aif_supersample": SCENE_AIF_SUPERSAMPLE}
    with pytest.raises(ValueError, match="supersample must be a positive integer, got 0"):
        supersampled_pinhole(slanted, width_px=4, height_px=4, f_px=5.0, supersample=0)
    bad = [Plate("bg", tex["noise"], (0.0, 0.0, 500.0), _rot(0, 35), (900.0, 400.0), 0.0)]
    with pytest.raises(ValueError, match="plate 'bg': texel_mm must be > 0, got 0.0"):
        supersampled_pinhole(bad, width_px=4, height_px=4, f_px=5.0)


# --------------------------------------------------------------------------------------------------
# Against Mitsuba's pinhole
# --------------------------------------------------------------------------------------------------
N_SEEDS = 16
SPP = 32


def _scenes(tex):
    bg35 = Plate("bg", tex["noise"], (4.0, -3.0, 700.0), _rot(0, 35), (900.0, 700.0), 4.7, "repeat", (1.0, 2.0))
    return {
        "slanted_35deg": ([bg35], False),
        "occluder_over_slanted": ([Plate("bg", tex["noise"], (0.0, 0.0, 800.0), _rot(10, -30), (1200.0, 900.0), 5.3,
                                         "mirror", (0.0, 0.0)),
                                   Plate("occ", tex["noise2"], (-9.3, 6.1, 300.0), FRONTO, (70.3, 51.7), 3.1,
                                         "repeat", (0.5, -1.2))], False),
        "colour_slanted": ([Plate("bg", tex["colour"], (0.0, 0.0, 600.0), _rot(-25, 20), (900.0, 900.0), 4.1,
                                  "mirror", (0.0, 0.0))], True),
    }


def _mc_ratio(imgs, ref):
    """RMS(mean - ref) / RMS((A - B) / 2), A and B the means of the two halves of the seeds: about 1 when
    ``ref`` is the image the renders converge to (the halves estimate the mean's noise), sqrt(1 + (e/noise)^2)
    with an error e of the reference."""
    S = np.stack(imgs).astype(np.float64)
    n = S.shape[0]
    A, B = S[: n // 2].mean(axis=0), S[n // 2:].mean(axis=0)
    mean = S.mean(axis=0)
    noise = float(np.sqrt(np.mean(((A - B) / 2) ** 2)))
    return float(np.sqrt(np.mean((mean - ref) ** 2))) / noise, float(np.mean(mean - ref)) / noise


@pytest.mark.parametrize("case", ["slanted_35deg", "occluder_over_slanted", "colour_slanted"])
def test_supersampled_pinhole_matches_mitsuba(mitsuba_variant, tex, case):
    """16 Mitsuba pinhole renders of 32 spp (512 in all) against the reference on a fine grid (32 x 32,
    whose own error is far below this noise): the residual is the seeds' Monte Carlo error (RMS ratio in
    [0.8, 1.25], the bounds of tests/test_plates.py's fronto check; measured 0.99-1.26 at 2048 spp), the
    mean difference within 4 noise levels of a frame mean, and the check tells a reference whose nearest
    plate moved 0.25 px. The default grid's error (against the fine grid) is below the noise of Mitsuba's
    pinhole at aif_spp = 64, measured here from two seeds' 32-spp renders."""
    plates, rgb = _scenes(tex)[case]
    W, H, f, cz = 48, 40, 60.0, 20.0
    imgs, _ = render_plates(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=cz, spp=SPP,
                            seeds=range(300, 300 + N_SEEDS), variant=mitsuba_variant, rgb=rgb, pinhole=True)
    fine = supersampled_pinhole(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=cz, rgb=rgb, supersample=32)
    assert fine.shape == imgs[0].shape and fine.dtype == np.float32
    ratio, mean_diff = _mc_ratio(imgs, fine.astype(np.float64))
    assert 0.8 <= ratio <= 1.25, (case, ratio)
    assert abs(mean_diff) < 4.0 / math.sqrt(fine.size), (case, mean_diff)
    p0 = plates[-1]
    shift = 0.25 * float(p0.centre_at(cz)[2]) / f  # mm that move the plate 0.25 px sideways
    moved = plates[:-1] + [Plate(p0.name, p0.texture, (p0.centre_mm[0] + shift,) + tuple(p0.centre_mm[1:]),
                                 p0.rotation, p0.half_size_mm, p0.texel_mm, p0.tiling, p0.offset_mm)]
    ratio_moved, _ = _mc_ratio(imgs, supersampled_pinhole(moved, width_px=W, height_px=H, f_px=f, camera_z_mm=cz,
                                                          rgb=rgb, supersample=32).astype(np.float64))
    assert ratio_moved > 1.25, (case, ratio_moved)
    default = supersampled_pinhole(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=cz, rgb=rgb)
    noise_64 = float(np.sqrt(np.mean(((imgs[0].astype(np.float64) - imgs[1]) / 2) ** 2)))  # the mean of 2 x 32 spp
    err = float(np.sqrt(np.mean((default.astype(np.float64) - fine) ** 2)))
    assert err < noise_64, (case, err, noise_64)


# --------------------------------------------------------------------------------------------------
# Scene frames: the header, the method, spp = "auto"
# --------------------------------------------------------------------------------------------------
def _scene_spec(tex, **render):
    from vtcsuite.scenes.scene import parse_scene_spec

    raw = {"name": "t", "kind": "scene",
           "camera": {"resolution_px": [48, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 6.0,
                      "focus_distance_mm": 200.0},
           "background": {"texture": tex["noise"], "distance_mm": 500.0, "slant_deg": [0.0, 35.0]},
           "motion": {"frames": 1}, "render": {"seed": 3, **render}, "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]},
           "output": {"channels": ["Y", "depth.Z", "aif.Y"]}}
    return parse_scene_spec(raw, source="t.toml").check_textures()


def test_slanted_scene_frame_has_the_reference_aif_and_the_scene_method(mitsuba_variant, tex):
    from vtcsuite.render.scene import render_scene_frame

    spec = _scene_spec(tex, spp=8)
    _, extra, attrs = render_scene_frame(spec, 0, 0, variant=mitsuba_variant)
    assert attrs["aif_source"] == "reference" and attrs["aif_method"] == "supersampled"
    assert attrs["aif_supersample"] == SCENE_AIF_SUPERSAMPLE and "aif_noise_rms" not in attrs
    assert attrs["renderer_method"] == method_id("mitsuba", kind="scene") == f"mitsuba/1+scene/{KIND_METHODS['scene']['version']}"
    want = supersampled_pinhole(spec.plates(), width_px=48, height_px=48, f_px=spec.focal_length_px)
    assert np.array_equal(extra["aif.Y"], want)


def test_old_scene_frames_read_stale_and_defocus_ones_do_not():
    # frames recorded before the scene part existed are scene/1 (the Mitsuba all-in-focus image)
    assert "scene/1" in stale_reason("mitsuba", "mitsuba/1", kind="scene")
    assert "Mitsuba pinhole" in stale_reason("mitsuba", "mitsuba/1", kind="scene")
    assert stale_reason("mitsuba", "mitsuba/1+scene/2", kind="scene") is None
    assert stale_reason("mitsuba", "mitsuba/1+scene/2") is None
    assert stale_reason("mitsuba", "mitsuba/1") is None  # a defocus dataset
    assert stale_reason("reference", "reference/2", kind="defocus") is None
    assert "upgrade" in stale_reason("mitsuba", "mitsuba/1+scene/3", kind="scene")
    assert "unknown method" in stale_reason("mitsuba", "mitsuba/1+scenery/2", kind="scene")
    assert "reference/1" in stale_reason("reference", "reference/1+scene/2", kind="scene")
    rec = method_record("mitsuba", kind="scene", sampler="multijitter")
    assert rec["method"] == "mitsuba/1+scene/2" and rec["kind_method"]["version"] == 2 and rec["sampler"] == "multijitter"


def test_scene_auto_spp_converges_and_a_smaller_target_takes_more_samples(mitsuba_variant, tex):
    from vtcsuite.render.scene import render_scene_frame

    out = {}
    for target in (0.2, 0.02):
        spec = _scene_spec(tex, spp="auto", target_iqm_bias=target, spp_max=2048, spp_round=16)
        Y, extra, attrs = render_scene_frame(spec, 0, 0, variant=mitsuba_variant)
        assert attrs["spp_requested"] == "auto" and attrs["converged"] == 1, attrs
        assert abs(attrs["iqm_bias_estimate"]) < target and attrs["target_iqm_bias"] == target
        assert attrs["iqm_bias_window"] in {w.name for w in spec.windows()}
        assert np.array_equal(Y, 0.5 * (extra["Y_a"] + extra["Y_b"]))
        assert attrs["spp"] == attrs["rounds"] * 2 * attrs["spp_round"]
        out[target] = attrs["spp"]
    assert out[0.02] > out[0.2], out


def test_the_worst_window_decides(tmp_path):
    """Synthetic renders (a fixed image plus Gaussian noise, independent per seed): the right window's
    texture has a twentieth of the left one's contrast, so the noise biases its IQM far more; the loop
    runs until that window, not the left one, is below target, and reports it."""
    from types import SimpleNamespace

    from vtcsuite.analysis.iqm import iqm
    from vtcsuite.render.convergence import converge_rounds

    rng0 = np.random.default_rng(0)
    base = np.zeros((32, 64))
    base[:, :32] = rng0.random((32, 32))  # left window: full contrast
    base[:, 32:] = 0.05 * rng0.random((32, 32))  # right window: low contrast
    sigma = 0.05
    boxes = [(2, 30, 2, 30), (2, 30, 34, 62)]

    def render_fn(seed):
        return (base + 0.5 + sigma * np.random.default_rng(seed).standard_normal(base.shape)).astype(np.float32)

    ren = SimpleNamespace(target_iqm_bias_resolved=0.05, spp_max_resolved=1 << 14, spp_stop_factor=None)
    fn = lambda img: np.array([iqm(img, Lc=2, Lr=2, window=b) for b in boxes])
    *_, info = converge_rounds(render_fn, ren, spp_round_used=1, iqm_fn=fn, seeds=lambda k: (2 * k + 1, 2 * k + 2))
    assert info["worst_window"] == 1 and info["converged"]
    assert all(abs(e) < 0.05 for e in info["history"][-1]["estimates"])
    # the left window alone would have stopped at the first check
    *_, info1 = converge_rounds(render_fn, ren, spp_round_used=1, iqm_fn=lambda img: fn(img)[0],
                                    seeds=lambda k: (2 * k + 1, 2 * k + 2))
    assert info1["spp"] < info["spp"] and "worst_window" not in info1


def test_auto_scene_dataset_renders_and_verifies(mitsuba_variant, tex, tmp_path):
    from vtcsuite.datasets import read_manifest, verify_dataset
    from vtcsuite.render.scene import render_scene_dataset

    spec = _scene_spec(tex, spp="auto", target_iqm_bias=0.1, spp_max=512)
    spec = spec.with_overrides({"motion.frames": 2, "motion.step_mm": 10.0, "motion.speed_mm_s": 10.0})
    render_scene_dataset(spec, tmp_path / "ds", progress=False, in_process=True)
    r = verify_dataset(tmp_path / "ds")
    assert not r.problems and not r.stale, (r.problems, r.stale)
    m = read_manifest(tmp_path / "ds")
    assert m["renderer_method"]["method"] == "mitsuba/1+scene/2+auto/2"  # the kind's part, then the auto rule's
    assert m["renderer_method"]["kind_method"]["version"] == 2 and m["renderer_method"]["auto_method"]["version"] == 2
    for e in m["frames"]:
        a = e["attributes"]
        assert a["spp_requested"] == "auto" and a["renderer_method"] == "mitsuba/1+scene/2+auto/2"
        assert a["converged"] == 0 or abs(a["iqm_bias_estimate"]) < 0.1
