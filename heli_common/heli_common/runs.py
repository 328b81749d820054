"""One run, one identity (docs/safety.md): two graphs on one domain never answer each other.

- A plant stamps each measurement with its run id: the `run_id` parameter, else
  $HELI_RUN_ID, else a random one; never 0.
- A supervisor (heli_bringup.processes) gives every process it starts one id in
  $HELI_RUN_ID, so all nodes agree before any sample flows.
- A node that answers samples follows one run (RunFollower): the one it was given, else the
  first it hears; samples of another run are only counted and told.
- A plant takes a voltage only with its own run id and only from the first controller of its
  run (heli_plant.safety).
- One controller per run (heli_control.safety.OneController); a controller started by hand
  answers only as the only publisher of the voltages on the domain (hand_started_refusal).

Plain Python, no ROS.
"""

from __future__ import annotations

import enum
import os
import secrets
from collections.abc import Sequence

from heli_common.notes import Note

#: The environment variable a supervisor sets to the run id of what it starts.
RUN_ENV = "HELI_RUN_ID"
#: Largest run id (the messages' uint32).
RUN_ID_MAX = 2**32 - 1
#: Note kinds of RunFollower.admit: another run's sample refused (comes with every such
#: sample: throttle it); a run followed, the first or a new one (once a run).
FOREIGN_RUN = "foreign run"
NEW_RUN = "new run"
#: A followed run silent this long (s, wall clock) is over: the next run heard is
#: followed (a plant restarted by hand, with an id of its own).
RUN_SILENCE = 1.0


def new_run_id() -> int:
    """A random run id, 1 .. RUN_ID_MAX."""
    return 1 + secrets.randbelow(RUN_ID_MAX)


def run_id_from_environment(environ=os.environ) -> int:
    """$HELI_RUN_ID as a run id, 0 when unset or not one."""
    try:
        value = int(environ.get(RUN_ENV, "0"))
    except ValueError:
        return 0
    return value if 0 < value <= RUN_ID_MAX else 0


_supervised: int | None = None


def supervisor_run_id() -> int:
    """Return the run id for the processes a supervisor starts: $HELI_RUN_ID, else one per
    process."""
    global _supervised
    if _supervised is None:
        _supervised = run_id_from_environment() or new_run_id()
    return _supervised


def run_text(run_id: int | None) -> str:
    """A run id as logs show it: 8 hex digits."""
    return "none" if run_id is None else f"{run_id:08x}"


#: What `run_id` means to each kind of node.
RUN_ID_ROLES = {
    "plant": "Run id stamped on every sample; voltages of another run are dropped; 0: a "
             "random one",
    "answers": "Run id of the samples this node answers (and of what it sends); 0: follow "
               "the first run heard",
    "reference": "Run id of the controller's samples these references are for; 0: any run",
}


def declare_run_id(node, role: str) -> int:
    """Declare the read-only `run_id` parameter (default $HELI_RUN_ID, role in RUN_ID_ROLES)."""
    from heli_common.parameters import descriptor

    node.declare_parameter("run_id", run_id_from_environment(), descriptor(
        f"{RUN_ID_ROLES[role]} (default $HELI_RUN_ID, which heli up sets for all nodes of "
        "a run; docs/safety.md)", 0, RUN_ID_MAX, integer=True, read_only=True))
    return int(node.get_parameter("run_id").value)


class Follow(enum.Enum):
    """What a sample's run id means to the node that answers it."""

    SAME = "same"  # the run followed
    NEW_RUN = "new run"  # the first run heard, or one after the followed went silent
    FOREIGN = "foreign"  # another run: not answered


class RunFollower:
    """The run a node answers: the one given, else the first heard.

    Another run is followed once the one followed has been silent for `silence` s (a plant
    restarted with a new id). Samples of other runs are counted in `foreign`."""

    __slots__ = ("run", "fixed", "silence", "foreign", "foreign_run", "previous", "_heard")

    def __init__(self, run_id: int = 0, silence: float = RUN_SILENCE):
        self.fixed = run_id != 0
        #: The run followed; None until the first sample (when not fixed).
        self.run: int | None = run_id if self.fixed else None
        self.silence = float(silence)
        self.foreign = 0
        self.foreign_run: int | None = None  # the other run heard last
        self.previous: int | None = None  # the run followed before a NEW_RUN
        self._heard = float("-inf")

    def follow(self, run_id: int, now: float) -> Follow:
        """Sort a sample of run run_id that arrived at now (monotonic s)."""
        if run_id == self.run:
            self._heard = now
            return Follow.SAME
        if not self.fixed and (self.run is None or now - self._heard > self.silence):
            self.previous, self.run, self._heard = self.run, run_id, now
            return Follow.NEW_RUN
        self.foreign += 1
        self.foreign_run = run_id
        return Follow.FOREIGN

    def admit(self, run_id: int, now: float, what: str) -> tuple[Follow, Note | None]:
        """Follow run_id, with a FOREIGN_RUN or NEW_RUN note when there is something to say.

        A foreign run's `what` is not answered; after a NEW_RUN the node starts over when
        `starts_over`."""
        follow = self.follow(run_id, now)
        if follow is Follow.SAME:
            return follow, None
        if follow is Follow.FOREIGN:
            return follow, Note(FOREIGN_RUN, self.foreign_message(what))
        return follow, Note(NEW_RUN, self.new_run_message())

    @property
    def starts_over(self) -> bool:
        """Whether the run followed replaced another: integrators and seq count are to be
        dropped."""
        return self.previous is not None

    def foreign_message(self, what: str) -> str:
        """What a node says of the samples of another run it did not answer."""
        return (f"ignored {self.foreign} {what} of run {run_text(self.foreign_run)}: this node "
                f"answers run {run_text(self.run)}"
                + (" (its run_id)" if self.fixed else " (the first heard)")
                + "; another graph on this ROS domain? Give each graph a ROS_DOMAIN_ID of "
                  "its own")

    def new_run_message(self) -> str:
        if self.previous is None:
            return f"following run {run_text(self.run)}"
        return (f"run {run_text(self.previous)} silent for more than {self.silence:g} s: "
                f"following run {run_text(self.run)} (a restarted plant), starting over")


def hand_started_refusal(node: str, publishers: Sequence[str], run_id: int,
                         voltages: str = "/heli/voltages") -> str | None:
    """Return why a hand-started controller must not answer run run_id, or None if it may.

    publishers: the fully qualified names of every publisher of the voltages, node among
    them (a second of its name counts as another). None: it is the only one."""
    others = sorted({p for p in publishers if p != node})
    if list(publishers).count(node) > 1:
        others.append(f"another node named {node}")
    if not others:
        return None
    names = ", ".join(others)
    who = (f"another controller, {names}, publishes" if len(others) == 1
           else f"other controllers, {names}, publish")
    return (f"{who} {voltages} on this ROS domain: {node}, started without a run id, "
            f"refuses to answer run {run_text(run_id)} (a controller started by hand "
            "answers a run only as the only controller on the domain, or the run its "
            f"run_id names; one controller per run). Stop {names}, or, if that answers "
            f"another run, start this one with -p run_id:={run_id}")


def alone_message(node: str, run_id: int) -> str:
    """What a controller started by hand says once it answers run run_id."""
    return (f"{node}, started without a run id, answers run {run_text(run_id)}: the only "
            "controller on this ROS domain")
