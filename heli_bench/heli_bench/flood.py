"""Flood benchmark: a realtime simulator at 500 Hz sent voltages at 10 times its rate
from this process. Figures: the commands/s actually sent, and how fresh the command it
applies is: per sample, how many commands went out between the one applied and the
sample's time (p50, p99, max; 0.2 ms each), and the samples the simulator's watchdog
held at 0 V meanwhile.

The flood's numbering, shared with test/test_faults.py: command i is v_s = 1 V +
(i mod 3000) mV, v_d = ((i div 3000) mod 8) mV, far from the 5 V limit of each motor;
its code i mod CODES (4.8 s of the flood) is read back from the v_f + v_b and v_f - v_b
of the measurement the simulator applied it to.

`run() -> dict` (flat, named numbers; `make bench` aggregates them)."""

from __future__ import annotations

import time
from collections.abc import Callable

RATE_HZ = 500.0
FLOOD_RATE = 10 * 500  # commands per second
#: The simulator's command_timeout here, s: the flood answers the newest sample it has
#: seen, which lags on a loaded machine; an answer older than command_timeout is
#: rightly dropped as stale (heli_plant.safety.FreshCommands).
COMMAND_TIMEOUT = 2.0
CODES = 3000 * 8
SECONDS = 20.0


def command(i: int) -> tuple[float, float]:
    """(v_s, v_d) of command i."""
    return 1.0 + (i % 3000) * 1e-3, ((i // 3000) % 8) * 1e-3


def code_of(v_f: float, v_b: float) -> int:
    """The code (i mod CODES) of the command a measurement's applied voltages carry;
    ValueError if they carry none."""
    low, high = round((v_f + v_b - 1.0) * 1e3), round((v_f - v_b) * 1e3)
    if not (0 <= low < 3000 and 0 <= high < 8 and abs(v_f + v_b - 1.0 - low * 1e-3) < 1e-9):
        raise ValueError(f"v_f={v_f!r}, v_b={v_b!r} carry no flood command")
    return high * 3000 + low


def applied(taken: list[tuple[int, int]], sent: list[int]) -> list[tuple[int, int, int]]:
    """(sample stamp, command number, commands behind) per (stamp ns, code) of taken, in
    order: the code unwrapped to the command sent nearest the sample's time (sent[i]:
    the time command i went out, ns), and how many newer ones had gone out by then."""
    out = []
    j = 0
    for stamp, code in taken:
        while j + 1 < len(sent) and sent[j + 1] <= stamp:
            j += 1  # j: the newest command sent before the sample's time
        i = j + (code - j + CODES // 2) % CODES - CODES // 2
        out.append((stamp, i, j - i))
    return out


def flood(publisher, msg, seconds: float, spin: Callable[[], None],
          newest: Callable[[], object],
          each_second: Callable[[float], None] | None = None) -> list[int]:
    """Publish command after command at FLOOD_RATE for `seconds`, each when it is due
    (no bursts saved up), calling spin() between; returns each one's send time (ns, the
    samples' clock). Each answers newest(), the newest measurement seen (its seq and
    run id), as a controller would: the plant takes no other."""
    sent: list[int] = []
    t0 = time.monotonic()
    next_second = t0
    while (now := time.monotonic()) - t0 < seconds:
        due = int((now - t0) * FLOOD_RATE)
        while len(sent) < due:
            m = newest()
            msg.seq, msg.run_id = m.seq, m.run_id
            msg.v_s, msg.v_d = command(len(sent))
            publisher.publish(msg)
            sent.append(time.time_ns())
        if each_second is not None and now >= next_second:
            each_second(now - t0)
            next_second += 1.0
        spin()
    return sent


def _percentile(values: list[int], q: float) -> int:
    values = sorted(values)
    return values[int(q / 100.0 * (len(values) - 1))]


def run(seconds: float = SECONDS) -> dict:
    from heli_bringup import processes
    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_msgs.msg import Measurement, Voltages

    ros = PrivateContext()
    measurements: list = []
    try:
        node = ros.node("bench_flood")
        node.create_subscription(Measurement, interfaces.MEASUREMENT, measurements.append,
                                 interfaces.RECORD_QOS)
        pub = node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
        ex = ros.executor
        sim = processes.start_node("heli_plant", "sim", params={
            "mode": "realtime", "rate_hz": RATE_HZ, "command_timeout": COMMAND_TIMEOUT,
            "initial_state": [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]})
        try:
            deadline = time.monotonic() + 30.0
            while len(measurements) < 10 or pub.get_subscription_count() < 1:
                if time.monotonic() > deadline or sim.poll() is not None:
                    raise RuntimeError(f"the simulator did not start:\n{sim.output()}")
                ex.spin_once(timeout_sec=0.05)
            del measurements[:-1]  # the newest stays: the first command answers it
            t0 = time.monotonic()
            sent = flood(pub, Voltages(controller=node.get_fully_qualified_name()), seconds,
                         lambda: ex.spin_once(timeout_sec=0.0001), lambda: measurements[-1])
            wall = time.monotonic() - t0
        finally:
            processes.stop([sim])
    finally:
        ros.close()
    powered = [m for m in measurements if m.v_f != 0.0 or m.v_b != 0.0]
    start = measurements.index(powered[0]) if powered else len(measurements)
    taken = [(interfaces.stamp_to_nanoseconds(m.header.stamp), code_of(m.v_f, m.v_b))
             for m in measurements[start:] if m.v_f != 0.0 or m.v_b != 0.0]
    behind = [b for _, _, b in applied(taken, sent)] or [0]
    return {"flood_commands_per_s": len(sent) / wall,
            "flood_applied_behind_p50": _percentile(behind, 50),
            "flood_applied_behind_p99": _percentile(behind, 99),
            "flood_applied_behind_max": max(behind),
            "flood_applied_behind_p99_ms": _percentile(behind, 99) * 1e3 / FLOOD_RATE,
            "flood_watchdog_samples": len(measurements) - start - len(taken)}


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
