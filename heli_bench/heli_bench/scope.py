"""Scope benchmark: the scope window offscreen at heli scope's default CPU budget, its
30 s window full from the first frame, while a realtime simulator publishes at 500 Hz
answered by `echo`. Figures: the
measurements/s the scope received (it reads best effort: a sample it is too slow for is
not drawn), frames/s, each frame's CPU and wall time (p50, p95), and how far the
picture's newest sample lags the wall clock (p95).

`run() -> dict` (flat, named numbers; `make bench` aggregates them)."""

from __future__ import annotations

import os
import time

import numpy as np

WINDOW_S = 30.0
SECONDS = 6.0


def fill_window(store, seconds: float = WINDOW_S, rate_hz: float = 500.0) -> None:
    """Sines in every buffer of a ScopeStore, stamped over the last `seconds` of wall
    time (references at a fifth of the rate): a full window for the first frame."""
    n = int(seconds * rate_hz) - 100
    t0 = time.time() - seconds
    t = t0 + np.arange(n) / rate_hz
    for source, buf in store.buffers.items():
        y = np.sin(np.outer(t - t0, 1.0 + np.arange(len(buf.fields))))
        step = 5 if source == "reference" else 1
        for i in range(0, n, step):
            store.add(source, t[i], y[i])


def run(seconds: float = SECONDS) -> dict:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from heli_bringup import processes
    from heli_plant.model import load_rig
    from heli_scope import window as sw
    from heli_scope.feed import ScopeFeed, ScopeStore
    from heli_scope.layouts import layout
    from heli_scope.scope import DEFAULT_CPU_BUDGET

    sw.configure_pyqtgraph()
    app = sw.application()
    store = ScopeStore()
    fill_window(store)
    prefilled = store.buffers["measurement"].received
    procs = [processes.start_node("heli_bench", "echo", params={"gain_pitch": 2.0}),
             processes.start_node("heli_plant", "sim", params={"mode": "realtime"})]
    feed = ScopeFeed(store)
    win = sw.ScopeWindow(store, feed, layout("lab"), window=WINDOW_S,
                         v_max=load_rig().params.v_max,
                         cpu_budget=DEFAULT_CPU_BUDGET / 100.0)
    try:
        win.resize(1400, 900)
        feed.start()
        win.start()
        win.show()
        deadline = time.monotonic() + 60.0
        while store.buffers["measurement"].received < prefilled + 500:
            if time.monotonic() > deadline:
                raise RuntimeError("the scope received no measurements within 60 s")
            app.processEvents()
            time.sleep(0.005)
        received0, frames0, t0 = (store.buffers["measurement"].received, win.stats.frames,
                                  time.monotonic())
        lags = []
        while time.monotonic() < t0 + seconds:
            app.processEvents()
            time.sleep(0.002)
            lags.append(time.time() - store.now())
        elapsed = time.monotonic() - t0
        n = win.stats.frames - frames0
        wall = np.array(list(win.stats.durations)[-n:]) if n else np.array([np.nan])
        cpu = np.array(list(win.stats.cpu)[-n:]) if n else np.array([np.nan])
        return {
            "scope_received_per_s": (store.buffers["measurement"].received - received0)
            / elapsed,
            "scope_fps": n / elapsed,
            "scope_frame_cpu_p50_ms": 1e3 * float(np.median(cpu)),
            "scope_frame_cpu_p95_ms": 1e3 * float(np.percentile(cpu, 95)),
            "scope_frame_wall_p50_ms": 1e3 * float(np.median(wall)),
            "scope_frame_wall_p95_ms": 1e3 * float(np.percentile(wall, 95)),
            "scope_lag_p95_ms": 1e3 * float(np.percentile(lags, 95)),
        }
    finally:
        win.timer.stop()
        win.close()
        feed.close()
        processes.stop(procs)
        app.processEvents()


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
