"""A scenario flown offline as arrays a study reads."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from heli_common.scenario import load_scenario
from heli_offline import engine, graph
from heli_offline.graph import LawFactory
from heli_offline.outcome import REFERENCE_FIELDS, held_references, stamp_seconds
from heli_plant.model import Rig

__all__ = ["REFERENCE_FIELDS", "LawFactory", "Trace", "fly", "trace"]

#: The measurement's order (pitch, elevation, travel, their rates) -> the state's.
_STATE_OF_MEASUREMENT = (0, 3, 1, 4, 2, 5)


@dataclass
class Trace:
    """One offline run per sample k (t = k T): truth, the law's input, reference, clipping."""

    rig: Rig
    t: np.ndarray
    x: np.ndarray          # true states, (samples, 6)
    x_law: np.ndarray      # what the law was given, (samples, 6)
    r: np.ndarray          # (samples, 4), REFERENCE_FIELDS
    saturated: np.ndarray  # bool per sample

    def index(self, t: float) -> int:
        return int(round(t / float(self.rig.params.sample_time)))


def trace(flight: engine.Flight) -> Trace:
    """The arrays of an engine flight."""
    t = np.array([stamp_seconds(ns) for ns in flight.t_ns]) - stamp_seconds(flight.t_ns[0])
    held = held_references(t + stamp_seconds(flight.t_ns[0]), flight.references)
    if flight.estimates is not None:
        x_law = np.asarray(flight.estimates, dtype=float)
    else:
        x_law = np.asarray(flight.measured, dtype=float)[:, _STATE_OF_MEASUREMENT]
    return Trace(flight.graph.plant.rig.rig, t, np.asarray(flight.truth, dtype=float), x_law,
                 np.column_stack([held[f] for f in REFERENCE_FIELDS]),
                 np.asarray(flight.saturated, dtype=bool))


def fly(scenario: str, controller: Mapping[str, Any] | None = None,
        law: LawFactory | None = None, duration: float | None = None,
        plant_rig: Mapping[str, Any] | None = None) -> Trace:
    """Fly a scenario (name or path) offline, with controller parameters over its own.

    law: graph.build's; plant_rig: rig parameters of the simulated rig alone, unknown to
    controller and estimator."""
    s = load_scenario(scenario)
    name = next(n.name for n in s.nodes if (n.package, n.executable) == graph.CONTROLLER)
    g = graph.build(s, duration, {name: dict(controller or {})}, plant_rig=plant_rig, law=law)
    return trace(engine.fly(g))
