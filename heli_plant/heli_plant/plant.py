"""The simulated rig, one sample at a time: motor saturation, RK4 under a zero-order
hold, inelastic mechanical stops, and the rig's sensors (encoder quantization, the
filtered derivative 50 s/(s + 50), optional seeded Gaussian noise); with the rig's
optional unmodeled dynamics (a transport delay of whole samples, a first-order motor
lag; friction is in the model's equations). Plain Python, no ROS.

Scalar math on floats on purpose: for six states, math.* beats numpy's per-call cost
by an order of magnitude, and the simulator runs this 500 times a second.
"""

from __future__ import annotations

import collections
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heli_plant.encoder import Encoders, noise_std_of
from heli_plant.model import ANGLE_NAMES, ANGLE_STATES, Rig, derivatives
from heli_plant.rate_filter import FilteredDerivative


def saturate_motors(v_s: float, v_d: float, v_max: float) -> tuple[float, float]:
    """(V_f, V_b) from the sum and difference, each clipped to [-v_max, v_max]."""
    v_f = 0.5 * (v_s + v_d)
    v_b = 0.5 * (v_s - v_d)
    return (min(max(v_f, -v_max), v_max), min(max(v_b, -v_max), v_max))


def rk4(x, v_s, v_d, dt, terms: Sequence[float], cos=math.cos, sin=math.sin) -> list:
    """One classic Runge-Kutta step of the frictionless model, input held over dt:
    x + dt/6 (k1 + 2 k2 + 2 k3 + k4), k_i = heli_plant.model.derivatives at the stages.
    Broadcast-safe as derivatives is: the simulator steps floats, the offline engine's
    batch steps arrays of designs (cos=np.cos, sin=np.sin)."""
    f = derivatives
    half = 0.5 * dt
    p, pd, e, ed, lam, ld = x
    k1 = f(x, v_s, v_d, terms, cos, sin)
    k2 = f((p + half * k1[0], pd + half * k1[1], e + half * k1[2], ed + half * k1[3],
            lam + half * k1[4], ld + half * k1[5]), v_s, v_d, terms, cos, sin)
    k3 = f((p + half * k2[0], pd + half * k2[1], e + half * k2[2], ed + half * k2[3],
            lam + half * k2[4], ld + half * k2[5]), v_s, v_d, terms, cos, sin)
    k4 = f((p + dt * k3[0], pd + dt * k3[1], e + dt * k3[2], ed + dt * k3[3],
            lam + dt * k3[4], ld + dt * k3[5]), v_s, v_d, terms, cos, sin)
    w = dt / 6.0
    return [xi + w * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def rk4_step(rig: Rig, x: Sequence[float], v_s: float, v_d: float, dt: float) -> list[float]:
    """rk4 of the rig (a rig with viscous friction, an unmodeled-dynamics option, takes
    rk4_reference)."""
    if not rig.frictionless:
        return rk4_reference(rig, x, v_s, v_d, dt)
    return rk4(x, v_s, v_d, dt, rig.terms)


def rk4_reference(rig: Rig, x: Sequence[float], v_s: float, v_d: float,
                  dt: float) -> list[float]:
    """rk4_step written over rig.derivatives, as the textbook writes it: the reference
    rk4 is held to, and the step of a rig with friction."""
    f = rig.derivatives
    k1 = f(x, v_s, v_d)
    k2 = f([xi + 0.5 * dt * ki for xi, ki in zip(x, k1)], v_s, v_d)
    k3 = f([xi + 0.5 * dt * ki for xi, ki in zip(x, k2)], v_s, v_d)
    k4 = f([xi + dt * ki for xi, ki in zip(x, k3)], v_s, v_d)
    return [xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d)
            for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def rk4_lag_step(rig: Rig, x: Sequence[float], motors: Sequence[float], v_f: float,
                 v_b: float, tau: float, dt: float) -> tuple[list[float], list[float]]:
    """One RK4 step of the model with first-order motors, tau m' = v - m per motor
    (m: the voltages the motors act with, v = (v_f, v_b) held over dt): (x, m) at the
    step's end."""
    f = rig.derivatives

    def g(xs, ms):
        return (f(xs, ms[0] + ms[1], ms[0] - ms[1]),
                ((v_f - ms[0]) / tau, (v_b - ms[1]) / tau))

    def at(xs, ms, kx, km, h):
        return ([a + h * k for a, k in zip(xs, kx)], [a + h * k for a, k in zip(ms, km)])

    k1 = g(x, motors)
    k2 = g(*at(x, motors, *k1, 0.5 * dt))
    k3 = g(*at(x, motors, *k2, 0.5 * dt))
    k4 = g(*at(x, motors, *k3, dt))
    out = []
    for y, i in ((x, 0), (motors, 1)):
        out.append([a + dt / 6.0 * (p + 2.0 * q + 2.0 * r + s)
                    for a, p, q, r, s in zip(y, k1[i], k2[i], k3[i], k4[i])])
    return out[0], out[1]


def apply_stops(x: list, pitch_limits: tuple[float, float],
                elevation_limits: tuple[float, float]) -> bool:
    """Inelastic stops, in place: an angle past its stop is put on it and its rate
    toward the stop zeroed. Returns whether a stop was hit. x's entries are floats, or
    numpy arrays over designs (the offline engine's batch), each entry stopped alike."""
    hit = False
    for i, (lo, hi) in ((0, pitch_limits), (2, elevation_limits)):
        angle, rate = x[i], x[i + 1]
        if isinstance(angle, np.ndarray):
            low = angle <= lo
            high = ~low & (angle >= hi)
            if low.any():
                angle[low] = lo
                rate[low & (rate < 0.0)] = 0.0
                hit = True
            if high.any():
                angle[high] = hi
                rate[high & (rate > 0.0)] = 0.0
                hit = True
        elif angle <= lo:
            x[i] = lo
            if rate < 0.0:
                x[i + 1] = 0.0
            hit = True
        elif angle >= hi:
            x[i] = hi
            if rate > 0.0:
                x[i + 1] = 0.0
            hit = True
    return hit


@dataclass
class Sample:
    """What one sample shows: the measurement (rig's sensors) and the true state."""

    seq: int
    t: float
    angles: tuple[float, float, float]  # measured pitch, elevation, travel
    rates: tuple[float, float, float]  # filtered-derivative rates
    v_f: float  # applied over the last sample
    v_b: float
    state: tuple[float, ...]  # true x


class SimulatedRig:
    """The rig stepped at a fixed sample time.

    `sample()` reads the sensors at the current time; `step(v_s, v_d)` holds the
    (saturated) voltages over one sample and integrates to the next. A call of
    sample() after step() carries the voltages that step applied.
    """

    def __init__(self, rig: Rig, x0: Sequence[float] = (0.0,) * 6, dt: float | None = None,
                 substeps: int = 1, quantize: bool = True, noise_std: Sequence[float] = (0, 0, 0),
                 seed: int = 0):
        if len(x0) != 6 or not all(math.isfinite(v) for v in x0):
            raise ValueError(f"initial state {list(x0)} must be six finite numbers "
                             "[p, p_dot, e, e_dot, travel, travel_rate]")
        noise_std = noise_std_of(noise_std)
        if substeps < 1:
            raise ValueError(f"substeps={substeps} must be >= 1")
        self.rig = rig
        p = rig.params
        self.dt = float(dt if dt is not None else p.sample_time)
        if not self.dt > 0:
            raise ValueError(f"sample time {self.dt} must be > 0")
        self.substeps = int(substeps)
        self.pitch_limits = p.pitch_limits
        self.elevation_limits = p.elevation_limits
        self.v_max = p.v_max
        self.quantize = quantize
        # Encoders count from where they were at power-up; the elevation encoder from
        # the lower stop (docs/model.md), the others from 0.
        self.encoders = Encoders.of_rig(rig, elevation_zero=self.elevation_limits[0])
        self.noise_std = noise_std
        self._rng = random.Random(seed)
        self.x = [float(v) for v in x0]
        apply_stops(self.x, self.pitch_limits, self.elevation_limits)
        self.seq = 0
        self.v_f = 0.0
        self.v_b = 0.0
        # Unmodeled dynamics (rig parameters, off by default): the voltages still on
        # their way to the motors, and the voltages the lagging motors act with.
        self._delay = collections.deque([(0.0, 0.0)] * p.delay_samples)
        self._tau = float(p.motor_time_constant)
        self.motors = [0.0, 0.0]
        # Filtered derivative 50 s/(s+50) by Tustin at dt, shared with the bridge.
        self._rate_filter = FilteredDerivative(p.rate_filter_bandwidth, self.dt,
                                               self._read_angles())

    def _read_angles(self) -> tuple[float, float, float]:
        out = []
        for encoder, idx, std in zip(self.encoders, ANGLE_STATES, self.noise_std):
            angle = self.x[idx]
            if self.quantize:
                angle = encoder.quantize(angle)
            if std > 0.0:
                angle += self._rng.gauss(0.0, std)
            out.append(angle)
        return tuple(out)

    def measurement_variance(self, measured: Sequence[str] = ANGLE_NAMES) -> tuple[float, ...]:
        """The variance of the measured angles' error, rad^2: q^2/12 + noise_std^2
        (heli_plant.encoder), noise_std^2 alone without quantize."""
        if self.quantize:
            return self.encoders.measurement_variance(self.noise_std, measured)
        by_name = dict(zip(ANGLE_NAMES, self.noise_std))
        return tuple(by_name[m] ** 2 for m in measured)

    @property
    def t(self) -> float:
        return self.seq * self.dt

    def sample(self) -> Sample:
        """The sensors at the current sample (does not advance time)."""
        f = self._rate_filter
        return Sample(self.seq, self.t, f.last, f.rates, self.v_f, self.v_b,
                      tuple(self.x))

    def step(self, v_s: float, v_d: float) -> None:
        """Hold the voltages (saturated per motor) over one sample and integrate to the
        next; NaN or Inf is refused (callers drop such commands before this)."""
        if not (math.isfinite(v_s) and math.isfinite(v_d)):
            raise ValueError(f"voltages v_s={v_s}, v_d={v_d} must be finite")
        v_f, v_b = saturate_motors(v_s, v_d, self.v_max)
        a_f, a_b = v_f, v_b  # what reaches the motors this sample
        if self._delay:
            self._delay.append((v_f, v_b))
            a_f, a_b = self._delay.popleft()
        s, d = a_f + a_b, a_f - a_b
        h = self.dt / self.substeps
        x = self.x
        for _ in range(self.substeps):
            if self._tau > 0.0:
                x, self.motors = rk4_lag_step(self.rig, x, self.motors, a_f, a_b,
                                              self._tau, h)
            else:
                x = rk4_step(self.rig, x, s, d, h)
            apply_stops(x, self.pitch_limits, self.elevation_limits)
        self.x = x
        self.v_f, self.v_b = v_f, v_b
        self.seq += 1
        self._rate_filter.update(self._read_angles())
