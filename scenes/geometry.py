r"""Scene geometry of the multi-surface scene kinds: textured plates in camera space, pixel rays,
and the exact depth and circle-of-confusion maps.

Frame. The OpenCV camera frame, in millimetres: ``x`` to the image's right (the column index
grows), ``y`` down (the row index grows), ``z`` forward along the optical axis, the pinhole (the
lens centre) at the origin. Pixel ``(col, row)`` has its centre at the continuous image point
``(col + 0.5, row + 0.5)``; the ray through ``(u, v)`` has direction

.. math:: d = \left(\frac{u - W/2}{f_{px}}, \frac{v - H/2}{f_{px}}, 1\right)

so that the point ``t d`` has depth ``Z = t``. Mitsuba's world is this frame turned 180 deg about
``z`` (:data:`TO_MITSUBA`): its sensor looks along ``+z`` with up ``+y``, and world ``+x`` shows on
the image's left.

Plates. A :class:`Plate` is a rectangle with a texture: its centre, its in-plane axes ``e_x``
(along the texture's columns) and ``e_y`` (along its rows) and its half sizes. A fronto-parallel
plate has ``e_x = x``, ``e_y = y``: the texture appears upright, row 0 at the top.
:func:`slant_rotation` gives the axes of a slanted plate: ``R = R_y(about_y) R_x(about_x)``
(right-handed rotations about the camera's ``x`` and ``y`` axes), so a positive ``about_y`` brings
the plate's right side nearer, a positive ``about_x`` its bottom side farther.

Motion. The camera advances along its optical axis by ``s`` mm (:func:`depth_map`'s
``camera_z_mm``); every plate's depth falls by ``s``. At a fixed pixel, with unit normal ``n`` of
the plate seen there, ``Z = (n . c - s n_z) / (n . d)``, hence exactly

.. math:: \dot Z = -\dot s \frac{n_z}{n \cdot d}, \qquad \ddot Z = -\ddot s \frac{n_z}{n \cdot d}

(:func:`depth_derivatives`): the range rate a fixed image window sees, which for a slanted plate is
not the camera speed.

Circle of confusion. ``coc_px = a f_px (1/R0 - 1/Z)`` (Eq. A4 of seed 000 with its sign kept,
:func:`vtcsuite.imaging.blur_radius`): positive behind the focal plane (``Z > R0``), negative in
front of it, zero on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vtcsuite.imaging import blur_radius

__all__ = ["TO_MITSUBA", "Plate", "coc_map", "depth_derivatives", "depth_map", "fronto_rotation", "intersect",
           "pixel_rays", "plate_corners", "slant_rotation"]

#: The rotation from this module's camera frame to Mitsuba's world frame (180 deg about z).
TO_MITSUBA = np.diag([-1.0, -1.0, 1.0])


def slant_rotation(about_x_deg: float, about_y_deg: float) -> np.ndarray:
    """``R_y(about_y) R_x(about_x)``: columns are a slanted plate's ``e_x``, ``e_y`` and normal."""
    ax, ay = math.radians(float(about_x_deg)), math.radians(float(about_y_deg))
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    return ry @ rx


def fronto_rotation() -> np.ndarray:
    return np.eye(3)


@dataclass(frozen=True)
class Plate:
    """A textured rectangle in the camera frame at the first frame (camera at ``z = 0``).

    ``centre_mm``: ``(x, y, z)``; ``rotation``: 3x3, columns ``e_x``, ``e_y``, normal (``+z``-ish,
    away from the camera); ``half_size_mm``: ``(half width along e_x, half height along e_y)``;
    ``texel_mm``: the texture's physical texel; ``tiling`` and ``offset_mm``: how the source image
    covers the plate (:mod:`vtcsuite.scenes.textures`): the plate's centre sees the image centre
    moved by ``offset_mm`` (along its columns, rows). ``name`` says which spec entry it is.
    """

    name: str
    texture: str
    centre_mm: tuple
    rotation: tuple
    half_size_mm: tuple
    texel_mm: float
    tiling: str = "repeat"
    offset_mm: tuple = (0.0, 0.0)
    _R: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        R = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        object.__setattr__(self, "_R", R)

    @property
    def R(self) -> np.ndarray:
        return self._R.copy()

    @property
    def normal(self) -> np.ndarray:
        return self._R[:, 2].copy()

    @property
    def fronto(self) -> bool:
        return bool(np.allclose(self._R, np.eye(3), atol=1e-12))

    def centre_at(self, camera_z_mm: float = 0.0) -> np.ndarray:
        """The centre in the camera frame after the camera advanced ``camera_z_mm`` along ``z``."""
        c = np.asarray(self.centre_mm, dtype=np.float64).copy()
        c[2] -= float(camera_z_mm)
        return c


def plate_corners(plate: Plate, camera_z_mm: float = 0.0) -> np.ndarray:
    """The four corners ``(4, 3)`` in the camera frame (order: -x-y, +x-y, +x+y, -x+y in plate axes)."""
    c, R = plate.centre_at(camera_z_mm), plate.R
    hx, hy = (float(v) for v in plate.half_size_mm)
    return np.array([c + sx * hx * R[:, 0] + sy * hy * R[:, 1] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def pixel_rays(width_px: int, height_px: int, f_px: float, *, cols=None, rows=None, pad_px: int = 0) -> np.ndarray:
    """Ray directions ``(..., 3)`` (``z = 1``) through pixel centres.

    Default: every pixel, shape ``(H + 2 pad, W + 2 pad, 3)`` (``pad_px`` extra pixels on each side,
    for checks of a margin around the view). With ``cols`` and ``rows`` (continuous image
    coordinates, broadcast together): the rays through those points.
    """
    W, H = int(width_px), int(height_px)
    if cols is None:
        u = np.arange(-pad_px, W + pad_px) + 0.5
        v = np.arange(-pad_px, H + pad_px) + 0.5
        cols, rows = np.meshgrid(u, v)
    cols, rows = np.broadcast_arrays(np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64))
    return np.stack([(cols - 0.5 * W) / f_px, (rows - 0.5 * H) / f_px, np.ones_like(cols)], axis=-1)


def intersect(plates, dirs: np.ndarray, *, camera_z_mm: float = 0.0):
    """The first plate each ray from the pinhole meets: ``(Z_mm, index)``.

    ``dirs``: ``(..., 3)`` directions with ``z = 1`` (:func:`pixel_rays`). ``Z_mm``: depth of the
    nearest hit in front of the camera (``inf`` where the ray meets no plate); ``index``: the plate's
    position in ``plates`` (``-1`` for none). A hit exactly on a plate's border counts (closed
    rectangles); ties of depth go to the first plate listed.
    """
    d = np.asarray(dirs, dtype=np.float64)
    Z = np.full(d.shape[:-1], np.inf)
    idx = np.full(d.shape[:-1], -1, dtype=np.int64)
    for k, p in enumerate(plates):
        c, R = p.centre_at(camera_z_mm), p.R
        n = R[:, 2]
        nd = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(np.abs(nd) > 1e-15, float(n @ c) / nd, np.inf)
        hit = t[..., None] * d - c
        lx, ly = hit @ R[:, 0], hit @ R[:, 1]
        hx, hy = (float(v) for v in p.half_size_mm)
        tol = 1e-9 * max(hx, hy, 1.0)
        inside = (t > 0) & (np.abs(lx) <= hx + tol) & (np.abs(ly) <= hy + tol)
        nearer = inside & (t < Z)
        Z = np.where(nearer, t, Z)  # d_z = 1, so the ray parameter is the depth
        idx = np.where(nearer, k, idx)
    return Z, idx


def depth_map(plates, width_px: int, height_px: int, f_px: float, *, camera_z_mm: float = 0.0,
              pad_px: int = 0):
    """``(Z_mm, index)`` maps ``(H, W)`` through every pixel centre (see :func:`intersect`)."""
    return intersect(plates, pixel_rays(width_px, height_px, f_px, pad_px=pad_px), camera_z_mm=camera_z_mm)


def coc_map(Z_mm, *, aperture_radius_mm: float, f_px: float, focus_distance_mm: float) -> np.ndarray:
    """Signed blur-circle radius in px, ``a f_px (1/R0 - 1/Z)`` (> 0 behind the focal plane)."""
    Z = np.asarray(Z_mm, dtype=np.float64)
    return np.asarray(blur_radius(Z, float(focus_distance_mm), float(aperture_radius_mm) * float(f_px)),
                      dtype=np.float64)


def depth_derivatives(plates, dirs: np.ndarray, *, camera_z_mm: float, speed_mm_s: float, accel_mm_s2: float = 0.0):
    """``(Z, Z_dot, Z_ddot, index)`` seen along fixed rays ``dirs`` while the camera advances along
    ``z`` at ``speed_mm_s`` (and ``accel_mm_s2``): exact, from the plate each ray meets."""
    d = np.asarray(dirs, dtype=np.float64)
    Z, idx = intersect(plates, d, camera_z_mm=camera_z_mm)
    zd = np.full(Z.shape, np.nan)
    zdd = np.full(Z.shape, np.nan)
    for k, p in enumerate(plates):
        m = idx == k
        if not m.any():
            continue
        n = p.normal
        g = n[2] / (d[m] @ n)
        zd[m] = -float(speed_mm_s) * g
        zdd[m] = -float(accel_mm_s2) * g
    return Z, zd, zdd, idx
