"""A student flies their own law and estimator without editing ours
(docs/your-own-controller.md): the worked example package in examples/ builds on its own
into a prefix of its own; heli's controller and estimator nodes load its classes by
name and fly the lab's steps with them in lockstep; a law or estimator that raises or
answers NaN gets 0 V on the motors for those samples and never takes a node down; a
class that cannot be loaded ends the node at start, exit 2, naming the string."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from heli_bag.bagio import read_bag
from heli_common import topics
from heli_control.safety import HOLD_SAMPLES

from bagtools import unique_seqs

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "heli_my_controller"
T = 0.002
LAW = "heli_my_controller.pole_placement:PolePlacement"

#: The test's own broken classes: the example's, failing on some samples.
FLAKY = '''
    import math

    from heli_my_controller.differencing import Differencing
    from heli_my_controller.pole_placement import PolePlacement


    class FlakyLaw(PolePlacement):
        def step(self, x, r, t_ns):
            t = t_ns * 1e-9
            if 1.0 <= t < 1.2:
                raise ZeroDivisionError("the law broke")
            if 2.0 <= t < 2.2:
                return math.nan, 0.0
            return super().step(x, r, t_ns)


    class FlakyEstimator(Differencing):
        def step(self, seq, y, v_f, v_b):
            if 3.0 <= seq * 0.002 < 3.2:
                raise RuntimeError("the estimator broke")
            return super().step(seq, y, v_f, v_b)
'''
FLAKY_SCENARIO = '''
    heli_scenario:
      ros__parameters:
        nodes: [heli_plant/sim, heli_estimator/estimator, heli_control/controller]
        mode: lockstep
        duration: 4.0
    sim:
      ros__parameters:
        initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    estimator:
      ros__parameters:
        estimator: flaky:FlakyEstimator
    controller:
      ros__parameters:
        law: flaky:FlakyLaw
        state_source: estimate
'''


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The example built with colcon into a prefix of its own (not heli's install/: the
    repository's `make build` skips examples/, COLCON_IGNORE), and the environment
    that sourcing its local_setup gives: the prefix and its site-packages first."""
    base = tmp_path_factory.mktemp("own_controller")
    proc = subprocess.run(
        ["colcon", "--log-base", str(base / "log"), "build", "--base-paths", str(EXAMPLE),
         "--build-base", str(base / "build"), "--install-base", str(base / "install"),
         "--event-handlers", "console_cohesion-"],
        cwd=base, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = base / "install" / "heli_my_controller"
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ, HELI_CONFIG_PATH="")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(site), env.get("PYTHONPATH")]))
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        filter(None, [str(prefix), env.get("AMENT_PREFIX_PATH")]))
    return env, prefix


def heli_up(scenario: Path, bag: Path, env: dict) -> str:
    proc = subprocess.run(["heli", "up", str(scenario), "--record", str(bag)], env=env,
                          capture_output=True, text=True, timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    return out


def by_seq(series) -> dict[int, object]:
    return {int(m.seq): m for m in series.messages}


def test_the_example_builds_on_its_own_and_not_with_heli(installed):
    _, prefix = installed
    assert (prefix / "share/ament_index/resource_index/packages/heli_my_controller").is_file()
    assert (ROOT / "examples" / "COLCON_IGNORE").is_file()
    assert not (ROOT / "install" / "heli_my_controller").exists()


def test_the_students_law_on_the_students_estimator_flies_the_labs_steps(installed, tmp_path):
    env, prefix = installed
    scenario = prefix / "share/heli_my_controller/config/my_controller.yaml"
    out = heli_up(scenario, tmp_path / "bag", env)
    assert f"law {LAW}: pole_placement: K=" in out
    series, _ = read_bag(tmp_path / "bag")
    truth = by_seq(series[topics.STATE_TRUE])
    seqs = sorted(truth)
    t = np.array(seqs) * T
    e_dot = np.array([truth[k].elevation_rate for k in seqs])
    e = np.array([truth[k].elevation for k in seqs])
    p = np.array([truth[k].pitch for k in seqs])

    def during(t0, t1):
        return (t >= t0) & (t < t1)

    # The elevation-rate step of 0.5 rad/s from 7 to 9 s: followed by its end, held after.
    assert np.all(np.abs(e_dot[during(8.5, 9.0)] - 0.5) < 0.1), e_dot[during(8.5, 9.0)]
    assert np.all(np.abs(e_dot[during(10.5, 12.0)]) < 0.06)
    assert e[during(11.5, 12.0)].min() > e[during(6.5, 7.0)].max() + 0.5  # it climbed
    # The pitch step of 0.15 rad from 12 to 14 s.
    assert np.all(np.abs(p[during(13.0, 14.0)] - 0.15) < 0.04), p[during(13.0, 14.0)]
    # Every sample answered, from the student's estimates, which follow the truth.
    estimates = by_seq(series[topics.STATE_ESTIMATE])
    assert unique_seqs(series[topics.VOLTAGES].messages) == seqs == sorted(estimates)
    late = [k for k in seqs if k * T >= 1.0]
    error = np.array([estimates[k].elevation_rate - truth[k].elevation_rate for k in late])
    assert np.sqrt(np.mean(error**2)) < 0.02
    status = series[topics.CONTROLLER_STATUS].messages[-1]
    assert status.mode == "pole_placement" and (status.k.rows, status.k.cols) == (2, 5)
    assert series[topics.ESTIMATOR_STATUS].messages[-1].method == "differencing"


def test_a_law_or_estimator_that_fails_gets_0_V_after_a_short_hold_and_no_node_goes_down(
        installed, tmp_path):
    env, _ = installed
    (tmp_path / "flaky.py").write_text(textwrap.dedent(FLAKY))
    env = dict(env, PYTHONPATH=os.pathsep.join([str(tmp_path), env["PYTHONPATH"]]))
    scenario = tmp_path / "flaky.yaml"
    scenario.write_text(textwrap.dedent(FLAKY_SCENARIO))
    out = heli_up(scenario, tmp_path / "bag", env)  # exit 0: no node died
    assert "raised ZeroDivisionError: the law broke" in out
    assert "step returned v_s=nan" in out
    assert "raised RuntimeError: the estimator broke" in out
    series, _ = read_bag(tmp_path / "bag")
    voltages = by_seq(series[topics.VOLTAGES])
    estimates = by_seq(series[topics.STATE_ESTIMATE])
    assert sorted(voltages) == unique_seqs(series[topics.MEASUREMENT].messages)
    failing = [(1.0, 1.2), (2.0, 2.2), (3.0, 3.2)]  # raises, NaN, estimator raises

    def failing_for(k):
        """Samples the failure has lasted at sample k; None: no failure there."""
        for a, b in failing:
            if a <= k * T < b:
                return k - min(j for j in voltages if a <= j * T < b)
        return None

    for k, v in voltages.items():
        n = failing_for(k)
        if n is None or n < HOLD_SAMPLES:
            assert v.v_s > 3.0, (k, v.v_s)  # flying, again after each; held at first
        else:
            assert (v.v_s, v.v_d) == (0.0, 0.0), (k, v.v_s, v.v_d)
    for k, x in estimates.items():
        assert math.isnan(x.elevation) == (3.0 <= k * T < 3.2), k


@pytest.mark.parametrize("node, spec, words", [
    ("controller", "heli_my_controller.pole_placement:Nope",
     "has no Nope (its classes: ['PolePlacement'])"),
    ("controller", "heli_my_controller.pole_placement.PolePlacement",
     "must name a class as package.module:Class"),
    ("controller", "heli_my_controller.differencing:Differencing",
     "Differencing.step(seq, y, v_f, v_b) cannot be called as step(x, r, t_ns)"),
    ("estimator", "heli_my_controller.pole_placement:PolePlacement",
     "PolePlacement.step(x, r, t_ns) cannot be called as step(seq, y, v_f, v_b)"),
    ("estimator", "no_such_package.estimators:Mine",
     "module no_such_package.estimators is not importable"),
])
def test_a_class_that_cannot_be_loaded_ends_the_node_at_start_with_exit_2(installed, node,
                                                                          spec, words):
    from heli_bringup.processes import executable_path

    env, _ = installed
    package = "heli_control" if node == "controller" else "heli_estimator"
    parameter = "law" if node == "controller" else "estimator"
    proc = subprocess.run(
        [str(executable_path(package, node)), "--ros-args", "-p", f"{parameter}:={spec}"],
        env=env, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{node}: {parameter}={spec!r}: ") and words in lines[0], lines[0]


def test_heli_design_reports_the_students_classes_as_they_report_themselves(installed,
                                                                             tmp_path):
    """`heli design` on a file naming a law and an estimator of one's own: each section
    is what the class, made as the node makes it, reports (not the built-in design's
    parameters, which do not apply); a class that cannot be loaded is refused by name."""
    import json

    env, prefix = installed
    scenario = prefix / "share/heli_my_controller/config/my_controller.yaml"
    proc = subprocess.run(["heli", "design", "--json", str(scenario)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    controller, estimator = report["controller"], report["estimator"]
    assert controller["law"] == LAW and controller["mode"] == "pole_placement"
    # the law as the controller node makes it, in the environment the example's
    # local_setup gives
    made = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import json
        from heli_control.interface import load_law
        from heli_plant.model import load_rig
        report = load_law({LAW!r}, load_rig()).report()
        print(json.dumps([report.K.tolist(), len(report.poles)]))""")],
        env=env, capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    K, n_poles = json.loads(made.stdout)
    np.testing.assert_allclose(controller["K"], K)
    assert len(controller["closed_loop_poles"]) == n_poles > 0
    assert "K_pp" not in controller  # a NaN scalar is left out, and the JSON is strict
    assert estimator["estimator"] == "heli_my_controller.differencing:Differencing"
    assert estimator["method"] == "differencing" and "L" not in estimator  # it has none
    assert estimator["measured"] == ["pitch", "elevation", "travel"]
    assert controller["V_s_star"] > 0 and "K_pp" not in controller

    broken = tmp_path / "broken.yaml"
    broken.write_text("controller:\n  ros__parameters:\n    law: no_such_pkg.mod:Law\n")
    proc = subprocess.run(["heli", "design", str(broken)], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1
    assert "controller: law='no_such_pkg.mod:Law': module no_such_pkg.mod is not " \
           "importable" in proc.stderr, proc.stderr
