"""Analysis core: theory of the visual threat cues, the IQM and derivative estimation.

Public names relied on by the rest of the suite:
:func:`vtc`, :func:`tvtc`, :func:`blur_radius`, :func:`zero_tvtc_angle`, :func:`iqm`,
:func:`measured_vtc`, :func:`measured_tvtc`.
"""

from .cues import (
    blur_radius,
    blur_radius_rate,
    blur_relative_rate,
    point_kinematics,
    tvtc,
    tvtc_field,
    vtc,
    vtc_field,
    zero_tvtc_angle,
)
from .derivatives import (
    DERIVATIVE_METHODS,
    DerivativeEstimate,
    estimate_derivatives,
    measured_tvtc,
    measured_vtc,
)
from .iqm import LUMINANCE_WEIGHTS, iqm, iqm_reference, luminance

__all__ = [
    "DERIVATIVE_METHODS",
    "DerivativeEstimate",
    "LUMINANCE_WEIGHTS",
    "blur_radius",
    "blur_radius_rate",
    "blur_relative_rate",
    "estimate_derivatives",
    "iqm",
    "iqm_reference",
    "luminance",
    "measured_tvtc",
    "measured_vtc",
    "point_kinematics",
    "tvtc",
    "tvtc_field",
    "vtc",
    "vtc_field",
    "zero_tvtc_angle",
]
