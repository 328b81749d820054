"""`heli sim`: a lockstep scenario flown offline in one Python loop, no middleware.

-p sets a node's parameter over the scenario file. --record writes the bag `heli up
<scenario> --lockstep --record DIR` writes, message for message. Prints the run's step
metrics. A scenario flown by a person or on the real rig is refused by name, exit 2; a
node's refusal of its configuration exits 1 with the node's own message.
"""

from __future__ import annotations

import sys
from pathlib import Path

from heli_common.scenario import ScenarioError, load_scenario, run_overrides
from heli_offline.graph import NotOffline, OfflineError


def add_arguments(parser) -> None:
    parser.add_argument("scenario", help="scenario name (e.g. part4_observer) or file")
    parser.add_argument("--duration", type=float,
                        help="seconds of sim time; default: the scenario's")
    parser.add_argument("--record", metavar="DIR", help="write the run's bag into DIR")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NODE.PARAM:=VALUE",
                        help="set a node's parameter over the scenario file, typed as in a "
                        "params file (repeatable), e.g. -p controller.Q:=[90,25,90,50,40]")
    parser.add_argument("--json", action="store_true",
                        help="print the run's metrics as one JSON object")


def run(args) -> int:
    import json

    from heli_analysis.progress import Progress
    from heli_offline import bag, engine, graph, outcome
    from heli_record.recording import RecordError

    try:
        scenario = load_scenario(args.scenario)
        g = graph.build(scenario, args.duration, run_overrides(scenario, args.params))
    except (ScenarioError, NotOffline) as err:
        print(f"heli sim: {err}", file=sys.stderr)
        return 2
    except OfflineError as err:
        print(f"heli sim: {err}", file=sys.stderr)
        return 1
    if args.record and Path(args.record).exists() and not args.overwrite:
        print(f"heli sim: --record {args.record} exists; choose another directory or pass "
              "--overwrite", file=sys.stderr)
        return 2
    with Progress(f"heli sim {scenario.path.stem}", unit="sample",
                  total=g.plant.last_seq + 1) as bar:
        flight = engine.fly(g, progress=bar.to)
    if args.record:
        try:
            counts = bag.write(flight, Path(args.record), args.storage, args.overwrite)
        except RecordError as err:
            print(f"heli sim: {err}", file=sys.stderr)
            return 2
    metrics = outcome.metrics_of(flight)
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        print(outcome.text(metrics))
        print(f"heli sim: {scenario.path.stem}: {flight.samples} samples, {flight.sim_s:.3f} s "
              f"simulated in {flight.wall_s:.3f} s wall "
              f"({flight.sim_s / flight.wall_s if flight.wall_s else 0:.1f}x real time)"
              + (f"; bag {args.record} ({sum(counts.values())} messages)"
                 if args.record else ""))
    return 0
