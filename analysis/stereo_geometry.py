"""The stereo rig's geometry as the detector sees it (pure numerics, arrays in, arrays out).

Height above the ground along each pixel's ray (:func:`ray_down_factor`, :func:`height_from_depth_mm`), the
horizontal distance of a ground point from its depth (:func:`ground_distance_mm`), which left pixels the
right camera sees (:func:`visible_in_right`), and the detector's non-overlapping windows (:func:`tiles` and
the any/all/mean reductions over them). Lengths in mm, angles in degrees, conventions of
:mod:`vtcsuite.analysis.stereo_model`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ground_distance_mm", "height_from_depth_mm", "ray_down_factor", "tile_all", "tile_any", "tile_mean",
           "tiles", "visible_in_right"]


def ray_down_factor(rows_px: int, cols_px: int, f_px: float, pitch_deg: float, *, level: int = 0) -> np.ndarray:
    r"""Per pixel of a pyramid level, the downward component of its ray per mm of depth, ``g`` (rows, cols).

    A point at depth ``Z`` (mm, along the optical axis) on the ray through pixel row ``v`` lies
    ``Z g`` below the camera, with the optical axes pitched down by :math:`\theta` = ``pitch_deg``:

    .. math:: g = \frac{v - c_y}{f} \cos\theta + \sin\theta, \qquad h = H - Z g

    (``h`` the height above the ground plane, ``H`` the cameras' height). Pixel centres at
    ``v = i + 0.5``; the principal point of level ``l`` is where REDUCE puts it
    (:func:`vtcsuite.imaging.pyramid_reduce`: reduced pixel ``i`` is full-resolution pixel ``2^l i``),
    ``c_y = rows / 2 + (1 - 2^{-l}) / 2``. ``g`` does not depend on the column (rectified, no roll).
    """
    v = np.arange(int(rows_px)) + 0.5
    cy = 0.5 * int(rows_px) + 0.5 * (1.0 - 2.0 ** -int(level))
    t = math.radians(float(pitch_deg))
    g = (v - cy) / float(f_px) * math.cos(t) + math.sin(t)
    return np.broadcast_to(g[:, None], (int(rows_px), int(cols_px))).copy()


def height_from_depth_mm(depth_mm, down_factor, camera_height_mm: float) -> np.ndarray:
    """Height above the ground plane (mm) of the point at ``depth_mm`` on each pixel's ray: ``H - Z g``
    (:func:`ray_down_factor`); NaN where the depth is NaN."""
    return float(camera_height_mm) - np.asarray(depth_mm, float) * np.asarray(down_factor, float)


def tiles(a, w: int) -> np.ndarray:
    """``(R // w, C // w, w * w)`` view of the top-left tiles of a 2-D array (the detector's windows)."""
    R, C = a.shape
    nr, nc = R // w, C // w
    return np.asarray(a)[: nr * w, : nc * w].reshape(nr, w, nc, w).transpose(0, 2, 1, 3).reshape(nr, nc, w * w)


def tile_any(mask, w):
    """Per window: does any pixel of ``mask`` in it hold."""
    return tiles(np.asarray(mask, bool), w).any(axis=-1)


def tile_all(mask, w):
    """Per window: do all pixels of ``mask`` in it hold."""
    return tiles(np.asarray(mask, bool), w).all(axis=-1)


def tile_mean(values, w):
    """Per window: the mean of the finite ``values`` in it (NaN where none is)."""
    with np.errstate(invalid="ignore"):
        return np.nanmean(tiles(np.asarray(values, float), w), axis=-1) if w > 1 else tiles(values, w)[..., 0]


def visible_in_right(truth_left: dict, truth_right: dict, *, tol_px: float = 1.0) -> np.ndarray:
    """Left pixels whose surface point the right camera sees: its right image position ``u - d`` lies in the
    frame and the right camera's truth there is the same surface (obstacle id) at the same disparity within
    ``tol_px`` (not occluded, not outside the right view)."""
    d = np.asarray(truth_left["disparity_px"], float)
    ids = np.asarray(truth_left["obstacle_id"])
    R, C = d.shape
    ok = np.isfinite(d)
    jr = np.rint(np.arange(C)[None, :] - np.where(ok, d, 0.0)).astype(np.int64)
    inside = ok & (jr >= 0) & (jr < C)
    jc = np.clip(jr, 0, C - 1)
    rows = np.broadcast_to(np.arange(R)[:, None], (R, C))
    rid = np.asarray(truth_right["obstacle_id"])[rows, jc]
    rd = np.asarray(truth_right["disparity_px"], float)[rows, jc]
    with np.errstate(invalid="ignore"):
        return inside & (rid == ids) & (np.abs(rd - d) <= tol_px)


def ground_distance_mm(depth_mm, camera_height_mm: float, pitch_deg: float):
    r"""Horizontal distance of a ground point from its depth: :math:`D = (Z - H\sin\theta)/\cos\theta`
    (the inverse of :func:`vtcsuite.analysis.stereo_model.ground_depth_mm` for a point on the ground)."""
    t = math.radians(float(pitch_deg))
    return (np.asarray(depth_mm, float) - float(camera_height_mm) * math.sin(t)) / math.cos(t)

