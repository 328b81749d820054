"""A lockstep scenario's nodes as the plain objects they call, made from their sections of
the params file as each node makes them (its parameters' defaults, its refusals), for
one offline run without the middleware: the simulated rig and its lockstep rule, the
estimator, the controller with its reference schedule, the scripted reference stream.

Only what a lockstep graph of these nodes runs: a scenario flown by a person (a gamepad,
the keyboard) or on the real rig is refused by name (OfflineError).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.parameters import ParameterError
from heli_common.plugins import PluginError
from heli_common.scenario import NodeSpec, Scenario, node_params
from heli_control.design import STATE_SOURCES, ControllerConfig, design_controller
from heli_control.interface import LawReport, load_law
from heli_control.laws import Law, gains_for
from heli_control.safety import (
    ANGLE_MARGIN,
    MAX_RATE,
    REFERENCE_TIMEOUT,
    EstimateWatch,
    ReferenceAge,
    SafeLaw,
    StateBounds,
)
from heli_control.schedule import ReferenceSchedule
from heli_estimator.design import DEFAULT_FR, DEFAULT_SPREAD, ObserverDesignError
from heli_estimator.estimation import Estimation, initial_estimate
from heli_estimator.interface import ANGLE_MARGIN as ESTIMATOR_MARGIN
from heli_estimator.interface import (
    EstimatorReport,
    SafeEstimator,
    angle_bounds,
    load_estimator,
)
from heli_estimator.kalman import (
    DEFAULT_INITIAL_COVARIANCE,
    DEFAULT_INPUT_NOISE,
    DEFAULT_PROCESS_NOISE,
)
from heli_estimator.parameters import DESIGN_PARAMETERS, ObserverDesigner, plain
from heli_joystick.profile import ProfileError, ReferenceStream, sim_time_stream
from heli_plant.clocking import LockstepLoop
from heli_plant.model import ANGLE_NAMES, Rig, RigConfigError, load_rig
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

#: The parameters of each node that an offline run reads, with the node's defaults
#: (test_offline holds them equal to what the nodes declare).
SIM_DEFAULTS = {"initial_state": [0.0] * 6, "noise_std": [0.0, 0.0, 0.0], "noise_seed": 0,
                "quantize": True, "substeps": 1}
#: The run id of an offline run's messages (heli_common.runs): one graph, nobody else's.
OFFLINE_RUN_ID = 0
CONTROLLER_DEFAULTS = {"state_source": "measurement", "estimate_timeout": 0.05, "law": "",
                       "reference_timeout": REFERENCE_TIMEOUT, "state_margin": ANGLE_MARGIN,
                       "max_rate": MAX_RATE}
ESTIMATOR_DEFAULTS = {
    "estimator": "", "state_margin": ESTIMATOR_MARGIN, "method": "luenberger",
    "measured": list(ANGLE_NAMES), "fr": DEFAULT_FR,
    "spread": DEFAULT_SPREAD, "poles": [], "pole_overrides": [], "controller_poles": [],
    "process_noise": list(DEFAULT_PROCESS_NOISE), "input_noise": list(DEFAULT_INPUT_NOISE),
    "measurement_noise": [], "time_varying": False,
    "initial_covariance": list(DEFAULT_INITIAL_COVARIANCE), "initial_estimate": [0.0] * 6}


class OfflineError(ValueError):
    """A node's refusal of its configuration in an offline run; the message names the
    node and the value."""


class NotOffline(OfflineError):
    """A scenario no offline run can fly (a person or the real rig flies it, or its graph
    has no lockstep counterpart); the message names the scenario and the node."""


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
    """The `controller` node: its law inside the safety wrapper, its references, and on
    estimates the stale-estimate watch."""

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
    """One node's parameters from the params file, read with the node's defaults and its
    types (a double given as an integer is refused, as rclpy refuses it)."""

    def __init__(self, node: str, values: Mapping[str, Any], defaults: Mapping[str, Any]):
        self.node = node
        self.values = dict(values)
        self.defaults = defaults

    def error(self, name: str, text: str) -> OfflineError:
        return OfflineError(f"{self.node}.{name}={self.values.get(name)!r}: {text}")

    def get(self, name: str, default: Any = None) -> Any:
        if name in self.values:
            return self.values[name]
        return self.defaults.get(name, default)

    def double(self, name: str, default: float) -> float:
        value = self.get(name, default)
        if isinstance(value, bool) or not isinstance(value, float):
            raise self.error(name, f"must be a double (e.g. {float(default)!r}), as the "
                             "node declares it")
        return value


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
        return _load_rig(section.get("rig_file") or None)
    except RigConfigError as err:
        raise OfflineError(f"{section.node}: {err}") from None


@functools.lru_cache(maxsize=16)
def _load_rig(path: str | None) -> Rig:
    """A rig file read once per process (a sweep builds a graph per design; Rig is frozen)."""
    return load_rig(path)


def build(scenario: Scenario, duration: float | None = None,
          changes: Mapping[str, Mapping[str, Any]] | None = None) -> Graph:
    """The run of a scenario for `duration` s of sim time (default: the scenario's), with
    `changes` {node: {parameter: value}} over its params file (a design of a sweep)."""
    _refuse_live(scenario)
    duration = scenario.duration if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0):
        raise OfflineError(f"duration={duration!r} must be a finite number of seconds > 0")
    params = {name: dict(values) for name, values in scenario.params.items()}
    for node, values in (changes or {}).items():
        params.setdefault(node, {}).update(values)

    def section(spec: NodeSpec, defaults: Mapping[str, Any]) -> _Section:
        return _Section(spec.name, node_params(params, spec.name), defaults)

    sim_spec = _one(scenario, SIM)
    if sim_spec is None:
        raise NotOffline(f"{scenario.path.name}: no heli_plant/sim node: nothing to fly")
    plant = _plant(section(sim_spec, SIM_DEFAULTS), duration)
    estimator = stream = None
    spec = _one(scenario, CONTROLLER)
    if spec is None:
        raise NotOffline(f"{scenario.path.name}: no heli_control/controller node: the "
                           "lockstep simulator would wait for voltages before sample 0")
    controller = _controller(section(spec, CONTROLLER_DEFAULTS), plant.rig.dt)
    spec = _one(scenario, ESTIMATOR)
    if spec is not None:
        estimator = _estimator(section(spec, ESTIMATOR_DEFAULTS), controller)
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


def _plant(s: _Section, duration: float) -> Plant:
    """As heli_plant.simulator.Simulator makes its plant, in lockstep to stop_at."""
    base = _rig(s)
    rig = base.with_params(v_s0=s.double("v_s0", base.params.v_s0))
    rate_hz = s.double("rate_hz", 1.0 / base.params.sample_time)
    dt = 1.0 / rate_hz
    try:
        plant = SimulatedRig(rig, s.get("initial_state"), dt=dt, substeps=int(s.get("substeps")),
                             quantize=bool(s.get("quantize")), noise_std=s.get("noise_std"),
                             seed=int(s.get("noise_seed")))
    except (TypeError, ValueError) as err:
        raise OfflineError(f"{s.node}: {err}") from None
    return Plant(s.node, plant, int(round(duration / dt)))


def _controller(s: _Section, dt: float) -> Controller:
    """As heli_control.controller_node.Controller makes its law and rules."""
    rig = _rig(s)
    state_source = s.get("state_source")
    if state_source not in STATE_SOURCES:
        raise s.error("state_source", f"must be one of {list(STATE_SOURCES)}")
    timeout_ns = int(round(s.double("estimate_timeout", 0.05) * 1e9))
    if state_source == "estimate" and timeout_ns < int(round(dt * 1e9)):
        raise s.error("estimate_timeout", f"is shorter than the sample time {dt:g} s: every "
                      "sample would be answered with 0 V as stale")
    spec = s.get("law")
    config = None
    if spec:
        try:
            law = load_law(spec, rig)
        except PluginError as err:
            raise OfflineError(f"{s.node}: law={spec!r}: {err}") from None
    else:
        values = {"v_s0": rig.params.v_s0, **{k: v for k, v in s.values.items()
                                              if k in ControllerConfig.__dataclass_fields__}}
        try:
            config = ControllerConfig.from_mapping(values)
            law = Law(gains_for(design_controller(rig, config)))
        except ParameterError as err:
            raise OfflineError(f"{s.node}: refused configuration: {err}") from None
    guard = SafeLaw(law, rig.params.v_max, law_saturates=not spec,
                    bounds=StateBounds.of_rig(rig, s.double("state_margin", ANGLE_MARGIN),
                                              s.double("max_rate", MAX_RATE)))
    watch = EstimateWatch(timeout_ns) if state_source == "estimate" else None
    age = ReferenceAge(int(round(s.double("reference_timeout", REFERENCE_TIMEOUT) * 1e9)))
    return Controller(s.node, rig, guard, ReferenceSchedule(), age, state_source, watch,
                      config)


def _estimator(s: _Section, controller: Controller | None) -> Estimator:
    """As heli_estimator.estimator_node.Estimator makes its estimator, once it has heard
    the controller's status (published at the controller's start, before sample 0)."""
    base = _rig(s)
    sample_time = s.double("sample_time", base.params.sample_time)
    rig = base.with_params(v_s0=s.double("v_s0", base.params.v_s0), sample_time=sample_time)
    bounds = angle_bounds(rig, s.double("state_margin", ESTIMATOR_MARGIN))
    spec = s.get("estimator")
    if spec:
        try:
            return Estimator(s.node, SafeEstimator(load_estimator(spec, rig), bounds))
        except PluginError as err:
            raise OfflineError(f"{s.node}: estimator={spec!r}: {err}") from None
    config = {name: plain(s.get(name)) for name in DESIGN_PARAMETERS + ("initial_estimate",)}
    designer = ObserverDesigner(rig, sample_time, config)
    p = rig.params
    try:
        x0 = initial_estimate(config["initial_estimate"])
        estimation = Estimation(designer.build(), x0, p.pitch_limits, p.elevation_limits)
        if designer.follows_controller():
            poles = [complex(z) for z in controller.report.poles] if controller else []
            designer.heard_poles = poles or None
            if not poles:
                raise OfflineError(
                    f"{s.node}: the observer follows the controller's closed-loop poles, but "
                    + ("the controller's status has none" if controller else "there is no "
                       "controller") + "; set controller_poles or poles")
            estimation.swap(designer.build())
    except ObserverDesignError as err:
        raise OfflineError(f"{s.node}: {err}") from None
    return Estimator(s.node, SafeEstimator(estimation, bounds))
