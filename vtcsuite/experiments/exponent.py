"""The exponent of the IQM against the blur radius, per texture, with an interval from texture realisations.

For a power law ``IQM ~ sigma^-s`` the measured VTC is exactly ``s`` times the theoretical one
(:mod:`vtcsuite.analysis.exponent`), so ``s`` is the number the paper's claim is about: ``s = 1``
means the claim holds. One texture seen through one patch is one realisation: the camera's view
of another patch of the same texture gives another series and another ``s``. This experiment
renders the reference (noise-free) dataset again at ``N - 1`` texture offsets (``target.offset_mm``;
the base reference dataset is realisation 0) and reports per texture:

- ``s`` of the base reference dataset over the frames where the IQM-VTC link is expected (OLS, with its
  standard error; :func:`frames_used`);
- ``s`` over the ``N`` realisations: mean, standard deviation and a Student-t interval;
- the local exponent along the path (sliding window; the figure);
- the ratio a power law implies (``= s``) beside the frame-by-frame median ratio of the base
  dataset, and the spread of that median ratio over the same realisations.

An experiment of the main job (see :mod:`vtcsuite.experiments.paper`): :func:`needs`,
:func:`compute` (pure), :func:`format`, :func:`metrics`, and :func:`figures`, which writes the
figure into the report folder (``format`` does not know that folder).

Choice of ``N`` (:data:`N_REALISATIONS` = 5: the base dataset and 4 offsets). Measured at the quick
profile (192 px, 35 frames, reference renderer, the offsets of :func:`realisation_offsets_mm`, which
are a prefix of one sequence, so N = 2, 4, 6, 8 share their first realisations), on grass, brick and
noise_b100: the spread of ``s`` over realisations settles by N = 4 (standard deviation at N = 4, 6,
8: grass 0.098, 0.077, 0.083; brick 0.31, 0.27, 0.29; noise_b100 0.054, 0.057, 0.053), so the 95 %
half-width is the Student factor ``t(N-1) / sqrt(N)`` times a fixed spread: 9.0, 1.59, 1.24, 1.05,
0.84 standard deviations at N = 2, 4, 5, 6, 8 (measured half-widths at N = 2, 4, 6, 8: grass 0.42,
0.16, 0.08, 0.07; brick 1.79, 0.49, 0.28, 0.24; noise_b100 0.007 (two close values), 0.087, 0.060,
0.045). The steep part ends at N = 4; N = 5 is the largest that keeps the extra rendering
(4 x 12 textures x 35 frames = 1680 frames) within about 90 s at 20 reference frames/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vtcsuite.analysis.exponent import fit_exponent, local_exponent, realisation_interval
from vtcsuite.reporting import Column, FigureRef, KeyResult, ReportSection, Table, fmt, new_figure, save_figure
from vtcsuite.scenes.textures import TEXTURES, texture_size_texels

__all__ = ["FIGURE", "KEY", "N_REALISATIONS", "SECTION", "TITLE", "DatasetNeed", "ExponentConfig", "compute", "figures", "key_results",
           "format", "frames_used", "metrics", "needs", "realisation_labels", "realisation_offsets_mm"]

KEY = "exponent"
TITLE = "The exponent of the IQM against the blur radius, over texture realisations"
#: The figure, relative to the report folder (written by :func:`figures`).
FIGURE = "figures/exponent.png"
#: Realisations per texture, the base reference dataset included (see the module notes for the choice).
N_REALISATIONS = 5


@dataclass(frozen=True)
class ExponentConfig:
    """Named configuration of the experiment.

    ``n_realisations``: texture realisations, the base reference dataset included (its offset is
    realisation 0); ``level``: two-sided level of the interval; ``window``: frames of the local
    exponent's sliding window (odd); ``offset_span``: the offsets' centres spread over this
    fraction of the smallest non-periodic source image (a mirrored photograph beyond half its size
    would show the mirror image of a patch already seen).
    """

    n_realisations: int = N_REALISATIONS
    level: float = 0.95
    window: int = 5
    offset_span: float = 0.8


def _config(ctx) -> ExponentConfig:
    """The experiment's configuration: ``ctx.config.exponent`` where the main job's config has one."""
    return getattr(ctx.config, "exponent", None) or ExponentConfig()


class DatasetNeed(NamedTuple):
    """A dataset this experiment needs; the fields of :class:`vtcsuite.experiments.paper.Need` (this
    module cannot import that one: paper imports this module)."""

    label: str
    spec: object
    alt_method: str | None = None
    extra_methods: tuple = ()


# -- realisations -------------------------------------------------------------------------------------------
# R2 low-discrepancy sequence (Roberts 2018): successive points fill the square evenly, for any N.
_R2 = (0.7548776662466927, 0.5698402909980532)


def _image_mm(spec) -> float:
    """Side of the smallest non-periodic source image of the spec's textures, in mm."""
    texel = spec.texel["texel_mm"]
    sizes = []
    for tex in spec.textures:
        w, h = texture_size_texels(tex)
        d = TEXTURES.get(tex)
        if d is not None and d.period_texels is not None and d.period_texels < min(w, h):
            continue  # periodic content (weave, checker): every offset shows the same pattern
        sizes.append(min(w, h) * texel)
    if not sizes:  # only periodic textures: their tiles
        sizes = [min(texture_size_texels(t)) * texel for t in spec.textures]
    return float(min(sizes))


def realisation_offsets_mm(spec, n: int, *, span: float = 0.8) -> list[tuple[float, float]]:
    """``[dx, dy]`` in mm of realisations ``0 .. n-1`` (``target.offset_mm``; realisation 0 is the spec's own).

    The view centres of the realisations spread over ``span`` times the smallest non-periodic source
    image of the spec's textures (a centred square), by the R2 sequence, rounded to 0.1 mm.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"exponent: n_realisations must be an integer >= 1, got {n!r}")
    side = span * _image_mm(spec)
    base = [float(v) for v in (getattr(spec.target, "offset_mm", None) or (0.0, 0.0))]
    out = []
    for k in range(n):
        u = [(0.5 + k * a) % 1.0 - 0.5 for a in _R2]  # k = 0: (0, 0)
        out.append((round(base[0] + side * u[0], 1), round(base[1] + side * u[1], 1)))
    return out


def realisation_labels(n: int) -> list[str]:
    """Dataset labels of realisations ``0 .. n-1``: the base ``"reference"``, then ``"exponent_offset{k}"``."""
    return ["reference"] + [f"exponent_offset{k}" for k in range(1, n)]


def needs(ctx) -> list[DatasetNeed]:
    """The reference-renderer datasets (all textures) at realisation offsets ``1 .. N-1``."""
    c = _config(ctx)
    offsets = realisation_offsets_mm(ctx.reference, c.n_realisations, span=c.offset_span)
    return [DatasetNeed(label, ctx.reference.with_overrides({"target.offset_mm": list(off)}))
            for label, off in zip(realisation_labels(c.n_realisations)[1:], offsets[1:])]


# -- compute ------------------------------------------------------------------------------------------------
def frames_used(entry: dict, config: dict) -> np.ndarray:
    """Frames the exponent is fitted over: the analysis' per-frame ``link_expected`` flag where the
    texture entry has one, else the frames inside the analysis config's ``eval_range_mm`` (none when
    that is ``None``)."""
    R = np.asarray(entry["range_mm"], float)
    flag = entry.get("link_expected")
    if flag is not None:
        flag = np.asarray(flag, dtype=bool)
        if flag.shape != R.shape:
            raise ValueError(f"exponent: link_expected has {flag.size} frames, range_mm {R.size}")
        return flag
    ev = config.get("eval_range_mm")
    if ev is None:
        return np.zeros(R.shape, bool)
    return (R >= ev[0]) & (R <= ev[1])


def _band(rows: np.ndarray):
    """Per column: mean, min and max over the finite entries of ``rows`` (NaN where none), warning-free."""
    ok = np.isfinite(rows)
    cnt = ok.sum(axis=0)
    has = cnt > 0
    mean = np.full(rows.shape[1], np.nan)
    mean[has] = np.where(ok, rows, 0.0).sum(axis=0)[has] / cnt[has]
    lo = np.where(has, np.where(ok, rows, np.inf).min(axis=0), np.nan)
    hi = np.where(has, np.where(ok, rows, -np.inf).max(axis=0), np.nan)
    return mean, lo, hi


def _f(v):
    return None if v is None or not math.isfinite(v) else float(v)


def compute(analyses: dict[str, dict], ctx, results: dict[str, dict]) -> dict:
    """Per texture: ``s`` of the base reference dataset, ``s`` over the realisations (interval), the
    local exponent along the path, the implied ratio (``= s``) beside the median frame-by-frame ratio.

    Reads, for each realisation's analysis, ``range_mm``, ``blur_radius_px``, ``iqm``, the metrics'
    ``vtc_ratio_median`` and the frames of :func:`frames_used`. Realisations absent from ``analyses``
    are an error naming the label.
    """
    c = _config(ctx)
    labels = realisation_labels(c.n_realisations)
    missing = [lab for lab in labels if lab not in analyses]
    if missing:
        raise ValueError(f"exponent: the analyses lack the realisation datasets {', '.join(missing)}")
    offsets = realisation_offsets_mm(ctx.reference, c.n_realisations, span=c.offset_span)
    base = analyses["reference"]
    out_tex = {}
    for tex, e0 in base["textures"].items():
        s_vals, se_vals, n_frames, med, locs = [], [], [], [], []
        R = np.asarray(e0["range_mm"], float)
        for lab in labels:
            a = analyses[lab]
            e = a["textures"][tex]
            if not np.allclose(np.asarray(e["range_mm"], float), R):
                raise ValueError(f"exponent: dataset {lab!r}, texture {tex!r}: its distances differ from the base "
                                 "reference dataset's")
            sig, q = np.asarray(e["blur_radius_px"], float), np.asarray(e["iqm"], float)
            fit = fit_exponent(sig, q, mask=frames_used(e, a["config"]))
            s_vals.append(fit.s)
            se_vals.append(fit.stderr)
            n_frames.append(fit.n_frames)
            m = e["metrics"].get("vtc_ratio_median")
            med.append(np.nan if m is None else float(m))
            locs.append(local_exponent(sig, q, window=c.window))
        iv = realisation_interval(np.array(s_vals), c.level)
        iv_med = realisation_interval(np.array(med), c.level)
        mean, lo, hi = _band(np.array(locs))
        used = frames_used(e0, base["config"])
        fit_range = [float(R[used].min()), float(R[used].max())] if used.any() else None
        out_tex[tex] = {
            "beta": e0.get("beta"),
            "s_reference": _f(s_vals[0]), "s_reference_stderr": _f(se_vals[0]), "n_frames": int(n_frames[0]),
            "fit_range_mm": fit_range,
            "s_realisations": [_f(v) for v in s_vals],
            "s": {k: (_f(v) if isinstance(v, float) else v) for k, v in iv.as_dict().items()},
            "s_minus_1": _f(iv.mean - 1.0),
            "claim_within_interval": iv.contains(1.0),
            "implied_ratio": _f(iv.mean),
            "ratio_median_reference": _f(med[0]),
            "ratio_median_realisations": [_f(v) for v in med],
            "ratio_median": {k: (_f(v) if isinstance(v, float) else v) for k, v in iv_med.as_dict().items()},
            "local": {"range_mm": R.tolist(), "used": used.tolist(), "mean": mean.tolist(), "min": lo.tolist(),
                      "max": hi.tolist()},
        }
    return {"n_realisations": c.n_realisations, "level": c.level, "window": c.window,
            "offsets_mm": [list(o) for o in offsets], "labels": labels, "textures": out_tex}


def metrics(result: dict) -> dict:
    """The part of the result for ``metrics.json``: everything but the local-exponent arrays."""
    return {**{k: v for k, v in result.items() if k != "textures"},
            "textures": {t: {k: v for k, v in r.items() if k != "local"} for t, r in result["textures"].items()}}


# -- format -------------------------------------------------------------------------------------------------
def _num(v):
    return fmt(v, digits=3)


def _interval_cell(row) -> str:
    s = row["s"]
    if s["mean"] is None:
        return "n/a"
    if s["lo"] is None:
        return f"{s['mean']:.3f}"
    return f"{s['mean']:.3f} [{s['lo']:.3f}, {s['hi']:.3f}]"


def format(result: dict, ctx) -> list:
    """The section: a paragraph, the table per texture and the figure (written by :func:`figures`)."""
    n, lvl = result["n_realisations"], result["level"]
    rows = [{"texture": t, **r, "N": r["s"]["n"], "std s": r["s"]["std"], "std ratio": r["ratio_median"]["std"],
             "holds": "yes" if r["claim_within_interval"] else "no"} for t, r in result["textures"].items()]
    table = Table([Column("texture", align="left"), Column("beta", fmt=_num),
                   Column("s (reference)", "s_reference", _num),
                   Column(f"s over realisations [{100 * lvl:g} % interval]", _interval_cell),
                   Column("N", fmt=str), Column("std of s", "std s", _num),
                   Column("median ratio (reference)", "ratio_median_reference", _num),
                   Column("std of median ratio", "std ratio", _num),
                   Column("s - 1", "s_minus_1", lambda v: fmt(v, digits=3)),
                   Column("1 inside the interval", "holds", align="center")], rows)
    offs = ", ".join(f"[{o[0]:g}, {o[1]:g}]" for o in result["offsets_mm"])
    ranges = sorted({tuple(r["fit_range_mm"]) for r in result["textures"].values() if r["fit_range_mm"]})
    where = " and ".join(f"{lo:.0f}-{hi:.0f} mm" for lo, hi in ranges) or "no frame"
    return [(f"For a power law IQM ~ sigma^-s the measured VTC is exactly s times the theoretical one "
            "((dIQM/dt)/IQM = -s sigma'/sigma = s VTC), so s, fitted by least squares of log IQM on log sigma over "
            f"the frames where the analysis expects the IQM-VTC link (link_expected; here {where}), is the ratio the claim is about: s = 1 means the claim holds. "
            f"Reference renderer, {n} texture realisations (target.offset_mm = {offs} mm; the first is the base "
            f"dataset), {100 * lvl:g} % Student-t interval of the mean over them. The frame-by-frame median ratio "
            "is given beside, with its own spread over the same realisations."), "", table, "",
            (f"Local exponent (slope of log IQM against log sigma over {result['window']} frames) along the path: "
            "mean over the realisations, their range shaded; red: s and its interval; frames left out of the fit greyed."), "",
            FigureRef(FIGURE, "local exponent of the IQM against the blur radius, per texture")]


def figures(result: dict, ctx, out_dir) -> Path:
    """Write :data:`FIGURE` under the report folder ``out_dir``: the local exponent against distance,
    one small panel per texture (mean over realisations, their range, the fitted interval, s = 1)."""
    tex = list(result["textures"])
    ncol = 4
    nrow = max(1, math.ceil(len(tex) / ncol))
    fig = new_figure(figsize=(11, 2.3 * nrow + 0.6))
    for i, t in enumerate(tex):
        r = result["textures"][t]
        loc = r["local"]
        R = np.array(loc["range_mm"], float)
        mean, lo, hi = (np.array(loc[k], dtype=float) for k in ("mean", "min", "max"))
        ax = fig.add_subplot(nrow, ncol, i + 1)
        used = np.array(loc["used"], bool)
        if used.any():
            for a, b in ((R.min(), R[used].min()), (R[used].max(), R.max())):
                if b > a:
                    ax.axvspan(a, b, color="0.9", zorder=0)
        else:
            ax.axvspan(R.min(), R.max(), color="0.9", zorder=0)
        ax.fill_between(R, lo, hi, color="tab:blue", alpha=0.25, lw=0)
        ax.plot(R, mean, "-", color="tab:blue", lw=1.2)
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        s = r["s"]
        if s["lo"] is not None:
            ax.axhspan(s["lo"], s["hi"], color="tab:red", alpha=0.25, lw=0)
        if s["mean"] is not None:
            ax.axhline(s["mean"], color="tab:red", lw=0.9)
        ax.invert_xaxis()
        ax.set_title(f"{t}: s = {fmt(s['mean'], digits=2)}", fontsize=8)
        ax.tick_params(labelsize=7)
        if i % ncol == 0:
            ax.set_ylabel("local exponent s", fontsize=7)
        if i >= len(tex) - ncol:
            ax.set_xlabel("distance (mm)", fontsize=7)
    fig.suptitle(f"Local exponent of IQM ~ sigma^-s along the path (blue: mean and range over "
                 f"{result['n_realisations']} realisations; red: fitted s and its {100 * result['level']:g} % "
                 "interval; dotted: s = 1, the claim)", fontsize=9)
    fig.tight_layout()
    path = Path(out_dir) / FIGURE
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path, dpi=80)


def key_results(result: dict, ctx) -> list:
    """One bullet: for how many textures ``s = 1`` lies inside the interval over the realisations."""
    tex = result["textures"]
    inside = sorted(t for t, r in tex.items() if r["claim_within_interval"])
    s = [r["s"]["mean"] for r in tex.values() if r["s"]["mean"] is not None]
    text = (f"exponent s of IQM ~ sigma^-s (the measured VTC is s x theory; the claim is s = 1), {result['n_realisations']} "
            f"realisations, {100 * result['level']:g} % interval: s = 1 inside the interval for {len(inside)} of {len(tex)} "
            f"textures{' (' + ', '.join(inside) + ')' if inside else ''}; s spans {_num(min(s))} to {_num(max(s))}"
            if s else "exponent s: n/a for every texture")
    return [KeyResult(text, f"s = 1 for {len(inside)} of {len(tex)}")]


#: The section of the main job's report (:data:`vtcsuite.experiments.paper.DEFINITION`).
SECTION = ReportSection(key=KEY, title=TITLE, needs=needs, compute=compute, format=format, metrics=metrics,
                        figures=figures, key_results=key_results)
