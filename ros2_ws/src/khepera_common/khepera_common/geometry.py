"""2-D geometry on numpy arrays: rectangles as segments, ray casting, circle clearance.

Shared by the IR sensors, the camera, the collision test and the fast batch engine's
reference tests, so that "what is hit" has one definition.
"""

from __future__ import annotations

import numpy as np

NO_HIT = np.inf


def box_corners(x1, y1, x2, y2, rotation_rad):
    """(4, 2) corners, counter-clockwise, of the rectangle with opposite corners
    (x1, y1), (x2, y2) rotated by rotation_rad about its centre (thesis' Box)."""
    lo_x, hi_x = min(x1, x2), max(x1, x2)
    lo_y, hi_y = min(y1, y2), max(y1, y2)
    local = np.array([[lo_x, lo_y], [hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y]], dtype=float)
    centre = local.mean(axis=0)
    c, s = np.cos(rotation_rad), np.sin(rotation_rad)
    rot = np.array([[c, -s], [s, c]])
    return (local - centre) @ rot.T + centre


def polygons_to_segments(polygons: np.ndarray) -> np.ndarray:
    """(N, 4, 2) quads -> (4N, 2, 2) edge segments [start, end]."""
    polygons = np.asarray(polygons, dtype=float).reshape(-1, 4, 2)
    starts = polygons.reshape(-1, 2)
    ends = np.roll(polygons, -1, axis=1).reshape(-1, 2)
    return np.stack([starts, ends], axis=1)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def ray_segments(origins, directions, segments):
    """Distance along each ray (R,) to the nearest segment, inf where none is hit.

    origins, directions: (R, 2), directions of unit length; segments: (S, 2, 2).
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    directions = np.asarray(directions, dtype=float).reshape(-1, 2)
    if len(segments) == 0:
        return np.full(len(origins), NO_HIT)
    a = segments[None, :, 0, :]
    e = segments[None, :, 1, :] - a
    ao = a - origins[:, None, :]
    d = directions[:, None, :]
    denom = _cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(ao, e) / denom
        u = _cross(ao, d) / denom
    hit = (denom != 0) & (t >= 0) & (u >= 0) & (u <= 1)
    return np.where(hit, t, NO_HIT).min(axis=1)


def ray_circles(origins, directions, centres, radii):
    """Distance along each ray (R,) to the nearest circle, inf where none is hit;
    0 for a ray starting inside a circle."""
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    directions = np.asarray(directions, dtype=float).reshape(-1, 2)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) == 0:
        return np.full(len(origins), NO_HIT)
    f = origins[:, None, :] - centres[None, :, :]
    b = np.einsum("rkj,rj->rk", f, directions)
    c = np.einsum("rkj,rkj->rk", f, f) - np.asarray(radii, dtype=float)[None, :] ** 2
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = np.where(c <= 0, 0.0, -b - sq)
    hit = (disc >= 0) & (t >= 0)
    return np.where(hit, t, NO_HIT).min(axis=1)


def point_segment_distance(points, segments):
    """(P, S) distances from each point (P, 2) to each segment (S, 2, 2)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    a = segments[None, :, 0, :]
    e = segments[None, :, 1, :] - a
    ap = points[:, None, :] - a
    len2 = np.einsum("psj,psj->ps", e, e)
    u = np.clip(np.einsum("psj,psj->ps", ap, e) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    closest = a + u[..., None] * e
    return np.linalg.norm(points[:, None, :] - closest, axis=-1)


def points_in_quads(points, quads):
    """(P,) True where a point lies inside (or on) any convex counter-clockwise quad (N, 4, 2)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    quads = np.asarray(quads, dtype=float).reshape(-1, 4, 2)
    if len(quads) == 0:
        return np.zeros(len(points), dtype=bool)
    a = quads[None, :, :, :]
    e = np.roll(quads, -1, axis=1)[None] - a
    ap = points[:, None, None, :] - a
    inside = (_cross(e, ap) >= 0).all(axis=2)
    return inside.any(axis=1)


def circle_clearance(centres, radius, segments, quads, obstacle_centres=(), obstacle_radii=()):
    """(P,) free distance between circles of `radius` at `centres` and the obstacles:
    negative where they overlap; a centre inside a box counts as -radius or less."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    clearance = np.full(len(centres), np.inf)
    if len(segments):
        clearance = point_segment_distance(centres, segments).min(axis=1) - radius
        inside = points_in_quads(centres, quads)
        clearance = np.where(inside, -radius - clearance - radius, clearance)
    if len(obstacle_centres):
        oc = np.asarray(obstacle_centres, dtype=float).reshape(-1, 2)
        gap = np.linalg.norm(centres[:, None, :] - oc[None], axis=-1) - radius - np.asarray(obstacle_radii)[None]
        clearance = np.minimum(clearance, gap.min(axis=1))
    return clearance
