"""Bridge benchmark: the hardware bridge on the emulated board (the simulated rig behind
encoder counts, in real time at the rig file's rate), answered by a separate-process
`echo`, measured from a third process that counts the measurements arriving.

Figures: achieved sample rate (measurements per wall second), samples lost or late
(gaps in seq), the sample clock against the wall clock (stamp span / wall span: 1.0
when the board's task keeps real time), CPU % of one core of the bridge process.
`run() -> dict` (flat, named numbers) joins `make bench`.
"""

from __future__ import annotations

import time

from heli_bench.loop import cpu_seconds
from heli_bringup import processes

WARMUP_S = 2.0
WINDOW_S = 8.0


def emulated_loop(window_s: float = WINDOW_S) -> dict:
    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_msgs.msg import Measurement

    ros = PrivateContext()
    seen: list[tuple[int, int, float]] = []  # (seq, stamp ns, arrival s)
    try:
        node = ros.node("bench_bridge")
        node.create_subscription(
            Measurement, interfaces.MEASUREMENT, lambda m: seen.append(
                (m.seq, interfaces.stamp_to_nanoseconds(m.header.stamp), time.monotonic())),
            interfaces.RECORD_QOS)
        ex = ros.executor
        echo = processes.start_node("heli_bench", "echo",
                                    params={"gain_pitch": 8.0, "gain_rate": 3.0})
        bridge = processes.start_node("heli_hardware", "bridge", params={"board_type": "emulated"})
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not seen:
                if bridge.poll() is not None:
                    raise RuntimeError(f"bridge exited:\n{bridge.output()}")
                ex.spin_once(timeout_sec=0.05)
            end = time.monotonic() + WARMUP_S
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            first, cpu0, t0 = len(seen), cpu_seconds(bridge.pid), time.monotonic()
            while time.monotonic() < t0 + window_s:
                ex.spin_once(timeout_sec=0.05)
            wall = time.monotonic() - t0
            cpu = 100.0 * (cpu_seconds(bridge.pid) - cpu0) / wall
            window = seen[first:]
        finally:
            processes.stop([bridge, echo])
    finally:
        ros.close()
    if len(window) < 2:
        raise RuntimeError(f"bridge bench: {len(window)} measurements in {wall:.1f} s:\n"
                           f"{bridge.output()}")
    (seq0, stamp0, t_first), (seq1, stamp1, t_last) = window[0], window[-1]
    return {"bridge_emulated_achieved_hz": len(window) / wall,
            "bridge_emulated_lost_or_late_samples": (seq1 - seq0 + 1) - len(window),
            "bridge_emulated_sample_clock_per_wall": (stamp1 - stamp0) * 1e-9 / (t_last - t_first),
            "bridge_emulated_cpu_bridge_pct": cpu}


def run() -> dict:
    return emulated_loop()
