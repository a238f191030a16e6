"""The batch engine against the pymunk reference simulator: same world, commands and
seeds -> same poses (1e-9 m), proximity values, encoders and contact flag up to the first
contact; after it, the documented difference (the batch robot doesn't move, the pymunk
robot slides)."""

import numpy as np
import pytest

from khepera_batch import BatchEngine
from khepera_common.disturbances import Disturbance
from khepera_common.geometry import circle_clearance
from khepera_common.model import DEFAULT_MODEL, NoiseModel
from khepera_sim.simulator import Simulator
from khepera_common.world import load_world, world_from_dict
from test_batch_geometry import cluttered_world

R = DEFAULT_MODEL.body_radius_m
QUIET = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)


def wander_commands(rng, n_steps):
    """Piecewise constant commands in [-20, 20], mostly forward, changing every 5-30 steps."""
    out, t = np.zeros((n_steps, 2)), 0
    while t < n_steps:
        span = rng.integers(5, 30)
        out[t : t + span] = rng.integers(-8, 21, 2) if rng.random() < 0.8 else rng.integers(-20, 21, 2)
        t += span
    return out


def clearance_of(world, xy):
    c, r = world.circle_obstacles
    return float(circle_clearance(np.asarray(xy)[None], R, world.segments, world.quads, c, r)[0])


def run_pair(world, seeds, commands, stop_early=None, **kw):
    """Step one BatchEngine of B robots and B one-robot Simulators with the same commands
    (T, B, 2); compare every step until each robot's first contact. Returns the number of
    steps compared per robot and the step (1-based) of each one's first contact (0: none)."""
    B, T = len(seeds), len(commands)
    eng = BatchEngine(world, seeds=seeds, **kw)
    sims = [Simulator(world, seed=int(s), **kw) for s in seeds]
    compared, first = np.zeros(B, dtype=int), np.zeros(B, dtype=int)
    done = np.zeros(B, dtype=bool)
    for b, sim in enumerate(sims):
        np.testing.assert_array_equal(eng.proximity[b], sim.robots[0].proximity)
    for t in range(T):
        eng.step(commands[t])
        for b, sim in enumerate(sims):
            if done[b]:
                continue
            sim.set_command(0, *commands[t, b])
            sim.step()
            rob = sim.robots[0]
            assert eng.contact[b] == rob.contact, f"robot {b} step {t + 1}: contact flags differ"
            if rob.contact:
                first[b], done[b] = t + 1, True
                continue
            if stop_early is not None and stop_early(sim):
                done[b] = True
                continue
            np.testing.assert_allclose(eng.pose[b], rob.pose, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(eng.proximity[b], rob.proximity)
            np.testing.assert_array_equal(eng.encoders[b], rob.encoders)
            np.testing.assert_allclose(eng.executed_units[b], rob.executed_units, rtol=0, atol=1e-12)
            compared[b] = t + 1
    return compared, first


@pytest.mark.parametrize("world_name", ["thesis_maze", "cluttered"])
def test_same_poses_and_readings_until_the_first_contact(world_name):
    world = cluttered_world() if world_name == "cluttered" else load_world(world_name)
    rng = np.random.default_rng(5)
    seeds = [11, 12, 13, 14, 15, 16]
    commands = np.stack([wander_commands(rng, 250) for _ in seeds], axis=1)
    compared, first = run_pair(world, seeds, commands)
    assert (first > 0).sum() >= 3, "most robots should reach a contact (the flag is compared there)"
    assert compared.sum() > 300


def test_same_until_contact_with_calibration_wear_and_kicks():
    """Disturbances of ch. 3 (offset, logarithmic wear, kicks) act the same way. A kick's
    slide into a wall is where the two may part (the batch engine drops it): the
    comparison stops for a robot once the pymunk robot ends a step overlapping."""
    world = load_world("thesis_maze")
    dist = Disturbance(
        offset_left_units=-1.0,
        wear_right_units=-2.0,
        wear_tau_s=2.0,
        wear_time_to_threshold_s=15.0,
        kick_rate_hz=1.0,
        kick_heading_sd_rad=0.1,
        kick_slide_sd_m=0.002,
    )
    rng = np.random.default_rng(8)
    seeds = [21, 22, 23]
    commands = np.stack([wander_commands(rng, 200) for _ in seeds], axis=1)

    def parted(sim):
        return clearance_of(world, sim.robots[0].pose[:2]) < 0

    compared, first = run_pair(world, seeds, commands, stop_early=parted, disturbance=dist)
    assert compared.min() > 10 and compared.sum() > 100


def test_after_contact_the_batch_robot_keeps_its_place_and_turns():
    """The documented post-contact difference (thesis A.1, RSK: 'movements if possible'):
    driven on into a wall, the batch robot stays where it was when the contact came (short
    of the wall by less than a step) and turns on the spot by the commanded rotation until
    its arc is free again; the pymunk robot goes up to the wall and slides along it."""
    world = load_world("go_forward")
    start = np.array([[0.5, 0.5, np.pi]])  # heading for the wall at x = 0.02 m
    eng = BatchEngine(world, poses=start, noise=QUIET)
    sim = Simulator(world, poses=start, noise=QUIET)
    blocked = 0
    for t in range(80):
        cmd = np.array([20.0, 20.0]) if t < 40 else np.array([15.0, 20.0])
        before = eng.pose[0].copy()
        eng.step(cmd[None])
        sim.set_command(0, *cmd)
        sim.step()
        if eng.first_contact_step[0] == t + 1:  # the first contact comes together
            assert sim.robots[0].contact and eng.first_contact_step[0] == t + 1
        if eng.contact[0]:
            blocked += 1
            np.testing.assert_array_equal(eng.pose[0, :2], before[:2])
            omega = (cmd[1] - cmd[0]) * DEFAULT_MODEL.speed_unit_m_s / DEFAULT_MODEL.wheel_base_m
            assert eng.pose[0, 2] == pytest.approx(before[2] + omega * 0.1, abs=1e-12)
        if t == 39:
            step_m = 20 * DEFAULT_MODEL.speed_unit_m_s * 0.1
            assert 0 < clearance_of(world, eng.pose[0, :2]) < step_m  # short of the wall
            assert abs(clearance_of(world, sim.robots[0].pose[:2])) < 2e-3  # up to the wall
            assert eng.pose[0, 1] == 0.5 and eng.pose[0, 2] == np.pi
    assert eng.first_contact_step[0] > 0 and blocked > 20
    assert eng.pose[0, 1] != 0.5  # turned, then drove off along the wall
    assert abs(sim.robots[0].pose[1] - 0.5) > 0.01  # pymunk's slid along it


def test_a_post_passed_within_one_step_is_a_contact():
    """At 127 units a robot moves 10 cm per step: it could jump over a 2 cm post. Both
    engines check the commanded arc at the substep poses, so both flag the contact; the
    batch robot stays put, pymunk's is deflected (the documented post-contact difference)."""
    world = world_from_dict(
        {
            "name": "post",
            "unit_m": 1.0,
            "boxes": [
                [-1, -1, 1, -0.98, 0],
                [-1, 0.98, 1, 1, 0],
                [-1, -1, -0.98, 1, 0],
                [0.98, -1, 1, 1, 0],
                [-0.01, -0.02, 0.01, 0.0, 0],
            ],
        }
    )
    start = np.array([[-0.05, 0.03, 0.0]])
    eng = BatchEngine(world, poses=start, noise=QUIET)
    sim = Simulator(world, poses=start, noise=QUIET, speed_limit_units=127)
    end = start[0, :2] + [127 * DEFAULT_MODEL.speed_unit_m_s * 0.1, 0]
    assert clearance_of(world, end) > 0 and clearance_of(world, [0.0, 0.03]) < 0
    eng.step([[127, 127]])
    sim.set_command(0, 127, 127)
    sim.step()
    assert eng.contact[0] and sim.robots[0].contact
    np.testing.assert_array_equal(eng.pose[0], start[0])
    assert np.abs(sim.robots[0].pose[:2] - end).max() > 1e-3  # pymunk's robot was deflected


def test_the_batch_robot_never_enters_an_obstacle():
    world = cluttered_world()
    rng = np.random.default_rng(2)
    B = 40
    poses = np.column_stack([np.full(B, 0.15), np.full(B, 0.15), np.linspace(-np.pi, np.pi, B)])
    eng = BatchEngine(world, n_robots=B, seed=3, poses=poses)
    c, r = world.circle_obstacles
    contacts = 0
    for t in range(300):
        eng.step(rng.integers(-20, 21, (B, 2)) if t % 10 == 0 else eng.executed_units.round())
        contacts += eng.contact.sum()
        clear = circle_clearance(eng.pose[:, :2], R, world.segments, world.quads, c, r)
        assert clear.min() >= -1e-9
    assert contacts > 50


def test_one_seed_for_all_robots_is_a_several_robot_simulator():
    """BatchEngine(seed=s, n_robots=B) draws robot b's numbers as Simulator(seed=s,
    n_robots=B) does; two robots kept far apart (pymunk's see and touch each other)."""
    world = load_world("go_forward")
    poses = np.array([[0.4, 0.4, 0.3], [1.1, 1.1, -2.8]])
    eng = BatchEngine(world, poses=poses, seed=77)
    sim = Simulator(world, poses=poses, seed=77)
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(eng.proximity, [r.proximity for r in sim.robots])
    for _ in range(40):
        cmd = rng.integers(0, 11, (2, 2)).astype(float)
        eng.step(cmd)
        for b in range(2):
            sim.set_command(b, *cmd[b])
        sim.step()
        assert np.hypot(*(eng.pose[0, :2] - eng.pose[1, :2])) > 0.4 and not eng.contact.any()
        np.testing.assert_allclose(eng.pose, [r.pose for r in sim.robots], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(eng.proximity, [r.proximity for r in sim.robots])
