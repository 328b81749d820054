"""Parameter values as typed (YAML), as sent, and as rcl_interfaces/Parameter carries them.

One conversion and one set of type names for `heli param`, the scope's tuning panel and the
Foxglove bridge."""

from __future__ import annotations

import json
import math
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
    """Split `node.parameter:=value` into (node, parameter, value), typed as a params file.

    A parameter's own dots stay its own (`bridge.emulated.v_s0:=7.0`)."""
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


#: rcl_interfaces/msg/ParameterType's values (here without importing ROS: `heli sim`
#: reads overrides offline).
(NOT_SET, BOOL, INTEGER, DOUBLE, STRING, BYTE_ARRAY, BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY,
 STRING_ARRAY) = range(10)
#: Each type as `ros2 param describe` names it.
TYPE_NAMES = {NOT_SET: "not set", BOOL: "boolean", INTEGER: "integer", DOUBLE: "double",
              STRING: "string", BYTE_ARRAY: "byte array", BOOL_ARRAY: "boolean array",
              INTEGER_ARRAY: "integer array", DOUBLE_ARRAY: "double array",
              STRING_ARRAY: "string array"}
_ELEMENT = {BOOL_ARRAY: BOOL, INTEGER_ARRAY: INTEGER, DOUBLE_ARRAY: DOUBLE,
            STRING_ARRAY: STRING}
_EXPECTED = {BOOL: "true or false", INTEGER: "a whole number", DOUBLE: "a number",
             STRING: "a string", BOOL_ARRAY: "an array of true or false",
             INTEGER_ARRAY: "an array of whole numbers", DOUBLE_ARRAY: "an array of numbers",
             STRING_ARRAY: "an array of strings", BYTE_ARRAY: "bytes"}


def shown(value) -> str:
    """A value as a message quotes it."""
    if isinstance(value, (bytes, bytearray)):
        return repr(bytes(value))
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def typed(name: str, value: Any, ros_type: int) -> Any:
    """Return value as rclpy's Parameter of ros_type holds it; ParamError if it does not fit.

    An integer for a double becomes a float, 2.0 for an integer 2, bytes single bytes."""
    if value is None:
        raise ParamError(f"{name}: a parameter cannot be unset from here")
    try:
        if ros_type in _ELEMENT:
            if not isinstance(value, (list, tuple)):
                raise ValueError(value)
            return [_scalar(_ELEMENT[ros_type], v) for v in value]
        if ros_type == BYTE_ARRAY:
            if not isinstance(value, (bytes, bytearray)):
                raise ValueError(value)
            return [bytes([b]) for b in value]
        if ros_type in _EXPECTED:
            return _scalar(ros_type, value)
    except ValueError:
        raise ParamError(f"{name}={shown(value)} must be {_EXPECTED[ros_type]}: the node "
                         f"declares it a {TYPE_NAMES[ros_type]}") from None
    raise ParamError(f"{name}: type {ros_type} is not a ROS parameter type")


def _scalar(kind: int, value):
    """value as ROS scalar type kind; ValueError if it is not one."""
    if kind == BOOL and isinstance(value, bool) or kind == STRING and isinstance(value, str):
        return value
    if kind in (DOUBLE, INTEGER) and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        if kind == DOUBLE:
            return float(value)
        if not isinstance(value, float) or (math.isfinite(value) and value.is_integer()):
            return int(value)
    raise ValueError(value)


def inferred_type(name: str, value: Any) -> int:
    """Return the ROS type of a value of unknown declared type; ints among floats: double array."""
    for kind, test in ((BOOL, lambda v: isinstance(v, bool)),
                       (INTEGER, lambda v: isinstance(v, int) and not isinstance(v, bool)),
                       (DOUBLE, lambda v: isinstance(v, float)),
                       (STRING, lambda v: isinstance(v, str))):
        if test(value):
            return kind
    if isinstance(value, (bytes, bytearray)):
        return BYTE_ARRAY
    if isinstance(value, (list, tuple)) and value:
        kinds = {inferred_type(name, v) for v in value}
        if kinds <= {INTEGER, DOUBLE}:
            return DOUBLE_ARRAY if DOUBLE in kinds else INTEGER_ARRAY
        if len(kinds) == 1 and kinds <= {BOOL, STRING}:
            return {BOOL: BOOL_ARRAY, STRING: STRING_ARRAY}[kinds.pop()]
    raise ParamError(f"{name}={shown(value)} is no value a ROS parameter can hold")


def to_parameter(name: str, value: Any, declared_type: int | None = None):
    """Return the rcl_interfaces/Parameter of value, typed as declared where it fits.

    Else typed as its own type (inferred_type), and the node gives its own refusal."""
    from rclpy.parameter import Parameter

    kind = None
    if declared_type not in (None, NOT_SET):
        try:
            value, kind = typed(name, value, declared_type), declared_type
        except ParamError:
            pass
    if kind is None:
        try:
            kind = inferred_type(name, value)
        except ParamError:
            raise ParamError(f"cannot send {value!r} as a parameter value") from None
        value = typed(name, value, kind)
    return Parameter(name, Parameter.Type(kind), value).to_parameter_msg()


def to_parameter_value(value: Any, declared_type: int | None = None):
    """rcl_interfaces/ParameterValue of a value (to_parameter)."""
    return to_parameter("value", value, declared_type).value


def from_parameter_value(pv) -> Any:
    """The Python value of a rcl_interfaces/ParameterValue (lists for arrays)."""
    from rclpy.parameter import parameter_value_to_python

    value = parameter_value_to_python(pv)
    return list(value) if hasattr(value, "tolist") or isinstance(value, (tuple,)) else value
