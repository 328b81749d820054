"""Two bags compared message by message: same topics, same messages in the same order.

The same CDR bytes, or else the same fields (floats bit for bit) but those ignored. Receive
stamps are the recorder's: on the wall clock they differ between identical runs. Lockstep
repeats (a sample re-sent and answered again with the same bytes) differ too: consecutive
identical messages on a topic count once. The run id is drawn per run, so it is ignored by
default, and a bag recorded before the field existed compares equal to one with it.
"""

from __future__ import annotations

import dataclasses
import struct
from dataclasses import dataclass
from pathlib import Path

#: Fields ignored by default: the run id differs between any two runs.
IGNORED = ("run_id",)


@dataclass(frozen=True)
class TopicDifference:
    """How one topic differs: message counts (repeats collapsed), first differing index or None."""

    topic: str
    count_a: int
    count_b: int
    first_difference: int | None

    def __str__(self) -> str:
        at = ("" if self.first_difference is None
              else f", first different message #{self.first_difference}")
        return f"{self.topic}: {self.count_a} vs {self.count_b} messages{at}"


@dataclass
class _Topic:
    msgtype: str
    messages: list[bytes]
    stamps: list[int] = dataclasses.field(default_factory=list)  # the bag's, ns


def _read(path: str | Path, skip: tuple[str, ...]):
    """Return ({topic: _Topic} in time order, repeats collapsed; the bag's typestore)."""
    from rosbags.rosbag2 import Reader

    from heli_bag.bagio import bag_typestore, readable

    out: dict[str, _Topic] = {}
    with readable(Path(path)) as (view, _notes), Reader(view) as reader:
        typestore = bag_typestore(reader.connections)
        for conn, t, raw in reader.messages():
            if conn.topic in skip:
                continue
            data = bytes(raw)
            topic = out.setdefault(conn.topic, _Topic(conn.msgtype, []))
            if not topic.messages or topic.messages[-1] != data:
                topic.messages.append(data)
                topic.stamps.append(t)
    return out, typestore


def messages_by_topic(path: str | Path, skip: tuple[str, ...] = ()) -> dict[str, list[bytes]]:
    """{topic: [CDR bytes, ...]} of a bag in time order, consecutive repeats collapsed."""
    topics, _ = _read(path, skip)
    return {name: t.messages for name, t in topics.items()}


def _fields(value, ignore: tuple[str, ...]):
    """Return a message's fields but the ignored ones as tuples, floats as bits (-0.0 != 0.0)."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if dataclasses.is_dataclass(value):
        return tuple((f.name, _fields(getattr(value, f.name), ignore))
                     for f in dataclasses.fields(value) if f.name not in ignore)
    if isinstance(value, (list, tuple)):
        return tuple(_fields(v, ignore) for v in value)
    if hasattr(value, "tolist"):  # numpy arrays of numbers
        return _fields(value.tolist(), ignore)
    return value


def compare_bags(a: str | Path, b: str | Path, skip: tuple[str, ...] = (),
                 ignore: tuple[str, ...] = IGNORED,
                 stamps: bool = False) -> list[TopicDifference]:
    """Return the topics on which bags a and b differ (empty: the same messages).

    Fields named in ignore are not compared; with stamps, each message's bag stamp is (two
    lockstep bags, or a lockstep bag and heli sim's: on sim time the stamps are the
    messages' own)."""
    A, store_a = _read(a, skip)
    B, store_b = _read(b, skip)
    out = []
    for topic in sorted(set(A) | set(B)):
        x = A.get(topic, _Topic("", []))
        y = B.get(topic, _Topic("", []))
        first = None
        for i, (p, q) in enumerate(zip(x.messages, y.messages)):
            if stamps and x.stamps[i] != y.stamps[i]:
                first = i
                break
            if p == q:
                continue
            if _fields(store_a.deserialize_cdr(p, x.msgtype), ignore) != _fields(
                    store_b.deserialize_cdr(q, y.msgtype), ignore):
                first = i
                break
        if first is not None or len(x.messages) != len(y.messages):
            out.append(TopicDifference(topic, len(x.messages), len(y.messages), first))
    return out
