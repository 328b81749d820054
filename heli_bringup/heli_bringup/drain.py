"""The end of a `heli up` run: the stop order (plant, the others, recorder last) and,
in lockstep, the drain that lets the recorder catch up before a node leaves."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

from heli_bringup import processes
from heli_bringup.plan import RECORDER, Plan
from heli_bringup.probe import Probe

#: s at most that a lockstep run's stop waits for a recorder still receiving.
CATCH_UP_LIMIT = 120.0
#: s of grace a node gets after SIGINT before it is killed.
GRACE = 5.0


def stop_all(procs: list[processes.NodeProcess], plan: Plan, probe: Probe,
             say: Callable[[str], None]) -> dict[str, int]:
    """Stop everything, the plant first, the recorder last; the exit codes of those that
    did not end cleanly (0, or the signal they were stopped with).

    In lockstep the loop can outrun the recorder, and a node that leaves takes
    along what it sent that the recorder has not received yet (a reliable writer
    resends what was lost on the way; gone, it cannot). So with a recorder:
    the other nodes are paused (SIGSTOP), which halts the loop at sample k with
    the plant alive; once the recorder holds samples 0..k, the plant is
    stopped; the others resume (their answers to k go out) and, once the recorder
    holds the answers too, are stopped; the recorder last."""
    sim = [p for p in procs if p.name == plan.plant_name]
    rec = [p for p in procs if p.name == RECORDER.name]
    others = [p for p in procs if p not in sim and p not in rec]
    already = {p.name: p.poll() for p in procs if p.poll() is not None}
    codes: dict[str, int] = {}
    if plan.mode == "lockstep" and sim and rec and others and not already:
        paused = []
        try:
            for p in others:
                os.kill(p.pid, signal.SIGSTOP)
                paused.append(p)
            catch_up(probe, lambda: probe.recorder_has(probe.seq, answers=False), say)
            codes.update(processes.stop(sim, grace=GRACE))
        except ProcessLookupError:
            pass
        finally:
            for p in paused:
                try:
                    os.kill(p.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
        # The scripted reference's last samples too: those up to the duration + lead.
        references = plan.expected_references()
        catch_up(probe, lambda: probe.recorder_has(probe.seq, answers=True,
                                                   references=references), say)
    if plan.recorder_with_plant() and sim and sim[0].poll() is None:
        # The plant's process holds the recorder: its first SIGINT closes the plant,
        # the recorder takes the others' last words, and goes last.
        close_plant_only(sim[0], plan.plant_name, probe)
        groups = (others, sim)
    else:
        groups = (sim, others, rec)
    for group in groups:
        codes.update(processes.stop([p for p in group if p.name not in codes], grace=GRACE))
    return {n: c for n, c in codes.items()
            if n not in already and c not in (0, -signal.SIGINT, 130)}


def close_plant_only(proc: processes.NodeProcess, plant: str, probe: Probe) -> None:
    """SIGINT to a staged process (heli_bringup.composed --staged), then until its plant
    node has left the graph (at most GRACE s)."""
    try:
        os.kill(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + GRACE
    while proc.poll() is None and time.monotonic() < deadline:
        if plant not in probe.node_names():
            return
        probe.spin(0.02)


def catch_up(probe: Probe, done: Callable[[], bool], say: Callable[[str], None],
             timeout: float = 5.0) -> bool:
    """Spin the probe until done() (its newest sample first: once no newer one
    comes within 0.1 s, the last one), while the recorder's counts still grow: at
    most timeout s without a message more, CATCH_UP_LIMIT s in all (a loaded machine
    leaves a keep-all recorder seconds behind a lockstep loop; it is not lost)."""
    for _ in range(40):
        before = probe.seq
        probe.spin(0.05)
        probe.spin(0.05)
        if probe.seq == before:
            break
    start = time.monotonic()
    deadline, held = start + timeout, None
    while time.monotonic() < deadline:
        if done():
            return True
        state = probe.recorder_state()
        counts = sum(state.counts.values()) if state else None
        if counts != held:
            held = counts
            deadline = min(time.monotonic() + timeout, start + CATCH_UP_LIMIT)
        probe.spin(0.02)
    say("warning: the recorder did not catch up with the last samples "
        f"({timeout:g} s without a message more)")
    return False
