"""The main job: thesis chapter 3 on a simulated Khepera II, every node a separate process.

A robot with a wheel disturbance (-1 speed unit on the left wheel, Fig. 3.8 / Table 3.3)
runs under an evolved controller (the shipped ros2_ws/src/anticipation/models/, else the
go-forward controller of Fig. 3.8 in its square world) twice, under the `thesis`
calibration profile: first through controller -> predictor -> correction (the chapter's
pipeline, recorded to bag/), then with the controller driving the wheels alone (the
disturbance uncorrected, bag_without_correction/). Each run: `khepera_sim sim` (paused),
then the nodes and `lbd_recorder record`; the sim runs once every link of the loop has
matched in both directions, as each node counts its own endpoints (`~/links`,
khepera_common.links), and its first step executes the loop's command for the start
state (start_loop); stopped with SIGINT after the simulated time.
The bags are read back with rosbags' AnyReader; trajectory.png shows both trajectories
and alpha over time. Usage (after `source activate.sh`): python scripts/main_job.py [--out out/demo]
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

import numpy as np
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from anticipation.robust_correction import ROBUST_SPEED_LIMIT_UNITS
from khepera_common.node_main import shutdown_in_turn
from khepera_common.ros_msgs import COMMAND_QOS
from khepera_msgs.msg import WheelSpeeds
from std_srvs.srv import SetBool, Trigger

from khepera_common.world import WorldError, load_world
from lbd_recorder.bag_reader import poses_from_odometry, read_topic, topic_counts

ROBOT = "khepera"
EXIT_BAD_ARGUMENT = 2
ROOT = pathlib.Path(__file__).resolve().parents[1]
MODELS = ROOT / "ros2_ws" / "src" / "anticipation" / "models"
SHIPPED_CONTROLLER = MODELS / "controller_h8.npz"  # chapter 3's best 8-hidden controller (CH3 models)
SHIPPED_ANTICIPATION = MODELS / "anticipation_h0.npz"
PROFILE = "thesis"  # the chapter's calibration (khepera_common.profiles)
RECORDED = ("proximity", "wheel_cmd", "wheel_speeds", "odom", "ground_truth", "contact", "heading_change", "ir_markers")
PIPELINE_RECORDED = ("wheel_cmd_desired", "heading_change_predicted", "anticipation_state")
SIM_NODE, RECORDER_NODE, JOB_NODE = "khepera_sim", "recorder", "main_job"  # node names (links)


class ChildExited(RuntimeError):
    """One of the job's nodes ended while the job needed it."""


class StartError(RuntimeError):
    """The nodes ran but the control loop never linked up (what did not, in the message)."""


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
    node.create_subscription(Clock, "/clock", lambda m: latest.__setitem__(0, m.clock.sec + 1e-9 * m.clock.nanosec), 10)
    deadline = time.monotonic() + timeout_s
    while latest[0] < target_s and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        check_children(procs)
    return latest[0]


def loop_links(topics, corrected: bool) -> list:
    """Every link of one run: the node that publishes each topic and the nodes that read it
    (the recorder reads every recorded topic; this job reads the executed command)."""
    from khepera_common.links import Link

    fed = "correction" if corrected else "controller"
    chain = {
        "proximity": (SIM_NODE, ("controller",)),
        "heading_change": (SIM_NODE, ("correction",) if corrected else ()),
        "wheel_cmd_desired": ("controller", ("predictor", "correction")),
        "heading_change_predicted": ("predictor", ("correction",)),
        "wheel_cmd": (fed, (SIM_NODE, JOB_NODE)),
        "anticipation_state": ("correction", ()),
    }
    links = []
    for t in topics:
        writer, readers = (
            chain.get(t[len(f"/{ROBOT}/") :], (SIM_NODE, ())) if t.startswith(f"/{ROBOT}/") else (SIM_NODE, ())
        )
        links.append(Link(t, writer, readers + (RECORDER_NODE,)))
    return links


def _call(node: Node, client, request, timeout_s: float):
    """A service call answered within timeout_s, else None."""
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    return future.result() if future.done() else None


def link_answers(node: Node, clients: dict) -> dict:
    """Each node's `~/links` answer (khepera_common.links), None where there is none yet;
    this job's own endpoints counted here."""
    from khepera_common.links import link_counts, parse_counts
    from std_srvs.srv import Trigger

    counts = {JOB_NODE: link_counts(node)}
    for name, client in clients.items():
        reply = _call(node, client, Trigger.Request(), 2.0) if client.service_is_ready() else None
        counts[name] = parse_counts(reply.message) if reply is not None and reply.success else None
    return counts


def wait_until_linked(node: Node, links, procs, timeout_s=60.0) -> list:
    """Wait until every link of the loop has matched in both directions (the writer's
    publisher to each reader's subscription, and each reader's subscription to the
    writer's publisher, as the two processes themselves count them): a subscription that
    is only in the graph can still lose the first messages (DDS discovery is pairwise).
    Returns [] or, on timeout, what is still unmatched."""
    from khepera_common.links import LINKS_SERVICE, unmatched
    from std_srvs.srv import Trigger

    names = sorted({n for link in links for n in (link.writer,) + link.readers} - {JOB_NODE})
    clients = {n: node.create_client(Trigger, f"/{n}/{LINKS_SERVICE}") for n in names}
    deadline = time.monotonic() + timeout_s
    missing = ["nothing asked yet"]
    while missing and time.monotonic() < deadline:
        check_children(procs)
        missing = unmatched(link_answers(node, clients), links)
        if missing:
            rclpy.spin_once(node, timeout_sec=0.1)
    for client in clients.values():
        node.destroy_client(client)
    return missing


def wait_for_service(node: Node, srv_type, name: str, procs, timeout_s=60.0):
    """The service client once the service is there (None on timeout)."""
    client = node.create_client(srv_type, name)
    deadline = time.monotonic() + timeout_s
    while not client.service_is_ready() and time.monotonic() < deadline:
        check_children(procs)
        rclpy.spin_once(node, timeout_sec=0.1)
    return client if client.service_is_ready() else None


def start_loop(node: Node, links, procs, timeout_s=60.0) -> list:
    """Run the sim once the loop can carry every step: all links matched both ways, then
    the sim re-publishes its start state (sim/reset: the same state and seed; its first
    publication went out before anyone had matched) and is un-paused only when the loop's
    command for that state is out, so its first step executes it. Returns [] or what failed."""
    executed = [link.topic for link in links if JOB_NODE in link.readers][0]
    first = []
    sub = node.create_subscription(WheelSpeeds, executed, first.append, COMMAND_QOS)
    missing = wait_until_linked(node, links, procs, timeout_s)
    if missing:
        return missing
    reset = wait_for_service(node, Trigger, "/sim/reset", procs, timeout_s)
    pause = wait_for_service(node, SetBool, "/sim/pause", procs, timeout_s)
    if reset is None or pause is None or _call(node, reset, Trigger.Request(), 10.0) is None:
        return ["the sim's reset and pause services did not answer"]
    deadline = time.monotonic() + timeout_s
    while (
        not any(m.header.stamp.sec == 0 and m.header.stamp.nanosec == 0 for m in first) and time.monotonic() < deadline
    ):
        check_children(procs)
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_subscription(sub)
    if not any(m.header.stamp.sec == 0 and m.header.stamp.nanosec == 0 for m in first):
        return [f"no command on {executed} for the start state"]
    reply = _call(node, pause, SetBool.Request(data=False), 10.0)
    return [] if reply is not None and reply.success else ["the sim did not un-pause"]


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
        raise ValueError(
            f"--real-time-factor must be in [0, 1000] (0 = as fast as possible), got {args.real_time_factor:g}"
        )
    if not 0 <= args.seed < 2**63:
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


def choose_models(args, out: pathlib.Path):
    """(controller kind or model path, anticipation model path, note) for the run: the
    shipped chapter-3 models when they are there and fit the profile's control period;
    the go-forward controller and an anticipation model trained here otherwise."""
    from khepera_common.profiles import get_profile
    from khepera_learning.model_io import ModelFileError

    from anticipation.predictor import load_anticipation
    from anticipation.training import make_anticipation_model

    period = get_profile(PROFILE).control_period_s
    controller = args.controller or (str(SHIPPED_CONTROLLER) if SHIPPED_CONTROLLER.exists() else "go_forward")
    am = args.anticipation or (str(SHIPPED_ANTICIPATION) if SHIPPED_ANTICIPATION.exists() else None)
    note = ""
    if am is not None:
        try:
            load_anticipation(am, period)
        except ModelFileError as exc:
            if args.anticipation:
                raise ValueError(f"--anticipation: {exc}") from None
            note = f"shipped anticipation model not used ({exc}); "
            am = None
    if am is None:
        am = str(out / "anticipation.npz")
        path, mse = make_anticipation_model(am, n=600, seed=args.seed, profile=PROFILE)
        note += f"anticipation model trained from 600 simulator samples (test MSE {mse:.1e} rad^2) -> {path}"
    return controller, am, note


def run_once(out: pathlib.Path, args, world_name: str, controller: str, am: str | None, suffix: str):
    """One run; returns (bag, reached sim time, exit codes) or raises ChildExited."""
    corrected = am is not None
    bag = out / f"bag{suffix}"
    topics = [f"/{ROBOT}/{t}" for t in RECORDED + (PIPELINE_RECORDED if corrected else ())]
    topics += ["/clock", "/tf", "/sim/world_markers"]
    model = controller not in ("go_forward", "braitenberg")
    ctl = {"kind": "model" if model else controller, "output": "wheel_cmd_desired" if corrected else "wheel_cmd"}
    if model:
        ctl["model_path"] = controller
    specs = [
        (
            "sim",
            "khepera_sim",
            "sim",
            {
                "world": world_name,
                "profile": PROFILE,
                "real_time_factor": args.real_time_factor,
                "seed": args.seed,
                "camera_enabled": "false",
                "start_paused": "true",
                "offset_left": args.offset_left,
                "offset_right": args.offset_right,
                # the robust mode may raise a wheel past the controllers' +-20 (anticipation README)
                "speed_limit": ROBUST_SPEED_LIMIT_UNITS if corrected and args.correction == "robust" else 20.0,
            },
        ),
        ("controller", "anticipation", "controller", ctl),
    ]
    if corrected:
        specs += [
            ("predictor", "anticipation", "predictor", {"model_path": am, "profile": PROFILE}),
            (
                "correction",
                "anticipation",
                "correction",
                {"a_s": args.a_s, "profile": PROFILE, "mode": args.correction},
            ),
        ]
    specs += [
        (
            "record",
            "lbd_recorder",
            "record",
            {"output": str(bag), "overwrite": "true", "topics": "[" + ",".join(f"'{t}'" for t in topics) + "]"},
        )
    ]
    rclpy.init()
    node = Node(JOB_NODE)
    named, reached, codes = {}, 0.0, []
    try:
        # The sim first, and the others once it is up: its start-up publication then reaches
        # no one, and the start state goes out once, when the loop can carry it (start_loop).
        for name, pkg, exe, params in specs:
            named[name + suffix] = ros2_run(pkg, exe, params, out / f"{name}{suffix}.log")
            if name == "sim" and wait_for_service(node, SetBool, "/sim/pause", named) is None:
                raise StartError("the sim never offered /sim/pause")
        failed = start_loop(node, loop_links(topics, corrected), named)
        if failed:
            raise StartError("the control loop never linked up: " + "; ".join(failed[:6]))
        rtf = args.real_time_factor if args.real_time_factor > 0 else 10.0
        reached = wait_sim_time(
            node, args.sim_seconds, timeout_s=60 + 3 * args.sim_seconds / max(rtf, 0.1), procs=named
        )
        pause_and_drain(node)
        check_children(named)
    finally:
        shutdown_in_turn(node, bounded=False)
        codes = stop(list(named.values()))
    return bag, reached, dict(zip(named, codes))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder (bags, PNG, logs)")
    ap.add_argument(
        "--world",
        default=None,
        help="bundled world name or world YAML path (default: thesis_maze "
        "for an evolved controller, go_forward for the go-forward one)",
    )
    ap.add_argument("--sim-seconds", type=float, default=20.0, help="simulated time to run, s (each of the two runs)")
    ap.add_argument("--real-time-factor", type=float, default=2.0, help="sim seconds per wall second (0 = max)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--controller",
        default=None,
        help="controller model file, or go_forward / braitenberg "
        f"(default: {SHIPPED_CONTROLLER.name} when shipped, else go_forward)",
    )
    ap.add_argument(
        "--anticipation",
        default=None,
        help="anticipation model file (default: "
        f"{SHIPPED_ANTICIPATION.name} when shipped and fitting the profile, else one trained here)",
    )
    ap.add_argument("--offset-left", type=float, default=-1.0, help="disturbance on the left wheel, speed units")
    ap.add_argument("--offset-right", type=float, default=0.0, help="disturbance on the right wheel, speed units")
    ap.add_argument("--a-s", type=float, default=1.0, help="adaptation step a_s of the correction (thesis 0.2, 1)")
    ap.add_argument(
        "--correction",
        choices=("thesis", "robust"),
        default="thesis",
        help="correction mode: thesis (Algorithm 3.1 as printed) or robust (anticipation README)",
    )
    args = ap.parse_args(argv)
    evolved = args.controller not in ("go_forward", "braitenberg") and (args.controller or SHIPPED_CONTROLLER.exists())
    if args.world is None:
        args.world = "thesis_maze" if evolved else "go_forward"
    try:
        out, world = check_arguments(args)
        for name in ("offset_left", "offset_right", "a_s"):
            v = getattr(args, name)
            if not (math.isfinite(v) and abs(v) <= 20 and (name != "a_s" or 0 <= v <= 10)):
                raise ValueError(
                    f"--{name.replace('_', '-')} must be a finite number in "
                    f"{'[0, 10]' if name == 'a_s' else '[-20, 20]'}, got {v:g}"
                )
        if args.controller not in (None, "go_forward", "braitenberg") and not pathlib.Path(args.controller).is_file():
            raise ValueError(f"--controller {args.controller}: no such model file")
        controller, am, note = choose_models(args, out)
    except ValueError as exc:
        print(f"main_job: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENT
    if note:
        print(note)
    results = {}
    for label, suffix, model in (("with correction", "", am), ("without correction", "_without_correction", None)):
        try:
            bag, reached, codes = run_once(out, args, args.world, controller, model, suffix)
        except StartError as exc:
            print(f"main_job: {exc}; see the logs in {out}", file=sys.stderr)
            return 1
        except ChildExited as exc:
            name = str(exc).split()[0]
            print(
                f"main_job: {exc}; the job stopped at once. Its log ({out / f'{name}.log'}) ends:\n"
                f"{_last_lines(out / f'{name}.log')}",
                file=sys.stderr,
            )
            return 1
        print(
            f"{label}: sim time reached {reached:.1f} s; exit codes " + ", ".join(f"{n} {c}" for n, c in codes.items())
        )
        if reached < args.sim_seconds or any(c not in (0, -2) for c in codes.values()):
            for name in codes:
                print(f"--- {name}.log ---\n{(out / f'{name}.log').read_text()[-2000:]}")
            return 1
        results[label] = bag
    from anticipation.demo_plot import chapter_png

    runs, summary = {}, []
    for label, bag in reversed(list(results.items())):  # drawn: without, then with correction
        truth = poses_from_odometry(read_topic(bag, f"/{ROBOT}/ground_truth"))
        contacts = sum(m.in_contact for _, m in read_topic(bag, f"/{ROBOT}/contact"))
        path_m = float(np.sqrt((np.diff(truth[:, 1:3], axis=0) ** 2).sum(axis=1)).sum())
        runs[label] = truth
        summary.append(
            f"{label}: {len(truth)} poses over {truth[-1, 0] - truth[0, 0]:.1f} s, {path_m:.2f} m driven, "
            f"{contacts} steps in contact"
        )
    bag = results["with correction"]
    states = np.array(
        [
            (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.alpha_left, m.alpha_right, m.error)
            for _, m in read_topic(bag, f"/{ROBOT}/anticipation_state")
        ]
    ).reshape(-1, 4)
    what = pathlib.Path(controller).name if controller not in ("go_forward", "braitenberg") else controller
    png = chapter_png(
        out / "trajectory.png",
        world,
        runs,
        states,
        f"{what}, left {args.offset_left:+g} / right {args.offset_right:+g} units, a_s = {args.a_s:g}, "
        f"profile {PROFILE}",
    )
    counts = topic_counts(bag)
    print(f"bag {bag}: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    for line in summary:
        print(line)
    if len(states):
        print(f"alpha_left {states[-1, 1]:.3f}, alpha_right {states[-1, 2]:.3f} after {len(states)} steps -> {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
