"""The controller's references in time: each holds from its stamp on (docs/time.md).

r(t_k) is the reference with the newest stamp <= t_k; of two with the same stamp the
one received later wins; before the first, all zero. References older than the one in
force can never apply again (t_k only grows until a restart) and are dropped, so the
schedule holds only what is in force and what lies ahead. Plain Python, no ROS.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

from heli_common.notes import Note
from heli_common.runs import run_text

#: The reference vector's fields, in the order the laws take them.
REFERENCE_FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")
#: r before any reference holds.
ZERO_REFERENCE = (0.0, 0.0, 0.0, 0.0)

Reference = tuple[float, float, float, float]

#: Note kinds of ReferenceSchedule.offer: a reference for another run; one not finite
#: (either may come with every reference: throttle them).
FOREIGN_REFERENCE = "foreign reference"
BAD_REFERENCE = "bad reference"


class ReferenceSchedule:
    """References sorted by the stamp from which each holds."""

    def __init__(self) -> None:
        self._stamps: list[int] = []
        self._refs: list[Reference] = []
        self._index = -1  # the reference in force at the last lookup; -1: none yet
        #: References added since the start.
        self.received = 0
        #: The newest stamp added (ns); None: none yet.
        self.newest_ns: int | None = None
        #: References refused: for another run; not finite.
        self.foreign = 0
        self.not_finite = 0

    def __len__(self) -> int:
        return len(self._refs)

    def add(self, stamp_ns: int, r: Sequence[float]) -> None:
        """Add reference r (pitch, elevation_rate, travel_rate, elevation) from stamp_ns on."""
        i = bisect.bisect_right(self._stamps, stamp_ns)  # same stamp: after, so it wins
        self._stamps.insert(i, stamp_ns)
        self._refs.insert(i, tuple(r))
        if i <= self._index:
            self._index += 1
        self.received += 1
        if self.newest_ns is None or stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns

    def offer(self, stamp_ns: int, r: Sequence[float], run_id: int = 0,
              answers: int | None = None) -> Note | None:
        """Add a reference unless refused; return the refusal's note, or None when taken.

        FOREIGN_REFERENCE: for run run_id (0: any run) while the controller answers another
        (`answers` None: any). BAD_REFERENCE: not all finite (the one in force stays)."""
        if run_id and answers is not None and run_id != answers:
            self.foreign += 1
            return Note(FOREIGN_REFERENCE, (
                f"dropped a reference for run {run_text(run_id)}: this controller answers "
                f"run {run_text(answers)} ({self.foreign} so far); another graph on this "
                "ROS domain?"))
        if not all(map(math.isfinite, r)):
            self.not_finite += 1
            return Note(BAD_REFERENCE, "dropped a reference with " + ", ".join(
                f"{name}={v}" for name, v in zip(REFERENCE_FIELDS, r))
                + ": not finite; the one in force stays")
        self.add(stamp_ns, r)
        return None

    def covers(self, t_ns: int) -> bool:
        """Whether r(t_ns) is settled: a reference stamped at or after t_ns has come.

        For a stream sent in stamp order (a scripted reference), none stamped <= t_ns can
        come after it."""
        return self.newest_ns is not None and self.newest_ns >= t_ns

    def at(self, t_ns: int) -> Reference:
        """Return r(t_ns); t_ns must not precede the last lookup's (after a restart(), any)."""
        stamps = self._stamps
        i = self._index
        while i + 1 < len(stamps) and stamps[i + 1] <= t_ns:
            i += 1
        if i > 0:  # older than the one in force: never again
            del stamps[:i]
            del self._refs[:i]
            i = 0
        self._index = i
        return self._refs[i] if i >= 0 else ZERO_REFERENCE

    @property
    def in_force_ns(self) -> int | None:
        """The stamp (ns) of the reference in force at the last lookup; None: none."""
        return self._stamps[self._index] if self._index >= 0 else None

    def restart(self) -> None:
        """Look the references up afresh from the first kept (a restarted simulator)."""
        self._index = -1
