"""A hidden rclpy node for the command line, and waiting on the ROS graph (there is no
ros2 daemon here: each command discovers the graph itself)."""

from __future__ import annotations

import faulthandler
import os
import signal
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from khepera_common.node_main import shutdown_in_turn

DISCOVERY_MIN_S = 1.0  # what a fresh participant needs to hear its peers on loopback
DISCOVERY_STABLE_S = 0.5  # ... and the graph no longer changing for this long
DISCOVERY_MAX_S = 5.0  # discovery with these pip wheels sometimes stalls ~3 s

# Set when SIGTERM arrived while a CliNode was open. rclpy's own handler shuts the context
# down (whatever rclpy call runs next fails) and then calls this one.
_SIGTERM = threading.Event()


def terminated() -> bool:
    """True once SIGTERM has ended a command's ROS context (the command then ends quietly)."""
    return _SIGTERM.is_set()


class CliNode:
    """rclpy initialised, one hidden node (leading underscore: `node list` leaves it out).

    A context manager: `with CliNode(name) as cli:` closes it (node, executor, rclpy's
    context) however the block ends, an exception or a Ctrl-C included, which then go on
    as they came; a verb that ends quietly on Ctrl-C adds `contextlib.suppress(KeyboardInterrupt)`
    inside it, so the node still closes after the interrupt is swallowed."""

    def __init__(self, name="ros2cli"):
        signal.signal(signal.SIGTERM, lambda _sig, _frame: _SIGTERM.set())  # before rclpy chains to it
        # SIGTERM waits until node and executor exist: half-built, they fail with tracebacks.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        try:
            rclpy.init(args=["ros2"])
            self.node = rclpy.create_node(f"_{name}_{os.getpid()}", start_parameter_services=False)
            self.executor = SingleThreadedExecutor()
            self.executor.add_node(self.node)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})

    def spin_once(self, timeout=0.05):
        """One executor turn. SIGTERM shuts the context down from rclpy's signal handler; a
        turn that starts just then fails with an RCLError instead of rclpy's
        ExternalShutdownException, so both end as the latter (the command ends quietly)."""
        try:
            self.executor.spin_once(timeout_sec=timeout)
        except RuntimeError:
            if not self.node.context.ok():
                raise ExternalShutdownException from None
            raise

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(min(0.05, max(0.0, end - time.monotonic())))

    def wait_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.spin_once(0.05)
        return bool(predicate())

    def settle(
        self, snapshot, minimum=DISCOVERY_MIN_S, stable=DISCOVERY_STABLE_S, maximum=DISCOVERY_MAX_S, spin_time=None
    ):
        """Spin until snapshot() stops changing (at least `minimum`, at most `maximum` s);
        `spin_time` (ros2cli's --spin-time) instead spins exactly that long."""
        if spin_time is not None:
            self.spin_for(spin_time)
            return snapshot()
        start = time.monotonic()
        last, since = snapshot(), time.monotonic()
        while time.monotonic() - start < maximum:
            self.spin_once(0.05)
            now = snapshot()
            if now != last:
                last, since = now, time.monotonic()
            elif (
                time.monotonic() - start >= minimum and time.monotonic() - since >= stable and self.nodes()
            ):  # an empty graph is more often a slow discovery than the truth
                break
        return last

    # --- the graph -------------------------------------------------------------------------
    def topics(self, include_hidden=False):
        return sorted((n, t) for n, t in self.node.get_topic_names_and_types() if include_hidden or not _hidden(n))

    def services(self, include_hidden=False):
        return sorted((n, t) for n, t in self.node.get_service_names_and_types() if include_hidden or not _hidden(n))

    def nodes(self, include_hidden=False):
        names = []
        for name, ns in self.node.get_node_names_and_namespaces():
            if not include_hidden and name.startswith("_"):
                continue
            names.append(("/" if ns == "/" else ns + "/") + name)
        return sorted(set(names))

    def wait_for_node(self, full_name, timeout=DISCOVERY_MAX_S):
        return self.wait_until(lambda: full_name in self.nodes(include_hidden=True), timeout)

    def topic_types(self, topic):
        return dict(self.node.get_topic_names_and_types()).get(topic, [])

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False  # an exception of the block goes on to the caller

    def close(self):
        """Safe after SIGTERM too (the context is already shut down then). Bounded: a DDS
        teardown that deadlocks ends the command after node_main.TEARDOWN_LIMIT_S with its
        threads' stacks and exit code 1, instead of spinning on (node_main.bound_teardown);
        taken in turn with the other processes of this host and domain (node_main.teardown_turn)."""
        self.executor.remove_node(self.node)
        try:
            shutdown_in_turn(self.node)
        finally:
            faulthandler.cancel_dump_traceback_later()  # the verb may go on (printing, a second node)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # with no context, SIGTERM ends the process


def _hidden(name: str) -> bool:
    """ros2cli hides names with a part starting with '_' (e.g. this command's own node)."""
    return any(part.startswith("_") for part in name.split("/"))


def split_node_name(full_name: str) -> tuple[str, str]:
    """'/ns/name' -> ('name', '/ns'); '/name' -> ('name', '/')."""
    full_name = "/" + full_name.lstrip("/")
    ns, _, name = full_name.rpartition("/")
    return name, ns or "/"
