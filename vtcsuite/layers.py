"""The package's layer map: the one place the structure is written down (layer 0: pure data).

A module may import a module of a lower layer, or one of its own group (the same prefix); never a
higher layer, nor another group of the same layer (rendering and analysis never import each other).
``tests/test_layers.py`` enforces it on every import of every module (function-local ones included);
``tools/import_graph.py`` draws it into ``reports/architecture/``.
"""

#: Import name prefix -> layer.
LAYERS = {
    "vtcsuite.errors": 0,       # error types
    "vtcsuite.imaging": 0,      # camera constants, thin-lens blur, luminance, intrinsics
    "vtcsuite.fileio": 0,       # atomic writes, strict JSON, EXR primitives
    "vtcsuite.layers": 0,       # this map
    "vtcsuite.provenance": 0,   # renderer methods and their versions (what a dataset records, verify compares)
    "vtcsuite.scenes": 1,       # specs and scene content (textures, texel rule)
    "vtcsuite.outputs": 1,      # output folders: inventory, lock, the guard on every write (never a user file)
    "vtcsuite.registry": 1,     # extension points: registries, entry points, MODULE:FUNCTION references
    "vtcsuite.datasets": 2,     # the dataset format: the contract between rendering and analysis
    # pure numerics that rendering uses too (the convergence control of render.spp = "auto" measures the
    # IQM while it renders); each imports only layer 0
    "vtcsuite.analysis.iqm": 2,          # the IQM, Eq. 3
    "vtcsuite.analysis.convergence": 2,  # the remaining-bias estimator of the debiased IQM
    "vtcsuite.render": 3,       # renderers and the frame-job engine
    "vtcsuite.analysis": 3,     # pure numerics (+ the dataset reader)
    "vtcsuite.reader": 3,       # the user-facing reader (any dataset kind as numpy arrays + ground truth)
    "vtcsuite.reporting": 4,    # the report engine
    "vtcsuite.export": 4,       # `vtcsuite export`: a dataset as 16-bit PNG or npz + CSV (uses the reader)
    "vtcsuite.training": 4,     # the training-set loader and its tar shards (uses the reader)
    "vtcsuite.experiments": 5,  # experiments composing the layers below, and their reports
    "vtcsuite.cli": 6,          # the command line, registering subcommands downward
    "vtcsuite.api": 6,          # the public Python API (typed results over the experiments and the layers below)
    "vtcsuite.testing": 6,      # pytest helpers for a user's own cue regression
    "vtcsuite.__main__": 7,     # `python -m vtcsuite`
    "vtcsuite": 8,              # the package root: the version, and the public API re-exported lazily
}
#: Layer -> what it holds (for pictures and tables).
LAYER_NAMES = {0: "errors, imaging, file I/O", 1: "specs and scene content", 2: "dataset format",
               3: "renderers, analysis", 4: "report engine", 5: "experiments", 6: "command line",
               7: "python -m vtcsuite", 8: "package root (public API)"}
#: Import name of a package -> its folder, relative to the repository root (pyproject.toml's mapping).
FOLDERS = {"vtcsuite": "vtcsuite", "vtcsuite.analysis": "analysis", "vtcsuite.render": "render",
           "vtcsuite.scenes": "scenes"}
