"""Proximity sensing on one consistent snapshot of the world (all robots at once)."""

from __future__ import annotations

import numpy as np

from khepera_common.geometry import ray_circles, ray_segments
from khepera_common.model import DEFAULT_MODEL, KheperaModel


def ir_rays(pose, model: KheperaModel = DEFAULT_MODEL):
    """Ray origins and unit directions, each (8 * n_rays, 2), world frame, for one pose."""
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    angles = np.asarray(model.ir_angles_rad)
    origins_angle = theta + angles
    origins = np.stack(
        [x + model.body_radius_m * np.cos(origins_angle), y + model.body_radius_m * np.sin(origins_angle)], axis=1
    )
    ray_angles = origins_angle[:, None] + np.asarray(model.ir_ray_offsets_rad)[None, :]
    n_rays = ray_angles.shape[1]
    dirs = np.stack([np.cos(ray_angles), np.sin(ray_angles)], axis=-1).reshape(-1, 2)
    return np.repeat(origins, n_rays, axis=0), dirs


def ir_distances(pose, segments, circle_centres, circle_radii, model: KheperaModel = DEFAULT_MODEL):
    """(8,) distance seen by each sensor, m: the nearest hit over its rays; inf if none."""
    origins, dirs = ir_rays(pose, model)
    d = np.minimum(ray_segments(origins, dirs, segments), ray_circles(origins, dirs, circle_centres, circle_radii))
    return d.reshape(len(model.ir_angles_rad), -1).min(axis=1)
