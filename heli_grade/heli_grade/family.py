"""A family of rigs drawn around the rig file, as lab rigs differ.

Each rig's parameters are scaled by 1 + u, u uniform in +-spread (seeded), and flown with
the same design, which still believes the rig file. Each drawn rig is a rig overlay given to
the simulator only. The default family: V_s0 +-10 % (the lab's rigs hover at 6.6-7.7 V; K_f
follows from V_s0 and the masses), each motor's mass m_p and the counterweight m_c +-2 %
(the inertias follow).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, fields
from pathlib import Path

from heli_grade.judge import Verdict
from heli_plant.model import RigParameters

DEFAULT_SPREAD = {"v_s0": 0.10, "m_p": 0.02, "m_c": 0.02}
#: The rig parameters a family may vary: the rig's scalar constants.
VARIABLE = tuple(f.name for f in fields(RigParameters)
                 if f.name in ("g", "l_c", "l_h", "l_p", "m_c", "m_p", "v_s0"))


class FamilyError(ValueError):
    """A family that cannot be drawn; the message names the value and what is right."""


def parse_spread(text: str | None) -> dict[str, float]:
    """{parameter: relative half-width} of 'v_s0=0.1,m_p=0.05' (None: DEFAULT_SPREAD)."""
    if text is None:
        return dict(DEFAULT_SPREAD)
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, _, value = item.partition("=")
        if name not in VARIABLE:
            raise FamilyError(f"--rig-spread {item!r}: {name!r} is not a rig parameter a "
                              f"family varies; one of {list(VARIABLE)}")
        try:
            spread = float(value)
        except ValueError:
            spread = math.nan
        if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
            raise FamilyError(f"--rig-spread {item!r}: the spread must be a fraction in "
                              "[0, 1), e.g. v_s0=0.1 for +-10 %")
        out[name] = spread
    if not out:
        raise FamilyError(f"--rig-spread {text!r}: give NAME=FRACTION[,...], e.g. v_s0=0.1")
    return out


def draw(params: RigParameters, n: int, spread: dict[str, float], seed: int
         ) -> list[dict[str, float]]:
    """n rigs' changed parameters, rig i from random.Random(seed) in a fixed order."""
    if n < 1:
        raise FamilyError(f"--rigs {n}: the family needs at least one rig")
    rng = random.Random(seed)
    return [{name: getattr(params, name) * (1.0 + rng.uniform(-s, s))
             for name, s in sorted(spread.items())} for _ in range(n)]


def overlay(base: Path, values: dict[str, float], path: Path) -> Path:
    """A rig overlay file of base with these values."""
    import yaml

    path.write_text(yaml.safe_dump({"base": str(Path(base).resolve()),
                                    "rig": {k: float(v) for k, v in values.items()}}))
    return path


@dataclass(frozen=True)
class BoundOverRigs:
    """One bound over the family: how many rigs pass, the worst rig and its verdict."""

    name: str
    bound: float
    passing: int
    rigs: int
    worst: int
    verdict: Verdict

    @property
    def fraction(self) -> float:
        return self.passing / self.rigs

    def as_dict(self) -> dict:
        return {"name": self.name, "bound": self.bound, "passing_fraction": self.fraction,
                "worst_rig": self.worst, "worst": self.verdict.as_dict()}


def over_rigs(per_rig: list[list[Verdict]]) -> list[BoundOverRigs]:
    """Return per bound the rigs passing and the worst (smallest margin; unmeasurable is worst)."""
    out = []
    for column in zip(*per_rig):
        margins = [v.margin if math.isfinite(v.margin) else -math.inf for v in column]
        worst = min(range(len(column)), key=margins.__getitem__)
        out.append(BoundOverRigs(column[0].name, column[0].bound,
                                 sum(v.passed for v in column), len(column), worst,
                                 column[worst]))
    return out
