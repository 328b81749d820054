"""The scope's ROS side, without Qt: a private node on a background thread, filling a store.

It reads the loop topics best effort (SCOPE_QOS) and the status topics (STATUS_QOS) into a
ScopeStore's ring buffers, and carries the tuning panel's parameter clients. The loop topics
are taken in batches every TAKE_PERIOD from raw readers on a node no executor spins, stamps
and fields read from the CDR bytes (heli_scope.cdr): a take and a read cost ~5 µs, an
executor callback ~0.1 ms, 2500 a second at 500 Hz.
"""

from __future__ import annotations

import math
import threading
import time

from heli_common.runtime import PrivateContext, taking
from heli_scope import cdr
from heli_scope.data import RESTART_GAP, RingBuffer, capacity_for
from heli_scope.layouts import HELD_SOURCES, SOURCE_FIELDS

#: The longest window the scope shows (s) and the loop rate it keeps room for (Hz).
MAX_WINDOW = 30.0
RATE_HZ = 500.0
#: Stamps above this (s) are ROS time (realtime), drawn from the first one's second.
_EPOCH = 1e6
#: How often the parameter clients look for answers and for what was asked, s.
TUNING_POLL = 0.05
#: How often the loop topics' readers are emptied, s (SCOPE_QOS keeps 1 s meanwhile).
TAKE_PERIOD = 0.02
READERS_NODE = "_scope_readers"


class ScopeStore:
    """Ring buffers per source, the stamp origin of the x axis, the statuses in force."""

    def __init__(self, window: float = MAX_WINDOW, rate_hz: float = RATE_HZ):
        cap = capacity_for(window, rate_hz)
        self.buffers = {source: RingBuffer(fields, cap, restart_gap=None
                                           if source in HELD_SOURCES else RESTART_GAP)
                        for source, fields in SOURCE_FIELDS.items()}
        self.origin: float | None = None
        self._lock = threading.Lock()
        self.status: dict[str, object] = {}      # "controller"/"estimator": newest msg
        self.status_version = 0
        self.restarts = 0

    def add(self, source: str, t: float, values) -> bool:
        if self.origin is None:
            self.origin = float(math.floor(t)) if t > _EPOCH else 0.0
        return self.buffers[source].append(t, values)

    def now(self) -> float | None:
        """The newest sample time of the plant (measurement, else a state)."""
        for source in ("measurement", "state_true", "state_estimate"):
            t = self.buffers[source].latest
            if t is not None:
                return t
        return None

    def restart(self) -> None:
        """A new run (the simulator restarted at seq 0): forget the old one."""
        for b in self.buffers.values():
            b.clear()
        self.restarts += 1

    def set_status(self, kind: str, msg) -> None:
        with self._lock:
            self.status[kind] = msg
            self.status_version += 1

    def received(self) -> dict[str, int]:
        return {s: b.received for s, b in self.buffers.items()}


class ScopeFeed:
    """rclpy in a background thread, feeding `store`; `tuning[name]`: the nodes in `tune`."""

    def __init__(self, store: ScopeStore, tune: tuple[str, ...] = ("controller", "estimator"),
                 node_name: str = "scope", spin_timeout: float = 0.02,
                 args: list[str] | None = None):
        from heli_common import interfaces
        from heli_msgs.msg import (
            ControllerStatus,
            EstimatorStatus,
            Measurement,
            Reference,
            State,
            Voltages,
        )
        from heli_scope.tuning import RemoteParameters

        self.store = store
        self.spin_timeout = spin_timeout
        # args: ROS arguments (`heli scope --ros-args ...`), for the scope's node only.
        self.ros = PrivateContext(args)
        self.context, self.executor = self.ros.context, self.ros.executor
        self.node = self.ros.node(node_name, start_parameter_services=False)
        self._last_seq = -1
        n = self.node
        # The loop topics: raw readers on a node no executor spins; take_all() empties them.
        self._readers = self.ros.node(READERS_NODE, spin=False, start_parameter_services=False,
                                      enable_rosout=False, use_global_arguments=False)
        self.readers = []   # (subscription, cdr.Reader, what to do with a sample)
        for msg_type, topic, add in (
                (Measurement, interfaces.MEASUREMENT, self._add_measurement),
                (State, interfaces.STATE_TRUE, self._add_state("state_true")),
                (State, interfaces.STATE_ESTIMATE, self._add_state("state_estimate")),
                (Reference, interfaces.REFERENCE, self._add_reference),
                (Voltages, interfaces.VOLTAGES, self._add_voltages)):
            sub = self._readers.create_subscription(msg_type, topic, _never_called,
                                                    interfaces.SCOPE_QOS, raw=True)
            self.readers.append((sub, cdr.Reader(msg_type.__name__), add))
        n.create_subscription(ControllerStatus, interfaces.CONTROLLER_STATUS,
                              lambda m: store.set_status("controller", m), interfaces.STATUS_QOS)
        n.create_subscription(EstimatorStatus, interfaces.ESTIMATOR_STATUS,
                              lambda m: store.set_status("estimator", m), interfaces.STATUS_QOS)
        self.tuning = {name: RemoteParameters(n, name) for name in tune}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.taken = 0

    # -- samples (the spinning thread) --------------------------------------------------

    def take_all(self) -> int:
        """Take every sample the readers hold into the store; how many."""
        n = 0
        for sub, reader, add in self.readers:
            with taking(sub) as take:
                while (got := take()) is not None:
                    add(*reader.read(got[0]))
                    n += 1
        self.taken += n
        return n

    def _add_measurement(self, t, seq, v) -> None:
        if seq == 0 and self._last_seq > 0:
            self.store.restart()
        self._last_seq = seq
        pitch, elevation, travel, pitch_rate, elevation_rate, travel_rate, v_f, v_b = v
        self.store.add("measurement", t, (pitch, pitch_rate, elevation, elevation_rate,
                                          travel, travel_rate, v_f, v_b))

    def _add_state(self, source: str):
        def add(t, _seq, v) -> None:
            self.store.add(source, t, v)
        return add

    def _add_reference(self, t, _seq, v) -> None:
        self.store.add("reference", t, v)

    def _add_voltages(self, t, _seq, v) -> None:
        v_s, v_d = v
        self.store.add("voltages", t, (v_s, v_d, 0.5 * (v_s + v_d), 0.5 * (v_s - v_d)))

    # -- the thread ---------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._spin, name="scope-ros", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        next_poll = next_take = 0.0
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=self.spin_timeout)
                now = time.monotonic()
                if now >= next_take:
                    next_take = now + TAKE_PERIOD
                    self.take_all()
                if now >= next_poll:  # spin_once takes one event: poll at 20 Hz, not 2 kHz
                    next_poll = now + TUNING_POLL
                    for remote in self.tuning.values():
                        remote.poll(now)
        except BaseException as err:  # shown by the window; the thread must not die silently
            self.error = err

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.ros.close()


def _never_called(_msg) -> None:
    raise AssertionError("the readers' node is never spun")
