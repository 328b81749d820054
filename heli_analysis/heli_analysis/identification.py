"""Rig constants from a recorded run: the lab's model regressed on the measured angles.

Each channel on its own, over the voltages the rig was given (docs/lab-report.md). In the
constants it identifies, V_s0 and the lab's K1, K2, K3, the model (docs/model.md) is
    p'' = K1 V_d,   e'' = K2 (V_s cos p - V_s0 cos e),   l'' = (K3 / V_s0) V_s cos e sin p
and, integrated twice over a window from its own initial angle and rate, each angle is
linear in its constants: p(t) = p0 + v0 t + K1 [[V_d]](t), and so on, the double integrals
[[.]] taken of the applied voltages (held over each sample) and the measured angles. So each
channel is a linear least-squares problem (numpy.linalg.lstsq) over the run cut into windows
off the stops, the windows' initial angles and rates projected out. A constant is returned
only when its Fisher information X^T X / sigma^2, and then the fit's residual, bound it
within `max_rel_halfwidth` (95 %), and only at a value a rig can have; otherwise it is
refused by name with the manoeuvre that would excite it. The intervals are the larger of s^2
(X^T X)^-1, scaled for a residual that is not white, and the sandwich with the windows as
clusters, at Student's t of the windows' degrees of freedom.

The rig file holds inertias: K1 = K_f l_p / J_p, K2 = K_f l_h / J_e, K3 = L2 / J_lambda, K_f
= -L2 / (l_h V_s0), L2 = g (m_c l_c - 2 m_p l_h). The overlay writes the inertias that give
the fitted K's at the overlay's V_s0; an inertia is reported only when every constant it is
made of was fitted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from heli_plant.encoder import Encoders
from heli_plant.model import Rig

#: What is fitted, in the order reported.
FITTED = ("V_s0", "K1", "K2", "K3")
#: The rig-file key each fitted constant sets in the overlay.
RIG_KEY = {"V_s0": "v_s0", "K1": "J_p", "K2": "J_e", "K3": "J_lambda"}
#: Names accepted by --params, folded to lower case, and the fitted constant they name.
ALIASES = {"v_s0": "V_s0", "k_f": "V_s0", "k1": "K1", "j_p": "K1", "k2": "K2",
           "j_e": "K2", "k3": "K3", "j_lambda": "K3"}
#: Each derived constant and the fitted ones it is made of.
DERIVED = {"K_f": ("V_s0",), "J_p": ("V_s0", "K1"), "J_e": ("V_s0", "K2"),
           "J_lambda": ("K3",)}
UNITS = {"V_s0": "V", "K_f": "N/V", "K1": "rad/(V s^2)", "K2": "rad/(V s^2)",
         "K3": "1/s^2", "J_p": "kg m^2", "J_e": "kg m^2", "J_lambda": "kg m^2"}
#: What each fitted constant needs from a run, for the refusal.
MANOEUVRES = {
    "V_s0": "a stretch of flight off the stops, the elevation held by a controller "
            "(part3_lqr_integral holds it from 9 s on)",
    "K1": "a pitch step, V_d moving the pitch by a few degrees (part2_pd's 0.1 rad "
          "steps, or part3_lqr_integral's 0.2 rad step at 16-19 s)",
    "K2": "an elevation-rate step, V_s moving away from the hover voltage off the stops "
          "(part3_lqr_integral's 0.5 rad/s step at 7-9 s)",
    "K3": "travel motion: a pitch held off zero for a second or more with the elevation "
          "off its stops (part2_travel_rate, or part3_lqr_integral's pitch step)",
}
#: Which channel shows each fitted constant.
SHOWN_BY = {"V_s0": "elevation", "K1": "pitch", "K2": "elevation", "K3": "travel"}
CHANNELS = ("pitch", "elevation", "travel")
#: A fitted constant further than this factor from the rig file's is no rig's: the model
#: or the rig file does not describe the run (rigs differ by percents, not by twice).
PLAUSIBLE_FACTOR = 2.0


class IdentificationError(ValueError):
    """A run that cannot give what was asked; the message names what is missing."""


@dataclass(frozen=True)
class Data:
    """A run's samples: t (s), seq, angles (N, 3) [p, e, travel] and the voltages before each."""

    t: np.ndarray
    seq: np.ndarray
    angles: np.ndarray
    v_s: np.ndarray
    v_d: np.ndarray

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.angles.shape != (n, 3) or not (self.seq.shape == self.v_s.shape
                                               == self.v_d.shape == (n,)):
            raise ValueError(f"Data needs N samples of t, seq, v_s, v_d and angles (N, 3); "
                             f"got t {self.t.shape}, angles {self.angles.shape}")


@dataclass(frozen=True)
class Estimate:
    """One constant: value, standard error, 95 % interval, the rig file's value."""

    name: str
    value: float
    std: float
    low: float
    high: float
    prior: float

    @property
    def unit(self) -> str:
        return UNITS.get(self.name, "")

    def as_dict(self) -> dict:
        return {"value": self.value, "std": self.std, "ci95": [self.low, self.high],
                "rig_file": self.prior, "unit": self.unit}


@dataclass(frozen=True)
class Identification:
    """What a run gave: the constants' estimates, those refused with why, residuals and extent."""

    estimates: dict[str, Estimate]      # only what the run identifies
    fitted: dict[str, float]            # rig-file keys -> value (the overlay)
    refused: dict[str, str]             # fitted name -> why, and what would excite it
    residual_rms: dict[str, float]      # rad per channel fitted
    noise: dict[str, float]             # rad per channel: the level the excitation is judged at
    windows: int
    window: float                       # s, the windows' mean length
    samples: int
    duration: float                     # s of data used
    autocorrelation: float              # the residual's largest variance factor (>= 1)
    rig: Rig                            # the rig file's rig with the identified values

    def identified(self, name: str) -> bool:
        """Whether a constant (V_s0, K_f, K1-K3, J_*) comes from the fit."""
        return name in self.estimates

    def as_dict(self) -> dict:
        return {"estimates": {k: e.as_dict() for k, e in self.estimates.items()},
                "rig_overlay": dict(self.fitted), "refused": dict(self.refused),
                "residual_rms_rad": dict(self.residual_rms), "noise_rad": dict(self.noise),
                "windows": self.windows, "window_s": self.window, "samples": self.samples,
                "duration_s": self.duration, "autocorrelation_factor": self.autocorrelation}


# -- the data ---------------------------------------------------------------------------

def windows(data: Data, rig: Rig, window: float, margin_deg: float = 1.0
            ) -> list[tuple[int, int]]:
    """Return (start, steps) of windows covering every stretch off the stops without seq gaps.

    Off the stops: pitch and elevation more than margin_deg from them. Each stretch of at
    least round(window / dt) steps is cut into as many equal windows of at least that length
    as it holds, so no sample off the stops is left out."""
    dt = rig.params.sample_time
    n = max(2, int(round(window / dt)))
    margin = math.radians(margin_deg)
    (p_lo, p_hi), (e_lo, e_hi) = rig.params.pitch_limits, rig.params.elevation_limits
    p, e = data.angles[:, 0], data.angles[:, 1]
    ok = (p > p_lo + margin) & (p < p_hi - margin) & (e > e_lo + margin) & (e < e_hi - margin)
    ok &= np.isfinite(data.angles).all(axis=1) & np.isfinite(data.v_s) & np.isfinite(data.v_d)
    # Sample k and k + 1 joined: both usable and consecutive in seq.
    joined = ok[:-1] & ok[1:] & (np.diff(data.seq) == 1)
    edges = np.diff(np.concatenate([[0], joined.astype(np.int8), [0]]))
    out = []
    for first, end in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        steps = int(end - first)
        count = steps // n
        if not count:
            continue
        bounds = np.linspace(first, end, count + 1).round().astype(int)
        out += [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:])]
    return out


def double_integral(a_start: np.ndarray, a_end: np.ndarray, dt: float) -> np.ndarray:
    """Return [[a]] at a window's n + 1 samples from rest, a linear over each step.

    a goes from a_start[k] to a_end[k] over step k: a voltage held over the step, an angle's
    function between its samples."""
    dv = 0.5 * dt * (a_start + a_end)
    v = np.concatenate([[0.0], np.cumsum(dv)])
    dx = v[:-1] * dt + dt * dt * (a_start / 3.0 + a_end / 6.0)
    return np.concatenate([[0.0], np.cumsum(dx)])


@dataclass
class _Channel:
    """One channel's regression: angle y and regressors X, initial angle and rate projected out."""

    name: str
    y: np.ndarray
    X: np.ndarray
    cluster: np.ndarray
    sigma: float                 # the quantization's q / sqrt(12), or the noise given

    def solve(self, columns: Sequence[int]) -> np.ndarray:
        theta, *_ = np.linalg.lstsq(self.X[:, columns], self.y, rcond=None)
        return theta


class _Windows:
    """The run's windows and each channel's regressors over them.

    Pitch [[V_d]]; elevation [[V_s cos p]], [[cos e]]; travel [[V_s cos e sin p]]; each
    window's initial angle and rate projected out (an orthonormal basis of 1, t per window)."""

    def __init__(self, data: Data, spans: Sequence[tuple[int, int]], dt: float,
                 sigma: np.ndarray):
        self.data, self.spans, self.dt, self.sigma = data, list(spans), dt, sigma
        self.bases = []
        for _, n in self.spans:
            tt = np.arange(n + 1) * dt
            self.bases.append(np.linalg.qr(np.column_stack([np.ones(n + 1), tt]))[0])
        self.cluster = np.concatenate([np.full(n + 1, w) for w, (_, n) in
                                       enumerate(self.spans)])

    def _channel(self, name: str, columns) -> _Channel:
        """columns(w, k, n): the window's regressors, (n + 1, m)."""
        c = CHANNELS.index(name)
        parts = []
        for w, (k, n) in enumerate(self.spans):
            M = np.column_stack([self.data.angles[k:k + n + 1, c], columns(w, k, n)])
            Q = self.bases[w]
            parts.append(M - Q @ (Q.T @ M))
        M = np.vstack(parts)
        return _Channel(name, M[:, 0], M[:, 1:], self.cluster, float(self.sigma[c]))

    def pitch(self) -> _Channel:
        def columns(w, k, n):
            v_d = self.data.v_d[k + 1:k + n + 1]          # held over step k -> k + 1
            return double_integral(v_d, v_d, self.dt)[:, None]
        return self._channel("pitch", columns)

    def pitch_path(self, K1: float) -> list[np.ndarray]:
        """Return each window's pitch as the model fitted with K1 tells it, finer than one count.

        A held pitch reads one count for seconds: up to q / 2 off, which [[sin p]] would
        carry whole."""
        out = []
        for w, (k, n) in enumerate(self.spans):
            v_d = self.data.v_d[k + 1:k + n + 1]
            R = K1 * double_integral(v_d, v_d, self.dt)
            Q = self.bases[w]
            rest = self.data.angles[k:k + n + 1, 0] - R
            out.append(Q @ (Q.T @ rest) + R)
        return out

    def columns(self, name: str, pitch: list[np.ndarray], w: int, dp: float = 0.0,
                de: float = 0.0) -> np.ndarray:
        """Return window w's regressors (n + 1, m) of the elevation or travel, angles moved by
        dp, de."""
        k, n = self.spans[w]
        v_s = self.data.v_s[k + 1:k + n + 1]               # held over step k -> k + 1
        p, e = pitch[w] + dp, self.data.angles[k:k + n + 1, 1] + de
        if name == "elevation":
            cp, ce = np.cos(p), np.cos(e)
            return np.column_stack([double_integral(v_s * cp[:-1], v_s * cp[1:], self.dt),
                                    double_integral(ce[:-1], ce[1:], self.dt)])
        a = np.cos(e) * np.sin(p)
        return double_integral(v_s * a[:-1], v_s * a[1:], self.dt)[:, None]

    def channel(self, name: str, pitch: list[np.ndarray]) -> _Channel:
        return self._channel(name, lambda w, k, n: self.columns(name, pitch, w))

    def held_shifts(self, name: str, pitch: list[np.ndarray], coef: np.ndarray,
                    quanta: np.ndarray) -> list[np.ndarray]:
        """Return the prediction's change when one window's pitch or elevation is off by q /
        sqrt(12).

        A held angle reads one count for seconds, so its error does not average out within a
        window (it does over windows). coef: the prediction's weights of the columns."""
        out = []
        rows = np.cumsum([0] + [n + 1 for _, n in self.spans])
        for w in range(len(self.spans)):
            base = self.columns(name, pitch, w)
            Q = self.bases[w]
            for axis, q in ((0, quanta[0]), (1, quanta[1])):
                moved = self.columns(name, pitch, w, dp=q if axis == 0 else 0.0,
                                     de=q if axis == 1 else 0.0)
                d = moved - base
                d = (d - Q @ (Q.T @ d)) @ coef
                full = np.zeros(rows[-1])
                full[rows[w]:rows[w + 1]] = d
                out.append(full)
        return out


# -- the statistics ---------------------------------------------------------------------

def _autocorrelation_factor(r: np.ndarray, cluster: np.ndarray, max_lag: int) -> float:
    """Return 1 + 2 sum of the residual's autocorrelation within windows, >= 1.

    Summed up to max_lag or until it first falls to zero: the variance of a mean of
    correlated samples over that of as many white ones."""
    var = float(np.mean(r * r))
    if var == 0.0:
        return 1.0
    same = cluster[1:] == cluster[:-1]
    total = 0.0
    for lag in range(1, max_lag + 1):
        if lag > 1:
            same = same[1:] & (cluster[lag:] == cluster[:-lag])
        if not same.any():
            break
        rho = float(np.mean((r[lag:] * r[:-lag])[same])) / var
        if rho <= 0.0:
            break
        total += rho
    return max(1.0, 1.0 + 2.0 * total)


def _covariance(J: np.ndarray, r: np.ndarray, cluster: np.ndarray, windows: int,
                max_lag: int) -> tuple[np.ndarray, float]:
    """Return the constants' covariance of a linear(ized) fit, and the autocorrelation factor.

    On the diagonal, the larger of s^2 (J^T J)^-1 times the factor and the cluster sandwich
    A^-1 B A^-1 (B from each window's score J_w^T r_w), whatever the correlation within a
    window."""
    A = J.T @ J
    A_inv = np.linalg.inv(A)
    dof = max(1, r.size - J.shape[1] - 2 * windows)
    factor = _autocorrelation_factor(r, cluster, max_lag)
    white = A_inv * (float(r @ r) / dof) * factor
    scores = np.zeros((windows, J.shape[1]))
    np.add.at(scores, cluster, J * r[:, None])
    sandwich = A_inv @ (scores.T @ scores) @ A_inv * windows / max(1, windows - 1)
    if not np.all(np.diag(white) > 0):
        return sandwich, factor
    scale = np.sqrt(np.maximum(1.0, np.diag(sandwich) / np.diag(white)))
    return white * np.outer(scale, scale), factor


def _t95(windows: int) -> float:
    """Return Student's t 95 % quantile at the windows' degrees of freedom (clusters, not
    samples)."""
    from scipy.stats import t

    return float(t.ppf(0.975, max(1, windows - 1)))


# -- the fit ----------------------------------------------------------------------------

def identify(data: Data, rig: Rig, wanted: Sequence[str] | None = None, *,
             window: float = 2.0, max_rel_halfwidth: float = 0.01,
             noise: Sequence[float] | None = None,
             on_evaluation: Callable[[], None] | None = None) -> Identification:
    """Fit the constants `wanted` (FITTED names or ALIASES; None: every one excited) to the run.

    With `wanted` given, a constant the run does not excite raises IdentificationError
    naming it and the manoeuvre that would; with None it keeps the rig file's value and is
    listed in `refused`. `noise` (rad per channel) is the level excitation is judged at;
    default q / sqrt(12), what a noiseless rig shows."""
    p = rig.params
    dt = p.sample_time
    asked = list(FITTED) if wanted is None else [ALIASES.get(w.lower(), w) for w in wanted]
    unknown = [w for w in asked if w not in FITTED]
    if unknown:
        raise IdentificationError(
            f"unknown constant(s) {unknown}; known: V_s0 (or K_f), K1 (J_p), K2 (J_e), "
            "K3 (J_lambda)")
    if not (math.isfinite(max_rel_halfwidth) and max_rel_halfwidth > 0):
        raise IdentificationError(f"max_rel_halfwidth={max_rel_halfwidth!r} must be > 0 "
                                  "(e.g. 0.01 for +-1 % at 95 %)")
    if data.t.size > 1:
        steps = np.diff(data.t)
        if abs(float(np.median(steps)) - dt) > 1e-3 * dt:
            raise IdentificationError(
                f"the run's sample time {float(np.median(steps)):.6g} s is not the rig "
                f"file's sample_time {dt:g} s; pass the rig file the run was made with")
    spans = windows(data, rig, window)
    if not spans:
        raise IdentificationError(
            f"no {window:g} s stretch of the run stays off the stops (pitch and elevation "
            "more than 1 deg inside them, no gap in seq): fly the rig off its stops, e.g. "
            "heli up part3_lqr_integral")
    floor = np.sqrt(Encoders.of_rig(rig).quantization_variance())
    sigma = floor if noise is None else np.maximum(np.asarray(noise, float), floor)
    fit = _Fit(rig, _Windows(data, spans, dt, sigma), max_rel_halfwidth,
               max_lag=max(1, int(round(window / dt)) // 2))
    for name in FITTED:
        if name in asked:
            fit.run(name)
            if on_evaluation is not None:
                on_evaluation()
    if wanted is not None:
        missing = [name for name in asked if name in fit.refused]
        if missing:
            raise IdentificationError("; ".join(f"{m}: {fit.refused[m]}" for m in missing))
    # What was asked, and V_s0 where K3 was (the travel's gain is K3 / V_s0).
    keep = set(asked) | ({"V_s0"} if "K3" in asked else set())
    estimates = fit.estimates(keep)
    fitted = _overlay(rig, {k: e.value for k, e in estimates.items() if k in FITTED})
    samples = sum(n + 1 for _, n in spans)
    return Identification(
        estimates=estimates, fitted=fitted,
        refused={k: v for k, v in fit.refused.items() if k in asked},
        residual_rms=fit.residual_rms, noise=dict(zip(CHANNELS, map(float, sigma))),
        windows=len(spans), window=sum(n for _, n in spans) * dt / len(spans),
        samples=samples, duration=sum(n for _, n in spans) * dt,
        autocorrelation=max(fit.factors.values(), default=1.0),
        rig=rig.with_params(**fitted))


class _Fit:
    """The channels' regressions, one fitted constant at a time, and what each refused."""

    def __init__(self, rig: Rig, windows: _Windows, max_rel_halfwidth: float,
                 max_lag: int):
        self.rig = rig
        self.windows = windows
        self.channels: dict[str, _Channel] = {}
        self.W = len(windows.spans)
        self.limit = max_rel_halfwidth
        self.max_lag = max_lag
        self.prior = {"V_s0": rig.params.v_s0, "K1": rig.K1, "K2": rig.K2, "K3": rig.K3}
        self.value: dict[str, float] = {}
        self.cov: dict[tuple[str, ...], np.ndarray] = {}
        self.refused: dict[str, str] = {}
        self.residual_rms: dict[str, float] = {}
        self.factors: dict[str, float] = {}
        self.t95 = _t95(self.W)
        self.quanta = np.sqrt(Encoders.of_rig(rig).quantization_variance())[:2]

    def run(self, name: str) -> None:
        """Fit the channel that shows `name`, after those it needs (pitch, then elevation's
        V_s0)."""
        if "pitch" not in self.channels:
            self.channels["pitch"] = self.windows.pitch()
            self._pitch()
            self.path = self.windows.pitch_path(self.path_K1)
        if name in ("V_s0", "K2", "K3") and "elevation" not in self.channels:
            self.channels["elevation"] = self.windows.channel("elevation", self.path)
            self._elevation()
        if name == "K3" and "travel" not in self.channels:
            self.channels["travel"] = self.windows.channel("travel", self.path)
            self._travel()

    # Each channel: the Jacobian of the angle in the constants at the prior (the
    # Cramer-Rao bound at the noise level: is it excited at all?), then the fit and its
    # honest covariance, then whether the value is a rig's.

    def _pitch(self) -> None:
        ch = self.channels["pitch"]
        X = ch.X[:, [0]]
        self.path_K1 = self.prior["K1"]
        if self._weak(["K1"], X, ch):
            return
        (K1,) = ch.solve([0])
        # The pitch path is the data's, whatever the rig file says K1 is.
        self.path_K1 = float(K1)
        self._accept(["K1"], [K1], X, ch.y - X[:, 0] * K1, ch)

    def _elevation(self) -> None:
        # e = K2 [[V_s cos p]] - K2 V_s0 [[cos e]]: linear in (a, b) = (K2, -K2 V_s0);
        # a constant the run does not excite is held at the rig file's, the other fitted.
        ch = self.channels["elevation"]
        G, H = ch.X[:, 0], ch.X[:, 1]
        K2, V = self.prior["K2"], self.prior["V_s0"]
        J = np.column_stack([G - V * H, -K2 * H])          # d e / d (K2, V_s0)
        weak = self._weak(["K2", "V_s0"], J, ch)
        if not weak:
            a, b = ch.solve([0, 1])
            K2, V = a, (-b / a if a else math.nan)
            J = np.column_stack([G - V * H, -K2 * H])
            self._accept(["K2", "V_s0"], [K2, V], J, ch.y - K2 * (G - V * H), ch,
                         [K2, -K2 * V])
        elif "K2" in weak:
            self.refused.pop("V_s0", None)
            if not self._weak(["V_s0"], J[:, [1]], ch):
                (V,) = np.linalg.lstsq(-K2 * H[:, None], ch.y - K2 * G, rcond=None)[0]
                self._accept(["V_s0"], [V], -K2 * H[:, None], ch.y - K2 * (G - V * H), ch,
                             [K2, -K2 * V])
        elif not self._weak(["K2"], J[:, [0]], ch):
            (K2,) = np.linalg.lstsq(J[:, [0]], ch.y, rcond=None)[0]
            self._accept(["K2"], [K2], J[:, [0]], ch.y - K2 * (G - V * H), ch,
                         [K2, -K2 * V])

    def _travel(self) -> None:
        # l = (K3 / V_s0) [[V_s cos e sin p]]: K3 needs V_s0.
        ch = self.channels["travel"]
        if "V_s0" not in self.value:
            self.refused["K3"] = ("not identified: it needs V_s0 from the same run, which "
                                  f"this run does not give ({self.refused.get('V_s0')})")
            return
        X = ch.X[:, [0]] / self.value["V_s0"]
        if self._weak(["K3"], X, ch):
            return
        (K3,) = np.linalg.lstsq(X, ch.y, rcond=None)[0]
        self._accept(["K3"], [K3], X, ch.y - X[:, 0] * K3, ch, [K3 / self.value["V_s0"]])

    def _weak(self, names, J, ch) -> list[str]:
        """Refuse the constants whose Cramer-Rao bound at the sensor's noise exceeds the limit.

        The bound as a relative 95 % half-width, inf where the information is singular. J: d
        angle / d constants at the rig file's values."""
        try:
            var = np.diag(np.linalg.inv(J.T @ J)) * ch.sigma**2
        except np.linalg.LinAlgError:
            var = np.full(len(names), math.inf)
        weak = []
        for n, v in zip(names, var):
            half = self.t95 * math.sqrt(v) / abs(self.prior[n]) if v > 0 else math.inf
            if not half < self.limit:
                weak.append(n)
                self.refused[n] = self._why(
                    n, f"at best +-{_pct(half)} at 95 % at the sensor's {ch.sigma:.2g} rad", ch)
        return weak

    def _accept(self, names, values, J, r, ch, coef=None) -> None:
        """Keep the constants whose interval is within the limit at a rig's value; refuse the
        others.

        The covariance adds, to the residual's, what the held angles in the regressors can
        move them (coef: the prediction's weights of the columns)."""
        try:
            cov, factor = _covariance(J, r, ch.cluster, self.W, self.max_lag)
        except np.linalg.LinAlgError:
            for n in names:
                self.refused[n] = self._why(n, "a singular fit", ch)
            return
        if coef is not None:
            A_inv_Jt = np.linalg.solve(J.T @ J, J.T)
            for d in self.windows.held_shifts(ch.name, self.path, np.asarray(coef, float),
                                              self.quanta):
                g = A_inv_Jt @ d
                cov = cov + np.outer(g, g)
        self.factors[ch.name] = factor
        self.residual_rms[ch.name] = float(np.sqrt(np.mean(r * r)))
        ok = []
        for i, (n, v) in enumerate(zip(names, values)):
            std = math.sqrt(cov[i, i]) if cov[i, i] > 0 else 0.0
            prior = self.prior[n]
            ratio = v / prior if prior else math.nan
            half = self.t95 * std / abs(v) if v else math.inf
            if not (math.isfinite(v) and 1 / PLAUSIBLE_FACTOR <= ratio <= PLAUSIBLE_FACTOR):
                self.refused[n] = (
                    f"not identified: the fit gives {v:.4g}, {ratio:.3g} times the rig "
                    f"file's {prior:.4g}, no rig's value (rigs differ by percents): the "
                    "rig file is not the one the run was flown with, or the lab's model "
                    f"does not describe the {ch.name} of this run")
            elif not (std > 0 and half < self.limit):
                self.refused[n] = self._why(n, f"fitted +-{_pct(half)} at 95 %", ch)
            else:
                ok.append(i)
        for i in ok:
            self.value[names[i]] = float(values[i])
        key = tuple(names[i] for i in ok)
        if key:
            self.cov[key] = cov[np.ix_(ok, ok)]

    def _why(self, name: str, how: str, ch: _Channel) -> str:
        rms = float(np.sqrt(np.mean(ch.y**2))) if ch.y.size else 0.0
        return (f"not excited by this run ({how}; {self.W} windows off the stops, "
                f"{ch.name} {math.degrees(rms):.2g} deg RMS off its windows' lines "
                f"against the sensor's {math.degrees(ch.sigma):.2g} deg); it needs "
                f"{MANOEUVRES[name]}")

    def estimates(self, keep: set[str]) -> dict[str, Estimate]:
        """Return the fitted constants in `keep`, then the derived ones of kept parts (delta
        method)."""
        std: dict[str, float] = {}
        cov_of: dict[str, tuple[tuple[str, ...], int]] = {}
        for key, cov in self.cov.items():
            for i, n in enumerate(key):
                std[n] = math.sqrt(cov[i, i])
                cov_of[n] = (key, i)

        def covariance(a: str, b: str) -> float:
            (ka, ia), (kb, ib) = cov_of[a], cov_of[b]
            return float(self.cov[ka][ia, ib]) if ka == kb else 0.0

        out = {}
        value = {n: v for n, v in self.value.items() if n in keep}
        for n in FITTED:
            if n in value:
                out[n] = self._estimate(n, value[n], std[n], self.prior[n])
        rig, p = self.rig, self.rig.params

        def derived(th):
            K_f = -rig.L2 / (p.l_h * th["V_s0"]) if "V_s0" in th else math.nan
            return {"K_f": K_f, "J_p": K_f * p.l_p / th.get("K1", math.nan),
                    "J_e": K_f * p.l_h / th.get("K2", math.nan),
                    "J_lambda": rig.L2 / th.get("K3", math.nan)}

        base = derived(value)
        prior = {"K_f": rig.K_f, "J_p": rig.J_p, "J_e": rig.J_e, "J_lambda": rig.J_lambda}
        for n, parts in DERIVED.items():
            if not all(q in value for q in parts):
                continue
            grad = {}
            for q in parts:
                moved = dict(value)
                h = 1e-7 * abs(value[q])
                moved[q] += h
                grad[q] = (derived(moved)[n] - base[n]) / h
            var = sum(grad[a] * grad[b] * covariance(a, b) for a in parts for b in parts)
            out[n] = self._estimate(n, base[n], math.sqrt(max(var, 0.0)), prior[n])
        return out

    def _estimate(self, name, value, std, prior) -> Estimate:
        half = self.t95 * std
        return Estimate(name, float(value), float(std), float(value - half),
                        float(value + half), float(prior))


def _pct(x: float) -> str:
    return "inf %" if not math.isfinite(x) else f"{100 * x:.2g} %"


def _overlay(rig: Rig, values: dict[str, float]) -> dict[str, float]:
    """Return the rig-file keys that give the fitted constants: v_s0 and the inertias.

    Each inertia gives its fitted K at the overlay's V_s0, so an unfitted K keeps the rig
    file's inertia."""
    p = rig.params
    v_s0 = values.get("V_s0", p.v_s0)
    K_f = -rig.L2 / (p.l_h * v_s0)
    out = {}
    if "V_s0" in values:
        out["v_s0"] = float(v_s0)
    if "K1" in values:
        out["J_p"] = float(K_f * p.l_p / values["K1"])
    if "K2" in values:
        out["J_e"] = float(K_f * p.l_h / values["K2"])
    if "K3" in values:
        out["J_lambda"] = float(rig.L2 / values["K3"])
    return out
