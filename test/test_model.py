"""The rig model against the lab: closed forms, linearization, signs, stops, sensors."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heli_plant.encoder import Encoders
from heli_plant.model import (
    Rig,
    RigConfigError,
    RigParameters,
    load_rig,
    output_matrix,
    part3_model,
    part4_model,
)
from heli_plant.plant import SimulatedRig, rk4_reference, rk4_step, saturate_motors


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def test_the_rig_file_is_the_lab_rig(rig):
    p = rig.params
    assert (p.g, p.l_c, p.l_h, p.l_p, p.m_c, p.m_p, p.v_s0) == (9.81, 0.46, 0.66, 0.175,
                                                                 1.92, 0.72, 6.6)
    assert p.counts_per_rev == (4096, 4096, 8192)
    assert p.sample_time == 0.002


def test_constants_follow_the_closed_forms_of_the_lab(rig):
    p = rig.params
    J_p = 2 * p.m_p * p.l_p**2
    J_e = p.m_c * p.l_c**2 + 2 * p.m_p * p.l_h**2
    J_l = p.m_c * p.l_c**2 + 2 * p.m_p * (p.l_h**2 + p.l_p**2)
    L2 = p.g * (p.m_c * p.l_c - 2 * p.m_p * p.l_h)
    K_f = -L2 / (p.l_h * p.v_s0)
    assert rig.J_p == pytest.approx(J_p) and rig.J_e == pytest.approx(J_e)
    assert rig.J_lambda == pytest.approx(J_l)
    assert rig.K_f == pytest.approx(K_f)
    assert rig.K1 == pytest.approx(K_f * p.l_p / J_p)
    assert rig.K2 == pytest.approx(K_f * p.l_h / J_e)
    assert rig.K3 == pytest.approx(-K_f * p.l_h * p.v_s0 / J_l)
    # Identification: the measured hover voltage is the equilibrium.
    assert rig.V_s_star == pytest.approx(p.v_s0)
    assert rig.L2 + rig.L3 * rig.V_s_star == pytest.approx(0.0, abs=1e-12)
    # Known values of this rig (hand computed from docs/model.md).
    assert rig.K_f == pytest.approx(0.15135, rel=1e-4)
    assert rig.K1 == pytest.approx(0.60056, rel=1e-4)
    assert rig.K3 == pytest.approx(-0.61174, rel=1e-4)


def test_linearization_from_the_nonlinear_model_matches_K1_K2_K3(rig):
    A, B = rig.linearize()
    expected_A = np.zeros((6, 6))
    expected_A[0, 1] = expected_A[2, 3] = expected_A[4, 5] = 1.0
    expected_A[5, 0] = rig.K3
    expected_B = np.zeros((6, 2))
    expected_B[1, 1] = rig.K1
    expected_B[3, 0] = rig.K2
    np.testing.assert_allclose(A, expected_A, atol=1e-8)
    np.testing.assert_allclose(B, expected_B, atol=1e-8)


def test_part3_and_part4_matrices_are_the_labs(rig):
    A, B, C = part3_model(rig)
    np.testing.assert_allclose(A, [[0, 1, 0], [0, 0, 0], [0, 0, 0]], atol=1e-9)
    np.testing.assert_allclose(B, [[0, 0], [0, rig.K1], [rig.K2, 0]], atol=1e-9)
    np.testing.assert_array_equal(C, [[1, 0, 0], [0, 0, 1]])
    A4, B4 = part4_model(rig)
    assert A4.shape == (6, 6) and B4.shape == (6, 2)
    np.testing.assert_array_equal(output_matrix(["elevation", "travel"]),
                                  [[0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 1, 0]])
    with pytest.raises(ValueError, match="yaw"):
        output_matrix(["yaw"])


def test_a_rig_with_another_hover_voltage_has_a_weaker_rotor(rig):
    other = rig.with_params(v_s0=7.0)
    assert other.V_s_star == pytest.approx(7.0)
    assert other.K_f == pytest.approx(rig.K_f * 6.6 / 7.0)


def _run(plant, v_s, v_d, seconds):
    for _ in range(int(round(seconds / plant.dt))):
        plant.step(v_s, v_d)
    return plant.x


def test_the_level_rig_at_the_hover_voltage_stays_at_rest(rig):
    plant = SimulatedRig(rig, quantize=False)
    x = _run(plant, rig.V_s_star, 0.0, 10.0)
    assert max(abs(v) for v in x) < 1e-9


def test_positive_voltage_difference_raises_pitch(rig):
    plant = SimulatedRig(rig, quantize=False)
    x = _run(plant, rig.V_s_star, 0.5, 0.2)
    assert x[0] > 0 and x[1] > 0


def test_positive_pitch_with_thrust_drives_travel_negative(rig):
    assert rig.K3 < 0
    plant = SimulatedRig(rig, x0=[0.1, 0, 0, 0, 0, 0], quantize=False)
    x = _run(plant, rig.V_s_star, 0.0, 0.5)
    assert x[5] < 0 and x[4] < 0


def test_small_motions_follow_the_linearized_model(rig):
    # A 0.3 V pitch kick for 0.2 s: p(t) = K1 dV t^2 / 2 while it acts, and travel
    # follows lam'' = K3 p. The nonlinear sim agrees with the linear prediction.
    dt, T, dv = rig.params.sample_time, 0.2, 0.3
    plant = SimulatedRig(rig, quantize=False)
    _run(plant, rig.V_s_star, dv, T)
    p_lin = rig.K1 * dv * T**2 / 2
    assert plant.x[0] == pytest.approx(p_lin, rel=1e-6)
    lam_lin = rig.K3 * rig.K1 * dv * T**4 / 24
    assert plant.x[4] == pytest.approx(lam_lin, rel=1e-2)
    # Elevation: e'' = K2 dVs from rest, exact in the linear model at e = p = 0 ...
    plant = SimulatedRig(rig, quantize=False)
    _run(plant, rig.V_s_star + 0.5, 0.0, T)
    assert plant.x[2] == pytest.approx(rig.K2 * 0.5 * T**2 / 2, rel=1e-3)
    del dt


@given(x=st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
       v_s=st.floats(-10.0, 10.0), v_d=st.floats(-10.0, 10.0),
       dt=st.sampled_from([0.002, 0.001, 0.0005, 0.01]))
@settings(max_examples=300, deadline=None)
def test_the_simulators_rk4_step_is_the_textbook_one_bit_for_bit(x, v_s, v_d, dt):
    """The simulator's inner loop (heli_plant.plant.rk4 over model.derivatives) computes
    what RK4 over Rig.derivatives computes, float for float (a lockstep bag depends on
    it)."""
    rig = load_rig()
    fast, slow = rk4_step(rig, x, v_s, v_d, dt), rk4_reference(rig, x, v_s, v_d, dt)
    assert [v.hex() for v in fast] == [v.hex() for v in slow]


@given(xs=st.lists(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), min_size=1,
                   max_size=5),
       v_s=st.floats(-10.0, 10.0), v_d=st.floats(-10.0, 10.0))
@settings(max_examples=100, deadline=None)
def test_one_rk4_step_and_stops_over_arrays_of_designs_are_the_scalar_ones_per_design(
        xs, v_s, v_d):
    """The offline engine's batch steps arrays of designs with the simulator's own rk4
    and apply_stops: each design's result is its scalar step, float for float."""
    import numpy as np

    from heli_plant.plant import apply_stops, rk4

    rigs = [load_rig(v_s0=6.0 + 0.3 * i) for i in range(len(xs))]
    limits = rigs[0].params.pitch_limits, rigs[0].params.elevation_limits
    terms = tuple(np.array([r.terms for r in rigs]).T.copy())
    arrays = rk4([np.array(col) for col in zip(*xs)], v_s, v_d, 0.01, terms, np.cos, np.sin)
    apply_stops(arrays, *limits)
    for i, (x, rig) in enumerate(zip(xs, rigs)):
        one = rk4([np.float64(v) for v in x], v_s, v_d, 0.01, rig.terms, np.cos, np.sin)
        apply_stops(one, *limits)
        assert [float(a[i]).hex() for a in arrays] == [float(v).hex() for v in one]


def test_mechanical_stops_hold_inelastically(rig):
    lo_p, hi_p = rig.params.pitch_limits
    lo_e, hi_e = rig.params.elevation_limits
    plant = SimulatedRig(rig, quantize=False)
    _run(plant, rig.V_s_star, 10.0, 1.0)  # V_d saturates, pitch runs into the stop
    assert plant.x[0] == pytest.approx(hi_p) and plant.x[1] == 0.0
    plant = SimulatedRig(rig, quantize=False)
    _run(plant, 10.0, 0.0, 5.0)  # full thrust: up to the upper stop and held there
    assert plant.x[2] == pytest.approx(hi_e) and plant.x[3] == 0.0
    plant = SimulatedRig(rig, quantize=False)
    _run(plant, 0.0, 0.0, 3.0)  # motors off: falls onto the lower stop and rests
    assert plant.x[2] == pytest.approx(lo_e) and plant.x[3] == 0.0
    assert lo_p == pytest.approx(math.radians(-32))


def test_each_motor_saturates_at_five_volts(rig):
    assert saturate_motors(14.0, 0.0, 5.0) == (5.0, 5.0)
    assert saturate_motors(6.0, 8.0, 5.0) == (5.0, -1.0)
    plant = SimulatedRig(rig, quantize=False)
    plant.step(20.0, -20.0)
    s = plant.sample()
    assert (s.v_f, s.v_b) == (0.0, 5.0)


def test_encoders_quantize_to_their_counts(rig):
    plant = SimulatedRig(rig, x0=[0.1234, 0, 0.05, 0, 1.0, 0])
    s = plant.sample()
    res = Encoders.of_rig(rig).resolution
    assert s.angles[0] / res[0] == pytest.approx(round(s.angles[0] / res[0]), abs=1e-9)
    assert abs(s.angles[0] - 0.1234) <= res[0] / 2
    # The elevation encoder counts from the lower stop.
    lo = rig.params.elevation_limits[0]
    n = (s.angles[1] - lo) / res[1]
    assert n == pytest.approx(round(n), abs=1e-9)
    assert abs(s.angles[2] - 1.0) <= res[2] / 2


def test_rates_are_the_filtered_derivative_of_the_angles(rig):
    # A constant pitch rate of 0.5 rad/s: the rate filter 50 s/(s+50) settles to it
    # with time constant 20 ms; after 0.2 s (10 time constants) within quantization.
    plant = SimulatedRig(rig, x0=[-0.3, 0.5, 0, 0, 0, 0], quantize=False)
    rates = []
    for _ in range(100):
        plant.step(0.0, 0.0)  # no V_d: no pitch torque, the pitch rate stays 0.5
        rates.append(plant.sample().rates[0])
    assert plant.x[1] == pytest.approx(0.5)
    assert rates[-1] == pytest.approx(0.5, rel=1e-3)
    # First-order rise: after one time constant (10 samples), 1 - 1/e of the way.
    assert rates[9] == pytest.approx(0.5 * (1 - math.exp(-1)), rel=0.1)


def test_noise_is_seeded_and_reproducible(rig):
    def run(seed):
        plant = SimulatedRig(rig, noise_std=(1e-3, 1e-3, 1e-3), seed=seed)
        out = []
        for _ in range(50):
            plant.step(rig.V_s_star, 0.0)
            out.append(plant.sample().angles)
        return out
    assert run(3) == run(3)
    assert run(3) != run(4)


def test_bad_rig_values_are_refused_by_name(tmp_path):
    with pytest.raises(RigConfigError, match="m_p"):
        RigParameters(m_p=-1.0)
    with pytest.raises(RigConfigError, match="pitch_limits_deg"):
        RigParameters(pitch_limits_deg=(10.0, 32.0))
    with pytest.raises(RigConfigError, match="cannot read"):
        load_rig(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("rig: [1, 2")
    with pytest.raises(RigConfigError, match="not valid YAML"):
        load_rig(bad)
    bad.write_text("rig:\n  l_c: 0.46\n  colour: red\n")
    with pytest.raises(RigConfigError, match="colour"):
        load_rig(bad)
    assert isinstance(Rig(), Rig)


def test_bad_initial_state_and_voltages_are_refused(rig):
    with pytest.raises(ValueError, match="six finite"):
        SimulatedRig(rig, x0=[0, 0, float("nan"), 0, 0, 0])
    plant = SimulatedRig(rig)
    with pytest.raises(ValueError, match="finite"):
        plant.step(float("nan"), 0.0)
    assert plant.seq == 0


def test_measured_inertias_replace_the_point_masses_and_move_k1_k2_k3_alone(rig):
    measured = rig.with_params(J_p=0.05, J_e=1.1, J_lambda=1.2)
    assert (measured.J_p, measured.J_e, measured.J_lambda) == (0.05, 1.1, 1.2)
    assert measured.K1 == pytest.approx(rig.L1 / 0.05)
    assert measured.K2 == pytest.approx(rig.L3 / 1.1)
    assert measured.K3 == pytest.approx(rig.L2 / 1.2)
    assert (measured.K_f, measured.V_s_star) == (rig.K_f, rig.V_s_star)  # the hover too
    with pytest.raises(RigConfigError, match="J_e=-1.0 must be a finite number > 0"):
        RigParameters(J_e=-1.0)


def test_an_overlay_is_its_base_with_its_own_keys_on_top(tmp_path, rig):
    from heli_plant.model import default_rig_file

    base = tmp_path / "base.yaml"
    base.write_text(default_rig_file().read_text())
    (tmp_path / "identified").mkdir()
    overlay = tmp_path / "identified" / "overlay.yaml"
    overlay.write_text("base: ../base.yaml\nrig:\n  v_s0: 7.1\n  J_p: 0.05\n")
    over = load_rig(overlay)
    assert over.params == RigParameters(**{**vars(rig.params), "v_s0": 7.1, "J_p": 0.05})
    assert load_rig(overlay, v_s0=7.3).params.v_s0 == 7.3  # overrides still win
    loop = tmp_path / "loop.yaml"
    loop.write_text("base: loop.yaml\nrig: {}\n")
    with pytest.raises(RigConfigError, match="in a loop"):
        load_rig(loop)
    missing = tmp_path / "orphan.yaml"
    missing.write_text("base: nowhere.yaml\nrig: {v_s0: 7.0}\n")
    with pytest.raises(RigConfigError, match="orphan.yaml: base: .*nowhere.yaml: cannot read"):
        load_rig(missing)
