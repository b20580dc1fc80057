"""The sections every defocus report has, for any analysed dataset: exponent, predictor, focus measures.

``vtcsuite reproduce`` computes these on its own pair of datasets (with texture realisations for the
exponent, Mitsuba beside the reference for the measures); a user's ``vtcsuite report DIR`` gets the
same three questions answered on the one dataset it is given:

- **Exponent.** ``s`` of ``IQM ~ sigma^-s`` (:func:`vtcsuite.analysis.exponent.fit_exponent`) over the
  evaluation range (the frames of every other number of the report), with its OLS standard error. For a power law the measured
  VTC is exactly ``s`` times the theory, so ``s = 1`` is the paper's claim. One dataset is one texture
  realisation: the OLS error is the precision of this fit, not the spread over patches of the texture
  (``reproduce`` renders realisations for that).
- **Predictor.** The band-limited spectral predictor (:mod:`vtcsuite.experiments.predictor`) with the
  dataset's own renderer model, against the dataset's measured exponent.
- **Focus measures.** Every chosen measure (default: the built-ins; ``--measure all`` adds every registered
  and installed one) through the analysis' own path (:func:`vtcsuite.analysis.pipeline.measure_cues`), ranked.

Where a number is n/a the section says why, in one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from vtcsuite.analysis.exponent import fit_exponent
from vtcsuite.analysis.focus import BUILTIN_MEASURES
from vtcsuite.analysis.pipeline import load_analysis, measure_cues
from vtcsuite.datasets import check_analysis_matches, dataset_stale_reason, open_dataset, read_manifest
from vtcsuite.errors import DatasetError
from vtcsuite.experiments.defocus_report import write_report
from vtcsuite.experiments import predictor as PRED
from vtcsuite.reporting import Column, Section, Table, fmt

__all__ = ["AnalysisSections", "PreparedReport", "compute_sections", "exponent_result", "measures_result",
           "prepare_report"]


def exponent_result(analysis: dict) -> dict:
    """Per texture: ``s``, its standard error, the frames used and the median ratio, and whether ``s = 1``
    lies within two standard errors (``consistent_with_1``; None where ``s`` is n/a, with ``why``)."""
    out = {}
    why = analysis["config"].get("na_reason")
    ev = analysis["config"].get("eval_range_mm")
    for tex, e in analysis["textures"].items():
        R = np.asarray(e["range_mm"], float)
        used = np.zeros(R.shape, bool) if ev is None else (R >= ev[0]) & (R <= ev[1])
        fit = fit_exponent(e["blur_radius_px"], e["iqm"], used)
        ok = bool(np.isfinite(fit.s))
        out[tex] = {"s": fit.s if ok else None, "stderr": fit.stderr if np.isfinite(fit.stderr) else None,
                    "n_frames": fit.n_frames, "ratio_median": e["metrics"].get("vtc_ratio_median"),
                    "consistent_with_1": (bool(abs(fit.s - 1) <= 2 * fit.stderr) if ok and np.isfinite(fit.stderr)
                                          else None),
                    "why": None if ok else (why or f"fewer than two frames where the link is expected "
                                                   f"({fit.n_frames})")}
    return out


def _exponent_section(res: dict) -> Section:
    rows = [{"texture": t, **r, "verdict": ("n/a: " + r["why"]) if r["s"] is None else
             ("not distinguishable from s = 1 (within 2 std. errors)" if r["consistent_with_1"] else
              "s != 1 (beyond 2 std. errors)"
              if r["consistent_with_1"] is not None else "too few frames for an error")} for t, r in res.items()]
    table = Table([Column("texture", align="left"), Column("s", fmt=lambda v: fmt(v, digits=3)),
                   Column("std. error", "stderr", lambda v: fmt(v, digits=3)), Column("frames", "n_frames"),
                   Column("median ratio", "ratio_median", lambda v: fmt(v, digits=3)),
                   Column("verdict", align="left")], rows)
    return Section("Exponent of the IQM against the blur radius", [
        "s: minus the slope of ln IQM on ln blur radius over the evaluation range (the frames the cue metrics, the "
        "predictor and the focus measures use; IQM ~ sigma^-s; the measured VTC is s times the theory for a power law, so s = 1 is the paper's claim). The "
        "standard error is the OLS error of this one realisation of the texture, not the spread over patches of "
        "it (`vtcsuite reproduce` measures that over texture offsets).", "", table])


def measures_result(dataset_dir, analysis: dict, measures=None, method=None) -> dict:
    """The focus-measure ranking of the dataset: the analysis' own when it ranked measures and none are
    asked for, else :func:`~vtcsuite.analysis.pipeline.measure_cues` for ``measures`` (default: the suite's
    built-in measures, so that a report does not depend on what else is installed)."""
    if measures is None and method is None and analysis.get("measures"):
        return {"measures": analysis["measures"],
                "textures": {t: e.get("measures", {}) for t, e in analysis["textures"].items()}}
    return measure_cues(dataset_dir, analysis, measures or BUILTIN_MEASURES, method=method)


def _measures_section(res: dict, analysis: dict) -> Section:
    r = res["measures"]
    method = r.get("method", analysis["config"]["method"])
    order = r["as_defined"]["ranking"] + [m for m in r["summary"] if m not in r["as_defined"]["ranking"]]
    pct = lambda v: fmt(v, True, pct_digits=1)  # noqa: E731
    rows = [{"measure": m, **r["summary"][m], "gain_exponent": r["measures"][m].get("gain_exponent"),
             "s": None if r["summary"][m]["exponent_median"] is None else -r["summary"][m]["exponent_median"],
             "origin": r["measures"][m].get("origin")} for m in order]
    gain = lambda v: str(v) if isinstance(v, int) else fmt(v, digits=2)  # noqa: E731
    t1 = Table([Column("measure", align="left"), Column("gain n", "gain_exponent", gain),
                Column("median |ratio - 1|", "abs_err_median", pct),
                Column("median |ratio / n - 1|", "abs_err_median_per_gain", pct),
                Column("exponent s", "s", lambda v: fmt(v, digits=3)),
                Column("from", "origin", align="left")], rows)
    textures = list(analysis["textures"])
    rows2 = [{"measure": m, **{t: res["textures"][t][m]["summary"]["ratio_median"] for t in textures}} for m in order]
    t2 = Table([Column("measure", align="left")] + [Column(t, fmt=lambda v: fmt(v, digits=3)) for t in textures], rows2)
    best, best_g = r["as_defined"]["best"], r["per_gain"]["best"]
    track = r["track_max_err"]
    none = [t for t, b in r["as_defined"]["by_texture"].items() if not b["tracking"]]
    lines = [f"Every measure M on this dataset's frames, through the analysis' own path (the debiased series where "
             f"the IQM uses it), measured VTC = M'/M with the `{method}` estimator, medians over textures. gain n: "
             "M(g I) = g^n M(I) (declared, or measured on a check image for a plug-in); ratio / n is the relative rate "
             "of M^(1/n), in intensity units like the IQM; exponent s of M ~ sigma^-s over the evaluation range "
             "(about n times the IQM's for a measure in intensity^n).", "", t1, "",
             "Median ratio measured / theory (M'/M) per measure and texture:", "", t2, "",
             (f"Best as defined: **{best}**; per gain exponent: **{best_g}**." if best else
              "No measure has a finite ratio over the evaluation range"
              + (f" (n/a: {analysis['config']['na_reason']})." if analysis["config"].get("na_reason") else "."))
             + (f" No measure within {track:.0%} for {', '.join(none)}." if best and none else "")]
    return Section("Focus measures beside the IQM", lines)


@dataclass
class AnalysisSections:
    """The three sections of a defocus report, computed (every frame read, every plug-in run) before anything
    is written: :meth:`write_figures` then writes the one figure into the report folder."""

    sections: list
    metrics: dict
    predictor: dict
    ctx: object

    def write_figures(self, out_dir) -> list:
        return PRED.figures(self.predictor, self.ctx, out_dir)


def compute_sections(dataset_dir, analysis: dict, *, measures=None, method=None) -> AnalysisSections:
    """The exponent, predictor and focus-measure sections of the report of the analysed defocus dataset at
    ``dataset_dir``, and their numbers for ``metrics.json``. Reads the frames (the measures) and the
    textures (the predictor) but writes nothing: a failing plug-in stops here, before the report exists.
    The predictor models the renderer method the dataset records (``reference_v1`` for a dataset of the
    reference renderer's first method)."""
    ds = open_dataset(dataset_dir)
    methods = {e["attributes"].get("renderer_method") for e in ds.manifest.get("frames", [])}
    model = "reference_v1" if methods == {"reference/1"} else None
    exp = exponent_result(analysis)
    ctx = SimpleNamespace(reference=ds.spec)
    meas = measures_result(dataset_dir, analysis, measures, method)
    pred = PRED.compute({"dataset": analysis}, ctx, {}, label="dataset", model=model)
    sections = [_exponent_section(exp), Section(PRED.TITLE, PRED.format(pred, ctx)), _measures_section(meas, analysis)]
    metrics = {"exponent": exp, "predictor": {**PRED.metrics(pred), "model": pred["model"], "why": pred["why"]},
               "focus_measures": dict(meas["measures"])}
    return AnalysisSections(sections, metrics, pred, ctx)


@dataclass
class PreparedReport:
    """A defocus report with every check passed and every section computed (:func:`prepare_report`);
    :meth:`write` writes it into a report folder the caller has opened."""

    dataset_dir: object
    reference_dir: object
    trust_damaged: bool
    extra: AnalysisSections

    def write(self, out_dir, *, command=None):
        self.extra.write_figures(out_dir)
        return write_report(self.dataset_dir, out_dir, reference_dir=self.reference_dir, command=command,
                            trust_damaged=self.trust_damaged, extra_sections=self.extra.sections,
                            extra_metrics=self.extra.metrics)


def prepare_report(dataset_dir, *, reference_dir=None, measures=None, method=None, trust_damaged: bool = False,
                   allow_stale_reference: bool = False, reference_label: str = "reference",
                   stale_hint: str = "pass allow_stale_reference=True to compare against it anyway") -> PreparedReport:
    """Everything ``vtcsuite report`` (and :func:`vtcsuite.report`) checks and computes before the report folder
    exists: a reference dataset of an older renderer method is refused (``stale_hint`` says how to override),
    both analyses must match their datasets (:func:`~vtcsuite.datasets.check_analysis_matches`), and the
    exponent, predictor and focus-measure sections are computed (a failing plug-in stops here)."""
    if reference_dir is not None and not allow_stale_reference:
        stale = dataset_stale_reason(read_manifest(reference_dir) or {})
        if stale:
            raise DatasetError(f"{reference_label} {str(reference_dir)!r}: {stale}. Its numbers are not those of this "
                               f"vtcsuite's renderer; {stale_hint}")
    a = load_analysis(dataset_dir)
    ref = load_analysis(reference_dir) if reference_dir is not None else None
    check_analysis_matches(dataset_dir, a, reference_dir=reference_dir, reference=ref, trust_damaged=trust_damaged)
    return PreparedReport(dataset_dir, reference_dir, trust_damaged,
                          compute_sections(dataset_dir, a, measures=measures, method=method))
