"""The per-sample control laws: every mode of the controller as one affine law with
integral states and anti-windup. Plain Python floats (no numpy, no ROS) in the
per-sample path: the node runs it 500 times a second.

All modes are the same law with different gains (x = the six states
[p, p_dot, e, e_dot, lam, lam_dot], r = [p_c, e_dot_c, lam_dot_c, e_c],
u = [V_s~, V_d~], z = the integral states):

    u_k     = F_x x_k + F_r r_k + G z_k
    z_(k+1) = z_k + (t_(k+1) - t_k) (H_x x_k + H_r r_k + (1/T_t) G^+ (u_sat,k - u_k))

The integrators see the state and reference held over the sample (exact for the rig's
zero-order hold); each stays within +-z_max_i, where its share of u alone spans the
motors' whole range (|G_ji| z_max_i = 2 v_max + V_s* on the larger entry of its
column): more than that is windup whatever the scheme. A sample whose reference the rig
cannot reach (`frozen`, set by heli_control.safety.SafeLaw) does not move them: its
error means nothing. The motor voltages are then V_s = V_s* + u_s, V_d = u_d, each motor
(V_f, V_b) clipped to +-v_max. The anti-windup (docs/control.md):
- back_calculation: the last term drives the integrators, with time constant T_t,
  toward the values for which the unsaturated law asks what the motors can give;
  G^+ (pseudo-inverse) maps the voltage excess back onto the integral states that
  caused it;
- conditional_integration: no such term; while the motors saturate, an integrator
  whose motion would push the demand further past what they give is held
  (z_i,(k+1) = z_i,k), the others integrate;
- none: neither.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heli_control.design import ControllerDesign
from heli_control.interface import LawReport
from heli_plant.model import PART3_STATES
from heli_plant.plant import saturate_motors

#: A gap between two samples longer than this many sample times is a stalled loop, not a
#: held input: the integrators take at most this much of it.
MAX_HOLD_SAMPLES = 10

Row = tuple[tuple[int, float], ...]


def _row(values: Sequence[float], scale: float = 1.0) -> Row:
    """The nonzero (index, coefficient) pairs of a row; LQR's 1e-16 dust is dropped."""
    values = [float(v) * scale for v in values]
    big = max((abs(v) for v in values), default=0.0)
    return tuple((i, v) for i, v in enumerate(values) if v != 0.0 and abs(v) > 1e-12 * big)


@dataclass(frozen=True)
class Gains:
    """One mode's law, ready for the per-sample path (see the module docstring)."""

    mode: str
    V_s_star: float
    v_max: float
    dt: float  # nominal sample time, s
    us_x: Row
    us_r: Row
    us_z: Row
    ud_x: Row
    ud_r: Row
    ud_z: Row
    z_x: tuple[Row, ...]
    z_r: tuple[Row, ...]
    #: (1/T_t) G^+, one (s, d) pair per integral state; None: no back-calculation.
    aw: tuple[tuple[float, float], ...] | None
    G: np.ndarray  # 2 x nz, for bumpless gain changes
    G_pinv: np.ndarray  # nz x 2
    report: LawReport  # what the controller's status says of it
    #: Conditional integration: the columns of G, one (s, d) pair per integral state
    #: (how it moves u); None: not this scheme.
    hold: tuple[tuple[float, float], ...] | None = None
    #: The bound of each integral state (the module docstring).
    z_max: tuple[float, ...] = ()

    @property
    def n_integrators(self) -> int:
        return len(self.z_x)


def affine_matrices(design: ControllerDesign) -> dict[str, np.ndarray]:
    """F_x (2x6), F_r (2x4), G (2 x nz), H_x (nz x 6), H_r (nz x 4) of a design."""
    Fx = np.zeros((2, 6))
    Fr = np.zeros((2, 4))
    mode = design.mode
    if mode in ("pd", "travel_rate"):
        pd, el = design.pd, design.elevation
        # V_s~ = K_ep (e_c - e) - K_ed e_dot + K_ei eta, eta_dot = e_c - e
        Fx[0, 2], Fx[0, 3], Fr[0, 3] = -el.K_ep, -el.K_ed, el.K_ep
        # V_d~ = K_pp (p_c - p) - K_pd p_dot
        Fx[1, 0], Fx[1, 1] = -pd.K_pp, -pd.K_pd
        if mode == "pd":
            Fr[1, 0] = pd.K_pp
        else:  # p_c = K_rp (lam_dot_c - lam_dot)
            k = pd.K_pp * design.travel_rate.K_rp
            Fr[1, 2], Fx[1, 5] = k, -k
        G = np.array([[el.K_ei], [0.0]])
        Hx = np.zeros((1, 6))
        Hr = np.zeros((1, 4))
        Hx[0, 2], Hr[0, 3] = -1.0, 1.0
    else:
        lq = design.lqr
        n = len(PART3_STATES)  # x3 = [p, p_dot, e_dot] within the six
        idx = list(PART3_STATES)
        Fx[:, idx] = -lq.K[:, :n]
        Fr[:, :2] = lq.P
        if lq.integral:
            G = -lq.K[:, n:]
            # gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c
            Hx = np.zeros((2, 6))
            Hr = np.zeros((2, 4))
            Hx[0, 0], Hr[0, 0] = 1.0, -1.0
            Hx[1, 3], Hr[1, 1] = 1.0, -1.0
        else:
            G = np.zeros((2, 0))
            Hx = np.zeros((0, 6))
            Hr = np.zeros((0, 4))
    return {"Fx": Fx, "Fr": Fr, "G": G, "Hx": Hx, "Hr": Hr}


def gains_for(design: ControllerDesign) -> Gains:
    """The per-sample form of a design."""
    M = affine_matrices(design)
    G = M["G"]
    G_pinv = np.linalg.pinv(G) if G.size else np.zeros((0, 2))
    config = design.config
    aw = hold = None
    if config.anti_windup == "back_calculation":
        aw = tuple((float(a) / config.anti_windup_time, float(b) / config.anti_windup_time)
                   for a, b in G_pinv)
    elif config.anti_windup == "conditional_integration":
        hold = tuple((float(a), float(b)) for a, b in G.T)
    p = design.rig.params
    span = 2.0 * float(p.v_max) + abs(float(design.V_s_star))
    z_max = tuple(span / float(np.max(np.abs(column))) if np.any(column) else math.inf
                  for column in G.T)
    return Gains(
        mode=design.mode, V_s_star=design.V_s_star, v_max=float(p.v_max),
        dt=float(p.sample_time),
        us_x=_row(M["Fx"][0]), us_r=_row(M["Fr"][0]), us_z=_row(G[0]),
        ud_x=_row(M["Fx"][1]), ud_r=_row(M["Fr"][1]), ud_z=_row(G[1]),
        z_x=tuple(_row(h) for h in M["Hx"]), z_r=tuple(_row(h) for h in M["Hr"]),
        aw=aw, G=G, G_pinv=G_pinv, report=report_for(design, bool(M["Hx"].shape[0])),
        hold=hold, z_max=z_max)


def report_for(design: ControllerDesign, has_integrators: bool) -> LawReport:
    """The status of a design: its gains, what applies to its mode."""
    nan = math.nan
    lq, pd, tr, el = design.lqr, design.pd, design.travel_rate, design.elevation
    return LawReport(
        mode=design.mode, poles=tuple(design.poles),
        K=lq.K if lq else None, P=lq.P if lq else None, Q=lq.Q if lq else None,
        R=lq.R if lq else None, controllability_rank=lq.controllability_rank if lq else 0,
        K_pp=pd.K_pp if pd else nan, K_pd=pd.K_pd if pd else nan,
        K_rp=tr.K_rp if tr else nan, rho=tr.rho if tr else nan,
        K_ep=el.K_ep if el else nan, K_ei=el.K_ei if el else nan,
        K_ed=el.K_ed if el else nan, V_s_star=design.V_s_star,
        anti_windup=design.config.anti_windup if has_integrators else "none")


def _dot(row: Row, v: Sequence[float]) -> float:
    s = 0.0
    for i, c in row:
        s += c * v[i]
    return s


def _within(v: float, bound: float) -> float:
    return max(-bound, min(bound, v))


class Law:
    """The running law: gains (swapped whole) and the integral states; a ControlLaw."""

    def __init__(self, gains: Gains):
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Integrators to zero, no sample seen (start, restarted simulator, mode change)."""
        n = self.gains.n_integrators
        self.z = [0.0] * n
        self._rate = [0.0] * n  # z_dot held over the sample since the last one
        self._t_ns: int | None = None
        self.saturated = False
        self.demand = (0.0, 0.0)  # the unsaturated (V_s, V_d) of the last sample
        #: Set by the caller for a sample whose reference asks what the rig cannot do
        #: (heli_control.safety.SafeLaw): the integrators do not take its error.
        self.frozen = False

    def report(self) -> LawReport:
        return self.gains.report

    def swap(self, gains: Gains) -> None:
        """Swap in new gains between two samples, bumpless within a mode.

        Same mode: the integrators keep their contribution G z to u (z' = G'^+ G z); another
        mode: they start from zero."""
        old = self.gains
        self.gains = gains
        if old.mode != gains.mode or old.n_integrators != gains.n_integrators:
            self.reset()
            return
        if gains.n_integrators:
            T = gains.G_pinv @ old.G
            self.z = [_within(v, m) for v, m in zip((T @ np.asarray(self.z)).tolist(),
                                                    gains.z_max)]
            self._rate = (T @ np.asarray(self._rate)).tolist()

    def step(self, x: Sequence[float], r: Sequence[float], t_ns: int) -> tuple[float, float]:
        """Return (V_s, V_d) total, each motor within +-v_max, for the sample at t_ns (ns)."""
        g = self.gains
        z = self.z
        if z:
            if self._t_ns is not None:
                dt = (t_ns - self._t_ns) * 1e-9
                if dt <= 0.0:
                    dt = g.dt
                elif dt > MAX_HOLD_SAMPLES * g.dt:
                    dt = MAX_HOLD_SAMPLES * g.dt
                rate, z_max = self._rate, g.z_max
                for i in range(len(z)):
                    v = z[i] + dt * rate[i]
                    m = z_max[i]
                    z[i] = m if v > m else (-m if v < -m else v)
        self._t_ns = t_ns
        u_s = _dot(g.us_x, x) + _dot(g.us_r, r) + _dot(g.us_z, z)
        u_d = _dot(g.ud_x, x) + _dot(g.ud_r, r) + _dot(g.ud_z, z)
        v_s = g.V_s_star + u_s
        v_d = u_d
        # Each motor clipped, as the rig's amplifier does (and the plant will).
        f, b = saturate_motors(v_s, v_d, g.v_max)
        self.saturated = f != 0.5 * (v_s + v_d) or b != 0.5 * (v_s - v_d)
        self.demand = (v_s, v_d)
        s_sat = f + b
        d_sat = f - b
        if z and self.frozen:
            self._rate = [0.0] * len(z)
        elif z:
            rate = self._rate
            aw, hold = g.aw, g.hold
            ex_s = s_sat - v_s
            ex_d = d_sat - v_d
            for i in range(len(z)):
                w = _dot(g.z_x[i], x) + _dot(g.z_r[i], r)
                if aw is not None:
                    a, c = aw[i]
                    w += a * ex_s + c * ex_d
                elif hold is not None:
                    a, c = hold[i]
                    # w moves u by (a, c) w; against the excess (u_sat - u) it digs deeper.
                    if w * (a * ex_s + c * ex_d) < 0.0:
                        w = 0.0
                rate[i] = w
        return s_sat, d_sat
