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

Validated like the defocus spec (:mod:`vtcsuite.scenes.spec`: a pydantic model, finite numbers,
bounded work, today's messages naming file, key and value); the poses are integrated in closed form.
"""

from __future__ import annotations

import math
from typing import Annotated, List, Literal, Mapping, Optional

import numpy as np
from pydantic import AfterValidator, Field, model_validator

from vtcsuite.imaging import Intrinsics

from .spec import (
    MAX_ACCEL_MM_S2,
    MAX_DISTANCE_MM,
    MAX_DT_S,
    MAX_FRAMES,
    MAX_LENS_MM,
    MAX_SPEED_MM_S,
    MAX_SPP,
    TEXEL_RANGE_MM,
    SpecBase,
    SpecError,
    SpecModel,
    What,
    apply_overrides,
    check_texture_keys,
    choice,
    integer,
    number,
    parse_model,
    read_toml,
    resolution,
    text,
    vector,
)

__all__ = ["SequenceSpec", "SpecError", "load_sequence_spec", "parse_sequence_spec", "rotation_matrix", "translation_integrals"]

MAX_RATE_DEG_S = 3600.0  # 10 turns per second


def _pattern_check(v):
    if len(v) < 1:
        raise ValueError("must be non-empty")
    if len(v) > 10000:
        raise ValueError("must have at most 10000 entries")
    return v


class SequenceCamera(SpecModel):
    resolution_px: resolution(32)
    fx_px: number(gt=0, le=1e6)
    fy_px: number(gt=0, le=1e6)
    principal_point_px: Optional[vector(number(ge=-1e6, le=1e6), 2, "[x, y] of numbers")] = None
    model: choice("pinhole", "thinlens") = "pinhole"
    aperture_radius_mm: Optional[number(gt=0, le=MAX_LENS_MM)] = None
    focus_distance_mm: Optional[number(gt=0, le=MAX_DISTANCE_MM)] = None


class SequenceTarget(SpecModel):
    texture: text(non_empty=True)
    texel_mm: number(ge=TEXEL_RANGE_MM[0], le=TEXEL_RANGE_MM[1])
    slant_deg: vector(number(gt=-70, lt=70, joint=True), 2, "[about_x, about_y] of numbers") = [0.0, 0.0]


class Motion(SpecModel):
    start_distance_mm: number(gt=0, le=MAX_DISTANCE_MM)
    frames: integer(ge=3, le=MAX_FRAMES)
    dt_s: number(gt=0, le=MAX_DT_S)
    velocity_mm_s: vector(number(ge=-MAX_SPEED_MM_S, le=MAX_SPEED_MM_S), 3, "[U, V, W] of numbers")
    accel_mm_s2: vector(number(ge=-MAX_ACCEL_MM_S2, le=MAX_ACCEL_MM_S2), 3, "[aU, aV, aW] of numbers") = [0.0, 0.0, 0.0]
    rotation_deg_s: vector(number(ge=-MAX_RATE_DEG_S, le=MAX_RATE_DEG_S), 3, "[A, B, C] of numbers") = [0.0, 0.0, 0.0]
    step_pattern: Annotated[List[number(gt=0, le=100)], AfterValidator(_pattern_check),
                            What("list of numbers")] = [1.0]


class SequenceRender(SpecModel):
    renderer: choice("reference", "mitsuba") = "reference"
    spp: integer(ge=1, le=MAX_SPP) = 16
    seed: integer(ge=0, lt=2**31, joint=True) = 0
    supersample: integer(ge=1, le=8, joint=True) = 3
    noise_std: number(ge=0, le=1e3) = 0.0
    variant: text() = "auto"


class SequenceAnalysis(SpecModel):
    levels: integer(ge=1, le=6, joint=True) = 3
    iterations: integer(ge=1, le=1000) = 4
    roi_fraction: number(gt=0, le=1, joint=True) = 0.6
    kalman_q: number(gt=0, le=1e6) = 1e-2  # chosen on the poster: 1e-4..1e-1 gave 2.0, 1.9, 0.9, 1.7 %
    kalman_r: number(gt=0, le=1e6) = 1e-4
    settle_tol: number(gt=0, le=1e6) = 0.1


def rotation_matrix(Omega_rad_s, t_s: float) -> np.ndarray:
    """``exp([Omega]x t)`` by Rodrigues' formula: the rotation by ``|Omega| t`` about ``Omega``."""
    Om = np.asarray(Omega_rad_s, float)
    w = float(np.linalg.norm(Om))
    if w == 0.0:
        return np.eye(3)
    K = _skew(Om / w)
    th = w * t_s
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def translation_integrals(Omega_rad_s, h_s: float):
    """``(G1, G2)`` = (integral of exp([Omega]x v) dv, integral of v exp([Omega]x v) dv) over v in [0, h].

    With ``exp([Omega]x v) = I + sin(w v) K + (1 - cos(w v)) K^2`` (unit axis ``K``, ``w = |Omega|``),
    term by term (``x = w h``)::

        G1 = h I + h (1 - cos x)/x K + h (1 - sin x / x) K^2
        G2 = h^2/2 I + h^2 (sin x - x cos x)/x^2 K + h^2 (1/2 - (cos x + x sin x - 1)/x^2) K^2

    The fractions use their Taylor series below ``x = 1e-2`` (no cancellation at small rotations).
    """
    Om = np.asarray(Omega_rad_s, float)
    w = float(np.linalg.norm(Om))
    eye = np.eye(3)
    if w == 0.0:
        return h_s * eye, 0.5 * h_s * h_s * eye
    K = _skew(Om / w)
    K2 = K @ K
    x = w * h_s
    if x < 1e-2:
        x2 = x * x
        c1 = x / 2 - x * x2 / 24 + x * x2 * x2 / 720
        c2 = x2 / 6 - x2 * x2 / 120 + x2 * x2 * x2 / 5040
        d1 = x / 3 - x * x2 / 30 + x * x2 * x2 / 840
        d2 = x2 / 8 - x2 * x2 / 144 + x2 * x2 * x2 / 5760
    else:
        s, c = math.sin(x), math.cos(x)
        c1 = (1 - c) / x
        c2 = 1 - s / x
        d1 = (s - x * c) / (x * x)
        d2 = 0.5 - (c + x * s - 1) / (x * x)
    G1 = h_s * (eye + c1 * K + c2 * K2)
    G2 = h_s * h_s * (0.5 * eye + d1 * K + d2 * K2)
    return G1, G2


def _skew(v) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], float)


class SequenceSpec(SpecBase):
    """A validated sequence spec (``kind = "sequence"``): attribute access to every table
    (``spec.motion.dt_s``), ``.data`` as plain dicts, poses and ground truth in closed form."""

    name: text(non_empty=True)
    kind: Annotated[Literal["sequence"], What("string 'sequence'")]
    description: text() = ""
    camera: SequenceCamera
    target: SequenceTarget
    motion: Motion
    render: SequenceRender = Field(default_factory=SequenceRender)
    analysis: SequenceAnalysis = Field(default_factory=SequenceAnalysis)

    @model_validator(mode="after")
    def _cross_checks(self):
        cam = self.camera
        if cam.model == "thinlens" and (cam.aperture_radius_mm is None or cam.focus_distance_mm is None):
            raise ValueError("camera.model = 'thinlens' needs camera.aperture_radius_mm and camera.focus_distance_mm")
        if self.render.renderer == "reference" and cam.model != "pinhole":  # the reference is a pinhole
            raise ValueError(f"render.renderer = 'reference' renders a pinhole camera; camera.model = "
                             f"{cam.model!r} needs renderer 'mitsuba'")
        check_texture_keys([self.target.texture], "target.texture")
        return self

    def check_plane_in_view(self) -> None:
        """The plane must fill the view in front of the camera in every frame (checked by the renderer before
        its first frame; a spec that does not is still a valid object for the pose arithmetic):
        the ray depth ``(n . O) / (n . d)`` is positive for every ray of the frame rectangle iff it is at its
        four corners (the denominator is linear in the image coordinates). A path that reaches the plane
        names the first frame that does not."""
        K = self.intrinsics
        W, H = self.width_px, self.height_px
        corners = [((x - K.xc) / K.fx, (y - K.yc) / K.fy) for x in (0.0, W) for y in (0.0, H)]
        for k, (O, M) in enumerate(self.poses()):
            n = M[:, 2]
            num = float(n @ O)
            if not all(num / (n[0] * x + n[1] * y + n[2]) > 0 for x, y in corners):
                Z0 = num / n[2]
                raise ValueError(
                    f"motion: at frame {k} (t = {k * float(self.motion.dt_s):g} s) the plane no longer fills the view "
                    f"in front of the camera (its depth on the optical axis is {Z0:.1f} mm): the path reaches the "
                    f"plane; use motion.frames <= {k}, a larger motion.start_distance_mm or a slower "
                    "motion.velocity_mm_s")

    def texture_names(self) -> list:
        return [self.target.texture]

    @property
    def width_px(self):
        return int(self.camera.resolution_px[0])

    @property
    def height_px(self):
        return int(self.camera.resolution_px[1])

    @property
    def intrinsics(self):
        c = self.camera
        pp = c.principal_point_px or [0.5 * self.width_px, 0.5 * self.height_px]
        return Intrinsics(float(c.fx_px), float(c.fy_px), float(pp[0]), float(pp[1]))

    @property
    def times_s(self):
        return np.arange(self.motion.frames) * float(self.motion.dt_s)

    def initial_pose(self):
        """``(O, M)`` at t = 0: the plane's origin on the optical axis at ``start_distance_mm`` and its
        axes rotated by ``slant_deg`` (``Ry(-about_y) Rx(about_x)``: Z_X = tan(about_y), Z_Y = tan(about_x))."""
        ax, ay = np.radians(self.target.slant_deg)
        Rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
        Ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
        return np.array([0.0, 0.0, float(self.motion.start_distance_mm)]), Ry.T @ Rx

    def poses(self):
        """Per frame ``(O, M)``: the plane's origin (mm) and axes (columns) in camera coordinates.

        Exact solution of ``dO/dt = s_k (T0 + a t) + Omega x O``, ``dM/dt = [Omega]x M`` (constant
        ``Omega``; the translation over interval k scaled by ``s_k = step_pattern[k mod len]``):
        ``M(t) = exp([Omega]x t) M(0)`` (Rodrigues) and, over one interval of length h from t_k,
        ``O(t_k + h) = E(h) O(t_k) + G1 (c + d h) - G2 d`` with ``E = exp([Omega]x h)``,
        ``c = s_k (T0 + a t_k)``, ``d = s_k a`` and ``G1``, ``G2`` from :func:`translation_integrals`
        (the variation-of-constants integral of ``E(h - u) (c + d u)`` over u in [0, h]).
        """
        m = self.motion
        O, M0 = self.initial_pose()
        T0, a = np.array(m.velocity_mm_s, float), np.array(m.accel_mm_s2, float)
        Om = np.radians(np.array(m.rotation_deg_s, float))
        pattern = m.step_pattern
        dt = float(m.dt_s)
        E = rotation_matrix(Om, dt)
        G1, G2 = translation_integrals(Om, dt)
        out = [(O.copy(), M0.copy())]
        for k in range(m.frames - 1):
            scale = pattern[k % len(pattern)]
            c, d = scale * (T0 + a * (k * dt)), scale * a
            O = E @ O + G1 @ (c + d * dt) - G2 @ d
            out.append((O.copy(), rotation_matrix(Om, (k + 1) * dt) @ M0))
        return out

    def ground_truth(self):
        """Per frame dict: plane parameters (Z0, Z_X, Z_Y), relative motion (U, V, W, A, B, C) over
        the *following* interval, and the true TTC at the principal point ``-Z0/W``."""
        m = self.motion
        T0, a = np.array(m.velocity_mm_s, float), np.array(m.accel_mm_s2, float)
        Om = np.radians(np.array(m.rotation_deg_s, float))
        pattern = m.step_pattern
        rows = []
        for k, (O, M) in enumerate(self.poses()):
            n = M[:, 2]
            Z0 = float(n @ O / n[2])
            ZX, ZY = float(-n[0] / n[2]), float(-n[1] / n[2])
            t = k * float(m.dt_s)
            T = pattern[k % len(pattern)] * (T0 + a * t)
            rows.append({"time_s": t, "Z0_mm": Z0, "Z_X": ZX, "Z_Y": ZY, "U_mm_s": float(T[0]), "V_mm_s": float(T[1]),
                         "W_mm_s": float(T[2]), "A_rad_s": float(Om[0]), "B_rad_s": float(Om[1]),
                         "C_rad_s": float(Om[2]), "ttc_centre_s": (-Z0 / T[2]) if T[2] != 0 else float("inf"),
                         "plane_origin_mm": O.tolist(), "plane_axes": M.tolist()})
        return rows

    def with_overrides(self, overrides: Mapping) -> "SequenceSpec":
        """A new validated spec; ``overrides`` maps dotted keys (``{"render.spp": 64}``) to values
        (``(table, key)`` tuples read as the same key); an unknown key is a :class:`SpecError`."""
        return apply_overrides(self, overrides, parse_sequence_spec).check_textures()


def parse_sequence_spec(raw, *, source="<dict>") -> SequenceSpec:
    """Validate a sequence spec given as a dict; no file is opened (see :func:`load_sequence_spec`)."""
    spec = parse_model(SequenceSpec, raw, source)
    spec._origin = spec._label = source
    return spec


def load_sequence_spec(path_or_name) -> SequenceSpec:
    """Load and validate a TOML sequence spec (path or built-in name); the texture file, if any, is
    opened and decoded now."""
    raw, path = read_toml(path_or_name)
    return parse_sequence_spec(raw, source=str(path)).check_textures()
