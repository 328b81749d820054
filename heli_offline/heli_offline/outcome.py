"""What a design did in one run, as named numbers: a sweep's row, heli sim's summary.

Per reference step the metrics `heli analyze` prints (on the measured response and the
reference as the controller took it); the peak voltage the law asked for and the time its
answer was clipped to +-v_max; RMS estimation error per state; whether the rig touched a
stop after leaving the one it started on. summarize measures the scalar engine and the batch
alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from heli_analysis import metrics
from heli_plant.model import STATE_NAMES

#: Reference field -> the measured signal that answers it (as heli analyze compares).
RESPONSES = {"pitch": 0, "elevation_rate": 4, "travel_rate": 5, "elevation": 1}
#: The step metrics in a row, per step.
STEP_METRICS = ("rise_time", "overshoot_pct", "settling_time", "steady_state_error")
REFERENCE_FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")


def step_key(field: str, t_step: float, name: str) -> str:
    """The column of one step's metric, e.g. elevation_rate_7s_overshoot_pct."""
    return f"{field}_{t_step:g}s_{name}"


def held_references(t: np.ndarray, references) -> dict[str, np.ndarray]:
    """{field: the reference in force at each t} from (sent, stamp ns, values) tuples."""
    stamps = [stamp_seconds(stamp) for _, stamp, _ in references]
    return {f: metrics.hold_reference(stamps, [r[i] for _, _, r in references], t)
            for i, f in enumerate(REFERENCE_FIELDS)}


def stamp_seconds(ns: int) -> float:
    """A stamp in s as heli analyze reads it from a bag: sec + nanosec * 1e-9."""
    return ns // 1_000_000_000 + (ns % 1_000_000_000) * 1e-9


def on_a_stop(pitch: np.ndarray, elevation: np.ndarray, rig) -> np.ndarray:
    """Per sample whether the true pitch or elevation sits on its stop."""
    (p_lo, p_hi), (e_lo, e_hi) = rig.params.pitch_limits, rig.params.elevation_limits
    return (pitch <= p_lo) | (pitch >= p_hi) | (elevation <= e_lo) | (elevation >= e_hi)


def summarize(t: np.ndarray, held: Mapping[str, np.ndarray],
              response: Mapping[str, np.ndarray], on_stop: np.ndarray,
              saturated: np.ndarray, peak_voltage: float,
              estimation_ms: Mapping[str, float] | None, dt: float) -> dict:
    """Return the row of one run: step metrics, voltage figures, stops, estimation RMS."""
    row: dict = {}
    for field in REFERENCE_FIELDS:
        r = held[field]
        if field not in response or not np.any(r != 0.0):
            continue
        for step in metrics.step_responses(t, r, response[field]):
            d = step.as_dict()
            for name in STEP_METRICS:
                row[step_key(field, step.t_step, name)] = (math.nan if d[name] is None
                                                           else float(d[name]))
    row["peak_voltage"] = float(peak_voltage)
    row["saturated_s"] = float(np.count_nonzero(saturated)) * dt
    left = np.flatnonzero(~on_stop)
    after = on_stop[left[0]:] if left.size else on_stop[:0]
    row["time_on_stop_s"] = float(np.count_nonzero(after)) * dt
    row["touched_stop"] = bool(after.any())
    for name in STATE_NAMES:
        if estimation_ms is not None:
            row[f"estimation_rms_{name}"] = math.sqrt(estimation_ms[name])
    return row


def metrics_of(flight) -> dict:
    """The row of a scalar engine's flight (heli_offline.engine.Flight)."""
    t = np.array([stamp_seconds(ns) for ns in flight.t_ns])
    measured = np.asarray(flight.measured)
    truth = np.asarray(flight.truth)
    response = {f: measured[:, i] for f, i in RESPONSES.items()}
    rig = flight.graph.plant.rig.rig
    v = np.asarray(flight.voltages)
    if flight.demand is not None:
        d = np.asarray(flight.demand)
    else:
        d = v
    peak = float(np.max(np.abs([0.5 * (d[:, 0] + d[:, 1]), 0.5 * (d[:, 0] - d[:, 1])])))
    ms = None
    if flight.estimates is not None:
        e = np.asarray(flight.estimates)
        ok = ~np.isnan(e[:, 0]) & ~np.isnan(truth[:, 0])
        err = e[ok] - truth[ok]
        ms = {name: float(np.mean(err[:, i] * err[:, i])) if err.size else math.nan
              for i, name in enumerate(STATE_NAMES)}
    return summarize(t, held_references(t, flight.references), response,
                     on_a_stop(truth[:, 0], truth[:, 2], rig), np.asarray(flight.saturated),
                     peak, ms, flight.graph.plant.rig.dt)


def text(row: Mapping) -> str:
    """The row as lines for a terminal."""
    lines = []
    for key, value in row.items():
        if isinstance(value, float):
            value = "—" if math.isnan(value) else f"{value:.4g}"
        lines.append(f"  {key:42s} {value}")
    return "\n".join(lines)
