"""BatchEngine: B Khepera II robots stepped at once, each in its own world if need be.

Same robot model, sensor model and noise, disturbances and step order as the pymunk
Simulator (simulator.py), with these differences (doc/batch_engine.md):
  - a robot moves only if it can (thesis A.1, RSK): when its commanded arc would overlap
    an obstacle it keeps its position and turns on the spot; the pymunk robot slides;
  - robots don't see or touch each other, and a world's movable ball is left out
    (landmarks, which are static, are kept);
  - a kick's sideways slide is dropped where it would push the robot into a wall.
Up to a robot's first contact both give the same poses and proximity values from the same
world, commands and seeds (tests/test_batch_agreement.py).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from khepera_common.model import DEFAULT_MODEL, KheperaModel, NoiseModel
from khepera_common.profiles import Profile, get_profile, resolve_engine_args
from . import episodes as E
from .noise import BufferedNoise, ExactNoise, FastNoise
from .parallel_noise import ParallelNoise
from .params import disturbance_params, ir_geometry, model_constants
from .worldset import DEFAULT_CELL_M, WorldSet


def as_worldset(worlds, cell_m: float = DEFAULT_CELL_M, model: KheperaModel = DEFAULT_MODEL) -> WorldSet:
    return worlds if isinstance(worlds, WorldSet) else WorldSet(worlds, cell_m=cell_m, model=model)


def robot_count(n_robots=None, **sized) -> int:
    """The number of robots all given sizes agree on; ValueError naming both otherwise."""
    n, source = n_robots, "n_robots"
    for name, value in sized.items():
        if value is None:
            continue
        size = len(value)
        if n is None:
            n, source = size, name
        elif size != n:
            raise ValueError(f"{name} has {size} entries but {source} says {n} robots")
    return 1 if n is None else int(n)


def start_poses(ws: WorldSet, world_of: np.ndarray, poses, n_robots: int) -> np.ndarray:
    """(B, 3) start poses: given, or each robot's world start."""
    if poses is None:
        return ws.starts[world_of].copy()
    poses = np.asarray(poses, dtype=float)
    if poses.shape != (n_robots, 3):
        raise ValueError(f"poses must have shape ({n_robots}, 3) for {n_robots} robots, got {poses.shape}")
    if not np.isfinite(poses).all():
        raise ValueError("start poses must be finite")
    return np.ascontiguousarray(poses)


def check_start_clear(ws: WorldSet, world_of, poses, radius):
    clear = np.zeros(len(poses))
    xy = np.array(poses[:, :2], dtype=float)  # a C-contiguous writeable copy: one kernel type
    E.clearance_all(np.array(world_of, dtype=np.int64), xy, ws.kernel_args(), radius, clear)
    bad = np.flatnonzero(clear < 0)
    if len(bad):
        b = bad[0]
        raise ValueError(
            f"start pose of robot {b} ({poses[b, 0]:.3f}, {poses[b, 1]:.3f}) m overlaps an obstacle "
            f"of world '{ws.worlds[world_of[b]].name}' by {-clear[b] * 1000:.1f} mm"
        )


NOISE_SOURCES = ("exact", "fast", "parallel")


def make_noise(kind: str, n_robots: int, seed, seeds, noise: NoiseModel, dp: np.ndarray):
    """The noise source: 'exact' (the pymunk simulator's streams), 'fast' (noise.FastNoise)
    or 'parallel' (parallel_noise.ParallelNoise: per-robot streams drawn on every core)."""
    on = dict(wheel_on=noise.wheel_sd_units > 0, ir_on=noise.ir_sd > 0, kick_on=dp[:, E.K.DP_HAS_KICKS] > 0)
    if kind == "fast":
        return FastNoise(int(seed), n_robots, **on)
    if kind == "parallel":
        if seeds is not None:
            return ParallelNoise(seeds, **on)
        return ParallelNoise.from_seed(int(seed), n_robots, **on)
    if kind != "exact":
        raise ValueError(f"noise_source must be one of {NOISE_SOURCES}, got {kind!r}")
    if seeds is not None:
        return ExactNoise.from_seeds(seeds, **on)
    return ExactNoise.from_seed(int(seed), n_robots, **on)


class BatchEngine:
    """B robots in a set of worlds. Not thread-safe: one caller steps it.

    worlds: a World, a sequence of Worlds or a WorldSet; world_index (B,): each robot's.
    seed: robot b draws from spawn_robot_rngs(seed, B)[b] (as Simulator(n_robots=B, seed));
    seeds (B,): robot b draws from spawn_robot_rngs(seeds[b], 1)[0] (as Simulator(seed=seeds[b])).
    terminate_on_contact: evaluation mode, a robot's episode ends at its first contact
    (thesis §3.3.4): it is then frozen and `active` is False.
    noise_source: 'exact' (the simulator's numbers), 'fast' (noise.FastNoise) or 'parallel'
    (parallel_noise.ParallelNoise, drawn on every core).
    profile (khepera_common.profiles; default khepera_ii) supplies model, noise,
    control_period_s, substeps and command_mode; any of them given explicitly wins.
    """

    def __init__(
        self,
        worlds,
        n_robots: int | None = None,
        world_index=None,
        poses=None,
        seed: int = 0,
        seeds=None,
        model: KheperaModel | None = None,
        noise: NoiseModel | None = None,
        disturbance=None,
        speed_limit_units: float = 127,
        control_period_s: float | None = None,
        substeps: int | None = None,
        terminate_on_contact: bool = False,
        cell_m: float = DEFAULT_CELL_M,
        noise_source: str = "exact",
        command_mode: str | None = None,
        profile: Profile | str | None = None,
    ):
        self.profile = get_profile(profile)
        args = resolve_engine_args(profile, model, noise, control_period_s, substeps, command_mode)
        model, noise = args["model"], args["noise"]
        control_period_s, substeps, self.command_mode = args["control_period_s"], args["substeps"], args["command_mode"]
        self.worlds = as_worldset(worlds, cell_m, model)
        sized = dict(
            world_index=None if world_index is None or np.ndim(world_index) == 0 else world_index,
            poses=poses,
            seeds=seeds,
            disturbance=None if disturbance is None or not isinstance(disturbance, Sequence) else disturbance,
        )
        self.n_robots = robot_count(n_robots, **sized)
        self.world_of = self.worlds.check_index(world_index, self.n_robots)
        self.model, self.noise = model, noise
        self.mc = model_constants(model, noise, speed_limit_units, control_period_s, substeps, self.command_mode)
        self.irg = ir_geometry(model)
        self.dp = disturbance_params(disturbance, self.n_robots, control_period_s)
        self.terminate_on_contact = bool(terminate_on_contact)
        self.noise_source = noise_source
        self._start = start_poses(self.worlds, self.world_of, poses, self.n_robots)
        check_start_clear(self.worlds, self.world_of, self._start, model.body_radius_m)
        self.seed, self.seeds = int(seed), None if seeds is None else np.asarray(seeds).reshape(-1)
        self.reset()

    # --- state ------------------------------------------------------------------
    def reset(self, seed: int | None = None, seeds=None):
        """Start poses, time 0, fresh noise streams (from seed / seeds if given)."""
        if seed is not None:
            self.seed, self.seeds = int(seed), None
        if seeds is not None:
            seeds = np.asarray(seeds).reshape(-1)
            if len(seeds) != self.n_robots:
                raise ValueError(f"seeds has {len(seeds)} entries for {self.n_robots} robots")
            self.seeds = seeds
        B = self.n_robots
        self._noise = BufferedNoise(make_noise(self.noise_source, B, self.seed, self.seeds, self.noise, self.dp))
        self.pose = np.zeros((B, 3))
        self.clearance_m = np.zeros(B)
        self.encoder_pulses = np.zeros((B, 2))
        self.executed_units = np.zeros((B, 2))
        self.contact = np.zeros(B, dtype=bool)
        self.active = np.ones(B, dtype=bool)
        self.first_contact_step = np.full(B, -1, dtype=np.int64)
        self._prox = np.zeros((B, 8))
        self.ir_distance_m = np.zeros((B, 8))
        self.step_count = 0
        zi = np.ascontiguousarray(self._noise.next("ir")[:, None, :])
        E.reset_all(
            self.world_of,
            self._start,
            zi,
            self.worlds.kernel_args(),
            self.mc,
            self.irg,
            self.pose,
            self.clearance_m,
            self.encoder_pulses,
            self.executed_units,
            self._prox,
            self.ir_distance_m,
        )

    @property
    def time_s(self) -> float:
        return self.step_count * self.mc[E.K.MC_DT]

    @property
    def proximity(self) -> np.ndarray:
        """(B, 8) raw IR readings 0..1023 (uint16), in the robot's read-out order."""
        return self._prox.astype(np.uint16)

    @property
    def encoders(self) -> np.ndarray:
        """(B, 2) encoder counts as the robot reports them: integers."""
        return np.rint(self.encoder_pulses).astype(np.int64)

    # --- stepping ---------------------------------------------------------------
    def step(self, commands):
        """Advance one control period; commands (B, 2) wheel speeds in speed units
        (clamped to the speed limit and rounded as the robot runs them, or kept as floats:
        the profile's command_mode)."""
        cmd = np.asarray(commands, dtype=float)
        if cmd.shape != (self.n_robots, 2):
            raise ValueError(
                f"commands must have shape ({self.n_robots}, 2) for {self.n_robots} robots, got {cmd.shape}"
            )
        if not np.isfinite(cmd).all():
            raise ValueError("wheel commands must be finite numbers")
        zw, zk, zi = (self._noise.next(k) for k in ("wheel", "kick", "ir"))
        active = self.active.copy()
        E.step_all(
            self.world_of,
            np.ascontiguousarray(cmd),
            self.time_s,
            zw,
            zk,
            zi,
            active,
            self.worlds.kernel_args(),
            self.mc,
            self.irg,
            self.dp,
            self.pose,
            self.clearance_m,
            self.encoder_pulses,
            self.executed_units,
            self.contact,
            self._prox,
            self.ir_distance_m,
        )
        self.step_count += 1
        new = self.contact & (self.first_contact_step < 0)
        self.first_contact_step[new] = self.step_count
        if self.terminate_on_contact:
            self.active &= ~self.contact

    def run(self, commands, record: bool = False):
        """Advance len(commands) control periods in one call, commands (T, B, 2) in speed
        units: the same numbers as T calls of step(), without Python between the steps.
        Returns the poses after each step (B, T, 3) if record, else None; `contact` is
        then each robot's flag of the last step it ran."""
        cmd = np.asarray(commands, dtype=float)
        if cmd.ndim != 3 or cmd.shape[1:] != (self.n_robots, 2):
            raise ValueError(
                f"commands must have shape (T, {self.n_robots}, 2) for {self.n_robots} robots, got {cmd.shape}"
            )
        if not np.isfinite(cmd).all():
            raise ValueError("wheel commands must be finite numbers")
        T = cmd.shape[0]
        zw, zk, zi = (self._noise.take(k, T) for k in ("wheel", "kick", "ir"))
        traj = np.zeros((self.n_robots, T, 3)) if record else np.zeros((1, 1, 3))
        E.run_commands(
            self.world_of,
            np.ascontiguousarray(cmd),
            self.step_count,
            zw,
            zk,
            zi,
            self.active,
            self.terminate_on_contact,
            self.worlds.kernel_args(),
            self.mc,
            self.irg,
            self.dp,
            self.pose,
            self.clearance_m,
            self.encoder_pulses,
            self.executed_units,
            self.contact,
            self._prox,
            self.ir_distance_m,
            self.first_contact_step,
            traj,
            bool(record),
        )
        self.step_count += T
        return traj if record else None
