"""Benchmark of the estimator for `make bench`: time per sample of the observer update
(the math alone, and the node's whole measurement callback: message in, estimate
published), p50/p99 in µs, and the time to redesign after a live parameter change;
the Kalman filter's steady-state and time-varying updates and its design.
Goal: p99 under 100 µs per sample.

`run()` returns a flat dict of named numbers; `python -m heli_bench.estimator`
prints them.
"""

from __future__ import annotations

import gc
import math
import time

import numpy as np

#: Samples timed per measurement (after a warm-up of WARMUP).
SAMPLES = 20000
WARMUP = 1000


def _percentiles(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1000.0
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _measurements(samples: int) -> list[tuple[float, ...]]:
    """Seeded noise for the three measured angles, warm-up included."""
    rng = np.random.default_rng(0)
    return [tuple(v) for v in rng.normal(0.0, 0.01, size=(samples + WARMUP, 3))]


def _time_updates(update, ys) -> list[int]:
    """ns per x = update(x, 3.3, 3.3, y) over ys, after WARMUP (gc off meanwhile)."""
    x = np.zeros(6)
    times = []
    clock = time.perf_counter_ns
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for k, y in enumerate(ys):
            t0 = clock()
            x = update(x, 3.3, 3.3, y)
            t1 = clock()
            if k >= WARMUP:
                times.append(t1 - t0)
    finally:
        if gc_was:
            gc.enable()
    return times


def _lab_controller_poles() -> list[complex]:
    """A stand-in for the controller's closed-loop poles: r0 of the Part IV controller
    is ~2.9 rad/s; the update's cost does not depend on where the poles are."""
    return [complex(-2.88, 0.0), complex(-0.87, 0.63), complex(-0.87, -0.63),
            complex(-0.72, 0.31), complex(-0.72, -0.31)]


def bench_update(samples: int = SAMPLES) -> dict[str, float]:
    """The discrete observer's update alone (predict and correct, numpy)."""
    from heli_estimator.design import design_observer
    from heli_estimator.observer import discretize
    from heli_plant.model import load_rig, part4_model

    rig = load_rig()
    A, B = part4_model(rig)
    obs = discretize(design_observer(A, ["pitch", "elevation", "travel"],
                                     controller_poles=_lab_controller_poles()),
                     A, B, rig.params.sample_time, rig.V_s_star)
    p50, p99 = _percentiles(_time_updates(obs.update, _measurements(samples)))
    return {"observer_update_p50_us": p50, "observer_update_p99_us": p99}


def bench_kalman(samples: int = SAMPLES) -> dict[str, float]:
    """The Kalman filter: its steady-state update (the same product as the
    observer's), the time-varying update (covariance recursion, Joseph form), and the
    design (Van Loan, Riccati equation) a live change costs."""
    from heli_estimator.kalman import design_kalman
    from heli_plant.model import load_rig, part4_model

    rig = load_rig()
    A, B = part4_model(rig)
    T = rig.params.sample_time

    def design(**kw):
        return design_kalman(A, B, ["pitch", "elevation", "travel"], T, rig.V_s_star,
                             counts_per_rev=rig.params.counts_per_rev, **kw)

    kf = design(time_varying=True)
    ys = _measurements(samples)
    clock = time.perf_counter_ns
    out: dict[str, float] = {}
    steady = _time_updates(kf.update, ys)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        varying = []
        x, P = kf.start(np.zeros(6), ys[0])
        for y in ys:
            if P is None:  # converged: start again, to time the recursion only
                x, P = kf.start(np.zeros(6), y)
            t0 = clock()
            x, P = kf.update_tv(x, P, 3.3, 3.3, y)
            varying.append(clock() - t0)
    finally:
        if gc_was:
            gc.enable()
    out["kalman_update_p50_us"], out["kalman_update_p99_us"] = _percentiles(steady)
    out["kalman_tv_update_p50_us"], out["kalman_tv_update_p99_us"] = _percentiles(varying)
    redesign = []
    for _ in range(10):
        t0 = clock()
        design()
        redesign.append(clock() - t0)
    out["kalman_design_p50_ms"] = float(np.median(redesign)) / 1e6
    return out


def bench_node(samples: int = SAMPLES) -> dict[str, float]:
    """The node's measurement callback (conversion, update, publish), called directly
    in a Context of its own; and the redesign after a live change of `fr`."""
    from rclpy.parameter import Parameter

    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_estimator.estimator_node import Estimator
    from heli_msgs.msg import Measurement

    with PrivateContext() as ros:
        poles = [v for p in _lab_controller_poles() for v in (p.real, p.imag)]
        node = ros.add(Estimator(context=ros.context, parameter_overrides=[
            Parameter("controller_poles", value=poles)]), spin=False)
        rng = np.random.default_rng(1)
        msgs = []
        for k in range(samples + WARMUP):
            m = Measurement(seq=k, v_f=3.3, v_b=3.3)
            m.header.stamp = interfaces.stamp_from_seconds(k * 0.002)
            m.pitch, m.elevation, m.travel = (float(v) for v in rng.normal(0, 0.01, 3))
            msgs.append(m)
        times = []
        clock = time.perf_counter_ns
        callback = node._on_measurement
        gc_was = gc.isenabled()
        gc.disable()
        try:
            for k, m in enumerate(msgs):
                t0 = clock()
                callback(m)
                t1 = clock()
                if k >= WARMUP:
                    times.append(t1 - t0)
        finally:
            if gc_was:
                gc.enable()
        p50, p99 = _percentiles(times)
        redesign = []
        for fr in (6.0, 8.0) * 10:
            t0 = clock()
            result = node.set_parameters([Parameter("fr", value=fr)])[0]
            redesign.append(clock() - t0)
            assert result.successful, result.reason
        return {"observer_callback_p50_us": p50, "observer_callback_p99_us": p99,
                "observer_redesign_p50_ms": float(np.median(redesign)) / 1e6,
                "observer_redesign_max_ms": float(max(redesign)) / 1e6}


def run() -> dict[str, float]:
    """Flat dict of named numbers (µs per sample, ms per redesign)."""
    out = bench_update()
    out.update(bench_kalman())
    out.update(bench_node())
    return {k: (round(v, 3) if math.isfinite(v) else v) for k, v in out.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:32s} {value}")
