"""The stereo study's figures, drawn from its results (and the first realisation's maps), never recomputing
a measurement: :func:`stereo_figures` writes :data:`FIGURES`; :func:`summary_figure` the report's one
summary figure. Figures are :class:`matplotlib.figure.Figure` objects (:func:`vtcsuite.reporting.new_figure`),
matplotlib imported only where a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vtcsuite.analysis.stereo_model import SEED_EXAMPLE, depth_sigma_mm, ground_depth_mm
from vtcsuite.reporting import new_figure, save_figure

__all__ = [
    "DPI",
    "FIGURES",
    "MATCHER_STYLE",
    "SUMMARY_FIGURE",
    "correlation_figure",
    "curves_figure",
    "example_figure",
    "histogram_figure",
    "range_noise_figure",
    "stereo_figures",
    "summary_figure",
]

DPI = 90
MATCHER_STYLE = {"sgbm": ("tab:blue", "o"), "bm": ("tab:green", "^"), "ssd": ("tab:orange", "s")}
HEIGHT_COLOURS = ("tab:purple", "tab:red", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
FIGURES = ("model_curves", "sigma_d_histogram", "example_pair", "error_correlation", "range_noise")


def _level_title(lv) -> str:
    return f"level {lv['level']}: {lv['rows_px']} x {lv['cols_px']} px"


def _style(m):
    return MATCHER_STYLE.get(m, ("tab:gray", "d"))


def curves_figure(path: Path, results: dict) -> Path:
    from matplotlib.lines import Line2D  # deferred, as every matplotlib import (see vtcsuite.reporting)

    levels = results["levels"]
    fig = new_figure(figsize=(5.6 * len(levels), 8.4), layout="constrained")
    axes = fig.subplots(2, len(levels), squeeze=False)
    floor = 1e-3
    for c, lv in enumerate(levels):
        cur = results["curves"].get(str(lv["level"]))
        ax_pd, ax_fa = axes[0, c], axes[1, c]
        if cur is None:
            continue
        D = np.asarray(cur["distance_mm"]) / 1000
        heights = cur["heights_mm"]
        hcol = {h: HEIGHT_COLOURS[i % len(HEIGHT_COLOURS)] for i, h in enumerate(heights)}
        styles = {}
        for name, src in cur["sources"].items():
            seed = name.startswith("seed")
            ls = "--" if seed else ("-", "-.", ":")[min(len(styles), 2)]
            styles[name] = (ls, src["sigma_d_px"])
            for h in heights:
                ax_pd.plot(D, src["p_d"][str(h)], ls=ls, lw=1.0 if seed else 1.5, color=hcol[h], alpha=0.6 if seed else 0.9)
            m = name.split()[-1]
            ax_fa.plot(D, np.maximum(np.asarray(src["expected_fa"], float), floor), ls=ls,
                       color="k" if seed else _style(m)[0], label=f"model, sigma_d {name} = {src['sigma_d_px']:.3g} px")
        matchers = list(lv["matchers"])
        for j, (m, r) in enumerate(lv["matchers"].items()):
            col, mk = _style(m)
            dx = (j - (len(matchers) - 1) / 2) * 0.18
            for ob in r["obstacles"]:
                d = ob["detected"]
                x = ob["distance_mm"] / 1000 + dx + 0.45 * (heights.index(ob["height_mm"]) - (len(heights) - 1) / 2)
                ax_pd.errorbar([x], [d["rate"]], yerr=[[d["rate"] - d["lo"]], [d["hi"] - d["rate"]]], fmt=mk,
                               color=hcol.get(ob["height_mm"], "k"), mec="k", mew=0.8, ms=6, capsize=3)
            fa = r["false_alarms"]
            for b in fa["by_distance"]:
                if b["rate"]["rate"] is None:  # no complete window in this bin in any realisation
                    continue
                e, (lo, hi) = b["expected_fa"], b["expected_fa_interval"]
                x = b["distance_mm"] / 1000 + dx
                ax_fa.plot([x, x], [max(lo, floor), max(hi, floor)], color=col, lw=1.5)
                ax_fa.plot([x], [e if e else max(hi, floor)], mk if e else "v", color=col, ms=6)
            ax_fa.plot([], [], mk, color=col, label=f"measured, {m} (95 % interval; v: none seen, upper end)")
        handles = [Line2D([], [], color=hcol[h], lw=2, label=f"{h / 10:g} cm obstacle") for h in heights]
        handles += [Line2D([], [], color="0.3", ls=ls, label=f"model, sigma_d {n} = {s_:.3g} px")
                    for n, (ls, s_) in styles.items()]
        handles += [Line2D([], [], color="0.5", marker=_style(m)[1], ls="none", mec="k",
                           label=f"measured, {m} (95 % interval)") for m in matchers]
        ax_pd.legend(handles=handles, fontsize=6.5, loc="center right")
        for ax in (ax_pd, ax_fa):
            ahead = results["config"]["detector"]["lookahead_mm"]
            ax.axvline(ahead / 1000, color="0.5", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
            ax.set_xlabel(f"horizontal distance (m); dotted: the look-ahead {ahead / 1000:.3g} m")
        ax_pd.set_ylim(-0.03, 1.03)
        ax_pd.set_ylabel("probability of detection")
        ax_pd.set_title(f"{_level_title(lv)}: P_D, threshold {results['config']['detector']['threshold_mm']:.0f} mm",
                        fontsize=9)
        ax_fa.set_yscale("log")
        ax_fa.set_ylim(floor, max(10.0, lv["n_windows_counted"] * 1.5))
        ax_fa.set_ylabel(f"expected false alarms over {lv['n_windows_counted']:.0f} windows")
        ax_fa.set_title(f"{_level_title(lv)}: false alarms on flat ground (per distance bin)", fontsize=9)
        ax_fa.legend(fontsize=6.5, loc="lower right")
    return save_figure(fig, path, dpi=DPI)


def histogram_figure(path: Path, results: dict) -> Path:
    levels = results["levels"]
    matchers = results["config"]["matchers"]
    fig = new_figure(figsize=(4.2 * len(matchers), 3.0 * len(levels)), layout="constrained")
    axes = fig.subplots(len(levels), len(matchers), squeeze=False)
    seed = results["config"]["sigma_d_seed_px"]
    for r, lv in enumerate(levels):
        for c, m in enumerate(matchers):
            ax = axes[r, c]
            d = lv["matchers"][m]["disparity"]
            e, n = np.asarray(d["histogram"]["edges_px"], float), np.asarray(d["histogram"]["counts"], float)
            if e.size:
                ax.stairs(n, e, fill=True, color=_style(m)[0], alpha=0.6)
                cut = float(e[1:][np.searchsorted(np.cumsum(n), 0.95 * n.sum())])  # 95 % of the histogram
                ax.set_xlim(0, max(cut, 2 * seed, 1.2 * (d["sigma_d_mode_px"] or 0)))
            if d["sigma_d_mode_px"] is not None:
                ax.axvline(d["sigma_d_mode_px"], color="r", lw=1.5, label=f"mode {d['sigma_d_mode_px']:.3f} px")
            ax.axvline(seed, color="k", ls="--", lw=1.2, label=f"seed: mode < {seed:g} px")
            ax.set_title(f"{_level_title(lv)}, {m}: {d['n_pixels']} px (axis cut at 95 % of them)", fontsize=8)
            ax.set_xlabel("per-pixel sample std of disparity (px)")
            ax.set_ylabel("pixels")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=DPI)


def example_figure(path: Path, results: dict, arrays: dict) -> Path:
    levels = results["levels"]
    m0 = results["config"]["matchers"][0]
    fig = new_figure(figsize=(15, 2.9 * len(levels)), layout="constrained")
    axes = fig.subplots(len(levels), 5, squeeze=False)
    for r, lv in enumerate(levels):
        a = arrays[lv["level"]]
        d = a["matchers"][m0]["disparity_px"]
        t = a["truth_disparity_px"]
        err = np.where(a["analysed"], d - t, np.nan)
        lim = float(np.nanpercentile(np.abs(err), 95)) if np.isfinite(err).any() else 1.0
        lim = lim if lim > 0 else 1.0
        vmax = float(np.nanmax(t)) if np.isfinite(t).any() else 1.0
        panels = [(f"left (noise added); red: detector fired ({m0})", a["left"], "gray", None, None, ""),
                  ("right", a["right"], "gray", None, None, ""),
                  (f"disparity, {m0}", d, "viridis", 0, vmax, "px"),
                  ("true disparity", t, "viridis", 0, vmax, "px"),
                  (f"error (analysed px), |e| < {lim:.2f} px for 95 %", err, "RdBu_r", -lim, lim, "px")]
        for c, (title, img, cmap, lo, hi, unit) in enumerate(panels):
            ax = axes[r, c]
            im = ax.imshow(img, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if unit:
                fig.colorbar(im, ax=ax, shrink=0.8, label=unit)
            ax.set_title(title, fontsize=8)
        axes[r, 0].set_ylabel(_level_title(lv), fontsize=8)
        fired = a["matchers"][m0]["fired"]
        w = results["config"]["detector"]["window_px"]
        ys, xs = np.nonzero(fired)
        axes[r, 0].plot(xs * w + (w - 1) / 2, ys * w + (w - 1) / 2, "s", ms=2, mfc="none", mec="r", mew=0.6)
    return save_figure(fig, path, dpi=DPI)


def correlation_figure(path: Path, results: dict) -> Path:
    levels = results["levels"]
    fig = new_figure(figsize=(5 * len(levels), 3.6), layout="constrained")
    axes = fig.subplots(1, len(levels), squeeze=False)[0]
    for ax, lv in zip(axes, levels):
        for m, r in lv["matchers"].items():
            c = r["disparity"]["correlation"]
            col, mk = _style(m)
            ax.plot(c["lags_px"], c["x"], "-" + mk, color=col, ms=4, label=f"{m}, along x (columns)")
            ax.plot(c["lags_px"], c["y"], "--" + mk, color=col, ms=4, mfc="none", label=f"{m}, along y (rows)")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("lag (px)")
        ax.set_ylabel("correlation of disparity errors")
        ax.set_title(f"{_level_title(lv)}: random part (each pixel's mean removed)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=DPI)


def range_noise_figure(path: Path, results: dict, spec) -> Path:
    levels = results["levels"]
    fig = new_figure(figsize=(5 * len(levels), 3.8), layout="constrained")
    axes = fig.subplots(1, len(levels), squeeze=False)[0]
    S = SEED_EXAMPLE
    for ax, lv in zip(axes, levels):
        for m, r in lv["matchers"].items():
            rn = r["range_noise"]
            if not rn:
                continue
            col, mk = _style(m)
            D = [b["distance_mm"] / 1000 for b in rn]
            ax.plot(D, [b["sigma_z_measured_mm"] for b in rn], mk, color=col, label=f"measured, {m} (median per bin)")
            ax.plot(D, [b["sigma_z_model_local_mm"] for b in rn], "-", color=col, lw=1,
                    label=f"Z^2 s_d / (f B), {m}'s median s_d per bin")
        if lv["ground_distance_range_mm"]:
            Dg = np.geomspace(*lv["ground_distance_range_mm"], 50)
            Zg = ground_depth_mm(Dg, spec.camera_height_mm, spec.pitch_deg)
            ax.plot(Dg / 1000, depth_sigma_mm(Zg, S.sigma_d_modal_max_px, lv["f_px"], spec.baseline_mm), "k--", lw=1,
                    label=f"Z^2 s_d / (f B), s_d = {S.sigma_d_modal_max_px:g} px")
        ax.errorbar([S.sigma_range_at_mm / 1000], [np.mean(S.sigma_range_mm)], yerr=[[np.ptp(S.sigma_range_mm) / 2]],
                    fmt="none", ecolor="k", capsize=4, lw=2, label="seed: 25-50 cm at 20 m")
        ax.set_yscale("log")
        ax.set_xlabel("horizontal distance (m)")
        ax.set_ylabel("std of range over realisations (mm)")
        ax.set_title(f"{_level_title(lv)}: range noise on the ground", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=DPI)


def stereo_figures(results: dict, arrays: dict, out_dir, spec) -> list:
    """Write :data:`FIGURES` (PNG) into ``out_dir`` from ``results``, the first realisation's maps and the
    (typed) ``spec`` the results were measured on."""
    out = Path(out_dir)
    curves_figure(out / "model_curves.png", results)
    histogram_figure(out / "sigma_d_histogram.png", results)
    example_figure(out / "example_pair.png", results, arrays)
    correlation_figure(out / "error_correlation.png", results)
    range_noise_figure(out / "range_noise.png", results, spec)
    return [f"{n}.png" for n in FIGURES]


#: The report's summary figure (shown under "Key results").
SUMMARY_FIGURE = "summary.png"


def summary_figure(path: Path, checks: dict) -> Path:
    """The stereo report's one summary figure, from the seed-example checks (``checks``: the result of the
    report's ``seed_checks`` section, with the modal sigma_d of every matcher and level):

    - left: the modal sigma_d against the seed's bound, the band a quantised matcher cannot resolve shaded;
    - middle: P_D of the seed-example obstacle, measured with its interval, and the model (modal sigma_d);
    - right: expected false alarms near the look-ahead, measured with its interval, the modal-sigma_d and the
      per-pixel model (log scale; a model below the axis floor drawn at it as a down-pointing triangle).
    """
    fig = new_figure(figsize=(12.5, 3.6), layout="constrained")
    ax_s, ax_p, ax_f = fig.subplots(1, 3)
    bound = checks["bound_px"]
    modes = [x for x in checks["modes"] if x["mode_px"] is not None]
    for i, x in enumerate(modes):
        col, mk = _style(x["matcher"])
        if x["quantum_px"]:
            ax_s.add_patch(_rect(i - 0.35, 0, 0.7, checks["quanta_unresolved"] * x["quantum_px"]))
        ax_s.plot([i], [x["mode_px"]], mk, color=col, ms=8, mec="k")
    ax_s.axhline(bound, color="k", ls="--", lw=1.2, label=f"seed: mode < {bound:g} px")
    ax_s.fill_between([], [], [], color="0.85", label=f"quantised: within {checks['quanta_unresolved']:g} quanta "
                                                     "(unresolved)")
    ax_s.set_xticks(range(len(modes)), [f"{x['matcher']}\n{x['resolution']}" for x in modes], fontsize=8)
    ax_s.set_ylim(0, 1.25 * max([bound] + [x["mode_px"] for x in modes]
                                + [checks["quanta_unresolved"] * (x["quantum_px"] or 0) for x in modes]))
    ax_s.set_ylabel("modal sigma_d (px)")
    ax_s.set_title("disparity noise against the seed's bound", fontsize=9)
    ax_s.legend(fontsize=7, loc="upper left")
    rows = checks["rows"]
    labels = [f"{x['matcher']}\n{x['resolution']}" for x in rows]
    for i, x in enumerate(rows):
        col, mk = _style(x["matcher"])
        d = x["measured_p_d"]
        ax_p.errorbar([i], [d["rate"]], yerr=[[d["rate"] - d["lo"]], [d["hi"] - d["rate"]]], fmt=mk, color=col,
                      mec="k", ms=8, capsize=4, label="measured, 95 % interval" if i == 0 else None)
        if x["model_p_d"] is not None:
            ax_p.plot([i + 0.2], [x["model_p_d"]], "x", color="k", ms=8, label="model, modal sigma_d" if i == 0 else None)
    if rows:
        ax_p.set_title(f"P_D, {rows[0]['height_mm'] / 10:g} cm box at {rows[0]['distance_mm'] / 1000:g} m", fontsize=9)
    ax_p.set_xticks(range(len(rows)), labels, fontsize=8)
    ax_p.set_ylim(-0.03, 1.08)
    ax_p.set_ylabel("probability of detection")
    ax_p.legend(fontsize=7, loc="lower right")
    from matplotlib.lines import Line2D  # deferred, as every matplotlib import

    floor = 1e-3
    top = floor
    for i, x in enumerate(rows):
        fa = x["false_alarms"]
        if fa is None:
            continue
        col, mk = _style(x["matcher"])
        lo, hi = fa["expected_fa_interval"]
        e = fa["expected_fa"]
        ax_f.plot([i, i], [max(lo, floor), max(hi, floor)], color=col, lw=2)
        ax_f.plot([i], [max(e, floor)], mk if e else "v", color=col, ms=8, mec="k")
        for dx, v, m2 in ((0.2, fa["model_modal"], "x"), (0.3, fa["model_per_pixel"], "+")):
            if v is not None:
                ax_f.plot([i + dx], [max(v, floor)], m2 if v >= floor else "v", color="k", ms=8, mfc="none")
        top = max([top, hi] + [v for v in (fa["model_modal"], fa["model_per_pixel"]) if v is not None])
    ax_f.set_yscale("log")
    ax_f.set_ylim(floor / 2, 1e4 * top)  # room above the points for the legend
    ax_f.set_xticks(range(len(rows)), labels, fontsize=8)
    ax_f.set_ylabel("E[FA] over the counted region")
    ax_f.set_title(f"flat ground near the look-ahead {checks['lookahead_mm'] / 1000:.3g} m", fontsize=9)
    ax_f.legend(handles=[Line2D([], [], color="0.4", marker="s", mec="k", label="measured, 95 % interval"),
                         Line2D([], [], color="k", marker="x", ls="none", label="model, modal sigma_d"),
                         Line2D([], [], color="k", marker="+", ls="none", label="model, each pixel's sigma_d and bias"),
                         Line2D([], [], color="k", marker="v", ls="none", mfc="none",
                                label=f"below {floor:g} (none seen / model)")], fontsize=6.5, loc="upper left")
    for ax in (ax_s, ax_p, ax_f):
        ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=DPI)


def _rect(x, y, w, h):
    from matplotlib.patches import Rectangle  # deferred, as every matplotlib import

    return Rectangle((x, y), w, h, color="0.85", zorder=0)
