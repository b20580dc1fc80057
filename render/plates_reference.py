r"""Exact noise-free references for multi-plate scenes of fronto-parallel plates.

All-in-focus (:func:`reference_pinhole`). Through a pinhole, a fronto-parallel plate at depth ``Z``
projects to an axis-aligned rectangle of the image, and the image point ``(u, v)`` sees the plate
point ``x = (u - W/2) Z / f_px``, ``y = (v - H/2) Z / f_px``: texture coordinates are affine in
``u`` (columns) and ``v`` (rows) separately. The box-filtered pixel value is the sum over plates,
nearest first, of the integral of that plate's bilinearly interpolated texture over the part of
the pixel square it covers and no nearer plate covers, divided by the pixel area. The image plane
is cut into the grid cells formed by every plate rectangle's edges; each cell lies wholly inside or
outside every rectangle, so it is owned by the nearest plate covering it (ties: the plate listed
first, as :func:`vtcsuite.scenes.geometry.intersect`) or by none (radiance 0). Over one cell the
integral is separable,

.. math:: I_{cell} = A_y\,T\,A_x^T,

with ``A_x``, ``A_y`` the 1-D integrals of the bilinear tents over each pixel's interval clipped to
the cell's (:func:`clipped_tent_weights`). Nothing is sampled: the result is exact up to floating
point, partial coverage of a pixel by an occluder's border included.

All-in-focus of any plates (:func:`supersampled_pinhole`, :func:`reference_aif`). A slanted plate maps
the image to its texture through a homography, and the box-filtered integral of the bilinear texture
over a pixel has no closed form. Each pixel is then the mean of ``n x n`` sub-pixel samples at the
centres of a regular grid over its square (Mitsuba's ``box`` pixel filter); each sample's ray is
intersected with every plate (:func:`vtcsuite.scenes.geometry.intersect`: exact occlusion, the
nearest hit, ties to the plate listed first) and the texture is looked up where Mitsuba looks it up
(:mod:`vtcsuite.render.plates_mitsuba`): the hit's plate coordinates ``(l_x, l_y)`` along ``e_x``,
``e_y`` give the continuous texel ``(col, row) = centre_texel + (l_x + dx, l_y + dy) / texel_mm``,
bilinear between the texel centres ``k + 0.5`` with the tile's ``repeat`` or ``clamp`` wrap.
Deterministic and noise-free; its error is the quadrature's (aliasing at texel kinks, depth and
plate edges), falling as the grid refines. :func:`reference_aif` uses the exact integral above when
every plate is fronto-parallel, else the grid of
:data:`vtcsuite.provenance.SCENE_AIF_SUPERSAMPLE` (``benchmarks/bench_aif.py`` measures both the
quadrature error and the agreement with Mitsuba's pinhole).

Thin lens, one plate (:func:`reference_defocus_single`). A single fronto-parallel plate that covers
the view: the pinhole integrals on a sub-pixel grid padded by the blur radius, convolved with the
uniform disc of radius ``|coc_px| = a f_px |1/R0 - 1/Z|`` through its exact transfer function and
averaged back to pixels (:func:`vtcsuite.render.reference.defocus_subpixels`): the method of :func:`vtcsuite.render.reference.render_reference`, which it equals on the
equivalent paper-kind spec.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import sparse

from vtcsuite.provenance import SCENE_AIF_SUPERSAMPLE
from vtcsuite.scenes.geometry import coc_map, intersect, pixel_rays
from vtcsuite.scenes.textures import load_texture_image, load_texture_rgb, texture_layout

from .reference import SUPERSAMPLE, defocus_subpixels

__all__ = ["bilinear_lookup", "clipped_tent_weights", "pinhole_integrals", "plate_image_box", "reference_aif",
           "reference_defocus_single", "reference_pinhole", "supersampled_pinhole"]


def _tent_cdf(s):
    """Integral of the unit tent max(0, 1 - |x|) from -inf to s."""
    s = np.clip(s, -1.0, 1.0)
    return np.where(s < 0, 0.5 * (s + 1) ** 2, 1 - 0.5 * (1 - s) ** 2)


def clipped_tent_weights(edges_texel: np.ndarray, n_texels: int, *, lo_texel: float = -math.inf,
                         hi_texel: float = math.inf, wrap: str = "repeat") -> sparse.csr_matrix:
    """Sparse ``(n_pixels, n_texels)`` matrix of pixel integrals of bilinear tents over clipped intervals.

    Row ``i`` integrates the tents of texel centres ``k + 0.5`` over ``[edges[i], edges[i+1]]``
    intersected with ``[lo_texel, hi_texel]`` and divides by the *unclipped* pixel width
    ``edges[i+1] - edges[i]`` (increasing edges, in continuous texel coordinates), so that the rows
    of the pieces of a pixel add up to its full integral. Without clipping it is
    :func:`vtcsuite.render.reference.tent_weights`. ``wrap``: ``"repeat"`` or ``"clamp"``.
    """
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"wrap must be 'repeat' or 'clamp', got {wrap!r}")
    e = np.asarray(edges_texel, dtype=np.float64)
    e0, e1 = e[:-1], e[1:]
    if np.any(e1 <= e0):
        raise ValueError("edges_texel must increase strictly")
    x0, x1 = np.maximum(e0, lo_texel), np.minimum(e1, hi_texel)
    valid = x1 > x0
    n_pix = e0.size
    if not valid.any():
        return sparse.csr_matrix((n_pix, int(n_texels)))
    x0v, x1v = x0[valid], x1[valid]
    kmin = np.floor(x0v - 1.5)
    n_k = int(np.max(np.ceil(x1v + 0.5) - kmin)) + 1
    k = kmin[:, None] + np.arange(n_k)[None, :]
    c = k + 0.5
    w = (_tent_cdf(x1v[:, None] - c) - _tent_cdf(x0v[:, None] - c)) / (e1[valid] - e0[valid])[:, None]
    rows = np.broadcast_to(np.flatnonzero(valid)[:, None], k.shape)
    keep = w > 0
    ki = k[keep].astype(np.int64)
    cols = np.mod(ki, n_texels) if wrap == "repeat" else np.clip(ki, 0, n_texels - 1)
    m = sparse.csr_matrix((w[keep], (rows[keep], cols)), shape=(n_pix, int(n_texels)))
    m.sum_duplicates()
    return m


def _check_fronto(plates, camera_z_mm):
    for k, p in enumerate(plates):
        if not p.fronto:
            raise ValueError(f"plate {p.name!r} (plates[{k}]) is not fronto-parallel (rotation "
                             f"{np.round(p.R, 6).tolist()}): the exact pinhole reference needs e_x = x, e_y = y")
        Z = float(p.centre_at(camera_z_mm)[2])
        if not Z > 0:
            raise ValueError(f"plate {p.name!r} (plates[{k}]) is not in front of the camera: depth {Z:g} mm "
                             f"(centre_mm z = {p.centre_mm[2]!r}, camera_z_mm = {camera_z_mm!r})")
        hx, hy = (float(v) for v in p.half_size_mm)
        if not (hx > 0 and hy > 0):
            raise ValueError(f"plate {p.name!r} (plates[{k}]): half_size_mm must be > 0, got {list(p.half_size_mm)!r}")


def plate_image_box(plate, *, width_px: int, height_px: int, f_px: float, camera_z_mm: float = 0.0):
    """``(u0, u1, v0, v1)``: the image rectangle (continuous px) of a fronto-parallel ``plate``."""
    cx, cy, Z = plate.centre_at(camera_z_mm)
    hx, hy = (float(v) for v in plate.half_size_mm)
    s = float(f_px) / Z
    return (0.5 * width_px + (cx - hx) * s, 0.5 * width_px + (cx + hx) * s,
            0.5 * height_px + (cy - hy) * s, 0.5 * height_px + (cy + hy) * s)


def _plate_tile(plate, rgb):
    """``(tiles, centre_texel, wrap)``: one float64 tile per channel."""
    if rgb:
        img = load_texture_rgb(plate.texture)
        lays = [texture_layout(img[..., ch], plate.tiling) for ch in range(img.shape[2])]
    else:
        lays = [texture_layout(load_texture_image(plate.texture), plate.tiling)]
    return [np.asarray(lay.tile, dtype=np.float64) for lay in lays], lays[0].centre_texel, lays[0].wrap


def _to_texels(x_px, half_px, mm_per_px, texel_mm, centre_texel):
    """Image coordinates (px) -> the plate's continuous texel coordinates (the order of operations of
    :func:`vtcsuite.render.reference.render_reference`, so that one plate reproduces it bit for bit)."""
    return (np.asarray(x_px, dtype=np.float64) - half_px) * mm_per_px / texel_mm + centre_texel


def pinhole_integrals(plates, *, width_px: int, height_px: int, f_px: float, camera_z_mm: float = 0.0,
                      rgb: bool = False, pad_px: int = 0) -> np.ndarray:
    """Exact box-filtered pinhole image of fronto-parallel ``plates`` (float64, radiance scale 1).

    Shape ``(H + 2 pad, W + 2 pad)`` (``(..., 3)`` with ``rgb``): the pixel grid extended by
    ``pad_px`` pixels on every side (pixel ``(i, j)`` of the result is image pixel
    ``(i - pad, j - pad)``). See the module docstring for the method. ``ValueError`` naming the
    plate for one that is not fronto-parallel or not in front of the camera.
    """
    _check_fronto(plates, camera_z_mm)
    W, H, f, pad = int(width_px), int(height_px), float(f_px), int(pad_px)
    lo_u, hi_u, lo_v, hi_v = -pad, W + pad, -pad, H + pad
    boxes = [plate_image_box(p, width_px=W, height_px=H, f_px=f, camera_z_mm=camera_z_mm) for p in plates]
    depths = [float(p.centre_at(camera_z_mm)[2]) for p in plates]
    U = np.unique(np.clip(np.concatenate([[lo_u, hi_u], [b[i] for b in boxes for i in (0, 1)]]), lo_u, hi_u))
    V = np.unique(np.clip(np.concatenate([[lo_v, hi_v], [b[i] for b in boxes for i in (2, 3)]]), lo_v, hi_v))
    um, vm = 0.5 * (U[:-1] + U[1:]), 0.5 * (V[:-1] + V[1:])
    # owner[j, i]: the nearest plate covering cell (band j, column interval i); ties to the first listed
    owner = np.full((vm.size, um.size), -1)
    best = np.full(owner.shape, np.inf)
    for k, ((u0, u1, v0, v1), Z) in enumerate(zip(boxes, depths)):
        inside = ((vm >= v0) & (vm <= v1))[:, None] & ((um >= u0) & (um <= u1))[None, :]
        take = inside & (Z < best)
        owner[take], best[take] = k, Z
    n_ch = 3 if rgb else 1
    out = np.zeros((H + 2 * pad, W + 2 * pad, n_ch))
    edges_u = np.arange(lo_u, hi_u + 1, dtype=np.float64)
    edges_v = np.arange(lo_v, hi_v + 1, dtype=np.float64)
    for k, p in enumerate(plates):
        if not (owner == k).any():
            continue
        tiles, (c_row, c_col), wrap = _plate_tile(p, rgb)
        n_rows, n_cols = tiles[0].shape
        cx, cy, Z = p.centre_at(camera_z_mm)
        dx, dy = (float(v) for v in p.offset_mm)
        texel = float(p.texel_mm)
        if not (math.isfinite(dx) and math.isfinite(dy)):
            raise ValueError(f"plate {p.name!r}: offset_mm must be finite, got {list(p.offset_mm)!r}")
        if not (math.isfinite(texel) and texel > 0):
            raise ValueError(f"plate {p.name!r}: texel_mm must be > 0, got {p.texel_mm!r}")
        # texture coordinates (continuous texels) are affine in u and v: the plate centre sees the
        # source image's centre moved by offset_mm
        mm_per_px = Z / f
        col_c, row_c = c_col + (dx - cx) / texel, c_row + (dy - cy) / texel
        cu = _to_texels(edges_u, 0.5 * W, mm_per_px, texel, col_c)
        cv = _to_texels(edges_v, 0.5 * H, mm_per_px, texel, row_c)
        for j in range(vm.size):
            cells = np.flatnonzero(owner[j] == k)
            if cells.size == 0:
                continue
            lo, hi = _to_texels(V[j:j + 2], 0.5 * H, mm_per_px, texel, row_c)
            Ay = clipped_tent_weights(cv, n_rows, lo_texel=lo, hi_texel=hi, wrap=wrap)
            Ax = None
            for i in cells:  # adjacent cells simply add: the integral over their union
                lo, hi = _to_texels(U[i:i + 2], 0.5 * W, mm_per_px, texel, col_c)
                a = clipped_tent_weights(cu, n_cols, lo_texel=lo, hi_texel=hi, wrap=wrap)
                Ax = a if Ax is None else Ax + a
            for ch, T in enumerate(tiles):
                out[..., ch] += Ay @ (Ax @ T.T).T
    return out if rgb else out[..., 0]


def reference_pinhole(plates, *, width_px: int, height_px: int, f_px: float, camera_z_mm: float = 0.0,
                      rgb: bool = False, radiance: float = 1.0) -> np.ndarray:
    """The exact noise-free all-in-focus image of fronto-parallel, emissive ``plates``.

    Parameters
    ----------
    plates : sequence of :class:`~vtcsuite.scenes.geometry.Plate`
        Fronto-parallel plates in the camera frame (mm), any order (occlusion by depth).
    width_px, height_px : int
        Image size, px.
    f_px : float
        Focal length, px.
    camera_z_mm : float
        The camera's advance along ``z``, mm (every plate's depth falls by it).
    rgb : bool
        RGB textures (``(H, W, 3)``) instead of luminance (``(H, W)``).
    radiance : float
        Scale of every texture's radiance.

    Returns
    -------
    numpy.ndarray
        float32 box-filtered pixel values (mean radiance over each pixel square; 0 where no plate
        is seen), the image :mod:`vtcsuite.render.plates_mitsuba` renders with ``pinhole=True``.

    Raises
    ------
    ValueError
        Naming the plate, when one is not fronto-parallel or not in front of the camera.
    """
    img = pinhole_integrals(plates, width_px=width_px, height_px=height_px, f_px=f_px, camera_z_mm=camera_z_mm,
                            rgb=rgb)
    return (float(radiance) * img).astype(np.float32)


def bilinear_lookup(tile: np.ndarray, col, row, wrap: str = "repeat") -> np.ndarray:
    """Bilinear texture values at continuous texel coordinates ``(col, row)`` (texel centres at
    ``k + 0.5``), Mitsuba's ``bitmap`` filter: ``wrap`` ``"repeat"`` (indices modulo the tile) or
    ``"clamp"`` (to its edges). ``tile``: ``(rows, cols)`` or ``(rows, cols, channels)``; returns the
    shape of ``col`` (plus channels), float64."""
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"wrap must be 'repeat' or 'clamp', got {wrap!r}")
    T = np.asarray(tile, dtype=np.float64)
    n_r, n_c = T.shape[:2]
    x = np.asarray(col, dtype=np.float64) - 0.5
    y = np.asarray(row, dtype=np.float64) - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    if T.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    if wrap == "repeat":
        i0, i1, j0, j1 = np.mod(x0, n_c), np.mod(x0 + 1, n_c), np.mod(y0, n_r), np.mod(y0 + 1, n_r)
    else:
        i0, i1 = np.clip(x0, 0, n_c - 1), np.clip(x0 + 1, 0, n_c - 1)
        j0, j1 = np.clip(y0, 0, n_r - 1), np.clip(y0 + 1, 0, n_r - 1)
    top = (1 - fx) * T[j0, i0] + fx * T[j0, i1]
    bottom = (1 - fx) * T[j1, i0] + fx * T[j1, i1]
    return (1 - fy) * top + fy * bottom


def _check_plate(p, k, camera_z_mm):
    hx, hy = (float(v) for v in p.half_size_mm)
    if not (hx > 0 and hy > 0):
        raise ValueError(f"plate {p.name!r} (plates[{k}]): half_size_mm must be > 0, got {list(p.half_size_mm)!r}")
    dx, dy = (float(v) for v in p.offset_mm)
    if not (math.isfinite(dx) and math.isfinite(dy)):
        raise ValueError(f"plate {p.name!r}: offset_mm must be finite, got {list(p.offset_mm)!r}")
    texel = float(p.texel_mm)
    if not (math.isfinite(texel) and texel > 0):
        raise ValueError(f"plate {p.name!r}: texel_mm must be > 0, got {p.texel_mm!r}")


@numba.njit(nogil=True, cache=True)
def _aif_kernel(W, H, f, n, centres, axes, halves, place, wraps, tiles, tile_at, tile_shape, n_ch):
    """The compiled sub-pixel loop of :func:`supersampled_pinhole` (per plate ``k``: ``centres[k]`` the
    centre after the camera's advance, ``axes[k]`` the rotation (columns e_x, e_y, n), ``halves[k]``,
    ``place[k] = (texel_mm, dx, dy, centre_row, centre_col)``, ``wraps[k]`` 0 repeat / 1 clamp, its
    tile at ``tiles[tile_at[k]:]`` of shape ``tile_shape[k] = (rows, cols)`` x ``n_ch``, row-major)."""
    out = np.zeros((H, W, n_ch))
    K = centres.shape[0]
    nc = np.empty(K)
    tol = np.empty(K)
    for k in range(K):
        nc[k] = axes[k, 0, 2] * centres[k, 0] + axes[k, 1, 2] * centres[k, 1] + axes[k, 2, 2] * centres[k, 2]
        tol[k] = 1e-9 * max(halves[k, 0], halves[k, 1], 1.0)
    inv = 1.0 / (n * n)
    for r in range(H):
        for c in range(W):
            for a in range(n):
                dy = (r + (a + 0.5) / n - 0.5 * H) / f
                for b in range(n):
                    dx = (c + (b + 0.5) / n - 0.5 * W) / f
                    best = np.inf
                    kb = -1
                    lxb = 0.0
                    lyb = 0.0
                    for k in range(K):
                        nd = dx * axes[k, 0, 2] + dy * axes[k, 1, 2] + axes[k, 2, 2]
                        if abs(nd) <= 1e-15:
                            continue
                        t = nc[k] / nd
                        if not (t > 0.0) or not (t < best):
                            continue
                        hx = t * dx - centres[k, 0]
                        hy = t * dy - centres[k, 1]
                        hz = t - centres[k, 2]
                        lx = hx * axes[k, 0, 0] + hy * axes[k, 1, 0] + hz * axes[k, 2, 0]
                        ly = hx * axes[k, 0, 1] + hy * axes[k, 1, 1] + hz * axes[k, 2, 1]
                        if abs(lx) <= halves[k, 0] + tol[k] and abs(ly) <= halves[k, 1] + tol[k]:
                            best = t
                            kb = k
                            lxb = lx
                            lyb = ly
                    if kb < 0:
                        continue
                    texel = place[kb, 0]
                    x = place[kb, 4] + (lxb + place[kb, 1]) / texel - 0.5
                    y = place[kb, 3] + (lyb + place[kb, 2]) / texel - 0.5
                    x0 = np.floor(x)
                    y0 = np.floor(y)
                    fx = x - x0
                    fy = y - y0
                    n_r = tile_shape[kb, 0]
                    n_c = tile_shape[kb, 1]
                    i0 = np.int64(x0)
                    j0 = np.int64(y0)
                    i1 = i0 + 1
                    j1 = j0 + 1
                    if wraps[kb] == 0:
                        i0 %= n_c
                        i1 %= n_c
                        j0 %= n_r
                        j1 %= n_r
                    else:
                        i0 = min(max(i0, 0), n_c - 1)
                        i1 = min(max(i1, 0), n_c - 1)
                        j0 = min(max(j0, 0), n_r - 1)
                        j1 = min(max(j1, 0), n_r - 1)
                    base = tile_at[kb]
                    for ch in range(n_ch):
                        t00 = tiles[base + (j0 * n_c + i0) * n_ch + ch]
                        t01 = tiles[base + (j0 * n_c + i1) * n_ch + ch]
                        t10 = tiles[base + (j1 * n_c + i0) * n_ch + ch]
                        t11 = tiles[base + (j1 * n_c + i1) * n_ch + ch]
                        out[r, c, ch] += inv * ((1 - fy) * ((1 - fx) * t00 + fx * t01) + fy * ((1 - fx) * t10 + fx * t11))
    return out


def supersampled_pinhole(plates, *, width_px: int, height_px: int, f_px: float, camera_z_mm: float = 0.0,
                         rgb: bool = False, radiance: float = 1.0, supersample: int = SCENE_AIF_SUPERSAMPLE,
                         engine: str = "compiled") -> np.ndarray:
    """The deterministic all-in-focus (pinhole) image of any ``plates``, slanted ones included.

    Each pixel is the mean over a ``supersample x supersample`` grid of sub-pixel samples (the
    centres of the grid's cells over the pixel square), each sample the bilinear texture (times
    ``radiance``) of the nearest plate its ray meets, 0 where it meets none (the module docstring
    says how the texture is placed: as Mitsuba places it). float32 ``(H, W)`` (``(H, W, 3)`` with
    ``rgb``). ``engine``: ``"compiled"`` (a numba loop, single-threaded) or ``"numpy"`` (the same
    sums through :func:`~vtcsuite.scenes.geometry.intersect` and :func:`bilinear_lookup`, vectorised:
    the independent route the tests compare it with; equal to float rounding).

    Raises
    ------
    ValueError
        ``supersample`` not a positive integer; a plate with a size, texel or offset that is not
        valid (naming it); no plates; an unknown ``engine``.
    """
    n = int(supersample) if isinstance(supersample, (int, np.integer)) else -1
    if n < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    if engine not in ("compiled", "numpy"):
        raise ValueError(f"engine must be 'compiled' or 'numpy', got {engine!r}")
    if not plates:
        raise ValueError("plates: need at least one plate, got none")
    for k, p in enumerate(plates):
        _check_plate(p, k, camera_z_mm)
    W, H, f = int(width_px), int(height_px), float(f_px)
    n_ch = 3 if rgb else 1
    tiles = []
    for p in plates:
        ts, centre, wrap = _plate_tile(p, rgb)
        tiles.append((np.stack(ts, axis=-1), centre, wrap))
    if engine == "compiled":
        flat = np.concatenate([np.ascontiguousarray(t, dtype=np.float64).ravel() for t, _, _ in tiles])
        at = np.cumsum([0] + [t.size for t, _, _ in tiles[:-1]]).astype(np.int64)
        out = _aif_kernel(W, H, f, n, np.array([p.centre_at(camera_z_mm) for p in plates], dtype=np.float64),
                          np.array([p.R for p in plates], dtype=np.float64),
                          np.array([[float(v) for v in p.half_size_mm] for p in plates], dtype=np.float64),
                          np.array([[float(p.texel_mm), float(p.offset_mm[0]), float(p.offset_mm[1]), c[0], c[1]]
                                    for p, (_, c, _) in zip(plates, tiles)], dtype=np.float64),
                          np.array([0 if w == "repeat" else 1 for _, _, w in tiles], dtype=np.int64),
                          flat, at, np.array([t.shape[:2] for t, _, _ in tiles], dtype=np.int64), n_ch)
    else:
        out = _supersampled_numpy(plates, tiles, W, H, f, n, n_ch, camera_z_mm)
    out *= float(radiance)
    return (out if rgb else out[..., 0]).astype(np.float32)


def _supersampled_numpy(plates, tiles, W, H, f, n, n_ch, camera_z_mm, rows_per_chunk: int = 16):
    sub = (np.arange(n) + 0.5) / n
    u = (np.arange(W)[:, None] + sub[None, :]).ravel()  # sub-sample columns, pixel-major
    out = np.zeros((H, W, n_ch))
    for r0 in range(0, H, rows_per_chunk):
        r1 = min(H, r0 + rows_per_chunk)
        v = (np.arange(r0, r1)[:, None] + sub[None, :]).ravel()
        cols, rows = np.meshgrid(u, v)
        d = pixel_rays(W, H, f, cols=cols, rows=rows)
        Z, idx = intersect(plates, d, camera_z_mm=camera_z_mm)
        acc = np.zeros(Z.shape + (n_ch,))
        for k, p in enumerate(plates):
            m = idx == k
            if not m.any():
                continue
            tile, (c_row, c_col), wrap = tiles[k]
            R, c = p.R, p.centre_at(camera_z_mm)
            hit = Z[m][:, None] * d[m] - c
            dx, dy = (float(x) for x in p.offset_mm)
            texel = float(p.texel_mm)
            col = c_col + (hit @ R[:, 0] + dx) / texel
            row = c_row + (hit @ R[:, 1] + dy) / texel
            acc[m] = bilinear_lookup(tile, col, row, wrap)
        out[r0:r1] = acc.reshape(r1 - r0, n, W, n, n_ch).mean(axis=(1, 3))  # each pixel's n x n sub-samples
    return out


def reference_aif(plates, *, width_px: int, height_px: int, f_px: float, camera_z_mm: float = 0.0,
                  rgb: bool = False, radiance: float = 1.0, supersample: int = SCENE_AIF_SUPERSAMPLE):
    """``(image, info)``: the noise-free all-in-focus image of ``plates``, the method a scene frame's
    ``aif.*`` channels use. Every plate fronto-parallel: the exact integral
    (:func:`reference_pinhole`, ``info = {"aif_method": "exact", "aif_supersample": 0}``); else
    :func:`supersampled_pinhole` (``{"aif_method": "supersampled", "aif_supersample": n}``)."""
    if all(p.fronto for p in plates):
        img = reference_pinhole(plates, width_px=width_px, height_px=height_px, f_px=f_px, camera_z_mm=camera_z_mm,
                                rgb=rgb, radiance=radiance)
        return img, {"aif_method": "exact", "aif_supersample": 0}
    img = supersampled_pinhole(plates, width_px=width_px, height_px=height_px, f_px=f_px, camera_z_mm=camera_z_mm,
                               rgb=rgb, radiance=radiance, supersample=supersample)
    return img, {"aif_method": "supersampled", "aif_supersample": int(supersample)}


def reference_defocus_single(plate, *, width_px: int, height_px: int, f_px: float, aperture_radius_mm: float,
                             focus_distance_mm: float, camera_z_mm: float = 0.0, rgb: bool = False,
                             radiance: float = 1.0) -> np.ndarray:
    """The noise-free thin-lens image of ONE fronto-parallel ``plate`` that covers the view.

    The pinhole pixel integrals (:func:`pinhole_integrals`) on a grid padded by the blur, convolved
    with the disc of radius ``|coc_px| = a f_px |1/R0 - 1/Z|`` (``a`` = ``aperture_radius_mm``,
    ``R0`` = ``focus_distance_mm``, ``Z`` the plate's depth after ``camera_z_mm``), cropped to
    ``(H, W)`` (``(H, W, 3)`` with ``rgb``), times ``radiance``; float32. The method, and the
    result to float32 rounding, of :func:`vtcsuite.render.reference.render_reference`.

    Raises
    ------
    ValueError
        Naming the plate, when it is not fronto-parallel, or does not cover the view plus the blur
        margin (both sizes given).
    """
    _check_fronto([plate], camera_z_mm)
    W, H = int(width_px), int(height_px)
    Z = float(plate.centre_at(camera_z_mm)[2])
    sigma = abs(float(coc_map(Z, aperture_radius_mm=aperture_radius_mm, f_px=f_px,
                              focus_distance_mm=focus_distance_mm)))
    pad = math.ceil(sigma + 0.5) + 1
    u0, u1, v0, v1 = plate_image_box(plate, width_px=W, height_px=H, f_px=f_px, camera_z_mm=camera_z_mm)
    if u0 > -pad or u1 < W + pad or v0 > -pad or v1 < H + pad:
        mm_per_px = Z / float(f_px)
        raise ValueError(f"plate {plate.name!r} ({2 * float(plate.half_size_mm[0]):.4g} x "
                         f"{2 * float(plate.half_size_mm[1]):.4g} mm at depth {Z:g} mm) does not cover the view plus "
                         f"blur: needs [{-pad}, {W + pad}] x [{-pad}, {H + pad}] px, i.e. "
                         f"{(W + 2 * pad) * mm_per_px:.4g} x {(H + 2 * pad) * mm_per_px:.4g} mm about the axis; "
                         f"covers [{u0:.4g}, {u1:.4g}] x [{v0:.4g}, {v1:.4g}] px")
    if sigma < 1e-6:
        pin = pinhole_integrals([plate], width_px=W, height_px=H, f_px=f_px, camera_z_mm=camera_z_mm, rgb=rgb,
                                pad_px=pad)
        return (float(radiance) * pin[pad:pad + H, pad:pad + W]).astype(np.float32)
    s = SUPERSAMPLE  # the sub-pixel grid of render_reference: the same camera s times finer
    pin = pinhole_integrals([plate], width_px=s * W, height_px=s * H, f_px=s * float(f_px), camera_z_mm=camera_z_mm,
                            rgb=rgb, pad_px=s * pad)

    def blur(p):
        return defocus_subpixels(p, pad_px=pad, radius_px=sigma, supersample=s, height_px=H, width_px=W)

    out = np.stack([blur(pin[..., c]) for c in range(3)], axis=-1) if rgb else blur(pin)
    return (float(radiance) * out).astype(np.float32)
