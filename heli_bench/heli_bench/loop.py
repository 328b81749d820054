"""Closed-loop benchmark of the real node graph: the Part IV graph as `heli up` runs it
in realtime (the simulator with the recorder in its process, the estimator and the
controller on estimates each in its own) at 250, 500 and 1000 Hz; at 500 Hz once more
with the recorder in a process of its own (`..._recorder_apart`, what composing it
with the plant buys); the same graph in lockstep, and the same realtime loop with every
node in one process on one executor (`composed`).

Figures, per run: achieved sample rate, loop latency from a measurement's stamp to
the arrival at the simulator of the voltage that answers it (p50/p99/max), the share
of samples whose voltage arrived before the next sample (deadline met), CPU % of one
core per process. Each realtime figure stands beside the bare rclpy ring of the same
shape measured in the same run (heli_bench.ring): the difference in deadline points
and the p50/p99 differences and ratios; a row with `--rt` or CPU hogs beside the ring in
the same setting (`ring_500hz_rt`, `ring_500hz_beside_2_hogs`, ...). `run() -> dict`
(flat, named numbers) joins `make bench`.

What the viewers cost the loop, in the same run as the 500 Hz row without them: the
same graph with the Foxglove bridge and one connected client subscribed to every
channel (the protocol's reference client, test/foxglove_client, on this machine), and
with `heli scope` open in a real X window (Xvfb) at its default CPU budget: the loop's
deadlines beside the row without it (`..._with_scope_deadline_minus_plain_points`) and
what the scope drew meanwhile, as it reports it (`..._scope_fps` over its last 2 s,
`..._scope_frame_cpu_p50_ms`). A row that cannot run here (no node, no Xvfb) says why
instead of its figures.

The loop first (`heli up --rt`), in the same run: the 500 Hz graph with its loop nodes
at SCHED_FIFO (memory locked, the recorder at nice 10) quiet, and beside two busy-loop
CPU hogs with and without it; and the lockstep graph with it (`lockstep_part4_rt`, and
its ratio to the row without). Where the machine refuses real-time scheduling, the row
says so (`..._rt_refused`) beside its figures (then measured at normal priority).
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from pathlib import Path

from heli_bringup import processes
from heli_bringup.scenario import find_scenario

ROOT = Path(os.environ.get("HELI_ROOT", Path(__file__).resolve().parents[2]))
CLIENT = ROOT / "test" / "foxglove_client" / "client.cjs"

SCENARIO = "part4_observer"
WARMUP_S = 3.0
WINDOW_S = 8.0
GRAPH = (("heli_record", "record", "record"), ("heli_estimator", "estimator", "estimator"),
         ("heli_control", "controller", "controller"))


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_for(proc, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(text in line for line in proc.lines):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.name} exited:\n{proc.output()}")
        time.sleep(0.05)
    raise RuntimeError(f"{proc.name}: no '{text}' within {timeout} s:\n{proc.output()}")


def _summary(sim_output: str, tag: str) -> dict:
    out = {}
    m = re.search(r"(\d+) samples, ([\d.]+) s simulated in ([\d.]+) s wall", sim_output)
    if m:
        out[f"{tag}_samples_per_s"] = int(m.group(1)) / float(m.group(3))
        out[f"{tag}_realtime_factor"] = float(m.group(2)) / float(m.group(3))
    m = re.search(r"loop latency p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
                  r"deadline met ([\d.]+)% of (\d+) samples", sim_output)
    if m:
        out[f"{tag}_latency_p50_ms"] = float(m.group(1))
        out[f"{tag}_latency_p99_ms"] = float(m.group(2))
        out[f"{tag}_latency_max_ms"] = float(m.group(3))
        out[f"{tag}_deadline_met_pct"] = float(m.group(4))
    return out


#: `heli up --cpu` layout measured against none: the simulator (and the recorder in its
#: process) and the controller share one CPU, the estimator the other (the loop's path
#: crosses cores once each way).
PINNED = {"sim": {0}, "controller": {0}, "estimator": {1}}


#: The SCHED_FIFO priority of the --rt rows (heli up's default).
RT_PRIORITY = 80
#: A CPU hog: a busy loop at normal priority that ends when its starter does.
HOG = "import os\np = os.getppid()\nwhile os.getppid() == p:\n    pass\n"


def _hogs(n: int) -> list[processes.NodeProcess]:
    import sys

    return [processes.start(f"hog{i}", [sys.executable, "-c", HOG]) for i in range(n)]


def _scheduling_env(name: str, rt: int | None) -> dict | None:
    """As heli up --rt: the loop's nodes at SCHED_FIFO rt, the recorder beside them."""
    if rt is None:
        return None
    from heli_bringup.plan import BESIDE_NICE
    from heli_common.priority import NICE_ENV, RT_ENV

    env = dict(os.environ)
    if name == "record":
        env[NICE_ENV] = str(BESIDE_NICE)
    else:
        env[RT_ENV] = str(rt)
    return env


class Skipped(RuntimeError):
    """A viewer row that cannot run on this machine; the message says why."""


def _foxglove_viewer() -> list[processes.NodeProcess]:
    """The bridge and one reference client subscribed to every channel."""
    import shutil

    if shutil.which("node") is None or not (CLIENT.parent / "node_modules").is_dir():
        raise Skipped(f"needs node and the reference client in {CLIENT.parent} "
                      "(make foxglove-client)")
    bridge = processes.start_node("heli_foxglove", "bridge", name="foxglove",
                                  params={"port": 0})
    _wait_for(bridge, "Foxglove WebSocket server on", 60)
    url = next(m.group(1) for line in bridge.lines
               if (m := re.search(r"server on (ws://[\d.]+:\d+)", line)))
    client = processes.start("foxglove-client",
                             ["node", str(CLIENT), url, "--all", "--seconds", "3600"])
    return [bridge, client]


def _scope_viewer(seconds: float) -> list[processes.NodeProcess]:
    """An X server (Xvfb) and `heli scope` in a window on it, for `seconds`."""
    import shutil
    import subprocess

    if shutil.which("Xvfb") is None:
        raise Skipped("needs Xvfb (Debian: apt-get install xvfb)")
    read, write = os.pipe()
    xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0",
                             "1600x1000x24", "-nolisten", "tcp"], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    os.close(write)
    with os.fdopen(read) as f:
        display = f.readline().strip()
    server = processes.NodeProcess("xvfb", ["Xvfb"], xvfb)
    env = {k: v for k, v in os.environ.items() if k != "QT_QPA_PLATFORM"}
    env["DISPLAY"] = f":{display}"
    scope = processes.start("scope", ["heli", "scope", "--duration", f"{seconds:g}"], env=env)
    return [server, scope]


def _plant_with_recorder(params_file: str, bag: Path, rate_hz: float,
                         cpus: set[int] | None, env: dict | None) -> processes.NodeProcess:
    """The simulator and the recorder in one process, as `heli up` runs them in
    realtime (heli_bringup.plan.Plan.recorder_with_plant)."""
    argv = [str(processes.executable_path("heli_bringup", "composed")),
            "--wait-for", "estimator,controller", "record", "sim",
            "--ros-args", "--params-file", params_file, "-p", f"record:output:={bag}",
            "-p", f"sim:rate_hz:={rate_hz}", "-p", "sim:mode:=realtime"]
    return processes.start("sim", argv, cpus=cpus, env=env)


def row_tag(rate_hz: float, cpus: dict | None = None, beside: str | None = None,
            rt: int | None = None, hogs: int = 0, recorder_apart: bool | None = None) -> str:
    """The name a realtime_graph row's figures start with; the recorder's layout is
    named only where it is not heli up's (apart exactly with rt)."""
    layout = "" if recorder_apart is None or recorder_apart == (rt is not None) \
        else f"_recorder_{'apart' if recorder_apart else 'with_plant'}"
    return (f"realtime_{rate_hz:g}hz{layout}" + ("_pinned" if cpus else "")
            + (f"_with_{beside}" if beside else "") + ("_rt" if rt else "")
            + (f"_beside_{hogs}_hogs" if hogs else ""))


def realtime_graph(rate_hz: float, window_s: float = WINDOW_S,
                   cpus: dict[str, set[int]] | None = None, beside: str | None = None,
                   rt: int | None = None, hogs: int = 0,
                   recorder_apart: bool | None = None) -> dict:
    """The Part IV graph in realtime at rate_hz as `heli up` runs it: the recorder in
    the simulator's process (with rt: in a process of its own; recorder_apart says
    otherwise), the estimator and the controller each in its own, on the CPUs named in
    cpus, if any;
    beside it a viewer: 'foxglove' (the bridge and one client) or 'scope' (heli scope
    in an Xvfb window); rt: the loop's nodes at SCHED_FIFO rt as with heli up --rt;
    hogs: busy-loop processes beside it."""
    params_file = str(find_scenario(SCENARIO))
    cpus = cpus or {}
    if recorder_apart is None:
        recorder_apart = rt is not None
    tag = row_tag(rate_hz, cpus=cpus, beside=beside, rt=rt, hogs=hogs,
                  recorder_apart=recorder_apart)
    with tempfile.TemporaryDirectory(prefix="heli-bench-") as tmp:
        nodes = []
        try:
            if beside == "foxglove":
                nodes += _foxglove_viewer()
            elif beside == "scope":
                nodes += _scope_viewer(WARMUP_S + window_s + 30.0)
        except Skipped as why:
            processes.stop(nodes)
            return {f"{tag}_skipped": str(why)}
        try:
            nodes += _hogs(hogs)
            for package, exe, name in GRAPH:
                if name == "record" and not recorder_apart:
                    continue
                params = {"sample_time": 1.0 / rate_hz} if name == "estimator" else {}
                if name == "record":
                    params = {"output": str(Path(tmp) / "bag")}
                nodes.append(processes.start_node(package, exe, name=name,
                                                  params_files=[params_file], params=params,
                                                  cpus=cpus.get(name),
                                                  env=_scheduling_env(name, rt)))
            if recorder_apart:
                sim = processes.start_node("heli_plant", "sim", name="sim",
                                           params_files=[params_file],
                                           params={"rate_hz": rate_hz, "mode": "realtime"},
                                           cpus=cpus.get("sim"), env=_scheduling_env("sim", rt))
            else:
                sim = _plant_with_recorder(params_file, Path(tmp) / "bag", rate_hz,
                                           cpus.get("sim"), _scheduling_env("sim", rt))
            nodes.append(sim)
            _wait_for(sim, "realtime at", 60)
            time.sleep(WARMUP_S)
            cpu0 = {p.name: cpu_seconds(p.pid) for p in nodes}
            t0 = time.monotonic()
            time.sleep(window_s)
            wall = time.monotonic() - t0
            cpu = {p.name: 100.0 * (cpu_seconds(p.pid) - cpu0[p.name]) / wall for p in nodes}
        finally:
            processes.stop(nodes)
    out = _summary(sim.output(), tag)
    if not out:
        raise RuntimeError(f"{tag}: no summary from the simulator:\n{sim.output()}")
    out[f"{tag}_achieved_hz"] = out.pop(f"{tag}_samples_per_s")
    out.pop(f"{tag}_realtime_factor", None)
    for name, pct in cpu.items():
        if not name.startswith("hog"):
            out[f"{tag}_cpu_{name}_pct"] = pct
    scope = next((p for p in nodes if p.name == "scope"), None)
    if scope is not None:
        out.update(scope_figures(scope.output(), tag))
    refused = [ln for p in nodes for ln in p.lines if "--rt:" in ln and "refused" in ln]
    if refused:
        out[f"{tag}_rt_refused"] = refused[0]
    return out


#: `heli scope --duration`'s closing line: its frame rate and frame CPU (FrameStats.summary).
_SCOPE_DREW = re.compile(r"(?P<fps>[\d.]+) fps, frame [\d.]+ ms \(p95 [\d.]+; "
                         r"CPU (?P<cpu>[\d.]+)\)")


def scope_figures(output: str, tag: str) -> dict:
    """The frame rate and frame CPU heli scope reported on closing, else its last words."""
    found = _SCOPE_DREW.findall(output)
    if not found:
        return {f"{tag}_scope_report_missing": output[-300:]}
    fps, cpu = found[-1]
    return {f"{tag}_scope_fps": float(fps), f"{tag}_scope_frame_cpu_p50_ms": float(cpu)}


def lockstep_graph(seconds: float = WINDOW_S, rt: int | None = None) -> dict:
    """The Part IV graph in lockstep (recorder included): sim seconds per wall second;
    rt: the loop's nodes at SCHED_FIFO rt as with heli up --rt."""
    params_file = str(find_scenario(SCENARIO))
    tag = "lockstep_part4" + ("_rt" if rt else "")
    with tempfile.TemporaryDirectory(prefix="heli-bench-") as tmp:
        nodes = []
        try:
            for package, exe, name in GRAPH:
                params = {"use_sim_time": True}
                if name == "record":
                    params["output"] = str(Path(tmp) / "bag")
                nodes.append(processes.start_node(package, exe, name=name,
                                                  params_files=[params_file], params=params,
                                                  env=_scheduling_env(name, rt)))
            # The observer placed (its first design imports scipy: seconds on a busy
            # machine), so that the window times the loop, not the start.
            _wait_for(next(p for p in nodes if p.name == "estimator"), "poles:", 60)
            # Readers of the measurement: estimator and recorder (on sim time the
            # controller on estimates has no watch on the measurements).
            sim = processes.start_node("heli_plant", "sim", name="sim",
                                       params_files=[params_file],
                                       params={"mode": "lockstep",
                                               "lockstep_min_subscribers": 2},
                                       env=_scheduling_env("sim", rt))
            nodes.append(sim)
            _wait_for(sim, "lockstep at", 60)
            time.sleep(seconds)
        finally:
            processes.stop(nodes)
    out = _summary(sim.output(), tag)
    if not out:
        raise RuntimeError(f"lockstep: no summary from the simulator:\n{sim.output()}")
    refused = [ln for p in nodes for ln in p.lines if "--rt:" in ln and "refused" in ln]
    if refused:
        out[f"{tag}_rt_refused"] = refused[0]
    return out


def _start_composed(tmp: Path, *params: str) -> processes.NodeProcess:
    """The Part IV graph and a recorder (bag in tmp) in one `composed` process, with
    the scenario's params file and these `node:name:=value` overrides."""
    overrides = [arg for p in (f"record:output:={tmp / 'bag'}", *params) for arg in ("-p", p)]
    return processes.start("composed", processes.python_module_argv(
        "heli_bringup.composed", "record", "estimator", "controller", "sim",
        "--ros-args", "--params-file", str(find_scenario(SCENARIO)), *overrides))


def composed_graph(rate_hz: float = 500.0, window_s: float = WINDOW_S) -> dict:
    """The same realtime graph with every node in one process on one executor."""
    tag = f"composed_{rate_hz:g}hz"
    with tempfile.TemporaryDirectory(prefix="heli-bench-") as tmp:
        proc = _start_composed(Path(tmp), f"sim:rate_hz:={rate_hz}", "sim:mode:=realtime",
                               f"estimator:sample_time:={1.0 / rate_hz}")
        try:
            _wait_for(proc, "realtime at", 60)
            time.sleep(WARMUP_S)
            c0, t0 = cpu_seconds(proc.pid), time.monotonic()
            time.sleep(window_s)
            cpu = 100.0 * (cpu_seconds(proc.pid) - c0) / (time.monotonic() - t0)
        finally:
            processes.stop([proc])
    out = _summary(proc.output(), tag)
    if not out:
        raise RuntimeError(f"{tag}: no summary:\n{proc.output()}")
    out[f"{tag}_achieved_hz"] = out.pop(f"{tag}_samples_per_s")
    out.pop(f"{tag}_realtime_factor", None)
    out[f"{tag}_cpu_process_pct"] = cpu
    return out


def composed_lockstep(seconds: float = WINDOW_S) -> dict:
    """The lockstep Part IV graph (recorder included) with every node in one process."""
    with tempfile.TemporaryDirectory(prefix="heli-bench-") as tmp:
        proc = _start_composed(Path(tmp), "sim:mode:=lockstep",
                               "sim:lockstep_min_subscribers:=2",
                               *(f"{name}:use_sim_time:=true"
                                 for name in ("record", "estimator", "controller")))
        try:
            _wait_for(proc, "lockstep at", 60)
            time.sleep(seconds)
        finally:
            processes.stop([proc])
    out = _summary(proc.output(), "composed_lockstep_part4")
    if not out:
        raise RuntimeError(f"composed lockstep: no summary:\n{proc.output()}")
    return out


def beside_ring(figures: dict, tag: str, ring: dict, ring_tag: str) -> dict:
    """The graph's deadline rate, p50 and p99 against the ring's measured in the same
    run: differences (points, ms) and ratios."""
    out = {}
    g = lambda key: figures.get(f"{tag}_{key}")  # noqa: E731
    r = lambda key: ring.get(f"{ring_tag}_{key}")  # noqa: E731
    if g("deadline_met_pct") is not None and r("deadline_met_pct") is not None:
        out[f"{tag}_deadline_minus_ring_points"] = g("deadline_met_pct") - r("deadline_met_pct")
    for q in ("p50", "p99"):
        ours, base = g(f"latency_{q}_ms"), r(f"latency_{q}_ms")
        if ours is not None and base:
            out[f"{tag}_{q}_minus_ring_ms"] = ours - base
            out[f"{tag}_{q}_over_ring_ratio"] = ours / base
    return out


def ring_row(rate_hz: float, rt: int | None = None, hogs: int = 0) -> tuple[dict, str]:
    """The bare ring at rate_hz in the setting of a graph row (--rt, CPU hogs beside it):
    its figures and their tag."""
    from heli_bench import ring

    tag = f"ring_{rate_hz:g}hz" + ("_rt" if rt else "") + (f"_beside_{hogs}_hogs" if hogs else "")
    beside = _hogs(hogs)
    try:
        return ring.measure(rate_hz, WINDOW_S, rt=rt, tag=tag), tag
    finally:
        processes.stop(beside, grace=1.0)


def graph_beside_ring(rate_hz: float, rings: dict, **row) -> dict:
    """A realtime_graph row and its figures beside the ring's of the same setting."""
    figures = realtime_graph(rate_hz, **row)
    setting = (row.get("rt"), row.get("hogs", 0))
    if (rate_hz, *setting) not in rings:
        rings[(rate_hz, *setting)] = ring_row(rate_hz, *setting)
    ring_figures, ring_tag = rings[(rate_hz, *setting)]
    tag = row_tag(rate_hz, **row)
    return {**ring_figures, **figures, **beside_ring(figures, tag, ring_figures, ring_tag)}


def run() -> dict:
    out = {}
    rings: dict[tuple, tuple[dict, str]] = {}
    for rate in (500.0, 1000.0):  # the baseline first, in the same run
        rings[(rate, None, 0)] = ring_row(rate)
        out.update(rings[(rate, None, 0)][0])
    out.update(realtime_graph(250.0))
    for rate in (500.0, 1000.0):
        out.update(graph_beside_ring(rate, rings))
    # what the recorder in the simulator's process buys: the same rows with it apart
    # (and with --rt, where heli up runs it apart, with it in the plant)
    out.update(graph_beside_ring(500.0, rings, recorder_apart=True))
    # the viewers' cost: beside the 500 Hz row above, in the same run
    out.update(realtime_graph(500.0, beside="foxglove"))
    with_scope = realtime_graph(500.0, beside="scope")
    out.update(with_scope)
    plain = out.get("realtime_500hz_deadline_met_pct")
    if plain is not None and "realtime_500hz_with_scope_deadline_met_pct" in with_scope:
        out["realtime_500hz_with_scope_deadline_minus_plain_points"] = (
            with_scope["realtime_500hz_with_scope_deadline_met_pct"] - plain)
    if {0, 1} <= os.sched_getaffinity(0):
        out.update(realtime_graph(500.0, cpus=PINNED))
    # the loop first: quiet, and beside two CPU hogs without and with it, each beside
    # the ring in the same setting
    out.update(graph_beside_ring(500.0, rings, rt=RT_PRIORITY))
    out.update(graph_beside_ring(500.0, rings, rt=RT_PRIORITY, recorder_apart=False))
    out.update(graph_beside_ring(500.0, rings, hogs=2))
    out.update(graph_beside_ring(500.0, rings, rt=RT_PRIORITY, hogs=2))
    plain, fifo = lockstep_graph(), lockstep_graph(rt=RT_PRIORITY)
    out.update(plain)
    out.update(fifo)
    if plain.get("lockstep_part4_samples_per_s") and fifo.get("lockstep_part4_rt_samples_per_s"):
        out["lockstep_part4_rt_over_plain_ratio"] = (fifo["lockstep_part4_rt_samples_per_s"]
                                                     / plain["lockstep_part4_samples_per_s"])
    out.update(composed_lockstep())
    for rate in (500.0, 1000.0):
        figures = composed_graph(rate)
        out.update(figures)
        ring_figures, ring_tag = rings[(rate, None, 0)]
        out.update(beside_ring(figures, f"composed_{rate:g}hz", ring_figures, ring_tag))
    return out
