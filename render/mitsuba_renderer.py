"""Mitsuba 3 renderer: a textured rectangle seen through the ``thinlens`` sensor.

Scene (metres, as Mitsuba expects; the spec is in millimetres):

- sensor ``thinlens`` at the origin looking along +z (up +y), horizontal field of view
  ``fov_x_deg``, ``aperture_radius`` = a, ``focus_distance`` = R0, ``hdrfilm`` with the spec's
  pixel filter (``box``: each pixel integrates over its square);
- a ``rectangle`` of side ``size_mm`` centred on the optical axis at distance R, facing the
  camera, optionally slanted about its own x and y axes;
- ``emissive`` illumination: the rectangle is an ``area`` emitter whose radiance is the texture
  (``path`` integrator, ``max_depth = 1``: only the aperture and pixel positions are sampled);
  ``diffuse``: the texture is the albedo of a diffuse rectangle under a ``constant`` environment of
  radiance 1 (``path``, ``max_depth = 2``), which adds light-transport noise.

The texture covers the plane as the spec's ``target.tiling`` says, with the spec's physical texel
size; the plane's centre sees the centre of the source image moved by ``target.offset_mm``, and
image row 0 / column 0 see the image's row 0 / column 0 side (the same mapping as
:mod:`vtcsuite.render.reference`).

Variant choice (:func:`choose_variant`): ``cuda_ad_rgb`` when a GPU works, else ``llvm_ad_rgb``
when it works, else ``scalar_rgb`` with a warning. "Works" is decided by rendering a tiny scene in
a *subprocess*: with LLVM 14/15, Dr.Jit's LLVM backend aborts the whole process (SIGABRT), which
no ``try`` can catch.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import warnings

import numpy as np

from vtcsuite.scenes.textures import texture_layout

__all__ = ["choose_variant", "probe_variant", "set_variant", "tiled_bitmap", "build_scene", "render_mitsuba", "render_mitsuba_seeds", "mitsuba_version"]

_PROBE = r"""
import sys, mitsuba as mi
mi.set_variant(sys.argv[1])
scene = mi.load_dict({'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 1},
    'sensor': {'type': 'thinlens', 'aperture_radius': 0.001, 'focus_distance': 1.0,
               'film': {'type': 'hdrfilm', 'width': 8, 'height': 8},
               'sampler': {'type': 'independent', 'sample_count': 4}},
    'r': {'type': 'rectangle', 'emitter': {'type': 'area', 'radiance': 1.0},
          'to_world': mi.ScalarTransform4f().translate([0, 0, 2]).rotate([0, 1, 0], 180)}})
import numpy as np
img = np.array(mi.render(scene))
assert img.max() > 0.5, img.max()
print('ok')
"""


@functools.lru_cache(maxsize=None)
def probe_variant(variant: str, timeout_s: float = 120.0) -> tuple[bool, str]:
    """Render a tiny scene with ``variant`` in a subprocess. Returns ``(works, reason)``."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE, variant], capture_output=True, text=True,
                           timeout=timeout_s, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {timeout_s:.0f} s"
    if r.returncode == 0 and r.stdout.strip().endswith("ok"):
        return True, "ok"
    tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [""]
    how = f"killed by signal {-r.returncode}" if r.returncode < 0 else f"exit {r.returncode}"
    return False, f"{how}: {tail[0][:200]}"


@functools.lru_cache(maxsize=None)
def choose_variant(requested: str = "auto") -> str:
    """The Mitsuba variant to use: ``requested`` if not ``"auto"`` (checked), else the best that works."""
    import mitsuba as mi

    available = set(mi.variants())
    if requested != "auto":
        if requested not in available:
            raise ValueError(f"render.variant = {requested!r} is not in this Mitsuba build ({sorted(available)})")
        ok, why = probe_variant(requested)
        if not ok:
            raise ValueError(f"render.variant = {requested!r} does not work on this machine ({why})")
        return requested
    for v in ("cuda_ad_rgb", "llvm_ad_rgb"):
        if v in available:
            ok, why = probe_variant(v)
            if ok:
                return v
            if v == "llvm_ad_rgb":
                warnings.warn(f"Mitsuba variant llvm_ad_rgb does not work here ({why}); falling back to "
                              "scalar_rgb (about 4x slower). Install an LLVM >= 16 (Debian: libllvm19).",
                              RuntimeWarning, stacklevel=2)
    return "scalar_rgb"


def mitsuba_version() -> str:
    import mitsuba as mi

    return mi.__version__


def set_variant(variant: str):
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
        # Mitsuba's warnings (e.g. "sample count rounded up") go to the terminal unformatted; the
        # count actually used is recorded in every frame header instead.
        mi.set_log_level(mi.LogLevel.Error)
    return mi


def tiled_bitmap(mi, texture: np.ndarray, half_mm, texel_mm: float, *, centre_texel=None,
                 offset_mm=(0.0, 0.0), wrap: str = "repeat") -> dict:
    """A ``bitmap`` texture repeating tile ``texture`` over a rectangle of half-side ``half_mm`` with
    texels of ``texel_mm``.

    ``half_mm``: one half side (a square) or ``(hx, hy)``, the half sizes along the rectangle's
    local ``x`` (the tile's columns) and ``y`` (its flipped rows). ``texture``: ``(rows, cols)``
    (one channel) or ``(rows, cols, channels)``. The rectangle's centre sees the tile point
    ``centre_texel = (row, col)`` (continuous texel coordinates; default: the tile's centre) moved
    by ``offset_mm = (dx, dy)`` (mm along the tile's columns and rows): the mapping of the reference
    renderers. The rows are flipped so that image row 0 sees tile row 0 with the rectangle
    orientations used here. ``wrap``: ``"repeat"`` or ``"clamp"`` (Mitsuba's ``wrap_mode``).
    """
    n_rows, n_cols = texture.shape[:2]
    hx, hy = (half_mm, half_mm) if np.ndim(half_mm) == 0 else (float(v) for v in half_mm)
    s_u = 2 * hx / (n_cols * texel_mm)
    s_v = 2 * hy / (n_rows * texel_mm)
    c_row, c_col = (0.5 * n_rows, 0.5 * n_cols) if centre_texel is None else centre_texel
    dx, dy = (float(v) for v in offset_mm)
    # u runs along the tile's columns; v along the flipped rows, so tile row r sits at v = 1 - r / n_rows
    du = (c_col + dx / texel_mm) / n_cols - 0.5
    dv = 0.5 - (c_row + dy / texel_mm) / n_rows
    data = np.flipud(texture)
    data = data[..., None] if data.ndim == 2 else data
    return {
        "type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(data, dtype=np.float32)),
        "raw": True, "filter_type": "bilinear", "wrap_mode": wrap,
        "to_uv": mi.ScalarTransform4f().translate([0.5 - 0.5 * s_u + du, 0.5 - 0.5 * s_v + dv, 0])
        @ mi.ScalarTransform4f().scale([s_u, s_v, 1]),
    }


def build_scene(spec, texture: np.ndarray, R_mm: float, *, variant: str, seed: int, spp: int | None = None,
                radiance_scale: float | None = None, tiling: str | None = None, offset_mm=None) -> dict:
    """The Mitsuba scene dict of one frame (source image ``texture`` at distance ``R_mm``).

    ``tiling`` (default: the spec's ``target.tiling``, else ``"repeat"``) and ``offset_mm`` (default:
    the spec's ``target.offset_mm``) place the image as :func:`vtcsuite.render.reference.render_reference`
    does (:func:`vtcsuite.scenes.textures.texture_layout`).
    """
    mi = set_variant(variant)
    cam, tgt, ren = spec.camera, spec.target, spec.render
    spp = int(ren.spp if spp is None else spp)
    mm = 1e-3
    half_mm = 0.5 * spec.size_mm
    scale = float(tgt.radiance if radiance_scale is None else radiance_scale)
    layout = texture_layout(texture, tiling or tgt.tiling or "repeat")
    offset = tgt.offset_mm if offset_mm is None else offset_mm
    if not all(np.isfinite(np.asarray(offset, dtype=np.float64))):
        raise ValueError(f"offset_mm must be finite, got {list(offset)!r}")
    bitmap = tiled_bitmap(mi, layout.tile * np.float32(scale), half_mm, spec.texel["texel_mm"],
                          centre_texel=layout.centre_texel, offset_mm=offset, wrap=layout.wrap)
    ax, ay = tgt.slant_deg
    to_world = (mi.ScalarTransform4f().translate([0, 0, R_mm * mm])
                @ mi.ScalarTransform4f().rotate([1, 0, 0], ax)
                @ mi.ScalarTransform4f().rotate([0, 1, 0], ay)
                @ mi.ScalarTransform4f().scale([half_mm * mm, half_mm * mm, 1])
                @ mi.ScalarTransform4f().rotate([0, 1, 0], 180))
    plane = {"type": "rectangle", "to_world": to_world}
    if tgt.illumination == "emissive":
        plane["emitter"] = {"type": "area", "radiance": bitmap}
        plane["bsdf"] = {"type": "diffuse", "reflectance": 0.0}
        integrator = {"type": "path", "max_depth": 1}
        extra = {}
    else:
        plane["bsdf"] = {"type": "diffuse", "reflectance": bitmap}
        integrator = {"type": "path", "max_depth": 2}
        extra = {"env": {"type": "constant", "radiance": 1.0}}
    rfilter = {"type": "box"} if cam.pixel_filter == "box" else {"type": "gaussian"}
    sensor = {
        "type": "thinlens",
        "fov": spec.fov_x_deg, "fov_axis": "x",
        "aperture_radius": spec.aperture_radius_mm * mm,
        "focus_distance": spec.focus_distance_mm * mm,
        "near_clip": 1e-3, "far_clip": 100.0,
        "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": spec.width_px, "height": spec.height_px, "rfilter": rfilter,
                 "pixel_format": "luminance", "component_format": "float32"},
        "sampler": {"type": ren.sampler, "sample_count": spp, "seed": int(seed)},
    }
    return {"type": "scene", "integrator": integrator, "sensor": sensor, "plane": plane, **extra}


def render_mitsuba(spec, texture: np.ndarray, R_mm: float, *, seed: int, variant: str | None = None,
                   spp: int | None = None, radiance_scale: float | None = None, return_info: bool = False,
                   tiling: str | None = None, offset_mm=None):
    """Render one frame; returns the luminance as a float32 ``(height, width)`` array.

    With ``return_info``, returns ``(image, info)`` where ``info["spp"]`` is the sample count the
    sampler actually used (``multijitter`` rounds some counts up, e.g. 512 -> 528).
    """
    imgs, info = render_mitsuba_seeds(spec, texture, R_mm, seeds=[seed], variant=variant, spp=spp,
                                      radiance_scale=radiance_scale, tiling=tiling, offset_mm=offset_mm)
    return (imgs[0], info) if return_info else imgs[0]


def render_mitsuba_seeds(spec, texture: np.ndarray, R_mm: float, *, seeds, variant: str | None = None,
                         spp: int | None = None, radiance_scale: float | None = None, tiling: str | None = None,
                         offset_mm=None):
    """Render the same frame once per seed from one loaded scene; returns ``(images, info)``.

    Loading a scene gives its ray-tracing kernel a new identity, so the first render of each
    loaded scene compiles (about 0.3 s here); further renders of the same scene with other seeds
    reuse the kernel. Independent half-budget images therefore cost one compilation, not two.
    """
    variant = variant or choose_variant(spec.render.variant)
    mi = set_variant(variant)
    scene = mi.load_dict(build_scene(spec, texture, R_mm, variant=variant, seed=int(seeds[0]), spp=spp,
                                     radiance_scale=radiance_scale, tiling=tiling, offset_mm=offset_mm))
    out = []
    for seed in seeds:
        img = np.array(mi.render(scene, seed=int(seed)), dtype=np.float32)
        out.append(img[..., 0] if img.ndim == 3 else img)
    return out, {"spp": int(scene.sensors()[0].sampler().sample_count())}
