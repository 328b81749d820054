"""A realtime plant's loop delay on /heli/loop_delay (heli_msgs/LoopDelay): its figures
(clocking.LoopLatency) once a second on the wall clock and at close, transient-local, so
the recorder keeps the run's last figures in the bag and its metadata."""

from __future__ import annotations

from collections.abc import Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from heli_common import interfaces
from heli_msgs.msg import LoopDelay
from heli_plant.clocking import LoopLatency

#: s of wall clock between two publications.
PERIOD = 1.0


class LoopDelayPublisher:
    """Publishes latency.figures(last_seq()) of run run_id from node."""

    def __init__(self, node: Node, run_id: int, latency: LoopLatency,
                 last_seq: Callable[[], int]):
        self._node = node
        self._latency = latency
        self._last_seq = last_seq
        self._pub = node.create_publisher(LoopDelay, interfaces.LOOP_DELAY, interfaces.STATUS_QOS)
        self._msg = LoopDelay(run_id=run_id)
        self._timer = node.create_timer(PERIOD, self.publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish_last(self) -> None:
        """The figures once more at shutdown; a context already shut down (the node's
        publisher gone) is said, not raised: the plant is already at 0 V."""
        try:
            self.publish()
        except Exception as err:  # rclpy's InvalidHandle, RCLError: what a closed context raises
            self._node.get_logger().warn(f"loop delay not published at shutdown: {err}")

    def publish(self) -> None:
        m = self._msg
        for name, value in self._latency.figures(self._last_seq()).items():
            setattr(m, name, value)
        m.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(m)
