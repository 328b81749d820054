"""The Controller node in-process (its own Context): the answer to each sample, lockstep
repeats, references stamped ahead, the status it publishes, and live tuning from a
second node through the standard parameter services (rcl_interfaces SetParameters),
including refusals that leave the gains in force untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces
from heli_common.runtime import NodeExit
from heli_control.controller_node import Controller
from heli_msgs.msg import ControllerStatus, Measurement, Reference, State, Voltages
from heli_plant.model import load_rig

from graph import Collector, spin_until

TIMEOUT = 10.0


class Bench:
    """A controller and a second node that talks to it like the simulator, a reference
    source and `heli param set` would."""

    def __init__(self, context, executor, **params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.controller = Controller(context=context, parameter_overrides=overrides)
        self.node = Node("controller_test", context=context)
        self.executor = executor
        executor.add_node(self.controller)
        executor.add_node(self.node)
        n = self.node
        self.voltages = Collector(n, Voltages, interfaces.VOLTAGES, interfaces.RECORD_QOS)
        self.status = Collector(n, ControllerStatus, interfaces.CONTROLLER_STATUS,
                                interfaces.STATUS_QOS)
        self.measurement_pub = n.create_publisher(Measurement, interfaces.MEASUREMENT,
                                                  interfaces.CONTROL_QOS)
        self.estimate_pub = n.create_publisher(State, interfaces.STATE_ESTIMATE,
                                               interfaces.CONTROL_QOS)
        self.reference_pub = n.create_publisher(Reference, interfaces.REFERENCE,
                                                interfaces.CONTROL_QOS)
        self.set_client = n.create_client(SetParameters, "/controller/set_parameters")
        self.atomic_client = n.create_client(SetParametersAtomically,
                                             "/controller/set_parameters_atomically")
        self.get_client = n.create_client(GetParameters, "/controller/get_parameters")
        assert spin_until(executor, lambda: (
            self.measurement_pub.get_subscription_count() >= 1
            and self.reference_pub.get_subscription_count() >= 1
            and self.voltages.sub.get_publisher_count() >= 1
            and len(self.status) >= 1
            and self.set_client.service_is_ready()), TIMEOUT)

    def close(self):
        for node in (self.node, self.controller):
            self.executor.remove_node(node)
            node.destroy_node()

    def sample(self, seq, t, **fields) -> Voltages:
        """Publish measurement seq at t, wait for the answer to it."""
        m = Measurement()
        m.seq = seq
        m.header.stamp = interfaces.stamp_from_seconds(t)
        for k, v in fields.items():
            setattr(m, k, float(v))
        before = len(self.voltages)
        self.measurement_pub.publish(m)
        assert spin_until(self.executor, lambda: len(self.voltages) > before, TIMEOUT)
        return self.voltages.last

    def reference(self, t_from, **fields):
        msg = Reference()
        msg.header.stamp = interfaces.stamp_from_seconds(t_from)
        for k, v in fields.items():
            setattr(msg, k, float(v))
        before = self.controller.references.received
        self.reference_pub.publish(msg)
        assert spin_until(self.executor,
                          lambda: self.controller.references.received > before, TIMEOUT)

    def _call(self, client, request):
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        assert future.done(), "no answer from the parameter service"
        return future.result()

    def set(self, **values):
        """SetParameters through the service; returns the results, one per parameter."""
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self._call(self.set_client, req).results

    def set_atomically(self, **values):
        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self._call(self.atomic_client, req).result

    def get(self, name):
        req = GetParameters.Request()
        req.names = [name]
        return self._call(self.get_client, req).values[0]


@pytest.fixture
def bench(context, executor, request):
    params = getattr(request, "param", {})
    b = Bench(context, executor, **params)
    yield b
    b.close()


def matrix(m) -> np.ndarray:
    return interfaces.matrix_from_msg(m)


# -- answering samples ---------------------------------------------------------------------

def test_level_rig_at_rest_gets_the_hover_voltage_with_the_seq_and_stamp(bench):
    v = bench.sample(0, 0.0)
    assert v.seq == 0 and v.header.stamp.sec == 0 and v.header.stamp.nanosec == 0
    assert v.v_s == pytest.approx(6.6) and v.v_d == pytest.approx(0.0)
    v = bench.sample(1, 0.002, pitch=0.05)
    assert v.seq == 1 and v.header.stamp.nanosec == 2_000_000
    K = bench.controller.design.lqr.K
    assert v.v_d == pytest.approx(-K[1, 0] * 0.05)


@pytest.mark.parametrize("bench", [{"mode": "lqr_integral"}], indirect=True)
def test_lockstep_repeats_resend_the_answer_without_integrating_twice(bench):
    bench.sample(0, 0.0, pitch=0.1)
    first = bench.sample(1, 0.002, pitch=0.1)
    z = list(bench.controller.law.z)
    again = bench.sample(1, 0.002, pitch=0.1)
    assert (again.seq, again.v_s, again.v_d) == (first.seq, first.v_s, first.v_d)
    assert bench.controller.law.z == z
    assert bench.controller.seq.repeats == 1
    # A lower seq is ignored: no answer, no change.
    count = len(bench.voltages)
    bench.sample(2, 0.004, pitch=0.1)
    z2 = list(bench.controller.law.z)
    old = Measurement()
    old.seq = 1
    bench.measurement_pub.publish(old)
    bench.sample(3, 0.006, pitch=0.1)
    assert len(bench.voltages) == count + 2  # 2 and 3 answered, the old 1 not
    assert bench.controller.law.z != z2
    # seq 0 after a higher one: a restarted simulator; integrators start over.
    v = bench.sample(0, 0.0, pitch=0.1)
    assert v.seq == 0 and bench.controller.law.z == [0.0, 0.0]


@pytest.mark.parametrize("bench", [{"mode": "lqr_integral"}], indirect=True)
def test_one_sample_with_seq_2_63_does_not_wedge_the_controller(bench):
    for seq in range(5):
        bench.sample(seq, seq * 0.002, pitch=0.1)
    bench.sample(2**63, 0.010, pitch=0.1)  # answered, as any new seq
    # The run's next samples: resynchronised, answered, the law started over.
    for seq in range(5, 10):
        v = bench.sample(seq, seq * 0.002, pitch=0.1)
        assert v.seq == seq and math.isfinite(v.v_s) and math.isfinite(v.v_d)
    assert bench.controller.seq.resyncs == 1 and bench.controller.seq.last == 9


def test_references_hold_from_their_stamp(bench):
    bench.reference(0.0, pitch=0.0)
    bench.reference(0.004, pitch=0.2)  # published ahead of the clock
    P = bench.controller.design.lqr.P
    v0 = bench.sample(0, 0.0)
    v1 = bench.sample(1, 0.002)
    v2 = bench.sample(2, 0.004)
    assert v0.v_d == pytest.approx(0.0) and v1.v_d == pytest.approx(0.0)
    assert v2.v_d == pytest.approx(P[1, 0] * 0.2)
    # A newer reference that holds from an earlier time than the next sample applies.
    bench.reference(0.005, pitch=-0.1)
    assert bench.sample(3, 0.006).v_d == pytest.approx(P[1, 0] * -0.1)


@pytest.mark.parametrize("bench", [{"reference_timeout": 0.1}], indirect=True)
def test_a_reference_older_than_reference_timeout_holds_the_rig_where_it_is(bench):
    """Pinned by the samples' stamps: followed while at most reference_timeout old; from
    the first sample after, the pitch and elevation of that sample are held (rates 0),
    however the rig moves then; followed again when a fresh one comes."""
    K, P = bench.controller.design.lqr.K, bench.controller.design.lqr.P
    bench.reference(0.0, pitch=0.2, elevation_rate=0.1)
    climb = bench.controller.design.V_s_star + P[0, 1] * 0.1
    v = bench.sample(0, 0.0)
    assert (v.v_s, v.v_d) == pytest.approx((climb, P[1, 0] * 0.2))
    assert bench.sample(50, 0.100).v_s == pytest.approx(climb)  # 0.1 s: in force
    held = bench.sample(51, 0.102, pitch=0.05)  # 0.102 s old: held at pitch 0.05
    assert held.v_s == pytest.approx(bench.controller.design.V_s_star)  # no climb
    assert held.v_d == pytest.approx((P[1, 0] - K[1, 0]) * 0.05, abs=1e-12)
    assert bench.sample(60, 0.120, pitch=0.1).v_d == pytest.approx(
        P[1, 0] * 0.05 - K[1, 0] * 0.1)
    bench.reference(0.121, pitch=0.2)  # a fresh one
    assert bench.sample(61, 0.122, pitch=0.1).v_d == pytest.approx(
        P[1, 0] * 0.2 - K[1, 0] * 0.1)


def test_a_reference_that_is_not_finite_is_dropped_and_the_one_in_force_stays(bench):
    P = bench.controller.design.lqr.P
    bench.reference(0.0, pitch=0.2)
    bad = Reference(pitch=math.nan, elevation_rate=math.inf)
    bad.header.stamp = interfaces.stamp_from_seconds(0.001)
    bench.reference_pub.publish(bad)
    bench.reference(0.003, pitch=0.1)  # after the bad one: it came and went
    assert bench.controller.references.received == 2
    assert bench.sample(0, 0.002).v_d == pytest.approx(P[1, 0] * 0.2)


@pytest.mark.parametrize("bench", [{"mode": "lqr_integral"}], indirect=True)
def test_bad_samples_hold_the_last_good_answer_then_0_V_and_the_controller_recovers(bench):
    """NaN, inf or an elevation rate of 1e9 rad/s: the last good answer for 3 samples,
    then 0 V; the integrators never take them; good samples: answered at once."""
    for seq in range(5):
        good = bench.sample(seq, seq * 0.002, pitch=0.05)
    z = list(bench.controller.law.z)
    bad = [{"pitch": math.nan}, {"pitch_rate": math.inf}, {"elevation_rate": 1e9},
           {"elevation": 2.0}, {"travel_rate": -math.inf}]
    answers = [bench.sample(5 + k, (5 + k) * 0.002, **f) for k, f in enumerate(bad)]
    assert [(v.v_s, v.v_d) for v in answers] == [(good.v_s, good.v_d)] * 3 + [(0.0, 0.0)] * 2
    assert bench.controller.law.z == z and all(map(math.isfinite, z))
    back = bench.sample(10, 0.020, pitch=0.05)
    assert back.v_s != 0.0 and math.isfinite(back.v_s) and math.isfinite(back.v_d)
    assert bench.controller.law.z != z  # integrating again


@pytest.mark.parametrize("bench", [{"state_source": "estimate", "estimate_timeout": 0.01}],
                         indirect=True)
def test_state_source_estimate_answers_each_estimate_by_its_seq(bench):
    assert spin_until(bench.executor,
                      lambda: bench.estimate_pub.get_subscription_count() >= 1, TIMEOUT)
    st = State()
    st.seq = 0
    st.header.stamp = interfaces.stamp_from_seconds(0.0)
    st.pitch = 0.05
    before = len(bench.voltages)
    bench.estimate_pub.publish(st)
    assert spin_until(bench.executor, lambda: len(bench.voltages) > before, TIMEOUT)
    v = bench.voltages.last
    K = bench.controller.design.lqr.K
    assert v.seq == 0 and v.v_d == pytest.approx(-K[1, 0] * 0.05)
    z = list(bench.controller.law.z)
    # Measurements within estimate_timeout of the newest estimate: waited for, unanswered.
    count = len(bench.voltages)
    for seq in range(1, 6):
        m = Measurement()
        m.seq = seq
        m.header.stamp = interfaces.stamp_from_seconds(seq * 0.002)
        bench.measurement_pub.publish(m)
    spin_until(bench.executor, lambda: len(bench.voltages) > count, 0.3)
    assert len(bench.voltages) == count and not bench.controller.watch.stale
    # Beyond it: stale; each such measurement is answered with 0 V on both motors.
    m = Measurement()
    m.seq = 6
    m.header.stamp = interfaces.stamp_from_seconds(0.012)
    bench.measurement_pub.publish(m)
    assert spin_until(bench.executor, lambda: bench.controller.watch.stale_samples >= 1, TIMEOUT)
    assert spin_until(bench.executor, lambda: len(bench.voltages) > count, TIMEOUT)
    safe = bench.voltages.last
    assert (safe.seq, safe.v_s, safe.v_d) == (6, 0.0, 0.0) and bench.controller.watch.stale
    assert bench.controller.law.z == z  # the law is not stepped without an estimate
    # The next estimate is controlled again.
    st.seq, st.header.stamp = 7, interfaces.stamp_from_seconds(0.014)
    bench.estimate_pub.publish(st)
    assert spin_until(bench.executor, lambda: bench.voltages.last.seq == 7, TIMEOUT)
    assert bench.voltages.last.v_s == pytest.approx(6.6, abs=0.5)
    assert not bench.controller.watch.stale
    assert bench.controller.status_message().state_source == "estimate"


def test_a_refused_configuration_at_start_ends_with_status_2(context):
    with pytest.raises(NodeExit) as err:
        Controller(context=context, parameter_overrides=[
            Parameter("mode", value="lqr_integral"), Parameter("Q", value=[90.0, 25.0, 90.0])])
    assert err.value.status == 2 and "Q has 3 entries" in err.value.message
    with pytest.raises(NodeExit, match="mode='fly'"):
        Controller(context=context, parameter_overrides=[Parameter("mode", value="fly")])


# -- status -------------------------------------------------------------------------------

def test_status_tells_the_gains_in_force_to_late_joiners(bench, context):
    late = Node("late_reader", context=context)
    bench.executor.add_node(late)
    try:
        got = Collector(late, ControllerStatus, interfaces.CONTROLLER_STATUS, interfaces.STATUS_QOS)
        assert spin_until(bench.executor, lambda: len(got) >= 1, TIMEOUT)
    finally:
        bench.executor.remove_node(late)
        late.destroy_node()
    s = got.last
    d = bench.controller.design
    assert s.mode == "lqr" and s.state_source == "measurement"
    assert np.allclose(matrix(s.k), d.lqr.K) and np.allclose(matrix(s.p), d.lqr.P)
    assert np.allclose(matrix(s.q), np.diag([90, 25, 90])) and np.allclose(matrix(s.r), np.eye(2))
    assert s.controllability_rank == 3
    assert np.allclose(np.array(s.poles_real) + 1j * np.array(s.poles_imag), d.poles)
    assert s.v_s_star == pytest.approx(6.6)
    assert math.isnan(s.k_pp)


@pytest.mark.parametrize("bench", [{"mode": "pd"}], indirect=True)
def test_pd_status_carries_the_scalar_gains(bench):
    s = bench.status.last
    rig = load_rig()
    assert s.mode == "pd" and s.k.rows == 0
    assert s.k_pp == pytest.approx(2.5**2 / rig.K1)
    assert s.k_pd == pytest.approx(2 * 2.5 / rig.K1)
    assert (s.k_ep, s.k_ei, s.k_ed) == (15.0, 5.0, 12.0)
    assert s.anti_windup == "back_calculation"


def test_parameters_are_declared_with_descriptions_and_lab_defaults(bench):
    c = bench.controller
    for name in ("mode", "Q", "R", "omega0", "zeta", "K_rp", "K_ep", "K_ei", "K_ed",
                 "v_s0", "rig_file", "state_source", "anti_windup"):
        assert c.describe_parameter(name).description, name
    assert list(c.get_parameter("Q").value) == [90.0, 25.0, 90.0]
    assert c.get_parameter("v_s0").value == pytest.approx(6.6)
    assert c.describe_parameter("rig_file").read_only


# -- live tuning through the parameter services -----------------------------------------

def test_a_valid_Q_is_taken_recomputed_and_announced(bench):
    old_K = bench.controller.design.lqr.K.copy()
    n_status = len(bench.status)
    [result] = bench.set(Q=[20.0, 25.0, 90.0])
    assert result.successful, result.reason
    assert spin_until(bench.executor, lambda: len(bench.status) > n_status, TIMEOUT)
    K = bench.controller.design.lqr.K
    assert not np.allclose(K, old_K)
    assert np.allclose(matrix(bench.status.last.k), K)
    assert np.allclose(matrix(bench.status.last.q), np.diag([20, 25, 90]))
    # The new gains answer the next sample.
    v = bench.sample(0, 0.0, pitch=0.1)
    assert v.v_d == pytest.approx(-K[1, 0] * 0.1)
    assert list(bench.get("Q").double_array_value) == [20.0, 25.0, 90.0]


def test_integer_arrays_are_taken_as_numbers(bench):
    [result] = bench.set(Q=[20, 25, 90])
    assert result.successful, result.reason
    assert np.allclose(bench.controller.design.lqr.Q, np.diag([20, 25, 90]))


@pytest.mark.parametrize("name, value, words", [
    ("Q", [90.0, 25.0], "Q has 2 entries"),
    ("Q", [90.0, -25.0, 90.0], "Q must be positive semi-definite"),
    ("Q", [1.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "Q must be symmetric"),
    ("Q", [90.0, math.nan, 90.0], "Q="),
    ("Q", [0.0, 0.0, 0.0], "Q"),
    ("R", [1.0, 0.0], "R must be positive definite"),
    ("v_s0", -1.0, "v_s0"),
    ("mode", "hover", "mode='hover'"),
    ("mode", "lqr_integral", "mode=lqr_integral needs Q with 5 entries"),
    ("anti_windup", "clamp", "anti_windup='clamp'"),
    ("Q", "ninety", "Q"),
])
def test_a_refused_change_leaves_the_gains_untouched_and_says_why(bench, name, value, words):
    old_K = bench.controller.design.lqr.K.copy()
    old_value = bench.get(name)
    n_status = len(bench.status)
    bench.sample(0, 0.0)  # following the run: its status says so
    assert spin_until(bench.executor, lambda: len(bench.status) > n_status, TIMEOUT)
    n_status = len(bench.status)
    [result] = bench.set(**{name: value})
    assert not result.successful
    assert words in result.reason and name in result.reason, result.reason
    assert np.array_equal(bench.controller.design.lqr.K, old_K)
    assert bench.get(name) == old_value
    assert bench.sample(1, 0.002, pitch=0.1).v_d == pytest.approx(-old_K[1, 0] * 0.1)
    assert len(bench.status) == n_status


@pytest.mark.parametrize("bench", [{"mode": "pd"}], indirect=True)
@pytest.mark.parametrize("name, value, words", [
    ("omega0", 0.0, "omega0"), ("zeta", -1.0, "zeta"), ("K_ei", 100.0, "K_ei"),
])
def test_pd_refuses_bad_gains(bench, name, value, words):
    before = bench.controller.design
    [result] = bench.set(**{name: value})
    assert not result.successful and words in result.reason, result.reason
    assert bench.controller.design is before


@pytest.mark.parametrize("bench", [{"mode": "travel_rate"}], indirect=True)
def test_travel_rate_gain_is_tuned_live_and_refused_with_the_wrong_sign(bench):
    [result] = bench.set(K_rp=0.5)
    assert not result.successful and "K_rp" in result.reason and "rho" in result.reason
    [result] = bench.set(K_rp=-0.3)
    assert result.successful, result.reason
    assert bench.controller.design.travel_rate.rho == pytest.approx(load_rig().K3 * -0.3)
    assert spin_until(bench.executor, lambda: bench.status.last.k_rp == -0.3, TIMEOUT)


def test_mode_and_Q_change_together_atomically(bench):
    result = bench.set_atomically(mode="lqr_integral", Q=[90.0, 25.0, 90.0, 50.0, 40.0])
    assert result.successful, result.reason
    d = bench.controller.design
    assert d.mode == "lqr_integral" and d.lqr.K.shape == (2, 5)
    assert spin_until(bench.executor, lambda: bench.status.last.mode == "lqr_integral", TIMEOUT)
    assert bench.status.last.anti_windup == "back_calculation"
    # And from there to pd, which needs no Q.
    [result] = bench.set(mode="pd")
    assert result.successful, result.reason
    assert bench.controller.design.pd is not None


def test_the_controllers_v_s0_moves_the_feed_forward(bench):
    [result] = bench.set(v_s0=7.0)
    assert result.successful, result.reason
    assert bench.sample(0, 0.0).v_s == pytest.approx(7.0)


# -- the executable with the lab's params files ---------------------------------------------

CONFIGS = {"part2_pd": "pd", "part2_travel_rate": "travel_rate", "part3_lqr": "lqr",
           "part3_lqr_integral": "lqr_integral"}


def _lab_design(name: str):
    """The lab's params file of `name` and the design its controller section gives."""
    from pathlib import Path

    from heli_bringup.scenario import read_params_file
    from heli_control.design import ControllerConfig, design_controller

    path = Path(__file__).resolve().parents[1] / "config" / f"{name}.yaml"
    return path, design_controller(load_rig(), ControllerConfig.from_mapping(
        read_params_file(path)["controller"]))


def _assert_lab_status(s: ControllerStatus, name: str, expected) -> None:
    assert s.mode == CONFIGS[name]
    assert np.allclose(np.array(s.poles_real) + 1j * np.array(s.poles_imag), expected.poles)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_controller_takes_each_lab_params_file_as_its_executable_is_given_it(
        name, monkeypatch, capfd):
    """`--ros-args --params-file config/<name>.yaml` parsed by rcl and run as the
    executable runs it (heli_common.runtime.run_nodes), in this process: the status the
    controller publishes at start is in the file's mode with the lab's gains."""
    import signal
    import sys

    from heli_bringup.processes import executable_path
    from heli_common.entry import STOP_SIGNALS
    from heli_common.runtime import run_nodes

    path, expected = _lab_design(name)
    argv = [str(executable_path("heli_control", "controller")), "--ros-args",
            "--params-file", str(path)]
    monkeypatch.setattr(sys, "argv", argv)
    statuses = []

    def made(context, stop):
        node = Controller(context=context, stop=stop)
        statuses.append(node.status_message())
        stop.set()
        return node
    handlers = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    try:
        assert run_nodes([made], argv) == 0, capfd.readouterr().err
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    _assert_lab_status(statuses[0], name, expected)


def test_the_executable_takes_a_lab_params_file_as_it_stands(context, executor, processes):
    """`ros2 run heli_control controller --ros-args --params-file
    config/part3_lqr_integral.yaml` as a process: it comes up in the file's mode with
    the lab's gains, said on its status topic."""
    from heli_bringup.processes import start_node

    name = "part3_lqr_integral"
    path, expected = _lab_design(name)
    proc = start_node("heli_control", "controller", params_files=[str(path)])
    processes.append(proc)
    reader = Node("status_reader", context=context)
    executor.add_node(reader)
    try:
        got = Collector(reader, ControllerStatus, interfaces.CONTROLLER_STATUS,
                        interfaces.STATUS_QOS)
        assert spin_until(executor, lambda: len(got) >= 1 or proc.poll() is not None, 20.0)
        assert proc.poll() is None, proc.output()
        assert len(got) >= 1, proc.output()
    finally:
        executor.remove_node(reader)
        reader.destroy_node()
    _assert_lab_status(got.last, name, expected)
