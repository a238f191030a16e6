"""Declared, validated node parameters from one table per node.

Each ParamSpec names a default, a description, a check (returns an error text or None)
and whether it may change while the node runs. declare_all() declares them, refuses
start-up overrides that are unknown or invalid (ParameterError, which the node's main()
turns into a clear message and exit code 2), and installs an on-set callback that rejects
invalid runtime changes with a reason naming the parameter and the value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

EXIT_BAD_PARAMETER = 2


class ParameterError(ValueError):
    pass


class HelpRequested(BaseException):
    """Raised by declare_all() while a node is built for `--help` only: carries the node's
    parameter table so that run_node() prints it before anything else of the node starts.
    A BaseException so that a node's own `except Exception` can't swallow it."""

    def __init__(self, node_name: str, specs):
        super().__init__(node_name)
        self.node_name, self.specs = node_name, list(specs)


_HELP_MODE = False     # set by node_main.run_node for `--help`


def set_help_mode(on: bool):
    global _HELP_MODE
    _HELP_MODE = bool(on)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    check: Callable[[Any], str | None] = lambda v: None
    read_only: bool = False
    empty_type: Any = None     # rclpy Parameter.Type for a default of [] (type can't be inferred)


def finite_range(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"must be a finite number, got {v!r}"
        if (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi):
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            return f"must be in {left}{lo}, {hi}{right}, got {v!r}"
        return None
    return check


def int_range(lo, hi):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            return f"must be an integer in [{lo}, {hi}], got {v!r}"
        return None
    return check


def declare_all(node, specs: list[ParamSpec], on_change: Callable[[dict], str | None] | None = None) -> dict:
    """Declare every spec on node; return {name: value}. Raises ParameterError at start-up."""
    if _HELP_MODE:
        raise HelpRequested(node.get_name(), specs)
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(by_name) - {"use_sim_time"})
    if unknown:
        raise ParameterError(f"unknown parameter(s) {unknown} for node '{node.get_name()}'; "
                             f"known: {sorted(by_name)}")
    values = {}
    for spec in specs:
        try:
            descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
            if spec.empty_type is not None and not spec.default:
                value = node.declare_parameter(spec.name, spec.empty_type, descriptor).value
                value = [] if value is None else list(value)
            else:
                value = node.declare_parameter(spec.name, spec.default, descriptor).value
                if value is None and isinstance(spec.default, (list, tuple)):
                    value = []          # `-p name:=[]` comes as a value of no type: an empty list
        except Exception as exc:   # rclpy raises its own type errors for a wrong override type
            raise ParameterError(f"parameter '{spec.name}': {exc}") from None
        error = spec.check(value)
        if error:
            raise ParameterError(f"parameter '{spec.name}' {error}")
        values[spec.name] = value

    def on_set(params):
        changes = {}
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            error = spec.check(p.value)
            if error:
                return SetParametersResult(successful=False, reason=f"parameter '{p.name}' {error}")
            changes[p.name] = p.value
        if on_change is not None and changes:
            error = on_change(changes)
            if error:
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values
