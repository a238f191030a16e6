"""Chapter 4 end to end, as a person would do it: the teleop in a real pseudo-terminal
drives `ros2 run khepera_sim sim` (the scripted teacher presses the keys from what the
robot senses), `ros2 run lbd_recorder record` writes the bag, episode marks come from the
teleop's s/e keys, `ros2 run lbd_training train` fits an ESN, and `ros2 run anticipation
controller` with that model file drives the robot: in the situations it meets itself it
does what the teacher would have done (the teacher's key, most of the time), moving on
through the maze, where an untrained controller of the same shape does not."""

import json
import os
import signal
import subprocess
import time

import numpy as np
from nav_msgs.msg import Odometry
from std_srvs.srv import Trigger

from khepera_common.ros_msgs import STATE_QOS
from khepera_learning.esn import ESNModel
from khepera_msgs.msg import Proximity, WheelSpeeds
from lbd_recorder.bag_reader import read_topic
from lbd_training.scripted_teacher import PtyTeacher, key_command, wander_key
from ros_harness import COMMAND_QOS, SENSOR_QOS, NodeProcess, Probe
from test_teleop import PtyTeleop

DEMO_STEPS = 150  # 15 s of simulated time at 10 Hz
RUN_STEPS = 80  # each controller drives for 8 s
KEYS = {k: key_command(k, 5) for k in ("up", "left", "right", "down")}
CELL_M = 0.1  # coverage grid: 20 x 20 cells over the 2 m maze (§3.3.4)


def coverage(poses):
    cells = {(int(x // CELL_M), int(y // CELL_M)) for x, y in poses}
    return len(cells)


def nearest_key(cmd):
    return min(KEYS, key=lambda k: (KEYS[k][0] - cmd[0]) ** 2 + (KEYS[k][1] - cmd[1]) ** 2)


def drive_with(model_path, probe, subs, steps):
    """Reset the sim, run the controller node with the model for `steps` readings:
    (poses, fraction of readings where the controller did what the teacher would have)."""
    truth, prox, cmds = subs
    assert probe.call(Trigger, "/sim/reset").success
    for s in subs:
        probe.clear(s)
    with NodeProcess("anticipation", "controller", params={"model_path": str(model_path)}) as ctl:
        ctl.wait_for_log("controller")
        probe.wait_until(lambda: len(probe.messages(cmds)) >= steps, timeout=60, what=f"{steps} commands")

    def stamp(m):
        return m.header.stamp.sec, m.header.stamp.nanosec

    readings = {stamp(m): m.raw for m in probe.messages(prox)}
    pairs = [(readings[stamp(c)], (c.left, c.right)) for c in probe.messages(cmds)[:steps] if stamp(c) in readings]
    agree = np.mean([nearest_key(c) == wander_key(raw) for raw, c in pairs])
    # the poses from the controller's first command on: the sim runs on while the node
    # starts, and on a loaded machine its start-up alone took more than `steps` poses
    first = stamp(probe.messages(cmds)[0])
    xy = np.array(
        [(m.pose.pose.position.x, m.pose.pose.position.y) for m in probe.messages(truth) if stamp(m) >= first][:steps]
    )
    return xy, float(agree)


def test_teach_by_keys_record_train_and_drive(tmp_path):
    bag = tmp_path / "demo"
    with (
        NodeProcess("khepera_sim", "sim", params={"camera_enabled": False, "seed": 3}),
        NodeProcess(
            "lbd_recorder",
            "record",
            params={
                "output": str(bag),
                "topics": [
                    "/khepera/proximity",
                    "/khepera/teacher_cmd",
                    "/khepera/wheel_speeds",
                    "/khepera/ground_truth",
                ],
            },
        ) as rec,
        Probe("e2e") as probe,
    ):
        prox = probe.subscribe(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
        truth = probe.subscribe(Odometry, "/khepera/ground_truth", qos=STATE_QOS)
        teacher_cmd = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=COMMAND_QOS)
        probe.wait_for_publishers(prox)
        rec.wait_for_log("recording /khepera/ground_truth")
        tele = PtyTeleop({})
        try:
            probe.wait_for_publishers(teacher_cmd)
            rec.wait_for_log("recording /khepera/teacher_cmd")
            probe.wait_until(lambda: "Khepera teleop" in tele.text(), what="the teleop's help")
            teacher = PtyTeacher(tele.fd)
            teacher.press(b"+++++")  # speed scale 6: up = (18, 18)
            teacher.press(b"s")  # start an episode (recorder service)
            probe.wait_until(lambda: "episode start: episode 1 started" in tele.text(), what="the start mark")
            probe.clear(prox)
            seen = 0
            while seen < DEMO_STEPS:  # one key press per reading, like a held key
                msgs = probe.messages(prox)
                for m in msgs[seen:]:
                    teacher.on_proximity(m.raw)
                seen = len(msgs)
                time.sleep(0.005)
            teacher.press(b"e")
            probe.wait_until(lambda: "episode stop: episode 1 stopped" in tele.text(), what="the stop mark")
            teacher.press(b"q")
            assert tele.wait() == 0
        finally:
            try:
                os.kill(tele.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        assert rec.stop() == 0
        keys = set(teacher.keys)
        assert {"up", "left", "right"} <= keys or {"up", "right"} <= keys or {"up", "left"} <= keys, keys

        demo_truth = read_topic(bag, "/khepera/ground_truth")
        demo_xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in demo_truth])
        # the keys moved the robot: the path driven (a wandering robot can end near its start)
        assert np.linalg.norm(np.diff(demo_xy, axis=0), axis=1).sum() > 0.1
        marks = [json.loads(m.data)["event"] for _, m in read_topic(bag, "/lbd/episode")]
        assert marks == ["start", "stop"]

        model = tmp_path / "esn.npz"
        done = subprocess.run(
            [
                "ros2",
                "run",
                "lbd_training",
                "train",
                "--train",
                str(bag),
                "--model",
                "esn",
                "--repetitions",
                "3",
                "--out",
                str(model),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        assert "| ESN |" in done.stdout

        trained, meta = ESNModel.load(model)
        untrained = tmp_path / "untrained.npz"
        rng = np.random.default_rng(0)
        ESNModel(trained.reservoir, rng.uniform(-1, 1, trained.w_out.shape)).save(
            untrained, in_scale=meta["in_scale"], out_scale=20.0, integer_outputs=True
        )

        cmds = probe.subscribe(WheelSpeeds, "/khepera/wheel_cmd", qos=STATE_QOS)
        xy_trained, agree_trained = drive_with(model, probe, (truth, prox, cmds), RUN_STEPS)
        xy_untrained, agree_untrained = drive_with(untrained, probe, (truth, prox, cmds), RUN_STEPS)

        def path(xy):
            return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())

        print(
            f"e2e: demo {len(demo_xy)} poses, path {path(demo_xy[:RUN_STEPS]):.2f} m, "
            f"coverage {coverage(demo_xy[:RUN_STEPS])}; trained path {path(xy_trained):.2f} m, coverage "
            f"{coverage(xy_trained)}, agreement {agree_trained:.2f}; untrained path {path(xy_untrained):.2f} m, "
            f"coverage {coverage(xy_untrained)}, agreement {agree_untrained:.2f}"
        )
        # the learned controller does what the teacher would do in the situations it meets
        # itself (closed loop), far more often than an untrained one, and moves on like the teacher
        assert agree_trained >= 0.6 and agree_trained > agree_untrained + 0.2, (agree_trained, agree_untrained)
        assert path(xy_trained) > 0.5 * path(demo_xy[:RUN_STEPS]), (path(xy_trained), path(demo_xy))
