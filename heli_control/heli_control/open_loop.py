"""Open-loop voltage source: answers every measurement with the same voltages.

So a lockstep run needs no controller (open-loop drops, recorder benchmarks, the graph's
plumbing under test). Measurement k is answered with Voltages seq k and the same stamp, a
repeat again; it answers one run (heli_common.runs).
"""

from __future__ import annotations

import time

from rclpy.node import Node

from heli_common import interfaces
from heli_common.parameters import descriptor
from heli_common.runs import Follow, RunFollower, declare_run_id
from heli_common.runtime import StopFlag, main_for
from heli_msgs.msg import Measurement, Voltages


class OpenLoop(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("open_loop", context=context, **kwargs)
        self.declare_parameter("v_s", 0.0, descriptor(
            "Voltage sum V_s = V_f + V_b sent for every sample, V", -20.0, 20.0))
        self.declare_parameter("v_d", 0.0, descriptor(
            "Voltage difference V_d = V_f - V_b sent for every sample, V", -20.0, 20.0))
        self.declare_parameter("executor", "events", descriptor(
            "events | single_threaded (read from the command line at start)", read_only=True))
        self.run = RunFollower(declare_run_id(self, "answers"))
        self.add_post_set_parameters_callback(self._take)
        self._take([])
        self.answered = 0
        self._out = Voltages(controller=self.get_fully_qualified_name())
        self.pub = self.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
        self.sub = self.create_subscription(Measurement, interfaces.MEASUREMENT,
                                            self._on_measurement, interfaces.CONTROL_QOS)

    def _take(self, _params) -> None:
        self.v_s = float(self.get_parameter("v_s").value)
        self.v_d = float(self.get_parameter("v_d").value)

    def _on_measurement(self, m: Measurement) -> None:
        follow = self.run.follow(m.run_id, time.monotonic())
        if follow is Follow.FOREIGN:
            self.get_logger().warn(self.run.foreign_message("measurements"),
                                   throttle_duration_sec=1.0)
            return
        out = self._out
        out.run_id = m.run_id
        out.header.stamp = m.header.stamp
        out.seq = m.seq
        out.v_s, out.v_d = self.v_s, self.v_d
        self.pub.publish(out)
        self.answered += 1


def main(args=None) -> None:
    main_for(OpenLoop, args)


if __name__ == "__main__":
    main()
