"""Moving-camera sequences of a textured plane, written as datasets with exact ground truth.

Renderer ``reference``: exact pinhole ray-plane intersection, ``supersample``^2 stratified samples
per pixel (box filter), bilinear periodic texture lookup (as Mitsuba's ``bitmap``), optional
seeded Gaussian sensor noise. Each frame's EXR holds ``Y`` and ``ttc_true_s`` (per-pixel
``-Z/W``), and header attributes for the camera intrinsics, the plane (``Z0_mm``, ``Z_X``,
``Z_Y``), the relative motion (``U_mm_s``, ``V_mm_s``, ``W_mm_s``, ``A_rad_s``, ``B_rad_s``,
``C_rad_s``) and ``ttc_centre_s``. The manifest, atomic writes, resumption and ``verify`` work as for
the defocus datasets: one frame-job engine renders both (:mod:`vtcsuite.render.job`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

import vtcsuite
from vtcsuite.datasets import (FORMAT, SEQUENCE_FORMAT, frame_key, sequence_frame_relpath, sequence_frame_truth,
                               continued_spec)
from vtcsuite.errors import SpecError
from vtcsuite.scenes.kinds import SPEC_KINDS
from vtcsuite.scenes.sequence import parse_sequence_spec
from vtcsuite.scenes.textures import load_texture

from .job import FrameTask, check_textures, check_work_bound, frame_seed, run_frame_job
from .mitsuba_renderer import choose_variant, mitsuba_version, set_variant, tiled_bitmap

__all__ = ["render_sequence", "render_sequence_frame", "render_sequence_frame_mitsuba"]


def _bilinear_periodic(tex, rows, cols):
    """Bilinear look-up of ``tex`` at continuous ``(rows, cols)`` (texels), periodic in both axes.

    Texel ``(i, j)`` is centred at ``(i + 0.5, j + 0.5)`` (the half-texel convention of Mitsuba's
    ``bitmap``), hence the shift by half a texel into ``scipy.ndimage.map_coordinates``, whose
    samples sit at integer coordinates; ``mode="grid-wrap"`` makes the texture repeat with period
    ``tex.shape`` (coordinates below 0 or beyond the size wrap around).
    """
    return ndimage.map_coordinates(tex, [np.asarray(rows) - 0.5, np.asarray(cols) - 0.5], order=1,
                                   mode="grid-wrap")


def render_sequence_frame(spec, index, *, texture=None, pose=None, truth=None):
    """``(Y, ttc_true_s)`` float32 images of frame ``index`` (reference renderer)."""
    K = spec.intrinsics
    W, H = spec.width_px, spec.height_px
    ss = spec.render.supersample
    O, M = pose if pose is not None else spec.poses()[index]
    gt = truth if truth is not None else spec.ground_truth()[index]
    tex = load_texture(spec.target.texture) if texture is None else texture
    texel = float(spec.target.texel_mm)
    sub = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(H)[:, None] + sub[None, :]).ravel()
    xs = (np.arange(W)[:, None] + sub[None, :]).ravel()
    X, Y = np.meshgrid((xs - K.xc) / K.fx, (ys - K.yc) / K.fy)  # ray directions (x~, y~, 1)
    n = M[:, 2]
    denom = n[0] * X + n[1] * Y + n[2]
    s = (n @ O) / denom  # ray parameter = camera-space depth Z
    if np.any(~(s > 0)):
        raise ValueError(f"frame {index}: the plane does not fill the view in front of the camera "
                         f"(Z0 = {gt['Z0_mm']:.1f} mm, slant {spec.target.slant_deg})")
    P = np.stack([X * s, Y * s, s], axis=-1) - O
    q = P @ M  # plane-local coordinates (mm): columns 0, 1
    n0, n1 = tex.shape
    img = _bilinear_periodic(np.asarray(tex, float), q[..., 1] / texel + 0.5 * n0, q[..., 0] / texel + 0.5 * n1)
    Y_img = img.reshape(H, ss, W, ss).mean(axis=(1, 3))
    return _finish(spec, index, Y_img, O, M, gt)


def _ttc_map(spec, O, M, W_mm_s):
    """Per-pixel true TTC ``-Z/W`` at pixel centres, from the plane through ``O`` with axes ``M``."""
    K = spec.intrinsics
    n = M[:, 2]
    Z = (n @ O) / (n[0] * (np.arange(spec.width_px)[None, :] + 0.5 - K.xc) / K.fx
                   + n[1] * (np.arange(spec.height_px)[:, None] + 0.5 - K.yc) / K.fy + n[2])
    with np.errstate(divide="ignore"):
        return np.where(W_mm_s != 0, -Z / W_mm_s, np.inf)


def _finish(spec, index, Y_img, O, M, gt):
    noise = float(spec.render.noise_std)
    if noise > 0:
        rng = np.random.default_rng([int(spec.render.seed), int(index)])
        Y_img = Y_img + noise * rng.standard_normal(Y_img.shape)
    return np.asarray(Y_img, np.float32), _ttc_map(spec, O, M, gt["W_mm_s"]).astype(np.float32)


def mitsuba_sequence_scene(spec, texture, O, M, *, variant, seed):
    """Mitsuba scene dict of one sequence frame: ``perspective`` (pinhole) or ``thinlens`` sensor at
    the origin (image x along +X, image y along +Y, i.e. ``up = -Y``), and the textured plane as an
    emissive rectangle through ``O`` with axes ``M`` facing the camera (metres)."""

    mi = set_variant(variant)
    c, K = spec.camera, spec.intrinsics
    mm = 1e-3
    half = 4.0 * max(1.0, float(np.linalg.norm(O)))  # plane half-size (mm): covers the view
    bitmap = tiled_bitmap(mi, texture, half, float(spec.target.texel_mm))
    # local (x, y, z) -> plane axes (M0 h, -M1 h, -M2): right-handed, normal towards the camera
    A = np.column_stack([M[:, 0] * half * mm, -M[:, 1] * half * mm, -M[:, 2]])
    T = np.eye(4)
    T[:3, :3] = A
    T[:3, 3] = O * mm
    sensor = {"type": "perspective" if c.model == "pinhole" else "thinlens",
              "fov": float(np.degrees(2 * np.arctan(0.5 * spec.width_px / K.fx))), "fov_axis": "x",
              "near_clip": 1e-3, "far_clip": 1e3,
              "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, -1, 0]),
              "film": {"type": "hdrfilm", "width": spec.width_px, "height": spec.height_px, "rfilter": {"type": "box"},
                       "pixel_format": "luminance", "component_format": "float32"},
              "sampler": {"type": "multijitter", "sample_count": int(spec.render.spp), "seed": int(seed)}}
    if c.model == "thinlens":
        sensor["aperture_radius"] = float(c.aperture_radius_mm) * mm
        sensor["focus_distance"] = float(c.focus_distance_mm) * mm
    return {"type": "scene", "integrator": {"type": "path", "max_depth": 1}, "sensor": sensor,
            "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f(T.tolist()),
                      "emitter": {"type": "area", "radiance": bitmap}, "bsdf": {"type": "diffuse", "reflectance": 0.0}}}


def render_sequence_frame_mitsuba(spec, index, *, variant=None, texture=None, pose=None, truth=None):
    """``(Y, ttc_true_s)`` of frame ``index`` rendered by Mitsuba (pinhole or thin lens)."""

    variant = variant or choose_variant(spec.render.variant)
    mi = set_variant(variant)
    O, M = pose if pose is not None else spec.poses()[index]
    gt = truth if truth is not None else spec.ground_truth()[index]
    tex = load_texture(spec.target.texture) if texture is None else texture
    seed = frame_seed(spec.render.seed, spec.name, index)
    scene = mi.load_dict(mitsuba_sequence_scene(spec, np.asarray(tex), O, M, variant=variant, seed=seed))
    img = np.array(mi.render(scene, seed=seed), dtype=np.float32)
    return _finish(spec, index, img[..., 0] if img.ndim == 3 else img, O, M, gt)


def render_sequence(spec, out_dir, *, overwrite=False, progress=True, stream=None, max_frames=None,
                    workers=None, on_frame_committed=None):
    """Render every frame of a sequence spec into ``out_dir`` with the frame-job engine
    (:func:`vtcsuite.render.job.run_frame_job`: resumable, atomic, locked); returns its summary.

    Mitsuba frames are rendered on ``workers`` single-threaded Dr.Jit processes (default: one per
    core), bit-identical for any number of workers; the reference renderer runs in this process.
    Every check of the input runs before anything is written.
    """
    spec, note = continued_spec(out_dir, spec, overwrite=overwrite)  # moved with its project: its own spec
    n = spec.motion.frames
    check_work_bound(n, spec.width_px, spec.height_px, source=spec.source, frames_field=f"motion.frames = {n}")
    try:
        spec.check_plane_in_view()  # a path that reaches the plane: refused before the first frame
    except ValueError as exc:
        raise SpecError(f"{spec.source}: {exc}") from None
    check_textures([spec.target.texture])
    use_mitsuba = spec.render.renderer == "mitsuba"
    variant = None
    K = spec.intrinsics
    if use_mitsuba:
        c = spec.camera
        if abs(c.fx_px - c.fy_px) > 1e-9 or abs(K.xc - 0.5 * spec.width_px) > 1e-9 or abs(K.yc - 0.5 * spec.height_px) > 1e-9:
            raise ValueError("render.renderer = 'mitsuba' needs square pixels (camera.fx_px == camera.fy_px) and the "
                             f"principal point at the image centre; got fx={c.fx_px}, fy={c.fy_px}, "
                             f"principal point {c.principal_point_px}")
        variant = choose_variant(spec.render.variant)
    poses, truth = spec.poses(), spec.ground_truth()
    if use_mitsuba:
        tasks = [FrameTask(k, sequence_frame_relpath(k), f"{spec.name} frame {k}",
                           (spec.data, spec.source, k, variant, poses[k], truth[k])) for k in range(n)]
        render_fn = _mitsuba_worker
    else:
        tex = load_texture(spec.target.texture)
        tasks = [FrameTask(k, sequence_frame_relpath(k), f"{spec.name} frame {k}", (k,)) for k in range(n)]

        def render_fn(k):
            Y, ttc = render_sequence_frame(spec, k, texture=tex, pose=poses[k], truth=truth[k])
            return Y, {"ttc_true_s": ttc}, _frame_attributes(spec, k, truth[k], K, None)

    return run_frame_job(
        out_dir, spec, lambda: {"format": FORMAT, "kind": "sequence", "sequence_format": SEQUENCE_FORMAT,
                                "spec": spec.data, "spec_digest": spec.digest, "spec_source": spec.source,
                                "frames": []},
        tasks, render_fn, entry_key=lambda e: frame_key(e, SPEC_KINDS["sequence"].reader_keys), overwrite=overwrite,
        progress=progress, stream=stream, workers=workers, in_process=not use_mitsuba, max_frames=max_frames,
        on_frame_committed=on_frame_committed, note=note)


def _mitsuba_worker(spec_data, source, index, variant, pose, truth):
    """Worker side of a Mitsuba sequence frame: ``(Y, {"ttc_true_s": ...}, attributes)``."""
    spec = parse_sequence_spec(spec_data, source=source)
    Y, ttc = render_sequence_frame_mitsuba(spec, index, variant=variant, pose=pose, truth=truth)
    return Y, {"ttc_true_s": ttc}, _frame_attributes(spec, index, truth, spec.intrinsics, variant)


def _frame_attributes(spec, k, g, K, variant) -> dict:
    """Header attributes of sequence frame ``k`` (ground truth ``g``): what the spec implies
    (:func:`vtcsuite.datasets.sequence_frame_truth`, which ``verify`` checks) and the renderer."""
    return {**sequence_frame_truth(spec, k, g, spec_digest=spec.digest),
            "renderer": (f"mitsuba {mitsuba_version()} {variant} {spec.camera.model}"
                         if variant else f"reference {vtcsuite.__version__} sequence"),
            "spp": int(spec.render.spp) if variant else 0}