"""Calibration profiles (khepera_common.profiles): one named set of the thesis-silent
constants, read the same way by the pymunk simulator, the batch engine, the episode runner
and the sim node. Under every profile (and the command modes it can select) the two
engines still agree to 1e-9 m up to the first contact."""

import numpy as np
import pytest

from khepera_common.model import CONTROL_PERIOD_S, DEFAULT_MODEL, DEFAULT_NOISE, PHYSICS_SUBSTEPS
from khepera_common.profiles import PROFILES, Profile, ProfileError, get_profile, quantise, resolve_engine_args
from khepera_batch import FFNN, BatchEngine, run_episodes
from khepera_batch.runner import rollout
from khepera_sim.sim_params import apply_profile
from khepera_sim.simulator import Simulator
from khepera_common.world import load_world
from test_batch_agreement import run_pair, wander_commands

# Every named profile, and each command mode on top of the thesis one.
VARIANTS = dict(PROFILES)
VARIANTS["thesis+float"] = PROFILES["thesis"].with_changes(name="thesis_float", commands="float")
VARIANTS["thesis+trunc"] = PROFILES["thesis"].with_changes(name="thesis_trunc", rounding="trunc")
VARIANTS["khepera_ii+ir2"] = PROFILES["khepera_ii"].with_changes(name="ir2", ir_range_scale=2.0)


def test_khepera_ii_is_exactly_the_robot_model():
    p = get_profile("khepera_ii")
    assert get_profile() is p and get_profile(None) is p
    kw = p.engine_kwargs()
    assert kw["model"] == DEFAULT_MODEL and kw["noise"] == DEFAULT_NOISE
    assert (kw["control_period_s"], kw["substeps"], kw["command_mode"]) == (CONTROL_PERIOD_S, PHYSICS_SUBSTEPS, "rint")
    assert p.coverage == "centre" and p.coverage_radius_m() == 0.0


def test_unknown_and_invalid_profiles_name_what_is_wrong():
    with pytest.raises(ProfileError, match="unknown profile 'nope'; known: khepera_ii, thesis"):
        get_profile("nope")
    with pytest.raises(ProfileError, match="profile 'x': coverage must be one of"):
        Profile("x", coverage="body")
    with pytest.raises(ProfileError, match="control_period_s must be in"):
        Profile("x", control_period_s=0.0)
    with pytest.raises(ProfileError, match="noise"):
        Profile("x", wheel_sd_units=-1.0)
    with pytest.raises(ProfileError, match="command_mode"):
        resolve_engine_args(None, command_mode="round")


def test_explicit_arguments_win_over_the_profile():
    args = resolve_engine_args("thesis", control_period_s=0.1)
    assert args["control_period_s"] == 0.1 and args["noise"] == PROFILES["thesis"].noise()
    sim = Simulator(load_world("arena"), profile="thesis")
    assert sim.control_period_s == PROFILES["thesis"].control_period_s
    assert sim.noise == PROFILES["thesis"].noise()


def test_quantise_modes():
    c = np.array([-2.5, -1.7, -0.5, 0.5, 1.5, 2.7])
    np.testing.assert_array_equal(quantise(c, "rint"), [-2, -2, -0, 0, 2, 3])
    np.testing.assert_array_equal(quantise(c, "trunc"), [-2, -1, -0, 0, 1, 2])
    np.testing.assert_array_equal(quantise(c, "float"), c)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_sim_and_batch_agree_to_1e9_m_under_every_profile(name):
    profile = VARIANTS[name]
    world = load_world("thesis_maze")
    rng = np.random.default_rng(7)
    seeds = [31, 32, 33, 34]
    commands = np.stack([wander_commands(rng, 120) for _ in seeds], axis=1)
    if profile.commands == "float" or profile.rounding == "trunc":
        commands = commands + rng.uniform(-0.9, 0.9, commands.shape)  # fractions matter here
    compared, first = run_pair(world, seeds, commands, profile=profile)
    assert compared.sum() > 100
    if profile.command_mode == "float":  # the fraction really reaches the wheels
        sim = Simulator(world, seed=1, profile=profile)
        sim.set_command(0, 3.4, 3.4)
        sim.step()
        assert abs(sim.robots[0].executed_units[0] - 3.4) < 0.1


def test_the_kernel_and_the_numpy_policy_quantise_alike_under_every_mode():
    """run_episodes' fused loop converts the controller's outputs with the profile's mode,
    as the numpy policy does with command_mode, stepped on a BatchEngine."""
    world = load_world("thesis_maze")
    net = FFNN(hidden=2)
    genomes = np.random.default_rng(3).normal(0, 0.8, (4, net.n_weights))
    seeds = np.array([[5], [6], [7], [8]])
    for profile in (VARIANTS["thesis"], VARIANTS["thesis+float"], VARIANTS["thesis+trunc"]):
        res = run_episodes(world, net, genomes, steps=60, seeds=seeds, profile=profile)
        eng = BatchEngine(world, seeds=seeds[:, 0], profile=profile, terminate_on_contact=True)
        fit, stats = rollout(eng, net.policy(genomes, command_mode=profile.command_mode), 60)
        np.testing.assert_allclose(res.stats.final_pose, stats.final_pose, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(res.fitness, fit)


def test_footprint_coverage_counts_every_cell_under_the_body():
    world = load_world("thesis_maze")
    net = FFNN(hidden=0)
    genome = np.zeros((1, net.n_weights))
    genome[0, [8, 17]] = 0.3  # both biases: straight ahead at 6 units
    start = [[1.05, 0.98, 0.0]]  # 10 cm cells: the 35 mm body reaches the row y >= 1 m
    centre = run_episodes(world, net, genome, steps=40, seed=2, starts=start, profile="thesis")
    foot = run_episodes(world, net, genome, steps=40, seed=2, starts=start, profile="thesis", coverage="footprint")
    np.testing.assert_array_equal(centre.stats.final_pose, foot.stats.final_pose)
    c, f = centre.stats.explored[0].astype(bool), foot.stats.explored[0].astype(bool)
    assert (f | c).sum() == f.sum(), "every centre cell is under the footprint"
    assert f.sum() > c.sum() and f.sum() >= 2 * c.sum() - 1
    with pytest.raises(ValueError, match="coverage must be"):
        run_episodes(world, net, genome, steps=1, coverage="body")


def test_the_sim_node_takes_the_profile_unless_a_parameter_is_set():
    from khepera_sim.sim_params import SIM_PARAMS

    p = {s.name: s.default for s in SIM_PARAMS}
    assert p["profile"] == "khepera_ii"
    prof, values = apply_profile(dict(p), overridden={})
    assert prof is PROFILES["khepera_ii"] and values == p  # today's defaults, unchanged
    p["profile"] = "thesis"
    prof, values = apply_profile(dict(p), overridden={})
    assert values["control_period_s"] == PROFILES["thesis"].control_period_s
    assert values["wheel_noise_sd"] == PROFILES["thesis"].wheel_sd_units
    p["ir_noise_sd"] = 3.0
    prof, values = apply_profile(dict(p), overridden={"ir_noise_sd": 3.0})
    assert values["ir_noise_sd"] == 3.0 and prof.ir_sd == 3.0
    assert prof.control_period_s == PROFILES["thesis"].control_period_s
