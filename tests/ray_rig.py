"""A real multi-node Ray cluster on loopback for the Ray backend tests: a head and worker nodes
started with `ray start`, each node with its own temp dir, a token of its own (Ray's token
authentication) and free ports, and a finaliser that ends exactly the processes of these nodes
(by pid: the processes naming the node's temp dir and their descendants), never `ray stop`,
which would end every Ray on the machine.

Ray maps --node-ip-address=127.0.0.1 to the machine's outward address; 127.0.0.2 (also
loopback on Linux) keeps the cluster on the loopback interface.
"""

from __future__ import annotations

import json
import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
NODE_IP = "127.0.0.2"
# Generous: the machine is shared, `ray start` takes seconds even when idle.
START_TIMEOUT_S = 120.0
# Fast failure detection so that a killed node's tasks are re-run within seconds (Ray's defaults
# take ~30 s); documented Ray system settings read from the environment by every Ray process.
FAST_FAILURE_ENV = {
    "RAY_health_check_period_ms": "500",
    "RAY_health_check_timeout_ms": "1000",
    "RAY_health_check_failure_threshold": "3",
    "RAY_health_check_initial_delay_ms": "0",
}


def free_port(host: str = NODE_IP) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def python_path() -> str:
    """The source packages and tests/ for processes started here (as conftest does in-process)."""
    parts = [str(ROOT / "tests")]
    parts += [str(p) for p in sorted(SRC.iterdir()) if (p / "setup.py").exists()]
    if os.environ.get("PYTHONPATH"):
        parts.append(os.environ["PYTHONPATH"])
    return os.pathsep.join(parts)


def ray_executable() -> str:
    exe = pathlib.Path(sys.executable).with_name("ray")
    if not exe.exists():
        raise RuntimeError(
            f"`ray` not found next to {sys.executable}: install requirements-test.txt (bash scripts/setup.sh --test)"
        )
    return str(exe)


def _children() -> dict:
    kids = {}
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        # pid (comm) state ppid ...: comm may hold spaces/parentheses, split after the last ')'.
        fields = text[text.rindex(")") + 2 :].split()
        kids.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    return kids


def _cmdline(pid: int) -> str:
    try:
        return pathlib.Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def node_pids(temp_dir: str) -> set:
    """Processes of one Ray node: those naming its temp dir (gcs_server, raylet, monitors) and
    all their descendants (workers, agents)."""
    roots = [
        int(p.name)
        for p in pathlib.Path("/proc").glob("[0-9]*")
        if temp_dir in _cmdline(int(p.name)) and int(p.name) != os.getpid()
    ]
    kids = _children()
    found, todo = set(), list(roots)
    while todo:
        pid = todo.pop()
        if pid not in found:
            found.add(pid)
            todo.extend(kids.get(pid, []))
    return found


def kill_pids(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def alive(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


class RayCluster:
    """Head + workers started with `ray start`. Use as a context manager (always cleaned up)."""

    def __init__(self, n_workers: int = 2, cpus_per_node: int = 1, extra_env=None):
        self.base = tempfile.mkdtemp(prefix="kray")  # short: Ray's unix socket paths are long
        self.token_path = os.path.join(self.base, "token")
        with open(self.token_path, "w") as f:
            f.write(secrets.token_hex(32))
        self.marker_dir = os.path.join(self.base, "markers")
        os.makedirs(os.path.join(self.marker_dir, "started"))
        self.port = free_port()
        self.address = f"{NODE_IP}:{self.port}"
        self.n_workers = n_workers
        self.cpus_per_node = cpus_per_node
        self.extra_env = dict(extra_env or {})
        self.nodes = {}  # tag -> temp dir

    def env(self, tag: str = "") -> dict:
        env = dict(os.environ)
        env.update(FAST_FAILURE_ENV)
        env.update(
            {
                "RAY_AUTH_TOKEN_PATH": self.token_path,
                "RAY_USAGE_STATS_ENABLED": "0",
                "PYTHONPATH": python_path(),
                "KH_RAY_TEST_DIR": self.marker_dir,
                "KH_RAY_TEST_NODE": tag,
                "PYTHONUNBUFFERED": "1",
            }
        )
        env.update(self.extra_env)
        return env

    def _start_node(self, tag: str, head: bool) -> subprocess.Popen:
        temp_dir = os.path.join(self.base, tag)
        os.makedirs(temp_dir)
        self.nodes[tag] = temp_dir
        cmd = [
            ray_executable(),
            "start",
            f"--node-ip-address={NODE_IP}",
            f"--num-cpus={self.cpus_per_node}",
            f"--temp-dir={temp_dir}",
            "--disable-usage-stats",
            "--object-store-memory=100000000",
            "--dashboard-agent-listen-port=0",
            "--include-log-monitor=false",
        ]
        if head:
            cmd += ["--head", f"--port={self.port}", "--include-dashboard=false", f"--dashboard-port={free_port()}"]
        else:
            cmd += [f"--address={self.address}"]
        log = open(os.path.join(self.base, f"{tag}.start.log"), "w")
        return subprocess.Popen(cmd, env=self.env(tag), stdout=log, stderr=subprocess.STDOUT, cwd=self.base)

    def _wait_started(self, procs) -> None:
        for tag, proc in procs:
            try:
                rc = proc.wait(timeout=START_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = "timeout"
            if rc != 0:
                log = pathlib.Path(self.base, f"{tag}.start.log").read_text()[-3000:]
                raise RuntimeError(f"`ray start` for node {tag} failed ({rc}):\n{log}")

    def start(self) -> "RayCluster":
        self._wait_started([("head", self._start_node("head", True))])
        # Workers join in parallel (each `ray start` is seconds of Python start-up).
        self._wait_started([(f"w{i}", self._start_node(f"w{i}", False)) for i in range(1, self.n_workers + 1)])
        return self

    def kill_node(self, tag: str) -> set:
        """SIGKILL every process of one node (raylet, its workers and agents)."""
        pids = node_pids(self.nodes[tag])
        kill_pids(pids)
        return pids

    def stop(self) -> None:
        # Workers first, then the head; twice, in case a raylet spawned a worker meanwhile.
        killed = set()
        for _ in range(2):
            for tag in sorted(self.nodes, key=lambda t: t == "head"):
                pids = node_pids(self.nodes[tag])
                kill_pids(pids)
                killed |= pids
        deadline = time.monotonic() + 30
        while any(alive(p) for p in killed) and time.monotonic() < deadline:
            time.sleep(0.05)
        shutil.rmtree(self.base, ignore_errors=True)

    def __enter__(self):
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc):
        self.stop()
        return False

    # --- markers the run functions leave (tests/ray_fns.py) ---------------------------------
    def started(self):
        """[(run_index, node_tag, pid)] of every run started on this cluster so far."""
        out = []
        for p in pathlib.Path(self.marker_dir, "started").iterdir():
            index, tag, pid = p.name.split(".")
            out.append((int(index), tag, int(pid)))
        return out

    def clear_markers(self) -> None:
        for p in pathlib.Path(self.marker_dir, "started").iterdir():
            p.unlink()
        self.control()

    def control(self, gate_nodes: int = 0, hold: str = None) -> None:
        """Runs wait until runs have started on `gate_nodes` nodes; runs on node `hold` then
        wait until the control changes (or their node is killed). See tests/ray_fns.py."""
        path = pathlib.Path(self.marker_dir, "control")
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"gate_nodes": gate_nodes, "hold": hold}))
        tmp.replace(path)  # atomic: a run never reads half a file
