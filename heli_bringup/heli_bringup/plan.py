"""What `heli up` starts: which nodes, in which order, with which parameters,
scheduling and CPUs; checked before any process starts. Plain Python, no ROS."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from heli_bringup import processes
from heli_bringup.rig import RigFile
from heli_bringup.scenario import NodeSpec, Scenario, ScenarioError, node_params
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
#: s: the scripted reference's lead on the rig, so the landing takes over from the
#: script within it.
RIG_REFERENCE_LEAD = 0.1
RECORDER = NodeSpec("heli_record", "record", "record")
FOXGLOVE = NodeSpec("heli_foxglove", "bridge", "foxglove")
#: The nodes of the loop (package, executable): with --rt, SCHED_FIFO and locked memory;
#: every other node then runs beside them at BESIDE_NICE (heli_common.priority).
LOOP_NODES = {("heli_plant", "sim"), ("heli_hardware", "bridge"), ("heli_estimator", "estimator"),
              ("heli_control", "controller"), ("heli_control", "open_loop")}
BESIDE_NICE = 10
RT_PRIORITY = 80


class UpError(RuntimeError):
    """The scenario could not be brought up; the message says which node and why."""


def _kind(spec: NodeSpec) -> tuple[str, str]:
    return spec.package, spec.executable


class Plan:
    """One run of a scenario as `heli up` will start it; a request that cannot run is
    refused here (UpError), before any process starts."""

    def __init__(self, scenario: Scenario, *, mode: str | None = None,
                 duration: float | None = None, record: str | os.PathLike | None = None,
                 storage: str = "mcap", overwrite: bool = False,
                 extra_params: dict | None = None, composed: bool = False,
                 cpus: dict[str, set[int]] | None = None, foxglove: int | None = None,
                 rt_priority: int | None = None, plant: str = "sim",
                 rig: RigFile | None = None):
        if plant not in PLANTS:
            raise UpError(f"--plant {plant!r} must be one of {list(PLANTS)}")
        if plant != "sim":
            if mode == "lockstep":
                raise UpError(f"--lockstep with --plant {plant}: the rig runs on the wall "
                              "clock; it flies realtime (leave out --lockstep)")
            mode = "realtime"
            scenario = on_the_rig(scenario)
        # The plant: the bridge where there is one (--plant, or a scenario naming it).
        bridges = [s.name for s in scenario.nodes if _kind(s) == _kind(BRIDGE)]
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
                   + ([RECORDER.name] if self.recorder_apart() else [])) \
            + ([FOXGLOVE.name] if foxglove is not None else [])
        unknown = sorted(set(self.cpus) - set(started))
        if unknown:
            where = (f" (the recorder runs in {self.plant_name}'s process)"
                     if self.recorder_with_plant() else "")
            raise UpError(f"--cpu for {unknown}: this run starts the processes "
                          f"{started}{where}")

    def recorder_with_plant(self) -> bool:
        """Whether the recorder runs in the simulator's process: in realtime at normal
        scheduling, where each delivery to another process costs the loop deadlines
        (docs/performance.md). Not with --rt (the recorder then runs apart, below the
        loop's priority), nor on the rig (the bridge's board thread would share the
        interpreter with it)."""
        from heli_bringup.composed import NODES

        plant = self.plant
        return (self.record is not None and not self.composed and self.mode == "realtime"
                and self.rt_priority is None and plant is not None and plant.name in NODES
                and _kind(plant) == SIMULATOR)

    def recorder_apart(self) -> bool:
        """Whether the recorder is a process of its own."""
        return self.record is not None and not self.composed and not self.recorder_with_plant()

    @property
    def plant(self) -> NodeSpec | None:
        """The simulator or the bridge; None for a scenario without one."""
        return next((s for s in self.scenario.nodes if s.name == self.plant_name), None)

    @property
    def min_readers_parameter(self) -> str:
        """The plant's parameter for the readers sample 0 waits for, in this mode."""
        return f"{self.mode}_min_subscribers"

    def describe(self) -> str:
        """The run in one line, as `heli up` opens with it."""
        return (f"{self.scenario.path.name}: {self.mode}, "
                f"{self.duration:g} s{' (sim time)' if self.mode == 'lockstep' else ''}, "
                f"nodes {[s.name for s in self.scenario.nodes]}"
                + (f", recording to {self.record}" if self.record else "")
                + (f" (in {self.plant_name}'s process)" if self.recorder_with_plant() else "")
                + (", all in one process" if self.composed else "")
                + (f", on the {self.board_type()} board" if self.on_rig else "")
                + (f", rig file {self.rig.path}" if self.rig is not None else "")
                + (f", loop at SCHED_FIFO {self.rt_priority}" if self.rt_priority else ""))

    def params(self, spec: NodeSpec) -> dict:
        """The parameters a scenario node gets besides the scenario file."""
        params = dict(self.extra_params.get(spec.name, {}))
        lockstep = self.mode == "lockstep"
        if _kind(spec) == SIMULATOR:
            params.setdefault("mode", self.mode)
            if lockstep:
                # The simulator holds at the last sample: the run ends exactly there.
                params.setdefault("stop_at", self.duration)
        elif lockstep:
            params.setdefault("use_sim_time", True)
        if self.on_rig and _kind(spec) == SCRIPTED_REFERENCE:
            params.setdefault("lead", RIG_REFERENCE_LEAD)
        if lockstep and self.scripted():
            # The references are settled before each answer (docs/time.md): the script
            # waits for all its readers, the controllers for the script.
            if _kind(spec) == SCRIPTED_REFERENCE:
                params.setdefault("min_subscribers", self.reference_readers())
            elif _kind(spec) in REFERENCE_READERS:
                params.setdefault("wait_for_reference", True)
        return params

    def recorder_params(self) -> dict:
        params = {"output": str(self.record), "storage": self.storage,
                  "overwrite": self.overwrite}
        if self.mode == "lockstep":
            params["use_sim_time"] = True
        return params

    def scripted(self) -> list[NodeSpec]:
        return [s for s in self.scenario.nodes if _kind(s) == SCRIPTED_REFERENCE]

    def feeders(self) -> set[str]:
        """The names of the nodes that stop when the rig lands (FEEDERS)."""
        return {s.name for s in self.scenario.nodes if _kind(s) in FEEDERS}

    def flies_a_controller(self) -> bool:
        return any(_kind(s) in REFERENCE_READERS for s in self.scenario.nodes)

    def reference_readers(self) -> int:
        """Readers of /heli/reference this run starts: the controllers, the recorder."""
        return (sum(_kind(s) in REFERENCE_READERS for s in self.scenario.nodes)
                + (self.record is not None))

    def expected_references(self) -> int | None:
        """In lockstep with one scripted reference: how many references it has published
        once the clock stands at the duration (heli_joystick.profile.ReferenceStream),
        which the recorder must hold before the run stops; else None."""
        scripted = self.scripted()
        if self.mode != "lockstep" or len(scripted) != 1:
            return None
        from heli_joystick.profile import NS, ProfileError, sim_time_stream

        values = node_params(self.scenario.params, scripted[0].name)
        values.update(self.extra_params.get(scripted[0].name, {}))
        try:
            stream = sim_time_stream(values)
        except ProfileError:
            return None  # the node says what is wrong with its parameters
        return stream.count_until(int(round(self.duration * NS)))

    def scheduling_env(self, spec: NodeSpec | None) -> dict | None:
        """With --rt, the environment asking a loop node (spec None: the composed
        process) for SCHED_FIFO and locked memory, any other for BESIDE_NICE."""
        if self.rt_priority is None:
            return None
        from heli_common.priority import NICE_ENV, RT_ENV

        env = {k: v for k, v in os.environ.items() if k not in (RT_ENV, NICE_ENV)}
        if spec is None or _kind(spec) in LOOP_NODES or self._flies_by_hand(spec):
            env[RT_ENV] = str(self.rt_priority)
        else:
            env[NICE_ENV] = str(BESIDE_NICE)
        return env

    def _flies_by_hand(self, spec: NodeSpec) -> bool:
        """A teleop in manual mode: it answers every sample, in the loop."""
        if _kind(spec) != ("heli_joystick", "teleop"):
            return False
        run = self.extra_params.get(spec.name, {})
        return (run.get("mode") or node_params(self.scenario.params, spec.name)
                .get("mode")) == "manual"

    def board_type(self) -> str:
        """The bridge's board_type: the run's, else the scenario's, else its default."""
        run = self.extra_params.get(self.plant_name, {})
        return str(run.get("board_type") or node_params(self.scenario.params, self.plant_name)
                   .get("board_type", "q8_usb"))

    def composed_argv(self) -> list[str]:
        """The `composed` command line of every node of the scenario (and the recorder),
        the plant made last, waiting for the readers of /heli/measurement among them
        and `heli up`'s own."""
        from heli_bringup.composed import MEASUREMENT_READERS, NODES

        specs = list(self.scenario.nodes)
        unknown = [s.name for s in specs if s.name not in NODES]
        if unknown:
            raise UpError(f"--composed: no composable class for node(s) {unknown}; "
                          f"composable: {sorted(NODES)}")
        specs.sort(key=lambda s: s.name == self.plant_name)
        params = {s.name: self.params(s) for s in specs}
        if self.record is not None:
            specs.insert(0, RECORDER)
            params[RECORDER.name] = self.recorder_params()
        if self.plant_name in params:
            readers = sum(s.name in MEASUREMENT_READERS for s in specs) + 1
            params[self.plant_name].setdefault(self.min_readers_parameter, readers)
        return self._composed(specs, params)

    def plant_argv(self, plant_params: dict) -> list[str]:
        """The `composed` command line of the recorder and the plant in one process
        (recorder_with_plant): the plant made once the recorder has matched the graph of
        the scenario's other nodes, closed first at the first SIGINT."""
        others = sorted(s.name for s in self.scenario.nodes if s.name != self.plant_name)
        params = {RECORDER.name: self.recorder_params(), self.plant_name: plant_params}
        return self._composed([RECORDER, self.plant], params,
                              ["--staged", "--wait-for", ",".join(others)])

    def _composed(self, specs: list[NodeSpec], params: dict[str, dict],
                  options: list[str] = ()) -> list[str]:
        argv = [str(processes.executable_path("heli_bringup", "composed")), *options]
        argv += [s.name for s in specs]
        argv += ["--ros-args", "--params-file", str(self.scenario.path)]
        for name, values in params.items():
            for key, value in values.items():
                argv += ["-p", f"{name}:{key}:={param_text(value)}"]
        return argv


def on_the_rig(scenario: Scenario) -> Scenario:
    """The scenario with the hardware bridge in its simulator's place; its other nodes,
    references and teleop as they are."""
    sims = [s for s in scenario.nodes if _kind(s) == SIMULATOR]
    if len(sims) != 1:
        raise UpError(f"--plant: {scenario.path.name} has {len(sims)} heli_plant/sim nodes; "
                      "the bridge takes the place of exactly one")
    if any(s.name == BRIDGE.name for s in scenario.nodes):
        raise UpError(f"--plant: {scenario.path.name} already has a node named "
                      f"{BRIDGE.name!r}")
    nodes = [BRIDGE if s is sims[0] else s for s in scenario.nodes]
    return replace(scenario, nodes=nodes)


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
    from heli_joystick.profile import ProfileError, parse_profile

    for spec in scenario.nodes:
        if _kind(spec) != SCRIPTED_REFERENCE:
            continue
        lines = node_params(scenario.params, spec.name).get("profile")
        if lines is None:
            continue  # the node itself says that it needs one
        try:
            parse_profile(lines if isinstance(lines, list) else [lines])
        except ProfileError as err:
            raise ScenarioError(f"{scenario.path}: {spec.name}.profile: {err}") from None
