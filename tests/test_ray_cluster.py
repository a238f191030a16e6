"""The Ray backend on a real multi-node Ray cluster (a head and two worker nodes on loopback,
started here with `ray start`): a campaign gives the same results as the local backend, bit for
bit; killing a worker node's processes in the middle of a run still completes the campaign with
the same results (the lost run is re-run on another node)."""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

import ray_fns
from ray_rig import RayCluster, alive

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


@pytest.fixture(scope="module")
def local_results():
    """What the local backend computes: each run in this process from its seed."""
    seeds = ray_fns.run_seeds(SEED, N_RUNS)
    return [ray_fns.toy_run(SETTING, i, s) for i, s in enumerate(seeds)]


def start_driver(cluster, out, n_nodes):
    cmd = [sys.executable, os.path.join(os.path.dirname(__file__), "ray_fns.py"),
           "--address", cluster.address, "--out", str(out), "--n-runs", str(N_RUNS),
           "--nodes", str(n_nodes), "--seed", str(SEED), "--dim", str(SETTING["dim"]),
           "--iterations", str(SETTING["iterations"])]
    env = cluster.env("driver")
    env.pop("KH_RAY_TEST_DIR")  # the driver runs nothing itself
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def finish(driver):
    try:
        out, _ = driver.communicate(timeout=DRIVER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        driver.kill()
        out, _ = driver.communicate()
        pytest.fail(f"campaign driver did not finish in {DRIVER_TIMEOUT_S} s:\n{out[-4000:]}")
    assert driver.returncode == 0, out[-4000:]
    return out


def assert_same_results(out_dir, expected):
    files = sorted(p.name for p in out_dir.iterdir())
    assert files == [f"run_{i:03d}.npz" for i in range(N_RUNS)]
    for i, want in enumerate(expected):
        with np.load(out_dir / f"run_{i:03d}.npz", allow_pickle=False) as got:
            assert sorted(got.files) == sorted(want)
            for key, value in want.items():
                # Bit for bit: equal arrays of the same dtype, equal floats (no tolerance).
                assert np.asarray(value).dtype == got[key].dtype, key
                assert np.array_equal(np.asarray(value), got[key]), (i, key)


def test_campaign_on_three_nodes_equals_local(cluster, local_results, tmp_path):
    cluster.clear_markers()
    cluster.control(gate_nodes=3)  # every node takes a run (a busy machine might not spread)
    finish(start_driver(cluster, tmp_path / "runs", n_nodes=3))
    assert_same_results(tmp_path / "runs", local_results)
    started = cluster.started()
    assert sorted(i for i, _, _ in started) == list(range(N_RUNS))  # each run once, no retries
    assert {tag for _, tag, _ in started} == {"head", "w1", "w2"}, started


def test_killing_a_worker_node_mid_run_still_gives_the_same_results(cluster, local_results,
                                                                    tmp_path):
    cluster.clear_markers()
    # Every node takes a run; the one on w1 waits there, so the kill lands in mid-run.
    cluster.control(gate_nodes=3, hold="w1")
    driver = start_driver(cluster, tmp_path / "runs", n_nodes=3)
    deadline = time.monotonic() + DRIVER_TIMEOUT_S
    held = []
    while not held:
        held = [(i, pid) for i, tag, pid in cluster.started() if tag == "w1"]
        if driver.poll() is not None or time.monotonic() > deadline:
            pytest.fail("no run started on node w1:\n" + finish(driver))
        time.sleep(0.05)
    index, pid = held[0]
    killed = cluster.kill_node("w1")
    assert pid in killed
    out = finish(driver)
    assert not alive(pid)
    assert_same_results(tmp_path / "runs", local_results)
    # The held run was started again elsewhere, and Ray said it retried it.
    reruns = [tag for i, tag, _ in cluster.started() if i == index and tag != "w1"]
    assert reruns, cluster.started()
    assert "will be retried" in out, out[-4000:]
