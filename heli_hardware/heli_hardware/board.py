"""The HIL board adapter, without ROS: Quanser's HIL SDK (`quanser.hardware`, imported
only when a real board is asked for) behind `HilBoard`, the thin layer the bridge
drives: open, zero the encoders, start the encoder task, read the counts of each
sample, write the two motor voltages, reload the board's watchdog, close.

API facts relied on (Quanser's own example qube_servo2_usb_control_example.py and the
SDK's hil.py docstrings; docs.quanser.com/hil_sdk/documentation):
- `HIL()` then `card.open(card_type, card_identifier)`; `card.close()` always, or the
  next open of that board fails.
- Channel arrays `array('I', ...)`, counts `array('i', ...)`, voltages `array('d', ...)`;
  `set_encoder_counts(channels, n, counts)`, `read_encoder(channels, n, counts)`,
  `write_analog(channels, n, volts)`.
- `task = task_create_encoder_reader(samples_in_buffer, channels, n)`,
  `task_start(task, Clock.HARDWARE_CLOCK_0, frequency, num_samples)`;
  `task_read_encoder(task, 1, counts)` blocks until the next sample and returns the
  number read (0 once the task is stopped); a task buffer that overflows makes the next
  read fail; `task_stop(task)`, `task_delete(task)`.
- `watchdog_set_analog_expiration_state`, `watchdog_set_digital_expiration_state`
  (Q8-series: analog 0 V needs the digital outputs tristate too), `watchdog_start(s)`,
  `watchdog_reload()` each sample, `watchdog_is_expired()` at shutdown, `watchdog_stop()`;
  `watchdog_clear()` clears an expired one (heli doctor's check).
- Errors are `HILError` with `get_error_message()`.
"""

from __future__ import annotations

import math
import threading
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

SDK_MODULE = "quanser.hardware"
SOFTWARE_CLOCK = "software"


# -- the SDK, imported lazily ----------------------------------------------------------

class SdkMissing(RuntimeError):
    """Quanser's Python HIL SDK cannot be imported; the message says what to install."""


def sdk_missing_message(board_type: str, err: BaseException) -> str:
    return (
        f"board_type={board_type!r} needs Quanser's Python HIL SDK (module {SDK_MODULE}), "
        f"which cannot be loaded here ({type(err).__name__}: {err}). Install the Quanser HIL "
        "SDK from Quanser (github.com/quanser for Linux and macOS; with QUARC or the Quanser "
        "SDK on Windows) together with its Python package `quanser`, into this Python; it "
        "is not on PyPI. Without a rig, run the simulator instead: "
        "`heli run heli_plant sim` (or `ros2 run heli_plant sim`); to try the bridge "
        "itself, `-p board_type:=emulated`.")


def load_sdk(board_type: str) -> SimpleNamespace:
    """quanser.hardware's HIL, HILError, Clock and DigitalState, or SdkMissing. The SDK
    loads its C library (libhil) on import, so a missing library shows up here too."""
    try:
        from quanser.hardware import HIL, Clock, DigitalState, HILError
    except (ImportError, OSError) as err:
        raise SdkMissing(sdk_missing_message(board_type, err)) from None
    return SimpleNamespace(HIL=HIL, HILError=HILError, Clock=Clock, DigitalState=DigitalState)


def error_text(err: BaseException) -> str:
    """A HIL error's own message (get_error_message), else str(err)."""
    get = getattr(err, "get_error_message", None)
    if get is not None:
        try:
            code = getattr(err, "error_code", "?")
            return f"{get()} (HIL error {code})"
        except Exception:  # the SDK could not look the message up: keep the code
            pass
    return str(err) or type(err).__name__


# -- the board -----------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class BoardConfig:
    """What the bridge asks of the board (parameters of the bridge node); rate_hz, the
    rig's sample rate, has no default here: it comes from the rig file."""

    rate_hz: float
    board_type: str = "q8_usb"
    identifier: str = "0"
    encoder_channels: tuple[int, int, int] = (0, 1, 2)  # pitch, elevation, travel
    analog_channels: tuple[int, int] = (0, 1)  # front motor, back motor
    clock: str = "HARDWARE_CLOCK_0"  # a quanser.hardware.Clock name, or "software"
    buffer_seconds: float = 0.5
    reset_encoders: bool = True
    watchdog_timeout: float = 0.0  # s, 0: board watchdog off
    watchdog_digital_channels: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if len(self.encoder_channels) != 3 or len(set(self.encoder_channels)) != 3 or any(
                c < 0 for c in self.encoder_channels):
            raise ValueError(f"encoder_channels={list(self.encoder_channels)} must be three "
                             "distinct channel numbers >= 0 (pitch, elevation, travel)")
        if len(self.analog_channels) != 2 or len(set(self.analog_channels)) != 2 or any(
                c < 0 for c in self.analog_channels):
            raise ValueError(f"analog_channels={list(self.analog_channels)} must be two "
                             "distinct channel numbers >= 0 (front motor, back motor)")
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz={self.rate_hz} must be > 0")
        if self.watchdog_timeout < 0:
            raise ValueError(f"board_watchdog={self.watchdog_timeout} must be >= 0 s (0: off)")

    @property
    def samples_in_buffer(self) -> int:
        return max(2, math.ceil(self.buffer_seconds * self.rate_hz))


class BoardStopped(Exception):
    """The sample task stopped (task_read_encoder read no sample): the loop ends."""


class HilBoard:
    """The thin layer over an opened HIL card (quanser.hardware.HIL or the emulated one):
    zero the encoders, read them once per sample (hardware-timed task, or software
    timing where the SDK or the clock setting has no task), write the two motor
    voltages, and shut down in an order that always leaves 0 V and a closed board."""

    def __init__(self, card, config: BoardConfig, clocks=None, errors=(Exception,),
                 infinite: int | None = None, tristate: int = 2):
        self.card = card
        self.config = config
        self.errors = errors
        self._clocks = clocks
        # Run until task_stop: HIL.INFINITE where the SDK has it, else 2**31 - 1 samples
        # (49 days at 500 Hz; fits num_samples whether the binding takes it signed or not).
        self._infinite = infinite if infinite is not None else getattr(card, "INFINITE",
                                                                       2**31 - 1)
        self._enc = array("I", config.encoder_channels)
        self._ana = array("I", config.analog_channels)
        self._counts = array("i", [0, 0, 0])
        self._volts = array("d", [0.0, 0.0])
        self._task = None
        self._lock = threading.Lock()
        self._closed = False
        self._next = None
        self.hardware_timed = False
        self.last_written = (0.0, 0.0)
        self._tristate = int(tristate)  # t_digital_state DIGITAL_STATE_TRISTATE
        self.nonfinite_refused = 0
        self.overruns = 0
        #: The board's watchdog expired: it holds the outputs at their expiration state
        #: (0 V) and refuses writes until cleared; shutdown leaves them so.
        self.watchdog_expired = False

    @classmethod
    def open_quanser(cls, config: BoardConfig) -> HilBoard:
        """Open the real board through Quanser's SDK (SdkMissing if it is not there)."""
        sdk = load_sdk(config.board_type)
        card = sdk.HIL()
        try:
            card.open(config.board_type, config.identifier)
        except sdk.HILError as err:
            raise RuntimeError(
                f"cannot open HIL board {config.board_type!r} {config.identifier!r}: "
                f"{error_text(err)}. Is it plugged in and powered, and not held by another "
                "process (a QUARC model, another bridge)?") from None
        return cls(card, config, clocks=sdk.Clock, errors=(sdk.HILError,),
                   infinite=getattr(sdk.HIL, "INFINITE", 2**31 - 1),
                   tristate=getattr(sdk.DigitalState, "TRISTATE", 2))

    # -- start --------------------------------------------------------------------------

    def start(self) -> None:
        """0 V out, encoders zeroed (rig at rest on its lower stop), board watchdog armed,
        then the encoder task started at rate_hz."""
        c, cfg = self.card, self.config
        self.write(0.0, 0.0)
        if cfg.reset_encoders:
            c.set_encoder_counts(self._enc, 3, array("i", [0, 0, 0]))
        if cfg.watchdog_timeout > 0:
            self.arm_watchdog(cfg.watchdog_timeout)
        if cfg.clock != SOFTWARE_CLOCK and hasattr(c, "task_create_encoder_reader"):
            clock = getattr(self._clocks, cfg.clock, None) if self._clocks is not None else None
            if clock is None:
                raise ValueError(f"clock={cfg.clock!r} is not a clock of this SDK; use e.g. "
                                 f"HARDWARE_CLOCK_0, SYSTEM_CLOCK_1 or {SOFTWARE_CLOCK!r}")
            self._task = c.task_create_encoder_reader(cfg.samples_in_buffer, self._enc, 3)
            c.task_start(self._task, clock, float(cfg.rate_hz), self._infinite)
            self.hardware_timed = True
        else:
            self._next = time.monotonic()

    def arm_watchdog(self, timeout: float) -> None:
        """The board's watchdog started: not reloaded within timeout s, it puts the motors
        at 0 V (with the watchdog digital channels tristate, as the Q8 series needs)."""
        c = self.card
        c.watchdog_set_analog_expiration_state(self._ana, 2, array("d", [0.0, 0.0]))
        digital = self.config.watchdog_digital_channels
        if digital:
            c.watchdog_set_digital_expiration_state(
                array("I", digital), len(digital), array("i", [self._tristate] * len(digital)))
        c.watchdog_start(timeout)

    def peek_counts(self) -> tuple[int, int, int]:
        """The encoder counts now, by an immediate read (before the task starts)."""
        self.card.read_encoder(self._enc, 3, self._counts)
        return (self._counts[0], self._counts[1], self._counts[2])

    # -- per sample ---------------------------------------------------------------------

    def read_counts(self) -> tuple[int, int, int]:
        """The encoder counts of the next sample, blocking until it is due."""
        c = self.card
        if self.hardware_timed:
            if c.task_read_encoder(self._task, 1, self._counts) < 1:
                raise BoardStopped("encoder task stopped")
        else:
            dt = 1.0 / self.config.rate_hz
            now = time.monotonic()
            if self._next > now:
                time.sleep(self._next - now)
            elif now - self._next > dt:
                self.overruns += 1
                self._next = now  # late by more than a sample: resynchronize
            self._next += dt
            c.read_encoder(self._enc, 3, self._counts)
        if self.config.watchdog_timeout > 0:
            if not c.watchdog_reload():
                self.watchdog_expired = True
                raise RuntimeError(f"the board's watchdog expired (no sample within "
                                   f"{self.config.watchdog_timeout:g} s): outputs went to 0 V")
        return (self._counts[0], self._counts[1], self._counts[2])

    def write(self, v_f: float, v_b: float) -> tuple[float, float]:
        """Write V_f, V_b to the analog outputs; non-finite values are never written
        (0 V instead). Returns what was written. A closed board is not touched."""
        if not (math.isfinite(v_f) and math.isfinite(v_b)):
            self.nonfinite_refused += 1
            v_f, v_b = 0.0, 0.0
        with self._lock:
            if self._closed:
                return self.last_written
            self._volts[0], self._volts[1] = v_f, v_b
            self.card.write_analog(self._ana, 2, self._volts)
            self.last_written = (float(v_f), float(v_b))
        return self.last_written

    # -- shutdown -------------------------------------------------------------------------

    def stop_task(self) -> None:
        """Stop the sample task (a blocked task_read_encoder returns)."""
        if self._task is not None:
            try:
                self.card.task_stop(self._task)
            except self.errors:
                pass

    def shutdown(self) -> list[str]:
        """0 V on both motors, task stopped and deleted, watchdog stopped, board closed:
        every step tried even if one fails; close always runs. Returns the failures."""
        problems = []
        with self._lock:
            if self._closed:
                return problems
            steps: list[tuple[str, Callable[[], object]]] = []
            if self.config.watchdog_timeout > 0 and not self.watchdog_expired:
                # It may have expired since the last sample (a slow shutdown): ask.
                try:
                    self.watchdog_expired = bool(self.card.watchdog_is_expired())
                except Exception:
                    pass  # cannot tell: write 0 V, and say if the board refuses
            if self.watchdog_expired:
                # The board already holds 0 V (the expiration state) and refuses writes;
                # clearing the watchdog to write the same 0 V would re-arm the outputs.
                self.last_written = (0.0, 0.0)
            else:
                steps.append(("write 0 V", lambda: self.card.write_analog(
                    self._ana, 2, array("d", [0.0, 0.0]))))
            if self._task is not None:
                task = self._task
                steps += [("stop the encoder task", lambda: self.card.task_stop(task)),
                          ("delete the encoder task", lambda: self.card.task_delete(task))]
            if self.config.watchdog_timeout > 0:
                steps.append(("stop the watchdog", self.card.watchdog_stop))
            try:
                for what, step in steps:
                    try:
                        step()
                        if what == "write 0 V":
                            self.last_written = (0.0, 0.0)
                    except Exception as err:
                        problems.append(f"{what}: {error_text(err)}")
            finally:
                self._task = None
                self._closed = True
                try:
                    self.card.close()
                except Exception as err:
                    problems.append(f"close the board: {error_text(err)}")
        return problems

    @property
    def closed(self) -> bool:
        return self._closed


