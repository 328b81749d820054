"""The discrete Luenberger observer the node runs each sample: the Part IV model
discretized exactly (zero-order hold) at the sample period, predicting with the
voltages the rig applied, correcting with the measured angles. Plain numpy, no ROS.

Discrete form (a "current" predictor-corrector estimator): with Phi = exp(A T) and
Gamma = int_0^T exp(A s) ds B,

    x_k|k-1 = Phi x_(k-1|k-1) + Gamma u_(k-1)      predict with the applied voltages
    x_k|k   = x_k|k-1 + L_d (y_k - C x_k|k-1)      correct with y_k of the same sample

so the estimate of sample k already uses y_k (no sample of delay for the controller).
Its error obeys e_k = (I - L_d C) Phi e_(k-1) - L_d n_k; L_d places
eig((I - L_d C) Phi) = exp(s_i T) for the continuous design's poles s_i (the exact
image of the continuous observer's poles), by duality
L_d = place(Phi^T, (C Phi)^T, exp(s T))^T.
u = [V_s - V_s*, V_d] with V_s = v_f + v_b, V_d = v_f - v_b from the Measurement (the
voltages held over [t_(k-1), t_k]) and V_s* of the rig the estimator believes in.

Per sample the node does one product with M = [F | G | L_d] (F = (I - L_d C) Phi,
G = (I - L_d C) Gamma), all precomputed: no python-control per sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from heli_estimator.design import (
    PLACEMENT_RTOL,
    ObserverDesign,
    ObserverDesignError,
    _fmt,
    estimate_noise_std,
    match_poles,
    place_dual,
    poles_as_pairs,
)


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (Phi, Gamma), input held over T: expm([[A, B], [0, 0]] T) = [[Phi, Gamma], [0, I]]."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    E = expm(block * T)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DiscreteObserver:
    """The observer of one design at one sample period, ready to run."""

    design: ObserverDesign
    T: float
    v_s_star: float
    Phi: np.ndarray
    Gamma: np.ndarray
    L_d: np.ndarray
    F: np.ndarray  # (I - L_d C) Phi: error dynamics
    G: np.ndarray  # (I - L_d C) Gamma
    M: np.ndarray  # [F | G | L_d]
    poles_z: np.ndarray  # eig(F), = exp(design.poles T)

    @property
    def measured(self) -> tuple[str, ...]:
        return self.design.measured

    @property
    def time_varying(self) -> bool:
        """Whether the gain changes per sample (a time-varying Kalman filter; never a
        Luenberger)."""
        return False

    def initial(self, x0: Sequence[float], y: Sequence[float]) -> np.ndarray:
        """x_0|0 from a prior x0 and the first sample's y (a correction, no prediction)."""
        x0 = np.asarray(x0, dtype=float)
        return x0 + self.L_d @ (np.asarray(y, dtype=float) - self.design.C @ x0)

    def update(self, x: np.ndarray, v_f: float, v_b: float, y: Sequence[float]) -> np.ndarray:
        """x_k|k from x_(k-1|k-1), the voltages applied over the last sample and y_k."""
        z = np.concatenate((x, (v_f + v_b - self.v_s_star, v_f - v_b), y))
        return self.M @ z

    def predict(self, x: np.ndarray, v_f: float, v_b: float) -> np.ndarray:
        """x_k|k-1 only: the model's prediction, for a sample whose y cannot be used."""
        return self.Phi @ x + self.Gamma @ np.array((v_f + v_b - self.v_s_star, v_f - v_b))

    def noise_std(self, measurement_noise_std: Sequence[float]) -> np.ndarray:
        """Return each state's steady-state estimate std under white measurement noise of that
        std."""
        return estimate_noise_std(self.F, self.L_d, measurement_noise_std)

    def as_dict(self) -> dict:
        """The continuous design's as_dict, then the sample time, L_d and eig(F)."""
        return {**self.design.as_dict(), "sample_time": self.T,
                "L_discrete": self.L_d.tolist(), "discrete_poles": poles_as_pairs(self.poles_z)}


def discretize(design: ObserverDesign, A: np.ndarray, B: np.ndarray, T: float,
               v_s_star: float) -> DiscreteObserver:
    """Return the discrete observer with error poles exp(s T); ObserverDesignError if it cannot.

    A pole beyond the Nyquist frequency, |Im s| >= pi/T, aliases."""
    if not (math.isfinite(T) and T > 0):
        raise ObserverDesignError(f"sample time {T!r} must be a finite number > 0 (s)")
    s = np.asarray(design.requested, dtype=complex)
    fast = [p for p in s if abs(p.imag) * T >= math.pi]
    if fast:
        raise ObserverDesignError(
            f"observer pole(s) {_fmt(fast)} oscillate at or beyond the Nyquist frequency "
            f"pi/T = {math.pi / T:.6g} rad/s of the {T:g} s sample time; use |Im| < pi/T")
    Phi, Gamma = zoh(A, B, T)
    C = design.C
    z = np.exp(s * T)
    try:
        L_d = place_dual(Phi, C @ Phi, z)
    except ValueError as err:
        raise ObserverDesignError(
            f"cannot place discrete observer poles exp({_fmt(s)} T): {err}") from None
    I_LC = np.eye(Phi.shape[0]) - L_d @ C
    F = I_LC @ Phi
    G = I_LC @ Gamma
    poles_z = np.linalg.eigvals(F)
    # Compare in the s-plane (log z / T): z crowds near 1 at 500 Hz, where a relative
    # error in z says little about the time constant.
    error = match_poles(np.log(poles_z.astype(complex)) / T, s)
    if not error <= PLACEMENT_RTOL:
        raise ObserverDesignError(
            f"discrete placement of exp({_fmt(s)} T) missed by {error:.3g} (relative), more "
            f"than {PLACEMENT_RTOL:g}")
    M = np.hstack((F, G, L_d))
    return DiscreteObserver(design, float(T), float(v_s_star), Phi, Gamma, L_d, F, G, M,
                            poles_z)
