"""`heli up`: scenarios by name, stop at the duration in sim time, Ctrl-C stops
everything, and a node that dies (at start or mid-run) ends the run, named."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

import graph
from bagtools import read_without_project

SCENARIOS = Path(__file__).parent / "scenarios"


def heli(*args, env_extra=None, **kw):
    env = dict(os.environ, HELI_CONFIG_PATH=str(SCENARIOS), **(env_extra or {}))
    return subprocess.Popen(["heli", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, start_new_session=True, **kw)


def children(pid: int) -> dict[int, str]:
    """{pid: command line} of the direct children of pid."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
    return out


def recorded(bag: Path) -> int:
    import yaml
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        return int(meta["rosbag2_bagfile_information"]["message_count"])
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return 0


def finish(proc, timeout=45):
    return graph.finish(proc, timeout)


def alive(pids) -> list[int]:
    """The pids of pids that still run (not reaped and not zombies)."""
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.append(pid)
    return out


def node_pids(proc, names, timeout=30.0) -> dict[str, int]:
    """{name: pid} of heli up's node processes, once every named one runs."""
    deadline = time.monotonic() + timeout
    found: dict[str, int] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        for pid, cmd in children(proc.pid).items():
            for name in names:
                if f"/{name} " in cmd + " ":
                    found[name] = pid
        if set(found) == set(names):
            return found
        time.sleep(0.05)
    pytest.fail(f"heli up did not start {sorted(set(names) - set(found))}")


def test_a_scenario_by_name_runs_to_its_duration_in_sim_time_and_stops_everything():
    proc = heli("up", "open_loop", "--duration", "1.5")
    nodes = node_pids(proc, ("sim", "open_loop"))
    code, out = finish(proc)
    assert code == 0, out
    assert "[sim] [INFO]" in out  # each line prefixed with its node
    assert "duration 1.5 s reached" in out
    sim_line = next(ln for ln in out.splitlines() if "samples," in ln)
    samples = int(sim_line.split("lockstep: ")[1].split()[0])
    assert samples == 750, sim_line  # the simulator holds at stop_at: exactly 1.5 s
    assert not alive(nodes.values()), nodes


def test_ctrl_c_stops_the_run_and_closes_the_bag(tmp_path):
    bag = tmp_path / "bag"
    proc = heli("up", "open_loop", "--duration", "1000", "--record", str(bag))
    deadline = time.monotonic() + 30
    while recorded(bag) < 500:  # mid-run: the recorder's checkpoints say how far
        assert time.monotonic() < deadline and proc.poll() is None, "did not start"
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    code, out = finish(proc)
    assert code == 0, out
    assert "stopped by SIGINT" in out and "[record]" in out and "closed" in out
    topics = read_without_project(bag)
    seqs = sorted(set(topics["/heli/measurement"]["seqs"]))
    assert seqs and seqs == list(range(len(seqs)))


def test_a_node_that_dies_mid_run_ends_the_run_named(tmp_path):
    bag = tmp_path / "bag"
    proc = heli("up", "open_loop", "--duration", "1000", "--record", str(bag))
    victim = node_pids(proc, ("sim", "open_loop"))["open_loop"]
    deadline = time.monotonic() + 30
    while recorded(bag) < 500:  # mid-run: the recorder's checkpoints say samples flow
        assert time.monotonic() < deadline and proc.poll() is None, "did not run"
        time.sleep(0.1)
    kids = children(proc.pid)
    os.kill(victim, signal.SIGKILL)
    code, out = finish(proc)
    assert code == 1, out
    assert "node 'open_loop' died (killed by SIGKILL)" in out
    assert not alive(kids), kids


def test_a_node_refusing_its_configuration_at_start_is_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((SCENARIOS / "open_loop.yaml").read_text().replace("v_s: 6.6", "v_s: 99.0"))
    code, out = finish(heli("up", str(bad)))
    assert code == 1, out
    assert "node 'open_loop' died (exit status" in out


def test_an_unknown_scenario_is_refused_with_the_known_ones():
    code, out = finish(heli("up", "no_such_scenario"))
    assert code == 2 and "no scenario named 'no_such_scenario'" in out and "open_loop" in out


def test_composed_runs_every_node_in_one_process_and_records_every_sample(tmp_path):
    from heli_bag.bagio import read_bag

    from bagtools import gaps, unique_seqs

    bag = tmp_path / "bag"
    proc = heli("up", "open_loop", "--duration", "2.0", "--composed", "--record", str(bag))
    # One child: the composed process holds the simulator, open_loop and the recorder.
    deadline = time.monotonic() + 20
    kids = {}
    while time.monotonic() < deadline and not kids:
        kids = children(proc.pid)
        time.sleep(0.05)
    code, out = finish(proc)
    assert code == 0, out
    assert len(kids) == 1 and "composed" in next(iter(kids.values())), kids
    assert "all in one process" in out
    series, _notes = read_bag(bag)
    seqs = unique_seqs(series["/heli/measurement"].messages)
    assert seqs[0] == 0 and seqs[-1] >= 1000 and not gaps(seqs), out
    assert not gaps(unique_seqs(series["/heli/voltages"].messages))


def allowed_cpus(pid: int) -> set[str]:
    """Cpus_allowed_list of every thread of pid."""
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            status = (task / "status").read_text()
        except OSError:
            continue
        out.add(next(ln.split(":", 1)[1].strip() for ln in status.splitlines()
                     if ln.startswith("Cpus_allowed_list")))
    return out


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_cpu_puts_each_named_process_and_all_its_threads_on_its_cpus():
    first, second = sorted(os.sched_getaffinity(0))[:2]
    proc = heli("up", "open_loop", "--duration", "30", "--cpu", f"sim={first}",
                "--cpu", f"open_loop={second}")
    try:
        seen: dict[str, set[str]] = {}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(seen) < 2:
            for pid, cmd in children(proc.pid).items():
                for name in ("sim", "open_loop"):
                    if f"lib/heli_{'plant' if name == 'sim' else 'control'}/{name} " in cmd + " ":
                        threads = allowed_cpus(pid)
                        if len(list(Path(f"/proc/{pid}/task").iterdir())) > 3:  # rclpy up
                            seen[name] = threads
            time.sleep(0.2)
        assert seen == {"sim": {str(first)}, "open_loop": {str(second)}}, seen
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        code, out = finish(proc)
    assert code == 0, out


@pytest.mark.parametrize("arg, says", [
    ("sim", "must be NODE=CPUS"), ("sim=x", "must be NODE=CPUS"), ("sim=2-1", "must be NODE=CPUS"),
    ("sim=4096", "CPU [4096] not available"), ("nobody=0", "--cpu for ['nobody']"),
])
def test_a_bad_cpu_is_refused_before_anything_starts(arg, says, monkeypatch, capfd):
    """In this process, as the command runs (heli_bringup.cli.main): nothing started."""
    from heli_bringup.cli import main

    monkeypatch.setenv("HELI_CONFIG_PATH", str(SCENARIOS))
    assert main(["up", "open_loop", "--cpu", arg]) == 2
    out, err = capfd.readouterr()
    assert says in out + err and "[heli up]" not in out, out + err
    assert main(["up", "open_loop", "--cpu", "sim=0", "--cpu", "sim=0"]) == 2
    out, err = capfd.readouterr()
    assert "given twice" in out + err and "[heli up]" not in out, out + err


def test_heli_up_refusing_a_bad_cpu_exits_2_saying_why():
    """The refusal as the process a user starts: its exit status and its words."""
    code, out = finish(heli("up", "open_loop", "--cpu", "sim=4096"))
    assert code == 2 and "CPU [4096] not available" in out, out


BRIDGE_SCENARIO = """
heli_scenario:
  ros__parameters:
    nodes: [heli_hardware/bridge, heli_control/open_loop]
    mode: realtime
    duration: 600.0
bridge:
  ros__parameters:
    board_type: emulated
    board_watchdog: 1.0
    emulated.record: {record}
open_loop:
  ros__parameters:
    v_s: 8.0
"""


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGHUP])
def test_the_graph_stops_at_0_volts_when_heli_up_dies_or_loses_its_terminal(tmp_path, how):
    """heli up killed outright (nothing of it runs to stop its nodes) or hung up on:
    within 2 s no process of the run remains, and the board was left at 0 V, closed,
    after the motors had run at 4 V each."""
    record = tmp_path / "board.json"
    scenario = tmp_path / "rig.yaml"
    scenario.write_text(BRIDGE_SCENARIO.format(record=record))
    proc = heli("up", str(scenario))
    nodes = node_pids(proc, ("bridge", "open_loop"))
    lines: list[str] = []
    deadline = time.monotonic() + 30
    while not any("following /heli/voltages" in ln for ln in lines):
        assert time.monotonic() < deadline, "".join(lines)
        lines.append(proc.stdout.readline())
    # The rig flies at 4 V for half a second: the run's length, not a wait (the bridge
    # writes 4 V from the sample that said it follows the voltages).
    time.sleep(0.5)
    os.kill(proc.pid, how)
    killed = time.monotonic()
    while alive(nodes.values()) and time.monotonic() - killed < 2.0:
        time.sleep(0.02)
    left = alive(nodes.values())
    proc.wait(timeout=30)
    assert not left, f"still running 2 s after {how.name} of heli up: {left} of {nodes}"
    import json
    data = json.loads(record.read_text())
    assert data["max_abs_written"] == 4.0  # the motors ran...
    assert data["last_analog"] == [0.0, 0.0] and data["closed"]  # ...and were left at 0 V


def test_a_realtime_recording_holds_every_measurement_from_the_simulators_first():
    """The clean start: in realtime the simulator's sample 0 waits until the scenario's
    nodes and the recorder have matched its topics, so the bag starts at seq 0 and no
    recorded voltage answers a measurement missing from it."""
    import tempfile

    from heli_bag.bagio import read_bag

    from bagtools import assert_loop_delay_recorded, unique_seqs

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        proc = heli("up", "part4_observer", "--realtime", "--duration", "3",
                    "--record", str(bag))
        code, out = finish(proc, timeout=90)
        assert code == 0, out
        assert "sim waits for" in out and "graph ready after" in out, out
        # the recorder runs in the simulator's process: its lines are the sim's
        assert "(in sim's process)" in out and "[sim] [INFO]" in out and "[record]" not in \
            [ln.split()[0] for ln in out.splitlines() if ln.startswith("[")], out
        series, _notes = read_bag(bag)
        assert_loop_delay_recorded(bag, series, series["/heli/measurement"].messages[0].run_id)
    measured = set(unique_seqs(series["/heli/measurement"].messages))
    answered = set(unique_seqs(series["/heli/voltages"].messages))
    # every sample the simulator published (its steps, and the first), each once
    published = int(re.search(r"realtime: (\d+) samples", out).group(1)) + 1
    assert sorted(m.seq for m in series["/heli/measurement"].messages) == list(range(published))
    assert sorted(m.seq for m in series["/heli/state_true"].messages) == list(range(published))
    assert len(measured) > 1000, len(measured)
    missing = sorted(answered - measured)
    assert not missing, f"voltages answer measurements not in the bag: {missing[:10]}"
    assert min(unique_seqs(series["/heli/state_true"].messages)) == 0


def _scheduling(pid: int) -> tuple[set[tuple[int, int]], int, int]:
    """({(policy, priority)} of every thread of pid, its nice, its locked memory in kB)."""
    threads = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            threads.add((os.sched_getscheduler(int(tid)),
                         os.sched_getparam(int(tid)).sched_priority))
        except OSError:
            continue  # a thread that ended meanwhile
    status = Path(f"/proc/{pid}/status").read_text()
    locked = int(next(ln for ln in status.splitlines() if ln.startswith("VmLck:")).split()[1])
    return threads, os.getpriority(os.PRIO_PROCESS, pid), locked


def _rt_run(tmp_path, *prefix):
    proc = subprocess.Popen(
        [*prefix, "heli", "up", "open_loop", "--realtime", "--rt", "--rt-priority", "70",
         "--duration", "3", "--record", str(tmp_path / "bag")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, HELI_CONFIG_PATH=str(SCENARIOS)), start_new_session=True)
    pids = node_pids(proc, ("sim", "open_loop", "record"))
    # Samples flowing and recorded (the recorder's checkpoints say so): every node's
    # executor and DDS threads exist by then.
    deadline = time.monotonic() + 30
    while recorded(tmp_path / "bag") < 100:
        assert time.monotonic() < deadline and proc.poll() is None, "did not run"
        time.sleep(0.05)
    seen = {name: _scheduling(pid) for name, pid in pids.items()}
    code, out = finish(proc)
    return code, out, seen


def test_rt_puts_every_thread_of_the_loop_at_sched_fifo_locked_and_the_recorder_beside_it(
        tmp_path):
    code, out, seen = _rt_run(tmp_path)
    assert code == 0, out
    for name in ("sim", "open_loop"):
        threads, _nice, locked = seen[name]
        assert threads == {(os.SCHED_FIFO, 70)}, (name, threads)
        assert locked > 0, (name, "memory not locked")
    threads, nice, _ = seen["record"]
    assert threads == {(os.SCHED_OTHER, 0)} and nice == 10, (threads, nice)
    assert "refused" not in out, out


def test_rt_where_the_machine_refuses_says_how_to_allow_it_and_the_run_goes_on(tmp_path):
    # Without CAP_SYS_NICE and with an rtprio limit of 0, as for a user by default.
    code, out, seen = _rt_run(tmp_path, "setpriv", "--bounding-set=-sys_nice",
                              "--inh-caps=-sys_nice", "prlimit", "--rtprio=0", "--")
    assert code == 0, out
    assert "duration 3 s reached" in out
    for name in ("sim", "open_loop"):
        line = next(ln for ln in out.splitlines()
                    if ln.startswith(f"[{name}]") and "SCHED_FIFO" in ln)
        assert "priority 70 refused" in line and "rtprio limit 0" in line, line
        assert "ulimit -r" in line and "CAP_SYS_NICE" in line, line
        assert seen[name][0] == {(os.SCHED_OTHER, 0)}, seen[name]


def test_allow_tuning_without_the_foxglove_bridge_is_refused_before_anything_starts(capsys):
    from heli_bringup.cli import main

    assert main(["up", "part2_pd", "--allow-tuning"]) == 2
    assert "--allow-tuning lets the Foxglove bridge's clients retune parameters: it needs " \
           "--foxglove" in capsys.readouterr().err


def test_json_prints_the_runs_outcome_alone_on_stdout_and_the_nodes_lines_on_stderr():
    import json

    done = subprocess.run(["heli", "up", "open_loop", "--duration", "0.5", "--json"],
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, HELI_CONFIG_PATH=str(SCENARIOS)))
    assert done.returncode == 0, done.stderr
    outcome = json.loads(done.stdout)
    assert outcome["status"] == 0 and outcome["mode"] == "lockstep"
    assert outcome["scenario"] == "open_loop" and outcome["sim_time_s"] == 0.5
    assert outcome["bag"] is None and outcome["died"] == {}
    assert "[sim] [INFO]" in done.stderr and "lockstep: 250 samples" in done.stderr
