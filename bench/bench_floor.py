#!/usr/bin/env python3
"""The batch kernel against its floor (khepera_batch/doc/batch_engine.md, "Floor"): per robot-step, the work the
kernel does (counted on the poses real runs visit), the machine's measured cost of each
unit of that work, their product summed (the floor) and the kernel's measured time over it.

Cases: physics alone (FFNN-0, a controller that costs ~nothing), ESN-100 (density 0.1,
spectral radius 0.9, as bench_batch.esn_family) and NEAT nets of the size chapter 5
evolves (neat-python's initial nets of config/neat_tolman.cfg mutated once per generation
of a K = 16 run, 25 times: ~2 evaluated nodes, ~10 links); in the thesis maze (B robots,
T steps, hold on contact) and on the gated chapter-5 comb (khepera_common.tolman GATED_COMB:
G genomes x K = 16 combs, T = 320, the epoch ends at the first contact); 1 and 2 threads.
'late' cases: evolved populations on the chapter's gated2 comb (T = 380), the shipped
champion of run 0 of the chapter's ESN and feed-forward F_d cells and G - 1 neighbours
(LATE_SD): robots that live long and drive along the walls, where a chapter run spends
most of its robot-steps.

1. Counts: run_episodes records its trajectories; a counting replica of kernels.sense /
   clearance / path_blocked (the same loop bounds and tests, counting instead of only
   computing) is run on every recorded pose; tests/test_bench_floor.py holds the replica's
   distances to kernels.sense's. A step that did not move the robot (a contact: its
   commanded end pose is not recorded) is counted as one clearance at the robot's pose and
   no substep test (the end pose overlapped; a grazing arc blocked at a substep costs up to
   substeps - 1 more clearances): the printed contact share says how much that matters.
   Controller, fitness and noise work follows from the arrays (nnz, nodes, links, targets).
2. Unit costs: tiny numba loops, L1-resident data, independent chains (throughput) except
   where the kernel's own dependency chain binds: the ordered sums of the ESN reservoir,
   readout and NEAT nodes (kept in order so that results are bit for bit) are timed as
   dependent chains (latency).
3. floor = sum count x unit cost; measured = the numba kernel alone (run_episodes'
   episodes.run_episodes / neat_net.neat_episodes calls, replayed with the arguments a
   real call passed: medians of --repeats, first call not timed), over robot-steps run;
   wall time, and for one thread also the process CPU time (what the kernel costs when
   another process takes turns on the core; unit costs are CPU times too).
   The serial Python-side parts (noise drawing, set-up, the comb's WorldSet per
   generation) are timed apart and give the Amdahl bound on the two-thread speed-up.
Prints medians; asserts nothing. The machine is shared: read the numbers with `uptime`.

    source activate.sh && python bench/bench_floor.py [--quick] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import statistics
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("khepera_sim", "khepera_batch", "khepera_experiments", "khepera_common", "khepera_learning"):
    if str(ROOT / "ros2_ws" / "src" / _pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

import numba  # noqa: E402
from numba import njit  # noqa: E402

from khepera_batch import ESN, FFNN, Coverage, Reservoir, TolmanFd, WorldSet, run_episodes  # noqa: E402
from khepera_batch import episodes as E  # noqa: E402
from khepera_batch import kernels as K  # noqa: E402
from khepera_batch import neat_net  # noqa: E402
from khepera_batch.lanes import LANES, dense_row  # noqa: E402
from khepera_batch.noise import ExactNoise, FastNoise  # noqa: E402
from khepera_common.tolman import COMB_PRESETS, GATED_COMB, comb_arrays, draw_combs  # noqa: E402
from khepera_experiments.tolman_models import load_controller  # noqa: E402
from khepera_common.world import load_world  # noqa: E402

HOT = dict(cache=True, error_model="numpy")
# 'late' cases: evolved populations, whose robots live long and drive along the walls (a
# chapter-5 run spends most of its robot-steps there): the shipped champion of run 0 of a
# chapter cell on the chapter's comb, and G - 1 neighbours drawn around it with this
# standard deviation (ours: of the order of sep-CMA-ES's late step sizes).
CHAPTER_CELLS = ROOT / "results" / "ch5" / "chapter_gated2" / "cells"
LATE_CELL = {"ffnn0": "ff-fd", "esn": "esn-fd"}
LATE_SD = 0.05

# --- 1. the counting replica ------------------------------------------------------------
# Counter slots (per run, summed over poses).
(
    N_SENSE,
    N_BOX_VISIT,
    N_BOX_FAN,
    N_EDGE_FACE,
    N_PAIR,
    N_PAIR_DENOM,
    N_PAIR_DIV,
    N_RAY_CIRCLE,
    N_RC_SQRT,
    N_INTERP,
    N_STEP,
    N_CONTACT,
    N_CLEAR,
    N_CLEAR_EDGE,
    N_CLEAR_CIRCLE,
    N_SUBSTEP_RUNS,
    N_SUBSTEP,
) = range(17)
N_COUNTERS = 17


@njit(**HOT)
def count_cell(x, y, w, geo, cnt):
    """kernels.cell_range, unchanged (2 divisions)."""
    return K.cell_range(x, y, w, geo)


@njit(**HOT)
def count_fan_quad(ox, oy, c, s, rays, q, geo, t_max, best, cnt):
    """kernels.fan_quad with its loop bounds and tests, counting edges and pairs."""
    edge_a, edge_e, box = geo[0], geo[1], geo[11]
    orient = box[q, 4]
    for j in range(4):
        ex, ey = edge_e[q, j, 0], edge_e[q, j, 1]
        aox, aoy = edge_a[q, j, 0] - ox, edge_a[q, j, 1] - oy
        tn = aox * ey - aoy * ex
        if tn * orient > 0:
            continue
        cnt[N_EDGE_FACE] += 1
        for r in range(rays.shape[0]):
            cnt[N_PAIR] += 1
            rc, rs = rays[r, 0], rays[r, 1]
            dx, dy = c * rc - s * rs, s * rc + c * rs
            denom = dx * ey - dy * ex
            if denom * orient >= 0:
                continue
            cnt[N_PAIR_DENOM] += 1
            un = aox * dy - aoy * dx
            t_lim = min(best, t_max) * (1.0 + K._SLACK)
            if denom > 0:
                if tn < 0 or un < 0 or un > denom * (1.0 + K._SLACK) or tn > t_lim * denom:
                    continue
            elif tn > 0 or un > 0 or un < denom * (1.0 + K._SLACK) or tn < t_lim * denom:
                continue
            cnt[N_PAIR_DIV] += 1
            t = tn / denom
            u = un / denom
            if t >= 0 and u >= 0 and u <= 1 and t < best:
                best = t
    return best


@njit(**HOT)
def count_sense(x, y, th, w, geo, mc, irg, cnt, dist):
    """kernels.sense's loops at pose (x, y, th) in world w: dist (8,) as sense's, counts
    into cnt (the reading's noise is irrelevant to the work: the interpolation is counted)."""
    r, t_max = mc[K.MC_RADIUS], mc[K.MC_IR_RANGE]
    c, s = math.cos(th), math.sin(th)
    sensor_cs, ray_cs = irg[0], irg[1]
    box, circles, radii, circ_range, cell_quads = geo[11], geo[2], geo[3], geo[4], geo[9]
    xp = irg[2]
    n_rays = ray_cs.shape[1]
    lo, hi = count_cell(x, y, w, geo, cnt)
    cnt[N_SENSE] += 1
    for i in range(sensor_cs.shape[0]):
        sc, ss = sensor_cs[i, 0], sensor_cs[i, 1]
        ox = x + r * (c * sc - s * ss)
        oy = y + r * (s * sc + c * ss)
        fx0, fy0, fx1, fy1 = ox, oy, ox, oy
        for j in range(n_rays):
            ex = ox + t_max * (c * ray_cs[i, j, 0] - s * ray_cs[i, j, 1])
            ey = oy + t_max * (s * ray_cs[i, j, 0] + c * ray_cs[i, j, 1])
            fx0, fx1, fy0, fy1 = min(fx0, ex), max(fx1, ex), min(fy0, ey), max(fy1, ey)
        fx0, fy0, fx1, fy1 = fx0 - K._FAN_MARGIN, fy0 - K._FAN_MARGIN, fx1 + K._FAN_MARGIN, fy1 + K._FAN_MARGIN
        d = np.inf
        for k in range(lo, hi):
            cnt[N_BOX_VISIT] += 1
            q = cell_quads[k]
            if box[q, 0] <= fx1 and box[q, 2] >= fx0 and box[q, 1] <= fy1 and box[q, 3] >= fy0:
                cnt[N_BOX_FAN] += 1
                d = count_fan_quad(ox, oy, c, s, ray_cs[i], q, geo, t_max, d, cnt)
        for k in range(circ_range[w, 0], circ_range[w, 1]):
            for j in range(n_rays):
                cnt[N_RAY_CIRCLE] += 1
                rc, rs = ray_cs[i, j, 0], ray_cs[i, j, 1]
                fx, fy = ox - circles[k, 0], oy - circles[k, 1]
                if (fx * fx + fy * fy) - radii[k] ** 2 > 0:
                    cnt[N_RC_SQRT] += 1
                d = K.ray_circle(ox, oy, c * rc - s * rs, s * rc + c * rs, circles[k, 0], circles[k, 1], radii[k], d)
        dist[i] = d if d <= t_max else np.inf
        # reading(): np.interp's search loop runs only for d inside the curve's span
        n = xp.shape[0]
        if xp[0] <= d < xp[n - 1]:
            j = 0
            while xp[j + 1] <= d:
                j += 1
                cnt[N_INTERP] += 1


@njit(**HOT)
def count_clearance(x, y, w, geo, radius, cnt):
    """kernels.clearance's loop bounds: boxes x 4 edges (a division and a sqrt each), circles."""
    lo, hi = K.cell_range(x, y, w, geo)
    cnt[N_CLEAR] += 1
    cnt[N_CLEAR_EDGE] += 4 * (hi - lo)
    cnt[N_CLEAR_CIRCLE] += geo[4][w, 1] - geo[4][w, 0]
    return K.clearance(x, y, w, geo, radius)


@njit(**HOT)
def count_episode(traj, steps, w, geo, mc, irg, cnt):
    """Counts of one episode from its recorded poses traj[0..steps]: a sensing at each
    pose, and kernels.step's clearance / path_blocked work between consecutive poses."""
    dist = np.zeros(irg[0].shape[0])
    r, dt, n_sub, cap = mc[K.MC_RADIUS], mc[K.MC_DT], int(mc[K.MC_SUBSTEPS]), mc[K.MC_IR_RANGE]
    x0, y0, th0 = traj[0, 0], traj[0, 1], traj[0, 2]
    count_sense(x0, y0, th0, w, geo, mc, irg, cnt, dist)
    clear0 = K.clearance(x0, y0, w, geo, r)  # reset's clearance (not a step's)
    for t in range(1, steps + 1):
        x1, y1, th1 = traj[t, 0], traj[t, 1], traj[t, 2]
        cnt[N_STEP] += 1
        if x1 == x0 and y1 == y0:  # held (contact) or v = 0: x1 unknown
            cnt[N_CONTACT] += 1
            count_clearance(x0, y0, w, geo, r, cnt)
        else:
            half = 0.5 * (th1 - th0)
            chord = math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
            vdt = chord / K.arc_factor(half)  # |v| dt of the arc that was run
            if (x1 - x0) * math.cos(th0 + half) + (y1 - y0) * math.sin(th0 + half) < 0:
                vdt = -vdt  # v < 0: backwards along the heading
            clear1 = count_clearance(x1, y1, w, geo, r, cnt)
            if not (min(clear0, cap) + min(clear1, cap) > abs(vdt)):  # path_blocked's skip test
                cnt[N_SUBSTEP_RUNS] += 1
                for k in range(1, n_sub):  # it moved: no substep blocked
                    cnt[N_SUBSTEP] += 1
                    tk = k * dt / n_sub
                    hk = half * tk / dt
                    ck = vdt * tk / dt * K.arc_factor(hk)
                    count_clearance(x0 + ck * math.cos(th0 + hk), y0 + ck * math.sin(th0 + hk), w, geo, r, cnt)
            clear0 = clear1
        count_sense(x1, y1, th1, w, geo, mc, irg, cnt, dist)
        x0, y0, th0 = x1, y1, th1


@njit(**HOT)
def count_all(traj, steps_run, world_of, geo, mc, irg):
    cnt = np.zeros(N_COUNTERS)
    for e in range(traj.shape[0]):
        count_episode(traj[e], steps_run[e], world_of[e], geo, mc, irg, cnt)
    return cnt


# --- 2. unit costs ----------------------------------------------------------------------
@njit(**HOT)
def _u_pair(x, reps):
    """8 independent scalar chains acc_i += x[k] * w_i: mul + add pairs, throughput."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    for _ in range(reps):
        for k in range(x.shape[0]):
            v = x[k]
            a0 += v * 1.01
            a1 += v * 1.02
            a2 += v * 1.03
            a3 += v * 1.04
            a4 += v * 1.05
            a5 += v * 1.06
            a6 += v * 1.07
            a7 += v * 1.08
    return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7


@njit(**HOT)
def _u_chain(x, w, reps):
    """One dependent chain s += w[k] * x[k] (a NEAT node's sum): latency per term."""
    s = 0.0
    for _ in range(reps):
        for k in range(x.shape[0]):
            s += w[k] * x[k]
    return s


@njit(**HOT)
def _u_lane_chain(out, coef, S, n, reps):
    """lanes.dense_row: one 8-lane vector chain out += coef[i] * S[i, lanes] (the ESN's
    reservoir rows and readout): per term, 8 robots."""
    for _ in range(reps):
        dense_row(out, 0, coef, 0, n, S, 0, True)
    return out[0]


@njit(**HOT)
def _u_div(x, y, reps):
    a0 = a1 = 0.0
    for _ in range(reps):
        for k in range(0, x.shape[0], 2):
            a0 += x[k] / y[k]
            a1 += x[k + 1] / y[k + 1]
    return a0 + a1


@njit(**HOT)
def _u_sqrt(x, reps):
    a0 = a1 = 0.0
    for _ in range(reps):
        for k in range(0, x.shape[0], 2):
            a0 += math.sqrt(x[k])
            a1 += math.sqrt(x[k + 1])
    return a0 + a1


@njit(**HOT)
def _u_sincos(x, reps):
    a0 = a1 = 0.0
    for _ in range(reps):
        for k in range(x.shape[0]):
            a0 += math.sin(x[k])
            a1 += math.cos(x[k])
    return a0 + a1


@njit(**HOT)
def _u_tanh(x, reps):
    a0 = a1 = 0.0
    for _ in range(reps):
        for k in range(0, x.shape[0], 2):
            a0 += E.tanh(x[k])
            a1 += E.tanh(x[k + 1])
    return a0 + a1


@njit(**HOT)
def _u_neat_tanh(x, reps):
    a0 = a1 = 0.0
    for _ in range(reps):
        for k in range(0, x.shape[0], 2):
            a0 += neat_net.neat_tanh(x[k])
            a1 += neat_net.neat_tanh(x[k + 1])
    return a0 + a1


@njit(**HOT)
def _u_tanh_all(x, buf, reps):
    for _ in range(reps):
        buf[:] = x
        E.tanh_all(buf, buf.shape[0])
    return buf[0]


@njit(**HOT)
def _u_copy(x, buf, reps):
    for _ in range(reps):
        buf[:] = x
    return buf[0]


@njit(**HOT)
def _u_load_branch(x, idx, thr, reps):
    """An indexed L1 load and a predictable compare-branch (the box and edge tests); the
    two integer updates keep LLVM from turning it into vector selects."""
    n = 0
    m = 0
    for _ in range(reps):
        for k in range(idx.shape[0]):
            if x[idx[k]] <= thr:
                n += k
            else:
                m += 1
    return n + m


def _ns_per(fn, args, units, repeats):
    """Median ns per unit, by process CPU time (single thread: the time the loop ran, not
    the time another process held the core)."""
    fn(*args)
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn(*args)
        ts.append(time.process_time() - t0)
    return statistics.median(ts) / units * 1e9


def unit_costs(repeats=7, scale=1.0):
    """ns per unit (single thread, numba)."""
    rng = np.random.default_rng(1)
    n = 2048  # 16 KB: L1-resident (Zen 1: 32 KB L1d)
    reps = max(1, int(500 * scale))
    x = rng.uniform(0.5, 2.0, n)
    y = rng.uniform(0.5, 2.0, n)
    z = rng.normal(0, 1.5, n)
    u = {}
    u["pair"] = _ns_per(_u_pair, (x, reps), 8 * n * reps, repeats)
    u["chain"] = _ns_per(_u_chain, (x, y, reps), n * reps, repeats)
    m = 256  # 256 terms x 8 lanes: 16 KB
    S = rng.uniform(-1, 1, m * LANES)
    out = np.zeros(LANES)
    u["lane_chain8"] = _ns_per(_u_lane_chain, (out, x[:m].copy(), S, m, reps * 8), m * reps * 8, repeats)
    u["div"] = _ns_per(_u_div, (x, y, reps), n * reps, repeats)
    u["sqrt"] = _ns_per(_u_sqrt, (x, reps), n * reps, repeats)
    u["sincos"] = _ns_per(_u_sincos, (z, max(1, reps // 4)), 2 * n * max(1, reps // 4), repeats)
    u["tanh"] = _ns_per(_u_tanh, (z, reps), n * reps, repeats)
    u["neat_tanh"] = _ns_per(_u_neat_tanh, (z * 0.4, reps), n * reps, repeats)
    buf = np.zeros(n)
    copy = _ns_per(_u_copy, (z, buf, reps), n * reps, repeats)
    u["tanh_lane"] = _ns_per(_u_tanh_all, (z, buf, reps), n * reps, repeats) - copy
    idx = rng.integers(0, n, n)
    u["load_branch"] = _ns_per(_u_load_branch, (x, idx, 10.0, reps), n * reps, repeats)  # always taken
    g = np.random.default_rng(2)
    blk = (64, 200, 8)
    u["normal"] = _ns_per(lambda: g.standard_normal(blk), (), int(np.prod(blk)), repeats)
    return u


UNIT_TEXT = {
    "pair": "mul+add pair, scalar, 8 independent chains (throughput)",
    "chain": "mul+add term of one dependent scalar sum (latency: NEAT node sums)",
    "lane_chain8": "mul+add term of one dependent 8-lane vector sum (lanes.dense_row; ESN rows, readout)",
    "div": "division, scalar, 2 independent chains",
    "sqrt": "sqrt, scalar, 2 independent chains",
    "sincos": "math.sin or math.cos (libm call)",
    "tanh": "episodes.tanh, scalar (FFNN)",
    "tanh_lane": "episodes.tanh_all, per value (8-lane vectors; ESN units)",
    "neat_tanh": "neat_net.neat_tanh (libm tanh, clamped)",
    "load_branch": "indexed L1 load + predictable compare-branch",
    "normal": "numpy standard_normal, blocks (64, 200, 8) (Python side, serial)",
}


# --- the work each count stands for, from the code (kernels.py, episodes.py) ------------
# Per event: (mul+add pairs, divisions, sqrts, sin/cos, load-branches). A pair = two
# flops (mul, add, sub, min/max, compare counted alike); loads and branches that are
# not arithmetic counted as load_branch. The numbers are read off the code lines.
WORK = {
    # sense(): cos, sin; cell_range (2 div, ~6 flops); per sensor 8 flops for the origin,
    # per ray 14 flops for the fan's box (n_rays = 3), 4 margins, the reading's ~12 flops
    "sense_fixed": (3 + 8 * (4 + 7 * 3 + 2 + 6), 2 + 8, 0, 2, 8 * 8),  # divisions: cell_range 2, a slope per sensor
    "box_visit": (2, 0, 0, 0, 5),  # q, 4 box loads, up to 4 compares
    "box_fan": (0, 0, 0, 0, 1),  # fan_quad call, orientation load
    "edge": (3.5, 0, 0, 0, 4),  # per box edge: a - o, tn, the facing test (7 flops)
    "pair": (5.5, 0, 0, 0, 2),  # per facing edge x ray: direction, denom, test
    "pair_denom": (6.5, 0, 0, 0, 0),  # un, t_lim, the 4 reject tests (13 flops)
    "pair_div": (2.5, 2, 0, 0, 0),  # t, u and the accept test (5 flops)
    "ray_circle": (11, 0, 0, 0, 4),
    "rc_sqrt": (0, 0, 1, 0, 0),
    "interp": (0.5, 0, 0, 0, 1),
    # step(): quantise, noise, offsets, v, omega, the arc (sin for arc_factor, cos, sin)
    "step_fixed": (20, 2, 0, 3, 16),
    "clear_call": (3, 2, 0, 0, 4),  # cell_range + the result
    "clear_edge": (13, 1, 1, 0, 5),  # per box edge (26 flops, a division, a sqrt)
    "clear_circle": (3, 0, 1, 0, 2),
    "substep_run": (3, 0, 0, 0, 2),
    "substep": (6, 0, 0, 3, 2),  # arc_factor's sin, cos, sin
}


def physics_work(cnt, steps):
    """{event: count per robot-step} from the replica's counters."""
    per = lambda i: cnt[i] / steps  # noqa: E731
    return {
        "sense_fixed": per(N_SENSE),
        "box_visit": per(N_BOX_VISIT),
        "box_fan": per(N_BOX_FAN),
        "edge": 4 * per(N_BOX_FAN),
        "pair": per(N_PAIR),
        "pair_denom": per(N_PAIR_DENOM),
        "pair_div": per(N_PAIR_DIV),
        "ray_circle": per(N_RAY_CIRCLE),
        "rc_sqrt": per(N_RC_SQRT),
        "interp": per(N_INTERP),
        "step_fixed": per(N_STEP),
        "clear_call": per(N_CLEAR),
        "clear_edge": per(N_CLEAR_EDGE),
        "clear_circle": per(N_CLEAR_CIRCLE),
        "substep_run": per(N_SUBSTEP_RUNS),
        "substep": per(N_SUBSTEP),
    }


def physics_floor_ns(work, u):
    """(ns per robot-step, {event: ns}) of the physics from the counted events."""
    parts = {}
    for ev, n in work.items():
        pairs, div, sq, sc, lb = WORK[ev]
        parts[ev] = n * (pairs * u["pair"] + div * u["div"] + sq * u["sqrt"] + sc * u["sincos"] + lb * u["load_branch"])
    return sum(parts.values()), parts


def controller_work(kind, info):
    """(ns-cost terms per robot-step as {unit: count}) of a controller, from its arrays."""
    if kind == "ffnn0":  # 16 mul+add (2 outputs x 8 inputs), 2 tanh, 8 input scalings
        return {"pair": 16 + 8, "tanh": 2, "load_branch": 8}
    if kind == "esn":
        n, nnz = info["n"], info["nnz"]
        # reservoir: nnz terms (8 inputs per row + W's nonzeros) of ordered 8-lane sums,
        # n tanh; readout 2 n terms; 2 tanh; the input scaling (8), the state copy (n)
        return {"lane_chain8": (nnz + 2 * n) / LANES, "tanh_lane": n + 2, "pair": 8, "load_branch": n / LANES}
    if kind == "neat":  # links of ordered scalar sums, a tanh per node
        return {
            "chain": info["links"],
            "neat_tanh": info["nodes"],
            "pair": 2 * info["nodes"] + 8,
            "load_branch": 2 * info["links"] + 16,
        }
    raise ValueError(kind)


def controller_text(kind, info):
    if kind == "ffnn0":
        return "16 multiply-adds, 2 tanh"
    if kind == "esn":
        return (
            f"{info['nnz']} reservoir multiply-adds (8 W_in + W's nonzeros per row), {info['n']} tanh "
            f"(8-lane), readout {2 * info['n']} terms + 2 tanh"
        )
    return f"{info['links']:.2f} link multiply-adds, {info['nodes']:.2f} tanh (libm)"


def fitness_work(world):
    """accumulate(): maze = Coverage (coverage_cell: 2 divisions) + no targets; comb =
    TolmanFd's 2 targets (a sqrt each)."""
    if world == "maze":
        return {"div": 2, "pair": 6, "load_branch": 3}
    return {"sqrt": 2, "pair": 6, "load_branch": 4}


def terms_ns(terms, u):
    return sum(n * u[k] for k, n in terms.items())


# --- the cases --------------------------------------------------------------------------
class _Record:
    """A fitness that keeps the trajectories (the inner fitness' requirements kept)."""

    record_trajectory = True

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __call__(self, stats):
        return self.inner(stats)


def neat_nets(n_genomes, seed=3):
    """Nets of the size chapter 5 evolves: neat-python's initial population (the chapter's
    config) mutated 25 times each, one mutation per generation of a K = 16 run."""
    import neat
    from khepera_experiments.tolman_task import NEATSetting, neat_config

    cfg = neat_config(NEATSetting(pop_size=max(n_genomes, 2)))
    pop = neat.Population(cfg, seed=seed)
    genomes = list(pop.population.values())[:n_genomes]
    for g in genomes:
        for _ in range(25):
            g.mutate(cfg.genome_config)
    return neat_net.compile_nets(genomes, cfg)


def make_case(world, kind, args, rng):
    """dict(run=callable(fitness) -> EpisodeResult, runner=kernel name, info=...)."""
    if world == "maze":
        maze = load_world("thesis_maze")
        G, K_ep, T = args.robots, 1, args.steps
        ws, kw = WorldSet(maze), dict(epochs=1, steps=T, terminate_on_contact=False)
        fit = Coverage()
    else:
        comb = COMB_PRESETS["gated2"] if world == "late" else GATED_COMB
        combs = draw_combs(16, rng=rng, geometry=comb.geometry)
        worlds, x, z, _ = comb_arrays(combs)
        ws = WorldSet(worlds)
        G, K_ep, T = args.comb_genomes, 16, comb.steps
        kw = dict(epochs=16, steps=T, world_index=np.arange(16), terminate_on_contact=comb.contact == "end")
        fit = TolmanFd(z, x)
    kw.update(noise_source="fast", seed=int(rng.integers(1 << 30)))
    info = {"robots": G * K_ep}
    if kind == "neat":
        nets = neat_nets(G)
        per_g = np.diff(nets.eval_ptr)
        links = np.array(
            [nets.link_ptr[nets.eval_ptr[g + 1]] - nets.link_ptr[nets.eval_ptr[g]] for g in range(len(nets))]
        )
        info.update(nodes=float(per_g.mean()), links=float(links.mean()), hidden=float(nets.n_hidden().mean()))
        run = lambda f: neat_net.run_neat_episodes(ws, nets, fitness=f, **kw)  # noqa: E731
        info["kernel"] = "neat_net.neat_episodes"
        return dict(run=run, fit=fit, ws=ws, info=info)
    if world == "late":
        champ = load_controller(CHAPTER_CELLS / LATE_CELL[kind] / "controllers" / "run_000.npz")
        ctrl, x0 = champ.family, champ.genome
        genomes = np.vstack([x0, x0 + rng.normal(0, LATE_SD, (G - 1, x0.shape[1]))])
    elif kind == "ffnn0":
        ctrl = FFNN(0)
        genomes = rng.uniform(-1, 1, (G, ctrl.n_weights))
    else:
        ctrl = ESN(Reservoir.random(100, density=0.1, spectral_radius=0.9, seed=0))
        genomes = (
            rng.uniform(-1, 1, (G, ctrl.n_weights)) if world == "maze" else rng.normal(0, 0.5, (G, ctrl.n_weights))
        )
    if kind == "esn":
        ptr = ctrl.kernel_args(genomes[:1])["ptr"]
        info.update(n=ctrl.n, nnz=int(ptr[0, -1] - ptr[0, 0]))
    run = lambda f: run_episodes(ws, ctrl, genomes, fitness=f, **kw)  # noqa: E731
    info["kernel"] = "episodes.run_episodes"
    return dict(run=run, fit=fit, ws=ws, info=info)


def capture_kernel(case):
    """Run the case once through its runner; return the kernel calls' argument tuples (one
    per chunk of robots) and the result. The runner looks the kernel up by module
    attribute at call time, so a recording wrapper sees exactly what a real call passes."""
    calls = []
    mod, name = (E, "run_episodes") if case["info"]["kernel"].startswith("episodes") else (neat_net, "neat_episodes")
    real = getattr(mod, name)

    def rec(*a):
        calls.append(a)
        return real(*a)

    setattr(mod, name, rec)
    try:
        res = case["run"](case["fit"])
    finally:
        setattr(mod, name, real)
    return real, calls, res


def time_kernel(real, calls, repeats):
    """(median wall s, median process CPU s) of the kernel calls, first call not timed."""

    if real is E.run_episodes:  # its last argument sizes the slots by the threads it runs on
        calls = [a[:-1] + (numba.get_num_threads(),) for a in calls]

    def once():
        t0, c0 = time.perf_counter(), time.process_time()
        for a in calls:
            real(*a)
        return time.perf_counter() - t0, time.process_time() - c0

    once()
    runs = [once() for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def time_whole(case, repeats):
    """(median wall s, median process CPU s) of the whole runner call."""
    case["run"](case["fit"])
    runs = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        case["run"](case["fit"])
        runs.append((time.perf_counter() - t0, time.process_time() - c0))
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def replica_inputs(case):
    """(trajectories (E, T + 1, 3), steps_run, world_of, geo, mc, irg, kernel, kernel calls)
    of the case: the trajectories of one recorded run, the kernel's arrays from a real call
    (the same seed as the timed runs, so the same poses)."""
    st = case["run"](_Record(case["fit"])).stats
    real, calls, _ = capture_kernel(case)
    a = calls[0]
    return (
        np.ascontiguousarray(st.trajectory),
        st.steps_run.astype(np.int64),
        st.world_index.astype(np.int64),
        a[7],
        a[8],
        a[9],
        real,
        calls,
    )


def count_case(case):
    """Replica counters on the recorded poses, robot-steps run, (kernel, its calls)."""
    traj, steps_run, world_of, geo, mc, irg, real, calls = replica_inputs(case)
    return count_all(traj, steps_run, world_of, geo, mc, irg), int(steps_run.sum()), (real, calls)


# --- 3. serial parts ---------------------------------------------------------------------
def serial_parts(args, rng, repeats):
    """ns per robot-step (CPU time) of the Python-side work: noise blocks (fast and exact
    sources) and, for the comb, one generation's mazes + WorldSet."""
    out = {}
    B, T = 448, 200
    for name, make in (
        ("FastNoise", lambda: FastNoise(7, B, True, True, np.zeros(B, bool))),
        (
            "ExactNoise",
            lambda: ExactNoise.from_seeds(np.arange(B), wheel_on=True, ir_on=True, kick_on=np.zeros(B, bool)),
        ),
    ):

        def draw():
            src = make()
            src.take_wheel(T), src.take_kick(T), src.take_ir(T + 1)

        draw()
        ts = []
        for _ in range(repeats):
            t0 = time.process_time()
            draw()
            ts.append(time.process_time() - t0)
        out[name] = statistics.median(ts) / (B * T) * 1e9

    def generation():
        combs = draw_combs(16, rng=rng, geometry=GATED_COMB.geometry)
        worlds, x, z, _ = comb_arrays(combs)
        WorldSet(worlds)

    generation()
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        generation()
        ts.append(time.process_time() - t0)
    out["worldset_gen_s"] = statistics.median(ts)
    return out


def cpu_line():
    try:
        txt = pathlib.Path("/proc/cpuinfo").read_text()
        model = next(ln.split(":", 1)[1].strip() for ln in txt.splitlines() if ln.startswith("model name"))
        mhz = [float(ln.split(":", 1)[1]) for ln in txt.splitlines() if ln.startswith("cpu MHz")]
        return f"{model}, {len(mhz)} cpus, {statistics.median(mhz):.0f} MHz (cpuinfo)"
    except (OSError, StopIteration, ValueError):
        return "cpu unknown"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=1000, help="maze: B robots")
    ap.add_argument("--steps", type=int, default=1000, help="maze: T steps")
    ap.add_argument("--comb-genomes", type=int, default=19, help="comb: G genomes x 16 epochs (19: the ESN's lambda)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    ap.add_argument("--only", nargs="*", default=None, help="cases as world:kind, e.g. maze:ffnn0 comb:esn")
    args = ap.parse_args()
    if args.quick:
        args.robots, args.steps, args.comb_genomes, args.repeats = 64, 100, 4, 3
    print(f"# bench_floor  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  load {os.getloadavg()}")
    print(f"# {cpu_line()}; numba {numba.__version__}, threads available {numba.config.NUMBA_NUM_THREADS}")
    numba.set_num_threads(1)
    u = unit_costs(repeats=max(3, args.repeats), scale=0.2 if args.quick else 1.0)
    print("## unit costs (ns, single thread, medians)")
    for k, v in u.items():
        print(f"  {k:12s} {v:7.3f}  {UNIT_TEXT[k]}")
    rng = np.random.default_rng(2010)
    cases = [(w, k) for w in ("maze", "comb") for k in ("ffnn0", "esn", "neat")] + [("late", "ffnn0"), ("late", "esn")]
    if args.only:
        cases = [c for c in cases if f"{c[0]}:{c[1]}" in args.only]
    ser = serial_parts(args, rng, max(3, args.repeats))
    rows, split = [], {}
    for world, kind in cases:
        case = make_case(world, kind, args, rng)
        numba.set_num_threads(1)
        cnt, steps, (real, calls) = count_case(case)
        work = physics_work(cnt, steps)
        normals = sum(z.size for a in calls for z in a[3:6] if z.shape[1] > 1) / steps
        phys_ns, parts = physics_floor_ns(work, u)
        ctrl_ns = terms_ns(controller_work(kind, case["info"]), u)
        fit_ns = terms_ns(fitness_work(world), u)
        floor = phys_ns + ctrl_ns + fit_ns
        meas, whole = {}, {}
        for th in (1, 2):
            numba.set_num_threads(th)
            wall, cpu = time_kernel(real, calls, args.repeats)
            meas[th] = wall / steps * 1e9
            w_wall, w_cpu = time_whole(case, args.repeats)
            whole[th] = w_wall / steps * 1e9
            if th == 1:
                cpu1, whole_cpu1 = cpu / steps * 1e9, w_cpu / steps * 1e9
        numba.set_num_threads(1)
        info = case["info"]
        print(
            f"## {world} {kind}: {info['robots']} robots, {steps} robot-steps "
            f"({steps / info['robots']:.1f} steps/episode), kernel {info['kernel']} in {len(calls)} chunk(s)"
            + (
                f"; nets: {info['nodes']:.2f} evaluated nodes ({info['hidden']:.2f} hidden), "
                f"{info['links']:.2f} links"
                if kind == "neat"
                else ""
            )
            + (f"; reservoir nnz (with W_in) {info['nnz']}" if kind == "esn" else "")
        )
        print(
            f"  counted per robot-step: sensings {cnt[N_SENSE] / steps:.3f}, boxes visited {work['box_visit']:.1f}, "
            f"passing the fan test {work['box_fan']:.2f}, facing edges {cnt[N_EDGE_FACE] / steps:.2f}, "
            f"edge x ray pairs {work['pair']:.1f} (denom test passed {work['pair_denom']:.1f}, "
            f"reaching a division {work['pair_div']:.2f}), ray_circle {work['ray_circle']:.1f}, "
            f"interp steps {work['interp']:.1f}"
        )
        print(
            f"  clearance calls {work['clear_call']:.3f} with {work['clear_edge']:.1f} edges "
            f"(path_blocked run on {work['substep_run']:.3f} of the steps, {work['substep']:.3f} substep "
            f"clearances); contact (held) steps {cnt[N_CONTACT] / steps:.1%}; normals drawn {normals:.1f} (2 wheel + 8 IR a "
            f"step, drawn for all T steps before the kernel runs)"
        )
        cw = controller_work(kind, info)
        print(
            "  controller per robot-step: "
            + controller_text(kind, info)
            + "; units "
            + ", ".join(f"{k} {v:.1f}" for k, v in cw.items())
        )
        top = sorted(parts.items(), key=lambda kv: -kv[1])[:4]
        print(
            f"  floor ns/robot-step: physics {phys_ns:.1f} (largest: "
            + ", ".join(f"{k} {v:.1f}" for k, v in top)
            + f"), controller {ctrl_ns:.1f}, fitness {fit_ns:.1f}"
            f" -> {floor:.1f}"
        )
        groups = {
            "sensing": (
                "sense_fixed",
                "box_visit",
                "box_fan",
                "edge",
                "pair",
                "pair_denom",
                "pair_div",
                "ray_circle",
                "rc_sqrt",
                "interp",
            ),
            "clearance": ("clear_call", "clear_edge", "clear_circle", "substep_run", "substep"),
            "step": ("step_fixed",),
        }
        print(
            "  physics floor by part: "
            + ", ".join(
                f"{g} {sum(parts[e] for e in evs):.1f} ({sum(parts[e] for e in evs) / phys_ns:.0%})"
                for g, evs in groups.items()
            )
        )
        cull = parts["box_visit"] * (1 - work["box_fan"] / max(work["box_visit"], 1e-12))
        print(f"  of which visiting boxes that fail the fan test {cull:.1f} (what perfect culling would save)")
        print(
            f"  measured kernel ns/robot-step: 1 thread {meas[1]:.1f} wall (x{meas[1] / floor:.2f} the floor), "
            f"{cpu1:.1f} CPU (x{cpu1 / floor:.2f}), "
            f"2 threads {meas[2]:.1f} (x{meas[2] / (floor / 2):.2f} the floor / 2; speed-up {meas[1] / meas[2]:.2f})"
        )
        serial1 = whole_cpu1 - cpu1  # CPU times: steadier than wall on a shared machine
        gen = ser["worldset_gen_s"] * 1e9 / steps if world != "maze" else 0.0
        s = serial1 + gen
        amdahl = (s + cpu1) / (s + cpu1 / 2)
        print(f"  serial noise floor: {normals:.1f} normals x {u['normal']:.1f} ns = {normals * u['normal']:.1f} ns")
        print(
            f"  whole run_episodes ns/robot-step: 1 thread {whole[1]:.1f}, 2 threads {whole[2]:.1f} "
            f"(speed-up {whole[1] / whole[2]:.2f}); serial Python-side {serial1:.1f} (CPU)"
            + (f" + the generation's WorldSet {gen:.1f}" if world != "maze" else "")
            + f" -> Amdahl bound on 2 threads {amdahl:.2f}"
        )
        if world != "maze":
            n_gen = steps / 1e6
            print(
                f"  per generation ({info['robots']} episodes): kernel {cpu1 * n_gen:.1f} ms CPU (1 thread), "
                f"{meas[2] * n_gen:.1f} ms wall (2 threads); Python-side {serial1 * n_gen:.1f} ms; WorldSet "
                f"{ser['worldset_gen_s'] * 1e3:.1f} ms"
            )
        rows.append((world, kind, floor, meas[1], cpu1, meas[2], whole[1], whole[2], s))
        split[(world, kind)] = (phys_ns + fit_ns, ctrl_ns, cpu1)
    print("## serial parts (ns per robot-step, CPU time, single thread)")
    print(
        f"  noise blocks (448 robots x 200 steps, 10 normals a step): FastNoise {ser['FastNoise']:.1f}, "
        f"ExactNoise {ser['ExactNoise']:.1f}; 16 gated combs + WorldSet: {ser['worldset_gen_s'] * 1e3:.2f} ms "
        f"a generation"
    )
    print("## summary (ns per robot-step; ratio = measured / floor, 2 threads against floor / 2)")
    print(
        "| world | controller | floor | kernel 1 thread wall | ratio | CPU | ratio | 2 threads wall | ratio "
        "(floor / 2) | whole 1 thr | whole 2 thr | serial |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for world, kind, floor, m1, c1, m2, w1, w2, s in rows:
        print(
            f"| {world} | {kind} | {floor:.0f} | {m1:.0f} | {m1 / floor:.2f} | {c1:.0f} | {c1 / floor:.2f} | "
            f"{m2:.0f} | {m2 / (floor / 2):.2f} | {w1:.0f} | {w2:.0f} | {s:.0f} |"
        )
    for (world, kind), (phys, ctrl, cpu1) in split.items():
        base = split.get((world, "ffnn0"))
        if kind != "ffnn0" and base is not None:
            # the controller's share: this kernel minus the FFNN-0 kernel in the same world,
            # less the physics floor's difference (their robots drive differently)
            extra = cpu1 - base[2] - (phys - base[0])
            print(
                f"  {world} {kind}: controller measured {extra:.0f} ns CPU (kernel - FFNN-0 kernel - physics floor "
                f"difference) vs its floor {ctrl:.0f} ns: x{extra / ctrl:.2f}"
            )


if __name__ == "__main__":
    main()
