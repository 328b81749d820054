"""From a run to the lab report: heli export's tables read back by independent readers
(the csv module, pandas and pyarrow, scipy's loadmat, GNU Octave), the notebook API
of docs/lab-report.md executed as written, heli identify recovering perturbed rig
constants from simulated runs and the lab's own from a lockstep recording, refusing
what a run does not excite, its overlay taken by heli design and the simulator, and
heli report's page opened in a real browser (headless Chromium)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import lab_runs
import numpy as np
import pytest

from heli_plant.model import load_rig

from graph import heli_here  # export, identify, report, design: no node started

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "lab-report.md"
BASE = load_rig()


def heli(*args, cwd=None, timeout=180):
    """`heli ARGS` as a process: one refusal as a user meets it."""
    return subprocess.run(["heli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=dict(os.environ, MPLBACKEND="Agg"))


def one_line(proc) -> str:
    """A refusal: exit status 2 and one line on stderr, no traceback."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def code_blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", DOC.read_text(), flags=re.S)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A simulated run with every topic (an estimator's too): 8 s of hover, elevation
    and pitch steps, on the lab's rig, at the Part IV scenarios' noise."""
    path = tmp_path_factory.mktemp("flown") / "flown" / "bag"
    flight = lab_runs.fly(BASE, 8.0, seed=5)
    lab_runs.write_bag(path, flight, estimator=True)
    return path, flight


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """part3_lqr_integral recorded in lockstep as `heli demo` lays a run out
    (<dir>/part3_lqr_integral/bag): the lab's own rig file, its own simulator. Written
    by `heli sim --record`, the lockstep graph's bag bit for bit (test_offline.py)."""
    run_dir = tmp_path_factory.mktemp("recorded") / "part3_lqr_integral"
    proc = heli_here("sim", "part3_lqr_integral", "--record", run_dir / "bag")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return run_dir


# -- heli export ----------------------------------------------------------------------

def test_export_csv_is_a_table_per_topic_and_one_by_sample_with_units(flown, tmp_path):
    bag, flight = flown
    proc = heli_here("export", bag, "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.stem for p in tmp_path.glob("*.csv"))
    assert names == sorted(["samples", "measurement", "state_true", "state_estimate",
                            "reference", "voltages", "controller", "estimator", "gains",
                            "info"])
    with open(tmp_path / "samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(flight.samples)
    for name in ("seq", "t_s", "pitch_rad", "elevation_rate_rad_s", "v_f_V", "v_s_V",
                 "true_travel_rad", "est_pitch_rad", "cmd_v_s_V", "cmd_v_d_V",
                 "ref_pitch_rad", "ref_elevation_rad"):
        assert name in rows[0], name
    for k in (0, 1, 1234, len(rows) - 1):
        s, (v_s, v_d), row = flight.samples[k], flight.answers[k], rows[k]
        assert int(row["seq"]) == s.seq and float(row["t_s"]) == pytest.approx(s.t, abs=1e-9)
        # Numbers come back exactly (repr), every column from its own message.
        assert float(row["pitch_rad"]) == s.angles[0]
        assert float(row["elevation_rate_rad_s"]) == s.rates[1]
        assert float(row["v_s_V"]) == s.v_f + s.v_b
        assert float(row["true_travel_rad"]) == s.state[4]
        assert float(row["est_pitch_rad"]) == s.state[0] + 0.001
        assert float(row["cmd_v_s_V"]) == v_s and float(row["cmd_v_d_V"]) == v_d
    assert float(rows[int(4.5 / 0.002)]["ref_elevation_rad"]) == 0.15  # 4-7 s: up 0.15
    assert float(rows[int(3.9 / 0.002)]["ref_elevation_rad"]) == 0.0
    with open(tmp_path / "gains.csv", newline="") as f:
        gains = list(csv.DictReader(f))
    L = {(int(g["row"]), int(g["col"])): float(g["value"]) for g in gains
         if g["source"] == "estimator" and g["name"] == "L"}
    assert L == {(i, j): float(3 * i + j) for i in range(6) for j in range(3)}
    poles = {(int(g["row"]), int(g["col"])): float(g["value"]) for g in gains
             if g["source"] == "controller" and g["name"] == "poles"}
    wn = math.sqrt(BASE.K1 * flight.gains["k_pp"])
    assert poles == {(0, 0): -wn, (0, 1): 0.0, (1, 0): -wn, (1, 1): 0.0}
    assert "samples 4001" in proc.stdout


def test_export_json_names_the_files_it_wrote_and_the_rows_of_the_run(flown, tmp_path):
    bag, flight = flown
    proc = heli("export", bag, "-o", tmp_path, "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert sorted(report["files"]) == sorted(p.name for p in tmp_path.glob("*.csv"))
    assert report["rows"]["samples"] == len(flight.samples)
    assert report["missing"] == {} and report["format"] == "csv"


def test_export_parquet_reads_back_with_pandas_and_pyarrow(flown, tmp_path):
    pd = pytest.importorskip("pandas")
    pq = pytest.importorskip("pyarrow.parquet")
    bag, flight = flown
    proc = heli_here("export", bag, "--format", "parquet", "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    s = pd.read_parquet(tmp_path / "samples.parquet")
    assert len(s) == len(flight.samples)
    assert s["travel_rad"].tolist() == [x.angles[2] for x in flight.samples]
    assert s["seq"].dtype.kind == "i"
    controller = pq.read_table(tmp_path / "controller.parquet").to_pydict()
    assert controller["mode"] == ["pd"]
    assert controller["k_pp"] == [pytest.approx(flight.gains["k_pp"])]
    estimator = pd.read_parquet(tmp_path / "estimator.parquet")
    assert estimator["measured"].tolist() == ["pitch elevation travel"]


def test_export_mat_is_a_struct_per_table_that_scipy_loadmat_reads(flown, tmp_path):
    from scipy.io import loadmat

    bag, flight = flown
    proc = heli_here("export", bag, "--format", "mat", "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    m = loadmat(tmp_path / "flown.mat", squeeze_me=False, struct_as_record=True)
    samples = m["samples"][0, 0]
    assert samples["pitch_rad"].shape == (len(flight.samples), 1)
    assert samples["v_d_V"][100, 0] == flight.samples[100].v_f - flight.samples[100].v_b
    est = m["estimator"][0, 0]
    assert np.array_equal(est["L"], np.arange(18.0).reshape(6, 3))
    assert [str(c[0]) for c in est["measured"][:, 0]] == ["pitch", "elevation", "travel"]
    ctl = m["controller"][0, 0]
    wn = math.sqrt(BASE.K1 * flight.gains["k_pp"])
    assert np.allclose(ctl["poles"][:, 0], [-wn, -wn]) and ctl["poles"].dtype.kind == "c"
    assert str(ctl["mode"][0]) == "pd" and ctl["K"].shape == (0, 0)
    assert str(m["info"][0, 0]["label"][0]) == "flown"


def test_the_mat_file_loads_in_gnu_octave_as_the_docs_show(flown, tmp_path):
    octave = shutil.which("octave-cli")
    if octave is None:
        pytest.skip("GNU Octave is not installed (Debian: apt-get install octave)")
    bag, flight = flown
    assert heli_here("export", bag, "--format", "mat", "-o", tmp_path).returncode == 0
    (example,) = code_blocks("matlab")
    script = example.replace("p3i.mat", "flown.mat") + (
        "\nfprintf('rows %d\\n', numel(samples.pitch_rad));"
        "\nfprintf('L %d %d %g\\n', size(estimator(end).L), estimator(end).L(6, 3));"
        "\nfprintf('pole %g\\n', real(controller(end).poles(1)));"
        "\nfprintf('mode %s\\n', controller(end).mode);")
    proc = subprocess.run([octave, "--norc", "--quiet", "--no-window-system", "--eval", script],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    wn = math.sqrt(BASE.K1 * flight.gains["k_pp"])
    assert f"rows {len(flight.samples)}" in proc.stdout
    assert "L 6 3 17" in proc.stdout and "mode pd" in proc.stdout
    assert float(re.search(r"pole (\S+)", proc.stdout).group(1)) == pytest.approx(-wn, rel=1e-5)


def test_export_of_a_bag_lacking_topics_writes_what_it_has_and_names_the_rest(tmp_path):
    flight = lab_runs.fly(BASE, 1.0)
    bag = lab_runs.write_bag(tmp_path / "partial", flight, truth=False)
    proc = heli_here("export", bag, "-o", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert "no state_true table (the true state): the bag lacks /heli/state_true" in proc.stdout
    assert not (tmp_path / "out" / "state_true.csv").exists()
    with open(tmp_path / "out" / "samples.csv", newline="") as f:
        header = next(csv.reader(f))
    assert "pitch_rad" in header and not any(h.startswith("true_") for h in header)


# -- the notebook API -----------------------------------------------------------------

def test_the_notebook_example_of_the_docs_runs_as_written(recorded, tmp_path, monkeypatch,
                                                          capsys):
    (runs := tmp_path / "runs").mkdir()
    (runs / "p3i").symlink_to(recorded / "bag")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    (example,) = code_blocks("python")
    namespace: dict = {}
    exec(compile(example, str(DOC), "exec"), namespace)
    assert namespace["K"].shape == (2, 5)
    s, run = namespace["s"], namespace["run"]
    assert len(s) == run["measurement"]["seq"].nunique() > 12000  # 25 s at 500 Hz
    assert {"t_s", "elevation_rate_rad_s", "ref_elevation_rate_rad_s",
            "cmd_v_s_V"} <= set(s.columns)
    assert "elevation_rate_rad_s" in capsys.readouterr().out


def test_without_pandas_the_tables_are_numpy_record_arrays(flown, monkeypatch):
    from heli_analysis.tables import design, load_run

    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas fails
    run = load_run(flown[0])
    assert isinstance(run["samples"], np.recarray)
    assert run["samples"].pitch_rad.size == len(flown[1].samples)
    assert run["controller"].mode[0] == "pd"
    assert np.array_equal(design(run, "estimator")["L"], np.arange(18.0).reshape(6, 3))


# -- heli identify --------------------------------------------------------------------

PERTURBED = {
    "another rig's hover voltage, heavier head": dict(v_s0=7.2, J_p=BASE.J_p * 1.1,
                                                      J_e=BASE.J_e * 0.93,
                                                      J_lambda=BASE.J_lambda * 1.05),
    "a lighter rig": dict(v_s0=6.9, J_p=BASE.J_p * 0.92, J_e=BASE.J_e * 1.06,
                          J_lambda=BASE.J_lambda * 0.96),
}


def truth_of(rig) -> dict[str, float]:
    return {"V_s0": rig.params.v_s0, "K_f": rig.K_f, "K1": rig.K1, "K2": rig.K2, "K3": rig.K3}


@pytest.mark.parametrize("case", list(PERTURBED))
def test_identify_recovers_perturbed_constants_within_2_percent(case, tmp_path):
    rig = BASE.with_params(**PERTURBED[case])
    bag = lab_runs.write_bag(tmp_path / "run", lab_runs.fly(rig, 19.0, seed=7))
    proc = heli_here("identify", bag, "-o", tmp_path / "overlay.yaml", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["refused"] == {}
    for name, true in truth_of(rig).items():
        e = report["estimates"][name]
        low, high = e["ci95"]
        assert abs(e["value"] / true - 1) < 0.02 or low <= true <= high, (name, e, true)
        assert abs(e["value"] / true - 1) < 0.02, (name, e, true)
    # The overlay is that rig: the fitted constants over the base rig file.
    fitted = load_rig(tmp_path / "overlay.yaml")
    for name, true in truth_of(rig).items():
        value = fitted.params.v_s0 if name == "V_s0" else getattr(fitted, name)
        assert value == pytest.approx(report["estimates"][name]["value"], rel=1e-9)
        assert value == pytest.approx(true, rel=0.02)
    assert fitted.params.g == BASE.params.g and fitted.params.m_c == BASE.params.m_c


def test_identify_on_a_recording_of_the_lab_rig_returns_the_rig_files_values(recorded,
                                                                             tmp_path):
    proc = heli_here("identify", recorded / "bag", "-o", tmp_path / "overlay.yaml", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["refused"] == {}
    for name, value in truth_of(BASE).items():
        e = report["estimates"][name]
        assert e["rig_file"] == pytest.approx(value)
        low, high = e["ci95"]
        assert low <= value <= high, (name, e)
        assert e["value"] == pytest.approx(value, rel=0.02)
    assert set(report["residual_rms_rad"]) == {"pitch", "elevation", "travel"}


def test_a_hover_identifies_the_hover_voltage_and_refuses_the_gains_by_name(tmp_path):
    rig = BASE.with_params(v_s0=7.1)
    bag = lab_runs.write_bag(tmp_path / "hover", lab_runs.fly(rig, 10.0, lab_runs.HOVER))
    proc = heli_here("identify", bag, "-o", tmp_path / "overlay.yaml")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert re.search(r"^V_s0\s+7\.\d+\s+\[", out, re.M), out
    for name, manoeuvre in (("K1", "a pitch step"), ("K2", "an elevation-rate step"),
                            ("K3", "travel motion")):
        assert re.search(rf"^{name}: not excited by this run .*it needs {manoeuvre}", out,
                         re.M), out
    overlay = load_rig(tmp_path / "overlay.yaml")
    assert overlay.params.v_s0 == pytest.approx(7.1, rel=0.02)
    assert overlay.params.J_p is None and overlay.params.J_e is None  # the point masses
    refused = one_line(heli_here("identify", bag, "--params", "K1", "-o", tmp_path / "k1.yaml"))
    assert "K1: not excited by this run" in refused and "a pitch step" in refused
    assert not (tmp_path / "k1.yaml").exists()


def test_identify_refuses_a_run_that_never_leaves_the_stop(tmp_path):
    rest = lab_runs.fly(BASE, 4.0, segments=((0.0, -0.48, 0.0),), believed_v_s0=0.0,
                        x0=(0.0, 0.0, -0.48, 0.0, 0.0, 0.0))
    line = one_line(heli_here("identify", lab_runs.write_bag(tmp_path / "rest", rest),
                              cwd=tmp_path))
    assert "stays off the stops" in line and "heli up part3_lqr_integral" in line


def test_every_verb_refuses_a_bag_it_cannot_use_in_one_line(tmp_path):
    missing = tmp_path / "nowhere"
    # In this process as the command runs it; the first once more as a user's process.
    assert str(missing) in one_line(heli("export", missing, cwd=tmp_path))
    for verb in ("export", "identify", "report"):
        assert str(missing) in one_line(heli_here(verb, missing, cwd=tmp_path)), verb
    flight = lab_runs.fly(BASE, 1.0)
    no_measurement = lab_runs.write_bag(tmp_path / "blind" / "bag", flight, measurement=False,
                                        truth=False)
    for verb in ("identify", "report"):
        line = one_line(heli_here(verb, no_measurement, cwd=tmp_path))
        assert "lacks /heli/measurement" in line, verb
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no bag" in one_line(heli("report", empty))


def test_the_overlay_is_taken_by_heli_design_and_the_simulator(tmp_path):
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(f"base: {ROOT / 'config' / 'helicopter.yaml'}\n"
                       "rig:\n  v_s0: 7.2\n  J_p: 0.05\n")
    rig = load_rig(overlay)
    assert rig.K1 == pytest.approx(rig.K_f * rig.params.l_p / 0.05)
    params = tmp_path / "params.yaml"
    params.write_text(f"controller:\n  ros__parameters:\n    rig_file: {overlay}\n")
    proc = heli_here("design", params, "--json")
    assert proc.returncode == 0, proc.stderr
    design = json.loads(proc.stdout)["rig"]
    assert design["V_s_star"] == pytest.approx(7.2) and design["K1"] == pytest.approx(rig.K1)
    assert design["J_p"] == pytest.approx(0.05)
    from heli_bringup.processes import executable_path
    sim = subprocess.run([str(executable_path("heli_plant", "sim")), "--ros-args", "-p",
                          f"rig_file:={overlay}", "-p", "mode:=lockstep", "-p",
                          "lockstep_timeout:=0.2"], capture_output=True, text=True, timeout=60)
    assert "true V_s0=7.2 V" in sim.stdout + sim.stderr, sim.stdout + sim.stderr


# -- heli report ----------------------------------------------------------------------

def test_report_json_names_the_page_and_the_figures_it_embeds(flown, tmp_path):
    page = tmp_path / "flown.html"
    proc = heli("report", flown[0].parent, "--no-identify", "--no-compare-sim", "-o", page,
                "--json")
    assert proc.returncode == 0, proc.stderr
    made = json.loads(proc.stdout)
    assert made["report"] == str(page.resolve()) and made["identified"] == []
    embedded = re.findall(r'<img[^>]* alt="([^"]+)"', page.read_text())
    assert sorted(made["figures"]) == sorted(embedded) and "estimates.png" in embedded


def test_the_report_is_one_page_with_every_figure_loaded_in_a_real_browser(recorded, flown,
                                                                           tmp_path):
    from browser import Chromium, find_chromium

    def report(run_dir, out, *options, least=()):
        """The page, and the figures it says it holds (at least `least`)."""
        proc = heli_here("report", run_dir, *options, "-o", out)
        assert proc.returncode == 0, proc.stderr
        figures = re.search(r"figures (.*?)(;|$)", proc.stdout, re.M).group(1).split(", ")
        assert set(least) <= set(figures), figures
        return out, figures

    pages = {"recorded": report(recorded, tmp_path / "recorded.html",
                                least=("references.png", "voltages.png", "poles.png")),
             "flown": report(flown[0].parent, tmp_path / "flown.html", "--no-identify",
                             least=("references.png", "estimates.png", "voltages.png",
                                    "poles.png"))}
    page = pages["recorded"][0].read_text()
    for heading in ("Scenario and configuration", "Gains and poles in force", "Figures",
                    "Step and estimation metrics", "Rig constants", "Reproduce"):
        assert f"<h2>{heading}</h2>" in page, heading
    assert "heli up part3_lqr_integral --lockstep --record" in page
    assert "Part III.3: LQR with integral action" in page
    assert re.search(r"K1</td><td>0\.600551</td><td>0\.6\d+</td>", page), \
        "K1 identified beside the rig file's"
    assert "Scenario not known" in pages["flown"][0].read_text()
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium)")
    with Chromium(chromium) as browser:
        for name, (path, figures) in pages.items():
            load = browser.open(path)
            assert load.title.startswith("heli run report"), name
            shown = {i["alt"]: i for i in load.images}
            assert set(shown) == set(figures), (name, sorted(shown))
            for img in shown.values():
                assert img["complete"] and img["width"] > 300 and img["height"] > 300, img
            assert load.failed == [] and load.errors == [], (load.failed, load.errors)
            others = [u for u in load.requests if not (u.startswith("data:image/png")
                                                       or u == path.resolve().as_uri())]
            assert others == [], f"{name} loads from elsewhere: {others}"
            (tmp_path / f"{name}.png").write_bytes(load.screenshot)


def test_progress_bars_draw_on_a_terminal_and_stay_quiet_elsewhere(tmp_path):
    import io

    from heli_analysis.progress import Progress

    shown = io.StringIO()
    with Progress("fitting", unit="jacobian", enabled=True, file=shown) as bar:
        for _ in range(3):
            bar.step()
    assert "fitting" in shown.getvalue()
    quiet = io.StringIO()  # not a terminal: nothing, unless asked for
    with Progress("reading", unit="msg", file=quiet) as bar:
        bar.to(500, 1000)
    assert quiet.getvalue() == ""
