"""The recorder: a lockstep run recorded whole and read back without the project; a
500 Hz realtime run survives SIGTERM (clean bag) and SIGKILL (at most the last second
lost, the bag still reads); an existing path is refused; new /heli/* topics are found."""

import io
import os
import re
import shutil
import signal
import struct
import time
from pathlib import Path

import pytest

from bagtools import gaps, read_without_project, unique_seqs
from graph import Collector, spin_until

SCENARIO = Path(__file__).parent / "scenarios" / "open_loop.yaml"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_lockstep_run_is_recorded_whole_and_reads_without_the_project(tmp_path, storage):
    from heli_bringup.scenario import load_scenario
    from heli_bringup.up import Bringup

    bag = tmp_path / "bag"
    log = io.StringIO()
    result = Bringup(load_scenario(str(SCENARIO)), duration=2.0, record=bag,
                     storage=storage, echo=log).run()
    assert result.status == 0, result.reason
    topics = read_without_project(bag)
    meas, truth, volts = (topics[t] for t in ("/heli/measurement", "/heli/state_true",
                                              "/heli/voltages"))
    assert meas["type"] == "heli_msgs/msg/Measurement"
    seqs = unique_seqs_of(meas)
    # 2 s of sim time at 500 Hz, from sample 0, none missing
    sim_samples = int(re.search(r"lockstep: (\d+) samples", log.getvalue()).group(1))
    # from sample 0, none missing, up to the last (the simulator may complete one more
    # sample on its way out, after the recorder has caught up)
    assert seqs == list(range(len(seqs))), gaps(seqs)
    assert seqs[-1] >= sim_samples - 1 and sim_samples >= 1000, (seqs[-1], sim_samples)
    assert unique_seqs_of(truth) == seqs
    v = unique_seqs_of(volts)
    assert v == list(range(len(v))) and v[-1] >= seqs[-1] - 1
    # stamps are receive times on sim time: in lockstep each sample's, whenever the
    # recorder took it (it takes in batches)
    for entry in (meas, truth, volts):
        assert all(t == seq * 2_000_000 for t, seq in zip(entry["t"], entry["seqs"])), \
            [(t, seq) for t, seq in zip(entry["t"], entry["seqs"]) if t != seq * 2_000_000][:5]


def unique_seqs_of(entry):
    return sorted(set(entry["seqs"]))


def _realtime(processes, bag: Path, params=None):
    """Recorder, open-loop voltages and the simulator in realtime at 500 Hz."""
    from heli_bringup.processes import start_node

    rec = start_node("heli_record", "record", params={"output": str(bag), **(params or {})})
    processes.append(rec)
    ol = start_node("heli_control", "open_loop", params={"v_s": 6.6})
    processes.append(ol)
    sim = start_node("heli_plant", "sim", params={"mode": "realtime",
                                                   "initial_state": [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]})
    processes.append(sim)
    return rec, ol, sim


def _watch(context):
    """A node of the test that follows the measurement seq."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    from heli_common import interfaces
    from heli_msgs.msg import Measurement

    node = rclpy.create_node("watch", context=context)
    ex = EventsExecutor(context=context)
    ex.add_node(node)
    col = Collector(node, Measurement, interfaces.MEASUREMENT, interfaces.CONTROL_QOS)
    return node, ex, col


def test_sigterm_at_500_hz_closes_the_bag_with_nothing_lost(tmp_path, processes, context):
    from heli_bag import bagio

    bag = tmp_path / "bag"
    rec, ol, sim = _realtime(processes, bag)
    node, ex, col = _watch(context)
    try:
        assert spin_until(ex, lambda: len(col) > 1500, timeout=30), "sim did not run"
        os.kill(rec.pid, signal.SIGTERM)
        assert rec.popen.wait(timeout=10) == 0, rec.output()
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert "closed" in rec.output()
    mcap = next(bag.glob("*.mcap"))
    with open(mcap, "rb") as f:
        assert bagio._mcap_footer_ok(f), "a clean stop leaves a complete MCAP file"
    series, notes = bagio.read_bag(bag)
    assert notes == []
    seqs = unique_seqs(series["/heli/measurement"].messages)
    assert len(seqs) > 1000 and not gaps(seqs), gaps(seqs)[:5]
    assert not gaps(unique_seqs(series["/heli/state_true"].messages))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkill_loses_at_most_the_last_second_and_the_bag_still_reads(tmp_path, processes,
                                                                      context, storage):
    from rosbags.rosbag2 import Reader

    from heli_bag import bagio

    bag = tmp_path / "bag"
    rec, ol, sim = _realtime(processes, bag, {"storage": storage})
    node, ex, col = _watch(context)
    try:
        assert spin_until(ex, lambda: len(col) > 1800, timeout=30), "sim did not run"
        seq_at_kill = col.last.seq
        os.kill(rec.pid, signal.SIGKILL)
        rec.popen.wait(timeout=10)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    # the bag as the kill left it reads with plain rosbags (metadata.yaml and a summary
    # from the last checkpoint), unless the kill hit a checkpoint's few microseconds
    copy = tmp_path / "as_killed"
    shutil.copytree(bag, copy)
    footer = True  # SQLite: its journal keeps the file whole
    for mcap in copy.glob("*.mcap"):
        with open(mcap, "rb") as f:
            footer = bagio._mcap_footer_ok(f)
    if footer:
        with Reader(copy) as r:
            assert r.message_count > 0
    series, _notes = bagio.read_bag(bag)
    seqs = unique_seqs(series["/heli/measurement"].messages)
    assert seqs and not gaps(seqs), gaps(seqs)[:5]
    lost = seq_at_kill - seqs[-1]
    # checkpoint every 1 s: at most ~500 samples at 500 Hz (plus scheduling slack)
    assert lost <= 500 + 150, (
        f"{lost} samples lost (recorded up to {seqs[-1]}, kill at {seq_at_kill})")


def test_a_checkpointed_bag_cut_mid_chunk_reads_up_to_the_last_checkpoint(tmp_path):
    from heli_bag import bagio

    ts = bagio.project_typestore()
    M = ts.types["heli_msgs/msg/Measurement"]
    H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "bag"
    w = bagio.BagWriter(bag, "mcap")
    w.open()
    c = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
    for k in range(1000):
        w.write(c, k * 2_000_000, ts.serialize_cdr(M(H(T(0, k), ""), k, *[0.0] * 8, 1),
                                                   "heli_msgs/msg/Measurement"))
        if k % 250 == 249:
            w.checkpoint()
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * 0.8)])  # killed while writing the 4th chunk
    (bag / "metadata.yaml").unlink()
    series, notes = bagio.read_bag(bag)
    seqs = unique_seqs(series["/heli/measurement"].messages)
    assert seqs == list(range(750)), (seqs[:3], seqs[-3:])
    assert any("metadata.yaml" in n for n in notes) and any("footer" in n for n in notes)


def test_an_existing_output_is_refused_unless_overwrite_is_set(tmp_path, context):
    from rclpy.parameter import Parameter

    from heli_bag import bagio
    from heli_common.runtime import NodeExit
    from heli_record.recorder import Recorder

    out = tmp_path / "bag"
    old = bagio.BagWriter(out, "sqlite3")
    old.open()
    old.close()
    with pytest.raises(NodeExit) as err:
        Recorder(context=context, parameter_overrides=[Parameter("output", value=str(out))])
    assert err.value.status == 2 and "overwrite" in err.value.message
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("overwrite", value=True)])
    rec.close()
    rec.destroy_node()
    assert not (out / "bag.db3").exists() and (out / "bag.mcap").exists()  # replaced

    def refused(path, says):
        before = sorted((p.name, p.read_bytes()) for p in path.iterdir())
        with pytest.raises(NodeExit, match=says):
            Recorder(context=context, parameter_overrides=[
                Parameter("output", value=str(path)), Parameter("overwrite", value=True)])
        assert sorted((p.name, p.read_bytes()) for p in path.iterdir()) == before

    other = tmp_path / "notabag"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    refused(other, "not a bag")
    # A copy of config/: YAML files only, but no bag.
    config = tmp_path / "config"
    config.mkdir()
    (config / "part3_lqr.yaml").write_text("controller:\n  ros__parameters: {}\n")
    (config / "metadata.yaml").write_text("mine: true\n")
    refused(config, "not a bag")
    # A bag with something else beside it.
    (out / "notes.yaml").write_text("the run went well\n")
    refused(out, "also holds \\['notes.yaml'\\]")


def test_a_new_heli_topic_is_found_and_recorded_with_receive_times(tmp_path, context, executor):
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from heli_bag import bagio
    from heli_record.recorder import Recorder

    bag = tmp_path / "bag"
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("output", value=str(bag)), Parameter("discovery_period", value=0.1)])
    pub_node = rclpy.create_node("talker", context=context)
    pub = pub_node.create_publisher(String, "/heli/debug/note", 10)
    executor.add_node(rec)
    executor.add_node(pub_node)
    sent = []

    def recorded():
        if "/heli/debug/note" in rec.subscriptions_by_topic and \
                rec.subscriptions_by_topic["/heli/debug/note"].get_publisher_count():
            pub.publish(String(data=f"n{len(sent)}"))
            sent.append(time.time_ns())
        return rec.recording.counts.get("/heli/debug/note", 0) >= 5

    t0 = time.time_ns()
    assert spin_until(executor, recorded, timeout=15)
    rec.close()
    series, _ = bagio.read_bag(bag)
    s = series["/heli/debug/note"]
    assert s.msgtype == "std_msgs/msg/String" and s.messages[0].data == "n0"
    assert all(t0 <= t <= time.time_ns() for t in s.times)
    executor.remove_node(rec)
    rec.destroy_node()
    pub_node.destroy_node()


def test_the_recording_rules_hold_without_ros(tmp_path):
    """Which topics, which new ones, the take loop's stamps, the counts heli up reads."""
    from heli_bag import bagio
    from heli_record.recording import RESTAMP_EVERY, Recording, TopicSelection

    default = TopicSelection.from_parameter([""])
    assert default.named is None and str(default) == "the heli topics"
    assert default.wanted("/heli/debug") and default.wanted("/joy")
    assert not default.wanted("/chatter")
    named = TopicSelection.from_parameter(["heli/measurement", ""])
    assert named.named == ("/heli/measurement",) and not named.wanted("/heli/voltages")

    rec = Recording(tmp_path / "bag", "mcap", default)
    graph = [("/heli/note", ["std_msgs/msg/String"]), ("/heli/two", ["a/msg/A", "b/msg/B"]),
             ("/heli/quiet", ["std_msgs/msg/String"]), ("/chatter", ["std_msgs/msg/String"])]
    # a topic with no publisher yet waits (their QoS decides the reader's)
    assert rec.new_topics(graph, lambda t: t != "/heli/quiet") == [
        ("/heli/note", "std_msgs/msg/String")]
    assert "2 types" in rec.skipped["/heli/two"]
    assert rec.add("/heli/note", "std_msgs/msg/String") is not None
    assert rec.new_topics(graph, lambda t: True) == [("/heli/quiet", "std_msgs/msg/String")]
    assert rec.add("/heli/bad", "no_pkg/msg/Nothing") is None and "/heli/bad" in rec.skipped

    cdr = b"\x00\x01\x00\x00" + b"\x02\x00\x00\x00a\x00"   # std_msgs/String "a"
    messages = iter([(cdr, None)] * 40)
    clock = iter(range(100))
    n = rec.write_all("/heli/note", lambda: next(messages, None), lambda: next(clock))
    assert n == 40 and rec.counts["/heli/note"] == 40
    # a stamped type on sim time: each message its own stamp, the first sample's 0
    # included, up to the horizon ahead of the newest clock (2 us here; 10 s in the
    # recorder); a stamp beyond (a node on the wall clock) or before 0 is the clock's
    assert rec.add("/heli/stamped", "std_msgs/msg/Header") is not None
    assert "/heli/stamped" in rec.stamped and "/heli/note" not in rec.stamped

    def header(sec, nanosec):
        return (b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nanosec)
                + b"\x01\x00\x00\x00\x00", None)

    stamped = iter([header(0, 0), header(0, 4_000), header(0, 7_000), header(0, 9_000),
                    header(1_700_000_000, 0), header(-1, 0)])
    clock = iter([5_000, 6_000, 6_000, 6_000])
    assert rec.write_all("/heli/stamped", lambda: next(stamped, None), lambda: next(clock),
                         horizon=2_000) == 6
    assert rec.status({"/heli/note": 1}) == [("/heli/note", 1, 40), ("/heli/stamped", 0, 6)]
    rec.close()
    assert rec.summary(0) == "46 messages (/heli/note 40, /heli/stamped 6; 0 taken at close)"
    series, _ = bagio.read_bag(tmp_path / "bag")
    times = series["/heli/note"].times
    assert times == [k // RESTAMP_EVERY for k in range(40)]  # the stamp moves on
    assert series["/heli/note"].messages[0].data == "a"
    # 9 us is past 6 us + 2 us even after the clock is read again; the others keep
    # theirs (the bag reads in time order)
    assert series["/heli/stamped"].times == [0, 4_000, 6_000, 6_000, 6_000, 7_000]


OLD_MEASUREMENT = """std_msgs/Header header
uint64 seq
float64 pitch
float64 elevation
float64 travel
float64 pitch_rate
float64 elevation_rate
float64 travel_rate
float64 v_f
float64 v_b
"""


def test_two_runs_of_the_same_inputs_compare_equal_whatever_their_run_ids(tmp_path):
    """heli_bag.compare (tools/compare_lockstep_runs.sh): the run id is drawn per run,
    so it is not compared; a bag from before the field existed compares equal too; any
    other field that differs is found at its message."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from heli_bag import bagio
    from heli_bag.compare import compare_bags

    old = get_typestore(Stores.ROS2_JAZZY)
    old.register(get_types_from_msg(OLD_MEASUREMENT, "heli_msgs/msg/Measurement"))

    def bag(name, run_id=None, pitch_at=None, late_at=None):
        ts = bagio.project_typestore() if run_id is not None else old
        M = ts.types["heli_msgs/msg/Measurement"]
        H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
        w = bagio.BagWriter(tmp_path / name, "mcap")
        w.open()
        c = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
        for k in range(20):
            fields = [0.1 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 3.3, 3.3]
            if k == pitch_at:
                fields[0] += 1e-15
            extra = [] if run_id is None else [run_id]
            t = k * 2_000_000 + (1_000 if k == late_at else 0)
            w.write(c, t, ts.serialize_cdr(M(H(T(0, k), ""), k, *fields, *extra),
                                                       "heli_msgs/msg/Measurement"))
        w.close()
        return tmp_path / name

    a, b, before, off = bag("a", 1), bag("b", 2), bag("before"), bag("off", 1, pitch_at=7)
    assert compare_bags(a, b) == [] and compare_bags(a, before) == []
    [diff] = compare_bags(a, off)
    assert diff.first_difference == 7
    [diff] = compare_bags(a, b, ignore=())
    assert diff.first_difference == 0
    # the bag stamps, compared only when asked
    late = bag("late", 1, late_at=5)
    assert compare_bags(a, late) == []
    [diff] = compare_bags(a, late, stamps=True)
    assert diff.first_difference == 5


@pytest.mark.parametrize("background", [False, True])
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_checkpoint_is_on_the_disk_not_in_the_page_cache(tmp_path, monkeypatch, storage,
                                                           background):
    """A power loss costs what came since the last checkpoint, not the kernel's
    writeback delay: each checkpoint fsyncs the storage file (MCAP here; SQLite's commit
    does its own), the new metadata.yaml before its rename, and the directory after;
    in that order also when they are made on a thread of their own."""
    from heli_bag import bagio

    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)
    monkeypatch.setattr(bagio.os, "fsync", fsync)
    ts = bagio.project_typestore()
    M, H, T = (ts.types[t] for t in ("heli_msgs/msg/Measurement", "std_msgs/msg/Header",
                                     "builtin_interfaces/msg/Time"))
    bag = tmp_path / "bag"
    w = bagio.BagWriter(bag, storage, background_sync=background)
    w.open()
    c = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
    w.write(c, 0, ts.serialize_cdr(M(H(T(0, 0), ""), 0, *[0.0] * 8, 1),
                                   "heli_msgs/msg/Measurement"))
    synced.clear()
    w.checkpoint()
    expected = (["bag.mcap"] if storage == "mcap" else []) + ["metadata.yaml.tmp", "bag"]
    deadline = time.monotonic() + 10
    while len(synced) < len(expected) and time.monotonic() < deadline:
        time.sleep(0.01)
    names = [Path(p).name for p in synced]
    assert names == expected, synced
    assert synced[-1] == str(bag)
    w.close()


@pytest.mark.parametrize("damage", ["missing", "empty", "cut"])
def test_a_missing_empty_or_cut_metadata_yaml_is_rebuilt_from_the_storage_file(
        tmp_path, damage):
    from heli_bag import bagio

    ts = bagio.project_typestore()
    M, H, T = (ts.types[t] for t in ("heli_msgs/msg/Measurement", "std_msgs/msg/Header",
                                     "builtin_interfaces/msg/Time"))
    bag = tmp_path / "bag"
    w = bagio.BagWriter(bag, "mcap")
    w.open()
    c = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
    for k in range(100):
        w.write(c, k * 2_000_000, ts.serialize_cdr(M(H(T(0, k), ""), k, *[0.0] * 8, 1),
                                                   "heli_msgs/msg/Measurement"))
    w.close()
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    if damage == "missing":
        meta.unlink()
    else:  # a power loss before the data reached the disk, or in the middle of it
        meta.write_text("" if damage == "empty" else text[:len(text) // 2])
    why = "cut or unreadable" if damage == "cut" else damage
    series, notes = bagio.read_bag(bag)
    assert [m.seq for m in series["/heli/measurement"].messages] == list(range(100))
    assert notes == [f"metadata.yaml {why}; read from bag.mcap, file untouched"]
    assert bagio.repair(bag) == [f"metadata.yaml {why}; rebuilt from bag.mcap"]
    assert bagio.repair(bag) == []  # whole again
    assert bagio.read_bag(bag)[1] == []


def test_the_checkpoint_period_is_the_one_set(tmp_path, context, executor, monkeypatch):
    """checkpoint_period 0.2 s (the default is 1 s): the bag is made durable every
    0.2 s of the wall clock; an ignored parameter would checkpoint once a second."""
    import statistics

    from rclpy.parameter import Parameter

    from heli_record.recorder import Recorder
    from heli_record.recording import Recording

    times: list[float] = []
    real = Recording.checkpoint

    def checkpoint(self):
        times.append(time.monotonic())
        real(self)
    monkeypatch.setattr(Recording, "checkpoint", checkpoint)
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "bag")),
        Parameter("checkpoint_period", value=0.2)])
    executor.add_node(rec)
    try:
        assert spin_until(executor, lambda: len(times) >= 6, 10)
    finally:
        executor.remove_node(rec)
        rec.close()
        rec.destroy_node()
    gaps_s = [b - a for a, b in zip(times, times[1:])]
    assert 0.15 <= statistics.median(gaps_s) <= 0.3, gaps_s



@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_each_topic_keeps_its_publishers_qos_in_the_bag(tmp_path, context, executor, storage):
    """The bag's offered_qos_profiles (metadata.yaml, and the storage file's own record)
    are the publishers' QoS, one profile per publisher, read back by heli analyze: the
    status topic stays transient-local, so rosbag2's player would offer it to a late
    reader again. DDS discovery carries reliability, durability, liveliness and the
    durations; history and depth it does not (they read as the graph gives them)."""
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from heli_analysis.analyze import load_run
    from heli_bag import bagio
    from heli_common import interfaces
    from heli_msgs.msg import ControllerStatus, Measurement
    from heli_record.recorder import Recorder

    bag = tmp_path / "bag"
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("output", value=str(bag)), Parameter("storage", value=storage),
        Parameter("discovery_period", value=0.1)])
    node = rclpy.create_node("publishers", context=context)
    profiles = {interfaces.CONTROLLER_STATUS: interfaces.STATUS_QOS,
                interfaces.MEASUREMENT: interfaces.LOCKSTEP_PUBLISH_QOS,
                "/heli/debug/scope": interfaces.SCOPE_QOS}
    pubs = {interfaces.CONTROLLER_STATUS: node.create_publisher(
                ControllerStatus, interfaces.CONTROLLER_STATUS, interfaces.STATUS_QOS),
            interfaces.MEASUREMENT: node.create_publisher(
                Measurement, interfaces.MEASUREMENT, interfaces.LOCKSTEP_PUBLISH_QOS),
            "/heli/debug/scope": node.create_publisher(String, "/heli/debug/scope",
                                                       interfaces.SCOPE_QOS)}
    executor.add_node(rec)
    executor.add_node(node)
    messages = {interfaces.CONTROLLER_STATUS: ControllerStatus(),
                interfaces.MEASUREMENT: Measurement(), "/heli/debug/scope": String(data="x")}

    def recorded():
        for topic, pub in pubs.items():
            sub = rec.subscriptions_by_topic.get(topic)
            if sub is not None and sub.get_publisher_count():
                pub.publish(messages[topic])
        return all(rec.recording.counts.get(t, 0) >= 3 for t in pubs)

    assert spin_until(executor, recorded, timeout=15)
    graph = {t: [i.qos_profile for i in rec.get_publishers_info_by_topic(t)] for t in pubs}
    rec.close()
    executor.remove_node(rec)
    rec.destroy_node()
    node.destroy_node()

    def expected(topic):
        return bagio.qos_as_dicts(
            bagio.qos(p.history.name, p.depth, p.reliability.name, p.durability.name,
                      deadline_ns=p.deadline.nanoseconds, lifespan_ns=p.lifespan.nanoseconds,
                      liveliness=p.liveliness.name,
                      liveliness_lease_duration_ns=p.liveliness_lease_duration.nanoseconds)
            for p in graph[topic])

    run = load_run(bag)  # heli analyze's reader: the topics it analyzes
    series, _ = bagio.read_bag(bag)
    for topic, published in profiles.items():
        offered = run.offered_qos.get(topic, series[topic].offered_qos)
        assert offered == expected(topic), topic
        (one,) = offered  # one publisher
        assert one["reliability"] == published.reliability.name.lower(), topic
        assert one["durability"] == published.durability.name.lower(), topic
        assert one["liveliness"] == "automatic" and one["deadline"]["sec"] == 9223372036
        assert one["history"] in ("unknown", published.history.name.lower())
    assert run.offered_qos[interfaces.CONTROLLER_STATUS][0]["durability"] == "transient_local"
    assert run.offered_qos[interfaces.MEASUREMENT][0]["durability"] == "volatile"
    # The storage file says the same: a metadata.yaml rebuilt from it keeps the profiles.
    (bag / "metadata.yaml").unlink()
    series, notes = bagio.read_bag(bag)
    assert any("metadata.yaml" in n for n in notes)
    for topic in profiles:
        assert series[topic].offered_qos == expected(topic), topic


def test_on_the_wall_clock_each_message_is_stamped_with_its_reception_not_its_take(
        tmp_path, context, executor):
    """Five messages 20 ms apart, taken in batches (take_period 0.1 s: at least three
    of them in one take): their stamps are their reception times, each its own, not
    the one time of a take."""
    import rclpy
    from rclpy.parameter import Parameter

    from heli_bag import bagio
    from heli_common import interfaces
    from heli_msgs.msg import Reference
    from heli_record.recorder import Recorder

    bag = tmp_path / "bag"
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("output", value=str(bag)), Parameter("take_period", value=0.1)])
    pub_node = rclpy.create_node("talker", context=context)
    pub = pub_node.create_publisher(Reference, interfaces.REFERENCE, interfaces.PUBLISH_QOS)
    executor.add_node(rec)
    executor.add_node(pub_node)
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, timeout=15)
    sent = []
    for _ in range(5):
        pub.publish(Reference())
        sent.append(time.time_ns())
        time.sleep(0.02)
    assert spin_until(executor, lambda: rec.recording.counts[interfaces.REFERENCE] >= 5, timeout=15)
    rec.close()
    times = bagio.read_bag(bag)[0][interfaces.REFERENCE].times
    # five stamps, each its own (a take's time would be one stamp for those it took)
    assert len(times) == 5 and times == sorted(times) and len(set(times)) == 5, times
    for t, s in zip(times, sent):  # each after its sending, within a generous bound
        assert s - 5_000_000 <= t <= s + 150_000_000, (t - s) * 1e-6
    executor.remove_node(rec)
    rec.destroy_node()
    pub_node.destroy_node()


def test_a_take_period_the_readers_history_cannot_hold_is_refused_naming_both(context):
    from rclpy.parameter import Parameter

    from heli_common.runtime import NodeExit
    from heli_record.recorder import Recorder

    with pytest.raises(NodeExit) as err:
        Recorder(context=context, parameter_overrides=[Parameter("take_period", value=0.2)])
    assert err.value.status == 2
    assert "take_period=0.2 s" in err.value.message and "depth 1000" in err.value.message
    assert "at most 0.1 s" in err.value.message


def _record_parser():
    import argparse

    from heli_record import record

    parser = argparse.ArgumentParser(prog="heli record")
    record.add_arguments(parser)
    return parser


def test_heli_record_hands_its_ros_args_to_the_node_as_rcl_reads_them(tmp_path):
    from heli_common.runtime import PrivateContext
    from heli_record import record
    from heli_record.recorder import Recorder

    parser = _record_parser()
    bag = tmp_path / "bag"
    # As rcl reads a command line: a lone `--` ends the ROS arguments, the verb's own
    # follow.
    args = parser.parse_args(["-o", str(bag), "--ros-args", "-p", "checkpoint_period:=0.5",
                              "-p", "discovery_period:=2.0", "--", "/heli/measurement"])
    assert args.topics == ["/heli/measurement"]
    with PrivateContext(record.argv(args)) as ros:
        rec = ros.add(Recorder(context=ros.context), spin=False)
        try:
            assert rec.get_parameter("checkpoint_period").value == 0.5
            assert rec.get_parameter("discovery_period").value == 2.0
            assert rec.get_parameter("output").value == str(bag)
            assert list(rec.get_parameter("topics").value) == ["/heli/measurement"]
        finally:
            rec.close()


def test_heli_record_refuses_what_rcl_refuses_with_its_reason(capsys):
    parser = _record_parser()
    for bad, says in ((["--ros-args", "-p"], "trailing -p flag"),
                      (["--ros-args", "--bogus"], "not ROS arguments: ['--bogus']"),
                      (["--ros-args", "-p", "checkpoint_period"], "'-p checkpoint_period'")):
        with pytest.raises(SystemExit) as err:
            parser.parse_args(bad)
        assert err.value.code == 2
        assert says in capsys.readouterr().err
