"""`heli check`: a design flown offline on a spec's scenario and judged against its bounds.

`--bag RUN` judges a recorded run instead. Prints each bound, the value measured, the
margin, and for a failure the time where it shows. Exit status: 0 every bound passes, 1 any
fails, 2 a spec, design or run it cannot use (the message names it and what would be right).
"""

from __future__ import annotations

import html
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the parser of every heli verb imports this module: no numpy here
    from heli_grade.judge import Verdict

#: Where the table goes in the page heli report writes.
BODY = "<body>\n"


def add_arguments(parser) -> None:
    parser.add_argument("spec", metavar="SPEC",
                        help="a spec name (part3_lqr_integral: config/specs/) or file")
    parser.add_argument("--config", metavar="FILE", type=Path,
                        help="a params file whose controller and estimator sections set the "
                        "design (a copy of the scenario file will do)")
    parser.add_argument("--law", metavar="PKG.MOD:CLASS", help="a control law of your own")
    parser.add_argument("--estimator", metavar="PKG.MOD:CLASS",
                        help="a state estimator of your own")
    parser.add_argument("--bag", metavar="RUN",
                        help="judge this recorded run (a bag, or a run directory with bag/) "
                        "instead of flying the design")
    parser.add_argument("--record", metavar="DIR",
                        help="also write the flight's bag into DIR (as heli sim --record)")
    parser.add_argument("-o", "--output", metavar="FILE|DIR", type=Path,
                        help="write the page heli report writes of the run, the table on "
                        "top, into FILE (.html); with --designs the directory of "
                        "grades.csv and grades.html (default grades-SPEC)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --record bag, or --designs' grades")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rigs", metavar="N", type=int,
                        help="fly the design on N rigs drawn around the rig file and report "
                        "per bound the fraction of rigs passing and the worst rig")
    parser.add_argument("--rig-spread", metavar="NAME=FRACTION,...",
                        help="the family's relative half-widths (default: v_s0=0.1,m_p=0.02,"
                        "m_c=0.02)")
    parser.add_argument("--seed", type=int, default=0, help="the family's seed (default 0)")
    parser.add_argument("--designs", metavar="DIR", type=Path,
                        help="grade every design in DIR (NAME.yaml params files, NAME/"
                        "design.yaml naming config, law, estimator): one row each, "
                        "-o DIR gets grades.csv and grades.html (default grades-SPEC)")
    parser.add_argument("--jobs", type=int, default=0, metavar="N",
                        help="--designs: local processes (default: the CPUs this process "
                        "may use)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="--designs: on this Dask distributed scheduler (tcp://host:8786)")
    parser.add_argument("--design-timeout", type=float, metavar="S",
                        help="--designs: s a design may take before its process is killed "
                        "(default 60 per rig flown)")


def run(args) -> int:
    from heli_offline.graph import OfflineError

    from heli_analysis.report import ReportError, find_bag
    from heli_bag.bagio import BagError
    from heli_common.params_file import ParamsFileError
    from heli_common.scenario import ScenarioError, load_scenario
    from heli_grade import classroom, design, family, judge, spec
    from heli_plant.model import RigConfigError
    from heli_record.recording import RecordError

    d = design.Design(args.config, args.law, args.estimator)
    try:
        s = spec.load_spec(args.spec)
        if args.designs is not None:
            if args.bag or args.config or args.law or args.estimator or args.record:
                raise spec.SpecError("--designs grades a folder of designs: --bag, "
                                     "--config, --law, --estimator and --record are of one "
                                     "design; give one or the other")
            return _class(args, s)
        if args.rigs is not None or args.rig_spread is not None:
            if args.bag or args.record or args.output:
                raise spec.SpecError("--rigs flies a family of rigs: --bag, --record and -o "
                                     "are of one run; give one or the other")
            return _family(args, s, d)
        if args.bag:
            if args.config or args.law or args.estimator or args.record:
                raise spec.SpecError("--bag judges a recorded run: --config, --law, "
                                     "--estimator and --record fly a design instead; give "
                                     "one")
            scenario = load_scenario(s.scenario)
            bag = find_bag(Path(args.bag))
            r = judge.run_of_bag(bag, _rig(scenario))
            what = f"run {bag}"
        else:
            if args.record and Path(args.record).exists() and not args.overwrite:
                raise spec.SpecError(f"--record {args.record} exists; choose another "
                                     "directory or pass --overwrite")
            g = design.build(s, d)
            scenario = g.scenario
            flight, r = design.fly(g)
            what = d.label()
            bag = None
            if args.record:
                bag = _write_bag(flight, Path(args.record), args.overwrite)
        verdicts = judge.judge(s, r)
        if args.output:
            with tempfile.TemporaryDirectory(prefix="heli-check-") as tmp:
                if bag is None:
                    bag = _write_bag(flight, Path(tmp) / "bag", False)
                _html(args.output, bag, scenario.path, s, what, verdicts)
    except (spec.SpecError, design.DesignError, family.FamilyError, OfflineError,
            classroom.ClassError,
            ScenarioError, ParamsFileError, RigConfigError, RecordError, ReportError,
            BagError) as err:
        print(f"heli check: {err}", file=sys.stderr)
        return 2
    failed = [v for v in verdicts if not v.passed]
    if args.json:
        print(json.dumps({"spec": s.name, "part": s.part, "scenario": s.scenario,
                          "design": what, "response": r.source, "passed": not failed,
                          "bounds": [v.as_dict() for v in verdicts]}, indent=2))
    else:
        print(f"heli check {s.name} ({s.part}): {what}, scenario {s.scenario}, "
              f"metrics on the {r.source}")
        print(text(verdicts))
        print(f"heli check: {'FAIL' if failed else 'PASS'}: "
              f"{len(verdicts) - len(failed)} of {len(verdicts)} bounds pass"
              + (f"; bag {args.record}" if args.record else "")
              + (f"; page {args.output}" if args.output else ""))
    return 1 if failed else 0


def _family(args, s, d) -> int:
    """The design on the family of rigs: per bound the fraction passing, the worst rig."""
    from heli_grade import family

    spread = family.parse_spread(args.rig_spread)
    draws, bounds = on_rigs(s, d, args.rigs if args.rigs is not None else 8, spread,
                            args.seed)
    failed = [b for b in bounds if b.passing < b.rigs]
    spread_text = ", ".join(f"{k} ±{v * 100:g} %" for k, v in sorted(spread.items()))
    if args.json:
        print(json.dumps({"spec": s.name, "part": s.part, "scenario": s.scenario,
                          "design": d.label(), "seed": args.seed, "spread": spread,
                          "rigs": draws, "passed": not failed,
                          "bounds": [b.as_dict() for b in bounds]}, indent=2))
        return 1 if failed else 0
    print(f"heli check {s.name} ({s.part}): {d.label()}, scenario {s.scenario}, on "
          f"{len(draws)} rigs (seed {args.seed}; {spread_text})")
    table = [["bound", "rigs passing", "worst rig", "its value", "at most"]]
    for b in bounds:
        table.append([b.name, f"{b.passing}/{b.rigs}", str(b.worst),
                      _number(b.verdict.measured), _number(b.bound)])
    widths = [max(len(r[i]) for r in table) for i in range(5)]
    for r in table:
        print("  " + r[0].ljust(widths[0]) + "".join("  " + r[i].rjust(widths[i])
                                                     for i in range(1, 5)))
    for i, values in enumerate(draws):
        print(f"  rig {i}: " + ", ".join(f"{k} = {v:.4g}" for k, v in values.items()))
    print(f"heli check: {'FAIL' if failed else 'PASS'}: {len(bounds) - len(failed)} of "
          f"{len(bounds)} bounds pass on every rig")
    return 1 if failed else 0


def _class(args, s) -> int:
    """Every design of a folder: a row each, grades.csv and grades.html."""
    from heli_analysis.progress import Progress
    from heli_grade import classroom, family, spec

    if args.jobs < 0 or (args.design_timeout is not None and not args.design_timeout > 0):
        raise spec.SpecError(f"--jobs {args.jobs} / --design-timeout "
                             f"{args.design_timeout}: give a count >= 0 and a time > 0 s")
    family_asked = args.rigs is not None or args.rig_spread is not None
    spread = family.parse_spread(args.rig_spread) if family_asked else None
    rigs = (args.rigs if args.rigs is not None else 8) if family_asked else None
    if rigs is not None and rigs < 1:
        raise family.FamilyError(f"--rigs {rigs}: the family needs at least one rig")
    entries = classroom.find_designs(args.designs)
    out = Path(args.output or f"grades-{s.name}")
    written = [out / "grades.csv", out / "grades.html"]
    if any(p.exists() for p in written) and not args.overwrite:
        raise spec.SpecError(f"-o {out} already holds grades; choose another directory or "
                             "pass --overwrite")
    with Progress(f"heli check {s.name} --designs", unit="design",
                  total=len(entries)) as bar:
        entries, rows = classroom.grade_class(
            s, args.designs, jobs=args.jobs, cluster=args.cluster,
            timeout=args.design_timeout, rigs=rigs, spread=spread, seed=args.seed,
            done=bar.step)
    records = classroom.table(entries, rows)
    out.mkdir(parents=True, exist_ok=True)
    classroom.write_csv(records, written[0])
    classroom.write_html(records, written[1], f"heli check {s.name} ({s.part}): "
                         f"{args.designs}", rigs)
    on = f" on {rigs} rigs (seed {args.seed})" if rigs else ""
    print(f"heli check {s.name} ({s.part}): {len(entries)} designs in {args.designs}{on}")
    width = max(len(e.name) for e in entries)
    for r in records:
        why = r["reason"] or r["failing"]
        verdict = "pass" if r["passed"] else "FAIL" if r["status"] == "fail" \
            else r["status"].upper()
        print(f"  {r['design'].ljust(width)}  {verdict:7}  "
              f"{r['bounds_passed']}/{r['bounds']} bounds" + (f"  {why}" if why else ""))
    failed = sum(not r["passed"] for r in records)
    print(f"heli check: {'FAIL' if failed else 'PASS'}: {len(records) - failed} of "
          f"{len(records)} designs pass; wrote {written[0]}, {written[1]}")
    return 1 if failed else 0


def on_rigs(s, d, n: int, spread: dict[str, float], seed: int):
    """Fly the design on n rigs of the family (batched where it can); per bound passes and worst."""
    from heli_grade import design, family, judge
    from heli_offline import batch

    g = design.build(s, d)
    draws = family.draw(g.plant.rig.rig.params, n, spread, seed)
    with tempfile.TemporaryDirectory(prefix="heli-check-rigs-") as tmp:
        def sim_params(i: int, values: dict) -> dict:
            path = family.overlay(_rig_file(g), values, Path(tmp) / f"rig{i}.yaml")
            out = {"rig_file": str(path)}
            if "v_s0" in values:
                out["v_s0"] = float(values["v_s0"])
            return out

        params = [sim_params(i, values) for i, values in enumerate(draws)]
        graphs = [design.build(s, d, p) for p in params]
        runs: list = [None] * n
        if all(batch.reason_not_batched(x) is None for x in graphs) and len(
                {batch.batch_key(x) for x in graphs}) == 1:
            runs = judge.runs_of_batch(graphs)
        for i, run in enumerate(runs):
            if run is None:
                runs[i] = design.fly(design.build(s, d, params[i]))[1]
    return draws, family.over_rigs([judge.judge(s, r) for r in runs])


def _rig_file(g) -> Path:
    """The rig file the scenario's simulator reads."""
    from heli_common.params_file import node_params
    from heli_plant.model import default_rig_file

    rig_file = node_params(g.scenario.params, g.plant.name).get("rig_file")
    return Path(rig_file) if rig_file else default_rig_file()


def _rig(scenario):
    from heli_offline.graph import SIM

    from heli_common.params_file import node_params
    from heli_plant.model import load_rig

    sims = [n.name for n in scenario.nodes if (n.package, n.executable) == SIM]
    rig_file = node_params(scenario.params, sims[0]).get("rig_file") if sims else None
    return load_rig(rig_file or None)


def _write_bag(flight, out: Path, overwrite: bool) -> Path:
    from heli_offline import bag

    bag.write(flight, out, "mcap", overwrite)
    return out


def _number(v: float) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}"


def rows(verdicts: list[Verdict]) -> list[list[str]]:
    """Return the table's rows: bound, measured, at most, margin, verdict (a failure's time,
    why)."""
    out = []
    for v in verdicts:
        verdict = "pass" if v.passed else "FAIL" + (f" at {v.at:.3f} s" if v.at is not None
                                                   else "")
        if v.note:
            verdict += f" ({v.note})"
        margin = v.margin
        out.append([v.name, _number(v.measured), _number(v.bound),
                    "—" if not math.isfinite(margin) else f"{margin:+.4g}", verdict])
    return out


HEADER = ["bound", "measured", "at most", "margin", "verdict"]


def text(verdicts: list[Verdict]) -> str:
    """The table for a terminal."""
    table = [HEADER, *rows(verdicts)]
    widths = [max(len(r[i]) for r in table) for i in range(4)]
    return "\n".join("  " + r[0].ljust(widths[0]) + "".join(
        "  " + r[i].rjust(widths[i]) for i in (1, 2, 3)) + "  " + r[4] for r in table)


def _html(out: Path, bag: Path, scenario_path: Path, s, what: str,
          verdicts: list[Verdict]) -> None:
    """heli report's page of the run, the spec's table inserted at the top of its body."""
    from heli_analysis.report import build_report

    build_report(bag, out, str(scenario_path), enabled=False)
    failed = sum(not v.passed for v in verdicts)
    cells = "".join(
        "<tr>" + "".join(f'<td class="text">{html.escape(c)}</td>' if i in (0, 4)
                         else f"<td>{html.escape(c)}</td>" for i, c in enumerate(row))
        + "</tr>\n" for row in rows(verdicts))
    table = (f"<h1>heli check {html.escape(s.name)}: {'FAIL' if failed else 'PASS'}</h1>\n"
             f"<p>{html.escape(s.part)}: {html.escape(what)}, scenario "
             f"{html.escape(s.scenario)}; {len(verdicts) - failed} of {len(verdicts)} "
             "bounds pass.</p>\n<table><tr>"
             + "".join(f'<th class="text">{h}</th>' if i in (0, 4) else f"<th>{h}</th>"
                       for i, h in enumerate(HEADER))
             + "</tr>\n" + cells + "</table>\n")
    page = out.read_text(encoding="utf-8")
    out.write_text(page.replace(BODY, BODY + table, 1), encoding="utf-8")
