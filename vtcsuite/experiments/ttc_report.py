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

from vtcsuite.analysis.ttc_pipeline import METHODS, analyze_sequence
from vtcsuite.render.sequence import render_sequence
from vtcsuite.reporting import Column, FigureRef, Report, Table, fmt, new_figure, save_figure, write_metrics
from vtcsuite.scenes.sequence import load_sequence_spec

__all__ = ["EXPERIMENTS", "methods_table", "run_experiment", "ttc_summary", "write_ttc_report"]

EXPERIMENTS = ("ttc_poster", "ttc_nasa", "ttc_van")
STYLE = {"affine_kalman": ("tab:blue", "-"), "affine_raw": ("tab:orange", ":"), "two_over_div": ("tab:green", "--"),
         "direct_horn": ("tab:red", "-.")}


#: The poster-like sequence rendered by Mitsuba too (pinhole ``perspective`` sensor, 64 spp).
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


def ttc_summary(metrics) -> Report:
    """The report (``summary.md`` / ``index.html``) of the TTC ``metrics`` (as in ``metrics.json``)."""
    fp = metrics["experiments"]["poster"]["fixed_point_affine_kalman"]
    intro = [
        (f"Made by `{metrics['config']['made_by']}`. Reference renderer (exact pinhole, 3x3 samples per pixel); "
        "poster_mitsuba: the same poster-like sequence rendered by Mitsuba (perspective sensor, 64 spp); "
        "TTC at the image centre; median relative error after the method has settled (its error stays within "
        f"{100 * metrics['config']['settle_tol']['ttc_poster']:.0f} % to the end; 'never' if it does not, then over "
        "all pairs). Pairs with |true TTC| > 60 s are left out (van)."),
        methods_table(metrics["experiments"]),
        (f"Fixed point of the poster wall (affine_kalman, Eq. 6 with the recovered Z_X, Z_Y): median rel err "
         f"{_pct(fp['median_rel_err'])}."),
        "",
        "Multiresolution (a1 on the poster-like sequence): " +
        ", ".join(f"{L} level(s): median {100 * v['a1_median_rel_err']:.1f} %, max {100 * v['a1_max_rel_err']:.1f} %"
                  for L, v in metrics['multiresolution'].items()) + ".",
        *[FigureRef(f"{name}.png", name) for name in FIGURES],
    ]
    return Report("Time-to-collision from first-order models of the motion field", intro=intro)


def write_ttc_report(out_dir, *, data_dir="out/ttc", progress=False):
    """Render and analyse the TTC experiments; write the figures, ``summary.md``, ``index.html`` and
    ``metrics.json`` into ``out_dir``. Returns ``(out_dir, lines)``: ``lines`` is ``summary.md``, one
    string per line (images relative to ``out_dir``), for embedding in another report."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = {name: run_experiment(name, data_dir, progress=progress) for name in EXPERIMENTS}
    res_mi = run_experiment("ttc_poster", data_dir, progress=progress, overrides=MITSUBA_POSTER,
                            label="ttc_poster_mitsuba")
    metrics = {"config": {"made_by": f"vtcsuite ttc-report --out {out_dir} --data {data_dir}",
                          "specs": {n: f"scenes/{n}.toml" for n in EXPERIMENTS},
                          "settle_tol": {n: res[n]["spec"].data["analysis"]["settle_tol"] for n in EXPERIMENTS},
                          "kalman": {n: {k: res[n]["spec"].data["analysis"][k] for k in ("kalman_q", "kalman_r")}
                                     for n in EXPERIMENTS}},
               "experiments": {}}
    for n, r in res.items():
        metrics["experiments"][n.replace("ttc_", "")] = {m: r["metrics"][m] for m in METHODS}
    metrics["experiments"]["poster"]["fixed_point_affine_kalman"] = res["ttc_poster"]["metrics_point"]["affine_kalman"]
    metrics["experiments"]["poster_mitsuba"] = {m: res_mi["metrics"][m] for m in METHODS}

    # Poster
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

    # NASA
    r = res["ttc_nasa"]
    fig = new_figure(figsize=(8, 4))
    ax = fig.subplots()
    _plot_methods(ax, r)
    ax.plot(r["t_mid_s"], r["ttc_true_centre_smoothed_s"], "k:", lw=1.5, label="truth, smoothed over the step pattern")
    ax.legend(fontsize=7)
    ax.set_title("NASA-like: axial approach, every fourth step shorter (saw-tooth TTC)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "nasa.png", dpi=80)

    # Van
    r = res["ttc_van"]
    fig = new_figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    _plot_methods(axes[0], r, clip=60)
    axes[0].set_ylim(-40, 40)
    axes[0].legend(fontsize=7)
    axes[0].set_title("(a) van-like: TTC (|TTC| > 60 s not drawn)", fontsize=9)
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

    # Multiresolution study (Fig. 3)
    d = Path(data_dir) / "ttc_poster"
    fig = new_figure(figsize=(8, 4))
    ax = fig.subplots()
    r3 = res["ttc_poster"]
    dt = r3["spec"].data["motion"]["dt_s"]
    ax.plot(r3["t_mid_s"], r3["a_true"][:, 0] * dt, "k-", lw=2, label="truth (first order)")
    ml = {}
    for L, c in ((1, "tab:red"), (2, "tab:orange"), (3, "tab:blue")):
        rr = r3 if L == r3["spec"].data["analysis"]["levels"] else analyze_sequence(d, levels=L)
        a1 = rr["a_raw"][:, 0] * dt
        err = np.abs(rr["a_raw"][:, 0] / rr["a_true"][:, 0] - 1)
        ml[str(L)] = {"a1_median_rel_err": float(np.median(err)), "a1_max_rel_err": float(np.max(err))}
        ax.plot(rr["t_mid_s"], a1, "o-", ms=3, color=c, label=f"{L} level{'s' if L > 1 else ''}: median err "
                f"{100 * ml[str(L)]['a1_median_rel_err']:.1f} %")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("a1 (px per frame)")
    ax.set_title("Multiresolution estimate of a1 on the poster-like sequence (3-10 px per frame)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "multiresolution.png", dpi=80)
    metrics["multiresolution"] = ml

    report = ttc_summary(metrics)
    report.write(out)
    write_metrics(out / "metrics.json", metrics)
    return out, report.markdown().rstrip("\n").split("\n")
