"""The estimator's side of the loop, without ROS: which measurements, and their estimates.

The node hands each measurement to EstimatorLoop.measurement, publishes the Reply and logs
the notes.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np

from heli_common.notes import Note
from heli_common.runs import Follow, RunFollower
from heli_common.sequence import RESYNC_NOTE, Arrival, SeqRule, resync_message
from heli_common.topics import CONTROLLER_STATUS
from heli_estimator.estimation import Estimation
from heli_estimator.interface import SafeEstimator

#: Note kinds of EstimatorLoop: the estimator's reset raised (at once); no observer gain
#: yet (say it once); a measurement not all finite, predicted through (throttle it); no
#: estimate: the first of a spell (at once), the ones after it (throttle them).
RESET_FAILED = "reset failed"
NO_GAIN = "no gain yet"
SKIPPED = "skipped"
FAILED = "no estimate"
STILL_FAILING = "still no estimate"


class Reply(enum.Enum):
    """What the node sends for a measurement."""

    NONE = "none"  # nothing
    REPEAT = "repeat"  # the last estimate again (a lockstep repeat)
    ESTIMATE = "estimate"  # `output` estimates it (None: no estimate, sent as NaN)


class EstimatorLoop:
    """One estimator's per-measurement rules.

    estimation: the built-in one (None: a user's), which has no gain while it waits for the
    controller's poles; `output`: the last estimate (None: none)."""

    def __init__(self, guard: SafeEstimator, run: RunFollower,
                 estimation: Estimation | None, label: str = ""):
        self.guard = guard
        self.run = run
        self.estimation = estimation
        self.label = label
        self.seq = SeqRule()
        self.output: np.ndarray | None = None
        #: Measurements that came while no observer gain was in force.
        self.waiting = 0

    @property
    def skipped(self) -> int:
        """Measurements whose angles or voltages were not all finite (the built-in's)."""
        return self.estimation.skipped if self.estimation is not None else 0

    def measurement(self, run_id: int, seq: int, y: Sequence[float], v_f: float, v_b: float,
                    now: float) -> tuple[Reply, list[Note]]:
        """Estimate measurement seq (ESTIMATE), answer with the last estimate (REPEAT), or not
        (NONE)."""
        notes: list[Note] = []
        follow, note = self.run.admit(run_id, now, "measurements")
        if note is not None:
            notes.append(note)
        if follow is Follow.FOREIGN:
            return Reply.NONE, notes
        if follow is Follow.NEW_RUN and self.run.starts_over:
            self.seq.last = None
            self.guard.reset()
        arrival = self.seq.arrival(seq)
        if arrival is Arrival.REPEAT:
            return Reply.REPEAT, notes
        if arrival is Arrival.STALE:
            return Reply.NONE, notes
        if arrival.starts_over:  # a restarted simulator, or a jump of the count
            if arrival is Arrival.RESYNC:
                notes.append(Note(RESYNC_NOTE, resync_message(self.seq, seq)))
            if not self.guard.reset():
                notes.append(Note(RESET_FAILED, f"{self.label}: {self.guard.error}"))
        if self.estimation is not None and self.estimation.observer is None:
            self.waiting += 1
            notes.append(Note(NO_GAIN, (
                f"measurement {seq} not estimated: no observer gain yet (waiting for "
                f"{CONTROLLER_STATUS}; or set controller_poles or poles)")))
            return Reply.NONE, notes
        skipped = self.skipped
        failing, failures = self.guard.failing, self.guard.failures
        self.output = self.guard.step(seq, y, v_f, v_b)
        if self.skipped != skipped:
            notes.append(Note(SKIPPED, (
                f"measurement {seq} skipped: pitch={y[0]}, elevation={y[1]}, travel={y[2]}, "
                f"v_f={v_f}, v_b={v_b} not all finite; the estimate is the model's "
                f"prediction ({self.skipped} skipped so far)")))
        if self.guard.failures != failures:
            notes.append(Note(STILL_FAILING if failing else FAILED, (
                f"measurement {seq}: no estimate, {self.guard.error}; published as NaN "
                f"(the controller answers 0 V), {self.guard.failures} so far")))
        self.seq.answered(seq)
        return Reply.ESTIMATE, notes
