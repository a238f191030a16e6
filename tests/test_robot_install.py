"""The robot side installs and runs alone: `scripts/robot_install.sh` makes a fresh virtual
environment with requirements-robot.txt only and a copied colcon install of khepera_msgs,
tf2_msgs, khepera_protocol, khepera_common, khepera_driver and lbd_recorder. From that
environment (a clean `env -i` shell: nothing of the development environment leaks in) the
serial driver talks to the emulated Khepera II on a real pseudo-terminal, the keyboard
teleop drives it through a second pseudo-terminal, and the recorder writes the
demonstration to an MCAP bag, which the development environment's reader reads back.

The emulator is the stand-in for the robot, so it runs from the development environment
(it needs the simulator), in its own process, as the real robot would be on the other end
of the cable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lbd_recorder.bag_reader import read_topic
from ros_harness import NodeProcess, Probe
from test_driver_ros import emulator_process
from test_teleop import UP, PtyTeleop

ROOT = Path(__file__).resolve().parents[1]
SIMULATION_SIDE = ("pymunk", "numba", "khepera_sim", "khepera_learning", "lbd_training", "cma", "neat")
ROBOT_SIDE = (
    "khepera_protocol",
    "khepera_common.model",
    "khepera_driver.driver_node",
    "khepera_driver.camera_node",
    "lbd_recorder.record_node",
    "lbd_recorder.teleop_node",
    "lbd_recorder.replay_node",
    "lbd_recorder.recover",
    "serial",
    "cv2",
    "rosbags",
    "mcap",
)
# What the clean shell keeps of ours: the DDS domain this test worker claimed, and pip's
# settings (where the wheels come from on this machine or in CI).
PASSED_ON = ("HOME", "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", "TMPDIR")


def clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k in PASSED_ON or k.startswith("PIP_")}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    return env


def in_robot_env(robot: Path, argv) -> list:
    """argv run from a fresh shell that sourced only the robot environment."""
    return [
        "env",
        "-i",
        *(f"{k}={v}" for k, v in clean_env().items()),
        "bash",
        "-c",
        f'source "{robot}/activate.sh" && exec "$@"',
        "robot",
        *map(str, argv),
    ]


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    where = tmp_path_factory.mktemp("robot_install") / "robot"
    done = subprocess.run(
        [
            "env",
            "-i",
            *(f"{k}={v}" for k, v in clean_env().items()),
            "bash",
            str(ROOT / "scripts" / "robot_install.sh"),
            str(where),
        ],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return where


def probe_imports(robot: Path, modules) -> dict:
    """{module: file it was loaded from, or None where it is not importable}."""
    code = (
        "import importlib, json, sys\nout = {}\n"
        f"for m in {list(modules)!r}:\n"
        "    try:\n        out[m] = getattr(importlib.import_module(m), '__file__', '') or ''\n"
        "    except ImportError:\n        out[m] = None\n"
        "print(json.dumps(out))"
    )
    done = subprocess.run(in_robot_env(robot, ["python", "-c", code]), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_robot_environment_has_no_simulator(robot):
    found = probe_imports(robot, SIMULATION_SIDE + ROBOT_SIDE)
    assert {m: f for m, f in found.items() if m in SIMULATION_SIDE and f is not None} == {}
    missing = [m for m in ROBOT_SIDE if found[m] is None]
    assert not missing, f"the robot side lacks {missing}"
    # the workspace packages come from the robot's own install, not from this checkout's
    for m in ROBOT_SIDE[:8]:
        assert found[m].startswith(str(robot / "install")), (m, found[m])


def test_the_check_sees_a_simulator_in_the_environment(robot):
    """The check itself: the development environment does have the simulator, so the same
    probe run with its python finds it."""
    code = "import importlib.util as u; print(u.find_spec('khepera_sim') is not None, u.find_spec('numba') is not None)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.split() == [
        "True",
        "True",
    ]


class RobotNode(NodeProcess):
    """`ros2 run PKG EXE ...` from the robot environment."""

    def __init__(self, robot: Path, package: str, executable: str, params: dict | None = None):
        super().__init__(package, executable, params=params)
        self.cmd = in_robot_env(robot, self.cmd)


def test_driver_teleop_and_recorder_from_the_robot_install(robot, tmp_path):
    bag = tmp_path / "demo"
    emu, link, log = emulator_process(tmp_path)
    topics = ["/khepera/proximity", "/khepera/odom", "/khepera/teacher_cmd", "/khepera/wheel_speeds"]
    with emu, Probe("robot_install") as probe:
        emu.wait_for_log("virtual Khepera II on")
        with (
            RobotNode(robot, "khepera_driver", "driver", params={"port": str(link), "baud": 115200}) as drv,
            RobotNode(robot, "lbd_recorder", "record", params={"output": str(bag), "topics": topics}) as rec,
        ):
            drv.wait_for_log("connected to")
            for t in topics[:2] + topics[3:]:
                rec.wait_for_log(f"recording {t}")
            tele = PtyTeleop({}, cmd=in_robot_env(robot, ["ros2", "run", "lbd_recorder", "teleop_keyboard"]))
            try:
                probe.wait_until(lambda: "Khepera teleop" in tele.text(), timeout=60, what="the teleop's help")
                rec.wait_for_log("recording /khepera/teacher_cmd")
                tele.send(b"+++++")  # scale 6: up = (18, 18)
                tele.send(b"s")
                probe.wait_until(lambda: "episode 1 started" in tele.text(), timeout=30, what="the start mark")
                # drive until the robot has taken the command (log: the driver's speed line)
                end = time.monotonic() + 60
                while time.monotonic() < end and not any(r.startswith("D,18,18") for r in log.received()):
                    tele.hold(UP, 0.5)
                tele.hold(UP, 1.5)
                tele.send(b"e")
                probe.wait_until(lambda: "episode 1 stopped" in tele.text(), timeout=30, what="the stop mark")
                tele.send(b"q")
                assert tele.wait() == 0
            finally:
                try:
                    os.kill(tele.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            assert rec.stop() == 0, rec.log
            assert drv.stop() == 0, drv.log

    assert any(r.startswith("D,18,18") for r in log.received()), log.received()[-20:]
    prox = read_topic(bag, "/khepera/proximity")
    odom = read_topic(bag, "/khepera/odom")
    teacher = [(m.left, m.right) for _, m in read_topic(bag, "/khepera/teacher_cmd")]
    executed = [(m.left, m.right) for _, m in read_topic(bag, "/khepera/wheel_speeds")]
    assert len(prox) > 10 and all(len(m.raw) == 8 for _, m in prox)
    assert (18.0, 18.0) in teacher and (18.0, 18.0) in executed
    xs = [m.pose.pose.position.x for _, m in odom]
    assert max(xs) - xs[0] > 0.02, (xs[0], max(xs))  # the robot drove forward
    assert [json.loads(m.data)["event"] for _, m in read_topic(bag, "/lbd/episode")] == ["start", "stop"]
