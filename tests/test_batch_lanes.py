"""The lane vectors of the fused ESN loop (khepera_batch/lanes.py) compute each robot exactly as
the one-robot code does: the intrinsics against scalar loops, and whole episodes through
the vector paths (one reservoir, one genome per group of lanes) against the per-lane
paths, bit for bit."""

import numpy as np
import pytest
from numba import njit

from khepera_batch import ESN, Reservoir, TolmanFd, WorldSet, run_episodes
from khepera_batch import episodes as E
from khepera_batch.lanes import LANES, csr_rows, dense_row
from khepera_common.tolman import COMB_PRESETS, comb_arrays, draw_combs
from khepera_common.world import load_world


@njit(cache=True)
def _csr_vector(out, val, idx, ptr, S):
    for i in range(ptr.shape[0] - 1):
        csr_rows(out, i * LANES, val, idx, ptr[i], ptr[i + 1], S)


@njit(cache=True)
def _csr_scalar(out, val, idx, ptr, S):
    for i in range(ptr.shape[0] - 1):
        for lane in range(LANES):
            s = 0.0
            for p in range(ptr[i], ptr[i + 1]):
                s += val[p] * S[idx[p] * LANES + lane]
            out[i * LANES + lane] = s


@njit(cache=True)
def _dense_vector(out, coef, c0, n, S, s0, acc):
    dense_row(out, 0, coef, c0, n, S, s0, acc)


@njit(cache=True)
def _dense_scalar(out, coef, c0, n, S, s0, acc):
    for lane in range(LANES):
        s = out[lane] if acc else 0.0
        for i in range(n):
            s += coef.flat[c0 + i] * S[s0 + i * LANES + lane]
        out[lane] = s


def test_lane_intrinsics_sum_as_the_scalar_loops():
    rng = np.random.default_rng(3)
    n_cols, nnz, rows = 40, 700, 30
    ptr = np.sort(np.concatenate([[0, nnz], rng.integers(0, nnz, rows - 1)])).astype(np.int64)
    ptr[5] = ptr[4]  # row 4 empty
    val = rng.normal(size=nnz) * 10.0 ** rng.integers(-8, 8, nnz)  # cancellation-prone magnitudes
    idx = rng.integers(0, n_cols, nnz).astype(np.int64)
    S = rng.normal(size=n_cols * LANES)
    a, b = np.full(rows * LANES, np.nan), np.full(rows * LANES, np.nan)
    _csr_vector(a, val, idx, ptr, S)
    _csr_scalar(b, val, idx, ptr, S)
    np.testing.assert_array_equal(a, b)
    assert (a[4 * LANES : 5 * LANES] == 0).all()
    coef = rng.normal(size=(3, 2, 25))
    for acc in (False, True):
        a, b = rng.normal(size=LANES), None
        b = a.copy()
        _dense_vector(a, coef, 31, 12, S, 2 * LANES, acc)
        _dense_scalar(b, coef, 31, 12, S, 2 * LANES, acc)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("readout_inputs", [False, True])
def test_vector_and_per_lane_esn_paths_give_the_same_episodes(readout_inputs):
    """Groups of 8 robots on one reservoir and one genome take the vector paths; the
    same episodes with the reservoir given twice (lanes alternating between the copies:
    the per-lane reservoir path) and every episode its own copy of the genome (a vector
    readout per genome, each lane keeping its own) give the same numbers."""
    maze = load_world("thesis_maze")
    res = Reservoir.random(24, density=0.2, spectral_radius=0.9, seed=4)
    G, K, T = 2, 8, 150
    one = ESN(res, readout_inputs=readout_inputs)
    genomes = np.random.default_rng(5).normal(0, 0.8, (G, one.n_weights))
    genomes[:, one.n_weights // 2 - 1] += 0.5  # forward bias on the left wheel
    seeds = np.arange(G * K).reshape(G, K) + 77
    fit = TolmanFd(entry=[1.5, 1.0], target=[0.5, 0.5])
    kw = dict(steps=T, fitness=fit, terminate_on_contact=False)
    a = run_episodes(maze, one, genomes, epochs=K, seeds=seeds, **kw)
    two = ESN([res, res], readout_inputs=readout_inputs)
    b = run_episodes(
        maze,
        two,
        np.repeat(genomes, K, axis=0),
        epochs=1,
        seeds=seeds.reshape(-1, 1),
        res_of=np.arange(G * K) % 2,
        **kw,
    )
    for f in ("final_pose", "min_distance_m", "first_contact_step", "n_contacts", "steps_run"):
        np.testing.assert_array_equal(getattr(a.stats, f), getattr(b.stats, f), err_msg=f)
    np.testing.assert_array_equal(a.per_epoch.reshape(-1), b.per_epoch.reshape(-1))
    assert np.ptp(a.stats.final_pose[:, 0]) > 0.01  # the robots went different ways


def test_refilled_lanes_give_each_episode_its_numbers_alone():
    """Episodes that end at their first contact, at different steps: a lane whose episode
    ends takes the slot's next one (its reservoir state cleared), so a group holds
    several genomes at once. Every episode must come out as when it runs alone (one
    episode a call, nothing to refill), whatever the thread count (which sizes the slots)."""
    import numba

    combs = COMB_PRESETS["gated2"]
    worlds, x, z, _ = comb_arrays(draw_combs(5, seed=3, geometry=combs.geometry))
    ws = WorldSet(worlds)
    res = Reservoir.random(24, density=0.2, spectral_radius=0.9, seed=4)
    G, K, T = 7, 5, 150  # 35 episodes: groups straddle genomes, slots have unequal work
    esn = ESN(res, leak=0.5, out_scale=20.0)  # leaky: a state not cleared at a refill would carry over
    genomes = np.random.default_rng(8).normal(0, 0.5, (G, esn.n_weights))
    seeds = np.arange(G * K).reshape(G, K) + 11
    kw = dict(steps=T, fitness=TolmanFd(z, x), terminate_on_contact=True)
    threads = numba.get_num_threads()
    try:
        together = []
        for n in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(n)
            together.append(run_episodes(ws, esn, genomes, epochs=K, world_index=np.arange(K), seeds=seeds, **kw))
    finally:
        numba.set_num_threads(threads)
    alone = [
        run_episodes(ws, esn, genomes[g : g + 1], epochs=1, world_index=[k], seeds=seeds[g : g + 1, k : k + 1], **kw)
        for g in range(G)
        for k in range(K)
    ]
    steps = together[0].stats.steps_run
    assert len(set(steps.tolist())) > 5 and steps.min() < T  # episodes do end apart
    for res_ in together:
        for f in ("final_pose", "min_distance_m", "first_contact_step", "n_contacts", "steps_run"):
            want = np.concatenate([getattr(a.stats, f) for a in alone])
            np.testing.assert_array_equal(getattr(res_.stats, f), want, err_msg=f)


@njit(cache=True)
def _tanh_vector(a):
    for q in range(0, a.shape[0], LANES):
        E.tanh_lanes(a, q)


@njit(cache=True)
def _tanh_scalar(a):
    for q in range(a.shape[0]):
        a[q] = E.tanh(a[q])


def test_the_lane_tanh_is_the_scalar_tanh():
    rng = np.random.default_rng(6)
    x = np.concatenate(
        [
            rng.normal(0, 2, 200_000),
            rng.uniform(-25, 25, 100_000),
            np.geomspace(1e-300, 30, 4000),
            -np.geomspace(1e-300, 30, 4000),
            [0.0, -0.0, 19.99, 20.0, 20.01, 700.0, -1e308, np.nan, np.inf, -np.inf, 5e-324, 1e-20, 0.3465, 0.3466, 0.5],
        ]
    )
    x = np.concatenate([x, np.zeros(-len(x) % LANES)])
    a, b = x.copy(), x.copy()
    _tanh_vector(a)
    _tanh_scalar(b)
    np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))  # bit for bit, signs of zero too
