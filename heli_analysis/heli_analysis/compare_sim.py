"""A run against its model: its scenario flown offline, per state beside the run.

For `heli analyze --compare-sim` and `heli report` of a rig's run; the simulator on the rig
file or an identified overlay, with the RMS of the difference per state. The time axis is
the run's: t = 0 at the plant's first measurement stamp (where a scripted profile's t = 0 is
too). The initial state is the true state there where the bag has one, else the first
measurement. Each recorded /heli/reference is handed to the model's controller once the
run's clock reached the time it was received, holding from its stamp on, so a landing, a
joystick or a late reference is flown as the rig flew it. Only the plant's rig may change:
controller and estimator stay the scenario's. A lockstep simulator run on the same rig comes
back sample for sample.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_plant.model import STATE_NAMES

#: The offline flight's measurement, in its order (heli_offline.engine.Flight.measured).
FLIGHT_ORDER = ("pitch", "elevation", "travel", "pitch_rate", "elevation_rate",
                "travel_rate")
#: A reference as recorded, on the run's time axis (ns from the plant's first sample):
#: (received at, stamp, (pitch, elevation_rate, travel_rate, elevation)).
RecordedReference = tuple[int, int, tuple[float, float, float, float]]


class CompareError(ValueError):
    """A run that cannot be flown offline; the message says why and what would do."""


@dataclass(frozen=True)
class Comparison:
    """The run's and the model's measurement per state at the run's times, and their RMS
    difference."""

    scenario: str
    rig_file: str | None                # None: the scenario's own rig file
    initial_from: str                   # "true state" or "measurement"
    references: int                     # recorded references the model was flown through
    t: np.ndarray
    measured: dict[str, np.ndarray]
    model: dict[str, np.ndarray]
    rms: dict[str, float]

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "rig_file": self.rig_file,
                "initial_state_from": self.initial_from,
                "recorded_references": self.references, "samples": int(self.t.size),
                "rms": dict(self.rms)}


def initial_state(measured: dict[str, np.ndarray], truth: dict[str, np.ndarray]
                  ) -> tuple[list[float], str]:
    """The run's state at its first sample, in STATE_NAMES order, and where it is from."""
    if truth and all(np.isfinite(truth[n][0]) for n in STATE_NAMES):
        return [float(truth[n][0]) for n in STATE_NAMES], "true state"
    return [float(measured[n][0]) for n in STATE_NAMES], "measurement"


def on_run_axis(received_ns: Sequence[int], stamps_ns: Sequence[int],
                values: Sequence[Sequence[float]], t0_ns: int) -> list[RecordedReference]:
    """Return the recorded references on the run's time axis, in the order they were received."""
    out = [(int(r) - t0_ns, int(s) - t0_ns, tuple(float(v) for v in vals))
           for r, s, vals in zip(received_ns, stamps_ns, values)]
    out.sort(key=lambda ref: ref[0])   # stable: same receive time, recorded order
    return out


#: fly(scenario_path, x0, duration_s, rig_file, references) -> (t_s, measured in
#: FLIGHT_ORDER): the scenario flown offline (heli_offline.replay.fly_from) from x0,
#: through the recorded references (None: the scenario's own).
Fly = Callable[[Path, list, float, "str | None", "Sequence[RecordedReference] | None"],
               "tuple[np.ndarray, np.ndarray]"]


def compare(t: np.ndarray, measured: dict[str, np.ndarray], truth: dict[str, np.ndarray],
            scenario_path: Path, fly: Fly, rig_file: str | None = None,
            references: Sequence[RecordedReference] | None = None) -> Comparison:
    """Fly the scenario offline from the run's initial state and set it beside the run."""
    if t is None or t.size < 2:
        raise CompareError("the run has fewer than two measurements: nothing to compare")
    x0, source = initial_state(measured, truth)
    tm, flown = fly(scenario_path, x0, float(t[-1] - t[0]), rig_file, references)
    rel = t - t[0]
    # A lockstep run's samples are the model's (by index); a realtime run's are wherever
    # its clock put them (interpolated).
    k = np.rint(rel / (tm[1] - tm[0])).astype(int) if tm.size > 1 else np.zeros(rel.size, int)
    on_grid = k.max() < tm.size and np.all(np.abs(tm[np.minimum(k, tm.size - 1)] - rel) < 1e-6)
    model = {n: (flown[k, FLIGHT_ORDER.index(n)] if on_grid else
                 np.interp(rel, tm, flown[:, FLIGHT_ORDER.index(n)])) for n in STATE_NAMES}
    rms = {n: float(np.sqrt(np.mean((measured[n] - model[n]) ** 2))) for n in STATE_NAMES}
    return Comparison(str(scenario_path), str(rig_file) if rig_file else None, source,
                      len(references) if references is not None else 0, rel,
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
        ax.set_xlabel("t [s] from the plant's first sample")
    rig = Path(c.rig_file).name if c.rig_file else "the scenario's rig file"
    flown = (f"the run's {c.references} recorded references" if c.references
             else "the scenario's references")
    fig.suptitle(f"Run against model: {label}\nmodel on {rig}, from the run's "
                 f"{c.initial_from}, through {flown}", fontsize=10)
    fig.tight_layout()
    path = out / "compare_sim.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
