"""Bag -> the demonstration log L = {(x_i, y*_i)} at the control rate (thesis §4.2.1).

One sample per proximity reading (the sim and the driver publish one per control step):
- x_i: the 8 IR readings x 1/1023 (inputs "ir", task 1), or the camera's 144 HSB inputs
  or the ball's x (inputs "image" / "ball_x", task 2; khepera_common.camera_features), taken from the
  last frame at or before the reading;
- y*_i: the teacher's command in effect when the robot acted on x_i, i.e. the last
  command received before the next reading (*thesis silent; the robot executes during
  step i+1 what it was told after seeing x_i), divided by 20 (*the tanh outputs' range,
  §3.3.4's [-20, 20]); from `R/teacher_cmd`, else `R/wheel_cmd`.
Times are the bag's (the recorder's receive clock), one clock for every topic.
Episodes: the recorder's marks (/lbd/episode) cut the bag into episodes, discarded ones
are skipped, samples outside every episode are dropped; a bag without marks is one
episode. *Runs of zero commands at the start and the end of an episode (the teacher not
yet / no longer driving) are dropped; zeros inside an episode are kept (the teacher
stopping is part of the behaviour).
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np

from lbd_recorder.bag_reader import open_reader
from lbd_recorder.bag_writer import BagError
from khepera_common.camera_features import N_IMAGE_INPUTS, CameraPipeline
from lbd_recorder.episodes import EPISODE_TOPIC, episodes_from_marks

IR_SCALE = 1.0 / 1023.0  # the batch engine's and the controller's input scaling
OUT_SCALE = 20.0  # command = 20 * y (§3.3.4)
INPUT_KINDS = {"ir": 8, "image": N_IMAGE_INPUTS, "ball_x": 1}


class DatasetError(ValueError):
    """A bag that gives no usable demonstration; the message names the bag and what is missing."""


@dataclass
class Episode:
    number: int
    t_ns: np.ndarray  # (T,) bag time of each reading
    X: np.ndarray  # (T, d) inputs
    Y: np.ndarray  # (T, 2) targets (command / 20)
    pose: np.ndarray | None = None  # (T, 3) ground-truth x, y, theta when recorded (for plots)


@dataclass
class Demonstration:
    bag: str
    inputs: str
    command_topic: str
    episodes: list = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(len(e.X) for e in self.episodes)

    def arrays(self):
        """(X, Y) of all episodes stacked."""
        return (np.concatenate([e.X for e in self.episodes]), np.concatenate([e.Y for e in self.episodes]))


def _read_all(bag, topics):
    try:
        reader = open_reader(bag)
    except BagError as exc:
        hint = "" if "no such" in str(exc) else f" (a bag left by a crash: ros2 run lbd_recorder recover {bag})"
        raise DatasetError(f"{exc}{hint}") from None
    try:
        have = {c.topic for c in reader.connections}
        total = sum(c.msgcount for c in reader.connections)
        out = {t: [] for t in topics}
        conns = [c for c in reader.connections if c.topic in topics]
        try:
            # (an empty connection list would mean "all" to AnyReader)
            for c, t, raw in reader.messages(connections=conns) if conns else ():
                out[c.topic].append((t, reader.deserialize(raw, c.msgtype)))
        except Exception as exc:
            raise DatasetError(f"bag {bag}: reading its messages failed ({exc})") from None
    finally:
        reader.close()
    return have, total, out


def load_demonstration(bag, inputs: str = "ir", robot: str = "khepera") -> Demonstration:
    if inputs not in INPUT_KINDS:
        raise DatasetError(f"unknown inputs {inputs!r} (one of {sorted(INPUT_KINDS)})")
    bag = str(bag)
    prox_t, cam_t = f"/{robot}/proximity", f"/{robot}/camera/image_raw"
    cmd_topics = [f"/{robot}/teacher_cmd", f"/{robot}/wheel_cmd"]
    truth_t = f"/{robot}/ground_truth"
    wanted = [prox_t, *cmd_topics, EPISODE_TOPIC, truth_t] + ([cam_t] if inputs != "ir" else [])
    have, total, msgs = _read_all(bag, wanted)
    if total == 0:
        raise DatasetError(f"bag {bag} is empty (no messages)")
    need = [prox_t] + ([cam_t] if inputs != "ir" else [])
    for t in need:
        if t not in have or not msgs[t]:
            raise DatasetError(f"bag {bag} has no messages on {t} (has {sorted(have)})")
    cmd_topic = next((t for t in cmd_topics if msgs[t]), None)
    if cmd_topic is None:
        raise DatasetError(f"bag {bag} has no teacher command ({' or '.join(cmd_topics)}); has {sorted(have)}")

    t = np.array([s for s, _ in msgs[prox_t]], dtype=np.int64)
    if inputs == "ir":
        X = np.array([list(m.raw) for _, m in msgs[prox_t]], dtype=float) * IR_SCALE
        if X.shape[1:] != (8,):
            raise DatasetError(f"bag {bag}: {prox_t} messages carry {X.shape[1:]} readings, expected 8")
    else:
        X = _camera_inputs(bag, msgs[cam_t], t, inputs)
    ct = np.array([s for s, _ in msgs[cmd_topic]], dtype=np.int64)
    cmds = np.array([(m.left, m.right) for _, m in msgs[cmd_topic]], dtype=float)
    _check_finite(bag, cmd_topic, ct, cmds)
    order = np.argsort(ct, kind="stable")
    ct, cmds = ct[order], cmds[order]
    period = int(np.median(np.diff(t))) if len(t) > 1 else 100_000_000
    t_next = np.append(t[1:], t[-1] + period)
    j = np.searchsorted(ct, t_next, side="left") - 1
    valid = j >= 0
    Y = np.where(valid[:, None], cmds[np.clip(j, 0, None)], 0.0) / OUT_SCALE
    pose = _poses(msgs[truth_t], t) if msgs[truth_t] else None

    marks = [(s, m.data) for s, m in msgs[EPISODE_TOPIC]]
    try:
        spans = episodes_from_marks(marks, bag_end_ns=int(t[-1])) if marks else [(1, int(t[0]), int(t[-1]))]
    except ValueError as exc:
        raise DatasetError(f"bag {bag}: {exc}") from None
    demo = Demonstration(bag, inputs, cmd_topic)
    for number, start, stop in spans:
        idx = np.nonzero(valid & (t >= start) & (t <= stop))[0]
        moving = np.nonzero(np.any(Y[idx] != 0.0, axis=1))[0]
        if len(moving) == 0:
            continue
        idx = idx[moving[0] : moving[-1] + 1]
        demo.episodes.append(Episode(number, t[idx], X[idx], Y[idx], None if pose is None else pose[idx]))
    if not demo.episodes:
        raise DatasetError(
            f"bag {bag}: no samples ({len(t)} readings on {prox_t}, {len(ct)} commands on "
            f"{cmd_topic}, {len(spans)} kept episode(s), none with a non-zero command)"
        )
    return demo


def _check_finite(bag, topic, t_ns, cmds):
    """A NaN or infinite teacher command is refused, not dropped: it is a broken teleop or
    a damaged bag, and dropping it would silently pair its readings with the previous
    command; the line names the first one so the user can find it."""
    bad = np.nonzero(~np.isfinite(cmds).all(axis=1))[0]
    if len(bad):
        i = int(bad[0])
        raise DatasetError(
            f"bag {bag}: {topic} message {i} of {len(cmds)} (bag time {t_ns[i] / 1e9:.3f} s) "
            f"carries a non-finite command (left {cmds[i, 0]}, right {cmds[i, 1]}); "
            f"{len(bad)} such message(s) in the bag"
        )


def _poses(truth, t):
    ts = np.array([s for s, _ in truth], dtype=np.int64)
    P = np.array(
        [
            (
                m.pose.pose.position.x,
                m.pose.pose.position.y,
                2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w),
            )
            for _, m in truth
        ]
    )
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
    return P[k]


def _camera_inputs(bag, frames, t, inputs):
    from khepera_common.ros_msgs import image_to_array

    pipe = CameraPipeline()
    ft = np.array([s for s, _ in frames], dtype=np.int64)
    feats = []
    for _, m in frames:
        try:
            img = image_to_array(m)
        except ValueError as exc:
            raise DatasetError(f"bag {bag}: camera frame: {exc}") from None
        f144, bx = pipe(img)
        feats.append(f144 if inputs == "image" else np.array([bx]))
    feats = np.array(feats)
    k = np.searchsorted(ft, t, side="right") - 1
    # readings before the first frame see the first frame (the camera starts a little later)
    return feats[np.clip(k, 0, None)]


def load_demonstrations(bags, inputs="ir", robot="khepera") -> list:
    if not bags:
        raise DatasetError("no bags given")
    return [load_demonstration(b, inputs, robot) for b in bags]


def sequences(demos):
    """([X per episode], [Y per episode]) over demonstrations."""
    Xs, Ys = [], []
    for d in demos:
        for e in d.episodes:
            Xs.append(e.X)
            Ys.append(e.Y)
    return Xs, Ys


def bag_paths(args) -> list:
    return [str(pathlib.Path(a)) for a in args]
