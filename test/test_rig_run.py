"""A lab part on the rig: `heli up <scenario> --plant emulated|q8_usb --rig FILE` puts the
hardware bridge in the simulator's place with the rig file's wiring, the bridge starts
its sample task by the simulator's start rule, `-p node.param:=value` overrides a
scenario as ROS users type it, and a scripted profile's t = 0 is the plant's first
sample. In-process rules first, then real processes on the emulated board (every
scenario flown there, the profile's t = 0 and the landing: test_rig_scenarios.py)."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter

from heli_bringup.plan import BRIDGE, Plan, UpError
from heli_bringup.rig import load_rig_file
from heli_common import interfaces
from heli_common.command_line import param_text
from heli_common.parameter_values import ParamError, parse_override, parse_overrides
from heli_common.runtime import PrivateContext, StopFlag
from heli_common.scenario import ScenarioError, load_scenario, run_overrides
from heli_hardware.bridge import Bridge
from heli_msgs.msg import Measurement, Reference, Voltages

import graph
from graph import Collector, spin_until

CONFIG = Path(__file__).resolve().parents[1] / "config"
RIG_FILE = CONFIG / "rig_q8usb.yaml"


# -- -p node.param:=value -----------------------------------------------------------------

def test_an_override_names_node_and_parameter_and_is_typed_as_a_params_file_types_it():
    assert parse_override("controller.Q:=[90, 25, 90, 50, 40]") == (
        "controller", "Q", [90, 25, 90, 50, 40])
    assert parse_override("bridge.emulated.v_s0:=7.0") == ("bridge", "emulated.v_s0", 7.0)
    assert parse_override("bridge.board_identifier:='1'") == ("bridge", "board_identifier", "1")
    assert parse_override("estimator.time_varying:=true")[2] is True
    assert parse_overrides(["reference.lead:=1.0", "reference.lead:=2.0"]) == {
        "reference": {"lead": 2.0}}


@pytest.mark.parametrize("text", ["controller.Q=[1]", "Q:=[1]", ".Q:=1", "controller.:=1",
                                  "con-troller.Q:=1"])
def test_an_override_that_is_not_node_dot_parameter_is_refused_with_the_form(text):
    with pytest.raises(ParamError, match="NODE.PARAMETER:=VALUE"):
        parse_override(text)


def test_an_override_of_a_node_the_run_does_not_start_is_refused_naming_those_it_does():
    scenario = load_scenario("part3_lqr_integral")
    with pytest.raises(ScenarioError, match=r"controler.*runs the nodes \['sim', "
                                            r"'controller', 'reference', 'record'\]"):
        run_overrides(scenario, ["controler.Q:=[1,1,1,1,1]"], also=("record",))
    assert run_overrides(scenario, ["controller.anti_windup_time:=1.5"]) == {
        "controller": {"anti_windup_time": 1.5}}


@pytest.mark.parametrize("value", ["0", "true", "a, b", "[x]", "", "plain", 7, 2.5, True,
                                   ["elevation_rate step 7.0 9.0 0.5", "0", "a, b"], [1, 2]])
def test_a_value_on_the_command_line_reads_back_as_the_same_value_and_type(value):
    assert yaml.safe_load(param_text(value)) == value


# -- the rig file and the bridge in the simulator's place ---------------------------------

def test_the_example_rig_file_is_a_rig_overlay_with_the_bridges_wiring():
    rig = load_rig_file(RIG_FILE)
    assert rig.path.is_absolute()
    assert rig.hardware["board_type"] == "q8_usb" and rig.hardware["board_identifier"] == "0"
    assert rig.hardware["encoder_signs"] == [1, 1, 1] and rig.hardware["board_watchdog"] == 0.1
    assert rig.hardware["counts_per_rev"] == [4096, 4096, 8192]


def test_a_rig_file_without_wiring_or_with_a_bad_constant_is_refused_by_name(tmp_path):
    bare = tmp_path / "bare.yaml"
    bare.write_text(f"base: {CONFIG / 'helicopter.yaml'}\nrig: {{v_s0: 7.2}}\n")
    with pytest.raises(ScenarioError, match="needs a mapping 'hardware:'"):
        load_rig_file(bare)
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"base: {CONFIG / 'helicopter.yaml'}\nrig: {{v_s00: 7.2}}\n"
                   "hardware: {board_identifier: '0'}\n")
    with pytest.raises(ScenarioError, match="v_s00"):
        load_rig_file(bad)


def _on_rig(tmp_path, plant="emulated", **kw):
    rig_file = tmp_path / "rig3.yaml"
    rig_file.write_text(f"base: {CONFIG / 'helicopter.yaml'}\nrig: {{v_s0: 7.2}}\n"
                        "hardware:\n  board_identifier: '2'\n  encoder_signs: [1, -1, 1]\n"
                        "  emulated: {v_s0: 7.0}\n")
    return Plan(load_scenario("part3_lqr_integral"), plant=plant,
                rig=load_rig_file(rig_file), **kw), rig_file


def test_on_the_rig_the_bridge_takes_the_simulators_place_with_the_rig_files_wiring(tmp_path):
    plan, rig_file = _on_rig(tmp_path, extra_params={"bridge": {"board_watchdog": 1.0}})
    assert [s.name for s in plan.scenario.nodes] == ["bridge", "controller", "reference"]
    assert plan.scenario.nodes[0] == BRIDGE and plan.mode == "realtime"
    bridge = plan.extra_params["bridge"]
    assert bridge["board_type"] == "emulated" and bridge["board_identifier"] == "2"
    assert bridge["encoder_signs"] == [1, -1, 1] and bridge["emulated.v_s0"] == 7.0
    assert bridge["board_watchdog"] == 1.0  # the run's -p over the rig file
    # every node designs on this rig's constants
    for name in ("bridge", "controller", "reference"):
        assert plan.extra_params[name]["rig_file"] == str(rig_file.resolve())
    assert "mode" not in plan.params(BRIDGE) and "stop_at" not in plan.params(BRIDGE)
    on_q8, _ = _on_rig(tmp_path, plant="q8_usb")
    assert on_q8.extra_params["bridge"]["board_type"] == "q8_usb"


def test_the_rig_is_refused_in_lockstep_by_name(tmp_path):
    with pytest.raises(UpError, match="--lockstep with --plant emulated: the rig runs on "
                                      "the wall clock"):
        _on_rig(tmp_path, mode="lockstep")


# -- the bridge's start rule (in-process) -------------------------------------------------

@pytest.fixture
def ros():
    with PrivateContext(executor="single_threaded") as private:
        yield private


@pytest.fixture
def executor(ros):
    return ros.executor


def _bridge(context, stop=None, **params):
    params.setdefault("board_watchdog", 1.0)
    overrides = [Parameter("board_type", value="emulated")]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return Bridge(context=context, stop=stop, parameter_overrides=overrides)


def test_the_bridge_starts_its_sample_task_only_once_the_graph_has_matched(context, executor):
    bridge = _bridge(context, realtime_min_subscribers=1)
    try:
        executor.add_node(bridge)
        node = rclpy.create_node("tester", context=context)
        executor.add_node(node)
        end = time.monotonic() + 0.3
        spin_until(executor, lambda: time.monotonic() > end, timeout=2)
        assert bridge._thread is None and bridge.hardware.seq == 0  # nobody reads: no task
        # deep enough that a loaded machine loses none of the first samples
        ms = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.REFERENCE_QOS)
        end = time.monotonic() + 0.5
        spin_until(executor, lambda: time.monotonic() > end, timeout=2)
        assert ms.messages == [] and bridge._thread is None  # a reader, but nobody answers
        node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
        assert spin_until(executor, lambda: len(ms.messages) > 50, timeout=10)
        assert ms.messages[0].seq == 0  # the first reader gets the first sample
    finally:
        bridge.close()
        bridge.destroy_node()


def test_a_bridge_whose_graph_never_matches_fails_naming_what_is_short(context, executor):
    stop = StopFlag()
    bridge = _bridge(context, stop=stop, realtime_min_subscribers=2, start_timeout=0.2)
    try:
        executor.add_node(bridge)
        assert spin_until(executor, lambda: stop.exit is not None, timeout=5)
        status, text = stop.exit.status, stop.exit.message
        assert status == 1
        assert "0 of 2 readers on /heli/measurement matched" in text, text
        assert "task never started, motors at 0 V" in text
        assert bridge.board.card.last_analog == [0.0, 0.0] and bridge.hardware.seq == 0
    finally:
        bridge.close()
        bridge.destroy_node()


# -- the profile's t = 0 is the plant's first sample (in-process) ------------------------

def test_a_wall_clock_profile_counts_from_the_plants_first_sample(context, executor):
    from heli_joystick.reference import ScriptedReference

    ref = ScriptedReference(context=context, parameter_overrides=[
        Parameter("profile", value=["elevation_rate step 0.5 inf 0.3"]),
        Parameter("lead", value=0.2)])
    node = rclpy.create_node("plant", context=context)
    try:
        executor.add_node(ref)
        executor.add_node(node)
        refs = Collector(node, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
        pub = node.create_publisher(Measurement, interfaces.MEASUREMENT, interfaces.PUBLISH_QOS)
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, timeout=5)
        end = time.monotonic() + 0.5
        spin_until(executor, lambda: time.monotonic() > end, timeout=2)
        assert refs.messages == []  # before the plant's first sample: no t = 0 yet
        t0 = node.get_clock().now().nanoseconds - 100_000_000  # sample 0, 0.1 s on its way
        m = Measurement(seq=0)
        m.header.stamp = interfaces.stamp_from_nanoseconds(t0)
        pub.publish(m)
        assert spin_until(executor, lambda: any(r.elevation_rate > 0 for r in refs.messages),
                          timeout=5)
        stamps = [interfaces.stamp_to_nanoseconds(r.header.stamp) - t0 for r in refs.messages]
        step = next(s for s, r in zip(stamps, refs.messages) if r.elevation_rate > 0)
        assert step == 500_000_000  # the step edge at 0.5 s of the run, exactly
        assert all(s % 10_000_000 == 0 for s in stamps)  # on the 100 Hz grid from t = 0
        assert ref.origin_ns == t0
    finally:
        ref.destroy_node()
        node.destroy_node()


# -- real processes on the emulated board -------------------------------------------------

def _heli_up(*args):
    return subprocess.Popen(["heli", "up", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env=dict(os.environ))


def _finish(proc, timeout):
    return graph.finish(proc, timeout)


def test_heli_sim_takes_the_same_overrides_typed_and_refused_as_the_node_would(capsys):
    from heli_bringup.cli import main

    assert main(["sim", "part3_lqr", "--duration", "0.5", "-p", "sim.v_s0:=7"]) == 1
    assert "sim: v_s0=7 must be a double" in capsys.readouterr().err
    assert main(["sim", "part3_lqr", "--duration", "0.5", "-p", "simm.v_s0:=7.0"]) == 2
    assert "runs the nodes ['sim', 'controller', 'reference']" in capsys.readouterr().err
    assert main(["sim", "part3_lqr", "--duration", "0.5", "-p", "sim.v_s0:=7.4"]) == 0
    from heli_offline import graph

    scenario = load_scenario("part3_lqr")
    g = graph.build(scenario, 0.5, run_overrides(scenario, ["sim.v_s0:=7.4"]))
    assert g.plant.rig.rig.params.v_s0 == 7.4  # the true rig's hover voltage, as asked


# -- take-off and landing -----------------------------------------------------------------

def test_a_landing_ramps_the_elevation_to_the_stop_level_and_still():
    from heli_bringup.landing import LAND_RATE, LANDED_MARGIN, Landing

    landing = Landing(e_start=-0.1, stop=-0.48, t_start=10.0)
    assert landing.ramp_s == pytest.approx(0.38 / LAND_RATE)
    r = landing.reference(11.0)
    assert (r.pitch, r.travel_rate, r.elevation_rate) == (0.0, 0.0, -LAND_RATE)
    assert r.elevation == pytest.approx(-0.1 - LAND_RATE)
    end = landing.reference(10.0 + landing.ramp_s + 1.0)
    assert end.elevation == -0.48 and end.elevation_rate == 0.0  # on the stop: no more descent
    assert not landing.landed(-0.4) and landing.landed(-0.48 + LANDED_MARGIN / 2)
    assert not landing.overdue(10.0 + landing.ramp_s) and landing.overdue(100.0)
    on_stop = Landing(e_start=-0.48, stop=-0.48, t_start=0.0)
    assert on_stop.ramp_s == 0.0 and on_stop.landed(-0.48)
    with pytest.raises(ValueError, match="rate=0"):
        Landing(0.0, -0.48, 0.0, rate=0)


def test_take_off_needs_the_rig_at_rest_and_without_zeroing_on_its_stop_and_level():
    from heli_hardware.hardware import rest_problem
    from heli_plant.encoder import Encoders
    from heli_plant.model import load_rig

    rig = load_rig()
    stop = rig.params.elevation_limits[0]  # the bridge's count 0: the model's lower stop
    enc = Encoders.of_rig(rig, elevation_zero=stop)
    assert rest_problem((0, 0, 0), (1, -2, 3), enc, reset_encoders=True) is None  # jitter
    moving = rest_problem((0, 0, 0), (0, 0, 400), enc, reset_encoders=True)
    assert moving.startswith("travel moved +0.307 rad in 0.2 s") and "not at rest" in moving
    up = enc.counts((0.0, stop + 0.3, 0.0))
    assert rest_problem(up, up, enc, reset_encoders=True) is None  # zeroed here: the stop
    off = rest_problem(up, up, enc, reset_encoders=False)
    assert "rad from the stop (-0.480 rad)" in off and "+0.30" in off and "lower stop" in off
    tilted = enc.counts((0.3, stop, 0.0))
    assert "pitch +0.30" in rest_problem(tilted, tilted, enc, False)
    assert rest_problem(enc.counts((0.0, stop, 1.0)), enc.counts((0.0, stop, 1.0)), enc,
                        False) is None


def test_a_bridge_does_not_take_off_with_the_rig_falling_and_says_so(context):
    from heli_common.runtime import NodeExit

    with pytest.raises(NodeExit) as err:
        _bridge(context, **{"emulated.initial_state": [0.0, 0.0, -0.2, 0.0, 0.0, 0.0]})
    assert err.value.status == 1
    text = err.value.message
    assert "did not take off: elevation moved -" in text and "not at rest" in text, text
    assert "at rest on its lower elevation stop" in text and "motors at 0 V, board closed" in text


def test_the_first_ctrl_c_lands_the_rig_and_a_second_cuts_the_motors_at_once(
        context, executor, tmp_path):
    import json
    import threading

    record = tmp_path / "board.json"
    proc = _heli_up("part3_lqr_integral", "--plant", "emulated", "--duration", "60",
                    "-p", "bridge.board_watchdog:=1.0", "-p", f"bridge.emulated.record:={record}",
                    "-p", "reference.profile:=['elevation_rate step 0.0 inf 0.25']")
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        node = rclpy.create_node("watch", context=context)
        executor.add_node(node)
        ms = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
        # flying: well above the stop it took off from
        assert spin_until(executor, lambda: len(ms.messages) > 1 and ms.last.elevation
                          > ms.messages[0].elevation + 0.25, timeout=90), "".join(lines)
        proc.send_signal(signal.SIGINT)
        assert spin_until(executor, lambda: any("landing (stopped by SIGINT)" in ln
                                                for ln in lines), timeout=30), "".join(lines)
        high = ms.last.elevation
        proc.send_signal(signal.SIGINT)
        # the reader thread and communicate() share the pipe: the end is in either
        code, rest = _finish(proc, timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(timeout=5)
    out = "".join(lines) + rest
    assert code == 0, out
    assert "landing cut short by a second signal: motors cut" in out, out
    board = json.loads(record.read_text())
    assert board["last_analog"] == [0.0, 0.0] and board["events"][-1] == "close"
    assert high > ms.messages[0].elevation + 0.2  # cut in the air, not landed first


def test_another_runs_plant_is_not_this_runs_t0(context, executor):
    from heli_joystick.reference import ScriptedReference

    ref = ScriptedReference(context=context, parameter_overrides=[
        Parameter("profile", value=["pitch step 0.0 inf 0.1"]), Parameter("run_id", value=7)])
    node = rclpy.create_node("plant", context=context)
    try:
        executor.add_node(ref)
        executor.add_node(node)
        pub = node.create_publisher(Measurement, interfaces.MEASUREMENT, interfaces.PUBLISH_QOS)
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, timeout=5)
        now = node.get_clock().now().nanoseconds
        for run_id, stamp in ((8, now - 5_000_000_000), (7, now)):
            m = Measurement(seq=0, run_id=run_id)
            m.header.stamp = interfaces.stamp_from_nanoseconds(stamp)
            pub.publish(m)
        assert spin_until(executor, lambda: ref.origin_ns is not None, timeout=5)
        assert ref.origin_ns == now  # its own run's sample 0, not the other graph's
    finally:
        ref.destroy_node()
        node.destroy_node()
