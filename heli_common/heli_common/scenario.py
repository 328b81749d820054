"""Scenarios: params files that say which nodes to start (`heli up`, `heli sim`).

A scenario file is a plain ROS 2 params file (`--params-file` takes it as it stands):
one section per node (`sim`, `controller`, `estimator`, `reference`, `record`, ...),
plus a section `heli_scenario` that no node is named after, so ROS ignores it, which
says what `heli up` starts:

    heli_scenario:
      ros__parameters:
        nodes: [heli_plant/sim, heli_control/controller, heli_joystick/reference]
        mode: lockstep          # or realtime
        duration: 20.0          # s (sim time in lockstep)
        description: "Part III.3: LQR with integral action, elevation-rate step"
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common.params_file import ParamsFileError, node_params, read_params_file

__all__ = ["ScenarioError", "node_params", "read_params_file", "NodeSpec", "Scenario",
           "find_named_file", "find_scenario", "load_scenario", "config_dirs", "run_overrides"]

SCENARIO_SECTION = "heli_scenario"


#: A params or scenario file that cannot be used; the message names file and key.
ScenarioError = ParamsFileError


@dataclass
class NodeSpec:
    package: str
    executable: str
    name: str


@dataclass
class Scenario:
    path: Path
    nodes: list[NodeSpec]
    mode: str = "lockstep"
    duration: float = 20.0
    description: str = ""
    params: dict[str, dict[str, Any]] = field(default_factory=dict)


def config_dirs() -> list[Path]:
    """Return where scenarios are looked up: $HELI_CONFIG_PATH, heli_bringup's share, config/."""
    dirs = [Path(p) for p in os.environ.get("HELI_CONFIG_PATH", "").split(os.pathsep) if p]
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory("heli_bringup")) / "config")
    except Exception:  # not installed: the source tree still has its config
        pass
    dirs.append(Path(__file__).resolve().parents[2] / "config")
    return dirs


def find_named_file(name_or_path: str, dirs: list[Path], what: str, error=None,
                    keep=lambda path: True) -> Path:
    """Find a file by path (.yaml suffix or a separator) or by stem in dirs; `error` if not
    found.

    `error` (default ScenarioError) names the file or the known stems (those `keep`
    accepts)."""
    error = error or ScenarioError
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or os.sep in name_or_path:
        if p.is_file():
            return p
        raise error(f"{name_or_path}: no such {what} file")
    for d in dirs:
        candidate = d / f"{name_or_path}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted({f.stem for d in dirs if d.is_dir() for f in d.glob("*.yaml") if keep(f)})
    raise error(f"no {what} named {name_or_path!r}; known: {known}")


def find_scenario(name_or_path: str) -> Path:
    return find_named_file(name_or_path, config_dirs(), "scenario", keep=_has_scenario)


def _has_scenario(path: Path) -> bool:
    try:
        return SCENARIO_SECTION in read_params_file(path)
    except ScenarioError:
        return False


def load_scenario(name_or_path: str) -> Scenario:
    path = find_scenario(name_or_path)
    params = read_params_file(path)
    if SCENARIO_SECTION not in params:
        raise ScenarioError(f"{path}: no '{SCENARIO_SECTION}' section saying which nodes to start")
    s = params[SCENARIO_SECTION]
    nodes_value = s.get("nodes")
    if not isinstance(nodes_value, list) or not nodes_value:
        raise ScenarioError(f"{path}: {SCENARIO_SECTION}.nodes must be a list like "
                            "[heli_plant/sim, heli_control/controller]")
    nodes = []
    for entry in nodes_value:
        parts = str(entry).split("/")
        if len(parts) not in (2, 3) or not all(parts):
            raise ScenarioError(f"{path}: {SCENARIO_SECTION}.nodes entry {entry!r} must be "
                                "'package/executable' or 'package/executable/node_name'")
        nodes.append(NodeSpec(parts[0], parts[1], parts[2] if len(parts) == 3 else parts[1]))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise ScenarioError(f"{path}: {SCENARIO_SECTION}.nodes has a node name twice: {names}")
    mode = s.get("mode", "lockstep")
    if mode not in ("lockstep", "realtime"):
        raise ScenarioError(
            f"{path}: {SCENARIO_SECTION}.mode={mode!r} must be lockstep or realtime")
    duration = s.get("duration", 20.0)
    if not isinstance(duration, (int, float)) or isinstance(duration, bool) or duration <= 0:
        raise ScenarioError(
            f"{path}: {SCENARIO_SECTION}.duration={duration!r} must be a number > 0 (s)")
    return Scenario(path, nodes, mode, float(duration), str(s.get("description", "")), params)


def run_overrides(scenario: Scenario, items, also=()) -> dict[str, dict[str, Any]]:
    """Return {node: {parameter: value}} of `-p node.parameter:=value` items over the scenario.

    Each node must be one the run starts (the scenario's, or `also`); values are typed as a
    params file types them and checked by the node when it declares them."""
    from heli_common.parameter_values import ParamError, parse_overrides

    try:
        overrides = parse_overrides(items)
    except ParamError as err:
        raise ScenarioError(str(err)) from None
    known = [n.name for n in scenario.nodes] + list(also)
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ScenarioError(f"-p for node(s) {unknown}: {scenario.path.name} runs the "
                            f"nodes {known}")
    return overrides
