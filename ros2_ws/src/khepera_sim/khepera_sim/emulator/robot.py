"""A Khepera II that answers its serial protocol from the reference simulator, pure.

`EmulatedKhepera.handle(line)` takes one command line and returns the reply line, as
the robot's BIOS would; `step()` advances the simulated robot one control period. Both
take the same lock, so a serial thread and a stepping thread can share one robot.

What each command does here (the protocol itself is khepera_protocol.protocol):
  D speeds, C position target (driven at the J maximum speed, proportional near the
  target), P PWM (speed = pwm * 127 / 255), G/H counters (32-bit, wrapping), E speed
  measured by the encoders over the last step, K status, N proximity (the simulator's
  IR model), O ambient light (no light source in the simulator: the manual's dark
  reading 500, +-2 noise), L LEDs 0-1, I ADC (fixed values), R/W a 256-byte extension
  bus, A/F/J stored. T answers an error line (no turret fitted). An unknown letter
  answers `z,Command not found`, bad arguments `z,Protocol error`.
"""

from __future__ import annotations

import threading

import numpy as np

from khepera_protocol.protocol import (
    INT32_MIN,
    PROXIMITY_MAX,
    SPEED_MAX,
    GarbageReply,
    encode_error,
    encode_reply,
    parse_command,
)

AMBIENT_DARK = 500  # manual 3.1.7: reading with no light source
AMBIENT_SD = 2.0
ADC_VALUES = (512, 512, 512, 512, 512, 512)
BIOS_VERSION, PROTOCOL_VERSION = "5.02", "5.01"  # the K-Team FAQ's example reply to B


def wrap_int32(v: int) -> int:
    return (int(v) - INT32_MIN) % 2**32 + INT32_MIN


class EmulatedKhepera:
    """Robot `index` of a khepera_sim Simulator behind the Khepera II protocol."""

    def __init__(
        self,
        sim,
        index: int = 0,
        seed: int = 0,
        bios_version: str = BIOS_VERSION,
        protocol_version: str = PROTOCOL_VERSION,
    ):
        if not 0 <= index < sim.n_robots:
            raise ValueError(f"robot index {index} out of range: the simulator has {sim.n_robots} robot(s)")
        self.sim, self.index = sim, index
        self.lock = threading.RLock()
        self.rng = np.random.default_rng(seed)
        self.versions = (bios_version, protocol_version)
        self.leds = [0, 0]
        self.speed_pid = (3800, 800, 100)
        self.position_pid = (3000, 20, 4000)
        self.profile = (20, 64, 20, 64)
        self.bus = bytearray(256)
        self.mode = "speed"  # or "position"
        self.position_target = None
        self._last_counts = self.encoders()
        self.measured_speed = (0, 0)
        self.commands = 0

    # --- state read-outs -----------------------------------------------------------
    @property
    def robot(self):
        return self.sim.robots[self.index]

    def encoders(self) -> tuple[int, int]:
        return tuple(wrap_int32(v) for v in self.robot.encoders)

    def proximity(self) -> tuple:
        return tuple(int(v) for v in self.robot.proximity)

    def command(self) -> tuple:
        return tuple(int(v) for v in np.rint(self.robot.command_units))

    def snapshot(self) -> dict:
        with self.lock:
            r = self.robot
            return dict(
                time_s=self.sim.time_s,
                step=self.sim.step_count,
                command=self.command(),
                encoders=self.encoders(),
                proximity=self.proximity(),
                pose=[float(p) for p in r.pose],
                leds=list(self.leds),
                mode=self.mode,
            )

    # --- time ---------------------------------------------------------------------
    def step(self):
        with self.lock:
            if self.mode == "position":
                self._drive_to_target()
            self.sim.step()
            counts = self.encoders()
            # pulses per step -> pulses per 10 ms
            scale = self.sim.model.pulse_period_s / self.sim.control_period_s
            self.measured_speed = tuple(int(round((c - p) * scale)) for c, p in zip(counts, self._last_counts))
            self._last_counts = counts

    def _drive_to_target(self):
        enc = self.robot.encoder_pulses
        pulses_per_unit = self.sim.control_period_s / self.sim.model.pulse_period_s
        speeds = []
        for i, maxv in enumerate((self.profile[0], self.profile[2])):
            remaining = self.position_target[i] - enc[i]
            speeds.append(float(np.clip(np.rint(remaining / pulses_per_unit), -maxv, maxv)))
        self.sim.set_command(self.index, *speeds)

    # --- protocol -----------------------------------------------------------------
    def handle(self, line: bytes) -> bytes | None:
        """The reply to one command line (without or with its terminator); None for a blank line."""
        if not line.strip(b"\r\n "):
            return None
        try:
            letter, args = parse_command(line)
        except KeyError:
            return encode_error("Command not found")
        except GarbageReply:
            return encode_error("Command not found")
        except ValueError:
            return encode_error("Protocol error")
        with self.lock:
            self.commands += 1
            return getattr(self, f"_cmd_{letter}")(*args)

    def _set_speed(self, left, right):
        self.mode, self.position_target = "speed", None
        self.sim.set_command(self.index, float(left), float(right))

    def _cmd_A(self, kp, ki, kd):
        self.speed_pid = (kp, ki, kd)
        return encode_reply("a")

    def _cmd_B(self):
        return encode_reply("b", *self.versions)

    def _cmd_C(self, left, right):
        self.mode, self.position_target = "position", (left, right)
        return encode_reply("c")

    def _cmd_D(self, left, right):
        self._set_speed(left, right)
        return encode_reply("d")

    def _cmd_E(self):
        return encode_reply("e", *(max(-SPEED_MAX, min(SPEED_MAX, v)) for v in self.measured_speed))

    def _cmd_F(self, kp, ki, kd):
        self.position_pid = (kp, ki, kd)
        return encode_reply("f")

    def _cmd_G(self, left, right):
        self.robot.encoder_pulses = np.array([left, right], dtype=float)
        self._last_counts = (left, right)
        return encode_reply("g")

    def _cmd_H(self):
        return encode_reply("h", *self.encoders())

    def _cmd_I(self, channel):
        return encode_reply("i", ADC_VALUES[channel])

    def _cmd_J(self, max_l, acc_l, max_r, acc_r):
        self.profile = (max_l, acc_l, max_r, acc_r)
        return encode_reply("j")

    def _cmd_K(self):
        if self.mode == "position":
            enc = self.encoders()
            at = [int(abs(t - e) < 1) for t, e in zip(self.position_target, enc)]
            err = [min(65535, abs(t - e)) for t, e in zip(self.position_target, enc)]
            return encode_reply("k", at[0], 1, err[0], at[1], 1, err[1])
        return encode_reply("k", 0, 0, 0, 0, 0, 0)

    def _cmd_L(self, led, action):
        self.leds[led] = 1 - self.leds[led] if action == 2 else action
        return encode_reply("l")

    def _cmd_N(self):
        return encode_reply("n", *self.proximity())

    def _cmd_O(self):
        values = np.clip(np.rint(AMBIENT_DARK + AMBIENT_SD * self.rng.standard_normal(8)), 0, PROXIMITY_MAX)
        return encode_reply("o", *(int(v) for v in values))

    def _cmd_P(self, left, right):
        self._set_speed(round(left * SPEED_MAX / 255), round(right * SPEED_MAX / 255))
        return encode_reply("p")

    def _cmd_R(self, address):
        return encode_reply("r", self.bus[address])

    def _cmd_T(self, turret_id, text):
        return encode_error(f"No turret {turret_id}")

    def _cmd_W(self, data, address):
        self.bus[address] = data
        return encode_reply("w")
