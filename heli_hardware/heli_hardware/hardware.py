"""The real rig one sample at a time, without ROS: the body of the bridge's sample loop
over a HilBoard, as SimulatedRig is the simulator's. Per sample: read the encoder counts
(blocking until the sample is due), turn them into angles with the rig's encoders and
into rates with its filtered derivative, check them against the mechanical range, and
write the guard's voltages for the next sample. And open_board: the board the bridge's
parameters name, Quanser's or the emulated one; take_off: its task started, once the rig
is at rest on its stop.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from heli_hardware.board import SOFTWARE_CLOCK, BoardConfig, HilBoard, error_text
from heli_hardware.emulated import EMULATED, open_emulated_board
from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES, Rig
from heli_plant.rate_filter import FilteredDerivative
from heli_plant.safety import EncoderFault, MotorGuard


@dataclass(frozen=True)
class BoardSample:
    """Sample k as the bridge publishes it, and what the guard made of it."""

    seq: int
    stamp_ns: int  # t_0 + k dt on a hardware-timed board (its clock), else when read
    angles: tuple[float, float, float]  # pitch, elevation, travel
    rates: tuple[float, float, float]  # their filtered derivatives
    v_f: float  # written over the sample before this one (after saturation)
    v_b: float
    fault: EncoderFault | None  # the encoder fault this sample latched (once)
    state: str  # the guard's state after this sample (MotorGuard.WAITING, ...)
    previous_state: str  # and before it


class HardwareRig:
    """The rig behind a started board. sample() reads sample k and writes the voltages
    for k + 1: seq counts from 0 at the board task's start, and v_f, v_b of sample k
    are what was written after sample k - 1 (0 V before the first).

    clock_ns: the time stamps come from (the node's clock); monotonic: the clock of the
    guard's command time-out.
    """

    def __init__(self, board: HilBoard, encoders: Encoders, guard: MotorGuard,
                 rate_filter_bandwidth: float, clock_ns: Callable[[], int],
                 monotonic: Callable[[], float] = time.monotonic):
        self.board = board
        self.encoders = encoders
        self.guard = guard
        self.dt = 1.0 / board.config.rate_hz
        self._dt_ns = round(self.dt * 1e9)
        self._bandwidth = rate_filter_bandwidth
        self._clock_ns = clock_ns
        self._monotonic = monotonic
        self._rates: FilteredDerivative | None = None
        self._applied = (0.0, 0.0)
        self._t0_ns: int | None = None
        self.state = guard.WAITING
        self.seq = 0  # samples read

    def sample(self) -> BoardSample:
        """The next sample (blocks until the board delivers it); its voltages written.
        Raises what the board raises (BoardStopped once the task is stopped)."""
        board, guard = self.board, self.guard
        counts = board.read_counts()
        now_ns = self._clock_ns()
        if self._t0_ns is None:
            self._t0_ns = now_ns
        angles = self.encoders.angles(counts)
        if self._rates is None:
            self._rates = FilteredDerivative(self._bandwidth, self.dt, angles)
            rates = self._rates.rates
        else:
            rates = self._rates.update(angles)
        fault = guard.check(angles, counts)
        now = self._monotonic()
        board.write(*guard.output(now))
        previous, self.state = self.state, guard.state(now)
        k = self.seq
        stamp_ns = self._t0_ns + k * self._dt_ns if board.hardware_timed else now_ns
        sample = BoardSample(k, stamp_ns, angles, rates, *self._applied, fault, self.state,
                             previous)
        self._applied = board.last_written
        self.seq = k + 1
        return sample


#: s between the two looks at the encoders before take-off; rad an angle may move
#: meanwhile and still be at rest (a few counts of jitter).
REST_LOOK = 0.2
REST_TOLERANCE = 0.01
#: rad: without reset_encoders, how far the elevation may be from the stop, and the
#: pitch from level, at take-off.
STOP_TOLERANCE = 0.05
LEVEL_TOLERANCE = 0.1


def rest_problem(first: Sequence[int], second: Sequence[int], encoders: Encoders,
                 reset_encoders: bool) -> str | None:
    """What keeps the rig from taking off, from two encoder reads REST_LOOK s apart: an
    angle that moved (not at rest); without reset_encoders also an elevation off the
    stop (the encoders' zero) or a pitch off level. None: at rest on its stop."""
    a, b = encoders.angles(first), encoders.angles(second)
    moved = [f"{name} moved {y - x:+.3f} rad in {REST_LOOK:g} s"
             for name, x, y in zip(ANGLE_NAMES, a, b) if abs(y - x) > REST_TOLERANCE]
    if moved:
        return ", ".join(moved) + ": the rig is not at rest"
    if reset_encoders:
        return None  # zeroed here: the stop by definition
    pitch, elevation, _ = b
    stop = encoders.elevation.zero
    wrong = []
    if abs(elevation - stop) > STOP_TOLERANCE:
        wrong.append(f"elevation {elevation:.3f} rad is {elevation - stop:+.3f} rad from "
                     f"the stop ({stop:.3f} rad)")
    if abs(pitch) > LEVEL_TOLERANCE:
        wrong.append(f"pitch {pitch:+.3f} rad is not level (within {LEVEL_TOLERANCE:g})")
    return ", ".join(wrong) + ": the rig is not on its lower stop" if wrong else None


def rest_problem_now(board: HilBoard, encoders: Encoders, reset_encoders: bool,
                     sleep: Callable[[float], None] = time.sleep) -> str | None:
    """rest_problem of two encoder reads of the board REST_LOOK s apart, motors at 0 V
    (before the board's task starts)."""
    first = board.peek_counts()
    sleep(REST_LOOK)
    return rest_problem(first, board.peek_counts(), encoders, reset_encoders)


class NotAtRest(RuntimeError):
    """The rig is not at rest on its lower stop: no take-off."""


def take_off(board: HilBoard, config: BoardConfig, encoders: Encoders, rest_check: bool
             ) -> str | None:
    """Start the board's sample task (the board config names), after the rest check
    (rest_problem_now) when rest_check. None once it runs; else what kept it from
    starting, the board then shut down (0 V, closed)."""
    try:
        problem = (rest_problem_now(board, encoders, config.reset_encoders)
                   if rest_check else None)
        if problem is not None:
            raise NotAtRest(f"{problem}; start with the rig at rest on its lower "
                            "elevation stop, head level")
        board.start()
    except Exception as err:
        problems = board.shutdown()
        what = "did not take off" if isinstance(err, NotAtRest) else "did not start"
        return (f"{config.board_type} board {config.identifier!r} {what}: {error_text(err)}"
                + (f"; while closing: {'; '.join(problems)}" if problems else "")
                + "; motors at 0 V, board closed")
    return None


def started_text(board: HilBoard, config: BoardConfig, run: str) -> str:
    """What the bridge says once the board's task runs, of run `run` (its text)."""
    timing = f"hardware-timed ({config.clock})" if board.hardware_timed else "software-timed"
    return (f"{config.board_type} board {config.identifier!r}: {timing} at "
            f"{config.rate_hz:g} Hz, encoders {list(config.encoder_channels)} (pitch, "
            f"elevation, travel), motors on analog {list(config.analog_channels)}, run {run}")


def open_board(config: BoardConfig, rig: Rig, encoders: Encoders, *,
               initial_state: Sequence[float] = (0.0,) * 6, v_s0: float | None = None,
               record_path: str = "") -> HilBoard:
    """The board config names, opened: Quanser's, or for board_type "emulated" the rig
    (with the emulated rig's true hover voltage v_s0) behind an emulated board, starting
    from initial_state (all zero: at rest on its lower stop), its record written to
    record_path at close. Raises ValueError for a configuration that cannot work,
    SdkMissing without Quanser's SDK, RuntimeError for a board that does not open."""
    if config.board_type == EMULATED:
        initial = [float(v) for v in initial_state]
        if len(initial) != 6:
            raise ValueError(f"emulated.initial_state={initial} must be six numbers "
                             "[p, p_dot, e, e_dot, travel, travel_rate]")
        try:
            return open_emulated_board(
                config, rig if v_s0 is None else rig.with_params(v_s0=float(v_s0)),
                encoders=encoders, initial_state=initial if any(initial) else None,
                record_path=str(record_path))
        except Exception as err:
            raise ValueError(f"emulated board: {error_text(err)}") from None
    if config.clock != SOFTWARE_CLOCK and not config.clock.isidentifier():
        raise ValueError(f"clock={config.clock!r} must be a quanser.hardware.Clock name "
                         f"(HARDWARE_CLOCK_0) or {SOFTWARE_CLOCK!r}")
    return HilBoard.open_quanser(config)
