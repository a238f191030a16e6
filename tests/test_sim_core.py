"""Unit tests of the khepera_sim core: kinematics, sensors, seeds, disturbances, collisions."""

import math

import numpy as np
import pytest

from khepera_common.disturbances import Disturbance, kick_threshold, wear_fraction, wheel_offsets_units
from khepera_common.geometry import ray_segments
from khepera_common.ir_sensor import distance_from_reading, reading_from_distance, reflected_value
from khepera_common.kinematics import integrate_pose
from khepera_common.model import DEFAULT_MODEL, NoiseModel
from khepera_common.odometry import OdometryState, counter_delta, odometry_step
from khepera_sim.sensors import ir_distances
from khepera_sim.simulator import COLLISION_SLOP_M, Simulator
from khepera_common.world import load_world, world_from_dict

QUIET = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)
# The manual's curve (doc/khepera_ii.md), typed here independently of the model module.
MANUAL_CURVE_MM = [
    (1023, 8),
    (1000, 10),
    (450, 20),
    (275, 30),
    (190, 40),
    (150, 50),
    (125, 60),
    (110, 70),
    (100, 80),
    (90, 90),
    (80, 100),
]


def open_world(**extra):
    data = {
        "unit_m": 1.0,
        "boxes": [[-1, -1, 3, -0.98, 0], [-1, 2.98, 3, 3, 0], [-1, -1, -0.98, 3, 0], [2.98, -1, 3, 3, 0]],
    }
    data.update(extra)
    return world_from_dict(data)


def run(sim, left, right, steps):
    sim.set_command(0, left, right)
    for _ in range(steps):
        sim.step()
    return sim.robots[0].pose.copy()


# --- kinematics --------------------------------------------------------------------
def test_ten_units_for_one_second_is_80_mm():
    pose = integrate_pose(np.zeros(3), 0.08, 0.08, DEFAULT_MODEL.wheel_base_m, 1.0)
    assert pose == pytest.approx([0.080, 0.0, 0.0], abs=1e-15)


def test_turn_in_place_rate_and_arc_radius():
    L = DEFAULT_MODEL.wheel_base_m
    pose = integrate_pose(np.zeros(3), -0.04, 0.04, L, 1.0)
    assert pose[:2] == pytest.approx([0, 0], abs=1e-15)
    assert pose[2] == pytest.approx(0.08 / L)
    # vl = 0: the robot pivots on its left wheel, its centre on a circle of radius L/2.
    p = integrate_pose(np.zeros(3), 0.0, 0.08, L, 0.5)
    assert math.hypot(p[0], p[1] - L / 2) == pytest.approx(L / 2, rel=1e-12)
    assert p[2] == pytest.approx(0.08 * 0.5 / L)


def test_exact_arc_matches_many_small_steps():
    pose = np.array([0.1, -0.2, 0.3])
    fine = pose.copy()
    for _ in range(100000):
        fine = integrate_pose(fine, 0.05, 0.11, 0.053, 1e-5)
    assert integrate_pose(pose, 0.05, 0.11, 0.053, 1.0) == pytest.approx(fine, abs=1e-9)


def test_simulator_moves_80_mm_in_one_second_and_encoders_count_pulses():
    sim = Simulator(open_world(), poses=[(0, 1, 0)], noise=QUIET)
    pose = run(sim, 10, 10, 10)
    assert pose == pytest.approx([0.080, 1.0, 0.0], abs=1e-12)
    # 10 pulses per 10 ms for 1 s
    assert sim.robots[0].encoders.tolist() == [1000, 1000]
    assert not sim.robots[0].contact


def test_commands_are_rounded_to_integers_and_clamped():
    sim = Simulator(open_world(), poses=[(0, 1, 0)], noise=QUIET, speed_limit_units=20)
    assert sim.set_command(0, 55, -300) == (20, -20)
    sim.set_command(0, 9.6, 9.6)  # the robot executes 10
    sim.step()
    assert sim.robots[0].pose[0] == pytest.approx(0.008, abs=1e-15)
    with pytest.raises(ValueError, match="finite"):
        sim.set_command(0, float("nan"), 1)
    assert sim.robots[0].command_units.tolist() == [9.6, 9.6]


# --- sensors -----------------------------------------------------------------------
def test_ir_curve_reproduces_the_manual_points_and_inverts():
    for value, mm in MANUAL_CURVE_MM:
        assert reflected_value(mm / 1000) == pytest.approx(value)
    assert reflected_value(0.005) == 1023 and reflected_value(0.2) == 0
    raw = reading_from_distance(np.array([0.02, 0.03, 0.5]), floor=100, noise_sd=0)
    assert raw.tolist() == [450, 275, 100]
    rng = distance_from_reading(raw, floor=100)
    assert rng[:2] == pytest.approx([0.02, 0.03]) and np.isinf(rng[2])


def test_sensor_positions_and_directions():
    pos = DEFAULT_MODEL.ir_sensor_positions
    assert np.linalg.norm(pos, axis=1) == pytest.approx(np.full(8, 0.035))
    assert np.degrees(np.arctan2(pos[:, 1], pos[:, 0])) == pytest.approx([90, 45, 10, -10, -45, -90, -170, 170])


def test_ir_distance_to_a_wall_ahead_uses_the_nearest_ray():
    world = open_world()
    # Robot facing the +x wall (inner face at x = 2.98) from 5 cm away (sensor to wall).
    x = 2.98 - 0.05 - 0.035
    d = ir_distances(np.array([x, 1.0, 0.0]), world.segments, np.zeros((0, 2)), np.zeros(0))
    sx = x + 0.035 * math.cos(math.radians(10))
    assert d[2] == pytest.approx((2.98 - sx) / math.cos(math.radians(5)))  # its -5 deg ray
    assert d[3] == pytest.approx(d[2])
    # The left sensor's 75 deg ray reaches the same wall first: 8.5 cm across, at 75 deg.
    assert d[0] == pytest.approx((2.98 - x) / math.cos(math.radians(75)))
    assert ray_segments(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), world.segments)[0] == pytest.approx(2.98)


def test_noise_is_seeded_and_bit_for_bit_repeatable():
    def trace(seed):
        sim = Simulator(load_world("thesis_maze"), seed=seed, disturbance=Disturbance(kick_rate_hz=0.5))
        out = []
        for k in range(60):
            sim.set_command(0, 12, 8 + (k % 5))
            sim.step()
            out.append(np.concatenate([sim.robots[0].pose, sim.robots[0].proximity]))
        return np.array(out)

    a, b, c = trace(7), trace(7), trace(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reset_repeats_the_run():
    sim = Simulator(load_world("thesis_maze"), seed=3)
    first = run(sim, 10, 12, 30)
    sim.reset()
    assert np.array_equal(run(sim, 10, 12, 30), first)


# --- disturbances ------------------------------------------------------------------
def test_calibration_offset_bends_by_the_expected_rate():
    sim = Simulator(open_world(), poses=[(0, 1, 0)], noise=QUIET, disturbance=Disturbance(offset_left_units=-1))
    pose = run(sim, 10, 10, 10)
    L = DEFAULT_MODEL.wheel_base_m
    expected = integrate_pose(np.array([0, 1, 0.0]), 0.072, 0.080, L, 1.0)
    assert pose == pytest.approx(expected, abs=1e-12)
    assert pose[2] == pytest.approx(0.008 / L)  # turns left at 1 unit / L
    assert sim.robots[0].encoders.tolist() == [1000, 1000]  # the encoders can't see it


def test_wear_grows_logarithmically_to_its_threshold():
    d = Disturbance(wear_right_units=-2.0, wear_tau_s=5.0, wear_time_to_threshold_s=50.0)
    assert wear_fraction(d, 0.0) == 0
    assert wear_fraction(d, 5.0) == pytest.approx(math.log(2) / math.log(11))
    assert wear_fraction(d, 50.0) == pytest.approx(1.0) and wear_fraction(d, 500.0) == 1.0
    assert wheel_offsets_units(d, 50.0) == pytest.approx((0.0, -2.0))
    # Heading after T: integral of the right wheel's deficit over each step's start time.
    sim = Simulator(open_world(), poses=[(0, 1, 0)], noise=QUIET, disturbance=d)
    run(sim, 5, 5, 100)
    dt, L = 0.1, DEFAULT_MODEL.wheel_base_m
    starts = np.arange(100) * dt
    expected = sum(-(-2.0 * wear_fraction(d, t)) * -0.008 / L * dt for t in starts)
    assert sim.robots[0].pose[2] == pytest.approx(expected, rel=1e-9)
    assert expected < 0  # a slow right wheel turns it right


def test_kicks_fire_at_the_expected_rate_and_size():
    d = Disturbance(kick_rate_hz=1.0, kick_heading_sd_rad=0.3, kick_slide_sd_m=0.0)
    assert kick_threshold(d, 0.1) == pytest.approx(1.6448536, rel=1e-6)  # P(|z| > k) = 0.1
    sim = Simulator(open_world(), poses=[(1, 1, 0)], noise=QUIET, disturbance=d, seed=5)
    jumps = []
    for _ in range(2000):
        before = sim.robots[0].pose[2]
        sim.step()
        jumps.append(sim.robots[0].pose[2] - before)
    jumps = np.array(jumps)
    fired = jumps[jumps != 0]
    assert 150 < len(fired) < 250  # ~200 kicks in 200 s at 1 Hz
    assert np.std(fired) == pytest.approx(0.3, rel=0.2)


# --- collisions and the ball -------------------------------------------------------
def test_robot_stops_at_the_wall_and_flags_contact():
    sim = Simulator(open_world(), poses=[(2.5, 1, 0)], noise=QUIET)
    flags = []
    for _ in range(60):
        sim.set_command(0, 20, 20)
        sim.step()
        flags.append(sim.robots[0].contact)
    x = sim.robots[0].pose[0]
    # pymunk lets contacts overlap by up to its slop, no more.
    assert 2.98 - 0.035 - 2 * COLLISION_SLOP_M <= x <= 2.98 - 0.035 + COLLISION_SLOP_M + 1e-9
    first = flags.index(True)
    assert not any(flags[:first]) and all(flags[first:])
    # Free distance was 0.445 m at 0.16 m/s: the move of step 28 would reach the wall.
    assert first == 27
    sim.set_command(0, -10, -10)
    sim.step()
    assert not sim.robots[0].contact and sim.robots[0].pose[0] < x


def test_the_ball_moves_when_pushed():
    sim = Simulator(load_world("arena"), noise=QUIET)
    start = sim.ball_position.copy()
    run(sim, 10, 10, 80)  # 64 cm: the robot reaches the ball (gap 0.435 m) and pushes
    moved = sim.ball_position - start
    assert moved[0] > 0.05 and abs(moved[1]) < 0.01
    assert not sim.robots[0].contact


def test_two_robots_collide_with_each_other():
    sim = Simulator(open_world(), poses=[(0.0, 1.0, 0.0), (0.3, 1.0, math.pi)], noise=QUIET)
    for _ in range(30):
        sim.set_command(0, 10, 10)
        sim.set_command(1, 10, 10)
        sim.step()
    gap = np.linalg.norm(sim.robots[0].pose[:2] - sim.robots[1].pose[:2])
    assert gap >= 0.07 - 2 * COLLISION_SLOP_M
    assert sim.robots[0].contact and sim.robots[1].contact


# --- odometry ----------------------------------------------------------------------
def test_odometry_integrates_encoders_and_unwraps_the_counter():
    assert counter_delta(5, 2**32 - 5) == 10 and counter_delta(2**32 - 5, 5) == -10
    s = odometry_step(OdometryState(), (2**32 - 500, 0), 0.1)
    s = odometry_step(s, (500, 1000), 0.1)  # both wheels +1000 pulses = 80 mm
    assert s.pose == pytest.approx((0.08, 0.0, 0.0))
    assert s.twist == pytest.approx((0.8, 0.0))
    with pytest.raises(ValueError):
        odometry_step(s, (0, 0), 0.0)
