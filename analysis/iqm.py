r"""The Image Quality Measure (IQM) of Eq. 3 of ``shared/seeds/000``.

.. math::
    \mathrm{IQM} = \frac{1}{D} \sum_{x=x_i}^{x_f} \sum_{y=y_i}^{y_f}
        \sum_{p=-L_c}^{L_c} \sum_{q=-L_r}^{L_r} |I(x, y) - I(x+p, y+q)|

``p`` runs over columns (x), ``q`` over rows (y). The paper uses ``Lc = 5``, ``Lr = 4``.

Normaliser. The paper writes ``D = (2Lc+1)(2Lr+1)(xf - xi)(yf - yi)`` for a sum that runs over
``xf - xi + 1`` columns and ``yf - yi + 1`` rows. This module divides by the number of terms
actually summed, ``D = (2Lc+1)(2Lr+1) Nx Ny`` with ``Nx = xf - xi + 1`` and ``Ny = yf - yi + 1``:
the IQM is the mean absolute difference over the window and the offsets (the zero offset
included, as in the paper, contributing 0). To reproduce the paper's number exactly multiply by
``Nx Ny / ((Nx - 1)(Ny - 1))``; the factor is constant for a fixed window and cancels in every
relative rate (VTC, TVTC).

Implementation. Exact, with no approximation: offsets ``d`` and ``-d`` share their absolute
differences (``|I(z) - I(z+d)|`` summed over the window ``W`` and over ``W - d``), so only the 49
offsets of a half-plane are evaluated, row by row, in a compiled (numba) kernel. Float32 images
are accumulated per row in float32 (vectorised) and across rows in float64; float64 images stay in
float64 throughout. The result agrees with the direct float64 definition to about 1e-9 relative
(float32) and 1e-15 (float64).
"""

from __future__ import annotations

from typing import Sequence, Union

import numba
import numpy as np

from vtcsuite.imaging import LUMINANCE_WEIGHTS, luminance

__all__ = ["LUMINANCE_WEIGHTS", "iqm", "iqm_reference", "luminance", "resolve_window"]

Window = Union[None, float, Sequence[int]]


def _check_offsets(Lc, Lr):
    for name, val in (("Lc", Lc), ("Lr", Lr)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {name}={val!r}")
    return int(Lc), int(Lr)


def resolve_window(shape, *, Lc: int = 5, Lr: int = 4, window: Window = None):
    """Pixel bounds ``(row_start, row_stop, col_start, col_stop)`` (half-open) of an IQM window.

    ``window`` is
    - ``None``: the largest window whose offsets stay inside the image (``Lr`` rows and ``Lc``
      columns trimmed on each side);
    - a float ``f`` in (0, 1]: a centred window of ``round(f * H)`` rows by ``round(f * W)``
      columns;
    - a 4-sequence of ints ``(row_start, row_stop, col_start, col_stop)``, half-open.

    Raises ``ValueError`` when the window is empty, or when the window plus the offsets reach
    outside the image: the message says by how many pixels, and on which side.
    """
    Lc, Lr = _check_offsets(Lc, Lr)
    H, W = int(shape[0]), int(shape[1])
    if window is None:
        r0, r1, c0, c1 = Lr, H - Lr, Lc, W - Lc
        if r1 <= r0 or c1 <= c0:
            raise ValueError(
                f"image of {H}x{W} px is too small for offsets Lr={Lr}, Lc={Lc}: it needs at least "
                f"{2 * Lr + 1}x{2 * Lc + 1} px (short by {max(0, 2 * Lr + 1 - H)} rows, "
                f"{max(0, 2 * Lc + 1 - W)} columns)"
            )
        return r0, r1, c0, c1
    if isinstance(window, (float, np.floating)) and not isinstance(window, bool):
        f = float(window)
        if not (0.0 < f <= 1.0):
            raise ValueError(f"window fraction must be in (0, 1], got window={window!r}")
        h, w = max(1, int(round(f * H))), max(1, int(round(f * W)))
        r0, c0 = (H - h) // 2, (W - w) // 2
        r0, r1, c0, c1 = r0, r0 + h, c0, c0 + w
    else:
        try:
            r0, r1, c0, c1 = (int(v) for v in window)
        except (TypeError, ValueError):
            raise ValueError(
                f"window must be None, a fraction in (0, 1] or (row_start, row_stop, col_start, col_stop), "
                f"got window={window!r}"
            ) from None
        if r1 <= r0 or c1 <= c0:
            raise ValueError(f"window {tuple(window)!r} is empty (need row_stop > row_start, col_stop > col_start)")
    short = {
        "top": Lr - r0,
        "bottom": r1 + Lr - H,
        "left": Lc - c0,
        "right": c1 + Lc - W,
    }
    over = {k: v for k, v in short.items() if v > 0}
    if over:
        detail = ", ".join(f"{v} px past the {k} edge" for k, v in over.items())
        raise ValueError(
            f"window rows [{r0}, {r1}) x cols [{c0}, {c1}) with offsets Lr={Lr}, Lc={Lc} does not fit "
            f"in a {H}x{W} px image: it reaches {detail}"
        )
    return r0, r1, c0, c1


_FASTMATH = {"reassoc", "nsz", "contract", "arcp"}  # no 'nnan'/'ninf': inputs are checked finite anyway


@numba.njit(nogil=True, fastmath=_FASTMATH, cache=True, inline="always")
def _sad(a, b):
    # Sum of |a[i] - b[i]| over two equal-length contiguous 1-D views (loops from 0 so that LLVM
    # can prove the indices non-negative and vectorise).
    acc = a.dtype.type(0.0)
    for i in range(a.shape[0]):
        acc += abs(a[i] - b[i])
    return acc


@numba.njit(nogil=True, fastmath=_FASTMATH, cache=True)
def _iqm_sum(img, r0, r1, c0, c1, Lc, Lr):
    """Sum over window rows [r0, r1), cols [c0, c1) and all offsets of |I(z) - I(z + d)|.

    For each half-plane offset d = (q, p) (q > 0, or q == 0 and p > 0) the differences
    D(z) = |I(z) - I(z + d)| are summed over W (offset +d) and over W - d (offset -d).
    """
    total = 0.0
    for q in range(0, Lr + 1):
        for y in range(r0 - q, r1):
            in_w = y >= r0  # row y belongs to W (offset +d)
            in_wd = y < r1 - q  # row y belongs to W - d (offset -d)
            row_a = img[y]
            row_b = img[y + q]
            for p in range(-Lc, Lc + 1):
                if q == 0 and p <= 0:
                    continue
                # columns of W: [c0, c1); of W - d: [c0 - p, c1 - p); overlap [lo, hi).
                lo = max(c0, c0 - p)
                hi = min(c1, c1 - p)
                ov = _sad(row_a[lo:hi], row_b[lo + p : hi + p])
                s = 0.0
                if in_w:  # the |p| columns of W outside the overlap
                    e0 = c1 - p if p >= 0 else c0
                    s += ov + _sad(row_a[e0 : e0 + abs(p)], row_b[e0 + p : e0 + p + abs(p)])
                if in_wd:  # the |p| columns of W - d outside the overlap
                    e0 = c0 - p if p >= 0 else c1
                    s += ov + _sad(row_a[e0 : e0 + abs(p)], row_b[e0 + p : e0 + p + abs(p)])
                total += s
    return total


def _prepare(image) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype == bool or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"image must hold real numbers (float or integer), got dtype {a.dtype}")
    a = luminance(a)
    if a.ndim != 2:  # pragma: no cover - luminance() already guarantees this
        raise ValueError(f"image must be 2-D, got shape {a.shape}")
    if np.issubdtype(a.dtype, np.integer):
        # uint8/uint16/int8/int16 are exact in float32; wider integers go to float64.
        a = a.astype(np.float32 if a.dtype.itemsize <= 2 else np.float64)
    elif a.dtype != np.float32:
        a = a.astype(np.float64, copy=False)
    return np.ascontiguousarray(a)


def iqm(image, *, Lc: int = 5, Lr: int = 4, window: Window = None) -> float:
    r"""Image Quality Measure, Eq. 3: mean absolute grey-level difference over offsets.

    Parameters
    ----------
    image : array_like, (H, W) or (H, W, 3)
        Float or integer image. RGB is converted to linear luminance with
        :data:`LUMINANCE_WEIGHTS` (Rec. 709) first.
    Lc : int, optional
        Largest column (x) offset ``p``; ``p`` runs over ``[-Lc, Lc]``. Paper: 5.
    Lr : int, optional
        Largest row (y) offset ``q``; ``q`` runs over ``[-Lr, Lr]``. Paper: 4.
    window : None, float or (row_start, row_stop, col_start, col_stop), optional
        Region of summation, see :func:`resolve_window`. Default: the largest window for which
        every offset stays inside the image. Offsets never wrap around.

    Returns
    -------
    float
        The IQM in the image's intensity unit, normalised by the number of summed terms
        ``(2Lc+1)(2Lr+1) Nx Ny`` (see the module notes on the paper's off-by-one ``D``).

    Raises
    ------
    ValueError
        For a non-2-D/RGB or non-numeric image, non-finite pixels inside the region read,
        negative or non-integer offsets, or a window that does not fit with its offsets.

    Notes
    -----
    ``iqm(a * I + b) == |a| * iqm(I)``; a constant image gives 0; transposing the image and
    swapping ``Lc`` and ``Lr`` gives the same value. To match the paper's normaliser exactly,
    multiply by ``Nx Ny / ((Nx - 1)(Ny - 1))``.
    """
    Lc, Lr = _check_offsets(Lc, Lr)
    a = _prepare(image)
    r0, r1, c0, c1 = resolve_window(a.shape, Lc=Lc, Lr=Lr, window=window)
    region = a[r0 - Lr : r1 + Lr, c0 - Lc : c1 + Lc]
    if not np.all(np.isfinite(region)):
        bad = np.argwhere(~np.isfinite(region))[0] + (r0 - Lr, c0 - Lc)
        raise ValueError(f"image holds a non-finite value at (row, col)={tuple(int(v) for v in bad)}")
    n_terms = (2 * Lc + 1) * (2 * Lr + 1) * (r1 - r0) * (c1 - c0)
    if Lc == 0 and Lr == 0:
        return 0.0
    return float(_iqm_sum(a, r0, r1, c0, c1, Lc, Lr) / n_terms)


def iqm_reference(image, *, Lc: int = 5, Lr: int = 4, window: Window = None) -> float:
    """Direct evaluation of Eq. 3 in float64: one shifted difference per offset (99 for 5, 4).

    Slow (tens of ms for 640x480) and memory-hungry; kept as the definition that :func:`iqm` is
    checked against and that the benchmark compares with. Same arguments and normaliser.
    """
    Lc, Lr = _check_offsets(Lc, Lr)
    a = luminance(np.asarray(image)).astype(np.float64)
    r0, r1, c0, c1 = resolve_window(a.shape, Lc=Lc, Lr=Lr, window=window)
    centre = a[r0:r1, c0:c1]
    total = 0.0
    for q in range(-Lr, Lr + 1):
        for p in range(-Lc, Lc + 1):
            total += np.abs(centre - a[r0 + q : r1 + q, c0 + p : c1 + p]).sum()
    return float(total / ((2 * Lc + 1) * (2 * Lr + 1) * centre.size))
