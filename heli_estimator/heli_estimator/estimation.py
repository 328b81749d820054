"""The estimate of each sample from one observer design (docs/estimation.md), no ROS.

The Luenberger observer or the Kalman filter (steady-state or time-varying), at the start,
across lost samples, at a bad sample and at the stops. Per sample k, with x the estimate of
the last sample answered (seq `last`):
- start (the first sample; after reset(), set_initial() or a gap of more than MAX_GAP):
  x_k|k = correction of a prior x0, no prediction (time-varying Kalman: from P0);
- samples last+1 .. k-1 never seen: predicted across with the newest voltages, x_j = Phi
  x_(j-1) + Gamma u, each kept within the stops;
- then x_k|k = predict and correct with y_k, or, when y_k or the voltages are not all
  finite, the prediction alone (within the stops), with the last finite voltages.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import itemgetter

import numpy as np

from heli_estimator.design import ObserverDesignError
from heli_estimator.interface import EstimatorReport
from heli_estimator.observer import DiscreteObserver
from heli_plant.model import ANGLE_INDEX, ANGLE_NAMES
from heli_plant.plant import apply_stops

#: A gap of more seq numbers than this starts afresh instead of predicting across it.
MAX_GAP = 500


def initial_estimate(values: Sequence[float]) -> np.ndarray:
    """x0 as six finite floats, or ObserverDesignError naming the value."""
    x0 = np.asarray(list(values), dtype=float)
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise ObserverDesignError(
            f"initial_estimate={list(values)} must be six finite numbers "
            "[p, p_dot, e, e_dot, travel, travel_rate]")
    return x0


class Estimation:
    """x_k|k per sample of the observer in force, swapped whole between two samples.

    The observer is None while the node waits for a design (then step must not be called)."""

    def __init__(self, observer: DiscreteObserver | None, x0: Sequence[float],
                 pitch_limits: tuple[float, float], elevation_limits: tuple[float, float]):
        self._x0 = initial_estimate(x0)
        self._pitch_limits = pitch_limits
        self._elevation_limits = elevation_limits
        self._x: np.ndarray | None = None  # x_k|k of the last sample; None: start afresh
        self._P: np.ndarray | None = None  # its covariance (time-varying Kalman only)
        self._last: int | None = None  # seq of the last sample estimated
        self._last_v = (0.0, 0.0)  # the last finite voltages
        #: Samples whose measured angles or voltages were not all finite.
        self.skipped = 0
        self.observer = None
        if observer is not None:
            self._set(observer)

    @property
    def P(self) -> np.ndarray | None:
        """Covariance of the last estimate while a time-varying Kalman filter runs."""
        return self._P

    def _set(self, observer: DiscreteObserver) -> None:
        picked = [ANGLE_NAMES.index(name) for name in observer.measured]
        pick = itemgetter(*picked)
        self._pick = pick if len(picked) > 1 else lambda y: (pick(y),)
        self._measured_index = [ANGLE_INDEX[name] for name in observer.measured]
        self.observer = observer

    def swap(self, observer: DiscreteObserver | None) -> None:
        """Use a new design from the next sample on; a time-varying filter restarts from its P0."""
        if observer is None:
            self.observer = None
        else:
            self._set(observer)
        self._P = observer.design.P0 if observer is not None and observer.time_varying else None

    def set_initial(self, x0: Sequence[float]) -> None:
        """A new initial_estimate: the estimate starts from it at the next sample."""
        self._x0 = initial_estimate(x0)
        self._x = None

    def reset(self) -> None:
        """Start afresh at the next sample (a restarted simulator: seq 0 again)."""
        self._x = None
        self._last = None
        self._last_v = (0.0, 0.0)

    def report(self) -> EstimatorReport:
        d = self.observer.design
        kalman = d.method == "kalman"
        return EstimatorReport(
            method=d.method, measured=tuple(d.measured), L=d.L, poles=tuple(d.poles),
            observability_rank=d.rank, unobservable=tuple(d.unobservable),
            Q=d.Q if kalman else None, R=d.R if kalman else None)

    def describe(self) -> str:
        """One line on the design in force, for the log."""
        d = self.observer.design
        poles = ", ".join(f"{p.real:.3g}{p.imag:+.3g}j" for p in d.poles)
        if d.method == "kalman":
            return (f"kalman on {list(d.measured)} (rank {d.rank}), "
                    f"{'time-varying from initial_covariance, then ' if d.time_varying else ''}"
                    f"steady-state error poles [{poles}], R diagonal "
                    f"{[float(f'{v:.4g}') for v in np.diag(d.R)]}")
        return (f"luenberger on {list(d.measured)} (rank {d.rank}), {d.rule} poles "
                f"[{poles}]" + (f", r0={d.r0:.4g}" if math.isfinite(d.r0) else ""))

    def step(self, seq: int, y: Sequence[float], v_f: float, v_b: float) -> np.ndarray:
        """Return x_k|k of sample seq from y = (pitch, elevation, travel) and the last voltages."""
        observer = self.observer
        y = self._pick(y)
        good = all(map(math.isfinite, y)) and math.isfinite(v_f) and math.isfinite(v_b)
        x, P, last = self._x, self._P, self._last
        if x is None or last is None or seq - last > MAX_GAP:
            x0 = self._prior(seq, last, y) if good else self._x0
            if not observer.time_varying:
                x = observer.initial(x0, y) if good else x0.copy()
            elif good:
                x, P = observer.start(x0, y)
            else:
                x, P = self._x0.copy(), observer.design.P0
        else:
            if not good:
                v_f, v_b = self._last_v
            before = x
            if P is None:  # steady-state gain (or a time-varying filter converged)
                for _ in range(seq - last - 1):  # samples never seen: the model carries on
                    x = self._in_range(observer.predict(x, v_f, v_b), before)
                x = (observer.update(x, v_f, v_b, y) if good
                     else self._in_range(observer.predict(x, v_f, v_b), before))
            else:  # the time-varying Kalman filter, until its gain has converged
                for _ in range(seq - last - 1):
                    x, P = observer.predict_tv(x, P, v_f, v_b)
                    self._in_range(x, before)
                if good:
                    x, P = observer.update_tv(x, P, v_f, v_b, y)
                else:
                    x, P = observer.predict_tv(x, P, v_f, v_b)
                    self._in_range(x, before)
        self._P = P
        if good:
            self._last_v = (v_f, v_b)
        else:
            self.skipped += 1
        self._x = x
        self._last = seq
        return x

    def _in_range(self, x: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Keep a prediction x, in place, within the rig's mechanical stops.

        For predictions without a measurement to correct them; the linear model knows no
        stops. A stop is widened to `before` (where the prediction started) when that lies
        beyond it: the encoders' frame can put the stop elsewhere on a real rig, and a
        prediction must never pull an estimate back from where the measurements put it.
        Corrected estimates are left as the observer makes them."""
        (p_lo, p_hi), (e_lo, e_hi) = self._pitch_limits, self._elevation_limits
        apply_stops(x, (min(p_lo, before[0]), max(p_hi, before[0])),
                    (min(e_lo, before[2]), max(e_hi, before[2])))
        return x

    def _prior(self, seq: int, last: int | None, y: Sequence[float]) -> np.ndarray:
        """Return the estimate to start from: initial_estimate, joining a run with y's angles.

        Joining a run under way (a first seq above 0, or a gap of more than MAX_GAP) takes
        the measured angles from y: the configured ones belong to the run's start, and
        starting far from the encoders spikes the rate estimates."""
        if (last is None and seq == 0) or (last is not None and seq - last <= MAX_GAP):
            return self._x0
        x0 = self._x0.copy()
        x0[self._measured_index] = y
        return x0
