"""The main job: simulator + Braitenberg controller + recorder as separate processes.

Runs about `--sim-seconds` of simulated time, records the robot's topics to an MCAP bag,
reads the bag back with an independent reader and draws the recorded trajectory to PNG.
Usage (after `source activate.sh`): python scripts/main_job.py [--out out/demo]
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool

from khepera_sim.render import TopView
from khepera_sim.world import WorldError, load_world
from lbd_recorder.bag_reader import poses_from_odometry, read_topic, topic_counts

ROBOT = "khepera"
EXIT_BAD_ARGUMENT = 2


class ChildExited(RuntimeError):
    """One of the job's nodes ended while the job needed it."""


def check_children(procs):
    """Raise ChildExited for the first (name, process) that has ended."""
    for name, (p, _log) in procs.items():
        if p.poll() is not None:
            raise ChildExited(f"{name} exited with code {p.returncode}")


def ros2_run(pkg, exe, params: dict, log_path: pathlib.Path):
    args = ["ros2", "run", pkg, exe, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    log = open(log_path, "w")
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), log


def wait_sim_time(node: Node, target_s: float, timeout_s: float, procs) -> float:
    latest = [0.0]
    node.create_subscription(Clock, "/clock", lambda m: latest.__setitem__(0, m.clock.sec + 1e-9 * m.clock.nanosec),
                             10)
    deadline = time.monotonic() + timeout_s
    while latest[0] < target_s and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        check_children(procs)
    return latest[0]


def start_when_recorded(node: Node, topics, procs, timeout_s=60.0):
    """Un-pause the sim once every recorded topic has its subscribers (nothing is lost)."""
    client = node.create_client(SetBool, "/sim/pause")
    deadline = time.monotonic() + timeout_s
    needed = {t: 2 if t.endswith("/proximity") else 1 for t in topics}   # proximity: controller too
    while time.monotonic() < deadline:
        check_children(procs)
        if all(node.count_subscribers(t) >= n for t, n in needed.items()) and client.service_is_ready():
            future = client.call_async(SetBool.Request(data=False))
            rclpy.spin_until_future_complete(node, future, timeout_sec=10)
            return future.result() is not None and future.result().success
        rclpy.spin_once(node, timeout_sec=0.1)
    return False


def pause_and_drain(node: Node, drain_s=1.0):
    """Pause the sim (the step under way still publishes all its topics), then give the
    recorder time to take in what is in flight: stopping at once lost the last step's
    messages (the clock comes first in a step, the ground truth after it)."""
    client = node.create_client(SetBool, "/sim/pause")
    if client.wait_for_service(timeout_sec=5):
        future = client.call_async(SetBool.Request(data=True))
        rclpy.spin_until_future_complete(node, future, timeout_sec=10)
    end = time.monotonic() + drain_s
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)


def stop(procs):
    for p, _ in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    codes = []
    for p, log in procs:
        try:
            codes.append(p.wait(20))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            codes.append(p.wait(5))
        log.close()
    return codes


def _last_lines(path: pathlib.Path, n=15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


def check_arguments(args):
    """Everything that can be checked before a process starts; returns (out, world) or raises ValueError."""
    if not (math.isfinite(args.sim_seconds) and args.sim_seconds > 0):
        raise ValueError(f"--sim-seconds must be a finite number > 0, got {args.sim_seconds:g}")
    if not (math.isfinite(args.real_time_factor) and 0 <= args.real_time_factor <= 1000):
        raise ValueError(f"--real-time-factor must be in [0, 1000] (0 = as fast as possible), "
                         f"got {args.real_time_factor:g}")
    if not 0 <= args.seed < 2 ** 63:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    try:
        world = load_world(args.world)
    except WorldError as exc:
        raise ValueError(f"--world: {exc}") from None
    out = pathlib.Path(args.out).resolve()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write_test_{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {args.out}: can't write there ({exc.strerror or exc})") from None
    return out, world


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder (bag, PNG, logs)")
    ap.add_argument("--world", default="thesis_maze", help="bundled world name or world YAML path")
    ap.add_argument("--sim-seconds", type=float, default=20.0, help="simulated time to run, s")
    ap.add_argument("--real-time-factor", type=float, default=2.0, help="sim seconds per wall second (0 = max)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        out, world = check_arguments(args)
    except ValueError as exc:
        print(f"main_job: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENT
    bag = out / "bag"
    topics = [f"/{ROBOT}/{t}" for t in ("proximity", "wheel_cmd", "wheel_speeds", "odom", "ground_truth",
                                        "contact", "heading_change", "ir_markers")] + ["/clock", "/tf",
                                                                                      "/sim/world_markers"]
    recorder = ros2_run("lbd_recorder", "record", {"output": str(bag), "overwrite": "true",
                                                     "topics": "[" + ",".join(f"'{t}'" for t in topics) + "]"},
                        out / "record.log")
    controller = ros2_run("anticipation", "controller", {}, out / "controller.log")
    sim = ros2_run("khepera_sim", "sim", {"world": args.world, "real_time_factor": args.real_time_factor,
                                          "seed": args.seed, "camera_enabled": "false",
                                          "start_paused": "true"}, out / "sim.log")
    named = {"sim": sim, "controller": controller, "record": recorder}
    procs = [sim, controller, recorder]
    rclpy.init()
    node = Node("main_job_clock_watch")
    died = None
    reached = 0.0
    try:
        if not start_when_recorded(node, [t for t in topics if t != "/clock"], named):
            print("the recorder or controller never subscribed; see the logs in", out)
        rtf = args.real_time_factor if args.real_time_factor > 0 else 10.0
        reached = wait_sim_time(node, args.sim_seconds, timeout_s=60 + 3 * args.sim_seconds / max(rtf, 0.1),
                                procs=named)
        pause_and_drain(node)
        check_children(named)
    except ChildExited as exc:
        died = exc
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        codes = stop(procs)
    if died is not None:
        name = str(died).split()[0]
        print(f"main_job: {died}; the job stopped at once. Its log ({out / f'{name}.log'}) ends:\n"
              f"{_last_lines(out / f'{name}.log')}", file=sys.stderr)
        return 1
    print(f"sim time reached {reached:.1f} s; exit codes sim/controller/recorder {codes}")
    if reached < args.sim_seconds or any(c not in (0, -2) for c in codes):
        for name in ("sim", "controller", "record"):
            print(f"--- {name}.log ---\n{(out / f'{name}.log').read_text()[-2000:]}")
        return 1
    counts = topic_counts(bag)
    truth = poses_from_odometry(read_topic(bag, f"/{ROBOT}/ground_truth"))
    contacts = sum(m.in_contact for _, m in read_topic(bag, f"/{ROBOT}/contact"))
    view = TopView(world)
    png = view.save_png(out / "trajectory.png", view.draw([truth[-1, 1:]], [truth[:, 1:]]))
    path_m = float(((truth[1:, 1:3] - truth[:-1, 1:3]) ** 2).sum(axis=1).__pow__(0.5).sum())
    print(f"bag {bag}: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    print(f"trajectory: {len(truth)} poses over {truth[-1, 0] - truth[0, 0]:.1f} s, {path_m:.2f} m driven, "
          f"{contacts} steps in contact -> {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
