"""The band-limited spectral predictor as a section of the main job's report.

For every texture of the reference dataset's analysis: the IQM predicted along the path from the
texture's measured power spectrum (:mod:`vtcsuite.analysis.spectral`: bilinear texels, magnification,
disc blur, pixel box, the IQM offsets, the Gaussian ``E|D| = sqrt(2/pi) rms(D)``), at the dataset's
own distances and camera; the predicted and measured exponent (slope of ln IQM on ln blur radius
over the analysis' evaluation range), the predicted and measured median ratio, and whether the
predictor explains the texture (``|predicted - measured exponent| <= EXPLAIN_TOL``).

A section of the main job's report (:data:`SECTION`; :func:`figures` writes ``figures/predictor.png``)
and a section of every defocus report (:mod:`vtcsuite.experiments.defocus_report`). ``ctx`` is read
by duck typing: ``ctx.reference`` (the spec of the analysed dataset) only. The renderer model is the
analysed dataset's own (:func:`model_for`): the reference renderer's current kernel, or the thin lens
for Mitsuba.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vtcsuite.analysis.spectral import fit_exponent, predict_path, texture_spectrum
from vtcsuite.reporting import Column, FigureRef, KeyResult, ReportSection, Table, fmt, new_figure, save_figure
from vtcsuite.scenes.textures import TEXTURES, load_texture

__all__ = ["EXPLAIN_TOL", "FIGURE", "KEY", "SECTION", "TITLE", "compute", "figures", "format", "key_results", "metrics",
           "needs"]

KEY = "predictor"
TITLE = "Band-limited spectral predictor of the IQM"
#: The predictor explains a texture when its exponent is within this of the measured one.
EXPLAIN_TOL = 0.1
FIGURE = "figures/predictor.png"
#: The renderer model the main job's prediction uses: the reference dataset's own (see analysis.spectral).
MODEL = "reference"


def model_for(renderer: str, method: str | None = None) -> str:
    """The predictor's model of a renderer (:data:`vtcsuite.analysis.spectral.SPECTRAL_MODELS`): the
    reference renderer's kernel of the recorded ``method`` (``"reference/1"``: the first, per-cell kernel;
    otherwise the current one), or the thin lens (Mitsuba)."""
    if renderer != "reference":
        return "thin_lens"
    return "reference_v1" if method == "reference/1" else "reference"


def needs(ctx) -> list:
    """Nothing new: the experiment reads the reference dataset's analysis (label ``reference``)."""
    return []


def _family(name: str) -> str:
    return TEXTURES[name].family if name in TEXTURES else "file"


def compute(analyses, ctx, results, *, load=load_texture, label: str = "reference", model: str | None = None) -> dict:
    """Per texture of ``analyses[label]``: predicted and measured IQM curves, exponents and
    median ratios, and the verdict. ``load(name) -> tile`` (default: the texture library, files
    included) is a parameter so that tests can pass small tiles. With no evaluable frame (an empty
    evaluation range) the exponents are NaN and ``why`` says so: nothing falls back to other frames."""
    a = analyses[label]
    spec = ctx.reference
    cfg = a["config"]
    ev = cfg["eval_range_mm"]
    model = model or model_for(cfg["renderer"])
    cam = {"focal_length_px": spec.focal_length_px, "texel_mm": spec.texel["texel_mm"],
               "aperture_radius_mm": spec.aperture_radius_mm, "focus_distance_mm": spec.focus_distance_mm,
               "Lc": spec.iqm.Lc, "Lr": spec.iqm.Lr, "radiance": float(spec.target.radiance), "model": model}
    out = {}
    for tex, e in a["textures"].items():
        R = np.asarray(e["range_mm"], float)
        p = predict_path(texture_spectrum(load(tex)), R, e["range_rate_mm_s"], eval_range_mm=ev, **cam)
        sel = np.zeros(R.shape, bool) if ev is None else (R >= ev[0]) & (R <= ev[1])
        meas_exp = fit_exponent(e["blur_radius_px"], e["iqm"], sel)
        pred_exp = p["exponent_fit"] if ev is not None else float("nan")
        diff = pred_exp - meas_exp
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.asarray(e["iqm"], float) / p["iqm"] - 1
        out[tex] = {"family": _family(tex), "beta": e.get("beta"),
                    "exponent_predicted": pred_exp, "exponent_measured": meas_exp, "exponent_diff": diff,
                    "ratio_predicted_median": p["ratio_median"] if ev is not None else float("nan"),
                    "ratio_measured_median": e["metrics"].get("vtc_ratio_median"),
                    "iqm_rel_err_median": float(np.median(rel[sel])) if sel.any() else None,
                    "explained": bool(np.isfinite(diff) and abs(diff) <= EXPLAIN_TOL),
                    "range_mm": R.tolist(), "iqm_predicted": p["iqm"].tolist(),
                    "iqm_measured": np.asarray(e["iqm"], float).tolist(),
                    "exponent_local_predicted": p["exponent_local"].tolist()}
    return {"eval_range_mm": ev, "explain_tol": EXPLAIN_TOL, "model": model, "textures": out,
            "why": None if ev is not None else (cfg.get("na_reason") or "no frame of the path is evaluable")}


def metrics(result) -> dict:
    """The part for metrics.json: per texture the numbers, not the curves."""
    keep = ("family", "exponent_predicted", "exponent_measured", "exponent_diff", "ratio_predicted_median",
            "ratio_measured_median", "iqm_rel_err_median", "explained")
    return {"explain_tol": result["explain_tol"],
            "textures": {t: {k: r[k] for k in keep} for t, r in result["textures"].items()}}


def _num(v):
    return fmt(v, digits=2)


def _neg(v):
    return None if v is None else -v


def format(result, ctx) -> list:
    """The table shows the exponent as ``s`` of ``IQM ~ sigma^-s`` (minus the fitted slope, the
    convention of the exponent section: s = 1 is the paper's claim); metrics.json keeps the slopes."""
    rows = [{"texture": t, **r, "s_predicted": _neg(r["exponent_predicted"]), "s_measured": _neg(r["exponent_measured"]),
             "s_diff": _neg(r["exponent_diff"])} for t, r in result["textures"].items()]
    table = Table([Column("texture", align="left"), Column("family", align="left"), Column("beta", fmt=_num),
                   Column("s predicted", "s_predicted", _num),
                   Column("s measured", "s_measured", _num),
                   Column("difference", "s_diff", _num),
                   Column("median ratio predicted", "ratio_predicted_median", _num),
                   Column("median ratio measured", "ratio_measured_median", _num),
                   Column("IQM measured/predicted - 1 (median)", "iqm_rel_err_median", lambda v: fmt(v, True, pct_digits=1)),
                   Column("explained", fmt=lambda v: "yes" if v else "no")], rows)
    ev = result["eval_range_mm"]
    yes = [f"{t} ({_num(_neg(r['exponent_predicted']))} vs {_num(_neg(r['exponent_measured']))})"
           for t, r in result["textures"].items() if r["explained"]]
    no = [f"{t} ({_num(_neg(r['exponent_predicted']))} vs {_num(_neg(r['exponent_measured']))})"
          for t, r in result["textures"].items() if not r["explained"]]
    span = "the evaluation range" if ev is None else f"{ev[0]:.0f}-{ev[1]:.0f} mm"
    lines = [(f"The IQM of each texture predicted from its measured 2-D power spectrum alone (magnification, "
             f"bilinear texels, disc blur, pixel box, the IQM offsets, and the Gaussian E|D| = sqrt(2/pi) rms(D); "
             f"model {result.get('model', MODEL)!r}, that of the renderer measured), against "
             + ("the noise-free reference renderer" if result.get("model", MODEL) == "reference" else
                "the Mitsuba frames (debiased IQM where the frames have halves)")
             + f". s: minus the slope of ln IQM on ln blur radius over {span} "
             "(IQM ~ sigma^-s); the paper's claim is s = 1 (ratio 1), and the frame-by-frame ratio is the local s. The "
             f"predictor *explains* a texture when the exponents agree within {result['explain_tol']:g}."), "", table, "",
             (f"Explained ({len(yes)} of {len(yes) + len(no)}): {', '.join(yes) or 'none'}. "
             f"Not explained: {', '.join(no) or 'none'}. Where it fails, the Gaussian assumption (E|D| / rms(D) "
             "constant along the path) or stationarity (the window sees a part of the tile) does not hold."),
             "", FigureRef(FIGURE, "predicted against measured exponent per texture").to_markdown()]
    if result.get("why"):
        lines[:0] = [f"No exponent is fitted (n/a): {result['why']}.", ""]
    return lines


def figures(result, ctx, out_dir) -> list:
    """``figures/predictor.png``: predicted against measured exponent (identity line, +-tol band),
    and the IQM curves predicted (lines) against measured (points), normalised at the farthest frame."""
    fig = new_figure(figsize=(11, 4.8))
    ax, bx = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    tex = result["textures"]
    xs = [-r["exponent_measured"] for r in tex.values()]  # s of IQM ~ sigma^-s, as in the table
    ys = [-r["exponent_predicted"] for r in tex.values()]
    finite = [v for v in xs + ys if np.isfinite(v)] or [1.0]
    lo, hi = min(finite) - 0.3, max(finite) + 0.3
    tol = result["explain_tol"]
    ax.plot([lo, hi], [lo, hi], color="0.3", lw=1, label="identity")
    ax.fill_between([lo, hi], [lo - tol, hi - tol], [lo + tol, hi + tol], color="0.85", label=f"+-{tol:g}")
    ax.axvline(1.0, color="tab:green", lw=0.8, ls=":", label="paper's claim (s = 1)")
    for (name, r), x, y in zip(tex.items(), xs, ys):
        c = "tab:blue" if r["explained"] else "tab:red"
        ax.plot([x], [y], "o", color=c)
        ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("measured s (reference renderer)")
    ax.set_ylabel("predicted s (spectrum)")
    ax.set_title("s = -d ln IQM / d ln sigma, fitted over the evaluation range", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    import matplotlib  # deferred, as everywhere in the suite

    cmap = matplotlib.colormaps["tab20"]
    for i, (name, r) in enumerate(tex.items()):
        R = np.asarray(r["range_mm"])
        m, p = np.asarray(r["iqm_measured"]), np.asarray(r["iqm_predicted"])
        k = int(np.argmax(R))
        bx.plot(R, p / p[k], "-", color=cmap(i % 20), lw=1, label=name)
        bx.plot(R, m / m[k], ".", color=cmap(i % 20), ms=3)
    ev = result["eval_range_mm"]
    if ev is not None:
        bx.axvspan(ev[0], ev[1], color="0.93", zorder=0)
    bx.set_yscale("log")
    bx.set_xlabel("range R (mm)")
    bx.set_ylabel("IQM / IQM(farthest)")
    bx.set_title("predicted (lines) and measured (points)", fontsize=9)
    bx.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    path = Path(out_dir) / FIGURE
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return [path]


def key_results(result, ctx) -> list:
    """One bullet: how many textures the predictor explains (exponents within ``explain_tol``)."""
    tex = result["textures"]
    yes = [t for t, r in tex.items() if r["explained"]]
    no = [t for t, r in tex.items() if not r["explained"]]
    text = (f"band-limited spectral predictor (from each texture's power spectrum, before rendering): exponent "
            f"within {result['explain_tol']:g} of the measured one for {len(yes)} of {len(tex)} textures"
            + (f"; not for {', '.join(no)}" if no else ""))
    return [KeyResult(text, f"explains {len(yes)} of {len(tex)}")]


#: The section of the main job's report (:data:`vtcsuite.experiments.paper.DEFINITION`).
SECTION = ReportSection(key=KEY, title=TITLE, needs=needs, compute=compute, format=format, metrics=metrics,
                        figures=figures, key_results=key_results)
