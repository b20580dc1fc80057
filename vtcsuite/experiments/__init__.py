"""Experiments and their reports (the layer above rendering and analysis).

Each module here composes the layers below into one study: ``paper`` (the main job,
``vtcsuite reproduce``), ``defocus_report`` (the paper's four panels per texture),
``ttc_report`` (Meyer's sequences), ``theory_report`` (the theory figures),
``renderer_validation`` (knife edge, IQM bias) and ``regression`` (cue accuracy against the
packaged baseline).
"""
