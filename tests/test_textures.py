"""Texture library: 12 textures, deterministic, measured spectral slopes; file textures measured alike."""

import numpy as np
import pytest

from vtcsuite.scenes.textures import (
    TEXTURES,
    load_texture,
    power_law_noise,
    spectral_slope,
    texel_size_mm,
    texture_info,
    texture_sha256,
)


def test_library_has_the_required_families():
    assert len(TEXTURES) >= 12
    fams = {t.family for t in TEXTURES.values()}
    assert {"natural", "1/f^beta noise", "anisotropic noise", "cellular", "periodic"} <= fams
    assert {"brick", "grass", "gravel"} <= set(TEXTURES)


@pytest.mark.parametrize("beta", [0.5, 1.0, 1.5])
def test_spectral_slope_recovers_synthesis_exponent(beta):
    tex = power_law_noise(beta, seed=7, n=512)
    assert spectral_slope(tex) == pytest.approx(beta, abs=0.05)


def test_procedural_textures_deterministic_and_valid():
    a = power_law_noise(1.0, seed=3, n=256)
    b = power_law_noise(1.0, seed=3, n=256)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, power_law_noise(1.0, seed=4, n=256))
    for name in ("noise_b050", "weave", "checker", "brick"):
        t = load_texture(name)
        assert t.dtype == np.float32 and t.ndim == 2 and t.min() > 0 and t.max() <= 1
        assert not t.flags.writeable


def test_noise_family_beta_recorded():
    for name, beta in (("noise_b050", 0.5), ("noise_b100", 1.0), ("noise_b150", 1.5)):
        assert texture_info(name)["beta"] == pytest.approx(beta, abs=0.05)


def test_texel_rule():
    r = texel_size_mm(200.0, 477.7)
    assert r["texel_mm"] == pytest.approx(0.5 * 200 / 477.7) and not r["too_coarse"]
    assert texel_size_mm(200.0, 477.7, requested_mm=0.5)["too_coarse"]


def test_missing_texture_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such.png"):
        load_texture(str(tmp_path / "no_such.png"))


def test_texture_from_file(tmp_path):
    import skimage.io
    img = (np.random.default_rng(0).random((32, 40)) * 255).astype(np.uint8)
    p = tmp_path / "t.png"
    skimage.io.imsave(p, img, check_contrast=False)
    t = load_texture(str(p))
    assert t.shape == (64, 80)
    np.testing.assert_allclose(t[:32, :40], np.clip(img / 255.0, 1e-3, None), atol=1e-6)


def test_texture_sha256_file_bytes_and_library_definitions(tmp_path):
    import hashlib

    import skimage.io

    from vtcsuite.scenes.textures import LIBRARY_VERSION, texture_key, texture_sha256
    p = tmp_path / "t.png"
    skimage.io.imsave(p, (np.arange(256).reshape(16, 16)).astype(np.uint8), check_contrast=False)
    assert texture_sha256(str(p)) == hashlib.sha256(p.read_bytes()).hexdigest()
    lib = {n: texture_sha256(n) for n in TEXTURES}
    assert len(set(lib.values())) == len(TEXTURES) and lib["grass"] == texture_sha256("grass")
    assert LIBRARY_VERSION >= 1
    assert texture_key("grass") == "grass" and texture_key(str(p)).startswith("t-")
    assert texture_key(str(p)) == texture_key(str(tmp_path / "." / "t.png"))  # normalised
    assert texture_key("a/tex.png") != texture_key("b/tex.png")


def test_file_texture_reloaded_when_its_content_changes(tmp_path):
    import skimage.io
    p = tmp_path / "t.png"
    skimage.io.imsave(p, np.full((16, 16), 50, np.uint8), check_contrast=False)
    a = load_texture(str(p))
    skimage.io.imsave(p, np.full((16, 16), 200, np.uint8), check_contrast=False)  # same size, maybe same mtime
    b = load_texture(str(p))
    assert a[0, 0] == pytest.approx(50 / 255) and b[0, 0] == pytest.approx(200 / 255)


def test_undecodable_texture_files_name_the_file(tmp_path):
    from vtcsuite.scenes.textures import check_texture
    t = tmp_path / "text.png"
    t.write_text("not an image")
    with pytest.raises(ValueError, match=rf"texture file '{t}' cannot be decoded as an image"):
        check_texture(str(t))
    small = tmp_path / "small.png"
    skimage_io = pytest.importorskip("skimage.io")
    skimage_io.imsave(small, np.zeros((4, 4), np.uint8), check_contrast=False)
    with pytest.raises(ValueError, match=rf"texture file '{small}' must be a 2-D or RGB image of at least 8x8"):
        check_texture(str(small))
    check_texture("grass")  # a library name: only looked up


def test_source_images_and_default_tilings():
    """Photographs: the 512 x 512 photograph is the source image, its default tile the mirrored
    1024 x 1024 (as before); procedural textures: the tile is the source image."""
    from vtcsuite.scenes.textures import default_tiling, load_texture_image, texture_size_texels

    g = load_texture_image("grass")
    assert g.shape == (512, 512) and not g.flags.writeable
    t = load_texture("grass")
    np.testing.assert_array_equal(t[:512, :512], g)
    np.testing.assert_array_equal(t[:512, 512:], g[:, ::-1])
    np.testing.assert_array_equal(t[512:, 512:], g[::-1, ::-1])
    assert default_tiling("grass") == "mirror" and default_tiling("noise_b100") == "repeat"
    assert default_tiling("any/file.png") == "mirror"
    for name in TEXTURES:  # the declared size is the generated one (known without generating it)
        if TEXTURES[name].kind == "photograph" or name == "checker":
            assert texture_size_texels(name) == load_texture_image(name).shape[::-1]


def test_texture_info_of_a_file(tmp_path):
    """A file texture is measured like a library one: beta of its mirrored tile, family "file",
    SHA-256 of its bytes, sizes; the entry follows the file's content."""
    import hashlib

    import skimage.io

    noise = power_law_noise(0.5, seed=2, n=128)
    p = tmp_path / "n.png"
    skimage.io.imsave(p, np.round(noise * 65535).astype(np.uint16), check_contrast=False)
    info = texture_info(str(p))
    assert info["family"] == "file" and info["kind"] == "file" and info["name"] == str(p)
    assert info["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    assert info["size_texels"] == [128, 128] and info["tile_texels"] == [256, 256]
    assert info["beta"] == pytest.approx(0.5, abs=0.1)
    skimage.io.imsave(p, np.round(power_law_noise(1.5, seed=2, n=128) * 65535).astype(np.uint16), check_contrast=False)
    again = texture_info(str(p))
    assert again["sha256"] != info["sha256"] and again["beta"] == pytest.approx(1.5, abs=0.15)
    lib = texture_info("noise_b100")
    assert lib["sha256"] == texture_sha256("noise_b100")
    assert lib["size_texels"] == [2048, 2048] and lib["family"] == "1/f^beta noise"


def _write_png(path, img):
    """A PNG written by hand (the format's own chunks, zlib, big-endian samples): an encoder independent of
    the decoders under test. ``img``: uint8 or uint16, (H, W) grey or (H, W, 3) RGB."""
    import struct
    import zlib

    img = np.asarray(img)
    depth = 16 if img.dtype == np.uint16 else 8
    colour = 2 if img.ndim == 3 else 0
    h, w = img.shape[:2]
    rows = img.astype(">u2" if depth == 16 else "u1").reshape(h, -1).tobytes()
    stride = len(rows) // h
    raw = b"".join(b"\x00" + rows[r * stride:(r + 1) * stride] for r in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("dtype,channels", [(np.uint16, 3), (np.uint8, 3), (np.uint16, 1), (np.uint8, 1)])
def test_png_textures_keep_their_stored_depth(tmp_path, dtype, channels, monkeypatch):
    """A 16-bit colour PNG keeps its 16 bits (the PIL route read it as 8 bit), and every PNG's linear values
    are its integers over the type's maximum, as written by an independent encoder."""
    monkeypatch.setenv("VTCSUITE_CACHE_DIR", str(tmp_path / "cache"))
    from vtcsuite.scenes.textures import load_texture_rgb

    top = np.iinfo(dtype).max
    rng = np.random.default_rng(5)
    shape = (24, 20, 3) if channels == 3 else (24, 20)
    img = rng.integers(top // 10, top, size=shape, endpoint=True).astype(dtype)
    path = tmp_path / f"t{np.dtype(dtype).itemsize * 8}_{channels}.png"
    _write_png(path, img)
    rgb = load_texture_rgb(str(path))
    want = (img.astype(np.float64) / top)
    want = want if channels == 3 else np.repeat(want[..., None], 3, axis=2)
    assert rgb.shape == (24, 20, 3)
    np.testing.assert_allclose(rgb, np.maximum(want, 1e-3), rtol=0, atol=1e-7)
    if dtype == np.uint16:  # distinct 16-bit codes survive: no 8-bit quantisation
        assert len(np.unique(np.round(rgb * top))) > 256
