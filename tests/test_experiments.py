"""The main job's experiments: each ``compute`` on small synthetic analyses with hand-computed answers."""

import copy

import numpy as np
import pytest

from vtcsuite.reporting import ReportSection

from vtcsuite.experiments import paper as P
from vtcsuite.scenes.spec import load_spec, parse_spec

R = np.array([900.0, 700.0, 500.0, 300.0, 240.0])  # the last frame lies outside the evaluation range
EV = [250.0, 850.0]


def _entry(beta=1.0, iqm=None, vtc_scale=1.0, metrics=None, orders=None):
    iqm = np.ones_like(R) if iqm is None else np.asarray(iqm, float)
    vt = 1.0 / R
    m = {"vtc_ratio_median": 1.0, "vtc_ratio_median_abs_err": 0.1, "vtc_valid_range_mm": [300.0, 700.0],
         "hypothesis_ratio_median": 1.0, "vtc_ratio_p90_abs_err": 0.3}
    m.update(metrics or {})
    return {"beta": beta, "range_mm": R, "iqm": iqm, "iqm_raw": iqm, "iqm_debiased": iqm,
            "vtc_theory": vt, "vtc_measured": vtc_scale * vt, "metrics": m,
            "estimators": {f"order{n}": {"metrics": {"vtc_ratio_median_abs_err": v}} for n, v in (orders or {}).items()}}


def _analysis(textures):
    return {"config": {"eval_range_mm": EV, "valid_tol": 0.2}, "textures": textures}


@pytest.fixture(scope="module")
def ctx():
    return P.Context.make("paper", "quick")


class TestVerdict:
    c = P.PaperConfig()

    @pytest.mark.parametrize("err, vr, want", [
        (0.2, [300.0, 400.0], "holds"),       # both thresholds met exactly
        (0.2, [300.0, 399.0], "partly"),      # validity span 1 mm short
        (0.21, [300.0, 700.0], "partly"),
        (0.5, None, "partly"),
        (0.51, [300.0, 700.0], "fails"),
        (None, [300.0, 700.0], "fails"),
    ])
    def test_thresholds(self, err, vr, want):
        assert P.verdict(err, vr, self.c) == want

    def test_thresholds_are_configuration(self):
        assert P.verdict(0.3, [300.0, 400.0], P.PaperConfig(hold_max_err=0.3)) == "holds"


def test_iqm_bias_uses_only_the_evaluation_range(ctx):
    ref = _entry(iqm=[1.0, 2.0, 4.0, 8.0, 16.0])
    mit = _entry(iqm=[1.1, 2.2, 4.4, 8.8, 1e6])  # the frame at 240 mm (outside) would dominate the max
    mit["iqm_debiased"] = np.array([1.01, 2.02, 4.04, 8.08, 1e6])
    b = P.compute_iqm_bias({"mitsuba": _analysis({"t": mit}), "reference": _analysis({"t": ref})}, ctx, {})["t"]
    assert b["raw_median"] == pytest.approx(0.1) and b["raw_max"] == pytest.approx(0.1)
    assert b["debiased_median"] == pytest.approx(0.01) and b["debiased_max"] == pytest.approx(0.01)


def test_verdicts_and_hypothesis_tolerance(ctx):
    ref = _analysis({"a": _entry(metrics={"vtc_ratio_median": 1.0, "hypothesis_ratio_median": 1.25}),
                     "b": _entry(metrics={"vtc_ratio_median": 1.0, "hypothesis_ratio_median": 1.26,
                                          "vtc_ratio_median_abs_err": 0.6})})
    out = P.compute_verdicts({"mitsuba": ref, "reference": ref}, ctx,
                             {"iqm_bias": {"a": {"debiased_median": 0.02}, "b": {"debiased_median": 0.3}}})
    assert out["a"] == {"verdict": "holds", "hypothesis_explains": True, "mitsuba_debiased_bias_median": 0.02}
    assert out["b"]["verdict"] == "fails" and out["b"]["hypothesis_explains"] is False


def test_hypothesis_separates_the_noise_family_and_drops_periodic_textures(ctx):
    tex = {}
    for name, beta in (("noise_b050", 0.5), ("noise_b100", 1.0), ("noise_b150", 1.5)):
        pred = (2 - beta)  # any values: measured == predicted for the family
        tex[name] = _entry(beta, metrics={"vtc_ratio_median": pred, "hypothesis_ratio_median": pred})
    tex["grass"] = _entry(0.7, metrics={"vtc_ratio_median": 2.5, "hypothesis_ratio_median": 1.5})
    tex["checker"] = _entry(2.5, metrics={"vtc_ratio_median": 99.0, "hypothesis_ratio_median": -99.0})
    r = P.compute_hypothesis({"reference": _analysis(tex)}, ctx, {})
    assert "checker" not in r["textures"] and set(r["textures"]) == {"noise_b050", "noise_b100", "noise_b150", "grass"}
    nf = r["noise_family"]
    assert nf["n"] == 3 and nf["corr_pred_ratio"] == pytest.approx(1.0) and nf["max_abs_diff"] == 0.0
    assert r["others_mean_abs_diff"] == pytest.approx(1.0)
    assert r["slope_per_beta"] == pytest.approx(np.polyfit([0.5, 1.0, 1.5, 0.7], [1.5, 1.0, 0.5, 2.5], 1)[0])
    metrics = P.DEFINITION.section("hypothesis").metric_view(r)
    assert set(metrics["noise_family"]) == {"corr_pred_ratio", "mean_abs_diff", "max_abs_diff"}


def test_order_study_is_the_median_over_textures_ignoring_nan(ctx):
    tex = {"a": _entry(orders={2: 0.1, 4: np.nan, 6: 0.3, 8: 0.5}), "b": _entry(orders={2: 0.3, 4: 0.2, 6: 0.1, 8: 0.5}),
           "c": _entry(orders={2: 0.2, 4: 0.4, 6: 0.2, 8: 0.5})}
    a = _analysis(tex)
    r = P.compute_order_study({"mitsuba": a, "reference": a}, ctx, {})
    assert r["mitsuba"] == pytest.approx({"2": 0.2, "4": 0.3, "6": 0.2, "8": 0.5})


def test_illumination_rms_change_against_the_base_series(ctx):
    tex = ctx.config.illumination_texture
    base = _analysis({tex: _entry()})
    analyses = {"mitsuba": base, "reference": base}
    for renderer, _, scale, seed, label in P._illumination_runs(ctx):
        e = _entry()
        e["vtc_measured"] = e["vtc_measured"] + (0.0 if renderer == "reference" else 0.1)
        analyses[label] = _analysis({tex: e})
    r = P.compute_illumination(analyses, ctx, {})
    assert len(r) == 2 * len(ctx.config.illumination_scales) + 1  # + the seed-to-seed run at scale 1
    for k, v in r.items():
        assert v["rms_change"] == pytest.approx(0.0 if k.startswith("reference") else 0.1), k


def test_quoted_distances_follow_the_focus_distance(ctx):
    d = copy.deepcopy(load_spec("paper").data)
    d["camera"]["focus_distance_mm"] = 100.0
    d["trajectory"]["stop_mm"] = 150.0
    s = parse_spec(d)
    other = P.Context(s, s.with_overrides(renderer="reference"))
    a = _analysis({"t": _entry(vtc_scale=2.0)})
    at = P.compute_error_budget({"mitsuba": a, "reference": a}, other, {})["t"]["reference_ratio_at"]
    # 1.5 R0 = 150 mm is not a frame of the series (it ends at 240 mm): no value is quoted for it
    assert at == {"150": None, "300": pytest.approx(2.0)}
    at = P.compute_error_budget({"mitsuba": a, "reference": a}, ctx, {})["t"]["reference_ratio_at"]
    assert at == {"300": pytest.approx(2.0), "600": None}  # 600 mm lies 100 mm from the nearest frames


def test_error_budget_values(ctx):
    mit = _analysis({"noise_b100": _entry(metrics={"vtc_ratio_median": 0.8})})
    ref = _analysis({"noise_b100": _entry(metrics={"vtc_ratio_median": 0.7, "hypothesis_ratio_median": 1.01,
                                                   "vtc_valid_range_mm": [400.0, 500.0]})})
    r = P.compute_error_budget({"mitsuba": mit, "reference": ref}, ctx, {})["noise_b100"]
    assert r["family"] == "1/f^beta noise" and r["mitsuba_ratio"] == 0.8 and r["reference_ratio"] == 0.7
    assert r["hypothesis"] == 1.01 and r["reference_valid_range_mm"] == [400.0, 500.0]


def test_aperture_sweep_reads_each_aperture_dataset(ctx):
    tex = ctx.config.aperture_texture
    analyses = {}
    for k, n in enumerate(P.needs_aperture(ctx)):
        analyses[n.label] = _analysis({tex: _entry(metrics={"vtc_ratio_median": 1.0 + k})})
        assert n.spec.aperture_radius_mm == ctx.config.apertures_mm[k] and n.spec.textures == [tex]
        assert n.spec.data["render"]["renderer"] == "reference"
    r = P.compute_aperture(analyses, ctx, {})
    assert [r[f"{a:g}"]["vtc_ratio_median"] for a in ctx.config.apertures_mm] == [1.0, 2.0, 3.0, 4.0]


def test_formatters_quote_the_spec_and_the_results(ctx):
    """The tables carry the computed numbers; distances and offsets in the text come from the spec."""
    a = _analysis({"noise_b100": _entry()})
    ctx2 = P.Context(ctx.mitsuba, ctx.reference)
    ctx2.set_analyses({"mitsuba": a, "reference": a})
    budget = P.compute_error_budget({"mitsuba": a, "reference": a}, ctx2, {})
    md = "\n".join(b if isinstance(b, str) else "\n".join(b.to_markdown()) for b in P.format_error_budget(budget, ctx2))
    assert "| (b) ratio at 300 mm | (b) ratio at 600 mm |" in md and "| noise_b100 | 1/f^beta noise |" in md
    tex = ctx.config.aperture_texture
    res = {f"{a_:g}": {"vtc_ratio_median": 1.5, "vtc_ratio_median_abs_err": 0.5, "vtc_ratio_p90_abs_err": 0.9,
                       "vtc_valid_range_mm": None} for a_ in ctx.config.apertures_mm}
    blocks = P.format_aperture(res, ctx2)
    assert f"natural texture {tex}" in blocks[0] and "Lc = 5, Lr = 4" in blocks[0]
    table = "\n".join(blocks[2].to_markdown())
    assert "| blur at 300 mm (px) | blur at 900 mm (px) |" in table
    k = ctx.reference.with_overrides(aperture_radius_mm=8.0).blur_radius_px(300.0)
    assert f"| 8 | {k:.1f} |" in table  # the blur radius the spec gives, not a literal
    verdicts = {"noise_b100": {"verdict": "holds", "hypothesis_explains": True, "mitsuba_debiased_bias_median": 0.01}}
    table = "\n".join(P.format_verdicts(verdicts, ctx2)[-1].to_markdown())
    assert "| noise_b100 | 1/f^beta noise | holds | 1.000 | 10.0 % |" in table


def test_plan_renders_each_dataset_once_and_refuses_conflicts(ctx):
    needs = P.plan(P.EXPERIMENTS, ctx)
    labels = [n.label for n in needs]
    assert len(labels) == len(set(labels))
    assert labels[:2] == ["mitsuba", "reference"]
    assert {f"aperture_{a:g}mm" for a in ctx.config.apertures_mm} <= set(labels)
    bad = ReportSection(key="x", title="x", needs=lambda c: [P.Need("mitsuba", c.reference)],
                        compute=P.compute_iqm_bias, format=P.format_iqm_bias, metrics=None)
    with pytest.raises(ValueError, match="another spec"):
        P.plan(P.EXPERIMENTS + (bad,), ctx)


def test_unconverged_mitsuba_series_is_flagged_beside_its_verdict():
    from vtcsuite.experiments.paper import unconverged_note

    assert unconverged_note({"n_unconverged": 0}) == "" and unconverged_note({}) == ""
    assert "not converged on 3 frame(s)" in unconverged_note({"n_unconverged": 3})


# -- the full profile: convergence-controlled Mitsuba frames, their bias bound, the cost model ------------------
def test_full_profile_controls_convergence_and_keeps_the_papers_grid():
    """spp = auto with a stated target and cap on the sampler's power-of-two fast path; the paper's 10 mm steps
    and 12 textures stay; the reference spec keeps a number (it has no samples to control)."""
    c = P.Context.make("paper", "full")
    paper = load_spec("paper")
    ren = c.mitsuba.render
    assert ren.spp == "auto" and ren.target_iqm_bias == 0.02 and ren.spp_max == 512 and ren.spp_round == 16
    assert ren.spp_stop_factor is None  # the projection stop under-states how fast D's bias falls (paper.py)
    assert ren.spp_round & (ren.spp_round - 1) == 0 and ren.spp_max % (2 * ren.spp_round) == 0
    assert c.mitsuba.distances_mm == paper.distances_mm and c.mitsuba.textures == paper.textures
    assert c.reference.render.renderer == "reference" and c.reference.render.target_iqm_bias is None
    assert "below 2 %, at most 512 spp)" in P.PROFILE_ABOUT["full"] and "projects" not in P.PROFILE_ABOUT["full"]


def test_bias_bound_per_texture_and_band_from_the_frames_estimates(ctx):
    """The bound of a band is the largest |estimate| of its frames, converged or not; None for fixed-spp frames."""
    ctx2 = copy.copy(ctx)
    ctx2.mitsuba = load_spec("paper").with_overrides({"render.target_iqm_bias": 0.02, "render.spp_max": 1024},
                                                      spp="auto")
    e = _entry()
    e.update(iqm_bias_estimate=np.array([0.01, -0.03, 0.015, 0.004, 0.019]), converged=np.array([1, 0, 1, 1, 1]),
             spp_used=np.array([128, 1024, 256, 64, 96]))
    assert P.compute_bias_bound({"mitsuba": _analysis({"a": _entry()})}, ctx2, {}) is None
    r = P.compute_bias_bound({"mitsuba": _analysis({"a": e})}, ctx2, {})
    bands = [b[0] for b in P.distance_bands(ctx2)]
    assert bands == ["< 300 mm", "300-600 mm", ">= 600 mm"]  # at 1.5 and 3 R0 for R0 = 200 mm
    t = r["textures"]["a"]
    assert t["bands"]["< 300 mm"] == {"frames": 1, "converged": 1, "bound": 0.019, "spp_min": 96, "spp_max": 96}
    assert t["bands"]["300-600 mm"] == {"frames": 2, "converged": 2, "bound": 0.015, "spp_min": 64, "spp_max": 256}
    assert t["bands"][">= 600 mm"] == {"frames": 2, "converged": 1, "bound": 0.03, "spp_min": 128, "spp_max": 1024}
    assert (t["frames"], t["converged"], t["spp_mean"]) == (5, 4, np.mean([128, 1024, 256, 64, 96]))
    table = "\n".join(P.format_bias_bound(r, ctx2)[-1].to_markdown())
    assert "| a | 4 of 5 | 314 | 1.9 % (1/1, 96-96 spp) | 1.5 % (2/2, 64-256 spp) | 3 % (1/2, 128-1024 spp) |" in table
    assert P.format_bias_bound(None, ctx2) == []


def test_bias_bound_is_checked_against_the_reference_and_an_unresolved_frame_says_so(ctx):
    """With the reference's frames beside it, each band carries the measured bias of the same frames' debiased
    IQM (D / IQM(reference) - 1) and the frames whose own estimate is below it; an infinite estimate (noise
    hides the signal) is the band's bound and prints 'unresolved', never a number."""
    ctx2 = copy.copy(ctx)
    ctx2.mitsuba = load_spec("paper").with_overrides({"render.target_iqm_bias": 0.02, "render.spp_max": 512},
                                                      spp="auto")
    ref = _entry(iqm=np.full(R.size, 2.0))
    deb = 2.0 * (1 + np.array([0.005, 0.5, 0.01, 0.002, 0.03]))  # measured: +0.5 %, +50 %, +1 %, +0.2 %, +3 %
    e = _entry(iqm=deb)
    e.update(iqm_bias_estimate=np.array([0.01, np.inf, 0.015, 0.004, 0.019]), converged=np.array([1, 0, 1, 1, 1]),
             spp_used=np.array([128, 512, 256, 64, 96]))
    r = P.compute_bias_bound({"mitsuba": _analysis({"a": e}), "reference": _analysis({"a": ref})}, ctx2, {})
    b = r["textures"]["a"]["bands"]
    assert b["< 300 mm"]["measured_max"] == pytest.approx(0.03) and b["< 300 mm"]["understated"] == 1  # 1.9 < 3 %
    assert b["300-600 mm"]["measured_max"] == pytest.approx(0.01) and b["300-600 mm"]["understated"] == 0
    assert b[">= 600 mm"]["bound"] == np.inf and b[">= 600 mm"]["understated"] == 0
    text = P.format_bias_bound(r, ctx2)
    table = "\n".join(text[-1].to_markdown())
    assert "| 1.9 %, measured 3.0 % (1/1, 96-96 spp) |" in table
    assert "| unresolved, measured 50.0 % (1/2, 128-512 spp) |" in table and "inf" not in table
    assert "1 frame(s) exceed their estimate by more than the reference's own accuracy (1.0 %), by up to 1.1 %, " \
           "a at 240 mm: there the estimate is not a bound." in text[0]
    assert b["< 300 mm"]["largest_excess"] == pytest.approx(0.011) and b["< 300 mm"]["largest_excess_mm"] == 240.0
    assert P.bias_pct(float("inf")) == P.bias_pct(None) == "unresolved" and P.bias_pct(0.0123) == "1.2 %"


def test_cost_model_is_frames_times_samples_times_pixels_over_the_rate(ctx):
    full = P.Context.make("paper", "full")
    needs = P.plan(P.EXPERIMENTS, full)
    rates = {"mitsuba_samples_per_s": 1e7, "reference_s_per_frame": 0.05, "mitsuba_variant": "x"}
    e = P.cost_estimate(needs, rates, 2)
    mi = [n for n in needs if n.spec.render.renderer == "mitsuba"]
    frames = sum(len(n.spec.frame_ids()) for n in mi)
    px = full.mitsuba.width_px * full.mitsuba.height_px
    assert e["mitsuba_frames"] == frames == 840 + 3 * 70 and e["spp_range"] == [64, 512]
    assert e["mitsuba_min"][1] == pytest.approx(frames * 512 * px / 2e7 / 60)
    assert e["mitsuba_min"][0] == pytest.approx(frames * 64 * px / 2e7 / 60)
    assert e["reference_min"] == pytest.approx(e["reference_frames"] * 0.05 / 60)
    q = P.cost_estimate(P.plan(P.EXPERIMENTS, ctx), rates, 2)
    assert q["spp_range"] == [128, 128]  # the quick profile's fixed budget
    assert "Mitsuba frames x 64-512 spp" in P.estimate_line(e)


def test_a_path_with_no_evaluable_frame_is_a_clear_error_not_a_traceback(ctx):
    """A spec whose blur never reaches the IQM offsets (a small aperture, a far R0) has no evaluation range:
    the main job says so, naming the reason and what to change, instead of failing inside a section."""
    from vtcsuite.errors import SpecError

    c = copy.copy(ctx)
    a = {"config": {"eval_range_mm": None, "na_reason": "the blur radius stays below the IQM margin"}, "textures": {}}
    with pytest.raises(SpecError, match="no frame of the path is evaluable.*stays below the IQM margin.*aperture_radius_mm"):
        c.set_analyses({"mitsuba": a, "reference": a})
