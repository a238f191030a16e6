"""A scripted teacher for repeatable demonstrations (tests, experiments).

The teacher's policy is a pure function from the 8 IR readings to one of the teleop's
thesis keys (up / left / right / down, §4.3.1). `demonstration_bag` rolls it out in the
simulator core straight into a bag (fast, for unit tests and experiments), and
`PtyTeacher` presses the keys in a running `teleop_keyboard` through its pseudo-terminal,
so the demonstration goes through the teleop's own key handling, as a person's would.

Wandering (task 1, §4.4): go straight; turn away from the nearer side when a wall comes
within range; back off when the front half is about to touch.

Find and reach the red ball (task 2, §4.5): `ball_key` from the ball's x (the learner's
camera pipeline) and the IR readings; `ball_rollout` / `teacher_trial` run it in closed
loop, `ball_demonstration_bag` records it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from khepera_common.camera_features import UNSEEN_X

from .ball_task import reached, stop_reading
from lbd_recorder.teleop_core import MOTION, SCALES, clamp

KEY_BYTES = {"up": b"\x1b[A", "down": b"\x1b[B", "right": b"\x1b[C", "left": b"\x1b[D", "stop": b" "}
NEAR, VERY_NEAR = 300.0, 900.0  # raw IR levels (the floor is about 100, 1023 at 8 mm)
# The wanderer's levels, chosen on the teacher's own collisions (11 runs of 1000 steps in the
# thesis maze at its x6 speed; doc: lbd_recorder README): it turns away from a wall from
# 200 (~3.7 cm) and backs off when any forward-facing sensor, the diagonals included,
# reads 700 (~1.5 cm). Backing off on the two front sensors only (900), it scraped walls it
# met at an angle while its forward arc turned away: 56 contact steps a minute; these give 0.
WANDER_NEAR, WANDER_BACK_OFF = 200.0, 700.0


def wander_key(raw, floor: float = 100.0) -> str:
    """Wandering (§4.4) from the IR readings alone: back off when something is about to
    touch the front half, turn away from the nearer side when a wall is near, else straight."""
    raw = np.asarray(raw, dtype=float)
    left, right = max(raw[0], raw[1], raw[2]), max(raw[3], raw[4], raw[5])
    if max(raw[1:5]) >= WANDER_BACK_OFF:
        return "down"
    if max(left, right) < WANDER_NEAR:
        return "up"
    return "right" if left >= right else "left"


def key_command(key: str, scale_index: int) -> tuple[int, int]:
    left, right = MOTION[key]
    s = SCALES[scale_index]
    return clamp(left * s), clamp(right * s)


def demonstration_bag(
    path,
    steps: int,
    seed: int = 0,
    world: str = "thesis_maze",
    scale_index: int = 5,
    start=None,
    robot: str = "khepera",
    marks=True,
):
    """Roll the wandering teacher out in the simulator core and write what the recorder
    would have: R/proximity, R/teacher_cmd, R/wheel_speeds, R/ground_truth, episode marks.
    Bag time = simulated time (0.1 s a step). Returns the path."""
    from khepera_common import ros_msgs as rm
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world

    from .sim_bag import SimBag, step_ns

    w = load_world(world)
    sim = Simulator(w, poses=None if start is None else [start], seed=seed, speed_limit_units=20)
    dt = sim.control_period_s
    with SimBag(
        path,
        [
            (f"/{robot}/proximity", "khepera_msgs/msg/Proximity"),
            (f"/{robot}/teacher_cmd", "khepera_msgs/msg/WheelSpeeds"),
            (f"/{robot}/wheel_speeds", "khepera_msgs/msg/WheelSpeeds"),
            (f"/{robot}/ground_truth", "nav_msgs/msg/Odometry"),
        ],
        marks=True,
    ) as bag:
        if marks:
            bag.mark("start", 1, step_ns(0.0) - 1)
        for k in range(steps):
            t = k * dt
            ns = step_ns(t)
            r = sim.robots[0]
            bag.write(
                f"/{robot}/proximity",
                ns,
                rm.proximity_msg(t, f"{robot}/base_link", r.proximity, sim.proximity_range_m(0)),
            )
            bag.write(
                f"/{robot}/ground_truth", ns + 1, rm.odometry_msg(t, "world", f"{robot}/base_link", r.pose, 0.0, 0.0)
            )
            left, right = key_command(wander_key(r.proximity), scale_index)
            bag.write(
                f"/{robot}/teacher_cmd", ns + 2_000_000, rm.wheel_speeds_msg(t, f"{robot}/base_link", left, right)
            )
            sim.set_command(0, left, right)
            sim.step()
            bag.write(
                f"/{robot}/wheel_speeds",
                ns + 3_000_000,
                rm.wheel_speeds_msg(t, f"{robot}/base_link", *sim.robots[0].command_units),
            )
        if marks:
            bag.mark("stop", 1, step_ns(steps * dt))
    return path


class PtyTeacher:
    """Presses the wandering teacher's keys into a teleop running on the pty `fd`, from the
    robot's proximity readings: call `on_proximity(raw)` for each reading; it writes the
    key bytes (one press per reading: the auto-repeat of a held key)."""

    def __init__(self, fd: int, write=None):
        import os

        self.fd = fd
        self._write = write or (lambda data: os.write(fd, data))
        self.keys = []

    def press(self, data: bytes):
        self._write(data)

    def on_proximity(self, raw):
        key = wander_key(raw)
        self.keys.append(key)
        self._write(KEY_BYTES[key])
        return key


# --- Task 2 (§4.5): find the red ball, reach it, stop in front of it -----------------
# Finding (§4.5.1): "moving forward while slightly turning until the target object is in
# the robot sight", "always in the same direction (to the left)", because nothing tells
# the robot which side the ball is on. The teacher holds the left key: (1, 2) x scale
# moves forward while turning (a circle of 8 cm radius at any scale), not a turn on the
# spot, which the text rules out and no thesis key makes. It does not widen into a
# spiral: a widening needs the time since the search began, which is in none of the
# learner's inputs (lbd_recorder README, "Task 2").
BALL_CENTRE_BAND = 0.25  # |ball x| within this: straight on, else turn towards it
STOP_IR = stop_reading()  # front IR pair this high with the ball in sight: reached, stop
TEACHER_SCALE_INDEX = 3  # the teleop's x4: left (4, 8), 3.5 degrees a step, its fastest turn


def ball_key(ball_x: float, raw) -> str:
    """The find-and-reach teacher as a function of what the learner gets (ball x from the
    camera pipeline, the 8 IR readings): stop once reached (ball_task's gap, read on the
    front IR pair); out of sight (x = -1, §4.5.1) hold left; in sight turn towards it until
    it is within ±BALL_CENTRE_BAND of the centre, then go straight."""
    raw = np.asarray(raw, dtype=float)
    seen = ball_x > UNSEEN_X
    if seen and max(raw[2], raw[3]) >= STOP_IR:
        return "stop"
    if not seen or ball_x < -BALL_CENTRE_BAND:
        return "left"
    if ball_x > BALL_CENTRE_BAND:
        return "right"
    return "up"


def key_wheels(key: str, scale_index: int) -> tuple[int, int]:
    """What the teleop sends for a held key (the stop key: zero)."""
    return (0, 0) if key == "stop" else key_command(key, scale_index)


def place_ball(world, ball_xy):
    """The world with its ball moved to ball_xy (m)."""
    import dataclasses

    return dataclasses.replace(world, ball=dataclasses.replace(world.ball, x=float(ball_xy[0]), y=float(ball_xy[1])))


def random_ball_scene(rng, world):
    """The arena with the ball and the robot placed at random (§4.5: "placed at random for
    each demonstration"), at least 25 cm apart; returns (world with the ball moved, pose)."""
    x0, y0, x1, y1 = world.bounds
    m = 0.12
    while True:
        bx, by = rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m)
        rx, ry = rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m)
        if np.hypot(bx - rx, by - ry) > 0.25:
            break
    return place_ball(world, (bx, by)), (rx, ry, rng.uniform(-np.pi, np.pi))


@dataclass
class BallStep:
    """One control step of a find-and-reach rollout, before its command is applied."""

    k: int
    t: float
    sim: object
    image: np.ndarray
    ball_x: float
    key: str
    wheels: tuple


def ball_rollout(
    world, start, steps: int, seed: int = 0, policy=ball_key, scale_index: int = TEACHER_SCALE_INDEX, camera=(80, 60)
):
    """The teacher in closed loop in the simulator core: per step render the camera, run
    the learner's camera pipeline, ask `policy(ball_x, raw)` for a key, yield a BallStep,
    then apply the key's wheels and step. The consumer may stop early (break)."""
    from khepera_common.camera_features import CameraPipeline
    from khepera_common.model import CameraModel
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator

    sim = Simulator(world, poses=[start], seed=seed, speed_limit_units=20)
    cam = CameraModel(width=camera[0], height=camera[1])
    pipe = CameraPipeline()
    for k in range(steps):
        r = sim.robots[0]
        img = render_camera(r.pose, world.segments, sim.scene_circles(), cam, sim.model)
        _, bx = pipe(img)
        key = policy(bx, r.proximity)
        wheels = key_wheels(key, scale_index)
        yield BallStep(k, k * sim.control_period_s, sim, img, bx, key, wheels)
        sim.set_command(0, *wheels)
        sim.step()


def teacher_trial(
    world, start, time_limit_s: float = 60.0, seed: int = 0, policy=ball_key, scale_index: int = TEACHER_SCALE_INDEX
) -> dict:
    """The teacher alone from `start` in `world` (ball placed): reached as the closed-loop
    evaluation judges it (ball_task.reached, checked before each step's command), the
    time and steps it took, and the keys pressed."""
    from khepera_common.model import CONTROL_PERIOD_S

    steps = int(round(time_limit_s / CONTROL_PERIOD_S))
    keys = {}
    for st in ball_rollout(world, start, steps, seed, policy, scale_index):
        pose = st.sim.robots[0].pose
        if reached(pose, st.sim.ball_position, world.ball.radius, st.sim.model.body_radius_m):
            return {"reached": True, "time_s": round(st.t, 3), "steps": st.k, "keys": keys}
        keys[st.key] = keys.get(st.key, 0) + 1
    return {"reached": False, "time_s": None, "steps": None, "keys": keys}


def ball_demonstration_bag(
    path,
    steps: int,
    seed: int = 0,
    world: str = "arena",
    scale_index: int = TEACHER_SCALE_INDEX,
    camera=(80, 60),
    robot: str = "khepera",
    start=None,
    ball_xy=None,
    end_at_stop: bool = False,
):
    """One find-and-reach demonstration in the simulator core, recorded as the recorder
    would: R/proximity, R/camera/image_raw (rgb8, `camera` pixels: 80 x 60 keeps the bags
    small; the pipeline's 20 x 15 is 4 x 4 blocks of it), R/teacher_cmd, R/ground_truth.
    The teacher sees the ball through the same camera pipeline the learner gets. The scene
    is random_ball_scene's for `seed`, or `start` (x, y, theta) with the ball at `ball_xy`.
    end_at_stop: the demonstration ends at the teacher's first stop key (recorded), as a
    person ends it once the robot stands at the ball (§4.5: "stop in front of the
    target"); otherwise all `steps` are recorded, with the stop and start again that the IR
    noise at the stopping gap makes the teacher press (hundreds of zero commands in some
    scenes, none of which a closed-loop trial, ended when reached, ever gets to)."""
    from khepera_common import ros_msgs as rm
    from khepera_common.world import load_world

    from .sim_bag import SimBag, step_ns

    if start is None:
        w, start = random_ball_scene(np.random.default_rng(seed), load_world(world))
    else:
        w = place_ball(load_world(world), ball_xy)
    with SimBag(
        path,
        [
            (f"/{robot}/proximity", "khepera_msgs/msg/Proximity"),
            (f"/{robot}/camera/image_raw", "sensor_msgs/msg/Image"),
            (f"/{robot}/teacher_cmd", "khepera_msgs/msg/WheelSpeeds"),
            (f"/{robot}/ground_truth", "nav_msgs/msg/Odometry"),
        ],
    ) as bag:
        for st in ball_rollout(w, start, steps, seed, ball_key, scale_index, camera):
            t, r = st.t, st.sim.robots[0]
            ns = step_ns(t)
            bag.write(f"/{robot}/camera/image_raw", ns, rm.image_msg(t, f"{robot}/camera", st.image))
            bag.write(
                f"/{robot}/proximity",
                ns + 1,
                rm.proximity_msg(t, f"{robot}/base_link", r.proximity, st.sim.proximity_range_m(0)),
            )
            bag.write(
                f"/{robot}/ground_truth", ns + 2, rm.odometry_msg(t, "world", f"{robot}/base_link", r.pose, 0.0, 0.0)
            )
            bag.write(f"/{robot}/teacher_cmd", ns + 2_000_000, rm.wheel_speeds_msg(t, f"{robot}/base_link", *st.wheels))
            if end_at_stop and st.key == "stop":
                break
    return path


# --- Interactive correction (thesis ch. 6 perspective, DAgger-style) ---------------------
def correction_bag(
    model_path,
    path,
    steps: int,
    seed: int = 0,
    world: str = "thesis_maze",
    scale_index: int = 5,
    robot: str = "khepera",
    start=None,
):
    """The learned controller drives; the wandering teacher takes over while it would press
    a different key near a wall (a wall within NEAR), i.e. while a person would hold a key;
    each override is recorded between episode marks (start/stop), so the dataset keeps
    exactly the corrected steps. Written like demonstration_bag; returns (path, overrides,
    contacts) with contacts = steps in contact during the run."""
    from khepera_common import ros_msgs as rm
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world

    from .evaluate import load_predictor, model_stepper
    from .sim_bag import Overrides, SimBag, step_ns

    kind, _, meta, model = load_predictor(model_path, "ir")
    state, step = model_stepper(kind, model)
    w = load_world(world)
    sim = Simulator(w, poses=None if start is None else [start], seed=seed, speed_limit_units=20)
    keys = {k: key_command(k, scale_index) for k in MOTION}
    dt = sim.control_period_s
    n_over, contacts = 0, 0
    with SimBag(
        path,
        [
            (f"/{robot}/proximity", "khepera_msgs/msg/Proximity"),
            (f"/{robot}/teacher_cmd", "khepera_msgs/msg/WheelSpeeds"),
            (f"/{robot}/wheel_cmd", "khepera_msgs/msg/WheelSpeeds"),
            (f"/{robot}/ground_truth", "nav_msgs/msg/Odometry"),
        ],
        marks=True,
    ) as bag:
        episodes = Overrides(bag)
        for k in range(steps):
            t = k * dt
            ns = step_ns(t)
            r = sim.robots[0]
            raw = r.proximity
            bag.write(
                f"/{robot}/proximity", ns, rm.proximity_msg(t, f"{robot}/base_link", raw, sim.proximity_range_m(0))
            )
            bag.write(
                f"/{robot}/ground_truth", ns + 1, rm.odometry_msg(t, "world", f"{robot}/base_link", r.pose, 0.0, 0.0)
            )
            state, y = step(state, np.asarray(raw, dtype=float) * meta.get("in_scale", 1 / 1023))
            mine = tuple(int(v) for v in np.clip(np.rint(20.0 * np.asarray(y)), -20, 20))
            want = wander_key(raw)
            nearest = min(keys, key=lambda q: (keys[q][0] - mine[0]) ** 2 + (keys[q][1] - mine[1]) ** 2)
            press = max(raw[:6]) >= NEAR and nearest != want
            episodes.step(press, ns)
            cmd = keys[want] if press else mine
            if press:
                n_over += 1
                bag.write(f"/{robot}/teacher_cmd", ns + 2_000_000, rm.wheel_speeds_msg(t, f"{robot}/base_link", *cmd))
            bag.write(f"/{robot}/wheel_cmd", ns + 2_000_001, rm.wheel_speeds_msg(t, f"{robot}/base_link", *cmd))
            sim.set_command(0, *cmd)
            sim.step()
            contacts += int(sim.robots[0].contact)
        episodes.finish(step_ns(steps * dt))
    return path, n_over, contacts
