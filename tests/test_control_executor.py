"""khepera_common.control_executor: the control path's executor does what rclpy's
SingleThreadedExecutor does for the entities our nodes use (messages over real DDS,
timers, cancelled timers, services across processes, guard conditions, Tasks, shutdown),
and refuses a callback that awaits with a clear error."""

import subprocess
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Int32

from khepera_common.control_executor import CallbackAwaited, ControlExecutor
from khepera_common.ros_msgs import STATE_QOS
from ros_harness import NodeProcess, Probe

WAIT = 20.0


@pytest.fixture
def ctx():
    c = Context()
    rclpy.init(context=c)
    yield c
    c.try_shutdown()


@pytest.fixture
def node_ex(ctx):
    """A node under a ControlExecutor in the test's own context; torn down after."""
    node = Node("under_test", context=ctx)
    ex = ControlExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()


def spin_until(executor, condition, timeout=WAIT):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "condition not reached"
        executor.spin_once(timeout_sec=0.05)


def test_messages_timers_and_guards(node_ex):
    """A relay node under the control executor answers every message a probe (the
    standard executor, another DDS participant) sends; a timer fires while a cancelled one
    never does, until reset; a guard condition's callback runs when triggered."""
    node, ex = node_ex
    pub = node.create_publisher(Int32, "/ce_test/out", STATE_QOS)
    node.create_subscription(Int32, "/ce_test/in", lambda m: pub.publish(Int32(data=2 * m.data)), STATE_QOS)
    ticks, parked, guarded = [], [], []
    node.create_timer(0.01, lambda: ticks.append(1))
    cancelled = node.create_timer(0.01, lambda: parked.append(1))
    cancelled.cancel()
    gc = node.create_guard_condition(lambda: guarded.append(1))
    probe = Probe("ce_probe")
    try:
        sub = probe.subscribe(Int32, "/ce_test/out", qos=STATE_QOS)
        out = probe.publisher(Int32, "/ce_test/in", qos=STATE_QOS)
        spin_until(ex, lambda: out.get_subscription_count() >= 1 and probe.node.count_publishers("/ce_test/out") >= 1)
        for k in range(1, 51):
            out.publish(Int32(data=k))
            spin_until(ex, lambda k=k: any(m.data == 2 * k for m in probe.messages(sub)))
        assert [m.data for m in probe.messages(sub)] == [2 * k for k in range(1, 51)]
        spin_until(ex, lambda: len(ticks) >= 10)
        assert parked == []
        cancelled.reset()
        spin_until(ex, lambda: len(parked) >= 1)
        threading.Timer(0.05, gc.trigger).start()
        spin_until(ex, lambda: guarded == [1])
    finally:
        probe.close()


def test_tasks_run_and_awaiting_callbacks_are_refused(node_ex):
    node, ex = node_ex
    done = []
    ex.create_task(lambda: done.append("task"))
    spin_until(ex, lambda: done == ["task"])

    future = rclpy.task.Future()

    async def waits(_msg):
        await future

    pub = node.create_publisher(Int32, "/ce_test/awaits", STATE_QOS)
    node.create_subscription(Int32, "/ce_test/awaits", waits, STATE_QOS)
    with pytest.raises(CallbackAwaited, match="runs callbacks synchronously"):
        end = time.monotonic() + WAIT
        while time.monotonic() < end:
            pub.publish(Int32(data=1))
            ex.spin_once(timeout_sec=0.05)


def test_shutdown_ends_spin(ctx, node_ex):
    _, ex = node_ex
    ended = []

    def spin():
        try:
            while ctx.ok():
                ex.spin_once()
        except ExternalShutdownException:
            pass
        ended.append(1)

    t = threading.Thread(target=spin, daemon=True)
    t.start()
    time.sleep(0.1)  # let it block in the wait (a wait forever)
    ctx.shutdown()
    t.join(WAIT)
    assert ended == [1]


def test_parameter_services_across_processes():
    """`ros2 param set/get` reach the correction node (control executor) and the change
    takes effect: its parameter services run under it."""
    with NodeProcess("anticipation", "correction", params={"a_s": 1.0}) as node:
        node.wait_for_log("correction a_s=1")
        run = lambda *a: subprocess.run(["ros2", "param", *a], capture_output=True, text=True, timeout=60)  # noqa: E731
        for _ in range(5):  # the CLI's own discovery may miss the node at first
            r = run("set", "/correction", "a_s", "0.25")
            if "Set parameter successful" in r.stdout:
                break
        assert "Set parameter successful" in r.stdout, r.stdout + r.stderr
        got = run("get", "/correction", "a_s")
        assert "0.25" in got.stdout, got.stdout + got.stderr
        bad = run("set", "/correction", "a_s", "-3.0")
        assert "must be in [0, 10], got -3.0" in bad.stderr, bad.stdout + bad.stderr


def test_bad_executor_choice_is_refused():
    r = subprocess.run(
        ["ros2", "run", "anticipation", "correction"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**__import__("os").environ, "KHEPERA_EXECUTOR": "events"},
    )
    assert r.returncode == 2
    assert "KHEPERA_EXECUTOR='events': must be one of standard, control" in r.stderr
