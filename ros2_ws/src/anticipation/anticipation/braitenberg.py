"""A Braitenberg obstacle avoider for the Khepera II (a hand-made controller, like the
thesis' go-forward one in section 3.6): proximity in, wheel command out, no state.

Readings are normalised to x = (raw - floor) / (1023 - floor) in [0, 1]. An obstacle on
the left (sensors 0-2) speeds the left wheel and slows the right one, so the robot turns
away; a blocked front slows both and adds a turn to one side, which breaks the symmetric
dead-lock of a wall straight ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Turn weight per sensor (0 left ... 5 right; the rear pair 6, 7 is not used):
# positive turns right (left wheel faster).
TURN_WEIGHTS = np.array([0.6, 1.0, 1.4, -1.4, -1.0, -0.6, 0.0, 0.0])
FRONT = (2, 3)


@dataclass(frozen=True)
class BraitenbergParams:
    base_speed: float = 10.0  # speed units when nothing is seen
    turn_gain: float = 12.0  # speed units per unit of weighted turn signal
    front_turn: float = 8.0  # extra turn when the front is blocked, speed units
    ir_floor: float = 100.0
    speed_limit: float = 20.0


def normalise(raw, floor: float) -> np.ndarray:
    return np.clip((np.asarray(raw, dtype=float) - floor) / (1023.0 - floor), 0.0, 1.0)


def braitenberg_command(raw, p: BraitenbergParams = BraitenbergParams()) -> tuple[int, int]:
    """(left, right) integer wheel command in speed units for 8 raw proximity values."""
    raw = np.asarray(raw, dtype=float)
    if raw.shape != (8,):
        raise ValueError(f"expected 8 proximity values, got shape {raw.shape}")
    x = normalise(raw, p.ir_floor)
    front = max(x[FRONT[0]], x[FRONT[1]])
    turn = p.turn_gain * float(TURN_WEIGHTS @ x) + p.front_turn * front
    forward = p.base_speed * (1.0 - front)
    cmd = np.clip(np.rint([forward + turn, forward - turn]), -p.speed_limit, p.speed_limit)
    return int(cmd[0]), int(cmd[1])
