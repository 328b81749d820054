"""The estimate of each sample as a plain class, without ROS (docs/estimation.md, gaps,
restarts and the stops): the first sample corrects the prior, lost samples are predicted
across within the stops, a long gap or a run joined under way starts from the measured
angles, a restart or a new initial estimate starts over, a sample that is not finite is
skipped and never folded in; the same for the Kalman filter, and the guard that keeps a
failing estimator from taking the node down."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_estimator.design import design_observer
from heli_estimator.estimation import MAX_GAP, Estimation
from heli_estimator.interface import (
    EstimatorReport,
    SafeEstimator,
    StateEstimator,
    angle_bounds,
)
from heli_estimator.kalman import design_kalman
from heli_estimator.observer import discretize
from heli_plant.model import part4_model

from observer_lab import PART4_Q, RIG, lqr_integral_poles

A, B = part4_model(RIG)
T = RIG.params.sample_time
ALL = ("pitch", "elevation", "travel")
LIMITS = (RIG.params.pitch_limits, RIG.params.elevation_limits)
LOW = RIG.params.elevation_limits[0]
OBSERVER = discretize(design_observer(A, ALL, controller_poles=lqr_integral_poles(PART4_Q)),
                      A, B, T, RIG.V_s_star)
Y = (0.01, 0.02, 0.03)
X0 = np.array([0.0, 0.0, -0.1, 0.0, 0.0, 0.0])


def estimation(observer=OBSERVER, x0=X0) -> Estimation:
    return Estimation(observer, x0, *LIMITS)


def kalman(time_varying: bool, measured=ALL):
    return design_kalman(A, B, measured, T, RIG.V_s_star,
                         counts_per_rev=RIG.params.counts_per_rev, time_varying=time_varying)


def test_the_first_sample_corrects_the_initial_estimate_and_the_next_ones_predict_and_correct():
    est = estimation()
    x0 = est.step(0, Y, 3.3, 3.3)
    np.testing.assert_array_equal(x0, OBSERVER.initial(X0, Y))
    x1 = est.step(1, (0.011, 0.021, 0.031), 3.4, 3.2)
    np.testing.assert_array_equal(x1, OBSERVER.update(x0, 3.4, 3.2, (0.011, 0.021, 0.031)))


def test_lost_samples_are_predicted_across_with_the_newest_voltages():
    est = estimation()
    x = est.step(0, Y, 3.3, 3.3)
    after = est.step(4, Y, 3.4, 3.2)  # 1, 2, 3 never seen
    want = x
    for _ in range(3):
        want = OBSERVER.predict(want, 3.4, 3.2)
    np.testing.assert_allclose(after, OBSERVER.update(want, 3.4, 3.2, Y), rtol=1e-12)


def test_a_gap_longer_than_max_gap_starts_afresh_from_the_measured_angles():
    est = estimation()
    est.step(0, Y, 3.3, 3.3)
    y = (0.05, -0.2, 1.0)
    x = est.step(MAX_GAP + 2, y, 3.3, 3.3)
    prior = X0.copy()
    prior[[0, 2, 4]] = y
    np.testing.assert_array_equal(x, OBSERVER.initial(prior, y))


def test_joining_a_run_under_way_starts_from_the_measured_angles_not_the_initial_ones():
    est = estimation()
    y = (0.0, LOW, 0.5)
    x = est.step(300, y, 0.0, 0.0)
    assert x[2] == pytest.approx(LOW, abs=1e-9) and x[4] == pytest.approx(0.5, abs=1e-9)


def test_a_restart_starts_over_from_the_initial_estimate():
    est = estimation()
    for seq in range(50):
        est.step(seq, (0.05, 0.1, 0.2), 3.5, 3.3)
    est.reset()
    x = est.step(0, Y, 3.3, 3.3)
    np.testing.assert_array_equal(x, OBSERVER.initial(X0, Y))


def test_a_new_initial_estimate_restarts_from_it_at_the_next_sample():
    est = estimation()
    for seq in range(10):
        est.step(seq, Y, 3.3, 3.3)
    new = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    est.set_initial(new)
    np.testing.assert_array_equal(est.step(10, Y, 3.3, 3.3), OBSERVER.initial(new, Y))
    with pytest.raises(ValueError, match="initial_estimate"):
        est.set_initial([0.0] * 5)


def test_predictions_across_lost_samples_stay_on_the_lower_stop():
    """A rig resting on its lower stop at 0 V: the linear model, knowing no stop,
    sinks it through; across lost samples the estimate is kept on the stop."""
    est = estimation(x0=[0.0, 0.0, LOW, 0.0, 0.0, 0.0])
    resting = (0.0, LOW, 0.0)
    for seq in range(200):
        x = est.step(seq, resting, 0.0, 0.0)
    coasted = x.copy()
    for _ in range(85):
        coasted = OBSERVER.predict(coasted, 0.0, 0.0)
    assert coasted[2] < LOW - 0.015  # what the model alone predicts
    after = est.step(200 + 85, resting, 0.0, 0.0)
    assert abs(after[2] - LOW) < 0.002


def test_a_stop_is_widened_to_where_the_measurements_put_the_rig():
    """The bridge's encoder frame reads -0.54 rad at rest, below the rig file's stop:
    a prediction does not pull the estimate up to the configured stop."""
    rest = -0.54
    assert rest < LOW
    est = estimation(x0=[0.0, 0.0, rest, 0.0, 0.0, 0.0])
    for seq in range(200):
        est.step(seq, (0.0, rest, 0.0), 0.0, 0.0)
    skipped = est.step(200, (math.nan, rest, 0.0), 0.0, 0.0)
    assert abs(skipped[2] - rest) < 0.002


def test_a_sample_that_is_not_finite_is_skipped_counted_and_predicted_with_the_last_voltages():
    est = estimation()
    est.step(0, Y, 3.3, 3.3)
    x1 = est.step(1, Y, 3.4, 3.2)
    x2 = est.step(2, (math.nan, 0.02, 0.03), 3.4, 3.2)
    np.testing.assert_allclose(x2, OBSERVER.predict(x1, 3.4, 3.2), rtol=1e-12)
    x3 = est.step(3, Y, math.inf, 3.2)  # a voltage: the last finite ones instead
    np.testing.assert_allclose(x3, OBSERVER.predict(x2, 3.4, 3.2), rtol=1e-12)
    assert est.skipped == 2 and np.all(np.isfinite(x3))
    x4 = est.step(4, Y, 3.4, 3.2)
    np.testing.assert_allclose(x4, OBSERVER.update(x3, 3.4, 3.2, Y), rtol=1e-12)


def test_a_channel_that_is_not_measured_may_be_anything():
    two = discretize(design_observer(A, ("elevation", "travel"),
                                     controller_poles=lqr_integral_poles(PART4_Q)),
                     A, B, T, RIG.V_s_star)
    est = estimation(two)
    x = est.step(0, (math.nan, 0.02, 0.03), 3.3, 3.3)
    assert est.skipped == 0
    np.testing.assert_array_equal(x, two.initial(X0, (0.02, 0.03)))


def test_the_time_varying_kalman_filter_runs_from_its_initial_covariance_and_again_after_a_swap():
    kf = kalman(time_varying=True)
    est = estimation(kf)
    x0 = est.step(0, Y, 3.3, 3.3)
    want0, P0 = kf.start(X0, Y)
    np.testing.assert_array_equal(x0, want0)
    x2 = est.step(2, Y, 3.3, 3.3)  # sample 1 lost: its covariance grows
    x_mid, P_mid = kf.predict_tv(want0, P0, 3.3, 3.3)
    want2, _ = kf.update_tv(x_mid, P_mid, 3.3, 3.3, Y)
    np.testing.assert_allclose(x2, want2, rtol=1e-12)
    assert est.P is not None
    steady = kalman(time_varying=False)
    est.swap(steady)
    assert est.P is None
    est.swap(kf)
    np.testing.assert_array_equal(est.P, kf.design.P0)


def test_the_steady_state_kalman_filter_is_run_as_the_observer_is():
    kf = kalman(time_varying=False)
    est = estimation(kf)
    x0 = est.step(0, Y, 3.3, 3.3)
    np.testing.assert_array_equal(x0, kf.initial(X0, Y))
    np.testing.assert_array_equal(est.step(1, Y, 3.3, 3.3), kf.update(x0, 3.3, 3.3, Y))
    assert est.P is None


def test_the_built_in_estimator_is_a_state_estimator_and_reports_its_design():
    est = estimation()
    assert isinstance(est, StateEstimator)
    report = est.report()
    assert isinstance(report, EstimatorReport)
    assert report.method == "luenberger" and report.measured == ALL
    assert report.observability_rank == 6 and report.Q is None
    np.testing.assert_array_equal(report.L, OBSERVER.design.L)
    assert estimation(kalman(False)).report().R is not None


class Broken:
    def __init__(self, answer):
        self.answer = answer

    def step(self, seq, y, v_f, v_b):
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer

    def reset(self):
        raise RuntimeError("reset broke")

    def report(self):
        return EstimatorReport("broken")


@pytest.mark.parametrize("answer, words", [
    (ZeroDivisionError("division by zero"), "ZeroDivisionError"),
    ([0.0, math.nan, 0.0, 0.0, 0.0, 0.0], "not six finite"),
    ([0.0, 0.0], "not six finite"),
    ("six", "not six finite"),
])
def test_a_failing_estimator_gives_no_estimate_and_is_counted(answer, words):
    guard = SafeEstimator(Broken(answer))
    assert guard.step(0, Y, 3.3, 3.3) is None
    assert guard.failures == 1 and words in guard.error
    assert guard.reset() is False and "reset broke" in guard.error


def test_a_good_estimate_passes_the_guard_unchanged():
    est = estimation()
    guard = SafeEstimator(est)
    x = guard.step(0, Y, 3.3, 3.3)
    np.testing.assert_array_equal(x, OBSERVER.initial(X0, Y))
    assert guard.failures == 0


@pytest.mark.parametrize("y, v", [
    ((1.5, 0.0, 0.0), 3.3),  # pitch 86 degrees: beyond its 32-degree stop
    ((0.0, -1.2, 0.0), 3.3),  # below the lower elevation stop
    ((0.0, 0.0, 1e300), 3.3),  # travel no rig has
    ((0.0, 0.0, 0.0), 1e300),  # a voltage beyond the saturation it was applied after
    ((math.inf, 0.0, 0.0), 3.3),
])
def test_a_measurement_the_rig_cannot_show_is_not_estimated_and_not_stepped(y, v):
    est = estimation()
    guard = SafeEstimator(est, angle_bounds(RIG))
    x0 = guard.step(0, Y, 3.3, 3.3)
    assert guard.step(1, y, v, 3.3) is None  # no estimate: the controller holds, then 0 V
    assert guard.failures == 1 and "beyond what the rig can show" in guard.error
    x2 = guard.step(2, Y, 3.3, 3.3)  # the estimate goes on as if it had not come
    twin = estimation()
    twin.step(0, Y, 3.3, 3.3)
    np.testing.assert_array_equal(x2, twin.step(2, Y, 3.3, 3.3))
    assert x0 is not None and not guard.failing
