"""The open Tolman comb (thesis §5.2, khepera_common.tolman): the geometric constraints, the
aliasing (one branch sensed at a time) for drawn and extreme d, d', reachability of the
target, seeds, and maze files (round trip, bad files -> errors naming the file)."""

import math

import numpy as np
import pytest
import yaml

from khepera_common.model import DEFAULT_MODEL, NoiseModel
from khepera_batch import BatchEngine
from khepera_sim.sensors import ir_distances
from khepera_common.tolman import (
    DEFAULT_GEOMETRY,
    Comb,
    CombGeometry,
    draw_combs,
    read_comb,
    read_combs,
    write_comb,
    write_combs,
)
from khepera_common.world import WorldError, load_world

G = DEFAULT_GEOMETRY
R = DEFAULT_MODEL.body_radius_m


def extreme_combs():
    return [Comb(d, dp) for d in G.d_range_m for dp in G.dprime_range_m]


def test_default_geometry_meets_the_constraints():
    G.check()
    for c in extreme_combs() + draw_combs(200, seed=0):
        spacing = G.branch_width_m + c.dprime_m
        # the end of branch 2 is closer to x* than the entry of branch 3 (§5.2.2)
        ends = [np.array([x + G.branch_width_m / 2, c.target[1]]) for x in c.branch_x()]
        assert np.linalg.norm(ends[1] - c.target) == pytest.approx(spacing)
        assert np.linalg.norm(ends[1] - c.target) < np.linalg.norm(c.entry - c.target)
        assert c.dprime_m < G.branch_length_m


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(dprime_range_m=(0.2, 0.3)), "one branch at a time"),
        (dict(branch_length_m=0.4), "branch_length_m too short"),
        (dict(branch_length_m=0.8), "branch_length_m too long"),
        (dict(branch_width_m=0.06), "wider than the robot"),
        (dict(d_range_m=(0.3, 0.2)), "d_range_m"),
        (dict(d_range_m=(0.05, 0.2)), "out of reach at the start"),
        (dict(target_branch=5), "target_branch"),
    ],
)
def test_bad_geometry_is_refused(change, words):
    with pytest.raises(ValueError, match=words):
        CombGeometry(**change).check()


def corridor_poses(comb, rng, n):
    """Random poses with the robot's centre anywhere in the main corridor, any heading."""
    x_end = comb.branch_x()[-1] + G.branch_width_m + G.tail_m
    x = rng.uniform(0.0, x_end - R, n)
    y = rng.uniform(R, G.corridor_width_m - R, n)
    return np.stack([x, y, rng.uniform(-math.pi, math.pi, n)], axis=1)


def poses_sensing_two_branches(comb, n=300):
    """Poses in the corridor whose 8 IR distances differ from those in the same comb with
    every branch but the nearest walled off."""
    g = comb.geometry
    full = comb.world()
    centres = comb.branch_x() + g.branch_width_m / 2
    poses = corridor_poses(comb, np.random.default_rng(1), n)
    # the most telling poses: on the branch side, between two openings
    mids = comb.branch_x()[1:] - comb.dprime_m / 2
    poses = np.concatenate([poses, [[m, R, h] for m in mids for h in np.linspace(-math.pi, math.pi, 12)]])
    only = {i: comb.world(closed=tuple(j for j in range(g.n_branches) if j != i)) for i in range(g.n_branches)}
    empty = np.zeros((0, 2)), np.zeros(0)
    bad = []
    for p in poses:
        nearest = int(np.argmin(abs(centres - p[0])))
        a, b = (ir_distances(p, w.segments, *empty) for w in (full, only[nearest]))
        a, b = (np.where(v <= DEFAULT_MODEL.ir_range_m, v, np.inf) for v in (a, b))  # what the sensor can see
        if not (np.array_equal(np.isinf(a), np.isinf(b)) and np.allclose(a, b, atol=1e-12, rtol=0)):
            bad.append(p)
    return bad


@pytest.mark.parametrize("comb", extreme_combs() + draw_combs(2, seed=5), ids=lambda c: f"{c.d_m:.3f}_{c.dprime_m:.3f}")
def test_the_sensors_see_one_branch_at_a_time(comb):
    """From any pose in the corridor the robot senses at most one branch (aliasing, §5.2.2)."""
    assert poses_sensing_two_branches(comb) == []


def test_the_aliasing_check_catches_branches_too_close():
    close = Comb(0.2, 0.12, CombGeometry(dprime_range_m=(0.1, 0.33)))  # not check()ed
    assert len(poses_sensing_two_branches(close)) > 0


def waypoint_commands(pose, goal, speed=40.0):
    """Turn towards the goal, then drive: wheel commands (units) of a noise-free pilot."""
    err = (math.atan2(goal[1] - pose[1], goal[0] - pose[0]) - pose[2] + math.pi) % (2 * math.pi) - math.pi
    turn = max(-1.0, min(1.0, 2.0 * err))
    fwd = speed * max(0.0, math.cos(err)) ** 4
    return fwd - speed * turn / 2, fwd + speed * turn / 2


@pytest.mark.parametrize("comb", extreme_combs(), ids=lambda c: f"{c.d_m:.3f}_{c.dprime_m:.3f}")
def test_the_target_is_reachable_without_contact_and_only_in_branch_three(comb):
    eng = BatchEngine(comb.world(), n_robots=1, noise=NoiseModel(ir_sd=0.0, wheel_sd_units=0.0))
    xc = comb.entry[0]
    path = [(xc, G.corridor_width_m / 2), (xc, comb.target[1] + 0.01)]  # x* touches the bottom wall
    k, steps = 0, 0
    while k < len(path) and steps < 200:
        eng.step(np.array([waypoint_commands(eng.pose[0], path[k])]))
        steps += 1
        assert not eng.contact[0], (steps, eng.pose[0], k)
        if math.dist(eng.pose[0, :2], path[k]) < 0.01:
            k += 1
    assert k == len(path)
    assert math.dist(eng.pose[0, :2], comb.target) < 0.02
    # x*'s success disc lies in branch 3 only: points of the corridor or the other
    # branches a robot centre can reach are farther than half a branch length
    xs = comb.branch_x()
    for i, x0 in enumerate(xs):
        if i == G.target_branch - 1:
            continue
        for px in (x0 + R, x0 + G.branch_width_m - R):
            assert math.dist((px, comb.target[1]), comb.target) > comb.success_radius_m
    assert abs(comb.target[1] - R) > comb.success_radius_m  # the corridor's lowest centre line


def test_same_seed_same_combs_and_draws_cover_the_ranges():
    a, b, c = draw_combs(500, seed=3), draw_combs(500, seed=3), draw_combs(500, seed=4)
    assert a == b and a != c
    d = np.array([x.d_m for x in a])
    dp = np.array([x.dprime_m for x in a])
    assert G.d_range_m[0] <= d.min() and d.max() <= G.d_range_m[1]
    assert G.dprime_range_m[0] <= dp.min() and dp.max() <= G.dprime_range_m[1]
    assert d.max() - d.min() > 0.9 * (G.d_range_m[1] - G.d_range_m[0])


def test_the_fast_world_has_the_world_formats_corners():
    from khepera_common.geometry import box_corners

    for c in extreme_combs():
        ref = np.array([box_corners(x1, y1, x2, y2, r) for x1, y1, x2, y2, r in c.boxes()])
        assert np.array_equal(c.world().quads, ref)


def test_maze_files_round_trip_and_load_as_worlds(tmp_path):
    combs = draw_combs(3, seed=8)
    paths = write_combs(tmp_path / "set", combs)
    assert read_combs([tmp_path / "set"]) == combs
    assert read_combs(paths[:1]) == combs[:1]
    w = load_world(str(paths[0]))  # an ordinary world file for the sim
    assert np.allclose(w.quads, combs[0].world().quads, atol=1e-12)
    assert np.allclose(w.start, combs[0].start)


def _edit(path, fn):
    data = yaml.safe_load(path.read_text())
    fn(data)
    path.write_text(yaml.safe_dump(data))


@pytest.mark.parametrize(
    "damage, words",
    [
        ("missing", "no such file"),
        ("not_yaml", "not valid YAML"),
        ("plain_world", "not a Tolman comb"),
        ("moved_box", "boxes are not those"),
        ("d_out_of_range", "outside its range"),
        ("bad_param", "bad 'tolman_comb' parameters"),
        ("bad_box", "boxes"),
    ],
)
def test_bad_maze_files_give_errors_naming_the_file(tmp_path, damage, words):
    path = write_comb(tmp_path / "m.yaml", Comb(0.2, 0.3))
    if damage == "missing":
        path = tmp_path / "nope.yaml"
    elif damage == "not_yaml":
        path.write_text("boxes: [1, 2\n")
    elif damage == "plain_world":
        _edit(path, lambda d: d.pop("description"))
    elif damage == "moved_box":
        _edit(path, lambda d: d["boxes"][3].__setitem__(0, d["boxes"][3][0] + 0.01))
    elif damage == "d_out_of_range":
        _edit(path, lambda d: d.__setitem__("description", d["description"].replace("d_m: 0.2", "d_m: 0.9")))
    elif damage == "bad_param":
        _edit(path, lambda d: d.__setitem__("description", d["description"].replace("d_m: 0.2", "d_m: abc")))
    elif damage == "bad_box":
        _edit(path, lambda d: d["boxes"].__setitem__(0, [1, 2]))
    with pytest.raises(WorldError) as err:
        read_comb(path)
    assert str(path) in str(err.value) and words in str(err.value)
