"""heli sim and heli sweep: the nodes' plain objects flown offline give the node graph's
bag bit for bit, for every lab scenario; the vectorized flight of many designs gives the
scalar engine's metrics; a sweep on a Dask cluster gives the rows of a local one;
refused designs are rows with their reason; the figures come from the CSV alone."""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
from pathlib import Path

import pytest

from heli_bag.compare import compare_bags
from heli_common.scenario import SCENARIO_SECTION, ScenarioError, load_scenario, read_params_file
from heli_offline import batch, designs, engine, graph, outcome, sweep

from graph import heli_here

ROOT = Path(__file__).resolve().parents[1]


def _is_scenario(path: Path) -> bool:
    try:
        return SCENARIO_SECTION in read_params_file(path)
    except ScenarioError:  # not a params file (the rig's numbers)
        return False


SCENARIOS = sorted(p.stem for p in (ROOT / "config").glob("*.yaml") if _is_scenario(p))


def heli(*args, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(["heli", *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


#: The scenario flown to its end in the graph beside heli sim (every node kind, a
#: time-varying Kalman filter); the others over their first GRAPH_WINDOW s of sim time,
#: which hold each one's first reference step and what it saturates (test_goldens holds
#: heli sim's full runs to their recorded digests).
FULL_RUN = "part4_two_sensors_kalman"
GRAPH_WINDOW = 12.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", SCENARIOS)
def test_heli_sim_writes_the_bag_of_the_lockstep_node_graph_bit_for_bit(name, tmp_path):
    """Every message, field by field and bit by bit (the CDR bytes compared), and its
    bag stamp; a scenario that cannot be flown offline is refused by name (exit 2), and
    one whose node refuses its configuration fails as that node does in the graph."""
    window = [] if name == FULL_RUN else ["--duration", f"{GRAPH_WINDOW:g}"]
    offline = heli_here("sim", name, *window, "--record", str(tmp_path / "sim"))
    scenario = load_scenario(name)
    if offline.returncode == 2:
        assert f"{name}.yaml" in offline.stderr, offline.stderr
        live = [s for s in scenario.nodes if (s.package, s.executable) in graph.LIVE]
        assert live or scenario.mode == "realtime", offline.stderr
        said = f"node {live[0].name!r}" if live else "mode realtime"
        assert said in offline.stderr, offline.stderr
        return
    up = heli("up", name, "--lockstep", *window, "--record", str(tmp_path / "up"),
              timeout=240)
    if offline.returncode == 1:
        refusal = offline.stderr.removeprefix("heli sim: ").split(":", 1)
        node, why = refusal[0], refusal[1].strip()
        assert up.returncode == 1 and f"node {node!r} died" in up.stderr, up.stderr
        assert why[:60] in up.stdout + up.stderr, (offline.stderr, up.stdout[-2000:])
        return
    assert offline.returncode == 0, offline.stderr
    assert up.returncode == 0, up.stdout[-3000:] + up.stderr
    assert "did not catch up" not in up.stdout, up.stdout[-3000:]
    assert compare_bags(tmp_path / "up", tmp_path / "sim", stamps=True) == []


def test_each_node_declares_its_builders_defaults(context):
    """The nodes and the offline graph build from one table per node kind: the defaults
    the node declares are its builder's (an empty array declared unset)."""
    from heli_control.build import DEFAULTS as CONTROLLER_DEFAULTS
    from heli_control.controller_node import Controller
    from heli_estimator.build import DEFAULTS as ESTIMATOR_DEFAULTS
    from heli_estimator.estimator_node import Estimator
    from heli_estimator.parameters import plain
    from heli_plant.build import DEFAULTS as SIM_DEFAULTS
    from heli_plant.simulator import Simulator

    for cls, defaults in ((Simulator, SIM_DEFAULTS), (Controller, CONTROLLER_DEFAULTS),
                          (Estimator, ESTIMATOR_DEFAULTS)):
        node = cls(context=context)
        try:
            declared = {k: plain(node.get_parameter(k).value) for k in defaults}
        finally:
            node.destroy_node()
        assert declared == {k: plain(v) for k, v in defaults.items()}, cls.__name__


@pytest.mark.parametrize("name", ["part2_pd", "part2_travel_rate", "part3_lqr",
                                  "part3_lqr_integral", "part4_observer", "part4_two_sensors",
                                  "part4_two_sensors_kalman"])
def test_the_nodes_and_the_offline_graph_build_the_same_objects(context, name):
    """Each node, started in-process on its section of the scenario, runs what the offline
    graph runs: the controller's configuration and gains, the simulated rig, and the
    estimator's design once it has heard the controller's poles."""
    from rclpy.parameter import Parameter

    from heli_common.scenario import load_scenario, node_params
    from heli_control.controller_node import Controller
    from heli_estimator.estimator_node import Estimator
    from heli_plant.simulator import Simulator

    scenario = load_scenario(name)
    g = graph.build(scenario)

    def start(cls, section):
        return cls(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in node_params(scenario.params, section).items()])

    node = start(Controller, "controller")
    try:
        assert node.tuner.config == g.controller.config
        assert repr(node.law.gains) == repr(g.controller.guard.law.gains)
    finally:
        node.destroy_node()
    node = start(Simulator, "sim")
    try:
        plant = g.plant.rig
        assert (node.plant.rig, node.dt, node.plant.substeps, node.plant.x) == (
            plant.rig, plant.dt, plant.substeps, plant.x)
    finally:
        node.destroy_node()
    if g.estimator is None:
        return
    node = start(Estimator, "estimator")
    try:
        observer = node.observer
        if observer is None:  # placed by the arc around the controller's poles
            node.designer.heard_poles = [complex(z) for z in g.controller.report.poles]
            observer = node.designer.build()
        assert repr(observer.as_dict()) == repr(g.estimator.guard.estimator.observer.as_dict())
    finally:
        node.destroy_node()


def _close(a: dict, b: dict) -> list[str]:
    """The keys whose values differ by more than 1e-9 (NaN equals NaN)."""
    bad = []
    for key in a:
        x, y = a[key], b.get(key)
        if isinstance(x, float):
            if not (math.isnan(x) and math.isnan(y)) and not abs(x - y) <= 1e-9:
                bad.append(f"{key}: {x!r} vs {y!r}")
        elif x != y:
            bad.append(f"{key}: {x!r} vs {y!r}")
    return bad


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name, changes", [
    ("part3_lqr_integral", [{}, {"controller": {"Q": [90.0, 25.0, 90.0, 10.0, 40.0]}},
                            {"controller": {"anti_windup_time": 0.5}},
                            {"controller": {"anti_windup": "none"}}]),
    ("part2_travel_rate", [{}, {"controller": {"K_rp": -0.3, "omega0": 3.0}}]),
    ("part4_observer", [{}, {"estimator": {"fr": 4.0}},
                        {"estimator": {"fr": 4.0}, "sim": {"noise_std": [1e-3] * 3}}]),
    ("part4_two_sensors_kalman", [{}, {"estimator": {"process_noise": [0.0, 1e-5, 0.0, 1e-4,
                                                                       0.0, 1e-4]}}]),
])
def test_the_vectorized_flight_gives_the_scalar_engines_metrics_within_1e9(name, changes):
    """Each batch (designs of one batch_key: the same noise draws, the same law's form)
    flown at once, against each of its designs flown alone in the nodes' own objects."""
    scenario = load_scenario(name)
    graphs = [graph.build(scenario, changes=c) for c in changes]
    assert all(batch.reason_not_batched(g) is None for g in graphs)
    batches: dict[tuple, list[int]] = {}
    for i, g in enumerate(graphs):
        batches.setdefault(batch.batch_key(g), []).append(i)
    assert any(len(members) > 1 for members in batches.values())
    rows = [None] * len(graphs)
    for members in batches.values():
        for i, row in zip(members, batch.fly_batch([graphs[i] for i in members])):
            rows[i] = row
    for change, row in zip(changes, rows):
        scalar = outcome.metrics_of(engine.fly(graph.build(scenario, changes=change)))
        assert set(scalar) <= set(row)
        assert not _close(scalar, row), (change, _close(scalar, row))


def test_refused_designs_are_rows_with_the_reason_and_the_lab_design_comes_first(tmp_path):
    scenario = load_scenario("part3_lqr_integral")
    axes = [designs.axis(scenario, "Q[0]=-1,90,200")]
    rows = sweep.sweep(scenario, axes, designs.grid(axes), duration=10.0)
    assert [r["design"] for r in rows] == [0, 1, 2]  # 90 is the lab's: design 0
    assert rows[0]["lab"] and rows[0]["controller.Q[0]"] == 90.0
    refused = [r for r in rows if r["status"] == "refused"]
    assert [r["controller.Q[0]"] for r in refused] == [-1.0]
    assert "Q must be positive semi-definite" in refused[0]["reason"]
    assert rows[2]["status"] == "ok" and rows[2]["controller.Q[0]"] == 200.0


def test_a_random_sample_is_the_same_for_the_same_seed():
    scenario = load_scenario("part3_lqr_integral")
    axes = [designs.axis(scenario, "Q[3]=1:1000:4:log"), designs.axis(scenario, "zeta=0.5,1")]
    assert designs.sample(axes, 5, seed=3) == designs.sample(axes, 5, seed=3)
    assert designs.sample(axes, 5, seed=3) != designs.sample(axes, 5, seed=4)
    assert all(1.0 <= q <= 1000.0 for q, _ in designs.sample(axes, 50, seed=1))


@pytest.mark.parametrize("spec, says", [
    ("Q=1,2", "is an array of 5: vary one entry"),
    ("Q[7]=1", "has 5 entries"),
    ("v_s0=6.5", "say which"),
    ("nonsense=1", "no node of this scenario has a parameter 'nonsense'"),
    ("omega0=3:1", "must be LO:HI:N"),
])
def test_a_vary_that_names_no_parameter_is_refused_saying_why(spec, says):
    with pytest.raises(designs.SweepError, match=says.replace("(", r"\(")):
        designs.axis(load_scenario("part3_lqr_integral"), spec)


@pytest.mark.timeout(240)
def test_a_sweep_on_a_dask_cluster_gives_the_rows_of_a_local_one():
    from dask.distributed import Client, LocalCluster

    scenario = load_scenario("part3_lqr_integral")
    axes = [designs.axis(scenario, "anti_windup_time=0.02,0.2"),
            designs.axis(scenario, "Q[4]=20,40")]
    local = sweep.sweep(scenario, axes, designs.grid(axes), duration=10.0, jobs=1)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        remote = sweep.sweep(scenario, axes, designs.grid(axes), duration=10.0,
                             cluster=client)
    assert len(remote) == len(local)
    for there, here in zip(remote, local):
        there, here = ({k: v for k, v in r.items() if k != "wall_s"} for r in (there, here))
        assert there.keys() == here.keys()
        assert all(_same(there[k], here[k]) for k in here), (there, here)


def _same(a, b) -> bool:
    """Equal, bit for bit for floats (a NaN metric, a step that never settled, is one)."""
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return a == b


def test_every_figure_is_redrawn_from_the_csv_alone(tmp_path):
    from heli_offline import figures

    out = tmp_path / "sweep"
    done = heli("sweep", "part3_lqr_integral", "--vary", "Q[3]=20,80", "--duration", "10",
                "--jobs", "1", "-o", str(out), timeout=120)
    assert done.returncode == 0, done.stderr
    assert "0 (lab)" in done.stdout
    drawn = sorted(p.name for p in out.glob("*.png"))
    assert drawn == ["pareto.png", "vs_controller_Q_3.png"]
    for p in out.glob("*.png"):
        p.unlink()
    assert sorted(p.name for p in figures.draw(out)) == drawn


def test_heli_sweep_json_is_one_strict_object_with_the_csvs_rows(tmp_path, capsys):
    import csv

    from heli_bringup.cli import main

    out = tmp_path / "sweep"
    assert main(["sweep", "part3_lqr", "--vary", "Q[0]=40,80", "--duration", "4", "--jobs",
                 "1", "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out, parse_constant=pytest.fail)
    assert report["designs"] == 3 and len(report["parameters"]) == 1
    assert {r["engine"] for r in report["rows"]} == {"batch"}  # an LQR without integrators
    assert str(out / "sweep.csv") in report["written"]
    with open(out / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["design"] for r in report["rows"]] == [int(r["design"]) for r in table]
    for row, line in zip(report["rows"], table):
        for key, value in row.items():
            if isinstance(value, float):
                assert value == pytest.approx(float(line[key]), rel=1e-12), key


@pytest.mark.parametrize("n, jobs", [(1001, 2), (1, 2), (3, 2), (5000, 2), (601, 1), (40, 8)])
def test_a_sweep_is_cut_in_chunks_each_worker_gets_alike(n, jobs):
    """Every design once, in order, in chunks of at most CHUNK, sizes within one of
    each other (a batch's cost is mostly fixed: no chunk of one left over)."""
    parts = sweep.chunks(list(range(n)), jobs)
    assert [i for part in parts for i in part] == list(range(n))
    sizes = [len(p) for p in parts]
    assert max(sizes) <= sweep.CHUNK
    assert max(sizes) - min(sizes) <= 1 or len(parts) < jobs or n < 2 * jobs
