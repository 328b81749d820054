"""The simulator node: lockstep and realtime, bad voltages, watchdog, clean exits,
and bit-identical lockstep runs across processes."""

import math
import os
import signal
import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_common.runtime import PrivateContext
from heli_msgs.msg import Measurement, State, Voltages
from heli_plant.model import load_rig
from heli_plant.simulator import Simulator

from graph import Collector, spin_until

RIG = load_rig()
DT = RIG.params.sample_time


class Answerer:
    """A test node that answers every measurement with a voltage chosen by a function."""

    def __init__(self, node, law):
        self.law = law
        self.pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
        self.sub = node.create_subscription(Measurement, interfaces.MEASUREMENT, self.answer,
                                            interfaces.CONTROL_QOS)
        self.measurements = []

    def answer(self, m):
        self.measurements.append(m)
        v_s, v_d = self.law(m)
        out = Voltages(seq=m.seq, v_s=v_s, v_d=v_d, run_id=m.run_id)
        out.header.stamp = m.header.stamp
        self.pub.publish(out)


def lockstep_sim(context, **params):
    overrides = [Parameter("mode", value="lockstep")]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return Simulator(context=context, parameter_overrides=overrides)


def test_level_rig_at_the_hover_voltage_rests_ten_seconds_in_lockstep(context, executor):
    sim = lockstep_sim(context)
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (RIG.V_s_star, 0.0))
    truth = Collector(node, State, interfaces.STATE_TRUE, interfaces.CONTROL_QOS)
    clock = Collector(node, Clock, interfaces.CLOCK, interfaces.CLOCK_QOS)
    executor.add_node(sim)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 5000 and len(truth) > 5000,
                      timeout=30)
    ms = answer.measurements
    # seq counts samples from 0; the stamp is the sample time in sim time.
    assert [m.seq for m in ms[:5001]] == list(range(5001))
    assert interfaces.stamp_to_nanoseconds(ms[5000].header.stamp) == 5000 * 2_000_000
    assert interfaces.stamp_to_nanoseconds(clock.messages[0].clock) == 0
    last = truth.messages[5000]
    assert last.seq == 5000
    assert max(abs(v) for v in interfaces.state_from_msg(last)) < 1e-9
    assert ms[5000].v_f == pytest.approx(RIG.V_s_star / 2)


def test_a_nan_voltage_is_dropped_counted_and_the_last_good_one_held(context, executor):
    sim = lockstep_sim(context)
    node = rclpy.create_node("tester", context=context)

    def law(m):
        if m.seq == 10:
            return float("nan"), 0.0
        if m.seq == 11:
            return 3.0, float("inf")
        return (7.0, 1.0) if m.seq < 10 else (RIG.V_s_star, 0.0)

    answer = Answerer(node, law)
    executor.add_node(sim)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 14, timeout=20)
    ms = answer.measurements
    # Measurement k+1 carries what was applied over [t_k, t_k+1]: the NaN answer to
    # k=10 and the Inf answer to k=11 were not integrated; 7 V / 1 V stayed on.
    assert (ms[11].v_f, ms[11].v_b) == (4.0, 3.0)
    assert (ms[12].v_f, ms[12].v_b) == (4.0, 3.0)
    assert (ms[13].v_f, ms[13].v_b) == pytest.approx((RIG.V_s_star / 2, RIG.V_s_star / 2))
    assert sim.loop.rejected == 2
    assert all(math.isfinite(v) for m in ms for v in (m.pitch, m.elevation, m.travel))


def test_out_of_range_voltages_are_saturated_and_the_measurement_shows_it(context, executor):
    sim = lockstep_sim(context)
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (30.0, -4.0))
    executor.add_node(sim)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(answer.measurements) > 3, timeout=20)
    m = answer.measurements[2]
    assert (m.v_f, m.v_b) == (5.0, 5.0)


def test_realtime_watchdog_cuts_the_motors_and_commands_resume(context, executor):
    sim = Simulator(context=context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("command_timeout", value=0.05)])
    node = rclpy.create_node("tester", context=context)
    meas = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
    pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    executor.add_node(sim)
    executor.add_node(node)

    def command(v_s=7.0, v_d=0.0):
        """Answer the newest sample: the simulator takes no other."""
        if meas.last is not None:
            pub.publish(Voltages(seq=meas.last.seq, run_id=meas.last.run_id, v_s=v_s,
                                 v_d=v_d))

    # Commands at 100 Hz: they are applied.
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not (meas.last and meas.last.v_f == 3.5):
        command()
        spin_until(executor, lambda: False, timeout=0.01)
    assert meas.last.v_f == 3.5
    # Silence: both motors at 0 V (how soon: the test above, by the samples' stamps).
    assert spin_until(executor, lambda: meas.last.v_f == 0.0 and meas.last.v_b == 0.0, 5)
    # Commands again: followed again.
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and meas.last.v_f != 3.5:
        command()
        spin_until(executor, lambda: False, timeout=0.01)
    assert meas.last.v_f == 3.5


def test_the_command_timeout_fires_after_its_own_value_by_the_sample_stamps(context, executor):
    """command_timeout 0.03 s (the default is 0.1): the first 0 V sample is stamped
    0.03 s after the sample the last command answered, within a sample before and the
    answer's round trip after; an ignored parameter (0.1 s) is far outside."""
    timeout = 0.03
    sim = Simulator(context=context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("command_timeout", value=timeout)])
    node = rclpy.create_node("tester", context=context)
    pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    seen, answered, on = [], [], [True]

    def answer(m):
        seen.append(m)
        if on[0]:
            pub.publish(Voltages(seq=m.seq, run_id=m.run_id, v_s=7.0, v_d=0.0))
            answered.append(m)
    node.create_subscription(Measurement, interfaces.MEASUREMENT, answer, interfaces.CONTROL_QOS)
    executor.add_node(sim)
    executor.add_node(node)
    assert spin_until(executor, lambda: sum(m.v_f == 3.5 for m in seen) > 200, 20)
    on[0] = False
    n = len(seen)
    assert spin_until(executor, lambda: any(m.v_f == 0.0 for m in seen[n:]), 5)
    last = answered[-1]
    first_off = next(m for m in seen if m.seq > last.seq and m.v_f == 0.0)
    reaction = (interfaces.stamp_to_nanoseconds(first_off.header.stamp)
                - interfaces.stamp_to_nanoseconds(last.header.stamp)) * 1e-9
    assert timeout - 2 * DT <= reaction <= timeout + 0.04, reaction


def test_in_realtime_only_fresh_commands_of_its_own_run_drive_the_rig(context, executor):
    """The simulator takes a command only if it carries its run id and answers one of
    its samples of the last command_timeout: a late queue or another graph's
    controller (another run id) never powers the motors; its own fresh ones do."""
    sim = Simulator(context=context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("command_timeout", value=0.05)])
    node = rclpy.create_node("tester", context=context)
    pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    seen = []
    address = {"late": 0, "run": 0}

    def answer(m):
        seen.append(m)
        pub.publish(Voltages(seq=max(0, m.seq - address["late"]),
                             run_id=m.run_id ^ address["run"], v_s=7.0, v_d=0.0))
    node.create_subscription(Measurement, interfaces.MEASUREMENT, answer, interfaces.CONTROL_QOS)
    executor.add_node(sim)
    executor.add_node(node)
    assert spin_until(executor, lambda: seen and seen[-1].v_f == 3.5, 10)
    assert seen[-1].run_id == sim.run_id != 0
    for late, run, kind in ((50, 0, "stale"), (0, 1, "foreign")):
        # 50 samples (0.1 s) late, or fresh but of another run: not taken.
        address.update(late=late, run=run)
        n = len(seen)
        assert spin_until(executor, lambda n=n: len(seen) > n + 100, 10)
        assert all(m.v_f == 0.0 for m in seen[-50:]), kind
        address.update(late=0, run=0)
        assert spin_until(executor, lambda: seen[-1].v_f == 3.5, 5), kind
    assert sim.loop.stale > 50 and sim.loop.foreign > 50


@pytest.fixture
def run_env():
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_lockstep_without_an_answer_names_the_stalled_topic_and_fails(processes, run_env):
    sim = procs.start_node("heli_plant", "sim", params={
        "mode": "lockstep", "lockstep_timeout": 1.0, "lockstep_min_subscribers": 0},
        env=run_env)
    processes.append(sim)
    code = sim.popen.wait(timeout=30)
    assert code == 1
    assert "/heli/voltages" in sim.output()


def test_realtime_sample_0_waits_for_the_graph_and_a_graph_that_never_comes_is_named(
        processes, run_env):
    sim = procs.start_node("heli_plant", "sim", params={
        "mode": "realtime", "realtime_min_subscribers": 3, "start_timeout": 1.0},
        env=run_env)
    processes.append(sim)
    code = sim.popen.wait(timeout=30)
    assert code == 1, sim.output()
    assert "realtime: graph not ready after 1 s: 0 of 3 readers on /heli/measurement" \
        in sim.output() and "0 publishers on /heli/voltages" in sim.output()
    assert "0 samples" in sim.output()  # nothing went out meanwhile


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_end_the_simulator_cleanly(processes, run_env, sig):
    sim = procs.start_node("heli_plant", "sim", env=run_env)
    processes.append(sim)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not any("realtime at" in line for line in sim.lines):
        time.sleep(0.05)
    assert any("realtime at" in line for line in sim.lines), sim.output()
    codes = procs.stop([sim], grace=10, sig=sig)
    assert codes["sim"] == 0, sim.output()
    assert "Traceback" not in sim.output()


def _lockstep_run(processes, run_env, samples=1500):
    """Sim and echo controller as separate processes; a recorder node here keeps the
    measurements. Returns their fields."""
    with PrivateContext() as ros:
        node = ros.node("tester")
        # Keep-all, as the recorder on sim time: a test reader that lags the loop holds it
        # back rather than losing samples past a finite history.
        meas = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.LOCKSTEP_RECORD_QOS)
        echo = procs.start_node("heli_bench", "echo", params={
            "gain_pitch": 8.0, "gain_rate": 3.0, "v_s": RIG.V_s_star + 0.3}, env=run_env)
        sim = procs.start_node("heli_plant", "sim", params={
            "mode": "lockstep", "lockstep_min_subscribers": 2,
            "initial_state": [0.2, 0.0, -0.3, 0.0, 0.0, 0.0],
            "noise_std": [0.001, 0.001, 0.001], "noise_seed": 7}, env=run_env)
        processes.extend([echo, sim])
        ok = spin_until(ros.executor, lambda: len(meas) >= samples, timeout=60)
        procs.stop([sim, echo])
        processes.clear()
        assert ok, sim.output() + echo.output()
        ros.destroy(node)
        # A sample the simulator re-sent (a reader matched late) appears twice, with the
        # same data: keep the first of each seq.
        unique = {}
        for m in meas.messages:
            first = unique.setdefault(m.seq, m)
            assert first == m, f"seq {m.seq} re-sent with other data"
        return [(m.seq, m.header.stamp.sec, m.header.stamp.nanosec, m.pitch, m.elevation,
                 m.travel, m.pitch_rate, m.elevation_rate, m.travel_rate, m.v_f, m.v_b)
                for m in sorted(unique.values(), key=lambda m: m.seq)[:samples]]


def test_two_lockstep_runs_across_processes_are_bit_identical(processes, run_env):
    first = _lockstep_run(processes, run_env)
    second = _lockstep_run(processes, run_env)
    assert [row[0] for row in first] == list(range(len(first)))
    assert first == second
    # And the run did something: pitch was driven back from 0.2 rad by the echo law.
    assert abs(first[-1][3]) < 0.05 and first[0][3] == pytest.approx(0.2, abs=1e-3)
