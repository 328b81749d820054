"""The rig's optional unmodeled dynamics (docs/model.md, "Unmodeled dynamics"): motor
lag, viscous friction and a transport delay, each off by default, each doing what its
equation says, and what they do to the two-sensor case."""

from __future__ import annotations

import math

import pytest

from heli_offline import unmodeled
from heli_plant.model import RigConfigError, RigParameters, load_rig
from heli_plant.plant import SimulatedRig

RIG = load_rig()
T = RIG.params.sample_time


def test_the_lab_model_is_the_default_each_option_off():
    p = RigParameters()
    assert p.friction == (0.0, 0.0, 0.0) and p.motor_time_constant == 0.0
    assert p.delay_samples == 0
    assert RIG.params == p


def fly(rig, v_s, v_d, samples, x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)):
    plant = SimulatedRig(rig, x0, quantize=False)
    states = [tuple(plant.x)]
    for _ in range(samples):
        plant.step(v_s, v_d)
        states.append(tuple(plant.x))
    return plant, states


def test_a_transport_delay_of_d_samples_shifts_the_response_by_d_samples():
    d = 7
    _, plain = fly(RIG, 6.6, 0.4, 200)
    _, late = fly(RIG.with_params(delay_samples=d), 6.6, 0.4, 200 + d)
    # Level at first: the motors get 0 V for d samples, so the rig drops, then the same
    # voltages act; compare the pitch, which gravity does not move.
    for k in range(200):
        assert late[k + d][0] == pytest.approx(plain[k][0], abs=1e-15)
        assert late[k + d][1] == pytest.approx(plain[k][1], abs=1e-15)


def test_a_motor_lag_follows_its_voltage_as_one_minus_exp_of_minus_t_over_tau():
    tau = 0.05
    plant, _ = fly(RIG.with_params(motor_time_constant=tau), 2.0, 0.0, 25)
    t = 25 * T
    expected = 1.0 * (1.0 - math.exp(-t / tau))  # each motor's 1 V step
    assert plant.motors[0] == pytest.approx(expected, rel=1e-7)  # RK4 at h/tau = 0.04
    assert plant.motors[1] == pytest.approx(expected, rel=1e-7)


def test_viscous_friction_decays_a_free_pitch_rate_as_exp_of_minus_b_t_over_j():
    b = 0.01
    rig = RIG.with_params(friction=(b, 0.0, 0.0))
    # Level, the hover voltage held, no difference: only friction acts on the pitch.
    _, states = fly(rig, RIG.V_s_star, 0.0, 500, x0=(0.0, 0.2, 0.0, 0.0, 0.0, 0.0))
    t = 500 * T
    assert states[-1][1] == pytest.approx(0.2 * math.exp(-b * t / rig.J_p), rel=1e-9)


@pytest.mark.parametrize("change, words", [
    ({"friction": (0.0, -0.1, 0.0)}, "friction=[0.0, -0.1, 0.0] must be three numbers >= 0"),
    ({"friction": (0.1, 0.1)}, "friction=[0.1, 0.1] must be three numbers"),
    ({"motor_time_constant": -0.01}, "motor_time_constant=-0.01 must be a number >= 0"),
    ({"delay_samples": 1.5}, "delay_samples=1.5 must be a whole number >= 0"),
    ({"delay_samples": -1}, "delay_samples=-1 must be a whole number >= 0"),
])
def test_bad_unmodeled_dynamics_are_refused_naming_the_value(change, words):
    with pytest.raises(RigConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        RIG.with_params(**change)


@pytest.fixture(scope="module")
def two_sensor_runs():
    return {label: unmodeled.holdability(unmodeled.fly("part4_two_sensors", plant_rig=rig))
            for label, rig in unmodeled.CASES}


def test_no_unmodeled_dynamics_makes_the_two_sensor_pitch_unholdable(two_sensor_runs):
    """The lab found the pitch unholdable with y = [e, travel]. In the simulator none of
    the options reproduces that at the values tried (motor lag up to 100 ms, friction,
    delays up to 25 samples): the pitch stays within 0.2 rad of its reference, never on
    a stop; instead, in every case as with the lab's model, the rig drifts up to its
    upper elevation stop (the gravity error 6.6 (1 - cos e) V that the slow R = 250
    gains cannot hold) and stays there more than 14 s."""
    for label, run in two_sensor_runs.items():
        assert run.on_pitch_stop == 0.0, label
        assert run.pitch_error < 0.21, label
        assert run.on_upper_stop > 14.0, label
