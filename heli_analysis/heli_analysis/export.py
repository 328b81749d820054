"""`heli export`: a recorded run as tables for MATLAB, Octave, spreadsheets and notebooks.

- csv: DIR/<table>.csv, a header row of column names (with units); numbers as repr writes
  them back exactly, NaN as NaN.
- parquet: DIR/<table>.parquet (pyarrow).
- mat: DIR/<run>.mat (MATLAB 5, scipy.io.savemat): a struct per table of column vectors
  (text as cell arrays of char), and `controller` / `estimator` as struct arrays, one
  element per status message, matrices whole and poles as complex column vectors.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from heli_analysis import tables as run_tables
from heli_analysis.progress import Progress
from heli_bag import bagio

FORMATS = ("csv", "mat", "parquet")


def default_output(run: run_tables.RunTables, fmt: str) -> Path:
    return Path(f"{run.label}-{fmt}")


def write(run: run_tables.RunTables, out: Path, fmt: str, progress: Progress | None = None
          ) -> list[Path]:
    """The run's tables in `fmt` under `out` (created); the files written."""
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r} must be one of {list(FORMATS)}")
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "mat":
        return [write_mat(run, out / f"{run.label}.mat")]
    written = []
    for name, table in run.tables.items():
        path = out / f"{name}.{fmt}"
        (write_csv if fmt == "csv" else write_parquet)(table, path)
        written.append(path)
        if progress is not None:
            progress.step()
    return written


def _cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "NaN" if math.isnan(v) else repr(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    return str(v)


def write_csv(table: dict[str, np.ndarray], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(table)
        for row in zip(*table.values()):
            w.writerow([_cell(v) for v in row])


def write_parquet(table: dict[str, np.ndarray], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {k: pa.array(v.tolist() if v.dtype == object else v) for k, v in table.items()}
    pq.write_table(pa.table(arrays), path)


def _mat_column(a: np.ndarray):
    if a.dtype == object:
        cell = np.empty((a.size, 1), dtype=object)
        for i, v in enumerate(a):
            cell[i, 0] = str(v)
        return cell
    return a.reshape(-1, 1)


def _struct_array(entries: list[dict]) -> np.ndarray:
    """A 1 x n struct array for savemat: one element per entry, fields as given."""
    names = list(entries[0])
    out = np.empty((1, len(entries)), dtype=[(n, object) for n in names])
    for i, e in enumerate(entries):
        for n in names:
            v = e[n]
            if n == "poles":
                v = (v[:, 0] + 1j * v[:, 1]).reshape(-1, 1) if v.size else np.zeros((0, 1))
            elif isinstance(v, list):
                cell = np.empty((len(v), 1), dtype=object)
                cell[:, 0] = [str(x) for x in v]
                v = cell
            out[0, i][n] = v
    return out


def write_mat(run: run_tables.RunTables, path: Path) -> Path:
    from scipy.io import savemat

    variables: dict[str, object] = {}
    for name, table in run.tables.items():
        if name in ("controller", "estimator"):
            continue
        if name == "info":
            variables[name] = {str(k): str(v) for k, v in zip(table["key"], table["value"])}
            continue
        variables[name] = {k: _mat_column(v) for k, v in table.items()}
    for source, entries in run.designs.items():
        if entries:
            variables[source] = _struct_array(entries)
    savemat(path, variables, do_compression=True, oned_as="column",
            long_field_names=True)
    return path


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap / .db3 file)")
    parser.add_argument("--format", choices=FORMATS, default="csv",
                        help="csv (default): a file per table; mat: one MATLAB/Octave "
                        "file of structs; parquet: a file per table")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="directory to write into (default: ./<run>-<format>)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: the files written, the rows per table, "
                        "what the bag lacks")


def run(args) -> int:
    try:
        with Progress("heli export: reading", unit="msg") as bar:
            recorded = run_tables.read_run(args.bag, progress=bar.to)
    except bagio.BagError as err:
        print(f"heli export: {err}", file=sys.stderr)
        return 2
    for note in recorded.notes:
        print(f"{recorded.bag}: {note} (heli bag repair makes it whole)",
              file=sys.stderr if args.json else sys.stdout)
    out = Path(args.output) if args.output else default_output(recorded, args.format)
    with Progress("heli export: writing", unit="table", total=len(recorded.tables)) as bar:
        files = write(recorded, out, args.format, bar)
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps({"bag": recorded.bag, "format": args.format, "output": out.resolve(),
                     "files": [Path(f).name for f in files], "notes": list(recorded.notes),
                     "rows": {n: recorded.rows(n) for n in recorded.tables if n != "info"},
                     "missing": {run_tables.TOPIC_TABLES[t]: f"{w}: the bag lacks {t}"
                                 for t, w in recorded.missing.items()}}))
        return 0
    for topic, what in recorded.missing.items():
        print(f"no {run_tables.TOPIC_TABLES[topic]} table ({what}): the bag lacks {topic}")
    if "samples" not in recorded.tables:
        print(f"no samples table: the bag lacks {run_tables.MEASUREMENT}")
    rows = ", ".join(f"{name} {recorded.rows(name)}" for name in recorded.tables if name != "info")
    print(f"heli export: {len(files)} file(s) in {out.resolve()} ({args.format}); rows: {rows}")
    return 0
