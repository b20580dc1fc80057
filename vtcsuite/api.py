"""The public Python API of vtcsuite: one documented surface, re-exported by the package root.

Everything a user's script or test needs, with typed results (frozen dataclasses), not nested
dictionaries (each result keeps the full document it was made from as ``.document`` for anything the
types do not name)::

    import vtcsuite as vs

    spec = vs.load_spec("paper", overrides={"camera.resolution_px": [96, 96], "render.renderer": "reference",
                                            "trajectory.step_mm": 50.0, "target.textures": ["grass"]})
    vs.predict(spec).textures["grass"].verdict          # before rendering
    vs.render_dataset(spec, "out/grass")                # EXR frames + manifest
    a = vs.analyze("out/grass", measures=["tenengrad", "my_measures.py:dog"])
    a.textures["grass"].metrics.vtc_ratio_median
    a.ranking                                           # best focus measure first

Extension points (:func:`register_measure`, :func:`register_estimator`, entry points
``vtcsuite.measures`` / ``vtcsuite.estimators``) are described in ``docs/api.md`` and
:mod:`vtcsuite.registry`. Names not listed in ``vtcsuite.__all__`` are private by convention: they may
change between versions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS, DerivativeEstimate, register_estimator
from vtcsuite.analysis.focus import FOCUS_MEASURES, register_measure
from vtcsuite.analysis.pipeline import analyze_dataset
from vtcsuite.datasets import verify_dataset
from vtcsuite.errors import DatasetError, PluginError, SpecError, UsageError, VtcsuiteError
from vtcsuite.experiments import regression as _regression
from vtcsuite.experiments.dataset_sections import prepare_report
from vtcsuite.experiments.predict import predict_spec
from vtcsuite.outputs import output_folder
from vtcsuite.reader import DatasetReader, open_frames
from vtcsuite.scenes.kinds import kind_of_spec, kind_of_spec_data
from vtcsuite.scenes.spec import drop_auto_only, read_toml

__all__ = ["Analysis", "CueMetrics", "DatasetError", "DatasetReader", "DerivativeEstimate", "MeasureResult",
           "PluginError", "Prediction", "RegressionResult", "RenderSummary", "SpecError", "TextureAnalysis",
           "TexturePrediction", "UsageError", "VtcsuiteError", "analyze", "check_baseline", "estimators",
           "load_spec", "make_baseline", "measures", "open_dataset", "predict", "register_estimator",
           "register_measure", "render_dataset", "report", "verify"]

RegressionResult = _regression.RegressionResult


# -- typed results --------------------------------------------------------------------------------
@dataclass(frozen=True)
class CueMetrics:
    """The comparison of a measured VTC/TVTC with the theory over the evaluation range (see
    :func:`vtcsuite.analysis.pipeline.cue_metrics`). ``None`` where a metric is not defined, and then
    ``na_reason`` says why in one line."""

    eval_range_mm: tuple | None
    n_frames: int
    vtc_ratio_median: float | None
    vtc_ratio_median_abs_err: float | None
    vtc_ratio_p90_abs_err: float | None
    vtc_valid_range_mm: tuple | None
    vtc_correlation: float | None
    tvtc_sign_agreement: float | None
    tvtc_median_rel_err: float | None
    na_reason: str | None = None

    @classmethod
    def from_dict(cls, d: Mapping, na_reason: str | None = None) -> "CueMetrics":
        def tup(v):
            return None if v is None else tuple(v)

        return cls(tup(d.get("eval_range_mm")), int(d.get("n_frames") or 0), d.get("vtc_ratio_median"),
                   d.get("vtc_ratio_median_abs_err"), d.get("vtc_ratio_p90_abs_err"), tup(d.get("vtc_valid_range_mm")),
                   d.get("vtc_correlation"), d.get("tvtc_sign_agreement"), d.get("tvtc_median_rel_err"),
                   d.get("na_reason", na_reason))


@dataclass(frozen=True)
class MeasureResult:
    """One focus measure on one texture: ``gain_exponent`` n (``M(g I) = g^n M(I)``), ``s`` of
    ``M ~ sigma^-s`` over the evaluation range, the series used for the cues, the measured VTC and the
    metrics of the paper's estimator (``metrics``) and of each estimator by name (``estimators``)."""

    name: str
    gain_exponent: float
    s: float | None
    series: np.ndarray
    vtc_measured: np.ndarray
    metrics: CueMetrics
    metrics_per_gain: CueMetrics
    estimators: Mapping[str, CueMetrics]


@dataclass(frozen=True)
class TextureAnalysis:
    """The analysis of one texture: its frames' kinematics and blur, the IQM series, the theoretical and
    measured cues, the metrics, and the focus measures analysed beside the IQM (``measures``)."""

    name: str
    beta: float | None
    range_mm: np.ndarray
    time_s: np.ndarray
    blur_radius_px: np.ndarray
    iqm: np.ndarray
    vtc_theory: np.ndarray
    vtc_measured: np.ndarray
    tvtc_theory: np.ndarray
    tvtc_measured: np.ndarray
    metrics: CueMetrics
    measures: Mapping[str, MeasureResult]


@dataclass(frozen=True)
class Analysis:
    """What :func:`analyze` found: per texture a :class:`TextureAnalysis`; ``ranking`` (best first) and
    ``best_measure`` when focus measures were analysed; ``path`` the dataset; ``document`` the full
    ``analysis.json`` content (NaN as float NaN)."""

    path: Path
    method: str
    alt_method: str | None
    eval_range_mm: tuple | None
    na_reason: str | None
    textures: Mapping[str, TextureAnalysis]
    ranking: tuple
    best_measure: str | None
    document: dict = field(repr=False)


@dataclass(frozen=True)
class TexturePrediction:
    """The prediction for one texture (:mod:`vtcsuite.experiments.predict`): the verdict and its reason,
    the predicted exponent and median ratio over the evaluable frames, whether the camera lies inside
    the predictor's measured domain, and the per-frame curves."""

    name: str
    verdict: str
    why: str
    s_predicted: float | None
    ratio_predicted_median: float | None
    n_evaluable: int
    n_frames: int
    inside_domain: bool
    range_mm: np.ndarray
    blur_radius_px: np.ndarray
    evaluable: np.ndarray
    ratio_predicted: np.ndarray


@dataclass(frozen=True)
class Prediction:
    """:func:`predict`'s result: per texture a :class:`TexturePrediction`, the render ``cost`` estimate
    (``None`` unless asked), and the full document (``document``)."""

    spec_source: str
    textures: Mapping[str, TexturePrediction]
    cost: Mapping[str, Any] | None
    document: dict = field(repr=False)


@dataclass(frozen=True)
class RenderSummary:
    """What :func:`render` did: frames rendered now, kept from an earlier run, in all; seconds; the
    Mitsuba variant (``None`` for the reference renderer)."""

    out: Path
    rendered: int
    kept: int
    total: int
    seconds: float
    variant: str | None


# -- specs ----------------------------------------------------------------------------------------
def load_spec(source, overrides: Mapping | None = None):
    """Load and validate a spec: a TOML path or a built-in name (``"paper"``), defocus or scene
    (``kind = "scene"``) or any other kind of :data:`vtcsuite.scenes.kinds.SPEC_KINDS`, with ``overrides``
    (dotted keys, ``{"render.spp": 64, "iqm.Lc": 3}``) applied and validated. A bad key or value is a
    :class:`SpecError` naming the file, the key and the value. A number of samples given on a spec with
    ``spp = "auto"`` drops the auto-only keys (a ``UserWarning`` names them)."""
    import warnings

    raw, path = read_toml(source)
    kind = kind_of_spec_data(raw, str(path))
    spec = kind.part("loader")(source)
    if not overrides:
        return spec
    over, dropped = drop_auto_only(spec.data, overrides)
    if dropped:
        warnings.warn(f"render.spp = {over['render.spp']!r} replaces 'auto': dropped {', '.join(dropped)}", stacklevel=2)
    return spec.with_overrides(over)


def _as_spec(spec):
    return load_spec(spec) if isinstance(spec, (str, Path)) else spec


# -- rendering and datasets -----------------------------------------------------------------------
def render_dataset(spec, out, *, overwrite: bool = False, progress: bool = False) -> RenderSummary:
    """Render ``spec`` (a spec object, a path or a built-in name) into the dataset folder ``out``
    (resumed when it holds this spec's dataset; see ``vtcsuite render``)."""
    spec = _as_spec(spec)
    s = kind_of_spec(spec).part("renderer")(spec, out, overwrite=overwrite, progress=progress)
    return RenderSummary(Path(s["out"]), int(s["rendered"]), int(s["skipped"]), int(s["total"]), float(s["seconds"]),
                         s.get("variant"))


def open_dataset(path, *, verify: bool = True) -> DatasetReader:
    """Any dataset folder as a :class:`~vtcsuite.reader.DatasetReader` (frames as numpy arrays with their
    ground truth); verified first unless ``verify=False``."""
    return open_frames(path, verify=verify, command="analyze")


def verify(path):
    """:func:`vtcsuite.datasets.verify_dataset`: ``.clean``, ``.problems``, ``.warnings``, ``.stale``."""
    return verify_dataset(path)


# -- analysis -------------------------------------------------------------------------------------
def _arr(v):
    return np.asarray(v, dtype=float)


def _analysis(path, doc: dict) -> Analysis:
    cfg = doc["config"]
    textures = {}
    for name, e in doc["textures"].items():
        ms = {}
        for m, me in (e.get("measures") or {}).items():
            ms[m] = MeasureResult(m, me["gain_exponent"], None if me["exponent"] is None else -me["exponent"],
                                  _arr(me["series"]), _arr(me["vtc_measured"]), CueMetrics.from_dict(me["metrics"]),
                                  CueMetrics.from_dict(me["metrics_per_gain"]),
                                  {k: CueMetrics.from_dict(v["metrics"]) for k, v in me["estimators"].items()})
        textures[name] = TextureAnalysis(name, e.get("beta"), _arr(e["range_mm"]), _arr(e["time_s"]),
                                         _arr(e["blur_radius_px"]), _arr(e["iqm"]), _arr(e["vtc_theory"]),
                                         _arr(e["vtc_measured"]), _arr(e["tvtc_theory"]), _arr(e["tvtc_measured"]),
                                         CueMetrics.from_dict(e["metrics"]), ms)
    r = doc.get("measures") or {}
    ranking = tuple((r.get("as_defined") or {}).get("ranking") or ())
    ev = cfg.get("eval_range_mm")
    return Analysis(Path(path), cfg["method"], cfg.get("alt_method"), None if ev is None else tuple(ev),
                    cfg.get("na_reason"), textures, ranking, (r.get("as_defined") or {}).get("best"), doc)


def analyze(path, *, measures=None, method: str = "causal_poly", alt_method: str | None = "local_poly",
            iqm_source: str = "auto", write: bool = True, trust_damaged: bool = False) -> Analysis:
    """Analyse the defocus dataset at ``path`` (see ``vtcsuite analyze``): the IQM and the chosen focus
    ``measures`` (names, ``MODULE:FUNCTION`` or ``FILE.py:FUNCTION``) through one path, the cues of the
    estimator ``method`` (and ``alt_method``; names or references), the metrics and the ranking. Writes
    ``analysis.json`` into the dataset folder unless ``write=False``."""
    doc = analyze_dataset(path, method=method, alt_method=alt_method, iqm_source=iqm_source, measures=measures,
                          write=write, trust_damaged=trust_damaged)
    return _analysis(path, doc)


def report(dataset, out, *, reference=None, measures=None, method: str | None = None, trust_damaged: bool = False,
           allow_stale_reference: bool = False) -> Path:
    """Write the report of an analysed defocus dataset into ``out`` (as ``vtcsuite report``: figures,
    ``summary.md``, ``index.html``, ``metrics.json``, with the exponent, predictor and focus-measure
    sections); returns the folder. Everything is computed before the folder is written (a failing
    plug-in leaves it untouched); a ``reference`` dataset of an older renderer method is refused unless
    ``allow_stale_reference``."""
    prepared = prepare_report(dataset, reference_dir=reference, measures=measures, method=method,
                              trust_damaged=trust_damaged, allow_stale_reference=allow_stale_reference)
    with output_folder(out, overwrite=True, inputs=(("dataset", dataset), ("reference", reference))):
        return prepared.write(out)


# -- prediction -----------------------------------------------------------------------------------
def predict(spec, *, cost: bool = False) -> Prediction:
    """Before rendering: per texture of a defocus ``spec``, the evaluable frames, the predicted exponent
    and ratio, a verdict and (``cost=True``, a short calibration render) the render time and disk."""
    doc = predict_spec(_as_spec(spec), cost=cost)
    tex = {n: TexturePrediction(n, r["verdict"], r["why"], r["s_predicted"], r["ratio_predicted_median"],
                                r["n_evaluable"], r["n_frames"], bool(r["domain"]["inside"]), _arr(r["range_mm"]),
                                _arr(r["blur_radius_px"]), np.asarray(r["evaluable"], bool), _arr(r["ratio_predicted"]))
           for n, r in doc["textures"].items()}
    return Prediction(doc["spec_source"], tex, doc.get("cost"), doc)


# -- regression -----------------------------------------------------------------------------------
def make_baseline(spec, path=None, *, seeds=None, measures=(), methods=("causal_poly", "local_poly"),
                  overwrite: bool = False) -> dict:
    """A cue-metric baseline of ``spec`` (values and tolerances from the seed-to-seed spread, see
    :func:`vtcsuite.experiments.regression.make_spec_baseline`), written to ``path`` when given."""
    doc = _regression.make_spec_baseline(_as_spec(spec), seeds=seeds, measures=measures, methods=methods)
    if path is not None:
        _regression.write_spec_baseline(doc, path, overwrite=overwrite)
    return doc


def check_baseline(baseline, spec=None) -> RegressionResult:
    """Render and analyse the baseline's spec (``baseline``: a path or a document; ``spec``, if given, must
    be the baseline's) and compare every metric with its tolerance: a :class:`RegressionResult`."""
    doc = _regression.load_spec_baseline(baseline) if isinstance(baseline, (str, Path)) else baseline
    return _regression.check_spec_baseline(doc, None if spec is None else _as_spec(spec))


# -- registries -----------------------------------------------------------------------------------
def measures() -> list:
    """Every focus measure name: built-ins, run-time registrations and installed plug-ins."""
    return FOCUS_MEASURES.names()


def estimators() -> list:
    """Every cue-estimator name: built-ins, run-time registrations and installed plug-ins."""
    return DERIVATIVE_METHODS.names()
