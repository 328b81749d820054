"""A class graded: every design in a folder judged against one spec, one row each.

In parallel, each design in a process of its own bounded in time, so a design that raises,
is refused or hangs is a failed row with its reason, never the end of the batch. The
folder's layout (docs/grading.md): `NAME.yaml` is a params file (as `--config`);
`NAME/design.yaml` names `config` (relative to NAME/), `law` and `estimator` (pkg.mod:Class)
with NAME/ first on the import path, so a student's modules import as in their own checkout.
Anything else is not a design.
"""

from __future__ import annotations

import csv
import html
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: The keys of a subfolder's design.yaml.
DESIGN_KEYS = ("config", "law", "estimator")
DESIGN_FILE = "design.yaml"
#: s a design may take per rig it flies, by default: a flight is about 1.5 s alone, a
#: loaded machine's several times that; a hung design costs this much of the batch.
TIMEOUT_PER_FLIGHT = 60.0
#: Columns before the bounds.
HEAD = ("design", "passed", "status", "reason", "bounds_passed", "bounds", "failing")


class ClassError(ValueError):
    """A folder that holds no class to grade; the message names it and what is right."""


@dataclass(frozen=True)
class Entry:
    """One design of the folder: name, files, import folder, or why it is none (`error`)."""

    name: str
    config: str | None = None
    law: str | None = None
    estimator: str | None = None
    path: str | None = None
    error: str = ""


def find_designs(folder: Path) -> list[Entry]:
    """The designs of a folder, sorted by name (ClassError when it has none)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ClassError(f"--designs {folder}: not a folder; give a folder holding NAME.yaml "
                         f"params files or NAME/{DESIGN_FILE} subfolders")
    out = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith("."):
            continue
        if p.is_file() and p.suffix in (".yaml", ".yml"):
            out.append(Entry(p.stem, config=str(p)))
        elif p.is_dir():
            out.append(_subfolder(p))
    if not out:
        raise ClassError(f"--designs {folder}: no designs in it; give NAME.yaml params "
                         f"files or NAME/{DESIGN_FILE} subfolders")
    return out


def _subfolder(p: Path) -> Entry:
    import yaml

    f = p / DESIGN_FILE
    if not f.is_file():
        return Entry(p.name, error=f"{p.name}/ has no {DESIGN_FILE} (keys "
                     f"{list(DESIGN_KEYS)})")
    try:
        data = yaml.safe_load(f.read_text())
    except (OSError, yaml.YAMLError) as err:
        return Entry(p.name, error=f"{f}: cannot read it as YAML "
                     f"({' '.join(str(err).split())})")
    if not isinstance(data, dict) or not data or set(data) - set(DESIGN_KEYS) \
            or not all(isinstance(v, str) for v in data.values()):
        return Entry(p.name, error=f"{f}: {data!r}: a design.yaml maps some of "
                     f"{list(DESIGN_KEYS)} to strings (config: a params file in "
                     f"{p.name}/, law/estimator: pkg.module:Class)")
    config = str(p / data["config"]) if data.get("config") else None
    return Entry(p.name, config, data.get("law"), data.get("estimator"), str(p.resolve()))


def grade(spec, entry: Entry, rigs: int | None = None, spread=None, seed: int = 0
          ) -> dict[str, Any]:
    """Return one design's row: pass/fail with its bounds, or refused/error with the reason.

    Bounds as [(name, bound, measured, passed fraction)]. The entry's folder joins sys.path
    for good: call it in a child process per design."""
    from heli_grade import check, design, family, judge

    if entry.error:
        return {"status": "refused", "reason": entry.error}
    if entry.path:
        sys.path.insert(0, entry.path)
    d = design.Design(Path(entry.config) if entry.config else None, entry.law,
                      entry.estimator)
    try:
        if rigs:
            _, over = check.on_rigs(spec, d, rigs, spread or family.DEFAULT_SPREAD, seed)
            bounds = [(b.name, b.bound, b.verdict.measured, b.fraction) for b in over]
        else:
            _, r = design.fly(design.build(spec, d))
            bounds = [(v.name, v.bound, v.measured, float(v.passed))
                      for v in judge.judge(spec, r)]
    except _refusals() as err:
        return {"status": "refused", "reason": " ".join(str(err).split())}
    except Exception as err:  # a student's code may raise anything: a row, not the end
        return {"status": "error", "reason": f"{type(err).__name__}: {err}"}
    passed = all(f == 1.0 for *_, f in bounds)
    return {"status": "pass" if passed else "fail", "reason": "", "bounds": bounds}


def _refusals() -> tuple[type[Exception], ...]:
    from heli_offline.graph import OfflineError

    from heli_common.params_file import ParamsFileError
    from heli_common.scenario import ScenarioError
    from heli_grade.design import DesignError
    from heli_grade.family import FamilyError
    from heli_grade.spec import SpecError
    from heli_plant.model import RigConfigError

    return (DesignError, OfflineError, ScenarioError, ParamsFileError, RigConfigError,
            SpecError, FamilyError)


def _child(conn, spec, entry, rigs, spread, seed) -> None:
    """A design's process: its row down the pipe, on one BLAS thread (as sweep's)."""
    from threadpoolctl import threadpool_limits

    try:
        with threadpool_limits(limits=1):
            row = grade(spec, entry, rigs, spread, seed)
    except BaseException as err:  # noqa: BLE001 - the parent must hear of it
        row = {"status": "error", "reason": f"{type(err).__name__}: {err}"}
    conn.send(row)
    conn.close()


def run_local(spec, entries: list[Entry], jobs: int, timeout: float, rigs=None,
              spread=None, seed: int = 0, done=None) -> list[dict]:
    """Grade each design in a forked process, `jobs` at a time, killed after `timeout` s."""
    import multiprocessing
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("fork")
    rows: dict[int, dict] = {}
    waiting = list(enumerate(entries))
    running: dict[Any, tuple[int, Any, float]] = {}
    while waiting or running:
        while waiting and len(running) < max(1, jobs):
            i, entry = waiting.pop(0)
            here, there = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_child, args=(there, spec, entry, rigs, spread, seed),
                            name=f"heli-grade-{entry.name}", daemon=True)
            p.start()
            there.close()
            running[here] = (i, p, time.monotonic() + timeout)
        soonest = min(end for _, _, end in running.values())
        for conn in wait(list(running), timeout=max(0.0, soonest - time.monotonic())):
            i, p, _ = running.pop(conn)
            try:
                rows[i] = conn.recv()
            except EOFError:
                p.join()
                rows[i] = {"status": "error",
                           "reason": f"its process ended with exit code {p.exitcode}"}
            conn.close()
            p.join()
            if done:
                done(1)
        now = time.monotonic()
        for conn, (i, p, end) in list(running.items()):
            if now >= end:
                p.kill()
                p.join()
                conn.close()
                del running[conn]
                rows[i] = {"status": "timeout",
                           "reason": f"timed out: still running after {timeout:g} s "
                           "(--design-timeout); its process was killed"}
                if done:
                    done(1)
    return [rows[i] for i in range(len(entries))]


def grade_bounded(spec_path: str, entry: Entry, rigs, spread, seed: int,
                  timeout: float) -> dict:
    """Grade one design on a Dask worker in a child interpreter (a daemon may not fork), bounded."""
    import json
    import subprocess

    argv = [sys.executable, "-m", "heli_grade.classroom", json.dumps(
        {"spec": spec_path, "entry": vars(entry), "rigs": rigs, "spread": spread,
         "seed": seed})]
    try:
        out = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "reason": f"timed out: still running after "
                f"{timeout:g} s (--design-timeout); its process was killed"}
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        tail = " ".join(out.stderr.strip().splitlines()[-1:])
        return {"status": "error", "reason": f"its process ended with exit code "
                f"{out.returncode}: {tail}"}
    return json.loads(lines[-1])


def run_cluster(address, spec, entries: list[Entry], timeout: float, rigs=None,
                spread=None, seed: int = 0, done=None) -> list[dict]:
    """The designs on a Dask cluster (heli_offline.sweep's client), one task each."""
    from heli_offline.sweep import on_cluster

    work = [(grade_bounded, (str(spec.path), e, rigs, spread, seed, timeout))
            for e in entries]
    return on_cluster(address, work, lambda row: done and done(1))


def columns(rows: list[dict]) -> list[str]:
    """The bounds' names in the order of the rows that have them."""
    names: dict[str, None] = {}
    for row in rows:
        for name, *_ in row.get("bounds", ()):
            names.setdefault(name, None)
    return list(names)


def table(entries: list[Entry], rows: list[dict]) -> list[dict[str, Any]]:
    """Return the CSV's records: HEAD, then per bound the measured value (a family's worst) and
    pass.

    `NAME passed` is 1/0, or on a family the fraction of rigs."""
    names = columns(rows)
    out = []
    for entry, row in zip(entries, rows):
        bounds = {n: (b, m, f) for n, b, m, f in row.get("bounds", ())}
        failing = [f"{n} = {_number(m)} > {_number(b)}" for n, (b, m, f) in bounds.items()
                   if f < 1.0]
        rec = {"design": entry.name, "passed": row["status"] == "pass",
               "status": row["status"], "reason": row.get("reason", ""),
               "bounds_passed": sum(f == 1.0 for _, _, f in bounds.values()),
               "bounds": len(bounds), "failing": "; ".join(failing)}
        for n in names:
            b, m, f = bounds.get(n, (math.nan, math.nan, math.nan))
            rec[n] = m
            rec[f"{n} passed"] = f
        out.append(rec)
    return out


def _number(v) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}"


def write_csv(records: list[dict], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    return path


def write_html(records: list[dict], path: Path, title: str, rigs: int | None) -> Path:
    """A table: a row per design, per bound pass or FAIL with the measured value."""
    names = [k for k in records[0] if k not in HEAD and not k.endswith(" passed")]
    passed = sum(r["passed"] for r in records)
    head = "".join(f"<th>{html.escape(n)}</th>" for n in ("design", "verdict", *names,
                                                          "reason"))
    body = []
    for r in records:
        cells = [f"<td>{html.escape(r['design'])}</td>",
                 f'<td class="{"pass" if r["passed"] else "fail"}">'
                 f'{"pass" if r["passed"] else html.escape(r["status"].upper())}</td>']
        for n in names:
            f = r[f"{n} passed"]
            if not math.isfinite(f):
                cells.append("<td></td>")
            elif f == 1.0:
                cells.append('<td class="pass">pass</td>')
            else:
                rigs_text = f" ({f * rigs:.0f}/{rigs} rigs)" if rigs else ""
                cells.append(f'<td class="fail">FAIL {_number(r[n])}{rigs_text}</td>')
        cells.append(f"<td>{html.escape(r['reason'])}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    page = (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(title)}</title><style>"
        "body{font-family:sans-serif} table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:small}"
        ".pass{background:#dfd} .fail{background:#fdd}</style></head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n<p>{passed} of {len(records)} designs pass"
        f"{f' on every one of {rigs} rigs' if rigs else ''}; a failing bound shows the "
        "measured value (on a family: the worst rig's).</p>\n"
        f"<table><tr>{head}</tr>\n" + "\n".join(body) + "\n</table>\n</body></html>\n")
    path.write_text(page, encoding="utf-8")
    return path


def grade_class(spec, folder: Path, *, jobs: int = 0, cluster=None, timeout: float | None
                = None, rigs: int | None = None, spread=None, seed: int = 0, done=None
                ) -> tuple[list[Entry], list[dict]]:
    """(the folder's designs, their rows), local processes or a Dask cluster."""
    entries = find_designs(folder)
    jobs = jobs or len(os.sched_getaffinity(0))
    timeout = timeout or TIMEOUT_PER_FLIGHT * max(1, rigs or 1)
    if cluster is not None:
        rows = run_cluster(cluster, spec, entries, timeout, rigs, spread, seed, done)
    else:
        rows = run_local(spec, entries, jobs, timeout, rigs, spread, seed, done)
    return entries, rows


def _main(argv: list[str]) -> int:
    """`python -m heli_grade.classroom JSON`: one design's row as a JSON line."""
    import json

    from heli_grade import spec

    job = json.loads(argv[0])
    row = grade(spec.load_spec(job["spec"]), Entry(**job["entry"]), job["rigs"],
                job["spread"], job["seed"])
    print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
