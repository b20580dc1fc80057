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
2. convolution with the disc, sampled on the pixel grid with each kernel cell weighted by the area
   of the disc inside it (supersampled 16x16 per cell), on a grid padded by the disc radius so
   that the crop has no edge effect.

Step 2 treats the pixel-integrated image as constant over each pixel; the error this leaves is
second order in the pixel size and is measured against Mitsuba in ``reports/renderer/``.
The plane must cover the field of view plus the blur margin (checked).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.signal import fftconvolve

from vtcsuite.scenes.textures import texture_layout

__all__ = ["disc_kernel", "render_reference", "tent_weights"]


def _tent_cdf(s):
    """Integral of the unit tent max(0, 1 - |x|) from -inf to s."""
    s = np.clip(s, -1.0, 1.0)
    return np.where(s < 0, 0.5 * (s + 1) ** 2, 1 - 0.5 * (1 - s) ** 2)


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
    rows, cols, vals = [], [], []
    for i in range(e.size - 1):
        x0, x1 = e[i], e[i + 1]
        k = np.arange(math.floor(x0 - 1.5), math.ceil(x1 + 0.5) + 1)
        c = k + 0.5
        w = _tent_cdf(x1 - c) - _tent_cdf(x0 - c)
        keep = w > 0
        rows.append(np.full(keep.sum(), i))
        cols.append(np.mod(k[keep], n_texels) if wrap == "repeat" else np.clip(k[keep], 0, n_texels - 1))
        vals.append(w[keep] / (x1 - x0))
    m = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(e.size - 1, n_texels))
    m.sum_duplicates()
    return m


def disc_kernel(radius_px: float, *, supersample: int = 16) -> np.ndarray:
    """Uniform disc of ``radius_px`` on the pixel grid: each cell weighted by the disc area in it.

    Normalised to sum 1. A radius below 1e-6 px gives the identity kernel [[1]].
    """
    if radius_px < 1e-6:
        return np.ones((1, 1))
    h = int(math.ceil(radius_px + 0.5))
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    grid = np.arange(-h, h + 1)
    xs = (grid[:, None] + sub[None, :]).ravel()
    inside = (xs[:, None] ** 2 + xs[None, :] ** 2) <= radius_px**2
    k = inside.reshape(2 * h + 1, supersample, 2 * h + 1, supersample).mean(axis=(1, 3))
    return k / k.sum()


def render_reference(spec, texture: np.ndarray, R_mm: float, *, radiance_scale: float | None = None,
                     tiling: str | None = None, offset_mm=None) -> np.ndarray:
    """Noise-free frame of source image ``texture`` at distance ``R_mm``; float32 ``(height, width)``.

    ``tiling`` (default: the spec's ``target.tiling``, else ``"repeat"``: an array is taken as a
    periodic tile) and ``offset_mm`` (default: the spec's ``target.offset_mm``) place it on the
    plane (:func:`vtcsuite.scenes.textures.texture_layout`): the view centre sees the point
    ``offset_mm`` from the image's centre (x along its columns, y along its rows); image row 0 /
    column 0 look towards the image's row 0 / column 0. ``ValueError`` when the plane, or with
    ``"none"`` the image, does not cover the view plus the blur margin (naming both sizes).
    """
    tgt = spec.data["target"]
    if any(tgt["slant_deg"]):
        raise ValueError(f"the reference renderer needs a fronto-parallel plane, got target.slant_deg={tgt['slant_deg']!r}")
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
    # Pixel edges (padded grid) in texel coordinates; the view centre sees the image centre + offset.
    cx = (np.arange(-pad, W + pad + 1) - 0.5 * W) * mm_per_px / texel + (c_col + dx / texel)
    cy = (np.arange(-pad, H + pad + 1) - 0.5 * H) * mm_per_px / texel + (c_row + dy / texel)
    Ax = tent_weights(cx, n_cols, wrap=layout.wrap)
    Ay = tent_weights(cy, n_rows, wrap=layout.wrap)
    T = np.asarray(layout.tile, dtype=np.float64)
    pin = Ay @ (Ax @ T.T).T  # (H+2p) x (W+2p): pixel integrals of the pinhole image
    img = fftconvolve(pin, disc_kernel(sigma), mode="same") if sigma >= 1e-6 else pin
    scale = float(tgt["radiance"] if radiance_scale is None else radiance_scale)
    return (scale * img[pad:pad + H, pad:pad + W]).astype(np.float32)
