"""Multi-plate scenes: the Mitsuba plate renderer (thin lens and pinhole), the
exact pinhole reference, and the validation of the companion channels (depth and CoC maps of
:mod:`vtcsuite.scenes.geometry`).

Independent routes: Mitsuba's own ray casting of the scene the renderer builds (depth, plate
identity), thin-lens knife edges fitted by the pixel-integrated disc ESF (CoC), Monte Carlo pinhole
renders against the exact reference with the Monte Carlo error estimated from independent seeds
(all-in-focus), the closed-form area of rectangle overlaps (occlusion in the reference), and
:func:`vtcsuite.render.reference.render_reference` on the equivalent paper-kind spec.

Measured here (llvm_ad_rgb, Mitsuba 3.9.1): depth max relative error 1.9e-7 (slanted plate and
occlusion: float32 ray casting), plate identity equal at every point; knife-edge blur radius
within 0.14 % of ``|coc_px|`` at four depths (coc -4.92, 3.18, 4.78, 6.37 px: +0.09, -0.14, +0.04,
-0.04 %); all-in-focus RMS ratio 1.004 (luminance) and 0.994 (RGB), largest ``|t|`` 4.1 against
the corrected critical values 5.7 and 6.0 (a reference with the occluder 0.1 px off: ratio 2.7,
``|t|`` 37).
"""

import math

import numpy as np
import pytest
import skimage.io
from scipy import stats

from vtcsuite.experiments.renderer_validation import fit_disc_radius
from vtcsuite.render.plates_mitsuba import build_plates_scene, plate_shape_ids, render_plates
from vtcsuite.render.plates_reference import (
    clipped_tent_weights,
    plate_image_box,
    reference_defocus_single,
    reference_pinhole,
)
from vtcsuite.render.reference import render_reference, tent_weights
from vtcsuite.scenes.geometry import (
    TO_MITSUBA,
    Plate,
    coc_map,
    fronto_rotation,
    intersect,
    pixel_rays,
    plate_corners,
    slant_rotation,
)
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import load_texture_image

FRONTO = fronto_rotation()


@pytest.fixture(scope="module")
def tex(tmp_path_factory):
    """PNG textures written for these tests: name -> path."""
    d = tmp_path_factory.mktemp("plate_textures")
    rng = np.random.default_rng(11)
    out = {}

    def save(name, arr):
        out[name] = str(d / f"{name}.png")
        skimage.io.imsave(out[name], arr, check_contrast=False)

    step = np.full((8, 8), 40, np.uint8)
    step[:, 4:] = 220  # a vertical step at the image's centre column line
    save("step", step)
    save("grey", np.full((8, 8), 128, np.uint8))
    save("dark", np.full((8, 8), 51, np.uint8))
    save("mid", np.full((8, 8), 153, np.uint8))
    save("bright", np.full((8, 8), 230, np.uint8))
    asym = np.full((32, 48), 60, np.uint8)
    asym[2:10, 3:14] = 200  # bright block near the top-left corner
    asym[20:30, 30:34] = 150
    save("asym", (asym + rng.integers(0, 40, asym.shape)).astype(np.uint8))
    save("noise", rng.integers(20, 250, (40, 56)).astype(np.uint8))
    save("colour", rng.integers(10, 250, (24, 20, 3)).astype(np.uint8))
    return out


def _box_overlap(a, b):
    """Area of the intersection of two boxes (u0, u1, v0, v1)."""
    return max(0.0, min(a[1], b[1]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[2], b[2]))


def _both(a, b):
    return (max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), min(a[3], b[3]))


# --------------------------------------------------------------------------------------------------
# The exact reference on its own
# --------------------------------------------------------------------------------------------------
class TestReference:
    def test_clipped_tent_weights(self):
        """Unclipped: :func:`tent_weights`; clipped pieces of a pixel add up to the whole; a linear
        ramp (exact under bilinear interpolation) integrates to its closed form over the piece."""
        n = 64
        edges = np.linspace(10.3, 40.9, 12)
        full = tent_weights(edges, n)
        np.testing.assert_allclose(clipped_tent_weights(edges, n).toarray(), full.toarray(), rtol=0, atol=1e-15)
        cut = 23.7
        parts = clipped_tent_weights(edges, n, hi_texel=cut) + clipped_tent_weights(edges, n, lo_texel=cut)
        np.testing.assert_allclose(parts.toarray(), full.toarray(), rtol=0, atol=1e-14)
        ramp = np.arange(n) + 0.5
        lo, hi = 15.2, 31.1
        w = clipped_tent_weights(edges, n, lo_texel=lo, hi_texel=hi)
        x0, x1 = np.maximum(edges[:-1], lo), np.minimum(edges[1:], hi)
        expect = np.where(x1 > x0, 0.5 * (x1**2 - x0**2), 0.0) / np.diff(edges)
        np.testing.assert_allclose(w @ ramp, expect, rtol=1e-12, atol=1e-12)

    def test_occlusion_areas_closed_form(self, tex):
        """Three constant plates overlapping (the nearest partly over the middle one, both over the
        background), borders at fractional pixels: every pixel is the overlap-area mix of the three
        radiances, computed by inclusion-exclusion of rectangle areas."""
        W, H, f = 20, 14, 30.0
        bg = Plate("bg", tex["dark"], (0.0, 0.0, 500.0), FRONTO, (400.0, 300.0), 1.0, "none")
        mid = Plate("mid", tex["mid"], (-13.1, 4.4, 200.0), FRONTO, (37.3, 29.9), 0.5, "repeat")
        near = Plate("near", tex["bright"], (9.7, -3.3, 120.0), FRONTO, (20.1, 14.2), 0.5, "mirror")
        plates = [bg, near, mid]  # not in depth order: the reference sorts out the occlusion itself
        img = reference_pinhole(plates, width_px=W, height_px=H, f_px=f, radiance=2.0)
        val = {p.name: 2.0 * float(load_texture_image(p.texture)[0, 0]) for p in plates}
        bn = plate_image_box(near, width_px=W, height_px=H, f_px=f)
        bm = plate_image_box(mid, width_px=W, height_px=H, f_px=f)
        expect = np.empty((H, W))
        for r in range(H):
            for c in range(W):
                px = (c, c + 1.0, r, r + 1.0)
                a_near = _box_overlap(px, bn)
                a_mid = _box_overlap(px, bm) - _box_overlap(px, _both(bn, bm))
                expect[r, c] = val["near"] * a_near + val["mid"] * a_mid + val["bg"] * (1 - a_near - a_mid)
        assert 0 < np.mean((expect != val["bg"]) & (expect != val["mid"]) & (expect != val["near"]))  # partial pixels exist
        np.testing.assert_allclose(img, expect, rtol=2e-7, atol=0)

    def test_not_fronto_is_refused_naming_the_plate(self, tex):
        p = Plate("tilted_one", tex["grey"], (0.0, 0.0, 300.0), slant_rotation(0.0, 10.0), (100.0, 100.0), 1.0)
        with pytest.raises(ValueError, match="tilted_one.*not fronto-parallel"):
            reference_pinhole([p], width_px=8, height_px=8, f_px=10.0)

    def test_defocus_single_equals_render_reference(self):
        """One fronto plate covering the view: the paper renderer's method, to float32 rounding, at
        distances behind and far behind the focus, with an offset."""
        spec = load_spec("paper").with_overrides({"camera.resolution_px": [40, 32], "iqm.window_fraction": 0.5,
                                                  "target.size_mm": 700.0, "target.offset_mm": [3.0, -2.0]},
                                                 textures=["checker"])
        image = load_texture_image("checker")
        for R in (230.0, 900.0):
            ref = render_reference(spec, image, R)
            plate = Plate("paper", "checker", (0.0, 0.0, R), FRONTO, (0.5 * spec.size_mm,) * 2,
                          spec.texel["texel_mm"], spec.texture_tiling("checker"), spec.offset_mm)
            mine = reference_defocus_single(plate, width_px=spec.width_px, height_px=spec.height_px,
                                            f_px=spec.focal_length_px, aperture_radius_mm=spec.aperture_radius_mm,
                                            focus_distance_mm=spec.camera.focus_distance_mm)
            assert ref.std() > 0.05  # the checker is resolved, not averaged away
            np.testing.assert_array_max_ulp(mine, ref, maxulp=1)
        small = Plate("small", "checker", (0.0, 0.0, 230.0), FRONTO, (10.0, 10.0), 0.2)
        with pytest.raises(ValueError, match="small.*does not cover the view"):
            reference_defocus_single(small, width_px=40, height_px=32, f_px=50.0, aperture_radius_mm=8.0,
                                     focus_distance_mm=200.0)


# --------------------------------------------------------------------------------------------------
# Depth and plate identity: geometry.depth_map against Mitsuba's ray casting of the built scene
# --------------------------------------------------------------------------------------------------
def _mitsuba_depth(mi, scene, dirs_cv, n_plates):
    """(Z_mm, plate index) of the first surface Mitsuba finds along pinhole rays ``dirs_cv`` (camera frame)."""
    import drjit as dr

    d = np.asarray(dirs_cv, dtype=np.float64).reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1)
    dm = (d @ TO_MITSUBA.T) / norm[:, None]
    n = d.shape[0]
    ray = mi.Ray3f(mi.Point3f(np.zeros(n), np.zeros(n), np.zeros(n)),
                   mi.Vector3f(dm[:, 0].astype(np.float32), dm[:, 1].astype(np.float32), dm[:, 2].astype(np.float32)))
    si = scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), dtype=bool)
    t_mm = np.array(si.t, dtype=np.float64) * 1e3
    hit_ptr = np.array(dr.reinterpret_array(mi.UInt32, si.shape), dtype=np.int64)
    ptrs = np.array(dr.reinterpret_array(mi.UInt32, scene.shapes_dr()), dtype=np.int64)
    ids = plate_shape_ids(n_plates)
    index_of = {int(ptr): ids.index(shape.id()) for ptr, shape in zip(ptrs, scene.shapes())}
    idx = np.array([index_of[int(p)] if v else -1 for p, v in zip(hit_ptr, valid)])
    Z = np.where(valid, t_mm / norm, np.inf)  # direction z = 1: depth = t / |d|
    return Z, idx


@pytest.mark.parametrize("case", ["slanted", "occlusion"])
def test_depth_map_matches_mitsuba_ray_casting(mitsuba_variant, tex, case):
    """At 300 random pixel centres (and, for the occlusion, 160 pixel centres and 160 continuous
    points within 0.5 px of the occluder's projected border): the same plate hit (or none: the
    slanted plate leaves part of the view empty) and the same depth within a relative 1e-4
    (measured: 1.9e-7 in both, float32 ray casting)."""
    W, H, f = 64, 48, 55.0
    camera_z = 40.0
    rng = np.random.default_rng(7)
    if case == "slanted":
        plates = [Plate("slanted", tex["noise"], (12.0, -6.0, 440.0), slant_rotation(25.0, -35.0), (330.0, 260.0), 1.0)]
        cols, rows = rng.integers(0, W, 300) + 0.5, rng.integers(0, H, 300) + 0.5
    else:
        plates = [Plate("bg", tex["noise"], (0.0, 0.0, 900.0), FRONTO, (900.0, 700.0), 2.0),
                  Plate("occluder", tex["asym"], (-17.3, 9.1, 260.0), slant_rotation(10.0, 20.0), (61.7, 47.3), 1.0)]
        cols, rows = rng.integers(0, W, 300) + 0.5, rng.integers(0, H, 300) + 0.5
        # the occluder's projected border: points along its edges in the image, then just inside/outside
        c = plate_corners(plates[1], camera_z)
        uv = np.stack([0.5 * W + f * c[:, 0] / c[:, 2], 0.5 * H + f * c[:, 1] / c[:, 2]], axis=1)
        s = rng.uniform(0, 1, 320)
        e = rng.integers(0, 4, 320)
        pts = uv[e] + s[:, None] * (uv[(e + 1) % 4] - uv[e])
        normal = np.stack([-(uv[(e + 1) % 4] - uv[e])[:, 1], (uv[(e + 1) % 4] - uv[e])[:, 0]], axis=1)
        normal /= np.linalg.norm(normal, axis=1)[:, None]
        pts = pts + rng.uniform(-0.5, 0.5, 320)[:, None] * normal
        pts[:160] = np.floor(pts[:160]) + 0.5  # half of them moved to the nearest pixel centre
        keep = (pts[:, 0] > 0) & (pts[:, 0] < W) & (pts[:, 1] > 0) & (pts[:, 1] < H)
        cols, rows = np.concatenate([cols, pts[keep, 0]]), np.concatenate([rows, pts[keep, 1]])
        assert keep.sum() > 200
    dirs = pixel_rays(W, H, f, cols=cols, rows=rows)
    Z_geo, idx_geo = intersect(plates, dirs, camera_z_mm=camera_z)
    mi = pytest.importorskip("mitsuba")
    d = build_plates_scene(plates, width_px=W, height_px=H, f_px=f, aperture_radius_mm=4.0,
                           focus_distance_mm=300.0, camera_z_mm=camera_z, spp=4, seed=0, variant=mitsuba_variant)
    scene = mi.load_dict(d)
    Z_mi, idx_mi = _mitsuba_depth(mi, scene, dirs, len(plates))
    np.testing.assert_array_equal(idx_mi, idx_geo)
    hit = idx_geo >= 0
    assert hit.sum() >= 200
    if case == "occlusion":
        assert 50 < (idx_geo == 1).sum() < idx_geo.size - 50  # both plates seen
    rel = np.abs(Z_mi[hit] / Z_geo[hit] - 1)
    assert rel.max() <= 1e-4, rel.max()


# --------------------------------------------------------------------------------------------------
# CoC: thin-lens knife edges at four depths against geometry.coc_map
# --------------------------------------------------------------------------------------------------
def test_knife_edge_blur_matches_coc_map(mitsuba_variant, tex):
    """Four fronto plates (one per image quadrant, depths 66, 150, 200 and 300 mm, focus 100 mm:
    coc -4.92, 3.18, 4.78, 6.37 px) in front of a background, each showing a vertical step at its
    centre; the disc radius fitted across each edge equals ``|coc_map|`` at the edge within 1 %
    (measured: -0.14 % worst), and the edge lies at the chief ray of the plate's centre within 0.05 px.

    Only pixels whose blur disc (plus the pixel) lies inside their own plate are fitted, so neither
    the plate's border nor the background enters. The frame has 4 x 256 samples per pixel (four
    seeds of one loaded scene, averaged): at 256 spp alone one fit scatters by about 0.35 %."""
    W = H = 64
    f = W / (2 * math.tan(math.radians(15.0)))
    a, R0 = 8.0, 100.0
    depths = [66.0, 150.0, 200.0, 300.0]
    centres_px = [(16.0, 16.0), (48.0, 16.0), (16.0, 48.0), (48.0, 48.0)]
    plates = [Plate("background", tex["grey"], (0.0, 0.0, 2000.0), FRONTO, (2000.0, 2000.0), 10.0, "none")]
    for Z, (u, v) in zip(depths, centres_px):
        s = Z / f
        plates.append(Plate(f"edge_{Z:g}", tex["step"], ((u - 0.5 * W) * s, (v - 0.5 * H) * s, Z), FRONTO,
                            (15.5 * s, 15.5 * s), 0.01, "none"))
    imgs, info = render_plates(plates, width_px=W, height_px=H, f_px=f, aperture_radius_mm=a, focus_distance_mm=R0,
                               spp=256, seeds=[1, 2, 3, 4], variant=mitsuba_variant)
    assert info["spp"] == 256
    img = np.mean(np.stack(imgs).astype(np.float64), axis=0)
    errors = {}
    for k, (Z, (u, v)) in enumerate(zip(depths, centres_px)):
        plate = plates[k + 1]
        # the CoC map at the edge: the depth the geometry gives through the edge's pixel
        Z_edge, idx = intersect(plates, pixel_rays(W, H, f, cols=np.array([u]), rows=np.array([v])))
        assert idx[0] == k + 1
        coc = float(coc_map(Z_edge[0], aperture_radius_mm=a, f_px=f, focus_distance_mm=R0))
        r = abs(coc)
        u0, u1, v0, v1 = plate_image_box(plate, width_px=W, height_px=H, f_px=f)
        m = r + 0.5
        grid = np.arange(W)
        cc = grid[(grid + 0.5 - m >= u0) & (grid + 0.5 + m <= u1)]
        rr = grid[(grid + 0.5 - m >= v0) & (grid + 0.5 + m <= v1)]
        assert cc.size >= 2 * r + 4 and rr.size >= 10
        fit = fit_disc_radius(img[np.ix_(rr, cc)].mean(axis=0))
        errors[Z] = fit["sigma_px"] / r - 1
        assert abs(fit["edge_px"] + cc[0] - u) < 0.05, (Z, fit)
    assert max(abs(e) for e in errors.values()) <= 0.01, errors
    assert np.sign(coc_map(depths, aperture_radius_mm=a, f_px=f, focus_distance_mm=R0)).tolist() == [-1, 1, 1, 1]


# --------------------------------------------------------------------------------------------------
# All-in-focus: Mitsuba pinhole against the exact reference
# --------------------------------------------------------------------------------------------------
N_SEEDS = 32
ALPHA = 0.01  # family-wise false-alarm rate of the per-pixel test


def _mc_against_reference(imgs, ref):
    """``(rms_ratio, max_abs_t, t_crit)``: halves A, B (means of the first and second half of the
    seeds): RMS(mean - ref) / RMS((A - B)/2); per-pixel Student t of mean - ref with the seeds'
    standard error, against the Bonferroni-corrected two-sided critical value."""
    S = np.stack(imgs).astype(np.float64)
    n = S.shape[0]
    A, B = S[: n // 2].mean(axis=0), S[n // 2:].mean(axis=0)
    mean = S.mean(axis=0)
    ratio = float(np.sqrt(np.mean((mean - ref) ** 2)) / np.sqrt(np.mean(((A - B) / 2) ** 2)))
    se = S.std(axis=0, ddof=1) / math.sqrt(n)
    # pixels that see one constant radiance have no Monte Carlo error: only float32 accumulation
    floor = 4 * np.finfo(np.float32).eps * np.maximum(np.abs(ref), 1e-3)
    t = (mean - ref) / np.maximum(se, floor)
    t_crit = float(stats.t.ppf(1 - ALPHA / (2 * ref.size), n - 1))
    return ratio, float(np.abs(t).max()), t_crit


@pytest.mark.parametrize("rgb", [False, True], ids=["luminance", "rgb"])
def test_pinhole_matches_exact_reference(mitsuba_variant, tex, rgb):
    """A textured occluder (its borders at fractional pixels: partial coverage) over a textured
    background: 32 pinhole renders of 32 spp against :func:`reference_pinhole`. The residual is
    the Monte Carlo error the seeds estimate: RMS ratio in [0.8, 1.25] (measured 1.004 luminance,
    0.994 RGB) and no pixel beyond the Bonferroni-corrected t (about 5.9 for 32 seeds)."""
    W, H, f = 64, 48, 70.0
    occ_tex = tex["colour"] if rgb else tex["asym"]
    plates = [Plate("bg", tex["noise"], (3.0, -2.0, 900.0), FRONTO, (600.0, 500.0), 3.3, "repeat", (1.0, 2.0)),
              Plate("occluder", occ_tex, (-7.3, 4.1, 300.0), FRONTO, (60.3, 41.7), 2.1, "mirror", (0.5, -1.2))]
    camera_z = 25.0
    ref = reference_pinhole(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=camera_z, rgb=rgb, radiance=1.5)
    imgs, _ = render_plates(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=camera_z, spp=32,
                            seeds=range(100, 100 + N_SEEDS), variant=mitsuba_variant, rgb=rgb, pinhole=True,
                               radiance=1.5)
    assert imgs[0].shape == ref.shape == ((H, W, 3) if rgb else (H, W)) and imgs[0].dtype == np.float32
    u0, u1, v0, v1 = plate_image_box(plates[1], width_px=W, height_px=H, f_px=f, camera_z_mm=camera_z)
    assert all(0 < x < W and x % 1 > 0.05 for x in (u0, u1)) and all(0 < y < H and y % 1 > 0.05 for y in (v0, v1))
    ratio, t_max, t_crit = _mc_against_reference(imgs, ref.astype(np.float64))
    assert 0.8 <= ratio <= 1.25, ratio
    assert t_max <= t_crit, (t_max, t_crit)
    # the test can tell a reference with the occluder 0.1 px off
    moved = [plates[0], Plate("occluder", occ_tex, (-7.3 + 0.1 * 275.0 / f, 4.1, 300.0), FRONTO, (60.3, 41.7), 2.1,
                              "mirror", (0.5 + 0.1 * 275.0 / f, -1.2))]
    ref_moved = reference_pinhole(moved, width_px=W, height_px=H, f_px=f, camera_z_mm=camera_z, rgb=rgb, radiance=1.5)
    ratio_moved, t_moved, _ = _mc_against_reference(imgs, ref_moved.astype(np.float64))
    assert ratio_moved > 1.25 or t_moved > t_crit


# --------------------------------------------------------------------------------------------------
# Orientation
# --------------------------------------------------------------------------------------------------
def test_orientation_upright_unflipped_and_right_is_right(mitsuba_variant, tex):
    """An asymmetric texture on a fronto plate: Mitsuba's pinhole image and the reference agree and
    neither flipped copy does; the texture's top-left bright block shows in the image's top-left;
    a small bright plate at ``x > 0`` shows in the image's right half in both renderers and in the
    depth map."""
    W, H, f = 48, 32, 40.0
    Z = 200.0
    texel = 0.5 * Z / f  # half a pixel per texel: the 48 x 32 texture fills 24 x 16 px
    plate = Plate("asym", tex["asym"], (0.0, 0.0, Z), FRONTO, (24 * texel, 16 * texel), texel, "none")
    ref = reference_pinhole([plate], width_px=W, height_px=H, f_px=f)
    imgs, _ = render_plates([plate], width_px=W, height_px=H, f_px=f, spp=64, seeds=[3], variant=mitsuba_variant,
                            pinhole=True)
    img = imgs[0].astype(np.float64)
    err = np.abs(img - ref).mean()
    assert err < 0.1 * min(np.abs(img - ref[:, ::-1]).mean(), np.abs(img - ref[::-1, :]).mean())
    # the bright block (texture rows 2..10, cols 3..14: centre (6, 8.5) texels) must show at image
    # (8 + 6 / 2, 12 + 8.5 / 2) = (11, 16.25) px, half a pixel per texel; flipped it would be at (21, 31.75)
    for image in (img, ref):
        rows, cols = np.nonzero(image > 0.76)
        assert abs(rows.mean() + 0.5 - 11.0) < 0.5 and abs(cols.mean() + 0.5 - 16.25) < 0.5, (rows, cols)
    dot = Plate("right", tex["bright"], (40.0, 0.0, Z), FRONTO, (5.0, 5.0), 1.0, "none")
    for image in (reference_pinhole([dot], width_px=W, height_px=H, f_px=f),
                  render_plates([dot], width_px=W, height_px=H, f_px=f, spp=16, seeds=[1], variant=mitsuba_variant,
                                pinhole=True)[0][0]):
        cols = np.flatnonzero(image.max(axis=0) > 0.5)
        assert cols.size and cols.min() > W / 2, cols
        assert abs((cols.min() + cols.max() + 1) / 2 - (W / 2 + f * 40.0 / Z)) <= 0.5
    _, idx = intersect([dot], pixel_rays(W, H, f))
    assert np.flatnonzero(idx.max(axis=0) == 0).min() > W / 2
