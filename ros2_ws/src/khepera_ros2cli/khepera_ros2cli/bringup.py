"""`ros2 run khepera_ros2cli bringup FILE.yaml [--only a,b] [--list]` (also `ros2 launch FILE.yaml`):
start a chosen set of the project's nodes, each as its own process with its parameters
from one YAML file; stop them together on Ctrl-C, SIGTERM or SIGHUP (a closed terminal):
SIGINT, then SIGTERM, then SIGKILL; when one of them ends, say which and how, and stop the
others. If the bring-up itself is killed (SIGKILL), each node gets SIGTERM from the kernel
(Linux's parent-death signal), so none is left running.

    # bringup.yaml
    nodes:
      sim:                              # a known label: package and executable filled in
        parameters: {world: arena, real_time_factor: 1.0}
      controller: {}
      recorder:
        enabled: false                  # listed, started only with --only recorder
        parameters: {output: out/bag}
      viewer:                           # any other label names its package and executable
        package: khepera_viz
        executable: foxglove
        namespace: /                    # optional; remappings: {from: to}; arguments: [...]

Exit codes: 0 stopped by Ctrl-C or every node finished cleanly, 1 a node failed,
2 a bad bring-up file or command line (nothing started).
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import threading
import time

import yaml

from khepera_common import parent_death

KNOWN = {  # label -> (package, executable)
    "sim": ("khepera_sim", "sim"),
    "driver": ("khepera_driver", "driver"),
    "emulator": ("khepera_sim", "serial_emulator"),
    "camera": ("khepera_driver", "camera"),
    "controller": ("anticipation", "controller"),
    "predictor": ("anticipation", "predictor"),
    "correction": ("anticipation", "correction"),
    "recorder": ("lbd_recorder", "record"),
    "replay": ("lbd_recorder", "replay"),
    "foxglove": ("khepera_viz", "foxglove"),
}
NODE_KEYS = {"package", "executable", "parameters", "enabled", "namespace", "remappings", "arguments"}
STOP_GRACE_S = 10.0  # SIGINT, then this long before SIGTERM, and again before SIGKILL
# What stops the bring-up and its nodes: Ctrl-C, `kill`, and a hang-up (terminal closed,
# SSH dropped; the nodes, in their own sessions, would not get it themselves).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
EXIT_BAD_FILE = 2


class BringupError(ValueError):
    """A bring-up file or choice that can't be used; the message names the file and the entry."""


def _executable_path(pkg, exe, where):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(pkg)
    except PackageNotFoundError:
        raise BringupError(f"{where}: package '{pkg}' is not installed (is the workspace built and sourced?)") from None
    path = os.path.join(prefix, "lib", pkg, exe)
    if not os.access(path, os.X_OK):
        libdir = os.path.join(prefix, "lib", pkg)
        have = sorted(os.listdir(libdir)) if os.path.isdir(libdir) else []
        raise BringupError(f"{where}: package '{pkg}' has no executable '{exe}' (it has: {', '.join(have) or 'none'})")
    return path


def load_bringup(path: str, only=None) -> list[dict]:
    """The entries to start, in file order: dicts with label, package, executable, path,
    parameters, namespace, remappings, arguments. Raises BringupError."""
    if not os.path.exists(path):
        raise BringupError(f"bring-up file {path}: no such file")
    if os.path.isdir(path):
        raise BringupError(f"bring-up file {path}: is a directory")
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise BringupError(f"bring-up file {path}: can't be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise BringupError(
            f"bring-up file {path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise BringupError(
            f"bring-up file {path}: not valid YAML"
            f"{f' at line {mark.line + 1}' if mark else ''}: {getattr(exc, 'problem', exc)}"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict) or not data["nodes"]:
        raise BringupError(f"bring-up file {path}: expected a top-level 'nodes:' mapping of label -> settings")
    unknown_top = set(data) - {"nodes"}
    if unknown_top:
        raise BringupError(f"bring-up file {path}: unknown key(s) {sorted(unknown_top)} (only 'nodes')")
    if only is not None:
        missing = [o for o in only if o not in data["nodes"]]
        if missing:
            raise BringupError(f"--only {','.join(only)}: {missing} not in {path} (it has: {', '.join(data['nodes'])})")
    entries = []
    for label, spec in data["nodes"].items():
        where = f"bring-up file {path}: nodes.{label}"
        spec = {} if spec is None else spec
        if not isinstance(spec, dict):
            raise BringupError(f"{where}: expected a mapping, got {spec!r}")
        bad = set(spec) - NODE_KEYS
        if bad:
            raise BringupError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(NODE_KEYS)}")
        enabled = spec.get("enabled", True)
        if not isinstance(enabled, bool):
            raise BringupError(f"{where}.enabled: expected true or false, got {enabled!r}")
        if (only is not None and label not in only) or (only is None and not enabled):
            continue
        pkg, exe = spec.get("package"), spec.get("executable")
        if (pkg is None or exe is None) and label not in KNOWN:
            raise BringupError(
                f"{where}: needs 'package' and 'executable' (labels known without them: {', '.join(KNOWN)})"
            )
        pkg = pkg or KNOWN[label][0]
        exe = exe or KNOWN[label][1]
        params = spec.get("parameters", {}) or {}
        if not isinstance(params, dict) or any(isinstance(v, dict) for v in params.values()):
            raise BringupError(f"{where}.parameters: expected a flat mapping of name -> value")
        empty = [name for name, value in params.items() if value is None]
        if empty:  # rcl would take `-p world:=null` as the string 'null'
            raise BringupError(f"{where}.parameters: {', '.join(empty)} has no value (give one, or leave it out)")
        remaps = spec.get("remappings", {}) or {}
        if not isinstance(remaps, dict):
            raise BringupError(f"{where}.remappings: expected a mapping of from -> to")
        args = spec.get("arguments", []) or []
        if not isinstance(args, list):
            raise BringupError(f"{where}.arguments: expected a list")
        entries.append(
            dict(
                label=label,
                package=pkg,
                executable=exe,
                path=_executable_path(pkg, exe, where),
                parameters=params,
                namespace=spec.get("namespace"),
                remappings=remaps,
                arguments=[str(a) for a in args],
            )
        )
    if not entries:
        raise BringupError(f"bring-up file {path}: no node is enabled (use --only LABEL,...)")
    return entries


def _yaml_value(value) -> str:
    """A parameter value as rcl parses `-p NAME:=VALUE` (YAML, one line)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=float("inf")).strip()
    return text[:-3].rstrip() if text.endswith("\n...") else text


def command_line(entry) -> list[str]:
    """The node's command line. Parameters go as `-p NAME:=VALUE`, which the node takes as
    given to it by name: one it does not know stops it (a params file's `/**` section would
    only warn, being meant for every node)."""
    argv = [entry["path"], *entry["arguments"], "--ros-args"]
    for name, value in entry["parameters"].items():
        argv += ["-p", f"{name}:={_yaml_value(value)}"]
    if entry["namespace"]:
        argv += ["-r", f"__ns:={entry['namespace']}"]
    for a, b in entry["remappings"].items():
        argv += ["-r", f"{a}:={b}"]
    return argv


class Bringup:
    def __init__(self, entries, out=sys.stdout):
        self.entries, self.out = entries, out
        self.procs = {}
        self._lock = threading.Lock()
        self._stop_requested = False
        self.stop_signal = None  # the signal that asked us to stop, if one did

    def _write(self, text):
        """Never raises: a closed terminal or pipe must not keep us from stopping the nodes."""
        with self._lock:
            try:
                self.out.write(text)
                self.out.flush()
            except (OSError, ValueError):
                pass

    def say(self, text):
        self._write(f"[bringup] {text}\n")

    def _pump(self, label, stream):
        for line in stream:
            self._write(f"[{label}] {line}")

    def start(self):
        """Start every entry through parent_death.py, which arms SIGTERM for when we die and
        then execs the node (same pid). The kernel sends it when the *thread* that forked the
        child ends, hence children are started from the main thread only."""
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError(
                "Bringup.start must run on the main thread: a child's parent-death signal "
                "fires when the thread that started it ends"
            )
        for e in self.entries:
            argv = [sys.executable, "-S", "-E", parent_death.__file__, *command_line(e)]
            env = dict(
                os.environ,
                PYTHONUNBUFFERED="1",
                RCUTILS_LOGGING_BUFFERED_STREAM="1",
                **{parent_death.LAUNCHER_ENV: str(os.getpid())},
            )
            # Own sessions: a Ctrl-C or a hang-up of our terminal reaches us only; we pass it on.
            p = subprocess.Popen(
                argv,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=env,
                errors="replace",
                start_new_session=True,
            )
            threading.Thread(target=self._pump, args=(e["label"], p.stdout), daemon=True).start()
            self.procs[e["label"]] = p
            self.say(f"started {e['label']} ({e['package']} {e['executable']}) [pid {p.pid}]")

    def wait_first_exit(self):
        """Block until a child ends or a stop is requested; (label, code) or None."""
        while not self._stop_requested:
            for label, p in self.procs.items():
                if p.poll() is not None:
                    return label, p.returncode
            time.sleep(0.1)
        return None

    def request_stop(self, signum=None, _frame=None):
        self.stop_signal = signum
        self._stop_requested = True

    def stop_reason(self) -> str:
        if self.stop_signal in (None, signal.SIGINT):
            return "Ctrl-C"
        return signal.Signals(self.stop_signal).name

    def stop_all(self):
        """SIGINT every running child, then SIGTERM, then SIGKILL after STOP_GRACE_S each."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [(lb, p) for lb, p in self.procs.items() if p.poll() is None]
            if not running:
                break
            for _lb, p in running:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + STOP_GRACE_S
            while time.monotonic() < deadline and any(p.poll() is None for _lb, p in running):
                time.sleep(0.05)
            if sig is not signal.SIGKILL and any(p.poll() is None for _lb, p in running):
                late = [lb for lb, p in running if p.poll() is None]
                self.say(
                    f"{', '.join(late)} still running {STOP_GRACE_S:g} s after "
                    f"{signal.Signals(sig).name}: sending the next signal"
                )
        return {lb: p.wait() for lb, p in self.procs.items()}


def _describe(code):
    if code is None:
        return "is still running"
    if code < 0:
        return f"was killed by {signal.Signals(-code).name}"
    return f"exited with code {code}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="bringup",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__,
    )
    ap.add_argument("file", help="bring-up YAML file")
    ap.add_argument("--only", help="comma-separated labels to start (default: every entry not enabled: false)")
    ap.add_argument("--list", action="store_true", help="print what would start, start nothing")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    only = [s for s in args.only.split(",") if s] if args.only else None
    try:
        entries = load_bringup(args.file, only)
    except BringupError as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE
    if args.list:
        for e in entries:
            print(f"{e['label']}: {shlex.join(command_line(e))}")
        return 0
    run = Bringup(entries)
    for sig in STOP_SIGNALS:
        signal.signal(sig, run.request_stop)
    try:
        run.start()
        first = run.wait_first_exit()
    except BaseException:
        run.stop_all()
        raise
    if first is None:
        run.say(f"stopping every node ({run.stop_reason()})")
    else:
        label, code = first
        run.say(f"{label} {_describe(code)}; stopping the others")
    codes = run.stop_all()
    time.sleep(0.1)  # let the output pumps print the last lines
    if first is None:
        run.say("all stopped: " + ", ".join(f"{lb} {_describe(c)}" for lb, c in codes.items()))
        return 0
    label, code = first
    return 0 if code == 0 and all(c in (0, -signal.SIGINT) for c in codes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
