"""Every field of every message a loop node takes, fuzzed (hypothesis): the controller
(measurements, estimates, references), the observer (measurements), the simulator and
the bridge on the emulated board (voltages). No exception escapes a callback, every
output is finite and within the motor limits, and once good samples resume the node is
back to nominal within a bounded number of samples, without a restart (docs/safety.md).

The callbacks are called directly, as the executor would, with the publishers replaced
by lists: what is tested is the node's handling of a message, not the transport.
"""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter

from heli_common import interfaces
from heli_control.controller_node import Controller
from heli_control.safety import HOLD_SAMPLES
from heli_estimator.estimator_node import Estimator
from heli_hardware.bridge import Bridge
from heli_msgs.msg import Measurement, Reference, State, Voltages
from heli_plant.model import load_rig
from heli_plant.simulator import Simulator

from graph import spin_until
from observer_lab import PART4_Q, as_pairs, lqr_integral_poles

RIG = load_rig()
V_MAX = RIG.params.v_max
DT = RIG.params.sample_time
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])

FLOAT = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e9, -1e9,
                                   1e-300, 1e300, 5.0, -5.0]),
                  st.floats(allow_nan=True, allow_infinity=True))
UINT64 = st.one_of(st.integers(0, 30), st.sampled_from([2**63, 2**64 - 1]),
                   st.integers(0, 2**64 - 1))
#: Run ids: the nodes' own (7) often, any other too.
UINT32 = st.one_of(st.just(7), st.sampled_from([0, 1, 2**32 - 1]), st.integers(0, 2**32 - 1))
#: Seqs: near the run's, and any.
SEC = st.integers(-2**31, 2**31 - 1)
NANOSEC = st.integers(0, 2**32 - 1)


@st.composite
def headers(draw, msg):
    msg.header.stamp.sec = draw(SEC)
    msg.header.stamp.nanosec = draw(NANOSEC)
    msg.header.frame_id = draw(st.text(max_size=8))
    return msg


@st.composite
def measurements(draw):
    m = draw(headers(Measurement()))
    m.seq = draw(UINT64)
    for f in ("pitch", "elevation", "travel", "pitch_rate", "elevation_rate", "travel_rate",
              "v_f", "v_b"):
        setattr(m, f, draw(FLOAT))
    m.run_id = draw(UINT32)
    return m


@st.composite
def states(draw):
    s = draw(headers(State()))
    s.seq = draw(UINT64)
    for f in ("pitch", "pitch_rate", "elevation", "elevation_rate", "travel", "travel_rate"):
        setattr(s, f, draw(FLOAT))
    s.run_id = draw(UINT32)
    return s


@st.composite
def references(draw):
    r = draw(headers(Reference()))
    for f in ("pitch", "elevation_rate", "travel_rate", "elevation"):
        setattr(r, f, draw(FLOAT))
    r.run_id = draw(UINT32)
    return r


@st.composite
def voltages(draw):
    v = draw(headers(Voltages()))
    v.seq = draw(UINT64)
    v.v_s, v.v_d = draw(FLOAT), draw(FLOAT)
    v.run_id = draw(UINT32)
    v.controller = draw(st.one_of(st.just(""), st.just("/controller"), st.text(max_size=40)))
    return v


class Kept:
    """A publisher that keeps (copies of) what it is given, with one reader (the
    simulator publishes its truth only while someone reads it)."""

    def __init__(self, fields):
        self.fields = fields
        self.messages: list[tuple] = []

    def publish(self, msg):
        self.messages.append(tuple(getattr(msg, f) for f in self.fields))

    def get_subscription_count(self) -> int:
        return 1


def within_motor_limits(v_s: float, v_d: float) -> bool:
    return (math.isfinite(v_s) and math.isfinite(v_d)
            and abs(0.5 * (v_s + v_d)) <= V_MAX + 1e-12 and abs(0.5 * (v_s - v_d)) <= V_MAX + 1e-12)


def good_measurement(seq: int, run_id: int) -> Measurement:
    m = Measurement(seq=seq, run_id=run_id, pitch=0.02, elevation=0.05, travel=0.1,
                    v_f=3.3, v_b=3.3)
    m.header.stamp = interfaces.stamp_from_seconds(seq * DT)
    return m


# -- the controller ---------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["lqr", "lqr_integral", "pd"])
def test_the_controller_survives_any_measurement_and_reference_and_recovers(context, mode):
    @SETTINGS
    @given(st.lists(st.one_of(measurements(), references()), min_size=1, max_size=8))
    def check(messages):
        # A controller of its own per example: references an earlier example left in
        # its schedule would otherwise be in force here.
        c = Controller(context=context, parameter_overrides=[
            Parameter("mode", value=mode), Parameter("run_id", value=7)])
        out = c.voltage_pub = Kept(("seq", "v_s", "v_d", "run_id"))
        try:
            base = 10_000
            for k in range(3):  # flying
                c._on_sample(good_measurement(base + k, 7))
            for msg in messages:
                if isinstance(msg, Reference):
                    c._on_reference(msg)
                else:
                    c._on_sample(msg)
            assert all(within_motor_limits(v_s, v_d) for _, v_s, v_d, _ in out.messages)
            assert all(run_id == 7 for *_, run_id in out.messages)  # its run's only
            # Good samples again, a good reference in force from the first, and no
            # restart(): whatever references came (absurd ones clamped, the integrators
            # bounded), the law answers them as a controller. Their count follows on
            # from any the fuzz sent (a jump is the node's own resync).
            del out.messages[:]
            first = base + 1000
            good = Reference(run_id=7)
            good.header.stamp = interfaces.stamp_from_seconds(first * DT)
            c._on_reference(good)
            for k in range(HOLD_SAMPLES + 2):
                c._on_sample(good_measurement(first + k, 7))
            assert len(out.messages) == HOLD_SAMPLES + 2
            seq, v_s, v_d, _ = out.messages[-1]
            assert seq == first + HOLD_SAMPLES + 1 and within_motor_limits(v_s, v_d)
            later = any(isinstance(m, Reference) and interfaces.stamp_to_nanoseconds(m.header.stamp)
                        >= round(first * DT * 1e9) for m in messages)
            assert not c.guard.failing
            if not later:  # else a fuzzed reference is in force now, rightly
                assert not c.guard.beyond and v_s > 1.0
            law = c.law
            assert all(abs(z) <= m for z, m in zip(law.z, law.gains.z_max))
        finally:
            c.destroy_node()
    check()


def test_the_controller_on_estimates_survives_any_estimate(context):
    c = Controller(context=context, parameter_overrides=[
        Parameter("mode", value="lqr_integral"), Parameter("state_source", value="estimate"),
        Parameter("Q", value=PART4_Q), Parameter("run_id", value=7)])
    out = c.voltage_pub = Kept(("seq", "v_s", "v_d", "run_id"))
    try:
        @SETTINGS
        @given(st.lists(st.one_of(states(), measurements()), min_size=1, max_size=8))
        def check(messages):
            for msg in messages:
                if isinstance(msg, State):
                    c._on_sample(msg)
                else:
                    c._on_measurement_seq(msg)
            assert all(within_motor_limits(v_s, v_d) for _, v_s, v_d, _ in out.messages)
            del out.messages[:]
        check()
    finally:
        c.destroy_node()


# -- the observer -----------------------------------------------------------------------------

def test_the_observer_survives_any_measurement_and_recovers(context):
    poles = lqr_integral_poles(PART4_Q, 1.0)
    e = Estimator(context=context, parameter_overrides=[
        Parameter("controller_poles", value=as_pairs(poles)), Parameter("run_id", value=7)])
    fields = ("seq", "pitch", "pitch_rate", "elevation", "elevation_rate", "travel",
              "travel_rate", "run_id")
    out = e.estimate_pub = Kept(fields)
    try:
        @SETTINGS
        @given(st.lists(measurements(), min_size=1, max_size=8))
        def check(messages):
            for m in messages:
                e._on_measurement(m)
            # Every estimate is six finite numbers, or all NaN (no estimate), of its run.
            for _seq, *x, run_id in out.messages:
                assert all(map(math.isfinite, x)) or all(map(math.isnan, x)), x
                assert run_id == 7
            del out.messages[:]
            # Good samples again, from a restart of the count: estimated at once.
            for k in range(3):
                e._on_measurement(good_measurement(k, 7))
            assert [m[0] for m in out.messages] == [0, 1, 2]
            assert all(map(math.isfinite, out.messages[-1][1:7]))
            del out.messages[:]
        check()
    finally:
        e.destroy_node()


# -- the plants -------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_simulator_survives_any_voltages(context, mode):
    sim = Simulator(context=context, parameter_overrides=[Parameter("mode", value=mode),
                                                          Parameter("run_id", value=7)])
    try:
        loop = sim.loop
        if mode == "lockstep":
            sim.measurement_pub = Kept(("seq",))
            sim.state_pub = Kept(("seq",))
            sim.clock_pub = Kept(("clock",))
            loop.start()
        else:
            sim.measurement_pub = Kept(("seq",))
            sim.state_pub = Kept(("seq",))
            now = time.monotonic()
            loop.tick(10**12, now, sim.command_timeout)

        @SETTINGS
        @given(st.lists(voltages(), min_size=1, max_size=8))
        def check(messages):
            for v in messages:
                sim._on_voltages(v)
            p = sim.plant
            assert all(map(math.isfinite, p.x))
            assert math.isfinite(loop.v_s) and math.isfinite(loop.v_d)
            assert abs(p.v_f) <= V_MAX and abs(p.v_b) <= V_MAX
            # Its own answer to the waiting (newest) sample is taken, whatever came before.
            # (from the controller the run answers: the first one of its run id, if any)
            good = Voltages(seq=p.seq, run_id=sim.run_id, v_s=7.0, v_d=0.0,
                            controller=loop.controllers.controller or "")
            sim._on_voltages(good)
            assert (loop.v_s, loop.v_d) == (7.0, 0.0)
        check()
    finally:
        sim.destroy_node()


def test_the_bridge_on_the_emulated_board_survives_any_voltages(context, executor):
    bridge = Bridge(context=context, parameter_overrides=[
        Parameter("board_type", value="emulated"), Parameter("board_watchdog", value=1.0),
        Parameter("run_id", value=7)])
    card = bridge.board.card
    try:
        assert spin_until(executor, lambda: bridge.hardware.seq > 5, 10)

        @SETTINGS
        @given(st.lists(voltages(), min_size=1, max_size=8))
        def check(messages):
            for v in messages:
                bridge._on_voltages(v)
                assert all(math.isfinite(a) and abs(a) <= V_MAX for a in card.last_analog)
            # Its own fresh command is followed at the next sample.
            newest = bridge.hardware.seq - 1
            bridge._on_voltages(Voltages(seq=newest, run_id=bridge.run_id, v_s=7.0, v_d=1.0,
                                         controller=bridge.fresh.controllers.controller or ""))
            assert spin_until(executor, lambda: card.last_analog == [4.0, 3.0], 5)
            assert all(math.isfinite(a) and abs(a) <= V_MAX for a in card.last_analog)
        check()
        assert bridge.failure is None
    finally:
        bridge.close()
        bridge.destroy_node()
