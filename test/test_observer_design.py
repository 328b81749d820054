"""Observer design against the lab's Part IV: observability of the measured sets, the
lab's arc rule and its overrides (checked by eig(A - L C), never by L's entries),
refused poles, the exact ZOH observer, and `heli design`'s observer section."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from heli_estimator.design import (
    ObserverDesignError,
    arc_poles,
    design_observer,
    observability,
    triples_to_overrides,
)
from heli_estimator.observer import discretize, zoh
from heli_plant.model import output_matrix, part4_model

from observer_lab import (
    PART4_Q,
    RIG,
    TWO_SENSOR_Q,
    TWO_SENSOR_R,
    as_pairs,
    assert_same_poles,
    config_noise_std,
    lqr_integral_poles,
    quantization_std,
)

A, B = part4_model(RIG)
T = RIG.params.sample_time
CONFIG = Path(__file__).resolve().parents[1] / "config"
ALL = ["pitch", "elevation", "travel"]


@pytest.fixture(scope="module")
def controller_poles():
    return lqr_integral_poles(PART4_Q, 1.0)


# -- observability ---------------------------------------------------------------------

def test_all_three_angles_make_the_model_observable():
    obs = observability(A, output_matrix(ALL))
    assert (obs.rank, obs.unobservable, obs.observable) == (6, (), True)


def test_elevation_and_travel_alone_still_make_it_observable():
    obs = observability(A, output_matrix(["elevation", "travel"]))
    assert (obs.rank, obs.unobservable) == (6, ())


def test_pitch_and_elevation_leave_travel_and_travel_rate_unobservable():
    obs = observability(A, output_matrix(["pitch", "elevation"]))
    assert obs.rank == 4
    assert obs.unobservable == ("travel", "travel_rate")


def test_pitch_and_travel_leave_the_elevation_unobservable():
    obs = observability(A, output_matrix(["pitch", "travel"]))
    assert (obs.rank, obs.unobservable) == (4, ("elevation", "elevation_rate"))


def test_the_unobservable_subspace_is_what_the_names_say():
    # The named states' unit vectors span null(O): the output never sees them move.
    C = output_matrix(["pitch", "elevation"])
    O = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(6)])
    for i in (4, 5):
        assert np.allclose(O[:, i], 0.0)
    assert np.linalg.matrix_rank(O[:, :4]) == 4


def test_an_unobservable_set_is_refused_with_rank_and_names(controller_poles):
    with pytest.raises(ObserverDesignError) as err:
        design_observer(A, ["pitch", "elevation"], controller_poles=controller_poles)
    assert err.value.rank == 4
    assert err.value.unobservable == ("travel", "travel_rate")
    assert "travel, travel rate" in str(err.value) and "rank 4" in str(err.value)


# -- the arc rule ------------------------------------------------------------------------

def test_the_arc_is_the_labs_six_poles_at_pi_over_20_steps(controller_poles):
    r0 = max(abs(controller_poles))
    poles = arc_poles(r0, 8.0, math.pi / 8)
    assert np.allclose(np.abs(poles), 8.0 * r0)
    phases = np.angle(-poles)
    np.testing.assert_allclose(np.diff(phases), math.pi / 20, rtol=1e-12)
    np.testing.assert_allclose(phases[[0, -1]], [-math.pi / 8, math.pi / 8], rtol=1e-12)
    # Conjugate pairs, all in the left half-plane.
    assert np.allclose(np.sort_complex(poles), np.sort_complex(poles.conj()))
    assert np.all(poles.real < 0)


@pytest.mark.parametrize("measured", [ALL, ["elevation", "travel"]])
def test_arc_placement_matches_eig_of_A_minus_LC(measured, controller_poles):
    design = design_observer(A, measured, controller_poles=controller_poles, fr=8.0)
    r0 = max(abs(controller_poles))
    expected = -8.0 * r0 * np.exp(1j * (-math.pi / 8 + math.pi / 20 * np.arange(6)))
    achieved = np.linalg.eigvals(A - design.L @ design.C)
    assert_same_poles(achieved, expected)
    assert design.L.shape == (6, len(measured))
    assert design.rank == 6 and design.rule == "arc"


def test_the_arc_radius_follows_fr(controller_poles):
    r0 = max(abs(controller_poles))
    for fr in (0.5, 8.0, 100.0):
        design = design_observer(A, ALL, controller_poles=controller_poles, fr=fr)
        achieved = np.linalg.eigvals(A - design.L @ design.C)
        np.testing.assert_allclose(np.abs(achieved), fr * r0, rtol=1e-6)


def test_the_labs_two_sensor_overrides_move_the_outer_pair():
    controller = lqr_integral_poles(TWO_SENSOR_Q, TWO_SENSOR_R)
    overrides = triples_to_overrides("pole_overrides", [0, -1.5, 0.25, 5, -1.5, -0.25])
    design = design_observer(A, ["elevation", "travel"], controller_poles=controller,
                             fr=8.0, overrides=overrides)
    arc = arc_poles(max(abs(controller)), 8.0, math.pi / 8)
    expected = [-1.5 + 0.25j, *arc[1:5], -1.5 - 0.25j]
    achieved = np.linalg.eigvals(A - design.L @ design.C)
    assert_same_poles(achieved, expected)
    assert design.rule == "arc+overrides"


def test_explicit_poles_are_placed_as_given():
    poles = [-5, -6, -7 + 2j, -7 - 2j, -9, -10]
    design = design_observer(A, ALL, poles=poles)
    achieved = np.linalg.eigvals(A - design.L @ design.C)
    assert_same_poles(achieved, poles)
    assert design.rule == "explicit"


def test_a_pole_repeated_as_often_as_there_are_sensors_is_placed():
    poles = [-10, -10, -10, -20, -20, -20]
    design = design_observer(A, ALL, poles=poles)
    achieved = np.linalg.eigvals(A - design.L @ design.C)
    assert_same_poles(achieved, poles)


# -- refusals ------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [[0.5, -6, -7, -8, -9, -10], [0.0, -6, -7, -8, -9, -10],
                                 [-5, -6, 1 + 2j, 1 - 2j, -9, -10]])
def test_right_half_plane_poles_are_refused(bad):
    with pytest.raises(ObserverDesignError, match="left half-plane"):
        design_observer(A, ALL, poles=bad)


def test_a_pole_repeated_more_than_rank_C_times_is_refused(controller_poles):
    with pytest.raises(ObserverDesignError, match=r"repeated 4 times.*rank\(C\) = 3"):
        design_observer(A, ALL, poles=[-10, -10, -10, -10, -20, -30])
    with pytest.raises(ObserverDesignError, match=r"repeated 3 times.*rank\(C\) = 2"):
        design_observer(A, ["elevation", "travel"], poles=[-10, -10, -10, -20, -30, -40])
    # spread 0 puts all six arc poles on one point.
    with pytest.raises(ObserverDesignError, match="repeated 6 times"):
        design_observer(A, ALL, controller_poles=controller_poles, spread=0.0)


def test_unpaired_complex_poles_and_wrong_counts_are_refused(controller_poles):
    with pytest.raises(ObserverDesignError, match="conjugate"):
        design_observer(A, ALL, poles=[-5 + 1j, -6, -7, -8, -9, -10])
    with pytest.raises(ObserverDesignError, match="6 states"):
        design_observer(A, ALL, poles=[-5, -6, -7])
    with pytest.raises(ObserverDesignError, match="pi/2"):
        design_observer(A, ALL, controller_poles=controller_poles, spread=math.pi / 2)
    with pytest.raises(ObserverDesignError, match="index"):
        design_observer(A, ALL, controller_poles=controller_poles, overrides=[(6, -1.0)])


# -- the discrete observer -----------------------------------------------------------------

def test_zoh_is_the_exact_discretization():
    import control

    Phi, Gamma = zoh(A, B, T)
    d = control.c2d(control.ss(A, B, np.eye(6), 0), T, method="zoh")
    np.testing.assert_allclose(Phi, d.A, atol=1e-12)
    np.testing.assert_allclose(Gamma, d.B, atol=1e-12)
    # Closed forms of the double integrator: p_dot += K1 T V_d, p += K1 T^2/2 V_d.
    assert Gamma[1, 1] == pytest.approx(RIG.K1 * T) and Gamma[0, 1] == pytest.approx(
        RIG.K1 * T**2 / 2)


@pytest.mark.parametrize("measured", [ALL, ["elevation", "travel"]])
def test_discrete_error_poles_are_the_images_exp_sT(measured, controller_poles):
    design = design_observer(A, measured, controller_poles=controller_poles)
    obs = discretize(design, A, B, T, RIG.V_s_star)
    achieved = np.linalg.eigvals((np.eye(6) - obs.L_d @ design.C) @ obs.Phi)
    assert_same_poles(np.log(achieved.astype(complex)) / T, design.poles)


def test_the_update_is_predict_with_the_applied_voltages_then_correct(controller_poles):
    obs = discretize(design_observer(A, ALL, controller_poles=controller_poles), A, B, T,
                     RIG.V_s_star)
    rng = np.random.default_rng(1)
    x = rng.normal(size=6)
    y = rng.normal(size=3)
    v_f, v_b = 4.1, 2.9  # V_s = 7.0 (0.4 above V_s*), V_d = 1.2
    u = np.array([v_f + v_b - RIG.V_s_star, v_f - v_b])
    predicted = obs.Phi @ x + obs.Gamma @ u
    expected = predicted + obs.L_d @ (y - obs.design.C @ predicted)
    np.testing.assert_allclose(obs.update(x, v_f, v_b, y), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(obs.predict(x, v_f, v_b), predicted, rtol=1e-12)


def test_a_design_says_what_it_is_in_plain_json(controller_poles):
    design = design_observer(A, ["elevation", "travel"], controller_poles=controller_poles)
    section = discretize(design, A, B, T, RIG.V_s_star).as_dict()
    assert json.loads(json.dumps(section)) == section
    assert section["measured"] == ["elevation", "travel"] and section["rule"] == "arc"
    assert section["sample_time"] == T and np.array(section["L_discrete"]).shape == (6, 2)
    assert_same_poles([complex(*p) for p in section["poles"]], design.poles, rtol=1e-15)


def test_poles_beyond_nyquist_are_refused():
    w = math.pi / T * 1.01
    design = design_observer(A, ALL, poles=[-5, -6, -7, -8, -9 + w * 1j, -9 - w * 1j])
    with pytest.raises(ObserverDesignError, match="Nyquist"):
        discretize(design, A, B, T, RIG.V_s_star)


def test_the_configs_noise_is_one_encoder_quantum_std():
    std = config_noise_std("part4_observer")
    counts = RIG.params.counts_per_rev
    np.testing.assert_allclose(std, [quantization_std(c) for c in counts], rtol=2e-3)
    for name in ("part4_two_sensors", "part4_pitch_elevation"):
        assert config_noise_std(name) == std


# -- heli design ---------------------------------------------------------------------------

def heli_design(path, *extra):
    """`heli design PATH [--json]`, run in-process through the command's run()."""
    import argparse
    import contextlib
    import io as textio

    from heli_analysis import design

    parser = argparse.ArgumentParser()
    design.add_arguments(parser)
    args = parser.parse_args([str(path), *extra])
    out, err = textio.StringIO(), textio.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = design.run(args)
    return subprocess.CompletedProcess(["heli", "design", str(path), *extra], code,
                                       out.getvalue(), err.getvalue())


def test_heli_design_refuses_pitch_and_elevation_naming_rank_and_states():
    out = heli_design(CONFIG / "part4_pitch_elevation.yaml", "--json")
    assert out.returncode != 0
    report = json.loads(out.stdout)
    assert report["estimator"]["observability_rank"] == 4
    assert report["estimator"]["unobservable"] == ["travel", "travel_rate"]
    assert "travel, travel rate" in out.stderr
    text = heli_design(CONFIG / "part4_pitch_elevation.yaml")
    assert text.returncode != 0 and "4" in text.stdout and "travel_rate" in text.stdout


def test_heli_design_reports_the_observer_placed_on_the_arc(tmp_path, controller_poles):
    params = tmp_path / "observer.yaml"
    params.write_text(
        "sim:\n  ros__parameters:\n    noise_std: [0.000443, 0.000443, 0.000221]\n"
        "estimator:\n  ros__parameters:\n    measured: [pitch, elevation, travel]\n"
        f"    fr: 8.0\n    controller_poles: {as_pairs(controller_poles)}\n")
    out = heli_design(params, "--json")
    assert out.returncode == 0, out.stderr
    section = json.loads(out.stdout)["estimator"]
    assert section["measured"] == ALL
    assert section["observability_rank"] == 6 and section["unobservable"] == []
    L = np.array(section["L"])
    poles = [complex(re, im) for re, im in section["poles"]]
    assert_same_poles(np.linalg.eigvals(A - L @ output_matrix(ALL)), poles)
    assert_same_poles(poles, arc_poles(max(abs(controller_poles))))
    assert set(section["estimate_noise_std"]) == {"pitch", "pitch_rate", "elevation",
                                                  "elevation_rate", "travel", "travel_rate"}


def test_heli_design_of_the_part4_configs_follows_the_controller():
    controller = lqr_integral_poles(PART4_Q, 1.0)
    out = heli_design(CONFIG / "part4_observer.yaml", "--json")
    assert out.returncode == 0, out.stderr
    section = json.loads(out.stdout)["estimator"]
    poles = [complex(re, im) for re, im in section["poles"]]
    assert_same_poles(poles, arc_poles(max(abs(controller)), 8.0))
    two = json.loads(heli_design(CONFIG / "part4_two_sensors.yaml", "--json").stdout)
    two_poles = [complex(re, im) for re, im in two["estimator"]["poles"]]
    assert min(abs(p - (-1.5 + 0.25j)) for p in two_poles) < 1e-6
    assert two["estimator"]["measured"] == ["elevation", "travel"]
