"""From stick deflections to references and voltages, and the teleop's mappings checked.

The rig's dead zone and gain, axis selection, scaling, inversion and the enable (dead-man)
button. Plain Python. The rig's joystick path (docs/model.md): a dead zone of +-0.1
(normalized), then a gain of 10/9, so the live travel 0.1..1 maps onto 0..1 with no jump at
the edge:

    shaped(a) = 0                                  |a| <= w
              = sign(a) (|a| - w) g                |a| >  w      (w = 0.1, g = 10/9)

Axes follow the ROS joy convention: stick left and forward are +1. `invert` flips one axis's
sign after shaping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from heli_common.parameters import ParameterError, finite
from heli_joystick.profile import FIELDS

DEAD_ZONE = 0.1
DEAD_ZONE_GAIN = 10.0 / 9.0
NO_AXIS = -1
NO_BUTTON = -1


def dead_zone(a: float, width: float = DEAD_ZONE, gain: float = DEAD_ZONE_GAIN) -> float:
    """Shape one axis: 0 inside +-width, else sign(a)(|a| - width) gain; clipped to [-1, 1],
    NaN 0."""
    if math.isnan(a):
        return 0.0
    a = max(-1.0, min(1.0, a))
    if abs(a) <= width:
        return 0.0
    return math.copysign((abs(a) - width) * gain, a)


@dataclass(frozen=True)
class AxisMap:
    """One output from one axis: shaped(axes[axis]) * scale, negated if invert; axis -1: always
    0."""

    axis: int = NO_AXIS
    scale: float = 1.0
    invert: bool = False

    def value(self, axes: Sequence[float], width: float, gain: float) -> float:
        if self.axis < 0 or self.axis >= len(axes):
            return 0.0
        v = dead_zone(float(axes[self.axis]), width, gain) * self.scale
        return -v if self.invert else v


@dataclass(frozen=True)
class Shaping:
    """The dead zone and the enable button that every teleop mapping shares."""

    dead_zone: float = DEAD_ZONE
    gain: float = DEAD_ZONE_GAIN
    enable_button: int = NO_BUTTON

    def enabled(self, buttons: Sequence[int]) -> bool:
        """The dead-man is held (or none is configured: enable_button = -1)."""
        if self.enable_button < 0:
            return True
        return self.enable_button < len(buttons) and bool(buttons[self.enable_button])


@dataclass(frozen=True)
class ReferenceMapping:
    """/joy -> heli_msgs/Reference: one AxisMap per Reference field."""

    fields: Mapping[str, AxisMap]
    shaping: Shaping = Shaping()

    def neutral(self) -> dict[str, float]:
        return dict.fromkeys(FIELDS, 0.0)

    def reference(self, axes: Sequence[float], buttons: Sequence[int]) -> dict[str, float]:
        """{field: value}; all 0 (the neutral reference) while the dead-man is released."""
        if not self.shaping.enabled(buttons):
            return self.neutral()
        s = self.shaping
        return {f: self.fields[f].value(axes, s.dead_zone, s.gain) if f in self.fields else 0.0
                for f in FIELDS}

    def axes_used(self) -> list[int]:
        return sorted({m.axis for m in self.fields.values() if m.axis >= 0})


@dataclass(frozen=True)
class ManualMapping:
    """/joy -> heli_msgs/Voltages for open-loop flight (Part I.2, docs/model.md).

        V_s = v_s_offset + shaped(y) * v_s.scale     V_d = shaped(x) * v_d.scale

    v_s_offset is V_s* by default, so the centred stick hovers the nominal rig. With the
    dead-man released both are 0 V (the motors stop)."""

    v_s: AxisMap
    v_d: AxisMap
    v_s_offset: float
    shaping: Shaping = Shaping()

    def voltages(self, axes: Sequence[float], buttons: Sequence[int]) -> tuple[float, float]:
        if not self.shaping.enabled(buttons):
            return 0.0, 0.0
        s = self.shaping
        return (self.v_s_offset + self.v_s.value(axes, s.dead_zone, s.gain),
                self.v_d.value(axes, s.dead_zone, s.gain))

    def axes_used(self) -> list[int]:
        return sorted({m.axis for m in (self.v_s, self.v_d) if m.axis >= 0})


@dataclass(frozen=True)
class TeleopMappings:
    """Everything the teleop maps with, swapped whole on a parameter change."""

    shaping: Shaping
    reference: ReferenceMapping
    manual: ManualMapping
    joy_timeout: float  # s without /joy before the neutral reference (or 0 V)


def teleop_mappings(values: Mapping[str, Any]) -> TeleopMappings:
    """Return the teleop's mappings from its parameter values, each checked first.

    ParameterError names a bad value. Values: dead_zone, dead_zone_gain, enable_button,
    joy_timeout, v_s.offset, and <field>.axis, .scale, .invert per Reference field and for
    v_s, v_d."""
    dz = finite("dead_zone", values["dead_zone"])
    if not 0.0 <= dz < 1.0:
        raise ParameterError(f"dead_zone={dz!r} must be in [0, 1)")
    gain = finite("dead_zone_gain", values["dead_zone_gain"])
    if gain <= 0:
        raise ParameterError(f"dead_zone_gain={gain!r} must be > 0 (the rig: 10/9)")
    shaping = Shaping(dz, gain, _index("enable_button", values["enable_button"]))

    def axis_map(prefix: str) -> AxisMap:
        return AxisMap(_index(f"{prefix}.axis", values[f"{prefix}.axis"]),
                       finite(f"{prefix}.scale", values[f"{prefix}.scale"]),
                       bool(values[f"{prefix}.invert"]))

    reference = ReferenceMapping({f: axis_map(f) for f in FIELDS}, shaping)
    manual = ManualMapping(axis_map("v_s"), axis_map("v_d"),
                           finite("v_s.offset", values["v_s.offset"]), shaping)
    timeout = finite("joy_timeout", values["joy_timeout"])
    if timeout <= 0:
        raise ParameterError(f"joy_timeout={timeout!r} must be > 0 (s)")
    return TeleopMappings(shaping, reference, manual, timeout)


def _index(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < -1:
        raise ParameterError(f"{name}={value!r} must be an index >= 0, or -1 for none")
    return value
