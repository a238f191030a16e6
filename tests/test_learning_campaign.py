"""Campaign runner and local backend: seeds, files, resume after SIGKILL, another setting, workers,
and a backend that cannot start leaving no folder behind."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from khepera_learning.backends import LocalBackend, get_backend
from khepera_learning.campaign import Campaign, CampaignError, run_seeds
from khepera_learning.cmaes import make_es

# One Ray at a time: under pytest-xdist every test of a Ray-starting file runs in one worker
# (two Rays starting at once on two cores time out in their start-up).
pytestmark = pytest.mark.xdist_group("ray")

SETTING = {"dim": 4, "popsize": 6, "budget": 120, "noise": 0.05, "sizes": (1, 2)}
N_RUNS = 6
GATE_ENV = "KHEPERA_LEARNING_TEST_GATE"


def noisy_sphere_run(setting, run_index, seed):
    """A tiny CMA-ES run on a noisy sphere: the randomness comes from the seed only."""
    gate = os.environ.get(GATE_ENV)
    if gate and run_index >= 3:  # the killed child stops here until it is killed
        deadline = time.monotonic() + 120
        while not Path(gate).exists() and time.monotonic() < deadline:
            time.sleep(0.02)
    rng = np.random.default_rng(seed)
    es = make_es(np.full(setting["dim"], 1.0), 0.5, popsize=setting["popsize"], seed=seed, max_evals=setting["budget"])
    while not es.stop():
        X = es.ask()
        es.tell(X, np.sum(X**2, axis=1) + setting["noise"] * rng.standard_normal(len(X)))
    return {
        "best_fitness": es.best_f,
        "best_x": es.best_x,
        "stats": es.stats(),
        "run": run_index,
        "pair": (np.float64(0.5), np.int64(3)),
        "flag": np.bool_(True),
        "note": None,
    }


def campaign(folder, backend=None, setting=SETTING, seed=11, name="sphere", progress=False):
    return Campaign(folder, name, setting, N_RUNS, noisy_sphere_run, seed, backend=backend, progress=progress)


def assert_same(a, b):
    assert type(a) is type(b), (a, b)
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b or (a != a and b != b)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted campaign, in this process."""
    folder = tmp_path_factory.mktemp("ref")
    return folder, campaign(folder, backend=LocalBackend(1)).run()


def test_seeds_and_files(reference):
    folder, results = reference
    seeds = run_seeds(11, N_RUNS)
    assert seeds == [int(s.generate_state(1, np.uint32)[0]) for s in np.random.SeedSequence(11).spawn(N_RUNS)]
    assert len(set(seeds)) == N_RUNS
    header = json.loads((folder / "campaign.json").read_text())
    assert header["setting"]["sizes"] == [1, 2] and header["seed"] == 11 and header["n_runs"] == N_RUNS
    for i, r in enumerate(results):
        doc = json.loads((folder / "runs" / f"run_{i:03d}.json").read_text())
        assert doc["run_index"] == i and doc["seed"] == seeds[i]
        assert doc["result"]["best_x"] == {"__array__": "best_x"}
        assert r["run"] == i and r["pair"] == [0.5, 3] and r["flag"] is True and r["note"] is None
        assert isinstance(r["stats"]["median"], np.ndarray) and r["best_fitness"] < 1.0
        with np.load(folder / "runs" / f"run_{i:03d}.npz", allow_pickle=False) as z:
            assert "stats/median" in z.files
    # same seed, same numbers; the runs differ from each other
    assert len({r["best_fitness"] for r in results}) == N_RUNS
    again = campaign(folder, backend=LocalBackend(1)).run()  # everything on disk: nothing recomputed
    assert_same(again, results)


def test_killed_campaign_resumes_with_the_same_numbers(reference, tmp_path):
    _, want = reference
    folder = tmp_path / "killed"
    gate = tmp_path / "never_created"
    env = dict(os.environ, **{GATE_ENV: str(gate)})
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import test_learning_campaign as t; "
        "from khepera_learning.backends import LocalBackend; "
        "t.campaign(sys.argv[2], backend=LocalBackend(1), progress=True).run()"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(Path(__file__).parent), str(folder)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        done = folder / "runs" / "run_002.json"
        deadline = time.monotonic() + 120
        while not done.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert done.exists(), "the child campaign did not get through 3 runs"
        assert proc.poll() is None  # blocked in run 3: mid-way
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    progress = proc.stderr.read().decode()
    # run 2's file exists, so the line written after run 1 is out (run 2's own may not be yet)
    assert "[sphere] runs 2/6 | best " in progress and "| left " in progress
    proc.stderr.close()
    assert sorted(p.name for p in (folder / "runs").glob("run_*.json")) == [f"run_{i:03d}.json" for i in range(3)]
    got = campaign(folder, backend=LocalBackend(1)).run()
    assert_same(got, want)


@pytest.fixture(scope="module")
def two_workers():
    with LocalBackend(2) as backend:
        yield backend


def test_two_workers_give_the_same_results(reference, tmp_path, two_workers):
    _, want = reference
    got = campaign(tmp_path / "two", backend=two_workers).run()
    assert_same(got, want)
    assert two_workers._pool is not None  # the campaign does not close a backend it was given


def test_another_setting_in_the_same_folder_is_refused(reference):
    folder, _ = reference
    other = dict(SETTING, popsize=8)
    with pytest.raises(
        CampaignError,
        match=rf"{folder}: holds a campaign of another setting \(differing keys: "
        r"setting.popsize; setting.popsize: folder 6, now 8",
    ):
        campaign(folder, setting=other).run()
    with pytest.raises(CampaignError, match=r"differing keys: seed"):
        campaign(folder, seed=12).run()
    with pytest.raises(CampaignError, match=r"differing keys: name"):
        campaign(folder, name="other").run()


def test_bad_results_and_failed_runs(tmp_path):
    with pytest.raises(CampaignError, match="a run failed"):
        Campaign(tmp_path / "a", "x", {}, 2, noisy_sphere_run, 0, backend="local:1", progress=False).run()
    with pytest.raises(CampaignError, match=r"value at 'obj' is a object"):
        Campaign(tmp_path / "b", "x", {}, 1, returns_an_object, 0, backend="local:1", progress=False).run()


def returns_an_object(setting, run_index, seed):
    return {"obj": object()}


def test_get_backend_specs():
    assert get_backend("local:3").workers == 3
    assert get_backend("local").workers == (os.cpu_count() or 1)
    b = LocalBackend(1)
    assert get_backend(b) is b
    for bad in ("local:0", "local:x", "cluster", 3):
        with pytest.raises(ValueError, match="backend"):
            get_backend(bad)


def square_rows(chunk, offset):
    return chunk**2 + offset


def test_local_map_chunks_keeps_population_order(two_workers):
    pop = np.arange(10.0).reshape(5, 2)
    b = two_workers
    np.testing.assert_array_equal(b.map_chunks(square_rows, pop, (1.0,), n_chunks=3), pop**2 + 1)
    assert sorted(b.map_unordered(square_rows, [(np.float64(2), 0), (np.float64(3), 1)])) == [(0, 4.0), (1, 10.0)]
    np.testing.assert_array_equal(LocalBackend(1).map_chunks(square_rows, pop, (1.0,), n_chunks=2), pop**2 + 1)


def thread_settings(_x):
    import numba
    from threadpoolctl import threadpool_info

    blas = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
    return numba.get_num_threads(), os.environ.get("NUMBA_NUM_THREADS"), blas


def test_workers_share_the_cores_instead_of_each_taking_all(two_workers):
    from khepera_learning.backends import worker_threads

    share = worker_threads(2)
    assert share == max(1, (os.cpu_count() or 1) // 2)
    seen = [r for _, r in two_workers.map_unordered(thread_settings, [(i,) for i in range(4)])]
    for numba_threads, env, blas in seen:
        if "NUMBA_NUM_THREADS" in os.environ:  # the user's setting wins
            assert env == os.environ["NUMBA_NUM_THREADS"]
        else:
            assert numba_threads == share and env == str(share), seen
            assert all(n == share for n in blas), seen


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_backend_that_cannot_start_leaves_no_campaign_folder(tmp_path):
    """Ray's own error for a head where nothing listens talks of token authentication; the
    Ray backend probes HOST:PORT first and says what failed. A backend that cannot start, or
    a bad spec, is found before the campaign creates its folder. Run in a fresh interpreter,
    where no Ray is initialised: the Ray backend uses one that is, whatever its address, and
    this test session may hold one (conftest's `ray_here`)."""
    script = (
        "import pathlib, sys; sys.path.insert(0, sys.argv[1]); import test_learning_campaign as t; "
        "t.backend_failures_leave_no_folder(pathlib.Path(sys.argv[2]))"
    )
    r = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def backend_failures_leave_no_folder(tmp_path):
    from khepera_learning.ray_backend import RayBackend, RayBackendError

    address = f"127.0.0.1:{_closed_port()}"
    folder = tmp_path / "camp"
    with pytest.raises(RayBackendError, match=f"Ray head {address}: connection refused") as exc:
        campaign(folder, backend=RayBackend(address=address)).run()
    assert "token" not in str(exc.value).lower()
    assert not folder.exists()
    with pytest.raises(ValueError, match="local:0"):
        campaign(folder, backend="local:0").run()
    assert not folder.exists()
    with pytest.raises(RayBackendError, match="cannot resolve host 'no.such.host.invalid'"):
        RayBackend(address="no.such.host.invalid:6379").start()


def sleepy_run(setting, run_index, seed):
    """A run whose length its campaign sets (s), for the scheduler's tests."""
    time.sleep(setting["sleep_s"])
    return {"best_fitness": float(seed % 97), "run": run_index, "pid": os.getpid()}


def test_several_campaigns_in_one_queue_give_each_campaigns_numbers(reference, tmp_path, two_workers):
    """run_campaigns: the same results as each campaign run alone, every folder written as
    Campaign.run writes it (so each resumes alone), finished runs kept and not recomputed."""
    from khepera_learning.campaign import run_campaigns

    _, want = reference
    other = dict(SETTING, noise=0.2)
    camps = [campaign(tmp_path / "a"), campaign(tmp_path / "b", setting=other, name="other")]
    sched = run_campaigns(camps, backend=two_workers, cost=[1, 2], progress=False)
    assert_same(sched.results[0], want)
    assert_same(
        sched.results[1], campaign(tmp_path / "b_alone", setting=other, name="other", backend=LocalBackend(1)).run()
    )
    assert len(sched.runs) == 2 * N_RUNS and sched.workers == 2
    assert_same(campaign(tmp_path / "a", backend=LocalBackend(1)).run(), want)  # read back, nothing run
    again = run_campaigns(
        [campaign(tmp_path / "a"), campaign(tmp_path / "b", setting=other, name="other")],
        backend=two_workers,
        progress=False,
    )
    assert again.runs == [] and math.isnan(again.utilisation)


def test_the_queue_starts_with_the_costliest_campaign(tmp_path):
    """In one worker, runs come back in submission order: cost first, then campaign, then run."""
    from khepera_learning.campaign import run_campaigns

    camps = [Campaign(tmp_path / n, n, {"sleep_s": 0.0}, 2, sleepy_run, 3) for n in ("cheap", "dear", "mid")]
    sched = run_campaigns(camps, backend=LocalBackend(1), cost=[1, 9, 5], progress=False)
    assert [(r["campaign"], r["run"]) for r in sched.runs] == [
        ("dear", 0),
        ("dear", 1),
        ("mid", 0),
        ("mid", 1),
        ("cheap", 0),
        ("cheap", 1),
    ]
    with pytest.raises(ValueError, match="cost has 2 entries for 3 campaigns"):
        run_campaigns(camps, backend=LocalBackend(1), cost=[1, 2], progress=False)


def test_a_queue_in_parts_goes_in_rounds_within_each_part(tmp_path):
    """part: lower parts first; within a part every campaign's run i before any run i + 1,
    costliest first in a round; finished runs are not queued again."""
    from khepera_learning.campaign import run_campaigns

    camps = [Campaign(tmp_path / n, n, {"sleep_s": 0.0}, 2, sleepy_run, 3) for n in ("late", "dear", "cheap")]
    sched = run_campaigns(camps, backend=LocalBackend(1), cost=[5, 9, 1], part=[1, 0, 0], progress=False)
    order = [(r["campaign"], r["run"]) for r in sched.runs]
    assert order == [("dear", 0), ("cheap", 0), ("dear", 1), ("cheap", 1), ("late", 0), ("late", 1)]
    with pytest.raises(ValueError, match="part has 1 entries for 3 campaigns"):
        run_campaigns(camps, backend=LocalBackend(1), part=[0], progress=False)


def test_core_use_is_the_runs_time_over_the_workers_wall_time():
    """Schedule.utilisation: busy seconds / (workers x time to the last run's end)."""
    from khepera_learning.campaign import Schedule

    sched = Schedule([[None]], workers=2)
    for name, i, el, end in (
        ("long", 0, 1.6, 1.6),
        ("short", 0, 0.4, 0.4),
        ("short", 1, 0.4, 0.8),
        ("short", 2, 0.4, 1.2),
        ("short", 3, 0.4, 1.6),
    ):
        sched.record(name, i, el, end)
    assert sched.wall_s == 1.6 and sched.utilisation == pytest.approx(1.0)
    sched.record("late", 0, 0.8, 2.4)
    assert sched.utilisation == pytest.approx(4.0 / 4.8)
    assert sched.to_dict()["runs"][-1] == {"campaign": "late", "run": 0, "elapsed_s": 0.8, "finished_at_s": 2.4}


def test_on_run_sees_each_run_as_it_is_written(tmp_path):
    from khepera_learning.campaign import run_campaigns

    seen = []
    camps = [Campaign(tmp_path / n, n, {"sleep_s": 0.0}, 2, sleepy_run, 3) for n in ("a", "b")]
    run_campaigns(
        camps,
        backend=LocalBackend(1),
        progress=False,
        on_run=lambda c, i, r: seen.append((c, i, r["run"], (camps[c].runs_dir / f"run_{i:03d}.json").exists())),
    )
    assert sorted(seen) == [(0, 0, 0, True), (0, 1, 1, True), (1, 0, 0, True), (1, 1, 1, True)]
