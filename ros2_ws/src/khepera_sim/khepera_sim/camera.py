"""The turret camera: an RGB image seen from the robot, by ray casting one ray per column.

Walls are WALL_HEIGHT_M high, grey, darker with distance; round things (landmarks,
robots, the red ball) are upright cylinders of their height (the ball: a sphere). The
camera looks along the heading from camera_height_m above the floor (pinhole, square
pixels). Pure numpy; nothing here feeds the proximity sensors.
"""

from __future__ import annotations

import numpy as np

from khepera_common.geometry import ray_segments
from khepera_common.model import CameraModel, KheperaModel, DEFAULT_MODEL
from khepera_common.world import WALL_HEIGHT_M

SKY_RGB = np.array([30, 30, 40], dtype=np.uint8)
FLOOR_RGB = np.array([90, 80, 70], dtype=np.uint8)
WALL_RGB = np.array([210, 210, 200], dtype=float)


def column_rays(pose, cam: CameraModel):
    """Unit directions (W, 2) of the column rays, left to right, and their angle to the axis."""
    u = (np.arange(cam.width) + 0.5 - 0.5 * cam.width) / cam.focal_px  # + to the right
    offsets = -np.arctan(u)  # CCW positive
    angles = pose[2] + offsets
    return np.stack([np.cos(angles), np.sin(angles)], axis=1), np.cos(offsets)


def _rows(depth, cos_off, z_top, z_bottom, cam: CameraModel, cam_z: float):
    """Image rows (top, bottom) of a vertical span [z_bottom, z_top] seen at ray distance depth."""
    forward = np.maximum(depth * cos_off, 1e-6)  # distance along the optical axis
    top = 0.5 * cam.height - cam.focal_px * (z_top - cam_z) / forward
    bottom = 0.5 * cam.height - cam.focal_px * (z_bottom - cam_z) / forward
    return top, bottom


def _paint(image, depth_buf, depth, top, bottom, rgb_cols):
    """Paint per column the rows [top, bottom) with rgb_cols (W, 3) where depth < depth_buf."""
    h = image.shape[0]
    rows = np.arange(h)[:, None]
    mask = (rows >= top[None]) & (rows < bottom[None]) & (depth < depth_buf)[None]
    image[mask] = np.broadcast_to(rgb_cols[None], image.shape)[mask]


def render_camera(
    pose, segments, circles, cam: CameraModel = CameraModel(), model: KheperaModel = DEFAULT_MODEL
) -> np.ndarray:
    """(H, W, 3) uint8 RGB view from `pose`; circles: iterable of (x, y, r, height, rgb, kind)."""
    pose = np.asarray(pose, dtype=float)
    dirs, cos_off = column_rays(pose, cam)
    origin = np.repeat(pose[None, :2], cam.width, axis=0)
    image = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
    image[: cam.height // 2] = SKY_RGB
    image[cam.height // 2 :] = FLOOR_RGB
    cam_z = model.camera_height_m
    wall_d = np.minimum(ray_segments(origin, dirs, segments), cam.max_depth_m)
    top, bottom = _rows(wall_d, cos_off, WALL_HEIGHT_M, 0.0, cam, cam_z)
    shade = np.clip(1.0 - 0.25 * wall_d, 0.35, 1.0)[:, None]
    _paint(image, np.full(cam.width, np.inf), wall_d, top, bottom, (WALL_RGB * shade).astype(np.uint8))
    depth_buf = wall_d.copy()
    # Far to near, so nearer round things cover farther ones.
    items = sorted(
        (c for c in circles if np.hypot(c[0] - pose[0], c[1] - pose[1]) > c[2] + 1e-6),
        key=lambda c: -np.hypot(c[0] - pose[0], c[1] - pose[1]),
    )
    for x, y, radius, height, rgb, kind in items:
        f = origin - np.array([x, y])
        b = np.einsum("ij,ij->i", f, dirs)
        c = np.einsum("ij,ij->i", f, f) - radius**2
        disc = b * b - c
        hit = disc >= 0
        t = np.where(hit, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
        hit &= t > 0
        if not hit.any():
            continue
        depth = np.where(hit, t, np.inf)
        centre_t = -b  # along-ray distance of the axis
        if kind == "ball":
            # A sphere resting on the floor: the ray passes at perpendicular distance p
            # from its centre and sees the vertical chord of half-height sqrt(r^2 - p^2).
            perp2 = (c + radius**2) - b * b
            half = np.sqrt(np.maximum(radius**2 - perp2, 0.0))
            top, bottom = _rows(np.maximum(centre_t, 1e-6), cos_off, radius + half, radius - half, cam, cam_z)
        else:
            top, bottom = _rows(depth, cos_off, height, 0.0, cam, cam_z)
        lit = np.clip(1.0 - 0.2 * np.where(hit, t, 0), 0.5, 1.0)[:, None]
        colour = (np.asarray(rgb, dtype=float)[None] * lit).astype(np.uint8)
        _paint(image, depth_buf, depth, top, bottom, colour)
        depth_buf = np.minimum(depth_buf, depth)
    return image
