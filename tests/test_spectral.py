"""The band-limited spectral predictor of the IQM (:mod:`vtcsuite.analysis.spectral`), where it must be exact."""

import copy

import numpy as np
import pytest
from scipy import stats

from vtcsuite.analysis import spectral as S
from vtcsuite.analysis.iqm import iqm
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import load_spec, parse_spec
from vtcsuite.scenes.textures import power_law_noise


class TestTransferFunctions:
    def test_disc_transfer_against_the_fft_of_a_sampled_disc(self):
        """A disc of radius 40 samples, each sample weighted by the disc's area in it (8 x 8
        supersampling), on a 1024^2 periodic grid: its DFT is ``H_disc(rho) sinc(rho_x) sinc(rho_y)``
        (area weighting = disc convolved with the sample box) up to aliasing, which at radius 40 is
        below 1e-4 for rho <= 0.05 cycles/sample (x = 2 pi sigma rho <= 12.6, past three zeros)."""
        n, sigma, ss = 1024, 40.0, 8
        sub = (np.arange(ss) + 0.5) / ss - 0.5
        c = np.arange(-48, 49)
        xs = (c[:, None] + sub[None, :]).ravel()
        inside = (xs[:, None] ** 2 + xs[None, :] ** 2) <= sigma**2
        k = inside.reshape(c.size, ss, c.size, ss).mean(axis=(1, 3))
        grid = np.zeros((n, n))
        grid[np.ix_(c % n, c % n)] = k
        F = np.fft.fft2(grid).real / k.sum()
        f = np.fft.fftfreq(n)
        for ky, kx in [(0, j) for j in range(0, 52, 3)] + [(j, j) for j in range(0, 37, 3)] + [(7, 30), (41, 11)]:
            want = S.disc_transfer(np.hypot(f[kx], f[ky]), sigma) * np.sinc(f[kx]) * np.sinc(f[ky])
            assert F[ky, kx] == pytest.approx(want, abs=1e-4), (ky, kx)

    def test_disc_transfer_values(self):
        assert S.disc_transfer(0.0, 5.0) == 1.0
        assert S.disc_transfer(1.0, 0.0) == 1.0  # no blur
        # first zero of J1 at 3.8317: rho = 3.8317 / (2 pi sigma)
        assert S.disc_transfer(3.831705970 / (2 * np.pi * 3.0), 3.0) == pytest.approx(0.0, abs=1e-9)
        assert S.bilinear_transfer(1.0) == pytest.approx(0.0, abs=1e-15)
        assert S.box_transfer(0.5) == pytest.approx(2 / np.pi)


class TestDifferenceVariance:
    def test_equals_the_mean_square_difference_over_a_period(self):
        """Wiener-Khinchin, exactly: a periodic 128 x 96 field, its own FFT as the components,
        ``V(p, q)`` against ``mean((f - roll(f, (q, p)))^2)`` over the whole period."""
        rng = np.random.default_rng(3)
        f = rng.standard_normal((96, 128))
        f = np.real(np.fft.ifft2(np.fft.fft2(f) * np.exp(-np.hypot(*np.meshgrid(np.fft.fftfreq(128),
                                                                             np.fft.fftfreq(96))) * 8)))
        sp = S.texture_spectrum(f, rel_width=None)
        assert sp.power.sum() == pytest.approx(f.var(), rel=1e-12)
        V = S.difference_variance(sp.nu_x, sp.nu_y, sp.power, Lc=5, Lr=4)
        for q in range(-4, 5):
            for p in range(-5, 6):
                brute = np.mean((f - np.roll(f, (-q, -p), axis=(0, 1))) ** 2)  # f(x) - f(x + d)
                assert V[q + 4, p + 5] == pytest.approx(brute, rel=1e-10, abs=1e-14), (p, q)

    def test_mean_absolute_difference_of_a_gaussian_field(self):
        """``E|D| = sqrt(2/pi) sqrt(V)`` against the brute-force mean |D| of white Gaussian noise
        (256^2, periodic). Tolerance derived: D(x) = f(x) - f(x + d) is correlated only with
        D(x +- d) (correlation -1/2), so Var(mean |D|) = (Var|D| + 2 Cov(|D(x)|, |D(x+d)|)) / N with
        Var|D| = (1 - 2/pi) s^2 and, for Gaussians of correlation r, Cov(|X|, |Y|) =
        (2/pi) s^2 (r arcsin r + sqrt(1 - r^2) - 1): a relative standard error of 0.909 / sqrt(N)
        = 0.36 %; the test allows 4 standard errors (one offset of 99 beyond 4 sigma: p ~ 6e-3)."""
        n = 256
        f = np.random.default_rng(11).standard_normal((n, n))
        sp = S.texture_spectrum(f, rel_width=None)
        V = S.difference_variance(sp.nu_x, sp.nu_y, sp.power, Lc=5, Lr=4)
        r = -0.5
        var_rel = ((1 - 2 / np.pi) + 2 * (2 / np.pi) * (r * np.arcsin(r) + np.sqrt(1 - r * r) - 1)) / (2 / np.pi)
        tol = 4 * np.sqrt(var_rel / f.size)
        assert np.sqrt(var_rel) == pytest.approx(0.909, abs=1e-3)
        for q, p in [(0, 1), (1, 0), (2, 3), (-4, 5), (3, -2)]:
            brute = np.mean(np.abs(f - np.roll(f, (-q, -p), axis=(0, 1))))
            pred = S.GAUSSIAN_MAD_FACTOR * np.sqrt(V[q + 4, p + 5])
            assert brute / pred - 1 == pytest.approx(0.0, abs=tol), (p, q)


def _spec(textures=("noise_b100",)):
    d = copy.deepcopy(load_spec("paper").data)
    d["camera"]["resolution_px"] = [96, 96]
    d["camera"]["aperture_radius_mm"] = 16.0  # blur 4.8 px at 300 mm, 11.1 px at 900 mm
    d["trajectory"].update(start_mm=900.0, stop_mm=300.0, step_mm=300.0)
    d["render"]["renderer"] = "reference"
    d["target"]["textures"] = list(textures)
    return parse_spec(d)


def _camera(spec):
    q = spec.data["iqm"]
    return {"focal_length_px": spec.focal_length_px, "texel_mm": spec.texel["texel_mm"],
                "aperture_radius_mm": spec.aperture_radius_mm, "focus_distance_mm": spec.focus_distance_mm,
                "Lc": q["Lc"], "Lr": q["Lr"], "radiance": float(spec.data["target"]["radiance"])}


class TestAgainstTheReferenceRenderer:
    SEEDS = tuple(range(1, 9))

    @pytest.mark.parametrize("beta", [0.5, 1.0, 1.5])
    def test_gaussian_power_law_textures(self, beta):
        """Rendered 1/f^beta Gaussian tiles (512^2, 8 seeds) at 900, 600 and 300 mm (96 px,
        noise-free reference renderer) against the prediction from each tile's own spectrum.

        Tolerance, derived. The prediction is the average over the whole tile; the IQM is measured
        over the window the camera sees (86 x 86 px), which covers the tile's period at 900 mm
        (6 texels per px) but only 75 % and 38 % of its side at 600 and 300 mm: the window
        samples a correlated field, and with a 1/f^beta spectrum the difference images keep power
        down to the window's scale. That sampling error is a random variable over realisations
        (seeds) with mean zero if the predictor is right; its size is estimated from the seeds
        themselves: the relative errors e_s = measured/predicted - 1 of the S = 8 seeds give
        mean(e) and its standard error sd(e)/sqrt(S). The test is Student's t at 99.9 %
        (t = 5.41 with 7 degrees of freedom) on the mean, plus the predictor's own model error
        (log-polar binning and alias truncation, each below 1e-3, measured in the tests below):
        |mean(e)| <= t sd(e) / sqrt(S) + 2e-3. Measured: sd(e) is 1-3 % at 900 mm and 4-14 % at
        600 and 300 mm, so the test is sharpest where the window sees the whole tile. Each seed
        also has to lie within 5 sd of the mean (no outlier hidden in the average).
        """
        spec = _spec()
        cam = _camera(spec)
        q = spec.data["iqm"]
        R = np.array(spec.distances_mm)
        errs = []
        for seed in self.SEEDS:
            tex = power_law_noise(beta, seed=seed, n=512)
            pred = S.predict_iqm(S.texture_spectrum(tex), R, **cam)
            meas = np.array([iqm(render_reference(spec, tex, r), Lc=q["Lc"], Lr=q["Lr"], window=q["window_fraction"])
                             for r in R])
            errs.append(meas / pred - 1)
        e = np.array(errs)  # (seeds, distances)
        mean, sd = e.mean(axis=0), e.std(axis=0, ddof=1)
        t = stats.t.ppf(0.9995, len(self.SEEDS) - 1)
        assert t == pytest.approx(5.41, abs=0.01)
        tol = t * sd / np.sqrt(len(self.SEEDS)) + 2e-3
        assert np.all(np.abs(mean) <= tol), (beta, mean, sd, tol)
        assert np.all(np.abs(e - mean) <= 5 * sd + 1e-12), (beta, e)
        assert sd[0] < 0.05  # the window sees the whole tile at 900 mm: the comparison is sharp there


@pytest.fixture(scope="module")
def tile():
    return power_law_noise(1.0, seed=5, n=512)


class TestModelAccuracy:
    def test_binning_against_the_unbinned_sum(self, tile):
        cam = _camera(_spec())
        R = np.array([220.0, 300.0, 500.0, 900.0])
        exact = S.predict_iqm(S.texture_spectrum(tile, rel_width=None), R, **cam)
        binned = S.predict_iqm(S.texture_spectrum(tile), R, **cam)
        assert np.max(np.abs(binned / exact - 1)) < 1e-3

    def test_radiance_scales_and_offsets_order(self, tile):
        sp = S.texture_spectrum(tile, rel_width=None)  # unbinned: log-polar cells are not transpose-symmetric
        cam = _camera(_spec())
        one = S.predict_iqm(sp, 600.0, **cam)
        assert S.predict_iqm(sp, 600.0, **{**cam, "radiance": 3.0}) == pytest.approx(3 * one, rel=1e-12)
        # transposing the tile and swapping Lc and Lr gives the same IQM (as for iqm itself)
        tsp = S.texture_spectrum(np.ascontiguousarray(tile.T), rel_width=None)
        sw = {**cam, "Lc": cam["Lr"], "Lr": cam["Lc"]}
        assert S.predict_iqm(tsp, 600.0, **sw) == pytest.approx(one, rel=1e-9)

    def test_models_agree_where_the_pixel_box_does_not_matter(self, tile):
        """The reference renderer (method 2: sub-pixel box, exact disc on a 2x grid, box average) is the
        thin lens up to the fold of components above 1 cycle/px, which the bilinear texels and the
        pixel box leave with almost no power at this magnification: equal to 1e-5. Method 1's second
        pixel box (``reference_v1``) changes the IQM by about the box's effect on the blurred image:
        under 1 % at 11 px of blur, and lowers it at 2 px."""
        sp = S.texture_spectrum(tile)
        cam = _camera(_spec())
        R = np.array([900.0, 230.0])
        ref = S.predict_iqm(sp, R, **cam, model="reference")
        thin = S.predict_iqm(sp, R, **cam, model="thin_lens")
        v1 = S.predict_iqm(sp, R, **cam, model="reference_v1")
        np.testing.assert_allclose(ref, thin, rtol=1e-5)  # measured 1.9e-6 at 900 mm, 6 texels per px
        assert abs(v1[0] / thin[0] - 1) < 0.01
        assert v1[1] < thin[1] * 0.99  # an extra low-pass filter lowers the IQM

    def test_reference_model_folds_like_the_subpixel_grid(self):
        """A component above the 2x grid's band (rho_x = 1.3 cycles/px) meets the disc at its fold
        (1.3 - 2 = -0.7 cycles/px), the pixel box at 1.3: against the closed form."""
        sp = S.TextureSpectrum(np.array([0.26]), np.array([0.0]), np.array([1.0]), 1.0, (8, 8), True)
        rx, ry, w = S.image_components(sp, texels_per_px=5.0, sigma_px=1.5, model="reference")
        assert rx[0] == pytest.approx(1.3)
        want = (np.sinc(0.26) ** 2 * np.sinc(1.3) * S.disc_transfer(np.array([0.7]), 1.5)[0]) ** 2
        assert w[0] == pytest.approx(want, rel=1e-12)
        _, _, w_thin = S.image_components(sp, texels_per_px=5.0, sigma_px=1.5, model="thin_lens")
        assert w_thin[0] != pytest.approx(w[0], rel=1e-3)

    def test_path_ratio_is_minus_the_local_exponent(self, tile):
        """(dIQM/dt)/IQM / VTC = -d ln IQM / d ln sigma along any path (VTC = -R_dot d ln sigma/dR),
        and the central difference agrees with a finite difference of the prediction itself."""
        sp = S.texture_spectrum(tile)
        cam = _camera(_spec())
        R = np.linspace(900.0, 250.0, 14)
        Rd = -10.0 - 0.02 * (900.0 - R)  # an accelerating approach
        out = S.predict_path(sp, R, Rd, **cam, eval_range_mm=(300.0, 850.0))
        np.testing.assert_allclose(out["ratio"], -out["exponent_local"], rtol=1e-9)
        h = 0.1  # truncation error ~ h^2: 2e-5 relative here
        fd = (np.log(S.predict_iqm(sp, R + h, **cam)) - np.log(S.predict_iqm(sp, R - h, **cam))) / (2 * h)
        np.testing.assert_allclose(out["dlnI_dR"], fd, rtol=1e-4)
        sel = (R >= 300.0) & (R <= 850.0)
        want = np.polyfit(np.log(out["sigma_px"][sel]), np.log(out["iqm"][sel]), 1)[0]
        assert out["exponent_fit"] == pytest.approx(want, rel=1e-12)
        assert out["ratio_median"] == pytest.approx(np.median(out["ratio"][sel]))


class TestErrors:
    def test_bad_inputs_name_the_value(self):
        with pytest.raises(ValueError, match="shape"):
            S.texture_spectrum(np.zeros(5))
        with pytest.raises(ValueError, match="rel_width=2"):
            S.texture_spectrum(np.ones((4, 4)), rel_width=2)
        sp = S.texture_spectrum(np.random.default_rng(0).random((16, 16)))
        with pytest.raises(ValueError, match="model='mitsuba'"):
            S.image_components(sp, texels_per_px=2.0, sigma_px=1.0, model="mitsuba")
        with pytest.raises(ValueError, match="Lc=-1"):
            S.difference_variance([0.1], [0.1], [1.0], Lc=-1)
        with pytest.raises(ValueError, match="texel_mm=0"):
            S.predict_iqm(sp, 500.0, focal_length_px=100.0, texel_mm=0.0, aperture_radius_mm=1.0, focus_distance_mm=200.0)


class TestPredictorExperiment:
    """The experiment's compute on a synthetic reference analysis whose IQM series are made from the
    prediction itself (texture a) and the prediction times sigma^-0.5 (texture b)."""

    def test_compute_format_figures(self, tile, tmp_path):
        from types import SimpleNamespace

        from vtcsuite.experiments import predictor as PR

        spec = _spec().with_overrides({"trajectory.step_mm": 100.0})
        kin = spec.kinematics()
        R = np.array([k[1] for k in kin])
        Rd = np.array([k[2] for k in kin])
        sigma = np.array([spec.blur_radius_px(r) for r in R])
        cam = _camera(spec)
        pred = S.predict_path(S.texture_spectrum(tile), R, Rd, **cam)["iqm"]
        ev = [400.0, 800.0]

        def entry(iqm_values):
            return {"beta": 1.0, "range_mm": R, "range_rate_mm_s": Rd, "blur_radius_px": sigma, "iqm": iqm_values,
                    "metrics": {"vtc_ratio_median": 0.9}}

        analyses = {"reference": {"config": {"eval_range_mm": ev, "renderer": "reference"},
                                  "textures": {"a": entry(pred), "b": entry(pred * sigma**-0.5)}}}
        ctx = SimpleNamespace(reference=spec)
        r = PR.compute(analyses, ctx, {}, load=lambda name: tile)
        a, b = r["textures"]["a"], r["textures"]["b"]
        sel = (R >= ev[0]) & (R <= ev[1])
        want = np.polyfit(np.log(sigma[sel]), np.log(pred[sel]), 1)[0]
        assert a["exponent_measured"] == pytest.approx(want, rel=1e-9)
        assert a["exponent_predicted"] == pytest.approx(want, rel=1e-9) and a["explained"]
        assert b["exponent_measured"] == pytest.approx(want - 0.5, rel=1e-9)
        assert b["exponent_diff"] == pytest.approx(0.5, rel=1e-9) and not b["explained"]
        assert a["iqm_rel_err_median"] == pytest.approx(0.0, abs=1e-12)
        assert a["ratio_measured_median"] == 0.9 and a["family"] == "file"
        assert PR.needs(ctx) == []
        assert set(PR.metrics(r)["textures"]["a"]) >= {"exponent_predicted", "exponent_measured", "explained"}
        blocks = PR.format(r, ctx)
        text = "\n".join(x if isinstance(x, str) else "\n".join(x.to_markdown()) for x in blocks)
        assert "Explained (1 of 2): a" in text and "Not explained: b" in text
        (path,) = PR.figures(r, ctx, tmp_path)
        assert path == tmp_path / "figures" / "predictor.png" and path.stat().st_size > 10_000
