"""The compiled ring sums of :func:`vtcsuite.scenes.textures.spectral_slope_mirrored` (a module of its own so
that numba is imported only where a large file texture's spectral slope is computed)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def ring_sums(D, fy, fx, n, size):  # pragma: no cover - compiled
    """Ring sums and texel counts of the mirrored 2H x 2W tile from the DCT-II magnitudes ``D`` (H x W).

    Entry ``(i, j)`` falls in ring ``rint(hypot(fx[j], fy[i]) * n)`` with weight 1, 2 or 4 (``k`` and
    ``2N - k`` on each axis past the first), summed entry by entry in row-major order: the order in which
    ``np.bincount`` sums the same weights over ``ring.ravel()``, so that the sums equal the numpy route's
    bit for bit (the weights are exact: D times a power of two). One pass, no temporaries: a 4096^2
    image's rings in 0.17 s instead of 1.1 s. The tile's zero row H and column W are the caller's."""
    H, W = D.shape
    sums = np.zeros(size)
    counts = np.zeros(size, np.int64)
    for i in range(H):
        wy = 1.0 if i == 0 else 2.0
        cy = 1 if i == 0 else 2
        fyi = fy[i]
        for j in range(W):
            r = int(np.rint(math.hypot(fx[j], fyi) * n))
            if j == 0:
                sums[r] += D[i, j] * wy
                counts[r] += cy
            else:
                sums[r] += D[i, j] * (wy * 2.0)
                counts[r] += 2 * cy
    return sums, counts
