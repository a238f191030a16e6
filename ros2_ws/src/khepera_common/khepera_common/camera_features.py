"""Camera pre-processing of thesis §4.2.1 and §4.5.1 (pure numpy + OpenCV, no ROS), shared by
the dataset (lbd_recorder), the closed-loop evaluation and the controller node (anticipation).

Pipeline per frame (every step's choice where the thesis is silent is marked *):
1. RGB -> HSB (OpenCV's HSV, hue as a fraction of the circle in [0, 1), S and B in [0, 1]).
2. Down-sampling to 20 x 15 sub-pixels, each the average HSB of the pixels it covers
   (footnote 3); *the hue is averaged on the circle (mean of saturation-weighted unit
   vectors), since the plain mean of 0.99 and 0.01 (two reds) would be 0.5 (cyan); a
   grey block (no saturation) keeps hue 0.
3. *A Kalman filter per sub-pixel value over time (the thesis names one, Welch & Bishop,
   without its model): a random-walk state, process variance q, measurement variance r,
   the hue's innovation taken on the circle. KALMAN_Q / KALMAN_R below.
4. For learning: *20 x 15 -> 8 x 6 by area averaging (OpenCV INTER_AREA on S and B, the
   hue again on the circle), 8 * 6 * 3 = 144 inputs ordered row, column, channel (H, S, B).
5. Ball x (§4.5.1): *a sub-pixel is "ball" when its hue is within BALL_HUE_TOL of red,
   S >= BALL_MIN_S and B >= BALL_MIN_B; the ball's x is the mean column of the ball
   sub-pixels, weighted by their count per column (the colour density across the width),
   mapped to [-1, 1] (-1 = left edge); with fewer than BALL_MIN_PIXELS ball sub-pixels
   the ball is out of sight and x = -1, the extreme left (§4.5.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

COARSE = (15, 20)  # rows, columns kept (§4.2.1: 20 x 15)
LEARN = (6, 8)  # rows, columns for learning (§4.5.1: 8 x 6 x 3 = 144)
N_IMAGE_INPUTS = LEARN[0] * LEARN[1] * 3
# Chosen from the camera (bench/bench_camera_latency.py, khepera_common README): q / r = 2
# gives a gain of 0.73 per frame, the most smoothing that still detects the ball within
# 2 frames of entering the view at every teleop turn rate (x1-x6) and 0.2-0.8 m; q / r = 0.1
# (a gain of 0.27) never detected a ball beyond 0.5 m while turning at the teacher's rate.
KALMAN_Q = 2e-2  # process variance per frame (values in [0, 1])
KALMAN_R = 1e-2  # measurement variance (camera noise)
BALL_HUE_TOL = 0.05  # |hue - red| on the circle, fraction of a turn (18 degrees)
BALL_MIN_S = 0.5
BALL_MIN_B = 0.2
BALL_MIN_PIXELS = 1
UNSEEN_X = -1.0  # §4.5.1: extreme left when the ball is out of range


def rgb_to_hsb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float HSB in [0, 1]."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(float)  # H 0..255 over the full circle
    return hsv / np.array([256.0, 255.0, 255.0])


def _hue_vectors(hsb):
    ang = 2 * np.pi * hsb[..., 0]
    return hsb[..., 1] * np.cos(ang), hsb[..., 1] * np.sin(ang)


def _hue_of(c, s):
    return np.where((np.abs(c) + np.abs(s)) > 1e-12, (np.arctan2(s, c) / (2 * np.pi)) % 1.0, 0.0)


def pool_hsb(hsb: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Area average of an HSB image to (rows, cols, 3), hue on the circle."""
    c, s = _hue_vectors(hsb)
    size = (cols, rows)
    pc = cv2.resize(c, size, interpolation=cv2.INTER_AREA)
    ps = cv2.resize(s, size, interpolation=cv2.INTER_AREA)
    sat = cv2.resize(np.ascontiguousarray(hsb[..., 1]), size, interpolation=cv2.INTER_AREA)
    bri = cv2.resize(np.ascontiguousarray(hsb[..., 2]), size, interpolation=cv2.INTER_AREA)
    return np.stack([_hue_of(pc, ps), sat, bri], axis=-1)


@dataclass
class KalmanState:
    x: np.ndarray | None = None  # (15, 20, 3) estimate
    p: np.ndarray | None = None  # its variance


def kalman_step(state: KalmanState, z: np.ndarray, q: float = KALMAN_Q, r: float = KALMAN_R) -> KalmanState:
    """One predict/update of the per-value random-walk filter; state in, state out."""
    if state.x is None:
        return KalmanState(z.copy(), np.full(z.shape, r))
    assert state.p is not None  # set together with x
    p = state.p + q
    k = p / (p + r)
    innov = z - state.x
    innov[..., 0] = (innov[..., 0] + 0.5) % 1.0 - 0.5  # hue: the short way round
    x = state.x + k * innov
    x[..., 0] %= 1.0
    return KalmanState(x, (1.0 - k) * p)


def learning_inputs(coarse: np.ndarray) -> np.ndarray:
    """(15, 20, 3) filtered HSB -> the 144 learning inputs (8 x 6 x 3)."""
    return pool_hsb(coarse, *LEARN).reshape(-1)


def ball_x(coarse: np.ndarray) -> float:
    """The red ball's x in [-1, 1] from the filtered 20 x 15 HSB (UNSEEN_X when not seen)."""
    h, s, b = coarse[..., 0], coarse[..., 1], coarse[..., 2]
    red = (np.minimum(h, 1.0 - h) <= BALL_HUE_TOL) & (s >= BALL_MIN_S) & (b >= BALL_MIN_B)
    density = red.sum(axis=0)
    if density.sum() < BALL_MIN_PIXELS:
        return UNSEEN_X
    cols = coarse.shape[1]
    centre = float((density * np.arange(cols)).sum() / density.sum())
    return -1.0 + 2.0 * (centre + 0.5) / cols


class CameraPipeline:
    """Frames in order -> (144 inputs, ball x); holds the Kalman state between frames."""

    def __init__(self, q: float = KALMAN_Q, r: float = KALMAN_R):
        self.q, self.r = q, r
        self.state = KalmanState()

    def __call__(self, rgb: np.ndarray):
        coarse = pool_hsb(rgb_to_hsb(rgb), *COARSE)
        self.state = kalman_step(self.state, coarse, self.q, self.r)
        x = self.state.x
        assert x is not None  # kalman_step always sets it
        return learning_inputs(x), ball_x(x)
