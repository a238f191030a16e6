"""BatchEngine: shapes and errors, seeds, per-robot worlds, early termination."""

import numpy as np
import pytest

from khepera_batch import BatchEngine, WorldSet
from khepera_common.disturbances import Disturbance
from khepera_common.model import NoiseModel
from khepera_common.world import load_world
from test_batch_geometry import cluttered_world


@pytest.fixture(scope="module")
def maze():
    return load_world("thesis_maze")


def drive(eng, commands):
    for c in commands:
        eng.step(c)
    return eng.pose.copy(), eng.proximity.copy()


@pytest.mark.parametrize("shape", [(3, 2), (4, 3), (2,), (4, 2, 1)])
def test_commands_of_the_wrong_shape_name_both_sizes(maze, shape):
    eng = BatchEngine(maze, n_robots=4)
    with pytest.raises(ValueError, match=r"shape \(4, 2\) for 4 robots, got \(" + ", ".join(map(str, shape))):
        eng.step(np.zeros(shape))


def test_non_finite_commands_are_refused_and_change_nothing(maze):
    eng = BatchEngine(maze, n_robots=2)
    pose = eng.pose.copy()
    with pytest.raises(ValueError, match="finite"):
        eng.step([[1.0, np.nan], [0.0, 0.0]])
    np.testing.assert_array_equal(eng.pose, pose)
    assert eng.step_count == 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_robots=3, world_index=[0, 0]), "world_index has 2 entries but n_robots says 3"),
        (dict(n_robots=3, seeds=[1, 2]), "seeds has 2 entries but n_robots says 3"),
        (dict(world_index=[0, 0, 0], seeds=[1, 2]), "seeds has 2 entries but world_index says 3"),
        (dict(n_robots=2, poses=np.zeros((3, 3)) + [1.05, 0.95, 0]), "poses has 3 entries but n_robots says 2"),
        (dict(n_robots=2, disturbance=[Disturbance()] * 3), "disturbance has 3 entries but n_robots says 2"),
        (dict(poses=np.zeros((2, 2))), r"poses must have shape \(2, 3\) for 2 robots, got \(2, 2\)"),
        (dict(n_robots=2, world_index=[0, 1]), r"world_index must be in \[0, 1\) for 1 worlds"),
        (dict(n_robots=1, speed_limit_units=200), "speed limit"),
        (dict(n_robots=1, noise_source="quantum"), "noise_source"),
    ],
)
def test_constructor_errors_name_the_sizes(maze, kwargs, message):
    with pytest.raises(ValueError, match=message):
        BatchEngine(maze, **kwargs)


def test_a_start_pose_in_a_wall_is_refused(maze):
    with pytest.raises(ValueError, match="start pose of robot 1 .* overlaps an obstacle of world 'thesis_maze'"):
        BatchEngine(maze, poses=[[1.05, 0.95, 0.0], [0.01, 1.0, 0.0]])


def test_same_seed_same_run_other_seed_other_run(maze):
    cmds = np.tile([[6.0, 9.0]], (30, 3, 1))
    a = drive(BatchEngine(maze, n_robots=3, seed=5), cmds)
    b = drive(BatchEngine(maze, n_robots=3, seed=5), cmds)
    c = drive(BatchEngine(maze, n_robots=3, seed=6), cmds)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # The three robots start alike but draw their own noise.
    assert not np.array_equal(a[0][0], a[0][1])


def test_reset_repeats_the_run_and_takes_a_new_seed(maze):
    cmds = np.tile([[4.0, 7.0]], (20, 2, 1))
    eng = BatchEngine(maze, n_robots=2, seed=1)
    first = drive(eng, cmds)
    eng.reset()
    np.testing.assert_array_equal(drive(eng, cmds)[0], first[0])
    eng.reset(seeds=[1, 2])
    other = drive(eng, cmds)[0]
    assert not np.array_equal(other, first[0])
    with pytest.raises(ValueError, match="seeds has 3 entries for 2 robots"):
        eng.reset(seeds=[1, 2, 3])


def test_robots_in_their_own_worlds_behave_as_in_one_world_engines(maze):
    """Per-robot worlds: robot b of a mixed engine equals the robot of an engine that has
    only its world (same seed, start and commands)."""
    worlds = [maze, cluttered_world(), load_world("arena")]
    idx = np.array([1, 0, 2, 1, 0])
    seeds = np.arange(5) + 40
    rng = np.random.default_rng(0)
    cmds = rng.integers(-5, 21, (60, 5, 2)).astype(float)
    mixed = BatchEngine(WorldSet(worlds), world_index=idx, seeds=seeds)
    pose, prox = drive(mixed, cmds)
    for b in range(5):
        alone = BatchEngine(worlds[idx[b]], seeds=seeds[b : b + 1])
        p, q = drive(alone, cmds[:, b : b + 1])
        np.testing.assert_array_equal(pose[b], p[0])
        np.testing.assert_array_equal(prox[b], q[0])
    assert mixed.first_contact_step.max() > 0  # the worlds were felt


def test_each_robot_starts_at_its_worlds_start(maze):
    worlds = WorldSet([maze, cluttered_world()])
    eng = BatchEngine(worlds, world_index=[1, 0, 1])
    np.testing.assert_allclose(eng.pose, [worlds.starts[1], worlds.starts[0], worlds.starts[1]])


def test_evaluation_mode_ends_a_robots_episode_at_its_first_contact(maze):
    """Thesis §3.3.4: a robot that collides is stopped for good; the others go on."""
    poses = np.array([[1.05, 0.95, 0.0], [1.05, 0.95, np.pi / 2]])  # robot 0 drives into the box ahead
    eng = BatchEngine(maze, poses=poses, terminate_on_contact=True, noise=NoiseModel(wheel_sd_units=0.0))
    free = BatchEngine(maze, poses=poses, terminate_on_contact=False, noise=NoiseModel(wheel_sd_units=0.0))
    cmds = np.array([[[20.0, 18.0], [3.0, -3.0]]] * 80)
    frozen = None
    for t, c in enumerate(cmds):
        eng.step(c)
        free.step(c)
        if eng.first_contact_step[0] == t + 1:
            frozen = eng.pose[0].copy()
        if frozen is not None:
            np.testing.assert_array_equal(eng.pose[0], frozen)
            assert not eng.active[0]
            assert eng.contact[0] == (eng.first_contact_step[0] == t + 1)  # flagged once
    assert frozen is not None and eng.active[1]
    assert eng.first_contact_step[0] == free.first_contact_step[0]
    assert free.pose[0, 2] != frozen[2]  # the non-terminating one goes on turning
    np.testing.assert_array_equal(eng.pose[1], free.pose[1])


def test_encoders_count_the_command_not_the_disturbance(maze):
    """As on the robot (disturbances.py): a calibration offset moves the wheel, not the
    encoder count."""
    quiet = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)
    d = Disturbance(offset_left_units=-2.0)
    eng = BatchEngine(maze, n_robots=2, disturbance=[Disturbance(), d], noise=quiet)
    for _ in range(10):
        eng.step([[5.0, 5.0], [5.0, 5.0]])
    np.testing.assert_array_equal(eng.encoders, [[500, 500], [500, 500]])
    np.testing.assert_array_equal(eng.executed_units, [[5.0, 5.0], [3.0, 5.0]])
    assert eng.pose[1, 2] > 0 and eng.pose[0, 2] == 0.0


def test_commands_are_clamped_and_rounded_like_the_robot(maze):
    quiet = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)
    eng = BatchEngine(maze, n_robots=2, noise=quiet, speed_limit_units=10)
    eng.step([[2.4, 2.6], [-30.0, 99.0]])
    np.testing.assert_array_equal(eng.executed_units, [[2.0, 3.0], [-10.0, 10.0]])


@pytest.mark.parametrize("terminate", [False, True])
def test_run_equals_steps_one_by_one(maze, terminate):
    """BatchEngine.run(commands) gives the numbers of len(commands) calls of step(),
    including across the noise buffer's refills and mixed with step() calls."""
    rng = np.random.default_rng(4)
    cmds = rng.integers(-5, 21, (150, 6, 2)).astype(float)
    a = BatchEngine(maze, n_robots=6, seed=9, terminate_on_contact=terminate, disturbance=Disturbance(kick_rate_hz=0.5))
    b = BatchEngine(maze, n_robots=6, seed=9, terminate_on_contact=terminate, disturbance=Disturbance(kick_rate_hz=0.5))
    for c in cmds:
        a.step(c)
    b.step(cmds[0])
    traj = b.run(cmds[1:100], record=True)
    b.run(cmds[100:])
    for name in ("pose", "encoder_pulses", "first_contact_step", "active", "ir_distance_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.proximity, b.proximity)
    assert a.step_count == b.step_count == 150 and traj.shape == (6, 99, 3)
    assert (a.first_contact_step > 0).any()
    with pytest.raises(ValueError, match=r"shape \(T, 6, 2\) for 6 robots, got \(5, 2\)"):
        b.run(np.zeros((5, 2)))
