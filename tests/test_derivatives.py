"""Derivative estimators against exact derivatives of closed-form curves."""

import numpy as np
import pytest

from vtcsuite.analysis import (DERIVATIVE_METHODS, estimate_derivatives, measured_tvtc, measured_vtc, tvtc,
                               vtc)
from vtcsuite.analysis.appendix_c import paper_trajectory

# (method, params, degree it reproduces exactly, start-up samples reported as NaN, trailing NaN)
EXACT_CASES = [
    ("causal_poly", {}, 6, 6, 0),
    ("causal_poly", {"order": 4, "window": 12}, 4, 4, 0),
    ("causal_window", {}, 2, 8, 0),
    ("causal_window", {"order": 3, "window": 7}, 3, 6, 0),
    ("savgol", {}, 3, 5, 5),
    ("savgol", {"order": 4, "window": 9}, 4, 4, 4),
    ("local_poly", {}, 3, 5, 5),
    ("local_poly", {"order": 4, "window": 9}, 4, 4, 4),
    ("local_poly", {"order": 1, "window": 5}, 1, 2, 2),
]


def poly_curve(t, degree, seed=3):
    c = np.random.default_rng(seed).normal(size=degree + 1)
    p = np.polynomial.Polynomial(c, domain=[t[0], t[-1]], window=[-1, 1])
    return p(t), p.deriv(1)(t), p.deriv(2)(t)


@pytest.mark.parametrize("method,params,degree,startup,trailing", EXACT_CASES)
def test_exact_on_polynomials(method, params, degree, startup, trailing):
    t = np.linspace(0.0, 35.0, 36)
    y, d1, d2 = poly_curve(t, degree)
    est = estimate_derivatives(t, y, method=method, **params)
    n = t.size
    assert not est.valid[:startup].any() and np.isnan(est.y[:startup]).all()
    assert not est.valid[n - trailing:].any()
    ok = est.valid
    assert ok.sum() == n - startup - trailing
    scale = lambda a: np.max(np.abs(a))  # noqa: E731
    np.testing.assert_allclose(est.y[ok], y[ok], atol=1e-9 * scale(y))
    np.testing.assert_allclose(est.dy[ok], d1[ok], atol=1e-8 * scale(d1))
    np.testing.assert_allclose(est.d2y[ok], d2[ok], atol=1e-7 * scale(d2))


def test_time_scaling_makes_raw_times_harmless():
    """A 6th-order fit on times near 1e6 s gives the same derivatives as near 0 s."""
    t = np.linspace(0.0, 70.0, 71)
    y, d1, d2 = poly_curve(t, 6)
    a = estimate_derivatives(t, y)
    b = estimate_derivatives(t + 1e6, y)
    np.testing.assert_allclose(b.dy[a.valid], a.dy[a.valid], rtol=1e-7, atol=1e-9 * np.abs(d1).max())
    np.testing.assert_allclose(b.d2y[a.valid], a.d2y[a.valid], rtol=1e-6, atol=1e-8 * np.abs(d2).max())


def test_non_uniform_times_causal():
    t = np.cumsum(np.random.default_rng(5).uniform(0.5, 1.5, 40))
    y, d1, d2 = poly_curve(t, 3)
    for method in ("causal_poly", "causal_window"):
        est = estimate_derivatives(t, y, method=method, order=3)
        np.testing.assert_allclose(est.dy[est.valid], d1[est.valid], atol=1e-8 * np.abs(d1).max())


def sigma_model():
    """The paper's trajectory (900 -> 210 mm at 10 mm/s, R0 = 200 mm) and IQM = c / sigma."""
    t, R, Rd, Rdd = paper_trajectory()
    keep = R > 200.0
    t, R, Rd, Rdd = t[keep], R[keep], Rd[keep], Rdd[keep]
    sigma = 37.0 * (1 / 200.0 - 1 / R)
    return t, R, Rd, Rdd, sigma


@pytest.mark.parametrize("method,max_err,median_err", [
    # Measured model (approximation) error on the paper's 10 mm sampling over 300-900 mm, with a
    # margin of about 1.5x: causal_poly 0.121 / 5.5e-4, causal_window 0.135 / 2.0e-2,
    # savgol (order 3, window 11) 2.2e-2 / 8.6e-5. The error peaks at 300 mm, nearest the pole of
    # 1/sigma at R0, where the 10 mm sampling is coarsest relative to the curvature.
    ("causal_poly", 0.18, 1e-3),
    ("causal_window", 0.2, 3e-2),
    ("savgol", 0.035, 1.5e-4),
    ("local_poly", 0.035, 1.5e-4),  # the same fit as savgol on these uniform steps
])
def test_measured_vtc_of_model_iqm_equals_theory(method, max_err, median_err):
    """measured_vtc of IQM = c / sigma(t) (the paper's model case) equals Eq. 1 past start-up."""
    t, R, Rd, _, sigma = sigma_model()
    v = measured_vtc(t, 5.0 / sigma, method=method)
    sel = (R >= 300) & np.isfinite(v)
    assert sel.sum() >= 40
    err = np.abs(v[sel] / vtc(R[sel], Rd[sel], 200.0) - 1)
    assert err.max() < max_err
    assert np.median(err) < median_err


def test_measured_vtc_converges_with_finer_sampling():
    """Halving the step shrinks the model error: the estimator, not the formula, limits accuracy."""
    errs = []
    for step in (10.0, 5.0, 2.5):
        t, R, Rd, _ = paper_trajectory(step_mm=step, dt_s=step / 10.0)
        keep = R > 200
        t, R, Rd = t[keep], R[keep], Rd[keep]
        v = measured_vtc(t, 1.0 / (1 / 200.0 - 1 / R), method="causal_window", order=3, window=9)
        sel = (R >= 300) & np.isfinite(v)
        errs.append(np.max(np.abs(v[sel] / vtc(R[sel], Rd[sel], 200.0) - 1)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 5e-3


def test_measured_tvtc_of_model_iqm_equals_theory():
    t, R, Rd, Rdd, sigma = sigma_model()
    tv = measured_tvtc(t, 1.0 / sigma, method="savgol", order=4, window=9)
    sel = (R >= 300) & np.isfinite(tv)
    err = np.abs(tv[sel] / tvtc(R[sel], Rd[sel], Rdd[sel], 200.0) - 1)
    assert np.median(err) < 1e-4 and err.max() < 0.025  # measured: 6.5e-5 and 1.7e-2 (at 300 mm)


def test_measured_cues_free_of_scale():
    t, R, Rd, _, sigma = sigma_model()
    a = measured_vtc(t, 1.0 / sigma)
    b = measured_vtc(t, 1234.5 / sigma)
    np.testing.assert_allclose(a, b, rtol=1e-9, equal_nan=True)


def test_estimators_share_one_mapping():
    assert set(DERIVATIVE_METHODS) == {"causal_poly", "causal_window", "savgol", "local_poly"}


@pytest.mark.parametrize("params", [{}, {"order": 2, "window": 7}, {"order": 4, "window": 9}, {"order": 5, "window": 13}])
@pytest.mark.parametrize("t0, dt", [(0.0, 1.0), (1e6, 0.5), (3.0, 1e-3)])
def test_local_poly_equals_savgol_on_uniform_times(params, t0, dt):
    """On uniform steps the centred local regression in time is the Savitzky-Golay filter (scipy's
    convolution route), on a noisy non-polynomial series, whatever the time origin and step."""
    rng = np.random.default_rng(11)
    t = t0 + dt * np.arange(60)
    u = np.arange(60.0)
    y = 1.0 / (80.0 - u) + 0.01 * np.sin(0.7 * u) + 1e-3 * rng.standard_normal(60)
    a = estimate_derivatives(t, y, method="local_poly", **params)
    b = estimate_derivatives(t, y, method="savgol", **params)
    np.testing.assert_array_equal(a.valid, b.valid)
    ok = a.valid
    for k, (x, z) in enumerate(((a.y, b.y), (a.dy, b.dy), (a.d2y, b.d2y))):
        scale = np.abs(y).max() / (dt * 5) ** k  # natural scale of the k-th derivative over a window
        np.testing.assert_allclose(x[ok], z[ok], rtol=0, atol=1e-10 * scale)


class TestBadInput:
    def test_unknown_method(self):
        with pytest.raises(ValueError, match="unknown cue estimator 'spline'"):
            estimate_derivatives([0, 1, 2], [1, 2, 3], method="spline")

    def test_non_increasing_time(self):
        with pytest.raises(ValueError, match=r"strictly increasing, got t\[2\]=2.0 >= t\[3\]=2.0"):
            estimate_derivatives([0.0, 1.0, 2.0, 2.0], [1, 2, 3, 4])

    def test_length_mismatch(self):
        with pytest.raises(ValueError, match="same length"):
            measured_vtc([0, 1, 2], [1, 2])

    @pytest.mark.parametrize("kw", [{"order": 0}, {"order": 2.5}, {"order": 6, "window": 5}])
    def test_bad_order_or_window(self, kw):
        with pytest.raises(ValueError, match="order|window"):
            estimate_derivatives(np.arange(20.0), np.arange(20.0), **kw)

    @pytest.mark.parametrize("method", ["savgol", "local_poly"])
    def test_even_centred_window(self, method):
        with pytest.raises(ValueError, match=f"window must be odd for {method}, got window=10"):
            estimate_derivatives(np.arange(20.0), np.arange(20.0), method=method, window=10)

    def test_local_poly_window_too_small(self):
        with pytest.raises(ValueError, match=r"window must be an integer >= 5, got window=3"):
            estimate_derivatives(np.arange(20.0), np.arange(20.0), method="local_poly", order=3, window=3)

    def test_savgol_non_uniform(self):
        with pytest.raises(ValueError, match="uniformly"):
            estimate_derivatives(np.array([0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11, 12.0]), np.arange(12.0),
                                 method="savgol")

    def test_nan_sample_blanks_only_affected_fits(self):
        y = np.arange(30.0) ** 2
        y[10] = np.nan
        est = estimate_derivatives(np.arange(30.0), y, method="causal_window", order=2, window=5)
        assert est.valid[9] and not est.valid[10:15].any() and est.valid[15]


def exact_fit_at_end(ts, ys, order):
    """Value, d/dt and d2/dt2 at ts[-1] of the least-squares polynomial, in exact rational arithmetic
    (normal equations on u = (t - centre) / half, solved by fraction-exact elimination): an independent
    route to what the causal fit computes in floating point."""
    from fractions import Fraction

    t = [Fraction(float(x)) for x in ts]
    y = [Fraction(float(x)) for x in ys]
    c0, h = (t[-1] + t[0]) / 2, (t[-1] - t[0]) / 2
    u = [(x - c0) / h for x in t]
    n = order + 1
    A = [[sum(ui ** (i + j) for ui in u) for j in range(n)] + [sum(yi * ui**i for ui, yi in zip(u, y))]
         for i in range(n)]
    for i in range(n):
        for r in range(i + 1, n):
            f = A[r][i] / A[i][i]
            A[r] = [a - f * b for a, b in zip(A[r], A[i])]
    c = [Fraction(0)] * n
    for i in reversed(range(n)):
        c[i] = (A[i][n] - sum(A[i][j] * c[j] for j in range(i + 1, n))) / A[i][i]
    return (float(sum(c)), float(sum(k * c[k] for k in range(n)) / h),
            float(sum(k * (k - 1) * c[k] for k in range(n)) / h**2))


@pytest.mark.parametrize("params", [{}, {"order": 4, "window": 9}, {"order": 8}])
def test_causal_fit_equals_the_exact_least_squares_fit(params):
    """On a noisy, non-polynomial series with uneven steps, every reported value of the causal fit
    (growing or sliding window) is the exact least-squares fit of its window evaluated at its end,
    to rounding; the start-up instants are NaN."""
    rng = np.random.default_rng(8)
    t = 20.0 + np.cumsum(rng.uniform(0.5, 1.5, 22))
    y = 1.0 / (t - 15.0) + 0.01 * rng.standard_normal(t.size)
    est = estimate_derivatives(t, y, method="causal_poly", **params)
    order, window = params.get("order", 6), params.get("window")
    assert not est.valid[:order].any() and est.valid[order:].all()
    for i in range(order, t.size):
        lo = 0 if window is None else max(0, i - window + 1)
        half = 0.5 * (t[i] - t[lo])
        ref = exact_fit_at_end(t[lo:i + 1], y[lo:i + 1], order)
        got = (est.y[i], est.dy[i], est.d2y[i])
        for k in range(3):
            scale = max(abs(ref[0]), np.abs(y).max()) / half**k  # natural scale of the k-th derivative
            assert abs(got[k] - ref[k]) <= 1e-10 * scale, (i, k, got[k], ref[k])
