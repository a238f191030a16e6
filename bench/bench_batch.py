#!/usr/bin/env python3
"""Robot-steps per second of the batch engine, beside a naive per-robot loop over the
pymunk simulator measured in the same run (design and figures: khepera_batch/doc/batch_engine.md).

  physics  kinematics + 8 IR + collisions in the thesis maze, B robots driven by
           pre-drawn wandering commands, through BatchEngine.run (all steps in one call) and
           BatchEngine.step (one call per step) (goal >= 1e6 /s at B = 1000);
  esn      the same with one ESN-100 (density 0.1, spectral radius 0.9) per robot, the
           fused episode loop run_episodes (goal >= 3e5 /s);
  tolman   a Tolman-sized budget: 200 000 epochs x 200 steps = 40 M robot-steps with
           ESN-100 controllers, run as the evolution will: generations of lambda genomes
           x K = 16 epochs, each epoch in a freshly drawn open comb (goal <= 120 s; the
           thesis: 24-48 h on a 1.8 GHz Opteron, §5.3.2);
  alternatives (--alternatives): the measurements that chose the implementation.
The naive loop steps one pymunk Simulator per robot, robot after robot, with the same
commands (and, for esn, the numpy ESN): the ratio is batch rate / naive rate.
Prints medians of --repeats runs (first calls, which compile or load numba's cache, are
not timed); asserts nothing.

    source activate.sh && python bench/bench_batch.py [--quick] [--repeats 5] [--alternatives]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("khepera_sim", "khepera_batch", "khepera_common", "khepera_learning"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

from khepera_batch import ESN, FFNN, BatchEngine, Coverage, MinDistance, Reservoir, WorldSet, run_episodes  # noqa: E402
from khepera_sim.simulator import Simulator  # noqa: E402
from khepera_common.world import load_world, world_from_dict  # noqa: E402

THESIS_STEPS_PER_S = 40e6 / (36 * 3600)  # 40 M robot-steps in 24-48 h: ~300 /s at the midpoint


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def wander_commands(rng, n_steps, n_robots):
    """(T, B, 2) piecewise constant wheel commands in [-8, 20] units, changing every 20 steps."""
    blocks = rng.integers(-8, 21, (n_steps // 20 + 1, n_robots, 2)).astype(float)
    return np.ascontiguousarray(np.repeat(blocks, 20, axis=0)[:n_steps])


def naive_rate(world, commands, n_robots, n_steps, policy_for=None):
    """Robot-steps/s of the reference simulator, one robot after the other."""
    t0 = time.perf_counter()
    for b in range(n_robots):
        sim = Simulator(world, seed=b)
        pol = policy_for(b) if policy_for else None
        for t in range(n_steps):
            cmd = pol.step(sim.robots[0].proximity[None])[0] if pol else commands[t, b]
            sim.set_command(0, *cmd)
            sim.step()
    return n_robots * n_steps / (time.perf_counter() - t0)


def report(name, steps, median_s, times, naive, goal):
    rate = steps / median_s
    print(
        f"{name:8s} {steps / 1e6:7.2f} M robot-steps: median {median_s:7.3f} s -> {rate / 1e6:6.3f} M/s "
        f"(runs {', '.join(f'{t:.3f}' for t in times)} s); naive pymunk loop {naive:8.0f} /s; "
        f"ratio {rate / naive:7.0f}x; goal {goal}"
    )
    return rate


def bench_physics(args, maze, rng):
    B, T = args.robots, args.steps
    cmds = wander_commands(rng, T, B)
    eng = BatchEngine(maze, n_robots=B, seed=0)
    eng.step(cmds[0])  # compile / load the cache
    eng.run(cmds[:2])

    def stepwise():
        eng.reset(seed=int(rng.integers(1 << 30)))
        for c in cmds:
            eng.step(c)

    def one_call():
        eng.reset(seed=int(rng.integers(1 << 30)))
        eng.run(cmds)

    naive = statistics.median(naive_rate(maze, cmds, args.naive_robots, args.naive_steps) for _ in range(3))
    med, times = median_time(one_call, args.repeats)
    rate = report("physics", B * T, med, times, naive, ">= 1.0 M/s  [BatchEngine.run: T steps in one call]")
    med, times = median_time(stepwise, args.repeats)
    report("physics", B * T, med, times, naive, ">= 1.0 M/s  [BatchEngine.step from a Python loop]")
    par = BatchEngine(maze, n_robots=B, seed=0, noise_source="parallel")
    par.run(cmds[:2])

    def parallel_noise():
        par.reset(seed=int(rng.integers(1 << 30)))
        par.run(cmds)

    med, times = median_time(parallel_noise, args.repeats)
    report("physics", B * T, med, times, naive, "[BatchEngine.run, noise_source='parallel': draws on every core]")
    print(
        f"         {eng.contact.mean():.0%} of the robots in contact at the last step; robots never stop "
        f"(no termination); each run includes reset (B generators)"
    )
    return rate


def esn_family(n=100, seed=0):
    return ESN(Reservoir.random(n, density=0.1, spectral_radius=0.9, seed=seed))


def bench_esn(args, maze, rng):
    B, T = args.robots, args.steps
    esn = esn_family()
    genomes = rng.uniform(-1, 1, (B, esn.n_weights))
    run_episodes(maze, esn, genomes[:2], steps=5, terminate_on_contact=False)

    def run():
        run_episodes(maze, esn, genomes, steps=T, terminate_on_contact=False, seed=int(rng.integers(1 << 30)))

    med, times = median_time(run, args.repeats)
    naive = statistics.median(
        naive_rate(maze, None, args.naive_robots, args.naive_steps, lambda b: esn.policy(genomes[b : b + 1]))
        for _ in range(3)
    )
    return report("esn-100", B * T, med, times, naive, ">= 0.3 M/s"), naive


# --- the Tolman-sized budget ------------------------------------------------------
def open_comb(d_m, dp_m, corridor_m=0.2, branch_m=0.3, wall_m=0.02):
    """An open Tolman comb (thesis Fig. 5.4) for the budget: a corridor along +x, four
    branches down, d from the start to the first branch and d' between branches, open at
    the far end. Sizes are this benchmark's (the experiments' comb is khepera_common.tolman's)."""
    w, c = wall_m, corridor_m
    starts = [d_m + i * (dp_m + c) for i in range(4)]
    end = starts[-1] + c + 0.3
    boxes = [[-w, -w, 0.0, c + w, 0], [-w, c, end, c + w, 0]]  # closed start, top wall
    x = -w
    for s in starts:  # bottom wall between branches
        boxes.append([x, -w, s, 0.0, 0])
        boxes += [
            [s - w, -branch_m, s, 0.0, 0],
            [s + c, -branch_m, s + c + w, 0.0, 0],
            [s - w, -branch_m - w, s + c + w, -branch_m, 0],
        ]
        x = s + c
    boxes.append([x, -w, end, 0.0, 0])
    world = world_from_dict(
        {
            "name": f"comb_{d_m:.3f}_{dp_m:.3f}",
            "unit_m": 1.0,
            "boxes": boxes,
            "start": {"x": 0.1, "y": c / 2, "theta": 0.0},
        }
    )
    target = (starts[2] + c / 2, -branch_m + 0.05)  # end of the third branch
    return world, target


def bench_tolman(args, rng, naive_esn_rate):
    lam, K, T = args.tolman_lambda, 16, 200
    epochs_total = int(200_000 * args.tolman_fraction)
    gens = max(1, epochs_total // (lam * K))
    esn = esn_family(seed=1)

    def generation():
        combs = [open_comb(rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.45)) for _ in range(K)]
        ws = WorldSet([c[0] for c in combs])
        fit = MinDistance(np.array([c[1] for c in combs]))
        genomes = rng.normal(0, 0.5, (lam, esn.n_weights))
        return run_episodes(
            ws,
            esn,
            genomes,
            epochs=K,
            steps=T,
            fitness=fit,
            world_index=np.arange(K),
            terminate_on_contact=False,
            seed=int(rng.integers(1 << 30)),
            noise_source=args.tolman_noise,
        )

    generation()

    def run():
        for _ in range(gens):
            generation()

    med, times = median_time(run, args.tolman_repeats)
    steps = gens * lam * K * T
    rate = steps / med
    full_s = 40e6 / rate
    print(
        f"tolman   {gens} generations x {lam} genomes x {K} epochs x {T} steps = {steps / 1e6:.1f} M robot-steps "
        f"({args.tolman_noise} noise): median {med:.1f} s (runs {', '.join(f'{t:.1f}' for t in times)} s) -> "
        f"{rate / 1e6:.3f} M/s; 40 M robot-steps: {full_s:.0f} s (goal <= 120 s); naive pymunk+ESN loop "
        f"{40e6 / naive_esn_rate / 3600:.1f} h (ratio {rate / naive_esn_rate:.0f}x); thesis 24-48 h "
        f"(ratio {rate / THESIS_STEPS_PER_S:.0f}x at 36 h)"
    )


def bench_alternatives(args, maze, rng):
    """What decided the implementation (doc/batch_engine.md): each line is a median."""
    from khepera_sim.sensors import ir_distances
    from khepera_common.geometry import ray_segments
    from khepera_sim.sensors import ir_rays

    B = 1000
    poses = np.column_stack([rng.uniform(0.3, 1.7, B), rng.uniform(0.3, 1.7, B), rng.uniform(-3, 3, B)])
    # 1. numpy, vectorised over robots: every ray of every robot against every segment.
    rays = [ir_rays(p) for p in poses]
    origins = np.concatenate([r[0] for r in rays])
    dirs = np.concatenate([r[1] for r in rays])
    med, _ = median_time(lambda: ray_segments(origins, dirs, maze.segments), 3)
    print(
        f"alt  numpy vectorised IR (reference geometry, {len(origins)} rays x {len(maze.segments)} segments): "
        f"{B / med / 1e6:.3f} M robot-sensings/s"
    )
    med, _ = median_time(
        lambda: [ir_distances(p, maze.segments, np.zeros((0, 2)), np.zeros(0)) for p in poses[:200]], 3
    )
    print(f"alt  numpy per robot (the pymunk simulator's sensing): {200 / med / 1e6:.4f} M robot-sensings/s")
    # 2. numba, the fused loop (physics + a free FFNN-0), by grid cell size; runs interleaved.
    ff = FFNN(0)
    g = rng.uniform(-1, 1, (B, ff.n_weights))
    comb = open_comb(0.4, 0.4)[0]
    for world in (maze, comb):
        sets = {cell: WorldSet(world, cell_m=cell) for cell in (0.025, 0.05, 0.1, 0.2, 100.0)}
        times = {cell: [] for cell in sets}
        for ws in sets.values():
            run_episodes(ws, ff, g[:8], steps=5, terminate_on_contact=False)
        for _ in range(args.repeats):
            for cell, ws in sets.items():
                t0 = time.perf_counter()
                run_episodes(ws, ff, g, steps=200, terminate_on_contact=False, noise_source="fast")
                times[cell].append(time.perf_counter() - t0)
        print(
            f"alt  numba fused FFNN-0 loop in {world.name} ({len(world.quads)} boxes), by grid cell: "
            + ", ".join(
                f"{'no grid' if cell > 1 else f'{cell} m'} {B * 200 / statistics.median(t) / 1e6:.2f}"
                for cell, t in times.items()
            )
            + " M robot-steps/s"
        )
    esn = esn_family()
    genomes = rng.uniform(-1, 1, (B, esn.n_weights))
    for source in ("exact", "fast"):
        med, _ = median_time(
            lambda: run_episodes(maze, esn, genomes, steps=200, terminate_on_contact=False, noise_source=source),
            args.repeats,
        )
        print(f"alt  fused ESN-100 loop, T = 200, {source} noise: {B * 200 / med / 1e6:.3f} M robot-steps/s")
    res = esn.reservoirs[0]
    ro = genomes.reshape(B, 2, -1)
    eng = BatchEngine(maze, n_robots=B, seed=0)

    def stepwise():  # one shared reservoir: BLAS GEMM + numpy's SIMD tanh
        eng.reset()
        x = np.zeros((B, res.n))
        for _ in range(200):
            u = eng.proximity * (1 / 1023)
            x = np.tanh(u @ res.w_in.T + x @ res.w.T)
            y = np.tanh(np.einsum("bm,bom->bo", np.concatenate([x, np.ones((B, 1))], axis=1), ro))
            eng.step(np.rint(20 * y))

    med, _ = median_time(stepwise, args.repeats)
    print(
        f"alt  numba BatchEngine.step + numpy ESN-100 (GEMM) per step from Python: "
        f"{B * 200 / med / 1e6:.3f} M robot-steps/s"
    )
    bench_tanh()
    ff = FFNN(0)
    g = rng.uniform(-1, 1, (B, ff.n_weights))
    med, _ = median_time(
        lambda: run_episodes(maze, ff, g, steps=1000, terminate_on_contact=False, fitness=Coverage()), args.repeats
    )
    print(
        f"alt  fused FFNN-0 loop (physics + a controller that costs nothing), T = 1000: "
        f"{B * 1000 / med / 1e6:.3f} M robot-steps/s"
    )


def bench_tanh():
    """ns per tanh in a numba loop over (N, 8 lanes): libm, the exp form, the kernels'."""
    import math
    from numba import njit
    from khepera_batch.episodes import tanh as kernel_tanh

    @njit(error_model="numpy")
    def libm(x, o):
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                o[i, j] = math.tanh(x[i, j])

    @njit(error_model="numpy")
    def exp_form(x, o):
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                o[i, j] = 1.0 - 2.0 / (math.exp(2.0 * x[i, j]) + 1.0)

    @njit(error_model="numpy")
    def kernel(x, o):
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                o[i, j] = kernel_tanh(x[i, j])

    x = np.random.default_rng(0).normal(0, 2, (100, 8))
    o = np.zeros_like(x)
    for name, fn in (("libm tanh", libm), ("1 - 2/(exp(2x)+1)", exp_form), ("kernels' tanh", kernel)):
        fn(x, o)
        med, _ = median_time(lambda: [fn(x, o) for _ in range(1000)], 5)
        print(
            f"alt  {name}: {med / 1000 / x.size * 1e9:.2f} ns per call, max |error| vs np.tanh "
            f"{np.abs(o - np.tanh(x)).max():.1e}"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=1000, help="steps per run for physics and esn")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--naive-robots", type=int, default=4)
    ap.add_argument("--naive-steps", type=int, default=150)
    ap.add_argument("--tolman-fraction", type=float, default=1.0, help="of the 40 M robot-steps")
    ap.add_argument("--tolman-repeats", type=int, default=1)
    ap.add_argument("--tolman-lambda", type=int, default=19, help="sep-CMA-ES default for n = 202: 4 + 3 ln n")
    ap.add_argument("--tolman-noise", choices=("exact", "fast"), default="exact")
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    ap.add_argument("--alternatives", action="store_true")
    ap.add_argument("--only", choices=("physics", "esn", "tolman", "alternatives"))
    args = ap.parse_args()
    if args.quick:
        args.steps, args.repeats, args.tolman_fraction, args.naive_steps = 100, 3, 0.01, 50
    rng = np.random.default_rng(2010)
    maze = load_world("thesis_maze")
    print(f"B = {args.robots} robots, thesis maze, medians of {args.repeats} runs")
    naive_esn = None
    if args.only in (None, "physics"):
        bench_physics(args, maze, rng)
    if args.only in (None, "esn", "tolman"):
        _, naive_esn = bench_esn(args, maze, rng)
    if args.only in (None, "tolman"):
        bench_tolman(args, rng, naive_esn)
    if args.alternatives or args.only == "alternatives":
        bench_alternatives(args, maze, rng)


if __name__ == "__main__":
    main()
