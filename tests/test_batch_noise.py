"""The batch engine's noise blocks are the pymunk simulator's numbers (noise.py)."""

import numpy as np
import pytest

from khepera_batch.noise import BufferedNoise, ExactNoise, FastNoise
from khepera_sim.simulator import spawn_robot_rngs


@pytest.mark.parametrize("width", [2, 3, 8])
def test_one_block_is_the_same_stream_as_one_call_per_step(width):
    """The claim the engine rests on: standard_normal((T, k)) from a fresh generator
    yields the numbers of T calls of standard_normal(k), in order."""
    for seed in (0, 1, 12345):
        block = np.random.default_rng(seed).standard_normal((57, width))
        rng = np.random.default_rng(seed)
        calls = np.array([rng.standard_normal(width) for _ in range(57)])
        np.testing.assert_array_equal(block, calls)
        out = np.zeros((57, width))
        np.random.default_rng(seed).standard_normal(out=out)
        np.testing.assert_array_equal(out, calls)


def test_blocks_split_anywhere_continue_the_stream():
    rng = np.random.default_rng(7)
    parts = [rng.standard_normal((n, 8)) for n in (1, 5, 13, 2)]
    np.testing.assert_array_equal(np.concatenate(parts), np.random.default_rng(7).standard_normal((21, 8)))


def _on(n, kicks=None):
    return dict(wheel_on=True, ir_on=True, kick_on=np.ones(n, bool) if kicks is None else kicks)


def test_exact_noise_from_seed_is_the_simulators_robots_streams():
    """from_seed(s, B): robot b's rows are what Simulator(n_robots=B, seed=s) draws."""
    src = ExactNoise.from_seed(42, 3, **_on(3))
    wheel, ir, kick = src.take_wheel(4), src.take_ir(5), src.take_kick(4)
    for b, (w_rng, i_rng, k_rng) in enumerate(spawn_robot_rngs(42, 3)):
        np.testing.assert_array_equal(wheel[b], [w_rng.standard_normal(2) for _ in range(4)])
        np.testing.assert_array_equal(ir[b], [i_rng.standard_normal(8) for _ in range(5)])
        np.testing.assert_array_equal(kick[b], [k_rng.standard_normal(3) for _ in range(4)])


def test_exact_noise_from_seeds_is_one_robot_simulators():
    seeds = [5, 9, 5]
    ir = ExactNoise.from_seeds(seeds, **_on(3)).take_ir(3)
    for b, s in enumerate(seeds):
        _, i_rng, _ = spawn_robot_rngs(s, 1)[0]
        np.testing.assert_array_equal(ir[b], [i_rng.standard_normal(8) for _ in range(3)])
    np.testing.assert_array_equal(ir[0], ir[2])
    assert not np.array_equal(ir[0], ir[1])


def test_streams_that_are_off_draw_nothing_and_read_zero():
    src = ExactNoise.from_seed(3, 2, wheel_on=False, ir_on=True, kick_on=[False, True])
    assert src.take_wheel(10).shape == (2, 1, 2) and not src.take_wheel(10).any()
    kick = src.take_kick(4)
    assert not kick[0].any()
    _, _, k_rng = spawn_robot_rngs(3, 2)[1]
    np.testing.assert_array_equal(kick[1], k_rng.standard_normal((4, 3)))


@pytest.mark.parametrize("chunk", [1, 3, 64])
def test_buffered_rows_do_not_depend_on_the_chunk(chunk):
    ref = ExactNoise.from_seed(11, 2, **_on(2)).take_ir(10)
    buf = BufferedNoise(ExactNoise.from_seed(11, 2, **_on(2)), chunk=chunk)
    rows = np.stack([buf.next("ir") for _ in range(10)], axis=1)
    np.testing.assert_array_equal(rows, ref)


def test_fast_noise_repeats_from_its_seed_and_differs_between_seeds():
    a = FastNoise(1, 4, **_on(4)).take_ir(6)
    b = FastNoise(1, 4, **_on(4)).take_ir(6)
    c = FastNoise(2, 4, **_on(4)).take_ir(6)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (4, 6, 8) and not np.array_equal(a, c)


def test_kick_flags_must_match_the_robots():
    with pytest.raises(ValueError, match="3 entries for 2 robots"):
        ExactNoise(spawn_robot_rngs(0, 2), True, True, [True, False, True])


def test_exact_noise_is_the_same_on_any_number_of_threads():
    """The robots are filled in groups by several threads (ExactNoise._take); robot b's
    rows are still those of its own generators, whatever the thread count, block after block."""
    n = 70  # groups of at least 16 robots: 1, 2 and 4 groups below
    kicks = np.arange(n) % 3 == 0
    blocks = {}
    for threads in (1, 2, 5):
        src = ExactNoise.from_seed(8, n, **_on(n, kicks))
        src.threads = threads
        blocks[threads] = [src.take_ir(6), src.take_wheel(5), src.take_kick(4), src.take_ir(3)]
    for threads in (2, 5):
        for a, b in zip(blocks[1], blocks[threads]):
            np.testing.assert_array_equal(a, b)
    rngs = spawn_robot_rngs(8, n)
    for b in (0, 17, 35, 69):
        w_rng, i_rng, k_rng = rngs[b]
        np.testing.assert_array_equal(blocks[5][0][b], i_rng.standard_normal((6, 8)))
        np.testing.assert_array_equal(blocks[5][3][b], i_rng.standard_normal((3, 8)))
        np.testing.assert_array_equal(blocks[5][1][b], w_rng.standard_normal((5, 2)))
        expect = k_rng.standard_normal((4, 3)) if kicks[b] else np.zeros((4, 3))
        np.testing.assert_array_equal(blocks[5][2][b], expect)
