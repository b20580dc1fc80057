"""Figures of the navigation report (:mod:`vtcsuite.experiments.navigation_report`): each a
:class:`matplotlib.figure.Figure` (:func:`vtcsuite.reporting.new_figure`) drawn from runs and their
metrics, never from a file.

- :func:`summary_figure`: the headline, every world and controller at a glance: the minimum clearance
  against the target and the body radius, and the measured VTC's gain against the paper's claim.
- :func:`world_figure`: a world top-down with every controller's path and the zones around the observer.
- :func:`cues_figure`: the measured against the true VTC and TVTC of a ``"vtc"`` run.
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.analysis import cues
from vtcsuite.analysis.navigation import Thresholds, Zone, iso_vtc_range_mm, zone_field
from vtcsuite.analysis.navigation_metrics import GAIN_BAND, NOISE_BELOW, cue_errors, run_metrics
from vtcsuite.experiments.navigation import NavigationRun, StepRecord, controller_params
from vtcsuite.reporting import fmt, new_figure

__all__ = ["DPI", "STYLE", "ZONE_INSTANTS", "cues_figure", "summary_figure", "world_figure"]

#: Figure resolution.
DPI = 90

#: Colour and line style of each controller's path.
STYLE = {"vtc": ("tab:blue", "-"), "oracle": ("black", "--"), "ttc": ("tab:orange", "-.")}
#: Instants (fractions of the reference run's steps) at which the zones are drawn.
ZONE_INSTANTS = (0.0, 0.4, 0.75)


def _local_to_world(x_l, y_l, x0, y0, heading_deg):
    h = math.radians(heading_deg)
    c, s = math.cos(h), math.sin(h)
    return x0 + c * x_l - s * y_l, y0 + s * x_l + c * y_l


def _draw_zones(ax, world, step: StepRecord, thresholds: Thresholds, *, label: bool):
    """The zones (:func:`~vtcsuite.analysis.navigation.zone_field`) around the observer at ``step``'s
    start, its iso-VTC threshold curve, the zero-TVTC cone and its clearance circles."""
    R0 = float(world.camera.focus_distance_mm)
    v = float(step.speed_mm_s)
    theta = np.linspace(-89.5, 89.5, 181)
    Riso = iso_vtc_range_mm(thresholds.vtc_per_s, theta, R0, v)
    ext = 1.15 * float(np.nanmax(Riso))
    g = np.linspace(-ext, ext, 161)
    XL, YL = np.meshgrid(g, g)
    Z = zone_field(XL, YL, v, R0, thresholds)
    XW, YW = _local_to_world(XL, YL, step.x_mm, step.y_mm, step.heading_deg)
    for zone, colour in ((Zone.THREAT, "tab:red"), (Zone.PASSING, "gold")):
        m = (Z == int(zone)).astype(float)
        if m.any():
            ax.contourf(XW, YW, m, levels=[0.5, 1.5], colors=[colour], alpha=0.16)
    th = np.radians(theta)
    xw, yw = _local_to_world(Riso * np.cos(th), Riso * np.sin(th), step.x_mm, step.y_mm, step.heading_deg)
    ax.plot(xw, yw, "-", color="tab:red", lw=0.9, label="iso-VTC = threshold" if label else None)
    Rc = np.linspace(1.001 * R0, float(np.nanmax(Riso)), 60)
    tc = np.radians(cues.zero_tvtc_angle(Rc, R0))
    for sgn in (1, -1):
        xw, yw = _local_to_world(Rc * np.cos(sgn * tc), Rc * np.sin(sgn * tc), step.x_mm, step.y_mm, step.heading_deg)
        ax.plot(xw, yw, ":", color="tab:purple", lw=1.0, label="zero-TVTC cone" if (label and sgn == 1) else None)
    a = np.linspace(0, 2 * np.pi, 90)
    D = float(world.control.clearance_mm)
    ax.plot(step.x_mm + D * np.cos(a), step.y_mm + D * np.sin(a), "--", color="0.45", lw=0.7,
            label="target clearance" if label else None)
    rb = float(world.observer.body_radius_mm)
    ax.plot(step.x_mm + rb * np.cos(a), step.y_mm + rb * np.sin(a), "-", color="0.2", lw=0.8,
            label="body radius" if label else None)


def world_figure(world, runs: dict):
    """Top-down view of ``world`` with every run of ``runs`` (controller -> :class:`NavigationRun`)."""
    fig = new_figure(figsize=(10.0, 7.0))
    ax = fig.subplots()
    th = controller_params(world).thresholds
    ref = runs.get("vtc") or next(iter(runs.values()))
    decided = [s for s in ref.steps if s.turn_deg is not None] or ref.steps
    picks = sorted({min(len(decided) - 1, round(f * (len(decided) - 1))) for f in ZONE_INSTANTS})
    for k, i in enumerate(picks):
        _draw_zones(ax, world, decided[i], th, label=k == 0)
    for seg, w in zip(world.segments, world.walls):
        shade = str(round(0.15 + 0.6 * (1.0 - float(w.contrast)), 2))
        ax.plot(seg[:, 0], seg[:, 1], "-", color=shade, lw=5, solid_capstyle="butt", zorder=3)
        mx, my = seg.mean(axis=0)
        ax.annotate(f"{w.name} ({w.texture}" + (f", contrast {float(w.contrast):g}" if float(w.contrast) != 1 else "")
                    + ")", (mx, my), fontsize=7, color="0.1", ha="center", va="center", zorder=4,
                    xytext=(0, 9), textcoords="offset points")
    for c, run in runs.items():
        colour, ls = STYLE[c]
        p = run.path_xy_mm()
        m = run_metrics(run)
        lab = f"{c}: " + (f"collision at step {m['collision_step']}" if m["collision"] else
                          f"min clearance {m['min_clearance_mm']:.0f} mm")
        ax.plot(p[:, 0], p[:, 1], ls, color=colour, lw=1.8, label=lab, zorder=5)
        ax.plot(p[:, 0], p[:, 1], "o", color=colour, ms=2.2, zorder=5)
        if run.collision is not None:
            ax.plot(run.collision["x_mm"], run.collision["y_mm"], "X", color=colour, ms=11, mec="k", zorder=6)
        else:
            ax.plot(p[-1, 0], p[-1, 1], "s", color=colour, ms=6, mec="k", zorder=6)
        if c != "oracle":
            bad = [f.point_mm for s in run.steps for f in s.fixations if f.point_mm is not None and f.zone != f.zone_true]
            if bad:
                b = np.array(bad)
                ax.plot(b[:, 0], b[:, 1], "x", color=colour, ms=5, mew=1.2, zorder=6,
                        label=f"{c}: measured zone != true zone ({len(bad)} fixations)")
    ax.set_aspect("equal")
    seg = world.segments.reshape(-1, 2)
    pad = 0.06 * float(np.ptp(seg, axis=0).max())
    ax.set_xlim(seg[:, 0].min() - pad, seg[:, 0].max() + pad)
    ax.set_ylim(seg[:, 1].min() - pad, seg[:, 1].max() + pad)
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    s = ref.settings
    ax.set_title(f"{ref.world}: paths (square: end, X: collision)\nzones around the VTC controller at steps "
                 f"{', '.join(str(decided[i].step) for i in picks)} (red THREAT, yellow PASSING, white: R <= R0)\nVTC threshold {s['vtc_threshold_per_s']:.3g} 1/s "
                 f"(clearance {s['clearance_mm']:g} mm at {s['cruise_speed_mm_s']:g} mm/s), R0 {s['R0_mm']:g} mm",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.25)
    fig.subplots_adjust(left=0.08, right=0.67, bottom=0.08, top=0.91)
    return fig


def cues_figure(run: NavigationRun):
    """Measured against true cues of a ``"vtc"`` run: (a) the VTC per step and fixation direction, (b) measured
    against true VTC over every fixation with the fitted gain, (c) the same for the TVTC."""
    import matplotlib
    fig = new_figure(figsize=(10.0, 7.5))
    gs = fig.add_gridspec(2, 2, height_ratios=(1.0, 1.1))
    ax = fig.add_subplot(gs[0, :])
    dirs = run.settings["directions_deg"]
    cmap = matplotlib.colormaps["viridis"]
    thr = run.settings["vtc_threshold_per_s"]
    decided = [s for s in run.steps if s.fixations]
    t = np.array([s.t_s + run.settings["frames_per_step"] * run.settings["dt_s"] for s in decided])
    tv = np.array([[f.vtc_true_per_s for f in s.fixations] for s in decided], float).reshape(len(decided), -1)
    mv = np.array([[f.vtc_per_s for f in s.fixations] for s in decided], float).reshape(len(decided), -1)
    top, lo = 3.0 * thr, -1.5 * thr
    for i, d in enumerate(dirs):
        col = cmap(i / max(1, len(dirs) - 1))
        ax.plot(t, np.clip(tv[:, i], lo, top), "-", color=col, lw=1.4, label=f"{d:+g} deg true")
        y = mv[:, i]
        inside = (y >= lo) & (y <= top)
        ax.plot(t[inside], y[inside], "o", color=col, ms=3.5, mfc="none", label=f"{d:+g} deg measured")
        out = np.isfinite(y) & ~inside
        if out.any():
            ax.plot(t[out], np.clip(y[out], lo, top), "^", color=col, ms=4)
    ax.axhline(thr, color="tab:red", lw=0.9, ls="--", label="VTC threshold")
    ax.set_ylim(lo, top)
    ax.set_ylabel("VTC (1/s)")
    ax.set_xlabel("time of the step's last frame (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    e = cue_errors(run)
    ax.set_title(f"(a) {run.world}, vtc controller: measured (circles; triangles: beyond the axis, true lines clipped) "
                 "and true VTC per fixation direction", fontsize=9)
    fx = [f for s in decided for f in s.fixations if f.point_mm is not None]
    for k, (tk, mk, name, unit) in enumerate((("vtc_true_per_s", "vtc_per_s", "VTC", "1/s"),
                                               ("tvtc_true_per_s2", "tvtc_per_s2", "TVTC", "1/s^2"))):
        bx = fig.add_subplot(gs[1, k])
        x = np.array([getattr(f, tk) for f in fx], float)
        y = np.array([getattr(f, mk) for f in fx], float)
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        lim = 4.0 * thr if name == "VTC" else max(float(np.percentile(np.abs(x), 90)) * 2.0 if x.size else 1.0, 1e-9)
        bx.plot(np.clip(x, -lim, lim), np.clip(y, -lim, lim), "o", ms=3, mfc="none", color="tab:blue", alpha=0.7)
        bx.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="measured = true")
        if name == "VTC" and math.isfinite(e["gain"]):
            bx.plot([-lim, lim], [-lim * e["gain"], lim * e["gain"]], "-", color="tab:orange", lw=1.2,
                    label=f"fitted gain {e['gain']:.2f} ({e['n_gain']} fixations)")
            bx.axvline(thr, color="tab:red", lw=0.8, ls="--", label="threshold")
            bx.axhline(thr, color="tab:red", lw=0.8, ls="--")
            bx.axvspan(GAIN_BAND[0] * thr, GAIN_BAND[1] * thr, color="tab:orange", alpha=0.08,
                       label="band of the gain fit")
        bx.set_xlim(-lim if name == "TVTC" else -0.5 * thr, lim)
        bx.set_ylim(-lim, lim)
        bx.set_xlabel(f"true {name} ({unit})")
        bx.set_ylabel(f"measured {name} ({unit})")
        bx.grid(alpha=0.3)
        bx.legend(fontsize=6.5, loc="upper left")
        extra = (f"noise {e['noise_per_s']:.3f} 1/s where the true VTC < {NOISE_BELOW:g} x threshold" if name == "VTC"
                 else f"sign agrees in {fmt(e['tvtc_sign_agreement'], True)} of {e['n_tvtc']} where both VTCs > threshold")
        bx.set_title(f"({'bc'[k]}) {name} of every fixation (beyond the axes: at the edge)\n{extra}", fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.84, bottom=0.08, top=0.95, hspace=0.45, wspace=0.28)
    return fig



def summary_figure(worlds: dict, across: dict):
    """The report's headline figure. (a) Per world, each controller's minimum clearance (bar) and mean
    clearance (dot) against the target clearance and the body radius (a collision: a cross at zero);
    (b) per world, the measured VTC's gain against the truth (:func:`~vtcsuite.analysis.navigation_metrics.cue_errors`)
    against the paper's claim, with the danger fixations the VTC controller measured SAFE.

    ``worlds``: name -> the world's entry of ``metrics.json``
    (:func:`~vtcsuite.analysis.navigation_metrics.world_entry`); ``across``: its
    :func:`~vtcsuite.analysis.navigation_metrics.across_worlds`.
    """
    fig = new_figure(figsize=(11.0, 4.4))
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": (1.6, 1.0)})
    names = list(worlds)
    x = np.arange(len(names))
    ctrl = [c for c in across["controllers"] if any(c in worlds[w]["controllers"] for w in names)]
    width = 0.8 / max(1, len(ctrl))
    for k, c in enumerate(ctrl):
        colour, _ = STYLE[c]
        xs = x - 0.4 + width * (k + 0.5)
        ms = [worlds[w]["controllers"].get(c) for w in names]
        mins = [m["min_clearance_mm"] if m and not m["collision"] else 0.0 for m in ms]
        ax.bar(xs, mins, width * 0.9, color=colour, alpha=0.75, label=c)
        ax.plot(xs, [m["mean_clearance_mm"] if m else math.nan for m in ms], "o", color=colour, mec="k", ms=4)
        hit = [i for i, m in enumerate(ms) if m and m["collision"]]
        if hit:
            ax.plot(xs[hit], np.zeros(len(hit)), "X", color=colour, mec="k", ms=10, label=f"{c}: collision (at 0)")
    targets = sorted({t for c in ctrl for t in across["controllers"][c]["clearance_target_mm"]})
    for t in targets:
        ax.axhline(t, color="0.3", ls="--", lw=0.9, label=f"target {t:g} mm")
    radii = sorted({float(worlds[w]["settings"]["body_radius_mm"]) for w in names})
    for r in radii:
        ax.axhline(r, color="tab:red", ls="-", lw=0.9, label=f"body radius {r:g} mm")
    ax.set_xticks(x, [w.removeprefix("world_") for w in names], fontsize=8)
    ax.set_ylabel("clearance to the nearest wall (mm)")
    ax.set_title("(a) minimum (bars) and mean (dots) clearance per world and controller", fontsize=9)
    ax.grid(alpha=0.25, axis="y")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=6, frameon=False)
    gain = dict(across["gains"])
    gx = [i for i, w in enumerate(names) if w in gain]
    gv = [gain[names[i]] for i in gx]
    bx.bar(gx, gv, 0.6, color=STYLE["vtc"][0], alpha=0.75)
    claim = across["claimed_gain"]
    bx.axhline(claim, color="k", lw=1.0, label=f"the paper's claim: gain {claim:g}")
    for i, g in zip(gx, gv):
        ce = worlds[names[i]]["cue_errors"]
        bx.annotate(f"{g:.2f}\nmissed {ce['missed']}/{ce['danger']}", (i, g), textcoords="offset points",
                    xytext=(0, 3), ha="center", va="bottom", fontsize=7)
    bx.set_xticks(x, [w.removeprefix("world_") for w in names], fontsize=8)
    bx.set_ylim(0, 1.35 * max([claim, *gv]))
    bx.set_ylabel("measured VTC / true VTC (gain)")
    bx.set_title(f"(b) vtc: gain of the measured VTC ({GAIN_BAND[0]:g}-{GAIN_BAND[1]:g} x threshold)\n"
                 "and danger fixations measured SAFE", fontsize=9)
    bx.grid(alpha=0.25, axis="y")
    bx.legend(fontsize=7, loc="upper left")
    bx.set_xlim(-0.6, len(names) - 0.4)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.2, top=0.87, wspace=0.25)
    return fig
