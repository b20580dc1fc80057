"""Time-to-collision analysis of a sequence dataset: every method against the ground truth.

Methods (names used in ``metrics.json``):

- ``affine_kalman``: affine flow per frame pair (coarse to fine), Kalman-filtered coefficients,
  closed-form recovery (V = 0), Eq. 6 (Meyer's method);
- ``affine_raw``: the same without the filter (``u0'`` by finite differences of the raw ``a1``);
- ``two_over_div``: ``2 / (u_x + v_y)`` from the raw affine coefficients;
- ``direct_horn``: Horn, Fang and Masaki's direct method (fronto-parallel, axial approach).

Each estimate refers to the mid-time of its frame pair; the truth there is ``-Z0/W`` with ``Z0``
interpolated between the two frames and ``W`` the relative velocity over that interval.

Settling. ``settled_after_frames`` is the first pair index from which the method's relative error
stays within ``settle_tol`` (spec, default 10 %) to the end of the sequence (``null`` if it never
does); ``median_rel_err`` is taken from there on (or over all pairs, flagged ``settled: false``);
``median_rel_err_all`` over every pair.
Frames where the true TTC is not finite or exceeds ``ttc_cap_s`` (the van's infinite TTC) are left
out of the error statistics and shown in the figures instead.
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.datasets import open_sequence, read_exr, require_verified

from .ttc import (
    affine_from_coefficients,
    coefficients_from_affine,
    estimate_affine,
    first_order_coefficients,
    kalman_cv,
    recover_v0,
    ttc_direct_horn,
    ttc_from_structure,
    ttc_two_over_div,
)

__all__ = ["METHODS", "analyze_sequence", "settle_metrics"]

METHODS = ("affine_kalman", "affine_raw", "two_over_div", "direct_horn")


#: Pairs whose true TTC exceeds this (s) are left out of the metrics (the van's TTC passes through infinity).
TTC_CAP_S = 60.0


def settle_metrics(est, truth, *, tol=0.1, cap_s=TTC_CAP_S):
    est, truth = np.asarray(est, float), np.asarray(truth, float)
    ok = np.isfinite(truth) & (np.abs(truth) <= cap_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(est / truth - 1)
    rel = np.where(ok, rel, np.nan)
    bad = ok & ~(rel <= tol)
    settled = None
    if ok.any():
        last_bad = np.nonzero(bad)[0]
        k = 0 if last_bad.size == 0 else int(last_bad[-1]) + 1
        if k < len(rel) and ok[k:].any():
            settled = k
    sel = ok.copy()
    if settled is not None:
        sel[:settled] = False
    vals = rel[sel]
    vals = vals[np.isfinite(vals)] if vals.size else vals
    every = rel[ok & np.isfinite(rel)]
    return {"median_rel_err": float(np.median(vals)) if vals.size else None,
            "median_rel_err_all": float(np.median(every)) if every.size else None,
            "settled_after_frames": settled, "settled": settled is not None, "n_pairs": int(ok.sum())}


def analyze_sequence(root, *, levels=None, point_mm=(40.0, -30.0), trust_damaged=False):
    """Analyse a sequence dataset; returns a dict of per-pair series and metrics per method.

    A dataset that does not verify is refused (``DatasetError``) unless ``trust_damaged``.
    """
    verified = require_verified(root, trust_damaged=trust_damaged, command="ttc")
    spec, frames, manifest = open_sequence(root)
    an = spec.analysis
    K = spec.intrinsics
    L = an.levels if levels is None else int(levels)
    dt = float(spec.motion.dt_s)
    imgs, attrs = [], []
    for p, a in frames:
        imgs.append(read_exr(p)[0].astype(np.float64))
        attrs.append(a)
    n = len(imgs)
    a_raw = np.array([estimate_affine(imgs[k], imgs[k + 1], K, levels=L, iterations=an.iterations,
                                      roi_fraction=an.roi_fraction) / dt for k in range(n - 1)])
    t_mid = np.array([attrs[k]["time_s"] + 0.5 * dt for k in range(n - 1)])
    # Kalman per coefficient; measurement variance scaled per coefficient (a1, a4 in px/s).
    scale = np.array([K.fx, 1.0, K.fx / K.fy, K.fy, K.fy / K.fx, 1.0])
    filt = np.zeros_like(a_raw)
    rate = np.zeros_like(a_raw)
    for i in range(6):
        filt[:, i], rate[:, i] = kalman_cv(t_mid, a_raw[:, i], q=an.kalman_q * scale[i] ** 2,
                                           r=an.kalman_r * scale[i] ** 2)
    out = {"t_mid_s": t_mid, "a_raw": a_raw, "a_kalman": filt, "a_kalman_rate": rate}
    # ground truth at mid-times
    Z0 = np.array([0.5 * (attrs[k]["Z0_mm"] + attrs[k + 1]["Z0_mm"]) for k in range(n - 1)])
    Wv = np.array([attrs[k]["W_mm_s"] for k in range(n - 1)])
    with np.errstate(divide="ignore"):
        truth_centre = np.where(Wv != 0, -Z0 / Wv, np.inf)
    out["ttc_true_centre_s"] = truth_centre
    # smoothed truth: the velocity averaged over one period of the step pattern (NASA-like saw-tooth)
    pattern = spec.motion.step_pattern
    W_avg = Wv / np.array([pattern[k % len(pattern)] for k in range(n - 1)]) * float(np.mean(pattern))
    with np.errstate(divide="ignore"):
        truth_smooth = np.where(W_avg != 0, -Z0 / W_avg, np.inf)
    out["ttc_true_centre_smoothed_s"] = truth_smooth
    # true affine coefficient a1 (first order, at the principal point): f_x (U/Z0 + B)
    true_a = np.array([affine_from_coefficients(first_order_coefficients(
        attrs[k]["U_mm_s"], attrs[k]["V_mm_s"], attrs[k]["W_mm_s"], attrs[k]["A_rad_s"], attrs[k]["B_rad_s"],
        attrs[k]["C_rad_s"], Z0[k], 0.5 * (attrs[k]["Z_X"] + attrs[k + 1]["Z_X"]),
        0.5 * (attrs[k]["Z_Y"] + attrs[k + 1]["Z_Y"])), K) for k in range(n - 1)])
    out["a_true"] = true_a

    def recover(a, a_rate):
        u0, v0, u_x, u_y, v_x, v_y = coefficients_from_affine(a, K)
        rec = recover_v0(u0, v0, u_x, u_y, v_x, v_y, a_rate[:, 0] / K.fx)
        return rec, (u_x, v_y)

    rec_k, _ = recover(filt, rate)
    raw_rate = np.gradient(a_raw, t_mid, axis=0) if n > 2 else np.zeros_like(a_raw)
    rec_r, (ux_r, vy_r) = recover(a_raw, raw_rate)
    est = {
        "affine_kalman": ttc_from_structure(rec_k["W_over_Z0"], rec_k["Z_X"], rec_k["Z_Y"]),
        "affine_raw": ttc_from_structure(rec_r["W_over_Z0"], rec_r["Z_X"], rec_r["Z_Y"]),
        "two_over_div": ttc_two_over_div(ux_r, vy_r),
        "direct_horn": np.array([ttc_direct_horn(imgs[k], imgs[k + 1], dt, K) for k in range(n - 1)]),
    }
    out["ttc_centre_s"] = est
    out["structure_kalman"] = rec_k
    # a fixed point of the plane, projected into each frame
    pts, truth_pt, est_pt = [], [], []
    for k in range(n - 1):
        O = np.array([float(v) for v in attrs[k]["plane_origin_mm"].split(",")])
        M = np.array([float(v) for v in attrs[k]["plane_axes"].split(",")]).reshape(3, 3)
        P = O + M[:, 0] * point_mm[0] + M[:, 1] * point_mm[1]
        xt, yt = P[0] / P[2], P[1] / P[2]
        pts.append((K.fx * xt + K.xc, K.fy * yt + K.yc))
        truth_pt.append(-P[2] / Wv[k] if Wv[k] != 0 else math.inf)
        est_pt.append(float(ttc_from_structure(rec_k["W_over_Z0"][k], rec_k["Z_X"][k], rec_k["Z_Y"][k], xt, yt)))
    out["point_px"] = np.array(pts)
    out["ttc_true_point_s"] = np.array(truth_pt)
    out["ttc_point_affine_kalman_s"] = np.array(est_pt)
    tol = an.settle_tol
    out["metrics"] = {}
    for m in METHODS:
        out["metrics"][m] = settle_metrics(est[m], truth_centre, tol=tol)
        sm = settle_metrics(est[m], truth_smooth, tol=tol)
        out["metrics"][m]["median_rel_err_vs_smoothed"] = sm["median_rel_err"]
        out["metrics"][m]["settled_after_frames_vs_smoothed"] = sm["settled_after_frames"]
    out["metrics_point"] = {"affine_kalman": settle_metrics(np.array(est_pt), np.array(truth_pt), tol=tol)}
    out["spec"] = spec
    out["dataset_content_digest"], out["dataset_verified"] = manifest.get("content_digest"), verified.clean
    return out
