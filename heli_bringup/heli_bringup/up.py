"""`heli up <scenario> [--duration S] [--record DIR] [--foxglove] [--realtime|--lockstep]`: start a
scenario's nodes, each its own process (the executables `ros2 run` starts, with the
scenario file as --params-file), until Ctrl-C, the duration, or a node dying.

Start order, so that nothing published is missed: the recorder first (when recording);
then every node but the simulator; once they are all in the graph (and the recorder
has matched their publishers), the simulator, told how many readers of
/heli/measurement to wait for (those now in the graph): in both modes its sample 0 goes
out only once they, a publisher of /heli/voltages and every reader of the truth have
matched, or after its start_timeout it fails the run naming what is short; the
Foxglove bridge (--foxglove) last, so that its on-demand readers are never counted. In
lockstep the other nodes run on sim time and the duration is sim time, read from
the measurement's stamp by a small node in this process (one of the readers the
simulator waits for). Stop order: simulator, the others, recorder
last (it writes what is still on its way). Exit status 1 names any node that died.

Ctrl-C, SIGTERM and SIGHUP (a closed terminal, a dropped ssh) stop the run in that
order. If `heli up` itself is killed (SIGKILL, out of memory), every node it started
gets SIGTERM from the kernel and stops as on Ctrl-C (heli_common.entry).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

from heli_bringup import processes
from heli_bringup.rig import RigFile, default_rig_file, load_rig_file
from heli_bringup.scenario import (
    NodeSpec,
    Scenario,
    ScenarioError,
    load_scenario,
    run_overrides,
)
from heli_common.command_line import param_text

SIM = "sim"
#: The plant on the rig: the hardware bridge in the simulator's place (--plant).
BRIDGE = NodeSpec("heli_hardware", "bridge", "bridge")
SIMULATOR = ("heli_plant", "sim")
#: --plant: the simulator, or the bridge on the rig's board or on the emulated one.
PLANTS = ("sim", "q8_usb", "emulated")
#: The scripted reference and the nodes that read its /heli/reference (besides the recorder).
SCRIPTED_REFERENCE = ("heli_joystick", "reference")
REFERENCE_READERS = {("heli_control", "controller")}
#: The nodes that give the controller its references or the motors their voltages by
#: hand, stopped when the rig lands (the landing's references take over).
FEEDERS = {SCRIPTED_REFERENCE, ("heli_joystick", "teleop"), ("heli_joystick", "keyboard")}
#: s between two landing references; the scripted reference's lead on the rig, so the
#: landing takes over from the script within it.
LANDING_PERIOD = 0.02
RIG_REFERENCE_LEAD = 0.1
RECORDER = NodeSpec("heli_record", "record", "record")
FOXGLOVE = NodeSpec("heli_foxglove", "bridge", "foxglove")
#: The nodes of the loop (package, executable): with --rt, SCHED_FIFO and locked memory;
#: every other node then runs beside them at BESIDE_NICE (heli_common.priority).
LOOP_NODES = {("heli_plant", "sim"), ("heli_hardware", "bridge"), ("heli_estimator", "estimator"),
              ("heli_control", "controller"), ("heli_control", "open_loop")}
BESIDE_NICE = 10
RT_PRIORITY = 80
#: Wall-clock bound on nodes appearing in the graph before the simulator starts.
READY_TIMEOUT = 20.0
#: s at most that a lockstep run's stop waits for a recorder still receiving.
CATCH_UP_LIMIT = 120.0
#: Seconds between looks at the sim time and the processes while a scenario runs.
POLL = 0.05


class UpError(RuntimeError):
    """The scenario could not be brought up; the message says which node and why."""


@dataclass
class UpResult:
    status: int
    reason: str
    died: dict[str, int] = field(default_factory=dict)
    sim_time: float = 0.0
    wall_time: float = 0.0
    bag: Path | None = None


class _Watcher:
    """rclpy node of this process: the graph (who is up) and the sim time."""

    def __init__(self, references: bool = False) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions

        from heli_common import interfaces as io
        from heli_msgs.msg import Measurement

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("_heli_up", context=self.context,
                                      start_parameter_services=False)
        self.sim_time = 0.0
        self.seq = -1
        self.elevation: float | None = None
        self.first_elevation: float | None = None  # of the first sample seen: the stop
        # The simulator's measurement, newest only (depth 1: this node spins slower
        # than the simulator publishes). Its stamp is sim time in lockstep; and the
        # simulator counts this reader among those it waits for, so no sample passes
        # unseen before this process watches.
        latest = QoSProfile(depth=1, reliability=io.CONTROL_QOS.reliability,
                            durability=io.CONTROL_QOS.durability)
        self.node.create_subscription(Measurement, io.MEASUREMENT, self._on_measurement,
                                      latest)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.io = io
        self._matched_client = None
        # On the rig: the landing's references (made at the start, so that the
        # controller has matched it by the end).
        self.reference_pub = None
        if references:
            from heli_msgs.msg import Reference

            self.reference_pub = self.node.create_publisher(Reference, io.REFERENCE,
                                                            io.PUBLISH_QOS)

    def _on_measurement(self, msg) -> None:
        self.seq = msg.seq
        self.sim_time = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.elevation = msg.elevation
        if self.first_elevation is None:
            self.first_elevation = msg.elevation

    def publish_reference(self, r) -> None:
        """A landing reference (heli_bringup.landing.LandingReference), stamped now."""
        from heli_msgs.msg import Reference

        msg = Reference(pitch=r.pitch, elevation_rate=r.elevation_rate,
                        travel_rate=r.travel_rate, elevation=r.elevation)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.reference_pub.publish(msg)

    def spin(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def node_names(self) -> set[str]:
        return set(self.node.get_node_names())

    def measurement_readers(self) -> int:
        return self.node.count_subscribers(self.io.MEASUREMENT)

    def recorder_ready(self) -> bool:
        # The recorder subscribes to the measurement last: seen, all its readers exist.
        from heli_record.recorder import READERS_NODE

        return any(i.node_name == READERS_NODE
                   for i in self.node.get_subscriptions_info_by_topic(self.io.MEASUREMENT))

    def recorder_state(self) -> dict | None:
        """The recorder's {"matched": {topic: publishers}, "counts": {topic: n}}
        (heli_msgs/srv/RecorderStatus), or None while it does not answer."""
        from heli_msgs.srv import RecorderStatus

        if self._matched_client is None:
            self._matched_client = self.node.create_client(RecorderStatus,
                                                           f"/{RECORDER.name}/status")
        if not self._matched_client.service_is_ready():
            return None
        future = self._matched_client.call_async(RecorderStatus.Request())
        deadline = time.monotonic() + 2.0
        while not future.done() and time.monotonic() < deadline:
            self.spin(0.02)
        if not future.done():
            return None
        status = future.result()
        return {"matched": dict(zip(status.topics, status.publishers)),
                "counts": dict(zip(status.topics, status.messages))}

    def recorder_matched_all(self) -> tuple[bool, list[str]]:
        """Whether the recorder's readers have matched every publisher this process
        sees on the topics it records; the topics still short."""
        state = self.recorder_state()
        if state is None:
            return False, ["(the recorder does not answer yet)"]
        short = [t for t, n in state["matched"].items() if n < self.node.count_publishers(t)]
        return not short, short

    def recorder_has(self, seq: int, answers: bool, references: int | None = None) -> bool:
        """Whether the recorder holds as many measurements and true states as the
        simulator has published samples (seq + 1); with answers, the voltages
        answering all but the last, and `references` references if given."""
        if seq < 0:
            return True
        state = self.recorder_state()
        if state is None:
            return False
        counts = state["counts"]
        # the answer to the last sample may never come: its node may not have seen it
        need = {self.io.VOLTAGES: seq} if answers else {
            self.io.MEASUREMENT: seq + 1, self.io.STATE_TRUE: seq + 1}
        if answers and references is not None:
            need[self.io.REFERENCE] = references
        return all(counts.get(t, n) >= n for t, n in need.items())

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Bringup:
    """One run of a scenario. `run()` blocks until it ends and stops every process."""

    def __init__(self, scenario: Scenario, *, mode: str | None = None,
                 duration: float | None = None, record: str | os.PathLike | None = None,
                 storage: str = "mcap", overwrite: bool = False,
                 echo: TextIO | None = sys.stdout, extra_params: dict | None = None,
                 composed: bool = False, cpus: dict[str, set[int]] | None = None,
                 foxglove: int | None = None, rt_priority: int | None = None,
                 plant: str = "sim", rig: RigFile | None = None):
        if plant not in PLANTS:
            raise UpError(f"--plant {plant!r} must be one of {list(PLANTS)}")
        if plant != "sim":
            if mode == "lockstep":
                raise UpError(f"--lockstep with --plant {plant}: the rig runs on the wall "
                              "clock; it flies realtime (leave out --lockstep)")
            mode = "realtime"
            scenario = on_the_rig(scenario)
        # The plant: the bridge where there is one (--plant, or a scenario naming it).
        bridges = [s.name for s in scenario.nodes
                   if (s.package, s.executable) == (BRIDGE.package, BRIDGE.executable)]
        self.on_rig = bool(bridges)
        self.plant_name = bridges[0] if bridges else SIM
        if self.on_rig and (mode or scenario.mode) == "lockstep":
            raise UpError(f"{scenario.path.name}: the bridge runs on the wall clock; a "
                          "scenario with it flies realtime (mode: realtime, or --realtime)")
        self.scenario = scenario
        self.mode = mode or scenario.mode
        if self.mode not in ("lockstep", "realtime"):
            raise UpError(f"mode={self.mode!r} must be lockstep or realtime")
        if rt_priority is not None and not 1 <= rt_priority <= 99:
            raise UpError(f"--rt-priority {rt_priority} must be 1-99")
        self.rt_priority = rt_priority
        self.duration = scenario.duration if duration is None else float(duration)
        self.record = Path(record) if record else None
        self.storage = storage
        self.overwrite = overwrite
        self.echo = echo
        self.extra_params = {n: dict(v) for n, v in (extra_params or {}).items()}
        self.rig = rig
        if plant != "sim":
            # The rig file's wiring under the board the run asks for, under the user's -p.
            wiring = dict(rig.hardware) if rig is not None else {}
            if plant == "emulated":
                wiring["board_type"] = "emulated"
            else:  # the rig file may name another board of Quanser's
                wiring.setdefault("board_type", plant)
            self.extra_params[BRIDGE.name] = {**wiring, **self.extra_params.get(BRIDGE.name, {})}
        if rig is not None:
            for spec in scenario.nodes:
                self.extra_params.setdefault(spec.name, {}).setdefault("rig_file", str(rig.path))
        self.composed = composed
        self.cpus = dict(cpus or {})
        self.foxglove = foxglove  # the bridge's port, or None: no bridge
        started = (["composed"] if composed else [n.name for n in scenario.nodes]
                   + ([RECORDER.name] if self.record is not None else [])) \
            + ([FOXGLOVE.name] if foxglove is not None else [])
        unknown = sorted(set(self.cpus) - set(started))
        if unknown:
            raise UpError(f"--cpu for {unknown}: this run starts the processes {started}")
        self.procs: list[processes.NodeProcess] = []
        self._interrupted: int | None = None
        self._interrupts = 0  # on the rig the first lands it, the second cuts the motors

    def say(self, text: str) -> None:
        if self.echo is not None:
            self.echo.write(f"[heli up] {text}\n")
            self.echo.flush()

    # -- starting ------------------------------------------------------------------------

    def _params(self, spec: NodeSpec) -> dict:
        params = dict(self.extra_params.get(spec.name, {}))
        lockstep = self.mode == "lockstep"
        if (spec.package, spec.executable) == SIMULATOR:
            params.setdefault("mode", self.mode)
            if lockstep:
                # The simulator holds at the last sample: the run ends exactly there.
                params.setdefault("stop_at", self.duration)
        elif lockstep:
            params.setdefault("use_sim_time", True)
        if self.on_rig and (spec.package, spec.executable) == SCRIPTED_REFERENCE:
            params.setdefault("lead", RIG_REFERENCE_LEAD)
        if lockstep and self._scripted():
            # The references are settled before each answer (docs/time.md): the script
            # waits for all its readers, the controllers for the script.
            kind = (spec.package, spec.executable)
            if kind == SCRIPTED_REFERENCE:
                params.setdefault("min_subscribers", self._reference_readers())
            elif kind in REFERENCE_READERS:
                params.setdefault("wait_for_reference", True)
        return params

    def _scripted(self) -> list[NodeSpec]:
        return [s for s in self.scenario.nodes
                if (s.package, s.executable) == SCRIPTED_REFERENCE]

    def _reference_readers(self) -> int:
        """Readers of /heli/reference this run starts: the controllers, the recorder."""
        return (sum((s.package, s.executable) in REFERENCE_READERS for s in self.scenario.nodes)
                + (self.record is not None))

    def expected_references(self) -> int | None:
        """In lockstep with one scripted reference: how many references it has published
        once the clock stands at the duration (heli_joystick.profile.ReferenceStream),
        which the recorder must hold before the run stops; else None."""
        scripted = self._scripted()
        if self.mode != "lockstep" or len(scripted) != 1:
            return None
        from heli_bringup.scenario import node_params
        from heli_joystick.profile import NS, ProfileError, sim_time_stream

        values = node_params(self.scenario.params, scripted[0].name)
        values.update(self.extra_params.get(scripted[0].name, {}))
        try:
            stream = sim_time_stream(values)
        except ProfileError:
            return None  # the node says what is wrong with its parameters
        return stream.count_until(int(round(self.duration * NS)))

    def _start(self, spec: NodeSpec, params: dict) -> processes.NodeProcess:
        try:
            proc = processes.start_node(spec.package, spec.executable, name=spec.name,
                                        params_files=[str(self.scenario.path)],
                                        params=params, echo=self.echo,
                                        cpus=self.cpus.get(spec.name),
                                        env=self._scheduling_env(spec))
        except processes.ExecutableNotFound as err:
            raise UpError(f"node {spec.name!r}: {err}") from None
        self.procs.append(proc)
        return proc

    def _scheduling_env(self, spec: NodeSpec | None) -> dict | None:
        """With --rt, the environment asking a loop node (spec None: the composed
        process) for SCHED_FIFO and locked memory, any other for BESIDE_NICE."""
        if self.rt_priority is None:
            return None
        from heli_common.priority import NICE_ENV, RT_ENV

        env = {k: v for k, v in os.environ.items() if k not in (RT_ENV, NICE_ENV)}
        if spec is None or (spec.package, spec.executable) in LOOP_NODES:
            env[RT_ENV] = str(self.rt_priority)
        else:
            env[NICE_ENV] = str(BESIDE_NICE)
        return env

    def _wait(self, watcher: _Watcher, ready, what: str) -> None:
        deadline = time.monotonic() + READY_TIMEOUT
        while not ready():
            self._check_alive()
            if self._interrupted is not None:
                return
            if time.monotonic() > deadline:
                raise UpError(f"{what} not in the graph after {READY_TIMEOUT:g} s")
            watcher.spin(0.05)

    def _wait_matched(self, watcher: _Watcher) -> None:
        """Until the recorder has matched every publisher already up (so it gets their
        first messages); past READY_TIMEOUT a warning, and the run goes on."""
        deadline = time.monotonic() + READY_TIMEOUT
        while self._interrupted is None:
            self._check_alive()
            ok, short = watcher.recorder_matched_all()
            if ok:
                return
            if time.monotonic() > deadline:
                self.say(f"warning: the recorder has not matched all publishers of {short} "
                         f"after {READY_TIMEOUT:g} s; the bag may miss their first messages")
                return
            watcher.spin(0.05)

    def _until(self, watcher: _Watcher, done, timeout: float = 5.0) -> bool:
        """Spin the watcher until done() (its newest sample first: once no newer one
        comes within 0.1 s, the last one), while the recorder's counts still grow: at
        most timeout s without a message more, CATCH_UP_LIMIT s in all (a loaded machine
        leaves a keep-all recorder seconds behind a lockstep loop; it is not lost)."""
        for _ in range(40):
            before = watcher.seq
            watcher.spin(0.05)
            watcher.spin(0.05)
            if watcher.seq == before:
                break
        start = time.monotonic()
        deadline, held = start + timeout, None
        while time.monotonic() < deadline:
            if done():
                return True
            state = watcher.recorder_state()
            counts = sum(state["counts"].values()) if state else None
            if counts != held:
                held = counts
                deadline = min(time.monotonic() + timeout, start + CATCH_UP_LIMIT)
            watcher.spin(0.02)
        self.say("warning: the recorder did not catch up with the last samples "
                 f"({timeout:g} s without a message more)")
        return False

    def _check_alive(self) -> None:
        dead = {p.name: p.poll() for p in self.procs if p.poll() is not None}
        if dead:
            raise _Died(dead)

    # -- the run ---------------------------------------------------------------------------

    def run(self) -> UpResult:
        old = {s: signal.getsignal(s)
               for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}

        def interrupt(signum, _frame):
            self._interrupted = signum
            self._interrupts += 1
        for s in old:
            signal.signal(s, interrupt)
        watcher = _Watcher(references=self.on_rig)
        t0 = time.monotonic()
        result = UpResult(0, "", bag=self.record)
        try:
            result = self._run(watcher, t0)
        except _Died as died:
            result = UpResult(1, _died_text(died.codes, self.procs), dict(died.codes),
                              watcher.sim_time, time.monotonic() - t0, self.record)
        except UpError as err:
            result = UpResult(1, str(err), {}, watcher.sim_time, time.monotonic() - t0,
                              self.record)
        finally:
            late = self._stop_all(watcher)
            watcher.close()
            for s, h in old.items():
                signal.signal(s, h)
        if late and result.status == 0:
            result = UpResult(1, "stopped, but " + _died_text(late, self.procs), late,
                              result.sim_time, result.wall_time, self.record)
        return result

    def _start_composed(self, watcher: _Watcher) -> None:
        """Every node of the scenario (and the recorder) in one `composed` process, on
        one executor: no message crosses a process. The simulator is made last and
        waits for the readers of /heli/measurement among them, and this watcher."""
        from heli_bringup.composed import MEASUREMENT_READERS, NODES

        specs = list(self.scenario.nodes)
        unknown = [s.name for s in specs if s.name not in NODES]
        if unknown:
            raise UpError(f"--composed: no composable class for node(s) {unknown}; "
                          f"composable: {sorted(NODES)}")
        specs.sort(key=lambda s: s.name == self.plant_name)
        params = {s.name: self._params(s) for s in specs}
        if self.record is not None:
            specs.insert(0, RECORDER)
            params[RECORDER.name] = {"output": str(self.record), "storage": self.storage,
                                     "overwrite": self.overwrite}
            if self.mode == "lockstep":
                params[RECORDER.name]["use_sim_time"] = True
        if self.plant_name in params:
            readers = sum(s.name in MEASUREMENT_READERS for s in specs) + 1
            params[self.plant_name].setdefault(_min_readers_parameter(self.mode), readers)
        argv = [str(processes.executable_path("heli_bringup", "composed"))]
        argv += [s.name for s in specs]
        argv += ["--ros-args", "--params-file", str(self.scenario.path)]
        for name, values in params.items():
            for key, value in values.items():
                argv += ["-p", f"{name}:{key}:={param_text(value)}"]
        self.procs.append(processes.start("composed", argv, echo=self.echo,
                                          cpus=self.cpus.get("composed"),
                                          env=self._scheduling_env(None)))

    def _run(self, watcher: _Watcher, t0: float) -> UpResult:
        specs = self.scenario.nodes
        sim = next((s for s in specs if s.name == self.plant_name), None)
        others = [s for s in specs if s is not sim]
        self.say(f"{self.scenario.path.name}: {self.mode}, "
                 f"{self.duration:g} s{' (sim time)' if self.mode == 'lockstep' else ''}, "
                 f"nodes {[s.name for s in specs]}"
                 + (f", recording to {self.record}" if self.record else "")
                 + (", all in one process" if self.composed else "")
                 + (f", on the {self._board_type()} board" if self.on_rig else "")
                 + (f", rig file {self.rig.path}" if self.rig is not None else "")
                 + (f", loop at SCHED_FIFO {self.rt_priority}" if self.rt_priority else ""))
        if self.composed:
            self._start_composed(watcher)
            sim = None
        elif self.record is not None:
            params = {"output": str(self.record), "storage": self.storage,
                      "overwrite": self.overwrite}
            if self.mode == "lockstep":
                params["use_sim_time"] = True
            self._start(RECORDER, params)
            self._wait(watcher, watcher.recorder_ready, "the recorder's subscriptions")
        for spec in ([] if self.composed else others):
            self._start(spec, self._params(spec))
        names = {s.name for s in others}
        self._wait(watcher, lambda: names <= watcher.node_names(),
                   f"nodes {sorted(names)}")
        if self.record is not None and not self.composed:
            self._wait_matched(watcher)
        if sim is not None:
            params = self._params(sim)
            # Both modes: sample 0 waits for these readers (and the other rules of
            # heli_plant.clocking.StartGate), so nothing misses the run's start.
            key = _min_readers_parameter(self.mode)
            params.setdefault(key, max(1, watcher.measurement_readers()))
            self.say(f"{sim.name} waits for {params[key]} readers of /heli/measurement")
            self._start(sim, params)
        if self.foxglove is not None:
            self._start(FOXGLOVE, {"port": self.foxglove,
                                   "use_sim_time": self.mode == "lockstep"})
        start = None if any(s.name == self.plant_name for s in specs) else time.monotonic()
        lockstep = self.mode == "lockstep" and start is None
        from heli_analysis.progress import Progress

        # On a terminal only (stderr), so the nodes' log and a test's capture stay clean.
        with Progress(f"heli up {self.scenario.path.stem}",
                      unit="s sim" if lockstep else "s", total=self.duration) as bar:
            while self._interrupted is None:
                self._check_alive()
                # The newest sample (depth 1), then a pause: taking every sample would
                # cost this process as much CPU as the recorder, on a machine the loop
                # shares.
                watcher.spin(0.0)
                time.sleep(POLL)
                if start is None and watcher.seq >= 0:
                    # realtime: the duration counts from the simulator's first sample,
                    # which waits for the graph (its start rule)
                    start = time.monotonic()
                if lockstep:
                    elapsed = watcher.sim_time
                else:
                    elapsed = 0.0 if start is None else time.monotonic() - start
                bar.to(round(min(elapsed, self.duration), 2))
                if elapsed >= self.duration:
                    reason = f"duration {self.duration:g} s reached"
                    if self.on_rig:
                        reason += "; " + self._land(watcher, reason)
                    return UpResult(0, reason, {}, watcher.sim_time, time.monotonic() - t0,
                                    self.record)
        reason = f"stopped by {signal.Signals(self._interrupted).name}"
        if self.on_rig:
            reason += "; " + self._land(watcher, reason)
        return UpResult(0, reason, {}, watcher.sim_time, time.monotonic() - t0, self.record)

    def _board_type(self) -> str:
        """The bridge's board_type: the run's, else the scenario's, else its default."""
        from heli_bringup.scenario import node_params

        run = self.extra_params.get(self.plant_name, {})
        return str(run.get("board_type") or node_params(self.scenario.params, self.plant_name)
                   .get("board_type", "q8_usb"))

    def _land(self, watcher: _Watcher, why: str) -> str:
        """On the rig: stop what feeds the controller references, ramp the elevation down
        to the stop the run took off from (heli_bringup.landing), then leave the motors
        to the stop order (the bridge first: 0 V). A second Ctrl-C, a descent overdue, or
        no controller to fly it: the motors are cut at once. Says how it ended."""
        from heli_bringup.landing import LAND_RATE, Landing

        interrupts = self._interrupts
        if interrupts > 1:
            return "motors cut (second signal)"
        controllers = [s for s in self.scenario.nodes if (s.package, s.executable)
                       in REFERENCE_READERS]
        if not controllers or watcher.elevation is None:
            return "no controller flying it: motors cut"
        feeders = [p for p in self.procs if p.name in {
            s.name for s in self.scenario.nodes if (s.package, s.executable) in FEEDERS}]
        processes.stop(feeders, grace=5.0)
        start = time.monotonic()
        landing = Landing(watcher.elevation, watcher.first_elevation, start)
        self.say(f"landing ({why}): elevation {watcher.elevation:.3f} rad, down at "
                 f"{LAND_RATE:g} rad/s to the stop at {landing.stop:.3f} rad; "
                 "Ctrl-C again cuts the motors now")
        plant = [p for p in self.procs if p.name == self.plant_name]
        while True:
            now = time.monotonic()
            if self._interrupts > interrupts:
                return "landing cut short by a second signal: motors cut"
            if any(p.poll() is not None for p in plant):
                return "the bridge ended during the landing"
            if landing.landed(watcher.elevation) and now - start >= landing.ramp_s:
                return (f"landed after {now - start:.1f} s at elevation "
                        f"{watcher.elevation:.3f} rad: motors to 0 V")
            if landing.overdue(now):
                return (f"not on the stop {now - start:.1f} s into the landing (elevation "
                        f"{watcher.elevation:.3f} rad): motors cut")
            watcher.publish_reference(landing.reference(now))
            watcher.spin(LANDING_PERIOD)

    def _stop_all(self, watcher: _Watcher) -> dict[str, int]:
        """Stop everything, simulator first, recorder last; the exit codes of those that
        did not end cleanly (0, or the signal they were stopped with).

        In lockstep the loop can outrun the recorder, and a node that leaves takes
        along what it sent that the recorder has not received yet (a reliable writer
        resends what was lost on the way; gone, it cannot). So with a recorder:
        the other nodes are paused (SIGSTOP), which halts the loop at sample k with
        the simulator alive; once the recorder holds samples 0..k, the simulator is
        stopped; the others resume (their answers to k go out) and, once the recorder
        holds the answers too, are stopped; the recorder last."""
        sim = [p for p in self.procs if p.name == self.plant_name]
        rec = [p for p in self.procs if p.name == RECORDER.name]
        others = [p for p in self.procs if p not in sim and p not in rec]
        already = {p.name: p.poll() for p in self.procs if p.poll() is not None}
        codes: dict[str, int] = {}
        if self.mode == "lockstep" and sim and rec and others and not already:
            paused = []
            try:
                for p in others:
                    os.kill(p.pid, signal.SIGSTOP)
                    paused.append(p)
                self._until(watcher, lambda: watcher.recorder_has(watcher.seq, answers=False))
                codes.update(processes.stop(sim, grace=5.0))
            except ProcessLookupError:
                pass
            finally:
                for p in paused:
                    try:
                        os.kill(p.pid, signal.SIGCONT)
                    except ProcessLookupError:
                        pass
            # The scripted reference's last samples too: those up to the duration + lead.
            references = self.expected_references()
            self._until(watcher, lambda: watcher.recorder_has(watcher.seq, answers=True,
                                                               references=references))
        for group in (sim, others, rec):
            codes.update(processes.stop([p for p in group if p.name not in codes], grace=5.0))
        return {n: c for n, c in codes.items()
                if n not in already and c not in (0, -signal.SIGINT, 130)}


def on_the_rig(scenario: Scenario) -> Scenario:
    """The scenario with the hardware bridge in its simulator's place; its other nodes,
    references and teleop as they are."""
    sims = [s for s in scenario.nodes if (s.package, s.executable) == SIMULATOR]
    if len(sims) != 1:
        raise UpError(f"--plant: {scenario.path.name} has {len(sims)} heli_plant/sim nodes; "
                      "the bridge takes the place of exactly one")
    if any(s.name == BRIDGE.name for s in scenario.nodes):
        raise UpError(f"--plant: {scenario.path.name} already has a node named "
                      f"{BRIDGE.name!r}")
    nodes = [BRIDGE if s is sims[0] else s for s in scenario.nodes]
    return replace(scenario, nodes=nodes)


def _min_readers_parameter(mode: str) -> str:
    """The simulator's parameter for the readers sample 0 waits for, in this mode."""
    return f"{mode}_min_subscribers"


class _Died(Exception):
    def __init__(self, codes: dict[str, int]):
        self.codes = codes


def _died_text(codes: dict[str, int], procs) -> str:
    parts = []
    for name, code in codes.items():
        how = (f"killed by {signal.Signals(-code).name}" if code < 0
               else f"exit status {code}")
        proc = next((p for p in procs if p.name == name), None)
        last = [ln for ln in (proc.lines if proc else []) if ln.strip()][-3:]
        parts.append(f"node {name!r} died ({how})" + (": " + " | ".join(last) if last else ""))
    return "; ".join(parts)


def add_arguments(parser) -> None:
    parser.add_argument("scenario", help="scenario name (e.g. part3_lqr_integral) or file")
    parser.add_argument("--duration", type=float, help="seconds to run (sim time in "
                        "lockstep); default: the scenario's")
    parser.add_argument("--record", metavar="DIR", help="record a bag into DIR")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep",
                      help="simulator waits for each answer; nodes on sim time")
    mode.add_argument("--realtime", dest="mode", action="store_const", const="realtime",
                      help="simulator on the wall clock at 500 Hz")
    parser.add_argument("--composed", action="store_true",
                        help="all nodes in one process on one executor (faster: no message "
                        "crosses a process; see make bench)")
    parser.add_argument("--foxglove", action="store_true",
                        help="also start the Foxglove bridge (heli foxglove), last")
    parser.add_argument("--foxglove-port", type=int, default=8765, metavar="N",
                        help="its port (default 8765; 0: any free port, logged)")
    parser.add_argument("--plant", choices=PLANTS, default="sim",
                        help="what flies: the simulator (default), or the hardware bridge in "
                        "its place on the rig's board (q8_usb) or on the emulated one; the "
                        "rig flies realtime")
    parser.add_argument("--rig", metavar="FILE",
                        help="with --plant: this rig's file, its constants and wiring "
                        "(default: the example config/rig_q8usb.yaml)")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NODE.PARAM:=VALUE",
                        help="set a node's parameter over the scenario file, typed as in a "
                        "params file (repeatable), e.g. -p controller.Q:=[90,25,90,50,40]")
    parser.add_argument("--rt", action=argparse.BooleanOptionalAction, default=None,
                        help="realtime: the loop's nodes (simulator or bridge, estimator, "
                        "controller) at SCHED_FIFO with locked memory, the others at nice "
                        f"{BESIDE_NICE}; where the machine refuses, one line says how to "
                        "allow it and the run goes on with normal scheduling (default: on "
                        "with --plant, off on the simulator)")
    parser.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="N",
                        help=f"their SCHED_FIFO priority with --rt, 1-99 (default {RT_PRIORITY})")
    parser.add_argument("--cpu", action="append", default=[], metavar="NODE=CPUS",
                        help="run NODE's process on these CPUs only (taskset's list: 0 or "
                        "0,2-3); repeat per node, e.g. --cpu sim=0 --cpu controller=0 "
                        "--cpu estimator=1 --cpu record=1 (see make bench)")


def parse_cpus(items: list[str]) -> dict[str, set[int]]:
    """{node: CPUs} from NODE=CPUS items; a CPU this process may not use is refused."""
    allowed = os.sched_getaffinity(0)
    out: dict[str, set[int]] = {}
    for item in items:
        name, sep, text = item.partition("=")
        cpus: set[int] = set()
        try:
            if not sep or not name:
                raise ValueError
            for part in text.split(","):
                first, dash, last = part.partition("-")
                lo, hi = int(first), int(last) if dash else int(first)
                if lo < 0 or hi < lo:
                    raise ValueError
                cpus.update(range(lo, hi + 1))
        except ValueError:
            raise UpError(f"--cpu {item!r} must be NODE=CPUS, CPUS a list such as 0 or "
                          "0,2-3") from None
        if name in out:
            raise UpError(f"--cpu for {name!r} given twice")
        missing = sorted(cpus - allowed)
        if missing:
            raise UpError(f"--cpu {item!r}: CPU {missing} not available; this machine "
                          f"offers {sorted(allowed)}")
        out[name] = cpus
    return out


def check_executables(scenario: Scenario) -> None:
    """Every node entry names an executable that exists, before any process starts
    (an unknown entry is a bad scenario file, not a node that died)."""
    for spec in scenario.nodes:
        try:
            processes.executable_path(spec.package, spec.executable)
        except processes.ExecutableNotFound as err:
            raise ScenarioError(f"{scenario.path}: heli_scenario.nodes entry "
                                f"'{spec.package}/{spec.executable}': {err}") from None


def check_profiles(scenario: Scenario) -> None:
    """Every scripted reference node's `profile` parses, before any process starts (a
    malformed profile is a bad scenario file: exit 2 with the segment named)."""
    from heli_bringup.scenario import node_params
    from heli_joystick.profile import ProfileError, parse_profile

    for spec in scenario.nodes:
        if (spec.package, spec.executable) != ("heli_joystick", "reference"):
            continue
        lines = node_params(scenario.params, spec.name).get("profile")
        if lines is None:
            continue  # the node itself says that it needs one
        try:
            parse_profile(lines if isinstance(lines, list) else [lines])
        except ProfileError as err:
            raise ScenarioError(f"{scenario.path}: {spec.name}.profile: {err}") from None


def run(args) -> int:
    try:
        scenario = load_scenario(args.scenario)
        check_executables(scenario)
        check_profiles(scenario)
        on_rig = args.plant != "sim"
        if args.rig is not None and not on_rig:
            raise UpError("--rig names the rig the bridge flies: give it with --plant "
                          "q8_usb or --plant emulated")
        rig = load_rig_file(args.rig or default_rig_file()) if on_rig else None
        names = on_the_rig(scenario).nodes if on_rig else scenario.nodes
        overrides = run_overrides(replace(scenario, nodes=names), args.params,
                                  also=(RECORDER.name, FOXGLOVE.name))
        rt = on_rig if args.rt is None else args.rt
        up = Bringup(scenario, mode=args.mode, duration=args.duration, record=args.record,
                     storage=args.storage, overwrite=args.overwrite, extra_params=overrides,
                     composed=args.composed, cpus=parse_cpus(args.cpu),
                     foxglove=args.foxglove_port if args.foxglove else None,
                     rt_priority=args.rt_priority if rt else None, plant=args.plant, rig=rig)
    except (ScenarioError, UpError) as err:
        print(f"heli up: {err}", file=sys.stderr)
        return 2
    if args.record and Path(args.record).exists() and not args.overwrite:
        print(f"heli up: --record {args.record} exists; choose another directory or "
              "pass --overwrite", file=sys.stderr)
        return 2
    result = up.run()
    if result.status:
        print(f"heli up: {result.reason}", file=sys.stderr)
    else:
        up.say(f"{result.reason}; sim time {result.sim_time:.2f} s, wall {result.wall_time:.1f} s"
               + (f"; bag {result.bag}" if result.bag else ""))
    return result.status
