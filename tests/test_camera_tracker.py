"""Landmark tracker (pure) on frames rendered by the simulator's camera, and the OpenCV
frame source on a generated video file."""

import math

import cv2
import numpy as np
import pytest

from khepera_driver.camera_source import FrameSource, classify, to_rgb
from khepera_driver.landmark_tracker import LandmarkTracker, TrackerConfig, column_bearings, observe
from khepera_sim.camera import render_camera
from khepera_common.model import CameraModel
from khepera_common.world import load_world

# Stated tolerance of one heading change measured by the tracker on rendered 320x240
# frames with the landmark 65 cm away: 0.25 degrees (pixel quantisation of the blob edges;
# measured worst case 0.12 degrees). Through an MJPG video file: 0.35 degrees.
TOL_RAD = math.radians(0.25)
TOL_VIDEO_RAD = math.radians(0.35)
RED = (220, 20, 20)
WORLD = load_world("arena")
LANDMARK = [(0.95, 0.52, 0.03, 0.15, RED, "landmark")]
CAM = CameraModel()


def render(theta, x=0.30, y=0.52, circles=LANDMARK):
    return render_camera(np.array([x, y, theta]), WORLD.segments, circles, CAM)


def rotating_frames(start_deg, step_deg, n):
    return [render(math.radians(start_deg + k * step_deg)) for k in range(n)]


@pytest.mark.parametrize("start_deg,step_deg,n", [(-14.0, 2.0, 15), (7.0, -1.0, 15), (-3.0, 0.5, 15), (-15.0, 5.0, 7)])
def test_heading_change_of_a_known_rotation_is_within_tolerance(start_deg, step_deg, n):
    # The landmark stays inside the 60 degree view over the whole sweep.
    tr = LandmarkTracker()
    deltas = []
    for k, img in enumerate(rotating_frames(start_deg, step_deg, n)):
        out = tr.update(img, 0.1 * k)
        if out.delta_rad is not None:
            deltas.append(out.delta_rad)
            assert out.period_s == pytest.approx(0.1)
    assert len(deltas) == n - 1
    assert max(abs(d - math.radians(step_deg)) for d in deltas) < TOL_RAD
    # and the errors don't pile up: the sum is the total turn
    assert abs(sum(deltas) - math.radians((n - 1) * step_deg)) < TOL_RAD


def test_bearing_matches_the_pinhole_geometry():
    theta = math.radians(10.0)
    obs = observe(render(theta))
    true = math.atan2(0.0, 0.95 - 0.30) - theta  # landmark straight along +x
    assert obs.seen and obs.bearing_rad == pytest.approx(true, abs=math.radians(0.3))
    assert obs.centroid_px[0] > CAM.width / 2  # turned left: the landmark is right of centre


def test_column_bearings_agree_with_the_renderer():
    b = column_bearings(CAM.width, CAM.hfov_rad)
    assert b[0] > 0 > b[-1] and b[0] == pytest.approx(-b[-1])
    assert abs(b[0]) < CAM.hfov_rad / 2


def test_a_landmark_out_of_view_gives_no_heading_change():
    tr = LandmarkTracker()
    assert tr.update(render(0.0), 0.0).delta_rad is None  # first frame: nothing to compare
    out = tr.update(render(math.radians(90.0)), 0.1)  # landmark outside the 60 degree view
    assert not out.observation.seen and out.delta_rad is None
    assert tr.update(render(math.radians(2.0)), 0.2).delta_rad is None  # back in view: restart
    assert tr.update(render(math.radians(3.0)), 0.3).delta_rad == pytest.approx(math.radians(1.0), abs=TOL_RAD)


def test_reset_breaks_the_chain_and_jumps_are_rejected():
    tr = LandmarkTracker(TrackerConfig(max_step_rad=math.radians(10)))
    tr.update(render(0.0), 0.0)
    tr.reset()
    assert tr.update(render(math.radians(1.0)), 0.1).delta_rad is None
    assert tr.update(render(math.radians(-20.0)), 0.2).delta_rad is None  # 21 degrees: rejected
    assert tr.rejected == 1


def test_other_colours_are_not_the_landmark():
    green = [(0.95, 0.52, 0.03, 0.15, (0, 200, 0), "landmark")]
    assert not observe(render(0.0, circles=green)).seen
    cfg = TrackerConfig(hue_min=50, hue_max=70)  # a green landmark
    assert observe(render(0.0, circles=green), cfg).seen


def test_the_largest_blob_wins_and_specks_are_ignored():
    img = render(0.0)
    img[10:12, 10:12] = RED  # a 4-pixel speck: opened away
    obs = observe(img)
    assert obs.seen and obs.centroid_px[0] > 100


@pytest.mark.parametrize("kwargs", [{"hue_min": 200}, {"sat_min": -1}, {"min_area_px": 0}, {"hfov_rad": 4.0}])
def test_tracker_config_is_checked(kwargs):
    with pytest.raises(ValueError):
        TrackerConfig(**kwargs)


def test_bad_images_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="uint8 RGB"):
        observe(np.zeros((10, 10), np.uint8))


# --- the frame source on a generated video file ---------------------------------------------
def write_video(path, frames_rgb, fps=10):
    h, w = frames_rgb[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for f in frames_rgb:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


def test_capture_from_a_video_file_and_track_through_its_compression(tmp_path):
    path = tmp_path / "turn.avi"
    write_video(path, rotating_frames(-10.0, 2.0, 10))
    src = FrameSource(str(path), loop=False)
    tr = LandmarkTracker()
    deltas = []
    for k in range(12):
        frame = src.read(now=k * 0.1)
        if frame is None:
            continue
        rgb = to_rgb(frame, 320, 240)
        assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
        out = tr.update(rgb, k * 0.1)
        if out.delta_rad is not None:
            deltas.append(out.delta_rad)
    assert src.counters["frames"] == 10 and src.ended
    assert len(deltas) == 9 and max(abs(d - math.radians(2.0)) for d in deltas) < TOL_VIDEO_RAD


def test_a_file_restarts_at_its_end(tmp_path):
    path = tmp_path / "short.avi"
    write_video(path, rotating_frames(0.0, 1.0, 3))
    src = FrameSource(str(path), loop=True)
    got = [src.read(now=0.0) is not None for _ in range(7)]
    assert all(got) and src.counters["restarts"] == 2 and src.counters["opens"] == 3


def test_a_missing_source_backs_off_and_opens_once_it_appears(tmp_path):
    path = tmp_path / "later.avi"
    src = FrameSource(str(path), backoff_min_s=1.0, backoff_max_s=4.0)
    assert src.read(now=0.0) is None and "does not exist" in src.last_error
    assert src.read(now=0.5) is None and src.open_failures == 1  # still backing off
    assert src.read(now=1.0) is None and src.next_attempt == pytest.approx(3.0)
    write_video(path, rotating_frames(0.0, 1.0, 2))
    assert src.read(now=3.0) is not None and src.counters["opens"] == 1


def test_a_broken_file_is_reported_not_raised(tmp_path):
    path = tmp_path / "broken.avi"
    path.write_bytes(b"not a video at all")
    src = FrameSource(str(path))
    assert src.read(now=0.0) is None and src.open_failures == 1


def test_source_kinds():
    assert classify("0") == "device" and classify("rtsp://cam/live") == "stream" and classify("a.avi") == "file"
    with pytest.raises(ValueError):
        classify("  ")


def test_grey_and_bgra_frames_become_rgb():
    assert to_rgb(np.zeros((4, 6), np.uint8)).shape == (4, 6, 3)
    assert to_rgb(np.zeros((4, 6, 4), np.uint8), 12, 8).shape == (8, 12, 3)


def test_a_live_source_that_stops_giving_frames_is_reopened(tmp_path):
    # A stream that stops delivering reads like a file at its end; as a 'stream' the
    # source counts failed reads, then closes and reopens after the backoff.
    path = tmp_path / "stream.avi"
    write_video(path, rotating_frames(0.0, 1.0, 2))
    src = FrameSource(str(path), backoff_min_s=0.5, max_failures=3)
    src.kind = "stream"
    assert src.read(now=0.0) is not None and src.read(now=0.1) is not None
    assert [src.read(now=0.2 + 0.1 * k) for k in range(3)] == [None] * 3
    assert not src.is_open and src.counters["drops"] == 1 and "stopped giving frames" in src.last_error
    assert src.read(now=0.8) is None  # backing off (until 0.4 + 0.5 s)
    assert src.read(now=0.9) is not None and src.counters["opens"] == 2
