"""A design to grade, flown offline on the spec's scenario inside the node's SafeLaw.

A params file over the scenario's, a law or an estimator of one's own; flown by
heli_offline's graph.build and engine.fly. A design sets the controller's and estimator's
parameters only: the rig, simulator and references are the spec's, or the grade would not be
of the lab part. A copy of the scenario file is a design: its other sections must be the
scenario's, its heli_scenario section is not read.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_common.params_file import ParamsFileError, read_params_file
from heli_common.scenario import SCENARIO_SECTION, Scenario, ScenarioError, load_scenario
from heli_grade.judge import Run, run_of_flight
from heli_grade.spec import Spec
from heli_offline import engine, graph


class DesignError(ValueError):
    """A design that cannot be flown; the message names the value and what would be right."""


@dataclass(frozen=True)
class Design:
    """What is graded: a params file's controller and estimator sections, and classes of one's
    own."""

    config: Path | None = None
    law: str | None = None
    estimator: str | None = None

    def label(self) -> str:
        parts = [f"config {self.config}" if self.config else "",
                 f"law {self.law}" if self.law else "",
                 f"estimator {self.estimator}" if self.estimator else ""]
        return ", ".join(p for p in parts if p) or "the scenario's own design"


def _node_name(scenario: Scenario, kind: tuple[str, str]) -> str | None:
    names = [n.name for n in scenario.nodes if (n.package, n.executable) == kind]
    return names[0] if names else None


def sections(scenario: Scenario, design: Design) -> dict[str, dict[str, Any]]:
    """Return {node: {parameter: value}}: the design's sections, its own classes set over them."""
    controller = _node_name(scenario, graph.CONTROLLER)
    estimator = _node_name(scenario, graph.ESTIMATOR)
    allowed = [n for n in (controller, estimator) if n]
    out: dict[str, dict[str, Any]] = {}
    if design.config is not None:
        try:
            params = read_params_file(design.config)
        except ParamsFileError as err:
            raise DesignError(f"--config: {err}") from None
        for node, values in params.items():
            if node in allowed:
                out[node] = dict(values)
            elif node != SCENARIO_SECTION:
                _same_as_scenario(design.config, scenario, node, values, allowed)
    if design.law:
        if ":" not in design.law:
            raise DesignError(f"--law {design.law!r}: name a class as pkg.module:Class")
        out[controller] = {**out.get(controller, scenario.params.get(controller, {})),
                           "law": design.law}
    if design.estimator:
        if estimator is None:
            raise DesignError(f"--estimator {design.estimator!r}: scenario "
                              f"{scenario.path.stem} has no estimator node")
        if ":" not in design.estimator:
            raise DesignError(f"--estimator {design.estimator!r}: name a class as "
                              "pkg.module:Class")
        out[estimator] = {**out.get(estimator, scenario.params.get(estimator, {})),
                          "estimator": design.estimator}
    return out


def _same_as_scenario(path: Path, scenario: Scenario, node: str, values: dict,
                      allowed: list[str]) -> None:
    """A section of another node (a copy of the scenario file) must be the scenario's."""
    own = scenario.params.get(node)
    for key in sorted(set(values) | set(own or {})):
        if own is None or values.get(key) != own.get(key):
            raise DesignError(
                f"--config {path}: {node}.{key}={values.get(key)!r} differs from scenario "
                f"{scenario.path.stem}'s {(own or {}).get(key)!r}: a design sets the "
                f"parameters of {allowed} only (the rig, the simulator and the references "
                "are the spec's)")


def build(spec: Spec, design: Design, sim: dict[str, Any] | None = None) -> graph.Graph:
    """Build the spec's scenario with the design, as heli_offline builds it.

    graph.OfflineError for a node's refusal, DesignError for a design that is none. `sim`
    sets simulator parameters over the scenario's (another rig of a family)."""
    try:
        scenario = load_scenario(spec.scenario)
    except ScenarioError as err:
        raise DesignError(f"{spec.path.name}: scenario: {err}") from None
    params = {**scenario.params, **sections(scenario, design)}
    if sim:
        name = _node_name(scenario, graph.SIM)
        params[name] = {**params.get(name, {}), **sim}
    return graph.build(dataclasses.replace(scenario, params=params), spec.duration)


def fly(g: graph.Graph, progress=None) -> tuple[engine.Flight, Run]:
    """The flight of a graph and its Run."""
    flight = engine.fly(g, progress=progress)
    return flight, run_of_flight(flight)
