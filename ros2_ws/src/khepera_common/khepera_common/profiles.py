"""Calibration profiles: the thesis-silent constants of the simulated robot, in one place.

The thesis (Hartland 2010, ch. 3 and appendix A.1) gives no time step, no metres per
speed unit, no noise magnitudes, no IR range and does not say whether a "visited region"
is the one under the robot's centre or under its body (doc/fidelity.md, §A).
A profile names one choice of all of them:

  control_period_s, substeps   distance per step: a speed unit is 8 mm/s (the Khepera II's
                               own unit), so one step at full speed 20 moves 20 * 8 mm/s * dt
  coverage                     "centre": the grid cell holding the robot centre is explored;
                               "footprint": every cell the robot's disc overlaps
  ir_range_scale               the manual's IR curve with its distances times this factor
  ir_sd, wheel_sd_units,       Gaussian noise (IR, sensor values; executed wheel speed per
  ir_floor                     step, speed units) and the no-obstacle IR reading
  commands                     "integer" (the robot and the controller's output conversion
                               run integers, thesis §3.3.4) or "float" (§3.3.4's
                               floating-point runs: commands executed as they are)
  rounding                     how a float becomes an integer command: "rint" (round half
                               to even) or "trunc" (towards zero, a Java (int) cast)

Profiles:
  khepera_ii  the physical Khepera II path, exactly the constants of khepera_common.model
              (the default of the sim node and of the driver side);
  thesis      calibrated on the undisturbed results of chapter 3 (Tables 3.1, 3.2 and the
              §3.5 anticipation error); the measurements behind it are in the khepera_sim
              README ("Calibration profile").

The simulator, the batch engine and the sim node take a profile (or its name) and read
everything above from it; `command_mode` ("rint" | "trunc" | "float") is what their step
functions apply to each command.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from .model import CONTROL_PERIOD_S, DEFAULT_MODEL, DEFAULT_NOISE, PHYSICS_SUBSTEPS, KheperaModel, NoiseModel

COVERAGE_MODES = ("centre", "footprint")
COMMAND_KINDS = ("integer", "float")
ROUNDING_MODES = ("rint", "trunc")
COMMAND_MODES = ("rint", "trunc", "float")  # what a step function applies
COMMAND_MODE_CODE = {"rint": 0, "trunc": 1, "float": 2}


class ProfileError(ValueError):
    """An unknown profile name or an invalid profile value; the message names it."""


@dataclass(frozen=True)
class Profile:
    name: str
    control_period_s: float = CONTROL_PERIOD_S
    substeps: int = PHYSICS_SUBSTEPS
    coverage: str = "centre"
    ir_range_scale: float = 1.0
    ir_sd: float = DEFAULT_NOISE.ir_sd
    wheel_sd_units: float = DEFAULT_NOISE.wheel_sd_units
    ir_floor: float = DEFAULT_NOISE.ir_floor
    commands: str = "integer"
    rounding: str = "rint"
    description: str = ""

    def __post_init__(self):
        def bad(field, why):
            raise ProfileError(f"profile '{self.name}': {field} {why}")

        if not (
            isinstance(self.control_period_s, (int, float))
            and math.isfinite(self.control_period_s)
            and 0 < self.control_period_s <= 1.0
        ):
            bad("control_period_s", f"must be in (0, 1] s, got {self.control_period_s!r}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            bad("substeps", f"must be an integer in [1, 100], got {self.substeps!r}")
        if self.coverage not in COVERAGE_MODES:
            bad("coverage", f"must be one of {COVERAGE_MODES}, got {self.coverage!r}")
        if not (isinstance(self.ir_range_scale, (int, float)) and 0.1 <= self.ir_range_scale <= 10):
            bad("ir_range_scale", f"must be in [0.1, 10], got {self.ir_range_scale!r}")
        if self.commands not in COMMAND_KINDS:
            bad("commands", f"must be one of {COMMAND_KINDS}, got {self.commands!r}")
        if self.rounding not in ROUNDING_MODES:
            bad("rounding", f"must be one of {ROUNDING_MODES}, got {self.rounding!r}")
        try:
            self.noise()
        except ValueError as exc:
            bad("noise", str(exc))

    # --- what the engines read ------------------------------------------------------
    def model(self, base: KheperaModel = DEFAULT_MODEL) -> KheperaModel:
        """The robot model: `base` with the IR curve's distances scaled by ir_range_scale."""
        if self.ir_range_scale == 1.0:
            return base
        return replace(base, ir_curve_distance_m=tuple(d * self.ir_range_scale for d in base.ir_curve_distance_m))

    def noise(self) -> NoiseModel:
        return NoiseModel(
            ir_sd=float(self.ir_sd), wheel_sd_units=float(self.wheel_sd_units), ir_floor=float(self.ir_floor)
        )

    @property
    def command_mode(self) -> str:
        """'float', or the rounding mode of integer commands."""
        return "float" if self.commands == "float" else self.rounding

    def coverage_radius_m(self, model: KheperaModel | None = None) -> float:
        """0 for centre coverage, the body radius for footprint coverage."""
        return (model or self.model()).body_radius_m if self.coverage == "footprint" else 0.0

    @property
    def step_m_at_20(self) -> float:
        """Distance covered in one step at the thesis' top speed of 20 units, m."""
        return 20 * DEFAULT_MODEL.speed_unit_m_s * self.control_period_s

    def engine_kwargs(self) -> dict:
        """Keyword arguments of Simulator / BatchEngine / run_episodes for this profile."""
        return dict(
            model=self.model(),
            noise=self.noise(),
            control_period_s=float(self.control_period_s),
            substeps=int(self.substeps),
            command_mode=self.command_mode,
        )

    def with_changes(self, **changes) -> "Profile":
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)


KHEPERA_II = Profile(
    "khepera_ii",
    description="the physical Khepera II: khepera_common.model's constants (0.1 s step, 8 mm/s per unit, "
    "IR sd 10, wheel sd 0.1 unit, integers rounded half to even, centre coverage)",
)

# Chosen on the undisturbed chapter-3 results only (khepera_sim README, "Calibration
# profiles"): 4 cm per step at speed 20 (doc/fidelity.md §B: dt 0.25 s brings Table 3.1's
# magnitudes), near noise-free wheels so that the §3.5 anticipation error reaches the
# thesis' 1e-8 order and the heading noise stays under Algorithm 3.1's eps, and the
# thesis' integer commands (§3.3.4), rounded half to even; alpha is in speed units, so a
# one-unit correction survives the rounding (anticipation/correction.py). Float commands
# (§3.3.4's other runs) are a profile field away: commands="float".
THESIS = Profile(
    "thesis",
    control_period_s=0.25,
    coverage="centre",
    ir_sd=10.0,
    wheel_sd_units=0.0005,
    commands="integer",
    rounding="rint",
    description="calibrated on Tables 3.1/3.2 and the §3.5 anticipation error (khepera_sim README)",
)

PROFILES = {p.name: p for p in (KHEPERA_II, THESIS)}
DEFAULT_PROFILE = "khepera_ii"


def get_profile(profile: "Profile | str | None" = None) -> Profile:
    """A Profile from itself, its name, or None (the default, khepera_ii)."""
    if profile is None:
        return PROFILES[DEFAULT_PROFILE]
    if isinstance(profile, Profile):
        return profile
    if isinstance(profile, str) and profile in PROFILES:
        return PROFILES[profile]
    raise ProfileError(f"unknown profile {profile!r}; known: {', '.join(sorted(PROFILES))}")


def resolve_engine_args(
    profile=None, model=None, noise=None, control_period_s=None, substeps=None, command_mode=None
) -> dict:
    """The engine settings: from `profile` (default khepera_ii), with any argument that is
    given explicitly (not None) taking its place. Used by Simulator, BatchEngine and
    run_episodes so that a profile and explicit constants combine the same way in all three."""
    base = get_profile(profile).engine_kwargs()
    given = dict(
        model=model, noise=noise, control_period_s=control_period_s, substeps=substeps, command_mode=command_mode
    )
    out = {k: (base[k] if v is None else v) for k, v in given.items()}
    if out["command_mode"] not in COMMAND_MODES:
        raise ProfileError(f"command_mode must be one of {COMMAND_MODES}, got {out['command_mode']!r}")
    return out


def quantise(command, mode: str = "rint"):
    """What the robot executes of a command (speed units): rint (half to even), trunc
    (towards zero) or the float itself (thesis §3.3.4)."""
    c = np.asarray(command, dtype=float)
    if mode == "rint":
        return np.rint(c)
    if mode == "trunc":
        return np.trunc(c)
    if mode == "float":
        return c
    raise ProfileError(f"command_mode must be one of {COMMAND_MODES}, got {mode!r}")
