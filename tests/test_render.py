"""Renderers and datasets at small sizes: thin-lens geometry, Mitsuba against the reference,
atomic/resumable writing, verification, kills at chosen moments (SIGKILL, SIGTERM, SIGINT, during
the first manifest) followed by a byte-identical resume, and bad input (exit 2, nothing damaged)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import EXIT_DAMAGED, main
from vtcsuite.datasets import FRAME_ATTRIBUTES, open_dataset, read_exr, sha256_file
from vtcsuite.outputs import INVENTORY, LOCK, stale_temporaries
from vtcsuite.render.job import render_dataset
from vtcsuite.render.reference import disc_kernel, render_reference, tent_weights
from vtcsuite.scenes.textures import load_texture, load_texture_image
from vtcsuite.scenes.spec import parse_spec

SMALL = {
    "name": "small",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b100", "checker"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 200.0, "speed_mm_s": 100.0},
    "render": {"spp": 16, "seed": 5},
}


def small(**render):
    import copy
    d = copy.deepcopy(SMALL)
    d["render"].update(render)
    return parse_spec(d, source="small")


def snapshot(root):
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(Path(root).rglob("*")) if p.is_file()}


class TestReference:
    def test_tent_weights_integrate_bilinear_exactly(self):
        """Pixel integrals of a linear ramp (reproduced exactly by bilinear) equal the ramp's mean."""
        n = 64
        ramp = np.arange(n) + 0.5  # value at texel centres = coordinate: linear inside [0.5, n-0.5]
        edges = np.linspace(10.3, 40.9, 12)
        w = tent_weights(edges, n)
        mids = 0.5 * (edges[:-1] + edges[1:])
        np.testing.assert_allclose(w @ ramp, mids, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel(), 1.0, rtol=1e-12)

    def test_disc_kernel(self):
        k = disc_kernel(5.0)
        assert k.sum() == pytest.approx(1.0)
        yy, xx = np.indices(k.shape) - k.shape[0] // 2
        r2 = (k * (xx**2 + yy**2)).sum()
        # second moment of a uniform disc: R^2/2; the area-weighted cells move boundary mass to the
        # cell centres, which adds a fixed ~0.2 px^2 (measured 0.24 at R = 2, 0.21 at 5, 0.19 at 10)
        assert abs(r2 - 5.0**2 / 2) < 0.25
        assert disc_kernel(0.0).shape == (1, 1)

    def test_constant_texture_gives_constant_image(self):
        img = render_reference(small(), np.full((64, 64), 0.37, np.float32), 600.0)
        np.testing.assert_allclose(img, 0.37, rtol=1e-5)

    def test_visible_width_is_2R_tan_half_fov(self):
        """A texture whose left half is dark: the edge lies at the image centre, and a stripe of
        known physical width spans 2 R tan(fov/2) / W mm per pixel."""
        s = small()
        n = 4096
        tex = np.full((n, n), 0.2, np.float32)
        texel = s.texel["texel_mm"]
        R = 600.0
        stripe_mm = 0.25 * 2 * R * np.tan(np.radians(15))  # a quarter of the visible width
        c0 = n // 2
        tex[:, c0:c0 + int(round(stripe_mm / texel))] = 1.0
        import copy
        d = copy.deepcopy(SMALL)
        d["camera"]["aperture_radius_mm"] = 1e-6
        img = render_reference(parse_spec(d), tex, R)
        bright = (img[48] > 0.6).sum()
        assert bright == pytest.approx(0.25 * 96, abs=1)
        assert np.argmax(img[48] > 0.6) == 48  # the stripe starts at the image centre


@pytest.mark.mitsuba
class TestMitsuba:
    def test_same_seed_same_pixels_and_different_seed_differs(self, mitsuba_variant):
        from vtcsuite.render.mitsuba_renderer import render_mitsuba
        s, tex = small(), load_texture("noise_b100")
        a = render_mitsuba(s, tex, 500.0, seed=3, variant=mitsuba_variant)
        b = render_mitsuba(s, tex, 500.0, seed=3, variant=mitsuba_variant)
        c = render_mitsuba(s, tex, 500.0, seed=4, variant=mitsuba_variant)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)

    @pytest.mark.parametrize("R", [400.0, 900.0])
    def test_unbiased_against_reference_and_rms_falls_with_spp(self, mitsuba_variant, R):
        """Mean difference consistent with zero (z < 4); RMS difference ~ 1/sqrt(spp) or faster."""
        from vtcsuite.render.mitsuba_renderer import render_mitsuba
        s, tex = small(), load_texture("noise_b100")
        ref = render_reference(s, tex, R).astype(np.float64)
        rms = []
        for spp in (16, 64, 256):
            d = render_mitsuba(s, tex, R, seed=9, spp=spp, variant=mitsuba_variant) - ref
            z = d.mean() / (d.std() / np.sqrt(d.size))
            assert abs(z) < 4, (spp, z)
            rms.append(np.sqrt(np.mean(d**2)))
        assert rms[1] < rms[0] / 2 * 1.15 and rms[2] < rms[1] / 2 * 1.15  # 4x spp: half the RMS, 15 % slack

    @pytest.mark.parametrize("a_mm", [4.0, 8.0])
    @pytest.mark.parametrize("R", [250.0, 400.0, 600.0, 900.0])
    def test_knife_edge_blur_radius_matches_thin_lens(self, mitsuba_variant, a_mm, R):
        """ESF-fitted disc radius within 2 % of a f_px |1/R0 - 1/R| (0.1 px below 5 px), and the
        edge (x = 0 on the plane, on the optical axis) at the image centre (chief ray)."""
        from vtcsuite.experiments.renderer_validation import knife_edge_radius
        import copy
        d = copy.deepcopy(SMALL)
        d["camera"]["aperture_radius_mm"] = a_mm
        d["camera"]["resolution_px"] = [128, 128]
        fit = knife_edge_radius(parse_spec(d), R, spp=64, variant=mitsuba_variant)
        tol = 0.1 if fit["expected_px"] < 5 else 0.02 * fit["expected_px"]
        assert abs(fit["sigma_px"] - fit["expected_px"]) <= tol
        assert abs(fit["edge_px"] - fit["edge_expected_px"]) < 0.05


@pytest.mark.mitsuba
class TestMitsubaGeometry:
    def stripe_texture(self, spec, R, fraction):
        n = 4096
        tex = np.full((n, n), 0.2, np.float32)
        stripe_mm = fraction * 2 * R * np.tan(np.radians(0.5 * spec.fov_x_deg))
        tex[:, n // 2:n // 2 + int(round(stripe_mm / spec.texel["texel_mm"]))] = 1.0
        return tex

    @pytest.mark.parametrize("R", [300.0, 800.0])
    def test_visible_width_is_2R_tan_half_fov(self, mitsuba_variant, R):
        """A stripe a quarter of 2 R tan(fov/2) wide, starting on the optical axis, covers a quarter of
        the columns, starting at the image centre (chief ray of the centre meets the plane centre)."""
        from vtcsuite.render.mitsuba_renderer import render_mitsuba
        import copy
        d = copy.deepcopy(SMALL)
        d["camera"]["aperture_radius_mm"] = 1e-4  # effectively a pinhole
        s = parse_spec(d)
        img = render_mitsuba(s, self.stripe_texture(s, R, 0.25), R, seed=1, spp=64, variant=mitsuba_variant)
        row = img[24:72].mean(axis=0)
        bright = row > 0.6
        assert bright.sum() == pytest.approx(24, abs=1)
        assert np.argmax(bright) == 48

    def test_diffuse_illumination_gives_albedo(self, mitsuba_variant):
        """A Lambertian plane of albedo rho under a uniform environment of radiance 1 has radiance rho."""
        from vtcsuite.render.mitsuba_renderer import render_mitsuba
        import copy
        d = copy.deepcopy(SMALL)
        d["target"]["illumination"] = "diffuse"
        s = parse_spec(d)
        img = render_mitsuba(s, np.full((16, 16), 0.6, np.float32), 500.0, seed=2, spp=64, variant=mitsuba_variant)
        assert img.mean() == pytest.approx(0.6, rel=0.01)

    def test_slanted_plane_renders_and_reference_refuses(self, mitsuba_variant):
        from vtcsuite.render.mitsuba_renderer import render_mitsuba
        import copy
        d = copy.deepcopy(SMALL)
        d["target"]["slant_deg"] = [0.0, 30.0]
        s = parse_spec(d)
        img = render_mitsuba(s, load_texture("noise_b100"), 500.0, seed=2, spp=16, variant=mitsuba_variant)
        assert np.all(img > 0)  # the slanted plane still fills the view
        with pytest.raises(ValueError, match="fronto-parallel"):
            render_reference(s, load_texture("noise_b100"), 500.0)


class TestDatasets:
    def test_reference_dataset_roundtrip_and_verify(self, tmp_path, capsys):
        s = small(renderer="reference")
        out = tmp_path / "ds"
        summary = render_dataset(s, out, progress=False)
        assert summary["rendered"] == 8
        ds = open_dataset(out)
        assert ds.verify() == ([], [])
        imgs, attrs = ds.series("noise_b100")
        assert imgs.shape == (4, 96, 96) and imgs.dtype == np.float32
        for a in attrs:
            assert set(FRAME_ATTRIBUTES) <= set(a)
        assert [a["range_mm"] for a in attrs] == [900.0, 700.0, 500.0, 300.0]
        assert attrs[1]["blur_radius_px"] == pytest.approx(s.blur_radius_px(700.0))
        assert attrs[0]["renderer"].startswith("reference")
        m = json.loads((out / "manifest.json").read_text())
        assert m["spec"] == s.data and len(m["frames"]) == 8
        assert main(["verify", str(out)]) == 0

    def test_reference_frames_match_a_quadrature_of_the_thin_lens_image(self, tmp_path):
        """Every frame of a reference dataset of a texture that varies along its columns only (two
        sinusoids, a 16-bit PNG, tiled by repetition) against the thin-lens image computed another way:
        the bilinear texture sampled at 1/128 px, convolved with the exact cell weights of the disc's
        chord kernel ``2 sqrt(sigma^2 - t^2) / (pi sigma^2)`` (a disc blur of an image constant along
        the rows), averaged over each pixel; sigma from Eq. A4, f_px from the field of view.

        The renderer's own route (exact sub-pixel integrals, the disc's transfer function on a 2x finer
        grid) agrees with this to 1.2e-5 of the texture's swing (measured; float32 frames), inside the
        1e-4 allowed; a blur radius 5 % off misses by 1.2e-3 of the swing or more (R = 300 mm, the
        least blur), the next range's frame by 0.3 or more."""
        from skimage.io import imsave

        n_cols, period = 256, 64
        c = np.arange(n_cols)
        row = 0.5 + 0.25 * np.sin(2 * np.pi * c / period) + 0.1 * np.sin(2 * np.pi * 3 * c / n_cols + 1.0)
        png = tmp_path / "stripes.png"
        imsave(png, np.tile(np.round(row * 65535).astype(np.uint16), (16, 1)), check_contrast=False)
        import copy
        d = copy.deepcopy(SMALL)
        d["target"].update(textures=[str(png)], tiling="repeat")
        d["render"].update(renderer="reference")
        s = parse_spec(d, source="stripes")
        render_dataset(s, tmp_path / "ds", progress=False)
        imgs, attrs = open_dataset(tmp_path / "ds").series(str(png))
        t = load_texture_image(str(png))[0].astype(np.float64)  # the texel values the PNG holds
        W = 96
        f_px = 0.5 * W / np.tan(np.radians(0.5 * 30.0))
        texel = s.texel["texel_mm"]
        swing = t.max() - t.min()

        def quadrature(R, sigma):
            h, P = 1.0 / 128, int(np.ceil(sigma)) + 2  # step (px); margin (px) beyond the view
            x = np.arange(-(0.5 * W + P), 0.5 * W + P, h) + 0.5 * h  # px from the view centre
            v = x * (R / f_px) / texel + 0.5 * n_cols - 0.5  # texel coordinate, texel centres at integers
            k0 = np.floor(v).astype(int)
            g = (1 - (v - k0)) * t[k0 % n_cols] + (v - k0) * t[(k0 + 1) % n_cols]
            m = int(np.ceil(sigma / h))
            e = np.clip((np.arange(-m, m + 2) - 0.5) * h, -sigma, sigma)
            F = (e * np.sqrt(sigma**2 - e**2) + sigma**2 * np.arcsin(e / sigma)) / (np.pi * sigma**2)
            blurred = np.convolve(g, np.diff(F), mode="same")
            per_px = int(round(1 / h))
            return blurred[P * per_px:(P + W) * per_px].reshape(W, per_px).mean(axis=1)

        ranges = [a["range_mm"] for a in attrs]
        for k, (img, R) in enumerate(zip(imgs, ranges)):
            sigma = 8.0 * f_px * abs(1 / 200.0 - 1 / R)
            want = quadrature(R, sigma)
            np.testing.assert_allclose(img, np.broadcast_to(want, img.shape), atol=1e-4 * swing, rtol=0)
            off = np.abs(img[0] - quadrature(R, 1.05 * sigma)).max()
            assert off > 1e-3 * swing, f"R = {R}: a 5 % wrong blur radius is within {off / swing:.2%} of the swing"
            if k + 1 < len(ranges):
                assert np.abs(imgs[k + 1][0] - want).max() > 0.1 * swing

    def test_resume_skips_complete_frames(self, tmp_path):
        s = small(renderer="reference")
        out = tmp_path / "ds"
        assert render_dataset(s, out, progress=False, max_frames=3)["rendered"] == 3
        before = snapshot(out)
        r = render_dataset(s, out, progress=False)
        assert r["rendered"] == 5 and r["skipped"] == 3
        after = snapshot(out)
        for k, v in before.items():
            if k.startswith("frames/"):
                assert after[k] == v  # kept frames untouched

    def test_corrupt_frame_detected_and_repaired(self, tmp_path, capsys):
        s = small(renderer="reference")
        out = tmp_path / "ds"
        render_dataset(s, out, progress=False)
        victim = sorted((out / "frames" / "checker").glob("*.exr"))[1]
        victim.write_bytes(victim.read_bytes()[:100])
        assert main(["verify", str(out)]) == EXIT_DAMAGED
        assert "corrupt  frames/checker/" in capsys.readouterr().out
        assert render_dataset(s, out, progress=False)["rendered"] == 1
        assert main(["verify", str(out)]) == 0

    def test_unreadable_exr_error(self, tmp_path):
        p = tmp_path / "x.exr"
        p.write_bytes(b"not an exr at all")
        with pytest.raises(ValueError, match="not a readable EXR"):
            read_exr(p)


# -- kills at chosen moments (the test hooks of vtcsuite.datasets.kill_point) --------------------
REPO = Path(__file__).resolve().parents[1]
KILL_SPEC = ('name = "kill"\n[camera]\nresolution_px = [32, 32]\nfov_x_deg = 30.0\naperture_radius_mm = 8.0\n'
             'focus_distance_mm = 200.0\n[target]\ntextures = ["noise_b100"]\n[trajectory]\nstart_mm = 900.0\n'
             'stop_mm = 300.0\nstep_mm = 150.0\nspeed_mm_s = 10.0\n[render]\nrenderer = "RENDERER"\nspp = 16\n'
             '[iqm]\nwindow_fraction = 0.5\n')
KILL_FRAMES = 5


def group_members(pgid):
    """Live (non-zombie) processes of process group ``pgid``, from ``/proc/*/stat``."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            state, _ppid, pgrp = stat[stat.rindex(")") + 2:].split()[:3]
            if int(pgrp) == pgid and state != "Z":
                found.append(int(d.name))
    return found


def run_render(spec_path, out, log, **hooks):
    """``(exit code, stderr, processes left)`` of ``python -m vtcsuite render`` in its own session with
    the kill hooks ``hooks`` (``KILL_AFTER=3``, ``KILL_SIGNAL="TERM"``, ...). The session's whole
    process group is killed afterwards, whatever happened."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("VTCSUITE_TEST_")}
    env.update({f"VTCSUITE_TEST_{k}": str(v) for k, v in hooks.items()})
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "vtcsuite", "render", str(spec_path), "--out", str(out),
                                 "--quiet"], stdout=subprocess.DEVNULL, stderr=err, env=env, cwd=REPO,
                                start_new_session=True)
        try:
            rc = proc.wait(timeout=300)
            deadline = time.monotonic() + 20  # the workers' and helpers' exit after the parent's
            while group_members(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            left = group_members(proc.pid)
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    return rc, Path(log).read_text(), left


def dataset_bytes(root):
    """Every file of a dataset folder and its SHA-256, but the lock (it holds the writer's pid)."""
    return {k: v for k, v in snapshot(root).items() if k != LOCK}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """Per renderer: the spec file every kill test renders, and an uninterrupted run of it."""
    base = tmp_path_factory.mktemp("kills")
    made = {}

    def get(renderer):
        if renderer not in made:
            spec = base / f"{renderer}.toml"
            spec.write_text(KILL_SPEC.replace("RENDERER", renderer))
            rc, err, left = run_render(spec, base / f"{renderer}-ds", base / f"{renderer}.log")
            assert rc == 0 and not left, err
            made[renderer] = (spec, dataset_bytes(base / f"{renderer}-ds"))
        return made[renderer]
    return get


def killed_then_resumed(tmp_path, spec, reference, committed, **hooks):
    """Kill a render through ``hooks``; check that the ``committed`` frames it had committed are all
    valid (frames lost: 0); resume; check the result byte for byte against ``reference``."""
    out = tmp_path / "ds"
    rc, err, left = run_render(spec, out, tmp_path / "killed.log", **hooks)
    assert left == [], f"processes left behind: {left}"
    if committed is not None:
        assert len(json.loads((out / "manifest.json").read_text())["frames"]) == committed
        missing, corrupt = open_dataset(out).verify()
        assert corrupt == [] and len(missing) == KILL_FRAMES - committed
    rc2, err2, left2 = run_render(spec, out, tmp_path / "resumed.log")
    assert rc2 == 0 and not left2, err2
    assert open_dataset(out).verify() == ([], [])
    assert stale_temporaries(out) == []
    assert dataset_bytes(out) == reference  # frames and manifest, byte for byte
    return rc, err


class TestKills:
    @pytest.mark.mitsuba
    def test_sigkill_after_frame_k_then_resume_is_byte_identical(self, tmp_path, uninterrupted, mitsuba_variant):
        """SIGKILL right after the 2nd committed frame (workers busy): exactly 2 valid frames, no
        worker left (they die with their parent), and the resumed dataset equals an uninterrupted one."""
        spec, reference = uninterrupted("mitsuba")
        rc, _ = killed_then_resumed(tmp_path, spec, reference, 2, KILL_AFTER=2)
        assert rc == -signal.SIGKILL
        f = min((tmp_path / "ds" / "frames").rglob("*.exr"))
        ch, attrs = read_exr(f, channels=("Y", "Y_a", "Y_b"))
        assert attrs["spp"] == 16 and attrs["split_halves"] == 1  # two independent 8-spp halves
        np.testing.assert_allclose(ch["Y"], 0.5 * (ch["Y_a"] + ch["Y_b"]), rtol=1e-6)
        assert not np.array_equal(ch["Y_a"], ch["Y_b"])

    @pytest.mark.mitsuba
    @pytest.mark.parametrize("sig,code,word", [
        ("TERM", 143, "terminated"),
        pytest.param("INT", 130, "interrupted", marks=pytest.mark.slow),
    ])
    def test_sigterm_and_sigint_stop_and_reap_the_workers(self, tmp_path, uninterrupted, mitsuba_variant, sig,
                                                          code, word):
        """SIGTERM (or SIGINT) after the first committed frame, while the other worker renders: exit 143
        (130) with one line, no process of the job left, the frame valid, the resumed run identical."""
        spec, reference = uninterrupted("mitsuba")
        rc, err = killed_then_resumed(tmp_path, spec, reference, 1, KILL_AFTER=1, KILL_SIGNAL=sig)
        assert rc == code and err.strip().splitlines()[-1] == (f"vtcsuite render: {word}; the frames committed so "
                                                               "far are kept: the same command goes on from them")

    def test_kill_during_the_first_manifest_write(self, tmp_path, uninterrupted):
        """SIGKILL between writing the temporary first manifest and renaming it: the folder holds only
        the lock and that temporary, `render` does not refuse it, and the rerun completes."""
        spec, reference = uninterrupted("reference")
        out = tmp_path / "ds"
        rc, _, left = run_render(spec, out, tmp_path / "k.log", KILL_AT="first-manifest")
        assert rc == -signal.SIGKILL and not left
        names = sorted(p.name for p in out.iterdir())
        assert names[1:] == [INVENTORY, LOCK] and len(names) == 3 and names[0].startswith(".manifest.json.")
        assert names[0].endswith(".vtcsuite.tmp")
        killed_then_resumed(tmp_path, spec, reference, None)  # the rerun is not refused, and completes


class TestCommandLineErrors:
    def write_spec(self, tmp_path, **camera):
        cam = {"resolution_px": "[96, 96]", "fov_x_deg": "30.0", "aperture_radius_mm": "8.0",
               "focus_distance_mm": "200.0", **camera}
        body = "\n".join(f"{k} = {v}" for k, v in cam.items())
        p = tmp_path / "s.toml"
        p.write_text(f'name = "e"\n[camera]\n{body}\n[target]\ntextures = ["checker"]\n[trajectory]\n'
                     'start_mm = 900.0\nstop_mm = 500.0\nstep_mm = 200.0\nspeed_mm_s = 10.0\n'
                     '[render]\nrenderer = "reference"\n')
        return p

    @pytest.fixture
    def existing(self, tmp_path):
        out = tmp_path / "existing"
        assert main(["render", str(self.write_spec(tmp_path)), "--out", str(out), "--quiet"]) == 0
        return out

    @pytest.mark.parametrize("camera,args,message", [
        ({"zoom": "3"}, [], "unknown key camera.zoom = 3"),
        ({"focus_distance_mm": "0.0"}, [], "camera.focus_distance_mm must be > 0, got 0.0"),
        ({"aperture_radius_mm": "-1.0"}, [], "camera.aperture_radius_mm must be > 0, got -1.0"),
        ({}, ["--spp", "0"], "argument --spp: must be a positive integer, got '0'"),
        ({}, ["--resolution", "16"], "too small for the IQM"),
        ({}, ["--textures", "nope.png"], "texture 'nope.png' is neither a library texture"),
        ({}, ["--step-mm", "-5"], "argument --step-mm: must be a finite number > 0, got '-5'"),
        ({"focus_distance_mm": "950.0"}, [], "trajectory.start_mm = 900.0 must be > camera.focus_distance_mm"),
        ({"aperture_radius_mm": "3.0"}, [], "holds a dataset made from a different spec"),
    ])
    def test_exit_2_and_existing_dataset_untouched(self, tmp_path, existing, capsys, camera, args, message):
        before = snapshot(existing)
        spec_path = self.write_spec(tmp_path / "x" if (tmp_path / "x").mkdir() is None else tmp_path, **camera)
        assert main(["render", str(spec_path), "--out", str(existing), "--quiet", *args]) == 2
        assert message in capsys.readouterr().err
        assert snapshot(existing) == before

    def test_overwrite_flag_replaces(self, tmp_path, existing):
        p = self.write_spec(tmp_path / "y" if (tmp_path / "y").mkdir() is None else tmp_path, aperture_radius_mm="3.0")
        assert main(["render", str(p), "--out", str(existing), "--quiet", "--overwrite"]) == 0
        assert open_dataset(existing).spec.aperture_radius_mm == 3.0

    def test_verify_missing_frames_exit_1(self, tmp_path, existing, capsys):
        next((existing / "frames").rglob("*.exr")).unlink()
        assert main(["verify", str(existing)]) == EXIT_DAMAGED
        assert "missing  frames/checker/" in capsys.readouterr().out

    def test_verify_not_a_dataset_exit_2(self, tmp_path):
        assert main(["verify", str(tmp_path)]) == 2
