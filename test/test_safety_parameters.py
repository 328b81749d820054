"""No loosening in flight: the safety parameters of the simulator, the bridge, the
controller and the estimator are fixed for the run (a live set is refused, naming the
parameter, the value and how to set it at start); the board watchdog is at most 1 s
and off only when the rig file says so; the controller's v_s0 stays within what the
rig file allows. In-process nodes, and one `heli param set` on a running node."""

import subprocess

import pytest
from rclpy.parameter import Parameter

from heli_bringup import processes as procs
from heli_common.runtime import NodeExit
from heli_control.design import V_S0_TOLERANCE, check_v_s0, v_s0_bounds
from heli_plant.model import default_rig_file, load_rig

RIG = load_rig()


def assert_fixed(node, name, value, in_force):
    """A set of name to value is refused, the reason naming the parameter, the value
    and how to set it at start; the value in force stays."""
    [result] = node.set_parameters([Parameter(name, value=value)])
    assert not result.successful, (name, value)
    reason = result.reason
    assert f"{name}={value!r}" in reason and "fixed for the run" in reason, reason
    assert f"-p {name}:=" in reason and "params file" in reason, reason
    assert node.get_parameter(name).value == in_force
    [same] = node.set_parameters([Parameter(name, value=in_force)])  # no change: taken
    assert same.successful, same.reason


def test_the_simulators_command_timeout_is_fixed_for_the_run(context):
    from heli_plant.simulator import Simulator

    sim = Simulator(context=context, parameter_overrides=[
        Parameter("command_timeout", value=0.05)])  # at start: taken
    try:
        assert sim.command_timeout == 0.05
        assert_fixed(sim, "command_timeout", 10.0, 0.05)
        assert sim.command_timeout == 0.05
        # A parameter that is no safety limit still changes live.
        [ok] = sim.set_parameters([Parameter("lockstep_resend", value=0.25)])
        assert ok.successful and sim.lockstep_resend == 0.25
    finally:
        sim.destroy_node()


def test_the_bridges_command_timeout_and_board_watchdog_are_fixed_for_the_run(context):
    from heli_hardware.bridge import Bridge

    bridge = Bridge(context=context, parameter_overrides=[
        Parameter("board_type", value="emulated"), Parameter("board_watchdog", value=0.5)])
    try:
        assert_fixed(bridge, "command_timeout", 10.0, 0.1)
        assert bridge.guard.command_timeout == 0.1
        assert_fixed(bridge, "board_watchdog", 1.0, 0.5)
        assert_fixed(bridge, "board_watchdog_off", True, False)
        assert bridge.config.watchdog_timeout == 0.5
    finally:
        bridge.close()
        bridge.destroy_node()


def test_the_controllers_safety_parameters_are_fixed_for_the_run_and_its_gains_tune(context):
    from heli_control.controller_node import Controller

    c = Controller(context=context, parameter_overrides=[
        Parameter("state_source", value="estimate")])
    try:
        age = c.loop.reference_age.timeout_ns
        for name, value in (("reference_timeout", 0.0), ("state_margin", 3.0),
                            ("max_rate", 1000.0), ("estimate_timeout", 10.0)):
            assert_fixed(c, name, value, c.get_parameter(name).value)
        assert c.loop.reference_age.timeout_ns == age == 1_000_000_000
        # Several at once: none taken, the gains neither.
        design = c.design
        [result] = [c.set_parameters_atomically([Parameter("Q", value=[20.0, 25.0, 90.0]),
                                                 Parameter("reference_timeout", value=0.0)])]
        assert not result.successful and "reference_timeout=0.0" in result.reason
        assert c.design is design
        [ok] = c.set_parameters([Parameter("Q", value=[20.0, 25.0, 90.0])])
        assert ok.successful and c.design is not design
    finally:
        c.destroy_node()


def test_the_estimators_state_margin_is_fixed_for_the_run(context):
    from heli_estimator.estimator_node import Estimator

    est = Estimator(context=context)
    try:
        assert_fixed(est, "state_margin", 3.0, est.get_parameter("state_margin").value)
    finally:
        est.destroy_node()


def test_the_controllers_v_s0_stays_within_what_the_rig_file_allows(context):
    """Within +-30 % of the rig file's v_s0, and below 2 v_max: the feed-forward V_s*
    (= v_s0) goes half to each motor, and at v_max it alone saturates them."""
    from heli_control.controller_node import Controller

    p = RIG.params
    assert v_s0_bounds(RIG) == pytest.approx(((1 - V_S0_TOLERANCE) * p.v_s0,
                                              min((1 + V_S0_TOLERANCE) * p.v_s0,
                                                  2 * p.v_max)))
    c = Controller(context=context)
    try:
        design = c.design
        for value, why in ((20.0, "feed-forward"), (2 * p.v_max, "feed-forward"),
                           (1.31 * p.v_s0, "not a belief this rig allows"),
                           (0.69 * p.v_s0, "not a belief this rig allows")):
            [r] = c.set_parameters([Parameter("v_s0", value=value)])
            assert not r.successful, value
            assert f"v_s0={value:g}" in r.reason and why in r.reason, r.reason
            assert "within 30% of the rig file's 6.6 V" in r.reason, r.reason
        [r] = c.set_parameters([Parameter("v_s0", value=20)])  # an integer, as ros2 sends
        assert not r.successful and "feed-forward" in r.reason, r.reason
        assert c.design is design and c.get_parameter("v_s0").value == p.v_s0
        [ok] = c.set_parameters([Parameter("v_s0", value=7.7)])  # another rig of the lab
        assert ok.successful and c.design.V_s_star == pytest.approx(7.7)
    finally:
        c.destroy_node()
    with pytest.raises(NodeExit, match="v_s0=20 V: its feed-forward") as err:
        Controller(context=context, parameter_overrides=[Parameter("v_s0", value=20.0)])
    assert err.value.status == 2


def test_the_feed_forward_bound_is_the_rigs_2_v_max():
    """On a rig with weaker motors (v_max 3.4 V) the bound is 2 v_max = 6.8 V, below
    1.3 v_s0: 6.7 V flies, 6.8 V puts the whole v_max on each motor."""
    weak = RIG.with_params(v_max=3.4)
    assert v_s0_bounds(weak)[1] == pytest.approx(6.8)
    check_v_s0(weak, 6.7)
    with pytest.raises(ValueError, match=r"puts 3.4 V on each motor, at or beyond v_max=3.4"):
        check_v_s0(weak, 6.8)


def test_the_board_watchdog_is_at_most_1_s_and_off_only_by_the_rig_file(context, tmp_path):
    from heli_hardware.bridge import Bridge

    with pytest.raises(Exception, match="board_watchdog") as err:
        Bridge(context=context, parameter_overrides=[
            Parameter("board_type", value="emulated"), Parameter("board_watchdog", value=2.0)])
    assert type(err.value).__name__ == "InvalidParameterValueException"
    # From -p or a params file: refused at start, naming the parameter and why.
    with pytest.raises(NodeExit) as err:
        Bridge(context=context, parameter_overrides=[
            Parameter("board_watchdog", value=0.0), Parameter("board_watchdog_off", value=True)])
    assert err.value.status == 2
    assert "board_watchdog_off=True refused" in err.value.message
    assert "rig file only" in err.value.message and "never from -p" in err.value.message
    # A hardware section that is not true or false is named with its file.
    bad = tmp_path / "bad.yaml"
    bad.write_text(default_rig_file().read_text() + "hardware:\n  board_watchdog_off: yes please\n")
    with pytest.raises(NodeExit, match="board_watchdog_off='yes please' must be true or false"):
        Bridge(context=context, parameter_overrides=[Parameter("rig_file", value=str(bad))])
    # The rig file says so: the parameter shows it, and -p cannot say otherwise.
    off = tmp_path / "off.yaml"
    off.write_text(default_rig_file().read_text() + "hardware:\n  board_watchdog_off: true\n")
    bridge = Bridge(context=context, parameter_overrides=[
        Parameter("board_type", value="emulated"), Parameter("rig_file", value=str(off))])
    try:
        assert bridge.get_parameter("board_watchdog_off").value is True
    finally:
        bridge.close()
        bridge.destroy_node()
    with pytest.raises(NodeExit, match="board_watchdog_off=False refused"):
        Bridge(context=context, parameter_overrides=[
            Parameter("rig_file", value=str(off)), Parameter("board_watchdog_off", value=False)])


def test_a_bridge_that_fails_after_its_board_started_closes_it_at_0_V(context, monkeypatch):
    """The failure comes after the board's task and the I/O thread started (in the line
    that says so): the constructor stops the thread and shuts the board down."""
    from heli_hardware import bridge as bridge_module
    from heli_hardware.board import BoardConfig
    from heli_hardware.emulated import open_emulated_board
    from heli_plant.encoder import Encoders

    board = open_emulated_board(BoardConfig(board_type="emulated", identifier="late",
                                            rate_hz=1 / RIG.params.sample_time),
                                RIG, encoders=Encoders.of_rig(RIG))

    def failing(*args, **kwargs):
        assert any(e.startswith("task_start") for e in board.card.events)  # it runs
        raise RuntimeError("no log line today")

    monkeypatch.setattr(bridge_module, "run_text", failing)
    with pytest.raises(NodeExit, match="bridge did not start: no log line today") as err:
        bridge_module.Bridge(context=context, board=board)
    assert err.value.status == 1 and "motors at 0 V, board closed" in err.value.message
    assert board.card.closed and board.card.last_analog == [0.0, 0.0]


def test_heli_param_set_on_a_running_simulator_is_refused_with_the_reason(processes):
    sim = procs.start_node("heli_plant", "sim", params={"mode": "realtime"})
    processes.append(sim)

    def heli(*args):
        return subprocess.run(["heli", "param", *args], capture_output=True, text=True,
                              timeout=60)

    got = heli("get", "sim", "command_timeout")
    assert got.returncode == 0 and got.stdout.strip() == "double: 0.1", got.stderr
    refused = heli("set", "sim", "command_timeout", "10.0")
    assert refused.returncode == 1, refused.stdout
    assert "command_timeout=10.0 refused" in refused.stderr, refused.stderr
    assert "fixed for the run" in refused.stderr and "-p command_timeout:=10.0" in refused.stderr
    assert heli("get", "sim", "command_timeout").stdout.strip() == "double: 0.1"
