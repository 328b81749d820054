"""`heli doctor --board TYPE:ID`: the rig's board before a flight, a check a line: the
HIL SDK loads, the board opens, its watchdog can be set, expires and is cleared, its
clock keeps the sample rate (encoders read for a short while: the achieved period and
its jitter), and the board closes at 0 V, whatever failed before.

Only 0 V is ever written: the watchdog's expiry holds the outputs at their expiration
state, 0 V, which they already are.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from heli_doctor.doctor import FAIL, OK, WARN, Check
from heli_hardware.board import BoardConfig

#: Seconds the clock check reads the encoder task (after its first sample).
CLOCK_SECONDS = 1.0
#: The achieved mean period may differ from 1/rate by this share before it fails.
PERIOD_TOLERANCE = 0.01
#: Reads later than this many periods (p99) warn: the loop would be late too.
JITTER_WARN_PERIODS = 0.5
#: The watchdog timeout of the check, s, and how long it waits for the expiry.
WATCHDOG_TEST_TIMEOUT = 0.05
SDK_FIX = ("install Quanser's HIL SDK with its Python package `quanser` into this "
           "Python (.venv): from Quanser (github.com/quanser, the HIL SDK for Linux; with "
           "QUARC or the Quanser SDK on Windows), not PyPI; then check "
           "`python -c \"from quanser.hardware import HIL\"` (docs/real-rig.md#what-to-install)")


def parse_board(text: str) -> tuple[str, str]:
    """TYPE:ID (q8_usb:0, emulated) -> (type, identifier; "0" when not given)."""
    kind, _, ident = text.partition(":")
    if not kind or not kind.replace("_", "").isalnum():
        raise ValueError(f"--board {text!r} must be TYPE:ID as Quanser's SDK names the "
                         "board, e.g. q8_usb:0, or emulated")
    return kind, ident or "0"


def check_sdk(kind: str, load: Callable[[str], object]) -> Check:
    """Quanser's SDK imported and its C library loaded (load: heli_hardware.board.load_sdk)."""
    from heli_hardware.board import SdkMissing
    from heli_hardware.emulated import EMULATED

    if kind == EMULATED:
        return Check("board sdk", OK, "the emulated board needs no SDK")
    try:
        load(kind)
    except SdkMissing as err:
        cause = str(err).split("cannot be loaded here (", 1)[-1].split(")", 1)[0]
        return Check("board sdk", FAIL, f"Quanser's HIL SDK (quanser.hardware) does not "
                     f"load: {cause}", SDK_FIX)
    return Check("board sdk", OK, "Quanser's HIL SDK (quanser.hardware) and its libhil load")


def check_open(board_text: str, opener: Callable[[], object]) -> tuple[Check, object | None]:
    """The board opened (opener raises RuntimeError/ValueError with the SDK's reason)."""
    try:
        board = opener()
    except Exception as err:  # the SDK's own words are the finding
        return Check("board open", FAIL, f"board {board_text} did not open: {err}",
                     "is it plugged in and powered, and closed by every other program "
                     "(a QUARC model, another heli up)?"), None
    return Check("board open", OK, f"board {board_text} opened, 0 V on both motors"), board


def check_watchdog(board, sleep: Callable[[float], None] = time.sleep,
                   timeout: float = WATCHDOG_TEST_TIMEOUT) -> Check:
    """The board's watchdog set with 0 V outputs on expiry, reloaded, left to expire
    (it must say so), cleared and stopped: what keeps a killed bridge's motors at 0 V."""
    card = board.card
    fix = ("the board's own watchdog is what puts the motors at 0 V when the bridge dies: "
           "without it fly only with board_watchdog_off in the rig file, on a board that "
           "has none")
    started = False
    try:
        board.arm_watchdog(timeout)
        started = True
        if not card.watchdog_reload():
            return Check("board watchdog", FAIL, "the watchdog expired at its first reload",
                         fix)
        sleep(3 * timeout)
        expired = bool(card.watchdog_is_expired())
        card.watchdog_clear()
        cleared = not bool(card.watchdog_is_expired())
    except Exception as err:
        from heli_hardware.board import error_text

        return Check("board watchdog", FAIL, f"the watchdog could not be set and cleared: "
                     f"{error_text(err)}", fix)
    finally:
        if started:
            try:
                card.watchdog_stop()
            except Exception:  # noqa: S110 - closing the board stops it too
                pass
    if not expired:
        return Check("board watchdog", FAIL, f"the watchdog did not expire {3 * timeout:g} s "
                     f"after its last reload (timeout {timeout:g} s)", fix)
    if not cleared:
        return Check("board watchdog", FAIL, "the watchdog stayed expired after "
                     "watchdog_clear", "reopen the board (unplug it), then run this again")
    return Check("board watchdog", OK, f"set ({timeout:g} s, 0 V on expiry), reloaded, "
                 "expired when not reloaded, cleared and stopped")


def clock_figures(times: list[float], rate_hz: float) -> dict[str, float]:
    """The board clock's period, ms, as the least-squares slope of the read times, s,
    against the sample number (a late read is noise on it, not a slower clock), and
    the jitter the host adds: each read's lateness behind that schedule (the earliest
    read on it), its std, 99th percentile and worst, ms."""
    k = list(range(len(times)))
    fit = statistics.linear_regression(k, times)
    residual = [t - (fit.intercept + fit.slope * i) for i, t in zip(k, times)]
    late = sorted(r - min(residual) for r in residual)
    return {"samples": len(times), "period_ms": 1e3 * fit.slope,
            "std_ms": 1e3 * statistics.pstdev(residual),
            "p99_ms": 1e3 * late[min(len(late) - 1, int(0.99 * len(late)))],
            "max_ms": 1e3 * late[-1]}


def check_clock(board, seconds: float = CLOCK_SECONDS,
                clock: Callable[[], float] = time.monotonic) -> Check:
    """The encoder task started at the rig's rate and read for `seconds`: the achieved
    period must be the rate's (a board clock that keeps it), the jitter says what the
    host adds."""
    from heli_hardware.board import error_text

    cfg = board.config
    n = max(3, int(round(seconds * cfg.rate_hz)))
    try:
        board.start()
        board.read_counts()  # sample 0: the task is running
        times = []
        for _ in range(n):
            board.read_counts()
            times.append(clock())
    except Exception as err:
        return Check("board clock", FAIL, f"the encoder task at {cfg.rate_hz:g} Hz did not run: "
                     f"{error_text(err)}", "check the rig file's clock "
                     "(HARDWARE_CLOCK_0 for the Q8-USB) and rate_hz")
    f = clock_figures(times, cfg.rate_hz)
    timed = "hardware-timed" if board.hardware_timed else "software-timed"
    found = (f"{timed} encoder task at {cfg.rate_hz:g} Hz, {f['samples']} samples: period "
             f"{f['period_ms']:.4f} ms; the host read them late by p99 {f['p99_ms']:.3f} ms, "
             f"worst {f['max_ms']:.3f} ms (std {f['std_ms']:.3f} ms)")
    if abs(f["period_ms"] * cfg.rate_hz / 1e3 - 1.0) > PERIOD_TOLERANCE:
        return Check("board clock", FAIL, found, f"the board does not keep {cfg.rate_hz:g} Hz: "
                     "check rate_hz and clock in the rig file")
    if f["p99_ms"] > JITTER_WARN_PERIODS * 1e3 / cfg.rate_hz:
        return Check("board clock", WARN, found, "the host reads late: close what else "
                     "runs, and fly with --rt (see realtime above)")
    return Check("board clock", OK, found)


def check_close(board) -> Check:
    """The board closed with 0 V written last, whatever came before."""
    problems = board.shutdown()
    v = board.last_written
    if problems or not board.closed or v != (0.0, 0.0):
        return Check("board close", FAIL, f"closed {board.closed}, last written {v} V"
                     + (f": {'; '.join(problems)}" if problems else ""),
                     "switch the amplifier off and unplug the board before the next try")
    return Check("board close", OK, "0 V written, encoder task and watchdog stopped, closed")


def board_config(kind: str, ident: str, hardware: dict | None, rate_hz: float) -> BoardConfig:
    """The board as the rig file's `hardware:` wires it (channels, clock, rate, the
    watchdog's digital channels), under the type and identifier asked for."""
    hw = hardware or {}
    return BoardConfig(
        rate_hz=float(hw.get("rate_hz", rate_hz)), board_type=kind, identifier=ident,
        encoder_channels=tuple(int(c) for c in hw.get("encoder_channels", (0, 1, 2))),
        analog_channels=tuple(int(c) for c in hw.get("analog_channels", (0, 1))),
        clock=str(hw.get("clock", "HARDWARE_CLOCK_0")), reset_encoders=False,
        watchdog_digital_channels=tuple(int(c) for c in hw.get("watchdog_digital_channels",
                                                              ())))


def board_checks(board_text: str, hardware: dict | None = None, load=None, opener=None,
                 sleep: Callable[[float], None] = time.sleep,
                 seconds: float = CLOCK_SECONDS) -> list[Check]:
    """Every check of the board named TYPE:ID, wired as `hardware` (a rig file's, flat)
    says, in order; one that cannot run (no SDK, a board that did not open) stops the
    rest. opener() -> an opened HilBoard (default: Quanser's board, or the emulated
    one at rest)."""
    from heli_hardware.board import HilBoard, load_sdk
    from heli_hardware.emulated import EMULATED, open_emulated_board
    from heli_plant.encoder import Encoders
    from heli_plant.model import load_rig

    try:
        kind, ident = parse_board(board_text)
    except ValueError as err:
        return [Check("board", FAIL, str(err), "e.g. heli doctor --board q8_usb:0")]
    rig = load_rig()
    try:
        config = board_config(kind, ident, hardware, 1.0 / rig.params.sample_time)
    except (TypeError, ValueError) as err:
        return [Check("board", FAIL, f"the rig file's wiring: {err}", "fix it in the rig file")]
    if opener is None:
        if kind == EMULATED:
            def opener():
                return open_emulated_board(config, rig, encoders=Encoders.of_rig(rig))
        else:
            def opener():
                return HilBoard.open_quanser(config)
    sdk = check_sdk(kind, load or load_sdk)
    if sdk.status == FAIL:
        return [sdk]
    opened, board = check_open(board_text, opener)
    if board is None:
        return [sdk, opened]
    try:
        out = [sdk, opened, check_watchdog(board, sleep), check_clock(board, seconds)]
    finally:
        closing = check_close(board)
    return out + [closing]
