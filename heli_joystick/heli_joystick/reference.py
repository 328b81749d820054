"""Scripted reference node `reference`: a profile (parameter `profile`, see
heli_joystick.profile) on /heli/reference, following the node's clock (sim time in
lockstep with use_sim_time:=true).

It publishes ahead of the clock: at clock time `now` every sample with stamp up to
`now + lead` is out, stamped with the time from which it holds (the controller uses,
for measurement k, the newest reference stamped <= t_k: docs/conventions.md). Samples
lie on the grid origin + j / rate_hz and on every segment boundary, so a step edge is
exact. At most `burst` messages go out per 10 ms, below the readers' queue depth; a
reader that matches late is sent the reference in force and those ahead again.
"""

from __future__ import annotations

from collections import deque

from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces as io
from heli_common.interfaces import PUBLISH_QOS
from heli_common.parameters import descriptor
from heli_common.runs import declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_joystick.profile import (
    EXAMPLE,
    FIELDS,
    NS,
    ProfileError,
    fields_of,
    parse_profile,
    sample_times_ns,
)
from heli_msgs.msg import Reference

ORIGINS = ("auto", "clock", "start")
#: How often (wall clock) the node looks at its clock and publishes, s.
TICK = 0.01


class ScriptedReference(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("reference", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        d = descriptor
        try:
            self.declare_parameter("profile", Parameter.Type.STRING_ARRAY, d(
                "Segments '<field> <kind> <t_start> <t_end> <args...>', added up per field; "
                "kinds: step VALUE, ramp V_START V_END, sine AMPLITUDE FREQ_HZ [PHASE_DEG], "
                "hold VALUE, square AMPLITUDE FREQ_HZ [PHASE_DEG]; t_end may be inf",
                read_only=True))
            lines = self.get_parameter("profile").value
        except ParameterUninitializedException:
            raise NodeExit(2, f"profile is not set: give it as a string array, e.g. "
                              f"-p profile:=\"['{EXAMPLE}']\" or in a params file") from None
        except InvalidParameterTypeException as err:
            raise NodeExit(2, f"profile must be an array of strings, one segment each, e.g. "
                              f"['{EXAMPLE}'] ({err})") from None
        try:
            self.profile = parse_profile(lines)
        except ProfileError as err:
            raise NodeExit(2, str(err)) from None
        self.declare_parameter("rate_hz", 100.0, d(
            "Samples of the profile per s of the node's clock (plus every segment boundary)",
            0.1, 10000.0, read_only=True))
        self.declare_parameter("lead", 1.0, d(
            "Publish this far (s of the node's clock) ahead of it", 0.0, 60.0, read_only=True))
        self.declare_parameter("burst", 5, d(
            "At most this many messages per 10 ms (keep below the readers' queue depth, 10)",
            1, 1000, integer=True, read_only=True))
        self.declare_parameter("origin", "auto", d(
            "t = 0 of the profile: clock (the clock's 0, sim time), start (when the node "
            "started), auto (clock on sim time, else start)",
            read_only=True, constraints="auto | clock | start"))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        origin = gp("origin")
        if origin not in ORIGINS:
            raise NodeExit(2, f"origin={origin!r} must be one of {list(ORIGINS)}")
        sim_time = bool(gp("use_sim_time"))
        if origin == "auto":
            origin = "clock" if sim_time else "start"
        self.origin_ns = 0 if origin == "clock" else self.get_clock().now().nanoseconds
        self.period_ns = max(1, int(round(NS / float(gp("rate_hz")))))
        self.lead_ns = int(round(float(gp("lead")) * NS))
        self.burst = int(gp("burst"))
        self.run_id = declare_run_id(self, "reference")

        self.publisher = self.create_publisher(Reference, io.REFERENCE, PUBLISH_QOS)
        self._reset()
        self._timer = self.create_timer(TICK, self._tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        end = self.profile.end_ns
        self.get_logger().info(
            f"profile of {len(self.profile.segments)} segment(s) on {fields_of(self.profile)}, "
            f"{'sim time' if sim_time else 'the system clock'} from "
            f"{'its 0' if origin == 'clock' else 'the start of this node'}, ends "
            + ("never" if end is None else f"at t={end / NS:g} s")
            + f"; {1e9 / self.period_ns:g} samples/s, {self.lead_ns / NS:g} s ahead")

    def _reset(self) -> None:
        self._until: int | None = None     # stamp of the last sample generated
        self._outbox: deque = deque()      # (stamp_ns, values) not yet published
        self._ahead: deque = deque()       # published, stamp > now when last looked
        self._in_force = None              # published, the newest with stamp <= now
        self._last_now: int | None = None
        self._readers = 0
        self._warned_late = False  # once a run: rclpy's once=True is once a process
        self.published = 0

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._last_now is not None and now < self._last_now:
            self.get_logger().info(
                f"clock went back from {self._last_now / NS:g} s to {now / NS:g} s "
                "(a restarted simulator): starting the profile over")
            self._reset()
        self._last_now = now
        self._generate(now)
        readers = self.publisher.get_subscription_count()
        if readers > self._readers:  # a late reader: give it what is in force and ahead
            again = ([self._in_force] if self._in_force else []) + list(self._ahead)
            self._outbox.extendleft(reversed(again))
            self._ahead.clear()
        self._readers = readers
        if readers == 0:
            # Nobody listens yet: keep, for the first reader, the sample in force and
            # those ahead; older ones would only tell it the past.
            while len(self._outbox) > 1 and self._outbox[1][0] <= now:
                self._outbox.popleft()
            return
        for _ in range(min(self.burst, len(self._outbox))):
            stamp, values = self._outbox.popleft()
            self._publish(stamp, values)
            self._ahead.append((stamp, values))
        while self._ahead and self._ahead[0][0] <= now:
            self._in_force = self._ahead.popleft()
        if self._outbox and self._outbox[0][0] <= now and not self._warned_late:
            self._warned_late = True
            self.get_logger().warn(
                f"falling behind the clock: the sample for t={self._outbox[0][0] / NS:g} s "
                f"goes out at {now / NS:g} s; lower rate_hz or raise burst")

    def _generate(self, now: int) -> None:
        horizon = now + self.lead_ns
        if self._until is None:
            self._until = now
            self._outbox.append((now, self.profile.sample_ns(now - self.origin_ns)))
        for t in sample_times_ns(self.profile, self._until - self.origin_ns,
                                 horizon - self.origin_ns, self.period_ns):
            stamp = t + self.origin_ns
            self._outbox.append((stamp, self.profile.sample_ns(t)))
            self._until = stamp

    def _publish(self, stamp_ns: int, values: dict) -> None:
        msg = Reference(run_id=self.run_id)
        msg.header.stamp = io.stamp_from_nanoseconds(stamp_ns)
        for f in FIELDS:
            setattr(msg, f, values[f])
        self.publisher.publish(msg)
        self.published += 1


def main(args=None) -> None:
    main_for(ScriptedReference, args)


if __name__ == "__main__":
    main()
