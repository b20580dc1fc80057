"""``vtcsuite reproduce``: the paper's experiment, rendered, analysed and reported in one command.

Steps (``--quick`` by default; ``--full`` is the paper-scale run):

1. render the paper spec with Mitsuba (two half-budget images per frame) and with the noise-free
   reference renderer, on the same frames;
2. analyse both (``analysis.json``); the measured Monte Carlo bias of the IQM per texture is the
   Mitsuba (debiased) IQM over the reference IQM, frame by frame;
3. the paper's invariance claims: illumination scaled by 0.25 and 4 (Mitsuba, other seeds, and the
   reference), apertures swept for a natural texture (reference), polynomial orders 2, 4, 6, 8 of
   the causal fit on the measured series;
4. the spectral-slope hypothesis: measured ratio against beta across textures (reference);
5. the report (figures, ``summary.md``, ``index.html``, ``metrics.json``).

Every dataset is resumable: rerunning after a crash renders only what is missing.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import analyze_dataset
from vtcsuite.experiments.defocus_report import write_report
from vtcsuite.experiments.ttc_report import write_ttc_report
from vtcsuite.render.job import render_dataset
from vtcsuite.reporting import fmt
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import TEXTURES

__all__ = ["PROFILES", "PROFILE_ABOUT", "reproduce"]

#: Overrides of the paper spec per profile. quick: 192 px (blur above the IQM offsets from
#: 300 mm on), 20 mm steps (35 frames), 2 x 64 spp; full: the paper spec (256 px, 10 mm steps,
#: 70 frames) at 2 x 512 spp.
PROFILES = {
    "quick": {"resolution": 192, "step_mm": 20.0, "spp": 128},
    "full": {"resolution": None, "step_mm": None, "spp": 1024},
}
PROFILE_ABOUT = {"quick": "all textures, 192 px, 20 mm steps, 2 x 64 spp",
                 "full": "the paper spec (256 px, 10 mm steps), 2 x 512 spp"}
ILLUMINATION_SCALES = (0.25, 4.0)
ILLUMINATION_TEXTURE = "noise_b100"
APERTURE_TEXTURE = "grass"
APERTURES_MM = (2.0, 4.0, 8.0, 12.0)
ORDERS = (2, 4, 6, 8)


def _log(msg):
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def _fmt(v, pct=False):
    return fmt(v, pct, digits=3, pct_digits=1)


def reproduce(*, profile="quick", out="out/reproduce", report_dir=None, progress=True, spec_name="paper"):
    t0 = time.perf_counter()
    out = Path(out)
    report_dir = Path(report_dir) if report_dir else out / "report"
    base = load_spec(spec_name).with_overrides(**PROFILES[profile])
    mit = base
    ref = base.with_overrides(renderer="reference")
    data = out / "data"

    rendered = [0]

    def render(spec, name):
        _log(f"render {name} ({len(spec.frame_ids())} frames, {spec.data['render']['renderer']})")
        rendered[0] += render_dataset(spec, data / name, progress=progress)["rendered"]
        return data / name

    d_mit = render(mit, "mitsuba")
    d_ref = render(ref, "reference")
    orders = [(f"order{n}", "causal_poly", {"order": n}) for n in ORDERS]
    _log("analyse")
    a_mit = analyze_dataset(d_mit, extra_methods=orders)
    a_ref = analyze_dataset(d_ref, extra_methods=orders)
    sections = []
    extra = {}

    # -- Monte Carlo bias, measured -----------------------------------------------------------
    ev = a_mit["config"]["eval_range_mm"]
    bias_lines = ["Monte Carlo bias of the IQM measured on the same frames: Mitsuba IQM (raw, and debiased "
                  "by the two half-budget images) over the noise-free reference IQM, minus 1, over "
                  f"{ev[0]:.0f}-{ev[1]:.0f} mm. The bound this report states is the debiased column.", "",
                  "| texture | beta | raw bias median | raw bias max | debiased bias median | debiased bias max |",
                  "|---|---:|---:|---:|---:|---:|"]
    bias = {}
    for tex, e in a_mit["textures"].items():
        r = a_ref["textures"][tex]
        R = e["range_mm"]
        sel = (R >= ev[0]) & (R <= ev[1])
        raw = e["iqm_raw"][sel] / r["iqm"][sel] - 1
        deb = (e["iqm_debiased"][sel] / r["iqm"][sel] - 1) if e.get("iqm_debiased") is not None else raw
        bias[tex] = {"raw_median": float(np.median(raw)), "raw_max": float(np.max(np.abs(raw))),
                     "debiased_median": float(np.median(deb)), "debiased_max": float(np.max(np.abs(deb)))}
        b = bias[tex]
        bias_lines.append(f"| {tex} | {_fmt(e['beta'])} | {_fmt(b['raw_median'], True)} | {_fmt(b['raw_max'], True)} | "
                          f"{_fmt(b['debiased_median'], True)} | {_fmt(b['debiased_max'], True)} |")
    extra["iqm_bias"] = bias
    sections.append(("Monte Carlo bias of the IQM (Mitsuba against the reference)", bias_lines))

    # -- Error budget ---------------------------------------------------------------------------
    eb = ["Median VTC ratio (measured / theory) per texture from (a) Mitsuba at the chosen samples and (b) the "
          "noise-free reference renderer on the same frames. (b) isolates texture and near-focus effects; "
          "(a) - (b) is the Monte Carlo part.", "",
          "| texture | family | beta | ratio (a) Mitsuba | ratio (b) reference | hypothesis | (b) valid range (mm) | "
          "(b) ratio at 300 mm | (b) ratio at 600 mm |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]

    for tex, e in a_ref["textures"].items():
        m, mm_ = e["metrics"], a_mit["textures"][tex]["metrics"]
        ratio = e["vtc_measured"] / e["vtc_theory"]

        def at(Rq):
            i = int(np.argmin(np.abs(e["range_mm"] - Rq)))
            return float(ratio[i])

        fam = TEXTURES[tex].family if tex in TEXTURES else "file"
        eb.append(f"| {tex} | {fam} | {_fmt(e['beta'])} | {_fmt(mm_['vtc_ratio_median'])} | {_fmt(m['vtc_ratio_median'])} | "
                  f"{_fmt(m.get('hypothesis_ratio_median'))} | {_fmt(m['vtc_valid_range_mm'])} | {_fmt(at(300))} | "
                  f"{_fmt(at(600))} |")
    sections.append(("Error budget: Monte Carlo against texture and near-focus effects", eb))

    # -- Findings in plain words (computed from the tables above) ---------------------------------
    fams = {}
    for tex, e in a_ref["textures"].items():
        fam = TEXTURES[tex].family if tex in TEXTURES else "file"
        fams.setdefault(fam, []).append(tex)
    find = ["Verdicts from the reference renderer (the thin-lens physics without Monte Carlo noise): the claim "
            "'(dIQM/dt)/IQM tracks the VTC' *holds* for a texture when its median |ratio - 1| is at most 20 % "
            "and its +-20 % validity range spans at least 100 mm; *partly* when the median error is at most 50 %; "
            "otherwise it *fails*. The hypothesis *explains* a texture when its predicted median ratio is within "
            "0.25 of the measured one. Mitsuba's verdict is given beside where its IQM bias (table above) allows.", ""]
    verdicts = {}
    for fam, texs in fams.items():
        parts = []
        for tex in texs:
            m = a_ref["textures"][tex]["metrics"]
            mm_ = a_mit["textures"][tex]["metrics"]
            err, vr = m["vtc_ratio_median_abs_err"], m["vtc_valid_range_mm"]
            span = (vr[1] - vr[0]) if vr else 0.0
            verdict = "holds" if (err is not None and err <= 0.2 and span >= 100) else (
                "partly" if err is not None and err <= 0.5 else "fails")
            hp = m.get("hypothesis_ratio_median")
            explained = (hp is not None and m["vtc_ratio_median"] is not None and abs(hp - m["vtc_ratio_median"]) <= 0.25)
            verdicts[tex] = {"verdict": verdict, "hypothesis_explains": bool(explained),
                             "mitsuba_debiased_bias_median": bias[tex]["debiased_median"]}
            parts.append(f"{tex} {verdict} (ratio {_fmt(m['vtc_ratio_median'])}, median err {_fmt(err, True)}, "
                         f"valid {_fmt(vr)} mm; hypothesis {_fmt(hp)}: {'explained' if explained else 'not explained'}; "
                         f"Mitsuba ratio {_fmt(mm_['vtc_ratio_median'])} with IQM bias {_fmt(bias[tex]['debiased_median'], True)})")
        find.append(f"- **{fam}**: " + "; ".join(parts) + ".")
    extra["verdicts"] = verdicts
    sections.insert(0, ("Findings", find))

    # -- Spectral-slope hypothesis ----------------------------------------------------------------
    betas, meas, pred = [], [], []
    for tex, e in a_ref["textures"].items():
        if e["beta"] is None or tex in ("checker", "weave"):
            continue
        betas.append(e["beta"])
        meas.append(e["metrics"]["vtc_ratio_median"])
        pred.append(e["metrics"]["hypothesis_ratio_median"])
    betas, meas, pred = map(np.array, (betas, meas, pred))
    ok = np.isfinite(meas) & np.isfinite(pred)
    corr_beta = float(np.corrcoef(betas[ok], meas[ok])[0, 1]) if ok.sum() > 2 else None
    corr_pred = float(np.corrcoef(pred[ok], meas[ok])[0, 1]) if ok.sum() > 2 else None
    slope = float(np.polyfit(betas[ok], meas[ok], 1)[0]) if ok.sum() > 2 else None
    hyp = ["Reference renderer (no Monte Carlo noise), non-periodic textures. The hypothesis predicts the median "
           "ratio falls with beta, through 1 at beta = 1 (over 250-850 mm its prediction has slope "
           f"{float(np.polyfit(betas[ok], pred[ok], 1)[0]):.2f} per unit beta).", "",
           f"- correlation of measured median ratio with beta: {_fmt(corr_beta)}; slope {_fmt(slope)} per unit beta",
           f"- correlation of measured with predicted median ratio: {_fmt(corr_pred)}",
           f"- mean |measured - predicted| median ratio: {_fmt(float(np.mean(np.abs(meas[ok] - pred[ok]))))}"]
    names = [t for t, e in a_ref["textures"].items() if e["beta"] is not None and t not in ("checker", "weave")]
    fam = np.array([TEXTURES[t].family in ("1/f^beta noise", "anisotropic noise") if t in TEXTURES else False
                    for t in names])
    fo = fam & ok
    if fo.sum() > 2:
        hyp += [f"- 1/f^beta and oriented noise only ({int(fo.sum())} textures, the family the scaling argument "
                f"assumes): correlation of measured with predicted {_fmt(float(np.corrcoef(pred[fo], meas[fo])[0, 1]))}, "
                f"mean |measured - predicted| {_fmt(float(np.mean(np.abs(meas[fo] - pred[fo]))))}, "
                f"largest {_fmt(float(np.max(np.abs(meas[fo] - pred[fo]))))}",
                f"- the other textures (photographs, pebbles): mean |measured - predicted| "
                f"{_fmt(float(np.mean(np.abs(meas[ok & ~fam] - pred[ok & ~fam])))) if (ok & ~fam).any() else 'n/a'}: "
                "the scaling argument does not hold for them. Candidate reasons, not tested here: their spectra "
                "need not follow one power law over the scales the blur sweeps, and the photographs repeat every "
                "225 mm (mirrored 512 px tiles)."]
    noise_family = ({"corr_pred_ratio": float(np.corrcoef(pred[fo], meas[fo])[0, 1]),
                     "mean_abs_diff": float(np.mean(np.abs(meas[fo] - pred[fo]))),
                     "max_abs_diff": float(np.max(np.abs(meas[fo] - pred[fo])))} if fo.sum() > 2 else None)
    extra["hypothesis"] = {"corr_beta_ratio": corr_beta, "corr_pred_ratio": corr_pred, "slope_per_beta": slope,
                           "textures": {t: {"beta": float(b), "measured": float(m_), "predicted": float(p)}
                                        for t, b, m_, p in zip([t for t, e in a_ref["textures"].items()
                                                                if e["beta"] is not None and t not in ("checker", "weave")],
                                                               betas, meas, pred)},
                           "noise_family": noise_family}
    sections.append(("Spectral-slope hypothesis", hyp))

    # -- Polynomial order on measured series ------------------------------------------------------
    order_lines = ["Median over textures of the median |ratio - 1| for the causal fit of each order (Appendix C's "
                   "claim, on rendered measurements).", "", "| renderer | " + " | ".join(f"order {n}" for n in ORDERS) + " |",
                   "|---|" + "---:|" * len(ORDERS)]
    order_res = {}
    for label, a in (("mitsuba", a_mit), ("reference", a_ref)):
        vals = []
        for n in ORDERS:
            v = [e["estimators"][f"order{n}"]["metrics"]["vtc_ratio_median_abs_err"] for e in a["textures"].values()]
            vals.append(float(np.nanmedian(np.array(v, float))))
        order_res[label] = dict(zip(map(str, ORDERS), vals))
        order_lines.append(f"| {label} | " + " | ".join(_fmt(v, True) for v in vals) + " |")
    extra["order_study"] = order_res
    sections.append(("Polynomial order of the causal fit (Appendix C) on measured series", order_lines))

    # -- Illumination invariance -------------------------------------------------------------------
    il = ["Radiance scaled by 0.25 and 4, texture " + ILLUMINATION_TEXTURE + ". Reference: the IQM scales exactly, "
          "so the VTC must be unchanged to rounding. Mitsuba: each scale rendered with its own seed, so the "
          "measured VTC moves by noise; that movement is compared with the seed-to-seed spread at scale 1.", "",
          "| renderer | scale | seed | median ratio | median err | RMS change of measured VTC vs scale 1 (1/s) |",
          "|---|---:|---:|---:|---:|---:|"]
    il_res = {}
    sub = [ILLUMINATION_TEXTURE]
    for renderer, basespec, a_base in (("reference", ref, a_ref), ("mitsuba", mit, a_mit)):
        v1 = a_base["textures"][ILLUMINATION_TEXTURE]["vtc_measured"]
        R = a_base["textures"][ILLUMINATION_TEXTURE]["range_mm"]
        sel = (R >= ev[0]) & (R <= ev[1]) & np.isfinite(v1)
        runs = [(s, basespec.data["render"]["seed"] + (k + 1 if renderer == "mitsuba" else 0))
                for k, s in enumerate(ILLUMINATION_SCALES)]
        if renderer == "mitsuba":
            runs.append((1.0, basespec.data["render"]["seed"] + 10))  # seed-to-seed spread at scale 1
        for scale, seed in runs:
            spec = basespec.with_overrides(textures=sub, radiance=scale, seed=seed)
            d = render(spec, f"illum_{renderer}_x{scale:g}_s{seed}")
            a = analyze_dataset(d, alt_method=None)
            e = a["textures"][ILLUMINATION_TEXTURE]
            rms = float(np.sqrt(np.nanmean((e["vtc_measured"][sel] - v1[sel]) ** 2)))
            il_res[f"{renderer}_x{scale:g}_s{seed}"] = {"rms_change": rms, **{k: e["metrics"][k] for k in
                                                        ("vtc_ratio_median", "vtc_ratio_median_abs_err")}}
            il.append(f"| {renderer} | {scale:g} | {seed} | {_fmt(e['metrics']['vtc_ratio_median'])} | "
                      f"{_fmt(e['metrics']['vtc_ratio_median_abs_err'], True)} | {rms:.2e} |")
    extra["illumination"] = il_res
    sections.append(("Invariance to illumination", il))

    # -- Aperture sweep ------------------------------------------------------------------------------
    ap = [f"Aperture radius swept for the natural texture {APERTURE_TEXTURE} (reference renderer; k = a f_px cancels "
          "in theory, but the blur must exceed the IQM offsets Lc = 5, Lr = 4).", "",
          "| aperture (mm) | blur at 300 mm (px) | blur at 900 mm (px) | median ratio | median err | p90 err | valid range (mm) |",
          "|---:|---:|---:|---:|---:|---:|---:|"]
    ap_res = {}
    for a_mm in APERTURES_MM:
        spec = ref.with_overrides(textures=[APERTURE_TEXTURE], aperture_radius_mm=a_mm)
        d = render(spec, f"aperture_{a_mm:g}mm")
        e = analyze_dataset(d, alt_method=None)["textures"][APERTURE_TEXTURE]
        m = e["metrics"]
        ap_res[f"{a_mm:g}"] = {k: m[k] for k in ("vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err",
                                                 "vtc_valid_range_mm")}
        ap.append(f"| {a_mm:g} | {float(spec.blur_radius_px(300.0)):.1f} | {float(spec.blur_radius_px(900.0)):.1f} | "
                  f"{_fmt(m['vtc_ratio_median'])} | {_fmt(m['vtc_ratio_median_abs_err'], True)} | "
                  f"{_fmt(m['vtc_ratio_p90_abs_err'], True)} | {_fmt(m['vtc_valid_range_mm'])} |")
    extra["aperture_sweep"] = ap_res
    sections.append(("Aperture sweep", ap))

    # -- Time-to-collision (Meyer) ---------------------------------------------------------------
    _log("time-to-collision sequences")

    ttc_dir, ttc_lines = write_ttc_report(report_dir / "ttc", data_dir=data / "ttc", progress=progress)
    sections.append(("Time-to-collision from first-order models (Meyer)",
                     [line.replace("](", "](ttc/") if line.startswith("![") else line for line in ttc_lines[2:]]))
    extra["ttc"] = json.loads((ttc_dir / "metrics.json").read_text())["experiments"]

    _log("report")
    cmd = f"vtcsuite reproduce --{profile} --out {out} --report {report_dir}"
    extra["reproduce"] = {"profile": profile, "overrides": PROFILES[profile], "seconds": None}
    write_report(d_mit, report_dir, reference_dir=d_ref, command=cmd, extra_sections=sections, extra_metrics=extra)
    secs = time.perf_counter() - t0
    mpath = report_dir / "metrics.json"
    m = json.loads(mpath.read_text())
    m["reproduce"]["seconds"] = round(secs, 1)
    m["reproduce"]["defocus_frames_rendered_this_run"] = rendered[0]  # 0 when every dataset was resumed
    mpath.write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
    _log(f"done in {secs:.0f} s: {report_dir}/summary.md")
    return report_dir
