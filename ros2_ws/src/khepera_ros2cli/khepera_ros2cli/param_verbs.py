"""`ros2 param list | get | set | describe | dump | load` (ros2cli's output) over the
nodes' parameter services."""

from __future__ import annotations

import sys

from .base import CliError, UsageError, _cli, _discover, _print

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def _param_call(cli, node, srv_name, srv_type, request, timeout=5.0):
    client = cli.node.create_client(srv_type, f"{node}/{srv_name}")
    if not cli.wait_until(client.service_is_ready, timeout):
        raise CliError(
            "Node not found" if not cli.wait_for_node(node, 0.1) else f"node '{node}' offers no {srv_name} service"
        )
    future = client.call_async(request)
    cli.wait_until(future.done, timeout)
    if not future.done():
        raise CliError(f"no reply from {node}/{srv_name}")
    return future.result()


def _value_of(pv):
    from rcl_interfaces.msg import ParameterType as T

    return {
        T.PARAMETER_BOOL: lambda: pv.bool_value,
        T.PARAMETER_INTEGER: lambda: pv.integer_value,
        T.PARAMETER_DOUBLE: lambda: pv.double_value,
        T.PARAMETER_STRING: lambda: pv.string_value,
        T.PARAMETER_BYTE_ARRAY: lambda: list(pv.byte_array_value),
        T.PARAMETER_BOOL_ARRAY: lambda: list(pv.bool_array_value),
        T.PARAMETER_INTEGER_ARRAY: lambda: list(pv.integer_array_value),
        T.PARAMETER_DOUBLE_ARRAY: lambda: list(pv.double_array_value),
        T.PARAMETER_STRING_ARRAY: lambda: list(pv.string_array_value),
    }.get(pv.type, lambda: None)()


def _get_values(cli, node, names):
    from rcl_interfaces.srv import GetParameters

    return _param_call(cli, node, "get_parameters", GetParameters, GetParameters.Request(names=names)).values


def _list_names(cli, node):
    from rcl_interfaces.srv import ListParameters

    return sorted(_param_call(cli, node, "list_parameters", ListParameters, ListParameters.Request()).result.names)


def _node_arg(cli, name, timeout=None):
    """The node's full name once it is discovered (within --timeout s), else 'Node not found'."""
    from .graph import DISCOVERY_MAX_S

    full = "/" + name.lstrip("/")
    if not cli.wait_for_node(full, DISCOVERY_MAX_S if timeout is None else timeout):
        raise CliError("Node not found")
    return full


def param_list(args):
    with _cli("param_list") as cli:
        if args.node_name:
            nodes = [_node_arg(cli, args.node_name, args.timeout)]
        else:
            nodes = _discover(cli, args, cli.nodes)
        out = []
        for n in nodes:
            try:
                names = _list_names(cli, n)
            except CliError:
                continue
            if args.param_prefixes:
                names = [x for x in names if any(x.startswith(p) for p in args.param_prefixes)]
            out.append((n, names))
    for n, names in out:
        _print(f"{n}:")
        for x in names:
            _print(f"  {x}")
    return 0


PARAM_LABELS = {
    1: "Boolean value is:",
    2: "Integer value is:",
    3: "Double value is:",
    4: "String value is:",
    5: "Byte values are:",
    6: "Boolean values are:",
    7: "Integer values are:",
    8: "Double values are:",
    9: "String values are:",
}


def param_get(args):
    with _cli("param_get") as cli:
        node = _node_arg(cli, args.node_name, args.timeout)
        values = _get_values(cli, node, [args.parameter_name])
    if not values or values[0].type == 0:
        _print("Parameter not set.")
        return 1
    pv = values[0]
    if args.hide_type:
        _print(str(_value_of(pv)))
    else:
        _print(f"{PARAM_LABELS[pv.type]} {_value_of(pv)}")
    return 0


def _parameter_value(text: str, current_type: int | None, name: str = ""):
    """YAML text -> ParameterValue (see _to_parameter_value)."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    return _to_parameter_value(value, current_type, text, name)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_int64(value, name):
    """A ROS integer parameter is an int64: a bigger number is refused here, in one line
    (handed to the message it ends the command with a SystemError)."""
    values = value if isinstance(value, list) else [value]
    for v in values:
        if _is_int(v) and not INT64_MIN <= v <= INT64_MAX:
            raise UsageError(
                f"parameter '{name}': {v} is out of range for an integer parameter "
                f"(int64: [{INT64_MIN}, {INT64_MAX}])"
            )


def _to_float(value, name):
    try:
        return [float(v) for v in value] if isinstance(value, list) else float(value)
    except OverflowError:
        raise UsageError(f"parameter '{name}': {value} is too large for a double parameter") from None


def _to_parameter_value(value, current_type: int | None, text: str, name: str = ""):
    """A YAML value -> ParameterValue; an int given for a double parameter is taken as a
    double, a non-string for a string parameter as its text."""
    from rcl_interfaces.msg import ParameterType as T, ParameterValue

    pv = ParameterValue()
    if current_type == T.PARAMETER_DOUBLE and _is_int(value):
        value = _to_float(value, name)
    if (
        current_type == T.PARAMETER_DOUBLE_ARRAY
        and isinstance(value, list)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        value = _to_float(value, name)
    if current_type == T.PARAMETER_STRING and not isinstance(value, str):
        value = text
    _check_int64(value, name)
    if isinstance(value, bool):
        pv.type, pv.bool_value = T.PARAMETER_BOOL, value
    elif isinstance(value, int):
        pv.type, pv.integer_value = T.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = T.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        pv.type, pv.string_value = T.PARAMETER_STRING, value
    elif isinstance(value, list) and value and all(isinstance(v, bool) for v in value):
        pv.type, pv.bool_array_value = T.PARAMETER_BOOL_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        pv.type, pv.integer_array_value = T.PARAMETER_INTEGER_ARRAY, value
    elif (
        isinstance(value, list)
        and value
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        pv.type, pv.double_array_value = T.PARAMETER_DOUBLE_ARRAY, [float(v) for v in value]
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        pv.type, pv.string_array_value = T.PARAMETER_STRING_ARRAY, value
    else:
        pv.type, pv.string_value = T.PARAMETER_STRING, text
    return pv


def param_set(args):
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    with _cli("param_set") as cli:
        node = _node_arg(cli, args.node_name, args.timeout)
        current = _get_values(cli, node, [args.parameter_name])
        current_type = current[0].type if current else None
        param = Parameter(
            name=args.parameter_name, value=_parameter_value(args.value, current_type, args.parameter_name)
        )
        result = _param_call(
            cli, node, "set_parameters", SetParameters, SetParameters.Request(parameters=[param])
        ).results[0]
    if result.successful:
        msg = "Set parameter successful"
        if result.reason:
            msg += ": " + result.reason
        _print(msg)
        return 0
    msg = "Set parameter failed"
    if result.reason:
        msg += ": " + result.reason
    print(msg, file=sys.stderr, flush=True)
    return 1


def param_dump(args):
    import yaml

    with _cli("param_dump") as cli:
        node = _node_arg(cli, args.node_name, args.timeout)
        names = _list_names(cli, node)
        values = _get_values(cli, node, names)
        if len(values) != len(names):  # one is declared without a value: the reply is empty
            pairs = [(n, _get_values(cli, node, [n])) for n in names]
            names, values = [n for n, v in pairs if v], [v[0] for n, v in pairs if v]
    data = {node: {"ros__parameters": {n: _value_of(v) for n, v in zip(names, values)}}}
    sys.stdout.write(yaml.safe_dump(data, default_flow_style=False, sort_keys=True))
    return 0


PARAM_TYPE_NAMES = {
    0: "not set",
    1: "boolean",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte array",
    6: "boolean array",
    7: "integer array",
    8: "double array",
    9: "string array",
}


def _descriptor_lines(d):
    """One parameter's description in ros2cli's `param describe` layout."""
    lines = [f"Parameter name: {d.name}", f"  Type: {PARAM_TYPE_NAMES.get(d.type, d.type)}"]
    if d.description:
        lines.append(f"  Description: {d.description}")
    lines.append("  Constraints:")
    if d.read_only:
        lines.append("    Read only: true")
    if d.dynamic_typing:
        lines.append("    Dynamic typing: true")
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        lines += [f"    Min value: {ranges[0].from_value}", f"    Max value: {ranges[0].to_value}"]
        if ranges[0].step:
            lines.append(f"    Step: {ranges[0].step}")
    if d.additional_constraints:
        lines.append(f"    Additional constraints: {d.additional_constraints}")
    return lines


def param_describe(args):
    from rcl_interfaces.srv import DescribeParameters

    with _cli("param_describe") as cli:
        node = _node_arg(cli, args.node_name, args.timeout)
        reply = _param_call(
            cli, node, "describe_parameters", DescribeParameters, DescribeParameters.Request(names=args.parameter_names)
        )
        missing = []
        if len(reply.descriptors) != len(args.parameter_names):  # the node answers none if one is unknown
            known = set(_list_names(cli, node))
            missing = [n for n in args.parameter_names if n not in known]
    if missing:
        raise CliError(f"node {node} has no parameter(s) {', '.join(repr(n) for n in missing)}")
    for d in reply.descriptors:
        for line in _descriptor_lines(d):
            _print(line)
    return 0


def _flatten(params: dict, prefix=""):
    """Nested mappings under ros__parameters -> dotted names, as ROS reads params files."""
    out = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _by_namespace(doc, node):
    """doc['/lab']['khepera_sim'] (or doc['lab'][...]) for node /lab/khepera_sim, else None."""
    current = doc
    for i, part in enumerate(node.strip("/").split("/")):
        if not isinstance(current, dict):
            return None
        current = current.get(part, current.get("/" + part) if i == 0 else None)
    return current if isinstance(current, dict) and "ros__parameters" in current else None


def _params_file_for(path, node, use_wildcard):
    """The parameters a params file gives `node` (its full name, with or without the leading
    slash, or nested by namespace; '/**' too with --use-wildcard), each error one line."""
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except FileNotFoundError:
        raise UsageError(f"params file {path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"params file {path}: is a directory") from None
    except UnicodeDecodeError:
        raise UsageError(f"params file {path}: not UTF-8 text") from None
    except yaml.YAMLError as exc:
        raise UsageError(f"params file {path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise UsageError(f"params file {path}: expected a mapping of node names, as `ros2 param dump` writes")
    keys = (["/**"] if use_wildcard else []) + [node, node.lstrip("/")]
    sections = [(k, doc[k]) for k in dict.fromkeys(keys) if k in doc]
    nested = _by_namespace(doc, node)
    if nested is not None and not sections:
        sections.append((node, nested))
    if not sections:
        raise CliError(f"Param file does not contain parameters for {node}, only for nodes: {', '.join(map(str, doc))}")
    params = {}
    for key, section in sections:
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise UsageError(
                f"params file {path}: '{key}' has no ros__parameters mapping "
                f"(expected the layout `ros2 param dump` writes)"
            )
        params.update(_flatten(section["ros__parameters"]))
    return params


def param_load(args):
    """Set every parameter a params file gives the node, in one request (ros2cli's
    `param load`): one line per parameter, exit 1 if any was refused."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    with _cli("param_load") as cli:
        node = _node_arg(cli, args.node_name, args.timeout)
        given = _params_file_for(args.parameter_file, node, args.use_wildcard)
        names = list(given)
        current = _get_values(cli, node, names)
        types = [v.type for v in current] if len(current) == len(names) else [None] * len(names)
        params = [
            Parameter(name=n, value=_to_parameter_value(given[n], t, str(given[n]), n)) for n, t in zip(names, types)
        ]
        results = _param_call(
            cli, node, "set_parameters", SetParameters, SetParameters.Request(parameters=params)
        ).results
    failed = 0
    for name, result in zip(names, results):
        reason = f": {result.reason}" if result.reason else ""
        if result.successful:
            _print(f"Set parameter {name} successful{reason}")
        else:
            failed += 1
            print(f"Set parameter {name} failed{reason}", file=sys.stderr, flush=True)
    return 1 if failed else 0
