"""Declared, validated node parameters from one table per node.

Each ParamSpec names a default, a description, a check (returns an error text or None)
and whether it may change while the node runs. declare_all() declares them, refuses
start-up overrides that are unknown or invalid (ParameterError, which the node's main()
turns into a clear message and exit code 2), and installs an on-set callback that rejects
invalid runtime changes with a reason naming the parameter and the value.

What counts as unknown, as a ROS user expects it:
- parameters rclpy declares itself (use_sim_time, start_type_description_service, and
  qos_overrides.* for endpoints that take them) are accepted, so that `ros2 param dump`
  output loads back with --params-file;
- a parameter given to this node by name (`-p NAME:=VALUE` on its command line, or under
  its own name in a params file) that it does not declare is an error;
- one from a shared section of a params file (`/**:`, `/*:`, ...) that this node does not
  declare is meant for other nodes: a warning, and the node starts.
An integer given for a double parameter (`-p speed_limit:=10`, or an INTEGER value from a
`ros2 param set` of any client) is taken as that double, as rclcpp-based tools expect.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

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


_HELP_MODE = False  # set by node_main.run_node for `--help`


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
    empty_type: Any = None  # rclpy Parameter.Type for a default of [] (type can't be inferred)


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


# Names rclpy declares on an endpoint created with QoS overriding options: accepted as ROS's own.
ROS_OWN_PREFIXES = ("qos_overrides.",)

_command_line: list | None = None  # set by node_main.run_node; None: sys.argv


def set_command_line(argv):
    """The command line the node's process was started with (run_node's args); declare_all
    reads it to tell parameters given by name from those of a shared params section."""
    global _command_line
    _command_line = None if argv is None else list(argv)


def split_ros_args(argv):
    """(user arguments, ROS arguments) of argv[1:]; ROS arguments follow --ros-args up to --."""
    user, ros, inside = [], [], False
    for a in argv[1:]:
        if a == "--ros-args":
            inside = True
        elif a == "--" and inside:
            inside = False
        elif inside:
            ros.append(a)
        else:
            user.append(a)
    return user, ros


def _flatten(params: dict, prefix="") -> set:
    """Parameter names of a ros__parameters mapping: nested mappings are dotted names."""
    names: set[str] = set()
    for key, value in params.items():
        name = f"{prefix}{key}"
        names |= _flatten(value, f"{name}.") if isinstance(value, dict) else {name}
    return names


def _sections(data, path=""):
    """(node key, parameter names) of each ros__parameters section of a params file's
    data; nested namespaces (`ns: {node: {ros__parameters: ...}}`) joined with '/'."""
    if not isinstance(data, dict):
        return
    for key, value in data.items():
        if not isinstance(value, dict):
            continue
        key_path = f"{path}/{key}"
        if isinstance(value.get("ros__parameters"), dict):
            yield key_path, _flatten(value["ros__parameters"])
        yield from _sections({k: v for k, v in value.items() if k != "ros__parameters"}, key_path)


def _normal_key(key: str) -> str:
    return "/" + "/".join(part for part in key.split("/") if part)


def explicit_names(ros_args, node_fqn: str) -> set:
    """Parameter names given to the node `node_fqn` by name: `-p [NODE:]NAME:=VALUE` and
    names under its own (wildcard-free) name in a --params-file. A section whose name holds
    a '*' (`/**`) is shared by every node of the command line: what it gives is not 'by name'."""
    import yaml

    names = set()
    for i, arg in enumerate(ros_args[:-1]):
        rule = ros_args[i + 1]
        if arg in ("-p", "--param"):
            target, _sep, name = rule.partition(":=")[0].rpartition(":")
            if "*" not in target:
                names.add(name)
        elif arg == "--params-file":
            try:
                with open(rule, encoding="utf-8") as f:
                    data = yaml.safe_load(f)
            except (OSError, ValueError, yaml.YAMLError):
                continue  # said by node_main.params_file_problem before rclpy starts
            for key, params in _sections(data):
                if "*" not in key and _normal_key(key) == node_fqn:
                    names |= params
    return names


def _ros_args_of_process():
    return split_ros_args(sys.argv if _command_line is None else _command_line)[1]


def _refuse_unknown(node, by_name: dict):
    """ParameterError for an override given to this node by name that it does not declare;
    a warning for one from a shared params section (meant for other nodes)."""
    overrides = getattr(node, "_parameter_overrides", {})
    unknown = sorted(
        n for n in overrides if n not in by_name and not node.has_parameter(n) and not n.startswith(ROS_OWN_PREFIXES)
    )
    if not unknown:
        return
    fqn = node.get_fully_qualified_name()
    named = explicit_names(_ros_args_of_process(), fqn)
    refused = [n for n in unknown if n in named]
    if refused:
        raise ParameterError(f"unknown parameter(s) {refused} for node '{node.get_name()}'; known: {sorted(by_name)}")
    node.get_logger().warning(
        f"ignoring parameter(s) {unknown} from a shared params section (a node name with "
        f"'*', e.g. /**): node '{fqn}' does not declare them"
    )


def _declared_type(spec: ParamSpec):
    if spec.empty_type is not None and not spec.default:
        return spec.empty_type
    return Parameter.Type.from_parameter_value(spec.default)


def as_declared_type(param: Parameter, declared) -> Parameter:
    """`param` with an integer value (or integer array) turned into the double (array) that
    `declared` (a Parameter.Type) asks for; any other parameter unchanged."""
    t = Parameter.Type
    if declared == t.DOUBLE and param.type_ == t.INTEGER:
        return Parameter(param.name, t.DOUBLE, float(param.value))
    if declared == t.DOUBLE_ARRAY and param.type_ == t.INTEGER_ARRAY:
        return Parameter(param.name, t.DOUBLE_ARRAY, [float(v) for v in param.value])
    return param


class UndeclaredParameter(ParameterNotDeclaredException):
    """rclpy's own exception (its parameter service turns it into the reply's reason) with a
    message that names the parameter: rclpy's says "undeclared parameter(s): []"."""

    def __init__(self, name: str, node_fqn: str):
        Exception.__init__(
            self,
            f"parameter '{name}' is not declared by node '{node_fqn}' "
            f"(`ros2 param list {node_fqn}` shows those it has)",
        )


def _pre_set(node):
    """rclpy's pre-set callback: refuse an undeclared name, naming it; an integer for a double
    parameter becomes that double (ros2cli sends `param set NODE x 10` as an integer)."""

    def pre_set(params):
        out = []
        for p in params:
            if not node.has_parameter(p.name):
                if node._allow_undeclared_parameters:
                    out.append(p)
                    continue
                raise UndeclaredParameter(p.name, node.get_fully_qualified_name())
            out.append(as_declared_type(p, Parameter.Type(node.describe_parameter(p.name).type)))
        return out

    return pre_set


def _declare(node, spec: ParamSpec):
    """The start-up value of one spec (an integer override of a double taken as the double)."""
    overrides = getattr(node, "_parameter_overrides", {})
    if spec.name in overrides and overrides[spec.name].type_ in (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
        overrides[spec.name] = as_declared_type(overrides[spec.name], _declared_type(spec))
    try:
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
        if spec.empty_type is not None and not spec.default:
            value = node.declare_parameter(spec.name, spec.empty_type, descriptor).value
            return [] if value is None else list(value)
        value = node.declare_parameter(spec.name, spec.default, descriptor).value
    except Exception as exc:  # rclpy raises its own type errors for a wrong override type
        raise ParameterError(f"parameter '{spec.name}': {exc}") from None
    if value is None and isinstance(spec.default, (list, tuple)):
        value = []  # `-p name:=[]` comes as a value of no type: an empty list
    return value


def declare_all(node, specs: list[ParamSpec], on_change: Callable[[dict], str | None] | None = None) -> dict:
    """Declare every spec on node; return {name: value}. Raises ParameterError at start-up."""
    if _HELP_MODE:
        raise HelpRequested(node.get_name(), specs)
    by_name = {s.name: s for s in specs}
    _refuse_unknown(node, by_name)
    values = {}
    for spec in specs:
        value = _declare(node, spec)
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

    node.add_pre_set_parameters_callback(_pre_set(node))
    node.add_on_set_parameters_callback(on_set)
    return values
