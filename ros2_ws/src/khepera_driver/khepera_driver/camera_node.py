"""`ros2 run khepera_driver camera`: OpenCV capture -> R/camera/image_raw, and the landmark
tracker -> R/heading_change (the real robot's stand-in for the simulator's compass).

Source: a device index ('0'), a video file or a stream URL; read at rate_hz, reopened
with backoff when it drops (a file restarts at its end when loop_file is true). Images
are rgb8 at width x height (the simulator's 320 x 240 by default). With the tracker on,
each pair of consecutive frames that both show the landmark gives one HeadingChange
(delta_rad counter-clockwise, period_s the time between the two frames).
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from khepera_msgs.msg import HeadingChange
from rclpy.node import Node
from sensor_msgs.msg import Image

from khepera_common import ros_msgs as rm
from khepera_common.node_main import log_event, run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range

from .camera_source import FrameSource, classify, to_rgb
from .landmark_tracker import LandmarkTracker, TrackerConfig


def _one_robot(v):
    if len(v) != 1 or not v[0] or not v[0].replace("_", "").isalnum() or v[0][0].isdigit():
        return f"must name exactly one robot (letters, digits, _), e.g. ['khepera'], got {list(v)!r}"
    return None


def _source(v):
    try:
        classify(v)
    except ValueError as e:
        return str(e)
    return None


TRACKER_PARAMS = {
    "camera_hfov_deg": "hfov_rad",
    "landmark_hue_min": "hue_min",
    "landmark_hue_max": "hue_max",
    "landmark_sat_min": "sat_min",
    "landmark_val_min": "val_min",
    "landmark_min_area_px": "min_area_px",
}

PARAMS = [
    ParamSpec(
        "robot_names",
        ["khepera"],
        "robot name (topic prefix R/...); one camera serves one robot",
        _one_robot,
        read_only=True,
    ),
    ParamSpec(
        "source", "0", "device index ('0' = /dev/video0), video file path, or stream URL", _source, read_only=True
    ),
    ParamSpec("rate_hz", 10.0, "frames read and published per second", finite_range(0.1, 120.0), read_only=True),
    ParamSpec(
        "width",
        320,
        "published image width, px (0 with height 0: the source's size)",
        int_range(0, 4096),
        read_only=True,
    ),
    ParamSpec("height", 240, "published image height, px", int_range(0, 4096), read_only=True),
    ParamSpec("loop_file", True, "start a video file again at its end", read_only=True),
    ParamSpec(
        "reconnect_backoff_min_s",
        0.5,
        "first reopening delay, s (doubles per failure)",
        finite_range(0.0, 60.0, lo_open=True),
        read_only=True,
    ),
    ParamSpec(
        "reconnect_backoff_max_s",
        5.0,
        "longest reopening delay, s",
        finite_range(0.0, 600.0, lo_open=True),
        read_only=True,
    ),
    ParamSpec("tracker_enabled", True, "track the landmark and publish R/heading_change"),
    ParamSpec(
        "camera_hfov_deg",
        60.0,
        "horizontal field of view of the camera, degrees (the sim's default)",
        finite_range(1.0, 179.0),
    ),
    ParamSpec(
        "landmark_hue_min", 170, "landmark hue range start, OpenCV hue 0-179 (min > max wraps: red)", int_range(0, 179)
    ),
    ParamSpec("landmark_hue_max", 10, "landmark hue range end", int_range(0, 179)),
    ParamSpec("landmark_sat_min", 120, "least saturation of landmark pixels, 0-255", int_range(0, 255)),
    ParamSpec("landmark_val_min", 70, "least brightness of landmark pixels, 0-255", int_range(0, 255)),
    ParamSpec("landmark_min_area_px", 20, "smallest blob taken for the landmark, pixels", int_range(1, 10**7)),
    ParamSpec(
        "diagnostics_period_s", 1.0, "period of /diagnostics, s", finite_range(0.0, 60.0, lo_open=True), read_only=True
    ),
]


def tracker_config(values) -> TrackerConfig:
    kw = {field: values[name] for name, field in TRACKER_PARAMS.items()}
    kw["hfov_rad"] = math.radians(kw["hfov_rad"])
    return TrackerConfig(**kw)


class CameraNode(Node):
    def __init__(self):
        super().__init__("khepera_camera")
        self.values = v = declare_all(self, PARAMS, self._apply)
        if (v["width"] == 0) != (v["height"] == 0):
            raise ParameterError(
                f"parameters 'width' and 'height' must both be 0 (source size) or both > 0, "
                f"got {v['width']} x {v['height']}"
            )
        try:
            self.tracker = LandmarkTracker(tracker_config(v))
        except ValueError as e:
            raise ParameterError(str(e)) from None
        self.robot = v["robot_names"][0]
        self.frame = f"{self.robot}/camera"
        self.source = FrameSource(
            v["source"],
            loop=v["loop_file"],
            backoff_min_s=v["reconnect_backoff_min_s"],
            backoff_max_s=max(v["reconnect_backoff_max_s"], v["reconnect_backoff_min_s"]),
        )
        self.pub_image = self.create_publisher(Image, f"{self.robot}/camera/image_raw", rm.SENSOR_QOS)
        self.pub_heading = self.create_publisher(HeadingChange, f"{self.robot}/heading_change", rm.STATE_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", rm.STATE_QOS)
        self._opens_seen = 0
        self._published = 0
        self._headings = 0
        self._last_seen = False
        self.create_timer(1.0 / v["rate_hz"], self._tick)
        self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics)
        self.get_logger().info(
            f"camera for '{self.robot}': {self.source.kind} {self.source.source!r} at "
            f"{v['rate_hz']:g} Hz, tracker {'on' if v['tracker_enabled'] else 'off'}"
        )

    def _apply(self, changes) -> str | None:
        merged = dict(self.values, **changes)
        try:
            config = tracker_config(merged)
        except ValueError as e:
            return str(e)
        self.values = merged
        if hasattr(self, "tracker"):
            self.tracker.config = config
            self.tracker.reset()
        return None

    def _tick(self):
        now = time.monotonic()
        frame = self.source.read(now)
        for level, text in self.source.events:
            log_event(self, level, text)
        self.source.events.clear()
        if self.source.counters["opens"] != self._opens_seen:  # reopened: frames not consecutive
            self._opens_seen = self.source.counters["opens"]
            self.tracker.reset()
        if frame is None:
            return
        v = self.values
        rgb = to_rgb(frame, v["width"], v["height"])
        t = self.get_clock().now().nanoseconds * 1e-9
        self.pub_image.publish(rm.image_msg(t, self.frame, rgb))
        self._published += 1
        if v["tracker_enabled"]:
            out = self.tracker.update(rgb, now)
            if out.observation.seen != self._last_seen:
                self._last_seen = out.observation.seen
                self.get_logger().info("landmark in view" if out.observation.seen else "landmark lost")
            if out.delta_rad is not None:
                self.pub_heading.publish(
                    rm.heading_change_msg(t, f"{self.robot}/base_link", out.delta_rad, out.period_s)
                )
                self._headings += 1

    def _publish_diagnostics(self):
        src = self.source
        if src.is_open:
            level, message = 0, "capturing"
        elif src.ended:
            level, message = 1, f"source ended: {src.last_error}"
        else:
            level, message = 2, f"no source: {src.last_error or 'not opened yet'}"
        values = dict(
            source=src.source,
            kind=src.kind,
            images_published=self._published,
            heading_changes=self._headings,
            landmark_seen=self._last_seen,
            tracker_frames=self.tracker.frames,
            tracker_seen=self.tracker.seen,
            tracker_rejected=self.tracker.rejected,
            open_failures=src.open_failures,
            last_error=src.last_error,
            **src.counters,
        )
        status = DiagnosticStatus(
            level=bytes([level]),
            name=f"khepera_driver camera: {self.robot}",
            message=message,
            hardware_id=src.source,
            values=[KeyValue(key=k, value=str(x)) for k, x in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def close(self):
        self.source.close()


def main(args=None):
    return run_node(CameraNode, "[khepera_camera] error", args, on_exit=lambda node: node.close())


if __name__ == "__main__":
    sys.exit(main())
