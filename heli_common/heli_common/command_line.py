"""A node's ROS command line: `--ros-args` with params files, `-p name:=value` pairs
(values written as ROS parses them) and a node-name remap."""

from __future__ import annotations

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
