"""Analysis: step metrics on signals whose rise time, overshoot and settling time are
known in closed form; a synthetic bag analyzed into figures and metrics.json; a bag
without some topics still gets the figures it can."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from heli_analysis import analyze, metrics

DT = 0.002
RUN = 1  # the run id of the bags written here


def first_order(t, t0, tau, k=1.0):
    return np.where(t >= t0, k * (1 - np.exp(-(t - t0) / tau)), 0.0)


def second_order(t, t0, zeta, wn):
    s = np.clip(t - t0, 0, None)
    wd = wn * math.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s)
                                      + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * s))
    return np.where(t >= t0, y, 0.0)


def test_a_first_order_step_rises_in_tau_ln9_and_settles_in_tau_ln50():
    t = np.arange(0, 10, DT)
    r = np.where(t >= 1.0, 1.0, 0.0)
    (s,) = metrics.step_responses(t, r, first_order(t, 1.0, 0.5))
    assert s.t_step == pytest.approx(1.0)
    assert s.rise_time == pytest.approx(0.5 * math.log(9), abs=2 * DT)
    assert s.overshoot_pct == pytest.approx(0.0, abs=1e-6)
    assert s.settling_time == pytest.approx(0.5 * math.log(50), abs=3 * DT)
    assert s.steady_state_error == pytest.approx(0.0, abs=1e-6)


def test_an_underdamped_step_overshoots_by_exp_of_minus_pi_zeta_over_root():
    zeta, wn = 0.3, 4.0
    t = np.arange(0, 12, DT)
    r = np.where(t >= 2.0, 1.0, 0.0)
    (s,) = metrics.step_responses(t, r, second_order(t, 2.0, zeta, wn))
    expected = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert s.overshoot_pct == pytest.approx(expected, rel=0.01)
    assert s.peak == pytest.approx(1 + expected / 100, rel=1e-3)
    assert 0 < s.rise_time < 1.8 / wn  # the textbook's 1.8/wn bound


def test_a_response_short_of_its_reference_has_that_steady_state_error():
    t = np.arange(0, 8, DT)
    r = np.where((t >= 1.0) & (t < 5.0), 0.5, 0.0)
    y = first_order(t, 1.0, 0.2, k=0.4) * (t < 5.0) + \
        np.where(t >= 5.0, 0.4 * np.exp(-(t - 5.0) / 0.2), 0.0)
    up, down = metrics.step_responses(t, r, y)
    assert up.steady_state_error == pytest.approx(0.1, abs=1e-3)
    assert (down.r_from, down.r_to) == (0.5, 0.0)
    assert down.rise_time == pytest.approx(0.2 * math.log(9), abs=2 * DT)


def test_ramps_and_sines_are_not_steps():
    t = np.arange(0, 4, DT)
    assert metrics.find_steps(t, np.sin(2 * t)) == []
    assert metrics.find_steps(t, 0.1 * t) == []


def test_the_reference_in_force_is_the_newest_stamped_at_or_before_t():
    held = metrics.hold_reference([0.0, 7.0, 9.0], [0.0, 0.5, 0.0], [6.9, 7.0, 8.5, 9.5])
    assert held.tolist() == [0.0, 0.5, 0.5, 0.0]


def test_estimation_rms_per_state():
    x = np.zeros((100, 2))
    e = x.copy()
    e[:, 1] = 0.3
    assert metrics.estimation_rms(e, x, ["a", "b"]) == {"a": 0.0, "b": pytest.approx(0.3)}


# -- a synthetic bag --------------------------------------------------------------------

def write_bag(path: Path, *, observer=True, truth=True, tau=0.25, gain=1.0,
              measured_gain=1.0):
    """A 12 s run: elevation-rate step 0.5 on [7, 9) answered by a first-order
    response; truth, an estimate off by 0.01 rad in pitch, voltages with saturation;
    the measured rate is the true one times measured_gain."""
    from heli_bag import bagio

    ts = bagio.project_typestore()
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def hdr(t):
        ns = int(round(t * 1e9))
        return Header(Time(ns // 10**9, ns % 10**9), "")

    w = bagio.BagWriter(path, "mcap")
    w.open()
    conn = {topic: w.add_connection(topic, typ, typestore=ts) for topic, typ in [
        ("/heli/measurement", "heli_msgs/msg/Measurement"),
        ("/heli/reference", "heli_msgs/msg/Reference"),
        ("/heli/voltages", "heli_msgs/msg/Voltages"),
        ("/heli/controller/status", "heli_msgs/msg/ControllerStatus")]
        + ([("/heli/state_estimate", "heli_msgs/msg/State")] if observer else [])
        + ([("/heli/state_true", "heli_msgs/msg/State")] if truth else [])}

    def put(topic, t, msg):
        w.write(conn[topic], int(t * 1e9), ts.serialize_cdr(msg, conn[topic].msgtype))

    Matrix = T["heli_msgs/msg/Matrix"]
    empty = Matrix(0, 0, np.zeros(0))
    put("/heli/controller/status", 0.0, T["heli_msgs/msg/ControllerStatus"](
        hdr(0.0), "lqr", "measurement", empty, empty, empty, empty,
        np.array([-2.0, -3.0, -3.0]), np.array([0.0, 1.0, -1.0]), 3,
        *[math.nan] * 7, 6.6, "none", RUN, "controller", T["builtin_interfaces/msg/Time"](0, 0)))
    for t_ref, value in ((0.0, 0.0), (7.0, 0.5), (9.0, 0.0)):
        put("/heli/reference", 0.0,
            T["heli_msgs/msg/Reference"](hdr(t_ref), 0.0, value, 0.0, 0.0, RUN))
    t = np.arange(0, 12, DT)
    edot = gain * (first_order(t, 7.0, tau, 0.5) - first_order(t, 9.0, tau, 0.5))
    State = T["heli_msgs/msg/State"]
    for k, tk in enumerate(t):
        v_f = 5.0 if 7.0 <= tk < 7.2 else 3.3
        put("/heli/measurement", tk, T["heli_msgs/msg/Measurement"](
            hdr(tk), k, 0.0, 0.0, 0.0, 0.0, measured_gain * edot[k], 0.0, v_f, 3.3, RUN))
        if truth:
            put("/heli/state_true", tk, State(hdr(tk), k, 0.0, 0.0, 0.0, edot[k], 0.0, 0.0, RUN))
        if observer:
            put("/heli/state_estimate", tk,
                State(hdr(tk), k, 0.01, 0.0, 0.0, edot[k], 0.0, 0.0, RUN))
        put("/heli/voltages", tk, T["heli_msgs/msg/Voltages"](hdr(tk), k, 6.6, 0.0, RUN,
                                                               "/controller"))
    w.close()


def test_a_synthetic_bag_gives_the_lab_figures_and_its_known_metrics(tmp_path, capsys):
    from heli_bringup.cli import main

    write_bag(tmp_path / "with", tau=0.25)
    write_bag(tmp_path / "without", tau=0.25, gain=0.8)
    out = tmp_path / "figs"
    assert main(["analyze", str(tmp_path / "with"), "--compare", str(tmp_path / "without"),
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "elevation_rate" in printed and "rise" in printed
    for name in ("references.png", "compare.png", "estimates.png", "voltages.png", "poles.png"):
        assert (out / name).stat().st_size > 10_000, name
    report = json.loads((out / "metrics.json").read_text())
    up, down = report["run"]["steps"]["elevation_rate"]
    assert up["t_step"] == pytest.approx(7.0) and up["r_to"] == 0.5
    assert up["rise_time"] == pytest.approx(0.25 * math.log(9), abs=2 * DT)
    assert up["overshoot_pct"] == pytest.approx(0.0, abs=0.05)  # % (final value still creeping)
    assert up["steady_state_error"] == pytest.approx(0.5 * math.exp(-2 / 0.25), abs=1e-3)
    assert down["t_step"] == pytest.approx(9.0)
    rms = report["run"]["estimation_rms"]
    assert rms["pitch"] == pytest.approx(0.01) and rms["elevation_rate"] == pytest.approx(0.0)
    other = report["compare"]["steps"]["elevation_rate"][0]
    assert other["steady_state_error"] == pytest.approx(0.5 - 0.8 * 0.5, abs=2e-3)
    assert report["run"]["controller"]["poles"][1] == [-3.0, 1.0]


def test_analyze_json_prints_the_metrics_the_first_order_step_has(tmp_path, capsys):
    from heli_bringup.cli import main

    write_bag(tmp_path / "run", tau=0.2)
    assert main(["analyze", str(tmp_path / "run"), "-o", str(tmp_path / "figs"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    up, down = report["run"]["steps"]["elevation_rate"]
    assert up["rise_time"] == pytest.approx(0.2 * math.log(9), abs=2 * DT)
    assert down["t_step"] == pytest.approx(9.0) and down["r_to"] == 0.0
    assert report["run"]["samples"] == round(12 / DT)
    assert report["run"]["estimation_rms"]["pitch"] == pytest.approx(0.01)


def test_a_bag_without_the_estimate_says_so_and_draws_the_rest(tmp_path, capsys):
    from heli_bringup.cli import main

    write_bag(tmp_path / "bag", observer=False)
    out = tmp_path / "figs"
    assert main(["analyze", str(tmp_path / "bag"), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "no estimates.png" in printed and "/heli/state_estimate" in printed
    assert (out / "references.png").exists() and (out / "voltages.png").exists()
    assert not (out / "estimates.png").exists()
    assert json.loads((out / "metrics.json").read_text())["run"]["estimation_rms"] == {}


@pytest.mark.parametrize("truth, observer, source, steady", [
    (True, True, "truth", 0.0), (False, True, "estimate", 0.0),
    (False, False, "measurement", -0.05)])
def test_step_metrics_are_on_the_truth_else_the_estimate_else_the_measurement(
        tmp_path, capsys, truth, observer, source, steady):
    """A simulator's bag has the true state: the step metrics are on it, not on the
    measurement (here 10 % high); without it on the estimate; else on the measurement.
    The report says which."""
    from heli_bringup.cli import main

    write_bag(tmp_path / "bag", truth=truth, observer=observer, measured_gain=1.1)
    out = tmp_path / "figs"
    assert main(["analyze", str(tmp_path / "bag"), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / "metrics.json").read_text())["run"]
    assert report["steps_on"] == source
    assert f"step metrics on the {analyze.SOURCES[source]}" in printed
    up = report["steps"]["elevation_rate"][0]
    assert up["steady_state_error"] == pytest.approx(
        steady + 0.5 * math.exp(-2 / 0.25) * (1.1 if source == "measurement" else 1.0),
        abs=1e-3)


def test_numbers_that_round_to_zero_print_as_zero():
    assert analyze.number(-1.41e-313) == "0" and analyze.number(0.0, " s") == "0 s"
    assert analyze.number(None) == "—" and analyze.number(math.nan) == "—"
    assert analyze.number(0.0123456, " %") == "0.0123 %"
    assert analyze.number(-2e-6) == "-2e-06"


def test_a_path_that_is_no_bag_is_refused(tmp_path, capsys):
    from heli_bringup.cli import main

    assert main(["analyze", str(tmp_path / "nothing"), "-o", str(tmp_path / "o")]) == 2
    assert "no such bag" in capsys.readouterr().err


def test_the_demo_says_only_what_it_drew_and_each_figure_it_announces_exists(tmp_path, capsys):
    """`heli demo` after a run: one line naming the run and the figures drawn; a run
    without an estimator is said to have none (not that its bag "lacks" one), and a
    run with one draws estimates.png without a word against it."""
    from heli_bringup import demo

    write_bag(tmp_path / "plain", observer=False)
    write_bag(tmp_path / "observed")
    plain = demo._analyze("part3_lqr", tmp_path / "plain", tmp_path / "a", estimator=False)
    printed = capsys.readouterr().out
    assert printed.startswith("heli demo: part3_lqr: drew references.png")
    assert "no estimates.png (the scenario runs no estimator)" in printed
    assert "lacks" not in printed
    observed = demo._analyze("part4_observer", tmp_path / "observed", tmp_path / "b",
                             estimator=True)
    printed = capsys.readouterr().out
    assert "estimates.png" in printed and "no estimates" not in printed
    for report in (plain, observed):
        assert report["figures"] and all(Path(f).is_file() for f in report["figures"])
    assert "estimates.png" in {Path(f).name for f in observed["figures"]}
    assert "estimates.png" not in {Path(f).name for f in plain["figures"]}


def test_without_o_the_figures_go_to_analysis_of_the_runs_name(tmp_path, monkeypatch, capsys):
    from heli_analysis.analyze import default_output
    from heli_bringup.cli import main

    run = tmp_path / "runs" / "p3i"
    write_bag(run / "bag")
    monkeypatch.chdir(tmp_path)
    assert main(["analyze", str(run / "bag")]) == 0
    assert f"figures in {tmp_path / 'analysis-p3i'}" in capsys.readouterr().out
    assert (tmp_path / "analysis-p3i" / "metrics.json").is_file()
    mcap = next((run / "bag").glob("*.mcap"))
    assert default_output(mcap) == default_output(run) == "analysis-p3i"
    assert default_output(tmp_path / "elsewhere") == "analysis-elsewhere"


def test_a_realtime_bags_loop_delay_is_printed_from_its_metadata(tmp_path, capsys):
    """The plant's figures as the recorder keeps them in metadata.yaml's custom_data
    (heli.loop_delay); a bag without them (lockstep) prints none."""
    import json

    import yaml

    from heli_bringup.cli import main

    write_bag(tmp_path / "bag")
    assert main(["analyze", str(tmp_path / "bag"), "-o", str(tmp_path / "a")]) == 0
    assert "loop delay" not in capsys.readouterr().out
    meta = tmp_path / "bag" / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"]["custom_data"] = {"heli.loop_delay": json.dumps(
        {"run_id": 7, "samples": 12500, "answered": 12490, "deadline_met": 0.9912,
         "p50_s": 0.00082, "p99_s": 0.00205, "max_s": 0.0041})}
    meta.write_text(yaml.safe_dump(info))
    assert main(["analyze", str(tmp_path / "bag"), "-o", str(tmp_path / "b")]) == 0
    assert ("loop delay p50 0.82 ms, p99 2.05 ms, max 4.1 ms; 99.1 % of 12500 samples "
            "answered within one sample") in capsys.readouterr().out
    report = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert report["run"]["loop_delay"]["p99_s"] == 0.00205
