"""Joystick device node `joy`: a USB gamepad on /joy as sensor_msgs/Joy at 100 Hz.

Axes in [-1, 1], ROS joy convention (stick left and forward +1). No pad: says so once and
checks every `hotplug_period` s. Pad unplugged: publishes neutral axes and released buttons
at once, says so, and waits again. `backend: replay` plays a recorded-events file
(heli_joystick.device); `record_file` records the pad's events.
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Joy

from heli_common import interfaces
from heli_common.interfaces import PUBLISH_QOS
from heli_common.parameters import descriptor
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_joystick.device import (
    Added,
    DeviceError,
    EventRecorder,
    JoyState,
    Removed,
    ReplayBackend,
    SdlBackend,
)
from heli_plant.rig_parameter import declare_rig

BACKENDS = ("sdl", "replay")


class Joystick(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, backend=None,
                 **kwargs):
        """backend: a ready device backend (tests); None: the one the parameters name."""
        super().__init__("joy", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        d = descriptor
        rig = declare_rig(self, " giving the joystick rate")
        self.declare_parameter("backend", "sdl", d(
            "sdl: a USB gamepad through SDL2 (pygame); replay: a recorded-events file",
            read_only=True, constraints="sdl | replay"))
        self.declare_parameter("device_name", "", d(
            "Use the first pad whose name contains this (case-insensitive); empty: any",
            read_only=True))
        self.declare_parameter("replay_file", "", d(
            "backend replay: the JSON-lines events file to play", read_only=True))
        self.declare_parameter("record_file", "", d(
            "Write every device event to this JSON-lines file (replayable); empty: none",
            read_only=True))
        self.declare_parameter("rate_hz", 1.0 / rig.params.joystick_sample_time, d(
            "Publishing rate of /joy while a pad is connected, Hz (the rig: 100)",
            1.0, 1000.0, read_only=True))
        self.declare_parameter("hotplug_period", 1.0, d(
            "While no pad is connected, look for one every this many s", 0.01, 60.0,
            read_only=True))
        self.declare_parameter("frame_id", "joy", d("header.frame_id of /joy", read_only=True))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731

        self.rate_hz = float(gp("rate_hz"))
        self.hotplug_period = float(gp("hotplug_period"))
        kind = gp("backend")
        if backend is None:
            backend = self._make_backend(kind, gp("device_name"), gp("replay_file"))
        self.backend = backend
        self.recorder = None
        if gp("record_file"):
            try:
                self.recorder = EventRecorder(gp("record_file"))
            except OSError as err:
                raise NodeExit(2, f"record_file={gp('record_file')!r}: cannot write "
                                  f"({err.strerror})") from None
        self.state = JoyState()
        self.publisher = self.create_publisher(Joy, interfaces.JOY, PUBLISH_QOS)
        self._msg = Joy()
        self._msg.header.frame_id = gp("frame_id")
        self.published = 0
        # The device is wall-clock hardware: its timers never follow sim time.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._fast = self.create_timer(1.0 / self.rate_hz, self._read_and_publish, clock=wall)
        self._slow = self.create_timer(self.hotplug_period, self._look_for_device, clock=wall)
        self._fast.cancel()
        self._look_for_device()
        if not self.state.connected:
            count = getattr(self.backend, "device_count", lambda: 0)()
            self.get_logger().warn(
                f"no joystick found ({kind} backend sees {count} device(s)"
                + (f", none named like {gp('device_name')!r}" if gp("device_name") else "")
                + f"): plug a gamepad in; waiting for one, checking every "
                f"{self.hotplug_period:g} s")

    def _make_backend(self, kind: str, name: str, replay_file: str):
        if kind not in BACKENDS:
            raise NodeExit(2, f"backend={kind!r} must be one of {list(BACKENDS)}")
        try:
            if kind == "replay":
                if not replay_file:
                    raise NodeExit(2, "backend=replay needs replay_file:=<events.jsonl>")
                return ReplayBackend.from_file(replay_file)
            return SdlBackend(name)
        except DeviceError as err:
            raise NodeExit(2, str(err)) from None

    def _poll(self) -> None:
        events = self.backend.poll()
        if self.recorder is not None and events:
            self.recorder.write(events)
        for event in events:
            self.state.apply(event)
            if isinstance(event, Removed):
                self._publish()  # neutral at once: the rig must not keep the deflection
                self.get_logger().warn(
                    f"joystick {self.state.name!r} unplugged: published neutral axes; "
                    f"waiting for a pad, checking every {self.hotplug_period:g} s")
            elif isinstance(event, Added):
                s = self.state
                self.get_logger().info(
                    f"joystick {s.name!r} connected: {len(s.axes)} axes, {len(s.buttons)} "
                    f"buttons; publishing {interfaces.JOY} at {self.rate_hz:g} Hz")

    def _look_for_device(self) -> None:
        self._poll()
        if self.state.connected:
            self._slow.cancel()
            self._fast.reset()
            self._publish()

    def _read_and_publish(self) -> None:
        self._poll()
        if self.state.connected:
            self._publish()
        else:
            self._fast.cancel()
            self._slow.reset()

    def _publish(self) -> None:
        m = self._msg
        m.header.stamp = self.get_clock().now().to_msg()
        m.axes = [float(a) for a in self.state.axes]
        m.buttons = [int(b) for b in self.state.buttons]
        self.publisher.publish(m)
        self.published += 1

    def close(self) -> None:
        self._fast.cancel()
        self._slow.cancel()
        self.backend.close()
        if self.recorder is not None:
            self.recorder.close()


def main(args=None) -> None:
    main_for(Joystick, args)


if __name__ == "__main__":
    main()
