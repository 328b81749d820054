"""One controller per run (docs/safety.md): a plant, simulator or bridge, answers the
first controller of its run and drops any other's commands, saying so once and naming
it; a controller started by hand answers a run only as the only controller on the ROS
domain. The rules in-process first, then real processes: another process's voltages
on a realtime run never reach the motors, and a second controller started by hand
refuses to fly, naming the first."""

from __future__ import annotations

import os
import time

import pytest
import rclpy

from heli_bringup.processes import start, start_node, stop
from heli_common import interfaces
from heli_common.runs import alone_message, hand_started_refusal
from heli_msgs.msg import Measurement, Voltages
from heli_plant.clocking import Answer, LockstepLoop
from heli_plant.model import load_rig
from heli_plant.plant import SimulatedRig
from heli_plant.safety import (
    ANSWERING,
    OTHER_CONTROLLER,
    FirstController,
    FreshCommands,
    Verdict,
)

from graph import spin_while_alive

RUN = 0x4444
DT = 0.002
V_MAX = load_rig().params.v_max
#: Start of a node process (python, rclpy, numpy, discovery) on a busy 2-core machine.
START = 30.0
#: The intruder's command: both motors pushing down (V_f = -4 V, V_b = -5 V).
INTRUDER = {"v_s": -9.0, "v_d": 1.0}
INTRUDER_V = (-4.0, -5.0)


# -- the rules ----------------------------------------------------------------------------

def test_the_first_controller_of_the_run_is_answered_and_another_is_said_once():
    first = FirstController(RUN)
    taken, note = first.admit("/controller")
    assert taken and note.kind == ANSWERING
    assert note.text.startswith("answering /controller, the first controller of run "
                                "00004444")
    assert first.admit("/controller") == (True, None)
    taken, note = first.admit("/controller2")
    assert not taken and note.kind == OTHER_CONTROLLER
    assert note.text.startswith("dropped Voltages from /controller2: this plant answers "
                                "/controller, the first controller of run 00004444 (one "
                                "controller per run); stop /controller2")
    assert first.admit("/controller2") == (False, None)  # said once
    taken, note = first.admit("")  # a publisher that names nobody is another one too
    assert not taken and "names no controller" in note.text
    assert first.admit("/controller") == (True, None)  # the first flies on
    assert first.others == 3
    assert first.report() == ("3 of other controllers dropped (a publisher that names no "
                              "controller (Voltages.controller empty): 1, /controller2: 2)")


def test_a_command_of_another_run_never_makes_its_sender_the_runs_controller():
    fresh = FreshCommands(RUN, DT, 0.1)
    assert fresh.take(RUN + 1, 0, 0, "/intruder") == (Verdict.FOREIGN, None)
    assert fresh.controllers.controller is None
    verdict, note = fresh.take(RUN, 0, 0, "/controller")
    assert verdict is Verdict.TAKEN and note.kind == ANSWERING
    verdict, note = fresh.take(RUN, 1, 1, "/intruder")
    assert verdict is Verdict.OTHER and note.kind == OTHER_CONTROLLER
    assert fresh.last == 0  # the intruder's seq 1 is not the command in force
    assert fresh.check(RUN, 1, 1, "/controller") is Verdict.TAKEN


def test_in_lockstep_another_controllers_answer_never_moves_the_rig():
    published = []
    plant = SimulatedRig(load_rig())
    loop = LockstepLoop(plant, lambda: published.append(plant.seq), RUN)
    loop.start()
    assert loop.answer(0, RUN, 7.0, 0.0, "/controller") == Answer.NONE
    assert published == [0, 1]
    did = loop.answer(1, RUN, -9.0, 1.0, "/intruder")
    assert did == Answer.OTHER and published == [0, 1]
    note, = loop.notes(did, 1, RUN, -9.0, 1.0)
    assert note.kind == OTHER_CONTROLLER and "/intruder" in note.text
    assert loop.notes(loop.answer(1, RUN, -9.0, 1.0, "/intruder"), 1, RUN, -9.0, 1.0) == []
    assert loop.answer(1, RUN, 7.0, 0.0, "/controller") == Answer.NONE
    assert published == [0, 1, 2] and (loop.v_s, loop.v_d) == (7.0, 0.0)
    assert "2 of other controllers dropped (/intruder: 2)" in loop.report(1.0, 0)[0]


def test_a_controller_started_by_hand_answers_only_as_the_only_controller_on_the_domain():
    assert hand_started_refusal("/controller2", ["/controller2"], RUN) is None
    why = hand_started_refusal("/controller2", ["/controller", "/controller2"], RUN)
    assert why.startswith("another controller, /controller, publishes /heli/voltages on "
                          "this ROS domain: /controller2, started without a run id, refuses "
                          "to answer run 00004444")
    assert why.endswith(f"start this one with -p run_id:={RUN}")
    why = hand_started_refusal("/controller", ["/controller", "/controller", "/open_loop"],
                               RUN)
    assert why.startswith("other controllers, /open_loop, another node named /controller, "
                          "publish /heli/voltages")
    assert alone_message("/controller", RUN) == (
        "/controller, started without a run id, answers run 00004444: the only controller "
        "on this ROS domain")


# -- real processes -----------------------------------------------------------------------

class Watch:
    """A node of the test that keeps every measurement and voltage with the monotonic
    time it arrived."""

    def __init__(self, context, executor):
        self.executor = executor
        self.node = rclpy.create_node("one_controller_watch", context=context)
        executor.add_node(self.node)
        self.measurements: list[tuple[float, Measurement]] = []
        self.voltages: list[tuple[float, Voltages]] = []
        for msg_type, topic, into in ((Measurement, interfaces.MEASUREMENT, self.measurements),
                                      (Voltages, interfaces.VOLTAGES, self.voltages)):
            self.node.create_subscription(
                msg_type, topic, lambda m, into=into: into.append((time.monotonic(), m)),
                interfaces.RECORD_QOS)

    def until(self, predicate, timeout: float, what: str, procs=()) -> None:
        spin_while_alive(self.executor, predicate, timeout, what, procs)

    def since(self, t: float) -> list[Measurement]:
        return [m for arrived, m in self.measurements if arrived >= t]

    def sent_by(self, controller: str) -> list[Voltages]:
        return [v for _, v in self.voltages if v.controller == controller]


def powered(m: Measurement) -> bool:
    return m.v_f != 0.0 or m.v_b != 0.0


def flown(ms: list[Measurement], n: int = 400) -> bool:
    """The last n samples all powered, none with the intruder's voltages on the motors."""
    return len(ms) >= n and all(powered(m) for m in ms[-n:]) and never(ms[-n:], {INTRUDER_V})


def never(ms: list[Measurement], applied: set[tuple[float, float]]) -> bool:
    """No sample with one of these (V_f, V_b) on the motors. (Whether each is powered
    depends on the load too: a controller starved past command_timeout gets 0 V.)"""
    return not any((m.v_f, m.v_b) in applied for m in ms)


def motors(v: Voltages) -> tuple[float, float]:
    """(V_f, V_b) of a command, saturated as the plant applies it."""
    clip = lambda x: max(-V_MAX, min(V_MAX, x))  # noqa: E731
    return clip(0.5 * (v.v_s + v.v_d)), clip(0.5 * (v.v_s - v.v_d))


def by_hand(name: str, package: str, executable: str, *ros_args: str):
    """`heli run package executable --ros-args ...` as a person starts it in a shell:
    no run id from a supervisor."""
    return start(name, ["heli", "run", package, executable, "--ros-args", *ros_args],
                 env=dict(os.environ, HELI_RUN_ID="0"))


PLANTS = {
    "sim": ("heli_plant", "sim", {"mode": "realtime"}),
    "bridge": ("heli_hardware", "bridge", {"board_type": "emulated", "board_watchdog": 1.0}),
}


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_the_plant_drops_another_processes_voltages_saying_so_once_naming_it(
        plant, processes, context, executor):
    """A realtime run (plant and pd controller of run 4444); then an open-loop source
    started by hand answers every sample with both motors pushing down: the plant says
    once that it drops /open_loop's voltages, names the controller it answers, and the
    motors never get the intruder's voltages while the controller flies on."""
    env = dict(os.environ, HELI_RUN_ID=str(RUN))
    watch = Watch(context, executor)
    package, executable, params = PLANTS[plant]
    ctrl = start_node("heli_control", "controller", params={"mode": "pd"}, env=env)
    rig = start_node(package, executable, params=params, env=env)
    processes += [ctrl, rig]
    watch.until(lambda: flown(watch.since(0.0), 500), START,
                "the controller flying the rig for a second", [ctrl, rig])
    intruder = by_hand("open_loop", "heli_control", "open_loop",
                       "-p", f"v_s:={INTRUDER['v_s']}", "-p", f"v_d:={INTRUDER['v_d']}")
    processes.append(intruder)
    watch.until(lambda: len(watch.sent_by("/open_loop")) > 500, START,
                "the intruder answering 500 samples", [ctrl, rig, intruder])
    t_intruding = min(t for t, v in watch.voltages if v.controller == "/open_loop")
    assert {v.run_id for v in watch.sent_by("/open_loop")} == {RUN}  # of this very run
    watch.until(lambda: "dropped Voltages from /open_loop" in rig.output(), 5.0,
                f"the {plant} saying it drops /open_loop's voltages", [rig])
    during = watch.since(t_intruding)
    assert during and never(during, {INTRUDER_V}), "the intruder's voltages reached the motors"
    stop([intruder])
    t_after = time.monotonic()
    watch.until(lambda: flown(watch.since(t_after)), START, "the controller flying on",
                [ctrl, rig])
    codes = stop([rig])
    out = rig.output()
    assert codes[executable] == 0, out
    assert out.count("dropped Voltages from /open_loop: this plant answers /controller, "
                     "the first controller of run 00004444 (one controller per run)") == 1, out
    assert out.count("answering /controller, the first controller of run 00004444") == 1, out
    dropped = int(out.split(" of other controllers dropped (/open_loop: ")[1].split(")")[0])
    assert dropped >= len(watch.sent_by("/open_loop")) * 0.5, out  # best effort: the test
    print(f"\n{plant}: {dropped} of /open_loop's voltages dropped, "  # saw some of them
          f"{len(during)} samples flown by /controller meanwhile")


def test_a_second_controller_started_by_hand_refuses_to_fly_naming_the_first(
        processes, context, executor):
    """A controller started by hand beside a realtime simulator answers its run as the
    only controller on the domain, and says so; a second one started by hand
    (`heli run heli_control controller --ros-args -p mode:=lqr -r __node:=controller2`)
    ends with status 1 naming the first, which flies on; the simulator answers the
    first only, and names the second at most once (if an answer of it got out before
    it refused)."""
    watch = Watch(context, executor)
    sim = start_node("heli_plant", "sim", params={"mode": "realtime"},
                     env=dict(os.environ, HELI_RUN_ID=str(RUN)))
    first = by_hand("controller", "heli_control", "controller", "-p", "mode:=pd")
    processes += [sim, first]
    watch.until(lambda: flown(watch.since(0.0), 500), START,
                "the controller started by hand flying the rig for a second", [sim, first])
    watch.until(lambda: alone_message("/controller", RUN) in first.output(), 5.0,
                "it saying it is the only controller on the domain", [first])
    second = by_hand("controller2", "heli_control", "controller", "-p", "mode:=lqr",
                     "-r", "__node:=controller2")
    processes.append(second)
    t_second = time.monotonic()
    watch.until(lambda: second.poll() is not None, 2 * START, "the second controller ending",
                [sim, first])
    said = second.output()
    assert second.poll() == 1, said
    assert "another controller, /controller, " in said and "/controller2" in said, said
    assert "refuses to answer" in said, said
    t_after = time.monotonic()
    watch.until(lambda: flown(watch.since(t_after)), START, "the first flying on",
                [sim, first])
    # What reached the motors meanwhile was the first's: any answer of the second was
    # dropped (said once at most). Saturated or 0 V answers could be either's: not told.
    its = {motors(v) for v in watch.sent_by("/controller2")}
    assert never(watch.since(t_second), {v for v in its if all(0 < abs(x) < V_MAX for x in v)})
    assert sim.output().count("dropped Voltages from /controller2") <= 1, sim.output()
    codes = stop([sim])
    assert codes["sim"] == 0
    report = sim.output().split(" of other controllers dropped")[0].rsplit(", ", 1)[-1]
    sent = len(watch.sent_by("/controller2"))
    print(f"\nsecond controller: refused; {sent} of its answers seen by the test, "
          f"{report} dropped by the simulator")
