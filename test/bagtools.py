"""Helpers for tests that read bags: seq continuity and a bag read the way a machine
without the project reads it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap


def unique_seqs(messages) -> list[int]:
    """The seqs of a topic's messages, lockstep repeats folded."""
    return sorted({int(m.seq) for m in messages})


def gaps(seqs: list[int]) -> list[tuple[int, int]]:
    """(after, before) pairs where consecutive seqs are not consecutive numbers."""
    return [(a, b) for a, b in zip(seqs, seqs[1:]) if b != a + 1]


READER = textwrap.dedent('''
    import importlib.util, json, sys
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    assert importlib.util.find_spec("heli_msgs") is None, "heli_msgs importable"
    assert importlib.util.find_spec("heli_bag") is None, "heli_bag importable"
    out = {}
    with Reader(sys.argv[1]) as r:
        ts = get_typestore(Stores.EMPTY)
        types = {}
        for c in r.connections:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        ts.register(types)
        for c, t, raw in r.messages():
            m = ts.deserialize_cdr(raw, c.msgtype)
            e = out.setdefault(c.topic, {"type": c.msgtype, "n": 0, "seqs": [], "t": []})
            e["n"] += 1
            e["t"].append(t)
            if hasattr(m, "seq"):
                e["seqs"].append(int(m.seq))
    print(json.dumps(out))
''')


def read_without_project(bag) -> dict:
    """{topic: {type, n, seqs, t}} read in a clean interpreter (isolated mode, empty
    environment: no ROS, no workspace) with a typestore built only from the
    definitions in the bag."""
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
    proc = subprocess.run([sys.executable, "-I", "-c", READER, str(bag)], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def assert_loop_delay_recorded(bag, series, run_id=None) -> dict:
    """The bag's metadata holds its plant's last loop-delay figures (custom_data
    heli.loop_delay), those of the last /heli/loop_delay it recorded: every sample since
    the first answered counted, p50 <= p99 <= max, all finite and positive."""
    import json

    from heli_bag.bagio import custom_data

    figures = json.loads(custom_data(bag)["heli.loop_delay"])
    last = series["/heli/loop_delay"].messages[-1]
    assert figures["samples"] == last.samples and figures["answered"] == last.answered
    assert figures["max_s"] == last.max and figures["p99_s"] == last.p99
    assert 0 < figures["answered"] <= figures["samples"]
    assert 0 < figures["p50_s"] <= figures["p99_s"] <= figures["max_s"] < 1.0
    assert 0.0 < figures["deadline_met"] <= 1.0
    if run_id is not None:
        assert figures["run_id"] == run_id
    return figures
