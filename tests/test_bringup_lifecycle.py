"""Nodes never outlive the bring-up that started them: a hang-up (closed terminal, dropped
SSH) stops them as Ctrl-C does, and a SIGKILL of the launcher reaches every node through
the kernel's parent-death signal. Real `ros2 launch` processes, real signals."""

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from test_cli_bringup import Run

import khepera_common.parent_death as parent_death

BRINGUP = """
nodes:
  sim:
    parameters: {world: arena, camera_enabled: false, top_view_rate_hz: 0.0, real_time_factor: 1.0}
  controller:
    parameters: {base_speed: 5.0}
"""
GONE_WITHIN_S = 2.0  # what the bring-up promises after a SIGKILL
POLL_BOUND_S = 20.0  # how long the test looks before it gives up


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def seconds_until_gone(pids, bound=POLL_BOUND_S) -> float:
    t0 = time.monotonic()
    while any(alive(p) for p in pids) and time.monotonic() - t0 < bound:
        time.sleep(0.02)
    return time.monotonic() - t0


def node_pids(run: Run) -> dict:
    """label -> pid, from the '[bringup] started LABEL (...) [pid N]' lines."""
    found = {}
    for line in run.lines:
        m = re.match(r"\[bringup\] started (\w+) .*\[pid (\d+)\]", line)
        if m:
            found[m.group(1)] = int(m.group(2))
    return found


@pytest.fixture
def launched(tmp_path):
    f = tmp_path / "bringup.yaml"
    f.write_text(BRINGUP)
    run = Run("launch", str(f))
    try:
        run.wait_for("simulating 1 robot")
        run.wait_for("[controller] ")
        pids = node_pids(run)
        assert set(pids) == {"sim", "controller"}, run.text
        yield run, pids
    finally:
        for pid in [run.p.pid, *node_pids(run).values()]:  # whatever a failed test left, by pid
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        run.p.wait(10)


def test_sigkill_of_the_launcher_leaves_no_node_alive_within_2_s(launched):
    run, pids = launched
    assert all(alive(p) for p in pids.values())
    os.kill(run.p.pid, signal.SIGKILL)  # the launcher only: the nodes are in their own sessions
    run.p.wait(10)
    waited = seconds_until_gone(pids.values())
    left = [label for label, p in pids.items() if alive(p)]
    assert not left, f"{left} still running {waited:.1f} s after the launcher was killed"
    assert waited <= GONE_WITHIN_S, f"the nodes took {waited:.2f} s to end"


def test_sighup_stops_every_node_as_ctrl_c_does(launched):
    run, pids = launched
    os.kill(run.p.pid, signal.SIGHUP)  # what closing its terminal sends
    assert run.finish() == 0, run.text
    assert "[bringup] stopping every node (SIGHUP)" in run.text
    assert "[bringup] all stopped: sim exited with code 0, controller exited with code 0" in run.text
    assert not any(alive(p) for p in pids.values())


def test_an_unknown_parameter_in_a_bringup_file_still_stops_the_node(tmp_path):
    # The bring-up hands parameters to the node by name, so a typo is an error, not a warning.
    f = tmp_path / "bringup.yaml"
    f.write_text("nodes:\n  sim:\n    parameters: {world: arena, sped_limit: 5.0}\n")
    run = Run("launch", str(f))
    try:
        code = run.finish(timeout=90)
    finally:
        if run.p.poll() is None:
            os.kill(run.p.pid, signal.SIGINT)  # it stops its nodes
            run.p.wait(30)
    assert code == 1, run.text
    assert "[sim] khepera_sim: unknown parameter(s) ['sped_limit']" in run.text


def test_a_parameter_without_a_value_in_a_bringup_file_is_one_line_and_starts_nothing(tmp_path):
    f = tmp_path / "bringup.yaml"
    f.write_text("nodes:\n  sim:\n    parameters: {world: , camera_enabled: false}\n")
    r = subprocess.run(["ros2", "launch", str(f)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "[bringup] started" not in r.stdout, r.stdout + r.stderr
    assert r.stderr.strip().splitlines() == [
        f"bringup: bring-up file {f}: nodes.sim.parameters: world has no value (give one, or leave it out)"
    ]


# --- the stand-in that arms the signal, and nodes that arm themselves --------------------------------
def test_the_stand_in_does_not_start_a_node_whose_launcher_is_already_gone(tmp_path):
    marker = tmp_path / "ran"
    env = dict(os.environ, **{parent_death.LAUNCHER_ENV: str(os.getpid() + 1_000_000)})  # not our parent
    r = subprocess.run(
        [sys.executable, "-S", "-E", parent_death.__file__, "/bin/touch", str(marker)], env=env, timeout=30
    )
    assert r.returncode == parent_death.EXIT_LAUNCHER_GONE and not marker.exists()
    env[parent_death.LAUNCHER_ENV] = str(os.getpid())
    r = subprocess.run(
        [sys.executable, "-S", "-E", parent_death.__file__, "/bin/touch", str(marker)], env=env, timeout=30
    )
    assert r.returncode == 0 and marker.exists()


def test_a_node_behind_a_forking_wrapper_dies_with_the_wrapper():
    # `sh -c 'ros2 run ...; true'` forks the node instead of exec'ing it: the node's own
    # start-up arms the signal (the launcher's stand-in only reaches the wrapper).
    env = dict(os.environ, **{parent_death.LAUNCHER_ENV: str(os.getpid())})
    wrapper = subprocess.Popen(
        [
            "sh",
            "-c",
            "ros2 run khepera_sim sim --ros-args -p world:=arena "
            "-p camera_enabled:=false -p top_view_rate_hz:=0.0; true",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    node = None
    try:
        for line in wrapper.stdout:
            if "simulating 1 robot" in line:
                break
        with open(f"/proc/{wrapper.pid}/task/{wrapper.pid}/children") as f:
            children = f.read().split()
        assert len(children) == 1
        node = int(children[0])
        os.kill(wrapper.pid, signal.SIGKILL)
        wrapper.wait(10)
        waited = seconds_until_gone([node])
        assert not alive(node), f"the node still runs {waited:.1f} s after its wrapper was killed"
    finally:
        for pid in (wrapper.pid, node):
            if pid is not None and alive(pid):
                os.kill(pid, signal.SIGKILL)
        wrapper.wait(10)
