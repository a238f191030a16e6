"""The simulator node's parameters: one table, with defaults, checks and descriptions.
(The README's parameter table is this table.)"""

from __future__ import annotations

import math
import pathlib

from rclpy.parameter import Parameter

from khepera_common.model import CONTROL_PERIOD_S, PHYSICS_SUBSTEPS
from khepera_common.node_params import ParamSpec, finite_range, int_range
from khepera_common.profiles import PROFILES, Profile, get_profile
from khepera_common.world import WorldError, load_world

DISTURBANCE_PARAMS = {  # node parameter -> Disturbance field
    "offset_left": "offset_left_units",
    "offset_right": "offset_right_units",
    "wear_left": "wear_left_units",
    "wear_right": "wear_right_units",
    "wear_tau_s": "wear_tau_s",
    "wear_time_to_threshold_s": "wear_time_to_threshold_s",
    "kick_rate_hz": "kick_rate_hz",
    "kick_heading_sd_rad": "kick_heading_sd_rad",
    "kick_slide_sd_m": "kick_slide_sd_m",
}


# Node parameters a calibration profile supplies -> Profile field. The profile's value is
# used unless the parameter is set explicitly at start-up (a launch/--ros-args override).
PROFILE_PARAMS = {
    "control_period_s": "control_period_s",
    "physics_substeps": "substeps",
    "ir_noise_sd": "ir_sd",
    "wheel_noise_sd": "wheel_sd_units",
    "ir_floor": "ir_floor",
}


def _profile_check(v):
    return None if v in PROFILES else f"must be a calibration profile ({', '.join(sorted(PROFILES))}), got {v!r}"


def apply_profile(p: dict, overridden) -> tuple[Profile, dict]:
    """(the profile with the explicitly set parameters in it, the parameter values with
    the profile's in place of the defaults of the parameters not set explicitly)."""
    base = get_profile(p["profile"])
    changes = {field: p[name] for name, field in PROFILE_PARAMS.items() if name in overridden}
    profile = base.with_changes(**changes) if changes else base
    values = dict(p, **{name: getattr(profile, field) for name, field in PROFILE_PARAMS.items()})
    return profile, values


def _world_check(v):
    try:
        load_world(v)
    except WorldError as exc:
        return f"is not a usable world: {exc}"
    return None


def _png_path_check(v):
    """The save_top_view service writes a PNG here: an image name OpenCV can encode, not a folder
    (cv2.imwrite raises on a name without an image extension)."""
    if not v.strip():
        return "must name a .png file, got an empty string"
    path = pathlib.Path(v)
    if path.is_dir():
        return f"is a folder; name a .png file (e.g. {str(path / 'top_view.png')!r}), got {v!r}"
    if path.suffix.lower() != ".png":
        return f"must name a .png file (the top view is saved as PNG), got {v!r}"
    return None


def _names_check(v):
    if not v:
        return "must name at least one robot, e.g. ['khepera'], got an empty list"
    if any(not n or not n.replace("_", "").isalnum() or n[0].isdigit() for n in v):
        return f"must be a non-empty list of names (letters, digits, _; not starting with a digit), got {v!r}"
    if len(set(v)) != len(v):
        return f"must not repeat a name, got {v!r}"
    return None


def _poses_check(v):
    if len(v) % 3 or any(not math.isfinite(x) for x in v):
        return f"must be finite numbers, 3 per robot (x m, y m, theta rad), got {list(v)!r}"
    return None


SIM_PARAMS = [
    ParamSpec(
        "profile",
        "khepera_ii",
        "calibration profile (khepera_common.profiles: khepera_ii, thesis); supplies "
        "control_period_s, physics_substeps, ir_noise_sd, wheel_noise_sd, ir_floor unless set explicitly, "
        "and the command execution (integer/float)",
        _profile_check,
        read_only=True,
    ),
    ParamSpec(
        "world",
        "thesis_maze",
        "bundled world name (thesis_maze, arena, go_forward) or YAML path",
        _world_check,
        read_only=True,
    ),
    ParamSpec(
        "robot_names", ["khepera"], "one namespace per robot; topics are <name>/...", _names_check, read_only=True
    ),
    ParamSpec(
        "start_poses",
        [],
        "x, y, theta per robot (m, m, rad); empty: the world's start",
        _poses_check,
        read_only=True,
        empty_type=Parameter.Type.DOUBLE_ARRAY,
    ),
    ParamSpec(
        "global_cmd_vel", True, "with one robot, also take Twist commands on /cmd_vel (stock teleop)", read_only=True
    ),
    ParamSpec("publish_tf", True, "publish /tf: world -> R/odom -> R/base_link each step", read_only=True),
    ParamSpec(
        "publish_markers", True, "publish sim/world_markers (latched) and R/ir_markers each step", read_only=True
    ),
    ParamSpec(
        "views_max_rate_hz",
        30.0,
        "most /tf and R/ir_markers messages per wall second; faster than real "
        "time, steps in between send none (at rtf 1 every step goes); 0 = every step",
        finite_range(0.0, 10000.0),
    ),
    ParamSpec("start_paused", False, "start paused (un-pause with the sim/pause service)", read_only=True),
    ParamSpec("seed", 0, "seed of every random draw (noise, kicks); used again on reset", int_range(0, 2**63 - 1)),
    ParamSpec(
        "real_time_factor", 1.0, "sim seconds per wall second; 0 = as fast as possible", finite_range(0.0, 1000.0)
    ),
    ParamSpec(
        "control_period_s",
        CONTROL_PERIOD_S,
        "one simulation step = one control period, s",
        finite_range(0.001, 1.0),
        read_only=True,
    ),
    ParamSpec(
        "physics_substeps", PHYSICS_SUBSTEPS, "pymunk steps per control period", int_range(1, 100), read_only=True
    ),
    ParamSpec(
        "speed_limit",
        20.0,
        "wheel commands are clamped to +-this, speed units (robot max 127)",
        finite_range(0.0, 127.0, lo_open=True),
    ),
    ParamSpec(
        "command_timeout_s",
        1.0,
        "stop the wheels when no command came for this long (sim time); 0 = never",
        finite_range(0.0, 3600.0),
    ),
    ParamSpec("ir_noise_sd", 10.0, "sd of each IR reading, sensor values", finite_range(0.0, 200.0)),
    ParamSpec("wheel_noise_sd", 0.1, "sd of each executed wheel speed per step, speed units", finite_range(0.0, 10.0)),
    ParamSpec("ir_floor", 100.0, "IR reading with no obstacle in range (manual: ~100)", finite_range(10.0, 200.0)),
    ParamSpec("camera_enabled", True, "render and publish the camera image each step"),
    ParamSpec("camera_width", 320, "camera image width, px", int_range(8, 4096), read_only=True),
    ParamSpec("camera_height", 240, "camera image height, px", int_range(8, 4096), read_only=True),
    ParamSpec(
        "camera_hfov_deg", 60.0, "camera horizontal field of view, degrees", finite_range(1.0, 179.0), read_only=True
    ),
    ParamSpec("top_view_rate_hz", 2.0, "top-down view image rate (wall clock), Hz; 0 = off", finite_range(0.0, 60.0)),
    ParamSpec(
        "top_view_px_per_m", 300.0, "top-down view scale, pixels per metre", finite_range(10.0, 5000.0), read_only=True
    ),
    ParamSpec(
        "top_view_path", "top_view.png", "where the save_top_view service writes the PNG (a .png name)", _png_path_check
    ),
    ParamSpec("offset_left", 0.0, "calibration offset added to the left wheel, speed units", finite_range(-127, 127)),
    ParamSpec("offset_right", 0.0, "calibration offset added to the right wheel, speed units", finite_range(-127, 127)),
    ParamSpec(
        "wear_left", 0.0, "left wheel wear at its threshold, speed units (negative: slower)", finite_range(-127, 127)
    ),
    ParamSpec("wear_right", 0.0, "right wheel wear at its threshold, speed units", finite_range(-127, 127)),
    ParamSpec(
        "wear_tau_s", 10.0, "time constant of the logarithmic wear growth, s", finite_range(0, 1e7, lo_open=True)
    ),
    ParamSpec(
        "wear_time_to_threshold_s",
        100.0,
        "time at which wear reaches its threshold, s",
        finite_range(0, 1e7, lo_open=True),
    ),
    ParamSpec("kick_rate_hz", 0.0, "mean rate of isolated kicks/slides, Hz", finite_range(0.0, 100.0)),
    ParamSpec("kick_heading_sd_rad", 0.2, "sd of a kick's heading jump, rad", finite_range(0.0, 3.2)),
    ParamSpec("kick_slide_sd_m", 0.005, "sd of a kick's sideways slide, m", finite_range(0.0, 0.5)),
]
