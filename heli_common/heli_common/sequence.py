"""The lockstep seq rule of every node that answers samples (docs/time.md), in one place.

A lockstep simulator re-sends measurement k when no answer came, and starts again from
seq 0 when it is restarted. So a node keeps the seq it answered last and sorts each
arrival:

    seq > last (or nothing answered yet)     NEW      answer it
    seq == last                              REPEAT   send the cached answer again, update nothing
    last - SEQ_WINDOW <= seq < last, != 0    STALE    ignore it
    seq == 0 < last                          RESTART  a restarted simulator: start over, answer it
    seq < last - SEQ_WINDOW                  RESYNC   a jump (one sample far ahead, a foreign
                                                      plant): start over from it, answer it

A stale sample can only be a few behind (the loop's queues hold 10): a seq further back
means the one answered last was not of this run's count (seq 2**63 from a bad writer),
and waiting for the count to pass it again would wedge the node for good.
Plain Python, no ROS.
"""

from __future__ import annotations

from enum import Enum

#: How far behind the seq answered last a sample may be and still count as stale.
SEQ_WINDOW = 500


class Arrival(Enum):
    """What a sample's seq means to the node that answers it."""

    NEW = "new"
    REPEAT = "repeat"
    STALE = "stale"
    RESTART = "restart"
    RESYNC = "resync"

    @property
    def starts_over(self) -> bool:
        """RESTART or RESYNC: the node starts over from this sample and answers it."""
        return self is Arrival.RESTART or self is Arrival.RESYNC


class SeqRule:
    """The seq answered last, and counts of repeats, stale samples, restarts and resyncs.

    `arrival(seq)` sorts a sample (module docstring); `answered(seq)` records the answer.
    They are apart because a node may not answer a new sample (no gain yet, stale
    estimates), and then its next arrival is still new. After a RESYNC, `jumped_from` is the
    seq answered before it.
    """

    __slots__ = ("last", "repeats", "stale", "restarts", "resyncs", "jumped_from")

    def __init__(self) -> None:
        #: The seq answered last; None: none since the start (or the restart).
        self.last: int | None = None
        self.repeats = 0
        self.stale = 0
        self.restarts = 0
        self.resyncs = 0
        self.jumped_from: int | None = None

    def arrival(self, seq: int) -> Arrival:
        last = self.last
        if last is None or seq > last:
            return Arrival.NEW
        if seq == last:
            self.repeats += 1
            return Arrival.REPEAT
        if seq == 0:
            self.restarts += 1
            self.last = None
            return Arrival.RESTART
        if last - seq <= SEQ_WINDOW:
            self.stale += 1
            return Arrival.STALE
        self.resyncs += 1
        self.jumped_from = last
        self.last = None
        return Arrival.RESYNC

    def answered(self, seq: int) -> None:
        self.last = seq


#: The note kind of a resync (resync_message): may come with every sample of a confused
#: count; throttle it.
RESYNC_NOTE = "seq resync"


def resync_message(rule: SeqRule, seq: int) -> str:
    """What a node says on a RESYNC to seq."""
    return (f"seq jumped back from {rule.jumped_from} to {seq}: starting over from seq "
            f"{seq} (the sample answered before was not of this run's count; "
            f"{rule.resyncs} resync(s) so far)")
