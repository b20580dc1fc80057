r"""Other focus measures beside the IQM: which one tracks the Visual Threat Cue, for which textures.

An experiment of the main job (``needs -> compute -> format``; :mod:`vtcsuite.experiments.paper`
lists its :data:`SECTION`). Every measure ``M`` of :data:`vtcsuite.analysis.focus.FOCUS_MEASURES`
grows with sharpness, so, as for the IQM (Section 5.3 of ``shared/seeds/000``), the measured cue is

.. math::
    \mathrm{VTC}_M = \frac{\dot M}{M}

positive while approaching. On the datasets the main job renders anyway (labels ``"mitsuba"`` and
``"reference"``, :func:`needs` asks for nothing new), per measure and texture:

- the series ``M`` of every frame, in the spec's IQM window (``window_fraction``); for Mitsuba frames
  rendered as two half-budget images A and B the *debiased* value ``2 M((A+B)/2) - (M(A) + M(B))/2``
  (the IQM's estimator, :mod:`vtcsuite.analysis.pipeline`), used for the cues when the analysis used
  the debiased IQM;
- the exponent ``s`` of ``M ~ sigma^s`` against the blur radius, least squares of ``log M`` on
  ``log sigma`` over the evaluation range (for an exact power law the measured VTC is ``-s`` times
  the theoretical one);
- the measured VTC and TVTC with the analysis' derivative estimator (``config.method``) and its
  alternative (``config.alt_method``), and :func:`vtcsuite.analysis.pipeline.cue_metrics` (median
  ratio, median error, validity range);
- the Monte Carlo sensitivity: Mitsuba's (debiased, and raw) ``M`` over the reference ``M``, minus
  1, median over the evaluation range: the bias at the quick profile's spp.

The ranking uses the noise-free reference (the physics of the measure), the Mitsuba columns beside
it show what Monte Carlo noise does to it. A measure in intensity^n (``GAIN_EXPONENTS``: n = 2 for the
gradient energies and variances) falls about n times as steeply as the IQM, so its ``M'/M`` is about
n times larger; the result also ranks ``M'/(n M)``, the relative rate of ``M^(1/n)`` (``per_gain``).

:data:`SECTION` is its declaration in the main job's report (:data:`vtcsuite.experiments.paper.DEFINITION`).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Dict, List

import numpy as np

from vtcsuite.analysis.focus import BUILTIN_MEASURES, FOCUS_MEASURES, GAIN_EXPONENTS
from vtcsuite.analysis.measures import frame_series, median_of, power_law_exponent, rank_measures, resolve_measures
from vtcsuite.analysis.measures import measure_params as _measure_params
from vtcsuite.analysis.pipeline import series_cues
from vtcsuite.datasets import open_dataset
from vtcsuite.reporting import Column, ReportSection, Table, fmt

__all__ = ["KEY", "MEASURES", "SECTION", "TITLE", "compute", "format_result", "frame_series", "measure_names", "measure_params",
           "metrics", "needs", "power_law_exponent", "rank_measures", "series_cues"]

KEY = "focus_measures"
TITLE = "Other focus measures beside the IQM"
#: the built-in measures, in table order (the IQM first); :func:`measure_names` adds the user's
MEASURES = BUILTIN_MEASURES
#: verdict threshold when the context carries no PaperConfig (its ``hold_max_err``)
DEFAULT_TRACK_MAX_ERR = 0.2


def needs(ctx) -> list:
    """Nothing beyond the main job's ``"mitsuba"`` and ``"reference"`` datasets."""
    return []


def measure_params(config: dict, measures=None) -> Dict[str, dict]:
    """Per measure, the parameters taken from an analysis ``config`` (the IQM: the spec's Lc, Lr);
    every other measure at its documented defaults."""
    return _measure_params(measures or measure_names(None), Lc=config["Lc"], Lr=config["Lr"])


def measure_names(ctx) -> tuple:
    """The measures compared: ``ctx.measures`` where the context names some (the user's choice, names or
    ``MODULE:FUNCTION`` references), else the suite's built-in measures (so that the main job's report does
    not depend on what else is installed), the IQM first."""
    chosen = getattr(ctx, "measures", None)
    return tuple(p.name for p in resolve_measures(chosen if chosen else BUILTIN_MEASURES))


def _select(R, ev):
    R = np.asarray(R, float)
    return np.zeros(R.shape, bool) if ev is None else (R >= ev[0]) & (R <= ev[1])


def _bias(num, den, sel) -> float | None:
    if num is None or not sel.any():
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        b = num[sel] / den[sel] - 1
    b = b[np.isfinite(b)]
    return float(np.median(b)) if b.size else None


def _span(vr) -> float:
    return 0.0 if not vr else float(vr[1] - vr[0])


def compute(analyses: Dict[str, dict], ctx, results: Dict[str, dict]) -> dict:
    """Per measure and texture: the series (reference, Mitsuba raw and debiased), the exponent, the
    cues and metrics of both renderers, and the Monte Carlo bias; per measure the medians over
    textures; the best measure overall and per texture (by the reference's median ``|ratio - 1|``).

    Reads the frames of ``analyses["mitsuba"]["dataset"]`` and ``analyses["reference"]["dataset"]``
    (same spec but the renderer: same textures and frames, checked).
    """
    a_mit, a_ref = analyses["mitsuba"], analyses["reference"]
    c_mit, c_ref = a_mit["config"], a_ref["config"]
    names = measure_names(ctx)
    params = measure_params(c_ref, names)
    ds_mit, ds_ref = open_dataset(a_mit["dataset"]), open_dataset(a_ref["dataset"])
    frames = {}
    for tex, e_ref in a_ref["textures"].items():
        f_ref, f_mit = ds_ref.frames(tex), ds_mit.frames(tex)
        R_ref = np.array([f.attributes["range_mm"] for f in f_ref])
        R_mit = np.array([f.attributes["range_mm"] for f in f_mit])
        if R_ref.shape != R_mit.shape or not np.allclose(R_ref, R_mit) or not np.allclose(R_ref, e_ref["range_mm"]):
            raise ValueError(f"texture {tex!r}: the mitsuba ({a_mit['dataset']}) and reference ({a_ref['dataset']}) "
                             f"datasets hold different frames (ranges {R_mit.tolist()} and {R_ref.tolist()} mm)")
        frames[tex] = (f_ref, f_mit)

    def load(tex):  # the measures release the GIL (numpy, pocketfft, the IQM's nogil kernel): one thread a core
        f_ref, f_mit = frames[tex]
        return (frame_series(f_ref, measures=names, params=params, window=c_ref["window_fraction"])[0],
                *frame_series(f_mit, measures=names, params=params, window=c_mit["window_fraction"]))

    with ThreadPoolExecutor(max_workers=max(1, min(len(frames), os.cpu_count() or 1))) as pool:
        loaded = dict(zip(frames, pool.map(load, frames)))
    per: Dict[str, dict] = {m: {} for m in names}
    for tex, e_ref in a_ref["textures"].items():
        e_mit = a_mit["textures"][tex]
        ref_raw, mit_raw, mit_deb = loaded[tex]
        use_deb = mit_deb is not None and e_mit.get("iqm_source", "debiased") == "debiased"
        sel = _select(e_mit["range_mm"], c_mit["eval_range_mm"])
        for m in names:
            mit_series = mit_deb[m] if use_deb else mit_raw[m]
            n = GAIN_EXPONENTS[m]
            ref_c = series_cues(e_ref, c_ref, ref_raw[m], gain_exponent=n)
            mit_c = series_cues(e_mit, c_mit, mit_series, gain_exponent=n)
            rm, mm_, rn = ref_c["metrics"], mit_c["metrics"], ref_c["metrics_per_gain"]
            alt = c_ref.get("alt_method")
            per[m][tex] = {
                "series": {"reference": ref_raw[m], "mitsuba_raw": mit_raw[m],
                           "mitsuba_debiased": None if mit_deb is None else mit_deb[m]},
                "vtc_measured": {"reference": ref_c["vtc_measured"], "mitsuba": mit_c["vtc_measured"]},
                "exponent": ref_c["exponent"], "mitsuba_exponent": mit_c["exponent"],
                "ratio_median": rm["vtc_ratio_median"], "ratio_median_abs_err": rm["vtc_ratio_median_abs_err"],
                "valid_range_mm": rm["vtc_valid_range_mm"], "valid_span_mm": _span(rm["vtc_valid_range_mm"]),
                "ratio_median_per_gain": rn["vtc_ratio_median"],
                "ratio_median_abs_err_per_gain": rn["vtc_ratio_median_abs_err"],
                "valid_span_mm_per_gain": _span(rn["vtc_valid_range_mm"]),
                "alt_ratio_median_abs_err": ref_c["estimators"][alt]["metrics"]["vtc_ratio_median_abs_err"]
                if alt else None,
                "mitsuba_ratio_median": mm_["vtc_ratio_median"],
                "mitsuba_ratio_median_abs_err": mm_["vtc_ratio_median_abs_err"],
                "mitsuba_source": "debiased" if use_deb else "raw",
                "mc_bias_median": _bias(mit_deb[m] if mit_deb is not None else mit_raw[m], ref_raw[m], sel),
                "mc_bias_raw_median": _bias(mit_raw[m], ref_raw[m], sel),
                "metrics": rm, "mitsuba_metrics": mm_,
            }
    summary = {}
    for m in names:
        t = per[m].values()
        summary[m] = {"abs_err_median": median_of(r["ratio_median_abs_err"] for r in t),
                      "ratio_median": median_of(r["ratio_median"] for r in t),
                      "exponent_median": median_of(r["exponent"] for r in t),
                      "valid_span_median_mm": median_of(r["valid_span_mm"] for r in t),
                      "abs_err_median_per_gain": median_of(r["ratio_median_abs_err_per_gain"] for r in t),
                      "ratio_median_per_gain": median_of(r["ratio_median_per_gain"] for r in t),
                      "valid_span_median_mm_per_gain": median_of(r["valid_span_mm_per_gain"] for r in t),
                      "alt_abs_err_median": median_of(r["alt_ratio_median_abs_err"] for r in t),
                      "mitsuba_abs_err_median": median_of(r["mitsuba_ratio_median_abs_err"] for r in t),
                      "mc_bias_median": median_of(r["mc_bias_median"] for r in t),
                      "mc_bias_raw_median": median_of(r["mc_bias_raw_median"] for r in t),
                      "gain_exponent": GAIN_EXPONENTS[m]}
    track = getattr(getattr(ctx, "config", None), "hold_max_err", DEFAULT_TRACK_MAX_ERR)
    verdict = {"as_defined": rank_measures(per, summary, "ratio_median_abs_err", "abs_err_median", track),
               "per_gain": rank_measures(per, summary, "ratio_median_abs_err_per_gain", "abs_err_median_per_gain",
                                         track)}
    return {"measures": {m: {"textures": per[m], "summary": summary[m], "params": params[m],
                             "plugin": FOCUS_MEASURES.resolve(m).record()} for m in names},
            **verdict["as_defined"], "per_gain": verdict["per_gain"],
            "track_max_err": track, "eval_range_mm": c_ref["eval_range_mm"], "method": c_ref["method"],
            "alt_method": c_ref.get("alt_method"), "window_fraction": c_ref["window_fraction"]}


_DROP = ("series", "vtc_measured", "metrics", "mitsuba_metrics")


def metrics(result: dict) -> dict:
    """The part of the result for ``metrics.json``: summaries and per-texture numbers, no series."""
    return {**{k: v for k, v in result.items() if k != "measures"},
            "measures": {m: {"summary": r["summary"], "params": r["params"],
                             "textures": {t: {k: v for k, v in e.items() if k not in _DROP}
                                          for t, e in r["textures"].items()}}
                         for m, r in result["measures"].items()}}


def _num(v):
    return fmt(v, digits=3)


def _pct(v):
    return fmt(v, True, pct_digits=1)


def _finding(v: dict, result: dict, what: str) -> str:
    best, track = v["best"], 100 * result["track_max_err"]
    if best is None:
        return f"{what}: no measure has a finite ratio over the evaluation range."
    key = "abs_err_median" if what.startswith("As defined") else "abs_err_median_per_gain"
    s = result["measures"][best]["summary"]
    tracked = [t for t, b in v["by_texture"].items() if best in b["tracking"]]
    per_tex = "; ".join(f"{t}: {b['measure']} ({_pct(b['abs_err'])})" for t, b in v["by_texture"].items()
                        if b["measure"])
    none = [t for t, b in v["by_texture"].items() if not b["tracking"]]
    anyone = "; ".join(f"{t} ({', '.join(b['tracking'])})" for t, b in v["by_texture"].items() if b["tracking"])
    return (f"{what}: **{best}** tracks the VTC best (median over textures of the median |ratio - 1| "
            f"{_pct(s[key])}); within {track:g} % it tracks {', '.join(tracked) if tracked else 'no texture'}"
            + (f"; measures within {track:g} % per texture: {anyone}" if anyone else "")
            + f". Best measure per texture: {per_tex}."
            + (f" No measure within {track:g} % for {', '.join(none)}." if none else ""))


def format_result(result: dict, ctx) -> List:
    """Two tables (one row per measure; measure x texture median ratio) and the findings, for M'/M as
    defined and for M'/(n M) (the relative rate of M^(1/n), n the gain exponent)."""
    ev = result["eval_range_mm"]
    rng = f"{ev[0]:.0f}-{ev[1]:.0f} mm" if ev else "no frame (empty evaluation range)"
    rows = [{"measure": m, **r["summary"]} for m, r in result["measures"].items()]
    t1 = Table([Column("measure", align="left"), Column("gain n", "gain_exponent"),
                Column("median |ratio - 1|", "abs_err_median", _pct),
                Column(f"same, {result['alt_method']}", "alt_abs_err_median", _pct),
                Column("exponent s", "exponent_median", lambda v: _num(None if v is None else -v)),
                Column("valid span (mm)", "valid_span_median_mm", lambda v: fmt(v, digits=0)),
                Column("median |ratio / n - 1|", "abs_err_median_per_gain", _pct),
                Column("valid span of ratio / n (mm)", "valid_span_median_mm_per_gain", lambda v: fmt(v, digits=0)),
                Column("Mitsuba median |ratio - 1|", "mitsuba_abs_err_median", _pct),
                Column("MC bias (debiased)", "mc_bias_median", _pct),
                Column("MC bias (raw)", "mc_bias_raw_median", _pct)], rows)
    textures = list(result["by_texture"])
    rows2 = [{"measure": m, **{t: r["textures"][t]["ratio_median"] for t in textures}}
             for m, r in result["measures"].items()]
    t2 = Table([Column("measure", align="left")] + [Column(t, fmt=_num) for t in textures], rows2)
    return [f"Every focus measure M of `vtcsuite.analysis.focus` on the frames of the main datasets, window "
            f"fraction {result['window_fraction']:g}; measured VTC = M'/M with the {result['method']} estimator, "
            f"metrics over {rng}. Medians over textures of: the median |ratio - 1| (noise-free reference; beside it "
            f"with the {result['alt_method']} estimator and from Mitsuba), the exponent s of M ~ sigma^-s against the "
            "blur radius (a pure power law gives a ratio of s), the span of the +-20 % validity range, and the "
            "Monte Carlo bias of M (Mitsuba over the reference, minus 1, at the profile's spp). "
            "gain n: M(g I) = g^n M(I); a measure in intensity^n has about n times the IQM's exponent, so "
            "ratio / n (the relative rate of M^(1/n), in intensity units like the IQM) is given beside.", "", t1, "",
            "Median ratio measured / theory (M'/M) per measure and texture (reference renderer):", "", t2, "",
            _finding(result, result, "As defined (M'/M)"), "",
            _finding(result["per_gain"], result, "Per gain exponent (M'/(n M))")]


#: The section of the main job's report (:data:`vtcsuite.experiments.paper.DEFINITION`).
SECTION = ReportSection(key=KEY, title=TITLE, needs=needs, compute=compute, format=format_result, metrics=metrics)
