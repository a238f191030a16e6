"""Latency the anticipation pipeline adds per control step, end to end over DDS.

A probe node plays the robot: each step it publishes the observed heading change and then
a proximity reading (as the sim node does, stamped with the step's time) and records the
wall time until the executed command for that stamp arrives on R/wheel_cmd. Two set-ups,
each the nodes as separate processes started with `ros2 run`:
  direct     controller (an 8-4-2 FFNN model file) -> R/wheel_cmd
  pipeline   controller -> R/wheel_cmd_desired -> predictor + correction -> R/wheel_cmd
The added latency is pipeline minus direct. Each set-up runs under both executors the
nodes can spin (`--executors`, $KHEPERA_EXECUTOR): "control" (khepera_common.
control_executor, the nodes' default) and "standard" (rclpy's SingleThreadedExecutor),
alternating within each run. Prints p50 and p99 per run and their medians over --runs runs
(the target: <= 2 ms added). Nothing is asserted.
Usage: source activate.sh && python bench/bench_pipeline_latency.py [--runs 3] [--steps 300] [--rate 50]
       [--executors control,standard]
"""

import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
from khepera_msgs.msg import HeadingChange, Proximity, WheelSpeeds  # noqa: E402

from anticipation.predictor import save_anticipation  # noqa: E402
from khepera_common.ros_msgs import STATE_QOS, stamp  # noqa: E402
from khepera_learning.ffnn import FFNN  # noqa: E402
from khepera_learning.model_io import save_ffnn  # noqa: E402
from ros_harness import SENSOR_QOS, NodeProcess, Probe  # noqa: E402

R = "/khepera"
WARMUP = 20


def model_files(folder: pathlib.Path):
    net = FFNN(8, 4, 2)
    save_ffnn(folder / "controller.npz", net, net.init_genome(0), in_scale=1 / 1023, out_scale=20.0)
    am = FFNN(2, 0, 1)
    save_anticipation(folder / "anticipation.npz", am, np.array([-0.3, 0.3, 0.0]), out_scale=1.0, control_period_s=0.1)
    return folder / "controller.npz", folder / "anticipation.npz"


def one_run(pipeline: bool, steps: int, rate_hz: float, folder: pathlib.Path, executor: str) -> np.ndarray:
    ctl, am = model_files(folder)
    env = {"KHEPERA_EXECUTOR": executor}
    nodes = [
        NodeProcess(
            "anticipation",
            "controller",
            env=env,
            params={"model_path": str(ctl), "output": "wheel_cmd_desired" if pipeline else "wheel_cmd"},
        )
    ]
    if pipeline:
        nodes += [
            NodeProcess("anticipation", "predictor", env=env, params={"model_path": str(am)}),
            NodeProcess("anticipation", "correction", env=env, params={"a_s": 1.0}),
        ]
    for n in nodes:
        n.start()
    probe = Probe("bench_latency")
    arrived, lock = {}, threading.Lock()

    def on_cmd(msg):
        t = time.perf_counter()
        with lock:
            arrived.setdefault(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, t)

    try:
        probe.node.create_subscription(WheelSpeeds, f"{R}/wheel_cmd", on_cmd, STATE_QOS)
        prox = probe.publisher(Proximity, f"{R}/proximity", qos=SENSOR_QOS)
        heading = probe.publisher(HeadingChange, f"{R}/heading_change", qos=STATE_QOS)
        probe.wait_until(
            lambda: probe.node.count_publishers(f"{R}/wheel_cmd") >= 1
            and prox.get_subscription_count() >= 1
            and (
                not pipeline
                or (
                    heading.get_subscription_count() >= 1
                    and probe.node.count_subscribers(f"{R}/wheel_cmd_desired") >= 2
                    and probe.node.count_publishers(f"{R}/heading_change_predicted") >= 1
                )
            ),
            timeout=60,
            what="the nodes",
        )
        rng = np.random.default_rng(0)
        sent = {}
        period = 1.0 / rate_hz
        next_t = time.perf_counter()
        for k in range(1, steps + WARMUP + 1):
            t_sim = 0.1 * k
            ns = int(round(t_sim * 1e9))
            h = HeadingChange(delta_rad=float(rng.normal(0, 1e-3)), period_s=0.1)
            h.header.stamp = stamp(t_sim)
            msg = Proximity()
            msg.header.stamp = stamp(t_sim)
            msg.raw = [int(v) for v in rng.integers(100, 1024, 8)]
            heading.publish(h)
            sent[ns] = time.perf_counter()
            prox.publish(msg)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        try:  # best-effort sensor QoS may drop a reading on a loaded machine: count them
            probe.wait_until(lambda: len(arrived) >= len(sent), timeout=5, what="the last commands")
        except AssertionError:
            pass
        keys = sorted(sent)[WARMUP:]
        with lock:
            lat = [arrived[k] - sent[k] for k in keys if k in arrived]
        lost = len(keys) - len(lat)
        if lost:
            print(f"  ({lost} of {len(keys)} steps had no command)")
        return 1e3 * np.array(lat)
    finally:
        probe.close()
        for n in nodes:
            n.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rate", type=float, default=50.0, help="steps per wall second")
    ap.add_argument("--executors", default="control,standard", help="comma-separated: control, standard")
    a = ap.parse_args(argv)
    executors = [e for e in a.executors.split(",") if e]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(a.runs):
            order = executors if run % 2 == 0 else executors[::-1]  # neither always first
            for executor in order:
                for pipeline in (False, True):
                    lat = one_run(pipeline, a.steps, a.rate, pathlib.Path(tmp), executor)
                    name = "pipeline" if pipeline else "direct"
                    p50, p99 = np.percentile(lat, 50), np.percentile(lat, 99)
                    results.setdefault((executor, name), []).append((p50, p99))
                    print(
                        f"run {run + 1} {executor:8s} {name:8s}: p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  "
                        f"({len(lat)} steps)",
                        flush=True,
                    )
    med = {k: (statistics.median(v[0] for v in r), statistics.median(v[1] for v in r)) for k, r in results.items()}
    print(f"\nproximity -> executed command, medians of {a.runs} runs of {a.steps} steps at {a.rate:g} Hz:")
    for executor in executors:
        d, p = med[(executor, "direct")], med[(executor, "pipeline")]
        print(f"  {executor:8s} direct    p50 {d[0]:6.2f} ms   p99 {d[1]:6.2f} ms")
        print(f"  {executor:8s} pipeline  p50 {p[0]:6.2f} ms   p99 {p[1]:6.2f} ms")
        print(f"  {executor:8s} added     p50 {p[0] - d[0]:6.2f} ms   p99 {p[1] - d[1]:6.2f} ms   (goal <= 2 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
