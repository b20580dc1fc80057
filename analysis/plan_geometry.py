"""Plan-view (2-D, top-down) geometry of an observer moving among straight walls: distances between
segments, the first contact of a moving disc with a wall, angle wrapping.

Lengths in mm; points are ``(x, y)`` pairs (any sequence of two numbers); angles in degrees. Pure
functions, no spec access: the closed loop (:mod:`vtcsuite.experiments.navigation`) and the metrics of
its runs (:mod:`vtcsuite.analysis.navigation_metrics`) call them with a world's wall segments.
"""

from __future__ import annotations

import numpy as np

__all__ = ["contact_fraction", "crossing_fraction", "nearest_point_on_segment", "point_segment_distance_mm",
           "segment_distance_mm", "segments_cross", "wrap_deg"]


def nearest_point_on_segment(p, a, b) -> np.ndarray:
    """The point of the segment ``a -> b`` nearest ``p``: ``a + u (b - a)``, ``u = clip((p - a).(b - a) / |b - a|^2, 0, 1)``
    (``a`` itself for a degenerate segment)."""
    p, a, b = (np.asarray(v, float) for v in (p, a, b))
    d = b - a
    L2 = float(d @ d)
    u = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ d) / L2))
    return a + u * d


def point_segment_distance_mm(p, a, b) -> float:
    """Distance (mm) from the point ``p`` to the segment ``a -> b``."""
    return float(np.hypot(*(np.asarray(p, float) - nearest_point_on_segment(p, a, b))))


def segments_cross(p0, p1, a, b) -> bool:
    """Whether the segments ``p0 -> p1`` and ``a -> b`` cross properly (each one's end points strictly on
    opposite sides of the other's line; touching or collinear segments do not cross)."""
    def orient(u, v, w):
        return (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0])
    o1, o2 = orient(p0, p1, a), orient(p0, p1, b)
    o3, o4 = orient(a, b, p0), orient(a, b, p1)
    return o1 * o2 < 0 and o3 * o4 < 0


def crossing_fraction(p0, p1, a, b) -> float:
    """The fraction ``s`` along ``p0 -> p1`` at which it meets the line through ``a`` and ``b``
    (``p0 + s (p1 - p0)`` on that line; inf or NaN for parallel lines)."""
    p0, p1, a, b = (np.asarray(v, float) for v in (p0, p1, a, b))
    d, e = p1 - p0, b - a
    den = d[0] * e[1] - d[1] * e[0]
    w = a - p0
    return float((w[0] * e[1] - w[1] * e[0]) / den)


def segment_distance_mm(p0, p1, a, b) -> float:
    """Plan distance (mm) between the segments ``p0 -> p1`` (a motion) and ``a -> b`` (a wall).

    Zero where they cross; otherwise the least of the four end-point-to-segment distances (the
    minimum of the distance between two non-crossing segments in the plane lies at an end point).
    """
    if segments_cross(p0, p1, a, b):
        return 0.0
    return min(point_segment_distance_mm(p0, a, b), point_segment_distance_mm(p1, a, b),
               point_segment_distance_mm(a, p0, p1), point_segment_distance_mm(b, p0, p1))


def contact_fraction(p0, p1, a, b, radius_mm: float) -> float:
    """Smallest s in [0, 1] with dist(p0 + s (p1 - p0), wall a -> b) <= radius_mm: where a disc of that radius
    moving from ``p0`` to ``p1`` first touches the wall (the caller checks that it does). The distance along
    a line to a segment is convex in s: ternary search for its minimiser, then bisection on [0, s_min], to 1e-12."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)

    def dist(s):
        return point_segment_distance_mm(p0 + s * (p1 - p0), a, b)
    if dist(0.0) <= radius_mm:
        return 0.0
    lo, hi = 0.0, 1.0
    for _ in range(100):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if dist(m1) <= dist(m2):
            hi = m2
        else:
            lo = m1
    s_min = 0.5 * (lo + hi)
    if segments_cross(p0, p1, a, b):  # crossing: the minimum is 0 at the crossing
        s_min = crossing_fraction(p0, p1, a, b)
    lo, hi = 0.0, s_min
    for _ in range(60):
        m = 0.5 * (lo + hi)
        if dist(m) <= radius_mm:
            hi = m
        else:
            lo = m
    return hi


def wrap_deg(a: float) -> float:
    """An angle in [-180, 180) deg."""
    return float((float(a) + 180.0) % 360.0 - 180.0)
