"""``vtcsuite report``: the paper's four panels per texture (Figures 7-18), tables and metrics.

For each texture: (a) an image strip at the frames nearest 200, 280, 400, 550 and 900 mm;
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

import base64
import html
import json
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import load_analysis
from vtcsuite.datasets import open_dataset
from vtcsuite.reporting import fmt as _fmt

__all__ = ["STRIP_DISTANCES_MM", "write_report", "summary_rows"]

STRIP_DISTANCES_MM = (200.0, 280.0, 400.0, 550.0, 900.0)
METRIC_KEYS = ("beta", "vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_valid_range_mm",
               "vtc_correlation", "tvtc_sign_agreement", "tvtc_median_rel_err", "hypothesis_ratio_median", "n_frames",
               "eval_range_mm")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _strip_frames(ds, tex):
    frames = ds.frames(tex)
    R = np.array([f.attributes["range_mm"] for f in frames])
    picked = []
    for target in STRIP_DISTANCES_MM:
        i = int(np.argmin(np.abs(R - target)))
        picked.append((target, frames[i]))
    return picked


def _figure(tex, e, ref, ds, out_png, cfg):
    plt = _plt()
    fig = plt.figure(figsize=(11, 7.2))
    gs = fig.add_gridspec(3, 5, height_ratios=[1.0, 1.25, 1.25])
    for k, (target, fr) in enumerate(_strip_frames(ds, tex)):
        ax = fig.add_subplot(gs[0, k])
        ax.imshow(fr.load(), cmap="gray", vmin=0, vmax=1)
        ax.set_title(f"d = {fr.attributes['range_mm']:.0f} mm", fontsize=8)
        ax.axis("off")
    R = e["range_mm"]
    ax = fig.add_subplot(gs[1, :2])
    ax.plot(R, e["iqm"] / np.nanmax(e["iqm"]), "o-", ms=2.5, lw=1, label=f"Mitsuba ({e['iqm_source']})"
            if cfg["renderer"] == "mitsuba" else "reference")
    if e.get("iqm_debiased") is not None and e["iqm_source"] == "debiased":
        ax.plot(R, e["iqm_raw"] / np.nanmax(e["iqm"]), ".", ms=2, color="0.6", label="Mitsuba (raw)")
    if ref is not None:
        ax.plot(ref["range_mm"], ref["iqm"] / np.nanmax(ref["iqm"]), "-", color="k", lw=1, label="reference")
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
    ev = (R >= cfg["eval_range_mm"][0]) & np.isfinite(e["vtc_theory"])
    top = e["vtc_theory"][ev].max()
    ax.set_ylim(-0.4 * top, 2.0 * top)  # the evaluation range; theory diverges towards R0 off the top
    ax.axvspan(cfg["eval_range_mm"][0], R.min() - 5, color="0.9", zorder=0)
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
    top = e["tvtc_theory"][ev].max()
    ax.set_ylim(-1.5 * top, 2.5 * top)
    ax.axvspan(cfg["eval_range_mm"][0], R.min() - 5, color="0.9", zorder=0)
    ax.set_xlabel("distance (mm)")
    ax.set_ylabel("TVTC (1/s^2)")
    ax.set_title("(d) TVTC", fontsize=9)
    ax.legend(fontsize=7, ncol=4)
    ax.invert_xaxis()
    m = e["metrics"]
    fig.suptitle(f"{tex}: median |VTC ratio - 1| = {_fmt(m['vtc_ratio_median_abs_err'], True)}, valid (+-20 %) "
                 f"{_fmt(m['vtc_valid_range_mm'])} mm, TVTC sign agreement {_fmt(m['tvtc_sign_agreement'], True)}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=62)
    plt.close(fig)


def summary_rows(analysis, reference=None):
    rows = []
    for tex, e in analysis["textures"].items():
        m = e["metrics"]
        r = reference["textures"][tex]["metrics"] if reference is not None and tex in reference["textures"] else None
        rows.append((tex, m, r))
    return rows


def _table(rows, ref_present):
    head = ["texture", "beta", "median ratio", "median err", "p90 err", "valid range (mm)", "corr",
            "TVTC sign", "TVTC median rel err", "hypothesis ratio"]
    if ref_present:
        head += ["reference: median ratio", "reference: median err", "reference: valid range (mm)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for tex, m, r in rows:
        cells = [tex, _fmt(m["beta"]), _fmt(m["vtc_ratio_median"]), _fmt(m["vtc_ratio_median_abs_err"], True),
                 _fmt(m["vtc_ratio_p90_abs_err"], True), _fmt(m["vtc_valid_range_mm"]), _fmt(m["vtc_correlation"]),
                 _fmt(m["tvtc_sign_agreement"], True), _fmt(m["tvtc_median_rel_err"], True),
                 _fmt(m.get("hypothesis_ratio_median"))]
        if ref_present:
            cells += [_fmt(r["vtc_ratio_median"]) if r else "n/a", _fmt(r["vtc_ratio_median_abs_err"], True) if r else "n/a",
                      _fmt(r["vtc_valid_range_mm"]) if r else "n/a"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_report(dataset_dir, out_dir, *, reference_dir=None, command=None, extra_sections=(), extra_metrics=None):
    """Write figures, ``summary.md``, ``index.html`` and ``metrics.json`` into ``out_dir``."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    a = load_analysis(dataset_dir)
    ref = load_analysis(reference_dir) if reference_dir else None
    ds = open_dataset(dataset_dir)
    cfg = a["config"]
    figs = {}
    for tex, e in a["textures"].items():
        png = out / "figures" / f"{Path(tex).stem}.png"
        _figure(tex, e, ref["textures"].get(tex) if ref else None, ds, png, cfg)
        figs[tex] = png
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
        f"`{cfg['method']}` estimator (the paper's causal 6th-order fit); `{cfg['alt_method']}` alongside. Metrics over "
        f"{ev[0]:.0f}-{ev[1]:.0f} mm; ratio = VTC measured / VTC theory, err = abs(ratio - 1); valid range: the longest run of frames "
        f"with |ratio - 1| <= {cfg['valid_tol']:.0%}; hypothesis ratio: (2 - beta) - (beta - 1)(R - R0)/R0, the "
        "spectral-slope prediction of the ratio (median over the same frames).",
    ]
    alt = cfg.get("alt_method")
    if alt:
        alt_lines = [f"The same cues from the alternative estimator `{alt}` (Mitsuba series; reference beside):", "",
                     "| texture | median ratio | median err | valid range (mm) | reference: median ratio | "
                     "reference: median err | reference: valid range (mm) |", "|---|---:|---:|---:|---:|---:|---:|"]
        for tex, e in a["textures"].items():
            m = e["estimators"][alt]["metrics"]
            r = ref["textures"][tex]["estimators"][alt]["metrics"] if ref and tex in ref["textures"] else None
            alt_lines.append(f"| {tex} | {_fmt(m['vtc_ratio_median'])} | {_fmt(m['vtc_ratio_median_abs_err'], True)} | "
                             f"{_fmt(m['vtc_valid_range_mm'])} | " + (" | ".join([_fmt(r["vtc_ratio_median"]),
                             _fmt(r["vtc_ratio_median_abs_err"], True), _fmt(r["vtc_valid_range_mm"])]) if r else
                             "n/a | n/a | n/a") + " |")
        extra_sections = [(f"Alternative estimator ({alt})", alt_lines)] + list(extra_sections)
    md = ["# VTC / TVTC from the IQM: measured against theory", ""] + intro + [""] + _table(rows, ref is not None)
    for title, body in extra_sections:
        md += ["", f"## {title}", ""] + list(body)
    md += ["", "## Figures", ""] + [f"![{t}](figures/{p.name})" for t, p in figs.items()]
    (out / "summary.md").write_text("\n".join(md) + "\n")

    def img_tag(p):
        data = base64.b64encode(p.read_bytes()).decode()
        return f'<img alt="{html.escape(p.stem)}" src="data:image/png;base64,{data}" style="max-width:100%">'

    body = "\n".join(html.escape(line) for line in intro)
    table = _md_table_to_html(_table(rows, ref is not None))
    sections = "".join(f"<h2>{html.escape(t)}</h2>{_md_block_to_html(b)}" for t, b in extra_sections)
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>vtcsuite report</title>"
            "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;"
            "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}</style></head><body>"
            f"<h1>VTC / TVTC from the IQM: measured against theory</h1><p>{body}</p>{table}{sections}"
            + "".join(f"<h2>{html.escape(t)}</h2>{img_tag(p)}" for t, p in figs.items()) + "</body></html>")
    (out / "index.html").write_text(page)
    metrics = {"config": {**cfg, "made_by": made_by, "dataset": str(dataset_dir),
                          "reference_dataset": str(reference_dir) if reference_dir else None},
               "textures": {t: {k: m.get(k) for k in METRIC_KEYS} for t, m, _ in rows}}
    if ref is not None:
        metrics["reference"] = {t: {k: r.get(k) for k in METRIC_KEYS} for t, _, r in rows if r}
    if extra_metrics:
        metrics.update(extra_metrics)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True) + "\n")
    return out


def _md_table_to_html(lines):
    rows = [l.strip().strip("|").split("|") for l in lines if not set(l.replace("|", "").strip()) <= {"-"}]
    head, *rest = rows
    h = "".join(f"<th>{html.escape(c.strip())}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>" for r in rest)
    return f"<table><tr>{h}</tr>{b}</table>"


def _md_block_to_html(lines):
    out, table = [], []
    for line in list(lines) + [""]:
        if line.startswith("|"):
            table.append(line)
            continue
        if table:
            out.append(_md_table_to_html(table))
            table = []
        if line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    return "".join(out)
