"""Kernels of the batch engine against the reference geometry, IR model and tanh."""

import numpy as np
import pytest

from khepera_batch import BatchEngine, WorldSet
from khepera_batch import episodes as E
from khepera_common.geometry import circle_clearance, point_segment_distance
from khepera_common.ir_sensor import reading_from_distance
from khepera_common.model import DEFAULT_MODEL, NoiseModel
from khepera_sim.sensors import ir_distances
from khepera_sim.simulator import spawn_robot_rngs
from khepera_common.world import load_world, world_from_dict

R = DEFAULT_MODEL.body_radius_m


def cluttered_world():
    """Rotated boxes, a thin wall, landmarks: what the thesis maze doesn't exercise."""
    return world_from_dict(
        {
            "name": "cluttered",
            "unit_m": 0.1,
            "boxes": [
                [0, 0, 12, 0.2, 0],
                [0, 0, 0.2, 10, 0],
                [0, 9.8, 12, 10, 0],
                [11.8, 0, 12, 10, 0],
                [3, 3, 5, 4, 0.5],
                [7, 6, 9, 6.3, -1.1],
                [6, 1, 6.2, 4, 0.2],
            ],
            "landmarks": [{"x": 2.5, "y": 7.5, "radius": 0.4}, {"x": 9.5, "y": 2.5, "radius": 0.6}],
            "start": {"x": 1.5, "y": 1.5},
        }
    )


def random_points(world, n, rng, margin=0.3):
    x0, y0, x1, y1 = world.bounds
    return np.column_stack([rng.uniform(x0 - margin, x1 + margin, n), rng.uniform(y0 - margin, y1 + margin, n)])


def batch_clearance(world, xy):
    ws = WorldSet(world)
    out = np.zeros(len(xy))
    E.clearance_all(np.zeros(len(xy), dtype=np.int64), np.ascontiguousarray(xy), ws.kernel_args(), R, out)
    return out


@pytest.mark.parametrize("name", ["thesis_maze", "cluttered"])
def test_clearance_equals_the_reference_where_it_matters(name):
    """Exact (1e-12 m) within the grid's reach; beyond it only a lower bound of the IR
    range is promised (an obstacle farther than that can't be touched or seen), and deep
    inside a box only the sign (its farther edges aren't all candidates)."""
    world = cluttered_world() if name == "cluttered" else load_world(name)
    xy = random_points(world, 4000, np.random.default_rng(1))
    c, r = world.circle_obstacles
    ref = circle_clearance(xy, R, world.segments, world.quads, c, r)
    got = batch_clearance(world, xy)
    near = (ref < DEFAULT_MODEL.ir_range_m) & (ref > -R - DEFAULT_MODEL.ir_range_m)
    assert near.sum() > 1000 and (ref[near] < 0).sum() > 200
    np.testing.assert_allclose(got[near], ref[near], rtol=0, atol=1e-12)
    far = ref >= DEFAULT_MODEL.ir_range_m
    assert np.all(got[far] >= DEFAULT_MODEL.ir_range_m)
    assert np.all(got[ref <= -R - DEFAULT_MODEL.ir_range_m] < -R)


def test_every_box_within_reach_is_in_the_cell():
    world = cluttered_world()
    ws = WorldSet(world, cell_m=0.07)
    rng = np.random.default_rng(2)
    xy = random_points(world, 3000, rng)
    dist = point_segment_distance(xy, world.segments).reshape(len(xy), -1, 4).min(axis=2)  # (P, quads)
    ox, oy = ws.grid_origin[0]
    nx, ny = ws.grid_shape[0]
    for p, (x, y) in enumerate(xy):
        near = set(np.flatnonzero(dist[p] <= ws.reach_m))
        fx, fy = (x - ox) / ws.cell_m, (y - oy) / ws.cell_m
        if not (0 <= fx < nx and 0 <= fy < ny):
            assert not near  # outside the grid: nothing within reach
            continue
        c = int(fy) * nx + int(fx)
        listed = set(ws.cell_quads[ws.cell_ptr[c] : ws.cell_ptr[c + 1]])
        assert near <= listed


def free_poses(world, n, rng):
    xy = random_points(world, 6 * n, rng, margin=0.0)
    c, r = world.circle_obstacles
    xy = xy[circle_clearance(xy, R, world.segments, world.quads, c, r) >= 0][:n]
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(xy))])


@pytest.mark.parametrize("name", ["thesis_maze", "cluttered"])
def test_ir_readings_equal_the_reference_on_random_poses(name):
    """Same pose and IR draws -> the same 8 readings as sensors.ir_distances and
    ir_sensor.reading_from_distance; distances equal within the IR range."""
    world = cluttered_world() if name == "cluttered" else load_world(name)
    poses = free_poses(world, 1500, np.random.default_rng(3))
    seeds = np.arange(len(poses)) + 100
    eng = BatchEngine(world, poses=poses, seeds=seeds)
    c, r = world.circle_obstacles
    ref_d = np.array([ir_distances(p, world.segments, c, r) for p in poses])
    draws = np.array([spawn_robot_rngs(int(s), 1)[0][1].standard_normal(8) for s in seeds])
    ref = reading_from_distance(ref_d, eng.noise.ir_floor, eng.noise.ir_sd, draws)
    np.testing.assert_array_equal(eng.proximity, ref)
    in_range = ref_d <= DEFAULT_MODEL.ir_range_m
    assert in_range.mean() > 0.1
    np.testing.assert_allclose(eng.ir_distance_m[in_range], ref_d[in_range], rtol=0, atol=1e-12)
    assert np.isinf(eng.ir_distance_m[~in_range]).all()


def test_noise_free_readings_and_a_landmark_in_front():
    world = cluttered_world()
    lm = world.landmarks[0]
    # Facing the landmark from 3 cm: sensors 2 and 3 (+-10 degrees) see it.
    pose = np.array([[lm.x - lm.radius - R - 0.03, lm.y, 0.0]])
    eng = BatchEngine(world, poses=pose, noise=NoiseModel(ir_sd=0.0, wheel_sd_units=0.0))
    c, r = world.circle_obstacles
    ref = reading_from_distance(ir_distances(pose[0], world.segments, c, r), 100.0, 0.0)
    np.testing.assert_array_equal(eng.proximity[0], ref)
    assert eng.proximity[0, 2] > 200 and eng.proximity[0, 3] > 200


def test_fast_tanh_is_within_3e_16_of_numpy():
    x = np.concatenate(
        [
            np.linspace(-30, 30, 20001),
            np.geomspace(1e-300, 1, 2000),
            -np.geomspace(1e-300, 1, 2000),
            [0.0, 700.0, -700.0, 1e308, -1e308],
        ]
    )
    got = np.array([E.tanh(v) for v in x])
    np.testing.assert_allclose(got, np.tanh(x), rtol=0, atol=3e-16)
    assert E.tanh(-0.0) == 0.0 and E.tanh(1e-300) >= 0 and E.tanh(-1e-300) <= 0


def test_boxes_with_clockwise_corners_are_seen_the_same():
    """The IR kernel skips the edges a ray can only leave a box by; a box given with
    clockwise corners must be handled as well as a counter-clockwise one."""
    from khepera_common.world import World

    ccw = cluttered_world()
    cw = World(name="cw", quads=ccw.quads[:, ::-1].copy(), landmarks=ccw.landmarks, start=ccw.start)
    poses = free_poses(ccw, 800, np.random.default_rng(6))
    quiet = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)
    a = BatchEngine(ccw, poses=poses, noise=quiet)
    b = BatchEngine(cw, poses=poses, noise=quiet)
    c, r = ccw.circle_obstacles
    ref = reading_from_distance(np.array([ir_distances(p, cw.segments, c, r) for p in poses]), 100.0, 0.0)
    np.testing.assert_array_equal(b.proximity, ref)
    np.testing.assert_array_equal(a.proximity, b.proximity)
    assert (ref > 100).mean() > 0.1


def test_a_start_inside_a_big_box_is_refused_whatever_its_corner_order():
    from khepera_common.world import World

    big = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    for quad in (big, big[::-1]):
        with pytest.raises(ValueError, match="overlaps an obstacle"):
            BatchEngine(World(name="big", quads=quad[None].copy()), poses=[[0.5, 0.5, 0.0]])
