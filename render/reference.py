r"""Noise-free reference renderer for fronto-parallel textured planes.

The image of an emissive (or uniformly lit Lambertian) plane at distance ``R`` through a thin
lens focused at ``R0`` is the pinhole image convolved with a uniform disc of radius

.. math:: \sigma_{px} = a f_{px} \left| \frac{1}{R_0} - \frac{1}{R} \right|

(Eq. A4 with ``k = a f_px``; the disc is centred on the pinhole projection). Each pixel of the
box-filtered film integrates that over its square. This module computes it without Monte Carlo:

1. pinhole projection and pixel integration of the *bilinearly interpolated* texture (Mitsuba's
   ``bitmap`` with ``filter_type = bilinear``): bilinear interpolation is separable, so the
   integral over a pixel's footprint is ``A_y T A_x^T`` with exact 1-D integrals of the tent
   functions (:func:`tent_weights`);
2. convolution with the disc on a grid ``s`` times finer than the pixels (``supersample``, default
   :data:`SUPERSAMPLE` = 2: step 1 then integrates over sub-pixel squares), as a product in the
   Fourier domain with the disc's exact transfer function ``2 J1(2 pi r nu) / (2 pi r nu)`` (``nu``
   in cycles per sub-pixel, ``r`` the radius in sub-pixels), on a grid padded by the disc radius
   so that the crop has no edge effect; then each pixel is the mean of its ``s x s`` sub-pixels
   (the box film integrates over its square).

Why not a disc kernel on the pixel grid (:func:`disc_kernel`, the ``reference/1`` method of
:mod:`vtcsuite.provenance`): convolving pixel integrals with a kernel whose cells hold the disc's
area in them treats each pixel's integral as constant over the pixel, and for a band-limited image
that is an extra box blur: near R0 (blur radius 1-5 px) the IQM comes out 1-7 % low for every
texture and up to 14 % low for the periodic weave. Against a 12x supersampled box-kernel reference
(96 px, grass, brick, weave at 230-900 mm) that method is off by -8.2 to +0.1 %, this one
(``s = 2``, exact transfer) by -0.0 to +0.2 %; Mitsuba's debiased IQM at 2 x 1024
spp agrees with a 4x supersampled reference to 0.03-0.3 % where its own noise allows
(``benchmarks/bench_reference.py --accuracy`` prints the comparison).

The plane must cover the field of view plus the blur margin (checked).

Cost. Step 1 reads only the band of texels the padded view's tents touch
(:func:`reference_footprint`), straight from the source image through the tiling's index map
(:func:`vtcsuite.scenes.textures.tile_source_index`; the 2H x 2W mirrored tile is never built),
and sums in a compiled kernel in exactly the order of the sparse products ``A_y (A_x T^T)^T`` over
the whole tile: the pixels are those products' bit for bit, at a cost set by the view, the blur and
the texel size, not by the texture's size (times ``s^2`` sub-pixels). Step 2 is a real FFT of the
padded sub-pixel grid, its transfer function cached per shape and radius.
``benchmarks/bench_reference.py`` measures frames/s.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np
from scipy import sparse
from scipy.special import j1

from vtcsuite.provenance import REFERENCE_SUPERSAMPLE
from vtcsuite.scenes.textures import tile_geometry, tile_source_index

__all__ = ["SUPERSAMPLE", "blur_disc", "defocus_subpixels", "disc_kernel", "disc_transfer", "pinhole_pixel_integrals", "reference_footprint",
           "render_reference", "tent_weights", "warm_up"]

#: Sub-pixels per pixel side of the disc convolution (step 2 of the module docstring; method 2 of
#: :mod:`vtcsuite.provenance`, which the spectral predictor's ``"reference"`` model mirrors).
SUPERSAMPLE = REFERENCE_SUPERSAMPLE


def _tent_cdf(s):
    """Integral of the unit tent max(0, 1 - |x|) from -inf to s."""
    s = np.clip(s, -1.0, 1.0)
    return np.where(s < 0, 0.5 * (s + 1) ** 2, 1 - 0.5 * (1 - s) ** 2)


def _tent_entries(e: np.ndarray):
    """Rows, unwrapped texel indices and normalised weights of the nonzero pixel integrals, row by
    row in increasing texel index (one vectorised pass over a ragged band padded to its widest row)."""
    x0, x1 = e[:-1], e[1:]
    k0 = np.floor(x0 - 1.5).astype(np.int64)
    n_k = np.ceil(x1 + 0.5).astype(np.int64) + 1 - k0  # texels floor(x0 - 1.5) .. ceil(x1 + 0.5)
    j = np.arange(int(n_k.max()) if n_k.size else 0)
    k = k0[:, None] + j[None, :]
    c = k + 0.5
    w = _tent_cdf(x1[:, None] - c) - _tent_cdf(x0[:, None] - c)
    keep = (j[None, :] < n_k[:, None]) & (w > 0)
    rows = np.broadcast_to(np.arange(x0.size)[:, None], k.shape)[keep]
    return rows, k[keep], (w / (x1 - x0)[:, None])[keep]


def _wrapped(k: np.ndarray, n_texels: int, wrap: str) -> np.ndarray:
    return np.mod(k, n_texels) if wrap == "repeat" else np.clip(k, 0, n_texels - 1)


def tent_weights(edges_texel: np.ndarray, n_texels: int, *, wrap: str = "repeat") -> sparse.csr_matrix:
    """Sparse (n_pixels x n_texels) matrix of exact pixel integrals of bilinear tents.

    ``edges_texel`` holds the n_pixels + 1 pixel edges in continuous texel coordinates (texel k
    has its centre at k + 0.5). Row i integrates over [edges[i], edges[i+1]] and is normalised by
    the pixel width, so that a constant texture gives the constant. ``wrap``: ``"repeat"``
    (periodic texture) or ``"clamp"`` (texels beyond the edges are the edge texels, as Mitsuba's
    ``wrap_mode = "clamp"``).
    """
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"wrap must be 'repeat' or 'clamp', got {wrap!r}")
    e = np.asarray(edges_texel, dtype=np.float64)
    rows, k, vals = _tent_entries(e)
    m = sparse.csr_matrix((vals, (rows, _wrapped(k, n_texels, wrap))), shape=(e.size - 1, n_texels))
    m.sum_duplicates()
    return m


def _local_tent_weights(e: np.ndarray, n_texels: int, wrap: str):
    """:func:`tent_weights` restricted to the texels it touches: ``(matrix, texels)`` with column
    ``j`` of ``matrix`` being column ``texels[j]`` of the full one (``texels`` sorted, so that every
    row keeps its entries, their order and their sums of duplicates)."""
    rows, k, vals = _tent_entries(e)
    cols = _wrapped(k, n_texels, wrap)
    texels = np.unique(cols)
    m = sparse.csr_matrix((vals, (rows, np.searchsorted(texels, cols))), shape=(e.size - 1, texels.size))
    m.sum_duplicates()
    return m, texels


@numba.njit(nogil=True, cache=True)
def _pinhole_products(img, src_rows, ax_ptr, ax_src, ax_val, ay_ptr, ay_row, ay_val):  # pragma: no cover - compiled
    """``Ay @ (Ax @ T.T).T`` for ``T = img[src_rows]`` (CSR ``Ax`` with its column indices already
    mapped to source columns, ``ax_src``; CSR ``Ay`` over the rows of ``T``), the texels read
    straight from ``img``. Every sum runs as in scipy's CSR product: entry by entry in stored order,
    starting from 0.0, without FMA or reassociation, so that the result equals it bit for bit."""
    nx = ax_ptr.size - 1
    ny = ay_ptr.size - 1
    m = np.empty((src_rows.size, nx))  # m[r, x] = (Ax @ T.T)[x, r]
    for r in range(src_rows.size):
        row = img[src_rows[r]]
        for x in range(nx):
            acc = 0.0
            for jj in range(ax_ptr[x], ax_ptr[x + 1]):
                acc += ax_val[jj] * row[ax_src[jj]]
            m[r, x] = acc
    out = np.zeros((ny, nx))
    for y in range(ny):
        for jj in range(ay_ptr[y], ay_ptr[y + 1]):
            a = ay_val[jj]
            mr = m[ay_row[jj]]
            for x in range(nx):
                out[y, x] += a * mr[x]
    return out


@lru_cache(maxsize=256)
def _disc_kernel_cached(radius_px: float, supersample: int) -> np.ndarray:
    if radius_px < 1e-6:
        k = np.ones((1, 1))
    else:
        h = int(math.ceil(radius_px + 0.5))
        sub = (np.arange(supersample) + 0.5) / supersample - 0.5
        grid = np.arange(-h, h + 1)
        xs = (grid[:, None] + sub[None, :]).ravel()
        inside = (xs[:, None] ** 2 + xs[None, :] ** 2) <= radius_px**2
        k = inside.reshape(2 * h + 1, supersample, 2 * h + 1, supersample).mean(axis=(1, 3))
        k = k / k.sum()
    k.setflags(write=False)
    return k


def disc_kernel(radius_px: float, *, supersample: int = 16) -> np.ndarray:
    """Uniform disc of ``radius_px`` on the pixel grid: each cell weighted by the disc area in it.

    Normalised to sum 1. A radius below 1e-6 px gives the identity kernel [[1]]. Kernels are cached
    per exact ``(radius_px, supersample)`` (a fresh writable copy is returned).
    """
    return _disc_kernel_cached(float(radius_px), int(supersample)).copy()


@lru_cache(maxsize=64)
def _disc_transfer_cached(shape: tuple, radius_px: float) -> np.ndarray:
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    x = (2.0 * math.pi * radius_px) * np.hypot(fx, fy)
    h = np.ones_like(x)
    m = x > 1e-12
    h[m] = 2.0 * j1(x[m]) / x[m]
    h.setflags(write=False)
    return h


def disc_transfer(shape, radius_px: float) -> np.ndarray:
    r"""The transfer function of a uniform disc of ``radius_px`` on a grid of ``shape`` (rows, cols):
    ``2 J1(2 pi r nu) / (2 pi r nu)`` at the real-FFT frequencies ``nu`` (cycles per grid cell), the
    Fourier transform of the normalised disc (the Airy pattern's amplitude). Shape ``(rows, cols // 2
    + 1)``; cached per exact ``(shape, radius_px)`` (a fresh writable copy is returned)."""
    return _disc_transfer_cached(tuple(int(n) for n in shape), float(radius_px)).copy()


def blur_disc(img: np.ndarray, radius_px: float) -> np.ndarray:
    """``img`` (2-D, float64) convolved with a uniform disc of ``radius_px`` grid cells through its exact
    transfer function (:func:`disc_transfer`), periodically: pad the image by more than the radius
    for a crop without edge effects. A radius below 1e-6 returns ``img`` unchanged."""
    img = np.asarray(img, dtype=np.float64)
    if radius_px < 1e-6:
        return img
    h = _disc_transfer_cached(img.shape, float(radius_px))
    return np.fft.irfft2(np.fft.rfft2(img) * h, s=img.shape)


def _plan(spec, image_shape, R_mm: float, tiling: str | None, offset_mm, supersample: int = 1):
    """Checks and pixel-edge geometry shared by :func:`pinhole_pixel_integrals` and
    :func:`reference_footprint`: ``(sigma_px, pad_px, tiling, tile geometry, column edges, row
    edges)``, the edges of the padded pixel grid (of its ``supersample``-times finer sub-pixels) in
    continuous tile texels; ``pad_px`` in pixels."""
    tgt = spec.target
    if any(tgt.slant_deg):
        raise ValueError("the reference renderer needs a fronto-parallel plane, got "
                         f"target.slant_deg={tgt.slant_deg!r}")
    tiling = tiling or tgt.tiling or "repeat"
    dx, dy = (float(v) for v in (tgt.offset_mm if offset_mm is None else offset_mm))
    if not (math.isfinite(dx) and math.isfinite(dy)):
        raise ValueError(f"offset_mm must be finite, got [{dx!r}, {dy!r}]")
    W, H = spec.width_px, spec.height_px
    f_px = spec.focal_length_px
    sigma = float(spec.blur_radius_px(R_mm))
    pad = int(math.ceil(sigma + 0.5)) + 1
    mm_per_px = R_mm / f_px
    texel = spec.texel["texel_mm"]
    half_view = (0.5 * max(W, H) + pad) * mm_per_px
    size_mm = spec.size_mm
    if half_view > 0.5 * size_mm:
        raise ValueError(f"target.size_mm = {size_mm:.1f} does not cover the view plus blur at R = {R_mm} mm "
                         f"(needs {2 * half_view:.1f} mm)")
    geo = tile_geometry(image_shape, tiling)
    n_rows, n_cols = geo.shape
    c_row, c_col = geo.centre_texel
    if tiling == "none":
        hx, hy = (0.5 * W + pad) * mm_per_px, (0.5 * H + pad) * mm_per_px
        w_mm, h_mm = n_cols * texel, n_rows * texel
        if abs(dx) + hx > 0.5 * w_mm or abs(dy) + hy > 0.5 * h_mm:
            raise ValueError(f"target.tiling = 'none': the texture image ({w_mm:.1f} x {h_mm:.1f} mm) does not cover "
                             f"the view plus blur at R = {R_mm} mm ({2 * hx:.1f} x {2 * hy:.1f} mm) around "
                             f"offset [{dx:g}, {dy:g}] mm")
    # Pixel edges (padded grid) in texel coordinates; the view centre sees the image centre + offset.
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be an integer >= 1, got {supersample!r}")
    cx = (np.arange(-pad * s, (W + pad) * s + 1) / s - 0.5 * W) * mm_per_px / texel + (c_col + dx / texel)
    cy = (np.arange(-pad * s, (H + pad) * s + 1) / s - 0.5 * H) * mm_per_px / texel + (c_row + dy / texel)
    return sigma, pad, tiling, geo, cx, cy


def _footprint(image_shape, tiling, geo, cx, cy):
    n_rows, n_cols = geo.shape
    Ax, tile_cols = _local_tent_weights(cx, n_cols, geo.wrap)
    Ay, tile_rows = _local_tent_weights(cy, n_rows, geo.wrap)
    src_rows = tile_source_index(tile_rows, image_shape[0], tiling)
    src_cols = tile_source_index(tile_cols, image_shape[1], tiling)
    return Ax, Ay, src_rows, src_cols


def reference_footprint(spec, image_shape, R_mm: float, *, tiling: str | None = None, offset_mm=None):
    """The source-image texels a :func:`render_reference` frame reads: ``(rows, cols)``, integer
    index arrays into the source image of shape ``image_shape``: the block read is their Cartesian
    product. One entry per tile texel the padded view's tents touch, in tile order (through a mirror
    a source texel can appear twice; a view wider than the tile is capped at the tile). Its size is
    set by the view, the blur and the texel size, not by the image's size. Arguments and errors as
    :func:`render_reference`."""
    _, _, tiling, geo, cx, cy = _plan(spec, image_shape, R_mm, tiling, offset_mm)
    _, _, src_rows, src_cols = _footprint(image_shape, tiling, geo, cx, cy)
    return src_rows, src_cols


def pinhole_pixel_integrals(spec, texture: np.ndarray, R_mm: float, *, tiling: str | None = None,
                            offset_mm=None, supersample: int = 1):
    """Step 1 of :func:`render_reference`: the exact pixel integrals of the pinhole image of the
    bilinearly interpolated ``texture`` on the grid padded by the blur margin.

    Returns ``(pin, pad_px, sigma_px)``: float64 ``(height + 2 pad, width + 2 pad)`` mean radiance
    per pixel (before the spec's ``radiance`` scale), the padding in px and the blur radius in px;
    with ``supersample = s > 1`` the integrals are over the ``s x s`` sub-pixels of each pixel (shape
    times ``s``; ``pad_px`` and ``sigma_px`` still in pixels).
    Only the texels the padded view reaches are read (:func:`reference_footprint`), straight from
    the source image through the tiling's index map (a mirrored tile is never built); a compiled
    kernel sums in the order of the sparse products ``A_y (A_x T^T)^T`` over the whole tile, so
    ``pin`` is that formula's bit for bit. Arguments and errors as :func:`render_reference`.
    """
    img = np.asarray(texture)
    sigma, pad, tiling, geo, cx, cy = _plan(spec, img.shape, R_mm, tiling, offset_mm, supersample)
    Ax, Ay, src_rows, src_cols = _footprint(img.shape, tiling, geo, cx, cy)
    if img.dtype not in (np.float32, np.float64):
        img = img.astype(np.float64)  # the values a float64 product reads
    if not img.flags.c_contiguous:
        img = np.ascontiguousarray(img)
    pin = _pinhole_products(img, src_rows, Ax.indptr, src_cols[Ax.indices], Ax.data, Ay.indptr, Ay.indices, Ay.data)
    return pin, pad, sigma


def warm_up(dtypes=(np.float32,)) -> None:
    """Load the compiled kernel of :func:`pinhole_pixel_integrals` (from numba's cache, or compile it) on a tiny
    problem built by the same helpers, so that its argument types are a frame's: a read-only texture of each of
    ``dtypes`` (the texture library hands out read-only float32 images), the CSR arrays of the tent weights and
    the tiling's index arrays. numba's first call in a process costs about 0.5 s here (its compiler's start and
    the cache's load); `vtcsuite render` runs this on a thread while the spec's textures decode, so a large
    texture's first frame does not wait for both one after the other. Safe beside a frame's own call (numba
    compiles under one lock)."""
    Ax, cols = _local_tent_weights(np.array([0.5, 1.5]), 4, "repeat")
    Ay, rows = _local_tent_weights(np.array([0.5, 1.5]), 4, "repeat")
    src_rows, src_cols = tile_source_index(rows, 4, "repeat"), tile_source_index(cols, 4, "repeat")
    for dtype in dtypes:
        img = np.zeros((4, 4), dtype)
        img.setflags(write=False)
        _pinhole_products(img, src_rows, Ax.indptr, src_cols[Ax.indices], Ax.data, Ay.indptr, Ay.indices, Ay.data)


def defocus_subpixels(pin: np.ndarray, *, pad_px: int, radius_px: float, supersample: int, height_px: int,
                      width_px: int) -> np.ndarray:
    """Step 2 of :func:`render_reference`: sub-pixel integrals ``pin`` (float64, the padded grid
    ``s`` times finer than the pixels, ``s = supersample``) blurred by the disc of ``radius_px``
    *pixels* (:func:`blur_disc` at ``s x radius_px`` sub-pixels), cropped by ``pad_px`` pixels and
    averaged over each pixel's ``s x s`` sub-pixels: float64 ``(height_px, width_px)``."""
    s = int(supersample)
    img = blur_disc(pin, s * float(radius_px))
    img = img[pad_px * s:(pad_px + height_px) * s, pad_px * s:(pad_px + width_px) * s]
    return img.reshape(height_px, s, width_px, s).mean(axis=(1, 3)) if s > 1 else img


def render_reference(spec, texture: np.ndarray, R_mm: float, *, radiance_scale: float | None = None,
                     tiling: str | None = None, offset_mm=None, supersample: int = SUPERSAMPLE) -> np.ndarray:
    """Noise-free frame of source image ``texture`` at distance ``R_mm``; float32 ``(height, width)``.

    ``tiling`` (default: the spec's ``target.tiling``, else ``"repeat"``: an array is taken as a
    periodic tile) and ``offset_mm`` (default: the spec's ``target.offset_mm``) place it on the
    plane (:func:`vtcsuite.scenes.textures.texture_layout`): the view centre sees the point
    ``offset_mm`` from the image's centre (x along its columns, y along its rows); image row 0 /
    column 0 look towards the image's row 0 / column 0. ``ValueError`` when the plane, or with
    ``"none"`` the image, does not cover the view plus the blur margin (naming both sizes).
    ``supersample``: sub-pixels per pixel side of the disc convolution (module docstring); an
    in-focus frame (blur radius below 1e-6 px) is the pixel integrals themselves.

    Cost: that of the texels the padded view reaches (:func:`pinhole_pixel_integrals`), not of the
    texture's size, times ``supersample^2``; transfer functions are cached per shape and radius.
    """
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be an integer >= 1, got {supersample!r}")
    W, H = spec.width_px, spec.height_px
    scale = float(spec.target.radiance if radiance_scale is None else radiance_scale)
    sigma = float(spec.blur_radius_px(R_mm))
    if sigma < 1e-6:
        s = 1
    pin, pad, sigma = pinhole_pixel_integrals(spec, texture, R_mm, tiling=tiling, offset_mm=offset_mm, supersample=s)
    img = defocus_subpixels(pin, pad_px=pad, radius_px=sigma, supersample=s, height_px=H, width_px=W)
    return (scale * img).astype(np.float32)
