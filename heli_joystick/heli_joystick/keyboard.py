"""Keyboard teleop `keyboard`: fly from a terminal without a gamepad.

Keys step the references (heli_joystick.keys.HELP), published on /heli/reference (stamped
now) on every key and at rate_hz. The terminal goes to cbreak mode and is restored on every
way out (q, Ctrl-C, SIGTERM, end of input, error). Ctrl-Z gives the terminal back before the
process stops and `fg` takes it again; meanwhile nothing is published, so the controller
holds the last reference.
"""

from __future__ import annotations

import atexit
import os
import select
import signal
import sys
import termios
import threading
import tty

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from heli_common import interfaces
from heli_common.interfaces import PUBLISH_QOS
from heli_common.parameters import descriptor
from heli_common.runs import declare_run_id
from heli_common.runtime import NodeExit, StopFlag, main_for
from heli_joystick.keys import HELP, HELP_KEYS, QUIT_KEYS, KeyDecoder, apply_key
from heli_joystick.profile import FIELDS
from heli_msgs.msg import Reference

#: Per field: (step per key press, limit, unit).
FIELD_DEFAULTS = {
    "pitch": (0.05, 0.5, "rad"),
    "elevation_rate": (0.1, 1.0, "rad/s"),
    "travel_rate": (0.1, 1.5, "rad/s"),
    "elevation": (0.05, 0.5, "rad"),
}
#: How often (wall clock) the terminal is read, s.
READ_PERIOD = 0.02


class KeyboardTeleop(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, stdin=None,
                 stdout=None, **kwargs):
        super().__init__("keyboard", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        d = descriptor
        self.declare_parameter("rate_hz", 20.0, d(
            "Re-publish the reference this often while no key is pressed, Hz", 0.1, 1000.0,
            read_only=True))
        for field, (step, limit, unit) in FIELD_DEFAULTS.items():
            self.declare_parameter(f"{field}.step", step, d(
                f"{field} change per key press, {unit}", 0.0, 100.0))
            self.declare_parameter(f"{field}.limit", limit, d(
                f"{field} stays within +-limit, {unit}", 0.0, 100.0))
        self.steps = {f: float(self.get_parameter(f"{f}.step").value) for f in FIELDS}
        self.limits = {f: float(self.get_parameter(f"{f}.limit").value) for f in FIELDS}
        self.add_post_set_parameters_callback(self._take_parameters)

        self._in = stdin if stdin is not None else sys.stdin
        self._out = stdout if stdout is not None else sys.stdout
        try:
            self._fd = self._in.fileno()
        except (AttributeError, ValueError, OSError):
            self._fd = -1
        if self._fd < 0 or not os.isatty(self._fd):
            raise NodeExit(2, "keyboard needs a terminal on stdin (run it in a terminal: "
                              "`heli run heli_joystick keyboard`), not a pipe or a file")
        self.values = dict.fromkeys(FIELDS, 0.0)
        self.decoder = KeyDecoder()
        self.publisher = self.create_publisher(Reference, interfaces.REFERENCE, PUBLISH_QOS)
        self._msg = Reference(run_id=declare_run_id(self, "reference"))
        self._period = 1.0 / float(self.get_parameter("rate_hz").value)
        self._since_publish = 0.0
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(READ_PERIOD, self._read_keys, clock=wall)

        # Last: from here on the terminal is ours, and every exit gives it back.
        self._saved = termios.tcgetattr(self._fd)
        atexit.register(self.restore_terminal)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTSTP, self._suspend)
        tty.setcbreak(self._fd, termios.TCSANOW)
        self._write(HELP + "\n")
        self._publish()
        self._show()

    def _take_parameters(self, params) -> None:
        for p in params:
            field, _, what = p.name.partition(".")
            if field in FIELDS and what == "step":
                self.steps[field] = float(p.value)
            elif field in FIELDS and what == "limit":
                self.limits[field] = float(p.value)

    def _read_keys(self) -> None:
        data = b""
        while select.select([self._fd], [], [], 0)[0]:
            chunk = os.read(self._fd, 1024)
            if not chunk:  # end of input: the terminal is gone
                self._stop.set()
                break
            data += chunk
        changed = False
        for key in self.decoder.feed(data) if data else []:
            if key in QUIT_KEYS:
                self._stop.set()
                return
            if key in HELP_KEYS:
                self._write("\n" + HELP + "\n")
            elif apply_key(key, self.values, self.steps, self.limits):
                changed = True
        self._since_publish += READ_PERIOD
        if changed or self._since_publish >= self._period - 1e-9:
            self._publish()
        if changed:
            self._show()

    def _publish(self) -> None:
        m = self._msg
        m.header.stamp = self.get_clock().now().to_msg()
        for f in FIELDS:
            setattr(m, f, self.values[f])
        self.publisher.publish(m)
        self._since_publish = 0.0

    def _show(self) -> None:
        v = self.values
        self._write(f"\rpitch {v['pitch']:+.2f} rad | elevation rate "
                    f"{v['elevation_rate']:+.2f} rad/s | travel rate {v['travel_rate']:+.2f} "
                    f"rad/s | elevation {v['elevation']:+.2f} rad   ")

    def _write(self, text: str) -> None:
        try:
            self._out.write(text)
            self._out.flush()
        except (OSError, ValueError, RuntimeError):
            # The terminal went away: nothing to show it on (RuntimeError: a reentrant
            # write, from the Ctrl-Z handler interrupting one).
            pass

    def restore_terminal(self) -> None:
        """Give the terminal back as it was (idempotent; also at exit), Ctrl-Z held off
        meanwhile."""
        if getattr(self, "_saved", None) is None:
            return
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTSTP})
        try:
            saved, self._saved = self._saved, None
            if saved is None:
                return
            try:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, saved)
            except (termios.error, OSError):
                pass
            self._write("\n")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def _suspend(self, signum, frame) -> None:
        """Ctrl-Z: restore the terminal, then stop; on `fg`, cbreak again.

        The stop is the default action's, which the kernel discards for a process group no
        shell could continue."""
        saved = self._saved
        if saved is not None:
            try:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, saved)
            except (termios.error, OSError):
                pass
            v = self.values
            self._write(f"\nsuspended: references held (pitch {v['pitch']:+.2f} rad, "
                        f"elevation rate {v['elevation_rate']:+.2f} rad/s, travel rate "
                        f"{v['travel_rate']:+.2f} rad/s, elevation {v['elevation']:+.2f} rad) "
                        "until `fg`\n")
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        try:
            os.kill(os.getpid(), signal.SIGTSTP)  # stops here until SIGCONT
        finally:
            signal.signal(signal.SIGTSTP, self._suspend)
        if self._saved is not None:  # still running, and the terminal ours again
            try:
                tty.setcbreak(self._fd, termios.TCSANOW)
            except (termios.error, OSError):
                pass
            self._write("resumed\n")
            self._show()

    def close(self) -> None:
        """Restore the terminal and send the neutral reference last: no flying on unpressed keys."""
        self.restore_terminal()
        self.values = dict.fromkeys(FIELDS, 0.0)
        self._publish()


def main(args=None) -> None:
    main_for(KeyboardTeleop, args)


if __name__ == "__main__":
    main()
