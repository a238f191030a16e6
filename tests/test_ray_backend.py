"""The Ray backend on a Ray started on this machine for the run (address None), the --backend
option (the Ray is conftest's `ray_here`, one per session), and Ray staying optional: the main job's modules and the local backend never import it,
and without Ray installed asking for it says how to install it."""

import argparse
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import ray_fns
from khepera_learning.backend_cli import add_backend_argument, backend_from_args, parse_backend_spec
from khepera_learning.backends import LocalBackend, get_backend
from khepera_learning.campaign import Campaign, CampaignError
from khepera_learning.ray_backend import RayBackend
from ray_rig import python_path

# One Ray at a time: under pytest-xdist every test of a Ray-starting file runs in one worker
# (two Rays starting at once on two cores time out in their start-up).
pytestmark = pytest.mark.xdist_group("ray")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SETTING = {"dim": 5, "iterations": 2000}


def test_campaign_on_a_ray_started_here_equals_local(ray_here, tmp_path):
    on_ray = Campaign(tmp_path / "ray", "toy", SETTING, 8, ray_fns.toy_run, 11, backend=ray_here, progress=False).run()
    local = Campaign(
        tmp_path / "local", "toy", SETTING, 8, ray_fns.toy_run, 11, backend=LocalBackend(workers=1), progress=False
    ).run()
    assert len(on_ray) == len(local) == 8
    for g, w in zip(on_ray, local):
        for key in w:
            assert np.array_equal(np.asarray(g[key]), np.asarray(w[key])), key


def test_map_unordered_gives_every_index_once(ray_here):
    got = dict(ray_here.map_unordered(ray_fns.toy_run, [(SETTING, i, 100 + i) for i in range(7)]))
    assert sorted(got) == list(range(7))
    for i, r in got.items():
        want = ray_fns.toy_run(SETTING, i, 100 + i)
        assert r["best_fitness"] == want["best_fitness"]
        assert np.array_equal(r["trace"], want["trace"])


def test_map_chunks_does_not_depend_on_the_chunking(ray_here):
    pop = np.random.default_rng(3).standard_normal((23, 4))
    want = ray_fns.square_rows(pop, 2.0)
    for n in (None, 1, 3, 23, 50):
        got = ray_here.map_chunks(ray_fns.square_rows, pop, args=(2.0,), n_chunks=n)
        assert got.dtype == want.dtype and np.array_equal(got, want), n
    assert np.array_equal(LocalBackend(workers=1).map_chunks(ray_fns.square_rows, pop, (2.0,), 4), want)


def test_population_chunks_on_the_batch_engine_equal_one_whole_evaluation(ray_here):
    from khepera_batch import FFNN

    setting = {"world": "thesis_maze", "hidden": 2, "steps": 60}
    rng = np.random.default_rng(5)
    genomes = rng.uniform(-1, 1, (10, FFNN(hidden=2).n_weights))
    seeds = rng.integers(0, 2**63 - 1, size=(10, 1))
    rows = np.arange(len(genomes))
    whole = ray_fns.batch_fitness(rows, genomes, seeds, setting)
    assert len(np.unique(whole)) > 1  # the genomes behave differently: a real check
    got = ray_here.map_chunks(ray_fns.batch_fitness, rows, args=(genomes, seeds, setting), n_chunks=3, cpus_per_chunk=1)
    assert got.dtype == whole.dtype and np.array_equal(got, whole)


def test_an_exception_in_a_run_reaches_the_campaign(ray_here, tmp_path):
    with pytest.raises(CampaignError, match="run 2 refuses seed"):
        Campaign(tmp_path, "bad", {"bad": 2}, 4, ray_fns.raise_on, 1, backend=ray_here, progress=False).run()
    with pytest.raises(ValueError, match="run 1 refuses seed 5"):
        list(ray_here.map_unordered(ray_fns.raise_on, [({"bad": 1}, i, 5) for i in range(3)]))


def test_backend_specs():
    assert parse_backend_spec("local") == ("local", None)
    assert parse_backend_spec("local:3") == ("local", "3")
    assert parse_backend_spec("ray") == ("ray", None)
    assert parse_backend_spec("ray:auto") == ("ray", "auto")
    assert parse_backend_spec("ray:10.0.0.5:6379") == ("ray", "10.0.0.5:6379")
    for bad in ("", "spark", "local:0", "local:x", "ray:", "ray:host", "ray:host:99999"):
        with pytest.raises(ValueError):
            parse_backend_spec(bad)
    # get_backend hands the ray specs to RayBackend (nothing starts until the first task).
    assert get_backend("ray").address is None
    assert get_backend("ray:auto").address == "auto"
    assert get_backend("ray:10.0.0.5:6379").address == "10.0.0.5:6379"
    with pytest.raises(ValueError, match="num_cpus"):
        RayBackend(address="auto", num_cpus=2)


def test_backend_option(capsys):
    p = argparse.ArgumentParser(prog="cmd")
    add_backend_argument(p)
    assert backend_from_args(p.parse_args([])) is None
    be = backend_from_args(p.parse_args(["--backend", "local:2"]))
    assert isinstance(be, LocalBackend) and be.workers == 2
    be = backend_from_args(p.parse_args(["--backend", "ray:127.0.0.1:6379"]))
    assert isinstance(be, RayBackend) and be.address == "127.0.0.1:6379"
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--backend", "ray:nohost"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "HOST:PORT" in err[-1] and "ray:nohost" in err[-1]


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_head_probe_is_bounded_and_names_each_failure():
    import socket
    from khepera_learning.backend_cli import check_backend_spec
    from khepera_learning.ray_backend import head_unreachable

    with socket.socket() as srv:  # a listener that never accepts, its queue full: SYNs go unanswered
        srv.bind(("127.0.0.1", 0))
        srv.listen(0)
        port = srv.getsockname()[1]
        fill = []
        for _ in range(4):
            c = socket.socket()
            c.setblocking(False)
            c.connect_ex(("127.0.0.1", port))
            fill.append(c)
        try:
            assert head_unreachable(f"127.0.0.1:{port}", timeout_s=0.3).startswith("timed out after 0.3 s")
        finally:
            for c in fill:
                c.close()
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        assert head_unreachable(f"127.0.0.1:{srv.getsockname()[1]}") is None
    assert head_unreachable(f"127.0.0.1:{_closed_port()}").startswith("connection refused")
    assert head_unreachable("garbage").startswith("cannot parse")
    with pytest.raises(ValueError, match=r"--backend ray:127\.0\.0\.1:\d+: connection refused"):
        check_backend_spec(f"ray:127.0.0.1:{_closed_port()}")
    check_backend_spec("ray:auto")  # no address to probe: left to Ray
    check_backend_spec("local:2")


# Imports what the main job and the local-backend campaigns use, then reports whether Ray got
# imported. With BLOCK_RAY, `import ray` fails as it does where Ray is not installed.
NO_RAY_SCRIPT = r"""
import importlib, importlib.util, json, sys
if sys.argv[1] == "block":
    sys.modules["ray"] = None
spec = importlib.util.spec_from_file_location("main_job", sys.argv[2])
spec.loader.exec_module(importlib.util.module_from_spec(spec))
for m in ("khepera_learning", "khepera_learning.backends", "khepera_learning.campaign",
          "khepera_learning.backend_cli", "khepera_learning.ffnn", "khepera_learning.esn",
          "khepera_learning.cmaes", "khepera_learning.model_io", "khepera_sim.simulator",
          "khepera_batch", "anticipation.braitenberg"):
    importlib.import_module(m)
import ray_fns
from khepera_learning.campaign import Campaign
from khepera_learning.backends import get_backend

runs = Campaign(sys.argv[3], "toy", {"dim": 3, "iterations": 50}, 2, ray_fns.toy_run, 1,
                backend="local:1", progress=False).run()
imported = sys.modules.get("ray") is not None
error = None
if sys.argv[1] == "block":
    try:
        get_backend("ray").start()
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
print(json.dumps({"ray_imported": imported, "runs": len(runs), "ray_error": error}))
"""


@pytest.mark.parametrize("mode", ["block", "installed"])
def test_main_job_and_local_campaigns_do_not_need_ray(mode, tmp_path):
    import json

    env = dict(os.environ, PYTHONPATH=python_path())
    proc = subprocess.run(
        [sys.executable, "-c", NO_RAY_SCRIPT, mode, str(ROOT / "scripts" / "main_job.py"), str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["runs"] == 2
    if mode == "block":
        assert report["ray_error"].startswith("RayBackendError")
        assert "pip install -r requirements-ray.txt" in report["ray_error"]
    assert not report["ray_imported"]
