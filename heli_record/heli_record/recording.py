"""What the recorder records and how, without rclpy: the topics it records (the heli
set or those named), which of the graph's topics to add as they appear, the bag it
writes (an existing one replaced only with overwrite), the take loop that writes what
a reader holds with its receive stamps (reception times from the middleware on the
wall clock; on sim time the stamp a message opens with, else the newest /clock), the
take period checked against the readers' depth, the QoS profiles each topic's
publishers offer (into the bag's offered_qos_profiles), and the counts that `heli up`
asks for.
heli_record.recorder wires this to ROS.
"""

from __future__ import annotations

import importlib
import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from heli_bag import bagio
from heli_common import topics
from heli_common.jsonout import plain

PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"
#: The graph's topics with their types; subscribed at start, before anyone publishes.
#: The measurement comes last: the simulator starts when it has matched the readers of
#: the measurement, and discovery announces a node's readers in order, so by then it
#: has matched the recorder's others too.
KNOWN_TOPICS = {
    topics.STATE_TRUE: "heli_msgs/msg/State",
    topics.STATE_ESTIMATE: "heli_msgs/msg/State",
    topics.REFERENCE: "heli_msgs/msg/Reference",
    topics.VOLTAGES: "heli_msgs/msg/Voltages",
    topics.CONTROLLER_STATUS: "heli_msgs/msg/ControllerStatus",
    topics.ESTIMATOR_STATUS: "heli_msgs/msg/EstimatorStatus",
    topics.PARAMETER_EVENTS: PARAMETER_EVENT,
    topics.MEASUREMENT: "heli_msgs/msg/Measurement",
    topics.LOOP_DELAY: "heli_msgs/msg/LoopDelay",
}
#: Topics whose publishers keep the last message for late readers.
LATCHED = {topics.CONTROLLER_STATUS, topics.ESTIMATOR_STATUS, topics.LOOP_DELAY}
#: The bag's custom_data key holding the plant's last loop-delay figures (JSON).
LOOP_DELAY_KEY = "heli.loop_delay"
#: Recorded by default besides the known ones: anything under this prefix, and these.
DEFAULT_PREFIX = "/heli/"
DEFAULT_EXTRA = (topics.JOY,)
STORAGES = tuple(bagio.STORAGES)
#: Types a message may open with whose stamp is its receive time on sim time.
STAMP_TYPES = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")
#: How far ahead of the newest clock (ns) a message may be stamped on sim time and keep
#: its stamp: a scripted reference is sent up to its lead (1 s) ahead of the time it is
#: for. A stamp beyond (a node on the wall clock: decades ahead) is the clock's.
SIM_STAMP_HORIZON_NS = 10_000_000_000
#: Messages taken from one topic between two readings of the clock.
RESTAMP_EVERY = 16
#: The highest rate a recorded topic runs at (the rig's loop at 1 kHz), Hz, and how
#: many take periods a reader's history must hold at it: a take can come that many
#: periods late on a busy machine before a message would be overwritten.
HIGHEST_RATE_HZ = 1000.0
TAKE_MARGIN = 10.0


class RecordError(ValueError):
    """A recording that cannot start; the message names the parameter and the value."""


def default_output() -> str:
    return datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def offered_profile(profile):
    """A publisher's QoS (an rclpy QoSProfile, as get_publishers_info_by_topic gives it)
    as the bag records it (heli_bag.bagio.qos). DDS discovery carries no history or
    depth: those read unknown and 0, as in rosbag2's own bags."""
    return bagio.qos(profile.history.name, profile.depth, profile.reliability.name,
                     profile.durability.name, deadline_ns=profile.deadline.nanoseconds,
                     lifespan_ns=profile.lifespan.nanoseconds,
                     liveliness=profile.liveliness.name,
                     liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
                     avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Name'."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


@dataclass(frozen=True)
class TopicSelection:
    """The topics named (absolute names), or None: the default set."""

    named: tuple[str, ...] | None = None

    @classmethod
    def from_parameter(cls, names: Iterable[str]) -> TopicSelection:
        """From the `topics` parameter: empty entries dropped, names made absolute."""
        named = tuple(t if t.startswith("/") else "/" + t for t in names if t)
        return cls(named or None)

    def wanted(self, topic: str) -> bool:
        if self.named is not None:
            return topic in self.named
        return topic in KNOWN_TOPICS or topic.startswith(DEFAULT_PREFIX) or topic in DEFAULT_EXTRA

    def __str__(self) -> str:
        return "the heli topics" if self.named is None else str(list(self.named))


def check_take_period(take_period: float, depth: int) -> None:
    """RecordError unless a reader of this history depth holds TAKE_MARGIN take periods
    at HIGHEST_RATE_HZ (depth >= rate x take_period x margin), naming both."""
    needed = HIGHEST_RATE_HZ * take_period * TAKE_MARGIN
    if needed > depth:
        raise RecordError(
            f"take_period={take_period:g} s is too long for readers of depth {depth}: "
            f"{HIGHEST_RATE_HZ:g} Hz x {take_period:g} s x {TAKE_MARGIN:g} (margin) = "
            f"{needed:g} messages; take_period must be at most "
            f"{depth / (HIGHEST_RATE_HZ * TAKE_MARGIN):g} s")


def opening_stamp_ns(raw: bytes) -> int:
    """The stamp (ns) a CDR message opens with: its std_msgs/Header's, or the
    builtin_interfaces/Time it begins with; after the 4-byte encapsulation header,
    whose second byte says the byte order."""
    sec, nanosec = struct.unpack_from("<iI" if raw[1] & 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


def received_ns(info: dict) -> int | None:
    """The reception time (ns, the system clock) rmw reports in a take's message info;
    None when it reports none."""
    return info.get("received_timestamp") or None


def unmatched(matched: dict[str, int], publishers: Callable[[str], int]) -> list[str]:
    """The recorded topics whose publishers (publishers(topic), as the graph shows them)
    the recorder has not all matched yet, from {topic: publishers matched}: until none
    is left, what they publish may miss the bag."""
    return [topic for topic, n in matched.items() if n < publishers(topic)]


class Recording:
    """One bag being written: a connection and a count per recorded topic, and the
    topics skipped with the reason."""

    def __init__(self, output: Path, storage: str, selection: TopicSelection,
                 overwrite: bool = False):
        """Creates the bag at output (replacing a bag there only with overwrite);
        RecordError naming the parameter when it cannot."""
        if storage not in STORAGES:
            raise RecordError(f"storage={storage!r} must be one of {list(STORAGES)}")
        self.output = Path(output)
        self.storage = storage
        self.selection = selection
        if self.output.exists():
            if not overwrite:
                raise RecordError(f"output={str(self.output)!r} exists; choose another path "
                                  "or set overwrite:=true")
            try:
                bagio.remove_bag(self.output)
            except bagio.BagError as err:
                raise RecordError(f"output={err}") from None
        try:
            self.typestore = bagio.project_typestore()
            self.writer = bagio.BagWriter(self.output, storage, background_sync=True)
            self.writer.open()
        except Exception as err:  # BagError, OSError, rosbags' WriterError and friends
            raise RecordError(f"cannot create the bag at {str(self.output)!r}: {err}") from None
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        #: Topics whose messages are written only when keep(CDR bytes) says so.
        self.keep: dict[str, Callable[[bytes], bool]] = {}
        #: Topics whose type opens with a stamp (STAMP_TYPES).
        self.stamped: set[str] = set()
        self.skipped: dict[str, str] = {}
        self.closed = False

    def initial_topics(self) -> list[tuple[str, str, bool]]:
        """(topic, type, latched) of the known topics to subscribe at start."""
        return [(topic, msgtype, topic in LATCHED) for topic, msgtype in KNOWN_TOPICS.items()
                if self.selection.wanted(topic)]

    def new_topics(self, graph: Iterable[tuple[str, list[str]]],
                   has_publishers: Callable[[str], bool]) -> list[tuple[str, str]]:
        """(topic, type) of the graph's wanted topics not yet recorded nor skipped that
        have a publisher (whose QoS then decides the reader's); a topic with several
        types is skipped."""
        found = []
        for topic, types in graph:
            if topic in self.connections or topic in self.skipped \
                    or not self.selection.wanted(topic):
                continue
            if len(types) != 1:
                self.skip(topic, f"has {len(types)} types {types}; recording none")
                continue
            if has_publishers(topic):
                found.append((topic, types[0]))
        return found

    def skip(self, topic: str, why: str) -> None:
        """Never record topic, for this reason."""
        self.skipped[topic] = why

    def add(self, topic: str, msgtype: str):
        """The message class for topic's reader, its definition registered and its
        connection added; None when it cannot be recorded (the reason in skipped)."""
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.skip(topic, f"type {msgtype} is not importable here")
            return None
        return cls if self.connect(topic, msgtype) else None

    def connect(self, topic: str, msgtype: str) -> bool:
        """Register msgtype's definition and add topic's connection; False when it cannot
        be recorded (the reason in skipped). What add() does but the reader's class."""
        if msgtype not in self.typestore.fielddefs:
            package = msgtype.split("/")[0]
            try:
                bagio.register_msg_files(self.typestore, bagio.msg_files(package), package)
            except Exception as err:  # a definition rosbags cannot parse
                self.skip(topic, f"cannot read the definition of {msgtype}: {err}")
                return False
            if msgtype not in self.typestore.fielddefs:
                self.skip(topic, f"no .msg definition of {msgtype} found")
                return False
        self.connections[topic] = self.writer.add_connection(topic, msgtype,
                                                             typestore=self.typestore)
        self.counts[topic] = 0
        fields = self.typestore.fielddefs[msgtype][1]
        if fields and fields[0][1][1] in STAMP_TYPES:
            self.stamped.add(topic)
        if msgtype == PARAMETER_EVENT:
            self.keep[topic] = self.is_a_change
        if topic == topics.LOOP_DELAY and msgtype == "heli_msgs/msg/LoopDelay":
            self.keep[topic] = self.note_loop_delay
        return True

    def note_loop_delay(self, raw) -> bool:
        """Keep a LoopDelay's figures in the bag's metadata (LOOP_DELAY_KEY: the last
        one's), and the message."""
        m = self.typestore.deserialize_cdr(bytes(raw), "heli_msgs/msg/LoopDelay")
        figures = {"run_id": int(m.run_id), "samples": int(m.samples),
                   "answered": int(m.answered), "deadline_met": float(m.deadline_met),
                   **{f"{q}_s": float(getattr(m, q)) for q in ("p50", "p99", "max")}}
        self.writer.set_custom_data(LOOP_DELAY_KEY, json.dumps(plain(figures)))
        return True

    def is_a_change(self, raw) -> bool:
        """Whether a ParameterEvent changes or deletes a parameter. A node's declarations
        at its start (new parameters only) are left out: whether a recorder sees them
        depends on discovery timing (so would the bag), and they only say the values the
        node started with, which its params file says."""
        event = self.typestore.deserialize_cdr(bytes(raw), PARAMETER_EVENT)
        return bool(len(event.changed_parameters) or len(event.deleted_parameters))

    def offer(self, topic: str, profiles: Iterable) -> None:
        """The QoS profiles (rclpy QoSProfile, one per publisher) topic's publishers
        offer, for its offered_qos_profiles in the bag, as rosbag2 records them; a topic
        not recorded, or with no publisher at the moment, keeps what it had."""
        conn = self.connections.get(topic)
        profiles = [offered_profile(p) for p in profiles]
        if conn is not None and profiles:
            self.writer.offer_qos(conn, profiles)

    def write_all(self, topic: str, take: Callable[[], tuple | None],
                  now: Callable[[], int], horizon: int = SIM_STAMP_HORIZON_NS) -> int:
        """Write every message take() returns ((CDR bytes, info), None when empty),
        stamped on sim time; returns how many. A message's stamp is the one it opens
        with: the sim time it was sent at (in lockstep nothing is received before its
        sample, and the clock waits for every answer), or, for one sent ahead, the time
        it is for (a scripted reference's lead). A stamp more than `horizon` ns past
        now() (the newest clock, ns), and a message with no stamp, get now(). Which
        messages a take finds, and when, cannot change the stamps. A take can go on
        while messages keep coming (a fast lockstep loop, a recorder slowed by load):
        now() is read again every RESTAMP_EVERY messages and for a stamp past it."""
        conn, write = self.connections[topic], self.writer.write
        keep = self.keep.get(topic)
        stamped = topic in self.stamped
        taken = 0
        stamp = now()
        try:
            while (got := take()) is not None:
                raw = got[0]
                if keep is not None and not keep(raw):
                    continue
                opening = opening_stamp_ns(raw) if stamped else -1
                if opening > stamp + horizon:
                    stamp = now()
                write(conn, opening if 0 <= opening <= stamp + horizon else stamp, raw)
                taken += 1
                if not taken % RESTAMP_EVERY:
                    stamp = now()
        finally:
            self.counts[topic] += taken
        return taken

    def write_all_received(self, topic: str, take: Callable[[], tuple | None],
                           now: Callable[[], int]) -> int:
        """As write_all, each message stamped with its reception time from its message
        info (received_ns), not the time of the take; now() where rmw gives none."""
        conn, write = self.connections[topic], self.writer.write
        keep = self.keep.get(topic)
        taken = 0
        try:
            while (got := take()) is not None:
                if keep is not None and not keep(got[0]):
                    continue
                write(conn, received_ns(got[1]) or now(), got[0])
                taken += 1
        finally:
            self.counts[topic] += taken
        return taken

    def status(self, matched: dict[str, int]) -> list[tuple[str, int, int]]:
        """(topic, publishers its reader has matched, messages taken) per recorded
        topic, from {topic: publishers matched}: heli_msgs/srv/RecorderStatus."""
        return [(topic, matched.get(topic, 0), n) for topic, n in self.counts.items()]

    def checkpoint(self) -> None:
        if not self.closed:
            self.writer.checkpoint()

    def close(self) -> None:
        self.closed = True
        self.writer.close()

    def summary(self, drained: int) -> str:
        """'N messages (topic n, ...; drained taken at close)'."""
        total = sum(self.counts.values())
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()) if n)
        return f"{total} messages ({per_topic or 'none'}; {drained} taken at close)"
