"""Figures of the theory (Figures 1, 3 and 4 of ``shared/seeds/000``) and the Appendix C study.

``vtcsuite theory --out reports/theory`` writes:

- ``fig1_vtc_field.png``: iso-VTC curves around an observer moving along +x (Figure 1);
- ``fig3_tvtc_field.png``: iso-TVTC curves, with the zero-TVTC cone of Eq. B7 (Figure 3);
- ``fig4_regions.png``: sign of the VTC (4a), of the TVTC (4b) and the four regions (4c);
- ``appendix_c.png``, ``appendix_c.csv`` and ``appendix_c.md``: error against polynomial order.

Everything is deterministic (fixed seed); the PNGs are small and committed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtcsuite.analysis.appendix_c import order_study, study_range_mm
from vtcsuite.analysis.cues import tvtc_field, vtc_field, zero_tvtc_angle
from vtcsuite.reporting import Column, FigureRef, Report, Table, new_figure, save_figure
from vtcsuite.scenes.spec import load_spec

__all__ = ["FieldView", "appendix_c_table", "write_theory_report"]

@dataclass(frozen=True)
class FieldView:
    """What the visual-field figures show: clearance ``R0_mm`` (the spec's focus distance), an observer
    speed (the VTC scales linearly with it; the contour levels are chosen for 100 mm/s) and the half-width
    of the plotted square, ``extent_R0`` times R0 (1000 mm for the paper's R0 = 200 mm)."""

    R0_mm: float
    speed_mm_s: float = 100.0
    extent_R0: float = 5.0

    @classmethod
    def from_spec(cls, spec) -> "FieldView":
        return cls(spec.focus_distance_mm)

    @property
    def extent_mm(self) -> float:
        return self.extent_R0 * self.R0_mm


def _grid(view: FieldView, n=401):
    x = np.linspace(-view.extent_mm, view.extent_mm, n)
    X, Y = np.meshgrid(x, x)
    return X, Y


def _observer(ax, view: FieldView):
    from matplotlib.patches import Circle  # deferred, as every matplotlib import (see vtcsuite.reporting)

    R0 = view.R0_mm
    ax.add_patch(Circle((0, 0), R0, fill=False, ls="--", color="k", lw=1))
    ax.annotate("", xy=(1.75 * R0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "lw": 1.5, "color": "k"})
    ax.text(1.8 * R0, 0.075 * R0, "t", fontsize=10, style="italic")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm), heading along +x")
    ax.set_ylabel("y (mm)")


def _fig_vtc(out: Path, view: FieldView):
    X, Y = _grid(view)
    V = vtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    fig = new_figure(figsize=(5.2, 4.6))
    ax = fig.subplots()
    levels = [-0.4, -0.2, -0.1, -0.05, 0.05, 0.1, 0.2, 0.4]
    cs = ax.contour(X, Y, V, levels=levels, cmap="coolwarm", linewidths=1.2)
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    _observer(ax, view)
    ax.set_title(f"Iso-VTC curves (1/s), v = {view.speed_mm_s:.0f} mm/s, R0 = {view.R0_mm:.0f} mm", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "fig1_vtc_field.png", dpi=90)


def _fig_tvtc(out: Path, view: FieldView):
    X, Y = _grid(view)
    T = tvtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    fig = new_figure(figsize=(5.2, 4.6))
    ax = fig.subplots()
    levels = [-0.02, -0.005, -0.001, 0.001, 0.005, 0.02]
    cs = ax.contour(X, Y, T, levels=levels, cmap="PiYG", linewidths=1.2)
    ax.clabel(cs, fmt="%.3f", fontsize=7)
    ax.contour(X, Y, T, levels=[0.0], colors="k", linewidths=1.5)
    # Eq. B7 overlaid: the zero-TVTC cone from the closed form.
    R = np.linspace(view.R0_mm * 1.0001, view.extent_mm * np.sqrt(2), 400)
    th = np.radians(zero_tvtc_angle(R, view.R0_mm))
    for sx in (1, -1):
        for sy in (1, -1):
            ax.plot(sx * R * np.cos(th), sy * R * np.sin(th), ":", color="tab:orange", lw=2)
    ax.plot([], [], ":", color="tab:orange", lw=2, label="Eq. B7 (zero TVTC)")
    ax.plot([], [], "-", color="k", lw=1.5, label="TVTC = 0 (contour)")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_xlim(-view.extent_mm, view.extent_mm)
    ax.set_ylim(-view.extent_mm, view.extent_mm)
    _observer(ax, view)
    ax.set_title(f"Iso-TVTC curves (1/s^2); R>>R0 cone at {zero_tvtc_angle(np.inf, 1.0):.2f} deg", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "fig3_tvtc_field.png", dpi=90)


def _fig_regions(out: Path, view: FieldView):
    from matplotlib.colors import ListedColormap  # deferred, as every matplotlib import

    X, Y = _grid(view, n=301)
    V = vtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    T = tvtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    fig = new_figure(figsize=(11, 3.9))
    axes = fig.subplots(1, 3)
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
        e = view.extent_mm
        im = ax.imshow(Z, extent=(-e, e, -e, e), origin="lower", cmap=cmap, vmin=-0.5, vmax=nval - 0.5)
        cb = fig.colorbar(im, ax=ax, ticks=range(nval), fraction=0.046, pad=0.04)
        cb.ax.set_yticklabels(labels, fontsize=7)
        _observer(ax, view)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "fig4_regions.png", dpi=80)


#: The columns of ``appendix_c.csv``, in order (raw values).
CSV_FIELDS = ("quantity", "order", "noise_rel", "err_value", "err_d1", "err_d2", "vtc_median_abs_err")


def _e2(v):
    return f"{v:.2e}"


def appendix_c_table(rows) -> Table:
    """The Appendix C order study (rows of :func:`order_study`) as a table."""
    return Table([Column("quantity", align="left"), Column("noise", key="noise_rel", fmt=lambda v: f"{v:.1%}", align="left"),
                  Column("order", fmt=str), Column("err sigma", key="err_value", fmt=_e2),
                  Column("err sigma'", key="err_d1", fmt=_e2), Column("err sigma''", key="err_d2", fmt=_e2),
                  Column("VTC median abs err", key="vtc_median_abs_err", fmt=_e2)], [asdict(r) for r in rows])


def _appendix_c(out: Path, spec):
    kin = np.array(spec.kinematics())  # (t, R, R_dot, R_ddot) per frame of the spec's trajectory
    t, R = kin[:, 0], kin[:, 1]
    R0 = spec.focus_distance_mm
    orders = range(1, 9)
    ev = study_range_mm(R, R0, orders)
    rows = order_study(orders=orders, R0_mm=R0, trajectory=tuple(kin.T), eval_range_mm=ev)
    table = appendix_c_table(rows)
    table.to_csv(out / "appendix_c.csv", keys=CSV_FIELDS)

    def best(q, noise, attr):
        sub = [r for r in rows if r.quantity == q and r.noise_rel == noise]
        return min(sub, key=lambda r: getattr(r, attr)).order

    para = [
        "Made by `vtcsuite theory --out reports/theory` (function `vtcsuite.analysis.appendix_c.order_study`).",
        f"Trajectory: the {spec.name} spec's, {R[0]:.0f} -> {R[-1]:.0f} mm in {abs(R[1] - R[0]):g} mm steps at "
        f"{abs(R[1] - R[0]) / (t[1] - t[0]):g} mm/s, R0 = {R0:g} mm, k = 1. At each instant a",
        "least-squares polynomial of the given order is fitted to all samples so far (the paper's",
        "causal scheme). Errors: normalised RMS error (RMS(est - exact) / RMS(exact)) of the value and",
        f"its first and second time derivatives, and the median |VTC_est/VTC - 1|, over {ev[0]:.0f} <= R <= "
        f"{ev[1]:.0f} mm (from 1.25 R0, away from the zero of sigma, to where order {max(orders)} has started).",
        "Noisy rows: multiplicative Gaussian noise of 0.1 % and 1 % (median over 20 realisations, seed 0).",
        "`sigma` is the quantity the paper fits; `iqm_model` is 1/sigma, the IQM model the pipeline fits",
        "(1/sigma diverges at R0, which the trajectory stops short of).",
    ]
    best_lines = [f"- {q}, noise {noise:.1%}: value {best(q, noise, 'err_value')}, "
                  f"d1 {best(q, noise, 'err_d1')}, d2 {best(q, noise, 'err_d2')}, "
                  f"VTC {best(q, noise, 'vtc_median_abs_err')}"
                  for q in ("sigma", "iqm_model") for noise in sorted({r.noise_rel for r in rows})]
    Report("Appendix C: causal polynomial order against the blur-circle model",
           intro=[para, table, "Best order (lowest error) per column:", best_lines]
           ).write(out, markdown_name="appendix_c.md", html_name=None)

    fig = new_figure(figsize=(12, 3.2))
    axes = fig.subplots(1, 4, sharex=True)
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
    save_figure(fig, out / "appendix_c.png", dpi=80)
    return rows


def write_theory_report(out_dir, *, spec="paper") -> list[Path]:
    """Write every theory figure and the Appendix C table into ``out_dir``; return the paths.

    ``spec`` (a spec name, path or :class:`~vtcsuite.scenes.spec.Spec`) gives the clearance R0 of the
    visual-field figures (its focus distance)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = spec if hasattr(spec, "focus_distance_mm") else load_spec(spec)
    view = FieldView.from_spec(spec)
    _fig_vtc(out, view)
    _fig_tvtc(out, view)
    _fig_regions(out, view)
    _appendix_c(out, spec)
    Report("Theory of the visual threat cues (seed 000, Figures 1, 3, 4 and Appendix C)", intro=[
        f"Made by `vtcsuite theory --out {out_dir}` from the {spec.name} spec (R0 = {view.R0_mm:g} mm); observer "
        f"speed {view.speed_mm_s:g} mm/s along +x (the VTC scales with it). Every figure is computed from the closed "
        "forms of `vtcsuite.analysis.cues` (Eqs. 1, 2, B7)."],
        sections=[("Figure 1: iso-VTC curves", [FigureRef("fig1_vtc_field.png", "iso-VTC curves")]),
                  ("Figure 3: iso-TVTC curves and the zero-TVTC cone (Eq. B7)",
                   [FigureRef("fig3_tvtc_field.png", "iso-TVTC curves")]),
                  ("Figure 4: signs of the VTC and TVTC, and the four regions",
                   [FigureRef("fig4_regions.png", "regions")]),
                  ("Appendix C: polynomial order", ["Table and method: [appendix_c.md](appendix_c.md), "
                                                    "[appendix_c.csv](appendix_c.csv).", "",
                                                    FigureRef("appendix_c.png", "order study")])],
    ).write(out, markdown_name="README.md")
    return sorted(p for p in out.iterdir() if p.suffix in {".png", ".md", ".csv", ".html"})
