"""Episode runner: G genomes x K epochs x T steps -> fitness (G,), one numba loop.

Episode e = g * K + k runs genome g in epoch k: world world_index[g, k] (or [k]), start
pose starts[g, k] (or [k], or the world's start), noise from seeds[g, k]: with the
'exact' source its numbers are those of Simulator(world, seed=seeds[g, k]) (noise.py).
The fitness of a genome is the mean of its K epochs (thesis §5.2.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from khepera_common.model import KheperaModel, NoiseModel
from khepera_common.profiles import Profile, get_profile, resolve_engine_args
from . import episodes as E
from .engine import BatchEngine, as_worldset, check_start_clear, make_noise
from .fitness import Coverage, EpisodeStats, requirements
from .params import disturbance_params, ir_geometry, model_constants
from .worldset import DEFAULT_CELL_M

NOISE_BYTES_PER_CHUNK = 48 * 2**20  # pre-drawn noise kept in memory at once


@dataclass
class EpisodeResult:
    fitness: np.ndarray  # (G,) mean over the K epochs
    per_epoch: np.ndarray  # (G, K)
    stats: EpisodeStats  # E = G * K rows, row g * K + k


def _per_episode(value, n_genomes, n_epochs, tail, name, dtype=float):
    """Broadcast (K, *tail) or (G, K, *tail) to (G * K, *tail); ValueError naming sizes."""
    a = np.asarray(value, dtype=dtype)
    if a.shape == (n_epochs,) + tail:
        a = np.broadcast_to(a, (n_genomes,) + a.shape)
    if a.shape != (n_genomes, n_epochs) + tail:
        raise ValueError(
            f"{name} must have shape {(n_epochs,) + tail} or {(n_genomes, n_epochs) + tail} "
            f"for {n_genomes} genomes x {n_epochs} epochs, got {np.shape(value)}"
        )
    return np.array(a.reshape((n_genomes * n_epochs,) + tail), dtype=dtype)  # writeable copy: one kernel type


def _setup(worlds, genomes_n, epochs, world_index, starts, seed, seeds, model, cell_m):
    ws = as_worldset(worlds, cell_m, model)
    n_ep = genomes_n * epochs
    wi = (
        np.zeros(n_ep, dtype=np.int64)
        if world_index is None
        else _per_episode(world_index, genomes_n, epochs, (), "world_index", np.int64)
    )
    world_of = ws.check_index(wi, n_ep)
    start = ws.starts[world_of] if starts is None else _per_episode(starts, genomes_n, epochs, (3,), "starts")
    if not np.isfinite(start).all():
        raise ValueError("start poses must be finite")
    check_start_clear(ws, world_of, np.ascontiguousarray(start), model.body_radius_m)
    if seeds is None:
        seeds = np.random.default_rng(seed).integers(0, 2**63 - 1, size=(genomes_n, epochs))
    seeds = _per_episode(seeds, genomes_n, epochs, (), "seeds", np.int64)
    return ws, world_of, np.ascontiguousarray(start), seeds


def _episode_settings(
    profile, model, noise, control_period_s, substeps, command_mode, coverage, fitness, epochs, steps
):
    """The engine settings of an episode run (the profile, any explicit argument winning),
    the coverage radius and the fitness, with epochs and steps checked: one place for
    run_episodes and the NEAT runner (neat_net.run_neat_episodes)."""
    args = resolve_engine_args(profile, model, noise, control_period_s, substeps, command_mode)
    model = args["model"]
    if not (
        isinstance(epochs, (int, np.integer)) and epochs >= 1 and isinstance(steps, (int, np.integer)) and steps >= 0
    ):
        raise ValueError(f"epochs must be >= 1 and steps >= 0 integers, got {epochs!r}, {steps!r}")
    return (
        model,
        args["noise"],
        args["control_period_s"],
        args["substeps"],
        args["command_mode"],
        coverage_radius(profile, coverage, model),
        Coverage() if fitness is None else fitness,
    )


class ChunkArgs(NamedTuple):
    """What every family's fused loop takes for one chunk of episodes (rows sl of E), in
    the kernels' argument order around the family's own arrays."""

    world_of: np.ndarray  # (n,) world of each episode
    start: np.ndarray  # (n, 3) start poses
    steps: int
    zw: np.ndarray  # pre-drawn wheel, kick and IR normals (noise.py)
    zk: np.ndarray
    zi: np.ndarray
    terminate: bool  # end an episode at its first contact
    geo: tuple  # WorldSet.kernel_args()
    mc: np.ndarray  # model constants (params.model_constants)
    irg: tuple  # IR geometry (params.ir_geometry)
    dp: np.ndarray  # disturbance parameters of these episodes
    gen_of: np.ndarray  # (n,) genome of each episode


def run_family(
    kernel_call,
    n_genomes: int,
    worlds,
    epochs: int,
    steps: int,
    fitness,
    *,
    world_index,
    starts,
    seed: int,
    seeds,
    terminate_on_contact: bool,
    model,
    noise,
    disturbance,
    speed_limit_units: float,
    control_period_s,
    substeps,
    noise_source: str,
    cell_m: float,
    chunk_robots,
    command_mode,
    coverage,
    profile,
) -> EpisodeResult:
    """The episode runner of every controller family: settings, episode layout, seeds,
    chunks, noise and statistics are one code; `kernel_call(chunk: ChunkArgs, tail)` runs
    the family's fused loop on one chunk, with `tail` = (bounds, ni, nj, targets,
    final_pose, explored, min_distance_m, first_contact_step, n_contacts, steps_run,
    trajectory, record), the accumulators it writes (views of the chunk's rows)."""
    model, noise, control_period_s, substeps, command_mode, cover_r, fitness = _episode_settings(
        profile, model, noise, control_period_s, substeps, command_mode, coverage, fitness, epochs, steps
    )
    ws, world_of, start, seeds = _setup(worlds, n_genomes, epochs, world_index, starts, seed, seeds, model, cell_m)
    n_ep = len(world_of)
    cells, targets, record = requirements(fitness, len(ws))
    mc = model_constants(model, noise, speed_limit_units, control_period_s, substeps, command_mode, cover_r)
    dp = disturbance_params(disturbance, n_ep, control_period_s)
    stats = _empty_stats(n_ep, cells, targets.shape[1], steps if record else None, world_of)
    gen_of = np.repeat(np.arange(n_genomes, dtype=np.int64), epochs)
    chunk = chunk_robots or max(E.LANES, NOISE_BYTES_PER_CHUNK // (8 * 14 * (steps + 1)) // E.LANES * E.LANES)
    parts = [
        stats.final_pose,
        stats.explored,
        stats.min_distance_m,
        stats.first_contact_step,
        stats.n_contacts,
        stats.steps_run,
    ]
    geo, irg = ws.kernel_args(), ir_geometry(model)
    for c, lo in enumerate(range(0, n_ep, chunk)):
        sl = slice(lo, min(lo + chunk, n_ep))
        src_seed = np.random.SeedSequence([seed, c]).generate_state(1)[0]
        src = make_noise(noise_source, sl.stop - sl.start, src_seed, seeds[sl], noise, dp[sl])
        zw, zk, zi = src.take_wheel(steps), src.take_kick(steps), src.take_ir(steps + 1)
        traj = np.ascontiguousarray(stats.trajectory[sl]) if record else np.zeros((1, 1, 3))
        views = [np.ascontiguousarray(p[sl]) for p in parts]
        args = ChunkArgs(
            world_of[sl], start[sl], steps, zw, zk, zi, bool(terminate_on_contact), geo, mc, irg,
            np.ascontiguousarray(dp[sl]), gen_of[sl],
        )  # fmt: skip
        kernel_call(args, (ws.bounds, cells[0], cells[1], targets, *views, traj, record))
        for p, v in zip(parts, views):
            p[sl] = v
        if record:
            stats.trajectory[sl] = traj
    per = np.asarray(fitness(stats), dtype=float).reshape(n_genomes, epochs)
    return EpisodeResult(per.mean(axis=1), per, stats)


def run_episodes(
    worlds,
    controller,
    genomes,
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
    res_of=None,
    cell_m: float = DEFAULT_CELL_M,
    chunk_robots: int | None = None,
    command_mode: str | None = None,
    coverage: str | None = None,
    profile: Profile | str | None = None,
) -> EpisodeResult:
    """Evaluate genomes (G, controller.n_weights) over `epochs` episodes of `steps` steps.

    controller: FFNN or ESN (controllers.py); fitness: a callable on EpisodeStats
    (fitness.py; default Coverage((20, 20)), thesis §3.3.4); terminate_on_contact: end an
    episode at its first contact (thesis §3.3.4). disturbance: None, one Disturbance, or
    G * K of them (row g * K + k). noise_source 'fast' trades the simulator's numbers for
    speed (noise.FastNoise, seeded per chunk of robots from `seed`).
    profile (khepera_common.profiles; default khepera_ii) supplies model, noise,
    control_period_s, substeps, command_mode (how the controller's outputs become the
    commands the robot runs) and coverage ("centre" | "footprint"); any of them given
    explicitly wins.
    """
    kargs = controller.kernel_args(genomes, res_of)
    n_gen = len(kargs["ffw"]) if kargs["fam"] == E.FAM_FFNN else len(kargs["ro"])
    family = tuple(
        kargs[k] for k in ("ffw", "hidden", "res_of", "ptr", "idx", "val", "ro", "readout_inputs", "n_res", "leak",
                           "in_scale", "out_scale")
    )  # fmt: skip

    def call(a: ChunkArgs, tail):
        E.run_episodes(*a[:11], kargs["fam"], a.gen_of, *family, *tail, numba.get_num_threads())

    return run_family(
        call, n_gen, worlds, epochs, steps, fitness, world_index=world_index, starts=starts, seed=seed,
        seeds=seeds, terminate_on_contact=terminate_on_contact, model=model, noise=noise, disturbance=disturbance,
        speed_limit_units=speed_limit_units, control_period_s=control_period_s, substeps=substeps,
        noise_source=noise_source, cell_m=cell_m, chunk_robots=chunk_robots, command_mode=command_mode,
        coverage=coverage, profile=profile,
    )  # fmt: skip


def coverage_radius(profile, coverage, model) -> float:
    """Radius of the disc whose cells count as explored: 0 (the centre's cell) or the
    body radius (footprint), from `coverage` if given, else the profile's."""
    mode = get_profile(profile).coverage if coverage is None else coverage
    if mode not in ("centre", "footprint"):
        raise ValueError(f"coverage must be 'centre' or 'footprint', got {mode!r}")
    return model.body_radius_m if mode == "footprint" else 0.0


def _empty_stats(n_ep, cells, n_targets, record_steps, world_of):
    return EpisodeStats(
        grid_cells=cells,
        explored=np.zeros((n_ep, cells[0] * cells[1]), dtype=np.uint8),
        min_distance_m=np.full((n_ep, n_targets), np.inf),
        first_contact_step=np.full(n_ep, -1, dtype=np.int64),
        n_contacts=np.zeros(n_ep, dtype=np.int64),
        steps_run=np.zeros(n_ep, dtype=np.int64),
        final_pose=np.zeros((n_ep, 3)),
        world_index=world_of,
        trajectory=None if record_steps is None else np.zeros((n_ep, record_steps + 1, 3)),
    )


def rollout(
    engine: BatchEngine,
    policy,
    steps: int,
    fitness=None,
    coverage: str | None = None,
    profile: Profile | str | None = None,
):
    """Step `engine` (already reset) for `steps` steps with a Python policy (reset(),
    step(proximity (B, 8)) -> commands (B, 2)): the path for controllers that have no
    kernel (e.g. NEAT nets). Returns (fitness values (B,), EpisodeStats), the same
    statistics as run_episodes gathers (coverage / profile: as run_episodes)."""
    fitness = Coverage() if fitness is None else fitness
    ws, B = engine.worlds, engine.n_robots
    cells, targets, record = requirements(fitness, len(ws))
    stats = _empty_stats(B, cells, targets.shape[1], steps if record else None, engine.world_of)
    args = (
        ws.bounds,
        cells[0],
        cells[1],
        stats.explored,
        targets,
        stats.min_distance_m,
        stats.first_contact_step,
        stats.n_contacts,
        stats.steps_run,
        coverage_radius(engine.profile if profile is None else profile, coverage, engine.model),
    )
    policy.reset()
    E.accumulate_all(0, engine.world_of, engine.active.copy(), engine.pose, engine.contact, *args)
    if record:
        stats.trajectory[:, 0] = engine.pose
    for t in range(1, steps + 1):
        active = engine.active.copy()
        engine.step(policy.step(engine.proximity))
        E.accumulate_all(t, engine.world_of, active, engine.pose, engine.contact, *args)
        if record:
            stats.trajectory[:, t] = engine.pose
    stats.final_pose[:] = engine.pose
    return np.asarray(fitness(stats), dtype=float), stats
