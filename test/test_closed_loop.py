"""The controllers on the nonlinear simulator, in lockstep: the scenario's nodes flown
by the offline engine (the plain objects the Simulator and Controller nodes run, in
the lockstep graph's order, with a scripted reference). The lab's findings are the
assertions: PD pitch steps follow the second-order response, the LQRs track, integral
action removes the stationary error a V_s0 mismatch leaves, and anti-windup keeps
saturation from flying the rig into its stop."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from heli_common.scenario import NodeSpec, Scenario
from heli_control.design import design_controller
from heli_offline import engine, graph
from heli_plant.encoder import Encoders
from heli_plant.model import load_rig

DT = 0.002
#: The rig resting on its lower stop before take-off (clamped onto the stop).
ON_LOWER_STOP = [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]
LEVEL = [0.0] * 6
#: The lab's elevation-rate step (Part III.3).
PART3_STEP = ["elevation_rate step 7.0 9.0 0.5"]
#: A reference of all zeros for the whole run.
NO_STEP = ["pitch hold 0.0 inf 0.0"]
NODES = [NodeSpec("heli_plant", "sim", "sim"),
         NodeSpec("heli_control", "controller", "controller"),
         NodeSpec("heli_joystick", "reference", "reference")]


@dataclass
class Flight:
    t: np.ndarray
    x: np.ndarray  # true states, one row per sample
    v_f: np.ndarray  # applied over the sample before (measurement)
    v_b: np.ndarray
    controller: dict

    def window(self, t0: float, t1: float) -> np.ndarray:
        return (self.t >= t0) & (self.t < t1)

    def at(self, t: float) -> np.ndarray:
        return self.x[int(np.searchsorted(self.t, t - 1e-9))]


def fly(mode: str, profile: list[str], duration: float, x0=LEVEL,
        true_v_s0: float | None = None, **controller_params) -> Flight:
    """The loop for `duration` s of sim time from x0, the scripted reference flying
    `profile` (the reference node's segments); true_v_s0: the simulated rig's hover
    voltage, where the controller believes its own (v_s0 among controller_params)."""
    sim = {"mode": "lockstep", "initial_state": [float(v) for v in x0]}
    if true_v_s0 is not None:
        sim["v_s0"] = float(true_v_s0)
    scenario = Scenario(Path(f"closed_loop_{mode}.yaml"), NODES, "lockstep", duration,
                        params={"sim": sim, "controller": {"mode": mode, **controller_params},
                                "reference": {"profile": profile}})
    flight = engine.fly(graph.build(scenario))
    ctl = flight.graph.controller
    measured = np.asarray(flight.measured)
    info = {"design": design_controller(ctl.rig, ctl.config),
            "saturated_samples": int(np.count_nonzero(flight.saturated))}
    t = (np.asarray(flight.t_ns) - flight.t_ns[0]) * 1e-9
    return Flight(t=t, x=np.asarray(flight.truth), v_f=measured[:, 6], v_b=measured[:, 7],
                  controller=info)


def second_order_step(t: np.ndarray, omega0: float, zeta: float) -> np.ndarray:
    """Unit step response of w0^2 / (s^2 + 2 zeta w0 s + w0^2) (zeta = 1 or not)."""
    t = np.maximum(t, 0.0)
    if abs(zeta - 1.0) < 1e-9:
        return 1.0 - (1.0 + omega0 * t) * np.exp(-omega0 * t)
    import control
    _, y = control.step_response(control.tf([omega0**2], [1, 2 * zeta * omega0, omega0**2]), t)
    return y


# -- Part II: pitch PD ---------------------------------------------------------------------

def test_pd_pitch_steps_follow_the_second_order_response():
    """Small pitch steps (+0.1 rad at 0.5 s, back to 0 at 4 s) follow
    p/p_c = w0^2/(s^2 + 2 zeta w0 s + w0^2), w0 = 2.5, zeta = 1 (II.1 of the lab, docs/control.md).

    Tolerance 3 mrad (3 % of the step), from what the ideal response leaves out:
    the rig's rates come through the filter 50/(s+50), whose lag on p_dot shifts the
    linear response by at most 1.5 % of the step (computed below from the linear model
    with the filter); the encoder resolves 1.53 mrad; the pitch dynamics are otherwise
    linear (J_p p'' = L1 V_d) and the 1 V asked stays far from the +-5 V saturation."""
    rig = load_rig()
    omega0, zeta, step = 2.5, 1.0, 0.1
    flight = fly("pd", [f"pitch step 0.5 4.0 {step}"], duration=7.5, omega0=omega0,
                 zeta=zeta)
    t = flight.t
    ideal = step * (second_order_step(t - 0.5, omega0, zeta) * (t >= 0.5)
                    - second_order_step(t - 4.0, omega0, zeta) * (t >= 4.0))
    filter_effect = _filtered_pd_deviation(rig, omega0, zeta, step)
    assert filter_effect < 0.02 * step
    tolerance = filter_effect + Encoders.of_rig(rig).pitch.resolution
    error = np.abs(flight.x[:, 0] - ideal)
    assert error.max() < tolerance, (
        f"pitch left the second-order response by {error.max() * 1e3:.2f} mrad at "
        f"t={t[np.argmax(error)]:.3f} s (tolerance {tolerance * 1e3:.2f} mrad)")
    # The response itself: critically damped, no overshoot beyond the tolerance.
    up = flight.window(0.5, 4.0)
    assert flight.x[up, 0].max() < step + tolerance
    assert flight.at(3.9)[0] == pytest.approx(step, abs=0.02 * step + tolerance)
    # Elevation held by the course's PID meanwhile.
    assert np.abs(flight.x[:, 2]).max() < 0.01
    assert flight.controller["design"].pd.K_pp == pytest.approx(omega0**2 / rig.K1)


def _filtered_pd_deviation(rig, omega0, zeta, step) -> float:
    """Largest gap between the ideal second-order step and the linear pitch loop whose
    p_dot comes through the rig's filter 50/(s+50)."""
    import control
    K_pp, K_pd = omega0**2 / rig.K1, 2 * zeta * omega0 / rig.K1
    a = rig.params.rate_filter_bandwidth
    s = control.tf("s")
    loop = rig.K1 * K_pp / (s**2 + rig.K1 * K_pd * s * a / (s + a) + rig.K1 * K_pp)
    t = np.arange(0.0, 6.0, 0.001)
    _, y = control.step_response(loop, t)
    return float(np.abs(y - second_order_step(t, omega0, zeta)).max() * step)


def test_travel_rate_cascade_reaches_the_commanded_rate():
    """Travel-rate P around the pitch PD (lab II.2): a travel-rate step settles on the
    reference at the pace of the linear cascade, within 5 % of the step (sin p ~ p and
    cos e ~ 1 hold to 0.2 % at these angles; the rest is the rate filter)."""
    import control
    rig = load_rig()
    step = 0.3
    flight = fly("travel_rate", [f"travel_rate hold 1.0 inf {step}"], duration=14.0)
    design = flight.controller["design"]
    rho, w0, z = design.travel_rate.rho, design.pd.omega0, design.pd.zeta
    assert rho == pytest.approx(rig.K3 * -0.5)
    cascade = control.tf([rho * w0**2], [1, 2 * z * w0, w0**2, rho * w0**2])
    t = flight.t
    _, ideal = control.forced_response(cascade, t, step * (t >= 1.0))
    error = np.abs(flight.x[:, 5] - ideal)
    assert error.max() < 0.05 * step, f"travel rate off the cascade by {error.max():.4f} rad/s"
    assert flight.at(14.0)[5] == pytest.approx(step, rel=0.05)


# -- Part III: LQR and LQR with integral action -----------------------------------------------

def test_lqr_tracks_pitch_and_elevation_rate_references():
    """LQR (lab III.2) from level: a pitch step is reached, an elevation-rate step is
    followed while the motors can give it."""
    refs = ["pitch step 1.0 5.0 0.15", "elevation_rate step 7.0 10.0 0.2"]
    flight = fly("lqr", refs, duration=11.0)
    x = flight.x
    assert flight.at(4.9)[0] == pytest.approx(0.15, abs=0.01)
    assert abs(flight.at(6.9)[0]) < 0.01
    # e_dot/e_dot_c has its slowest pole at -0.92 rad/s: 3 s reach 94 %.
    assert flight.at(9.99)[3] == pytest.approx(0.2, abs=0.025)
    assert np.abs(x[flight.window(0, 10), 3] - 0.0).max() < 0.25
    assert flight.controller["design"].lqr.controllability_rank == 3


def test_lqr_integral_tracks_the_lab_elevation_rate_step():
    """LQR with integral action (lab III.3) takes the lab's step (0.5 rad/s, 7-9 s)
    from the lower stop, through saturation, to at least 0.47 rad/s by its end; turns
    back short of the upper stop and holds an attitude again, sinking back at most
    0.05 rad (the integral poles near -0.8 rad/s settle within the 7 s hold), then
    follows a pitch step."""
    refs = PART3_STEP + ["pitch step 16.0 19.0 0.2"]
    flight = fly("lqr_integral", refs, duration=25.0, x0=ON_LOWER_STOP)
    x = flight.x
    lo, hi = load_rig().params.elevation_limits
    climb = flight.at(9.0)[2] - flight.at(7.0)[2]
    assert 0.4 < climb < 0.8, f"climbed {climb:.3f} rad during the step"
    # near the commanded rate by the end of the step (slowed by the saturated motors),
    assert 0.47 <= flight.at(8.99)[3] < 0.55
    assert flight.controller["saturated_samples"] > 20
    assert np.max(np.maximum(flight.v_f, flight.v_b)) == pytest.approx(5.0)
    # never on the upper stop after take-off, and little sinking back after the peak,
    after = x[flight.window(9.0, 16.0), 2]
    assert x[flight.window(7.5, 25.0), 2].max() < hi - 0.005
    assert after.max() - after[int(np.argmax(after)):].min() <= 0.05
    # and holding an attitude before the pitch step: the rate back near 0.
    assert np.abs(x[flight.window(15.0, 16.0), 3]).max() < 0.025
    assert np.abs(x[flight.window(18.5, 19.0), 0] - 0.2).max() < 0.04
    assert abs(flight.at(25.0)[0]) < 0.01
    assert abs(flight.at(25.0)[3]) < 0.01


def test_integral_action_removes_the_stationary_elevation_rate_error():
    """The lab's with/without-integral finding: on a rig whose true V_s0 is 7.0 V while
    the controller believes 6.6 V, LQR feeds forward too little thrust and sinks at a
    stationary elevation rate; LQR with integral action holds the rig (e_dot -> 0)."""
    runs = {}
    for mode in ("lqr", "lqr_integral"):
        runs[mode] = fly(mode, NO_STEP, duration=10.0, x0=LEVEL, true_v_s0=7.0, v_s0=6.6)
    lqr, integral = runs["lqr"], runs["lqr_integral"]
    window = lqr.window(4.0, 6.0)
    e_dot = lqr.x[window, 3].mean()
    # Predicted: thrust short by 7.0 cos(e) - 6.6 V, answered by V_s~ = -K13 e_dot.
    K13 = lqr.controller["design"].lqr.K[0, 2]
    predicted = np.mean(6.6 - 7.0 * np.cos(lqr.x[window, 2])) / K13
    assert e_dot < -0.02, f"LQR e_dot {e_dot:.4f} rad/s: expected it to sink"
    assert e_dot == pytest.approx(predicted, rel=0.25)
    assert lqr.x[lqr.window(8.0, 10.0), 3].mean() < -0.01  # still sinking at the end
    held = integral.x[integral.window(6.0, 10.0), 3]
    assert abs(held.mean()) < 0.002 and np.abs(held).max() < 0.005, (
        f"LQR with integral action left e_dot {held.mean():.4f} rad/s")
    assert abs(held.mean()) < 0.1 * abs(e_dot)


def test_anti_windup_keeps_the_saturated_climb_inside_the_stops():
    """The lab's step asks more than +-5 V per motor. Without anti-windup the elevation-rate
    integrator winds up while the motors saturate and its stored error flies the rig on
    into the upper stop after the step, where it stays pressed (on the stop e_dot = 0,
    so the integrator never unwinds); back-calculation keeps the integrators at what the
    motors could give: the rig turns back short of its upper stop and comes to rest."""
    rig = load_rig()
    lo, hi = rig.params.elevation_limits
    runs = {}
    for scheme in ("back_calculation", "none"):
        runs[scheme] = fly("lqr_integral", PART3_STEP, duration=15.0, x0=ON_LOWER_STOP,
                           anti_windup=scheme)
    aw, wound = runs["back_calculation"], runs["none"]
    for flight in (aw, wound):
        step = flight.window(7.0, 9.5)
        assert np.max(np.maximum(flight.v_f[step], flight.v_b[step])) == pytest.approx(5.0)
    assert wound.controller["saturated_samples"] > aw.controller["saturated_samples"] > 20
    # Without anti-windup: on the upper stop, still pushed up by the integrator
    # (more thrust than hovering there takes).
    end = wound.window(13.0, 15.0)
    assert np.all(np.abs(wound.x[end, 2] - hi) < 1e-9)
    v_s_end = (wound.v_f + wound.v_b)[end]
    assert v_s_end.min() > rig.V_s_star * math.cos(hi) + 0.3
    # With it: the overshoot after the step stays short of the stop, and it holds.
    after = aw.window(9.0, 15.0)
    assert aw.x[after, 2].max() < hi - 0.005
    assert np.abs(aw.x[aw.window(14.0, 15.0), 3]).max() < 0.04  # coming to rest
