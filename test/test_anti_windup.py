"""The anti-windup chosen by measurement (docs/control.md, "Anti-windup"): each claim the
docs and the scenario files make about the lab's saturated elevation-rate step, flown
offline with the nodes' own classes (heli_offline.anti_windup), as an assertion.

The step: 0.5 rad/s for 7-9 s from the lower stop, which asks more than the +-5 V per
motor; then a pitch step of 0.2 rad for 16-19 s."""

from __future__ import annotations

import pytest

from heli_common.scenario import load_scenario, node_params
from heli_control.design import ANTI_WINDUP_TIME
from heli_offline import anti_windup as aw

#: The criteria the default was chosen by, on part3_lqr_integral's step.
LEAST_RATE = 0.47   # rad/s at the step's last sample
MOST_SINK = 0.05    # rad, from the peak after the step to the lowest point before 16 s


def figures(scenario: str, **controller) -> aw.StepFigures:
    return aw.step_figures(aw.fly(scenario, controller))


@pytest.fixture(scope="module")
def default() -> aw.StepFigures:
    return figures("part3_lqr_integral")


def test_the_default_takes_the_lab_step_near_its_rate_without_sinking_back(default):
    """Back-calculation with T_t = 2 s: 0.52 rad/s by the step's end, through some 430
    saturated samples; the rig turns back short of the upper stop (about 0.01 rad) and
    sinks back some 0.035 rad while the integrators unwind."""
    assert ANTI_WINDUP_TIME == 2.0
    assert default.rate_at_end >= LEAST_RATE
    assert default.sink <= MOST_SINK
    assert default.on_upper_stop == 0.0 and default.below_upper_stop > 0.005
    assert default.saturated_samples > 400


def test_the_old_short_tracking_time_bled_the_step():
    """T_t = 0.05 s (the former default) pulls the integrators back so hard that the law
    stops asking for the rate: 0.398 rad/s by the step's end, saturated on only 87
    samples, and the stored integral then drives the rig 0.278 rad back down."""
    f = figures("part3_lqr_integral", anti_windup_time=0.05)
    assert f.rate_at_end == pytest.approx(0.398, abs=0.002)
    assert f.saturated_samples == pytest.approx(87, abs=3)
    assert f.sink == pytest.approx(0.278, abs=0.003)


def test_without_anti_windup_the_wound_up_integrator_holds_the_rig_on_the_upper_stop():
    f = figures("part3_lqr_integral", anti_windup="none")
    assert f.on_upper_stop > 10.0


def margin(f: aw.StepFigures) -> float | None:
    """How far the step stays inside the criteria: the smaller of the sink's margin to
    MOST_SINK and the distance to the upper stop, rad; None if it misses one."""
    if f.rate_at_end < LEAST_RATE or f.sink > MOST_SINK or f.on_upper_stop > 0.0:
        return None
    return min(MOST_SINK - f.sink, f.below_upper_stop)


@pytest.mark.parametrize("scheme", [s for s in aw.SCHEMES if "(the default)" not in s.label],
                         ids=lambda s: s.label)
def test_every_other_scheme_compared_misses_a_criterion_or_keeps_less_margin(
        scheme, default):
    """T_t = 1.75 s is 0.005 rad inside the sink bound, 2.25 s 0.001 rad from the
    stop, model recovery 0.005 rad from it; the default keeps 0.013 rad on both."""
    f = aw.step_figures(aw.fly("part3_lqr_integral", scheme.controller, scheme.law))
    assert margin(default) == pytest.approx(0.013, abs=0.001)
    assert margin(f) is None or margin(f) < margin(default), f


def test_the_pitch_step_is_the_same_whatever_the_elevation_step_left(default):
    """The pitch step (16-19 s) never saturates: 0.225 rad at its end, 20.8 % overshoot,
    under the default, the old T_t and no anti-windup alike."""
    for f in (default, figures("part3_lqr_integral", anti_windup_time=0.05),
              figures("part3_lqr_integral", anti_windup="none")):
        ((ref, value, overshoot),) = f.pitch_steps
        assert ref == 0.2
        assert value == pytest.approx(0.225, abs=0.001)
        assert overshoot == pytest.approx(20.8, abs=0.1)


@pytest.mark.parametrize("scenario, T_t, least_rate, margin", [
    ("part4_observer", 0.5, 0.47, 0.1),
    ("part4_two_sensors_kalman", 0.05, 0.40, 0.25),
])
def test_the_part4_scenarios_tracking_times_keep_their_climb_off_the_stop(
        scenario, T_t, least_rate, margin):
    """On estimates the climb overshoots more: with the default T_t the rig ends on the
    upper stop; each part4 file's own T_t keeps it at least `margin` rad below."""
    # (part4_two_sensors_kalman's pitch step is its reason to stay at 0.05 s:
    # test_kalman's hold test asserts the pitch step it flies.)
    assert node_params(load_scenario(scenario).params, "controller")["anti_windup_time"] == T_t
    own = figures(scenario)
    assert own.rate_at_end >= least_rate
    assert own.on_upper_stop == 0.0 and own.below_upper_stop > margin
    assert figures(scenario, anti_windup_time=ANTI_WINDUP_TIME).on_upper_stop > 1.0


@pytest.mark.parametrize("scenario", aw.UNSATURATED)
def test_the_other_scenarios_with_integral_action_never_saturate(scenario):
    """part2_pd, part2_travel_rate (the elevation PID's integrator) and part4_two_sensors:
    the motors never saturate, so the anti-windup never acts and every scheme flies
    them alike."""
    assert not aw.fly(scenario).saturated.any()
