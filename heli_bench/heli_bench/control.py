"""Benchmark of the controller (for `make bench`): the per-sample callback time (p50,
p99, in microseconds) of each mode and the gain-recompute time after a parameter change
(ms). Goals: callback p99 < 100 us, recompute < 20 ms.

Wall-clock percentiles include the scheduler: on a loaded machine (the 1-min load
average is reported beside them) a preempted callback lands in the p99. The callback's
own CPU time (thread clock, `_cpu_p99_us`) is what the code costs, whatever the load.

The callback is timed as the executor would run it: the Controller node's measurement
callback called with a fresh Measurement each sample (reference lookup, law, integrators,
anti-windup, filling and publishing the Voltages), on a node in its own Context. The
recompute is `set_parameters([Q])` on the node: validation, design (python-control
LQR), the swap and the status publication.
"""

from __future__ import annotations

import gc
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

SAMPLES = 20000
WARMUP = 2000
RECOMPUTES = 50


def _percentiles(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1000.0
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _callback_times(node, samples: int) -> list[int]:
    from heli_common import interfaces
    from heli_msgs.msg import Measurement

    callback = node._on_sample  # the measurement's callback (state_source measurement)
    msgs = []
    for k in range(samples + WARMUP):
        m = Measurement()
        m.seq = k
        m.header.stamp = interfaces.stamp_from_nanoseconds(k * 2_000_000)
        # A gentle, changing state so that every branch of the law runs.
        m.pitch = 0.1 * math.sin(k * 1e-3)
        m.pitch_rate = 0.1 * math.cos(k * 1e-3)
        m.elevation = -0.2 + 0.05 * math.sin(k * 3e-4)
        m.elevation_rate = 0.05 * math.cos(k * 3e-4)
        m.travel_rate = 0.1
        msgs.append(m)
    # Preallocated: growing lists would page-fault inside the timed region.
    wall, cpu = [0] * len(msgs), [0] * len(msgs)
    clock, thread_clock = time.perf_counter_ns, time.thread_time_ns
    gc.disable()
    try:
        for i, m in enumerate(msgs):
            c0 = thread_clock()
            t0 = clock()
            callback(m)
            t1 = clock()
            cpu[i] = thread_clock() - c0
            wall[i] = t1 - t0
    finally:
        gc.enable()
    return wall[WARMUP:], cpu[WARMUP:]


def run() -> dict:
    """Named numbers: controller_<mode>_callback_p50_us / _p99_us / _cpu_p99_us for each
    mode, controller_callback_p99_us and _cpu_p99_us (the worst mode),
    controller_recompute_p50_ms / _max_ms, and the machine's 1-min load average while
    measuring (the numbers' context).

    Measured in a child process with the environment the controller executable gives
    itself (OPENBLAS_NUM_THREADS=1, heli_common.entry), whatever this process loaded."""
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    proc = subprocess.run([sys.executable, "-m", "heli_bench.control"], env=env,
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"heli_bench.control failed ({proc.returncode}): "
                           f"{proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout)


def measure() -> dict:
    """The measurement itself, in this process (see run())."""
    from rclpy.parameter import Parameter

    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_control.controller_node import Controller
    from heli_control.design import LAB_Q, MODES
    from heli_msgs.msg import Reference

    results: dict[str, float] = {}
    ros = PrivateContext()
    context = ros.context
    try:
        worst = worst_cpu = 0.0
        for mode in MODES:
            node = Controller(context=context, parameter_overrides=[Parameter("mode", value=mode)])
            try:
                # A reference schedule like the scripted reference node's (100 Hz, ahead).
                for j in range((SAMPLES + WARMUP) // 5 + 1):
                    r = Reference()
                    r.header.stamp = interfaces.stamp_from_nanoseconds(j * 10_000_000)
                    r.pitch = 0.05 if (j // 100) % 2 else 0.0
                    r.elevation_rate = 0.1 if (j // 300) % 2 else 0.0
                    node._on_reference(r)
                wall, cpu = _callback_times(node, SAMPLES)
            finally:
                node.destroy_node()
            p50, p99 = _percentiles(wall)
            c50, c99 = _percentiles(cpu)
            results[f"controller_{mode}_callback_p50_us"] = round(p50, 2)
            results[f"controller_{mode}_callback_p99_us"] = round(p99, 2)
            results[f"controller_{mode}_callback_cpu_p99_us"] = round(c99, 2)
            worst = max(worst, p99)
            worst_cpu = max(worst_cpu, c99)
        results["controller_callback_p99_us"] = round(worst, 2)
        results["controller_callback_cpu_p99_us"] = round(worst_cpu, 2)

        node = Controller(context=context, parameter_overrides=[
            Parameter("mode", value="lqr_integral")])
        try:
            base = list(LAB_Q["lqr_integral"])
            times = []
            for i in range(RECOMPUTES):
                q = base.copy()
                q[3] = base[3] * (1.0 + 0.01 * (i + 1))  # a new value each time
                t0 = time.perf_counter_ns()
                [result] = node.set_parameters([Parameter("Q", value=q)])
                times.append(time.perf_counter_ns() - t0)
                if not result.successful:
                    raise RuntimeError(f"benchmark Q={q} refused: {result.reason}")
            ms = np.asarray(times, dtype=float) / 1e6
            results["controller_recompute_p50_ms"] = round(float(np.percentile(ms, 50)), 3)
            results["controller_recompute_max_ms"] = round(float(ms.max()), 3)
        finally:
            node.destroy_node()
    finally:
        ros.close()
    results["controller_bench_load_avg_1min"] = round(os.getloadavg()[0], 2)
    return results


if __name__ == "__main__":
    print(json.dumps(measure(), indent=2))
