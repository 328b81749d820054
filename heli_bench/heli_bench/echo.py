"""Echo controller: answers each measurement at once with a fixed, cheap law.

For benchmarks and tests of the plant's loop (not a lab controller): v_s = V_s* plus
an optional elevation-rate damping, v_d = -gain_pitch * pitch - gain_rate * pitch_rate.
Deterministic in the measurement, so two lockstep runs give the same bag. It answers
one run (heli_common.runs): the run_id given, else the first heard.
"""

from __future__ import annotations

import time

from rclpy.node import Node

from heli_common import interfaces
from heli_common.parameters import descriptor
from heli_common.runs import Follow, RunFollower, declare_run_id
from heli_common.runtime import StopFlag, main_for
from heli_msgs.msg import Measurement, Voltages
from heli_plant.model import load_rig


class Echo(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("echo", context=context, **kwargs)
        self.declare_parameter("v_s", load_rig().V_s_star, descriptor("Voltage sum, V"))
        self.declare_parameter("gain_pitch", 0.0, descriptor("V_d per rad of pitch"))
        self.declare_parameter("gain_rate", 0.0, descriptor("V_d per rad/s of pitch rate"))
        self.declare_parameter("executor", "events", descriptor("events | single_threaded",
                                                                read_only=True))
        self.v_s = float(self.get_parameter("v_s").value)
        self.kp = float(self.get_parameter("gain_pitch").value)
        self.kd = float(self.get_parameter("gain_rate").value)
        self.run = RunFollower(declare_run_id(self, "answers"))
        self._out = Voltages(controller=self.get_fully_qualified_name())
        self.pub = self.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
        self.sub = self.create_subscription(Measurement, interfaces.MEASUREMENT,
                                            self._on_measurement, interfaces.CONTROL_QOS)

    def _on_measurement(self, m: Measurement) -> None:
        if self.run.follow(m.run_id, time.monotonic()) is Follow.FOREIGN:
            return
        out = self._out
        out.run_id = m.run_id
        out.header.stamp = m.header.stamp
        out.seq = m.seq
        out.v_s = self.v_s
        out.v_d = -self.kp * m.pitch - self.kd * m.pitch_rate
        self.pub.publish(out)


def main(args=None) -> None:
    main_for(Echo, args)


if __name__ == "__main__":
    main()
