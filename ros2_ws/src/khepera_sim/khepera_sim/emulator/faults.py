"""Faults a serial cable and a tired robot produce, injected into the emulator's replies.

Each reply draws, from the injector's own generator (seeded: runs repeat), whether it is
  dropped        (drop_rate)        no reply at all;
  corrupted      (corrupt_rate)     a line of random bytes instead of the reply;
  preceded       (garbage_rate)     a line of random bytes, then the reply;
  mis-echoed     (wrong_echo_rate)  the reply with another command's letter;
  refused        (error_rate)       an error line instead of the reply;
  late           (delay_rate)       the reply after an extra delay_s seconds.
Rates are probabilities in [0, 1], applied in that order (the first that fires wins,
except `late`, which combines with the others). Disconnects are the server's business
(SerialEmulator.disconnect / connect and its schedule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

RATE_NAMES = ("drop_rate", "corrupt_rate", "garbage_rate", "wrong_echo_rate", "error_rate", "delay_rate")


@dataclass(frozen=True)
class FaultConfig:
    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    garbage_rate: float = 0.0
    wrong_echo_rate: float = 0.0
    error_rate: float = 0.0
    delay_rate: float = 0.0
    delay_s: float = 0.5

    def __post_init__(self):
        for name in RATE_NAMES:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= v <= 1.0):
                raise ValueError(f"fault {name} must be a probability in [0, 1], got {v!r}")
        if not (isinstance(self.delay_s, (int, float)) and math.isfinite(self.delay_s) and 0 <= self.delay_s <= 60):
            raise ValueError(f"fault delay_s must be in [0, 60] s, got {self.delay_s!r}")

    @property
    def any(self) -> bool:
        return any(getattr(self, n) > 0 for n in RATE_NAMES)

    @classmethod
    def names(cls):
        return tuple(f.name for f in fields(cls))


def garbage_bytes(rng, n: int) -> bytes:
    """n random bytes with no line end among them (so they stay one line)."""
    raw = rng.integers(0, 256, size=n, dtype=np.uint8)
    raw[(raw == 0x0A) | (raw == 0x0D)] = 0xFF
    return raw.tobytes()


class FaultInjector:
    def __init__(self, config: FaultConfig = FaultConfig(), seed: int = 0):
        self.config = config
        self.rng = np.random.default_rng(seed)

    def plan(self, reply: bytes) -> tuple[float, list, str]:
        """(extra delay s, byte strings to send in order, fault name or '') for one reply."""
        c = self.config
        if not c.any:
            return 0.0, [reply], ""
        u = self.rng.random(6)
        delay = c.delay_s if u[5] < c.delay_rate else 0.0
        late = "late" if delay else ""
        if u[0] < c.drop_rate:
            return 0.0, [], "dropped"
        if u[1] < c.corrupt_rate:
            return delay, [garbage_bytes(self.rng, max(3, len(reply) - 2)) + b"\r\n"], _join("corrupted", late)
        if u[2] < c.garbage_rate:
            return delay, [garbage_bytes(self.rng, 12) + b"\r\n", reply], _join("garbage line", late)
        if u[3] < c.wrong_echo_rate and reply[:1].isalpha():
            wrong = b"q" if reply[:1] != b"q" else b"x"
            return delay, [wrong + reply[1:]], _join("wrong echo", late)
        if u[4] < c.error_rate:
            return delay, [b"z,Protocol error\r\n"], _join("error line", late)
        return delay, [reply], late


def _join(a, b):
    return f"{a}, {b}" if b else a
