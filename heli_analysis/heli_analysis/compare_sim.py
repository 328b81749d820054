"""A run against its model (`heli analyze RUN --compare-sim`): the run's scenario flown
offline (heli_offline) from the run's recorded initial state for the run's length, its
simulator on the rig file or an identified overlay, and per state the model's
measurement beside the run's with the RMS of their difference.

The initial state is the run's true state at its first sample where the bag has one
(a simulator's run), else its first measurement (angles and rig-filtered rates, as a
rig's run gives them). Only the plant's rig changes: the controller, the estimator and
the references stay the scenario's, so the model is flown by the same design the run
was. A lockstep run of the simulator on the same rig comes back sample for sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_plant.model import STATE_NAMES

#: The offline flight's measurement, in its order (heli_offline.engine.Flight.measured).
FLIGHT_ORDER = ("pitch", "elevation", "travel", "pitch_rate", "elevation_rate",
                "travel_rate")


class CompareError(ValueError):
    """A run that cannot be flown offline; the message says why and what would do."""


@dataclass(frozen=True)
class Comparison:
    """The run's measurement and the model's at the run's sample times t (s from its
    first sample), per state, and the RMS difference per state."""

    scenario: str
    rig_file: str | None                # None: the scenario's own rig file
    initial_from: str                   # "true state" or "measurement"
    t: np.ndarray
    measured: dict[str, np.ndarray]
    model: dict[str, np.ndarray]
    rms: dict[str, float]

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "rig_file": self.rig_file,
                "initial_state_from": self.initial_from, "samples": int(self.t.size),
                "rms": dict(self.rms)}


def initial_state(measured: dict[str, np.ndarray], truth: dict[str, np.ndarray]
                  ) -> tuple[list[float], str]:
    """The run's state at its first sample, in STATE_NAMES order, and where it is from."""
    if truth and all(np.isfinite(truth[n][0]) for n in STATE_NAMES):
        return [float(truth[n][0]) for n in STATE_NAMES], "true state"
    return [float(measured[n][0]) for n in STATE_NAMES], "measurement"


#: fly(scenario_path, x0, duration_s, rig_file) -> (t_s, measured in FLIGHT_ORDER):
#: the scenario flown offline (heli_offline.replay.fly_from).
Fly = Callable[[Path, list, float, "str | None"], "tuple[np.ndarray, np.ndarray]"]


def compare(t: np.ndarray, measured: dict[str, np.ndarray], truth: dict[str, np.ndarray],
            scenario_path: Path, fly: Fly, rig_file: str | None = None) -> Comparison:
    """Fly the scenario offline from the run's initial state for its length (on
    rig_file, if given) and set its measurement beside the run's."""
    if t is None or t.size < 2:
        raise CompareError("the run has fewer than two measurements: nothing to compare")
    x0, source = initial_state(measured, truth)
    tm, flown = fly(scenario_path, x0, float(t[-1] - t[0]), rig_file)
    rel = t - t[0]
    # A lockstep run's samples are the model's (by index); a realtime run's are wherever
    # its clock put them (interpolated).
    k = np.rint(rel / (tm[1] - tm[0])).astype(int) if tm.size > 1 else np.zeros(rel.size, int)
    on_grid = k.max() < tm.size and np.all(np.abs(tm[np.minimum(k, tm.size - 1)] - rel) < 1e-6)
    model = {n: (flown[k, FLIGHT_ORDER.index(n)] if on_grid else
                 np.interp(rel, tm, flown[:, FLIGHT_ORDER.index(n)])) for n in STATE_NAMES}
    rms = {n: float(np.sqrt(np.mean((measured[n] - model[n]) ** 2))) for n in STATE_NAMES}
    return Comparison(str(scenario_path), str(rig_file) if rig_file else None, source, rel,
                      {n: measured[n] for n in STATE_NAMES}, model, rms)


def figure(c: Comparison, label: str, out: Path, plt) -> Path:
    """compare_sim.png: per state the run's measurement and the model's, RMS in the title."""
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, name in zip(axes.T.ravel(), STATE_NAMES):
        ax.plot(c.t, c.measured[name], lw=0.9, label="run (measured)")
        ax.plot(c.t, c.model[name], "--", lw=1.1, label="model")
        ax.set_title(f"{name}: RMS difference {c.rms[name]:.3g}", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    rig = c.rig_file or "the scenario's rig file"
    fig.suptitle(f"Run against model: {label}, model on {rig}")
    fig.tight_layout()
    path = out / "compare_sim.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

