"""Time to the first frame of a large image texture, and the per-machine cache of library textures.

1. A 4096 x 4096 16-bit RGB PNG (the pattern of ``bench_texture_memory.py``) rendered through ``vtcsuite
   render --renderer reference`` (one 128 px frame after another) under ``/usr/bin/time -v``: the time from
   the command's start to its first committed frame (the frame file's modification time), the whole
   command's wall time and its peak RSS; and, in this process, where the time before the first frame goes
   (decode + luminance + value checks, SHA-256, spectral slope, the repeated look-ups that are now cached).
   A second render of the same image (another dataset) with the per-machine record cache warm.
2. The library textures that cost most to generate (pebbles, noise_b100): generated, then read back from
   the cache (``$VTCSUITE_CACHE_DIR``, a temporary folder here), bit-identical.

    python benchmarks/bench_texture_load.py

Timings on a shared machine vary about 2x: compare the figures of one run with each other.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from bench_texture_memory import SPEC, VTC


def first_frame(tex: Path, work: Path, env: dict, out_name: str = "ds") -> dict:
    spec = work / "spec.toml"
    spec.write_text(SPEC.format(tex=tex))
    out = work / out_name
    t0 = time.time()
    p = subprocess.run(["/usr/bin/time", "-v", *VTC, "render", str(spec), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=REPO, env=env)
    wall = time.time() - t0
    if p.returncode:
        raise SystemExit(f"render failed ({p.returncode}):\n{p.stderr[-2000:]}")
    frames = sorted(out.glob("frames/*/*.exr"), key=lambda f: f.stat().st_mtime)
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1)) / 1024
    return {"first_frame_s": frames[0].stat().st_mtime - t0, "wall_s": wall, "rss_mb": rss, "frames": len(frames)}


def in_process_breakdown(tex: Path) -> dict:
    """Seconds of each step before the first frame, run here (after the imports)."""
    from vtcsuite.fileio import sha256_file
    from vtcsuite.scenes import textures as T

    out = {}
    t = time.perf_counter()
    sha256_file(tex)
    out["sha256 (one read)"] = time.perf_counter() - t
    t = time.perf_counter()
    T.load_texture_image(str(tex))
    out["decode + luminance + value checks"] = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(10):
        T.load_texture_image(str(tex))
        T.texture_sha256(str(tex))
    out["10 further look-ups (cached)"] = time.perf_counter() - t
    lum = T.load_texture_image(str(tex))
    t = time.perf_counter()
    T.spectral_slope_mirrored(lum)
    out["spectral slope (what the record costs without the per-machine cache)"] = time.perf_counter() - t
    t = time.perf_counter()
    T.texture_info(str(tex))
    out["texture record with the record cache warm (the renders above filled it)"] = time.perf_counter() - t
    return out


def cache_figures() -> list:
    from vtcsuite.scenes import textures as T

    rows = []
    for name in ("pebbles", "noise_b100"):
        t = time.perf_counter()
        gen = T._cached_procedural(name)  # absent: generated and written
        t_gen = time.perf_counter() - t
        t = time.perf_counter()
        hit = T._cached_procedural(name)
        t_hit = time.perf_counter() - t
        rows.append((name, t_gen, t_hit, bool(np.array_equal(gen, hit) and np.array_equal(hit, T.TEXTURES[name].make()))))
    return rows


def main() -> int:
    import bench_texture_memory as btm

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        env = {**os.environ, "VTCSUITE_CACHE_DIR": str(work / "cache")}
        os.environ["VTCSUITE_CACHE_DIR"] = str(work / "cache")
        tex = work / "tex4096.png"
        btm.write_png(tex, 4096)
        print(f"4096^2 16-bit RGB PNG, {tex.stat().st_size / 2**20:.0f} MB")
        t = time.time()
        subprocess.run([*VTC, "--help"], capture_output=True, cwd=REPO, env=env)
        print(f"interpreter + `vtcsuite --help` (the floor of any command): {time.time() - t:.2f} s")
        for label, out_name in (("cold cache", "ds"), ("record cached (a second dataset of the same image)", "ds2")):
            r = first_frame(tex, work, env, out_name)
            print(f"vtcsuite render --renderer reference, {label}: first frame {r['first_frame_s']:.2f} s after the "
                  f"command started (interpreter and imports included), {r['frames']} frames in {r['wall_s']:.2f} s, "
                  f"peak RSS {r['rss_mb']:.0f} MB")
        for step, s in in_process_breakdown(tex).items():
            print(f"  {step}: {s:.2f} s")
        for name, t_gen, t_hit, same in cache_figures():
            print(f"library texture {name}: generated {t_gen:.2f} s, from the cache {t_hit:.3f} s, bit-identical: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
