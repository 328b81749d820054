"""The controller's plain objects from its parameters: the one place they are made.

The node, the offline engine, `heli design` and the studies all call build_controller.
DEFAULTS is the one table of the node's parameter defaults; the gains' defaults are the
lab's tuning of the mode (ControllerConfig's).
"""

from __future__ import annotations

import array
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.parameters import ParameterError
from heli_common.plugins import PluginError
from heli_control.design import STATE_SOURCES, ControllerConfig, ControllerDesign, design_controller
from heli_control.interface import ControlLaw, load_law
from heli_control.laws import Law, gains_for
from heli_control.safety import (
    ANGLE_MARGIN,
    MAX_RATE,
    REFERENCE_TIMEOUT,
    ReferenceAge,
    SafeLaw,
    StateBounds,
)
from heli_plant.model import Rig

#: The controller node's parameters but the gains, with their defaults.
DEFAULTS: dict[str, Any] = {
    "state_source": "measurement",
    "estimate_timeout": 0.05,
    "wait_for_reference": False,
    "reference_timeout": REFERENCE_TIMEOUT,
    "state_margin": ANGLE_MARGIN,
    "max_rate": MAX_RATE,
    "executor": "events",
    "law": "",
    "mode": "lqr",
}
#: Parameters declared as doubles: an integer is refused, as rclpy refuses it.
DOUBLES = ("estimate_timeout", "reference_timeout", "state_margin", "max_rate")


class BuildError(ValueError):
    """A configuration the controller refuses at start; the message names the value."""


@dataclass
class ControllerParts:
    """What the controller node runs: the law in its safety wrapper, reference age, settings."""

    state_source: str
    law_spec: str
    law: ControlLaw
    config: ControllerConfig | None
    design: ControllerDesign | None
    guard: SafeLaw
    reference_age: ReferenceAge
    estimate_timeout_ns: int
    wait_for_reference: bool


def plain(value: Any) -> Any:
    """A parameter value as a plain scalar or list (rclpy gives arrays as array.array)."""
    return list(value) if isinstance(value, (array.array, tuple, list)) else value


def _number(value: Any) -> Any:
    """A whole number of a numeric gain as a float, as the node's parameters take it."""
    if isinstance(value, list):
        return [_number(v) for v in value]
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def _value(params: Mapping[str, Any], name: str) -> Any:
    value = params.get(name)
    return DEFAULTS[name] if value is None else plain(value)


def _double(params: Mapping[str, Any], name: str) -> float:
    value = _value(params, name)
    if isinstance(value, bool) or not isinstance(value, float):
        raise BuildError(f"{name}={value!r} must be a double (e.g. {float(DEFAULTS[name])!r}), "
                         "as the node declares it")
    return value


def seconds_to_ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def build_controller(params: Mapping[str, Any], rig: Rig) -> ControllerParts:
    """Build the controller of params (missing ones: DEFAULTS) on rig; BuildError if refused."""
    state_source = _value(params, "state_source")
    if state_source not in STATE_SOURCES:
        raise BuildError(f"state_source={state_source!r} must be one of {list(STATE_SOURCES)}")
    spec = _value(params, "law")
    config = design = None
    if spec:
        try:
            law = load_law(spec, rig)
        except PluginError as err:
            raise BuildError(f"law={spec!r}: {err}") from None
    else:
        values = {"v_s0": rig.params.v_s0, **{k: _number(plain(v)) for k, v in params.items()
                                              if k in ControllerConfig.__dataclass_fields__
                                              and v is not None}}
        try:
            config = ControllerConfig.from_mapping(values)
            design = design_controller(rig, config)
        except ParameterError as err:
            raise BuildError(f"refused configuration: {err}") from None
        law = Law(gains_for(design))
    bounds = StateBounds.of_rig(rig, _double(params, "state_margin"),
                                _double(params, "max_rate"))
    guard = SafeLaw(law, rig.params.v_max, law_saturates=not spec, bounds=bounds)
    age = ReferenceAge(seconds_to_ns(_double(params, "reference_timeout")))
    return ControllerParts(state_source, spec, law, config, design, guard, age,
                           seconds_to_ns(_double(params, "estimate_timeout")),
                           bool(_value(params, "wait_for_reference")))
