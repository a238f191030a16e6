"""The one way every node of the project starts and stops (ros2/demos' talker on Jazzy):
spin in try, leave quietly on Ctrl-C or an external shutdown, always destroy the node and
shut rclpy down; a bad parameter (also a malformed `-p` value or `--params-file`) becomes a
one-line message and exit code 2; `--help` prints the node's parameters without starting it;
a node a launcher started ($KHEPERA_LAUNCHER_PID) gets SIGTERM when its parent dies
(parent_death.py)."""

from __future__ import annotations

import contextlib
import faulthandler
import fcntl
import os
import re
import signal
import sys
import tempfile
import threading
import time
from typing import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from . import node_params, parent_death
from .links import serve_links
from .node_params import EXIT_BAD_PARAMETER, HelpRequested, ParameterError, split_ros_args


def _params_tree(data, depth=0) -> bool:
    """rcl's params layout: node names (or /**), possibly under namespaces, each holding
    ros__parameters."""
    if not isinstance(data, dict) or not data or depth > 16:
        return False
    return all(isinstance(v, dict) and ("ros__parameters" in v or _params_tree(v, depth + 1)) for v in data.values())


def params_file_problem(ros_args) -> str | None:
    """A missing, unreadable or non-YAML --params-file, said in one line (rcl's own message
    for these ends in C source positions)."""
    import yaml

    for i, a in enumerate(ros_args):
        if a != "--params-file":
            continue
        if i + 1 >= len(ros_args):
            return "--params-file needs a file name"
        path = ros_args[i + 1]
        if os.path.isdir(path):
            return f"params file {path}: is a directory"
        if not os.path.exists(path):
            return f"params file {path}: no such file"
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except OSError as exc:
            return f"params file {path}: can't be read ({exc.strerror})"
        except UnicodeDecodeError as exc:
            return f"params file {path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            return f"params file {path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}"
        if not _params_tree(data):
            return (
                f"params file {path}: expected '<node name or /**>: {{ros__parameters: {{name: value}}}}' "
                f"at the top level"
            )
    return None


def param_override_problem(ros_args) -> str | None:
    """A `-p NAME:=VALUE` that rcl would refuse with a C-level error: no `:=`, or a VALUE
    that is not YAML (rcl parses it as YAML)."""
    import yaml

    for i, a in enumerate(ros_args):
        if a not in ("-p", "--param"):
            continue
        rule = ros_args[i + 1] if i + 1 < len(ros_args) else ""
        name, sep, value = rule.partition(":=")
        if not sep or not name:
            return f"'-p {rule}': expected -p NAME:=VALUE"
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            return (
                f"parameter '{name.split(':')[-1]}': value {value!r} is not valid YAML ({getattr(exc, 'problem', exc)})"
            )
        if isinstance(parsed, dict):
            return (
                f"parameter '{name.split(':')[-1]}': value {value!r} is a mapping; give a number, string, bool or list"
            )
    return None


def _rcl_message(exc) -> str:
    """rcl's init error without the C source positions."""
    text = str(exc).replace("failed to initialize rcl: ", "")
    text = re.sub(r",? at /[^,]*:\d+", "", text)
    return " ".join(text.split())


def _program(argv) -> str:
    exe = os.path.basename(argv[0]) if argv else "node"
    pkg = os.path.basename(os.path.dirname(os.path.abspath(argv[0]))) if argv else ""
    return f"ros2 run {pkg} {exe}" if pkg and pkg != "bin" else exe


def format_help(program: str, node_name: str, specs, doc: str | None = None, topics=()) -> str:
    lines = [f"usage: {program} [--help] [--ros-args -p NAME:=VALUE ... --params-file FILE]", ""]
    if doc:
        lines += [doc.strip(), ""]
    lines.append(f"Parameters of node '{node_name}' (units in the descriptions; * = fixed once started):")
    width = max((len(s.name) for s in specs), default=4)
    for spec in specs:
        default = spec.default
        shown = "[]" if isinstance(default, (list, tuple)) and not default else repr(default)
        shown = shown.replace("True", "true").replace("False", "false")
        lines.append(f"  {spec.name:<{width}} {'*' if spec.read_only else ' '} default {shown}")
        lines.append(f"  {'':<{width}}   {spec.description}")
    if topics:
        lines += ["", "Topics and services:"] + [f"  {t}" for t in topics]
    return "\n".join(lines)


def _print_help(factory, argv, topics) -> int:
    node_params.set_help_mode(True)
    rclpy.init(args=[argv[0] if argv else "node"])
    try:
        factory()
    except HelpRequested as h:
        module = sys.modules.get(getattr(factory, "__module__", ""), None)
        print(format_help(_program(argv), h.node_name, h.specs, getattr(module, "__doc__", None), topics))
        return 0
    finally:
        node_params.set_help_mode(False)
        rclpy.try_shutdown()
    print(f"{_program(argv)}: this node declares no parameters")
    return 0


EXECUTOR_ENV = "KHEPERA_EXECUTOR"
EXECUTORS = ("standard", "control")


def executor_choice(default: str) -> str:
    """ "standard" (rclpy's SingleThreadedExecutor) or "control" (khepera_common.
    control_executor); $KHEPERA_EXECUTOR overrides the node's default (to compare the two)."""
    choice = os.environ.get(EXECUTOR_ENV) or default
    if choice not in EXECUTORS:
        raise ParameterError(f"${EXECUTOR_ENV}={choice!r}: must be one of {', '.join(EXECUTORS)}")
    return choice


def make_executor(choice: str):
    """The executor named by executor_choice (after rclpy.init: it needs the context)."""
    if choice == "control":
        from .control_executor import ControlExecutor

        return ControlExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopOnSignal:
    """SIGINT and SIGTERM end a node's spin between two callbacks, in the main thread.

    rclpy's own handlers (SignalHandlerOptions.ALL) shut the context down from the signal
    while the executor may be inside take_message: now and then that killed a node at
    Ctrl-C with SIGSEGV, or with "RuntimeError: Unable to convert call argument" from
    take_message (about 1 stop in 20 of a node fed at 100 Hz). Here the signal only asks:
    Python's wake-up fd gets a byte the moment it arrives, a watcher thread triggers a
    guard condition (thread-safe in rcl) to wake the executor's wait, and the spin loop
    returns once the callback in progress is done; everything is then destroyed in order
    from the main thread (close())."""

    def __init__(self, node: Node):
        self.requested = False
        self._guard = node.create_guard_condition(self._ask)
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._old_fd = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        self._old = {s: signal.signal(s, self._on_signal) for s in STOP_SIGNALS}
        self._watcher = threading.Thread(target=self._watch, name="stop-on-signal", daemon=True)
        self._watcher.start()

    def _on_signal(self, signum, frame):
        self.requested = True

    def _ask(self):
        self.requested = True

    def _watch(self):
        while True:
            try:
                if not os.read(self._read, 64):
                    return  # close(): the write end is gone
            except OSError:
                return
            self._guard.trigger()

    def close(self):
        """Restore the handlers and stop the watcher before the node (and its guard) go."""
        signal.set_wakeup_fd(self._old_fd)
        for s, h in self._old.items():
            signal.signal(s, h)
        os.close(self._write)
        self._watcher.join(timeout=2.0)
        os.close(self._read)


def spin_until_stopped(node: Node, executor, stop: StopOnSignal):
    """rclpy.spin, until a stop signal or an external shutdown."""
    executor.add_node(node)
    try:
        while not stop.requested and executor.context.ok():
            executor.spin_once()
    finally:
        executor.remove_node(node)


# At exit, how long each publisher may wait for its matched subscribers to acknowledge what
# it sent: a node stopped by a signal right after publishing (a callback's answer, on_exit's
# last message) otherwise destroys its writer before the message is delivered, and under
# load the subscriber never gets it.
EXIT_ACK_TIMEOUT_S = 0.5


# A node's teardown after its last messages are acknowledged (destroying its DDS entities,
# shutting rclpy down, leaving the interpreter) takes well under a second. Now and then it
# stalls inside Fast DDS for good (why, and the turns that make it rare: teardown_turn),
# and a node would then never end after a Ctrl-C. After this long every thread's stack
# goes to stderr (a launcher relays it) and the process ends with exit code 1, from
# faulthandler's own thread, which needs no GIL: before a bring-up's SIGTERM (STOP_GRACE_S,
# 10 s; the turn's wait, TEARDOWN_TURN_WAIT_S, comes before it).
TEARDOWN_LIMIT_S = 5.0
EXIT_TEARDOWN_STALLED = 1  # faulthandler's exit code


def bound_teardown(limit_s: float = TEARDOWN_LIMIT_S) -> None:
    """From now on the process ends within limit_s: after that, every thread's stack to
    stderr and exit code EXIT_TEARDOWN_STALLED. Called where only the DDS teardown is left
    (run_node, the ros2 verbs' CliNode.close); what was printed is flushed first, as the
    exit skips Python's buffers. The one seen stalled (a `ros2 param list`, 58 min at 70 %
    of a core): rmw's destroy_participant spinning in Fast DDS's set_listener(nullptr)
    while a discovery callback (onWriterDiscovery) waited on a lock (Fast-DDS#6513)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say there
            pass
    faulthandler.dump_traceback_later(limit_s, exit=True)


# Why the teardown stalls, from gdb on one stalled process and Fast DDS 2.14.5's code:
# destroying a context's last node deletes its DDS participant, which first calls
# set_listener(nullptr) with no timeout. That spins (Fast-DDS#6513) until the discovery
# callbacks in flight have ended, and the stacks read as if it kept the lock each of them
# needs to end: a callback running at that instant (a peer's endpoint discovered or
# removed) makes the deletion spin for good (58 min, once). The callbacks come from peers
# that create or destroy entities, above all from the peers stopping at the same moment
# (a bring-up's Ctrl-C stops all its nodes at once, each removing some 30 endpoints). So
# the processes of one host and domain take turns for the teardown: one at a time deletes
# its entities and its participant while the others wait, before theirs, with no
# discovery to send. Eight nodes stopped together, over and over: 0.26 % of teardowns
# stalled without turns, 0.02 % with (bench/bench_teardown_turns.py).
TEARDOWN_TURN_WAIT_S = 3.0  # at most this long for the turn; then the teardown goes ahead
_TURN_POLL_S = 0.005


def teardown_turn_path() -> str:
    """The lock file the processes of this host and ROS domain take turns on."""
    return os.path.join(tempfile.gettempdir(), f"khepera_dds_teardown_{os.environ.get('ROS_DOMAIN_ID', '0')}.lock")


@contextlib.contextmanager
def teardown_turn(wait_s: float = TEARDOWN_TURN_WAIT_S):
    """Hold this host's and domain's teardown turn (an flock) for the body; yields True if
    the turn was had, False if it was not within wait_s (held by a process that stalls
    itself) or the lock file can't be opened: the body then runs all the same."""
    try:
        fd = os.open(teardown_turn_path(), os.O_RDONLY | os.O_CREAT, 0o644)
    except OSError:  # e.g. another user's file, not readable: go ahead without a turn
        yield False
        return
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                had = True
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    had = False
                    break
                time.sleep(_TURN_POLL_S)
        yield had
    finally:
        os.close(fd)  # releases the lock; so does the process's end, however it ends


def shutdown_in_turn(node: Node | None, bounded: bool = True) -> None:
    """Destroy node (if any) and shut rclpy down in this host's and domain's teardown turn
    (teardown_turn). bounded: from the turn on, the process ends within TEARDOWN_LIMIT_S
    (bound_teardown), armed till the interpreter ends unless the caller cancels it."""
    with teardown_turn():
        if bounded:
            bound_teardown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def wait_acked(publishers, timeout_s: float) -> None:
    """Wait until every matched reliable subscriber of each publisher has acknowledged its
    messages, at most timeout_s per publisher (best-effort ones return at once); a context
    already shut down ends the wait."""
    for pub in publishers:
        try:
            pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))
        except Exception:  # rclpy's errors once the context is gone: nothing more to deliver
            return


def run_node(
    factory: Callable[[], Node],
    label: str,
    args=None,
    on_exit: Callable[[Node], None] | None = None,
    config_errors=(ParameterError,),
    topics=(),
    executor: str = "standard",
) -> int:
    """Construct the node with factory(), spin it, and clean up; returns the exit code.

    on_exit(node) runs before destroy_node (e.g. a recorder closing its bag); then each
    publisher waits (EXIT_ACK_TIMEOUT_S) for its messages to be acknowledged. Exceptions
    of config_errors raised while constructing are reported as configuration errors.
    `--help` (before any --ros-args) prints the module docstring, the parameter table
    (default, description) and `topics` (lines) and exits 0 without starting the node.
    `executor`: "standard" (rclpy's) or "control" (one wait per message; the control path's
    nodes), overridden by $KHEPERA_EXECUTOR."""
    argv = list(sys.argv if args is None else args)
    user, ros = split_ros_args(argv)
    if "--help" in user or "-h" in user:
        return _print_help(factory, argv, topics)
    if not parent_death.arm_from_environment():  # started by a launcher that is gone already
        return parent_death.EXIT_LAUNCHER_GONE
    problem = params_file_problem(ros) or param_override_problem(ros)
    if problem:
        print(f"{label}: {problem}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    try:
        choice = executor_choice(executor)  # checked before rclpy.init: a bad choice starts nothing
    except ParameterError as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    node_params.set_command_line(argv)
    try:
        # no rclpy signal handlers: StopOnSignal ends the spin (why: its docstring)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy's RCLError: a -p value or params file rcl can't parse
        if type(exc).__name__ != "RCLError":
            raise
        print(f"{label}: {_rcl_message(exc)}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    node: Node | None = None
    stop: StopOnSignal | None = None
    spinner = None  # the executor object (`executor` names the choice)
    try:
        node = factory()
        serve_links(node)  # ~/links: what its endpoints matched (links.py; the main job waits on it)
        stop = StopOnSignal(node)
        spinner = make_executor(choice)
        spin_until_stopped(node, spinner, stop)
    except config_errors as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if stop is not None:
            stop.close()
        if spinner is not None:
            spinner.shutdown()
        if node is not None:
            if on_exit is not None:
                on_exit(node)  # the node's own work (a bag to close): not bounded
            wait_acked(list(node.publishers), EXIT_ACK_TIMEOUT_S)  # bounded by its own timeouts
        shutdown_in_turn(node)  # bounded from the turn on, till the interpreter ends
    return 0


def log_event(node: Node, level: str, text: str):
    """Log a core's (level, text) event at its severity: 'debug', 'info', 'warn', else error.
    One call site per severity, since rclpy refuses a second severity from one line."""
    log = node.get_logger()
    if level == "debug":
        log.debug(text)
    elif level == "info":
        log.info(text)
    elif level == "warn":
        log.warning(text)
    else:
        log.error(text)


class LogThrottle:
    """At most one line per `period_s` for each key (e.g. a topic), counting what it held back:
    a flood of bad commands (thousands a second) must not flood the log."""

    def __init__(self, period_s: float = 1.0, clock=None):
        import time

        self.period_s = period_s
        self._clock = clock or time.monotonic
        self._last: dict = {}
        self._held: dict = {}

    def __call__(self, key) -> int | None:
        """None: stay quiet; else the number of lines held back since the last one."""
        now = self._clock()
        if now - self._last.get(key, -float("inf")) < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now
        return self._held.pop(key, 0)
