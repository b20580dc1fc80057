"""Windows (fixations) as the analysis unit: grid geometry against a brute-force pixel count, every
refusal naming the window and the value, per-window IQMs against a loop of the direct Eq. 3, and
per-window cues against the closed form and against the whole-frame analysis of a reference render."""

import numpy as np
import pytest

from vtcsuite.analysis.cues import tvtc, vtc
from vtcsuite.analysis.derivatives import estimate_derivatives
from vtcsuite.analysis.iqm import iqm, iqm_reference
from vtcsuite.analysis.pipeline import analyze_series, evaluation_range
from vtcsuite.analysis.windows import (
    Window,
    WindowIQMs,
    analyze_windows,
    box_windows,
    check_window,
    grid_windows,
    window_iqms,
    windows_table_rows,
)
from vtcsuite.imaging import blur_radius


# -- geometry ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("W, H, grid, Lc, Lr, margin", [
    (64, 64, (2, 2), 5, 4, None),
    (97, 61, (3, 2), 5, 4, None),      # sizes that do not divide: windows differ by 1 px
    (128, 72, (5, 3), 3, 2, None),     # non-square frame, more columns than rows
    (80, 80, (1, 1), 5, 4, 9),         # one window inside a wider margin
    (90, 70, (4, 3), 2, 3, (7, 5)),    # margin given as (columns, rows)
])
def test_grid_tiles_the_inner_frame(W, H, grid, Lc, Lr, margin):
    """Brute force: paint every window's pixels into a count map; each inner pixel is covered once."""
    wins = grid_windows(W, H, grid, Lc=Lc, Lr=Lr, margin_px=margin)
    mc, mr = (Lc, Lr) if margin is None else ((margin, margin) if np.ndim(margin) == 0 else margin)
    count = np.zeros((H, W), int)
    for w in wins:
        r0, r1, c0, c1 = w.box_px
        for r in range(r0, r1):
            for c in range(c0, c1):
                count[r, c] += 1
    inner = np.zeros((H, W), bool)
    inner[mr:H - mr, mc:W - mc] = True
    assert np.all(count[inner] == 1)          # union = inner area, no overlap
    assert np.all(count[~inner] == 0)         # nothing in the margin
    assert len(wins) == grid[0] * grid[1]
    assert len({w.name for w in wins}) == len(wins)
    widths = [w.size_px[0] for w in wins]
    heights = [w.size_px[1] for w in wins]
    assert max(widths) - min(widths) <= 1 and max(heights) - min(heights) <= 1
    # row-major names: r{row}c{col}, the column index grows with the box's columns
    by_name = {w.name: w for w in wins}
    for j in range(grid[1]):
        for i in range(grid[0]):
            w = by_name[f"r{j}c{i}"]
            assert w.box_px[2] == min(x.box_px[2] for x in wins if x.name.endswith(f"c{i}"))
            assert w.box_px[0] == min(x.box_px[0] for x in wins if x.name.startswith(f"r{j}"))


def test_centre_is_the_mean_of_the_pixel_centres():
    """Pixel (col, row) has its centre at (col + 0.5, row + 0.5): the box centre is their mean."""
    for box in [(10, 20, 30, 41), (0, 9, 0, 11), (3, 40, 7, 8)]:
        w = Window("x", box)
        rows, cols = np.mgrid[box[0]:box[1], box[2]:box[3]]
        assert w.centre_px == pytest.approx((float(np.mean(cols + 0.5)), float(np.mean(rows + 0.5))), abs=1e-12)


def test_box_windows_take_the_spec_form():
    """[x0, y0, x1, y1] (x = column) becomes (row_start, row_stop, col_start, col_stop), named w0, w1, ..."""
    wins = box_windows([[5, 4, 20, 30], [30, 10, 59, 25]], 64, 48, Lc=5, Lr=4)
    assert [w.name for w in wins] == ["w0", "w1"]
    assert wins[0].box_px == (4, 30, 5, 20) and wins[1].box_px == (10, 25, 30, 59)
    assert wins[1].centre_px == (44.5, 17.5)


# -- refusals ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("box, words", [
    ([20, 10, 20, 30], ["'w0'", "empty", "0 columns", "64x48"]),
    ([30, 10, 20, 30], ["'w0'", "empty", "64x48"]),
    ([2, 10, 20, 30], ["'w0'", "cols [2, 20)", "3 px past the left edge", "64x48"]),
    ([10, 1, 30, 30], ["'w0'", "rows [1, 30)", "3 px past the top edge"]),
    ([10, 10, 62, 30], ["'w0'", "3 px past the right edge"]),
    ([10, 10, 30, 48], ["'w0'", "4 px past the bottom edge"]),
    ([10, 10, 18, 30], ["'w0'", "8x20 px", "11x9", "short by 3 columns"]),
])
def test_box_refusals_name_the_window_and_the_value(box, words):
    with pytest.raises(ValueError) as e:
        box_windows([box], 64, 48, Lc=5, Lr=4)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_second_box_is_named_in_its_refusal():
    with pytest.raises(ValueError, match=r"window 'w1' .*past the right edge"):
        box_windows([[10, 10, 30, 30], [40, 10, 64, 30]], 64, 48, Lc=5, Lr=4)


@pytest.mark.parametrize("box", [[1.5, 10, 30, 30], [10, 10, 30], "abcd", [True, 10, 30, 30]])
def test_box_must_be_four_integers(box):
    with pytest.raises(ValueError, match=r"window 'w0': box must be four integers .*64x48"):
        box_windows([box], 64, 48, Lc=5, Lr=4)


def test_grid_too_fine_for_the_offsets():
    """56 inner columns in 6 windows are 9 px wide, under 2 Lc + 1 = 11."""
    with pytest.raises(ValueError) as e:
        grid_windows(66, 64, (6, 2), Lc=5, Lr=4)
    msg = str(e.value)
    assert "(6, 2)" in msg and "'r0c0'" in msg and "9x28 px" in msg and "11x9" in msg and "short by 2 columns" in msg
    grid_windows(66, 64, (5, 2), Lc=5, Lr=4)  # 11 px wide: accepted


def test_grid_margin_smaller_than_the_offsets_leaves_the_frame():
    with pytest.raises(ValueError, match=r"'r0c0'.*64x64.*2 px past the top edge, 3 px past the left edge"):
        grid_windows(64, 64, (2, 2), Lc=5, Lr=4, margin_px=2)


@pytest.mark.parametrize("grid, word", [((2.0, 2), "n_cols=2.0"), ((2, 0), "n_rows=0"), ((-1, 2), "n_cols=-1"),
                                        ((True, 2), "n_cols=True"), ((2,), "grid=(2,)")])
def test_grid_counts_must_be_positive_integers(grid, word):
    with pytest.raises(ValueError, match=r"grid") as e:
        grid_windows(64, 64, grid, Lc=5, Lr=4)
    assert word in str(e.value)


def test_check_window_against_another_frame_size():
    w = Window("fix", (4, 40, 5, 60))
    assert check_window(w, 65, 48, Lc=5, Lr=4) is w
    with pytest.raises(ValueError, match=r"'fix'.*64x48.*1 px past the right edge"):
        check_window(w, 64, 48, Lc=5, Lr=4)


# -- window IQMs ------------------------------------------------------------------------------------
def _frames(n, H, W, seed):
    rng = np.random.default_rng(seed)
    return rng.random((n, H, W))


def test_window_iqms_equal_a_loop_of_the_direct_definition():
    H, W, Lc, Lr = 40, 52, 3, 2
    imgs = _frames(3, H, W, 0)
    a, b = imgs + 0.1 * _frames(3, H, W, 1), imgs - 0.1 * _frames(3, H, W, 2)
    wins = grid_windows(W, H, (3, 2), Lc=Lc, Lr=Lr) + box_windows([[3, 2, 20, 15]], W, H, Lc=Lc, Lr=Lr)
    got = window_iqms(imgs, wins, Lc=Lc, Lr=Lr, halves=(a, list(b)))  # arrays or sequences of 2-D images
    ref = {k: np.array([[iqm_reference(im, Lc=Lc, Lr=Lr, window=w.box_px) for im in s] for w in wins])
           for k, s in (("m", imgs), ("a", a), ("b", b))}
    assert got.raw.shape == (len(wins), 3)
    np.testing.assert_allclose(got.raw, ref["m"], rtol=1e-12)
    np.testing.assert_allclose(got.debiased, 2 * ref["m"] - 0.5 * (ref["a"] + ref["b"]), rtol=1e-12)
    assert got.series() is got.debiased and got.series("raw") is got.raw


def test_window_iqms_without_halves_and_refusals():
    imgs = _frames(2, 30, 30, 3)
    wins = grid_windows(30, 30, (2, 2), Lc=2, Lr=2)
    got = window_iqms(list(imgs), wins, Lc=2, Lr=2)
    assert got.debiased is None and got.series() is got.raw
    with pytest.raises(ValueError, match="halves"):
        got.series("debiased")
    with pytest.raises(ValueError, match=r"'big'.*30x30"):
        window_iqms(imgs, [Window("big", (0, 30, 0, 30))], Lc=2, Lr=2)
    with pytest.raises(ValueError, match=r"halves\[1\] has 1 frames, images has 2"):
        window_iqms(imgs, wins, Lc=2, Lr=2, halves=(imgs, imgs[:1]))
    with pytest.raises(ValueError, match=r"images must be \(n_frames, H, W\).*\(30, 30\)"):
        window_iqms(imgs[0], wins, Lc=2, Lr=2)


def test_grid_iqms_average_to_the_whole_frame_iqm():
    """The IQM is a mean over window pixels: windows tiling the default window (margin = the offsets)
    average, weighted by their areas, to the whole-frame IQM (float32 images: float32 row sums)."""
    imgs = _frames(2, 48, 64, 4).astype(np.float32)
    wins = grid_windows(64, 48, (3, 2), Lc=5, Lr=4)
    n = np.array([w.size_px[0] * w.size_px[1] for w in wins], float)
    got = window_iqms(imgs, wins, Lc=5, Lr=4).raw
    whole = np.array([iqm(im, Lc=5, Lr=4) for im in imgs])
    np.testing.assert_allclose(n @ got / n.sum(), whole, rtol=1e-7)


# -- cues per window --------------------------------------------------------------------------------
def test_theory_per_window_uses_that_windows_range():
    """Two windows, two Z histories (an approach at constant speed, a decelerating one): each window's
    theory is the closed form of Eqs. 1-2 at its own Z, and its evaluation range follows its own blur."""
    R0, k, Lc, Lr = 200.0, 2866.0, 5, 4
    t = np.linspace(0.0, 20.0, 41)
    Z = np.vstack([900.0 - 30.0 * t, 1500.0 - 80.0 * t + 1.5 * t**2])
    Zd = np.vstack([np.full(t.size, -30.0), -80.0 + 3.0 * t])
    Zdd = np.vstack([np.zeros(t.size), np.full(t.size, 3.0)])
    # a measured series that follows the blur as IQM ~ 1/sigma: measured VTC = theory (exponent 1)
    series = 1.0 / np.abs(blur_radius(Z, R0, k))
    wins = [Window("near", (4, 30, 5, 30)), Window("far", (4, 30, 40, 60))]
    res = analyze_windows(t, wins, Z, Zd, Zdd, R0, series, k_px_mm=k, Lc=Lc, Lr=Lr, method="local_poly")
    for i, r in enumerate(res):
        z, zd, zdd = Z[i], Zd[i], Zdd[i]
        want_v = -R0 * zd / (z * (z - R0))
        want_t = (2 * z * R0 * zd**2 + z * R0**2 * zdd - R0 * z**2 * zdd - R0**2 * zd**2) / (z**2 * (z - R0) ** 2)
        np.testing.assert_allclose(r["vtc_theory"], want_v, rtol=1e-12)
        np.testing.assert_allclose(r["tvtc_theory"], want_t, rtol=1e-12)
        sigma = k * np.abs(1 / R0 - 1 / z)
        np.testing.assert_allclose(r["blur_radius_px"], sigma, rtol=1e-12)
        lo, hi = r["metrics"]["eval_range_mm"]
        assert lo == pytest.approx(min(z[(sigma >= max(Lc, Lr)) & (np.arange(t.size) >= 5) & (np.arange(t.size) < t.size - 5)]))
        assert hi == pytest.approx(max(z[5:-5]))
        # 1/sigma has measured VTC = theory up to the local fit's truncation error (cubic, 11 samples)
        assert r["metrics"]["vtc_ratio_median"] == pytest.approx(1.0, abs=1e-3)
        assert r["evaluated"] and r["name"] == wins[i].name and r["centre_px"] == wins[i].centre_px
    assert not np.allclose(res[0]["vtc_theory"], res[1]["vtc_theory"])  # the two windows differ


def test_windows_where_nothing_qualifies_are_kept_with_the_reason():
    R0, k = 200.0, 2866.0
    t = np.arange(20.0)
    Z = np.vstack([np.linspace(900, 400, 20), np.linspace(190, 150, 20),   # normal; all inside R0
                   np.linspace(205, 202, 20)])                             # beyond R0, blur < 5 px
    Zd = np.gradient(Z, t, axis=1)
    wins = grid_windows(64, 64, (3, 1), Lc=5, Lr=4)
    res = analyze_windows(t, wins, Z, Zd, np.zeros_like(Z), R0, np.exp(-0.05 * t) * np.ones((3, 1)),
                          k_px_mm=k, Lc=5, Lr=4)
    assert res[0]["evaluated"] and res[0]["metrics"]["n_frames"] > 0
    assert not res[1]["evaluated"] and res[1]["metrics"]["n_frames"] == 0
    assert "Z <= R0 = 200 mm at every frame" in res[1]["why"] and np.all(np.isnan(res[1]["vtc_theory"]))
    assert not res[2]["evaluated"] and "no frame qualifies" in res[2]["why"]
    rows = windows_table_rows(res)
    assert [r["window"] for r in rows] == ["r0c0", "r0c1", "r0c2"]
    assert rows[1]["Z_min_mm"] == 150.0 and rows[1]["Z_max_mm"] == 190.0 and rows[1]["n_frames"] == 0
    assert rows[1]["vtc_ratio_median"] is None and "Z <= R0" in rows[1]["why"] and rows[0]["why"] == ""
    assert (rows[0]["centre_col_px"], rows[0]["centre_row_px"]) == wins[0].centre_px


def test_analyze_windows_refuses_misshapen_arrays():
    t = np.arange(10.0)
    wins = [Window("a", (4, 20, 5, 20))]
    Z = np.linspace(900, 500, 10)[None]
    with pytest.raises(ValueError, match=r"Z_dot_mm_s must have shape \(n_windows, n_frames\) = \(1, 10\), got \(10,\)"):
        analyze_windows(t, wins, Z, Z[0], Z, 200.0, Z, k_px_mm=1000.0, Lc=5, Lr=4)
    with pytest.raises(ValueError, match="k_px_mm"):
        analyze_windows(t, wins, Z, Z, Z, 200.0, Z, k_px_mm=-1.0, Lc=5, Lr=4)


def test_fronto_parallel_reference_render_every_window_sees_the_plane():
    """Reference renderer, 64 px, fronto-parallel plane: every window's Z is the plane's R.

    Per window the theory and the evaluation range equal those of the single-window analysis
    exactly. The measured ratio of one window is not close to the whole frame's by any fixed
    tolerance: each 29x30 px window holds different texture content, and that content entering and
    leaving as the magnification changes scatters one window's ratio widely (measured: medians
    0.45, 0.68, 1.02, 1.03 against 0.88 for the whole frame, noise_b100, a = 16 mm; physics notes:
    0.3-1.6 frame to frame). What ties them is exact: the grid tiles the whole frame's window, so
    the whole IQM is the area-weighted mean of the window IQMs, the derivative estimators are linear
    in the series, and the whole-frame measured VTC is the mean of the window VTCs weighted by
    ``n_w IQM_w`` -- to float rounding (float32 renders, the IQM's row sums in float32: measured
    residual 1.1e-7 of the VTC scale, and 5e-9 relative on the IQM; the tolerances are 1e-6 and
    1e-7). Hence, with positive
    weights, the whole ratio lies between the smallest and largest window ratio at every frame.
    """
    from vtcsuite.render.reference import render_reference
    from vtcsuite.scenes.spec import load_spec
    from vtcsuite.scenes.textures import load_texture

    Lc, Lr = 3, 2
    spec = load_spec("paper").with_overrides({"iqm.Lc": Lc, "iqm.Lr": Lr}, resolution=64, step_mm=30.0,
                                             renderer="reference", textures=["noise_b100"], aperture_radius_mm=16.0)
    tex = load_texture("noise_b100")
    t, R, Rd, Rdd = (np.array(c) for c in zip(*spec.kinematics()))
    imgs = np.stack([render_reference(spec, tex, r) for r in R])
    wins = grid_windows(spec.width_px, spec.height_px, (2, 2), Lc=Lc, Lr=Lr)
    wi = window_iqms(imgs, wins, Lc=Lc, Lr=Lr)
    n = len(wins)
    res = analyze_windows(t, wins, np.tile(R, (n, 1)), np.tile(Rd, (n, 1)), np.tile(Rdd, (n, 1)),
                          spec.focus_distance_mm, wi, k_px_mm=spec.camera_k_px_mm, Lc=Lc, Lr=Lr)
    R0 = spec.focus_distance_mm
    rule = evaluation_range(R, [spec.blur_radius_px(r) for r in R], t, Lc=Lc, Lr=Lr)
    whole_iqm = np.array([iqm(im, Lc=Lc, Lr=Lr) for im in imgs])
    whole = analyze_series(t, R, Rd, Rdd, R0, whole_iqm, eval_range_mm=rule["eval_range_mm"])
    assert rule["eval_range_mm"] is not None and whole["metrics"]["n_frames"] >= 10
    for r in res:
        np.testing.assert_array_equal(r["vtc_theory"], whole["vtc_theory"])
        np.testing.assert_array_equal(r["tvtc_theory"], whole["tvtc_theory"])
        np.testing.assert_array_equal(r["vtc_theory"], vtc(R, Rd, R0))
        np.testing.assert_array_equal(r["tvtc_theory"], tvtc(R, Rd, Rdd, R0))
        assert r["metrics"]["eval_range_mm"] == rule["eval_range_mm"]
        assert r["metrics"]["n_frames"] == whole["metrics"]["n_frames"]
    area = np.array([w.size_px[0] * w.size_px[1] for w in wins], float)
    np.testing.assert_allclose(area @ wi.raw / area.sum(), whole_iqm, rtol=1e-7)
    vm = np.array([r["vtc_measured"] for r in res])
    y = np.array([estimate_derivatives(t, s, method="causal_poly").y for s in wi.raw])
    wts = area[:, None] * y
    ok = np.isfinite(whole["vtc_measured"])
    assert ok.sum() >= 10 and np.all(wts[:, ok] > 0)
    combined = np.sum(wts[:, ok] * vm[:, ok], axis=0) / np.sum(wts[:, ok], axis=0)
    scale = np.max(np.abs(whole["vtc_measured"][ok]))
    np.testing.assert_allclose(combined, whole["vtc_measured"][ok], rtol=0, atol=1e-6 * scale)
    ratio_w = vm[:, ok] / whole["vtc_theory"][ok]
    ratio = whole["vtc_measured"][ok] / whole["vtc_theory"][ok]
    fin = np.isfinite(ratio)
    assert np.all(ratio[fin] >= ratio_w[:, fin].min(axis=0) - 1e-6) and np.all(ratio[fin] <= ratio_w[:, fin].max(axis=0) + 1e-6)
    assert isinstance(wi, WindowIQMs)
