"""Helpers for tests that talk real DDS to nodes in separate processes.

    with NodeProcess("khepera_sim", "sim", params={"real_time_factor": 0.0}) as sim:
        probe = Probe()                   # an rclpy node in the test process
        sub = probe.subscribe(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
        probe.wait_for_publishers(sub)    # matched endpoints, never a fixed sleep
        msg = probe.wait_for(sub, lambda m: ..., timeout=20)

Processes are started with `ros2 run` exactly as a user would, so the ament index, the
console scripts and `--ros-args` handling are exercised too.
"""

from __future__ import annotations

import collections
import concurrent.futures
import os
import queue
import signal
import subprocess
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from khepera_common.ros_msgs import COMMAND_QOS, SENSOR_QOS  # noqa: F401  (re-exported for the tests)

DEFAULT_TIMEOUT = 30.0


def _param_args(params: dict) -> list[str]:
    args = []
    for name, value in (params or {}).items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, (list, tuple)):
            text = "[" + ",".join(repr(v) if isinstance(v, str) else str(v) for v in value) + "]"
        else:
            text = str(value)
        args += ["-p", f"{name}:={text}"]
    return args


class NodeProcess:
    """A node started with `ros2 run PKG EXE --ros-args ...`; stopped with SIGINT on exit."""

    def __init__(
        self, package: str, executable: str, params: dict | None = None, ros_args=(), args=(), env: dict | None = None
    ):
        self.cmd = ["ros2", "run", package, executable, *args, "--ros-args", *_param_args(params), *ros_args]
        self.env = dict(os.environ, **(env or {}))
        self.proc = None
        self.output = collections.deque(maxlen=2000)
        self._reader = None

    def start(self):
        self.proc = subprocess.Popen(
            self.cmd, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self):
        for line in self.proc.stdout:
            self.output.append(line.rstrip("\n"))

    @property
    def log(self) -> str:
        return "\n".join(self.output)

    def wait_for_log(self, text: str, timeout=DEFAULT_TIMEOUT) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.output):
                if text in line:
                    return line
            if self.proc.poll() is not None and not any(text in ln for ln in self.output):
                break
            time.sleep(0.05)
        raise AssertionError(f"'{text}' never appeared in the output of {' '.join(self.cmd)}:\n{self.log}")

    def stop(self, sig=signal.SIGINT, timeout=15.0) -> int:
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        if self._reader:
            self._reader.join(2)
        return self.proc.returncode

    def wait_exit(self, timeout=DEFAULT_TIMEOUT) -> int:
        rc = self.proc.wait(timeout)
        if self._reader:
            self._reader.join(2)
        return rc

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


class Probe:
    """An rclpy node in the test process, spun by a background executor thread.

    Its entities are created and destroyed on that thread, between two waits: rclpy can't
    add or remove a node's subscriptions, publishers, clients or timers while another
    thread waits on them (a segfault, now and then: ros2/rclpy#255, #663), and a pytest
    worker once died that way in native code with no Python frame."""

    _count = 0

    def __init__(self, name: str = "test_probe"):
        if not rclpy.ok():
            rclpy.init()
        Probe._count += 1
        self.node = Node(f"{name}_{os.getpid()}_{Probe._count}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._inbox = {}
        self._stop = False
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = self.node.create_guard_condition(lambda: None)  # cuts a wait short
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)
            while not self._calls.empty():
                fn, done = self._calls.get()
                try:
                    done.set_result(fn())
                except BaseException as exc:  # handed to the caller, who raises it
                    done.set_exception(exc)

    def on_spinner(self, fn, timeout=DEFAULT_TIMEOUT):
        """fn() run on the spinning thread between two waits; its result (or exception)."""
        if threading.current_thread() is self._thread:  # from a callback: already there
            return fn()
        done: concurrent.futures.Future = concurrent.futures.Future()
        self._calls.put((fn, done))
        self._wake.trigger()
        return done.result(timeout)

    def subscribe(self, msg_type, topic, qos=SENSOR_QOS, keep=10000):
        box = collections.deque(maxlen=keep)

        def cb(msg):
            with self._lock:
                box.append(msg)

        sub = self.on_spinner(lambda: self.node.create_subscription(msg_type, topic, cb, qos))
        self._inbox[sub] = box
        return sub

    def messages(self, sub) -> list:
        with self._lock:
            return list(self._inbox[sub])

    def clear(self, sub):
        with self._lock:
            self._inbox[sub].clear()

    def publisher(self, msg_type, topic, qos=COMMAND_QOS):
        return self.on_spinner(lambda: self.node.create_publisher(msg_type, topic, qos))

    def create_timer(self, period_s, callback):
        return self.on_spinner(lambda: self.node.create_timer(period_s, callback))

    def destroy_timer(self, timer):
        return self.on_spinner(lambda: self.node.destroy_timer(timer))

    def wait_until(self, predicate, timeout=DEFAULT_TIMEOUT, what="condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_for_publishers(self, sub, count=1, timeout=DEFAULT_TIMEOUT):
        self.wait_until(lambda: sub.get_publisher_count() >= count, timeout, f"a publisher on {sub.topic_name}")

    def wait_for_subscribers(self, pub, count=1, timeout=DEFAULT_TIMEOUT):
        self.wait_until(lambda: pub.get_subscription_count() >= count, timeout, f"a subscriber on {pub.topic_name}")

    def wait_for(self, sub, predicate=lambda m: True, timeout=DEFAULT_TIMEOUT):
        """First message (oldest first) that satisfies predicate, from those received so far or later."""
        found = []

        def check():
            for m in self.messages(sub):
                if predicate(m):
                    found.append(m)
                    return True
            return False

        self.wait_until(check, timeout, f"a matching message on {sub.topic_name}")
        return found[0]

    def call(self, srv_type, name, request=None, timeout=DEFAULT_TIMEOUT):
        client = self.on_spinner(lambda: self.node.create_client(srv_type, name))
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f"service {name} never appeared")
            future = client.call_async(request if request is not None else srv_type.Request())
            self.wait_until(future.done, timeout, f"the reply of {name}")
            return future.result()
        finally:
            self.on_spinner(lambda: self.node.destroy_client(client))

    def close(self):
        self._stop = True
        self._wake.trigger()
        self._thread.join(30)
        if self._thread.is_alive():  # destroying the node under a running wait would crash
            raise RuntimeError("the probe's spin thread did not stop within 30 s")
        self.executor.remove_node(self.node)
        self.node.destroy_node()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
