"""Controller node: turns each sample (measurement, or state estimate) and the references
into motor voltages with the gains of its mode (pd, travel_rate, lqr, lqr_integral), or
with a user's own law (`law: package.module:Class`, docs/your-own-controller.md).

Thin shell: the gains come from heli_control.design, the per-sample law from
heli_control.laws (or the user's), the references from heli_control.schedule, the safe
output from heli_control.safety, the seq rule from heli_common.sequence, the run it
answers from heli_common.runs (samples and references of another run are not taken). Parameter
changes are designed and checked in the on-set callback, swapped in whole in the
post-set callback (between two samples), and announced on /heli/controller/status.
"""

from __future__ import annotations

import math
import time

from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces as io
from heli_common.parameters import ParameterError, accepted, positive, refused
from heli_common.plugins import PluginError
from heli_common.runs import Follow, RunFollower, declare_run_id, run_text
from heli_common.runtime import NodeExit, StopFlag, TakenReaders, main_for
from heli_common.sequence import Arrival, SeqRule, resync_message
from heli_control.design import STATE_SOURCES, ControllerConfig, design_controller
from heli_control.interface import LawReport, describe, load_law
from heli_control.laws import Law, gains_for
from heli_control.parameters import (
    GAIN_PARAMETERS,
    check_mode_change,
    config_with,
    declare_controller_parameters,
    declare_gain_parameters,
)
from heli_control.safety import SAFE_OUTPUT, EstimateWatch, ReferenceAge, SafeLaw, StateBounds
from heli_control.schedule import ReferenceSchedule
from heli_msgs.msg import ControllerStatus, Measurement, Reference, State, Voltages
from heli_plant.rig_parameter import declare_rig

#: state_source=estimate: wall-clock seconds between two looks at the measurements for
#: estimates that fell behind (heli_control.safety.EstimateWatch).
WATCH_PERIOD = 0.01


class Controller(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("controller", context=context, **kwargs)
        self._stop = stop or StopFlag()
        self.rig = declare_rig(self)
        declare_controller_parameters(self)
        self.state_source = self.get_parameter("state_source").value
        if self.state_source not in STATE_SOURCES:
            raise NodeExit(2, f"state_source={self.state_source!r} must be one of "
                              f"{list(STATE_SOURCES)}")
        self.estimate_timeout_ns = int(round(
            float(self.get_parameter("estimate_timeout").value) * 1e9))
        self.reference_age = ReferenceAge(int(round(
            float(self.get_parameter("reference_timeout").value) * 1e9)))
        self.law_spec = self.get_parameter("law").value
        self.wait_for_reference = bool(self.get_parameter("wait_for_reference").value)
        self.run = RunFollower(declare_run_id(self, "answers"))
        self.config = self.design = None
        if self.law_spec:  # the gain parameters belong to the built-in law: not declared
            try:
                self.law = load_law(self.law_spec, self.rig)
            except PluginError as err:
                raise NodeExit(2, f"law={self.law_spec!r}: {err}") from None
        else:
            declare_gain_parameters(self, self.rig.params.v_s0)
            try:
                self.config = config_with(ControllerConfig(v_s0=self.rig.params.v_s0),
                                          [self.get_parameter(n) for n in GAIN_PARAMETERS])
                self.design = design_controller(self.rig, self.config)
            except ParameterError as err:
                raise NodeExit(2, f"refused configuration: {err}") from None
            self.law = Law(gains_for(self.design))
        self.guard = SafeLaw(self.law, self.rig.params.v_max, law_saturates=not self.law_spec,
                             bounds=StateBounds.of_rig(
                                 self.rig, float(self.get_parameter("state_margin").value),
                                 float(self.get_parameter("max_rate").value)))
        self._pending: tuple | None = None  # (params, config, design) checked, not yet in force
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        self.references = ReferenceSchedule()
        self.seq = SeqRule()
        self._out = Voltages(run_id=self.run.run or 0)
        self._safe = Voltages(run_id=self.run.run or 0)  # v_s = v_d = 0
        self.foreign_references = 0
        self.samples = 0
        self.saturated_samples = 0
        self.voltage_pub = self.create_publisher(Voltages, io.VOLTAGES, io.PUBLISH_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, io.CONTROLLER_STATUS,
                                                io.STATUS_QOS)
        self.create_subscription(Reference, io.REFERENCE, self._on_reference, io.REFERENCE_QOS)
        if self.state_source == "measurement":
            self.create_subscription(Measurement, io.MEASUREMENT, self._on_measurement,
                                     io.CONTROL_QOS)
        else:
            self.watch = EstimateWatch(self.estimate_timeout_ns)
            self._watch_measurements(context)
            self.create_subscription(State, io.STATE_ESTIMATE, self._on_estimate,
                                     io.CONTROL_QOS)
        self.publish_status()
        self.get_logger().info(f"{self._describe()} from the {self.state_source}")

    # -- parameters ---------------------------------------------------------------------

    def _check_parameters(self, params: list[Parameter]):
        """Design with the new values; refuse (gains untouched) if that fails."""
        self._pending = None
        try:
            for p in params:
                if p.name == "estimate_timeout":
                    positive("estimate_timeout", p.value)
            if self.design is None:  # a user's law: no gain parameters (none declared)
                return accepted()
            config = config_with(self.config, params)
            check_mode_change(self.config, config)
            design = design_controller(self.rig, config) if config != self.config else None
        except ParameterError as err:
            return refused(str(err))
        self._pending = (params, config, design)
        return accepted()

    def _take_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == "reference_timeout":
                self.reference_age.timeout_ns = int(round(float(p.value) * 1e9))
            if p.name == "estimate_timeout":
                self.estimate_timeout_ns = int(round(float(p.value) * 1e9))
                if self.state_source == "estimate":
                    self.watch.timeout_ns = self.estimate_timeout_ns
        pending, self._pending = self._pending, None
        if self.design is None:
            return
        if pending is None or pending[0] is not params:
            # Not the list we checked (should not happen): design again from these.
            config = config_with(self.config, params)
            design = design_controller(self.rig, config) if config != self.config else None
        else:
            _, config, design = pending
        if design is None:
            return
        t0 = time.perf_counter()
        self.law.swap(gains_for(design))
        self.config, self.design = config, design
        self.last_recompute_s = time.perf_counter() - t0
        self.publish_status()
        self.get_logger().info(f"new gains in force: {self._describe()}")

    # -- status -------------------------------------------------------------------------

    def _describe(self) -> str:
        law = describe(self.law.report())
        return f"law {self.law_spec}: {law}" if self.law_spec else law

    def status_message(self) -> ControllerStatus:
        report: LawReport = self.law.report()
        msg = ControllerStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.mode = report.mode
        msg.state_source = self.state_source
        for name in ("k", "p", "q", "r"):
            matrix = getattr(report, name.upper())
            if matrix is not None:
                setattr(msg, name, io.matrix_to_msg(matrix))
        msg.controllability_rank = report.controllability_rank
        msg.poles_real, msg.poles_imag = io.poles_to_lists(report.poles)
        (msg.k_pp, msg.k_pd, msg.k_rp, msg.rho, msg.k_ep, msg.k_ei, msg.k_ed) = (
            float(v) for v in (report.K_pp, report.K_pd, report.K_rp, report.rho,
                               report.K_ep, report.K_ei, report.K_ed))
        msg.v_s_star = float(report.V_s_star)
        msg.anti_windup = report.anti_windup
        return msg

    def publish_status(self) -> None:
        self.status_pub.publish(self.status_message())

    # -- samples ------------------------------------------------------------------------

    def _on_reference(self, msg: Reference) -> None:
        if msg.run_id and self.run.run is not None and msg.run_id != self.run.run:
            self.foreign_references += 1
            self.get_logger().warn(
                f"dropped a reference for run {run_text(msg.run_id)}: this controller "
                f"answers run {run_text(self.run.run)} ({self.foreign_references} so far); "
                "another graph on this ROS domain?", throttle_duration_sec=1.0)
            return
        r = (msg.pitch, msg.elevation_rate, msg.travel_rate, msg.elevation)
        if not all(map(math.isfinite, r)):
            self.get_logger().warn(
                f"dropped a reference with pitch={msg.pitch}, elevation_rate="
                f"{msg.elevation_rate}, travel_rate={msg.travel_rate}, elevation="
                f"{msg.elevation}: not finite; the one in force stays",
                throttle_duration_sec=1.0)
            return
        self.references.add(io.stamp_to_nanoseconds(msg.header.stamp), r)

    def _reference_at(self, seq: int, t_ns: int):
        """r(t_ns), or the neutral one when it is too old (heli_control.safety)."""
        r = self.reference_age.check(self.references.at(t_ns), self.references.in_force_ns,
                                     t_ns)
        if self.reference_age.changed and self.reference_age.too_old:
            self.get_logger().warn(f"sample {seq}: {self.reference_age.message}")
        elif self.reference_age.changed:
            self.get_logger().info(f"sample {seq}: a fresh reference, following it again")
        return r

    def _of_run(self, run_id: int) -> bool:
        """Whether a sample of run run_id is answered: the run followed (a new one
        after the followed one went silent starts over); another's is counted, told."""
        follow = self.run.follow(run_id, time.monotonic())
        if follow is Follow.SAME:
            return True
        log = self.get_logger()
        if follow is Follow.FOREIGN:
            log.warn(self.run.foreign_message("samples"), throttle_duration_sec=1.0)
            return False
        log.info(self.run.new_run_message())
        self._out.run_id = self._safe.run_id = run_id
        if self.run.previous is not None:
            self.restart()
            if self.state_source == "estimate":
                self.watch = EstimateWatch(self.estimate_timeout_ns)
        return True

    def _is_new(self, seq: int) -> bool:
        """The seq rule: a repeat re-sends the cached answer; a restarted simulator, or
        a jump of the count, starts the law and the reference lookup over."""
        arrival = self.seq.arrival(seq)
        if arrival is Arrival.NEW:
            return True
        if arrival is Arrival.REPEAT:
            self.voltage_pub.publish(self._out)
        elif arrival.starts_over:
            if arrival is Arrival.RESYNC:
                self.get_logger().warn(resync_message(self.seq, seq),
                                       throttle_duration_sec=1.0)
            self.restart()
            return True
        return False

    def restart(self) -> None:
        """Integrators to zero and references looked up afresh (a restarted simulator)."""
        if not self.guard.reset():
            self.get_logger().warn(f"law {self.law_spec}: {self.guard.error}")
        self.seq.last = None
        self.references.restart()

    def _answer(self, seq: int, stamp, x) -> None:
        t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if self.wait_for_reference and not self.references.covers(t_ns):
            # Not answered: the simulator re-sends the sample, and it is new again then.
            self.get_logger().info(
                f"sample {seq}: waiting for a reference stamped at or after "
                f"{t_ns * 1e-9:g} s (wait_for_reference)", throttle_duration_sec=1.0)
            return
        guard = self.guard
        failing, failures = guard.failing, guard.failures
        v_s, v_d = guard.step(x, self._reference_at(seq, t_ns), t_ns)
        if guard.failures != failures:  # said at once, then at most once a second
            log = self.get_logger()
            text = (f"sample {seq}: {guard.error}; "
                    + ("holding the last good output" if guard.holding else
                       "answered with 0 V on both motors")
                    + f" ({guard.failures} samples so far)")
            if guard.bad_in_a_row == guard.hold + 1:
                log.warn(f"{text}: {guard.bad_in_a_row} bad samples in a row, 0 V on both "
                         "motors until good samples resume")
            elif failing:
                log.warn(text, throttle_duration_sec=1.0)
            else:
                log.warn(text)
        elif failing:
            self.get_logger().info(f"sample {seq}: good again, controlling")
        out = self._out
        out.header.stamp = stamp
        out.seq = seq
        out.v_s = v_s
        out.v_d = v_d
        self.seq.answered(seq)
        self.samples += 1
        if self.guard.saturated:
            self.saturated_samples += 1
        self.voltage_pub.publish(out)

    def _on_measurement(self, msg: Measurement) -> None:
        if self._of_run(msg.run_id) and self._is_new(msg.seq):
            self._answer(msg.seq, msg.header.stamp,
                         (msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate,
                          msg.travel, msg.travel_rate))

    def _on_estimate(self, msg: State) -> None:
        if not (self._of_run(msg.run_id) and self._is_new(msg.seq)):
            return
        if self.watch.on_estimate(io.stamp_to_nanoseconds(msg.header.stamp)):
            self.get_logger().info(
                f"state estimates are back at seq {msg.seq}: controlling again "
                f"({self.watch.stale_samples} samples answered with 0 V so far)")
        self._answer(msg.seq, msg.header.stamp,
                     (msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate,
                      msg.travel, msg.travel_rate))

    def _watch_measurements(self, context) -> None:
        """state_source=estimate: the measurements are looked at, not answered, so they
        are taken in batches every WATCH_PERIOD s (wall clock) from a reader that wakes
        no one; the controller is woken once a sample, by its estimate. The safe output
        then reaches the motors up to WATCH_PERIOD later than the stale sample."""
        from rclpy.clock import Clock, ClockType

        self._taken = TakenReaders(self, context)
        self._measurements = self._taken.subscribe(Measurement, io.MEASUREMENT, io.WATCH_QOS)
        self.create_timer(WATCH_PERIOD, self._take_measurements,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _take_measurements(self) -> None:
        for msg, _info in TakenReaders.take_all(self._measurements):
            self._on_measurement_seq(msg)

    def destroy_node(self):
        if getattr(self, "_taken", None) is not None:
            self._taken.destroy()
        return super().destroy_node()

    def _on_measurement_seq(self, msg: Measurement) -> None:
        """state_source=estimate: a measurement too far ahead of the newest estimate is
        answered with the safe output (the law not stepped, heli_control.safety); it does
        not count as the answer to an estimate, so a late estimate of it is controlled."""
        if not self._of_run(msg.run_id):
            return
        t_ns = io.stamp_to_nanoseconds(msg.header.stamp)
        first = not self.watch.stale
        if not self.watch.on_measurement(msg.seq, t_ns):
            return
        out = self._safe
        out.header.stamp = msg.header.stamp
        out.seq = msg.seq
        out.v_s, out.v_d = SAFE_OUTPUT
        self.voltage_pub.publish(out)
        text = (f"state estimates are stale: no estimate for "
                f"{(t_ns - self.watch.estimate_ns) * 1e-9:.3f} s (> estimate_timeout "
                f"{self.estimate_timeout_ns * 1e-9:g} s) at measurement seq {msg.seq}, newest "
                f"estimate seq {self.seq.last}: commanding 0 V on both motors until "
                f"estimates come ({self.watch.stale_samples} samples so far)")
        if first:
            self.get_logger().warn(text)
        else:
            self.get_logger().warn(text, throttle_duration_sec=1.0)


def main(args=None) -> None:
    main_for(Controller, args)


if __name__ == "__main__":
    main()
