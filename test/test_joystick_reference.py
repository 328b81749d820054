"""Scripted reference node: the profile sampled on sim time, published ahead of the
clock by `lead` with stamps = the time each value holds from; a malformed profile
refused at start with the segment and field named."""

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_joystick.profile import parse_profile
from heli_joystick.reference import ScriptedReference
from heli_msgs.msg import Reference

from graph import Collector, spin_until

NS = 1_000_000_000
PART3_STEP = "elevation_rate step 7.0 9.0 0.5"


def params_file(tmp_path, **params):
    path = tmp_path / "reference.yaml"
    path.write_text(yaml.safe_dump({"reference": {"ros__parameters": params}}))
    return str(path)


def newest_at(received, t_ns):
    """What the controller uses at t: the newest reference stamped <= t."""
    held = [(stamp, value) for stamp, value in received if stamp <= t_ns]
    return max(held)[1] if held else None


def test_the_part_iii_step_follows_sim_time_ahead_by_the_lead(tmp_path, context, executor,
                                                              processes):
    lead, rate = 0.5, 10.0
    node = procs.start_node("heli_joystick", "reference", params_files=[params_file(
        tmp_path, profile=[PART3_STEP, "pitch ramp 1.0 2.0 0.0 0.2"], lead=lead,
        rate_hz=rate, use_sim_time=True)])
    processes.append(node)
    test = Node("sim_clock", context=context)
    executor.add_node(test)
    clock_pub = test.create_publisher(Clock, interfaces.CLOCK, interfaces.CLOCK_QOS)
    received = []  # (stamp ns, elevation_rate, pitch, sim time when it arrived)
    now = [0]
    test.create_subscription(Reference, interfaces.REFERENCE, lambda m: received.append(
        (interfaces.stamp_to_nanoseconds(m.header.stamp), m.elevation_rate, m.pitch, now[0])),
        interfaces.CONTROL_QOS)
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() >= 1
                      and test.count_publishers(interfaces.REFERENCE) >= 1, 15.0), node.output()

    lead_ns, step_ns = int(lead * NS), NS // 10
    for k in range(0, 101):  # sim time 0 .. 10 s in steps of 0.1 s
        now[0] = k * step_ns
        msg = Clock()
        msg.clock = interfaces.stamp_from_nanoseconds(now[0])
        clock_pub.publish(msg)
        # The node keeps `lead` ahead of the clock: wait for the sample at now + lead.
        assert spin_until(executor, lambda: any(r[0] >= now[0] + lead_ns for r in received),
                          5.0), f"at t={now[0] / NS} s got {received[-3:]}\n{node.output()}"

    assert node.poll() is None, node.output()
    # Never more than `lead` ahead of the clock at which it arrived.
    assert all(stamp <= t + lead_ns for stamp, _, _, t in received)
    # The step edge went out when the clock was at 7.0 - lead, not earlier.
    first_7 = min(t for stamp, _, _, t in received if stamp == 7 * NS)
    assert first_7 == 7 * NS - lead_ns
    # Every grid stamp is there, and each holds the profile's value.
    stamps = {r[0] for r in received}
    assert {k * step_ns for k in range(0, 106)} <= stamps
    profile = parse_profile([PART3_STEP, "pitch ramp 1.0 2.0 0.0 0.2"])
    for stamp, e_dot, pitch, _ in received:
        expected = profile.sample_ns(stamp)
        assert e_dot == expected["elevation_rate"]
        assert pitch == pytest.approx(expected["pitch"])
    # What a controller sees at each 500 Hz sample: 0.5 exactly on [7, 9).
    e_dots = [(stamp, e) for stamp, e, _, _ in received]
    for t, value in [(6.998, 0.0), (7.0, 0.5), (8.0, 0.5), (8.998, 0.5), (9.0, 0.0),
                     (10.0, 0.0)]:
        assert newest_at(e_dots, round(t * NS)) == value, t


def test_it_waits_for_its_readers_then_sends_each_sample_once_from_sim_time_0(context,
                                                                           executor):
    """min_subscribers readers matched before anything goes out; then every sample from
    t = 0 on, once each, in stamp order (what makes a lockstep bag deterministic)."""
    ref = ScriptedReference(context=context, parameter_overrides=[
        Parameter("profile", value=["pitch step 0.0 inf 0.1", "pitch step 0.3 inf 0.1"]),
        Parameter("lead", value=0.5), Parameter("rate_hz", value=10.0),
        Parameter("min_subscribers", value=2), Parameter("use_sim_time", value=True)])
    executor.add_node(ref)
    reader = Node("reader", context=context)
    executor.add_node(reader)
    first = Collector(reader, Reference, interfaces.REFERENCE, interfaces.REFERENCE_QOS)
    spin_until(executor, lambda: False, 0.5)
    assert len(first) == 0  # one reader of the two it waits for
    second = Collector(reader, Reference, interfaces.REFERENCE, interfaces.REFERENCE_QOS)
    assert spin_until(executor, lambda: len(first) >= 6 and len(second) >= 6, 10.0)
    spin_until(executor, lambda: False, 0.3)
    for got in (first, second):
        stamps = [interfaces.stamp_to_nanoseconds(m.header.stamp) for m in got.messages]
        assert stamps == [k * NS // 10 for k in range(6)]  # 0 .. lead, each once
        assert [m.pitch for m in got.messages] == pytest.approx([0.1, 0.1, 0.1, 0.2, 0.2, 0.2])


@pytest.mark.parametrize("segment, named", [
    ("elevation_rate step 7.0 nine 0.5", "t_end='nine' must be a number"),
    ("elevation_rat step 7.0 9.0 0.5", "field 'elevation_rat'"),
])
def test_a_malformed_profile_is_refused_at_start(tmp_path, processes, segment, named):
    node = procs.start_node("heli_joystick", "reference", params_files=[params_file(
        tmp_path, profile=[PART3_STEP, segment], use_sim_time=True)])
    processes.append(node)
    assert node.popen.wait(timeout=15.0) == 2
    node._reader.join(timeout=2.0)
    assert f"profile[1] {segment!r}" in node.output() and named in node.output()
