"""Real-time factor of `ros2 run khepera_sim sim` in as-fast-as-possible mode.

For camera off and on, starts the sim node (a separate process, real DDS), subscribes to
/clock (and to the camera, which the sim renders only for a subscriber), and measures
simulated seconds per wall second over a window after start-up. Prints the median of
--runs runs, and the core Simulator alone (no ROS) for comparison. Each run measures the
node with /tf and the markers off and on, one after the other (so both see the same load),
alternating which goes first.
Usage: source activate.sh && python bench/bench_sim_rtf.py [--runs 3] [--seconds 5]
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

from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from ros_harness import SENSOR_QOS, NodeProcess, Probe  # noqa: E402


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process, s (/proc/PID/stat fields 14, 15)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_rtf(
    camera: bool,
    seconds: float,
    world: str,
    views: bool = True,
    per_cpu: list | None = None,
    listen: bool = False,
    views_seen: list | None = None,
) -> float:
    """Sim seconds per wall second; per_cpu gets sim seconds per CPU second of the node
    (what a shared, loaded machine can still compare fairly)."""
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={
            "world": world,
            "real_time_factor": 0.0,
            "camera_enabled": camera,
            "top_view_rate_hz": 0.0,
            "publish_tf": views,
            "publish_markers": views,
        },
    )
    sim.start()
    probe, viewer = Probe("bench"), None
    try:
        clock = probe.subscribe(Clock, "/clock", 10, keep=1)
        if camera:
            image = probe.subscribe(Image, "/khepera/camera/image_raw", SENSOR_QOS, keep=1)
            probe.wait_for_publishers(image)
        if views and listen:
            # Someone looks at the views (RViz, Foxglove, a recorder): they are built. The viewer is
            # its own process, as those are: subscribed from this measuring process, the views would
            # slow its /clock executor and, on 2 cores, the sim beside it (0.89-0.91 of the rate
            # even at 1 view/s).
            viewer = subprocess.Popen(
                [sys.executable, str(ROOT / "bench" / "view_listener.py")], stdout=subprocess.PIPE, text=True
            )
            if viewer.stdout.readline().strip() != "ready":
                raise RuntimeError("view listener did not start")
        probe.wait_for_publishers(clock)
        probe.wait_for(clock)
        time.sleep(1.0)  # past start-up and discovery

        def now():
            m = probe.messages(clock)[-1]
            return m.clock.sec + 1e-9 * m.clock.nanosec

        t0, w0, c0 = now(), time.monotonic(), cpu_s(sim.proc.pid)
        time.sleep(seconds)
        t1, w1, c1 = now(), time.monotonic(), cpu_s(sim.proc.pid)
        if per_cpu is not None:
            per_cpu.append((t1 - t0) / max(c1 - c0, 1e-9))
        return (t1 - t0) / (w1 - w0)
    finally:
        if viewer is not None:
            viewer.terminate()
            seen = viewer.communicate(timeout=10)[0].strip()
            if views_seen is not None:
                views_seen.append(seen)
        probe.close()
        sim.stop()


def core_rtf(camera: bool, seconds: float, world: str) -> float:
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world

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
    ap.add_argument(
        "--listen-views",
        action="store_true",
        help="subscribe to /tf and the IR markers in the runs with them on (else nobody listens)",
    )
    args = ap.parse_args()
    print(
        f"world {args.world}, control period 0.1 s, {args.runs} runs of {args.seconds:g} s; medians; "
        f"views {'listened to' if args.listen_views else 'not listened to'}"
    )
    for camera in (False, True):
        cpu_bare, cpu_views, seen = [], [], []
        pairs = []
        for i in range(args.runs):
            # Alternate which goes first: on a shared machine the rate drifts between runs, and
            # a fixed order would put that drift into the ratio.
            run = {}
            for views in (False, True) if i % 2 == 0 else (True, False):
                run[views] = node_rtf(
                    camera,
                    args.seconds,
                    args.world,
                    views=views,
                    per_cpu=cpu_views if views else cpu_bare,
                    listen=args.listen_views and views,
                    views_seen=seen,
                )
            pairs.append((run[False], run[True]))
        bare, node = [a for a, _ in pairs], [b for _, b in pairs]
        core = [core_rtf(camera, min(args.seconds, 3.0), args.world) for _ in range(args.runs)]
        label = "camera on " if camera else "camera off"
        print(
            f"{label}: sim node real-time factor {statistics.median(node):7.1f} "
            f"(runs {', '.join(f'{v:.1f}' for v in node)}); core alone {statistics.median(core):7.1f}; "
            f"node/core {statistics.median(node) / statistics.median(core):.2f}"
        )
        print(
            f"            without /tf and markers {statistics.median(bare):7.1f} "
            f"(runs {', '.join(f'{v:.1f}' for v in bare)}); with/without "
            f"{statistics.median(node) / statistics.median(bare):.2f}; median of the runs' ratios "
            f"{statistics.median(b / a for a, b in pairs):.2f}"
        )
        print(
            f"            sim s per node CPU s: with {statistics.median(cpu_views):.1f}, without "
            f"{statistics.median(cpu_bare):.1f}; with/without "
            f"{statistics.median(cpu_views) / statistics.median(cpu_bare):.2f}"
        )
        if seen:
            print(f"            the viewer received (whole run, start-up included): {seen[0]}")


if __name__ == "__main__":
    main()
