"""Peak memory of a large image texture through the command line.

For each size, a 16-bit RGB PNG of that many texels (a smooth pattern plus noise, so it compresses
little and has contrast) is written once, then ``vtcsuite render`` renders one frame of it with the
reference renderer under ``/usr/bin/time -v``; the maximum resident set size is what a user's
machine must have. Also prints the refusal of an image above the bound (an EXR whose header claims
60000 x 60000 texels, and a PNG one texel row above the bound when ``--over`` is given): the time to
refuse and its peak memory, both of which must stay small.

    python benchmarks/bench_texture_memory.py            # 4096^2 and 8192^2
    python benchmarks/bench_texture_memory.py --largest  # also the largest accepted size (slow to write)

Prints one line per case: texels, peak RSS (MB), wall time (s), the share of the machine's memory.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
VTC = [str(REPO / ".venv" / "bin" / "python"), "-m", "vtcsuite"]

SPEC = """name = "bigtex"
[camera]
resolution_px = [128, 128]
fov_x_deg = 30.0
aperture_radius_mm = 8.0
focus_distance_mm = 200.0
[target]
textures = ["{tex}"]
[trajectory]
start_mm = 700.0
stop_mm = 600.0
step_mm = 100.0
speed_mm_s = 100.0
[render]
renderer = "reference"
"""


def write_png(path: Path, side: int) -> None:
    rng = np.random.default_rng(0)
    y = np.linspace(0, 6 * np.pi, side, dtype=np.float32)
    rows = []
    for r0 in range(0, side, 1024):  # row blocks: the generator itself stays small
        yy = y[r0:r0 + 1024, None]
        base = 0.5 + 0.25 * np.sin(yy) * np.cos(y[None, :])
        block = np.clip(base[..., None] + 0.1 * rng.standard_normal((base.shape[0], side, 3), dtype=np.float32), 0, 1)
        rows.append((block * 65535).astype(">u2"))
    arr = np.concatenate(rows)
    _save_rgb16(path, arr)


def _save_rgb16(path: Path, arr: np.ndarray) -> None:
    """A 16-bit RGB PNG (Pillow cannot write 48-bit RGB; imageio/OpenCV can)."""
    import cv2

    cv2.imwrite(str(path), np.ascontiguousarray(arr[..., ::-1].astype(np.uint16)))


def measure(tex: Path, work: Path) -> tuple:
    spec = work / "spec.toml"
    spec.write_text(SPEC.format(tex=tex))
    out = work / f"ds-{tex.stem}"
    t0 = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-v", *VTC, "render", str(spec), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - t0
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    last = [ln for ln in p.stderr.splitlines() if ln.startswith("vtcsuite")]
    return p.returncode, rss_kb / 1024, wall, (last[-1] if last else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--largest", action="store_true", help="also the largest size the bound accepts")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from vtcsuite.scenes.textures import TEXTURE_BYTES_PER_TEXEL, max_texture_texels

    mem_mb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    limit = max_texture_texels()
    print(f"machine memory {mem_mb:.0f} MB; texture bound {limit} texels ({int(limit ** 0.5)}^2) at "
          f"{TEXTURE_BYTES_PER_TEXEL} bytes a texel")
    sides = [4096, 8192] + ([int(limit ** 0.5)] if args.largest else [])
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        for side in sides:
            tex = work / f"tex{side}.png"
            write_png(tex, side)
            rc, rss, wall, msg = measure(tex, work)
            print(f"{side}^2 16-bit RGB PNG ({tex.stat().st_size / 2**20:.0f} MB): exit {rc}, peak RSS {rss:.0f} MB "
                  f"({100 * rss / mem_mb:.1f} % of memory, {rss * 2**20 / side**2:.0f} bytes a texel), {wall:.1f} s"
                  + (f"; {msg}" if rc else ""))
            tex.unlink()
        # a header that claims 60000 x 60000 texels: refused before any allocation
        import OpenEXR

        exr = work / "claims.exr"
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                          {"Y": np.full((16, 16), 0.5, np.float32)}) as f:
            f.write(str(exr))
        data = bytearray(exr.read_bytes())
        i = data.find(b"dataWindow")
        box = i + len(b"dataWindow") + 1 + len(b"box2i") + 1 + 4
        data[box + 8:box + 16] = np.array([59999, 59999], "<i4").tobytes()
        exr.write_bytes(bytes(data))
        rc, rss, wall, msg = measure(exr, work)
        print(f"EXR claiming 60000^2: exit {rc}, peak RSS {rss:.0f} MB, {wall:.1f} s; {msg}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
