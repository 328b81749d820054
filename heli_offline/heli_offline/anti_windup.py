"""The anti-windup comparison of docs/control.md, flown offline under each scheme.

Each lab scenario with integral action, and the figures of its elevation-rate step.

    python -m heli_offline.anti_windup [SCENARIO ...]      # the tables of docs/control.md
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from heli_control.design import ANTI_WINDUP_TIME, ControllerDesign
from heli_control.laws import Gains, Law, affine_matrices
from heli_estimator.observer import zoh
from heli_offline.trace import REFERENCE_FIELDS, LawFactory, Trace, fly
from heli_plant.model import PART3_STATES, part3_model
from heli_plant.plant import saturate_motors

__all__ = ["REFERENCE_FIELDS", "SCENARIOS", "SCHEMES", "UNSATURATED", "Scheme", "Trace",
           "fly", "rows", "step_figures"]

#: The scenarios whose elevation-rate step saturates the motors (the others never do).
SCENARIOS = ("part3_lqr_integral", "part4_observer", "part4_two_sensors_kalman")
#: The scenarios with integral action whose motors never saturate: every scheme flies
#: them alike (the anti-windup acts only while the motors saturate).
UNSATURATED = ("part2_pd", "part2_travel_rate", "part4_two_sensors")


# -- schemes ------------------------------------------------------------------------------

def conditioning(gains: Gains, design: ControllerDesign) -> Law:
    """Hanus's conditioning technique: back-calculation with gain H_r F_r^+ in place of G^+/T_t.

    The integrators see the realizable reference r^r, for which the law asks what the motors
    give (F_r r^r = u_sat - F_x x - G z): z_dot = H_x x + H_r r + H_r F_r^+ (u_sat - u) (for
    a PI loop, T_t = T_i = K_p/K_i)."""
    M = affine_matrices(design)
    gain = M["Hr"] @ np.linalg.pinv(M["Fr"])
    return Law(replace(gains, aw=tuple((float(a), float(b)) for a, b in gain), hold=None))


class ModelRecovery(Law):
    """Model-recovery anti-windup (Zaccarian and Teel) on the Part III model; LQR modes only.

    x_aw follows the linear model driven by what saturation took away, x_aw+ = Phi x_aw +
    Gamma (u_sat - u_c); the law runs on x - x_aw, so it sees the unsaturated loop's
    response, and u = u_c + K_aw x_aw brings x_aw back to 0 (K_aw = -K)."""

    def __init__(self, gains: Gains, design: ControllerDesign):
        super().__init__(gains)
        A, B, _ = part3_model(design.rig)
        self._Phi, self._Gamma = zoh(A, B, gains.dt)
        self._K_aw = -design.lqr.K[:, :A.shape[0]]
        self._x_aw = np.zeros(A.shape[0])

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "_x_aw"):
            self._x_aw[:] = 0.0

    def step(self, x, r, t_ns):
        x = list(x)
        for j, i in enumerate(PART3_STATES):
            x[i] -= self._x_aw[j]
        super().step(x, r, t_ns)
        v_s, v_d = self.demand  # u_c: the law on x - x_aw, before saturation
        u_s, u_d = v_s + self._K_aw[0] @ self._x_aw, v_d + self._K_aw[1] @ self._x_aw
        f, b = saturate_motors(u_s, u_d, self.gains.v_max)
        s, d = f + b, f - b
        self.saturated = abs(s - u_s) > 1e-12 or abs(d - u_d) > 1e-12
        self._x_aw = self._Phi @ self._x_aw + self._Gamma @ np.array((s - v_s, d - v_d))
        return s, d


@dataclass(frozen=True)
class Scheme:
    """An anti-windup to compare: controller parameters over the scenario's, and its law."""

    label: str
    controller: dict = field(default_factory=dict)
    law: LawFactory | None = None


def back_calculation(T_t: float) -> Scheme:
    default = " (the default)" if T_t == ANTI_WINDUP_TIME else ""
    return Scheme(f"back-calculation, T_t = {T_t:g} s{default}",
                  {"anti_windup": "back_calculation", "anti_windup_time": T_t})


SCHEMES = (
    *(back_calculation(T_t) for T_t in (0.05, 0.3, 0.5, 0.7, 1.0, 1.5, 1.75, 2.0, 2.25, 2.5)),
    Scheme("conditioning (Hanus)", {"anti_windup": "none"}, conditioning),
    Scheme("conditional integration", {"anti_windup": "conditional_integration"}),
    Scheme("model recovery (MRAW)", {"anti_windup": "none"}, ModelRecovery),
    Scheme("none", {"anti_windup": "none"}),
)


# -- the step's figures -------------------------------------------------------------------

@dataclass(frozen=True)
class StepFigures:
    """The elevation-rate step [t_start, t_end) of a flight and what followed it.

    Until the next reference change: the elevation rate at the step's last sample, the
    samples saturated, the elevation's peak and how far it sank back. Over the flight: the
    closest approach to the upper stop and the time on it; each pitch step's final pitch and
    overshoot."""

    t_start: float
    t_end: float
    rate_at_end: float
    saturated_samples: int
    peak: float
    t_peak: float
    sink: float
    below_upper_stop: float
    on_upper_stop: float
    pitch_steps: tuple[tuple[float, float, float], ...]  # (reference, value at end, overshoot %)

    def as_row(self) -> tuple[str, ...]:
        pitch = "; ".join(f"{v:.3f} ({o:.1f} %)" for _, v, o in self.pitch_steps)
        return (f"{self.rate_at_end:.3f}", f"{self.saturated_samples}", f"{self.peak:.3f}",
                f"{self.sink:.3f}", f"{self.below_upper_stop:.3f}", f"{self.on_upper_stop:.3f}",
                pitch)


def _changes(values: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.diff(values) != 0.0) + 1


def step_figures(flight: Trace) -> StepFigures:
    """The figures of the flight's first elevation-rate step (ValueError if none)."""
    rate_ref = flight.r[:, 1]
    edges = _changes(rate_ref)
    if edges.size < 2:
        raise ValueError("the flight has no elevation-rate step that ends")
    k0, k1 = int(edges[0]), int(edges[1])
    changes = np.flatnonzero(np.any(np.diff(flight.r, axis=0) != 0.0, axis=1)) + 1
    later = changes[changes > k1]
    k2 = int(later[0]) if later.size else flight.t.size
    e = flight.x[:, 2]
    k_peak = k1 + int(np.argmax(e[k1:k2]))
    hi = flight.rig.params.elevation_limits[1]
    dt = float(flight.rig.params.sample_time)
    pitch_steps = []
    p_ref = flight.r[:, 0]
    bounds = list(_changes(p_ref)) + [flight.t.size]
    for a, b in zip(bounds[:-1], bounds[1:]):
        ref = float(p_ref[a])
        if ref == 0.0:
            continue
        seg = flight.x[a:b, 0]
        overshoot = (float(np.max(math.copysign(1.0, ref) * seg)) - abs(ref)) / abs(ref) * 100.0
        pitch_steps.append((ref, float(seg[-1]), overshoot))
    return StepFigures(
        t_start=float(flight.t[k0]), t_end=float(flight.t[k1]),
        rate_at_end=float(flight.x[k1 - 1, 3]),
        saturated_samples=int(np.sum(flight.saturated[k0:k1])),
        peak=float(e[k_peak]), t_peak=float(flight.t[k_peak]),
        sink=float(e[k_peak] - np.min(e[k_peak:k2])),
        below_upper_stop=float(hi - np.max(e)),
        on_upper_stop=float(np.sum(e >= hi - 1e-9) * dt),
        pitch_steps=tuple(pitch_steps))


# -- the tables ---------------------------------------------------------------------------

HEADER = ("scheme", "ė at the step's end, rad/s", "saturated samples", "peak e, rad",
          "sink after the peak, rad", "below the upper stop, rad", "on the upper stop, s",
          "pitch at the step's end (overshoot)")


def rows(scenario: str, schemes: Sequence[Scheme] = SCHEMES) -> list[tuple[str, ...]]:
    """One row of figures per scheme on the scenario's elevation-rate step."""
    return [(s.label, *step_figures(fly(scenario, s.controller, s.law)).as_row())
            for s in schemes]


def markdown(table_rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    names = (sys.argv[1:] if argv is None else argv) or list(SCENARIOS)
    for name in names:
        print(f"{name}:\n\n{markdown(rows(name))}\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
