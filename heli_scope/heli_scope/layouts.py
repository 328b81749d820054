"""What `heli scope --layout NAME` draws: panels of signals (no Qt, no rclpy).

A signal is `<source>.<field>`: the sources are the loop topics as the scope keeps them
(measurement, state_true, state_estimate, reference, voltages), plus the commanded motor
voltages v_f_cmd = (v_s + v_d)/2 and v_b_cmd = (v_s - v_d)/2 from /heli/voltages. References
are drawn held from their stamp on; every other signal as a line.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from heli_common.plot_styles import SOURCE_STYLE, TITLES, UNITS, VOLTAGE_STYLE, VOLTAGES_TITLE
from heli_plant.model import STATE_NAMES

#: Fields the scope keeps per source (the order of the ring buffers' columns).
SOURCE_FIELDS = {
    "measurement": STATE_NAMES + ("v_f", "v_b"),
    "state_true": STATE_NAMES,
    "state_estimate": STATE_NAMES,
    "reference": ("pitch", "elevation_rate", "travel_rate", "elevation"),
    "voltages": ("v_s", "v_d", "v_f_cmd", "v_b_cmd"),
}
#: Sources whose samples hold until the next one.
HELD_SOURCES = ("reference",)



@dataclass(frozen=True)
class Signal:
    source: str
    field: str
    label: str
    color: str
    dashed: bool = False

    @property
    def key(self) -> str:
        return f"{self.source}.{self.field}"

    @property
    def held(self) -> bool:
        return self.source in HELD_SOURCES


@dataclass(frozen=True)
class Panel:
    title: str
    unit: str
    signals: tuple[Signal, ...]
    #: Horizontal lines: ("v_max", +1) draws +v_max of the rig, ("v_max", -1) -v_max.
    limits: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class Layout:
    name: str
    description: str
    panels: tuple[Panel, ...] = field(default_factory=tuple)

    def signals(self) -> list[Signal]:
        return [s for p in self.panels for s in p.signals]


def _compare(quantity: str, sources: tuple[str, ...]) -> tuple[Signal, ...]:
    """One signal of quantity per source, styled by source."""
    out = []
    for source in sources:
        label, color, dashed = SOURCE_STYLE[source]
        out.append(Signal(source, quantity, label, color, dashed))
    return tuple(out)


def _panel(quantity: str, sources: tuple[str, ...]) -> Panel:
    return Panel(TITLES[quantity], UNITS[quantity], _compare(quantity, sources))


def _voltages() -> Panel:
    return Panel(VOLTAGES_TITLE, UNITS["v_f"], tuple(
        Signal(source, field, *VOLTAGE_STYLE[field]) for source, field in (
            ("measurement", "v_f"), ("measurement", "v_b"),
            ("voltages", "v_f_cmd"), ("voltages", "v_b_cmd"))),
        limits=(("v_max", 1), ("v_max", -1)))


#: Drawing order: the noisy measurement under the truth, the estimate, the reference.
_ALL = ("measurement", "state_true", "state_estimate", "reference")
_STATES = ("measurement", "state_true", "state_estimate")

LAYOUTS = {layout.name: layout for layout in (
    Layout("lab", "each reference with its response, estimate and truth; motor voltages", (
        _panel("pitch", _ALL),
        _panel("elevation_rate", _ALL),
        _panel("travel_rate", _ALL),
        _panel("elevation", _STATES),
        _voltages(),
    )),
    Layout("tracking", "references against the measured response; motor voltages", (
        _panel("pitch", ("measurement", "reference")),
        _panel("elevation_rate", ("measurement", "reference")),
        _panel("travel_rate", ("measurement", "reference")),
        # the elevation reference is what the monovariable modes' elevation PID holds
        _panel("elevation", ("measurement", "reference")),
        _voltages(),
    )),
    Layout("estimation", "the six states: measured (filtered rates), estimate, truth", tuple(
        _panel(name, _STATES) for name in STATE_NAMES) + (_voltages(),)),
    Layout("voltages", "motor voltages only, applied and commanded, with the limits",
           (_voltages(),)),
)}
DEFAULT_LAYOUT = "lab"


class LayoutError(ValueError):
    pass


def layout(name: str) -> Layout:
    try:
        return LAYOUTS[name]
    except KeyError:
        raise LayoutError(f"layout {name!r} is not known; choose one of "
                          f"{', '.join(LAYOUTS)}") from None


def check(lay: Layout) -> None:
    """Every signal names a kept source field (a layout typo fails at once)."""
    for s in lay.signals():
        if s.field not in SOURCE_FIELDS.get(s.source, ()):
            raise LayoutError(f"layout {lay.name}: signal {s.key} is not one of the kept "
                              f"fields of {s.source}: {SOURCE_FIELDS.get(s.source)}")
