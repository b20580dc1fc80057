"""Time-to-collision (Meyer): closed form, affine estimator, Kalman filter, direct method, sequences."""

import numpy as np
import pytest
from scipy import ndimage

from vtcsuite.analysis.ttc import (Intrinsics, affine_from_coefficients, coefficients_from_affine, estimate_affine,
                                   first_order_coefficients, kalman_cv, recover_v0, ttc_direct_horn,
                                   ttc_from_structure, ttc_two_over_div, u0_dot)
from vtcsuite.scenes.sequence import load_sequence_spec, parse_sequence_spec
from vtcsuite.scenes.spec import SpecError

K = Intrinsics(300.0, 280.0, 64.0, 48.0)


def smooth_texture(n=256, seed=0, sigma=2.5):
    img = ndimage.gaussian_filter(np.random.default_rng(seed).random((n, n)), sigma, mode="wrap")
    return (img - img.mean()) / img.std()


class TestClosedForm:
    @pytest.mark.parametrize("U,W,A,B,C,Z0,ZX,ZY", [
        (-125.0, -250.0, 0.0, 0.0, 0.0, 700.0, np.tan(np.radians(17)), 0.0),
        (80.0, -300.0, 0.01, -0.02, 0.03, 450.0, -0.2, 0.35),
        (-10.0, 120.0, -0.05, 0.04, -0.01, 1200.0, 0.5, -0.4),
    ])
    def test_recovers_known_parameters_exactly(self, U, W, A, B, C, Z0, ZX, ZY):
        """Coefficients made by Eq. 4 (V = 0) and u0' (Subbarao-Waxman) give back U/Z0, W/Z0, Z_X, Z_Y."""
        c = first_order_coefficients(U, 0.0, W, A, B, C, Z0, ZX, ZY)
        rec = recover_v0(*c, u0_dot(U, 0.0, W, A, B, C, Z0, ZX, ZY))
        assert rec["U_over_Z0"] == pytest.approx(U / Z0, rel=1e-12)
        assert rec["W_over_Z0"] == pytest.approx(W / Z0, rel=1e-12)
        assert rec["Z_X"] == pytest.approx(ZX, rel=1e-10, abs=1e-14)
        assert rec["Z_Y"] == pytest.approx(ZY, rel=1e-10, abs=1e-14)
        xt, yt = 0.12, -0.07
        Z = Z0 / (1 - ZX * xt - ZY * yt)  # depth of the plane point seen at (x~, y~)
        assert ttc_from_structure(rec["W_over_Z0"], rec["Z_X"], rec["Z_Y"], xt, yt) == pytest.approx(-Z / W, rel=1e-10)

    def test_affine_parametrisation_roundtrip(self):
        c = first_order_coefficients(30.0, 0.0, -200.0, 0.01, 0.02, 0.03, 500.0, 0.1, -0.2)
        np.testing.assert_allclose(coefficients_from_affine(affine_from_coefficients(c, K), K), c, rtol=1e-12)

    def test_degenerate_W_zero(self):
        c = first_order_coefficients(50.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 0.2, 0.1)
        rec = recover_v0(*c, u0_dot(50.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 0.2, 0.1))
        assert rec["W_over_Z0"] == 0 and np.isnan(rec["U_over_Z0"]) and np.isnan(rec["Z_X"]) and np.isnan(rec["Z_Y"])
        assert np.isinf(ttc_from_structure(rec["W_over_Z0"], rec["Z_X"], rec["Z_Y"]))

    def test_degenerate_U_zero(self):
        c = first_order_coefficients(0.0, 0.0, -200.0, 0.0, 0.0, 0.0, 500.0, 0.2, 0.1)
        rec = recover_v0(*c, u0_dot(0.0, 0.0, -200.0, 0.0, 0.0, 0.0, 500.0, 0.2, 0.1))
        assert rec["W_over_Z0"] == pytest.approx(-0.4) and np.isnan(rec["Z_X"]) and np.isnan(rec["Z_Y"])
        assert ttc_from_structure(rec["W_over_Z0"], rec["Z_X"], rec["Z_Y"]) == pytest.approx(2.5)  # centre: fine
        assert np.isnan(ttc_from_structure(rec["W_over_Z0"], rec["Z_X"], rec["Z_Y"], 0.1, 0.0))  # off-centre: not

    def test_two_over_div_exact_only_fronto_parallel(self):
        c = first_order_coefficients(-125.0, 0.0, -250.0, 0, 0, 0, 700.0, 0.0, 0.0)
        assert ttc_two_over_div(c[2], c[5]) == pytest.approx(700.0 / 250.0)
        c = first_order_coefficients(-125.0, 0.0, -250.0, 0, 0, 0, 700.0, np.tan(np.radians(17)), 0.0)
        assert abs(ttc_two_over_div(c[2], c[5]) / 2.8 - 1) > 0.05


def test_affine_estimator_recovers_known_warp():
    """I1(A(x)) = I0(x) for a known affine map A(x) = x + v(x): the estimate equals a."""
    tex = smooth_texture()
    H, W = 96, 128
    Kc = Intrinsics(200.0, 200.0, 64.0, 48.0)
    a = np.array([2.7, 0.02, -0.015, -1.9, 0.01, 0.025])  # px per frame, with coordinates from the principal point
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x, y = xx + 0.5 - Kc.xc, yy + 0.5 - Kc.yc
    off = 64.0
    I0 = ndimage.map_coordinates(tex, [yy + off, xx + off], order=3, mode="wrap")
    B = np.array([[1 + a[1], a[2]], [a[4], 1 + a[5]]])
    Binv = np.linalg.inv(B)
    px = Binv[0, 0] * (x - a[0]) + Binv[0, 1] * (y - a[3])
    py = Binv[1, 0] * (x - a[0]) + Binv[1, 1] * (y - a[3])
    I1 = ndimage.map_coordinates(tex, [py + Kc.yc - 0.5 + off, px + Kc.xc - 0.5 + off], order=3, mode="wrap")
    est = estimate_affine(I0, I1, Kc, levels=3, iterations=8, roi_fraction=0.7)
    np.testing.assert_allclose(est[[0, 3]], a[[0, 3]], atol=0.02)
    np.testing.assert_allclose(est[[1, 2, 4, 5]], a[[1, 2, 4, 5]], atol=1e-3)


def test_kalman_tracks_a_ramp():
    t = np.arange(60) * 0.1
    rng = np.random.default_rng(3)
    z = 3.0 + 2.0 * t + 0.05 * rng.standard_normal(t.size)
    a, a_dot = kalman_cv(t, z, q=1e-4, r=0.05**2)
    assert abs(a_dot[-10:].mean() - 2.0) < 0.05
    assert np.max(np.abs(a[-20:] - (3.0 + 2.0 * t[-20:]))) < 0.06
    assert np.std(a[-20:] - (3 + 2 * t[-20:])) < 0.05  # smoother than the measurements


def van_loan_discretisation(dt, q):
    """F and Q of the continuous white-acceleration model ``dx/dt = A x + G w`` (``A = [[0, 1], [0, 0]]``,
    ``G = [0, 1]'``, ``E[w w'] = q delta``) by Van Loan's matrix exponential (1978): an independent
    route to the ``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` that kalman_cv writes in closed form."""
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    G = np.array([[0.0], [1.0]])
    M = np.block([[-A, q * G @ G.T], [np.zeros((2, 2)), A.T]]) * dt
    C = expm(M)
    F = C[2:, 2:].T
    return F, F @ C[:2, 2:]


@pytest.mark.parametrize("q,r,dt", [(0.01, 1e-4, 0.05), (0.01, 1e-4, 0.06), (1e-4, 0.05**2, 0.1), (3.0, 0.2, 1.0)])
def test_kalman_steady_state_is_the_riccati_solution(q, r, dt):
    """After many steps at a constant dt the filter's prior covariance, gain and posterior covariance
    equal the steady state of the discrete algebraic Riccati equation (``solve_discrete_are`` on the
    same F, H = [1, 0], Q, R; the filtering DARE is the control one with A = F', B = H')."""
    from scipy.linalg import solve_discrete_are

    F, Q = van_loan_discretisation(dt, q)
    np.testing.assert_allclose(F, [[1.0, dt], [0.0, 1.0]], rtol=0, atol=1e-14)
    np.testing.assert_allclose(Q, q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), rtol=1e-12)
    H = np.array([[1.0, 0.0]])
    P_inf = solve_discrete_are(F.T, H.T, Q, np.array([[r]]))  # steady prior (predicted) covariance
    K_inf = (P_inf @ H.T / (H @ P_inf @ H.T + r)).ravel()
    P_post_inf = (np.eye(2) - np.outer(K_inf, H)) @ P_inf

    n = 1000  # the slowest case here is steady to 1e-12 after about 260 steps
    t = np.arange(n) * dt
    z = np.random.default_rng(4).standard_normal(n)  # the covariance recursion does not depend on z
    a, a_dot, gain, prior, post = kalman_cv(t, z, q=q, r=r, return_state=True)
    np.testing.assert_allclose(prior[-1], P_inf, rtol=1e-8, atol=1e-8 * np.abs(P_inf).max())
    np.testing.assert_allclose(gain[-1], K_inf, rtol=1e-8)
    np.testing.assert_allclose(post[-1], P_post_inf, rtol=1e-8, atol=1e-8 * np.abs(P_post_inf).max())
    # the start-up is not already the steady state (the check could fail), and the default outputs
    # are those of the call without return_state
    assert np.abs(gain[1] - K_inf).max() > 1e-3 * np.abs(K_inf).max()
    a0, a_dot0 = kalman_cv(t, z, q=q, r=r)
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(a_dot, a_dot0)


def test_direct_method_exact_on_expanding_image():
    """E(x, t) = f(x / s(t)) about the principal point with s = Z0 / Z(t): 1/TTC = -sum(G Et)/sum(G^2)."""
    tex = smooth_texture(512, seed=5, sigma=4.0)
    H, W = 96, 128
    Kc = Intrinsics(200.0, 200.0, 64.0, 48.0)
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x, y = xx + 0.5 - Kc.xc, yy + 0.5 - Kc.yc
    Z0, Wv, dt = 1000.0, -100.0, 0.02  # TTC 10 s at the pair's mid-time

    def frame(t):
        s = Z0 / (Z0 + Wv * t)
        return ndimage.map_coordinates(tex, [y / s + 256, x / s + 256], order=3, mode="wrap")

    est = ttc_direct_horn(frame(-dt / 2), frame(dt / 2), dt, Kc)
    assert est == pytest.approx(10.0, rel=0.01)


class TestSequences:
    def test_ground_truth_of_the_poster(self):
        s = load_sequence_spec("ttc_poster")
        g = s.ground_truth()
        assert g[0]["Z0_mm"] == pytest.approx(700.0)
        assert g[0]["Z_X"] == pytest.approx(np.tan(np.radians(17)), rel=1e-9) and g[0]["Z_Y"] == pytest.approx(0, abs=1e-12)
        assert g[0]["ttc_centre_s"] == pytest.approx(2.8)
        # pure translation: the plane keeps its orientation and Z0 falls by W dt per frame plus the slant term
        k = 10
        t = g[k]["time_s"]
        X = -125.0 * t  # the plane's origin moves along x; Z0 at the axis follows Z = Zc + Z_X (0 - X)
        Zc = 700.0 - 250.0 * t
        assert g[k]["Z0_mm"] == pytest.approx(Zc - np.tan(np.radians(17)) * X, rel=1e-9)

    def test_rendered_ttc_channel_matches_plane_equation(self, tmp_path):
        from vtcsuite.render.sequence import render_sequence_frame
        s = load_sequence_spec("ttc_poster").with_overrides({("camera", "resolution_px"): [64, 48],
                                                             ("camera", "fx_px"): 80.0, ("camera", "fy_px"): 80.0})
        g = s.ground_truth()[5]
        Y, ttc = render_sequence_frame(s, 5)
        Kc = s.intrinsics
        yy, xx = np.mgrid[0:48, 0:64].astype(float)
        xt, yt = (xx + 0.5 - Kc.xc) / Kc.fx, (yy + 0.5 - Kc.yc) / Kc.fy
        Z = g["Z0_mm"] / (1 - g["Z_X"] * xt - g["Z_Y"] * yt)  # Eq. 2 with X = x~ Z, Y = y~ Z
        np.testing.assert_allclose(ttc, -Z / g["W_mm_s"], rtol=1e-5)
        assert Y.dtype == np.float32 and 0 < Y.mean() < 1

    def test_poster_pipeline_small(self, tmp_path):
        """Small poster-like run: affine_kalman within 5 % and better than 2/div on the slanted wall."""
        from vtcsuite.analysis.ttc_pipeline import analyze_sequence
        from vtcsuite.render.sequence import render_sequence
        from vtcsuite.datasets import verify_sequence
        s = load_sequence_spec("ttc_poster").with_overrides({
            ("camera", "resolution_px"): [128, 96], ("camera", "fx_px"): 150.0, ("camera", "fy_px"): 150.0,
            ("motion", "frames"): 14, ("motion", "dt_s"): 0.1, ("render", "supersample"): 2})
        render_sequence(s, tmp_path / "seq", progress=False)
        assert verify_sequence(tmp_path / "seq") == ([], [])
        r = analyze_sequence(tmp_path / "seq")
        m = r["metrics"]
        assert m["affine_kalman"]["median_rel_err"] < 0.05
        assert m["affine_kalman"]["median_rel_err"] < m["two_over_div"]["median_rel_err"]

    @pytest.mark.parametrize("patch,match", [
        ({("motion", "frames"): 2}, "motion.frames must be >= 3"),
        ({("camera", "model"): "fisheye"}, "camera.model must be one of pinhole, thinlens"),
        ({("motion", "velocity_mm_s"): [1, 2]}, r"motion.velocity_mm_s must be a \[U, V, W\]"),
        ({("camera", "model"): "thinlens"}, "needs camera.aperture_radius_mm"),
    ])
    def test_bad_sequence_specs(self, patch, match):
        with pytest.raises(SpecError, match=match):
            load_sequence_spec("ttc_poster").with_overrides(patch)

    def test_unknown_key(self):
        import copy
        d = copy.deepcopy(load_sequence_spec("ttc_poster").data)
        d["motion"]["speed"] = 3
        with pytest.raises(SpecError, match="unknown key motion.speed = 3"):
            parse_sequence_spec(d, source="x.toml")


def test_cli_ttc_and_verify(tmp_path, capsys):
    from vtcsuite.cli import main
    spec = tmp_path / "s.toml"
    spec.write_text('name = "small"\nkind = "sequence"\n[camera]\nresolution_px = [96, 72]\nfx_px = 120.0\nfy_px = 120.0\n'
                    '[target]\ntexture = "pebbles"\ntexel_mm = 0.5\n[motion]\nstart_distance_mm = 800.0\nframes = 6\n'
                    'dt_s = 0.1\nvelocity_mm_s = [0.0, 0.0, -200.0]\n[render]\nsupersample = 2\n')
    assert main(["ttc", str(spec), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "ttc.json").is_file()
    assert main(["verify", str(tmp_path / "o")]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(spec.read_text().replace("frames = 6", "frames = 2"))
    assert main(["ttc", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "motion.frames must be >= 3, got 2" in capsys.readouterr().err


@pytest.mark.mitsuba
def test_mitsuba_sequence_frame_matches_reference(mitsuba_variant):
    """Mitsuba's pinhole frame of the moving plane against the exact reference: same image (orientation,
    scale, texture placement), mean difference consistent with zero; the thin lens blurs it."""
    from vtcsuite.render.sequence import render_sequence_frame, render_sequence_frame_mitsuba
    s = load_sequence_spec("ttc_poster").with_overrides({
        ("render", "renderer"): "mitsuba", ("render", "spp"): 64, ("camera", "resolution_px"): [96, 72],
        ("camera", "fx_px"): 112.0, ("camera", "fy_px"): 112.0, ("target", "texture"): "noise_b100"})
    for k in (0, 20):
        ref, t_ref = render_sequence_frame(s, k)
        mit, t_mit = render_sequence_frame_mitsuba(s, k, variant=mitsuba_variant)
        d = mit.astype(float) - ref
        assert np.corrcoef(mit.ravel(), ref.ravel())[0, 1] > 0.98
        assert abs(d.mean()) < 4 * d.std() / np.sqrt(d.size)
        np.testing.assert_array_equal(t_mit, t_ref)
    # thin lens focused at 200 mm, plane at 700 mm: blur radius 10 * 112 * (1/200 - 1/700) = 4 px
    thin = s.with_overrides({("camera", "model"): "thinlens", ("camera", "aperture_radius_mm"): 10.0,
                             ("camera", "focus_distance_mm"): 200.0})
    blurred, _ = render_sequence_frame_mitsuba(thin, 0, variant=mitsuba_variant)
    from vtcsuite.analysis import iqm
    assert iqm(blurred) < 0.7 * iqm(render_sequence_frame_mitsuba(s, 0, variant=mitsuba_variant)[0])


def test_sequence_resume_and_refusals(tmp_path):
    """Sequences resume like defocus datasets, refuse another spec's folder, and report corruption."""
    from vtcsuite.datasets import DatasetError, sha256_file, verify_sequence
    from vtcsuite.render.sequence import render_sequence
    s = load_sequence_spec("ttc_nasa").with_overrides({("camera", "resolution_px"): [64, 48], ("camera", "fx_px"): 75.0,
                                                      ("camera", "fy_px"): 75.0, ("motion", "frames"): 6,
                                                      ("render", "supersample"): 1})
    out = tmp_path / "seq"
    assert render_sequence(s, out, progress=False, max_frames=2)["rendered"] == 2
    kept = {p.name: sha256_file(p) for p in (out / "frames").glob("*.exr")}
    assert verify_sequence(out) == ([f"frames/{k:04d}.exr" for k in range(2, 6)], [])
    assert render_sequence(s, out, progress=False)["rendered"] == 4
    assert all(sha256_file(out / "frames" / n) == h for n, h in kept.items())
    assert verify_sequence(out) == ([], [])
    other = s.with_overrides({("motion", "dt_s"): 0.07})
    with pytest.raises(DatasetError, match="different spec"):
        render_sequence(other, out, progress=False)
    assert verify_sequence(out) == ([], [])
    victim = out / "frames" / "0003.exr"
    victim.write_bytes(victim.read_bytes()[:50])
    assert verify_sequence(out) == ([], ["frames/0003.exr"])
    assert render_sequence(s, out, progress=False)["rendered"] == 1
