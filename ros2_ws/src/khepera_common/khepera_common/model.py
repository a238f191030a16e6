"""The Khepera II robot model: every physical constant of the simulated robot, in one place.

Sources: the K-Team Khepera II manual v1.1, sections 3.1.6-3.1.8 and 6.2, and what other
sources give where it is silent or they differ (doc/khepera_ii.md, at the repository's
root); the thesis (Hartland 2010, section 3.3.4: integer wheel commands in [-20, 20]).
Everything here is SI (metres, seconds, radians) except where the robot speaks its own
units (speed units, encoder pulses, 10-bit sensor values), which the names say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEG = math.pi / 180.0

# Proximity sensor directions, counter-clockwise from the heading, in the robot's read-out
# order (left, front-left, front, front, front-right, right, rear right, rear left).
IR_ANGLES_DEG = (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, -170.0, 170.0)

# Manual section 3.1.8: reading vs distance to a white paper target, (value, mm).
IR_CURVE = (
    (1023, 8),
    (1000, 10),
    (450, 20),
    (275, 30),
    (190, 40),
    (150, 50),
    (125, 60),
    (110, 70),
    (100, 80),
    (90, 90),
    (80, 100),
)


@dataclass(frozen=True)
class KheperaModel:
    """Geometry, drive and sensor constants of one Khepera II.

    Choices where the sources are silent or disagree are the defaults below, and are
    listed in the package README.
    """

    body_radius_m: float = 0.035  # 70 mm diameter
    height_m: float = 0.030
    mass_kg: float = 0.080
    wheel_base_m: float = 0.053  # sources give 51.6-56 mm; K-Team's 53 mm
    speed_unit_m_s: float = 0.008  # 1 unit = 1 pulse / 10 ms = 8 mm/s
    pulse_m: float = 0.00008  # 0.08 mm per encoder pulse
    pulse_period_s: float = 0.010  # a speed unit counts pulses per 10 ms
    protocol_speed_limit: int = 127  # the robot's own limit on D,l,r
    ir_angles_rad: tuple = tuple(a * DEG for a in IR_ANGLES_DEG)
    # The sensor's ~30 degree aperture, sampled by three rays (as Enki does).
    ir_ray_offsets_rad: tuple = (-15.0 * DEG, 0.0, 15.0 * DEG)
    ir_curve_value: tuple = tuple(float(v) for v, _ in IR_CURVE)
    ir_curve_distance_m: tuple = tuple(d / 1000.0 for _, d in IR_CURVE)
    ir_max_value: int = 1023
    camera_height_m: float = 0.050  # turret camera lens above the floor

    @property
    def ir_range_m(self) -> float:
        """Beyond the last point of the manual's curve nothing is reflected back."""
        return self.ir_curve_distance_m[-1]

    @property
    def ir_sensor_positions(self) -> np.ndarray:
        """(8, 2) sensor positions in the body frame, m: on the body edge at their angle."""
        a = np.asarray(self.ir_angles_rad)
        return self.body_radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)

    def units_to_m_s(self, units):
        return np.asarray(units, dtype=float) * self.speed_unit_m_s

    def twist_to_units(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
        """cmd_vel (v, omega) -> wheel speeds in units: v_l,r = (2v -/+ omega L) / 2."""
        half = 0.5 * omega_rad_s * self.wheel_base_m
        return ((v_m_s - half) / self.speed_unit_m_s, (v_m_s + half) / self.speed_unit_m_s)

    def units_to_twist(self, left_units: float, right_units: float) -> tuple[float, float]:
        vl = left_units * self.speed_unit_m_s
        vr = right_units * self.speed_unit_m_s
        return 0.5 * (vl + vr), (vr - vl) / self.wheel_base_m

    def pulses_per_step(self, units, dt_s: float):
        """Encoder pulses a wheel turning at `units` counts in dt_s."""
        return np.asarray(units, dtype=float) * (dt_s / self.pulse_period_s)


@dataclass(frozen=True)
class NoiseModel:
    """Gaussian noise of the simulated robot (thesis appendix A.1: sampled on real robots).

    ir_sd: sd of each proximity reading, in sensor values (0..1023 scale).
    wheel_sd_units: sd of each executed wheel speed per control step, speed units.
    ir_floor: reading with no obstacle in range (manual: about 100, adjustable 10-200).
    """

    ir_sd: float = 10.0
    wheel_sd_units: float = 0.1
    ir_floor: float = 100.0

    def __post_init__(self):
        for name in ("ir_sd", "wheel_sd_units"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"noise {name} must be a finite number >= 0, got {value!r}")
        if not (10.0 <= self.ir_floor <= 200.0):
            raise ValueError(f"noise ir_floor must be in [10, 200] (manual 3.1.8), got {self.ir_floor!r}")


# Simulation timing: one control step is what a controller sees (sensors in, command
# out); physics runs in substeps inside it. 100 ms matches the 10 Hz at which drivers
# poll a real Khepera II over serial; 10 ms substeps match the robot's motor loop.
CONTROL_PERIOD_S = 0.1
# The contact definition both engines share (khepera_sim.simulator.contact_flag and the
# batch kernels): a commanded move is a contact when it would end deeper in an obstacle than
# the robot already is by more than this, in metres (floating-point slack, not physics).
CONTACT_TOLERANCE_M = 1e-9
PHYSICS_SUBSTEPS = 10

DEFAULT_MODEL = KheperaModel()
DEFAULT_NOISE = NoiseModel()


@dataclass(frozen=True)
class CameraModel:
    """The turret colour camera (thesis 4.5: 320x240)."""

    width: int = 320
    height: int = 240
    hfov_rad: float = 60.0 * DEG
    max_depth_m: float = 10.0

    def __post_init__(self):
        if self.width < 8 or self.height < 8 or self.width > 4096 or self.height > 4096:
            raise ValueError(f"camera size must be 8..4096 pixels a side, got {self.width}x{self.height}")
        if not (0 < self.hfov_rad < math.pi):
            raise ValueError(f"camera hfov must be in (0, pi) rad, got {self.hfov_rad!r}")

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width / math.tan(0.5 * self.hfov_rad)
