"""Grading a class (`heli check SPEC --designs DIR`, docs/grading.md): every design of a
folder a row, in parallel processes; a design that passes, fails, raises on
construction, hangs in its step or is unreadable YAML each gets the row it deserves and
the batch goes on to grades.csv and grades.html. Offline engine; the class is flown
once, its hanging law in a batch of its own whose time-out need not cover a flight."""

from __future__ import annotations

import csv
import textwrap
from pathlib import Path

import pytest

from heli_bringup.cli import main
from heli_grade import classroom, spec

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "heli_my_controller"
SPEC = "part2_pd"
#: s: long enough for a real flight on a loaded machine.
TIMEOUT = 30.0


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))


def _controller(path: Path, omega0: float) -> None:
    _write(path, f"""
        controller:
          ros__parameters:
            mode: pd
            omega0: {omega0}
            zeta: 1.0
            K_ep: 15.0
            K_ei: 5.0
            K_ed: 12.0
    """)


def a_class(folder: Path) -> Path:
    """The lab's pitch PD; one at ω0 = 1.5 rad/s (slow: fails rise and settling time);
    a law that raises in its constructor; a law that sleeps for ever in its step; a
    file that is not YAML; a subfolder with no design.yaml."""
    _controller(folder / "ada.yaml", 2.5)
    _controller(folder / "bea.yaml", 1.5)
    _write(folder / "cid" / "design.yaml", "law: cid_law:Refuses\n")
    _write(folder / "cid" / "cid_law.py", """
        from heli_my_controller.pole_placement import PolePlacement

        class Refuses(PolePlacement):
            def __init__(self, *args, **kwargs):
                raise RuntimeError("no gains for this rig")
    """)
    _write(folder / "dan" / "design.yaml", "law: dan_law:Hangs\n")
    _write(folder / "dan" / "dan_law.py", """
        import time

        from heli_my_controller.pole_placement import PolePlacement

        class Hangs(PolePlacement):
            def step(self, x, r, t_ns):
                while True:
                    time.sleep(60)
    """)
    _write(folder / "eve.yaml", "controller: [ros__parameters: {mode: pd\n")
    (folder / "fay").mkdir()
    (folder / "notes.txt").write_text("not a design\n")
    return folder


def grade(folder: Path, out: Path, timeout: float):
    """(exit status, output, {design: CSV record}, HTML page) of `heli check` of folder."""
    import contextlib
    import io

    mp = pytest.MonkeyPatch()
    mp.syspath_prepend(str(EXAMPLE))  # the students' laws extend the example's
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["check", SPEC, "--designs", str(folder), "-o", str(out), "--jobs", "2",
                   "--design-timeout", str(timeout)])
    mp.undo()
    with (out / "grades.csv").open() as f:
        records = {r["design"]: r for r in csv.DictReader(f)}
    return rc, buf.getvalue(), records, (out / "grades.html").read_text()


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """The class but its hanging law, graded once."""
    import shutil

    tmp = tmp_path_factory.mktemp("class")
    folder = a_class(tmp / "designs")
    shutil.rmtree(folder / "dan")
    return grade(folder, tmp / "grades", TIMEOUT)


#: s: a hung law is killed at the design timeout, however long a real flight takes; a
#: batch with no real flight in it can have a short one.
HUNG_TIMEOUT = 5.0


@pytest.fixture(scope="module")
def hung(tmp_path_factory):
    """The hanging law and the file that is not YAML, after it, graded once."""
    import shutil

    tmp = tmp_path_factory.mktemp("hung")
    folder = a_class(tmp / "designs")
    for name in ("ada", "bea", "cid", "fay"):
        shutil.rmtree(folder / name, ignore_errors=True)
        (folder / f"{name}.yaml").unlink(missing_ok=True)
    return grade(folder, tmp / "grades", HUNG_TIMEOUT)


def test_a_class_is_a_row_per_design_and_exit_1_when_any_fails(graded, hung):
    rc, text, records, _ = graded
    assert rc == 1
    assert list(records) == ["ada", "bea", "cid", "eve", "fay"]
    assert "notes" not in text
    assert [records[n]["passed"] for n in records] == ["True"] + ["False"] * 4
    rc, _, records, _ = hung
    assert rc == 1 and list(records) == ["dan", "eve"]  # the batch went on after the hang
    assert [records[n]["passed"] for n in records] == ["False"] * 2


def test_the_labs_design_passes_every_bound_and_a_slow_one_fails_its_pitch_steps(graded):
    _, _, records, _ = graded
    ada, bea = records["ada"], records["bea"]
    assert ada["status"] == "pass" and ada["bounds_passed"] == ada["bounds"] != "0"
    assert bea["status"] == "fail"
    rise = "pitch step at 6 s (0 -> 0.1): rise_time"
    assert float(bea[f"{rise} passed"]) == 0.0 and float(ada[f"{rise} passed"]) == 1.0
    assert float(bea[rise]) > spec.load_spec(SPEC).steps[0].bounds["rise_time"]
    assert rise in bea["failing"]
    assert all(n.startswith("pitch step") for n in bea["failing"].split("; ")
               if n) and "run:" not in bea["failing"]


def test_a_law_that_raises_hangs_or_is_no_yaml_is_a_failed_row_with_its_reason(graded, hung):
    records = {**graded[2], "dan": hung[2]["dan"]}
    assert records["cid"]["status"] == "refused"
    assert "no gains for this rig" in records["cid"]["reason"]
    assert records["dan"]["status"] == "timeout"
    assert "timed out" in records["dan"]["reason"] and "killed" in records["dan"]["reason"]
    assert f"after {HUNG_TIMEOUT:g} s" in records["dan"]["reason"]
    for eve in (records["eve"], hung[2]["eve"]):
        assert eve["status"] == "refused" and "eve.yaml" in eve["reason"]
    assert records["fay"]["status"] == "refused" and "design.yaml" in records["fay"]["reason"]
    for n in ("cid", "dan", "eve", "fay"):
        assert records[n]["bounds"] == "0"


def test_the_html_summary_shows_each_bound_and_the_failing_value(graded, hung):
    _, _, records, page = graded
    rise = "pitch step at 6 s (0 -> 0.1): rise_time"
    assert page.count("<tr>") == 1 + len(records)
    assert f"FAIL {float(records['bea'][rise]):.4g}" in page
    assert "no gains for this rig" in page
    _, _, records, page = hung
    assert page.count("<tr>") == 1 + len(records) and "TIMEOUT" in page


def test_a_class_on_a_family_of_rigs_is_the_same_fractions_as_heli_check_rigs(
        tmp_path, capsys):
    """Each row on two rigs is what `heli check --rigs 2` says of that design alone."""
    import json

    folder = tmp_path / "designs"
    _controller(folder / "ada.yaml", 2.5)
    rc = main(["check", SPEC, "--designs", str(folder), "-o", str(tmp_path / "g"),
               "--rigs", "2", "--rig-spread", "v_s0=0.1", "--seed", "3", "--jobs", "1"])
    with (tmp_path / "g" / "grades.csv").open() as f:
        row = next(csv.DictReader(f))
    capsys.readouterr()
    alone = main(["check", SPEC, "--config", str(folder / "ada.yaml"), "--rigs", "2",
                  "--rig-spread", "v_s0=0.1", "--seed", "3", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc == alone
    for b in report["bounds"]:
        assert float(row[f"{b['name']} passed"]) == b["passing_fraction"]
        assert float(row[b["name"]]) == pytest.approx(b["worst"]["measured"], nan_ok=True)


@pytest.mark.timeout(300)
def test_a_class_on_a_dask_cluster_gets_the_rows_of_local_processes(
        graded, tmp_path, monkeypatch):
    """Each design a task, flown in a child interpreter of the worker: the same rows."""
    import os
    import shutil

    from dask.distributed import Client, LocalCluster

    monkeypatch.setenv("PYTHONPATH", f"{EXAMPLE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    folder = a_class(tmp_path / "all")
    for name in ("bea", "dan", "fay"):
        shutil.rmtree(folder / name, ignore_errors=True)
        (folder / f"{name}.yaml").unlink(missing_ok=True)
    s = spec.load_spec(SPEC)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        entries, rows = classroom.grade_class(s, folder, cluster=client, timeout=120.0)
    records = classroom.table(entries, rows)
    assert [r["design"] for r in records] == ["ada", "cid", "eve"]
    here = graded[2]
    for r in records:
        local = here[r["design"]]
        assert {k: str(v) for k, v in r.items() if k != "reason"} == \
            {k: v for k, v in local.items() if k != "reason"}, r["design"]
        # the same reason, of a file in another folder
        assert r["reason"].rpartition("/")[2] == local["reason"].rpartition("/")[2]


@pytest.mark.parametrize("args, says", [
    (["--designs", "{tmp}/none"], "not a folder"),
    (["--designs", "{tmp}"], "no designs"),
    (["--designs", "{tmp}", "--law", "a.b:C"], "--designs grades a folder"),
    (["--designs", "{tmp}", "--design-timeout", "0"], "--design-timeout"),
])
def test_an_unusable_folder_exits_2_naming_it(args, says, tmp_path, capsys):
    argv = ["check", SPEC] + [a.format(tmp=tmp_path) for a in args]
    assert main(argv) == 2
    assert says in capsys.readouterr().err


def test_grades_already_there_are_not_overwritten(tmp_path, capsys):
    _controller(tmp_path / "d" / "ada.yaml", 2.5)
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "grades.csv").write_text("earlier grades\n")
    assert main(["check", SPEC, "--designs", str(tmp_path / "d"), "-o",
                 str(tmp_path / "g")]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "g" / "grades.csv").read_text() == "earlier grades\n"


def test_the_folders_layout_names_each_design_and_its_import_path(tmp_path):
    a_class(tmp_path)
    entries = {e.name: e for e in classroom.find_designs(tmp_path)}
    assert list(entries) == ["ada", "bea", "cid", "dan", "eve", "fay"]
    assert entries["cid"].law == "cid_law:Refuses"
    assert entries["cid"].path == str((tmp_path / "cid").resolve())
    assert entries["ada"].config == str(tmp_path / "ada.yaml") and not entries["ada"].path


def test_make_benchs_check_figures_are_measured_on_a_tiny_class():
    """heli_bench.offline's two figures of heli check, at tiny sizes: measured, named as
    their goals name them, every design flown (speeds are make bench's, not a test's)."""
    from heli_bench import goals, offline

    figures = {**offline.check_one(),
               **offline.check_class(designs=2, rigs=1)}
    named = {g.figure for g in goals.GOALS if g.figure.startswith("check_")}
    assert named == {"check_one_wall_s", "check_class_wall_s"} <= set(figures)
    assert all(figures[n] > 0 for n in named)
    assert figures["check_class_designs"] == 2 and figures["check_class_rigs"] == 1
