"""A user's own experiment, not the paper's: another focus distance and field of view, a non-square
frame, an accelerating approach and a texture image the suite has never seen. It must render,
verify, analyse and report with default options, warn where the blur is too small, measure the
image's spectral slope, and show the image's centre at the view centre."""

import json

import numpy as np
import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import open_dataset
from vtcsuite.scenes.textures import spectral_slope

SPEC = """
name = "user-experiment"
description = "R0 = 150 mm, 40 deg, 112 x 84 px, decelerating approach, the user's own photograph"
[camera]
resolution_px = [112, 84]
fov_x_deg = 40.0
aperture_radius_mm = {aperture}
focus_distance_mm = 150.0
[target]
textures = ["{texture}"]
[trajectory]
start_mm = 700.0
stop_mm = 180.0
step_mm = 20.0
speed_mm_s = 60.0
accel_mm_s2 = -1.5
[render]
renderer = "reference"
[iqm]
Lc = 3
Lr = 3
window_fraction = 0.8
"""


@pytest.fixture(scope="module")
def user_image(tmp_path_factory):
    """A 1/f-like grey image with a bright 5 x 5 px square at its centre (an 8-bit PNG)."""
    import skimage.io

    rng = np.random.default_rng(5)
    n0, n1 = 300, 360
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(n1), np.fft.fftfreq(n0)))
    f[0, 0] = np.inf
    img = np.real(np.fft.ifft2(np.fft.fft2(rng.standard_normal((n0, n1))) / f))
    img = 0.35 + 0.1 * (img - img.mean()) / img.std()
    img[n0 // 2 - 2:n0 // 2 + 3, n1 // 2 - 2:n1 // 2 + 3] = 1.0
    path = tmp_path_factory.mktemp("user") / "my_photo.png"
    skimage.io.imsave(path, (np.clip(img, 0, 1) * 255).astype(np.uint8), check_contrast=False)
    return path


def _spec(tmp_path, texture, aperture):
    p = tmp_path / "user.toml"
    p.write_text(SPEC.format(texture=texture, aperture=aperture))
    return p


def test_renders_analyses_and_reports_with_defaults(tmp_path, user_image, capsys):
    spec = _spec(tmp_path, user_image, aperture=4.0)
    out = tmp_path / "ds"
    assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "below the IQM-VTC margin" in err  # a 4 mm aperture leaves most of this path under 3 px of blur
    assert main(["verify", str(out)]) == 0
    assert main(["analyze", str(out)]) == 0  # accel != 0: the default estimators accept non-uniform times
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0
    a = json.loads((out / "analysis.json").read_text())
    (name, e), = a["textures"].items()
    assert a["config"]["alt_method"] == "local_poly"
    # the image's spectral slope, measured like the library's, in the manifest and the analysis
    m = json.loads((out / "manifest.json").read_text())["textures"][name]
    assert m["family"] == "file" and len(m["sha256"]) == 64
    assert e["beta"] == pytest.approx(m["beta"]) and 0.5 < e["beta"] < 1.5
    # validity flags: the frames below the margin are marked, and the evaluation range avoids them
    flags = np.array(e["link_expected"], bool)
    assert 0 < flags.sum() < flags.size
    R = np.array(e["range_mm"])
    ev = a["config"]["eval_range_mm"]
    assert ev is not None and R[flags].min() <= ev[0] and ev[1] <= R[flags].max()
    assert np.isfinite(np.array(e["estimators"]["local_poly"]["vtc_measured"], float)).sum() > 0
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "data:image/png;base64," in html and "**" not in html


def test_no_warning_with_a_large_aperture_and_the_view_centre_shows_the_image_centre(tmp_path, user_image, capsys):
    spec = _spec(tmp_path, user_image, aperture=12.0)
    out = tmp_path / "ds"
    assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 0
    assert "below the IQM-VTC margin" not in capsys.readouterr().err
    ds = open_dataset(out)
    near = ds.frames()[-1]  # 180 mm, the sharpest frame
    Y = near.load()
    h, w = Y.shape
    r, c = np.unravel_index(np.argmax(Y), Y.shape)
    # the marker (the image's centre) lies at the view centre, within the blur of the nearest frame
    blur = near.attributes["blur_radius_px"]
    assert abs(r + 0.5 - h / 2) <= blur + 1 and abs(c + 0.5 - w / 2) <= blur + 1


def test_spectral_slope_of_the_image_is_the_library_measure(user_image):
    import skimage.io

    img = skimage.io.imread(user_image).astype(float) / 255
    tile = np.block([[img, img[:, ::-1]], [img[::-1, :], img[::-1, ::-1]]])
    ds_beta = spectral_slope(tile)
    assert 0.5 < ds_beta < 1.5  # synthesised as 1/f
