"""Every way a node's process is told to stop lands safe, on real processes: the bridge
on the emulated board, flying at 4 V a motor, leaves 0 V and a closed board (the
board's record shows what was written and the close) on SIGINT, SIGTERM, SIGHUP,
SIGQUIT, a closed terminal and an exception raised in a callback; the simulator and
the controller stop cleanly on SIGHUP and SIGQUIT."""

import fcntl
import json
import os
import select
import signal
import subprocess
import sys
import termios
import threading
import time

import pytest
import rclpy
from test_bridge import WATCHDOG, Answerer

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_common.command_line import ros_args
from heli_msgs.msg import Voltages

from graph import Collector, spin_until

#: Wall-clock bound on a process starting or stopping, s (a loaded 2-core machine).
TIMEOUT = 30.0


def bridge_params(record) -> dict:
    return {"board_type": "emulated", "board_watchdog": WATCHDOG,
            "emulated.record": str(record)}


def fly_at_4_volts(context, executor, bridge_output):
    """A stand-in controller answering every sample with V_s = 8 V (4 V a motor),
    spun until the bridge reports it wrote them."""
    node = rclpy.create_node("tester", context=context)
    answer = Answerer(node, lambda m: (8.0, 0.0))
    executor.add_node(node)
    assert spin_until(executor, lambda: any(m.v_f == 4.0 for m in answer.measurements),
                      timeout=TIMEOUT), bridge_output()
    return answer


def wait_exit(popen, output) -> int:
    try:
        return popen.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running {TIMEOUT:g} s after it was told to stop:\n{output()}")


def assert_left_at_0_V_and_closed(record) -> None:
    data = json.loads(record.read_text())
    assert data["max_abs_written"] == 4.0  # the motors really ran...
    assert data["last_analog"] == [0.0, 0.0]  # ...and were left at 0 V
    assert data["closed"] and data["events"][-3:] == ["task_stop", "task_delete", "close"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT],
                         ids=lambda s: s.name)
def test_every_stop_signal_leaves_the_bridge_at_0_V_with_its_board_closed(
        context, executor, processes, tmp_path, sig):
    record = tmp_path / "board.json"
    bridge = procs.start_node("heli_hardware", "bridge", params=bridge_params(record))
    processes.append(bridge)
    fly_at_4_volts(context, executor, bridge.output)
    os.kill(bridge.pid, sig)
    assert wait_exit(bridge.popen, bridge.output) == 0, bridge.output()
    assert_left_at_0_V_and_closed(record)
    assert "motors at 0 V, board closed" in bridge.output()
    assert "Traceback" not in bridge.output()


def test_a_closed_terminal_leaves_the_bridge_at_0_V_with_its_board_closed(
        context, executor, processes, tmp_path):
    """The bridge started in a terminal (a pty its controlling terminal, as `heli run
    heli_hardware bridge` in a window); the window closes: the kernel hangs up the
    terminal and sends the bridge SIGHUP."""
    record = tmp_path / "board.json"
    master, slave = os.openpty()
    argv = [str(procs.executable_path("heli_hardware", "bridge")),
            *ros_args((), bridge_params(record), None, ())]

    def controlling_terminal():
        os.setsid()
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    popen = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave,
                             preexec_fn=controlling_terminal, close_fds=True)
    os.close(slave)
    proc = procs.NodeProcess("bridge", argv, popen)
    processes.append(proc)
    screen: list[str] = []
    closing = threading.Event()

    def pump():
        while not closing.is_set():
            if select.select([master], [], [], 0.05)[0]:
                try:
                    screen.append(os.read(master, 4096).decode(errors="replace"))
                except OSError:
                    return

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    fly_at_4_volts(context, executor, lambda: "".join(screen))
    closing.set()
    reader.join(timeout=2.0)
    os.close(master)  # the terminal window closes
    assert wait_exit(popen, lambda: "".join(screen)) == 0, "".join(screen)
    assert_left_at_0_V_and_closed(record)


#: The bridge executable's main, with its Voltages callback raising on V_s = 9 V: a bug
#: in a callback, in the process's own executor thread.
RAISING_BRIDGE = """
from heli_hardware import bridge
on_voltages = bridge.Bridge._on_voltages
def raising(self, msg):
    if msg.v_s == 9.0:
        raise RuntimeError(f"a bug in a callback (Voltages seq {msg.seq})")
    on_voltages(self, msg)
bridge.Bridge._on_voltages = raising
from heli_common.entry import run
run("heli_hardware.bridge:main")
"""


def test_an_exception_in_a_callback_leaves_the_bridge_at_0_V_with_its_board_closed(
        context, executor, processes, tmp_path):
    record = tmp_path / "board.json"
    bridge = procs.start("bridge", [sys.executable, "-c", RAISING_BRIDGE,
                                    *ros_args((), bridge_params(record), None, ())])
    processes.append(bridge)
    answer = fly_at_4_volts(context, executor, bridge.output)
    answer.law = lambda m: (9.0, 0.0)
    assert spin_until(executor, lambda: bridge.poll() is not None, timeout=TIMEOUT), \
        bridge.output()
    assert bridge.popen.wait() == 1, bridge.output()
    out = bridge.output()
    assert "a bug in a callback" in out and "motors at 0 V, board closed" in out, out
    assert_left_at_0_V_and_closed(record)  # 4.5 V never reached the board


@pytest.mark.parametrize("sim_sig, controller_sig", [(signal.SIGHUP, signal.SIGQUIT),
                                                     (signal.SIGQUIT, signal.SIGHUP)],
                         ids=["sim_SIGHUP-controller_SIGQUIT", "sim_SIGQUIT-controller_SIGHUP"])
def test_the_simulator_and_the_controller_stop_cleanly_on_sighup_and_sigquit(
        context, executor, processes, sim_sig, controller_sig):
    """Status 0 and each node's shutdown path run (the simulator's report of its run),
    not the signal's default death (a core dump for SIGQUIT)."""
    sim = procs.start_node("heli_plant", "sim", params={"mode": "realtime"})
    controller = procs.start_node("heli_control", "controller", params={"mode": "lqr"})
    processes += [sim, controller]
    node = rclpy.create_node("tester", context=context)
    voltages = Collector(node, Voltages, interfaces.VOLTAGES, interfaces.CONTROL_QOS)
    executor.add_node(node)
    assert spin_until(executor, lambda: len(voltages) > 50, timeout=TIMEOUT), (
        sim.output() + "\n" + controller.output())
    os.kill(controller.pid, controller_sig)
    os.kill(sim.pid, sim_sig)
    assert wait_exit(controller.popen, controller.output) == 0, controller.output()
    assert wait_exit(sim.popen, sim.output) == 0, sim.output()
    deadline = time.monotonic() + 5.0
    while "realtime: " not in sim.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "samples" in sim.output() and "realtime: " in sim.output(), sim.output()
    assert "Traceback" not in sim.output() + controller.output()
