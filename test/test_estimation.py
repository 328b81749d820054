"""Part IV in lockstep on the nonlinear simulator, flown by the offline engine (the
lockstep graph's nodes as plain objects), with the configs' encoder-sized
measurement noise: the observer's estimate converges to /heli/state_true from a
wrong initial estimate, and dropping the pitch encoder (y = [e, travel]) amplifies
the noise on the pitch estimate as the lab says, by the amount the observer's own
noise gain predicts. Last: the Part IV closed loop, the controller on estimates."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_common.scenario import NodeSpec, Scenario, load_scenario, node_params
from heli_control.interface import LawReport
from heli_joystick.profile import parse_profile
from heli_offline import engine, graph

from observer_lab import (
    PART4_Q,
    RIG,
    TWO_SENSOR_Q,
    TWO_SENSOR_R,
    as_pairs,
    config_noise_std,
    lqr_integral_poles,
)

T = RIG.params.sample_time
NOISE = config_noise_std("part4_observer")
CONTROLLER_POLES = lqr_integral_poles(PART4_Q, 1.0)
#: Where the rig starts, and the observer's (wrong) initial estimate: zeros.
X0_TRUE = [0.05, 0.0, -0.1, 0.0, 0.3, 0.0]
#: Convergence is judged from here on: 1 s is 20 time constants of the fr = 8 arc.
CONVERGED = int(1.0 / T)


def wobble(t: float, x) -> tuple[float, float]:
    """A test pilot that keeps the rig moving about the equilibrium: pitch PD
    (omega0 = 2.5 rad/s, zeta = 1) and elevation PD on the measured angles and rates
    x = [p, p_dot, e, e_dot, ...] at t, following slow sines (0.1 rad at 0.3 Hz and
    0.2 Hz)."""
    p_ref = 0.1 * math.sin(2 * math.pi * 0.3 * t)
    e_ref = 0.1 * math.sin(2 * math.pi * 0.2 * t)
    K_pp, K_pd = 2.5**2 / RIG.K1, 2 * 2.5 / RIG.K1
    v_d = K_pp * (p_ref - x[0]) - K_pd * x[1]
    v_s = RIG.V_s_star + 15.0 * (e_ref - x[2]) - 12.0 * x[3]
    return v_s, v_d


@dataclass
class Run:
    truth: dict[int, np.ndarray]
    estimate: dict[int, np.ndarray]
    observer: object  # the DiscreteObserver in force at the end

    def errors(self, start: int = CONVERGED) -> np.ndarray:
        seqs = [s for s in sorted(self.estimate) if s >= start and s in self.truth]
        return np.array([self.estimate[s] - self.truth[s] for s in seqs])

    def rms(self, start: int = CONVERGED) -> np.ndarray:
        return np.sqrt(np.mean(self.errors(start) ** 2, axis=0))


class Wobble:
    """The wobble pilot as the controller's law, answering each measurement; it clips
    nothing: the simulator saturates each motor, as it did the pilot's own messages."""

    frozen = False
    saturated = False

    def __init__(self, _gains, _design):
        pass

    def step(self, x, r, t_ns):
        return wobble(t_ns * 1e-9, x)

    def reset(self) -> None:
        pass

    def report(self) -> LawReport:
        return LawReport("wobble")


#: The simulator, the estimator and the pilot (the controller node, flying Wobble).
PILOTED = [NodeSpec("heli_plant", "sim", "sim"),
           NodeSpec("heli_estimator", "estimator", "estimator"),
           NodeSpec("heli_control", "controller", "controller")]


def run_lockstep(samples: int, observer_params: dict, seed: int = 4,
                 x0: list[float] = X0_TRUE) -> Run:
    """Simulator (lockstep, noise on), observer and the wobble pilot for `samples`
    samples after sample 0, flown by the offline engine (the lockstep graph's run)."""
    sim = {"mode": "lockstep", "noise_std": list(NOISE), "noise_seed": seed,
           "initial_state": [float(v) for v in x0]}
    scenario = Scenario(Path("wobble.yaml"), PILOTED, "lockstep", samples * T,
                        params={"sim": sim, "estimator": dict(observer_params)})
    g = graph.build(scenario, law=Wobble)
    flight = engine.fly(g)
    assert flight.samples == samples + 1 and not any(flight.fallback)
    truth = {k: np.array(x) for k, x in enumerate(flight.truth)}
    estimate = {k: np.array(x) for k, x in enumerate(flight.estimates)}
    return Run(truth, estimate, g.estimator.guard.estimator.observer)


ANGLES = [0, 2, 4]
RATES = [1, 3, 5]


def test_from_a_wrong_initial_estimate_the_estimate_converges_to_the_truth():
    run = run_lockstep(5000, {"controller_poles": as_pairs(CONTROLLER_POLES), "fr": 8.0})
    start = run.estimate[0] - run.truth[0]
    assert abs(start[4]) > 0.1 and abs(start[2]) > 0.05  # it did start wrong
    motion = np.ptp(np.array([run.truth[s] for s in run.truth if s >= CONVERGED]), axis=0)
    assert motion[0] > 0.1 and motion[2] > 0.1 and motion[4] > 0.1  # and the rig moved
    rms = run.rms()
    print(f"\nRMS estimate error after 1 s, y = [p, e, travel]: angles {rms[ANGLES]} rad, "
          f"rates {rms[RATES]} rad/s")
    assert np.all(rms[ANGLES] < 0.01), rms
    assert np.all(rms[RATES] < 0.05), rms
    # Converged means staying converged: no sample strays far either.
    worst = np.max(np.abs(run.errors()), axis=0)
    assert np.all(worst[ANGLES] < 0.01) and np.all(worst[RATES] < 0.1), worst


def test_without_the_pitch_encoder_the_pitch_estimate_amplifies_the_noise():
    """The lab's Part IV.3: with y = [e, travel] the pitch comes from travel differentiated
    twice. Same observer poles (the fr = 8 arc of Part IV.2), same noise, same run."""
    params = {"controller_poles": as_pairs(CONTROLLER_POLES), "fr": 8.0}
    three = run_lockstep(5000, dict(params, measured=["pitch", "elevation", "travel"]))
    two = run_lockstep(5000, dict(params, measured=["elevation", "travel"]))
    rms3, rms2 = three.rms(), two.rms()
    # What the observers' noise gains predict for white noise of the configs' std
    # (the simulator's quantization adds about as much again: ratio ~ sqrt(2)).
    pred3 = three.observer.noise_std(NOISE)
    pred2 = two.observer.noise_std([NOISE[1], NOISE[2]])
    print(f"\npitch estimate error RMS: y=[p,e,travel] {rms3[0]:.3g} rad "
          f"(predicted {pred3[0]:.3g}), y=[e,travel] {rms2[0]:.3g} rad (predicted "
          f"{pred2[0]:.3g}): x{rms2[0] / rms3[0]:.0f}; pitch rate {rms3[1]:.3g} -> "
          f"{rms2[1]:.3g} rad/s")
    assert rms2[0] > 100 * rms3[0]
    assert rms2[1] > 100 * rms3[1]
    # The measured noise is the one the design predicts (not a tuning accident).
    for measured, predicted in ((rms3[0], pred3[0]), (rms2[0], pred2[0])):
        assert 0.8 < measured / predicted < 3.0
    # Elevation is still measured directly: its estimate is as good as before.
    assert rms2[2] < 2 * rms3[2] + 1e-4


def test_the_labs_two_sensor_tuning_trades_the_noise_for_lag():
    """The lab's answer for y = [e, travel]: a slow controller (Q = diag(3, 3, 90, 0.01,
    0.01), R = 250 I) whose arc sits near -2 rad/s, outer pair at -1.5 +- 0.25j."""
    slow = lqr_integral_poles(TWO_SENSOR_Q, TWO_SENSOR_R)
    fast = run_lockstep(5000, {"controller_poles": as_pairs(CONTROLLER_POLES),
                               "measured": ["elevation", "travel"]}, x0=[0.0] * 6)
    lab = run_lockstep(5000, {"controller_poles": as_pairs(slow),
                              "measured": ["elevation", "travel"],
                              "pole_overrides": [0.0, -1.5, 0.25, 5.0, -1.5, -0.25]},
                       x0=[0.0] * 6)
    lab_noise = lab.observer.noise_std([NOISE[1], NOISE[2]])[0]
    fast_noise = fast.observer.noise_std([NOISE[1], NOISE[2]])[0]
    rms_fast, rms_lab = fast.rms(), lab.rms()
    print(f"\ny = [e, travel], pitch: fast arc noise {fast_noise:.3g} rad, error RMS "
          f"{rms_fast[0]:.3g}; lab's slow tuning noise {lab_noise:.3g} rad, error RMS "
          f"{rms_lab[0]:.3g} (lag)")
    assert lab_noise < fast_noise / 100  # far less noise ...
    assert rms_lab[0] > 10 * lab_noise  # ... but its error is lag, not noise


# -- Part IV closed loop: the controller on estimates ------------------------------------

def run_closed_loop(config: str, seconds: float, state_source: str = "estimate"):
    """The Part IV scenario `config` (simulator, observer, controller, its scripted
    reference) flown by the offline engine for `seconds` of sim time, the controller
    on `state_source`: (truth, estimates, references in force per sample, samples the
    law answered, samples the estimator skipped)."""
    scenario = load_scenario(config)
    g = graph.build(scenario, seconds, {"controller": {"state_source": state_source}})
    flight = engine.fly(g)
    n = int(round(seconds / T))
    x = np.asarray(flight.truth)[:n]
    est = np.asarray(flight.estimates)[:n] if state_source == "estimate" else None
    profile = parse_profile(node_params(scenario.params, "reference")["profile"])
    refs = np.array([[profile.sample_ns(int(k * T * 1e9))[f] for f in ("pitch",
                      "elevation_rate")] for k in range(n)])
    answered = flight.fallback.count(False)
    return x, est, refs, answered, g.estimator.guard.estimator.skipped


def window(a: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return a[int(t0 / T):int(t1 / T)]


def test_the_part4_closed_loop_on_estimates_holds_its_references():
    """config/part4_observer.yaml: LQR with integral action (Q = diag(20, 25, 90, 30,
    40), R = I) on the observer's estimates, y = [p, e, travel], fr = 8, from rest on
    the lower stop; the elevation-rate step 0.5 rad/s over [7, 9) s, the pitch step
    0.15 rad over [14, 17) s, then a hold to 25 s."""
    x, est, refs, answered, skipped = run_closed_loop("part4_observer", 25.0)
    n = len(x)
    assert answered >= n and skipped == 0  # every sample answered, on an estimate
    p, e, e_dot = x[:, 0], x[:, 2], x[:, 3]
    # The estimate the controller flew on was the truth, throughout.
    rms = np.sqrt(np.mean((window(est, 0.5, 25) - window(x, 0.5, 25)) ** 2, axis=0))
    print(f"\nclosed loop on estimates: estimate error RMS angles {rms[ANGLES]}, "
          f"rates {rms[RATES]}; climb {e[int(9.5 / T)] - e[int(7 / T)]:.3f} rad")
    assert np.all(rms[ANGLES] < 0.01) and np.all(rms[RATES] < 0.05), rms
    # Holds before the step: level pitch, no elevation rate.
    assert np.max(np.abs(window(p, 5, 7))) < 0.01
    assert np.sqrt(np.mean(window(e_dot, 5, 7) ** 2)) < 0.02
    # Follows the elevation-rate step (saturated: the lab's climb of about 0.6 rad).
    assert np.mean(window(e_dot, 7.5, 9)) > 0.25
    assert e[int(9.5 / T)] - e[int(7 / T)] > 0.4
    # Follows the pitch step: near 0.15 rad at its end.
    assert abs(np.mean(window(p, 16.5, 17)) - 0.15) < 0.05
    # And holds again: pitch back to 0, elevation rate 0, the rig in the air, off its stops.
    assert np.max(np.abs(window(p, 22, 25) - window(refs[:, 0], 22, 25))) < 0.01
    assert np.sqrt(np.mean(window(e_dot, 22, 25) ** 2)) < 0.01
    lo, hi = RIG.params.elevation_limits
    assert np.all(window(e, 9, 25) > lo + 0.1) and np.all(window(e, 9, 25) < hi - 0.1)


def test_estimated_rates_serve_the_controller_as_well_as_the_rigs_filtered_ones():
    x_est, _, _, _, _ = run_closed_loop("part4_observer", 12.0, "estimate")
    x_meas, _, _, _, _ = run_closed_loop("part4_observer", 12.0, "measurement")
    climb = lambda x: x[int(9.5 / T), 2] - x[int(7 / T), 2]  # noqa: E731
    print(f"\nclimb on estimates {climb(x_est):.3f} rad, on measurements "
          f"{climb(x_meas):.3f} rad")
    assert climb(x_est) > 0.9 * climb(x_meas)
    hold = lambda x: np.sqrt(np.mean(window(x[:, 0], 5, 7) ** 2))  # noqa: E731
    assert hold(x_est) < 0.01 and hold(x_meas) < 0.01
