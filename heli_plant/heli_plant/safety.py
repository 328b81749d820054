"""The rig-safety layer, without ROS: which commands a plant takes at all (FreshCommands:
its own run's, of the run's first controller (FirstController), answering one of its own
recent samples), which voltages the board gets
for the next sample (MotorGuard: 0 V until the first command, after command_timeout
without one, and for good after an encoder fault; saturation per motor), and the angles
an intact encoder can show (mechanical_range)."""

from __future__ import annotations

import enum
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from heli_common.notes import Note
from heli_common.runs import run_text
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES, Rig
from heli_plant.plant import saturate_motors


def mechanical_range(rig: Rig, encoders: Encoders, margin: float
                     ) -> dict[str, tuple[float, float]]:
    """Angles an intact encoder can show, by name: the stops widened by margin. The
    elevation's lower end is the lower stop or the elevation encoder's zero, whichever
    is lower (at rest on the stop, where it was zeroed, it reads its zero). Travel has
    no stop (slip ring)."""
    (p_lo, p_hi), (e_lo, e_hi) = rig.params.pitch_limits, rig.params.elevation_limits
    return {"pitch": (p_lo - margin, p_hi + margin),
            "elevation": (min(e_lo, encoders.elevation.zero) - margin, e_hi + margin)}


@dataclass(frozen=True)
class EncoderFault:
    """An angle outside what the mechanics allow: the encoder (or its zero) is wrong."""

    name: str
    channel: int
    angle: float
    counts: int
    low: float
    high: float

    @property
    def message(self) -> str:
        return (f"encoder fault on {self.name} (encoder channel {self.channel}): "
                f"{self.angle:.3f} rad ({self.counts} counts) is outside the mechanical range "
                f"[{self.low:.3f}, {self.high:.3f}] rad; motors at 0 V until the bridge is "
                "restarted with the rig at rest on its lower elevation stop, head level")


class MotorGuard:
    """Which voltages the board gets for the next sample.

    The latest finite command, saturated per motor at +-v_max; 0 V before the first
    command, after command_timeout s without one (until commands resume), and for good
    after an encoder fault: the fault latches until restart, because an encoder that
    jumped has lost its zero, which only zeroing at rest on the stop restores.
    Non-finite commands are refused (the held command stays, and so does its clock).
    Thread-safe: commands come from the ROS executor, outputs go to the I/O thread.
    """

    WAITING, FOLLOWING, TIMED_OUT, FAULT = "waiting", "following", "timed_out", "fault"

    def __init__(self, v_max: float, command_timeout: float,
                 limits: Mapping[str, tuple[float, float]], channels: Sequence[int] = (0, 1, 2)):
        if not (v_max > 0 and command_timeout > 0):
            raise ValueError(f"v_max={v_max} and command_timeout={command_timeout} must be > 0")
        self.v_max = float(v_max)
        self.command_timeout = float(command_timeout)
        self.limits = dict(limits)
        self.channels = tuple(channels)
        self.fault: EncoderFault | None = None
        self.refused = 0
        self._lock = threading.Lock()
        self._v = (0.0, 0.0)
        self._last_command: float | None = None

    def command(self, v_s: float, v_d: float, now: float) -> bool:
        """Take a command (total V_s, V_d) received at monotonic time now; False (and
        nothing taken) if it is not finite."""
        if not (math.isfinite(v_s) and math.isfinite(v_d)):
            with self._lock:
                self.refused += 1
            return False
        with self._lock:
            self._v = saturate_motors(float(v_s), float(v_d), self.v_max)
            self._last_command = now
        return True

    def check(self, angles: Sequence[float], counts: Sequence[int]) -> EncoderFault | None:
        """Latch a fault if an angle is out of its range; returns a fault only the first
        time (later calls: None)."""
        if self.fault is not None:
            return None
        for i, name in enumerate(ANGLE_NAMES):
            if name not in self.limits:
                continue
            lo, hi = self.limits[name]
            a = angles[i]
            if not (lo <= a <= hi):  # NaN is out of range too
                with self._lock:
                    self.fault = EncoderFault(name, self.channels[i], a, int(counts[i]), lo, hi)
                return self.fault
        return None

    def state(self, now: float) -> str:
        with self._lock:
            if self.fault is not None:
                return self.FAULT
            if self._last_command is None:
                return self.WAITING
            if now - self._last_command > self.command_timeout:
                return self.TIMED_OUT
            return self.FOLLOWING

    def transition_note(self, old: str, new: str) -> Note | None:
        """What to say when the state goes from old to new: voltages followed (again),
        or timed out (FOLLOWING, TIMED_OUT kinds); None for the others (a fault says
        itself)."""
        if new == self.FOLLOWING:
            return Note(self.FOLLOWING, "voltages arriving: following /heli/voltages"
                        + (" again" if old == self.TIMED_OUT else ""))
        if new == self.TIMED_OUT:
            return Note(self.TIMED_OUT, f"no voltage for {self.command_timeout:g} s: motors "
                        "at 0 V until commands resume")
        return None

    def refused_text(self, seq: int, v_s: float, v_d: float) -> str:
        """What to say of a command refused as not finite."""
        return (f"dropped Voltages seq {seq} with v_s={v_s}, v_d={v_d}: not finite, never "
                f"sent to the board ({self.refused} dropped so far)")

    def output(self, now: float) -> tuple[float, float]:
        """(V_f, V_b) for the next sample, always finite and within +-v_max."""
        if self.state(now) != self.FOLLOWING:
            return (0.0, 0.0)
        with self._lock:
            return self._v



#: Note kinds of FirstController.admit: the controller a plant answers, said when it is
#: first heard; another publisher's command dropped, said once per publisher.
ANSWERING = "answering"
OTHER_CONTROLLER = "other controller"


def controller_text(controller: str) -> str:
    """A Voltages.controller as the logs name it."""
    return controller or "a publisher that names no controller (Voltages.controller empty)"


class FirstController:
    """One controller per run, at the plant: the first publisher of Voltages of the
    plant's run (by Voltages.controller, its node's fully qualified name) is the one it
    answers, for the whole run; another's commands are dropped and said once per
    publisher. A controller restarted under the same name is the same one (it flies on);
    one of another name is answered only by a new run (a restarted plant)."""

    __slots__ = ("run_id", "controller", "dropped")

    def __init__(self, run_id: int):
        self.run_id = int(run_id)
        self.controller: str | None = None  # None until the first command of the run
        #: Commands dropped, by the other controller that sent them.
        self.dropped: dict[str, int] = {}

    def admit(self, controller: str) -> tuple[bool, Note | None]:
        """Whether a command of this run from `controller` may be taken, and what to say
        of it: the controller answered from now on (its first command), another's first
        command dropped; None otherwise."""
        if self.controller is None:
            self.controller = controller
            return True, Note(ANSWERING, (
                f"answering {controller_text(controller)}, the first controller of run "
                f"{run_text(self.run_id)}; the voltages of any other are dropped (one "
                "controller per run)"))
        if controller == self.controller:
            return True, None
        count = self.dropped.get(controller, 0) + 1
        self.dropped[controller] = count
        if count > 1:
            return False, None
        return False, Note(OTHER_CONTROLLER, (
            f"dropped Voltages from {controller_text(controller)}: this plant answers "
            f"{controller_text(self.controller)}, the first controller of run "
            f"{run_text(self.run_id)} (one controller per run); stop "
            f"{controller or 'it'}, or give it a ROS_DOMAIN_ID of its own. Said once; "
            "the count comes at shutdown"))

    @property
    def others(self) -> int:
        """Commands of other controllers dropped."""
        return sum(self.dropped.values())

    def report(self) -> str:
        """The commands of other controllers dropped, for the log at shutdown."""
        names = ", ".join(f"{controller_text(c)}: {n}" for c, n in sorted(self.dropped.items()))
        return f"{self.others} of other controllers dropped" + (f" ({names})" if names else "")


class Verdict(enum.Enum):
    """What a plant makes of a command's run id and seq."""

    TAKEN = "taken"
    FOREIGN = "foreign"  # another run's (another graph on the domain)
    OTHER = "other controller"  # of the run, from another than its first controller
    STALE = "stale"  # answers a sample older than command_timeout, or than the one in force
    FUTURE = "future"  # answers a sample not yet published


class FreshCommands:
    """The commands a realtime plant takes: those of its run (run_id) from the run's
    first controller (FirstController) that answer one of its own samples published
    within command_timeout, and none older than the one in force. So a late queue cannot
    refresh the command timeout with old commands, nor a second graph on the domain or
    a second controller drive the rig. Counts what it drops, by kind.

    The window is in samples: a command answering seq j is taken at newest seq n if
    n - window <= j <= n, window = ceil(command_timeout / dt)."""

    __slots__ = ("run_id", "dt", "window", "last", "foreign", "stale", "future",
                 "controllers")

    def __init__(self, run_id: int, dt: float, command_timeout: float):
        self.run_id = int(run_id)
        self.dt = float(dt)
        self.window = 0
        self.set_timeout(command_timeout)
        self.last = -1  # the seq of the command in force
        self.foreign = self.stale = self.future = 0
        self.controllers = FirstController(run_id)

    def set_timeout(self, command_timeout: float) -> None:
        self.window = max(1, math.ceil(command_timeout / self.dt - 1e-9))

    def check(self, run_id: int, seq: int, newest: int, controller: str = "") -> Verdict:
        """The verdict on a command of run run_id from `controller` answering seq, the
        plant's newest published sample being newest (-1: none yet); a TAKEN one is in
        force."""
        return self.take(run_id, seq, newest, controller)[0]

    def take(self, run_id: int, seq: int, newest: int, controller: str = ""
             ) -> tuple[Verdict, Note | None]:
        """check(), with what FirstController says of the command (None: nothing)."""
        if run_id != self.run_id:
            self.foreign += 1
            return Verdict.FOREIGN, None
        admitted, note = self.controllers.admit(controller)
        if not admitted:
            return Verdict.OTHER, note
        return self._fresh(seq, newest), note

    def _fresh(self, seq: int, newest: int) -> Verdict:
        if seq > newest:
            self.future += 1
            return Verdict.FUTURE
        if seq < self.last or newest - seq > self.window:
            self.stale += 1
            return Verdict.STALE
        self.last = seq
        return Verdict.TAKEN

    def restart(self) -> None:
        """The plant's count starts over (nothing in force)."""
        self.last = -1

    def dropped_message(self, verdict: Verdict, run_id: int, seq: int, newest: int,
                        timeout: float) -> str:
        """What the plant says of a command it dropped."""
        if verdict is Verdict.FOREIGN:
            return (f"dropped Voltages of run {run_id:08x} (this plant's run is "
                    f"{self.run_id:08x}): another graph on this ROS domain? "
                    f"({self.foreign} dropped so far; give each graph a ROS_DOMAIN_ID of "
                    "its own)")
        if verdict is Verdict.FUTURE:
            return (f"dropped Voltages seq {seq}: this plant has published up to seq "
                    f"{newest} only ({self.future} such so far)")
        return (f"dropped Voltages seq {seq}: stale, the newest sample is seq {newest} and "
                f"commands older than command_timeout {timeout:g} s ({self.window} samples) "
                f"or than the one in force (seq {self.last}) are not taken "
                f"({self.stale} stale so far)")
