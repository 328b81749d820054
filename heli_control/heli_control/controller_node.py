"""Controller node: each sample and the references to motor voltages.

The gains are those of its mode (pd, travel_rate, lqr, lqr_integral) or a user's own law
(`law: package.module:Class`, docs/your-own-controller.md). Thin shell: gains from
heli_control.parameters.GainTuner (designed in the on-set callback, swapped whole in the
post-set one, announced on /heli/controller/status), the law from heli_control.laws, every
per-message rule from heli_control.loop.ControlLoop; the node logs the notes, each kind from
a line of its own.
"""

from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces, runs, sequence
from heli_common.parameters import ParameterError, accepted, refuse_fixed, refused
from heli_common.runs import RunFollower, declare_run_id
from heli_common.runtime import NodeExit, StopFlag, TakenReaders, main_for
from heli_control import safety, schedule
from heli_control.build import DEFAULTS, BuildError, build_controller
from heli_control.design import ControllerConfig
from heli_control.interface import describe
from heli_control.laws import gains_for
from heli_control.loop import RESET_FAILED, WAITING, ControlLoop, Reply
from heli_control.parameters import (
    CONTROLLER_FIXED,
    GAIN_PARAMETERS,
    GainTuner,
    declare_controller_parameters,
    declare_gain_parameters,
)
from heli_control.safety import SAFE_OUTPUT, OneController
from heli_control.status import controller_status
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
        if not self.get_parameter("law").value:  # a user's law has no gain parameters
            declare_gain_parameters(self, self.rig.params.v_s0)
        names = [n for n in (*DEFAULTS, *GAIN_PARAMETERS) if self.has_parameter(n)]
        try:
            parts = build_controller({n: self.get_parameter(n).value for n in names}, self.rig)
        except BuildError as err:
            raise NodeExit(2, str(err)) from None
        self.state_source = parts.state_source
        self.estimate_timeout_ns = parts.estimate_timeout_ns
        self.law_spec = parts.law_spec
        self.run = RunFollower(declare_run_id(self, "answers"))
        self.law = parts.law
        # The built-in law's gains under live changes; a user's law has none.
        self.tuner = (GainTuner(self.rig, parts.config, parts.design)
                      if parts.config is not None else None)
        self.loop = ControlLoop(
            parts.guard, self.run, parts.reference_age,
            wait_for_reference=parts.wait_for_reference,
            watch_ns=self.estimate_timeout_ns if self._watching() else None,
            label=self.law_spec)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        me = self.get_fully_qualified_name()  # who sends them: the plant answers one
        self._out = Voltages(run_id=self.run.run or 0, controller=me)
        self._safe = Voltages(run_id=self.run.run or 0, controller=me)  # v_s = v_d = 0
        self._say = self._sayings()
        self.voltage_pub = self.create_publisher(Voltages, interfaces.VOLTAGES,
                                                 interfaces.publish_qos(self._sim_time()))
        self.status_pub = self.create_publisher(ControllerStatus, interfaces.CONTROLLER_STATUS,
                                                interfaces.STATUS_QOS)
        self.create_subscription(Reference, interfaces.REFERENCE, self._on_reference,
                                 interfaces.REFERENCE_QOS)
        self._rivals = OneController(self.get_fully_qualified_name())
        self._refused = False
        self._run_since = self.get_clock().now()
        if self.run.run:
            self._rivals.follow(self.run.run, self._run_since.nanoseconds)
        self.create_subscription(ControllerStatus, interfaces.CONTROLLER_STATUS,
                                 self._on_controller_status, interfaces.STATUS_QOS)
        if self.state_source == "measurement":
            self.create_subscription(Measurement, interfaces.MEASUREMENT, self._on_sample,
                                     interfaces.CONTROL_QOS)
        else:
            if self._watching():
                self._watch_measurements(context)
            self.create_subscription(State, interfaces.STATE_ESTIMATE, self._on_sample,
                                     interfaces.CONTROL_QOS)
        self.publish_status()
        self.get_logger().info(f"{self._describe()} from the {self.state_source}")

    def _sayings(self) -> dict:
        """Return each note kind's level and throttle, one line each (rclpy throttles per line)."""
        log = self.get_logger()
        return {
            runs.FOREIGN_RUN: lambda text: log.warn(text, throttle_duration_sec=1.0),
            runs.NEW_RUN: lambda text: log.info(text),
            schedule.FOREIGN_REFERENCE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            schedule.BAD_REFERENCE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            safety.REFERENCE_TOO_OLD: lambda text: log.warn(text),
            safety.REFERENCE_FRESH: lambda text: log.info(text),
            safety.REFERENCE_BEYOND_STOPS: lambda text: log.warn(text, throttle_duration_sec=1.0),
            safety.REFERENCE_TOO_FAST: lambda text: log.warn(text, throttle_duration_sec=1.0),
            safety.BAD_SAMPLE: lambda text: log.warn(text),
            safety.STILL_BAD: lambda text: log.warn(text, throttle_duration_sec=1.0),
            safety.SAFE_OUTPUT_NOW: lambda text: log.warn(text),
            safety.GOOD_AGAIN: lambda text: log.info(text),
            safety.ESTIMATES_STALE: lambda text: log.warn(text),
            safety.STILL_STALE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            safety.ESTIMATES_BACK: lambda text: log.info(text),
            sequence.RESYNC_NOTE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            RESET_FAILED: lambda text: log.warn(text),
            WAITING: lambda text: log.info(text, throttle_duration_sec=1.0),
        }

    # The loop's parts, as the tests look at them.
    guard = property(lambda self: self.loop.guard)
    references = property(lambda self: self.loop.references)
    seq = property(lambda self: self.loop.seq)
    watch = property(lambda self: self.loop.watch)
    samples = property(lambda self: self.loop.samples)
    saturated_samples = property(lambda self: self.loop.saturated_samples)

    # -- parameters ---------------------------------------------------------------------

    @property
    def config(self) -> ControllerConfig | None:
        """The built-in law's configuration in force (None: a user's law)."""
        return self.tuner.config if self.tuner is not None else None

    @property
    def design(self):
        """The built-in law's design in force (None: a user's law)."""
        return self.tuner.design if self.tuner is not None else None

    def _check_parameters(self, params: list[Parameter]):
        """Refuse a change of a safety parameter, or one whose design fails (gains untouched)."""
        try:
            refuse_fixed(params, CONTROLLER_FIXED, lambda name: self.get_parameter(name).value)
            if self.tuner is not None:
                self.tuner.check(params)
        except ParameterError as err:
            return refused(str(err))
        return accepted()

    def _take_parameters(self, params: list[Parameter]) -> None:
        design = self.tuner.take(params) if self.tuner is not None else None
        if design is None:
            return
        t0 = time.perf_counter()
        self.law.swap(gains_for(design))
        self.last_recompute_s = time.perf_counter() - t0
        self.publish_status()
        self.get_logger().info(f"new gains in force: {self._describe()}")

    # -- status -------------------------------------------------------------------------

    def _describe(self) -> str:
        law = describe(self.law.report())
        return f"law {self.law_spec}: {law}" if self.law_spec else law

    def status_message(self) -> ControllerStatus:
        return controller_status(self.law.report(), self.state_source,
                                 self.get_clock().now().to_msg(), self.run.run or 0,
                                 self.get_fully_qualified_name(), self._run_since.to_msg())

    def publish_status(self) -> None:
        self.status_pub.publish(self.status_message())

    # -- samples ------------------------------------------------------------------------

    def _on_reference(self, msg: Reference) -> None:
        self._reply(msg, Reply.NONE, self.loop.reference(
            interfaces.stamp_to_nanoseconds(msg.header.stamp),
            (msg.pitch, msg.elevation_rate, msg.travel_rate, msg.elevation), msg.run_id))

    def _on_sample(self, msg: Measurement | State) -> None:
        """A measurement or a state estimate (state_source): the state to answer."""
        self._reply(msg, *self.loop.sample(
            msg.run_id, msg.seq, interfaces.stamp_to_nanoseconds(msg.header.stamp),
            (msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate, msg.travel,
             msg.travel_rate), time.monotonic()))

    def _on_measurement_seq(self, msg: Measurement) -> None:
        """Answer a measurement too far ahead of the newest estimate with the safe output."""
        self._reply(msg, *self.loop.measurement(
            msg.run_id, msg.seq, interfaces.stamp_to_nanoseconds(msg.header.stamp),
            time.monotonic()))

    def _on_controller_status(self, msg: ControllerStatus) -> None:
        """Another controller's status: one controller per run (OneController)."""
        self._refuse(self._rivals.heard(msg.node, msg.run_id,
                                        interfaces.stamp_to_nanoseconds(msg.run_since)))

    def _refuse(self, why: str | None) -> None:
        """Never answer again, and end the process with status 1 saying why."""
        if why is None or self._refused:
            return
        self._refused = True
        self.get_logger().error(why)
        self._stop.fail(1, why)

    def _refuse_unless_alone(self) -> None:
        """Started without a run id: answer only as the only publisher of the voltages."""
        me = self.get_fully_qualified_name()
        publishers = [f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                      for i in self.get_publishers_info_by_topic(interfaces.VOLTAGES)]
        why = runs.hand_started_refusal(me, publishers, self.run.run, interfaces.VOLTAGES)
        if why is None:
            self.get_logger().info(runs.alone_message(me, self.run.run))
        self._refuse(why)

    def _reply(self, msg, reply: Reply, notes) -> None:
        for note in notes:
            self._say[note.kind](note.text)
            if note.kind == runs.NEW_RUN:
                self._run_since = self.get_clock().now()
                self.publish_status()
                self._refuse(self._rivals.follow(self.run.run, self._run_since.nanoseconds))
                if not self.run.fixed and not self._refused:
                    self._refuse_unless_alone()
        if reply is Reply.NONE or self._refused:
            return
        if reply is Reply.REPEAT:
            self.voltage_pub.publish(self._out)
            return
        out = self._out if reply is Reply.ANSWER else self._safe
        out.header.stamp = msg.header.stamp
        out.seq = msg.seq
        out.run_id = self.run.run
        out.v_s, out.v_d = self.loop.output if reply is Reply.ANSWER else SAFE_OUTPUT
        self.voltage_pub.publish(out)

    def restart(self) -> None:
        """Integrators to zero and references looked up afresh (a restarted simulator)."""
        notes: list = []
        self.loop.restart(notes)
        self._reply(None, Reply.NONE, notes)

    def _sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _watching(self) -> bool:
        """Whether the estimates are watched: on them, and not on sim time (lockstep waits for
        them)."""
        return self.state_source == "estimate" and not self._sim_time()

    def _watch_measurements(self, context) -> None:
        """Take the measurements every WATCH_PERIOD s (wall clock) from a reader that wakes no
        one.

        They are looked at, not answered: the controller is woken once a sample, by its
        estimate. The safe output then reaches the motors up to WATCH_PERIOD after the stale
        sample."""
        from rclpy.clock import Clock, ClockType

        self._taken = TakenReaders(self, context)
        self._measurements = self._taken.subscribe(Measurement, interfaces.MEASUREMENT,
                                                   interfaces.WATCH_QOS)
        self.create_timer(WATCH_PERIOD, self._take_measurements,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _take_measurements(self) -> None:
        for msg, _info in TakenReaders.take_all(self._measurements):
            self._on_measurement_seq(msg)

    def destroy_node(self):
        if getattr(self, "_taken", None) is not None:
            self._taken.destroy()
        return super().destroy_node()


def main(args=None) -> None:
    main_for(Controller, args)


if __name__ == "__main__":
    main()
