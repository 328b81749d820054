"""A node's ROS command line, written (ros_args, param_text) and read as rcl reads it
(split_ros_args, RosArgs)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence


def ros_args(params_files: Sequence[str] = (), params: dict | None = None,
             name: str | None = None, extra: Sequence[str] = ()) -> list[str]:
    """--ros-args for a node: params files, single parameters, a node-name remap."""
    out = ["--ros-args"]
    for f in params_files:
        out += ["--params-file", str(f)]
    for key, value in (params or {}).items():
        out += ["-p", f"{key}:={param_text(value)}"]
    if name:
        out += ["-r", f"__node:={name}"]
    out += list(extra)
    return out


def param_text(value) -> str:
    """A parameter value as `-p name:=VALUE` on the command line takes it (YAML): a
    string YAML would read as another type ("0", "true") or split ("a, b") is quoted."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(json.dumps(v) if isinstance(v, str) else param_text(v)
                              for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value if _reads_back(value) else json.dumps(value)
    return str(value)


def _reads_back(text: str) -> bool:
    """Whether YAML reads text as this very string."""
    import yaml

    try:
        return yaml.safe_load(text) == text
    except yaml.YAMLError:
        return False


class RosArgsError(ValueError):
    """ROS arguments rcl refuses; the message is rcl's reason."""


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the command's own arguments, the ROS ones without their frames) of argv.

    Each `--ros-args` opens a section, a lone `--` or the end closes it. rcl judges the
    split and the arguments (remove_ros_args), so a verb refuses what a node refuses,
    with rcl's reason (RosArgsError)."""
    own, ros, inside = [], [], False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif inside and arg == "--":
            inside = False
        else:
            (ros if inside else own).append(arg)
    if not ros and "--ros-args" not in argv:
        return own, ros
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.utilities import remove_ros_args

    try:
        left = remove_ros_args(["heli", *argv])[1:]
    except _rclpy.UnknownROSArgsError as err:  # its message: the list of them
        raise RosArgsError(f"--ros-args: not ROS arguments: {err}") from None
    except _rclpy.RCLError as err:
        raise RosArgsError(f"--ros-args: {str(err).split(', at ')[0]}") from None
    if left != own:  # a `--` rcl reads as the end of a section where this did not
        raise RosArgsError(f"--ros-args: rcl leaves {left} to the command, not {own}")
    return own, ros


def ros_args_dest(parser: argparse.ArgumentParser) -> str | None:
    """The destination of parser's RosArgs option (a verb that runs a node), or None."""
    return next((a.dest for a in parser._actions if isinstance(a, RosArgs)), None)


class RosArgs(argparse.Action):
    """`--ros-args ...` of a verb that runs a node; its destination is ros_args' extra.

    `heli` splits the whole line first (split_ros_args), so there may be any number of
    sections; a parser used on its own reads one, up to `--` or the end."""

    def __init__(self, option_strings, dest, **kwargs):
        kwargs.setdefault("default", [])
        kwargs.setdefault("metavar", "ARG")
        super().__init__(option_strings, dest, nargs=argparse.REMAINDER, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        try:
            left, ros = split_ros_args(["--ros-args", *values])
        except RosArgsError as err:
            parser.error(str(err))
        if left:
            parser.error(f"--ros-args: {' '.join(left)} are no ROS arguments")
        setattr(namespace, self.dest, ros)

