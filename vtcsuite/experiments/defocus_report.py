"""``vtcsuite report``: the paper's four panels per texture (Figures 7-18), tables and metrics.

For each texture: (a) an image strip at the frames nearest five distances spaced geometrically
from the dataset's nearest to its farthest frame (:func:`strip_distances_mm`);
(b) the normalised IQM against distance; (c) VTC theory against measurement; (d) TVTC theory
against measurement. A summary table of all textures in Markdown (``summary.md``) and one
self-contained HTML page (``index.html``, figures embedded), and ``metrics.json`` with, per
texture under ``"textures"``, ``beta``, ``vtc_ratio_median_abs_err``, ``vtc_ratio_p90_abs_err``,
``vtc_valid_range_mm``, ``tvtc_sign_agreement``, ``tvtc_median_rel_err`` (and more), plus a
``"config"`` object saying how it was made.

A second dataset of the same frames rendered by the noise-free reference renderer may be given
(``reference=``): its measurements are drawn beside Mitsuba's and its metrics reported under
``"reference"`` for the error budget.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import load_analysis
from vtcsuite.datasets import check_analysis_matches, open_dataset
from vtcsuite.outputs import output_folder
from vtcsuite.reporting import Column, FigureRef, Report, Section, Table, fmt, new_figure, save_figure, write_metrics
from vtcsuite.reporting import write_report as write_report_card
from vtcsuite.scenes.textures import texture_key

__all__ = ["STRIP_FRAMES", "strip_distances_mm", "alt_estimator_table", "summary_rows", "summary_table", "write_report"]

#: The image strip shows this many frames, at distances spaced geometrically from the nearest to the
#: farthest frame of the dataset (the paper's 200, 280, 400, 550, 900 mm is nearly such a sequence).
STRIP_FRAMES = 5
METRIC_KEYS = ("beta", "vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_valid_range_mm",
               "vtc_correlation", "tvtc_sign_agreement", "tvtc_median_rel_err", "hypothesis_ratio_median", "n_frames",
               "eval_range_mm")


def strip_distances_mm(R_mm, n=STRIP_FRAMES) -> list:
    """``n`` distances from the nearest to the farthest of ``R_mm``, spaced geometrically (equal ratios:
    equal steps of magnification)."""
    lo, hi = float(np.min(R_mm)), float(np.max(R_mm))
    return [float(v) for v in np.geomspace(lo, hi, n)]


def _strip_frames(ds, tex):
    frames = ds.frames(tex)
    R = np.array([f.attributes["range_mm"] for f in frames])
    picked = []
    for target in strip_distances_mm(R):
        i = int(np.argmin(np.abs(R - target)))
        picked.append((target, frames[i]))
    return picked


def _top(theory, sel) -> float:
    """The largest theoretical value over the selected frames (1 when there is none), for the y limits."""
    v = np.asarray(theory, float)[sel]
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size and v.max() > 0 else 1.0


def _normalised(y, by=None):
    """``y / max(by)`` (``by`` defaults to ``y``); a featureless series (all zero or NaN) gives zeros,
    without a warning."""
    y = np.asarray(y, float)
    b = y if by is None else np.asarray(by, float)
    top = np.nanmax(b) if np.isfinite(b).any() else 0.0
    return y / top if top > 0 else np.zeros_like(y)


def _in_range(R, rng):
    return (R >= rng[0]) & (R <= rng[1])


def _shade_outside(ax, R, rng):
    """Grey out the distances outside the evaluation range (all of them when there is none)."""
    lo, hi = float(np.min(R)) - 5, float(np.max(R)) + 5
    if not rng:
        ax.axvspan(lo, hi, color="0.9", zorder=0)
        return
    if rng[0] > lo:
        ax.axvspan(rng[0], lo, color="0.9", zorder=0)
    if rng[1] < hi:
        ax.axvspan(hi, rng[1], color="0.9", zorder=0)


def _figure(tex, e, ref, ds, out_png, cfg):
    fig = new_figure(figsize=(11, 7.2))
    gs = fig.add_gridspec(3, 5, height_ratios=[1.0, 1.25, 1.25])
    for k, (target, fr) in enumerate(_strip_frames(ds, tex)):
        ax = fig.add_subplot(gs[0, k])
        ax.imshow(fr.load(), cmap="gray", vmin=0, vmax=1)
        ax.set_title(f"d = {fr.attributes['range_mm']:.0f} mm", fontsize=8)
        ax.axis("off")
    R = e["range_mm"]
    ax = fig.add_subplot(gs[1, :2])
    ax.plot(R, _normalised(e["iqm"]), "o-", ms=2.5, lw=1, label=f"Mitsuba ({e['iqm_source']})"
            if cfg["renderer"] == "mitsuba" else "reference")
    if e.get("iqm_debiased") is not None and e["iqm_source"] == "debiased":
        ax.plot(R, _normalised(e["iqm_raw"], by=e["iqm"]), ".", ms=2, color="0.6", label="Mitsuba (raw)")
    if ref is not None:
        ax.plot(ref["range_mm"], _normalised(ref["iqm"]), "-", color="k", lw=1, label="reference")
    ax.set_xlabel("distance (mm)")
    ax.set_ylabel("IQM / max")
    ax.set_title("(b) normalised IQM", fontsize=9)
    ax.legend(fontsize=7)
    ax.invert_xaxis()
    ax = fig.add_subplot(gs[1, 2:])
    ax.plot(R, e["vtc_theory"], "k-", lw=1.5, label="theory (Eq. 1)")
    ax.plot(R, e["vtc_measured"], "o", ms=3, label=f"measured, {cfg['method']}")
    alt = cfg.get("alt_method")
    if alt and alt in e["estimators"]:
        ax.plot(R, e["estimators"][alt]["vtc_measured"], "-", lw=1, label=f"measured, {alt}")
    if ref is not None:
        ax.plot(ref["range_mm"], ref["vtc_measured"], "--", color="tab:green", lw=1, label=f"reference, {cfg['method']}")
    if e.get("beta") is not None:
        ax.plot(R, e["vtc_theory"] * e["hypothesis_ratio"], ":", color="tab:red", lw=1.2,
                label=f"slope hypothesis (beta = {e['beta']:.2f})")
    rng = cfg["eval_range_mm"]
    ev = (_in_range(R, rng) if rng else np.ones(R.shape, bool)) & np.isfinite(e["vtc_theory"])
    top = _top(e["vtc_theory"], ev)
    ax.set_ylim(-0.4 * top, 2.0 * top)  # the evaluation range; theory diverges towards R0 off the top
    _shade_outside(ax, R, rng)
    ax.set_xlabel("distance (mm)")
    ax.set_ylabel("VTC (1/s)")
    ax.set_title("(c) VTC", fontsize=9)
    ax.legend(fontsize=6.5)
    ax.invert_xaxis()
    ax = fig.add_subplot(gs[2, :])
    ax.plot(R, e["tvtc_theory"], "k-", lw=1.5, label="theory (Eq. 2)")
    ax.plot(R, e["tvtc_measured"], "o", ms=3, label=f"measured, {cfg['method']}")
    if alt and alt in e["estimators"]:
        ax.plot(R, e["estimators"][alt]["tvtc_measured"], "-", lw=1, label=f"measured, {alt}")
    if ref is not None:
        ax.plot(ref["range_mm"], ref["tvtc_measured"], "--", color="tab:green", lw=1, label="reference")
    top = _top(e["tvtc_theory"], ev)
    ax.set_ylim(-1.5 * top, 2.5 * top)
    _shade_outside(ax, R, rng)
    ax.set_xlabel("distance (mm)")
    ax.set_ylabel("TVTC (1/s^2)")
    ax.set_title("(d) TVTC", fontsize=9)
    ax.legend(fontsize=7, ncol=4)
    ax.invert_xaxis()
    m = e["metrics"]
    fig.suptitle(f"{tex}: median |VTC ratio - 1| = {fmt(m['vtc_ratio_median_abs_err'], True)}, valid (+-20 %) "
                 f"{fmt(m['vtc_valid_range_mm'])} mm, TVTC sign agreement {fmt(m['tvtc_sign_agreement'], True)}",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png, dpi=62)


PAPER_FIT = " (the paper's causal 6th-order fit)"


def _range_why(cfg) -> str:
    if cfg.get("eval_range_mm") is None and cfg.get("na_reason"):
        return cfg["na_reason"]
    rule = cfg.get("eval_range_rule") or {}
    return rule.get("why", "the range the analysis was given")


def summary_rows(analysis, reference=None):
    """``(texture, metrics, reference metrics or None)`` per texture of ``analysis``."""
    rows = []
    for tex, e in analysis["textures"].items():
        m = e["metrics"]
        r = reference["textures"][tex]["metrics"] if reference is not None and tex in reference["textures"] else None
        rows.append((tex, m, r))
    return rows


def _pct(v):
    return fmt(v, True)


def _metric(name, src="m"):
    """Column key: metric ``name`` of the Mitsuba (``m``) or reference (``r``) metrics; None where absent."""
    return lambda row: row[src].get(name) if row[src] is not None else None


def summary_table(rows, ref_present) -> Table:
    """The main table: one row per texture, the reference's columns beside where it was given."""
    cols = [Column("texture", key="texture", align="left"),
            Column("beta", key=_metric("beta"), align="left"),
            Column("median ratio", key=_metric("vtc_ratio_median"), align="left"),
            Column("median err", key=_metric("vtc_ratio_median_abs_err"), fmt=_pct, align="left"),
            Column("p90 err", key=_metric("vtc_ratio_p90_abs_err"), fmt=_pct, align="left"),
            Column("valid range (mm)", key=_metric("vtc_valid_range_mm"), align="left"),
            Column("corr", key=_metric("vtc_correlation"), align="left"),
            Column("TVTC sign", key=_metric("tvtc_sign_agreement"), fmt=_pct, align="left"),
            Column("TVTC median rel err", key=_metric("tvtc_median_rel_err"), fmt=_pct, align="left"),
            Column("hypothesis ratio", key=_metric("hypothesis_ratio_median"), align="left")]
    if ref_present:
        cols += [Column("reference: median ratio", key=_metric("vtc_ratio_median", "r"), align="left"),
                 Column("reference: median err", key=_metric("vtc_ratio_median_abs_err", "r"), fmt=_pct, align="left"),
                 Column("reference: valid range (mm)", key=_metric("vtc_valid_range_mm", "r"), align="left")]
    return Table(cols, [{"texture": t, "m": m, "r": r} for t, m, r in rows])


def alt_estimator_table(analysis, reference, alt) -> Table:
    """The cues of the alternative estimator ``alt``, Mitsuba series with the reference beside."""
    rows = []
    for tex, e in analysis["textures"].items():
        r = (reference["textures"][tex]["estimators"][alt]["metrics"]
             if reference is not None and tex in reference["textures"] else None)
        rows.append({"texture": tex, "m": e["estimators"][alt]["metrics"], "r": r})
    return Table([Column("texture", key="texture", align="left"),
                  Column("median ratio", key=_metric("vtc_ratio_median")),
                  Column("median err", key=_metric("vtc_ratio_median_abs_err"), fmt=_pct),
                  Column("valid range (mm)", key=_metric("vtc_valid_range_mm")),
                  Column("reference: median ratio", key=_metric("vtc_ratio_median", "r")),
                  Column("reference: median err", key=_metric("vtc_ratio_median_abs_err", "r"), fmt=_pct),
                  Column("reference: valid range (mm)", key=_metric("vtc_valid_range_mm", "r"))], rows)


def write_report(dataset_dir, out_dir, *, reference_dir=None, command=None, extra_sections=(), extra_metrics=None,
                 trust_damaged=False, key_results=(), summary_figure=None, definition=None, lead_sections=()):
    """Write figures, ``summary.md``, ``index.html`` and ``metrics.json`` into ``out_dir``.

    ``extra_sections``: Sections or ``(title, blocks)`` pairs after the main table; blocks as for
    :class:`vtcsuite.reporting.Report` (Markdown lines, Tables, FigureRefs; image paths relative to
    ``out_dir``, e.g. ``figures/exponent.png``). With ``key_results`` and a ``summary_figure`` (a
    :class:`~vtcsuite.reporting.FigureRef`), the page opens with them and the per-texture figures come
    before the tables (after ``lead_sections``: the sections of figures); with ``definition`` (a :class:`~vtcsuite.reporting.ReportDefinition`) the folder
    also gets the landing page's ``report.json`` card.
    """
    out = Path(out_dir)
    a = load_analysis(dataset_dir)
    ref = load_analysis(reference_dir) if reference_dir else None
    check_analysis_matches(dataset_dir, a, reference_dir=reference_dir, reference=ref, trust_damaged=trust_damaged)
    # the report folder: never the dataset nor inside it (the command line also refuses one around it, a
    # user's input; reproduce puts its own datasets there with --full); a user's file in it is never replaced
    with output_folder(out, overwrite=True, inputs=(("dir", dataset_dir), ("--reference", reference_dir)),
                       allow_containing=True):
        return _write_report(dataset_dir, out, a, ref, reference_dir, out_dir, command, extra_sections, extra_metrics,
                             key_results, summary_figure, definition, lead_sections)


def _write_report(dataset_dir, out, a, ref, reference_dir, out_dir, command, extra_sections, extra_metrics,
                  key_results=(), summary_figure=None, definition=None, lead_sections=()):
    (out / "figures").mkdir(parents=True, exist_ok=True)
    ds = open_dataset(dataset_dir)
    cfg = a["config"]
    figs = []
    for tex, e in a["textures"].items():
        png = out / "figures" / f"{texture_key(tex)}.png"  # unique per texture, as the frame folders
        _figure(tex, e, ref["textures"].get(tex) if ref else None, ds, png, cfg)
        figs.append(FigureRef(f"figures/{png.name}", tex))
    rows = summary_rows(a, ref)
    made_by = command or f"vtcsuite report {dataset_dir} --out {out_dir}"
    ev = cfg["eval_range_mm"]
    intro = [
        f"Made by `{made_by}`.",
        "",
        f"Renderer {cfg['renderer']}, {cfg['resolution_px'][0]}x{cfg['resolution_px'][1]} px, aperture radius "
        f"{cfg['aperture_radius_mm']} mm, R0 = {cfg['focus_distance_mm']} mm, "
        + (f"{cfg['spp']} spp ({cfg['sampler']}), " if cfg["renderer"] == "mitsuba" else "")
        + f"IQM Lc = {cfg['Lc']}, Lr = {cfg['Lr']}, window {cfg['window_fraction']:.0%} of the frame. Cues from the "
        f"`{cfg['method']}` estimator{PAPER_FIT if cfg['method'] == 'causal_poly' else ''}; "
        f"`{cfg['alt_method']}` alongside. Metrics over "
        + (f"{ev[0]:.0f}-{ev[1]:.0f} mm ({_range_why(cfg)})" if ev else f"no frame ({_range_why(cfg)})")
        + "; ratio = VTC measured / VTC theory, err = abs(ratio - 1); valid range: the longest run of frames "
        f"with |ratio - 1| <= {cfg['valid_tol']:.0%}; hypothesis ratio: (2 - beta) - (beta - 1)(R - R0)/R0, the "
        "spectral-slope prediction of the ratio (median over the same frames).",
    ]
    sections = [s if isinstance(s, Section) else Section(*s) for s in extra_sections]
    alt = cfg.get("alt_method")
    if alt:
        sections.insert(0, Section(f"Alternative estimator ({alt})", [
            f"The same cues from the alternative estimator `{alt}` (Mitsuba series; reference beside):",
            alt_estimator_table(a, ref, alt)]))
    title = definition.title if definition is not None else "VTC / TVTC from the IQM: measured against theory"
    if key_results or summary_figure:
        # the layout of a report that opens with its key results: figures, then tables, then the rest
        panels = Section("Per-texture panels (IQM, VTC, TVTC against theory)", figs)
        table = Section("Cues per texture (the main table)", [summary_table(rows, ref is not None)])
        lead = [s if isinstance(s, Section) else Section(*s) for s in lead_sections]
        report = Report(title, intro=intro, sections=[*lead, panels, table, *sections], key_results=key_results,
                        summary_figure=summary_figure)
    else:
        report = Report(title, intro=[intro, summary_table(rows, ref is not None)], sections=sections, figures=figs)
    if definition is not None:
        write_report_card(definition, report, out, command=made_by)
    else:
        report.write(out)
    metrics = {"config": {**cfg, "made_by": made_by, "dataset": str(dataset_dir),
                          "reference_dataset": str(reference_dir) if reference_dir else None},
               "textures": {t: {k: m.get(k) for k in METRIC_KEYS} for t, m, _ in rows}}
    if ref is not None:
        metrics["reference"] = {t: {k: r.get(k) for k in METRIC_KEYS} for t, _, r in rows if r}
    if extra_metrics:
        metrics.update(extra_metrics)
    write_metrics(out / "metrics.json", metrics)
    return out
