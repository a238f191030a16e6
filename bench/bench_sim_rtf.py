"""Real-time factor of `ros2 run khepera_sim sim` in as-fast-as-possible mode.

For camera off and on, starts the sim node (a separate process, real DDS), subscribes to
/clock (and to the camera, which the sim renders only for a subscriber), and measures
simulated seconds per wall second over a window after start-up. Prints the median of
--runs runs, and the core Simulator alone (no ROS) for comparison.
Usage: source activate.sh && python bench/bench_sim_rtf.py [--runs 3] [--seconds 5]
"""
import argparse
import os
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from ros_harness import SENSOR_QOS, NodeProcess, Probe  # noqa: E402


def node_rtf(camera: bool, seconds: float, world: str) -> float:
    sim = NodeProcess("khepera_sim", "sim", params={"world": world, "real_time_factor": 0.0,
                                                     "camera_enabled": camera, "top_view_rate_hz": 0.0})
    sim.start()
    probe = Probe("bench")
    try:
        clock = probe.subscribe(Clock, "/clock", 10, keep=1)
        if camera:
            image = probe.subscribe(Image, "/khepera/camera/image_raw", SENSOR_QOS, keep=1)
            probe.wait_for_publishers(image)
        probe.wait_for_publishers(clock)
        probe.wait_for(clock)
        time.sleep(1.0)                                   # past start-up and discovery

        def now():
            m = probe.messages(clock)[-1]
            return m.clock.sec + 1e-9 * m.clock.nanosec
        t0, w0 = now(), time.monotonic()
        time.sleep(seconds)
        return (now() - t0) / (time.monotonic() - w0)
    finally:
        probe.close()
        sim.stop()


def core_rtf(camera: bool, seconds: float, world: str) -> float:
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator
    from khepera_sim.world import load_world
    w = load_world(world)
    sim = Simulator(w)
    sim.set_command(0, 8, 10)
    steps, start = 0, time.monotonic()
    while time.monotonic() - start < seconds:
        sim.step()
        if camera:
            render_camera(sim.robots[0].pose, w.segments, sim.scene_circles())
        steps += 1
    return steps * sim.control_period_s / (time.monotonic() - start)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--world", default="thesis_maze")
    args = ap.parse_args()
    print(f"world {args.world}, control period 0.1 s, {args.runs} runs of {args.seconds:g} s; medians")
    for camera in (False, True):
        node = [node_rtf(camera, args.seconds, args.world) for _ in range(args.runs)]
        core = [core_rtf(camera, min(args.seconds, 3.0), args.world) for _ in range(args.runs)]
        label = "camera on " if camera else "camera off"
        print(f"{label}: sim node real-time factor {statistics.median(node):7.1f} "
              f"(runs {', '.join(f'{v:.1f}' for v in node)}); core alone {statistics.median(core):7.1f}; "
              f"node/core {statistics.median(node) / statistics.median(core):.2f}")


if __name__ == "__main__":
    main()
