"""The unmodeled-dynamics study of docs/model.md: can pitch and elevation still be held?

A scenario flown offline on a simulated rig with one optional dynamic switched on (motor
lag, viscous friction, transport delay), controller and estimator designing on the lab's
model.

    python -m heli_offline.unmodeled [SCENARIO]      # default part4_two_sensors
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heli_offline.trace import Trace, fly

#: (label, the simulated rig's parameters): the lab's model, then each option alone.
#: The values are assumptions (the lab measured none): a motor-propeller time constant
#: of a few tens of ms, friction that damps each axis by a few percent of its
#: inertia per second, delays of one to a few samples (USB, amplifier).
CASES: tuple[tuple[str, dict], ...] = (
    ("the lab's model", {}),
    ("motor lag 20 ms", {"motor_time_constant": 0.02}),
    ("motor lag 50 ms", {"motor_time_constant": 0.05}),
    ("motor lag 100 ms", {"motor_time_constant": 0.1}),
    ("friction 0.002/0.02/0.02 N m s/rad", {"friction": (0.002, 0.02, 0.02)}),
    ("friction 0.01/0.1/0.1 N m s/rad", {"friction": (0.01, 0.1, 0.1)}),
    ("delay 1 sample", {"delay_samples": 1}),
    ("delay 5 samples", {"delay_samples": 5}),
    ("delay 25 samples", {"delay_samples": 25}),
)


@dataclass(frozen=True)
class Holdability:
    """After take-off (from 5 s): pitch's largest error and time on a stop; elevation's on top.

    The elevation's time on its upper stop and its value at the end."""

    pitch_error: float
    on_pitch_stop: float
    on_upper_stop: float
    elevation_at_end: float

    def as_row(self) -> tuple[str, ...]:
        return (f"{self.pitch_error:.3f}", f"{self.on_pitch_stop:.2f}",
                f"{self.on_upper_stop:.2f}", f"{self.elevation_at_end:.3f}")


def holdability(flight: Trace) -> Holdability:
    p = flight.rig.params
    dt = float(p.sample_time)
    k = int(round(5.0 / dt))
    pitch = flight.x[k:, 0]
    lo, hi = p.pitch_limits
    e = flight.x[k:, 2]
    return Holdability(
        pitch_error=float(np.max(np.abs(pitch - flight.r[k:, 0]))),
        on_pitch_stop=float(np.sum((pitch <= lo + 1e-9) | (pitch >= hi - 1e-9)) * dt),
        on_upper_stop=float(np.sum(e >= p.elevation_limits[1] - 1e-9) * dt),
        elevation_at_end=float(e[-1]))


HEADER = ("simulated rig", "largest pitch error, rad", "on a pitch stop, s",
          "on the upper elevation stop, s", "elevation at the end, rad")


def rows(scenario: str, cases: Sequence[tuple[str, dict]] = CASES) -> list[tuple[str, ...]]:
    return [(label, *holdability(fly(scenario, plant_rig=rig)).as_row())
            for label, rig in cases]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    scenario = args[0] if args else "part4_two_sensors"
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    print(f"{scenario}:\n\n" + "\n".join(lines), flush=True)
    for row in rows(scenario):
        print("| " + " | ".join(row) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
