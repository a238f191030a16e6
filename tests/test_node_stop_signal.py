"""A node stops at SIGINT or SIGTERM only between callbacks (khepera_common.node_main.
StopOnSignal): the callback running when the signal comes finishes, its messages go out,
and the node is destroyed in order, exit code 0. With rclpy's own signal handlers the
context was shut down from the signal in the middle of the callback: its publish then
failed (or the KeyboardInterrupt cut it short), and now and then a node fed at 100 Hz died
with SIGSEGV or a RuntimeError from take_message. Real processes, real DDS."""

import contextlib
import os
import re
import select
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from std_msgs.msg import String

from khepera_common.node_main import EXIT_TEARDOWN_STALLED, teardown_turn, teardown_turn_path
from ros_harness import COMMAND_QOS, Probe

# A node of the project's shape: run_node, one subscription whose callback takes a while
# (0.8 s) before it answers, and an on_exit that says it ran.
NODE = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from std_msgs.msg import String
    from khepera_common.node_main import run_node
    from khepera_common.ros_msgs import COMMAND_QOS

    class Slow(Node):
        def __init__(self):
            super().__init__("slow_answer")
            self.pub = self.create_publisher(String, "/stop_test/answer", COMMAND_QOS)
            self.create_subscription(String, "/stop_test/ask", self.on_ask, COMMAND_QOS)

        def on_ask(self, msg):
            print("busy with " + msg.data, flush=True)
            time.sleep(0.8)
            self.pub.publish(String(data="answer to " + msg.data))
            print("answered " + msg.data, flush=True)

    sys.exit(run_node(Slow, "slow_answer", on_exit=lambda node: print("on_exit ran", flush=True)))
""")


@contextlib.contextmanager
def node_script(tmp_path, name, text):
    """The script `text` started as its own process group (stdout and stderr together);
    SIGKILLed on the way out if it is still running."""
    script = tmp_path / name
    script.write_text(text)
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_a_callback_lets_it_finish_and_the_node_exit_cleanly(tmp_path, sig):
    with node_script(tmp_path, "slow_node.py", NODE) as proc:
        probe = Probe("stop_probe")
        try:
            answers = probe.subscribe(String, "/stop_test/answer", qos=COMMAND_QOS)
            ask = probe.publisher(String, "/stop_test/ask", qos=COMMAND_QOS)
            probe.wait_for_publishers(answers, timeout=60)
            probe.wait_for_subscribers(ask, timeout=60)
            ask.publish(String(data="q1"))
            assert proc.stdout.readline().strip() == "busy with q1"
            os.killpg(proc.pid, sig)  # in the middle of the callback
            out, _ = proc.communicate(timeout=30)
            probe.wait_for(answers, lambda m: m.data == "answer to q1", timeout=10)
        finally:
            probe.close()
    assert proc.returncode == 0, out
    assert "answered q1" in out and "on_exit ran" in out and "Traceback" not in out, out


# A node whose teardown stalls (its destroy_node blocks far longer than TEARDOWN_LIMIT_S).
STALLED = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from khepera_common.node_main import run_node

    class Stalls(Node):
        def __init__(self):
            super().__init__("stalls_at_exit")
            self.create_timer(0.05, lambda: print("spinning", flush=True))

        def destroy_node(self):
            time.sleep(60)
            super().destroy_node()

    sys.exit(run_node(Stalls, "stalls_at_exit"))
""")


def test_a_teardown_that_stalls_ends_the_node_and_says_where(tmp_path):
    """A node whose DDS teardown deadlocks (the full suite saw one blocked in destroy_node)
    still ends after a Ctrl-C: after TEARDOWN_LIMIT_S its threads' stacks go to stderr and
    it exits with EXIT_TEARDOWN_STALLED, long before the stall would have ended."""
    with node_script(tmp_path, "stalls.py", STALLED) as proc:
        assert proc.stdout.readline().strip() == "spinning"
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=40)  # the stall alone is 60 s
    assert proc.returncode == EXIT_TEARDOWN_STALLED, out
    assert re.search(r"Timeout \(0:00:0\d\)!", out), out
    assert "most recent call first" in out and "in destroy_node" in out, out


# A node that says when its teardown starts (destroy_node) and when on_exit ran, before it.
SAYS_TEARDOWN = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from khepera_common.node_main import run_node

    class Says(Node):
        def __init__(self):
            super().__init__("says_teardown")
            self.create_timer(0.05, lambda: print("spinning", flush=True))

        def destroy_node(self):
            print("destroying", flush=True)
            super().destroy_node()

    sys.exit(run_node(Says, "says_teardown", on_exit=lambda node: print("on_exit ran", flush=True)))
""")


def _lines_for(proc, seconds):
    """The lines proc prints within `seconds` (fewer if it ends first)."""
    lines, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ready, _, _ = select.select([proc.stdout], [], [], left)
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
    return lines


def test_a_node_waits_for_its_teardown_turn(tmp_path):
    """The DDS teardown is taken in turns by the processes of one host and domain
    (node_main.teardown_turn): while another process holds the turn, a stopped node runs
    on_exit and then waits; it destroys its node once the turn is free, and exits 0."""
    with node_script(tmp_path, "says.py", SAYS_TEARDOWN) as proc:
        assert proc.stdout.readline().strip() == "spinning"
        with teardown_turn() as had:
            assert had
            os.killpg(proc.pid, signal.SIGINT)
            while (line := proc.stdout.readline().strip()) == "spinning":
                pass
            assert line == "on_exit ran"
            held = _lines_for(proc, 1.0)  # well inside TEARDOWN_TURN_WAIT_S
            assert "destroying" not in held and proc.poll() is None, held
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert out.splitlines()[0] == "destroying", out


WANTS_TURN = "from khepera_common.node_main import teardown_turn\nwith teardown_turn(wait_s=0.3) as had: print(had)"


def _wants_turn(env=None):
    done = subprocess.run([sys.executable, "-c", WANTS_TURN], capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_the_turn_is_given_up_after_its_wait_and_the_teardown_goes_ahead(tmp_path):
    """A process that holds the turn and never lets go (one stalled in its own teardown)
    delays the others by the wait only; a lock file that can't be opened costs nothing."""
    with teardown_turn():
        assert _wants_turn() == "False"
    assert _wants_turn() == "True"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    (tmp_path / os.path.basename(teardown_turn_path())).mkdir()  # where the lock file should be
    assert _wants_turn(env) == "False"
