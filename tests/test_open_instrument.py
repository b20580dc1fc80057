"""The open instrument: predict before rendering, --set overrides, n/a reasons, renderer provenance, and a
regression of the user's own spec and baseline that catches faults.

References: the prediction is checked against a reference render of the same camera (the predicted
exponent against the exponent fitted to the rendered IQM); the regression's fault detection against
deliberate faults (a renderer focused 1 % off, a measure with a one-pixel bug); the n/a reasons against
the spec's own numbers (the blur radius at the farthest frame, from the thin-lens formula).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import vtcsuite as vs
from vtcsuite import provenance
from vtcsuite.analysis.exponent import fit_exponent
from vtcsuite.cli import main, set_value
from vtcsuite.experiments import regression as rg
from vtcsuite.experiments.predict import domain_check
from vtcsuite.testing import assert_cue_metrics

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_FILE = REPO / "examples" / "vtcsuite-dog-measure" / "src" / "dog_measure" / "__init__.py"

#: A camera that is not the paper's: R0 = 500 mm, a = 3 mm, 60 deg, a 4:3 frame, 1-px IQM offsets.
USER_CAMERA = """
name = "user-camera"
[camera]
resolution_px = [320, 240]
fov_x_deg = 60.0
aperture_radius_mm = 3.0
focus_distance_mm = 500.0
[target]
textures = ["grass", "noise_b050"]
[trajectory]
start_mm = 3000.0
stop_mm = 1000.0
step_mm = 100.0
speed_mm_s = 100.0
[render]
renderer = "reference"
[iqm]
Lc = 1
Lr = 1
window_fraction = 0.9
"""

SMALL = {"camera.resolution_px": [96, 72], "camera.focus_distance_mm": 250.0, "camera.aperture_radius_mm": 14.0,
         "trajectory.start_mm": 1000.0, "trajectory.stop_mm": 400.0, "trajectory.step_mm": 50.0,
         "target.textures": ["grass", "noise_b050"], "render.renderer": "reference", "iqm.Lc": 3, "iqm.Lr": 2}


@pytest.fixture
def user_spec(tmp_path):
    p = tmp_path / "user_camera.toml"
    p.write_text(USER_CAMERA)
    return p


# -- predict ----------------------------------------------------------------------------------------
def test_predict_agrees_with_a_reference_render_inside_its_domain(user_spec, tmp_path):
    """On the user's camera with a fine texture (0.18 mm texels: 25-50 texels per pixel, blur 1-1.3 px over the
    evaluable frames), noise_b050 and weave are inside the measured domain (one render's miss bounded by 0.04
    in their cell, at 95 %); the exponent fitted to a reference render of the same path agrees with the
    prediction within the domain's tolerance, 0.1. (grass is inside too, with a bound of 0.094, and missed by
    0.107 on this camera: the bound is a 95 % one for the benchmark's camera, not a guarantee on every
    camera.) On the coarser default texel of the same camera, noise_b050's cell bound is 0.10+ and grass's
    0.26: both are reported outside, with the cell and the number."""
    fine = tmp_path / "fine.toml"
    fine.write_text(USER_CAMERA.replace('textures = ["grass", "noise_b050"]', 'textures = ["noise_b050", "weave"]\n'
                                        'texel_mm = 0.18').replace("start_mm = 3000.0", "start_mm = 2500.0"))
    p = vs.predict(fine)
    vs.render_dataset(fine, tmp_path / "ds")
    a = vs.analyze(tmp_path / "ds", write=False)
    for name, t in p.textures.items():
        assert t.inside_domain, (name, t.why)
        ev = a.eval_range_mm
        tex = a.textures[name]
        sel = (tex.range_mm >= ev[0]) & (tex.range_mm <= ev[1])
        s = fit_exponent(tex.blur_radius_px, tex.iqm, sel).s
        assert abs(s - t.s_predicted) <= 0.1, (name, s, t.s_predicted)
        assert t.verdict == "cue not expected" and abs(t.ratio_predicted_median - 1) > 0.2
    coarse = vs.predict(user_spec)
    for name in ("grass", "noise_b050"):
        t = coarse.textures[name]
        assert not t.inside_domain and "can miss the predicted exponent by" in t.why, (name, t.why)


def test_predict_says_why_no_frame_is_evaluable(user_spec, capsys):
    """With the paper's offsets (Lc = 5) the blur of this camera (at most 831 (1/500 - 1/3000) = 1.39 px)
    never reaches the margin of 5 px: every frame is named as such, nothing falls back to other frames."""
    rc = main(["predict", str(user_spec), "--set", "iqm.Lc=5", "--set", "iqm.Lr=4", "--no-cost"])
    out = capsys.readouterr().out
    assert rc == 0
    sigma_max = 3.0 * 160 / math.tan(math.radians(30)) * (1 / 500 - 1 / 3000)
    assert f"at most {sigma_max:.2f} px, at R = 3000 mm" in out
    assert out.count("no evaluable frame") == 2 and "21 frame(s): blur below the margin" in out
    doc = vs.predict(vs.load_spec(user_spec, {"iqm.Lc": 5, "iqm.Lr": 4}))
    assert all(t.s_predicted is None and t.n_evaluable == 0 for t in doc.textures.values())


def test_predict_writes_json_and_figure_and_estimates_cost(user_spec, tmp_path, capsys):
    out = tmp_path / "pred"
    assert main(["predict", str(user_spec), "--out", str(out), "--textures", "grass"]) == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "predict.json").read_text())
    assert (out / "predict.png").is_file() and set(doc["textures"]) == {"grass"}
    c = doc["cost"]
    assert c["frames"] == 21 and c["seconds"] > 0 and c["bytes_per_frame"] > 320 * 240 * 2  # at least half floats
    assert "estimated render: 21 frames" in text
    fr = doc["textures"]["grass"]["not_evaluable_because"]
    assert sum(x is None for x in fr) == doc["textures"]["grass"]["n_evaluable"]


def test_domain_check_names_the_cell_that_fails():
    inside = domain_check("noise", 1, 1, [1.2, 1.3], [30.0, 30.0], [6000.0, 6000.0], texture="noise_b050")
    assert inside["inside"] and inside["judged_by"] == "the measured noise_b050"
    out = domain_check("photograph", 5, 4, [3.0], [0.3], [26.0])
    assert not out["inside"] and "the measured photograph textures" in out["why"] and "0.3 texels/px" in out["why"]
    few = domain_check("noise", 1, 1, [1.2], [30.0], [100.0], texture="noise_b050")
    assert not few["inside"] and "sees 100 texels across, fewer than the 2592" in few["why"]
    far = domain_check("noise", 5, 4, [40.0], [3.0], [900.0])
    assert not far["inside"] and "40.00 px is outside the measured 0.5-20 px" in far["why"]


def test_cell_bound_is_model_error_plus_a_prediction_interval():
    from scipy import stats

    from vtcsuite.experiments.predict import cell_bound

    c = {"s_predicted": 1.0, "s_measured": [0.9, 1.0, 0.95, 0.85]}
    sd = np.std(c["s_measured"], ddof=1)
    k = stats.t.ppf(0.975, 3) * math.sqrt(1.25)
    assert k == pytest.approx(3.56, abs=0.01)
    assert cell_bound(c) == pytest.approx(0.075 + k * sd)
    assert cell_bound({"s_predicted": 1.0, "s_measured": [1.0]}) == float("inf")


# -- overrides and n/a reasons ---------------------------------------------------------------------
def test_set_values_parse_as_toml():
    assert set_value("render.spp=64") == ("render.spp", 64)
    assert set_value("camera.resolution_px=[320, 240]") == ("camera.resolution_px", [320, 240])
    assert set_value("render.renderer=reference") == ("render.renderer", "reference")
    assert set_value('render.spp="auto"') == ("render.spp", "auto")
    assert set_value("iqm.window_fraction=0.5") == ("iqm.window_fraction", 0.5)
    import argparse

    for bad in ("render.spp", "=3", "a..b=1", "target.textures=[grass"):
        with pytest.raises(argparse.ArgumentTypeError):
            set_value(bad)


def test_set_on_render_and_shortcut_conflicts(tmp_path, capsys):
    rc = main(["render", "paper", "--out", str(tmp_path / "a"), "--set", "render.renderer=reference", "--set",
               "iqm.Lc=3", "--resolution", "96", "--step-mm", "100", "--textures", "grass", "--quiet"])
    assert rc == 0
    m = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert m["spec"]["iqm"]["Lc"] == 3 and m["spec"]["camera"]["resolution_px"] == [96, 96]
    capsys.readouterr()
    rc = main(["render", "paper", "--out", str(tmp_path / "b"), "--spp", "16", "--set", "render.spp=32"])
    assert rc == 2 and "contradicts" in capsys.readouterr().err
    rc = main(["render", "paper", "--out", str(tmp_path / "b"), "--set", "render.nope=1"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown override 'render.nope'" in err and not (tmp_path / "b").exists()


def test_a_number_of_samples_replaces_auto_and_drops_its_keys(tmp_path, capsys):
    spec = tmp_path / "auto.toml"
    spec.write_text((REPO / "scenes" / "paper.toml").read_text().replace('spp = 256', 'spp = "auto"\n'
                                                                          'target_iqm_bias = 0.02\nspp_max = 1024'))
    rc = main(["predict", str(spec), "--spp", "16", "--no-cost", "--textures", "grass", "--step-mm", "100"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert 'note: render.spp = 16 replaces "auto": dropped render.target_iqm_bias, render.spp_max' in cap.err


def test_analyze_says_why_a_metric_is_na(tmp_path, capsys):
    """The issue's case: 96 px, 50 mm steps: the causal estimator's start-up covers every frame whose
    blur reaches the margin (5 px at R >= 700 mm)."""
    out = tmp_path / "ds"
    assert main(["render", "paper", "--resolution", "96", "--step-mm", "50", "--renderer", "reference",
                 "--textures", "grass", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(out)]) == 0
    text = capsys.readouterr().out
    assert "median |VTC ratio - 1| = n/a" in text
    assert "(n/a: the blur reaches 5 px only on frames 700-900 mm, all within the causal_poly estimator's first " \
           "6 frames (its start-up))" in text
    rep = tmp_path / "rep"
    assert main(["report", str(out), "--out", str(rep)]) == 0
    md = (rep / "summary.md").read_text()
    assert "No exponent is fitted (n/a): the blur reaches 5 px only on frames 700-900 mm" in md


# -- provenance --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("prov") / "ds"
    vs.render_dataset(vs.load_spec("paper", overrides=SMALL), out)
    return out


def test_datasets_record_the_renderer_method(small_dataset):
    m = json.loads((small_dataset / "manifest.json").read_text())
    assert m["renderer_method"]["method"] == "reference/2" and "sub-pixel" in m["renderer_method"]["description"]
    assert {f["attributes"]["renderer_method"] for f in m["frames"]} == {"reference/2"}
    r = vs.verify(small_dataset)
    assert r.clean and r.stale == []


def test_an_older_method_is_stale_in_verify_refused_by_render_and_report(small_dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(provenance.METHODS["reference"], "version", 3)
    monkeypatch.setitem(provenance.METHODS["reference"], "history",
                        {**provenance.METHODS["reference"]["history"], 3: "a newer kernel"})
    assert main(["verify", str(small_dataset)]) == 0
    out = capsys.readouterr().out
    assert "stale    made by reference/2" in out and "the current method is reference/3 (a newer kernel)" in out
    rc = main(["render", "paper", "--out", str(small_dataset), *sum((["--set", f"{k}={json.dumps(v)}"]
                                                                     for k, v in SMALL.items()), [])])
    assert rc == 2 and "refusing to add frames of the current method" in capsys.readouterr().err
    assert main(["analyze", str(small_dataset)]) == 0  # stale data stays readable
    capsys.readouterr()
    rc = main(["report", str(small_dataset), "--out", str(tmp_path / "r"), "--reference", str(small_dataset)])
    err = capsys.readouterr().err
    assert rc == 2 and "--allow-stale-reference" in err and not (tmp_path / "r").exists()
    assert main(["report", str(small_dataset), "--out", str(tmp_path / "r"), "--reference", str(small_dataset),
                 "--allow-stale-reference", "--measure", "iqm"]) == 0


def test_stale_reason_of_a_dataset_made_before_methods_were_recorded():
    why = provenance.stale_reason("reference", None)
    assert "made before vtcsuite recorded renderer methods" in why and "reference/2" in why
    assert provenance.stale_reason("reference", "reference/2") is None
    assert "per-cell areas" in provenance.stale_reason("reference", "reference/1")


# -- regression of the user's own spec ---------------------------------------------------------------
def _refocused(factor):
    """The reference renderer, focused ``factor`` times farther than the spec says (the ground truth in
    the headers stays the spec's): a renderer fault."""
    from vtcsuite.render import reference

    real = reference.render_reference

    def render(spec, tex, R, **kw):
        return real(spec.with_overrides({"camera.focus_distance_mm": spec.focus_distance_mm * factor}), tex, R, **kw)

    return render


def test_regression_catches_a_refocused_renderer_and_a_buggy_measure(tmp_path, monkeypatch):
    spec = vs.load_spec("paper", overrides=SMALL)
    base = tmp_path / "baseline.json"
    doc = vs.make_baseline(spec, base, measures=[f"{EXAMPLE_FILE}:dog_energy"])
    assert doc["seeds"] == [1] and "reference renderer" in doc["tolerance_rule"]
    r = assert_cue_metrics(spec, base)  # clean code passes
    assert r.ok and r.checked == sum(m["value"] is not None for m in doc["metrics"].values()) and r.seconds > 0
    monkeypatch.setattr("vtcsuite.render.job.render_reference", _refocused(1.01))
    with pytest.raises(AssertionError) as exc:
        assert_cue_metrics(spec, base)
    msg = str(exc.value)
    assert msg.startswith("cue regression: ") and "grass.iqm.causal_poly.vtc_ratio_median = " in msg
    assert "baseline" in msg and "+-" in msg and "off by" in msg
    monkeypatch.undo()
    bug = tmp_path / "dog_bug.py"  # the same measure with a one-pixel bug: the window shifted by a row
    bug.write_text(EXAMPLE_FILE.read_text().replace("d[r0:r1, c0:c1]", "d[r0 + 1:r1 + 1, c0:c1]"))
    doc2 = vs.make_baseline(spec, tmp_path / "b2.json", measures=[f"{EXAMPLE_FILE}:dog_energy"])
    doc2 = json.loads(json.dumps(doc2).replace(str(EXAMPLE_FILE), str(bug)))
    from vtcsuite.datasets import stamp_manifest

    r = vs.check_baseline(stamp_manifest({k: v for k, v in doc2.items() if k != "content_digest"}))
    assert not r.ok and any("dog_bug.py:dog_energy" in f for f in r.failures)


def test_regression_cli_round_trip_and_refusals(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(USER_CAMERA.replace('step_mm = 100.0', 'step_mm = 250.0'))
    base = tmp_path / "ci" / "cues.json"
    assert main(["regression", "--spec", str(spec), "--baseline", str(base), "--write-baseline", "--quiet"]) == 0
    assert sorted(p.name for p in base.parent.iterdir()) == ["cues.json"]  # no inventory or lock in the user's folder
    capsys.readouterr()
    assert main(["regression", "--baseline", str(base)]) == 0
    out = capsys.readouterr().out
    assert "metrics within their tolerance" in out and "s to render and analyse" in out
    assert main(["regression", "--spec", str(spec), "--baseline", str(base), "--write-baseline"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    edited = json.loads(base.read_text())
    edited["metrics"][next(iter(edited["metrics"]))]["tol"] = 1.0
    base.write_text(json.dumps(edited))
    assert main(["regression", "--baseline", str(base)]) == 2
    assert "was changed after it was written" in capsys.readouterr().err
    assert main(["regression", "--spec", str(spec), "--baseline", str(base), "--write-baseline", "--overwrite"]) == 2
    assert "not a baseline this suite wrote" in capsys.readouterr().err
    other = tmp_path / "other.toml"
    other.write_text(USER_CAMERA.replace('step_mm = 100.0', 'step_mm = 500.0'))
    good = tmp_path / "good.json"
    assert main(["regression", "--spec", str(spec), "--baseline", str(good), "--write-baseline", "--quiet"]) == 0
    assert main(["regression", "--spec", str(other), "--baseline", str(good)]) == 2
    assert "not the spec of this baseline" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.mitsuba
def test_mitsuba_baseline_passes_unseen_seeds_and_catches_a_refocused_renderer(tmp_path, monkeypatch,
                                                                              mitsuba_variant):
    """Tolerances from seeds 1-8 (prediction intervals, 1 % false alarms per baseline) hold for seeds 9, 10 and
    11, which the baseline did not use: Monte Carlo noise of other runs, larger than the few-ulp differences
    between machines running the same seed. A renderer focused 3 % off is caught (the grass exponent moves by
    2.8 tolerances). At this budget (128 x 96 px, 2 x 64 spp, 13 frames) a 1 % focus error moves it by 0.8 of
    its tolerance and is not caught: the regression's power is the Monte Carlo noise of the spec it is given
    (the reference renderer, noise-free, catches 1 %: test_regression_catches_a_refocused_renderer_...)."""
    from concurrent.futures import ThreadPoolExecutor

    from vtcsuite.datasets import stamp_manifest

    spec = vs.load_spec("paper", overrides={**SMALL, "camera.resolution_px": [128, 96], "render.renderer": "mitsuba",
                                            "render.spp": 128, "render.split_halves": True})
    doc = rg.make_spec_baseline(spec)
    assert doc["seeds"] == list(range(1, 9)) and doc["check_seed"] == 9
    for seed in (9, 10, 11):
        moved = json.loads(json.dumps(doc))
        moved["check_seed"] = seed
        r = rg.check_spec_baseline(stamp_manifest({k: v for k, v in moved.items() if k != "content_digest"}), spec)
        assert r.ok, r.message()
    from vtcsuite.render import job

    real = job.render_mitsuba_seeds

    def refocused(spec_, *a, **kw):
        return real(spec_.with_overrides({"camera.focus_distance_mm": spec_.focus_distance_mm * 1.03}), *a, **kw)

    monkeypatch.setattr(job, "render_mitsuba_seeds", refocused)
    with ThreadPoolExecutor(1) as pool:  # frames in this process, so the fault applies
        r = rg.check_spec_baseline(doc, spec, executor=pool)
    assert not r.ok and any("grass.iqm.exponent" in f for f in r.failures), r.message()


def test_domain_refuses_unmeasured_offsets_and_single_texture_families(tmp_path, capsys):
    out = domain_check("noise", 2, 2, [1.2], [30.0], [6000.0], texture="noise_b050")
    assert not out["inside"] and "(Lc, Lr) = (2, 2) were not measured" in out["why"]
    one = domain_check("periodic", 1, 1, [1.2], [30.0], [6000.0], texture="checker")
    assert not one["inside"] and "only with weave" in one["why"]
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = ["scene"]\n')
    assert main(["render", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "is not a spec kind" in capsys.readouterr().err


def test_regression_refuses_an_old_baseline_and_a_scene_spec(tmp_path, capsys):
    from vtcsuite.datasets import stamp_manifest

    old = tmp_path / "old.json"
    old.write_text(json.dumps(stamp_manifest({"format": "vtcsuite-cue-baseline/1", "metrics": {}})))
    assert main(["regression", "--baseline", str(old)]) == 2
    assert "an earlier vtcsuite" in capsys.readouterr().err
    assert main(["regression", "--spec", "dfd_slanted", "--baseline", str(tmp_path / "b.json"), "--write-baseline"]) == 2
    assert "cue baselines are made of defocus specs" in capsys.readouterr().err
