"""Benchmark: the cost per frame of a scene dataset's companion channels against its defocused render.

For each scene spec (default: the built-in ``dfd_slanted``, ``dfd_occlusion``, ``dfd_focal_stack``, at
their own resolution and at 256 px) it times, per frame, the stages of
:func:`vtcsuite.render.scene.render_scene_frame`, called here one by one through the lower-level
functions it calls (same arguments, same seeds):

- the defocused image ``Y``: Mitsuba thin lens at the spec's spp as two half-budget renders of one
  loaded scene (scene build + load, half a, half b);
- ``depth.Z`` (:func:`vtcsuite.scenes.geometry.depth_map`), ``coc_px``
  (:func:`~vtcsuite.scenes.geometry.coc_map` of that depth), the all-in-focus ``aif.Y``: the exact
  reference pinhole where every plate is fronto-parallel, else the supersampled reference pinhole
  (:func:`vtcsuite.render.plates_reference.reference_aif`, scene method 2; it was a Mitsuba pinhole render
  at ``render.aif_spp`` before);
- the RGB extra: the spec with its background texture replaced by a colour photograph (scikit-image's
  ``coffee``, written as a PNG to a temporary folder), its frame rendered as a colour dataset renders
  it (RGB film, R, G, B split, RGB all-in-focus, six more EXR channels) minus the same scene rendered
  in luminance, paired in each pass (a difference: its parts can come out <= 0 where colour costs
  nothing measurable);
- the frame truth (:func:`vtcsuite.datasets.scene_frame_truth`) and the EXR write
  (:func:`vtcsuite.datasets.write_exr` of the frame's channels and header, as render_scene_frame
  returns them);
- the whole frame through :func:`~vtcsuite.render.scene.render_scene_frame`, against the sum of the
  stages; on the first frame its channels and header are compared with the stages' bit for bit.

Compile and steady state. Each spec and size starts with Dr.Jit's kernel caches empty (in memory, and a
private on-disk cache folder, ``DRJIT_CACHE_DIR`` in a temporary folder; ``--keep-kernel-cache`` uses
``~/.drjit`` instead, where earlier runs' kernels load without compiling): the first frame traces and
compiles every kernel. Each repeat then renders a frame not rendered before (walking through the
spec's frames: camera advance, focus slices) and the same frame again: "new frame" includes any kernel
compiled for that frame (Dr.Jit bakes the plate transforms, focus distance and aperture into the
kernel), "same frame again" is the steady state with every kernel cached; the number of kernels
compiled is printed, and the fractions are of the "again" seconds. Textures are loaded before the
first frame (a worker pays that once) and Mitsuba is started once (one 4 x 4 render), both outside
the table.

Everything runs in this process with Dr.Jit single-threaded (``drjit.set_thread_count(1)``), as the
dataset workers run. Seconds are this machine's; the fractions of the defocused render are ratios
measured in one run, the figures to compare across machines.

Run: .venv/bin/python benchmarks/bench_channels.py [--repeats N] [--specs NAME ...] [--sizes PX ...]
     [--keep-kernel-cache] [--quick]  (--quick: dfd_slanted at 64 px, 1 repeat)
"""

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from vtcsuite.datasets import scene_frame_truth, write_exr
from vtcsuite.imaging import luminance
from vtcsuite.render.job import frame_seed
from vtcsuite.render.mitsuba_renderer import choose_variant, set_variant
from vtcsuite.render.plates_mitsuba import build_plates_scene
from vtcsuite.provenance import SCENE_AIF_SUPERSAMPLE
from vtcsuite.render.plates_reference import reference_aif
from vtcsuite.render.scene import render_scene_frame
from vtcsuite.scenes.geometry import coc_map, depth_map
from vtcsuite.scenes.scene import load_scene_spec, parse_scene_spec
from vtcsuite.scenes.textures import load_texture_image, load_texture_rgb

SPECS = ("dfd_slanted", "dfd_occlusion", "dfd_focal_stack")
QUICK_SPEC, QUICK_SIZE_PX = "dfd_slanted", 64
#: A companion channel is a "small fraction" of the defocused render below this ratio.
SMALL_FRACTION = 0.10
#: The stages that make the companion channels (the verdict is over these), in table order.
COMPANIONS = ("depth.Z", "coc_px", "aif.Y", "RGB extra", "frame truth", "EXR write")


def kernel_cache_dir() -> Path:
    """Dr.Jit's on-disk kernel cache: ``DRJIT_CACHE_DIR``, else ``~/.drjit``."""
    return Path(os.environ.get("DRJIT_CACHE_DIR") or Path.home() / ".drjit")


def _kernel_files() -> int:
    """How many kernels Dr.Jit's on-disk cache holds (0 where it has none)."""
    d = kernel_cache_dir()
    return sum(1 for _ in d.iterdir()) if d.is_dir() else 0


def empty_kernel_caches(private: bool) -> None:
    """Empty Dr.Jit's in-memory kernel cache, and its on-disk one where it is this run's ``private``
    folder, so that the next render traces and compiles every kernel it needs."""
    import drjit as dr

    dr.flush_kernel_cache()
    if private:
        for f in kernel_cache_dir().iterdir():
            if f.is_file():
                f.unlink()


def mitsuba_halves(mi, plates, cam: dict, *, spp: int, seeds, variant: str, sampler: str, rgb: bool = False,
                   pinhole: bool = False):
    """What :func:`vtcsuite.render.plates_mitsuba.render_plates` does, timed by step: one scene built and
    loaded, rendered once per seed. Returns ``(images, {"build_s", "halves_s", "total_s", "spp"})``."""
    t0 = time.perf_counter()
    scene = mi.load_dict(build_plates_scene(plates, **cam, spp=spp, seed=seeds[0], variant=variant, rgb=rgb,
                                            sampler=sampler, pinhole=pinhole))
    t1 = time.perf_counter()
    images, halves = [], []
    for seed in seeds:
        ta = time.perf_counter()
        img = np.array(mi.render(scene, seed=int(seed)), dtype=np.float32)
        if not rgb and img.ndim == 3:
            img = img[..., 0]
        images.append(img)
        halves.append(time.perf_counter() - ta)
    return images, {"build_s": t1 - t0, "halves_s": halves, "total_s": time.perf_counter() - t0,
                    "spp": int(scene.sensors()[0].sampler().sample_count())}


def warm_up(variant: str) -> float:
    """Seconds to start Mitsuba in this process (plugins, LLVM): one 4 x 4, 1 spp render of a lit
    rectangle, so that the first frame of a spec times its own kernels only."""
    t0 = time.perf_counter()
    mi = set_variant(variant)
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 1},
                          "plate": {"type": "rectangle", "emitter": {"type": "area", "radiance": 1.0},
                                    "to_world": mi.ScalarTransform4f().translate([0, 0, 1])},
                          "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 4, "height": 4},
                                     "sampler": {"type": "independent", "sample_count": 1}}})
    mi.render(scene)
    return time.perf_counter() - t0


def preload_textures(spec) -> float:
    """Seconds to decode or generate ``spec``'s textures, luminance and colour (cached per process, as
    in a dataset worker: its first frame pays this once)."""
    t0 = time.perf_counter()
    for name in spec.texture_names():
        load_texture_image(name)
        load_texture_rgb(name)
    return time.perf_counter() - t0


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _colour_channels(img):
    return {c: np.ascontiguousarray(img[..., k], dtype=np.float32) for k, c in enumerate("RGB")}


class FrameBench:
    """The stages of one scene frame ``(index, slice_index)`` of ``spec``, each callable and timed."""

    def __init__(self, spec, variant: str):
        self.spec, self.variant = spec, variant
        self.mi = set_variant(variant)
        self.ren = spec.data["render"]
        self.W, self.H, self.f = spec.width_px, spec.height_px, spec.focal_length_px

    def cam(self, index, slice_index):
        s = self.spec.kinematics()[index][1]
        return {"width_px": self.W, "height_px": self.H, "f_px": self.f,
                "aperture_radius_mm": self.spec.aperture_radius_mm,
                "focus_distance_mm": self.spec.focus_distances_mm[slice_index], "camera_z_mm": s}

    def defocus(self, plates, index, slice_index, *, rgb=False):
        """The thin-lens halves at the spec's spp and their mean (render_scene_frame's seeds)."""
        ren = self.ren
        seeds = [frame_seed(ren["seed"], f"scene-slice{slice_index}", index),
                 frame_seed(ren["seed"] + 7919, f"scene-slice{slice_index}", index)]
        (a, b), info = mitsuba_halves(self.mi, plates, self.cam(index, slice_index), spp=max(1, int(ren["spp"]) // 2),
                                      seeds=seeds, variant=self.variant, sampler=ren["sampler"], rgb=rgb)
        t0 = time.perf_counter()
        img = 0.5 * (a + b)
        if rgb:
            Y, Ya, Yb = (luminance(x).astype(np.float32) for x in (img, a, b))
        else:
            Y, Ya, Yb = np.asarray(img, dtype=np.float32), a, b
        info["post_s"] = time.perf_counter() - t0
        info["total_s"] += info["post_s"]
        return Y, Ya, Yb, img, info

    def aif(self, plates, index, slice_index, *, rgb=False):
        """The all-in-focus image, as render_scene_frame makes it (scene method 2: noise-free for every
        scene): ``(image, seconds, "exact" | "supersampled")``."""
        cam = self.cam(index, slice_index)
        (img, info), t = _timed(reference_aif, plates, width_px=self.W, height_px=self.H, f_px=self.f,
                                camera_z_mm=cam["camera_z_mm"], rgb=rgb)
        return img, t, info["aif_method"]

    def depth(self, plates, index):
        Z, _ = depth_map(plates, self.W, self.H, self.f, camera_z_mm=self.spec.kinematics()[index][1])
        return Z

    def coc(self, Z, slice_index):
        return coc_map(Z, aperture_radius_mm=self.spec.aperture_radius_mm, f_px=self.f,
                       focus_distance_mm=self.spec.focus_distances_mm[slice_index]).astype(np.float32)


class Stage:
    """One row of the table: the first frame's seconds, then per steady-state repeat the seconds on a
    frame not rendered before (``new_s``: any kernel Dr.Jit compiles for it included) and on the same
    frame rendered again (``again_s``: every kernel cached; the fractions are of these)."""

    def __init__(self, name: str, what: str):
        self.name, self.what, self.first_s, self.new_s, self.again_s = name, what, None, [], []

    @property
    def median_s(self) -> float:
        return statistics.median(self.again_s)

    @property
    def new_median_s(self):
        return statistics.median(self.new_s) if self.new_s else None


STAGES = (
    ("Y", "defocused render: thin lens, 2 x {half} spp, one loaded scene"),
    ("Y build", "  of which scene build + load"),
    ("Y half a", "  of which half a"),
    ("Y half b", "  of which half b"),
    ("plates", "spec.plates() on a fresh spec (once per spec and worker: then cached)"),
    ("depth.Z", "depth_map (ray-plate intersection, numpy)"),
    ("coc_px", "coc_map of depth.Z"),
    ("aif.Y", "{aif}"),
    ("RGB extra", "colour frame minus the same frame in luminance"),
    ("RGB render", "  thin lens RGB film minus luminance film"),
    ("RGB split", "  R, G, B and luminance of the halves"),
    ("RGB aif", "  RGB all-in-focus minus luminance"),
    ("RGB EXR", "  EXR with R, G, B, aif.R, aif.G, aif.B minus without"),
    ("frame truth", "scene_frame_truth (header ground truth)"),
    ("EXR write", "write_exr of the frame's channels, ZIP"),
    ("whole frame", "render_scene_frame (all but the RGB extra), after the stages"),
)


def frame_pass(fb: FrameBench, cb: FrameBench, index: int, slice_index: int, tmp: Path) -> tuple:
    """Every stage of frame ``(index, slice_index)`` once: ``(seconds per stage, arrays, truth)``."""
    spec, i, j = fb.spec, index, slice_index
    plates, t_pl = _timed(parse_scene_spec(spec.data, source=spec.source).plates)  # uncached: a fresh spec
    Y, Ya, Yb, _, info = fb.defocus(plates, i, j)
    Z, t_d = _timed(fb.depth, plates, i)
    coc, t_c = _timed(fb.coc, Z, j)
    aif, t_a, _ = fb.aif(plates, i, j)
    truth, t_t = _timed(scene_frame_truth, spec, i, j, spec_digest=spec.digest, plates=plates)
    # the RGB extra: the colour scene in luminance, then in colour, paired
    cplates = cb.spec.plates()
    _, cYa, cYb, _, linfo = cb.defocus(cplates, i, j, rgb=False)
    _, _, _, cimg, rinfo = cb.defocus(cplates, i, j, rgb=True)
    colour, t_split = _timed(_colour_channels, cimg)
    laif, t_laif, _ = cb.aif(cplates, i, j, rgb=False)
    caif, t_caif, _ = cb.aif(cplates, i, j, rgb=True)
    lum_set = {"Y_a": cYa, "Y_b": cYb, "depth.Z": Z.astype(np.float32), "coc_px": coc, "aif.Y": laif}
    col_set = {**lum_set, **colour, **{f"aif.{c}": v for c, v in _colour_channels(caif).items()}}
    _, t_lexr = _timed(write_exr, tmp / "lum.exr", cYa, truth, extra_channels=lum_set)
    _, t_cexr = _timed(write_exr, tmp / "col.exr", cYa, truth, extra_channels=col_set)
    values = {"Y": info["total_s"], "Y build": info["build_s"], "Y half a": info["halves_s"][0],
              "Y half b": info["halves_s"][1], "plates": t_pl, "depth.Z": t_d, "coc_px": t_c, "aif.Y": t_a,
              "RGB render": (rinfo["total_s"] - rinfo["post_s"]) - (linfo["total_s"] - linfo["post_s"]),
              "RGB split": rinfo["post_s"] + t_split - linfo["post_s"],
              "RGB aif": t_caif - t_laif, "RGB EXR": t_cexr - t_lexr, "frame truth": t_t}
    values["RGB extra"] = values["RGB render"] + values["RGB split"] + values["RGB aif"] + values["RGB EXR"]
    arrays = {"Y": Y, "Y_a": Ya, "Y_b": Yb, "depth.Z": Z.astype(np.float32), "coc_px": coc,
              "aif.Y": np.asarray(aif, dtype=np.float32)}
    return values, arrays, truth


def bench_spec(spec, colour_spec, variant: str, repeats: int, tmp: Path, *, private_cache: bool) -> dict:
    """Time every stage of ``spec``'s frames: the first frame (kernel caches emptied first), then
    ``repeats`` frames, each twice (new, then again), walking through the spec's frame list; the RGB
    extra on ``colour_spec`` (the same scene with a colour background). The whole frame through
    :func:`render_scene_frame` follows each pass; on the first frame its channels and header are
    compared with the stages' bit for bit."""
    fb, cb = FrameBench(spec, variant), FrameBench(colour_spec, variant)
    ids = spec.frame_ids()
    ren = spec.data["render"]
    spp, aif_spp = int(ren["spp"]), int(ren["aif_spp"])
    fronto = all(p.fronto for p in spec.plates())
    aif = ("exact reference pinhole (every plate fronto-parallel)" if fronto else
           f"supersampled reference pinhole, {SCENE_AIF_SUPERSAMPLE} x {SCENE_AIF_SUPERSAMPLE} rays a pixel")
    st = {k: Stage(k, w.format(half=spp // 2, aif=aif)) for k, w in STAGES}
    t_tex = preload_textures(spec) + preload_textures(colour_spec)
    empty_kernel_caches(private_cache)
    n0 = _kernel_files()
    kernels = {"first": 0, "new": [], "again": []}
    mismatch, exr_path = [], tmp / f"{spec.name}_{spec.width_px}.exr"
    for rep in range(repeats + 1):
        i, j = ids[rep % len(ids)]
        passes = ["first"] if rep == 0 else (["new"] if rep < len(ids) else []) + ["again"]
        for name in passes:
            before = _kernel_files()
            values, arrays, truth = frame_pass(fb, cb, i, j, tmp)
            compiled = _kernel_files() - before
            (Yw, extra, attrs), values["whole frame"] = _timed(render_scene_frame, spec, i, j, variant=variant)
            _, values["EXR write"] = _timed(write_exr, exr_path, Yw, attrs, extra_channels=extra)
            if name == "first":
                theirs = {"Y": Yw, **extra}
                mismatch = [k for k in arrays if k in theirs and not np.array_equal(arrays[k], theirs[k])]
                mismatch += [k for k, v in truth.items() if attrs.get(k) != v]
                n_channels, exr_bytes = 1 + len(extra), exr_path.stat().st_size
                kernels["first"] = _kernel_files() - n0
            else:
                kernels[name].append(compiled)
            for k, v in values.items():
                if name == "first":
                    st[k].first_s = v
                else:
                    (st[k].new_s if name == "new" else st[k].again_s).append(v)
    return {"spec": spec, "stages": st, "mismatch": mismatch, "n_channels": n_channels, "exr_bytes": exr_bytes,
            "kernels": kernels, "texture_s": t_tex, "private_cache": private_cache,
            "aif_source": "reference" if fronto else "supersampled", "spp": spp, "aif_spp": aif_spp}


WHY = {
    "depth.Z": "ray-plate intersections over every pixel centre, numpy",
    "coc_px": "one elementwise formula over the depth map",
    "aif.Y reference": "exact pinhole integration, whose cost follows the plates' texture tiles (whole-tile copies "
                       "and products), not the frame size or spp",
    "aif.Y supersampled": "a {ss} x {ss} grid of pinhole rays a pixel through each plate's homography, compiled, "
                          "noise-free",
    "RGB extra": "RGB film and textures, a 3-channel all-in-focus image and six more EXR channels",
    "frame truth": "recomputes the depth and CoC maps over every pixel centre (depth_map) for the header's ranges",
    "EXR write": "ZIP compression of {n_channels} float32 channels ({exr_kib:.0f} KiB)",
}


def _fmt_s(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def report(results: list, repeats: int, startup_s: float) -> None:
    """Print the table, one line per spec and size on kernels and the cross-check, one verdict line each."""
    print(f"Mitsuba start-up in this process (plugins, LLVM; one 4 x 4 render): {startup_s:.3f} s, not in the table")
    n = f"median of {repeats}" if repeats > 1 else "1 repeat"
    print()
    print(f"| spec | px | stage | what | first frame s | new frame s ({n}) | same frame again s ({n}) | "
          "/ defocused render |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        spec, st = r["spec"], r["stages"]
        ref = st["Y"].median_s
        for k, s in st.items():
            print(f"| {spec.name} | {spec.width_px} | {k} | {s.what} | {_fmt_s(s.first_s)} | {_fmt_s(s.new_median_s)} "
                  f"| {s.median_s:.4f} | {100 * s.median_s / ref:.2f} % |")
    print()
    print("Fractions: the same-frame-again seconds over the defocused render's. RGB rows are differences (they "
          "can be <= 0 where colour costs nothing measurable).")
    for r in results:
        spec, st, kn = r["spec"], r["stages"], r["kernels"]
        tag = f"{spec.name} {spec.width_px} px"
        cache = ("in memory and on disk emptied first" if r["private_cache"] else
                 f"in memory emptied first, on disk kept ({kernel_cache_dir()})")
        new = (f"; a new frame: defocused render {st['Y'].new_median_s:.3f} s, {statistics.median(kn['new']):g} "
               "kernel(s) compiled per frame (median)" if kn["new"] else "; one frame only: no new frame")
        parts = sum(st[k].median_s for k in ("Y", "plates", "depth.Z", "coc_px", "aif.Y", "frame truth"))
        print(f"{tag}: textures loaded first ({r['texture_s']:.3f} s, not in the table); first frame: defocused "
              f"render {st['Y'].first_s:.3f} s, {kn['first']} kernel(s) compiled (Dr.Jit's kernel cache {cache})"
              f"{new}; same frame again: {st['Y'].median_s:.3f} s, {max(kn['again'], default=0)} kernel(s) compiled")
        print(f"{tag}: stages' sum {parts:.4f} s, render_scene_frame {st['whole frame'].median_s:.4f} s (ratio "
              f"{parts / st['whole frame'].median_s:.3f}); the timed stages reproduce render_scene_frame's channels "
              "and header bit for bit: " + ("yes" if not r["mismatch"] else f"no ({', '.join(r['mismatch'])})"))
    print()
    for r in results:
        spec, st = r["spec"], r["stages"]
        ref = st["Y"].median_s
        big = [k for k in COMPANIONS if st[k].median_s / ref >= SMALL_FRACTION]
        fmt = {"spp": r["spp"], "aif_spp": r["aif_spp"], "ss": SCENE_AIF_SUPERSAMPLE, "n_channels": r["n_channels"],
               "exr_kib": r["exr_bytes"] / 1024}
        head = (f"{spec.name} {spec.width_px} px: every companion channel a small fraction (< "
                f"{100 * SMALL_FRACTION:.0f} %) of the defocused render:")
        if not big:
            top = max(COMPANIONS, key=lambda k: st[k].median_s)
            print(f"{head} yes (largest {top}, {100 * st[top].median_s / ref:.1f} %)")
        else:
            why = []
            for k in big:
                key = f"aif.Y {r['aif_source']}" if k == "aif.Y" else k
                why.append(f"{k} {100 * st[k].median_s / ref:.1f} % ({WHY[key].format(**fmt)})")
            print(f"{head} no: " + "; ".join(why))


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"need an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"need an integer >= 1, got {text!r}")
    return v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=_positive_int, default=5, help="steady-state frames per spec and size (5)")
    ap.add_argument("--specs", nargs="+", default=list(SPECS), help=f"scene specs (default: {' '.join(SPECS)})")
    ap.add_argument("--sizes", nargs="+", type=_positive_int, default=None,
                    help="square frame sizes, px (default: each spec's own, then 256)")
    ap.add_argument("--keep-kernel-cache", action="store_true",
                    help="use Dr.Jit's own on-disk kernel cache (kernels compiled by earlier runs load from it) "
                         "instead of an empty private one")
    ap.add_argument("--quick", action="store_true",
                    help=f"{QUICK_SPEC} at {QUICK_SIZE_PX} px, 1 repeat (overrides the other options)")
    args = ap.parse_args(argv)
    if args.quick:
        args.specs, args.sizes, args.repeats = [QUICK_SPEC], [QUICK_SIZE_PX], 1
    private = not args.keep_kernel_cache
    with tempfile.TemporaryDirectory(prefix="bench_channels_") as tmp:
        tmp = Path(tmp)
        if private:  # before Dr.Jit starts: it reads DRJIT_CACHE_DIR once
            (tmp / "drjit").mkdir()
            os.environ["DRJIT_CACHE_DIR"] = str(tmp / "drjit")
        try:
            return _run(args, tmp, private)
        finally:
            if private:
                os.environ.pop("DRJIT_CACHE_DIR")
                shutil.rmtree(tmp / "drjit", ignore_errors=True)


def _run(args, tmp: Path, private: bool) -> int:
    import drjit as dr
    from PIL import Image
    from skimage import data

    dr.set_thread_count(1)
    variant = choose_variant("auto")
    print(f"Dr.Jit single-threaded (drjit.set_thread_count(1), as the dataset workers), in this process; Mitsuba "
          f"{variant}; kernel cache {'private, empty at each spec' if private else kernel_cache_dir()}. Seconds are "
          "this machine's; compare the fractions (ratios measured in one run).")
    startup_s = warm_up(variant)
    results = []
    png = tmp / "coffee.png"
    Image.fromarray(data.coffee()).save(png)
    for name in args.specs:
        base = load_scene_spec(name)
        for px in dict.fromkeys(args.sizes or [base.width_px, 256]):
            same = (px, px) == (base.width_px, base.height_px)
            spec = base if same else base.with_overrides({"camera.resolution_px": [px, px]})
            colour = spec.with_overrides({"background.texture": str(png)})
            results.append(bench_spec(spec, colour, variant, args.repeats, tmp, private_cache=private))
    report(results, args.repeats, startup_s)
    bad = [f"{r['spec'].name} {r['spec'].width_px} px" for r in results if r["mismatch"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
