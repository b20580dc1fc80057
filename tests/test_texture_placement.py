"""Where a texture lies on the plane: tiling (mirror, repeat, none), the image centre at the view
centre, ``target.offset_mm``, the same mapping in both renderers, and what the manifest and the
frame headers record about every texture (library or file).

Independent routes: pinhole geometry (where a marked dot must appear), a brute-force pinhole
sampler built on ``scipy.ndimage.map_coordinates`` with its own boundary modes (``reflect`` is the
mirror tiling, ``grid-wrap`` the repeat, ``nearest`` the clamp of ``none``), Mitsuba's Monte Carlo
estimate against the noise-free reference, and legacy pixel values pinned from the code before
tiling existed (commit 850f3f1).
"""

import copy
import hashlib
import math

import numpy as np
import pytest
from scipy import ndimage

from vtcsuite.datasets import open_dataset, read_exr, verify_dataset
from vtcsuite.errors import SpecError
from vtcsuite.render.job import render_dataset
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import load_spec, parse_spec
from vtcsuite.scenes.textures import (
    load_texture,
    load_texture_image,
    load_texture_rgb,
    power_law_noise,
    spectral_slope,
    texture_layout,
)

BASE = {
    "name": "placement",
    "camera": {"resolution_px": [64, 64], "fov_x_deg": 30.0, "aperture_radius_mm": 1e-6, "focus_distance_mm": 200.0},
    "iqm": {"window_fraction": 0.5},
    "target": {"textures": ["noise_b100"], "texel_mm": 1.0},
    "trajectory": {"start_mm": 400.0, "stop_mm": 250.0, "step_mm": 150.0, "speed_mm_s": 100.0},
    "render": {"renderer": "reference"},
}


def spec_of(textures=None, source="placement", **target):
    d = copy.deepcopy(BASE)
    if textures is not None:
        d["target"]["textures"] = list(textures)
    d["target"].update(target)
    return parse_spec(d, source=source)


def save_png16(path, img01):
    import skimage.io

    skimage.io.imsave(path, np.round(np.clip(img01, 0, 1) * 65535).astype(np.uint16), check_contrast=False)
    return str(path)


def dot_image(w=240, h=232, dot=4):
    """Grey image with a bright square of ``dot`` x ``dot`` texels centred on the image centre."""
    img = np.full((h, w), 0.2)
    img[h // 2 - dot // 2:h // 2 + dot // 2, w // 2 - dot // 2:w // 2 + dot // 2] = 1.0
    return img


def centroid_px(img, background):
    """Intensity-weighted centre (x, y) of ``img - background``, pixel centres at i + 0.5."""
    a = np.clip(np.asarray(img, np.float64) - background, 0, None)
    yy, xx = np.indices(a.shape) + 0.5
    return float((a * xx).sum() / a.sum()), float((a * yy).sum() / a.sum())


def brute_force(spec, image, R_mm, *, tiling, offset_mm=(0.0, 0.0), ss=8):
    """Pinhole image by ``ss`` x ``ss`` point samples per pixel of the bilinear texture, looked up by
    scipy with its own boundary mode; the source image's centre plus ``offset_mm`` at the view centre."""
    mode = {"mirror": "reflect", "repeat": "grid-wrap", "none": "nearest"}[tiling]
    W, H = spec.width_px, spec.height_px
    mpp = R_mm / spec.focal_length_px
    texel = spec.texel["texel_mm"]
    sub = (np.arange(ss) + 0.5) / ss
    xs = (np.arange(W)[:, None] + sub).ravel()
    ys = (np.arange(H)[:, None] + sub).ravel()
    n_rows, n_cols = image.shape
    cols = 0.5 * n_cols + ((xs - 0.5 * W) * mpp + offset_mm[0]) / texel
    rows = 0.5 * n_rows + ((ys - 0.5 * H) * mpp + offset_mm[1]) / texel
    RR, CC = np.meshgrid(rows, cols, indexing="ij")
    v = ndimage.map_coordinates(np.asarray(image, np.float64), [RR - 0.5, CC - 0.5], order=1, mode=mode)
    return v.reshape(H, ss, W, ss).mean(axis=(1, 3))


# -- the image centre at the view centre -------------------------------------------------------------
class TestCentre:
    @pytest.mark.parametrize("tiling", ["mirror", "repeat", "none", None])
    def test_dot_at_image_centre_appears_at_view_centre(self, tmp_path, tiling):
        """A sharp frame (pinhole aperture) of an image with a bright dot at its centre: the dot's
        centroid is at the frame centre (32, 32) px, whatever the tiling (None: the file default,
        mirror; before this change the mirror junction, the image's corner, was there)."""
        p = save_png16(tmp_path / "dot.png", dot_image())
        s = spec_of([p], **({} if tiling is None else {"tiling": tiling})).check_textures()
        img = render_reference(s, load_texture_image(p), 251.0, tiling=s.texture_tiling(p))
        cx, cy = centroid_px(img, 0.2 + 1e-3)
        assert (cx, cy) == pytest.approx((32.0, 32.0), abs=0.02)
        assert img.max() > 0.6  # the dot is there and sharp

    @pytest.mark.parametrize("offset", [(10.0, -6.0), (-23.5, 14.0)])
    def test_offset_moves_the_dot_by_the_pinhole_projection(self, tmp_path, offset):
        """With ``offset_mm = [dx, dy]`` the view centre sees the point (dx, dy) from the image centre, so
        the dot appears at (W/2 - dx f_px / R, H/2 - dy f_px / R) px."""
        p = save_png16(tmp_path / "dot.png", dot_image())
        s = spec_of([p], offset_mm=list(offset))
        R = 251.0
        img = render_reference(s, load_texture_image(p), R, tiling="mirror")
        cx, cy = centroid_px(img, 0.2 + 1e-3)
        k = s.focal_length_px / R
        assert (cx, cy) == pytest.approx((32.0 - offset[0] * k, 32.0 - offset[1] * k), abs=0.02)

    def test_library_photograph_shows_its_centre_not_the_mirror_junction(self):
        """grass, default tiling (mirror): the sharp frame equals the brute-force view of the
        photograph's centre, and differs from the view of the old tile centre (the junction)."""
        s = spec_of(["grass"], texel_mm=0.4)
        assert s.texture_tiling("grass") == "mirror"
        src = load_texture_image("grass")
        R = 300.0
        img = render_reference(s, src, R, tiling="mirror")
        bf = brute_force(s, src, R, tiling="mirror")
        assert np.abs(img - bf).max() < 0.02
        junction = brute_force(s, src, R, tiling="mirror", offset_mm=(0.5 * 512 * 0.4, 0.5 * 512 * 0.4))
        assert np.abs(img - junction).mean() > 0.05


# -- each tiling against an independent sampler ---------------------------------------------------------
class TestTilingAgainstBruteForce:
    @pytest.mark.parametrize("tiling", ["mirror", "repeat"])
    @pytest.mark.parametrize("offset", [(0.0, 0.0), (7.3, -11.9)])
    def test_small_image_covering_the_view_many_times(self, tmp_path, tiling, offset):
        """A 37 x 29 texel image (odd sizes, not square) seen over several periods: the reference's
        pixel integrals equal ``ss``^2 point samples of scipy's bilinear look-up with the same
        boundary rule (the error left is the sampler's, second order in the sample spacing)."""
        rng = np.random.default_rng(1)
        src = ndimage.gaussian_filter(rng.random((29, 37)), 1.0)
        src = (0.1 + 0.8 * (src - src.min()) / np.ptp(src)).astype(np.float32)
        s = spec_of(["noise_b100"], texel_mm=1.5)
        R = 300.0
        ref = render_reference(s, src, R, tiling=tiling, offset_mm=offset)
        bf = brute_force(s, src, R, tiling=tiling, offset_mm=offset, ss=12)
        assert np.abs(ref - bf).max() < 5e-3
        other = brute_force(s, src, R, tiling="repeat" if tiling == "mirror" else "mirror", offset_mm=offset, ss=12)
        assert np.abs(ref - other).mean() > 10 * np.abs(ref - bf).mean()  # the two tilings are told apart

    def test_none_clamps_and_is_the_image_once(self, tmp_path):
        src = dot_image().astype(np.float32)
        s = spec_of(["noise_b100"], texel_mm=1.0, offset_mm=[3.0, -2.0])
        ref = render_reference(s, src, 260.0, tiling="none")
        bf = brute_force(s, src, 260.0, tiling="none", offset_mm=(3.0, -2.0), ss=12)
        assert np.abs(ref - bf).max() < 5e-3

    def test_layout(self):
        img = np.arange(12, dtype=np.float32).reshape(3, 4)
        m = texture_layout(img, "mirror")
        assert m.tile.shape == (6, 8) and m.centre_texel == (1.5, 2.0) and m.wrap == "repeat"
        np.testing.assert_array_equal(m.tile[:3, :4], img)
        np.testing.assert_array_equal(m.tile[:3, 4:], img[:, ::-1])
        np.testing.assert_array_equal(m.tile[3:, :4], img[::-1])
        assert texture_layout(img, "none").wrap == "clamp" and texture_layout(img, "repeat").tile is img
        with pytest.raises(ValueError, match="tiling must be one of mirror, repeat, none, got 'tile'"):
            texture_layout(img, "tile")


# -- procedural textures unchanged ------------------------------------------------------------------------
class TestLegacy:
    LEGACY = {  # render_frame of the spec below, img[::16, ::16], by the code of commit 850f3f1
        ("noise_b100", 0): [[0.50148296, 0.5526344, 0.68564045, 0.6739584, 0.47639504],
                            [0.6069667, 0.52754366, 0.49203455, 0.6293704, 0.63267696],
                            [0.6710801, 0.521996, 0.5389405, 0.48746276, 0.6268428],
                            [0.6541672, 0.67955047, 0.4052783, 0.4918857, 0.4753531]],
        ("weave", 1): [[0.81304216, 0.80456775, 0.7987609, 0.79021865, 0.79034877],
                       [0.79480076, 0.79045004, 0.8224159, 0.80787146, 0.803887],
                       [0.81481385, 0.8059112, 0.81408757, 0.8095343, 0.8005268],
                       [0.7844733, 0.7878619, 0.80435216, 0.8015424, 0.78874856]],
    }

    def legacy_spec(self, renderer):
        return parse_spec({
            "name": "t", "camera": {"resolution_px": [80, 64], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0,
                                    "focus_distance_mm": 200.0}, "iqm": {"window_fraction": 0.5},
            "target": {"textures": ["noise_b100", "weave", "grass"]},
            "trajectory": {"start_mm": 600.0, "stop_mm": 250.0, "step_mm": 350.0, "speed_mm_s": 100.0},
            "render": {"renderer": renderer, "spp": 16, "split_halves": False}})

    def test_procedural_reference_pixels_as_before(self):
        """The placement (which texels land where) as at 850f3f1: the pinhole pixel integrals of today,
        blurred by that commit's method (the disc's cell areas on the pixel grid), are its frames; the
        renderer's own frames (method ``reference/2``) use a finer, exact disc convolution and differ slightly."""
        from scipy.signal import fftconvolve

        from vtcsuite.render.job import render_frame
        from vtcsuite.render.reference import disc_kernel, pinhole_pixel_integrals
        from vtcsuite.scenes.textures import load_texture_image

        s = self.legacy_spec("reference")
        for (name, i), want in self.LEGACY.items():
            assert s.texture_tiling(name) == "repeat"
            R = s.distances_mm[i]
            pin, pad, sigma = pinhole_pixel_integrals(s, load_texture_image(name), R, tiling="repeat")
            old = fftconvolve(pin, disc_kernel(sigma), mode="same")[pad:pad + s.height_px, pad:pad + s.width_px]
            old = (s.data["target"]["radiance"] * old).astype(np.float32)
            np.testing.assert_allclose(old[::16, ::16], want, rtol=2e-7)
            (Y, _), _ = render_frame(s, name, i)
            np.testing.assert_allclose(Y[::16, ::16], want, rtol=0.05)  # the same image, another blur

    @pytest.mark.mitsuba
    def test_procedural_mitsuba_mapping_as_before(self, mitsuba_variant):
        """With the defaults, the bitmap of a procedural texture is the tile itself with the old
        ``to_uv`` (rectangle centre on the tile centre), to the last bit."""
        from vtcsuite.render.mitsuba_renderer import build_scene, set_variant

        mi = set_variant(mitsuba_variant)
        s = self.legacy_spec("mitsuba")
        tex = load_texture_image("noise_b100")
        scene = build_scene(s, tex, 600.0, variant=mitsuba_variant, seed=1, tiling="repeat")
        bm = scene["plane"]["emitter"]["radiance"]
        half, texel = 0.5 * s.size_mm, s.texel["texel_mm"]
        su, sv = 2 * half / (tex.shape[1] * texel), 2 * half / (tex.shape[0] * texel)
        old = (mi.ScalarTransform4f().translate([0.5 - 0.5 * su, 0.5 - 0.5 * sv, 0])
               @ mi.ScalarTransform4f().scale([su, sv, 1]))
        np.testing.assert_array_equal(np.array(bm["to_uv"].matrix), np.array(old.matrix))
        assert bm["wrap_mode"] == "repeat"
        np.testing.assert_array_equal(np.array(bm["data"])[..., 0], np.flipud(tex))


# -- both renderers, one mapping --------------------------------------------------------------------------------
@pytest.mark.mitsuba
class TestMitsubaAgrees:
    @pytest.mark.parametrize("tiling, offset, size", [
        ("mirror", (0.0, 0.0), (29, 37)), ("mirror", (9.1, -13.7), (29, 37)),
        ("repeat", (0.0, 0.0), (29, 37)), ("repeat", (-6.2, 4.4), (29, 37)),
        ("none", (0.0, 0.0), (220, 260)), ("none", (17.0, -9.0), (220, 260))])
    def test_mitsuba_matches_reference(self, mitsuba_variant, tiling, offset, size):
        """Mitsuba at 64 spp against the noise-free reference (blurred, a = 1 mm): mean difference
        within 4 standard errors, correlation > 0.98; and a wrong tiling or offset fails that."""
        from vtcsuite.render.mitsuba_renderer import render_mitsuba

        rng = np.random.default_rng(2)
        src = ndimage.gaussian_filter(rng.random(size), 1.0)
        src = (0.1 + 0.8 * (src - src.min()) / np.ptp(src)).astype(np.float32)
        d = copy.deepcopy(BASE)
        d["camera"]["aperture_radius_mm"] = 1.0
        d["render"] = {"renderer": "mitsuba", "spp": 64, "split_halves": False, "seed": 3}
        d["target"].update(texel_mm=1.0 if tiling == "none" else 1.5, tiling=tiling, offset_mm=list(offset))
        s = parse_spec(d)
        R = 300.0
        ref = render_reference(s, src, R).astype(np.float64)
        img = render_mitsuba(s, src, R, seed=4, variant=mitsuba_variant).astype(np.float64)
        diff = img - ref
        z = diff.mean() / (diff.std() / math.sqrt(diff.size))
        corr = np.corrcoef(img.ravel(), ref.ravel())[0, 1]
        assert abs(z) < 4 and corr > 0.98, (z, corr)
        shifted = render_reference(s, src, R, offset_mm=(offset[0] + 4.5, offset[1]))
        assert np.corrcoef(img.ravel(), shifted.ravel())[0, 1] < corr - 0.05


# -- spec keys and their errors ---------------------------------------------------------------------------------
class TestSpecKeys:
    def test_defaults_per_texture(self, tmp_path):
        p = save_png16(tmp_path / "t.png", dot_image(32, 32))
        s = spec_of(["noise_b100", "checker", "grass", p])
        assert [s.texture_tiling(t) for t in s.textures] == ["repeat", "repeat", "mirror", "mirror"]
        assert s.data["target"]["offset_mm"] == [0.0, 0.0] and "tiling" not in s.data["target"]
        s2 = s.with_overrides({"target.tiling": "repeat", "target.offset_mm": [1.5, -2]})
        assert {s2.texture_tiling(t) for t in s2.textures} == {"repeat"} and s2.offset_mm == (1.5, -2.0)
        assert s2.digest != s.digest
        s3 = spec_of().with_overrides(tiling="none", offset_mm=[1, 2])  # the convenience keywords
        assert s3.data["target"]["tiling"] == "none" and s3.offset_mm == (1.0, 2.0)

    def test_bad_tiling_names_file_key_value(self, tmp_path):
        f = tmp_path / "bad.toml"
        f.write_text('name = "b"\n[camera]\nresolution_px = [64, 64]\nfov_x_deg = 30\naperture_radius_mm = 1\n'
                     'focus_distance_mm = 200\n[target]\ntextures = ["noise_b100"]\ntiling = "tile"\n'
                     '[trajectory]\nstart_mm = 400\nstop_mm = 300\nstep_mm = 50\nspeed_mm_s = 100\n'
                     '[iqm]\nwindow_fraction = 0.5\n')
        with pytest.raises(SpecError, match=rf"{f}: target.tiling must be one of mirror, repeat, none, got 'tile'"):
            load_spec(f)

    @pytest.mark.parametrize("bad, shown", [(float("nan"), "nan"), (float("inf"), "inf"), ("3", "'3'")])
    def test_bad_offset_names_key_and_value(self, bad, shown):
        with pytest.raises(SpecError, match=r"placement: target.offset_mm(\[0\])? must be a"):
            spec_of(offset_mm=[bad, 0.0])
        with pytest.raises(SpecError, match=rf"target.offset_mm.*got .*{shown}"):
            spec_of().with_overrides({"target.offset_mm": [0.0, bad]})
        with pytest.raises(SpecError, match=r"target.offset_mm must be a \[dx, dy\] of numbers"):
            spec_of(offset_mm=[1.0])

    def test_none_refused_when_the_image_does_not_cover_the_view(self, tmp_path):
        """The view at the farthest distance is 2 R tan(fov/2) wide (400 mm: 214.4 mm): an image 0.9x
        that is refused (message: file, key, texture, both sizes), 1.3x is accepted, and an offset of
        0.2x the view pushes it out again. The renderer refuses it too."""
        view = 2 * 400.0 * math.tan(math.radians(15.0))
        small = save_png16(tmp_path / "small.png", dot_image(int(0.9 * view), int(0.9 * view)))
        big = save_png16(tmp_path / "big.png", dot_image(int(1.3 * view), int(1.3 * view)))
        with pytest.raises(SpecError) as e:
            spec_of([small], source="cover.toml", tiling="none").check_textures()
        msg = str(e.value)
        w_mm = int(0.9 * view) * 1.0
        assert msg.startswith("cover.toml: target.tiling = 'none'") and repr(small) in msg
        assert f"{w_mm:.1f} x {w_mm:.1f} mm" in msg and "R = 400 mm" in msg
        need = float(msg.split("R = 400 mm (")[1].split(" x ")[0])
        assert view < need < view * 1.1  # the view plus a blur margin of a few pixels
        spec_of([big], tiling="none").check_textures()
        with pytest.raises(SpecError, match=r"target.offset_mm = \[42.9, 0\]"):
            spec_of([big], tiling="none", offset_mm=[42.9, 0.0]).check_textures()
        with pytest.raises(ValueError, match="does not cover"):
            render_reference(spec_of([small], tiling="none"), load_texture_image(small), 400.0)
        spec_of([small]).check_textures()  # mirror (the default) covers any view


# -- what is recorded about each texture -------------------------------------------------------------------------
class TestRecords:
    def test_rgb_kept_and_luminance_from_it(self, tmp_path):
        import skimage.io

        rng = np.random.default_rng(5)
        rgb8 = (rng.random((20, 24, 3)) * 200 + 30).astype(np.uint8)
        p = tmp_path / "c.png"
        skimage.io.imsave(p, rgb8, check_contrast=False)
        rgb = load_texture_rgb(str(p))
        assert rgb.shape == (20, 24, 3) and rgb.dtype == np.float32 and not rgb.flags.writeable
        np.testing.assert_allclose(rgb, rgb8 / 255.0, atol=1e-7)
        lum = 0.2126 * rgb8[..., 0] / 255 + 0.7152 * rgb8[..., 1] / 255 + 0.0722 * rgb8[..., 2] / 255
        np.testing.assert_allclose(load_texture_image(str(p)), lum, atol=1e-6)
        g = load_texture_rgb("weave")
        assert g.shape == (2048, 2048, 3)
        np.testing.assert_array_equal(g[..., 1], load_texture_image("weave"))
        np.testing.assert_array_equal(g[..., 0], g[..., 2])

    def test_default_tile_unchanged(self, tmp_path):
        """load_texture stays the periodic tile: mirrored 2H x 2W for photographs and files."""
        p = save_png16(tmp_path / "t.png", dot_image(24, 16))
        assert load_texture(p).shape == (32, 48) and load_texture("grass").shape == (1024, 1024)
        assert load_texture("noise_b100") is load_texture_image("noise_b100")

    def test_manifest_and_headers_describe_every_texture(self, tmp_path):
        """A file texture with a known spectral slope (1/f noise, beta = 1) and a library one: the
        manifest's textures entries carry family, SHA-256 of the source, measured beta, sizes in
        texels and mm; every frame header carries texture_sha256 and texture_beta; verify passes."""
        noise = power_law_noise(1.0, seed=11, n=256)
        p = save_png16(tmp_path / "noise.png", noise)
        s = spec_of([p, "checker"], texel_mm=0.7)
        root = tmp_path / "ds"
        render_dataset(s, root, progress=False)
        assert verify_dataset(root).ok
        m = open_dataset(root).manifest
        f = m["textures"][p]
        assert f["family"] == "file" and f["kind"] == "file" and f["tiling"] == "mirror"
        assert f["sha256"] == hashlib.sha256(open(p, "rb").read()).hexdigest()
        assert f["size_texels"] == [256, 256] and f["size_mm"] == pytest.approx([256 * 0.7, 256 * 0.7])
        assert f["beta"] == pytest.approx(1.0, abs=0.1)  # the synthesis exponent
        mirrored = np.block([[noise, noise[:, ::-1]], [noise[::-1], noise[::-1, ::-1]]])
        assert f["beta"] == pytest.approx(spectral_slope(mirrored), abs=2e-3)  # 16-bit quantisation only
        c = m["textures"]["checker"]
        assert c["family"] == "periodic" and c["tiling"] == "repeat" and c["size_texels"] == [2048, 2048]
        assert c["size_mm"] == pytest.approx([2048 * 0.7] * 2) and c["offset_mm"] == [0.0, 0.0]
        for fr in open_dataset(root).frames():
            _, h = read_exr(fr.path)
            want = m["textures"][fr.texture]
            assert h["texture_sha256"] == want["sha256"]
            assert h["texture_beta"] == pytest.approx(want["beta"], rel=1e-6)
            assert h["texture_tiling"] == want["tiling"]
