"""The bring-up: chosen nodes from one YAML file as separate processes, stopped together on
Ctrl-C, a clear end when one of them dies, one-line errors for a bad file."""

import os
import queue
import signal
import subprocess
import threading
import time

import pytest

BRINGUP = """
nodes:
  sim:
    parameters: {world: arena, camera_enabled: false, real_time_factor: 1.0, speed_limit: %s}
  controller:
    parameters: {base_speed: 5.0}
  recorder:
    enabled: false
    parameters: {output: never_started}
"""


class Run:
    def __init__(self, *args):
        self.p = subprocess.Popen(
            ["ros2", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        self.lines = []
        self._q = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.p.stdout:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def _drain(self, timeout):
        try:
            line = self._q.get(timeout=timeout)
        except queue.Empty:
            return True
        if line is None:
            return False
        self.lines.append(line)
        return True

    def wait_for(self, text, timeout=60):
        deadline = time.monotonic() + timeout
        while not any(text in ln for ln in self.lines):
            if time.monotonic() > deadline or not self._drain(0.1):
                raise AssertionError(f"{text!r} never came:\n" + "\n".join(self.lines))

    def finish(self, timeout=40):
        rc = self.p.wait(timeout)
        self._reader.join(5)
        while self._drain(0):
            if self._q.empty():
                break
        return rc

    @property
    def text(self):
        return "\n".join(self.lines)


def test_bringup_starts_the_chosen_nodes_and_stops_them_on_ctrl_c(tmp_path):
    f = tmp_path / "bringup.yaml"
    f.write_text(BRINGUP % "15.0")
    run = Run("launch", str(f))
    try:
        run.wait_for("[sim] ")
        run.wait_for("simulating 1 robot")
        run.wait_for("[controller] ")
        # separate processes, one per node; the disabled recorder is not among them
        assert sum("[bringup] started" in ln for ln in run.lines) == 2
        assert not any("recorder" in ln for ln in run.lines)
        # the parameters came from the file
        r = subprocess.run(
            ["ros2", "param", "get", "/khepera_sim", "speed_limit"], capture_output=True, text=True, timeout=60
        )
        assert r.stdout == "Double value is: 15.0\n"
    finally:
        os.killpg(run.p.pid, signal.SIGINT)  # what Ctrl-C in its terminal does
    assert run.finish() == 0, run.text
    assert "[bringup] stopping every node (Ctrl-C)" in run.text
    assert "[bringup] all stopped: sim exited with code 0, controller exited with code 0" in run.text


def test_bringup_ends_with_a_clear_message_when_a_node_dies(tmp_path):
    f = tmp_path / "bringup.yaml"
    f.write_text(BRINGUP % "500.0")  # the sim refuses this speed limit
    run = Run("run", "khepera_ros2cli", "bringup", str(f), "--only", "sim,controller")
    assert run.finish(timeout=90) == 1, run.text
    assert "[sim] khepera_sim: parameter 'speed_limit' must be in (0.0, 127.0], got 500.0" in run.text
    assert "[bringup] sim exited with code 2; stopping the others" in run.text


@pytest.mark.parametrize(
    "text,words",
    [
        ("nodes: [", "not valid YAML at line"),
        ("nodes: {}", "expected a top-level 'nodes:' mapping"),
        ("nodes: {thing: {}}", "nodes.thing: needs 'package' and 'executable'"),
        ("nodes: {sim: {parameter: {}}}", "nodes.sim: unknown key(s) ['parameter']"),
        ("nodes: {x: {package: khepera_sim, executable: nope}}", "package 'khepera_sim' has no executable 'nope'"),
    ],
)
def test_a_bad_bringup_file_is_one_line_and_starts_nothing(tmp_path, text, words):
    f = tmp_path / "b.yaml"
    f.write_text(text)
    r = subprocess.run(["ros2", "launch", str(f)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "[bringup] started" not in r.stdout


def test_launch_finds_a_packaged_bringup_file():
    r = subprocess.run(
        ["ros2", "launch", "khepera_ros2cli", "sim_pipeline.yaml", "--list"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert [ln.split(":")[0] for ln in r.stdout.splitlines()] == ["sim", "controller"]
