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
from pathlib import Path

import numpy as np

from vtcsuite.analysis.scene_pipeline import analyze_scene_dataset
from vtcsuite.datasets import open_scene, read_exr, verify_dataset
from vtcsuite.fileio import write_json_atomic
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.reporting import Column, FigureRef, Report, Table, fmt, new_figure, save_figure
from vtcsuite.scenes.scene import load_scene_spec
from vtcsuite.scenes.windows import Window

__all__ = ["EXAMPLES", "slanted_study", "write_dfd_report"]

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
    return render_scene_dataset(spec, out, progress=progress, stream=sys.stderr)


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
    res = study["slanted"]["slices"][0]["results"]
    ctl = {r["name"]: r for r in study["fronto"]["slices"][0]["results"]}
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


def _study_table(study: dict) -> Table:
    ctl = {r["window"]: r for r in study["fronto"]["slices"][0]["rows"] + study["fronto_whole"]["slices"][0]["rows"]}
    rows = []
    for r in study["slanted"]["slices"][0]["rows"] + study["slanted_whole"]["slices"][0]["rows"]:
        c = ctl[r["window"]]
        rows.append({**r, "centre": f"({r['centre_col_px']:.0f}, {r['centre_row_px']:.0f})",
                     "Z": f"{r['Z_min_mm']:.0f}-{r['Z_max_mm']:.0f}", "ctl_ratio": c["vtc_ratio_median"],
                     "ctl_err": c["vtc_ratio_median_abs_err"]})
    return Table([Column("window", "window", align="left"), Column("centre (col, row) px", "centre"),
                  Column("Z seen (mm)", "Z"), Column("frames evaluated", "n_frames"),
                  Column("median VTC ratio (slanted)", "vtc_ratio_median"),
                  Column("median abs(ratio - 1)", "vtc_ratio_median_abs_err", fmt=lambda v: fmt(v, pct=True)),
                  Column("TVTC sign agreement", "tvtc_sign_agreement", fmt=lambda v: fmt(v, pct=True)),
                  Column("median VTC ratio (fronto control)", "ctl_ratio"),
                  Column("control abs(ratio - 1)", "ctl_err", fmt=lambda v: fmt(v, pct=True))], rows)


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


def _span(values, pct=False) -> str:
    v = np.array([np.nan if x is None else x for x in values], float)
    return f"{fmt(float(np.nanmin(v)), pct=pct)}-{fmt(float(np.nanmax(v)), pct=pct)}" if np.isfinite(v).any() else "n/a"


def _findings(study: dict) -> str:
    """The study's findings, every number from its analyses."""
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
    factor = float(np.nanmedian(err) / ws["vtc_ratio_median_abs_err"]) if ws["vtc_ratio_median_abs_err"] else float("nan")
    return (f"Findings (every number from the analyses above). Whole frame (one window, theory at the depth on the "
            f"optical axis): median VTC ratio {fmt(ws['vtc_ratio_median'])} on the slanted plane and "
            f"{fmt(wc['vtc_ratio_median'])} on the fronto control, per-frame median abs(ratio - 1) "
            f"{fmt(ws['vtc_ratio_median_abs_err'], pct=True)} and {fmt(wc['vtc_ratio_median_abs_err'], pct=True)}. "
            f"In {len(rows)} windows of about {w} x {h} px: median ratios {_span(r['vtc_ratio_median'] for r in rows)} "
            f"(slanted) and {_span(r['vtc_ratio_median'] for r in ctl)} (control); per-frame median abs(ratio - 1) "
            f"{_span(err, pct=True)} and {_span([r['vtc_ratio_median_abs_err'] for r in ctl], pct=True)}, a median "
            f"{fmt(factor, digits=1)} times the whole frame's. The control has no Monte Carlo noise and all its windows "
            "see one range, so its spread is neither render noise nor the slant. The likely cause is what so small a "
            f"window holds: few texture features, which the looming flow moves through it (up to {flow:.1f} px per "
            "frame at the window centres), changing its IQM for reasons other than the blur. The TVTC sign agrees with the "
            f"theory on {_span([r['tvtc_sign_agreement'] for r in rows], pct=True)} of the evaluated frames per "
            f"window (chance is 50 %). Median ratio within 10 % of 1: {_near_one(rows + [ws])} on the slanted plane, "
            f"{_near_one(ctl + [wc])} on the control. " + _whole_frame_note(study, wc))


def _whole_frame_note(study: dict, wc: dict) -> str:
    spec = study["spec"]
    res = study["fronto_whole"]["slices"][0]["results"][0]
    rng = res["eval_range_rule"]["eval_range_mm"]
    z = np.asarray(res["Z_mm"], float)
    sel = (z >= rng[0]) & (z <= rng[1]) if rng else np.zeros(z.shape, bool)
    b = np.asarray(res["blur_radius_px"], float)[sel]
    L = max(spec.iqm.Lc, spec.iqm.Lr)
    r = wc["vtc_ratio_median"]
    if r is not None and abs(r - 1) > 0.1 and sel.any():
        return (f"The whole frame is already at {fmt(r)} in the noise-free control: over its evaluation range (Z "
                f"{rng[0]:.0f}-{rng[1]:.0f} mm, blur {b.min():.1f}-{b.max():.1f} px against offsets max(Lc, Lr) = "
                f"{L} px) the IQM-VTC link is weak before the frame is cut into windows, which add the scatter above.")
    return f"The whole frame tracks the theory in the control ({fmt(r)}); the windows add the scatter above."


def _near_one(rows, tol=0.1) -> str:
    names = [r["window"] for r in rows if r["vtc_ratio_median"] is not None and abs(r["vtc_ratio_median"] - 1) <= tol]
    return ", ".join(names) if names else "none"


def write_dfd_report(out_dir, *, work_dir="out/dfd-report", progress: bool = True) -> Path:
    """Render the example datasets into ``OUT/examples``, run the slanted-plane study in ``work_dir``,
    and write ``OUT/README.md``, ``index.html``, the figures, ``windows.csv`` and ``metrics.json``."""
    out, work = Path(out_dir), Path(work_dir)
    examples = {}
    sizes = {}
    for name, (spec_name, over) in EXAMPLES.items():
        spec = _spec(spec_name, over)
        root = out / "examples" / name
        _render(spec, root, progress)
        r = verify_dataset(root)
        if not r.clean:
            raise RuntimeError(f"{root}: the example does not verify: {r.lines()[:3]}")
        examples[name] = root
        files = [p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")]  # not the lock file
        sizes[name] = (len(spec.frame_ids()), sum(p.stat().st_size for p in files))
    _channels_figure(out / "channels.png", examples)
    _stack_figure(out / "focal_stack.png", examples["focal_stack"])
    study = slanted_study(work, progress=progress)
    _study_figure(out / "slanted_vtc.png", study)
    table = _study_table(study)
    table.to_csv(out / "windows.csv", keys=["window", "centre", "Z", "n_frames", "vtc_ratio_median",
                                            "vtc_ratio_median_abs_err", "tvtc_sign_agreement", "ctl_ratio",
                                            "ctl_err"])
    rows = study["slanted"]["slices"][0]["rows"]
    ctl_rows = study["fronto"]["slices"][0]["rows"]
    ratios = np.array([r["vtc_ratio_median"] for r in rows], float)
    ctl = np.array([r["vtc_ratio_median"] for r in ctl_rows], float)
    centre = next(r for r in rows if r["window"] == rows[len(rows) // 2]["window"])
    write_json_atomic(out / "metrics.json", {
        "examples": {k: {"frames": v[0], "bytes": v[1]} for k, v in sizes.items()},
        "slanted_windows": {r["window"]: {"vtc_ratio_median": r["vtc_ratio_median"],
                                          "vtc_ratio_median_abs_err": r["vtc_ratio_median_abs_err"],
                                          "tvtc_sign_agreement": r["tvtc_sign_agreement"], "n_frames": r["n_frames"]}
                            for r in rows},
        "fronto_control_windows": {r["window"]: {"vtc_ratio_median": r["vtc_ratio_median"]} for r in ctl_rows}})
    spec = study["spec"]
    findings = _findings(study)
    total = sum(v[1] for v in sizes.values())
    ex_rows = [{"name": f"[{k}](examples/{k}/)", "spec": f"`scenes/{EXAMPLES[k][0]}.toml`"
                + (f" with {', '.join(f'{a} = {b}' for a, b in EXAMPLES[k][1].items())}" if EXAMPLES[k][1] else ""),
                "frames": v[0], "size": f"{v[1] / 1e6:.2f} MB"} for k, v in sizes.items()]
    Report("Defocus datasets: companion channels, scenes beyond one plane, windows", intro=[
        "Made by `vtcsuite dfd-report --out reports/datasets` (about a minute on 2 cores; the example datasets are "
        "rendered here, the slanted-plane study into the `--data` folder, default `out/dfd-report/`, resumable). "
        "The on-disk format, channels and header keys are in "
        "[docs/datasets.md](../../docs/datasets.md); read a dataset with `vtcsuite.reader.open_frames` or export it "
        "with `vtcsuite export DIR --out PNGDIR`."],
        sections=[
            ("Example datasets", [
                f"Three scene datasets at 128 px, {total / 1e6:.1f} MB in all, each with the thin-lens image `Y` "
                "and its two half-budget renders `Y_a`, `Y_b` (Mitsuba, multijitter), the depth `depth.Z` (mm, along "
                "the optical axis, at each pixel centre), the signed blur radius `coc_px` = a f_px (1/R0 - 1/Z) (px, "
                "> 0 behind the focal plane) and the all-in-focus `aif.Y` (exact reference pinhole where every plate "
                "is fronto-parallel, a converged Mitsuba pinhole for the slanted plane: its noise RMS is in each "
                "header, `aif_noise_rms`). `vtcsuite verify reports/datasets/examples/NAME` checks each.",
                Table([Column("dataset", "name", align="left"), Column("spec", "spec", align="left"),
                       Column("frames", "frames"), Column("size", "size")], ex_rows),
                FigureRef("channels.png", "image, depth, CoC and all-in-focus of each example"),
                _stack_text(_spec(*EXAMPLES["focal_stack"])),
                FigureRef("focal_stack.png", "focal stack slices and the signed CoC against focus")]),
            ("Slanted plane: measured against theoretical VTC per window", [
                f"`scenes/dfd_slanted.toml`: a plane turned {spec.background.slant_deg[1]:g} deg about the vertical "
                f"axis (its right side nearer), {spec.background.distance_mm:g} mm away on the axis, approached "
                f"by {spec.motion.step_mm:g} mm per frame over {spec.motion.frames} frames (camera focused at R0 = "
                f"{spec.focus_distances_mm[0]:g} mm, aperture {spec.aperture_radius_mm:g} mm, {spec.width_px} px, "
                f"{spec.render.spp} spp as two halves, debiased IQM, Lc = {spec.iqm.Lc}, Lr = {spec.iqm.Lr}). Each "
                "window's theory uses the depth its centre sees and that depth's exact rate (for a slanted plane "
                "not the camera's speed: Zdot = -v n_z / (n . d)); the ratio is measured VTC / theoretical VTC over "
                "the window's evaluation range (blur at least the margin, estimator started; grey in the figure). "
                "The fronto control renders the same windows and motion on a fronto-parallel plane at the "
                "slanted plane's axial distance, noise-free.",
                table,
                findings,
                FigureRef("slanted_vtc.png", "measured and theoretical VTC per window")]),
        ]).write(out, markdown_name="README.md")
    return out / "README.md"
