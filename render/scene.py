"""Scene datasets (``kind = "scene"``): slanted planes, occlusion scenes and focal stacks, with their
companion channels, rendered by the frame-job engine (:func:`vtcsuite.render.job.run_frame_job`).

Each frame ``(index, slice)`` holds, as the spec's ``output.channels`` ask:

- ``Y`` (and ``R``, ``G``, ``B`` for a colour scene; ``Y`` is then the Rec. 709 luminance of the
  rendered RGB): the thin-lens image, Mitsuba (two independent half-budget renders ``Y_a``, ``Y_b``
  whose mean it is, with ``split_halves``) or the exact reference for one fronto-parallel plane;
- ``depth.Z``: the depth (mm, along the optical axis) of the first surface seen through each pixel
  centre, from the closed-form ray-plate intersection of the scene
  (:func:`vtcsuite.scenes.geometry.depth_map`; the range along the ray is ``Z |d|`` with the pixel's
  ray direction ``d`` of :func:`~vtcsuite.scenes.geometry.pixel_rays`, not stored);
- ``coc_px``: the signed blur-circle radius ``a f_px (1/R0 - 1/Z)`` of that depth (px, > 0 behind
  the focal plane);
- ``aif.Y`` (and ``aif.R``, ``aif.G``, ``aif.B``): the all-in-focus image, the same scene through a
  pinhole, noise-free for every scene (:func:`vtcsuite.render.plates_reference.reference_aif`): the
  exact box integral when every plate is fronto-parallel, else the mean of a regular ``n x n``
  sub-pixel grid per pixel, each ray's nearest plate, its bilinear texture through the plate's
  homography (header ``aif_source = "reference"``, ``aif_method`` ``"exact"`` or ``"supersampled"``,
  ``aif_supersample`` = ``n`` or 0, ``aif_spp = 0``). ``render.aif_spp`` is no longer used: the
  Mitsuba pinhole is reached only by the validation (``tests/test_scene_aif.py``,
  ``benchmarks/bench_aif.py``), which renders it through :func:`~vtcsuite.render.plates_mitsuba.render_plates`.

With ``render.spp = "auto"`` the thin-lens image is rendered in rounds until the debiased IQM of
every analysis window (the spec's ``[iqm]``) has an estimated relative bias below
``render.target_iqm_bias`` (:func:`vtcsuite.render.convergence.converge_rounds`); the header records
what a defocus frame's does (``spp`` used, ``spp_requested = "auto"``, ``iqm_bias_estimate`` of the
worst window, ``converged``, ``rounds``, ...) plus ``iqm_bias_window`` (that window's name) and
``auto_criterion = "windows"``.

The depth and CoC maps are the scene model's exact values at the pixel centres; the images
integrate over each pixel's square (box filter): at a depth edge a pixel mixes two surfaces that its
centre's depth does not describe.
"""

from __future__ import annotations

import functools
import json
import sys

import numpy as np

import vtcsuite
from vtcsuite.analysis.iqm import iqm
from vtcsuite.datasets import (FORMAT, frame_key, manifest_records, scene_frame_relpath, scene_frame_truth,
                               continued_spec)
from vtcsuite.imaging import luminance
from vtcsuite.provenance import method_id, method_record
from vtcsuite.scenes.geometry import coc_map, depth_map
from vtcsuite.scenes.kinds import SPEC_KINDS
from vtcsuite.scenes.scene import parse_scene_spec

from .convergence import auto_header, converge_rounds, round_seeds
from .job import (
    FrameTask,
    check_textures,
    check_work_bound,
    frame_seed,
    is_auto,
    renderer_method_record,
    renders_in_process,
    run_frame_job,
)
from .mitsuba_renderer import choose_variant, mitsuba_version, set_variant
from .plates_mitsuba import build_plates_scene, render_plates
from .plates_reference import reference_aif, reference_defocus_single

__all__ = ["check_scene_job", "render_scene_dataset", "render_scene_frame"]

_COLOUR = ("R", "G", "B")


def _split(img: np.ndarray, rgb: bool) -> tuple:
    """``(Y, {R, G, B})`` of a rendered image: luminance of an RGB image, else the image itself."""
    if rgb:
        return luminance(img).astype(np.float32), {c: np.ascontiguousarray(img[..., k], dtype=np.float32)
                                                   for k, c in enumerate(_COLOUR)}
    return np.asarray(img, dtype=np.float32), {}


def render_scene_frame(spec, index: int, slice_index: int, *, variant: str | None = None):
    """Render frame ``(index, slice_index)`` of a scene spec: ``(Y, extra_channels, attributes)``."""
    ren = spec.render
    t_s, s, _, _ = spec.kinematics()[index]
    R0 = spec.focus_distances_mm[slice_index]
    plates = spec.plates()
    chans = spec.channels()
    rgb = "R" in chans
    aif_rgb = "aif.R" in chans
    W, H, f = spec.width_px, spec.height_px, spec.focal_length_px
    cam = {"width_px": W, "height_px": H, "f_px": f, "aperture_radius_mm": spec.aperture_radius_mm,
           "focus_distance_mm": R0, "camera_z_mm": s}
    seed = frame_seed(ren.seed, f"scene-slice{slice_index}", index)
    extra = {}
    if ren.renderer == "mitsuba" and ren.spp == "auto":
        variant = variant or choose_variant(ren.variant)
        a, b, info = _render_until_converged(spec, plates, cam, index, slice_index, variant=variant, rgb=rgb)
        img = 0.5 * (a + b)
        Ya, _ = _split(a, rgb)
        Yb, _ = _split(b, rgb)
        extra.update({"Y_a": Ya, "Y_b": Yb})
        Y, colour = _split(img, rgb)
        renderer = {"renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_version": mitsuba_version(),
                    "renderer_variant": variant, "sampler": ren.sampler, **auto_header(info),
                    "auto_criterion": "windows", "iqm_bias_window": spec.windows()[info["worst_window"]].name}
    elif ren.renderer == "mitsuba":
        variant = variant or choose_variant(ren.variant)
        spp = int(ren.spp)
        common = {**cam, "variant": variant, "rgb": rgb, "sampler": ren.sampler}
        if ren.split_halves:
            seed_b = frame_seed(ren.seed + 7919, f"scene-slice{slice_index}", index)
            (a, b), info = render_plates(plates, spp=max(1, spp // 2), seeds=[seed, seed_b], **common)
            img = 0.5 * (a + b)
            Ya, _ = _split(a, rgb)
            Yb, _ = _split(b, rgb)
            extra.update({"Y_a": Ya, "Y_b": Yb})
            used = 2 * info["spp"]
        else:
            (img,), info = render_plates(plates, spp=spp, seeds=[seed], **common)
            used = info["spp"]
        Y, colour = _split(img, rgb)
        renderer = {"renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_version": mitsuba_version(),
                    "renderer_variant": variant, "spp": int(used), "spp_requested": spp, "sampler": ren.sampler}
    else:
        img = reference_defocus_single(plates[0], **cam, rgb=rgb)
        Y, colour = _split(img, rgb)
        renderer = {"renderer": f"reference {vtcsuite.__version__} analytic", "renderer_version": vtcsuite.__version__,
                    "renderer_variant": "analytic", "spp": 0, "sampler": "none"}
    extra.update({c: v for c, v in colour.items() if c in chans})
    if "depth.Z" in chans or "coc_px" in chans:
        Z, _ = depth_map(plates, W, H, f, camera_z_mm=s)
        if "depth.Z" in chans:
            extra["depth.Z"] = Z.astype(np.float32)
        if "coc_px" in chans:
            extra["coc_px"] = coc_map(Z, aperture_radius_mm=spec.aperture_radius_mm, f_px=f,
                                      focus_distance_mm=R0).astype(np.float32)
    aif_info = {}
    if "aif.Y" in chans:
        aif, how = reference_aif(plates, width_px=W, height_px=H, f_px=f, camera_z_mm=s, rgb=aif_rgb)
        aif_info = {"aif_source": "reference", "aif_spp": 0, **how}
        aY, acol = _split(aif, aif_rgb)
        extra["aif.Y"] = aY
        extra.update({f"aif.{c}": v for c, v in acol.items()})
    attrs = {**scene_frame_truth(spec, index, slice_index, spec_digest=spec.digest, plates=plates),
             "seed": int(seed), "vtcsuite_version": vtcsuite.__version__, **renderer, **aif_info,
             "renderer_method": method_id(ren.renderer, kind="scene", auto=is_auto(spec))}
    return Y, extra, attrs


def _render_until_converged(spec, plates, cam: dict, index: int, slice_index: int, *, variant: str, rgb: bool):
    """The thin-lens image of frame ``(index, slice_index)`` with ``render.spp = "auto"``: one Mitsuba
    scene loaded (one kernel compilation), rendered in rounds of two ``render.spp_round`` images
    (:func:`vtcsuite.render.convergence.converge_rounds`) until the debiased IQM of every analysis window
    (the spec's ``[iqm]`` offsets and windows, on the luminance) has an estimated relative bias below
    ``render.target_iqm_bias``, or the sample ceiling. Returns ``(A, B, info)``; ``info["worst_window"]``
    is the index of the window whose estimate decided."""
    ren, q = spec.render, spec.iqm
    mi = set_variant(variant)
    scene = mi.load_dict(build_plates_scene(plates, spp=ren.spp_round_resolved, seed=0, variant=variant, rgb=rgb,
                                            sampler=ren.sampler, **cam))
    r_used = int(scene.sensors()[0].sampler().sample_count())
    boxes = [w.box_px for w in spec.windows()]

    def render_fn(seed):
        img = np.array(mi.render(scene, seed=int(seed)), dtype=np.float32)
        return img[..., 0] if not rgb and img.ndim == 3 else img

    def iqm_fn(img):
        lum = luminance(img) if rgb else img
        return np.array([iqm(lum, Lc=q.Lc, Lr=q.Lr, window=b) for b in boxes])

    return converge_rounds(render_fn, ren, spp_round_used=r_used, iqm_fn=iqm_fn,
                           seeds=lambda k: round_seeds(int(ren.seed), f"scene-slice{slice_index}", index, k))


@functools.lru_cache(maxsize=64)  # one pool renders many scenes: several in flight per worker
def _parsed(spec_json: str, source: str):
    """A worker parses (and validates) a dataset's spec once, not once per frame: the checks and the
    plates' sizing loop over every frame, which would make a job quadratic in its frame count."""
    return parse_scene_spec(json.loads(spec_json), source=source)


def _worker(spec_data, source, index, slice_index, variant):
    spec = _parsed(json.dumps(spec_data, sort_keys=True), source)
    return render_scene_frame(spec, index, slice_index, variant=variant)


def _in_process(spec, index, slice_index, variant):
    return render_scene_frame(spec, index, slice_index, variant=variant)


def _new_manifest(spec) -> dict:
    return {"format": FORMAT, "kind": "scene", "spec": spec.data, "spec_digest": spec.digest,
            "spec_source": spec.source, **manifest_records(spec, SPEC_KINDS["scene"]),
            "renderer_method": {**renderer_method_record(spec), **_scene_method(spec)}, "frames": []}


def _scene_method(spec) -> dict:
    """The scene kind's part of the manifest's method record (:data:`vtcsuite.provenance.KIND_METHODS`)."""
    rec = method_record(spec.render.renderer, kind="scene", auto=is_auto(spec))
    return {"method": rec["method"], "kind_method": rec["kind_method"]}


def check_scene_job(spec) -> None:
    """The checks of a scene spec's job that need no write (its work bound, its textures): what
    :func:`render_scene_dataset` checks first, and what a set or a study runs for every scene before it starts."""
    check_work_bound(len(spec.frame_ids()), spec.width_px, spec.height_px, source=spec.source,
                     frames_field=f"motion.frames = {spec.motion.frames} with {len(spec.focus_distances_mm)} "
                                  "focus distance(s)")
    check_textures(spec.texture_names())


def render_scene_dataset(spec, out_dir, *, overwrite: bool = False, progress: bool = True, stream=None,
                         max_frames: int | None = None, workers: int | None = None, on_frame_committed=None,
                         in_process: bool | None = None, executor=None) -> dict:
    """Render every frame of scene spec ``spec`` into ``out_dir`` (atomic frames, manifest after each,
    resumable, locked; see :func:`vtcsuite.render.job.run_frame_job`); returns its summary plus
    ``variant``. Every check of the input runs before the folder is created.

    ``in_process`` (default: only for scenes that need no Mitsuba, one fronto-parallel plane with the
    reference renderer) renders in this process, sparing the workers' start-up (seconds each): for
    small jobs and tests. ``executor`` (an :class:`concurrent.futures.Executor` this job does not own,
    such as a Dask client's, shared by many scenes) renders the frames instead of a pool of this
    job's own (see :func:`~vtcsuite.render.job.run_frame_job`); ``workers`` is then its worker count.
    Mitsuba frames rendered in this process use Dr.Jit's thread pool, whose
    accumulation order varies, so they may differ from worker-rendered frames (and from run to run)
    by an ulp in a few pixels; workers are single-threaded and bit-identical run to run."""
    spec, note = continued_spec(out_dir, spec, overwrite=overwrite)  # moved with its project: its own spec
    ids = spec.frame_ids()
    check_scene_job(spec)
    needs_mitsuba = spec.render.renderer == "mitsuba"  # the all-in-focus image is always the reference's
    variant = choose_variant(spec.render.variant) if needs_mitsuba else None
    focus = spec.focus_distances_mm
    if in_process is None:  # the reference renderer, or one GPU rendering one frame at a time
        in_process = renders_in_process(variant, executor)
    tasks = []
    for i, j in ids:
        label = f"frame {i} focus {focus[j]:g} mm"
        args = (spec, i, j, variant) if in_process else (spec.data, spec.source, i, j, variant)
        tasks.append(FrameTask((i, j), scene_frame_relpath(i, j, focus[j]), label, args))
    summary = run_frame_job(
        out_dir, spec, lambda: _new_manifest(spec), tasks, _in_process if in_process else _worker,
        entry_key=lambda e: frame_key(e, SPEC_KINDS["scene"].reader_keys),
        overwrite=overwrite, progress=progress, stream=stream or sys.stderr, workers=workers, in_process=in_process,
        max_frames=max_frames, on_frame_committed=on_frame_committed, executor=None if in_process else executor,
        note=note)
    return {**summary, "variant": variant}
