"""The seam for a control law of one's own (docs/your-own-controller.md), no ROS.

ControlLaw is what the node calls each sample, LawReport what it publishes of it; the
built-in heli_control.laws.Law is one such law. The node keeps the lockstep seq rule, the
reference schedule and the safety rules itself (heli_control.safety): a law sees each sample
once, in increasing time, and reset() when the run starts over.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from heli_common.plugins import PluginError, load_class, require_methods

#: The methods a ControlLaw has, with the arguments the node passes.
LAW_METHODS = {"step": ("x", "r", "t_ns"), "reset": (), "report": ()}
#: LawReport's matrices and numbers.
MATRICES = ("K", "P", "Q", "R")
SCALARS = ("K_pp", "K_pd", "K_rp", "rho", "K_ep", "K_ei", "K_ed", "V_s_star")


@dataclass(frozen=True)
class LawReport:
    """What /heli/controller/status says of the law; what does not apply stays empty, NaN or 0."""

    mode: str  # a name for the law (status `mode`)
    poles: tuple[complex, ...] = ()  # closed-loop poles of the linear design
    K: np.ndarray | None = None  # u = P r - K x
    P: np.ndarray | None = None
    Q: np.ndarray | None = None  # LQR weights
    R: np.ndarray | None = None
    controllability_rank: int = 0
    K_pp: float = math.nan  # the monovariable modes' scalar gains
    K_pd: float = math.nan
    K_rp: float = math.nan
    rho: float = math.nan
    K_ep: float = math.nan
    K_ei: float = math.nan
    K_ed: float = math.nan
    V_s_star: float = math.nan  # the voltage sum fed forward, V
    anti_windup: str = "none"

    def as_dict(self) -> dict:
        """Return what applies, JSON-ready: poles as [re, im] pairs, matrices as nested lists."""
        out: dict = {"mode": self.mode,
                     "closed_loop_poles": [[complex(p).real, complex(p).imag]
                                           for p in self.poles]}
        for name in MATRICES:
            value = getattr(self, name)
            if value is not None:
                out[name] = np.asarray(value, dtype=float).tolist()
        if self.controllability_rank:
            out["controllability_rank"] = int(self.controllability_rank)
        for name in SCALARS:
            value = float(getattr(self, name))
            if not math.isnan(value):
                out[name] = value
        out["anti_windup"] = self.anti_windup
        return out


@runtime_checkable
class ControlLaw(Protocol):
    """A per-sample control law, as the controller node runs it."""

    def step(self, x: Sequence[float], r: Sequence[float], t_ns: int) -> tuple[float, float]:
        """Return (V_s, V_d), the motor voltage sum (V_s* included) and difference, for a sample.

        t_ns in ns; x = [p, p_dot, e, e_dot, travel, travel_rate] (rad, rad/s); r = (pitch,
        elevation_rate, travel_rate, elevation)."""
        ...

    def reset(self) -> None:
        """Integral states to zero, no sample seen (a restarted simulator)."""
        ...

    def report(self) -> LawReport:
        """The gains in force, for /heli/controller/status."""
        ...


def describe(report: LawReport) -> str:
    """One line on the gains in force, for the log."""
    text = report.mode
    if report.K is not None:
        text += f": K={np.round(report.K, 3).tolist()}"
        if report.P is not None:
            text += f", P={np.round(report.P, 3).tolist()}"
    elif not math.isnan(report.K_pp):
        text += f": K_pp={report.K_pp:.4g}, K_pd={report.K_pd:.4g}"
        if not math.isnan(report.K_rp):
            text += f", K_rp={report.K_rp:g} (rho={report.rho:.4g})"
        if not math.isnan(report.K_ep):
            text += f", elevation PID {report.K_ep:g}/{report.K_ei:g}/{report.K_ed:g}"
    if not math.isnan(report.V_s_star):
        text += f", V_s*={report.V_s_star:g} V"
    return text


def load_law(spec: str, rig) -> ControlLaw:
    """Load `package.module:Class` as Class(rig); PluginError says what is wrong."""
    cls = load_class(spec)
    try:
        law = cls(rig)
    except Exception as err:
        raise PluginError(f"{cls.__name__}(rig) raised {type(err).__name__}: {err}") from None
    require_methods(law, LAW_METHODS)
    check_report(law)
    return law


def check_report(law: ControlLaw) -> LawReport:
    """law.report(), a LawReport whose matrices are 2-D arrays of numbers."""
    try:
        report = law.report()
    except Exception as err:
        raise PluginError(f"report() raised {type(err).__name__}: {err}") from None
    if not isinstance(report, LawReport):
        raise PluginError(f"report() returned {type(report).__name__}, not an "
                          "heli_control.interface.LawReport")
    for name in MATRICES:
        value = getattr(report, name)
        if value is None:
            continue
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.ndim != 2:
            raise PluginError(f"report().{name}={value!r} must be a 2-D array "
                              "of numbers (or None)")
    for name in SCALARS:
        if not isinstance(getattr(report, name), (int, float)):
            raise PluginError(f"report().{name}={getattr(report, name)!r} must be "
                              "a number (NaN where it does not apply)")
    try:
        [complex(p) for p in report.poles]
    except (TypeError, ValueError):
        raise PluginError(f"report().poles={report.poles!r} must be complex "
                          "numbers") from None
    if not isinstance(report.mode, str) or not isinstance(report.anti_windup, str):
        raise PluginError(f"report().mode={report.mode!r} and anti_windup="
                          f"{report.anti_windup!r} must be strings")
    return report
