"""Stereo range noise and obstacle detectability (seed 001, first part), measured on rendered pairs.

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
   :data:`INTERVAL_METHODS`), the model's prediction (:func:`~vtcsuite.analysis.stereo_model.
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

``vtcsuite stereo-report`` (:func:`write_stereo_report`) runs it on ``scenes/stereo_gravel.toml`` (profile
``quick``: :data:`PROFILES`) and writes ``reports/stereo/``: ``README.md``, ``index.html``,
``metrics.json``, ``results.json`` and the figures, with the seed's example (10 km/h, 30 cm, 8.4 m)
computed by the model and measured, and findings sentences built from the numbers
(:func:`findings`).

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
from scipy import ndimage, stats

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
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.render.stereo_pair import open_stereo_dataset, render_stereo_dataset, stereo_realisations
from vtcsuite.reporting import Column, FigureRef, Report, Table, fmt, new_figure, save_figure, write_metrics
from vtcsuite.scenes.stereo_spec import (
    GROUND_ID,
    MIN_REALISATIONS,
    StereoSpec,
    camera_rays,
    load_stereo_spec,
    stereo_truth,
)

__all__ = [
    "CONFIDENCE",
    "FIGURES",
    "INTERVAL_METHODS",
    "PROFILES",
    "DetectorConfig",
    "analyse_level",
    "binomial_rate",
    "clopper_pearson_interval",
    "expected_count_interval",
    "findings",
    "ground_distance_mm",
    "height_from_depth_mm",
    "model_curves",
    "ray_down_factor",
    "run_stereo",
    "seed_example",
    "seed_table",
    "stereo_figures",
    "stereo_metrics",
    "visible_in_right",
    "wilson_interval",
    "write_stereo_report",
    "zone_margin_for",
]

#: ``--matcher`` choices of ``vtcsuite stereo``: every matcher, and ``all``.
MATCHER_CHOICES = (*sorted(MATCHERS), "all")
#: The confidence level of every interval in the experiment.
CONFIDENCE = 0.95
#: Binomial interval methods: name -> function ``(k, n, *, confidence) -> (lo, hi)``.
INTERVAL_METHODS: dict = {}
def clopper_pearson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion from ``k`` successes in ``n`` trials.

    .. math::

        p_{lo} = B^{-1}(\\alpha/2;\\ k, n - k + 1), \\qquad p_{hi} = B^{-1}(1 - \\alpha/2;\\ k + 1, n - k)

    with :math:`B^{-1}` the beta quantile, :math:`\\alpha = 1 -` ``confidence``, ``p_lo = 0`` for ``k = 0`` and
    ``p_hi = 1`` for ``k = n`` (Clopper and Pearson 1934). Its coverage is at least ``confidence`` for every
    true proportion (conservative). ``n = 0`` gives ``(0, 1)``: no trials, no information.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    a = 1.0 - _check_confidence(confidence)
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def wilson_interval(k: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (no continuity correction).

    .. math::

        \\frac{\\hat p + z^2 / 2n \\pm z \\sqrt{\\hat p (1 - \\hat p) / n + z^2 / 4 n^2}}{1 + z^2 / n},
        \\qquad \\hat p = k / n,\\ z = \\Phi^{-1}(1 - \\alpha / 2)

    (Wilson 1927). Its coverage is close to ``confidence`` on average over the proportion, below it at some
    proportions. ``n = 0`` gives ``(0, 1)``.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return 0.0, 1.0
    z = float(stats.norm.ppf(1 - (1.0 - _check_confidence(confidence)) / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


INTERVAL_METHODS.update({"clopper-pearson": clopper_pearson_interval, "wilson": wilson_interval})


def _check_counts(k, n) -> tuple[int, int]:
    if isinstance(k, bool) or isinstance(n, bool) or int(k) != k or int(n) != n:
        raise ValueError(f"binomial counts must be integers, got k = {k!r}, n = {n!r}")
    k, n = int(k), int(n)
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"binomial counts need 0 <= k <= n, got k = {k}, n = {n}")
    return k, n


def _check_confidence(confidence) -> float:
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return c


def binomial_rate(k: int, n: int, *, method: str = "clopper-pearson", confidence: float = CONFIDENCE) -> dict:
    """``{"k", "n", "rate", "lo", "hi", "method", "confidence"}``: the proportion ``k / n`` (None for ``n = 0``)
    with its interval by ``method`` (a key of :data:`INTERVAL_METHODS`)."""
    if method not in INTERVAL_METHODS:
        raise ValueError(f"interval method {method!r}: choose one of {sorted(INTERVAL_METHODS)}")
    k, n = _check_counts(k, n)
    lo, hi = INTERVAL_METHODS[method](k, n, confidence=confidence)
    return {"k": k, "n": n, "rate": k / n if n else None, "lo": lo, "hi": hi, "method": method,
            "confidence": confidence}


def expected_count_interval(p_interval: tuple[float, float], n_windows: float) -> tuple[float, float]:
    """The interval of an expected count ``n_windows p`` from the interval ``(lo, hi)`` of ``p``.

    ``n_windows p`` is monotone in ``p``, so the interval maps through: ``(n lo, n hi)``, at the same
    confidence (it inherits the binomial interval's assumption of independent windows).
    """
    lo, hi = p_interval
    return float(n_windows) * float(lo), float(n_windows) * float(hi)


# -- geometry of the rig: height above the ground along each pixel's ray --------------------------
def ray_down_factor(rows_px: int, cols_px: int, f_px: float, pitch_deg: float, *, level: int = 0) -> np.ndarray:
    r"""Per pixel of a pyramid level, the downward component of its ray per mm of depth, ``g`` (rows, cols).

    A point at depth ``Z`` (mm, along the optical axis) on the ray through pixel row ``v`` lies
    ``Z g`` below the camera, with the optical axes pitched down by :math:`\theta` = ``pitch_deg``:

    .. math:: g = \frac{v - c_y}{f} \cos\theta + \sin\theta, \qquad h = H - Z g

    (``h`` the height above the ground plane, ``H`` the cameras' height). Pixel centres at
    ``v = i + 0.5``; the principal point of level ``l`` is where REDUCE puts it
    (:func:`vtcsuite.imaging.pyramid_reduce`: reduced pixel ``i`` is full-resolution pixel ``2^l i``),
    ``c_y = rows / 2 + (1 - 2^{-l}) / 2``. ``g`` does not depend on the column (rectified, no roll).
    """
    v = np.arange(int(rows_px)) + 0.5
    cy = 0.5 * int(rows_px) + 0.5 * (1.0 - 2.0 ** -int(level))
    t = math.radians(float(pitch_deg))
    g = (v - cy) / float(f_px) * math.cos(t) + math.sin(t)
    return np.broadcast_to(g[:, None], (int(rows_px), int(cols_px))).copy()


def height_from_depth_mm(depth_mm, down_factor, camera_height_mm: float) -> np.ndarray:
    """Height above the ground plane (mm) of the point at ``depth_mm`` on each pixel's ray: ``H - Z g``
    (:func:`ray_down_factor`); NaN where the depth is NaN."""
    return float(camera_height_mm) - np.asarray(depth_mm, float) * np.asarray(down_factor, float)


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


# -- tiles: the detector's non-overlapping windows ---------------------------------------------------
def _tiles(a, w: int) -> np.ndarray:
    """``(R // w, C // w, w * w)`` view of the top-left tiles of a 2-D array (the detector's windows)."""
    R, C = a.shape
    nr, nc = R // w, C // w
    return np.asarray(a)[: nr * w, : nc * w].reshape(nr, w, nc, w).transpose(0, 2, 1, 3).reshape(nr, nc, w * w)


def _tile_any(mask, w):
    return _tiles(np.asarray(mask, bool), w).any(axis=-1)


def _tile_all(mask, w):
    return _tiles(np.asarray(mask, bool), w).all(axis=-1)


def _tile_mean(values, w):
    with np.errstate(invalid="ignore"):
        return np.nanmean(_tiles(np.asarray(values, float), w), axis=-1) if w > 1 else _tiles(values, w)[..., 0]


def visible_in_right(truth_left: dict, truth_right: dict, *, tol_px: float = 1.0) -> np.ndarray:
    """Left pixels whose surface point the right camera sees: its right image position ``u - d`` lies in the
    frame and the right camera's truth there is the same surface (obstacle id) at the same disparity within
    ``tol_px`` (not occluded, not outside the right view)."""
    d = np.asarray(truth_left["disparity_px"], float)
    ids = np.asarray(truth_left["obstacle_id"])
    R, C = d.shape
    ok = np.isfinite(d)
    jr = np.rint(np.arange(C)[None, :] - np.where(ok, d, 0.0)).astype(np.int64)
    inside = ok & (jr >= 0) & (jr < C)
    jc = np.clip(jr, 0, C - 1)
    rows = np.broadcast_to(np.arange(R)[:, None], (R, C))
    rid = np.asarray(truth_right["obstacle_id"])[rows, jc]
    rd = np.asarray(truth_right["disparity_px"], float)[rows, jc]
    with np.errstate(invalid="ignore"):
        return inside & (rid == ids) & (np.abs(rd - d) <= tol_px)


def ground_distance_mm(depth_mm, camera_height_mm: float, pitch_deg: float):
    r"""Horizontal distance of a ground point from its depth: :math:`D = (Z - H\sin\theta)/\cos\theta`
    (the inverse of :func:`vtcsuite.analysis.stereo_model.ground_depth_mm` for a point on the ground)."""
    t = math.radians(float(pitch_deg))
    return (np.asarray(depth_mm, float) - float(camera_height_mm) * math.sin(t)) / math.cos(t)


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


def _over_realisations(counts, trials, confidence) -> dict:
    """Mean of the per-realisation rates ``counts / trials`` with a Student-t interval over realisations
    (robust to correlation between the windows of one realisation, unlike the pooled binomial interval)."""
    c, n = np.asarray(counts, float), np.asarray(trials, float)
    ok = n > 0
    r = c[ok] / n[ok]
    if r.size < 2:
        return {"mean": float(r.mean()) if r.size else None, "lo": None, "hi": None, "realisations": int(r.size)}
    half = float(stats.t.ppf(0.5 + confidence / 2, r.size - 1)) * float(r.std(ddof=1)) / math.sqrt(r.size)
    return {"mean": float(r.mean()), "lo": max(0.0, float(r.mean()) - half), "hi": min(1.0, float(r.mean()) + half),
            "realisations": int(r.size)}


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
            p = np.where(s > 0, stats.norm.sf(z), (z < 0).astype(float))
            return np.where(np.isfinite(s) & np.isfinite(b) & (H > t), p, np.nan)
        k = fB * L.g / d ** 2
        mean_h = _tile_mean(L.truth["height_mm"], w) + _tiles(k * b, w).mean(axis=-1)
        sig = np.sqrt(_tiles((k * s) ** 2, w).sum(axis=-1)) / (w * w)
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
            "over_realisations": _over_realisations(f_r, t_r, L.confidence), "sigma_d_median_px": s_loc,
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
    complete = np.stack([_tile_all(np.isfinite(h), w) for h in h_est])
    obstacles = []
    std_tiles = _tile_mean(st["std_px"], w)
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
    ground_tiles = _tile_all((ids == GROUND_ID) & analysed, w) & ~_tile_any(any_zone, w)
    depth_tiles = _tile_mean(truth["depth_mm"], w)
    D_tiles = ground_distance_mm(depth_tiles, H, pitch)
    gD = D_tiles[ground_tiles]
    edges = np.geomspace(gD.min(), gD.max(), detector.distance_bins + 1) if gD.size else np.array([])
    L = _Level(spec, int(level), detector, interval_method, confidence, sigma_seed_px, truth, analysed, g,
               [_tile_any(ids == i, w) for i in range(len(spec.obstacles))], [_tile_any(z, w) for z in zones],
               ground_tiles, depth_tiles, D_tiles,
               _tile_mean(truth["height_mm"], w), edges)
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
    fitted = [{"quantity": row.quantity, "resolution": row.resolution, "seed": row.seed, "model": row.model,
               "unit": row.unit, "assumption": row.assumption, "agrees": row.agrees} for row in a.rows]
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
def _as_spec(spec):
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


def run_stereo(spec, out_dir, *, matchers=("sgbm", "ssd"), progress=True, data_dir=None,
               detector: DetectorConfig | None = None, interval_method: str = "clopper-pearson",
               figures: bool = True, made_by: str | None = None, in_process: bool | None = None) -> dict:
    """Render (resumably) and analyse a stereo spec; write ``out_dir/results.json`` and the figures.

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
        A key of :data:`INTERVAL_METHODS` (95 % intervals).
    in_process : bool, optional
        Render in this process (small jobs, tests) instead of worker processes (see
        :func:`vtcsuite.render.stereo_pair.render_stereo_dataset`).

    Returns
    -------
    dict
        What ``results.json`` holds (plain JSON types), plus ``"figures"``: the written PNG names.
    """
    t_start = time.perf_counter()
    spec = _as_spec(spec)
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
    render_stereo_dataset(spec, data, progress=progress, in_process=in_process)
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
    out.mkdir(parents=True, exist_ok=True)
    names = stereo_figures(results, arrays, out) if figures else []
    pair_s = [float(f.attributes.get("render_seconds", math.nan)) for f in frames]
    results["timing"] = {"render_s": t_render, "reduce_s": t_reduce, "analysis_s": t_analysis,
                         "render_seconds_per_pair": pair_s,
                         "total_s": time.perf_counter() - t_start,
                         "match_s": {str(lv["level"]): {m: r["seconds"] for m, r in lv["matchers"].items()}
                                     for lv in levels}}
    results = to_jsonable(results)
    write_json_atomic(out / "results.json", results)
    return {**results, "figures": names}


# -- figures --------------------------------------------------------------------------------------------
DPI = 90
MATCHER_STYLE = {"sgbm": ("tab:blue", "o"), "bm": ("tab:green", "^"), "ssd": ("tab:orange", "s")}
HEIGHT_COLOURS = ("tab:purple", "tab:red", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
FIGURES = ("model_curves", "sigma_d_histogram", "example_pair", "error_correlation", "range_noise")


def _level_title(lv) -> str:
    return f"level {lv['level']}: {lv['rows_px']} x {lv['cols_px']} px"


def _style(m):
    return MATCHER_STYLE.get(m, ("tab:gray", "d"))


def _curves_figure(path: Path, results: dict) -> Path:
    from matplotlib.lines import Line2D  # deferred, as every matplotlib import (see vtcsuite.reporting)

    levels = results["levels"]
    fig = new_figure(figsize=(5.6 * len(levels), 8.4), layout="constrained")
    axes = fig.subplots(2, len(levels), squeeze=False)
    floor = 1e-3
    for c, lv in enumerate(levels):
        cur = results["curves"].get(str(lv["level"]))
        ax_pd, ax_fa = axes[0, c], axes[1, c]
        if cur is None:
            continue
        D = np.asarray(cur["distance_mm"]) / 1000
        heights = cur["heights_mm"]
        hcol = {h: HEIGHT_COLOURS[i % len(HEIGHT_COLOURS)] for i, h in enumerate(heights)}
        styles = {}
        for name, src in cur["sources"].items():
            seed = name.startswith("seed")
            ls = "--" if seed else ("-", "-.", ":")[min(len(styles), 2)]
            styles[name] = (ls, src["sigma_d_px"])
            for h in heights:
                ax_pd.plot(D, src["p_d"][str(h)], ls=ls, lw=1.0 if seed else 1.5, color=hcol[h], alpha=0.6 if seed else 0.9)
            m = name.split()[-1]
            ax_fa.plot(D, np.maximum(np.asarray(src["expected_fa"], float), floor), ls=ls,
                       color="k" if seed else _style(m)[0], label=f"model, sigma_d {name} = {src['sigma_d_px']:.3g} px")
        matchers = list(lv["matchers"])
        for j, (m, r) in enumerate(lv["matchers"].items()):
            col, mk = _style(m)
            dx = (j - (len(matchers) - 1) / 2) * 0.18
            for ob in r["obstacles"]:
                d = ob["detected"]
                x = ob["distance_mm"] / 1000 + dx + 0.45 * (heights.index(ob["height_mm"]) - (len(heights) - 1) / 2)
                ax_pd.errorbar([x], [d["rate"]], yerr=[[d["rate"] - d["lo"]], [d["hi"] - d["rate"]]], fmt=mk,
                               color=hcol.get(ob["height_mm"], "k"), mec="k", mew=0.8, ms=6, capsize=3)
            fa = r["false_alarms"]
            for b in fa["by_distance"]:
                if b["rate"]["rate"] is None:  # no complete window in this bin in any realisation
                    continue
                e, (lo, hi) = b["expected_fa"], b["expected_fa_interval"]
                x = b["distance_mm"] / 1000 + dx
                ax_fa.plot([x, x], [max(lo, floor), max(hi, floor)], color=col, lw=1.5)
                ax_fa.plot([x], [e if e else max(hi, floor)], mk if e else "v", color=col, ms=6)
            ax_fa.plot([], [], mk, color=col, label=f"measured, {m} (95 % interval; v: none seen, upper end)")
        handles = [Line2D([], [], color=hcol[h], lw=2, label=f"{h / 10:g} cm obstacle") for h in heights]
        handles += [Line2D([], [], color="0.3", ls=ls, label=f"model, sigma_d {n} = {s_:.3g} px")
                    for n, (ls, s_) in styles.items()]
        handles += [Line2D([], [], color="0.5", marker=_style(m)[1], ls="none", mec="k",
                           label=f"measured, {m} (95 % interval)") for m in matchers]
        ax_pd.legend(handles=handles, fontsize=6.5, loc="center right")
        for ax in (ax_pd, ax_fa):
            ahead = results["config"]["detector"]["lookahead_mm"]
            ax.axvline(ahead / 1000, color="0.5", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
            ax.set_xlabel(f"horizontal distance (m); dotted: the look-ahead {ahead / 1000:.3g} m")
        ax_pd.set_ylim(-0.03, 1.03)
        ax_pd.set_ylabel("probability of detection")
        ax_pd.set_title(f"{_level_title(lv)}: P_D, threshold {results['config']['detector']['threshold_mm']:.0f} mm",
                        fontsize=9)
        ax_fa.set_yscale("log")
        ax_fa.set_ylim(floor, max(10.0, lv["n_windows_counted"] * 1.5))
        ax_fa.set_ylabel(f"expected false alarms over {lv['n_windows_counted']:.0f} windows")
        ax_fa.set_title(f"{_level_title(lv)}: false alarms on flat ground (per distance bin)", fontsize=9)
        ax_fa.legend(fontsize=6.5, loc="lower right")
    return save_figure(fig, path, dpi=DPI)


def _histogram_figure(path: Path, results: dict) -> Path:
    levels = results["levels"]
    matchers = results["config"]["matchers"]
    fig = new_figure(figsize=(4.2 * len(matchers), 3.0 * len(levels)), layout="constrained")
    axes = fig.subplots(len(levels), len(matchers), squeeze=False)
    seed = results["config"]["sigma_d_seed_px"]
    for r, lv in enumerate(levels):
        for c, m in enumerate(matchers):
            ax = axes[r, c]
            d = lv["matchers"][m]["disparity"]
            e, n = np.asarray(d["histogram"]["edges_px"], float), np.asarray(d["histogram"]["counts"], float)
            if e.size:
                ax.stairs(n, e, fill=True, color=_style(m)[0], alpha=0.6)
                cut = float(e[1:][np.searchsorted(np.cumsum(n), 0.95 * n.sum())])  # 95 % of the histogram
                ax.set_xlim(0, max(cut, 2 * seed, 1.2 * (d["sigma_d_mode_px"] or 0)))
            if d["sigma_d_mode_px"] is not None:
                ax.axvline(d["sigma_d_mode_px"], color="r", lw=1.5, label=f"mode {d['sigma_d_mode_px']:.3f} px")
            ax.axvline(seed, color="k", ls="--", lw=1.2, label=f"seed: mode < {seed:g} px")
            ax.set_title(f"{_level_title(lv)}, {m}: {d['n_pixels']} px (axis cut at 95 % of them)", fontsize=8)
            ax.set_xlabel("per-pixel sample std of disparity (px)")
            ax.set_ylabel("pixels")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=DPI)


def _example_figure(path: Path, results: dict, arrays: dict) -> Path:
    levels = results["levels"]
    m0 = results["config"]["matchers"][0]
    fig = new_figure(figsize=(15, 2.9 * len(levels)), layout="constrained")
    axes = fig.subplots(len(levels), 5, squeeze=False)
    for r, lv in enumerate(levels):
        a = arrays[lv["level"]]
        d = a["matchers"][m0]["disparity_px"]
        t = a["truth_disparity_px"]
        err = np.where(a["analysed"], d - t, np.nan)
        lim = float(np.nanpercentile(np.abs(err), 95)) if np.isfinite(err).any() else 1.0
        lim = lim if lim > 0 else 1.0
        vmax = float(np.nanmax(t)) if np.isfinite(t).any() else 1.0
        panels = [(f"left (noise added); red: detector fired ({m0})", a["left"], "gray", None, None, ""),
                  ("right", a["right"], "gray", None, None, ""),
                  (f"disparity, {m0}", d, "viridis", 0, vmax, "px"),
                  ("true disparity", t, "viridis", 0, vmax, "px"),
                  (f"error (analysed px), |e| < {lim:.2f} px for 95 %", err, "RdBu_r", -lim, lim, "px")]
        for c, (title, img, cmap, lo, hi, unit) in enumerate(panels):
            ax = axes[r, c]
            im = ax.imshow(img, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if unit:
                fig.colorbar(im, ax=ax, shrink=0.8, label=unit)
            ax.set_title(title, fontsize=8)
        axes[r, 0].set_ylabel(_level_title(lv), fontsize=8)
        fired = a["matchers"][m0]["fired"]
        w = results["config"]["detector"]["window_px"]
        ys, xs = np.nonzero(fired)
        axes[r, 0].plot(xs * w + (w - 1) / 2, ys * w + (w - 1) / 2, "s", ms=2, mfc="none", mec="r", mew=0.6)
    return save_figure(fig, path, dpi=DPI)


def _correlation_figure(path: Path, results: dict) -> Path:
    levels = results["levels"]
    fig = new_figure(figsize=(5 * len(levels), 3.6), layout="constrained")
    axes = fig.subplots(1, len(levels), squeeze=False)[0]
    for ax, lv in zip(axes, levels):
        for m, r in lv["matchers"].items():
            c = r["disparity"]["correlation"]
            col, mk = _style(m)
            ax.plot(c["lags_px"], c["x"], "-" + mk, color=col, ms=4, label=f"{m}, along x (columns)")
            ax.plot(c["lags_px"], c["y"], "--" + mk, color=col, ms=4, mfc="none", label=f"{m}, along y (rows)")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("lag (px)")
        ax.set_ylabel("correlation of disparity errors")
        ax.set_title(f"{_level_title(lv)}: random part (each pixel's mean removed)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=DPI)


def _range_noise_figure(path: Path, results: dict) -> Path:
    levels = results["levels"]
    fig = new_figure(figsize=(5 * len(levels), 3.8), layout="constrained")
    axes = fig.subplots(1, len(levels), squeeze=False)[0]
    S = SEED_EXAMPLE
    for ax, lv in zip(axes, levels):
        for m, r in lv["matchers"].items():
            rn = r["range_noise"]
            if not rn:
                continue
            col, mk = _style(m)
            D = [b["distance_mm"] / 1000 for b in rn]
            ax.plot(D, [b["sigma_z_measured_mm"] for b in rn], mk, color=col, label=f"measured, {m} (median per bin)")
            ax.plot(D, [b["sigma_z_model_local_mm"] for b in rn], "-", color=col, lw=1,
                    label=f"Z^2 s_d / (f B), {m}'s median s_d per bin")
        if lv["ground_distance_range_mm"]:
            rig = results["spec"]["data"]["rig"]
            Dg = np.geomspace(*lv["ground_distance_range_mm"], 50)
            Zg = ground_depth_mm(Dg, rig["camera_height_mm"], rig["pitch_deg"])
            ax.plot(Dg / 1000, depth_sigma_mm(Zg, S.sigma_d_modal_max_px, lv["f_px"], rig["baseline_mm"]), "k--", lw=1,
                    label=f"Z^2 s_d / (f B), s_d = {S.sigma_d_modal_max_px:g} px")
        ax.errorbar([S.sigma_range_at_mm / 1000], [np.mean(S.sigma_range_mm)], yerr=[[np.ptp(S.sigma_range_mm) / 2]],
                    fmt="none", ecolor="k", capsize=4, lw=2, label="seed: 25-50 cm at 20 m")
        ax.set_yscale("log")
        ax.set_xlabel("horizontal distance (m)")
        ax.set_ylabel("std of range over realisations (mm)")
        ax.set_title(f"{_level_title(lv)}: range noise on the ground", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=DPI)


def stereo_figures(results: dict, arrays: dict, out_dir) -> list:
    """Write :data:`FIGURES` (PNG) into ``out_dir`` from ``results`` and the first realisation's maps."""
    out = Path(out_dir)
    _curves_figure(out / "model_curves.png", results)
    _histogram_figure(out / "sigma_d_histogram.png", results)
    _example_figure(out / "example_pair.png", results, arrays)
    _correlation_figure(out / "error_correlation.png", results)
    _range_noise_figure(out / "range_noise.png", results)
    return [f"{n}.png" for n in FIGURES]


# -- the report ---------------------------------------------------------------------------------------
#: The report's profiles: overrides of the spec (``quick``: the spec's own spp, fewer realisations).
PROFILES = {"quick": {"render.realisations": 8}, "full": {"render.realisations": 48}}


def _num(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    v = float(v)
    if v == 0:
        return "0"
    if abs(v) < 10 ** -(digits - 1) or abs(v) >= 10 ** (digits + 2):
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def _rate(r, digits=2) -> str:
    """``0.89 [0.52, 1.00] (8/9)``: a binomial rate with its interval and counts (``digits`` significant
    digits for rates below 0.1)."""
    if r is None or r.get("rate") is None:
        return "n/a"
    if max(r["rate"], r["hi"]) < 0.1:
        return f"{_num(r['rate'], digits)} [{_num(r['lo'], digits)}, {_num(r['hi'], digits)}] ({r['k']}/{r['n']})"
    return f"{r['rate']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}] ({r['k']}/{r['n']})"


def _efa(fa) -> str:
    """Expected false alarms with its interval."""
    if fa is None or fa.get("expected_fa") is None:
        return "n/a"
    lo, hi = fa["expected_fa_interval"]
    return f"{_num(fa['expected_fa'])} [{_num(lo)}, {_num(hi)}]"


def _res(lv) -> str:
    return f"{lv['rows_px']} x {lv['cols_px']}"


def _sigma_z_at(rn, distance_mm):
    """Measured std of range at ``distance_mm``, interpolated (log) between distance bins; None outside them."""
    if not rn:
        return None
    D = np.array([b["distance_mm"] for b in rn])
    s = np.array([b["sigma_z_measured_mm"] for b in rn])
    if not D.min() <= distance_mm <= D.max():
        return None
    return float(np.exp(np.interp(distance_mm, D, np.log(s))))


def seed_table(results: dict) -> Table:
    """Seed says / model gives / measured, per resolution of the seed that the run analysed."""
    S = SEED_EXAMPLE
    ex = results["seed_example"]
    matchers = results["config"]["matchers"]
    fitted = {(r["quantity"], r["resolution"].replace("x", " x ")): r for r in ex["seed_assumptions"]["rows"]}
    rows = []
    for lv in results["levels"]:
        res = _res(lv)
        e = ex["levels"][str(lv["level"])]
        f_px, B = lv["f_px"], results["spec"]["data"]["rig"]["baseline_mm"]
        Z20 = float(ground_depth_mm(S.sigma_range_at_mm, results["spec"]["data"]["rig"]["camera_height_mm"],
                                    results["spec"]["data"]["rig"]["pitch_deg"]))
        base = {"resolution": res}
        r_sd = {**base, "quantity": "modal sigma_d (px)", "seed": f"< {S.sigma_d_modal_max_px:g}",
                "fit": "-", "rig_seed": f"{S.sigma_d_modal_max_px:g} (assumed)"}
        r_sz = {**base, "quantity": "sigma_Z at 20 m (mm)", "seed": "250-500",
                "fit": _num(fitted.get(("sigma_Z at 20 m", res), {}).get("model")),
                "rig_seed": _num(float(depth_sigma_mm(Z20, S.sigma_d_modal_max_px, f_px, B)))}
        at = f"{ex['lookahead_mm'] / 1000:.3g} m" + ("" if abs(ex["lookahead_mm"] - S.lookahead_mm) < 0.5 else
                                                   f" (seed: {S.lookahead_mm / 1000:.3g} m)")
        r_pd = {**base, "quantity": f"P_D, 30 cm at {at}", "seed": _num((e["seed"] or {}).get("p_d")),
                "fit": _num(fitted.get(("P_D (30 cm at 8.4 m)", res), {}).get("model")),
                "rig_seed": _num((e["model_seed_sigma"] or {}).get("p_d"))}
        r_fa = {**base, "quantity": f"E[FA] over {lv['n_windows_counted']:.0f} windows at {at}",
                "seed": _num((e["seed"] or {}).get("expected_fa")),
                "fit": _num(fitted.get(("expected false alarms", res), {}).get("model")),
                "rig_seed": _num((e["model_seed_sigma"] or {}).get("expected_fa"))}
        for m in matchers:
            em, r = e["matchers"][m], lv["matchers"][m]
            mod = em["model"] or {}
            r_sd[f"model {m}"], r_sd[f"meas {m}"] = "-", _num(em["sigma_d_mode_px"])
            sz_meas = _sigma_z_at(r["range_noise"], S.sigma_range_at_mm)
            r_sz[f"model {m}"] = (_num(float(depth_sigma_mm(Z20, em["sigma_d_mode_px"], f_px, B)))
                                  if em["sigma_d_mode_px"] else "n/a")
            r_sz[f"meas {m}"] = _num(sz_meas)
            r_pd[f"model {m}"], r_pd[f"meas {m}"] = _num(mod.get("p_d")), _rate(em["measured_p_d"])
            r_fa[f"model {m}"], r_fa[f"meas {m}"] = _num(mod.get("expected_fa")), _efa(em["measured_false_alarms"])
        rows += [r_sd, r_sz, r_pd, r_fa]
    a = ex["seed_assumptions"]
    rows.append({"quantity": "look-ahead at 10 km/h (mm)", "resolution": "-", "seed": "8400",
                 "fit": f"{ex['stopping_distance_mm']:.0f} (reaction {a['reaction_time_s']:.2f} s, "
                        f"{a['deceleration_mm_s2'] / 1000:.2f} m/s^2)", "rig_seed": "-",
                 **{f"model {m}": "-" for m in matchers}, **{f"meas {m}": "-" for m in matchers}})
    cols = [Column("quantity", align="left"), Column("resolution", align="left"), Column("seed says", "seed"),
            Column("model, seed's fitted assumptions", "fit"), Column("model, this rig, 0.05 px", "rig_seed")]
    cols += [Column(f"model, this rig, {m}'s sigma_d", f"model {m}") for m in matchers]
    cols += [Column(f"measured, {m} [95 %]", f"meas {m}") for m in matchers]
    return Table(cols, rows)


def disparity_table(results: dict) -> Table:
    rows = []
    for lv in results["levels"]:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            c = d["correlation"]
            rows.append({"res": _res(lv), "m": m, "mode": _num(d["sigma_d_mode_px"]),
                         "q": "-" if not d.get("quantum_px") else f"{_num(d['quantum_px'])} "
                              f"({_num(d['mode_in_quanta'], 2)} q)",
                         "median": _num(d["sigma_d_median_px"]), "valid": fmt(d["valid_fraction"], pct=True),
                         "bias": _num(d["systematic"]["median_px"]), "brms": _num(d["systematic"]["rms_px"]),
                         "bad1": fmt(d["ground_error_above_px"].get("1"), pct=True, pct_digits=1),
                         "rx": _num(c["x"][1] if len(c["x"]) > 1 else None, 2),
                         "ry": _num(c["y"][1] if len(c["y"]) > 1 else None, 2), "px": d["n_pixels"]})
    return Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                  Column("pixels", "px"), Column("modal sigma_d (px)", "mode"),
                  Column("disparity quantum (px; the mode in quanta)", "q"), Column("median sigma_d (px)", "median"),
                  Column("valid", "valid"), Column("median systematic error (px)", "bias"),
                  Column("rms systematic error (px)", "brms"), Column("ground errors > 1 px", "bad1"),
                  Column("error correlation at 1 px, x", "rx"), Column("at 1 px, y", "ry")], rows)


def detection_table(results: dict) -> Table:
    rows = []
    for lv in results["levels"]:
        for m, r in lv["matchers"].items():
            for ob in r["obstacles"]:
                mo = ob["model"]
                rows.append({"res": _res(lv), "m": m, "h": f"{ob['height_mm']:.0f}", "D": f"{ob['distance_mm'] / 1000:.1f}",
                             "px": ob["visible_pixels"], "meas": _rate(ob["detected"]),
                             "zone": _rate(ob["detected_in_zone"]), "chance": _num(ob["chance_from_false_alarms"], 2),
                             "mod": _num((mo["sigma_d_measured"] or {}).get("p_d")),
                             "hw": _num(ob["window_true_height_max_mm"]),
                             "modw": _num((mo.get("sigma_d_measured_window_height") or {}).get("p_d")),
                             "mods": _num((mo["sigma_d_seed"] or {}).get("p_d"))})
    return Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                  Column("height (mm)", "h"), Column("distance (m)", "D"), Column("obstacle pixels", "px"),
                  Column("measured P_D [95 %] (k/n)", "meas"), Column("in its zone", "zone"),
                  Column("by chance", "chance"), Column("model P_D, modal sigma_d", "mod"),
                  Column("highest true window height (mm)", "hw"), Column("model P_D at that height", "modw"),
                  Column("model P_D, 0.05 px", "mods")], rows)


def false_alarm_table(results: dict) -> Table:
    rows = []
    for lv in results["levels"]:
        for m, r in lv["matchers"].items():
            fa = r["false_alarms"]
            for b in fa["by_distance"] + [dict(fa, distance_lo_mm=None)]:
                whole = b.get("distance_lo_mm") is None
                mo = b["model"] if not whole else None
                rows.append({"res": _res(lv), "m": m,
                             "D": "all" if whole else f"{b['distance_lo_mm'] / 1000:.1f}-{b['distance_hi_mm'] / 1000:.1f}",
                             "win": b["windows"] if not whole else fa["windows_per_realisation"],
                             "rate": _rate(b["rate"]), "efa": _efa(b),
                             "real": "n/a" if b["over_realisations"]["lo"] is None else
                             f"{_num(b['over_realisations']['mean'])} [{_num(b['over_realisations']['lo'])}, "
                             f"{_num(b['over_realisations']['hi'])}]",
                             "mod": "-" if whole else _num((mo["sigma_d_measured"] or {}).get("p_fa")),
                             "modl": "-" if whole else _num((mo["sigma_d_local"] or {}).get("p_fa")),
                             "modp": _num(b["model_per_pixel"]["p_fa"]),
                             "mods": "-" if whole else _num((mo["sigma_d_seed"] or {}).get("p_fa"))})
    return Table([Column("resolution", "res", align="left"), Column("matcher", "m", align="left"),
                  Column("distance (m)", "D"), Column("ground windows", "win"),
                  Column("measured P_FA per window [95 %] (k/n)", "rate"),
                  Column("E[FA] over the counted region [95 %]", "efa"),
                  Column("P_FA, mean over realisations [95 % t]", "real"),
                  Column("model P_FA, modal sigma_d", "mod"), Column("model P_FA, local median sigma_d", "modl"),
                  Column("model P_FA, each pixel's sigma_d and bias", "modp"),
                  Column("model P_FA, 0.05 px", "mods")], rows)


def _inside(value, r) -> bool | None:
    if value is None or r is None or r.get("lo") is None:
        return None
    return r["lo"] <= value <= r["hi"]


def _agreement(model_p, rate) -> str:
    a = _inside(model_p, rate)
    return "inside the measured interval" if a else ("outside the measured interval" if a is False else "n/a")


#: A quantised matcher's modal sample std within this many quanta (``quantum_px``) does not resolve a bound of
#: that size: its sample std takes only a few lattice values there (code flips), see
#: :func:`vtcsuite.analysis.stereo_matching.disparity_quantum_px`.
QUANTA_UNRESOLVED = 3.0


def _disparity_noise_finding(levels: list, n_real: int) -> str:
    """The disparity-noise finding: every modal sigma_d, the seed's bound compared first with the modes that
    resolve it (continuous matchers, or quantised ones above :data:`QUANTA_UNRESOLVED` quanta), and why a
    quantised matcher's mode near its quantum does not."""
    S = SEED_EXAMPLE
    bound = S.sigma_d_modal_max_px
    rows = [(lv, m, r["disparity"]) for lv in levels for m, r in lv["matchers"].items()]
    parts = [f"{m} at {_res(lv)}: {_num(d['sigma_d_mode_px'])} px" for lv, m, d in rows]
    resolved, unresolved = [], []
    for lv, m, d in rows:
        mode, q = d["sigma_d_mode_px"], d.get("quantum_px")
        if mode is None:
            continue
        (unresolved if q and mode <= QUANTA_UNRESOLVED * q else resolved).append((lv, m, d))
    text = (f"**Disparity noise.** Modal per-pixel sample std of disparity over {n_real} realisations: "
            f"{'; '.join(parts)}. The seed reports a mode below {bound:g} px at both resolutions. ")
    if resolved:
        below = [x for x in resolved if x[2]["sigma_d_mode_px"] < bound]
        text += ("Compared with the modes that resolve it ("
                 + "; ".join(f"{m} at {_res(lv)} {_num(d['sigma_d_mode_px'])} px = "
                             f"{d['sigma_d_mode_px'] / bound:.2g} x {bound:g}"
                             + ("" if not d.get("quantum_px") else f", {d['mode_in_quanta']:.1f} quanta")
                             for lv, m, d in resolved)
                 + f"), {len(below)} of {len(resolved)} are below it"
                 + ("." if below else ": the claim is not reproduced by the continuous (sub-pixel fitted) matcher "
                    "on this scene."))
    else:
        text += "No matcher's mode resolves it (each is within a few quanta of its disparity quantum)."
    if unresolved:
        by_m = {}
        for lv, m, d in unresolved:
            by_m.setdefault(m, []).append((lv, d))
        for m, items in by_m.items():
            q = items[0][1]["quantum_px"]
            st = items[0][1]["std_steps_px"] or {}
            n_b = sum(1 for _, d in items if d["sigma_d_mode_px"] < bound)
            text += (f" {m}'s disparity is quantised: every estimate is a multiple of {_num(q)} px (measured on its "
                     f"maps; 1/{1 / q:.0f} px), so its per-pixel sample std over {n_real} realisations takes only the "
                     f"values q sqrt(j / (n (n - 1))), j an integer: one realisation one code off gives "
                     f"{_num(st.get('one_flip_px'))} px, a pixel flipping between two adjacent codes "
                     f"{_num(st.get('two_codes_px'))} px. Its modes ("
                     + ", ".join(f"{_num(d['sigma_d_mode_px'])} px at {_res(lv)} = {d['mode_in_quanta']:.2f} quanta"
                                 for lv, d in items)
                     + f") lie within {QUANTA_UNRESOLVED:g} quanta, as does the seed's {bound:g} px "
                     f"({bound / q:.2f} quanta): they count code flips rather than measure a continuous noise, and "
                     f"the {n_b} of {len(items)} below {bound:g} px neither confirm nor refute the seed.")
    text += (f" With {n_real} realisations one pixel's sample std scatters by about "
             f"{100 / math.sqrt(2 * (n_real - 1)):.0f} % and the mode of Gaussian pixels' sample stds lies at "
             f"sqrt((n - 2)/(n - 1)) = {math.sqrt((n_real - 2) / (n_real - 1)):.2f} of their sigma "
             "(disparity_statistics, Notes). The median is above the mode everywhere: the noise varies across the "
             "image (it grows with distance, see the range-noise figure), so one sigma_d is a coarse summary.")
    return text



def findings(results: dict) -> list:
    """Findings sentences, every number from ``results`` (model against measurement, with reasons)."""
    S = SEED_EXAMPLE
    ex = results["seed_example"]
    rig = results["spec"]["data"]["rig"]
    det = results["config"]["detector"]
    levels = results["levels"]
    n_real = levels[0]["realisations"]
    out = []
    # 0. the seed's own arithmetic
    sa = ex["seed_assumptions"]
    rows = {(r["quantity"], r["resolution"]): r for r in sa["rows"]}
    pd05 = [rows.get(("P_D if sigma_d were the seed's 0.05 px", f"{r}x{c}")) for r, c in S.resolutions_px]
    if all(pd05):
        out.append(
            f"**The seed's example needs more noise than the seed measured.** The model reproduces P_D 0.89 / 0.99 "
            f"and E[FA] 9 / 0.03 (60 x 64 / 120 x 128) only with an effective sigma_d of {sa['sigma_d_px']:.3f} px "
            f"per pixel ({sa['sigma_d_px'] / S.sigma_d_modal_max_px:.1f} times the seed's modal 0.05 px; fitted with "
            f"H = {sa['camera_height_mm']:.0f} mm, pitch {sa['pitch_deg']:.2f} deg, {sa['window_px']} px windows, "
            f"threshold {sa['threshold_mm']:.0f} mm, {sa['n_windows'][0]:.0f} / {sa['n_windows'][1]:.0f} windows); "
            f"with 0.05 px the same model gives P_D {_num(pd05[0]['model'])} / {_num(pd05[1]['model'])} "
            "(docs/stereo.md). "
            + "At " + "; at ".join(f"{k} the ground's height noise with 0.05 px is {v['sigma_h_mm']:.1f} mm on the "
                        f"seed's fitted rig at {S.lookahead_mm / 1000:.3g} m and "
                        f"{_num(ex['levels'][str(lv['level'])]['model_seed_sigma']['sigma_h_mm'])} mm on this one at the "
                        f"detector's look-ahead {ex['lookahead_mm'] / 1000:.3g} m (cameras {rig['camera_height_mm']:g} "
                        f"mm up, pitched {rig['pitch_deg']:g} deg)"
                        for lv in levels for k, v in ex["seed_rig_at_seed_sigma"].items() if k == _res(lv)
                        and ex["levels"][str(lv["level"])]["model_seed_sigma"])
            + ".")
    # 1. disparity noise against the seed's bound (a quantised matcher's mode within a few quanta does not resolve it)
    out.append(_disparity_noise_finding(levels, n_real))
    # 2. systematic and gross errors, correlation
    parts, corr = [], []
    for lv in levels:
        for m, r in lv["matchers"].items():
            d = r["disparity"]
            parts.append(f"{m} at {_res(lv)}: median {_num(d['systematic']['median_px'])} px (rms "
                         f"{_num(d['systematic']['rms_px'])} px), "
                         f"{fmt(d['ground_error_above_px'].get('1'), pct=True, pct_digits=1)} of ground estimates off "
                         "by more than 1 px")
            c = d["correlation"]
            if len(c["x"]) > 1:
                corr.append(f"{m} at {_res(lv)}: {_num(c['x'][1], 2)} (x), {_num(c['y'][1], 2)} (y)")
    out.append("**Systematic and gross errors, correlation.** Systematic error (each pixel's mean minus the truth): "
               + "; ".join(parts) + ". Correlation of the random disparity errors at a lag of 1 px: "
               + "; ".join(corr) + ". The errors are spatially correlated, as the seed found: the pooled binomial "
               "intervals on false alarms (windows as independent trials) are too narrow, and the interval over "
               "realisations beside them in the false-alarm table is the robust one.")
    # 3. range noise: the sigma_Z law, and 20 m
    law, at20 = [], []
    for lv in levels:
        Z20 = float(ground_depth_mm(S.sigma_range_at_mm, rig["camera_height_mm"], rig["pitch_deg"]))
        model = float(depth_sigma_mm(Z20, S.sigma_d_modal_max_px, lv["f_px"], rig["baseline_mm"]))
        meas = []
        for m, r in lv["matchers"].items():
            rn = r["range_noise"]
            near = [b for b in rn if b["distance_mm"] <= 10000]
            if near:
                q = np.array([b["sigma_z_measured_mm"] / b["sigma_z_model_local_mm"] for b in near])
                law.append(f"{m} at {_res(lv)} {q.min():.2f}-{q.max():.2f}")
            v = _sigma_z_at(rn, S.sigma_range_at_mm)
            if v is None:
                meas.append(f"{m}: no valid range bin reaches 20 m")
            else:
                far = min(rn, key=lambda b: abs(b["distance_mm"] - S.sigma_range_at_mm))
                meas.append(f"{m}: {v:.0f} mm (median sigma_d {far['sigma_d_median_px']:.2f} px there)")
        at20.append(f"at {_res(lv)} 0.05 px gives {model:.0f} mm, measured " + ", ".join(meas))
    out.append("**Range noise.** sigma_Z = Z^2 sigma_d / (f B) holds where it is fed the local disparity noise: "
               "measured over predicted (each distance bin's median sigma_d) on the ground within 10 m: "
               + "; ".join(law) + ". At 20 m (seed: 250-500 mm): " + "; ".join(at20) + ". The seed's own numbers "
               "give 650 mm at 60 x 64 and 325 mm at 120 x 128, so 25-50 cm fits 120 x 128 only (docs/stereo.md); "
               "here 20 m lies in the top rows of the image, where the road is seen at a grazing angle and the "
               "pyramid has averaged its texture away, and the matchers' noise there is many times their mode.")
    # 4. the seed's example, model against measurement
    for lv in levels:
        e = ex["levels"][str(lv["level"])]
        for m, em in e["matchers"].items():
            mod, r = em["model"] or {}, lv["matchers"][m]
            pd, fa = em["measured_p_d"], em["measured_false_alarms"]
            if pd is None:
                continue
            ob = r["obstacles"][ex["obstacle_index"]]
            s = (f"**Seed example at {_res(lv)}, {m}** ({ob['height_mm'] / 10:g} cm at {ob['distance_mm'] / 1000:g} m, "
                 f"threshold {det['threshold_mm']:.0f} mm, modal sigma_d {_num(em['sigma_d_mode_px'])} px, model "
                 f"sigma_h {_num(mod.get('sigma_h_obstacle_mm'))} mm): measured P_D {_rate(pd)}, the model's "
                 f"{_num(mod.get('p_d'))} is {_agreement(mod.get('p_d'), pd)}")
            if _inside(mod.get("p_d"), pd) is False:
                s += (f" (the highest true window height on the obstacle is {_num(ob['window_true_height_max_mm'])} mm, "
                      f"where the model gives {_num((ob['model'].get('sigma_d_measured_window_height') or {}).get('p_d'))}; "
                      f"matching over support windows mixes its {ob['visible_pixels']} pixels with the ground)")
            if fa is not None:
                fm, pp = fa["model"], fa["model_per_pixel"]
                s += (f". Flat ground within {100 * det['lookahead_band']:.3g} % of {det['lookahead_mm'] / 1000:.3g} m: P_FA {_rate(fa['rate'])} per window, E[FA] over the "
                      f"{fa['n_windows']:.0f}-window region {_efa(fa)}; the model gives "
                      f"{_num((fm['sigma_d_measured'] or {}).get('expected_fa'))} with the modal sigma_d, "
                      f"{_num((fm['sigma_d_local'] or {}).get('expected_fa'))} with the band's median sigma_d "
                      f"({_num(fa['sigma_d_median_px'])} px) and {_num(pp['expected_fa'])} with each pixel's measured "
                      "sigma_d and systematic error")
                verdict = {k: _inside(v, fa["rate"]) for k, v in (
                    ("modal", (fm["sigma_d_measured"] or {}).get("p_fa")), ("per-pixel", pp["p_fa"]))}
                if verdict["modal"] and verdict["per-pixel"] is False:
                    s += (": the modal-sigma_d model agrees; the per-pixel Gaussian model over-predicts, likely because "
                          f"a few gross errors among {n_real} realisations inflate a pixel's std and bias (the errors are "
                          "not Gaussian per pixel)")
                elif verdict["modal"]:
                    s += ": the model agrees"
                if verdict["modal"] is False:
                    if verdict["per-pixel"]:
                        s += (": the modal-sigma_d model disagrees, and the per-pixel Gaussian model agrees, so the "
                              "cause is the one-sigma_d assumption (noise and bias vary from pixel to pixel), not the "
                              "Gaussian tail")
                    else:
                        s += (": the model disagrees even with each pixel's own sigma_d and bias, so the false alarms "
                              "come from errors outside a Gaussian of the pixel's scatter: gross mismatches ("
                              f"{fmt(r['disparity']['ground_error_above_px'].get('1'), pct=True, pct_digits=1)} of ground "
                              "estimates off by more than 1 px) that a per-pixel std over "
                              f"{n_real} realisations does not capture")
            out.append(s + ".")
    # 5. an obstacle as tall as the threshold
    at_t = [(lv, m, ob) for lv in levels for m, r in lv["matchers"].items() for ob in r["obstacles"]
            if abs(ob["height_mm"] - det["threshold_mm"]) <= 0.05 * det["threshold_mm"]]
    if at_t:
        out.append("**An obstacle as tall as the threshold** (model P_D 0.5 whatever the noise): measured "
                   + "; ".join(f"{m} at {_res(lv)} {_rate(ob['detected'])} (chance from false alarms on its "
                               f"{ob['windows']} windows {_num(ob['chance_from_false_alarms'], 2)})"
                               for lv, m, ob in at_t)
                   + ". Where the chance is small, the matcher lowers the box's top edge (its support window averages "
                   "it with the ground behind) and a box at the threshold is missed; where it is large, false alarms "
                   "on the box's windows make the 'detections'.")
    # 6. resolution
    if len(levels) >= 2:
        fine, coarse = max(levels, key=lambda lv: lv["cols_px"]), min(levels, key=lambda lv: lv["cols_px"])
        parts = []
        for m in fine["matchers"]:
            a_, b_ = fine["matchers"][m]["false_alarms"]["rate"], coarse["matchers"][m]["false_alarms"]["rate"]
            lower = a_["hi"] < b_["lo"]
            parts.append(f"{m}: {_rate(a_, 3)} at {_res(fine)} against {_rate(b_, 3)} at {_res(coarse)} "
                         f"({'lower, as predicted' if lower else 'not lower: the prediction fails'})")
        far = []
        for lv in (fine, coarse):
            for m, r in lv["matchers"].items():
                fa = r["false_alarms"]
                k_far = sum(b["fires"] for b in fa["by_distance"] if b["distance_lo_mm"] >= 10000)
                far.append(f"{m} at {_res(lv)} {fmt(k_far / fa['fires'] if fa['fires'] else None, pct=True)}")
        out.append("**Resolution.** The model's height noise halves per pyramid level up (f_px doubles), so it predicts "
                   "fewer false alarms per window at the finer level. Over all flat-ground windows: "
                   + "; ".join(parts) + ". Share of the false alarms in the distance bins that start beyond 10 m: "
                   + "; ".join(far)
                   + ": the far field, where the road is foreshortened and the matchers' noise is many times their "
                   "mode, decides the count.")
    return out


def stereo_metrics(results: dict) -> dict:
    """The condensed ``metrics.json``: per level and matcher the modal sigma_d, the flat-ground false-alarm
    rate and expected count, the detection rate per obstacle; the seed example; the timing."""
    lv_out = {}
    for lv in results["levels"]:
        ms = {}
        for m, r in lv["matchers"].items():
            fa = r["false_alarms"]
            ms[m] = {"sigma_d_mode_px": r["disparity"]["sigma_d_mode_px"],
                     "sigma_d_median_px": r["disparity"]["sigma_d_median_px"],
                     "systematic_median_px": r["disparity"]["systematic"]["median_px"],
                     "valid_fraction": r["disparity"]["valid_fraction"],
                     "p_fa": fa["rate"]["rate"], "p_fa_interval": [fa["rate"]["lo"], fa["rate"]["hi"]],
                     "expected_fa": fa["expected_fa"], "expected_fa_interval": fa["expected_fa_interval"],
                     "detection": {f"{o['height_mm']:.0f}mm@{o['distance_mm']:.0f}mm": {
                         "rate": o["detected"]["rate"], "interval": [o["detected"]["lo"], o["detected"]["hi"]],
                         "model_p_d": (o["model"]["sigma_d_measured"] or {}).get("p_d")} for o in r["obstacles"]}}
        lv_out[_res(lv)] = {"level": lv["level"], "n_windows_counted": lv["n_windows_counted"], "matchers": ms}
    ex = results["seed_example"]
    seed = {}
    for lv in results["levels"]:
        e = ex["levels"][str(lv["level"])]
        seed[_res(lv)] = {"seed": e["seed"], "model_seed_sigma": e["model_seed_sigma"],
                          "matchers": {m: {"sigma_d_mode_px": v["sigma_d_mode_px"], "model": v["model"],
                                           "measured_p_d": v["measured_p_d"],
                                           "measured_false_alarms": None if v["measured_false_alarms"] is None else {
                                               k: v["measured_false_alarms"][k] for k in
                                               ("rate", "expected_fa", "expected_fa_interval", "n_windows")}}
                                       for m, v in e["matchers"].items()}}
    return to_jsonable({"config": results["config"], "spec": {k: results["spec"][k] for k in ("name", "source",
                                                                                              "digest")},
                        "realisations": results["levels"][0]["realisations"] if results["levels"] else 0,
                        "levels": lv_out, "seed_example": seed, "timing": results["timing"]})


def write_stereo_report(out_dir="reports/stereo", spec="stereo_gravel", quick: bool = True, *,
                        data_dir="out/stereo-report", matchers=("sgbm", "ssd"), progress: bool = True,
                        overrides: dict | None = None) -> Path:
    """Run :func:`run_stereo` on ``spec`` (profile ``quick`` or ``full``: :data:`PROFILES`, then
    ``overrides``), the dataset in ``data_dir`` (resumable); write ``out_dir/README.md``, ``index.html``,
    ``metrics.json``, ``results.json`` and the figures. Returns the README's path."""
    t0 = time.perf_counter()
    profile = "quick" if quick else "full"
    base = _as_spec(spec)
    s = base.with_overrides({**PROFILES[profile], **(overrides or {})})
    out = Path(out_dir)
    made_by = f"vtcsuite stereo-report --out {out_dir}" + ("" if quick else " --full")
    results = run_stereo(s, out, matchers=matchers, progress=progress, data_dir=Path(data_dir) / f"{s.name}-{profile}",
                         made_by=made_by)
    wall = time.perf_counter() - t0
    rig, rend = s.rig, s.render
    obst = ", ".join(f"{o.height_mm / 10:g} cm at {o.distance_mm / 1000:g} m" for o in s.obstacles)
    det = results["config"]["detector"]
    lv_text = ", ".join(f"level {lv['level']} ({_res(lv)}, f = {lv['f_px']:.1f} px, {lv['n_windows_counted']:.0f} "
                        "counted windows)" for lv in results["levels"])
    t = results["timing"]
    intro = [
        (f"Made by `{made_by}` ({profile} profile: {rend.realisations} realisations, {rend.spp} spp, "
         f"{rig.rows_px} x {rig.cols_px} px reduced to {lv_text}). Wall time of this invocation {wall:.0f} s on this "
         f"machine (rendering {t['render_s']:.0f} s, reduction and analysis {t['reduce_s'] + t['analysis_s']:.0f} s); "
         f"the frame headers record {np.nansum(t['render_seconds_per_pair']):.0f} s of rendering for the "
         f"{len(t['render_seconds_per_pair'])} pairs ({np.nanmean(t['render_seconds_per_pair']):.1f} s per pair, "
         f"one single-threaded worker per core); the dataset is kept in `{data_dir}/` and resumed by a second "
         "run. Seed 001's stereo study (first part of "
         "`shared/seeds/001`): a rectified pair over a gravel road with box obstacles, rendered with Mitsuba "
         "(pinhole, noise-free render plus white sensor noise), disparity by OpenCV's SGBM and a seed-style SSD "
         "matcher, per-pixel disparity noise over realisations against the exact truth, and the simple "
         "detector (a window fires where its mean height above the ground exceeds a threshold) measured "
         "against the model of `vtcsuite.analysis.stereo_model` (equations: [docs/stereo.md](../../docs/stereo.md))."),
        "",
        (f"Scene `{s.source}`: baseline {rig.baseline_mm:g} mm, cameras {rig.camera_height_mm:g} mm above the "
         f"ground, pitched down {rig.pitch_deg:g} deg, {rig.fov_deg:g} deg horizontal field of view; ground "
         f"`{s.ground.texture}` at {s.ground.texel_mm:g} mm per texel; obstacles (brick boxes): {obst}; sensor "
         f"noise {s.noise.sigma_dn:g} (of the [0, 1] image) at full resolution. Detector: threshold "
         f"{det['threshold_mm']:.1f} mm on the mean height of {det['window_px']} x {det['window_px']} px windows "
         f"tiling the frame, false alarms counted over {100 * det['region_fraction']:.1f} % of the frame (the "
         f"seed's 'image window'), flat-ground windows within {100 * det['lookahead_band']:.3g} % of the look-ahead "
         f"{det['lookahead_mm'] / 1000:.4g} m make the seed-example band; all from {det['source']} (the values "
         f"that `seed_example_assumptions()` fits to the seed's example, docs/stereo.md). Intervals: {100 * CONFIDENCE:.0f} % "
         f"{results['config']['interval_method']} (binomial over realisations for detection, over "
         "windows x realisations for false alarms)."),
    ]
    sections = [
        ("The seed's example: 10 km/h, 30 cm, 8.4 m", [
            ("Seed says / model gives / measured. 'Model, seed's fitted assumptions': the assumptions of "
             "`seed_example_assumptions()` that reproduce the seed's numbers (its own rig and a fitted effective "
             "sigma_d, docs/stereo.md). 'Model, this rig': the same model with this scene's rig, at the measured "
             "modal sigma_d of each matcher or at the seed's 0.05 px. Measured: the spec's obstacle nearest the "
             f"seed's example, and flat-ground windows within {100 * det['lookahead_band']:.3g} % of the detector's "
             f"look-ahead, {det['lookahead_mm'] / 1000:.4g} m."),
            seed_table(results)]),
        ("Findings", [b for f in findings(results) for b in (f, "")][:-1]),
        ("Detection and false alarms against distance", [
            FigureRef("model_curves.png", "model P_D and expected false alarms against distance, measured points"),
            ("Per obstacle (a detection: a window holding one of the obstacle's pixels fires in that realisation; "
             "'in its zone': any window within the zone margin of its pixels; 'by chance': 1 - (1 - p)^n, the "
             "probability that one of its n windows fires at the flat-ground false-alarm rate p of its distance):"),
            detection_table(results),
            ("Flat ground, per distance bin (windows of ground pixels only, outside every obstacle zone, with a "
             "range at every pixel):"),
            false_alarm_table(results)]),
        ("Disparity noise", [
            disparity_table(results),
            FigureRef("sigma_d_histogram.png", "histogram of the per-pixel sample std of disparity"),
            FigureRef("error_correlation.png", "spatial correlation of the disparity errors"),
            FigureRef("range_noise.png", "range noise on the ground against distance"),
            FigureRef("example_pair.png", "an example pair, its disparity map, truth and error")]),
    ]
    report = Report("Stereo range noise and obstacle detectability (seed 001, first part)", intro=intro,
                    sections=sections)
    report.write(out, markdown_name="README.md")
    write_metrics(out / "metrics.json", {**stereo_metrics(results), "wall_s": wall, "profile": profile})
    return out / "README.md"
