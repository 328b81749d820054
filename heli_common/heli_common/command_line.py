"""A node's ROS command line: `--ros-args` with params files, `-p name:=value` pairs
(values written as ROS parses them) and a node-name remap."""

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


class RosArgs(argparse.Action):
    """`--ros-args ...` of a verb that runs a node, as rcl reads a node's command line:
    what follows is ROS's up to a lone `--` (after it, the verb's own again) or the end.
    rcl itself checks them (rclpy.utilities.remove_ros_args), so a verb takes what
    `ros2 run` takes and refuses what rcl refuses, with rcl's reason. The destination
    holds them without the --ros-args that opens them (ros_args' extra)."""

    def __init__(self, option_strings, dest, **kwargs):
        kwargs.setdefault("default", [])
        kwargs.setdefault("metavar", "ARG")
        super().__init__(option_strings, dest, nargs=argparse.REMAINDER, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.utilities import remove_ros_args

        try:
            left = remove_ros_args([parser.prog, "--ros-args", *values])[1:]
        except _rclpy.UnknownROSArgsError as err:  # its message: the list of them
            parser.error(f"--ros-args: not ROS arguments: {err}")
        except _rclpy.RCLError as err:
            parser.error(f"--ros-args: {str(err).split(', at ')[0]}")
        if left:  # argparse ends the part at `--` itself: nothing should be left
            parser.error(f"--ros-args: {' '.join(left)} are no ROS arguments")
        setattr(namespace, self.dest, list(values))
