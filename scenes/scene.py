"""Scene specs (``kind = "scene"``): scenes whose depth varies inside the frame, for defocus datasets.

Three scene types, one spec kind (see ``scenes/dfd_*.toml``):

- a **slanted plane**: ``[background]`` with ``slant_deg``; the blur varies across the frame;
- an **occlusion** scene: fronto-parallel plates (``[[occluders]]``) in front of the background, with
  step edges and partial occlusion (a near plate in front of a far wall);
- a **focal stack**: any of them rendered at a list of focus distances
  (``camera.focus_distances_mm``), one slice per focus distance.

Tables:

``[camera]``
    as the defocus spec's (``resolution_px``; ``fov_x_deg`` or ``focal_length_mm`` with
    ``sensor_width_mm``; ``aperture_radius_mm`` or ``f_number``; ``pixel_filter``), with the focus as
    ``focus_distance_mm`` (one slice) *or* ``focus_distances_mm`` (a focal stack: non-empty, strictly
    increasing).
``[background]``
    the far surface, which must cover the view plus the blur at every frame: ``texture``,
    ``distance_mm`` (depth of its centre, on the optical axis, at the first frame), ``slant_deg =
    [about_x, about_y]`` (:func:`vtcsuite.scenes.geometry.slant_rotation`: a positive ``about_y``
    brings the right side nearer), ``size_mm = [width, height]`` (default: covers the view plus blur
    at every frame with 10 % to spare), ``texel_mm`` (default: half a pixel footprint at the nearest
    depth it shows), ``tiling``, ``offset_mm`` (as the defocus spec's ``target`` keys).
``[[occluders]]``
    fronto-parallel plates in front of the background (an array of tables, nearest anywhere):
    ``texture``, ``distance_mm``, ``size_mm = [width, height]``, ``centre_mm = [x, y]`` (lateral
    position of the plate's centre in the camera frame: x to the image's right, y down), ``texel_mm``,
    ``tiling``, ``offset_mm``.
``[motion]``
    the camera advances along its optical axis: ``frames`` (default 1: a still scene), ``step_mm``
    per frame, and with more than one frame the time base ``speed_mm_s`` *or* ``dt_s``, optional
    ``accel_mm_s2``.
``[render]``
    as the defocus spec's (``renderer``, ``variant``, ``spp``, ``sampler``, ``seed``,
    ``split_halves``), plus ``aif_spp``, accepted and unused since scene method 2 (the all-in-focus image
    is the noise-free reference for every scene); ``spp = "auto"`` converges every analysis window's
    debiased IQM (the ``target_iqm_bias``, ``spp_max``, ``spp_round`` keys of a defocus spec). The reference renderer
    renders a single fronto-parallel background only (its disc-convolution model is exact there and
    wrong at occlusion edges).
``[output]``
    ``channels``: the EXR channels each frame holds (:data:`CHANNELS`; default
    :meth:`SceneSpec.channels`: all of them, colour ones where a texture is colour). ``Y`` is always
    written (with ``Y_a``, ``Y_b`` when ``split_halves``).
``[iqm]``
    ``Lc``, ``Lr`` and the analysis windows: ``grid = [columns, rows]`` (default ``[3, 3]``) or
    ``windows_px = [[x0, y0, x1, y1], ...]`` (pixel boxes, half-open).

Depths may fall in front of the focal plane (focal stacks need both sides); the VTC is defined for
``R > R0`` only, so the analysis leaves windows nearer than R0 without a theoretical cue and says so.
Errors name the file, the key (``occluders[1].distance_mm``) and the value, as every spec's.
"""

from __future__ import annotations

import math
from typing import Annotated, Dict, List, Literal, Mapping, Optional

import numpy as np
from pydantic import AfterValidator, Field, PrivateAttr, model_validator

from vtcsuite.imaging import blur_radius

from .geometry import Plate, intersect, pixel_rays, slant_rotation
from .spec import (
    MAX_DISTANCE_MM,
    MAX_FRAMES,
    MAX_SIZE_MM,
    MAX_SPP,
    Camera,
    CameraProperties,
    Length,
    Render,
    SpecBase,
    SpecModel,
    TexelMM,
    What,
    apply_overrides,
    check_lens_choices,
    check_texture_keys,
    drop_nones,
    choice,
    exactly_one_of,
    integer,
    number,
    parse_model,
    read_toml,
    text,
    vector,
    with_texture_files,
)
from .textures import TILINGS, default_tiling, texel_size_mm, texture_info, texture_is_colour
from .windows import Window, box_windows, grid_windows

__all__ = ["CHANNELS", "COLOUR_CHANNELS", "MIN_DEPTH_MM", "SceneSpec", "load_scene_spec", "parse_scene_spec"]

#: Every channel a scene frame may hold (besides the half-budget ``Y_a``, ``Y_b``).
CHANNELS = ("Y", "R", "G", "B", "depth.Z", "coc_px", "aif.Y", "aif.R", "aif.G", "aif.B")
#: The channels written only when the scene has a colour texture (by default).
COLOUR_CHANNELS = ("R", "G", "B", "aif.R", "aif.G", "aif.B")
#: The nearest depth a surface may have (mm): well beyond the renderers' near clip (0.1 mm).
MIN_DEPTH_MM = 1.0

SizeMM = number(gt=0, le=MAX_SIZE_MM)


def _increasing(v):
    if len(v) < 1:
        raise ValueError("must list at least one focus distance")
    for i in range(1, len(v)):
        if not v[i] > v[i - 1]:
            raise ValueError(f"must be strictly increasing (item {i}, {v[i]!r}, follows {v[i - 1]!r})")
    if len(v) > 1000:
        raise ValueError("must list at most 1000 focus distances")
    return v


class SceneCamera(Camera):
    focus_distance_mm: Optional[Length] = None
    focus_distances_mm: Optional[Annotated[List[Length], AfterValidator(_increasing),
                                           What("list of numbers")]] = None


class Background(SpecModel):
    texture: text(non_empty=True)
    distance_mm: Length
    slant_deg: vector(number(gt=-80, lt=80, joint=True), 2, "[about_x, about_y] of numbers") = [0.0, 0.0]
    size_mm: Optional[vector(SizeMM, 2, "[width, height] of numbers")] = None
    texel_mm: Optional[TexelMM] = None
    tiling: Optional[choice(*TILINGS)] = None
    offset_mm: vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[dx, dy] of numbers") = [0.0, 0.0]


class Occluder(SpecModel):
    texture: text(non_empty=True)
    distance_mm: Length
    size_mm: vector(SizeMM, 2, "[width, height] of numbers")
    centre_mm: vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[x, y] of numbers") = [0.0, 0.0]
    texel_mm: Optional[TexelMM] = None
    tiling: Optional[choice(*TILINGS)] = None
    offset_mm: vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[dx, dy] of numbers") = [0.0, 0.0]


class SceneMotion(SpecModel):
    frames: integer(ge=1, le=MAX_FRAMES) = 1
    step_mm: number(ge=0, le=MAX_DISTANCE_MM) = 0.0
    speed_mm_s: Optional[number(gt=0, le=1e6)] = None
    dt_s: Optional[number(gt=0, le=1e4)] = None
    accel_mm_s2: number(ge=-1e6, le=1e6) = 0.0


class SceneRender(Render):
    """``[render]`` of a scene spec: the defocus spec's keys, ``spp = "auto"`` included (the thin-lens
    image rendered in rounds until the debiased IQM of every analysis window has converged:
    :func:`vtcsuite.render.scene.render_scene_frame`), and ``aif_spp``. ``aif_spp`` set the Mitsuba
    pinhole render of a slanted scene's all-in-focus image up to scene method 1; the all-in-focus image
    is now the noise-free reference for every scene (:func:`vtcsuite.render.plates_reference.reference_aif`)
    and the key is accepted, checked and unused, so that older specs and their digests stay valid."""

    SPP_AUTO = True
    aif_spp: integer(ge=2, le=MAX_SPP) = 64


def _channels_check(v):
    if len(set(v)) != len(v):
        raise ValueError("must not repeat a channel")
    if "Y" not in v:
        raise ValueError("must include 'Y' (the defocused image)")
    for group in (("R", "G", "B"), ("aif.R", "aif.G", "aif.B")):
        given = [c for c in group if c in v]
        if given and len(given) != 3:
            raise ValueError(f"must give {', '.join(group)} together (got {', '.join(given)})")
    return v


class Output(SpecModel):
    channels: Optional[Annotated[List[choice(*CHANNELS)], AfterValidator(_channels_check),
                                 What("list of channel names")]] = None


class SceneIQM(SpecModel):
    Lc: integer(ge=0, le=1000) = 5
    Lr: integer(ge=0, le=1000) = 4
    grid: vector(integer(ge=1, le=1000), 2, "[columns, rows] of integers") = [3, 3]
    windows_px: Optional[Annotated[List[vector(integer(ge=0, le=1 << 14), 4, "[x0, y0, x1, y1] of integers")],
                                   Field(min_length=1), What("list of [x0, y0, x1, y1] boxes")]] = None


class SceneSpec(CameraProperties, SpecBase):
    """A validated scene spec (``kind = "scene"``): attribute access to every table, the plates in
    the camera frame (:meth:`plates`), the camera path (:meth:`kinematics`) and the frame list."""

    name: text(non_empty=True)
    kind: Annotated[Literal["scene"], What("string 'scene'")]
    description: text() = ""
    camera: SceneCamera
    background: Background
    occluders: Annotated[List[Occluder], What("array of tables ([[occluders]])")] = Field(default_factory=list)
    motion: SceneMotion = Field(default_factory=SceneMotion)
    render: SceneRender = Field(default_factory=SceneRender)
    output: Output = Field(default_factory=Output)
    iqm: SceneIQM = Field(default_factory=SceneIQM)
    # derived values computed once per spec (the spec is frozen): plates, sizes, texels, colour
    _memo: dict = PrivateAttr(default_factory=dict)

    def _cached(self, key, make):
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    # -- validation ---------------------------------------------------------------------------------
    @model_validator(mode="after")
    def _cross_checks(self):
        cam, mo = self.camera, self.motion
        check_lens_choices(cam)
        exactly_one_of(cam, "camera", ("focus_distance_mm", "focus_distances_mm"), "one focus distance or a focal stack")
        if mo.frames > 1:
            if not mo.step_mm > 0:
                raise ValueError(f"motion.frames = {mo.frames} needs motion.step_mm > 0 (the camera's advance per "
                                 f"frame), got {mo.step_mm!r}")
            exactly_one_of(mo, "motion", ("speed_mm_s", "dt_s"), "time base")
            v0 = mo.speed_mm_s if mo.speed_mm_s is not None else mo.step_mm / mo.dt_s
            path = (mo.frames - 1) * mo.step_mm
            if mo.accel_mm_s2 < 0 and v0 * v0 + 2 * mo.accel_mm_s2 * path <= 0:
                raise ValueError(f"motion.accel_mm_s2 = {mo.accel_mm_s2!r} stops the camera before its last frame "
                                 f"(needs v0^2 + 2 a s > 0 with v0 = {v0!r} mm/s, s = {path!r} mm)")
        n = mo.frames * len(self.focus_distances_mm)
        if n > MAX_FRAMES:
            raise ValueError(f"motion.frames = {mo.frames} x {len(self.focus_distances_mm)} focus distances = {n} "
                             f"frames; at most {MAX_FRAMES} per dataset")
        if self.render.renderer == "reference":
            if cam.pixel_filter != "box":
                raise ValueError(f"render.renderer = 'reference' integrates over square pixels; "
                                 f"camera.pixel_filter = {cam.pixel_filter!r} must be 'box'")
            if any(self.background.slant_deg) or self.occluders:
                what = (f"background.slant_deg = {list(self.background.slant_deg)!r}" if any(self.background.slant_deg)
                        else f"{len(self.occluders)} occluder(s)")
                raise ValueError(f"render.renderer = 'reference' renders one fronto-parallel background (its blur "
                                 f"model is wrong at occlusion edges); {what} needs renderer 'mitsuba'")
        check_texture_keys(self.texture_names(), "textures")
        self._check_geometry()
        self.windows()  # the analysis windows fit the frame (ValueError naming the window)
        return self

    def _check_geometry(self):
        """Depth order, coverage, near clip and blur size, at every frame, before anything renders."""
        bg = self._background_plate(half_size=(np.inf, np.inf))
        s_all = [k[1] for k in self.kinematics()]
        for i, occ in enumerate(self.occluders):
            # 1/Z of a plane is linear in image coordinates: the background is nearest to the camera
            # over the occluder's image at one of the occluder's corners.
            x, y = occ.centre_mm
            w, h = occ.size_mm
            corners = np.array([[x + sx * 0.5 * w, y + sy * 0.5 * h, occ.distance_mm]
                                for sx in (-1, 1) for sy in (-1, 1)])
            Zb, _ = intersect([bg], corners / corners[:, 2:3])
            if not np.all(occ.distance_mm < Zb):
                where = float(np.min(Zb))
                raise ValueError(f"occluders[{i}].distance_mm = {occ.distance_mm!r} is behind the background, which "
                                 f"is at {where:.4g} mm along the occluder's corner rays (background.distance_mm = "
                                 f"{self.background.distance_mm!r}); an occluder must be in front of it")
            near = occ.distance_mm - max(s_all)
            if near < MIN_DEPTH_MM:
                raise ValueError(f"occluders[{i}].distance_mm = {occ.distance_mm!r}: the camera reaches it (depth "
                                 f"{near:.4g} mm at the last frame, after advancing {max(s_all):g} mm); at least "
                                 f"{MIN_DEPTH_MM:g} mm")
        W, H, f = self.width_px, self.height_px, self.focal_length_px
        for i, occ in enumerate(self.occluders):
            (x, y), (w, h) = occ.centre_mm, occ.size_mm
            seen = False
            for s in s_all:
                Z = occ.distance_mm - s
                u0, u1 = 0.5 * W + f * (x - 0.5 * w) / Z, 0.5 * W + f * (x + 0.5 * w) / Z
                v0, v1 = 0.5 * H + f * (y - 0.5 * h) / Z, 0.5 * H + f * (y + 0.5 * h) / Z
                seen = seen or (u1 > 0 and u0 < W and v1 > 0 and v0 < H)
            if not seen:
                raise ValueError(f"occluders[{i}] (centre_mm = {list(occ.centre_mm)!r}, size_mm = {list(occ.size_mm)!r}, "
                                 f"distance_mm = {occ.distance_mm!r}) is outside the view at every frame (the view is "
                                 f"{W} x {H} px, f_px = {f:.4g}): a unit slip? Remove it or move it into view")
            for j in range(i):
                o = self.occluders[j]
                if o.distance_mm == occ.distance_mm and \
                        abs(o.centre_mm[0] - x) < 0.5 * (o.size_mm[0] + w) and abs(o.centre_mm[1] - y) < 0.5 * (o.size_mm[1] + h):
                    raise ValueError(f"occluders[{j}] and occluders[{i}] overlap at the same distance_mm = "
                                     f"{occ.distance_mm!r}: which one shows would be undefined; give them different "
                                     "distances or make them disjoint")
        limit = max(self.width_px, self.height_px)
        for s in s_all:
            Zc = self._padded_corner_depths(bg, s)
            if not np.all(np.isfinite(Zc) & (Zc >= MIN_DEPTH_MM)):
                raise ValueError(f"background.slant_deg = {list(self.background.slant_deg)!r} with background."
                                 f"distance_mm = {self.background.distance_mm!r}: the plane does not cover the view "
                                 f"after the camera advanced {s:g} mm (a corner ray meets it behind the camera, "
                                 "nearer than 1 mm, or not at all)")
            for R0 in self.focus_distances_mm:
                worst = float(np.max(np.abs(self.coc_px(np.concatenate([Zc, [o.distance_mm - s for o in self.occluders]]),
                                                        R0))))
                if not worst <= limit:
                    raise ValueError(f"the blur radius reaches {worst:.4g} px (camera focused at {R0:g} mm, aperture "
                                     f"{self.aperture_radius_mm:g} mm, f_px = {self.focal_length_px:.4g}, camera "
                                     f"advanced {s:g} mm); at most the frame size, {limit} px")
        if self.background.size_mm is not None:
            need = self._background_half_size_needed()
            have = [0.5 * v for v in self.background.size_mm]
            if have[0] < need[0] or have[1] < need[1]:
                raise ValueError(f"background.size_mm = {list(self.background.size_mm)!r} does not cover the view plus "
                                 f"blur at every frame (needs at least [{2 * need[0]:.4g}, {2 * need[1]:.4g}] mm); "
                                 "leave it out for the default")

    # -- camera (frame size, field of view, f_px, aperture, k: CameraProperties) -----------------

    @property
    def focus_distances_mm(self) -> list:
        """The focus distance of every slice (one unless the spec is a focal stack)."""
        c = self.camera
        return [float(v) for v in (c.focus_distances_mm if c.focus_distances_mm is not None
                                   else [c.focus_distance_mm])]

    def coc_px(self, Z_mm, focus_distance_mm: float):
        """Signed blur radius ``a f_px (1/R0 - 1/Z)`` in px (> 0 behind the focal plane)."""
        return blur_radius(np.asarray(Z_mm, dtype=np.float64), float(focus_distance_mm), self.camera_k_px_mm)

    # -- the scene --------------------------------------------------------------------------------
    @property
    def scene_type(self) -> str:
        """``"focal stack"``, ``"occlusion"``, ``"slanted plane"`` or ``"plane"`` (the first that applies;
        a focal stack of an occlusion scene is a focal stack)."""
        if len(self.focus_distances_mm) > 1:
            return "focal stack"
        if self.occluders:
            return "occlusion"
        return "slanted plane" if any(self.background.slant_deg) else "plane"

    def texture_names(self) -> list:
        names = [self.background.texture] + [o.texture for o in self.occluders]
        return list(dict.fromkeys(names))

    @property
    def textures(self) -> list:
        return self.texture_names()

    @property
    @with_texture_files
    def has_colour(self) -> bool:
        """Whether any texture of the scene is colour (its R, G, B differ somewhere)."""
        return self._cached("colour", lambda: any(texture_is_colour(t) for t in self.texture_names()))

    def channels(self) -> list:
        """The channels each frame holds: ``output.channels``, else every channel (the colour ones only
        where a texture is colour); ``Y_a``, ``Y_b`` are added by the renderer with ``split_halves``."""
        if self.output.channels is not None:
            return list(self.output.channels)
        colour = self.has_colour
        return [c for c in CHANNELS if colour or c not in COLOUR_CHANNELS]

    def kinematics(self):
        """Per frame ``(time_s, camera_z_mm, speed_mm_s, accel_mm_s2)``: the camera's advance along its
        axis, ``s = v0 t + a t^2 / 2`` solved for the time at which it reaches ``i * step_mm``."""
        mo = self.motion
        if mo.frames == 1:
            v0 = float(mo.speed_mm_s) if mo.speed_mm_s is not None else 0.0
            return [(0.0, 0.0, v0, float(mo.accel_mm_s2) if v0 else 0.0)]
        v0 = float(mo.speed_mm_s) if mo.speed_mm_s is not None else float(mo.step_mm) / float(mo.dt_s)
        a = float(mo.accel_mm_s2)
        out = []
        for i in range(mo.frames):
            s = i * float(mo.step_mm)
            ts = s / v0 if a == 0.0 else (-v0 + math.sqrt(v0 * v0 + 2 * a * s)) / a
            out.append((ts, s, v0 + a * ts, a))
        return out

    def frame_ids(self) -> list:
        """Every ``(frame_index, slice_index)`` of the dataset, in render order."""
        return [(i, j) for i in range(self.motion.frames) for j in range(len(self.focus_distances_mm))]

    def _background_plate(self, half_size=None, texel_mm: float = 1.0) -> Plate:
        b = self.background
        R = slant_rotation(*b.slant_deg)
        hs = half_size if half_size is not None else self._background_half_size()
        return Plate("background", b.texture, (0.0, 0.0, float(b.distance_mm)),
                     tuple(tuple(float(x) for x in row) for row in R),
                     tuple(float(v) for v in hs), float(texel_mm),
                     b.tiling or default_tiling(b.texture), tuple(float(v) for v in b.offset_mm))

    def _padded_corner_depths(self, plane: Plate, s: float) -> np.ndarray:
        """Depths of the infinite background plane along the corner rays of the view padded by the
        largest blur there (two passes: the padding depends on the depth), after advancing ``s``."""
        W, H, f = self.width_px, self.height_px, self.focal_length_px
        pad = 1.0
        for _ in range(2):
            u = np.array([-pad, W + pad, W + pad, -pad])
            v = np.array([-pad, -pad, H + pad, H + pad])
            Z, _ = intersect([plane], pixel_rays(W, H, f, cols=u, rows=v), camera_z_mm=s)
            Z = np.where(Z > 0, Z, np.nan)
            if not np.all(np.isfinite(Z)):
                return Z
            coc = max(float(np.max(np.abs(self.coc_px(Z, R0)))) for R0 in self.focus_distances_mm)
            pad = math.ceil(coc + 0.5) + 1.0
        return Z

    def _background_half_size_needed(self):
        """The smallest half sizes (mm, along the plate's axes) that cover the padded view at every frame."""
        return self._cached("half_size_needed", self._half_size_needed)

    def _half_size_needed(self):
        plane = self._background_plate(half_size=(np.inf, np.inf))
        R, need = plane.R, [0.0, 0.0]
        W, H, f = self.width_px, self.height_px, self.focal_length_px
        for _, s, _, _ in self.kinematics():
            Z = self._padded_corner_depths(plane, s)
            coc = max(float(np.max(np.abs(self.coc_px(Z, R0)))) for R0 in self.focus_distances_mm)
            pad = math.ceil(coc + 0.5) + 1.0
            u = np.array([-pad, W + pad, W + pad, -pad])
            v = np.array([-pad, -pad, H + pad, H + pad])
            d = pixel_rays(W, H, f, cols=u, rows=v)
            c = plane.centre_at(s)
            pts = Z[:, None] * d - c
            need[0] = max(need[0], float(np.max(np.abs(pts @ R[:, 0]))))
            need[1] = max(need[1], float(np.max(np.abs(pts @ R[:, 1]))))
        return need

    def _background_half_size(self):
        if self.background.size_mm is not None:
            return [0.5 * float(v) for v in self.background.size_mm]
        return [1.1 * v for v in self._background_half_size_needed()]

    def _nearest_depth_mm(self, which: str, index: int = 0) -> float:
        """The nearest depth plate ``which`` shows (at the last frame): the texel rule's distance."""
        s = self.kinematics()[-1][1]
        if which == "occluder":
            return float(self.occluders[index].distance_mm) - s
        Z = self._padded_corner_depths(self._background_plate(half_size=(np.inf, np.inf)), s)
        W, H, f = self.width_px, self.height_px, self.focal_length_px
        Zc, _ = intersect([self._background_plate(half_size=(np.inf, np.inf))],
                          pixel_rays(W, H, f, cols=np.array([0.5 * W]), rows=np.array([0.5 * H])), camera_z_mm=s)
        return float(min(np.min(Z), np.min(Zc)))

    def texel(self, which: str = "background", index: int = 0) -> dict:
        """The texel record of the background or ``occluders[index]``
        (:func:`~vtcsuite.scenes.textures.texel_size_mm` at the nearest depth it shows)."""
        req = self.background.texel_mm if which == "background" else self.occluders[index].texel_mm
        return texel_size_mm(self._nearest_depth_mm(which, index), self.focal_length_px, requested_mm=req)

    def plates(self) -> list:
        """The scene's plates at the first frame: the background, then the occluders in spec order
        (computed once per spec: a list of frozen :class:`~vtcsuite.scenes.geometry.Plate`)."""
        return list(self._cached("plates", self._make_plates))

    def _make_plates(self) -> list:
        out = [self._background_plate(texel_mm=self.texel("background")["texel_mm"])]
        for i, o in enumerate(self.occluders):
            out.append(Plate(f"occluders[{i}]", o.texture, (float(o.centre_mm[0]), float(o.centre_mm[1]),
                                                            float(o.distance_mm)),
                             tuple(tuple(float(x) for x in row) for row in np.eye(3)), (0.5 * float(o.size_mm[0]), 0.5 * float(o.size_mm[1])),
                             float(self.texel("occluder", i)["texel_mm"]), o.tiling or default_tiling(o.texture),
                             tuple(float(v) for v in o.offset_mm)))
        return out

    def plate_records(self) -> list:
        """The manifest's ``plates``: name, texture, centre, axes, size, texel, tiling, offset (mm)."""
        return [{"name": p.name, "texture": p.texture, "centre_mm": list(p.centre_mm),
                 "axes": [list(r) for r in p.rotation], "size_mm": [2 * p.half_size_mm[0], 2 * p.half_size_mm[1]],
                 "texel_mm": p.texel_mm, "tiling": p.tiling, "offset_mm": list(p.offset_mm)}
                for p in self.plates()]

    @with_texture_files
    def texture_records(self) -> Dict[str, dict]:
        """The manifest's ``textures``: :func:`~vtcsuite.scenes.textures.texture_info` per texture."""
        return {t: texture_info(t) for t in self.texture_names()}

    def windows(self) -> List[Window]:
        """The analysis windows (``iqm.windows_px`` or ``iqm.grid``), checked against the frame."""
        q = self.iqm
        key, value = ("iqm.windows_px", q.windows_px) if q.windows_px is not None else ("iqm.grid", q.grid)
        try:
            if q.windows_px is not None:
                return box_windows(q.windows_px, self.width_px, self.height_px, Lc=q.Lc, Lr=q.Lr)
            return grid_windows(self.width_px, self.height_px, tuple(q.grid), Lc=q.Lc, Lr=q.Lr)
        except ValueError as exc:
            raise ValueError(f"{key} = {list(value)!r}: {exc}") from None

    def with_overrides(self, overrides: Optional[Mapping] = None, /) -> "SceneSpec":
        """A new validated spec with ``overrides`` (dotted keys ``{"render.spp": 64}``) applied."""
        return apply_overrides(self, dict(overrides or {}), parse_scene_spec).check_textures()


def parse_scene_spec(raw, *, source: str = "<dict>") -> SceneSpec:
    """Validate a scene spec given as a dict (e.g. parsed TOML); no file is opened."""
    spec = parse_model(SceneSpec, drop_nones(raw), source)
    spec._origin = spec._label = source
    return spec


def load_scene_spec(path_or_name) -> SceneSpec:
    """Load and validate a TOML scene spec (path or built-in name); file textures are decoded now."""
    raw, path = read_toml(path_or_name)
    return parse_scene_spec(raw, source=str(path)).check_textures()
