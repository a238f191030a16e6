"""seeding.robot_rngs builds the simulator's generators (spawn_robot_rngs) exactly."""

import numpy as np
import pytest

from khepera_batch import seeding
from khepera_sim.simulator import spawn_robot_rngs

SEEDS = [0, 1, 7, 2**32 - 1, 2**32, 2**63 - 1, 2**64 - 1, 2**64 + 3, 2**127 + 11]


def same_streams(a, b, n=6):
    return all(np.array_equal(x.standard_normal(n), y.standard_normal(n)) for x, y in zip(a, b))


@pytest.mark.parametrize("seed", SEEDS)
def test_one_seed_for_several_robots(seed):
    fast = seeding.robot_rngs([seed] * 4, range(4))
    for b, ref in enumerate(spawn_robot_rngs(seed, 4)):
        assert same_streams(fast[b], ref)


def test_one_seed_per_robot_and_the_slow_path(monkeypatch):
    seeds = np.random.default_rng(3).integers(0, 2**63 - 1, 50)
    fast = seeding.robot_rngs(seeds, [0] * len(seeds))
    monkeypatch.setattr(seeding, "_FAST", False)
    slow = seeding.robot_rngs(seeds, [0] * len(seeds))
    for s, f, w in zip(seeds, fast, slow):
        ref = spawn_robot_rngs(int(s), 1)[0]
        assert same_streams(f, ref)
        assert same_streams(w, spawn_robot_rngs(int(s), 1)[0])


def test_states_equal_numpys_seed_sequence_for_any_entropy():
    rng = np.random.default_rng(0)
    entropy = rng.integers(0, 2**32, (200, 6), dtype=np.uint64).astype(np.uint32)
    got = seeding.pcg64_states(entropy)
    for row, words in zip(entropy, got):
        ss = np.random.SeedSequence([int(v) for v in row[:4]], spawn_key=(int(row[4]), int(row[5])))
        assert np.array_equal(ss.generate_state(4, np.uint64), words)


def test_unused_streams_are_not_built_and_sizes_must_match():
    rngs = seeding.robot_rngs([5, 6], [0, 0], used=(True, True, False))
    assert all(r[2] is None and r[0] is not None for r in rngs)
    with pytest.raises(ValueError, match="2 seeds for 3 spawn keys"):
        seeding.robot_rngs([1, 2], [0, 1, 2])
    assert seeding._fast_path_works()
