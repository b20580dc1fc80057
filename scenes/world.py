r"""World specs (``kind = "world"``): a plan-view world of textured walls for closed-loop navigation.

A world is a set of vertical textured rectangles (walls and obstacle plates) standing on the floor,
an observer moving in the horizontal plane with a thin-lens camera at its eye, a rig of fixation
directions and a control period (see ``scenes/world_*.toml`` and ``docs/worlds.md``).

Frames. The **plan-view world frame** is in mm: ``X``, ``Y`` horizontal, ``Z`` up from the floor;
headings and directions are in degrees counter-clockwise from ``+X`` seen from above. A wall is the
plan segment ``start_mm -> end_mm`` extruded from ``Z = bottom_mm`` to ``bottom_mm + height_mm``.
The eye is at ``Z = observer.eye_height_mm``. The **camera frame** of a view (:func:`view_plates`)
is OpenCV's (:mod:`vtcsuite.scenes.geometry`): the pinhole at the eye, ``z`` forward along the
horizontal optical axis toward the look-at point, ``x`` to the right (``(sin a, -cos a, 0)`` in the
world for an axis at angle ``a``), ``y`` down (world ``-Z``).

Fixation model (see ``docs/worlds.md``): saccade and fixate. At the start of
each control step the rig's N body-relative directions (``fixations.directions_deg``, 0 = heading,
+ = left) pick N world points, the first wall hit at eye height along each ray
(:func:`fixation_points`, :func:`cast_ray`); during the step the camera of fixation ``i`` stays at
the eye and turns to keep its point ``P_i`` on the optical axis. For straight motion at constant
velocity ``v`` the point kinematics of Appendix B hold exactly (:func:`fixation_truth`):

.. math:: R = |P - E|, \qquad \dot R = -v \cdot u, \qquad \ddot R = \frac{v^2 - \dot R^2}{R},
          \qquad u = (P - E) / R.

Tables: ``[world]`` (``name``, ``description``); ``[[walls]]`` (``name``, ``start_mm``, ``end_mm``,
``height_mm``, ``bottom_mm``, ``texture``, ``texel_mm``, ``tiling``, ``offset_mm``, ``contrast``);
``[observer]`` (``start_mm``, ``heading_deg``, ``speed_mm_s``, ``eye_height_mm``,
``body_radius_mm``); ``[camera]`` (as the defocus spec's: ``resolution_px``, ``fov_x_deg`` or
``focal_length_mm`` with ``sensor_width_mm``, ``aperture_radius_mm`` or ``f_number``,
``focus_distance_mm`` = R0, ``pixel_filter``); ``[fixations]`` (``directions_deg``, ``window_px``,
``max_range_mm``); ``[control]`` (``dt_s``, ``frames_per_step``, ``steps``, ``clearance_mm``,
``max_turn_deg``, ``min_speed_mm_s``); ``[iqm]`` (``Lc``, ``Lr``); ``[render]`` (``renderer``,
``variant``, ``spp``, ``sampler``, ``seed``, ``noise_std``). Errors name the file, the key
(``walls[1].height_mm``) and the value, as every spec's.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Annotated, List, Literal, Mapping, NamedTuple, Optional

import numpy as np
from pydantic import AfterValidator, Field, PrivateAttr, model_validator

from vtcsuite.errors import SpecError
from vtcsuite.imaging import blur_radius

from .geometry import Plate
from .spec import check_lens_choices
from .kinds import check_spec_kind
from .spec import (
    MAX_DISTANCE_MM,
    MAX_DT_S,
    MAX_FRAMES,
    MAX_SIZE_MM,
    MAX_SPEED_MM_S,
    MAX_SPP,
    MITSUBA_SAMPLERS,
    MITSUBA_VARIANTS,
    Camera,
    CameraProperties,
    Length,
    SpecBase,
    SpecModel,
    TexelMM,
    What,
    apply_overrides,
    choice,
    drop_nones,
    integer,
    number,
    parse_model,
    read_toml,
    text,
    vector,
)
from .textures import TILINGS, check_texture, default_tiling, texel_size_mm

__all__ = ["MAX_RENDERS", "Pose", "RayHit", "WorldSpec", "cast_ray", "check_pose", "fixation_hits",
           "fixation_points", "fixation_truth", "heading_velocity", "load_world_spec", "parse_world",
           "view_plates", "wall_distances_mm"]

#: At most this many fixation views per run (steps x fixations x (frames_per_step + 1)).
MAX_RENDERS = 1_000_000
#: Plan coordinates are bounded like every other length of a spec.
Coord = number(ge=-MAX_DISTANCE_MM, le=MAX_DISTANCE_MM, joint=True)
XY = vector(Coord, 2, "[x, y] of numbers")


def _directions_check(v):
    if len(v) < 1:
        raise ValueError("must list at least one fixation direction (the observer would see nothing)")
    if len(v) > 64:
        raise ValueError("must list at most 64 directions")
    if len({float(d) for d in v}) != len(v):
        raise ValueError("must not repeat a direction")
    return v


class WorldInfo(SpecModel):
    name: text(non_empty=True)
    description: text() = ""


class Wall(SpecModel):
    name: text(non_empty=True)
    start_mm: XY
    end_mm: XY
    height_mm: number(gt=0, le=MAX_SIZE_MM)
    bottom_mm: number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True) = 0.0
    texture: text(non_empty=True)
    texel_mm: Optional[TexelMM] = None
    tiling: Optional[choice(*TILINGS)] = None
    offset_mm: vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[dx, dy] of numbers") = [0.0, 0.0]
    contrast: number(gt=0, le=1, joint=True) = 1.0


class Observer(SpecModel):
    start_mm: XY
    heading_deg: number(ge=-360, le=360, joint=True) = 0.0
    speed_mm_s: number(gt=0, le=MAX_SPEED_MM_S)
    eye_height_mm: number(gt=0, le=MAX_SIZE_MM)
    body_radius_mm: number(gt=0, le=MAX_SIZE_MM)


class Fixations(SpecModel):
    directions_deg: Annotated[List[number(gt=-180, le=180)], AfterValidator(_directions_check),
                              What("list of numbers")]
    window_px: vector(integer(ge=1, le=1 << 14), 2, "[width, height] of integers")
    max_range_mm: Length


class Control(SpecModel):
    dt_s: number(gt=0, le=MAX_DT_S)
    frames_per_step: integer(ge=1, le=10000)
    steps: integer(ge=1, le=MAX_FRAMES)
    clearance_mm: Length
    max_turn_deg: number(gt=0, le=180)
    min_speed_mm_s: number(gt=0, le=MAX_SPEED_MM_S)


class WorldIQM(SpecModel):
    Lc: integer(ge=0, le=1000) = 2
    Lr: integer(ge=0, le=1000) = 2


class WorldRender(SpecModel):
    renderer: choice("mitsuba") = "mitsuba"
    variant: choice(*MITSUBA_VARIANTS) = "auto"
    spp: integer(ge=1, le=MAX_SPP) = 16
    sampler: choice(*MITSUBA_SAMPLERS) = "multijitter"
    seed: integer(ge=0, lt=2**31, joint=True) = 0
    noise_std: number(ge=0, le=1) = 0.0


@dataclass(frozen=True)
class Pose:
    """The observer's plan pose: position (mm) and heading (deg, counter-clockwise from ``+X``)."""

    x_mm: float
    y_mm: float
    heading_deg: float


class RayHit(NamedTuple):
    """The first wall a horizontal ray at eye height meets (:func:`cast_ray`).

    ``range_mm``: plan distance to the hit (``inf`` for none); ``wall_index``: index into
    ``world.walls`` (-1 for none); ``point_mm``: ``(x, y)`` of the hit (NaN for none);
    ``incidence_deg``: angle between the ray and the wall's normal (0 = head on, 90 = grazing; NaN
    for none).
    """

    range_mm: float
    wall_index: int
    point_mm: tuple
    incidence_deg: float


def heading_velocity(heading_deg: float, speed_mm_s: float) -> np.ndarray:
    """``v = speed (cos h, sin h)`` (mm/s): the plan velocity of an observer at heading ``h``."""
    h = math.radians(float(heading_deg))
    return float(speed_mm_s) * np.array([math.cos(h), math.sin(h)])


class WorldSpec(CameraProperties, SpecBase):
    """A validated world spec (``kind = "world"``): attribute access to every table
    (``world.observer.speed_mm_s``), the camera's derived values (``focal_length_px``,
    ``aperture_radius_mm``, ``camera_k_px_mm``, ``width_px``, ``height_px``: :class:`CameraProperties`)
    and the plan geometry (:attr:`segments`). Build one with :func:`parse_world` or
    :func:`load_world_spec`."""

    kind: Annotated[Literal["world"], What("string 'world'")]
    world: WorldInfo
    walls: Annotated[List[Wall], Field(min_length=1), What("array of tables ([[walls]])")]
    observer: Observer
    camera: Camera
    fixations: Fixations
    control: Control
    iqm: WorldIQM = Field(default_factory=WorldIQM)
    render: WorldRender = Field(default_factory=WorldRender)
    _memo: dict = PrivateAttr(default_factory=dict)

    # -- validation ---------------------------------------------------------------------------------
    @model_validator(mode="after")
    def _cross_checks(self):
        cam, ob, fx, ctl, q = self.camera, self.observer, self.fixations, self.control, self.iqm

        check_lens_choices(cam)
        if cam.pixel_filter != "box":
            raise ValueError(f"camera.pixel_filter = {cam.pixel_filter!r}: the world renderer integrates over "
                             "square pixels; use 'box'")
        names = {}
        for i, w in enumerate(self.walls):
            if w.start_mm[0] == w.end_mm[0] and w.start_mm[1] == w.end_mm[1]:
                raise ValueError(f"walls[{i}].end_mm = {list(w.end_mm)!r} equals walls[{i}].start_mm: a wall of zero "
                                 "length")
            if w.name in names:
                raise ValueError(f"walls[{i}].name = {w.name!r} repeats walls[{names[w.name]}].name")
            names[w.name] = i
        eye = float(ob.eye_height_mm)
        if not any(w.bottom_mm <= eye <= w.bottom_mm + w.height_mm for w in self.walls):
            tops = max(w.bottom_mm + w.height_mm for w in self.walls)
            bottoms = min(w.bottom_mm for w in self.walls)
            where = "above every wall's top" if eye > tops else "below every wall's bottom" if eye < bottoms \
                else "outside every wall's height span"
            raise ValueError(f"observer.eye_height_mm = {ob.eye_height_mm!r} is {where} (walls span heights "
                             f"{bottoms:g} .. {tops:g} mm): no fixation ray can meet a wall")
        R0 = float(cam.focus_distance_mm)
        if not R0 < fx.max_range_mm:
            raise ValueError(f"camera.focus_distance_mm = {cam.focus_distance_mm!r} must be < fixations.max_range_mm "
                             f"= {fx.max_range_mm!r} (the cues are defined for R > R0 only)")
        if not ctl.clearance_mm > R0:
            raise ValueError(f"control.clearance_mm = {ctl.clearance_mm!r} must be > camera.focus_distance_mm = "
                             f"{cam.focus_distance_mm!r} (a VTC threshold is defined for a clearance D > R0)")
        if not ctl.clearance_mm > ob.body_radius_mm:
            raise ValueError(f"control.clearance_mm = {ctl.clearance_mm!r} must be > observer.body_radius_mm = "
                             f"{ob.body_radius_mm!r} (the target clearance is beyond a collision)")
        if ctl.min_speed_mm_s > ob.speed_mm_s:
            raise ValueError(f"control.min_speed_mm_s = {ctl.min_speed_mm_s!r} exceeds observer.speed_mm_s = "
                             f"{ob.speed_mm_s!r}")
        n = ctl.steps * len(fx.directions_deg) * (ctl.frames_per_step + 1)
        if n > MAX_RENDERS:
            raise ValueError(f"control.steps = {ctl.steps} x {len(fx.directions_deg)} fixations x "
                             f"(control.frames_per_step + 1 = {ctl.frames_per_step + 1}) = {n} views; at most "
                             f"{MAX_RENDERS} per run")
        W, H = cam.resolution_px
        ww, wh = fx.window_px
        if ww + 2 * q.Lc > W or wh + 2 * q.Lr > H:
            raise ValueError(f"fixations.window_px = {list(fx.window_px)!r} with iqm.Lc = {q.Lc}, iqm.Lr = {q.Lr} "
                             f"needs {ww + 2 * q.Lc} x {wh + 2 * q.Lr} px; larger than the frame "
                             f"camera.resolution_px = {list(cam.resolution_px)!r}")
        far = float(fx.max_range_mm)
        blur = abs(float(blur_radius(far, R0, self.camera_k_px_mm)))
        if not blur <= max(W, H):
            raise ValueError(f"the blur radius reaches {blur:.4g} px at fixations.max_range_mm = {far:g} mm "
                             f"(aperture {self.aperture_radius_mm:g} mm, f_px = {self.focal_length_px:.4g}, R0 = "
                             f"{R0:g} mm); at most the frame size, {max(W, H)} px")
        msg = _pose_problem(self, Pose(float(ob.start_mm[0]), float(ob.start_mm[1]), float(ob.heading_deg)),
                            "observer.start_mm")
        if msg:
            raise ValueError(msg)
        return self

    # -- derived values -------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.world.name

    @property
    def description(self) -> str:
        return self.world.description

    @property
    def focus_distance_mm(self) -> float:
        """R0, mm."""
        return float(self.camera.focus_distance_mm)

    @property
    def directions_deg(self) -> tuple:
        """The rig's body-relative directions (deg, + = left of the heading)."""
        return tuple(float(d) for d in self.fixations.directions_deg)

    @property
    def start_pose(self) -> Pose:
        ob = self.observer
        return Pose(float(ob.start_mm[0]), float(ob.start_mm[1]), float(ob.heading_deg))

    @property
    def step_duration_s(self) -> float:
        """One control step: ``frames_per_step * dt_s`` (s)."""
        return self.control.frames_per_step * float(self.control.dt_s)

    @property
    def segments(self) -> np.ndarray:
        """``(n_walls, 2, 2)``: each wall's plan ``[start, end]`` (mm)."""
        if "seg" not in self._memo:
            seg = np.array([[w.start_mm, w.end_mm] for w in self.walls], dtype=np.float64)
            seg.setflags(write=False)
            self._memo["seg"] = seg
        return self._memo["seg"]

    @property
    def spans_eye(self) -> np.ndarray:
        """Per wall: whether its height span contains the eye (a horizontal ray at eye height can meet it)."""
        e = float(self.observer.eye_height_mm)
        return np.array([w.bottom_mm <= e <= w.bottom_mm + w.height_mm for w in self.walls])

    def blur_radius_px(self, R_mm):
        """``|a f_px (1/R0 - 1/R)|`` (px), Eq. A4."""
        return np.abs(blur_radius(R_mm, self.focus_distance_mm, self.camera_k_px_mm))

    def texel_mm(self, index: int) -> float:
        """``walls[index].texel_mm``, else the texel rule (:func:`~vtcsuite.scenes.textures.texel_size_mm`)
        at the nearest range the eye may legally have to a wall, ``observer.body_radius_mm``."""
        w = self.walls[index]
        return float(texel_size_mm(float(self.observer.body_radius_mm), self.focal_length_px,
                                   requested_mm=w.texel_mm)["texel_mm"])

    def wall_tiling(self, index: int) -> str:
        w = self.walls[index]
        return w.tiling or default_tiling(w.texture)

    def texture_names(self) -> list:
        return list(dict.fromkeys(w.texture for w in self.walls))

    # -- overrides ------------------------------------------------------------------------------------
    def with_overrides(self, overrides: Optional[Mapping] = None, /) -> "WorldSpec":
        """A new validated world with ``overrides`` applied: dotted keys ``{"control.steps": 5}``, or one key of
        one wall, ``{"walls[1].contrast": 0.2}`` (re-validated; an unknown key is a :class:`SpecError`)."""
        dotted = {}
        walls = None
        for key, v in dict(overrides or {}).items():
            m = re.fullmatch(r"walls\[(\d+)\]\.(\w+)", str(key))
            if m is None:
                dotted[key] = v
                continue
            i, sub = int(m.group(1)), m.group(2)
            if i >= len(self.walls):
                raise SpecError(f"{self.source}: override {key!r}: there are {len(self.walls)} walls")
            if sub not in Wall.model_fields:
                raise SpecError(f"{self.source}: unknown override {key!r} (known in [[walls]]: "
                                f"{', '.join(Wall.model_fields)})")
            walls = walls if walls is not None else self.data["walls"]
            walls[i][sub] = v
        if walls is not None:
            dotted["walls"] = walls
        return apply_overrides(self, dotted, parse_world).check_textures()


def parse_world(data, source: str = "<dict>") -> WorldSpec:
    """Validate a world spec given as a dict (e.g. parsed TOML); textures are checked (library names
    looked up, files decoded): an unknown texture is a :class:`SpecError` naming the wall. A spec of
    another kind (or none) is refused first, naming the command that reads it."""
    check_spec_kind(data, "world", source)
    world = parse_model(WorldSpec, drop_nones(data), source)
    world._origin = world._label = source
    for i, w in enumerate(world.walls):
        try:
            check_texture(w.texture)
        except (OSError, ValueError) as exc:
            raise SpecError(f"{source}: walls[{i}].texture = {w.texture!r}: {exc}") from None
    return world.check_textures()


def load_world_spec(name_or_path) -> WorldSpec:
    """Load and validate a TOML world spec: a path, or a built-in name (``"world_corridor"`` ->
    ``scenes/world_corridor.toml``)."""
    raw, path = read_toml(name_or_path)
    return parse_world(raw, source=str(path))


# -- plan geometry -----------------------------------------------------------------------------------------
def _point_segment_distance(p, seg) -> np.ndarray:
    """Plan distance from ``p = (x, y)`` to each segment of ``seg`` ``(n, 2, 2)``: the foot of the
    perpendicular clamped to the segment, ``s* = clip(((p - a) . (b - a)) / |b - a|^2, 0, 1)``."""
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", p[None, :] - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    foot = a + s[:, None] * ab
    return np.hypot(*(p[None, :] - foot).T)


def wall_distances_mm(world: WorldSpec, x_mm: float, y_mm: float) -> np.ndarray:
    """Plan distance (mm) from ``(x_mm, y_mm)`` to every wall segment, in ``world.walls`` order
    (every wall, whatever its height: the body collides with it)."""
    return _point_segment_distance(np.array([float(x_mm), float(y_mm)]), world.segments)


def _pose_problem(world: WorldSpec, pose: Pose, key: str) -> str:
    d = wall_distances_mm(world, pose.x_mm, pose.y_mm)
    r = float(world.observer.body_radius_mm)
    i = int(np.argmin(d))
    if d[i] < r:
        return (f"{key} = [{pose.x_mm:g}, {pose.y_mm:g}] is {d[i]:.4g} mm from walls[{i}] ({world.walls[i].name!r}), "
                f"within observer.body_radius_mm = {world.observer.body_radius_mm!r}: the observer starts inside or "
                "against a wall")
    return ""


def check_pose(world: WorldSpec, pose: Pose, *, key: str = "observer.start_mm") -> None:
    """Raise :class:`SpecError` (naming ``key``, the position, the wall and the distance) if the observer
    at ``pose`` is within ``observer.body_radius_mm`` of any wall (inside or against it)."""
    msg = _pose_problem(world, pose, key)
    if msg:
        raise SpecError(f"{world.source}: {msg}")


def cast_ray(world: WorldSpec, x_mm: float, y_mm: float, direction_deg: float) -> RayHit:
    r"""The first wall met by the horizontal ray at eye height from ``(x_mm, y_mm)`` along
    ``direction_deg`` (world frame: counter-clockwise from ``+X``), within ``fixations.max_range_mm``.

    Ray ``o + t d`` (``|d| = 1``), segment ``a + s (b - a)``: with ``e = b - a``, ``w = a - o`` and the
    plan cross product ``p \times q = p_x q_y - p_y q_x``,

    .. math:: t = \frac{w \times e}{d \times e}, \qquad s = \frac{w \times d}{d \times e},

    a hit when ``t > 0``, ``0 <= s <= 1`` and the wall's height span contains the eye. Parallel rays
    (``d x e = 0``) never hit. ``incidence_deg = acos(|d . n|)`` with ``n`` the wall's normal.
    """
    seg = world.segments
    o = np.array([float(x_mm), float(y_mm)])
    h = math.radians(float(direction_deg))
    d = np.array([math.cos(h), math.sin(h)])
    a, e = seg[:, 0], seg[:, 1] - seg[:, 0]
    w = a - o
    den = d[0] * e[:, 1] - d[1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        s = (w[:, 0] * d[1] - w[:, 1] * d[0]) / den
    ok = (den != 0) & (t > 0) & (s >= 0) & (s <= 1) & world.spans_eye & (t <= float(world.fixations.max_range_mm))
    if not ok.any():
        return RayHit(math.inf, -1, (math.nan, math.nan), math.nan)
    t = np.where(ok, t, np.inf)
    i = int(np.argmin(t))
    p = o + t[i] * d
    n = np.array([-e[i, 1], e[i, 0]]) / math.hypot(*e[i])
    inc = math.degrees(math.acos(min(1.0, abs(float(d @ n)))))
    return RayHit(float(t[i]), i, (float(p[0]), float(p[1])), inc)


def fixation_hits(world: WorldSpec, pose: Pose) -> list:
    """:func:`cast_ray` along each rig direction ``pose.heading_deg + directions_deg[i]``."""
    return [cast_ray(world, pose.x_mm, pose.y_mm, pose.heading_deg + d) for d in world.directions_deg]


def fixation_points(world: WorldSpec, pose: Pose) -> list:
    """The fixated world point ``(x, y)`` (mm) of each rig direction at ``pose``, or None where the ray
    meets no wall within ``fixations.max_range_mm``."""
    return [h.point_mm if h.wall_index >= 0 else None for h in fixation_hits(world, pose)]


def fixation_truth(eye_xy_mm, velocity_mm_s, point_xy_mm):
    r"""Range, range rate and range acceleration of a fixated point for straight constant-velocity motion
    (Appendix B of seed 000):

    .. math:: R = |P - E|, \quad \dot R = -v \cdot u, \quad \ddot R = \frac{|v|^2 - \dot R^2}{R},
              \quad u = \frac{P - E}{R},

    from ``R^2 = |P - E|^2`` differentiated twice with ``dE/dt = v``, ``d^2E/dt^2 = 0``.

    Parameters
    ----------
    eye_xy_mm : (2,) or (..., 2) array_like
        The eye's plan position ``E`` (mm).
    velocity_mm_s : (2,) or (..., 2) array_like
        The eye's plan velocity ``v`` (mm/s).
    point_xy_mm : (2,) or (..., 2) array_like
        The fixated point ``P`` (mm), at eye height.

    Returns
    -------
    (R_mm, R_dot_mm_s, R_ddot_mm_s2)
        Floats (arrays when the inputs broadcast to more than one point).
    """
    E = np.asarray(eye_xy_mm, dtype=np.float64)
    v = np.asarray(velocity_mm_s, dtype=np.float64)
    P = np.asarray(point_xy_mm, dtype=np.float64)
    rel = P - E
    R = np.hypot(rel[..., 0], rel[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = rel / R[..., None]
        Rd = -np.sum(v * u, axis=-1)
        Rdd = (np.sum(v * v, axis=-1) - Rd * Rd) / R
    if R.ndim == 0:
        return float(R), float(Rd), float(Rdd)
    return R, Rd, Rdd


def camera_axes(eye_xy_mm, look_at_xy_mm):
    """The camera's axes in the world (``Z`` up): rows ``x`` (right), ``y`` (down), ``z`` (forward) of
    the OpenCV frame of a camera at the eye with its optical axis horizontal toward ``look_at_xy_mm``."""
    dx, dy = float(look_at_xy_mm[0]) - float(eye_xy_mm[0]), float(look_at_xy_mm[1]) - float(eye_xy_mm[1])
    n = math.hypot(dx, dy)
    if not n > 0:
        raise ValueError(f"look_at_xy_mm = {list(look_at_xy_mm)!r} is the eye's position: no viewing direction")
    c, s = dx / n, dy / n
    return np.array([[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]])


def wall_frame(world: WorldSpec, index: int, toward_xy_mm=None):
    """The world-frame ``(centre, e_x, e_y, n)`` of ``walls[index]``'s face toward ``toward_xy_mm``.

    ``e_x`` runs along the wall (``start -> end`` on the front face, the face on the right of
    ``start -> end``; reversed on the back face), ``e_y`` is down (world ``-Z``), ``n = e_x x e_y``
    points away from the side it is seen from. ``centre``: the wall's centre (mid-segment, mid-height).
    ``toward_xy_mm`` None: the front face.
    """
    w = world.walls[index]
    a, b = world.segments[index]
    ex = np.array([b[0] - a[0], b[1] - a[1], 0.0])
    ex /= np.linalg.norm(ex)
    ey = np.array([0.0, 0.0, -1.0])
    centre = np.array([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), float(w.bottom_mm) + 0.5 * float(w.height_mm)])
    if toward_xy_mm is not None:
        n = np.cross(ex, ey)
        side = (centre[0] - float(toward_xy_mm[0])) * n[0] + (centre[1] - float(toward_xy_mm[1])) * n[1]
        if side < 0:  # seen from the left of start -> end: the back face
            ex = -ex
    return centre, ex, ey, np.cross(ex, ey)


def view_plates(world: WorldSpec, eye_xy_mm, look_at_xy_mm) -> list:
    """Every wall as a :class:`~vtcsuite.scenes.geometry.Plate` in the OpenCV frame of the camera at
    the eye (``(x, y, observer.eye_height_mm)``) looking horizontally at ``look_at_xy_mm``.

    Each plate is the wall's face toward the eye (:func:`wall_frame`: ``e_x`` along the wall, ``e_y``
    down, the normal away from the camera); its centre is the wall's centre (the texture is fixed on
    the wall), half sizes ``(length / 2, height / 2)``, the wall's ``texel_mm`` (or the texel rule,
    :meth:`WorldSpec.texel_mm`), tiling and offset. Named after the wall.
    """
    A = camera_axes(eye_xy_mm, look_at_xy_mm)
    eye = np.array([float(eye_xy_mm[0]), float(eye_xy_mm[1]), float(world.observer.eye_height_mm)])
    out = []
    for i, w in enumerate(world.walls):
        centre, ex, ey, n = wall_frame(world, i, eye_xy_mm)
        R = np.stack([A @ ex, A @ ey, A @ n], axis=1)
        a, b = world.segments[i]
        out.append(Plate(w.name, w.texture, tuple(float(v) for v in A @ (centre - eye)),
                         tuple(tuple(float(x) for x in row) for row in R),
                         (0.5 * math.hypot(b[0] - a[0], b[1] - a[1]), 0.5 * float(w.height_mm)),
                         world.texel_mm(i), world.wall_tiling(i), tuple(float(v) for v in w.offset_mm)))
    return out
