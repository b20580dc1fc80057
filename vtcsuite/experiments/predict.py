"""``vtcsuite predict SPEC``: will the cue work for this camera, path and texture, before any render?

Per texture of a defocus spec (library name or the user's image file), for the spec's camera and path:

1. **Evaluable frames.** The blur radius of every frame against the IQM margin
   (``BLUR_MARGIN x max(Lc, Lr)`` px), the start-up of the paper's causal estimator, and the rule
   ``vtcsuite analyze`` applies (:func:`vtcsuite.analysis.pipeline.evaluation_range`); each frame that
   is not evaluable says why.
2. **Prediction.** The band-limited spectral predictor (:mod:`vtcsuite.analysis.spectral`) from the
   texture's own power spectrum, with the model of the renderer the spec names (the reference
   renderer's kernel, or the thin lens for Mitsuba): the IQM along the path, the exponent ``s`` of
   ``IQM ~ sigma^-s`` over the evaluable frames and the ratio measured / theory per frame (= the local
   ``s``). ``s = 1`` is the paper's claim.
3. **Domain.** Whether the camera lies where the predictor was *measured* against the reference
   renderer (``vtcsuite/data/predictor_domain.json``, made by ``benchmarks/predictor_domain.py``): every
   (blur band, texels per pixel) cell the evaluable frames touch, for the texture (or its family) and
   the measured IQM offsets, must bound the miss of one render within :data:`DOMAIN_TOL` in exponent
   (:func:`cell_bound`: the model's error plus the 95 % prediction interval of one more texture patch), and
   the window
   must see at least as many texels as it did there: where it sees few texels, one patch's IQM is not
   the texture's, and no spectrum predicts which patch the camera sees.
4. **Verdict.** ``cue expected`` (median predicted ratio within ``VALID_TOL`` of 1), ``cue not
   expected`` (with the number), ``no evaluable frame`` (with the reason), or ``outside the
   predictor's validated domain`` (with the cell that failed or was never measured).
5. **Cost.** The render time and disk on this machine from a short calibration: one frame of the
   spec rendered and written (Mitsuba: at two sample counts, time = a + b spp), scaled by the frame
   count and the workers a render would use.

Results: a JSON document (:func:`predict_spec`), a figure (:func:`write_prediction`) and one console
table (:func:`format_table`).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import VALID_TOL, evaluation_range
from vtcsuite.analysis.spectral import predict_path, texture_spectrum
from vtcsuite.datasets import write_exr
from vtcsuite.experiments.predictor import model_for
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.imaging import BLUR_MARGIN
from vtcsuite.outputs import output_folder
from vtcsuite.reporting import new_figure, save_figure
from vtcsuite.scenes.textures import TEXTURES, load_texture

__all__ = ["DOMAIN_PATH", "DOMAIN_TOL", "domain_check", "domain_family", "estimate_cost", "format_table",
           "predict_spec", "write_prediction"]

DOMAIN_PATH = Path(__file__).resolve().parents[1] / "data" / "predictor_domain.json"
#: The domain checked on cameras not in its grid (``benchmarks/predictor_holdout.py``).
HOLDOUT_PATH = Path(__file__).resolve().parents[1] / "data" / "predictor_holdout.json"
#: Largest exponent difference (predicted - measured against the reference renderer) inside the domain.
DOMAIN_TOL = 0.1
FIGURE = "predict.png"


def domain_family(name: str) -> str:
    """The family a texture is validated with: ``noise`` (1/f^beta, isotropic or not), ``photograph``
    (the library's natural photographs and any image file), ``periodic``, ``cellular``."""
    fam = TEXTURES[name].family if name in TEXTURES else "file"
    return {"1/f^beta noise": "noise", "anisotropic noise": "noise", "natural": "photograph",
            "file": "photograph"}.get(fam, fam)


@lru_cache(maxsize=1)
def _domain(path: str = str(DOMAIN_PATH)) -> dict:
    return json.loads(Path(path).read_text())


def cell_bound(cell: dict, level: float = 0.95) -> float:
    """The miss a single render can show in a measured cell: ``|s_pred - mean(s_meas)| + k sd`` over the cell's
    ``n`` realisations (texture patches), ``sd`` their sample standard deviation and ``k = t(1 - (1 - level) /
    2, n - 1) sqrt(1 + 1/n)`` the Student prediction interval of one more patch (3.56 at n = 4). The mean
    part is the model's error, the ``k sd`` part the spread of one patch of the texture about it: a cell is
    trusted for one render, not only on average. With one realisation there is no spread to go by: infinite."""
    from scipy import stats

    meas = np.asarray(cell["s_measured"], float)
    if meas.size < 2:
        return float("inf")
    k = float(stats.t.ppf(1 - (1 - level) / 2, meas.size - 1) * math.sqrt(1 + 1 / meas.size))
    return float(abs(cell["s_predicted"] - meas.mean()) + k * meas.std(ddof=1))


def domain_check(family: str, Lc: int, Lr: int, sigma_px, texels_per_px, window_texels, *,
                 texture: str | None = None) -> dict:
    """Whether frames with blur radii ``sigma_px``, ``texels_per_px`` and ``window_texels`` texels across the IQM
    window (the evaluable frames) lie inside the measured domain of the predictor for a texture of ``family``.

    Each frame falls in a blur band of the grid (``lo <= sigma < hi``) and the nearest measured texels per
    pixel (in log; more than half the smallest grid step past the ends is outside), which sets the model's regime (how the
    texels, the pixel box and the disc combine); its window must see at least as many texels as the
    benchmark's did there (fewer texels: a larger spread of one patch's IQM about the texture's than was
    measured). The offsets ``(Lc, Lr)`` must be one of the measured pairs. Inside when every cell so touched
    was measured and its :func:`cell_bound` is within :data:`DOMAIN_TOL`: for ``texture`` itself when it is one
    of the measured textures, else for every measured texture of ``family`` (a user's image is judged by the
    worst photograph), and only for a family measured with at least two textures. Returns ``{"inside", "worst_bound", "cells", "why", "offsets_measured", "judged_by"}``."""
    d = _domain()
    grid = d["grid"]
    offs = (int(Lc), int(Lr))
    measured_offsets = [tuple(o) for o in grid["offsets"]]
    if offs not in measured_offsets:
        return {"inside": False, "worst_bound": None, "offsets_measured": [list(o) for o in measured_offsets],
                "cells": [], "judged_by": f"the measured {family} textures",
                "why": f"IQM offsets (Lc, Lr) = {offs} were not measured (the grid has {measured_offsets})"}
    ms = np.array(grid["texels_per_px"], float)
    half_step = 0.5 * float(np.min(np.diff(np.log(ms)))) if ms.size > 1 else math.log(3.0)
    bench_window = {float(c["texels_per_px"]): float(c["window_texels"]) for c in d["cells"]}
    bands = grid["sigma_bands_px"]
    own = texture is not None and any(c["texture"] == texture for c in d["cells"])
    judged = f"the measured {texture}" if own else f"the measured {family} textures"
    members = sorted({c["texture"] for c in d["cells"] if c["family"] == family})
    if not own and len(members) < 2:
        return {"inside": False, "worst_bound": None, "offsets_measured": list(offs), "cells": [], "judged_by": judged,
                "why": f"{texture or 'this texture'} was not measured, and its family ({family}) only with "
                       f"{', '.join(members) or 'nothing'}: one texture does not stand for a family"}
    cells, why = {}, None
    for s, m, w in zip(np.abs(np.asarray(sigma_px, float)), np.asarray(texels_per_px, float),
                       np.asarray(window_texels, float)):
        band = next((b for b in bands if b[0] <= s < b[1] or s == b[1] == bands[-1][1]), None)
        if band is None:
            why = f"a blur radius of {s:.2f} px is outside the measured {bands[0][0]:g}-{bands[-1][1]:g} px"
            break
        k = int(np.argmin(np.abs(np.log(ms) - math.log(m))))
        if not (ms[0] * math.exp(-half_step) <= m <= ms[-1] * math.exp(half_step)):
            why = f"{m:.3g} texels per pixel is outside the measured {ms[0]:g}-{ms[-1]:g}"
            break
        if w < bench_window[float(ms[k])] * (1 - 1e-9):
            why = (f"the IQM window sees {w:.0f} texels across, fewer than the {bench_window[float(ms[k])]:.0f} it was "
                   f"measured with at {ms[k]:g} texels/px (one patch then strays further from the texture's mean)")
            break
        cells[(tuple(band), float(ms[k]))] = None
    if why is None:
        for (band, m) in cells:
            found = [c for c in d["cells"] if (c["texture"] == texture if own else c["family"] == family)
                     and tuple(c["offsets"]) == offs and tuple(c["sigma_band_px"]) == band and c["texels_per_px"] == m]
            if not found:
                why = f"{judged} not measured at blur {band[0]:g}-{band[1]:g} px, {m:g} texels/px"
                break
            cells[(band, m)] = max(cell_bound(c) for c in found)
    worst = max((v for v in cells.values() if v is not None), default=None)
    if why is None and worst is not None and worst > DOMAIN_TOL:
        band, m = max(((k, v) for k, v in cells.items() if v is not None), key=lambda kv: kv[1])[0]
        why = (f"at blur {band[0]:g}-{band[1]:g} px and {m:g} texels/px one render of {judged} can miss the predicted "
               f"exponent by {worst:.2f} (model error + the 95 % prediction interval over patches; offsets {list(offs)}), more than "
               f"{DOMAIN_TOL:g}")
    if not cells and why is None:
        why = "no evaluable frame"
    offs = list(offs)
    return {"inside": why is None, "worst_bound": worst, "why": why, "offsets_measured": offs, "judged_by": judged,
            "cells": [{"sigma_band_px": list(b), "texels_per_px": m, "bound": v} for (b, m), v in cells.items()]}


def holdout_summary() -> dict | None:
    """How the domain's verdicts held on cameras not in its grid (``vtcsuite/data/predictor_holdout.json``),
    or None where that file is absent."""
    try:
        return json.loads(HOLDOUT_PATH.read_text())["summary"]
    except (OSError, ValueError, KeyError):
        return None


def _frame_reasons(R, sigma, R0, thr, startup) -> list:
    """Per frame, why ``analyze`` would not evaluate it (the rule of :func:`evaluation_range`), or None."""
    out = []
    for i, (r, s) in enumerate(zip(R, sigma)):
        if abs(s) < thr - 1e-9:
            out.append(f"blur {abs(s):.2f} px below the IQM margin {thr:g} px")
        elif i < startup:
            out.append(f"the causal estimator's start-up (frame {i + 1} of its first {startup})")
        else:
            out.append(None)
    return out


def predict_texture(spec, name: str, *, load=load_texture) -> dict:
    """The prediction for one texture of ``spec`` (see the module notes)."""
    q = spec.iqm
    kin = spec.kinematics()
    t = np.array([k[0] for k in kin])
    R = np.array([k[1] for k in kin])
    Rd = np.array([k[2] for k in kin])
    sigma = np.array([spec.blur_radius_px(r) for r in R])
    rule = evaluation_range(R, sigma, t, Lc=q.Lc, Lr=q.Lr)
    ev = rule["eval_range_mm"]
    thr = rule["blur_threshold_px"]
    reasons = _frame_reasons(R, sigma, spec.focus_distance_mm, thr, rule["startup_frames"])
    evaluable = np.array([r is None for r in reasons])
    texel = float(spec.texel["texel_mm"])
    m = R / (spec.focal_length_px * texel)
    window_px = float(q.window_fraction) * min(spec.width_px, spec.height_px)
    model = model_for(spec.render.renderer)
    p = predict_path(texture_spectrum(load(name)), R, Rd, focal_length_px=spec.focal_length_px, texel_mm=texel,
                     aperture_radius_mm=spec.aperture_radius_mm, focus_distance_mm=spec.focus_distance_mm,
                     Lc=q.Lc, Lr=q.Lr, radiance=float(spec.target.radiance), model=model,
                     eval_range_mm=ev)
    family = domain_family(name)
    dom = domain_check(family, q.Lc, q.Lr, sigma[evaluable], m[evaluable], m[evaluable] * window_px, texture=name)
    if dom["inside"] and np.any(R[evaluable] < spec.focus_distance_mm):
        dom = {**dom, "inside": False, "why": "evaluable frames in front of R0: the predictor and its measured domain "
                                              "cover R > R0 only"}
    s = None if ev is None else -p["exponent_fit"]
    ratio = None if ev is None else p["ratio_median"]
    if ev is None:
        verdict, why = "no evaluable frame", rule.get("na_reason") or rule["why"]
    elif not dom["inside"]:
        verdict, why = "outside the predictor's validated domain", dom["why"]
    elif abs(ratio - 1) <= VALID_TOL:
        verdict, why = "cue expected", (f"predicted median ratio {ratio:.2f} (s = {s:.2f}) within {VALID_TOL:.0%} of 1 "
                                        f"over {ev[0]:g}-{ev[1]:g} mm")
    else:
        verdict, why = "cue not expected", (f"predicted median ratio {ratio:.2f}: the IQM falls as sigma^-{s:.2f}, "
                                            f"not sigma^-1, over {ev[0]:g}-{ev[1]:g} mm")
    if dom["inside"] and model != "reference":
        why += (" (the domain was measured against the noise-free reference renderer; a Mitsuba render adds its "
                "Monte Carlo bias)")
    return {"texture": name, "family": family, "model": model, "verdict": verdict, "why": why,
            "s_predicted": s, "ratio_predicted_median": ratio, "eval_range_mm": ev,
            "n_evaluable": int(evaluable.sum()), "n_frames": int(R.size), "blur_threshold_px": thr,
            "domain": dom, "range_mm": R, "blur_radius_px": sigma, "texels_per_px": m, "evaluable": evaluable,
            "not_evaluable_because": reasons, "iqm_predicted": p["iqm"], "ratio_predicted": p["ratio"],
            "exponent_local_predicted": -p["exponent_local"]}


def estimate_cost(spec, *, texture: str | None = None, load=load_texture) -> dict:
    """Render time and disk for ``spec`` on this machine, from rendering and writing one frame (its middle
    distance, the first texture): ``{"frames", "seconds_per_frame", "workers", "seconds", "bytes_per_frame",
    "bytes", "how"}``. Mitsuba: timed at 4 and 16 spp after a warm-up render, one thread (as a worker
    renders), extrapolated linearly in spp to the spec's count (``spp = "auto"``: from four rounds to
    ``spp_max``, a range); the frames go to one worker per core."""
    ren = spec.render
    name = texture or spec.textures[0]
    tile = load(name)
    R = spec.distances_mm[len(spec.distances_mm) // 2]
    place = {"tiling": spec.texture_tiling(name), "offset_mm": spec.offset_mm}
    n = len(spec.textures) * len(spec.distances_mm)
    if ren.renderer == "reference":
        from vtcsuite.render.reference import render_reference

        render_reference(spec, tile, R, **place)  # warm: compiled kernels, cached transfer functions
        t0 = time.perf_counter()
        Y = render_reference(spec, tile, R, **place)
        per = time.perf_counter() - t0
        workers, lo, hi, how = 1, per, per, "one reference frame rendered in this process (as `render` does)"
        extra = {}
    else:
        import drjit as dr

        from vtcsuite.render.job import renders_in_process
        from vtcsuite.render.mitsuba_renderer import choose_variant, render_mitsuba

        variant = choose_variant(ren.variant)
        in_process = renders_in_process(variant)  # a GPU variant: one device, frames one at a time, no workers
        threads = dr.thread_count()
        if not in_process:
            dr.set_thread_count(1)
        try:
            render_mitsuba(spec, tile, R, seed=1, variant=variant, spp=4, **place)
            times = {}
            for spp in (4, 16):
                t0 = time.perf_counter()
                Y = render_mitsuba(spec, tile, R, seed=1, variant=variant, spp=spp, **place)
                times[spp] = time.perf_counter() - t0
        finally:
            dr.set_thread_count(threads)
        b = max((times[16] - times[4]) / 12.0, 0.0)
        a = max(times[4] - 4 * b, 0.0)
        if ren.spp == "auto":
            rnd = ren.spp_round_resolved
            lo_spp, hi_spp = 4 * rnd, ren.spp_max_resolved
        else:
            lo_spp = hi_spp = int(ren.spp)
        lo, hi = a + b * lo_spp, a + b * hi_spp
        per = hi
        workers = 1 if in_process else max(1, os.cpu_count() or 1)
        how = (f"one Mitsuba frame ({variant}) timed at 4 and 16 spp {'in this process' if in_process else 'on one thread'}"
               f": {a:.3f} s + {1e3 * b:.3f} ms/spp, at {lo_spp if lo_spp == hi_spp else f'{lo_spp}-{hi_spp}'} spp, on "
               f"{workers} worker(s)")
        extra = {"Y_a": Y, "Y_b": Y} if ren.split_halves or ren.spp == "auto" else {}
    with tempfile.TemporaryDirectory(prefix="vtcsuite-predict-") as tmp:
        with output_folder(tmp, overwrite=True, independent=True):
            path = Path(tmp) / "frame.exr"
            write_exr(path, np.asarray(Y, np.float32), {"range_mm": float(R)}, extra_channels=extra)
            size = path.stat().st_size
    size += 1300  # the frame's manifest entry (measured ~1.3 kB)
    return {"frames": n, "seconds_per_frame": per, "workers": workers, "seconds": n * hi / workers,
            "seconds_low": n * lo / workers, "bytes_per_frame": size, "bytes": n * size, "how": how}


def predict_spec(spec, *, cost: bool = True, load=load_texture) -> dict:
    """The prediction document of a defocus spec: per texture :func:`predict_texture`, and the cost."""
    q = spec.iqm
    doc = {"format": "vtcsuite-predict/1", "spec_source": spec.source, "spec_digest": spec.digest,
           "camera": {"resolution_px": [spec.width_px, spec.height_px], "focal_length_px": spec.focal_length_px,
                      "aperture_radius_mm": spec.aperture_radius_mm, "focus_distance_mm": spec.focus_distance_mm,
                      "texel_mm": float(spec.texel["texel_mm"])},
           "iqm": {"Lc": q.Lc, "Lr": q.Lr, "blur_margin": BLUR_MARGIN}, "renderer": spec.render.renderer,
           "valid_tol": VALID_TOL, "domain_tol": DOMAIN_TOL, "domain_source": _domain()["made_by"],
           "domain_holdout": holdout_summary(),
           "textures": {name: predict_texture(spec, name, load=load) for name in spec.textures}}
    doc["cost"] = estimate_cost(spec, load=load) if cost else None
    return doc


def _hms(s: float) -> str:
    s = float(s)
    return f"{s:.0f} s" if s < 120 else (f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h")


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0


def format_table(doc: dict) -> str:
    """One console table: a row per texture (verdict, s, median ratio, evaluable frames), the reasons, the cost."""
    lines = [f"{'texture':<22} {'s pred':>7} {'ratio':>6} {'frames':>9}  verdict"]
    for name, r in doc["textures"].items():
        s = "n/a" if r["s_predicted"] is None else f"{r['s_predicted']:.2f}"
        ratio = "n/a" if r["ratio_predicted_median"] is None else f"{r['ratio_predicted_median']:.2f}"
        lines.append(f"{name[:22]:<22} {s:>7} {ratio:>6} {r['n_evaluable']:>4}/{r['n_frames']:<4}  {r['verdict']}: "
                     f"{r['why']}")
    r0 = next(iter(doc["textures"].values()))
    counts: dict = {}
    for why in r0["not_evaluable_because"]:
        if why:
            key = why.split(" (frame")[0] if "start-up" in why else ("blur below the margin" if "blur" in why else why)
            counts[key] = counts.get(key, 0) + 1
    if counts:
        lines.append("not evaluable: " + "; ".join(f"{v} frame(s): {k}" for k, v in counts.items())
                     + f" (margin {r0['blur_threshold_px']:g} px = {doc['iqm']['blur_margin']:g} x max(Lc, Lr))")
    if doc.get("renderer") == "mitsuba":
        lines.append("note: the domain was measured against the noise-free reference renderer; a Mitsuba render adds "
                     "its Monte Carlo bias to the IQM (the split halves' debiasing and render.spp = \"auto\" bound it)")
    h = doc.get("domain_holdout")
    if h:
        lines.append(f"domain check on {h['cameras']} cameras not in its grid: {h['inside_held']} of {h['inside']} "
                     f"'inside' verdicts within {h['tol']:g} (worst miss {h['inside_max_abs_diff']:.2f}); "
                     f"{h['outside_within_tol']} of {h['outside_with_exponent']} 'outside' ones were within it too "
                     "(benchmarks/predictor_holdout.py)")
    c = doc.get("cost")
    if c:
        span = _hms(c["seconds"]) if c["seconds_low"] == c["seconds"] else \
            f"{_hms(c['seconds_low'])}-{_hms(c['seconds'])}"
        lines.append(f"estimated render: {c['frames']} frames, {span}, {_bytes(c['bytes'])} on disk ({c['how']})")
    return "\n".join(lines)


def write_prediction(doc: dict, out) -> list:
    """``OUT/predict.json`` and ``OUT/predict.png`` (per texture: the predicted ratio along the path with
    the evaluable frames marked; the blur radius against the margin)."""
    out = Path(out)
    fig = new_figure(figsize=(11, 4.6))
    ax, bx = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    import matplotlib  # deferred, as everywhere in the suite

    cmap = matplotlib.colormaps["tab20"]
    for i, (name, r) in enumerate(doc["textures"].items()):
        R, ratio, ev = np.asarray(r["range_mm"]), np.asarray(r["ratio_predicted"], float), np.asarray(r["evaluable"])
        ax.plot(R, ratio, "-", color=cmap(i % 20), lw=0.8, alpha=0.5)
        ax.plot(R[ev], ratio[ev], "-", color=cmap(i % 20), lw=1.8, label=f"{name} ({r['verdict']})")
    ax.axhline(1.0, color="0.3", lw=0.8)
    ax.axhspan(1 - doc["valid_tol"], 1 + doc["valid_tol"], color="0.9", zorder=0)
    meds = [abs(r["ratio_predicted_median"]) for r in doc["textures"].values()
            if r["ratio_predicted_median"] is not None and np.isfinite(r["ratio_predicted_median"])]
    vals = np.concatenate([np.asarray(r["ratio_predicted"], float)[np.asarray(r["evaluable"], bool)]
                           for r in doc["textures"].values()] or [np.array([1.0])])
    vals = vals[np.isfinite(vals)]
    clipped = ""
    if vals.size:  # a periodic texture's local ratio can swing by tens: the axis follows the medians
        hi = max(2.0, 2.0 * max(meds, default=1.0))
        ax.set_ylim(-0.5 * hi, hi)
        if vals.min() < -0.5 * hi or vals.max() > hi:
            clipped = " (axis clipped)"
    ax.set_xlabel("range R (mm)")
    ax.set_ylabel("predicted ratio measured / theory VTC (= local s)")
    ax.set_title("thick: evaluable frames; band: 1 +- %g %%%s" % (100 * doc["valid_tol"], clipped), fontsize=9)
    ax.legend(fontsize=6)
    r0 = next(iter(doc["textures"].values()))
    bx.plot(r0["range_mm"], np.abs(r0["blur_radius_px"]), "-", color="tab:blue", label="blur radius")
    bx.axhline(r0["blur_threshold_px"], color="tab:red", ls="--", lw=1, label="IQM margin")
    bx.set_xlabel("range R (mm)")
    bx.set_ylabel("blur radius (px)")
    bx.set_title(f"R0 = {doc['camera']['focus_distance_mm']:g} mm, a = {doc['camera']['aperture_radius_mm']:g} mm, "
                 f"f = {doc['camera']['focal_length_px']:.0f} px", fontsize=9)
    bx.legend(fontsize=7)
    fig.tight_layout()
    paths = [save_figure(fig, out / FIGURE, dpi=100)]
    paths.append(write_json_atomic(out / "predict.json", to_jsonable(doc)) or out / "predict.json")
    return paths
