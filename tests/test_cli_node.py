"""khepera_ros2cli's CliNode as a context manager: it closes (node, executor, rclpy's
context) however its block ends, and an exception or a Ctrl-C goes on as it came unless
the verb suppresses the Ctrl-C inside it. Each case in its own interpreter: the node
initialises and shuts down rclpy's global context."""

import subprocess
import sys
import textwrap

PRELUDE = """
import contextlib, os, rclpy
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
from khepera_ros2cli.graph import CliNode
"""


def run(body):
    code = PRELUDE + textwrap.dedent(body)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    return p.stdout.split()


def test_the_block_gets_the_node_and_leaves_rclpy_shut_down():
    assert run("""
        with CliNode("cm_ok") as cli:
            print(rclpy.ok(), cli.node.get_name().startswith("_cm_ok_"))
        print(rclpy.ok())
    """) == ["True", "True", "False"]


def test_an_error_in_the_block_goes_on_after_the_node_closed():
    assert run("""
        try:
            with CliNode("cm_err"):
                raise ValueError("bad")
        except ValueError as exc:
            print(type(exc).__name__, rclpy.ok())
    """) == ["ValueError", "False"]


def test_ctrl_c_goes_on_unless_suppressed_and_the_node_closes_either_way():
    assert run("""
        try:
            with CliNode("cm_int"):
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            print("interrupted", rclpy.ok())
        with CliNode("cm_quiet") as cli, contextlib.suppress(KeyboardInterrupt):
            raise KeyboardInterrupt
        print("quiet", rclpy.ok())
    """) == ["interrupted", "False", "quiet", "False"]
