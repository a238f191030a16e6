"""The camera node as its own process: capture from a generated video file, images on the
topic, the tracker's heading changes of a known rotation, a source that appears late."""

import math

import numpy as np
import pytest

from ros_harness import SENSOR_QOS, NodeProcess, Probe
from test_camera_tracker import TOL_VIDEO_RAD, rotating_frames, write_video

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from khepera_msgs.msg import HeadingChange  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from khepera_common.ros_msgs import STATE_QOS, image_to_array  # noqa: E402

STEP_DEG = 2.0


def test_video_file_to_images_and_heading_changes(tmp_path):
    video = tmp_path / "turn.avi"
    write_video(video, rotating_frames(-11.0, STEP_DEG, 12))
    cam = NodeProcess("khepera_driver", "camera", params=dict(source=str(video), rate_hz=20.0))
    with cam, Probe("camera") as probe:
        images = probe.subscribe(Image, "/khepera/camera/image_raw", SENSOR_QOS)
        heading = probe.subscribe(HeadingChange, "/khepera/heading_change", STATE_QOS)
        probe.wait_for_publishers(images)
        probe.wait_for_publishers(heading)
        # More than one pass through the 12-frame file: the restart must not read as a turn.
        probe.wait_until(lambda: len(probe.messages(heading)) >= 25, timeout=30, what="25 heading changes")
        cam.wait_for_log("landmark in view")
        img = probe.messages(images)[-1]
        assert (img.width, img.height, img.encoding, img.step) == (320, 240, "rgb8", 960)
        rgb = image_to_array(img)
        assert rgb[..., 0].max() > 150  # the red landmark is in it
        deltas = [m.delta_rad for m in probe.messages(heading)]
        assert max(abs(d - math.radians(STEP_DEG)) for d in deltas) < TOL_VIDEO_RAD, np.degrees(deltas)
        assert all(m.period_s > 0 for m in probe.messages(heading))
        assert probe.messages(heading)[0].header.frame_id == "khepera/base_link"
    assert cam.proc.returncode == 0


def test_a_source_that_is_missing_at_start_is_reported_then_picked_up(tmp_path):
    video = tmp_path / "late.avi"
    cam = NodeProcess(
        "khepera_driver",
        "camera",
        params=dict(
            source=str(video), reconnect_backoff_min_s=0.2, reconnect_backoff_max_s=0.4, diagnostics_period_s=0.2
        ),
    )
    with cam, Probe("camera_late") as probe:
        diag = probe.subscribe(DiagnosticArray, "/diagnostics", STATE_QOS)
        images = probe.subscribe(Image, "/khepera/camera/image_raw", SENSOR_QOS)
        probe.wait_for_publishers(diag)
        msg = probe.wait_for(diag, lambda m: m.status[0].level == b"\x02")
        assert "does not exist" in msg.status[0].message
        write_video(video, rotating_frames(0.0, 1.0, 5))
        probe.wait_for(images, timeout=30)
        probe.clear(diag)
        probe.wait_for(diag, lambda m: m.status[0].level == b"\x00" and m.status[0].message == "capturing")
        assert cam.proc.poll() is None


@pytest.mark.parametrize(
    "params,words",
    [
        ({"width": 0}, "'width' and 'height' must both be 0"),
        ({"landmark_hue_min": 300}, "'landmark_hue_min' must be an integer in [0, 179]"),
        ({"source": " "}, "camera source must be"),
        ({"nope": 1}, "unknown parameter(s) ['nope']"),
    ],
)
def test_bad_parameters_exit_with_code_2(params, words):
    p = NodeProcess("khepera_driver", "camera", params=params).start()
    assert p.wait_exit(30) == 2
    assert words in p.log
