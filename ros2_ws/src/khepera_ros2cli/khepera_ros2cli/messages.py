"""Messages as YAML and back, the way ros2cli prints and reads them (rosidl_runtime_py's
message_to_yaml / set_message_fields, which are not on the package index)."""

from __future__ import annotations

import array
import importlib
import math

import yaml


class InterfaceError(ValueError):
    """A type name or message text that can't be used; the message says which."""


def split_type(name: str, kind: str = "msg") -> tuple[str, str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> (pkg, kind, Name)."""
    parts = name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts):
        raise InterfaceError(f"The passed {kind} type '{name}' is invalid (expected pkg/{kind}/Name)")
    return parts[0], parts[1], parts[2]


def get_interface(name: str, kind: str = "msg"):
    pkg, kind, cls = split_type(name, kind)
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
        return getattr(module, cls)
    except (ImportError, AttributeError):
        raise InterfaceError(f"The passed {kind} type '{name}' is invalid") from None


def is_message(value) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def _plain(value, truncate_length, no_arr, no_str):
    if is_message(value):
        return message_to_ordereddict(value, truncate_length, no_arr, no_str)
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if isinstance(value, str):
        if no_str:
            return "<string length: <" + str(len(value)) + ">>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, (list, tuple, array.array)) or type(value).__module__ == "numpy":
        if hasattr(value, "tolist"):
            value = value.tolist()
        value = list(value)
        if no_arr:
            return "<sequence type: , length: " + str(len(value)) + ">"
        if truncate_length is not None and len(value) > truncate_length:
            return [_plain(v, truncate_length, no_arr, no_str) for v in value[:truncate_length]] + ["..."]
        return [_plain(v, truncate_length, no_arr, no_str) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    return value


def message_to_ordereddict(msg, truncate_length=None, no_arr=False, no_str=False) -> dict:
    return {
        field: _plain(getattr(msg, field), truncate_length, no_arr, no_str)
        for field in msg.get_fields_and_field_types()
    }


class _Dumper(yaml.SafeDumper):
    pass


def _float(dumper, value):
    if math.isnan(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".nan")
    if math.isinf(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".inf" if value > 0 else "-.inf")
    return dumper.represent_scalar("tag:yaml.org,2002:float", repr(value))


_Dumper.add_representer(float, _float)


def message_to_yaml(msg, truncate_length=128, no_arr=False, no_str=False, flow_style=False) -> str:
    data = message_to_ordereddict(msg, truncate_length, no_arr, no_str)
    return yaml.dump(
        data, Dumper=_Dumper, sort_keys=False, default_flow_style=flow_style, allow_unicode=True, width=10000
    )


FLOAT_TYPES = ("float", "double")


def _element_type(ftype: str) -> str:
    """'sequence<double, 3>' / 'double[9]' / 'double' -> 'double'."""
    if ftype.startswith("sequence<"):
        return ftype[len("sequence<") :].split(",")[0].rstrip(">").strip()
    return ftype.split("[")[0]


def _is_bool(value) -> bool:
    return isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value))


def _as_floats(value):
    """YAML integers for float fields become floats (ros2cli takes `{left: 3}`)."""

    def one(v):
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v

    return [one(v) for v in value] if isinstance(value, (list, tuple)) else one(value)


def _as_octets(value):
    """YAML integers 0..255 for octet fields become the one-byte bytes rosidl holds them as;
    anything else is left for the field's check to refuse."""

    def one(v):
        return bytes([v]) if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 else v

    return [one(v) for v in value] if isinstance(value, (list, tuple)) else one(value)


def _checked(msg):
    """Switch the generated field checks on for this instance: Jazzy leaves them off
    (ROS_PYTHON_CHECK_FIELDS), and an unchecked bad value reaches the C conversion, which
    aborts the process ({left: abc}) or raises a bare TypeError."""
    msg._check_fields = True
    return msg


def _field_value(msg, key, ftype, value, path):
    """The value to assign to msg.key, nested messages filled recursively."""
    current = getattr(msg, key)
    if is_message(current):
        return set_message_fields(_checked(type(current)()), value, f"{path}.")
    inner = _element_type(ftype)
    if "/" in inner:  # a sequence or array of messages
        if not isinstance(value, (list, tuple)):
            raise InterfaceError(f"Failed to populate field '{path}' ({ftype}): expected a list, got {value!r}")
        cls = get_interface(inner if "/msg/" in inner else inner.replace("/", "/msg/"))
        return [set_message_fields(_checked(cls()), v, f"{path}[{i}].") for i, v in enumerate(value)]
    if inner != "boolean" and _is_bool(value):  # bool is an int to Python, not to ROS
        raise InterfaceError(f"Failed to populate field '{path}' ({ftype}): got {value!r}, a boolean")
    if inner == "octet":
        return _as_octets(value)
    if inner in FLOAT_TYPES:
        try:
            return _as_floats(value)
        except OverflowError:
            raise InterfaceError(f"Failed to populate field '{path}' ({ftype}): {value!r} is too large") from None
    return value


def set_message_fields(msg, values: dict, where: str = ""):
    """Fill msg from a mapping (YAML), checking every value against its field's type
    (recursively: nested messages, arrays, integer ranges) with the checks the message
    code generator wrote, so that bad input is one InterfaceError naming the field."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise InterfaceError(
            f"Failed to populate field '{where.rstrip('.') or type(msg).__name__}': "
            f"expected a mapping of fields, got {values!r}"
        )
    _checked(msg)
    fields = msg.get_fields_and_field_types()
    for key, value in values.items():
        if key not in fields:
            raise InterfaceError(f"{type(msg).__name__} has no field '{where}{key}' (fields: {', '.join(fields)})")
        ftype = fields[key]
        value = _field_value(msg, key, ftype, value, f"{where}{key}")
        try:
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError, OverflowError) as exc:
            raise InterfaceError(
                f"Failed to populate field '{where}{key}' ({ftype}): can't take {value!r}: {exc}"
            ) from None
    return msg


def message_from_yaml(cls, text: str):
    try:
        values = yaml.safe_load(text) if text else {}
    except yaml.YAMLError as exc:
        raise InterfaceError(f"the values are not valid YAML: {exc}") from None
    return set_message_fields(cls(), values or {})
