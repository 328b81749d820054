"""The offline engine beside the node graph, in the same run: one full run of
part4_observer (25 s simulated) in `heli sim`'s engine on one core, against the same
scenario's lockstep graph in 4 processes and composed in one (heli_bench.loop), as
realtime factors and their ratios; a sweep of 1,000 designs of part3_lqr_integral
(25 s each) on the CPUs this process may use: wall time, designs per second; and beside
it `heli check` of that part on one design (in-process) and a class of 30 designs on 8
rigs each (`heli check --designs --rigs 8`, a generated folder): wall times.

Figures are measured, never asserted. The engine's wall time is its loop's
(heli_offline.engine.Flight.wall_s); its CPU time beside it shows what the machine's
load took from it.
"""

from __future__ import annotations

import os
import time

from heli_bench import loop

SCENARIO = loop.SCENARIO  # part4_observer
SWEEP_SCENARIO = "part3_lqr_integral"
#: 10 x 10 x 10 designs around the lab's (the lab's own is design 0, added by the sweep).
SWEEP_VARY = ("Q[0]=30:300:10:log", "Q[3]=3:100:10:log", "anti_windup_time=0.01:0.5:10:log")


def offline_run() -> dict:
    """One full run of part4_observer in the offline engine, pinned to one core."""
    from heli_common.scenario import load_scenario
    from heli_offline import engine, graph

    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        g = graph.build(load_scenario(SCENARIO))
        c0 = time.process_time()
        flight = engine.fly(g)
        cpu = time.process_time() - c0
    finally:
        os.sched_setaffinity(0, cpus)
    return {"offline_part4_samples": flight.samples,
            "offline_part4_realtime_factor": flight.sim_s / flight.wall_s,
            "offline_part4_cpu_realtime_factor": flight.sim_s / cpu,
            "offline_part4_us_per_sample": 1e6 * flight.wall_s / flight.samples}


def sweep_1000() -> dict:
    """1,000 designs (and the lab's) of part3_lqr_integral, 25 s each, local processes."""
    from heli_common.scenario import load_scenario
    from heli_offline import designs, sweep

    scenario = load_scenario(SWEEP_SCENARIO)
    axes = [designs.axis(scenario, spec) for spec in SWEEP_VARY]
    points = designs.grid(axes)
    jobs = len(os.sched_getaffinity(0))
    before, t0 = os.times(), time.monotonic()
    rows = sweep.sweep(scenario, axes, points, jobs=jobs)
    wall, after = time.monotonic() - t0, os.times()
    # this process and its workers (reaped when the pool closed)
    cpu = sum(after[i] - before[i] for i in range(4))
    return {"sweep_designs": len(rows), "sweep_jobs": jobs, "sweep_wall_s": wall,
            "sweep_cpu_s": cpu, "sweep_designs_per_s": len(rows) / wall,
            "sweep_refused": sum(r["status"] != "ok" for r in rows),
            "sweep_batched": sum(r.get("engine") == "batch" for r in rows)}


CHECK_SPEC = "part3_lqr_integral"


def check_one(spec: str = CHECK_SPEC) -> dict:
    """`heli check SPEC` on the lab's design, in this process: the verb's wall time."""
    import contextlib
    import io

    from heli_bringup.cli import main

    t0 = time.monotonic()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["check", spec, "--json"])
    wall = time.monotonic() - t0
    if rc not in (0, 1):
        raise RuntimeError(f"heli check {spec} exited {rc}")
    return {"check_one_wall_s": wall}


def check_class(designs: int = 30, rigs: int = 8, spec: str = CHECK_SPEC) -> dict:
    """`heli check SPEC --designs DIR --rigs N` of a generated class: `designs` params files
    (the lab's Q with the elevation weight scaled 0.5-2x), on the CPUs this process may
    use."""
    import tempfile
    from pathlib import Path

    from heli_grade import classroom, family
    from heli_grade.spec import load_spec

    s = load_spec(spec)
    jobs = len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory(prefix="heli-bench-class-") as tmp:
        for i in range(designs):
            q0 = 90.0 * 2.0 ** (2.0 * i / max(1, designs - 1) - 1.0)
            (Path(tmp) / f"student{i:02d}.yaml").write_text(
                "controller:\n  ros__parameters:\n    mode: lqr_integral\n"
                f"    Q: [{q0!r}, 25.0, 90.0, 50.0, 40.0]\n    R: [1.0, 1.0]\n"
                "    anti_windup: back_calculation\n    anti_windup_time: 2.0\n")
        t0 = time.monotonic()
        _, rows = classroom.grade_class(s, Path(tmp), jobs=jobs, rigs=rigs,
                                        spread=family.DEFAULT_SPREAD)
        wall = time.monotonic() - t0
    broken = [r for r in rows if r["status"] not in ("pass", "fail")]
    if broken:
        raise RuntimeError(f"heli check --designs: {len(broken)} design(s) not flown: "
                           f"{broken[0]['reason']}")
    return {"check_class_designs": designs, "check_class_rigs": rigs,
            "check_class_jobs": jobs, "check_class_wall_s": wall,
            "check_class_flights_per_s": designs * rigs / wall,
            "check_class_passing": sum(r["status"] == "pass" for r in rows)}


def run() -> dict:
    out = {}
    out.update(loop.lockstep_graph())
    out.update(loop.composed_lockstep())
    out.update(offline_run())
    fast = out["offline_part4_realtime_factor"]
    for tag in ("lockstep_part4", "composed_lockstep_part4"):
        graph = out.get(f"{tag}_realtime_factor")
        if graph:
            out[f"offline_over_{tag}_ratio"] = fast / graph
    out.update(sweep_1000())
    out.update(check_one())
    out.update(check_class())
    return out
