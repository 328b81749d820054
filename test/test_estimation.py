"""Part IV in lockstep on the nonlinear simulator, with the configs' encoder-sized
measurement noise: the observer's estimate converges to /heli/state_true from a
wrong initial estimate, and dropping the pitch encoder (y = [e, travel]) amplifies
the noise on the pitch estimate as the lab says, by the amount the observer's own
noise gain predicts. Last: the Part IV closed loop, the controller on estimates."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

from heli_common import interfaces as io
from heli_common.runtime import PrivateContext
from heli_estimator.estimator_node import Estimator
from heli_msgs.msg import Measurement, State, Voltages
from heli_plant.simulator import Simulator

from graph import Collector, spin_until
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


def wobble(m: Measurement) -> tuple[float, float]:
    """A test pilot that keeps the rig moving about the equilibrium: pitch PD
    (omega0 = 2.5 rad/s, zeta = 1) and elevation PD on the measured angles and rates,
    following slow sines (0.1 rad at 0.3 Hz and 0.2 Hz)."""
    t = m.seq * T
    p_ref = 0.1 * math.sin(2 * math.pi * 0.3 * t)
    e_ref = 0.1 * math.sin(2 * math.pi * 0.2 * t)
    K_pp, K_pd = 2.5**2 / RIG.K1, 2 * 2.5 / RIG.K1
    v_d = K_pp * (p_ref - m.pitch) - K_pd * m.pitch_rate
    v_s = RIG.V_s_star + 15.0 * (e_ref - m.elevation) - 12.0 * m.elevation_rate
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


def run_lockstep(samples: int, observer_params: dict, seed: int = 4,
                 x0: list[float] = X0_TRUE) -> Run:
    """Simulator (lockstep, noise on), observer and the wobble pilot in one process,
    in a Context of their own, for `samples` samples."""
    with PrivateContext() as ros:
        context, executor = ros.context, ros.executor
        sim = Simulator(context=context, parameter_overrides=[
            Parameter("mode", value="lockstep"), Parameter("noise_std", value=NOISE),
            Parameter("noise_seed", value=seed), Parameter("initial_state", value=x0)])
        obs = Estimator(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in observer_params.items()])
        pilot = rclpy.create_node("pilot", context=context)
        pub = pilot.create_publisher(Voltages, io.VOLTAGES, io.CONTROL_QOS)

        def answer(m):
            v_s, v_d = wobble(m)
            out = Voltages(seq=m.seq, v_s=v_s, v_d=v_d, run_id=m.run_id)
            out.header.stamp = m.header.stamp
            pub.publish(out)

        pilot.create_subscription(Measurement, io.MEASUREMENT, answer, io.CONTROL_QOS)
        truth = Collector(pilot, State, io.STATE_TRUE, io.CONTROL_QOS)
        estimate = Collector(pilot, State, io.STATE_ESTIMATE, io.CONTROL_QOS)
        for n in (sim, obs, pilot):
            executor.add_node(n)
        done = spin_until(executor, lambda: len(estimate) > samples and len(truth) > samples,
                          timeout=40)
        assert done, f"lockstep run stalled at {len(estimate)} estimates"
        return Run({m.seq: io.state_from_msg(m) for m in truth.messages},
                   {m.seq: io.state_from_msg(m) for m in estimate.messages}, obs.observer)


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
    """Simulator, observer and controller configured by a Part IV params file, the
    file's reference profile published up front (each reference stamped with the time
    from which it holds), in lockstep for `seconds` of sim time."""
    controller_node = pytest.importorskip("heli_control.controller_node")
    from pathlib import Path

    from heli_bringup.scenario import read_params_file
    from heli_joystick.profile import parse_profile
    from heli_msgs.msg import Reference

    params = read_params_file(Path(__file__).resolve().parents[1] / "config" / f"{config}.yaml")
    as_overrides = lambda d: [Parameter(k, value=v) for k, v in d.items()]  # noqa: E731
    with PrivateContext() as ros:
        context, executor = ros.context, ros.executor
        obs = Estimator(context=context, parameter_overrides=as_overrides(params["estimator"]))
        # The profile's references are published once, at its breakpoints: each holds
        # until the next however old (reference_timeout 0; the reference node instead
        # sends 100 a second).
        ctl = controller_node.Controller(context=context, parameter_overrides=as_overrides(
            dict(params["controller"], state_source=state_source, reference_timeout=0.0)))
        tester = rclpy.create_node("tester", context=context)
        for n in (obs, ctl, tester):
            executor.add_node(n)
        truth = Collector(tester, State, io.STATE_TRUE, io.CONTROL_QOS)
        estimate = Collector(tester, State, io.STATE_ESTIMATE, io.CONTROL_QOS)
        voltages = Collector(tester, Voltages, io.VOLTAGES, io.CONTROL_QOS)
        ref_pub = tester.create_publisher(Reference, io.REFERENCE, io.CONTROL_QOS)
        profile = parse_profile(params["reference"]["profile"])
        stamps = sorted({0, *profile.breakpoints_ns()})
        assert spin_until(executor, lambda: ref_pub.get_subscription_count() >= 1, 10)
        for t_ns in stamps:
            ref = Reference(**profile.sample_ns(t_ns))
            ref.header.stamp = io.stamp_from_nanoseconds(t_ns)
            ref_pub.publish(ref)
        assert spin_until(executor, lambda: ctl.references.received >= len(stamps), 10)
        # The plant last, once the loop's nodes are up and know their references.
        sim = Simulator(context=context, parameter_overrides=as_overrides(
            dict(params["sim"], mode="lockstep")))
        executor.add_node(sim)
        n = int(round(seconds / T))
        assert spin_until(executor, lambda: len(truth) > n, timeout=50), \
            f"closed loop stalled at sample {len(truth)}"
        x = np.array([io.state_from_msg(m) for m in truth.messages[:n]])
        by_seq = {m.seq: io.state_from_msg(m) for m in estimate.messages}
        est = np.array([by_seq[k] for k in range(n)]) if state_source == "estimate" else None
        refs = np.array([[profile.sample_ns(int(k * T * 1e9))[f] for f in ("pitch",
                          "elevation_rate")] for k in range(n)])
        return x, est, refs, len(voltages), obs.skipped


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
