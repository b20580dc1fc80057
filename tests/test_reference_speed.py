"""The reference renderer's footprint-limited pinhole integrals against the whole-tile method and brute force.

Oracle: ``legacy_*`` in benchmarks/bench_reference.py, a frozen copy of render/reference.py as of
commit 333c98b (sparse products over the whole tile, the mirrored tile built). The new renderer
reads only the texels its view reaches, through the tiling's index map, and must give the same
float64 pinhole integrals bit for bit, for every tiling, on a rectangular frame with an offset (the
disc convolution changed on purpose after that, see TestDefocusAccuracy). Independently of both: a supersampled pinhole integration of the bilinear texture
on the explicitly built tile. Cost: the texels read are counted, not timed.
"""

from __future__ import annotations

import copy
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.render.reference import (
    disc_kernel,
    pinhole_pixel_integrals,
    reference_footprint,
    render_reference,
    tent_weights,
)
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.scenes.textures import texture_layout, tile_geometry, tile_source_index

ROOT = Path(__file__).resolve().parents[1]


def _load_bench():
    spec = importlib.util.spec_from_file_location("bench_reference", ROOT / "benchmarks" / "bench_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


legacy = _load_bench()

#: A rectangular 40 x 28 px frame, 900 -> 300 mm: blur 14.9 px at 900 mm, texel 2.0 mm.
RECT = {
    "name": "rect",
    "camera": {"resolution_px": [40, 28], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100"], "offset_mm": [37.3, -21.9]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 300.0, "speed_mm_s": 100.0},
    "render": {"renderer": "reference"},
    "iqm": {"window_fraction": 0.5},  # the frame is smaller than the default window needs
}


def rect_spec(**target):
    d = copy.deepcopy(RECT)
    d["target"].update(target)
    return parse_spec(d, source="rect")


def noise_image(rows, cols, seed=3):
    return (0.05 + 0.9 * np.random.default_rng(seed).random((rows, cols))).astype(np.float32)


def view_texels(spec, R_mm):
    """Texels (cols, rows) of the padded view at R_mm, as the renderer's checks count them."""
    hx, hy = spec.view_half_extent_mm(R_mm)
    t = spec.texel["texel_mm"]
    return 2 * hx / t, 2 * hy / t


class TestTentWeights:
    @pytest.mark.parametrize("wrap", ["repeat", "clamp"])
    @pytest.mark.parametrize("n_texels", [3, 17, 400])
    def test_equals_previous_loop(self, wrap, n_texels):
        """Same CSR structure and values bit for bit, also where a pixel spans the whole tile (its
        tents wrap onto texels already in the row: summed duplicates) and beyond the clamp edges."""
        rng = np.random.default_rng(n_texels)
        for width in (0.3, 1.0, 2.7, 7.9):
            edges = np.cumsum(np.r_[rng.uniform(-5, n_texels + 5), rng.uniform(0.5, 1.5, 23) * width])
            new = tent_weights(edges, n_texels, wrap=wrap)
            old = legacy.legacy_tent_weights(edges, n_texels, wrap=wrap)
            for a in ("indptr", "indices", "data"):
                np.testing.assert_array_equal(getattr(new, a), getattr(old, a))

    def test_disc_kernel_cached_equals_fresh(self):
        """Cached per exact radius, bit-identical to the uncached kernel; callers get a copy."""
        for r in (0.0, 0.9, 5.0, 5.0 + 1e-12, 14.9):
            k = disc_kernel(r)
            np.testing.assert_array_equal(k, legacy.legacy_disc_kernel(r))
            k[...] = -1.0
            np.testing.assert_array_equal(disc_kernel(r), legacy.legacy_disc_kernel(r))


class TestTileIndex:
    @pytest.mark.parametrize("tiling", ["mirror", "repeat", "none"])
    def test_index_map_is_the_built_tile(self, tiling):
        img = noise_image(5, 7)
        lay = texture_layout(img, tiling)
        geo = tile_geometry(img.shape, tiling)
        assert geo.shape == lay.tile.shape and geo.centre_texel == lay.centre_texel and geo.wrap == lay.wrap
        i = tile_source_index(np.arange(geo.shape[0]), 5, tiling)
        j = tile_source_index(np.arange(geo.shape[1]), 7, tiling)
        np.testing.assert_array_equal(img[np.ix_(i, j)], lay.tile)

    def test_bad_input_names_the_value(self):
        with pytest.raises(ValueError, match=r"\[0, 10\).*got \[0, 10\]"):
            tile_source_index([0, 10], 5, "mirror")
        with pytest.raises(ValueError, match="'wrapped'"):
            tile_source_index([0], 5, "wrapped")
        with pytest.raises(ValueError, match=r"2-D.*\(4, 4, 3\)"):
            tile_geometry((4, 4, 3), "mirror")


class TestEqualsPrevious:
    @pytest.mark.parametrize("tiling", ["mirror", "repeat", "none"])
    def test_bit_identical_rectangular_with_offset(self, tiling):
        """Float64 pinhole integrals equal the previous renderer's bit for bit
        (non-square images; 900 mm: blur 14.9 px, 600 mm, 300 mm; the spec's offset and another).
        'none': an image that covers the padded view; 'mirror' and 'repeat': one whose tile the
        900 mm view (about 480 x 390 texels) overfills, so that the products wrap."""
        spec = rect_spec()
        img = noise_image(430, 560) if tiling == "none" else noise_image(230, 190)
        for R in (900.0, 600.0, 300.0):
            for offset in (None, (-5.25, 11.0)):
                pin, pad, sigma = pinhole_pixel_integrals(spec, img, R, tiling=tiling, offset_mm=offset)
                pin_old, pad_old, sigma_old = legacy.legacy_pinhole(spec, img, R, tiling=tiling, offset_mm=offset)
                assert (pad, sigma) == (pad_old, sigma_old)
                np.testing.assert_array_equal(pin, pin_old)

    def test_none_at_the_clamped_edge_and_other_dtypes(self):
        """'none' with an image that only just covers the padded view (the edge tents clamp onto the
        edge texels), a float64 and a uint8 image: pinhole integrals bit for bit as before, and the
        radiance scale multiplies the frame."""
        spec = rect_spec(offset_mm=[0.0, 0.0])
        R = 900.0
        w, h = view_texels(spec, R)
        img = noise_image(math.ceil(h) + 1, math.ceil(w) + 1, seed=9)
        for tex in (img, img.astype(np.float64), np.round(255 * img).astype(np.uint8)):
            np.testing.assert_array_equal(pinhole_pixel_integrals(spec, tex, R, tiling="none")[0],
                                          legacy.legacy_pinhole(spec, tex, R, tiling="none")[0])
            one = render_reference(spec, tex, R, tiling="none", radiance_scale=1.0)
            np.testing.assert_allclose(render_reference(spec, tex, R, tiling="none", radiance_scale=3.5),
                                       3.5 * one, rtol=1e-6)

    def test_same_errors(self):
        spec = rect_spec(offset_mm=[0.0, 0.0])
        small = noise_image(40, 40)
        for call in (lambda f: f(spec, small, 900.0, tiling="none"), lambda f: f(spec, small, 900.0, tiling="wrapped"),
                     lambda f: f(spec, small[None], 900.0, tiling="mirror")):
            with pytest.raises(ValueError) as new:
                call(render_reference)
            with pytest.raises(ValueError) as old:
                call(legacy.legacy_render_reference)
            assert str(new.value) == str(old.value)


def bilinear(tile, u, v, wrap):
    """Brute-force bilinear lookup of ``tile`` at continuous texel coordinates (u along columns)."""
    n_rows, n_cols = tile.shape
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0

    def at(r, c):
        if wrap == "repeat":
            return tile[np.mod(r, n_rows), np.mod(c, n_cols)]
        return tile[np.clip(r, 0, n_rows - 1), np.clip(c, 0, n_cols - 1)]

    return ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1))
            + fy * ((1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1)))


@pytest.mark.parametrize("tiling", ["mirror", "repeat", "none"])
def test_pinhole_against_supersampled_bilinear(tiling):
    """An independent route: the mean of the bilinear texture over each pixel, sampled 24 x 24 per
    pixel (midpoints) on the explicitly built tile, at the pixel's footprint on the plane (view
    centre = image centre + offset, mm per px = R / f_px). Midpoint error of a piecewise-bilinear
    function: below 1e-3 here (5.3e-4 at most measured; 1.5e-4 at 48 x 48). 'mirror' and 'repeat': a view
    that crosses the image's right and top edges (mirror junctions, wrap); 'none': one inside."""
    dx, dy = (13.1, -7.7) if tiling == "none" else (240.0, -250.0)
    spec = rect_spec(offset_mm=[dx, dy])
    img = noise_image(300, 260, seed=5)
    R = 330.0
    pin, pad, _ = pinhole_pixel_integrals(spec, img, R, tiling=tiling)
    lay = texture_layout(img, tiling)
    texel = spec.texel["texel_mm"]
    mm_per_px = R / spec.focal_length_px
    n = 24
    s = (np.arange(n) + 0.5) / n
    W, H = spec.width_px, spec.height_px
    cols = np.arange(-pad, W + pad)
    rows = np.arange(-pad, H + pad)
    # pixel (col, row) covers [col, col+1) x [row, row+1) image units; sample its interior
    px = (cols[:, None] + s[None, :]).ravel()
    py = (rows[:, None] + s[None, :]).ravel()
    u = (px - 0.5 * W) * mm_per_px / texel + lay.centre_texel[1] + dx / texel
    v = (py - 0.5 * H) * mm_per_px / texel + lay.centre_texel[0] + dy / texel
    if tiling != "none":
        assert u.max() > img.shape[1] and v.min() < 0
    vals = bilinear(lay.tile.astype(np.float64), u[None, :], v[:, None], lay.wrap)
    brute = vals.reshape(rows.size, n, cols.size, n).mean(axis=(1, 3))
    np.testing.assert_allclose(pin, brute, rtol=0, atol=1e-3)
    assert np.abs(pin - brute).max() < 0.02 * np.abs(pin - pin.mean()).max()  # a real test: the image varies


class TestCost:
    @pytest.mark.parametrize("tiling", ["mirror", "repeat", "none"])
    def test_texels_read_do_not_grow_with_the_texture(self, tiling):
        """The same view reads the same number of texels from a 512^2 and a 4096^2 image: the padded
        view's band, a few texels more than the view itself, while the previous renderer's products
        ran over the whole tile (4 x 4096^2 texels for 'mirror')."""
        spec = rect_spec()
        R = 900.0
        w, h = view_texels(spec, R)
        counts = []
        for n in (512, 4096):
            rows, cols = reference_footprint(spec, (n, n), R, tiling=tiling)
            counts.append((rows.size, cols.size))
            assert w <= cols.size <= w + 4 and h <= rows.size <= h + 4, (counts, w, h)
            assert rows.min() >= 0 and rows.max() < n and cols.min() >= 0 and cols.max() < n
        assert counts[0] == counts[1]

    def test_footprint_is_what_the_previous_renderer_weighted(self):
        """The texels read are exactly the tile texels with nonzero weight in the previous sparse
        products, mapped to the source image (a mirrored view that crosses a mirror junction)."""
        spec = rect_spec(offset_mm=[0.0, 0.0])
        img_shape = (200, 150)
        R = 600.0
        rows, cols = reference_footprint(spec, img_shape, R, tiling="mirror", offset_mm=(100.0, 0.0))
        sigma = float(spec.blur_radius_px(R))
        pad = int(math.ceil(sigma + 0.5)) + 1
        geo = tile_geometry(img_shape, "mirror")
        mm_per_px, texel = R / spec.focal_length_px, spec.texel["texel_mm"]
        cx = (np.arange(-pad, spec.width_px + pad + 1) - 0.5 * spec.width_px) * mm_per_px / texel + \
            geo.centre_texel[1] + 100.0 / texel
        used = np.unique(legacy.legacy_tent_weights(cx, geo.shape[1]).indices)
        np.testing.assert_array_equal(cols, np.where(used < 150, used, 299 - used))
        assert (used >= 150).any() and (used < 150).any()  # crosses the junction
        assert rows.size < img_shape[0]


class TestDefocusAccuracy:
    """The disc convolution against an independent brute force: the previous method (disc kernel with
    each cell's area, on the grid of the pixel integrals) on a grid 8 times finer than the pixels,
    averaged back to pixels, here 12 times finer (its error falls like the square of the cell: 8x
    against 12x, -0.02 to -0.07 % of the IQM for textures with a spread spectrum, 0.5 % for the weave
    at 600 mm, whose fundamental sits near a zero of the disc's transfer). Near R0 the previous method at 1x was 1-8 % low in IQM (an
    extra box blur for band-limited content); the renderer's 2x sub-pixel grid with the disc's exact
    transfer function is within 1 % (measured: at most +0.62 %, the periodic weave at 420 mm; 0.2 %
    for grass, checker and noise_b050), the previous method off by -10 to +24 % on the same frames."""

    SPEC = {"name": "acc", "camera": {"resolution_px": [48, 32], "fov_x_deg": 20.0, "aperture_radius_mm": 8.0,
                                      "focus_distance_mm": 200.0},
            "target": {"textures": ["weave"]},
            "trajectory": {"start_mm": 600.0, "stop_mm": 240.0, "step_mm": 180.0, "speed_mm_s": 100.0},
            "render": {"renderer": "reference"}, "iqm": {"window_fraction": 0.5}}

    def spec(self, scale=1):
        """The camera at ``scale`` times the resolution, with the texel the 1x spec's rule gives (half a
        pixel at the nearest distance): the same scene on a finer pixel grid."""
        d = copy.deepcopy(self.SPEC)
        d["target"]["texel_mm"] = float(parse_spec(d, source="acc").texel["texel_mm"])
        d["camera"]["resolution_px"] = [48 * scale, 32 * scale]
        return parse_spec(d, source="acc")

    def brute(self, name, R, s=12):
        from vtcsuite.scenes.textures import load_texture_image
        fine = legacy.legacy_render_reference(self.spec(s), load_texture_image(name), R).astype(np.float64)
        return fine.reshape(32, s, 48, s).mean(axis=(1, 3))

    @pytest.mark.parametrize("name", ["weave", "grass"])
    def test_iqm_and_pixels_match_the_fine_brute_force(self, name):
        from vtcsuite.analysis.iqm import iqm
        from vtcsuite.scenes.textures import load_texture_image

        spec, tex = self.spec(), load_texture_image(name)
        q = dict(Lc=2, Lr=2, window=0.5)
        old_errors = []
        for R in (240.0, 420.0, 600.0):
            ref = self.brute(name, R)
            new = render_reference(spec, tex, R).astype(np.float64)
            assert abs(iqm(new, **q) / iqm(ref, **q) - 1) < 0.01, (name, R)
            assert np.sqrt(np.mean((new - ref) ** 2)) < 0.08 * np.std(ref), (name, R)
            cell = legacy.legacy_render_reference(spec, tex, R)  # the previous method
            old_errors.append(abs(iqm(cell.astype(np.float64), **q) / iqm(ref, **q) - 1))
        assert max(old_errors) > 0.02, old_errors  # the test can tell the previous method's error

    def test_in_focus_frame_is_the_pixel_integrals(self):
        spec = self.spec()
        from vtcsuite.scenes.textures import load_texture_image
        tex = load_texture_image("grass")
        R0 = 200.0
        pin, pad, sigma = pinhole_pixel_integrals(spec, tex, R0)
        assert sigma == 0.0
        np.testing.assert_array_equal(render_reference(spec, tex, R0),
                                      (spec.data["target"]["radiance"] * pin[pad:pad + 32, pad:pad + 48]).astype(
                                          np.float32))

    def test_bad_supersample_names_the_value(self):
        from vtcsuite.scenes.textures import load_texture_image
        with pytest.raises(ValueError, match="supersample must be an integer >= 1, got 0"):
            render_reference(self.spec(), load_texture_image("grass"), 300.0, supersample=0)


def test_the_kernel_warm_up_compiles_the_signature_frames_use(tmp_path):
    """warm_up() loads the pinhole kernel with the argument types of a real frame: in a fresh process, rendering
    frames of a library texture and of a 16-bit PNG after it adds no signature (a warm-up of other types would
    leave the frame to pay numba's first call after all)."""
    import subprocess
    import sys

    code = f"""
import numpy as np, cv2
from vtcsuite.render import reference as R
from vtcsuite.render.job import render_frame
from vtcsuite.scenes.spec import parse_spec
png = {str(tmp_path / 'tex.png')!r}
cv2.imwrite(png, (np.random.default_rng(0).random((64, 80, 3)) * 60000 + 1000).astype(np.uint16))
R.warm_up()
before = set(R._pinhole_products.signatures)
for tex in ("noise_b100", png):
    spec = parse_spec({{"name": "w", "camera": {{"resolution_px": [96, 80], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0,
                       "focus_distance_mm": 200.0}}, "target": {{"textures": [tex]}},
                       "trajectory": {{"start_mm": 600.0, "stop_mm": 500.0, "step_mm": 100.0, "speed_mm_s": 10.0}},
                       "render": {{"renderer": "reference"}}}}, source="w")
    render_frame(spec, tex, 0)
after = set(R._pinhole_products.signatures)
print(len(before), len(after), after == before)
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split()[-1] == "True", p.stdout


def test_render_starts_the_warm_up_only_for_a_reference_defocus_spec(tmp_path):
    from argparse import Namespace

    from vtcsuite.cli import _warm_reference_kernels as warm
    from vtcsuite.scenes.spec import read_toml

    def _warm_reference_kernels(ns):
        return warm(ns, read_toml(ns.spec)[0])

    base = ('name = "w"\n[camera]\nresolution_px = [16, 16]\nfov_x_deg = 30.0\naperture_radius_mm = 4.0\n'
            'focus_distance_mm = 200.0\n[target]\ntextures = ["noise_b100"]\n[trajectory]\nstart_mm = 600.0\n'
            'stop_mm = 500.0\nstep_mm = 100.0\nspeed_mm_s = 10.0\n')
    ref, mit = tmp_path / "ref.toml", tmp_path / "mit.toml"
    ref.write_text(base + '[render]\nrenderer = "reference"\n')
    mit.write_text(base)
    started = _warm_reference_kernels(Namespace(spec=str(ref), renderer=None))
    assert started is not None
    started.join()
    assert _warm_reference_kernels(Namespace(spec=str(mit), renderer=None)) is None  # Mitsuba by default
    forced = _warm_reference_kernels(Namespace(spec=str(mit), renderer="reference"))
    assert forced is not None
    forced.join()
    assert _warm_reference_kernels(Namespace(spec="dfd_occlusion", renderer="reference")) is None  # a scene spec
    assert warm(Namespace(spec="x", renderer=None), ["not", "a", "table"]) is None
