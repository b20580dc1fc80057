r"""Windows (fixations) as the unit of analysis: the IQM and the cues per image window.

The observer of ``shared/seeds/000`` fixates points: the VTC of Eq. 1 is a cue of the range to the
surface seen at the fixation, and the IQM of Eq. 3 measures the blur in a window around it. With a
single fronto-parallel plane every window sees the same range and one window per frame is enough;
with a slanted plane, several plates or an occluder the range varies across the frame, so each
window is compared with the theory at *its own* range history:

.. math::
    \mathrm{VTC}_w = -\frac{R_0 \dot Z_w}{Z_w (Z_w - R_0)}, \qquad
    \mathrm{VTC}_{m,w} = \frac{\dot{\mathrm{IQM}}_w}{\mathrm{IQM}_w}

where ``Z_w(t)`` is the depth (mm, along the optical axis) seen at the window's centre, ``IQM_w``
the IQM summed over the window's box only, and the TVTC likewise (Eq. 2 and
``IQM''/IQM - (IQM'/IQM)^2``).

- :class:`Window`: a named half-open pixel box ``(row_start, row_stop, col_start, col_stop)``;
- :func:`grid_windows`, :func:`box_windows`: windows from a grid or from a user's
  ``[x0, y0, x1, y1]`` boxes, checked against the frame (:func:`check_window`);
- :func:`window_iqms`: the IQM series of every window (raw, and debiased from two half-budget
  renders with :func:`~vtcsuite.analysis.pipeline.debiased_iqm`);
- :func:`analyze_windows`: per window the theoretical and measured cues, the evaluation range and
  the metrics, reusing :func:`~vtcsuite.analysis.pipeline.analyze_series`,
  :func:`~vtcsuite.analysis.pipeline.evaluation_range` and
  :func:`~vtcsuite.analysis.pipeline.cue_metrics`;
- :func:`windows_table_rows`: one row per window for a report table.

Pixel conventions (those of :mod:`vtcsuite.scenes.geometry`): pixel ``(col, row)`` covers the
continuous image square ``[col, col + 1) x [row, row + 1)`` and has its centre at
``(col + 0.5, row + 0.5)``; a box of columns ``[c0, c1)`` and rows ``[r0, r1)`` spans
``[c0, c1] x [r0, r1]`` and its centre is ``((c0 + c1) / 2, (r0 + r1) / 2)`` in ``(col, row)``
order. The caller evaluates the ground truth ``Z`` at that continuous point (for a box of even
size it falls on a pixel corner, not a pixel centre).

Arrays in, small results out; nothing here reads a file or renders (the experiment layer does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtcsuite.imaging import blur_radius
from vtcsuite.scenes.windows import Window, box_windows, check_offsets, check_window, grid_windows  # noqa: F401 (re-exported)

from .iqm import iqm
from .pipeline import analyze_series, debiased_iqm, evaluation_range

__all__ = ["Window", "WindowIQMs", "analyze_windows", "box_windows", "check_window", "grid_windows", "window_iqms",
           "windows_table_rows"]


@dataclass(frozen=True)
class WindowIQMs:
    """The IQM series of every window, shape ``(n_windows, n_frames)``.

    ``raw``: the IQM of the images; ``debiased``: ``2 IQM(mean) - (IQM(a) + IQM(b)) / 2`` of the
    two half-budget renders (:func:`~vtcsuite.analysis.pipeline.debiased_iqm`), ``None`` without
    halves. ``windows``: the windows, in row order.
    """

    raw: np.ndarray
    debiased: np.ndarray | None
    windows: tuple

    def series(self, source: str = "auto") -> np.ndarray:
        """The series the cues use: ``"debiased"`` when available (``"auto"``), or ``"raw"``."""
        if source == "auto":
            return self.debiased if self.debiased is not None else self.raw
        if source == "raw":
            return self.raw
        if source == "debiased":
            if self.debiased is None:
                raise ValueError("source = 'debiased' needs the half-budget images (halves=...), none were given")
            return self.debiased
        raise ValueError(f"source must be 'auto', 'raw' or 'debiased', got source={source!r}")


def _stack(images, what):
    if isinstance(images, np.ndarray):
        if images.ndim != 3:
            raise ValueError(f"{what} must be (n_frames, H, W) or a sequence of 2-D images, got shape {images.shape}")
        return [images[i] for i in range(images.shape[0])]
    seq = list(images)
    for i, im in enumerate(seq):
        if np.ndim(im) != 2:
            raise ValueError(f"{what}[{i}] must be a 2-D image, got shape {np.shape(im)}")
    return seq


def window_iqms(images, windows, *, Lc: int, Lr: int, halves=None) -> WindowIQMs:
    """The IQM (Eq. 3, :func:`~vtcsuite.analysis.iqm.iqm`) of every window in every frame.

    Parameters
    ----------
    images : array_like (n_frames, H, W), or a sequence of (H, W) arrays
        The frames (luminance, any linear unit). All of one size.
    windows : sequence of Window
        Checked against the frame size (:func:`check_window`) before any IQM is computed.
    Lc, Lr : int
        The IQM offsets (px).
    halves : (images_a, images_b), optional
        The two half-budget renders of each frame (same shapes as ``images``, whose frames are
        their mean); with them the debiased series is returned too.

    Returns
    -------
    WindowIQMs
        ``raw`` and ``debiased`` (or ``None``), each ``(n_windows, n_frames)``, in the images' unit.
    """
    Lc, Lr = check_offsets(Lc, Lr)
    frames = _stack(images, "images")
    if not frames:
        raise ValueError("images is empty: need at least one frame")
    windows = tuple(windows)
    if not windows or not all(isinstance(w, Window) for w in windows):
        raise ValueError(f"windows must be a non-empty sequence of Window, got {windows!r}")
    shape = np.shape(frames[0])
    sets = [("images", frames)]
    if halves is not None:
        try:
            a, b = halves
        except (TypeError, ValueError):
            raise ValueError("halves must be (images_a, images_b)") from None
        sets += [("halves[0]", _stack(a, "halves[0]")), ("halves[1]", _stack(b, "halves[1]"))]
    for what, seq in sets:
        if len(seq) != len(frames):
            raise ValueError(f"{what} has {len(seq)} frames, images has {len(frames)}")
        for i, im in enumerate(seq):
            if np.shape(im) != shape:
                raise ValueError(f"{what}[{i}] has shape {np.shape(im)}, images[0] has {shape}")
    H, W = int(shape[0]), int(shape[1])
    for w in windows:
        check_window(w, W, H, Lc=Lc, Lr=Lr)

    def series(seq):
        return np.array([[iqm(im, Lc=Lc, Lr=Lr, window=w.box_px) for im in seq] for w in windows], dtype=float)

    raw = series(frames)
    deb = debiased_iqm(raw, series(sets[1][1]), series(sets[2][1])) if halves is not None else None
    return WindowIQMs(raw=raw, debiased=deb, windows=windows)


def _per_window(x, n_w, n_t, key):
    a = np.asarray(x, dtype=float)
    if a.shape != (n_w, n_t):
        raise ValueError(f"{key} must have shape (n_windows, n_frames) = ({n_w}, {n_t}), got {a.shape}")
    return a


def analyze_windows(t_s, windows, Z_mm, Z_dot_mm_s, Z_ddot_mm_s2, R0_mm, iqm_series, *, k_px_mm, Lc: int, Lr: int,
                    method: str = "causal_poly", method_params=None) -> list:
    r"""Measured against theoretical VTC and TVTC, window by window, each at its own range.

    Parameters
    ----------
    t_s : array_like (n_frames,)
        Frame times (s).
    windows : sequence of Window
        The windows, in the row order of the arrays below.
    Z_mm, Z_dot_mm_s, Z_ddot_mm_s2 : array_like (n_windows, n_frames)
        Ground truth per window: the depth ``Z`` (mm, along the optical axis) seen at the window's
        centre (:attr:`Window.centre_px`) and its exact first (mm/s) and second (mm/s^2) time
        derivatives, from the scene geometry (the caller's job; for a fronto-parallel plane they are
        the plane's ``R``, ``R_dot``, ``R_ddot``).
    R0_mm : float
        Focus distance (mm), > 0.
    iqm_series : array_like (n_windows, n_frames), or WindowIQMs
        The IQM series the cues are measured from; a :class:`WindowIQMs` gives its
        :meth:`WindowIQMs.series` (debiased when available).
    k_px_mm : float
        Camera constant of Eq. A4, ``k = a f_px`` (px mm): the window's blur radius is
        ``|k (1/R0 - 1/Z)|`` px.
    Lc, Lr : int
        The IQM offsets (px): the evaluation range needs a blur of at least ``BLUR_MARGIN``
        ``max(Lc, Lr)`` px.
    method, method_params
        The derivative estimator (:mod:`~vtcsuite.analysis.derivatives`), as in
        :func:`~vtcsuite.analysis.pipeline.analyze_series`.

    Returns
    -------
    list of dict
        One per window, in order: ``name``, ``box_px``, ``centre_px`` ``(col, row)``, ``Z_mm``,
        ``Z_dot_mm_s``, ``Z_ddot_mm_s2``, ``blur_radius_px`` (unsigned), ``iqm``, ``vtc_theory``,
        ``tvtc_theory`` (1/s, 1/s^2; NaN where ``Z <= R0``), ``vtc_measured``, ``tvtc_measured``,
        ``eval_range_rule`` (:func:`~vtcsuite.analysis.pipeline.evaluation_range` on the window's
        own blur), ``metrics`` (:func:`~vtcsuite.analysis.pipeline.cue_metrics` over that range),
        ``evaluated`` (bool) and ``why`` (the rule, and why nothing qualifies where nothing does).
        Windows where no frame qualifies (every ``Z <= R0``, or the blur never reaches the margin)
        are kept, with ``evaluated`` False and ``metrics["n_frames"] == 0``.

    Notes
    -----
    Frames where the window sees ``Z <= R0`` get no blur radius for the evaluation rule (the cue is
    undefined there, Eqs. 1-2), so the evaluation range stays beyond the focus. The range is an
    interval of ``Z`` (as for a whole frame): for a history that is monotone in time (an approach,
    a recession) it selects exactly the frames that qualify.
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t_s must be 1-D (n_frames,), got shape {t.shape}")
    windows = tuple(windows)
    if not windows or not all(isinstance(w, Window) for w in windows):
        raise ValueError(f"windows must be a non-empty sequence of Window, got {windows!r}")
    n_w, n_t = len(windows), t.size
    if isinstance(iqm_series, WindowIQMs):
        iqm_series = iqm_series.series()
    Z = _per_window(Z_mm, n_w, n_t, "Z_mm")
    Zd = _per_window(Z_dot_mm_s, n_w, n_t, "Z_dot_mm_s")
    Zdd = _per_window(Z_ddot_mm_s2, n_w, n_t, "Z_ddot_mm_s2")
    series = _per_window(iqm_series, n_w, n_t, "iqm_series")
    R0 = float(R0_mm)
    if not R0 > 0:
        raise ValueError(f"R0_mm must be > 0, got R0_mm={R0_mm!r}")
    k = float(k_px_mm)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"k_px_mm must be finite and > 0, got k_px_mm={k_px_mm!r}")
    out = []
    for i, w in enumerate(windows):
        z = Z[i]
        beyond = np.isfinite(z) & (z > R0)
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = np.abs(blur_radius(np.where(z > 0, z, np.nan), R0, k))
        sigma_rule = np.where(beyond, sigma, 0.0)
        rule = evaluation_range(z, sigma_rule, t, Lc=Lc, Lr=Lr, method=method, method_params=method_params)
        r = analyze_series(t, z, Zd[i], Zdd[i], R0, series[i], method=method, method_params=method_params,
                           eval_range_mm=rule["eval_range_mm"])
        why = rule["why"] + "; frames with Z <= R0 (cue undefined) excluded"
        if not beyond.any():
            why = f"Z <= R0 = {R0:g} mm at every frame (Z in [{np.nanmin(z):g}, {np.nanmax(z):g}] mm): the cues are " \
                  f"undefined (Eqs. 1-2 need Z > R0); " + why
        elif r["metrics"]["n_frames"] == 0 and rule["eval_range_mm"] is not None:
            why += ": no frame with a finite measured and theoretical VTC in the range"
        out.append({"name": w.name, "box_px": tuple(w.box_px), "centre_px": w.centre_px, "Z_mm": z, "Z_dot_mm_s": Zd[i],
                    "Z_ddot_mm_s2": Zdd[i], "blur_radius_px": sigma, "iqm": series[i],
                    "vtc_theory": r["vtc_theory"], "tvtc_theory": r["tvtc_theory"],
                    "vtc_measured": r["vtc_measured"], "tvtc_measured": r["tvtc_measured"],
                    "eval_range_rule": rule, "metrics": r["metrics"],
                    "evaluated": r["metrics"]["n_frames"] > 0, "why": why})
    return out


def windows_table_rows(results) -> list:
    """One row (dict) per window of :func:`analyze_windows` for a report table.

    Keys: ``window``; ``centre_col_px``, ``centre_row_px``; ``Z_min_mm``, ``Z_max_mm`` (over the
    series, finite values); ``vtc_ratio_median`` (measured / theory, median over the evaluation
    range); ``vtc_ratio_median_abs_err`` (median ``|ratio - 1|``); ``tvtc_sign_agreement``
    (fraction of evaluated frames where the signs agree); ``n_frames`` (frames evaluated); ``why``
    (empty when evaluated, else the reason). ``None`` where a metric has no frame.
    """
    rows = []
    for r in results:
        z = np.asarray(r["Z_mm"], float)
        z = z[np.isfinite(z)]
        m = r["metrics"]
        rows.append({"window": r["name"], "centre_col_px": float(r["centre_px"][0]),
                     "centre_row_px": float(r["centre_px"][1]),
                     "Z_min_mm": float(z.min()) if z.size else None, "Z_max_mm": float(z.max()) if z.size else None,
                     "vtc_ratio_median": m["vtc_ratio_median"], "vtc_ratio_median_abs_err": m["vtc_ratio_median_abs_err"],
                     "tvtc_sign_agreement": m["tvtc_sign_agreement"], "n_frames": m["n_frames"],
                     "why": "" if r["evaluated"] else r["why"]})
    return rows
