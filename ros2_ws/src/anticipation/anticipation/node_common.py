"""What the anticipation package's nodes share: parameter checks and stamp conversions."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from khepera_common.profiles import PROFILES, get_profile


def name_check(v):
    return None if v and v.replace("_", "").isalnum() else f"must be a plain name, got {v!r}"


def profile_check(v):
    return None if v in PROFILES else f"must be a calibration profile ({', '.join(sorted(PROFILES))}), got {v!r}"


def control_period(p) -> float:
    """The control period, s: the explicit `control_period_s` parameter when > 0, else the
    `profile`'s (the sim node's profile sets its step; the driver's default is 0.1 s)."""
    return float(p["control_period_s"]) if p["control_period_s"] > 0 else get_profile(p["profile"]).control_period_s


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
