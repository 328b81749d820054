"""Reading a joystick: device events, the state they build, and the backends. No ROS.

Backends: SDL2 through pygame for a real gamepad, a recorded-events file to replay one; each
has `poll() -> list of events` (never blocks) and `close()`. Events carry SDL's orientation
(axes in [-1, 1], stick right and *back* positive; hats (x, y), right and up positive).
JoyState turns them into sensor_msgs/Joy's convention: stick left and forward +1, each hat
two axes after the sticks (left +1, up +1), buttons 0/1.

Recorded events (backend `replay`, and what `record_file` writes) are JSON lines, `t` in s
from the start of the replay:

    {"t": 0.0, "event": "added", "name": "Pad", "axes": 4, "buttons": 8, "hats": 0}
    {"t": 0.5, "event": "axis", "axis": 0, "value": 0.5}
    {"t": 0.6, "event": "button", "button": 4, "pressed": true}
    {"t": 0.7, "event": "hat", "hat": 0, "x": -1, "y": 0}
    {"t": 3.0, "event": "removed"}
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol


@dataclass(frozen=True)
class Added:
    name: str
    axes: int
    buttons: int
    hats: int = 0


@dataclass(frozen=True)
class Removed:
    pass


@dataclass(frozen=True)
class AxisMoved:
    axis: int
    value: float


@dataclass(frozen=True)
class ButtonChanged:
    button: int
    pressed: bool


@dataclass(frozen=True)
class HatMoved:
    hat: int
    x: int
    y: int


Event = Added | Removed | AxisMoved | ButtonChanged | HatMoved
EVENT_NAMES = {Added: "added", Removed: "removed", AxisMoved: "axis", ButtonChanged: "button",
               HatMoved: "hat"}


class DeviceError(RuntimeError):
    """A backend that cannot run at all (no SDL, an unreadable replay file)."""


class Backend(Protocol):
    def poll(self) -> list[Event]: ...
    def close(self) -> None: ...


class JoyState:
    """The joystick's state in the ROS joy convention, built from events.

    Removal puts every axis and button to neutral at once and `connected` to False: the rig
    must never keep the last deflection."""

    def __init__(self) -> None:
        self.name = ""
        self.connected = False
        self.stick_axes = 0
        self.axes: list[float] = []
        self.buttons: list[int] = []

    def apply(self, event: Event) -> None:
        if isinstance(event, Added):
            self.name = event.name
            self.connected = True
            self.stick_axes = event.axes
            self.axes = [0.0] * (event.axes + 2 * event.hats)
            self.buttons = [0] * event.buttons
        elif isinstance(event, Removed):
            self.connected = False
            self.axes = [0.0] * len(self.axes)
            self.buttons = [0] * len(self.buttons)
        elif not self.connected:
            return
        elif isinstance(event, AxisMoved):
            if 0 <= event.axis < self.stick_axes:
                self.axes[event.axis] = -_clip(event.value)
        elif isinstance(event, ButtonChanged):
            if 0 <= event.button < len(self.buttons):
                self.buttons[event.button] = 1 if event.pressed else 0
        elif isinstance(event, HatMoved):
            i = self.stick_axes + 2 * event.hat
            if 0 <= event.hat and i + 1 < len(self.axes):
                self.axes[i] = -float(max(-1, min(1, event.x)))
                self.axes[i + 1] = float(max(-1, min(1, event.y)))

    def apply_all(self, events: Sequence[Event]) -> None:
        for e in events:
            self.apply(e)


def _clip(v: float) -> float:
    v = float(v)
    if math.isnan(v):
        return 0.0
    return max(-1.0, min(1.0, v))


# -- SDL2 through pygame ----------------------------------------------------------------

def sdl_environment() -> None:
    """Set SDL's environment: no window, joystick events without focus, no banner (user's wins)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


class SdlBackend:
    """A USB gamepad through SDL2 (pygame), as ROS's own joy node reads it.

    poll() pumps SDL's event queue, which reports hot-plugging, so it also finds a pad
    plugged in later. The first pad whose name contains `name` (any for "") is used."""

    def __init__(self, name: str = "") -> None:
        sdl_environment()
        try:
            import pygame
        except ImportError as err:
            raise DeviceError(f"pygame (SDL2) is not installed: {err}; "
                              "pip install -r requirements.txt") from None
        self._pg = pygame
        try:
            pygame.display.init()  # the event queue lives in SDL's video subsystem
            pygame.joystick.init()
        except pygame.error as err:
            raise DeviceError(f"SDL could not start (SDL_VIDEODRIVER="
                              f"{os.environ.get('SDL_VIDEODRIVER')!r}): {err}") from None
        self.want = name
        self.joystick = None
        self.instance_id: int | None = None
        self._wanted = (pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED, pygame.JOYAXISMOTION,
                        pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP, pygame.JOYHATMOTION)

    def device_count(self) -> int:
        return self._pg.joystick.get_count()

    def poll(self) -> list[Event]:
        pg = self._pg
        out: list[Event] = []
        for e in pg.event.get():  # all of them: nothing else may pile up in SDL's queue
            if e.type not in self._wanted:
                continue
            if e.type == pg.JOYDEVICEADDED:
                if self.joystick is None:
                    out.extend(self._open(e.device_index))
            elif self.joystick is None or getattr(e, "instance_id", None) != self.instance_id:
                continue
            elif e.type == pg.JOYDEVICEREMOVED:
                self.joystick = None
                self.instance_id = None
                out.append(Removed())
                out.extend(self._scan())  # another matching pad already plugged in
            elif e.type == pg.JOYAXISMOTION:
                out.append(AxisMoved(e.axis, e.value))
            elif e.type in (pg.JOYBUTTONDOWN, pg.JOYBUTTONUP):
                out.append(ButtonChanged(e.button, e.type == pg.JOYBUTTONDOWN))
            elif e.type == pg.JOYHATMOTION:
                out.append(HatMoved(e.hat, int(e.value[0]), int(e.value[1])))
        return out

    def _scan(self) -> list[Event]:
        for i in range(self._pg.joystick.get_count()):
            events = self._open(i)
            if events:
                return events
        return []

    def _open(self, device_index: int) -> list[Event]:
        pg = self._pg
        try:
            js = pg.joystick.Joystick(device_index)
        except pg.error:
            return []
        if self.want and self.want.lower() not in js.get_name().lower():
            return []
        self.joystick = js
        self.instance_id = js.get_instance_id()
        events: list[Event] = [Added(js.get_name(), js.get_numaxes(), js.get_numbuttons(),
                                     js.get_numhats())]
        # The pad's state now: a stick already held off centre counts from the start.
        events += [AxisMoved(i, js.get_axis(i)) for i in range(js.get_numaxes())]
        events += [ButtonChanged(i, bool(js.get_button(i))) for i in range(js.get_numbuttons())]
        events += [HatMoved(i, *js.get_hat(i)) for i in range(js.get_numhats())]
        return events

    def close(self) -> None:
        self.joystick = None
        self._pg.joystick.quit()
        self._pg.display.quit()


#: SDL_JoystickType of a virtual gamepad.
_SDL_JOYSTICK_TYPE_GAMECONTROLLER = 1


class VirtualPad:
    """A virtual gamepad SDL believes in, read through SdlBackend's real code path.

    SDL_JoystickAttachVirtual in the libSDL2 pygame loaded: tests and benchmarks without
    hardware or /dev/uinput. Values are SDL's raw ones (axes -32768..32767)."""

    def __init__(self, axes: int = 4, buttons: int = 8, hats: int = 0):
        import ctypes
        import glob

        sdl_environment()
        try:
            import pygame
        except ImportError as err:
            raise DeviceError(f"pygame (SDL2) is not installed: {err}") from None
        libs = glob.glob(os.path.join(os.path.dirname(pygame.__file__), os.pardir,
                                      "pygame.libs", "libSDL2-2*"))
        if not libs:
            raise DeviceError("pygame's own libSDL2 (pygame.libs/libSDL2-2*) not found")
        sdl = ctypes.CDLL(libs[0])
        sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int,
                                                     ctypes.c_uint8]
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        self.sdl = sdl
        self.index = sdl.SDL_JoystickAttachVirtual(_SDL_JOYSTICK_TYPE_GAMECONTROLLER, axes,
                                                   buttons, hats)
        if self.index < 0:
            raise DeviceError("SDL could not attach a virtual joystick")
        self.handle = sdl.SDL_JoystickOpen(self.index)
        if not self.handle:
            raise DeviceError("SDL could not open its virtual joystick")

    def axis(self, i: int, raw: int) -> None:
        if self.sdl.SDL_JoystickSetVirtualAxis(self.handle, i, raw) != 0:
            raise DeviceError(f"SDL refused axis {i} = {raw}")

    def button(self, i: int, pressed: bool) -> None:
        if self.sdl.SDL_JoystickSetVirtualButton(self.handle, i, int(pressed)) != 0:
            raise DeviceError(f"SDL refused button {i} = {pressed}")

    def unplug(self) -> None:
        self.sdl.SDL_JoystickClose(self.handle)
        self.sdl.SDL_JoystickDetachVirtual(self.index)


# -- recorded events ---------------------------------------------------------------------

def event_to_json(t: float, event: Event) -> str:
    return json.dumps({"t": round(t, 6), "event": EVENT_NAMES[type(event)], **asdict(event)})


def event_from_json(line: str, where: str) -> tuple[float, Event]:
    try:
        d = json.loads(line)
    except json.JSONDecodeError as err:
        raise DeviceError(f"{where}: not JSON ({err.msg})") from None
    if not isinstance(d, dict):
        raise DeviceError(f"{where}: must be a JSON object like "
                          '{"t": 0.5, "event": "axis", "axis": 0, "value": 0.5}')
    kinds = {v: k for k, v in EVENT_NAMES.items()}
    kind = d.pop("event", None)
    if kind not in kinds:
        raise DeviceError(f"{where}: event={kind!r} must be one of {sorted(kinds)}")
    t = d.pop("t", None)
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t) or t < 0:
        raise DeviceError(f"{where}: t={t!r} must be a time >= 0 in s")
    try:
        return float(t), kinds[kind](**d)
    except TypeError as err:
        raise DeviceError(f"{where}: {kind} event: {err}") from None


def read_events(path: str | os.PathLike) -> list[tuple[float, Event]]:
    """(t, event) pairs of a recorded-events file, in time order."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise DeviceError(f"{path}: cannot read ({err.strerror})") from None
    out = []
    for n, line in enumerate(lines, 1):
        if line.strip() and not line.lstrip().startswith("#"):
            out.append(event_from_json(line, f"{path}:{n}"))
    out.sort(key=lambda te: te[0])
    return out


class ReplayBackend:
    """Recorded events played back on the wall clock, from the first poll()."""

    def __init__(self, events: Sequence[tuple[float, Event]],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._events = list(events)
        self._clock = clock
        self._t0: float | None = None
        self._next = 0

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> ReplayBackend:
        return cls(read_events(path))

    def poll(self) -> list[Event]:
        now = self._clock()
        if self._t0 is None:
            self._t0 = now
        due = []
        while self._next < len(self._events) and self._events[self._next][0] <= now - self._t0:
            due.append(self._events[self._next][1])
            self._next += 1
        return due

    def close(self) -> None:
        pass


class EventRecorder:
    """Writes every event a backend produced as a JSON line (replayable)."""

    def __init__(self, path: str | os.PathLike, clock: Callable[[], float] = time.monotonic):
        self._file = open(path, "w", buffering=1)
        self._clock = clock
        self._t0 = clock()

    def write(self, events: Sequence[Event]) -> None:
        t = self._clock() - self._t0
        for e in events:
            self._file.write(event_to_json(t, e) + "\n")

    def close(self) -> None:
        self._file.close()
