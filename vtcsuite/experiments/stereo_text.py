"""What the stereo report's sections share: their inputs and context, the named thresholds of the findings,
and the formatting of numbers (every quoted number passes through these, from a result or the spec)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from vtcsuite.analysis.stereo_statistics import log_interp_within
from vtcsuite.experiments.stereo_study import GROSS_ERROR_PX

__all__ = ["GROSS_QUOTED_PX", "NEAR_FIELD_MM", "QUANTA_UNRESOLVED", "RANGE_LAW_TOLERANCE", "StereoContext", "StereoInputs",
           "agreement_text", "efa_text", "gross_fraction", "inside_interval", "join_parts", "km_text", "num",
           "rate_text", "res_label", "sigma_z_at"]

#: A quantised matcher's modal sample std within this many quanta (``quantum_px``) does not resolve a bound of
#: that size: its sample std takes only a few lattice values there (code flips), see
#: :func:`vtcsuite.analysis.stereo_matching.disparity_quantum_px`.
QUANTA_UNRESOLVED = 3.0
#: The near field (horizontal distance, mm) where the range-noise law is checked; the far field (distance bins
#: that start beyond it) is where the false alarms are counted apart.
NEAR_FIELD_MM = 10000.0
#: The range-noise law "holds" where every measured / predicted ratio in the near field is within this of 1.
RANGE_LAW_TOLERANCE = 0.2
#: The gross-error size (px) the report quotes (one of :data:`~vtcsuite.experiments.stereo_study.GROSS_ERROR_PX`).
GROSS_QUOTED_PX = 1.0
if GROSS_QUOTED_PX not in GROSS_ERROR_PX:
    raise ValueError(f"GROSS_QUOTED_PX = {GROSS_QUOTED_PX} is not one of GROSS_ERROR_PX {GROSS_ERROR_PX}")


@dataclass(frozen=True)
class StereoInputs:
    """What the sections compute from: the study's ``results`` (``results.json``) and, per level, the first
    realisation's maps (``arrays``, for the example figure; empty when recomputing from ``results.json``)."""

    results: dict
    arrays: dict

    @property
    def levels(self) -> list:
        return self.results["levels"]


@dataclass(frozen=True)
class StereoContext:
    """The report's context: the spec measured (overrides applied), the profile and how it was made."""

    spec: object
    profile: str = "quick"
    made_by: str = ""


# -- formatting of numbers ----------------------------------------------------------------------------
def num(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    v = float(v)
    if v == 0:
        return "0"
    if abs(v) < 10 ** -(digits - 1) or abs(v) >= 10 ** (digits + 2):
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def rate_text(r, digits=2) -> str:
    """``0.89 [0.52, 1.00] (8/9)``: a binomial rate with its interval and counts (``digits`` significant
    digits for rates below 0.1)."""
    if r is None or r.get("rate") is None:
        return "n/a"
    if max(r["rate"], r["hi"]) < 0.1:
        return f"{num(r['rate'], digits)} [{num(r['lo'], digits)}, {num(r['hi'], digits)}] ({r['k']}/{r['n']})"
    return f"{r['rate']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}] ({r['k']}/{r['n']})"


def efa_text(fa) -> str:
    """Expected false alarms with its interval."""
    if fa is None or fa.get("expected_fa") is None:
        return "n/a"
    lo, hi = fa["expected_fa_interval"]
    return f"{num(fa['expected_fa'])} [{num(lo)}, {num(hi)}]"


def res_label(lv) -> str:
    return f"{lv['rows_px']} x {lv['cols_px']}"


def gross_fraction(d) -> float | None:
    return d["ground_error_above_px"].get(f"{GROSS_QUOTED_PX:g}")


def km_text(mm) -> str:
    return f"{mm / 1000:g} m"


def inside_interval(value, r) -> bool | None:
    """Is ``value`` inside the interval ``[r["lo"], r["hi"]]`` of a rate (None when either is missing)."""
    if value is None or r is None or r.get("lo") is None:
        return None
    return r["lo"] <= value <= r["hi"]


def agreement_text(model_p, rate) -> str:
    a = inside_interval(model_p, rate)
    return "inside the measured interval" if a else ("outside the measured interval" if a is False else "n/a")


def sigma_z_at(rn, distance_mm):
    """Measured std of range at ``distance_mm``, interpolated (log) between distance bins; None outside them."""
    return log_interp_within(distance_mm, [b["distance_mm"] for b in rn], [b["sigma_z_measured_mm"] for b in rn])


def join_parts(parts) -> str:
    return "; ".join(parts)
