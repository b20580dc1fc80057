"""Cue-accuracy regression: the small fixed configuration of vtcsuite.experiments.regression against the
packaged baseline (vtcsuite/data/cue_regression.json). Tolerances: 4 x the standard deviation
of each metric over Mitsuba seeds 1-5 (stored in the baseline), 1e-6 for the reference renderer."""

import pytest

from vtcsuite.experiments import regression as rg


@pytest.fixture(scope="module")
def baseline():
    if not rg.BASELINE_PATH.is_file():  # pragma: no cover
        pytest.fail(f"missing {rg.BASELINE_PATH}; make it with `vtcsuite regression --write-baseline`")
    return rg.load_baseline()


def test_baseline_matches_the_configuration(baseline):
    assert baseline["spec"] == rg.REGRESSION_SPEC, "configuration changed: regenerate the baseline on purpose"


def test_reference_renderer_metrics_unchanged(baseline, tmp_path):
    bad = rg.compare(rg.run_config("reference", workdir=tmp_path), baseline["reference"], reference=True)
    assert not bad, "\n".join(bad)


@pytest.mark.mitsuba
def test_mitsuba_metrics_within_seed_spread(baseline, tmp_path, mitsuba_variant):
    bad = rg.compare(rg.run_config("mitsuba", baseline["seed"], workdir=tmp_path), baseline["mitsuba"], reference=False)
    assert not bad, "\n".join(bad)


def test_compare_flags_a_moved_metric(baseline):
    moved = {t: {k: v["value"] for k, v in m.items()} for t, m in baseline["mitsuba"].items()}
    tex = next(iter(moved))
    moved[tex]["vtc_ratio_median"] += 2 * baseline["mitsuba"][tex]["vtc_ratio_median"]["tol"]
    assert rg.compare(moved, baseline["mitsuba"], reference=False) == [
        f"{tex}.vtc_ratio_median: {moved[tex]['vtc_ratio_median']:.6g} vs baseline "
        f"{baseline['mitsuba'][tex]['vtc_ratio_median']['value']:.6g} "
        f"(tolerance {baseline['mitsuba'][tex]['vtc_ratio_median']['tol']:.3g})"]


def test_write_baseline_refuses_to_overwrite(tmp_path):
    p = tmp_path / "b.json"
    p.write_text("{}")
    with pytest.raises(FileExistsError, match="--overwrite"):
        rg.write_baseline(p)
    assert p.read_text() == "{}"


def test_ttc_metrics_within_seed_spread(baseline, tmp_path):
    """The poster-like TTC regression sequence (seeded sensor noise) against the baseline."""
    bad = rg.compare(rg.run_ttc_config(baseline["seed"], workdir=tmp_path), baseline["ttc"], reference=False,
                     metrics_names=rg.TTC_METRICS)
    assert not bad, "\n".join(bad)
    assert baseline["ttc"]["affine_kalman"]["median_rel_err"]["value"] < baseline["ttc"]["two_over_div"]["median_rel_err"]["value"]
