"""Regression tests on cue accuracy: a small fixed configuration against a committed baseline.

The configuration (:data:`REGRESSION_SPEC`): three textures of different spectral slope, 96 px,
25 mm steps, a 16 mm aperture radius (so that the blur exceeds the IQM offsets at this small
size), rendered by the reference renderer and by Mitsuba (2 x 144 spp, debiased IQM). Its metrics
(the paper-method cue metrics, the Savitzky-Golay median ratio, and the log-log slope of IQM
against the thin-lens blur radius) are compared with ``vtcsuite/data/cue_regression.json`` (package data).

Tolerances come from the measured run-to-run spread, by the rule of the user's baselines below: the
baseline is made from Mitsuba runs with seeds 1-8; a metric's value is their mean and its tolerance
the Student prediction interval of one more run (:func:`prediction_factor`, the false-alarm rate of
1 % split over the part's metrics; a floor of 1e-3, and of one frame for the TVTC sign agreement).
The check renders seed 9, which the baseline did not use. The reference renderer has no seed; its
metrics must match to 1e-6 (rounding across machines).

``vtcsuite regression --write-baseline`` regenerates the baseline on purpose; it refuses to replace
an existing file without ``--overwrite``.
"""

from __future__ import annotations

import copy
import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtcsuite.analysis.pipeline import analyze_dataset, check_document_digest, measure_cues
from vtcsuite.datasets import stamp_manifest
from vtcsuite.errors import DatasetError
from vtcsuite.analysis.ttc_pipeline import METHODS, analyze_sequence
from vtcsuite.render.job import render_dataset
from vtcsuite.render.sequence import render_sequence
from vtcsuite.scenes.sequence import load_sequence_spec
from vtcsuite.fileio import atomic_path, commit_atomic, write_text_atomic
from vtcsuite.outputs import output_folder
from vtcsuite.scenes.spec import parse_spec

__all__ = ["BASELINE_PATH", "METRICS", "REGRESSION_SPEC", "RegressionResult", "baseline_spec", "check_spec_baseline",
           "compare", "load_baseline", "load_spec_baseline", "make_baseline", "make_spec_baseline", "run_all",
           "run_config", "run_ttc_config", "spec_metrics", "write_baseline", "write_spec_baseline"]

#: Shipped with the package (package data), so that any installation can run the regression.
BASELINE_PATH = Path(__file__).resolve().parents[1] / "data" / "cue_regression.json"
METRICS = ("vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_correlation",
           "tvtc_sign_agreement", "savgol_vtc_ratio_median", "iqm_log_slope")
BASELINE_SEEDS = tuple(range(1, 9))
TOL_FLOOR = 1e-3
REFERENCE_TOL = 1e-6

REGRESSION_SPEC = {
    "name": "cue-regression",
    "description": "fixed small configuration for cue-accuracy regression tests",
    "camera": {"resolution_px": [96, 96], "fov_x_deg": 30.0, "aperture_radius_mm": 16.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["noise_b050", "noise_b100", "grass"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 225.0, "step_mm": 25.0, "speed_mm_s": 25.0},
    "render": {"renderer": "mitsuba", "spp": 288, "sampler": "multijitter", "seed": 1},
    "iqm": {"Lc": 5, "Lr": 4, "window_fraction": 0.9},
}


def run_config(renderer: str, seed: int = 1, *, workdir=None, spec_overrides=None, eval_range_mm=None) -> dict:
    """Render and analyse the regression configuration; returns ``{texture: {metric: value}}``.

    ``eval_range_mm`` forces the evaluation range (default: derived from the spec, as ``analyze`` does)."""
    d = copy.deepcopy(REGRESSION_SPEC)
    d["render"]["renderer"] = renderer
    d["render"]["seed"] = int(seed)
    for (table, key), v in (spec_overrides or {}).items():
        d[table][key] = v
    spec = parse_spec(d, source="vtcsuite.experiments.regression.REGRESSION_SPEC")
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        render_dataset(spec, Path(tmp) / "ds", progress=False)
        a = analyze_dataset(Path(tmp) / "ds", alt_method="savgol", eval_range_mm=eval_range_mm)
    out = {}
    for t, e in a["textures"].items():
        m = {k: e["metrics"][k] for k in METRICS[:5]}
        m["savgol_vtc_ratio_median"] = e["estimators"]["savgol"]["metrics"]["vtc_ratio_median"]
        ev = a["config"]["eval_range_mm"]
        sel = (e["range_mm"] >= ev[0]) & (e["range_mm"] <= ev[1])
        # d log IQM / d log sigma over the evaluation range: -1 for the paper's model IQM ~ 1/sigma
        m["iqm_log_slope"] = float(np.polyfit(np.log(e["blur_radius_px"][sel]), np.log(e["iqm"][sel]), 1)[0])
        m["n_frames"] = e["metrics"]["n_frames"]  # not compared: the resolution of the sign agreement
        out[t] = m
    return out


#: Time-to-collision regression: the poster-like sequence at 128 x 96 px, 16 frames, with seeded
#: sensor noise (sigma 0.01) so that seeds give a measurable spread.
TTC_OVERRIDES = {("camera", "resolution_px"): [128, 96], ("camera", "fx_px"): 150.0, ("camera", "fy_px"): 150.0,
                 ("motion", "frames"): 16, ("motion", "dt_s"): 0.1, ("render", "noise_std"): 0.01,
                 ("render", "supersample"): 2}
TTC_METRICS = ("median_rel_err",)


def run_ttc_config(seed: int = 1, *, workdir=None) -> dict:
    """Render and analyse the TTC regression sequence; ``{method: {metric: value}}``."""

    spec = load_sequence_spec("ttc_poster").with_overrides({**TTC_OVERRIDES, ("render", "seed"): int(seed)})
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        render_sequence(spec, Path(tmp) / "seq", progress=False)
        r = analyze_sequence(Path(tmp) / "seq")
    return {m: {k: r["metrics"][m][k] for k in TTC_METRICS} for m in METHODS if m != "direct_horn"}


def _spread(runs, names) -> dict:
    """Per key of the runs and per metric: the mean over the seeds (``value``), their std, and the tolerance
    (the prediction interval of :func:`prediction_factor`, false alarms split over the part's metrics)."""
    k = prediction_factor(len(runs), FALSE_ALARM / max(1, len(runs[0]) * len(names)))
    out = {}
    for key in runs[0]:
        out[key] = {}
        for name in names:
            raw = [r[key][name] for r in runs]
            if any(v is None for v in raw):  # n/a in some seed: nothing to compare against
                out[key][name] = {"value": None, "std": None, "tol": None, "seeds": raw}
                continue
            frames = runs[0][key].get("n_frames") if name == "tvtc_sign_agreement" else None
            out[key][name] = seed_tolerance(raw, k, sign_frames=frames)
    return out


def seed_tolerance(values, k: float, *, sign_frames=None) -> dict:
    """A metric's baseline entry from its values over the seeds: ``value`` their mean, ``std``, ``seeds`` and
    ``tol`` = ``k`` std (:func:`prediction_factor`), at least ``TOL_FLOOR``, and at least one frame in
    ``sign_frames`` for a sign agreement (it moves in steps of one frame: one flipped frame is noise)."""
    v = np.asarray(values, float)
    sd = float(v.std(ddof=1))
    floor = TOL_FLOOR if not sign_frames else max(TOL_FLOOR, 1.0 / float(sign_frames) + 1e-9)
    return {"value": float(v.mean()), "std": sd, "seeds": v.tolist(), "tol": float(max(k * sd, floor))}


def make_baseline(seeds=BASELINE_SEEDS) -> dict:
    ref = run_config("reference")
    mit = _spread([run_config("mitsuba", s) for s in seeds], METRICS)
    ttc = _spread([run_ttc_config(s) for s in seeds], TTC_METRICS)
    k = prediction_factor(len(seeds), FALSE_ALARM / (len(mit) * len(METRICS)))
    return {"about": "made by `vtcsuite regression --write-baseline`; value = mean over Mitsuba seeds "
                     f"{list(seeds)}, tolerance = the Student prediction interval of one more run ({k:.2f} std for "
                     f"the cue metrics; a false alarm of {FALSE_ALARM:g} per part; floor {TOL_FLOOR:g}, one frame for "
                     f"the TVTC sign agreement); checked with seed {max(seeds) + 1}; reference tolerance {REFERENCE_TOL:g}",
            "spec": REGRESSION_SPEC, "seed": max(seeds) + 1, "reference": ref, "mitsuba": mit,
            "ttc_overrides": {f"{t}.{k}": v for (t, k), v in TTC_OVERRIDES.items()}, "ttc": ttc}


def compare(measured: dict, baseline_part: dict, *, reference: bool, metrics_names=METRICS) -> list:
    """Failures as strings: ``texture.metric: measured vs baseline (tol)``."""
    bad = []
    for tex, metrics in baseline_part.items():
        for k in metrics_names:
            m = measured[tex][k]
            if reference:
                b, tol = metrics[k], REFERENCE_TOL * max(1.0, abs(metrics[k] or 0))
            else:
                b, tol = metrics[k]["value"], metrics[k]["tol"]
                if tol is None and metrics[k].get("seeds") is not None and b is None:
                    continue  # n/a in some of the baseline's seeds: no tolerance to hold it to
            if m is None or b is None:
                if m != b:
                    bad.append(f"{tex}.{k}: {m} vs baseline {b}")
                continue
            if abs(m - b) > tol:
                bad.append(f"{tex}.{k}: {m:.6g} vs baseline {b:.6g} (tolerance {tol:.3g})")
    return bad


def write_baseline(path=BASELINE_PATH, *, overwrite=False) -> Path:
    """Regenerate the packaged baseline: only in a source checkout (``pyproject.toml`` beside the package),
    never inside an installed package; a user's own spec gets its baseline with :func:`make_spec_baseline`."""
    path = Path(path)
    if path == BASELINE_PATH and not (BASELINE_PATH.parents[2] / "pyproject.toml").is_file():
        raise DatasetError(f"{BASELINE_PATH} is inside an installed package: the packaged baseline is rewritten only "
                           "from a source checkout; for your own spec use `vtcsuite regression --spec S --baseline "
                           "PATH --write-baseline`")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass --overwrite to regenerate the baseline on purpose")
    b = make_baseline()
    with output_folder(path.parent, overwrite=True):  # the suite replaces only a baseline it wrote
        write_text_atomic(path, json.dumps(b, indent=1, sort_keys=True) + "\n")
    return path


def run_all(path=BASELINE_PATH) -> list:
    """Run every part of the regression against the baseline; the failures as strings."""
    base = load_baseline(path)
    bad = compare(run_config("reference"), base["reference"], reference=True)
    bad += compare(run_config("mitsuba", base["seed"]), base["mitsuba"], reference=False)
    bad += compare(run_ttc_config(base["seed"]), base["ttc"], reference=False, metrics_names=TTC_METRICS)
    return bad


def load_baseline(path=BASELINE_PATH) -> dict:
    return json.loads(Path(path).read_text())


# -- the user's own spec and baseline ---------------------------------------------------------------
#: Format of a baseline file of :func:`make_spec_baseline`.
SPEC_BASELINE_FORMAT = "vtcsuite-cue-baseline/2"  # /2: values are seed means, checked at an unused seed
#: Metrics kept per (texture, measure, estimator); ``exponent`` per (texture, measure).
SPEC_METRICS = ("n_frames", "vtc_ratio_median", "vtc_ratio_median_abs_err", "vtc_ratio_p90_abs_err", "vtc_correlation",
                "tvtc_sign_agreement")
#: Seeds of a Mitsuba baseline unless told (the spread over them sets the tolerances).
DEFAULT_SEEDS = tuple(range(1, 9))
#: Probability that a clean check of a whole baseline reports any metric (split evenly over its metrics).
FALSE_ALARM = 0.01


def prediction_factor(n: int, false_alarm: float) -> float:
    """``k`` such that a new run of a metric whose ``n`` seed values have sample standard deviation ``sd``
    lies within ``mean +- k sd`` with probability ``1 - false_alarm`` (normal spread): the Student prediction
    interval, ``k = t(1 - false_alarm / 2, n - 1) sqrt(1 + 1/n)``. With few seeds ``sd`` is itself uncertain,
    and ``k`` says so: at ``false_alarm`` = 1e-3, 9.43 at n = 5, 5.01 at n = 10, 3.72 at n = 30."""
    from scipy import stats

    return float(stats.t.ppf(1 - false_alarm / 2, n - 1) * np.sqrt(1 + 1 / n))


@dataclass(frozen=True)
class RegressionResult:
    """What a check against a baseline found: ``failures`` (one line each: the metric, its value, the
    baseline and the tolerance), ``checked`` (metric count), ``seconds`` (render + analysis), ``notes``
    (facts that do not fail the check: another suite version, a plug-in file that changed)."""

    failures: tuple
    checked: int
    seconds: float
    notes: tuple = ()
    values: dict = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return not self.failures

    def message(self) -> str:
        head = (f"cue regression: {len(self.failures)} of {self.checked} metrics outside their tolerance"
                if self.failures else f"cue regression: {self.checked} metrics within their tolerance")
        return "\n".join([head, *self.failures, *(f"note: {n}" for n in self.notes)])


def spec_metrics(spec, *, measures=None, methods=None, seed=None, workdir=None, executor=None) -> dict:
    """Render ``spec`` (with ``render.seed = seed`` when given) into a temporary folder, analyse it with the
    estimators ``methods`` (default: the paper's ``causal_poly`` and ``local_poly``) for the IQM and every
    focus measure of ``measures``, and return the flat metrics ``{"TEXTURE.MEASURE.METHOD.METRIC": value,
    "TEXTURE.MEASURE.exponent": s}`` (``s`` of ``M ~ sigma^-s``). ``executor``: where the frames render (see
    :func:`vtcsuite.render.job.render_dataset`; default its own worker processes)."""
    methods = list(methods or ("causal_poly", "local_poly"))
    if seed is not None:
        spec = spec.with_overrides({"render.seed": int(seed)})
    with tempfile.TemporaryDirectory(dir=workdir, prefix="vtcsuite-regression-") as tmp:
        render_dataset(spec, Path(tmp) / "ds", progress=False, executor=executor)
        a = analyze_dataset(Path(tmp) / "ds", method=methods[0], alt_method=methods[1] if len(methods) > 1 else None,
                            measures=list(measures or []) or ["iqm"], write=False)
        out = {}
        for extra in methods[2:]:
            cues = measure_cues(Path(tmp) / "ds", a, list(a["measures"]["measures"]), method=extra)
            for tex, per in cues["textures"].items():
                for m, me in per.items():
                    for k in SPEC_METRICS:
                        out[f"{tex}.{m}.{extra}.{k}"] = me["metrics"][k]
    for tex, e in a["textures"].items():
        for m, me in e["measures"].items():
            out[f"{tex}.{m}.exponent"] = None if me["exponent"] is None else -me["exponent"]
            for method, est in me["estimators"].items():
                for k in SPEC_METRICS:
                    out[f"{tex}.{m}.{method}.{k}"] = est["metrics"][k]
    return dict(sorted(out.items()))


def _plugin_records(measures, methods) -> dict:
    from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS
    from vtcsuite.analysis.focus import FOCUS_MEASURES

    return {"measures": [FOCUS_MEASURES.resolve(m).record() for m in ["iqm", *[x for x in measures if x != "iqm"]]],
            "methods": [DERIVATIVE_METHODS.resolve(m).record() for m in methods]}


def make_spec_baseline(spec, *, seeds=None, measures=(), methods=("causal_poly", "local_poly"), workdir=None,
                       progress=None) -> dict:
    """A baseline of ``spec``'s cue metrics: the values, and per metric a tolerance from how they vary.

    Mitsuba: the spec rendered with each seed of ``seeds`` (default :data:`DEFAULT_SEEDS`); a metric's
    value is the mean over the seeds and its tolerance the half-width of the prediction interval of one
    more run, :func:`prediction_factor` times the standard deviation over the seeds (at least
    ``TOL_FLOOR``): a clean run of any seed, on any machine, falls outside with probability
    :data:`FALSE_ALARM` per metric. A check renders with a seed none of the baseline used. The reference renderer
    has no noise: one run, tolerance ``REFERENCE_TOL`` relative (at least ``REFERENCE_TOL`` absolute),
    the rounding that separates machines. The document records the spec (data, digest, source), the
    suite's version, the renderer method, the plug-ins (with their files' digests) and the runtime."""
    import vtcsuite
    from vtcsuite.scenes.kinds import SPEC_KINDS, kind_of_spec

    kind = kind_of_spec(spec)
    if kind is not SPEC_KINDS["defocus"]:
        raise DatasetError(f"{spec.source}: {kind.what}; cue baselines are made of defocus specs (one plane per "
                           "texture, the cues of the paper)")
    t0 = time.perf_counter()
    methods = list(methods)
    renderer = spec.render.renderer
    seeds = [int(spec.render.seed)] if renderer == "reference" else list(seeds or DEFAULT_SEEDS)
    if renderer == "mitsuba" and len(seeds) < 3:
        raise ValueError(f"seeds = {seeds!r}: a Mitsuba baseline needs at least 3 seeds (the spread sets the tolerances)")
    runs = []
    for s in seeds:
        if progress:
            progress(f"baseline: rendering and analysing with seed {s}")
        runs.append(spec_metrics(spec, measures=measures, methods=methods, seed=s, workdir=workdir))
    alpha = FALSE_ALARM / max(1, len(runs[0]))  # per metric: the baseline's false-alarm rate split over its metrics
    k = prediction_factor(len(seeds), alpha) if len(seeds) > 1 else 0.0
    metrics = {}
    for key in runs[0]:
        vals = [r.get(key) for r in runs]
        if any(v is None for v in vals):
            metrics[key] = {"value": vals[0], "seeds": vals, "tol": None}
            continue
        v = np.array(vals, float)
        if renderer == "reference":
            tol = max(REFERENCE_TOL * abs(v[0]), REFERENCE_TOL)
            metrics[key] = {"value": float(v[0]), "tol": tol}
        else:
            frames = runs[0].get(key.rsplit(".", 1)[0] + ".n_frames") or 1 if key.endswith(".tvtc_sign_agreement") else None
            metrics[key] = seed_tolerance(v, k, sign_frames=frames)
    how = (f"reference renderer (no noise): one run, tolerance {REFERENCE_TOL:g} relative (floor {REFERENCE_TOL:g}), "
           "the rounding between machines" if renderer == "reference" else
           f"Mitsuba with seeds {seeds}: value = their mean, tolerance = {k:.2f} x their standard deviation (the "
           f"Student prediction interval of one more run; a clean check of all {len(metrics)} metrics raises a false "
           f"alarm with probability {FALSE_ALARM:g}; floor {TOL_FLOOR:g}, one frame for the TVTC sign agreement); a "
           f"check renders with seed {max(seeds) + 1}, which the baseline did not use")
    from vtcsuite.provenance import method_record

    doc = {"format": SPEC_BASELINE_FORMAT, "spec": spec.data, "spec_digest": spec.digest, "spec_source": spec.source,
           "vtcsuite_version": vtcsuite.__version__, "renderer_method": method_record(renderer), "seeds": seeds,
           "check_seed": seeds[0] if renderer == "reference" else max(seeds) + 1,
           "methods": methods, "measures": ["iqm", *[m for m in measures if m != "iqm"]],
           "plugins": _plugin_records(measures, methods), "tolerance_rule": how, "metrics": metrics,
           "runtime_s": round(time.perf_counter() - t0, 1)}
    return stamp_manifest(doc)


def load_spec_baseline(path) -> dict:
    """Read a baseline of :func:`make_spec_baseline`; a file that is not one, or was edited after it was
    written (its ``content_digest`` does not match), is a :class:`~vtcsuite.errors.DatasetError`."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"baseline {str(p)!r} does not exist (make it with `vtcsuite regression --spec SPEC "
                           f"--baseline {p} --write-baseline`)")
    try:
        doc = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"baseline {str(p)!r} is not JSON ({exc})") from None
    if isinstance(doc, dict) and doc.get("format") == "vtcsuite-cue-baseline/1":
        raise DatasetError(f"{p} is a cue baseline of an earlier vtcsuite (format vtcsuite-cue-baseline/1: first-seed "
                           "values, checked at that seed); make it again with --write-baseline --overwrite")
    if not isinstance(doc, dict) or doc.get("format") != SPEC_BASELINE_FORMAT:
        raise DatasetError(f"{p} is not a vtcsuite cue baseline (format "
                           f"{doc.get('format') if isinstance(doc, dict) else None!r}, want {SPEC_BASELINE_FORMAT!r})")
    check_document_digest(p, doc, "make it again with --write-baseline --overwrite")
    return doc


def baseline_spec(doc: dict):
    """The spec a baseline was made for, re-validated (its digest must match the one recorded)."""
    spec = parse_spec(doc["spec"], source=f"{doc.get('spec_source')} (as recorded in the baseline)")
    if spec.digest != doc["spec_digest"]:
        raise DatasetError(f"the baseline's spec no longer validates to its digest ({spec.digest[:12]} against "
                           f"{doc['spec_digest'][:12]}): a texture file changed; make the baseline again")
    return spec


def check_spec_baseline(baseline: dict, spec=None, *, workdir=None, executor=None) -> RegressionResult:
    """Render and analyse the baseline's spec (``spec``, if given, must have the baseline's digest) with the
    baseline's check seed (one it did not use), measures and estimators, and compare every metric with its
    tolerance."""
    import vtcsuite

    spec = spec if spec is not None else baseline_spec(baseline)
    if spec.digest != baseline["spec_digest"]:
        raise DatasetError(f"{spec.source}: not the spec of this baseline (digest {spec.digest[:12]}, the baseline's "
                           f"{baseline['spec_digest'][:12]} from {baseline.get('spec_source')}); make a baseline for "
                           "it with --write-baseline")
    t0 = time.perf_counter()
    measures = [m for m in baseline["measures"] if m != "iqm"]
    got = spec_metrics(spec, measures=measures, methods=baseline["methods"], seed=baseline["check_seed"],
                       workdir=workdir, executor=executor)
    secs = time.perf_counter() - t0
    bad, compared = [], 0
    for key, b in baseline["metrics"].items():
        v = got.get(key)
        if b["tol"] is None or b["value"] is None or v is None:
            if (v is None) != (b["value"] is None):
                bad.append(f"{key} = {v} (baseline {b['value']})")
                compared += 1
            continue
        compared += 1
        if not abs(v - b["value"]) <= b["tol"]:
            bad.append(f"{key} = {v:.6g}, baseline {b['value']:.6g} +- {b['tol']:.3g} (off by {v - b['value']:+.3g})")
    for key in sorted(set(got) - set(baseline["metrics"])):
        bad.append(f"{key} = {got[key]}: not in the baseline (another texture, measure or estimator?)")
    notes = []
    n_na = len(baseline["metrics"]) - compared
    if n_na:
        notes.append(f"{n_na} metric(s) n/a in the baseline and now (not compared)")
    from vtcsuite.provenance import method_id

    renderer = spec.render.renderer
    was = (baseline.get("renderer_method") or {}).get("method")
    if was and was != method_id(renderer):
        notes.append(f"baseline rendered with {was}, this vtcsuite renders {method_id(renderer)}: a failure may be the "
                     "method change (make the baseline again if it is)")
    if baseline.get("vtcsuite_version") != vtcsuite.__version__:
        notes.append(f"baseline made by vtcsuite {baseline.get('vtcsuite_version')}, this is {vtcsuite.__version__}")
    now = _plugin_records(measures, baseline["methods"])
    for kind in ("measures", "methods"):
        for old, new in zip(baseline["plugins"][kind], now[kind]):
            if old.get("origin") != new.get("origin"):
                notes.append(f"{kind[:-1]} {old['name']!r}: baseline from {old.get('origin')}, now {new.get('origin')}")
    return RegressionResult(tuple(bad), compared, secs, tuple(notes), got)


def write_spec_baseline(doc: dict, path, *, overwrite: bool = False) -> Path:
    """Write a baseline document to ``path``, atomically: a new file, or (``overwrite``) a baseline this suite
    wrote, which proves itself (its ``content_digest`` matches its contents, as a dataset's manifest does).
    Anything else at ``path`` (a user's file, an edited baseline, a link) is never replaced. A single
    self-proving file: no inventory or lock is left in the user's folder."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise DatasetError(f"{path} is a link or not a file; refusing to replace it")
    if path.exists():
        if not overwrite:
            raise FileExistsError(f"{path} exists; pass --overwrite to replace the baseline on purpose")
        try:
            load_spec_baseline(path)
        except DatasetError as exc:
            raise DatasetError(f"{path} is not a baseline this suite wrote, or was edited since ({exc}); refusing to "
                               "replace it") from None
    tmp = atomic_path(path, note=False)
    try:
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        commit_atomic(tmp, path, guarded=False)
    finally:
        tmp.unlink(missing_ok=True)
    return path
