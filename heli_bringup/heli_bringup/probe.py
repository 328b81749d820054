"""`heli up`'s own node: who is in the graph, the plant's newest sample (its stamp is
the sim time in lockstep), what the recorder holds, and the landing's references."""

from __future__ import annotations

import time
from dataclasses import dataclass

from heli_bringup.plan import RECORDER
from heli_common.topics import MEASUREMENT, REFERENCE, STATE_TRUE, VOLTAGES

#: The recorder's heli_msgs/srv/RecorderStatus service.
RECORDER_STATUS = f"/{RECORDER.name}/status"
#: s that one call of the recorder's service may take before it counts as no answer.
CALL_TIMEOUT = 2.0


@dataclass(frozen=True)
class RecorderState:
    """Per recorded topic: publishers its reader has matched, messages taken."""

    matched: dict[str, int]
    counts: dict[str, int]

    @classmethod
    def from_response(cls, response) -> RecorderState:
        return cls(dict(zip(response.topics, map(int, response.publishers))),
                   dict(zip(response.topics, map(int, response.messages))))


class Probe:
    """An rclpy node in a Context of its own, spun only when asked (spin)."""

    def __init__(self, references: bool = False) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions

        from heli_common.interfaces import CONTROL_QOS, PUBLISH_QOS
        from heli_msgs.msg import Measurement

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("_heli_up", context=self.context,
                                      start_parameter_services=False)
        self.sim_time = 0.0
        self.seq = -1
        self.elevation: float | None = None
        self.first_elevation: float | None = None  # of the first sample seen: the stop
        # Newest only (depth 1): this node spins slower than the plant publishes. The
        # plant counts this reader among those sample 0 waits for, so no sample passes
        # unseen before this process watches.
        latest = QoSProfile(depth=1, reliability=CONTROL_QOS.reliability,
                            durability=CONTROL_QOS.durability)
        self.node.create_subscription(Measurement, MEASUREMENT, self._on_measurement, latest)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._status_client = None
        # On the rig: the landing's references (made at the start, so that the
        # controller has matched it by the end).
        self.reference_pub = None
        if references:
            from heli_msgs.msg import Reference

            self.reference_pub = self.node.create_publisher(Reference, REFERENCE, PUBLISH_QOS)

    def _on_measurement(self, msg) -> None:
        self.seq = msg.seq
        self.sim_time = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.elevation = msg.elevation
        if self.first_elevation is None:
            self.first_elevation = msg.elevation

    def publish_reference(self, r) -> None:
        """A landing reference (heli_bringup.landing.LandingReference), stamped now."""
        from heli_msgs.msg import Reference

        msg = Reference(pitch=r.pitch, elevation_rate=r.elevation_rate,
                        travel_rate=r.travel_rate, elevation=r.elevation)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.reference_pub.publish(msg)

    def spin(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def node_names(self) -> set[str]:
        return set(self.node.get_node_names())

    def measurement_readers(self) -> int:
        return self.node.count_subscribers(MEASUREMENT)

    def recorder_ready(self) -> bool:
        # The recorder subscribes to the measurement last: seen, all its readers exist.
        from heli_record.recorder import READERS_NODE

        return any(i.node_name == READERS_NODE
                   for i in self.node.get_subscriptions_info_by_topic(MEASUREMENT))

    def recorder_state(self) -> RecorderState | None:
        """What the recorder holds, or None while it does not answer."""
        from heli_msgs.srv import RecorderStatus

        if self._status_client is None:
            self._status_client = self.node.create_client(RecorderStatus, RECORDER_STATUS)
        if not self._status_client.service_is_ready():
            return None
        future = self._status_client.call_async(RecorderStatus.Request())
        deadline = time.monotonic() + CALL_TIMEOUT
        while not future.done() and time.monotonic() < deadline:
            self.spin(0.02)
        return RecorderState.from_response(future.result()) if future.done() else None

    def recorder_matched_all(self) -> tuple[bool, list[str]]:
        """Whether the recorder's readers have matched every publisher this process
        sees on the topics it records; the topics still short."""
        state = self.recorder_state()
        if state is None:
            return False, ["(the recorder does not answer yet)"]
        from heli_record.recording import unmatched

        short = unmatched(state.matched, self.node.count_publishers)
        return not short, short

    def recorder_has(self, seq: int, answers: bool, references: int | None = None) -> bool:
        """Whether the recorder holds as many measurements and true states as the
        plant has published samples (seq + 1); with answers, the voltages answering
        all but the last, and `references` references if given."""
        if seq < 0:
            return True
        state = self.recorder_state()
        if state is None:
            return False
        # the answer to the last sample may never come: its node may not have seen it
        need = {VOLTAGES: seq} if answers else {MEASUREMENT: seq + 1, STATE_TRUE: seq + 1}
        if answers and references is not None:
            need[REFERENCE] = references
        return all(state.counts.get(topic, n) >= n for topic, n in need.items())

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
