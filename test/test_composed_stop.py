"""The simulator and the recorder in one process (heli_bringup.composed --staged, as
heli up runs them in realtime): the plant is made once the recorder has matched the
graph, the first SIGINT closes the plant only, and what the rest of the graph sends
after it is still recorded until the second."""

import os
import signal
import time

from heli_common import interfaces
from heli_msgs.msg import Reference

from graph import spin_until


def _node_names(node) -> set[str]:
    return set(node.get_node_names())


def test_the_first_sigint_closes_the_plant_and_the_recorder_keeps_what_comes_after(
        tmp_path, ros, executor, processes):
    from heli_bag.bagio import read_bag
    from heli_bringup import processes as procs
    from heli_bringup.scenario import find_scenario

    node = ros.node("late_sender")
    pub = node.create_publisher(Reference, interfaces.REFERENCE, interfaces.PUBLISH_QOS)
    bag = tmp_path / "bag"
    argv = [str(procs.executable_path("heli_bringup", "composed")), "--staged",
            "--wait-for", "late_sender", "record", "sim", "--ros-args",
            "--params-file", str(find_scenario("part3_lqr_integral")),
            "-p", f"record:output:={bag}", "-p", "sim:mode:=realtime",
            "-p", "sim:realtime_min_subscribers:=0"]
    proc = procs.start("sim", argv)
    processes.append(proc)
    assert spin_until(executor, lambda: {"sim", "record"} <= _node_names(node), 30), \
        proc.output()
    assert spin_until(executor, lambda: any("sample 0 out" in ln for ln in proc.lines), 30), \
        proc.output()
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGINT)
    assert spin_until(executor, lambda: "sim" not in _node_names(node), 10), proc.output()
    assert proc.poll() is None and "record" in _node_names(node)
    late = Reference()
    late.header.stamp = interfaces.stamp_from_nanoseconds(time.time_ns())
    late.pitch = 0.123
    pub.publish(late)
    spin_until(executor, lambda: False, 0.5)
    os.kill(proc.pid, signal.SIGINT)
    assert proc.popen.wait(timeout=10) == 0, proc.output()
    assert "the plant is closed; the others stop at the next signal" in proc.output()
    series, _ = read_bag(bag)
    assert [m.pitch for m in series["/heli/reference"].messages] == [0.123]
    assert series["/heli/measurement"].messages[0].seq == 0
