"""Convergence-controlled rendering (``render.spp = "auto"``): the remaining-bias estimator on exact
power laws and on Gaussian noise of known variance (bias measured by brute force against the
noise-free IQM), the round loop, the spec's checks, the integer path unchanged, verify and analyze."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from vtcsuite.analysis.convergence import (
    CONSERVATIVE_EXPONENT,
    budget_iqms,
    budget_ratio,
    iqm_budget_fit,
    remaining_bias,
)
from vtcsuite.analysis.iqm import iqm
from vtcsuite.analysis.pipeline import debiased_iqm
from vtcsuite.errors import SpecError
from vtcsuite.render.convergence import render_until_converged, round_seeds
from vtcsuite.scenes.scene import parse_scene_spec
from vtcsuite.scenes.spec import AUTO_SPP_DEFAULTS, parse_spec

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "name": "auto",
    "camera": {"resolution_px": [48, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b150", "grass"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 700.0, "step_mm": 200.0, "speed_mm_s": 100.0},
    "render": {"spp": "auto", "seed": 3, "spp_round": 16},
    "iqm": {"window_fraction": 0.75},
}


def spec_with(**render):
    d = json.loads(json.dumps(BASE))
    d["render"].update(render)
    d["render"] = {k: v for k, v in d["render"].items() if v is not None}
    return parse_spec(d, source="auto.toml")


# -- the estimator ----------------------------------------------------------------------------------
class TestBudgetFit:
    @pytest.mark.parametrize("p", [0.5, 0.8, 1.0, 1.5])
    @pytest.mark.parametrize("k", [2, 5])
    def test_exact_power_law_is_recovered(self, p, k):
        I_inf, c, n = 0.2, 0.3, 2 * k * 32
        law = lambda m: I_inf + c * m ** (-p)
        fit = iqm_budget_fit(law(n / (2 * k)), law(n / 2), law(n), k=k)
        assert fit.exponent_source == "fit"
        assert fit.exponent == pytest.approx(p, abs=1e-9)
        assert fit.iqm_limit == pytest.approx(I_inf, rel=1e-9)
        # D = 2 I(n) - I(n/2), evaluated on the law itself
        assert remaining_bias(fit) == pytest.approx((2 * law(n) - law(n / 2)) / I_inf - 1, rel=1e-7, abs=1e-12)

    def test_p1_reduces_to_the_halves_estimator(self):
        # with p = 1 the raw bias c n^-p is (IQM(A) + IQM(B))/2 - IQM(Y), and D has none left
        I_half, I_full = 0.25, 0.23
        fit = iqm_budget_fit(I_half + 2 * (I_half - I_full), I_half, I_full)  # ratio 2 = 2^1
        assert fit.exponent == pytest.approx(1.0, abs=1e-12)
        assert fit.bias_full == pytest.approx(I_half - I_full, rel=1e-12)
        assert remaining_bias(fit) == pytest.approx(0.0, abs=1e-12)
        assert fit.iqm_limit == pytest.approx(float(debiased_iqm(I_full, I_half, I_half)), rel=1e-12)

    def test_budget_ratio_increases_with_p(self):
        p = np.linspace(0.25, 2.0, 200)
        for k in (2, 3, 8, 64):
            assert np.all(np.diff(budget_ratio(p, k)) > 0)
        assert budget_ratio(0.7, 2) == pytest.approx(2 ** 0.7)

    @pytest.mark.parametrize("low, half, full, se, why", [
        (0.30, 0.29, 0.295, 0.0, "not positive"),     # I(n/2) < I(n): noise
        (0.29, 0.30, 0.28, 0.0, "not positive"),
        (0.3001, 0.3000, 0.2999, 0.001, "noise"),      # differences below twice the standard error
    ])
    def test_undetermined_exponent_is_the_conservative_one(self, low, half, full, se, why):
        fit = iqm_budget_fit(low, half, full, iqm_low_se=se)
        assert fit.exponent == CONSERVATIVE_EXPONENT and why in fit.exponent_source
        # the largest remaining bias of D over p in [0.5, 2]: (2 - sqrt 2)/(sqrt 2 - 1) = sqrt 2 times I(n/2) - I(n)
        assert remaining_bias(fit) == pytest.approx(math.sqrt(2) * (half - full) / fit.iqm_limit, rel=1e-12)

    @pytest.mark.parametrize("I_inf, finite", [(-1e-4, False), (-0.002, False), (0.002, True)])
    def test_a_fit_whose_noise_term_is_all_of_the_iqm_has_no_finite_bound(self, I_inf, finite):
        """I_inf <= 0: the budgets are all noise (I(m) = c m^-1/2 and below); the bias relative to the signal's
        IQM is unbounded. It used to be taken relative to I(n) (the noise's IQM), which at paper scale said
        64 % where D was 1175 % too large (weave at 600 mm, 2 x 64 spp)."""
        law = lambda m: I_inf + 0.1 * m ** -0.5  # noqa: E731
        n = 128
        fit = iqm_budget_fit(law(n / 4), law(n / 2), law(n))
        assert fit.exponent == pytest.approx(0.5, abs=1e-9) and fit.iqm_limit == pytest.approx(I_inf, abs=1e-12)
        e = remaining_bias(fit)
        if finite:
            assert e == pytest.approx(0.1 * n ** -0.5 * (2 - math.sqrt(2)) / I_inf, rel=1e-6)
        else:
            assert e == math.inf

    def test_constant_image_has_no_bias_and_bad_input_is_refused(self):
        assert remaining_bias(iqm_budget_fit(0.0, 0.0, 0.0)) == 0.0
        with pytest.raises(ValueError, match=re.escape("k must be an integer >= 2 (three distinct budgets), got k=1")):
            iqm_budget_fit(0.3, 0.2, 0.1, k=1)
        with pytest.raises(ValueError, match="finite"):
            iqm_budget_fit(float("nan"), 0.2, 0.1)
        with pytest.raises(ValueError, match=r"got shape \(3,\)"):
            budget_iqms([0.1, 0.2, 0.3], 0.1, 0.1, 0.1)


# -- Gaussian noise of known variance: the estimate against brute force --------------------------------
def synthetic_frame(blur_px, contrast=0.1, n=64):
    rng = np.random.default_rng(7)
    x = gaussian_filter(rng.random((n, n)), blur_px, mode="wrap")
    return (x - x.mean()) / x.std() * contrast + 0.5


def noisy_render_fn(X, sigma):
    """``render_fn(seed)``: the noise-free ``X`` plus Gaussian noise of standard deviation ``sigma``."""
    return lambda seed: X + np.random.default_rng(seed).normal(0.0, sigma, X.shape)


class TestAgainstBruteForce:
    """One frame's estimate against the bias of D measured over 24 independent frames."""

    @pytest.mark.parametrize("blur_px, sigma, ratio_max", [
        (0.5, 0.05, None),  # sharp: differences >> noise, p ~ 1, D unbiased to the noise
        (3.0, 0.1, 4.0),    # mixed regime: D keeps about 3 %, estimated about 8 %
        (8.0, 0.05, 4.0),   # heavily blurred, noise-dominated: D keeps about 4 %, estimated about 10 %
    ])
    def test_estimate_bounds_the_measured_bias(self, blur_px, sigma, ratio_max):
        X = synthetic_frame(blur_px)
        w = {"Lc": 5, "Lr": 4, "window": 0.75}
        spec = spec_with(spp_max=16 * 8, target_iqm_bias=1e-9)  # 4 rounds, never converged: one fixed budget
        I0 = iqm(X, **w)
        D, est = [], []
        for rep in range(24):
            A, B, info = render_until_converged(spec, None, 900.0, texture_name=f"rep{rep}", index=0, variant="none",
                                                render_fn=noisy_render_fn(X, sigma))
            assert info["rounds"] == 4 and info["spp"] == 128 and not info["converged"]
            Y = 0.5 * (A + B)
            D.append(float(debiased_iqm(iqm(Y, **w), iqm(A, **w), iqm(B, **w))))
            est.append(info["iqm_bias_estimate"])
        measured, se = np.mean(D) / I0 - 1, np.std(D, ddof=1) / math.sqrt(len(D)) / I0
        e = float(np.mean(est))
        assert e >= measured - 3 * se, (e, measured, se)  # a bound...
        if ratio_max is None:
            assert abs(e - measured) < 3 * se + 3 * np.std(est) / math.sqrt(len(est)), (e, measured, se)
        else:  # ...that is not vacuous: it stays within a small factor of the truth
            assert measured > 10 * se and e <= ratio_max * measured, (e, measured, se)

    def test_loop_stops_at_target_or_ceiling(self):
        X = synthetic_frame(3.0)
        fn = noisy_render_fn(X, 0.05)
        conv = render_until_converged(spec_with(target_iqm_bias=0.05, spp_max=4096), None, 900.0, texture_name="t",
                                      index=0, variant="none", render_fn=fn)[2]
        assert conv["converged"] and abs(conv["iqm_bias_estimate"]) < 0.05
        assert all(abs(h["estimate"]) >= 0.05 for h in conv["history"][:-1])  # it stopped at the first check below
        flagged = render_until_converged(spec_with(target_iqm_bias=1e-6, spp_max=200), None, 900.0, texture_name="t",
                                         index=0, variant="none", render_fn=fn)[2]
        # checks every two rounds of 2 x 16 spp: 64, 128 (the next, 192, would still fit; 256 would not)
        assert not flagged["converged"] and [h["spp"] for h in flagged["history"]] == [64, 128, 192]
        assert flagged["rounds"] == 6 and flagged["spp"] == 192


def test_a_frame_the_fit_projects_far_beyond_the_cap_stops_at_its_second_check():
    """spp_stop_factor: a noise-dominated frame whose budget fit projects more than factor x spp_max samples to
    reach the target stops, flagged ('projected'), at its second check; the same frame without the factor
    renders to the cap; a frame that converges is untouched; the projection is spp (|e| / target)^(1/p)."""
    X = synthetic_frame(8.0)
    fn = noisy_render_fn(X, 0.05)
    kw = dict(texture_name="t", index=0, variant="none", render_fn=fn)
    full = render_until_converged(spec_with(target_iqm_bias=1e-4, spp_max=1024), None, 900.0, **kw)[2]
    stop = render_until_converged(spec_with(target_iqm_bias=1e-4, spp_max=1024, spp_stop_factor=4.0), None, 900.0,
                                  **kw)[2]
    assert full["spp"] == 1024 and full["stopped"] == "spp_max" and not full["converged"]
    assert stop["stopped"] == "projected" and stop["spp"] == 128 and not stop["converged"]
    h = stop["history"][-1]
    assert h["projected_spp"] == pytest.approx(128 * (abs(h["estimate"]) / 1e-4) ** (1 / h["exponent"]))
    assert h["projected_spp"] > 4 * 1024 and stop["history"][0]["spp"] == 64  # not at the first check
    # the rounds rendered are the same rounds: the stopped frame is the full one's first 128 spp
    assert [x["iqm_full"] for x in stop["history"]] == [x["iqm_full"] for x in full["history"][:2]]
    easy = render_until_converged(spec_with(target_iqm_bias=0.05, spp_max=4096, spp_stop_factor=4.0), None, 900.0,
                                  texture_name="t", index=0, variant="none", render_fn=noisy_render_fn(synthetic_frame(3.0), 0.05))[2]
    assert easy["converged"] and easy["stopped"] == "converged"


def test_round_seeds_are_deterministic_and_distinct():
    seeds = [s for k in range(50) for s in round_seeds(3, "grass", 7, k)]
    assert len(set(seeds)) == len(seeds) and all(0 <= s < 2**31 for s in seeds)
    assert round_seeds(3, "grass", 7, 4) == round_seeds(3, "grass", 7, 4) != round_seeds(3, "grass", 8, 4)


# -- the spec ---------------------------------------------------------------------------------------
class TestSpec:
    def test_defaults_resolved_but_not_stored(self):
        s = spec_with(spp_round=None)
        assert s.data["render"]["spp"] == "auto" and "target_iqm_bias" not in s.data["render"]
        r = s.render
        assert (r.target_iqm_bias_resolved, r.spp_max_resolved, r.spp_round_resolved) == (0.01, 4096, 16)

    @pytest.mark.parametrize("render, message", [
        ({"split_halves": False}, "render.split_halves = false must be true"),
        ({"renderer": "reference"}, "render.renderer = 'reference' must be 'mitsuba'"),
        ({"spp": 64, "target_iqm_bias": 0.02}, "render.target_iqm_bias = 0.02 applies to render.spp = 'auto' only"),
        ({"spp": 64, "spp_round": None, "spp_max": 512}, "render.spp_max = 512 applies to render.spp = 'auto'"),
        ({"spp_max": 48}, "render.spp_max = 48 is below two rounds of two render.spp_round = 16 images (64 spp)"),
        ({"target_iqm_bias": 0.0}, "render.target_iqm_bias must be in (0, 1), got 0.0"),
        ({"target_iqm_bias": 1.5}, "render.target_iqm_bias must be in (0, 1), got 1.5"),
        ({"spp_round": 0}, "render.spp_round must be >= 1, got 0"),
        ({"spp": "Auto"}, "render.spp must be a positive integer or 'auto', got 'Auto'"),
        ({"spp": True}, "render.spp must be a positive integer or 'auto', got True"),
        ({"spp": 0}, "render.spp must be >= 1, got 0"),
    ])
    def test_errors_name_the_key_and_value(self, render, message):
        with pytest.raises(SpecError, match=re.escape(message)) as exc:
            spec_with(**render)
        assert str(exc.value).startswith("auto.toml")

    def test_scene_specs_take_auto(self):
        # scene specs converge every analysis window's debiased IQM (tests/test_scene_aif.py renders them);
        # the auto-only keys then take their defaults, as a defocus spec's do
        m = json.loads((ROOT / "reports/datasets/examples/slanted/manifest.json").read_text())
        raw = {**m["spec"], "render": {**m["spec"]["render"], "spp": "auto"}}
        spec = parse_scene_spec(raw, source="s.toml")
        assert spec.render.spp == "auto"
        assert spec.render.target_iqm_bias_resolved == AUTO_SPP_DEFAULTS["target_iqm_bias"]

    def test_integer_specs_keep_their_data_and_digest(self):
        # the render table of an integer spec holds exactly the keys it had before "auto" existed, so the
        # digests of existing datasets stand: the committed example datasets' recorded digests recompute
        from vtcsuite.scenes.spec import load_spec

        assert set(load_spec("paper").data["render"]) == {"renderer", "variant", "spp", "sampler", "seed",
                                                          "split_halves"}
        for name in ("slanted", "occlusion", "focal_stack"):
            m = json.loads((ROOT / f"reports/datasets/examples/{name}/manifest.json").read_text())
            assert parse_scene_spec(m["spec"], source=name).digest == m["spec_digest"], name


# -- Mitsuba: one tiny frame, the integer path, a dataset ----------------------------------------------
@pytest.mark.mitsuba
class TestMitsuba:
    def test_integer_path_is_the_two_seed_render(self, mitsuba_variant):
        """render_frame with an integer spp: the halves are render_mitsuba_seeds with the seeds of
        frame_seed(seed) and frame_seed(seed + 7919), spp/2 each, and Y their float32 mean (today's bytes)."""
        from vtcsuite.render.job import frame_seed, render_frame
        from vtcsuite.render.mitsuba_renderer import render_mitsuba_seeds
        from vtcsuite.scenes.textures import load_texture_image

        s = spec_with(spp=32, spp_round=None)
        (Y, h), a = render_frame(s, "grass", 1, variant=mitsuba_variant)
        seeds = [frame_seed(3, "grass", 1), frame_seed(3 + 7919, "grass", 1)]
        (ya, yb), _ = render_mitsuba_seeds(s, load_texture_image("grass"), 700.0, seeds=seeds, spp=16,
                                           variant=mitsuba_variant, tiling=s.texture_tiling("grass"),
                                           offset_mm=s.offset_mm)
        assert h["Y_a"].tobytes() == ya.tobytes() and h["Y_b"].tobytes() == yb.tobytes()
        assert Y.tobytes() == (0.5 * (ya + yb)).tobytes()
        assert a["spp_requested"] == 32 and a["seed"] == seeds[0]
        assert not {"converged", "iqm_bias_estimate", "target_iqm_bias", "rounds"} & set(a)

    def test_auto_frame_converges_or_is_flagged(self, mitsuba_variant):
        from vtcsuite.render.job import render_frame

        (Y, h), a = render_frame(spec_with(target_iqm_bias=0.05), "noise_b150", 0, variant=mitsuba_variant)
        assert a["converged"] == 1 and abs(a["iqm_bias_estimate"]) < 0.05 and a["spp_requested"] == "auto"
        assert a["spp"] == 2 * a["rounds"] * a["spp_round"] and a["rounds"] % 2 == 0
        assert Y.tobytes() == (0.5 * (h["Y_a"] + h["Y_b"])).tobytes()
        (Y2, _), a2 = render_frame(spec_with(target_iqm_bias=0.05), "noise_b150", 0, variant=mitsuba_variant)
        assert Y2.tobytes() == Y.tobytes() and a2 == a  # deterministic
        (_, _), f = render_frame(spec_with(target_iqm_bias=1e-6, spp_max=64), "grass", 0, variant=mitsuba_variant)
        assert f["converged"] == 0 and f["rounds"] == 2 and abs(f["iqm_bias_estimate"]) >= 1e-6

    def test_dataset_verifies_with_notes_and_analysis_counts(self, tmp_path, mitsuba_variant):
        from vtcsuite.analysis.pipeline import analyze_dataset
        from vtcsuite.datasets import verify_dataset
        from vtcsuite.render.job import render_dataset

        # one check at 64 spp, a target no frame reaches there: every frame is flagged, and the data valid
        s = spec_with(target_iqm_bias=1e-4, spp_max=64).with_overrides(textures=["grass"])
        render_dataset(s, tmp_path / "ds", progress=False, workers=1)
        r = verify_dataset(tmp_path / "ds")
        flagged = [e for e in json.loads((tmp_path / "ds/manifest.json").read_text())["frames"]
                   if e["attributes"]["converged"] == 0]
        assert r.clean and r.ok and len(r.notes) == len(flagged) >= 1, r.lines()
        assert all("did not converge" in n and "render.target_iqm_bias = 0.0001" in n for n in r.notes)
        assert ("note", r.notes[0]) in r.tagged()
        a = analyze_dataset(tmp_path / "ds", write=False)
        counts = {t: a["textures"][t]["n_unconverged"] for t in s.textures}
        want = {t: sum(1 for e in flagged if e["attributes"]["texture"] == t) for t in s.textures}
        assert counts == want and a["textures"]["grass"]["iqm_debiased"] is not None

    def test_benchmark_quick(self, mitsuba_variant):
        proc = subprocess.run([sys.executable, str(ROOT / "benchmarks/bench_convergence.py"), "--quick"], cwd=ROOT,
                              capture_output=True, text=True, timeout=300, check=False)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("| ") and "texture" not in ln]
        assert [r.split("|")[1].strip() for r in rows] == ["noise_b150", "grass"]
        assert re.search(r"\d/2 frames reached 1 % below the ceiling; the estimate bounds the measured bias in \d/2",
                         proc.stdout)


@pytest.mark.mitsuba
def test_default_round_count_is_kept_by_multijitter_and_a_power_of_two(mitsuba_variant):
    """The default ``spp_round`` stays on the sampler's fast path: multijitter keeps it (a square grid)
    and it is a power of two (Kensler's permutation cycle-walks for any other count); and the count the
    docs name as off that path, 512, really is rounded to a non-power of two by this Mitsuba."""
    from vtcsuite.render.mitsuba_renderer import set_variant
    from vtcsuite.scenes.spec import AUTO_SPP_DEFAULTS

    mi = set_variant(mitsuba_variant)

    def used(n):
        return int(mi.load_dict({"type": "multijitter", "sample_count": n}).sample_count())

    r = AUTO_SPP_DEFAULTS["spp_round"]
    assert used(r) == r and r & (r - 1) == 0
    u = used(512)
    assert u > 512 and u & (u - 1) != 0


def test_an_unresolved_frame_is_null_in_its_manifest_verifies_and_reads_back_as_inf(tmp_path, monkeypatch,
                                                                                    mitsuba_variant):
    """The whole path of a frame whose estimate is infinite (the noise hides the signal): the frame runs to the cap,
    flagged; its manifest stores null (strict JSON), the header inf, and verify matches the two; the analysis reads
    the estimate back as inf, never as a missing value (NaN would drop out of the report's nanmax bound).
    remaining_bias is forced to inf here, and the frames render in this process so that the patch applies."""
    import vtcsuite.render.convergence as conv
    import vtcsuite.render.job as job
    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.datasets import read_manifest, verify_dataset
    from vtcsuite.render.job import render_dataset
    from vtcsuite.scenes.spec import load_spec

    monkeypatch.setattr(job, "renders_in_process", lambda *a, **k: True)
    monkeypatch.setattr(conv, "remaining_bias", lambda fit: math.inf)
    spec = load_spec("paper").with_overrides({"render.spp": "auto", "render.spp_max": 64, "render.target_iqm_bias": 0.02,
                                              "iqm.window_fraction": 0.5},
                                             resolution=48, step_mm=230.0, textures=["noise_b100"])
    out = tmp_path / "ds"
    render_dataset(spec, out, progress=False)
    frames = read_manifest(out)["frames"]
    assert len(frames) >= 3
    assert all(f["attributes"]["iqm_bias_estimate"] is None and f["attributes"]["converged"] == 0
               and f["attributes"]["spp"] == 64 and f["attributes"]["renderer_method"] == "mitsuba/1+auto/2"
               for f in frames)
    assert read_manifest(out)["renderer_method"]["method"] == "mitsuba/1+auto/2"
    assert verify_dataset(out).clean
    est = analyze_dataset(out)["textures"]["noise_b100"]["iqm_bias_estimate"]
    assert est.shape == (len(frames),) and np.all(np.isposinf(est))


def test_auto_frames_record_the_convergence_rule_and_older_ones_read_stale():
    """``spp = "auto"`` frames carry the convergence rule's version (``+auto/2``): auto/1 frames (made before the
    rule treated a fitted noise-free IQM <= 0 as unresolved, whose estimates a report would quote as bounds) read
    stale through the dataset's check; fixed-spp and reference frames carry no such part."""
    from vtcsuite.datasets import dataset_stale_reason
    from vtcsuite.provenance import OPTION_METHODS, method_id, method_record, stale_reason

    v = OPTION_METHODS["auto"]["version"]
    assert v == 2 and method_id("mitsuba", auto=True) == "mitsuba/1+auto/2"
    assert method_id("mitsuba", kind="scene", auto=True) == "mitsuba/1+scene/2+auto/2"
    assert method_record("mitsuba", auto=True)["auto_method"]["version"] == 2
    assert "auto_method" not in method_record("mitsuba")
    assert stale_reason("mitsuba", "mitsuba/1+auto/2", auto=True) is None
    assert stale_reason("mitsuba", "mitsuba/1+scene/2+auto/2", kind="scene", auto=True) is None
    old = stale_reason("mitsuba", "mitsuba/1", auto=True)
    assert old.startswith('its spp = "auto" frames were made by auto/1') and "relative to the noise's own IQM" in old
    assert "auto/1" in stale_reason("mitsuba", "mitsuba/1+scene/2", kind="scene", auto=True)
    assert "upgrade" in stale_reason("mitsuba", "mitsuba/1+auto/3", auto=True)
    assert stale_reason("mitsuba", "mitsuba/1") is None  # a fixed-spp dataset: no part expected

    def manifest(spp, recorded):
        return {"format": 1, "spec": {"render": {"renderer": "mitsuba", "spp": spp}},
                "frames": [{"attributes": {"renderer_method": recorded}}]}

    assert dataset_stale_reason(manifest("auto", "mitsuba/1+auto/2")) is None
    why = dataset_stale_reason(manifest("auto", "mitsuba/1"))
    assert "auto/1" in why and why.endswith("re-renders it with mitsuba/1+auto/2")
    assert dataset_stale_reason(manifest(64, "mitsuba/1")) is None
