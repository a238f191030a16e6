"""The inputs of a controller trained on the camera (chapter 4 task 2): which frame's
features go with each control step. Pure: stamps come in, nothing reads a clock.

A camera model steps at the proximity (control) rate, as the trainer's dataset does: a
step stamped t uses the newest frame stamped <= t (lbd_training.dataset._camera_inputs),
every frame run in order through one khepera_common.camera_features.CameraPipeline (its
Kalman filter holds state between frames). The sim publishes a step's proximity before
its image, so a reading first waits for the frame of its own stamp; the caller releases
it with the newest earlier frame after a wall-clock timeout (`release`), or when the next
reading comes, so a lost or late frame never stalls the robot. Before the first frame
there are no features (None): the node then commands a stop.
"""

from __future__ import annotations

import numpy as np

from khepera_common.camera_features import CameraPipeline

CAMERA_INPUTS = ("image", "ball_x")
STAMP_TOLERANCE_NS = 1_000_000  # a frame "of" a step: its stamp within 1 ms of the step's


class CameraInputs:
    def __init__(self, inputs: str, pipeline: CameraPipeline | None = None):
        if inputs not in CAMERA_INPUTS:
            raise ValueError(f"camera inputs must be one of {CAMERA_INPUTS}, got {inputs!r}")
        self.inputs = inputs
        self.pipeline = pipeline or CameraPipeline()
        self.features: np.ndarray | None = None
        self.frame_ns: int | None = None
        self.pending = None  # (stamp_ns, token) of a reading waiting for its frame

    @property
    def waiting(self) -> bool:
        return self.pending is not None

    def _fresh_for(self, stamp_ns: int) -> bool:
        return self.frame_ns is not None and self.frame_ns >= stamp_ns - STAMP_TOLERANCE_NS

    def frame(self, stamp_ns: int, rgb: np.ndarray) -> list:
        """A camera frame (H, W, 3) uint8 RGB; returns the steps it completes [(token, features)]."""
        image, bx = self.pipeline(rgb)
        self.features = np.asarray(image if self.inputs == "image" else [bx], dtype=float)
        self.frame_ns = int(stamp_ns)
        if self.pending is not None and self._fresh_for(self.pending[0]):
            return self.release()
        return []

    def reading(self, stamp_ns: int, token) -> list:
        """A control step's reading (token: what the caller needs to answer it, e.g. the
        header); returns the steps ready now: an older waiting one first, then this one if
        its frame is already in (else it waits)."""
        out = self.release() if self.pending is not None else []
        if self._fresh_for(stamp_ns):
            out.append((token, self.features))
        else:
            self.pending = (int(stamp_ns), token)
        return out

    def release(self) -> list:
        """The waiting step with the newest features there are (None before any frame)."""
        if self.pending is None:
            return []
        (_, token), self.pending = self.pending, None
        return [(token, self.features)]
