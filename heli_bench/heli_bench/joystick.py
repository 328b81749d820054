"""Joystick benchmark: the `joy` node with a virtual gamepad (SDL's own, read through
pygame as a real one is): the /joy rate it achieves while connected (the rig's is
100 Hz) and how long after the unplug the neutral message arrives; and the CPU of a
`joy` process waiting for a pad (it checks once a second).

`run() -> dict` (flat, named numbers; `make bench` aggregates them)."""

from __future__ import annotations

import os
import time
from pathlib import Path

SECONDS = 3.0


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _spin_until(executor, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def connected_pad(seconds: float = SECONDS) -> dict:
    """/joy rate with a virtual pad connected, and unplug-to-neutral time."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Joy

    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_joystick.device import VirtualPad
    from heli_joystick.joy import Joystick

    ros = PrivateContext()
    try:
        ex = ros.executor
        joy = Joystick(context=ros.context,
                       parameter_overrides=[Parameter("hotplug_period", value=0.1)])
        listener = ros.node("bench_joy_listener", spin=False)
        got: list[tuple[float, list[float]]] = []
        listener.create_subscription(Joy, interfaces.JOY, lambda m: got.append(
            (time.monotonic(), list(m.axes))), interfaces.CONTROL_QOS)
        ex.add_node(joy)
        ex.add_node(listener)
        pad = VirtualPad()
        try:
            if not _spin_until(ex, lambda: joy.state.connected and got, 30.0):
                raise RuntimeError("the virtual pad was not found within 30 s")
            pad.axis(0, 16384)
            _spin_until(ex, lambda: got[-1][1][0] != 0.0, 10.0)
            n0, t0 = len(got), time.monotonic()
            _spin_until(ex, lambda: time.monotonic() - t0 >= seconds, seconds + 1.0)
            rate = (len(got) - n0) / (time.monotonic() - t0)
            pad.unplug()
            unplugged = time.monotonic()
            if not _spin_until(ex, lambda: got[-1][1] == [0.0] * len(got[-1][1]), 10.0):
                raise RuntimeError("no neutral /joy within 10 s of the unplug")
            neutral = next(t for t, axes in got if t >= unplugged and not any(axes))
        finally:
            joy.close()
    finally:
        ros.close()
    return {"joy_rate_hz": rate, "joy_unplug_to_neutral_ms": 1e3 * (neutral - unplugged)}


def waiting_cpu(seconds: float = SECONDS) -> dict:
    """CPU of a `joy` process while it waits for a pad, % of one core."""
    from heli_bringup import processes

    node = processes.start_node("heli_joystick", "joy",
                                env=dict(os.environ, SDL_VIDEODRIVER="dummy"))
    try:
        deadline = time.monotonic() + 30.0
        while "no joystick found" not in node.output():
            if time.monotonic() > deadline or node.poll() is not None:
                raise RuntimeError(f"joy did not say it is waiting:\n{node.output()}")
            time.sleep(0.05)
        cpu0, t0 = _cpu_seconds(node.pid), time.monotonic()
        time.sleep(seconds)  # measuring: the node waits meanwhile
        cpu1, t1 = _cpu_seconds(node.pid), time.monotonic()
    finally:
        processes.stop([node])
    return {"joy_waiting_cpu_pct": 100.0 * (cpu1 - cpu0) / (t1 - t0)}


def run() -> dict:
    return {**connected_pad(), **waiting_cpu()}


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
