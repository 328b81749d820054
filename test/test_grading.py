"""Grading against the lab's specs (config/specs/, docs/grading.md): every lab design
passes its part's spec; a deliberately worse design fails the bounds it should; a law of
one's own flies inside the node's safety wrapper and its failures are graded, never lost;
a recorded run is judged exactly as the flight it records; a spec or design `heli check`
cannot use is refused by name (exit 2). Offline engine only; flights shared per module."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from heli_bringup.cli import main
from heli_grade import design, judge, spec
from heli_grade.check import BODY
from heli_plant.model import STATE_NAMES

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted(p.stem for p in (ROOT / "config" / "specs").glob("*.yaml"))
#: Every part of the lab that flies a step, each with its spec.
PARTS = ("part2_pd", "part2_travel_rate", "part3_lqr", "part3_lqr_integral",
         "part4_observer", "part4_two_sensors")
EXAMPLE = ROOT / "examples" / "heli_my_controller"
LAW = "heli_my_controller.pole_placement:PolePlacement"


def grade(name: str, config: str | None = None, law: str | None = None):
    """(verdicts, flight) of a design on a spec, flown offline."""
    s = spec.load_spec(name)
    d = design.Design(Path(config) if config else None, law)
    flight, run = design.fly(design.build(s, d))
    return judge.judge(s, run), flight


def failed(verdicts) -> set[str]:
    return {v.name for v in verdicts if not v.passed}


def params_file(tmp_path: Path, node: str, values: str) -> str:
    path = tmp_path / f"{node}.yaml"
    path.write_text(f"{node}:\n  ros__parameters:\n" + textwrap.indent(
        textwrap.dedent(values), "    "))
    return str(path)


@pytest.fixture(scope="module")
def lab():
    """{spec: verdicts of the lab's own design}, flown once."""
    return {name: grade(name)[0] for name in SPECS}


def test_every_part_of_the_lab_has_a_spec_that_names_its_scenario():
    assert set(PARTS) <= set(SPECS)
    for name in SPECS:
        s = spec.load_spec(name)
        assert s.steps and s.run, name
        assert set(s.run) == set(spec.RUN_BOUNDS), name
        assert (ROOT / "config" / f"{s.scenario}.yaml").is_file(), s.scenario
    for name in ("part4_observer", "part4_two_sensors"):
        assert set(spec.load_spec(name).estimation) == set(STATE_NAMES)


@pytest.mark.parametrize("name", SPECS)
def test_the_lab_design_passes_its_parts_spec(name, lab):
    verdicts = lab[name]
    assert verdicts and not failed(verdicts), [v for v in verdicts if not v.passed]
    # Every bound is a measured value with room: none passes by being unmeasurable.
    assert all(np.isfinite(v.measured) and v.margin >= 0 for v in verdicts)


def test_anti_windup_off_climbs_into_the_upper_stop_and_fails_exactly_that(tmp_path):
    """The wound-up integrator drives the climb past the reference rate and holds the rig
    on the upper stop: those two bounds fail, every other passes."""
    config = params_file(tmp_path, "controller", """
        mode: lqr_integral
        Q: [90.0, 25.0, 90.0, 50.0, 40.0]
        R: [1.0, 1.0]
        anti_windup: none
    """)
    verdicts, _ = grade("part3_lqr_integral", config)
    assert failed(verdicts) == {
        "elevation_rate step at 7 s (0 -> 0.5): steady_state_error", "run: time_on_stop_s"}
    stop = next(v for v in verdicts if v.name == "run: time_on_stop_s")
    assert 9.0 < stop.at < 11.0 and stop.measured > 10.0  # after the climb, for good


def test_a_pitch_loop_slower_than_the_labs_fails_rise_and_settling_time_only(tmp_path):
    config = params_file(tmp_path, "controller", """
        mode: pd
        omega0: 1.5
        zeta: 1.0
        K_ep: 15.0
        K_ei: 5.0
        K_ed: 12.0
    """)
    verdicts, _ = grade("part2_pd", config)
    bad = failed(verdicts)
    assert {"pitch step at 6 s (0 -> 0.1): rise_time",
            "pitch step at 6 s (0 -> 0.1): settling_time"} <= bad
    assert all(name.startswith("pitch step") for name in bad)
    assert not any(n.endswith("overshoot_pct") for n in bad)  # still critically damped


def test_a_slow_observer_fails_the_estimation_error_bounds(tmp_path):
    """Observer poles at a quarter of the lab's radius (fr = 2): the estimates lag."""
    config = params_file(tmp_path, "estimator", """
        measured: [pitch, elevation, travel]
        fr: 2.0
        spread: 0.39269908169872414
        initial_estimate: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]
    """)
    verdicts, _ = grade("part4_observer", config)
    bad = failed(verdicts)
    assert {"estimation after 2 s: rms elevation",
            "estimation after 2 s: rms elevation_rate"} <= bad


def test_the_labs_two_sensor_tuning_fails_the_spec_a_kalman_filter_meets(lab):
    """Part IV.3's point: the lab's placed poles on y = [e, travel] do not hold the rig
    (it ends on the upper stop); the Kalman design of the same part passes (lab)."""
    verdicts, _ = grade("part4_two_sensors", str(ROOT / "config" / "part4_two_sensors.yaml"))
    bad = failed(verdicts)
    assert "run: time_on_stop_s" in bad
    assert "estimation after 2 s: rms pitch" in bad
    assert not failed(lab["part4_two_sensors"])


def test_a_law_of_ones_own_flies_in_the_safety_wrapper_and_its_failures_are_graded(
        tmp_path, monkeypatch):
    """From 12 s the law raises: the wrapper answers (last good output, then 0 V), the run
    flies to its end, fallback_s fails from 12 s, and the motors get 0 V."""
    (tmp_path / "broken_law.py").write_text(textwrap.dedent("""
        from heli_my_controller.pole_placement import PolePlacement

        class BreaksAt12(PolePlacement):
            def step(self, x, r, t_ns):
                if t_ns >= 12_000_000_000:
                    raise RuntimeError("the law broke")
                return super().step(x, r, t_ns)
    """))
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.syspath_prepend(str(tmp_path))
    own, _ = grade("part3_lqr_integral", law=LAW)
    verdicts, flight = grade("part3_lqr_integral", law="broken_law:BreaksAt12")
    assert flight.samples == flight.graph.plant.last_seq + 1  # no sample lost
    fallback = next(v for v in verdicts if v.name == "run: fallback_s")
    assert not fallback.passed and fallback.at == pytest.approx(12.0)
    assert fallback.measured == pytest.approx(25.0 - 12.0, abs=0.01)
    v = np.asarray(flight.voltages)
    t = np.asarray(flight.t_ns) * 1e-9
    assert np.all(v[t >= 12.01] == 0.0)
    assert next(v for v in own if v.name == "run: fallback_s").passed
    # Before it broke it flew as the law it extends: the same climb (its sink-back is
    # measured until 16 s).
    climb = [v.name for v in own if v.name.startswith("elevation_rate step at 7 s")
             and not v.name.endswith("sink_back")]
    assert [v.measured for v in own if v.name in climb] == \
        [v.measured for v in verdicts if v.name in climb]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """heli check part3_lqr_integral --record BAG --json: (exit status, its JSON, the bag)."""
    bag = tmp_path_factory.mktemp("check") / "p3i"
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["check", "part3_lqr_integral", "--record", str(bag), "--json"])
    return status, json.loads(out.getvalue()), bag


def test_heli_check_passes_the_lab_design_with_exit_0_and_one_json_object(recorded):
    status, report, bag = recorded
    assert status == 0 and report["passed"] and report["spec"] == "part3_lqr_integral"
    assert {"name", "bound", "measured", "margin", "passed", "at"} <= set(report["bounds"][0])
    assert (bag / "metadata.yaml").is_file()


def test_a_recorded_run_is_judged_as_the_flight_it_records(recorded, capsys):
    status, flown, bag = recorded
    assert main(["check", "part3_lqr_integral", "--bag", str(bag), "--json"]) == 0
    judged = json.loads(capsys.readouterr().out)
    # Equal but for the rounding of the stamps read back as seconds (t_s).
    assert [b["name"] for b in judged["bounds"]] == [b["name"] for b in flown["bounds"]]
    for b, f in zip(judged["bounds"], flown["bounds"]):
        assert b["measured"] == pytest.approx(f["measured"], rel=1e-9, abs=1e-12), b["name"]
        assert (b["at"] is None) == (f["at"] is None), b["name"]
        assert b["at"] is None or b["at"] == pytest.approx(f["at"], abs=1e-9), b["name"]


def test_heli_check_exits_1_on_a_failing_run_and_says_where(tmp_path, capsys):
    """A bag of the spec's scenario flown without integral action fails the III.3 spec."""
    bag = tmp_path / "p3"
    assert main(["sim", "part3_lqr", "--record", str(bag)]) == 0
    capsys.readouterr()
    assert main(["check", "part3_lqr_integral", "--bag", str(bag)]) == 1
    out = capsys.readouterr().out
    assert "FAIL at" in out and "run: time_on_stop_s" in out and "heli check: FAIL" in out


def test_the_html_page_is_heli_reports_with_the_table_on_top(recorded, tmp_path):
    _, _, bag = recorded
    page = tmp_path / "check.html"
    assert main(["check", "part3_lqr_integral", "--bag", str(bag), "-o", str(page)]) == 0
    text = page.read_text()
    body = text.split(BODY, 1)[1]
    assert body.startswith("<h1>heli check part3_lqr_integral: PASS</h1>")
    assert body.index("run: fallback_s") < body.index("heli run report")
    assert "<h2>Figures</h2>" in body and "<h2>Step and estimation metrics</h2>" in body


def spec_file(tmp_path: Path, text: str) -> str:
    path = tmp_path / "my_spec.yaml"
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.mark.parametrize("args, says", [
    (["no_such_part"], "no spec named 'no_such_part'; known: ["),
    (["@spec:scenario: part2_pd\nsteps:\n  - {reference: pitch, at: 6, rise: 1}\n"],
     "unknown key steps[0].rise; known: ['reference', 'at', 'rise_time'"),
    (["@spec:scenario: part2_pd\nrun: {saturated_s: -1}\n"],
     "run.saturated_s=-1 must be a finite number >= 0"),
    (["@spec:scenario: part2_pd\nsteps:\n  - {reference: yaw, at: 6, rise_time: 1}\n"],
     "steps[0].reference='yaw' must be one of"),
    (["@spec:scenario: part2_pd\nsteps:\n  - {reference: pitch, at: 6, sink_back: 1}\n"],
     "sink_back bounds an elevation_rate step, not a pitch step"),
    (["@spec:scenario: part2_pd\nduration: 8.0\nsteps:\n  - {reference: pitch, at: 7, "
      "rise_time: 1}\n"], "the run has no pitch step at 7 s (its pitch steps: 6 s)"),
    (["@spec:scenario: no_such_scenario\nrun: {fallback_s: 0}\n"],
     "no scenario named 'no_such_scenario'"),
    (["part3_lqr", "--estimator", "my_pkg.est:Mine"],
     "scenario part3_lqr has no estimator node"),
    (["part3_lqr", "--law", "my_pkg.my_law"], "name a class as pkg.module:Class"),
    (["part3_lqr", "--law", "no_such_pkg.law:Law"], "law='no_such_pkg.law:Law'"),
    (["part3_lqr", "@config:sim:\n  ros__parameters:\n    v_s0: 7.0\n    initial_state: "
      "[0.0, 0.0, -0.48, 0.0, 0.0, 0.0]\n"],
     "sim.v_s0=7.0 differs from scenario part3_lqr's None"),
    (["part3_lqr", "@config:controller:\n  ros__parameters:\n    mode: lqr\n    "
      "Q: [90.0, -25.0, 90.0]\n"], "refused configuration"),
    (["part3_lqr", "--bag", "@missing"], "no such run directory"),
    (["part3_lqr", "--bag", "@missing", "--law", "a.b:C"], "--bag judges a recorded run"),
])
def test_a_spec_or_design_it_cannot_use_exits_2_naming_it(args, says, tmp_path, capsys):
    argv = ["check"]
    for a in args:
        if a.startswith("@spec:"):
            argv.append(spec_file(tmp_path, a[len("@spec:"):]))
        elif a.startswith("@config:"):
            path = tmp_path / "design.yaml"
            path.write_text(a[len("@config:"):])
            argv += ["--config", str(path)]
        elif a == "@missing":
            argv.append(str(tmp_path / "no_run"))
        else:
            argv.append(a)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("heli check: ") and says in err, err


def check_json(argv: list[str], capsys) -> tuple[int, dict]:
    status = main(["check", *argv, "--json"])
    return status, json.loads(capsys.readouterr().out)


def test_a_family_without_spread_is_the_rig_file_flown_again(lab, capsys):
    status, report = check_json(["part2_pd", "--rigs", "2", "--rig-spread", "v_s0=0"], capsys)
    assert status == 0 and report["rigs"] == [{"v_s0": 6.6}, {"v_s0": 6.6}]
    assert [b["name"] for b in report["bounds"]] == [v.name for v in lab["part2_pd"]]
    for b, v in zip(report["bounds"], lab["part2_pd"]):
        assert b["passing_fraction"] == 1.0
        assert b["worst"]["measured"] == pytest.approx(v.measured, rel=1e-9, abs=1e-12)


def test_the_familys_fractions_are_its_rigs_flown_one_by_one(tmp_path, capsys):
    """III.2 on rigs of another hover voltage: without integral action the climb's
    stationary error depends on V_s0, so some rigs fail it; each rig the report lists,
    flown on its own, gives the verdicts counted."""
    status, report = check_json(["part3_lqr", "--rigs", "3", "--rig-spread", "v_s0=0.1",
                                 "--seed", "0"], capsys)
    s = spec.load_spec("part3_lqr")
    per_rig = []
    for i, values in enumerate(report["rigs"]):
        rig = tmp_path / f"rig{i}.yaml"
        rig.write_text(f"base: {ROOT / 'config' / 'helicopter.yaml'}\n"
                       f"rig:\n  v_s0: {values['v_s0']!r}\n")
        g = design.build(s, design.Design(), {"rig_file": str(rig), "v_s0": values["v_s0"]})
        assert g.plant.rig.rig.params.v_s0 == values["v_s0"]
        assert g.controller.rig.params.v_s0 == 6.6  # the design believes the rig file
        per_rig.append(judge.judge(s, design.fly(g)[1]))
    for j, b in enumerate(report["bounds"]):
        column = [verdicts[j] for verdicts in per_rig]
        assert b["passing_fraction"] == sum(v.passed for v in column) / 3, b["name"]
        assert b["worst"]["measured"] == pytest.approx(column[b["worst_rig"]].measured)
    sse = next(b for b in report["bounds"]
               if b["name"] == "elevation_rate step at 7 s (0 -> 0.5): steady_state_error")
    assert sse["passing_fraction"] < 1.0
    assert status == 1 and not report["passed"]


def family_graphs(tmp_path: Path, name: str, v_s0s, config: str | None = None):
    s = spec.load_spec(name)
    graphs = []
    for i, v in enumerate(v_s0s):
        rig = tmp_path / f"rig{i}.yaml"
        rig.write_text(f"base: {ROOT / 'config' / 'helicopter.yaml'}\nrig:\n  v_s0: {v!r}\n")
        d = design.Design(Path(config) if config else None)
        graphs.append(design.build(s, d, {"rig_file": str(rig), "v_s0": v}))
    return s, graphs


def test_a_family_flown_at_once_is_each_rig_flown_alone(tmp_path):
    """The batch engine's runs of three rigs (an observer's estimates, integrators, the
    motors saturating) are the scalar engine's, sample for sample, within 1e-9."""
    from heli_offline import batch

    s, graphs = family_graphs(tmp_path, "part4_observer", (6.1, 6.6, 7.1))
    assert {batch.reason_not_batched(g) for g in graphs} == {None}
    at_once = judge.runs_of_batch(graphs)
    _, again = family_graphs(tmp_path, "part4_observer", (6.1, 6.6, 7.1))
    for run, g in zip(at_once, again):
        alone = design.fly(g)[1]
        assert run is not None and run.t.shape == alone.t.shape
        assert np.abs(run.truth - alone.truth).max() < 1e-9
        assert np.abs(run.estimates - alone.estimates).max() < 1e-9
        assert (run.saturated == alone.saturated).all() and run.saturated.any()
        assert not alone.fallback.any()
        for field in spec.REFERENCE_FIELDS:
            assert (run.references[field] == alone.references[field]).all()


def test_a_rig_whose_state_leaves_the_bounds_is_flown_by_the_nodes_rules(tmp_path):
    """A design whose rates exceed its own max_rate: the safety wrapper answers 0 V in
    the scalar engine; the batch does not model that, so it hands the design back and
    the family's verdicts are the scalar engine's (the fallback bound fails)."""
    config = params_file(tmp_path, "controller", "max_rate: 0.3\n")
    s, graphs = family_graphs(tmp_path, "part3_lqr_integral", (6.4, 6.8), config)
    assert judge.runs_of_batch(graphs) == [None, None]
    verdicts = [judge.judge(s, design.fly(g)[1]) for g in
                family_graphs(tmp_path, "part3_lqr_integral", (6.4, 6.8), config)[1]]
    assert all(any(not v.passed and "fallback" in v.name for v in vs) for vs in verdicts)


@pytest.mark.parametrize("args, says", [
    (["--rig-spread", "J_p=0.1"], "'J_p' is not a rig parameter a family varies"),
    (["--rig-spread", "v_s0=1.5"], "the spread must be a fraction in [0, 1)"),
    (["--rigs", "0"], "--rigs 0: the family needs at least one rig"),
    (["--rigs", "2", "-o", "somewhere"], "--rigs flies a family of rigs"),
])
def test_a_family_it_cannot_draw_exits_2_naming_it(args, says, capsys):
    assert main(["check", "part2_pd", *args]) == 2
    assert says in capsys.readouterr().err
