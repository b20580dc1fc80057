r"""Stereo datasets (``kind = "stereo"``): a rectified pinhole pair rendered with Mitsuba, reduced by
the Gaussian pyramid, with sensor noise, over many realisations.

Scene. :meth:`vtcsuite.scenes.stereo_spec.StereoSpec.plates` gives the ground and the six faces of every
box as textured emissive rectangles in the left camera's OpenCV frame;
:func:`vtcsuite.render.plates_mitsuba.build_plates_scene` turns them into a Mitsuba scene (the
texture is the radiance: no shading, no light-transport noise, only the pixel area is sampled) with a
``perspective`` sensor at the left camera, and a second sensor at the right camera, ``baseline_mm``
along the cameras' ``x`` (Mitsuba's world is the OpenCV frame turned 180 deg about ``z``, so that is
``-B`` along Mitsuba's ``x``). Both sensors share the film (``box`` pixel filter: each pixel
integrates its square) and the pitch (the plates are already in the pitched camera frame), so the pair
is rectified by construction.

Realisations. Realisation ``r`` differs from the others in (1) the Monte Carlo seeds of both renders
(:meth:`~vtcsuite.scenes.stereo_spec.StereoSpec.render_seed`), (2) the ground texture's offset (a random
shift within one tile period, :meth:`~vtcsuite.scenes.stereo_spec.StereoSpec.ground_offset_mm`: the
matcher sees new road each time; the obstacles stay), (3) the sensor noise
(:meth:`~vtcsuite.scenes.stereo_spec.StereoSpec.noise_seed`). Everything is deterministic per
``(render.seed, r)``.

Sensor noise. A real camera's noise is at the sensor: white Gaussian noise of standard deviation
``noise.sigma_dn`` (units of the [0, 1] image) is added to each full-resolution image, independently
per pixel and camera, and the pyramid then reduces image and noise together
(:func:`stereo_realisation`). One exposure serves every level: the level-2 and level-3 images of a
realisation come from the same noisy full-resolution pair. The Monte Carlo noise of the render is a
second, unwanted noise with the same structure (white per pixel); :func:`render_stereo_pair` reports
its size on request (``estimate_mc_noise``), and the spec's ``render.spp`` must keep it well below
``sigma_dn`` or it inflates the disparity noise.

Dataset. One EXR per realisation, ``frames/r<realisation:04d>.exr``: ``Y`` (the left image,
noise-free, full resolution: the dataset format's main channel), ``right.Y`` (the right image),
and the left camera's truth at full resolution (:func:`vtcsuite.scenes.stereo_spec.stereo_truth` at level
0: ``depth.Z`` mm, ``disparity_px``, ``height_mm``, ``obstacle_id`` as float). Written by the
frame-job engine (:func:`vtcsuite.render.job.run_frame_job`: atomic frames, the manifest after each,
resumable, locked); the header holds :func:`vtcsuite.datasets.stereo_frame_truth` plus the renderer's
version and sample count. Noise is not stored: :func:`stereo_realisation` adds it, deterministically,
to the stored noise-free pair.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

import vtcsuite
from vtcsuite.datasets import (
    FORMAT,
    MANIFEST,
    STEREO_TRUTH_CHANNELS,
    open_stereo,
    continued_spec,
    read_exr,
    stereo_frame_relpath,
    stereo_frame_truth,
)
from vtcsuite.imaging import pyramid_reduce
from vtcsuite.scenes.stereo_spec import parse_stereo, stereo_truth

from .job import FrameTask, check_textures, check_work_bound, renders_in_process, run_frame_job
from .mitsuba_renderer import choose_variant, mitsuba_version, set_variant
from .plates_mitsuba import MM, build_plates_scene

__all__ = ["add_sensor_noise", "build_stereo_scene", "open_stereo_dataset", "render_stereo_dataset",
           "render_stereo_pair", "stereo_realisation", "stereo_realisations"]


def build_stereo_scene(spec, realisation: int = 0, *, variant: str, spp: int | None = None) -> dict:
    """The Mitsuba scene dict of ``realisation``: the plates of the left camera's frame, sensor
    ``sensor`` at the left camera and ``sensor_right`` at the right one (``perspective``, ``box``
    filter, ``luminance`` film of ``rows_px x cols_px``)."""
    mi = set_variant(variant)
    spp = int(spec.render.spp if spp is None else spp)
    scene = build_plates_scene(spec.plates(realisation, camera="left"), width_px=spec.cols_px,
                               height_px=spec.rows_px, f_px=spec.focal_length_px(0), aperture_radius_mm=0.0,
                               focus_distance_mm=0.0, spp=spp, seed=spec.render_seed(realisation, "left"),
                               variant=variant, sampler=spec.render.sampler, pinhole=True)
    right = dict(scene["sensor"])
    b = -spec.baseline_mm * MM  # +B along the OpenCV x is -B along Mitsuba's x
    right["to_world"] = mi.ScalarTransform4f().look_at(origin=[b, 0, 0], target=[b, 0, 1], up=[0, 1, 0])
    right["sampler"] = dict(scene["sensor"]["sampler"], seed=spec.render_seed(realisation, "right"))
    scene["sensor_right"] = right
    return scene


def _sensor(scene, name):
    for s in scene.sensors():
        if s.id() == name:
            return s
    raise RuntimeError(f"the stereo scene has no sensor {name!r}")  # pragma: no cover - built above


def render_stereo_pair(spec, realisation: int, *, variant: str | None = None, spp: int | None = None,
                       estimate_mc_noise: bool = False):
    """The noise-free pair of ``realisation``: ``(left, right)`` float32 ``(rows_px, cols_px)``
    luminance at full resolution, Mitsuba with ``render.spp`` samples (or ``spp``).

    With ``estimate_mc_noise``, returns ``(left, right, info)``: ``info["mc_noise_rms"]`` is the RMS
    Monte Carlo noise of one image, ``sqrt(mean((a - b)^2) / 2)`` over two independent renders ``a``,
    ``b`` of the left view (a second render, seed + 1), and ``info["seconds_per_pair"]`` the wall time of
    the two renders of the pair, ``info["spp"]`` the samples per pixel the sampler used.
    """
    variant = choose_variant(variant or spec.render.variant)
    left, right, info, scene = _pair_with_info(spec, realisation, variant, spp=spp)
    if not estimate_mc_noise:
        return left, right
    mi = set_variant(variant)
    b = np.array(mi.render(scene, sensor=_sensor(scene, "sensor"), seed=spec.render_seed(realisation, "left") + 1),
                 dtype=np.float32)
    b = b[..., 0] if b.ndim == 3 else b
    rms = float(np.sqrt(0.5 * np.mean((left.astype(np.float64) - b) ** 2)))
    return left, right, {"mc_noise_rms": rms, "seconds_per_pair": info["seconds"], "spp": info["spp"],
                         "variant": variant}


def add_sensor_noise(spec, realisation: int, left, right):
    """``(left + n_l, right + n_r)``: white Gaussian sensor noise of ``noise.sigma_dn`` added at full
    resolution, drawn from :meth:`~vtcsuite.scenes.stereo_spec.StereoSpec.noise_seed` (float32; no
    clipping or quantisation). ``sigma_dn = 0`` returns float32 copies."""
    left = np.asarray(left, dtype=np.float32)
    right = np.asarray(right, dtype=np.float32)
    shape = (spec.rows_px, spec.cols_px)
    if left.shape != shape or right.shape != shape:
        raise ValueError(f"left and right must be full-resolution {shape} images, got {left.shape} and {right.shape}")
    sigma = float(spec.noise.sigma_dn)
    if sigma == 0:
        return left.copy(), right.copy()
    rng = np.random.default_rng(spec.noise_seed(realisation))
    n = rng.standard_normal((2,) + shape).astype(np.float32) * np.float32(sigma)
    return left + n[0], right + n[1]


def stereo_realisation(spec, realisation: int, level: int, *, pair=None, variant: str | None = None):
    """``(left, right)`` of ``realisation`` at pyramid ``level``: the noise-free full-resolution pair
    (``pair``, e.g. read from a dataset, else :func:`render_stereo_pair`), sensor noise added at full
    resolution (:func:`add_sensor_noise`), then ``level`` REDUCE steps
    (:func:`vtcsuite.imaging.pyramid_reduce`). float32 ``(rows / 2^level, cols / 2^level)``;
    deterministic per ``(render.seed, realisation, level)``."""
    return stereo_realisations(spec, realisation, [level], pair=pair, variant=variant)[int(level)]


def stereo_realisations(spec, realisation: int, levels=None, *, pair=None, variant: str | None = None) -> dict:
    """``{level: (left, right)}`` of ``realisation`` for ``levels`` (default: the spec's ``rig.levels``),
    from one noisy full-resolution exposure (see :func:`stereo_realisation`)."""
    levels = spec.levels if levels is None else [spec.check_level(k) for k in levels]
    if pair is None:
        pair = render_stereo_pair(spec, realisation, variant=variant)
    left, right = add_sensor_noise(spec, realisation, *pair)
    both = np.stack([left, right])
    return {int(k): tuple(pyramid_reduce(both, int(k))) for k in levels}


# -- datasets ------------------------------------------------------------------------------------------
def render_stereo_frame(spec, realisation: int, *, variant: str | None = None):
    """Frame ``realisation`` of a stereo dataset: ``(Y = left, {"right.Y", truth channels}, attributes)``."""
    variant = choose_variant(variant or spec.render.variant)
    left, right, info, _ = _pair_with_info(spec, realisation, variant)
    truth = _full_truth(spec)
    extra = {"right.Y": right, **truth}
    attrs = {**stereo_frame_truth(spec, realisation, spec_digest=spec.digest),
             "renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_version": mitsuba_version(),
             "renderer_variant": variant, "spp": int(info["spp"]), "render_seconds": float(info["seconds"]),
             "vtcsuite_version": vtcsuite.__version__}
    return left, extra, attrs


def _pair_with_info(spec, realisation, variant, spp=None):
    """``(left, right, {"spp", "seconds"}, scene)``: both renders of one loaded scene."""
    mi = set_variant(variant)
    scene = mi.load_dict(build_stereo_scene(spec, realisation, variant=variant, spp=spp))
    t0 = time.perf_counter()
    imgs = []
    for name, cam in (("sensor", "left"), ("sensor_right", "right")):
        img = np.array(mi.render(scene, sensor=_sensor(scene, name), seed=spec.render_seed(realisation, cam)),
                       dtype=np.float32)
        imgs.append(img[..., 0] if img.ndim == 3 else img)
    return imgs[0], imgs[1], {"spp": int(_sensor(scene, "sensor").sampler().sample_count()),
                              "seconds": time.perf_counter() - t0}, scene


@functools.lru_cache(maxsize=2)
def _full_truth_cached(spec_json: str, source: str) -> dict:
    spec = parse_stereo(json.loads(spec_json), source=source)
    t = stereo_truth(spec, 0)
    out = {"depth.Z": t["depth_mm"], "disparity_px": t["disparity_px"], "height_mm": t["height_mm"],
           "obstacle_id": t["obstacle_id"]}
    return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


def _full_truth(spec) -> dict:
    d = _full_truth_cached(json.dumps(spec.data, sort_keys=True), spec.source)
    assert tuple(d) == STEREO_TRUTH_CHANNELS
    return d


@functools.lru_cache(maxsize=4)
def _parsed(spec_json: str, source: str):
    return parse_stereo(json.loads(spec_json), source=source)


def _worker(spec_data, source, realisation, variant):
    spec = _parsed(json.dumps(spec_data, sort_keys=True), source)
    return render_stereo_frame(spec, realisation, variant=variant)


def _in_process(spec, realisation, variant):
    return render_stereo_frame(spec, realisation, variant=variant)


def _new_manifest(spec) -> dict:
    return {"format": FORMAT, "kind": "stereo", "spec": spec.data, "spec_digest": spec.digest,
            "spec_source": spec.source, "textures": spec.texture_records(), "geometry": spec.describe(),
            "frames": []}


def render_stereo_dataset(spec, out_dir, *, progress: bool = True, overwrite: bool = False, stream=None,
                          max_frames: int | None = None, workers: int | None = None, in_process: bool | None = None,
                          on_frame_committed=None, note: str | None = None) -> str:
    """Render every realisation of stereo spec ``spec`` into ``out_dir`` (one EXR each, see the module
    docstring); returns the manifest's path. Resumable (realisations complete and valid are kept),
    atomic and locked like every dataset (:func:`vtcsuite.render.job.run_frame_job`); every input check
    runs before the folder is created. ``in_process`` (default: only for a GPU variant) renders in this
    process instead of worker processes (small jobs and tests); ``workers`` as the engine's. ``note``: the line
    of a caller that already continued the dataset's spec (:func:`vtcsuite.datasets.continued_spec`), printed
    once the job holds the folder."""
    spec, own = continued_spec(out_dir, spec, overwrite=overwrite)  # moved with its project: its own spec
    note = own or note
    n = int(spec.render.realisations)
    check_work_bound(n, spec.cols_px, spec.rows_px, source=spec.source,
                     frames_field=f"render.realisations = {n}", pixels_field="rig.cols_px x rig.rows_px")
    check_textures(spec.texture_names())
    variant = choose_variant(spec.render.variant)
    if in_process is None:
        in_process = renders_in_process(variant)
    tasks = []
    for r in range(n):
        args = (spec, r, variant) if in_process else (spec.data, spec.source, r, variant)
        tasks.append(FrameTask(r, stereo_frame_relpath(r), f"realisation {r}", args))
    summary = run_frame_job(out_dir, spec, lambda: _new_manifest(spec), tasks,
                            _in_process if in_process else _worker,
                            entry_key=lambda e: int(e["attributes"]["realisation"]), overwrite=overwrite,
                            progress=progress, stream=stream or sys.stderr, workers=workers, in_process=in_process,
                            max_frames=max_frames, on_frame_committed=on_frame_committed, note=note)
    return str(Path(summary["out"]) / MANIFEST)


class StereoFrame:
    """One realisation of a stereo dataset: ``realisation``, ``path``, ``attributes``; :meth:`load` reads
    ``left``, ``right`` (noise-free, full resolution) and the truth channels."""

    def __init__(self, realisation: int, path, attributes: dict):
        self.realisation, self.path, self.attributes = int(realisation), path, attributes

    def load(self) -> dict:
        """``{"left", "right", "depth_mm", "disparity_px", "height_mm", "obstacle_id"}`` (float32;
        ``obstacle_id`` as int64) at full resolution."""
        arrays, _ = read_exr(self.path, channels=("Y", "right.Y") + STEREO_TRUTH_CHANNELS)
        return {"left": arrays["Y"], "right": arrays["right.Y"], "depth_mm": arrays["depth.Z"],
                "disparity_px": arrays["disparity_px"], "height_mm": arrays["height_mm"],
                "obstacle_id": np.rint(arrays["obstacle_id"]).astype(np.int64)}

    def pair(self) -> tuple:
        """``(left, right)``: the noise-free full-resolution pair (for :func:`stereo_realisation`'s ``pair``)."""
        arrays, _ = read_exr(self.path, channels=("Y", "right.Y"))
        return arrays["Y"], arrays["right.Y"]

    def __repr__(self) -> str:
        return f"StereoFrame(realisation={self.realisation}, path={str(self.path)!r})"


def open_stereo_dataset(root):
    """``(spec, frames)`` of a stereo dataset: the validated spec and a list of :class:`StereoFrame`
    in realisation order (:class:`~vtcsuite.errors.DatasetError` for a folder holding none). Use
    ``stereo_realisation(spec, f.realisation, level, pair=f.pair())`` for the noisy reduced pair."""
    spec, frames, _ = open_stereo(root)
    return spec, [StereoFrame(r, p, a) for r, p, a in frames]
