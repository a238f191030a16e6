"""The Tolman task of thesis ch. 5 on the batch engine: epochs, the two fitnesses, the
semantic test, and the evolution of ESN readouts by sep-CMA-ES.

One epoch = one comb with freshly drawn d, d' (khepera_common.tolman), the robot at the
closed end heading into the corridor, T = 200 steps (§5.3.2). An evaluation = K epochs;
the fitness is the mean over them of F_i = min_t ||x(t) - x*|| or
F_d = (min_t ||x(t) - z*|| + 1) min_t ||x(t) - x*|| (m, t = 1..T, minimised).
T, the comb's geometry, the contact rule and the success rule come from a comb setting
(khepera_common.tolman.CombSetting; `TolmanTask.with_comb`). Under the thesis setting a
collision does not end an epoch: the robot is held where it is (it "moves only if
possible", RSK, thesis A.1) and may turn away; its distances keep being taken. Under
contact 'end' the epoch ends at the first contact.
All candidates of one generation are evaluated on the same K combs (common random
numbers), drawn afresh every generation.
"""

from __future__ import annotations

import math
import pathlib
import random
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from khepera_batch import ESN, MinDistance, Reservoir, TolmanFd, WorldSet, run_episodes
from khepera_common.tolman import (
    COMB_PRESETS,
    CONTACT_RULES,
    DEFAULT_GEOMETRY,
    SUCCESS_RULES,
    THESIS_COMB,
    THESIS_STEPS,
    CombGeometry,
    CombSetting,
    comb_arrays,
    draw_combs,
)

STEPS = THESIS_STEPS  # T, §5.3.2
BUDGET_EPOCHS = 200_000  # per run, §5.3.2 (see README: the budget is in epochs)
# Motor commands: y in [-1, 1] -> rint(20 y) speed units, the thesis' integer commands in
# [-20, 20] (§3.3.4; ch. 5 gives none). 1.6 cm a step: the direct route to x* takes ~100
# of the T = 200 steps, while a memory-less "enter every branch" route needs ~240. At
# Table 5.6's 40-60 steps (twice this speed) that route would fit in T and a reactive
# controller could solve the comb (README, "The Tolman comb").
OUT_SCALE = 20.0
IN_SCALE = 1.0 / 1023.0  # the batch engine's default (raw reading / 1023)
SEMANTIC_MAZES = 100  # §5.3.2


@dataclass(frozen=True)
class TolmanTask:
    epochs: int = 16  # K
    steps: int = STEPS
    fitness: str = "fd"  # 'fd' or 'fi'
    out_scale: float = OUT_SCALE
    in_scale: float = IN_SCALE  # IR reading (0..1023) -> network input
    noise_source: str = "fast"  # the simulator's noise model, one stream per chunk
    profile: str = "khepera_ii"  # khepera_common.profiles
    geometry: CombGeometry = field(default=DEFAULT_GEOMETRY)
    contact: str = "hold"  # CombSetting.contact: 'hold' or 'end'
    success: str = "reach"  # CombSetting.success: 'reach' or 'first_branch'
    comb_name: str = THESIS_COMB.name

    def __post_init__(self):
        if self.fitness not in ("fd", "fi"):
            raise ValueError(f"fitness must be 'fd' or 'fi', got {self.fitness!r}")
        if self.epochs < 1 or self.steps < 1:
            raise ValueError(f"epochs and steps must be >= 1, got {self.epochs}, {self.steps}")
        if self.contact not in CONTACT_RULES or self.success not in SUCCESS_RULES:
            raise ValueError(
                f"contact must be one of {CONTACT_RULES} and success one of {SUCCESS_RULES}, "
                f"got {self.contact!r}, {self.success!r}"
            )

    def with_comb(self, comb: CombSetting) -> "TolmanTask":
        """This task on another comb setting (geometry, T, contact and success rules)."""
        return replace(
            self,
            geometry=comb.geometry,
            steps=comb.steps,
            contact=comb.contact,
            success=comb.success,
            comb_name=comb.name,
        )

    @property
    def comb(self) -> CombSetting:
        """The task's comb setting. A preset's name is kept only while the task matches the
        preset: TolmanTask(steps=300) is no longer the thesis' setting, it is 'custom'."""
        mine = CombSetting(self.comb_name, self.geometry, self.steps, self.contact, self.success)
        preset = COMB_PRESETS.get(self.comb_name)
        if preset is not None and mine != replace(preset, name=self.comb_name):
            return replace(mine, name="custom")
        return mine


def comb_arrays_light(combs):
    """(None, x* (W, 2), z* (W, 2), success radii (W,)) without building the worlds."""
    return (
        None,
        np.array([c.target for c in combs]),
        np.array([c.entry for c in combs]),
        np.array([c.success_radius_m for c in combs]),
    )


def evaluate(controller, genomes, combs, seed: int, task: TolmanTask, record: bool = False, runner=None):
    """Mean fitness (G,) of genomes over the K = len(combs) combs, every genome on every
    comb; returns the runner's EpisodeResult."""
    worlds, x, z, eps = comb_arrays(combs)
    ws = WorldSet(worlds)
    fit = MinDistance(x) if task.fitness == "fi" else TolmanFd(z, x)
    if record:
        fit = _Recording(fit)
    run = runner or run_episodes
    return run(
        ws,
        controller,
        genomes,
        epochs=len(combs),
        steps=task.steps,
        fitness=fit,
        world_index=np.arange(len(combs)),
        seed=int(seed),
        terminate_on_contact=task.contact == "end",
        noise_source=task.noise_source,
        profile=task.profile,
    )


class StepCounter:
    """A runner with run_episodes' signature that counts the robot-steps it simulates: a
    run's work, so its time per robot-step can be set beside the kernel's floor
    (bench/bench_floor.py)."""

    def __init__(self, runner=None):
        self.runner, self.steps = runner or run_episodes, 0

    def __call__(self, *args, **kwargs):
        res = self.runner(*args, **kwargs)
        self.steps += int(res.stats.steps_run.sum())
        return res


@dataclass(frozen=True)
class _Recording:
    inner: object
    record_trajectory: bool = True

    @property
    def targets(self):
        return self.inner.targets

    def __call__(self, stats):
        return self.inner(stats)


def semantic(controller, genomes, combs, seed: int, task: TolmanTask, runner=None, keep_trajectories=False) -> dict:
    """§5.3.2 semantic test: each genome on every comb once (T steps). Success (the task's
    rule): the robot gets within half a branch length of x* ('reach'), and, under
    'first_branch', branch 3 was the first it entered; steps to target = the first step it
    is within. Returns successes (G,), success matrix (G, M) and steps (G, M) (-1: never);
    with keep_trajectories also "trajectories" (G, M, T + 1, 3), held after a contact end."""
    semantic_task = replace(task, epochs=len(combs), fitness="fi")
    res = evaluate(controller, genomes, combs, seed, semantic_task, record=True, runner=runner)
    G, M = len(res.fitness), len(combs)
    traj = held_after_end(res.stats.trajectory, res.stats.steps_run).reshape(G, M, -1, 3)
    out = outcomes(traj, combs, task.success)
    if keep_trajectories:
        out["trajectories"] = traj
    return out


def held_after_end(traj, steps_run) -> np.ndarray:
    """Trajectories (E, T + 1, 3) with every pose after an episode's last step (it ended at
    a contact) set to that step's pose: the robot stays where the epoch ended."""
    traj = np.array(traj)
    t = np.arange(traj.shape[1])
    last = np.minimum(t[None, :], np.asarray(steps_run).reshape(-1, 1))
    return np.take_along_axis(traj, last[..., None], axis=1)


def outcomes(traj, combs, success_rule: str) -> dict:
    """Scores of trajectories traj (G, M, T + 1, 3), genome g on comb m, under a success
    rule (khepera_common.tolman.SUCCESS_RULES): successes (G,), success (G, M), steps (G, M)
    (first step within the radius of x*, -1: none), fi, fd (G, M), ends_inside (G,),
    first_branch (G, M) (first_branch's codes)."""
    _, x, z, eps = comb_arrays_light(combs)
    d = np.hypot(traj[..., 0] - x[None, :, None, 0], traj[..., 1] - x[None, :, None, 1])
    inside = d[:, :, 1:] <= eps[None, :, None]  # steps 1..T
    first = np.stack([first_branch(traj[g, :, :, :2], combs) for g in range(len(traj))])
    hit = inside.any(axis=2)
    if success_rule == "first_branch":
        target = np.array([c.geometry.target_branch for c in combs])
        hit &= first == target[None, :]
    steps = np.where(hit, inside.argmax(axis=2) + 1, -1)
    fi = d[:, :, 1:].min(axis=2)
    dz = np.hypot(traj[..., 1:, 0] - z[None, :, None, 0], traj[..., 1:, 1] - z[None, :, None, 1]).min(axis=2)
    return {
        "successes": hit.sum(axis=1),
        "success": hit,
        "steps": steps,
        "fi": fi,
        "fd": (dz + 1.0) * fi,
        "ends_inside": (inside[:, :, -1] & hit).sum(axis=1),
        "first_branch": first,
    }


OUT_THE_END = -1  # first_branch's code for leaving by the corridor's open end
# The keys of a first-branch breakdown (ch5_eval.branch_counts), in the tables' column order.
FIRST_BRANCH_KEYS = ("1", "2", "3", "4", "none", "out_the_end")


def first_branch(xy, combs) -> np.ndarray:
    """Which branch each trajectory xy (M, T + 1, 2) entered first (M,): 1..n, 0 if it
    entered none within T, OUT_THE_END if it left by the corridor's open end first.
    Entered = the robot's centre a body radius past the corridor's branch-side wall line
    (y < -r) within the branch's opening: the whole body inside. It tells a wrong count
    (branch 2 or 4) from never turning (0) or running on (5) in the semantic test."""
    from khepera_common.model import DEFAULT_MODEL

    r = DEFAULT_MODEL.body_radius_m
    xy = np.asarray(xy, dtype=float)
    left = np.array([c.branch_x() for c in combs])  # (M, n)
    width = np.array([c.geometry.branch_width_m for c in combs])[:, None, None]
    end = (left[:, -1] + width[:, 0, 0] + np.array([c.geometry.tail_m for c in combs]))[:, None]
    x, y = xy[..., 0][..., None], xy[..., 1][..., None]  # (M, T + 1, 1)
    inside = (y < -r) & (x >= left[:, None, :]) & (x <= left[:, None, :] + width)  # (M, T + 1, n)
    where = np.where(inside.any(axis=2), inside.argmax(axis=2) + 1, 0)
    where[(xy[..., 0] > end) & (xy[..., 1] >= -r)] = OUT_THE_END
    hit = where != 0
    t0 = hit.argmax(axis=1)
    return np.where(hit.any(axis=1), where[np.arange(len(where)), t0], 0)


def trajectory_fitness(xy, target, entry):
    """(F_i, F_d) of one trajectory xy (T + 1, 2) including the start, over steps 1..T."""
    p = np.asarray(xy, dtype=float)[1:, :2]
    di = np.hypot(*(p - np.asarray(target)).T).min()
    dz = np.hypot(*(p - np.asarray(entry)).T).min()
    return float(di), float((dz + 1.0) * di)


# --- sep-CMA-ES on ESN readouts -------------------------------------------------------
@dataclass(frozen=True)
class ESNSetting:
    n: int = 100
    density: float = 0.1  # rho, §5.3.2
    spectral_radius: float = 0.9  # damping alpha, §5.3.2
    popsize: int = 0  # 0: pycma's default 4 + floor(3 ln n)
    sigma0: float = 0.5
    budget_epochs: int = BUDGET_EPOCHS
    validation_mazes: int = SEMANTIC_MAZES
    feedforward: bool = False  # the memory-less control: readout on [u, 1] only
    racing: bool = False  # race each generation's K epochs (racing.py; beyond the thesis)
    race_first: int = 4  # epochs every candidate runs before it can be eliminated
    race_block: int = 4  # epochs added per round to the candidates still racing
    race_z: float = 2.0  # interval half-width, in standard errors
    leak: float = 1.0  # 1: the thesis' update; < 1 the leaky integrator (ours, results/ch5/memory)
    readout_inputs: bool = False  # True: readout on [x, u, 1], the IR readings beside the state (ours)


def make_sep_es(x0, sigma0, popsize, seed):
    """sep-CMA-ES (Ros & Hansen 2008) on pycma through khepera_learning.cmaes: diagonal
    covariance throughout, no restarts, runs the whole budget; popsize 0 -> pycma's
    default 4 + floor(3 ln n) (19 for N = 100's 202 weights)."""
    from khepera_learning.cmaes import make_es

    return make_es(x0, sigma0, int(popsize) if popsize else None, int(seed), diagonal=True)


def esn_controller(setting: ESNSetting, reservoir_seed: int, task: TolmanTask):
    if setting.feedforward:
        from khepera_batch import FFNN

        return FFNN(hidden=0, in_scale=task.in_scale, out_scale=task.out_scale)
    res = Reservoir.random(
        setting.n, density=setting.density, spectral_radius=setting.spectral_radius, seed=reservoir_seed
    )
    return ESN(
        res, in_scale=task.in_scale, out_scale=task.out_scale, leak=setting.leak, readout_inputs=setting.readout_inputs
    )


def run_seeds(seed: int) -> dict:
    """Independent streams of one run: reservoir, ES, training mazes, noise, validation
    and test mazes."""
    s = np.random.SeedSequence(int(seed)).spawn(6)
    names = ("reservoir", "es", "mazes", "noise", "validation", "test")
    return {k: int(v.generate_state(1, dtype=np.uint32)[0]) for k, v in zip(names, s)}


def evolve_esn(setting: ESNSetting, task: TolmanTask, seed: int, progress=None, runner=None) -> dict:
    """One run: sep-CMA-ES on the readout until `budget_epochs` epochs are spent.

    Every new best-so-far individual (by training fitness) is tested on the run's
    validation set of fresh mazes (§5.3.2); the run's champion is the tested individual
    with the most validation successes (ties: the later one), and is scored once more on
    a separate test set it was not chosen on. Returns JSON-able values and arrays."""
    sd = run_seeds(seed)
    runner = StepCounter(runner)
    ctrl = esn_controller(setting, sd["reservoir"], task)
    es = make_sep_es(np.zeros(ctrl.n_weights), setting.sigma0, setting.popsize, sd["es"])
    lam = es.popsize
    gens = max(1, setting.budget_epochs // (task.epochs * lam))
    maze_rng = np.random.default_rng(sd["mazes"])
    noise_rng = np.random.default_rng(sd["noise"])
    val = draw_combs(setting.validation_mazes, seed=sd["validation"], geometry=task.geometry)
    best_f, best_x = math.inf, None
    # history rows: epochs used so far, best-so-far f, generation median f
    tested = []  # (generation, epochs, f, successes, x)
    t0 = time.perf_counter()
    rows, used, g = [], 0, 0
    # Racing spends a variable number of epochs per generation: it runs generations until the
    # budget in epochs is spent (at least a generation's first stage must still fit).
    while (
        (g < gens)
        if not setting.racing
        else (g == 0 or used + lam * min(setting.race_first, task.epochs) <= setting.budget_epochs)
    ):
        X = np.asarray(es.ask())
        combs = draw_combs(task.epochs, rng=maze_rng, geometry=task.geometry)
        f, spent = _generation_fitness(ctrl, X, combs, noise_rng, task, setting, es, runner)
        used += spent
        es.tell(list(X), f)
        i = int(np.argmin(f))
        if f[i] < best_f:
            best_f, best_x = float(f[i]), X[i].copy()
            s = semantic(ctrl, best_x, val, int(noise_rng.integers(2**62)), task, runner=runner)
            tested.append((g, used, best_f, int(s["successes"][0]), best_x))
        rows.append((used, best_f, float(np.median(f))))
        g += 1
        if progress:
            progress(g, max(gens, g), best_f, time.perf_counter() - t0)
    history, gens = np.array(rows, dtype=float).reshape(-1, 3), g
    k = max(range(len(tested)), key=lambda j: (tested[j][3], j))
    champ = tested[k]
    test = draw_combs(SEMANTIC_MAZES, seed=sd["test"], geometry=task.geometry)
    st = semantic(ctrl, champ[4], test, int(noise_rng.integers(2**62)), task, runner=runner)
    steps = st["steps"][0]
    return {
        "best_fitness": best_f,
        "final_best_x": best_x,
        "champion_x": champ[4],
        "champion_fitness": champ[2],
        "champion_generation": champ[0],
        "champion_epochs": champ[1],
        "champion_validation_successes": champ[3],
        "test_successes": int(st["successes"][0]),
        "test_steps": steps,
        "history": history,
        "test_fitness": float(st[task.fitness][0].mean()),
        "test_ends_inside": int(st["ends_inside"][0]),
        "tested": np.array([(t[0], t[1], t[2], t[3]) for t in tested], dtype=float),
        "generations": gens,
        "popsize": lam,
        "n_weights": ctrl.n_weights,
        "reservoir_seed": sd["reservoir"],
        "robot_steps": runner.steps,  # training and tests
        "wall_s": time.perf_counter() - t0,
    }


def _generation_fitness(ctrl, X, combs, noise_rng, task, setting, es, runner):
    """(fitness (lambda,), epochs spent): every candidate on every comb, or raced."""
    if not setting.racing:
        f = evaluate(ctrl, X, combs, int(noise_rng.integers(2**62)), task, runner=runner).fitness
        return f, len(X) * len(combs)
    from .racing import race_generation

    mu = int(es.es.sp.weights.mu)  # pycma's parent number (lambda // 2)

    def block(idx, epochs):
        return evaluate(ctrl, X[idx], combs[epochs], int(noise_rng.integers(2**62)), task, runner=runner).per_epoch

    f, n = race_generation(block, len(X), len(combs), mu, setting.race_first, setting.race_block, setting.race_z)
    return f, int(n.sum())


def setting_dict(setting: ESNSetting, task: TolmanTask) -> dict:
    t = asdict(task)
    t["geometry"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in t["geometry"].items()}
    return {"esn": asdict(setting), "task": t}


# --- NEAT (thesis Table 5.4, neat-python) ------------------------------------------------
NEAT_CONFIG = pathlib.Path(__file__).resolve().parent / "config" / "neat_tolman.cfg"
NEAT_C = 10.0  # footnote 3: NEAT maximises C - F; F_d, F_i < 10 m here


@dataclass(frozen=True)
class NEATSetting:
    pop_size: int = 500  # Table 5.4
    crossover_prob: float = 0.15  # Table 5.4 (neat-python always crosses: see TolmanGenome)
    budget_epochs: int = BUDGET_EPOCHS
    validation_mazes: int = SEMANTIC_MAZES


def _genome_class(crossover_prob: float):
    import neat

    class TolmanGenome(neat.DefaultGenome):
        """neat-python crosses every child's two parents; Table 5.4 crosses over with
        probability 0.15. Otherwise the child is a copy of the fitter parent (a genome
        crossed with itself is its copy), mutated as usual."""

        def configure_crossover(self, genome1, genome2, config):
            if random.random() >= crossover_prob:
                fitter = genome1 if genome1.fitness > genome2.fitness else genome2
                genome1 = genome2 = fitter
            super().configure_crossover(genome1, genome2, config)

    TolmanGenome.__name__ = "DefaultGenome"  # neat.Config reads the section named after the class
    return TolmanGenome


def neat_config(setting: NEATSetting):
    import neat

    cfg = neat.Config(
        _genome_class(setting.crossover_prob),
        neat.DefaultReproduction,
        neat.DefaultSpeciesSet,
        neat.DefaultStagnation,
        str(NEAT_CONFIG),
    )
    cfg.pop_size = int(setting.pop_size)
    return cfg


def _neat_runner(ws, nets, genomes, **kw):
    from khepera_batch.neat_net import run_neat_episodes

    return run_neat_episodes(ws, nets, **kw)


def evolve_neat(setting: NEATSetting, task: TolmanTask, seed: int, progress=None) -> dict:
    """One NEAT run on the same budget (epochs) as the ESNs: budget / (K * pop) generations;
    fitness C - F; new best-so-far individuals tested as in evolve_esn."""
    import neat
    from khepera_batch.neat_net import NeatNets, compile_nets

    sd = run_seeds(seed)
    runner = StepCounter(_neat_runner)
    cfg = neat_config(setting)
    pop = neat.Population(cfg, seed=sd["es"])
    gens = max(1, setting.budget_epochs // (task.epochs * setting.pop_size))
    maze_rng = np.random.default_rng(sd["mazes"])
    noise_rng = np.random.default_rng(sd["noise"])
    val = draw_combs(setting.validation_mazes, seed=sd["validation"], geometry=task.geometry)
    state = {"best_f": math.inf, "gen": 0, "tested": [], "history": [], "best_nets": None}
    t0 = time.perf_counter()

    def eval_genomes(items, config):
        genomes = [g for _, g in items]
        nets = compile_nets(genomes, config, in_scale=task.in_scale, out_scale=task.out_scale)
        combs = draw_combs(task.epochs, rng=maze_rng, geometry=task.geometry)
        f = evaluate(nets, None, combs, int(noise_rng.integers(2**62)), task, runner=runner).fitness
        for g, v in zip(genomes, f):
            g.fitness = NEAT_C - float(v)
        i = int(np.argmin(f))
        g_no = state["gen"]
        if f[i] < state["best_f"]:
            state["best_f"] = float(f[i])
            one = compile_nets([genomes[i]], config, in_scale=task.in_scale, out_scale=task.out_scale)
            s = semantic(one, None, val, int(noise_rng.integers(2**62)), task, runner=runner)
            state["tested"].append(
                (
                    g_no,
                    (g_no + 1) * len(genomes) * task.epochs,
                    float(f[i]),
                    int(s["successes"][0]),
                    one,
                    int(one.n_hidden()[0]),
                )
            )
        state["history"].append(((g_no + 1) * len(genomes) * task.epochs, state["best_f"], float(np.median(f))))
        state["gen"] += 1
        if progress:
            progress(state["gen"], gens, state["best_f"], time.perf_counter() - t0)

    pop.run(eval_genomes, gens)
    tested = state["tested"]
    k = max(range(len(tested)), key=lambda j: (tested[j][3], j))
    champ = tested[k]
    test = draw_combs(SEMANTIC_MAZES, seed=sd["test"], geometry=task.geometry)
    st = semantic(champ[4], None, test, int(noise_rng.integers(2**62)), task, runner=runner)
    net: NeatNets = champ[4]
    out = {
        "best_fitness": state["best_f"],
        "champion_fitness": champ[2],
        "champion_generation": champ[0],
        "champion_epochs": champ[1],
        "champion_validation_successes": champ[3],
        "test_successes": int(st["successes"][0]),
        "test_steps": st["steps"][0],
        "test_fitness": float(st[task.fitness][0].mean()),
        "test_ends_inside": int(st["ends_inside"][0]),
        "history": np.array(state["history"]),
        "champion_hidden": champ[5],
        "tested": np.array([(t[0], t[1], t[2], t[3]) for t in tested], dtype=float),
        "generations": gens,
        "popsize": setting.pop_size,
        "robot_steps": runner.steps,  # training and tests
        "wall_s": time.perf_counter() - t0,
    }
    for name in (
        "slot_ptr",
        "in_slot",
        "out_slot",
        "eval_ptr",
        "eval_slot",
        "eval_bias",
        "eval_resp",
        "link_ptr",
        "link_src",
        "link_w",
    ):
        out["champion_neat_" + name] = getattr(net, name)
    return out
