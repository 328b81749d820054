"""Recorder node (`ros2 run heli_record record`): writes the heli topics to a rosbag2
bag, MCAP by default or SQLite3, with rosbags; what it records and how is
heli_record.recording, this is the ROS wiring.

Messages are taken raw (the serialized CDR bytes, stored as they came, no decode) in
batches every take_period, and stamped with their receive time: on the wall clock the
reception time the middleware reports with each message (not the time of the take); on
sim time (lockstep, use_sim_time) the stamp the message opens with (its header's: the
sim time it was sent at, or for a reference sent ahead the time it is for), which keeps
lockstep bags deterministic; the newest /clock, read right before each take, for a
message with no stamp or one stamped beyond recording.SIM_STAMP_HORIZON_NS ahead. The
bag carries its type definitions: heli_msgs from their installed .msg files, the rest
from rosbags' Jazzy store. Topics: the heli topics, any other /heli/* topic as it
appears, /joy and /parameter_events; or those named in `topics`. Each topic's
offered_qos_profiles are its publishers' QoS as the graph shows them (looked up at every
discovery), so that rosbag2's player offers them again. Every `checkpoint_period` s the
bag is made durable (heli_bag.bagio), so a kill loses at most that much; Ctrl-C or
SIGTERM closes it cleanly.
"""

from __future__ import annotations

import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from heli_common import interfaces
from heli_common.parameters import descriptor
from heli_common.runtime import NodeExit, StopFlag, TakenReaders, main_for, take_all, taking
from heli_record.recording import (
    RecordError,
    Recording,
    TopicSelection,
    check_take_period,
    default_output,
)

#: The node that holds the recorder's readers (hidden: ros2 node list leaves it out).
READERS_NODE = "_record_readers"


class Recorder(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("record", context=context, **kwargs)
        self._stop = stop or StopFlag()
        d = descriptor
        self.declare_parameter("output", "", d(
            "Bag directory to create; empty: rosbag2_<date>-<time> here", read_only=True))
        self.declare_parameter("storage", "mcap", d(
            "Storage format of the bag", read_only=True, constraints="mcap | sqlite3"))
        self.declare_parameter("topics", [""], d(
            "Topics to record; empty: the heli topics, any /heli/*, /joy, /parameter_events",
            read_only=True))
        self.declare_parameter("overwrite", False, d(
            "Replace an existing bag at output (else an existing path is refused)",
            read_only=True))
        self.declare_parameter("checkpoint_period", 1.0, d(
            "Wall-clock seconds between making the bag durable: what a kill can lose",
            0.05, 60.0, read_only=True))
        self.declare_parameter("discovery_period", 0.5, d(
            "Wall-clock seconds between looks for new topics to record", 0.05, 60.0,
            read_only=True))
        self.declare_parameter("take_period", 0.015, d(
            "Wall-clock seconds between takes of what the readers hold (on sim time, the "
            "receive stamps' resolution); at most RECORD_QOS's depth / (1 kHz x 10)",
            0.001, 0.5, read_only=True))
        self.declare_parameter("executor", "events", d(
            "events | single_threaded (read from the command line at start)", read_only=True))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        # Every value read before the bag is made: a refused one leaves no bag behind.
        for name in ("checkpoint_period", "discovery_period", "take_period"):
            gp(name)

        try:
            check_take_period(float(gp("take_period")), interfaces.RECORD_QOS.depth)
            self.recording = Recording(Path(gp("output") or default_output()), gp("storage"),
                                       TopicSelection.from_parameter(gp("topics")),
                                       overwrite=gp("overwrite"))
        except RecordError as err:
            raise NodeExit(2, str(err)) from None
        self.output = self.recording.output
        self.subscriptions_by_topic: dict[str, object] = {}
        self._warned: set[str] = set()  # once a topic: rclpy's once=True is once a call site
        # The readers live on a second node that no executor spins: a timer takes
        # their messages in batches (see _take_all).
        self._readers = TakenReaders(self, context, name=READERS_NODE)
        # On sim time the newest /clock is read here too, right before each take: the
        # node's time source follows /clock through the executor, which on a busy machine
        # lags the batch. Best effort and depth 1, as rclpy's time source reads it: only
        # the newest matters, and a reliable reader would hold every later clock back
        # until a lost packet was repaired.
        self._clock_reader = None
        self._clock_ns: int | None = None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        if self._sim_time:
            from rosgraph_msgs.msg import Clock as ClockMsg
            self._clock_reader = self._readers.subscribe(
                ClockMsg, interfaces.CLOCK,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

        latched_qos = QoSProfile(depth=interfaces.RECORD_QOS.depth,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # On sim time (lockstep) nothing may be lost whatever the load: keep all.
        self._record_qos = (interfaces.LOCKSTEP_RECORD_QOS if self._clock_reader is not None
                            else interfaces.RECORD_QOS)
        for topic, msgtype, latched in self.recording.initial_topics():
            self._subscribe(topic, msgtype, latched_qos if latched else self._record_qos)
        from heli_msgs.srv import RecorderStatus
        self._status_srv = self.create_service(RecorderStatus, "~/status", self._on_status)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._discover()
        self._discovery = self.create_timer(gp("discovery_period"), self._discover, clock=wall)
        self._checkpoints = self.create_timer(gp("checkpoint_period"),
                                              self.recording.checkpoint, clock=wall)
        self._taker = self.create_timer(gp("take_period"), self._take_all, clock=wall)
        self.get_logger().info(f"recording {self.recording.selection} to {self.output} "
                               f"({self.recording.storage})")

    # -- topics -----------------------------------------------------------------------

    def _qos_for(self, topic: str) -> QoSProfile:
        """Reliable unless a publisher is best effort; transient-local if all are:
        a reader every publisher matches (as ros2 bag's adaptive QoS)."""
        infos = self.get_publishers_info_by_topic(topic)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(
            history=self._record_qos.history if reliable and not latched
            else interfaces.RECORD_QOS.history,
            depth=interfaces.RECORD_QOS.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _discover(self) -> None:
        found = self.recording.new_topics(self.get_topic_names_and_types(),
                                          self.count_publishers)
        for topic, msgtype in found:
            self._subscribe(topic, msgtype, self._qos_for(topic))
        self._warn_skipped()
        self._offers()

    def _offers(self) -> None:
        """Each recorded topic's publishers' QoS, into the bag (Recording.offer)."""
        for topic in self.subscriptions_by_topic:
            self.recording.offer(topic, [i.qos_profile for i in
                                         self.get_publishers_info_by_topic(topic)])

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        cls = self.recording.add(topic, msgtype)
        if cls is None:
            self._warn_skipped()
            return
        # On the readers' node, which no executor spins: _take_all takes the messages.
        self.subscriptions_by_topic[topic] = self._readers.subscribe(cls, topic, qos, raw=True)

    def _warn_skipped(self) -> None:
        for topic, why in self.recording.skipped.items():
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().warn(f"not recording {topic}: {why}")

    def _take_all(self) -> int:
        """Take every message the readers hold and write it, stamped. A message
        costs a take and a write here, not an executor callback (~6x as much): what
        lets the recorder keep up with a lockstep loop on a busy machine."""
        if self.recording.closed:
            return 0
        n = 0
        # On the wall clock each message has its reception time; on sim time its own
        # stamp, or the newest /clock (the middleware's times are wall-clock).
        write = self.recording.write_all if self._sim_time else \
            self.recording.write_all_received
        for topic, sub in list(self.subscriptions_by_topic.items()):
            try:
                with taking(sub) as take:
                    n += write(topic, take, self._now_ns)
            except Exception as err:  # a destroyed handle: nothing left to take
                self.get_logger().warn(f"could not take from {topic}: {err}")
        return n

    def _now_ns(self) -> int:
        """The receive time of what is taken now: the node's clock, or on sim time the
        newest /clock published (a restarted simulator's clock included)."""
        reader = self._clock_reader
        if reader is not None:
            try:
                taken = take_all(reader)
            except Exception:  # a destroyed handle at shutdown: the node's clock then
                self._clock_reader = None
                taken = []
            if taken:
                self._clock_ns = interfaces.stamp_to_nanoseconds(taken[-1][0].clock)
            if self._clock_ns is not None:
                return self._clock_ns
        return self.get_clock().now().nanoseconds

    def matched(self) -> dict[str, int]:
        """{topic: publishers this recorder's reader has matched}."""
        return {t: s.get_publisher_count() for t, s in self.subscriptions_by_topic.items()}

    def _on_status(self, _request, response):
        # `heli up` compares the matched publishers with those it sees before it starts
        # the simulator (then nothing published from sample 0 on is missed), and the
        # counts with the simulator's last sample before it stops it (the simulator
        # leaving takes with it what the recorder has not taken yet).
        rows = self.recording.status(self.matched())
        response.topics = [topic for topic, _, _ in rows]
        response.publishers = [matched for _, matched, _ in rows]
        response.messages = [n for _, _, n in rows]
        return response

    # -- closing ----------------------------------------------------------------------

    def close(self) -> None:
        """Write what is left and close the bag (SIGINT/SIGTERM)."""
        if self.recording.closed:
            return
        t0 = time.monotonic()
        drained = self._take_all()
        try:
            self._offers()
        except Exception:  # the graph is gone with a shut-down context: the last seen stay
            pass
        self.recording.close()
        self.get_logger().info(f"closed {self.output}: {self.recording.summary(drained)} "
                               f"in {time.monotonic() - t0:.2f} s")

    def destroy_node(self):
        self._readers.destroy()
        return super().destroy_node()


def main(args=None) -> None:
    main_for(Recorder, args)


if __name__ == "__main__":
    main()
