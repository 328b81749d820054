"""Faults a lab survives, with real node processes: a controller killed mid-flight
leaves the motors at 0 V within the simulator's command_timeout and a restarted one
flies the rig again; an observer killed and restarted re-initializes while the
controller says the estimates are stale and commands 0 V; a recorder killed with
SIGKILL leaves a bag that reads back up to its last checkpoint; a simulator flooded
with voltages at 10 times its rate keeps its memory and follows the newest command.

The numbers each test measures (reaction times, RSS) are printed: `pytest -s`."""

from __future__ import annotations

import os
import signal
import statistics
import time
from pathlib import Path

import rclpy

from heli_bench import flood
from heli_bringup.processes import start_node
from heli_common import interfaces
from heli_msgs.msg import ControllerStatus, EstimatorStatus, Measurement, State, Voltages

from graph import spin_while_alive

SAMPLE = 0.002  # s, 500 Hz
COMMAND_TIMEOUT = 0.1  # s, the simulator's default watchdog
ESTIMATE_TIMEOUT = 0.05  # s, the controller's default
#: Start of a node process (python, rclpy, numpy, discovery) on a busy 2-core machine.
START = 30.0


def ns_of(msg) -> int:
    return interfaces.stamp_to_nanoseconds(msg.header.stamp)


class Watch:
    """A node of the test that keeps every measurement, voltage and estimate with the
    monotonic time it arrived."""

    def __init__(self, context, executor, estimates: bool = False):
        self.executor = executor
        self.node = rclpy.create_node("fault_watch", context=context)
        executor.add_node(self.node)
        self.measurements: list[tuple[float, Measurement]] = []
        self.voltages: list[tuple[float, Voltages]] = []
        self.estimates: list[tuple[float, State]] = []
        kept = [(Measurement, interfaces.MEASUREMENT, self.measurements),
                (Voltages, interfaces.VOLTAGES, self.voltages)]
        if estimates:
            kept.append((State, interfaces.STATE_ESTIMATE, self.estimates))
        for msg_type, topic, into in kept:
            self.node.create_subscription(
                msg_type, topic, lambda m, into=into: into.append((time.monotonic(), m)),
                interfaces.RECORD_QOS)
        self.status: dict[str, object] = {}
        for msg_type, topic in ((ControllerStatus, interfaces.CONTROLLER_STATUS),
                                (EstimatorStatus, interfaces.ESTIMATOR_STATUS)):
            self.node.create_subscription(
                msg_type, topic, lambda m, topic=topic: self.status.__setitem__(topic, m),
                interfaces.STATUS_QOS)

    def until(self, predicate, timeout: float, what: str, procs=()) -> None:
        spin_while_alive(self.executor, predicate, timeout, what, procs)

    def last_measurement(self) -> Measurement | None:
        return self.measurements[-1][1] if self.measurements else None

    def measurements_since(self, t: float) -> list[Measurement]:
        return [m for arrived, m in self.measurements if arrived >= t]


def powered(m: Measurement) -> bool:
    return m.v_f != 0.0 or m.v_b != 0.0


def held(watch: Watch, since: float, level: bool = True, tol: float = 0.05) -> bool:
    """The rig held: the last 0.8 s of measurements since `since` all with the motors
    powered, pitch within tol of 0, elevation steady (|e_dot| < 0.1 rad/s) and, with
    level, within tol of 0."""
    ms = watch.measurements_since(since)
    if len(ms) < 400:
        return False
    return all(powered(m) and abs(m.pitch) < tol and abs(m.elevation_rate) < 0.1
               and (not level or abs(m.elevation) < tol) for m in ms[-400:])


# -- the controller killed mid-flight -------------------------------------------------------

def test_a_killed_controller_leaves_0_V_within_command_timeout_and_a_restarted_one_flies_again(
        processes, context, executor):
    watch = Watch(context, executor)
    # pd: the course's elevation PID holds e = 0, so "flying again" is visible as the
    # rig climbing back from where it sank to.
    ctrl = start_node("heli_control", "controller", params={"mode": "pd"})
    processes.append(ctrl)
    watch.until(lambda: interfaces.CONTROLLER_STATUS in watch.status, START, "the controller up",
                [ctrl])
    sim = start_node("heli_plant", "sim", params={"mode": "realtime",
                                                   "command_timeout": COMMAND_TIMEOUT})
    processes.append(sim)
    t_start = time.monotonic()
    watch.until(lambda: held(watch, t_start), START, "the rig held level",
                [ctrl, sim])

    os.kill(ctrl.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    ctrl.popen.wait(timeout=10)
    watch.until(lambda: any(not powered(m) for m in watch.measurements_since(t_kill)),
                5.0, "a measurement with 0 V on both motors", [sim])
    t_seen = next(t for t, m in watch.measurements if t >= t_kill and not powered(m))
    first_off = next(m for m in watch.measurements_since(t_kill) if not powered(m))
    last_command = max((v for _, v in watch.voltages), key=lambda v: v.seq)
    # Stamps are the samples' times: the last command answered the sample at t_last;
    # the first sample held at 0 V is at most one watchdog period and a sample later.
    reaction = (ns_of(first_off) - ns_of(last_command)) * 1e-9
    print(f"\nwatchdog: last command for seq {last_command.seq}, first 0 V sample "
          f"{reaction * 1e3:.1f} ms later (command_timeout {COMMAND_TIMEOUT * 1e3:g} ms); "
          f"seen by the test {(t_seen - t_kill) * 1e3:.1f} ms after SIGKILL")
    assert COMMAND_TIMEOUT - 2 * SAMPLE <= reaction <= COMMAND_TIMEOUT + 5 * SAMPLE, reaction
    # It says so (its output comes through a pipe and a reader thread: it may trail the
    # 0 V sample on a loaded machine).
    watch.until(lambda: "no voltage for 0.1 s: motors at 0 V" in sim.output(), 5.0,
                "the simulator saying its watchdog fired", [sim])

    # Unpowered, the rig sinks; the watchdog keeps the motors at 0 V meanwhile.
    watch.until(lambda: watch.last_measurement().elevation < -0.2, 10.0,
                "the unpowered rig sinking below e = -0.2", [sim])
    ctrl2 = start_node("heli_control", "controller", params={"mode": "pd"})
    processes.append(ctrl2)
    t_restart = time.monotonic()
    watch.until(lambda: any(powered(m) for m in watch.measurements_since(t_restart)),
                START, "voltages from the restarted controller", [ctrl2, sim])
    t_back = next(t for t, m in watch.measurements if t >= t_restart and powered(m))
    off = [m for t, m in watch.measurements if t_seen <= t < t_back]
    assert off and not any(powered(m) for m in off), "0 V held until the new controller"
    lowest = min(m.elevation for m in off)
    watch.until(lambda: held(watch, t_back), 30.0,
                "the restarted controller holding the rig level again", [ctrl2, sim])
    print(f"outage {t_back - t_kill:.2f} s, sank to e={lowest:.3f} rad, level again "
          f"{time.monotonic() - t_back:.1f} s after the restart")
    watch.until(lambda: "voltages are back" in sim.output(), 5.0,
                "the simulator saying voltages are back", [sim])


# -- a second graph on the same ROS domain ----------------------------------------------------

def test_a_second_graph_on_the_same_domain_never_drives_the_rig(processes, context, executor):
    """Another student's graph (simulator and controller of run B) on this ROS domain:
    this run's simulator (run A, its controller not started yet) keeps the motors at
    0 V, drops B's voltages and says so, while B's controller flies B's rig answering
    B's samples only."""
    run_a, run_b = 0x1111, 0x2222
    env_a = dict(os.environ, HELI_RUN_ID=str(run_a))
    env_b = dict(os.environ, HELI_RUN_ID=str(run_b))
    watch = Watch(context, executor)
    sim_a = start_node("heli_plant", "sim", params={"mode": "realtime"}, env=env_a)
    ctrl_b = start_node("heli_control", "controller", params={"mode": "pd"}, env=env_b)
    sim_b = start_node("heli_plant", "sim", name="sim_b", params={"mode": "realtime"},
                       env=env_b)
    processes += [sim_a, ctrl_b, sim_b]

    def of(run):
        return [m for _, m in watch.measurements if m.run_id == run]
    watch.until(lambda: sum(powered(m) for m in of(run_b)) > 500 and len(of(run_a)) > 500,
                START, "B's controller flying B's rig for a second, A's samples seen",
                [sim_a, ctrl_b, sim_b])
    watch.until(lambda: "dropped Voltages of run 00002222" in sim_a.output(), 5.0,
                "A's simulator saying it dropped B's voltages", [sim_a])
    a = of(run_a)
    assert len(a) > 500 and not any(powered(m) for m in a), "B's voltages drove rig A"
    # Voltages are best effort: a loaded test process sees some of them, each of run B.
    assert watch.voltages and {v.run_id for _, v in watch.voltages} == {run_b}
    print(f"\ntwo graphs: {len(a)} samples of run A at 0 V, {len(of(run_b))} of run B, "
          f"{len(watch.voltages)} voltages all of run B")


def test_a_second_controller_of_the_run_refuses_to_answer_it_naming_the_first(
        processes, context, executor):
    """A controller started by hand beside a realtime graph, following the run it hears
    first: it ends with status 1 naming the graph's controller, which flies on; the
    controllers' statuses carry their run."""
    run = 0x3333
    env = dict(os.environ, HELI_RUN_ID=str(run))
    watch = Watch(context, executor)
    ctrl = start_node("heli_control", "controller", params={"mode": "pd"}, env=env)
    sim = start_node("heli_plant", "sim", params={"mode": "realtime"}, env=env)
    processes += [ctrl, sim]
    watch.until(lambda: sum(powered(m) for _, m in watch.measurements) > 500
                and interfaces.CONTROLLER_STATUS in watch.status, START,
                "the graph's controller flying the rig for a second, its status heard",
                [ctrl, sim])
    assert watch.status[interfaces.CONTROLLER_STATUS].run_id == run
    assert watch.status[interfaces.CONTROLLER_STATUS].node == "/controller"
    second = start_node("heli_control", "controller", name="controller2",
                        params={"mode": "lqr"},
                        env=dict(os.environ, HELI_RUN_ID="0"))
    processes.append(second)
    try:
        # It starts, then discovers the graph's controller's status: two process starts.
        watch.until(lambda: second.poll() is not None, 2 * START,
                    "the second controller ending", [ctrl, sim])
    except AssertionError as err:
        raise AssertionError(f"{err}; it said:\n{second.output()}") from None
    assert second.poll() == 1, second.output()
    # Named by its status (it answers run 3333) or, heard first, by the graph (it
    # publishes the voltages): either way /controller2 refuses, naming /controller.
    said = second.output()
    assert ("another controller, /controller, answers run 00003333: /controller2 refuses "
            "to answer it too") in said or (
        "another controller, /controller, publishes /heli/voltages on this ROS domain: "
        "/controller2, started without a run id, refuses to answer run 00003333") in said, said
    t_after = time.monotonic()
    watch.until(lambda: sum(powered(m) for m in watch.measurements_since(t_after)) > 500,
                START, "the graph's controller flying on", [ctrl, sim])


# -- the observer killed and restarted ------------------------------------------------------

PART4 = {"mode": "lqr_integral", "state_source": "estimate",
         "Q": [20.0, 25.0, 90.0, 30.0, 40.0], "R": [1.0, 1.0],
         "estimate_timeout": ESTIMATE_TIMEOUT}


def test_a_restarted_observer_reinitializes_and_meanwhile_the_controller_commands_0_V(
        processes, context, executor):
    watch = Watch(context, executor, estimates=True)
    ctrl = start_node("heli_control", "controller", params=PART4)
    obs = start_node("heli_estimator", "estimator")
    processes += [ctrl, obs]
    watch.until(lambda: interfaces.ESTIMATOR_STATUS in watch.status, START,
                "the observer placed on the controller's poles", [ctrl, obs])
    sim = start_node("heli_plant", "sim", params={"mode": "realtime"})
    processes.append(sim)
    t_start = time.monotonic()
    # LQR with integral action holds pitch and the elevation rate (not the elevation):
    # the rig is held wherever it was when the estimates came (the observer needs a
    # moment to discover the new simulator; meanwhile the controller commands 0 V).
    watch.until(lambda: len(watch.estimates) > 1000 and held(watch, t_start, level=False),
                START, "the rig held on estimates", [ctrl, obs, sim])

    sim_lines = len(sim.lines)
    os.kill(obs.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    obs.popen.wait(timeout=10)
    watch.until(lambda: any(v.v_s == 0.0 and v.v_d == 0.0
                            for t, v in watch.voltages if t >= t_kill),
                5.0, "the controller's safe output", [ctrl, sim])
    last_estimate = max((e for _, e in watch.estimates), key=lambda e: e.seq)
    first_safe = next(v for t, v in watch.voltages
                      if t >= t_kill and v.v_s == 0.0 and v.v_d == 0.0)
    reaction = ns_of(first_safe) - ns_of(last_estimate)
    print(f"\nstale estimates: last estimate seq {last_estimate.seq}, 0 V commanded for "
          f"seq {first_safe.seq}, {reaction * 1e-6:.1f} ms of samples later "
          f"(estimate_timeout {ESTIMATE_TIMEOUT * 1e3:g} ms)")
    assert first_safe.seq > last_estimate.seq
    # More than estimate_timeout after the newest estimate the controller answered (the
    # test may have seen one more, on its way to the controller when the observer died).
    assert (ESTIMATE_TIMEOUT - SAMPLE) * 1e9 < reaction <= (ESTIMATE_TIMEOUT + 5 * SAMPLE) * 1e9, \
        reaction
    # It says so, and the safe output reaches the motors, before the plant's watchdog.
    watch.until(lambda: "state estimates are stale" in ctrl.output(), 5.0,
                "the controller saying the estimates are stale", [ctrl])
    watch.until(lambda: any(not powered(m) for m in watch.measurements_since(t_kill)),
                5.0, "0 V on the motors", [sim])
    assert not any("no voltage for" in ln for ln in sim.lines[sim_lines:]), \
        "the controller kept answering: the plant's watchdog never fired"
    e_kill = watch.last_measurement().elevation
    watch.until(lambda: (watch.last_measurement().elevation < e_kill - 0.05
                         or watch.last_measurement().elevation < -0.475)
                and len(watch.measurements_since(t_kill)) > 500, 10.0,
                "the rig sinking onto its lower stop at 0 V", [ctrl, sim])
    while_stale = [v for t, v in watch.voltages if t >= t_kill and v.seq >= first_safe.seq]
    assert len(while_stale) > 100 and all(v.v_s == 0.0 and v.v_d == 0.0 for v in while_stale)
    # seq by seq: one safe answer per measurement
    seqs = [v.seq for v in while_stale]
    assert seqs == sorted(set(seqs))

    obs2 = start_node("heli_estimator", "estimator")
    processes.append(obs2)
    t_restart = time.monotonic()
    watch.until(lambda: any(t >= t_restart for t, _ in watch.estimates), START,
                "estimates from the restarted observer", [obs2, ctrl, sim])
    t_back, first = next((t, e) for t, e in watch.estimates if t >= t_restart)
    # Re-initialized: it joined a run under way, so its first estimate starts from
    # initial_estimate (zeros) with the measured angles of that sample, not from the
    # dead process's state (nor from the run start's angles: the rig has sunk at 0 V,
    # the last unpowered sample before the estimates came back says). This test's
    # reader may match the new observer after the controller has: its first estimate
    # seen can then come once the rig is lifting again.
    assert first.seq > last_estimate.seq + 100
    meas_by_seq = {m.seq: m for _, m in watch.measurements}
    m0 = meas_by_seq[first.seq]
    sunk = [m for t, m in watch.measurements if t_kill <= t < t_back and not powered(m)]
    assert sunk and sunk[-1].elevation < -0.45, [m.elevation for m in sunk[-3:]]
    assert abs(first.elevation - m0.elevation) < 0.005, (first.elevation, m0.elevation)
    assert abs(first.elevation_rate) < 0.5, first.elevation_rate
    watch.until(lambda: watch.estimates[-1][1].seq > first.seq + 150, 10.0,
                "0.3 s of new estimates", [obs2])
    settled = [e for _, e in watch.estimates if e.seq >= first.seq]
    errors = [(abs(e.elevation - meas_by_seq[e.seq].elevation), e.seq) for e in settled
              if e.seq in meas_by_seq]
    worst, worst_seq = max(errors)
    # A new process on a loaded machine may be descheduled and lose samples (its queue
    # holds 10); it predicts across the gap, within the rig's stops.
    est_seqs = [e.seq for e in settled]
    gaps = [(a, b) for a, b in zip(est_seqs, est_seqs[1:]) if b != a + 1]
    assert worst < 0.01, f"{worst:.4f} rad at seq {worst_seq} (first {first.seq}, gaps {gaps[:5]})"
    # The controller answers the estimates again, says so, and holds the rig.
    watch.until(lambda: "state estimates are back" in ctrl.output(), 5.0,
                "the controller saying estimates are back", [ctrl])
    watch.until(lambda: any(powered(m) for m in watch.measurements_since(t_back)), 5.0,
                "voltages again", [ctrl, sim])
    t_on = next(t for t, m in watch.measurements if t >= t_back and powered(m))
    watch.until(lambda: held(watch, t_on, level=False), 10.0,
                "the rig held on the new estimates", [ctrl, obs2, sim])
    flown = watch.measurements_since(t_on)
    assert max(abs(m.pitch) for m in flown) < 0.1
    unpowered = sum(not powered(m) for m in flown)
    print(f"observer outage {t_back - t_kill:.2f} s ({unpowered} samples at 0 V after the "
          f"first new estimate: the new process catching up); "
          f"estimates within {worst * 1e3:.2f} mrad of the measurement from the restart on "
          f"(samples lost by the new process: {sum(b - a - 1 for a, b in gaps)})")


# -- the recorder killed with SIGKILL ---------------------------------------------------------

CHECKPOINT = 1.0  # s, the recorder's default checkpoint_period


def recorder_service(watch):
    """A call of the recorder's ~/status service (heli_msgs/srv/RecorderStatus):
    {"matched": {topic: publishers}, "counts": {topic: messages taken}}."""
    from heli_msgs.srv import RecorderStatus
    client = watch.node.create_client(RecorderStatus, "/record/status")

    def call() -> dict[str, dict[str, int]]:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(RecorderStatus.Request())
        watch.executor.spin_until_future_complete(future, timeout_sec=10.0)
        status = future.result()
        return {"matched": dict(zip(status.topics, status.publishers)),
                "counts": dict(zip(status.topics, status.messages))}
    return call


def test_a_recorder_killed_mid_run_leaves_a_bag_that_reads_up_to_its_last_checkpoint(
        tmp_path, processes, context, executor):
    """Lockstep, the controller flying the rig: after SIGKILL the bag holds every sample
    from 0 up to what the recorder held a checkpoint period before the kill, bit for bit
    what was published, and reads back (repaired if the kill hit a checkpoint)."""
    from heli_bag import bagio

    from bagtools import gaps, unique_seqs

    watch = Watch(context, executor)
    bag = tmp_path / "bag"
    rec = start_node("heli_record", "record", params={"output": str(bag)})
    ctrl = start_node("heli_control", "controller", params={"mode": "pd"})
    processes += [rec, ctrl]
    # The readers of the measurement: this test, the recorder (its last subscription)
    # and the controller; the simulator starts sample 0 once it has matched all three.
    watch.until(lambda: watch.node.count_subscribers(interfaces.MEASUREMENT) >= 3, START,
                "the recorder and the controller in the graph", [rec, ctrl])
    # ...and, as `heli up` waits, the recorder has matched the controller's voltages
    # (a simulator started before that match leaves the bag's first voltages out).
    recorder = recorder_service(watch)
    watch.until(lambda: recorder()["matched"][interfaces.VOLTAGES] >= 1, START,
                "the recorder matched to the controller's voltages", [rec, ctrl])
    sim = start_node("heli_plant", "sim", params={
        "mode": "lockstep", "lockstep_min_subscribers": 3,
        "initial_state": [0.0, 0.0, -0.3, 0.0, 0.0, 0.0]})
    processes.append(sim)
    watch.until(lambda: len(watch.measurements) > 0, START, "sample 0", [rec, ctrl, sim])
    t_first = watch.measurements[0][0]
    watch.until(lambda: time.monotonic() - t_first > 2.5 * CHECKPOINT, 30.0,
                "2.5 s of lockstep", [rec, ctrl, sim])
    # How far the recorder itself has got (on a busy machine it may lag the loop): what
    # it holds now must be in the bag once a checkpoint has passed.
    held = recorder()["counts"][interfaces.MEASUREMENT]
    t_held = time.monotonic()
    watch.until(lambda: time.monotonic() - t_held > CHECKPOINT + 0.3, 10.0,
                "a checkpoint period", [rec, ctrl, sim])
    os.kill(rec.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    assert rec.popen.wait(timeout=10) == -signal.SIGKILL
    seen_at_kill = max(m.seq for t, m in watch.measurements if t <= t_kill)

    series, notes = bagio.read_bag(bag)
    meas = series[interfaces.MEASUREMENT].messages
    seqs = unique_seqs(meas)
    # This test's own reader may lag the loop on a busy machine (seen: 920 samples
    # behind the recorder): it catches up to the bag's last sample before comparing.
    watch.until(lambda: watch.measurements[-1][1].seq >= seqs[-1], 10.0,
                "this test's reader up to the bag's last sample", [ctrl, sim])
    published = {m.seq: m for _, m in watch.measurements}
    print(f"\nrecorder SIGKILL after {t_kill - t_first:.1f} s of lockstep: this test had "
          f"seen samples up to {seen_at_kill}, {len(meas)} measurements in the bag, the "
          f"recorder held {held} {CHECKPOINT + 0.3:g} s before the kill; notes {notes}")
    assert seqs[0] == 0 and not gaps(seqs), gaps(seqs)[:5]
    assert len(meas) >= held, (len(meas), held)
    # bit for bit what went out (same numbers, same stamps)
    assert sum(m.seq in published for m in meas) > 0.5 * len(meas)
    for m in (m for m in meas if m.seq in published):  # this test may have dropped some
        p = published[m.seq]
        assert (m.pitch, m.elevation, m.travel, m.v_f, m.v_b) == \
            (p.pitch, p.elevation, p.travel, p.v_f, p.v_b)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == \
            (p.header.stamp.sec, p.header.stamp.nanosec)
    volts = unique_seqs(series[interfaces.VOLTAGES].messages)
    assert volts[0] == 0 and not gaps(volts) and volts[-1] >= seqs[-1] - 1000
    truth = unique_seqs(series[interfaces.STATE_TRUE].messages)
    assert truth[0] == 0 and not gaps(truth) and truth[-1] >= seqs[-1] - 1000
    assert interfaces.CONTROLLER_STATUS in series  # the gains in force are in the bag too


# -- voltages at 10 times the rate ------------------------------------------------------------

FLOOD_SECONDS = 60.0
WARM_UP = 20.0  # s: DDS history pools and Python's allocator arenas fill up meanwhile
#: Allowed RSS growth after the warm-up. A per-message leak of the smallest Python
#: object (a 28-byte int) over the 200 000 commands after the warm-up would add 5.3 MiB;
#: the allocator and DDS grow in steps of up to a page run.
RSS_TOLERANCE_KIB = 2048


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for pid {pid}")


def test_a_simulator_flooded_with_voltages_at_10x_its_rate_keeps_its_memory_and_the_newest_wins(
        processes, context, executor):
    """Commands numbered as heli_bench.flood numbers them (how fresh the applied one is,
    and the commands/s sent: `make bench`)."""
    watch = Watch(context, executor)
    pub = watch.node.create_publisher(Voltages, interfaces.VOLTAGES, interfaces.PUBLISH_QOS)
    # The flood answers the newest sample this process has seen; on a loaded machine
    # that lags by more than the default 0.1 s, and the simulator rightly drops such
    # stale answers: a command_timeout above the lag, as heli_bench.flood sets.
    sim = start_node("heli_plant", "sim", params={
        "mode": "realtime", "initial_state": [0.0, 0.0, -0.48, 0.0, 0.0, 0.0],
        "command_timeout": flood.COMMAND_TIMEOUT})
    processes.append(sim)
    watch.until(lambda: len(watch.measurements) > 10 and pub.get_subscription_count() >= 1,
                START, "the simulator running and matched", [sim])
    del watch.measurements[:-1]  # the newest stays: the first command answers it
    rss: list[tuple[float, int]] = []

    def sample_rss(t: float) -> None:
        assert sim.poll() is None, sim.output()
        rss.append((t, rss_kib(sim.pid)))

    sent = flood.flood(pub, Voltages(), FLOOD_SECONDS,
                       lambda: executor.spin_once(timeout_sec=0.0001),
                       watch.last_measurement, sample_rss)

    base = [kib for t, kib in rss if WARM_UP <= t < WARM_UP + 5.0]
    end = [kib for t, kib in rss if t >= FLOOD_SECONDS - 5.0]
    growth = statistics.median(end) - statistics.median(base)
    print(f"\nflood: {len(sent)} commands in {FLOOD_SECONDS:g} s; simulator "
          f"RSS {rss[0][1]} KiB at start, {statistics.median(base):.0f} KiB after "
          f"{WARM_UP:g} s, {statistics.median(end):.0f} KiB at the end "
          f"(growth {growth:+.0f} KiB, max {max(k for _, k in rss)} KiB)")
    print("RSS KiB by second: " + " ".join(str(k) for _, k in rss))
    assert growth <= RSS_TOLERANCE_KIB, rss

    # The newest command wins: the voltage applied over each sample is a command sent
    # just before it (never an older one taken after a newer), read back from v_f + v_b.
    flown = watch.measurements
    start = next(k for k, (_, m) in enumerate(flown) if powered(m))  # the first command
    # A simulator descheduled for command_timeout on this shared machine runs its
    # timer before the commands that queued meanwhile, and its watchdog fires: such
    # samples carry 0 V and are said in its log.
    watchdog = sum(not powered(m) for _, m in flown[start:])
    if watchdog:
        watch.until(lambda: "no voltage for" in sim.output(), 5.0,
                    "the simulator saying its watchdog fired", [sim])
    taken = [(ns_of(m), flood.code_of(m.v_f, m.v_b)) for _, m in flown[start:] if powered(m)]
    numbers = [i for _, i, _ in flood.applied(taken, sent)]
    for before, after in zip(numbers, numbers[1:]):
        assert after >= before, f"command {after} applied after the newer {before}"
    # Commands from all through the flood were applied, its first tenth to its last.
    assert numbers[0] < len(sent) // 10 and numbers[-1] > len(sent) - len(sent) // 10, \
        (numbers[0], numbers[-1], len(sent))
    print(f"{len(taken)} samples applied a command; {watchdog} of {len(flown) - start} "
          "held at 0 V by the watchdog")
