"""ROS 2 params files read as ROS reads them, in plain YAML (no ROS).

Nested keys joined with dots, the `/**` section merged under each node's own."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

WILDCARD = "/**"


class ParamsFileError(ValueError):
    """A params or scenario file that cannot be used; the message names file and key."""


def read_params_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Return {node: {parameter: value}}; ParamsFileError if missing, unreadable or malformed."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ParamsFileError(f"{path}: cannot read ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ParamsFileError(f"{path}: not valid YAML ({' '.join(str(err).split())})") from None
    if not isinstance(data, dict) or not data:
        raise ParamsFileError(f"{path}: a params file needs node sections "
                            "'<node>: {ros__parameters: {...}}'")
    nodes: dict[str, dict[str, Any]] = {}
    for node, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ParamsFileError(f"{path}: section {node!r} needs a mapping 'ros__parameters:'")
        flat: dict[str, Any] = {}
        _flatten(section["ros__parameters"], "", flat, path, node)
        nodes[str(node).lstrip("/")] = flat
    return nodes


def _flatten(d: dict, prefix: str, out: dict, path: Path, node: str) -> None:
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(value, name + ".", out, path, node)
        elif isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
            raise ParamsFileError(f"{path}: {node}.{name}: a parameter array must hold plain "
                                "values, not lists or mappings")
        else:
            out[name] = value


def node_params(params: dict[str, dict[str, Any]], node: str) -> dict[str, Any]:
    """The parameters a node of this name gets: the wildcard section, then its own."""
    merged = dict(params.get("**", {}))
    merged.update(params.get(node, {}))
    return merged
