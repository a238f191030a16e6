"""CPU per message and round-trip latency of a relay node under each executor.

A relay node (its own process; one subscription on R/proximity, one publisher on
R/wheel_cmd, parameter services on: what the control path's nodes have) spins either
rclpy's SingleThreadedExecutor ("standard") or khepera_common.control_executor's
ControlExecutor ("control"). A probe in this process sends --messages proximity readings
at --rate Hz and times each echo; the relay's CPU time (all its threads, from /proc) over
the messages is divided by their number. The two executors alternate within each of
--runs runs; medians are printed with the control/standard ratio. Nothing is asserted.
Usage: source activate.sh && python bench/bench_executor.py [--runs 3] [--messages 400] [--rate 50]
"""

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
from khepera_msgs.msg import Proximity, WheelSpeeds  # noqa: E402

from khepera_common.ros_msgs import STATE_QOS, stamp  # noqa: E402
from ros_harness import SENSOR_QOS, Probe  # noqa: E402

R = "/khepera"
WARMUP = 20
RELAY = f"""
import sys, rclpy
from rclpy.node import Node
from khepera_msgs.msg import Proximity, WheelSpeeds
from khepera_common.node_main import make_executor
from khepera_common.ros_msgs import SENSOR_QOS, STATE_QOS
rclpy.init()
node = Node("bench_relay")
pub = node.create_publisher(WheelSpeeds, "{R}/wheel_cmd", STATE_QOS)
def relay(m):
    out = WheelSpeeds(left=1.0, right=-1.0)
    out.header = m.header
    pub.publish(out)
node.create_subscription(Proximity, "{R}/proximity", relay, SENSOR_QOS)
try:
    rclpy.spin(node, executor=make_executor(sys.argv[1]))
except (KeyboardInterrupt, Exception):
    pass
"""


def cpu_s(pid: int) -> float:
    """User + system CPU of every thread of the process, s."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_run(executor: str, messages: int, rate_hz: float):
    proc = subprocess.Popen([sys.executable, "-c", RELAY, executor])
    probe = Probe("bench_executor")
    arrived = {}
    try:
        probe.node.create_subscription(
            WheelSpeeds,
            f"{R}/wheel_cmd",
            lambda m: arrived.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.perf_counter()),
            STATE_QOS,
        )
        pub = probe.publisher(Proximity, f"{R}/proximity", qos=SENSOR_QOS)
        probe.wait_until(
            lambda: pub.get_subscription_count() >= 1 and probe.node.count_publishers(f"{R}/wheel_cmd") >= 1,
            timeout=60,
            what="the relay",
        )
        sent, period, next_t = {}, 1.0 / rate_hz, time.perf_counter()
        c0 = None
        for k in range(1, messages + WARMUP + 1):
            if k == WARMUP + 1:
                c0 = cpu_s(proc.pid)
            msg = Proximity()
            msg.header.stamp = stamp(0.1 * k)
            sent[int(round(0.1 * k * 1e9))] = time.perf_counter()
            pub.publish(msg)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        cpu = cpu_s(proc.pid) - c0  # sampled one period after the last message
        try:
            probe.wait_until(lambda: len(arrived) >= len(sent), timeout=5, what="the last echoes")
        except AssertionError:
            pass
        keys = sorted(sent)[WARMUP:]
        lat = 1e3 * np.array([arrived[k] - sent[k] for k in keys if k in arrived])
        return 1e3 * cpu / messages, float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), len(lat)
    finally:
        probe.close()
        proc.send_signal(2)
        proc.wait(15)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--messages", type=int, default=400)
    ap.add_argument("--rate", type=float, default=50.0)
    a = ap.parse_args(argv)
    res = {}
    for run in range(a.runs):
        for ex in ("control", "standard") if run % 2 == 0 else ("standard", "control"):
            cpu, p50, p99, n = one_run(ex, a.messages, a.rate)
            res.setdefault(ex, []).append((cpu, p50, p99))
            print(
                f"run {run + 1} {ex:8s}: relay CPU {cpu:.3f} ms/message, round trip p50 {p50:.2f} ms "
                f"p99 {p99:.2f} ms ({n} echoes)",
                flush=True,
            )
    med = {ex: [statistics.median(v[i] for v in r) for i in range(3)] for ex, r in res.items()}
    print(f"\nmedians of {a.runs} runs, {a.messages} messages at {a.rate:g} Hz:")
    for ex, (cpu, p50, p99) in med.items():
        print(f"  {ex:8s} relay CPU {cpu:.3f} ms/message   round trip p50 {p50:.2f} ms   p99 {p99:.2f} ms")
    c, s = med["control"], med["standard"]
    print(f"  control / standard: CPU {c[0] / s[0]:.2f}   p50 {c[1] / s[1]:.2f}   p99 {c[2] / s[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
