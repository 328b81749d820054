"""Teleop node `teleop`: the pilot's stick on the rig.

mode reference: /joy -> /heli/reference (stamped now), through the rig's dead zone
+-0.1 and gain 10/9, one axis, scale and invert flag per Reference field, and an
enable (dead-man) button: released, the reference is neutral (all 0).
mode manual (Part I.2, open loop of the lab, docs/model.md): /joy -> /heli/voltages, answering each
/heli/measurement with its seq and stamp (so it runs in realtime and in lockstep
like a controller): V_s = v_s.offset (V_s*) + shaped(y) v_s.scale, V_d = shaped(x)
v_d.scale; dead-man released, no /joy for joy_timeout, or shutdown: 0 V.
"""

from __future__ import annotations

import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from heli_common import interfaces as io
from heli_common.interfaces import JOY_QOS, PUBLISH_QOS
from heli_common.parameters import ParameterError, accepted, descriptor, refused
from heli_common.runs import Follow, RunFollower, declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_common.sequence import Arrival, SeqRule
from heli_joystick.mapping import DEAD_ZONE, DEAD_ZONE_GAIN, teleop_mappings
from heli_joystick.profile import FIELDS
from heli_msgs.msg import Measurement, Reference, Voltages
from heli_plant.model import RigConfigError, load_rig

MODES = ("reference", "manual")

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


class Teleop(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("teleop", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        d = descriptor
        self.declare_parameter("mode", "reference", d(
            "reference: /joy to /heli/reference; manual: /joy to /heli/voltages (open loop)",
            read_only=True, constraints="reference | manual"))
        self.declare_parameter("rig_file", "", d(
            "Rig YAML giving V_s* for manual mode; empty: the installed config/helicopter.yaml",
            read_only=True))
        self.declare_parameter("dead_zone", DEAD_ZONE, d(
            "Dead zone of every axis, normalized (the rig: 0.1)", 0.0, 0.99))
        self.declare_parameter("dead_zone_gain", DEAD_ZONE_GAIN, d(
            "Gain after the dead zone (the rig: 10/9, so that full deflection stays 1)",
            0.01, 100.0))
        self.declare_parameter("enable_button", 4, d(
            "Dead-man button index in /joy buttons, held to fly; -1: none needed",
            -1, 127, integer=True))
        self.declare_parameter("joy_timeout", 0.5, d(
            "No /joy for this long (s): neutral reference, or 0 V in manual mode",
            0.01, 60.0))
        for field, (axis, scale, invert, unit) in FIELD_DEFAULTS.items():
            self.declare_parameter(f"{field}.axis", axis, d(
                f"/joy axis driving the {field} reference; -1: none", -1, 127, integer=True))
            self.declare_parameter(f"{field}.scale", scale, d(
                f"{field} reference at full deflection, {unit}", -100.0, 100.0))
            self.declare_parameter(f"{field}.invert", invert, d(
                f"Flip the sign of the {field} reference"))
        self.mode = self.get_parameter("mode").value
        if self.mode not in MODES:
            raise NodeExit(2, f"mode={self.mode!r} must be one of {list(MODES)}")
        self.run = RunFollower(declare_run_id(
            self, "reference" if self.mode == "reference" else "answers"))
        try:
            v_s_star = load_rig(self.get_parameter("rig_file").value or None).V_s_star
        except RigConfigError as err:
            raise NodeExit(2, str(err)) from None
        for name, (axis, scale, invert) in MANUAL_DEFAULTS.items():
            what = "voltage sum V_s" if name == "v_s" else "voltage difference V_d"
            self.declare_parameter(f"{name}.axis", axis, d(
                f"manual: /joy axis driving the {what}; -1: none", -1, 127, integer=True))
            self.declare_parameter(f"{name}.scale", scale, d(
                f"manual: {what} added at full deflection, V", -20.0, 20.0))
            self.declare_parameter(f"{name}.invert", invert, d(f"manual: flip the {what}"))
        self.declare_parameter("v_s.offset", float(v_s_star), d(
            "manual: V_s with the stick centred, V (default V_s* of the rig file)", 0.0, 20.0))

        try:
            self._build(self._current())
        except ParameterError as err:
            raise NodeExit(2, str(err)) from None
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        self._axes: list[float] = []
        self._buttons: list[int] = []
        self._last_joy: float | None = None  # monotonic time of the last /joy
        self._timed_out = False
        self._was_enabled: bool | None = None
        self._warned_short: set[str] = set()
        self.joy_sub = self.create_subscription(Joy, io.JOY, self._on_joy, JOY_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(0.05, self._check_joy, clock=wall)
        if self.mode == "reference":
            self.reference_pub = self.create_publisher(Reference, io.REFERENCE, PUBLISH_QOS)
            self._reference = Reference(run_id=self.run.run or 0)
            self.get_logger().info(
                f"reference mode: {io.JOY} -> {io.REFERENCE}; hold button "
                f"{self.shaping.enable_button} to fly" if self.shaping.enable_button >= 0
                else f"reference mode: {io.JOY} -> {io.REFERENCE}; no dead-man button")
        else:
            self.voltage_pub = self.create_publisher(Voltages, io.VOLTAGES, PUBLISH_QOS)
            self.measurement_sub = self.create_subscription(
                Measurement, io.MEASUREMENT, self._on_measurement, io.CONTROL_QOS)
            self._voltages = Voltages(run_id=self.run.run or 0)
            self.seq = SeqRule()
            self.get_logger().info(
                f"manual mode (open loop): {io.JOY} -> {io.VOLTAGES}, V_s = "
                f"{self.manual.v_s_offset:g} V + {self.manual.v_s.scale:g} V * stick "
                f"axis {self.manual.v_s.axis}, V_d = {self.manual.v_d.scale:g} V * stick axis "
                f"{self.manual.v_d.axis}; 0 V unless button {self.shaping.enable_button} is held")

    # -- parameters -------------------------------------------------------------------

    def _current(self) -> dict:
        names = ["dead_zone", "dead_zone_gain", "enable_button", "joy_timeout", "v_s.offset"]
        for prefix in (*FIELDS, "v_s", "v_d"):
            names += [f"{prefix}.axis", f"{prefix}.scale", f"{prefix}.invert"]
        return {name: self.get_parameter(name).value for name in names}

    def _build(self, values: dict) -> None:
        """Check every value, then swap in the whole mapping (never half of one)."""
        m = teleop_mappings(values)
        self.shaping, self.reference_mapping, self.manual = m.shaping, m.reference, m.manual
        self.joy_timeout = m.joy_timeout

    def _check_parameters(self, params: list[Parameter]):
        values = self._current()
        values.update({p.name: p.value for p in params})
        try:
            teleop_mappings(values)
        except ParameterError as err:
            return refused(str(err))
        return accepted()

    def _take_parameters(self, params: list[Parameter]) -> None:
        self._build(self._current())
        self._warned_short.clear()
        self.get_logger().info("teleop mapping changed: " + ", ".join(
            f"{p.name}={p.value}" for p in params))

    # -- input ------------------------------------------------------------------------

    def _on_joy(self, msg: Joy) -> None:
        self._axes = list(msg.axes)
        self._buttons = list(msg.buttons)
        self._last_joy = time.monotonic()
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info(f"{io.JOY} is back")
        self._check_lengths()
        enabled = self.shaping.enabled(self._buttons)
        if enabled != self._was_enabled and self.shaping.enable_button >= 0:
            self.get_logger().info(
                f"dead-man button {self.shaping.enable_button} "
                + ("held: flying" if enabled else
                   "released: " + ("neutral reference" if self.mode == "reference"
                                   else "0 V on both motors")))
        self._was_enabled = enabled
        if self.mode == "reference":
            self._publish_reference(self.reference_mapping.reference(self._axes, self._buttons))

    def _check_lengths(self) -> None:
        used = (self.reference_mapping.axes_used() if self.mode == "reference"
                else self.manual.axes_used())
        missing = [a for a in used if a >= len(self._axes)]
        if missing and "axes" not in self._warned_short:
            self._warned_short.add("axes")
            self.get_logger().warn(
                f"axis {missing} is mapped but {io.JOY} has {len(self._axes)} axes: reads 0; "
                "set <field>.axis to an index below that (or -1)")
        b = self.shaping.enable_button
        if b >= len(self._buttons) and "buttons" not in self._warned_short:
            self._warned_short.add("buttons")
            self.get_logger().warn(
                f"enable_button={b} but {io.JOY} has {len(self._buttons)} buttons: never "
                "held; set enable_button to an index below that (or -1 for none)")

    def _check_joy(self) -> None:
        if self._timed_out or self._last_joy is None:
            return
        if time.monotonic() - self._last_joy > self.joy_timeout:
            self._timed_out = True
            self._axes, self._buttons = [], []
            self.get_logger().warn(
                f"no {io.JOY} for {self.joy_timeout:g} s: "
                + ("neutral reference" if self.mode == "reference" else "0 V on both motors")
                + " until it is back")
            if self.mode == "reference":
                self._publish_reference(self.reference_mapping.neutral())

    # -- output -----------------------------------------------------------------------

    def _publish_reference(self, values: dict) -> None:
        r = self._reference
        r.header.stamp = self.get_clock().now().to_msg()
        r.pitch = values["pitch"]
        r.elevation_rate = values["elevation_rate"]
        r.travel_rate = values["travel_rate"]
        r.elevation = values["elevation"]
        self.reference_pub.publish(r)

    def _on_measurement(self, msg: Measurement) -> None:
        follow = self.run.follow(msg.run_id, time.monotonic())
        if follow is Follow.FOREIGN:
            self.get_logger().warn(self.run.foreign_message("measurements"),
                                   throttle_duration_sec=1.0)
            return
        if follow is Follow.NEW_RUN:
            self.get_logger().info(self.run.new_run_message())
            self._voltages.run_id = msg.run_id
            self.seq.last = None
        seq = msg.seq
        arrival = self.seq.arrival(seq)
        if arrival is Arrival.REPEAT:
            self.voltage_pub.publish(self._voltages)  # a repeat: the same answer again
            return
        if arrival is Arrival.STALE:
            return
        self.seq.answered(seq)
        v = self._voltages
        v.header.stamp = msg.header.stamp
        v.seq = seq
        if self._timed_out or self._last_joy is None:
            v.v_s, v.v_d = 0.0, 0.0
        else:
            v.v_s, v.v_d = self.manual.voltages(self._axes, self._buttons)
        if not (math.isfinite(v.v_s) and math.isfinite(v.v_d)):
            v.v_s, v.v_d = 0.0, 0.0
        self.voltage_pub.publish(v)

    def close(self) -> None:
        """The last word, so the rig never keeps flying on a stick nobody holds: 0 V in
        manual mode, the neutral reference in reference mode."""
        if self.mode == "manual" and self.seq.last is not None:
            v = self._voltages
            v.v_s, v.v_d = 0.0, 0.0
            self.voltage_pub.publish(v)
        elif self.mode == "reference":
            self._publish_reference(self.reference_mapping.neutral())


def main(args=None) -> None:
    main_for(Teleop, args)


if __name__ == "__main__":
    main()
