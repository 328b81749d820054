"""Estimator node: the Part IV state estimate at the measurement rate.

From /heli/measurement to /heli/state_estimate, its design on /heli/estimator/status: the
Luenberger observer (`method: luenberger`), a discrete Kalman filter (`method: kalman`,
steady-state or time-varying) or a user's own (`estimator: package.module:Class`,
docs/your-own-controller.md). Thin shell over heli_estimator.parameters (designs),
.estimation (the estimate), .loop (which measurements, what to say) and .status; designs are
swapped whole between two samples. Following the controller's poles, it publishes nothing
until it has heard them, and says so once (a lockstep simulator re-sends the sample, so none
is lost).
"""

from __future__ import annotations

import math
import time
from typing import Any

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces, runs, sequence
from heli_common.parameters import ParameterError, accepted, refuse_fixed, refused
from heli_common.runs import RunFollower, declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_estimator.build import DEFAULTS, BuildError, build_estimator
from heli_estimator.design import ObserverDesignError
from heli_estimator.estimation import Estimation
from heli_estimator.loop import (
    FAILED,
    NO_GAIN,
    RESET_FAILED,
    SKIPPED,
    STILL_FAILING,
    EstimatorLoop,
    Reply,
)
from heli_estimator.parameters import (
    DESIGN_PARAMETERS,
    ESTIMATOR_FIXED,
    declare_design_parameters,
    declare_estimator_parameters,
    plain,
)
from heli_estimator.status import estimator_status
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
        if not self.get_parameter("estimator").value:  # a user's has no design parameters
            declare_design_parameters(self)
        names = [n for n in ("v_s0", "sample_time", *DEFAULTS) if self.has_parameter(n)]
        try:
            parts = build_estimator({n: self._value(n) for n in names}, base)
        except BuildError as err:
            raise NodeExit(2, str(err)) from None
        self.sample_time = parts.sample_time
        self.rig = parts.rig
        self.estimator_spec = parts.spec
        self.run = RunFollower(declare_run_id(self, "answers"))
        self.estimation: Estimation | None = parts.estimation  # the built-in estimator
        self.designer = parts.designer
        self.guard = parts.guard
        self.loop = EstimatorLoop(self.guard, self.run, self.estimation, self.estimator_spec)
        self._pending: tuple[list, dict, Any] | None = None
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        self.estimate_pub = self.create_publisher(
            State, interfaces.STATE_ESTIMATE,
            interfaces.publish_qos(bool(self.get_parameter("use_sim_time").value)))
        self.status_pub = self.create_publisher(EstimatorStatus, interfaces.ESTIMATOR_STATUS,
                                                interfaces.STATUS_QOS)
        self.measurement_sub = self.create_subscription(
            Measurement, interfaces.MEASUREMENT, self._on_measurement, interfaces.CONTROL_QOS)
        self.controller_sub = self.create_subscription(
            ControllerStatus, interfaces.CONTROLLER_STATUS, self._on_controller_status,
            interfaces.STATUS_QOS)

        self._estimate = State(run_id=self.run.run or 0)
        self._say = self._sayings()
        if self.observer is not None or self.estimation is None:
            self._publish_status()
            self._log_design("estimator")
        else:
            self.get_logger().info(
                f"measured {list(self.designer.config['measured'])}: waiting for the "
                f"controller's closed-loop poles on {interfaces.CONTROLLER_STATUS} to place "
                "the observer by the arc")

    def _sayings(self) -> dict:
        """Return each note kind's level and throttle, one line each (rclpy throttles per line)."""
        log = self.get_logger()
        return {
            runs.FOREIGN_RUN: lambda text: log.warn(text, throttle_duration_sec=1.0),
            runs.NEW_RUN: lambda text: log.info(text),
            sequence.RESYNC_NOTE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            RESET_FAILED: lambda text: log.warn(text),
            NO_GAIN: lambda text: log.warn(text, once=True),
            SKIPPED: lambda text: log.warn(text, throttle_duration_sec=2.0),
            FAILED: lambda text: log.warn(text),
            STILL_FAILING: lambda text: log.warn(text, throttle_duration_sec=1.0),
        }

    # The loop's counts, as tests look at them.
    seq = property(lambda self: self.loop.seq)
    waiting = property(lambda self: self.loop.waiting)
    skipped = property(lambda self: self.loop.skipped)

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
        try:
            refuse_fixed(params, ESTIMATOR_FIXED, lambda name: self.get_parameter(name).value)
        except ParameterError as err:
            return refused(str(err))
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
    def observer(self):
        """The observer in force; None while waiting for the controller's poles, or for a user's."""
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
        """Take the poles of this run's controller only: one started beside the graph moves
        nothing."""
        if self.estimation is None or (self.run.run and msg.run_id != self.run.run):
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
                f"controller poles from {interfaces.CONTROLLER_STATUS} refused: {err}; keeping the "
                "observer in force")
            return
        self._swap(observer, f"controller {msg.mode} poles")

    # -- samples ----------------------------------------------------------------------------

    def _on_measurement(self, msg: Measurement) -> None:
        reply, notes = self.loop.measurement(
            msg.run_id, msg.seq, (msg.pitch, msg.elevation, msg.travel), msg.v_f, msg.v_b,
            time.monotonic())
        for note in notes:
            self._say[note.kind](note.text)
        if reply is Reply.NONE:
            return
        est = self._estimate
        if reply is Reply.ESTIMATE:
            x = self.loop.output
            est.header.stamp = msg.header.stamp
            est.seq = msg.seq
            est.run_id = self.run.run
            (est.pitch, est.pitch_rate, est.elevation, est.elevation_rate, est.travel,
             est.travel_rate) = x.tolist() if x is not None else NO_ESTIMATE
        self.estimate_pub.publish(est)  # a lockstep repeat: the same answer again

    # -- status -----------------------------------------------------------------------------

    def status_message(self) -> EstimatorStatus:
        return estimator_status(self.guard.estimator.report(),
                                self.get_clock().now().to_msg())

    def _publish_status(self) -> None:
        self.status_pub.publish(self.status_message())


def main(args=None) -> None:
    main_for(Estimator, args)


if __name__ == "__main__":
    main()
