"""The time-to-collision experiments (Meyer, Figs. 3-9): figures and ``metrics.json``.

``vtcsuite ttc-report --out reports/ttc`` renders (resumably, into ``--data``) and analyses the
three sequences of ``scenes/`` and the multiresolution study, and writes:

- ``poster.png``: TTC at the image centre and at a fixed point of the slanted wall (Figs. 4-5);
- ``nasa.png``: the saw-tooth TTC of an axial approach with uneven steps (Figs. 6-7);
- ``van.png``: relative velocity through zero, TTC through infinity (Figs. 8-9), with 1/TTC;
- ``multiresolution.png``: a1(t) for 1, 2 and 3 pyramid levels against truth (Fig. 3);
- ``metrics.json``: per experiment and method ``median_rel_err``, ``settled_after_frames`` (and
  the same against the smoothed truth), per level the a1 error; ``summary.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vtcsuite.analysis.ttc_pipeline import METHODS, TTC_CAP_S, analyze_sequence
from vtcsuite.render.sequence import render_sequence
from vtcsuite.reporting import (ALL, Column, FigureRef, KeyResult, Report, ReportDefinition, ReportSection, Table, fmt,
                                new_figure, save_figure, write_metrics, write_report)
from vtcsuite.scenes.sequence import load_sequence_spec

__all__ = ["DEFINITION", "EXPERIMENTS", "key_result_line", "methods_table", "run_experiment", "ttc_summary", "write_ttc_report"]

EXPERIMENTS = ("ttc_poster", "ttc_nasa", "ttc_van")
STYLE = {"affine_kalman": ("tab:blue", "-"), "affine_raw": ("tab:orange", ":"), "two_over_div": ("tab:green", "--"),
         "direct_horn": ("tab:red", "-.")}


#: The poster-like sequence rendered by Mitsuba too (pinhole ``perspective`` sensor).
MITSUBA_POSTER = {("render", "renderer"): "mitsuba", ("render", "spp"): 64}


def run_experiment(name, data_dir, *, progress=False, overrides=None, label=None):
    spec = load_sequence_spec(name)
    if overrides:
        spec = spec.with_overrides(overrides)
    d = Path(data_dir) / (label or name)
    render_sequence(spec, d, progress=progress)
    return analyze_sequence(d)


def _plot_methods(ax, r, truth_key="ttc_true_centre_s", clip=None):
    t = r["t_mid_s"]
    ax.plot(t, r[truth_key], "k-", lw=2, label="truth")
    for m in METHODS:
        c, ls = STYLE[m]
        y = np.asarray(r["ttc_centre_s"][m], float)
        if clip is not None:
            y = np.where(np.abs(y) > clip, np.nan, y)
        ax.plot(t, y, ls, color=c, lw=1.3, label=m)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("TTC at the image centre (s)")
    ax.grid(alpha=0.3)


def _pct(v):
    return fmt(v, True, pct_digits=1)


def _frames(v):
    return "never" if v is None else str(v)


FIGURES = ("poster", "nasa", "van", "multiresolution")


def methods_table(experiments) -> Table:
    """One row per experiment and method of ``metrics["experiments"]``."""
    rows = [{"experiment": n, "method": m, **e[m]} for n, e in experiments.items() for m in METHODS if m in e]
    return Table([Column("experiment", align="left"), Column("method", align="left"),
                  Column("median rel err", key="median_rel_err", fmt=_pct),
                  Column("settled after (pairs)", key="settled_after_frames", fmt=_frames),
                  Column("median over all pairs", key="median_rel_err_all", fmt=_pct),
                  Column("vs smoothed truth", key="median_rel_err_vs_smoothed", fmt=_pct),
                  Column("settled (smoothed)", key="settled_after_frames_vs_smoothed", fmt=_frames)], rows)


def _settle_tol(metrics, name) -> float:
    tol = metrics["config"]["settle_tol"]
    return tol.get(f"ttc_{name}", tol.get("ttc_poster"))


def key_result_line(metrics) -> KeyResult:
    """One bullet for another report (the paper's): the Kalman-filtered affine TTC's median error per
    experiment against each experiment's settle tolerance."""
    exps = metrics["experiments"]
    parts, within = [], 0
    for name, e in exps.items():
        m = e["affine_kalman"]
        ok = m["median_rel_err"] is not None and m["median_rel_err"] <= _settle_tol(metrics, name)
        within += ok
        parts.append(f"{name} {_pct(m['median_rel_err'])}")
    return KeyResult("time to collision from the affine flow with the Kalman filter (Meyer): median relative error "
                     + ", ".join(parts) + " (after settling)",
                     f"within the settle tolerance on {within} of {len(exps)}")


def _key_methods(result, ctx) -> list:
    out = []
    for name, e in result.items():
        if name == "poster_mitsuba":
            continue
        tol = _settle_tol(ctx, name)
        best = min((m for m in METHODS if m in e and e[m]["median_rel_err"] is not None),
                   key=lambda m: e[m]["median_rel_err"], default="affine_kalman")
        k = e["affine_kalman"]
        err = k["median_rel_err"]
        out.append(KeyResult(
            f"{name}: affine_kalman median rel err {_pct(err)}, settled after "
            f"{_frames(k['settled_after_frames'])} pairs; best method {best} {_pct(e[best]['median_rel_err'])}",
            "n/a (no finite pair)" if err is None else
            "within tolerance" if err <= tol else f"above the {100 * tol:g} % tolerance"))
    mi = result.get("poster_mitsuba")
    if mi is not None:
        k = mi["affine_kalman"]
        err = k["median_rel_err"]
        out.append(KeyResult(f"the poster sequence rendered by Mitsuba ({MITSUBA_POSTER[('render', 'spp')]} spp): "
                             f"affine_kalman median rel err {_pct(err)} (reference renderer "
                             f"{_pct(result['poster']['affine_kalman']['median_rel_err'])})",
                             "n/a (no finite pair)" if err is None else
                             "within tolerance" if err <= _settle_tol(ctx, "poster") else "above tolerance"))
    return out


def _key_multires(result, ctx) -> list:
    lv = sorted(result, key=int)
    lo, hi = result[lv[0]], result[lv[-1]]
    return [KeyResult(f"multiresolution a1 on the poster sequence: median error {_pct(lo['a1_median_rel_err'])} with "
                      f"{lv[0]} level, {_pct(hi['a1_median_rel_err'])} with {lv[-1]} levels",
                      "pyramid needed" if hi["a1_median_rel_err"] < lo["a1_median_rel_err"] else "no gain")]


def _methods_format(result, ctx) -> list:
    fp = result["poster"]["fixed_point_affine_kalman"]
    return [methods_table(result),
            (f"Fixed point of the poster wall (affine_kalman, Eq. 6 with the recovered Z_X, Z_Y): median rel err "
             f"{_pct(fp['median_rel_err'])}.")]


def _multires_format(result, ctx) -> list:
    return ["Multiresolution (a1 on the poster-like sequence): " +
            ", ".join(f"{L} level(s): median {100 * v['a1_median_rel_err']:.1f} %, max {100 * v['a1_max_rel_err']:.1f} %"
                      for L, v in result.items()) + ".", FigureRef("multiresolution.png", "multiresolution")]


def _figure_section(name, title):
    return ReportSection(key=f"figure_{name}", title=title, compute=lambda inputs, ctx, results: None,
                         format=lambda r, ctx: [FigureRef(f"{name}.png", name)], metrics=None,
                         figures=lambda r, ctx, out, _n=name: FIGURE_WRITERS[_n](ctx["runs"], out))


class _MetricsContext(dict):
    """The context the sections read: ``config`` (as in metrics.json) and ``runs`` (the analyses)."""

    __getattr__ = dict.__getitem__


def _compute_methods(inputs, ctx, results) -> dict:
    res, res_mi = inputs["runs"], inputs["poster_mitsuba"]
    exps = {n.replace("ttc_", ""): {m: r["metrics"][m] for m in METHODS} for n, r in res.items()}
    exps["poster"]["fixed_point_affine_kalman"] = res["ttc_poster"]["metrics_point"]["affine_kalman"]
    exps["poster_mitsuba"] = {m: res_mi["metrics"][m] for m in METHODS}
    return exps


def _compute_multires(inputs, ctx, results) -> dict:
    ml = {}
    for L, rr in inputs["levels"].items():
        err = np.abs(rr["a_raw"][:, 0] / rr["a_true"][:, 0] - 1)
        ml[str(L)] = {"a1_median_rel_err": float(np.median(err)), "a1_max_rel_err": float(np.max(err))}
    return ml


#: The TTC report, one declaration per section.
DEFINITION = ReportDefinition(
    name="ttc", title="Time-to-collision from first-order models of the motion field",
    summary_figure="poster.png", summary_alt="TTC at the image centre of the poster-like sequence, every method",
    sections=(
        ReportSection(key="experiments", title="Median errors per experiment and method", compute=_compute_methods,
                      format=_methods_format, metrics=ALL, key_results=_key_methods),
        ReportSection(key="multiresolution", title="Multiresolution estimate of a1 (Fig. 3)", compute=_compute_multires,
                      format=_multires_format, metrics=ALL, key_results=_key_multires,
                      figures=lambda r, ctx, out: _fig_multires(ctx["runs"], ctx["levels"], out)),
        _figure_section("poster", "Poster-like sequence (Figs. 4-5)"),
        _figure_section("nasa", "NASA-like sequence (Figs. 6-7)"),
        _figure_section("van", "Van-like sequence (Figs. 8-9)"),
    ),
    order=("figure_poster", "figure_nasa", "figure_van", "multiresolution", "experiments"),
    key_order=("experiments", "multiresolution"),
)


def ttc_summary(metrics, results=None) -> Report:
    """The report (``summary.md`` / ``index.html``) of the TTC ``metrics`` (as in ``metrics.json``)."""
    results = results or {"experiments": metrics["experiments"], "multiresolution": metrics["multiresolution"],
                          **{s.key: None for s in DEFINITION.sections if s.key.startswith("figure_")}}
    c = metrics["config"]
    intro = [
        (f"Made by `{c['made_by']}`. Reference renderer (exact pinhole, {c['supersample']}x{c['supersample']} samples "
         "per pixel); poster_mitsuba: the same poster-like sequence rendered by Mitsuba (perspective sensor, "
         f"{c['mitsuba_spp']} spp); TTC at the image centre; median relative error after the method has settled (its "
         f"error stays within {100 * c['settle_tol']['ttc_poster']:.0f} % to the end; 'never' if it does not, then "
         f"over all pairs). Pairs with |true TTC| > {c['ttc_cap_s']:g} s are left out (van).")]
    return DEFINITION.report(results, _MetricsContext(metrics["config"], config=metrics["config"]), intro=intro)


def _fig_poster(res, out):
    r = res["ttc_poster"]
    fig = new_figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    _plot_methods(axes[0], r, clip=20)
    axes[0].set_ylim(0, 4)
    axes[0].legend(fontsize=7)
    axes[0].set_title("(a) poster-like: TTC at the image centre", fontsize=9)
    axes[1].plot(r["t_mid_s"], r["ttc_true_point_s"], "k-", lw=2, label="truth")
    axes[1].plot(r["t_mid_s"], r["ttc_point_affine_kalman_s"], "-", color="tab:blue", label="affine_kalman (Eq. 6)")
    axes[1].set_ylim(0, 4)
    axes[1].set_title("(b) TTC of a fixed point of the wall, projected into each frame", fontsize=9)
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=7)
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "poster.png", dpi=80)


def _fig_nasa(res, out):
    r = res["ttc_nasa"]
    fig = new_figure(figsize=(8, 4))
    ax = fig.subplots()
    _plot_methods(ax, r)
    ax.plot(r["t_mid_s"], r["ttc_true_centre_smoothed_s"], "k:", lw=1.5, label="truth, smoothed over the step pattern")
    ax.legend(fontsize=7)
    ax.set_title("NASA-like: axial approach, every fourth step shorter (saw-tooth TTC)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "nasa.png", dpi=80)


def _fig_van(res, out):
    r = res["ttc_van"]
    fig = new_figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    _plot_methods(axes[0], r, clip=TTC_CAP_S)
    axes[0].set_ylim(-40, 40)
    axes[0].legend(fontsize=7)
    axes[0].set_title(f"(a) van-like: TTC (|TTC| > {TTC_CAP_S:g} s not drawn)", fontsize=9)
    t = r["t_mid_s"]
    with np.errstate(divide="ignore"):
        axes[1].plot(t, 1 / r["ttc_true_centre_s"], "k-", lw=2, label="truth")
        for m in METHODS:
            c, ls = STYLE[m]
            axes[1].plot(t, 1 / np.asarray(r["ttc_centre_s"][m], float), ls, color=c, label=m)
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("1 / TTC (1/s)")
    axes[1].set_title("(b) 1/TTC passes through zero where the TTC is infinite", fontsize=9)
    axes[1].grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "van.png", dpi=80)


FIGURE_WRITERS = {"poster": _fig_poster, "nasa": _fig_nasa, "van": _fig_van}


def _fig_multires(res, levels, out):
    """Fig. 3: a1(t) for 1, 2 and 3 pyramid levels against truth."""
    fig = new_figure(figsize=(8, 4))
    ax = fig.subplots()
    r3 = res["ttc_poster"]
    dt = float(r3["spec"].motion.dt_s)
    ax.plot(r3["t_mid_s"], r3["a_true"][:, 0] * dt, "k-", lw=2, label="truth (first order)")
    for (L, rr), c in zip(levels.items(), ("tab:red", "tab:orange", "tab:blue")):
        err = np.abs(rr["a_raw"][:, 0] / rr["a_true"][:, 0] - 1)
        ax.plot(rr["t_mid_s"], rr["a_raw"][:, 0] * dt, "o-", ms=3, color=c, label=f"{L} level{'s' if L > 1 else ''}: "
                f"median err {100 * float(np.median(err)):.1f} %")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("a1 (px per frame)")
    ax.set_title("Multiresolution estimate of a1 on the poster-like sequence (3-10 px per frame)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "multiresolution.png", dpi=80)


#: the pyramid depths of the multiresolution study
LEVELS = (1, 2, 3)


def write_ttc_report(out_dir, *, data_dir="out/ttc", progress=False):
    """Render and analyse the TTC experiments; write the figures, ``summary.md``, ``index.html``,
    ``metrics.json`` and ``report.json`` into ``out_dir``. Returns ``(out_dir, metrics)``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = {name: run_experiment(name, data_dir, progress=progress) for name in EXPERIMENTS}
    res_mi = run_experiment("ttc_poster", data_dir, progress=progress, overrides=MITSUBA_POSTER,
                            label="ttc_poster_mitsuba")
    poster = res["ttc_poster"]
    d = Path(data_dir) / "ttc_poster"
    levels = {L: poster if L == poster["spec"].analysis.levels else analyze_sequence(d, levels=L) for L in LEVELS}
    # the command that regenerates the folder; where the sequences are rendered does not change a number
    made_by = f"vtcsuite ttc-report --out {out_dir}"
    config = {"made_by": made_by, "specs": {n: f"scenes/{n}.toml" for n in EXPERIMENTS},
              "supersample": int(poster["spec"].render.supersample), "mitsuba_spp": MITSUBA_POSTER[("render", "spp")],
              "ttc_cap_s": TTC_CAP_S,
              "settle_tol": {n: float(res[n]["spec"].analysis.settle_tol) for n in EXPERIMENTS},
              "kalman": {n: {"kalman_q": float(res[n]["spec"].analysis.kalman_q),
                             "kalman_r": float(res[n]["spec"].analysis.kalman_r)} for n in EXPERIMENTS}}
    ctx = _MetricsContext(config, config=config, runs=res, levels=levels)
    results = DEFINITION.compute({"runs": res, "poster_mitsuba": res_mi, "levels": levels}, ctx, out_dir=out)
    metrics = {"config": config, **DEFINITION.metrics(results)}
    report = ttc_summary(metrics, results)
    write_report(DEFINITION, report, out, command=made_by)
    write_metrics(out / "metrics.json", metrics)
    return out, metrics
