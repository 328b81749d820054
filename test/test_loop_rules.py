"""The controller's and the estimator's per-message rules as plain classes, without ROS
(heli_control.loop, heli_estimator.loop): which samples they answer (their run, their
seq), with what, and what they say of it; the nodes only publish and log."""

from __future__ import annotations

import math

from heli_common import runs
from heli_common.runs import RunFollower
from heli_common.sequence import RESYNC_NOTE
from heli_control import safety
from heli_control.design import ControllerConfig, design_controller
from heli_control.laws import Law, gains_for
from heli_control.loop import WAITING, ControlLoop, Reply
from heli_control.safety import ReferenceAge, SafeLaw, StateBounds
from heli_estimator import loop as estimator_loop
from heli_estimator.interface import SafeEstimator
from heli_estimator.loop import EstimatorLoop
from heli_plant.model import load_rig

RIG = load_rig()
MS = 1_000_000
LEVEL = (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)


def controller(**kwargs) -> ControlLoop:
    law = Law(gains_for(design_controller(RIG, ControllerConfig.from_mapping({"mode": "pd"}))))
    guard = SafeLaw(law, RIG.params.v_max, law_saturates=True, bounds=StateBounds.of_rig(RIG))
    return ControlLoop(guard, RunFollower(7), ReferenceAge(0), **kwargs)


def kinds(notes) -> list[str]:
    return [n.kind for n in notes]


def test_the_controller_answers_its_runs_samples_once_and_repeats_the_answer():
    loop = controller()
    reply, notes = loop.sample(7, 0, 0, LEVEL, 0.0)
    assert reply is Reply.ANSWER and notes == [] and all(map(math.isfinite, loop.output))
    assert loop.sample(7, 0, 0, LEVEL, 0.0) == (Reply.REPEAT, [])  # a lockstep repeat
    reply, notes = loop.sample(8, 1, 2 * MS, LEVEL, 0.0)
    assert reply is Reply.NONE and kinds(notes) == [runs.FOREIGN_RUN]
    assert loop.samples == 1


def test_a_jump_of_the_count_is_told_and_starts_the_law_over():
    loop = controller()
    for k in range(5):
        loop.sample(7, k, 2 * k * MS, LEVEL, 0.0)
    assert loop.sample(7, 2**63, 10 * MS, LEVEL, 0.0) == (Reply.ANSWER, [])  # a wild one
    reply, notes = loop.sample(7, 5, 10 * MS, LEVEL, 0.0)  # the count again: resync
    assert reply is Reply.ANSWER and kinds(notes) == [RESYNC_NOTE]
    assert loop.seq.resyncs == 1 and loop.seq.last == 5


def test_waiting_for_a_reference_leaves_the_sample_unanswered_and_says_why():
    loop = controller(wait_for_reference=True)
    reply, notes = loop.sample(7, 0, 0, LEVEL, 0.0)
    assert reply is Reply.NONE and kinds(notes) == [WAITING]
    assert notes[0].text == ("sample 0: waiting for a reference stamped at or after 0 s "
                             "(wait_for_reference)")
    assert loop.reference(0, (0.0, 0.0, 0.0, 0.0), 7) == []
    assert loop.sample(7, 0, 0, LEVEL, 0.0)[0] is Reply.ANSWER


def test_on_estimates_a_measurement_far_ahead_gets_the_safe_output_and_is_told():
    loop = controller(watch_ns=10 * MS)
    assert loop.measurement(7, 0, 0, 0.0) == (Reply.NONE, [])
    assert loop.sample(7, 0, 0, LEVEL, 0.0)[0] is Reply.ANSWER
    reply, notes = loop.measurement(7, 6, 12 * MS, 0.0)
    assert reply is Reply.SAFE and kinds(notes) == [safety.ESTIMATES_STALE]
    reply, notes = loop.sample(7, 6, 12 * MS, LEVEL, 0.0)
    assert reply is Reply.ANSWER and kinds(notes) == [safety.ESTIMATES_BACK]


class Zeros:
    """A user's estimator: all zero, or raising."""

    def __init__(self):
        self.fail = False

    def step(self, seq, y, v_f, v_b):
        if self.fail:
            raise RuntimeError("broken")
        return [0.0] * 6

    def reset(self):
        pass


def test_the_estimator_estimates_its_runs_measurements_and_tells_failures_once_then_repeats():
    user = Zeros()
    loop = EstimatorLoop(SafeEstimator(user), RunFollower(), None, "mine")
    reply, notes = loop.measurement(7, 0, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    assert reply is estimator_loop.Reply.ESTIMATE and kinds(notes) == [runs.NEW_RUN]
    assert list(loop.output) == [0.0] * 6
    assert loop.measurement(7, 0, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0) == (
        estimator_loop.Reply.REPEAT, [])
    assert kinds(loop.measurement(8, 1, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)[1]) == [
        runs.FOREIGN_RUN]
    user.fail = True
    said = [loop.measurement(7, k, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0) for k in (1, 2)]
    assert [r for r, _ in said] == [estimator_loop.Reply.ESTIMATE] * 2 and loop.output is None
    assert [kinds(n) for _, n in said] == [[estimator_loop.FAILED],
                                           [estimator_loop.STILL_FAILING]]
    assert said[0][1][0].text.startswith("measurement 1: no estimate, step raised "
                                         "RuntimeError: broken; published as NaN")
