"""A recorded run's scenario flown offline from the run's initial state: the model that
`heli analyze --compare-sim` sets beside the rig (heli_analysis.compare_sim.Fly)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from heli_analysis.compare_sim import CompareError
from heli_common.scenario import ScenarioError, load_scenario
from heli_offline import engine, graph


def fly_from(scenario_path: Path, x0: list, duration: float, rig_file: str | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """The scenario's simulators started at x0 (on rig_file, if given), flown for
    duration s: the samples' times from the first (s) and their measurements."""
    try:
        scenario = load_scenario(str(scenario_path))
        sims = [s.name for s in scenario.nodes if (s.package, s.executable) == graph.SIM]
        changes = {name: {"initial_state": x0} for name in sims}
        if rig_file:
            for name in sims:
                changes[name]["rig_file"] = str(Path(rig_file).absolute())
        g = graph.build(scenario, duration, changes)
    except (ScenarioError, graph.NotOffline, graph.OfflineError) as err:
        raise CompareError(f"{scenario_path}: cannot fly it offline: {err}") from None
    flight = engine.fly(g)
    return (np.asarray(flight.t_ns) - flight.t_ns[0]) * 1e-9, np.asarray(flight.measured)
