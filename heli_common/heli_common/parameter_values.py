"""Parameter values as people type them (YAML, as `ros2 param set` reads them) and as the
standard parameter services carry them (rcl_interfaces/ParameterValue): one
conversion for `heli param`, the scope's tuning panel and the Foxglove bridge."""

from __future__ import annotations

from typing import Any

import yaml


class ParamError(RuntimeError):
    pass


def parse_value(text: str) -> Any:
    """The Python value of a command-line parameter value, YAML as ros2 param reads it."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None:
        return text
    if isinstance(value, list):
        kinds = {bool if isinstance(v, bool) else int if isinstance(v, int) else
                 float if isinstance(v, float) else str if isinstance(v, str) else None
                 for v in value}
        if kinds == {int, float}:
            return [float(v) for v in value]
        if len(kinds) != 1 or None in kinds:
            return text
    elif not isinstance(value, (bool, int, float, str)):
        return text
    return value


def parse_override(text: str) -> tuple[str, str, Any]:
    """(node, parameter, value) of `node.parameter:=value`, the value typed as a params
    file types it (parse_value); a parameter's own dots stay its own
    (`bridge.emulated.v_s0:=7.0`)."""
    name, sep, value = text.partition(":=")
    node, dot, param = name.partition(".")
    if not sep or not dot or not node or not param or not _plain_name(node):
        raise ParamError(f"-p {text!r} must be NODE.PARAMETER:=VALUE, e.g. "
                         "controller.Q:=[90,25,90,50,40] or reference.lead:=2.0")
    return node, param, parse_value(value)


def parse_overrides(items) -> dict[str, dict[str, Any]]:
    """{node: {parameter: value}} of `node.parameter:=value` items; a later item wins."""
    out: dict[str, dict[str, Any]] = {}
    for text in items:
        node, param, value = parse_override(text)
        out.setdefault(node, {})[param] = value
    return out


def _plain_name(node: str) -> bool:
    return node.replace("_", "a").isalnum() and not node[0].isdigit()


def to_parameter_value(value: Any, declared_type: int | None = None):
    """rcl_interfaces/ParameterValue of a Python value; ints become doubles where the
    node declared a double (array)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    T = ParameterType
    if (declared_type == T.PARAMETER_DOUBLE and isinstance(value, int)
            and not isinstance(value, bool)):
        value = float(value)
    if declared_type == T.PARAMETER_DOUBLE_ARRAY and isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        value = [float(v) for v in value]
    pv = ParameterValue()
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
    elif isinstance(value, list) and all(isinstance(v, int) for v in value) and value:
        pv.type, pv.integer_array_value = T.PARAMETER_INTEGER_ARRAY, value
    elif isinstance(value, list) and all(isinstance(v, float) for v in value) and value:
        pv.type, pv.double_array_value = T.PARAMETER_DOUBLE_ARRAY, value
    elif isinstance(value, list) and all(isinstance(v, str) for v in value) and value:
        pv.type, pv.string_array_value = T.PARAMETER_STRING_ARRAY, value
    else:
        raise ParamError(f"cannot send {value!r} as a parameter value")
    return pv


TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string",
              5: "byte array", 6: "boolean array", 7: "integer array", 8: "double array",
              9: "string array"}


def from_parameter_value(pv) -> Any:
    from rclpy.parameter import parameter_value_to_python

    value = parameter_value_to_python(pv)
    return list(value) if hasattr(value, "tolist") or isinstance(value, (tuple,)) else value
