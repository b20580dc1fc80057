"""Figures of the theory (Figures 1, 3 and 4 of ``shared/seeds/000``) and the Appendix C study.

``vtcsuite theory --out reports/theory`` writes:

- ``fig1_vtc_field.png``: iso-VTC curves around an observer moving along +x (Figure 1);
- ``fig3_tvtc_field.png``: iso-TVTC curves, with the zero-TVTC cone of Eq. B7 (Figure 3);
- ``fig4_regions.png``: sign of the VTC (4a), of the TVTC (4b) and the four regions (4c);
- ``appendix_c.png``, ``appendix_c.csv`` and ``appendix_c.md``: error against polynomial order.

Everything is deterministic (fixed seed); the PNGs are small and committed.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from vtcsuite.analysis.appendix_c import order_study
from vtcsuite.analysis.cues import tvtc_field, vtc_field, zero_tvtc_angle

__all__ = ["write_theory_report"]

R0_MM = 200.0
SPEED_MM_S = 100.0


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(extent_mm=1000.0, n=401):
    x = np.linspace(-extent_mm, extent_mm, n)
    X, Y = np.meshgrid(x, x)
    return X, Y


def _observer(ax):
    ax.add_patch(__import__("matplotlib").patches.Circle((0, 0), R0_MM, fill=False, ls="--", color="k", lw=1))
    ax.annotate("", xy=(350, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="->", lw=1.5, color="k"))
    ax.text(360, 15, "t", fontsize=10, style="italic")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm), heading along +x")
    ax.set_ylabel("y (mm)")


def _fig_vtc(out: Path):
    plt = _plt()
    X, Y = _grid()
    V = vtc_field(X, Y, SPEED_MM_S, R0_MM)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    levels = [-0.4, -0.2, -0.1, -0.05, 0.05, 0.1, 0.2, 0.4]
    cs = ax.contour(X, Y, V, levels=levels, cmap="coolwarm", linewidths=1.2)
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    _observer(ax)
    ax.set_title(f"Iso-VTC curves (1/s), v = {SPEED_MM_S:.0f} mm/s, R0 = {R0_MM:.0f} mm", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig1_vtc_field.png", dpi=90)
    plt.close(fig)


def _fig_tvtc(out: Path):
    plt = _plt()
    X, Y = _grid()
    T = tvtc_field(X, Y, SPEED_MM_S, R0_MM)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    levels = [-0.02, -0.005, -0.001, 0.001, 0.005, 0.02]
    cs = ax.contour(X, Y, T, levels=levels, cmap="PiYG", linewidths=1.2)
    ax.clabel(cs, fmt="%.3f", fontsize=7)
    ax.contour(X, Y, T, levels=[0.0], colors="k", linewidths=1.5)
    # Eq. B7 overlaid: the zero-TVTC cone from the closed form.
    R = np.linspace(R0_MM * 1.0001, 1000 * np.sqrt(2), 400)
    th = np.radians(zero_tvtc_angle(R, R0_MM))
    for sx in (1, -1):
        for sy in (1, -1):
            ax.plot(sx * R * np.cos(th), sy * R * np.sin(th), ":", color="tab:orange", lw=2)
    ax.plot([], [], ":", color="tab:orange", lw=2, label="Eq. B7 (zero TVTC)")
    ax.plot([], [], "-", color="k", lw=1.5, label="TVTC = 0 (contour)")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_xlim(-1000, 1000)
    ax.set_ylim(-1000, 1000)
    _observer(ax)
    ax.set_title(f"Iso-TVTC curves (1/s^2); R>>R0 cone at {zero_tvtc_angle(np.inf, 1.0):.2f} deg", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig3_tvtc_field.png", dpi=90)
    plt.close(fig)


def _fig_regions(out: Path):
    plt = _plt()
    from matplotlib.colors import ListedColormap

    X, Y = _grid(n=301)
    V = vtc_field(X, Y, SPEED_MM_S, R0_MM)
    T = tvtc_field(X, Y, SPEED_MM_S, R0_MM)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.9))
    two = ListedColormap(["#9ecae1", "#fc9272"])
    four = ListedColormap(["#6baed6", "#c6dbef", "#fcbba1", "#fb6a4a"])
    panels = [
        (np.where(np.isnan(V), np.nan, (V > 0).astype(float)), two, "(4a) sign of VTC", ["-VTC", "+VTC"]),
        (np.where(np.isnan(T), np.nan, (T > 0).astype(float)), two, "(4b) sign of TVTC", ["-TVTC", "+TVTC"]),
        (np.where(np.isnan(V), np.nan, 2 * (V > 0) + (T > 0)), four, "(4c) four regions",
         ["-VTC,-TVTC", "-VTC,+TVTC", "+VTC,-TVTC", "+VTC,+TVTC"]),
    ]
    for ax, (Z, cmap, title, labels) in zip(axes, panels):
        nval = len(labels)
        im = ax.imshow(Z, extent=(-1000, 1000, -1000, 1000), origin="lower", cmap=cmap, vmin=-0.5, vmax=nval - 0.5)
        cb = fig.colorbar(im, ax=ax, ticks=range(nval), fraction=0.046, pad=0.04)
        cb.ax.set_yticklabels(labels, fontsize=7)
        _observer(ax)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig4_regions.png", dpi=80)
    plt.close(fig)


def _appendix_c(out: Path):
    rows = order_study()
    fields = ["quantity", "order", "noise_rel", "err_value", "err_d1", "err_d2", "vtc_median_abs_err"]
    with open(out / "appendix_c.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for r in rows:
            w.writerow([getattr(r, k) if isinstance(getattr(r, k), (str, int)) else f"{getattr(r, k):.6g}" for k in fields])

    def best(q, noise, attr):
        sub = [r for r in rows if r.quantity == q and r.noise_rel == noise]
        return min(sub, key=lambda r: getattr(r, attr)).order

    lines = [
        "# Appendix C: causal polynomial order against the blur-circle model",
        "",
        "Made by `vtcsuite theory --out reports/theory` (function `vtcsuite.analysis.appendix_c.order_study`).",
        "Trajectory: 900 -> 200 mm in 10 mm steps at 10 mm/s, R0 = 200 mm, k = 1. At each instant a",
        "least-squares polynomial of the given order is fitted to all samples so far (the paper's",
        "causal scheme). Errors: normalised RMS error (RMS(est - exact) / RMS(exact)) of the value and",
        "its first and second time derivatives, and the median |VTC_est/VTC - 1|, over 250 <= R <= 800 mm.",
        "Noisy rows: multiplicative Gaussian noise of 0.1 % and 1 % (median over 20 realisations, seed 0).",
        "`sigma` is the quantity the paper fits; `iqm_model` is 1/sigma, the IQM model the pipeline fits",
        "(its trajectory stops at 210 mm, since 1/sigma diverges at R0).",
        "",
        "| quantity | noise | order | err sigma | err sigma' | err sigma'' | VTC median abs err |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r.quantity} | {r.noise_rel:.1%} | {r.order} | {r.err_value:.2e} | {r.err_d1:.2e} | "
                     f"{r.err_d2:.2e} | {r.vtc_median_abs_err:.2e} |")
    lines += ["", "Best order (lowest error) per column:", ""]
    for q in ("sigma", "iqm_model"):
        for noise in sorted({r.noise_rel for r in rows}):
            lines.append(f"- {q}, noise {noise:.1%}: value {best(q, noise, 'err_value')}, "
                         f"d1 {best(q, noise, 'err_d1')}, d2 {best(q, noise, 'err_d2')}, "
                         f"VTC {best(q, noise, 'vtc_median_abs_err')}")
    (out / "appendix_c.md").write_text("\n".join(lines) + "\n")

    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.2), sharex=True)
    cols = [("err_value", "value"), ("err_d1", "1st derivative"), ("err_d2", "2nd derivative"),
            ("vtc_median_abs_err", "VTC (median |ratio-1|)")]
    for ax, (attr, title) in zip(axes, cols):
        for q, ls in (("sigma", "-"), ("iqm_model", "--")):
            for noise, c in zip(sorted({r.noise_rel for r in rows}), ("tab:blue", "tab:green", "tab:red")):
                sub = [r for r in rows if r.quantity == q and r.noise_rel == noise]
                ax.semilogy([r.order for r in sub], [getattr(r, attr) for r in sub], ls, marker="o", ms=3,
                            color=c, label=f"{q}, noise {noise:.1%}")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("polynomial order")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "appendix_c.png", dpi=80)
    plt.close(fig)
    return rows


def write_theory_report(out_dir) -> list[Path]:
    """Write every theory figure and the Appendix C table into ``out_dir``; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _fig_vtc(out)
    _fig_tvtc(out)
    _fig_regions(out)
    _appendix_c(out)
    return sorted(p for p in out.iterdir() if p.suffix in {".png", ".md", ".csv"})
