"""`heli demo [-o DIR] [--scenarios NAME...]`: the lab's headline experiments in
lockstep, recorded and analyzed: Part III LQR without and with integral action under
the elevation-rate step (and the two compared), Part IV with the observer.

Each scenario runs as `heli up <scenario> --lockstep --record` does (the same code);
bags, figures, metrics.json and a metrics table (metrics.txt) go to
runs/<timestamp>/, the table is printed with where the figures are. A scenario that
is missing stops the demo before anything runs, naming it.
"""

from __future__ import annotations

import json
import sys
import time
from datetime import datetime
from pathlib import Path

from heli_analysis import analyze as analysis
from heli_bringup.plan import UpError
from heli_bringup.scenario import ScenarioError, load_scenario
from heli_bringup.up import Bringup

SCENARIOS = ("part3_lqr", "part3_lqr_integral", "part4_observer")
#: (name, run, run compared with): drawn on shared axes.
COMPARISONS = (("part3_compare", "part3_lqr_integral", "part3_lqr"),)


def add_arguments(parser) -> None:
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="where to write (default runs/<timestamp>)")
    parser.add_argument("--scenarios", nargs="+", metavar="NAME", default=list(SCENARIOS),
                        help=f"scenarios to run (default: {' '.join(SCENARIOS)})")
    parser.add_argument("--duration", type=float, help="override every scenario's duration (s)")


def runs_estimator(scenario) -> bool:
    """Whether the scenario starts an estimator (else its bags have no estimates)."""
    return any(node.package == "heli_estimator" for node in scenario.nodes)


def _analyze(name: str, bag: Path, out: Path, estimator: bool, compare=None) -> dict:
    """heli analyze of one run, and one line on what it drew: a figure the run cannot
    have (estimates without an estimator) is said to be so, any other one missing with
    the reason; the report's figures are the files drawn (each checked to exist)."""
    skipped: list[str] = []
    report = analysis.analyze(bag, out, compare=compare, echo=skipped.append)
    report["figures"] = [f for f in report["figures"] if Path(f).is_file()]
    notes = []
    for message in skipped:
        if message.startswith("no estimates.png") and not estimator:
            notes.append("no estimates.png (the scenario runs no estimator)")
        else:
            notes.append(message)
    drawn = ", ".join(Path(f).name for f in report["figures"]) or "no figures"
    print(f"heli demo: {name}: drew {drawn}" + "".join(f"; {n}" for n in notes), flush=True)
    return report


def run(args) -> int:
    t0 = time.monotonic()
    scenarios, missing = {}, []
    for name in args.scenarios:
        try:
            scenarios[Path(name).stem] = load_scenario(name)
        except ScenarioError as err:
            missing.append(f"{name}: {err}")
    if missing:
        print("heli demo: cannot run; missing or broken scenarios:\n  " + "\n  ".join(missing),
              file=sys.stderr)
        return 2
    out = Path(args.output or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S"))
    if out.exists() and any(out.iterdir()):
        print(f"heli demo: {out} exists and is not empty; choose another -o", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    reports: dict[str, dict] = {}
    bags: dict[str, Path] = {}
    for name, scenario in scenarios.items():
        bag = out / name / "bag"
        log = out / f"{name}.log"
        print(f"heli demo: {name}: {scenario.description or scenario.path.name} "
              f"(log {log})", flush=True)
        with open(log, "w") as echo:
            try:
                result = Bringup(scenario, mode="lockstep", duration=args.duration,
                                 record=bag, echo=echo).run()
            except UpError as err:
                print(f"heli demo: {name}: {err}", file=sys.stderr)
                return 1
        if result.status:
            print(f"heli demo: {name} failed: {result.reason} (see {log})", file=sys.stderr)
            return 1
        print(f"heli demo: {name}: {result.sim_time:.1f} s simulated in "
              f"{result.wall_time:.1f} s", flush=True)
        bags[name] = bag
        reports[name] = _analyze(name, bag, out / name, runs_estimator(scenario))
    for cname, a, b in COMPARISONS:
        if a in bags and b in bags:
            reports[cname] = _analyze(cname, bags[a], out / cname,
                                      runs_estimator(scenarios[a]), compare=bags[b])
    text = "\n\n".join(f"== {name}\n{analysis.table(r)}" for name, r in reports.items())
    (out / "metrics.txt").write_text(text + "\n")
    (out / "metrics.json").write_text(json.dumps(reports, indent=2,
                                                 default=analysis._json_default))
    print()
    print(text)
    print()
    for name, r in reports.items():
        print(f"figures {name}: " + ", ".join(str(Path(f)) for f in r["figures"]))
    print(f"heli demo: done in {time.monotonic() - t0:.0f} s; everything in {out.resolve()}")
    return 0
