"""``vtcsuite generate SET --n N --seed S --out DIR``: N scene datasets drawn from a scene set, one pool.

:func:`generate` takes a loaded scene set (:func:`vtcsuite.scenes.distribution.load_scene_set`) and

1. draws every selected scene (scene ``i`` with :func:`~vtcsuite.scenes.distribution.scene_seed`
   ``(S, i)``, which seeds the draw and the scene's ``render.seed``) and checks each before anything is
   written (spec, work bound, textures, Mitsuba variant, each scene folder: new, the same scene to
   resume, or refused), and the folder ``DIR`` (the user-files rules of :mod:`vtcsuite.outputs`);
2. renders every frame of every scene as one task on one Dask cluster (a ``LocalCluster`` of
   single-threaded worker processes, one per core by default, or ``scheduler``): each scene is the
   frame-job engine's job (:func:`vtcsuite.render.scene.render_scene_dataset` with the cluster as
   its executor: atomic frames committed by this process only, resumable frame by frame), several
   scenes in flight (threads of this process) so the workers stay busy across scene boundaries;
   the worker processes live for the whole run, so each generates or decodes a texture once (their
   counts are recorded: ``texture_generations`` in the index);
3. keeps the index ``DIR/generate.json`` (:data:`INDEX`): the set, the seed, and per scene its
   ``index``, ``folder`` (``scene-<index:05d>``, an ordinary scene dataset whose manifest records
   the resolved spec), ``seed``, ``spec_digest``, ``frames`` and ``status`` (``pending``,
   ``partial``, ``complete``, ``failed``). It is rewritten at most every :data:`INDEX_EVERY_S`
   seconds while scenes complete and at the end (also after an error or interrupt), so a run of
   10,000 scenes does not rewrite it 10,000 times; a run killed outright leaves it up to that long
   behind the datasets, and the rerun, which resumes every scene from its committed frames, brings
   it up to date.

A subset (``scenes``: indexes) renders only those scenes, bit-identical to the same scenes of a
full run, into this folder or any other. :func:`dry_run` draws the scenes and writes nothing: the
ranges of the drawn values, counts, and the estimated time and disk from a measured calibration
(:func:`calibrate`).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import io
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from vtcsuite.datasets import (DatasetError, check_not_inside_dataset, check_output, continued_spec,
                               generating_set,
                               read_manifest_format,
                               write_exr)
from vtcsuite.errors import UsageError
from vtcsuite.fileio import to_jsonable, write_json_atomic
from vtcsuite.outputs import INVENTORY as OUTPUT_INVENTORY
from vtcsuite.outputs import LOCK as OUTPUT_LOCK
from vtcsuite.outputs import foreign_files, output_folder, preflight, remove_stale_temporaries
from vtcsuite.render.mitsuba_renderer import choose_variant
from vtcsuite.render.scene import check_scene_job, render_scene_dataset, render_scene_frame
from vtcsuite.scenes.distribution import SceneSet, scene_seed, summarize

from .study import ClusterExecutor, check_scheduler, dask_cluster, default_workers, run_datasets_in_flight

__all__ = ["GENERATE_FORMAT", "INDEX", "INDEX_EVERY_S", "calibrate", "draw_scenes", "dry_run", "format_dry_run",
           "generate", "parse_selection", "read_index", "remove_dropped_scenes", "scene_folder"]

GENERATE_FORMAT = "vtcsuite-generate/1"
#: The index of a generated set, in its folder.
INDEX = "generate.json"
#: The index is rewritten at most this often while scenes complete (and always at the end).
INDEX_EVERY_S = 10.0
#: The manifest bytes of a scene frame's entry (measured about 1.3 kB), added to its EXR's size.
MANIFEST_BYTES_PER_FRAME = 1300
#: Runs whose records generate.json keeps (``runs``), the latest last.
RUNS_KEPT = 50


def scene_folder(index: int) -> str:
    """The folder of scene ``index`` inside the set's folder."""
    return f"scene-{int(index):05d}"


def parse_selection(text: str, n: int) -> list:
    """``--scenes``: ``17``, ``10:20`` (10 to 19), ``10:`` (10 to n - 1), ``:5``, or a comma list of
    those, as sorted unique indexes in ``[0, n)``; ``UsageError`` naming ``--scenes`` and the value."""
    out = set()
    for part in str(text).split(","):
        part = part.strip()
        try:
            if ":" in part:
                a, b = part.split(":", 1)
                lo = int(a) if a.strip() else 0
                hi = int(b) if b.strip() else n
                if lo < 0 or hi > n or lo >= hi:
                    raise ValueError
                out.update(range(lo, hi))
            else:
                i = int(part)
                if not 0 <= i < n:
                    raise ValueError
                out.add(i)
        except ValueError:
            raise UsageError(f"--scenes {text!r}: {part!r} is not an index or range (A, A:B, A:, :B) of scenes "
                             f"0 to {n - 1} (--n {n})") from None
    return sorted(out)


def draw_scenes(sset: SceneSet, seed: int, indexes) -> list:
    """The drawn scenes (:class:`~vtcsuite.scenes.distribution.DrawnScene`) of ``indexes``."""
    return [sset.draw(i, scene_seed(seed, i)) for i in indexes]


def read_index(out) -> dict | None:
    """The set's index ``OUT/generate.json``, or None where there is none (``DatasetError`` when it
    is not a generate index)."""
    path = Path(out) / INDEX
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot be read as a generate index ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != GENERATE_FORMAT:
        raise DatasetError(f"{path}: not a generate index (format {doc.get('format') if isinstance(doc, dict) else None!r}, "
                           f"expected {GENERATE_FORMAT!r})")
    return doc


# -- the dry run ----------------------------------------------------------------------------------
@contextlib.contextmanager
def cold_kernel_cache(home):
    """Within the block, processes started get an empty Dr.Jit kernel cache: ``HOME`` is the (empty) folder
    ``home`` (Dr.Jit keeps its compiled kernels in ``$HOME/.drjit``), while the suite's texture cache stays the
    machine's (``VTCSUITE_CACHE_DIR`` pinned to it), so only the kernels are cold: the cost a new set's frames
    pay. Restores both variables on exit."""
    from vtcsuite.scenes.textures import texture_cache_dir

    saved = {k: os.environ.get(k) for k in ("HOME", "VTCSUITE_CACHE_DIR")}
    textures = texture_cache_dir()
    os.environ["HOME"] = str(home)
    if textures is not None:
        os.environ["VTCSUITE_CACHE_DIR"] = str(Path(textures).parent)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def calibrate(scenes: list, *, frames: int = 3, cold_kernels: bool = True, workers: int = 1) -> dict:
    """Render one frame (the middle slice of frame 0) of each of the first ``frames`` scenes single-threaded,
    as a worker renders, after a warm-up render of another frame (the process's own start: Mitsuba's set-up, the
    reference's caches), and write it as an EXR: ``{"seconds_per_frame": [...], "bytes_per_frame": [...],
    "channel_bytes": {name: [bytes, ...]}, "frame_overhead_bytes": [...], "texture_s", "startup_s", "how"}``.
    ``texture_s`` is the time to generate or decode the calibration scenes' textures (once per worker);
    ``startup_s`` a worker's start: the first render's set-up beyond a frame, and with ``cold_kernels`` the child
    process's start and imports.

    Each timed frame is one not rendered before, as every frame of a new set is: Dr.Jit compiles a kernel per
    scene and focus distance (its values are in the kernel), about half a frame's time here. Timing the warm-up
    frame again left that out (a new user's trial found the estimate 2x low), and so does Dr.Jit's kernel cache
    on disk (``~/.drjit``) after an earlier dry run or run of the same set: with ``cold_kernels`` (the default)
    the calibration runs in child processes whose ``HOME`` is an empty temporary folder each (the suite's texture
    cache kept where it is). ``workers`` of them render side by side, as the run's workers share the machine's
    cores (one alone on a 2-core machine timed frames 1.7x faster than a run's workers rendered them), each its
    own ``frames`` scenes of ``frames x workers`` spread over the set (:func:`calibration_sample`: the first three
    scenes of a new user's 200-scene set cost 0.58 s a frame against 0.8 s for scenes further in, and the
    estimate was 1.7x low). Each channel is also written alone to measure its compressed
    bytes (a depth map of a fronto plane compresses to almost nothing, an image channel hardly at all): the disk
    estimate sums them over each scene's own channels (:func:`_disk_bytes`)."""
    if cold_kernels:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = multiprocessing.get_context("spawn")
        w = max(1, int(workers))
        sample = calibration_sample(scenes, max(1, frames) * w)
        with contextlib.ExitStack() as stack:
            runs = []
            for k in range(w):
                mine = sample[k::w]  # each child its own scenes: w times the scenes timed, in the same time
                if not mine:
                    continue
                home = stack.enter_context(tempfile.TemporaryDirectory(prefix="vtcsuite-calibrate-"))
                with cold_kernel_cache(home):  # the child's environment is taken as it starts, in submit
                    pool = stack.enter_context(ProcessPoolExecutor(1, mp_context=ctx))
                    runs.append((time.time(), pool.submit(_calibrate_in_child, mine, len(mine))))
            done = []
            for spawned, fut in runs:
                entered, cal = fut.result()
                # a worker's start: its process started and the suite imported (measured up to the call's entry)
                cal["startup_s"] += max(0.0, entered - spawned)
                done.append(cal)
        cal = dict(done[0])
        for key in ("seconds_per_frame", "bytes_per_frame", "frame_overhead_bytes"):
            cal[key] = [v for c in done for v in c[key]]
        cal["channel_bytes"] = {}
        for c in done:
            for name, v in c["channel_bytes"].items():
                cal["channel_bytes"].setdefault(name, []).extend(v)
        for key in ("startup_s", "texture_s"):
            cal[key] = float(np.mean([c[key] for c in done]))
        cal["how"] = cal["how"].replace(
            f"one frame of each of the first {len(sample[0::w])} scene(s) rendered on one thread in a process",
            f"one frame of each of {len(sample)} scene(s) spread over the {len(scenes)} drawn, rendered on one "
            f"thread in {len(done)} process(es) side by side (as the run's workers), each its own scenes")
        return cal
    from vtcsuite.scenes.textures import load_texture_image

    chosen = scenes[:max(1, frames)]
    t0 = time.perf_counter()
    for d in chosen:
        for t in d.spec.texture_names():
            load_texture_image(t)
    texture_s = time.perf_counter() - t0
    import drjit as dr

    threads = dr.thread_count()
    dr.set_thread_count(1)
    times, sizes, overhead = [], [], []
    channel_bytes: dict = {}
    timed = [(d, len(d.spec.focus_distances_mm) // 2) for d in chosen]
    d0, j0 = timed[0]
    if len(d0.spec.focus_distances_mm) > 1 or len(scenes) == len(chosen):
        # another slice of the first timed scene (another kernel: its focus distance is in it), so that the
        # warm-up's time less that frame's is the process's set-up, not the difference between two scenes
        warm = (d0, (j0 + 1) % len(d0.spec.focus_distances_mm))
    else:  # one slice only: the next scene's
        warm = (scenes[len(chosen)], 0)
    try:
        with tempfile.TemporaryDirectory(prefix="vtcsuite-generate-") as tmp, \
                output_folder(tmp, overwrite=True, independent=True):
            t1 = time.perf_counter()
            render_scene_frame(warm[0].spec, 0, warm[1])  # warm-up, not timed as a frame
            warm_s = time.perf_counter() - t1
            for k, (d, j) in enumerate(timed):
                t1 = time.perf_counter()
                Y, extra, attrs = render_scene_frame(d.spec, 0, j)
                times.append(time.perf_counter() - t1)
                path = Path(tmp) / f"frame{k}.exr"
                write_exr(path, Y, attrs, extra_channels=extra)
                size = path.stat().st_size
                sizes.append(size + MANIFEST_BYTES_PER_FRAME)
                alone = 0
                for name, arr in {"Y": Y, **extra}.items():
                    one = Path(tmp) / f"frame{k}-{len(channel_bytes.get(name, []))}-{name}.exr"
                    write_exr(one, arr, {})
                    channel_bytes.setdefault(name, []).append(one.stat().st_size)
                    alone += one.stat().st_size
                overhead.append(size - alone)
    finally:
        dr.set_thread_count(threads)
    how = (f"measured: one frame of each of the first {len(chosen)} scene(s) rendered on one thread in a process "
           "with an empty kernel cache (as a worker renders a new set's frames: each compiles its kernel), the EXR "
           "written; a scene's cost depends on its draw (its plates, slants and textures), so the estimate is as "
           "good as these scenes are typical: the range uses the fastest and the slowest calibration frame; the "
           "disk sums each channel's measured bytes over each scene's channels (colour scenes hold more) and the "
           "image files each scene stores; a "
           "worker's start-up (its process and imports, and its first render's set-up beyond a frame) is added "
           "once (the workers start side by side); the scheduler's own start is not included")
    # the first render of a process costs the renderer's set-up (Mitsuba's plugins, the reference's caches) on
    # top of its frame: a worker pays it once
    startup_s = max(0.0, warm_s - (times[0] if warm[0] is d0 else float(np.mean(times)))) if times else 0.0
    return {"seconds_per_frame": times, "bytes_per_frame": sizes, "channel_bytes": channel_bytes,
            "frame_overhead_bytes": overhead, "texture_s": texture_s, "startup_s": startup_s, "how": how}


def calibration_sample(scenes: list, m: int) -> list:
    """``m`` of ``scenes`` spread evenly over them (the first and the last included), in order; all when fewer."""
    if len(scenes) <= m:
        return list(scenes)
    return [scenes[i] for i in sorted({int(round(x)) for x in np.linspace(0, len(scenes) - 1, m)})]


def _calibrate_in_child(scenes: list, frames: int):
    """:func:`calibrate` in the child process of the dry run, with the wall-clock time it was entered."""
    return time.time(), calibrate(scenes, frames=frames, cold_kernels=False)


def dry_run(sset: SceneSet, *, n: int, seed: int, scenes=None, workers: int | None = None,
            calibration_frames: int = 3) -> dict:
    """Draw the selected scenes and estimate the run; writes nothing. Returns ``{"summary", "estimate",
    "scenes": [{index, seed, spec_digest, frames, draws, scene_type}]}``."""
    indexes = list(scenes) if scenes is not None else list(range(n))
    drawn = draw_scenes(sset, seed, indexes)
    check_image_files(drawn, sset)
    summary = summarize(drawn)
    w = run_workers(workers, None, scene_variants(drawn)) or default_workers()  # as the run would have
    est = None
    if drawn and calibration_frames > 0:
        cal = calibrate(drawn, frames=calibration_frames, workers=w)
        per = cal["seconds_per_frame"]
        frames = summary["frames"]
        mean = float(np.mean(per))
        fixed = cal["texture_s"] + cal["startup_s"]  # once per worker, the workers side by side
        copies = _texture_copy_bytes(drawn)
        est = {"workers": w, "frames": frames, "seconds_per_frame": per, "seconds_per_frame_mean": mean,
               "seconds": frames * mean / w + fixed,
               "seconds_low": frames * min(per) / w + fixed,
               "seconds_high": frames * max(per) / w + fixed,
               "texture_s": cal["texture_s"], "startup_s": cal["startup_s"],
               "bytes_per_frame": cal["bytes_per_frame"],
               "bytes": _disk_bytes(drawn, cal) + copies, "texture_copy_bytes": copies, "how": cal["how"]}
    colour = sum(bool(d.spec.has_colour) for d in drawn) if est is not None else None  # decodes the files drawn
    return {"set": sset.name, "source": sset.source, "set_digest": sset.digest, "seed": int(seed), "n": int(n),
            "summary": summary, "estimate": est, "colour_scenes": colour,
            "scenes": [{"index": d.index, "folder": scene_folder(d.index), "seed": d.seed,
                        "spec_digest": d.spec.digest, "frames": len(d.spec.frame_ids()), "draws": d.draws,
                        "scene_type": d.spec.scene_type} for d in drawn]}


#: A channel the calibration frames did not hold is estimated as the one it resembles most.
_CHANNEL_PROXY = {"R": "Y", "G": "Y", "B": "Y", "Y_a": "Y", "Y_b": "Y", "aif.R": "aif.Y", "aif.G": "aif.Y",
                  "aif.B": "aif.Y"}


def frame_channels(spec) -> list:
    """The channels a frame of scene ``spec`` holds: :meth:`SceneSpec.channels` and, where the renderer makes
    them (Mitsuba with ``split_halves`` or ``spp = "auto"``), the two half-sample images ``Y_a``, ``Y_b``."""
    ren = spec.render
    halves = ren.renderer == "mitsuba" and (bool(ren.split_halves) or str(ren.spp) == "auto")
    return [*spec.channels(), *(("Y_a", "Y_b") if halves else ())]


def _disk_bytes(drawn: list, cal: dict) -> int:
    """Bytes the drawn scenes' frames take: for each scene, its frames times the sum over its channels
    (:func:`frame_channels`) of that channel's mean compressed bytes in the calibration frames (a channel none
    of them held: the one it resembles, :data:`_CHANNEL_PROXY`), plus a frame's header and manifest share."""
    per = {k: float(np.mean(v)) for k, v in cal["channel_bytes"].items()}
    fallback = float(np.mean(list(per.values())))
    head = float(np.mean(cal["frame_overhead_bytes"])) + MANIFEST_BYTES_PER_FRAME

    def channel(c):
        return per.get(c, per.get(_CHANNEL_PROXY.get(c, ""), fallback))

    return int(sum(len(d.spec.frame_ids()) * (head + sum(channel(c) for c in frame_channels(d.spec)))
                   for d in drawn))


def _texture_copy_bytes(drawn: list) -> int:
    """Bytes of the image files the scenes store (each scene dataset keeps a copy of every file texture it uses,
    so that it needs no source file: :mod:`vtcsuite.scenes.texture_store`)."""
    from vtcsuite.scenes.textures import is_file_texture

    total = 0
    for d in drawn:
        for t in {t for t in d.spec.texture_names() if is_file_texture(t)}:
            try:
                total += os.path.getsize(t)
            except OSError:
                pass  # checked before (check_image_files); a file gone since is the run's to refuse
    return total


def _hms(s: float) -> str:
    s = float(s)
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def _bytes(b: float) -> str:
    for unit, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= k:
            return f"{b / k:.1f} {unit}"
    return f"{b:.0f} B"


def _num(v: float) -> str:
    return f"{v:.4g}"


def format_dry_run(doc: dict) -> str:
    """The dry run as text: counts, ranges of the drawn values, the estimate."""
    s = doc["summary"]
    lines = [f"{doc['source']}: {s['scenes']} scene(s) of set {doc['set']!r} drawn with seed {doc['seed']}, "
             f"{s['frames']} frames; {s['redraws']} invalid draw(s) redrawn"
             + (": " + ", ".join(f"{r['key']} ({r['count']})" for r in s["redraw_reasons"]) if s["redraw_reasons"] else ""),
             "scene types: " + ", ".join(f"{k} {v}" for k, v in s["scene_types"].items()),
             "occluders per scene: " + ", ".join(f"{k}: {v}" for k, v in s["occluders"].items()),
             "textures (plates using each): " + ", ".join(f"{k} {v}" for k, v in s["textures"].items()),
             "drawn values (min / median / max over the scenes):"]
    width = max([len(k) for k in s["ranges"]] + [10])
    for k, r in s["ranges"].items():
        lines.append(f"  {k:<{width}}  {_num(r['min'])} / {_num(r['median'])} / {_num(r['max'])}  ({r['n']} values)")
    if s["fixed"]:
        lines.append("fixed: " + ", ".join(f"{k} = {_num(v)}" for k, v in s["fixed"].items()))
    if doc.get("colour_scenes") is not None:
        c = doc["colour_scenes"]
        lines.append(f"colour scenes (R, G, B and a colour all-in-focus image too): {c} of {s['scenes']}"
                     + ("; a training set with colour=True needs every scene colour" if 0 < c < s["scenes"] else ""))
    e = doc.get("estimate")
    if e:
        lines.append(f"estimate on this machine: {_hms(e['seconds'])} ({_hms(e['seconds_low'])} - "
                     f"{_hms(e['seconds_high'])}) on {e['workers']} worker(s), {_bytes(e['bytes'])} on disk"
                     + (f" ({_bytes(e['texture_copy_bytes'])} of it the scenes' copies of their image files)"
                        if e.get("texture_copy_bytes") else "") + "; "
                     f"{', '.join(f'{t:.3f}' for t in e['seconds_per_frame'])} s per frame, texture set-up "
                     f"{e['texture_s']:.1f} s and start-up {e['startup_s']:.1f} s per worker")
        lines.append(f"  ({e['how']})")
    return "\n".join(lines)


# -- texture generations on the workers (the log that a worker generates a texture once) ------------
def install_texture_counter() -> bool:
    """Run on a worker: wrap each library texture's generator so the process counts its calls (the
    textures and their values are unchanged). Idempotent; False where the library has another shape."""
    from vtcsuite.scenes import textures as T

    if getattr(T, "_generation_counts", None) is not None:
        return True
    try:
        counts: dict = {}
        for name, d in list(T.TEXTURES.items()):
            def counted(make=d.make, name=name):
                counts[name] = counts.get(name, 0) + 1
                return make()
            T.TEXTURES[name] = dataclasses.replace(d, make=counted)
    except (AttributeError, TypeError):  # pragma: no cover - a library without TextureDef.make
        return False
    T._generation_counts = counts
    return True


def texture_generations() -> dict:
    """Run on a worker: ``{"generated": {name: calls of its generator}, "loads": n}``: how many times this
    process generated each library texture (0 where the per-machine cache served it) and how many
    library textures it loaded into memory in all (the in-process cache's misses)."""
    from vtcsuite.scenes import textures as T

    info = getattr(getattr(T, "_builtin", None), "cache_info", None)
    return {"generated": dict(getattr(T, "_generation_counts", None) or {}),
            "loads": int(info().misses) if info is not None else None}


# -- rendering ------------------------------------------------------------------------------------
def remove_dropped_scenes(out, folders, *, stream=None) -> list:
    """Remove the scene folders ``folders`` (names below ``out``) of an earlier set that ``--overwrite``
    replaces and the new draw does not include: every file the suite can prove it wrote there (its
    inventory, digest checked) goes, and the folder with it. A folder that holds anything else (a user's
    file, a changed suite file, a symlink) keeps those and stays; one note on ``stream`` names each such
    folder and its first foreign file. Returns the folders kept."""
    out = Path(out)
    stream = stream or sys.stderr
    kept = []
    for name in sorted(set(folders)):
        path = out / name
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            kept.append((path, [path]))
            continue
        if not path.is_dir():
            continue
        with output_folder(path, overwrite=True, independent=True, error_type=DatasetError,
                           stream=io.StringIO()) as f:
            f.remove_owned()
            remove_stale_temporaries(path)
        left = sorted(os.listdir(path))
        if set(left) <= {OUTPUT_INVENTORY, OUTPUT_LOCK}:
            for n in left:
                (path / n).unlink(missing_ok=True)
            path.rmdir()
        else:
            kept.append((path, foreign_files(path) or [path / left[0]]))
    for path, foreign in kept:
        first = foreign[0]
        what = str(first.relative_to(out)) if first != path else "it is not a folder the suite wrote"
        print(f"note: kept {path} of the earlier set (not in this draw): it holds "
              f"{len(foreign)} file(s) the suite did not write ({what}); generate.json does not list it",
              file=stream, flush=True)
    return [p for p, _ in kept]


def _scenes_to_continue(drawn: list, out: Path, previous: dict | None, moved: bool, stream) -> list:
    """The drawn scenes, each with the spec its dataset records where that is the same scene made at another
    place (:func:`vtcsuite.datasets.continued_spec`: the set moved with its images, at this run or an earlier
    one, whose index then took the new place's set digest while the scenes kept their recorded paths, or a scene
    folder brought from another copy of the set). Every scene folder is looked at (its manifest read, as the
    checks read it anyway); one note counts those continued."""
    kept, n = [], 0
    for d in drawn:
        s, _ = continued_spec(out / scene_folder(d.index), d.spec)  # one note for the set, not one a scene
        n += s is not d.spec
        kept.append(d if s is d.spec else dataclasses.replace(d, spec=s))
    if moved:
        print(f"note: {out} holds this set drawn with this seed at another place ({previous.get('source')}): its "
              f"images moved with it; {n} scene dataset(s) continue under their recorded texture paths",
              file=stream, flush=True)
    elif n:
        print(f"note: {n} scene dataset(s) in {out} were made at another place (their images moved with the set): "
              "continuing them under their recorded texture paths", file=stream, flush=True)
    return kept


def _check_scenes(drawn: list, out: Path, sset: SceneSet, *, overwrite: bool) -> set:
    """Every check of every scene that needs no write; returns the Mitsuba variants they render with."""
    for d in drawn:
        try:
            check_scene_job(d.spec)
            check_output(out / scene_folder(d.index), d.spec, overwrite=overwrite)
        except (ValueError, OSError) as exc:
            raise type(exc)(f"{sset.source}: scene {d.index}: {exc}") from None
    return scene_variants(drawn)


def check_set_out(out) -> None:
    """Refuse (``DatasetError``) an ``--out`` that no set may be written to: inside a dataset or another set
    (:func:`vtcsuite.datasets.check_not_inside_dataset`), or a dataset's own folder. The run's check, and its
    dry run's."""
    check_not_inside_dataset(out)
    if read_manifest_format(out) is not None:
        raise DatasetError(f"--out {str(out)!r} holds a dataset (its manifest.json); a generated set is a folder of "
                           "scene datasets: write it elsewhere")


#: Image files named one by one in the error of :func:`check_image_files` (the rest are counted).
NAMED_BAD_FILES = 10


def check_image_files(drawn: list, sset: SceneSet) -> None:
    """Decode every image file the drawn scenes use (each once, by content, in sorted order) and refuse them
    all at once: ``ValueError`` naming the set, how many cannot be used, and each (up to
    :data:`NAMED_BAD_FILES`) with the decoder's complaint. A user who had three damaged photographs learnt of
    them one per run, each run taking seconds to get there."""
    from vtcsuite.render.job import check_textures
    from vtcsuite.scenes.textures import is_file_texture

    files = sorted({t for d in drawn for t in d.spec.texture_names() if is_file_texture(t)})
    bad = []
    for f in files:
        try:
            check_textures([f])  # its decoder's complaint, whatever it raises, as a ValueError naming the file
        except (ValueError, OSError) as exc:
            bad.append(f"{' '.join(str(exc).split())}")
    if not bad:
        return
    if len(bad) == 1:
        raise ValueError(f"{sset.source}: {bad[0]}")
    shown = "; ".join(bad[:NAMED_BAD_FILES]) + (f"; and {len(bad) - NAMED_BAD_FILES} more" if len(bad) >
                                                  NAMED_BAD_FILES else "")
    raise ValueError(f"{sset.source}: {len(bad)} of the {len(files)} image files the scenes use cannot be used: "
                     f"{shown}")


def scene_variants(drawn: list) -> set:
    """The Mitsuba variants the drawn scenes render with (their frames, or a slanted all-in-focus image)."""
    variants = set()
    for d in drawn:
        s = d.spec
        if s.render.renderer == "mitsuba" or ("aif.Y" in s.channels() and not all(p.fronto for p in s.plates())):
            variants.add(s.render.variant)
    return {choose_variant(v) for v in sorted(variants)}  # ValueError naming render.variant


def run_workers(workers: int | None, scheduler: str | None, variants) -> int | None:
    """The local cluster's workers of a run: ``workers`` as given; with neither it nor a scheduler, one for a set
    rendered on a GPU (one device renders its frames one at a time, as a study does), else None (one per core)."""
    if workers is None and scheduler is None and any(v.startswith("cuda") for v in variants):
        return 1
    return workers


def _what_changed(previous: dict, sset: SceneSet, seed: int) -> str:
    """Why a set folder's recorded set is not this run's, as a clause ("; what differs: ..."): the seed, the set
    file's content, the image files its ``files`` keys resolve to (added, removed); empty where the record
    predates what is compared."""
    why = []
    if previous.get("seed") != int(seed):
        why.append(f"the seed ({previous.get('seed')} there, {seed} here)")
    if previous.get("set_text_digest") not in (None, sset.text_digest):
        why.append("the set file's content")
    was = previous.get("set_files")
    if isinstance(was, dict):
        now = sset.place_free_files
        for key in sorted(set(was) | set(now)):
            a, b = set(map(str, was.get(key) or [])), set(map(str, now.get(key) or []))
            parts = [f"{label} {', '.join(repr(f) for f in sorted(fs)[:3])}{' ...' if len(fs) > 3 else ''}"
                     for label, fs in (("added", b - a), ("removed", a - b)) if fs]
            if parts:
                why.append(f"the files of {key}: {'; '.join(parts)}")
    return f"; what differs: {', '.join(why)}" if why else ""


def _entry(d, status: str) -> dict:
    return {"index": d.index, "folder": scene_folder(d.index), "name": d.spec.name, "seed": d.seed,
            "spec_digest": d.spec.digest, "frames": len(d.spec.frame_ids()), "draws": d.draws,
            "scene_type": d.spec.scene_type, "status": status}


def generate(sset: SceneSet, out, *, n: int, seed: int, scenes=None, workers: int | None = None,
             scheduler: str | None = None, overwrite: bool = False, progress: bool = True, stream=None,
             parallel_scenes: int | None = None, on_frame_committed=None) -> dict:
    """Render scenes ``scenes`` (indexes; default all of ``range(n)``) of ``sset`` drawn with ``seed``
    into ``out`` (see the module notes); returns the index document also written to ``OUT/generate.json``
    plus ``"run"`` (``rendered``, ``kept``, ``total`` frames, ``seconds``, ``workers``, ``scheduler``,
    ``frames_per_s``). ``on_frame_committed(index, task, entry)`` runs after each commit."""
    with generating_set(out):  # its scene folders may be written before its index lists them (a grown set)
        return _generate(sset, out, n=n, seed=seed, scenes=scenes, workers=workers, scheduler=scheduler,
                         overwrite=overwrite, progress=progress, stream=stream, parallel_scenes=parallel_scenes,
                         on_frame_committed=on_frame_committed)


def _generate(sset: SceneSet, out, *, n: int, seed: int, scenes, workers, scheduler, overwrite, progress, stream,
              parallel_scenes, on_frame_committed) -> dict:
    from tqdm import tqdm

    out = Path(out)
    stream = stream or sys.stderr
    indexes = list(scenes) if scenes is not None else list(range(n))
    if any(not 0 <= i < n for i in indexes):
        raise UsageError(f"--scenes: indexes must lie in [0, {n}) (--n {n})")
    check_set_out(out)
    previous = read_index(out)
    # the set file and its images moved together (a project folder moved or copied): the same set
    moved = (not overwrite and previous is not None and previous.get("seed") == int(seed)
             and previous.get("set_digest") != sset.digest
             and previous.get("set_place_free_digest") == sset.place_free_digest)
    # this set's own folder, resumed or grown: a file of the user's there (notes.txt) is kept, as with --overwrite,
    # and does not stop the run (it did: every later run of the set needed --overwrite, whose mistyped seed then
    # replaced the set); a new set in a folder of the user's files is still refused
    continuing = previous is not None and previous.get("seed") == int(seed) and (
        previous.get("set_digest") == sset.digest or moved)
    replacing, dropped = None, set()
    if previous is not None and not continuing:  # another set, or this one with another seed
        if not overwrite:
            raise DatasetError(f"--out {str(out)!r} holds scene set {previous.get('name')!r} drawn with seed "
                               f"{previous.get('seed')} (set digest {str(previous.get('set_digest'))[:12]}); this run "
                               f"draws {sset.name!r} with seed {seed} (digest {sset.digest[:12]})"
                               f"{_what_changed(previous, sset, seed)}: use another folder, or --overwrite to "
                               "replace its scenes")
        dropped = {str(e.get("folder")) for e in previous.get("scenes", []) if isinstance(e, dict)} - {
            scene_folder(i) for i in indexes}
        replacing = (f"note: --overwrite: the {len(previous.get('scenes') or [])} scene(s) of set "
                     f"{previous.get('name')!r} drawn with seed {previous.get('seed')} in {str(out)!r} are replaced "
                     f"by this run's (seed {seed})")
        previous = None
    preflight(out, overwrite=overwrite or continuing, error_type=DatasetError)
    if scheduler:
        check_scheduler(scheduler)
    held = int((previous or {}).get("n") or 0)
    if held > n and scenes is None:
        print(f"note: {str(out)!r} holds {held} scenes of this set (--n {held}); this run covers scenes 0-{n - 1} "
              f"(--n {n}) and leaves the others as they are: the set stays the {held} its generate.json lists",
              file=stream, flush=True)
    drawn = draw_scenes(sset, seed, indexes)
    check_image_files(drawn, sset)
    if replacing:  # every check of the new draw passed: it will replace the old one
        print(replacing, file=stream, flush=True)
    if not overwrite:
        drawn = _scenes_to_continue(drawn, out, previous, moved, stream)
    workers = run_workers(workers, scheduler, _check_scenes(drawn, out, sset, overwrite=overwrite))
    entries = {int(e["index"]): e for e in (previous or {}).get("scenes", [])}
    for d in drawn:
        old = entries.get(d.index)
        entries[d.index] = _entry(d, old["status"] if old and old.get("spec_digest") == d.spec.digest else "pending")
    earlier_runs = list((previous or {}).get("runs") or ([previous["run"]] if (previous or {}).get("run") else []))
    doc = {"format": GENERATE_FORMAT, "name": sset.name, "description": sset.description, "source": sset.source,
           "set_digest": sset.digest, "set_place_free_digest": sset.place_free_digest,
           "set_text_digest": sset.text_digest, "set_files": sset.place_free_files, "seed": int(seed),
           "n": max(int(n), int((previous or {}).get("n", 0))),
           "layout": "scene-<index:05d>/: a scene dataset (manifest.json records the resolved spec)",
           "scenes": []}
    index_lock = threading.Lock()
    last_write = [0.0]

    def write_index(force: bool = False):
        with index_lock:
            now = time.perf_counter()
            if not force and now - last_write[0] < INDEX_EVERY_S:
                return
            last_write[0] = now
            doc["scenes"] = [entries[i] for i in sorted(entries)]
            write_json_atomic(out / INDEX, to_jsonable(doc))

    total = sum(len(d.spec.frame_ids()) for d in drawn)
    t0 = time.perf_counter()
    counts = {"rendered": 0, "kept": 0, "scenes_done": 0}
    n_workers = 0
    with output_folder(out, overwrite=overwrite or continuing, error_type=DatasetError, stream=stream):  # one writer
        # the earlier set's scenes this draw does not include: removed where every file is the suite's
        remove_dropped_scenes(out, {f for f in dropped if f.startswith("scene-") and "/" not in f}, stream=stream)
        doc["status"] = "rendering"
        write_index(force=True)
        n_workers = workers

        def record_run(stopped: bool = False):
            seconds = time.perf_counter() - t0
            did = counts["rendered"] > 0  # a run that rendered nothing has no rate (not 0 frames/s)
            doc["run"] = {"scenes": len(drawn), "rendered": counts["rendered"], "kept": counts["kept"], "total": total,
                          "seconds": seconds, "workers": n_workers, "scheduler": scheduler or "LocalCluster",
                          "frames_per_s": counts["rendered"] / seconds if did and seconds > 0 else None,
                          "scenes_per_s": len(drawn) / seconds if did and seconds > 0 and not stopped else None,
                          **({"stopped": True} if stopped else {})}
            # every run's record, the earlier ones kept (a rerun that only checks must not hide the first's timing)
            doc["runs"] = (earlier_runs + [doc["run"]])[-RUNS_KEPT:]

        try:
            with dask_cluster(workers=workers, scheduler=scheduler) as (client, n_workers):
                client.run(install_texture_counter)  # a log of texture generations per worker process
                executor = ClusterExecutor(client.get_executor(pure=False))
                tty = bool(getattr(stream, "isatty", lambda: False)())
                bar = tqdm(total=total, file=stream, disable=not progress, unit="frame", desc="generate",
                           dynamic_ncols=tty, ncols=None if tty else 110, mininterval=0.2 if tty else 0.0,
                           miniters=None if tty else max(1, total // 10),
                           bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} frames [{elapsed}] {postfix}")
                bar_lock = threading.Lock()

                def postfix():
                    el = max(time.perf_counter() - t0, 1e-9)
                    rate = counts["rendered"] / el
                    left = total - counts["rendered"] - counts["kept"]
                    eta = f", {_hms(left / rate)} left" if rate > 0 and left > 0 else ""
                    bar.set_postfix_str(f"scenes {counts['scenes_done']}/{len(drawn)}, {rate:.2f} frames/s{eta}",
                                        refresh=False)

                def job(d):
                    def committed(task, entry):
                        with bar_lock:
                            counts["rendered"] += 1
                            postfix()
                            bar.update(1)
                        if on_frame_committed is not None:
                            on_frame_committed(d.index, task, entry)

                    if entries[d.index]["status"] != "complete":
                        entries[d.index] = {**entries[d.index], "status": "partial"}
                    try:
                        r = render_scene_dataset(d.spec, out / scene_folder(d.index), overwrite=overwrite,
                                                 progress=False, stream=io.StringIO(), workers=n_workers,
                                                 on_frame_committed=committed, executor=executor)
                    except BaseException as exc:
                        # a stop (Ctrl-C, SIGTERM, another scene's failure) cancels the frames in flight: the scene
                        # is partial, resumed by the next run, not failed
                        stop = isinstance(exc, (KeyboardInterrupt, SystemExit, concurrent.futures.CancelledError,
                                                asyncio.CancelledError)) or executor.stopping
                        if not stop:
                            entries[d.index] = {**entries[d.index], "status": "failed",
                                                "error": f"{type(exc).__name__}: {exc}"}
                        raise
                    entries[d.index] = {k: v for k, v in entries[d.index].items() if k != "error"}
                    entries[d.index]["status"] = "complete" if r["rendered"] + r["skipped"] == r["total"] else "partial"
                    with bar_lock:
                        counts["kept"] += r["skipped"]
                        counts["scenes_done"] += 1
                        bar.update(r["skipped"])
                        postfix()
                        bar.refresh()
                    write_index()
                    return r

                min_frames = min(len(d.spec.frame_ids()) for d in drawn) if drawn else 1
                try:
                    run_datasets_in_flight(job, drawn, executor=executor, n_workers=n_workers, min_frames=min_frames,
                                           parallel=parallel_scenes, name="generate-scene")
                finally:
                    bar.close()
                gens = client.run(texture_generations)
            doc["status"] = "complete" if all(entries[d.index]["status"] == "complete" for d in drawn) else "partial"
            record_run()
            doc["texture_generations"] = {str(w): g for w, g in sorted(gens.items())}
        finally:
            if doc.get("status") == "rendering":
                doc["status"] = "stopped"
                record_run(stopped=True)  # what it did before the stop
            write_index(force=True)
    return doc
