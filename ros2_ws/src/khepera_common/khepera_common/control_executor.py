"""A single-threaded executor for the nodes on the control path (controller, predictor,
correction): one wait per message, the callback run straight from the wait set.

Why: rclpy 7.1's SingleThreadedExecutor gathers every entity of the node into a new wait
set before each wait, wraps each callback in a Task, and triggers its own guard condition
after each take, so every message costs two full waits. `python bench/bench_executor.py`
(a relay node, 400 proximity messages, 2-core machine): 1.33 ms of the relay's CPU per
message under rclpy's executor, 0.85 ms under this one (0.64x; the rest is Fast DDS's
publish and take). On the control path three such nodes share two cores within a few
hundred microseconds of each other, so that CPU is latency
(`python bench/bench_pipeline_latency.py` compares both executors in one run).
rclpy's own EventsExecutor (rclpy.experimental) would do this in C++, but in these wheels
it spins a core at 100 % and answers nothing, so this is written by hand.

Kept from the base executor (its own take functions are reused, so messages, timers,
services, clients, guard conditions and waitables (the QoS event handlers) are handled as
rclpy handles them): `ros2 param` works (parameter services), a cancelled timer does not
fire, Ctrl-C and `rclpy.shutdown()` end `spin`. Different: callbacks run one at a time in
the spinning thread in the order subscriptions, timers, services, clients, guards (callback
groups change nothing: the base single-threaded executor also runs one at a time); a
callback must not `await` (coroutine callbacks that finish without awaiting are fine), and
Tasks (`create_task`, a future's done-callbacks) are run by the base executor's own spin
step whenever any is pending.
"""

from __future__ import annotations

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities


# Per entity kind, in the order their callbacks run: the _Entities list, the WaitSet adder,
# the kind get_ready_entities names, and the base executor's take function.
_KINDS = (
    ("subs", "add_subscription", "subscription", "_take_subscription"),
    ("timers", "add_timer", "timer", "_take_timer"),
    ("services", "add_service", "service", "_take_service"),
    ("clients", "add_client", "client", "_take_client"),
    ("guards", "add_guard_condition", "guard_condition", "_take_guard_condition"),
)


class CallbackAwaited(RuntimeError):
    """A callback awaited something; the control executor runs callbacks synchronously."""


def _run(make_coroutine) -> None:
    """Run one of the base executor's `_execute` coroutines to its end, synchronously."""
    if make_coroutine is None:
        return
    coroutine = make_coroutine()
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()
    raise CallbackAwaited(
        "a callback awaited a future; the control executor (khepera_common.control_executor) "
        "runs callbacks synchronously: use the standard executor for this node"
    )


class _Entities:
    """The node's entities and a wait set sized for them, gathered once per change."""

    def __init__(self, executor: "ControlExecutor"):
        nodes = executor.get_nodes()
        self.key = ControlExecutor._key(nodes)
        self.subs = [s for n in nodes for s in n.subscriptions]
        self.timers = [t for n in nodes for t in n.timers]
        self.clients = [c for n in nodes for c in n.clients]
        self.services = [s for n in nodes for s in n.services]
        self.guards = [g for n in nodes for g in n.guards]
        self.waitables = [w for n in nodes for w in n.waitables]
        self.own_guards = [executor._guard, executor._sigint_gc]
        count = NumberOfEntities(
            len(self.subs),
            len(self.guards) + len(self.own_guards),
            len(self.timers),
            len(self.clients),
            len(self.services),
        )
        for w in self.waitables:
            count += w.get_num_entities()
        self.wait_set = _rclpy.WaitSet(
            count.num_subscriptions,
            count.num_guard_conditions,
            count.num_timers,
            count.num_clients,
            count.num_services,
            count.num_events,
            executor.context.handle,
        )


class ControlExecutor(SingleThreadedExecutor):
    """Drop-in for rclpy's SingleThreadedExecutor (spin, spin_once, add_node) with one wait
    per ready entity batch; see the module docstring for what differs."""

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._entities: _Entities | None = None

    @staticmethod
    def _key(nodes) -> tuple:
        # The entities themselves, not counts or ids: a destroyed entity replaced by a new
        # one must rebuild (holding them here also keeps an id from being reused).
        return tuple(
            (
                n,
                tuple(n._subscriptions),
                tuple(n._timers),
                tuple(n._clients),
                tuple(n._services),
                tuple(n._guards),
                tuple(n.waitables),
            )
            for n in nodes
        )

    def _current(self) -> _Entities:
        e = self._entities
        if e is None or e.key != self._key(self.get_nodes()):
            e = self._entities = _Entities(self)
        return e

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False) -> None:
        with self._tasks_lock:  # finished Tasks leave the list here (the base's generator drops them too)
            if self._tasks:
                self._tasks = [t for t in self._tasks if not (t[0].done() or t[0].cancelled())]
            pending = bool(self._tasks)
        if pending or self._is_shutdown:
            return super()._spin_once_impl(timeout_sec, wait_condition)
        e = self._current()
        ws = e.wait_set
        ws.clear_entities()
        for attr, add, _, _ in _KINDS:
            adder = getattr(ws, add)
            for entity in getattr(e, attr):
                adder(entity.handle)
        for g in e.own_guards:
            ws.add_guard_condition(g.handle)
        for w in e.waitables:
            w.add_to_wait_set(ws)
        with self._context.handle:  # type: ignore[union-attr]  # a context that is ok() has its handle
            ws.wait(timeout_sec_to_nsec(timeout_sec))
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException
        self._dispatch(e, ws)

    def _dispatch(self, e: _Entities, ws) -> None:
        for w in e.waitables:
            if w.is_ready(ws):
                _run(self._take_waitable(w))
        for attr, _, kind, take in _KINDS:
            ready = ws.get_ready_entities(kind)
            if not ready:
                continue
            take_fn = getattr(self, take)
            for entity in getattr(e, attr):
                # is_timer_ready: rcl reports a cancelled timer's slot too (the base checks it)
                if entity.handle.pointer in ready and (kind != "timer" or entity.handle.is_timer_ready()):
                    _run(take_fn(entity))
