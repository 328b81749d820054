"""Step-response and estimation metrics over sampled signals (numpy, python-control).

For a reference step at t_s from r0 to r1, held until the next step (or the end):
y0 = y(t_s), yf = the response's final value (mean over the last 5 % of the segment),
Δ = yf - y0. Then, as python-control's step_info defines them (on y - y0, final Δ):
- rise time: from the first time y passes y0 + 0.1 Δ to the first it passes y0 + 0.9 Δ;
- overshoot: the peak beyond yf in the direction of Δ, in % of |Δ|;
- settling time: from t_s until y stays within 2 % of |Δ| around yf;
- steady-state error: r1 - yf.
A response that never gets to 90 % within the segment has rise time NaN.
Estimation error: RMS of estimate - truth per state.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control
import numpy as np

SETTLING_BAND = 0.02
FINAL_FRACTION = 0.05


@dataclass(frozen=True)
class Step:
    """One reference step and the response's metrics over its segment."""

    t_step: float
    t_end: float
    r_from: float
    r_to: float
    y_initial: float
    y_final: float
    rise_time: float
    overshoot_pct: float
    peak: float
    settling_time: float
    steady_state_error: float

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def find_steps(t, r, min_jump: float | None = None) -> list[int]:
    """Return the indices k where r jumps by more than min_jump (default 1 % of its range)."""
    t, r = np.asarray(t, float), np.asarray(r, float)
    if r.size < 2:
        return []
    span = float(np.ptp(r))
    if span == 0.0:
        return []
    threshold = max(1e-9, 0.01 * span) if min_jump is None else min_jump
    jumps = np.abs(np.diff(r)) > threshold
    # A ramp or sine moves every sample; a step moves once: keep isolated jumps.
    k = np.flatnonzero(jumps) + 1
    return [int(i) for i in k if not (jumps[i - 2] if i >= 2 else False)
            and not (jumps[i] if i < jumps.size else False)]


def step_metrics(t, y, r_from: float, r_to: float, k0: int, k1: int) -> Step:
    """Metrics of the response y over samples [k0, k1) after a step r_from -> r_to at t[k0]."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    ts, ys = t[k0:k1], y[k0:k1]
    # The final value is ours: a segment ends at the next step, not at rest, and a noisy
    # measurement's last sample (step_info's default) is a poor final value.
    n_final = max(1, int(math.ceil(FINAL_FRACTION * ys.size)))
    y0, yf = float(y[k0 - 1] if k0 > 0 else ys[0]), float(np.mean(ys[-n_final:]))
    delta = yf - y0
    nan = float("nan")
    if ys.size < 3 or delta == 0.0:
        return Step(float(ts[0]), float(ts[-1]), r_from, r_to, y0, yf, nan, nan,
                    float(ys.max() if r_to >= r_from else ys.min()), nan, r_to - yf)
    s = np.sign(delta)
    progress = (ys - y0) / delta  # 0 at start, 1 at final value

    def first_passing(level: float) -> float:
        idx = np.flatnonzero(progress >= level)
        if idx.size == 0:
            return nan
        i = int(idx[0])
        if i == 0:
            return float(ts[0])
        # linear interpolation between the samples around the crossing
        p0, p1 = progress[i - 1], progress[i]
        return float(ts[i - 1] + (level - p0) / (p1 - p0) * (ts[i] - ts[i - 1]))

    info = control.step_info(ys - y0, ts - ts[0], final_output=delta,
                             SettlingTimeThreshold=SETTLING_BAND)
    # Ours, not step_info's: the rise time interpolated between samples (its is whole
    # samples), the peak as the signed extreme in the step's direction (its is max |y - y0|).
    rise = first_passing(0.9) - first_passing(0.1)
    peak = float(ys[int(np.argmax(s * ys))])
    overshoot = info["Overshoot"]
    overshoot = 0.0 if overshoot < 1e-9 else overshoot  # rounding, not overshoot
    settling = info["SettlingTime"]
    return Step(float(ts[0]), float(ts[-1]), float(r_from), float(r_to), y0, yf,
                float(rise), overshoot, peak, settling, float(r_to - yf))


def step_responses(t, r, y, min_jump: float | None = None) -> list[Step]:
    """Metrics for every step of reference r, each over the segment to the next step."""
    t, r, y = np.asarray(t, float), np.asarray(r, float), np.asarray(y, float)
    if not (t.shape == r.shape == y.shape):
        raise ValueError(f"t, r, y must have the same shape: {t.shape}, {r.shape}, {y.shape}")
    steps = find_steps(t, r, min_jump)
    bounds = steps + [t.size]
    return [step_metrics(t, y, float(r[k - 1]), float(r[k]), k, bounds[i + 1])
            for i, k in enumerate(steps)]


def rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def estimation_rms(estimate, truth, names) -> dict[str, float]:
    """{state name: RMS(estimate - truth)} over rows of two (n, len(names)) arrays."""
    e, x = np.asarray(estimate, float), np.asarray(truth, float)
    if e.shape != x.shape or e.ndim != 2 or e.shape[1] != len(names):
        raise ValueError(f"estimate {e.shape} and truth {x.shape} must both be "
                         f"(samples, {len(names)})")
    return {name: rms(e[:, i] - x[:, i]) for i, name in enumerate(names)}


def hold_reference(stamps, values, t) -> np.ndarray:
    """Return the reference in force at each t: the newest value stamped <= t (0 before)."""
    stamps, values, t = (np.asarray(stamps, float), np.asarray(values, float),
                         np.asarray(t, float))
    if stamps.size == 0:
        return np.zeros_like(t)
    order = np.argsort(stamps, kind="stable")
    stamps, values = stamps[order], values[order]
    idx = np.searchsorted(stamps, t, side="right") - 1
    out = np.where(idx >= 0, values[np.clip(idx, 0, None)], 0.0)
    return out
