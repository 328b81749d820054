"""Every scenario of the README's table flies on the emulated board as on the simulator:
`heli up <scenario> --plant emulated`, realtime, with the simulator's clean start (every
sample of the plant in the bag from seq 0, voltages answering from the first one, the
scenario's own controller, estimator and references), exit 0, the board closed at 0 V.
The flights are short and fly two at a time, each graph on a ROS domain of its own."""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import claim_domain_id

import graph

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
#: s of flight per scenario: enough for the graph to answer hundreds of samples.
DURATION = 1.0
#: Flights at once: each is a handful of processes, mostly starting up. They fly with
#: normal scheduling (--no-rt; test_up checks --rt): a graph starting up at SCHED_FIFO
#: beside another would starve that one's loop for seconds on two cores.
SIDE_BY_SIDE = 2


def table_scenarios() -> list[str]:
    """The scenarios the README's table of lab parts names (its `scenario` column)."""
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| lab part | scenario |"))
    names = []
    for row in lines[start + 2:]:
        if not row.startswith("|"):
            break
        names += re.findall(r"`([a-z0-9_]+)`", row.split("|")[2])
    return names


SCENARIOS = table_scenarios()
#: Refused before the board's task starts: its estimator cannot observe what it needs.
REFUSED = {"part4_pitch_elevation": "is not observable: rank 4 of 6"}
#: The stick the pilot holds in these, dead-man (button 4) down: (x, y) as ROS joy axes.
STICK = {"manual": (0.0, 0.55), "joystick": (-0.55, 0.0)}
#: Longer, with a profile of its own: a climb off the stop, then the landing.
FLIGHTS = {"part3_lqr_integral": (2.0, ["-p", "reference.profile:=['elevation_rate step "
                                              "0.5 1.5 0.3']"])}


@dataclass
class Flight:
    code: int
    out: str
    bag: Path
    board: Path


def _pilot(domain: str, axes, done: threading.Event) -> None:
    """Holds the stick in the run's domain, /joy at 100 Hz as the joy node sends it,
    until done."""
    import rclpy
    from sensor_msgs.msg import Joy

    from heli_common import interfaces

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain))
    try:
        node = rclpy.create_node("pilot", context=context)
        pub = node.create_publisher(Joy, interfaces.JOY, interfaces.CONTROL_QOS)
        stick = Joy(axes=[float(a) for a in axes], buttons=[0, 0, 0, 0, 1])
        while not done.wait(0.01):
            stick.header.stamp = node.get_clock().now().to_msg()
            pub.publish(stick)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _fly(name: str, domain: str, tmp: Path) -> Flight:
    bag, board = tmp / f"{name}.bag", tmp / f"{name}.board.json"
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    done = threading.Event()
    pilot = None
    if name in STICK:
        pilot = threading.Thread(target=_pilot, args=(domain, STICK[name], done), daemon=True)
        pilot.start()
    duration, extra = FLIGHTS.get(name, (DURATION, []))
    proc = subprocess.Popen(
        ["heli", "up", name, "--plant", "emulated", "--duration", str(duration), "--no-rt",
         "--record", str(bag), "-p", "bridge.board_watchdog:=1.0",
         "-p", f"bridge.emulated.record:={board}", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
        start_new_session=True)
    try:
        code, out = graph.finish(proc, timeout=150, what=f"heli up {name}")
    finally:
        done.set()
        if pilot is not None:
            pilot.join(timeout=10)
    return Flight(code, out, bag, board)


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[str, Flight]:
    tmp = tmp_path_factory.mktemp("rig_scenarios")
    domains = [os.environ["ROS_DOMAIN_ID"]]
    while len(domains) < SIDE_BY_SIDE:
        domain = claim_domain_id()
        if domain in domains:  # a fixed HELI_TEST_DOMAIN_ID: one graph at a time
            break
        domains.append(domain)
    free = list(domains)
    lock = threading.Lock()

    def fly(name):
        with lock:
            domain = free.pop()
        try:
            return _fly(name, domain, tmp)
        finally:
            with lock:
                free.append(domain)

    longest_first = sorted(SCENARIOS, key=lambda n: -FLIGHTS.get(n, (DURATION,))[0])
    with ThreadPoolExecutor(max_workers=len(domains)) as pool:
        return dict(zip(longest_first, pool.map(fly, longest_first)))


def test_the_readme_table_names_every_lab_scenario_and_each_is_a_file():
    assert {"manual", "part2_pd", "part2_travel_rate", "part3_lqr", "part3_lqr_integral",
            "part4_observer", "part4_two_sensors", "part4_pitch_elevation",
            "part4_two_sensors_kalman", "joystick", "keyboard"} <= set(SCENARIOS), SCENARIOS
    assert [n for n in SCENARIOS if not (CONFIG / f"{n}.yaml").is_file()] == []


def _board(flight: Flight) -> dict:
    return json.loads(flight.board.read_text())


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n not in REFUSED])
def test_each_scenario_flies_on_the_emulated_board_with_the_simulators_clean_start(
        flights, name):
    from heli_bag.bagio import read_bag
    from heli_bringup.scenario import load_scenario, node_params

    from bagtools import assert_loop_delay_recorded, unique_seqs

    flight = flights[name]
    assert flight.code == 0, flight.out
    assert "on the emulated board" in flight.out and "graph ready after" in flight.out, \
        flight.out
    nodes = {n.executable: n.name for n in load_scenario(name).nodes}
    series, _ = read_bag(flight.bag)
    ms = series["/heli/measurement"].messages
    vs = series["/heli/voltages"].messages
    measured, answered = set(unique_seqs(ms)), set(unique_seqs(vs))
    # every sample of the plant's, from its first, in the bag
    assert min(measured) == 0 and len(measured) == max(measured) + 1, sorted(measured)[:5]
    assert len(measured) > DURATION * 400, len(measured)
    # answered from the first samples on (within the bridge's command timeout, 0.1 s:
    # under load the first answers of a graph just matched can come that late), and no
    # answer to a sample missing from the bag (past its last: what a recorder behind a
    # busy PC had not received at the stop)
    assert min(answered) < 0.1 * 500, sorted(answered)[:5]
    assert not {s for s in answered - measured if s < max(measured)}
    run_id = ms[0].run_id
    assert {m.run_id for m in ms} == {v.run_id for v in vs} == {run_id}
    assert_loop_delay_recorded(flight.bag, series, run_id)
    # the run's own nodes flew it
    if "controller" in nodes:
        status = series["/heli/controller/status"].messages
        mode = node_params(load_scenario(name).params, "controller")["mode"]
        assert status and status[-1].mode == mode, (status[-1:], mode)
        assert status[-1].run_id == run_id
    if "estimator" in nodes:
        assert series["/heli/estimator/status"].messages
    if "reference" in nodes:
        assert "t = 0 at the plant's first sample (seq 0" in flight.out, flight.out
        assert series["/heli/reference"].messages
    board = _board(flight)
    assert board["closed"] and board["events"][-1] == "close", board["events"]
    assert board["last_analog"] == [0.0, 0.0]
    if name == "manual":  # the stick on the motors, open loop
        assert board["max_abs_written"] > 3.0, board
        assert max(v.v_s for v in vs) > 7.5
    if name == "joystick":  # the stick's pitch reference
        assert max(r.pitch for r in series["/heli/reference"].messages) > 0.15


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_a_refused_scenario_is_refused_on_the_board_as_on_the_simulator(flights, name):
    flight = flights[name]
    assert flight.code == 1 and REFUSED[name] in flight.out, flight.out
    # the motors never ran: the bridge never started, or left the board at 0 V
    if flight.board.exists():
        board = _board(flight)
        assert board["max_abs_written"] == 0.0 and board["closed"], board


def test_part3_lqr_integral_flies_its_profile_from_the_first_sample_and_lands_at_0_V(flights):
    """The profile's t = 0 is the bridge's sample 0 (its step exactly 0.5 s later); at
    the duration the references ramp the elevation down to where it took off, then the
    bridge goes first (0 V, board closed): the board's record ends on the stop at 0 V."""
    from heli_bag.bagio import read_bag
    from heli_common import interfaces

    flight = flights["part3_lqr_integral"]
    assert flight.code == 0, flight.out
    assert "landing (duration 2 s reached)" in flight.out, flight.out
    assert "landed after" in flight.out and "motors to 0 V" in flight.out, flight.out
    series, _ = read_bag(flight.bag)
    ms = series["/heli/measurement"].messages
    ns = interfaces.stamp_to_nanoseconds
    t0, stop = ns(ms[0].header.stamp), ms[0].elevation
    refs = series["/heli/reference"].messages
    step = min(ns(r.header.stamp) for r in refs if r.elevation_rate > 0)
    assert step - t0 == 500_000_000  # the -p profile's step at 0.5 s of the run
    assert max(m.elevation for m in ms) > stop + 0.2  # it flew
    landing = [r for r in refs if r.elevation_rate < 0]
    assert landing and all(r.pitch == 0.0 and r.travel_rate == 0.0 for r in landing)
    after = [m for m in ms if ns(m.header.stamp) >= ns(landing[0].header.stamp)]
    # the descent is a ramp, not a drop: no faster than the rig falls at 0 V
    assert min(m.elevation_rate for m in after) > -0.6
    assert after[-1].elevation < stop + 0.05
    board = _board(flight)
    assert board["last_analog"] == [0.0, 0.0] and board["events"][-1] == "close"
    assert board["state"][2] < stop + 0.05  # the emulated rig rests on its stop


def test_with_rt_a_manual_teleop_is_in_the_loop_and_a_reference_teleop_beside_it():
    """In manual mode the teleop answers every sample, as a controller does."""
    from heli_bringup.plan import Plan
    from heli_bringup.scenario import load_scenario
    from heli_common.priority import NICE_ENV, RT_ENV

    for name, in_loop in (("manual", True), ("joystick", False)):
        plan = Plan(load_scenario(name), rt_priority=80)
        teleop = next(s for s in plan.scenario.nodes if s.name == "teleop")
        env = plan.scheduling_env(teleop)
        assert (env.get(RT_ENV), env.get(NICE_ENV)) == (("80", None) if in_loop else
                                                        (None, "10")), (name, env)
