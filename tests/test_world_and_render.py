"""World files (bundled and malformed), the camera image and the top-down PNG."""

import math

import cv2
import numpy as np
import pytest

from khepera_sim.camera import render_camera
from khepera_common.model import CameraModel
from khepera_sim.render import TopView
from khepera_sim.simulator import Simulator
from khepera_common.world import THESIS_UNIT_M, WorldError, bundled_worlds, load_world


def write(tmp_path, text, name="w.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_bundled_worlds_load_with_the_chosen_scale():
    assert {"thesis_maze", "arena", "go_forward"} <= set(bundled_worlds())
    maze = load_world("thesis_maze")
    assert maze.quads.shape == (16, 4, 2)
    assert maze.bounds == pytest.approx((0, 0, 20 * THESIS_UNIT_M, 20 * THESIS_UNIT_M))
    # Screen frame flipped: Fig. A.5's start (10.5, 10.5) is at y = 20 - 10.5.
    assert maze.start == pytest.approx((1.05, 0.95, 0.0))
    # The start corridor: wall on its back 2 units behind (Box(8,0,8.5,12)).
    sim = Simulator(maze)
    assert sim.robots[0].ir_distance_m[6] == pytest.approx(0.2 - 0.035 * math.cos(math.radians(10)), abs=0.02)
    assert load_world("go_forward").start[2] == pytest.approx(-math.pi / 4)
    assert load_world("arena").ball is not None


@pytest.mark.parametrize(
    "text, message",
    [
        ("boxes: [[0, 0, 1, 1, 0]\n  bad", "not valid YAML"),
        ("boxes: [[0, 0, 1, 1, 0]]\ncolour: red\n", "unknown key(s) ['colour']"),
        ("boxes: [[0, 0, 1, 0]]\n", "boxes[0]: expected a list of 5 numbers"),
        ("boxes: [[0, 0, 1, .nan, 0]]\n", "boxes[0][3]: expected a finite number"),
        ("boxes: [[0, 0, 0, 1, 0]]\n", "boxes[0] has zero width"),
        ("name: empty\n", "no 'boxes' or 'walls'"),
        ("- 1\n- 2\n", "expected a mapping at the top"),
        ("boxes: [[0, 0, 1, 1, 0]]\nball: {x: 1, y: 1}\n", "ball: missing key(s) ['radius']"),
        ("boxes: [[0, 0, 1, 1, 0]]\nlandmarks: [{x: 1, y: 1, radius: 1, color: [0, 0, 300]}]\n", "0..255"),
        ("boxes: [[0, 0, 1, 1, 0]]\nframe: left\n", "'frame' must be"),
    ],
)
def test_malformed_world_files_name_the_file_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert message in str(err.value) and path in str(err.value)


def test_unknown_world_names_list_the_bundled_ones(tmp_path):
    with pytest.raises(WorldError, match="bundled: arena, go_forward, thesis_maze"):
        load_world("atlantis")
    with pytest.raises(WorldError, match="no such file"):
        load_world(str(tmp_path / "missing.yaml"))


def test_start_pose_inside_a_wall_is_refused():
    maze = load_world("thesis_maze")
    with pytest.raises(ValueError, match="overlaps an obstacle of world 'thesis_maze'"):
        Simulator(maze, poses=[(0.83, 1.5, 0.0)])  # inside Box(8,0,8.5,12) (y flipped)
    with pytest.raises(ValueError, match="overlap"):
        Simulator(maze, poses=[(1.05, 0.95, 0), (1.08, 0.95, 0)])


def test_camera_sees_the_red_ball_ahead_and_walls_elsewhere():
    world = load_world("arena")
    sim = Simulator(world)
    img = render_camera(sim.robots[0].pose, world.segments, sim.scene_circles(), CameraModel())
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)
    cols = np.nonzero(red.any(axis=0))[0]
    assert len(cols) > 3 and abs(cols.mean() - 159.5) < 2  # straight ahead: centred
    # Turned 90 deg left, the ball is out of a 60 deg field of view.
    turned = sim.robots[0].pose + np.array([0, 0, math.pi / 2])
    img2 = render_camera(turned, world.segments, sim.scene_circles(), CameraModel())
    assert not ((img2[..., 0] > 150) & (img2[..., 1] < 80)).any()
    # A ball to the left of the axis appears left of the centre.
    left = sim.robots[0].pose + np.array([0, 0, -0.2])
    img3 = render_camera(left, world.segments, sim.scene_circles(), CameraModel())
    red3 = (img3[..., 0] > 150) & (img3[..., 1] < 80) & (img3[..., 2] < 80)
    assert np.nonzero(red3.any(axis=0))[0].mean() < 159.5 - 20


def test_top_view_png_is_written_and_reads_back(tmp_path):
    world = load_world("thesis_maze")
    sim = Simulator(world)
    sim.set_command(0, 10, 12)
    for _ in range(30):
        sim.step()
    view = TopView(world, px_per_m=200)
    img = view.draw([r.pose for r in sim.robots], sim.trajectories, sim.scene_circles())
    path = view.save_png(tmp_path / "top.png", img)
    back = cv2.imread(str(path))
    assert back.shape == (2 * 200 + 20, 2 * 200 + 20, 3)
    assert np.array_equal(back[..., ::-1], img)
    with pytest.raises(ValueError):
        TopView(world, px_per_m=0)
