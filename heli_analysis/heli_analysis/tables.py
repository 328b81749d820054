"""A recorded run as tables: per topic, per sample (seq), and the gains in force.

What `heli export` writes and `load_run` returns (docs/lab-report.md). Column names carry
their units: `_rad`, `_rad_s`, `_V`, `_s`. `t_s` is the header stamp in s from the first
measurement's (sim time in lockstep); `received_s` when the recorder got it, from the bag's
first message. The `samples` table has one row per measurement seq: the measurement (its
voltages applied over the sample before; `v_s_V`, `v_d_V` their sum and difference), the
true state (`true_`) and estimate (`est_`) of that seq, the voltages that answered it
(`cmd_`, applied over the sample after), and the reference in force (`ref_`). Lockstep
repeats are folded there (the first of each seq); the topic tables keep every message.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_analysis import metrics
from heli_bag import bagio
from heli_common.topics import (
    CONTROLLER_STATUS,
    ESTIMATOR_STATUS,
    MEASUREMENT,
    REFERENCE,
    STATE_ESTIMATE,
    STATE_TRUE,
    VOLTAGES,
)
from heli_plant.model import STATE_NAMES

#: Topic -> table name.
TOPIC_TABLES = {MEASUREMENT: "measurement", STATE_TRUE: "state_true",
                STATE_ESTIMATE: "state_estimate", REFERENCE: "reference",
                VOLTAGES: "voltages", CONTROLLER_STATUS: "controller",
                ESTIMATOR_STATUS: "estimator"}
#: Every table, in the order they are written.
TABLES = ("samples", *TOPIC_TABLES.values(), "gains", "info")
#: A message field's unit, as the suffix of its column.
UNITS = {"pitch": "rad", "elevation": "rad", "travel": "rad", "pitch_rate": "rad_s",
         "elevation_rate": "rad_s", "travel_rate": "rad_s", "v_f": "V", "v_b": "V",
         "v_s": "V", "v_d": "V", "v_s_star": "V"}
REFERENCE_FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")
MEASUREMENT_FIELDS = (*STATE_NAMES[::2], *STATE_NAMES[1::2], "v_f", "v_b")
#: The fields of each topic's table, in column order.
FIELDS = {MEASUREMENT: ("seq", *MEASUREMENT_FIELDS), STATE_TRUE: ("seq", *STATE_NAMES),
          STATE_ESTIMATE: ("seq", *STATE_NAMES), REFERENCE: REFERENCE_FIELDS,
          VOLTAGES: ("seq", "v_s", "v_d")}
CONTROLLER_SCALARS = ("k_pp", "k_pd", "k_rp", "rho", "k_ep", "k_ei", "k_ed", "v_s_star")
CONTROLLER_MATRICES = ("k", "p", "q", "r")
ESTIMATOR_MATRICES = ("l", "q", "r")
#: A topic's role, for what is missing.
NEEDED_FOR = {MEASUREMENT: "the measured angles and applied voltages",
              STATE_TRUE: "the true state", STATE_ESTIMATE: "the estimate",
              REFERENCE: "the references", VOLTAGES: "the commanded voltages",
              CONTROLLER_STATUS: "the controller's gains", ESTIMATOR_STATUS:
              "the estimator's gain"}


def column(name: str) -> str:
    """A message field's column name with its unit: pitch -> pitch_rad."""
    unit = UNITS.get(name)
    return f"{name}_{unit}" if unit else name


@dataclass
class RunTables:
    """The tables of one run: {name: {column: 1-D array}}, the designs, the topics missing.

    `designs` holds each status message with its matrices whole (for .mat structs)."""

    bag: Path
    label: str
    tables: dict[str, dict[str, np.ndarray]]
    designs: dict[str, list[dict[str, Any]]]
    missing: dict[str, str]
    notes: list[str] = field(default_factory=list)

    def rows(self, name: str) -> int:
        table = self.tables.get(name, {})
        return len(next(iter(table.values()))) if table else 0


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def matrix(msg) -> np.ndarray:
    """A heli_msgs/Matrix as a 2-D array (rows x cols, from row-major data)."""
    return np.asarray(msg.data, dtype=float).reshape(int(msg.rows), int(msg.cols))


def _poles(status) -> np.ndarray:
    return np.column_stack([np.asarray(status.poles_real, float),
                            np.asarray(status.poles_imag, float)]).reshape(-1, 2)


def label_of(bag: Path) -> str:
    """A run's name: the bag directory's, or its parent's for runs/<name>/bag."""
    bag = Path(bag)
    base = bag.parent if bag.name == "bag" else bag
    return base.stem if base.suffix in (".mcap", ".db3") else base.name


def read_run(bag, progress: Callable[[int, int], None] | None = None) -> RunTables:
    """Read the tables of a bag directory or file; BagError if unreadable or without heli topics."""
    bag = Path(bag)
    series, notes = bagio.read_bag(bag, TOPIC_TABLES, progress=progress)
    present = {t: s for t, s in series.items() if s.messages}
    if not present:
        raise bagio.BagError(f"{bag}: none of the heli topics ({', '.join(TOPIC_TABLES)}) "
                             "has a message")
    missing = {t: NEEDED_FOR[t] for t in TOPIC_TABLES if t not in present}
    first_received = min(s.times[0] for s in present.values())
    if MEASUREMENT in present:
        origin = min(_stamp_ns(m) for m in present[MEASUREMENT].messages)
    else:
        origin = min(_stamp_ns(s.messages[0]) for s in present.values())

    def times(s: bagio.Series) -> dict[str, np.ndarray]:
        return {"t_s": np.array([(_stamp_ns(m) - origin) * 1e-9 for m in s.messages]),
                "received_s": (np.asarray(s.times, dtype=np.int64) - first_received) * 1e-9}

    tables: dict[str, dict[str, np.ndarray]] = {}
    for topic, name in TOPIC_TABLES.items():
        if topic not in present or topic in (CONTROLLER_STATUS, ESTIMATOR_STATUS):
            continue
        s = present[topic]
        table = times(s)
        for f in FIELDS[topic]:
            values = [getattr(m, f) for m in s.messages]
            table[column(f)] = np.array(values, dtype=np.int64 if f == "seq" else float)
        tables[name] = table
    designs: dict[str, list[dict[str, Any]]] = {"controller": [], "estimator": []}
    for topic, source, describe in ((CONTROLLER_STATUS, "controller", _controller_design),
                                    (ESTIMATOR_STATUS, "estimator", _estimator_design)):
        if topic in present:
            table = times(present[topic])
            designs[source] = [describe(m, t) for m, t in zip(present[topic].messages,
                                                              table["t_s"])]
            tables[source] = {**table, **_status_columns(designs[source])}
    if any(designs.values()):
        tables["gains"] = _gains(designs)
    if MEASUREMENT in present:
        tables = {"samples": _samples(present, origin), **tables}
    tables["info"] = _info(bag, present, missing, origin, notes)
    return RunTables(bag, label_of(bag), tables, designs, missing, notes)


def _controller_design(m, t_s: float) -> dict[str, Any]:
    """One ControllerStatus with its matrices whole (K, P, Q, R; poles as [re, im] rows)."""
    d: dict[str, Any] = {"t_s": float(t_s), "mode": m.mode, "state_source": m.state_source}
    d.update({f.upper(): matrix(getattr(m, f)) for f in CONTROLLER_MATRICES})
    d["poles"] = _poles(m)
    d["controllability_rank"] = int(m.controllability_rank)
    d.update({column(f): float(getattr(m, f)) for f in CONTROLLER_SCALARS})
    d["anti_windup"] = m.anti_windup
    return d


def _estimator_design(m, t_s: float) -> dict[str, Any]:
    """One EstimatorStatus with its matrices whole (L, Q, R; poles as [re, im] rows)."""
    d: dict[str, Any] = {"t_s": float(t_s), "method": m.method, "measured": list(m.measured)}
    d.update({f.upper(): matrix(getattr(m, f)) for f in ESTIMATOR_MATRICES})
    d["poles"] = _poles(m)
    d["observability_rank"] = int(m.observability_rank)
    d["unobservable"] = list(m.unobservable)
    return d


def _status_columns(designs: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Return the designs' scalar and text entries as columns; matrices go to the gains table."""
    out: dict[str, np.ndarray] = {}
    for key, value in designs[0].items():
        if key == "t_s" or isinstance(value, np.ndarray):
            continue
        values = [" ".join(d[key]) if isinstance(d[key], list) else d[key] for d in designs]
        kind = object if isinstance(values[0], str) else \
            np.int64 if isinstance(values[0], int) else float
        out[key] = np.array(values, dtype=kind)
    return out


def _gains(designs: dict[str, list[dict[str, Any]]]) -> dict[str, np.ndarray]:
    """Every matrix entry of every design, one row each (long format)."""
    rows = [(source, i, d["t_s"], name, r, c, float(v))
            for source, entries in designs.items() for i, d in enumerate(entries)
            for name, value in d.items() if isinstance(value, np.ndarray) and value.ndim == 2
            for (r, c), v in np.ndenumerate(value)]
    columns = list(zip(*rows)) if rows else [()] * 7
    types = (object, np.int64, float, object, np.int64, np.int64, float)
    names = ("source", "status", "t_s", "name", "row", "col", "value")
    return {n: np.array(col, dtype=t) for n, col, t in zip(names, columns, types)}


def _first_by_seq(messages) -> dict[int, Any]:
    out: dict[int, Any] = {}
    for m in messages:
        out.setdefault(int(m.seq), m)  # lockstep repeats carry the same data
    return out


def _samples(present: dict[str, bagio.Series], origin: int) -> dict[str, np.ndarray]:
    meas = _first_by_seq(present[MEASUREMENT].messages)
    seqs = sorted(meas)
    rows = [meas[k] for k in seqs]
    t = np.array([(_stamp_ns(m) - origin) * 1e-9 for m in rows])
    out: dict[str, np.ndarray] = {"seq": np.array(seqs, dtype=np.int64), "t_s": t}
    for f in MEASUREMENT_FIELDS:
        out[column(f)] = np.array([getattr(m, f) for m in rows], dtype=float)
    out["v_s_V"] = out["v_f_V"] + out["v_b_V"]
    out["v_d_V"] = out["v_f_V"] - out["v_b_V"]
    for topic, prefix in ((STATE_TRUE, "true_"), (STATE_ESTIMATE, "est_")):
        if topic in present:
            by = _first_by_seq(present[topic].messages)
            for f in STATE_NAMES:
                out[prefix + column(f)] = np.array(
                    [getattr(by[k], f) if k in by else np.nan for k in seqs], dtype=float)
    if VOLTAGES in present:
        by = _first_by_seq(present[VOLTAGES].messages)
        for f in ("v_s", "v_d"):
            out["cmd_" + column(f)] = np.array(
                [getattr(by[k], f) if k in by else np.nan for k in seqs], dtype=float)
    if REFERENCE in present:
        refs = present[REFERENCE].messages
        stamps = [(_stamp_ns(m) - origin) * 1e-9 for m in refs]
        for f in REFERENCE_FIELDS:
            out["ref_" + column(f)] = metrics.hold_reference(
                stamps, [getattr(m, f) for m in refs], t)
    return out


def _info(bag: Path, present, missing, origin: int, notes) -> dict[str, np.ndarray]:
    items = {"bag": str(Path(bag).resolve()), "label": label_of(bag),
             "time_origin_ns": str(origin),
             "topics": " ".join(t for t in TOPIC_TABLES if t in present),
             "missing": " ".join(missing),
             "messages": " ".join(f"{t}={len(s.messages)}" for t, s in present.items()),
             "repairs": " | ".join(notes)}
    return {"key": np.array(list(items), dtype=object),
            "value": np.array(list(items.values()), dtype=object)}


# -- the notebook API -------------------------------------------------------------------

def load_run(bag) -> dict[str, Any]:
    """Return the run's tables as pandas DataFrames (numpy record arrays without pandas).

    E.g. `run = load_run("runs/p3i"); run["samples"].plot(x="t_s",
    y="elevation_rate_rad_s")`; `design(run, "controller")` gives the gains in force as
    matrices."""
    tables = read_run(bag).tables
    try:
        import pandas as pd
    except ModuleNotFoundError:
        return {name: _records(t) for name, t in tables.items()}
    return {name: pd.DataFrame(t) for name, t in tables.items()}


def _records(table: dict[str, np.ndarray]) -> np.recarray:
    arrays = [a.astype(str) if a.dtype == object else a for a in table.values()]
    return np.rec.fromarrays(arrays, names=list(table))


def design(run: dict[str, Any], source: str = "controller", status: int = -1
           ) -> dict[str, np.ndarray]:
    """Return the matrices of one status in the `gains` table: the last, or the n-th."""
    gains = run.get("gains")
    if gains is None:
        raise KeyError("the run has no gains table (the bag lacks both status topics)")
    cols = {k: np.asarray(gains[k]) for k in ("source", "status", "name", "row", "col",
                                              "value")}
    mine = cols["source"] == source
    if not mine.any():
        raise KeyError(f"the run has no {source} status; it has "
                       f"{sorted(set(cols['source'].tolist()))}")
    statuses = sorted(set(cols["status"][mine].tolist()))
    chosen = statuses[status]
    sel = mine & (cols["status"] == chosen)
    out: dict[str, np.ndarray] = {}
    for name in dict.fromkeys(cols["name"][sel].tolist()):
        m = sel & (cols["name"] == name)
        r, c = cols["row"][m].astype(int), cols["col"][m].astype(int)
        a = np.zeros((r.max() + 1, c.max() + 1))
        a[r, c] = cols["value"][m].astype(float)
        out[name] = a
    return out
