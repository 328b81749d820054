"""`heli up <scenario>`: start a scenario's nodes, each its own process (the executables
`ros2 run` starts, the scenario file as --params-file), until Ctrl-C, SIGTERM or SIGHUP
(a closed terminal, a dropped ssh), the duration, or a node dying (exit 1, named).

Start order, so that nothing published is missed: the recorder (when recording); every
node but the plant; once they are all in the graph and the recorder has matched their
publishers, the plant, told how many readers of /heli/measurement its sample 0 waits
for (heli_plant.clocking.StartGate; heli_bringup.probe is one of them, and reads the
sim time); the Foxglove bridge last, so that its on-demand readers are never counted.
What each node gets: heli_bringup.plan. The stop order: heli_bringup.drain. If `heli up`
itself is killed, every node it started gets SIGTERM from the kernel and stops as on
Ctrl-C (heli_common.entry).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

from heli_bringup import processes
from heli_bringup.drain import stop_all
from heli_bringup.plan import (
    BESIDE_NICE,
    FOXGLOVE,
    PLANTS,
    RECORDER,
    RT_PRIORITY,
    Plan,
    UpError,
    check_executables,
    check_profiles,
    on_the_rig,
    parse_cpus,
)
from heli_bringup.probe import Probe
from heli_bringup.rig import default_rig_file, load_rig_file
from heli_bringup.scenario import NodeSpec, Scenario, ScenarioError, load_scenario, run_overrides
from heli_common.command_line import RosArgs

#: Wall-clock bound on nodes appearing in the graph before the simulator starts.
READY_TIMEOUT = 20.0
#: Seconds between looks at the sim time and the processes while a scenario runs.
POLL = 0.05


@dataclass
class UpResult:
    status: int
    reason: str
    died: dict[str, int] = field(default_factory=dict)
    sim_time: float = 0.0
    wall_time: float = 0.0
    bag: Path | None = None


class Bringup:
    """One run of a scenario, planned by heli_bringup.plan.Plan (whose keywords it
    takes). `run()` blocks until it ends and stops every process."""

    def __init__(self, scenario: Scenario, *, echo: TextIO | None = sys.stdout,
                 ros_args: list[str] | None = None, **request):
        self.plan = Plan(scenario, **request)
        self.echo = echo
        self.ros_args = list(ros_args or [])  # every node's, after the plan's own
        self.procs: list[processes.NodeProcess] = []
        self._interrupted: int | None = None
        self._interrupts = 0  # on the rig the first lands it, the second cuts the motors

    def say(self, text: str) -> None:
        if self.echo is not None:
            self.echo.write(f"[heli up] {text}\n")
            self.echo.flush()

    # -- starting ------------------------------------------------------------------------

    def _start(self, spec: NodeSpec, params: dict) -> processes.NodeProcess:
        try:
            proc = processes.start_node(spec.package, spec.executable, name=spec.name,
                                        params_files=[str(self.plan.scenario.path)],
                                        params=params, extra_args=self.ros_args,
                                        echo=self.echo,
                                        cpus=self.plan.cpus.get(spec.name),
                                        env=self.plan.scheduling_env(spec))
        except processes.ExecutableNotFound as err:
            raise UpError(f"node {spec.name!r}: {err}") from None
        self.procs.append(proc)
        return proc

    def _start_composed(self) -> None:
        """Every node of the scenario (and the recorder) in one `composed` process, on
        one executor: no message crosses a process."""
        self.procs.append(processes.start("composed",
                                          self.plan.composed_argv() + self.ros_args,
                                          echo=self.echo, cpus=self.plan.cpus.get("composed"),
                                          env=self.plan.scheduling_env(None)))

    def _start_plant_with_recorder(self, spec: NodeSpec, params: dict) -> None:
        """The plant and the recorder in one process (Plan.recorder_with_plant), named
        after the plant."""
        self.procs.append(processes.start(spec.name,
                                          self.plan.plant_argv(params) + self.ros_args,
                                          echo=self.echo, cpus=self.plan.cpus.get(spec.name),
                                          env=self.plan.scheduling_env(spec)))

    def _wait(self, probe: Probe, ready, what: str) -> None:
        deadline = time.monotonic() + READY_TIMEOUT
        while not ready():
            self._check_alive()
            if self._interrupted is not None:
                return
            if time.monotonic() > deadline:
                raise UpError(f"{what} not in the graph after {READY_TIMEOUT:g} s")
            probe.spin(0.05)

    def _wait_matched(self, probe: Probe) -> None:
        """Until the recorder has matched every publisher already up (so it gets their
        first messages); past READY_TIMEOUT a warning, and the run goes on."""
        deadline = time.monotonic() + READY_TIMEOUT
        while self._interrupted is None:
            self._check_alive()
            ok, short = probe.recorder_matched_all()
            if ok:
                return
            if time.monotonic() > deadline:
                self.say(f"warning: the recorder has not matched all publishers of {short} "
                         f"after {READY_TIMEOUT:g} s; the bag may miss their first messages")
                return
            probe.spin(0.05)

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
        probe = Probe(references=self.plan.on_rig)
        t0 = time.monotonic()
        record = self.plan.record
        result = UpResult(0, "", bag=record)
        try:
            reason = self._run(probe)
            result = UpResult(0, reason, {}, probe.sim_time, time.monotonic() - t0, record)
        except _Died as died:
            result = UpResult(1, processes.died_text(died.codes, self.procs), dict(died.codes),
                              probe.sim_time, time.monotonic() - t0, record)
        except UpError as err:
            result = UpResult(1, str(err), {}, probe.sim_time, time.monotonic() - t0, record)
        finally:
            late = stop_all(self.procs, self.plan, probe, self.say)
            probe.close()
            for s, h in old.items():
                signal.signal(s, h)
        if late and result.status == 0:
            result = UpResult(1, "stopped, but " + processes.died_text(late, self.procs), late,
                              result.sim_time, result.wall_time, record)
        return result

    def _run(self, probe: Probe) -> str:
        """Start the run, watch it until it ends as asked; why it ended."""
        plan = self.plan
        sim = plan.plant
        others = [s for s in plan.scenario.nodes if s is not sim]
        self.say(plan.describe())
        if plan.composed:
            self._start_composed()
            sim = None
        elif plan.recorder_apart():
            self._start(RECORDER, plan.recorder_params())
            self._wait(probe, probe.recorder_ready, "the recorder's subscriptions")
        for spec in ([] if plan.composed else others):
            self._start(spec, plan.params(spec))
        names = {s.name for s in others}
        self._wait(probe, lambda: names <= probe.node_names(), f"nodes {sorted(names)}")
        if plan.recorder_apart():
            self._wait_matched(probe)
        if sim is not None:
            params = plan.params(sim)
            # Both modes: sample 0 waits for these readers (and the other rules of
            # heli_plant.clocking.StartGate), so nothing misses the run's start; the
            # recorder in the plant's process is one more.
            key = plan.min_readers_parameter
            beside = plan.recorder_with_plant()
            params.setdefault(key, max(1, probe.measurement_readers() + beside))
            self.say(f"{sim.name} waits for {params[key]} readers of /heli/measurement")
            if beside:
                self._start_plant_with_recorder(sim, params)
            else:
                self._start(sim, params)
        if plan.foxglove is not None:
            self._start(FOXGLOVE, {"port": plan.foxglove,
                                   "use_sim_time": plan.mode == "lockstep"})
        start = None if plan.plant is not None else time.monotonic()
        lockstep = plan.mode == "lockstep" and start is None
        from heli_analysis.progress import Progress

        # On a terminal only (stderr), so the nodes' log and a test's capture stay clean.
        reason = None
        with Progress(f"heli up {plan.scenario.path.stem}",
                      unit="s sim" if lockstep else "s", total=plan.duration) as bar:
            while reason is None and self._interrupted is None:
                self._check_alive()
                # The newest sample (depth 1), then a pause: taking every sample would
                # cost this process as much CPU as the recorder, on a machine the loop
                # shares.
                probe.spin(0.0)
                time.sleep(POLL)
                if start is None and probe.seq >= 0:
                    # realtime: the duration counts from the simulator's first sample,
                    # which waits for the graph (its start rule)
                    start = time.monotonic()
                if lockstep:
                    elapsed = probe.sim_time
                else:
                    elapsed = 0.0 if start is None else time.monotonic() - start
                bar.to(round(min(elapsed, plan.duration), 2))
                if elapsed >= plan.duration:
                    reason = f"duration {plan.duration:g} s reached"
        if reason is None:
            reason = f"stopped by {signal.Signals(self._interrupted).name}"
        return reason + ("; " + self._land(probe, reason) if plan.on_rig else "")

    def _land(self, probe: Probe, why: str) -> str:
        """On the rig: stop what feeds the controller references, ramp the elevation down
        to the stop the run took off from (heli_bringup.landing), then leave the motors
        to the stop order (the bridge first: 0 V). A second Ctrl-C, a descent overdue, or
        no controller to fly it: the motors are cut at once. Says how it ended."""
        from heli_bringup.landing import LAND_RATE, Landing, fly_down

        interrupts = self._interrupts
        if interrupts > 1:
            return "motors cut (second signal)"
        if not self.plan.flies_a_controller() or probe.elevation is None:
            return "no controller flying it: motors cut"
        feeders = self.plan.feeders()
        processes.stop([p for p in self.procs if p.name in feeders], grace=5.0)
        landing = Landing(probe.elevation, probe.first_elevation, time.monotonic())
        self.say(f"landing ({why}): elevation {probe.elevation:.3f} rad, down at "
                 f"{LAND_RATE:g} rad/s to the stop at {landing.stop:.3f} rad; "
                 "Ctrl-C again cuts the motors now")
        plant = [p for p in self.procs if p.name == self.plan.plant_name]
        return fly_down(landing, probe, lambda: any(p.poll() is not None for p in plant),
                        lambda: self._interrupts > interrupts)


class _Died(Exception):
    def __init__(self, codes: dict[str, int]):
        self.codes = codes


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
    parser.add_argument("--allow-tuning", action="store_true",
                        help="with --foxglove: its clients may retune parameters (heli "
                        "foxglove --allow-tuning); without it they only watch")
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
                        "--cpu estimator=1 (see make bench)")
    parser.add_argument("--json", action="store_true",
                        help="print the run's outcome as JSON on stdout (the nodes' lines "
                             "go to stderr)")
    parser.add_argument("--ros-args", dest="ros_args", action=RosArgs,
                        help="ROS arguments for every node it starts, up to a lone -- (any "
                        "number of sections), after the scenario's own, as `ros2 run` takes "
                        "them; rcl's node prefix aims one at one node, e.g. -p "
                        "controller:Q:=[90,25,90,50,40] --log-level debug")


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
        if args.allow_tuning:
            if not args.foxglove:
                raise UpError("--allow-tuning lets the Foxglove bridge's clients retune "
                              "parameters: it needs --foxglove")
            overrides.setdefault(FOXGLOVE.name, {})["read_only"] = False
        rt = on_rig if args.rt is None else args.rt
        up = Bringup(scenario, mode=args.mode, duration=args.duration, record=args.record,
                     storage=args.storage, overwrite=args.overwrite, extra_params=overrides,
                     composed=args.composed, cpus=parse_cpus(args.cpu),
                     foxglove=args.foxglove_port if args.foxglove else None,
                     rt_priority=args.rt_priority if rt else None, plant=args.plant, rig=rig,
                     ros_args=args.ros_args, echo=sys.stderr if args.json else sys.stdout)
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
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps({"scenario": up.plan.scenario.path.stem, "mode": up.plan.mode,
                     "status": result.status, "reason": result.reason,
                     "sim_time_s": result.sim_time, "wall_time_s": result.wall_time,
                     "bag": result.bag, "died": result.died}))
    return result.status
