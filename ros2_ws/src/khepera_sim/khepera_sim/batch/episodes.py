"""Parallel loops over robots (numba prange): reset, one step, and whole episodes with
the controllers and the fitness accumulators in the same loop.

The step order is the simulator's (simulator.py docstring): command -> noise and
disturbances -> integrate -> contact flag -> kicks -> IR on the new pose. Noise comes in
pre-drawn blocks (noise.py): zw (B, T, 2) wheel, zk (B, T, 3) kicks, zi (B, T + 1, 8) IR,
row 0 of zi being the sensing at reset.

Controllers (controllers.py) in the kernel, family code `fam`:
  FAM_FFNN: thesis §3.3.3, weights ffw (G, n_weights), `hidden` hidden tanh units;
  FAM_ESN:  reservoir r = res_of[g]: x <- tanh(W_in[r] u + W[r] x), W in CSR
            (ptr (R, N + 1) absolute, idx, val), readout y = tanh(ro[g] . [x, (u), 1]).
Inputs u = proximity * in_scale, command = rint(out_scale * y) (thesis §3.3.4).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import kernels as K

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
def step_all(world_of, cmd, time_s, zw, zk, zi, active, geo, mc, irg, dp,
             pose, clear, enc, exe, contact, prox, dist):
    """One step of every active robot with commands cmd (B, 2) in speed units."""
    for b in prange(pose.shape[0]):
        if not active[b]:
            contact[b] = False
            continue
        w = world_of[b]
        contact[b] = K.step(b, w, cmd[b, 0], cmd[b, 1], time_s, zw[b], zk[b], geo, mc, dp, pose, clear, enc, exe)
        K.sense(b, w, pose, geo, mc, irg, zi[b], prox, dist)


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
def accumulate(b, w, t, x, y, contact, bounds, ni, nj, explored, targets, min_d, first_contact, n_contacts):
    """Trajectory statistics of robot b after step t (1-based; t = 0 at reset: only the
    explored cell): explored cells, min distance (m) to each target of world w (steps
    1..T, thesis §5.3.2), first contact step (-1: none) and contact count."""
    if ni > 0:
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
def accumulate_all(t, world_of, active_before, pose, contact, bounds, ni, nj, explored, targets, min_d,
                   first_contact, n_contacts, steps_run):
    """accumulate() for every robot that was active during step t."""
    for b in prange(pose.shape[0]):
        if active_before[b]:
            accumulate(b, world_of[b], t, pose[b, 0], pose[b, 1], contact[b], bounds, ni, nj,
                       explored, targets, min_d, first_contact, n_contacts)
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


@njit(**K.HOT)
def tanh(x):
    """tanh as 1 - 2 / (exp(2x) + 1): within 4e-16 of np.tanh everywhere (absolute; tested),
    ~4x faster than libm's tanh, which dominated the ESN step (doc/batch_engine.md)."""
    return 1.0 - 2.0 / (math.exp(2.0 * x) + 1.0)


@njit(**K.HOT)
def esn_forward(r, ro, win_t, ptr, idx, val, readout_inputs, u, x, pre):
    """One ESN step: x <- tanh(W_in u + W x) (thesis §2.3.4), then the two tanh outputs of
    the readout ro (2, N [+ K] + 1): weights on x, on u if readout_inputs, then bias.
    win_t (R, K, N) is W_in transposed (so that W_in u vectorises), W in CSR."""
    n, n_in = x.shape[0], u.shape[0]
    for i in range(n):
        pre[i] = 0.0
    for k in range(n_in):
        uk = u[k]
        for i in range(n):
            pre[i] += win_t[r, k, i] * uk
    for i in range(n):
        s = pre[i]
        for p in range(ptr[r, i], ptr[r, i + 1]):
            s += val[p] * x[idx[p]]
        pre[i] = s
    y0 = 0.0
    y1 = 0.0
    for i in range(n):
        xi = tanh(pre[i])
        x[i] = xi
        y0 += ro[0, i] * xi
        y1 += ro[1, i] * xi
    m = n
    if readout_inputs:
        for k in range(n_in):
            y0 += ro[0, n + k] * u[k]
            y1 += ro[1, n + k] * u[k]
        m = n + n_in
    return tanh(y0 + ro[0, m]), tanh(y1 + ro[1, m])


@njit(**K.HOT)
def _row(z, t):
    """Row t of a noise block, or row 0 of a 1-row dummy block (noise that is off)."""
    return t if z.shape[1] > 1 else 0


@njit(cache=True, parallel=True)
def run_episodes(world_of, start, n_steps, zw, zk, zi, terminate, geo, mc, irg, dp,
                 fam, gen_of, ffw, hidden, res_of, win, ptr, idx, val, ro, readout_inputs, n_res,
                 in_scale, out_scale, bounds, ni, nj, targets,
                 pose, explored, min_d, first_contact, n_contacts, steps_run, traj, record):
    """Whole episodes of T = n_steps steps, robot b driven by genome gen_of[b].

    Outputs (filled in place): pose (B, 3) final, explored (B, ni * nj), min_d (B, P),
    first_contact (B,) (step, -1 none), n_contacts, steps_run (steps executed; fewer than
    T when terminate ends the episode at the first contact, thesis §3.3.4), traj
    (B, T + 1, 3) poses when record.
    """
    n_in = irg[0].shape[0]
    for b in prange(pose.shape[0]):
        w, g = world_of[b], gen_of[b]
        prox = np.zeros((1, n_in))
        dist = np.zeros((1, n_in))
        one_pose = np.zeros((1, 3))
        clear = np.zeros(1)
        enc = np.zeros((1, 2))
        exe = np.zeros((1, 2))
        u = np.zeros(n_in)
        hbuf = np.zeros(max(hidden, 1))
        x = np.zeros(n_res)
        pre = np.zeros(n_res)
        one_pose[0, :] = start[b, :]
        clear[0] = K.clearance(one_pose[0, 0], one_pose[0, 1], w, geo, mc[K.MC_RADIUS])
        K.sense(0, w, one_pose, geo, mc, irg, zi[b, 0], prox, dist)
        accumulate(b, w, 0, one_pose[0, 0], one_pose[0, 1], False, bounds, ni, nj,
                   explored, targets, min_d, first_contact, n_contacts)
        if record:
            traj[b, 0, :] = one_pose[0, :]
        done = 0
        for t in range(n_steps):
            for k in range(n_in):
                u[k] = prox[0, k] * in_scale
            if fam == FAM_FFNN:
                y0, y1 = ffnn_forward(ffw[g], hidden, u, hbuf)
            else:
                y0, y1 = esn_forward(res_of[g], ro[g], win, ptr, idx, val, readout_inputs, u, x, pre)
            cmd_l, cmd_r = np.rint(out_scale * y0), np.rint(out_scale * y1)
            contact = K.step(0, w, cmd_l, cmd_r, t * mc[K.MC_DT], zw[b, _row(zw, t)], zk[b, _row(zk, t)],
                             geo, mc, dp[b:b + 1], one_pose, clear, enc, exe)
            K.sense(0, w, one_pose, geo, mc, irg, zi[b, _row(zi, t + 1)], prox, dist)
            accumulate(b, w, t + 1, one_pose[0, 0], one_pose[0, 1], contact, bounds, ni, nj,
                       explored, targets, min_d, first_contact, n_contacts)
            if record:
                traj[b, t + 1, :] = one_pose[0, :]
            done = t + 1
            if contact and terminate:
                break
        steps_run[b] = done
        pose[b, :] = one_pose[0, :]
