"""Verbs for machines without ros2cli: `heli param` through the standard parameter
services (values as ros2 param reads them, refusals printed with their reason, exit
non-zero), and `heli run` resolving executables exactly as the ament index does."""

import os
import re
import subprocess
import time
from pathlib import Path

import pytest

from heli_common.parameter_values import ParamError, parse_value, to_parameter_value


def test_values_parse_like_ros2_param():
    assert parse_value("true") is True
    assert parse_value("7") == 7 and parse_value("2.5") == 2.5
    assert parse_value("[90, 25, 90]") == [90, 25, 90]
    assert parse_value("[1, 2.5]") == [1.0, 2.5]
    assert parse_value("abc") == "abc"
    assert parse_value("[a, b]") == ["a", "b"]


def test_integers_for_a_double_array_parameter_are_sent_as_doubles():
    from rcl_interfaces.msg import ParameterType as T

    pv = to_parameter_value([90, 25, 90], T.PARAMETER_DOUBLE_ARRAY)
    assert pv.type == T.PARAMETER_DOUBLE_ARRAY and list(pv.double_array_value) == [90.0, 25.0, 90.0]
    assert to_parameter_value([90, 25, 90]).type == T.PARAMETER_INTEGER_ARRAY
    assert to_parameter_value(5, T.PARAMETER_DOUBLE).double_value == 5.0
    whole = to_parameter_value(2.0, T.PARAMETER_INTEGER)
    assert whole.type == T.PARAMETER_INTEGER and whole.integer_value == 2
    # What does not fit the declared type goes as its own: the node refuses it, saying why.
    assert to_parameter_value("fast", T.PARAMETER_DOUBLE).string_value == "fast"
    with pytest.raises(ParamError, match=r"cannot send \[\] as a parameter value"):
        to_parameter_value([])


def heli(*args):
    return subprocess.run(["heli", *args], capture_output=True, text=True, timeout=30)


def test_param_get_set_list_on_a_running_node(processes):
    from heli_bringup.processes import start_node

    processes.append(start_node("heli_control", "open_loop", params={"v_s": 6.6}))
    names = heli("param", "list", "open_loop")
    assert names.returncode == 0, names.stderr
    assert {"v_s", "v_d", "use_sim_time"} <= set(names.stdout.split())
    got = heli("param", "get", "open_loop", "v_s")
    assert got.returncode == 0 and got.stdout.strip() == "double: 6.6"
    # an integer for a double parameter is taken as a double, as the node declared it
    assert heli("param", "set", "/open_loop", "v_s", "7").returncode == 0
    assert heli("param", "get", "open_loop", "v_s").stdout.strip() == "double: 7.0"
    refused = heli("param", "set", "open_loop", "v_s", "99")
    assert refused.returncode == 1
    assert "refused" in refused.stderr and "v_s" in refused.stderr
    assert heli("param", "get", "open_loop", "v_s").stdout.strip() == "double: 7.0"
    ro = heli("param", "set", "open_loop", "executor", "single_threaded")
    assert ro.returncode == 1 and "read-only" in ro.stderr.lower().replace("read only", "read-only")
    missing = heli("param", "get", "open_loop", "no_such")
    assert missing.returncode == 1 and "no_such" in missing.stderr


def test_param_json_and_dump_say_what_the_node_holds(processes):
    import json

    import yaml

    from heli_bringup.processes import start_node
    from heli_common.runtime import PrivateContext
    from heli_control.open_loop import OpenLoop

    processes.append(start_node("heli_control", "open_loop", params={"v_s": 6.6, "v_d": -0.25}))
    with PrivateContext() as ros:  # the oracle: the node's own declarations, in this process
        here = ros.add(OpenLoop(context=ros.context), spin=False)
        v_s = here.describe_parameter("v_s")
        defaults = {n: here.get_parameter(n).value for n in ("executor", "use_sim_time")}
    got = heli("param", "get", "open_loop", "v_s", "--json")
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout) == {"node": "/open_loop", "name": "v_s", "type": "double",
                                      "value": 6.6}
    described = json.loads(heli("param", "describe", "open_loop", "v_s", "--json").stdout)
    assert described["description"] == v_s.description and described["read_only"] is False
    assert described["ranges"] == [[r.from_value, r.to_value] for r in v_s.floating_point_range]
    # The client node takes ROS arguments: at debug level rcl's own log lines show.
    dumped = heli("param", "dump", "open_loop", "--json", "--ros-args", "--log-level", "debug")
    assert "[DEBUG]" in dumped.stderr, dumped.stderr
    values = json.loads(dumped.stdout)["parameters"]
    assert values["v_s"] == 6.6 and values["v_d"] == -0.25
    assert {n: values[n] for n in defaults} == defaults
    # The text form is a params file, read back as rcl would read it with --params-file.
    text = yaml.safe_load(heli("param", "dump", "open_loop").stdout)
    assert text["/open_loop"]["ros__parameters"] == values


def test_param_on_a_node_that_is_not_there_says_so():
    r = heli("param", "list", "nobody_here")
    assert r.returncode == 1 and "no node /nobody_here found" in r.stderr, r.stderr


def _declared_executables() -> dict[str, list[str]]:
    """Each package's console_scripts, read from its setup.py in the source tree."""
    root = Path(__file__).resolve().parents[1]
    declared = {}
    for setup_py in sorted(root.glob("heli_*/setup.py")):
        text = setup_py.read_text()
        if '"console_scripts"' not in text:
            continue
        scripts = text.split('"console_scripts"', 1)[1].split("]", 1)[0]
        declared[setup_py.parent.name] = re.findall(r'"([\w-]+) = [\w.]+:\w+"', scripts)
    return declared


def test_heli_run_finds_each_declared_executable_where_colcon_installed_it():
    from heli_bringup.processes import executable_path

    install = Path(os.environ["HELI_ROOT"]) / "install"
    declared = _declared_executables()
    assert {"heli_plant", "heli_control", "heli_record"} <= set(declared)
    assert {"sim", "controller", "record"} <= {n for names in declared.values() for n in names}
    for pkg, names in declared.items():
        for name in names:
            assert executable_path(pkg, name) == install / pkg / "lib" / pkg / name
    r = heli("run", "heli_control", "no_such_exe")
    assert r.returncode == 2 and "open_loop" in r.stderr and "controller" in r.stderr
    r = heli("run", "no_such_package", "x")
    assert r.returncode == 2 and "no_such_package" in r.stderr


def test_heli_record_runs_the_recorder_with_its_flags(tmp_path):
    import signal

    bag = tmp_path / "bag"
    proc = subprocess.Popen(["heli", "record", "-o", str(bag), "--storage", "sqlite3",
                             "/heli/measurement"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while not (bag / "metadata.yaml").exists():
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()  # then its output can be read to the end
            pytest.fail(f"no bag at {bag} within 60 s:\n{proc.communicate(timeout=10)[0]}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "['/heli/measurement']" in out and "(sqlite3)" in out
    assert list(bag.glob("*.db3"))
    again = heli("record", "-o", str(bag))
    assert again.returncode == 2 and "exists" in again.stderr + again.stdout


def test_several_pairs_are_set_atomically_so_the_controller_can_switch_lqr_to_integral(
        processes):
    from heli_bringup.processes import start_node

    ctrl = start_node("heli_control", "controller", params={"mode": "lqr"})
    processes.append(ctrl)
    # Right after the start: `heli param` waits (10 s) for the node's parameter services;
    # a controller still importing on a loaded machine is asked again, up to 60 s.
    deadline = time.monotonic() + 60.0
    first = heli("param", "get", "controller", "mode")
    while first.returncode != 0 and time.monotonic() < deadline:
        assert "no node /controller found within 10 s" in first.stderr, first.stderr
        first = heli("param", "get", "controller", "mode")
    assert first.stdout.strip() == "string: lqr", (first.stderr, ctrl.output())
    # One at a time cannot switch: the 3 weights of lqr do not fit lqr_integral.
    alone = heli("param", "set", "controller", "mode", "lqr_integral")
    assert alone.returncode == 1 and "Q" in alone.stderr, alone.stderr
    # Together but Q still of the wrong size: refused whole, nothing taken.
    wrong = heli("param", "set", "controller", "mode", "lqr_integral", "Q", "[1, 2, 3]")
    assert wrong.returncode == 1 and "refused" in wrong.stderr, wrong.stderr
    assert heli("param", "get", "controller", "mode").stdout.strip() == "string: lqr"
    assert heli("param", "get", "controller", "Q").stdout.strip() != "double array: [1.0, 2.0, 3.0]"
    both = heli("param", "set", "controller", "mode", "lqr_integral",
                "Q", "[20, 25, 90, 30, 40]")
    assert both.returncode == 0, both.stderr
    assert "mode = lqr_integral" in both.stdout and "Q = [20, 25, 90, 30, 40]" in both.stdout
    assert heli("param", "get", "controller", "mode").stdout.strip() == "string: lqr_integral"
    assert heli("param", "get", "controller", "Q").stdout.strip() == \
        "double array: [20.0, 25.0, 90.0, 30.0, 40.0]"
    # One swap, of the whole design (not a refused half-step and then another).
    assert ctrl.output().count("new gains in force: lqr_integral: K=") == 1, ctrl.output()


def test_param_set_with_a_name_but_no_value_is_a_usage_error():
    r = heli("param", "set", "controller", "mode", "lqr_integral", "Q")
    assert r.returncode == 2 and "'Q' has no value" in r.stderr
    twice = heli("param", "set", "controller", "Q", "[1]", "Q", "[2]")
    assert twice.returncode == 2 and "named twice" in twice.stderr
    for extra in (("get", "controller", "Q", "5"), ("list", "controller", "Q")):
        r = heli("param", *extra)
        assert r.returncode == 2 and "unexpected arguments" in r.stderr, (extra, r.stderr)
