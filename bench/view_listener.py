"""A viewer of the sim's views for bench_sim_rtf.py: subscribes to /tf and R/ir_markers in its
own process (as RViz, Foxglove or a recorder would), prints "ready" once both are matched and,
on SIGTERM, how many messages of each it received."""

import signal
import sys

import rclpy
from rclpy.node import Node
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker


def main():
    rclpy.init()
    node = Node("bench_view_listener")
    counts = {"/tf": 0, "/khepera/ir_markers": 0}

    def counter(topic):
        def cb(_msg):
            counts[topic] += 1

        return cb

    node.create_subscription(TFMessage, "/tf", counter("/tf"), 100)
    node.create_subscription(Marker, "/khepera/ir_markers", counter("/khepera/ir_markers"), 10)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    while not all(node.count_publishers(t) for t in counts):
        rclpy.spin_once(node, timeout_sec=0.05)
    print("ready", flush=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(" ".join(f"{t}={n}" for t, n in counts.items()), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
