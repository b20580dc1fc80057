"""``vtcsuite analyze``: IQM series, measured and theoretical cues, and their comparison.

For each texture of a dataset (see :mod:`vtcsuite.datasets`):

1. the IQM of every frame (Eq. 3, the spec's ``[iqm]`` offsets and window). For Mitsuba frames
   rendered as two half-budget images A and B, the *debiased* IQM
   ``2 IQM((A+B)/2) - (IQM(A) + IQM(B)) / 2`` cancels the 1/spp term of the Monte Carlo bias;
   ``iqm_source`` chooses which series the cues use (``"debiased"`` when available, else ``"raw"``);
2. smoothed values and derivatives from the paper's causal 6th-order fit (``causal_poly``) and from
   the alternative estimator (``local_poly`` by default: a centred local polynomial in the actual
   times, so any trajectory, accelerating ones included, analyses), in the frames' time base;
3. the measured VTC ``IQM'/IQM`` and TVTC ``IQM''/IQM - (IQM'/IQM)^2``, and the theoretical
   VTC and TVTC (Eqs. 1, 2) from the ground truth stored in the frame headers;
4. metrics (:func:`cue_metrics`) over the evaluation range;
5. the validity precondition per frame (:func:`link_expected`): ``blur_to_offset``
   ``b = sigma / max(Lc, Lr)`` and ``link_expected`` (``b >= BLUR_MARGIN``), and the metric
   ``link_expected_fraction`` (the fraction of the path's frames where the link is expected).

``analysis.json`` schema (``format = "vtcsuite-analysis/1"``)::

    {"format", "dataset", "spec_digest", "config": {...how it was made...},
     "textures": {NAME: {
         "beta": float | null,                       # measured spectral slope of the texture
         "range_mm", "time_s", "range_rate_mm_s", "range_accel_mm_s2", "blur_radius_px": [..],
         "blur_to_offset": [..],                     # blur radius / max(Lc, Lr)
         "link_expected": [bool, ..],                # blur_to_offset >= config.blur_margin
         "iqm": [..],                                # the series the cues use
         "iqm_raw": [..], "iqm_debiased": [..] | null,
         "vtc_theory": [..], "tvtc_theory": [..],
         "vtc_measured": [..], "tvtc_measured": [..],   # the paper's method (config.method)
         "estimators": {METHOD: {"vtc_measured": [..], "tvtc_measured": [..], "metrics": {...}}},
         "hypothesis_ratio": [..],                   # (2 - beta) + (beta - 1) (Rdot/R) / VTC
         "n_unconverged": int,                       # render.spp = "auto" frames flagged not converged
         "metrics": {...}                            # of the paper's method, + link_expected_fraction
     }}}

NaN is written as ``null``. One CSV per texture holds the same arrays column-wise.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import jsonschema
import numpy as np

from vtcsuite.datasets import (
    analysis_output,
    manifest_content_digest,
    open_dataset,
    require_verified,
    schema_error_message,
    stamp_manifest,
)
from vtcsuite.errors import DatasetError
from vtcsuite.fileio import to_jsonable, write_json_atomic, write_text_atomic
from vtcsuite.imaging import BLUR_MARGIN, blur_to_offset
from vtcsuite.scenes.textures import texture_key

from .cues import tvtc, vtc
from .derivatives import DERIVATIVE_METHODS, estimate_derivatives
from .iqm import iqm
from .measures import frame_series, measure_params, median_of, power_law_exponent, rank_measures, resolve_measures

__all__ = ["ANALYSIS_FORMAT", "ANALYSIS_SCHEMA", "BLUR_MARGIN", "analyze_dataset", "check_document_digest", "evaluation_range", "analyze_series", "cue_metrics",
           "debiased_iqm", "hypothesis_ratio", "link_expected", "measure_cues", "measure_ranking", "series_cues", "validity_range",
           "load_analysis"]

ANALYSIS_FORMAT = "vtcsuite-analysis/1"
#: The evaluation range is derived from the spec (:func:`evaluation_range`): the frames where the
#: blur radius is at least ``BLUR_MARGIN`` times the largest IQM offset, max(Lc, Lr) (below that the
#: IQM sees its offsets, not the blur: the IQM-VTC link is not expected; this also keeps the range
#: short of R0, where the blur vanishes), and where the paper's causal estimator has started.
#: ``BLUR_MARGIN`` is defined, with the measurement that sets it, in :mod:`vtcsuite.imaging`
#: (layer 0), so that the render job warns with the same number (``benchmarks/validity_margin.py``).
VALID_TOL = 0.2  # the validity range: |ratio - 1| <= 20 %


def hypothesis_ratio(beta, R, R_dot, R0):
    """Ratio measured/theory predicted by the spectral-slope hypothesis of the physics notes.

    ``(dIQM/dt)/IQM ~= (2 - beta) VTC + (beta - 1) Rdot / R``, so the ratio to the VTC is
    ``(2 - beta) + (beta - 1) (Rdot / R) / VTC = (2 - beta) - (beta - 1) (R - R0) / R0``.
    """
    R, R_dot = np.asarray(R, float), np.asarray(R_dot, float)
    v = vtc(R, R_dot, R0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (2 - beta) + (beta - 1) * (R_dot / R) / v


def validity_range(R, ratio, tol=VALID_TOL):
    """Longest run of consecutive frames with ``|ratio - 1| <= tol``, as ``[R_lo, R_hi]`` (mm).

    Consecutive in frame order (a NaN breaks a run); ties go to the run nearer R0. ``None`` when
    no frame qualifies.
    """
    ok = np.isfinite(ratio) & (np.abs(np.asarray(ratio) - 1) <= tol)
    best, start = None, None
    for i in range(len(ok) + 1):
        if i < len(ok) and ok[i]:
            start = i if start is None else start
        elif start is not None:
            run = (start, i - 1)
            if best is None or (run[1] - run[0]) >= (best[1] - best[0]):
                best = run
            start = None
    if best is None:
        return None
    r = [float(R[best[0]]), float(R[best[1]])]
    return [min(r), max(r)]


def cue_metrics(R, vtc_m, vtc_t, tvtc_m, tvtc_t, *, eval_range_mm):
    """Comparison metrics of measured against theoretical cues (see the module notes)."""
    R = np.asarray(R, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = vtc_m / vtc_t
        t_rel = np.abs(tvtc_m / tvtc_t - 1)
    if eval_range_mm is None:  # no frame qualifies (see evaluation_range)
        sel = np.zeros(R.shape, bool)
    else:
        sel = (R >= eval_range_mm[0]) & (R <= eval_range_mm[1]) & np.isfinite(ratio)
    tsel = sel & np.isfinite(tvtc_m) & np.isfinite(tvtc_t)
    err = np.abs(ratio[sel] - 1)
    corr = float(np.corrcoef(vtc_m[sel], vtc_t[sel])[0, 1]) if sel.sum() >= 3 and np.std(vtc_m[sel]) > 0 else None
    return {
        "eval_range_mm": None if eval_range_mm is None else list(eval_range_mm),
        "n_frames": int(sel.sum()),
        "vtc_ratio_median": float(np.median(ratio[sel])) if sel.any() else None,
        "vtc_ratio_median_abs_err": float(np.median(err)) if sel.any() else None,
        "vtc_ratio_p90_abs_err": float(np.percentile(err, 90)) if sel.any() else None,
        "vtc_valid_range_mm": validity_range(R, np.where(np.isfinite(ratio), ratio, np.nan)),
        "vtc_correlation": corr,
        "tvtc_sign_agreement": float(np.mean(np.sign(tvtc_m[tsel]) == np.sign(tvtc_t[tsel]))) if tsel.any() else None,
        "tvtc_median_rel_err": float(np.median(t_rel[tsel])) if tsel.any() else None,
    }


def link_expected(blur_radius_px, *, Lc, Lr, blur_margin=BLUR_MARGIN):
    """Per frame: ``(flags, b)`` with ``b = |sigma| / max(Lc, Lr)`` and ``flags = b >= blur_margin``.

    The validity precondition of the IQM-VTC link (the blur must dominate the IQM offsets; see
    :data:`BLUR_MARGIN`). ``blur_radius_px`` in px, ``Lc``, ``Lr`` the IQM offsets in px. The
    comparison allows 1e-9 px of rounding on the blur radius (a frame exactly at the margin counts).
    """
    b = blur_to_offset(blur_radius_px, Lc, Lr)
    return b * max(Lc, Lr) >= blur_margin * max(Lc, Lr) - 1e-9, b


def evaluation_range(R_mm, blur_radius_px, t_s, *, Lc, Lr, method="causal_poly", method_params=None,
                     blur_margin=BLUR_MARGIN) -> dict:
    """The distances over which the metrics are taken, derived from a dataset's own frames.

    A frame is evaluated when (1) its blur radius is at least ``blur_margin * max(Lc, Lr)`` px (the
    IQM compares pixels up to ``Lc``, ``Lr`` apart: with a smaller blur it measures the texture at
    the offsets' scale, not the defocus; and the blur vanishes towards R0), and (2) the estimator
    ``method`` has started (the causal fit needs ``order + 1`` past samples: its first estimates are
    NaN; found by running it on the frames' own time base). Returns ``{"eval_range_mm": [lo, hi] or
    None, "blur_threshold_px", "startup_frames", "n_frames", "why"}``; ``None`` (with the reason)
    when no frame qualifies.
    """
    R = np.asarray(R_mm, float)
    sigma = np.abs(np.asarray(blur_radius_px, float))
    t = np.asarray(t_s, float)
    thr = float(blur_margin * max(Lc, Lr))
    probe = estimate_derivatives(t, np.exp(-np.linspace(0.0, 1.0, t.size)), method=method, **(method_params or {}))
    started = np.isfinite(probe.dy)
    startup = int(np.argmax(started)) if started.any() else int(t.size)
    ok = started & link_expected(sigma, Lc=Lc, Lr=Lr, blur_margin=blur_margin)[0]
    why = (f"frames where the blur radius is at least {blur_margin:g} x max(Lc, Lr) = {thr:g} px and the {method} "
           f"estimator has started (after its first {startup} frames)")
    if not ok.any():
        return {"eval_range_mm": None, "blur_threshold_px": thr, "startup_frames": startup, "n_frames": 0,
                "why": why + ": no frame qualifies",
                "na_reason": _no_frame_reason(R, sigma, started, thr, startup, method, blur_margin)}
    return {"eval_range_mm": [float(R[ok].min()), float(R[ok].max())], "blur_threshold_px": thr,
            "startup_frames": startup, "n_frames": int(ok.sum()), "why": why}


def _no_frame_reason(R, sigma, started, thr, startup, method, blur_margin) -> str:
    """One line: why no frame of a path can be evaluated (see :func:`evaluation_range`)."""
    if R.size == 0:
        return "the dataset has no frame"
    big = sigma >= thr - 1e-9
    if not big.any():
        k = int(np.argmax(sigma))
        return (f"the blur radius stays below the IQM margin {blur_margin:g} x max(Lc, Lr) = {thr:g} px on every frame "
                f"(at most {sigma[k]:.2f} px, at R = {R[k]:g} mm): the IQM measures its offsets, not the defocus")
    if not started.any():
        return f"the {method} estimator gives no estimate on these {R.size} frames (it needs more of them)"
    lo, hi = float(R[big].min()), float(R[big].max())
    return (f"the blur reaches {thr:g} px only on frames {lo:g}-{hi:g} mm, all within the {method} estimator's first "
            f"{startup} frames (its start-up)")


def series_cues(entry: dict, config: dict, values, *, gain_exponent: float = 1) -> dict:
    """The cue metrics of one measure's series on one texture of an analysis (``entry``: the analysis'
    texture entry with its kinematics; ``config``: the analysis config): exponent, and per estimator
    (``config.method``, ``config.alt_method``) the measured VTC and :func:`cue_metrics`.

    ``metrics_per_gain``: the metrics of the paper's estimator for ``M^(1/n)``, ``n`` = ``gain_exponent``
    (a measure in intensity^n brought back to intensity units, as the IQM): its relative rate is
    exactly ``(M'/M) / n`` and its TVTC ``TVTC_M / n``, so the measured cues are divided by ``n``.
    """
    ev = config["eval_range_mm"]
    R = np.asarray(entry["range_mm"], float)
    sel = np.zeros(R.shape, bool) if ev is None else (R >= ev[0]) & (R <= ev[1])
    out = {"exponent": power_law_exponent(entry["blur_radius_px"], values, sel), "estimators": {}}
    methods = [config["method"]] + ([config["alt_method"]] if config.get("alt_method") else [])
    for i, method in enumerate(methods):
        r = analyze_series(entry["time_s"], entry["range_mm"], entry["range_rate_mm_s"], entry["range_accel_mm_s2"],
                           config["focus_distance_mm"], np.asarray(values, float), method=method, eval_range_mm=ev)
        out["estimators"][method] = {"vtc_measured": r["vtc_measured"], "metrics": r["metrics"]}
        if i == 0:
            out["metrics"] = r["metrics"]
            out["vtc_measured"] = r["vtc_measured"]
            n = float(gain_exponent)
            out["metrics_per_gain"] = cue_metrics(entry["range_mm"], r["vtc_measured"] / n, r["vtc_theory"],
                                                  r["tvtc_measured"] / n, r["tvtc_theory"], eval_range_mm=ev)
    return out


def measure_ranking(per: dict, *, track_max_err: float = VALID_TOL) -> dict:
    """The ranking of measures over one analysis: ``per[measure][texture]`` holds ``ratio_median_abs_err``
    and ``ratio_median_abs_err_per_gain`` (from :func:`series_cues`). Returns ``{"summary": {measure:
    medians over textures}, "as_defined": ranking of M'/M, "per_gain": ranking of M'/(n M),
    "track_max_err"}`` (:func:`~vtcsuite.analysis.measures.rank_measures`)."""
    summary = {m: {"abs_err_median": median_of(r["ratio_median_abs_err"] for r in t.values()),
                   "abs_err_median_per_gain": median_of(r["ratio_median_abs_err_per_gain"] for r in t.values()),
                   "exponent_median": median_of(r["exponent"] for r in t.values()),
                   "ratio_median": median_of(r["ratio_median"] for r in t.values())}
               for m, t in per.items()}
    return {"summary": summary,
            "as_defined": rank_measures(per, summary, "ratio_median_abs_err", "abs_err_median", track_max_err),
            "per_gain": rank_measures(per, summary, "ratio_median_abs_err_per_gain", "abs_err_median_per_gain",
                                      track_max_err),
            "track_max_err": track_max_err}


def analyze_series(t_s, R, R_dot, R_ddot, R0, iqm_values, *, method="causal_poly", method_params=None,
                   eval_range_mm):
    """Measured cues from one IQM series with one estimator, and their metrics."""
    est = estimate_derivatives(t_s, iqm_values, method=method, **(method_params or {}))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = est.dy / est.y
        tv = est.d2y / est.y - v**2
    vt, tt = vtc(R, R_dot, R0), tvtc(R, R_dot, R_ddot, R0)
    return {"vtc_measured": v, "tvtc_measured": tv, "vtc_theory": vt, "tvtc_theory": tt,
            "metrics": cue_metrics(R, v, vt, tv, tt, eval_range_mm=eval_range_mm)}


def debiased_iqm(iqm_mean, iqm_a, iqm_b):
    r"""The two-half debiased IQM: ``2 IQM((A+B)/2) - (IQM(A) + IQM(B)) / 2``.

    .. math:: \mathrm{IQM}_d = 2\,\mathrm{IQM}(\bar I) - \tfrac12\left(\mathrm{IQM}(I_a) + \mathrm{IQM}(I_b)\right)

    ``iqm_mean`` is the IQM of the full-budget image (the mean of the two half-budget renders A and
    B), ``iqm_a`` and ``iqm_b`` those of the halves (same window and offsets; scalars or arrays,
    broadcast). Monte Carlo noise inflates the IQM by a term proportional to 1/spp; the halves have
    twice that term, so the combination cancels it (see ``shared/notes/physics.md``).
    """
    return 2 * np.asarray(iqm_mean, float) - 0.5 * (np.asarray(iqm_a, float) + np.asarray(iqm_b, float))


def _frame_iqms(frames, Lc, Lr, window):
    raw, deb = [], []
    for f in frames:
        if f.has_halves:
            ch = f.load(("Y", "Y_a", "Y_b"))
            m = iqm(ch["Y"], Lc=Lc, Lr=Lr, window=window)
            a = iqm(ch["Y_a"], Lc=Lc, Lr=Lr, window=window)
            b = iqm(ch["Y_b"], Lc=Lc, Lr=Lr, window=window)
            raw.append(m)
            deb.append(float(debiased_iqm(m, a, b)))
        else:
            raw.append(iqm(f.load(), Lc=Lc, Lr=Lr, window=window))
            deb.append(np.nan)
    deb = np.array(deb)
    return np.array(raw), (deb if np.all(np.isfinite(deb)) else None)


def _na_reason(metrics: dict, rule: dict) -> str | None:
    """Why the cue metrics are n/a (one line), or None when they are not."""
    if metrics.get("vtc_ratio_median") is not None:
        return None
    if rule.get("eval_range_mm") is None:
        return rule.get("na_reason") or rule.get("why")
    return (f"the measured VTC is not finite on any frame of the evaluation range {rule['eval_range_mm'][0]:g}-"
            f"{rule['eval_range_mm'][1]:g} mm")


def analyze_dataset(root, *, method="causal_poly", alt_method="local_poly", iqm_source="auto",
                    eval_range_mm=None, extra_methods=(), measures=None, write=True, progress=None,
                    trust_damaged=False) -> dict:
    """Analyse every texture of the dataset at ``root``; writes ``analysis.json`` and CSVs there.

    ``extra_methods`` is a sequence of ``(label, method, params)`` also evaluated (for example the
    polynomial-order study). ``method``, ``alt_method`` and the methods of ``extra_methods`` are names of
    :data:`~vtcsuite.analysis.derivatives.DERIVATIVE_METHODS` or ``MODULE:FUNCTION`` references.
    ``measures``: focus measures (names of :data:`~vtcsuite.analysis.focus.FOCUS_MEASURES` or references)
    analysed beside the IQM through the same path (the debiased series where the IQM uses it, the
    exponent, the cue metrics of every estimator) and ranked (``analysis["measures"]``; per texture
    ``entry["measures"][name]``); a plug-in is checked before any frame is read, and its failure
    stops the analysis before anything is written. ``eval_range_mm`` (``[lo, hi]``) replaces the range derived from the
    dataset by :func:`evaluation_range`. Returns the analysis dict (NaN kept as float NaN in arrays).

    A dataset that does not verify (:func:`~vtcsuite.datasets.verify_dataset`) is refused with a
    ``DatasetError`` unless ``trust_damaged`` (forensic use); the analysis records the manifest's
    ``content_digest`` (``dataset_content_digest``) and whether the dataset verified.
    """
    plugins = resolve_measures(measures) if measures else None
    for m in [method, alt_method, *(e[1] for e in extra_methods)]:
        if m:
            DERIVATIVE_METHODS.resolve(m)  # a bad estimator plug-in is refused before any frame is read
    verified = require_verified(root, trust_damaged=trust_damaged, command="analyze")
    ds = open_dataset(root)
    spec = ds.spec
    q = spec.iqm
    R0 = spec.focus_distance_mm
    methods = [(method, method, {})]
    if alt_method:
        methods.append((alt_method, alt_method, {}))
    methods += list(extra_methods)
    kin = spec.kinematics()
    rule = evaluation_range([k[1] for k in kin], [spec.blur_radius_px(k[1]) for k in kin], [k[0] for k in kin],
                            Lc=q.Lc, Lr=q.Lr, method=method)
    if eval_range_mm is not None:
        rule = {**rule, "eval_range_mm": [float(eval_range_mm[0]), float(eval_range_mm[1])],
                "why": "given explicitly (eval_range_mm), not derived"}
    eval_range_mm = rule["eval_range_mm"]
    out = {"format": ANALYSIS_FORMAT, "dataset": str(root), "spec_digest": spec.digest,
           "dataset_content_digest": ds.manifest.get("content_digest"), "dataset_verified": verified.clean,
           "config": {"method": method, "alt_method": alt_method, "iqm_source": iqm_source,
                      "eval_range_mm": eval_range_mm, "eval_range_rule": rule, "Lc": q.Lc, "Lr": q.Lr,
                      "window_fraction": q.window_fraction, "focus_distance_mm": R0,
                      "aperture_radius_mm": spec.aperture_radius_mm, "resolution_px": [spec.width_px, spec.height_px],
                      "renderer": spec.render.renderer, "spp": spec.render.spp,
                      "sampler": spec.render.sampler, "valid_tol": VALID_TOL, "blur_margin": BLUR_MARGIN,
                      "extra_methods": [[lab, m, p] for lab, m, p in extra_methods],
                      "estimators": {m: DERIVATIVE_METHODS.resolve(m).record()
                                     for m in dict.fromkeys(x for x in [method, alt_method] if x)}},
           "textures": {}}
    if eval_range_mm is None:
        out["config"]["na_reason"] = rule.get("na_reason")
    per_measure = {p.name: {} for p in plugins} if plugins else None
    for tex in spec.textures:
        if progress:
            progress(tex)
        frames = ds.frames(tex)
        attrs = [f.attributes for f in frames]
        t = np.array([a["time_s"] for a in attrs])
        R = np.array([a["range_mm"] for a in attrs])
        Rd = np.array([a["range_rate_mm_s"] for a in attrs])
        Rdd = np.array([a["range_accel_mm_s2"] for a in attrs])
        raw, deb = _frame_iqms(frames, q.Lc, q.Lr, q.window_fraction)
        source = ("debiased" if deb is not None else "raw") if iqm_source == "auto" else iqm_source
        if source == "debiased" and deb is None:
            raise ValueError(f"iqm_source = 'debiased' needs frames with split halves; {tex} has none")
        series = deb if source == "debiased" else raw
        info = ds.manifest.get("textures", {}).get(tex, {})
        beta = info.get("beta")
        sigma = np.array([a["blur_radius_px"] for a in attrs])
        link, b = link_expected(sigma, Lc=q.Lc, Lr=q.Lr)
        entry = {"beta": beta, "iqm_source": source, "range_mm": R, "time_s": t, "range_rate_mm_s": Rd,
                 "range_accel_mm_s2": Rdd, "blur_radius_px": sigma, "blur_to_offset": b, "link_expected": link,
                 "iqm": series, "iqm_raw": raw, "iqm_debiased": deb, "estimators": {},
                 # render.spp = "auto": frames that reached render.spp_max before their bias target
                 "n_unconverged": sum(1 for a in attrs if a.get("converged") == 0)}
        if any("iqm_bias_estimate" in a for a in attrs):
            # convergence-controlled frames: each frame's estimated remaining bias of its debiased IQM, whether
            # it reached the target, and the samples it took (the report's bias bound per distance band)
            # (a manifest's null is a non-finite estimate, strict JSON: the noise hides the signal, no finite bound)
            entry["iqm_bias_estimate"] = np.array([np.inf if "iqm_bias_estimate" in a and a["iqm_bias_estimate"] is None
                                                   else a.get("iqm_bias_estimate", np.nan) for a in attrs], float)
            entry["converged"] = np.array([a.get("converged", -1) for a in attrs], int)
            entry["spp_used"] = np.array([a.get("spp", 0) for a in attrs], int)
        for label, m, params in methods:
            r = analyze_series(t, R, Rd, Rdd, R0, series, method=m, method_params=params, eval_range_mm=eval_range_mm)
            entry["estimators"][label] = {"method": m, "params": params, "vtc_measured": r["vtc_measured"],
                                          "tvtc_measured": r["tvtc_measured"], "metrics": r["metrics"]}
            if label == methods[0][0]:
                entry.update(vtc_theory=r["vtc_theory"], tvtc_theory=r["tvtc_theory"],
                             vtc_measured=r["vtc_measured"], tvtc_measured=r["tvtc_measured"], metrics=dict(r["metrics"]))
        if beta is not None:
            hr = hypothesis_ratio(beta, R, Rd, R0)
            sel = ((R >= eval_range_mm[0]) & (R <= eval_range_mm[1]) & np.isfinite(hr)) if eval_range_mm else np.zeros(R.shape, bool)
            entry["hypothesis_ratio"] = hr
            entry["metrics"]["hypothesis_ratio_median"] = float(np.median(hr[sel])) if sel.any() else None
        else:
            entry["hypothesis_ratio"] = np.full(R.shape, np.nan)
            entry["metrics"]["hypothesis_ratio_median"] = None
        entry["metrics"]["beta"] = beta
        entry["metrics"]["link_expected_fraction"] = float(np.mean(link)) if link.size else None
        why = _na_reason(entry["metrics"], rule)
        if why:
            entry["metrics"]["na_reason"] = why
        if plugins:
            entry["measures"] = _measure_entries(frames, plugins, entry, out["config"], raw, deb, source,
                                                 label=f"{tex} frame")
            for name, me in entry["measures"].items():
                per_measure[name][tex] = me["summary"]
        out["textures"][tex] = entry
    if plugins:
        out["measures"] = {"measures": {p.name: p.record() for p in plugins}, **measure_ranking(per_measure)}
    if write:
        with analysis_output(root) as folder:
            _write_analysis(folder.root, out, methods)
    return out


def _measure_entries(frames, plugins, entry, config, iqm_raw, iqm_deb, source, *, label) -> dict:
    """Per measure: its series (debiased where the IQM's is), exponent, cue metrics per estimator and the
    per-texture numbers the ranking uses (``summary``). The IQM reuses the main series; ``config`` (the
    analysis' own) gives the window (``Lc``, ``Lr``, ``window_fraction``)."""
    others = [p for p in plugins if p.name != "iqm"]
    params = measure_params([p.name for p in others], Lc=config["Lc"], Lr=config["Lr"])
    raw, deb = ({}, {}) if not others else frame_series(frames, measures=others, params=params,
                                                        window=config["window_fraction"], label=label)
    raw = {"iqm": iqm_raw, **raw}
    deb = {"iqm": iqm_deb, **(deb or {})} if iqm_deb is not None else None
    out = {}
    for p in plugins:
        n = p.meta["gain_exponent"]
        series = deb[p.name] if (source == "debiased" and deb is not None) else raw[p.name]
        c = series_cues(entry, config, series, gain_exponent=n)
        rule = {"eval_range_mm": config["eval_range_mm"], "na_reason": config.get("na_reason"),
                "why": (config.get("eval_range_rule") or {}).get("why")}
        for metrics in [c["metrics"], c["metrics_per_gain"], *(v["metrics"] for v in c["estimators"].values())]:
            why = _na_reason(metrics, rule)
            if why:
                metrics["na_reason"] = why
        m, mg = c["metrics"], c["metrics_per_gain"]
        out[p.name] = {"gain_exponent": n, "series": series, "series_raw": raw[p.name], "exponent": c["exponent"],
                       "vtc_measured": c["vtc_measured"], "metrics": m, "metrics_per_gain": mg,
                       "estimators": {k: {"metrics": v["metrics"]} for k, v in c["estimators"].items()},
                       "summary": {"ratio_median": m["vtc_ratio_median"],
                                   "ratio_median_abs_err": m["vtc_ratio_median_abs_err"],
                                   "ratio_median_abs_err_per_gain": mg["vtc_ratio_median_abs_err"],
                                   "exponent": c["exponent"]}}
    return out


def measure_cues(root, analysis: dict, measures, *, method: str | None = None) -> dict:
    """The focus-measure part of an analysis (``analysis["measures"]`` and, per texture,
    ``entry["measures"]``) computed for ``measures`` on the dataset at ``root`` without writing: the path
    :func:`analyze_dataset` takes with ``measures=``, for a report that ranks measures the analysis did not
    (``method``: the estimator, default the analysis' own). Returns ``{"measures": ..., "textures": {tex:
    {measure: entry}}}``."""
    plugins = resolve_measures(measures)
    cfg = dict(analysis["config"])
    if method:
        DERIVATIVE_METHODS.resolve(method)
        cfg["method"] = method
    ds = open_dataset(root)
    per, textures = {p.name: {} for p in plugins}, {}
    for tex, e in analysis["textures"].items():
        frames = ds.frames(tex)
        iqm_raw, iqm_deb = e["iqm_raw"], e.get("iqm_debiased")
        textures[tex] = _measure_entries(frames, plugins, e, cfg, iqm_raw, iqm_deb, e.get("iqm_source"),
                                         label=f"{tex} frame")
        for name, me in textures[tex].items():
            per[name][tex] = me["summary"]
    return {"measures": {"measures": {p.name: p.record() for p in plugins}, "method": cfg["method"],
                         **measure_ranking(per)}, "textures": textures}


def _write_analysis(root: Path, out: dict, methods) -> None:
    """The CSVs, then ``analysis.json`` (last: its presence means complete) with its own digest."""
    (root / "analysis").mkdir(exist_ok=True)
    for tex, e in out["textures"].items():
        cols = ["range_mm", "time_s", "range_rate_mm_s", "range_accel_mm_s2", "blur_radius_px", "blur_to_offset",
                "link_expected", "iqm", "iqm_raw",
                "vtc_theory", "vtc_measured", "tvtc_theory", "tvtc_measured", "hypothesis_ratio"]
        alt = [k for k in e["estimators"] if k != methods[0][0]]
        buf = io.StringIO(newline="")
        w = csv.writer(buf)
        w.writerow(cols + [f"vtc_measured_{k}" for k in alt] + [f"tvtc_measured_{k}" for k in alt])
        arrays = [e[c] for c in cols] + [e["estimators"][k]["vtc_measured"] for k in alt] + \
                 [e["estimators"][k]["tvtc_measured"] for k in alt]
        for row in zip(*arrays):
            w.writerow(["" if not np.isfinite(v) else f"{v:.9g}" for v in row])
        # one file per texture identity (two files of one stem do not share it), written atomically
        write_text_atomic(root / "analysis" / f"{texture_key(tex)}.csv", buf.getvalue())
    write_json_atomic(root / "analysis.json", stamp_manifest(to_jsonable(out)))


_SERIES = {"type": "array", "items": {"type": ["number", "null"]}}
_ANALYSIS_ARRAYS = ("range_mm", "time_s", "range_rate_mm_s", "range_accel_mm_s2", "blur_radius_px", "blur_to_offset", "iqm",
                    "iqm_raw",
                    "vtc_theory", "tvtc_theory", "vtc_measured", "tvtc_measured", "hypothesis_ratio")
#: JSON Schema (draft 2020-12) of ``analysis.json``, checked by :func:`load_analysis`: a missing
#: key is a ``DatasetError`` naming the key and the file, not a ``KeyError`` inside a report.
ANALYSIS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://vtcsuite.invalid/schemas/analysis.json",
    "title": "vtcsuite analysis",
    "type": "object",
    "required": ["format", "dataset", "spec_digest", "config", "textures"],
    "properties": {
        "format": {"const": ANALYSIS_FORMAT},
        "dataset": {"type": "string"},
        "spec_digest": {"type": "string"},
        "dataset_content_digest": {"type": ["string", "null"]},
        "dataset_verified": {"type": "boolean"},
        "config": {"type": "object",
                   "required": ["method", "alt_method", "eval_range_mm", "Lc", "Lr", "window_fraction",
                                "focus_distance_mm", "aperture_radius_mm", "resolution_px", "renderer", "spp",
                                "sampler", "valid_tol"]},
        "textures": {"type": "object", "additionalProperties": {
            "type": "object",
            "required": [*_ANALYSIS_ARRAYS, "link_expected", "beta", "iqm_source", "estimators", "metrics"],
            "properties": {**{k: _SERIES for k in _ANALYSIS_ARRAYS}, "iqm_debiased": {"anyOf": [_SERIES, {"type": "null"}]},
                           "link_expected": {"type": "array", "items": {"type": "boolean"}},
                           "beta": {"type": ["number", "null"]}, "metrics": {"type": "object"},
                           "estimators": {"type": "object", "additionalProperties": {
                               "type": "object", "required": ["vtc_measured", "tvtc_measured", "metrics"],
                               "properties": {"vtc_measured": _SERIES, "tvtc_measured": _SERIES}}}}}},
    },
}
_ANALYSIS_VALIDATOR = jsonschema.Draft202012Validator(ANALYSIS_SCHEMA)


def check_document_digest(path, doc: dict, remedy: str) -> None:
    """Raise :class:`DatasetError` unless ``doc`` (read from ``path``) carries a ``content_digest``
    that matches its contents (the same canonical digest as a manifest's): an edited analysis is
    refused, not drawn."""
    got = doc.get("content_digest")
    if got is None:
        raise DatasetError(f"{path} has no content_digest (written by an older vtcsuite, or edited); {remedy}")
    want = manifest_content_digest(doc)
    if got != want:
        raise DatasetError(f"{path} was changed after it was written (content_digest {str(got)[:16]} does not match "
                           f"its contents, {want[:16]}); {remedy}")


def load_analysis(root) -> dict:
    """Read ``analysis.json`` back (nulls become NaN in the arrays)."""
    p = Path(root) / "analysis.json"
    if not p.is_file():
        raise FileNotFoundError(f"{p} does not exist: run `vtcsuite analyze {root}` first")
    try:
        d = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: unreadable analysis ({exc})") from None
    except RecursionError:
        raise DatasetError(f"{p}: unreadable analysis (nested deeper than a JSON reader allows)") from None
    if not isinstance(d, dict) or d.get("format") != ANALYSIS_FORMAT:
        raise DatasetError(f"{p}: not a vtcsuite analysis (format {d.get('format') if isinstance(d, dict) else None!r})")
    msg = schema_error_message(p, "analysis", _ANALYSIS_VALIDATOR, d)
    if msg:
        raise DatasetError(f"{msg} (run `vtcsuite analyze {root}` again)")
    check_document_digest(p, d, f"run `vtcsuite analyze {root}` again")
    for e in d["textures"].values():
        for k in (*_ANALYSIS_ARRAYS, "iqm_debiased"):
            if e.get(k) is not None:
                e[k] = np.array([np.nan if v is None else v for v in e[k]], dtype=float)
        e["link_expected"] = np.array(e["link_expected"], dtype=bool)
        for est in e["estimators"].values():
            for k in ("vtc_measured", "tvtc_measured"):
                est[k] = np.array([np.nan if v is None else v for v in est[k]], dtype=float)
        for me in (e.get("measures") or {}).values():
            for k in ("series", "series_raw", "vtc_measured"):
                if me.get(k) is not None:
                    me[k] = np.array([np.nan if v is None else v for v in me[k]], dtype=float)
    return d
