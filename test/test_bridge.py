"""The hardware bridge without hardware: counts to radians, saturation, the command
watchdog, the encoder-fault cut-off, 0 V and a closed board on errors and on SIGTERM,
the missing-SDK message, and the bridge flying the emulated rig in real time."""

import importlib.util
import json
import math
import os
import signal
import time

import pytest
import rclpy
from rclpy.parameter import Parameter

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_common.runtime import NodeExit, StopFlag
from heli_hardware.board import BoardConfig, HilBoard, SdkMissing
from heli_hardware.bridge import Bridge
from heli_hardware.emulated import EmulatedHIL, EmulatedHILError, open_emulated_board
from heli_hardware.hardware import HardwareRig, open_board
from heli_msgs.msg import Measurement, Reference, Voltages
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_STATES, load_rig
from heli_plant.plant import SimulatedRig
from heli_plant.rate_filter import FilteredDerivative
from heli_plant.safety import FreshCommands, MotorGuard, Verdict, mechanical_range

from graph import Collector, spin_until

RIG = load_rig()
OFFSET = RIG.params.elevation_limits[0]  # elevation at count 0: at rest on the lower stop
ENCODERS = Encoders.of_rig(RIG, elevation_zero=OFFSET)  # the bridge's by default
RES = ENCODERS.resolution
DT = RIG.params.sample_time
RANGE = mechanical_range(RIG, ENCODERS, 0.15)


class Answerer:
    """A test node answering every measurement with the voltages law(m) gives."""

    def __init__(self, node, law):
        self.law = law
        self.on = True
        #: How the answer is sent: (seq, run_id) of the measurement answered -> those
        #: it carries (a late queue, another graph's controller).
        self.address = lambda seq, run_id: (seq, run_id)
        self.pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
        self.sub = node.create_subscription(Measurement, interfaces.MEASUREMENT, self.answer,
                                            interfaces.CONTROL_QOS)
        self.measurements = []
        self.arrivals = []

    def answer(self, m):
        self.measurements.append(m)
        self.arrivals.append(time.monotonic())
        if not self.on:
            return
        v_s, v_d = self.law(m)
        seq, run_id = self.address(m.seq, m.run_id)
        out = Voltages(seq=seq, v_s=float(v_s), v_d=float(v_d), run_id=run_id)
        out.header.stamp = m.header.stamp
        self.pub.publish(out)


def hover_law(m):
    """A tiny stand-in controller: elevation PD about level with the V_s* feed-forward,
    pitch PD (omega0 = 2.5 rad/s, critically damped)."""
    v_s = RIG.V_s_star - 30.0 * m.elevation - 20.0 * m.elevation_rate
    v_d = -(6.25 / RIG.K1) * m.pitch - (5.0 / RIG.K1) * m.pitch_rate
    return v_s, v_d


def assert_samples_in_order(ms, delivered=0.9):
    """seq rises by one per sample and the stamps by 2 ms per seq; a reader that lags
    in real time may miss a few (its CONTROL_QOS queue keeps the newest 10)."""
    seqs = [m.seq for m in ms]
    assert all(b > a for a, b in zip(seqs, seqs[1:]))
    assert len(seqs) >= delivered * (seqs[-1] - seqs[0] + 1)
    stamps = [interfaces.stamp_to_nanoseconds(m.header.stamp) for m in ms]
    assert all(tb - ta == 2_000_000 * (sb - sa)
               for ta, tb, sa, sb in zip(stamps, stamps[1:], seqs, seqs[1:]))


#: The board watchdog of the bridges here, s: the rig's 0.1 s suits the rig's host, not a
#: loaded test machine (the watchdog tests set their own).
WATCHDOG = 1.0


def emulated_bridge(context, stop=None, **params):
    params.setdefault("board_watchdog", WATCHDOG)
    overrides = [Parameter("board_type", value="emulated")]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return Bridge(context=context, stop=stop, parameter_overrides=overrides)


@pytest.fixture
def bridges():
    """Bridges built in a test; each is closed (0 V, board closed) and destroyed after."""
    made = []
    yield made
    for b in made:
        b.close()
        b.destroy_node()


# -- plain code: conversion, filter, guard, board layer -----------------------------------

def test_counts_become_radians_with_the_signs_and_the_elevation_offset():
    assert ENCODERS.counts_per_rev == (4096, 4096, 8192)
    # A quarter turn of pitch, the elevation encoder at its zero (rig on the lower stop),
    # a quarter turn of travel on the 8192-count encoder.
    assert ENCODERS.angles((1024, 0, 2048)) == pytest.approx((math.pi / 2, OFFSET, math.pi / 2))
    assert ENCODERS.angles((0, -4096 * OFFSET / (2 * math.pi), 0))[1] == pytest.approx(0.0)
    flipped = Encoders.of_rig(RIG, signs=(-1, 1, -1), elevation_zero=OFFSET)
    assert flipped.angles((1024, 100, 2048)) == pytest.approx(
        (-math.pi / 2, OFFSET + 100 * 2 * math.pi / 4096, -math.pi / 2))
    angles = (0.123, 0.2, -3.0)
    back = flipped.angles(flipped.counts(angles))
    assert all(abs(a - b) <= r / 2 + 1e-12 for a, b, r in zip(angles, back, RES))
    with pytest.raises(ValueError, match="encoder_signs"):
        Encoders.of_rig(RIG, signs=(1, 0, 1))


def test_the_emulated_board_counts_the_true_angles_that_the_bridge_scale_reads_back():
    config = BoardConfig(board_type="emulated", identifier="counts", rate_hz=1 / DT)
    # Wiring with two encoders counting backwards, and the bridge told so.
    scale = Encoders.of_rig(RIG, signs=(-1, 1, -1), elevation_zero=OFFSET)
    board = open_emulated_board(config, RIG, encoders=scale, realtime=False)
    wrong = ENCODERS
    try:
        board.start()
        first = board.read_counts()
        assert first == (0, 0, 0)  # zeroed at rest on the lower stop
        assert scale.angles(first) == pytest.approx((0.0, OFFSET, 0.0))
        board.write(4.5, 3.0)  # climb, pitch and travel
        worst = 0.0
        for _ in range(600):
            counts = board.read_counts()
            truth = board.card.state
            measured = scale.angles(counts)
            worst = max(worst, *(abs(m - truth[i]) / r for m, i, r
                                 in zip(measured, ANGLE_STATES, RES)))
        assert worst <= 0.5 + 1e-9  # within half a count on every encoder
        assert abs(truth[0]) > 0.1 and abs(truth[4]) > 0.01  # it did move
        mirrored = wrong.angles(counts)
        assert mirrored[0] == pytest.approx(-measured[0])
    finally:
        board.shutdown()


def test_rates_come_from_the_same_filtered_derivative_as_the_simulator():
    sim = SimulatedRig(RIG, (0.05, 0.0, -0.2, 0.0, 0.0, 0.0))
    f = FilteredDerivative(RIG.params.rate_filter_bandwidth, DT, sim.sample().angles)
    for k in range(1000):
        sim.step(8.0 + math.sin(k / 50), 0.3)
        s = sim.sample()
        assert f.update(s.angles) == s.rates
    # On a ramp the Tustin filter settles on the exact slope.
    ramp = FilteredDerivative(50.0, DT, (0.0,))
    for k in range(1, 2000):
        rate = ramp.update((0.7 * k * DT,))[0]
    assert rate == pytest.approx(0.7, rel=1e-9)


def test_each_motor_is_saturated_at_5_volts_and_nan_never_becomes_a_command():
    g = MotorGuard(5.0, 0.1, RANGE)
    assert g.output(0.0) == (0.0, 0.0)  # nothing commanded yet: 0 V
    assert g.command(12.0, 2.0, now=0.0)
    assert g.output(0.01) == (5.0, 5.0)  # V_f = 7 and V_b = 5, each clipped to 5
    assert g.command(1.0, 30.0, now=0.02)
    assert g.output(0.03) == (5.0, -5.0)
    assert g.command(6.0, 1.0, now=0.04)
    assert g.output(0.05) == (3.5, 2.5)
    assert not g.command(float("nan"), 0.0, now=0.06)
    assert not g.command(1.0, float("inf"), now=0.06)
    assert g.output(0.07) == (3.5, 2.5)  # the last good one held
    assert g.refused == 2


def test_the_watchdog_cuts_both_motors_after_command_timeout_and_follows_again():
    g = MotorGuard(5.0, 0.1, RANGE)
    g.command(8.0, 0.0, now=1.0)
    assert g.output(1.09) == (4.0, 4.0)
    assert g.output(1.11) == (0.0, 0.0) and g.state(1.11) == g.TIMED_OUT
    g.command(7.0, 1.0, now=1.2)
    assert g.output(1.21) == (4.0, 3.0) and g.state(1.21) == g.FOLLOWING


def test_a_stream_of_nan_commands_does_not_hold_the_motors_on():
    g = MotorGuard(5.0, 0.1, RANGE)
    g.command(8.0, 2.0, now=0.0)
    for k in range(1, 100):
        assert not g.command(math.nan, 0.0, now=k * DT)  # refused, the timeout not reset
        assert g.output(k * DT) == ((5.0, 3.0) if k * DT <= 0.1 else (0.0, 0.0)), k
    assert g.refused == 99 and g.state(100 * DT) == g.TIMED_OUT


def test_a_plant_takes_only_its_runs_commands_answering_its_recent_samples():
    fresh = FreshCommands(run_id=7, dt=DT, command_timeout=0.1)
    assert fresh.window == 50  # 0.1 s of samples at 500 Hz
    assert fresh.check(7, 0, -1) is Verdict.FUTURE  # nothing published yet
    assert fresh.check(7, 100, 100) is Verdict.TAKEN
    assert fresh.check(8, 100, 100) is Verdict.FOREIGN  # another graph on the domain
    assert fresh.check(0, 100, 100) is Verdict.FOREIGN  # a publisher that knows no run
    assert fresh.check(7, 2**63, 100) is Verdict.FUTURE
    assert fresh.check(7, 99, 100) is Verdict.STALE  # older than the command in force
    assert fresh.check(7, 100, 150) is Verdict.TAKEN  # command_timeout old: still fresh
    assert fresh.check(7, 100, 151) is Verdict.STALE  # older: a late queue
    assert (fresh.foreign, fresh.future, fresh.stale) == (2, 2, 2)
    fresh.set_timeout(0.01)
    assert fresh.window == 5 and fresh.check(7, 145, 151) is Verdict.STALE
    assert fresh.check(7, 146, 151) is Verdict.TAKEN
    assert "another graph on this ROS domain" in fresh.dropped_message(
        Verdict.FOREIGN, 8, 100, 151, 0.01)


def test_an_angle_beyond_the_stops_latches_zero_volts_and_names_the_channel():
    g = MotorGuard(5.0, 0.1, RANGE, channels=(4, 5, 6))
    g.command(8.0, 0.0, now=0.0)
    assert g.check((0.0, OFFSET, 0.0), (0, 0, 0)) is None  # at rest on the stop: fine
    assert g.check((0.0, 0.3, 25.0), (0, 0, 0)) is None  # travel has no stop
    fault = g.check((0.0, 1.2, 0.0), (0, 1216, 0))
    assert fault.name == "elevation" and fault.channel == 5
    assert "elevation (encoder channel 5)" in fault.message and "1216 counts" in fault.message
    assert g.output(0.01) == (0.0, 0.0)
    g.command(8.0, 0.0, now=0.02)
    assert g.check((0.0, 0.1, 0.0), (0, 0, 0)) is None  # back in range: still latched
    assert g.output(0.03) == (0.0, 0.0) and g.state(0.03) == g.FAULT
    g2 = MotorGuard(5.0, 0.1, RANGE)
    assert g2.check((float("nan"), 0.0, 0.0), (0, 0, 0)).name == "pitch"


def test_the_board_layer_never_writes_nan_and_closes_even_when_a_step_fails():
    class StubbornCard(EmulatedHIL):
        def task_stop(self, task):
            raise EmulatedHILError(-99, "task_stop refused")

    config = BoardConfig(board_type="emulated", identifier="stubborn", rate_hz=1 / DT)
    card = StubbornCard(RIG, realtime=False)
    card.open("emulated", "stubborn")
    board = HilBoard(card, config, clocks=type("C", (), {"HARDWARE_CLOCK_0": 0}),
                     errors=(EmulatedHILError,))
    board.start()
    board.read_counts()
    assert board.write(3.0, 2.0) == (3.0, 2.0)
    assert board.write(float("nan"), 2.0) == (0.0, 0.0)
    assert card.nonfinite_writes == 0 and card.last_analog == [0.0, 0.0]
    board.write(3.0, 2.0)
    problems = board.shutdown()
    assert problems == ["stop the encoder task: task_stop refused (HIL error -99)"]
    assert card.closed and card.last_analog == [0.0, 0.0]
    assert board.write(4.0, 4.0) == (0.0, 0.0) and card.last_analog == [0.0, 0.0]
    again = EmulatedHIL(RIG, realtime=False)
    again.open("emulated", "stubborn")  # a closed board opens again
    again.close()


class FakeClocks:
    """The node's clock (ns) and the monotonic clock (s), moved by hand."""

    def __init__(self):
        self.ns, self.s = 5_000_000_000, 0.0


def hardware_rig(identifier, clocks, **config):
    config = BoardConfig(board_type="emulated", identifier=identifier, rate_hz=1 / DT, **config)
    board = open_emulated_board(config, RIG, encoders=ENCODERS, realtime=False)
    guard = MotorGuard(RIG.params.v_max, 0.1, RANGE, config.encoder_channels)
    board.start()
    return HardwareRig(board, ENCODERS, guard, RIG.params.rate_filter_bandwidth,
                       clock_ns=lambda: clocks.ns, monotonic=lambda: clocks.s)


def test_a_sample_is_read_as_angles_and_rates_and_answered_with_the_newest_command():
    clocks = FakeClocks()
    rig = hardware_rig("sample", clocks)
    board, guard = rig.board, rig.guard
    try:
        first = rig.sample()
        assert (first.seq, first.stamp_ns) == (0, clocks.ns)
        assert first.angles == pytest.approx((0.0, OFFSET, 0.0)) and first.rates == (0, 0, 0)
        assert (first.v_f, first.v_b) == (0.0, 0.0) and first.state == guard.WAITING
        guard.command(8.0, 0.0, now=0.0)
        guard.command(7.0, 1.0, now=0.001)  # two commands before the next sample...
        clocks.ns += 123_456  # ...and a late read: its stamp stays on the board's clock
        second = rig.sample()
        assert (second.seq, second.stamp_ns) == (1, 5_000_000_000 + 2_000_000)
        assert board.last_written == (4.0, 3.0)  # the newest command wins
        assert (second.previous_state, second.state) == (guard.WAITING, guard.FOLLOWING)
        assert (second.v_f, second.v_b) == (0.0, 0.0)  # what was held over the sample before
        rates = FilteredDerivative(RIG.params.rate_filter_bandwidth, DT, first.angles)
        assert rates.update(second.angles) == second.rates
        samples = [rig.sample() for _ in range(200)]
        assert all((s.v_f, s.v_b) == board.card.held(s.seq) for s in samples)
        assert all(s.state == guard.FOLLOWING for s in samples) and rig.seq == 202
        assert samples[-1].angles[0] > 0.01  # V_f > V_b: the head pitched up
    finally:
        board.shutdown()


def test_the_sample_loop_cuts_the_motors_on_a_timeout_and_latches_an_encoder_fault():
    clocks = FakeClocks()
    rig = hardware_rig("cut", clocks, encoder_channels=(3, 5, 6))
    board, guard = rig.board, rig.guard
    try:
        guard.command(8.0, 0.0, now=0.0)
        assert rig.sample().state == guard.FOLLOWING and board.last_written == (4.0, 4.0)
        clocks.s = 0.2  # no command for 0.2 s
        s = rig.sample()
        assert (s.previous_state, s.state) == (guard.FOLLOWING, guard.TIMED_OUT)
        assert board.last_written == (0.0, 0.0)
        guard.command(8.0, 0.0, now=0.2)
        rig.sample()
        board.card.inject_count_jump(5, 1500)  # the elevation disk slips by 2.3 rad
        s = rig.sample()
        assert s.fault.name == "elevation" and s.fault.channel == 5 and s.state == guard.FAULT
        assert board.last_written == (0.0, 0.0)
        later = rig.sample()
        assert later.fault is None and later.state == later.previous_state == guard.FAULT
    finally:
        board.shutdown()


def test_a_software_timed_board_stamps_each_sample_when_it_was_read():
    clocks = FakeClocks()
    rig = hardware_rig("software", clocks, clock="software")
    try:
        assert not rig.board.hardware_timed
        stamps = []
        for _ in range(3):
            clocks.ns += 2_345_678
            stamps.append(rig.sample().stamp_ns)
        assert stamps == [5_000_000_000 + k * 2_345_678 for k in (1, 2, 3)]
    finally:
        rig.board.shutdown()


def test_the_board_the_parameters_name_is_refused_with_what_would_be_right():
    config = BoardConfig(board_type="emulated", identifier="refused", rate_hz=1 / DT)
    with pytest.raises(ValueError, match=r"emulated.initial_state=\[0.1\] must be six"):
        open_board(config, RIG, ENCODERS, initial_state=[0.1])
    q8 = BoardConfig(board_type="q8_usb", clock="HARDWARE CLOCK 0", rate_hz=1 / DT)
    with pytest.raises(ValueError, match="must be a quanser.hardware.Clock name"):
        open_board(q8, RIG, ENCODERS)
    if importlib.util.find_spec("quanser") is None:
        with pytest.raises(SdkMissing, match="not on PyPI"):
            open_board(BoardConfig(board_type="q8_usb", rate_hz=1 / DT), RIG, ENCODERS)


# -- the node, in process -------------------------------------------------------------------

def test_measurements_count_from_zero_at_the_sample_rate_with_the_voltages_written(
        context, executor, bridges):
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (9.0, 3.0))  # V_f = 6 -> 5 V, V_b = 3 V
    started = node.get_clock().now().nanoseconds
    bridge = emulated_bridge(context)
    bridges.append(bridge)
    card = bridge.board.card
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 400, timeout=15)
    now = node.get_clock().now().nanoseconds
    ms = answer.measurements
    first = ms[0]  # the samples before the tester matched are gone (volatile QoS)
    # seq counts from 0 at the start of the board's task, on this clock: stamp = t_0 +
    # seq * dt, t_0 between the bridge's making and the samples' arrival.
    t0 = interfaces.stamp_to_nanoseconds(first.header.stamp) - first.seq * 2_000_000
    assert started <= t0 <= now
    assert first.seq < 250 and (first.v_f, first.v_b) == (0.0, 0.0)
    assert (first.pitch, first.elevation, first.travel) == pytest.approx((0.0, OFFSET, 0.0))
    assert_samples_in_order(ms)
    # v_f, v_b of measurement k: what the board's outputs held over [t_(k-1), t_k].
    assert all((m.v_f, m.v_b) == card.held(m.seq) for m in ms)
    flying = [m for m in ms if m.v_f != 0.0]
    assert flying and all((m.v_f, m.v_b) == (5.0, 3.0) for m in flying[5:])
    assert card.last_analog == [5.0, 3.0] and card.max_abs_written == 5.0
    # In real time: the samples arrive no faster than the board's clock delivers them.
    wall = answer.arrivals[-1] - answer.arrivals[0]
    assert wall >= 0.9 * (ms[-1].seq - ms[0].seq) * DT
    n = len(card.events)
    bridge.close()
    # One measurement per sample of the board's task, seq 0 the first.
    assert card.events[n:] == ["task_stop", "task_delete", "close"]
    assert bridge.hardware.seq == card.samples_read


def test_without_voltages_for_command_timeout_both_motors_go_to_zero(context, executor, bridges):
    bridge = emulated_bridge(context, command_timeout=0.05)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    answer.on = False
    assert spin_until(executor, lambda: card.last_analog == [0.0, 0.0], timeout=2)
    # The samples say so too: after the last one flown at 4 V, 0 V applied. (Samples
    # still queued when the answers stopped can show the 0 V from before the first
    # command: only a 0 V after a powered sample is the cut.)
    def cut_seen() -> bool:
        v = [m.v_f for m in answer.measurements]
        powered = [i for i, v_f in enumerate(v) if v_f > 0.0]
        return bool(powered) and any(v_f == 0.0 for v_f in v[powered[-1]:])
    assert spin_until(executor, cut_seen, timeout=2)
    answer.on = True
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=2)


def test_only_fresh_commands_of_its_own_run_reach_the_board(context, executor, bridges):
    """A late queue (commands answering samples older than command_timeout) does not
    hold the motors on, and a second graph's controller (another run id) never drives
    them; each kind is counted."""
    bridge = emulated_bridge(context, command_timeout=0.05)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    # Every answer from now on 0.2 s late: stale, so the command timeout cuts the motors.
    answer.address = lambda seq, run_id: (max(0, seq - 100), run_id)
    assert spin_until(executor, lambda: card.last_analog == [0.0, 0.0], timeout=2)
    n = len(answer.measurements)
    assert spin_until(executor, lambda: len(answer.measurements) > n + 100, timeout=5)
    assert card.last_analog == [0.0, 0.0] and bridge.fresh.stale > 50
    # Another run's answers, fresh as they come: never taken.
    answer.address = lambda seq, run_id: (seq, run_id ^ 1)
    n = len(answer.measurements)
    assert spin_until(executor, lambda: len(answer.measurements) > n + 100, timeout=5)
    assert card.last_analog == [0.0, 0.0] and bridge.fresh.foreign > 50
    assert all(m.v_f == 0.0 for m in answer.measurements[-50:])
    answer.address = lambda seq, run_id: (seq, run_id)  # its own, fresh: flies again
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=2)


def test_nan_voltages_never_reach_the_board(context, executor, bridges):
    bridge = emulated_bridge(context)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (float("nan"), 0.0) if m.seq % 2 else (7.0, float("inf")))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 200, timeout=10)
    assert bridge.guard.refused > 100
    assert card.nonfinite_writes == 0 and card.max_abs_written == 0.0


def test_an_encoder_that_jumps_beyond_the_stops_cuts_the_motors_for_good(
        context, executor, bridges):
    bridge = emulated_bridge(context, encoder_channels=[3, 5, 6])
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    card.inject_count_jump(5, 1500)  # the elevation disk slips by 2.3 rad
    assert spin_until(executor, lambda: card.last_analog == [0.0, 0.0], timeout=2)
    fault = bridge.guard.fault
    assert fault.name == "elevation" and fault.channel == 5
    n = len(answer.measurements)
    assert spin_until(executor, lambda: len(answer.measurements) > n + 100, timeout=5)
    assert card.last_analog == [0.0, 0.0]  # still answered with 4 V each: latched at 0 V
    assert all(m.v_f == 0.0 for m in answer.measurements[-50:])


def test_a_failing_board_stops_the_node_with_zero_volts_and_is_closed(
        context, executor, bridges):
    stop = StopFlag()
    bridge = emulated_bridge(context, stop=stop)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    card.inject_read_error(after=20)
    assert spin_until(executor, lambda: stop.exit is not None, timeout=5)
    assert stop.exit.status == 1 and "loss of communication" in stop.exit.message
    assert card.last_analog == [0.0, 0.0]
    bridge.close()  # what the runtime does next
    assert card.closed and card.events[-3:] == ["task_stop", "task_delete", "close"]
    again = EmulatedHIL(RIG, realtime=False)
    again.open("emulated", "0")  # not left open
    again.close()


def test_an_encoder_task_stopped_under_the_loop_leaves_0_V_and_ends_the_node_named(
        context, executor, bridges):
    """The task stops while the motors run at 4 V (not by close()): the loop does not
    end silently holding the last command, it writes 0 V and the node ends with
    status 1 saying why."""
    stop = StopFlag()
    bridge = emulated_bridge(context, stop=stop)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    card.task_stop("emulated-encoder-task")
    assert spin_until(executor, lambda: stop.exit is not None, timeout=5)
    assert stop.exit.status == 1 and "encoder task stopped" in stop.exit.message
    assert "motors at 0 V" in stop.exit.message
    assert card.last_analog == [0.0, 0.0]
    bridge.close()
    assert card.closed


def test_the_board_watchdog_puts_running_motors_at_0_V_when_the_bridge_stalls(
        context, executor, bridges):
    """The motors at 4 V each, the bridge's I/O stalls (as a killed or frozen process):
    the board's own watchdog, not the bridge, puts them at 0 V within its timeout; the
    bridge then ends with status 1 naming the watchdog."""
    stop = StopFlag()
    bridge = emulated_bridge(context, stop=stop, board_watchdog=0.05)
    bridges.append(bridge)
    card = bridge.board.card
    node = rclpy.create_node("tester", context=context)
    Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: card.last_analog == [4.0, 4.0], timeout=10)
    card.inject_stall(0.3)  # within the task's buffer: only the watchdog can tell
    assert spin_until(executor, card.watchdog_is_expired, timeout=2)
    assert card.last_analog == [0.0, 0.0]  # the board's doing: the bridge is stalled
    assert bridge.board.last_written == (4.0, 4.0)  # what the bridge last wrote
    assert spin_until(executor, lambda: stop.exit is not None, timeout=5)
    assert stop.exit.status == 1 and "watchdog expired" in stop.exit.message
    bridge.close()
    assert card.closed and card.last_analog == [0.0, 0.0]


def test_the_board_watchdog_is_on_by_default_and_off_only_when_the_rig_file_says_so(
        context, tmp_path):
    bridge = Bridge(context=context, parameter_overrides=[
        Parameter("board_type", value="emulated")])
    try:
        assert bridge.config.watchdog_timeout == 0.1  # the rig's
    finally:
        bridge.close()
        bridge.destroy_node()
    with pytest.raises(NodeExit, match="board_watchdog=0 turns the q8_usb board's own "
                                       "watchdog off") as err:
        Bridge(context=context, parameter_overrides=[Parameter("board_watchdog", value=0.0)])
    assert err.value.status == 2 and "hardware: board_watchdog_off: true" in str(err.value)
    # Said by the rig file: taken (here it then stops on the missing SDK, or opens the board).
    from heli_plant.model import default_rig_file
    rig_file = tmp_path / "no_watchdog.yaml"
    rig_file.write_text(default_rig_file().read_text()
                        + "hardware:\n  board_watchdog_off: true\n")
    with pytest.raises(NodeExit) as err:
        Bridge(context=context, parameter_overrides=[
            Parameter("board_watchdog", value=0.0), Parameter("rig_file", value=str(rig_file)),
            Parameter("board_identifier", value="no-such-board")])
    assert "board_watchdog" not in str(err.value)


def test_a_board_that_does_not_start_is_closed_and_the_node_refused(context):
    class NoTask(EmulatedHIL):
        def task_start(self, task, clock, frequency, num_samples):
            raise EmulatedHILError(-42, "clock not available")

    card = NoTask(RIG)
    card.open("emulated", "notask")
    board = HilBoard(card, BoardConfig(board_type="emulated", identifier="notask",
                                       rate_hz=1 / DT),
                     clocks=type("C", (), {"HARDWARE_CLOCK_0": 0}), errors=(EmulatedHILError,))
    with pytest.raises(NodeExit, match="clock not available") as err:
        Bridge(context=context, board=board)
    assert err.value.status == 1
    assert card.closed and card.last_analog == [0.0, 0.0]


# -- real processes ---------------------------------------------------------------------------

def test_sigterm_leaves_zero_volts_and_a_closed_board(context, executor, processes, tmp_path):
    record = tmp_path / "board.json"
    bridge = procs.start_node("heli_hardware", "bridge", params={
        "board_type": "emulated", "board_watchdog": WATCHDOG, "emulated.record": str(record)})
    processes.append(bridge)
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(node)
    assert spin_until(executor, lambda: any(m.v_f == 4.0 for m in answer.measurements),
                      timeout=20), bridge.output()
    os.kill(bridge.pid, signal.SIGTERM)
    assert bridge.popen.wait(timeout=10) == 0, bridge.output()
    data = json.loads(record.read_text())
    assert data["max_abs_written"] == 4.0  # the motors really ran...
    assert data["last_analog"] == [0.0, 0.0]  # ...and were left at 0 V
    assert data["closed"] and data["events"][-3:] == ["task_stop", "task_delete", "close"]
    assert "motors at 0 V, board closed" in bridge.output()


def test_an_error_in_a_real_process_leaves_zero_volts_a_closed_board_and_status_1(
        processes, tmp_path):
    # A board watchdog shorter than the sample period expires at once: the read fails,
    # as it would on a rig whose bridge stalled.
    record = tmp_path / "board.json"
    bridge = procs.start_node("heli_hardware", "bridge", params={
        "board_type": "emulated", "board_watchdog": 0.001, "emulated.record": str(record)})
    processes.append(bridge)
    assert bridge.popen.wait(timeout=20) == 1, bridge.output()
    bridge._reader.join(timeout=2)
    assert "watchdog expired" in bridge.output() and "Traceback" not in bridge.output()
    # The expired board holds 0 V and refuses writes: shutdown leaves it so, no error.
    assert "held there by the board's expired watchdog), board closed" in bridge.output(), \
        bridge.output()
    assert "board shutdown" not in bridge.output()
    data = json.loads(record.read_text())
    assert data["closed"] and data["last_analog"] == [0.0, 0.0]
    assert "watchdog expired" in data["events"] and data["events"][-1] == "close"


@pytest.mark.skipif(importlib.util.find_spec("quanser") is not None,
                    reason="Quanser's SDK is installed here")
def test_without_the_sdk_the_bridge_says_what_to_install_and_exits_2(processes):
    bridge = procs.start_node("heli_hardware", "bridge", params={"board_type": "q8_usb"})
    processes.append(bridge)
    assert bridge.popen.wait(timeout=20) == 2
    bridge._reader.join(timeout=2)
    out = bridge.output()
    assert "Quanser HIL SDK" in out and "quanser.hardware" in out and "not on PyPI" in out
    assert "heli run heli_plant sim" in out and "ros2 run heli_plant sim" in out
    assert "Traceback" not in out
    assert len([line for line in out.splitlines() if line.strip()]) == 1  # one message


def fly(executor, answer, seconds):
    """Spin for this long (wall clock) while the loop runs."""
    end = time.monotonic() + seconds
    spin_until(executor, lambda: time.monotonic() > end, timeout=seconds + 1)
    return answer.measurements


def test_bridge_and_emulated_board_and_a_controller_fly_a_realtime_loop(
        context, executor, processes, tmp_path):
    record = tmp_path / "board.json"
    bridge = procs.start_node("heli_hardware", "bridge", params={
        "board_type": "emulated", "board_watchdog": WATCHDOG, "emulated.record": str(record)})
    processes.append(bridge)
    node = rclpy.create_node("controller_stand_in", context=context)
    answer = Answerer(node, hover_law)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 0, timeout=20), bridge.output()
    ms = fly(executor, answer, 6.0)
    assert ms[0].elevation == pytest.approx(OFFSET)  # from rest on the lower stop
    last = ms[-200:]
    # Lifted off the stop to level, head level, in a real-time loop across processes.
    assert all(abs(m.elevation) < 0.1 for m in last), [m.elevation for m in last[::50]]
    assert all(abs(m.pitch) < 0.05 for m in ms)
    # Nothing lost on the board's clock: 2 ms of stamp per seq (how fast the loop ran
    # is a figure of heli_bench.bridge, not a claim of a test).
    assert_samples_in_order(ms)
    assert max(abs(m.v_f) for m in ms) == 5.0  # the climb saturated the front motor
    processes.remove(bridge)
    assert procs.stop([bridge])["bridge"] == 0  # kept up with its task: no overflow
    assert json.loads(record.read_text())["last_analog"] == [0.0, 0.0]


def test_the_real_controller_flies_the_emulated_rig_through_the_bridge(
        context, executor, processes):
    pytest.importorskip("heli_control", reason="heli_control is not there yet")
    try:  # the controller node, where `ros2 run heli_control controller` finds it
        procs.executable_path("heli_control", "controller")
    except procs.ExecutableNotFound as err:
        pytest.skip(str(err))
    bridge = procs.start_node("heli_hardware", "bridge", params={"board_type": "emulated",
                                                                       "board_watchdog": WATCHDOG})
    controller = procs.start_node("heli_control", "controller", params={
        "mode": "lqr_integral", "Q": [90.0, 25.0, 90.0, 50.0, 40.0], "R": [1.0, 1.0],
        "reference_timeout": 0.0})  # one climb reference, held for 1.5 s
    processes += [bridge, controller]
    node = rclpy.create_node("tester", context=context)
    ms = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
    vs = Collector(node, Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    ref_pub = node.create_publisher(Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(vs) > 100, timeout=25), (
        bridge.output() + "\n" + controller.output())
    climb = Reference(elevation_rate=0.3)
    climb.header.stamp = node.get_clock().now().to_msg()
    ref_pub.publish(climb)
    end = time.monotonic() + 1.5
    spin_until(executor, lambda: time.monotonic() > end, timeout=3)
    hold = Reference()
    hold.header.stamp = node.get_clock().now().to_msg()
    ref_pub.publish(hold)
    end = time.monotonic() + 2.0
    spin_until(executor, lambda: time.monotonic() > end, timeout=3)
    assert bridge.poll() is None and controller.poll() is None
    m = ms.messages
    assert max(x.elevation for x in m) > OFFSET + 0.15  # it climbed off the stop
    assert all(abs(x.pitch) < 0.4 for x in m)
    answered = {v.seq for v in vs.messages}
    since = [x.seq for x in m if x.seq >= min(answered)]  # once the controller is up
    assert len(answered.intersection(since)) > 0.8 * len(since)


def test_the_rig_files_wiring_is_the_bridges_parameters(context, executor, bridges):
    from pathlib import Path

    from heli_bringup.rig import load_rig_file

    path = Path(__file__).resolve().parents[1] / "config" / "rig_q8usb.yaml"
    params = dict(load_rig_file(path).hardware)
    assert params["board_type"] == "q8_usb" and params["board_identifier"] == "0"
    assert params["counts_per_rev"] == [4096, 4096, 8192]
    assert "elevation_offset" not in params  # count 0: the model's lower stop
    assert params["rate_hz"] == 500.0
    assert params["board_watchdog"] == 0.1
    params["board_type"] = "emulated"  # the same settings on the emulated board...
    # ...but the board watchdog: 0.1 s suits the rig's host, not a loaded test machine,
    # where the sample thread can stall for 100 ms (and the watchdog would rightly cut
    # the motors).
    params["board_watchdog"] = 1.0
    bridge = emulated_bridge(context, **params)
    bridges.append(bridge)
    assert bridge.board.hardware_timed and bridge.config.watchdog_timeout == 1.0
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (7.0, 0.0))
    executor.add_node(bridge)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 100, timeout=10)
    assert bridge.board.card.last_analog == [3.5, 3.5]


def test_a_board_watchdog_expiring_during_a_slow_shutdown_is_no_shutdown_error(
        context, bridges):
    """The watchdog expires after the last sample read it (the sample loop already
    stopped, shutdown slow): shutdown asks the board, leaves its 0 V as they are and
    closes it, instead of failing on a refused 0 V write."""
    bridge = emulated_bridge(context, board_watchdog=0.05)
    bridges.append(bridge)
    bridge._halt.set()  # the sample loop stops: nobody reloads the watchdog now
    bridge._thread.join(timeout=2.0)
    time.sleep(0.15)
    card = bridge.board.card
    assert card.watchdog_is_expired() and not bridge.board.watchdog_expired
    bridge.close()  # raised "board shutdown: write 0 V: watchdog expired" before
    assert card.closed and card.last_analog == [0.0, 0.0]
    assert "watchdog expired" in card.events and "close" == card.events[-1]


# -- discovery ---------------------------------------------------------------------------------

class _Said:
    def __init__(self, bridge_like: bool):
        self.WARN_WIDE_DISCOVERY = bridge_like
        self.lines: list[tuple[str, str]] = []

    def get_logger(self):
        said = self

        class Log:
            def info(self, text):
                said.lines.append(("info", text))

            def warn(self, text):
                said.lines.append(("warn", text))
        return Log()


class _Domain:
    def get_domain_id(self):
        return 42


@pytest.mark.parametrize("reach, peers, warns", [
    ("LOCALHOST", "", False), ("OFF", "", False), ("SUBNET", "", True),
    ("", "", True),  # unset: the middleware's default reaches the subnet
    ("LOCALHOST", "192.168.1.7", True)])
def test_a_node_says_its_domain_and_range_and_the_bridge_warns_beyond_localhost(
        reach, peers, warns):
    from heli_common.runtime import say_where
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": reach, "ROS_STATIC_PEERS": peers}
    other, bridge = _Said(False), _Said(True)
    say_where(other, _Domain(), env)
    say_where(bridge, _Domain(), env)
    assert other.lines == [("info", f"ROS domain 42, discovery {reach or 'SYSTEM_DEFAULT'}"
                            + (f", static peers {peers}" if peers else ""))]
    [(level, text)] = bridge.lines
    assert (level == "warn") == warns, text
    if warns:
        assert "beyond this machine" in text and "/heli/voltages" in text


def test_a_bridge_started_by_hand_stays_on_localhost_and_says_so(processes):
    """No discovery range in the environment (a plain `ros2 run heli_hardware bridge`):
    the executable itself keeps to this machine, and the node says so with its domain."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    bridge = procs.start_node("heli_hardware", "bridge", params={
        "board_type": "emulated", "board_watchdog": WATCHDOG}, env=env)
    processes.append(bridge)
    said = f"ROS domain {os.environ['ROS_DOMAIN_ID']}, discovery LOCALHOST"
    deadline = time.monotonic() + 20
    while said not in bridge.output():
        assert time.monotonic() < deadline and bridge.poll() is None, bridge.output()
        time.sleep(0.05)
    assert "beyond this machine" not in bridge.output()
