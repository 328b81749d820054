"""Joystick device node: a virtual gamepad through SDL2 itself (SDL's virtual joystick,
so pygame's real code path reads it; /dev/uinput is not there in the sandbox), a
recorded pad replayed by the real process, and the no-device path of the real process
(a clear message, no exit, its executor free). Its rate and idle CPU: `make bench`."""

import json
import os
import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_joystick.device import DeviceError, VirtualPad

from graph import spin_until


def virtual_pad():
    try:
        return VirtualPad()
    except DeviceError as err:
        pytest.skip(str(err))


def test_a_virtual_pad_through_sdl_is_published_while_connected_and_unplugging_is_neutral(
        context, executor):
    from heli_joystick.joy import Joystick
    from heli_plant.model import load_rig

    joy = Joystick(context=context, parameter_overrides=[
        Parameter("hotplug_period", value=0.1)])
    try:
        executor.add_node(joy)
        listener = Node("listener", context=context)
        executor.add_node(listener)
        got = []
        listener.create_subscription(Joy, interfaces.JOY, lambda m: got.append(
            (list(m.axes), list(m.buttons), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
            interfaces.CONTROL_QOS)
        assert spin_until(executor, lambda: joy.publisher.get_subscription_count() >= 1, 10.0)
        assert not joy.state.connected

        pad = virtual_pad()
        # Plugged in while the node waits: found at its next hot-plug check.
        assert spin_until(executor, lambda: joy.state.connected and got, 10.0)
        assert joy.state.name and len(got[-1][0]) == 4 and len(got[-1][1]) == 8
        pad.axis(0, 16384)     # SDL: right half-way -> ROS joy: -0.5 (left is +)
        pad.axis(1, -32768)    # SDL: full forward (negative) -> ROS joy: +1
        pad.button(4, True)
        assert spin_until(executor, lambda: got[-1][0][0] == pytest.approx(-0.5, abs=1e-3)
                          and got[-1][0][1] == 1.0 and got[-1][1][4] == 1, 10.0), got[-1]
        # While connected it publishes on its timer at the rig's joystick rate, every
        # message newer than the last.
        assert joy.rate_hz == pytest.approx(1.0 / load_rig().params.joystick_sample_time)
        n0 = len(got)
        assert spin_until(executor, lambda: len(got) >= n0 + 50, 20.0), len(got) - n0
        stamps = [stamp for _, _, stamp in got]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))

        deflected = got[-1][:2]
        pad.unplug()
        n1 = len(got)
        assert spin_until(executor, lambda: not joy.state.connected, 10.0)
        assert spin_until(executor, lambda: got[-1][0] == [0.0] * 4, 10.0)
        # The first change after the unplug is to neutral (axes and buttons), and then it
        # waits quietly for a pad: no deflection ever comes back.
        after = [m[:2] for m in got[n1:]]
        first = next(i for i, m in enumerate(after) if m != deflected)
        assert after[first] == ([0.0] * 4, [0] * 8), after[first]
        assert all(m == ([0.0] * 4, [0] * 8) for m in after[first:])
    finally:
        joy.close()
        joy.destroy_node()


def write_events(path, events):
    path.write_text("".join(json.dumps(e) + "\n" for e in events))


def test_a_recorded_pad_replayed_by_the_real_node_goes_neutral_when_unplugged(
        tmp_path, context, executor, processes):
    events = tmp_path / "pad.jsonl"
    write_events(events, [
        {"t": 0.0, "event": "added", "name": "Recorded Pad", "axes": 2, "buttons": 5},
        {"t": 1.0, "event": "axis", "axis": 1, "value": -0.6},
        {"t": 1.0, "event": "button", "button": 4, "pressed": True},
        {"t": 4.0, "event": "removed"},
    ])
    node = procs.start_node("heli_joystick", "joy", params={
        "backend": "replay", "replay_file": str(events)})
    processes.append(node)
    listener = Node("listener", context=context)
    executor.add_node(listener)
    got = []
    listener.create_subscription(Joy, interfaces.JOY, lambda m: got.append(
        (list(m.axes), list(m.buttons))), interfaces.CONTROL_QOS)
    assert spin_until(executor, lambda: ([pytest.approx(0.0), pytest.approx(0.6)],
                                         [0, 0, 0, 0, 1]) in got, 10.0), (got[-1:],
                                                                          node.output())
    assert spin_until(executor, lambda: got[-1] == ([0.0, 0.0], [0] * 5)
                      and "unplugged" in node.output(), 10.0), node.output()
    assert "'Recorded Pad' unplugged: published neutral axes" in node.output()
    assert node.poll() is None  # still there, waiting for a pad


def test_without_a_pad_the_node_says_so_and_keeps_waiting_with_its_executor_free(
        processes, context, executor):
    from rclpy.parameter_client import AsyncParameterClient

    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    node = procs.start_node("heli_joystick", "joy", env=env)
    processes.append(node)
    deadline = time.monotonic() + 30.0
    while "no joystick found" not in node.output() and time.monotonic() < deadline:
        assert node.poll() is None, node.output()
        time.sleep(0.05)
    assert "no joystick found" in node.output(), node.output()
    assert "plug a gamepad in; waiting for one, checking every 1 s" in node.output()
    # Waiting is a timer, not a loop: the node's executor still answers a parameter
    # request, and it says so once.
    asker = Node("asker", context=context)
    executor.add_node(asker)
    client = AsyncParameterClient(asker, "/joy")
    assert client.wait_for_services(timeout_sec=30.0), node.output()
    answer = client.get_parameters(["hotplug_period"])
    assert spin_until(executor, answer.done, 30.0)
    assert answer.result().values[0].double_value == 1.0
    assert node.poll() is None, node.output()
    assert node.output().count("no joystick found") == 1, node.output()
