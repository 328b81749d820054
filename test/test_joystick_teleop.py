"""Teleop node: Joy messages in, references (or, in manual mode, voltages) out, through
the rig's dead zone and gain and the dead-man button. In-process, own Context."""

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from heli_common import interfaces
from heli_joystick.teleop import Teleop
from heli_msgs.msg import Measurement, Reference, Voltages
from heli_plant.model import load_rig

from graph import Collector, spin_until

TIMEOUT = 10.0


def joy(axes, buttons):
    m = Joy()
    m.axes = [float(a) for a in axes]
    m.buttons = list(buttons)
    return m


@pytest.fixture
def pilot(context):
    node = Node("pilot", context=context)
    yield node
    node.destroy_node()


def start_teleop(context, executor, pilot, **params):
    teleop = Teleop(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(teleop)
    executor.add_node(pilot)
    joy_pub = pilot.create_publisher(Joy, interfaces.JOY, interfaces.CONTROL_QOS)
    assert spin_until(executor, lambda: teleop.joy_sub.get_publisher_count() >= 1, TIMEOUT)
    return teleop, joy_pub


def send_until(executor, pub, msg, collector, predicate, timeout=TIMEOUT):
    """Publish msg (again every 50 ms: /joy is best effort) until an output satisfies
    predicate; returns that output."""
    found = []
    start = len(collector.messages)

    def seen():
        for m in collector.messages[start:]:
            if predicate(m):
                found.append(m)
                return True
        pub.publish(msg)
        return False

    assert spin_until(executor, seen, timeout, step=0.05), (
        f"no matching output; last: {collector.last}")
    return found[0]


def test_dead_zone_and_gain_shape_the_stick_into_the_reference(context, executor, pilot):
    teleop, joy_pub = start_teleop(context, executor, pilot, enable_button=4)
    refs = Collector(pilot, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    held = [0, 0, 0, 0, 1]
    # Inside the dead zone: nothing, although the stick is off centre.
    r = send_until(executor, joy_pub, joy([0.08, -0.09], held), refs, lambda m: True)
    assert (r.pitch, r.elevation_rate, r.travel_rate, r.elevation) == (0, 0, 0, 0)
    # 0.55 is 0.45 past the dead zone: 0.45 * 10/9 = 0.5 of full scale. Axis 0 (stick
    # left +1 in ROS joy) is inverted for pitch so that stick right is positive pitch.
    r = send_until(executor, joy_pub, joy([0.55, -0.55], held), refs,
                   lambda m: m.pitch != 0.0)
    assert r.pitch == pytest.approx(-0.5 * 0.4, rel=1e-6)
    assert r.travel_rate == pytest.approx(-0.5 * 1.0, rel=1e-6)
    assert r.elevation_rate == pytest.approx(-0.5 * 0.5, rel=1e-6)
    assert r.elevation == pytest.approx(-0.5 * 0.4, rel=1e-6)
    # Full deflection is full scale: the gain keeps the end of the travel at 1.
    r = send_until(executor, joy_pub, joy([-1.0, 1.0], held), refs,
                   lambda m: m.pitch > 0.3)
    assert r.pitch == pytest.approx(0.4) and r.elevation_rate == pytest.approx(0.5)


def test_releasing_the_dead_man_gives_the_neutral_reference(context, executor, pilot):
    teleop, joy_pub = start_teleop(context, executor, pilot, enable_button=1,
                                   **{"pitch.scale": 0.3, "pitch.invert": False,
                                      "elevation_rate.axis": 2})
    refs = Collector(pilot, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    r = send_until(executor, joy_pub, joy([1.0, 0.0, 1.0], [0, 1]), refs,
                   lambda m: m.pitch != 0.0)
    assert r.pitch == pytest.approx(0.3) and r.elevation_rate == pytest.approx(0.5)
    r = send_until(executor, joy_pub, joy([1.0, 0.0, 1.0], [0, 0]), refs,
                   lambda m: m.pitch == 0.0)
    assert (r.pitch, r.elevation_rate, r.travel_rate, r.elevation) == (0, 0, 0, 0)


def test_closing_in_reference_mode_sends_the_neutral_reference(context, executor, pilot):
    teleop, joy_pub = start_teleop(context, executor, pilot, enable_button=-1)
    refs = Collector(pilot, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    send_until(executor, joy_pub, joy([0.5, 0.5], []), refs, lambda m: m.pitch != 0.0)
    n = len(refs.messages)
    teleop.close()  # what the runtime does on SIGINT, SIGTERM or its supervisor's death
    assert spin_until(executor, lambda: len(refs.messages) > n, TIMEOUT)
    r = refs.last
    assert (r.pitch, r.elevation_rate, r.travel_rate, r.elevation) == (0, 0, 0, 0)


def test_the_reference_is_stamped_now(context, executor, pilot):
    teleop, joy_pub = start_teleop(context, executor, pilot, enable_button=-1)
    refs = Collector(pilot, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    before = teleop.get_clock().now().nanoseconds
    r = send_until(executor, joy_pub, joy([0.0, 0.5], []), refs,
                   lambda m: m.elevation_rate != 0.0)
    after = teleop.get_clock().now().nanoseconds
    assert before <= interfaces.stamp_to_nanoseconds(r.header.stamp) <= after


def test_a_bad_mapping_change_is_refused_and_the_running_one_kept(context, executor, pilot):
    teleop, _ = start_teleop(context, executor, pilot)
    result = teleop.set_parameters([Parameter("pitch.axis", value=-3)])[0]
    assert not result.successful and "pitch.axis" in result.reason
    result = teleop.set_parameters([Parameter("dead_zone_gain", value=0.0)])[0]
    assert not result.successful
    assert teleop.reference_mapping.fields["pitch"].axis == 0
    assert teleop.set_parameters([Parameter("pitch.scale", value=0.2)])[0].successful
    assert teleop.reference_mapping.fields["pitch"].scale == 0.2


def test_manual_mode_answers_each_measurement_with_open_loop_voltages(context, executor, pilot):
    rig = load_rig()
    teleop, joy_pub = start_teleop(context, executor, pilot, mode="manual", enable_button=0)
    volts = Collector(pilot, Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    meas_pub = pilot.create_publisher(Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
    assert spin_until(executor, lambda: teleop.measurement_sub.get_publisher_count() >= 1,
                      TIMEOUT)

    seq = [0]

    def answer_to(axes, buttons):
        """Publish Joy until teleop holds it, then measurement k; the answer to k."""
        stick = joy(axes, buttons)
        assert spin_until(executor, lambda: (joy_pub.publish(stick) or
                                             list(teleop.stick.buttons) == list(buttons)
                                             and list(teleop.stick.axes) == pytest.approx(axes)),
                          TIMEOUT, step=0.05)
        seq[0] += 1
        m = Measurement()
        m.seq = seq[0]
        m.header.stamp = interfaces.stamp_from_seconds(seq[0] * 0.002)
        meas_pub.publish(m)
        assert spin_until(executor, lambda: any(v.seq == seq[0] for v in volts.messages),
                          TIMEOUT)
        v = [v for v in volts.messages if v.seq == seq[0]][0]
        assert v.header.stamp == m.header.stamp
        return v

    # Centred stick, dead-man held: the voltage that holds the nominal rig level.
    v = answer_to([0.0, 0.0], [1])
    assert v.v_s == pytest.approx(rig.V_s_star) and v.v_d == 0.0
    # y forward to V_s (+3 V at full deflection), x right (-1 in ROS joy) to +V_d (1 V).
    v = answer_to([-0.55, 1.0], [1])
    assert v.v_s == pytest.approx(rig.V_s_star + 3.0, rel=1e-6)
    assert v.v_d == pytest.approx(0.5, rel=1e-6)
    # Dead-man released: both motors at 0 V.
    v = answer_to([-0.55, 1.0], [0])
    assert (v.v_s, v.v_d) == (0.0, 0.0)


def test_manual_mode_gives_0_v_before_any_joystick_speaks(context, executor, pilot):
    teleop = Teleop(context=context, parameter_overrides=[Parameter("mode", value="manual")])
    executor.add_node(teleop)
    executor.add_node(pilot)
    volts = Collector(pilot, Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    meas_pub = pilot.create_publisher(Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
    assert spin_until(executor, lambda: teleop.measurement_sub.get_publisher_count() >= 1,
                      TIMEOUT)
    m = Measurement()
    m.seq = 0
    meas_pub.publish(m)
    assert spin_until(executor, lambda: len(volts) >= 1, TIMEOUT)
    assert (volts.last.seq, volts.last.v_s, volts.last.v_d) == (0, 0.0, 0.0)


def test_a_silent_joystick_gives_the_neutral_reference_after_joy_timeout(
        context, executor, pilot):
    """joy_timeout 0.1 s (the default is 0.5): the neutral reference is stamped 0.1 s
    after the last reference from the stick, plus at most the 50 ms watchdog period and
    a margin; an ignored parameter would be 0.5 s late."""
    timeout = 0.1
    teleop, joy_pub = start_teleop(context, executor, pilot, enable_button=-1,
                                   joy_timeout=timeout)
    refs = Collector(pilot, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    send_until(executor, joy_pub, joy([1.0, 1.0], []), refs, lambda m: m.elevation_rate > 0.4)
    # No more /joy: neutral.
    assert spin_until(executor, lambda: refs.last.elevation_rate == 0.0, 2.0)
    assert (refs.last.pitch, refs.last.travel_rate, refs.last.elevation) == (0, 0, 0)
    flown = [r for r in refs.messages if r.elevation_rate > 0.4]
    neutral = refs.last
    # Each /joy answered with a reference stamped on arrival: the last one stamps the
    # last /joy; the neutral one is stamped when the watchdog saw the silence.
    late = (interfaces.stamp_to_nanoseconds(neutral.header.stamp)
            - interfaces.stamp_to_nanoseconds(flown[-1].header.stamp)) * 1e-9
    assert timeout <= late <= timeout + 0.05 + 0.15, late
