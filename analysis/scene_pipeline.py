"""Window analysis of a scene dataset (``kind = "scene"``): per focus slice, the IQM of every
analysis window over the frames, the ground truth each window sees, and measured against
theoretical VTC and TVTC per window (:func:`vtcsuite.analysis.windows.analyze_windows`).

Ground truth per window: the depth ``Z`` seen through the window's centre (its
:attr:`~vtcsuite.scenes.windows.Window.centre_px`) and its exact rates while the camera advances
(:func:`vtcsuite.scenes.geometry.depth_derivatives`): for a slanted plane the range rate a fixed
window sees is ``-v n_z / (n . d)``, not the camera's speed. The IQM series is the debiased one
(``2 IQM(Y) - (IQM(Y_a) + IQM(Y_b)) / 2``) when the frames carry half-budget renders, else the raw
one. A still scene (one frame) has no cue to measure; its analysis holds the ground truth only.
"""

from __future__ import annotations

import numpy as np

import vtcsuite
from vtcsuite.datasets import open_scene, read_exr, read_manifest, require_verified
from vtcsuite.scenes.geometry import depth_derivatives, pixel_rays

from .windows import analyze_windows, window_iqms, windows_table_rows

__all__ = ["SCENE_ANALYSIS_FORMAT", "analyze_scene_dataset", "window_truth"]

#: ``format`` of a scene dataset's ``analysis.json``.
SCENE_ANALYSIS_FORMAT = "vtcsuite-scene-analysis/1"


def window_truth(spec, windows):
    """``(Z, Z_dot, Z_ddot, plate_index)``, each ``(n_windows, n_frames)``: what each window's centre
    sees at every frame of ``spec`` (mm, mm/s, mm/s^2)."""
    W, H, f = spec.width_px, spec.height_px, spec.focal_length_px
    cols = np.array([w.centre_px[0] for w in windows])
    rows = np.array([w.centre_px[1] for w in windows])
    d = pixel_rays(W, H, f, cols=cols, rows=rows)
    plates = spec.plates()
    out = [depth_derivatives(plates, d, camera_z_mm=s, speed_mm_s=v, accel_mm_s2=a) for _, s, v, a in spec.kinematics()]
    return tuple(np.stack([o[k] for o in out], axis=1) for k in range(4))


def analyze_scene_dataset(root, *, method: str = "causal_poly", iqm_source: str = "auto",
                          trust_damaged: bool = False, windows=None) -> dict:
    """The window analysis of every focus slice of the scene dataset ``root``.

    ``iqm_source``: ``"auto"`` (debiased where the frames have halves), ``"raw"`` or ``"debiased"``
    (a :class:`ValueError` when the frames have no halves). ``windows``: a list of
    :class:`~vtcsuite.scenes.windows.Window` instead of the spec's (e.g. one whole-frame window for
    comparison). Returns ``{"kind": "scene", "spec_name",
    "scene_type", "method", "iqm_source", "windows": [...], "slices": [{"focus_distance_mm",
    "results" (per window, :func:`~vtcsuite.analysis.windows.analyze_windows`), "rows"
    (:func:`~vtcsuite.analysis.windows.windows_table_rows`)}], "note"}``.
    """
    if iqm_source not in ("auto", "raw", "debiased"):
        raise ValueError(f"iqm_source must be 'auto', 'raw' or 'debiased', got {iqm_source!r}")
    if iqm_source == "debiased":
        m = read_manifest(root)
        spec0 = m and m.get("spec", {}).get("render", {})
        if spec0 and not (spec0.get("split_halves", True) and spec0.get("renderer") == "mitsuba"):
            raise ValueError(f"{root}: --iqm-source 'debiased' needs frames with half-budget renders (Y_a, Y_b); "
                             "this dataset has none (render.split_halves = false or the reference renderer)")
    verified = require_verified(root, trust_damaged=trust_damaged, command="analyze")
    spec, frames, manifest = open_scene(root)
    missing = [str(p) for _, p, _ in frames if not p.is_file()]
    frames = [f for f in frames if f[1].is_file()]  # with trust_damaged: a missing frame is skipped, and said
    windows = spec.windows() if windows is None else list(windows)
    q = spec.iqm
    Z, Zd, Zdd, idx = window_truth(spec, windows)
    t = np.array([k[0] for k in spec.kinematics()])
    out = {"format": SCENE_ANALYSIS_FORMAT, "kind": "scene", "dataset": str(root), "spec_digest": spec.digest,
           "dataset_content_digest": manifest.get("content_digest"), "dataset_verified": verified.clean,
           "vtcsuite_version": vtcsuite.__version__, "missing_frames": missing,
           "spec_name": spec.name, "scene_type": spec.scene_type, "method": method,
           "windows": [{"name": w.name, "box_px": list(w.box_px), "centre_px": list(w.centre_px)} for w in windows],
           "slices": []}
    by_slice = {}
    for (i, j), path, attrs in frames:
        by_slice.setdefault(j, []).append((i, path, attrs))
    still = spec.motion.frames < 2
    used = iqm_source
    for j, R0 in enumerate(spec.focus_distances_mm):
        entries = sorted(by_slice.get(j, []), key=lambda e: e[0])
        if still:
            out["slices"].append({"focus_distance_mm": R0, "results": [], "rows": []})
            continue
        halves = all(e[2].get("split_halves") for e in entries)
        if iqm_source == "debiased" and not halves:
            raise ValueError(f"{root}: --iqm-source 'debiased' needs frames with half-budget renders (Y_a, Y_b); "
                             "this dataset has none (render.split_halves = false or the reference renderer)")
        if len(entries) < 2:
            out["slices"].append({"focus_distance_mm": R0, "results": [], "rows": []})
            continue
        keep = [e[0] for e in entries]  # every frame, or (trust_damaged) those on disk: a series with gaps
        t_slice = t[keep]
        names = ("Y", "Y_a", "Y_b") if halves and iqm_source != "raw" else ("Y",)
        stacks = {n: [] for n in names}
        for _, path, _ in entries:
            ch = read_exr(path, channels=names)[0]
            ch = ch if isinstance(ch, dict) else {"Y": ch}
            for n in names:
                stacks[n].append(ch[n])
        series = window_iqms(np.stack(stacks["Y"]), windows, Lc=q.Lc, Lr=q.Lr,
                             halves=(np.stack(stacks["Y_a"]), np.stack(stacks["Y_b"])) if len(names) == 3 else None)
        used = "debiased" if series.debiased is not None else "raw"
        results = analyze_windows(t_slice, windows, Z[:, keep], Zd[:, keep], Zdd[:, keep], R0, series,
                                  k_px_mm=spec.camera_k_px_mm, Lc=q.Lc, Lr=q.Lr, method=method)
        for r, k in zip(results, range(len(windows))):
            r["iqm_raw"] = series.raw[k]
        out["slices"].append({"focus_distance_mm": R0, "results": results, "rows": windows_table_rows(results)})
    out["iqm_source"] = used
    out["plate_index"] = idx
    out["note"] = ("a still scene (motion.frames = 1): no cue to measure, ground truth only" if still else
                   f"per window: IQM over its box ({used}), theory at the depth seen through its centre")
    return out
