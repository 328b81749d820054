"""Gain design and per-sample laws of heli_control, as plain math (no ROS): the lab's
Part II and III results, refusals that name the parameter, and the law's integrators
and anti-windup."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg

from heli_common.parameters import ParameterError
from heli_control import design as cd
from heli_control.laws import Law, affine_matrices, gains_for
from heli_plant.model import load_rig, part3_model, part4_model


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def lab(mode, **changes):
    return cd.ControllerConfig.from_mapping({"mode": mode, **changes})


# -- Part II ---------------------------------------------------------------------------------

def test_pd_gains_place_the_pitch_loop_at_omega0_and_zeta(rig):
    pd = cd.pd_gains(2.5, 1.0, rig.K1)
    assert pd.K_pp == pytest.approx(2.5**2 / rig.K1)
    assert pd.K_pd == pytest.approx(2 * 1.0 * 2.5 / rig.K1)
    # p/p_c = K1 K_pp / (s^2 + K1 K_pd s + K1 K_pp): critically damped at -2.5 (double).
    loop = control.tf([rig.K1 * pd.K_pp], [1, rig.K1 * pd.K_pd, rig.K1 * pd.K_pp])
    assert np.allclose(sorted(control.poles(loop).real), [-2.5, -2.5], atol=1e-6)
    assert np.allclose([p.real for p in pd.poles], [-2.5, -2.5], atol=1e-6)
    assert control.dcgain(loop) == pytest.approx(1.0)


def test_underdamped_pd_has_the_second_order_poles(rig):
    pd = cd.pd_gains(4.0, 0.5, rig.K1)
    assert np.allclose(np.abs(pd.poles), 4.0)
    assert np.allclose([-p.real / abs(p) for p in pd.poles], 0.5)


def test_travel_rate_gain_gives_rho_and_a_slower_outer_loop(rig):
    pd = cd.pd_gains(2.5, 1.0, rig.K1)
    tr = cd.travel_rate_gain(-0.5, rig.K3, pd)
    assert rig.K3 < 0
    assert tr.rho == pytest.approx(rig.K3 * -0.5)
    assert 0 < tr.rho < 2.5 / 3  # the outer loop several times slower than the pitch loop
    assert all(p.real < 0 for p in tr.poles)
    # The cascade's slowest pole is the outer loop's: of the order of -rho (the pitch
    # loop's lag moves it; lam_dot/lam_dot_c ~ rho/(s + rho) only roughly).
    slowest = max(p.real for p in tr.poles)
    assert -2 * tr.rho < slowest < -0.5 * tr.rho


@pytest.mark.parametrize("K_rp, words", [(0.5, "sign of K3"), (-20.0, "2*zeta*w0")])
def test_travel_rate_gain_is_refused_when_the_cascade_would_not_be_stable(rig, K_rp, words):
    pd = cd.pd_gains(2.5, 1.0, rig.K1)
    with pytest.raises(ParameterError, match="K_rp") as err:
        cd.travel_rate_gain(K_rp, rig.K3, pd)
    assert words in str(err.value)


def test_course_elevation_pid_is_stable(rig):
    pid = cd.elevation_pid(15.0, 5.0, 12.0, rig.K2)
    assert len(pid.poles) == 3 and all(p.real < 0 for p in pid.poles)
    # Closed loop e_ddot = K2 V_s~: characteristic s^3 + K2 K_ed s^2 + K2 K_ep s + K2 K_ei.
    assert np.allclose(np.poly(pid.poles), [1, rig.K2 * 12, rig.K2 * 15, rig.K2 * 5])


def test_elevation_pid_with_too_much_integral_is_refused(rig):
    with pytest.raises(ParameterError, match="K_ei=100"):
        cd.elevation_pid(15.0, 100.0, 12.0, rig.K2)
    with pytest.raises(ParameterError, match="K_ed=-1"):
        cd.elevation_pid(15.0, 5.0, -1.0, rig.K2)


@pytest.mark.parametrize("omega0, zeta, name", [(0.0, 1.0, "omega0"), (-2.0, 1.0, "omega0"),
                                                (2.5, 0.0, "zeta"), (2.5, math.nan, "zeta")])
def test_pd_refuses_nonpositive_omega0_and_zeta(rig, omega0, zeta, name):
    with pytest.raises(ParameterError, match=name):
        cd.pd_gains(omega0, zeta, rig.K1)


# -- Part III --------------------------------------------------------------------------------

def test_part3_model_comes_from_heli_plant_and_is_controllable(rig):
    A, B, C = part3_model(rig)
    assert np.allclose(B, [[0, 0], [0, rig.K1], [rig.K2, 0]])
    assert cd.controllability_rank(A, B) == 3


def test_lqr_gain_solves_the_riccati_equation_and_stabilizes(rig):
    A, B, C = part3_model(rig)
    Q, R = np.diag([90.0, 25.0, 90.0]), np.eye(2)
    d = cd.lqr(A, B, C, [90.0, 25.0, 90.0], [1.0, 1.0])
    S = scipy.linalg.solve_continuous_are(A, B, Q, R)
    assert np.allclose(d.K, np.linalg.solve(R, B.T @ S), atol=1e-8)
    assert d.controllability_rank == 3
    assert all(p.real < 0 for p in d.poles)
    assert np.allclose(sorted(np.linalg.eigvals(A - B @ d.K), key=lambda z: (z.real, z.imag)),
                       d.poles)


def test_feed_forward_makes_the_outputs_follow_the_references(rig):
    """P = [C (B K - A)^-1 B]^-1: the closed loop x_dot = (A - B K) x + B P r has DC gain
    I from r = [p_c, e_dot_c] to y = C x."""
    A, B, C = part3_model(rig)
    d = cd.lqr(A, B, C, [90.0, 25.0, 90.0], [1.0, 1.0])
    loop = control.ss(A - B @ d.K, B @ d.P, C, 0)
    assert np.allclose(control.dcgain(loop), np.eye(2), atol=1e-9)


def test_integral_design_augments_the_model_and_feeds_forward_the_lab_columns(rig):
    A, B, C = part3_model(rig)
    d = cd.lqr(A, B, C, [90.0, 25.0, 90.0, 50.0, 40.0], [1.0, 1.0], integral=True)
    assert d.K.shape == (2, 5)
    assert d.controllability_rank == 5
    K = d.K
    assert np.allclose(d.P, [[K[0, 0], K[0, 2]], [K[1, 0], K[1, 2]]])
    A_a, B_a = cd.integral_model(A, B, C)
    assert np.allclose(A_a[3:, :3], C) and np.allclose(B_a[3:], 0)
    assert all(p.real < 0 for p in d.poles)
    # python-control's integral_action is the LQR of that augmented model
    K_a, _, _ = control.lqr(A_a, B_a, np.diag([90.0, 25.0, 90.0, 50.0, 40.0]), np.eye(2))
    assert np.allclose(d.K, K_a, rtol=0, atol=1e-12 * np.abs(K_a).max())


def fly_linear(design, r, disturbance, samples: int = 15000):
    """The production law (heli_control.laws.Law) flown on the exact ZOH discretization of
    the linear Part IV model, x_(k+1) = Phi x_k + Gamma (u_k + d), u = [V_s - V_s*, V_d]
    with a constant input disturbance d (a wrong V_s*, a V_d offset). Returns the state
    after `samples` samples and whether the law ever saturated."""
    A, B = part4_model(design.rig)
    T = design.rig.params.sample_time
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((2, 8))]]) * T)
    Phi, Gamma = E[:6, :6], E[:6, 6:]
    law = Law(gains_for(design))
    x = np.zeros(6)
    saturated = False
    for k in range(samples):
        v_s, v_d = law.step(tuple(x), r, k * int(round(T * 1e9)))
        saturated |= law.saturated
        x = Phi @ x + Gamma @ (np.array([v_s - design.V_s_star, v_d]) + disturbance)
    return x, saturated


def part3_loop_eigenvalues(design) -> np.ndarray:
    """eig of the sampled closed loop of the Part III model and the law's gains,
    computed here from K: x3 = [p, p_dot, e_dot], u = -K_x x3 - K_z z (+ P r),
    z_(k+1) = z_k + T C x3_k (gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c)."""
    A, B, C = part3_model(design.rig)
    T = design.rig.params.sample_time
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((2, 5))]]) * T)
    Phi, Gamma = E[:3, :3], E[:3, 3:]
    K = design.lqr.K
    loop = np.block([[Phi - Gamma @ K[:, :3], -Gamma @ K[:, 3:]],
                     [T * C, np.eye(2)]])
    return np.linalg.eigvals(loop)


R_STEP = (0.05, 0.05, 0.0, 0.0)  # p_c = 0.05 rad, e_dot_c = 0.05 rad/s: within +-5 V
DISTURBANCE = np.array([-0.4, 0.1])  # V of thrust and of difference missing


def test_integral_action_removes_the_stationary_error_of_a_constant_disturbance(rig):
    """The law that flies, on the sampled linear model with a constant input disturbance:
    with integral action p -> p_c and e_dot -> e_dot_c, and the sampled loop's
    eigenvalues are inside the unit circle; the LQR without it stays off."""
    integ = cd.design_controller(rig, lab("lqr_integral"))
    assert np.max(np.abs(part3_loop_eigenvalues(integ))) < 1.0
    x, saturated = fly_linear(integ, R_STEP, DISTURBANCE)
    assert not saturated
    assert x[0] == pytest.approx(0.05, abs=1e-6) and x[3] == pytest.approx(0.05, abs=1e-6)
    plain = cd.design_controller(rig, lab("lqr"))
    x, _ = fly_linear(plain, R_STEP, DISTURBANCE)
    assert abs(x[0] - 0.05) > 0.005 or abs(x[3] - 0.05) > 0.005


def test_integral_gains_of_the_wrong_sign_are_caught(rig):
    """The checks above fail for integral gains of the wrong sign: the sampled loop has
    an eigenvalue outside the unit circle (as s = log(z)/T, Re = +0.39 rad/s) and the
    flown law does not bring y to r."""
    from dataclasses import replace

    integ = cd.design_controller(rig, lab("lqr_integral"))
    K = integ.lqr.K.copy()
    K[:, 3:] *= -1.0
    flipped = replace(integ, lqr=replace(integ.lqr, K=K))
    z = part3_loop_eigenvalues(flipped)
    s = np.log(z.astype(complex)) / rig.params.sample_time
    assert np.max(np.abs(z)) > 1.0
    assert np.max(s.real) == pytest.approx(0.39, abs=0.01)
    x, _ = fly_linear(flipped, R_STEP, DISTURBANCE, samples=5000)
    assert not (abs(x[0] - 0.05) < 1e-3 and abs(x[3] - 0.05) < 1e-3)


@pytest.mark.parametrize("Q, R, words", [
    ([90.0, 25.0], [1.0, 1.0], "Q has 2 entries; needs 3"),
    ([90.0, -1.0, 90.0], [1.0, 1.0], "Q must be positive semi-definite"),
    ([1, 2, 0, 0, 1, 0, 0, 0, 1], [1.0, 1.0], "Q must be symmetric"),
    ([90.0, math.inf, 90.0], [1.0, 1.0], "Q="),
    ([90.0, 25.0, 90.0], [1.0, 0.0], "R must be positive definite"),
    ([90.0, 25.0, 90.0], [1.0, 2.0, 3.0], "R has 3 entries"),
    ([0.0, 0.0, 0.0], [1.0, 1.0], "Q"),
    ([90.0, 25.0, 0.0], [1.0, 1.0], "Q"),
])
def test_lqr_refuses_bad_weights_naming_the_parameter(rig, Q, R, words):
    A, B, C = part3_model(rig)
    with pytest.raises(ParameterError) as err:
        cd.lqr(A, B, C, Q, R)
    assert words in str(err.value)


def test_a_whole_design_per_mode_with_the_lab_tunings(rig):
    for mode, n_poles in (("pd", 5), ("travel_rate", 6), ("lqr", 3), ("lqr_integral", 5)):
        d = cd.design_controller(rig, lab(mode))
        assert d.mode == mode
        assert len(d.poles) == n_poles and all(p.real < 0 for p in d.poles)
        assert d.V_s_star == pytest.approx(6.6)
    assert cd.design_controller(rig, lab("lqr_integral")).lqr.Q.shape == (5, 5)


def test_the_controllers_belief_of_v_s0_sets_the_constants_it_designs_with(rig):
    d = cd.design_controller(rig, lab("lqr", v_s0=7.0))
    other = rig.with_params(v_s0=7.0)
    assert d.V_s_star == pytest.approx(7.0)
    assert d.rig.K1 == pytest.approx(other.K1) and d.rig.K1 != pytest.approx(rig.K1)


def test_design_refuses_unknown_mode_and_anti_windup(rig):
    with pytest.raises(ParameterError, match="mode='hover'"):
        cd.design_controller(rig, lab("lqr").with_changes(mode="hover"))
    with pytest.raises(ParameterError, match="anti_windup"):
        cd.design_controller(rig, lab("lqr", anti_windup="clamp"))
    with pytest.raises(ParameterError, match="anti_windup_time"):
        cd.design_controller(rig, lab("lqr_integral", anti_windup_time=0.0005))


# -- the per-sample law ---------------------------------------------------------------------

def six(p=0.0, pd=0.0, e=0.0, ed=0.0, lam=0.0, ld=0.0):
    return (p, pd, e, ed, lam, ld)


def test_lqr_law_is_u_equals_P_r_minus_K_x_plus_the_equilibrium(rig):
    d = cd.design_controller(rig, lab("lqr"))
    law = Law(gains_for(d))
    x = six(0.05, -0.1, 0.3, 0.02, 1.0, 0.1)
    r = (0.1, 0.05, 0.0, 0.0)
    v_s, v_d = law.step(x, r, 0)
    u = d.lqr.P @ np.array(r[:2]) - d.lqr.K @ np.array([x[0], x[1], x[3]])
    assert not law.saturated
    assert v_s == pytest.approx(d.V_s_star + u[0], abs=1e-12)
    assert v_d == pytest.approx(u[1], abs=1e-12)


def test_pd_and_travel_rate_laws(rig):
    d = cd.design_controller(rig, lab("pd"))
    law = Law(gains_for(d))
    v_s, v_d = law.step(six(p=0.02, pd=0.1, e=-0.05, ed=0.01), (0.1, 0, 0, 0.0), 0)
    assert v_d == pytest.approx(d.pd.K_pp * (0.1 - 0.02) - d.pd.K_pd * 0.1)
    assert v_s == pytest.approx(6.6 + 15 * 0.05 - 12 * 0.01)
    d = cd.design_controller(rig, lab("travel_rate"))
    law = Law(gains_for(d))
    _, v_d = law.step(six(p=0.02, ld=0.1), (0.0, 0, 0.3, 0.0), 0)
    p_c = -0.5 * (0.3 - 0.1)
    assert v_d == pytest.approx(d.pd.K_pp * (p_c - 0.02))


def test_integral_states_integrate_the_held_error_exactly_per_sample(rig):
    d = cd.design_controller(rig, lab("lqr_integral"))
    law = Law(gains_for(d))
    dt_ns = 2_000_000
    x, r = six(p=0.01, ed=0.03), (0.0, 0.05, 0.0, 0.0)
    for k in range(101):
        law.step(x, r, k * dt_ns)
    # 100 intervals of 2 ms with gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c held.
    assert law.z == pytest.approx([100 * 0.002 * 0.01, 100 * 0.002 * (0.03 - 0.05)], abs=1e-15)


def test_elevation_pid_integrates_the_elevation_error(rig):
    law = Law(gains_for(cd.design_controller(rig, lab("pd"))))
    for k in range(11):
        law.step(six(e=-0.1), (0, 0, 0, 0.0), k * 2_000_000)
    assert law.z == pytest.approx([10 * 0.002 * 0.1])


def test_each_motor_is_clipped_at_v_max(rig):
    law = Law(gains_for(cd.design_controller(rig, lab("lqr"))))
    v_s, v_d = law.step(six(), (0.0, 2.0, 0.0, 0.0), 0)  # asks ~19 V more thrust
    assert law.saturated
    assert law.demand[0] > 10
    assert (v_s + v_d) / 2 == pytest.approx(5.0) and (v_s - v_d) / 2 == pytest.approx(5.0)


def test_back_calculation_keeps_the_integrators_from_winding_up(rig):
    """Under a demand the motors cannot meet, the integrator without anti-windup grows
    until its share alone spans the motors' range (laws.py's bound); with
    back-calculation it settles where the law asks just a little more than the motors
    give, within a few tracking times T_t."""
    finals = {}
    T_t = cd.ANTI_WINDUP_TIME
    for scheme in ("back_calculation", "none"):
        law = Law(gains_for(cd.design_controller(rig, lab("lqr_integral", anti_windup=scheme))))
        history = []
        for k in range(30001):  # 60 s (30 T_t) of a 1 rad/s climb the rig never makes
            law.step(six(), (0.0, 1.0, 0.0, 0.0), k * 2_000_000)
            history.append(law.z[1])
        finals[scheme] = (history, law.demand[0])
    wound, demand_wound = finals["none"]
    held, demand_held = finals["back_calculation"]
    design = cd.design_controller(rig, lab("lqr_integral"))
    k15 = -gains_for(design).G[0, 1]
    bound = (2 * rig.params.v_max + design.V_s_star) / k15
    assert wound[1000] == pytest.approx(-2.0, rel=1e-3) and 2.0 < bound  # -1 rad/s for 2 s
    assert wound[-1] == pytest.approx(-bound, rel=1e-12)  # then bounded
    assert abs(held[-1] - held[-500]) < 1e-6  # settled
    assert demand_wound > 2 * rig.params.v_max + k15 * T_t
    # Settled where the pull-back balances the e_dot error of 1 rad/s:
    # (1/T_t) excess / k15 = 1, so the law asks k15 T_t more than the 10 V.
    assert demand_held - 10.0 == pytest.approx(k15 * T_t * 1.0, rel=1e-3)


def test_new_gains_carry_the_integral_contribution_over(rig):
    law = Law(gains_for(cd.design_controller(rig, lab("lqr_integral"))))
    for k in range(200):
        law.step(six(p=0.02, ed=-0.05), (0.0, 0.0, 0.0, 0.0), k * 2_000_000)
    before = law.gains.G @ np.array(law.z)
    law.swap(gains_for(cd.design_controller(rig, lab("lqr_integral",
                                                     Q=[90, 25, 90, 200, 10]))))
    after = law.gains.G @ np.array(law.z)
    assert np.allclose(before, after)
    law.swap(gains_for(cd.design_controller(rig, lab("pd"))))
    assert law.z == [0.0]  # another mode starts its integrator from zero


def test_affine_form_of_the_integral_design(rig):
    d = cd.design_controller(rig, lab("lqr_integral"))
    M = affine_matrices(d)
    assert np.allclose(M["G"], -d.lqr.K[:, 3:])
    assert np.allclose(M["Fx"][:, [0, 1, 3]], -d.lqr.K[:, :3])
    assert np.allclose(M["Fr"][:, :2], d.lqr.P)


# -- `heli design` --------------------------------------------------------------------------

def test_design_report_has_the_keys_of_each_mode(rig):
    from heli_analysis.design import controller_section

    assert controller_section(rig, {"sim": {}}) is None
    lqr = controller_section(rig, {"controller": {"mode": "lqr"}})
    assert {"mode", "K", "P", "closed_loop_poles", "controllability_rank"} <= set(lqr)
    assert lqr["controllability_rank"] == 3
    assert all(len(p) == 2 and p[0] < 0 for p in lqr["closed_loop_poles"])
    integ = controller_section(rig, {"controller": {"mode": "lqr_integral"}})
    K = np.array(integ["K"])
    assert K.shape == (2, 5) and np.allclose(integ["P"], K[:, [0, 2]])
    pd = controller_section(rig, {"controller": {"mode": "pd"}})
    assert pd["K_pp"] == pytest.approx(2.5**2 / rig.K1) and "K" not in pd
    tr = controller_section(rig, {"controller": {"mode": "travel_rate", "K_rp": -0.5}})
    assert tr["rho"] == pytest.approx(rig.K3 * -0.5) and tr["K_rp"] == -0.5
    import json
    json.dumps([lqr, integ, pd, tr])
    assert integ == cd.design_controller(rig, lab("lqr_integral")).as_dict()


def test_design_report_refuses_a_bad_design_with_the_reason(rig):
    from heli_analysis.design import DesignError, controller_section

    with pytest.raises(DesignError, match="Q must be positive semi-definite"):
        controller_section(rig, {"controller": {"mode": "lqr", "Q": [90, -1, 90]}})
