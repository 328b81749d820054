"""heli identify on the lab's own runs: part2_pd, part3_lqr_integral and part4_observer
flown by `heli sim` (the offline engine, the node graph's bag) on rigs whose hover
voltage and inertias differ from the rig file by 5-10 %, with the scenario's controller
designed on the rig file. Every constant returned is within 2 % of that rig's and its
interval holds it; every one the run does not excite is refused by name, with the
manoeuvre that would excite it, and never written into the overlay."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_analysis import identification as ident
from heli_analysis.identify import data_of, identify_bag
from heli_common.scenario import find_scenario
from heli_plant.model import default_rig_file, load_rig

from graph import heli_here as heli  # sim, identify and analyze start no node

BASE = load_rig()
#: Rigs as a lab's differ: (hover voltage, J_p, J_e, J_lambda) off the rig file's.
RIGS = {
    "heavier head, higher hover": dict(v_s0=BASE.params.v_s0 * 1.09, J_p=BASE.J_p * 1.10,
                                       J_e=BASE.J_e * 0.93, J_lambda=BASE.J_lambda * 1.05),
    "lighter, lower hover": dict(v_s0=BASE.params.v_s0 * 0.94, J_p=BASE.J_p * 0.92,
                                 J_e=BASE.J_e * 1.06, J_lambda=BASE.J_lambda * 0.94),
}
#: The lab runs, the rig each flies, and what each must give (at least).
RUNS = {
    "part2_pd": ("lighter, lower hover", {"V_s0", "K1", "K3"}),
    "part3_lqr_integral": ("heavier head, higher hover", {"V_s0", "K1", "K2", "K3"}),
    "part4_observer": ("heavier head, higher hover", {"V_s0", "K1", "K2", "K3"}),
}


def truth_of(changes: dict) -> dict[str, float]:
    rig = BASE.with_params(**changes)
    return {"V_s0": rig.params.v_s0, **rig.constants()}


def fly(tmp: Path, scenario: str, rig: str, duration: float | None = None) -> Path:
    """`heli sim` of the scenario with its simulator on the rig (an overlay of the rig
    file), everything else as the scenario has it; the bag's directory."""
    overlay = tmp / "rig.yaml"
    overlay.write_text(yaml.safe_dump({"base": str(default_rig_file()),
                                       "rig": {k: float(v) for k, v in RIGS[rig].items()}}))
    params = yaml.safe_load(find_scenario(scenario).read_text())
    params.setdefault("sim", {}).setdefault("ros__parameters", {})["rig_file"] = str(overlay)
    path = tmp / f"{scenario}.yaml"
    path.write_text(yaml.safe_dump(params))
    args = ["sim", path, "--record", tmp / "bag"]
    if duration is not None:
        args += ["--duration", duration]
    proc = heli(*args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "bag"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Each lab run's bag and its identification (one flight, one fit, for every test)."""
    out = {}
    for scenario, (rig, _) in RUNS.items():
        bag = fly(tmp_path_factory.mktemp(scenario), scenario, rig)
        run, result = identify_bag(bag, BASE, enabled=False)
        out[scenario] = (bag, run, result)
    return out


@pytest.mark.parametrize("scenario", list(RUNS))
def test_a_lab_run_returns_what_it_excites_within_2_percent_its_intervals_holding_it(
        runs, scenario):
    _, _, result = runs[scenario]
    rig, must = RUNS[scenario]
    truth = truth_of(RIGS[rig])
    returned = {n for n in ident.FITTED if result.identified(n)}
    assert must <= returned, result.refused
    assert returned | set(result.refused) == set(ident.FITTED)
    for name, e in result.estimates.items():
        assert e.std > 0 and e.low < e.value < e.high, (name, e)
        assert abs(e.value / truth[name] - 1) < 0.02, (name, e.value, truth[name])
        assert e.low <= truth[name] <= e.high, (name, e, truth[name])
    # A derived constant only with all its parts: J_e with K2 (and V_s0), J_p with K1.
    for name, parts in ident.DERIVED.items():
        assert (name in result.estimates) == all(p in returned for p in parts), name
    for name, why in result.refused.items():
        assert why.startswith("not excited by this run") and ident.MANOEUVRES[name] in why


@pytest.mark.parametrize("scenario", list(RUNS))
def test_the_fit_uses_every_sample_of_the_run_off_the_stops(runs, scenario):
    _, run, result = runs[scenario]
    data = data_of(run)
    margin = math.radians(1.0)
    (p_lo, p_hi), (e_lo, e_hi) = BASE.params.pitch_limits, BASE.params.elevation_limits
    p, e = data.angles[:, 0], data.angles[:, 1]
    off = (p > p_lo + margin) & (p < p_hi - margin) & (e > e_lo + margin) & (e < e_hi - margin)
    # Only a stretch shorter than one window (2 s) may be left out: the lift-off, say.
    assert result.samples >= off.sum() - 2 * 1000, (result.samples, off.sum())
    assert result.duration > 0.75 * (data.t[-1] - data.t[0])


def test_the_overlay_is_the_rig_flown_in_what_it_identifies_and_the_rig_files_elsewhere(
        runs, tmp_path):
    bag = runs["part2_pd"][0]
    proc = heli("identify", bag, "-o", tmp_path / "overlay.yaml", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    truth = truth_of(RIGS[RUNS["part2_pd"][0]])
    overlay = load_rig(tmp_path / "overlay.yaml")
    for name in ident.FITTED:
        value = overlay.params.v_s0 if name == "V_s0" else getattr(overlay, name)
        if name in report["estimates"]:
            assert value == pytest.approx(report["estimates"][name]["value"], rel=1e-9)
            assert value == pytest.approx(truth[name], rel=0.02)
        else:
            assert ident.RIG_KEY[name] not in report["rig_overlay"]
            assert name in report["refused"]
    assert set(report["estimates"]) >= {"V_s0", "K_f", "K1", "K3", "J_p", "J_lambda"}


@pytest.fixture(scope="module")
def on_the_upper_stop(tmp_path_factory):
    """part4_observer on the rig of lower hover voltage: the controller's V_s* is the rig
    file's, too much for this rig; the elevation-rate step takes it onto its upper stop
    (36 deg from 10 s on), where its pitch step comes, with the travel held by the stop."""
    return fly(tmp_path_factory.mktemp("stop"), "part4_observer", "lighter, lower hover")


def test_a_pitch_step_flown_on_the_upper_stop_refuses_K1_and_K3_by_name_with_the_manoeuvre(
        on_the_upper_stop, tmp_path):
    truth = truth_of(RIGS["lighter, lower hover"])
    _, result = identify_bag(on_the_upper_stop, BASE, enabled=False)
    assert set(result.refused) == {"K1", "K3"}, result.refused
    assert "a pitch step" in result.refused["K1"]
    assert "travel motion" in result.refused["K3"]
    assert not {"K1", "K3", "J_p", "J_lambda"} & set(result.estimates)
    assert set(result.fitted) == {"v_s0", "J_e"}
    for name in ("V_s0", "K2"):
        e = result.estimates[name]
        assert e.low <= truth[name] <= e.high and abs(e.value / truth[name] - 1) < 0.02
    proc = heli("identify", on_the_upper_stop, "--params", "K3", "-o", tmp_path / "k3.yaml")
    line = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(line) == 1, proc.stderr
    assert "K3: not excited by this run" in line[0] and "travel motion" in line[0]
    assert not (tmp_path / "k3.yaml").exists()


def test_a_fit_at_no_rigs_value_is_refused_not_returned(runs):
    """A rig file whose J_p is three times the rig's (a wrong file, not a rig 5 % off):
    K1 comes out 2.5 times the file's, refused as no rig's value; the others returned."""
    bag, run, _ = runs["part3_lqr_integral"]
    wrong = BASE.with_params(J_p=3 * BASE.J_p)
    result = ident.identify(data_of(run), wrong)
    assert "K1" in result.refused and "no rig's value" in result.refused["K1"]
    assert "K1" not in result.estimates and "J_p" not in result.fitted
    assert {"V_s0", "K2", "K3"} <= set(result.estimates)


def test_a_still_rig_refuses_what_has_no_information_and_gives_the_hover_voltage():
    """Angles that never move, V_d = 0 and V_s constant: pitch and travel carry no
    information at all (refused, at best +-inf %, not a zero-width interval); the
    elevation shows only that V_s holds the rig, V_s cos p = V_s0 cos e."""
    n = 3001
    t = np.arange(n) * BASE.params.sample_time
    e0 = 0.05
    angles = np.tile([0.0, e0, 0.0], (n, 1))
    data = ident.Data(t, np.arange(n), angles, np.full(n, 6.9), np.zeros(n))
    result = ident.identify(data, BASE)
    assert set(result.refused) == {"K1", "K2", "K3"}, result.refused
    for name in ("K1", "K3"):
        assert "at best +-inf %" in result.refused[name], result.refused[name]
    assert set(result.estimates) == {"V_s0", "K_f"} and set(result.fitted) == {"v_s0"}
    assert result.estimates["V_s0"].value == pytest.approx(6.9 / math.cos(e0), rel=1e-6)
    with pytest.raises(ident.IdentificationError, match="K2: not excited"):
        ident.identify(data, BASE, ["K2"])


# -- the run against its model: heli analyze --compare-sim ------------------------------

def compare_sim(bag: Path, out: Path, *args) -> dict:
    proc = heli("analyze", bag, "-o", out, "--compare-sim", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "compare_sim.png").is_file()
    return json.loads((out / "metrics.json").read_text())["compare_sim"]


def test_the_model_flown_on_the_identified_overlay_tracks_the_run_the_rig_file_does_not(
        runs, tmp_path):
    """part3_lqr_integral of the heavier rig, flown offline from its initial state: on
    the rig it was flown on, sample for sample; on the rig file, a tenth of a radian off
    in elevation; on heli identify's overlay, back within a few encoder counts."""
    bag = runs["part3_lqr_integral"][0]
    scenario = ("--scenario", "part3_lqr_integral")
    same = compare_sim(bag, tmp_path / "same", *scenario, "--rig-file", bag.parent / "rig.yaml")
    assert same["initial_state_from"] == "true state"
    assert all(v == 0.0 for v in same["rms"].values()), same["rms"]
    on_file = compare_sim(bag, tmp_path / "file", *scenario)
    assert on_file["rms"]["elevation"] > 0.05, on_file
    proc = heli("identify", bag, "-o", tmp_path / "overlay.yaml")
    assert proc.returncode == 0, proc.stderr
    fitted = compare_sim(bag, tmp_path / "fitted", *scenario, "--rig-file",
                         tmp_path / "overlay.yaml")
    for name in ("pitch", "elevation", "travel"):
        assert fitted["rms"][name] < 0.1 * on_file["rms"][name], (name, fitted, on_file)
    assert fitted["rms"]["elevation"] < 0.005, fitted


def test_compare_sim_without_a_scenario_says_how_to_name_one(runs, tmp_path):
    bag = runs["part2_pd"][0]   # in a directory not named like any scenario
    proc = heli("analyze", bag, "-o", tmp_path, "--compare-sim")
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "--scenario" in lines[0] and "Traceback" not in proc.stderr
