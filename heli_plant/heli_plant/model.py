"""The 3-DOF helicopter's model: rig constants, nonlinear dynamics, linearization.

The one source of the rig's numbers (they come from config/helicopter.yaml); control
and estimation import this module, never copy it. Plain numpy, no ROS.

State x = [p, p_dot, e, e_dot, lam, lam_dot] (pitch, elevation, travel and rates),
input u = [V_s, V_d] (voltage sum and difference, totals, not deviations).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

STATE_NAMES = ("pitch", "pitch_rate", "elevation", "elevation_rate", "travel", "travel_rate")
INPUT_NAMES = ("v_s", "v_d")
ANGLE_NAMES = ("pitch", "elevation", "travel")
#: Index of each angle in the state vector.
ANGLE_INDEX = {"pitch": 0, "elevation": 2, "travel": 4}
#: The moments of inertia a rig file may give (else those of the point masses).
INERTIA_NAMES = ("J_p", "J_e", "J_lambda")
#: The state indices of pitch, elevation, travel, in ANGLE_NAMES order.
ANGLE_STATES = tuple(ANGLE_INDEX[name] for name in ANGLE_NAMES)


class RigConfigError(ValueError):
    """A rig file or rig value is missing or out of range; the message says which."""


@dataclass(frozen=True)
class RigParameters:
    """Physical constants and sensor facts of one rig (docs/model.md, "The rig")."""

    g: float = 9.81
    l_c: float = 0.46
    l_h: float = 0.66
    l_p: float = 0.175
    m_c: float = 1.92
    m_p: float = 0.72
    v_s0: float = 6.6
    v_max: float = 5.0
    pitch_limits_deg: tuple[float, float] = (-32.0, 32.0)
    elevation_limits_deg: tuple[float, float] = (-27.5, 36.0)
    counts_per_rev: tuple[int, int, int] = (4096, 4096, 8192)
    elevation_offset: float = -0.54
    rate_filter_bandwidth: float = 50.0
    sample_time: float = 0.002
    joystick_sample_time: float = 0.01
    # Measured moments of inertia (kg m^2), e.g. identified from a run by heli identify;
    # None: those of the point masses (docs/model.md).
    J_p: float | None = None
    J_e: float | None = None
    J_lambda: float | None = None
    # Dynamics the lab's model leaves out, each off by default (docs/model.md,
    # "Unmodeled dynamics"): viscous friction per axis (N m s/rad: pitch, elevation,
    # travel), in the equations of motion; the motors' first-order lag (s) and a
    # transport delay of whole samples between command and motors, in the simulated
    # rig only (the 6-state model cannot hold them).
    friction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motor_time_constant: float = 0.0
    delay_samples: int = 0

    def __post_init__(self) -> None:
        positive = ("g", "l_c", "l_h", "l_p", "m_c", "m_p", "v_s0", "v_max",
                    "rate_filter_bandwidth", "sample_time", "joystick_sample_time")
        optional = tuple(name for name in INERTIA_NAMES if getattr(self, name) is not None)
        for name in positive + optional:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise RigConfigError(f"rig value {name}={value!r} must be a finite number > 0")
        for name in ("pitch_limits_deg", "elevation_limits_deg"):
            lo, hi = _pair(name, getattr(self, name))
            if not lo < 0 < hi:
                raise RigConfigError(
                    f"rig value {name}={[lo, hi]} must be [lower, upper] with lower < 0 < upper")
            object.__setattr__(self, name, (lo, hi))
        counts = tuple(self.counts_per_rev)
        if len(counts) != 3 or any(not float(c).is_integer() or c <= 0 for c in counts):
            raise RigConfigError(
                f"rig value counts_per_rev={list(counts)} must be three positive integers "
                "(pitch, elevation, travel)")
        object.__setattr__(self, "counts_per_rev", tuple(int(c) for c in counts))
        friction = tuple(self.friction)
        if len(friction) != 3 or any(isinstance(b, bool) or not isinstance(b, (int, float))
                                     or not math.isfinite(b) or b < 0 for b in friction):
            raise RigConfigError(
                f"rig value friction={list(friction)} must be three numbers >= 0 "
                "(pitch, elevation, travel viscous friction, N m s/rad)")
        object.__setattr__(self, "friction", tuple(float(b) for b in friction))
        tau = self.motor_time_constant
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) \
                or not math.isfinite(tau) or tau < 0:
            raise RigConfigError(f"rig value motor_time_constant={tau!r} must be a number "
                                 ">= 0 (s; 0: the motors follow their voltage at once)")
        delay = self.delay_samples
        if isinstance(delay, bool) or not float(delay).is_integer() or delay < 0:
            raise RigConfigError(f"rig value delay_samples={delay!r} must be a whole number "
                                 ">= 0 of samples")
        object.__setattr__(self, "delay_samples", int(delay))
        if self.m_c * self.l_c >= 2 * self.m_p * self.l_h:
            raise RigConfigError(
                f"rig with m_c*l_c={self.m_c * self.l_c:.4f} >= 2*m_p*l_h="
                f"{2 * self.m_p * self.l_h:.4f} needs no thrust to hover; the head must be "
                "heavier than the counterweight (L2 < 0)")

    @property
    def pitch_limits(self) -> tuple[float, float]:
        return tuple(math.radians(v) for v in self.pitch_limits_deg)

    @property
    def elevation_limits(self) -> tuple[float, float]:
        return tuple(math.radians(v) for v in self.elevation_limits_deg)


def _pair(name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise RigConfigError(f"rig value {name}={value!r} must be a pair [lower, upper]") from None
    return lo, hi


@dataclass(frozen=True)
class Rig:
    """A rig with its derived constants (docs/model.md): K_f, L1-L4, inertias, V_s*, K1-K3."""

    params: RigParameters = field(default_factory=RigParameters)

    # Derived constants, filled in __post_init__ (frozen dataclass: object.__setattr__).
    J_p: float = field(init=False)
    J_e: float = field(init=False)
    J_lambda: float = field(init=False)
    K_f: float = field(init=False)
    L1: float = field(init=False)
    L2: float = field(init=False)
    L3: float = field(init=False)
    L4: float = field(init=False)
    V_s_star: float = field(init=False)
    K1: float = field(init=False)
    K2: float = field(init=False)
    K3: float = field(init=False)
    _frictionless: bool = field(init=False, repr=False, compare=False)
    #: (L1, J_p, L2, L3, J_e, L4, J_lambda): the constants of `derivatives`.
    terms: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = self.params
        J_p = 2 * p.m_p * p.l_p**2 if p.J_p is None else p.J_p
        J_e = p.m_c * p.l_c**2 + 2 * p.m_p * p.l_h**2 if p.J_e is None else p.J_e
        J_lambda = (p.m_c * p.l_c**2 + 2 * p.m_p * (p.l_h**2 + p.l_p**2)
                    if p.J_lambda is None else p.J_lambda)
        L2 = p.g * (p.m_c * p.l_c - 2 * p.m_p * p.l_h)
        # K_f from the measured hover voltage: L2 + L3 V_s0 = 0 at p = e = 0.
        K_f = -L2 / (p.l_h * p.v_s0)
        L1, L3, L4 = K_f * p.l_p, K_f * p.l_h, -K_f * p.l_h
        V_s_star = -L2 / L3
        values = dict(J_p=J_p, J_e=J_e, J_lambda=J_lambda, K_f=K_f, L1=L1, L2=L2, L3=L3,
                      L4=L4, V_s_star=V_s_star, K1=L1 / J_p, K2=L3 / J_e,
                      K3=L4 * V_s_star / J_lambda)
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_frictionless", not any(p.friction))
        object.__setattr__(self, "terms", (L1, J_p, L2, L3, J_e, L4, J_lambda))

    def with_params(self, **changes) -> Rig:
        """The same rig with some parameters changed (e.g. another rig's v_s0)."""
        return Rig(replace(self.params, **changes))

    def constants(self) -> dict[str, float]:
        """The lab's first result: the constants of this rig, by name."""
        names = ("K_f", "K1", "K2", "K3", "V_s_star", "J_p", "J_e", "J_lambda",
                 "L1", "L2", "L3", "L4")
        return {name: float(getattr(self, name)) for name in names}

    # -- dynamics ---------------------------------------------------------------------

    @property
    def frictionless(self) -> bool:
        """Whether the rig has no viscous friction (the lab model's default)."""
        return self._frictionless

    def derivatives(self, x: Sequence[float], v_s: float, v_d: float) -> tuple[float, ...]:
        """x_dot of the nonlinear equations of motion (docs/model.md):
        J_p p'' = L1 V_d, J_e e'' = L2 cos e + L3 V_s cos p, J_l l'' = L4 V_s cos e sin p,
        each less b_i times its rate with the rig's viscous friction b (default 0)."""
        if self._frictionless:
            return derivatives(x, v_s, v_d, self.terms)
        p, pd, e, ed, _, ld = x
        cos_e = math.cos(e)
        b_p, b_e, b_l = self.params.friction
        return (pd,
                (self.L1 * v_d - b_p * pd) / self.J_p,
                ed,
                (self.L2 * cos_e + self.L3 * v_s * math.cos(p) - b_e * ed) / self.J_e,
                ld,
                (self.L4 * v_s * cos_e * math.sin(p) - b_l * ld) / self.J_lambda)

    def equilibrium(self) -> tuple[np.ndarray, np.ndarray]:
        """(x*, u*): level rig at rest, V_s = V_s*, V_d = 0."""
        return np.zeros(6), np.array([self.V_s_star, 0.0])

    def linearize(self, x0: Sequence[float] | None = None, u0: Sequence[float] | None = None,
                  eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) = Jacobians of derivatives() at (x0, u0), by central differences
        (default: the equilibrium). Checked against the closed forms K1, K2, K3 in tests."""
        xs, us = self.equilibrium()
        x0 = xs if x0 is None else np.asarray(x0, dtype=float)
        u0 = us if u0 is None else np.asarray(u0, dtype=float)
        f = lambda x, u: np.array(self.derivatives(x, u[0], u[1]))  # noqa: E731
        A = np.empty((6, 6))
        B = np.empty((6, 2))
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = eps
            A[:, j] = (f(x0 + dx, u0) - f(x0 - dx, u0)) / (2 * eps)
        for j in range(2):
            du = np.zeros(2)
            du[j] = eps
            B[:, j] = (f(x0, u0 + du) - f(x0, u0 - du)) / (2 * eps)
        # Central differences of these smooth terms are exact to ~1e-10; drop the dust
        # so that structural zeros are zeros (rank tests, printing).
        A[np.abs(A) < 1e-9] = 0.0
        B[np.abs(B) < 1e-9] = 0.0
        return A, B


# -- the lab's state-space models ------------------------------------------------------

def derivatives(x, v_s, v_d, terms: Sequence[float], cos=math.cos, sin=math.sin) -> tuple:
    """x_dot of the frictionless equations of motion (docs/model.md), terms = Rig.terms:
    J_p p'' = L1 V_d, J_e e'' = L2 cos e + L3 V_s cos p, J_l l'' = L4 V_s cos e sin p.
    Broadcast-safe: x's entries, v_s, v_d and terms may be floats or numpy arrays (then
    cos=np.cos, sin=np.sin), evaluated in the same order either way."""
    L1, J_p, L2, L3, J_e, L4, J_l = terms
    p, pd, e, ed, _, ld = x
    cos_e = cos(e)
    return (pd, L1 * v_d / J_p, ed, (L2 * cos_e + L3 * v_s * cos(p)) / J_e, ld,
            L4 * v_s * cos_e * sin(p) / J_l)


def part4_model(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of Part IV: x = [p, p_dot, e, e_dot, lam, lam_dot], u = [V_s~, V_d~],
    the Jacobian of the nonlinear model at the equilibrium."""
    return rig.linearize()


def output_matrix(measured: Sequence[str]) -> np.ndarray:
    """C that picks the measured angles (a subset of pitch, elevation, travel) from x."""
    measured = list(measured)
    unknown = [m for m in measured if m not in ANGLE_INDEX]
    if unknown or not measured or len(set(measured)) != len(measured):
        raise ValueError(
            f"measured={measured} must be distinct names from {list(ANGLE_NAMES)}, at least one")
    C = np.zeros((len(measured), 6))
    for i, name in enumerate(measured):
        C[i, ANGLE_INDEX[name]] = 1.0
    return C


#: Part III keeps [p, p_dot, e_dot] of the six states.
PART3_STATES = (0, 1, 3)


def part3_model(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of Part III: x = [p~, p_dot, e_dot], u = [V_s~, V_d~], y = [p, e_dot]:
    the rows and columns of the Part IV model that these states span."""
    A6, B6 = part4_model(rig)
    idx = list(PART3_STATES)
    A = A6[np.ix_(idx, idx)]
    B = B6[idx, :]
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return A, B, C


# -- loading ----------------------------------------------------------------------------

def default_rig_file() -> Path:
    """The rig file in force: $HELI_RIG_FILE, else the installed heli_plant share,
    else the repository's config/helicopter.yaml."""
    env = os.environ.get("HELI_RIG_FILE")
    if env:
        return Path(env)
    try:
        from ament_index_python.packages import get_package_share_directory
        candidate = Path(get_package_share_directory("heli_plant")) / "config" / "helicopter.yaml"
        if candidate.is_file():
            return candidate
    except Exception:  # not installed, or no ament index: fall back to the source tree
        pass
    return Path(__file__).resolve().parents[2] / "config" / "helicopter.yaml"


def rig_parameters_from_mapping(values: Mapping, source: str = "rig") -> RigParameters:
    """RigParameters from a mapping of its field names; unknown keys are refused."""
    known = {f.name for f in fields(RigParameters)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise RigConfigError(f"{source}: unknown rig key(s) {unknown}; known: {sorted(known)}")
    kwargs = {}
    for key, value in values.items():
        kwargs[key] = tuple(value) if isinstance(value, list) else value
    try:
        return RigParameters(**kwargs)
    except RigConfigError as err:
        raise RigConfigError(f"{source}: {err}") from None


def load_rig(path: str | os.PathLike | None = None, **overrides) -> Rig:
    """The rig described by a YAML file's `rig:` section (default: default_rig_file()),
    with keyword overrides (e.g. v_s0=7.0 for another rig).

    A file with a `base:` key (a rig file; a relative path is taken from the file's
    own directory) is an overlay: its `rig:` section holds only the keys that differ
    from the base's, e.g. those `heli identify` measured."""
    path = Path(path) if path is not None else default_rig_file()
    values = _rig_values(path, ())
    values.update({k: v for k, v in overrides.items() if v is not None})
    return Rig(rig_parameters_from_mapping(values, source=str(path)))


def _rig_values(path: Path, seen: tuple[Path, ...]) -> dict:
    """The `rig:` mapping of a rig file, over its base's when it names one."""
    import yaml

    try:
        text = path.read_text()
    except OSError as err:
        raise RigConfigError(f"{path}: cannot read rig file ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise RigConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("rig"), dict):
        raise RigConfigError(f"{path}: needs a mapping 'rig:' with the rig's constants")
    if "base" not in data:
        return dict(data["rig"])
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise RigConfigError(f"{path}: base={base!r} must be the path of a rig file")
    base_path = Path(base) if Path(base).is_absolute() else path.parent / base
    here = path.resolve()
    if here in seen:
        raise RigConfigError(f"{path}: base files name each other in a loop "
                             f"({' -> '.join(str(p) for p in seen + (here,))})")
    try:
        values = _rig_values(base_path, seen + (here,))
    except RigConfigError as err:
        raise RigConfigError(f"{path}: base: {err}") from None
    values.update(data["rig"])
    return values
