"""`make bench`: the numbers a user can rerun. Prints a table and writes
bench/results.json (with the machine it ran on).

Plant loop (this module): lockstep samples per wall second for simulator + a
separate-process echo controller; realtime at 500 Hz: achieved rate and period
jitter. Each package may add its own figures with a `bench.run() -> dict` module
(heli_bench.control, heli_bench.estimator, heli_bench.recorder, heli_bench.bridge,
heli_bench.offline, ...). A progress bar on stderr counts the sections. Last, each
goal (heli_bench.goals) with its figure: met, or missed by how much (also in the JSON,
"goals"). Figures are measured, never asserted: a noisy 2-core machine gives ratios,
not laws.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import re
import sys
import time
from pathlib import Path

#: Modules with `run() -> dict` whose figures join the table, in order.
PACKAGE_BENCHES = ("heli_bench.control", "heli_bench.estimator", "heli_bench.recorder",
                   "heli_bench.bridge", "heli_bench.loop", "heli_bench.scope",
                   "heli_bench.joystick", "heli_bench.flood", "heli_bench.offline")


def _percentile(values, q):
    if not values:
        return float("nan")
    values = sorted(values)
    k = min(len(values) - 1, max(0, int(round(q / 100.0 * (len(values) - 1)))))
    return values[k]


def bench_lockstep(seconds: float = 8.0) -> dict:
    """Simulator (lockstep) + echo controller, two processes: samples per wall second."""
    from heli_bringup import processes as procs

    echo = procs.start_node("heli_bench", "echo")
    sim = procs.start_node("heli_plant", "sim", params={"mode": "lockstep"})
    try:
        deadline = time.monotonic() + seconds + 30
        while time.monotonic() < deadline and sim.poll() is None:
            if any("lockstep at" in line for line in sim.lines):
                break
            time.sleep(0.05)
        time.sleep(seconds)
    finally:
        procs.stop([sim, echo])
    m = re.search(r"lockstep: (\d+) samples, ([\d.]+) s simulated in ([\d.]+) s wall",
                  sim.output())
    if not m:
        raise RuntimeError("lockstep bench: no summary from the simulator:\n" + sim.output())
    samples, simulated, wall = int(m.group(1)), float(m.group(2)), float(m.group(3))
    return {"lockstep_samples_per_s": samples / wall,
            "lockstep_realtime_factor": simulated / wall}


def bench_realtime(rate_hz: float = 500.0, seconds: float = 10.0) -> dict:
    """Simulator (realtime timer) + echo controller. This process counts the
    measurements that arrive (achieved rate); the simulator reports how late each
    publishing tick came after the one before, against the sample period (period jitter)."""
    from heli_bringup import processes as procs
    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_msgs.msg import Measurement

    ros = PrivateContext()
    seqs: list[int] = []
    try:
        node = ros.node("bench_realtime")
        node.create_subscription(Measurement, interfaces.MEASUREMENT, lambda m: seqs.append(m.seq),
                                 interfaces.RECORD_QOS)
        ex = ros.executor
        echo = procs.start_node("heli_bench", "echo")
        sim = procs.start_node("heli_plant", "sim", params={"rate_hz": rate_hz})
        try:
            # Warm-up: the first second holds discovery and start-up.
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end and len(seqs) < rate_hz:
                ex.spin_once(timeout_sec=0.05)
            first = len(seqs)
            t0 = time.monotonic()
            while time.monotonic() < t0 + seconds:
                ex.spin_once(timeout_sec=0.05)
            received, wall = len(seqs) - first, time.monotonic() - t0
        finally:
            procs.stop([sim, echo])
    finally:
        ros.close()
    m = re.search(r"sample period jitter p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms",
                  sim.output())
    if not m or received < 2:
        raise RuntimeError("realtime bench: no figures from the simulator:\n" + sim.output())
    tag = f"realtime_{rate_hz:g}hz"
    achieved = received / wall
    return {f"{tag}_achieved_hz": achieved,
            f"{tag}_rate_error_pct": 100.0 * (achieved - rate_hz) / rate_hz,
            f"{tag}_lost_or_late_samples": (seqs[-1] - seqs[first]) + 1 - received,
            f"{tag}_period_jitter_p50_ms": float(m.group(1)),
            f"{tag}_period_jitter_p99_ms": float(m.group(2)),
            f"{tag}_period_jitter_max_ms": float(m.group(3))}


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="heli bench", description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="bench/results.json")
    parser.add_argument("--only", nargs="*",
                        help="section names to run (plant, heli_bench.control, ...)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    sections: dict[str, dict] = {}
    runners = [("plant", lambda: {**bench_lockstep(), **bench_realtime()})]
    for module in PACKAGE_BENCHES:
        runners.append((module, module))
    runners = [(name, runner) for name, runner in runners
               if not args.only or name in args.only]
    from heli_analysis.progress import Progress

    with Progress("make bench", unit="section", total=len(runners)) as bar:
        for name, runner in runners:
            bar.describe(f"make bench: {name}")
            if isinstance(runner, str):
                try:
                    mod = importlib.import_module(runner)
                except ModuleNotFoundError as err:
                    if err.name == runner:
                        bar.step()
                        continue
                    raise
                runner = mod.run
            print(f"bench: {name} ...", file=sys.stderr, flush=True)
            t0 = time.monotonic()
            try:
                sections[name] = runner()
            except Exception as err:  # one failing section must not hide the others
                sections[name] = {"error": f"{type(err).__name__}: {err}"}
            sections[name]["bench_seconds"] = time.monotonic() - t0
            bar.step()

    from heli_bench.goals import judge

    verdicts = judge(sections)
    results = {"machine": machine(), "results": sections,
               "goals": [v.as_dict() for v in verdicts]}
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    width = max((len(k) for s in sections.values() for k in s), default=10)
    print(f"machine: {results['machine']['cpu']}, {results['machine']['cores']} cores, "
          f"Python {results['machine']['python']}")
    for name, figures in sections.items():
        print(f"\n[{name}]")
        for key, value in figures.items():
            print(f"  {key:<{width}}  {_fmt(value)}")
    print("\n[goals]")
    for verdict in verdicts:
        print(f"  {verdict}")
    print(f"\nwritten to {out}")
    return 1 if any("error" in s for s in sections.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
