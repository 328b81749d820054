"""Scripted reference node `reference`: a profile on /heli/reference, on the node's clock.

It publishes ahead of the clock: at clock time `now` every sample stamped up to `now + lead`
is out, stamped with the time from which it holds (the controller uses, for measurement k,
the newest reference stamped <= t_k: docs/conventions.md). The stream is
heli_joystick.profile.ReferenceStream. The origin, t = 0 of the profile, is the stamp of the
plant's first sample (measurement seq 0, where the analysis puts t = 0 too): on sim time the
clock's 0; on the wall clock the node waits for the first measurement and publishes nothing
before. Nothing goes out before `min_subscribers` readers have matched, so none misses the
first samples.
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces
from heli_common.parameters import descriptor
from heli_common.runs import declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_joystick.profile import (
    EXAMPLE,
    FIELDS,
    LEAD,
    NS,
    RATE_HZ,
    ProfileError,
    ReferenceStream,
    fields_of,
    parse_profile,
)
from heli_msgs.msg import Measurement, Reference

ORIGINS = ("auto", "clock", "start", "plant")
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
        self.declare_parameter("rate_hz", RATE_HZ, d(
            "Samples of the profile per s of the node's clock (plus every segment boundary)",
            0.1, 10000.0, read_only=True))
        self.declare_parameter("lead", LEAD, d(
            "Publish this far (s of the node's clock) ahead of it", 0.0, 60.0, read_only=True))
        self.declare_parameter("min_subscribers", 1, d(
            "Publish nothing until this many readers of /heli/reference have matched, so "
            "that none misses the first samples (heli up counts them in lockstep)",
            0, 100, integer=True, read_only=True))
        self.declare_parameter("origin", "auto", d(
            "t = 0 of the profile: plant (the stamp of the plant's first sample, "
            "measurement seq 0), clock (the clock's 0, sim time), start (when the node "
            "started), auto (clock on sim time, else plant)",
            read_only=True, constraints="auto | clock | start | plant"))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        origin = gp("origin")
        if origin not in ORIGINS:
            raise NodeExit(2, f"origin={origin!r} must be one of {list(ORIGINS)}")
        sim_time = bool(gp("use_sim_time"))
        if origin == "auto":
            origin = "clock" if sim_time else "plant"
        self.origin = origin
        now_ns = self.get_clock().now().nanoseconds
        self.period_ns = max(1, int(round(NS / float(gp("rate_hz")))))
        self.lead_ns = int(round(float(gp("lead")) * NS))
        self.min_subscribers = int(gp("min_subscribers"))
        self.stream: ReferenceStream | None = None
        self._first_sample = None
        if origin == "plant":
            self.origin_ns: int | None = None
            # 2 s deep, as the recorder's: a node starved at start still takes sample 0.
            self._first_sample = self.create_subscription(
                Measurement, interfaces.MEASUREMENT, self._on_first_sample, interfaces.RECORD_QOS)
        else:
            self.origin_ns = 0 if origin == "clock" else now_ns
            # From the origin on; but the system clock's 0 lies decades back: from now.
            self._begin(now_ns if origin == "clock" and not sim_time else None)
        self.run_id = declare_run_id(self, "reference")

        self.publisher = self.create_publisher(Reference, interfaces.REFERENCE,
                                               interfaces.publish_qos(sim_time))
        self._listened = False
        self._last_now: int | None = None
        self.published = 0
        self._timer = self.create_timer(TICK, self._tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        end = self.profile.end_ns
        self.get_logger().info(
            f"profile of {len(self.profile.segments)} segment(s) on {fields_of(self.profile)}, "
            f"{'sim time' if sim_time else 'the system clock'} from "
            + {"clock": "its 0", "start": "the start of this node",
               "plant": "the plant's first sample"}[origin] + ", ends "
            + ("never" if end is None else f"at t={end / NS:g} s")
            + f"; {1e9 / self.period_ns:g} samples/s, {self.lead_ns / NS:g} s ahead")

    def _begin(self, first_ns: int | None = None) -> None:
        self.stream = ReferenceStream(self.profile, self.period_ns, self.lead_ns,
                                      self.origin_ns, first_ns)

    def _on_first_sample(self, msg: Measurement) -> None:
        if self.stream is not None or (self.run_id and msg.run_id != self.run_id):
            return  # another graph's plant on this ROS domain is not this run's t = 0
        stamp_ns = interfaces.stamp_to_nanoseconds(msg.header.stamp)
        self.origin_ns = stamp_ns
        self._begin()
        text = (f"t = 0 at the plant's first sample (seq {msg.seq}, stamp "
                f"{stamp_ns / NS:.6f} s)")
        if msg.seq == 0:
            self.get_logger().info(text)
        else:
            self.get_logger().warn(f"{text}: samples 0 to {msg.seq - 1} went out before "
                                   "this node read the measurement; the profile starts late")

    def _reset(self) -> None:
        self.stream.reset()
        self._listened = False  # min_subscribers have matched (once a run)
        self._last_now: int | None = None
        self.published = 0

    def _tick(self) -> None:
        if self.stream is None:
            return  # waiting for the plant's first sample: t = 0
        if self._first_sample is not None:  # its work is done: no 500 Hz callback
            self.destroy_subscription(self._first_sample)
            self._first_sample = None
        now = self.get_clock().now().nanoseconds
        if self._last_now is not None and now < self._last_now:
            self.get_logger().info(
                f"clock went back from {self._last_now / NS:g} s to {now / NS:g} s "
                "(a restarted simulator): starting the profile over")
            self._reset()
        self._last_now = now
        if not self._listened:
            if self.publisher.get_subscription_count() < self.min_subscribers:
                return
            self._listened = True
            due = self.stream.due(now)
            # Waited on the system clock: the samples before the one in force are past.
            in_force = max((i for i, (stamp, _) in enumerate(due) if stamp <= now), default=0)
            due = due[in_force:]
        else:
            due = self.stream.due(now)
        for stamp, values in due:
            self._publish(stamp, values)

    def _publish(self, stamp_ns: int, values: dict) -> None:
        msg = Reference(run_id=self.run_id)
        msg.header.stamp = interfaces.stamp_from_nanoseconds(stamp_ns)
        for f in FIELDS:
            setattr(msg, f, values[f])
        self.publisher.publish(msg)
        self.published += 1


def main(args=None) -> None:
    main_for(ScriptedReference, args)


if __name__ == "__main__":
    main()
