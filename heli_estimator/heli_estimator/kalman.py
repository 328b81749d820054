"""Discrete Kalman filter for Part IV (beyond the lab): the gain of the same
predict/correct estimator as heli_estimator.observer, chosen from noise covariances
instead of placed poles. Plain numpy/scipy, no ROS.

Model, on the exact zero-order-hold discretization the observer uses (Phi, Gamma):

    x_dot = A x + B (u + d) + w        d: input-voltage noise, intensity S (V^2 s)
                                       w: state noise, intensity W (per state)
    y_k   = C x_k + n_k                n_k: measurement noise, covariance R (rad^2)

R defaults to the sensors' own error, the model the simulator reads its angles with:
each encoder's quantization q^2/12 plus the white noise of std noise_std added after
it (heli_plant.encoder), the two independent.

W and S are continuous-time white-noise intensities (independent of the sample time);
the per-sample process-noise covariance is Q = int_0^T exp(A s) (W + B S B^T)
exp(A^T s) ds (Van Loan). The steady-state a-priori covariance P^- solves the filter
Riccati equation P^- = Phi P^- Phi^T - Phi P^- C^T (C P^- C^T + R)^-1 C P^- Phi^T + Q
(scipy.linalg.solve_discrete_are on the dual pair), and the gain of the correction
x_k|k = x_k|k-1 + L_d (y_k - C x_k|k-1) is L_d = P^- C^T (C P^- C^T + R)^-1. The
time-varying filter runs the same recursion from an initial covariance P0 of the
initial estimate, sample by sample, until its gain has converged to L_d.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from heli_common.parameters import ParameterError, positive_semidefinite, square_matrix
from heli_estimator.design import ObserverDesignError, poles_as_pairs, require_observable
from heli_estimator.observer import DiscreteObserver, zoh
from heli_plant.encoder import Encoders
from heli_plant.model import STATE_NAMES

METHODS = ("luenberger", "kalman")
#: Default state-noise intensity W (diagonal): white accelerations on the three rates,
#: (rad/s^2)^2 s; the angles get none of their own (they integrate the rates). The
#: pitch model (J_p p'' = L1 V_d, with the voltages the rig applied) is the one the
#: linear model gets right, so the pitch rate gets the least; elevation and travel
#: carry what the linearization leaves out (cos e, cos p, sin p, V_s~ p: a few
#: mrad/s^2 about the equilibrium), 1e-5 (rad/s^2)^2 s, i.e. a white acceleration of
#: 3e-3 rad/s^2 RMS in a 1 Hz band. Tuned on the seeded lockstep runs of
#: test/test_kalman.py: each state's error below the lab's fr = 8 observer's, with
#: three sensors and with two.
DEFAULT_PROCESS_NOISE = (0.0, 1e-6, 0.0, 1e-5, 0.0, 1e-5)
#: Default input-voltage noise intensity S (diagonal on [V_s, V_d]), V^2 s: none (the
#: node predicts with the voltages the rig applied, after saturation).
DEFAULT_INPUT_NOISE = (0.0, 0.0)
#: Default initial covariance of the time-varying filter: (0.1 rad)^2, (0.1 rad/s)^2.
DEFAULT_INITIAL_COVARIANCE = (1e-2,) * 6
#: The time-varying filter switches to the steady-state gain once its gain is this
#: close to it (largest entry of the difference, relative to L_d's largest entry).
CONVERGED_RTOL = 1e-6


class KalmanDesignError(ObserverDesignError):
    """A Kalman filter the configuration asks for that cannot be made."""


def symmetric(M: np.ndarray) -> np.ndarray:
    """(M + M^T) / 2: a covariance with the rounding dust of its products taken off."""
    return 0.5 * (M + M.T)


def measurement_variance(counts_per_rev: Sequence[int], measured: Sequence[str],
                         noise_std: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Return q^2/12 + sigma^2 per measured channel: the simulated sensors' error variance.

    Quantization plus the white noise_std added after it (heli_plant.encoder)."""
    try:
        return np.array(Encoders.of(counts_per_rev).measurement_variance(noise_std, measured))
    except ValueError as err:
        raise KalmanDesignError(str(err)) from None


def _matrix(name: str, values, n: int, strict: bool, what: str) -> np.ndarray:
    try:
        return positive_semidefinite(name, square_matrix(name, values, n), strict=strict)
    except ParameterError as err:
        raise KalmanDesignError(f"{err} ({what})") from None


def process_noise_intensity(A: np.ndarray, B: np.ndarray, process_noise, input_noise
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (W, S, W + B S B^T) from the parameter arrays, each checked symmetric and >= 0."""
    n, m = B.shape
    W = _matrix("process_noise", process_noise, n, False,
                "continuous state-noise intensity W, 6 entries (diagonal) or 36")
    S = _matrix("input_noise", input_noise, m, False,
                "continuous input-voltage noise intensity S on [V_s, V_d], 2 entries or 4")
    return W, S, W + B @ S @ B.T


def require_excited(A: np.ndarray, Qc: np.ndarray, tol: float = 1e-9) -> None:
    """Refuse process noise that leaves a mode of A that is not strictly stable undriven.

    PBH: rank [A - lambda I, Qc] = n for each eigenvalue with Re lambda >= 0, else the
    Riccati equation has no stabilizing solution and the filter would trust the model of
    that mode forever (all six modes of the Part IV model are integrators, at lambda = 0)."""
    n = A.shape[0]
    scale = float(np.max(np.abs(Qc)))
    if scale == 0.0:
        raise KalmanDesignError(
            "process_noise and input_noise are both zero: with no process noise the "
            "filter trusts the model forever and its gain is 0 (no correction); give the "
            f"rates some noise, e.g. process_noise: {list(DEFAULT_PROCESS_NOISE)}")
    G = Qc / scale
    for lam in np.linalg.eigvals(A):
        if lam.real < -1e-9:
            continue
        M = np.hstack((A - lam * np.eye(n), G))
        s = np.linalg.svd(M, compute_uv=False)
        rank = int(np.sum(s > tol * max(1.0, s[0])))
        if rank < n:
            _, _, Vh = np.linalg.svd(M.conj().T)
            left = Vh[-(n - rank):].conj()  # left null vectors: modes the noise misses
            names = [STATE_NAMES[i] for i in range(n) if np.max(np.abs(left[:, i])) > 1e-6]
            raise KalmanDesignError(
                f"process_noise and input_noise leave a mode at s={lam.real:.3g}"
                f"{lam.imag:+.3g}j undriven (rank {rank} of {n}; it involves "
                f"{', '.join(n.replace('_', ' ') for n in names)}): the filter would "
                "never correct it; give noise to the rates (process_noise entries 1, 3, 5) "
                "or to both voltages (input_noise)")


def van_loan(A: np.ndarray, Qc: np.ndarray, T: float) -> np.ndarray:
    """Return Q = int_0^T exp(A s) Qc exp(A^T s) ds by Van Loan's matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = expm(M * T)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return symmetric(Q)


@dataclass(frozen=True)
class KalmanDesign:
    """A steady-state Kalman gain and its sources, named as ObserverDesign's where alike."""

    measured: tuple[str, ...]
    C: np.ndarray
    L: np.ndarray          # the discrete Kalman gain L_d (there is no continuous L)
    poles: np.ndarray      # log(eig((I - L_d C) Phi)) / T: the error poles as s
    rank: int
    unobservable: tuple[str, ...]
    W: np.ndarray          # state-noise intensity
    S: np.ndarray          # input-voltage noise intensity
    Q_c: np.ndarray        # W + B S B^T
    Q: np.ndarray          # per-sample process-noise covariance (Van Loan)
    R: np.ndarray          # measurement-noise covariance
    P_prior: np.ndarray    # steady-state covariance of x_k|k-1
    P: np.ndarray          # steady-state covariance of x_k|k
    time_varying: bool = False
    P0: np.ndarray | None = None
    method: str = "kalman"
    rule: str = "kalman"
    r0: float = float("nan")

    @property
    def requested(self) -> np.ndarray:
        return self.poles

    @property
    def predicted_std(self) -> np.ndarray:
        """sqrt(diag(P)): the filter's own steady-state std of each state's estimate."""
        return np.sqrt(np.clip(np.diag(self.P), 0.0, None))

    def as_dict(self) -> dict:
        """Return the design as JSON-able values, poles as [re, im] pairs."""
        out = {
            "method": "kalman",
            "measured": list(self.measured),
            "observability_rank": self.rank,
            "unobservable": list(self.unobservable),
            "process_noise_W": self.W.tolist(),
            "input_noise_S": self.S.tolist(),
            "Q_discrete": self.Q.tolist(),
            "R": self.R.tolist(),
            "measurement_noise_std": [float(v) for v in np.sqrt(np.diag(self.R))],
            "L_discrete": self.L.tolist(),
            "poles": poles_as_pairs(self.poles),
            "P_prior": self.P_prior.tolist(),
            "P": self.P.tolist(),
            "predicted_std": {name: float(v) for name, v in zip(STATE_NAMES, self.predicted_std)},
            "time_varying": self.time_varying,
        }
        if self.time_varying:
            out["initial_covariance"] = self.P0.tolist()
        return out


@dataclass(frozen=True)
class KalmanFilter(DiscreteObserver):
    """The discrete filter: a DiscreteObserver with L_d plus the time-varying recursion from P0."""

    RC: np.ndarray = None  # type: ignore[assignment]  # R, for the recursion

    @property
    def time_varying(self) -> bool:
        return self.design.time_varying

    def as_dict(self) -> dict:
        """Return the design's as_dict plus the sample time and the error poles as z = exp(s T)."""
        after = {"unobservable": {"sample_time": self.T},
                 "poles": {"discrete_poles": poles_as_pairs(np.exp(self.design.poles * self.T))}}
        out: dict = {}
        for key, value in self.design.as_dict().items():
            out[key] = value
            out.update(after.get(key, {}))
        return out

    def start(self, x0: Sequence[float], y: Sequence[float]
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Return (x_0|0, P_0|0) of the prior x0: with P0's gain, or L_d (and None) if
        steady-state."""
        if not self.time_varying:
            return self.initial(x0, y), None
        return self._correct(np.asarray(x0, dtype=float), self.design.P0, y)

    def _correct(self, x_prior: np.ndarray, P_prior: np.ndarray, y
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        C = self.design.C
        PCt = P_prior @ C.T
        K = np.linalg.solve(C @ PCt + self.RC, PCt.T).T
        x = x_prior + K @ (np.asarray(y, dtype=float) - C @ x_prior)
        I_KC = np.eye(x.size) - K @ C
        P = I_KC @ P_prior @ I_KC.T + K @ self.RC @ K.T  # Joseph form: stays >= 0
        P = symmetric(P)
        scale = float(np.max(np.abs(self.L_d)))
        if float(np.max(np.abs(K - self.L_d))) <= CONVERGED_RTOL * scale:
            return x, None  # converged: the steady-state gain from here on
        return x, P

    def update_tv(self, x: np.ndarray, P: np.ndarray, v_f: float, v_b: float, y
                  ) -> tuple[np.ndarray, np.ndarray | None]:
        """(x_k|k, P_k|k) of the time-varying filter; P None once converged."""
        x_prior = self.predict(x, v_f, v_b)
        return self._correct(x_prior, self.Phi @ P @ self.Phi.T + self.design.Q, y)

    def predict_tv(self, x: np.ndarray, P: np.ndarray, v_f: float, v_b: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(x_k|k-1, P_k|k-1): a sample with no usable y (its covariance grows)."""
        return self.predict(x, v_f, v_b), self.Phi @ P @ self.Phi.T + self.design.Q


def design_kalman(A: np.ndarray, B: np.ndarray, measured: Sequence[str], T: float,
                  v_s_star: float, *, counts_per_rev: Sequence[int],
                  process_noise: Sequence[float] = DEFAULT_PROCESS_NOISE,
                  input_noise: Sequence[float] = DEFAULT_INPUT_NOISE,
                  measurement_noise: Sequence[float] = (),
                  noise_std: Sequence[float] = (0.0, 0.0, 0.0),
                  time_varying: bool = False,
                  initial_covariance: Sequence[float] = DEFAULT_INITIAL_COVARIANCE
                  ) -> KalmanFilter:
    """Design the steady-state discrete Kalman filter for y = C(measured) x at sample period T.

    measurement_noise: R's diagonal (one per measured channel) or R row-major; empty:
    measurement_variance. Raises KalmanDesignError (an ObserverDesignError) naming the
    parameter for covariances of the wrong size, not symmetric, Q not >= 0, R not > 0, an
    unobservable set, or noise that leaves a mode undriven."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    if not (math.isfinite(T) and T > 0):
        raise KalmanDesignError(f"sample time {T!r} must be a finite number > 0 (s)")
    measured = tuple(measured)
    C, obs = require_observable(A, measured)
    m = C.shape[0]
    W, S, Qc = process_noise_intensity(A, B, process_noise, input_noise)
    if len(measurement_noise) == 0:
        R = np.diag(measurement_variance(counts_per_rev, measured, noise_std))
    else:
        R = _matrix("measurement_noise", measurement_noise, m, True,
                    f"covariance of the {m} measured channel(s) {list(measured)} in rad^2, "
                    f"{m} entries (diagonal) or {m * m}; empty: each encoder's q^2/12 "
                    "plus noise_std^2")
    P0 = _matrix("initial_covariance", initial_covariance, n, False,
                 "covariance of initial_estimate, 6 entries (diagonal) or 36")
    require_excited(A, Qc)
    Phi, Gamma = zoh(A, B, T)
    Q = van_loan(A, Qc, T)
    P_prior = _solve_filter_dare(Phi, C, Q, R)
    PCt = P_prior @ C.T
    L_d = np.linalg.solve(C @ PCt + R, PCt.T).T
    I_LC = np.eye(n) - L_d @ C
    P = I_LC @ P_prior @ I_LC.T + L_d @ R @ L_d.T
    F = I_LC @ Phi
    G = I_LC @ Gamma
    poles_z = np.linalg.eigvals(F)
    if not (np.all(np.isfinite(L_d)) and np.max(np.abs(poles_z)) < 1.0):
        raise KalmanDesignError(
            f"the Kalman gain for process_noise={np.diag(W).tolist()}, input_noise="
            f"{np.diag(S).tolist()}, measurement_noise={np.diag(R).tolist()} is not "
            f"stable (largest |eig((I - L C) Phi)| = {np.max(np.abs(poles_z)):.9g}); "
            "give the process noise more weight against the measurement noise")
    poles_s = np.log(poles_z.astype(complex)) / T
    order = np.lexsort((poles_s.imag, poles_s.real))
    design = KalmanDesign(measured, C, L_d, poles_s[order], obs.rank, obs.unobservable,
                          W, S, Qc, Q, R, P_prior, symmetric(P),
                          time_varying=bool(time_varying),
                          P0=P0 if time_varying else None)
    M = np.hstack((F, G, L_d))
    return KalmanFilter(design, float(T), float(v_s_star), Phi, Gamma, L_d, F, G, M,
                        poles_z, RC=R)


def _solve_filter_dare(Phi: np.ndarray, C: np.ndarray, Q: np.ndarray,
                       R: np.ndarray) -> np.ndarray:
    """Return P^- of the filter Riccati equation (the dual pair's DARE), checked by its residual."""
    from scipy.linalg import solve_discrete_are

    try:
        P = solve_discrete_are(Phi.T, C.T, Q, R)
    except (ValueError, np.linalg.LinAlgError) as err:
        raise KalmanDesignError(f"the filter Riccati equation has no solution: {err}; "
                                "check process_noise, input_noise and measurement_noise") from None
    P = symmetric(P)
    PCt = P @ C.T
    residual = Phi @ (P - PCt @ np.linalg.solve(C @ PCt + R, PCt.T)) @ Phi.T + Q - P
    if not (np.all(np.isfinite(P)) and
            np.max(np.abs(residual)) <= 1e-6 * max(np.max(np.abs(P)), np.max(np.abs(Q)))):
        raise KalmanDesignError(
            "the filter Riccati equation was not solved accurately (residual "
            f"{np.max(np.abs(residual)):.3g}); the covariances are too far apart in scale")
    return P
