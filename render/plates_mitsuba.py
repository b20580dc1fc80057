"""Mitsuba 3 renderer of multi-plate scenes: textured emissive rectangles seen through a ``thinlens``
sensor (or a ``perspective`` one: the all-in-focus image).

Frame. The plates are given in the OpenCV camera frame of :mod:`vtcsuite.scenes.geometry` (mm:
``x`` right, ``y`` down, ``z`` forward); Mitsuba's world is that frame turned 180 deg about ``z``
(:data:`~vtcsuite.scenes.geometry.TO_MITSUBA`), in metres. The sensor sits at the origin looking
along ``+z`` with up ``+y``; the camera's advance ``camera_z_mm`` moves every plate nearer by that
much (:meth:`~vtcsuite.scenes.geometry.Plate.centre_at`).

Plates. Each :class:`~vtcsuite.scenes.geometry.Plate` becomes a ``rectangle`` whose local axes are
``(hx e_x, -hy e_y, -n)`` (turned into Mitsuba's world): local ``x`` (texture ``u``) along the
plate's ``e_x``, local ``y`` (texture ``v``) against its ``e_y``, and the emitting face toward the
camera. It is an ``area`` emitter whose radiance is the plate's texture (``path`` integrator,
``max_depth = 1``, as :func:`vtcsuite.render.mitsuba_renderer.build_scene` does): only pixel and
aperture positions are sampled, and the first plate a ray meets gives the pixel its radiance. The
texture is laid as the reference renderers lay it (:func:`vtcsuite.scenes.textures.texture_layout`,
:func:`vtcsuite.render.mitsuba_renderer.tiled_bitmap`): texels of ``texel_mm``, the plate's centre
sees the source image's centre moved by ``offset_mm``, texture row 0 toward the plate's ``-e_y``
side and column 0 toward ``-e_x`` (a fronto plate shows the picture upright).

Film. ``hdrfilm`` with a ``box`` pixel filter (each pixel integrates over its square),
``luminance`` (``rgb=False``: the texture's luminance, :func:`~vtcsuite.scenes.textures.load_texture_image`)
or ``rgb`` (``rgb=True``: :func:`~vtcsuite.scenes.textures.load_texture_rgb`, a raw 3-channel
bitmap). Field of view from the focal length in pixels: ``fov_x = 2 atan(W / (2 f_px))``.
"""

from __future__ import annotations

import math

import numpy as np

from vtcsuite.scenes.geometry import TO_MITSUBA
from vtcsuite.scenes.textures import load_texture_image, load_texture_rgb, texture_layout

from .mitsuba_renderer import choose_variant, set_variant, tiled_bitmap

__all__ = ["build_plates_scene", "plate_bitmap", "plate_shape_ids", "plate_to_world", "render_plates"]

MM = 1e-3  # metres per millimetre


def plate_to_world(mi, plate, camera_z_mm: float = 0.0):
    """The ``to_world`` transform of ``plate``'s Mitsuba ``rectangle`` (metres, Mitsuba's world).

    Columns: ``M hx e_x``, ``M (-hy e_y)``, ``M (-n)`` and the translation ``M c`` (``M`` =
    :data:`~vtcsuite.scenes.geometry.TO_MITSUBA`, ``c`` the centre after the camera's advance).
    """
    R = plate.R
    hx, hy = (float(v) for v in plate.half_size_mm)
    m = np.eye(4)
    m[:3, 0] = TO_MITSUBA @ (hx * MM * R[:, 0])
    m[:3, 1] = TO_MITSUBA @ (-hy * MM * R[:, 1])
    m[:3, 2] = TO_MITSUBA @ (-R[:, 2])
    m[:3, 3] = TO_MITSUBA @ (MM * plate.centre_at(camera_z_mm))
    return mi.ScalarTransform4f(m)


def plate_bitmap(mi, plate, *, rgb: bool = False, radiance: float = 1.0) -> dict:
    """The ``bitmap`` radiance of ``plate``: its texture (luminance, or RGB with ``rgb``) times
    ``radiance``, laid over the plate with its ``texel_mm``, ``tiling`` and ``offset_mm``.

    ``ValueError`` naming the plate for a non-finite ``offset_mm`` or a ``texel_mm`` that is not > 0.
    """
    texel = float(plate.texel_mm)
    if not (math.isfinite(texel) and texel > 0):
        raise ValueError(f"plate {plate.name!r}: texel_mm must be > 0, got {plate.texel_mm!r}")
    offset = tuple(float(v) for v in plate.offset_mm)
    if not all(math.isfinite(v) for v in offset):
        raise ValueError(f"plate {plate.name!r}: offset_mm must be finite, got {list(plate.offset_mm)!r}")
    scale = np.float32(radiance)
    if rgb:
        img = load_texture_rgb(plate.texture)
        layouts = [texture_layout(img[..., ch], plate.tiling) for ch in range(3)]
        tile = np.stack([lay.tile for lay in layouts], axis=-1) * scale
        layout = layouts[0]
    else:
        layout = texture_layout(load_texture_image(plate.texture), plate.tiling)
        tile = layout.tile * scale
    return tiled_bitmap(mi, tile, plate.half_size_mm, texel, centre_texel=layout.centre_texel,
                        offset_mm=offset, wrap=layout.wrap)


def _check_camera(width_px, height_px, f_px, aperture_radius_mm, focus_distance_mm, pinhole):
    if int(width_px) < 1 or int(height_px) < 1:
        raise ValueError(f"width_px and height_px must be >= 1, got {width_px!r} x {height_px!r}")
    if not (math.isfinite(float(f_px)) and float(f_px) > 0):
        raise ValueError(f"f_px must be > 0, got {f_px!r}")
    if not pinhole:
        if not (math.isfinite(float(aperture_radius_mm)) and float(aperture_radius_mm) > 0):
            raise ValueError(f"aperture_radius_mm must be > 0 for the thin lens, got {aperture_radius_mm!r}")
        if not (math.isfinite(float(focus_distance_mm)) and float(focus_distance_mm) > 0):
            raise ValueError(f"focus_distance_mm must be > 0, got {focus_distance_mm!r}")


def build_plates_scene(plates, *, width_px: int, height_px: int, f_px: float, aperture_radius_mm: float,
                       focus_distance_mm: float, camera_z_mm: float = 0.0, spp: int, seed: int, variant: str,
                       rgb: bool = False, sampler: str = "multijitter", pinhole: bool = False,
                       radiance: float = 1.0) -> dict:
    """The Mitsuba scene dict of one frame of ``plates`` (see the module docstring).

    Parameters
    ----------
    plates : sequence of :class:`~vtcsuite.scenes.geometry.Plate`
        Camera-frame plates (mm); the scene's shapes are named ``plate_000``, ``plate_001``, ... in
        this order (:func:`plate_shape_ids`).
    width_px, height_px : int
        Film size, px.
    f_px : float
        Focal length in pixels; the horizontal field of view is ``2 atan(W / (2 f_px))``.
    aperture_radius_mm, focus_distance_mm : float
        Thin-lens aperture radius ``a`` and focus distance ``R0``, mm (unused with ``pinhole``).
    camera_z_mm : float
        The camera's advance along its optical axis, mm: every plate's depth falls by it.
    spp, seed : int
        Samples per pixel and the sampler's seed.
    variant : str
        Mitsuba variant (set here).
    rgb : bool
        ``rgb`` film and RGB textures instead of the ``luminance`` film.
    sampler : str
        Mitsuba sampler plugin.
    pinhole : bool
        ``perspective`` sensor (the all-in-focus image) instead of ``thinlens``.
    radiance : float
        Scale of every texture's radiance.

    Warnings
    --------
    The plates are in millimetres, the returned scene in metres.
    """
    _check_camera(width_px, height_px, f_px, aperture_radius_mm, focus_distance_mm, pinhole)
    if not plates:
        raise ValueError("plates: need at least one plate, got none")
    mi = set_variant(variant)
    W, H = int(width_px), int(height_px)
    fov_x_deg = math.degrees(2.0 * math.atan(W / (2.0 * float(f_px))))
    far_m = 0.0
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": 1}}
    for k, plate in enumerate(plates):
        corners = np.asarray([plate.centre_at(camera_z_mm) + sx * float(plate.half_size_mm[0]) * plate.R[:, 0]
                              + sy * float(plate.half_size_mm[1]) * plate.R[:, 1]
                              for sx in (-1, 1) for sy in (-1, 1)])
        far_m = max(far_m, float(np.linalg.norm(corners, axis=1).max()) * MM)
        scene[f"plate_{k:03d}"] = {
            "type": "rectangle", "to_world": plate_to_world(mi, plate, camera_z_mm),
            "emitter": {"type": "area", "radiance": plate_bitmap(mi, plate, rgb=rgb, radiance=radiance)},
            "bsdf": {"type": "diffuse", "reflectance": 0.0},
        }
    sensor = {
        "type": "perspective" if pinhole else "thinlens",
        "fov": fov_x_deg, "fov_axis": "x",
        "near_clip": 1e-4, "far_clip": max(100.0, 2.0 * far_m),
        "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"},
                 "pixel_format": "rgb" if rgb else "luminance", "component_format": "float32"},
        "sampler": {"type": sampler, "sample_count": int(spp), "seed": int(seed)},
    }
    if not pinhole:
        sensor["aperture_radius"] = float(aperture_radius_mm) * MM
        sensor["focus_distance"] = float(focus_distance_mm) * MM
    scene["sensor"] = sensor
    return scene


def plate_shape_ids(n_plates: int) -> list:
    """The Mitsuba shape ids :func:`build_plates_scene` gives ``n_plates`` plates, in order."""
    return [f"plate_{k:03d}" for k in range(int(n_plates))]


def render_plates(plates, *, width_px: int, height_px: int, f_px: float, aperture_radius_mm: float = 0.0,
                  focus_distance_mm: float = 0.0, camera_z_mm: float = 0.0, spp: int, seeds,
                  variant: str | None = None, rgb: bool = False, sampler: str = "multijitter",
                  pinhole: bool = False, radiance: float = 1.0):
    """Render ``plates`` once per seed from one loaded scene; returns ``(images, info)``.

    ``images``: float32 ``(H, W)`` luminance (or ``(H, W, 3)`` with ``rgb``), one per seed;
    ``info["spp"]``: the sample count the sampler actually used (``multijitter`` rounds some counts
    up), ``info["variant"]``: the Mitsuba variant. ``variant``: ``None`` or ``"auto"`` picks one
    (:func:`~vtcsuite.render.mitsuba_renderer.choose_variant`). One scene is loaded and rendered
    with each seed, so its kernel compiles once (see
    :func:`~vtcsuite.render.mitsuba_renderer.render_mitsuba_seeds`). Other parameters as
    :func:`build_plates_scene`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds: need at least one seed, got none")
    variant = choose_variant(variant or "auto")
    mi = set_variant(variant)
    scene = mi.load_dict(build_plates_scene(
        plates, width_px=width_px, height_px=height_px, f_px=f_px, aperture_radius_mm=aperture_radius_mm,
        focus_distance_mm=focus_distance_mm, camera_z_mm=camera_z_mm, spp=spp, seed=seeds[0], variant=variant,
        rgb=rgb, sampler=sampler, pinhole=pinhole, radiance=radiance))
    out = []
    for seed in seeds:
        img = np.array(mi.render(scene, seed=seed), dtype=np.float32)
        if not rgb and img.ndim == 3:
            img = img[..., 0]
        out.append(img)
    return out, {"spp": int(scene.sensors()[0].sampler().sample_count()), "variant": variant}
