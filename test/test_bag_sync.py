"""A bag written with its checkpoints' syncs on a thread of their own reads as one
written with them inline, and a sync that fails is raised, not lost."""

import errno
import os

import pytest

from heli_bag import bagio


def _write(path, background: bool, n: int = 50):
    from rclpy.serialization import serialize_message

    from heli_msgs.msg import Measurement

    store = bagio.project_typestore()
    writer = bagio.BagWriter(path, "mcap", background_sync=background)
    writer.open()
    conn = writer.add_connection("/heli/measurement", "heli_msgs/msg/Measurement",
                                 typestore=store)
    for k in range(n):
        m = Measurement()
        m.seq = k
        writer.write(conn, 1_000_000 * (k + 1), serialize_message(m))
        if k % 10 == 9:
            writer.checkpoint()
    return writer


def test_a_bag_checkpointed_in_the_background_reads_as_one_checkpointed_inline(tmp_path):
    inline = _write(tmp_path / "inline", background=False)
    background = _write(tmp_path / "background", background=True)
    inline.close()
    background.close()
    a, _ = bagio.read_bag(tmp_path / "inline")
    b, _ = bagio.read_bag(tmp_path / "background")
    assert [m.seq for m in a["/heli/measurement"].messages] == \
        [m.seq for m in b["/heli/measurement"].messages] == list(range(50))


def test_calls_run_in_order_and_a_failed_sync_is_raised_by_the_next_check():
    sync = bagio.BackgroundSync()
    seen = []
    for k in range(100):
        sync.submit(seen.append, k)

    def fail():
        raise OSError(errno.EIO, os.strerror(errno.EIO))
    sync.submit(fail)
    with pytest.raises(OSError, match="Input/output error"):
        sync.close()
    assert seen == list(range(100))


def test_a_closed_chunk_is_byte_for_byte_the_one_rosbags_writes(tmp_path, monkeypatch):
    from rosbags.rosbag2.storage_mcap import McapWriter

    def bag_bytes(where):
        writer = _write(tmp_path / where / "bag", background=False, n=300)
        writer.close()
        return (tmp_path / where / "bag" / "bag.mcap").read_bytes()

    ours = bag_bytes("ours")

    def rosbags_close_chunk(self):
        self.bio.truncate()
        McapWriter.close_chunk(self)
    monkeypatch.setattr(bagio.CheckpointMcapWriter, "close_chunk", rosbags_close_chunk)
    assert bag_bytes("rosbags") == ours
