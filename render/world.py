"""Fixation views of a world (:mod:`vtcsuite.scenes.world`): Mitsuba thin-lens renders from the eye toward a
fixated point.

A view is the camera at the eye (plan position, ``observer.eye_height_mm``) with its optical axis horizontal
toward the look-at point, focused at R0 (``camera.focus_distance_mm``), aperture ``camera`` radius, the frame
size and field of view of the spec, ``render.spp`` samples per pixel, plus ``render.noise_std`` of additive
Gaussian sensor noise (seeded). The walls are the scene's plates (:func:`~vtcsuite.render.plates_mitsuba.
build_plates_scene`: emissive rectangles, ``path`` integrator with ``max_depth = 1``), with each wall's
texture fixed on the wall (:func:`~vtcsuite.scenes.world.view_plates`).

Speed. A closed loop renders every frame from a new pose. :class:`FixationRenderer` loads the scene once per
world and moves the sensor (``mi.traverse``: ``sensor.to_world``), rather than loading a new scene per frame
(``mode="reload"``, kept for the comparison in ``docs/worlds.md``): the textures are uploaded once and the
render kernel, whose sensor transform is a parameter and not a literal, is compiled once. Since the scene is
loaded for no particular camera, each wall is two one-sided emitting faces, back to back
(:func:`~vtcsuite.scenes.world.wall_frame`: the front face, seen from the right of ``start -> end``, and the
back face with ``e_x`` reversed), each moved :data:`FACE_GAP_MM` / 2 toward the side that sees it so that a
ray meets the face turned to it first; a face seen from behind emits nothing. Both faces share one bitmap.
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.scenes.geometry import TO_MITSUBA, Plate
from vtcsuite.scenes.textures import load_texture_image, texture_layout
from vtcsuite.scenes.world import camera_axes, view_plates, wall_frame

from .mitsuba_renderer import choose_variant, set_variant, tiled_bitmap
from .plates_mitsuba import build_plates_scene

__all__ = ["FACE_GAP_MM", "FixationRenderer", "wall_faces"]

MM = 1e-3  # metres per millimetre
#: Separation of a wall's two faces (mm): far below a pixel footprint at any range, far above float32's
#: resolution of Mitsuba's coordinates (metres) at the ranges of a world.
FACE_GAP_MM = 0.05
#: The fixed frame the loaded scene is built in: the camera at the plan origin looking along +X.
_REF_EYE_XY, _REF_LOOK_XY = (0.0, 0.0), (1.0, 0.0)


def wall_faces(world) -> list:
    """Both faces of every wall as plates in the reference camera frame (eye at the plan origin, at eye
    height, looking along ``+X``): ``[front_0, back_0, front_1, back_1, ...]``, each moved
    ``FACE_GAP_MM / 2`` toward the side that sees it (against its normal)."""
    A = camera_axes(_REF_EYE_XY, _REF_LOOK_XY)
    eye = np.array([_REF_EYE_XY[0], _REF_EYE_XY[1], float(world.observer.eye_height_mm)])
    out = []
    for i, w in enumerate(world.walls):
        c, ex, ey, n = wall_frame(world, i)
        a, b = world.segments[i]
        half = (0.5 * math.hypot(b[0] - a[0], b[1] - a[1]), 0.5 * float(w.height_mm))
        for face, sign in (("front", 1.0), ("back", -1.0)):
            exf, nf = sign * ex, sign * n
            centre = c - 0.5 * FACE_GAP_MM * nf
            R = np.stack([A @ exf, A @ ey, A @ nf], axis=1)
            out.append(Plate(f"{w.name}.{face}", w.texture, tuple(float(v) for v in A @ (centre - eye)),
                             tuple(tuple(float(x) for x in row) for row in R), half, world.texel_mm(i),
                             world.wall_tiling(i), tuple(float(v) for v in w.offset_mm)))
    return out


def _contrast_bitmap(mi, plate, contrast: float) -> dict:
    """The plate's radiance bitmap with contrast ``c``: ``L' = m + c (L - m)``, ``m`` the source image's mean."""
    layout = texture_layout(load_texture_image(plate.texture), plate.tiling)
    m = float(np.mean(load_texture_image(plate.texture), dtype=np.float64))
    tile = (m + float(contrast) * (layout.tile.astype(np.float64) - m)).astype(np.float32)
    return tiled_bitmap(mi, tile, plate.half_size_mm, float(plate.texel_mm), centre_texel=layout.centre_texel,
                        offset_mm=tuple(float(v) for v in plate.offset_mm), wrap=layout.wrap)


class FixationRenderer:
    """Renders fixation views of ``world``: ``FixationRenderer(world).render(eye_xy_mm, look_at_xy_mm, seed=s)``.

    Parameters
    ----------
    world : WorldSpec
        The world (:func:`~vtcsuite.scenes.world.load_world_spec`).
    variant : str, optional
        Mitsuba variant; default ``render.variant`` of the spec (``"auto"``: the best that works here).
    mode : ``"move"`` or ``"reload"``
        ``"move"`` (default): load the scene once and move the sensor per view; ``"reload"``: build and load the
        scene of :func:`~vtcsuite.scenes.world.view_plates` for every view (slower; for comparison).
    threads : int or None
        Dr.Jit threads for each render (the previous count is restored after it). 1 (default): every view is
        bit-identical run to run. With more threads the LLVM backend's film accumulation order varies: two
        runs of the same 12 steps of ``world_obstacle`` at 64 x 48 px on 2 threads gave IQMs up to 1.6e-8 apart
        (relative) from the first step on, enough to flip a closed-loop decision later; on 1 thread they were
        identical, in one process and across processes. ``None``: leave Dr.Jit's setting alone.
    """

    def __init__(self, world, *, variant=None, mode: str = "move", threads: int | None = 1):
        if mode not in ("move", "reload"):
            raise ValueError(f"mode must be 'move' or 'reload', got {mode!r}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads must be None or an integer >= 1, got {threads!r}")
        self.threads = threads
        self.world = world
        self.mode = mode
        self.variant = choose_variant(variant or world.render.variant)
        self._mi = set_variant(self.variant)
        self._scene = self._params = None
        self.views = 0

    # -- scene --------------------------------------------------------------------------------------------------
    def _scene_dict(self, plates, contrasts, *, seed: int) -> dict:
        w = self.world
        d = build_plates_scene(plates, width_px=w.width_px, height_px=w.height_px, f_px=w.focal_length_px,
                               aperture_radius_mm=w.aperture_radius_mm, focus_distance_mm=w.focus_distance_mm,
                               spp=int(w.render.spp), seed=int(seed), variant=self.variant,
                               sampler=w.render.sampler)
        for k, (plate, c) in enumerate(zip(plates, contrasts)):
            if c != 1.0:
                d[f"plate_{k:03d}"]["emitter"]["radiance"] = _contrast_bitmap(self._mi, plate, c)
        d["sensor"]["far_clip"] = max(d["sensor"]["far_clip"], 4.0 * float(w.fixations.max_range_mm) * MM)
        return d

    def _load_once(self):
        mi, w = self._mi, self.world
        faces = wall_faces(w)
        contrasts = [float(wall.contrast) for wall in w.walls for _ in (0, 1)]
        d = self._scene_dict(faces, contrasts, seed=int(w.render.seed))
        # both faces of a wall share one bitmap: declared once at the top level, referenced by id
        for i in range(len(w.walls)):
            front, back = f"plate_{2 * i:03d}", f"plate_{2 * i + 1:03d}"
            d[f"radiance_{i:03d}"] = d[front]["emitter"]["radiance"]
            d[front]["emitter"]["radiance"] = d[back]["emitter"]["radiance"] = {"type": "ref",
                                                                                 "id": f"radiance_{i:03d}"}
        self._scene = mi.load_dict(d)
        self._params = mi.traverse(self._scene)

    def sensor_to_world(self, eye_xy_mm, look_at_xy_mm):
        """The sensor's ``to_world`` in the loaded scene's frame (Mitsuba world, metres): origin at the eye,
        looking horizontally at the look-at point, up = world ``+Z``."""
        mi = self._mi
        A0 = camera_axes(_REF_EYE_XY, _REF_LOOK_XY)
        M = TO_MITSUBA @ A0
        eye = np.array([float(eye_xy_mm[0]) - _REF_EYE_XY[0], float(eye_xy_mm[1]) - _REF_EYE_XY[1], 0.0])
        fwd = camera_axes(eye_xy_mm, look_at_xy_mm)[2]
        o = M @ eye * MM
        return mi.ScalarTransform4f().look_at(origin=[float(v) for v in o], target=[float(v) for v in o + M @ fwd],
                                               up=[float(v) for v in M @ np.array([0.0, 0.0, 1.0])])

    # -- rendering ----------------------------------------------------------------------------------------------
    def render_halves(self, eye_xy_mm, look_at_xy_mm, *, seed: int):
        """Two half-budget views ``(A, B)`` of ONE exposure (float32 ``(H, W)``, ``render.spp // 2`` samples per
        pixel each, at least 1): independent Monte Carlo (sampler seeds: the first 32-bit word of
        ``numpy.random.SeedSequence([seed, k])`` for k = 0, 1), the same
        sensor noise (``default_rng([seed, 0])``, added to both). ``(A + B) / 2`` is the full-budget view and
        ``2 IQM((A+B)/2) - (IQM(A) + IQM(B)) / 2`` the debiased IQM (:func:`vtcsuite.analysis.pipeline.debiased_iqm`):
        it cancels the IQM's 1/spp inflation by the renderer's Monte Carlo noise, an artefact of rendering, and
        keeps that of the sensor noise, which a real camera's single exposure has too."""
        spp = max(1, int(self.world.render.spp) // 2)
        return tuple(self._render(eye_xy_mm, look_at_xy_mm, spp=spp, noise_seed=[int(seed), 0],
                                  seed=int(np.random.SeedSequence([int(seed), k]).generate_state(1, np.uint32)[0]))
                     for k in (0, 1))

    def render(self, eye_xy_mm, look_at_xy_mm, *, seed: int) -> np.ndarray:
        """The thin-lens view from ``eye_xy_mm`` (plan, mm) looking horizontally at ``look_at_xy_mm``:
        float32 ``(H, W)`` luminance, ``render.spp`` samples per pixel, sampler seed ``seed``, plus
        ``render.noise_std`` Gaussian noise drawn from ``numpy.random.default_rng(seed)``. Deterministic for a
        seed."""
        return self._render(eye_xy_mm, look_at_xy_mm, seed=int(seed), spp=int(self.world.render.spp),
                            noise_seed=int(seed))

    def _render_scene(self, scene, *, seed: int, spp: int) -> np.ndarray:
        import drjit as dr

        before = dr.thread_count()
        if self.threads is not None and before != self.threads:
            dr.set_thread_count(self.threads)
        try:
            return np.array(self._mi.render(scene, seed=seed, spp=spp), dtype=np.float32)
        finally:
            if dr.thread_count() != before:
                dr.set_thread_count(before)

    def _render(self, eye_xy_mm, look_at_xy_mm, *, seed: int, spp: int, noise_seed) -> np.ndarray:
        mi, w = self._mi, self.world
        if self.mode == "reload":
            plates = view_plates(w, eye_xy_mm, look_at_xy_mm)
            scene = mi.load_dict(self._scene_dict(plates, [float(wall.contrast) for wall in w.walls], seed=seed))
        else:
            if self._scene is None:
                self._load_once()
            self._params["sensor.to_world"] = self.sensor_to_world(eye_xy_mm, look_at_xy_mm)
            self._params.update()
            scene = self._scene
        img = self._render_scene(scene, seed=seed, spp=spp)
        if img.ndim == 3:
            img = img[..., 0]
        self.views += 1
        sd = float(w.render.noise_std)
        if sd > 0:
            img = (img + sd * np.random.default_rng(noise_seed).standard_normal(img.shape)).astype(np.float32)
        return img
