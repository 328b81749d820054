"""Beyond the lab: the Kalman filter estimator. Its gain is python-control's
dlqe on the same ZOH model, the time-varying filter converges to it, bad covariances
are refused with the parameter named (at start and live, the filter in force kept);
on the same seeded noisy lockstep run its estimate error is at most the lab's fr = 8
observer's in every state; and with two sensors (y = [e, travel]) it holds the
references for 30 s where the lab's two-sensor tuning ends on the elevation stop,
both runs written as bags by `heli sim --record` and drawn by `heli analyze --compare`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_estimation import CONTROLLER_POLES, run_lockstep
from test_estimator_node import Rig, observer_node, set_parameters

from heli_common import interfaces
from heli_estimator.kalman import KalmanDesignError, design_kalman, measurement_variance, van_loan
from heli_estimator.observer import zoh
from heli_plant.model import output_matrix, part4_model

from graph import spin_until
from observer_lab import RIG, as_pairs, quantization_std

A, B = part4_model(RIG)
T = RIG.params.sample_time
ALL = ["pitch", "elevation", "travel"]
CONFIG = Path(__file__).resolve().parents[1] / "config"
TWO = ["elevation", "travel"]
COUNTS = RIG.params.counts_per_rev
STATES = ("pitch", "pitch_rate", "elevation", "elevation_rate", "travel", "travel_rate")


def kalman(measured=ALL, **kw):
    return design_kalman(A, B, measured, T, RIG.V_s_star, counts_per_rev=COUNTS, **kw)


# -- the math -----------------------------------------------------------------------------

def test_measurement_noise_defaults_to_the_sensors_quantization_plus_their_white_noise():
    kf = kalman(TWO)
    q_e, q_l = 2 * math.pi / COUNTS[1], 2 * math.pi / COUNTS[2]
    np.testing.assert_allclose(np.diag(kf.design.R), [q_e**2 / 12, q_l**2 / 12])
    np.testing.assert_allclose(np.sqrt(measurement_variance(COUNTS, ALL)),
                               [quantization_std(c) for c in COUNTS])
    std = (4.43e-4, 4.43e-4, 2.21e-4)
    kf = kalman(TWO, noise_std=std)
    np.testing.assert_allclose(np.diag(kf.design.R),
                               [q_e**2 / 12 + std[1]**2, q_l**2 / 12 + std[2]**2])


def test_a_kalman_design_says_what_it_is_in_plain_json():
    import json

    kf = kalman(TWO, time_varying=True)
    section = kf.as_dict()
    assert json.loads(json.dumps(section)) == section
    assert list(section)[:5] == ["method", "measured", "observability_rank", "unobservable",
                                 "sample_time"]
    assert section["method"] == "kalman" and section["initial_covariance"]
    np.testing.assert_allclose(section["L_discrete"], kf.L_d)
    z = [complex(*p) for p in section["discrete_poles"]]
    np.testing.assert_allclose(sorted(np.abs(z)), sorted(np.abs(kf.poles_z)), rtol=1e-9)


def test_process_noise_per_sample_is_the_integral_of_the_continuous_intensity():
    # A white acceleration of intensity w on a double integrator: per sample
    # [[T^3/3, T^2/2], [T^2/2, T]] w (the textbook closed form).
    Ad = np.array([[0.0, 1.0], [0.0, 0.0]])
    w, h = 3.0, 0.01
    np.testing.assert_allclose(van_loan(Ad, np.diag([0.0, w]), h),
                               w * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]]), rtol=1e-9)


def test_the_steady_state_gain_is_python_controls_dlqe_on_the_same_model():
    import control

    for measured in (ALL, TWO):
        kf = kalman(measured)
        d = kf.design
        Phi, Gamma = zoh(A, B, T)
        np.testing.assert_allclose(kf.Phi, Phi)
        L_pred, P, _ = control.dlqe(Phi, np.eye(6), output_matrix(measured), d.Q, d.R)
        # dlqe's gain is the one-step predictor's, Phi times the correction's L_d.
        np.testing.assert_allclose(kf.Phi @ d.L, L_pred, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(d.P_prior, P, rtol=1e-5, atol=1e-14)
        # The estimator runs as the Luenberger one: same F = (I - L C) Phi, stable.
        np.testing.assert_allclose(kf.F, (np.eye(6) - d.L @ d.C) @ Phi, atol=1e-12)
        assert np.max(np.abs(kf.poles_z)) < 1.0
        np.testing.assert_allclose(np.sort_complex(np.exp(d.poles * T)),
                                   np.sort_complex(kf.poles_z), atol=1e-12)


def test_the_time_varying_filter_starts_from_p0_and_converges_to_the_steady_gain():
    kf = kalman(ALL, time_varying=True, initial_covariance=[1e-2] * 6)
    rng = np.random.default_rng(0)
    x, P = kf.start(np.zeros(6), [0.01, 0.02, 0.03])
    # The first correction trusts the measured angles nearly fully (P0 >> R): their
    # variance drops to about R; the rates, uncorrelated with them in P0, keep theirs.
    assert abs(x[0] - 0.01) < 1e-4 and P is not None
    np.testing.assert_allclose(np.diag(P)[[0, 2, 4]], measurement_variance(COUNTS, ALL),
                               rtol=1e-4)
    np.testing.assert_allclose(np.diag(P)[[1, 3, 5]], 1e-2)
    steps = 0
    while P is not None:
        x, P = kf.update_tv(x, P, 3.3, 3.3, rng.normal(0, 1e-3, 3))
        steps += 1
        assert steps < 10000, "the time-varying gain never converged"
    print(f"\ntime-varying Kalman gain within 1e-6 of the steady-state one after {steps} "
          f"samples ({steps * T:.2f} s)")
    # A covariance that is already the steady one converges at once.
    x, P = kf._correct(np.zeros(6), kf.design.P_prior, [0.0, 0.0, 0.0])
    assert P is None


BAD = {
    "process_noise": ([0.0, -1e-6, 0.0, 1e-5, 0.0, 1e-5], "positive semi-definite"),
    "input_noise": ([1.0, 0.0, 0.5, 1.0], "symmetric"),
    "measurement_noise": ([2e-7, 0.0], "positive definite"),
    "initial_covariance": ([1e-2] * 5, "needs 6"),
}


def consistency_run(measurement_noise=(), seconds: float = 25.0, seed: int = 4):
    """(NIS per sample, measured count): the scenario part4_two_sensors_kalman's filter
    and controller (the designs its file makes) flown offline with the nodes' classes on
    the simulated rig with its noise (quantization plus noise_std, seed), from level,
    on references that keep every measured angle moving through its counts near level
    (pitch 0.1 rad at 0.4 Hz, elevation rate 0.1 rad/s at 0.3 Hz), where the linear
    model holds. NIS_k = nu_k^T S^-1 nu_k, nu_k = y_k - C x_k|k-1, S = C P^- C^T + R."""
    from heli_analysis.design import estimator_for
    from heli_common.params_file import node_params, read_params_file
    from heli_control.design import ControllerConfig, design_controller
    from heli_control.laws import Law, gains_for
    from heli_estimator.estimation import Estimation
    from heli_plant.plant import SimulatedRig

    params = read_params_file(CONFIG / "part4_two_sensors_kalman.yaml")
    if len(measurement_noise):
        params["estimator"] = dict(params["estimator"],
                                   measurement_noise=[float(v) for v in measurement_noise])
    sim = node_params(params, "sim")
    kf, _ = estimator_for(RIG, params)
    d = kf.design
    S_inv = np.linalg.inv(d.C @ d.P_prior @ d.C.T + d.R)
    controller = ControllerConfig.from_mapping(
        {k: v for k, v in node_params(params, "controller").items()
         if k in ControllerConfig.__dataclass_fields__})
    law = Law(gains_for(design_controller(RIG, controller)))
    plant = SimulatedRig(RIG, [0.0] * 6, noise_std=sim["noise_std"], seed=seed)
    estimation = Estimation(kf, [0.0] * 6, RIG.params.pitch_limits, RIG.params.elevation_limits)
    picked = [ALL.index(m) for m in d.measured]
    nis, x = [], None
    for k in range(int(round(seconds / T)) + 1):
        s = plant.sample()
        y = np.array(s.angles)[picked]
        if x is not None:
            nu = y - d.C @ kf.predict(x, s.v_f, s.v_b)
            nis.append(nu @ S_inv @ nu)
        x = estimation.step(k, s.angles, s.v_f, s.v_b)
        t = k * T
        r = (0.1 * math.sin(2 * math.pi * 0.4 * t), 0.1 * math.sin(2 * math.pi * 0.3 * t), 0, 0)
        v_s, v_d = law.step(tuple(float(v) for v in x), r, k * 2_000_000)
        assert not law.saturated
        plant.step(v_s, v_d)
    return np.array(nis), len(d.measured)


def test_on_a_simulated_run_the_kalman_filter_is_consistent():
    """The filter's R is the simulator's own noise model (quantization q^2/12 plus the
    white noise_std^2): over a run that sweeps the encoders through their counts, the
    normalized innovation squared averages the number of measured angles, within the
    chi-square 95 % band of the run's mean. With R the quantization alone (half the
    variance the simulator makes), it averages about twice that."""
    from scipy.stats import chi2

    nis, m = consistency_run()
    n = nis.size
    lo, hi = chi2.ppf([0.025, 0.975], n * m) / n
    print(f"\nmean NIS {nis.mean():.4f} over {n} samples, {m} angles; 95 % band "
          f"[{lo:.4f}, {hi:.4f}]")
    assert lo <= nis.mean() <= hi
    q = np.array(measurement_variance(COUNTS, TWO))
    half, _ = consistency_run(measurement_noise=q)
    assert half.mean() > 1.8 * m


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_covariances_are_refused_naming_the_parameter(name):
    value, reason = BAD[name]
    with pytest.raises(KalmanDesignError) as err:
        kalman(TWO, **{name: value})
    assert name in str(err.value) and reason in str(err.value), str(err.value)


def test_noise_that_leaves_a_mode_undriven_or_unobservable_sets_are_refused():
    with pytest.raises(KalmanDesignError, match="both zero"):
        kalman(ALL, process_noise=[0.0] * 6, input_noise=[0.0, 0.0])
    # Noise on the pitch rate alone never reaches the elevation: that integrator pair
    # would never be corrected.
    with pytest.raises(KalmanDesignError, match="elevation") as err:
        kalman(ALL, process_noise=[0.0, 1e-6, 0.0, 0.0, 0.0, 0.0], input_noise=[0.0, 0.0])
    assert "undriven" in str(err.value)
    with pytest.raises(KalmanDesignError, match="measurement_noise has 3 entries"):
        kalman(TWO, measurement_noise=[1e-7, 1e-7, 1e-7])
    with pytest.raises(Exception, match="travel, travel rate"):
        kalman(["pitch", "elevation"])
    with pytest.raises(KalmanDesignError, match="finite"):
        kalman(ALL, process_noise=[0.0, math.inf, 0.0, 1e-5, 0.0, 1e-5])


# -- the node -----------------------------------------------------------------------------

@pytest.fixture
def rig_and_filter(context, executor):
    obs = observer_node(context, method="kalman")
    executor.add_node(obs)
    rig = Rig(context, executor)
    rig.connect()
    yield rig, obs


def test_the_status_carries_method_kalman_gain_and_covariances(rig_and_filter):
    rig, obs = rig_and_filter
    assert spin_until(rig.executor, lambda: len(rig.status) >= 1, timeout=5)
    s = rig.status.last
    d = obs.observer.design
    assert s.method == "kalman" and list(s.measured) == ALL
    np.testing.assert_allclose(interfaces.matrix_from_msg(s.l), d.L)
    np.testing.assert_allclose(interfaces.matrix_from_msg(s.q), d.Q)
    np.testing.assert_allclose(interfaces.matrix_from_msg(s.r),
                               np.diag(measurement_variance(COUNTS, ALL)))
    poles = np.array(s.poles_real) + 1j * np.array(s.poles_imag)
    np.testing.assert_allclose(np.exp(poles * T), np.exp(d.poles * T), atol=1e-12)
    # Samples in, estimates out: the filter's own update.
    x0, _ = rig.send(0)
    x1, _ = rig.send(1, (0.012, 0.021, 0.031), 3.4, 3.2)
    np.testing.assert_allclose(x1, obs.observer.update(x0, 3.4, 3.2, (0.012, 0.021, 0.031)),
                               rtol=1e-12)


def test_live_covariance_changes_are_swapped_whole_and_bad_ones_refused(rig_and_filter):
    rig, obs = rig_and_filter
    assert spin_until(rig.executor, lambda: len(rig.status) >= 1, timeout=5)
    in_force = obs.observer
    for name, (value, reason) in BAD.items():
        if name == "measurement_noise":
            value = [2e-7, 0.0, 5e-8]
        (result,) = set_parameters(rig, [Parameter(name, value=value)])
        assert not result.successful, name
        assert name in result.reason and reason in result.reason, (name, result.reason)
        assert obs.observer is in_force
    (result,) = set_parameters(rig, [Parameter("method", value="particle")])
    assert not result.successful and "method" in result.reason
    # A good change: designed, swapped in whole, announced.
    statuses = len(rig.status)
    (result,) = set_parameters(rig, [Parameter("measurement_noise", value=[1e-6, 1e-6, 1e-7])])
    assert result.successful
    assert spin_until(rig.executor, lambda: len(rig.status) > statuses, timeout=5)
    np.testing.assert_allclose(interfaces.matrix_from_msg(rig.status.last.r),
                               np.diag([1e-6, 1e-6, 1e-7]))
    assert obs.observer is not in_force
    # Back to the lab's observer, then a bad covariance: refused though not in use
    # (a later `method: kalman` must not find it).
    # (Poles first: the lab's observer needs them, and none are heard here.)
    results = set_parameters(rig, [Parameter("controller_poles", value=as_pairs(CONTROLLER_POLES)),
                                   Parameter("method", value="luenberger")])
    assert all(r.successful for r in results)
    assert obs.observer.design.method == "luenberger"
    (result,) = set_parameters(rig, [Parameter("process_noise", value=[0.0] * 5)])
    assert not result.successful and "process_noise" in result.reason


def test_a_time_varying_filter_runs_from_its_initial_covariance(context, executor):
    obs = observer_node(context, method="kalman", time_varying=True,
                        initial_covariance=[1e-4, 1e-2, 1e-4, 1e-2, 1e-4, 1e-2])
    executor.add_node(obs)
    rig = Rig(context, executor)
    rig.connect()
    kf = obs.observer
    y0, y1 = (0.01, 0.02, 0.03), (0.011, 0.021, 0.029)
    x0, _ = rig.send(0, y0)
    want0, P0 = kf.start(np.zeros(6), y0)
    np.testing.assert_allclose(x0, want0, rtol=1e-12)
    x1, _ = rig.send(1, y1)
    want1, _ = kf.update_tv(want0, P0, 3.3, 3.3, y1)
    np.testing.assert_allclose(x1, want1, rtol=1e-12)
    # Not the steady-state gain's estimate: the covariance is still far from converged.
    assert np.max(np.abs(x1 - kf.update(x0, 3.3, 3.3, y1))) > 1e-6
    assert obs.estimation.P is not None


# -- the seeded noisy lockstep run -------------------------------------------------------

def _compare(measured):
    lab = run_lockstep(5000, {"controller_poles": as_pairs(CONTROLLER_POLES), "fr": 8.0,
                              "measured": measured})
    kf = run_lockstep(5000, {"method": "kalman", "measured": measured})
    rms_lab, rms_kf = lab.rms(), kf.rms()
    print(f"\nestimate error RMS after 1 s, y = {measured}, same seeded run (noise seed 4):")
    print(f"  {'state':15s} {'luenberger fr=8':>16s} {'kalman':>11s} {'ratio':>7s}")
    for name, a, b in zip(STATES, rms_lab, rms_kf):
        print(f"  {name:15s} {a:16.3g} {b:11.3g} {b / a:7.2f}")
    return rms_lab, rms_kf


def test_with_three_sensors_the_kalman_error_is_at_most_the_labs_observers_in_every_state():
    rms_lab, rms_kf = _compare(ALL)
    assert np.all(rms_kf <= rms_lab), rms_kf / rms_lab


def test_with_two_sensors_the_kalman_filter_reconstructs_the_pitch_far_better():
    rms_lab, rms_kf = _compare(TWO)
    # The lab's fr = 8 observer differentiates travel twice (0.3 rad of pitch error);
    # the filter leans on the pitch model (J_p p'' = L1 V_d, applied voltages known).
    assert rms_kf[0] < rms_lab[0] / 4 and rms_kf[1] < rms_lab[1] / 10
    assert np.all(rms_kf <= rms_lab), rms_kf / rms_lab


# -- the two-sensor closed loop, recorded ------------------------------------------------

@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """The two scenarios' bags for 30 s, each written on first use by `heli sim
    --record` (the offline engine's run, the bag `heli up --record` writes of it)."""
    from heli_bringup.cli import main

    root = tmp_path_factory.mktemp("two_sensors")
    made = {}

    def get(which: str) -> Path:
        if which not in made:
            scenario = {"kalman": "part4_two_sensors_kalman", "lab": "part4_two_sensors"}[which]
            made[which] = root / which / "bag"
            made[which].parent.mkdir()
            assert main(["sim", scenario, "--duration", "30", "--record",
                         str(made[which])]) == 0
        return made[which]
    return get


def _truth(bag: Path):
    from heli_analysis.analyze import load_run

    run = load_run(bag)
    t = run.t - run.t[0]
    x = np.column_stack([run.truth[n] for n in STATES])
    est = np.column_stack([run.estimate[n] for n in STATES])
    return t, x, est, run


def _window(t, a, t0, t1):
    return a[(t >= t0) & (t < t1)]


def test_two_sensors_with_the_kalman_filter_hold_the_references_for_30_s(bags):
    t, x, est, run = _truth(bags("kalman"))
    assert t[-1] >= 29.9
    p, e, e_dot = x[:, 0], x[:, 2], x[:, 3]
    err = np.sqrt(np.mean(_window(t, est - x, 0.5, 30.0) ** 2, axis=0))
    lo, hi = RIG.params.elevation_limits
    print(f"\ny = [e, travel], kalman: pitch estimate error RMS {err[0]:.3g} rad; pitch "
          f"at the step's end {np.mean(_window(t, p, 16.5, 17)):.3f} rad (ref 0.15); hold "
          f"22-30 s: max |p| {np.max(np.abs(_window(t, p, 22, 30))):.4f} rad, e_dot RMS "
          f"{np.sqrt(np.mean(_window(t, e_dot, 22, 30) ** 2)):.4f} rad/s; elevation "
          f"{np.min(_window(t, e, 9, 30)):.3f}..{np.max(_window(t, e, 9, 30)):.3f} rad "
          f"(stops {lo:.3f}, {hi:.3f})")
    assert err[0] < 0.01 and err[1] < 0.05, err
    assert np.max(np.abs(_window(t, p, 5, 7))) < 0.01
    assert np.sqrt(np.mean(_window(t, e_dot, 5, 7) ** 2)) < 0.02
    assert np.mean(_window(t, e_dot, 7.5, 9)) > 0.25  # follows the elevation-rate step
    assert abs(np.mean(_window(t, p, 16.5, 17)) - 0.15) < 0.05  # and the pitch step
    assert np.max(np.abs(_window(t, p, 22, 30))) < 0.01  # holds level to the end
    assert np.sqrt(np.mean(_window(t, e_dot, 22, 30) ** 2)) < 0.01
    assert np.all(_window(t, e, 9, 30) > lo + 0.1) and np.all(_window(t, e, 9, 30) < hi - 0.1)


def test_the_labs_two_sensor_tuning_cannot_hold_them_it_ends_on_the_elevation_stop(bags):
    t, x, est, run = _truth(bags("lab"))
    p, e, lam_dot = x[:, 0], x[:, 2], x[:, 5]
    hi = RIG.params.elevation_limits[1]
    on_stop = float(np.sum(e > hi - 1e-3) * np.median(np.diff(t)))
    pitch_miss = abs(np.mean(_window(t, p, 16.5, 17)) - 0.15)
    print(f"\ny = [e, travel], the lab's tuning: on the upper elevation stop {on_stop:.1f} s "
          f"of 30; pitch {np.mean(_window(t, p, 16.5, 17)):.3f} rad at the step's end "
          f"(ref 0.15); travel rate {lam_dot[np.searchsorted(t, 20.0)]:.3f} rad/s at 20 s, "
          f"{lam_dot[-1]:.3f} at 30 s (growing, reference 0)")
    assert on_stop > 10.0  # the elevation-rate step drives it onto the stop, it stays
    assert pitch_miss > 0.1  # and it never follows the pitch step
    assert abs(lam_dot[-1]) > abs(lam_dot[np.searchsorted(t, 20.0)])  # travel runs away


def test_heli_analyze_compare_draws_both_runs(bags, tmp_path, capsys):
    from heli_bringup.cli import main

    out = tmp_path / "figures"
    assert main(["analyze", str(bags("kalman")), "--compare", str(bags("lab")),
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "kalman" in text and "lab" in text
    for name in ("compare.png", "estimates.png", "references.png", "poles.png"):
        f = out / name
        assert f.exists() and f.stat().st_size > 10_000, name
    import json

    report = json.loads((out / "metrics.json").read_text())
    assert report["run"]["estimator"]["method"] == "kalman"
    assert report["compare"]["estimator"]["method"] == "luenberger"
    assert report["run"]["estimation_rms"]["pitch"] < report["compare"]["estimation_rms"]["pitch"]
