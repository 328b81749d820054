"""The rig's encoders, the one model of them that the simulated rig, the bridge, the
emulated board, the Kalman filter and noise estimation share: counts <-> angles, the
resolution q = 2 pi / counts_per_rev, the quantization variance q^2/12, the angle
at count 0, and the measured angle's error variance q^2/12 + sigma^2 with white
sensor noise of std sigma on top (docs/model.md, "Encoders and the rate filter").
Plain Python, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

from heli_plant.model import ANGLE_NAMES, Rig

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Encoder:
    """One incremental encoder: angle = zero + sign * counts * 2 pi / counts_per_rev.

    zero is the angle at count 0 (where the encoder was when it was zeroed); sign is
    +1 when it counts with the angle, -1 against it. Its only error is quantization,
    uniform over one count q: variance q^2/12.
    """

    counts_per_rev: int
    sign: int = 1
    zero: float = 0.0
    #: q = 2 pi / counts_per_rev, rad per count.
    resolution: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.counts_per_rev
        if isinstance(n, bool) or not float(n).is_integer() or n <= 0:
            raise ValueError(f"counts_per_rev={n!r} must be a positive integer")
        if self.sign not in (1, -1):
            raise ValueError(f"encoder sign={self.sign!r} must be 1 or -1")
        if not math.isfinite(self.zero):
            raise ValueError(f"encoder zero={self.zero!r} must be a finite angle, rad")
        object.__setattr__(self, "counts_per_rev", int(n))
        object.__setattr__(self, "resolution", TWO_PI / int(n))

    @property
    def quantization_variance(self) -> float:
        """q^2/12, rad^2: the variance of an error uniform over one count."""
        return self.resolution ** 2 / 12.0

    def angle(self, counts: int) -> float:
        """The angle these counts read."""
        return self.zero + self.sign * counts * TWO_PI / self.counts_per_rev

    def counts(self, angle: float) -> int:
        """The count nearest to this angle (the inverse of angle() to within q/2)."""
        return self.sign * round((angle - self.zero) * self.counts_per_rev / TWO_PI)

    def quantize(self, angle: float) -> float:
        """The angle as this encoder shows it, zero + round((angle - zero) / q) q: the
        angle of the nearest count (the same as angle(counts(angle)) to a rounding)."""
        q = self.resolution
        return self.zero + round((angle - self.zero) / q) * q


@dataclass(frozen=True)
class Encoders:
    """The rig's three encoders, pitch, elevation, travel (ANGLE_NAMES order)."""

    pitch: Encoder
    elevation: Encoder
    travel: Encoder

    @classmethod
    def of(cls, counts_per_rev: Sequence[int], signs: Sequence[int] = (1, 1, 1),
           zeros: Sequence[float] = (0.0, 0.0, 0.0)) -> Encoders:
        """Three encoders from three counts per revolution, signs and zeros (pitch,
        elevation, travel); a list that is not three of the right kind is refused by
        the name the bridge's parameters give it."""
        counts_per_rev, signs, zeros = list(counts_per_rev), list(signs), list(zeros)
        if len(counts_per_rev) != 3 or any(isinstance(c, bool) or not float(c).is_integer()
                                           or c <= 0 for c in counts_per_rev):
            raise ValueError(f"counts_per_rev={counts_per_rev} must be three positive "
                             "integers (pitch, elevation, travel)")
        if len(signs) != 3 or any(s not in (1, -1) for s in signs):
            raise ValueError(f"encoder_signs={signs} must be three of 1 or -1")
        if len(zeros) != 3 or not all(math.isfinite(z) for z in zeros):
            raise ValueError(f"encoder zeros={zeros} must be three finite angles, rad")
        return cls(*(Encoder(int(n), int(s), float(z))
                     for n, s, z in zip(counts_per_rev, signs, zeros)))

    @classmethod
    def of_rig(cls, rig: Rig, *, counts_per_rev: Sequence[int] | None = None,
               signs: Sequence[int] = (1, 1, 1), elevation_zero: float | None = None
               ) -> Encoders:
        """The rig file's encoders: its counts_per_rev (unless given), pitch and travel
        0 at count 0, the elevation elevation_zero at count 0 (default: the rig file's
        elevation_offset, the bar resting on its lower stop when the encoders were
        zeroed)."""
        p = rig.params
        e0 = p.elevation_offset if elevation_zero is None else float(elevation_zero)
        return cls.of(p.counts_per_rev if counts_per_rev is None else counts_per_rev,
                      signs, (0.0, e0, 0.0))

    def __iter__(self) -> Iterator[Encoder]:
        return iter((self.pitch, self.elevation, self.travel))

    def __getitem__(self, name: str) -> Encoder:
        """The encoder of an angle by name ("pitch", "elevation", "travel")."""
        if name not in ANGLE_NAMES:
            raise KeyError(f"{name!r} is no encoder; the rig has {list(ANGLE_NAMES)}")
        return getattr(self, name)

    def angles(self, counts: Sequence[int]) -> tuple[float, float, float]:
        """(pitch, elevation, travel) from their counts."""
        return tuple(e.angle(c) for e, c in zip(self, counts))

    def counts(self, angles: Sequence[float]) -> tuple[int, int, int]:
        """The counts nearest to (pitch, elevation, travel)."""
        return tuple(e.counts(a) for e, a in zip(self, angles))

    @property
    def counts_per_rev(self) -> tuple[int, int, int]:
        return tuple(e.counts_per_rev for e in self)

    @property
    def signs(self) -> tuple[int, int, int]:
        return tuple(e.sign for e in self)

    @property
    def resolution(self) -> tuple[float, float, float]:
        """q of pitch, elevation, travel, rad per count."""
        return tuple(e.resolution for e in self)

    def quantization_variance(self, measured: Sequence[str] = ANGLE_NAMES) -> tuple[float, ...]:
        """q^2/12 of each measured angle (by name, in the order given), rad^2."""
        return tuple(self[m].quantization_variance for m in measured)

    def measurement_variance(self, noise_std: Sequence[float] = (0.0, 0.0, 0.0),
                             measured: Sequence[str] = ANGLE_NAMES) -> tuple[float, ...]:
        """q^2/12 + sigma^2 of each measured angle, rad^2: the error of an angle read
        through its encoder with white noise of std sigma added after it (noise_std:
        pitch, elevation, travel), as the simulated rig reads it. The two are
        independent; the quantization error is uniform over a count once the angle
        moves through counts (a still angle's is a constant offset)."""
        std = noise_std_of(noise_std)
        by_name = dict(zip(ANGLE_NAMES, std))
        return tuple(self[m].quantization_variance + by_name[m] ** 2 for m in measured)


def noise_std_of(values: Sequence[float]) -> tuple[float, float, float]:
    """noise_std as three floats >= 0 (pitch, elevation, travel, rad), or ValueError
    naming the value."""
    values = list(values)
    if len(values) != 3 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                               or not math.isfinite(v) or v < 0 for v in values):
        raise ValueError(f"noise_std {values} must be three numbers >= 0 "
                         "(pitch, elevation, travel), in rad")
    return tuple(float(v) for v in values)
