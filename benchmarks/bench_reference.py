"""Benchmark: frames/s of the reference renderer (render/reference.py) against its previous version.

Cases: every library texture in its default tiling, and a 4096 x 4096 image texture (1/f noise
written to a temporary 16-bit PNG and read back as a file texture) with tilings ``mirror`` (the
default of files), ``repeat`` and ``none``; the paper spec (256 x 256 px, 900 -> 210 mm in 10 mm
steps, blur up to 14.9 px). Per case: frames/s of the current renderer over all 70 distances (the
fastest of ``--repeats`` passes) and the share of it spent in step 1 (the pinhole pixel
integrals); then, on every ``--old-every``-th distance, frames/s of the previous renderer
(``legacy_render_reference`` below: a frozen copy of render/reference.py as of commit 333c98b,
whose sparse products run over the whole tile, the 2H x 2W mirrored tile for ``mirror``) and of
the current one on the same frames, interleaved frame by frame, their ratio measured in the same
run, and the largest |difference| of their float32 frames (the disc convolution changed on purpose
after that version; the pinhole integrals are bit-identical, tests/test_reference_speed.py). Machines differ:
compare ratios, and frames/s only within one run. Every step runs on one thread (the compiled
kernel is serial, the FFT and the sparse products single-threaded). The target: at
least 20 frames/s in every case. tests/test_reference_speed.py imports the frozen previous
renderer from here (importing runs nothing).

``--accuracy`` prints, instead, the IQM of the renderer and of the previous method against a brute
force (the previous method on a grid 8 times finer, averaged back to pixels) for every library
texture at 230-900 mm (paper camera at 128 px, texel fixed), the comparison behind render/reference.py's
docstring.

Run: .venv/bin/python benchmarks/bench_reference.py [--old-every N] [--repeats N] [--no-old] [--textures a,b,...]
     .venv/bin/python benchmarks/bench_reference.py --accuracy [--textures a,b,...]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.signal import fftconvolve

from vtcsuite.render.reference import pinhole_pixel_integrals, render_reference
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import TEXTURES, default_tiling, load_texture_image, power_law_noise, texture_layout

TARGET_FPS = 20.0
BIG_TEXELS = 4096


# -- the previous renderer, frozen (render/reference.py at 333c98b): the oracle ------------------------
def _legacy_tent_cdf(s):
    s = np.clip(s, -1.0, 1.0)
    return np.where(s < 0, 0.5 * (s + 1) ** 2, 1 - 0.5 * (1 - s) ** 2)


def legacy_tent_weights(edges_texel, n_texels, *, wrap="repeat"):
    """The previous ``tent_weights``: a Python loop per pixel."""
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"wrap must be 'repeat' or 'clamp', got {wrap!r}")
    e = np.asarray(edges_texel, dtype=np.float64)
    rows, cols, vals = [], [], []
    for i in range(e.size - 1):
        x0, x1 = e[i], e[i + 1]
        k = np.arange(math.floor(x0 - 1.5), math.ceil(x1 + 0.5) + 1)
        c = k + 0.5
        w = _legacy_tent_cdf(x1 - c) - _legacy_tent_cdf(x0 - c)
        keep = w > 0
        rows.append(np.full(keep.sum(), i))
        cols.append(np.mod(k[keep], n_texels) if wrap == "repeat" else np.clip(k[keep], 0, n_texels - 1))
        vals.append(w[keep] / (x1 - x0))
    m = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(e.size - 1, n_texels))
    m.sum_duplicates()
    return m


def legacy_disc_kernel(radius_px, *, supersample=16):
    """The previous ``disc_kernel`` (uncached)."""
    if radius_px < 1e-6:
        return np.ones((1, 1))
    h = int(math.ceil(radius_px + 0.5))
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    grid = np.arange(-h, h + 1)
    xs = (grid[:, None] + sub[None, :]).ravel()
    inside = (xs[:, None] ** 2 + xs[None, :] ** 2) <= radius_px**2
    k = inside.reshape(2 * h + 1, supersample, 2 * h + 1, supersample).mean(axis=(1, 3))
    return k / k.sum()


def legacy_pinhole(spec, texture, R_mm, *, tiling=None, offset_mm=None):
    """The previous step 1: ``(pin, pad, sigma)``, the float64 padded pinhole pixel integrals
    ``Ay @ (Ax @ T.T).T`` over the whole tile (the checks of the previous version included)."""
    tgt = spec.data["target"]
    if any(tgt["slant_deg"]):
        raise ValueError("the reference renderer needs a fronto-parallel plane, got "
                         f"target.slant_deg={tgt['slant_deg']!r}")
    tiling = tiling or tgt.get("tiling") or "repeat"
    dx, dy = (float(v) for v in (tgt["offset_mm"] if offset_mm is None else offset_mm))
    if not (math.isfinite(dx) and math.isfinite(dy)):
        raise ValueError(f"offset_mm must be finite, got [{dx!r}, {dy!r}]")
    W, H = spec.width_px, spec.height_px
    f_px = spec.focal_length_px
    sigma = float(spec.blur_radius_px(R_mm))
    pad = int(math.ceil(sigma + 0.5)) + 1
    mm_per_px = R_mm / f_px
    texel = spec.texel["texel_mm"]
    half_view = (0.5 * max(W, H) + pad) * mm_per_px
    if half_view > 0.5 * spec.size_mm:
        raise ValueError(f"target.size_mm = {spec.size_mm:.1f} does not cover the view plus blur at R = {R_mm} mm "
                         f"(needs {2 * half_view:.1f} mm)")
    layout = texture_layout(texture, tiling)
    n_rows, n_cols = layout.tile.shape
    c_row, c_col = layout.centre_texel
    if tiling == "none":
        hx, hy = (0.5 * W + pad) * mm_per_px, (0.5 * H + pad) * mm_per_px
        w_mm, h_mm = n_cols * texel, n_rows * texel
        if abs(dx) + hx > 0.5 * w_mm or abs(dy) + hy > 0.5 * h_mm:
            raise ValueError(f"target.tiling = 'none': the texture image ({w_mm:.1f} x {h_mm:.1f} mm) does not cover "
                             f"the view plus blur at R = {R_mm} mm ({2 * hx:.1f} x {2 * hy:.1f} mm) around "
                             f"offset [{dx:g}, {dy:g}] mm")
    cx = (np.arange(-pad, W + pad + 1) - 0.5 * W) * mm_per_px / texel + (c_col + dx / texel)
    cy = (np.arange(-pad, H + pad + 1) - 0.5 * H) * mm_per_px / texel + (c_row + dy / texel)
    Ax = legacy_tent_weights(cx, n_cols, wrap=layout.wrap)
    Ay = legacy_tent_weights(cy, n_rows, wrap=layout.wrap)
    T = np.asarray(layout.tile, dtype=np.float64)
    return Ay @ (Ax @ T.T).T, pad, sigma


def legacy_render_reference(spec, texture, R_mm, *, radiance_scale=None, tiling=None, offset_mm=None):
    """The previous ``render_reference``."""
    pin, pad, sigma = legacy_pinhole(spec, texture, R_mm, tiling=tiling, offset_mm=offset_mm)
    img = fftconvolve(pin, legacy_disc_kernel(sigma), mode="same") if sigma >= 1e-6 else pin
    tgt = spec.data["target"]
    scale = float(tgt["radiance"] if radiance_scale is None else radiance_scale)
    W, H = spec.width_px, spec.height_px
    return (scale * img[pad:pad + H, pad:pad + W]).astype(np.float32)


# -- timing ---------------------------------------------------------------------------------------
def best_seconds_per_frame(fn, spec, tex, distances, tiling, repeats):
    """Seconds per frame of ``fn`` over ``distances``: the fastest of ``repeats`` passes (after one
    warm-up frame: JIT cache load, kernel cache), the least disturbed by other work on the machine."""
    fn(spec, tex, distances[0], tiling=tiling)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for R in distances:
            fn(spec, tex, R, tiling=tiling)
        best = min(best, time.perf_counter() - t0)
    return best / len(distances)


def old_against_new(spec, tex, distances, tiling):
    """``(old s/frame, new s/frame, max |old - new|)``, the two renderers interleaved frame by frame
    so that both see the same machine load."""
    render_reference(spec, tex, distances[0], tiling=tiling)
    t_old = t_new = 0.0
    diff = 0.0
    for R in distances:
        t0 = time.perf_counter()
        a = legacy_render_reference(spec, tex, R, tiling=tiling)
        t1 = time.perf_counter()
        b = render_reference(spec, tex, R, tiling=tiling)
        t2 = time.perf_counter()
        t_old += t1 - t0
        t_new += t2 - t1
        diff = max(diff, float(np.max(np.abs(a.astype(np.float64) - b))))
    return t_old / len(distances), t_new / len(distances), diff


def write_big_texture(folder: Path) -> Path:
    """A 4096 x 4096 16-bit PNG of 1/f noise (values in [0.05, 0.95])."""
    import skimage.io

    img = power_law_noise(1.0, seed=4096, n=BIG_TEXELS)
    img = 0.05 + 0.9 * (img - img.min()) / (img.max() - img.min())
    path = folder / f"noise_{BIG_TEXELS}.png"
    skimage.io.imsave(path, np.round(img * 65535).astype(np.uint16), check_contrast=False)
    return path


def accuracy(names, *, resolution_px=128, fine=8, distances_mm=(230.0, 300.0, 400.0, 600.0, 900.0)):
    """IQM of render_reference (and of the previous method) / IQM of the brute force, per texture and distance."""
    from scipy.signal import fftconvolve

    from vtcsuite.analysis.iqm import iqm
    from vtcsuite.render.reference import disc_kernel

    base = load_spec("paper").with_overrides({"camera.resolution_px": [resolution_px, resolution_px]})
    base = base.with_overrides({"target.texel_mm": float(base.texel["texel_mm"])})
    q = base.data["iqm"]

    def I(img):
        return iqm(np.asarray(img, np.float64), Lc=q["Lc"], Lr=q["Lr"], window=q["window_fraction"])

    n = resolution_px
    print(f"IQM / IQM(brute force: previous method on a {fine}x finer grid), paper camera at {n} px, texel "
          f"{base.texel['texel_mm']:.4g} mm; 'new' = render_reference, 'old' = disc cell areas on the pixel grid")
    print(f"{'texture':<14} " + " ".join(f"{f'{R:g} mm new':>12} {'old':>8}" for R in distances_mm))
    worst_new = worst_old = 0.0
    for name in names:
        tex, tiling = load_texture_image(name), default_tiling(name)
        cells = []
        for R in distances_mm:
            pin, pad, sigma = pinhole_pixel_integrals(base, tex, R, tiling=tiling, supersample=fine)
            b = fftconvolve(pin, disc_kernel(fine * sigma), mode="same") if sigma >= 1e-6 else pin
            b = b[pad * fine:(pad + n) * fine, pad * fine:(pad + n) * fine].reshape(n, fine, n, fine).mean(axis=(1, 3))
            new = render_reference(base, tex, R, tiling=tiling)
            old = legacy_render_reference(base, tex, R, tiling=tiling)
            e_new, e_old = I(new) / I(b) - 1, I(old) / I(b) - 1
            worst_new, worst_old = max(worst_new, abs(e_new)), max(worst_old, abs(e_old))
            cells.append(f"{e_new:+12.2%} {e_old:+8.2%}")
        print(f"{name:<14} " + " ".join(cells), flush=True)
    print(f"largest |error|: new {worst_new:.2%}, old {worst_old:.2%}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--accuracy", action="store_true", help="IQM against a brute force instead of timings")
    ap.add_argument("--old-every", type=int, default=10, help="time the previous renderer on every N-th distance")
    ap.add_argument("--no-old", action="store_true", help="time the current renderer only")
    ap.add_argument("--repeats", type=int, default=3, help="passes over the distances; the fastest counts")
    ap.add_argument("--textures", default=None, help="comma-separated library textures (default: all)")
    args = ap.parse_args()
    if args.accuracy:
        accuracy(args.textures.split(",") if args.textures else list(TEXTURES))
        return
    spec = load_spec("paper")
    distances = spec.distances_mm
    sub = distances[::args.old_every]
    names = args.textures.split(",") if args.textures else list(TEXTURES)
    print(f"reference renderer, paper spec {spec.width_px}x{spec.height_px}, {len(distances)} distances "
          f"{distances[0]:g} -> {distances[-1]:g} mm (blur {spec.blur_radius_px(distances[0]):.1f} -> "
          f"{spec.blur_radius_px(distances[-1]):.1f} px); old on {len(sub)} of them; one thread")
    head = (f"{'texture':<22} {'tiling':<7} {'texels':>10} {'new f/s':>8} {'pinhole':>8} | {'old f/s':>8} "
            f"{'new f/s':>8} {'speed-up':>8} {'max|diff|':>9}")
    print(head)
    print("-" * len(head))
    worst = math.inf
    with tempfile.TemporaryDirectory() as tmp:
        cases = [(n, load_texture_image(n), default_tiling(n)) for n in names]
        big = str(write_big_texture(Path(tmp)))
        big_img = load_texture_image(big)
        cases += [(f"file {BIG_TEXELS}^2 PNG", big_img, t) for t in ("mirror", "repeat", "none")]
        for name, tex, tiling in cases:
            s_new = best_seconds_per_frame(render_reference, spec, tex, distances, tiling, args.repeats)
            s_pin = best_seconds_per_frame(pinhole_pixel_integrals, spec, tex, distances, tiling, args.repeats)
            worst = min(worst, 1 / s_new)
            line = (f"{name:<22} {tiling:<7} {'x'.join(map(str, tex.shape)):>10} {1 / s_new:8.1f} "
                    f"{100 * s_pin / s_new:7.0f}%")
            if not args.no_old:
                s_old, s_sub, diff = old_against_new(spec, tex, sub, tiling)
                line += f" | {1 / s_old:8.2f} {1 / s_sub:8.1f} {s_old / s_sub:7.1f}x {diff:9.2g}"
            print(line, flush=True)
    verdict = "met" if worst >= TARGET_FPS else "NOT met"
    print(f"slowest case: {worst:.1f} frames/s (target >= {TARGET_FPS:g}: {verdict}); "
          "'pinhole' = share of the frame time in step 1 (pinhole_pixel_integrals), the rest is the disc "
          "convolution, the crop and the spec's checks")


if __name__ == "__main__":
    main()
