"""pytest helpers for a user's own cue regression tests.

In the user's test suite (their spec and baseline committed beside it)::

    from vtcsuite.testing import assert_cue_metrics

    def test_cues_unchanged():
        assert_cue_metrics("tests/my_camera.toml", "tests/my_camera_baseline.json")

The baseline is made once, on purpose, with ``vtcsuite regression --spec tests/my_camera.toml --baseline
tests/my_camera_baseline.json --write-baseline`` (it records the spec, the measures, the estimators, the
seeds and the tolerances). A failure's message names each metric outside its tolerance, its value, the
baseline and the tolerance::

    AssertionError: cue regression: 2 of 44 metrics outside their tolerance
    grass.iqm.causal_poly.vtc_ratio_median = 1.0613, baseline 1.0121 +- 0.0041 (off by +0.0492)
    ...
"""

from __future__ import annotations

from pathlib import Path

from vtcsuite.experiments import regression as _regression

__all__ = ["assert_cue_metrics"]


def assert_cue_metrics(spec, baseline, *, workdir=None) -> "_regression.RegressionResult":
    """Render and analyse ``spec`` (a spec, a TOML path or a built-in name; ``None``: the spec the baseline
    records) and compare its cue metrics with ``baseline`` (a path or a loaded document); raise
    ``AssertionError`` naming every metric outside its tolerance. Returns the
    :class:`~vtcsuite.experiments.regression.RegressionResult` when all hold (``.seconds``: the runtime)."""
    __tracebackhide__ = True  # pytest: show the caller's line
    from vtcsuite.scenes.spec import load_spec

    doc = _regression.load_spec_baseline(baseline) if isinstance(baseline, (str, Path)) else baseline
    if isinstance(spec, (str, Path)):
        spec = load_spec(spec)
    r = _regression.check_spec_baseline(doc, spec, workdir=workdir)
    if not r.ok:
        raise AssertionError(r.message())
    return r
