"""Reliability: bounded memory before decoding, one exit status per kind of
failure, validation before the first frame, the analysis's own digest, and textures the renderers
cannot use. Each case has a test here (a user's files: ``test_user_files.py``; a worker killed by the
system: ``test_jobs.py``).
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import EXIT_DAMAGED, main
from vtcsuite.datasets import verify_dataset
from vtcsuite.scenes.textures import MAX_TEXTURE_VALUE, check_image_size, load_texture_image, max_texture_texels

from test_user_files import SPEC as USER_FILES_SPEC

REPO = Path(__file__).resolve().parents[1]

#: The small spec of the user-file tests (R0 = 250 mm, 32 x 24 px, reference renderer) with its texture to fill in.
SPEC = USER_FILES_SPEC.replace('textures = ["checker"]', 'textures = ["TEXTURE"]')
assert "TEXTURE" in SPEC


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, [ln for ln in cap.err.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    base = tmp_path_factory.mktemp("rel")
    spec = base / "spec.toml"
    spec.write_text(SPEC.replace("TEXTURE", "checker"))
    ds = base / "ds"
    assert main(["render", str(spec), "--out", str(ds), "--quiet"]) == 0
    assert main(["analyze", str(ds)]) == 0
    return ds


# -- exit statuses and one-line errors ------------------------------------------------------------------
def test_deeply_nested_toml_is_bad_input_in_one_line_and_fast(tmp_path, capsys):
    """The audit: nested TOML gave "internal error: RecursionError" (exit 1); a deep dotted key took 64.6 s."""
    for text in ("x = " + "[" * 5000 + "]" * 5000, ".".join(["a"] * 200_000) + " = 1",
                 "[t]\nv = {" + "a." * 100 + "b = 1}"):
        p = tmp_path / "deep.toml"
        p.write_text(text)
        t0 = time.perf_counter()
        rc, _, err = run(["render", p, "--out", tmp_path / "o"], capsys)
        assert rc == 2 and len(err) == 1 and "nest" in err[0] and str(p) in err[0], err
        assert time.perf_counter() - t0 < 5
    assert not (tmp_path / "o").exists()


def test_byte_order_marks(tmp_path, capsys):
    spec = SPEC.replace("TEXTURE", "checker")
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + spec.encode())  # UTF-8 with a BOM: read as UTF-8
    assert run(["render", p, "--out", tmp_path / "a", "--quiet"], capsys)[0] == 0
    p.write_bytes(b"\xff\xfe" + spec.encode("utf-16-le"))
    rc, _, err = run(["render", p, "--out", tmp_path / "b"], capsys)
    assert rc == 2 and len(err) == 1 and "UTF-16" in err[0] and "byte-order mark" in err[0]


def test_a_deeply_nested_manifest_is_a_damaged_dataset_not_an_internal_error(analysed, tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(analysed, ds)
    (ds / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    rc, out, err = run(["verify", ds], capsys)
    assert rc == EXIT_DAMAGED and "internal error" not in " ".join(err) and "nested" in out
    rc, _, err = run(["analyze", ds], capsys)
    assert rc == 2 and len(err) == 1 and "manifest" in err[0]


def test_verify_exit_statuses(analysed, tmp_path, capsys, monkeypatch):
    """0 clean, 3 damaged (documented: EXIT_DAMAGED), 2 not a dataset, 1 only for an internal fault."""
    ds = tmp_path / "ds"
    shutil.copytree(analysed, ds)
    assert run(["verify", ds], capsys)[0] == 0
    frame = sorted((ds / "frames").rglob("*.exr"))[0]
    frame.write_bytes(frame.read_bytes()[:-10])
    assert run(["verify", ds], capsys)[0] == EXIT_DAMAGED == 3
    assert run(["verify", tmp_path], capsys)[0] == 2
    import vtcsuite.datasets as datasets

    monkeypatch.setattr(datasets, "require_verified", lambda d, **kw: 1 / 0)  # the command imports it when it runs
    rc, _, err = run(["verify", ds], capsys)
    assert rc == 1 and len(err) == 1 and "internal error: ZeroDivisionError" in err[0]


@pytest.mark.parametrize("argv", [["render"], ["render", "paper", "--out"], ["render", "paper", "--out", "x", "--spp", "0"],
                                  ["report", "x", "--out", "y", "--bogus"], ["frobnicate"], []])
def test_argument_errors_are_one_line(argv, capsys):
    rc, _, err = run(argv, capsys)
    assert rc == 2 and len(err) == 1 and "error:" in err[0] and "--help" in err[0], err


def test_options_are_never_abbreviated(tmp_path, capsys):
    """The audit: ``--ov`` was taken as ``--overwrite``."""
    rc, _, err = run(["render", "paper", "--out", tmp_path / "o", "--ov"], capsys)
    assert rc == 2 and "--ov" in err[0] and not (tmp_path / "o").exists()
    rc, _, err = run(["render", "paper", "--out", tmp_path / "o", "--res", "32"], capsys)
    assert rc == 2 and "--res" in err[0]
    assert main(["render", "--help"]) == 0 and "--overwrite" in capsys.readouterr().out


def test_every_command_has_help_and_starts_without_the_others_modules(capsys):
    """``vtcsuite COMMAND --help`` exits 0 for every command (``reproduce --help`` used to fail: its profile text
    holds '%', which argparse formats), and a command imports only what it needs: ``vtcsuite --help`` and
    ``vtcsuite render --help`` in a fresh interpreter load no report, study, stereo or analysis-pipeline module,
    nor scipy.signal (about 1 s of every command's start-up when the command line imported them all)."""
    from vtcsuite.cli import COMMANDS

    for name in COMMANDS:
        assert main([name, "--help"]) == 0, name
        assert f"usage: vtcsuite {name}" in capsys.readouterr().out
    probe = ("import sys; from vtcsuite.cli import main\n"
             "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "heavy = [m for m in sys.modules if m.startswith(('vtcsuite.experiments', 'vtcsuite.analysis.pipeline', "
             "'scipy.signal', 'vtcsuite.training'))]\nprint(sorted(heavy))")
    for argv in (["--help"], ["render", "--help"]):
        out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, cwd=REPO,
                             timeout=120).stdout.strip().splitlines()[-1]
        assert out == "[]", (argv, out)


# -- validation before the first frame --------------------------------------------------------------------
def test_a_sequence_that_reaches_the_plane_is_refused_before_any_frame(tmp_path, capsys):
    """The audit: a sequence driving the camera through the wall wrote 56 frames before failing."""
    spec = tmp_path / "wall.toml"
    spec.write_text('name = "wall"\nkind = "sequence"\n[camera]\nresolution_px = [64, 48]\nfx_px = 75.0\nfy_px = 75.0\n'
                    '[target]\ntexture = "pebbles"\ntexel_mm = 0.5\n[motion]\nstart_distance_mm = 500.0\nframes = 60\n'
                    'dt_s = 0.05\nvelocity_mm_s = [0.0, 0.0, -200.0]\n[render]\nrenderer = "reference"\nsupersample = 1\n')
    rc, _, err = run(["ttc", spec, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and len(err) == 1 and "frame 50" in err[0] and "motion.frames" in err[0], err
    assert not (tmp_path / "o").exists()
    spec.write_text(spec.read_text().replace("frames = 60", "frames = 50"))
    assert run(["ttc", spec, "--out", tmp_path / "o"], capsys)[0] == 0  # the last frame before the plane renders


def test_a_stereo_rig_no_matcher_can_run_is_refused_before_rendering():
    """The audit: a small stereo rig failed after rendering, naming no key. The disparity search must stay
    below the level's width; checked from the closed-form truth before any render."""
    import copy

    from test_stereo_experiment import TINY

    from vtcsuite.experiments.stereo_study import check_matchable, run_stereo
    from vtcsuite.scenes.stereo_spec import parse_stereo

    d = copy.deepcopy(TINY)
    d["obstacles"] = []
    check_matchable(parse_stereo(d))
    d["rig"]["baseline_mm"] = 3000.0
    with pytest.raises(ValueError, match=r"rig: at level 1 \(48 x 64 px\) the disparity search needs \d+ px.*rig.levels"):
        run_stereo(parse_stereo(d), "/nonexistent/never-created", progress=False)


@pytest.mark.parametrize("address,why", [("tcp://127.0.0.1:9", "cannot connect"), ("not an address", "tcp://HOST:PORT"),
                                         ("tcp://127.0.0.1", "tcp://HOST:PORT")])
def test_a_study_scheduler_that_cannot_be_reached_writes_nothing(tmp_path, capsys, address, why):
    """The audit: a bad ``study --scheduler`` wrote ``.lock`` and ``study.json`` before refusing."""
    rc, _, err = run(["study", "study_small", "--out", tmp_path / "o", "--scheduler", address], capsys)
    assert rc == 2 and len(err) == 1 and "--scheduler" in err[0] and why in err[0], err
    assert not (tmp_path / "o").exists()


def test_an_empty_texture_list_is_an_error(tmp_path, capsys):
    """The audit: ``--textures ""`` rendered every texture of the spec."""
    rc, _, err = run(["render", "paper", "--out", tmp_path / "o", "--textures", ""], capsys)
    assert rc == 2 and "--textures" in err[0] and not (tmp_path / "o").exists()
    rc, _, err = run(["render", "paper", "--out", tmp_path / "o", "--textures", " , "], capsys)
    assert rc == 2


# -- the analysis has a digest of its own -------------------------------------------------------------------
def test_report_refuses_an_edited_analysis(analysed, tmp_path, capsys):
    """The audit: ``report`` drew from an edited analysis.json as long as its dataset digest was intact."""
    ds = tmp_path / "ds"
    shutil.copytree(analysed, ds)
    a = json.loads((ds / "analysis.json").read_text())
    (tex,) = a["textures"]
    a["textures"][tex]["metrics"]["vtc_ratio_median_abs_err"] = 0.0  # a better number
    (ds / "analysis.json").write_text(json.dumps(a))
    rc, _, err = run(["report", ds, "--out", tmp_path / "rep"], capsys)
    assert rc == 2 and "changed after it was written" in err[-1] and not (tmp_path / "rep").exists()
    del a["content_digest"]
    (ds / "analysis.json").write_text(json.dumps(a))
    rc, _, err = run(["report", ds, "--out", tmp_path / "rep"], capsys)
    assert rc == 2 and "no content_digest" in err[-1]


# -- textures: values, contrast, size ---------------------------------------------------------------------------
def _exr(path, Y):
    from vtcsuite.fileio import write_exr_file

    write_exr_file(path, {"Y": np.asarray(Y, np.float32)}, {})
    return path


def _render_texture(tmp_path, capsys, tex):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.replace("TEXTURE", str(tex)))
    return run(["render", spec, "--out", tmp_path / "o", "--quiet"], capsys)


@pytest.mark.parametrize("values,words", [
    (lambda r: r * 1e30, ("holds values up to 9.99", "e+29, beyond the renderers' range (max 10000)")),
    (lambda r: r - 0.5, ("negative values", "min -0.")),
    (lambda r: r * 0.0, ("is black",)),
])
def test_unusable_texture_values_are_refused_naming_the_statistic(tmp_path, capsys, values, words):
    """The audit: 1e30 rendered as is, negative values were clipped without a word, black was analysed."""
    r = np.random.default_rng(0).random((64, 64))
    rc, _, err = _render_texture(tmp_path, capsys, _exr(tmp_path / "t.exr", values(r)))
    assert rc == 2 and len(err) == 1 and all(w in err[0] for w in words), err
    assert not (tmp_path / "o").exists()


def test_a_flat_texture_is_rendered_with_a_warning_naming_its_contrast(tmp_path, capsys):
    """A flat texture is a legitimate control (all its IQM is the renderer's noise) but never an experiment:
    render warns with the statistic."""
    rc, _, err = _render_texture(tmp_path, capsys, _exr(tmp_path / "flat.exr", np.full((64, 64), 0.4)))
    assert rc == 0 and any("no contrast (std/mean = 0" in ln for ln in err), err


def test_value_bound_is_inclusive_of_hdr_but_not_overflow(tmp_path):
    r = np.random.default_rng(1).random((32, 32))
    load_texture_image(str(_exr(tmp_path / "hdr.exr", 0.1 + r * MAX_TEXTURE_VALUE * 0.5)))  # HDR radiance: fine


def _png_claiming(path: Path, w: int, h: int) -> Path:
    """A PNG whose header claims ``w x h`` pixels (16-bit RGB) over a few bytes of data."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) +
                     chunk(b"IEND", b""))
    return path


def _exr_claiming(path: Path, w: int, h: int) -> Path:
    _exr(path, np.full((16, 16), 0.5))
    data = bytearray(path.read_bytes())
    i = data.find(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    data[i + 8:i + 16] = struct.pack("<ii", w - 1, h - 1)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("make", [_png_claiming, _exr_claiming])
def test_an_image_beyond_the_memory_bound_is_refused_from_its_header(tmp_path, capsys, make):
    """The audit: an EXR claiming 60000 x 60000 asked its reader for 13.4 GiB; a 9000^2 PNG drove the process
    to 15.5 GB. Now the header's size is checked against the bound before a pixel is decoded: one line with the
    size and the bound, within a second, no memory spent."""
    import resource

    tex = make(tmp_path / ("big.png" if make is _png_claiming else "big.exr"), 60000, 60000)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=rf"is 60000 x 60000 = 3600000000 texels; the bound on this machine is "
                                         rf"{max_texture_texels()} texels"):
        check_image_size(str(tex))
    rc, _, err = _render_texture(tmp_path, capsys, tex)
    assert rc == 2 and len(err) == 1 and "60000 x 60000" in err[0]
    assert time.perf_counter() - t0 < 2
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200_000  # kB: nothing near 13 GiB
    assert max_texture_texels() < 60000 * 60000


def test_the_bound_lets_a_4096_square_photograph_through():
    assert max_texture_texels() >= 4096 * 4096


def test_committed_datasets_still_verify():
    """The decode changes (row blocks, lazily built colour of grey files) leave the committed example
    datasets valid: their texture records are recomputed by verify."""
    for ds in sorted((REPO / "reports" / "datasets" / "examples").iterdir()):
        assert verify_dataset(ds).clean, ds


@pytest.mark.parametrize("shape,beta", [((64, 64), 1.0), ((100, 60), 1.5), ((257, 512), 0.5)])
def test_the_dct_slope_equals_the_direct_slope_of_the_mirrored_tile(shape, beta):
    """The memory-lean spectral slope (DCT of the image) against the direct one (FFT of the 2H x 2W tile)."""
    from vtcsuite.scenes.textures import _mirror_tile, power_law_noise, spectral_slope, spectral_slope_mirrored

    img = power_law_noise(beta, seed=3, n=max(shape))[:shape[0], :shape[1]]
    assert spectral_slope_mirrored(img) == pytest.approx(spectral_slope(_mirror_tile(img)), abs=1e-12)


@pytest.mark.parametrize("shape", [(1, 9), (7, 1), (37, 53), (256, 97), (600, 600)])
def test_the_compiled_ring_sums_equal_bincounts_bit_for_bit(shape):
    """The DCT slope's compiled ring sums (one pass) against np.bincount over the rounded radii: the same sums
    and counts exactly, so the recorded beta of every file texture is what it was before the loop."""
    from vtcsuite.scenes._ring_sums import ring_sums
    from vtcsuite.scenes.textures import _ring_sums_numpy, power_law_noise, spectral_slope_mirrored

    H, W = shape
    D = np.abs(np.random.default_rng(H * 1000 + W).normal(size=shape))
    n = min(2 * H, 2 * W)
    fy, fx = np.fft.fftfreq(2 * H)[:H], np.fft.fftfreq(2 * W)[:W]
    size = int(np.round(np.hypot(fx[-1], fy[-1]) * n)) + 2 + n
    s1, c1 = ring_sums(D, fy, fx, n, size)
    s2, c2 = _ring_sums_numpy(D, fy, fx, n, size)
    assert np.array_equal(s1, s2) and np.array_equal(c1, c2)
    assert c1.sum() == (2 * H - 1) * (2 * W - 1)  # the tile's 4HW texels but its zero row H and column W
    if min(shape) >= 16:
        img = power_law_noise(1.2, seed=5, n=max(shape))[:H, :W]
        assert spectral_slope_mirrored(img) == spectral_slope_mirrored(img, numpy_route=True)
