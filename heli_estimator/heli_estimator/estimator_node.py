"""Estimator node (`ros2 run heli_estimator estimator`, node name "estimator"): the
Part IV state estimator at the measurement rate, from /heli/measurement to
/heli/state_estimate, with its design on /heli/estimator/status: the Luenberger
observer (`method: luenberger`, the lab's) or a discrete Kalman filter (`method:
kalman`, heli_estimator.kalman: the same predict/correct, its gain from noise
covariances, steady-state or time-varying from an initial covariance), or a user's
own (`estimator: package.module:Class`, docs/your-own-controller.md).

Thin shell: the designs come from heli_estimator.parameters (ObserverDesigner: where
the poles come from), the estimate of each sample from heli_estimator.estimation, the
seq rule from heli_common.sequence; whole designs are swapped between two samples.
Following the controller's poles, the node has no gain until it has heard them: it
publishes nothing and says so once (a lockstep simulator re-sends the sample, so no
sample is lost when the controller's status arrives).
"""

from __future__ import annotations

import math
import time
from typing import Any

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces as io
from heli_common.parameters import accepted, refused
from heli_common.plugins import PluginError
from heli_common.runs import Follow, RunFollower, declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_common.sequence import Arrival, SeqRule, resync_message
from heli_estimator.design import ObserverDesignError
from heli_estimator.estimation import Estimation, initial_estimate
from heli_estimator.interface import SafeEstimator, angle_bounds, load_estimator
from heli_estimator.parameters import (
    DESIGN_PARAMETERS,
    ObserverDesigner,
    declare_design_parameters,
    declare_estimator_parameters,
    plain,
)
from heli_msgs.msg import ControllerStatus, EstimatorStatus, Measurement, State
from heli_plant.rig_parameter import declare_rig

#: The estimate published when the estimator gave none for a sample (it failed).
NO_ESTIMATE = (math.nan,) * 6


class Estimator(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("estimator", context=context, **kwargs)
        self._stop = stop or StopFlag()
        base = declare_rig(self)
        declare_estimator_parameters(self, base)
        self.sample_time = float(self.get_parameter("sample_time").value)
        self.rig = base.with_params(v_s0=float(self.get_parameter("v_s0").value),
                                    sample_time=self.sample_time)
        self.estimator_spec = self.get_parameter("estimator").value
        self.run = RunFollower(declare_run_id(self, "answers"))
        self.estimation: Estimation | None = None  # the built-in estimator
        if self.estimator_spec:  # the design parameters belong to the built-in: not declared
            try:
                estimator = load_estimator(self.estimator_spec, self.rig)
            except PluginError as err:
                raise NodeExit(2, f"estimator={self.estimator_spec!r}: {err}") from None
        else:
            declare_design_parameters(self)
            self.designer = ObserverDesigner(self.rig, self.sample_time, {
                name: self._value(name) for name in DESIGN_PARAMETERS + ("initial_estimate",)})
            p = self.rig.params
            try:
                x0 = initial_estimate(self.designer.config["initial_estimate"])
                self.estimation = estimator = Estimation(
                    self.designer.build(), x0, p.pitch_limits, p.elevation_limits)
            except ObserverDesignError as err:
                raise NodeExit(2, str(err)) from None
        self.guard = SafeEstimator(estimator, angle_bounds(
            self.rig, float(self.get_parameter("state_margin").value)))
        self._pending: tuple[list, dict, Any] | None = None
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        # Loop publishers offer a deep history (PUBLISH_QOS) so that a reader that was
        # descheduled for a moment loses nothing.
        self.estimate_pub = self.create_publisher(State, io.STATE_ESTIMATE, io.PUBLISH_QOS)
        self.status_pub = self.create_publisher(EstimatorStatus, io.ESTIMATOR_STATUS,
                                                io.STATUS_QOS)
        self.measurement_sub = self.create_subscription(
            Measurement, io.MEASUREMENT, self._on_measurement, io.CONTROL_QOS)
        self.controller_sub = self.create_subscription(
            ControllerStatus, io.CONTROLLER_STATUS, self._on_controller_status, io.STATUS_QOS)

        self.seq = SeqRule()
        self._estimate = State(run_id=self.run.run or 0)
        #: Measurements that came while no observer gain was in force.
        self.waiting = 0
        if self.observer is not None or self.estimation is None:
            self._publish_status()
            self._log_design("estimator")
        else:
            self.get_logger().info(
                f"measured {list(self.designer.config['measured'])}: waiting for the controller's "
                f"closed-loop poles on {io.CONTROLLER_STATUS} to place the observer by the arc")

    # -- parameters -------------------------------------------------------------------

    def _value(self, name: str) -> Any:
        try:
            return plain(self.get_parameter(name).value)
        except ParameterUninitializedException:
            return []

    def _check_parameters(self, params: list[Parameter]):
        for p in params:
            if p.type_ == Parameter.Type.NOT_SET:
                # rclpy would undeclare a dynamically typed parameter given no value,
                # and nobody could set it again; an empty array clears it.
                return refused(f"{p.name} given no value (type NOT_SET) would be undeclared; "
                               "to clear it, set an empty array []")
        if self.estimation is None:  # a user's estimator: no design parameters
            return accepted()
        try:
            checked = self.designer.check({p.name: plain(p.value) for p in params},
                                          self.observer)
        except ObserverDesignError as err:
            return refused(str(err))
        self._pending = ([(p.name, p.value) for p in params], *checked)
        return accepted()

    def _take_parameters(self, params: list[Parameter]) -> None:
        if self.estimation is None:
            return
        pending, self._pending = self._pending, None
        if pending is None or pending[0] != [(p.name, p.value) for p in params]:
            # Not what _check_parameters designed (rclpy calls the two in turn, so this
            # should not happen): design again from the values now in force.
            config = self.designer.with_changes({p.name: plain(p.value) for p in params})
            try:
                observer = self.designer.build(config)
            except ObserverDesignError as err:
                self.get_logger().error(f"parameters {[p.name for p in params]}: {err}")
                return
        else:
            _, config, observer = pending
        names = {p.name for p in params}
        self.designer.config = config
        if "initial_estimate" in names:
            self.estimation.set_initial(config["initial_estimate"])
        if names & set(DESIGN_PARAMETERS):
            self._swap(observer, f"parameters {sorted(names & set(DESIGN_PARAMETERS))}")

    @property
    def skipped(self) -> int:
        """Measurements whose angles or voltages were not all finite (the built-in's)."""
        return self.estimation.skipped if self.estimation is not None else 0

    @property
    def observer(self):
        """The observer in force (None while waiting for the controller's poles, or
        with an estimator of the user's)."""
        return self.estimation.observer if self.estimation is not None else None

    def _swap(self, observer, why: str) -> None:
        # The executor runs callbacks one at a time: a sample sees the old design or
        # the new one, never half of each.
        self.estimation.swap(observer)
        if observer is not None:
            self._publish_status()
            self._log_design(why)

    def _log_design(self, why: str) -> None:
        self.get_logger().info(f"{why}: " + (
            self.estimation.describe() if self.estimation is not None
            else f"{self.estimator_spec} ({self.guard.estimator.report().method})"))

    # -- the controller's poles -----------------------------------------------------------

    def _on_controller_status(self, msg: ControllerStatus) -> None:
        if self.estimation is None:
            return
        poles = [complex(re, im) for re, im in zip(msg.poles_real, msg.poles_imag)]
        self.designer.heard_poles = poles or None
        if not self.designer.follows_controller():
            return  # the parameters fix the gain; the controller's poles are only noted
        if not poles:
            self.get_logger().warn(
                f"controller status (mode {msg.mode!r}) carries no closed-loop poles: "
                "keeping the observer in force; set controller_poles or poles")
            return
        try:
            observer = self.designer.build()
        except ObserverDesignError as err:
            self.get_logger().error(
                f"controller poles from {io.CONTROLLER_STATUS} refused: {err}; keeping the "
                "observer in force")
            return
        self._swap(observer, f"controller {msg.mode} poles")

    # -- samples ----------------------------------------------------------------------------

    def _of_run(self, run_id: int) -> bool:
        """Whether a sample of run run_id is estimated: the run followed (a new one
        after the followed one went silent starts over); another's is counted, told."""
        follow = self.run.follow(run_id, time.monotonic())
        if follow is Follow.SAME:
            return True
        log = self.get_logger()
        if follow is Follow.FOREIGN:
            log.warn(self.run.foreign_message("measurements"), throttle_duration_sec=1.0)
            return False
        log.info(self.run.new_run_message())
        self._estimate.run_id = run_id
        if self.run.previous is not None:
            self.seq.last = None
            self.guard.reset()
        return True

    def _on_measurement(self, msg: Measurement) -> None:
        if not self._of_run(msg.run_id):
            return
        seq = msg.seq
        arrival = self.seq.arrival(seq)
        if arrival is not Arrival.NEW:
            if arrival is Arrival.REPEAT:
                self.estimate_pub.publish(self._estimate)  # a lockstep repeat: same answer
                return
            if arrival is Arrival.STALE:
                return
            if arrival is Arrival.RESYNC:
                self.get_logger().warn(resync_message(self.seq, seq),
                                       throttle_duration_sec=1.0)
            if not self.guard.reset():  # a restarted simulator, or a jump of the count
                self.get_logger().warn(f"{self.estimator_spec}: {self.guard.error}")
        if self.estimation is not None and self.estimation.observer is None:
            self.waiting += 1
            self.get_logger().warn(
                f"measurement {seq} not estimated: no observer gain yet (waiting for "
                f"{io.CONTROLLER_STATUS}; or set controller_poles or poles)", once=True)
            return
        skipped = self.skipped
        failing, failures = self.guard.failing, self.guard.failures
        x = self.guard.step(seq, (msg.pitch, msg.elevation, msg.travel), msg.v_f, msg.v_b)
        if self.skipped != skipped:
            self.get_logger().warn(
                f"measurement {seq} skipped: pitch={msg.pitch}, elevation={msg.elevation}, "
                f"travel={msg.travel}, v_f={msg.v_f}, v_b={msg.v_b} not all finite; the "
                f"estimate is the model's prediction ({self.skipped} skipped so far)",
                throttle_duration_sec=2.0)
        if self.guard.failures != failures:
            text = (f"measurement {seq}: no estimate, {self.guard.error}; published as NaN "
                    f"(the controller answers 0 V), {self.guard.failures} so far")
            if failing:  # at once when the failures start, at most once a second on
                self.get_logger().warn(text, throttle_duration_sec=1.0)
            else:
                self.get_logger().warn(text)
        self.seq.answered(seq)
        est = self._estimate
        est.header.stamp = msg.header.stamp
        est.seq = seq
        (est.pitch, est.pitch_rate, est.elevation, est.elevation_rate, est.travel,
         est.travel_rate) = x.tolist() if x is not None else NO_ESTIMATE
        self.estimate_pub.publish(est)

    # -- status -----------------------------------------------------------------------------

    def status_message(self) -> EstimatorStatus:
        report = self.guard.estimator.report()
        msg = EstimatorStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.method = report.method
        msg.measured = list(report.measured)
        msg.l = io.matrix_to_msg(report.L)
        msg.poles_real, msg.poles_imag = io.poles_to_lists(report.poles)
        msg.observability_rank = report.observability_rank
        msg.unobservable = list(report.unobservable)
        if report.Q is not None:
            msg.q = io.matrix_to_msg(report.Q)  # per-sample process-noise covariance
        if report.R is not None:
            msg.r = io.matrix_to_msg(report.R)
        return msg

    def _publish_status(self) -> None:
        self.status_pub.publish(self.status_message())


def main(args=None) -> None:
    main_for(Estimator, args)


if __name__ == "__main__":
    main()
