"""F_i and F_d of thesis §5.3.2 on hand-made trajectories, the batch engine's accumulators
against them, what a collision does to an epoch, and the semantic success / steps count."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from khepera_experiments.tolman_task import TolmanTask, evaluate, semantic, trajectory_fitness
from khepera_batch import ESN, FFNN, Reservoir, TolmanFd, run_episodes
from khepera_common.tolman import Comb, draw_combs

COMB = Comb(0.2, 0.3)
X, Z = COMB.target, COMB.entry


def test_fi_and_fd_on_hand_made_trajectories():
    start = np.array(COMB.start[:2])
    # standing still: F_i = |start - x*|, F_d = (|start - z*| + 1) F_i
    still = np.repeat(start[None], 5, axis=0)
    fi, fd = trajectory_fitness(still, X, Z)
    assert fi == pytest.approx(np.linalg.norm(start - X))
    assert fd == pytest.approx((np.linalg.norm(start - Z) + 1) * fi)
    # through z* down to x*: both 0
    path = np.array([start, (Z[0], start[1]), Z, (X[0], -0.3), X])
    assert trajectory_fitness(path, X, Z) == (0.0, 0.0)
    # into branch 2, to its bottom: F_i = the branch spacing, F_d adds the corridor pass
    b2 = COMB.branch_x()[1] + COMB.geometry.branch_width_m / 2
    path = np.array([start, (b2, start[1]), (b2, X[1])])
    fi, fd = trajectory_fitness(path, X, Z)
    assert fi == pytest.approx(COMB.geometry.branch_width_m + COMB.dprime_m)
    assert fd == pytest.approx((math.dist((b2, start[1]), Z) + 1) * fi)
    # the local optimum of F_i (§5.3.2): the bottom of branch 2 beats the entry of branch 3
    assert trajectory_fitness(np.array([start, Z]), X, Z)[0] > fi
    # t = 0 (the start) is not counted: minima over t = 1..T
    assert trajectory_fitness(np.array([X, start]), X, Z)[0] == pytest.approx(np.linalg.norm(start - X))


def wanderers(n=6, seed=0):
    esn = ESN(Reservoir.random(30, seed=1))
    g = np.random.default_rng(seed).normal(0, 0.6, (n, esn.n_weights))
    g[:, esn.n] += 1.0  # forward bias on both wheels
    g[:, -1] += 1.0
    return esn, g


@pytest.mark.parametrize("kind", ["fd", "fi"])
def test_the_kernels_minima_equal_the_recorded_trajectories(kind):
    combs = draw_combs(3, seed=2)
    esn, g = wanderers()
    task = TolmanTask(epochs=3, fitness=kind, noise_source="exact")
    res = evaluate(esn, g, combs, 5, task, record=True)
    traj = res.stats.trajectory.reshape(len(g), 3, -1, 3)
    for i in range(len(g)):
        for k, c in enumerate(combs):
            fi, fd = trajectory_fitness(traj[i, k, :, :2], c.target, c.entry)
            assert res.per_epoch[i, k] == pytest.approx(fd if kind == "fd" else fi, abs=1e-12)
    assert np.allclose(res.fitness, res.per_epoch.mean(axis=1))
    assert np.ptp(res.fitness) > 0.01


def test_a_collision_does_not_end_the_epoch():
    """Driven into the wall, the robot is held where it is and the epoch runs on (the
    distances keep being taken); it never enters the wall."""
    ff = FFNN(0)
    g = np.zeros((1, ff.n_weights))
    g[0, 8], g[0, 17] = 1.0, 0.2  # left wheel fast, right slow: curves right into the wall
    res = run_episodes(
        COMB.world(), ff, g, epochs=1, steps=200, fitness=TolmanFd(Z, X), terminate_on_contact=False, seed=1
    )
    st = res.stats
    assert st.first_contact_step[0] > 0 and st.n_contacts[0] > 1
    assert st.steps_run[0] == 200


def fake_runner(traj):
    """A runner that 'runs' the given trajectories (G * M, T + 1, 3)."""

    def run(ws, controller, genomes, epochs, steps, fitness, **kw):
        stats = SimpleNamespace(trajectory=np.asarray(traj, dtype=float), steps_run=np.full(len(traj), steps))
        return SimpleNamespace(
            fitness=np.zeros(len(traj) // epochs), per_epoch=np.zeros((len(traj) // epochs, epochs)), stats=stats
        )

    return run


def test_semantic_success_is_getting_within_half_a_branch_length_and_counts_the_steps():
    eps = COMB.success_radius_m
    T = 10
    start = np.array([0.0, 0.07, 0.0])
    near = np.array([X[0], X[1] + 0.99 * eps, 0.0])  # just inside the disc
    edge_out = np.array([X[0], X[1] + 1.01 * eps, 0.0])  # just outside
    a = np.repeat(start[None], T + 1, axis=0)
    a[7:] = near  # reaches at step 7 and stays
    b = np.repeat(start[None], T + 1, axis=0)
    b[3] = near  # passes at step 3, leaves again
    c = np.repeat(edge_out[None], T + 1, axis=0)  # never inside
    d = np.repeat(near[None], T + 1, axis=0)
    d[1:] = start  # inside only at t = 0: not counted
    combs = [COMB] * 4
    r = semantic(None, np.zeros((1, 1)), combs, 0, TolmanTask(steps=T), runner=fake_runner(np.stack([a, b, c, d])))
    assert r["success"].tolist() == [[True, True, False, False]]
    assert r["steps"].tolist() == [[7, 3, -1, -1]]
    assert r["successes"].tolist() == [2]
    assert r["ends_inside"].tolist() == [1]


def test_first_branch_tells_a_wrong_count_from_no_turn_and_running_on():
    """The semantic test's failure breakdown (khepera_experiments.tolman_task.first_branch)
    on hand-made trajectories in two combs of different d, d'."""
    from khepera_experiments.ch5_eval import branch_counts
    from khepera_experiments.tolman_task import OUT_THE_END, first_branch

    combs = [Comb(0.2, 0.3), Comb(0.28, 0.27)]
    start = np.array(combs[0].start[:2])
    w = combs[0].geometry.branch_width_m

    def into(comb, j, depth=-0.2):  # along the corridor to branch j's middle, then down
        bx = comb.branch_x()[j - 1] + w / 2
        return np.array([start, (bx, start[1]), (bx, 0.0), (bx, depth)])

    def pad(p, n=6):
        return np.concatenate([p, np.repeat(p[-1:], n - len(p), axis=0)])

    end_x = combs[0].branch_x()[-1] + w + combs[0].geometry.tail_m
    cases = [
        (pad(into(combs[0], 3)), 3),
        (pad(into(combs[1], 2)), 2),
        (pad(into(combs[0], 4)), 4),
        (pad(np.array([start, (0.5, start[1]), (0.9, start[1])])), 0),  # never turns
        (pad(np.array([start, (end_x + 0.05, start[1]), (end_x + 0.3, -0.3)])), OUT_THE_END),
        # its front in branch 1's opening but its centre not a body radius past the wall line
        (pad(np.array([start, (combs[0].branch_x()[0] + w / 2, -0.02)])), 0),
    ]
    for path, want in cases:
        for comb in combs[:1] if want != 2 else combs[1:]:
            got = first_branch(path[None], [comb])[0]
            assert got == want, (want, got)
    # the first entered counts, not the deepest: into 2, back out, then into 3
    b2, b3 = (combs[0].branch_x()[k] + w / 2 for k in (1, 2))
    path = np.array([start, (b2, start[1]), (b2, -0.3), (b2, start[1]), (b3, start[1]), (b3, -0.55)])
    assert first_branch(path[None], combs[:1])[0] == 2
    counts = branch_counts([3, 3, 2, 0, OUT_THE_END, 4])
    assert counts == {"1": 0, "2": 1, "3": 2, "4": 1, "none": 1, "out_the_end": 1}
