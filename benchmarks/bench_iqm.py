"""Benchmark: median time of vtcsuite.analysis.iqm on a 640x480 float32 frame, one core.

Target: at most 5 ms, while staying within 1e-6 (relative) of the direct float64
definition. Run: .venv/bin/python benchmarks/bench_iqm.py [--repeats N]
"""

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from vtcsuite.analysis import iqm, iqm_reference  # noqa: E402

TARGET_MS = 5.0


def median_ms(fn, repeats):
    fn()  # warm-up (JIT compile or cache load)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=51)
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    except (AttributeError, OSError):
        pass
    rng = np.random.default_rng(0)
    frames = {
        "uniform noise": rng.random((480, 640), dtype=np.float32),
        "blurred, on a pedestal": (ndimage.gaussian_filter(rng.random((480, 640)), 4) + 10).astype(np.float32),
    }
    ok = True
    for name, img in frames.items():
        t_fast = median_ms(lambda: iqm(img), args.repeats)
        t_ref = median_ms(lambda: iqm_reference(img), max(3, args.repeats // 10))
        rel = abs(iqm(img) / iqm_reference(img) - 1)
        ok &= t_fast <= TARGET_MS and rel <= 1e-6
        print(f"iqm 640x480 float32 [{name}]: median {t_fast:.2f} ms (target <= {TARGET_MS} ms); "
              f"direct numpy definition {t_ref:.1f} ms; relative difference {rel:.1e} (target <= 1e-6)")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
