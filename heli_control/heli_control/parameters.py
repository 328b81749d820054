"""The controller's parameters: descriptors, gains read into a ControllerConfig, GainTuner.

The safety parameters (CONTROLLER_FIXED) are fixed for the run: a live change is refused.
"""

from __future__ import annotations

from rclpy.parameter import Parameter

from heli_common.parameters import ParameterError, descriptor, fixed
from heli_control.build import DEFAULTS
from heli_control.design import (
    ANTI_WINDUP,
    LAB_Q,
    MODES,
    ControllerConfig,
    ControllerDesign,
    design_controller,
)
from heli_control.safety import HOLD_SAMPLES

#: Parameters that decide the gains (ControllerConfig fields), with their descriptions.
GAIN_PARAMETERS = {
    "mode": "pd (Part II.1) | travel_rate (II.2) | lqr (III.2) | lqr_integral (III.3)",
    "omega0": "Pitch loop natural frequency w0, rad/s (> 0; lab: 2.5); K_pp = w0^2/K1",
    "zeta": "Pitch loop damping ratio (> 0; lab: 1, critically damped); K_pd = 2 zeta w0/K1",
    "K_rp": "Travel-rate gain, rad per rad/s: p_c = K_rp (lam_dot_c - lam_dot); "
            "rho = K3 K_rp must be in (0, 2 zeta w0) (lab: -0.5, K3 < 0)",
    "K_ep": "Elevation PID proportional gain, V/rad (>= 0; course: 15)",
    "K_ei": "Elevation PID integral gain, V/(rad s) (>= 0; course: 5)",
    "K_ed": "Elevation PID derivative gain on e_dot, V s/rad (>= 0; course: 12)",
    "Q": "LQR state weight: the diagonal (3 in lqr, 5 in lqr_integral) or the full matrix "
         "row-major (9 or 25); symmetric, >= 0 (lab: [90,25,90] / [90,25,90,50,40])",
    "R": "LQR input weight on [V_s~, V_d~]: the diagonal (2) or the full matrix (4); "
         "symmetric, > 0 (lab: [1,1])",
    "v_s0": "The controller's belief of the hover voltage sum V_s0, V: sets K_f, K1-K3 and "
            "the feed-forward V_s* = v_s0 (default: the rig file's); within +-30 % of the "
            "rig file's v_s0 and below 2 v_max (V_s*/2 on each motor must leave room to "
            "control)",
    "anti_windup": "back_calculation | conditional_integration | none: how the integral "
                   "states are kept from winding up while the motors saturate",
    "anti_windup_time": "Back-calculation tracking time T_t, s (>= one sample): how fast the "
                        "integrators are pulled back to what the motors can give (2 s: "
                        "measured on the lab's step, docs/control.md)",
}
#: Numeric gain parameters: integer values are taken too (`Q:=[90, 25, 90]`).
_NUMERIC_ARRAYS = ("Q", "R")
_NUMERIC = ("omega0", "zeta", "K_rp", "K_ep", "K_ei", "K_ed", "v_s0", "anti_windup_time")
_RANGES = {"omega0": (0.0, 100.0), "zeta": (0.0, 10.0), "K_rp": (-10.0, 10.0),
           "K_ep": (0.0, 1000.0), "K_ei": (0.0, 1000.0), "K_ed": (0.0, 1000.0),
           "anti_windup_time": (0.0, 100.0)}  # v_s0: the rig's (design.check_v_s0)
#: The controller's safety parameters: fixed for the run.
CONTROLLER_FIXED = ("reference_timeout", "state_margin", "max_rate", "estimate_timeout")


def declare_controller_parameters(node) -> None:
    """Declare the parameters every controller has, whatever its law."""
    d = descriptor
    node.declare_parameter("state_source", DEFAULTS["state_source"], d(
        "measurement: the rig's angles and filtered rates (Parts II-III); estimate: "
        "/heli/state_estimate matched to the measurement by seq (Part IV)",
        read_only=True, constraints="measurement | estimate"))
    node.declare_parameter("estimate_timeout", DEFAULTS["estimate_timeout"], fixed(
        "state_source=estimate: a measurement stamped more than this many seconds after "
        "the newest estimate means the estimates are stale: warned, and each such "
        "measurement answered with the safe output, 0 V on both motors (the rig sinks "
        "onto its lower stop) until estimates come again (>= 5 samples at 500 Hz)", 0.01, 10.0))
    node.declare_parameter("wait_for_reference", DEFAULTS["wait_for_reference"], d(
        "lockstep with a scripted reference (which publishes ahead of the clock, in stamp "
        "order): answer a sample only once a reference stamped at or after it has come, "
        "so that the reference in force is settled (the simulator re-sends the sample "
        "meanwhile); heli up sets it in lockstep. Never in realtime", read_only=True))
    node.declare_parameter("reference_timeout", DEFAULTS["reference_timeout"], fixed(
        "A reference in force stamped more than this many seconds before the sample falls "
        "back to the neutral reference (all 0: head level, no climb, no travel): a reference "
        "node or teleop that died does not fly on; 0: references hold until the next, "
        "however old", 0.0, 3600.0))
    node.declare_parameter("state_margin", DEFAULTS["state_margin"], fixed(
        "A sample whose pitch or elevation is this far (rad) beyond the stops is not one "
        "the rig can be in: refused, the law not stepped (the last good output held for "
        f"{HOLD_SAMPLES} samples, then 0 V, until good samples resume)", 0.0, 3.0))
    node.declare_parameter("max_rate", DEFAULTS["max_rate"], fixed(
        "A sample with a rate beyond this (rad/s) is not one the rig can be in: refused "
        "as beyond the stops", 0.1, 1000.0))
    node.declare_parameter("executor", DEFAULTS["executor"], d(
        "events | single_threaded (read from the command line at start)", read_only=True))
    node.declare_parameter("law", DEFAULTS["law"], d(
        "A control law of your own, package.module:Class (made as Class(rig)); empty: "
        "the built-in modes and their gain parameters (docs/your-own-controller.md)",
        read_only=True))


def declare_gain_parameters(node, v_s0: float) -> None:
    """Declare the gain parameters at the lab's tuning of the mode (else lqr) and v_s0."""
    node.declare_parameter("mode", DEFAULTS["mode"], descriptor(GAIN_PARAMETERS["mode"],
                                                     constraints=" | ".join(MODES)))
    mode = node.get_parameter("mode").value
    defaults = ControllerConfig.from_mapping({"mode": mode if mode in MODES else DEFAULTS["mode"],
                                              "v_s0": v_s0})
    for name in GAIN_PARAMETERS:
        if name == "mode":
            continue
        value = getattr(defaults, name)
        if name in _NUMERIC_ARRAYS:
            value = [float(v) for v in value]
        lo, hi = _RANGES.get(name, (None, None))
        desc = descriptor(GAIN_PARAMETERS[name], lo, hi,
                          constraints=" | ".join(ANTI_WINDUP) if name == "anti_windup" else "")
        if name in _NUMERIC_ARRAYS or name in _NUMERIC:
            desc.dynamic_typing = True  # ints too; checked in config_with
        node.declare_parameter(name, value, desc)


def config_with(config: ControllerConfig, params: list[Parameter]) -> ControllerConfig:
    """config with the gain parameters among params applied (types checked)."""
    changes = {}
    for p in params:
        if p.name not in GAIN_PARAMETERS:
            continue
        value = p.value
        if p.name in _NUMERIC_ARRAYS:
            if p.type_ not in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY):
                raise ParameterError(
                    f"{p.name}={value!r} must be an array of numbers, e.g. [90.0, 25.0, 90.0]")
            value = tuple(float(v) for v in value)
        elif p.name in _NUMERIC:
            if p.type_ not in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
                raise ParameterError(f"{p.name}={value!r} must be a number")
            value = float(value)
        elif p.type_ != Parameter.Type.STRING:
            raise ParameterError(f"{p.name}={value!r} must be a string")
        changes[p.name] = value
    return config.with_changes(**changes)


def check_mode_change(old: ControllerConfig, new: ControllerConfig) -> None:
    """A change of mode needs a Q of the new mode's size in the same call."""
    if new.mode == old.mode or new.mode not in LAB_Q:
        return
    n = len(LAB_Q[new.mode])
    if len(new.Q) not in (n, n * n):
        raise ParameterError(
            f"mode={new.mode} needs Q with {n} entries (the diagonal) or {n * n} "
            f"(full), but Q has {len(new.Q)}: set Q (e.g. the lab's "
            f"{list(LAB_Q[new.mode])}) in the same call as mode: heli param set "
            f"controller mode {new.mode} Q \"{list(LAB_Q[new.mode])}\"")


class GainTuner:
    """The built-in law's gains under parameter changes: check, then take.

    check(params) designs with the new values or raises ParameterError (the design in force
    untouched); take(the same params) makes that design the one in force and returns it to
    swap in whole (None: the gains did not change)."""

    def __init__(self, rig, config: ControllerConfig, design: ControllerDesign | None = None):
        self.rig = rig
        self.config = config
        self.design: ControllerDesign = design or design_controller(rig, config)
        self._pending: tuple | None = None  # (params, config, design) checked, not taken

    def check(self, params: list[Parameter]) -> None:
        self._pending = None
        config = config_with(self.config, params)
        check_mode_change(self.config, config)
        self._pending = (params, config, self._design(config))

    def take(self, params: list[Parameter]) -> ControllerDesign | None:
        pending, self._pending = self._pending, None
        if pending is None or pending[0] is not params:
            # Not the list checked (rclpy calls the two in turn): design from these.
            config = config_with(self.config, params)
            pending = (params, config, self._design(config))
        _, config, design = pending
        if design is None:
            return None
        self.config, self.design = config, design
        return design

    def _design(self, config: ControllerConfig) -> ControllerDesign | None:
        return design_controller(self.rig, config) if config != self.config else None
