"""The graph's time rules as plain classes, without ROS (docs/time.md): the lockstep seq
rule every node that answers samples keeps, and the controller's references, each
holding from its stamp on."""

from __future__ import annotations

import subprocess
import sys

from heli_common import runs
from heli_common.runs import Follow, RunFollower
from heli_common.sequence import SEQ_WINDOW, Arrival, SeqRule, resync_message
from heli_control import schedule
from heli_control.schedule import ZERO_REFERENCE, ReferenceSchedule

MS = 1_000_000  # ns


def answer(rule: SeqRule, seq: int) -> Arrival:
    """What a node does: sort the arrival, answer it if it is to be answered."""
    arrival = rule.arrival(seq)
    if arrival is Arrival.NEW or arrival.starts_over:
        rule.answered(seq)
    return arrival


# -- the seq rule -------------------------------------------------------------------------

def test_each_new_seq_is_answered_and_gaps_too():
    rule = SeqRule()
    assert [answer(rule, s) for s in (0, 1, 2, 5)] == [Arrival.NEW] * 4
    assert rule.last == 5


def test_the_same_seq_again_is_a_repeat_and_a_lower_one_is_stale():
    rule = SeqRule()
    for s in range(4):
        answer(rule, s)
    assert answer(rule, 3) is Arrival.REPEAT
    assert answer(rule, 3) is Arrival.REPEAT
    assert answer(rule, 1) is Arrival.STALE
    assert (rule.repeats, rule.stale, rule.restarts, rule.last) == (2, 1, 0, 3)


def test_seq_0_after_a_higher_one_is_a_restarted_simulator():
    rule = SeqRule()
    for s in range(10):
        answer(rule, s)
    assert answer(rule, 0) is Arrival.RESTART
    assert rule.restarts == 1 and rule.last == 0
    assert answer(rule, 1) is Arrival.NEW  # the new run goes on from there
    assert answer(rule, 0) is Arrival.RESTART


def test_a_sample_far_ahead_of_the_count_never_wedges_the_rule():
    """One sample with seq 2**63 (a bad writer, another plant's count): the samples of
    the run after it resynchronise the rule and are answered, and the jump is told."""
    rule = SeqRule()
    for s in range(100):
        answer(rule, s)
    assert answer(rule, 2**63) is Arrival.NEW
    assert answer(rule, 100) is Arrival.RESYNC
    assert (rule.resyncs, rule.jumped_from, rule.last) == (1, 2**63, 100)
    assert [answer(rule, s) for s in range(101, 110)] == [Arrival.NEW] * 9
    assert "jumped back from 9223372036854775808 to 100" in resync_message(rule, 100)
    # A few samples back is still stale, not a jump: within SEQ_WINDOW.
    assert answer(rule, 109 - SEQ_WINDOW) is Arrival.STALE
    assert answer(rule, 108 - SEQ_WINDOW) is Arrival.RESYNC


def test_a_sample_not_answered_leaves_the_next_one_new():
    """A node without a gain yet (or with stale estimates) does not answer: the same
    seq coming again is not a repeat of an answer that was never sent."""
    rule = SeqRule()
    assert rule.arrival(0) is Arrival.NEW  # not answered
    assert rule.arrival(0) is Arrival.NEW
    assert rule.repeats == 0


def test_seq_0_first_and_0_again_is_a_repeat_not_a_restart():
    rule = SeqRule()
    answer(rule, 0)
    assert answer(rule, 0) is Arrival.REPEAT and rule.restarts == 0


# -- the reference schedule ---------------------------------------------------------------

def ref(pitch: float) -> tuple[float, float, float, float]:
    return (pitch, 0.0, 0.0, 0.0)


def test_before_any_reference_holds_the_reference_is_zero():
    s = ReferenceSchedule()
    assert s.at(0) == ZERO_REFERENCE
    s.add(10 * MS, ref(0.2))
    assert s.at(4 * MS) == ZERO_REFERENCE
    assert s.at(10 * MS) == ref(0.2)


def test_the_newest_reference_stamped_at_or_before_t_is_in_force():
    s = ReferenceSchedule()
    s.add(0, ref(0.0))
    s.add(4 * MS, ref(0.2))  # ahead of the clock, as the scripted reference node sends
    s.add(8 * MS, ref(0.3))
    assert [s.at(t * MS)[0] for t in (0, 2, 4, 6, 8, 10)] == [0.0, 0.0, 0.2, 0.2, 0.3, 0.3]
    assert s.received == 3


def test_a_reference_arriving_late_for_an_earlier_time_applies_from_the_next_sample():
    s = ReferenceSchedule()
    s.add(0, ref(0.0))
    s.add(4 * MS, ref(0.2))
    assert s.at(4 * MS) == ref(0.2)
    s.add(5 * MS, ref(-0.1))  # stamped before the next sample at 6 ms
    assert s.at(6 * MS) == ref(-0.1)


def test_of_two_references_with_the_same_stamp_the_later_received_wins():
    s = ReferenceSchedule()
    s.add(2 * MS, ref(0.1))
    s.add(2 * MS, ref(0.5))
    assert s.at(2 * MS) == ref(0.5)


def test_references_older_than_the_one_in_force_are_dropped():
    s = ReferenceSchedule()
    for j in range(100):
        s.add(j * MS, ref(j))
    assert s.at(50 * MS) == ref(50)
    assert len(s) == 50  # the one in force and the 49 ahead
    s.add(20 * MS, ref(-1.0))  # older than the one in force: never applies
    assert s.at(51 * MS) == ref(51)


def test_after_a_restart_the_references_are_looked_up_afresh():
    s = ReferenceSchedule()
    s.add(0, ref(0.0))
    s.add(4 * MS, ref(0.2))
    s.add(8 * MS, ref(0.3))
    assert s.at(4 * MS) == ref(0.2)
    s.restart()  # a restarted simulator: its clock starts over at 0
    assert s.at(0) == ZERO_REFERENCE  # the one stamped 0 was dropped for good
    assert s.at(4 * MS) == ref(0.2)
    assert s.at(8 * MS) == ref(0.3)


def test_a_reference_for_another_run_or_not_finite_is_refused_and_told():
    s = ReferenceSchedule()
    assert s.offer(0, ref(0.1), run_id=5, answers=5) is None
    note = s.offer(MS, ref(0.2), run_id=6, answers=5)
    assert note.kind == schedule.FOREIGN_REFERENCE and s.foreign == 1
    assert note.text == ("dropped a reference for run 00000006: this controller answers run "
                         "00000005 (1 so far); another graph on this ROS domain?")
    note = s.offer(MS, (float("nan"), 0.0, 0.0, 0.0), run_id=5, answers=5)
    assert note.kind == schedule.BAD_REFERENCE and s.not_finite == 1
    assert note.text == ("dropped a reference with pitch=nan, elevation_rate=0.0, "
                         "travel_rate=0.0, elevation=0.0: not finite; the one in force stays")
    assert s.offer(2 * MS, ref(0.3), run_id=0, answers=5) is None  # 0: for any run
    assert s.offer(3 * MS, ref(0.4), run_id=9, answers=None) is None  # no run yet: any
    assert s.received == 3 and s.at(2 * MS) == ref(0.3)


# -- the run followed ---------------------------------------------------------------------

def test_a_node_follows_the_first_run_heard_and_tells_the_others_it_refuses():
    run = RunFollower()
    follow, note = run.admit(5, 0.0, "samples")
    assert follow is Follow.NEW_RUN and note.kind == runs.NEW_RUN and not run.starts_over
    assert note.text == "following run 00000005"
    assert run.admit(5, 0.1, "samples") == (Follow.SAME, None)
    follow, note = run.admit(6, 0.2, "samples")
    assert follow is Follow.FOREIGN and note.kind == runs.FOREIGN_RUN
    assert note.text.startswith("ignored 1 samples of run 00000006: this node answers run "
                                "00000005 (the first heard)")
    follow, note = run.admit(6, 2.0, "samples")  # run 5 silent for more than 1 s
    assert follow is Follow.NEW_RUN and run.starts_over and "starting over" in note.text


def test_a_node_given_a_run_id_never_follows_another():
    run = RunFollower(5)
    assert run.admit(5, 0.0, "samples") == (Follow.SAME, None)
    follow, note = run.admit(6, 10.0, "samples")
    assert follow is Follow.FOREIGN and "(its run_id)" in note.text


# -- no ROS -------------------------------------------------------------------------------

def test_the_rules_are_plain_python_without_rclpy():
    code = ("import sys\n"
            "import heli_common.sequence, heli_common.plugins, heli_control.schedule\n"
            "import heli_control.safety, heli_control.interface, heli_control.laws\n"
            "import heli_control.loop, heli_common.runs, heli_common.notes\n"
            "import heli_estimator.estimation, heli_estimator.interface\n"
            "import heli_estimator.loop, heli_plant.clocking\n"
            "assert 'rclpy' not in sys.modules, 'rclpy imported'\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
