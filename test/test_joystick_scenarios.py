"""The joystick scenarios: config/joystick.yaml, manual.yaml and keyboard.yaml name only
parameters the nodes have, and the stick flies the simulated rig in realtime: open
loop in manual mode (Part I.2), through the pitch PD in joystick mode (Part II.1)."""

import math
import os
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from heli_bringup import processes as procs
from heli_bringup.scenario import load_scenario, node_params, read_params_file
from heli_common import interfaces
from heli_joystick.joy import Joystick
from heli_joystick.keyboard import KeyboardTeleop
from heli_joystick.profile import parse_profile
from heli_joystick.reference import ScriptedReference
from heli_joystick.teleop import Teleop
from heli_msgs.msg import Measurement
from heli_plant.model import load_rig

from graph import spin_until

CONFIG = Path(__file__).resolve().parents[1] / "config"
NODES = {"joy": Joystick, "teleop": Teleop, "keyboard": KeyboardTeleop,
         "reference": ScriptedReference}


class _NoDevice:
    def poll(self):
        return []

    def close(self):
        pass


@pytest.mark.parametrize("name, nodes", [
    ("joystick", ["sim", "joy", "teleop", "controller"]),
    ("manual", ["sim", "joy", "teleop"]),
    ("keyboard", ["sim", "controller"]),
])
def test_each_scenario_names_only_parameters_its_nodes_declare(name, nodes, context):
    scenario = load_scenario(str(CONFIG / f"{name}.yaml"))
    assert [n.name for n in scenario.nodes] == nodes
    assert scenario.mode == "realtime"
    for node_name, cls in NODES.items():
        if node_name not in scenario.params:
            continue
        values = node_params(scenario.params, node_name)
        overrides = [Parameter(k, value=v) for k, v in values.items()]
        kwargs = {}
        master = slave = None
        if cls is Joystick:
            kwargs["backend"] = _NoDevice()
        if cls is KeyboardTeleop:
            master, slave = os.openpty()
            kwargs["stdin"] = os.fdopen(slave, "rb", buffering=0, closefd=False)
            kwargs["stdout"] = open(os.devnull, "w")
        node = cls(context=context, parameter_overrides=overrides, **kwargs)
        try:
            declared = set(node.list_parameters([], 0).names)
            assert set(values) <= declared, f"{name}.yaml {node_name}: {set(values) - declared}"
            for key, value in values.items():
                assert node.get_parameter(key).value == pytest.approx(value), key
        finally:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
            if master is not None:
                os.close(master)
                os.close(slave)


def start(processes, scenario, *names, **extra):
    path = str(CONFIG / f"{scenario}.yaml")
    for name in names:
        spec = next(n for n in load_scenario(path).nodes if n.name == name)
        params = {"mode": "realtime"} if name == "sim" else {}
        params.update(extra.get(name, {}))
        processes.append(procs.start_node(spec.package, spec.executable, name=name,
                                          params_files=[path], params=params))


def pilot_and_measurements(context, executor):
    pilot = Node("pilot", context=context)
    executor.add_node(pilot)
    joy_pub = pilot.create_publisher(Joy, interfaces.JOY, interfaces.CONTROL_QOS)
    latest = []
    pilot.create_subscription(Measurement, interfaces.MEASUREMENT, lambda m: (
        latest.clear(), latest.append(m)), interfaces.CONTROL_QOS)
    return pilot, joy_pub, latest


def fly(executor, joy_pub, axes, buttons, until, timeout):
    """Hold the stick (Joy at 100 Hz, as the joy node sends it) until until() holds."""
    stick = Joy()
    stick.axes = [float(a) for a in axes]
    stick.buttons = list(buttons)
    last = [0.0]

    def done():
        if time.monotonic() - last[0] >= 0.01:
            joy_pub.publish(stick)
            last[0] = time.monotonic()
        return until()

    return spin_until(executor, done, timeout, step=0.005)


def test_manual_flight_puts_the_stick_on_the_motors_open_loop(context, executor, processes):
    start(processes, "manual", "teleop", "sim")
    pilot, joy_pub, latest = pilot_and_measurements(context, executor)
    v_s_star = load_rig().V_s_star

    def applied(v_s, v_d):
        if not latest:
            return False
        m = latest[0]
        return math.isclose(m.v_f + m.v_b, v_s, abs_tol=1e-6) and \
            math.isclose(m.v_f - m.v_b, v_d, abs_tol=1e-6)

    held = [0, 0, 0, 0, 1]
    # y half forward: V_s* + 0.5 * 3 V; x half right (ROS joy -0.55): V_d = +0.5 V.
    assert fly(executor, joy_pub, [-0.55, 0.55], held,
               lambda: applied(v_s_star + 1.5, 0.5), 20.0), \
        (latest, [p.output() for p in processes])
    # Let go of the dead-man: both motors at 0 V, the rig falls back.
    assert fly(executor, joy_pub, [-0.55, 0.55], [0] * 5, lambda: applied(0.0, 0.0), 10.0)


def test_the_stick_flies_the_pitch_pd_in_realtime(context, executor, processes):
    try:
        procs.executable_path("heli_control", "controller")
    except procs.ExecutableNotFound as err:
        pytest.skip(f"the controller is not built: {err}")
    start(processes, "joystick", "teleop", "controller", "sim",
          sim={"initial_state": [0.0] * 6})
    pilot, joy_pub, latest = pilot_and_measurements(context, executor)
    # Stick half right (ROS joy -0.55): pitch reference 0.5 * 0.4 rad = 0.2 rad; the PD
    # at w0 = 2.5 rad/s, zeta = 1 settles in about 2.5 s.
    assert fly(executor, joy_pub, [-0.55, 0.0], [0, 0, 0, 0, 1],
               lambda: latest and abs(latest[0].pitch - 0.2) < 0.02, 20.0), \
        (latest, [p.output() for p in processes])
    # Dead-man released: the neutral reference brings the head back level.
    assert fly(executor, joy_pub, [-0.55, 0.0], [0] * 5,
               lambda: latest and abs(latest[0].pitch) < 0.02, 15.0)


def scenario_profiles():
    for path in sorted(CONFIG.glob("*.yaml")):
        try:
            params = read_params_file(path)
        except Exception:  # not a params file (e.g. the rig file)
            continue
        if "profile" in params.get("reference", {}):
            yield pytest.param(params["reference"]["profile"], id=path.stem)


@pytest.mark.parametrize("profile", list(scenario_profiles()))
def test_every_profile_in_config_is_one_the_reference_node_takes(profile):
    assert parse_profile(profile).segments
