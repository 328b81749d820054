"""A lockstep scenario's nodes as the plain objects they call, for one offline run.

Made from their params-file sections by each node's own builder (defaults, refusals): the
simulated rig and its lockstep rule, the estimator, the controller with its schedule, the
scripted reference stream. A scenario flown by a person (gamepad, keyboard) or on the real
rig is refused by name (NotOffline).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.scenario import NodeSpec, Scenario, node_params
from heli_control.build import BuildError as ControllerRefused
from heli_control.build import build_controller
from heli_control.design import ControllerConfig, ControllerDesign
from heli_control.interface import LawReport
from heli_control.laws import Gains, Law, gains_for
from heli_control.safety import EstimateWatch, ReferenceAge, SafeLaw
from heli_control.schedule import ReferenceSchedule
from heli_estimator.build import BuildError as EstimatorRefused
from heli_estimator.build import build_estimator
from heli_estimator.design import ObserverDesignError
from heli_estimator.interface import EstimatorReport, SafeEstimator
from heli_joystick.profile import ProfileError, ReferenceStream, sim_time_stream
from heli_plant.build import BuildError as PlantRefused
from heli_plant.build import build_plant
from heli_plant.clocking import LockstepLoop
from heli_plant.model import Rig, RigConfigError, load_rig
from heli_plant.plant import SimulatedRig

SIM = ("heli_plant", "sim")
CONTROLLER = ("heli_control", "controller")
ESTIMATOR = ("heli_estimator", "estimator")
REFERENCE = ("heli_joystick", "reference")
#: Nodes a lockstep graph needs a person or a rig for, and what.
LIVE = {("heli_joystick", "joy"): "a gamepad, read live",
        ("heli_joystick", "teleop"): "a gamepad's axes, read live",
        ("heli_joystick", "keyboard"): "a person at the keyboard",
        ("heli_hardware", "bridge"): "the real rig (the Q8-USB board)"}

#: A law made from the controller's gains and design (graph.build's `law`).
LawFactory = Callable[[Gains, ControllerDesign], Law]

#: The run id of an offline run's messages (heli_common.runs): one graph, nobody else's.
OFFLINE_RUN_ID = 0

class OfflineError(ValueError):
    """A node's refusal of its configuration in an offline run, naming the node and the value."""


class NotOffline(OfflineError):
    """A scenario no offline run can fly (a person or the real rig flies it), naming the node."""


def seconds_to_ns(t: float) -> int:
    """A sample's stamp in ns, as the simulator stamps it (heli_common.interfaces)."""
    return int(round(t * 1e9))


@dataclass
class Plant:
    """The `sim` node: the simulated rig and its lockstep rule up to the last sample."""

    name: str
    rig: SimulatedRig
    last_seq: int

    def loop(self, publish) -> LockstepLoop:
        return LockstepLoop(self.rig, publish, OFFLINE_RUN_ID, self.last_seq)


@dataclass
class Controller:
    """The `controller` node: its law in the safety wrapper, references, stale-estimate watch."""

    name: str
    rig: Rig
    guard: SafeLaw
    references: ReferenceSchedule
    reference_age: ReferenceAge
    state_source: str
    watch: EstimateWatch | None
    config: ControllerConfig | None  # None: a law of the user's

    @property
    def report(self) -> LawReport:
        return self.guard.law.report()


@dataclass
class Estimator:
    """The `estimator` node: its estimator inside the guard (None: it never gets a gain)."""

    name: str
    guard: SafeEstimator

    @property
    def report(self) -> EstimatorReport:
        return self.guard.estimator.report()


@dataclass
class Graph:
    """What one offline run flies: the nodes of a scenario, and for how long."""

    scenario: Scenario
    duration: float
    plant: Plant
    controller: Controller
    estimator: Estimator | None
    stream: ReferenceStream | None
    reference_name: str | None


class _Section:
    """One node's parameters from the params file."""

    def __init__(self, node: str, values: Mapping[str, Any]):
        self.node = node
        self.values = dict(values)

    def error(self, name: str, text: str) -> OfflineError:
        return OfflineError(f"{self.node}.{name}={self.values.get(name)!r}: {text}")


def _refuse_live(scenario: Scenario) -> None:
    for spec in scenario.nodes:
        kind = (spec.package, spec.executable)
        if kind in LIVE:
            raise NotOffline(
                f"{scenario.path.name}: node {spec.name!r} ({spec.package}/{spec.executable}) "
                f"needs {LIVE[kind]}; an offline run flies lockstep scenarios of the simulated "
                "rig, an estimator, a controller and a scripted reference")
        if kind not in (SIM, CONTROLLER, ESTIMATOR, REFERENCE):
            raise NotOffline(
                f"{scenario.path.name}: node {spec.name!r} ({spec.package}/{spec.executable}) "
                "has no offline counterpart; an offline run flies the simulated rig, an "
                "estimator, a controller and a scripted reference")
    if scenario.mode != "lockstep":
        raise NotOffline(
            f"{scenario.path.name}: mode {scenario.mode}: a realtime scenario is flown live "
            "(by a person, or on the real rig); an offline run flies lockstep scenarios")


def _one(scenario: Scenario, kind: tuple[str, str]) -> NodeSpec | None:
    specs = [s for s in scenario.nodes if (s.package, s.executable) == kind]
    if len(specs) > 1:
        raise NotOffline(f"{scenario.path.name}: {len(specs)} nodes of "
                           f"{kind[0]}/{kind[1]} ({[s.name for s in specs]}); an offline run "
                           "flies one of each")
    return specs[0] if specs else None


def _rig(section: _Section) -> Rig:
    try:
        return _load_rig(section.values.get("rig_file") or None)
    except RigConfigError as err:
        raise OfflineError(f"{section.node}: {err}") from None


@functools.lru_cache(maxsize=16)
def _load_rig(path: str | None) -> Rig:
    """A rig file read once per process (a sweep builds a graph per design; Rig is frozen)."""
    return load_rig(path)


def build(scenario: Scenario, duration: float | None = None,
          changes: Mapping[str, Mapping[str, Any]] | None = None, *,
          plant_rig: Mapping[str, Any] | None = None, law: LawFactory | None = None) -> Graph:
    """Build the run of a scenario for `duration` s of sim time, with `changes` over its params.

    changes: {node: {parameter: value}} (a sweep's design). plant_rig: RigParameters fields
    of the simulated rig alone (an unmodeled motor lag, say), unknown to controller and
    estimator. law: law(gains, design) in place of the built-in one, inside the same safety
    wrapper."""
    _refuse_live(scenario)
    duration = scenario.duration if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0):
        raise OfflineError(f"duration={duration!r} must be a finite number of seconds > 0")
    params = {name: dict(values) for name, values in scenario.params.items()}
    for node, values in (changes or {}).items():
        params.setdefault(node, {}).update(values)

    def section(spec: NodeSpec) -> _Section:
        return _Section(spec.name, node_params(params, spec.name))

    sim_spec = _one(scenario, SIM)
    if sim_spec is None:
        raise NotOffline(f"{scenario.path.name}: no heli_plant/sim node: nothing to fly")
    plant = _plant(section(sim_spec), duration, plant_rig)
    estimator = stream = None
    spec = _one(scenario, CONTROLLER)
    if spec is None:
        raise NotOffline(f"{scenario.path.name}: no heli_control/controller node: the "
                           "lockstep simulator would wait for voltages before sample 0")
    controller = _controller(section(spec), plant.rig.dt, law)
    spec = _one(scenario, ESTIMATOR)
    if spec is not None:
        estimator = _estimator(section(spec), controller)
    if controller.state_source == "estimate" and estimator is None:
        raise NotOffline(f"{scenario.path.name}: controller.state_source=estimate needs an "
                           "estimator node; the lockstep loop would stall at sample 0")
    reference = _one(scenario, REFERENCE)
    if reference is not None:
        try:
            stream = sim_time_stream(node_params(params, reference.name))
        except ProfileError as err:
            raise OfflineError(f"{reference.name}: {err}") from None
    return Graph(scenario, duration, plant, controller, estimator, stream,
                 reference.name if reference is not None else None)


def _plant(s: _Section, duration: float, plant_rig: Mapping[str, Any] | None) -> Plant:
    """The simulator's plant (heli_plant.build), in lockstep to the run's duration."""
    try:
        parts = build_plant(s.values, _rig(s).with_params(**(plant_rig or {})))
    except RigConfigError as err:
        raise OfflineError(f"{s.node}: {err}") from None
    except PlantRefused as err:
        raise OfflineError(f"{s.node}: {err}") from None
    return Plant(s.node, parts.plant, int(round(duration / parts.dt)))


def _controller(s: _Section, dt: float, law: LawFactory | None) -> Controller:
    """The controller's law and rules (heli_control.build)."""
    rig = _rig(s)
    try:
        parts = build_controller(s.values, rig)
    except ControllerRefused as err:
        raise OfflineError(f"{s.node}: {err}") from None
    if law is not None:
        if parts.design is None:
            raise s.error("law", "is a law of the user's: a law made from the design needs "
                          "the built-in design")
        parts.guard.law = law(gains_for(parts.design), parts.design)
    on_estimate = parts.state_source == "estimate"
    if on_estimate and parts.estimate_timeout_ns < int(round(dt * 1e9)):
        raise s.error("estimate_timeout", f"is shorter than the sample time {dt:g} s: every "
                      "sample would be answered with 0 V as stale")
    watch = EstimateWatch(parts.estimate_timeout_ns) if on_estimate else None
    return Controller(s.node, rig, parts.guard, ReferenceSchedule(), parts.reference_age,
                      parts.state_source, watch, parts.config)


def _estimator(s: _Section, controller: Controller | None) -> Estimator:
    """Build the estimator once it has heard the controller's status (sent before sample 0)."""
    try:
        parts = build_estimator(s.values, _rig(s))
    except EstimatorRefused as err:
        raise OfflineError(f"{s.node}: {err}") from None
    designer = parts.designer
    if designer is not None and designer.follows_controller():
        poles = [complex(z) for z in controller.report.poles] if controller else []
        designer.heard_poles = poles or None
        if not poles:
            raise OfflineError(
                f"{s.node}: the observer follows the controller's closed-loop poles, but "
                + ("the controller's status has none" if controller else "there is no "
                   "controller") + "; set controller_poles or poles")
        try:
            parts.estimation.swap(designer.build())
        except ObserverDesignError as err:
            raise OfflineError(f"{s.node}: {err}") from None
    return Estimator(s.node, parts.guard)
