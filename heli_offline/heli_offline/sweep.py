"""`heli sweep`: every design of a grid or random sample of parameters, flown offline.

The scenario's own design first. Prints a table, writes DIR/sweep.csv and .parquet (a row
per design: its parameters and outcome's metrics), DIR/sweep.json and the trade-off figures.
Designs a node refuses are rows too, with the reason. Designs fly in vectorized batches
where their graphs allow, else in the scalar engine; in --jobs local processes or on a Dask
cluster (--cluster ADDRESS): the same rows either way.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from heli_common.scenario import Scenario, ScenarioError, load_scenario
from heli_offline import designs as d
from heli_offline.graph import NotOffline, OfflineError

#: Designs per work item at most: a batch's arrays grow with it (~0.45 MB a design of
#: 25 s), and its per-sample cost is mostly fixed (~2 s of CPU a batch, then ~12 ms a
#: design, part3_lqr_integral): few large chunks, at least one per worker.
CHUNK = 600


def add_arguments(parser) -> None:
    parser.add_argument("scenario", nargs="?", help="scenario name or file")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=VALUES",
                        help="a parameter and its values: V1,V2,... | LO:HI:N | LO:HI:N:log; "
                        "NAME is [node.]parameter[index], e.g. Q[3], omega0, fr, "
                        "anti_windup_time, sim.noise_std[*] (repeat for a grid)")
    parser.add_argument("--random", type=int, metavar="N",
                        help="N designs drawn over the ranges instead of the grid")
    parser.add_argument("--seed", type=int, default=0, help="of --random (default 0)")
    parser.add_argument("--duration", type=float, help="s of sim time; default: the scenario's")
    parser.add_argument("--jobs", type=int, default=0, metavar="N",
                        help="local processes (default: the CPUs this process may use)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run on this Dask distributed scheduler (tcp://host:8786)")
    parser.add_argument("--scalar", action="store_true",
                        help="every design in the scalar engine (the reference), no batches")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="where sweep.csv, .parquet, .json and the figures go "
                        "(default: sweep-<scenario>)")
    parser.add_argument("--pareto", metavar="METRIC,METRIC",
                        help="the two metrics of the Pareto figure (default: the first "
                        "step's settling time and the peak voltage)")
    parser.add_argument("--show", type=int, default=20, metavar="N",
                        help="rows of the printed table (default 20; the lab's always)")
    parser.add_argument("--replot", metavar="DIR", help="only redraw DIR's figures from its CSV")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (the sweep, its rows and the files "
                        "written) in place of the table")


# -- the work ---------------------------------------------------------------------------

def fly_chunk(scenario: Scenario, duration: float | None, items: Sequence[tuple[int, dict]],
              scalar: bool = False) -> list[dict]:
    """Return the rows of designs [(index, changes)] on one BLAS thread.

    A design's Riccati solves are small, and the threads of several workers on a few cores
    only contend."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _fly_chunk(scenario, duration, items, scalar)


def _fly_chunk(scenario: Scenario, duration: float | None, items: Sequence[tuple[int, dict]],
               scalar: bool) -> list[dict]:
    from heli_offline import batch, engine, graph

    rows: dict[int, dict] = {}
    batches: dict[tuple, list[tuple[int, Any]]] = {}
    for i, change in items:
        try:
            g = graph.build(scenario, duration, change)
        except OfflineError as err:
            rows[i] = {"status": "refused", "reason": str(err)}
            continue
        why = "the scalar engine asked for" if scalar else batch.reason_not_batched(g)
        if why is None:
            batches.setdefault(batch.batch_key(g), []).append((i, g, change))
        else:
            rows[i] = _scalar_row(engine.fly(g))
    for members in batches.values():
        for (i, _, change), row in zip(members, batch.fly_batch([g for _, g, _ in members])):
            if row is None:  # its state left the controller's bounds: the node's rules
                rows[i] = _scalar_row(engine.fly(graph.build(scenario, duration, change)))
            else:
                rows[i] = {"status": "ok", "reason": "", "engine": "batch", **row}
    return [{"design": i, **rows[i]} for i, _ in items]


def _scalar_row(flight) -> dict:
    from heli_offline import outcome

    return {"status": "ok", "reason": "", "engine": "scalar", **outcome.metrics_of(flight),
            "wall_s": flight.wall_s}


def chunks(items: Sequence, jobs: int) -> list[list]:
    """Split items into chunks of at most CHUNK, a multiple of jobs in number (or one per item)."""
    jobs = max(1, jobs)
    count = math.ceil(math.ceil(len(items) / CHUNK) / jobs) * jobs
    size = max(1, math.ceil(len(items) / count))
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def run_local(scenario, duration, items, jobs: int, scalar: bool,
              done: Callable[[int], None]) -> list[dict]:
    """Chunks of items in `jobs` processes (1: in this one)."""
    parts = chunks(items, jobs)
    rows: list[dict] = []
    if jobs <= 1 or len(parts) == 1:
        for part in parts:
            rows += fly_chunk(scenario, duration, part, scalar)
            done(len(part))
        return rows
    import concurrent.futures as cf
    import multiprocessing

    with cf.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
        futures = {pool.submit(fly_chunk, scenario, duration, part, scalar): len(part)
                   for part in parts}
        for future in cf.as_completed(futures):
            rows += future.result()
            done(futures[future])
    return rows


def run_cluster(address, scenario, duration, items, scalar: bool,
                done: Callable[[int], None]) -> list[dict]:
    """Run the same chunks on a Dask cluster: `address` of its scheduler, or a Client."""
    def work(workers: int):
        parts = chunks(items, workers)
        return [(fly_chunk, (scenario, duration, part, scalar)) for part in parts]

    rows: list[dict] = []
    for part in on_cluster(address, work, lambda part: done(len(part))):
        rows += part
    return rows


def on_cluster(address, work, done: Callable[[Any], None]) -> list:
    """Return the results of tasks [(function, args)] on a Dask cluster, in their order.

    `work` may be a function of the cluster's thread count; done() is called with each
    result as it arrives."""
    from dask.distributed import Client, as_completed

    client = address if isinstance(address, Client) else Client(address)
    try:
        if callable(work):
            work = work(max(1, sum(client.nthreads().values())))
        futures = [client.submit(fn, *args, pure=False) for fn, args in work]
        order = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(futures)
        for future in as_completed(futures):
            results[order[future.key]] = future.result()
            done(results[order[future.key]])
        return results
    finally:
        if client is not address:
            client.close()


def sweep(scenario: Scenario, axes: Sequence[d.Axis], points: Sequence[tuple], *,
          duration: float | None = None, jobs: int = 1, cluster=None, scalar: bool = False,
          progress: Callable[[int], None] | None = None) -> list[dict]:
    """Return the rows of the lab's design (0) and every other point, sorted by design."""
    lab = tuple(d.lab_values(scenario, axes))
    points = [p for p in points if tuple(p) != lab]
    values = [lab] + list(points)
    items = [(0, {})] + [(i, d.changes(scenario, axes, p)) for i, p in enumerate(points, 1)]
    done = progress or (lambda n: None)
    if cluster is not None:
        rows = run_cluster(cluster, scenario, duration, items, scalar, done)
    else:
        rows = run_local(scenario, duration, items, jobs, scalar, done)
    rows.sort(key=lambda r: r["design"])
    out = []
    for row, v in zip(rows, values):
        head = {"design": row["design"], "lab": row["design"] == 0, "status": row["status"],
                "reason": row.get("reason", ""), "engine": row.get("engine", "")}
        out.append({**head, **{a.name: x for a, x in zip(axes, v)},
                    **{k: x for k, x in row.items() if k not in head}})
    return out


# -- the verb ---------------------------------------------------------------------------

def run(args) -> int:
    from heli_offline import figures

    if args.replot:
        try:
            written = figures.draw(Path(args.replot))
        except (OSError, ValueError, KeyError) as err:
            print(f"heli sweep: --replot {args.replot}: {err}", file=sys.stderr)
            return 2
        print("\n".join(str(p) for p in written))
        return 0
    if not args.scenario or not args.vary:
        print("heli sweep: give a scenario and at least one --vary NAME=VALUES "
              "(or --replot DIR)", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        from heli_offline.graph import build
        build(scenario, args.duration)  # the lab's design must fly: refusals first
        axes = [d.axis(scenario, spec) for spec in args.vary]
        names = [a.name for a in axes]
        if len(set(names)) != len(names):
            raise d.SweepError(f"--vary names a parameter twice: {names}")
        points = (d.sample(axes, args.random, args.seed) if args.random
                  else d.grid(axes))
        pareto = _pareto(args.pareto)
    except (ScenarioError, NotOffline, d.SweepError) as err:
        print(f"heli sweep: {err}", file=sys.stderr)
        return 2
    except OfflineError as err:
        print(f"heli sweep: the scenario's own design: {err}", file=sys.stderr)
        return 1
    out = Path(args.output or f"sweep-{scenario.path.stem}")
    jobs = args.jobs or len(os.sched_getaffinity(0))
    from heli_analysis.progress import Progress

    total = len(points) + 1
    with Progress(f"heli sweep {scenario.path.stem}", unit="design", total=total) as bar:
        rows = sweep(scenario, axes, points, duration=args.duration, jobs=jobs,
                     cluster=args.cluster, scalar=args.scalar, progress=bar.step)
    spec = {"scenario": str(scenario.path), "duration": args.duration or scenario.duration,
            "vary": list(args.vary), "parameters": names, "random": args.random,
            "seed": args.seed, "pareto": pareto or figures.default_pareto(rows)}
    written = figures.save(rows, spec, out)
    refused = [r for r in rows if r["status"] != "ok"]
    wall = sum(r.get("wall_s", 0.0) for r in rows)
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps({**spec, "designs": len(rows), "refused": len(refused),
                     "flight_time_s": wall, "written": written, "rows": rows}))
        return 0
    print(figures.table(rows, names, spec["pareto"], args.show))
    if refused:
        print(f"\n{len(refused)} design(s) refused:")
        for r in refused:
            print(f"  design {r['design']} ({', '.join(f'{n}={r[n]}' for n in names)}): "
                  f"{r['reason']}")
    print(f"\nheli sweep: {len(rows)} designs ({len(refused)} refused), flight time "
          f"{wall:.1f} s over {jobs if not args.cluster else 'the cluster'} "
          f"{'job(s)' if not args.cluster else ''}; wrote {', '.join(str(p) for p in written)}")
    return 0


def _pareto(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    if len(names) != 2:
        raise d.SweepError(f"--pareto {text!r} must name two metrics, e.g. "
                           "elevation_rate_7s_settling_time,peak_voltage")
    return names


def write_json(path: Path, spec: dict) -> None:
    path.write_text(json.dumps(spec, indent=2) + "\n")
