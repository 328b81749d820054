"""A run against its model (`heli analyze RUN --compare-sim`, `heli report` of a rig run):
the run's scenario flown offline from the run's recorded initial state through the
references the run received, on its time axis. A lockstep run of the simulator on the
rig file comes back from its model sample for sample (the offline engine is the
graph's); a run of the emulated board on a rig 5-10 % off the rig file does not, and
the model on that rig's own file tracks it closer."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from heli_offline.replay import RecordedStream, fly_from, model_scenario

from heli_analysis import analyze, compare_sim
from heli_common.scenario import load_scenario
from heli_plant.model import default_rig_file, load_rig

import graph

BASE = load_rig()
#: A rig as a lab's differ from the rig file: heavier head, higher hover voltage.
RIG_OFF = dict(v_s0=BASE.params.v_s0 * 1.09, J_p=BASE.J_p * 1.10, J_e=BASE.J_e * 0.93,
               J_lambda=BASE.J_lambda * 1.05)
#: The lab's elevation-rate step early in a short run (the scenario's comes at 7 s).
PROFILE = "reference.profile:=['elevation_rate step 1.0 3.0 0.4']"
DURATION = "5"


def heli_up(*args, timeout=150) -> str:
    """`heli up` to its end (a run on the rig lands first); its output."""
    proc = subprocess.Popen(["heli", "up", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    code, out = graph.finish(proc, timeout)
    assert code == 0, out
    return out


def against_model(bag: Path, out: Path, *args) -> dict:
    proc = graph.heli_here("analyze", bag, "-o", out, "--compare-sim", "--scenario",
                           "part3_lqr_integral", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "run against model" in proc.stdout and (out / "compare_sim.png").is_file()
    return json.loads((out / "metrics.json").read_text())["compare_sim"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """part3_lqr_integral with an early step, recorded: by the simulator in lockstep on
    the rig file, and on the emulated board (realtime, landing at the end) on the rig
    file and on a rig 5-10 % off it; and that rig's file."""
    tmp = tmp_path_factory.mktemp("against_model")
    off = tmp / "rig_off.yaml"
    off.write_text(yaml.safe_dump({"base": str(default_rig_file()),
                                   "rig": {k: float(v) for k, v in RIG_OFF.items()}}))
    bags = {"lockstep": tmp / "lockstep" / "bag", "emulated": tmp / "emulated" / "bag",
            "emulated, rig off": tmp / "emulated_off" / "bag"}
    heli_up("part3_lqr_integral", "--lockstep", "--duration", DURATION, "-p", PROFILE,
            "--record", bags["lockstep"])
    heli_up("part3_lqr_integral", "--plant", "emulated", "--duration", DURATION,
            "-p", PROFILE, "--record", bags["emulated"])
    heli_up("part3_lqr_integral", "--plant", "emulated", "--duration", DURATION,
            "-p", PROFILE, "-p", f"bridge.rig_file:={off}", "--record",
            bags["emulated, rig off"])
    return {**bags, "rig off": off}


@pytest.fixture(scope="module")
def lockstep_model(runs, tmp_path_factory) -> dict:
    """The lockstep run against its model, analysed once for the tests that read it."""
    return against_model(runs["lockstep"], tmp_path_factory.mktemp("lockstep_model"))


def test_a_lockstep_run_of_the_simulator_comes_back_from_its_model_sample_for_sample(
        lockstep_model):
    c = lockstep_model
    assert c["initial_state_from"] == "true state" and c["recorded_references"] > 100
    assert max(c["rms"].values()) < 1e-9, c["rms"]


def test_a_run_of_a_rig_off_the_rig_file_differs_from_its_model_and_its_own_file_tracks_it(
        runs, lockstep_model, tmp_path):
    """On the emulated board: the model flown from the first measurement, through the
    references as the run received them (the landing's too); a rig 5-10 % off the rig
    file leaves the model further off than the rig file's own rig does, and the model
    on the off rig's file comes back nearer."""
    nominal = against_model(runs["emulated"], tmp_path / "nominal")
    off = against_model(runs["emulated, rig off"], tmp_path / "off")
    own = against_model(runs["emulated, rig off"], tmp_path / "own", "--rig", runs["rig off"])
    for c in (nominal, off, own):
        assert c["initial_state_from"] == "measurement" and c["recorded_references"] > 100
    lockstep = lockstep_model
    assert off["rms"]["elevation"] > 1e3 * max(lockstep["rms"]["elevation"], 1e-9), off
    assert off["rms"]["elevation"] > 1.5 * nominal["rms"]["elevation"], (off, nominal)
    assert own["rms"]["elevation"] < 0.7 * off["rms"]["elevation"], (own, off)
    assert own["rig_file"] == str(runs["rig off"])


def test_heli_report_sets_a_rig_run_against_its_model_and_a_simulator_run_only_if_asked(
        runs, tmp_path):
    proc = graph.heli_here("report", runs["emulated"], "--scenario", "part3_lqr_integral",
                           "--no-identify", "-o", tmp_path / "rig.html")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "compare_sim.png" in proc.stdout and "run against model" in proc.stdout
    page = (tmp_path / "rig.html").read_text()
    assert "RMS difference, measured − model" in page and "compare_sim.png" in page
    proc = graph.heli_here("report", runs["lockstep"], "--scenario", "part3_lqr_integral",
                           "--no-identify", "-o", tmp_path / "sim.html")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "compare_sim.png" not in proc.stdout and "run against model" not in proc.stdout
    proc = graph.heli_here("report", runs["lockstep"], "--scenario", "part3_lqr_integral",
                           "--no-identify", "--compare-sim", "-o", tmp_path / "asked.html")
    assert proc.returncode == 0 and "compare_sim.png" in proc.stdout, proc.stderr[-3000:]


def test_a_rig_run_is_one_with_measurements_and_no_true_state(runs):
    assert analyze.is_rig_run(analyze.load_run(runs["emulated"]))
    assert not analyze.is_rig_run(analyze.load_run(runs["lockstep"]))


# -- the recorded references, in-process ----------------------------------------------------

def test_recorded_references_are_on_the_run_axis_in_the_order_received():
    t0 = 1_798_000_000_000_000_000
    refs = compare_sim.on_run_axis([t0 + 30, t0 + 10, t0 + 10], [t0 + 50, t0 + 20, t0 + 5],
                                   [(1, 0, 0, 0), (2, 0, 0, 0), (3, 0, 0, 0)], t0)
    assert refs == [(10, 20, (2.0, 0.0, 0.0, 0.0)), (10, 5, (3.0, 0.0, 0.0, 0.0)),
                    (30, 50, (1.0, 0.0, 0.0, 0.0))]


def test_a_recorded_reference_reaches_the_model_when_the_run_received_it():
    stream = RecordedStream([(0, 0, (0.0, 0.0, 0.0, 0.0)), (2_000, 1_000, (0.1, 0.0, 0.0, 0.0))])
    assert [s for s, _ in stream.due(0)] == [0]
    assert stream.due(1_999) == []   # stamped 1000, but the run had it only at 2000
    assert stream.due(2_000) == [(1_000, {"pitch": 0.1, "elevation_rate": 0.0,
                                          "travel_rate": 0.0, "elevation": 0.0})]
    assert stream.due(10**9) == []   # each once


def test_a_late_reference_is_flown_late(tmp_path):
    """The same step, once received on time and once 0.5 s after its stamp: the model
    flown through the late one leaves its stop later."""
    path = Path(load_scenario("part3_lqr_integral").path)
    x0 = [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]
    step = (0.0, 0.4, 0.0, 0.0)
    on_time = [(0, 0, (0.0,) * 4), (1_000_000_000, 1_000_000_000, step)]
    late = [(0, 0, (0.0,) * 4), (1_500_000_000, 1_000_000_000, step)]
    t, a = fly_from(path, x0, 2.0, None, on_time)
    _, b = fly_from(path, x0, 2.0, None, late)
    rate = compare_sim.FLIGHT_ORDER.index("elevation_rate")
    before, at = t < 1.0, lambda s: int(round(s / (t[1] - t[0])))
    assert np.array_equal(a[before], b[before])
    assert a[at(1.4), rate] > b[at(1.4), rate] + 0.1    # the late step has not come
    assert b[at(2.0), rate] > b[at(1.5), rate] + 0.1    # now it has


def test_the_model_of_a_rig_scenario_is_its_lockstep_simulator_without_the_reference():
    rig_like = load_scenario("part3_lqr_integral")
    nodes = model_scenario(rig_like, recorded=True).nodes
    assert [(n.package, n.executable) for n in nodes] == [("heli_plant", "sim"),
                                                         ("heli_control", "controller")]
    assert model_scenario(rig_like, recorded=False).mode == "lockstep"


def test_a_rig_run_with_an_estimator_draws_the_estimate_against_the_measurement(tmp_path):
    """No true state on a rig: estimates.png shows the estimate and the measurement."""
    import lab_runs

    bag = lab_runs.write_bag(tmp_path / "bag", lab_runs.fly(BASE, 2.0), truth=False,
                             estimator=True)
    report = analyze.analyze(bag, tmp_path / "figs", echo=lambda _m: None)
    assert "estimates.png" in {Path(f).name for f in report["figures"]}
