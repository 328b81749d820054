"""The `heli` command finds its verbs through the packages' entry points (heli.verbs)
and imports a verb's module only when that verb runs: what each call imports is read
from sys.modules of the installed command's process at its exit."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from heli_bringup import cli
from heli_common.verbs import GROUP, Verb

#: The verbs `heli` had when its parser named them itself; each must still be there.
VERBS = ("design", "run", "up", "record", "analyze", "param", "demo", "scope", "doctor",
         "foxglove", "estimate-noise", "export", "identify", "report", "sim", "sweep", "check",
         "bag")


#: Runs the installed `heli` script as its shebang would, then writes every module the
#: process imported to the file named by argv[1] (at exit, as sys.exit leaves).
RUN_AND_LIST = """
import atexit, runpy, sys
out, script = sys.argv[1], sys.argv[2]
atexit.register(lambda: open(out, "w").write("\\n".join(sorted(sys.modules))))
sys.argv = sys.argv[2:]
runpy.run_path(script, run_name="__main__")
"""


def heli(*args: str, timeout: float = 120) -> tuple[subprocess.CompletedProcess, set[str]]:
    """Run the installed `heli`: (the process, every module it imported)."""
    with tempfile.TemporaryDirectory() as tmp:
        listed = Path(tmp) / "modules"
        proc = subprocess.run(
            [sys.executable, "-c", RUN_AND_LIST, str(listed), shutil.which("heli"), *args],
            capture_output=True, text=True, timeout=timeout,
            env={**os.environ, "COLUMNS": "400"})  # help lines unwrapped
        modules = set(listed.read_text().split())
    return proc, modules


def tops(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_heli_design_never_imports_rclpy():
    proc, modules = heli("design", "config/part3_lqr.yaml")
    assert proc.returncode == 0, proc.stderr
    assert "K_f" in proc.stdout and "control" in tops(modules)  # it did design the gains
    assert not tops(modules) & {"rclpy", "rcl_interfaces", "heli_msgs"}, sorted(
        m for m in modules if m.split(".")[0] in ("rclpy", "rcl_interfaces", "heli_msgs"))


def test_heli_up_help_never_imports_python_control_or_scipy():
    proc, modules = heli("up", "--help")
    assert proc.returncode == 0, proc.stderr
    assert "--lockstep" in proc.stdout and "heli_bringup.up" in modules
    assert not tops(modules) & {"control", "scipy"}, sorted(
        m for m in modules if m.split(".")[0] in ("control", "scipy"))


def test_the_top_level_help_lists_every_verb_without_importing_one():
    proc, modules = heli("--help")
    assert proc.returncode == 0, proc.stderr
    registered = cli.find_verbs()
    listing = " ".join(proc.stdout.split())
    for name, verb in registered.items():
        assert f" {name} {verb.help} " in listing, (name, proc.stdout)
    loaded = sorted(v.module for v in registered.values() if v.module in modules)
    assert not loaded, f"`heli --help` imported the verbs' modules {loaded}"
    assert not tops(modules) & {"rclpy", "control", "scipy", "numpy"}, sorted(tops(modules))


def test_an_unknown_verb_gets_argparses_usual_error():
    proc, _ = heli("nosuch")
    assert proc.returncode == 2
    assert "heli: error: argument VERB: invalid choice: 'nosuch'" in proc.stderr
    assert "'design'" in proc.stderr  # the choices named


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_of_before_is_registered_and_takes_its_arguments(verb, capsys):
    """Its own parser, from its own module: `heli VERB --help` as the command runs it."""
    try:
        status = cli.main([verb, "--help"])  # `heli run` answers itself, with 0
    except SystemExit as stop:
        status = stop.code
    out = capsys.readouterr()
    assert status == 0 and f"usage: heli {verb}" in out.out + out.err, out
    assert cli.find_verbs()[verb].module in sys.modules


def test_heli_run_passes_the_rest_of_the_line_to_the_node_untouched():
    """--ros-args is the node's, not the command's: the simulator itself refuses the
    bad mode (exit 2, naming it), which argparse would have refused first."""
    proc = subprocess.run(["heli", "run", "heli_plant", "sim", "--ros-args", "-p",
                           "mode:=bogus"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "mode='bogus' must be one of" in proc.stderr, proc.stderr
    missing = subprocess.run(["heli", "run", "heli_plant", "nosuch"], capture_output=True,
                             text=True, timeout=60)
    assert missing.returncode == 2 and missing.stderr.startswith("heli run: "), missing.stderr


def entry(name: str, value: str) -> EntryPoint:
    return EntryPoint(name=name, value=value, group=GROUP)


def test_two_packages_registering_one_verb_are_named(monkeypatch):
    monkeypatch.setattr(cli, "entry_points", lambda group: [
        entry("design", "heli_analysis.verbs:design"), entry("design", "heli_bringup.verbs:up")])
    with pytest.raises(cli.VerbConflict, match=r"'design' is registered twice: by "
                       r"heli_analysis.verbs:design and by heli_bringup.verbs:up"):
        cli.find_verbs()
    assert cli.main(["design"]) == 2


def test_an_entry_point_that_is_no_verb_is_refused_by_name(monkeypatch):
    monkeypatch.setattr(cli, "entry_points", lambda group: [
        entry("up", "heli_bringup.verbs:up"), entry("odd", "heli_common.verbs:GROUP")])
    with pytest.raises(TypeError, match=r"odd = heli_common.verbs:GROUP .* is a str; it must "
                       r"be a heli_common.verbs.Verb"):
        cli.find_verbs()


def test_a_verb_names_its_module_and_loads_it_only_when_asked():
    verb = Verb("heli_common.topics", "the topic names")
    assert verb.load().__name__ == "heli_common.topics"
    with pytest.raises(ModuleNotFoundError):
        Verb("heli_common.nosuch", "none").load()


def _parsed(*argv: str):
    """`heli argv` as the command parses it (its verb's module loaded)."""
    verbs = cli.find_verbs()
    return cli.parse_args(cli.build_parser(verbs, argv[0]), list(argv))


def test_every_ros_args_section_goes_to_the_node_and_the_rest_to_the_verb():
    args = _parsed("record", "-o", "bag", "--ros-args", "-p", "checkpoint_period:=0.5", "--",
                   "--storage", "sqlite3", "--ros-args", "-r", "__node:=rec2", "--",
                   "/heli/measurement", "/heli/voltages", "--ros-args", "--log-level", "debug")
    assert args.topics == ["/heli/measurement", "/heli/voltages"]
    assert args.storage == "sqlite3" and args.output == "bag"
    assert args.ros_args == ["-p", "checkpoint_period:=0.5", "-r", "__node:=rec2",
                             "--log-level", "debug"]
    # rcl's own reading of the whole line leaves the verb exactly what argparse read
    from rclpy.utilities import remove_ros_args

    assert remove_ros_args(["heli", "record", "-o", "bag", "--ros-args", "-p", "a:=1", "--",
                            "/t"]) == ["heli", "record", "-o", "bag", "/t"]


@pytest.mark.parametrize("verb", ["up", "param", "record", "scope", "foxglove"])
def test_each_verb_that_runs_a_node_takes_ros_args_and_refuses_what_rcl_refuses(verb, capsys):
    first = {"up": ["part2_pd"], "param": ["list", "controller"]}.get(verb, [])
    args = _parsed(verb, *first, "--ros-args", "-p", "use_sim_time:=true", "--",
                   "--ros-args", "--log-level", "warn")
    assert args.ros_args == ["-p", "use_sim_time:=true", "--log-level", "warn"]
    with pytest.raises(SystemExit) as err:
        _parsed(verb, *first, "--ros-args", "--bogus", "--")
    assert err.value.code == 2
    assert "not ROS arguments: ['--bogus']" in capsys.readouterr().err


def test_a_verb_that_runs_no_node_refuses_ros_args(capsys):
    with pytest.raises(SystemExit):
        _parsed("design", "config/part2_pd.yaml", "--ros-args", "-p", "a:=1")
    assert "unrecognized arguments: --ros-args" in capsys.readouterr().err


def test_heli_up_hands_its_ros_args_to_every_node_it_starts(monkeypatch):
    from heli_bringup import processes, up
    from heli_bringup.scenario import load_scenario

    started = {}

    def start_node(package, executable, *, name=None, extra_args=(), **_):
        started[name] = list(extra_args)
        raise processes.ExecutableNotFound("stop here")

    monkeypatch.setattr(processes, "start_node", start_node)
    args = _parsed("up", "part2_pd", "--record", "bag", "--ros-args", "-p",
                   "controller:K_pp:=2.0", "--", "--duration", "1")
    bringup = up.Bringup(load_scenario(args.scenario), echo=None, record=args.record,
                         ros_args=args.ros_args)
    result = bringup.run()
    assert result.status == 1 and "stop here" in result.reason
    assert started == {"record": ["-p", "controller:K_pp:=2.0"]}
    composed = up.Bringup(load_scenario("part2_pd"), echo=None, composed=True,
                          ros_args=args.ros_args)
    argv = composed.plan.composed_argv() + composed.ros_args
    from rclpy.utilities import remove_ros_args

    assert sorted(remove_ros_args(argv)[1:]) == sorted(s.name for s in composed.plan.scenario.nodes)
    assert argv[-2:] == ["-p", "controller:K_pp:=2.0"]
