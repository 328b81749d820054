"""Scenarios, for `heli up` and the tools that start them: heli_common.scenario, where
the offline tools below this package read them too."""

from heli_common.scenario import (  # noqa: F401
    NodeSpec,
    Scenario,
    ScenarioError,
    config_dirs,
    find_scenario,
    load_scenario,
    node_params,
    read_params_file,
    run_overrides,
)

__all__ = ["ScenarioError", "node_params", "read_params_file", "NodeSpec", "Scenario",
           "find_scenario", "load_scenario", "config_dirs", "run_overrides"]
