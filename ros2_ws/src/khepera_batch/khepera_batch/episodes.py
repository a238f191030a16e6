"""Parallel loops over robots (numba prange): reset, one step, and whole episodes with
the controllers and the fitness accumulators in the same loop.

The step order is the simulator's (simulator.py docstring): command -> noise and
disturbances -> integrate -> contact flag -> kicks -> IR on the new pose. Noise comes in
pre-drawn blocks (noise.py): zw (B, T, 2) wheel, zk (B, T, 3) kicks, zi (B, T + 1, 8) IR,
row 0 of zi being the sensing at reset.

Controllers (controllers.py) in the kernel, family code `fam`:
  FAM_FFNN: thesis §3.3.3, weights ffw (G, n_weights), `hidden` hidden tanh units;
  FAM_ESN:  reservoir r = res_of[g]: x <- tanh(W_in[r] u + W[r] x) (with leak a < 1:
            x <- (1 - a) x + a tanh(...), ours), [W_in | W] in CSR
            (ptr (R, N + 1) absolute, idx, val; columns 0..K-1 the inputs, K.. the
            units), readout y = tanh(ro[g] . [x, (u), 1]).
Inputs u = proximity * in_scale, command = quantise(out_scale * y) (thesis §3.3.4: integers,
rounded by the profile's mode, or floats).
In run_episodes a thread steps LANES robots in lock-step so that their reservoir updates
and readouts vectorise across robots (lanes.py); each robot is computed exactly as it
would be alone.
Note: numba's cache keys a function on its own file only: after editing kernels.py or
lanes.py, delete khepera_batch/__pycache__ (or touch this file), or stale compiled callers stay
in use.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import kernels as K
from .lanes import LANES, csr_rows, dense_row, tanh_intrinsic

FAM_FFNN, FAM_ESN = 0, 1


@njit(cache=True, parallel=True)
def clearance_all(world_of, xy, geo, radius, out):
    """out[b] = clearance (m) of a disc of `radius` at xy[b] in world world_of[b]."""
    for b in prange(xy.shape[0]):
        out[b] = K.clearance(xy[b, 0], xy[b, 1], world_of[b], geo, radius)


@njit(cache=True, parallel=True)
def reset_all(world_of, start, zi, geo, mc, irg, pose, clear, enc, exe, prox, dist):
    """Robots to their start poses; sense once (row zi[:, 0]); clear the counters."""
    for b in prange(pose.shape[0]):
        w = world_of[b]
        pose[b, :] = start[b, :]
        enc[b, :] = 0.0
        exe[b, :] = 0.0
        clear[b] = K.clearance(pose[b, 0], pose[b, 1], w, geo, mc[K.MC_RADIUS])
        K.sense(b, w, pose, geo, mc, irg, zi[b, 0], prox, dist)


@njit(cache=True, parallel=True)
def step_all(world_of, cmd, time_s, zw, zk, zi, active, geo, mc, irg, dp, pose, clear, enc, exe, contact, prox, dist):
    """One step of every active robot with commands cmd (B, 2) in speed units."""
    for b in prange(pose.shape[0]):
        if not active[b]:
            contact[b] = False
            continue
        w = world_of[b]
        contact[b] = K.step(b, w, cmd[b, 0], cmd[b, 1], time_s, zw[b], zk[b], geo, mc, dp[b], pose, clear, enc, exe)
        K.sense(b, w, pose, geo, mc, irg, zi[b], prox, dist)


@njit(cache=True, parallel=True)
def run_commands(
    world_of,
    cmds,
    t0,
    zw,
    zk,
    zi,
    active,
    terminate,
    geo,
    mc,
    irg,
    dp,
    pose,
    clear,
    enc,
    exe,
    contact,
    prox,
    dist,
    first_contact,
    traj,
    record,
):
    """T = cmds.shape[0] steps of every active robot with commands cmds (T, B, 2), speed
    units, from step t0; noise rows zw/zk/zi[:, t] (IR: the sensing after step t). The
    same numbers as T calls of step_all; traj (B, T, 3) poses after each step if record."""
    dt = mc[K.MC_DT]
    for b in prange(pose.shape[0]):
        if not active[b]:
            contact[b] = False
            continue
        w = world_of[b]
        for t in range(cmds.shape[0]):
            c = K.step(
                b,
                w,
                cmds[t, b, 0],
                cmds[t, b, 1],
                (t0 + t) * dt,
                zw[b, _row(zw, t)],
                zk[b, _row(zk, t)],
                geo,
                mc,
                dp[b],
                pose,
                clear,
                enc,
                exe,
            )
            K.sense(b, w, pose, geo, mc, irg, zi[b, _row(zi, t)], prox, dist)
            contact[b] = c
            if c and first_contact[b] < 0:
                first_contact[b] = t0 + t + 1
            if record:
                traj[b, t, :] = pose[b, :]
            if c and terminate:
                active[b] = False
                break


@njit(**K.HOT)
def coverage_cell(x, y, bounds_w, ni, nj):
    """Index i * nj + j of the coverage cell of (x, y) over the world bounds
    (xmin, ymin, xmax, ymax) divided in ni x nj (thesis §3.3.4); -1 outside."""
    fx = (x - bounds_w[0]) / (bounds_w[2] - bounds_w[0]) * ni
    fy = (y - bounds_w[1]) / (bounds_w[3] - bounds_w[1]) * nj
    if not (fx >= 0.0 and fy >= 0.0 and fx < ni and fy < nj):
        return -1
    return int(fx) * nj + int(fy)


@njit(**K.HOT)
def cover_disc(x, y, r, bounds_w, ni, nj, explored, b):
    """Mark explored[b] for every coverage cell the disc of radius r at (x, y) overlaps
    (footprint coverage; the profile's coverage = "footprint")."""
    cw = (bounds_w[2] - bounds_w[0]) / ni
    ch = (bounds_w[3] - bounds_w[1]) / nj
    i0 = max(0, int(math.floor((x - r - bounds_w[0]) / cw)))
    i1 = min(ni - 1, int(math.floor((x + r - bounds_w[0]) / cw)))
    j0 = max(0, int(math.floor((y - r - bounds_w[1]) / ch)))
    j1 = min(nj - 1, int(math.floor((y + r - bounds_w[1]) / ch)))
    for i in range(i0, i1 + 1):
        cx0 = bounds_w[0] + i * cw
        px = min(max(x, cx0), cx0 + cw)
        for j in range(j0, j1 + 1):
            cy0 = bounds_w[1] + j * ch
            py = min(max(y, cy0), cy0 + ch)
            if (px - x) * (px - x) + (py - y) * (py - y) <= r * r:
                explored[b, i * nj + j] = 1


@njit(**K.HOT)
def accumulate(b, w, t, x, y, contact, bounds, ni, nj, explored, targets, min_d, first_contact, n_contacts, cover_r):
    """Trajectory statistics of robot b after step t (1-based; t = 0 at reset: only the
    explored cell): explored cells (the centre's, or with cover_r > 0 every cell under the
    disc), min distance (m) to each target of world w (steps 1..T, thesis §5.3.2), first
    contact step (-1: none) and contact count."""
    if ni > 0:
        if cover_r > 0:
            cover_disc(x, y, cover_r, bounds[w], ni, nj, explored, b)
        else:
            c = coverage_cell(x, y, bounds[w], ni, nj)
            if c >= 0:
                explored[b, c] = 1
    if t == 0:
        return
    for p in range(targets.shape[1]):
        dx, dy = x - targets[w, p, 0], y - targets[w, p, 1]
        d = math.sqrt(dx * dx + dy * dy)
        if d < min_d[b, p]:
            min_d[b, p] = d
    if contact:
        n_contacts[b] += 1
        if first_contact[b] < 0:
            first_contact[b] = t


@njit(cache=True, parallel=True)
def accumulate_all(
    t,
    world_of,
    active_before,
    pose,
    contact,
    bounds,
    ni,
    nj,
    explored,
    targets,
    min_d,
    first_contact,
    n_contacts,
    steps_run,
    cover_r,
):
    """accumulate() for every robot that was active during step t."""
    for b in prange(pose.shape[0]):
        if active_before[b]:
            accumulate(
                b,
                world_of[b],
                t,
                pose[b, 0],
                pose[b, 1],
                contact[b],
                bounds,
                ni,
                nj,
                explored,
                targets,
                min_d,
                first_contact,
                n_contacts,
                cover_r,
            )
            if t > 0:
                steps_run[b] = t


@njit(**K.HOT)
def ffnn_forward(w, hidden, u, hbuf):
    """Thesis §3.3.3 feed-forward net: 8 linear inputs + bias -> `hidden` tanh -> 2 tanh
    outputs (fully connected layer to layer). Weights w: hidden rows of (inputs, bias),
    then 2 rows of (hidden, bias); with no hidden layer, 2 rows of (inputs, bias)."""
    n_in = u.shape[0]
    if hidden == 0:
        y0 = w[n_in]
        y1 = w[2 * n_in + 1]
        for k in range(n_in):
            y0 += w[k] * u[k]
            y1 += w[n_in + 1 + k] * u[k]
        return tanh(y0), tanh(y1)
    for j in range(hidden):
        s = w[j * (n_in + 1) + n_in]
        for k in range(n_in):
            s += w[j * (n_in + 1) + k] * u[k]
        hbuf[j] = tanh(s)
    off = hidden * (n_in + 1)
    y0 = w[off + hidden]
    y1 = w[off + 2 * hidden + 1]
    for j in range(hidden):
        y0 += w[off + j] * hbuf[j]
        y1 += w[off + hidden + 1 + j] * hbuf[j]
    return tanh(y0), tanh(y1)


# exp(r) on |r| <= ln(2)/2 by its Taylor series to r^13 (remainder < 5e-18), after
# Cody-Waite reduction y = k ln 2 + r; 2^k from a table. Pure arithmetic, so the lane
# loops vectorise it (libm's tanh cost 18 ns a call, exp 5 ns, this 3 ns).
_LN2_HI, _LN2_LO, _INV_LN2 = 6.93147180369123816490e-01, 1.90821492927058770002e-10, 1.4426950408889634
_POW2 = np.array([2.0**k for k in range(64)])
_TANH_ONE = 20.0  # tanh(x) rounds to 1.0 beyond this


@njit(**K.HOT)
def tanh(x):
    """tanh(x) as sign(x) (1 - 2 / (exp(2|x|) + 1)): within 3e-16 of np.tanh everywhere
    (absolute; tested). NaN gives +-1 (the kernels never see one: genomes are checked)."""
    a = abs(x)
    if not a <= _TANH_ONE:
        a = _TANH_ONE
    y = 2.0 * a
    k = math.floor(y * _INV_LN2 + 0.5)
    r = (y - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (
        1.0
        + r
        * (
            1 / 2
            + r
            * (
                1 / 6
                + r
                * (
                    1 / 24
                    + r
                    * (
                        1 / 120
                        + r
                        * (
                            1 / 720
                            + r
                            * (
                                1 / 5040
                                + r
                                * (
                                    1 / 40320
                                    + r
                                    * (
                                        1 / 362880
                                        + r * (1 / 3628800 + r * (1 / 39916800 + r * (1 / 479001600 + r / 6227020800)))
                                    )
                                )
                            )
                        )
                    )
                )
            )
        )
    )
    e = p * _POW2[int(k)]
    return math.copysign(1.0 - 2.0 / (e + 1.0), x)


@njit(**K.HOT)
def _row(z, t):
    """Row t of a noise block, or row 0 of a 1-row dummy block (noise that is off)."""
    return t if z.shape[1] > 1 else 0


tanh_lanes = tanh_intrinsic(_LN2_HI, _LN2_LO, _INV_LN2, _TANH_ONE)  # tanh() on a lane vector
TANH_WIDE = 4 * LANES
tanh_wide = tanh_intrinsic(_LN2_HI, _LN2_LO, _INV_LN2, _TANH_ONE, TANH_WIDE)  # 4 lane vectors at once


@njit(**K.HOT)
def tanh_all(a, n):
    """a[q] = tanh(a[q]) for q < n (n a multiple of LANES), in 32-wide then 8-wide vectors
    (lanes.tanh_intrinsic, the same numbers as tanh()). Over a (rows, LANES) array a lane
    loop, short and of constant length, is unrolled into scalar code (16 ns a value); a
    flat loop LLVM vectorises 4 wide (4.5 ns); explicit 8-wide vectors cut the ESN's time
    by a further 18 %, and 4 vectors at a time let their latency-bound chains overlap
    (doc/batch_engine.md)."""
    q = 0
    while q + TANH_WIDE <= n:
        tanh_wide(a, q)
        q += TANH_WIDE
    while q < n:
        tanh_lanes(a, q)
        q += LANES


@njit(**K.HOT)
def esn_lanes(r, n, ptr, idx, val, S, P, leak):
    """Reservoir update x <- tanh(W_in u + W x) (thesis §2.3.4) of the LANES lanes, all on
    reservoir r. [W_in | W] is one CSR matrix (controllers.esn_csr) whose column c is
    S[c * LANES + lane]: S = [u (K lanes-vectors), x (N lane-vectors)], P scratch (N LANES).
    A row's sums are one vector register across lanes (lanes.csr_rows); per lane they run
    in the order of a one-robot loop (0, W_in's terms by input, W's by column)."""
    base = S.shape[0] - n * LANES
    for i in range(n):
        csr_rows(P, i * LANES, val, idx, ptr[r, i], ptr[r, i + 1], S)
    tanh_all(P, n * LANES)
    _new_state(S, base, P, n * LANES, leak)


@njit(**K.HOT)
def _new_state(S, base, P, m, leak):
    """S[base + q] = P[q] (the thesis' update), or with leak < 1 the leaky integrator
    (1 - leak) S + leak P (ours, beside the thesis: results/ch5/memory)."""
    if leak == 1.0:
        for q in range(m):
            S[base + q] = P[q]
    else:
        for q in range(m):
            S[base + q] = (1.0 - leak) * S[base + q] + leak * P[q]


@njit(**K.HOT)
def esn_lane(r, lane, n, ptr, idx, val, S, P, leak):
    """esn_lanes for one lane alone (a group whose lanes run different reservoirs): the
    same sums in the same order."""
    base = S.shape[0] - n * LANES
    for i in range(n):
        s = 0.0
        for p in range(ptr[r, i], ptr[r, i + 1]):
            s += val[p] * S[idx[p] * LANES + lane]
        P[i * LANES + lane] = tanh(s)
    for i in range(n):
        if leak == 1.0:
            S[base + i * LANES + lane] = P[i * LANES + lane]
        else:
            S[base + i * LANES + lane] = (1.0 - leak) * S[base + i * LANES + lane] + leak * P[i * LANES + lane]


@njit(**K.HOT)
def esn_readout_lanes(ro, g, readout_inputs, n_in, n, S, R):
    """The two tanh outputs of every lane on the readout ro[g] (2, N [+ K] + 1) on
    [x, (u), 1], vectorised across the lanes, each lane summed as a one-robot loop sums
    (the terms in order, then the bias): R[o * LANES + lane] = output o of that lane. A
    group holding several genomes calls it once per genome (controller_outputs)."""
    m = ro.shape[2]
    for o in range(2):
        dense_row(R, o * LANES, ro, (g * 2 + o) * m, n, S, n_in * LANES, False)
        if readout_inputs:
            dense_row(R, o * LANES, ro, (g * 2 + o) * m + n, n_in, S, 0, True)
        bias = ro[g, o, m - 1]
        for lane in range(LANES):
            R[o * LANES + lane] = R[o * LANES + lane] + bias
        tanh_lanes(R, o * LANES)


@njit(**K.HOT)
def controller_outputs(
    fam, ep, gen_of, ffw, hidden, res_of, ptr, idx, val, ro, readout_inputs, n, leak, S, u, hbuf, P, R, Y
):
    """Y[:, lane] = the two outputs of the controller of the episode in that lane (ep[lane];
    -1: an idle lane, left out) on its inputs S[k * LANES + lane]."""
    n_in = u.shape[0]
    if fam == FAM_FFNN:
        for lane in range(LANES):
            if ep[lane] >= 0:
                for k in range(n_in):
                    u[k] = S[k * LANES + lane]
                Y[0, lane], Y[1, lane] = ffnn_forward(ffw[gen_of[ep[lane]]], hidden, u, hbuf)
        return
    r0, one_res = -1, True
    for lane in range(LANES):
        if ep[lane] >= 0:
            r = res_of[gen_of[ep[lane]]]
            r0 = r if r0 < 0 else r0
            one_res = one_res and r == r0
    if one_res:
        esn_lanes(r0, n, ptr, idx, val, S, P, leak)  # idle lanes too: their numbers are unused
    else:
        for lane in range(LANES):
            if ep[lane] >= 0:
                esn_lane(res_of[gen_of[ep[lane]]], lane, n, ptr, idx, val, S, P, leak)
    # One vector readout per genome among the lanes (a refilled group holds the last
    # episodes of one genome beside the first of the next), each lane taking its own.
    for lane in range(LANES):
        if ep[lane] < 0:
            continue
        g = gen_of[ep[lane]]
        seen = False
        for l2 in range(lane):
            seen = seen or (ep[l2] >= 0 and gen_of[ep[l2]] == g)
        if seen:
            continue
        esn_readout_lanes(ro, g, readout_inputs, n_in, n, S, R)
        for l2 in range(lane, LANES):
            if ep[l2] >= 0 and gen_of[ep[l2]] == g:
                Y[0, l2], Y[1, l2] = R[l2], R[LANES + l2]


# Slots per thread: a group refills its lanes from its slot's episodes (run_episodes).
# Few large slots leave lanes idle less often (only at a slot's end); more share unequal
# episodes better between threads (numba's prange hands each thread an equal run of
# slots). Which slot an episode is in changes none of its numbers.
SLOTS_PER_THREAD = 4
WANTS = -2  # a lane whose episode ended (or has not begun): start_lane gives it the slot's next


@njit(**K.HOT)
def start_lane(
    lane, e, e_end, n_steps, world_of, start, zi, geo, mc, irg, lp, clear, enc, exe, prox, dist, S, n_res,
    ep, tl, bounds, ni, nj, explored, targets, min_d, first_contact, n_contacts, cover_r, steps_run, pose,
    traj, record,
):  # fmt: skip
    """Put episode e (the slot's next, e < e_end) in `lane`: the robot at its start pose,
    sensed once (row zi[e, 0]), its counters and reservoir state at zero; an episode of
    T = 0 steps ends there and the next is taken. ep[lane] = -1 when the slot has no more.
    Returns the slot's next episode."""
    n_in = prox.shape[1]
    while e < e_end:
        b = e
        e += 1
        w = world_of[b]
        for j in range(3):  # element loops: a slice copy would need numba's runtime (HOT has none)
            lp[lane, j] = start[b, j]
        for j in range(2):
            enc[lane, j] = 0.0
            exe[lane, j] = 0.0
        clear[lane] = K.clearance(lp[lane, 0], lp[lane, 1], w, geo, mc[K.MC_RADIUS])
        K.sense(lane, w, lp, geo, mc, irg, zi[b, 0], prox, dist)
        accumulate(
            b, w, 0, lp[lane, 0], lp[lane, 1], False, bounds, ni, nj, explored, targets, min_d, first_contact,
            n_contacts, cover_r,
        )  # fmt: skip
        if record:
            for j in range(3):
                traj[b, 0, j] = lp[lane, j]
        for i in range(n_res):
            S[(n_in + i) * LANES + lane] = 0.0
        if n_steps > 0:
            ep[lane], tl[lane] = b, 0
            return e
        steps_run[b] = 0
        for j in range(3):
            pose[b, j] = lp[lane, j]
    ep[lane] = -1
    return e


@njit(cache=True, parallel=True)
def run_episodes(
    world_of,
    start,
    n_steps,
    zw,
    zk,
    zi,
    terminate,
    geo,
    mc,
    irg,
    dp,
    fam,
    gen_of,
    ffw,
    hidden,
    res_of,
    ptr,
    idx,
    val,
    ro,
    readout_inputs,
    n_res,
    leak,
    in_scale,
    out_scale,
    bounds,
    ni,
    nj,
    targets,
    pose,
    explored,
    min_d,
    first_contact,
    n_contacts,
    steps_run,
    traj,
    record,
    n_threads,
):
    """Whole episodes of T = n_steps steps, robot b driven by genome gen_of[b]; a thread
    steps LANES robots together (one group), each robot exactly as alone. A group takes
    its episodes from a slot of consecutive ones (SLOTS_PER_THREAD) and refills a lane
    with the slot's next episode as soon as the lane's episode ends, so the lanes stay
    busy when episodes end at different steps (their first contact).

    Inputs, in the order runner.ChunkArgs names them (B episodes of this chunk):
    world_of (B,) world of each episode; start (B, 3) start poses; zw, zk, zi the
    pre-drawn wheel (2 a step), kick (3) and IR (8, T + 1 steps) normals of each robot
    (noise.py: `take_wheel`, `take_kick`, `take_ir`); terminate: end an episode at its first contact; geo: the worlds
    (WorldSet.kernel_args: edges, circles, grid); mc: the model constants (indices
    kernels.MC_*); irg: the IR geometry (params.ir_geometry: sensor directions and
    offsets, ray fan); dp: the disturbance parameters per episode (params.DP_*).
    Then the controller family: fam (FAM_FFNN | FAM_ESN) and gen_of (B,) the genome of
    each episode; FFNN: ffw (G, n) weights, hidden; ESN: res_of (G,) reservoir of each
    genome, ptr/idx/val the [W_in | W] CSR of all reservoirs (controllers.esn_csr), ro
    (G, 2, N + 1 (+ 8)) readouts, readout_inputs, n_res = N, leak (1 = the thesis'
    update); in_scale, out_scale. Then the accumulators: bounds (W, 4), ni, nj (the
    coverage grid), targets (W, P, 2).

    Outputs (filled in place): pose (B, 3) final, explored (B, ni * nj), min_d (B, P),
    first_contact (B,) (step, -1 none), n_contacts, steps_run (steps executed; fewer than
    T when terminate ends the episode at the first contact, thesis §3.3.4), traj
    (B, T + 1, 3) poses when record.
    n_threads: the threads the call runs on (numba.get_num_threads()); it sizes the slots
    (SLOTS_PER_THREAD) and changes no number.
    """
    n_in = irg[0].shape[0]
    mode, cover_r = mc[K.MC_COMMAND_MODE], mc[K.MC_COVER_R]
    n_groups = (pose.shape[0] + LANES - 1) // LANES
    per_slot = LANES * max(1, -(-n_groups // (SLOTS_PER_THREAD * n_threads)))
    n_slots = (pose.shape[0] + per_slot - 1) // per_slot
    for slot in prange(n_slots):
        e_next = slot * per_slot
        e_end = min(e_next + per_slot, pose.shape[0])
        lp = np.zeros((LANES, 3))
        clear = np.zeros(LANES)
        enc = np.zeros((LANES, 2))
        exe = np.zeros((LANES, 2))
        prox = np.zeros((LANES, n_in))
        dist = np.zeros((LANES, n_in))
        ep = np.full(LANES, WANTS, dtype=np.int64)  # episode in each lane (-1: idle, the slot is done)
        tl = np.zeros(LANES, dtype=np.int64)  # steps that episode has run
        S = np.zeros((n_in + n_res) * LANES)  # [u, x], lane-major (esn_lanes)
        R = np.zeros(2 * LANES)
        Y = np.zeros((2, LANES))
        P = np.zeros(n_res * LANES)
        u = np.zeros(n_in)
        hbuf = np.zeros(max(hidden, 1))
        while True:
            live = 0
            for lane in range(LANES):
                if ep[lane] == WANTS:
                    e_next = start_lane(
                        lane, e_next, e_end, n_steps, world_of, start, zi, geo, mc, irg, lp, clear, enc, exe, prox,
                        dist, S, n_res, ep, tl, bounds, ni, nj, explored, targets, min_d, first_contact, n_contacts,
                        cover_r, steps_run, pose, traj, record,
                    )  # fmt: skip
                live += ep[lane] >= 0
            if live == 0:
                break
            for lane in range(LANES):
                for k in range(n_in):
                    S[k * LANES + lane] = prox[lane, k] * in_scale
            controller_outputs(
                fam, ep, gen_of, ffw, hidden, res_of, ptr, idx, val, ro, readout_inputs, n_res, leak, S, u, hbuf,
                P, R, Y,
            )  # fmt: skip
            for lane in range(LANES):
                b = ep[lane]
                if b < 0:
                    continue
                w = world_of[b]
                t = tl[lane]
                cmd_l, cmd_r = K.quantise(out_scale * Y[0, lane], mode), K.quantise(out_scale * Y[1, lane], mode)
                contact = K.step(
                    lane, w, cmd_l, cmd_r, t * mc[K.MC_DT], zw[b, _row(zw, t)], zk[b, _row(zk, t)], geo, mc, dp[b],
                    lp, clear, enc, exe,
                )  # fmt: skip
                K.sense(lane, w, lp, geo, mc, irg, zi[b, _row(zi, t + 1)], prox, dist)
                accumulate(
                    b, w, t + 1, lp[lane, 0], lp[lane, 1], contact, bounds, ni, nj, explored, targets, min_d,
                    first_contact, n_contacts, cover_r,
                )  # fmt: skip
                if record:
                    traj[b, t + 1, :] = lp[lane, :]
                tl[lane] = t + 1
                if (contact and terminate) or t + 1 == n_steps:
                    steps_run[b] = t + 1
                    pose[b, :] = lp[lane, :]
                    ep[lane] = WANTS  # refilled before the next step
