"""The pilot's stick as the teleop reads it, without ROS, told as notes for the node to log.

The last /joy and its time-out (after joy_timeout without one the stick is centred and
released), the dead-man's transitions, mapped axes or buttons /joy lacks.
"""

from __future__ import annotations

from collections.abc import Sequence

from heli_common.notes import Note
from heli_common.topics import JOY
from heli_joystick.mapping import Shaping

#: Note kinds of Stick: /joy back after a time-out; the dead-man pressed or released;
#: /joy timed out (each once a change); a mapped axis or the enable button beyond what
#: /joy has (once per mapping).
BACK = "joy back"
DEAD_MAN = "dead-man"
TIMED_OUT = "joy timed out"
SHORT = "joy short"


class Stick:
    """The stick; mode "reference" or "manual" says what released means (neutral, or 0 V)."""

    def __init__(self, mode: str):
        self.mode = mode
        self.axes: list[float] = []
        self.buttons: list[int] = []
        self.last_joy: float | None = None  # monotonic time of the last /joy
        self.timed_out = False
        self._was_enabled: bool | None = None
        self._warned: set[str] = set()

    @property
    def live(self) -> bool:
        """Whether a /joy has come and not timed out."""
        return self.last_joy is not None and not self.timed_out

    def _idle(self) -> str:
        return "neutral reference" if self.mode == "reference" else "0 V on both motors"

    def joy(self, axes: Sequence[float], buttons: Sequence[int], now: float, shaping: Shaping,
            used_axes: Sequence[int]) -> list[Note]:
        """A /joy at now (monotonic s); used_axes: the axes the mapping reads."""
        notes = []
        self.axes, self.buttons, self.last_joy = list(axes), list(buttons), now
        if self.timed_out:
            self.timed_out = False
            notes.append(Note(BACK, f"{JOY} is back"))
        missing = [a for a in used_axes if a >= len(self.axes)]
        if missing and "axes" not in self._warned:
            self._warned.add("axes")
            notes.append(Note(SHORT, (
                f"axis {missing} is mapped but {JOY} has {len(self.axes)} axes: reads 0; "
                "set <field>.axis to an index below that (or -1)")))
        b = shaping.enable_button
        if b >= len(self.buttons) and "buttons" not in self._warned:
            self._warned.add("buttons")
            notes.append(Note(SHORT, (
                f"enable_button={b} but {JOY} has {len(self.buttons)} buttons: never "
                "held; set enable_button to an index below that (or -1 for none)")))
        enabled = shaping.enabled(self.buttons)
        if enabled != self._was_enabled and b >= 0:
            notes.append(Note(DEAD_MAN, f"dead-man button {b} " + (
                "held: flying" if enabled else f"released: {self._idle()}")))
        self._was_enabled = enabled
        return notes

    def watch(self, now: float, timeout: float) -> Note | None:
        """A TIMED_OUT note when no /joy came for timeout s (the stick then reads empty)."""
        if self.timed_out or self.last_joy is None or now - self.last_joy <= timeout:
            return None
        self.timed_out = True
        self.axes, self.buttons = [], []
        return Note(TIMED_OUT, f"no {JOY} for {timeout:g} s: {self._idle()} until it is back")

    def mapping_changed(self) -> None:
        """A new mapping: its short axes or button are told again."""
        self._warned.clear()
