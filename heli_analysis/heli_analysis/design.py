"""`heli design`: the rig's constants and the controller's and estimator's designs.

Each design is its own as_dict(), plus for the estimator the simulated sensors' error
(quantization plus the file's noise_std) and the estimate noise it would give. The rig is
the file's `rig_file` (default config/helicopter.yaml) with the controller's `v_s0` if set:
the numbers the controller designs with. The estimator's arc rule takes the estimator's
`controller_poles` if set, else the file's controller design's poles. A class of one's own
(the controller's `law`, the estimator's `estimator`) is reported as it reports itself, made
as the node makes it; the built-in design's parameters do not apply to it.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from heli_common.params_file import ParamsFileError, node_params, read_params_file
from heli_control.build import BuildError as ControllerRefused
from heli_control.build import build_controller
from heli_estimator.build import BuildError as EstimatorRefused
from heli_estimator.build import EstimatorParts, build_estimator
from heli_estimator.design import ObserverDesignError, require_observable
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES, STATE_NAMES, Rig, RigConfigError, load_rig, part4_model

Params = dict[str, dict[str, Any]]


class DesignError(ValueError):
    """A design the file asks for that cannot be made; `report` is what could be reported first."""

    def __init__(self, message: str, report: dict | None = None):
        super().__init__(message)
        self.report = report


def add_arguments(parser) -> None:
    parser.add_argument("params", help="a ROS 2 params file (e.g. config/part3_lqr.yaml)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def rig_for(params: Params) -> Rig:
    controller = node_params(params, "controller")
    rig_file = controller.get("rig_file") or node_params(params, "sim").get("rig_file") or None
    return load_rig(rig_file, v_s0=controller.get("v_s0"))


def build_report(params: Params) -> dict[str, Any]:
    """Return {"rig", "controller", "estimator"}, a section only for a node the file configures."""
    rig = rig_for(params)
    report: dict[str, Any] = {"rig": rig.constants()}
    for key, section in (("controller", controller_section), ("estimator", estimator_section)):
        values = section(rig, params)
        if values is not None:
            report[key] = values
    return report


# -- the controller ------------------------------------------------------------------------

def controller_section(rig: Rig, params: Params) -> dict | None:
    """Return the controller's design as the node makes it, or None; DesignError if refused.

    A law of one's own gives its report."""
    if "controller" not in params:
        return None
    try:
        parts = build_controller(node_params(params, "controller"), rig)
    except ControllerRefused as err:
        raise DesignError(f"controller: {err}") from None
    if parts.law_spec:
        return {"law": parts.law_spec, **parts.law.report().as_dict()}
    return parts.design.as_dict()


# -- the estimator -------------------------------------------------------------------------

def estimator_section(rig: Rig, params: Params) -> dict | None:
    """Return the estimator's design with the sensors' error and its estimate noise, or None.

    An unobservable set or poles that cannot be placed raise DesignError, with the
    observability reported."""
    spec = node_params(params, "estimator").get("estimator") if "estimator" in params \
        else None
    if spec:
        try:
            parts = build_estimator(node_params(params, "estimator"), rig)
        except EstimatorRefused as err:
            raise DesignError(f"estimator: {err}") from None
        return {"estimator": parts.spec, **parts.guard.estimator.report().as_dict()}
    built = estimator_for(rig, params)
    if built is None:
        return None
    estimator, rig = built
    out = estimator.as_dict()
    noise = _sensor_noise(rig, params, estimator.measured)
    out["sensor_noise_std"] = noise
    std = estimator.noise_std(noise)
    out["estimate_noise_std"] = {name: float(v) for name, v in zip(STATE_NAMES, std)}
    return out


def estimator_for(rig: Rig, params: Params):
    """Return (observer, the rig it believes in) of the estimator section, or None; DesignError."""
    parts = estimator_parts(rig, params)
    return None if parts is None else (parts.estimation.observer, parts.rig)


def estimator_parts(rig: Rig, params: Params) -> EstimatorParts | None:
    """Build the file's built-in estimator as the node does, or None; DesignError if refused.

    When the arc rule follows the controller, it has heard the poles of the file's
    controller design."""
    if "estimator" not in params:
        return None
    p = node_params(params, "estimator")
    belief = rig.with_params(v_s0=float(p["v_s0"])) if p.get("v_s0") is not None else rig
    A, _ = part4_model(belief)
    measured = [str(m) for m in p.get("measured", ANGLE_NAMES)]
    try:
        _, obs = require_observable(A, measured)
    except ObserverDesignError as err:
        raise _refused(err, belief, measured=measured, observability_rank=err.rank,
                       unobservable=list(err.unobservable)) from None
    method = p.get("method", "luenberger")
    if method not in ("luenberger", "kalman"):
        raise DesignError(f"estimator: method={method!r} must be luenberger or kalman",
                          {"rig": belief.constants()})
    head = {"method": "kalman"} if method == "kalman" else {}
    try:
        parts = build_estimator(p, rig)
        if parts.designer.follows_controller():
            parts.designer.heard_poles = _controller_poles(rig, params)
            parts.estimation.swap(parts.designer.build())
    except (EstimatorRefused, ObserverDesignError) as err:
        raise _refused(err, belief, **head, measured=measured, observability_rank=obs.rank,
                       unobservable=[]) from None
    return parts


def _refused(err: Exception, rig: Rig, **section) -> DesignError:
    return DesignError(f"estimator: {err}", {"rig": rig.constants(), "estimator": section})


def _floats(values) -> list[float]:
    try:
        return [float(v) for v in values]
    except (TypeError, ValueError):
        raise DesignError(f"estimator: {values!r} must be an array of numbers") from None


def _controller_poles(rig: Rig, params: Params) -> list[complex]:
    controller = controller_section(rig, params)
    if not controller or not controller.get("closed_loop_poles"):
        raise DesignError(
            "estimator: the arc rule needs the controller's closed-loop poles: configure the "
            "controller (heli_control, an LQR mode) in this file, or set "
            "estimator.controller_poles ([re, im] pairs) or estimator.poles")
    return [complex(re, im) for re, im in controller["closed_loop_poles"]]


def _sensor_noise(rig: Rig, params: Params, measured) -> list[float]:
    """Return the simulated sensors' error std (rad) per measured channel: sqrt(q^2/12 + std^2)."""
    std = node_params(params, "sim").get("noise_std") or [0.0, 0.0, 0.0]
    try:
        variance = Encoders.of_rig(rig).measurement_variance(_floats(std), measured)
    except ValueError as err:
        raise DesignError(f"sim: {err}", {"rig": rig.constants()}) from None
    return [math.sqrt(v) for v in variance]


# -- the verb ------------------------------------------------------------------------------

def _text(report: dict[str, Any]) -> str:
    lines = []
    for section, values in report.items():
        lines.append(f"{section}:")
        for key, value in values.items():
            if isinstance(value, float):
                value = f"{value:.6g}"
            lines.append(f"  {key:20s} {value}")
    return "\n".join(lines)


def run(args) -> int:
    try:
        params = read_params_file(args.params)
        report = build_report(params)
    except (ParamsFileError, RigConfigError) as err:
        print(f"heli design: {err}", file=sys.stderr)
        return 2
    except DesignError as err:
        if err.report is not None:
            print(json.dumps(err.report, indent=2) if args.json else _text(err.report))
        print(f"heli design: {args.params}: {err}", file=sys.stderr)
        return 1
    print(json.dumps(report, indent=2) if args.json else _text(report))
    return 0
