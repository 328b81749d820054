"""Simulator node: the nonlinear rig in place of the real one, on the rig's topics.

realtime: a wall-clock timer at rate_hz integrates one sample under the last voltage
(zero-order hold) and publishes the measurement; a voltage is taken only if it answers
one of the samples of the last command_timeout, and a watchdog puts 0 V on both motors
when none came for command_timeout. lockstep: publishes /clock and measurement k, then
waits for the Voltages answering k before integrating to k+1; runs are deterministic and
as fast as the loop allows. realtime: the loop's delay, sample to answer, on
/heli/loop_delay once a second and at shutdown (heli_plant.loop_delay). Both send sample
0 once the graph is matched (clocking.StartGate: the readers of the measurement asked
for, a publisher of the voltages, every reader of the truth); the truth goes out only
while someone reads it (looked at every TRUTH_LOOK samples). Every sample carries the
run id (heli_common.runs); voltages of another run are dropped, and so are those of any
controller but the run's first (heli_plant.safety.FirstController).
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg

from heli_common import interfaces
from heli_common.parameters import ParameterError, accepted, positive, refuse_fixed, refused
from heli_common.runs import declare_run_id, new_run_id, run_text
from heli_common.runtime import NodeExit, StopFlag, main_for, reader_nodes
from heli_msgs.msg import Measurement, State, Voltages
from heli_plant import clocking
from heli_plant.build import DEFAULTS, BuildError, build_plant
from heli_plant.clocking import (
    GraphCounts,
    LockstepLoop,
    RealtimeLoop,
    StartGate,
    StartWait,
    Waiting,
)
from heli_plant.loop_delay import LoopDelayPublisher
from heli_plant.parameters import SIMULATOR_FIXED, declare_simulator_parameters
from heli_plant.rig_parameter import declare_rig
from heli_plant.safety import ANSWERING, OTHER_CONTROLLER

MODES = ("realtime", "lockstep")
#: Samples between two looks at whether anyone reads /heli/state_true (a reader that
#: joins mid-run misses at most this many; the start rule waits for those in the graph).
TRUTH_LOOK = 25


class Simulator(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("sim", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        base = declare_rig(self)
        declare_simulator_parameters(self, base)
        self.run_id = declare_run_id(self, "plant") or new_run_id()

        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        self.mode = gp("mode")
        if self.mode not in MODES:
            raise NodeExit(2, f"mode={self.mode!r} must be one of {list(MODES)}")
        rate_hz = float(gp("rate_hz"))
        try:
            parts = build_plant({n: gp(n) for n in ("v_s0", "rate_hz", *DEFAULTS)}, base)
        except BuildError as err:
            raise NodeExit(2, str(err)) from None
        self.dt, rig, self.plant = parts.dt, parts.rig, parts.plant
        self.command_timeout = float(gp("command_timeout"))
        self.lockstep_timeout = float(gp("lockstep_timeout"))
        self.lockstep_resend = float(gp("lockstep_resend"))
        self.min_subscribers = int(gp("lockstep_min_subscribers"))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._take_parameters)

        pub_qos = (interfaces.LOCKSTEP_PUBLISH_QOS if self.mode == "lockstep"
                   else interfaces.PUBLISH_QOS)
        self.measurement_pub = self.create_publisher(Measurement, interfaces.MEASUREMENT, pub_qos)
        self.state_pub = self.create_publisher(State, interfaces.STATE_TRUE, pub_qos)
        self.voltage_sub = self.create_subscription(Voltages, interfaces.VOLTAGES,
                                                    self._on_voltages, interfaces.CONTROL_QOS)
        self._say = self._sayings()
        self._measurement = Measurement(run_id=self.run_id)
        self._state = State(run_id=self.run_id)
        self._truth_read = False  # whether /heli/state_true had a reader at the last look
        self.resent = 0
        self._started_at = time.monotonic()
        self._last_progress = self._last_send = self._started_at
        if self.mode == "lockstep":
            last_seq = parts.last_seq  # the loop holds once it is out (None: no end)
            self.gate = StartGate(self.min_subscribers, True, self.lockstep_timeout)
            self.wait = StartWait(self.gate, self.mode, self._started_at)
            self.loop = LockstepLoop(self.plant, self._publish_step, self.run_id, last_seq)
            self.clock_pub = self.create_publisher(ClockMsg, interfaces.CLOCK, pub_qos)
            self._clock = ClockMsg()
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self._watch = self.create_timer(0.01, self._lockstep_watch, clock=wall)
        else:
            min_readers = int(gp("realtime_min_subscribers"))
            self.gate = StartGate(min_readers, min_readers > 0, float(gp("start_timeout")))
            self.wait = StartWait(self.gate, self.mode, self._started_at)
            self.loop = RealtimeLoop(self.plant, lambda stamp_ns: self._publish_sample(
                interfaces.stamp_from_nanoseconds(stamp_ns)), self.run_id, self.command_timeout)
            self.loop_delay = LoopDelayPublisher(self, self.run_id, self.loop.latency,
                                                 lambda: self.plant.seq)
            self._timer = None
            self._gate_watch = None
            if not self._realtime_start():
                wall = Clock(clock_type=ClockType.STEADY_TIME)
                self._gate_watch = self.create_timer(0.01, self._realtime_start, clock=wall)
        self.get_logger().info(
            f"{self.mode} at {rate_hz:g} Hz, true V_s0={rig.params.v_s0:g} V, "
            f"x0={list(self.plant.x)}, run {run_text(self.run_id)}")

    def close(self) -> None:
        """At shutdown: say what the run did (samples, sim time, rejected commands);
        wall time counts from sample 0 (in lockstep, once the graph was ready)."""
        for line in self.loop.report(time.monotonic() - self._started_at, self.resent):
            self.get_logger().info(line)
        if self.mode == "realtime":
            self.loop_delay.publish_last()

    # -- parameters -------------------------------------------------------------------

    def _check_parameters(self, params: list[Parameter]):
        try:
            refuse_fixed(params, SIMULATOR_FIXED, lambda name: self.get_parameter(name).value)
            for p in params:
                if p.name in ("lockstep_timeout", "lockstep_resend"):
                    positive(p.name, p.value)
        except ParameterError as err:
            return refused(str(err))
        return accepted()

    def _take_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name in ("lockstep_timeout", "lockstep_resend"):
                setattr(self, p.name, float(p.value))
            if p.name == "lockstep_timeout" and self.mode == "lockstep":
                self.gate.timeout = float(p.value)

    # -- publishing ---------------------------------------------------------------------

    def _publish_sample(self, stamp) -> None:
        s = self.plant.sample()
        m = self._measurement
        m.header.stamp = stamp
        m.seq = s.seq
        m.pitch, m.elevation, m.travel = s.angles
        m.pitch_rate, m.elevation_rate, m.travel_rate = s.rates
        m.v_f, m.v_b = s.v_f, s.v_b
        # The measurement first: it is the loop's critical path; the controller works
        # on it while the truth and the clock follow.
        self.measurement_pub.publish(m)
        if self.mode == "lockstep":
            self._clock.clock = stamp
            self.clock_pub.publish(self._clock)
        if s.seq % TRUTH_LOOK == 0:
            self._truth_read = self.state_pub.get_subscription_count() > 0
        if self._truth_read:
            st = self._state
            st.header.stamp = stamp
            st.seq = s.seq
            interfaces.state_to_msg(st, s.state)
            self.state_pub.publish(st)
        self._last_send = time.monotonic()

    def _publish_step(self) -> None:
        """Lockstep: the loop moved on to a new sample; publish it at its sim time."""
        self._last_progress = time.monotonic()
        self._publish_sample(interfaces.stamp_from_seconds(self.plant.t))

    # -- commands ---------------------------------------------------------------------

    def _on_voltages(self, msg: Voltages) -> None:
        if self.mode == "realtime":
            did = self.loop.answer(msg.seq, msg.run_id, msg.v_s, msg.v_d, time.monotonic(),
                                   self.get_clock().now().nanoseconds, msg.controller)
        else:
            did = self.loop.answer(msg.seq, msg.run_id, msg.v_s, msg.v_d, msg.controller)
        for note in self.loop.notes(did, msg.seq, msg.run_id, msg.v_s, msg.v_d):
            self._say[note.kind](note.text)

    def _sayings(self) -> dict:
        """How each kind of note is logged: its level and throttle, one line each (rclpy
        keys a throttle by the line that logs)."""
        log = self.get_logger()
        return {
            clocking.NOT_TAKEN: lambda text: log.warn(text, throttle_duration_sec=1.0),
            clocking.NOT_FINITE: lambda text: log.warn(text, throttle_duration_sec=1.0),
            clocking.RESUMED: lambda text: log.info(text),
            clocking.HOLDING: lambda text: log.info(text),
            ANSWERING: lambda text: log.info(text),
            OTHER_CONTROLLER: lambda text: log.warn(text),
        }

    # -- the start rule -----------------------------------------------------------------

    def _graph(self) -> GraphCounts:
        return GraphCounts(self.measurement_pub.get_subscription_count(),
                           self.voltage_sub.get_publisher_count(),
                           self.state_pub.get_subscription_count(),
                           self.count_subscribers(interfaces.STATE_TRUE))

    def _gate_open(self) -> bool | None:
        """Whether the graph is ready for sample 0 (the start rule of both modes); None
        once the wait has timed out (the run then fails, naming what is short)."""
        graph = self._graph()
        waited, note = self.wait.look(
            graph, time.monotonic(), lambda: reader_nodes(self, interfaces.MEASUREMENT),
            interfaces.MEASUREMENT, interfaces.VOLTAGES, interfaces.STATE_TRUE)
        if waited is Waiting.READY:
            self._truth_read = graph.truth_readers > 0
            self._started_at = time.monotonic()
            return True
        if waited is Waiting.TIMED_OUT:
            if note is not None:
                self._stop.fail(1, note.text)
            return None
        return False

    # -- realtime ---------------------------------------------------------------------

    def _realtime_start(self) -> bool:
        """Start the sample timer once the graph is ready; True when it runs."""
        if self._timer is not None:
            return True
        waited = time.monotonic() - self._started_at
        if not self._gate_open():
            return False
        if self._gate_watch is not None:
            self._gate_watch.cancel()
            self.destroy_timer(self._gate_watch)
        self.get_logger().info(
            f"realtime: graph ready after {waited:.2f} s ({self.gate.min_readers} "
            f"readers of {interfaces.MEASUREMENT}): sample 0 out")
        self._timer = self.create_timer(self.dt, self._realtime_tick)
        return True

    def _realtime_tick(self) -> None:
        if self.loop.tick(self.get_clock().now().nanoseconds, time.monotonic(),
                          self.command_timeout):
            self.get_logger().warn(f"no voltage for {self.command_timeout:g} s: motors at "
                                   "0 V until commands resume")

    # -- lockstep ---------------------------------------------------------------------

    def _lockstep_watch(self) -> None:
        if self.loop.holding:
            return  # holding at stop_at: waiting is what it should do
        waited = time.monotonic() - self._last_progress
        if not self.loop.started:
            if self._gate_open():
                self.loop.start()
            return
        if time.monotonic() - self._last_send > self.lockstep_resend:
            self.resent += 1
            self._publish_sample(self._measurement.header.stamp)
        if waited > self.lockstep_timeout:
            self._stop.fail(1, (
                f"lockstep stalled at seq {self.plant.seq}: no answer on "
                f"{interfaces.VOLTAGES} within {self.lockstep_timeout:g} s "
                f"({self.count_publishers(interfaces.VOLTAGES)} publishers)"))


def main(args=None) -> None:
    main_for(Simulator, args)


if __name__ == "__main__":
    main()
