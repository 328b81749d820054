"""The simulator's plain objects from its parameters: the one place they are made, for
the node and the offline engine. DEFAULTS is the one table of the node's parameter
defaults (heli_plant.parameters declares them from it; v_s0 and rate_hz default to the
rig file's).
"""

from __future__ import annotations

import array
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_plant.model import Rig
from heli_plant.plant import SimulatedRig

#: The simulator node's parameters but v_s0 and rate_hz (the rig's), with defaults.
DEFAULTS: dict[str, Any] = {
    "mode": "realtime",
    "initial_state": [0.0] * 6,
    "command_timeout": 0.1,
    "lockstep_timeout": 10.0,
    "lockstep_resend": 0.5,
    "stop_at": 0.0,
    "lockstep_min_subscribers": 1,
    "realtime_min_subscribers": 0,
    "start_timeout": 20.0,
    "noise_std": [0.0, 0.0, 0.0],
    "noise_seed": 0,
    "quantize": True,
    "substeps": 1,
    "executor": "events",
}


class BuildError(ValueError):
    """A configuration the simulator refuses at start; the message names the value."""


@dataclass
class PlantParts:
    """What the simulator node runs: the simulated rig at its sample period dt, and the
    seq of the last sample in lockstep (None: no end, stop_at 0)."""

    rig: Rig
    dt: float
    plant: SimulatedRig
    last_seq: int | None


def _value(params: Mapping[str, Any], name: str, default: Any = None) -> Any:
    value = params.get(name)
    value = (DEFAULTS[name] if default is None else default) if value is None else value
    return list(value) if isinstance(value, (array.array, tuple)) else value


def _double(params: Mapping[str, Any], name: str, default: float | None = None) -> float:
    value = _value(params, name, default)
    if isinstance(value, bool) or not isinstance(value, float):
        shown = float(DEFAULTS[name] if default is None else default)
        raise BuildError(f"{name}={value!r} must be a double (e.g. {shown!r}), as the node "
                         "declares it")
    return value


def build_plant(params: Mapping[str, Any], base: Rig) -> PlantParts:
    """The simulated rig of params ({parameter: value}; missing ones take DEFAULTS) on
    the rig file's rig `base`; BuildError when it is refused."""
    rig = base.with_params(v_s0=_double(params, "v_s0", base.params.v_s0))
    dt = 1.0 / _double(params, "rate_hz", 1.0 / base.params.sample_time)
    try:
        plant = SimulatedRig(rig, _value(params, "initial_state"), dt=dt,
                             substeps=int(_value(params, "substeps")),
                             quantize=bool(_value(params, "quantize")),
                             noise_std=_value(params, "noise_std"),
                             seed=int(_value(params, "noise_seed")))
    except (TypeError, ValueError) as err:
        raise BuildError(str(err)) from None
    stop_at = _double(params, "stop_at")
    return PlantParts(rig, dt, plant, int(round(stop_at / dt)) if stop_at > 0 else None)
