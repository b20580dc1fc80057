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
from vtcsuite.reporting import (
    ALL,
    Column,
    FigureRef,
    KeyResult,
    Report,
    ReportDefinition,
    ReportSection,
    Table,
    fmt,
    new_figure,
    save_figure,
    write_metrics,
    write_report,
)
from vtcsuite.scenes.spec import load_spec

__all__ = ["DEFINITION", "FieldView", "TheoryContext", "appendix_c_study", "appendix_c_table", "cone_check",
           "region_fractions", "write_theory_report"]

@dataclass(frozen=True)
class FieldView:
    """What the visual-field figures show: clearance ``R0_mm`` (the spec's focus distance), an observer
    speed (the VTC scales linearly with it; the contour levels are chosen for 100 mm/s) and the half-width
    of the plotted square, ``extent_R0`` times R0 (1000 mm for the paper's R0 = 200 mm)."""

    R0_mm: float
    speed_mm_s: float = 100.0
    extent_R0: float = 5.0

    @classmethod
    def from_spec(cls, spec) -> FieldView:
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
#: The error columns of the order study: (row attribute, what it scores).
ERROR_COLUMNS = (("err_value", "value"), ("err_d1", "1st derivative"), ("err_d2", "2nd derivative"),
                 ("vtc_median_abs_err", "VTC (median |ratio-1|)"))
#: Appendix C of seed 000: "the order of the polynomial has to be at least six in order to minimize the error".
PAPER_MIN_ORDER = 6
#: The quantities of the order study: ``sigma`` (the paper's fit) and ``iqm_model`` (1/sigma, the pipeline's).
QUANTITIES = ("sigma", "iqm_model")
#: The order study's set-up: orders fitted, noise levels (relative), realisations per noisy row and their seed,
#: the blur-circle constant k, and where the scored range starts (in units of R0).
ORDERS = range(1, 9)
NOISE_LEVELS = (0.0, 0.001, 0.01)
N_TRIALS = 20
SEED = 0
K = 1.0
NEAR_R0 = 1.25


def _e2(v):
    return f"{v:.2e}"


def appendix_c_table(rows) -> Table:
    """The Appendix C order study (rows of :func:`order_study`) as a table."""
    return Table([Column("quantity", align="left"), Column("noise", key="noise_rel", fmt=lambda v: f"{v:.1%}", align="left"),
                  Column("order", fmt=str), Column("err sigma", key="err_value", fmt=_e2),
                  Column("err sigma'", key="err_d1", fmt=_e2), Column("err sigma''", key="err_d2", fmt=_e2),
                  Column("VTC median abs err", key="vtc_median_abs_err", fmt=_e2)], [asdict(r) for r in rows])


@dataclass(frozen=True)
class TheoryContext:
    """What every section of the theory report reads: the spec and the view of the field figures."""

    spec: object
    view: FieldView
    out_label: str = "reports/theory"


# -- the sections' computations (pure) --------------------------------------------------------------
def cone_check(view: FieldView, n: int = 400) -> dict:
    """Eq. B7 against the TVTC closed form: |TVTC| on the zero-TVTC cone of Eq. B7 (at ``n`` ranges from
    R0 to the figure's corner) relative to the median |TVTC| over the plotted field."""
    R = np.linspace(view.R0_mm * 1.0001, view.extent_mm * np.sqrt(2), n)
    th = np.radians(zero_tvtc_angle(R, view.R0_mm))
    on_cone = np.abs(tvtc_field(R * np.cos(th), R * np.sin(th), view.speed_mm_s, view.R0_mm))
    X, Y = _grid(view)
    field = np.abs(tvtc_field(X, Y, view.speed_mm_s, view.R0_mm))
    scale = float(np.nanmedian(field))
    return {"cone_far_deg": float(zero_tvtc_angle(np.inf, 1.0)), "n_points": int(n),
            "max_abs_tvtc_on_cone": float(np.nanmax(on_cone)), "median_abs_tvtc_field": scale,
            "relative": float(np.nanmax(on_cone) / scale)}


#: The four regions of Figure 4c, in the order of its colour bar.
REGIONS = ("-VTC,-TVTC", "-VTC,+TVTC", "+VTC,-TVTC", "+VTC,+TVTC")


def region_fractions(view: FieldView, n: int = 301) -> dict:
    """The share of the plotted field (outside the clearance circle) in each region of Figure 4c."""
    X, Y = _grid(view, n=n)
    V = vtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    T = tvtc_field(X, Y, view.speed_mm_s, view.R0_mm)
    ok = np.isfinite(V) & np.isfinite(T)
    code = 2 * (V[ok] > 0) + (T[ok] > 0)
    return {name: float(np.mean(code == k)) for k, name in enumerate(REGIONS)}


def appendix_c_study(spec) -> dict:
    """The Appendix C order study on ``spec``'s trajectory: its rows, the trajectory and evaluation range
    it used, and the lowest-error order per quantity, noise level and error column."""
    kin = np.array(spec.kinematics())  # (t, R, R_dot, R_ddot) per frame of the spec's trajectory
    t, R = kin[:, 0], kin[:, 1]
    R0 = spec.focus_distance_mm
    orders = ORDERS
    ev = study_range_mm(R, R0, orders, near_R0=NEAR_R0)
    rows = order_study(orders=orders, noise_levels=NOISE_LEVELS, n_trials=N_TRIALS, R0_mm=R0, k=K,
                       eval_range_mm=ev, seed=SEED, trajectory=tuple(kin.T))
    noise = sorted({r.noise_rel for r in rows})
    best = {q: {f"{n:g}": {attr: min((r for r in rows if r.quantity == q and r.noise_rel == n),
                                     key=lambda r: getattr(r, attr)).order for attr, _ in ERROR_COLUMNS}
                for n in noise} for q in QUANTITIES}
    step = abs(R[1] - R[0])
    return {"rows": rows, "best_order": best, "noise_levels": noise, "orders": list(orders),
            "eval_range_mm": list(ev), "R_start_mm": float(R[0]), "R_stop_mm": float(R[-1]), "step_mm": float(step),
            "speed_mm_s": float(step / (t[1] - t[0])), "R0_mm": float(R0), "spec_name": spec.name,
            "paper_min_order": PAPER_MIN_ORDER, "n_trials": N_TRIALS, "seed": SEED, "k": K, "near_R0": NEAR_R0}


def _appendix_c_metrics(res: dict) -> dict:
    return {**{k: v for k, v in res.items() if k != "rows"}, "rows": [asdict(r) for r in res["rows"]]}


# -- the sections' figures ---------------------------------------------------------------------------
def _appendix_c_figure(res: dict, ctx, out: Path):
    rows, noise = res["rows"], res["noise_levels"]
    fig = new_figure(figsize=(12, 3.2))
    axes = fig.subplots(1, 4, sharex=True)
    for ax, (attr, title) in zip(axes, ERROR_COLUMNS):
        for q, ls in (("sigma", "-"), ("iqm_model", "--")):
            for n, c in zip(noise, ("tab:blue", "tab:green", "tab:red")):
                sub = [r for r in rows if r.quantity == q and r.noise_rel == n]
                ax.semilogy([r.order for r in sub], [getattr(r, attr) for r in sub], ls, marker="o", ms=3,
                            color=c, label=f"{q}, noise {n:.1%}")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("polynomial order")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, out / "appendix_c.png", dpi=80)


# -- the sections' text ------------------------------------------------------------------------------
def _best_cells(best: dict) -> str:
    return ", ".join(f"{label} {best[attr]}" for (attr, _), label in zip(ERROR_COLUMNS, ("value", "d1", "d2", "VTC")))


def _noise_label(n: float) -> str:
    return "noise-free" if n == 0 else f"noise {100 * n:g} %"


def _appendix_c_key_results(res: dict, ctx) -> list:
    """One bullet per noise level: the best orders, judged by the VTC column against the paper's minimum order."""
    out, p = [], res["paper_min_order"]
    for n in res["noise_levels"]:
        b = {q: res["best_order"][q][f"{n:g}"] for q in QUANTITIES}
        holds = [q for q in QUANTITIES if b[q]["vtc_median_abs_err"] >= p]
        verdict = (f"paper's order >= {p} holds" if len(holds) == len(QUANTITIES)
                   else f"VTC optimum below the paper's order {p}" if not holds
                   else f"paper's order >= {p} holds for {' and '.join(holds)} only")
        out.append(KeyResult(f"Appendix C, {_noise_label(n)}: lowest-error polynomial order for sigma: "
                             f"{_best_cells(b['sigma'])}; for the IQM model 1/sigma: {_best_cells(b['iqm_model'])}",
                             verdict))
    return out


def _appendix_c_best_table(res: dict, ctx) -> list:
    rows = [{"quantity": q, "noise": f"{n:.1%}", **res["best_order"][q][f"{n:g}"]}
            for q in QUANTITIES for n in res["noise_levels"]]
    cols = [Column("quantity", align="left"), Column("noise", align="left")] + [
        Column(f"best order: {title}", key=attr, fmt=str) for attr, title in ERROR_COLUMNS]
    return [f"Lowest-error order per column, orders {res['orders'][0]}-{res['orders'][-1]}, over "
            f"{res['eval_range_mm'][0]:.0f} <= R <= {res['eval_range_mm'][1]:.0f} mm (the figure is under Key results; "
            "the whole table and the method: [appendix_c.md](appendix_c.md), [appendix_c.csv](appendix_c.csv)).",
            Table(cols, rows)]


def _method_lines(res: dict, *, made_by: bool) -> list:
    ev, orders = res["eval_range_mm"], res["orders"]
    lines = ["Made by `vtcsuite theory --out reports/theory` (function `vtcsuite.analysis.appendix_c.order_study`)."
             ] if made_by else []
    return lines + [
        f"Trajectory: the {res['spec_name']} spec's, {res['R_start_mm']:.0f} -> {res['R_stop_mm']:.0f} mm in "
        f"{res['step_mm']:g} mm steps at {res['speed_mm_s']:g} mm/s, R0 = {res['R0_mm']:g} mm, k = {res['k']:g}. At each instant a",
        "least-squares polynomial of the given order is fitted to all samples so far (the paper's",
        "causal scheme). Errors: normalised RMS error (RMS(est - exact) / RMS(exact)) of the value and",
        f"its first and second time derivatives, and the median |VTC_est/VTC - 1|, over {ev[0]:.0f} <= R <= "
        f"{ev[1]:.0f} mm (from {res['near_R0']:g} R0, away from the zero of sigma, to where order {max(orders)} has "
        "started).",
        "Noisy rows: multiplicative Gaussian noise of "
        + " and ".join(f"{100 * n:g} %" for n in res["noise_levels"] if n)
        + f" (median over {res['n_trials']} realisations, seed {res['seed']}).",
        "`sigma` is the quantity the paper fits; `iqm_model` is 1/sigma, the IQM model the pipeline fits",
        "(1/sigma diverges at R0, which the trajectory stops short of).",
    ]


def _best_lines(res: dict) -> list:
    return [f"- {q}, noise {n:.1%}: value {b['err_value']}, d1 {b['err_d1']}, d2 {b['err_d2']}, "
            f"VTC {b['vtc_median_abs_err']}"
            for q in QUANTITIES for n in res["noise_levels"] for b in [res["best_order"][q][f"{n:g}"]]]


def _fig1_format(res, ctx) -> list:
    v = ctx.view
    return [f"Observer at the origin heading along +x at {v.speed_mm_s:g} mm/s, clearance circle R0 = {v.R0_mm:g} mm "
            "(dashed); the VTC is negative behind the observer and positive ahead of it.",
            FigureRef("fig1_vtc_field.png", "iso-VTC curves")]


def _fig3_format(res, ctx) -> list:
    return [f"The zero-TVTC cone of Eq. B7 (dotted) lies on the TVTC = 0 contour: at {res['n_points']} ranges on "
            f"it, |TVTC| is at most {res['relative']:.1e} of the field's median |TVTC|; far from the observer the cone's "
            f"half-angle tends to {res['cone_far_deg']:.2f} deg.",
            FigureRef("fig3_tvtc_field.png", "iso-TVTC curves")]


def _fig4_format(res, ctx) -> list:
    shares = ", ".join(f"{name} {fmt(v, pct=True)}" for name, v in res.items())
    return [f"Share of the plotted field outside the clearance circle in each region (4c): {shares}.",
            FigureRef("fig4_regions.png", "regions")]


def _method_format(res, ctx) -> list:
    return [_method_lines(res, made_by=False), appendix_c_table(res["rows"])]


def _field_figure(draw):
    return lambda res, ctx, out: draw(out, ctx.view)


DEFINITION = ReportDefinition(
    name="theory",
    title="Theory of the visual threat cues (seed 000, Figures 1, 3, 4 and Appendix C)",
    sections=(
        ReportSection(key="vtc_field", title="Figure 1: iso-VTC curves", compute=lambda inputs, ctx, results: {},
                      format=_fig1_format, metrics=None, figures=_field_figure(_fig_vtc)),
        ReportSection(key="tvtc_cone", title="Figure 3: iso-TVTC curves and the zero-TVTC cone (Eq. B7)",
                      compute=lambda inputs, ctx, results: cone_check(ctx.view), format=_fig3_format, metrics=ALL,
                      figures=_field_figure(_fig_tvtc)),
        ReportSection(key="regions", title="Figure 4: signs of the VTC and TVTC, and the four regions",
                      compute=lambda inputs, ctx, results: region_fractions(ctx.view), format=_fig4_format,
                      metrics=ALL, figures=_field_figure(_fig_regions)),
        ReportSection(key="appendix_c", title="Appendix C: best polynomial order",
                      compute=lambda inputs, ctx, results: appendix_c_study(ctx.spec), format=_appendix_c_best_table,
                      metrics=_appendix_c_metrics, figures=_appendix_c_figure, key_results=_appendix_c_key_results),
        ReportSection(key="appendix_c_method", title="Appendix C: method and every order",
                      compute=lambda inputs, ctx, results: results["appendix_c"], format=_method_format,
                      metrics=None, collapsed=True),
    ),
    order=("vtc_field", "tvtc_cone", "regions", "appendix_c", "appendix_c_method"),
    summary_figure="appendix_c.png",
    summary_alt="Appendix C: error of the causal polynomial fit against its order, per noise level",
)


def _write_appendix_c_files(out: Path, res: dict) -> None:
    table = appendix_c_table(res["rows"])
    table.to_csv(out / "appendix_c.csv", keys=CSV_FIELDS)
    Report("Appendix C: causal polynomial order against the blur-circle model",
           intro=[_method_lines(res, made_by=True), table, "Best order (lowest error) per column:", _best_lines(res)]
           ).write(out, markdown_name="appendix_c.md", html_name=None)


def write_theory_report(out_dir, *, spec="paper") -> list[Path]:
    """Write every theory figure, the Appendix C table and ``metrics.json`` into ``out_dir``; return the paths.

    ``spec`` (a spec name, path or :class:`~vtcsuite.scenes.spec.Spec`) gives the clearance R0 of the
    visual-field figures (its focus distance)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = spec if hasattr(spec, "focus_distance_mm") else load_spec(spec)
    ctx = TheoryContext(spec, FieldView.from_spec(spec), str(out_dir))
    results = DEFINITION.compute(None, ctx, out_dir=out)
    _write_appendix_c_files(out, results["appendix_c"])
    write_metrics(out / "metrics.json", DEFINITION.metrics(results))
    v = ctx.view
    intro = [f"Made by `vtcsuite theory --out {out_dir}` from the {spec.name} spec (R0 = {v.R0_mm:g} mm); observer "
             f"speed {v.speed_mm_s:g} mm/s along +x (the VTC scales with it). Every figure is computed from the closed "
             "forms of `vtcsuite.analysis.cues` (Eqs. 1, 2, B7)."]
    write_report(DEFINITION, DEFINITION.report(results, ctx, intro=intro), out, markdown_name="README.md",
                 command=f"vtcsuite theory --out {out_dir}")
    return sorted(p for p in out.iterdir() if p.suffix in {".png", ".md", ".csv", ".html", ".json"})
