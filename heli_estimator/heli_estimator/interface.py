"""The seam for an estimator of one's own (docs/your-own-controller.md), no ROS.

StateEstimator is what the node calls each sample, EstimatorReport what it publishes of it,
SafeEstimator the guard every estimator runs inside. The node keeps the lockstep seq rule
itself: an estimator sees each sample once, in increasing seq (gaps where samples were
lost), and reset() before the first sample of a restarted run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from heli_common.plugins import PluginError, load_class, require_methods

#: The methods a StateEstimator has, with the arguments the node passes.
ESTIMATOR_METHODS = {"step": ("seq", "y", "v_f", "v_b"), "reset": (), "report": ()}


@dataclass(frozen=True)
class EstimatorReport:
    """What /heli/estimator/status says of the estimator; what does not apply stays empty or 0."""

    method: str
    measured: tuple[str, ...] = ()
    L: np.ndarray | None = None  # the gain (heli_msgs EstimatorStatus.l)
    poles: tuple[complex, ...] = ()  # error poles, continuous time
    observability_rank: int = 0
    unobservable: tuple[str, ...] = ()
    Q: np.ndarray | None = None  # Kalman: per-sample process-noise covariance
    R: np.ndarray | None = None  # Kalman: measurement-noise covariance

    def as_dict(self) -> dict:
        """Return what applies, JSON-ready: poles as [re, im] pairs, matrices as nested lists."""
        out: dict = {"method": self.method, "measured": list(self.measured),
                     "poles": [[complex(p).real, complex(p).imag] for p in self.poles]}
        for name in ("L", "Q", "R"):
            value = getattr(self, name)
            if value is not None:
                out[name] = np.asarray(value, dtype=float).tolist()
        if self.observability_rank:
            out["observability_rank"] = int(self.observability_rank)
        if self.unobservable:
            out["unobservable"] = list(self.unobservable)
        return out


@runtime_checkable
class StateEstimator(Protocol):
    """A per-sample state estimator, as the estimator node runs it."""

    def step(self, seq: int, y: Sequence[float], v_f: float, v_b: float
             ) -> Sequence[float]:
        """Return x_k|k = [p, p_dot, e, e_dot, travel, travel_rate] (rad, rad/s) for sample seq.

        y = (pitch, elevation, travel) in rad; v_f, v_b: the voltages applied over the
        sample before it (V, after saturation)."""
        ...

    def reset(self) -> None:
        """Start afresh at the next sample (a restarted simulator)."""
        ...

    def report(self) -> EstimatorReport:
        """The design in force, for /heli/estimator/status."""
        ...


def load_estimator(spec: str, rig) -> StateEstimator:
    """Load `package.module:Class` as Class(rig); PluginError says what is wrong."""
    cls = load_class(spec)
    try:
        estimator = cls(rig)
    except Exception as err:
        raise PluginError(f"{cls.__name__}(rig) raised {type(err).__name__}: {err}") from None
    require_methods(estimator, ESTIMATOR_METHODS)
    try:
        report = estimator.report()
    except Exception as err:
        raise PluginError(f"report() raised {type(err).__name__}: {err}") from None
    if not isinstance(report, EstimatorReport):
        raise PluginError(f"report() returned {type(report).__name__}, not an "
                          "heli_estimator.interface.EstimatorReport")
    return estimator


#: rad beyond the stops a measured angle may be (the bridge's fault_margin): beyond,
#: the rig cannot be there and the sample is wrong.
ANGLE_MARGIN = 0.15


#: |travel| beyond this (rad, 160 000 turns) is no rig's: a wrong sample.
TRAVEL_MAX = 1e6


def angle_bounds(rig, margin: float = ANGLE_MARGIN) -> tuple[float, ...]:
    """Return (pitch lo, hi, elevation lo, hi, |travel|, |v_f|, |v_b| max) a measurement can
    show.

    The stops widened by margin (the elevation's lower end the lower stop or the encoder's
    zero), TRAVEL_MAX, and v_max (the voltages are those applied)."""
    (p_lo, p_hi), (e_lo, e_hi) = rig.params.pitch_limits, rig.params.elevation_limits
    return (p_lo - margin, p_hi + margin, min(e_lo, rig.params.elevation_offset) - margin,
            e_hi + margin, TRAVEL_MAX, rig.params.v_max + 1e-9)


class SafeEstimator:
    """An estimator that never takes the node down: six finite numbers, or None.

    None (no estimate; the node publishes NaN, which the controller answers as a bad sample)
    when step raised or gave anything else, or when the measured pitch or elevation is
    beyond `bounds` (None: no check); the estimator is then not stepped, so one wrong sample
    does not pull the estimate off. A NaN measurement goes to the estimator, which predicts
    through it."""

    def __init__(self, estimator: StateEstimator, bounds: tuple[float, ...] | None = None):
        self.estimator = estimator
        self.bounds = bounds
        #: Samples with no estimate because the estimator failed, the last reason, and
        #: whether the last sample was one of them.
        self.failures = 0
        self.error = ""
        self.failing = False

    def step(self, seq: int, y: Sequence[float], v_f: float, v_b: float
             ) -> np.ndarray | None:
        b = self.bounds
        if b is not None:
            p, e, lam = y[0], y[1], y[2]
            # NaN compares false both ways: it passes here, to be predicted through.
            if (p < b[0] or p > b[1] or e < b[2] or e > b[3] or abs(lam) > b[4]
                    or abs(v_f) > b[5] or abs(v_b) > b[5]):
                return self._fail(
                    f"measured pitch={p:g}, elevation={e:g}, travel={lam:g}, v_f={v_f:g}, "
                    f"v_b={v_b:g} beyond what the rig can show (pitch [{b[0]:g}, {b[1]:g}], "
                    f"elevation [{b[2]:g}, {b[3]:g}] rad, |travel| <= {b[4]:g} rad, |v| <= "
                    f"{b[5]:g} V): not estimated")
        try:
            answer = self.estimator.step(seq, y, v_f, v_b)
        except Exception as err:
            return self._fail(f"step raised {type(err).__name__}: {err}")
        try:
            x = np.asarray(answer, dtype=float)
        except (TypeError, ValueError):
            x = None
        if x is None or x.shape != (6,) or not all(map(math.isfinite, x.tolist())):
            return self._fail(f"step returned {answer!r}, not six finite numbers")
        self.failing = False
        return x

    def reset(self) -> bool:
        """reset() of the estimator; False (and counted) when it raised."""
        try:
            self.estimator.reset()
        except Exception as err:
            self._fail(f"reset raised {type(err).__name__}: {err}")
            return False
        return True

    def _fail(self, why: str) -> None:
        self.failures += 1
        self.error = why
        self.failing = True
        return None
