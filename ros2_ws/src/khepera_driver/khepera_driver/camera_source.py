"""Frames from OpenCV: a device index, a video file or a stream URL, reopened when it drops.

    src = FrameSource("0")                     # /dev/video0
    src = FrameSource("run.avi", loop=True)    # a file; at its end it starts again
    src = FrameSource("rtsp://cam/stream")     # anything cv2.VideoCapture opens
    frame = src.read(now)                      # (H, W, 3) uint8 RGB, or None

read() never raises for a source problem: a source that can't be opened or stops giving
frames is closed and reopened after a backoff (doubling from backoff_min_s up to
backoff_max_s); `events` collects what happened, for the node to log and report.
A file's end is a drop too: with loop=True it is reopened at once (and counted), with
loop=False it stays closed ("ended").
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

EVENT_KEEP = 50


def classify(source: str) -> str:
    """'device' (an integer index), 'stream' (a URL) or 'file'."""
    if not isinstance(source, str) or not source.strip():
        raise ValueError("camera source must be a device index ('0'), a video file path or a stream URL")
    s = source.strip()
    if s.isdigit():
        return "device"
    if "://" in s:
        return "stream"
    return "file"


def to_rgb(frame_bgr: np.ndarray, width: int = 0, height: int = 0) -> np.ndarray:
    """OpenCV's BGR (or grey) frame -> RGB uint8, resized to width x height when both are > 0."""
    if frame_bgr.ndim == 2:
        frame_bgr = cv2.cvtColor(frame_bgr, cv2.COLOR_GRAY2BGR)
    elif frame_bgr.shape[2] == 4:
        frame_bgr = cv2.cvtColor(frame_bgr, cv2.COLOR_BGRA2BGR)
    if width > 0 and height > 0 and (frame_bgr.shape[1], frame_bgr.shape[0]) != (width, height):
        frame_bgr = cv2.resize(frame_bgr, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB))


class FrameSource:
    def __init__(
        self,
        source: str,
        loop: bool = True,
        backoff_min_s: float = 0.5,
        backoff_max_s: float = 5.0,
        max_failures: int = 5,
        clock=time.monotonic,
    ):
        self.kind = classify(source)
        if not 0 < backoff_min_s <= backoff_max_s:
            raise ValueError(f"need 0 < backoff_min_s <= backoff_max_s, got {backoff_min_s}, {backoff_max_s}")
        self.source = source.strip()
        self.loop = loop
        self.backoff_min_s, self.backoff_max_s = backoff_min_s, backoff_max_s
        self.max_failures = max_failures  # failed reads in a row before the source is reopened
        self.clock = clock
        self.cap = None
        self.next_attempt = 0.0
        self.open_failures = 0
        self.read_failures = 0
        self.ended = False
        self.counters = dict(frames=0, opens=0, drops=0, restarts=0)
        self.events = []  # (level, text)
        self.last_error = ""

    @property
    def is_open(self) -> bool:
        return self.cap is not None

    def _event(self, level, text):
        self.events.append((level, text))
        del self.events[:-EVENT_KEEP]
        if level in ("warn", "error"):
            self.last_error = text

    def _open(self, now) -> bool:
        target = int(self.source) if self.kind == "device" else self.source
        if self.kind == "file" and not os.path.exists(self.source):
            return self._open_failed(now, f"video file {self.source} does not exist")
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            cap.release()
            return self._open_failed(now, f"cannot open camera source {self.source!r} ({self.kind})")
        if self.kind != "file":
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # live: the newest frame, not a queued one
        self.cap = cap
        self.open_failures = self.read_failures = 0
        self.counters["opens"] += 1
        self._event("info", f"camera source {self.source!r} ({self.kind}) opened")
        return True

    def _open_failed(self, now, why) -> bool:
        self.open_failures += 1
        delay = min(self.backoff_max_s, self.backoff_min_s * 2 ** min(self.open_failures - 1, 30))
        self.next_attempt = now + delay
        level = "error" if self.open_failures in (1, 2, 4, 8) or self.open_failures % 16 == 0 else "debug"
        self._event(level, f"{why}; retry {self.open_failures} in {delay:.1f} s")
        return False

    def close(self):
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def read(self, now: float | None = None):
        """The next frame as BGR uint8 (OpenCV's order), or None (no frame this time)."""
        now = self.clock() if now is None else now
        if self.ended:
            return None
        if self.cap is None:
            if now < self.next_attempt or not self._open(now):
                return None
        ok, frame = self.cap.read()
        if ok and frame is not None and frame.size:
            self.read_failures = 0
            self.counters["frames"] += 1
            return frame
        if self.kind == "file":
            self.close()
            if self.loop:
                self.counters["restarts"] += 1
                self._event("debug", f"end of {self.source}: starting it again")
                return self.read(now) if self._open(now) else None
            self.ended = True
            self._event("warn", f"end of {self.source} (loop is off): no more frames")
            return None
        self.read_failures += 1
        if self.read_failures >= self.max_failures:
            self.close()
            self.counters["drops"] += 1
            self.next_attempt = now + self.backoff_min_s
            self._event("warn", f"camera source {self.source!r} stopped giving frames; reopening")
        return None
