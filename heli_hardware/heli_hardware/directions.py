"""The encoders' directions checked by hand, without ROS: a person moves each angle of
the rig the way the model counts it positive (docs/model.md), motors off, and the
counts read before and after decide each encoder's sign: +1 where the counts grew,
-1 where they fell. A movement too small to tell, or one that another encoder saw
more of than the one it was meant for, is refused by name.

The board is only read (`read_encoder`, immediate): no sample task, 0 V written at
open as the board adapter always does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from heli_plant.model import ANGLE_NAMES

#: The smallest movement, rad, that decides a sign (3 degrees: a hand's movement is
#: tens of degrees, an encoder's noise and a bump of the bench a few counts).
MIN_MOVEMENT = math.radians(3.0)


@dataclass(frozen=True)
class Movement:
    """One movement a person makes: the angle it moves and what to say to them."""

    angle: str
    prompt: str

    @property
    def index(self) -> int:
        return ANGLE_NAMES.index(self.angle)


#: In the order a person can make them from the rig at rest on its lower stop.
MOVEMENTS = (
    Movement("elevation", "lift the head off its stop by a hand's width and hold it there: "
             "elevation must grow"),
    Movement("pitch", "tilt the front motor up (the back motor down) by about 20 degrees "
             "and hold it there: pitch must grow"),
    Movement("travel", "push the arm the way it turns with the front motor tilted down under "
             "thrust (positive travel, docs/model.md), about 30 degrees, and hold it "
             "there: travel must grow"),
)


class DirectionRefused(ValueError):
    """A movement that cannot decide its encoder's sign; the message says which and why."""


@dataclass(frozen=True)
class Direction:
    """What one movement showed: the counts of its encoder before and after, the sign
    they give and the sign the rig file had."""

    angle: str
    channel: int
    counts_before: int
    counts_after: int
    radians: float  # the movement's size as the encoder saw it (unsigned)
    sign: int
    file_sign: int

    @property
    def changed(self) -> bool:
        return self.sign != self.file_sign

    def line(self) -> str:
        verdict = (f"sign {self.sign:+d}, the rig file has {self.file_sign:+d}: fixed"
                   if self.changed else f"sign {self.sign:+d}, as the rig file has it")
        return (f"{self.angle}: encoder channel {self.channel} counted "
                f"{self.counts_after - self.counts_before:+d} "
                f"({math.degrees(self.radians):.1f} deg): {verdict}")


def decide(movement: Movement, before: Sequence[int], after: Sequence[int],
           counts_per_rev: Sequence[int], channels: Sequence[int],
           file_signs: Sequence[int], min_movement: float = MIN_MOVEMENT) -> Direction:
    """The sign of movement's encoder from the raw counts of all three (pitch,
    elevation, travel order) before and after it; DirectionRefused when its encoder
    moved less than min_movement rad, or another encoder moved more than it did."""
    i = movement.index
    moved = [abs(b - a) * 2 * math.pi / n for a, b, n in zip(before, after, counts_per_rev)]
    if moved[i] < min_movement:
        raise DirectionRefused(
            f"{movement.angle}: encoder channel {channels[i]} moved "
            f"{math.degrees(moved[i]):.1f} deg ({after[i] - before[i]:+d} counts), less than "
            f"the {math.degrees(min_movement):g} deg that tell its direction: "
            f"{movement.prompt}, by more, and press Enter while holding it")
    other = max((j for j in range(3) if j != i), key=lambda j: moved[j])
    if moved[other] > moved[i]:
        raise DirectionRefused(
            f"{movement.angle}: encoder channel {channels[other]} ({ANGLE_NAMES[other]}) moved "
            f"{math.degrees(moved[other]):.1f} deg, more than channel {channels[i]} "
            f"({movement.angle}, {math.degrees(moved[i]):.1f} deg): move only the "
            f"{movement.angle}, or check encoder_channels in the rig file (swapped wires?)")
    sign = 1 if after[i] > before[i] else -1
    return Direction(movement.angle, int(channels[i]), int(before[i]), int(after[i]),
                     moved[i], sign, int(file_signs[i]))


def check_directions(read_counts: Callable[[], Sequence[int]], ask: Callable[[str], object],
                     counts_per_rev: Sequence[int], channels: Sequence[int],
                     file_signs: Sequence[int], say: Callable[[str], object] = print,
                     movements: Sequence[Movement] = MOVEMENTS) -> list[Direction]:
    """Walk a person through each movement: ask(prompt) returns once they are ready
    (Enter), read_counts() the raw counts of pitch, elevation, travel. Each movement
    starts from the rig at rest on its stop; its result is said as it is decided. The
    first refusal raises DirectionRefused."""
    out = []
    for n, movement in enumerate(movements, 1):
        ask(f"[{n}/{len(movements)}] the rig at rest on its lower stop, head level; "
            "press Enter")
        before = tuple(read_counts())
        ask(f"[{n}/{len(movements)}] {movement.prompt}; press Enter")
        after = tuple(read_counts())
        direction = decide(movement, before, after, counts_per_rev, channels, file_signs)
        say(direction.line())
        out.append(direction)
    return out


def signs_of(directions: Sequence[Direction], file_signs: Sequence[int]) -> list[int]:
    """The three signs (pitch, elevation, travel): the decided ones over the file's."""
    signs = [int(s) for s in file_signs]
    for d in directions:
        signs[ANGLE_NAMES.index(d.angle)] = d.sign
    return signs
