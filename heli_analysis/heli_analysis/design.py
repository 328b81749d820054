"""`heli design <params.yaml> [--json]`: the rig's constants (K_f, K1, K2, K3, ...)
and, when the file configures them, the controller's and the estimator's designs, each
the design's own as_dict() (heli_control.design, heli_estimator) plus, for the
estimator, the error of the simulated sensors (quantization plus the file's simulator
noise_std, heli_plant.encoder) and the estimate noise it would give.

The rig is the one in the file's `rig_file` (default config/helicopter.yaml), with the
controller's `v_s0` if it sets one: the numbers the controller designs with. The
estimator's arc rule needs the controller's closed-loop poles: the estimator section's
`controller_poles` if set, else those of the file's controller design.

Where the file names a class of one's own (the controller's `law`, the estimator's
`estimator`: docs/your-own-controller.md), its section is what that class reports of
itself (LawReport / EstimatorReport as_dict, with `law` or `estimator` naming it),
made as the node makes it: the built-in design's parameters do not apply to it.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

from heli_common.parameters import ParameterError
from heli_common.params_file import ParamsFileError, node_params, read_params_file
from heli_common.plugins import PluginError
from heli_control.design import ControllerConfig, design_controller
from heli_control.interface import load_law
from heli_estimator.design import (
    DEFAULT_FR,
    DEFAULT_SPREAD,
    ObserverDesignError,
    design_observer,
    pairs_to_poles,
    require_observable,
    triples_to_overrides,
)
from heli_estimator.interface import load_estimator
from heli_estimator.kalman import (
    DEFAULT_INITIAL_COVARIANCE,
    DEFAULT_INPUT_NOISE,
    DEFAULT_PROCESS_NOISE,
    design_kalman,
)
from heli_estimator.observer import discretize
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES, STATE_NAMES, Rig, RigConfigError, load_rig, part4_model

Params = dict[str, dict[str, Any]]


class DesignError(ValueError):
    """A design the file asks for that cannot be made; printed, exit non-zero. `report`:
    what could be reported before the refusal, printed first."""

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
    """{"rig": ..., "controller": ..., "estimator": ...}; a section only when the file
    configures that node."""
    rig = rig_for(params)
    report: dict[str, Any] = {"rig": rig.constants()}
    for key, section in (("controller", controller_section), ("estimator", estimator_section)):
        values = section(rig, params)
        if values is not None:
            report[key] = values
    return report


# -- the controller ------------------------------------------------------------------------

def controller_section(rig: Rig, params: Params) -> dict | None:
    """The controller's design (ControllerDesign.as_dict) for the file's controller
    section, or None when it has none; DesignError with the reason when refused."""
    if "controller" not in params:
        return None
    spec = node_params(params, "controller").get("law")
    if spec:
        try:
            law = load_law(str(spec), rig)
        except PluginError as err:
            raise DesignError(f"controller: law={spec!r}: {err}") from None
        return {"law": str(spec), **law.report().as_dict()}
    try:
        config = ControllerConfig.from_mapping(node_params(params, "controller"))
        design = design_controller(rig, config)
    except (ParameterError, TypeError, ValueError) as err:
        raise DesignError(f"controller: {err}") from None
    return design.as_dict()


# -- the estimator -------------------------------------------------------------------------

def estimator_section(rig: Rig, params: Params) -> dict | None:
    """The estimator's design (DiscreteObserver or KalmanFilter as_dict) for the file's
    estimator section, with the simulated sensors' error std (sensor_noise_std) and the
    estimate noise it gives, or None when the file has none. An unobservable set or
    poles that cannot be placed raise DesignError, with the observability reported."""
    spec = node_params(params, "estimator").get("estimator") if "estimator" in params \
        else None
    if spec:
        p = node_params(params, "estimator")
        v_s0 = float(p["v_s0"]) if p.get("v_s0") is not None else rig.params.v_s0
        own_rig = rig.with_params(v_s0=v_s0, sample_time=_sample_time(rig, p))
        try:
            estimator = load_estimator(str(spec), own_rig)
        except PluginError as err:
            raise DesignError(f"estimator: estimator={spec!r}: {err}") from None
        return {"estimator": str(spec), **estimator.report().as_dict()}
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
    """(the DiscreteObserver or KalmanFilter the file's estimator section designs, the rig
    it believes in), or None when the file has none; DesignError when refused, with
    the observability reported."""
    if "estimator" not in params:
        return None
    p = node_params(params, "estimator")
    if p.get("v_s0") is not None:
        rig = rig.with_params(v_s0=float(p["v_s0"]))
    A, B = part4_model(rig)
    measured = [str(m) for m in p.get("measured", ANGLE_NAMES)]
    try:
        _, obs = require_observable(A, measured)
    except ObserverDesignError as err:
        raise _refused(err, rig, measured=measured, observability_rank=err.rank,
                       unobservable=list(err.unobservable)) from None
    method = p.get("method", "luenberger")
    try:
        if method == "kalman":
            estimator = _kalman(rig, p, A, B, measured)
        elif method == "luenberger":
            estimator = _luenberger(rig, params, p, A, B, measured)
        else:
            raise DesignError(f"estimator: method={method!r} must be luenberger or kalman",
                              {"rig": rig.constants()})
    except ObserverDesignError as err:
        head = {"method": "kalman"} if method == "kalman" else {}
        raise _refused(err, rig, **head, measured=measured, observability_rank=obs.rank,
                       unobservable=[]) from None
    return estimator, rig


def _refused(err: ObserverDesignError, rig: Rig, **section) -> DesignError:
    return DesignError(f"estimator: {err}", {"rig": rig.constants(), "estimator": section})


def _luenberger(rig: Rig, params: Params, p: dict, A, B, measured):
    poles = pairs_to_poles("estimator.poles", p["poles"]) if p.get("poles") else None
    overrides = triples_to_overrides("estimator.pole_overrides", p.get("pole_overrides", []))
    controller = _controller_poles(rig, params, p) if poles is None else None
    design = design_observer(A, measured, poles=poles, controller_poles=controller,
                             fr=float(p.get("fr", DEFAULT_FR)),
                             spread=float(p.get("spread", DEFAULT_SPREAD)),
                             overrides=overrides)
    return discretize(design, A, B, _sample_time(rig, p), rig.V_s_star)


def _kalman(rig: Rig, p: dict, A, B, measured):
    return design_kalman(
        A, B, measured, _sample_time(rig, p), rig.V_s_star,
        counts_per_rev=rig.params.counts_per_rev,
        process_noise=_floats(p.get("process_noise", DEFAULT_PROCESS_NOISE)),
        input_noise=_floats(p.get("input_noise", DEFAULT_INPUT_NOISE)),
        measurement_noise=_floats(p.get("measurement_noise") or []),
        noise_std=_floats(p.get("noise_std") or [0.0, 0.0, 0.0]),
        time_varying=bool(p.get("time_varying", False)),
        initial_covariance=_floats(p.get("initial_covariance", DEFAULT_INITIAL_COVARIANCE)))


def _sample_time(rig: Rig, p: dict) -> float:
    return float(p.get("sample_time", rig.params.sample_time))


def _floats(values) -> list[float]:
    try:
        return [float(v) for v in values]
    except (TypeError, ValueError):
        raise DesignError(f"estimator: {values!r} must be an array of numbers") from None


def _controller_poles(rig: Rig, params: Params, estimator: dict) -> np.ndarray:
    if estimator.get("controller_poles"):
        return pairs_to_poles("estimator.controller_poles", estimator["controller_poles"])
    controller = controller_section(rig, params)
    if not controller or not controller.get("closed_loop_poles"):
        raise DesignError(
            "estimator: the arc rule needs the controller's closed-loop poles: configure the "
            "controller (heli_control, an LQR mode) in this file, or set "
            "estimator.controller_poles ([re, im] pairs) or estimator.poles")
    return np.array([complex(re, im) for re, im in controller["closed_loop_poles"]])


def _sensor_noise(rig: Rig, params: Params, measured) -> list[float]:
    """The std of the simulated sensors' error on the measured channels, rad:
    sqrt(q^2/12 + noise_std^2) with the file's simulator noise_std (heli_plant.encoder)."""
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
