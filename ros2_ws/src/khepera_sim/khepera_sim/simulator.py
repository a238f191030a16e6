"""The reference simulator: Khepera II robots in a world, physics by pymunk.

One step of simulated time (control_period_s) runs in this order, for all robots:
  1. commands: the last accepted command, clamped to the speed limit and rounded to an
     integer as the robot executes it (or kept as a float: the profile's command_mode);
  2. disturbances and noise: executed rim speed = command + calibration offset + wear(t)
     + N(0, wheel_sd); encoders count command + noise (they can't see the disturbance);
  3. integrate: `substeps` pymunk steps, each moving every robot along the exact arc of
     its wheel speeds (velocity set per substep), pymunk resolving robot-wall,
     robot-robot and robot-ball contacts; then isolated kicks;
  4. contact flags: the commanded arc, checked at the substep poses, would go into an
     obstacle (contact_flag(), commanded_path_clearances());
  5. sensors on one consistent snapshot: IR of every robot, then camera images on
     request (rendering never feeds the sensors);
  6. time advances; the caller publishes.
The same seed repeats every number bit for bit: each robot owns three generators,
spawned from the seed, for wheel noise, IR noise and kicks, each drawing a fixed block
per step (so the batch engine can draw the same blocks).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pymunk

from khepera_common.disturbances import KICK_DRAWS_PER_STEP, Disturbance, kick_from_draws, wheel_offsets_units
from khepera_common.geometry import circle_clearance
from khepera_common.ir_sensor import distance_from_reading, reading_from_distance
from khepera_common.kinematics import arc_displacement, wheel_twist
from khepera_common.model import CONTACT_TOLERANCE_M, KheperaModel, NoiseModel
from khepera_common.profiles import Profile, quantise, resolve_engine_args
from .sensors import ir_distances
from khepera_common.world import BALL_COLOR_RGB, World

# Contacts are resolved to within this overlap (pymunk's default slop is 0.1 *units*,
# far too much in metres).
COLLISION_SLOP_M = 1e-4
BALL_FLOOR_FRICTION = 0.5  # Coulomb friction coefficient of the ball on the floor
ROBOT_WALL_FRICTION = 0.2
GRAVITY_M_S2 = 9.81
TRAJECTORY_LENGTH = 100_000  # poses kept per robot for drawing (2.8 h at 10 Hz)


def spawn_robot_rngs(seed: int, n_robots: int):
    """Per robot: (wheel, ir, kick) generators, independent streams from one seed."""
    robots = np.random.SeedSequence(seed).spawn(n_robots)
    return [tuple(np.random.default_rng(s) for s in r.spawn(3)) for r in robots]


def contact_flag(clearance_now, clearance_intended):
    """A robot is in contact when the move it was commanded would take it into an
    obstacle deeper than it already is: clearance along the unconstrained arc below
    min(0, clearance now). Rotating in place or backing off a wall is not contact."""
    return clearance_intended < np.minimum(0.0, clearance_now) - CONTACT_TOLERANCE_M


def commanded_path_clearances(clearance_at, pose, v, omega, dt, substeps, clearance_now):
    """Clearances the commanded (unconstrained) arc would have at its substep poses
    k dt / substeps, k = 1 .. substeps, ending early at the first that is in contact:
    a robot fast enough to pass a post within one control period still touches it.
    Clearance is 1-Lipschitz in the position, so when clearance now + at the end exceeds
    the arc length no intermediate pose can touch and only the end is checked (the batch
    engine's kernel does the same)."""
    dx, dy, _ = arc_displacement(pose[2], v, omega, dt)
    end = clearance_at(pose[:2] + np.array([dx, dy]))
    if contact_flag(clearance_now, end) or clearance_now + end > abs(v) * dt:
        return end
    h = dt / substeps
    for k in range(1, substeps):
        dx, dy, _ = arc_displacement(pose[2], v, omega, k * h)
        c = clearance_at(pose[:2] + np.array([dx, dy]))
        if contact_flag(clearance_now, c):
            return c
    return end


@dataclass
class RobotState:
    pose: np.ndarray  # x m, y m, theta rad (unwrapped)
    command_units: np.ndarray = field(default_factory=lambda: np.zeros(2))  # clamped, integer-valued
    executed_units: np.ndarray = field(default_factory=lambda: np.zeros(2))  # rim speed of last step
    encoder_pulses: np.ndarray = field(default_factory=lambda: np.zeros(2))  # float accumulators
    contact: bool = False
    ir_distance_m: np.ndarray = field(default_factory=lambda: np.full(8, np.inf))
    proximity: np.ndarray = field(default_factory=lambda: np.zeros(8, dtype=np.uint16))

    @property
    def encoders(self) -> np.ndarray:
        """Encoder counts as the robot reports them (H command): integers."""
        return np.rint(self.encoder_pulses).astype(np.int64)


class Simulator:
    """Several Khepera II in one world. Not thread-safe: one caller steps it."""

    def __init__(
        self,
        world: World,
        poses=None,
        n_robots: int | None = None,
        seed: int = 0,
        model: KheperaModel | None = None,
        noise: NoiseModel | None = None,
        disturbance: Disturbance | None = None,
        speed_limit_units: float = 127,
        control_period_s: float | None = None,
        substeps: int | None = None,
        command_mode: str | None = None,
        profile: Profile | str | None = None,
    ):
        """profile (khepera_common.profiles; default khepera_ii) supplies model, noise,
        control_period_s, substeps and command_mode; any of them given explicitly wins."""
        args = resolve_engine_args(profile, model, noise, control_period_s, substeps, command_mode)
        model, noise = args["model"], args["noise"]
        control_period_s, substeps = args["control_period_s"], args["substeps"]
        self.command_mode = args["command_mode"]
        if poses is None:
            poses = [world.start] * (n_robots or 1)
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        if n_robots is not None and len(poses) != n_robots:
            raise ValueError(f"{len(poses)} start poses given for {n_robots} robots")
        if not np.isfinite(poses).all():
            raise ValueError(f"start poses must be finite, got {poses.tolist()}")
        if control_period_s <= 0 or substeps < 1:
            raise ValueError(f"control_period_s must be > 0 and substeps >= 1, got {control_period_s}, {substeps}")
        self.world, self.model, self.noise = world, model, noise
        self.control_period_s, self.substeps = float(control_period_s), int(substeps)
        self.speed_limit_units = self._check_limit(speed_limit_units)
        self.seed = int(seed)
        self._start_poses = poses.copy()
        self.disturbances = [disturbance or Disturbance() for _ in range(len(poses))]
        self._check_start_poses(poses)
        self.reset()

    # --- set-up -----------------------------------------------------------------
    def _check_limit(self, limit):
        if not (isinstance(limit, (int, float)) and 0 < limit <= self.model.protocol_speed_limit):
            raise ValueError(f"speed limit must be in (0, {self.model.protocol_speed_limit}] units, got {limit!r}")
        return float(limit)

    def _check_start_poses(self, poses):
        r = self.model.body_radius_m
        centres, radii = self.world.circle_obstacles
        clear = circle_clearance(poses[:, :2], r, self.world.segments, self.world.quads, centres, radii)
        for i, c in enumerate(clear):
            if c < 0:
                raise ValueError(
                    f"start pose of robot {i} ({poses[i, 0]:.3f}, {poses[i, 1]:.3f}) m overlaps "
                    f"an obstacle of world '{self.world.name}' by {-c * 1000:.1f} mm"
                )
        for i in range(len(poses)):
            for j in range(i):
                if np.hypot(*(poses[i, :2] - poses[j, :2])) < 2 * r:
                    raise ValueError(f"start poses of robots {j} and {i} overlap")

    def _build_space(self):
        space = pymunk.Space()
        space.collision_slop = COLLISION_SLOP_M
        # Resolve any overlap within one substep (the default corrects ~6 % per 10 ms
        # substep, which lets a robot driven into a wall sink 13 mm into it).
        space.collision_bias = 0.0
        space.iterations = 20
        for quad in self.world.quads:
            shape = pymunk.Poly(space.static_body, [tuple(p) for p in quad])
            shape.friction = ROBOT_WALL_FRICTION
            space.add(shape)
        centres, radii = self.world.circle_obstacles
        for (cx, cy), rad in zip(centres, radii):
            shape = pymunk.Circle(space.static_body, float(rad), (float(cx), float(cy)))
            shape.friction = ROBOT_WALL_FRICTION
            space.add(shape)
        self._bodies = []
        for pose in self._start_poses:
            body = pymunk.Body(
                self.model.mass_kg, pymunk.moment_for_circle(self.model.mass_kg, 0, self.model.body_radius_m)
            )
            body.position = (float(pose[0]), float(pose[1]))
            body.angle = float(pose[2])
            shape = pymunk.Circle(body, self.model.body_radius_m)
            shape.friction = ROBOT_WALL_FRICTION
            space.add(body, shape)
            self._bodies.append(body)
        self._ball = None
        if self.world.ball is not None:
            b = self.world.ball
            body = pymunk.Body(b.mass_kg, pymunk.moment_for_circle(b.mass_kg, 0, b.radius))
            body.position = (b.x, b.y)
            shape = pymunk.Circle(body, b.radius)
            shape.friction = 0.3
            space.add(body, shape)
            # Top-down floor friction: joints to the static body whose force is capped
            # at mu m g (the usual Chipmunk idiom for objects sliding on a floor).
            for joint in (
                pymunk.PivotJoint(space.static_body, body, (0, 0), (0, 0)),
                pymunk.GearJoint(space.static_body, body, 0.0, 1.0),
            ):
                joint.max_bias = 0
                joint.max_force = BALL_FLOOR_FRICTION * b.mass_kg * GRAVITY_M_S2
                space.add(joint)
            self._ball = body
        return space

    def reset(self, seed: int | None = None):
        """Back to the start poses, time 0, fresh generators (from `seed` if given)."""
        if seed is not None:
            self.seed = int(seed)
        self.space = self._build_space()
        self._rngs = spawn_robot_rngs(self.seed, len(self._start_poses))
        self.step_count = 0
        self.robots = [RobotState(pose=p.copy()) for p in self._start_poses]
        self.trajectories = [deque([p.copy()], maxlen=TRAJECTORY_LENGTH) for p in self._start_poses]
        self._sense()

    # --- commands ---------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        return len(self.robots)

    @property
    def time_s(self) -> float:
        return self.step_count * self.control_period_s

    def set_command(self, index: int, left_units: float, right_units: float) -> tuple:
        """Accept a wheel command (speed units). NaN/inf raise ValueError and change nothing;
        values beyond the speed limit are clamped. Returns the (clamped) command kept."""
        values = (left_units, right_units)
        if not all(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) for v in values):
            raise ValueError(f"wheel command must be finite numbers, got left={left_units!r} right={right_units!r}")
        lim = self.speed_limit_units
        kept = np.clip(np.array(values, dtype=float), -lim, lim)
        self.robots[index].command_units = kept
        return tuple(kept)

    def set_speed_limit(self, limit_units: float):
        self.speed_limit_units = self._check_limit(limit_units)

    def set_disturbance(self, index: int, disturbance: Disturbance):
        self.disturbances[index] = disturbance

    def set_pose(self, index: int, pose):
        pose = np.asarray(pose, dtype=float)
        body = self._bodies[index]
        body.position, body.angle = (pose[0], pose[1]), pose[2]
        body.velocity, body.angular_velocity = (0, 0), 0
        self.robots[index].pose = pose.copy()
        self._sense()

    # --- stepping ---------------------------------------------------------------
    def _executed_units(self, i):
        """Step 2: rim speeds (units) and encoder speeds (units) of robot i."""
        robot = self.robots[i]
        commanded = quantise(robot.command_units, self.command_mode)  # integers (or floats, §3.3.4)
        noise = (
            self.noise.wheel_sd_units * self._rngs[i][0].standard_normal(2)
            if self.noise.wheel_sd_units > 0
            else np.zeros(2)
        )
        off_l, off_r = wheel_offsets_units(self.disturbances[i], self.time_s)
        return commanded + noise + np.array([off_l, off_r]), commanded + noise

    def _obstacle_clearance(self, i, xy):
        """Clearance of robot i's body at xy to walls, landmarks and the other robots."""
        centres, radii = self.world.circle_obstacles
        others = [r.pose[:2] for j, r in enumerate(self.robots) if j != i]
        if others:
            centres = np.vstack([centres, np.array(others)])
            radii = np.concatenate([radii, np.full(len(others), self.model.body_radius_m)])
        return float(
            circle_clearance(
                np.asarray(xy)[None], self.model.body_radius_m, self.world.segments, self.world.quads, centres, radii
            )[0]
        )

    def step(self):
        """Advance one control period for every robot (order in the module docstring)."""
        dt, h = self.control_period_s, self.control_period_s / self.substeps
        twists = []
        for i, robot in enumerate(self.robots):
            rim, enc = self._executed_units(i)
            robot.executed_units = rim
            robot.encoder_pulses = robot.encoder_pulses + self.model.pulses_per_step(enc, dt)
            v, omega = wheel_twist(*(rim * self.model.speed_unit_m_s), self.model.wheel_base_m)
            twists.append((float(v), float(omega)))
        clear_now = [self._obstacle_clearance(i, r.pose[:2]) for i, r in enumerate(self.robots)]
        clear_intended = [
            commanded_path_clearances(
                lambda xy, i=i: self._obstacle_clearance(i, xy), r.pose, *twists[i], dt, self.substeps, clear_now[i]
            )
            for i, r in enumerate(self.robots)
        ]
        for _ in range(self.substeps):
            for body, (v, omega) in zip(self._bodies, twists):
                dx, dy, dth = arc_displacement(body.angle, v, omega, h)
                body.velocity = self._slide_along_contacts(body, float(dx) / h, float(dy) / h)
                body.angular_velocity = float(dth) / h
            self.space.step(h)
        self._apply_kicks(dt)
        for i, (robot, body) in enumerate(zip(self.robots, self._bodies)):
            robot.pose = np.array([body.position.x, body.position.y, body.angle])
            robot.contact = bool(contact_flag(clear_now[i], clear_intended[i]))
            self.trajectories[i].append(robot.pose.copy())
        self.step_count += 1
        self._sense()

    def _slide_along_contacts(self, body, vx, vy):
        """The wheels can't push a robot into a wall or another robot: drop the velocity
        component into each such contact of the last substep, so it slides along (the
        ball, which it can push, is left out). In free motion nothing changes."""
        normals = []

        def collect(arb):
            a, b = arb.shapes
            other = b if a.body is body else a
            if other.body is not self._ball:
                n = arb.normal if a.body is body else -arb.normal  # from the robot outwards
                normals.append((n.x, n.y))

        body.each_arbiter(collect)
        for _ in range(2):  # twice: a corner has two normals
            for nx, ny in normals:
                into = vx * nx + vy * ny
                if into > 0:
                    vx, vy = vx - into * nx, vy - into * ny
        return vx, vy

    def _apply_kicks(self, dt):
        for i, body in enumerate(self._bodies):
            d = self.disturbances[i]
            if not d.has_kicks:
                continue
            draws = self._rngs[i][2].standard_normal(KICK_DRAWS_PER_STEP)
            dx, dy, dth = kick_from_draws(d, dt, body.angle, draws)
            if dth != 0 or dx != 0 or dy != 0:
                body.position = (body.position.x + float(dx), body.position.y + float(dy))
                body.angle = body.angle + float(dth)

    def _dynamic_circles(self, exclude: int):
        centres = [r.pose[:2] for j, r in enumerate(self.robots) if j != exclude]
        radii = [self.model.body_radius_m] * len(centres)
        if self._ball is not None:
            centres.append(np.array([self._ball.position.x, self._ball.position.y]))
            radii.append(self.world.ball.radius)
        return centres, radii

    def _sense(self):
        """Step 5: IR of every robot on the same snapshot."""
        static_c, static_r = self.world.circle_obstacles
        for i, robot in enumerate(self.robots):
            dyn_c, dyn_r = self._dynamic_circles(exclude=i)
            centres = np.vstack([static_c] + [np.reshape(c, (1, 2)) for c in dyn_c])
            radii = np.concatenate([static_r, np.asarray(dyn_r, dtype=float)])
            robot.ir_distance_m = ir_distances(robot.pose, self.world.segments, centres, radii, self.model)
            draws = self._rngs[i][1].standard_normal(8) if self.noise.ir_sd > 0 else None
            robot.proximity = reading_from_distance(
                robot.ir_distance_m, self.noise.ir_floor, self.noise.ir_sd, draws, self.model
            )

    # --- read-outs --------------------------------------------------------------
    def proximity_range_m(self, index: int) -> np.ndarray:
        return distance_from_reading(self.robots[index].proximity, self.noise.ir_floor, self.model)

    @property
    def ball_position(self):
        if self._ball is None:
            return None
        return np.array([self._ball.position.x, self._ball.position.y])

    def scene_circles(self):
        """Every round thing for rendering: (x, y, radius, height, rgb, kind)."""
        items = [(lm.x, lm.y, lm.radius, lm.height, lm.color, "landmark") for lm in self.world.landmarks]
        items += [
            (r.pose[0], r.pose[1], self.model.body_radius_m, self.model.height_m, (60, 60, 70), "robot")
            for r in self.robots
        ]
        if self._ball is not None:
            items.append(
                (
                    self._ball.position.x,
                    self._ball.position.y,
                    self.world.ball.radius,
                    2 * self.world.ball.radius,
                    BALL_COLOR_RGB,
                    "ball",
                )
            )
        return items
