"""``vtcsuite reproduce``: the paper's experiment as a list of experiments, planned, rendered, analysed,
computed and reported.

Each experiment (:data:`EXPERIMENTS`) is data in, data out:

- ``needs(ctx) -> [Need]``: the datasets it needs (a label, a validated spec, how to analyse it);
- ``compute(analyses, ctx, results) -> dict``: a pure function of the analyses (``label ->
  analysis dict`` as :func:`vtcsuite.analysis.pipeline.analyze_dataset` returns it) and of the
  results of the experiments before it; unit-tested on small synthetic inputs;
- ``format(result, ctx) -> blocks``: the report section (Markdown lines and tables).

:func:`reproduce` is their composition: one pass renders every needed dataset (resumable; Mitsuba
frames in parallel worker processes), each is analysed once, every experiment computes and
formats, and the report engine writes ``summary.md``, ``index.html`` and ``metrics.json``.
Thresholds and texture families are named configuration (:class:`PaperConfig`, families from the
texture library's own metadata); every distance the tables quote is derived from the spec.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from vtcsuite.analysis.pipeline import analyze_dataset
from vtcsuite.experiments import exponent as EXP
from vtcsuite.experiments import focus_measures as FM
from vtcsuite.experiments import predictor as PRED
from vtcsuite.experiments.defocus_report import write_report
from vtcsuite.experiments.ttc_report import write_ttc_report
from vtcsuite.errors import SpecError, UsageError
from vtcsuite.fileio import write_json_atomic
from vtcsuite.outputs import output_folder
from vtcsuite.render.job import render_dataset
from vtcsuite.reporting import ALL, Column, FigureRef, KeyResult, ReportDefinition, ReportSection, Table, fmt
from vtcsuite.scenes.spec import AUTO_ONLY_KEYS, load_spec
from vtcsuite.scenes.textures import TEXTURES, texture_info

__all__ = ["DEFINITION", "EXPERIMENTS", "PROFILES", "PROFILE_ABOUT", "Context", "Need", "PaperConfig", "Profile", "plan",
           "reproduce", "texture_family"]

@dataclass(frozen=True)
class Profile:
    """One profile of the main job, declared once: ``overrides`` (the convenience keywords of
    :meth:`~vtcsuite.scenes.spec.Spec.with_overrides`: resolution, step_mm, spp, textures) and ``dotted``
    keys of the paper spec; whether it runs the TTC experiments (their report, and this report's section
    on them); whether the report folder also records the run (``runs.json``: wall time, estimate; the
    quick report does not, so that its regeneration leaves the committed folder unchanged)."""

    overrides: dict
    dotted: dict = field(default_factory=dict)
    ttc: bool = True
    run_in_report: bool = False

    def record(self) -> dict:
        """The overrides as metrics.json records them."""
        return {**self.overrides, **({"set": dict(self.dotted)} if self.dotted else {})}


#: The profiles. smoke: the end-to-end check of the test suite (tests/test_reproduce.py compares its
#: metrics with a committed reference; the TTC experiments, tested on their own, are left out); quick:
#: 192 px, 20 mm steps (35 frames), 2 x 64 spp; full: the paper spec (256 px, 10 mm steps, 70 frames) with
#: convergence-controlled Mitsuba frames: target 2 %, cap 512 spp (rounds of 2 x 16: multijitter's
#: power-of-two fast path), no projection stop. Why these (measured at paper scale; the README says more): the
#: projection stop (spp_stop_factor 4, cap 1024) stopped 425 of 840 frames at 128 spp, among them frames whose
#: debiased IQM bias samples cut tenfold (brick at 450 mm: 54 % at 128 spp, 12 % at 512, 5.4 % at 1024),
#: because the IQM's local exponent (0.55 there) under-states how fast D's bias falls; a cap of 1024 without
#: it, by the cost model at the measured rate, costs about 46 min here, 512 about 31 (measured: 30.4 min).
PROFILES = {
    "smoke": Profile({"resolution": 128, "step_mm": 50.0, "spp": 32, "textures": ["noise_b100", "grass", "weave"]},
                     ttc=False),
    "quick": Profile({"resolution": 192, "step_mm": 20.0, "spp": 128}),
    "full": Profile({"resolution": None, "step_mm": None, "spp": "auto"},
                    {"render.target_iqm_bias": 0.02, "render.spp_max": 512, "render.spp_round": 16},
                    run_in_report=True),
}
#: The reference renderer has no Monte Carlo: its spec keeps a number in place of "auto" (ignored by it).
REFERENCE_SPP = 1024


def _about(profile: str) -> str:
    """One line on a profile, from its overrides (the paper spec's own values where it keeps them)."""
    p = PROFILES[profile]
    o = p.overrides
    tex = f"{len(o['textures'])} textures" if o.get("textures") else "all textures"
    res = f"{o['resolution']} px" if o.get("resolution") else "the spec's resolution"
    step = f"{o['step_mm']:g} mm steps" if o.get("step_mm") else "the spec's steps"
    if o["spp"] == "auto":
        st = p.dotted
        stop = st.get("render.spp_stop_factor")
        spp = (f"Mitsuba frames convergence-controlled (rounds of 2 x {st['render.spp_round']} spp until the debiased "
               f"IQM's estimated bias is below {100 * st['render.target_iqm_bias']:g} %, at most {st['render.spp_max']} spp"
               + (f", or until the fit projects more than {stop:g} x that)" if stop else ")"))
    else:
        spp = f"2 x {o['spp'] // 2} spp"
    return f"{tex}, {res}, {step}, {spp}" + ("" if p.ttc else ", no TTC")


PROFILE_ABOUT = {p: _about(p) for p in PROFILES}


@dataclass(frozen=True)
class PaperConfig:
    """Named configuration of the main job: verdict thresholds, texture choices, sweeps.

    Verdicts (from the noise-free reference): the claim *holds* for a texture when its median
    ``|ratio - 1|`` is at most ``hold_max_err`` and its validity range spans at least
    ``hold_min_span_mm``; *partly* when the median error is at most ``partly_max_err``; else it
    *fails*. The spectral-slope hypothesis *explains* a texture when its predicted median ratio is
    within ``hypothesis_tol`` of the measured one.
    """

    hold_max_err: float = 0.2
    hold_min_span_mm: float = 100.0
    partly_max_err: float = 0.5
    hypothesis_tol: float = 0.25
    illumination_scales: Tuple[float, ...] = (0.25, 4.0)
    illumination_texture: str = "noise_b100"
    aperture_texture: str = "grass"
    apertures_mm: Tuple[float, ...] = (2.0, 4.0, 8.0, 12.0)
    orders: Tuple[int, ...] = (2, 4, 6, 8)
    #: the error budget quotes the ratio at these multiples of R0 (300 and 600 mm for R0 = 200 mm)
    quote_at_R0: Tuple[float, ...] = (1.5, 3.0)
    #: families left out of the spectral-slope hypothesis (their spectra are lines, not a slope)
    hypothesis_excluded_families: Tuple[str, ...] = ("periodic",)
    #: families the scaling argument of the hypothesis assumes (Gaussian 1/f^beta spectra)
    scaling_families: Tuple[str, ...] = ("1/f^beta noise", "anisotropic noise")
    #: ``None``: each dataset's evaluation range is derived from its spec
    #: (:func:`vtcsuite.analysis.pipeline.evaluation_range`); ``(lo, hi)`` in mm forces one
    eval_range_mm: Tuple[float, float] | None = None
    #: the key results count the textures whose debiased Mitsuba IQM bias is within this bound
    bias_bound: float = 0.1
    #: the reference renderer's own IQM accuracy (within 1 % of a brute force, at most +0.62 % measured:
    #: tests/test_reference_speed.py TestDefocusAccuracy): a Mitsuba frame's bias measured against it is known
    #: to that much, so its estimate counts as understated only beyond it
    reference_iqm_accuracy: float = 0.01


def texture_family(name: str) -> str:
    """The library's family of a texture (``"file"`` for an image the library does not know)."""
    return TEXTURES[name].family if name in TEXTURES else "file"


@dataclass(frozen=True)
class Need:
    """A dataset an experiment needs: a label (its folder under ``OUT/data``), a spec, the analysis."""

    label: str
    spec: object
    alt_method: str | None = None
    extra_methods: tuple = ()


@dataclass
class Context:
    """What every experiment may read: the two base specs (Mitsuba and reference) and the config;
    once the datasets are analysed, the analyses (for the formatters), the evaluation range they used
    and the measured spectral slope per texture; once the TTC report is written, its metrics."""

    mitsuba: object
    reference: object
    config: PaperConfig = field(default_factory=PaperConfig)
    analyses: Dict[str, dict] = field(default_factory=dict)
    eval_range_mm: tuple | None = None
    beta: Dict[str, float | None] = field(default_factory=dict)
    #: the TTC report's metrics.json and the link to its folder from this report's folder (None: not run)
    ttc: dict | None = None
    ttc_link: str | None = None
    #: the sections' results once computed (a section's text may quote another's)
    results: Dict[str, object] = field(default_factory=dict)

    def set_analyses(self, analyses: Dict[str, dict]) -> None:
        cfg = analyses["mitsuba"]["config"]
        if cfg["eval_range_mm"] is None:  # every section compares over this range: there is nothing to report
            raise SpecError(f"{self.mitsuba.source}: no frame of the path is evaluable, so the report has no range to "
                            f"compare the cues over: {cfg.get('na_reason') or 'the evaluation range is empty'} (the "
                            "rendered datasets are kept; a larger camera.aperture_radius_mm or a path farther from "
                            "camera.focus_distance_mm gives blur above the IQM offsets)")
        self.analyses = analyses
        self.eval_range_mm = tuple(cfg["eval_range_mm"])
        self.beta = {t: e["beta"] for t, e in analyses["mitsuba"]["textures"].items()}

    @classmethod
    def make(cls, spec_name: str = "paper", profile: str = "quick", config: PaperConfig | None = None):
        p = PROFILES[profile]
        base = load_spec(spec_name).with_overrides(p.dotted, **p.overrides)
        if base.render.spp == "auto":  # the reference has no samples to control: the auto-only keys go
            ref = base.with_overrides({f"render.{k}": None for k in AUTO_ONLY_KEYS}, renderer="reference",
                                      spp=REFERENCE_SPP)
        else:
            ref = base.with_overrides(renderer="reference")
        return cls(base, ref, config or PaperConfig())

    @property
    def R0_mm(self) -> float:
        return self.reference.focus_distance_mm

    @property
    def order_methods(self) -> tuple:
        return tuple((f"order{n}", "causal_poly", {"order": n}) for n in self.config.orders)


def _pct(v):
    return fmt(v, True, digits=3, pct_digits=1)


def _num(v):
    return fmt(v, digits=3, pct_digits=1)


def _base_needs(ctx: Context) -> List[Need]:
    return [Need("mitsuba", ctx.mitsuba, "local_poly", ctx.order_methods),
            Need("reference", ctx.reference, "local_poly", ctx.order_methods)]


def _in_range(R, ev):
    return (R >= ev[0]) & (R <= ev[1])


# -- 1. Monte Carlo bias of the IQM ------------------------------------------------------------
def compute_iqm_bias(analyses, ctx, results) -> dict:
    """Per texture: Mitsuba IQM (raw and debiased) over the reference IQM, minus 1, over the range."""
    a_mit, a_ref = analyses["mitsuba"], analyses["reference"]
    ev = a_mit["config"]["eval_range_mm"]
    bias = {}
    for tex, e in a_mit["textures"].items():
        r = a_ref["textures"][tex]
        sel = _in_range(e["range_mm"], ev)
        raw = e["iqm_raw"][sel] / r["iqm"][sel] - 1
        measured = _measured_debiased_bias(e, r)
        deb = measured[sel] if measured is not None else raw
        bias[tex] = {"raw_median": float(np.median(raw)), "raw_max": float(np.max(np.abs(raw))),
                     "debiased_median": float(np.median(deb)), "debiased_max": float(np.max(np.abs(deb)))}
    return bias


def format_iqm_bias(result, ctx) -> list:
    ev = ctx.eval_range_mm
    rows = [{"texture": t, "beta": ctx.beta[t], **b} for t, b in result.items()]
    table = Table([Column("texture", align="left"), Column("beta", fmt=_num),
                   Column("raw bias median", "raw_median", _pct), Column("raw bias max", "raw_max", _pct),
                   Column("debiased bias median", "debiased_median", _pct),
                   Column("debiased bias max", "debiased_max", _pct)], rows)
    return ["Monte Carlo bias of the IQM measured on the same frames: Mitsuba IQM (raw, and debiased by the two "
            "half-budget images) over the noise-free reference IQM, minus 1, over "
            f"{ev[0]:.0f}-{ev[1]:.0f} mm. The bound this report states is the debiased column.", "", table]


# -- 1b. The bias bound each convergence-controlled Mitsuba frame reached ------------------------------
def distance_bands(ctx) -> list:
    """``(label, lo_mm, hi_mm)`` of the distance bands the bias bound is stated over: split at the multiples
    of R0 the error budget quotes (``PaperConfig.quote_at_R0``; 300 and 600 mm for R0 = 200 mm)."""
    edges = [q * ctx.R0_mm for q in ctx.config.quote_at_R0]
    cuts = [-np.inf, *edges, np.inf]
    out = []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        label = (f"< {hi:g} mm" if lo == -np.inf else f">= {lo:g} mm" if hi == np.inf else f"{lo:g}-{hi:g} mm")
        out.append((label, lo, hi))
    return out


def compute_bias_bound(analyses, ctx, results) -> dict | None:
    """Per texture and distance band, for convergence-controlled Mitsuba frames (``render.spp = "auto"``):
    the frames, how many reached the bias target, the bound (the largest |estimated remaining bias| of the
    debiased IQM over the band's frames, converged or not; ``inf`` where a frame's noise hides the signal's
    IQM) and the samples they took; beside it the independent check, the bias of the same frames' debiased
    IQM measured against the noise-free reference (``measured_max``: the largest |D / IQM(reference) - 1|)
    and ``understated``: the frames whose own estimate is below their measured bias. None for frames of a
    fixed sample count (their bias is measured against the reference in :func:`compute_iqm_bias`)."""
    a = analyses["mitsuba"]
    a_ref = analyses.get("reference")
    if not any("iqm_bias_estimate" in e for e in a["textures"].values()):
        return None
    ren = ctx.mitsuba.render
    out = {"target": float(ren.target_iqm_bias_resolved), "spp_max": int(ren.spp_max_resolved),
           "spp_round": int(ren.spp_round_resolved), "stop_factor": ren.spp_stop_factor,
           "bands": [b[0] for b in distance_bands(ctx)], "textures": {}}
    for tex, e in a["textures"].items():
        R = np.asarray(e["range_mm"], float)
        spp = np.asarray(e["spp_used"], int)
        measured = _measured_debiased_bias(e, a_ref["textures"].get(tex) if a_ref else None)
        per = {}
        for label, lo, hi in distance_bands(ctx):
            sel = (R >= lo) & (R < hi)
            if sel.any():
                per[label] = {**convergence_of(e, sel), "spp_min": int(spp[sel].min()), "spp_max": int(spp[sel].max())}
                if measured is not None:
                    est = np.abs(np.asarray(e["iqm_bias_estimate"], float))[sel]
                    # > 0: the measured bias above the frame's own estimate; -inf where there is nothing to check (an
                    # unresolved frame, or one without an estimate or a reference IQM)
                    excess = np.abs(measured[sel]) - est
                    excess = np.where(np.isnan(excess), -np.inf, excess)
                    i = int(np.argmax(excess))
                    per[label].update(measured_max=float(np.nanmax(np.abs(measured[sel]))),
                                      understated=int(np.sum(excess > ctx.config.reference_iqm_accuracy)),
                                      largest_excess=float(excess[i]), largest_excess_mm=float(R[sel][i]))
        c = convergence_of(e)
        out["textures"][tex] = {"bands": per, "frames": c["frames"], "converged": c["converged"],
                                "spp_mean": float(spp.mean())}
    return out


def _measured_debiased_bias(entry, ref_entry):
    """``D / IQM(reference) - 1`` per frame (the debiased Mitsuba IQM against the noise-free reference on the
    same distances), or None without a reference of the same frames."""
    if ref_entry is None or entry.get("iqm_debiased") is None:
        return None
    R, R_ref = np.asarray(entry["range_mm"], float), np.asarray(ref_entry["range_mm"], float)
    if R.shape != R_ref.shape or not np.allclose(R, R_ref):
        return None
    return np.asarray(entry["iqm_debiased"], float) / np.asarray(ref_entry["iqm"], float) - 1


def bias_pct(v) -> str:
    """A relative bias bound as the report prints it: ``unresolved`` where it is infinite (the frame's noise
    hides the signal's IQM: no finite bound holds), else two significant digits in %."""
    if v is None or not np.isfinite(v):
        return "unresolved"
    return f"{100 * v:.2g} %"


def convergence_of(entry: dict, sel=None) -> dict:
    """``{"frames", "converged", "bound"}`` of a texture's convergence-controlled frames (those of ``sel``):
    how many reached the bias target, and the largest |estimated bias| among them, converged or not."""
    est = np.abs(np.asarray(entry["iqm_bias_estimate"], float))
    conv = np.asarray(entry["converged"], int)
    if sel is not None:
        est, conv = est[sel], conv[sel]
    return {"frames": int(est.size), "converged": int((conv == 1).sum()), "bound": float(np.nanmax(est))}


def _bound_check_text(worst, under: int, tol: float) -> str:
    """The verdict of the bias estimates against the measured bias (``worst``: the largest excess of a
    frame's measured |bias| over its |estimate|, its texture and distance)."""
    if worst is None or not np.isfinite(worst[0]):
        return "No frame has a finite estimate to check (every one is unresolved)."
    if worst[0] <= 0:
        return "Every frame's own finite estimate is at least its measured bias."
    where = f"{_pct(worst[0])}, {worst[1]} at {worst[2]:.0f} mm"
    if under == 0:
        return (f"The measured bias exceeds a frame's own estimate by at most {where}: within the reference's own "
                f"accuracy ({_pct(tol)}), so every estimate is a bound to what the reference can tell.")
    return (f"{under} frame(s) exceed their estimate by more than the reference's own accuracy ({_pct(tol)}), by up "
            f"to {where}: there the estimate is not a bound.")


def format_bias_bound(result, ctx) -> list:
    if result is None:
        return []
    rows = []
    for tex, r in result["textures"].items():
        row = {"texture": tex, "converged": f"{r['converged']} of {r['frames']}", "spp": r["spp_mean"]}
        for label in result["bands"]:
            b = r["bands"].get(label)
            row[label] = (None if b is None else
                          f"{bias_pct(b['bound'])}"
                          + (f", measured {_pct(b['measured_max'])}" if "measured_max" in b else "")
                          + f" ({b['converged']}/{b['frames']}, {b['spp_min']}-{b['spp_max']} spp)")
        rows.append(row)
    under = sum(b.get("understated", 0) for r in result["textures"].values() for b in r["bands"].values())
    excess = [(b["largest_excess"], t, b["largest_excess_mm"]) for t, r in result["textures"].items()
              for b in r["bands"].values() if "largest_excess" in b]
    checked = any("measured_max" in b for r in result["textures"].values() for b in r["bands"].values())
    worst = max(excess) if excess else None
    tol = ctx.config.reference_iqm_accuracy
    table = Table([Column("texture", align="left"), Column("frames converged", "converged"),
                   Column("mean spp", "spp", lambda v: f"{v:.0f}")]
                  + [Column(f"bound {label}", label, lambda v: v or "n/a") for label in result["bands"]], rows)
    return [f"Convergence-controlled Mitsuba frames (render.spp = 'auto'): rounds of 2 x {result['spp_round']} samples "
            f"until the estimated remaining bias of the debiased IQM is below {100 * result['target']:g} % or the next "
            f"check would pass {result['spp_max']} samples per pixel"
            + (f", or, from the second check on, until the budget fit projects more than {result['stop_factor']:g} x "
               f"{result['spp_max']} samples to reach the target (the bias falls as spp^-p: there, samples buy little)"
               if result.get("stop_factor") else "")
            + " (a frame that stops without reaching the target is flagged). Per distance band: "
            "the bound (the largest estimated |bias| over the band's frames, converged or not; for a frame that did "
            "not converge it is its estimate at the cap; 'unresolved' where a frame's noise hides the signal's IQM, "
            "so that no finite bound holds), the frames that reached the target, and the samples used. "
            + ("Beside it, the independent check: the largest bias of the same frames' debiased IQM measured against "
               "the noise-free reference. "
               + _bound_check_text(worst, under, tol)
               if checked else
               "The measured bias against the reference (the table above) is the independent check of these estimates."),
            "", table]


def results_of(ctx) -> dict:
    """The results computed so far (the key results of one section may quote another's)."""
    return getattr(ctx, "results", None) or {}


# -- 2. Error budget ---------------------------------------------------------------------------------
def _ratio_at(e, R_mm):
    """The measured/theory VTC ratio of the frame at ``R_mm``; None when no frame lies within half a
    step of it (a quoted distance the trajectory does not visit)."""
    R = np.asarray(e["range_mm"], float)
    i = int(np.argmin(np.abs(R - R_mm)))
    half_step = 0.5 * float(np.min(np.abs(np.diff(R)))) if R.size > 1 else 0.0
    if abs(R[i] - R_mm) > half_step + 1e-9:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(e["vtc_measured"][i] / e["vtc_theory"][i])


def compute_error_budget(analyses, ctx, results) -> dict:
    """Per texture: Mitsuba's and the reference's median ratio, the hypothesis, the reference's validity
    range, and the reference's ratio at the quoted distances (multiples of R0)."""
    a_mit, a_ref = analyses["mitsuba"], analyses["reference"]
    quote = [q * ctx.R0_mm for q in ctx.config.quote_at_R0]
    out = {}
    for tex, e in a_ref["textures"].items():
        m, mm_ = e["metrics"], a_mit["textures"][tex]["metrics"]
        out[tex] = {"family": texture_family(tex), "beta": e["beta"], "mitsuba_ratio": mm_["vtc_ratio_median"],
                    "reference_ratio": m["vtc_ratio_median"], "hypothesis": m.get("hypothesis_ratio_median"),
                    "reference_valid_range_mm": m["vtc_valid_range_mm"],
                    "reference_ratio_at": {f"{R:g}": _ratio_at(e, R) for R in quote}}
    return out


def format_error_budget(result, ctx) -> list:
    quote = [f"{q * ctx.R0_mm:g}" for q in ctx.config.quote_at_R0]
    rows = [{"texture": t, **r, **{f"at {q}": r["reference_ratio_at"][q] for q in quote}} for t, r in result.items()]
    cols = [Column("texture", align="left"), Column("family", align="left"), Column("beta", fmt=_num),
            Column("ratio (a) Mitsuba", "mitsuba_ratio", _num), Column("ratio (b) reference", "reference_ratio", _num),
            Column("hypothesis", fmt=_num), Column("(b) valid range (mm)", "reference_valid_range_mm", _num)]
    cols += [Column(f"(b) ratio at {q} mm", f"at {q}", _num) for q in quote]
    bb = results_of(ctx).get("bias_bound")
    if bb is not None:  # convergence-controlled frames: (a) carries the bias bound its frames reached
        for r in rows:
            r["bound"] = texture_bound_cell(bb, r["texture"])
        cols.insert(4, Column("(a) Mitsuba bias bound (estimated)", "bound", align="left"))
    return ["Median VTC ratio (measured / theory) per texture from (a) Mitsuba at the chosen samples and (b) the "
            "noise-free reference renderer on the same frames. (b) isolates texture and near-focus effects; "
            "(a) - (b) is the Monte Carlo part.", "", Table(cols, rows)]


def texture_bound_cell(bb: dict, texture: str) -> str:
    """A texture's bias bound as a table cell: the largest over its distance bands, and its converged frames."""
    t = bb["textures"][texture]
    return f"{bias_pct(max(b['bound'] for b in t['bands'].values()))} ({t['converged']}/{t['frames']} converged)"


# -- 3. Verdicts ------------------------------------------------------------------------------------
def verdict(median_err, valid_range_mm, config: PaperConfig) -> str:
    """``holds`` / ``partly`` / ``fails`` from a median error and a validity range (see PaperConfig)."""
    span = (valid_range_mm[1] - valid_range_mm[0]) if valid_range_mm else 0.0
    if median_err is not None and median_err <= config.hold_max_err and span >= config.hold_min_span_mm:
        return "holds"
    return "partly" if median_err is not None and median_err <= config.partly_max_err else "fails"


def compute_verdicts(analyses, ctx, results) -> dict:
    a_ref = analyses["reference"]
    bias = results["iqm_bias"]
    out = {}
    for tex, e in a_ref["textures"].items():
        m = e["metrics"]
        hp, med = m.get("hypothesis_ratio_median"), m["vtc_ratio_median"]
        explained = hp is not None and med is not None and abs(hp - med) <= ctx.config.hypothesis_tol
        out[tex] = {"verdict": verdict(m["vtc_ratio_median_abs_err"], m["vtc_valid_range_mm"], ctx.config),
                    "hypothesis_explains": bool(explained),
                    "mitsuba_debiased_bias_median": bias[tex]["debiased_median"]}
    return out


def unconverged_note(entry: dict) -> str:
    """With ``render.spp = "auto"``: a Mitsuba series with frames that did not reach the bias target is
    not a verdict's evidence (the verdicts are the reference's); say so beside its ratio."""
    n = int(entry.get("n_unconverged") or 0)
    return f"; not converged on {n} frame(s): the Mitsuba series is not used" if n else ""


def format_verdicts(result, ctx) -> list:
    c = ctx.config
    a_mit, a_ref = ctx.analyses["mitsuba"], ctx.analyses["reference"]
    lines = ["Verdicts from the reference renderer (the thin-lens physics without Monte Carlo noise): the claim "
             f"'(dIQM/dt)/IQM tracks the VTC' *holds* for a texture when its median |ratio - 1| is at most "
             f"{100 * c.hold_max_err:g} % and its +-{100 * a_ref['config']['valid_tol']:g} % validity range spans at "
             f"least {c.hold_min_span_mm:g} mm; *partly* when the median error is at most {100 * c.partly_max_err:g} %; "
             "otherwise it *fails*. The hypothesis *explains* a texture when its predicted median ratio is within "
             f"{c.hypothesis_tol:g} of the measured one. Mitsuba's median ratio and its IQM bias are given "
             "beside.", ""]
    rows = []
    for tex, v in result.items():
        m, mm_ = a_ref["textures"][tex]["metrics"], a_mit["textures"][tex]["metrics"]
        rows.append({"texture": tex, "family": texture_family(tex), "verdict": v["verdict"],
                     "ratio": m["vtc_ratio_median"], "err": m["vtc_ratio_median_abs_err"],
                     "valid": m["vtc_valid_range_mm"], "hypothesis": m.get("hypothesis_ratio_median"),
                     "explained": "explained" if v["hypothesis_explains"] else "not explained",
                     "mitsuba": mm_["vtc_ratio_median"], "bias": v["mitsuba_debiased_bias_median"],
                     "note": unconverged_note(a_mit["textures"][tex]).lstrip("; ")})
    rows.sort(key=lambda r: ("holds", "partly", "fails").index(r["verdict"]))
    cols = [Column("texture", align="left"), Column("family", align="left"), Column("verdict", align="left"),
            Column("median ratio", "ratio", _num), Column("median err", "err", _pct),
            Column("valid range (mm)", "valid", _num), Column("hypothesis ratio", "hypothesis", _num),
            Column("hypothesis", "explained", align="left"), Column("Mitsuba ratio", "mitsuba", _num),
            Column("Mitsuba IQM bias", "bias", _pct)]
    bb = results_of(ctx).get("bias_bound")
    if bb is not None:
        for r in rows:
            r["bound"] = texture_bound_cell(bb, r["texture"])
        cols.append(Column("Mitsuba bias bound (estimated)", "bound", align="left"))
    if any(r["note"] for r in rows):
        cols.append(Column("Mitsuba series", "note", align="left"))
    return lines + [Table(cols, rows)]


# -- 4. Spectral-slope hypothesis ----------------------------------------------------------------------
def _corr(a, b):
    return float(np.corrcoef(a, b)[0, 1])


def compute_hypothesis(analyses, ctx, results) -> dict:
    """Measured median ratio against beta and against the hypothesis, on non-periodic textures of known beta."""
    a_ref = analyses["reference"]
    names = [t for t, e in a_ref["textures"].items()
             if e["beta"] is not None and texture_family(t) not in ctx.config.hypothesis_excluded_families]
    betas = np.array([a_ref["textures"][t]["beta"] for t in names], float)
    meas = np.array([a_ref["textures"][t]["metrics"]["vtc_ratio_median"] for t in names], float)
    pred = np.array([a_ref["textures"][t]["metrics"]["hypothesis_ratio_median"] for t in names], float)
    ok = np.isfinite(meas) & np.isfinite(pred)
    enough = ok.sum() > 2
    fam = np.array([texture_family(t) in ctx.config.scaling_families for t in names], bool)
    fo = fam & ok
    return {
        "corr_beta_ratio": _corr(betas[ok], meas[ok]) if enough else None,
        "corr_pred_ratio": _corr(pred[ok], meas[ok]) if enough else None,
        "slope_per_beta": float(np.polyfit(betas[ok], meas[ok], 1)[0]) if enough else None,
        "predicted_slope_per_beta": float(np.polyfit(betas[ok], pred[ok], 1)[0]) if enough else None,
        "mean_abs_diff": float(np.mean(np.abs(meas[ok] - pred[ok]))) if ok.any() else None,
        "textures": {t: {"beta": float(b), "measured": float(m_), "predicted": float(p)}
                     for t, b, m_, p in zip(names, betas, meas, pred)},
        "noise_family": ({"corr_pred_ratio": _corr(pred[fo], meas[fo]),
                          "mean_abs_diff": float(np.mean(np.abs(meas[fo] - pred[fo]))),
                          "max_abs_diff": float(np.max(np.abs(meas[fo] - pred[fo]))), "n": int(fo.sum())}
                         if fo.sum() > 2 else None),
        "others_mean_abs_diff": (float(np.mean(np.abs(meas[ok & ~fam] - pred[ok & ~fam])))
                                 if (ok & ~fam).any() else None),
    }


def _photo_period_mm(ctx) -> str:
    photos = [t for t in ctx.reference.textures if t in TEXTURES and TEXTURES[t].kind == "photograph"]
    if not photos:
        return ""
    info = texture_info(photos[0])
    period = info["period_texels"] * ctx.reference.texel["texel_mm"]
    return (f", and the photographs repeat every {period:.0f} mm (mirrored {info['tile_texels'][0] // 2} px tiles at "
            f"{ctx.reference.texel['texel_mm']:.3f} mm per texel)")


def format_hypothesis(result, ctx) -> list:
    r = result
    ev = ctx.eval_range_mm
    lines = ["Reference renderer (no Monte Carlo noise), non-periodic textures. The hypothesis predicts the median "
             f"ratio falls with beta, through 1 at beta = 1 (over {ev[0]:.0f}-{ev[1]:.0f} mm its prediction has slope "
             f"{fmt(r['predicted_slope_per_beta'])} per unit beta).", "",
             f"- correlation of measured median ratio with beta: {_num(r['corr_beta_ratio'])}; slope "
             f"{_num(r['slope_per_beta'])} per unit beta",
             f"- correlation of measured with predicted median ratio: {_num(r['corr_pred_ratio'])}",
             f"- mean |measured - predicted| median ratio: {_num(r['mean_abs_diff'])}"]
    nf = r["noise_family"]
    if nf is not None:
        others = r["others_mean_abs_diff"]
        lines += [f"- 1/f^beta and oriented noise only ({nf['n']} textures, the family the scaling argument "
                  f"assumes): correlation of measured with predicted {_num(nf['corr_pred_ratio'])}, "
                  f"mean |measured - predicted| {_num(nf['mean_abs_diff'])}, largest {_num(nf['max_abs_diff'])}",
                  f"- the other textures (photographs, pebbles): mean |measured - predicted| "
                  f"{_num(others) if others is not None else 'n/a'}: the scaling argument does not hold for them. "
                  "Candidate reasons, not tested here: their spectra need not follow one power law over the scales "
                  f"the blur sweeps{_photo_period_mm(ctx)}."]
    return lines


# -- 5. Polynomial order (Appendix C) on measured series -----------------------------------------------
def compute_order_study(analyses, ctx, results) -> dict:
    """Per renderer and order: the median over textures of the median |ratio - 1| of the causal fit."""
    out = {}
    for label in ("mitsuba", "reference"):
        vals = {}
        for n in ctx.config.orders:
            v = [e["estimators"][f"order{n}"]["metrics"]["vtc_ratio_median_abs_err"]
                 for e in analyses[label]["textures"].values()]
            vals[str(n)] = float(np.nanmedian(np.array(v, float)))
        out[label] = vals
    return out


def format_order_study(result, ctx) -> list:
    orders = [str(n) for n in ctx.config.orders]
    rows = [{"renderer": label, **{f"order {n}": v[n] for n in orders}} for label, v in result.items()]
    table = Table([Column("renderer", align="left")] + [Column(f"order {n}", fmt=_pct) for n in orders], rows)
    return ["Median over textures of the median |ratio - 1| for the causal fit of each order (Appendix C's "
            "claim, on rendered measurements).", "", table]


# -- 6. Illumination invariance -------------------------------------------------------------------------
def _illumination_runs(ctx):
    """``(renderer, base spec, scale, seed, label)`` of every illumination dataset."""
    c = ctx.config
    runs = []
    for renderer, spec in (("reference", ctx.reference), ("mitsuba", ctx.mitsuba)):
        seed0 = spec.render.seed
        rs = [(s, seed0 + (k + 1 if renderer == "mitsuba" else 0)) for k, s in enumerate(c.illumination_scales)]
        if renderer == "mitsuba":
            rs.append((1.0, seed0 + 10))  # seed-to-seed spread at scale 1
        for scale, seed in rs:
            runs.append((renderer, spec, scale, seed, f"illum_{renderer}_x{scale:g}_s{seed}"))
    return runs


def needs_illumination(ctx) -> List[Need]:
    tex = ctx.config.illumination_texture
    return [Need(label, spec.with_overrides(textures=[tex], radiance=scale, seed=seed))
            for _, spec, scale, seed, label in _illumination_runs(ctx)]


def compute_illumination(analyses, ctx, results) -> dict:
    """RMS change of the measured VTC against the base (scale 1) series, per run."""
    tex = ctx.config.illumination_texture
    out = {}
    for renderer, _, scale, seed, label in _illumination_runs(ctx):
        base = analyses[renderer]
        ev = base["config"]["eval_range_mm"]
        v1, R = base["textures"][tex]["vtc_measured"], base["textures"][tex]["range_mm"]
        sel = _in_range(R, ev) & np.isfinite(v1)
        e = analyses[label]["textures"][tex]
        rms = float(np.sqrt(np.nanmean((e["vtc_measured"][sel] - v1[sel]) ** 2)))
        out[f"{renderer}_x{scale:g}_s{seed}"] = {"rms_change": rms, **{k: e["metrics"][k] for k in
                                                 ("vtc_ratio_median", "vtc_ratio_median_abs_err")}}
        if "iqm_bias_estimate" in e:  # convergence-controlled frames: the bound they reached, as for the base run
            c = convergence_of(e)
            out[f"{renderer}_x{scale:g}_s{seed}"].update(bias_bound=c["bound"], converged=c["converged"],
                                                         frames=c["frames"])
    return out


def format_illumination(result, ctx) -> list:
    rows = []
    for renderer, _, scale, seed, _label in _illumination_runs(ctx):
        r = result[f"{renderer}_x{scale:g}_s{seed}"]
        rows.append({"renderer": renderer, "scale": scale, "seed": seed, **r})
    table = Table([Column("renderer", align="left"), Column("scale", fmt=lambda v: f"{v:g}"),
                   Column("seed", fmt=str), Column("median ratio", "vtc_ratio_median", _num),
                   Column("median err", "vtc_ratio_median_abs_err", _pct),
                   Column("RMS change of measured VTC vs scale 1 (1/s)", "rms_change", lambda v: f"{v:.2e}")]
                  + ([Column("Mitsuba bias bound (estimated)", lambda r: r.get("bias_bound"),
                             lambda v: "-" if v is None else bias_pct(v)),
                      Column("converged", lambda r: f"{r['converged']}/{r['frames']}" if "converged" in r else "-")]
                     if any("bias_bound" in r for r in rows) else []), rows)
    return [f"Radiance scaled by {' and '.join(f'{s:g}' for s in ctx.config.illumination_scales)}, texture "
            f"{ctx.config.illumination_texture}. Reference: the IQM scales exactly, so the VTC must be unchanged to "
            "rounding. Mitsuba: each scale rendered with its own seed, so the measured VTC moves by noise; that "
            "movement is compared with the seed-to-seed spread at scale 1.", "", table]


# -- 7. Aperture sweep ------------------------------------------------------------------------------------
def needs_aperture(ctx) -> List[Need]:
    tex = ctx.config.aperture_texture
    return [Need(f"aperture_{a:g}mm", ctx.reference.with_overrides(textures=[tex], aperture_radius_mm=a))
            for a in ctx.config.apertures_mm]


def compute_aperture(analyses, ctx, results) -> dict:
    tex = ctx.config.aperture_texture
    out = {}
    for a in ctx.config.apertures_mm:
        m = analyses[f"aperture_{a:g}mm"]["textures"][tex]["metrics"]
        out[f"{a:g}"] = {k: m[k] for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err",
                                           "vtc_valid_range_mm")}
    return out


def format_aperture(result, ctx) -> list:
    near, far = ctx.config.quote_at_R0[0] * ctx.R0_mm, max(ctx.reference.distances_mm)
    rows = []
    for n in needs_aperture(ctx):
        a = n.spec.aperture_radius_mm
        rows.append({"a": a, "near": float(n.spec.blur_radius_px(near)), "far": float(n.spec.blur_radius_px(far)),
                     **result[f"{a:g}"]})
    one = lambda v: f"{v:.1f}"  # noqa: E731
    table = Table([Column("aperture (mm)", "a", lambda v: f"{v:g}"), Column(f"blur at {near:g} mm (px)", "near", one),
                   Column(f"blur at {far:g} mm (px)", "far", one), Column("median ratio", "vtc_ratio_median", _num),
                   Column("median err", "vtc_ratio_median_abs_err", _pct), Column("p90 err", "vtc_ratio_p90_abs_err", _pct),
                   Column("valid range (mm)", "vtc_valid_range_mm", _num)], rows)
    q = ctx.reference.iqm
    return [f"Aperture radius swept for the natural texture {ctx.config.aperture_texture} (reference renderer; "
            f"k = a f_px cancels in theory, but the blur must exceed the IQM offsets Lc = {q.Lc}, Lr = {q.Lr}).",
            "", table]


def key_verdicts(result, ctx) -> list:
    """The claim's verdict over the textures (reference renderer), one bullet."""
    n = len(result)
    by = {v: sorted(t for t, r in result.items() if r["verdict"] == v) for v in ("holds", "partly", "fails")}
    c = ctx.config
    text = (f"(dIQM/dt)/IQM tracks the VTC (reference renderer; median |ratio - 1| <= {100 * c.hold_max_err:g} % over "
            f">= {c.hold_min_span_mm:g} mm) for {len(by['holds'])} of {n} textures"
            + (f" ({', '.join(by['holds'])})" if by["holds"] else "")
            + f"; partly (median err <= {100 * c.partly_max_err:g} %) for {len(by['partly'])}"
            + (f" ({', '.join(by['partly'])})" if by["partly"] else "")
            + f"; fails for {len(by['fails'])}")
    verdict = ("holds" if len(by["holds"]) == n else "fails" if len(by["fails"]) == n else
               f"holds for {len(by['holds'])} of {n}, fails for {len(by['fails'])}")
    return [KeyResult(text, verdict)]


def key_iqm_bias(result, ctx) -> list:
    """The Monte Carlo part: the median over textures of the debiased IQM bias, and its worst texture."""
    med = {t: b["debiased_median"] for t, b in result.items()}
    worst = max(med, key=lambda t: abs(med[t]))
    within = sum(abs(v) <= ctx.config.bias_bound for v in med.values())
    spp = ctx.mitsuba.render.spp
    bb = results_of(ctx).get("bias_bound")
    if bb is not None:
        n = sum(r["frames"] for r in bb["textures"].values())
        c = sum(r["converged"] for r in bb["textures"].values())
        how = (f"at spp = auto (target {100 * bb['target']:g} %, cap {bb['spp_max']}; {c} of {n} frames converged, "
               f"{float(np.mean([r['spp_mean'] for r in bb['textures'].values()])):.0f} spp on average)")
    else:
        how = f"at {spp} spp"
    text = (f"Mitsuba {how}: median over textures of the debiased IQM bias "
            f"{_pct(float(np.median(list(med.values()))))}, worst {worst} {_pct(med[worst])}; within "
            f"{100 * ctx.config.bias_bound:g} % for {within} of {len(med)} textures (the verdicts are the reference's)")
    return [KeyResult(text, f"bias within {100 * ctx.config.bias_bound:g} % for {within} of {len(med)}")]


def key_hypothesis(result, ctx) -> list:
    nf = result["noise_family"]
    if nf is None:
        return []
    good = nf["mean_abs_diff"] <= ctx.config.hypothesis_tol
    text = (f"spectral-slope hypothesis on the 1/f^beta and oriented noise ({nf['n']} textures): correlation "
            f"{_num(nf['corr_pred_ratio'])}, mean |measured - predicted| ratio {_num(nf['mean_abs_diff'])}; the other "
            f"textures {_num(result['others_mean_abs_diff'])}")
    return [KeyResult(text, "explains the noise family" if good else "does not explain the noise family")]


def overview_compute(analyses, ctx, results) -> dict:
    """The summary figure's data: per texture, ``s`` with its interval and the predictor's ``s``."""
    ex, pr = results[EXP.KEY]["textures"], results[PRED.KEY]["textures"]
    return {t: {"s": r["s"], "s_predicted": (None if pr.get(t, {}).get("exponent_predicted") is None
                                             else -pr[t]["exponent_predicted"]),
                "explained": pr.get(t, {}).get("explained")} for t, r in ex.items()}


SUMMARY_FIGURE = "figures/summary.png"


def overview_figure(result, ctx, out_dir) -> Path:
    """:data:`SUMMARY_FIGURE`: the exponent ``s`` per texture with its interval against ``s = 1`` (the claim),
    and the band-limited predictor's ``s`` beside it."""
    from vtcsuite.reporting import new_figure, save_figure

    tex = list(result)
    fig = new_figure(figsize=(9, 0.3 * len(tex) + 1.6))
    ax = fig.subplots()
    y = np.arange(len(tex))[::-1]
    vals = [1.0]
    for yi, t in zip(y, tex):
        s = result[t]["s"]
        if s["lo"] is not None:
            ax.plot([s["lo"], s["hi"]], [yi, yi], "-", color="tab:red", lw=4, alpha=0.5, solid_capstyle="butt")
            vals += [s["lo"], s["hi"]]
        if s["mean"] is not None:
            ax.plot(s["mean"], yi, "o", color="tab:red", ms=5)
            vals.append(s["mean"])
        if result[t]["s_predicted"] is not None:
            ax.plot(result[t]["s_predicted"], yi - 0.3, "D", mfc="none", color="tab:blue", ms=5)
            vals.append(result[t]["s_predicted"])
    ax.axvline(1.0, color="k", ls=":", lw=1)
    lo, hi = min(vals), max(vals)
    pad = 0.05 * (hi - lo) + 0.1
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(-0.8, len(tex) - 0.4)
    ax.set_yticks(y)
    ax.set_yticklabels(tex, fontsize=8)
    ax.set_xlabel("exponent s of IQM ~ sigma^-s (the measured VTC is s x theory; the claim: s = 1, dotted)", fontsize=8)
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(axis="x", alpha=0.3)
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], color="tab:red", marker="o", lw=4, alpha=0.7,
                              label="measured s and its interval over realisations (reference renderer)"),
                       Line2D([], [], color="tab:blue", marker="D", mfc="none", ls="none",
                              label="band-limited spectral predictor"),
                       Line2D([], [], color="k", ls=":", label="s = 1 (the claim)")],
              fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, frameon=False)
    fig.tight_layout()
    path = Path(out_dir) / SUMMARY_FIGURE
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path, dpi=80)


def ttc_compute(analyses, ctx, results) -> dict:
    """The TTC report's metrics (its own report folder, :attr:`Context.ttc`), for this report's section."""
    return ctx.ttc["experiments"] if ctx.ttc else {}


def ttc_format(result, ctx) -> list:
    from vtcsuite.experiments.ttc_report import methods_table

    if not ctx.ttc:
        return ["The TTC experiments were not run (this profile leaves them out)."]
    return [f"Seed 001's time-to-collision experiments have their own report: [{ctx.ttc_link}/index.html]"
            f"({ctx.ttc_link}/index.html) (made by `{ctx.ttc['config']['made_by']}`). Median relative errors there:",
            "", methods_table(result)]


def ttc_key_results(result, ctx) -> list:
    if not result:
        return []
    from vtcsuite.experiments.ttc_report import key_result_line

    return [key_result_line(ctx.ttc)]


#: The main job's report, one declaration per section, in the order they compute (later ones read earlier
#: results); ``order`` is the order of the page (figures and the verdict table first, details last).
DEFINITION = ReportDefinition(
    name="paper", title="VTC / TVTC from the IQM: measured against theory",
    summary_figure=SUMMARY_FIGURE,
    summary_alt="exponent s per texture with its interval against s = 1, and the band-limited predictor beside it",
    sections=(
        ReportSection(key="iqm_bias", title="Monte Carlo bias of the IQM (Mitsuba against the reference)",
                      needs=_base_needs, compute=compute_iqm_bias, format=format_iqm_bias, metrics=ALL,
                      key_results=key_iqm_bias),
        ReportSection(key="bias_bound", title="Bias bound of the convergence-controlled Mitsuba frames",
                      needs=_base_needs, compute=compute_bias_bound, format=format_bias_bound, metrics=ALL),
        ReportSection(key="error_budget", title="Error budget: Monte Carlo against texture and near-focus effects",
                      needs=_base_needs, compute=compute_error_budget, format=format_error_budget,
                      metrics=None),  # a view of the analyses, whose numbers metrics.json already holds
        ReportSection(key="verdicts", title="Findings", needs=_base_needs, compute=compute_verdicts,
                      format=format_verdicts, metrics=ALL, key_results=key_verdicts),
        ReportSection(key="hypothesis", title="Spectral-slope hypothesis", needs=_base_needs, compute=compute_hypothesis,
                      format=format_hypothesis, key_results=key_hypothesis,
                      metrics=lambda r: {"corr_beta_ratio": r["corr_beta_ratio"], "corr_pred_ratio": r["corr_pred_ratio"],
                                         "slope_per_beta": r["slope_per_beta"], "textures": r["textures"],
                                         "noise_family": None if r["noise_family"] is None else
                                         {k: r["noise_family"][k] for k in ("corr_pred_ratio", "mean_abs_diff",
                                                                            "max_abs_diff")}}),
        ReportSection(key="order_study", title="Polynomial order of the causal fit (Appendix C) on measured series",
                      needs=_base_needs, compute=compute_order_study, format=format_order_study, metrics=ALL),
        ReportSection(key="illumination", title="Invariance to illumination", needs=needs_illumination,
                      compute=compute_illumination, format=format_illumination, metrics=ALL),
        ReportSection(key="aperture_sweep", title="Aperture sweep", needs=needs_aperture, compute=compute_aperture,
                      format=format_aperture, metrics=ALL),
        EXP.SECTION,
        PRED.SECTION,
        FM.SECTION,
        ReportSection(key="overview", title="Summary figure", compute=overview_compute, format=lambda r, c: [],
                      metrics=None, figures=overview_figure),  # drawn under Key results (the page's summary figure)
        ReportSection(key="ttc", title="Time-to-collision from first-order models (Meyer)", compute=ttc_compute,
                      format=ttc_format, metrics=ALL, key_results=ttc_key_results),
    ),
    key_order=("verdicts", EXP.KEY, PRED.KEY, "hypothesis", "iqm_bias", "ttc"),
    order=("overview", EXP.KEY, PRED.KEY, "verdicts", "iqm_bias", "bias_bound", "error_budget", "hypothesis", FM.KEY, "order_study",
           "illumination", "aperture_sweep", "ttc"),
)
#: The sections in compute order (each a :class:`~vtcsuite.reporting.ReportSection`).
EXPERIMENTS: Tuple[ReportSection, ...] = DEFINITION.sections


def plan(experiments, ctx) -> List[Need]:
    """The union of the datasets the experiments need, each once (one label, one spec)."""
    seen: Dict[str, Need] = {}
    for ex in experiments:
        for n in ex.needs(ctx):
            if n.label in seen:
                if seen[n.label].spec.digest != n.spec.digest:
                    raise ValueError(f"experiment {ex.key!r} needs dataset {n.label!r} with another spec")
                continue
            seen[n.label] = n
    return list(seen.values())


def _log(msg):
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def measure_rates(spec) -> dict:
    """This machine's rates now, for the cost estimate: Mitsuba camera samples/s on one Dr.Jit thread (as a
    dataset worker renders) for one frame of ``spec`` at its resolution, the kernel compiled beforehand, and
    the reference renderer's seconds per frame (it renders in this process)."""
    import drjit as dr

    from vtcsuite.render.mitsuba_renderer import build_scene, choose_variant, set_variant
    from vtcsuite.render.reference import render_reference
    from vtcsuite.scenes.textures import load_texture

    tex_name = spec.textures[0]
    tex = load_texture(tex_name)
    R = float(np.median(spec.distances_mm))
    variant = choose_variant(spec.render.variant)
    mi = set_variant(variant)
    threads = dr.thread_count()
    dr.set_thread_count(1)
    try:
        s = spec if spec.render.spp != "auto" else spec.with_overrides(
            {f"render.{k}": None for k in AUTO_ONLY_KEYS}, spp=64)
        n = 64 if spec.render.spp == "auto" else max(1, int(s.render.spp) // 2)
        scene = mi.load_dict(build_scene(s, tex, R, variant=variant, seed=1, spp=n))
        np.array(mi.render(scene, seed=1))  # compiles the kernel
        t0 = time.perf_counter()
        np.array(mi.render(scene, seed=2))
        dt = time.perf_counter() - t0
        used = int(scene.sensors()[0].sampler().sample_count())
    finally:
        dr.set_thread_count(threads)
    ref = spec.with_overrides({f"render.{k}": None for k in AUTO_ONLY_KEYS}, renderer="reference", spp=REFERENCE_SPP) \
        if spec.render.spp == "auto" else spec.with_overrides(renderer="reference")
    render_reference(ref, tex, R)  # the first call loads the compiled kernel
    t1 = time.perf_counter()
    render_reference(ref, tex, R)
    t_ref = time.perf_counter() - t1
    return {"mitsuba_samples_per_s": spec.width_px * spec.height_px * used / dt, "mitsuba_variant": variant,
            "reference_s_per_frame": t_ref}


def cost_estimate(needs, rates: dict, workers: int) -> dict:
    """Minutes the run's renders take by the cost model: Mitsuba frames x samples x pixels over the measured
    rate, on ``workers`` single-threaded workers; reference frames x the measured seconds per frame (in
    this process). For convergence-controlled frames the samples lie between the first check (two rounds
    of two halves) and the cap, so the estimate is a range."""
    lo = hi = 0.0
    n_mi = n_ref = 0
    spp_lo = spp_hi = None
    for n in needs:
        frames = len(n.spec.frame_ids())
        ren = n.spec.render
        if ren.renderer != "mitsuba":
            n_ref += frames
            continue
        n_mi += frames
        px = n.spec.width_px * n.spec.height_px
        a, b = ((4 * ren.spp_round_resolved, ren.spp_max_resolved) if ren.spp == "auto" else (ren.spp, ren.spp))
        spp_lo, spp_hi = min(a, spp_lo or a), max(b, spp_hi or b)
        lo += frames * a * px
        hi += frames * b * px
    rate = rates["mitsuba_samples_per_s"] * workers
    ref_min = n_ref * rates["reference_s_per_frame"] / 60
    return {"mitsuba_frames": n_mi, "spp_range": [spp_lo, spp_hi], "reference_frames": n_ref, "workers": workers,
            "mitsuba_min": [lo / rate / 60, hi / rate / 60], "reference_min": ref_min,
            "total_min": [lo / rate / 60 + ref_min, hi / rate / 60 + ref_min], **rates}


def estimate_line(e: dict) -> str:
    lo, hi = e["mitsuba_min"]
    span = (lambda a, b: f"{a:.1f}" if abs(a - b) < 0.05 else f"{a:.1f}-{b:.1f}")  # noqa: E731
    spp = (f"{e['spp_range'][0]}-{e['spp_range'][1]}" if e["spp_range"][0] != e["spp_range"][1]
           else f"{e['spp_range'][0]}")
    return (f"cost estimate: {e['mitsuba_frames']} Mitsuba frames x {spp} spp x pixels at "
            f"{e['mitsuba_samples_per_s'] / 1e6:.1f} M samples/s per worker (measured now) on {e['workers']} workers: "
            f"{span(lo, hi)} min; {e['reference_frames']} reference frames at {e['reference_s_per_frame']:.3f} s: "
            f"{e['reference_min']:.1f} min; renders {span(*e['total_min'])} min in all (analysis, TTC and report come "
            "on top)")


def default_ttc_dir(report_dir) -> Path:
    """Where the main job writes the TTC report: beside the report folder (``reports/ttc`` for
    ``reports/paper``) when the folder holding it is a collection of reports with the suite's landing page,
    so every paper report links to one TTC report; otherwise inside it (``REPORT/ttc``), so a run never
    writes outside the folders it was given."""
    from vtcsuite.experiments.reports import has_landing_page

    report_dir = Path(report_dir)
    return report_dir.parent / "ttc" if has_landing_page(report_dir.parent) else report_dir / "ttc"


def check_ttc_dir(ttc_dir, report_dir, out, profile, *, given: bool = False) -> None:
    """Refuse a TTC report folder that is the report folder, OUT, or a folder around either (the TTC
    report's summary.md, index.html and metrics.json would be written over the paper's); with ``given``
    (the user named one), refuse it on a profile that runs no TTC rather than ignore it."""
    if given and not PROFILES[profile].ttc:
        raise UsageError(f"--ttc-report {str(ttc_dir)!r}: the {profile} profile runs no TTC experiments")
    t = Path(os.path.abspath(ttc_dir))
    for option, other in (("--report", report_dir), ("--out", out)):
        o = Path(os.path.abspath(other))
        if t == o or t in o.parents:
            raise UsageError(f"--ttc-report {str(ttc_dir)!r} is {option} {str(other)!r} or a folder around it: the "
                             "TTC report would be written over it; give a folder of its own")


def reproduce(*, profile="quick", out="out/reproduce", report_dir=None, progress=True, spec_name="paper",
              config: PaperConfig | None = None, ttc_dir=None):
    """Plan, render, analyse, compute and report the paper's experiment; returns the report folder.

    The TTC experiments write their own report into ``ttc_dir`` (default :func:`default_ttc_dir`); this
    report links to it. The run's wall time and the number of frames rendered this run go to
    ``OUT/run.json`` (a run log), not into the report, so that a reproduction leaves the committed report
    unchanged.
    """
    t0 = time.perf_counter()
    out = Path(out)
    report_dir = Path(report_dir) if report_dir else out / "report"
    ttc_dir = Path(ttc_dir) if ttc_dir else default_ttc_dir(report_dir)
    check_ttc_dir(ttc_dir, report_dir, out, profile)
    data = out / "data"
    with output_folder(out, option="--out"):  # under the command line: joins the folder it opened
        return _reproduce(profile, out, report_dir, ttc_dir, data, progress, spec_name, config, t0)


def _reproduce(profile, out, report_dir, ttc_dir, data, progress, spec_name, config, t0):
    ctx = Context.make(spec_name, profile, config)
    needs = plan(EXPERIMENTS, ctx)
    estimate = cost_estimate(needs, measure_rates(ctx.mitsuba), os.cpu_count() or 1)
    _log(estimate_line(estimate))
    rendered = 0
    # wall seconds of each stage, as the run went (run.json; the paper-scale report's runs.json)
    stages = {"setup_and_estimate": time.perf_counter() - t0, "render": {}}
    for n in needs:
        _log(f"render {n.label} ({len(n.spec.frame_ids())} frames, {n.spec.render.renderer})")
        t1 = time.perf_counter()
        rendered += render_dataset(n.spec, data / n.label, progress=progress)["rendered"]
        stages["render"][n.label] = time.perf_counter() - t1
    _log("analyse")
    t1 = time.perf_counter()
    analyses = {n.label: analyze_dataset(data / n.label, alt_method=n.alt_method, extra_methods=n.extra_methods,
                                         eval_range_mm=ctx.config.eval_range_mm) for n in needs}
    stages["analyse"] = time.perf_counter() - t1
    ctx.set_analyses(analyses)
    cmd = f"vtcsuite reproduce --{profile} --out {out} --report {report_dir}"
    if PROFILES[profile].ttc and Path(ttc_dir) != default_ttc_dir(report_dir):
        cmd += f" --ttc-report {ttc_dir}"
    # the report folder is open (locked, inventoried) from the first figure on; under the command line it
    # joins the folder the command opened
    with output_folder(report_dir, inputs=[("data", data / n.label) for n in needs], option="--report",
                       allow_containing=True):  # --out X/work --report X: its own datasets, never inside one
        t1 = time.perf_counter()
        if PROFILES[profile].ttc:
            _log(f"time-to-collision sequences (report: {ttc_dir})")
            ctx.ttc = _ttc_report(ttc_dir, data, progress)
            ctx.ttc_link = Path(os.path.relpath(ttc_dir, report_dir)).as_posix()
        stages["ttc"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        results = DEFINITION.compute(analyses, ctx, out_dir=report_dir, log=lambda key: _log(f"compute {key}"))
        ctx.results = results
        extra = DEFINITION.metrics(results)
        extra["reproduce"] = {"profile": profile, "overrides": PROFILES[profile].record()}
        _log("report")
        shown = DEFINITION.shown_sections(results, ctx)
        write_report(data / "mitsuba", report_dir, reference_dir=data / "reference", command=cmd,
                     extra_sections=[s for k, s in shown.items() if k not in LEAD_SECTIONS], extra_metrics=extra,
                     key_results=DEFINITION.key_results(results, ctx),
                     summary_figure=FigureRef(SUMMARY_FIGURE, DEFINITION.summary_alt), definition=DEFINITION,
                     lead_sections=[s for k, s in shown.items() if k in LEAD_SECTIONS])
    stages["compute_and_report"] = time.perf_counter() - t1
    secs = time.perf_counter() - t0
    by_renderer = {"mitsuba": 0.0, "reference": 0.0}
    for n in needs:
        by_renderer[n.spec.render.renderer] = by_renderer.get(n.spec.render.renderer, 0.0) + stages["render"][n.label]
    stages["render_by_renderer"] = by_renderer
    run = {"command": cmd, "seconds": round(secs, 1), "defocus_frames_rendered": rendered,
           "stages_s": _round_stages(stages),
           "datasets": [n.label for n in needs], "report": str(report_dir),
           "ttc_report": str(ttc_dir) if PROFILES[profile].ttc else None, "estimate": estimate}
    write_json_atomic(out / "run.json", run)
    if PROFILES[profile].run_in_report:  # the paper-scale report is a measured run: it carries its wall time
        with output_folder(report_dir, option="--report"):
            write_json_atomic(Path(report_dir) / "runs.json", {
                "about": "The wall time of the run that wrote this report on this machine (frames rendered, the "
                         "cost model's estimate before it started, the wall seconds of each stage: stages_s).", "end_to_end": run})
    _log(f"done in {secs:.0f} s ({secs / 60:.1f} min; the renders were estimated at {estimate['total_min'][0]:.1f}-"
         f"{estimate['total_min'][1]:.1f} min; {rendered} frames rendered this run): {report_dir}/summary.md")
    return report_dir


def _round_stages(x):
    return {k: _round_stages(v) for k, v in x.items()} if isinstance(x, dict) else round(float(x), 1)


#: The sections shown before the per-texture panels and the main table (those carrying figures).
LEAD_SECTIONS = ("overview", EXP.KEY, PRED.KEY)


def _ttc_report(ttc_dir, data, progress) -> dict:
    """The TTC experiments, written as their own report into ``ttc_dir`` (its own output folder when it
    lies outside the report folder); returns its metrics."""
    with output_folder(ttc_dir, option="--ttc-report"):
        _, metrics = write_ttc_report(ttc_dir, data_dir=Path(data) / "ttc", progress=progress)
    return metrics
