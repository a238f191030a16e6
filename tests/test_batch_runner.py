"""Episode runner: controllers in the fused loop, fitness accumulators, per-epoch worlds,
and the whole loop against a naive per-robot loop over the pymunk simulator."""

import numpy as np
import pytest

from khepera_batch import (
    ESN,
    FFNN,
    BatchEngine,
    CollisionTime,
    Coverage,
    MinDistance,
    Reservoir,
    TolmanFd,
    WorldSet,
    rollout,
    run_episodes,
)
from khepera_sim.simulator import Simulator
from khepera_common.world import load_world
from test_batch_geometry import cluttered_world


@pytest.fixture(scope="module")
def maze():
    return load_world("thesis_maze")


def braitenberg(hidden=0):
    """An FFNN(0) that wanders: forward bias, turns away from what its front sensors see."""
    w = np.zeros((2, 9))
    w[:, 8] = 0.4
    w[0, [0, 1, 2]] = [3.0, 4.0, 5.0]  # left wheel sped up by obstacles on the left
    w[1, [3, 4, 5]] = [5.0, 4.0, 3.0]
    return w.reshape(-1)


def genomes_for(ctrl, n, seed=0):
    g = np.random.default_rng(seed).uniform(-1, 1, (n, ctrl.n_weights))
    if isinstance(ctrl, FFNN) and ctrl.hidden == 0:
        g[0] = braitenberg()
    return g


CONTROLLERS = [
    FFNN(0),
    FFNN(2),
    FFNN(4),
    FFNN(8),
    ESN(Reservoir.random(30, 0.1, 0.9, seed=1)),
    ESN([Reservoir.random(20, 0.2, 0.8, seed=2), Reservoir.random(20, 0.1, 0.95, seed=3)], readout_inputs=True),
    ESN(Reservoir.random(30, 0.1, 0.9, seed=1), leak=0.3),  # the leaky variant (ours)
    ESN([Reservoir.random(20, 0.2, 0.8, seed=2), Reservoir.random(20, 0.1, 0.95, seed=3)], leak=0.5),
]


@pytest.mark.parametrize(
    "ctrl",
    CONTROLLERS,
    ids=lambda c: type(c).__name__
    + str(getattr(c, "hidden", ""))
    + (f"-leak{c.leak}" if getattr(c, "leak", 1.0) != 1.0 else ""),
)
def test_the_fused_loop_equals_the_engine_stepped_by_the_numpy_controller(maze, ctrl):
    """Kernel controllers (FFNN §3.3.3, ESN) against their numpy references, stepped
    through BatchEngine from Python: same episodes, same statistics."""
    G, K, T = 6, 2, 120
    genomes = genomes_for(ctrl, G)
    res_of = np.arange(G) % 2 if isinstance(ctrl, ESN) and len(ctrl.reservoirs) == 2 else None
    seeds = np.arange(G * K).reshape(G, K) + 500
    fit = TolmanFd(entry=[1.5, 1.0], target=[0.5, 0.5])
    res = run_episodes(maze, ctrl, genomes, epochs=K, steps=T, fitness=fit, seeds=seeds, res_of=res_of)
    gen_of = np.repeat(np.arange(G), K)
    policy = ctrl.policy(genomes, gen_of, res_of) if isinstance(ctrl, ESN) else ctrl.policy(genomes, gen_of)
    eng = BatchEngine(maze, seeds=seeds.reshape(-1), terminate_on_contact=True)
    ref_fit, ref = rollout(eng, policy, T, fit)
    np.testing.assert_array_equal(res.stats.steps_run, ref.steps_run)
    np.testing.assert_array_equal(res.stats.first_contact_step, ref.first_contact_step)
    np.testing.assert_allclose(res.stats.final_pose, ref.final_pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.per_epoch.reshape(-1), ref_fit, rtol=1e-12)
    assert len(set(res.stats.steps_run)) > 1  # episodes of different lengths


def coverage_cells(xy, bounds, cells):
    fx = (xy[:, 0] - bounds[0]) / (bounds[2] - bounds[0]) * cells[0]
    fy = (xy[:, 1] - bounds[1]) / (bounds[3] - bounds[1]) * cells[1]
    ok = (fx >= 0) & (fy >= 0) & (fx < cells[0]) & (fy < cells[1])
    return set((fx[ok].astype(int) * cells[1] + fy[ok].astype(int)).tolist())


def test_the_runner_equals_a_naive_loop_over_the_pymunk_simulator(maze):
    """The whole evaluation (FFNN controller, thesis coverage fitness on a 20 x 20 grid,
    episode ended at the first collision) against the reference simulator stepped one
    robot at a time with the numpy controller: same coverage, same collision step."""
    ctrl, G, K, T = FFNN(0), 3, 2, 150
    genomes = genomes_for(ctrl, G, seed=4)
    seeds = np.arange(G * K).reshape(G, K) + 900
    res = run_episodes(maze, ctrl, genomes, epochs=K, steps=T, fitness=Coverage((20, 20)), seeds=seeds)
    bounds = maze.bounds
    for g in range(G):
        for k in range(K):
            sim = Simulator(maze, seed=int(seeds[g, k]))
            pol = ctrl.policy(genomes[g : g + 1])
            xy, first = [sim.robots[0].pose[:2]], -1
            for t in range(T):
                sim.set_command(0, *pol.step(sim.robots[0].proximity[None])[0])
                sim.step()
                xy.append(sim.robots[0].pose[:2])
                if sim.robots[0].contact:
                    first = t + 1
                    xy.pop()  # the batch robot didn't move on that step
                    break
            e = g * K + k
            assert res.stats.first_contact_step[e] == first
            assert res.stats.steps_run[e] == (first if first > 0 else T)
            explored = coverage_cells(np.array(xy), bounds, (20, 20))
            assert set(np.flatnonzero(res.stats.explored[e]).tolist()) == explored
            assert res.per_epoch[g, k] == pytest.approx((400 - len(explored)) / 400)
    assert res.per_epoch[0].max() < 0.99 and (res.stats.first_contact_step > 0).any()


def test_fitness_values_from_the_recorded_trajectory(maze):
    class Recorded(Coverage):
        record_trajectory = True

    ctrl, T = FFNN(0), 200
    genomes = np.array([braitenberg(), genomes_for(ctrl, 2, seed=9)[1]])
    target = np.array([0.5, 1.5])
    res = run_episodes(maze, ctrl, genomes, epochs=2, steps=T, fitness=Recorded((10, 7)), seed=3)
    traj = res.stats.trajectory
    for e in range(4):
        n = res.stats.steps_run[e]
        cells = coverage_cells(traj[e, : n + 1, :2], maze.bounds, (10, 7))
        assert set(np.flatnonzero(res.stats.explored[e]).tolist()) == cells
        np.testing.assert_array_equal(traj[e, n], res.stats.final_pose[e])
    np.testing.assert_allclose(res.per_epoch.reshape(-1), (70 - res.stats.n_explored) / 70)
    np.testing.assert_allclose(res.fitness, res.per_epoch.mean(axis=1))
    # The same episodes (same seed) give the other fitnesses.
    md = run_episodes(maze, ctrl, genomes, epochs=2, steps=T, fitness=MinDistance(target), seed=3)
    for e in range(4):
        n = res.stats.steps_run[e]
        want = np.hypot(*(traj[e, 1 : n + 1, :2] - target).T).min() if n else np.inf
        assert md.per_epoch.reshape(-1)[e] == pytest.approx(want, abs=1e-12)
    ct = run_episodes(maze, ctrl, genomes, epochs=2, steps=T, fitness=CollisionTime(no_contact=-1.0), seed=3)
    want = np.where(res.stats.first_contact_step > 0, res.stats.first_contact_step, -1.0)
    np.testing.assert_array_equal(ct.per_epoch.reshape(-1), want)
    fd = run_episodes(maze, ctrl, genomes, epochs=2, steps=T, fitness=TolmanFd(entry=target, target=[1.0, 1.9]), seed=3)
    d2 = run_episodes(maze, ctrl, genomes, epochs=2, steps=T, fitness=MinDistance([1.0, 1.9]), seed=3)
    np.testing.assert_allclose(fd.per_epoch, (md.per_epoch + 1) * d2.per_epoch)


def test_each_epoch_in_its_own_world(maze):
    """Tolman-style: K epochs, each with its world (here, for genome g and epoch k the
    world index [g, k]); an episode equals the one run alone in that world."""
    worlds = WorldSet([maze, cluttered_world()])
    ctrl, G, K, T = FFNN(0), 2, 3, 80
    genomes = genomes_for(ctrl, G, seed=1)
    wi = np.array([[0, 1, 1], [1, 0, 1]])
    seeds = np.arange(G * K).reshape(G, K) + 7
    res = run_episodes(worlds, ctrl, genomes, epochs=K, steps=T, world_index=wi, seeds=seeds)
    np.testing.assert_array_equal(res.stats.world_index, wi.reshape(-1))
    for g in range(G):
        for k in range(K):
            alone = run_episodes(
                worlds.worlds[wi[g, k]], ctrl, genomes[g : g + 1], steps=T, seeds=seeds[g : g + 1, k : k + 1]
            )
            np.testing.assert_array_equal(alone.stats.final_pose[0], res.stats.final_pose[g * K + k])
            assert alone.per_epoch[0, 0] == res.per_epoch[g, k]
    # A (K,) world index and (K, 3) starts apply to every genome.
    starts = np.array([worlds.starts[0], worlds.starts[1], [0.15, 0.6, 1.0]])
    res2 = run_episodes(worlds, ctrl, genomes, epochs=K, steps=T, world_index=[0, 1, 1], starts=starts, seeds=seeds)
    np.testing.assert_array_equal(res2.stats.world_index, [0, 1, 1, 0, 1, 1])
    alone = run_episodes(worlds.worlds[1], ctrl, genomes[1:], steps=T, starts=starts[2:], seeds=seeds[1:, 2:])
    np.testing.assert_array_equal(alone.stats.final_pose[0], res2.stats.final_pose[5])


def test_without_termination_episodes_run_to_the_end_and_count_contacts(maze):
    ctrl = FFNN(2)
    genomes = genomes_for(ctrl, 8, seed=2)
    res = run_episodes(maze, ctrl, genomes, steps=100, terminate_on_contact=False, seed=1)
    assert (res.stats.steps_run == 100).all()
    hit = res.stats.first_contact_step > 0
    assert hit.any() and (res.stats.n_contacts[hit] >= 1).all() and res.stats.n_contacts.max() > 1
    term = run_episodes(maze, ctrl, genomes, steps=100, terminate_on_contact=True, seed=1)
    np.testing.assert_array_equal(term.stats.first_contact_step, res.stats.first_contact_step)
    assert (term.stats.n_contacts <= 1).all()


def test_results_do_not_depend_on_chunking_and_fast_noise_repeats(maze):
    ctrl = ESN(Reservoir.random(10, 0.2, 0.9, seed=0))
    genomes = genomes_for(ctrl, 5, seed=3)
    a = run_episodes(maze, ctrl, genomes, epochs=2, steps=60, seed=4)
    b = run_episodes(maze, ctrl, genomes, epochs=2, steps=60, seed=4, chunk_robots=3)
    np.testing.assert_array_equal(a.stats.final_pose, b.stats.final_pose)
    f1 = run_episodes(maze, ctrl, genomes, epochs=2, steps=60, seed=4, noise_source="fast")
    f2 = run_episodes(maze, ctrl, genomes, epochs=2, steps=60, seed=4, noise_source="fast")
    np.testing.assert_array_equal(f1.stats.final_pose, f2.stats.final_pose)
    assert not np.array_equal(f1.stats.final_pose, a.stats.final_pose)
    c = run_episodes(maze, ctrl, genomes, epochs=2, steps=60, seed=5)
    assert not np.array_equal(c.stats.final_pose, a.stats.final_pose)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(genomes=np.zeros((3, 17))), r"genomes must have shape \(G, 18\) for this controller, got \(3, 17\)"),
        (
            dict(world_index=[0, 0]),
            r"world_index must have shape \(3,\) or \(2, 3\) for 2 genomes x 3 epochs, got \(2,\)",
        ),
        (dict(starts=np.zeros((2, 3))), r"starts must have shape \(3, 3\) or \(2, 3, 3\) .* got \(2, 3\)"),
        (dict(seeds=np.zeros((3, 2), dtype=int)), r"seeds must have shape \(3,\) or \(2, 3\) .* got \(3, 2\)"),
        (dict(fitness=MinDistance(np.zeros((4, 2)))), r"targets must have shape \(P, 2\) or \(1, P, 2\) for 1 worlds"),
        (dict(epochs=0), "epochs must be >= 1"),
        (dict(disturbance=[None]), "1 disturbances given for 6 robots"),
    ],
)
def test_runner_errors_name_the_sizes(maze, kwargs, message):
    args = dict(genomes=np.zeros((2, 18)), epochs=3, steps=5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        run_episodes(maze, FFNN(0), **args)


def test_controller_errors():
    with pytest.raises(ValueError, match=r"inputs must have shape \(2, 8\) for 2 genomes, got \(3, 8\)"):
        FFNN(2).forward(np.zeros((2, 24)), np.zeros((3, 8)))
    with pytest.raises(ValueError, match="hidden must be an integer >= 0"):
        FFNN(-1)
    with pytest.raises(ValueError, match="reservoirs of one size"):
        ESN([Reservoir.random(10), Reservoir.random(12)])
    with pytest.raises(ValueError, match="res_of has 1 entries for 2 genomes"):
        ESN(Reservoir.random(5)).kernel_args(np.zeros((2, 12)), res_of=[0])
    assert [FFNN(h).n_weights for h in (0, 2, 4, 8)] == [18, 24, 46, 90]  # thesis §3.3.3
    assert ESN(Reservoir.random(100)).n_weights == 202


def test_reservoir_has_the_asked_density_and_spectral_radius():
    res = Reservoir.random(200, 0.1, 0.9, seed=4)
    assert abs((res.w != 0).mean() - 0.1) < 0.01
    assert np.abs(np.linalg.eigvals(res.w)).max() == pytest.approx(0.9, rel=1e-9)
    assert np.abs(res.w_in).max() <= 1.0
    np.testing.assert_array_equal(Reservoir.random(50, seed=1).w, Reservoir.random(50, seed=1).w)


def test_a_leak_changes_the_episodes_and_a_bad_one_is_refused(maze):
    res = Reservoir.random(30, 0.1, 0.9, seed=1)
    g = genomes_for(ESN(res), 4)
    a = run_episodes(maze, ESN(res), g, steps=100, terminate_on_contact=False, seed=3)
    b = run_episodes(maze, ESN(res, leak=0.2), g, steps=100, terminate_on_contact=False, seed=3)
    assert not np.array_equal(a.stats.final_pose, b.stats.final_pose)
    for bad in (0.0, 1.5, float("nan"), "0.5"):
        with pytest.raises(ValueError, match="leak must be a number in"):
            ESN(res, leak=bad)
