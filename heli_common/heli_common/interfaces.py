"""The graph's contract: topic names, the QoS each uses, conversions between msgs and arrays.

Each QoS profile's rationale is the comment beside it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from heli_common.topics import (  # noqa: F401
    CLOCK,
    CONTROLLER_STATUS,
    ESTIMATOR_STATUS,
    JOY,
    LOOP_DELAY,
    MEASUREMENT,
    PARAMETER_EVENTS,
    REFERENCE,
    STATE_ESTIMATE,
    STATE_TRUE,
    VOLTAGES,
)

# The loop's subscriptions. Reliable: lockstep must not lose the one message it waits
# for; a short queue, so a slow reader works on the newest samples, never a backlog.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
# What the loop's publishers offer. A reliable keep-last writer drops what a reader has
# not acknowledged once the history is full: 1000 samples (2 s at 500 Hz, about 0.5 s at
# lockstep speed) let a reader that was descheduled for a moment catch up losslessly.
PUBLISH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
# The loop's publishers in lockstep (publish_qos), where the loop runs as fast as it is
# answered and could outrun a recorder: a reader that falls behind holds the writer back
# instead of losing data.
LOCKSTEP_PUBLISH_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)


def publish_qos(sim_time: bool) -> QoSProfile:
    """A loop publisher's QoS: keep-all on sim time (lockstep), else PUBLISH_QOS."""
    return LOCKSTEP_PUBLISH_QOS if sim_time else PUBLISH_QOS


# The controller's references: a scripted reference sends the samples of its lead (1 s:
# 101 of them) at once when it starts; the queue holds them until the controller takes them.
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
# The gains in force: a node or recorder that joins late still learns them.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The recorder's subscriptions: 2 s at 500 Hz of headroom before a busy disk could cost
# a message.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# The recorder's subscriptions on sim time (lockstep): a recorder that falls behind holds
# the loop back (the simulator's writers keep all too) instead of losing samples, so a
# lockstep bag does not depend on the machine's load.
LOCKSTEP_RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
# A reader taken in batches every few ms instead of woken per message (runtime.TakenReaders),
# e.g. the controller's watch on the measurements: 100 samples are 0.2 s at 500 Hz.
WATCH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# Viewers that must never slow the loop (the scope, the Foxglove bridge). They take in
# batches on a timer: 500 samples are 1 s at 500 Hz before the oldest is overwritten.
SCOPE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
# Teleop's /joy subscription: best effort, so any joystick driver matches (reliable or
# best-effort /joy); a lost sample is replaced 10 ms later.
JOY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.BEST_EFFORT)
# /clock, as deep and reliable as the loop's publishers.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def stamp_from_seconds(t: float) -> Time:
    """builtin_interfaces/Time of t seconds (t >= 0)."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_from_nanoseconds(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_nanoseconds(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def stamp_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def matrix_to_msg(matrix, msg_type=None):
    """heli_msgs/Matrix (rows, cols, row-major data) of a 2-D array (or None: 0x0)."""
    from heli_msgs.msg import Matrix

    msg = (msg_type or Matrix)()
    if matrix is None:
        return msg
    a = np.atleast_2d(np.asarray(matrix, dtype=float))
    msg.rows, msg.cols = a.shape
    msg.data = a.ravel().tolist()
    return msg


def matrix_from_msg(msg) -> np.ndarray:
    return np.asarray(msg.data, dtype=float).reshape(msg.rows, msg.cols)


def state_to_msg(msg, x: Sequence[float]):
    """Fill a heli_msgs/State from x = [p, p_dot, e, e_dot, lam, lam_dot]."""
    (msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate, msg.travel,
     msg.travel_rate) = (float(v) for v in x)
    return msg


def state_from_msg(msg) -> np.ndarray:
    return np.array([msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate,
                     msg.travel, msg.travel_rate])


def measurement_state(msg) -> np.ndarray:
    """The six states as the rig's sensors give them: angles and filtered rates."""
    return np.array([msg.pitch, msg.pitch_rate, msg.elevation, msg.elevation_rate,
                     msg.travel, msg.travel_rate])


def poles_to_lists(poles: Iterable[complex]) -> tuple[list[float], list[float]]:
    poles = [complex(p) for p in poles]
    return [p.real for p in poles], [p.imag for p in poles]
