"""Benchmark: ms per stereo pair for each matcher of vtcsuite.analysis.stereo_matching, and its errors.

A synthetic rectified pair per resolution (60 x 64, 120 x 128, 480 x 512): a band-limited analytic
texture (a sum of sinusoids, radial frequency 0.04..0.3 cycles/px) seen on a slanted plane,
``d = 4 s + 0.05 x + 0.1 y`` px with ``s = cols / 128`` (so the disparity scales with the
resolution like a pyramid level's: 2..11 px at 60 x 64, 4..22 px at 120 x 128, 16..90 px at 480 x 512), right image sampled exactly at the shifted
coordinates. Timing: median over ``--repeats`` runs of the noise-free pair, OpenCV on one thread
(numpy / scipy are single-threaded here); on a shared machine the load shows in the medians. Errors: over ``--realisations`` pairs with white noise ``--sigma-n`` (image units; texture
std 0.1), :func:`disparity_statistics` on the pixels whose window and match lie inside the images:
modal per-pixel std, mean and RMS of the systematic error, valid fraction, error autocorrelation at
lag 1 px in x and y. Run: .venv/bin/python benchmarks/bench_stereo_match.py [--repeats N]
"""

import argparse
import functools
import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2
import numpy as np

from vtcsuite.analysis.stereo_matching import MATCHERS, disparity_statistics

SIZES = ((60, 64), (120, 128), (480, 512))
BAND_CYCLES_PER_PX = (0.04, 0.3)
N_WAVES = 200
AMPLITUDE = 0.1


def synthetic_pair(rows, cols, seed=0):
    """(left, right, truth disparity px, max_disparity_px) for the slanted plane of the docstring."""
    rng = np.random.default_rng(seed)
    k = 2 * np.pi * rng.uniform(*BAND_CYCLES_PER_PX, N_WAVES)
    theta = rng.uniform(0, np.pi, N_WAVES)
    kx, ky, phi = k * np.cos(theta), k * np.sin(theta), rng.uniform(0, 2 * np.pi, N_WAVES)
    a = AMPLITUDE * math.sqrt(2.0 / N_WAVES)
    y, x = np.mgrid[0:rows, 0:cols].astype(float)

    def T(X):
        out = np.full(X.shape, 0.5)
        for j in range(N_WAVES):
            out += a * np.cos(kx[j] * X + ky[j] * y + phi[j])
        return out

    s = cols / 128
    A, B, C = 4.0 * s, 0.05, 0.1  # slopes in px/px are the same at every level
    truth = A + B * x + C * y
    right = T((x + A + C * y) / (1 - B))
    return T(x), right, truth, math.ceil(1.25 * truth.max())


def median_ms(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--realisations", type=int, default=12, help="noisy pairs per size for the error statistics")
    ap.add_argument("--sigma-n", type=float, default=0.01, help="image noise std (image units)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"opencv {cv2.__version__}, numpy {np.__version__}; sigma_n = {args.sigma_n}, texture std {AMPLITUDE}")
    print(f"{'size':>9} {'matcher':>7} {'max_d':>5} {'ms/pair':>8} {'valid':>6} {'mode std':>9} {'median std':>10} "
          f"{'mean bias':>9} {'rms bias':>8} {'rms dbias':>9} {'rho_x(1)':>8} {'rho_y(1)':>8}")
    for rows, cols in SIZES:
        left, right, truth, d_max = synthetic_pair(rows, cols)
        margin = 5
        valid = np.zeros(truth.shape, bool)
        valid[margin:-margin, math.ceil(truth.max()) + margin + 1:-margin] = True
        n_real = max(3, args.realisations if rows <= 120 else args.realisations // 2)
        rng = np.random.default_rng(1)
        noisy = [(left + args.sigma_n * rng.standard_normal(left.shape),
                  right + args.sigma_n * rng.standard_normal(left.shape)) for _ in range(n_real)]
        for name, matcher in MATCHERS.items():
            ms = median_ms(functools.partial(matcher, left, right, max_disparity_px=d_max),
                           args.repeats if rows <= 120 else max(1, args.repeats // 3))
            stack = np.stack([matcher(L, R, max_disparity_px=d_max) for L, R in noisy])
            st = disparity_statistics(stack, truth, valid, max_lag_px=1)
            sy = st["systematic"]
            print(f"{rows:>4}x{cols:<4} {name:>7} {d_max:>5} {ms:>8.2f} {st['valid_fraction']:>6.3f} "
                  f"{st['std_mode_px']:>9.4f} {st['std_median_px']:>10.4f} {sy['mean_px']:>+9.4f} {sy['rms_px']:>8.4f} "
                  f"{sy['rms_debiased_px']:>9.4f} {st['autocorr_x'][1]:>8.3f} {st['autocorr_y'][1]:>8.3f}")


if __name__ == "__main__":
    main()
