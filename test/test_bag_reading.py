"""Reading a bag never writes it: `heli analyze`, `heli export` and `heli report` leave
every byte and every modification time of an intact bag and of one a killed recorder
cut short as they were, a read-only bag analyses, a cut bag reads up to its last
complete chunk, and only `heli bag repair` makes it whole where it is."""

from __future__ import annotations

import builtins
import hashlib
import json
import os
import shutil
import stat
import struct
from pathlib import Path

import pytest
from test_analyze import write_bag

from heli_bag import bagio


def snapshot(bag: Path) -> dict[str, tuple]:
    """Every entry of the bag: its bytes' digest (files), mode, size and mtime."""
    out = {}
    for entry in sorted([bag, *bag.rglob("*")]):
        st = entry.lstat()
        digest = hashlib.sha256(entry.read_bytes()).hexdigest() if entry.is_file() else None
        out[str(entry.relative_to(bag))] = (digest, st.st_mode, st.st_size, st.st_mtime_ns)
    return out


def chunk_ends(mcap: Path) -> list[int]:
    """The offsets just after each chunk and its message indexes, in file order."""
    data = mcap.read_bytes()
    pos, ends = 8, []
    while pos + 9 <= len(data):
        op, length = data[pos], struct.unpack("<Q", data[pos + 1:pos + 9])[0]
        if op not in (0x01, 0x06, 0x07):
            break
        pos += 9 + length
        if op == 0x06:
            ends.append(pos)
        elif op == 0x07 and ends:
            ends[-1] = pos
    return ends


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """{'intact': a closed bag, 'cut': the same bag as a recorder killed in the middle
    of writing its last chunk leaves it (no summary, no footer, half a chunk)}."""
    root = tmp_path_factory.mktemp("bags")
    intact = root / "intact"
    write_bag(intact)
    cut = root / "cut"
    shutil.copytree(intact, cut)
    mcap = next(cut.glob("*.mcap"))
    ends = chunk_ends(mcap)
    assert len(ends) >= 2, f"the synthetic bag has {len(ends)} chunk(s); the test needs 2"
    with open(mcap, "r+b") as f:
        f.truncate(ends[-2] + (ends[-1] - ends[-2]) // 2)
    return {"intact": intact, "cut": cut}


def verbs(bag: Path, out: Path) -> dict[str, list[str]]:
    return {"analyze": ["analyze", str(bag), "-o", str(out / "figs")],
            "export": ["export", str(bag), "-o", str(out / "tables")],
            "report": ["report", str(bag), "--no-identify", "-o", str(out / "report.html")]}


@pytest.mark.parametrize("kind", ["intact", "cut"])
@pytest.mark.parametrize("verb", ["analyze", "export", "report"])
def test_reading_a_bag_leaves_every_byte_and_mtime_of_it_as_it_was(bags, kind, verb,
                                                                   tmp_path, capsys):
    from heli_bringup.cli import main

    bag = bags[kind]
    before = snapshot(bag)
    assert main(verbs(bag, tmp_path)[verb]) == 0, capsys.readouterr()
    assert snapshot(bag) == before
    printed = capsys.readouterr().out
    if kind == "cut" and verb != "report":
        assert "no footer (writer killed); read up to its last complete chunk, file " \
            "untouched (heli bag repair makes it whole)" in printed, printed


def test_a_cut_bag_reads_up_to_its_last_complete_chunk_without_a_byte_written(
        bags, tmp_path, monkeypatch):
    import tempfile

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    cut = bags["cut"]
    before = snapshot(cut)
    whole, _ = bagio.read_bag(bags["intact"])
    got, notes = bagio.read_bag(cut)
    assert snapshot(cut) == before
    name = next(cut.glob("*.mcap")).name
    assert notes == [f"{name}: no footer (writer killed); read up to its last complete "
                     "chunk, file untouched"]
    seqs = [m.seq for m in got["/heli/measurement"].messages]
    every = [m.seq for m in whole["/heli/measurement"].messages]
    assert 0 < len(seqs) < len(every) and seqs == every[:len(seqs)]
    assert list(scratch.iterdir()) == []   # the copy it read is gone with the read


@pytest.fixture
def read_only(monkeypatch):
    """Make a bag read-only (chmod -R a-w); as root, whom mode bits do not stop, also
    refuse every open for writing under it, as the kernel refuses any other user."""
    made = []

    def make(bag: Path) -> Path:
        for entry in [*bag.rglob("*"), bag]:
            entry.chmod(entry.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
        made.append(bag)
        if os.geteuid() == 0:
            inside = lambda path: str(Path(os.fspath(path)).absolute()).startswith(  # noqa: E731
                str(bag.absolute()) + os.sep) if isinstance(path, (str, os.PathLike)) else False
            real_open, real_os_open = builtins.open, os.open

            def guarded_open(file, mode="r", *args, **kwargs):
                if inside(file) and any(c in mode for c in "wax+"):
                    raise PermissionError(13, "Permission denied", os.fspath(file))
                return real_open(file, mode, *args, **kwargs)

            def guarded_os_open(path, flags, *args, **kwargs):
                if inside(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT |
                                             os.O_TRUNC | os.O_APPEND):
                    raise PermissionError(13, "Permission denied", os.fspath(path))
                return real_os_open(path, flags, *args, **kwargs)

            monkeypatch.setattr(builtins, "open", guarded_open)
            monkeypatch.setattr(os, "open", guarded_os_open)
        return bag

    yield make
    for bag in made:
        for entry in [bag, *bag.rglob("*")]:
            entry.chmod(entry.stat().st_mode | stat.S_IWUSR)


@pytest.mark.parametrize("kind", ["intact", "cut"])
def test_a_read_only_bag_analyses(bags, kind, tmp_path, read_only, capsys):
    from heli_bringup.cli import main

    bag = tmp_path / "bag"
    shutil.copytree(bags[kind], bag)
    read_only(bag)
    with pytest.raises(PermissionError):   # the guard holds, for root too
        open(next(bag.glob("*.mcap")), "r+b")
    before = snapshot(bag)
    assert main(["analyze", str(bag), "-o", str(tmp_path / "figs")]) == 0, capsys.readouterr()
    assert (tmp_path / "figs" / "references.png").stat().st_size > 10_000
    assert snapshot(bag) == before


def test_heli_bag_repair_makes_a_cut_bag_whole_where_it_is(bags, tmp_path, capsys):
    from rosbags.rosbag2 import Reader, ReaderError

    from heli_bringup.cli import main

    bag = tmp_path / "bag"
    shutil.copytree(bags["cut"], bag)
    with pytest.raises(ReaderError):     # plain rosbags cannot read it as it is
        with Reader(bag) as r:
            list(r.messages())
    (bag / "metadata.yaml").unlink()     # and a power loss took the metadata
    read_before, _ = bagio.read_bag(bag)
    mcap = next(bag.glob("*.mcap"))
    assert main(["bag", "repair", str(bag)]) == 0
    printed = capsys.readouterr().out
    assert f"{mcap.name}: no footer (writer killed); cut after the last complete chunk" \
        in printed
    assert f"metadata.yaml missing; rebuilt from {mcap.name}" in printed
    assert bagio.mcap_cut_at(mcap) is None and not bagio.damage(bag)
    with Reader(bag) as r:               # whole: plain rosbags reads it, in place
        store = bagio.bag_typestore(r.connections)
        seqs = [store.deserialize_cdr(raw, c.msgtype).seq
                for c, _, raw in r.messages() if c.topic == "/heli/measurement"]
    assert seqs == [m.seq for m in read_before["/heli/measurement"].messages]
    assert bagio.read_bag(bag)[1] == []
    before = snapshot(bag)
    assert main(["bag", "repair", str(bag)]) == 0
    assert "whole; nothing to repair" in capsys.readouterr().out
    assert snapshot(bag) == before       # a whole bag is not even opened for writing
    assert main(["bag", "repair", str(bag), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"bag": str(bag), "whole": True,
                                                   "repaired": []}


def test_heli_bag_repair_refuses_what_is_not_a_bag_by_name(tmp_path, capsys):
    from heli_bringup.cli import main

    assert main(["bag", "repair", str(tmp_path / "nothing")]) == 2
    assert "is not a bag directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["bag", "repair", str(tmp_path / "empty")]) == 1
    assert "neither a readable metadata.yaml nor a .mcap/.db3 file" in capsys.readouterr().err


def test_the_recorder_fsyncs_the_bag_directory_s_parent_when_it_creates_the_bag(
        tmp_path, monkeypatch):
    """Else a power loss right after the start can leave no bag directory at all, its
    fsync'd metadata.yaml with it."""
    from heli_record.recording import Recording, TopicSelection

    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    rec = Recording(tmp_path / "runs" / "bag", "mcap", TopicSelection.from_parameter([]))
    bag, runs = str(tmp_path / "runs" / "bag"), str(tmp_path / "runs")
    assert bag in synced and runs in synced and str(tmp_path) in synced
    assert synced.index(runs) > synced.index(bag)   # once the bag's entry is in it
    rec.close()


def test_a_sqlite_bag_left_mid_transaction_reads_its_committed_messages_untouched(tmp_path):
    """A kill mid-commit leaves a hot journal and pages of the open transaction in the
    file: the reader rolls back a copy; the bag's files stay as they are until repair."""
    import subprocess
    import sys

    ts = bagio.project_typestore()
    M, H, T = (ts.types[t] for t in ("heli_msgs/msg/Measurement", "std_msgs/msg/Header",
                                     "builtin_interfaces/msg/Time"))
    bag = tmp_path / "bag"
    w = bagio.BagWriter(bag, "sqlite3")
    w.open()
    c = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
    for k in range(100):
        w.write(c, k * 2_000_000, ts.serialize_cdr(M(H(T(0, k), ""), k, *[0.0] * 8, 1),
                                                   "heli_msgs/msg/Measurement"))
    w.close()
    db3 = next(bag.glob("*.db3"))
    # A writer killed with its transaction open and spilled to the file.
    subprocess.run([sys.executable, "-c", f"""
import os, sqlite3
conn = sqlite3.connect({str(db3)!r})
conn.execute("PRAGMA cache_size=1")
conn.execute("BEGIN")
row = conn.execute("SELECT topic_id, timestamp, data FROM messages LIMIT 1").fetchone()
for k in range(5000):
    conn.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                 (row[0], 10**12 + k, row[2]))
os._exit(0)
"""], check=True, timeout=60)
    journal = db3.with_name(db3.name + "-journal")
    assert journal.stat().st_size > 0, "the test's writer left no hot journal"
    import sqlite3

    raw = sqlite3.connect(f"file:{db3}?immutable=1", uri=True)   # as rosbags opens it
    try:
        seen = raw.execute("SELECT COUNT(*) FROM messages").fetchone()[0]
    except sqlite3.DatabaseError:
        seen = None     # malformed: as bad
    raw.close()
    assert seen != 100, "the open transaction never reached the file: nothing to show"
    before = snapshot(bag)
    series, notes = bagio.read_bag(bag)
    assert [m.seq for m in series["/heli/measurement"].messages] == list(range(100))
    assert notes == [f"{db3.name}: a transaction the writer left open; read without it, "
                     "file untouched"]
    assert snapshot(bag) == before
    assert bagio.repair(bag) == [f"{db3.name}: a transaction the writer left open; "
                                 "rolled back"]
    assert not journal.exists() or journal.stat().st_size == 0
    assert [m.seq for m in bagio.read_bag(bag)[0]["/heli/measurement"].messages] == \
        list(range(100))
