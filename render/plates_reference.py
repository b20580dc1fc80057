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

Thin lens, one plate (:func:`reference_defocus_single`). A single fronto-parallel plate that covers
the view: the pinhole integrals on a sub-pixel grid padded by the blur radius, convolved with the
uniform disc of radius ``|coc_px| = a f_px |1/R0 - 1/Z|`` through its exact transfer function and
averaged back to pixels (:func:`vtcsuite.render.reference.defocus_subpixels`): the method of :func:`vtcsuite.render.reference.render_reference`, which it equals on the
equivalent paper-kind spec.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse

from vtcsuite.scenes.geometry import coc_map
from vtcsuite.scenes.textures import load_texture_image, load_texture_rgb, texture_layout

from .reference import SUPERSAMPLE, defocus_subpixels

__all__ = ["clipped_tent_weights", "pinhole_integrals", "plate_image_box", "reference_defocus_single",
           "reference_pinhole"]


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
