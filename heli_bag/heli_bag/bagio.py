"""Bag files for heli on `rosbags` alone (no rclpy): writing, the type store, reading.

SIGKILL safety. rosbags' writers keep everything until close(): the MCAP writer holds the
current chunk (up to 1 MiB) and writes the summary and footer, without which no reader opens
the file, only at close; the SQLite3 writer commits only at close; metadata.yaml is written
last. BagWriter adds `checkpoint()`, which the recorder calls every checkpoint_period:
- MCAP: the pending chunk is written, then a complete summary and footer, flushed and
  fsync'd; the next chunk overwrites that summary (the file is one ordinary MCAP file at
  every checkpoint);
- SQLite3: the transaction is committed (synchronous=FULL);
- metadata.yaml is rewritten atomically with the counts so far.
So a kill loses at most what came since the last checkpoint, and so does a power loss
(with background_sync, whose fsyncs follow moments later: since the one before). A kill during
the few microseconds a checkpoint writes an MCAP file leaves a file with no footer, and a
power loss can leave metadata.yaml missing, empty or cut.

Reading never writes. A bag a killed recorder left is read through `readable()`: a temporary
directory of symbolic links to the bag's whole files, an MCAP file without a footer copied
up to its last complete chunk with a footer after it, metadata.yaml rebuilt from the storage
file. Only `repair()` (`heli bag repair RUN`) makes such a bag whole where it is.
"""

from __future__ import annotations

import os
import queue
import shutil
import struct
import tempfile
import threading
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    ConnectionExtRosbag2,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import (
    McapWriter,
    PendingChunk,
    write_record,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_VERSION = 9
#: read_bag reports its progress every this many messages.
PROGRESS_EVERY = 2000
#: A QoS duration that is not set (RMW_DURATION_INFINITE), ns.
INFINITE_NS = 2**63 - 1


class BagError(RuntimeError):
    """A bag that cannot be written or read; the message names the path."""


# -- types ------------------------------------------------------------------------------

def msg_files(package: str) -> list[Path]:
    """The installed .msg files of a package (share/<package>/msg/*.msg)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError):
        return []
    return sorted((share / "msg").glob("*.msg"))


def register_msg_files(typestore, files: Iterable[Path], package: str) -> list[str]:
    """Register .msg files of one package in a rosbags typestore; returns the type names."""
    types: dict[str, Any] = {}
    for f in files:
        types.update(get_types_from_msg(Path(f).read_text(), f"{package}/msg/{Path(f).stem}"))
    typestore.register(types)
    return sorted(types)


def project_typestore(packages: Iterable[str] = ("heli_msgs",)):
    """Return a Jazzy typestore with the packages' .msg files: what the recorder writes in bags."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for package in packages:
        files = msg_files(package)
        if not files:
            raise BagError(f"no .msg files of {package!r} found in the ament index "
                           "(share/<package>/msg); is the workspace sourced?")
        register_msg_files(typestore, files, package)
    return typestore


def bag_typestore(connections) -> Any:
    """Return a fresh typestore of exactly the bag's definitions: it reads without the project."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl

    typestore = get_typestore(Stores.EMPTY)
    types: dict[str, Any] = {}
    for conn in connections:
        if conn.msgdef.format == MessageDefinitionFormat.MSG:
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        elif conn.msgdef.format == MessageDefinitionFormat.IDL:
            types.update(get_types_from_idl(conn.msgdef.data))
    typestore.register(types)
    return typestore


# -- QoS --------------------------------------------------------------------------------

def qos(history: str, depth: int, reliability: str, durability: str, *,
        deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
        liveliness: str = "AUTOMATIC", liveliness_lease_duration_ns: int = INFINITE_NS,
        avoid_ros_namespace_conventions: bool = False) -> Qos:
    """Return a publisher's QoS profile as rosbag2 records it in offered_qos_profiles.

    Policies by rclpy's names (e.g. "KEEP_LAST", "TRANSIENT_LOCAL"; an unknown one is
    "unknown"), durations in ns (2^63 - 1: not set)."""
    def policy(enum, name):
        return enum.__members__.get(str(name).upper(), enum.UNKNOWN)

    def time(ns: int) -> QosTime:
        return QosTime(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)

    return Qos(policy(QosHistory, history), int(depth), policy(QosReliability, reliability),
               policy(QosDurability, durability), time(deadline_ns), time(lifespan_ns),
               policy(QosLiveliness, liveliness), time(liveliness_lease_duration_ns),
               bool(avoid_ros_namespace_conventions))


def qos_as_dicts(profiles: Iterable[Qos]) -> list[dict]:
    """Return the profiles as metadata.yaml (rosbag2 version 9) writes them."""
    return dump_qos_v9(list(profiles))


def _qos_text(profiles: list[Qos]) -> str:
    """Return the profiles as a storage file's offered_qos_profiles YAML, as rosbags writes it."""
    import yaml

    return yaml.safe_dump(dump_qos_v9(profiles), default_flow_style=False,
                          sort_keys=False).strip()


# -- writing ------------------------------------------------------------------------------

class BackgroundSync:
    """Calls run in order on a thread of their own: what makes a checkpoint durable
    (fsync, which releases the GIL) off the thread that writes the bag, so a recorder
    in the plant's process never holds the loop up. A call's error is raised by the
    next check() or close()."""

    def __init__(self) -> None:
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self.error: OSError | None = None
        self._thread = threading.Thread(target=self._run, name="bag-sync", daemon=True)
        self._thread.start()

    def submit(self, fn: Callable, *args) -> None:
        self._calls.put((fn, args))

    def fsync(self, fd: int) -> None:
        self.submit(os.fsync, fd)

    def check(self) -> None:
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def close(self) -> None:
        """Every call made, then the thread ended; a call's error raised."""
        self._calls.put(None)
        self._thread.join()
        self.check()

    def _run(self) -> None:
        while (call := self._calls.get()) is not None:
            fn, args = call
            try:
                fn(*args)
            except OSError as err:
                self.error = self.error or err


class _KeepOpen:
    """The MCAP file during a checkpoint: close() only cuts off a stale summary, and flushes."""

    def __init__(self, f):
        self._f = f

    def __getattr__(self, name):
        return getattr(self._f, name)

    def close(self) -> None:
        self._f.truncate()
        self._f.flush()


class CheckpointMcapWriter(McapWriter):
    """rosbags' MCAP storage plus checkpoint() and offer_qos() (in the channel record).

    After a checkpoint the file position is back at the end of the data: the next chunk
    first cuts the old summary off (so no chunk is written over stale bytes) and a repair
    only has to find the last complete record."""

    _checkpointed = False

    def close_chunk(self) -> None:
        """rosbags' McapWriter.close_chunk, byte for byte, with each channel's message
        index packed in one call (the per-message writes cost the writer ~2.4 us a
        message, in the recorder's thread), after cutting off an older summary."""
        self.bio.truncate()
        chunk = self.chunk
        rec = BytesIO()
        write_uint64(rec, chunk.message_start_time)
        write_uint64(rec, chunk.message_end_time)
        write_uint64(rec, chunk.bio.tell())
        write_uint32(rec, 0)
        compressed = self.compressor(chunk.bio.getvalue())
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        write_record(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()
        offsets: list[tuple[int, int]] = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            rec = BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, len(msgs) * 16)
            rec.write(struct.pack(f"<{2 * len(msgs)}Q", *(v for pair in msgs for v in pair)))
            write_record(self.bio, 0x07, rec)
        rec = BytesIO()
        write_uint64(rec, chunk.message_start_time)
        write_uint64(rec, chunk.message_end_time)
        write_uint64(rec, chunk_start)
        write_uint64(rec, chunk_end - chunk_start)
        write_uint32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            write_uint16(rec, cid)
            write_uint64(rec, offset)
        write_uint64(rec, self.bio.tell() - chunk_end)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        write_uint64(rec, chunk.bio.tell())
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def offer_qos(self, connection_id: int, text: str) -> None:
        metadata = BytesIO()
        write_string(metadata, "offered_qos_profiles")
        write_string(metadata, text)
        self.channels = [c._replace(metadata=metadata.getvalue()) if c.id == connection_id
                         else c for c in self.channels]

    def checkpoint(self, version: int, metadata: str,
                   sync: Callable[[int], None] | None = None) -> None:
        """sync: what makes the file durable (os.fsync if None)."""
        if self._checkpointed and not self.chunk.bio.tell():
            return  # nothing new since the last checkpoint
        self._finish(version, metadata)
        (sync or os.fsync)(self.bio.fileno())
        self._checkpointed = True

    def close(self, version: int, metadata: str) -> None:
        self._finish(version, metadata)
        os.fsync(self.bio.fileno())
        self.bio.close()

    def _finish(self, version: int, metadata: str) -> None:
        """Write the pending chunk, then rosbags' summary and footer; leave the position at the
        data."""
        if self.chunk.bio.tell():
            self.close_chunk()
        end_of_data = self.bio.tell()
        real, self.bio = self.bio, _KeepOpen(self.bio)
        try:
            McapWriter.close(self, version, metadata)
        finally:
            self.bio = real
        self.bio.seek(end_of_data)


class CheckpointSqlite3Writer(Sqlite3Writer):
    """rosbags' SQLite3 storage plus a durable checkpoint() commit and offer_qos().

    synchronous=FULL is SQLite's default, set so that it stays so."""

    def __init__(self, path, compression):
        super().__init__(path, compression)
        self.conn.execute("PRAGMA synchronous=FULL")

    def checkpoint(self, version: int, metadata: str,
                   sync: Callable[[int], None] | None = None) -> None:
        self.conn.commit()  # SQLite syncs within its commit

    def offer_qos(self, connection_id: int, text: str) -> None:
        self.cursor.execute("UPDATE topics SET offered_qos_profiles = ? WHERE id = ?",
                            (text, connection_id))


class BagWriter(Writer):
    """rosbags' rosbag2 Writer whose bag reads at every checkpoint (see module doc)."""

    STORAGE_PLUGINS = {
        StoragePlugin.SQLITE3: CheckpointSqlite3Writer,
        StoragePlugin.MCAP: CheckpointMcapWriter,
    }

    def __init__(self, path, storage: str = "mcap", background_sync: bool = False):
        """background_sync: a checkpoint's fsyncs and metadata.yaml are made durable on
        a thread of their own (BackgroundSync), moments after checkpoint() returns."""
        if storage not in STORAGES:
            raise BagError(f"storage={storage!r} must be one of {sorted(STORAGES)}")
        super().__init__(path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        self._sync = BackgroundSync() if background_sync else None

    def open(self) -> None:
        """Create the bag directory and metadata.yaml durably: each new directory's parent
        fsync'd."""
        created = []
        for directory in (self.path, *self.path.parents):
            if directory.exists():
                break
            created.append(directory)
        super().open()
        self.write_metadata()
        for directory in created:
            _fsync_directory(directory.parent)

    def write(self, connection, timestamp: int, data) -> None:
        """Writer.write without its per-message checks: the recorder's hot path, to its own
        connections."""
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp

    def offer_qos(self, connection, profiles: Iterable[Qos]) -> None:
        """Record the QoS profiles the topic's publishers offer.

        In metadata.yaml from the next checkpoint on, and in an MCAP file's channel record.
        rosbag2's player offers them again on playback (a transient-local topic stays
        transient-local)."""
        profiles = list(profiles)
        offered = connection.ext.offered_qos_profiles
        if offered == profiles:
            return
        offered[:] = profiles  # the connection's own list: rosbags' close() writes it too
        self.storage.offer_qos(connection.id, _qos_text(profiles))

    def checkpoint(self) -> None:
        """Make everything written so far durable against a kill of this process."""
        assert self.storage is not None
        meta = self.metadata()
        summary = _yaml(meta["rosbag2_bagfile_information"]).strip()
        if self._sync is None:
            self.storage.checkpoint(self.version, summary)
            _write_atomic(self.metapath, _yaml(meta))  # and the directory: the new entry
            return
        self._sync.check()
        self.storage.checkpoint(self.version, summary, sync=self._sync.fsync)
        self._sync.submit(_write_atomic, self.metapath, _yaml(meta))

    def close(self) -> None:
        """The pending syncs done, then rosbags' close; a sync's error raised after."""
        error = None
        if self._sync is not None:
            sync, self._sync = self._sync, None
            try:
                sync.close()
            except OSError as err:
                error = err
        super().close()
        if error is not None:
            raise error

    def metadata(self) -> dict:
        duration = max(0, self.max_timestamp - self.min_timestamp)
        start = self.min_timestamp if self.counts and any(self.counts.values()) else 0
        name = self.storage.path.name if self.storage else \
            f"{self.path.name}.{'mcap' if self.storage_plugin == StoragePlugin.MCAP else 'db3'}"
        return bag_metadata(self.storage_plugin.name.lower(), name, start, duration, [
            (c.topic, c.msgtype, c.digest, c.ext, self.counts[c.id]) for c in self.connections
            if isinstance(c.ext, ConnectionExtRosbag2)], self.custom_data)

    def write_metadata(self) -> None:
        _write_atomic(self.metapath, _yaml(self.metadata()))


#: What metadata.yaml cut short (a kill or power loss mid-write) lacks.
REQUIRED_METADATA = {"storage_identifier", "relative_file_paths", "topics_with_message_count",
                     "files"}


def _bag_information(bag: Path) -> dict | None:
    """Return metadata.yaml's rosbag2_bagfile_information; None if missing, empty, cut or
    foreign."""
    import yaml

    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text("utf8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    info = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    if not (isinstance(info, dict) and REQUIRED_METADATA <= info.keys()):
        return None
    return info


def custom_data(bag) -> dict[str, str]:
    """Return the custom_data of a bag directory's metadata.yaml ({} if none or unreadable)."""
    path = Path(bag)
    info = _bag_information(path) if path.is_dir() else None
    data = info.get("custom_data") if info is not None else None
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _metadata_files(bag: Path) -> list[str] | None:
    """Return the storage files metadata.yaml names; None if missing, empty, cut or foreign."""
    info = _bag_information(bag)
    if info is None:
        return None
    files = info["relative_file_paths"]
    if not (isinstance(files, list) and files and all(isinstance(f, str) for f in files)):
        return None
    return files


def remove_bag(path: Path) -> None:
    """Delete a bag: a directory whose metadata.yaml names exactly the storage files in it.

    Besides it, only its temporary copy and SQLite's journals may be there. Anything else
    raises BagError and stays untouched."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{str(path)!r} exists and is not a bag directory; not deleting it")
    entries = sorted(e.name for e in path.iterdir())
    files = _metadata_files(path)
    if files is None:
        raise BagError(f"{str(path)!r} exists and is not a bag (no readable rosbag2 "
                       f"metadata.yaml; holds {entries[:5]}); not deleting it")
    named = set(files) | {"metadata.yaml"}
    allowed = named | {"metadata.yaml.tmp"} | {
        f + j for f in files if f.endswith(".db3") for j in ("-journal", "-wal", "-shm")}
    others = [e for e in entries if e not in allowed or not (path / e).is_file()]
    missing = sorted(named - set(entries))
    if others or missing:
        raise BagError(f"{str(path)!r} exists and is not a bag its metadata.yaml describes ("
                       + (f"also holds {others[:5]}" if others else "")
                       + ("; " if others and missing else "")
                       + (f"lacks {missing}" if missing else "") + "); not deleting it")
    shutil.rmtree(path)


def bag_metadata(storage_id: str, file_name: str, start: int, duration: int,
                 topics: list[tuple], custom_data: dict | None = None) -> dict:
    """metadata.yaml content (rosbag2 version 9) for one storage file."""
    count = sum(t[4] for t in topics)
    return {"rosbag2_bagfile_information": {
        "version": BAG_VERSION,
        "storage_identifier": storage_id,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [{
            "topic_metadata": {
                "name": topic, "type": msgtype,
                "serialization_format": ext.serialization_format,
                "offered_qos_profiles": dump_qos_v9(ext.offered_qos_profiles),
                "type_description_hash": digest,
            },
            "message_count": n,
        } for topic, msgtype, digest, ext, n in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": custom_data or None,
        "ros_distro": "rosbags",
    }}


def _yaml(data) -> str:
    # PyYAML's C dumper: ruamel (what rosbags uses) costs ~10 ms a checkpoint.
    import yaml

    return yaml.dump(data, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper),
                     default_flow_style=False, sort_keys=False)


def _write_atomic(path: Path, text: str) -> None:
    """Write text to path atomically and durably (temporary file fsync'd, renamed, dir fsync'd)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)
    _fsync_directory(path.parent)


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# -- repair -------------------------------------------------------------------------------

#: What ends the data of an MCAP file whose writer was killed: DataEnd, then a footer
#: without summary (readers then scan the chunks), then the magic.
MCAP_END = (b"\x0f" + struct.pack("<Q", 4) + struct.pack("<I", 0)
            + b"\x02" + struct.pack("<Q", 20) + struct.pack("<QQI", 0, 0, 0) + MCAP_MAGIC)


def _mcap_footer_ok(f) -> bool:
    f.seek(0, 2)
    if f.tell() < 8 + 37:
        return False
    f.seek(-37, 2)
    tail = f.read(37)
    return tail[:1] == b"\x02" and tail[-8:] == MCAP_MAGIC


def mcap_cut_at(path: Path) -> int | None:
    """Return where an MCAP file's last complete chunk and its indexes end; None if it is whole."""
    with open(path, "rb") as f:
        if _mcap_footer_ok(f):
            return None
        size = f.tell()
        f.seek(0)
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic)")
        good = f.tell()
        # The data section: header, then chunks each followed by its message indexes.
        # Anything else (a summary's first record, or bytes cut short) ends it.
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = head[0], struct.unpack("<Q", head[1:])[0]
            if op not in (0x01, 0x06, 0x07) or f.tell() + length > size:
                break
            f.seek(length, 1)
            good = f.tell()
    return good


def repair_mcap(path: Path) -> bool:
    """Make a killed writer's MCAP file whole: cut after its last chunk, append MCAP_END.

    Returns whether the file changed; a whole file is opened read-only and left untouched."""
    good = mcap_cut_at(path)
    if good is None:
        return False
    with open(path, "r+b") as f:
        f.truncate(good)
        f.seek(good)
        f.write(MCAP_END)
        f.flush()
        os.fsync(f.fileno())
    return True


def _copy_cut(src: Path, dst: Path, good: int) -> None:
    """dst: the first `good` bytes of the MCAP file src, then MCAP_END."""
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        left = good
        while left:
            data = fin.read(min(left, 1 << 20))
            if not data:
                raise BagError(f"{src}: shorter than its {good} bytes of chunks while read")
            fout.write(data)
            left -= len(data)
        fout.write(MCAP_END)


def _hot_journal(db3: Path) -> bool:
    journal = db3.with_name(db3.name + "-journal")
    return journal.is_file() and journal.stat().st_size > 0


@dataclass(frozen=True)
class Damage:
    """What a killed recorder left in a bag directory, found without writing a byte.

    MCAP files without a footer (name: offset after the last complete chunk), SQLite files
    with a hot journal, and why metadata.yaml needs rebuilding ('' if it doesn't)."""

    cut: dict[str, int]
    journals: list[str]
    metadata: str
    storage: Path | None   # the file a rebuilt metadata.yaml describes

    def notes(self, done: bool) -> list[str]:
        """One line per fault: what a repair did (done) or how a reader reads it."""
        out = [f"{name}: no footer (writer killed); "
               + ("cut after the last complete chunk" if done else
                  "read up to its last complete chunk, file untouched") for name in self.cut]
        out += [f"{name}: a transaction the writer left open; "
                + ("rolled back" if done else "read without it, file untouched")
                for name in self.journals]
        if self.metadata:
            out.append(f"metadata.yaml {self.metadata}; "
                       + (f"rebuilt from {self.storage.name}" if done else
                          f"read from {self.storage.name}, file untouched"))
        return out

    def __bool__(self) -> bool:
        return bool(self.cut or self.journals or self.metadata)


def damage(bag: Path) -> Damage:
    """The faults of a bag directory that a reader must work around (see Damage)."""
    bag = Path(bag)
    mcaps = sorted(bag.glob("*.mcap"))
    cut = {m.name: good for m in mcaps if (good := mcap_cut_at(m)) is not None}
    journals = [d.name for d in sorted(bag.glob("*.db3")) if _hot_journal(d)]
    meta = bag / "metadata.yaml"
    named = _metadata_files(bag)
    why, storage = "", None
    if named is None or not all((bag / f).is_file() for f in named):
        files = mcaps or sorted(bag.glob("*.db3"))
        if not files:
            raise BagError(f"{bag}: neither a readable metadata.yaml nor a .mcap/.db3 file")
        why = ("missing" if not meta.exists() else "empty" if meta.stat().st_size == 0
               else "cut or unreadable" if named is None else "naming files not there")
        storage = files[0]
    return Damage(cut, journals, why, storage)


def repair(bag: Path) -> list[str]:
    """Make a bag a killed recorder left whole where it is; return what was done ([] if whole).

    MCAP files cut after the last complete chunk, open SQLite transactions rolled back,
    metadata.yaml rebuilt."""
    import sqlite3

    bag = Path(bag)
    found = damage(bag)
    for name in found.cut:
        repair_mcap(bag / name)
    for name in found.journals:
        with sqlite3.connect(bag / name) as conn:  # SQLite rolls the hot journal back
            conn.execute("PRAGMA quick_check").fetchall()
        conn.close()
    if found.metadata:
        _rebuild_metadata(bag, found.storage)
    return found.notes(done=True)


@contextmanager
def readable(bag) -> Iterator[tuple[Path, list[str]]]:
    """Yield (path to read, notes): the bag when whole, else a temporary whole view of it.

    The view is removed on exit. Never writes in the bag: a read-only bag, or one being
    recorded, reads as it is."""
    import sqlite3

    bag = Path(bag)
    if not bag.is_dir():
        yield bag, []
        return
    found = damage(bag)
    if not found:
        yield bag, []
        return
    with tempfile.TemporaryDirectory(prefix="heli-bag-") as tmp:
        view = Path(tmp)
        for entry in bag.iterdir():
            if entry.name == "metadata.yaml" and found.metadata:
                continue
            if entry.name in found.cut:
                _copy_cut(entry, view / entry.name, found.cut[entry.name])
            elif entry.name in found.journals or entry.name.removesuffix("-journal") in \
                    found.journals:
                shutil.copyfile(entry, view / entry.name)
            else:
                (view / entry.name).symlink_to(entry.resolve())
        for name in found.journals:   # the copy rolls back, the bag's file stays
            with sqlite3.connect(view / name) as conn:
                conn.execute("PRAGMA quick_check").fetchall()
            conn.close()
        if found.metadata:
            _rebuild_metadata(view, view / found.storage.name)
        yield view, found.notes(done=False)


def _rebuild_metadata(bag: Path, storage_file: Path) -> None:
    with Reader(storage_file) as r:
        topics = [(c.topic, c.msgtype, c.digest, c.ext, c.msgcount) for c in r.connections]
        start = r.start_time if r.message_count else 0
        duration = r.duration if r.message_count else 0
    storage_id = "mcap" if storage_file.suffix == ".mcap" else "sqlite3"
    _write_atomic(bag / "metadata.yaml",
                  _yaml(bag_metadata(storage_id, storage_file.name, start, duration, topics)))


# -- reading ------------------------------------------------------------------------------

@dataclass
class Series:
    """One topic's decoded messages: receive times (ns), messages, offered QoS ([] if unknown)."""

    topic: str
    msgtype: str
    times: list[int]
    messages: list[Any]
    offered_qos: list[dict] = field(default_factory=list)


def read_bag(path, topics: Iterable[str] | None = None,
             progress: Callable[[int, int], None] | None = None
             ) -> tuple[dict[str, Series], list[str]]:
    """Read {topic: Series} of a bag with the definitions it carries, and notes on its damage.

    All topics, or those named that it has; a bag a killed recorder left is read around
    without writing (readable()). `progress(done, total)` is called every PROGRESS_EVERY
    messages and at the end (total: the messages of those topics the bag's index counts)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    wanted = None if topics is None else set(topics)
    out: dict[str, Series] = {}
    try:  # a file or directory that is no bag: rosbags says why
        with readable(path) as (view, notes), Reader(view) as reader:
            typestore = bag_typestore(reader.connections)
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for c in conns:
                series = out.setdefault(c.topic, Series(c.topic, c.msgtype, [], []))
                if isinstance(c.ext, ConnectionExtRosbag2) and not series.offered_qos:
                    series.offered_qos = qos_as_dicts(c.ext.offered_qos_profiles)
            total = sum(c.msgcount for c in conns)
            done = 0
            for conn, t, raw in reader.messages(connections=conns) if conns else ():
                s = out[conn.topic]
                s.times.append(t)
                s.messages.append(typestore.deserialize_cdr(raw, conn.msgtype))
                done += 1
                if progress is not None and done % PROGRESS_EVERY == 0:
                    progress(done, total)
            if progress is not None:
                progress(done, max(total, done))
    except ReaderError as err:
        raise BagError(f"{path}: {err}") from None
    return out, notes


def iter_raw(path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, time ns, CDR bytes) of every message of a bag, in time order."""
    with readable(path) as (view, _notes), Reader(view) as reader:
        for conn, t, raw in reader.messages():
            yield conn.topic, t, raw
