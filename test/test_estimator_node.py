"""The observer node: samples in and estimates out, a NaN skipped and counted, the
lockstep repeats rule, live tuning through the parameter service (refused changes
leave the gain untouched), following the controller's poles, and refusing an
unobservable measured set at start (in-process and as a real process)."""

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_common.runtime import NodeExit
from heli_estimator.design import arc_poles
from heli_estimator.estimator_node import Estimator
from heli_msgs.msg import ControllerStatus, EstimatorStatus, Measurement, State

from graph import Collector, spin_until
from observer_lab import PART4_Q, RIG, as_pairs, lqr_integral_poles

CONFIG = Path(__file__).resolve().parents[1] / "config"
CONTROLLER_POLES = lqr_integral_poles(PART4_Q, 1.0)
R0 = float(max(abs(CONTROLLER_POLES)))


def observer_node(context, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return Estimator(context=context, parameter_overrides=overrides)


class Rig:
    """A test node in place of the plant: publishes measurements, keeps estimates."""

    def __init__(self, context, executor):
        self.node = rclpy.create_node("tester", context=context)
        self.executor = executor
        executor.add_node(self.node)
        self.pub = self.node.create_publisher(Measurement, interfaces.MEASUREMENT,
                                              interfaces.CONTROL_QOS)
        self.estimates = Collector(self.node, State, interfaces.STATE_ESTIMATE,
                                   interfaces.CONTROL_QOS)
        self.status = Collector(self.node, EstimatorStatus, interfaces.ESTIMATOR_STATUS,
                                interfaces.STATUS_QOS)

    def connect(self):
        assert spin_until(self.executor, lambda: self.pub.get_subscription_count() >= 1
                          and self.estimates.sub.get_publisher_count() >= 1, timeout=10)

    def send(self, seq, angles=(0.01, 0.02, 0.03), v_f=3.3, v_b=3.3, expect=True):
        m = Measurement(seq=seq, v_f=v_f, v_b=v_b)
        m.header.stamp = interfaces.stamp_from_seconds(seq * RIG.params.sample_time)
        m.pitch, m.elevation, m.travel = angles
        before = len(self.estimates)
        self.pub.publish(m)
        if expect:
            assert spin_until(self.executor, lambda: len(self.estimates) > before, timeout=5)
            return interfaces.state_from_msg(self.estimates.last), self.estimates.last
        # Nothing should come: give the message time to arrive and be handled.
        spin_until(self.executor, lambda: len(self.estimates) > before, timeout=0.3)
        assert len(self.estimates) == before
        return None, None


@pytest.fixture
def rig_and_observer(context, executor):
    obs = observer_node(context, controller_poles=as_pairs(CONTROLLER_POLES))
    executor.add_node(obs)
    rig = Rig(context, executor)
    rig.connect()
    yield rig, obs
    executor.remove_node(obs)
    obs.destroy_node()


def test_a_measurement_with_nan_is_skipped_counted_and_never_folded_in(rig_and_observer):
    rig, obs = rig_and_observer
    x0, _ = rig.send(0)
    x1, _ = rig.send(1, (0.012, 0.021, 0.031), 3.4, 3.2)
    x2, msg = rig.send(2, (math.nan, 0.022, 0.032), 3.4, 3.2)
    assert obs.skipped == 1
    assert msg.seq == 2 and np.all(np.isfinite(x2))
    # The estimate of the skipped sample is the model's prediction alone.
    np.testing.assert_allclose(x2, obs.observer.predict(x1, 3.4, 3.2), rtol=1e-12)
    # A NaN voltage is skipped the same way (predicted with the last good voltages).
    x3, _ = rig.send(3, (0.013, 0.022, 0.032), math.nan, 3.2)
    assert obs.skipped == 2
    np.testing.assert_allclose(x3, obs.observer.predict(x2, 3.4, 3.2), rtol=1e-12)
    x4, _ = rig.send(4, (0.013, 0.022, 0.032), 3.4, 3.2)
    np.testing.assert_allclose(
        x4, obs.observer.update(x3, 3.4, 3.2, (0.013, 0.022, 0.032)), rtol=1e-12)
    assert obs.skipped == 2 and np.all(np.isfinite(x4))


def test_one_sample_with_seq_2_63_does_not_wedge_the_observer(rig_and_observer):
    rig, obs = rig_and_observer
    for seq in range(5):
        rig.send(seq)
    rig.send(2**63)
    for seq in range(5, 10):  # resynchronised: each answered, the estimate started over
        x, msg = rig.send(seq)
        assert msg.seq == seq and np.all(np.isfinite(x))
    assert obs.seq.resyncs == 1 and obs.seq.last == 9


def test_predictions_across_lost_samples_stay_within_the_rigs_stops(rig_and_observer):
    """A rig resting on its lower stop at 0 V: the linear model, knowing no stop, sinks
    it through; across samples lost (a descheduled observer) or skipped (NaN) the
    estimate is kept on the stop, so the first correction after the gap starts close."""
    rig, obs = rig_and_observer
    low = RIG.params.elevation_limits[0]
    resting = (0.0, low, 0.0)
    for seq in range(200):
        x, _ = rig.send(seq, resting, 0.0, 0.0)
    gap = 84  # 0.17 s at 500 Hz, as seen from a restarted observer on a loaded machine
    coasted = x.copy()
    for _ in range(gap + 1):
        coasted = obs.observer.predict(coasted, 0.0, 0.0)
    assert coasted[2] < low - 0.015  # what predicting with the model alone gives
    after, _ = rig.send(200 + gap, resting, 0.0, 0.0)
    assert abs(after[2] - low) < 0.002 and after[2] >= low - 0.002, (after[2], low)
    # A NaN sample on the stop: the prediction alone, kept on the stop.
    skipped, _ = rig.send(201 + gap, (math.nan, low, 0.0), 0.0, 0.0)
    assert obs.skipped == 1 and skipped[2] >= low - 0.002, skipped


def test_a_rig_resting_below_the_configured_stop_is_never_pulled_up_by_a_prediction(
        rig_and_observer):
    """The bridge's encoder frame: at rest the elevation reads elevation_offset (-0.54
    rad), below the rig file's -27.5 deg stop. Predictions across lost or NaN samples
    stay where the measurements put the rig; they are not dragged up to -0.48."""
    rig, obs = rig_and_observer
    rest = -0.54
    assert rest < RIG.params.elevation_limits[0]
    for seq in range(200):
        x, _ = rig.send(seq, (0.0, rest, 0.0), 0.0, 0.0)
    skipped, _ = rig.send(200, (math.nan, rest, 0.0), 0.0, 0.0)
    assert obs.skipped == 1 and abs(skipped[2] - rest) < 0.002, (skipped[2], rest)
    after, _ = rig.send(209, (0.0, rest, 0.0), 0.0, 0.0)  # 8 samples lost
    assert abs(after[2] - rest) < 0.002, (after[2], rest)


def test_repeats_are_answered_from_cache_and_a_restart_reinitializes(rig_and_observer):
    rig, obs = rig_and_observer
    rig.send(0)
    x1, _ = rig.send(1, (0.02, 0.03, 0.04))
    again, msg = rig.send(1, (0.02, 0.03, 0.04))  # the simulator's lockstep resend
    assert msg.seq == 1 and np.array_equal(again, x1) and obs.seq.repeats == 1
    x2, _ = rig.send(2, (0.02, 0.03, 0.04))
    np.testing.assert_allclose(x2, obs.observer.update(x1, 3.3, 3.3, (0.02, 0.03, 0.04)),
                               rtol=1e-12)
    rig.send(1, expect=False)  # older than the last: ignored
    assert obs.seq.stale == 1
    restarted, msg = rig.send(0, (0.05, 0.0, 0.0))  # seq 0 again: a restarted simulator
    assert msg.seq == 0
    np.testing.assert_allclose(restarted, obs.observer.initial(np.zeros(6), (0.05, 0.0, 0.0)),
                               rtol=1e-12)


def test_the_status_tells_measured_set_gain_and_poles(rig_and_observer):
    rig, obs = rig_and_observer
    assert spin_until(rig.executor, lambda: len(rig.status) >= 1, timeout=5)
    s = rig.status.last
    assert s.method == "luenberger" and list(s.measured) == ["pitch", "elevation", "travel"]
    assert s.observability_rank == 6 and list(s.unobservable) == []
    L = interfaces.matrix_from_msg(s.l)
    poles = np.array(s.poles_real) + 1j * np.array(s.poles_imag)
    achieved = np.linalg.eigvals(obs.designer.A - L @ obs.observer.design.C)
    np.testing.assert_allclose(np.sort_complex(achieved), np.sort_complex(poles), rtol=1e-6)
    np.testing.assert_allclose(np.abs(poles), 8.0 * R0, rtol=1e-6)


def set_parameters(rig, params):
    client = AsyncParameterClient(rig.node, "estimator")
    assert spin_until(rig.executor, client.services_are_ready, timeout=10)
    future = client.set_parameters(params)
    assert spin_until(rig.executor, future.done, timeout=10)
    return future.result().results


def test_live_changes_are_validated_and_bad_ones_refused_with_reasons(rig_and_observer):
    rig, obs = rig_and_observer
    assert spin_until(rig.executor, lambda: len(rig.status) >= 1, timeout=5)
    in_force = obs.observer
    statuses = len(rig.status)
    bad = {
        "measured": (["pitch", "elevation"], "travel, travel rate"),
        "poles": ([-5.0, 0.0, -6.0, 0.0, 0.5, 0.0, -8.0, 0.0, -9.0, 0.0, -10.0, 0.0],
                  "left half-plane"),
        "spread": (0.0, "repeated 6 times"),
        "pole_overrides": ([7.0, -1.5, 0.25], "index"),
        "initial_estimate": ([0.0, 0.0, 0.0], "six finite numbers"),
    }
    for name, (value, reason) in bad.items():
        (result,) = set_parameters(rig, [Parameter(name, value=value)])
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
        assert obs.observer is in_force  # the gain in force is untouched
    (result,) = set_parameters(rig, [Parameter("poles", value=[-5.0, 1.0] * 6)])
    assert not result.successful and "conjugate" in result.reason
    # Following a controller that was never heard would leave no gain at all.
    (result,) = set_parameters(rig, [Parameter("controller_poles", value=[])])
    assert not result.successful and "no closed-loop poles have been heard" in result.reason
    assert obs.observer is in_force
    assert obs.get_parameter("measured").value == ["pitch", "elevation", "travel"]
    spin_until(rig.executor, lambda: len(rig.status) > statuses, timeout=0.3)
    assert len(rig.status) == statuses  # nothing refused was announced

    # Good changes: recomputed, swapped whole, announced.
    (result,) = set_parameters(rig, [Parameter("fr", value=4.0)])
    assert result.successful, result.reason
    assert spin_until(rig.executor, lambda: len(rig.status) > statuses, timeout=5)
    poles = np.array(rig.status.last.poles_real) + 1j * np.array(rig.status.last.poles_imag)
    np.testing.assert_allclose(np.abs(poles), 4.0 * R0, rtol=1e-6)
    assert obs.observer is not in_force
    (result,) = set_parameters(rig, [Parameter("measured", value=["elevation", "travel"])])
    assert result.successful, result.reason
    assert spin_until(rig.executor,
                      lambda: list(rig.status.last.measured) == ["elevation", "travel"], 5)
    assert obs.observer.L_d.shape == (6, 2)
    x, _ = rig.send(0, (0.0, 0.02, 0.03))
    assert np.all(np.isfinite(x))
    # Explicit poles, and back to the arc by clearing them.
    explicit = [-20.0, 0.0, -21.0, 0.0, -22.0, 3.0, -22.0, -3.0, -24.0, 0.0, -25.0, 0.0]
    (result,) = set_parameters(rig, [Parameter("poles", value=explicit)])
    assert result.successful, result.reason
    assert obs.observer.design.rule == "explicit"
    (result,) = set_parameters(rig, [Parameter("poles", value=[])])
    assert result.successful, result.reason
    assert obs.observer.design.rule == "arc"


def test_setting_the_initial_estimate_restarts_the_estimate_from_it(rig_and_observer):
    rig, obs = rig_and_observer
    rig.send(0)
    rig.send(1)
    x0 = [0.1, 0.0, -0.2, 0.0, 0.3, 0.0]
    (result,) = set_parameters(rig, [Parameter("initial_estimate", value=x0)])
    assert result.successful, result.reason
    x2, _ = rig.send(2, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(x2, obs.observer.initial(x0, (0.0, 0.0, 0.0)), rtol=1e-12)


def test_it_follows_the_controllers_poles_and_waits_until_it_has_them(context, executor):
    obs = observer_node(context)
    executor.add_node(obs)
    rig = Rig(context, executor)
    rig.connect()
    assert obs.observer is None
    rig.send(0, expect=False)
    assert obs.waiting >= 1
    status_pub = rig.node.create_publisher(ControllerStatus, interfaces.CONTROLLER_STATUS,
                                           interfaces.STATUS_QOS)
    status = ControllerStatus(mode="lqr_integral", state_source="estimate")
    status.poles_real, status.poles_imag = interfaces.poles_to_lists(CONTROLLER_POLES)
    status_pub.publish(status)
    assert spin_until(executor, lambda: len(rig.status) >= 1, timeout=10)
    poles = np.array(rig.status.last.poles_real) + 1j * np.array(rig.status.last.poles_imag)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(arc_poles(R0, 8.0)),
                               rtol=1e-6)
    x, _ = rig.send(0)  # the resent sample is now estimated
    assert np.all(np.isfinite(x))
    # A retuned controller moves the observer with it.
    status.poles_real, status.poles_imag = interfaces.poles_to_lists(CONTROLLER_POLES * 2)
    status_pub.publish(status)
    assert spin_until(executor, lambda: len(rig.status) >= 2, timeout=10)
    poles = np.array(rig.status.last.poles_real) + 1j * np.array(rig.status.last.poles_imag)
    np.testing.assert_allclose(np.abs(poles), 16.0 * R0, rtol=1e-6)
    executor.remove_node(obs)
    obs.destroy_node()


def test_it_follows_only_the_poles_of_its_own_runs_controller(context):
    """A controller of another run, or one not answering a run yet (started beside the
    graph by hand), does not place the observer; its own run's does. The callback is
    called as the executor would."""
    obs = observer_node(context, run_id=7)
    try:
        status = ControllerStatus(mode="lqr_integral", state_source="estimate")
        status.poles_real, status.poles_imag = interfaces.poles_to_lists(CONTROLLER_POLES)
        for foreign in (9, 0):
            status.run_id = foreign
            obs._on_controller_status(status)
            assert obs.observer is None, f"placed on run {foreign}'s poles"
        status.run_id = 7
        obs._on_controller_status(status)
        assert obs.observer is not None
    finally:
        obs.destroy_node()


def test_an_unobservable_set_at_start_is_refused_naming_travel(context):
    with pytest.raises(NodeExit) as err:
        observer_node(context, measured=["pitch", "elevation"])
    assert err.value.status == 2
    assert "travel, travel rate" in err.value.message and "rank 4" in err.value.message


def wait_exit(proc, timeout):
    """The process's exit status, or None if it is still running after timeout s."""
    try:
        return proc.popen.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


@pytest.mark.parametrize("how", ["parameter", "config"])
def test_the_observer_process_exits_non_zero_for_pitch_and_elevation(processes, how):
    if how == "parameter":
        proc = procs.start_node("heli_estimator", "estimator",
                                params={"measured": ["pitch", "elevation"]})
    else:
        proc = procs.start_node("heli_estimator", "estimator",
                                params_files=[CONFIG / "part4_pitch_elevation.yaml"])
    processes.append(proc)
    code = wait_exit(proc, 30)
    assert code == 2, proc.output()
    proc._reader.join(timeout=2)
    out = proc.output()
    assert "travel, travel rate" in out and "rank 4" in out
    assert "Traceback" not in out
