"""An offline run as the bag `heli up --lockstep --record` writes of the same run.

The recorder's topics and connections, each message as the CDR bytes its node publishes,
stamped with the sim time the recorder would take it at (sample k's at t_k, the references
when the clock reached their sending time, the statuses at 0). The per-sample messages have
a fixed CDR layout and are packed per topic from numpy structured arrays; the statuses go
through rosbags' serializer. test_offline holds both to the nodes' bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from heli_common import topics
from heli_offline.engine import Flight
from heli_offline.graph import OFFLINE_RUN_ID
from heli_record.recording import Recording, TopicSelection

#: CDR little-endian encapsulation, then builtin_interfaces/Time and an empty frame_id.
_HEADER = [("encapsulation", "<u4"), ("sec", "<i4"), ("nanosec", "<u4"),
           ("frame_id_length", "<u4"), ("frame_id", "u1"), ("pad", "V3")]


def _layout(fields: list[tuple[str, str]]) -> np.dtype:
    """The header, the fields, then the run id (heli_common.runs) every one ends with."""
    return np.dtype(_HEADER + fields + [("run_id", "<u4")])


MEASUREMENT = _layout([("seq", "<u8")] + [(n, "<f8") for n in (
    "pitch", "elevation", "travel", "pitch_rate", "elevation_rate", "travel_rate", "v_f",
    "v_b")])
STATE = _layout([("seq", "<u8")] + [(n, "<f8") for n in (
    "pitch", "pitch_rate", "elevation", "elevation_rate", "travel", "travel_rate")])
VOLTAGES = _layout([("seq", "<u8"), ("v_s", "<f8"), ("v_d", "<f8")])  # then `controller`
REFERENCE = _layout([(n, "<f8") for n in ("pitch", "elevation_rate", "travel_rate",
                                          "elevation")])
#: 0x0001 big-endian: CDR_LE, options 0.
CDR_LE = int.from_bytes(b"\x00\x01\x00\x00", "little")
_FIXED = ("encapsulation", "sec", "nanosec", "frame_id_length", "frame_id", "pad", "run_id",
          "end")


def with_string(layout: np.dtype, name: str, text: str) -> np.dtype:
    """Append the CDR string field `name` holding text to layout (length with NUL, bytes, pad 4)."""
    n = len(text.encode()) + 1
    fields = [*layout.descr, (f"{name}_length", "<u4"), (name, f"S{n}")]
    end = -(layout.itemsize + 4 + n) % 4
    return np.dtype(fields + ([("end", f"V{end}")] if end else []))


def pack(layout: np.dtype, stamps_ns, values, seqs=None, run_id: int = OFFLINE_RUN_ID,
         strings: dict[str, str] | None = None) -> list[bytes]:
    """Return the CDR bytes of one message per row of values.

    Header stamped stamps_ns, then seq (if the layout has one), the float fields in order,
    run_id, and the string fields of with_string holding strings[name]."""
    n = len(stamps_ns)
    a = np.zeros(n, dtype=layout)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    a["encapsulation"] = CDR_LE
    a["sec"] = stamps // 1_000_000_000
    a["nanosec"] = stamps % 1_000_000_000
    a["frame_id_length"] = 1
    a["run_id"] = run_id
    strings = strings or {}
    for name, text in strings.items():
        a[f"{name}_length"] = len(text.encode()) + 1
        a[name] = text.encode()
    skip = {*_FIXED, *strings, *(f"{name}_length" for name in strings)}
    names = [f for f in layout.names if f not in skip]
    if seqs is not None:
        a["seq"] = np.asarray(seqs, dtype=np.uint64)
        names.remove("seq")
    v = np.asarray(values, dtype=float).reshape(n, len(names)) if n else np.zeros((0, 0))
    for i, name in enumerate(names):
        a[name] = v[:, i]
    raw = memoryview(a.tobytes())
    size = layout.itemsize
    return [raw[i * size:(i + 1) * size] for i in range(n)]


def _matrix(T, matrix):
    """heli_msgs/Matrix of a 2-D array (None: 0x0), as heli_common.interfaces makes it."""
    if matrix is None:
        return T["heli_msgs/msg/Matrix"](rows=0, cols=0, data=np.zeros(0))
    a = np.atleast_2d(np.asarray(matrix, dtype=float))
    return T["heli_msgs/msg/Matrix"](rows=a.shape[0], cols=a.shape[1],
                                     data=np.array(a.ravel().tolist(), dtype=float))


def _poles(poles):
    poles = [complex(p) for p in poles]
    return (np.array([p.real for p in poles], dtype=float),
            np.array([p.imag for p in poles], dtype=float))


def _padded(data) -> bytes:
    """CDR bytes padded with zeros to a multiple of 4, as the middleware sends them."""
    data = bytes(data)
    return data + bytes(-len(data) % 4)


def _header(T):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                    frame_id="")


def controller_status(typestore, report, state_source: str, run_id: int = 0,
                      node: str = "") -> bytes:
    """Return /heli/controller/status as controller `node` of run run_id fills it, stamped 0."""
    T = typestore.types
    re, im = _poles(report.poles)
    msg = T["heli_msgs/msg/ControllerStatus"](
        header=_header(T), mode=report.mode, state_source=state_source,
        k=_matrix(T, report.K), p=_matrix(T, report.P), q=_matrix(T, report.Q),
        r=_matrix(T, report.R), poles_real=re, poles_imag=im,
        controllability_rank=int(report.controllability_rank),
        k_pp=float(report.K_pp), k_pd=float(report.K_pd), k_rp=float(report.K_rp),
        rho=float(report.rho), k_ep=float(report.K_ep), k_ei=float(report.K_ei),
        k_ed=float(report.K_ed), v_s_star=float(report.V_s_star),
        anti_windup=report.anti_windup, run_id=int(run_id), node=node,
        run_since=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0))
    return _padded(typestore.serialize_cdr(msg, "heli_msgs/msg/ControllerStatus"))


def estimator_status(typestore, report) -> bytes:
    """/heli/estimator/status as the estimator node fills it (stamped 0)."""
    T = typestore.types
    re, im = _poles(report.poles)
    msg = T["heli_msgs/msg/EstimatorStatus"](
        header=_header(T), method=report.method, measured=list(report.measured),
        l=_matrix(T, report.L), poles_real=re, poles_imag=im,
        observability_rank=int(report.observability_rank),
        unobservable=list(report.unobservable), q=_matrix(T, report.Q),
        r=_matrix(T, report.R))
    return _padded(typestore.serialize_cdr(msg, "heli_msgs/msg/EstimatorStatus"))


def write(flight: Flight, output: Path, storage: str = "mcap",
          overwrite: bool = False) -> dict[str, int]:
    """Write the bag of a flight at output; return {topic: messages}. RecordError if it cannot."""
    rec = Recording(Path(output), storage, TopicSelection(), overwrite=overwrite)
    try:
        for topic, msgtype, _latched in rec.initial_topics():
            rec.connect(topic, msgtype)
        _write(rec, flight)
    finally:
        rec.close()
    return dict(rec.counts)


def _write(rec: Recording, flight: Flight) -> None:
    ts, seqs = flight.t_ns, range(flight.samples)
    per_sample = [(topics.MEASUREMENT, pack(MEASUREMENT, ts, flight.measured, seqs)),
                  (topics.STATE_TRUE, pack(STATE, ts, flight.truth, seqs))]
    if flight.estimates is not None:
        per_sample.append((topics.STATE_ESTIMATE, pack(STATE, ts, flight.estimates, seqs)))
    controller = "/" + flight.graph.controller.name
    per_sample.append((topics.VOLTAGES, pack(
        with_string(VOLTAGES, "controller", controller), ts, flight.voltages,
        seqs[:len(flight.voltages)], strings={"controller": controller})))
    refs = flight.references
    ref_bytes = pack(REFERENCE, [stamp for _, stamp, _ in refs], [r for _, _, r in refs])
    write, conns, counts = rec.writer.write, rec.connections, rec.counts
    statuses = [(topics.CONTROLLER_STATUS, controller_status(
        rec.typestore, flight.controller_status, flight.graph.controller.state_source,
        OFFLINE_RUN_ID, controller))]
    if flight.estimator_status is not None:
        statuses.append((topics.ESTIMATOR_STATUS,
                         estimator_status(rec.typestore, flight.estimator_status)))
    for topic, data in statuses:
        write(conns[topic], 0, data)
        counts[topic] += 1
    r = 0
    streams = [(conns[topic], topic, messages) for topic, messages in per_sample]
    ref_conn = conns[topics.REFERENCE]
    for k, t in enumerate(ts):
        while r < len(refs) and refs[r][0] <= t:
            write(ref_conn, refs[r][1], ref_bytes[r])  # its own stamp, as the recorder's
            r += 1
        for conn, _topic, messages in streams:
            if k < len(messages):
                write(conn, t, messages[k])
    counts[topics.REFERENCE] += r
    for _conn, topic, messages in streams:
        counts[topic] += len(messages)
