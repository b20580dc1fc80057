"""Renderers and datasets at small sizes: thin-lens geometry, Mitsuba against the reference,
atomic/resumable writing, verification, and bad input (exit 2, nothing damaged)."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import FRAME_ATTRIBUTES, open_dataset, read_exr, sha256_file
from vtcsuite.render.job import render_dataset
from vtcsuite.render.reference import disc_kernel, render_reference, tent_weights
from vtcsuite.scenes.textures import load_texture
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
        np.testing.assert_array_equal(imgs[2], render_reference(s, load_texture("noise_b100"), 500.0))
        m = json.loads((out / "manifest.json").read_text())
        assert m["spec"] == s.data and len(m["frames"]) == 8
        assert main(["verify", str(out)]) == 0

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
        assert main(["verify", str(out)]) == 1
        assert "corrupt  frames/checker/" in capsys.readouterr().out
        assert render_dataset(s, out, progress=False)["rendered"] == 1
        assert main(["verify", str(out)]) == 0

    def test_unreadable_exr_error(self, tmp_path):
        p = tmp_path / "x.exr"
        p.write_bytes(b"not an exr at all")
        with pytest.raises(ValueError, match="not a readable EXR"):
            read_exr(p)

    @pytest.mark.mitsuba
    def test_sigkill_mid_run_then_resume_completes(self, tmp_path, mitsuba_variant):
        spec_path = tmp_path / "s.toml"
        spec_path.write_text(
            'name = "kill"\n[camera]\nresolution_px = [96, 96]\nfov_x_deg = 30.0\naperture_radius_mm = 8.0\n'
            'focus_distance_mm = 200.0\n[target]\ntextures = ["noise_b100"]\n[trajectory]\nstart_mm = 900.0\n'
            'stop_mm = 220.0\nstep_mm = 40.0\nspeed_mm_s = 10.0\n[render]\nspp = 512\n')
        out = tmp_path / "ds"
        cmd = [sys.executable, "-m", "vtcsuite", "render", str(spec_path), "--out", str(out), "--quiet"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            try:
                if len(json.loads((out / "manifest.json").read_text())["frames"]) >= 2:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        assert proc.poll() is None, "the render finished or failed before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        n_before = len(json.loads((out / "manifest.json").read_text())["frames"])
        assert 2 <= n_before < 18
        assert subprocess.run(cmd, capture_output=True).returncode == 0
        ds = open_dataset(out)
        assert ds.verify() == ([], [])
        files = sorted((out / "frames" / "noise_b100").glob("*"))
        assert len(files) == 18 and all(f.suffix == ".exr" for f in files)  # no temporaries, no duplicates
        # bit-identical pixels to an uninterrupted run of the same spec and seed (the job renders
        # with single-threaded Dr.Jit workers; multi-threaded accumulation would differ by ulps)
        out2 = tmp_path / "ds2"
        assert subprocess.run(cmd[:-3] + ["--out", str(out2), "--quiet"], capture_output=True).returncode == 0
        for f in files[:5] + files[-2:]:
            np.testing.assert_array_equal(read_exr(f)[0], read_exr(out2 / f.relative_to(out))[0])
        ch, attrs = read_exr(files[0], channels=("Y", "Y_a", "Y_b"))
        assert attrs["spp"] == 512 and attrs["split_halves"] == 1  # two independent 256-spp halves
        np.testing.assert_allclose(ch["Y"], 0.5 * (ch["Y_a"] + ch["Y_b"]), rtol=1e-6)
        assert not np.array_equal(ch["Y_a"], ch["Y_b"])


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
        assert main(["verify", str(existing)]) == 1
        assert "missing  frames/checker/" in capsys.readouterr().out

    def test_verify_not_a_dataset_exit_2(self, tmp_path):
        assert main(["verify", str(tmp_path)]) == 2
