"""Defocus datasets for depth-from-defocus users: the committed examples and the slanted-plane study
(``vtcsuite dfd-report``, ``reports/datasets/``).

1. **Example datasets** (committed under ``OUT/examples/``, each verifiable with ``vtcsuite verify``):
   a slanted plane (``scenes/dfd_slanted.toml``, its first frames), the two-plane occlusion scene
   (``dfd_occlusion``) and the 10-slice focal stack (``dfd_focal_stack``), 128 px, every companion
   channel; a figure shows image, depth, signed CoC and all-in-focus side by side.
2. **The slanted-plane study**: the whole ``dfd_slanted`` approach (rendered into the work folder,
   not committed) analysed in 3 x 3 windows, each window's measured VTC against the theory at the
   depth its centre sees; beside it the same windows on a fronto-parallel plane at the same centre
   distance, rendered by the noise-free reference (a control that separates what the slant does from
   what a small off-centre window does under the looming image flow).

Every number in the report comes from these datasets; the command regenerates all of it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtcsuite.analysis.scene_pipeline import analyze_scene_dataset
from vtcsuite.datasets import dataset_stale_reason, open_scene, read_exr, read_manifest, verify_dataset
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.reporting import (
    Column,
    FigureRef,
    KeyResult,
    ReportDefinition,
    ReportSection,
    Table,
    fmt,
    new_figure,
    save_figure,
    write_metrics,
    write_report,
)
from vtcsuite.scenes.scene import load_scene_spec
from vtcsuite.scenes.windows import Window

__all__ = ["DEFINITION", "EXAMPLES", "NEAR_ONE", "coc_consistency", "findings", "slanted_study", "window_rows",
           "write_dfd_report"]

#: name -> (built-in spec, overrides): the committed example datasets.
EXAMPLES = {
    "slanted": ("dfd_slanted", {"motion.frames": 3}),
    "occlusion": ("dfd_occlusion", {}),
    "focal_stack": ("dfd_focal_stack", {}),
}
DPI = 110


def _spec(name: str, overrides: dict):
    s = load_scene_spec(name)
    return s.with_overrides(overrides) if overrides else s


def _render(spec, out: Path, progress: bool) -> dict:
    """Render (or resume) an example; one made by an older method is this report's own output, re-rendered
    whole (render refuses to add frames of the current method to it)."""
    m = read_manifest(out) if (out / "manifest.json").is_file() else None
    stale = m is not None and m.get("spec_digest") == spec.digest and dataset_stale_reason(m) is not None
    return render_scene_dataset(spec, out, progress=progress, stream=sys.stderr, overwrite=stale)


# -- the figures --------------------------------------------------------------------------------
def _channels_figure(path: Path, examples: dict) -> Path:
    """Rows: one frame of each example; columns: image, depth.Z, coc_px, all-in-focus."""
    rows = []
    for name, root in examples.items():
        spec, frames, _ = open_scene(root)
        if spec.scene_type == "focal stack":  # the slice focused nearest the occluder: its CoC crosses zero
            occ = spec.occluders[0].distance_mm if spec.occluders else spec.background.distance_mm
            j = int(np.argmin([abs(f - occ) for f in spec.focus_distances_mm]))
            key, path_, attrs = [f for f in frames if f[0][1] == j][0]
        else:
            key, path_, attrs = frames[0]
        ch = read_exr(path_, channels=("Y", "depth.Z", "coc_px", "aif.Y"))[0]
        rows.append((name, spec, attrs, ch))
    fig = new_figure(figsize=(11.5, 2.9 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 4, squeeze=False)
    for r, (name, spec, attrs, ch) in enumerate(rows):
        coc = ch["coc_px"]
        if coc.min() < 0 < coc.max():  # both sides of the focal plane: a diverging map centred on 0
            lim = float(np.max(np.abs(coc)))
            coc_panel = ("coc_px (signed)", coc, "RdBu_r", -lim, lim, "px (< 0: in front of R0)")
        else:  # one side only: its own range, so that the variation shows
            side = "behind" if coc.max() > 0 else "in front of"
            coc_panel = ("coc_px (signed)", coc, "magma", None, None, f"px (all {side} R0)")
        panels = [("Y (thin lens)", ch["Y"], "gray", None, None, ""),
                  ("depth.Z", ch["depth.Z"], "viridis", None, None, "mm"),
                  coc_panel,
                  ("aif.Y (pinhole)", ch["aif.Y"], "gray", None, None, "")]
        for c, (title, img, cmap, lo, hi, unit) in enumerate(panels):
            ax = axes[r, c]
            im = ax.imshow(img, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if unit:
                fig.colorbar(im, ax=ax, shrink=0.8, label=unit)
            if c == 0:
                ax.set_ylabel(f"{name}\n({spec.scene_type})")
            ax.set_title(title if r == 0 else "", fontsize=10)
        axes[r, 0].set_xlabel(f"focus {attrs['focus_distance_mm']:g} mm, frame {attrs['frame_index']}", fontsize=8)
    return save_figure(fig, path, dpi=DPI)


def _stack_figure(path: Path, root: Path) -> Path:
    """The focal stack: every slice, and the signed CoC of the plate and of the wall against focus."""
    spec, frames, _ = open_scene(root)
    n = len(frames)
    fig = new_figure(figsize=(1.35 * n, 4.4), layout="constrained")
    grid = fig.add_gridspec(2, n, height_ratios=[1, 1.3])
    R0 = np.array(spec.focus_distances_mm)
    for k, (key, p, attrs) in enumerate(frames):
        ax = fig.add_subplot(grid[0, k])
        ax.imshow(read_exr(p)[0], cmap="gray", interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{attrs['focus_distance_mm']:g} mm", fontsize=8)
    ax = fig.add_subplot(grid[1, :])
    fine = np.geomspace(R0.min(), R0.max(), 200)
    depths = [("wall", spec.background.distance_mm)] + [(f"plate {i}", o.distance_mm)
                                                          for i, o in enumerate(spec.occluders)]
    for label, Z in depths:
        ax.plot(fine, [spec.coc_px(Z, f) for f in fine], label=f"{label} (Z = {Z:g} mm)")
        ax.plot(R0, [spec.coc_px(Z, f) for f in R0], "o", color=ax.lines[-1].get_color())
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xscale("log")
    ax.set_xlabel("focus distance R0 (mm)")
    ax.set_ylabel("signed CoC a f_px (1/R0 - 1/Z) (px)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=DPI)


def _study_figure(path: Path, study: dict) -> Path:
    """Per window: measured VTC (slanted and control) and the theory against time (``study``: the
    ``results`` and ``control_results`` per window, and the times ``t_s``)."""
    res = study["results"]
    ctl = {r["name"]: r for r in study["control_results"]}
    n = int(round(len(res) ** 0.5))
    fig = new_figure(figsize=(10.5, 8.4), layout="constrained")
    axes = fig.subplots(n, n, squeeze=False, sharex=True)
    t = np.asarray(study["t_s"])
    for k, r in enumerate(res):
        ax = axes[k // n, k % n]
        ax.plot(t, r["vtc_theory"], "k-", lw=1.2, label="theory at the window's Z")
        ax.plot(t, r["vtc_measured"], "o", ms=3, label="slanted, Mitsuba (debiased)")
        ax.plot(t, ctl[r["name"]]["vtc_measured"], "x", ms=3, label="fronto control, reference")
        m = r["metrics"]
        ax.set_title(f"{r['name']}: Z {np.nanmin(r['Z_mm']):.0f}-{np.nanmax(r['Z_mm']):.0f} mm, "
                     f"ratio {fmt(m['vtc_ratio_median'])}", fontsize=8)
        rng = r["eval_range_rule"]["eval_range_mm"]
        if rng is not None:
            z = np.asarray(r["Z_mm"])
            sel = (z >= rng[0]) & (z <= rng[1])
            if sel.any():
                ax.axvspan(t[sel].min(), t[sel].max(), color="0.9", zorder=0)
        ax.grid(alpha=0.3)
        if k % n == 0:
            ax.set_ylabel("VTC (1/s)")
        if k // n == n - 1:
            ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7)
    return save_figure(fig, path, dpi=DPI)


# -- the slanted-plane study ----------------------------------------------------------------------
def slanted_study(work: Path, *, progress: bool = True, overrides: dict | None = None) -> dict:
    """Render and analyse the slanted approach and its fronto-parallel control (resumable in ``work``)."""
    spec = _spec("dfd_slanted", overrides or {})
    _render(spec, work / "slanted", progress)
    # The control: the same camera, windows and motion, the plane turned fronto-parallel at the depth the
    # slanted plane has on the optical axis, rendered noise-free by the reference renderer.
    control = spec.with_overrides({"background.slant_deg": [0.0, 0.0], "render.renderer": "reference",
                                   "background.texel_mm": spec.plates()[0].texel_mm})
    _render(control, work / "fronto", progress)
    a = analyze_scene_dataset(work / "slanted")
    b = analyze_scene_dataset(work / "fronto")
    # one window over the whole frame (inside the offsets), theory at the depth on the optical axis
    q = spec.iqm
    whole = [Window("whole frame", (q.Lr, spec.height_px - q.Lr, q.Lc, spec.width_px - q.Lc))]
    wa = analyze_scene_dataset(work / "slanted", windows=whole)
    wb = analyze_scene_dataset(work / "fronto", windows=whole)
    return {"slanted": a, "fronto": b, "slanted_whole": wa, "fronto_whole": wb,
            "t_s": [k[0] for k in spec.kinematics()], "spec": spec}


#: A median VTC ratio within this of 1 counts as tracking the theory.
NEAR_ONE = 0.1
#: The keys of ``windows.csv``, in order.
WINDOW_CSV_KEYS = ("window", "centre", "Z", "n_frames", "vtc_ratio_median", "vtc_ratio_median_abs_err",
                   "tvtc_sign_agreement", "ctl_ratio", "ctl_err")


# -- the sections' computations (pure: from the rendered datasets' analyses) --------------------------
def coc_consistency(root: Path) -> dict:
    """The signed CoC channel of every frame of a scene dataset against the thin-lens formula
    a f_px (1/R0 - 1/Z) applied to its depth channel: the largest absolute difference (px) and the
    pixel count."""
    spec, frames, _ = open_scene(root)
    worst, n = 0.0, 0
    for _, path, attrs in frames:
        ch = read_exr(path, channels=("depth.Z", "coc_px"))[0]
        want = spec.coc_px(ch["depth.Z"], attrs["focus_distance_mm"])
        worst = max(worst, float(np.max(np.abs(ch["coc_px"].astype(np.float64) - want))))
        n += ch["coc_px"].size
    return {"coc_max_abs_err_px": worst, "pixels": n}


def window_rows(study: dict) -> list:
    """One row per window (and the whole frame) of the slanted plane, beside the fronto control's."""
    ctl = {r["window"]: r for r in study["fronto"]["slices"][0]["rows"] + study["fronto_whole"]["slices"][0]["rows"]}
    rows = []
    for r in study["slanted"]["slices"][0]["rows"] + study["slanted_whole"]["slices"][0]["rows"]:
        c = ctl[r["window"]]
        rows.append({**r, "centre": f"({r['centre_col_px']:.0f}, {r['centre_row_px']:.0f})",
                     "Z": f"{r['Z_min_mm']:.0f}-{r['Z_max_mm']:.0f}", "ctl_ratio": c["vtc_ratio_median"],
                     "ctl_err": c["vtc_ratio_median_abs_err"]})
    return rows


def _span_of(values) -> list | None:
    v = np.array([np.nan if x is None else x for x in values], float)
    return [float(np.nanmin(v)), float(np.nanmax(v))] if np.isfinite(v).any() else None


def _near_one(rows, tol=NEAR_ONE) -> list:
    return [r["window"] for r in rows if r["vtc_ratio_median"] is not None and abs(r["vtc_ratio_median"] - 1) <= tol]


def findings(study: dict) -> dict:
    """The study's findings as numbers: whole frame and per-window ratios and errors (slanted and control),
    the window size, the largest image flow at a window centre, the TVTC sign agreement, which windows track
    the theory (median ratio within :data:`NEAR_ONE` of 1) and the control's whole-frame evaluation range."""
    spec = study["spec"]
    rows, ctl = study["slanted"]["slices"][0]["rows"], study["fronto"]["slices"][0]["rows"]
    ws, wc = study["slanted_whole"]["slices"][0]["rows"][0], study["fronto_whole"]["slices"][0]["rows"][0]
    err = np.array([r["vtc_ratio_median_abs_err"] for r in rows], float)
    res = study["slanted"]["slices"][0]["results"]
    w, h = (int(v) for v in np.median([[r["box_px"][3] - r["box_px"][2], r["box_px"][1] - r["box_px"][0]]
                                       for r in res], axis=0))
    # image flow of a window centre per frame: a point r px off the principal point moves by about
    # r * step / Z px per frame as the camera advances (Z the depth it sees)
    cx, cy = 0.5 * spec.width_px, 0.5 * spec.height_px
    flow = max(float(np.hypot(r["centre_px"][0] - cx, r["centre_px"][1] - cy) * spec.motion.step_mm
                     / np.nanmin(r["Z_mm"])) for r in res)
    factor = float(np.nanmedian(err) / ws["vtc_ratio_median_abs_err"]) if ws["vtc_ratio_median_abs_err"] else None
    whole = study["fronto_whole"]["slices"][0]["results"][0]
    rng = whole["eval_range_rule"]["eval_range_mm"]
    z = np.asarray(whole["Z_mm"], float)
    sel = (z >= rng[0]) & (z <= rng[1]) if rng else np.zeros(z.shape, bool)
    b = np.asarray(whole["blur_radius_px"], float)[sel]
    return {
        "whole_slanted": {k: ws[k] for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "tvtc_sign_agreement")},
        "whole_control": {k: wc[k] for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "tvtc_sign_agreement")},
        "n_windows": len(rows), "window_px": [w, h],
        "ratio_span": _span_of(r["vtc_ratio_median"] for r in rows),
        "control_ratio_span": _span_of(r["vtc_ratio_median"] for r in ctl),
        "err_span": _span_of(err), "control_err_span": _span_of(r["vtc_ratio_median_abs_err"] for r in ctl),
        "err_factor": factor, "max_flow_px_per_frame": flow,
        "tvtc_span": _span_of(r["tvtc_sign_agreement"] for r in rows),
        "near_one": _near_one(rows + [ws]), "control_near_one": _near_one(ctl + [wc]), "near_one_tol": NEAR_ONE,
        "control_eval_range_mm": list(rng) if rng else None,
        "control_blur_px": [float(b.min()), float(b.max())] if sel.any() else None,
        "offset_px": max(spec.iqm.Lc, spec.iqm.Lr),
    }


def _span(span, pct=False) -> str:
    return f"{fmt(span[0], pct=pct)}-{fmt(span[1], pct=pct)}" if span else "n/a"


def _names(names) -> str:
    return ", ".join(names) if names else "none"


def _findings_text(f: dict) -> str:
    ws, wc = f["whole_slanted"], f["whole_control"]
    w, h = f["window_px"]
    return (f"Findings (every number from the analyses above). Whole frame (one window, theory at the depth on the "
            f"optical axis): median VTC ratio {fmt(ws['vtc_ratio_median'])} on the slanted plane and "
            f"{fmt(wc['vtc_ratio_median'])} on the fronto control, per-frame median abs(ratio - 1) "
            f"{fmt(ws['vtc_ratio_median_abs_err'], pct=True)} and {fmt(wc['vtc_ratio_median_abs_err'], pct=True)}. "
            f"In {f['n_windows']} windows of about {w} x {h} px: median ratios {_span(f['ratio_span'])} "
            f"(slanted) and {_span(f['control_ratio_span'])} (control); per-frame median abs(ratio - 1) "
            f"{_span(f['err_span'], pct=True)} and {_span(f['control_err_span'], pct=True)}, a median "
            f"{fmt(f['err_factor'], digits=1)} times the whole frame's. The control has no Monte Carlo noise and all its "
            "windows see one range, so its spread is neither render noise nor the slant. The likely cause is what so small "
            f"a window holds: few texture features, which the looming flow moves through it (up to "
            f"{f['max_flow_px_per_frame']:.1f} px per frame at the window centres), changing its IQM for reasons other "
            f"than the blur. The TVTC sign agrees with the theory on {_span(f['tvtc_span'], pct=True)} of the evaluated "
            f"frames per window (chance is 50 %). Median ratio within {fmt(f['near_one_tol'], pct=True)} of 1: "
            f"{_names(f['near_one'])} on the slanted plane, {_names(f['control_near_one'])} on the control. "
            + _whole_frame_note(f))


def _whole_frame_note(f: dict) -> str:
    r = f["whole_control"]["vtc_ratio_median"]
    rng, b = f["control_eval_range_mm"], f["control_blur_px"]
    if r is not None and abs(r - 1) > f["near_one_tol"] and b is not None:
        return (f"The whole frame is already at {fmt(r)} in the noise-free control: over its evaluation range (Z "
                f"{rng[0]:.0f}-{rng[1]:.0f} mm, blur {b[0]:.1f}-{b[1]:.1f} px against offsets max(Lc, Lr) = "
                f"{f['offset_px']} px) the IQM-VTC link is weak before the frame is cut into windows, which add the "
                "scatter above.")
    return f"The whole frame tracks the theory in the control ({fmt(r)}); the windows add the scatter above."


def _stack_text(spec) -> str:
    """What the focal-stack figure shows, from its spec: which surfaces pass through focus."""
    R0 = spec.focus_distances_mm
    surfaces = [("plate", o.distance_mm) for o in spec.occluders] + [("wall", spec.background.distance_mm)]
    inside = [f"the {n} ({z:g} mm)" for n, z in surfaces if R0[0] <= z <= R0[-1]]
    words = {1: "one", 2: "two", 3: "three", 10: "ten"}
    n = words.get(len(R0), str(len(R0)))
    return (f"The focal stack: the occlusion scene at {n} focus distances, {R0[0]:g}-{R0[-1]:g} mm; "
            + (f"{' and '.join(inside)} each pass through focus, and the sign of their CoC flips there."
               if inside else "no surface passes through focus."))


@dataclass(frozen=True)
class DatasetsContext:
    """What the sections read beside the datasets: the slanted spec and the focal-stack spec."""

    slanted: object
    focal_stack: object


def examples_result(inputs: dict) -> dict:
    """The example datasets: frames, bytes and the CoC-channel check of each, and their folders."""
    return {"sizes": {k: {"frames": v[0], "bytes": v[1], **inputs["coc_checks"][k]}
                      for k, v in inputs["sizes"].items()},
            "roots": {k: str(v) for k, v in inputs["examples"].items()}, "clean": dict(inputs["clean"])}


def _examples_figures(res: dict, ctx, out: Path) -> None:
    roots = {k: Path(v) for k, v in res["roots"].items()}
    _channels_figure(out / "channels.png", roots)
    _stack_figure(out / "focal_stack.png", roots["focal_stack"])


def _examples_key_results(res: dict, ctx) -> list:
    sizes = res["sizes"]
    n_clean = sum(res["clean"].values())
    frames = sum(v["frames"] for v in sizes.values())
    worst = max(v["coc_max_abs_err_px"] for v in sizes.values())
    pixels = sum(v["pixels"] for v in sizes.values())
    return [KeyResult(f"{len(sizes)} example datasets ({frames} frames, {sum(v['bytes'] for v in sizes.values()) / 1e6:.1f}"
                      f" MB): {n_clean} of {len(sizes)} verify; their coc_px channel equals a f_px (1/R0 - 1/Z) of "
                      f"their depth.Z channel within {worst:.1e} px over {pixels} pixels",
                      "verify, channels consistent" if n_clean == len(sizes) else "do not verify")]


def _examples_format(res: dict, ctx) -> list:
    sizes = res["sizes"]
    total = sum(v["bytes"] for v in sizes.values())
    ex_rows = [{"name": f"[{k}](examples/{k}/)", "spec": f"`scenes/{EXAMPLES[k][0]}.toml`"
                + (f" with {', '.join(f'{a} = {b}' for a, b in EXAMPLES[k][1].items())}" if EXAMPLES[k][1] else ""),
                "frames": v["frames"], "size": f"{v['bytes'] / 1e6:.2f} MB",
                "coc": f"{v['coc_max_abs_err_px']:.1e}"} for k, v in sizes.items()]
    return [
        f"Three scene datasets at 128 px, {total / 1e6:.1f} MB in all, each with the thin-lens image `Y` "
        "and its two half-budget renders `Y_a`, `Y_b` (Mitsuba, multijitter), the depth `depth.Z` (mm, along "
        "the optical axis, at each pixel centre), the signed blur radius `coc_px` = a f_px (1/R0 - 1/Z) (px, "
        "> 0 behind the focal plane) and the all-in-focus `aif.Y` (exact reference pinhole where every plate "
        "is fronto-parallel, an 8 x 8 sub-pixel grid through the plate's homography for the slanted plane: "
        "noise-free, header `aif_method`, `aif_supersample`). `vtcsuite verify reports/datasets/examples/NAME` checks each.",
        FigureRef("channels.png", "image, depth, CoC and all-in-focus of each example"),
        _stack_text(ctx.focal_stack),
        FigureRef("focal_stack.png", "focal stack slices and the signed CoC against focus"),
        Table([Column("dataset", "name", align="left"), Column("spec", "spec", align="left"),
               Column("frames", "frames"), Column("size", "size"),
               Column("max abs(coc_px - a f_px (1/R0 - 1/Z)) (px)", "coc")], ex_rows)]


def _slanted_result(inputs: dict) -> dict:
    study = inputs["study"]
    return {"rows": window_rows(study), "findings": findings(study), "t_s": study["t_s"],
            "results": study["slanted"]["slices"][0]["results"],
            "control_results": study["fronto"]["slices"][0]["results"]}


def _slanted_metrics(res: dict) -> dict:
    return {r["window"]: {k: r[k] for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "tvtc_sign_agreement",
                                            "n_frames")}
            for r in res["rows"] if r["window"] != "whole frame"}


def _ratio_figure(res: dict, ctx, out: Path) -> None:
    """The summary figure: each window's median VTC ratio, slanted and control, against 1 +- NEAR_ONE."""
    rows = res["rows"]
    x = np.arange(len(rows))
    fig = new_figure(figsize=(8, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.axhspan(1 - NEAR_ONE, 1 + NEAR_ONE, color="0.9", label=f"within {100 * NEAR_ONE:g} % of theory")
    ax.axhline(1, color="k", lw=0.8)
    nan = float("nan")
    ax.plot(x, [nan if r["vtc_ratio_median"] is None else r["vtc_ratio_median"] for r in rows], "o", ms=7,
            label="slanted plane, Mitsuba (debiased)")
    ax.plot(x, [nan if r["ctl_ratio"] is None else r["ctl_ratio"] for r in rows], "x", ms=7, mew=2,
            label="fronto control, reference")
    ax.set_xticks(x, [r["window"] for r in rows], fontsize=8)
    ax.set_ylabel("median VTC ratio (measured / theory)")
    ax.set_title("Per-window VTC against theory: slanted plane and its fronto-parallel control", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower left")
    save_figure(fig, out / SUMMARY_FIGURE, dpi=DPI)


def _slanted_figures(res: dict, ctx, out: Path) -> None:
    _study_figure(out / "slanted_vtc.png", res)
    _ratio_figure(res, ctx, out)


def _slanted_key_results(res: dict, ctx) -> list:
    f = res["findings"]
    ws, wc = f["whole_slanted"], f["whole_control"]
    tol = f["near_one_tol"]

    def verdict(r):
        return "tracks the theory" if r is not None and abs(r - 1) <= tol else "below the theory" if r is not None and r < 1 \
            else "above the theory" if r is not None else "n/a"

    n_near = len([n for n in f["near_one"] if n != "whole frame"])
    return [
        KeyResult(f"whole frame: median VTC ratio {fmt(ws['vtc_ratio_median'])} on the slanted plane, "
                  f"{fmt(wc['vtc_ratio_median'])} on the noise-free fronto control (per-frame median abs(ratio - 1) "
                  f"{fmt(ws['vtc_ratio_median_abs_err'], pct=True)} and {fmt(wc['vtc_ratio_median_abs_err'], pct=True)})",
                  verdict(ws["vtc_ratio_median"])),
        KeyResult(f"{f['n_windows']} windows of about {f['window_px'][0]} x {f['window_px'][1]} px: median ratios "
                  f"{_span(f['ratio_span'])}, {n_near} of {f['n_windows']} within {fmt(tol, pct=True)} of 1; per-frame "
                  f"median abs(ratio - 1) {_span(f['err_span'], pct=True)}", "windows scatter"),
        KeyResult(f"TVTC sign agreement per window {_span(f['tvtc_span'], pct=True)} of the evaluated frames "
                  "(chance is 50 %)", "at chance"),
    ]


def _slanted_format(res: dict, ctx) -> list:
    spec = ctx.slanted
    table = Table([Column("window", "window", align="left"), Column("centre (col, row) px", "centre"),
                   Column("Z seen (mm)", "Z"), Column("frames evaluated", "n_frames"),
                   Column("median VTC ratio (slanted)", "vtc_ratio_median"),
                   Column("median abs(ratio - 1)", "vtc_ratio_median_abs_err", fmt=lambda v: fmt(v, pct=True)),
                   Column("TVTC sign agreement", "tvtc_sign_agreement", fmt=lambda v: fmt(v, pct=True)),
                   Column("median VTC ratio (fronto control)", "ctl_ratio"),
                   Column("control abs(ratio - 1)", "ctl_err", fmt=lambda v: fmt(v, pct=True))], res["rows"])
    return [
        f"`scenes/dfd_slanted.toml`: a plane turned {spec.background.slant_deg[1]:g} deg about the vertical "
        f"axis (its right side nearer), {spec.background.distance_mm:g} mm away on the axis, approached "
        f"by {spec.motion.step_mm:g} mm per frame over {spec.motion.frames} frames (camera focused at R0 = "
        f"{spec.focus_distances_mm[0]:g} mm, aperture {spec.aperture_radius_mm:g} mm, {spec.width_px} px, "
        f"{spec.render.spp} spp as two halves, debiased IQM, Lc = {spec.iqm.Lc}, Lr = {spec.iqm.Lr}). Each "
        "window's theory uses the depth its centre sees and that depth's exact rate (for a slanted plane "
        "not the camera's speed: Zdot = -v n_z / (n . d)); the ratio is measured VTC / theoretical VTC over "
        "the window's evaluation range (blur at least the margin, estimator started; grey in the figure). "
        "The fronto control renders the same windows and motion on a fronto-parallel plane at the "
        "slanted plane's axial distance, noise-free. Data: [windows.csv](windows.csv).",
        FigureRef("slanted_vtc.png", "measured and theoretical VTC per window"),
        table]


def _control_result(inputs: dict, results: dict) -> dict:
    ctl = inputs["study"]["fronto"]["slices"][0]["rows"]
    return {"windows": {r["window"]: {"vtc_ratio_median": r["vtc_ratio_median"]} for r in ctl},
            "findings": results["slanted_windows"]["findings"]}


def _control_key_results(res: dict, ctx) -> list:
    f = res["findings"]
    n_near = len([n for n in f["control_near_one"] if n != "whole frame"])
    return [KeyResult(f"noise-free fronto control, same windows at one range: median ratios "
                      f"{_span(f['control_ratio_span'])}, {n_near} of {f['n_windows']} windows within "
                      f"{fmt(f['near_one_tol'], pct=True)} of 1", "scatter from the small windows, not the slant")]


DEFINITION = ReportDefinition(
    name="datasets",
    title="Defocus datasets: companion channels, scenes beyond one plane, windows",
    sections=(
        ReportSection(key="examples", title="Example datasets",
                      compute=lambda inputs, ctx, results: examples_result(inputs), format=_examples_format,
                      metrics=lambda res: res["sizes"], figures=_examples_figures, key_results=_examples_key_results),
        ReportSection(key="slanted_windows", title="Slanted plane: measured against theoretical VTC per window",
                      compute=lambda inputs, ctx, results: _slanted_result(inputs), format=_slanted_format,
                      metrics=_slanted_metrics, figures=_slanted_figures, key_results=_slanted_key_results),
        ReportSection(key="fronto_control_windows", title="Findings: the slanted plane against its fronto-parallel control",
                      compute=lambda inputs, ctx, results: _control_result(inputs, results),
                      format=lambda res, ctx: [_findings_text(res["findings"])], metrics=lambda res: res["windows"],
                      key_results=_control_key_results, collapsed=True),
    ),
    order=("examples", "slanted_windows", "fronto_control_windows"),
    summary_figure="window_ratios.png",
    summary_alt="median VTC ratio per window, slanted plane and fronto control, against 1",
)
SUMMARY_FIGURE = DEFINITION.summary_figure


def write_dfd_report(out_dir, *, work_dir="out/dfd-report", progress: bool = True) -> Path:
    """Render the example datasets into ``OUT/examples``, run the slanted-plane study in ``work_dir``,
    and write ``OUT/README.md``, ``index.html``, the figures, ``windows.csv`` and ``metrics.json``."""
    out, work = Path(out_dir), Path(work_dir)
    examples, sizes, clean, checks = {}, {}, {}, {}
    for name, (spec_name, over) in EXAMPLES.items():
        spec = _spec(spec_name, over)
        root = out / "examples" / name
        _render(spec, root, progress)
        r = verify_dataset(root)
        if not r.clean:
            raise RuntimeError(f"{root}: the example does not verify: {r.lines()[:3]}")
        examples[name], clean[name] = root, r.clean
        files = [p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")]  # not the lock file
        sizes[name] = (len(spec.frame_ids()), sum(p.stat().st_size for p in files))
        checks[name] = coc_consistency(root)
    study = slanted_study(work, progress=progress)
    inputs = {"examples": examples, "sizes": sizes, "clean": clean, "coc_checks": checks, "study": study}
    ctx = DatasetsContext(study["spec"], _spec(*EXAMPLES["focal_stack"]))
    results = DEFINITION.compute(inputs, ctx, out_dir=out)
    Table.from_records(results["slanted_windows"]["rows"]).to_csv(out / "windows.csv", keys=WINDOW_CSV_KEYS)
    write_metrics(out / "metrics.json", DEFINITION.metrics(results))
    intro = [
        "Made by `vtcsuite dfd-report --out reports/datasets` (about a minute on 2 cores; the example datasets are "
        "rendered here, the slanted-plane study into the `--data` folder, default `out/dfd-report/`, resumable). "
        "The on-disk format, channels and header keys are in "
        "[docs/datasets.md](../../docs/datasets.md); read a dataset with `vtcsuite.reader.open_frames` or export it "
        "with `vtcsuite export DIR --out PNGDIR`."]
    return write_report(DEFINITION, DEFINITION.report(results, ctx, intro=intro), out, markdown_name="README.md",
                        command="vtcsuite dfd-report --out reports/datasets")
