"""vtcsuite: a physically based rendering validation suite for active-vision motion cues.

The public Python API is re-exported here (the names of ``__all__``, defined in :mod:`vtcsuite.api`
and documented in ``docs/api.md``); everything else is private by convention. The API is loaded on
first use (``vtcsuite.analyze``), so ``import vtcsuite`` stays cheap and the worker processes that
import the suite's modules do not load the whole stack.

Sub-packages (mapped by ``pyproject.toml`` onto the repository's top-level folders):

- :mod:`vtcsuite.analysis` (``analysis/``): cue theory (VTC, TVTC, blur circle, visual
  fields), the Image Quality Measure, focus measures and derivative estimators.
- :mod:`vtcsuite.render` (``render/``): Mitsuba 3 and reference renderers, dataset I/O.
- :mod:`vtcsuite.scenes` (``scenes/``): declarative scene and experiment specifications.
"""

__version__ = "0.1.0"

#: The public API (see docs/api.md), resolved lazily from :mod:`vtcsuite.api`.
__all__ = ["Analysis", "CueMetrics", "DatasetError", "DatasetReader", "DerivativeEstimate", "MeasureResult",
           "PluginError", "Prediction", "RegressionResult", "RenderSummary", "SpecError", "TextureAnalysis",
           "TexturePrediction", "UsageError", "VtcsuiteError", "__version__", "analyze", "check_baseline",
           "estimators", "load_spec", "make_baseline", "measures", "open_dataset", "predict", "register_estimator",
           "register_measure", "render_dataset", "report", "verify"]


def __getattr__(name):
    if name in __all__:
        from vtcsuite import api

        return getattr(api, name)
    raise AttributeError(f"module 'vtcsuite' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
