"""A recorded run's scenario flown offline from its initial state through its references.

The model `heli analyze --compare-sim` and `heli report` set beside the rig. It is flown as
the lockstep graph of simulator, estimator and controller whatever the run's mode: the nodes
that made the recorded references (a scripted reference, teleop) are not flown, their
references are; a hardware bridge becomes the simulator it stands in for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from heli_analysis.compare_sim import CompareError, RecordedReference
from heli_common.scenario import NodeSpec, ScenarioError, load_scenario
from heli_offline import engine, graph

BRIDGE = ("heli_hardware", "bridge")
#: Nodes whose only output to the loop is /heli/reference: replaced by the recording.
REFERENCE_SOURCES = {graph.REFERENCE, ("heli_joystick", "teleop"), ("heli_joystick", "joy"),
                     ("heli_joystick", "keyboard")}


class RecordedStream:
    """The recorded references, each handed once when the clock reaches its receipt time.

    As the engine asks a scripted reference (heli_joystick.profile.ReferenceStream.due)."""

    def __init__(self, references: Sequence[RecordedReference]):
        self._refs = sorted(references, key=lambda ref: ref[0])
        self._next = 0

    def due(self, now_ns: int) -> list[tuple[int, dict[str, float]]]:
        out = []
        refs = self._refs
        while self._next < len(refs) and refs[self._next][0] <= now_ns:
            _received, stamp, (pitch, elevation_rate, travel_rate, elevation) = \
                refs[self._next]
            out.append((stamp, {"pitch": pitch, "elevation_rate": elevation_rate,
                                "travel_rate": travel_rate, "elevation": elevation}))
            self._next += 1
        return out


def model_scenario(scenario, recorded: bool):
    """Return the scenario as the model flies it: lockstep, the bridge as the simulator.

    With recorded references, without the nodes that made them."""
    nodes = []
    for spec in scenario.nodes:
        kind = (spec.package, spec.executable)
        if kind == BRIDGE:
            spec = NodeSpec(*graph.SIM, "sim")
        elif recorded and kind in REFERENCE_SOURCES:
            continue
        nodes.append(spec)
    return replace(scenario, nodes=nodes, mode="lockstep")


def fly_from(scenario_path: Path, x0: list, duration: float, rig_file: str | None = None,
             references: Sequence[RecordedReference] | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Fly the scenario's simulator from x0 for duration s; return times (s) and measurements.

    On rig_file if given, through `references` (None: the scenario's own)."""
    try:
        scenario = model_scenario(load_scenario(str(scenario_path)), references is not None)
        sims = [s.name for s in scenario.nodes if (s.package, s.executable) == graph.SIM]
        changes = {name: {"initial_state": [float(v) for v in x0]} for name in sims}
        if rig_file:
            for name in sims:
                changes[name]["rig_file"] = str(Path(rig_file).absolute())
        g = graph.build(scenario, duration, changes)
    except (ScenarioError, graph.NotOffline, graph.OfflineError) as err:
        raise CompareError(f"{scenario_path}: cannot fly it offline: {err}") from None
    if references is not None:
        g = replace(g, stream=RecordedStream(references))
    flight = engine.fly(g)
    return (np.asarray(flight.t_ns) - flight.t_ns[0]) * 1e-9, np.asarray(flight.measured)
