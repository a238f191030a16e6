"""Chapter 3, task 1: evolving the wandering controller with CMA-ES (thesis §3.3.3-3.4).

One run = one CMA-ES optimisation of an 8 -> h -> 2 feed-forward net (h = 0, 2, 4, 8):
lambda = 50, 20 000 evaluations (400 generations), no restarts, all other CMA-ES
parameters at pycma's defaults (the thesis: "All other parameters are set to default").
An evaluation is one episode of Tmax = 1000 steps in the thesis maze from the start
pose, ending at the first collision, scored by the 20 x 20 grid coverage fitness
F = unexplored fraction (minimised), with fresh simulator noise per evaluation (§3.3.4).

Choices where the thesis is silent (khepera_experiments doc/chapter3.md):
  x0 = 0 (every weight), sigma0 = 0.5, no bounds on the weights (none is mentioned);
  inputs raw IR / 1023 (in [0, 1], inside the thesis' [-1, 1]; an offset to [-1, 1]
  would be absorbed exactly by the first layer's biases), outputs rint(20 tanh(.)).
  Equal fitness values (multiples of 1/400) are ranked in the order asked (make_es
  ties="stable"), so that a run is the same on every machine (khepera_learning.cmaes).

`evolve_run` is the Campaign runner's run function (module level, JSON-able setting).
"""

from __future__ import annotations

import numpy as np

from khepera_common.profiles import Profile
from khepera_learning.cmaes import make_es
from khepera_batch import FFNN, Coverage, run_episodes
from khepera_common.world import load_world

# Thesis §3.3.4 / §3.4 (given) and our choices (silent), in one place.
THESIS_EVOLUTION = dict(popsize=50, evals=20_000, steps=1000, cells=20, restarts=0)
X0, SIGMA0 = 0.0, 0.5
TIES = "stable"  # CMA-ES ranking of equal fitness values (khepera_learning.cmaes)
HIDDEN_SIZES = (0, 2, 4, 8)
WORLD = "thesis_maze"


def evolution_setting(
    hidden: int,
    profile: Profile,
    evals: int = 20_000,
    popsize: int = 50,
    steps: int = 1000,
    sigma0: float = SIGMA0,
    x0: float = X0,
) -> dict:
    """The JSON-able setting of one topology's campaign."""
    return dict(
        experiment="ch3_evolution",
        hidden=int(hidden),
        evals=int(evals),
        popsize=int(popsize),
        steps=int(steps),
        cells=20,
        sigma0=float(sigma0),
        x0=float(x0),
        world=WORLD,
        profile=profile.as_dict(),
        ties=TIES,
    )


def _make_es(x0, sigma0, popsize, seed, max_evals, ties):
    return make_es(x0, sigma0, popsize, seed, max_evals=max_evals, ties=ties)


def evolve_run(setting: dict, run_index: int, seed: int) -> dict:
    """One CMA-ES run. Returns best genome and fitness, and per generation the
    population's min, quartiles, median and mean and the best-so-far fitness."""
    profile = Profile(**setting["profile"])
    world = load_world(setting["world"])
    net = FFNN(hidden=int(setting["hidden"]))
    ss = np.random.SeedSequence(int(seed))
    es_seed, ep_seed = (int(s.generate_state(1)[0] % (2**31 - 1)) + 1 for s in ss.spawn(2))
    rng = np.random.default_rng(ep_seed)
    lam = int(setting["popsize"])
    # settings written before the ranking was chosen ranked ties with numpy's default sort
    es = _make_es(
        np.full(net.n_weights, setting["x0"]),
        setting["sigma0"],
        lam,
        es_seed,
        int(setting["evals"]),
        setting.get("ties", "numpy"),
    )
    fitness = Coverage((setting["cells"], setting["cells"]))
    rows, best_f, best_x, evals = [], np.inf, None, 0
    while evals + lam <= setting["evals"] and not es.stop():
        X = np.asarray(es.ask(), dtype=float)
        seeds = rng.integers(0, 2**63 - 1, size=(len(X), 1))
        f = run_episodes(
            world, net, X, steps=int(setting["steps"]), fitness=fitness, seeds=seeds, profile=profile
        ).fitness
        es.tell(X, f)
        evals += len(X)
        k = int(np.argmin(f))
        if f[k] < best_f:
            best_f, best_x = float(f[k]), X[k].copy()
        q1, med, q3 = np.percentile(f, [25, 50, 75])
        rows.append((f.min(), q1, med, q3, f.mean(), best_f))
    g = np.array(rows).reshape(-1, 6)
    return dict(
        best_fitness=best_f,
        best_genome=best_x,
        evals=evals,
        generations=len(g),
        gen_min=g[:, 0],
        gen_q1=g[:, 1],
        gen_median=g[:, 2],
        gen_q3=g[:, 3],
        gen_mean=g[:, 4],
        gen_best_so_far=g[:, 5],
        n_weights=net.n_weights,
    )
