"""The estimator's plain objects from its parameters: the one place they are made.

For the node, the offline engine, `heli design` and the studies. DEFAULTS is the one table
of the node's parameter defaults (v_s0 and sample_time: the rig file's).
"""

from __future__ import annotations

import array
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.plugins import PluginError
from heli_estimator.design import DEFAULT_FR, DEFAULT_SPREAD, ObserverDesignError
from heli_estimator.estimation import Estimation, initial_estimate
from heli_estimator.interface import ANGLE_MARGIN, SafeEstimator, angle_bounds, load_estimator
from heli_estimator.kalman import (
    DEFAULT_INITIAL_COVARIANCE,
    DEFAULT_INPUT_NOISE,
    DEFAULT_PROCESS_NOISE,
)
from heli_plant.model import ANGLE_NAMES, Rig

#: The estimator node's parameters but v_s0 and sample_time (the rig's), with their
#: defaults; an empty number array is declared unset (ROS cannot type an empty list).
DEFAULTS: dict[str, Any] = {
    "state_margin": ANGLE_MARGIN,
    "executor": "events",
    "estimator": "",
    "method": "luenberger",
    "measured": list(ANGLE_NAMES),
    "fr": DEFAULT_FR,
    "spread": DEFAULT_SPREAD,
    "poles": [],
    "pole_overrides": [],
    "controller_poles": [],
    "process_noise": list(DEFAULT_PROCESS_NOISE),
    "input_noise": list(DEFAULT_INPUT_NOISE),
    "measurement_noise": [],
    "noise_std": [0.0, 0.0, 0.0],
    "time_varying": False,
    "initial_covariance": list(DEFAULT_INITIAL_COVARIANCE),
    "initial_estimate": [0.0] * 6,
}
#: Parameters declared as doubles: an integer is refused, as rclpy refuses it.
DOUBLES = ("v_s0", "sample_time", "state_margin")


class BuildError(ValueError):
    """A configuration the estimator refuses at start; the message names the value."""


@dataclass
class EstimatorParts:
    """What the estimator node runs: its rig, the estimator in its guard, designer and
    Estimation."""

    rig: Rig
    sample_time: float
    spec: str
    estimation: Estimation | None
    designer: Any  # heli_estimator.parameters.ObserverDesigner | None
    guard: SafeEstimator


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, (array.array, tuple, list)) else value


def _double(params: Mapping[str, Any], name: str, default: float) -> float:
    value = params.get(name)
    value = default if value is None else value
    if isinstance(value, bool) or not isinstance(value, float):
        raise BuildError(f"{name}={value!r} must be a double (e.g. {float(default)!r}), as "
                         "the node declares it")
    return value


def build_estimator(params: Mapping[str, Any], base: Rig) -> EstimatorParts:
    """Build the estimator of params (missing ones: DEFAULTS) on rig `base`; BuildError if
    refused."""
    from heli_estimator.parameters import DESIGN_PARAMETERS, ObserverDesigner

    sample_time = _double(params, "sample_time", base.params.sample_time)
    rig = base.with_params(v_s0=_double(params, "v_s0", base.params.v_s0),
                           sample_time=sample_time)
    bounds = angle_bounds(rig, _double(params, "state_margin", DEFAULTS["state_margin"]))
    spec = params.get("estimator") or DEFAULTS["estimator"]
    if spec:
        try:
            estimator = load_estimator(spec, rig)
        except PluginError as err:
            raise BuildError(f"estimator={spec!r}: {err}") from None
        return EstimatorParts(rig, sample_time, spec, None, None,
                              SafeEstimator(estimator, bounds))
    config = {}
    for name in DESIGN_PARAMETERS + ("initial_estimate",):
        value = params.get(name)
        config[name] = _plain(DEFAULTS[name] if value is None else value)
    designer = ObserverDesigner(rig, sample_time, config)
    p = rig.params
    try:
        x0 = initial_estimate(config["initial_estimate"])
        estimation = Estimation(designer.build(), x0, p.pitch_limits, p.elevation_limits)
    except ObserverDesignError as err:
        raise BuildError(str(err)) from None
    return EstimatorParts(rig, sample_time, spec, estimation, designer,
                          SafeEstimator(estimation, bounds))
