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
    if hasattr(value, "item"):              # numpy scalar
        return value.item()
    return value


def message_to_ordereddict(msg, truncate_length=None, no_arr=False, no_str=False) -> dict:
    return {field: _plain(getattr(msg, field), truncate_length, no_arr, no_str)
            for field in msg.get_fields_and_field_types()}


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
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=flow_style, allow_unicode=True,
                     width=10000)


def set_message_fields(msg, values: dict, where: str = ""):
    """Fill msg from a mapping (YAML), converting ints to floats where the field is a float."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise InterfaceError(f"{where or type(msg).__name__}: expected a mapping of fields, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for key, value in values.items():
        if key not in fields:
            raise InterfaceError(f"{type(msg).__name__} has no field '{where}{key}' "
                                 f"(fields: {', '.join(fields)})")
        current = getattr(msg, key)
        ftype = fields[key]
        try:
            if is_message(current):
                set_message_fields(current, value, f"{where}{key}.")
                continue
            if ftype.startswith("sequence<") or ftype.endswith("]"):
                inner = ftype[len("sequence<"):].split(",")[0].rstrip(">") if ftype.startswith("sequence<") \
                    else ftype.split("[")[0]
                if "/" in inner:
                    pkg, name = inner.split("/")
                    cls = get_interface(f"{pkg}/msg/{name}")
                    value = [set_message_fields(cls(), v, f"{where}{key}[{i}].") for i, v in enumerate(value)]
                elif inner in ("float", "double"):
                    value = [float(v) for v in value]
                setattr(msg, key, value)
                continue
            if ftype in ("float", "double") and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise InterfaceError(f"field '{where}{key}' ({ftype}) can't take {value!r}: {exc}") from None
    return msg


def message_from_yaml(cls, text: str):
    try:
        values = yaml.safe_load(text) if text else {}
    except yaml.YAMLError as exc:
        raise InterfaceError(f"the values are not valid YAML: {exc}") from None
    return set_message_fields(cls(), values or {})
