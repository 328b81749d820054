"""How the simulator steps the rig in each time mode (docs/time.md), without ROS.

realtime: sample k is due at t0 + k dt of the wall clock, as on the rig's hardware
clock; a tick that came late integrates every sample it missed, so sim time keeps wall
time. A command is taken only if it answers one of the samples published within
command_timeout (heli_plant.safety.FreshCommands); without one for command_timeout both
motors get 0 V until commands resume.
lockstep: sample k+1 is integrated only on the answer to sample k; an answer to
another sample is counted and not taken; once the last sample (stop_at) is out, the
loop holds there.
Both take only commands of the plant's own run (run_id) from the run's first controller
(heli_plant.safety.FirstController: one controller per run), hold the last finite command
over each sample (zero-order hold), 0 V until the first; a command holding NaN or Inf is
dropped and counted, never applied. Both start by the same rule (StartGate): sample 0
goes out once the graph it feeds is matched. What an answer did, the loop tells in notes
(heli_common.notes) for the node to log.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

from heli_common.notes import Note
from heli_common.runs import run_text
from heli_common.timing import LatencyHistogram
from heli_plant.plant import SimulatedRig
from heli_plant.safety import FirstController, FreshCommands, Verdict


class Answer(enum.Flag):
    """What an answer on /heli/voltages did, for the node to log (several may hold)."""

    NONE = 0
    DROPPED = enum.auto()  # NaN or Inf: counted, not applied; the held command stays
    RESUMED = enum.auto()  # realtime: the first good command after a time-out
    STALE = enum.auto()  # it answers another sample than the waiting one (lockstep), or
    # one older than command_timeout or than the command in force (realtime)
    FUTURE = enum.auto()  # realtime: it answers a sample not yet published
    FOREIGN = enum.auto()  # it carries another run's id: not taken
    OTHER = enum.auto()  # another controller's than the run's first: not taken
    HOLDING = enum.auto()  # lockstep: the last sample is out; the loop holds (said once)


#: Note kinds of a loop's notes(): a command not taken (another run's; in realtime also
#: a stale one or one ahead of the samples), a command not finite (either may come with
#: every command: throttle them); commands back after the time-out, the lockstep loop
#: holding at its last sample (each once); and those of heli_plant.safety.FirstController
#: (ANSWERING, OTHER_CONTROLLER: each once).
NOT_TAKEN = "not taken"
NOT_FINITE = "not finite"
RESUMED = "resumed"
HOLDING = "holding"


@dataclass(frozen=True)
class GraphCounts:
    """What the simulator's endpoints see of the graph at one look."""

    readers: int  # readers of the measurement matched
    writers: int  # publishers of the voltages matched
    truth_readers: int  # readers of the true state matched
    truth_in_graph: int  # readers of the true state in the graph (discovered)


class StartGate:
    """The start rule of both modes: sample 0 waits until at least min_readers readers
    of the measurement have matched, a publisher of the voltages has (when need_writer:
    always in lockstep; in realtime when a loop is to close, min_readers > 0), and every
    reader of the true state in the graph has, so that none of them misses sample 0.
    Waiting longer than timeout s fails the run with what was short (why())."""

    def __init__(self, min_readers: int, need_writer: bool, timeout: float):
        self.min_readers = int(min_readers)
        self.need_writer = bool(need_writer)
        self.timeout = float(timeout)

    def ready(self, g: GraphCounts) -> bool:
        return (g.readers >= self.min_readers and (g.writers >= 1 or not self.need_writer)
                and g.truth_readers >= g.truth_in_graph)

    def timed_out(self, waited: float) -> bool:
        return waited > self.timeout

    def why(self, mode: str, g: GraphCounts, reader_nodes: tuple[str, ...],
            measurement: str, voltages: str, truth: str) -> str:
        """What is short, by topic, with the nodes that read the measurement."""
        nodes = ", ".join(reader_nodes) or "none"
        text = (f"{mode}: graph not ready after {self.timeout:g} s: {g.readers} of "
                f"{self.min_readers} readers on {measurement} matched (readers in the "
                f"graph: {nodes}), {g.writers} publishers on {voltages}")
        if g.truth_readers < g.truth_in_graph:
            text += f", {g.truth_readers} of {g.truth_in_graph} readers on {truth} matched"
        return text


class Waiting(enum.Enum):
    """Where a plant's wait for the start rule stands (StartWait.look)."""

    WAITING = "waiting"  # the graph is not ready yet: look again
    READY = "ready"  # start now
    TIMED_OUT = "timed out"  # the run fails, naming what was short (said once)


#: Note kind of StartWait.look: the wait timed out (once).
NOT_READY = "not ready"


class StartWait:
    """A plant's wait for its start rule (StartGate), from `since` (monotonic s): look()
    at the graph until it is ready or the gate's timeout has passed, which is said in a
    note naming what was short. `failed`: said after what was short when the wait times out (what
    the plant left as it was: "motors at 0 V")."""

    def __init__(self, gate: StartGate, mode: str, since: float, failed: str = ""):
        self.gate = gate
        self.mode = mode
        self.since = float(since)
        self.failed = failed
        self.state = Waiting.WAITING

    def waited(self, now: float) -> float:
        return now - self.since

    def look(self, graph: GraphCounts, now: float,
             reader_nodes: Callable[[], tuple[str, ...]], measurement: str, voltages: str,
             truth: str) -> tuple[Waiting, Note | None]:
        """Whether to start now; reader_nodes() (the readers of the measurement, by
        node) is looked up only to say why the wait timed out. After READY or TIMED_OUT
        the answer stays, without a note."""
        if self.state is not Waiting.WAITING:
            return self.state, None
        if self.gate.ready(graph):
            self.state = Waiting.READY
            return self.state, None
        if not self.gate.timed_out(self.waited(now)):
            return self.state, None
        self.state = Waiting.TIMED_OUT
        why = self.gate.why(self.mode, graph, reader_nodes(), measurement, voltages, truth)
        return self.state, Note(NOT_READY, why + (f"; {self.failed}" if self.failed else ""))


class LoopLatency:
    """Loop latency: from the publication of sample k to the arrival of the first answer
    to k; its deadline is met when that answer came within dt (before sample k+1)."""

    RING = 256  # publication times kept, of the most recent samples

    def __init__(self, dt: float):
        self.dt = dt
        self.histogram = LatencyHistogram()
        self.first: int | None = None  # the first sample answered
        self._last = -1
        self._sent_ns = [0] * self.RING

    def sent(self, k: int, now_ns: int) -> None:
        self._sent_ns[k % self.RING] = now_ns

    def answered(self, k: int, now_ns: int) -> None:
        """An answer to sample k arrived at now_ns (later answers to k do not count)."""
        if k <= self._last:
            return
        self._last = k
        if self.first is None:
            self.first = k
        sent = self._sent_ns[k % self.RING]
        if sent:
            self.histogram.add((now_ns - sent) * 1e-9)

    def figures(self, last_seq: int) -> dict[str, float | int]:
        """The delay over the samples from the first answered to last_seq (a LoopDelay
        message's fields): samples, answered, deadline_met, p50, p99, max (s; NaN and
        0 before any answer)."""
        h = self.histogram
        samples = last_seq - self.first + 1 if self.first is not None else 0
        met = h.share_below(self.dt) * h.count / samples if samples else math.nan
        return {"samples": samples, "answered": h.count, "deadline_met": met,
                "p50": h.percentile(50), "p99": h.percentile(99),
                "max": h.max if h.count else math.nan}

    def summary(self, last_seq: int) -> str | None:
        """Latency and deadlines met over the samples from the first answered to
        last_seq; None before any answer."""
        if self.first is None:
            return None
        h = self.histogram
        samples = last_seq - self.first + 1
        met = h.share_below(self.dt) * h.count
        return (f"loop latency {h.summary_ms()}; deadline met {100.0 * met / samples:.3f}% "
                f"of {samples} samples since the first answer ({samples - h.count} unanswered)")


class _Loop:
    """The held command and the counts of answers not taken."""

    def __init__(self, plant: SimulatedRig, run_id: int, controllers: FirstController):
        self.plant = plant
        self.run_id = run_id
        self.controllers = controllers
        self._told: Note | None = None  # what controllers said of the last answer
        self.v_s = 0.0  # the held command; 0 V until a controller speaks (rig-safe)
        self.v_d = 0.0
        self.rejected = 0  # answers with NaN or Inf
        self.stale = 0  # answers to other samples (lockstep), too old ones (realtime)
        self.foreign = 0  # answers of another run

    def _finite(self, v_s: float, v_d: float) -> bool:
        if math.isfinite(v_s) and math.isfinite(v_d):
            return True
        self.rejected += 1
        return False

    MODE = ""  # the time mode's name, as the logs say it

    def report(self, wall: float, resent: int) -> list[str]:
        """What the run did, for the log at shutdown: samples, sim time in wall s (from
        sample 0), the answers not taken, samples re-sent (resent); then summary()."""
        plant = self.plant
        return [f"{self.MODE}: {plant.seq} samples, {plant.t:.3f} s simulated in {wall:.3f} s "
                f"wall ({plant.seq / wall if wall > 0 else 0:.0f} samples/s); {self.rejected} "
                f"non-finite voltages dropped, {self.stale} answers to other samples ignored, "
                f"{self.foreign} of other runs dropped, {self.controllers.report()}, "
                f"{resent} re-sent", *self.summary()]

    def summary(self) -> list[str]:
        """Lines on the loop's timing (realtime: period jitter, loop latency)."""
        return []

    def notes(self, did: Answer, seq: int, run_id: int, v_s: float, v_d: float
              ) -> list[Note]:
        """What to say of an answer (Voltages seq of run run_id, v_s, v_d) that did `did`."""
        told, self._told = self._told, None  # what the controller rule said of it
        notes = [told] if told is not None else []
        if not did or Answer.OTHER in did:
            return notes
        refused = self._not_taken(did, seq, run_id)
        if refused is not None:
            return [*notes, Note(NOT_TAKEN, refused)]
        if Answer.DROPPED in did:
            notes.append(Note(NOT_FINITE, (
                f"dropped Voltages seq {seq} with v_s={v_s}, v_d={v_d}: not finite; holding "
                f"v_s={self.v_s:g}, v_d={self.v_d:g} ({self.rejected} dropped so far)")))
        if Answer.RESUMED in did:
            notes.append(Note(RESUMED, "voltages are back: following them again"))
        if Answer.HOLDING in did:
            notes.append(Note(HOLDING, f"lockstep: stop_at {self.plant.t:g} s reached; "
                                       f"holding at seq {self.plant.seq}"))
        return notes

    def _not_taken(self, did: Answer, seq: int, run_id: int) -> str | None:
        """What to say of an answer not taken; None: it was taken (or is not told)."""
        raise NotImplementedError


class RealtimeLoop(_Loop):
    """The realtime rule (module docstring). publish(stamp_ns) puts the plant's current
    sample out, stamped stamp_ns; the node calls tick() from its timer."""

    MODE = "realtime"

    def __init__(self, plant: SimulatedRig, publish: Callable[[int], None], run_id: int,
                 command_timeout: float):
        commands = FreshCommands(run_id, plant.dt, command_timeout)
        super().__init__(plant, run_id, commands.controllers)
        self.commands = commands
        self.command_timeout = float(command_timeout)
        self.publish = publish
        self.dt_ns = int(round(plant.dt * 1e9))
        self.t0_ns: int | None = None
        self.powered_down = True
        self._last_command: float | None = None  # monotonic time of the last good command
        #: Period jitter: |time between two publishing ticks - dt x samples published|.
        self.period_jitter = LatencyHistogram()
        self._prev_tick: tuple[int, int] | None = None  # (ns, seq) of the last tick
        self.latency = LoopLatency(plant.dt)

    def set_timeout(self, command_timeout: float) -> None:
        self.command_timeout = float(command_timeout)
        self.commands.set_timeout(command_timeout)

    def tick(self, now_ns: int, now: float, command_timeout: float) -> bool:
        """Integrate and publish every sample due by now_ns (the node's clock; now: the
        monotonic clock, for the command time-out). The first tick publishes sample 0
        and is t0. True when this tick cut the motors: command_timeout has just passed."""
        if self.t0_ns is None:
            self.t0_ns = now_ns
            self.publish(now_ns)
            return False
        plant, dt_ns = self.plant, self.dt_ns
        # Nearest sample, not floor: the timer's ticks scatter both sides of t0 + k dt.
        due = (now_ns - self.t0_ns + dt_ns // 2) // dt_ns
        if due <= plant.seq:
            return False
        cut = False
        stale = self._last_command is None or now - self._last_command > command_timeout
        if stale and not self.powered_down:
            self.powered_down = cut = True
        if self.powered_down:
            self.v_s = self.v_d = 0.0
        while plant.seq < due:
            plant.step(self.v_s, self.v_d)
            self.latency.sent(plant.seq, now_ns)
            self.publish(self.t0_ns + plant.seq * dt_ns)
        if self._prev_tick is not None:
            prev_ns, prev_seq = self._prev_tick
            expected = (plant.seq - prev_seq) * dt_ns
            self.period_jitter.add(abs(now_ns - prev_ns - expected) * 1e-9)
        self._prev_tick = (now_ns, plant.seq)
        return cut

    def answer(self, seq: int, run_id: int, v_s: float, v_d: float, now: float,
               now_ns: int, controller: str = "") -> Answer:
        """Voltages of run run_id from `controller` answering sample seq, arrived at now
        (monotonic) and now_ns (node clock): held from the next sample on, if of the
        run's controller, fresh and finite."""
        verdict, self._told = self.commands.take(
            run_id, seq, self.plant.seq if self.t0_ns is not None else -1, controller)
        if verdict is not Verdict.TAKEN:
            c = self.commands
            self.foreign, self.stale = c.foreign, c.stale + c.future
            return (Answer.FOREIGN if verdict is Verdict.FOREIGN else
                    Answer.OTHER if verdict is Verdict.OTHER else
                    Answer.FUTURE if verdict is Verdict.FUTURE else Answer.STALE)
        out = Answer.NONE
        if self._finite(v_s, v_d):
            if self.powered_down and self._last_command is not None:
                out |= Answer.RESUMED
            self.v_s, self.v_d = v_s, v_d
            self._last_command = now
            self.powered_down = False
        else:
            out |= Answer.DROPPED
        if self.t0_ns is not None:
            self.latency.answered(seq, now_ns)
        return out

    def _not_taken(self, did: Answer, seq: int, run_id: int) -> str | None:
        if not did & (Answer.STALE | Answer.FUTURE | Answer.FOREIGN):
            return None
        verdict = (Verdict.FOREIGN if Answer.FOREIGN in did else Verdict.FUTURE
                   if Answer.FUTURE in did else Verdict.STALE)
        return self.commands.dropped_message(verdict, run_id, seq, self.plant.seq,
                                             self.command_timeout)

    def summary(self) -> list[str]:
        """The run's period jitter and loop latency, for the log at shutdown."""
        lines = []
        if self.period_jitter.count:
            lines.append(f"realtime: sample period jitter {self.period_jitter.summary_ms()} "
                         f"({self.period_jitter.count} ticks)")
        latency = self.latency.summary(self.plant.seq)
        if latency is not None:
            lines.append(f"realtime: {latency}")
        return lines


class LockstepLoop(_Loop):
    """The lockstep rule (module docstring). publish() puts the plant's current sample
    out at its sim time; last_seq: the seq of the last sample (None: no end)."""

    MODE = "lockstep"

    def __init__(self, plant: SimulatedRig, publish: Callable[[], None], run_id: int,
                 last_seq: int | None = None):
        super().__init__(plant, run_id, FirstController(run_id))
        self.publish = publish
        self.last_seq = last_seq
        self.started = False
        self.holding = False

    def _not_taken(self, did: Answer, seq: int, run_id: int) -> str | None:
        if Answer.FOREIGN not in did:
            return None  # an answer to another sample is a repeat: said nothing of
        return (f"dropped Voltages of run {run_text(run_id)} (this plant's run is "
                f"{run_text(self.run_id)}): another graph on this ROS domain? "
                f"({self.foreign} dropped so far)")

    def start(self) -> None:
        """The graph is ready: publish sample 0."""
        self.started = True
        self.publish()

    def answer(self, seq: int, run_id: int, v_s: float, v_d: float, controller: str = ""
               ) -> Answer:
        """Voltages of run run_id from `controller` answering sample seq: if they are of
        this run's controller and answer the waiting sample, integrate to the next under
        them (under the held ones if they are not finite) and publish it."""
        self._told = None
        if run_id != self.run_id:
            self.foreign += 1
            return Answer.FOREIGN
        admitted, self._told = self.controllers.admit(controller)
        if not admitted:
            return Answer.OTHER
        out = Answer.NONE if self._finite(v_s, v_d) else Answer.DROPPED
        plant = self.plant
        if not self.started or seq != plant.seq:
            self.stale += 1  # an answer to another sample: not ours to take
            return out | Answer.STALE
        if self.last_seq is not None and plant.seq >= self.last_seq:
            if not self.holding:
                self.holding = True
                out |= Answer.HOLDING
            return out
        if Answer.DROPPED not in out:
            self.v_s, self.v_d = v_s, v_d
        plant.step(self.v_s, self.v_d)
        self.publish()
        return out
