"""Sequence specs (``kind = "sequence"``): a camera moving relative to a textured plane.

Tables (see ``scenes/ttc_poster.toml``):

``[camera]``
    ``resolution_px = [w, h]``; ``fx_px``, ``fy_px`` (focal lengths in pixels); ``principal_point_px``
    (default: the image centre); ``model`` (``"pinhole"`` or ``"thinlens"``), ``aperture_radius_mm`` and
    ``focus_distance_mm`` for the thin lens.
``[target]``
    ``texture`` (library name or image path), ``texel_mm``, ``slant_deg = [about_x, about_y]``: the
    plane's rotation at t = 0 (``about_y = 17`` gives Z_X = tan 17 deg, ``about_x`` gives Z_Y = tan about_x).
``[motion]``
    ``start_distance_mm`` (Z0 at t = 0), ``frames``, ``dt_s``; ``velocity_mm_s = [U, V, W]`` and
    ``rotation_deg_s = [A, B, C]``: the plane's motion *relative to the camera* in camera
    coordinates (Meyer's convention, ``dP/dt = T + Omega x P``; a camera advancing at +250 mm/s along
    its axis is W = -250); ``accel_mm_s2 = [aU, aV, aW]`` (constant); ``step_pattern``: multipliers
    of the translation over successive frame intervals, repeating (NASA-like saw-tooth: ``[1, 1, 1, 0.6]``).
``[render]``
    ``renderer`` (``"reference"``: exact ray-plane intersection with ``supersample``^2 samples per
    pixel; ``"mitsuba"``: Mitsuba's ``perspective`` or ``thinlens`` sensor), ``spp``, ``seed``,
    ``supersample``, ``noise_std`` (additive Gaussian sensor noise, seeded, in radiance units).
``[analysis]``
    ``levels`` (pyramid levels), ``iterations``, ``roi_fraction``, ``kalman_q``, ``kalman_r``
    (process-noise density and measurement variance of the per-coefficient Kalman filters, in the
    coefficients' units: a1, a4 in px/s, the others in 1/s), ``settle_tol``.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from vtcsuite.imaging import Intrinsics

from .spec import REQUIRED, SpecError, _int, _num, _validate, read_toml

__all__ = ["SequenceSpec", "load_sequence_spec", "parse_sequence_spec"]


def _vec3(v):
    return isinstance(v, list) and len(v) == 3 and all(_num(i) for i in v)


def _vec2(v):
    return isinstance(v, list) and len(v) == 2 and all(_num(i) for i in v)


SEQUENCE_SCHEMA = {
    "": {
        "name": (lambda v: isinstance(v, str), "string", lambda v: v.strip() != "", "non-empty", REQUIRED),
        "kind": (lambda v: isinstance(v, str), "string", lambda v: v == "sequence", "'sequence'", REQUIRED),
        "description": (lambda v: isinstance(v, str), "string", None, "", ""),
    },
    "camera": {
        "resolution_px": (lambda v: isinstance(v, list) and len(v) == 2 and all(_int(i) for i in v),
                          "[width, height] of integers", lambda v: min(v) >= 32, "both >= 32", REQUIRED),
        "fx_px": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "fy_px": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "principal_point_px": (_vec2, "[x, y] of numbers", None, "", None),
        "model": (lambda v: isinstance(v, str), "string", lambda v: v in ("pinhole", "thinlens"),
                  "one of pinhole, thinlens", "pinhole"),
        "aperture_radius_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "focus_distance_mm": (_num, "number", lambda v: v > 0, "> 0", None),
    },
    "target": {
        "texture": (lambda v: isinstance(v, str), "string", lambda v: v != "", "non-empty", REQUIRED),
        "texel_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "slant_deg": (_vec2, "[about_x, about_y] of numbers", lambda v: all(abs(i) < 70 for i in v),
                      "each in (-70, 70)", [0.0, 0.0]),
    },
    "motion": {
        "start_distance_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "frames": (_int, "integer", lambda v: v >= 3, ">= 3", REQUIRED),
        "dt_s": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "velocity_mm_s": (_vec3, "[U, V, W] of numbers", None, "", REQUIRED),
        "accel_mm_s2": (_vec3, "[aU, aV, aW] of numbers", None, "", [0.0, 0.0, 0.0]),
        "rotation_deg_s": (_vec3, "[A, B, C] of numbers", None, "", [0.0, 0.0, 0.0]),
        "step_pattern": (lambda v: isinstance(v, list) and all(_num(i) for i in v), "list of numbers",
                         lambda v: len(v) >= 1 and all(i > 0 for i in v), "non-empty, all > 0", [1.0]),
    },
    "render": {
        "renderer": (lambda v: isinstance(v, str), "string", lambda v: v in ("reference", "mitsuba"),
                     "one of reference, mitsuba", "reference"),
        "spp": (_int, "integer", lambda v: v >= 1, ">= 1", 16),
        "seed": (_int, "integer", lambda v: 0 <= v < 2**31, "in [0, 2^31)", 0),
        "supersample": (_int, "integer", lambda v: 1 <= v <= 8, "in [1, 8]", 3),
        "noise_std": (_num, "number", lambda v: v >= 0, ">= 0", 0.0),
        "variant": (lambda v: isinstance(v, str), "string", None, "", "auto"),
    },
    "analysis": {
        "levels": (_int, "integer", lambda v: 1 <= v <= 6, "in [1, 6]", 3),
        "iterations": (_int, "integer", lambda v: v >= 1, ">= 1", 4),
        "roi_fraction": (_num, "number", lambda v: 0 < v <= 1, "in (0, 1]", 0.6),
        "kalman_q": (_num, "number", lambda v: v > 0, "> 0", 1e-2),  # chosen on the poster: 1e-4..1e-1 gave 2.0, 1.9, 0.9, 1.7 %
        "kalman_r": (_num, "number", lambda v: v > 0, "> 0", 1e-4),
        "settle_tol": (_num, "number", lambda v: v > 0, "> 0", 0.1),
    },
}


def _cross(d, source):
    cam = d["camera"]
    if cam["model"] == "thinlens" and (cam.get("aperture_radius_mm") is None or cam.get("focus_distance_mm") is None):
        raise SpecError(f"{source}: camera.model = 'thinlens' needs camera.aperture_radius_mm and camera.focus_distance_mm")
    if d["render"]["renderer"] == "reference" and cam["model"] != "pinhole":  # the reference is a pinhole
        raise SpecError(f"{source}: render.renderer = 'reference' renders a pinhole camera; camera.model = "
                        f"{cam['model']!r} needs renderer 'mitsuba'")


@dataclass(frozen=True)
class SequenceSpec:
    data: dict
    source: str = "<dict>"

    @property
    def name(self):
        return self.data["name"]

    @property
    def width_px(self):
        return int(self.data["camera"]["resolution_px"][0])

    @property
    def height_px(self):
        return int(self.data["camera"]["resolution_px"][1])

    @property
    def intrinsics(self):
        c = self.data["camera"]
        pp = c.get("principal_point_px") or [0.5 * self.width_px, 0.5 * self.height_px]
        return Intrinsics(float(c["fx_px"]), float(c["fy_px"]), float(pp[0]), float(pp[1]))

    @property
    def times_s(self):
        m = self.data["motion"]
        return np.arange(m["frames"]) * float(m["dt_s"])

    def poses(self, substeps: int = 64):
        """Per frame ``(O, M)``: the plane's origin (mm) and axes (columns) in camera coordinates,
        integrated with RK4 from ``dO/dt = T(t) + Omega x O``, ``dM/dt = [Omega]x M``; the
        translation over interval k is scaled by ``step_pattern[k mod len]``."""
        m, tg = self.data["motion"], self.data["target"]
        ax, ay = np.radians(tg["slant_deg"])
        Rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
        Ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
        M = Ry.T @ Rx  # Ry(-about_y): Z_X = tan(about_y), Z_Y = tan(about_x) for a single slant
        O = np.array([0.0, 0.0, float(m["start_distance_mm"])])
        T0, a = np.array(m["velocity_mm_s"], float), np.array(m["accel_mm_s2"], float)
        Om = np.radians(np.array(m["rotation_deg_s"], float))
        Wx = np.array([[0, -Om[2], Om[1]], [Om[2], 0, -Om[0]], [-Om[1], Om[0], 0]])
        pattern = m["step_pattern"]
        dt = float(m["dt_s"])
        out = [(O.copy(), M.copy())]
        for k in range(m["frames"] - 1):
            scale = pattern[k % len(pattern)]
            h = dt / substeps
            for j in range(substeps):
                t = k * dt + j * h

                def f(tt, O_):
                    return scale * (T0 + a * tt) + Wx @ O_

                k1 = f(t, O)
                k2 = f(t + h / 2, O + h / 2 * k1)
                k3 = f(t + h / 2, O + h / 2 * k2)
                k4 = f(t + h, O + h * k3)
                O = O + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                # rotation: exact for constant Omega over the substep
                th = np.linalg.norm(Om) * h
                if th > 0:
                    kx = Wx / np.linalg.norm(Om)
                    Rstep = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
                    M = Rstep @ M
            out.append((O.copy(), M.copy()))
        return out

    def ground_truth(self):
        """Per frame dict: plane parameters (Z0, Z_X, Z_Y), relative motion (U, V, W, A, B, C) over
        the *following* interval, and the true TTC at the principal point ``-Z0/W``."""
        m = self.data["motion"]
        T0, a = np.array(m["velocity_mm_s"], float), np.array(m["accel_mm_s2"], float)
        Om = np.radians(np.array(m["rotation_deg_s"], float))
        pattern = m["step_pattern"]
        rows = []
        for k, (O, M) in enumerate(self.poses()):
            n = M[:, 2]
            Z0 = float(n @ O / n[2])
            ZX, ZY = float(-n[0] / n[2]), float(-n[1] / n[2])
            t = k * float(m["dt_s"])
            T = pattern[k % len(pattern)] * (T0 + a * t)
            rows.append({"time_s": t, "Z0_mm": Z0, "Z_X": ZX, "Z_Y": ZY, "U_mm_s": float(T[0]), "V_mm_s": float(T[1]),
                         "W_mm_s": float(T[2]), "A_rad_s": float(Om[0]), "B_rad_s": float(Om[1]),
                         "C_rad_s": float(Om[2]), "ttc_centre_s": (-Z0 / T[2]) if T[2] != 0 else float("inf"),
                         "plane_origin_mm": O.tolist(), "plane_axes": M.tolist()})
        return rows

    def to_json(self):
        return json.dumps(self.data, sort_keys=True, separators=(",", ":"))

    @property
    def digest(self):
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def with_overrides(self, overrides: dict):
        """A new validated spec; ``overrides`` maps ``(table, key)`` to a value."""
        d = copy.deepcopy(self.data)
        for (table, key), v in overrides.items():
            d[table][key] = v
        return parse_sequence_spec(d, source=f"{self.source} (with overrides)")


def parse_sequence_spec(raw, *, source="<dict>") -> SequenceSpec:
    return SequenceSpec(_validate(copy.deepcopy(raw), source, SEQUENCE_SCHEMA, _cross), source)


def load_sequence_spec(path_or_name) -> SequenceSpec:
    raw, path = read_toml(path_or_name)
    return parse_sequence_spec(raw, source=str(path))
