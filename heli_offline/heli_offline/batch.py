"""Many designs of one scenario flown at once, arrays over the design axis, for sweeps.

The scalar engine (heli_offline.engine, the nodes' own objects) stays the reference: the
rig's RK4 and stops are its functions (heli_plant.plant.rk4, apply_stops) broadcast over the
designs, and the rest repeats its arithmetic operation for operation (hold, encoders, seeded
noise from the same stream, rate filter, observer, reachable-set clamp, the affine law with
bounded, freezable integrators and back-calculation); test_offline holds both equal within
1e-9. A batch is designs whose graphs differ only in numbers: the built-in law (one mode), a
constant-gain observer or none, the same sample time, duration, measured set and noise
draws. `reason_not_batched` says why a design is not (a law or estimator of one's own, a
time-varying Kalman filter): those fly the scalar engine.
"""

from __future__ import annotations

import random
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heli_control.laws import MAX_HOLD_SAMPLES, Gains, Law
from heli_control.schedule import ReferenceSchedule
from heli_estimator.estimation import Estimation
from heli_estimator.observer import DiscreteObserver
from heli_joystick.profile import ReferenceStream
from heli_offline import outcome
from heli_offline.graph import Graph, seconds_to_ns
from heli_plant.model import ANGLE_NAMES, ANGLE_STATES, STATE_NAMES
from heli_plant.plant import SimulatedRig, apply_stops, rk4


def reason_not_batched(graph: Graph) -> str | None:
    """Why this design cannot join a batch (None: it can)."""
    law = graph.controller.guard.law
    rig = graph.plant.rig.rig.params
    if any(rig.friction) or rig.motor_time_constant or rig.delay_samples:
        return "a rig with unmodeled dynamics (friction, motor lag, delay) runs in the " \
               "scalar engine"
    if not isinstance(law, Law):
        return "a law of one's own runs in the scalar engine"
    if graph.estimator is not None:
        estimation = graph.estimator.guard.estimator
        if not isinstance(estimation, Estimation):
            return "an estimator of one's own runs in the scalar engine"
        if estimation.observer is None or estimation.observer.time_varying:
            return "a time-varying Kalman filter runs in the scalar engine"
    return None


def batch_key(graph: Graph) -> tuple:
    """Designs with the same key fly in one batch."""
    rig: SimulatedRig = graph.plant.rig
    est = graph.estimator
    measured = est.guard.estimator.observer.measured if est is not None else None
    g: Gains = graph.controller.guard.law.gains
    return (rig.dt, rig.substeps, rig.quantize, graph.plant.last_seq, rig.noise_std,
            _seed(rig), measured, graph.controller.state_source, g.n_integrators,
            g.aw is not None, graph.controller.guard.bounds, rig.pitch_limits,
            rig.elevation_limits, tuple((e.zero, e.resolution) for e in rig.encoders),
            (rig._rate_filter.a, rig._rate_filter.b))


def _seed(rig: SimulatedRig):
    return rig._rng.getstate()


def _dense(row, n: int) -> np.ndarray:
    out = np.zeros(n)
    for i, c in row:
        out[i] = c
    return out


class _Laws:
    """The designs' affine laws as arrays, each row the pruned coefficients of its Gains."""

    def __init__(self, gains: Sequence[Gains]):
        nz = gains[0].n_integrators
        self.nz = nz
        n = len(gains)
        self.Fx = np.array([[_dense(g.us_x, 6), _dense(g.ud_x, 6)] for g in gains])
        self.Fr = np.array([[_dense(g.us_r, 4), _dense(g.ud_r, 4)] for g in gains])
        self.G = np.array([[_dense(g.us_z, nz), _dense(g.ud_z, nz)] for g in gains])
        self.Hx = np.array([[_dense(r, 6) for r in g.z_x] for g in gains]).reshape(n, nz, 6)
        self.Hr = np.array([[_dense(r, 4) for r in g.z_r] for g in gains]).reshape(n, nz, 4)
        self.aw = (np.array([list(g.aw) for g in gains]).reshape(n, nz, 2)
                   if gains[0].aw is not None else None)
        self.z_max = np.array([g.z_max for g in gains]).reshape(n, nz)
        self.V_s_star = np.array([g.V_s_star for g in gains])
        self.v_max = np.array([g.v_max for g in gains])
        self.dt = gains[0].dt


class _Observers:
    """The designs' constant-gain observers: M = [F | G | L_d] and the first correction."""

    def __init__(self, estimations: Sequence[Estimation]):
        obs: list[DiscreteObserver] = [e.observer for e in estimations]
        self.M = np.array([o.M for o in obs])
        self.L = np.array([o.L_d for o in obs])
        self.C = obs[0].design.C
        self.v_s_star = np.array([o.v_s_star for o in obs])
        self.x0 = np.array([e._x0 for e in estimations])
        self.pick = [ANGLE_NAMES.index(m) for m in obs[0].measured]


def noise_draws(rig: SimulatedRig, reads: int) -> np.ndarray:
    """Return the rig's next standard normal noise draws, (reads, 3), in the rig's order.

    What its seeded stream gives, 0 where a channel has no noise; the rig adds 0.0 + z *
    std."""
    rng = random.Random()
    rng.setstate(rig._rng.getstate())
    out = np.zeros((reads, 3))
    channels = [i for i, s in enumerate(rig.noise_std) if s > 0.0]
    gauss = rng.gauss
    for k in range(reads):
        for i in channels:
            out[k, i] = gauss(0.0, 1.0)
    return out


@dataclass
class BatchFlight:
    """What designs of one batch did, per sample k and design i.

    Stamps (s), references in force, measured responses (outcome.RESPONSES), stops and
    clipping, each design's peak demand and summed squared estimation errors; the true
    states and estimates (samples, 6, n) if asked; and whether a design's state ever left
    the controller's bounds (the node's SafeLaw would have answered: such a design is flown
    again in the scalar engine)."""

    t: np.ndarray
    held: dict[str, np.ndarray]
    response: dict[str, np.ndarray]
    on_stop: np.ndarray
    saturated: np.ndarray
    peak: np.ndarray
    sq: np.ndarray | None
    truth: np.ndarray | None
    estimates: np.ndarray | None
    escaped: np.ndarray
    wall_s: float


def fly_batch(graphs: Sequence[Graph]) -> list[dict | None]:
    """Return the rows of designs of one batch_key; None for one to fly in the scalar engine."""
    f = fly_arrays(graphs)
    n = len(graphs)
    dt = graphs[0].plant.rig.dt
    rows: list[dict | None] = []
    for i in range(n):
        if f.escaped[i]:
            rows.append(None)
            continue
        ms = None
        if f.sq is not None:
            ms = {name: float(f.sq[j, i] / f.t.size) for j, name in enumerate(STATE_NAMES)}
        row = outcome.summarize(f.t, f.held, {k: v[:, i] for k, v in f.response.items()},
                                f.on_stop[:, i], f.saturated[:, i], float(f.peak[i]), ms, dt)
        row["wall_s"] = f.wall_s / n
        rows.append(row)
    return rows


def fly_arrays(graphs: Sequence[Graph], truth: bool = False) -> BatchFlight:
    """Fly designs of one batch_key as arrays; truth keeps every sample's states and estimates."""
    t0 = time.perf_counter()
    g0 = graphs[0]
    n = len(graphs)
    plants = [g.plant.rig for g in graphs]
    p0 = plants[0]
    samples = g0.plant.last_seq + 1
    terms = tuple(np.array([r.rig.terms for r in plants]).T.copy())  # over the designs
    v_max = np.array([r.v_max for r in plants])
    (p_lo, p_hi), (e_lo, e_hi) = p0.pitch_limits, p0.elevation_limits
    enc = list(p0.encoders)
    zeros = [e.zero for e in enc]
    qs = [e.resolution for e in enc]
    std = p0.noise_std
    # Read 0 was the rig's at its construction; the draws are those of reads 1 ..
    draws = noise_draws(p0, samples - 1).T.copy() if any(std) else None
    fa, fb = p0._rate_filter.a, p0._rate_filter.b
    dt_plant, substeps = p0.dt, p0.substeps
    h = dt_plant / substeps
    laws = _Laws([g.controller.guard.law.gains for g in graphs])
    est = None
    if g0.estimator is not None:
        est = _Observers([g.estimator.guard.estimator for g in graphs])
    on_estimate = g0.controller.state_source == "estimate"

    x = [np.array(col) for col in zip(*(r.x for r in plants))]  # six (n,) arrays
    last = [np.array(col) for col in zip(*(r._rate_filter.last for r in plants))]
    rates = [np.zeros(n) for _ in range(3)]
    v_f = np.zeros(n)
    v_b = np.zeros(n)
    xhat = None
    nz = laws.nz
    z = np.zeros((n, nz))
    zrate = np.zeros((n, nz))
    t_prev = None
    schedule = ReferenceSchedule()
    s0 = g0.stream
    stream = (ReferenceStream(s0.profile, s0.period_ns, s0.lead_ns, s0.origin_ns, s0.first_ns)
              if s0 is not None else None)
    references = []
    fields = list(outcome.REFERENCE_FIELDS)
    response = {f: np.empty((samples, n)) for f in fields}
    on_stop = np.empty((samples, n), dtype=bool)
    saturated = np.empty((samples, n), dtype=bool)
    peak = np.zeros(n)
    sq = np.zeros((6, n)) if est is not None else None
    Fx, Fr, G = laws.Fx.transpose(1, 2, 0), laws.Fr.transpose(1, 2, 0), laws.G
    Hx, Hr = laws.Hx.transpose(1, 2, 0), laws.Hr.transpose(1, 2, 0)
    aw = laws.aw
    bounds = g0.controller.guard.bounds  # one per batch (batch_key)
    s_lo, s_hi = bounds.low, bounds.high
    escaped = np.zeros(n, dtype=bool)
    truths = np.empty((samples, 6, n)) if truth else None
    estimates = np.empty((samples, 6, n)) if truth and est is not None else None
    t_ns_all = []
    for k in range(samples):
        t_ns = seconds_to_ns(k * dt_plant)
        t_ns_all.append(t_ns)
        # -- the measurement of sample k
        response["pitch"][k] = last[0]
        response["elevation"][k] = last[1]
        response["elevation_rate"][k] = rates[1]
        response["travel_rate"][k] = rates[2]
        on_stop[k] = (x[0] <= p_lo) | (x[0] >= p_hi) | (x[2] <= e_lo) | (x[2] >= e_hi)
        if truths is not None:
            truths[k] = x
        if stream is not None:
            for stamp, values in stream.due(t_ns):
                ref = (values["pitch"], values["elevation_rate"], values["travel_rate"],
                       values["elevation"])
                references.append((t_ns, stamp, ref))
                schedule.add(stamp, ref)
        r, beyond = bounds.reachable(schedule.at(t_ns))
        # -- the estimator
        if est is not None:
            y = np.stack([last[i] for i in est.pick], axis=1)
            if xhat is None:
                xhat = est.x0 + np.einsum("nij,nj->ni", est.L, y - est.x0 @ est.C.T)
            else:
                u = np.column_stack((v_f + v_b - est.v_s_star, v_f - v_b))
                xhat = np.einsum("nij,nj->ni", est.M, np.concatenate((xhat, u, y), axis=1))
            state = [xhat[:, i] for i in range(6)]
            if estimates is not None:
                estimates[k] = xhat.T
            for i in range(6):
                e = state[i] - x[i]
                sq[i] += e * e
        if not on_estimate:
            state = [last[0], rates[0], last[1], rates[1], last[2], rates[2]]
        for i in range(6):
            escaped |= ~((state[i] >= s_lo[i]) & (state[i] <= s_hi[i]))
        if nz and t_prev is not None:
            dt = (t_ns - t_prev) * 1e-9
            if dt <= 0.0:
                dt = laws.dt
            elif dt > MAX_HOLD_SAMPLES * laws.dt:
                dt = MAX_HOLD_SAMPLES * laws.dt
            z = np.clip(z + dt * zrate, -laws.z_max, laws.z_max)
        t_prev = t_ns
        u = [sum(Fx[j, i] * state[i] for i in range(6)) + sum(Fr[j, i] * r[i] for i in range(4)
                                                            if r[i] != 0.0)
             for j in (0, 1)]
        if nz:
            u = [u[j] + np.einsum("ni,ni->n", G[:, j, :], z) for j in (0, 1)]
        vs = laws.V_s_star + u[0]
        vd = u[1]
        want_f, want_b = 0.5 * (vs + vd), 0.5 * (vs - vd)
        f = np.minimum(np.maximum(want_f, -laws.v_max), laws.v_max)
        b = np.minimum(np.maximum(want_b, -laws.v_max), laws.v_max)
        saturated[k] = (f != want_f) | (b != want_b)
        np.maximum(peak, np.maximum(np.abs(want_f), np.abs(want_b)), out=peak)
        s_sat, d_sat = f + b, f - b
        if nz:
            ex_s, ex_d = s_sat - vs, d_sat - vd
            w = []
            for j in range(nz):
                wj = sum(Hx[j, i] * state[i] for i in range(6)) + sum(
                    Hr[j, i] * r[i] for i in range(4) if r[i] != 0.0)
                if aw is not None:
                    wj = wj + (aw[:, j, 0] * ex_s + aw[:, j, 1] * ex_d)
                w.append(wj)
            zrate = np.zeros((n, nz)) if beyond else np.column_stack(w)
        if k == samples - 1:
            break  # the last sample is answered; the simulator holds there
        # -- the plant: hold the answer over one sample
        v_f = np.minimum(np.maximum(0.5 * (s_sat + d_sat), -v_max), v_max)
        v_b = np.minimum(np.maximum(0.5 * (s_sat - d_sat), -v_max), v_max)
        vs_in, vd_in = v_f + v_b, v_f - v_b
        for _ in range(substeps):
            x = rk4(x, vs_in, vd_in, h, terms, np.cos, np.sin)
            apply_stops(x, (p_lo, p_hi), (e_lo, e_hi))
        angles = []
        for i, (j, zero, q) in enumerate(zip(ANGLE_STATES, zeros, qs)):
            a = x[j]
            if p0.quantize:
                a = zero + np.round((a - zero) / q) * q
            if std[i] > 0.0:
                a = a + (0.0 + draws[i, k] * std[i])
            angles.append(a)
        rates = [fa * r_ + fb * (a - l_) for r_, a, l_ in zip(rates, angles, last)]
        last = angles
    wall = time.perf_counter() - t0
    t = np.array([outcome.stamp_seconds(ns) for ns in t_ns_all])
    return BatchFlight(t, outcome.held_references(t, references), response, on_stop, saturated,
                       peak, sq, truths, estimates, escaped, wall)
