"""The teacher's keyboard and joystick, as pure functions and a small state machine (no ROS).

Thesis §4.3.1 (in-silico teaching): up (3,3), left (1,2), right (2,1), down (-1,-1)
motor activations (left, right), speed units, the controller "artificially reduced" so that
a person can steer. A terminal reports key presses only (no releases): holding a key
gives one press, the terminal's auto-repeat delay, then repeats at its repeat rate. The
teleop keeps the key's command while presses keep coming and falls back to zero once none
came for the release timeout: before the first repeat the timeout must outlast the
auto-repeat delay; once repeats are seen it shrinks to a few repeat intervals, so a
release stops the robot quickly (key-repeat aware).

Joystick (§4.2.1; doc/thesis.md, "Teleoperation", on how it is read): s = sqrt(x^2 + y^2)
the stick displacement, o the lateral deflection ("orientation"), motors (a(o - s),
a(-o - s)) as printed, with a = 8; read with the sign inverted so that a pushed stick
drives forward:
left = a(s - o), right = a(s + o), o = axes[0] (ROS Joy: + = left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

SPEED_LIMIT = 20  # thesis §3.3.4: integer commands in [-20, 20]
JOY_GAIN = 8.0  # thesis §4.2.1: a = 8

# Thesis §4.3.1 bindings, speed units (left, right).
MOTION = {"up": (3, 3), "left": (1, 2), "right": (2, 1), "down": (-1, -1)}
# Keys -> action. Arrow keys are the thesis' keyboard; i j l , are teleop_twist_keyboard's
# places for the same four moves; space and k stop.
KEYMAP = {
    "up": "up",
    "down": "down",
    "left": "left",
    "right": "right",
    "i": "up",
    ",": "down",
    "j": "left",
    "l": "right",
    " ": "stop",
    "k": "stop",
    "+": "faster",
    "=": "faster",
    "-": "slower",
    "_": "slower",
    "s": "episode_start",
    "e": "episode_stop",
    "d": "episode_discard",
    "h": "help",
    "?": "help",
    "q": "quit",
    "ctrl-c": "quit",
    "ctrl-d": "quit",
    "esc": "quit",
}
SCALES = (1, 2, 3, 4, 5, 6)  # speed multipliers; 6 x 3 = 18 stays within the limit

HELP = """\
Khepera teleop (thesis 4.3.1): hold a key to drive, release to stop.
  up    / i : forward     (3, 3) x scale      left  / j : turn left  (1, 2) x scale
  down  / , : backward   (-1,-1) x scale      right / l : turn right (2, 1) x scale
  space / k : stop now                        + / - : speed scale up / down (1..6)
  s : start an episode   e : end (stop) the episode   d : discard the episode
  h / ? : this help      q / Ctrl-C / Esc : quit (the robot is stopped first)"""

_ESCAPES = {
    b"[A": "up",
    b"[B": "down",
    b"[C": "right",
    b"[D": "left",
    b"OA": "up",
    b"OB": "down",
    b"OC": "right",
    b"OD": "left",
}


class KeyDecoder:
    """Terminal bytes -> key names ('up', 'a', 'ctrl-c', 'esc', ...), across read boundaries."""

    def __init__(self):
        self._pending = b""

    def feed(self, data: bytes, final: bool = True) -> list[str]:
        """final=True: no more bytes are waiting, so a lone ESC is the Esc key."""
        buf, keys = self._pending + data, []
        i = 0
        while i < len(buf):
            b = buf[i]
            if b == 0x1B:
                seq = buf[i + 1 : i + 3]
                if len(seq) < 2 and not final and (not seq or seq in (b"[", b"O")):
                    break  # wait for the rest of the sequence
                if seq in _ESCAPES:
                    keys.append(_ESCAPES[seq])
                    i += 3
                    continue
                if seq[:1] == b"[":  # other CSI sequences (F-keys, ...): skip to its final byte
                    j = i + 2
                    while j < len(buf) and not (0x40 <= buf[j] <= 0x7E):
                        j += 1
                    i = j + 1
                    continue
                keys.append("esc")
                i += 1
                continue
            if b == 3:
                keys.append("ctrl-c")
            elif b == 4:
                keys.append("ctrl-d")
            elif 32 <= b < 127:
                keys.append(chr(b))
            i += 1
        self._pending = buf[i:]
        return keys


@dataclass
class TeleopState:
    """What the teleop is doing: the held motion, its deadline, the speed scale."""

    motion: str | None = None
    scale_index: int = 0
    last_press: float | None = None
    first_press: float | None = None
    repeat_interval: float | None = None
    presses: int = 0
    events: list = field(default_factory=list)  # actions for the node: episode_*, help, quit


@dataclass(frozen=True)
class TeleopTiming:
    initial_timeout_s: float = 0.7  # longer than common auto-repeat delays (250-660 ms)
    repeat_factor: float = 3.0  # after repeats: release after this many repeat intervals ...
    min_timeout_s: float = 0.15  # ... but never faster than this


def press(state: TeleopState, key: str, t: float) -> TeleopState:
    """Apply one key press at time t (s, monotonic); the returned state's events say what
    the node must do besides driving."""
    action = KEYMAP.get(key.lower() if len(key) == 1 else key)
    if action is None:
        return state
    if action in MOTION:
        if state.motion == action and state.last_press is not None:
            gap = t - state.last_press
            # a repeat: keep the shortest gap seen as the repeat interval (the first gap is the delay)
            if state.presses >= 2:
                state.repeat_interval = gap if state.repeat_interval is None else min(state.repeat_interval, gap)
            state.presses += 1
        else:
            state.motion, state.first_press, state.presses, state.repeat_interval = action, t, 1, None
        state.last_press = t
    elif action == "stop":
        state.motion, state.last_press = None, None
    elif action == "faster":
        state.scale_index = min(state.scale_index + 1, len(SCALES) - 1)
    elif action == "slower":
        state.scale_index = max(state.scale_index - 1, 0)
    else:
        state.events.append(action)
    return state


def release_timeout(state: TeleopState, timing: TeleopTiming) -> float:
    if state.repeat_interval is None:
        return timing.initial_timeout_s
    return max(timing.min_timeout_s, timing.repeat_factor * state.repeat_interval)


def command(state: TeleopState, t: float, timing: TeleopTiming = TeleopTiming()) -> tuple[int, int]:
    """(left, right) speed units to send at time t; releases a key whose presses stopped."""
    if (
        state.motion is not None
        and state.last_press is not None
        and t - state.last_press > release_timeout(state, timing)
    ):
        state.motion, state.last_press = None, None
    if state.motion is None:
        return (0, 0)
    scale = SCALES[state.scale_index]
    left, right = MOTION[state.motion]
    return (clamp(left * scale), clamp(right * scale))


def clamp(v, limit=SPEED_LIMIT) -> int:
    return int(max(-limit, min(limit, round(v))))


def joystick_command(axes, gain: float = JOY_GAIN) -> tuple[int, int]:
    """sensor_msgs/Joy axes -> (left, right) speed units by the thesis' formula (module doc)."""
    if len(axes) < 2:
        raise ValueError(f"a joystick needs 2 axes (x, y), got {len(axes)}")
    x, y = float(axes[0]), float(axes[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"joystick axes must be finite, got ({x}, {y})")
    x, y = max(-1.0, min(1.0, x)), max(-1.0, min(1.0, y))
    s = math.hypot(x, y)
    return (clamp(gain * (s - x)), clamp(gain * (s + x)))


def status_line(state: TeleopState, cmd) -> str:
    return f"cmd (left, right) = ({cmd[0]:+d}, {cmd[1]:+d})  scale x{SCALES[state.scale_index]}"
