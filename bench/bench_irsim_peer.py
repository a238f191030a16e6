#!/usr/bin/env python3
"""Batch physics beside a peer, in one run: our BatchEngine.run against irsim-x's C++
BatchSimWorld (the engine of its batched environments, irsim.env.batch_env_base), on the
same world, start poses and commands, B robots x T steps, 1 and 2 threads.

Ours: the thesis maze, B robots at its start pose, bench_batch's wandering commands (wheel
speeds, units), each step the robot's kinematics with wheel noise, the contact rule (it
moves only if it can) and the 8 IR sensors, each 3 rays from the body edge with noise
(24 rays). irsim-x: the same boxes (axis-aligned ones as its 'rect' obstacles, which its
lidar grid indexes), the robot as its octagon of the Khepera's radius, the same commands
as (v, omega) of a differential drive (our speed unit and wheel base), each step
step() + batch_raycast() from the centre, range = body radius + IR range, 8 beams (the
sensors' axes) and 24 (the rays' angles). It has no noise, no IR model and no contact
rule (it flags collisions and moves on), so "like for like" is ours against its 24 beams,
which still does less work than ours.

The peer is not a dependency of this project: it runs in its own environment (numpy and
irsim-x only), made once by `bash scripts/peer_irsim.sh` (.peer/irsim), through
bench/peer/irsim_batch.py. Prints medians of --repeats and the ratios; asserts nothing.

Also prints the floor of this very run (bench_floor's method): ours' trajectories of one
run recorded, its IR, clearance and substep work counted on them, times bench_floor's unit
costs, plus 10 normals a step at the cheaper of numpy's and the parallel source's draw
(each timed here in its own loop); at two threads half of it. The ratio
measured / floor is the issue's "within 2x of the printed floor" for physics.

    source activate.sh && python bench/bench_irsim_peer.py [--robots 1000] [--steps 1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("khepera_sim", "khepera_batch", "khepera_common", "khepera_learning"):
    if str(ROOT / "ros2_ws" / "src" / _pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

import numba  # noqa: E402

from khepera_batch import BatchEngine  # noqa: E402
from khepera_batch import kernels as K  # noqa: E402
from khepera_batch.noise import IR_DRAWS, WHEEL_DRAWS  # noqa: E402
from khepera_batch.parallel_noise import ParallelNoise  # noqa: E402
from khepera_common.world import load_world  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
import bench_floor as F  # noqa: E402
from bench_batch import wander_commands  # noqa: E402

PEER_PYTHON = ROOT / ".peer" / "irsim" / "bin" / "python"
PEER_SCRIPT = ROOT / "bench" / "peer" / "irsim_batch.py"
NOISE = {
    "exact": "BatchEngine.run, 24 noisy IR rays, the simulator's noise (the default)",
    "parallel": "the same, noise drawn on every core (noise_source='parallel')",
}


def peer_inputs(eng: BatchEngine, world, cmds) -> dict:
    """The arrays bench/peer/irsim_batch.py reads: the world, robot, poses, (v, omega)."""
    mc, model = eng.mc, eng.model
    left, right = cmds[..., 0] * mc[K.MC_SPEED_UNIT], cmds[..., 1] * mc[K.MC_SPEED_UNIT]
    actions = np.zeros(cmds.shape[:2] + (3,), dtype=np.float32)
    actions[..., 0] = 0.5 * (left + right)
    actions[..., 2] = (right - left) / mc[K.MC_WHEEL_BASE]
    r = model.body_radius_m
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    sensors = np.asarray(model.ir_angles_rad, dtype=float)
    rays = (sensors[:, None] + np.asarray(model.ir_ray_offsets_rad, dtype=float)[None, :]).ravel()
    centres, radii = world.circle_obstacles
    return dict(
        quads=world.quads,
        circles=np.column_stack([centres, radii]).reshape(-1, 3),
        vertices=np.stack([np.cos(ang) * r, np.sin(ang) * r]),
        poses=eng.pose.copy(),
        actions=actions,
        dt=mc[K.MC_DT],
        angles8=sensors,
        angles24=rays,
        range_max=r + mc[K.MC_IR_RANGE],
    )


def ours(eng: BatchEngine, cmds, repeats: int) -> list:
    eng.reset(seed=0)
    eng.run(cmds[:2])  # compile / load the cache
    times = []
    for k in range(repeats):
        eng.reset(seed=k + 1)
        t0 = time.perf_counter()
        eng.run(cmds)
        times.append(time.perf_counter() - t0)
    return times


NORMALS_A_STEP = WHEEL_DRAWS + IR_DRAWS  # a noisy robot-step's normals


def sfc_normal_ns(repeats: int) -> float:
    """ns a normal of the parallel source's ziggurat in its fill loop (1 thread, 8 M normals):
    the cheapest draw we have, so the noise part of the floor."""
    src = ParallelNoise(np.arange(1000), True, True, np.zeros(1000, bool))
    src.take_ir(2)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        z = src.take_ir(1000)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / z.size * 1e9


def floor_ns(eng: BatchEngine, cmds, u: dict) -> tuple:
    """(floor ns a robot-step on one core, physics part, noise part) of eng's run of cmds:
    bench_floor's counts on one recorded run (seed 1) times its unit costs; the normals at
    the cheaper of numpy's and the parallel source's draw."""
    eng.reset(seed=1)
    start = eng.pose.copy()
    traj = eng.run(cmds, record=True)
    full = np.ascontiguousarray(np.concatenate([start[:, None], traj], axis=1))
    B, T = traj.shape[:2]
    steps = np.full(B, T, dtype=np.int64)
    cnt = F.count_all(full, steps, eng.world_of.astype(np.int64), eng.worlds.kernel_args(), eng.mc, eng.irg)
    phys, _parts = F.physics_floor_ns(F.physics_work(cnt, B * T), u)
    noise = NORMALS_A_STEP * min(u["normal"], u["sfc_normal"])
    return phys + noise, phys, noise


def peer(inputs: dict, threads: int, repeats: int, python: pathlib.Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        src, out = pathlib.Path(tmp) / "in.npz", pathlib.Path(tmp) / "out.json"
        np.savez(src, **inputs)
        env = dict(os.environ, OMP_NUM_THREADS=str(threads), MPLBACKEND="Agg", PYTHONPATH="")
        subprocess.run([str(python), str(PEER_SCRIPT), str(src), str(out), str(repeats)], check=True, env=env)
        return json.loads(out.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--peer-python", type=pathlib.Path, default=PEER_PYTHON)
    args = ap.parse_args()
    if not args.peer_python.exists():
        sys.exit(f"no peer environment at {args.peer_python}: run `bash scripts/peer_irsim.sh` first")
    B, T = args.robots, args.steps
    world = load_world("thesis_maze")
    cmds = wander_commands(np.random.default_rng(0), T, B)
    engines = {src: BatchEngine(world, n_robots=B, seed=0, noise_source=src) for src in NOISE}
    inputs = peer_inputs(engines["exact"], world, cmds)
    print(f"# bench_irsim_peer  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  load {os.getloadavg()}")
    print(f"B = {B} robots x T = {T} steps, thesis maze, medians of {args.repeats}; M robot-steps/s")
    numba.set_num_threads(1)
    u = F.unit_costs(repeats=max(3, args.repeats))
    u["sfc_normal"] = sfc_normal_ns(max(3, args.repeats))
    floor, phys, noise = floor_ns(engines["exact"], cmds, u)
    print(
        f"floor of these trajectories (bench_floor's counts x unit costs, one core): physics {phys:.0f} + "
        f"noise {noise:.0f} ({NORMALS_A_STEP} normals at {min(u['normal'], u['sfc_normal']):.1f} ns: numpy "
        f"{u['normal']:.1f}, the parallel source {u['sfc_normal']:.1f}) = {floor:.0f} ns a robot-step "
        f"({1e3 / floor:.2f} M/s; {2e3 / floor:.2f} on two cores)"
    )
    for th in args.threads:
        numba.set_num_threads(min(th, numba.config.NUMBA_NUM_THREADS))
        theirs = peer(inputs, th, args.repeats, args.peer_python)
        r8, r24 = (statistics.median(theirs[k]) for k in ("beams_8", "beams_24"))
        print(
            f"{th} thread(s): irsim-x {theirs['version']} {B * T / r8 / 1e6:.2f} with 8 beams, "
            f"{B * T / r24 / 1e6:.2f} with 24 (runs {', '.join(f'{t:.3f}' for t in theirs['beams_24'])} s)"
        )
        for src, eng in engines.items():
            times = ours(eng, cmds, args.repeats)
            mine = statistics.median(times)
            ratio = mine / (B * T) * 1e9 / (floor / th)
            print(
                f"  ours, {NOISE[src]}: {B * T / mine / 1e6:.2f} (runs {', '.join(f'{t:.3f}' for t in times)} s); "
                f"ours / irsim-x {r8 / mine:.2f}x (8 beams), {r24 / mine:.2f}x (24 beams, like for like); "
                f"{ratio:.2f}x the floor"
            )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
