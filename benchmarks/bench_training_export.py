"""Training shards against the per-frame npz export, and the training-set loader's opening costs.

Renders N still scene datasets (one fronto-parallel plate, the reference renderer in-process, a
focal stack of S slices at W px; 128 px and 5 slices by default, the issue's target scene), then
times, in one run so the figures compare on one machine state:

- ``TrainingSet`` first (on datasets never opened): construction and ``len`` (folder listing, one
  manifest read per scene), ``open()`` (every scene opened with ``open_frames``, verified in full), a
  second set's ``open()`` (a re-open), and reading every sample;
- ``vtcsuite export --format npz`` of each dataset (one call per dataset, as before: the baseline),
- ``export_shards`` of the whole folder (one call), per scene, and the ratio.

Usage: ``python benchmarks/bench_training_export.py [--scenes 8] [--width 128] [--slices 5]``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from vtcsuite.export import export_dataset
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.scenes.scene import parse_scene_spec
from vtcsuite.training import TrainingSet, export_shards


def _spec(texture: str, width: int, slices: int, k: int):
    focus = list(np.geomspace(200.0, 900.0, slices).round(2))
    return parse_scene_spec({
        "name": f"bench{k}", "kind": "scene",
        "camera": {"resolution_px": [width, width], "fov_x_deg": 30.0, "aperture_radius_mm": 6.0,
                   "focus_distances_mm": focus},
        "background": {"texture": texture, "distance_mm": 300.0 + 50.0 * k},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 3, "grid": [2, 2]}}, source=f"bench{k}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--slices", type=int, default=5)
    a = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="bench-training-"))
    try:
        rng = np.random.default_rng(0)
        tex = base / "tex.png"
        Image.fromarray((rng.random((256, 256)) * 255).astype(np.uint8)).save(tex)
        t = time.perf_counter()
        for k in range(a.scenes):
            render_scene_dataset(_spec(str(tex), a.width, a.slices, k).check_textures(), base / "set" / f"scene-{k:05d}",
                                 progress=False)
        render_s = time.perf_counter() - t
        t = time.perf_counter()
        ts = TrainingSet(base / "set")
        n = len(ts)
        ctor_s = time.perf_counter() - t
        t = time.perf_counter()
        ts.open()
        first_open_s = time.perf_counter() - t
        t = time.perf_counter()
        TrainingSet(base / "set").open()
        reopen_s = time.perf_counter() - t
        t = time.perf_counter()
        for i in range(n):
            ts[i]
        read_s = (time.perf_counter() - t) / n
        t = time.perf_counter()
        for k in range(a.scenes):
            export_dataset(base / "set" / f"scene-{k:05d}", base / "npz" / f"scene-{k:05d}", fmt="npz")
        npz_s = (time.perf_counter() - t) / a.scenes
        t = time.perf_counter()
        r = export_shards(base / "set", base / "shards", shard_size="256MB")
        shard_s = (time.perf_counter() - t) / a.scenes
        assert n == r["n_samples"] == a.scenes
        print(f"{a.scenes} scenes of {a.slices} slices at {a.width} x {a.width} px (rendered in {render_s:.2f} s)")
        print(f"npz export, one call per dataset: {1e3 * npz_s:8.1f} ms per scene")
        print(f"shard export, one call for all:   {1e3 * shard_s:8.1f} ms per scene   "
              f"(ratio npz / shards = {npz_s / shard_s:.2f}; {r['n_shards']} shard(s), "
              f"{sum(s['size_bytes'] for s in r['shards']) / a.scenes / 1e6:.2f} MB per sample)")
        print(f"TrainingSet() and len: {1e3 * ctor_s:.2f} ms for the {a.scenes}; open() (every scene opened and "
              f"verified, the first time): {1e3 * first_open_s / a.scenes:.1f} ms per scene; a second set's open(): "
              f"{1e3 * reopen_s / a.scenes:.1f} ms per scene; a sample: {1e3 * read_s:.1f} ms")
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
