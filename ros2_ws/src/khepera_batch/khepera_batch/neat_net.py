"""NEAT networks inside the batch engine: neat-python genomes compiled to flat arrays and
a fused episode loop that steps them with the robots (thesis ch. 5: NEAT gets the ESNs'
evaluation budget; one Python RecurrentNetwork costs ~7 us a step before any physics).

Semantics are those of neat-python's `neat.nn.RecurrentNetwork` (its `create` builds the
node list we compile, so the same connections are dropped and kept): two value buffers;
at every step the inputs are written into both, then every evaluated node gets
act(bias + response * sum_i w_i v_prev[i]) from the previous step's values, in
`node_evals` order; nodes without incoming links (outputs included) stay 0. The
activation is neat-python's tanh, tanh(clamp(2.5 z, -60, 60)) (the only one compiled;
`compile_nets` refuses others) and the aggregation is the sum.

    nets = compile_nets(genomes, config)           # genomes: neat-python genomes
    res = run_neat_episodes(worlds, nets, epochs=K, steps=T, fitness=..., seed=...)
Inputs are proximity * in_scale, commands quantise(out_scale * y) as for the other
families (controllers.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from khepera_common.model import KheperaModel, NoiseModel
from khepera_common.profiles import Profile
from . import episodes as E
from . import kernels as K
from .controllers import IN_SCALE, N_INPUTS, OUT_SCALE
from .runner import ChunkArgs, EpisodeResult, run_family
from .worldset import DEFAULT_CELL_M

NEAT_TANH_GAIN = 2.5  # neat.activations.tanh_activation: tanh(2.5 z), z clamped to +-60/2.5


@dataclass(frozen=True)
class NeatNets:
    """G compiled networks. Per net g: value slots [slot_ptr[g], slot_ptr[g+1]) (its 8 input
    slots first), output slots out_slot[g] (2, absolute); evaluated nodes
    [eval_ptr[g], eval_ptr[g+1]) with slot, bias, response and links
    [link_ptr[e], link_ptr[e+1]) of (absolute source slot, weight)."""

    slot_ptr: np.ndarray
    in_slot: np.ndarray  # (G, 8) absolute
    out_slot: np.ndarray  # (G, 2) absolute
    eval_ptr: np.ndarray
    eval_slot: np.ndarray
    eval_bias: np.ndarray
    eval_resp: np.ndarray
    link_ptr: np.ndarray
    link_src: np.ndarray
    link_w: np.ndarray
    in_scale: float = IN_SCALE
    out_scale: float = OUT_SCALE

    def __len__(self):
        return len(self.slot_ptr) - 1

    @property
    def max_slots(self) -> int:
        return int(np.diff(self.slot_ptr).max()) if len(self) else 0

    def n_hidden(self) -> np.ndarray:
        """Evaluated nodes that are neither inputs nor outputs, per net."""
        out = np.zeros(len(self), dtype=np.int64)
        for g in range(len(self)):
            ev = set(self.eval_slot[self.eval_ptr[g] : self.eval_ptr[g + 1]].tolist())
            out[g] = len(ev - set(self.out_slot[g].tolist()))
        return out


def compile_nets(genomes, config, in_scale: float = IN_SCALE, out_scale: float = OUT_SCALE) -> NeatNets:
    """Compile neat-python genomes (DefaultGenome, recurrent) with `config` (neat.Config)."""
    from neat.activations import tanh_activation
    from neat.aggregations import sum_aggregation
    from neat.nn import RecurrentNetwork

    gc = config.genome_config
    if len(gc.input_keys) != N_INPUTS or len(gc.output_keys) != 2:
        raise ValueError(
            f"NEAT nets need {N_INPUTS} inputs and 2 outputs, config has "
            f"{len(gc.input_keys)} and {len(gc.output_keys)}"
        )
    slot_ptr, in_slot, out_slot = [0], [], []
    eval_ptr, eval_slot, eval_bias, eval_resp = [0], [], [], []
    link_ptr, link_src, link_w = [0], [], []
    for genome in genomes:
        net = RecurrentNetwork.create(genome, config)
        base = slot_ptr[-1]
        slots = {}
        for k in list(net.input_nodes) + list(net.output_nodes) + list(net.values[0]):
            if k not in slots:
                slots[k] = base + len(slots)
        in_slot.append([slots[k] for k in net.input_nodes])
        out_slot.append([slots[k] for k in net.output_nodes])
        for node, act, agg, bias, resp, links in net.node_evals:
            if act is not tanh_activation or agg is not sum_aggregation:
                raise ValueError(
                    f"NEAT genome {genome.key}: node {node} uses an activation or aggregation the "
                    f"kernel does not compile (only tanh and sum)"
                )
            eval_slot.append(slots[node])
            eval_bias.append(bias)
            eval_resp.append(resp)
            for i, w in links:
                link_src.append(slots[i])
                link_w.append(w)
            link_ptr.append(len(link_src))
        eval_ptr.append(len(eval_slot))
        slot_ptr.append(base + len(slots))
    i64 = lambda a: np.ascontiguousarray(np.array(a, dtype=np.int64))  # noqa: E731
    f64 = lambda a: np.ascontiguousarray(np.array(a, dtype=float))  # noqa: E731
    return NeatNets(
        i64(slot_ptr),
        i64(in_slot).reshape(-1, N_INPUTS),
        i64(out_slot).reshape(-1, 2),
        i64(eval_ptr),
        i64(eval_slot),
        f64(eval_bias),
        f64(eval_resp),
        i64(link_ptr),
        i64(link_src),
        f64(link_w),
        float(in_scale),
        float(out_scale),
    )


def nets_args(n: NeatNets) -> tuple:
    return (
        n.slot_ptr,
        n.in_slot,
        n.out_slot,
        n.eval_ptr,
        n.eval_slot,
        n.eval_bias,
        n.eval_resp,
        n.link_ptr,
        n.link_src,
        n.link_w,
    )


@njit(**K.HOT)
def neat_tanh(z):
    z = 2.5 * z
    if z < -60.0:
        z = -60.0
    elif z > 60.0:
        z = 60.0
    return math.tanh(z)


@njit(**K.HOT)
def net_step(
    g, u, cur, nxt, slot_ptr, in_slot, out_slot, eval_ptr, eval_slot, eval_bias, eval_resp, link_ptr, link_src, link_w
):
    """One RecurrentNetwork.activate of net g: cur holds the previous values (global slot
    numbering minus slot_ptr[g]), nxt receives the new ones; returns the 2 outputs."""
    base = slot_ptr[g]
    for k in range(in_slot.shape[1]):
        cur[in_slot[g, k] - base] = u[k]
        nxt[in_slot[g, k] - base] = u[k]
    for e in range(eval_ptr[g], eval_ptr[g + 1]):
        s = 0.0
        for p in range(link_ptr[e], link_ptr[e + 1]):
            s += cur[link_src[p] - base] * link_w[p]
        nxt[eval_slot[e] - base] = neat_tanh(eval_bias[e] + eval_resp[e] * s)
    return nxt[out_slot[g, 0] - base], nxt[out_slot[g, 1] - base]


@njit(cache=True)
def run_nets(g, U, slot_ptr, in_slot, out_slot, eval_ptr, eval_slot, eval_bias, eval_resp, link_ptr, link_src, link_w):
    """(T, 2) outputs of net g on inputs U (T, 8) from a zero state (for the tests)."""
    n = slot_ptr[g + 1] - slot_ptr[g]
    a = np.zeros(n)
    b = np.zeros(n)
    Y = np.zeros((U.shape[0], 2))
    for t in range(U.shape[0]):
        # RecurrentNetwork's two value buffers, swapped each step: reads one, writes the other
        Y[t, 0], Y[t, 1] = net_step(
            g,
            U[t],
            a,
            b,
            slot_ptr,
            in_slot,
            out_slot,
            eval_ptr,
            eval_slot,
            eval_bias,
            eval_resp,
            link_ptr,
            link_src,
            link_w,
        )
        a, b = b, a
    return Y


@njit(cache=True, parallel=True)
def neat_episodes(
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
    gen_of,
    max_slots,
    slot_ptr,
    in_slot,
    out_slot,
    eval_ptr,
    eval_slot,
    eval_bias,
    eval_resp,
    link_ptr,
    link_src,
    link_w,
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
):
    """episodes.run_episodes with robot b driven by NEAT net gen_of[b] (one robot per
    iteration: the nets differ in shape, nothing to vectorise across robots)."""
    n_in = irg[0].shape[0]
    mode, cover_r = mc[K.MC_COMMAND_MODE], mc[K.MC_COVER_R]
    for b in prange(pose.shape[0]):
        lp = np.zeros((1, 3))
        clear = np.zeros(1)
        enc = np.zeros((1, 2))
        exe = np.zeros((1, 2))
        prox = np.zeros((1, n_in))
        dist = np.zeros((1, n_in))
        u = np.zeros(n_in)
        va = np.zeros(max_slots)
        vb = np.zeros(max_slots)
        g = gen_of[b]
        w = world_of[b]
        lp[0, :] = start[b, :]
        clear[0] = K.clearance(lp[0, 0], lp[0, 1], w, geo, mc[K.MC_RADIUS])
        K.sense(0, w, lp, geo, mc, irg, zi[b, 0], prox, dist)
        E.accumulate(
            b,
            w,
            0,
            lp[0, 0],
            lp[0, 1],
            False,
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
        if record:
            traj[b, 0, :] = lp[0, :]
        done = 0
        for t in range(n_steps):
            for k in range(n_in):
                u[k] = prox[0, k] * in_scale
            # RecurrentNetwork's two value buffers, swapped each step: reads one, writes the other
            y0, y1 = net_step(
                g,
                u,
                va,
                vb,
                slot_ptr,
                in_slot,
                out_slot,
                eval_ptr,
                eval_slot,
                eval_bias,
                eval_resp,
                link_ptr,
                link_src,
                link_w,
            )
            va, vb = vb, va
            cmd_l, cmd_r = K.quantise(out_scale * y0, mode), K.quantise(out_scale * y1, mode)
            contact = K.step(
                0,
                w,
                cmd_l,
                cmd_r,
                t * mc[K.MC_DT],
                zw[b, E._row(zw, t)],
                zk[b, E._row(zk, t)],
                geo,
                mc,
                dp[b],
                lp,
                clear,
                enc,
                exe,
            )
            K.sense(0, w, lp, geo, mc, irg, zi[b, E._row(zi, t + 1)], prox, dist)
            E.accumulate(
                b,
                w,
                t + 1,
                lp[0, 0],
                lp[0, 1],
                contact,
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
            if record:
                traj[b, t + 1, :] = lp[0, :]
            done = t + 1
            if contact and terminate:
                break
        steps_run[b] = done
        pose[b, :] = lp[0, :]


def run_neat_episodes(
    worlds,
    nets: NeatNets,
    epochs: int = 1,
    steps: int = 1000,
    fitness=None,
    *,
    world_index=None,
    starts=None,
    seed: int = 0,
    seeds=None,
    terminate_on_contact: bool = True,
    model: KheperaModel | None = None,
    noise: NoiseModel | None = None,
    disturbance=None,
    speed_limit_units: float = 127,
    control_period_s: float | None = None,
    substeps: int | None = None,
    noise_source: str = "exact",
    cell_m: float = DEFAULT_CELL_M,
    command_mode: str | None = None,
    coverage: str | None = None,
    profile: Profile | str | None = None,
) -> EpisodeResult:
    """runner.run_episodes for compiled NEAT nets: the same arguments, episode layout,
    seeds, noise and statistics (episode e = g * K + k), through runner.run_family."""
    net_args = (max(nets.max_slots, 1), *nets_args(nets), nets.in_scale, nets.out_scale)

    def call(a: ChunkArgs, tail):
        neat_episodes(*a, *net_args, *tail)

    return run_family(
        call, len(nets), worlds, epochs, steps, fitness, world_index=world_index, starts=starts, seed=seed,
        seeds=seeds, terminate_on_contact=terminate_on_contact, model=model, noise=noise, disturbance=disturbance,
        speed_limit_units=speed_limit_units, control_period_s=control_period_s, substeps=substeps,
        noise_source=noise_source, cell_m=cell_m, chunk_robots=None, command_mode=command_mode,
        coverage=coverage, profile=profile,
    )  # fmt: skip
