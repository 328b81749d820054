"""The estimator's parameters, and what a set of their values designs (ObserverDesigner).

A change is checked by designing it; refusals raise ObserverDesignError naming the value.
"""

from __future__ import annotations

import math
from typing import Any

from heli_common import topics
from heli_common.parameters import descriptor, fixed
from heli_estimator.build import DEFAULTS
from heli_estimator.design import (
    ObserverDesignError,
    design_observer,
    pairs_to_poles,
    require_observable,
    triples_to_overrides,
)
from heli_estimator.estimation import initial_estimate
from heli_estimator.kalman import (
    METHODS,
    KalmanDesignError,
    design_kalman,
)
from heli_estimator.observer import DiscreteObserver, discretize
from heli_plant.model import Rig, part4_model

#: The estimator's safety parameters: fixed for the run (refuse_fixed).
ESTIMATOR_FIXED = ("state_margin",)
#: Parameters that change the observer's design (validated by designing it).
DESIGN_PARAMETERS = ("method", "measured", "fr", "spread", "poles", "pole_overrides",
                     "controller_poles", "process_noise", "input_noise",
                     "measurement_noise", "noise_std", "time_varying", "initial_covariance")
#: Number arrays declared with dynamic typing: ROS cannot type an empty list (`[]`
#: arrives as a byte array), a user must be able to clear them, and a YAML list of
#: whole numbers (`[0, 1, 0]`) arrives as integers; numbers() checks what they hold.
NUMBER_ARRAYS = ("poles", "pole_overrides", "controller_poles", "process_noise",
                 "input_noise", "measurement_noise", "noise_std", "initial_covariance")
#: Parameters only the Kalman filter reads (the Luenberger observer ignores them).
KALMAN_PARAMETERS = ("process_noise", "input_noise", "measurement_noise", "noise_std",
                     "time_varying", "initial_covariance")


def declare_estimator_parameters(node, base: Rig) -> None:
    """Declare the parameters every estimator node has, whatever its estimator (but rig_file)."""
    d = descriptor
    node.declare_parameter("v_s0", base.params.v_s0, d(
        "Hover voltage sum of the rig the observer believes in, V: sets V_s* of the "
        "deviations V_s~ = V_s - V_s* it predicts with", 0.1, 20.0, read_only=True))
    node.declare_parameter("sample_time", base.params.sample_time, d(
        "Sample period the observer is discretized at (ZOH), s", 1e-5, 1.0, read_only=True))
    node.declare_parameter("state_margin", DEFAULTS["state_margin"], fixed(
        "A measurement whose pitch or elevation is this far (rad) beyond the stops is "
        "not one the rig can show: not estimated (a NaN estimate, the estimator not "
        "stepped)", 0.0, 3.0))
    node.declare_parameter("executor", DEFAULTS["executor"], d(
        "events | single_threaded (read from the command line at start)", read_only=True))
    node.declare_parameter("estimator", DEFAULTS["estimator"], d(
        "A state estimator of your own, package.module:Class (made as Class(rig)); "
        "empty: the built-in one, by method (docs/your-own-controller.md)", read_only=True))


def declare_design_parameters(node) -> None:
    """Declare the built-in estimator's parameters: DESIGN_PARAMETERS, initial_estimate."""
    d = descriptor
    node.declare_parameter("method", DEFAULTS["method"], d(
        "luenberger (the lab's: poles placed on the arc, or given) | kalman (the gain "
        "from process_noise, input_noise and measurement_noise)"))
    node.declare_parameter("measured", DEFAULTS["measured"], d(
        "Measured angles, a subset of pitch, elevation, travel; must make the model "
        "observable (e.g. [elevation, travel]; [pitch, elevation] is refused)"))
    node.declare_parameter("fr", DEFAULTS["fr"], d(
        "Arc rule: observer pole radius r = fr * max|controller closed-loop pole| "
        "(lab: 8)", 1e-3, 1000.0))
    node.declare_parameter("spread", DEFAULTS["spread"], d(
        "Arc rule: the six poles -r exp(j phi), phi evenly over [-spread, spread], rad "
        "(lab: pi/8, i.e. steps of pi/20)", 0.0, math.pi / 2))
    node.declare_parameter("poles", _unset("poles"), _any_array(d(
        "Explicit observer poles as [re, im] pairs (12 numbers); empty: the arc rule")))
    node.declare_parameter("pole_overrides", _unset("pole_overrides"), _any_array(d(
        "Replace poles by index: [index, re, im] triples; the lab's two-sensor tuning "
        "is [0, -1.5, 0.25, 5, -1.5, -0.25]")))
    node.declare_parameter("controller_poles", _unset("controller_poles"), _any_array(d(
        "Controller closed-loop poles for the arc as [re, im] pairs; empty: follow "
        "/heli/controller/status")))
    node.declare_parameter("process_noise", DEFAULTS["process_noise"], _any_array(d(
        "kalman: continuous-time intensity W of white state noise w in x_dot = A x + "
        "B (u + d) + w, per state [p, p_dot, e, e_dot, travel, travel_rate]: 6 entries "
        "(diagonal) or 36 (row-major); symmetric, >= 0; on a rate in (rad/s^2)^2 s")))
    node.declare_parameter("input_noise", DEFAULTS["input_noise"], _any_array(d(
        "kalman: continuous-time intensity S of white input-voltage noise d on "
        "[V_s, V_d], V^2 s: 2 entries (diagonal) or 4; symmetric, >= 0")))
    node.declare_parameter("measurement_noise", _unset("measurement_noise"), _any_array(d(
        "kalman: covariance R of the measured angles' noise, rad^2: one entry per "
        "measured channel (diagonal) or m*m; symmetric, > 0; empty: the sensors' error "
        "variance q^2/12 + noise_std^2 of each measured angle, q = 2 pi/counts_per_rev "
        "(`heli estimate-noise <bag>` measures it)")))
    node.declare_parameter("noise_std", DEFAULTS["noise_std"], _any_array(d(
        "kalman: std of the white noise the sensors add on top of encoder quantization, "
        "pitch, elevation, travel, rad: the simulator's noise_std (a scenario sets both "
        "in its /** section); with measurement_noise empty, R = q^2/12 + noise_std^2")))
    node.declare_parameter("time_varying", DEFAULTS["time_varying"], d(
        "kalman: run the time-varying filter from initial_covariance at each start "
        "(and after a design change), switching to the steady-state gain once its gain "
        "has converged; false: the steady-state gain throughout"))
    node.declare_parameter("initial_covariance", DEFAULTS["initial_covariance"],
                           _any_array(d(
        "kalman, time_varying: covariance P0 of initial_estimate, 6 entries (diagonal) "
        "or 36; symmetric, >= 0")))
    node.declare_parameter("initial_estimate", DEFAULTS["initial_estimate"], d(
        "Estimate before the first sample, [p, p_dot, e, e_dot, travel, travel_rate] "
        "(rad, rad/s); setting it live restarts the estimate from it at the next sample"))


class ObserverDesigner:
    """What the estimator's configuration designs for one rig, sample time and heard poles.

    The Luenberger poles, in order: `poles` if set, as given; else the arc around r0 =
    max|eig| of `controller_poles` if set; else the arc around the poles heard on
    /heli/controller/status."""

    def __init__(self, rig: Rig, sample_time: float, config: dict):
        self.rig = rig
        self.A, self.B = part4_model(rig)
        self.sample_time = sample_time
        self.config = dict(config)
        self.heard_poles: list[complex] | None = None

    def follows_controller(self) -> bool:
        """Whether the controller's poles place the observer (no poles given, Luenberger)."""
        c = self.config
        return not (c["controller_poles"] or c["poles"] or c["method"] == "kalman")

    def with_changes(self, changes: dict) -> dict:
        """The configuration with those of changes that belong to it applied."""
        return dict(self.config, **{k: v for k, v in changes.items() if k in self.config})

    def build(self, config: dict | None = None) -> DiscreteObserver | None:
        """Build the configuration's observer, or None while following a controller not yet
        heard."""
        config = self.config if config is None else config
        measured = [str(m) for m in config["measured"]]
        method = config["method"]
        if method not in METHODS:
            raise ObserverDesignError(f"method={method!r} must be one of {list(METHODS)}")
        arrays = {name: numbers(name, config[name]) for name in NUMBER_ARRAYS}
        if method == "kalman":
            if not isinstance(config["time_varying"], bool):
                raise KalmanDesignError(
                    f"time_varying={config['time_varying']!r} must be true or false")
            return design_kalman(
                self.A, self.B, measured, self.sample_time, self.rig.V_s_star,
                counts_per_rev=self.rig.params.counts_per_rev,
                process_noise=arrays["process_noise"], input_noise=arrays["input_noise"],
                measurement_noise=arrays["measurement_noise"],
                noise_std=arrays["noise_std"] or (0.0, 0.0, 0.0),
                time_varying=config["time_varying"],
                initial_covariance=arrays["initial_covariance"])
        poles = pairs_to_poles("poles", arrays["poles"]) if arrays["poles"] else None
        overrides = triples_to_overrides("pole_overrides", arrays["pole_overrides"])
        if arrays["controller_poles"]:
            controller = pairs_to_poles("controller_poles", arrays["controller_poles"])
        else:
            controller = self.heard_poles
        if poles is None and controller is None:
            require_observable(self.A, measured)
            return None
        design = design_observer(self.A, measured, poles=poles, controller_poles=controller,
                                 fr=float(config["fr"]), spread=float(config["spread"]),
                                 overrides=overrides)
        return discretize(design, self.A, self.B, self.sample_time, self.rig.V_s_star)

    def check(self, changes: dict, in_force: DiscreteObserver | None
              ) -> tuple[dict, DiscreteObserver | None]:
        """Return (configuration, observer) with changes applied; ObserverDesignError if refused."""
        config = self.with_changes(changes)
        initial_estimate(config["initial_estimate"])
        if set(changes) & set(DESIGN_PARAMETERS):
            observer = self.build(config)
            if config["method"] != "kalman" and set(changes) & set(KALMAN_PARAMETERS):
                # Not in force yet, but checked now: a later `method: kalman` must
                # not find a covariance that was accepted without a look.
                self.build(dict(config, method="kalman"))
        else:
            observer = in_force
        if observer is None and in_force is not None:
            raise ObserverDesignError(
                f"with no poles set the observer follows {topics.CONTROLLER_STATUS}, but no "
                "closed-loop poles have been heard there: the observer would be left without "
                "a gain; keep controller_poles or poles set until a controller runs")
        return config, observer


def plain(value) -> Any:
    """A parameter value as a plain scalar or list (arrays come as array.array)."""
    if value is None:
        return []
    if isinstance(value, (str, bool, int, float)):
        return value
    return list(value)


def _unset(name: str):
    """An empty default declared unset: ROS cannot type an empty list."""
    return DEFAULTS[name] or None


def _any_array(desc):
    desc.dynamic_typing = True
    return desc


def numbers(name: str, value) -> list[float]:
    """A number-array parameter's value as floats ([] when unset or empty)."""
    if value is None or (isinstance(value, list) and not value):
        return []
    if not isinstance(value, list) or any(isinstance(v, (bool, str)) for v in value):
        raise ObserverDesignError(
            f"{name}={value!r} must be an array of numbers (or empty), e.g. "
            "[-20.0, 5.0, -20.0, -5.0, ...]")
    return [float(v) for v in value]
