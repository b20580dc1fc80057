"""Non-uniform time bases: the estimators that accept them are exact on polynomials of their degree,
and every trajectory kind of the spec format analyses with the default options."""

import json

import numpy as np
import pytest

from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS, estimate_derivatives
from vtcsuite.cli import main
from vtcsuite.render.job import render_dataset
from vtcsuite.scenes.spec import parse_spec

# (method, params, degree reproduced exactly)
NON_UNIFORM = [
    ("causal_poly", {}, 6),
    ("causal_poly", {"order": 3, "window": 8}, 3),
    ("causal_window", {}, 2),
    ("causal_window", {"order": 3, "window": 7}, 3),
    ("local_poly", {}, 3),
    ("local_poly", {"order": 2, "window": 7}, 2),
    ("local_poly", {"order": 5, "window": 13}, 5),
]


def accelerating_times(n=45, v0=10.0, a=2.0, step_mm=15.0):
    """Frame times of a plane moving ``step_mm`` per frame with s(t) = v0 t + a t^2 / 2: the
    inverse of that quadratic at uniform s (as ``Spec.kinematics`` does); steps shrink from 1.4 s to 0.3 s."""
    s = step_mm * np.arange(n)
    return (-v0 + np.sqrt(v0 * v0 + 2 * a * s)) / a


def decelerating_times(n=45, v0=10.0, a=-0.1, step_mm=10.0):
    s = step_mm * np.arange(n)
    return (-v0 + np.sqrt(v0 * v0 + 2 * a * s)) / a


def jittered_times(n=45, seed=4):
    return 100.0 + np.arange(n) + np.random.default_rng(seed).uniform(-0.45, 0.45, n)


TIME_BASES = {"accelerating": accelerating_times, "decelerating": decelerating_times, "jittered": jittered_times}


def poly_and_derivatives(t, degree, seed=7):
    """A random polynomial of exactly ``degree`` (domain mapped onto [-1, 1]) and its exact derivatives."""
    c = np.random.default_rng(seed).normal(size=degree + 1)
    c[-1] = 1.0 + abs(c[-1])  # the leading coefficient is not small: the degree is really reached
    p = np.polynomial.Polynomial(c, domain=[t[0], t[-1]], window=[-1, 1])
    return p(t), p.deriv(1)(t), p.deriv(2)(t)


def test_time_bases_are_really_non_uniform():
    for name, fn in TIME_BASES.items():
        dt = np.diff(fn())
        assert dt.max() / dt.min() > 1.5, name
        assert np.all(dt > 0), name


@pytest.mark.parametrize("base", sorted(TIME_BASES))
@pytest.mark.parametrize("method,params,degree", NON_UNIFORM)
def test_exact_on_polynomials_at_non_uniform_times(method, params, degree, base):
    t = TIME_BASES[base]()
    y, d1, d2 = poly_and_derivatives(t, degree)
    est = estimate_derivatives(t, y, method=method, **params)
    ok = est.valid
    assert ok.sum() >= t.size - 13
    np.testing.assert_allclose(est.y[ok], y[ok], rtol=0, atol=1e-9 * np.abs(y).max())
    np.testing.assert_allclose(est.dy[ok], d1[ok], rtol=0, atol=1e-8 * np.abs(d1).max())
    np.testing.assert_allclose(est.d2y[ok], d2[ok], rtol=0, atol=1e-7 * np.abs(d2).max())


@pytest.mark.parametrize("base", sorted(TIME_BASES))
def test_one_degree_more_is_not_exact(base):
    """The exactness above is a property of the degree, not of a lax comparison: one degree above
    what local_poly fits, the error is far above the tolerance used there."""
    t = TIME_BASES[base]()
    y, d1, _ = poly_and_derivatives(t, 4)
    est = estimate_derivatives(t, y, method="local_poly")
    assert np.nanmax(np.abs(est.dy - d1)) > 1e-4 * np.abs(d1).max()


@pytest.mark.parametrize("base", sorted(TIME_BASES))
def test_local_poly_edges_are_nan_like_savgol(base):
    t = TIME_BASES[base]()
    est = estimate_derivatives(t, np.sin(t), method="local_poly", window=9)
    assert not est.valid[:4].any() and not est.valid[-4:].any() and est.valid[4:-4].all()


def test_every_non_uniform_estimator_is_covered():
    """savgol is the only estimator that needs uniform steps; every other one is tested above."""
    assert set(DERIVATIVE_METHODS) - {m for m, _, _ in NON_UNIFORM} == {"savgol"}
    with pytest.raises(ValueError, match="uniformly spaced"):
        estimate_derivatives(accelerating_times(), np.ones(45), method="savgol")


# -- every trajectory kind analyses with the defaults -------------------------------------------------
def tiny_spec(trajectory):
    return parse_spec({
        "name": "nonuniform",
        "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 24.0, "focus_distance_mm": 200.0},
        "target": {"textures": ["noise_b100"]},
        "trajectory": {"start_mm": 900.0, "stop_mm": 240.0, "step_mm": 55.0, **trajectory},  # 13 frames
        "render": {"renderer": "reference"},
    })


TRAJECTORIES = {
    "constant_speed": {"speed_mm_s": 10.0},
    "accelerating": {"speed_mm_s": 10.0, "accel_mm_s2": 2.0},
    "decelerating": {"speed_mm_s": 10.0, "accel_mm_s2": -0.07},
    "dt_s": {"dt_s": 0.5},
}


@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
def test_analyze_with_default_options(kind, tmp_path, capsys):
    spec = tiny_spec(TRAJECTORIES[kind])
    dt = np.diff([k[0] for k in spec.kinematics()])
    assert (dt.max() / dt.min() > 1.5) == (kind in ("accelerating", "decelerating"))
    out = tmp_path / kind
    render_dataset(spec, out, progress=False)
    assert main(["analyze", str(out)]) == 0
    a = json.loads((out / "analysis.json").read_text())
    assert a["config"]["alt_method"] == "local_poly"
    e = a["textures"]["noise_b100"]
    for label in ("causal_poly", "local_poly"):
        est = e["estimators"][label]
        for key in ("vtc_measured", "tvtc_measured"):
            finite = [v for v in est[key] if v is not None]
            assert finite and all(np.isfinite(finite)), (label, key)
    # local_poly reports the centre of a 13-frame path (window 11): frames 5, 6 and 7
    assert [i for i, v in enumerate(e["estimators"]["local_poly"]["vtc_measured"]) if v is not None] == [5, 6, 7]
    # the centred estimate has the theory's sign and scale (a single realisation at 55 mm steps scatters, 0.2-1.1; the
    # paper's causal 6th-order fit on 7-13 samples is too noisy for such a check)
    r = [m / t for m, t in zip(e["estimators"]["local_poly"]["vtc_measured"], e["vtc_theory"]) if m is not None]
    assert all(0.0 < x < 3.0 for x in r), r
