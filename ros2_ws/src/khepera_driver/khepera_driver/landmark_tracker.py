"""The thesis' orientation sensor (section 3.6.3): follow a coloured landmark in the
camera image and report the robot's heading change. Pure (OpenCV + numpy, no ROS).

The real Khepera II has no compass; the anticipation module needs the heading change
caused by the last command. With the landmark in view and the camera on the robot's axis,
a turn by d_theta (counter-clockwise) moves the landmark's bearing by -d_theta, so

    heading change = -(bearing_now - bearing_before)

Per frame (choices where the thesis is silent):
  1. RGB -> HSV; pixels with hue in [hue_min, hue_max] (OpenCV hue 0-179; hue_min >
     hue_max wraps through 0, which red needs), saturation >= sat_min and value >= val_min;
  2. a 3x3 opening removes isolated pixels;
  3. the largest connected blob of at least min_area_px pixels is the landmark (a
     landmark that is not the largest same-coloured thing in view is out of scope);
  4. its bearing is the mean over its pixels of each pixel column's ray angle, by the
     pinhole model of the simulator's camera (khepera_sim.camera): column i looks at
     -atan((i + 0.5 - W/2) / f), f = (W/2) / tan(hfov/2), counter-clockwise positive.
     Averaging angles (not pixel positions) keeps an upright cylinder's silhouette
     centred on its axis anywhere in the image.
Translation adds parallax: the error is about (sideways motion) / (landmark distance),
so the landmark should be far compared with the robot's motion between two frames (the
thesis placed it straight ahead, across the arena).
No heading change is reported when the landmark is missing from either frame, or
after reset() (source reconnected: the frames are not consecutive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class TrackerConfig:
    hfov_rad: float = math.radians(60.0)  # the simulator's CameraModel default
    hue_min: int = 170  # red: 170..179 and 0..10
    hue_max: int = 10
    sat_min: int = 120
    val_min: int = 70
    min_area_px: int = 20
    max_step_rad: float = math.radians(30.0)  # a larger jump between frames is a mis-detection

    def __post_init__(self):
        if not 0 < self.hfov_rad < math.pi:
            raise ValueError(f"hfov_rad must be in (0, pi), got {self.hfov_rad!r}")
        for name in ("hue_min", "hue_max"):
            if not 0 <= getattr(self, name) <= 179:
                raise ValueError(f"{name} must be an OpenCV hue in [0, 179], got {getattr(self, name)!r}")
        for name in ("sat_min", "val_min"):
            if not 0 <= getattr(self, name) <= 255:
                raise ValueError(f"{name} must be in [0, 255], got {getattr(self, name)!r}")
        if self.min_area_px < 1:
            raise ValueError(f"min_area_px must be >= 1, got {self.min_area_px!r}")
        if not self.max_step_rad > 0:
            raise ValueError(f"max_step_rad must be > 0, got {self.max_step_rad!r}")


@dataclass(frozen=True)
class Observation:
    seen: bool
    bearing_rad: float = math.nan  # counter-clockwise from the optical axis
    centroid_px: tuple = (math.nan, math.nan)
    area_px: int = 0


@dataclass(frozen=True)
class HeadingObservation:
    observation: Observation
    delta_rad: float | None = None  # heading change since the previous frame, CCW positive
    period_s: float | None = None


def landmark_mask(rgb: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """uint8 mask (255 = landmark colour) of an (H, W, 3) uint8 RGB image."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got shape {rgb.shape} dtype {rgb.dtype}")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    lo_sv, hi_sv = (cfg.sat_min, cfg.val_min), (255, 255)
    if cfg.hue_min <= cfg.hue_max:
        mask = cv2.inRange(hsv, (cfg.hue_min, *lo_sv), (cfg.hue_max, *hi_sv))
    else:
        mask = cv2.inRange(hsv, (cfg.hue_min, *lo_sv), (179, *hi_sv)) | cv2.inRange(
            hsv, (0, *lo_sv), (cfg.hue_max, *hi_sv)
        )
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))


def column_bearings(width: int, hfov_rad: float) -> np.ndarray:
    """Ray angle of each pixel column, rad, counter-clockwise (left of the axis positive)."""
    f = 0.5 * width / math.tan(0.5 * hfov_rad)
    return -np.arctan((np.arange(width) + 0.5 - 0.5 * width) / f)


def observe(rgb: np.ndarray, cfg: TrackerConfig = TrackerConfig()) -> Observation:
    """Where the landmark is in one image."""
    mask = landmark_mask(rgb, cfg)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return Observation(False)
    areas = stats[1:, cv2.CC_STAT_AREA]
    k = int(np.argmax(areas)) + 1
    area = int(stats[k, cv2.CC_STAT_AREA])
    if area < cfg.min_area_px:
        return Observation(False, area_px=area)
    cols_count = np.bincount(np.nonzero(labels == k)[1], minlength=rgb.shape[1])
    bearings = column_bearings(rgb.shape[1], cfg.hfov_rad)
    bearing = float(np.dot(cols_count, bearings) / area)
    return Observation(True, bearing, (float(centroids[k][0]), float(centroids[k][1])), area)


class LandmarkTracker:
    """Heading changes from consecutive frames (state: the previous observation)."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self._prev = None  # (bearing, time_s)
        self.frames = self.seen = self.rejected = 0

    def reset(self):
        self._prev = None

    def update(self, rgb: np.ndarray, time_s: float) -> HeadingObservation:
        obs = observe(rgb, self.config)
        self.frames += 1
        if not obs.seen:
            self._prev = None
            return HeadingObservation(obs)
        self.seen += 1
        prev, self._prev = self._prev, (obs.bearing_rad, time_s)
        if prev is None or time_s <= prev[1]:
            return HeadingObservation(obs)
        delta = -math.remainder(obs.bearing_rad - prev[0], 2 * math.pi)
        if abs(delta) > self.config.max_step_rad:
            self.rejected += 1
            return HeadingObservation(obs)
        return HeadingObservation(obs, delta, time_s - prev[1])
