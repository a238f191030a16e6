"""Top-down view of a world, its robots and their trajectories (what the thesis' RSK
window showed), as an RGB array for the image topic or a PNG file. OpenCV drawing."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

BACKGROUND = (245, 245, 240)
WALL = (70, 70, 80)
ROBOT = (40, 90, 200)
TRAIL_COLOURS = ((30, 120, 220), (220, 120, 30), (40, 160, 60), (160, 40, 160))
MARGIN_PX = 10
# Longest side of the image, px: a 100 m world at the default 300 px/m would need 2.7 GB;
# bigger worlds are drawn at a coarser scale instead (self.scale says which).
MAX_SIDE_PX = 4096


class TopView:
    """Maps world metres to pixels (y up) and draws; one instance per world.

    The image is allocated when first drawn (a node that never publishes its top view
    never pays for it) and its longest side is at most max_side_px: the scale shrinks
    below px_per_m for worlds too big for that."""

    def __init__(self, world, px_per_m: float = 300.0, max_side_px: int = MAX_SIDE_PX):
        if not (10 <= px_per_m <= 5000):
            raise ValueError(f"px_per_m must be in [10, 5000], got {px_per_m!r}")
        self.world = world
        x0, y0, x1, y1 = world.bounds
        extent = max(x1 - x0, y1 - y0, 1e-9)
        self.scale = min(float(px_per_m), (max_side_px - 2 * MARGIN_PX) / extent)
        self.origin = np.array([x0, y1])
        self.size = (
            int(np.ceil((x1 - x0) * self.scale)) + 2 * MARGIN_PX,
            int(np.ceil((y1 - y0) * self.scale)) + 2 * MARGIN_PX,
        )
        self._static = None

    @property
    def _background(self) -> np.ndarray:
        if self._static is None:
            self._static = self._draw_static()
        return self._static

    def to_px(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        px = (xy[:, 0] - self.origin[0]) * self.scale + MARGIN_PX
        py = (self.origin[1] - xy[:, 1]) * self.scale + MARGIN_PX
        return np.stack([px, py], axis=1)

    def _draw_static(self):
        img = np.full((self.size[1], self.size[0], 3), BACKGROUND, dtype=np.uint8)
        for quad in self.world.quads:
            cv2.fillPoly(img, [np.round(self.to_px(quad)).astype(np.int32)], WALL, lineType=cv2.LINE_AA)
        for lm in self.world.landmarks:
            c = tuple(int(v) for v in np.round(self.to_px([lm.x, lm.y])[0]))
            cv2.circle(img, c, max(2, int(lm.radius * self.scale)), tuple(int(v) for v in lm.color), -1, cv2.LINE_AA)
        return img

    def draw(self, poses, trajectories=(), circles=(), radius_m: float = 0.035) -> np.ndarray:
        """RGB image: world, trajectories (lists of poses), round things, robots with heading."""
        img = self._background.copy()
        for k, traj in enumerate(trajectories):
            pts = np.asarray(list(traj), dtype=float)
            if len(pts) > 1:
                cv2.polylines(
                    img,
                    [np.round(self.to_px(pts[:, :2])).astype(np.int32)],
                    False,
                    TRAIL_COLOURS[k % len(TRAIL_COLOURS)],
                    1,
                    cv2.LINE_AA,
                )
        for x, y, r, _h, rgb, kind in circles:
            if kind == "robot":
                continue
            c = tuple(int(v) for v in np.round(self.to_px([x, y])[0]))
            cv2.circle(img, c, max(2, int(r * self.scale)), tuple(int(v) for v in rgb), -1, cv2.LINE_AA)
        rad = max(3, int(round(radius_m * self.scale)))
        for pose in poses:
            c = np.round(self.to_px(pose[:2])[0]).astype(int)
            tip = np.round(
                self.to_px(np.asarray(pose[:2]) + radius_m * np.array([np.cos(pose[2]), np.sin(pose[2])]))[0]
            )
            cv2.circle(img, tuple(int(v) for v in c), rad, ROBOT, 2, cv2.LINE_AA)
            cv2.line(img, tuple(int(v) for v in c), tuple(int(v) for v in tip.astype(int)), ROBOT, 2, cv2.LINE_AA)
        return img

    def save_png(self, path, image: np.ndarray) -> pathlib.Path:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            written = cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        except cv2.error as exc:  # e.g. a name without an image extension
            raise OSError(f"could not write PNG {path}: {exc.err}") from None
        if not written:
            raise OSError(f"could not write PNG {path}")
        return path
