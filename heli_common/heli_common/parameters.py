"""Declaring and checking heli's ROS parameters: descriptors with ranges, matrix convention.

A gain-driving array is the diagonal, or the full matrix row-major. Checks raise
ParameterError with the name, the value and what would be right; nodes turn that into a
refused SetParametersResult. rcl_interfaces is imported only by descriptor, refused and
accepted, so the ROS-free tooling (heli design, heli analyze) validates with the nodes'
code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from typing import Any

import numpy as np


class ParameterError(ValueError):
    """A parameter value that is refused; the message names parameter and problem."""


def descriptor(description: str, lo: float | None = None, hi: float | None = None, *,
               integer: bool = False, read_only: bool = False,
               constraints: str = ""):
    """A ParameterDescriptor with a description and, if given, an inclusive range."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if lo is not None and hi is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def finite_array(name: str, values: Any) -> np.ndarray:
    """values as a 1-D float array, every entry finite."""
    try:
        a = np.asarray(list(values), dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={values!r} must be an array of numbers") from None
    if a.ndim != 1:
        raise ParameterError(f"{name} must be a flat array of numbers")
    bad = [v for v in a.tolist() if not math.isfinite(v)]
    if bad:
        raise ParameterError(f"{name}={a.tolist()} holds {bad[0]}; every entry must be finite")
    return a


def square_matrix(name: str, values: Any, n: int) -> np.ndarray:
    """Return an n x n matrix: n entries are the diagonal, n*n the full matrix row-major."""
    a = finite_array(name, values)
    if a.size == n:
        return np.diag(a)
    if a.size == n * n:
        return a.reshape(n, n)
    raise ParameterError(
        f"{name} has {a.size} entries; needs {n} (the diagonal) or {n * n} "
        f"(the {n}x{n} matrix, row-major)")


def positive_semidefinite(name: str, M: np.ndarray, strict: bool = False) -> np.ndarray:
    """M symmetric and >= 0 (or > 0 with strict); the message gives the eigenvalue."""
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
        i, j = np.unravel_index(np.argmax(np.abs(M - M.T)), M.shape)
        raise ParameterError(
            f"{name} must be symmetric: entry ({i},{j})={M[i, j]:g} but ({j},{i})={M[j, i]:g}")
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    lowest = float(eig.min())
    scale = max(1.0, float(np.abs(eig).max()))
    if strict and lowest <= 1e-12 * scale:
        raise ParameterError(
            f"{name} must be positive definite; its smallest eigenvalue is {lowest:g}")
    if not strict and lowest < -1e-12 * scale:
        raise ParameterError(
            f"{name} must be positive semi-definite; its smallest eigenvalue is {lowest:g}")
    return 0.5 * (M + M.T)


def positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} must be a number > 0") from None
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{name}={value!r} must be a finite number > 0")
    return v


def finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} must be a finite number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name}={value!r} must be a finite number")
    return v


def one_of(name: str, value: Any, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ParameterError(f"{name}={value!r} must be one of {list(choices)}")
    return value


#: The descriptor constraint of a parameter fixed for the run (see refuse_fixed).
FIXED_FOR_THE_RUN = "fixed for the run: set it at start (params file, scenario, or -p)"


def fixed(description: str, lo: float | None = None, hi: float | None = None, *,
          integer: bool = False):
    """Return the descriptor of a safety parameter fixed for the run.

    read_only stays off so that a set reaches the on-set callback, whose refuse_fixed names
    the value and what to do (rclpy's own read-only refusal names neither)."""
    return descriptor(description, lo, hi, integer=integer, constraints=FIXED_FOR_THE_RUN)


def refuse_fixed(params: Sequence[Any], names: Collection[str],
                 in_force: Callable[[str], Any]) -> None:
    """Raise ParameterError for the first of names whose value in params is not the one in force.

    A safety limit is never loosened, or tightened, while the loop runs; a client that sends
    every parameter back unchanged changes none."""
    for p in params:
        if p.name in names and p.value != in_force(p.name):
            raise ParameterError(
                f"{p.name}={p.value!r} refused: {p.name} is a safety parameter, fixed for "
                f"the run ({in_force(p.name)!r} in force); set it at start, in the "
                f"scenario or params file or with -p {p.name}:={p.value!r}")


def refused(reason: str):
    """A SetParametersResult that refuses, with the reason."""
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=False, reason=reason)


def accepted():
    """A SetParametersResult that accepts."""
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=True)
