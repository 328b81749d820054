"""The teleop's parameters: stick shaping, dead-man, time-out, per-field axis/scale/invert.

heli_joystick.mapping checks their values."""

from __future__ import annotations

from heli_common.parameters import descriptor as d
from heli_joystick.mapping import DEAD_ZONE, DEAD_ZONE_GAIN

#: Per Reference field: (axis, scale at full deflection, invert, unit). x (axis 0) to
#: pitch and travel rate, inverted so that stick right is positive; y (axis 1, forward
#: +1) to elevation rate and elevation. Each controller mode reads the fields it needs.
FIELD_DEFAULTS = {
    "pitch": (0, 0.4, True, "rad"),
    "elevation_rate": (1, 0.5, False, "rad/s"),
    "travel_rate": (0, 1.0, True, "rad/s"),
    "elevation": (1, 0.4, False, "rad"),
}
#: Manual mode: (axis, scale, invert) of V_s (y) and V_d (x).
MANUAL_DEFAULTS = {"v_s": (1, 3.0, False), "v_d": (0, 1.0, True)}


def declare_teleop_parameters(node) -> None:
    """The parameters of both modes."""
    node.declare_parameter("mode", "reference", d(
        "reference: /joy to /heli/reference; manual: /joy to /heli/voltages (open loop)",
        read_only=True, constraints="reference | manual"))
    node.declare_parameter("rig_file", "", d(
        "Rig YAML giving V_s* for manual mode; empty: the installed config/helicopter.yaml",
        read_only=True))
    node.declare_parameter("dead_zone", DEAD_ZONE, d(
        "Dead zone of every axis, normalized (the rig: 0.1)", 0.0, 0.99))
    node.declare_parameter("dead_zone_gain", DEAD_ZONE_GAIN, d(
        "Gain after the dead zone (the rig: 10/9, so that full deflection stays 1)",
        0.01, 100.0))
    node.declare_parameter("enable_button", 4, d(
        "Dead-man button index in /joy buttons, held to fly; -1: none needed",
        -1, 127, integer=True))
    node.declare_parameter("joy_timeout", 0.5, d(
        "No /joy for this long (s): neutral reference, or 0 V in manual mode",
        0.01, 60.0))
    for field, (axis, scale, invert, unit) in FIELD_DEFAULTS.items():
        node.declare_parameter(f"{field}.axis", axis, d(
            f"/joy axis driving the {field} reference; -1: none", -1, 127, integer=True))
        node.declare_parameter(f"{field}.scale", scale, d(
            f"{field} reference at full deflection, {unit}", -100.0, 100.0))
        node.declare_parameter(f"{field}.invert", invert, d(
            f"Flip the sign of the {field} reference"))


def declare_manual_parameters(node, v_s_star: float) -> None:
    """Declare manual mode's parameters (in both modes); V_s's offset defaults to v_s_star."""
    for name, (axis, scale, invert) in MANUAL_DEFAULTS.items():
        what = "voltage sum V_s" if name == "v_s" else "voltage difference V_d"
        node.declare_parameter(f"{name}.axis", axis, d(
            f"manual: /joy axis driving the {what}; -1: none", -1, 127, integer=True))
        node.declare_parameter(f"{name}.scale", scale, d(
            f"manual: {what} added at full deflection, V", -20.0, 20.0))
        node.declare_parameter(f"{name}.invert", invert, d(f"manual: flip the {what}"))
    node.declare_parameter("v_s.offset", float(v_s_star), d(
        "manual: V_s with the stick centred, V (default V_s* of the rig file)", 0.0, 20.0))
