"""The Ray backend on a real multi-node Ray cluster (a head and two worker nodes on loopback,
started here with `ray start`), running khepera_learning's Campaign in a driver process of its
own: the campaign gives the same results as on the local backend, bit for bit; killing a worker
node's processes in the middle of a run still completes it with the same results (the lost run
is re-run on another node); a driver killed mid-campaign resumes from its finished runs."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import ray_fns
from khepera_learning.backends import LocalBackend
from khepera_learning.campaign import Campaign
from ray_rig import RayCluster, alive

# One Ray at a time: under pytest-xdist every test of a Ray-starting file runs in one worker
# (two Rays starting at once on two cores time out in their start-up).
pytestmark = pytest.mark.xdist_group("ray")

SETTING = {"dim": 6, "iterations": 3000}
N_RUNS = 6
SEED = 7
DRIVER_TIMEOUT_S = 240


@pytest.fixture(scope="module")
def cluster():
    c = RayCluster(n_workers=2, cpus_per_node=1)
    try:
        c.start()
        yield c
    finally:
        c.stop()


def campaign(out, backend=None):
    return Campaign(out, ray_fns.CAMPAIGN_NAME, SETTING, N_RUNS, ray_fns.toy_run, SEED, backend=backend, progress=False)


@pytest.fixture(scope="module")
def local_results(tmp_path_factory):
    """The same campaign on the local backend (two worker processes)."""
    with LocalBackend(workers=2) as backend:
        return campaign(tmp_path_factory.mktemp("local"), backend).run()


def start_driver(cluster, out, n_nodes):
    cmd = [
        sys.executable,
        os.path.join(os.path.dirname(__file__), "ray_fns.py"),
        "--address",
        cluster.address,
        "--out",
        str(out),
        "--n-runs",
        str(N_RUNS),
        "--nodes",
        str(n_nodes),
        "--seed",
        str(SEED),
        "--dim",
        str(SETTING["dim"]),
        "--iterations",
        str(SETTING["iterations"]),
    ]
    env = cluster.env("driver")
    env.pop("KH_RAY_TEST_DIR")  # the driver runs nothing itself
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(driver):
    try:
        out, _ = driver.communicate(timeout=DRIVER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        driver.kill()
        out, _ = driver.communicate()
        pytest.fail(f"campaign driver did not finish in {DRIVER_TIMEOUT_S} s:\n{out[-4000:]}")
    assert driver.returncode == 0, out[-4000:]
    return out


def wait_for(what, predicate, driver):
    deadline = time.monotonic() + DRIVER_TIMEOUT_S
    while True:
        value = predicate()
        if value:
            return value
        if driver.poll() is not None or time.monotonic() > deadline:
            driver.kill()
            pytest.fail(f"{what} did not happen:\n{driver.communicate()[0][-4000:]}")
        time.sleep(0.05)


def assert_same_results(got, want):
    assert len(got) == len(want) == N_RUNS
    for i, (g, w) in enumerate(zip(got, want)):
        assert sorted(g) == sorted(w), i
        for key in w:
            # Bit for bit: the same dtype and the same values (no tolerance).
            gv, wv = np.asarray(g[key]), np.asarray(w[key])
            assert gv.dtype == wv.dtype and np.array_equal(gv, wv), (i, key)


def test_campaign_on_three_nodes_equals_local(cluster, local_results, tmp_path):
    cluster.clear_markers()
    cluster.control(gate_nodes=3)  # every node takes a run (a busy machine might not spread)
    out = finish(start_driver(cluster, tmp_path, n_nodes=3))
    assert "3 node(s), 3 CPU(s)" in out
    assert_same_results(campaign(tmp_path).results(), local_results)
    started = cluster.started()
    assert sorted(i for i, _, _ in started) == list(range(N_RUNS))  # each run once, no retries
    assert {tag for _, tag, _ in started} == {"head", "w1", "w2"}, started


def test_killing_a_worker_node_mid_run_still_gives_the_same_results(cluster, local_results, tmp_path):
    cluster.clear_markers()
    # Every node takes a run; the one on w1 waits there, so the kill lands in mid-run.
    cluster.control(gate_nodes=3, hold="w1")
    driver = start_driver(cluster, tmp_path, n_nodes=3)
    index, _, pid = wait_for(
        "a run starting on node w1", lambda: [m for m in cluster.started() if m[1] == "w1"], driver
    )[0]
    killed = cluster.kill_node("w1")
    assert pid in killed
    out = finish(driver)
    assert not alive(pid)
    assert_same_results(campaign(tmp_path).results(), local_results)
    # The held run was started again on another node, and Ray said it retried it.
    assert [tag for i, tag, _ in cluster.started() if i == index and tag != "w1"], cluster.started()
    assert "will be retried" in out, out[-4000:]


def test_killed_driver_resumes_from_its_finished_runs(cluster, local_results, tmp_path):
    # After the previous test: head and w2. Both take a run; those on w2 wait, so the campaign
    # cannot end before its driver is killed; runs on the head finish and are checkpointed.
    cluster.clear_markers()
    cluster.control(gate_nodes=2, hold="w2")
    c = campaign(tmp_path)
    driver = start_driver(cluster, tmp_path, n_nodes=2)
    wait_for("a finished run", lambda: any(r is not None for r in c.results()), driver)
    driver.send_signal(signal.SIGKILL)
    driver.wait(timeout=60)
    finished = [i for i, r in enumerate(c.results()) if r is not None]
    assert 0 < len(finished) < N_RUNS
    cluster.clear_markers()  # and let every run go
    finish(start_driver(cluster, tmp_path, n_nodes=2))
    assert_same_results(c.results(), local_results)
    rerun = {i for i, _, _ in cluster.started()}
    assert rerun == set(range(N_RUNS)) - set(finished)  # only the missing runs were computed
