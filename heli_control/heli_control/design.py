"""Gain design of every controller of the lab (docs/control.md), no ROS.

Pitch PD, travel-rate P, the course's elevation PID, LQR and LQR with integral action, on
heli_plant.model's part3_model with the controller's belief of V_s0. Each design is a frozen
dataclass the node swaps in whole; every refusal raises ParameterError naming the parameter,
its value and what would be right.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import control
import numpy as np

from heli_common.parameters import (
    ParameterError,
    finite,
    finite_array,
    one_of,
    positive,
    positive_semidefinite,
    square_matrix,
)
from heli_plant.model import Rig, part3_model

MODES = ("pd", "travel_rate", "lqr", "lqr_integral")
STATE_SOURCES = ("measurement", "estimate")
ANTI_WINDUP = ("back_calculation", "conditional_integration", "none")

#: The lab's tunings (docs/control.md), the defaults of each mode.
LAB_Q = {"lqr": (90.0, 25.0, 90.0), "lqr_integral": (90.0, 25.0, 90.0, 50.0, 40.0)}
LAB_R = (1.0, 1.0)
LAB_OMEGA0 = 2.5
LAB_ZETA = 1.0
LAB_K_RP = -0.5
LAB_ELEVATION_PID = (15.0, 5.0, 12.0)  # K_ep, K_ei, K_ed: the course's elevation PID
#: Back-calculation tracking time T_t, s: chosen by measurement on the lab's step
#: (docs/control.md, "Anti-windup"; heli_offline.anti_windup prints the comparison).
ANTI_WINDUP_TIME = 2.0

#: How far the controller's belief of V_s0 may stray from the rig file's, as a fraction:
#: another rig of the lab measures 7.0-7.7 V against this one's 6.6 V.
V_S0_TOLERANCE = 0.3

#: A closed-loop pole counts as stable when its real part is below this (rad/s): the
#: designs here have their slowest poles near -0.3, so this only catches poles on the
#: imaginary axis that rounding put a hair to its left.
STABILITY_MARGIN = 1e-6


# -- designs ------------------------------------------------------------------------------

@dataclass(frozen=True)
class PDDesign:
    """Pitch PD (Part II.1): V_d~ = K_pp (p_c - p) - K_pd p_dot.

    p/p_c = K1 K_pp / (s^2 + K1 K_pd s + K1 K_pp): w0^2 = K1 K_pp, 2 zeta w0 = K1 K_pd."""

    omega0: float
    zeta: float
    K1: float
    K_pp: float
    K_pd: float
    poles: tuple[complex, ...]

    def as_dict(self) -> dict[str, float]:
        """The gains and the (omega0, zeta) they come from."""
        return {"K_pp": self.K_pp, "K_pd": self.K_pd, "omega0": self.omega0, "zeta": self.zeta}


@dataclass(frozen=True)
class TravelRateDesign:
    """Travel-rate P (Part II.2): p_c = K_rp (lam_dot_c - lam_dot), rho = K3 K_rp.

    With the pitch loop the cascade's poles are the roots of s^3 + 2 zeta w0 s^2 + w0^2 s +
    rho w0^2."""

    K_rp: float
    K3: float
    rho: float
    poles: tuple[complex, ...]

    def as_dict(self) -> dict[str, float]:
        return {"K_rp": self.K_rp, "rho": self.rho}


@dataclass(frozen=True)
class ElevationPIDDesign:
    """The course's elevation PID: V_s~ = K_ep (e_c - e) + K_ei int(e_c - e) - K_ed e_dot.

    Closed loop s^3 + K2 K_ed s^2 + K2 K_ep s + K2 K_ei on e_ddot = K2 V_s~."""

    K_ep: float
    K_ei: float
    K_ed: float
    K2: float
    poles: tuple[complex, ...]

    def as_dict(self) -> dict[str, float]:
        return {"K_ep": self.K_ep, "K_ei": self.K_ei, "K_ed": self.K_ed}


@dataclass(frozen=True)
class LQRDesign:
    """LQR u = P r - K x on the Part III model.

    x = [p, p_dot, e_dot], u = [V_s~, V_d~], r = [p_c, e_dot_c]; with integral action x is
    augmented with [gamma, zeta], gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c."""

    integral: bool
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    P: np.ndarray
    S: np.ndarray  # Riccati solution
    poles: tuple[complex, ...]
    controllability_rank: int

    def as_dict(self) -> dict[str, Any]:
        """K, P and the weights they come from (A, B, C and S follow from the rig)."""
        return {"K": self.K.tolist(), "P": self.P.tolist(), "Q": self.Q.tolist(),
                "R": self.R.tolist(), "controllability_rank": self.controllability_rank,
                "integral": self.integral}


@dataclass(frozen=True)
class ControllerConfig:
    """Everything that decides the controller's gains, as plain values."""

    mode: str = "lqr"
    omega0: float = LAB_OMEGA0
    zeta: float = LAB_ZETA
    K_rp: float = LAB_K_RP
    K_ep: float = LAB_ELEVATION_PID[0]
    K_ei: float = LAB_ELEVATION_PID[1]
    K_ed: float = LAB_ELEVATION_PID[2]
    Q: tuple[float, ...] = LAB_Q["lqr"]
    R: tuple[float, ...] = LAB_R
    v_s0: float | None = None  # None: the rig file's
    anti_windup: str = "back_calculation"
    anti_windup_time: float = ANTI_WINDUP_TIME

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ControllerConfig:
        """Read a params file's controller section; unset gains take the lab's tuning of its
        mode."""
        for name, value in values.items():
            if name in cls.__dataclass_fields__ and value is not None:
                _check_type(name, value)
        mode = values.get("mode", cls.mode)
        kwargs = {"mode": mode, "Q": LAB_Q.get(mode, LAB_Q["lqr"])}
        for f in cls.__dataclass_fields__:
            if f in values and values[f] is not None:
                kwargs[f] = values[f]
        for name in ("Q", "R"):
            kwargs[name] = tuple(kwargs.get(name, getattr(cls, name)))
        return cls(**kwargs)

    def with_changes(self, **changes) -> ControllerConfig:
        for name in ("Q", "R"):
            if name in changes:
                changes[name] = tuple(changes[name])
        return replace(self, **changes)


_ARRAY_FIELDS = ("Q", "R")
_STRING_FIELDS = ("mode", "anti_windup")


def _check_type(name: str, value: Any) -> None:
    """Refuse a params-file value of a type the controller node would refuse.

    Numbers (ints too), arrays of numbers, strings: without this a string Q would be read
    letter by letter, a string omega0 in lqr mode ignored."""
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if name in _ARRAY_FIELDS:
        if not isinstance(value, (list, tuple)) or not all(number(v) for v in value):
            raise ParameterError(f"{name}={value!r} must be an array of numbers, "
                                 "e.g. [90.0, 25.0, 90.0]")
    elif name in _STRING_FIELDS:
        if not isinstance(value, str):
            raise ParameterError(f"{name}={value!r} must be a string")
    elif not number(value):
        raise ParameterError(f"{name}={value!r} must be a number")


@dataclass(frozen=True)
class ControllerDesign:
    """A complete design for one mode: its parts, closed-loop poles and the rig constants used."""

    config: ControllerConfig
    rig: Rig
    pd: PDDesign | None = None
    travel_rate: TravelRateDesign | None = None
    elevation: ElevationPIDDesign | None = None
    lqr: LQRDesign | None = None
    poles: tuple[complex, ...] = field(default=())

    @property
    def mode(self) -> str:
        return self.config.mode

    @property
    def V_s_star(self) -> float:
        return float(self.rig.V_s_star)

    def as_dict(self) -> dict[str, Any]:
        """Return the design as `heli design` prints it; keys that don't apply to the mode are
        absent."""
        out: dict[str, Any] = {"mode": self.mode, "v_s_star": self.V_s_star}
        for part in (self.lqr, self.pd, self.travel_rate, self.elevation):
            if part is not None:
                out.update(part.as_dict())
        out["closed_loop_poles"] = [[p.real, p.imag] for p in self.poles]
        if (self.lqr is not None and self.lqr.integral) or self.elevation is not None:
            out["anti_windup"] = self.config.anti_windup
        return out


# -- the pieces ----------------------------------------------------------------------------

def _roots(coefficients: Sequence[float]) -> tuple[complex, ...]:
    return tuple(complex(r) for r in sorted(np.roots(coefficients), key=lambda z: (z.real, z.imag)))


def _unstable(poles: Sequence[complex]) -> list[complex]:
    return [p for p in poles if p.real >= -STABILITY_MARGIN]


def pd_gains(omega0: float, zeta: float, K1: float) -> PDDesign:
    """K_pp = w0^2 / K1, K_pd = 2 zeta w0 / K1 (Part II.1 of the lab, docs/control.md)."""
    omega0 = positive("omega0", omega0)
    zeta = positive("zeta", zeta)
    K_pp = omega0**2 / K1
    K_pd = 2.0 * zeta * omega0 / K1
    return PDDesign(omega0, zeta, float(K1), K_pp, K_pd,
                    _roots([1.0, 2.0 * zeta * omega0, omega0**2]))


def travel_rate_gain(K_rp: float, K3: float, pd: PDDesign) -> TravelRateDesign:
    """Return rho = K3 K_rp; refused unless the cascade with the pitch loop is stable.

    Stable iff 0 < rho < 2 zeta w0 (Routh on s^3 + 2 zeta w0 s^2 + w0^2 s + rho w0^2)."""
    K_rp = finite("K_rp", K_rp)
    rho = K3 * K_rp
    if rho <= 0:
        raise ParameterError(
            f"K_rp={K_rp:g} gives rho = K3*K_rp = {rho:g}; needs rho > 0, i.e. K_rp of the "
            f"sign of K3={K3:.4g} ({'negative' if K3 < 0 else 'positive'})")
    w0, z = pd.omega0, pd.zeta
    poles = _roots([1.0, 2.0 * z * w0, w0**2, rho * w0**2])
    if _unstable(poles):
        raise ParameterError(
            f"K_rp={K_rp:g} gives rho={rho:g}, too fast for the pitch loop (w0={w0:g}, "
            f"zeta={z:g}): the cascade needs rho < 2*zeta*w0 = {2 * z * w0:g}, and the outer "
            "loop should be several times slower than the pitch loop")
    return TravelRateDesign(K_rp, float(K3), rho, poles)


def elevation_pid(K_ep: float, K_ei: float, K_ed: float, K2: float) -> ElevationPIDDesign:
    """The elevation PID's closed-loop poles on e_ddot = K2 V_s~; refused when unstable."""
    gains = {}
    for name, value in (("K_ep", K_ep), ("K_ei", K_ei), ("K_ed", K_ed)):
        v = finite(name, value)
        if v < 0:
            raise ParameterError(f"{name}={v:g} must be >= 0 (the elevation PID's gains are "
                                 "positive: more thrust when below the reference)")
        gains[name] = v
    K_ep, K_ei, K_ed = gains["K_ep"], gains["K_ei"], gains["K_ed"]
    if K_ei > 0:
        poles = _roots([1.0, K2 * K_ed, K2 * K_ep, K2 * K_ei])
    else:
        poles = _roots([1.0, K2 * K_ed, K2 * K_ep])
    bad = _unstable(poles)
    if bad:
        raise ParameterError(
            f"elevation PID K_ep={K_ep:g}, K_ei={K_ei:g}, K_ed={K_ed:g} is not stable on the "
            f"linear model (pole {bad[0]:.4g}); needs K_ep > 0, K_ed > 0 and "
            f"K2*K_ed*K_ep > K_ei (K2={K2:.4g})")
    return ElevationPIDDesign(K_ep, K_ei, K_ed, float(K2), poles)


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """rank [B, AB, ..., A^(n-1) B]."""
    return int(np.linalg.matrix_rank(control.ctrb(A, B)))


def _stabilizable(A: np.ndarray, B: np.ndarray) -> list[complex]:
    """The eigenvalues of A with Re >= 0 that B cannot move (PBH test); [] if stabilizable."""
    n = A.shape[0]
    stuck = []
    for lam in np.linalg.eigvals(A):
        if lam.real >= -STABILITY_MARGIN:
            M = np.hstack([A - lam * np.eye(n), B])
            if np.linalg.matrix_rank(M) < n:
                stuck.append(complex(lam))
    return stuck


#: Largest |K| entry an LQR design may have, V per rad (rad/s, rad s): beyond it a +-5 V
#: rig saturates on an error of 5 mrad, and the gain is the encoders' quantization noise
#: amplified onto the motors (the lab's gains are below 15; R = 1e-9 gives 1e4 and more).
K_MAX = 1000.0


def weights(Q_values: Any, R_values: Any, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Return Q (n x n, symmetric, >= 0) and R (m x m, symmetric, > 0) from parameter arrays."""
    Q = positive_semidefinite("Q", square_matrix("Q", Q_values, n))
    R = positive_semidefinite("R", square_matrix("R", R_values, m), strict=True)
    return Q, R


def integral_model(A: np.ndarray, B: np.ndarray, C: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Return (A_a, B_a) of x_a = [x, z], z_dot = C x - r (gamma, zeta of Part III.3)."""
    n, m = B.shape
    q = C.shape[0]
    A_a = np.block([[A, np.zeros((n, q))], [C, np.zeros((q, q))]])
    B_a = np.vstack([B, np.zeros((q, m))])
    return A_a, B_a


def lqr(A: np.ndarray, B: np.ndarray, C: np.ndarray, Q_values: Any, R_values: Any,
        integral: bool = False) -> LQRDesign:
    """Return K = lqr(A, B, Q, R) and the feed-forward P.

    Without integral action P = [C (B K - A)^-1 B]^-1 (y -> r in steady state); with it, LQR
    on the augmented model and P = the columns of K that multiply the outputs, [[K11, K13],
    [K21, K23]]."""
    A_d, B_d = integral_model(A, B, C) if integral else (A, B)
    n, m = B_d.shape
    Q, R = weights(Q_values, R_values, n, m)
    stuck = _stabilizable(A_d, B_d)
    if stuck:
        raise ParameterError(
            f"the {'integral-augmented ' if integral else ''}model is not stabilizable: "
            f"eigenvalue {stuck[0]:.4g} cannot be moved by the inputs (check v_s0 and the rig)")
    rank = controllability_rank(A_d, B_d)
    try:
        if integral:
            K, S, E = control.lqr(A, B, Q, R, integral_action=C)
        else:
            K, S, E = control.lqr(A, B, Q, R)
    except Exception as err:  # python-control/scipy refuse e.g. a Q that leaves modes unseen
        raise ParameterError(
            f"Q={np.diag(Q).tolist() if np.allclose(Q, np.diag(np.diag(Q))) else Q.tolist()} "
            f"with R gives no LQR solution ({' '.join(str(err).split())[:160]}); "
            "Q must weigh every state the inputs can move (detectability)") from None
    K = np.asarray(K, dtype=float)
    # The Riccati solver leaves 1e-16 dust where the model's structure has zeros; drop it
    # so that K and P read as the lab's (and print and publish that way).
    K[np.abs(K) < 1e-12 * np.abs(K).max()] = 0.0
    largest = float(np.abs(K).max())
    if not largest <= K_MAX:  # NaN too
        i, j = np.unravel_index(int(np.argmax(np.abs(K))), K.shape)
        raise ParameterError(
            f"Q and R={np.diag(R).tolist()} give gains up to |K[{i},{j}]|={largest:.4g} V per "
            f"unit of state, beyond the {K_MAX:g} a +-5 V rig can use (it would saturate "
            f"on an error of {5.0 / largest:.2g}, and amplify sensor noise as much): raise "
            "R or lower Q")
    poles = tuple(sorted((complex(p) for p in np.linalg.eigvals(A_d - B_d @ K)),
                         key=lambda z: (z.real, z.imag)))
    bad = _unstable(poles)
    if bad:
        raise ParameterError(
            f"Q leaves a closed-loop pole at {bad[0]:.4g}: every state must be weighed "
            "(a zero diagonal entry of Q with nothing else seeing that state leaves it "
            "unregulated); raise that entry of Q")
    if integral:
        # The lab's feed-forward: the proportional columns of the states that C reads.
        P = K[:, :A.shape[0]] @ C.T
    else:
        P = np.linalg.inv(C @ np.linalg.inv(B @ K - A) @ B)
    return LQRDesign(integral, A_d, B_d, C, Q, R, K, P, np.asarray(S, dtype=float), poles, rank)


# -- a whole controller -------------------------------------------------------------------

def check_config(config: ControllerConfig) -> None:
    """Refuses what no mode could use: an unknown mode or anti-windup, bad numbers."""
    one_of("mode", config.mode, MODES)
    one_of("anti_windup", config.anti_windup, ANTI_WINDUP)
    positive("anti_windup_time", config.anti_windup_time)
    if config.v_s0 is not None:
        positive("v_s0", config.v_s0)
    finite_array("Q", config.Q)
    finite_array("R", config.R)


def v_s0_bounds(rig: Rig) -> tuple[float, float]:
    """Return the (lo, hi) bounds, V, of the controller's v_s0 on a rig.

    lo = (1 - V_S0_TOLERANCE) v_s0, hi = min((1 + V_S0_TOLERANCE) v_s0, 2 v_max); hi itself
    is refused when it is 2 v_max (check_v_s0)."""
    p = rig.params
    return ((1 - V_S0_TOLERANCE) * p.v_s0, min((1 + V_S0_TOLERANCE) * p.v_s0, 2 * p.v_max))


def check_v_s0(rig: Rig, v_s0: float) -> None:
    """Refuse a belief of V_s0 the rig file does not allow.

    Beyond +-V_S0_TOLERANCE of its v_s0, or one whose feed-forward alone saturates a motor:
    V_s* (= v_s0 by the model's K_f) goes half to each motor, so V_s*/2 >= v_max leaves
    nothing to control with."""
    p = rig.params
    lo, hi = v_s0_bounds(rig)
    allowed = (f"allowed: {lo:.4g} to {hi:.4g} V, within {V_S0_TOLERANCE:.0%} of the rig "
               f"file's {p.v_s0:g} V and below 2 v_max = {2 * p.v_max:g} V")
    share = rig.with_params(v_s0=float(v_s0)).V_s_star / 2
    if share >= p.v_max:
        raise ParameterError(
            f"v_s0={v_s0:g} V: its feed-forward V_s*={2 * share:g} V alone puts "
            f"{share:g} V on each motor, at or beyond v_max={p.v_max:g} V ({allowed})")
    if not lo <= v_s0 <= hi:
        raise ParameterError(f"v_s0={v_s0:g} V is not a belief this rig allows ({allowed})")


def design_controller(rig: Rig, config: ControllerConfig) -> ControllerDesign:
    """Design config.mode's gains for rig; ParameterError, naming the parameter, if refused."""
    check_config(config)
    if config.v_s0 is not None:
        check_v_s0(rig, config.v_s0)
    if config.anti_windup_time < rig.params.sample_time:
        raise ParameterError(
            f"anti_windup_time={config.anti_windup_time:g} s must be >= the sample time "
            f"{rig.params.sample_time:g} s (a shorter one over-corrects the integrators)")
    if config.v_s0 is not None and config.v_s0 != rig.params.v_s0:
        rig = rig.with_params(v_s0=float(config.v_s0))
    mode = config.mode
    if mode in ("pd", "travel_rate"):
        pd = pd_gains(config.omega0, config.zeta, rig.K1)
        elevation = elevation_pid(config.K_ep, config.K_ei, config.K_ed, rig.K2)
        travel = None
        pitch_poles = pd.poles
        if mode == "travel_rate":
            travel = travel_rate_gain(config.K_rp, rig.K3, pd)
            pitch_poles = travel.poles
        return ControllerDesign(config, rig, pd=pd, travel_rate=travel, elevation=elevation,
                                poles=tuple(pitch_poles) + tuple(elevation.poles))
    A, B, C = part3_model(rig)
    design = lqr(A, B, C, config.Q, config.R, integral=(mode == "lqr_integral"))
    return ControllerDesign(config, rig, lqr=design, poles=design.poles)
