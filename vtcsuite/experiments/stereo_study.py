"""The stereo study run: range noise and obstacle detectability (seed 001, first part) on rendered pairs.

``vtcsuite stereo SPEC --out DIR`` (:func:`run_stereo`) renders the realisations of a stereo spec
(``kind = "stereo"``, :mod:`vtcsuite.scenes.stereo_spec`; resumable, into ``DIR/dataset``), and for every
analysed pyramid level and matcher:

1. estimates disparity on every realisation (:data:`vtcsuite.analysis.stereo_matching.MATCHERS`);
2. measures the disparity noise against the exact truth (:func:`~vtcsuite.analysis.stereo_matching.
   disparity_statistics`: per-pixel sample standard deviation over realisations and its mode, histogram,
   systematic error, spatial correlation of the errors);
3. converts disparity to depth (:func:`~vtcsuite.analysis.stereo_model.triangulate_depth_mm`) and to height
   above the ground plane along each pixel's ray (the rig's height and pitch), runs the detector
   (:func:`~vtcsuite.analysis.stereo_model.detect_obstacles`) and counts, per obstacle, the realisations in
   which it fires on the obstacle, and on flat ground the windows that fire;
4. sets beside each measured rate, with its 95 % binomial interval (Clopper-Pearson by default,
   :data:`~vtcsuite.analysis.stereo_statistics.INTERVAL_METHODS`), the model's prediction (:func:`~vtcsuite.analysis.stereo_model.
   detection_model`) with the measured modal sigma_d and with the seed's 0.05 px.

It writes ``DIR/results.json`` (strict JSON, every number) and the figures (:data:`FIGURES`):

- ``model_curves.png``: per resolution, P_D (per obstacle height) and the expected false alarms over the
  counted image region against distance, the model with each matcher's modal sigma_d and with 0.05 px,
  the measured points with their 95 % intervals;
- ``sigma_d_histogram.png``: the per-pixel sample std of disparity per resolution and matcher, its mode
  and the seed's 0.05 px;
- ``example_pair.png``: one realisation's pair, disparity, truth, error and the windows that fired;
- ``error_correlation.png``: the correlation of the random disparity errors against lag (x and y);
- ``range_noise.png``: the std of range over realisations on the ground against distance, with
  ``Z^2 sigma_d / (f B)`` and the seed's 25-50 cm at 20 m.

The figures are drawn by :mod:`vtcsuite.experiments.stereo_figures`; ``vtcsuite stereo-report``
(:mod:`vtcsuite.experiments.stereo_report`) runs this study on ``scenes/stereo_gravel.toml`` and formats
its sections from the results. The pure numerics live in :mod:`vtcsuite.analysis.stereo_statistics`
(intervals), :mod:`vtcsuite.analysis.stereo_geometry` (heights along rays, windows) and
:mod:`vtcsuite.analysis.stereo_model` (the model).

Which windows count. The detector's windows tile the frame. A detection of obstacle ``i`` in a
realisation: a window holding one of its pixels fires. A flat-ground trial: a window of ground pixels
only (seen by both cameras, one surface in the REDUCE footprint), outside every obstacle's zone (its
pixels grown by half the largest matching window plus one), with a range at every pixel. Intervals on
detection are binomial over realisations; on false alarms binomial over windows x realisations (too
narrow where errors are correlated; a Student-t interval over the per-realisation rates is given beside
them).
"""

from __future__ import annotations

import inspect
import itertools
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from vtcsuite.analysis.stereo_geometry import (
    ground_distance_mm,
    height_from_depth_mm,
    tile_all,
    tile_any,
    tile_mean,
    tiles,
    visible_in_right,
)
from vtcsuite.analysis.stereo_matching import (
    MATCHERS,
    disparity_quantum_px,
    disparity_statistics,
    sample_std_steps_px,
)
from vtcsuite.analysis.stereo_model import (
    SEED_EXAMPLE,
    depth_sigma_mm,
    detect_obstacles,
    detection_model,
    ground_depth_mm,
    seed_example_assumptions,
    stopping_distance_mm,
    triangulate_depth_mm,
)
from vtcsuite.analysis.stereo_statistics import (
    CONFIDENCE,
    binomial_rate,
    expected_count_interval,
    rate_over_realisations,
)
from vtcsuite.datasets import continued_spec
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.render.stereo_pair import open_stereo_dataset, render_stereo_dataset, stereo_realisations
from vtcsuite.scenes.stereo_spec import (
    GROUND_ID,
    MIN_REALISATIONS,
    StereoSpec,
    camera_rays,
    load_stereo_spec,
    stereo_truth,
)

__all__ = [
    "GROSS_ERROR_PX",
    "MATCHER_CHOICES",
    "DetectorConfig",
    "analyse_level",
    "as_stereo_spec",
    "check_matchable",
    "measure_stereo",
    "model_curves",
    "per_window_fire_probability",
    "run_stereo",
    "search_range_px",
    "seed_example",
    "zone_margin_for",
]

#: ``--matcher`` choices of ``vtcsuite stereo``: every matcher, and ``all``.
MATCHER_CHOICES = (*sorted(MATCHERS), "all")

# -- the detector's configuration -----------------------------------------------------------------
@dataclass(frozen=True)
class DetectorConfig:
    """The simple detector and the bookkeeping of its trials (named configuration, not literals in loops).

    ``threshold_mm`` and ``window_px``: the detector (:func:`vtcsuite.analysis.stereo_model.detect_obstacles`,
    non-overlapping windows tiling the frame). ``region_fraction``: the seed's "reasonably sized image
    window" over which false alarms are counted, as a fraction of the frame: the expected count at a level
    is ``n_windows = region_fraction rows cols / window_px^2``. ``lookahead_mm``: the look-ahead distance
    (horizontal, mm) around which the seed-example band of flat-ground windows lies (within
    ``lookahead_band`` of it, a fraction). :meth:`from_spec` reads all of them from the stereo spec's
    ``[detector]`` table (the look-ahead either given or the model's :func:`~vtcsuite.analysis.stereo_model.
    stopping_distance_mm` of its speed, reaction time and deceleration); ``scenes/stereo_gravel.toml`` holds
    the values that :func:`~vtcsuite.analysis.stereo_model.seed_example_assumptions` fits to the seed's
    example, and :meth:`from_seed` computes them afresh (a check of that file). An obstacle is detected in a realisation when a window holding one of its
    pixels fires. ``zone_margin_px``: its pixels grown by this many pixels (at the level) make its zone:
    ground windows within it are not flat-ground trials (matchers spread an obstacle's disparity over their
    support window), and a fire anywhere in it is reported too (``detected_in_zone``). None: half the largest matching window plus one (:func:`zone_margin_for`).
    ``distance_bins``: the number of distance bins of the false-alarm and range-noise measurements
    (geometric spacing over the ground distances in view).
    """

    threshold_mm: float
    window_px: int
    region_fraction: float
    zone_margin_px: int | None = None
    distance_bins: int = 8
    seed_reference: str = ""
    lookahead_mm: float = SEED_EXAMPLE.lookahead_mm
    lookahead_band: float = 0.1

    @classmethod
    def from_spec(cls, spec) -> DetectorConfig:
        """The detector of ``spec``'s ``[detector]`` table (:class:`vtcsuite.scenes.stereo_spec.Detector`);
        ``ValueError`` naming the spec when it has none."""
        d = spec.detector
        if d is None:
            raise ValueError(f"{spec.source}: no [detector] table: the stereo experiment needs detector.threshold_mm, "
                             "detector.region_fraction and the look-ahead (detector.lookahead_mm, or detector.speed_mm_s, "
                             "detector.reaction_time_s and detector.deceleration_mm_s2); see scenes/stereo_gravel.toml")
        if d.lookahead_mm is not None:
            ahead, how = float(d.lookahead_mm), f"lookahead_mm = {d.lookahead_mm:g}"
        else:
            ahead = float(stopping_distance_mm(d.speed_mm_s, d.reaction_time_s, d.deceleration_mm_s2))
            how = (f"look-ahead {ahead:.0f} mm: stopping distance at {d.speed_mm_s:g} mm/s, reaction "
                   f"{d.reaction_time_s:g} s, {d.deceleration_mm_s2:g} mm/s^2")
        ref = (f"the spec's [detector] ({spec._origin}): threshold {d.threshold_mm:g} mm, window {d.window_px} px, "
               f"region {100 * d.region_fraction:.4g} % of the frame, {how}")
        return cls(threshold_mm=float(d.threshold_mm), window_px=int(d.window_px),
                   region_fraction=float(d.region_fraction), zone_margin_px=d.zone_margin_px,
                   distance_bins=int(d.distance_bins), seed_reference=ref, lookahead_mm=ahead,
                   lookahead_band=float(d.lookahead_band))

    @classmethod
    def from_seed(cls, **overrides) -> DetectorConfig:
        a = seed_example_assumptions()
        (r60, c60) = SEED_EXAMPLE.resolutions_px[0]
        fraction = float(a.n_windows[0]) * a.window_px ** 2 / (r60 * c60)
        ref = (f"seed_example_assumptions(): threshold {a.threshold_mm:.1f} mm, window {a.window_px} px, "
               f"{a.n_windows[0]:.1f} windows at {r60} x {c60} (fitted to the seed's P_D and E[FA])")
        kw = {"threshold_mm": float(a.threshold_mm), "window_px": int(a.window_px), "region_fraction": fraction,
              "seed_reference": ref, "lookahead_mm": float(stopping_distance_mm(
                  SEED_EXAMPLE.speed_mm_s, a.reaction_time_s, a.deceleration_mm_s2))}
        kw.update(overrides)
        return cls(**kw)

    @property
    def band_mm(self) -> tuple[float, float]:
        """``(lo, hi)``: the horizontal distances of the seed-example band, ``lookahead (1 -+ band)``."""
        return (1.0 - self.lookahead_band) * self.lookahead_mm, (1.0 + self.lookahead_band) * self.lookahead_mm

    def n_windows(self, rows_px: int, cols_px: int) -> float:
        """Windows in the counted image region at a ``rows_px x cols_px`` level."""
        return self.region_fraction * rows_px * cols_px / self.window_px ** 2


def _matcher_table(matchers) -> dict:
    """``matchers`` (names of :data:`~vtcsuite.analysis.stereo_matching.MATCHERS`, or a mapping name ->
    function ``(left, right, *, max_disparity_px) -> disparity``) as a name -> function dict."""
    if isinstance(matchers, Mapping):
        return dict(matchers)
    bad = [m for m in matchers if m not in MATCHERS]
    if bad or not list(matchers):
        raise ValueError(f"matchers {list(matchers)!r}: each must be one of {sorted(MATCHERS)}")
    return {m: MATCHERS[m] for m in matchers}


def zone_margin_for(matchers) -> int:
    """Half the largest support window (``block_px`` / ``window_px`` default) of ``matchers``, plus one (px)."""
    sizes = []
    for fn in _matcher_table(matchers).values():
        try:
            params = inspect.signature(fn).parameters
        except (TypeError, ValueError):
            continue
        for key in ("block_px", "window_px"):
            if key in params and isinstance(params[key].default, int):
                sizes.append(params[key].default)
    return max(sizes, default=1) // 2 + 1


#: Error sizes (px) whose exceedance fraction on the ground is reported (gross mismatches, "bad-t" rates).
GROSS_ERROR_PX = (0.5, 1.0, 3.0)



# -- one pyramid level ---------------------------------------------------------------------------------
def _model(spec, level, Z_mm, height_mm, sigma_d_px, det: DetectorConfig, **kw) -> dict | None:
    """:func:`~vtcsuite.analysis.stereo_model.detection_model` at this level with the spec's rig (None when
    ``sigma_d_px`` is not a positive number: the model needs noise)."""
    if sigma_d_px is None or not (sigma_d_px > 0) or not math.isfinite(sigma_d_px):
        return None
    rows, cols = spec.level_shape(level)
    m = detection_model(Z_mm, height_mm, rows_px=rows, cols_px=cols, fov_deg=spec.fov_deg,
                        baseline_mm=spec.baseline_mm, sigma_d_px=float(sigma_d_px),
                        camera_height_mm=spec.camera_height_mm, pitch_deg=spec.pitch_deg,
                        threshold_mm=det.threshold_mm, window_px=det.window_px,
                        n_windows=det.n_windows(rows, cols), level=int(level), **kw)
    keep = ("p_d", "p_fa", "expected_fa", "sigma_h_mm", "sigma_h_obstacle_mm", "sigma_z_mm", "in_view")
    return {k: to_jsonable(m[k]) for k in keep} | {"sigma_d_px": float(sigma_d_px)}



@dataclass
class _Level:
    """What every matcher of one level is scored against (built once per level by :func:`analyse_level`)."""

    spec: object
    level: int
    detector: DetectorConfig
    interval_method: str
    confidence: float
    sigma_seed_px: float
    truth: dict
    analysed: np.ndarray
    g: np.ndarray
    obstacle_tiles: list
    zone_tiles: list
    ground_tiles: np.ndarray
    depth_tiles: np.ndarray
    D_tiles: np.ndarray
    h_true_tiles: np.ndarray
    edges_mm: np.ndarray

    @property
    def n_windows(self) -> float:
        return self.detector.n_windows(*self.spec.level_shape(self.level))

    def rate(self, k, n) -> dict:
        return binomial_rate(int(k), int(n), method=self.interval_method, confidence=self.confidence)

    def model(self, Z_mm, height_mm, sigma_d_px, **kw):
        return _model(self.spec, self.level, Z_mm, height_mm, sigma_d_px, self.detector, **kw)


def per_window_fire_probability(L: _Level, std_px, bias_px) -> np.ndarray:
    r"""The model with each pixel's own measured disparity noise ``s`` and systematic error ``b``: per detector
    window, the probability that it fires if the errors were Gaussian with those parameters (NaN where a
    pixel lacks them).

    One-pixel windows, exactly (no linearisation): the pixel fires when
    :math:`H - f B g / (d + e) > t`, i.e. :math:`d + e > f B g / (H - t)`, so
    :math:`P = Q\big((f B g / (H - t) - d - b) / s\big)`. Larger windows, to first order with independent
    pixels: :math:`\partial h / \partial d = f B g / d^2 = k`, window mean height
    :math:`\bar h + \overline{k b}` and noise :math:`\sqrt{\sum (k s)^2} / n`, then the Gaussian tail.
    """
    spec, det = L.spec, L.detector
    fB = spec.focal_length_px(L.level) * spec.baseline_mm
    H, t = spec.camera_height_mm, det.threshold_mm
    d = np.asarray(L.truth["disparity_px"], float)
    s, b = np.asarray(std_px, float), np.asarray(bias_px, float)
    w = det.window_px
    with np.errstate(invalid="ignore", divide="ignore"):
        if w == 1:
            z = (fB * L.g / (H - t) - d - b) / s
            from scipy import stats  # lazy: scipy.stats costs start-up time

            p = np.where(s > 0, stats.norm.sf(z), (z < 0).astype(float))
            return np.where(np.isfinite(s) & np.isfinite(b) & (H > t), p, np.nan)
        k = fB * L.g / d ** 2
        mean_h = tile_mean(L.truth["height_mm"], w) + tiles(k * b, w).mean(axis=-1)
        sig = np.sqrt(tiles((k * s) ** 2, w).sum(axis=-1)) / (w * w)
        from scipy import stats  # lazy: scipy.stats costs start-up time

        return stats.norm.sf((t - mean_h) / sig)


def _false_alarms(L: _Level, sel, fired, complete, mode, std_tiles, p_pixel) -> dict:
    """False alarms among the flat-ground windows ``sel`` (tiles): pooled binomial rate, per-realisation
    spread, expected count over the seed's image region, and the model at the windows' median depth."""
    t_r = (sel[None] & complete).sum(axis=(1, 2))
    f_r = (sel[None] & complete & fired).sum(axis=(1, 2))
    rr = L.rate(f_r.sum(), t_r.sum())
    N = L.n_windows
    s_loc = float(np.nanmedian(std_tiles[sel])) if np.isfinite(std_tiles[sel]).any() else None
    Z_mid = float(np.median(L.depth_tiles[sel]))
    return {"windows": int(sel.sum()), "distance_mm": float(np.median(L.D_tiles[sel])), "depth_mm": Z_mid,
            "trials": int(t_r.sum()), "fires": int(f_r.sum()), "fires_per_realisation": f_r,
            "trials_per_realisation": t_r, "rate": rr, "n_windows": N,
            "expected_fa": None if rr["rate"] is None else N * rr["rate"],
            "expected_fa_interval": list(expected_count_interval((rr["lo"], rr["hi"]), N)),
            "over_realisations": rate_over_realisations(f_r, t_r, L.confidence), "sigma_d_median_px": s_loc,
            "model_per_pixel": _per_pixel_entry(p_pixel[sel], N),
            "model": {"sigma_d_measured": L.model(Z_mid, 0.0, mode), "sigma_d_seed": L.model(Z_mid, 0.0, L.sigma_seed_px),
                      "sigma_d_local": L.model(Z_mid, 0.0, s_loc)}}


def _per_pixel_entry(p, N) -> dict:
    """Mean of the per-window fire probabilities ``p`` (those available) and the expected count over ``N``."""
    p = np.asarray(p, float)
    ok = np.isfinite(p)
    mean = float(p[ok].mean()) if ok.any() else None
    return {"p_fa": mean, "expected_fa": None if mean is None else N * mean, "windows_with_parameters": int(ok.sum())}


def _range_noise(L: _Level, Z_est, st, mode) -> list:
    """Per distance bin of the analysed ground pixels: the measured std of range over realisations and
    ``Z^2 sigma_d / (f B)`` with the modal, the local (median per bin) and the seed's sigma_d."""
    spec, truth = L.spec, L.truth
    f_px, B = spec.focal_length_px(L.level), spec.baseline_mm
    n_real = Z_est.shape[0]
    ground_px = L.analysed & (np.asarray(truth["obstacle_id"]) == GROUND_ID)
    ok = np.isfinite(Z_est)
    n_ok = ok.sum(axis=0)
    enough = n_ok >= max(2, math.ceil(n_real / 2))
    Zm = np.where(ok, Z_est, 0.0).sum(axis=0) / np.maximum(n_ok, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        sZ = np.where(enough, np.sqrt(np.where(ok, (Z_est - Zm) ** 2, 0.0).sum(axis=0) / (n_ok - 1)), np.nan)
    sel = ground_px & enough & np.isfinite(sZ)
    if not sel.any():
        return []
    Dp = ground_distance_mm(truth["depth_mm"], spec.camera_height_mm, spec.pitch_deg)
    edges = np.geomspace(Dp[sel].min(), Dp[sel].max(), L.detector.distance_bins + 1)
    out = []
    for lo, hi in itertools.pairwise(edges):
        s = sel & (Dp >= lo) & ((Dp < hi) | (hi == edges[-1]))
        if not s.any():
            continue
        Zm = float(np.median(np.asarray(truth["depth_mm"])[s]))
        s_loc = float(np.nanmedian(st["std_px"][s]))
        out.append({"distance_mm": float(np.median(Dp[s])), "depth_mm": Zm, "pixels": int(s.sum()),
                    "sigma_z_measured_mm": float(np.median(sZ[s])), "sigma_d_median_px": s_loc,
                    "systematic_median_px": float(np.nanmedian(st["mean_error_px"][s])),
                    "sigma_z_model_mode_mm": None if mode is None else float(depth_sigma_mm(Zm, mode, f_px, B)),
                    "sigma_z_model_local_mm": float(depth_sigma_mm(Zm, s_loc, f_px, B)),
                    "sigma_z_model_seed_mm": float(depth_sigma_mm(Zm, L.sigma_seed_px, f_px, B))})
    return out


def _score_matcher(L: _Level, disp: np.ndarray) -> tuple[dict, dict]:
    """Statistics, detections and false alarms of one matcher's disparity maps ``(n_real, rows, cols)``."""
    spec, det = L.spec, L.detector
    n_real = disp.shape[0]
    w = det.window_px
    st = disparity_statistics(disp, L.truth["disparity_px"], valid=L.analysed)
    mode = float(st["std_mode_px"]) if math.isfinite(st["std_mode_px"]) else None
    quantum = disparity_quantum_px(disp)  # 1/16 px for OpenCV's fixed point, None for a continuous estimate
    Z_est = triangulate_depth_mm(disp, spec.focal_length_px(L.level), spec.baseline_mm)
    h_est = height_from_depth_mm(Z_est, L.g[None], spec.camera_height_mm)
    fired = np.stack([detect_obstacles(h, np.isfinite(h), threshold_mm=det.threshold_mm, window_px=w, tiled=True)
                      for h in h_est])
    complete = np.stack([tile_all(np.isfinite(h), w) for h in h_est])
    obstacles = []
    std_tiles = tile_mean(st["std_px"], w)
    p_pixel = per_window_fire_probability(L, st["std_px"], st["mean_error_px"])  # on the window grid
    fa = _false_alarms(L, L.ground_tiles, fired, complete, mode, std_tiles, p_pixel)
    bins = []
    for lo, hi in itertools.pairwise(L.edges_mm):
        sel = L.ground_tiles & (L.D_tiles >= lo) & ((L.D_tiles < hi) | (hi == L.edges_mm[-1]))  # a partition
        if sel.any():
            bins.append({"distance_lo_mm": float(lo), "distance_hi_mm": float(hi),
                         **_false_alarms(L, sel, fired, complete, mode, std_tiles, p_pixel)})
    for i, o in enumerate(spec.obstacles):
        ot, zt = L.obstacle_tiles[i], L.zone_tiles[i]
        hits = fired[:, ot].any(axis=1) if ot.any() else np.zeros(n_real, bool)
        hits_zone = fired[:, zt].any(axis=1) if zt.any() else np.zeros(n_real, bool)
        near = [b for b in bins if b["distance_lo_mm"] <= o.distance_mm <= b["distance_hi_mm"]]
        p_fa_near = near[0]["rate"]["rate"] if near and near[0]["rate"]["rate"] is not None else None
        Z_base = float(ground_depth_mm(o.distance_mm, spec.camera_height_mm, spec.pitch_deg))
        ht = L.h_true_tiles[ot]
        h_eff = float(np.nanmax(ht)) if np.isfinite(ht).any() else None
        row = {"index": i, "height_mm": float(o.height_mm), "distance_mm": float(o.distance_mm),
               "lateral_mm": float(o.lateral_mm), "depth_mm": Z_base,
               "visible_pixels": int((np.asarray(L.truth["obstacle_id"]) == i).sum()), "windows": int(ot.sum()),
               "zone_windows": int(zt.sum()), "window_true_height_max_mm": h_eff,
               "detected": L.rate(hits.sum(), n_real), "detected_in_zone": L.rate(hits_zone.sum(), n_real),
               "ground_p_fa_at_distance": p_fa_near,
               "chance_from_false_alarms": None if p_fa_near is None else 1.0 - (1.0 - p_fa_near) ** int(ot.sum()),
               "model": {"sigma_d_measured": L.model(Z_base, o.height_mm, mode),
                         "sigma_d_seed": L.model(Z_base, o.height_mm, L.sigma_seed_px)}}
        if h_eff is not None:
            row["model"]["sigma_d_measured_window_height"] = L.model(
                Z_base, o.height_mm, mode, signal_fraction=float(np.clip(h_eff / o.height_mm, 0.0, 1.0)))
        obstacles.append(row)
    lo, hi = det.band_mm
    band = L.ground_tiles & (L.D_tiles >= lo) & (L.D_tiles <= hi)
    fa["windows_per_realisation"] = fa["windows"]
    fa["by_distance"] = bins
    fa["seed_band"] = ({"distance_lo_mm": lo, "distance_hi_mm": hi,
                        **_false_alarms(L, band, fired, complete, mode, std_tiles, p_pixel)} if band.any() else None)
    ground_px = L.analysed & (np.asarray(L.truth["obstacle_id"]) == GROUND_ID)
    err = (disp - np.asarray(L.truth["disparity_px"], float)[None])[:, ground_px]
    ok = np.isfinite(err)
    gross = {f"{t:g}": float((np.abs(err[ok]) > t).mean()) if ok.any() else None for t in GROSS_ERROR_PX}
    result = {
        "disparity": {"sigma_d_mode_px": mode, "mode_estimator": "Gaussian KDE of ln s (disparity_statistics)",
                      "quantum_px": quantum,
                      "std_steps_px": sample_std_steps_px(quantum, n_real) if quantum else None,
                      "mode_in_quanta": mode / quantum if quantum and mode is not None else None,
                      "sigma_d_median_px": st["std_median_px"], "n_pixels": st["n_pixels"],
                      "valid_fraction": st["valid_fraction"],
                      "valid_fraction_ground": float(np.isfinite(disp[:, ground_px]).mean()) if ground_px.any()
                      else None,
                      "histogram": {"edges_px": st["std_histogram_edges_px"], "counts": st["std_histogram_counts"],
                                    "overflow": st["std_histogram_overflow"]},
                      "systematic": st["systematic"], "ground_error_above_px": gross,
                      "correlation": {"lags_px": st["lags_px"], "x": st["autocorr_x"], "y": st["autocorr_y"]}},
        "obstacles": obstacles, "false_alarms": fa, "range_noise": _range_noise(L, Z_est, st, mode)}
    arrays = {"disparity_px": disp[0], "std_px": st["std_px"], "mean_error_px": st["mean_error_px"], "fired": fired[0]}
    return result, arrays


def analyse_level(spec, level: int, pairs, *, matchers=("sgbm", "ssd"), detector: DetectorConfig,
                  interval_method: str = "clopper-pearson", confidence: float = CONFIDENCE,
                  sigma_seed_px: float = SEED_EXAMPLE.sigma_d_modal_max_px, progress=None) -> tuple[dict, dict]:
    """Disparity statistics, detection and false alarms of every matcher at one pyramid ``level``.

    ``pairs``: the realisations' ``(left, right)`` at this level (sensor noise added). Pixels analysed: a
    surface seen by both cameras (:func:`visible_in_right`) whose REDUCE footprint holds one surface
    (``support_mixed`` false). Heights come from each pixel's ray (``camera_rays``) and the estimated depth.
    Detector windows tile the frame (``window_px``); obstacle ``i`` is detected in a realisation when a
    window holding one of its pixels fires (and, reported beside it, when any window of its zone fires: its
    pixels grown by ``zone_margin_px``); flat-ground trials are the windows of ground pixels only, outside
    every zone, with a range at every pixel in that realisation. ``chance_from_false_alarms``: the
    probability that at least one of the obstacle's windows fires by a ground-like false alarm,
    ``1 - (1 - p)^n`` with the measured flat-ground rate ``p`` of its distance bin (a floor under the
    measured detection rate that the model does not contain).

    Returns ``(result, arrays)``: ``result`` plain numbers for ``results.json``, ``arrays`` the maps the
    figures need (first realisation).
    """
    t_level = time.perf_counter()
    rows, cols = spec.level_shape(level)
    H, pitch = spec.camera_height_mm, spec.pitch_deg
    truth = stereo_truth(spec, level)
    truth_r = stereo_truth(spec, level, camera="right")
    d_true = np.asarray(truth["disparity_px"], float)
    ids = np.asarray(truth["obstacle_id"])
    _, dirs = camera_rays(spec, level)
    g = dirs[..., 1]  # downward component of each pixel's ray per mm of depth (the ground frame's y is down)
    h_check = height_from_depth_mm(truth["depth_mm"], g, H) - np.asarray(truth["height_mm"], float)
    analysed = np.isfinite(d_true) & visible_in_right(truth, truth_r) & ~np.asarray(truth["support_mixed"], bool)
    max_d = search_range_px(d_true)
    w = int(detector.window_px)
    margin = detector.zone_margin_px if detector.zone_margin_px is not None else zone_margin_for(matchers)
    grow = np.ones((2 * margin + 1, 2 * margin + 1), bool)
    zones = [ndimage.binary_dilation(ids == i, structure=grow) for i in range(len(spec.obstacles))]
    any_zone = np.logical_or.reduce(zones) if zones else np.zeros(ids.shape, bool)
    ground_tiles = tile_all((ids == GROUND_ID) & analysed, w) & ~tile_any(any_zone, w)
    depth_tiles = tile_mean(truth["depth_mm"], w)
    D_tiles = ground_distance_mm(depth_tiles, H, pitch)
    gD = D_tiles[ground_tiles]
    edges = np.geomspace(gD.min(), gD.max(), detector.distance_bins + 1) if gD.size else np.array([])
    L = _Level(spec, int(level), detector, interval_method, confidence, sigma_seed_px, truth, analysed, g,
               [tile_any(ids == i, w) for i in range(len(spec.obstacles))], [tile_any(z, w) for z in zones],
               ground_tiles, depth_tiles, D_tiles,
               tile_mean(truth["height_mm"], w), edges)
    out = {"level": int(level), "rows_px": rows, "cols_px": cols, "f_px": spec.focal_length_px(level),
           "max_disparity_px": max_d, "realisations": len(pairs), "zone_margin_px": int(margin),
           "analysed_pixels": int(analysed.sum()), "n_windows_counted": L.n_windows,
           "ground_windows": int(ground_tiles.sum()),
           "truth_check": {"height_from_depth_max_abs_err_mm": float(np.nanmax(np.abs(h_check)))
                           if np.isfinite(h_check).any() else None},
           "ground_distance_range_mm": [float(gD.min()), float(gD.max())] if gD.size else None, "matchers": {}}
    arrays = {"truth_disparity_px": d_true, "obstacle_id": ids, "analysed": analysed,
              "left": pairs[0][0], "right": pairs[0][1], "matchers": {}}
    table = _matcher_table(matchers)
    for m, match in table.items():
        t0 = time.perf_counter()
        disp = np.stack([np.asarray(match(a, b, max_disparity_px=max_d), float) for a, b in pairs])
        t_match = time.perf_counter() - t0
        res, arr = _score_matcher(L, disp)
        out["matchers"][m] = {"seconds": t_match, **res}
        arrays["matchers"][m] = arr
        if progress:
            mode = res["disparity"]["sigma_d_mode_px"]
            fa = res["false_alarms"]
            progress(f"level {level} ({rows} x {cols}), {m}: {len(pairs)} realisations matched in {t_match:.1f} s, "
                     f"sigma_d mode {'n/a' if mode is None else f'{mode:.4f}'} px, false alarms "
                     f"{fa['fires']}/{fa['trials']} windows")
    out["seconds"] = time.perf_counter() - t_level
    return to_jsonable(out), arrays


# -- model curves and the seed's example ---------------------------------------------------------------
def model_curves(spec, level_results: list, detector: DetectorConfig, *, points: int = 60,
                 sigma_seed_px: float = SEED_EXAMPLE.sigma_d_modal_max_px) -> dict:
    """Per level: P_D (per obstacle height of the spec) and expected false alarms against the horizontal
    distance, over the ground distances in view, for the measured modal sigma_d of each matcher and the seed's."""
    heights = sorted({float(o.height_mm) for o in spec.obstacles}) or [SEED_EXAMPLE.obstacle_height_mm]
    out = {}
    for lv in level_results:
        rng = lv["ground_distance_range_mm"]
        if rng is None:
            continue
        D = np.linspace(rng[0], rng[1], points)
        Z = ground_depth_mm(D, spec.camera_height_mm, spec.pitch_deg)
        sources = {f"measured {m}": lv["matchers"][m]["disparity"]["sigma_d_mode_px"] for m in lv["matchers"]}
        sources["seed"] = sigma_seed_px
        cur = {"distance_mm": D, "depth_mm": Z, "heights_mm": heights, "sources": {}}
        for name, s in sources.items():
            models = {h: _model(spec, lv["level"], Z, h, s, detector) for h in heights}
            if any(v is None for v in models.values()):
                continue
            first = models[heights[0]]
            cur["sources"][name] = {"sigma_d_px": s, "p_d": {str(h): models[h]["p_d"] for h in heights},
                                    "expected_fa": first["expected_fa"], "sigma_h_mm": first["sigma_h_mm"]}
        out[str(lv["level"])] = cur
    return to_jsonable(out)


def seed_example(spec, level_results: list, detector: DetectorConfig,
                 sigma_seed_px: float = SEED_EXAMPLE.sigma_d_modal_max_px) -> dict:
    """The seed's example (10 km/h, 30 cm, 8.4 m): what the seed says, what the model gives (S1's fitted
    assumptions, and this spec's rig with the measured and the seed's sigma_d, at the detector's look-ahead),
    and what was measured (the spec's obstacle nearest to 30 cm at the look-ahead, and the flat-ground
    windows within ``detector.lookahead_band`` of it)."""
    S = SEED_EXAMPLE
    a = seed_example_assumptions()
    ahead = float(detector.lookahead_mm)
    Z = float(ground_depth_mm(ahead, spec.camera_height_mm, spec.pitch_deg))
    seed_by_res = {f"{r} x {c}": {"p_d": pd, "expected_fa": fa}
                   for (r, c), pd, fa in zip(S.resolutions_px, S.p_d, S.expected_fa)}
    nearest = None
    if spec.obstacles:
        nearest = int(np.argmin([abs(o.height_mm - S.obstacle_height_mm) / S.obstacle_height_mm
                                 + abs(o.distance_mm - ahead) / ahead for o in spec.obstacles]))
    levels = {}
    for lv in level_results:
        key = f"{lv['rows_px']} x {lv['cols_px']}"
        entry = {"level": lv["level"], "seed": seed_by_res.get(key),
                 "model_seed_sigma": _model(spec, lv["level"], Z, S.obstacle_height_mm, sigma_seed_px, detector),
                 "matchers": {}}
        for m, r in lv["matchers"].items():
            mode = r["disparity"]["sigma_d_mode_px"]
            ob = r["obstacles"][nearest] if nearest is not None else None
            entry["matchers"][m] = {"sigma_d_mode_px": mode,
                                    "model": _model(spec, lv["level"], Z, S.obstacle_height_mm, mode, detector),
                                    "measured_p_d": None if ob is None else ob["detected"],
                                    "measured_false_alarms": r["false_alarms"]["seed_band"]}
        levels[str(lv["level"])] = entry
    seed_rig = {}
    for (r_, c_), N in zip(S.resolutions_px, a.n_windows):  # the seed's fitted rig, sigma_d = 0.05 px
        m = detection_model(a.Z_mm, S.obstacle_height_mm, rows_px=r_, cols_px=c_, fov_deg=S.fov_deg,
                            baseline_mm=S.baseline_mm, sigma_d_px=sigma_seed_px, camera_height_mm=a.camera_height_mm,
                            pitch_deg=a.pitch_deg, threshold_mm=a.threshold_mm, window_px=a.window_px, n_windows=N)
        seed_rig[f"{r_} x {c_}"] = {"sigma_h_mm": float(m["sigma_h_mm"]), "p_d": float(m["p_d"]),
                                    "expected_fa": float(m["expected_fa"])}
    fitted = [{"key": row.key, "quantity": row.quantity, "resolution": row.resolution, "seed": row.seed,
               "model": row.model, "unit": row.unit, "assumption": row.assumption, "agrees": row.agrees} for row in a.rows]
    return to_jsonable({
        "speed_km_h": S.speed_km_h, "obstacle_height_mm": S.obstacle_height_mm, "lookahead_mm": ahead,
        "seed_lookahead_mm": S.lookahead_mm, "band_mm": list(detector.band_mm),
        "depth_mm": Z, "obstacle_index": nearest,
        "obstacle": None if nearest is None else {"height_mm": spec.obstacles[nearest].height_mm,
                                                  "distance_mm": spec.obstacles[nearest].distance_mm},
        "seed_assumptions": {"camera_height_mm": a.camera_height_mm, "pitch_deg": a.pitch_deg,
                             "threshold_mm": a.threshold_mm, "window_px": a.window_px, "sigma_d_px": a.sigma_d_px,
                             "n_windows": list(a.n_windows), "reaction_time_s": a.reaction_time_s,
                             "deceleration_mm_s2": a.deceleration_mm_s2, "rows": fitted},
        "seed_rig_at_seed_sigma": seed_rig,
        "stopping_distance_mm": float(stopping_distance_mm(S.speed_mm_s, a.reaction_time_s, a.deceleration_mm_s2)),
        "levels": levels})


# -- the experiment ----------------------------------------------------------------------------------
def as_stereo_spec(spec) -> StereoSpec:
    """``spec`` itself, or the spec it names (a path or a built-in name)."""
    return spec if isinstance(spec, StereoSpec) else load_stereo_spec(spec)


def search_range_px(true_disparity_px) -> int:
    """The matchers' disparity search range at a level: a quarter beyond the largest true disparity, plus 2 px."""
    return math.ceil(1.25 * float(np.nanmax(true_disparity_px)) + 2)


def check_matchable(spec) -> None:
    """Refuse, before any render (``ValueError`` naming the rig's keys), a rig whose matchers cannot run at
    one of its pyramid levels: the disparity search must stay below the image width there."""
    rig = spec.rig
    for level in rig.levels:
        truth = stereo_truth(spec, level)
        d = np.asarray(truth["disparity_px"], float)
        rows, cols = d.shape
        if not np.isfinite(d).any():
            raise ValueError(f"{spec.source}: rig: at level {level} ({rows} x {cols} px) no pixel sees a surface in both "
                             "cameras; nothing can be matched")
        need = search_range_px(d)
        if need >= cols:
            raise ValueError(f"{spec.source}: rig: at level {level} ({rows} x {cols} px) the disparity search needs "
                             f"{need} px, not less than the image width ({cols} px): no matcher can run; use fewer or "
                             f"lower rig.levels (now {list(rig.levels)}), a larger rig.cols_px (now {rig.cols_px}) or "
                             f"a shorter rig.baseline_mm (now {rig.baseline_mm:g})")


def measure_stereo(spec, out_dir, *, matchers=("sgbm", "ssd"), progress=True, data_dir=None,
                   detector: DetectorConfig | None = None, interval_method: str = "clopper-pearson",
                   made_by: str | None = None, in_process: bool | None = None) -> tuple[dict, dict]:
    """Render (resumably) and analyse a stereo spec; write nothing but the dataset.

    Parameters
    ----------
    spec : StereoSpec or str
        The spec, or a path / built-in name (:func:`vtcsuite.scenes.stereo_spec.load_stereo_spec`).
    out_dir : path
        Where ``results.json`` and the figures go; the dataset goes to ``data_dir`` (default
        ``out_dir/dataset``: one EXR per realisation, noise-free full-resolution pair + truth).
    matchers : sequence of str
        Keys of :data:`vtcsuite.analysis.stereo_matching.MATCHERS`.
    detector : DetectorConfig, optional
        Default :meth:`DetectorConfig.from_spec` (the spec's ``[detector]`` table).
    interval_method : str
        A key of :data:`vtcsuite.analysis.stereo_statistics.INTERVAL_METHODS` (95 % intervals).
    in_process : bool, optional
        Render in this process (small jobs, tests) instead of worker processes (see
        :func:`vtcsuite.render.stereo_pair.render_stereo_dataset`).

    Returns
    -------
    (dict, dict)
        What ``results.json`` holds (plain JSON types), and per level the first realisation's maps that the
        figures draw (:func:`vtcsuite.experiments.stereo_figures.stereo_figures`).
    """
    t_start = time.perf_counter()
    spec = as_stereo_spec(spec)
    matchers = _matcher_table(matchers)
    if spec.render.realisations < MIN_REALISATIONS:
        raise ValueError(f"{spec.source}: render.realisations = {spec.render.realisations} must be >= "
                         f"{MIN_REALISATIONS} (the modal per-pixel sample std of disparity needs {MIN_REALISATIONS}: "
                         "that of 2 draws is half-normal, mode 0)")
    detector = detector or DetectorConfig.from_spec(spec)
    check_matchable(spec)  # before the first render
    out = Path(out_dir)
    data = Path(data_dir) if data_dir is not None else out / "dataset"
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else None
    t0 = time.perf_counter()
    # a study folder moved with its project: the dataset's spec, recorded below (its note printed by the render, once
    # it holds the folder: a refusal is not preceded by it)
    spec, note = continued_spec(data, spec)
    render_stereo_dataset(spec, data, progress=progress, in_process=in_process, note=note)
    t_render = time.perf_counter() - t0
    _, frames = open_stereo_dataset(data)
    t0 = time.perf_counter()
    per_level = {int(k): [] for k in spec.levels}
    for f in frames:
        for k, pair in stereo_realisations(spec, f.realisation, spec.levels, pair=f.pair()).items():
            per_level[k].append(pair)
    t_reduce = time.perf_counter() - t0
    levels, arrays = [], {}
    for k in spec.levels:
        res, arr = analyse_level(spec, k, per_level[k], matchers=matchers, detector=detector,
                                 interval_method=interval_method, progress=say)
        levels.append(res)
        arrays[k] = arr
    results = {
        "made_by": made_by or f"run_stereo({spec.source!r}, {str(out)!r})",
        "spec": {"name": spec.name, "source": spec.source, "digest": spec.digest, "data": spec.data,
                 "geometry": spec.describe()},
        "dataset": str(data),
        "config": {"matchers": list(matchers), "confidence": CONFIDENCE, "interval_method": interval_method,
                   "detector": {"threshold_mm": detector.threshold_mm, "window_px": detector.window_px,
                                "region_fraction": detector.region_fraction,
                                "zone_margin_px": detector.zone_margin_px, "distance_bins": detector.distance_bins,
                                "source": detector.seed_reference, "lookahead_mm": detector.lookahead_mm,
                                "lookahead_band": detector.lookahead_band, "band_mm": list(detector.band_mm)},
                   "sigma_d_seed_px": SEED_EXAMPLE.sigma_d_modal_max_px, "tiled_windows": True},
        "levels": levels,
    }
    results["curves"] = model_curves(spec, levels, detector)
    results["seed_example"] = seed_example(spec, levels, detector)
    t_analysis = time.perf_counter() - t0
    pair_s = [float(f.attributes.get("render_seconds", math.nan)) for f in frames]
    results["timing"] = {"render_s": t_render, "reduce_s": t_reduce, "analysis_s": t_analysis,
                         "render_seconds_per_pair": pair_s,
                         "total_s": time.perf_counter() - t_start,
                         "match_s": {str(lv["level"]): {m: r["seconds"] for m, r in lv["matchers"].items()}
                                     for lv in levels}}
    return to_jsonable(results), arrays


def run_stereo(spec, out_dir, *, matchers=("sgbm", "ssd"), progress=True, data_dir=None,
               detector: DetectorConfig | None = None, interval_method: str = "clopper-pearson",
               figures: bool = True, made_by: str | None = None, in_process: bool | None = None) -> dict:
    """Render (resumably) and analyse a stereo spec (:func:`measure_stereo`, the same parameters); write
    ``out_dir/results.json`` and, with ``figures``, the figures
    (:data:`vtcsuite.experiments.stereo_figures.FIGURES`). Returns what ``results.json`` holds (plain JSON
    types), plus ``"figures"``: the written PNG names."""
    from vtcsuite.experiments.stereo_figures import stereo_figures

    results, arrays = measure_stereo(spec, out_dir, matchers=matchers, progress=progress, data_dir=data_dir,
                                     detector=detector, interval_method=interval_method, made_by=made_by,
                                     in_process=in_process)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = stereo_figures(results, arrays, out, as_stereo_spec(spec)) if figures else []
    write_json_atomic(out / "results.json", results)
    return {**results, "figures": names}

