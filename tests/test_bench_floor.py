"""bench/bench_floor.py: its counting replica describes the kernels that run.

The replica repeats kernels.sense's loops (grid cell, fan test, fan_quad's edge and ray
tests) to count them; if its bounds or tests drifted from the kernels', its distances would
differ from kernels.sense's on some pose. Poses are those real runs visit (recorded by the
bench's own set-up), in the thesis maze and on gated combs.
"""

import argparse
import pathlib
import sys

import numpy as np
import pytest

from khepera_batch import kernels as K

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import bench_floor as bf  # noqa: E402  (an importable name: numba's cache needs one)

ARGS = argparse.Namespace(robots=16, steps=60, comb_genomes=2)


def _poses(world, kind, seed, n=300):
    case = bf.make_case(world, kind, ARGS, np.random.default_rng(seed))
    traj, steps_run, world_of, geo, mc, irg, _, _ = bf.replica_inputs(case)
    rows = [(e, t) for e in range(len(traj)) for t in range(steps_run[e] + 1)]
    pick = np.random.default_rng(seed).choice(len(rows), size=min(n, len(rows)), replace=False)
    return [(traj[rows[i][0], rows[i][1]], world_of[rows[i][0]]) for i in pick], geo, mc, irg, case


@pytest.mark.parametrize("world,kind", [("maze", "ffnn0"), ("comb", "esn"), ("late", "esn")])
def test_replica_distances_equal_the_kernels(world, kind):
    poses, geo, mc, irg, _ = _poses(world, kind, seed=5)
    assert len(poses) >= 100
    n_sensors = irg[0].shape[0]
    prox, dist = np.zeros((1, n_sensors)), np.zeros((1, n_sensors))
    finite = 0
    for p, w in poses:
        K.sense(0, int(w), p[None, :].copy(), geo, mc, irg, np.zeros(n_sensors), prox, dist)
        mine = np.zeros(n_sensors)
        bf.count_sense(p[0], p[1], p[2], int(w), geo, mc, irg, np.zeros(bf.N_COUNTERS), mine)
        np.testing.assert_array_equal(mine, dist[0])
        finite += np.isfinite(mine).sum()
    assert finite > 0.1 * len(poses) * n_sensors  # walls in reach: the fan_quad path is exercised


def test_counts_are_consistent_with_the_loops():
    poses, geo, mc, irg, _ = _poses("maze", "ffnn0", seed=6, n=120)
    n_rays = irg[1].shape[1]
    for p, w in poses:
        cnt = np.zeros(bf.N_COUNTERS)
        bf.count_sense(p[0], p[1], p[2], int(w), geo, mc, irg, cnt, np.zeros(8))
        lo, hi = K.cell_range(p[0], p[1], int(w), geo)
        assert cnt[bf.N_SENSE] == 1
        assert cnt[bf.N_BOX_VISIT] == 8 * (hi - lo)  # every sensor walks the cell's boxes
        assert cnt[bf.N_BOX_FAN] <= cnt[bf.N_BOX_VISIT]
        assert cnt[bf.N_EDGE_FACE] <= 4 * cnt[bf.N_BOX_FAN]
        assert cnt[bf.N_PAIR] == n_rays * cnt[bf.N_EDGE_FACE]
        assert cnt[bf.N_PAIR_DIV] <= cnt[bf.N_PAIR_DENOM] <= cnt[bf.N_PAIR]


def test_step_counts_follow_the_recorded_steps():
    """One clearance per step plus the substeps path_blocked runs, a sensing per pose."""
    case = bf.make_case("maze", "ffnn0", ARGS, np.random.default_rng(7))
    traj, steps_run, world_of, geo, mc, irg, _, _ = bf.replica_inputs(case)
    cnt = bf.count_all(traj, steps_run, world_of, geo, mc, irg)
    assert cnt[bf.N_STEP] == steps_run.sum() == ARGS.robots * ARGS.steps
    assert cnt[bf.N_SENSE] == steps_run.sum() + len(steps_run)
    assert cnt[bf.N_CLEAR] == cnt[bf.N_STEP] + cnt[bf.N_SUBSTEP]
    assert cnt[bf.N_SUBSTEP] == (int(mc[K.MC_SUBSTEPS]) - 1) * cnt[bf.N_SUBSTEP_RUNS]
    assert cnt[bf.N_CONTACT] < cnt[bf.N_STEP]


def test_unit_costs_and_floor_are_positive_and_ordered():
    u = bf.unit_costs(repeats=3, scale=0.05)
    assert all(v > 0 for v in u.values())
    assert u["div"] > u["pair"] and u["sqrt"] > u["pair"]  # a division is not a multiply-add
    work = {k: 1.0 for k in bf.WORK}
    total, parts = bf.physics_floor_ns(work, u)
    assert total == pytest.approx(sum(parts.values())) and total > 0
