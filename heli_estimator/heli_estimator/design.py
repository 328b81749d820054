"""Luenberger observer design for Part IV (docs/estimation.md), no ROS.

Observability of a measured set, the lab's arc rule for the poles, pole placement of L.
Model: x = [p, p_dot, e, e_dot, lam, lam_dot], x_dot = A x + B u, y = C x with C picking the
measured angles (heli_plant.model.output_matrix). The error obeys e_dot = (A - L C) e; L =
place(A^T, C^T, poles)^T (Tits-Yang, as control.place). Placement is checked by the
eigenvalues, never by L's entries (MIMO placement is not unique).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from heli_plant.model import STATE_NAMES, output_matrix

#: Number of observer poles (the six states of Part IV).
N_STATES = 6
#: The lab's arc: r = fr * r0, phi evenly over [-spread, spread] (steps pi/20 for pi/8).
DEFAULT_FR = 8.0
DEFAULT_SPREAD = math.pi / 8
#: Placed poles must match the requested ones to this relative error.
PLACEMENT_RTOL = 1e-6
#: Tits-Yang robustness sweeps per placement (see place_dual).
PLACE_MAXITER = 3
#: Two requested poles closer than this (relative) count as the same pole.
REPEAT_RTOL = 1e-9


class ObserverDesignError(ValueError):
    """An observer that cannot be made; for an unobservable set `rank` and `unobservable` say
    why."""

    def __init__(self, message: str, rank: int | None = None,
                 unobservable: tuple[str, ...] = ()):
        super().__init__(message)
        self.rank = rank
        self.unobservable = tuple(unobservable)


# -- observability ------------------------------------------------------------------------

@dataclass(frozen=True)
class Observability:
    """rank of O = [C; CA; ...; CA^(n-1)] and the states outside its observable subspace."""

    rank: int
    n: int
    unobservable: tuple[str, ...]

    @property
    def observable(self) -> bool:
        return self.rank == self.n


def observability(A: np.ndarray, C: np.ndarray,
                  names: Sequence[str] = STATE_NAMES) -> Observability:
    """Return rank(O) and the states whose unit vector is not in the observable subspace.

    O = [C; C A; ...; C A^(n-1)] = control.obsv(A, C); the observable subspace is its row
    space, the complement of null(O)."""
    O = control.obsv(A, C)
    n = O.shape[1]
    if len(names) != n:
        raise ValueError(f"{len(names)} state names for {n} states")
    _, s, Vt = np.linalg.svd(O)
    tol = max(O.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0)
    rank = int(np.sum(s > tol))
    null = Vt[rank:]  # orthonormal rows spanning null(O)
    # e_i lies in row(O) iff it is orthogonal to null(O): column i of the null basis is 0.
    hidden = np.linalg.norm(null, axis=0) if null.size else np.zeros(n)
    unobservable = tuple(name for name, h in zip(names, hidden) if h > 1e-8)
    return Observability(rank, n, unobservable)


def measured_observability(A: np.ndarray, measured: Sequence[str]) -> Observability:
    return observability(A, output_matrix(measured))


def require_observable(A: np.ndarray,
                       measured: Sequence[str]) -> tuple[np.ndarray, Observability]:
    """Return (C, observability) of a measured set; ObserverDesignError if it is unobservable."""
    measured = list(measured)
    try:
        C = output_matrix(measured)
    except ValueError as err:
        raise ObserverDesignError(f"measured: {err}") from None
    obs = observability(A, C)
    if not obs.observable:
        raise ObserverDesignError(
            f"measured={measured} is not observable: rank {obs.rank} of {obs.n}; "
            f"unobservable: {', '.join(s.replace('_', ' ') for s in obs.unobservable)} "
            "(their motion never reaches the measured angles); measure more, e.g. "
            "[elevation, travel] or [pitch, elevation, travel]",
            rank=obs.rank, unobservable=obs.unobservable)
    return C, obs


# -- poles ----------------------------------------------------------------------------------

def controller_radius(controller_poles: Sequence[complex]) -> float:
    """r0 = max |eig(A_a - B_a K)| of the controller's closed-loop poles."""
    poles = np.asarray(list(controller_poles), dtype=complex)
    if poles.size == 0:
        raise ObserverDesignError("no controller closed-loop poles: the arc rule needs "
                                  "r0 = max |eig(A_a - B_a K)| of the controller in use")
    if not np.all(np.isfinite(poles)):
        raise ObserverDesignError(f"controller poles {_fmt(poles)} must be finite")
    r0 = float(np.max(np.abs(poles)))
    if r0 <= 0:
        raise ObserverDesignError("controller poles are all at 0: no radius r0 > 0 for the arc")
    return r0


def arc_poles(r0: float, fr: float = DEFAULT_FR, spread: float = DEFAULT_SPREAD,
              n: int = N_STATES) -> np.ndarray:
    """Return the lab's arc -fr r0 exp(j phi), phi = linspace(-spread, spread, n).

    Index 0 is phi = -spread, the pole with the positive imaginary part."""
    if not (math.isfinite(r0) and r0 > 0):
        raise ObserverDesignError(f"r0={r0!r} must be a finite number > 0")
    if not (math.isfinite(fr) and fr > 0):
        raise ObserverDesignError(f"fr={fr!r} must be a finite number > 0 (the lab uses 8)")
    if not (math.isfinite(spread) and 0 <= spread < math.pi / 2):
        raise ObserverDesignError(
            f"spread={spread!r} must be in [0, pi/2) rad; at pi/2 or more the arc reaches "
            "the right half-plane (the lab uses pi/8)")
    phi = np.linspace(-spread, spread, n)
    return -fr * r0 * np.exp(1j * phi)


def apply_overrides(poles: Sequence[complex],
                    overrides: Sequence[tuple[int, complex]]) -> np.ndarray:
    """Replace poles by index, e.g. the lab's two-sensor tuning [(0, -1.5+0.25j), (5,
    -1.5-0.25j)]."""
    out = np.array(list(poles), dtype=complex)
    for index, pole in overrides:
        if not (isinstance(index, (int, np.integer)) and 0 <= index < out.size):
            raise ObserverDesignError(
                f"pole override index {index!r} must be an integer in 0..{out.size - 1}")
        out[index] = complex(pole)
    return out


def pairs_to_poles(name: str, values: Sequence[float]) -> np.ndarray:
    """Poles from a flat parameter array [re0, im0, re1, im1, ...]."""
    values = [float(v) for v in values]
    if len(values) % 2:
        raise ObserverDesignError(
            f"{name} has {len(values)} numbers; needs [re, im] pairs, e.g. "
            "[-20.0, 5.0, -20.0, -5.0, ...]")
    if not all(math.isfinite(v) for v in values):
        raise ObserverDesignError(f"{name}={values} must hold finite numbers only")
    return np.array([complex(values[i], values[i + 1]) for i in range(0, len(values), 2)])


def triples_to_overrides(name: str, values: Sequence[float]) -> list[tuple[int, complex]]:
    """Overrides from a flat parameter array [index, re, im, index, re, im, ...]."""
    values = [float(v) for v in values]
    if len(values) % 3:
        raise ObserverDesignError(
            f"{name} has {len(values)} numbers; needs [index, re, im] triples, e.g. the lab's "
            "[0, -1.5, 0.25, 5, -1.5, -0.25]")
    out = []
    for i in range(0, len(values), 3):
        index, re, im = values[i:i + 3]
        if not index.is_integer():
            raise ObserverDesignError(f"{name}: index {index} must be a whole number 0..5")
        if not (math.isfinite(re) and math.isfinite(im)):
            raise ObserverDesignError(f"{name}: pole {re} + {im}j must be finite")
        out.append((int(index), complex(re, im)))
    return out


def check_poles(poles: Sequence[complex], n: int, rank_c: int) -> np.ndarray:
    """Check poles for placement: n, finite, in the open LHP, conjugate pairs, each <= rank(C)
    times."""
    poles = np.asarray(list(poles), dtype=complex)
    if poles.size != n:
        raise ObserverDesignError(f"{poles.size} observer poles given; the model has {n} states")
    if not np.all(np.isfinite(poles)):
        raise ObserverDesignError(f"observer poles {_fmt(poles)} must be finite")
    unstable = [p for p in poles if p.real >= 0]
    if unstable:
        raise ObserverDesignError(
            f"observer pole(s) {_fmt(unstable)} not in the left half-plane: the estimate "
            "error would not decay; every pole needs a real part < 0")
    for p in poles:
        if abs(p.imag) > 0:
            mates = np.sum(_close(poles, p.conjugate()))
            if mates != np.sum(_close(poles, p)):
                raise ObserverDesignError(
                    f"observer pole {_fmt([p])} has no conjugate {_fmt([p.conjugate()])}: "
                    "a real gain L needs complex poles in conjugate pairs")
    for p in poles:
        count = int(np.sum(_close(poles, p)))
        if count > rank_c:
            raise ObserverDesignError(
                f"observer pole {_fmt([p])} is repeated {count} times; with {rank_c} measured "
                f"channel(s) (rank(C) = {rank_c}) a pole can be placed at most {rank_c} "
                "times (spread poles apart, e.g. spread > 0)")
    return poles


def _close(poles: np.ndarray, p: complex) -> np.ndarray:
    return np.abs(poles - p) <= REPEAT_RTOL * max(1.0, abs(p))


def _fmt(poles) -> str:
    return "[" + ", ".join(f"{complex(p).real:.6g}{complex(p).imag:+.6g}j" for p in poles) + "]"


def match_poles(achieved: Sequence[complex], requested: Sequence[complex]) -> float:
    """Return max |a - r| / |r|, each requested pole paired with the nearest unpaired achieved
    one."""
    left = list(complex(a) for a in achieved)
    worst = 0.0
    for r in sorted((complex(r) for r in requested), key=lambda z: (z.real, z.imag)):
        j = int(np.argmin([abs(a - r) for a in left]))
        worst = max(worst, abs(left.pop(j) - r) / max(abs(r), 1e-300))
    return worst


def place_dual(A: np.ndarray, C: np.ndarray, poles: Sequence[complex]) -> np.ndarray:
    """Return L with eig(A - L C) = poles: L = place(A^T, C^T, poles)^T (Tits-Yang).

    control.place is scipy's place_poles(method="YT") with up to 30 robustness sweeps; this
    uses PLACE_MAXITER. The sweeps only refine the eigenvector conditioning (the poles are
    placed after the first): for y = [p, e, lam] they converge in 3 and give control.place's
    L; for y = [e, lam] they never converge and cost 120 ms for the same L, and a redesign
    runs between two samples."""
    from scipy.signal import place_poles

    with warnings.catch_warnings():
        # Tits-Yang warns when its robustness measure has not converged; the poles are
        # placed all the same, and callers check them by eig(A - L C).
        warnings.filterwarnings("ignore", "Convergence was not reached", UserWarning)
        result = place_poles(np.asarray(A, dtype=float).T, np.asarray(C, dtype=float).T,
                             np.asarray(poles, dtype=complex), method="YT",
                             maxiter=PLACE_MAXITER)
    return np.asarray(result.gain_matrix).T


# -- the design -----------------------------------------------------------------------------

@dataclass(frozen=True)
class ObserverDesign:
    """A placed Luenberger observer: x_hat_dot = A x_hat + B u + L (y - C x_hat)."""

    measured: tuple[str, ...]
    C: np.ndarray
    L: np.ndarray
    poles: np.ndarray  # eig(A - L C), in the order requested
    requested: np.ndarray
    rank: int
    unobservable: tuple[str, ...]
    method: str = "luenberger"
    #: How the poles were chosen: "arc", "arc+overrides" or "explicit".
    rule: str = "arc"
    r0: float = float("nan")
    fr: float = float("nan")
    spread: float = float("nan")

    def as_dict(self) -> dict:
        """Return the design as JSON-able values, poles as [re, im] pairs, with the arc it came
        from."""
        out = {
            "method": self.method,
            "measured": list(self.measured),
            "observability_rank": self.rank,
            "unobservable": list(self.unobservable),
            "L": self.L.tolist(),
            "poles": poles_as_pairs(self.poles),
            "rule": self.rule,
        }
        if self.rule != "explicit":
            out.update(r0=self.r0, fr=self.fr, spread=self.spread)
        return out


def design_observer(A: np.ndarray, measured: Sequence[str], *,
                    poles: Sequence[complex] | None = None,
                    controller_poles: Sequence[complex] | None = None,
                    fr: float = DEFAULT_FR, spread: float = DEFAULT_SPREAD,
                    overrides: Sequence[tuple[int, complex]] = ()) -> ObserverDesign:
    """Design the observer gain for y = C(measured) x; ObserverDesignError if it cannot be made.

    Poles: explicit `poles`, or the lab's arc around the controller's closed-loop poles (r =
    fr max|controller_poles|) with optional per-pole overrides."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    measured = tuple(measured)
    C, obs = require_observable(A, measured)
    r0 = float("nan")
    if poles is not None and len(poles):
        requested = np.asarray(list(poles), dtype=complex)
        rule = "explicit"
        if overrides:
            requested = apply_overrides(requested, overrides)
    else:
        if controller_poles is None:
            raise ObserverDesignError("the arc rule needs the controller's closed-loop poles "
                                      "(or give explicit observer poles)")
        r0 = controller_radius(controller_poles)
        requested = apply_overrides(arc_poles(r0, fr, spread, n), overrides)
        rule = "arc+overrides" if overrides else "arc"
    rank_c = int(np.linalg.matrix_rank(C))
    requested = check_poles(requested, n, rank_c)
    try:
        L = place_dual(A, C, requested)
    except ValueError as err:
        raise ObserverDesignError(f"cannot place observer poles {_fmt(requested)}: {err}") from None
    achieved = np.linalg.eigvals(A - L @ C)
    error = match_poles(achieved, requested)
    if not error <= PLACEMENT_RTOL:
        raise ObserverDesignError(
            f"placement of {_fmt(requested)} missed by {error:.3g} (relative), more than "
            f"{PLACEMENT_RTOL:g}: eig(A - L C) = {_fmt(achieved)}")
    ordered = _in_requested_order(achieved, requested)
    return ObserverDesign(measured, C, L, ordered, requested, obs.rank, obs.unobservable,
                          rule=rule, r0=r0,
                          fr=float(fr) if rule != "explicit" else float("nan"),
                          spread=float(spread) if rule != "explicit" else float("nan"))


def _in_requested_order(achieved, requested) -> np.ndarray:
    left = list(complex(a) for a in achieved)
    out = []
    for r in requested:
        j = int(np.argmin([abs(a - r) for a in left]))
        out.append(left.pop(j))
    return np.array(out)


def poles_as_pairs(poles: Sequence[complex]) -> list[list[float]]:
    """[[re, im], ...] for reports."""
    return [[float(complex(p).real), float(complex(p).imag)] for p in poles]


def estimate_noise_std(F: np.ndarray, L_d: np.ndarray, noise_std: Sequence[float]) -> np.ndarray:
    """Return each estimate error's steady-state std under white measurement noise n_k.

    e_k = F e_(k-1) - L_d n_k: sqrt(diag(P)), P = F P F^T + L_d N L_d^T (discrete Lyapunov)."""
    from scipy.linalg import solve_discrete_lyapunov

    N = np.diag(np.asarray(noise_std, dtype=float) ** 2)
    P = solve_discrete_lyapunov(F, L_d @ N @ L_d.T, method="bilinear")
    return np.sqrt(np.clip(np.diag(P), 0.0, None))
