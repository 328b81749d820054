"""The designs of a sweep: what each `--vary NAME=VALUES` names, its values, the designs.

A grid or a seeded random sample of the same box, the scenario's own design first. NAME is
`[node.]parameter[index]`: `Q[3]` (the 4th weight of the controller's Q), `controller.R[0]`,
`omega0`, `fr`, `sim.noise_std[*]` (every entry), `noise_seed`. Without a node the parameter
is looked up in the controller, the estimator and the simulator and must be found in one
only. VALUES is `V1,V2,...` (numbers or words such as `none,back_calculation`), `LO:HI:N` (N
points evenly) or `LO:HI:N:log`. Plain Python, no ROS.
"""

from __future__ import annotations

import itertools
import math
import random
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from heli_common.scenario import Scenario, node_params
from heli_control.build import DEFAULTS as CONTROLLER_DEFAULTS
from heli_control.design import ControllerConfig
from heli_estimator.build import DEFAULTS as ESTIMATOR_DEFAULTS
from heli_offline.graph import CONTROLLER, ESTIMATOR, SIM
from heli_plant.build import DEFAULTS as SIM_DEFAULTS

#: The parameters a sweep may vary, per node kind.
SWEEPABLE = {
    CONTROLLER: tuple(f for f in ControllerConfig.__dataclass_fields__) + ("estimate_timeout",),
    ESTIMATOR: tuple(k for k in ESTIMATOR_DEFAULTS
                     if k not in ("estimator", "executor", "noise_std")) + ("v_s0", "sample_time"),
    SIM: ("initial_state", "noise_std", "noise_seed", "v_s0", "substeps"),
}
INTEGERS = {"noise_seed", "substeps"}
_NAME = re.compile(r"^(?:(?P<node>[A-Za-z_]\w*)\.)?(?P<param>[A-Za-z_]\w*)"
                   r"(?:\[(?P<index>\d+|\*)\])?$")


class SweepError(ValueError):
    """A --vary that names no parameter, or values that are none; the message says."""


@dataclass(frozen=True)
class Axis:
    """One varied parameter: column, node, parameter, index, values, whether in log.

    index None: the whole value; -1: every entry. A random sample draws in log on a log
    axis."""

    name: str
    node: str
    param: str
    index: int | None
    values: tuple[Any, ...]
    log: bool = False


def _defaults(scenario: Scenario, kind: tuple[str, str], node: str) -> dict[str, Any]:
    section = node_params(scenario.params, node)
    if kind == CONTROLLER:
        config = ControllerConfig.from_mapping(
            {k: v for k, v in section.items() if k in ControllerConfig.__dataclass_fields__})
        base = {f: getattr(config, f) for f in ControllerConfig.__dataclass_fields__}
        base = {k: list(v) if isinstance(v, tuple) else v for k, v in base.items()}
        base.update({k: v for k, v in CONTROLLER_DEFAULTS.items() if k not in base})
    elif kind == ESTIMATOR:
        base = dict(ESTIMATOR_DEFAULTS)
    else:
        base = dict(SIM_DEFAULTS)
    base.update(section)
    return base


def parse_values(text: str) -> tuple[tuple[Any, ...], bool]:
    """(values, log) of V1,V2,... | LO:HI:N | LO:HI:N:log."""
    if ":" in text:
        parts = text.split(":")
        log = len(parts) == 4 and parts[3] == "log"
        if len(parts) not in (3, 4) or (len(parts) == 4 and not log):
            raise SweepError(f"{text!r} must be LO:HI:N or LO:HI:N:log")
        try:
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepError(f"{text!r}: LO and HI must be numbers, N a whole number") from None
        if n < 1 or not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f"{text!r}: needs N >= 1 and finite LO, HI")
        if log and not (lo > 0 and hi > 0):
            raise SweepError(f"{text!r}: a log range needs LO > 0 and HI > 0")
        if n == 1:
            return (lo,), log
        if log:
            a, b = math.log(lo), math.log(hi)
            return tuple(math.exp(a + (b - a) * i / (n - 1)) for i in range(n)), log
        return tuple(lo + (hi - lo) * i / (n - 1) for i in range(n)), log
    words = [w.strip() for w in text.split(",") if w.strip()]
    if not words:
        raise SweepError("no values given; write V1,V2,... or LO:HI:N")
    values = []
    for w in words:
        try:
            values.append(float(w))
        except ValueError:
            values.append(w)
    return tuple(values), False


def axis(scenario: Scenario, spec: str) -> Axis:
    """The Axis of one --vary NAME=VALUES."""
    name, sep, text = spec.partition("=")
    m = _NAME.match(name.strip())
    if not sep or not m:
        raise SweepError(f"--vary {spec!r} must be NAME=VALUES, e.g. Q[3]=10:100:5 or "
                         "omega0=1.5,2.5,3.5")
    node, param, index = m.group("node"), m.group("param"), m.group("index")
    specs = {s.name: (s.package, s.executable) for s in scenario.nodes}
    if node is not None:
        if node not in specs:
            raise SweepError(f"--vary {name}: the scenario has no node {node!r} "
                             f"(it has {sorted(specs)})")
        if param not in SWEEPABLE.get(specs[node], ()):
            raise SweepError(f"--vary {name}: {node} has no parameter {param!r} to vary; "
                             f"it has {list(SWEEPABLE.get(specs[node], ()))}")
    else:
        found = [n for kind in (CONTROLLER, ESTIMATOR, SIM) for n, k in specs.items()
                 if k == kind and param in SWEEPABLE[kind]]
        if not found:
            raise SweepError(f"--vary {name}: no node of this scenario has a parameter "
                             f"{param!r}; varied can be {_known(specs)}")
        if len(found) > 1:
            raise SweepError(f"--vary {name}: {param!r} is a parameter of {found}: say "
                             f"which, e.g. {found[0]}.{param}")
        node = found[0]
    values, log = parse_values(text)
    base = _defaults(scenario, specs[node], node).get(param)
    if index is not None and not isinstance(base, list):
        raise SweepError(f"--vary {name}: {node}.{param} is no array; drop the index")
    if index is None and isinstance(base, list):
        raise SweepError(f"--vary {name}: {node}.{param} is an array of {len(base)}: "
                         f"vary one entry ({param}[0]) or all ({param}[*])")
    i = None if index is None else (-1 if index == "*" else int(index))
    if i is not None and i >= len(base):
        raise SweepError(f"--vary {name}: {node}.{param} has {len(base)} entries, "
                         f"0 .. {len(base) - 1}")
    if param in INTEGERS:
        values = tuple(int(round(v)) if isinstance(v, float) else v for v in values)
    column = f"{node}.{param}" + ("" if index is None else f"[{index}]")
    return Axis(column, node, param, i, values, log)


def _known(specs: Mapping[str, tuple[str, str]]) -> list[str]:
    return sorted({p for kind in specs.values() for p in SWEEPABLE.get(kind, ())})


def lab_values(scenario: Scenario, axes: Sequence[Axis]) -> list[Any]:
    """The scenario's own value of each axis."""
    specs = {s.name: (s.package, s.executable) for s in scenario.nodes}
    out = []
    for a in axes:
        base = _defaults(scenario, specs[a.node], a.node).get(a.param)
        out.append(base if a.index is None else base[max(a.index, 0)])
    return out


def grid(axes: Sequence[Axis]) -> list[tuple[Any, ...]]:
    return list(itertools.product(*(a.values for a in axes)))


def sample(axes: Sequence[Axis], n: int, seed: int) -> list[tuple[Any, ...]]:
    """Draw n designs uniformly over each axis (in log on a log axis, or from its words), seeded."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        design = []
        for a in axes:
            numbers = [v for v in a.values if isinstance(v, float)]
            if len(numbers) != len(a.values) or len(numbers) < 2:
                design.append(rng.choice(a.values))
            elif a.log:
                lo, hi = math.log(min(numbers)), math.log(max(numbers))
                design.append(math.exp(rng.uniform(lo, hi)))
            else:
                design.append(rng.uniform(min(numbers), max(numbers)))
        if any(a.param in INTEGERS for a in axes):
            design = [int(round(v)) if a.param in INTEGERS and isinstance(v, float) else v
                      for a, v in zip(axes, design)]
        out.append(tuple(design))
    return out


def changes(scenario: Scenario, axes: Sequence[Axis], values: Sequence[Any]
            ) -> dict[str, dict[str, Any]]:
    """{node: {parameter: value}} of one design over the scenario's params."""
    specs = {s.name: (s.package, s.executable) for s in scenario.nodes}
    out: dict[str, dict[str, Any]] = {}
    for a, v in zip(axes, values):
        node = out.setdefault(a.node, {})
        if a.index is None:
            node[a.param] = v
            continue
        base = node.get(a.param)
        if base is None:
            base = list(_defaults(scenario, specs[a.node], a.node)[a.param])
        if a.index == -1:
            base = [v] * len(base)
        else:
            base[a.index] = v
        node[a.param] = [float(b) if isinstance(b, int) and not isinstance(b, bool) else b
                         for b in base]
    return out
