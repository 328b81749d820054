"""The emulated board, without ROS: a stand-in for `quanser.hardware.HIL` backed by the
simulated rig, with encoder counts, in real time, so the bridge and the whole stack run
without hardware (`board_type: emulated`, and the tests)."""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from types import SimpleNamespace

from heli_hardware.board import BoardConfig, HilBoard
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES, ANGLE_STATES, Rig
from heli_plant.plant import SimulatedRig, apply_stops

EMULATED = "emulated"


class EmulatedHILError(Exception):
    """What HILError is to the real SDK: an error code and get_error_message()."""

    def __init__(self, error_code: int, message: str):
        super().__init__(message)
        self.error_code = error_code
        self._message = message

    def get_error_message(self) -> str:
        return self._message


EmulatedClock = SimpleNamespace(SYSTEM_CLOCK_1=-1, HARDWARE_CLOCK_0=0, HARDWARE_CLOCK_1=1)


class EmulatedHIL:
    """A stand-in for quanser.hardware.HIL with the methods the bridge calls, under the
    same names and arguments, wired to a simulated rig: encoder channels count the rig's
    angles (with the counts per rev and signs of `encoders`, each zeroed where its angle
    was at open or set_encoder_counts), analog outputs drive the front and back motors
    (zero-order hold), and a started encoder task delivers sample k at t_start + k/f of
    the monotonic clock, as the board's clock would (realtime=False: at once, for fast
    tests). The rig rests on the model's lower elevation stop (the rig file's
    elevation_limits_deg), the simulator's: a bridge that zeroes the encoders there
    reads the true angles to within a count.

    Test hooks: inject_read_error(after), inject_count_jump(channel, counts),
    move_by_hand(angle, radians) (a person moving the rig, motors off); and the
    record of what reached the outputs (writes, nonfinite_writes, max_abs_written,
    last_analog, events), written as JSON to record_path on close.
    """

    INFINITE = -1
    HELD_SAMPLES = 20000
    _open_boards: set[str] = set()
    _registry_lock = threading.Lock()

    def __init__(self, rig: Rig, *, encoder_channels: Sequence[int] = (0, 1, 2),
                 encoders: Encoders | None = None,
                 analog_channels: Sequence[int] = (0, 1),
                 initial_state: Sequence[float] | None = None,
                 realtime: bool = True, record_path: str = ""):
        self.rig = rig
        e_rest = rig.params.elevation_limits[0]
        x0 = list(initial_state) if initial_state is not None else [0.0, 0.0, e_rest, 0.0, 0.0, 0.0]
        self._plant = SimulatedRig(rig, x0, quantize=False)
        self.encoder_channels = tuple(encoder_channels)
        encoders = encoders if encoders is not None else Encoders.of_rig(rig)
        # Channel -> (index of its angle in the state, its encoder, zeroed at open).
        self._wiring = {ch: (idx, encoder) for ch, idx, encoder
                        in zip(self.encoder_channels, ANGLE_STATES, encoders)}
        self._count0 = {ch: 0 for ch in self.encoder_channels}  # the count at the zero
        self.analog_channels = tuple(analog_channels)
        self.realtime = realtime
        self.record_path = record_path
        self._name: str | None = None
        self._outputs = {ch: 0.0 for ch in self.analog_channels}
        self._task_open = False
        self._task_running = False
        self._t0 = 0.0
        self._k = 0
        self._buffer = 0
        self._read_error_after: int | None = None
        self._stall = 0.0
        self._jump = {ch: 0 for ch in self.encoder_channels}
        self._watchdog: dict | None = None
        self._held: deque = deque(maxlen=self.HELD_SAMPLES)
        self.writes = 0
        self.nonfinite_writes = 0
        self.max_abs_written = 0.0
        self.last_analog = [0.0] * len(self.analog_channels)
        self.events: list[str] = []
        self.closed = False

    # -- life cycle -----------------------------------------------------------------------

    def open(self, card_type: str, card_identifier: str) -> None:
        name = f"{card_type}/{card_identifier}"
        with self._registry_lock:
            if name in self._open_boards:
                raise EmulatedHILError(-1, f"emulated board {name} is already open (a board "
                                           "left open refuses the next open)")
            self._open_boards.add(name)
        self._name = name
        self.closed = False
        self._zero_here()
        self.events.append("open")

    def is_valid(self) -> bool:
        return self._name is not None

    def close(self) -> None:
        if self._name is None:
            return
        with self._registry_lock:
            self._open_boards.discard(self._name)
        self._name = None
        self.closed = True
        self.events.append("close")
        if self.record_path:
            with open(self.record_path, "w") as f:
                json.dump(self.record(), f)

    def record(self) -> dict:
        return {"events": self.events, "writes": self.writes,
                "nonfinite_writes": self.nonfinite_writes,
                "max_abs_written": self.max_abs_written, "last_analog": self.last_analog,
                "closed": self.closed, "state": list(self._plant.x)}

    # -- immediate I/O ------------------------------------------------------------------------

    def set_encoder_counts(self, channels, num_channels, buffer) -> None:
        self._check_open()
        for i in range(num_channels):
            ch = channels[i]
            self._zero(ch, int(buffer[i]))
            self._jump[ch] = 0
        self.events.append("set_encoder_counts")

    def read_encoder(self, channels, num_channels, buffer) -> None:
        self._check_open()
        if not self._task_running:
            self._advance_to(self._now())
        self._fill(channels, num_channels, buffer)

    def write_analog(self, channels, num_channels, buffer) -> None:
        self._check_open()
        self._watchdog_check()
        if self._watchdog and self._watchdog["expired"]:
            raise EmulatedHILError(-2, "watchdog expired: outputs are protected until "
                                       "watchdog_clear")
        if not self._task_running:
            self._advance_to(self._now())
        for i in range(num_channels):
            ch, v = channels[i], float(buffer[i])
            if ch not in self._outputs:
                raise EmulatedHILError(-3, f"analog output channel {ch} is not wired "
                                           f"(wired: {list(self.analog_channels)})")
            if not math.isfinite(v):
                self.nonfinite_writes += 1
            else:
                self.max_abs_written = max(self.max_abs_written, abs(v))
            self._outputs[ch] = v
        self.writes += 1
        self.last_analog = [self._outputs[ch] for ch in self.analog_channels]

    # -- tasks ------------------------------------------------------------------------------

    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):
        self._check_open()
        self._task_channels = [channels[i] for i in range(num_channels)]
        self._buffer = int(samples_in_buffer)
        self._task_open = True
        self.events.append("task_create_encoder_reader")
        return "emulated-encoder-task"

    def task_start(self, task, clock, frequency, num_samples) -> None:
        self._check_open()
        if not self._task_open:
            raise EmulatedHILError(-4, "task_start on a task that was not created")
        self._advance_to(self._now())
        if abs(self._plant.dt - 1.0 / frequency) > 1e-12:
            self._plant = SimulatedRig(self.rig, self._plant.x, dt=1.0 / frequency, quantize=False)
        self._t0 = self._now()
        self._k = 0
        self._task_running = True
        self.events.append(f"task_start {frequency:g} Hz")

    def task_read_encoder(self, task, num_samples, buffer) -> int:
        self._check_open()
        if self._stall:
            stall, self._stall = self._stall, 0.0
            time.sleep(stall)
        if self._read_error_after is not None:
            if self._read_error_after <= 0:
                raise EmulatedHILError(-5, "emulated loss of communication with the board")
            self._read_error_after -= 1
        for n in range(num_samples):
            if not self._task_running:
                return n
            due = self._t0 + self._k * self._plant.dt
            now = self._now()
            if self.realtime:
                if due > now:
                    time.sleep(due - now)
                elif (now - due) / self._plant.dt > self._buffer:
                    raise EmulatedHILError(-6, f"task buffer overflow: the reader fell "
                                               f"{(now - due) * 1e3:.0f} ms behind")
            if self._k > 0:
                self._plant.step(*self._motor_sum_difference())
            self._held.append(tuple(self._outputs[ch] for ch in self.analog_channels))
            self._k += 1
            self._fill(self._task_channels, len(self._task_channels), buffer, offset=3 * n)
        return num_samples

    def task_stop(self, task) -> None:
        self._task_running = False
        self._t_phys = self._now()  # immediate-mode physics goes on from here
        self.events.append("task_stop")

    def task_delete(self, task) -> None:
        self._task_running = False
        self._task_open = False
        self.events.append("task_delete")

    # -- watchdog ---------------------------------------------------------------------------

    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages) -> None:
        self._expire_analog = {channels[i]: float(voltages[i]) for i in range(num_channels)}

    def watchdog_set_digital_expiration_state(self, channels, num_channels, states) -> None:
        pass  # no digital outputs on the emulated board

    def watchdog_start(self, timeout) -> None:
        self._watchdog = {"timeout": float(timeout), "last": self._now(), "expired": False}

    def watchdog_reload(self) -> bool:
        self._watchdog_check()
        if self._watchdog is None or self._watchdog["expired"]:
            return False
        self._watchdog["last"] = self._now()
        return True

    def watchdog_stop(self) -> None:
        self._watchdog = None

    def watchdog_is_expired(self) -> bool:
        self._watchdog_check()
        return bool(self._watchdog and self._watchdog["expired"])

    def watchdog_clear(self) -> None:
        if self._watchdog is not None:
            self._watchdog["expired"] = False
            self._watchdog["last"] = self._now()

    # -- test hooks ------------------------------------------------------------------------------

    def inject_read_error(self, after: int) -> None:
        """task_read_encoder fails (as on a lost USB link) after this many more reads."""
        self._read_error_after = int(after)

    def inject_stall(self, seconds: float) -> None:
        """The next task_read_encoder blocks this long first (a bridge process that
        stalls: nobody reloads the watchdog meanwhile)."""
        self._stall = float(seconds)

    def inject_count_jump(self, channel: int, counts: int) -> None:
        """Encoder channel miscounts by this many counts from now on (a slipping disk)."""
        self._jump[channel] += int(counts)

    def move_by_hand(self, angle: str, radians: float) -> None:
        """A person moves the rig: `angle` (pitch, elevation, travel) by this much, then
        holds it still there (its rate 0), the stops as the rig's."""
        try:
            idx = ANGLE_STATES[ANGLE_NAMES.index(angle)]
        except ValueError:
            raise ValueError(f"angle={angle!r} must be one of {', '.join(ANGLE_NAMES)}") from None
        x = self._plant.x
        x[idx] += float(radians)
        x[idx + 1] = 0.0
        apply_stops(x, self._plant.pitch_limits, self._plant.elevation_limits)
        self.events.append(f"moved by hand: {angle} {float(radians):+g} rad")

    def held(self, k: int) -> tuple[float, ...]:
        """The analog outputs (front, back) held over the sample before task sample k
        (the last HELD_SAMPLES samples are kept)."""
        first = self._k - len(self._held)
        if not first <= k < self._k:
            raise IndexError(f"sample {k} is not among the kept samples [{first}, {self._k})")
        return self._held[k - first]

    @property
    def samples_read(self) -> int:
        """Samples the encoder task has delivered since task_start."""
        return self._k

    @property
    def state(self) -> tuple[float, ...]:
        """The emulated rig's true state [p, p_dot, e, e_dot, travel, travel_rate]."""
        return tuple(self._plant.x)

    # -- inside -------------------------------------------------------------------------------

    def _now(self) -> float:
        if self.realtime:
            return time.monotonic()
        return self._t0 + self._k * self._plant.dt  # virtual time: only samples advance it

    def _check_open(self) -> None:
        if self._name is None:
            raise EmulatedHILError(-7, "the emulated board is not open")

    def _wire(self, ch):
        try:
            return self._wiring[ch]
        except KeyError:
            raise EmulatedHILError(-3, f"encoder channel {ch} is not wired "
                                       f"(wired: {list(self.encoder_channels)})") from None

    def _zero(self, ch, counts: int) -> None:
        """Encoder channel ch reads counts where its angle is now."""
        idx, encoder = self._wire(ch)
        self._wiring[ch] = (idx, replace(encoder, zero=self._plant.x[idx]))
        self._count0[ch] = counts

    def _zero_here(self) -> None:
        for ch in self._wiring:
            self._zero(ch, 0)

    def _fill(self, channels, num_channels, buffer, offset: int = 0) -> None:
        for i in range(num_channels):
            ch = channels[i]
            idx, encoder = self._wire(ch)
            counts = self._count0[ch] + encoder.counts(self._plant.x[idx])
            buffer[offset + i] = counts + self._jump[ch]

    def _motor_sum_difference(self) -> tuple[float, float]:
        self._watchdog_check()
        v_f = self._outputs[self.analog_channels[0]]
        v_b = self._outputs[self.analog_channels[1]]
        if not (math.isfinite(v_f) and math.isfinite(v_b)):
            v_f = v_b = 0.0  # an amplifier given garbage: the emulation keeps integrating
        return v_f + v_b, v_f - v_b

    def _advance_to(self, t: float) -> None:
        """Immediate-mode physics: step the rig up to time t (no task running)."""
        if not self.realtime:
            return
        last = getattr(self, "_t_phys", None)
        if last is None:
            self._t_phys = t
            return
        while self._t_phys + self._plant.dt <= t:
            self._plant.step(*self._motor_sum_difference())
            self._t_phys += self._plant.dt

    def _watchdog_check(self) -> None:
        w = self._watchdog
        if w is None or w["expired"]:
            return
        if self._now() - w["last"] > w["timeout"]:
            w["expired"] = True
            for ch, v in getattr(self, "_expire_analog", {}).items():
                if ch in self._outputs:
                    self._outputs[ch] = v
            self.last_analog = [self._outputs[ch] for ch in self.analog_channels]
            self.events.append("watchdog expired")


def open_emulated_board(config: BoardConfig, rig: Rig, *, encoders: Encoders,
                        initial_state=None, realtime: bool = True,
                        record_path: str = "") -> HilBoard:
    """An opened emulated board wired as config says (and with the encoders' counts per
    rev and signs), behind the same HilBoard layer."""
    card = EmulatedHIL(rig, encoder_channels=config.encoder_channels, encoders=encoders,
                       analog_channels=config.analog_channels, initial_state=initial_state,
                       realtime=realtime, record_path=record_path)
    card.open(EMULATED, config.identifier)
    return HilBoard(card, config, clocks=EmulatedClock, errors=(EmulatedHILError,),
                    infinite=EmulatedHIL.INFINITE)
