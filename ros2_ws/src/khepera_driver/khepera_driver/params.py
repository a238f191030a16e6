"""Declared, validated node parameters: one table per node, one checker per parameter.

    SPECS = (ParamSpec("speed_limit", 20.0, "wheel speed limit, units", number(0, 127)), ...)
    values = declare_all(node, SPECS)            # ConfigError: unknown override / bad value
    node.add_on_set_parameters_callback(on_set_callback(SPECS, apply))

Every parameter is declared with a default and a description. Types are checked here,
not by rclpy, so the messages are ours and an integer is accepted where a float is
meant (`-p speed_limit:=20`). Unknown overrides at start-up raise ConfigError naming
them and the known names; the node's main() turns ConfigError into exit code 2.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

ROS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
BUILTIN = {"use_sim_time"}


class ConfigError(ValueError):
    """A parameter problem at start-up (the node exits with code 2)."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    check: Callable[[Any], Any]          # value -> normalised value, ValueError saying what is wrong
    read_only: bool = False


# --- checkers -------------------------------------------------------------------------
def number(lo=-math.inf, hi=math.inf, lo_open=False):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"must be a number, got {v!r} ({type(v).__name__})")
        v = float(v)
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            left = "(" if lo_open else "["
            raise ValueError(f"must be a finite number in {left}{lo:g}, {hi:g}], got {v!r}")
        return v
    return check


def integer(lo, hi):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ValueError(f"must be an integer in [{lo}, {hi}], got {v!r}")
        return int(v)
    return check


def choice(*options):
    def check(v):
        if v not in options:
            raise ValueError(f"must be one of {', '.join(repr(o) for o in options)}, got {v!r}")
        return v
    return check


def boolean(v):
    if not isinstance(v, bool):
        raise ValueError(f"must be true or false, got {v!r}")
    return v


def text(allow_empty=True):
    def check(v):
        if not isinstance(v, str) or (not allow_empty and not v):
            raise ValueError(f"must be a{'' if allow_empty else ' non-empty'} string, got {v!r}")
        return v
    return check


def one_robot_name(v):
    """robot_names as the driver takes it: a list of exactly one valid name."""
    names = list(v) if isinstance(v, (list, tuple)) else None
    if names is None or len(names) != 1:
        raise ValueError(f"the driver serves exactly one robot: give one name, e.g. ['khepera'], got {v!r}")
    if not isinstance(names[0], str) or not ROS_NAME.match(names[0]):
        raise ValueError(f"robot name must be a valid ROS name (letters, digits, _), got {names[0]!r}")
    return names


# --- declaration ----------------------------------------------------------------------
def declare_all(node, specs) -> dict:
    """Declare every spec; check overrides and initial values. Returns {name: value}."""
    known = {s.name for s in specs}
    unknown = sorted(set(node._parameter_overrides) - known - BUILTIN)
    if unknown:
        raise ConfigError(f"unknown parameter(s) {', '.join(unknown)} for node {node.get_name()}; "
                          f"known: {', '.join(sorted(known))}")
    values, errors = {}, []
    for s in specs:
        desc = ParameterDescriptor(description=s.description, read_only=s.read_only, dynamic_typing=True)
        value = node.declare_parameter(s.name, s.default, desc).value
        try:
            values[s.name] = s.check(value)
        except ValueError as e:
            errors.append(f"{s.name} {e}")
    if errors:
        raise ConfigError("invalid parameter(s): " + "; ".join(errors))
    return values


def on_set_callback(specs, apply: Callable[[dict], None]):
    """An on-set-parameters callback: checks each value, then apply({name: value}).

    apply() may raise ValueError for checks that involve several parameters; the change
    is then refused with that message and nothing is applied.
    """
    by_name = {s.name: s for s in specs}

    def callback(params):
        changes = {}
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                if p.name in BUILTIN:
                    continue
                return SetParametersResult(successful=False, reason=f"unknown parameter {p.name}")
            try:
                changes[p.name] = spec.check(p.value)
            except ValueError as e:
                return SetParametersResult(successful=False, reason=f"{p.name} {e}")
        try:
            apply(changes)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    return callback
