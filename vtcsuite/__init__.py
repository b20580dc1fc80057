"""vtcsuite: a physically based rendering validation suite for active-vision motion cues.

Sub-packages (mapped by ``pyproject.toml`` onto the repository's top-level folders):

- :mod:`vtcsuite.analysis` (``analysis/``): cue theory (VTC, TVTC, blur circle, visual
  fields), the Image Quality Measure and derivative estimators.
- :mod:`vtcsuite.render` (``render/``): Mitsuba 3 and reference renderers, dataset I/O.
- :mod:`vtcsuite.scenes` (``scenes/``): declarative scene and experiment specifications.
"""

__version__ = "0.1.0"
