"""Hand-written controllers of the Tolman comb's validity gates (ch5_gates): each sees
only the 8 IR readings and what it did itself (its own commands, its own step count),
and steps the batch engine as a Python policy (khepera_batch.rollout).

All share one body: in the corridor they follow the continuous left wall (the wall
opposite the branches) at the corridor's middle; once *armed* they wait for the right
side to show a wall and then an opening (an edge, so an opening they are already
beside is not taken) and switch to a reactive right-wall follower, which arcs into
that opening and follows the branch. What arms them is the rule:

  distance  the distance travelled, dead-reckoned from its own commands, reaches D (m)
            ("take the first opening after D m")
  clock     step N ("turn into the first opening after step N")
  count     two openings have passed on the right (the counter: it takes the third)
  reactive  armed from the start, nothing else: the right-wall follower (reactive but
            for the few steps of its committed turns; it enters branch 1, follows its
            walls out and on, branch after branch)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from khepera_common.model import DEFAULT_MODEL

RULES = ("distance", "clock", "count", "reactive")
SPEED_UNITS = 20.0  # the controllers' top speed: the evolved nets' (tolman_task.OUT_SCALE)
# IR readings, measured noise-free in the comb (0.035 m from a wall: a robot in the middle
# of a 0.14 m corridor): side sensor 232, nothing in range 100 (the sensors' floor). An
# opening is below OPEN on the right side sensor, a wall above WALL (a side wall reads at
# least ~180 from anywhere in the corridor; nothing in range reads 100 plus noise, sd 10).
SIDE_REFERENCE, DIAGONAL_REFERENCE = 232.0, 144.0
OPEN, WALL = 120.0, 170.0
FRONT_BLOCKED = 300.0  # front sensors (2, 3) above this: a wall ahead, spin left
# Steering: units of wheel difference per unit of reading error, side sensor (offset) and
# diagonal sensor (it reads the heading too: the damping that keeps the follower from
# oscillating down a long corridor).
STEER_GAIN, DIAGONAL_GAIN = 0.05, 0.05
MAX_STEER_UNITS = 8.0  # readings grow steeply near a wall: a bounded correction does not swing
# the robot across a 0.14 m branch
# The turn into an opening, once the right side sensor has lost the wall (the robot's centre
# is then 3-5 cm past the opening's near edge): outer wheel SPEED_UNITS, inner 4 units, a
# quarter turn of radius ~4 cm that ends near the middle of a 0.14 m branch. It is
# committed (run for its steps whatever the sensors read: the side readings swing while
# the robot turns past the corner), and followed by STRAIGHT_M straight ahead, which
# brings the centre from the corridor (~3 cm above the wall line after the turn) a body
# radius into the branch, where the right side sensor has the branch's wall to follow.
ARC_INNER_UNITS = 4.0
STRAIGHT_M = 0.07
CORRIDOR, ARMED, BRANCH = 0, 1, 2
LEFT, LEFT_DIAG, FRONT_L, FRONT_R, RIGHT_DIAG, RIGHT = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True)
class Rule:
    kind: str  # one of RULES
    value: float = 0.0  # D (m) for distance, N (steps) for clock; unused otherwise

    def label(self) -> str:
        if self.kind == "distance":
            return f"D = {self.value:.2f} m"
        if self.kind == "clock":
            return f"N = {int(self.value)}"
        return self.kind


class RulePolicy:
    """B robots, robot b driven by rules[b]; reset(), step(proximity (B, 8)) -> (B, 2)."""

    def __init__(self, rules, dt_s: float, model=DEFAULT_MODEL):
        self.kind = np.array([RULES.index(r.kind) for r in rules])
        self.value = np.array([float(r.value) for r in rules])
        self.metres_per_unit_step = model.speed_unit_m_s * dt_s
        turn_rad_per_step = (SPEED_UNITS - ARC_INNER_UNITS) * self.metres_per_unit_step / model.wheel_base_m
        self.turn_steps = int(round(0.5 * np.pi / turn_rad_per_step))
        self.straight_steps = int(round(STRAIGHT_M / (SPEED_UNITS * self.metres_per_unit_step)))
        self.reset()

    def reset(self):
        B = len(self.kind)
        self.mode = np.where(self.kind == RULES.index("reactive"), ARMED, CORRIDOR)
        self.wall_seen = np.zeros(B, dtype=bool)  # a wall on the right since the last opening / arming
        self.openings = np.zeros(B, dtype=int)  # openings passed on the right (wall -> open edges)
        self.odometry_m = np.zeros(B)  # dead-reckoned from the commands
        self.turning = np.zeros(B, dtype=int)  # steps left of a committed turn
        self.follow_wall = np.zeros(B, dtype=bool)  # the follower has had a wall on its right since its last turn
        self.t = 0

    def step(self, proximity) -> np.ndarray:
        p = np.asarray(proximity, dtype=float)
        right = p[:, RIGHT]
        edge = self.wall_seen & (right < OPEN)  # wall -> opening on the right, this step
        self.openings += edge
        armed_now = self.mode == ARMED
        self.mode[armed_now & edge] = BRANCH
        self.follow_wall[armed_now & edge] = True  # the opening just found: turn into it now
        self.wall_seen = np.where(right > WALL, True, np.where(right < OPEN, False, self.wall_seen))
        trigger = self._trigger()
        arm = (self.mode == CORRIDOR) & trigger
        self.mode[arm] = ARMED
        self.wall_seen[arm] = False  # edge-triggered: a wall first, then an opening
        cmd = np.where((self.mode == BRANCH)[:, None], self._right_wall(p), self._left_wall(p))
        self.turning = np.maximum(self.turning - 1, 0)
        self.odometry_m += cmd.mean(axis=1) * self.metres_per_unit_step
        self.t += 1
        return cmd

    def _trigger(self) -> np.ndarray:
        k = self.kind
        return np.select(
            [k == 0, k == 1, k == 2],
            [self.odometry_m >= self.value, self.t >= self.value, self.openings >= 2],
            default=False,
        )

    def _left_wall(self, p) -> np.ndarray:
        """Follow the corridor's continuous left wall at the corridor's middle (e > 0: too
        close on the left or heading into it, turn right)."""
        e = self._side_error(p, LEFT, LEFT_DIAG) - self._too_close(p, RIGHT, RIGHT_DIAG)
        return self._front(p, np.stack([SPEED_UNITS + e, SPEED_UNITS - e], axis=1))

    def _right_wall(self, p) -> np.ndarray:
        """Right-wall follower: a committed quarter turn right where the right side opens."""
        e = self._side_error(p, RIGHT, RIGHT_DIAG) - self._too_close(p, LEFT, LEFT_DIAG)  # > 0: turn left
        follow = self._front(p, np.stack([SPEED_UNITS - e, SPEED_UNITS + e], axis=1))
        # A turn needs a wall, then an opening (hysteresis): a follower that drifts a few cm
        # from the wall reads ~130 and would otherwise turn into it.
        self.follow_wall |= (p[:, RIGHT] > WALL) & (self.turning == 0)
        start = (self.turning == 0) & self.follow_wall & (p[:, RIGHT] < OPEN) & (self.mode == BRANCH)
        self.follow_wall[start] = False
        self.turning[start] = self.turn_steps + self.straight_steps  # this step is the first
        arc, ahead = np.array([[SPEED_UNITS, ARC_INNER_UNITS]]), np.array([[SPEED_UNITS, SPEED_UNITS]])
        manoeuvre = np.where((self.turning > self.straight_steps)[:, None], arc, ahead)
        return np.where((self.turning > 0)[:, None], manoeuvre, follow)

    @staticmethod
    def _side_error(p, side, diagonal) -> np.ndarray:
        """Steering (units, bounded) that holds a side wall at the corridor's half width."""
        e = STEER_GAIN * (p[:, side] - SIDE_REFERENCE) + DIAGONAL_GAIN * (p[:, diagonal] - DIAGONAL_REFERENCE)
        return np.clip(e, -MAX_STEER_UNITS, MAX_STEER_UNITS)

    @classmethod
    def _too_close(cls, p, side, diagonal) -> np.ndarray:
        """The same steering away from the other side's wall, where it is the nearer one."""
        return np.maximum(cls._side_error(p, side, diagonal), 0.0)

    @staticmethod
    def _front(p, cmd) -> np.ndarray:
        blocked = np.maximum(p[:, FRONT_L], p[:, FRONT_R]) > FRONT_BLOCKED
        return np.where(
            blocked[:, None], np.array([[-SPEED_UNITS / 2, SPEED_UNITS / 2]]), np.clip(cmd, -SPEED_UNITS, SPEED_UNITS)
        )
