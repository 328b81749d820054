"""The simulator's time modes as plain rules (heli_plant.clocking), on a fake clock:
in realtime sample k is due at t0 + k dt and a late tick integrates every sample it
missed; no command for command_timeout cuts the motors until commands resume; loop
latency and deadlines are counted per sample; in lockstep only the answer to the
waiting sample moves the rig, and at stop_at the loop holds."""

import math
import re

import pytest

from heli_plant import clocking
from heli_plant.clocking import Answer, LockstepLoop, LoopLatency, RealtimeLoop
from heli_plant.model import load_rig
from heli_plant.plant import SimulatedRig
from heli_plant.safety import ANSWERING

RIG = load_rig()
DT_NS = 2_000_000
T0 = 10**12  # a node clock far from 0, in ns
RUN = 0x5eed  # the plant's run id


def realtime():
    published = []
    plant = SimulatedRig(RIG, dt=DT_NS * 1e-9)
    loop = RealtimeLoop(plant, lambda stamp_ns: published.append((plant.seq, stamp_ns)), RUN,
                        command_timeout=0.1)
    return loop, published


def test_sample_k_is_due_at_t0_plus_k_dt_and_a_late_tick_catches_up():
    loop, published = realtime()
    loop.tick(T0, 0.0, 0.1)
    assert published == [(0, T0)]  # the first tick is t0: sample 0
    loop.tick(T0 + DT_NS * 4 // 10, 0.0, 0.1)
    assert len(published) == 1  # sample 1 not due yet
    loop.tick(T0 + DT_NS * 9 // 10, 0.0, 0.1)
    assert published[-1] == (1, T0 + DT_NS)  # the nearest sample: ticks scatter both ways
    loop.tick(T0 + 5 * DT_NS + DT_NS // 4, 0.0, 0.1)  # late by 3 samples
    assert published[1:] == [(k, T0 + k * DT_NS) for k in range(1, 6)]
    assert loop.plant.seq == 5  # sim time kept wall time
    loop.tick(T0 + 5 * DT_NS + DT_NS // 3, 0.0, 0.1)
    assert loop.plant.seq == 5  # a tick with nothing due does nothing


def test_ticks_on_time_have_no_period_jitter_and_a_late_one_shows_by_how_much():
    loop, _ = realtime()
    for k in range(5):
        loop.tick(T0 + k * DT_NS, 0.0, 0.1)
    assert loop.period_jitter.count == 3 and loop.period_jitter.max == 0.0
    loop.tick(T0 + 7 * DT_NS + 300_000, 0.0, 0.1)  # three samples in one tick, 0.3 ms late
    assert loop.period_jitter.max == pytest.approx(0.3e-3)


def test_no_command_for_command_timeout_cuts_the_motors_until_commands_resume():
    loop, _ = realtime()
    loop.tick(T0, 0.0, 0.1)
    assert loop.answer(0, RUN, 8.0, 1.0, now=0.001, now_ns=T0 + 1000) == Answer.NONE
    assert not loop.tick(T0 + DT_NS, 0.05, 0.1)
    assert (loop.plant.v_f, loop.plant.v_b) == (4.5, 3.5)  # followed
    assert loop.tick(T0 + 2 * DT_NS, 0.2, 0.1)  # 0.199 s since the last: cut, said once
    assert (loop.v_s, loop.v_d) == (0.0, 0.0) and loop.plant.v_f == 0.0
    assert not loop.tick(T0 + 3 * DT_NS, 0.3, 0.1)  # still cut, not said again
    assert loop.answer(3, RUN, 7.0, 0.0, now=0.31, now_ns=T0 + 3 * DT_NS) == Answer.RESUMED
    loop.tick(T0 + 4 * DT_NS, 0.32, 0.1)
    assert loop.plant.v_f == 3.5  # followed again


def test_before_the_first_command_the_motors_get_zero_volts_without_a_warning():
    loop, _ = realtime()
    loop.tick(T0, 0.0, 0.1)
    assert not loop.tick(T0 + DT_NS, 5.0, 0.1)
    assert (loop.plant.v_f, loop.plant.v_b) == (0.0, 0.0)
    assert loop.answer(1, RUN, 7.0, 0.0, now=5.0, now_ns=T0 + DT_NS) == Answer.NONE  # not "back"


def test_a_nan_command_is_dropped_counted_and_the_last_good_one_held():
    loop, _ = realtime()
    loop.tick(T0, 0.0, 0.1)
    loop.answer(0, RUN, 8.0, 1.0, now=0.0, now_ns=T0)
    assert loop.answer(0, RUN, math.nan, 0.0, now=0.0, now_ns=T0) == Answer.DROPPED
    assert loop.answer(0, RUN, 1.0, math.inf, now=0.0, now_ns=T0) == Answer.DROPPED
    assert (loop.v_s, loop.v_d, loop.rejected) == (8.0, 1.0, 2)


def test_a_command_older_than_command_timeout_or_of_another_run_is_not_taken():
    loop, _ = realtime()
    assert loop.answer(0, RUN, 8.0, 1.0, now=0.0, now_ns=T0) == Answer.FUTURE  # none out
    for k in range(60):
        loop.tick(T0 + k * DT_NS, k * 0.002, 0.1)
    assert loop.answer(59, RUN + 1, 8.0, 1.0, now=0.12, now_ns=T0) == Answer.FOREIGN
    assert loop.answer(60, RUN, 8.0, 1.0, now=0.12, now_ns=T0) == Answer.FUTURE
    assert loop.answer(8, RUN, 8.0, 1.0, now=0.12, now_ns=T0) == Answer.STALE  # 0.102 s
    assert (loop.v_s, loop.v_d) == (0.0, 0.0)  # none taken
    assert loop.answer(9, RUN, 8.0, 1.0, now=0.12, now_ns=T0) == Answer.NONE  # 0.1 s: fresh
    assert loop.answer(8, RUN, 7.0, 0.0, now=0.12, now_ns=T0) == Answer.STALE  # older one
    assert (loop.v_s, loop.v_d, loop.foreign, loop.stale) == (8.0, 1.0, 1, 4)


def test_loop_latency_counts_the_first_answer_to_each_sample_against_its_deadline():
    latency = LoopLatency(dt=DT_NS * 1e-9)
    assert latency.summary(10) is None  # nothing answered yet
    for k in range(1, 11):
        latency.sent(k, k * DT_NS)
    latency.answered(1, 1 * DT_NS + 500_000)  # 0.5 ms: deadline met
    latency.answered(1, 1 * DT_NS + 900_000)  # a second answer to 1: not counted
    latency.answered(2, 2 * DT_NS + 3_000_000)  # 3 ms: after sample 3 was due
    latency.answered(4, 4 * DT_NS + 1_000_000)  # 3 was never answered
    assert latency.histogram.count == 3 and latency.first == 1
    text = latency.summary(10)
    # The form heli_bench.loop reads back.
    m = re.search(r"loop latency p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
                  r"deadline met ([\d.]+)% of (\d+) samples", text)
    assert m and float(m.group(3)) == pytest.approx(3.0)
    assert float(m.group(4)) == pytest.approx(20.0) and int(m.group(5)) == 10
    assert "(7 unanswered)" in text


def test_the_realtime_summary_has_the_period_jitter_and_the_loop_latency():
    loop, _ = realtime()
    for k in range(4):
        loop.tick(T0 + k * DT_NS, 0.0, 0.1)
        loop.answer(k, RUN, 7.0, 0.0, now=0.0, now_ns=T0 + k * DT_NS + 100_000)
    lines = loop.summary()
    assert lines[0].startswith("realtime: sample period jitter p50 ")
    assert lines[1].startswith("realtime: loop latency p50 ")
    assert "deadline met 75.000% of 4 samples" in lines[1]  # sample 0 is not timed


def test_what_a_realtime_loop_did_not_take_it_says_why_and_a_good_answer_says_nothing():
    loop, _ = realtime()
    said = loop.notes(loop.answer(0, RUN, 8.0, 1.0, now=0.0, now_ns=T0), 0, RUN, 8.0, 1.0)
    # The run's first command names the controller answered from now on.
    assert [n.kind for n in said] == [ANSWERING, clocking.NOT_TAKEN]
    assert said[1].text == ("dropped Voltages seq 0: this plant has published up to seq 0 "
                            "only (1 such so far)")
    loop.tick(T0, 0.0, 0.1)
    for k in range(1, 60):
        loop.tick(T0 + k * DT_NS, 0.0, 0.1)
    said = loop.notes(loop.answer(8, RUN, 8.0, 1.0, now=0.12, now_ns=T0), 8, RUN, 8.0, 1.0)
    assert said[0].kind == clocking.NOT_TAKEN and "stale, the newest sample is seq 59 and "\
        "commands older than command_timeout 0.1 s (50 samples)" in said[0].text
    said = loop.notes(loop.answer(59, RUN + 1, 8.0, 1.0, now=0.12, now_ns=T0), 59, RUN + 1,
                      8.0, 1.0)
    assert said[0].kind == clocking.NOT_TAKEN and "another graph on this ROS domain" in \
        said[0].text
    assert loop.notes(loop.answer(59, RUN, 8.0, 1.0, now=0.12, now_ns=T0), 59, RUN, 8.0,
                      1.0) == []
    said = loop.notes(loop.answer(59, RUN, math.nan, 1.0, now=0.12, now_ns=T0), 59, RUN,
                      math.nan, 1.0)
    assert [n.kind for n in said] == [clocking.NOT_FINITE]
    assert said[0].text == ("dropped Voltages seq 59 with v_s=nan, v_d=1.0: not finite; "
                            "holding v_s=8, v_d=1 (1 dropped so far)")


def lockstep(last_seq=None):
    published = []
    plant = SimulatedRig(RIG)
    loop = LockstepLoop(plant, lambda: published.append(plant.seq), RUN, last_seq)
    return loop, published


def test_in_lockstep_only_the_answer_to_the_waiting_sample_moves_the_rig():
    loop, published = lockstep()
    assert loop.answer(0, RUN, 7.0, 0.0) == Answer.STALE  # before sample 0 went out
    loop.start()
    assert published == [0]
    assert loop.answer(0, RUN, 7.0, 1.0) == Answer.NONE
    assert published == [0, 1] and (loop.plant.v_f, loop.plant.v_b) == (4.0, 3.0)
    assert loop.answer(0, RUN, 9.0, 0.0) == Answer.STALE  # a repeat of the answer to 0
    assert loop.answer(5, RUN, 9.0, 0.0) == Answer.STALE
    assert published == [0, 1] and loop.stale == 3
    assert (loop.v_s, loop.v_d) == (7.0, 1.0)  # stale answers are not taken


def test_in_lockstep_an_answer_of_another_run_never_moves_the_rig():
    loop, published = lockstep()
    loop.start()
    did = loop.answer(0, RUN ^ 1, 7.0, 1.0)
    assert did == Answer.FOREIGN
    assert published == [0] and loop.foreign == 1 and (loop.v_s, loop.v_d) == (0.0, 0.0)
    note, = loop.notes(did, 0, RUN ^ 1, 7.0, 1.0)
    assert note.kind == clocking.NOT_TAKEN and note.text.startswith(
        f"dropped Voltages of run {RUN ^ 1:08x} (this plant's run is {RUN:08x}): another "
        "graph on this ROS domain? (1 dropped so far)")
    said = loop.notes(loop.answer(5, RUN, 9.0, 0.0), 5, RUN, 9.0, 0.0)  # a stale one
    assert [n.kind for n in said] == [ANSWERING]  # the run's first command: its controller
    assert loop.answer(0, RUN, 7.0, 1.0) == Answer.NONE and published == [0, 1]


def test_in_lockstep_a_nan_answer_moves_the_rig_on_the_held_voltages():
    loop, published = lockstep()
    loop.start()
    loop.answer(0, RUN, 7.0, 1.0)
    assert loop.answer(1, RUN, math.nan, 0.0) == Answer.DROPPED
    assert published == [0, 1, 2] and (loop.plant.v_f, loop.plant.v_b) == (4.0, 3.0)
    assert loop.answer(2, RUN, 0.0, math.inf) == Answer.DROPPED
    assert loop.rejected == 2 and loop.plant.seq == 3


def test_in_lockstep_the_loop_holds_at_stop_at_and_says_so_once():
    loop, published = lockstep(last_seq=2)
    loop.start()
    loop.answer(0, RUN, 7.0, 0.0)
    loop.answer(1, RUN, 7.0, 0.0)
    assert published == [0, 1, 2]
    did = loop.answer(2, RUN, 7.0, 0.0)
    assert did == Answer.HOLDING and loop.holding
    assert [n.text for n in loop.notes(did, 2, RUN, 7.0, 0.0)] == [
        "lockstep: stop_at 0.004 s reached; holding at seq 2"]
    assert loop.report(0.5, 1) == [
        "lockstep: 2 samples, 0.004 s simulated in 0.500 s wall (4 samples/s); 0 non-finite "
        "voltages dropped, 0 answers to other samples ignored, 0 of other runs dropped, 0 "
        "of other controllers dropped, 1 re-sent"]
    assert loop.answer(2, RUN, 7.0, 0.0) == Answer.NONE
    assert published == [0, 1, 2] and loop.plant.seq == 2


def test_sample_0_waits_for_the_readers_a_publisher_of_voltages_and_every_truth_reader():
    from heli_plant.clocking import GraphCounts, StartGate

    gate = StartGate(3, need_writer=True, timeout=20.0)
    assert not gate.ready(GraphCounts(readers=2, writers=1, truth_readers=1, truth_in_graph=1))
    assert not gate.ready(GraphCounts(3, 0, 1, 1))  # nobody to answer yet
    assert not gate.ready(GraphCounts(3, 1, 0, 1))  # the recorder's truth reader unmatched
    assert gate.ready(GraphCounts(3, 1, 1, 1))
    # realtime with nobody asked for: at once, as a simulator started by hand
    assert StartGate(0, need_writer=False, timeout=20.0).ready(GraphCounts(0, 0, 0, 0))
    assert not gate.timed_out(19.9) and gate.timed_out(20.1)
    why = gate.why("realtime", GraphCounts(2, 0, 0, 1), ("controller", "estimator"),
                   "/heli/measurement", "/heli/voltages", "/heli/state_true")
    assert why == ("realtime: graph not ready after 20 s: 2 of 3 readers on /heli/measurement "
                   "matched (readers in the graph: controller, estimator), 0 publishers on "
                   "/heli/voltages, 0 of 1 readers on /heli/state_true matched")


def test_the_wait_for_the_start_rule_starts_once_ready_or_fails_once_naming_what_was_short():
    from heli_plant.clocking import GraphCounts, StartGate, StartWait, Waiting

    topics = ("/heli/measurement", "/heli/voltages", "/heli/state_true")
    looked = []

    def readers():
        looked.append(1)
        return ("controller",)
    wait = StartWait(StartGate(1, True, timeout=2.0), "realtime", since=10.0,
                     failed="the board's task never started, motors at 0 V")
    assert wait.look(GraphCounts(1, 0, 0, 0), 11.0, readers, *topics) == (Waiting.WAITING,
                                                                          None)
    state, note = wait.look(GraphCounts(1, 0, 0, 0), 12.5, readers, *topics)
    assert state is Waiting.TIMED_OUT and note.kind == clocking.NOT_READY
    assert note.text == ("realtime: graph not ready after 2 s: 1 of 1 readers on "
                         "/heli/measurement matched (readers in the graph: controller), 0 "
                         "publishers on /heli/voltages; the board's task never started, "
                         "motors at 0 V")
    assert looked == [1]  # the graph's readers looked up only to say why
    assert wait.look(GraphCounts(1, 1, 0, 0), 13.0, readers, *topics) == (
        Waiting.TIMED_OUT, None)  # said once; a late graph no longer starts it
    ready = StartWait(StartGate(1, True, timeout=2.0), "realtime", since=0.0)
    assert ready.look(GraphCounts(1, 1, 0, 0), 0.5, readers, *topics) == (Waiting.READY, None)
    assert ready.waited(0.75) == 0.75 and looked == [1]


def test_a_stream_of_nan_commands_does_not_hold_the_motors_on():
    """NaN answers to every sample, fresh and of its run: each dropped, and the command
    timeout fires as if none came (0.1 s after the last good one)."""
    loop, _ = realtime()
    loop.tick(T0, 0.0, 0.1)
    loop.answer(0, RUN, 8.0, 1.0, now=0.0, now_ns=T0)
    cut_at = None
    for k in range(1, 80):
        now = k * DT_NS * 1e-9
        if loop.tick(T0 + k * DT_NS, now, 0.1) and cut_at is None:
            cut_at = k
        assert loop.answer(k, RUN, math.nan, 0.0, now=now, now_ns=T0 + k * DT_NS) \
            == Answer.DROPPED
    assert cut_at == 51  # the first tick more than 0.1 s after the last good command
    assert (loop.plant.v_f, loop.plant.v_b) == (0.0, 0.0) and loop.rejected == 79
