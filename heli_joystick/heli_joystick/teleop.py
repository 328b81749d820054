"""Teleop node `teleop`: the pilot's stick on the rig.

mode reference: /joy -> /heli/reference (stamped now), through the rig's dead zone and gain,
one axis, scale and invert flag per Reference field, and an enable (dead-man) button:
released, the reference is neutral (all 0).
mode manual (Part I.2, docs/model.md): /joy -> /heli/voltages, answering each
/heli/measurement with its seq and stamp (so it runs in realtime and in lockstep like a
controller): V_s = v_s.offset (V_s*) + shaped(y) v_s.scale, V_d = shaped(x) v_d.scale;
dead-man released, no /joy for joy_timeout, or shutdown: 0 V.
"""

from __future__ import annotations

import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from heli_common import interfaces, runs
from heli_common.interfaces import JOY_QOS, PUBLISH_QOS
from heli_common.parameters import ParameterError, accepted, refused
from heli_common.runs import Follow, RunFollower, declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_common.sequence import Arrival, SeqRule
from heli_joystick import stick
from heli_joystick.mapping import teleop_mappings
from heli_joystick.parameters import declare_manual_parameters, declare_teleop_parameters
from heli_joystick.profile import FIELDS
from heli_joystick.stick import Stick
from heli_msgs.msg import Measurement, Reference, Voltages
from heli_plant.model import RigConfigError, load_rig

MODES = ("reference", "manual")

class Teleop(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("teleop", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        declare_teleop_parameters(self)
        self.mode = self.get_parameter("mode").value
        if self.mode not in MODES:
            raise NodeExit(2, f"mode={self.mode!r} must be one of {list(MODES)}")
        self.run = RunFollower(declare_run_id(
            self, "reference" if self.mode == "reference" else "answers"))
        try:
            v_s_star = load_rig(self.get_parameter("rig_file").value or None).V_s_star
        except RigConfigError as err:
            raise NodeExit(2, str(err)) from None
        declare_manual_parameters(self, v_s_star)

        try:
            self._build(self._current())
        except ParameterError as err:
            raise NodeExit(2, str(err)) from None
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        self.stick = Stick(self.mode)
        log = self.get_logger()
        self._say = {  # how each kind of note is logged, one line each (rclpy's call site)
            stick.BACK: lambda text: log.info(text),
            stick.DEAD_MAN: lambda text: log.info(text),
            stick.TIMED_OUT: lambda text: log.warn(text),
            stick.SHORT: lambda text: log.warn(text),
            runs.FOREIGN_RUN: lambda text: log.warn(text, throttle_duration_sec=1.0),
            runs.NEW_RUN: lambda text: log.info(text),
        }
        self.joy_sub = self.create_subscription(Joy, interfaces.JOY, self._on_joy, JOY_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(0.05, self._check_joy, clock=wall)
        if self.mode == "reference":
            self.reference_pub = self.create_publisher(Reference, interfaces.REFERENCE, PUBLISH_QOS)
            self._reference = Reference(run_id=self.run.run or 0)
            self.get_logger().info(
                f"reference mode: {interfaces.JOY} -> {interfaces.REFERENCE}; hold button "
                f"{self.shaping.enable_button} to fly" if self.shaping.enable_button >= 0
                else f"reference mode: {interfaces.JOY} -> {interfaces.REFERENCE}; no dead-man "
                "button")
        else:
            self.voltage_pub = self.create_publisher(Voltages, interfaces.VOLTAGES, PUBLISH_QOS)
            self.measurement_sub = self.create_subscription(
                Measurement, interfaces.MEASUREMENT, self._on_measurement, interfaces.CONTROL_QOS)
            self._voltages = Voltages(run_id=self.run.run or 0,
                                      controller=self.get_fully_qualified_name())
            self.seq = SeqRule()
            self.get_logger().info(
                f"manual mode (open loop): {interfaces.JOY} -> {interfaces.VOLTAGES}, V_s = "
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
        self.stick.mapping_changed()
        self.get_logger().info("teleop mapping changed: " + ", ".join(
            f"{p.name}={p.value}" for p in params))

    # -- input ------------------------------------------------------------------------

    def _on_joy(self, msg: Joy) -> None:
        used = (self.reference_mapping.axes_used() if self.mode == "reference"
                else self.manual.axes_used())
        for note in self.stick.joy(msg.axes, msg.buttons, time.monotonic(), self.shaping, used):
            self._say[note.kind](note.text)
        if self.mode == "reference":
            self._publish_reference(self.reference_mapping.reference(self.stick.axes,
                                                                     self.stick.buttons))

    def _check_joy(self) -> None:
        note = self.stick.watch(time.monotonic(), self.joy_timeout)
        if note is not None:
            self._say[note.kind](note.text)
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
        follow, note = self.run.admit(msg.run_id, time.monotonic(), "measurements")
        if note is not None:
            self._say[note.kind](note.text)
        if follow is Follow.FOREIGN:
            return
        if follow is Follow.NEW_RUN:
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
        if self.stick.live:
            v.v_s, v.v_d = self.manual.voltages(self.stick.axes, self.stick.buttons)
        else:
            v.v_s, v.v_d = 0.0, 0.0
        if not (math.isfinite(v.v_s) and math.isfinite(v.v_d)):
            v.v_s, v.v_d = 0.0, 0.0
        self.voltage_pub.publish(v)

    def close(self) -> None:
        """Send the last word, 0 V (manual) or the neutral reference: no flying on a stick let
        go."""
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
