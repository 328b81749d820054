"""A run judged against a spec: each bound, the value measured, its margin, where it shows.

The same Run arrays come from an offline flight (run_of_flight) or a bag (run_of_bag),
judged by heli_analysis.metrics, outcome.on_a_stop and metrics.estimation_rms.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from heli_analysis import metrics
from heli_grade.spec import REFERENCE_FIELDS, Spec, SpecError, StepSpec
from heli_offline import outcome
from heli_plant.model import STATE_NAMES, Rig

#: s between a spec's step time and the run's step it names (a rig run's references
#: start when its reference node did).
STEP_TOLERANCE = 0.25
#: V: an answer this close to +-v_max on a motor is at saturation (a bag has no flag).
SATURATION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Run:
    """A run as arrays per sample: t (s), states, estimates, references, saturation, fallback.

    States (n, 6) in STATE_NAMES order are the true ones, or measured angles and filtered
    rates for a run without truth (`source` says which); estimates (n, 6) or None;
    references in force {field: (n,)}; and the rig flown."""

    t: np.ndarray
    truth: np.ndarray
    estimates: np.ndarray | None
    references: dict[str, np.ndarray]
    saturated: np.ndarray
    fallback: np.ndarray
    rig: Rig
    dt: float
    source: str = "true states"


@dataclass(frozen=True)
class Verdict:
    """One bound on one run: passes if measured <= bound; margin = bound - measured.

    at: the time (s) where it shows; note: why a value could not be measured."""

    name: str
    bound: float
    measured: float
    at: float | None
    note: str = ""

    @property
    def passed(self) -> bool:
        return math.isfinite(self.measured) and self.measured <= self.bound

    @property
    def margin(self) -> float:
        return self.bound - self.measured

    def as_dict(self) -> dict:
        d = asdict(self)
        d["passed"], d["margin"] = self.passed, self.margin
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


def run_of_flight(flight) -> Run:
    """The Run of a scalar engine's flight (heli_offline.engine.Flight)."""
    t = np.array([outcome.stamp_seconds(ns) for ns in flight.t_ns])
    est = np.asarray(flight.estimates, float) if flight.estimates is not None else None
    return Run(t, np.asarray(flight.truth, float), est,
               outcome.held_references(t, flight.references),
               np.asarray(flight.saturated, bool), np.asarray(flight.fallback, bool),
               flight.graph.plant.rig.rig, flight.graph.plant.rig.dt)


def runs_of_batch(graphs) -> list[Run | None]:
    """Fly the designs of one batch at once; None for one that left the controller's bounds.

    The node's safety wrapper would have answered: fly it in the scalar engine (design.fly)."""
    from heli_offline import batch

    f = batch.fly_arrays(graphs, truth=True)
    runs: list[Run | None] = []
    for i, g in enumerate(graphs):
        if f.escaped[i]:
            runs.append(None)
            continue
        est = f.estimates[:, :, i] if f.estimates is not None else None
        runs.append(Run(f.t, f.truth[:, :, i], est, f.held, f.saturated[:, i],
                        np.zeros(f.t.size, dtype=bool), g.plant.rig.rig, g.plant.rig.dt))
    return runs


def run_of_bag(bag, rig: Rig) -> Run:
    """Return the Run of a recorded bag.

    Saturation is an answer at +-v_max on a motor; a fallback an answer of exactly 0 V on
    both motors or a non-finite estimate (a held output of a lone bad sample leaves no trace
    in a bag)."""
    from heli_analysis import tables

    run = tables.read_run(bag)
    s = run.tables.get("samples")
    if s is None:
        raise SpecError(f"{bag}: no /heli/measurement: nothing to judge")
    t = s["t_s"]
    truth_cols = [f"true_{tables.column(n)}" for n in STATE_NAMES]
    if all(c in s for c in truth_cols) and not np.isnan(s[truth_cols[0]]).all():
        truth, source = np.column_stack([s[c] for c in truth_cols]), "true states"
    else:
        truth = np.column_stack([s[tables.column(n)] for n in STATE_NAMES])
        source = "measured states (the bag has no /heli/state_true)"
    est_cols = [f"est_{tables.column(n)}" for n in STATE_NAMES]
    est = np.column_stack([s[c] for c in est_cols]) if est_cols[0] in s else None
    if "cmd_v_s_V" not in s:
        raise SpecError(f"{bag}: no /heli/voltages: the run's saturation and fallbacks "
                        "cannot be judged")
    v_s, v_d = s["cmd_v_s_V"], s["cmd_v_d_V"]
    f, b = 0.5 * (v_s + v_d), 0.5 * (v_s - v_d)
    v_max = rig.params.v_max - SATURATION_TOLERANCE
    saturated = (np.abs(f) >= v_max) | (np.abs(b) >= v_max)
    fallback = (v_s == 0.0) & (v_d == 0.0)
    if est is not None:
        fallback |= ~np.all(np.isfinite(est), axis=1)
    refs = {f: s.get(f"ref_{tables.column(f)}", np.zeros_like(t)) for f in REFERENCE_FIELDS}
    dt = float(np.median(np.diff(t))) if t.size > 1 else rig.params.sample_time
    return Run(t, truth, est, refs, saturated, fallback, rig, dt, source)


def judge(spec: Spec, run: Run) -> list[Verdict]:
    """Judge every bound, in the spec's order; SpecError if the run lacks what a bound needs."""
    out: list[Verdict] = []
    for step in spec.steps:
        out.extend(_step_verdicts(step, run))
    out.extend(_run_verdicts(spec.run, run))
    if spec.estimation:
        out.extend(_estimation_verdicts(spec, run))
    return out


def _step_verdicts(step: StepSpec, run: Run) -> list[Verdict]:
    t, r = run.t, run.references[step.reference]
    y = run.truth[:, STATE_NAMES.index(step.reference)]
    steps = metrics.step_responses(t, r, y)
    near = [s for s in steps if abs(s.t_step - step.at) <= STEP_TOLERANCE]
    if not near:
        have = ", ".join(f"{s.t_step:g} s" for s in steps) or "none"
        raise SpecError(f"the run has no {step.reference} step at {step.at:g} s "
                        f"(its {step.reference} steps: {have})")
    s = min(near, key=lambda s: abs(s.t_step - step.at))
    k0 = int(np.searchsorted(t, s.t_step))
    k1 = int(np.searchsorted(t, s.t_end, side="right"))
    seg_t, seg_y = t[k0:k1], y[k0:k1]
    delta = s.y_final - s.y_initial
    label = f"{step.reference} step at {s.t_step:g} s ({s.r_from:g} -> {s.r_to:g})"
    out = []
    for name, bound in step.bounds.items():
        note, at = "", None
        if name == "rise_time":
            value = s.rise_time
            reached = np.flatnonzero((seg_y - s.y_initial) / delta >= 0.9) if delta else []
            at = float(seg_t[reached[0]]) if len(reached) else s.t_end
            note = "" if math.isfinite(value) else "never reached 90 % of the step"
        elif name == "overshoot_pct":
            value = s.overshoot_pct
            at = float(seg_t[int(np.argmax(np.sign(delta or 1.0) * seg_y))])
        elif name == "settling_time":
            value = s.settling_time
            at = s.t_step + value if math.isfinite(value) else s.t_end
            note = "" if math.isfinite(value) else "never settled within 2 %"
        elif name == "steady_state_error":
            value, at = abs(s.steady_state_error), s.t_end
        else:
            value, at = _sink_back(run, s, k1, label)
        if not math.isfinite(value) and not note:
            note = "not measurable: no response to the step"
        out.append(Verdict(f"{label}: {name}", bound, float(value), at, note))
    return out


def _sink_back(run: Run, s: metrics.Step, k1: int, label: str) -> tuple[float, float]:
    """Return how far the elevation sinks after its peak, until the next reference change."""
    if k1 >= run.t.size:
        raise SpecError(f"{label}: sink_back needs the step to end before the run does")
    changed = np.zeros(run.t.size, bool)
    for r in run.references.values():
        changed[1:] |= np.diff(r) != 0.0
    later = np.flatnonzero(changed[k1 + 1:]) + k1 + 1
    k2 = int(later[0]) if later.size else run.t.size
    e = run.truth[k1:k2, STATE_NAMES.index("elevation")]
    k_peak = int(np.argmax(e))
    k_low = k_peak + int(np.argmin(e[k_peak:]))
    return float(e[k_peak] - e[k_low]), float(run.t[k1 + k_low])


def _first(t: np.ndarray, flags: np.ndarray) -> float | None:
    idx = np.flatnonzero(flags)
    return float(t[idx[0]]) if idx.size else None


def _run_verdicts(bounds: dict[str, float], run: Run) -> list[Verdict]:
    on = outcome.on_a_stop(run.truth[:, 0], run.truth[:, 2], run.rig)
    left = np.flatnonzero(~on)
    after = np.zeros_like(on)
    if left.size:
        after[left[0]:] = on[left[0]:]
    flags = {"saturated_s": run.saturated, "time_on_stop_s": after,
             "fallback_s": run.fallback}
    return [Verdict(f"run: {name}", bound, float(np.count_nonzero(flags[name])) * run.dt,
                    _first(run.t, flags[name])) for name, bound in bounds.items()]


def _estimation_verdicts(spec: Spec, run: Run) -> list[Verdict]:
    if run.estimates is None:
        raise SpecError(f"{spec.path.name} bounds the estimation error, but the run has no "
                        "estimates (no estimator, or no /heli/state_estimate in the bag)")
    ok = (run.t >= spec.estimation_after) & np.all(np.isfinite(run.estimates), axis=1)
    rms = metrics.estimation_rms(run.estimates[ok], run.truth[ok], STATE_NAMES)
    out = []
    for name, bound in spec.estimation.items():
        i = STATE_NAMES.index(name)
        err = np.abs(run.estimates[ok, i] - run.truth[ok, i])
        at = float(run.t[ok][int(np.argmax(err))]) if err.size else None
        out.append(Verdict(f"estimation after {spec.estimation_after:g} s: rms {name}",
                           bound, rms[name], at,
                           "" if err.size else "no finite estimate in the window"))
    return out
