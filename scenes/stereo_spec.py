r"""Stereo specs (``kind = "stereo"``): a rectified camera pair over a textured ground plane with box
obstacles, and its exact per-pixel ground truth (depth, disparity, height above the ground).

Frames (mm). The *ground frame* has its origin at the left camera's centre, ``x`` to the right,
``y`` down (vertical), ``z`` forward (horizontal); the ground plane is ``y = camera_height_mm``.
The right camera is at ``(baseline_mm, 0, 0)``. Both cameras are OpenCV cameras (``x`` right,
``y`` down, ``z`` along the optical axis) pitched down by ``pitch_deg`` about ``x``: their axes in
the ground frame are the columns of

.. math:: R = \begin{pmatrix} 1 & 0 & 0 \\ 0 & \cos p & \sin p \\ 0 & -\sin p & \cos p \end{pmatrix}

(:func:`rig_rotation`), so a camera-frame point ``q`` is the ground point ``c + R q``. The pair is
rectified (parallel axes, baseline along both cameras' ``x``): a point at depth ``Z`` (along the
optical axis) has the same row in both images and the disparity

.. math:: d = u_{left} - u_{right} = \frac{f_{px} B}{Z} > 0 .

Pixels. ``f_px = (cols / 2) / tan(fov / 2)`` at full resolution (square pixels); the ray through
the continuous image point ``(u, v)`` (pixel centres at ``+0.5``) is
``R ((u - cols/2) / f_px, (v - rows/2) / f_px, 1)``, scaled so that its parameter is the depth.
Pyramid level ``k`` (:func:`vtcsuite.imaging.pyramid_reduce`) has ``rows / 2^k x cols / 2^k``
pixels and reduced pixel ``(i, j)`` is centred on full-resolution pixel ``(2^k i, 2^k j)``: its
focal length is ``f_px / 2^k`` and its disparity ``d / 2^k``.

Truth at a reduced level. :func:`stereo_truth` evaluates the closed form at the reduced pixels'
centres (the full-resolution point ``(2^k j + 0.5, 2^k i + 0.5)``), not the pyramid of the
full-resolution truth. Why: on a plane (the ground, a box face) the disparity is affine in the
image coordinates, and the REDUCE kernel is symmetric with unit sum, so the kernel-weighted mean of
the full-resolution disparity *is* its value at the centre: the two agree wherever a matcher can
be right. Where they differ (across an occlusion edge) a pyramid of depth or obstacle ids would
invent mixed surfaces that do not exist, and depth, not being affine in the image, would be biased
by the averaging. ``support_mixed`` marks the reduced pixels whose REDUCE footprint (``4 (2^k - 1)
+ 1`` full-resolution pixels across) sees more than one surface (the ground, one face of a box),
so that an analysis can leave them out.

Tables:

``[rig]``
    ``baseline_mm`` (> 0), ``camera_height_mm`` (> 0: the cameras above the ground), ``pitch_deg``
    (down, in (-90, 90)), ``fov_deg`` (horizontal), ``rows_px``, ``cols_px`` (full resolution,
    default 480 x 512), ``levels`` (the pyramid levels analysed, default ``[2, 3]``: each must divide
    the frame, ``rows / 2^k`` and ``cols / 2^k`` integers of at least :data:`MIN_LEVEL_SIDE_PX`).
``[ground]``
    ``texture`` (library name or image file), ``texel_mm`` (the physical size of one texel on the
    ground), ``tiling``, ``offset_mm = [dx, dy]`` (mm along the ground's ``x`` and ``z``),
    ``extent_mm = [width, length]`` (a rectangle centred on the rig's centre line ``x = B/2``, from
    ``z = 0`` to ``z = length``; default: covers both views with 10 % to spare; required where the
    horizon is in view), ``shift_per_realisation`` (default true: each realisation shifts the
    ground texture by a random offset within one tile period, so the matcher sees new content).
``[[obstacles]]``
    boxes standing on the ground, axis-aligned in the ground frame: ``kind = "box"``,
    ``distance_mm`` (horizontal distance of the front face from the left camera), ``lateral_mm``
    (``x`` of the box's centre in the ground frame, i.e. from the left camera), ``height_mm``,
    ``width_mm`` (along ``x``), ``depth_mm`` (along ``z``), ``elevation_mm`` (its bottom above the
    ground, default 0), ``texture`` (default: the ground's), ``texel_mm`` (default: the ground's),
    ``tiling``.
``[noise]``
    ``sigma_dn``: standard deviation of the additive white Gaussian sensor noise at full
    resolution, in units of the [0, 1] image (the emitted radiance of a texel of value 1 is 1).
``[render]``
    ``spp``, ``sampler``, ``variant``, ``seed``, ``realisations`` (the number of independent pairs:
    Monte Carlo seeds, sensor noise and ground texture offset differ; the obstacles are fixed; at least
    :data:`MIN_REALISATIONS` = 3, since the modal per-pixel sample std needs three).
``[detector]`` (optional: the experiment ``vtcsuite stereo`` needs it, rendering does not)
    the simple obstacle detector and its trials: ``threshold_mm`` (> 0, on the mean height above the
    ground of a window), ``window_px`` (square windows tiling each analysed level, default 1),
    ``region_fraction`` (in (0, 1]: the seed's "reasonably sized image window" over which false alarms
    are counted, as a fraction of the frame: ``region_fraction rows cols / window_px^2`` windows at
    every level), the look-ahead distance, either ``lookahead_mm`` or all of ``speed_mm_s``,
    ``reaction_time_s``, ``deceleration_mm_s2`` (the experiment takes the model's stopping distance
    ``v t + v^2 / (2 a)``), ``lookahead_band`` (default 0.1: flat-ground windows within this fraction
    of the look-ahead make the seed-example band), ``distance_bins`` (default 8), ``zone_margin_px``
    (default: from the matchers' windows). Validated apart and kept out of :attr:`StereoSpec.data` and
    the digest: it changes the analysis of a dataset, not the dataset.

Errors name the file, the key (``obstacles[1].height_mm``) and the value, as every spec's.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Annotated, Dict, List, Literal, Mapping, Optional, Union

import numpy as np
from pydantic import AfterValidator, Field, PrivateAttr, StrictBool, StrictFloat, StrictInt, model_validator

from vtcsuite.errors import SpecError
from vtcsuite.imaging import focal_length_px

from .geometry import Plate
from .kinds import check_spec_kind
from .spec import (
    MAX_FRAMES,
    MAX_SIDE_PX,
    MAX_SIZE_MM,
    MAX_SPP,
    MITSUBA_SAMPLERS,
    MITSUBA_VARIANTS,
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
    with_texture_files,
)
from .textures import TEXTURES, TILINGS, check_texture, default_tiling, load_texture_image, texture_info, texture_layout

__all__ = ["MIN_DEPTH_MM", "MIN_LEVEL_SIDE_PX", "MIN_REALISATIONS", "Detector", "StereoSpec", "box_faces", "camera_rays", "intersect_stereo_scene",
           "level_pixel_centres", "load_stereo_spec", "parse_stereo", "rig_rotation", "stereo_truth"]

#: The nearest depth (mm, in either camera) any obstacle corner may have: well beyond Mitsuba's near clip.
MIN_DEPTH_MM = 10.0
#: The smallest side (px) of an analysed pyramid level.
MIN_LEVEL_SIDE_PX = 8
#: The fewest realisations a stereo spec may ask for: the modal per-pixel sample std of disparity needs
#: three (the sample std of 2 draws is |x1 - x2| / sqrt 2, half-normal, whose density peaks at 0: its mode
#: says nothing of sigma; with n >= 3 the mode is sigma sqrt((n - 2) / (n - 1)) > 0).
MIN_REALISATIONS = 3
#: Obstacle ids of the truth maps that are not an obstacle.
GROUND_ID, NONE_ID = -1, -2


def _finite(v):
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


def _physical(check):
    """A finite number with a semantic check of its own message (so the message says what is wrong)."""
    return Annotated[Union[StrictInt, StrictFloat], AfterValidator(_finite), AfterValidator(check), What("number")]


def _baseline(v):
    if not v > 0:
        raise ValueError("must be > 0 (the right camera's offset along x; a zero or negative baseline gives no "
                         "or inverted disparity)")
    if v > MAX_SIZE_MM:
        raise ValueError(f"must be <= {MAX_SIZE_MM:g}")
    return v


def _camera_height(v):
    if not v > 0:
        raise ValueError("must be > 0: the cameras would be at or under the ground plane")
    if v > MAX_SIZE_MM:
        raise ValueError(f"must be <= {MAX_SIZE_MM:g}")
    return v


def _levels_check(v):
    if len(v) < 1:
        raise ValueError("must list at least one pyramid level")
    for i in range(1, len(v)):
        if not v[i] > v[i - 1]:
            raise ValueError(f"must be strictly increasing (item {i}, {v[i]!r}, follows {v[i - 1]!r})")
    return v


class Rig(SpecModel):
    baseline_mm: _physical(_baseline)
    camera_height_mm: _physical(_camera_height)
    pitch_deg: number(gt=-90, lt=90, joint=True) = 0.0
    fov_deg: number(gt=0, lt=180, joint=True)
    rows_px: integer(ge=1, le=MAX_SIDE_PX) = 480
    cols_px: integer(ge=1, le=MAX_SIDE_PX) = 512
    levels: Annotated[List[integer(ge=0, le=14)], AfterValidator(_levels_check), What("list of integers")] = [2, 3]


SizeMM = number(gt=0, le=MAX_SIZE_MM)
Offset = vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[dx, dy] of numbers")


class Ground(SpecModel):
    texture: text(non_empty=True)
    texel_mm: TexelMM
    tiling: Optional[choice(*TILINGS)] = None
    offset_mm: Offset = [0.0, 0.0]
    extent_mm: Optional[vector(SizeMM, 2, "[width, length] of numbers")] = None
    shift_per_realisation: Annotated[StrictBool, What("boolean")] = True


class Obstacle(SpecModel):
    kind: choice("box") = "box"
    distance_mm: _physical(lambda v: v)
    lateral_mm: number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True) = 0.0
    height_mm: _physical(lambda v: v)
    width_mm: SizeMM
    depth_mm: SizeMM
    elevation_mm: _physical(lambda v: v) = 0.0
    texture: Optional[text(non_empty=True)] = None
    texel_mm: Optional[TexelMM] = None
    tiling: Optional[choice(*TILINGS)] = None


class Noise(SpecModel):
    sigma_dn: number(ge=0, le=1, joint=True) = 0.0


def _realisations_check(v):
    if v < MIN_REALISATIONS:
        raise ValueError(f"must be >= {MIN_REALISATIONS}: the modal per-pixel sample std of disparity needs "
                         f"{MIN_REALISATIONS} realisations (the sample std of 2 draws is half-normal, its mode 0 "
                         "whatever the noise)")
    if v > MAX_FRAMES:
        raise ValueError(f"must be <= {MAX_FRAMES}")
    return v


class StereoRender(SpecModel):
    variant: choice(*MITSUBA_VARIANTS) = "auto"
    spp: integer(ge=1, le=MAX_SPP) = 64
    sampler: choice(*MITSUBA_SAMPLERS) = "multijitter"
    seed: integer(ge=0, lt=2**31, joint=True) = 0
    realisations: Annotated[StrictInt, AfterValidator(_realisations_check), What("integer")] = MIN_REALISATIONS


def _threshold(v):
    if not v > 0:
        raise ValueError("must be > 0 (a height above the ground plane, mm: flat ground would fire at a "
                         "threshold of 0 or below half the time or more)")
    if v > MAX_SIZE_MM:
        raise ValueError(f"must be <= {MAX_SIZE_MM:g}")
    return v


#: The keys of the kinematic form of the look-ahead (all three, or ``lookahead_mm`` instead).
LOOKAHEAD_KINEMATICS = ("speed_mm_s", "reaction_time_s", "deceleration_mm_s2")


class Detector(SpecModel):
    """``[detector]``: the simple obstacle detector of the stereo experiment and the bookkeeping of its
    trials (see the module docstring); not part of the rendered dataset (:meth:`StereoSpec.detector`)."""

    threshold_mm: _physical(_threshold)
    window_px: integer(ge=1, le=MAX_SIDE_PX) = 1
    region_fraction: number(gt=0, le=1, joint=True)
    lookahead_mm: number(gt=0, le=MAX_SIZE_MM, joint=True) | None = None
    speed_mm_s: number(gt=0, le=1e6, joint=True) | None = None
    reaction_time_s: number(ge=0, le=3600, joint=True) | None = None
    deceleration_mm_s2: number(gt=0, le=1e6, joint=True) | None = None
    lookahead_band: number(gt=0, lt=1, joint=True) = 0.1
    distance_bins: integer(ge=1, le=100) = 8
    zone_margin_px: integer(ge=0, le=MAX_SIDE_PX) | None = None

    @model_validator(mode="after")
    def _lookahead_form(self):
        kin = {k: getattr(self, k) for k in LOOKAHEAD_KINEMATICS}
        given = [k for k, v in kin.items() if v is not None]
        if self.lookahead_mm is not None and given:
            raise ValueError(f"detector.lookahead_mm = {self.lookahead_mm!r} and detector.{given[0]} = "
                             f"{kin[given[0]]!r} both given: the look-ahead is either lookahead_mm or the stopping "
                             f"distance of {', '.join(LOOKAHEAD_KINEMATICS)}; give one form")
        if self.lookahead_mm is None and len(given) != len(LOOKAHEAD_KINEMATICS):
            missing = [k for k in LOOKAHEAD_KINEMATICS if k not in given]
            have = ", ".join(f"detector.{k} = {kin[k]!r}" for k in given) or "neither form"
            raise ValueError(f"the look-ahead is missing ({have}): give detector.lookahead_mm, or all of "
                             f"detector.{', detector.'.join(LOOKAHEAD_KINEMATICS)} (missing: "
                             f"{', '.join(missing)}), whose stopping distance v t + v^2 / (2 a) it is")
        return self


class _DetectorTable(SpecModel):
    """The wrapper that validates ``[detector]`` alone, with messages naming ``detector.KEY``."""

    detector: Detector


# -- closed-form geometry -------------------------------------------------------------------------------
def rig_rotation(pitch_deg: float) -> np.ndarray:
    """The cameras' axes in the ground frame (columns ``x_c, y_c, z_c``): a pitch down by ``pitch_deg``
    about ``x`` (``z_c = (0, sin p, cos p)``: forward and down, the ground frame's ``y`` being down)."""
    p = math.radians(float(pitch_deg))
    c, s = math.cos(p), math.sin(p)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def level_pixel_centres(rows_px: int, cols_px: int, level: int):
    """``(u, v)`` full-resolution continuous coordinates ``(rows / 2^k, cols / 2^k)`` of the centres of
    the pixels of pyramid level ``level``: ``u = 2^k j + 0.5``, ``v = 2^k i + 0.5``
    (:func:`vtcsuite.imaging.pyramid_reduce` keeps samples ``0, 2, 4, ...``)."""
    s = 1 << int(level)
    u = s * np.arange(int(cols_px) // s) + 0.5
    v = s * np.arange(int(rows_px) // s) + 0.5
    return np.meshgrid(u, v)


def camera_rays(spec: "StereoSpec", level: int = 0, *, camera: str = "left", cols=None, rows=None):
    """``(origin, dirs)`` of the pixel rays of one camera in the ground frame (mm).

    ``origin``: ``(3,)``, the camera's centre; ``dirs``: ``(..., 3)``, ``R ((u - cols/2) / f_px,
    (v - rows/2) / f_px, 1)`` (camera-frame ``z`` component 1, so the ray parameter is the depth
    ``Z``), through the centres of the pixels of ``level`` (default), or through the full-resolution
    continuous points ``cols``, ``rows`` (broadcast together) when given.
    """
    if camera not in ("left", "right"):
        raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
    W, H, f = spec.cols_px, spec.rows_px, spec.focal_length_px(0)
    if cols is None:
        cols, rows = level_pixel_centres(H, W, spec.check_level(level))
    u, v = np.broadcast_arrays(np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64))
    d_cam = np.stack([(u - 0.5 * W) / f, (v - 0.5 * H) / f, np.ones_like(u)], axis=-1)
    origin = np.array([spec.baseline_mm if camera == "right" else 0.0, 0.0, 0.0])
    return origin, d_cam @ spec.rotation.T


def intersect_stereo_scene(spec: "StereoSpec", origin, dirs, *, faces: bool = False):
    r"""The first surface each ray ``origin + t dirs`` (ground frame, ``t > 0``) meets: ``(t, id)``.

    Ground: the plane ``y = h`` within its extent, ``t = (h - o_y) / d_y`` for ``d_y > 0``. Boxes:
    the slab method, ``t_near = max_a min((lo_a - o_a) / d_a, (hi_a - o_a) / d_a)`` over the three
    axes, a hit when ``t_near <= t_far`` and ``t_near > 0`` (the camera is outside every box).
    ``t``: ``inf`` where nothing is hit; ``id``: :data:`GROUND_ID` (-1), ``i`` for ``obstacles[i]``,
    :data:`NONE_ID` (-2) for nothing (the sky). With ``faces``, also the face of the box hit (the
    slab entered last: 0 front, 1 back, 2 left, 3 right, 4 top, 5 bottom, the order of
    :func:`box_faces`; -1 elsewhere): ``(t, id, face)``.
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    shape = d.shape[:-1]
    t_best = np.full(shape, np.inf)
    ids = np.full(shape, NONE_ID, dtype=np.int64)
    face = np.full(shape, -1, dtype=np.int64)
    h = spec.camera_height_mm
    (x0, x1), (z0, z1) = spec.ground_bounds_mm
    dy = d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dy > 0, (h - o[1]) / dy, np.inf)
    px, pz = o[0] + t * d[..., 0], o[2] + t * d[..., 2]
    hit = np.isfinite(t) & (px >= x0) & (px <= x1) & (pz >= z0) & (pz <= z1)
    t_best = np.where(hit, t, t_best)
    ids = np.where(hit, GROUND_ID, ids)
    # face index of the entering slab per axis (x, y, z) and side (lo, hi)
    face_of = {(0, 0): 2, (0, 1): 3, (1, 0): 4, (1, 1): 5, (2, 0): 0, (2, 1): 1}
    for i, (lo, hi) in enumerate(spec.box_bounds_mm()):
        t_near = np.full(shape, -np.inf)
        t_far = np.full(shape, np.inf)
        f_near = np.full(shape, -1, dtype=np.int64)
        for a in range(3):
            da = d[..., a]
            with np.errstate(divide="ignore", invalid="ignore"):
                ta, tb = (lo[a] - o[a]) / da, (hi[a] - o[a]) / da
            parallel = da == 0
            inside = (o[a] >= lo[a]) & (o[a] <= hi[a])
            ta = np.where(parallel, np.where(inside, -np.inf, np.inf), ta)
            tb = np.where(parallel, np.where(inside, np.inf, -np.inf), tb)
            enter = np.minimum(ta, tb)
            side = np.where(ta <= tb, face_of[(a, 0)], face_of[(a, 1)])
            f_near = np.where(enter > t_near, side, f_near)
            t_near = np.maximum(t_near, enter)
            t_far = np.minimum(t_far, np.maximum(ta, tb))
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < t_best)
        t_best = np.where(hit, t_near, t_best)
        ids = np.where(hit, i, ids)
        face = np.where(hit, f_near, face)
    return (t_best, ids, face) if faces else (t_best, ids)


def stereo_truth(spec: "StereoSpec", level: int, *, camera: str = "left") -> Dict[str, np.ndarray]:
    r"""Exact per-pixel truth of one camera at pyramid level ``level`` (the left camera by default).

    At the centre of each reduced pixel (see the module docstring for why not a pyramid of the
    full-resolution truth):

    - ``depth_mm``: ``Z``, the depth along the optical axis of the first surface the ray meets (NaN
      where none: the sky);
    - ``disparity_px``: ``d = (f_px / 2^k) B / Z`` (left ``u`` minus right ``u`` at this level; NaN
      where no surface);
    - ``height_mm``: ``h - y`` of the hit point, its height above the ground plane (0 on the ground);
    - ``obstacle_id``: ``-1`` ground, ``i`` for ``obstacles[i]``, ``-2`` none (int64);
    - ``support_mixed``: True where the level's REDUCE footprint (full-resolution pixels within
      ``2 (2^k - 1)`` of the centre, per axis, the extent of ``k`` chained 5-tap kernels) meets more
      than one surface: the ground, the sky, or one face of one box (bool). Elsewhere the image there
      is a REDUCE of one plane, whose disparity is affine in the image: the truth is exact for it.

    Returns a dict of ``(rows / 2^k, cols / 2^k)`` arrays.
    """
    k = spec.check_level(level)
    origin, dirs = camera_rays(spec, k, camera=camera)
    t, ids, face = intersect_stereo_scene(spec, origin, dirs, faces=True)
    found = np.isfinite(t)
    Z = np.where(found, t, np.nan)
    y_hit = origin[1] + t * dirs[..., 1]
    height = np.where(found, spec.camera_height_mm - y_hit, np.nan)
    height = np.where(ids == GROUND_ID, 0.0, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        disp = spec.focal_length_px(k) * spec.baseline_mm / Z
    out = {"depth_mm": Z, "disparity_px": disp, "height_mm": height, "obstacle_id": ids,
           "support_mixed": _support_mixed(spec, k, camera, 8 * ids + face)}
    return out


def _support_mixed(spec, k, camera, ids_k):
    if k == 0:
        return np.zeros(ids_k.shape, dtype=bool)
    r = 2 * ((1 << k) - 1)
    s = 1 << k
    origin, dirs = camera_rays(spec, 0, camera=camera)
    _, ids0, face0 = intersect_stereo_scene(spec, origin, dirs, faces=True)
    ids0 = 8 * ids0 + face0  # one value per surface: the ground, the sky, each face of each box
    H, W = ids0.shape
    pad = np.pad(ids0, r, mode="edge")
    rows, cols = ids_k.shape
    mixed = np.zeros(ids_k.shape, dtype=bool)
    centre = pad[r:r + H:s, r:r + W:s][:rows, :cols]
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            nb = pad[r + dr:r + dr + H:s, r + dc:r + dc + W:s][:rows, :cols]
            mixed |= nb != centre
    return mixed


def _hash_seed(text_: str) -> int:
    return int.from_bytes(hashlib.sha256(text_.encode()).digest()[:4], "little") & 0x7FFFFFFF


def box_faces(lo, hi) -> list:
    """The faces of the box ``[lo, hi]`` (ground frame) as ``(name, centre, rotation, half_size)``:
    rotation columns ``e_x, e_y, n`` right-handed with ``n`` the *inward* normal (the
    :class:`~vtcsuite.scenes.geometry.Plate` convention: the emitting side, ``-n``, faces out)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    X, Y, Z = np.eye(3)
    faces = [("front", (c[0], c[1], lo[2]), (X, Y, Z), (h[0], h[1])),
             ("back", (c[0], c[1], hi[2]), (-X, Y, -Z), (h[0], h[1])),
             ("left", (lo[0], c[1], c[2]), (-Z, Y, X), (h[2], h[1])),
             ("right", (hi[0], c[1], c[2]), (Z, Y, -X), (h[2], h[1])),
             ("top", (c[0], lo[1], c[2]), (X, -Z, Y), (h[0], h[2])),
             ("bottom", (c[0], hi[1], c[2]), (X, Z, -Y), (h[0], h[2]))]
    return [(n, tuple(float(v) for v in cc), np.stack(axes, axis=1), tuple(float(v) for v in hs))
            for n, cc, axes, hs in faces]


# -- the spec ---------------------------------------------------------------------------------------------
class StereoSpec(SpecBase):
    """A validated stereo spec (``kind = "stereo"``): the rig, the ground, the obstacles and the
    derived geometry (:meth:`focal_length_px`, :meth:`level_shape`, :meth:`box_bounds_mm`,
    :meth:`plates`)."""

    name: text(non_empty=True)
    kind: Annotated[Literal["stereo"], What("string 'stereo'")]
    description: text() = ""
    rig: Rig
    ground: Ground
    obstacles: Annotated[List[Obstacle], What("array of tables ([[obstacles]])")] = Field(default_factory=list)
    noise: Noise = Field(default_factory=Noise)
    render: StereoRender = Field(default_factory=StereoRender)
    _memo: dict = PrivateAttr(default_factory=dict)
    _detector: Detector | None = PrivateAttr(None)

    # -- validation --------------------------------------------------------------------------------------
    @model_validator(mode="after")
    def _cross_checks(self):
        rig = self.rig
        for k in rig.levels:
            s = 1 << k
            if rig.rows_px % s or rig.cols_px % s or min(rig.rows_px, rig.cols_px) // s < MIN_LEVEL_SIDE_PX:
                raise ValueError(
                    f"rig.levels = {list(rig.levels)!r} with rig.rows_px = {rig.rows_px}, rig.cols_px = "
                    f"{rig.cols_px}: level {k} is not a pyramid level of the frame ({rig.rows_px} x {rig.cols_px} "
                    f"/ 2^{k} = {rig.rows_px / s:g} x {rig.cols_px / s:g} px; each side must be an integer of at "
                    f"least {MIN_LEVEL_SIDE_PX} px)")
        for key, name in [("ground.texture", self.ground.texture)] + \
                [(f"obstacles[{i}].texture", o.texture) for i, o in enumerate(self.obstacles) if o.texture]:
            if name not in TEXTURES and not Path(name).is_file():
                raise ValueError(f"{key} = {name!r} is neither a library texture ({', '.join(TEXTURES)}) nor an "
                                 "image file")
        for i, o in enumerate(self.obstacles):
            if not o.height_mm > 0:
                raise ValueError(f"obstacles[{i}].height_mm = {o.height_mm!r} must be > 0 (a box standing on the "
                                 "ground; a negative height would put it below the ground plane)")
            if o.elevation_mm < 0:
                raise ValueError(f"obstacles[{i}].elevation_mm = {o.elevation_mm!r} puts the box's bottom below the "
                                 "ground plane; it must be >= 0 (0: standing on the ground)")
            if o.height_mm > MAX_SIZE_MM or o.elevation_mm > MAX_SIZE_MM:
                raise ValueError(f"obstacles[{i}]: height_mm and elevation_mm must be <= {MAX_SIZE_MM:g}")
            if abs(o.distance_mm) > MAX_SIZE_MM:
                raise ValueError(f"obstacles[{i}].distance_mm = {o.distance_mm!r} must be in [-{MAX_SIZE_MM:g}, "
                                 f"{MAX_SIZE_MM:g}]")
        self._check_view()
        self._check_obstacles()
        return self

    def _corner_rays(self, camera):
        W, H = self.cols_px, self.rows_px
        u = np.array([0.0, W, W, 0.0, 0.5 * W, 0.5 * W, 0.0, W])
        v = np.array([0.0, 0.0, H, H, 0.0, H, 0.5 * H, 0.5 * H])
        return camera_rays(self, camera=camera, cols=u, rows=v)

    def _check_view(self):
        """The ground covers both views (or the horizon is in view and ``ground.extent_mm`` is given)."""
        sky = False
        for cam in ("left", "right"):
            o, d = self._corner_rays(cam)
            sky = sky or bool(np.any(d[:, 1] <= 0))
        if sky and self.ground.extent_mm is None:
            raise ValueError(
                f"rig.pitch_deg = {self.rig.pitch_deg!r}: the horizon is in view (the top of the image looks at or "
                f"above the horizontal; half the vertical field of view is {self.vertical_fov_deg / 2:.4g} deg), so "
                "the ground cannot cover the view: give ground.extent_mm = [width, length] (the sky beyond is "
                "black, with no truth) or pitch the cameras further down")
        if not sky and self.ground.extent_mm is not None:
            need = self._extent_needed()
            have = self.ground.extent_mm
            if have[0] < need[0] or have[1] < need[1]:
                raise ValueError(f"ground.extent_mm = {list(have)!r} does not cover the view of both cameras "
                                 f"(needs at least [{need[0]:.6g}, {need[1]:.6g}] mm); leave it out for the default")

    def _extent_needed(self):
        """``[width, length]`` (mm) of the ground rectangle (centred on ``x = B/2``, from ``z = 0``) that
        the frame corners of both cameras see (the image of the frame on a plane is the quadrilateral of
        its corner rays' hits)."""
        h, xc = self.camera_height_mm, 0.5 * self.baseline_mm
        wmax, lmax = 0.0, 0.0
        for cam in ("left", "right"):
            o, d = self._corner_rays(cam)
            t = (h - o[1]) / d[:, 1]
            x, z = o[0] + t * d[:, 0], o[2] + t * d[:, 2]
            wmax = max(wmax, 2 * float(np.max(np.abs(x - xc))))
            lmax = max(lmax, float(np.max(z)))
        return [wmax, lmax]

    @property
    def ground_extent_mm(self) -> list:
        """``[width, length]`` of the ground rectangle: ``ground.extent_mm`` or the view's with 10 % spare."""
        if self.ground.extent_mm is not None:
            return [float(v) for v in self.ground.extent_mm]
        return [1.1 * v for v in self._extent_needed()]

    @property
    def ground_bounds_mm(self):
        """``((x0, x1), (z0, z1))`` of the ground rectangle in the ground frame."""
        w, L = self.ground_extent_mm
        xc = 0.5 * self.baseline_mm
        return (xc - 0.5 * w, xc + 0.5 * w), (0.0, L)

    def _check_obstacles(self):
        (gx0, gx1), (gz0, gz1) = self.ground_bounds_mm
        W, H = self.cols_px, self.rows_px
        f = self.focal_length_px(0)
        R = self.rotation
        boxes = self.box_bounds_mm()
        for i, (lo, hi) in enumerate(boxes):
            o = self.obstacles[i]
            what = (f"obstacles[{i}] (distance_mm = {o.distance_mm!r}, lateral_mm = {o.lateral_mm!r}, "
                    f"width_mm = {o.width_mm!r}, depth_mm = {o.depth_mm!r}, height_mm = {o.height_mm!r})")
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            for cam, cx in (("left", 0.0), ("right", self.baseline_mm)):
                q = (corners - np.array([cx, 0.0, 0.0])) @ R  # camera-frame coordinates (R^T p per row)
                if not np.all(q[:, 2] >= MIN_DEPTH_MM):
                    raise ValueError(f"{what} is behind the {cam} camera or too near it (a corner at depth "
                                     f"{float(np.min(q[:, 2])):.4g} mm; at least {MIN_DEPTH_MM:g} mm)")
                u = 0.5 * W + f * q[:, 0] / q[:, 2]
                v = 0.5 * H + f * q[:, 1] / q[:, 2]
                if not (u.max() > 0 and u.min() < W and v.max() > 0 and v.min() < H):
                    raise ValueError(f"{what} is outside the field of view of the {cam} camera (its image spans "
                                     f"u in [{u.min():.4g}, {u.max():.4g}], v in [{v.min():.4g}, {v.max():.4g}] px of "
                                     f"a {W} x {H} px frame): a unit slip? Move it into view or remove it")
            if lo[0] < gx0 or hi[0] > gx1 or lo[2] < gz0 or hi[2] > gz1:
                raise ValueError(f"{what} does not stand on the ground rectangle (x in [{gx0:.6g}, {gx1:.6g}], z in "
                                 f"[{gz0:.6g}, {gz1:.6g}] mm); widen ground.extent_mm or move the box")
            for j in range(i):
                lo2, hi2 = boxes[j]
                if np.all(lo < hi2) and np.all(lo2 < hi):
                    raise ValueError(f"obstacles[{j}] and obstacles[{i}] overlap: give them disjoint positions")

    # -- derived values -------------------------------------------------------------------------------------
    @property
    def baseline_mm(self) -> float:
        return float(self.rig.baseline_mm)

    @property
    def camera_height_mm(self) -> float:
        return float(self.rig.camera_height_mm)

    @property
    def pitch_deg(self) -> float:
        return float(self.rig.pitch_deg)

    @property
    def fov_deg(self) -> float:
        return float(self.rig.fov_deg)

    @property
    def rows_px(self) -> int:
        return int(self.rig.rows_px)

    @property
    def cols_px(self) -> int:
        return int(self.rig.cols_px)

    @property
    def levels(self) -> list:
        return [int(k) for k in self.rig.levels]

    @property
    def rotation(self) -> np.ndarray:
        """:func:`rig_rotation` of ``rig.pitch_deg`` (columns: camera axes in the ground frame)."""
        return rig_rotation(self.pitch_deg)

    @property
    def vertical_fov_deg(self) -> float:
        """``2 atan((rows / 2) / f_px)``: the vertical field of view of square pixels."""
        return math.degrees(2 * math.atan(0.5 * self.rows_px / self.focal_length_px(0)))

    def check_level(self, level) -> int:
        """``level`` as an int if it is a pyramid level of the frame (``rows / 2^k``, ``cols / 2^k``
        integers), else ``ValueError`` naming it."""
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level < 0:
            raise ValueError(f"level must be an integer >= 0, got {level!r}")
        s = 1 << int(level)
        if self.rows_px % s or self.cols_px % s:
            raise ValueError(f"level {level} is not a pyramid level of the {self.rows_px} x {self.cols_px} px frame "
                             f"({self.rows_px / s:g} x {self.cols_px / s:g} px)")
        return int(level)

    def level_shape(self, level: int) -> tuple:
        """``(rows, cols)`` of pyramid level ``level``."""
        s = 1 << self.check_level(level)
        return self.rows_px // s, self.cols_px // s

    def level_for_resolution(self, rows_px: int, cols_px: int) -> int:
        """The pyramid level whose frame is ``rows_px x cols_px``; ``ValueError`` naming the resolution
        and the levels there are when it is none."""
        for k in range(15):
            s = 1 << k
            if self.rows_px % s or self.cols_px % s:
                break
            if (self.rows_px // s, self.cols_px // s) == (int(rows_px), int(cols_px)):
                return k
        there = [f"{self.rows_px >> k} x {self.cols_px >> k}" for k in range(15)
                 if not (self.rows_px % (1 << k) or self.cols_px % (1 << k))]
        raise ValueError(f"resolution {rows_px} x {cols_px} px is not a pyramid level of the {self.rows_px} x "
                         f"{self.cols_px} px frame (the levels are {', '.join(there)})")

    def focal_length_px(self, level: int = 0) -> float:
        """``f_px = (cols / 2) / tan(fov / 2)`` at full resolution, halved per pyramid level."""
        return focal_length_px(self.cols_px, self.fov_deg) / (1 << self.check_level(level))

    def box_bounds_mm(self) -> list:
        """``(lo, hi)`` corners (ground frame, mm) of every obstacle box, in spec order. ``y`` is down:
        ``lo_y = h - elevation - height`` (the top), ``hi_y = h - elevation`` (the bottom)."""
        h = self.camera_height_mm
        out = []
        for o in self.obstacles:
            lo = np.array([o.lateral_mm - 0.5 * o.width_mm, h - o.elevation_mm - o.height_mm, o.distance_mm], float)
            hi = np.array([o.lateral_mm + 0.5 * o.width_mm, h - o.elevation_mm, o.distance_mm + o.depth_mm], float)
            out.append((lo, hi))
        return out

    def obstacle_texture(self, i: int) -> str:
        return self.obstacles[i].texture or self.ground.texture

    def texture_names(self) -> list:
        names = [self.ground.texture] + [self.obstacle_texture(i) for i in range(len(self.obstacles))]
        return list(dict.fromkeys(names))

    @property
    def textures(self) -> list:
        return self.texture_names()

    @with_texture_files
    def texture_records(self) -> Dict[str, dict]:
        """The manifest's ``textures``: :func:`~vtcsuite.scenes.textures.texture_info` per texture."""
        return {t: texture_info(t) for t in self.texture_names()}

    def ground_tiling(self) -> str:
        return self.ground.tiling or default_tiling(self.ground.texture)

    @with_texture_files
    def ground_period_mm(self) -> tuple:
        """``(along x, along z)``: the repeat period of the ground's texture tile on the ground (mm)."""
        tile = texture_layout(load_texture_image(self.ground.texture), self.ground_tiling()).tile
        return tile.shape[1] * float(self.ground.texel_mm), tile.shape[0] * float(self.ground.texel_mm)

    def ground_offset_mm(self, realisation: int) -> tuple:
        """The ground texture's offset at ``realisation``: ``ground.offset_mm`` plus, with
        ``ground.shift_per_realisation``, a uniform random shift within one tile period per axis drawn
        from ``(render.seed, realisation)`` (deterministic)."""
        dx, dy = (float(v) for v in self.ground.offset_mm)
        if self.ground.shift_per_realisation:
            px, pz = self.ground_period_mm()
            r = np.random.default_rng(np.random.SeedSequence([int(self.render.seed), int(realisation), 0x7e47]))
            sx, sz = r.random(2)
            dx, dy = dx + float(sx) * px, dy + float(sz) * pz
        return dx, dy

    def render_seed(self, realisation: int, camera: str) -> int:
        """The Monte Carlo sampler seed of ``camera``'s render of ``realisation`` (31 bits of
        SHA-256 of ``"{render.seed}:stereo-{camera}:{realisation}"``: independent per camera and
        realisation, deterministic)."""
        if camera not in ("left", "right"):
            raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
        return _hash_seed(f"{int(self.render.seed)}:stereo-{camera}:{int(realisation)}")

    def noise_seed(self, realisation: int) -> int:
        """The seed of the sensor noise of ``realisation`` (both cameras, full resolution; the same at
        every pyramid level, since one exposure is reduced to every level)."""
        return _hash_seed(f"{int(self.render.seed)}:stereo-noise:{int(realisation)}")

    def plates(self, realisation: int = 0, *, camera: str = "left") -> list:
        """The scene as :class:`~vtcsuite.scenes.geometry.Plate` s in ``camera``'s OpenCV frame (mm): the
        ground (name ``"ground"``), then every obstacle's six faces (``"obstacles[i].front"`` ...), the
        ground texture at :meth:`ground_offset_mm` of ``realisation``. A ground-frame point ``p`` is
        ``R^T (p - c)`` in the camera at ``c``."""
        if camera not in ("left", "right"):
            raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
        R = self.rotation
        c = np.array([self.baseline_mm if camera == "right" else 0.0, 0.0, 0.0])
        (x0, x1), (z0, z1) = self.ground_bounds_mm

        def plate(name, centre, axes, half, texture, texel, tiling, offset):
            cc = R.T @ (np.asarray(centre, dtype=np.float64) - c)
            rot = R.T @ np.asarray(axes, dtype=np.float64)
            return Plate(name, texture, tuple(float(v) for v in cc), tuple(tuple(float(x) for x in row) for row in rot),
                         tuple(float(v) for v in half), float(texel), tiling, tuple(float(v) for v in offset))

        # the ground: e_x = x, e_y = -z (texture rows run toward the camera), n = +y (down, away)
        ground_axes = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        out = [plate("ground", (0.5 * (x0 + x1), self.camera_height_mm, 0.5 * (z0 + z1)), ground_axes,
                     (0.5 * (x1 - x0), 0.5 * (z1 - z0)), self.ground.texture, self.ground.texel_mm,
                     self.ground_tiling(), self.ground_offset_mm(realisation))]
        for i, (lo, hi) in enumerate(self.box_bounds_mm()):
            o = self.obstacles[i]
            tex = self.obstacle_texture(i)
            for name, centre, axes, half in box_faces(lo, hi):
                out.append(plate(f"obstacles[{i}].{name}", centre, axes, half, tex,
                                 o.texel_mm if o.texel_mm is not None else self.ground.texel_mm,
                                 o.tiling or default_tiling(tex), (0.0, 0.0)))
        return out

    def describe(self) -> dict:
        """Derived numbers for the manifest: f_px and shape per level, the ground rectangle, the
        depth range the ground covers along the image's centre column, the vertical field of view."""
        h = self.camera_height_mm
        o, d = camera_rays(self, cols=np.array([0.5 * self.cols_px] * 2), rows=np.array([0.0, self.rows_px]))
        with np.errstate(divide="ignore"):
            z_ground = np.where(d[:, 1] > 0, (h - o[1]) / d[:, 1] * d[:, 2], np.inf)
        return {"focal_length_px": {str(k): self.focal_length_px(k) for k in [0] + self.levels},
                "level_shapes": {str(k): list(self.level_shape(k)) for k in [0] + self.levels},
                "ground_extent_mm": self.ground_extent_mm, "vertical_fov_deg": self.vertical_fov_deg,
                "ground_distance_top_row_mm": float(z_ground[0]), "ground_distance_bottom_row_mm": float(z_ground[1])}

    # -- the detector (analysis, not rendering) ---------------------------------------------------------------
    @property
    def detector(self) -> Detector | None:
        """The validated ``[detector]`` table, or None where the spec has none (a spec to render only).

        It is kept out of :attr:`data` and :attr:`digest` on purpose: the digest identifies the rendered
        dataset (a dataset is resumed when the digests agree), and the detector changes only the analysis
        of the same realisations. :attr:`detector_data` gives it as a dict.
        """
        return self._detector

    @property
    def detector_data(self) -> dict | None:
        """``[detector]`` as plain values (defaults filled in), or None."""
        return None if self._detector is None else self._detector.model_dump(exclude_none=True)

    @with_texture_files
    def check_textures(self):
        """Decode every file texture now: a :class:`~vtcsuite.errors.SpecError` naming the key that gives it
        (``ground.texture``, ``obstacles[i].texture``), the value and the problem; then take the digests."""
        keys = [("ground.texture", self.ground.texture)]
        keys += [(f"obstacles[{i}].texture", o.texture) for i, o in enumerate(self.obstacles) if o.texture]
        for key, name in keys:
            try:
                check_texture(name)
            except (OSError, ValueError) as exc:
                raise SpecError(f"{self.source}: {key} = {name!r}: {exc}") from None
        return super().check_textures()

    # -- overrides -------------------------------------------------------------------------------------------
    def with_overrides(self, overrides: Optional[Mapping] = None, /) -> "StereoSpec":
        """A new validated spec with ``overrides`` (dotted keys ``{"render.spp": 64}``; ``obstacles`` as a
        whole list; ``detector.KEY`` or ``detector`` as a whole table, None removing it) applied."""
        rest, det, det_given = {}, self.detector_data, {}
        for key, v in dict(overrides or {}).items():
            dotted = ".".join(key) if isinstance(key, tuple) else str(key)
            if dotted == "detector":
                det = None if v is None else dict(v) if isinstance(v, Mapping) else v
                det_given[dotted] = v
            elif dotted.startswith("detector."):
                det = dict(det or {})
                if v is None:
                    det.pop(dotted.split(".", 1)[1], None)
                else:
                    det[dotted.split(".", 1)[1]] = v
                det_given[dotted] = v
            else:
                rest[key] = v
        out = apply_overrides(self, rest, parse_stereo)
        if det_given:
            out._overrides = {**out._overrides, **det_given}
            label = ", ".join(f"{k}={v!r}" for k, v in out._overrides.items())
            out._label = f"{out._origin} (with overrides: {label})"
        out._detector = _parse_detector(det, out)
        return out.check_textures()


def _parse_detector(raw, spec: StereoSpec) -> Detector | None:
    """``[detector]`` validated (None for None), with the cross-checks against the rig."""
    if raw is None:
        return None
    det = parse_model(_DetectorTable, {"detector": raw}, spec.source).detector
    coarse = max(spec.levels)
    rows, cols = spec.level_shape(coarse)
    if det.window_px > min(rows, cols):
        raise SpecError(f"{spec.source}: detector.window_px = {det.window_px} does not fit the coarsest analysed "
                        f"level (rig.levels = {spec.levels}: level {coarse} is {rows} x {cols} px)")
    return det


def parse_stereo(data, source: str = "<dict>") -> StereoSpec:
    """Validate a stereo spec given as a dict (e.g. parsed TOML): a :class:`StereoSpec`, or a
    :class:`~vtcsuite.errors.SpecError` naming the source, the key and the value. ``kind`` is checked
    first (a spec of another kind, or none, names the command that reads it); ``[detector]``, optional
    (the experiment needs it, rendering does not), is validated apart and kept out of the digest
    (:attr:`StereoSpec.detector`)."""
    check_spec_kind(data, "stereo", source)
    data = drop_nones(data)
    det = data.get("detector")
    spec = parse_model(StereoSpec, {k: v for k, v in data.items() if k != "detector"}, source)
    spec._origin = spec._label = source
    spec._detector = _parse_detector(det, spec)
    return spec


def load_stereo_spec(name_or_path) -> StereoSpec:
    """Load and validate a TOML stereo spec (path or built-in name, e.g. ``"stereo_gravel"``); file
    textures are decoded now."""
    raw, path = read_toml(name_or_path)
    return parse_stereo(raw, source=str(path)).check_textures()
