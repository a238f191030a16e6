"""The 'parallel' noise source (batch/parallel_noise.py): numpy's SFC64 generator per robot,
ziggurat normals, and numbers that depend on a robot's seed alone."""

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from khepera_batch import FFNN, run_episodes
from khepera_batch import parallel_noise as P
from khepera_batch.engine import BatchEngine, make_noise
from khepera_common.world import load_world
from khepera_common.model import NoiseModel


def _numpy_sfc64(state):
    bg = np.random.SFC64()
    st = bg.state
    st["state"]["state"] = np.array(state, dtype=np.uint64)
    st["has_uint32"], st["uinteger"] = 0, 0
    bg.state = st
    return bg


@pytest.mark.parametrize("seed", [0, 1, 2**63 + 12345])
def test_the_kernel_generator_is_numpys_sfc64(seed):
    """From the same state, the numba loop's raw output is numpy.random.SFC64's."""
    st = P.sfc_states([seed], 1)
    ref = _numpy_sfc64(st[0]).random_raw(2000)
    np.testing.assert_array_equal(P.sfc_raw(st, 2000)[0], ref)


def test_streams_of_one_seed_and_of_near_seeds_differ():
    states = np.concatenate([P.sfc_states([7, 8], k) for k in range(3)])
    assert len({tuple(s) for s in states}) == 6


def test_the_ziggurat_tables_close():
    """Marsaglia & Tsang's constants give 256 layers of equal area v: the top layer,
    x_1 (1 - f(x_1)), is v too, and the base strip's fast bound is below 2^53."""
    k, w, f = P.ziggurat_tables()
    x1 = w[1] * 2.0**53
    assert abs(x1 * (1 - f[1]) - P.ZIG_V) < 1e-9
    assert k[1] == 0 and 0 < k[0] < 2**53
    assert np.all(np.diff(w[1:]) > 0) and np.all(np.diff(f) < 0)


def test_the_normals_are_standard_normal():
    """2 M draws (fixed seeds): moments, Kolmogorov-Smirnov, and the tail beyond r, which
    only the tail method produces, at its expected rate."""
    src = P.ParallelNoise(np.arange(500), True, True, np.zeros(500, bool))
    z = src.take_ir(500).ravel()
    assert abs(z.mean()) < 3e-3 and abs(z.var() - 1) < 4e-3
    assert stats.kstest(z, "norm").pvalue > 1e-3
    tail = np.mean(np.abs(z) > P.ZIG_R)
    assert tail == pytest.approx(2 * stats.norm.sf(P.ZIG_R), rel=0.2)
    assert abs(np.mean(z > 0) - 0.5) < 2e-3


# sha256 of the wheel, IR and kick blocks below, as the stream was first shipped: a change
# of the generator, the seeding, the ziggurat or its sign handling changes it.
_PINNED_STREAM = "65a5ecaf3e44f6f45f09556e8554b67674ee45b3bc2327b7a80087ade6691412"


def test_the_stream_keeps_its_numbers():
    """The parallel source is a versioned noise stream: results made with it rerun only if
    its numbers never change (1.15 M normals of 64 robots, a third of them with kicks)."""
    src = P.ParallelNoise(np.arange(64), True, True, np.arange(64) % 3 == 0)
    h = hashlib.sha256()
    for z in (src.take_wheel(3000), src.take_ir(3000), src.take_kick(3000)):
        h.update(z.tobytes())
    assert h.hexdigest() == _PINNED_STREAM


def test_a_robots_numbers_depend_on_its_seed_alone():
    """The same seed gives the same rows in any batch, at any position, taken in any pieces."""
    a = P.ParallelNoise([5, 6, 9], True, True, [False, True, False])
    b = P.ParallelNoise([6], True, True, [True])
    parts = np.concatenate([a.take_ir(3), a.take_ir(1), a.take_ir(6)], axis=1)
    np.testing.assert_array_equal(parts[1], b.take_ir(10)[0])
    np.testing.assert_array_equal(a.take_wheel(4)[1], b.take_wheel(4)[0])
    np.testing.assert_array_equal(a.take_kick(4)[1], b.take_kick(4)[0])
    assert not a.take_kick(2)[0].any()  # robots without kicks draw none
    assert not np.array_equal(parts[0], parts[2])


def test_off_streams_are_zero_dummies():
    src = P.ParallelNoise([1, 2], wheel_on=False, ir_on=True, kick_on=[False, False])
    assert src.take_wheel(5).shape == (2, 1, 2) and not src.take_wheel(5).any()
    assert src.take_kick(5).shape == (2, 1, 3)


def test_bad_seeds_and_sources_are_refused():
    with pytest.raises(ValueError, match=r"\[0, 2\*\*64\)"):
        P.ParallelNoise([-1], True, True, [False])
    with pytest.raises(ValueError, match="kick_on has 1 entries for 2 robots"):
        P.ParallelNoise([1, 2], True, True, [False])
    with pytest.raises(ValueError, match="'exact', 'fast', 'parallel'"):
        make_noise("philox", 2, 0, None, NoiseModel(), np.zeros((2, 10)))


def test_episodes_do_not_depend_on_chunking_or_batch():
    """run_episodes with the parallel source: an episode's result is fixed by its seed,
    whatever the chunk size or the other episodes beside it."""
    maze = load_world("thesis_maze")
    ff = FFNN(2)
    g = np.random.default_rng(3).uniform(-1, 1, (6, ff.n_weights))
    seeds = np.arange(100, 112).reshape(6, 2)
    kw = dict(epochs=2, steps=120, seeds=seeds, terminate_on_contact=False, noise_source="parallel")
    whole = run_episodes(maze, ff, g, **kw)
    chunked = run_episodes(maze, ff, g, chunk_robots=8, **kw)
    np.testing.assert_array_equal(whole.per_epoch, chunked.per_epoch)
    np.testing.assert_array_equal(whole.stats.final_pose, chunked.stats.final_pose)
    alone = run_episodes(
        maze, ff, g[4:5], epochs=2, steps=120, seeds=seeds[4:5], terminate_on_contact=False, noise_source="parallel"
    )
    np.testing.assert_array_equal(alone.stats.final_pose, whole.stats.final_pose[8:10])
    other = run_episodes(
        maze, ff, g, epochs=2, steps=120, seeds=seeds + 1, terminate_on_contact=False, noise_source="parallel"
    )
    assert not np.array_equal(other.stats.final_pose, whole.stats.final_pose)


def test_engine_steps_with_the_parallel_source_repeat_from_the_seed():
    maze = load_world("thesis_maze")
    cmds = np.full((30, 4, 2), 8.0)
    poses = []
    for _ in range(2):
        eng = BatchEngine(maze, n_robots=4, seed=11, noise_source="parallel")
        eng.run(cmds)
        poses.append(eng.pose.copy())
    np.testing.assert_array_equal(*poses)
    assert len({tuple(p) for p in poses[0]}) == 4  # the robots' noise differs


_THREADS_SCRIPT = """
import numpy as np
from khepera_batch import FFNN, run_episodes
from khepera_common.world import load_world
ff = FFNN(2)
g = np.random.default_rng(5).uniform(-1, 1, (40, ff.n_weights))
r = run_episodes(load_world("thesis_maze"), ff, g, epochs=3, steps=150, seed=9, terminate_on_contact=False,
                 noise_source="parallel")
print(r.stats.final_pose.tobytes().hex())
"""


def test_the_same_numbers_with_one_or_two_threads():
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        outs.append(
            subprocess.run(
                [sys.executable, "-c", _THREADS_SCRIPT],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                timeout=300,
            ).stdout
        )
    assert outs[0] == outs[1] and len(outs[0]) > 100
