"""The controller's side of the loop, without ROS.

Which samples it answers (run, seq), the reference each gets (schedule, age), the law's
answer through the safe law, and with state_source=estimate the watch that answers with the
safe output while estimates fall behind. The node hands each message to one method,
publishes the Reply and logs the notes.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

from heli_common.notes import Note
from heli_common.runs import Follow, RunFollower
from heli_common.sequence import RESYNC_NOTE, Arrival, SeqRule, resync_message
from heli_control.safety import SAFE_OUTPUT, EstimateWatch, ReferenceAge, SafeLaw
from heli_control.schedule import ReferenceSchedule

#: Note kinds of ControlLoop: the law's reset raised (at once); a sample not answered
#: until its reference has come (wait_for_reference; one a sample: throttle it).
RESET_FAILED = "reset failed"
WAITING = "waiting for reference"


class Reply(enum.Enum):
    """What the node sends for a message."""

    NONE = "none"  # nothing
    REPEAT = "repeat"  # the last answer again (a lockstep repeat)
    ANSWER = "answer"  # `output` answers the sample
    SAFE = "safe"  # SAFE_OUTPUT answers the measurement (estimates behind)


class ControlLoop:
    """One controller's per-message rules; watch_ns None: state_source=measurement, no watch."""

    def __init__(self, guard: SafeLaw, run: RunFollower, reference_age: ReferenceAge, *,
                 wait_for_reference: bool = False, watch_ns: int | None = None,
                 label: str = ""):
        self.guard = guard
        self.run = run
        self.reference_age = reference_age
        self.wait_for_reference = wait_for_reference
        self.label = label
        self.references = ReferenceSchedule()
        self.seq = SeqRule()
        self.watch = EstimateWatch(watch_ns) if watch_ns is not None else None
        self.output = SAFE_OUTPUT
        self.samples = 0
        self.saturated_samples = 0

    def reference(self, stamp_ns: int, r: Sequence[float], run_id: int) -> list[Note]:
        """A reference of run run_id (0: any) holding from stamp_ns: taken, or refused."""
        note = self.references.offer(stamp_ns, r, run_id, self.run.run)
        return [note] if note is not None else []

    def sample(self, run_id: int, seq: int, t_ns: int, x: Sequence[float], now: float
               ) -> tuple[Reply, list[Note]]:
        """Answer sample seq by the law (ANSWER), by the last answer (REPEAT), or not (NONE)."""
        notes: list[Note] = []
        if not self._of_run(run_id, now, notes):
            return Reply.NONE, notes
        arrival = self.seq.arrival(seq)
        if arrival is Arrival.REPEAT:
            return Reply.REPEAT, notes
        if arrival is Arrival.STALE:
            return Reply.NONE, notes
        if arrival.starts_over:
            if arrival is Arrival.RESYNC:
                notes.append(Note(RESYNC_NOTE, resync_message(self.seq, seq)))
            self.restart(notes)
        if self.watch is not None:
            note = self.watch.estimate(seq, t_ns)
            if note is not None:
                notes.append(note)
        if self.wait_for_reference and not self.references.covers(t_ns):
            # Not answered: the simulator re-sends the sample, and it is new again then.
            notes.append(Note(WAITING, f"sample {seq}: waiting for a reference stamped at "
                                       f"or after {t_ns * 1e-9:g} s (wait_for_reference)"))
            return Reply.NONE, notes
        r = self.reference_age.check(self.references.at(t_ns), self.references.in_force_ns,
                                     t_ns, x)
        note = self.reference_age.note(seq)
        if note is not None:
            notes.append(note)
        self.output, note = self.guard.answer(seq, x, r, t_ns)
        if note is not None:
            notes.append(note)
        if self.guard.beyond:
            notes.extend(self.guard.reference_notes(seq))
        self.seq.answered(seq)
        self.samples += 1
        if self.guard.saturated:
            self.saturated_samples += 1
        return Reply.ANSWER, notes

    def measurement(self, run_id: int, seq: int, t_ns: int, now: float
                    ) -> tuple[Reply, list[Note]]:
        """Look at a measurement (state_source=estimate): SAFE if far ahead of the estimates,
        else NONE."""
        notes: list[Note] = []
        if not self._of_run(run_id, now, notes):
            return Reply.NONE, notes
        safe, note = self.watch.measurement(seq, t_ns, self.seq.last)
        if note is not None:
            notes.append(note)
        return (Reply.SAFE if safe else Reply.NONE), notes

    def restart(self, notes: list[Note]) -> None:
        """Start over for a restarted simulator: integrators to zero, references and hold afresh."""
        if not self.guard.reset():
            notes.append(Note(RESET_FAILED, f"law {self.label}: {self.guard.error}"))
        self.reference_age.held = None
        self.seq.last = None
        self.references.restart()

    def _of_run(self, run_id: int, now: float, notes: list[Note]) -> bool:
        """Whether a message of run run_id is taken; a new run after silence starts over."""
        follow, note = self.run.admit(run_id, now, "samples")
        if note is not None:
            notes.append(note)
        if follow is Follow.NEW_RUN and self.run.starts_over:
            self.restart(notes)
            if self.watch is not None:
                self.watch = EstimateWatch(self.watch.timeout_ns)
        return follow is not Follow.FOREIGN
