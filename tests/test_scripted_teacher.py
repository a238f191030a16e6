"""The find-and-reach teacher (chapter 4 task 2) and the camera pre-processing it sees
through, in the real simulator core with the real renderer and camera pipeline:
- it reaches the ball from seeded starts with the ball on its left, rear and right, judged
  as the learned controllers are (ball_task.reached);
- a teacher that searches by a step counter (left one step in three), as it used to, does
  not reach a ball 90 degrees to its right from the same start: the trial can fail;
- it stops at the gap the evaluation calls reached, not short of it, before touching;
- it finds a ball 40 cm away in a demonstration scene;
- the filtered image shows a ball within 2 frames of it entering the view while the robot
  turns at the teacher's rate, at 0.65 m (the filter it replaced never showed it)."""

import math

import numpy as np
import pytest

from khepera_common import camera_features as cf
from khepera_common.model import DEFAULT_MODEL, CameraModel
from khepera_sim.camera import render_camera
from khepera_sim.simulator import BALL_COLOR_RGB
from khepera_common.world import load_world
from lbd_training.ball_task import REACH_GAP_M, gap_and_bearing, reached
from lbd_training.evaluate import BALL_XY, T45_DISTANCE, T45_SEED_OFFSET, ball_starts
from lbd_training.scripted_teacher import (
    BALL_CENTRE_BAND,
    NEAR,
    TEACHER_SCALE_INDEX,
    ball_key,
    ball_rollout,
    place_ball,
    random_ball_scene,
    teacher_trial,
)
from lbd_recorder.teleop_core import MOTION, SCALES

BALL = BALL_XY


@pytest.fixture(scope="module")
def world():
    return place_ball(load_world("arena"), BALL)


def table45_start(bearing_deg, seed):
    return ball_starts(BALL, 1, seed, distance=(T45_DISTANCE, T45_DISTANCE), bearing_deg=bearing_deg)[0]


@pytest.mark.parametrize(
    "bearing_deg,seed",
    [(90.0, T45_SEED_OFFSET), (180.0, T45_SEED_OFFSET + 1), (270.0, T45_SEED_OFFSET + 2), (270.0, 7)],
)
def test_the_teacher_reaches_the_ball_left_rear_and_right(world, bearing_deg, seed):
    res = teacher_trial(world, table45_start(bearing_deg, seed), time_limit_s=30.0)
    assert res["reached"], res
    assert res["keys"].get("left", 0) > 0  # it searched to the left


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_teacher_reaches_the_ball_from_experiment_1_starts(world, seed):
    start = ball_starts(BALL, 1, seed)[0]  # 15-20 cm, ball about 90 degrees left
    assert teacher_trial(world, start, time_limit_s=30.0)["reached"]


def counter_teacher():
    """The teacher as it was: out of sight, left one step in 3 (a step counter) and up
    otherwise; stop at a front reading of 600."""
    step = [0]

    def key(ball_x, raw):
        k, step[0] = step[0], step[0] + 1
        raw = np.asarray(raw, dtype=float)
        if ball_x > cf.UNSEEN_X and max(raw[2], raw[3]) >= 600:
            return "stop"
        if ball_x <= cf.UNSEEN_X:
            return "left" if max(raw[1:5]) >= NEAR or k % 3 == 0 else "up"
        if ball_x < -BALL_CENTRE_BAND:
            return "left"
        return "right" if ball_x > BALL_CENTRE_BAND else "up"

    return key


def test_a_step_counter_teacher_misses_a_ball_on_its_right(world):
    start = table45_start(270.0, T45_SEED_OFFSET + 2)
    assert not teacher_trial(world, start, time_limit_s=30.0, policy=counter_teacher())["reached"]
    assert teacher_trial(world, start, time_limit_s=30.0)["reached"]


def test_the_teacher_stops_where_the_evaluation_says_reached(world):
    """The robot facing the ball at gaps 5-25 mm (the sim's IR noise, 5 seeds each): the
    teacher presses stop only at gaps the evaluation calls reached (a stop at ~16 mm left
    the robot short of 'reached' for good), and does stop from 2 mm inside it (the front
    sensors sit 10 degrees off the axis: they read the ball about 1 mm farther than the gap)."""
    from khepera_sim.simulator import Simulator

    stopped = {}
    for gap_mm in np.arange(5.25, 25.5, 0.5):  # never exactly on the 15 mm line
        d = BALL[0] - (DEFAULT_MODEL.body_radius_m + world.ball.radius + gap_mm / 1000.0)
        for seed in range(5):
            sim = Simulator(world, poses=[(d, BALL[1], 0.0)], seed=seed, speed_limit_units=20)
            pose = sim.robots[0].pose
            assert reached(pose, sim.ball_position, world.ball.radius) == (gap_mm <= 1000 * REACH_GAP_M)
            stopped[(gap_mm, seed)] = ball_key(0.0, sim.robots[0].proximity) == "stop"
    wrong = [k for k, v in stopped.items() if v and k[0] > 1000 * REACH_GAP_M]
    short = [k for k, v in stopped.items() if not v and k[0] <= 1000 * REACH_GAP_M - 2.0]
    assert not wrong and not short, (wrong, short)


def test_the_teacher_stops_in_front_of_the_ball_before_touching_it(world):
    start = table45_start(180.0, T45_SEED_OFFSET + 1)
    gaps = []
    for st in ball_rollout(world, start, 300):
        if st.key == "stop":
            pose = st.sim.robots[0].pose
            gaps.append(gap_and_bearing(pose, st.sim.ball_position, world.ball.radius)[0])
            assert reached(pose, st.sim.ball_position, world.ball.radius)
    assert gaps and 0.0 < min(gaps) and max(gaps) <= REACH_GAP_M


def test_the_teacher_finds_a_ball_40_cm_away_in_a_demonstration_scene():
    """Demonstration scene 0 (ball_demonstration_bag's seed 0): the ball ~40 cm away, seen
    only while turning; the old filter hid it and the teacher circled for the whole minute."""
    w, start = random_ball_scene(np.random.default_rng(0), load_world("arena"))
    assert teacher_trial(w, start, time_limit_s=30.0, seed=0)["reached"]


def detection_delay(distance_m, q=cf.KALMAN_Q, r=cf.KALMAN_R, scale=SCALES[TEACHER_SCALE_INDEX]):
    """Frames from the ball entering the 80 x 60 view to ball_x seeing it, turning on the
    spot at the left key's rate, the ball ahead of walls (None: not seen while in view)."""
    walls = load_world("arena").segments
    xy = (0.12 + distance_m / math.sqrt(2), 0.12 + distance_m / math.sqrt(2))
    radius = 0.03
    circles = [(xy[0], xy[1], radius, 2 * radius, BALL_COLOR_RGB, "ball")]
    cam = CameraModel(width=80, height=60)
    left, right = MOTION["left"]
    turn = (right - left) * scale * DEFAULT_MODEL.speed_unit_m_s / DEFAULT_MODEL.wheel_base_m * 0.1
    edge = 0.5 * cam.hfov_rad + math.asin(radius / distance_m)
    pipe = cf.CameraPipeline(q, r)
    entered = None
    for k in range(200):
        heading = math.pi / 4 - edge - 20.5 * turn + k * turn
        _, x = pipe(render_camera((0.12, 0.12, heading), walls, circles, cam))
        bearing = math.pi / 4 - heading
        in_view = abs(bearing) - math.asin(radius / distance_m) < 0.5 * cam.hfov_rad
        if entered is None and in_view:
            entered = k
        if entered is not None:
            if x > cf.UNSEEN_X:
                return k - entered
            if not in_view:
                return None
    return None


def test_the_filtered_camera_shows_a_ball_within_two_frames_at_the_teachers_turn():
    assert detection_delay(0.65) is not None and detection_delay(0.65) <= 2
    assert detection_delay(0.65, q=1e-3, r=1e-2) is None  # the old filter hid it all the way across


def test_ch4_teacher_writes_its_table_with_the_command(tmp_path):
    import json
    import subprocess

    done = subprocess.run(
        [
            "ros2",
            "run",
            "khepera_experiments",
            "ch4_teacher",
            "--out",
            "res",
            "--starts",
            "2",
            "--t45-reps",
            "1",
            "--scenes",
            "1",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    table = (tmp_path / "res" / "table.md").read_text()
    assert table.startswith("Command: `ros2 run khepera_experiments ch4_teacher --out res --starts 2")
    assert "| experiment 1 | 2/2 (100.0 %) |" in table and "| Table 4.5, ball 270 deg | 1/1 (100.0 %) |" in table
    sets = json.loads((tmp_path / "res" / "table.json").read_text())["sets"]
    assert [len(v) for v in sets.values()] == [2, 1, 1, 1, 1]
    assert all(t["reached"] and t["steps"] > 0 for v in sets.values() for t in v)


@pytest.mark.parametrize(
    "args,words",
    [
        (["--starts", "-1"], "--starts must be 0 to 100000"),
        (["--time-limit", "0"], "--time-limit must be in (0, 10000]"),
        (["--out", "afile"], "is a file, not a folder"),
    ],
)
def test_ch4_teacher_bad_input_is_one_line_and_exit_2(tmp_path, args, words):
    import subprocess

    (tmp_path / "afile").write_text("mine\n")
    done = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_teacher", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert words in done.stderr.strip().splitlines()[-1]
    assert (tmp_path / "afile").read_text() == "mine\n" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_the_wandering_teacher_wanders_the_maze_without_touching_a_wall():
    """The teacher a wandering demonstration shows must not collide: 3 runs of 600 steps in
    the thesis maze at the demonstrations' speed, no contact step, and it travels (no
    dithering in place)."""
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world
    from lbd_training.scripted_teacher import key_command, wander_key

    maze = load_world("thesis_maze")
    for seed in range(3):
        sim = Simulator(maze, seed=seed, speed_limit_units=20)
        contacts, path, prev = 0, 0.0, np.array(sim.robots[0].pose[:2])
        keys = set()
        for _ in range(600):
            k = wander_key(sim.robots[0].proximity)
            keys.add(k)
            sim.set_command(0, *key_command(k, 5))
            sim.step()
            contacts += bool(sim.robots[0].contact)
            p = np.array(sim.robots[0].pose[:2])
            path, prev = path + float(np.hypot(*(p - prev))), p
        assert contacts == 0, seed
        assert path > 4.0 and {"up", "left", "right"} <= keys, (seed, path, keys)
