"""Render a spec into a dataset: resumable, atomic per frame, with a progress bar."""

from __future__ import annotations

import hashlib
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from vtcsuite import __version__
from vtcsuite.datasets import FORMAT, commit_frame, frame_is_complete, frame_relpath, prepare_output
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.scenes.textures import TEXTURES, check_texture, load_texture, texture_info

from .mitsuba_renderer import choose_variant, mitsuba_version, render_mitsuba, render_mitsuba_seeds
from .reference import render_reference

__all__ = ["Progress", "frame_seed", "render_dataset", "render_frame", "worker_pool"]


def frame_seed(spec_seed: int, texture: str, index: int) -> int:
    """Per-frame sampler seed: independent noise per frame, stable under texture-list changes."""
    h = hashlib.sha256(f"{spec_seed}:{texture}:{index}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


class Progress:
    def __init__(self, total: int, stream=sys.stderr, enabled=True):
        self.total, self.done, self.stream, self.enabled = total, 0, stream, enabled
        self.t0 = time.perf_counter()
        self.rendered = 0

    def update(self, label: str, rendered: bool):
        self.done += 1
        self.rendered += int(rendered)
        if not self.enabled:
            return
        dt = time.perf_counter() - self.t0
        fps = self.rendered / dt if dt > 0 and self.rendered else 0.0
        left = (self.total - self.done) / fps if fps > 0 else float("nan")
        width = 28
        fill = int(width * self.done / max(self.total, 1))
        eta = f"{int(left // 60)}:{int(left % 60):02d}" if left == left else "--:--"
        line = (f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} frames "
                f"{fps:5.2f} fps, {eta} left  {label:<28.28}")
        if getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\r" + line)
        elif self.done == self.total or self.done % max(1, self.total // 10) == 0:
            self.stream.write(line + "\n")  # a log file: one line per tenth, not one per frame
        self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def render_frame(spec, texture_name: str, index: int, *, variant: str | None = None, texture=None):
    """Render frame ``index`` of ``texture_name``; returns ``((Y, extra_channels), attributes)``.

    ``extra_channels`` holds ``Y_a`` and ``Y_b`` (the two half-budget renders whose mean is ``Y``)
    when the spec asks for ``split_halves``, else nothing.
    """

    ren = spec.data["render"]
    t_s, R, Rd, Rdd = spec.kinematics()[index]
    tex = load_texture(texture_name) if texture is None else texture
    seed = frame_seed(ren["seed"], texture_name, index)
    if ren["renderer"] == "mitsuba":
        variant = variant or choose_variant(ren["variant"])
        spp = int(ren["spp"])
        if ren["split_halves"]:
            half = max(1, spp // 2)
            seed_b = frame_seed(ren["seed"] + 7919, texture_name, index)
            (Ya, Yb), info = render_mitsuba_seeds(spec, tex, R, seeds=[seed, seed_b], variant=variant, spp=half)
            Y = 0.5 * (Ya + Yb)
            info = {"spp": 2 * info["spp"]}
            halves = {"Y_a": Ya, "Y_b": Yb}
        else:
            Y, info = render_mitsuba(spec, tex, R, seed=seed, variant=variant, return_info=True)
            halves = {}
        renderer = {"renderer": f"mitsuba {mitsuba_version()} {variant}", "renderer_name": "mitsuba",
                    "renderer_version": mitsuba_version(), "renderer_variant": variant,
                    "spp": info["spp"], "spp_requested": int(ren["spp"]), "sampler": ren["sampler"]}
    else:
        Y = render_reference(spec, tex, R)
        halves = {}
        renderer = {"renderer": f"reference {__version__} analytic", "renderer_name": "reference",
                    "renderer_version": __version__, "renderer_variant": "analytic", "spp": 0, "sampler": "none"}
    texel = spec.texel
    attrs = {
        "range_mm": float(R), "range_rate_mm_s": float(Rd), "range_accel_mm_s2": float(Rdd), "time_s": float(t_s),
        "focus_distance_mm": spec.focus_distance_mm, "aperture_radius_mm": spec.aperture_radius_mm,
        "focal_length_px": spec.focal_length_px, "blur_radius_px": float(spec.blur_radius_px(R)),
        "fov_x_deg": spec.fov_x_deg, "width_px": spec.width_px, "height_px": spec.height_px,
        "texture": texture_name, "texel_mm": texel["texel_mm"], "plane_size_mm": spec.size_mm,
        "illumination": spec.data["target"]["illumination"], "radiance_scale": float(spec.data["target"]["radiance"]),
        "slant_x_deg": float(spec.data["target"]["slant_deg"][0]), "slant_y_deg": float(spec.data["target"]["slant_deg"][1]),
        "pixel_filter": spec.data["camera"]["pixel_filter"],
        "seed": int(seed), "spec_seed": int(ren["seed"]), "frame_index": int(index), "spec_digest": spec.digest,
        "vtcsuite_version": __version__, "split_halves": int(bool(halves)), **renderer,
    }
    return (Y, halves), attrs


def _worker_init():
    import drjit as dr

    dr.set_thread_count(1)  # deterministic accumulation (see render_dataset)


def _worker_render(spec_data, source, texture, index, variant):
    return render_frame(parse_spec(spec_data, source=source), texture, index, variant=variant)


def worker_pool(n):
    import multiprocessing

    return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init)


def _new_manifest(spec) -> dict:
    textures = {}
    for name in spec.textures:
        textures[name] = texture_info(name) if name in TEXTURES else {"name": name, "kind": "file", "source": name}
    return {"format": FORMAT, "spec": spec.data, "spec_digest": spec.digest, "spec_source": spec.source,
            "texel": spec.texel, "textures": textures, "frames": []}


def render_dataset(spec, out_dir, *, overwrite: bool = False, progress: bool = True, stream=sys.stderr,
                   max_frames: int | None = None, workers: int | None = None) -> dict:
    """Render every frame of ``spec`` into ``out_dir``; skips frames already complete and valid.

    Refuses (``DatasetError``) a folder holding a dataset of a different spec unless ``overwrite``.
    Every check of the input happens before anything is written. ``max_frames`` stops after that
    many newly rendered frames (for tests of resumption). Returns a summary dict.

    Mitsuba frames are rendered by ``workers`` processes (default: one per core), each running Dr.Jit
    single-threaded: a multi-threaded Mitsuba render accumulates samples with atomic adds in a
    varying order, which changes a few pixels by an ulp from run to run; one thread per process
    makes every frame bit-identical for the same spec and seed at the same throughput. Only this
    process writes files, so a killed worker cannot damage the dataset.
    """
    out = Path(out_dir)
    # 1. Validate everything first: textures, variant, target folder.
    for name in spec.textures:
        check_texture(name)  # FileNotFoundError names the texture
    variant = None
    if spec.data["render"]["renderer"] == "mitsuba":
        variant = choose_variant(spec.data["render"]["variant"])
    manifest = prepare_output(out, spec, lambda: _new_manifest(spec), overwrite=overwrite)
    entries = {(e["attributes"]["texture"], int(e["attributes"]["frame_index"])): e for e in manifest["frames"]}

    ids = spec.frame_ids()
    dist = spec.distances_mm
    bar = Progress(len(ids), stream, progress)
    rendered = skipped = 0
    t0 = time.perf_counter()
    todo = []
    for tex, i in ids:
        rel = frame_relpath(tex, i, dist[i])
        if frame_is_complete(out, entries.get((tex, i)), rel):
            skipped += 1
            bar.update(f"{tex} {dist[i]:.0f} mm (kept)", False)
        else:
            todo.append((tex, i, rel))
    if max_frames is not None:
        todo = todo[:max_frames]

    def commit(tex, i, rel, images, attrs):
        nonlocal rendered
        Y, extra = images
        commit_frame(out, rel, Y, attrs, extra, entries, (tex, i), manifest, ids)
        rendered += 1
        bar.update(f"{tex} {dist[i]:.0f} mm", True)

    try:
        if todo and spec.data["render"]["renderer"] == "reference":
            for tex, i, rel in todo:  # deterministic and cheap: no worker processes
                commit(tex, i, rel, *render_frame(spec, tex, i))
        elif todo:
            n_workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
            with worker_pool(n_workers) as pool:
                # Bounded in flight: at most two frames per worker wait in memory.
                pending = {}
                queue = list(todo)
                while queue or pending:
                    while queue and len(pending) < 2 * n_workers:
                        tex, i, rel = queue.pop(0)
                        pending[pool.submit(_worker_render, spec.data, spec.source, tex, i, variant)] = (tex, i, rel)
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        tex, i, rel = pending.pop(fut)
                        Y, attrs = fut.result()
                        commit(tex, i, rel, Y, attrs)
    finally:
        bar.close()
    return {"out": str(out), "rendered": rendered, "skipped": skipped, "total": len(ids),
            "seconds": time.perf_counter() - t0, "variant": variant}
