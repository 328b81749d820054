"""Lab numbers the observer tests share: the Part IV controller's closed-loop poles
(LQR with integral action on the Part III model, docs/estimation.md), computed here from the
model with python-control so that the observer tests stand without heli_control,
and the encoder-derived noise level of the Part IV configs."""

from __future__ import annotations

import math

import numpy as np

from heli_bringup.scenario import node_params, read_params_file
from heli_plant.model import load_rig, part3_model

RIG = load_rig()
#: the lab's Part IV.2: Q = diag(20, 25, 90, 30, 40), R = I.
PART4_Q = (20.0, 25.0, 90.0, 30.0, 40.0)
#: the lab's Part IV.3 (two sensors): Q = diag(3, 3, 90, 0.01, 0.01), R = 250 I.
TWO_SENSOR_Q = (3.0, 3.0, 90.0, 0.01, 0.01)
TWO_SENSOR_R = 250.0


def lqr_integral_poles(Q=PART4_Q, R=1.0, rig=RIG) -> np.ndarray:
    """eig(A_a - B_a K) of LQR on the Part III model augmented with the integrals
    gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c."""
    import control

    A, B, C = part3_model(rig)
    A_a = np.block([[A, np.zeros((3, 2))], [C, np.zeros((2, 2))]])
    B_a = np.vstack([B, np.zeros((2, 2))])
    K, _, _ = control.lqr(A_a, B_a, np.diag(Q), R * np.eye(2))
    return np.linalg.eigvals(A_a - B_a @ K)


def as_pairs(poles) -> list[float]:
    """[re0, im0, re1, im1, ...]: the observer's pole parameters' format."""
    return [float(v) for p in poles for v in (complex(p).real, complex(p).imag)]


def config_noise_std(name: str = "part4_observer") -> list[float]:
    """The simulator's noise_std in a Part IV config (its /** section: the simulator and
    the estimator read the same value; the tests run at the configs' noise level)."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "config" / f"{name}.yaml"
    return [float(v) for v in node_params(read_params_file(path), "sim")["noise_std"]]


def assert_same_poles(achieved, expected, rtol: float = 1e-6) -> None:
    """The two pole sets are the same: equal in number and, both sorted by real part then
    imaginary part (real parts rounded to rtol of the largest modulus, so that a
    conjugate pair's rounding does not reorder it), allclose to rtol of that modulus.
    Independent of heli_estimator.design.match_poles, which the designs check with."""
    a = np.asarray(list(achieved), dtype=complex)
    b = np.asarray(list(expected), dtype=complex)
    assert a.shape == b.shape, f"{a.size} poles, expected {b.size}: {a} vs {b}"
    scale = max(float(np.max(np.abs(b))), 1e-300)

    def ordered(p):
        key = np.round(p.real / (rtol * scale)) * rtol * scale
        return p[np.lexsort((p.imag, key))]

    a, b = ordered(a), ordered(b)
    assert np.allclose(a, b, rtol=0.0, atol=rtol * scale), f"poles {a} differ from {b}"


def quantization_std(counts_per_rev: int) -> float:
    """std of the uniform quantization error of an encoder, q / sqrt(12)."""
    return 2 * math.pi / counts_per_rev / math.sqrt(12)
