"""`heli doctor [--clean-shm] [--board TYPE:ID] [--no-ring] [--json]`: what this machine means for a
lab run, as `ros2 doctor` is for ROS: each check prints what it found and, when
something is off, the fix. Exit status 1 when something would stop a lab run (a
discovery range ROS refuses, another heli graph on this domain, a loop that misses
most deadlines, a board asked for that fails a check), else 0.

Checks: DDS discovery range and domain, and whether other nodes share the domain; the
Fast DDS transport and shared-memory files left by dead processes (removed with
--clean-shm when no living process holds them, as `fastdds shm clean` decides:
their lock files are unlocked); CPUs and their frequency governor; permission for
real-time scheduling (`heli up --rt`); a calibration loop (the bare rclpy ring at
500 Hz for a few seconds) with its deadline rate; Quanser's HIL SDK and, with
--board, the board (heli_doctor.board: SDK loaded, board opened, watchdog set and
cleared, the board's clock at the sample rate, closed at 0 V); joystick devices; a
display and the libraries Qt needs for `heli scope`.
"""

from __future__ import annotations

import ctypes.util
import fcntl
import importlib.util
import os
import re
import resource
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

OK, WARN, FAIL = "ok", "warn", "FAIL"
#: The values ROS 2 Jazzy takes for ROS_AUTOMATIC_DISCOVERY_RANGE.
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
#: Node names of a heli graph: another such graph on the domain answers our samples.
HELI_NODES = {"sim", "bridge", "controller", "estimator", "reference", "teleop", "record",
              "composed"}
#: Lock files of Fast DDS's shared-memory segments and ports (locked while in use).
SHM_LOCK = re.compile(r"^fastrtps_(?:[0-9a-z]{16}|port\d{1,5})_(?:el|sl)$")
#: Libraries Qt 6.5+ loads for X (xcb), with the Debian/Ubuntu package of each.
QT_XCB_LIBRARIES = {"xcb-cursor": "libxcb-cursor0", "xcb-icccm": "libxcb-icccm4",
                    "xcb-keysyms": "libxcb-keysyms1", "xcb-image": "libxcb-image0",
                    "xcb-render-util": "libxcb-render-util0", "xkbcommon-x11":
                    "libxkbcommon-x11-0", "xcb-xinerama": "libxcb-xinerama0"}
#: Below this share of met deadlines the calibration loop says a 500 Hz run fails.
RING_FAIL_PCT = 95.0
#: Below this it warns (the rig's loop should hold nearly every deadline).
RING_WARN_PCT = 99.9


@dataclass(frozen=True)
class Check:
    name: str
    status: str
    found: str
    fix: str = ""


# -- the checks (each takes what it reads, so a test can make it fail) ---------------------

def check_discovery(environ: Mapping[str, str] = os.environ) -> Check:
    value = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    domain = environ.get("ROS_DOMAIN_ID", "0") or "0"
    peers = environ.get("ROS_STATIC_PEERS", "")
    if not domain.isdigit() or not (0 <= int(domain) <= 232):
        return Check("discovery", FAIL, f"ROS_DOMAIN_ID={domain!r} is no domain",
                     "export ROS_DOMAIN_ID=N with N in 0-101 (one per rig in a lab)")
    if value and value not in DISCOVERY_RANGES:
        return Check("discovery", FAIL, f"ROS_AUTOMATIC_DISCOVERY_RANGE={value!r} is no range",
                     f"export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (one of "
                     f"{', '.join(DISCOVERY_RANGES)})")
    shown = value or "unset (heli's executables use LOCALHOST; ros2 tools SUBNET)"
    found = f"range {shown}, domain {domain}" + (f", static peers {peers}" if peers else "")
    if value in ("SUBNET", "SYSTEM_DEFAULT"):
        return Check("discovery", WARN, found + ": every machine of the subnet on this "
                     "domain sees the rig's topics and can command it",
                     "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, or give each rig "
                     "its own ROS_DOMAIN_ID")
    return Check("discovery", OK, found)


def check_graph(node_names: Callable[[], list[str]]) -> Check:
    """Other nodes on this domain (node_names: the names seen after discovery)."""
    try:
        names = sorted(set(node_names()))
    except Exception as err:  # rclpy refused the environment: say so, as the others do
        return Check("graph", FAIL, f"could not join the domain: {' '.join(str(err).split())}",
                     "fix the discovery settings above")
    heli = sorted(n for n in names if n.split("/")[-1] in HELI_NODES)
    if heli:
        return Check("graph", FAIL, f"a heli graph already runs on this domain: {heli}",
                     "stop it, or run on another domain (export ROS_DOMAIN_ID=N)")
    if names:
        return Check("graph", WARN, f"other nodes on this domain: {names}",
                     "make sure none of them publishes /heli/* topics")
    return Check("graph", OK, "no other node on this domain")


def check_transport(environ: Mapping[str, str] = os.environ) -> Check:
    """The transports the loop's messages take. With discovery on localhost,
    rmw_fastrtps sets its participants' transports itself (shared memory, and UDPv4
    for discovery and what shared memory cannot carry) and never reads
    FASTDDS_BUILTIN_TRANSPORTS: a value there only misleads whoever reads it."""
    rmw = environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    transports = environ.get("FASTDDS_BUILTIN_TRANSPORTS", "")
    if not rmw.startswith("rmw_fastrtps"):
        return Check("transport", OK, f"{rmw}: its own transports")
    if environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST") != "LOCALHOST":
        return Check("transport", OK, f"{rmw}, Fast DDS transports {transports or 'DEFAULT'}")
    found = f"{rmw} on localhost: shared memory + UDPv4 (set by the rmw)"
    if transports:
        return Check("transport", WARN,
                     f"{found}; FASTDDS_BUILTIN_TRANSPORTS={transports} is not read",
                     "unset FASTDDS_BUILTIN_TRANSPORTS (rmw_fastrtps ignores it when "
                     "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)")
    return Check("transport", OK, found)


def _locked(path: Path) -> bool:
    try:
        with open(path, "ab") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True


def stale_shm_files(shm_dir: Path = Path("/dev/shm")) -> list[Path]:
    """Fast DDS shared-memory files that no living process holds: each segment or port
    has a lock file (`_el`, `_sl`) that its owner keeps locked while it lives."""
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return []
    stale: list[Path] = []
    for name in sorted(names):
        if not SHM_LOCK.match(name) or _locked(shm_dir / name):
            continue
        base = name[:-3]
        stale += [shm_dir / name, shm_dir / base]
        if "_port" in base:
            stale.append(shm_dir / f"sem.{base}_mutex")
    return [p for p in dict.fromkeys(stale) if p.exists()]


def check_shm(shm_dir: Path = Path("/dev/shm"), clean: bool = False) -> Check:
    stale = stale_shm_files(shm_dir)
    if not stale:
        return Check("shared memory", OK, f"no Fast DDS files of dead processes in {shm_dir}")
    if clean:
        for p in stale:
            try:
                p.unlink()
            except OSError:
                pass
        left = [p for p in stale if p.exists()]
        return Check("shared memory", WARN if left else OK,
                     f"removed {len(stale) - len(left)} Fast DDS files of dead processes"
                     + (f"; could not remove {len(left)}" if left else ""))
    return Check("shared memory", WARN,
                 f"{len(stale)} Fast DDS files of dead processes in {shm_dir}",
                 "heli doctor --clean-shm removes them (only those no living process holds)")


def check_cpus(cpus: set[int] | None = None, sysfs: Path = Path("/sys/devices/system/cpu")
               ) -> Check:
    cpus = os.sched_getaffinity(0) if cpus is None else cpus
    governors = {}
    for c in sorted(cpus):
        try:
            governors[c] = (sysfs / f"cpu{c}/cpufreq/scaling_governor").read_text().strip()
        except OSError:
            continue
    found = f"{len(cpus)} CPU(s)" + (f", governor {sorted(set(governors.values()))}"
                                     if governors else ", frequency governor not exposed")
    slow = sorted(c for c, g in governors.items() if g in ("powersave", "conservative"))
    if slow:
        return Check("cpus", WARN, found, "sudo cpupower frequency-set -g performance (CPUs "
                     f"{slow} scale down between samples, late wake-ups follow)")
    if len(cpus) < 2:
        return Check("cpus", WARN, found, "a lab run uses 3-4 processes: 2 CPUs or more "
                     "hold the loop; on one, fly with heli up --composed")
    return Check("cpus", OK, found)


def check_realtime(rtprio: tuple[int, int] | None = None, euid: int | None = None) -> Check:
    soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO) if rtprio is None else rtprio
    euid = os.geteuid() if euid is None else euid
    if euid == 0 or soft > 0:
        return Check("realtime", OK, f"real-time scheduling allowed (rtprio limit {soft}"
                     f"{', root' if euid == 0 else ''}): heli up --rt can use it")
    return Check("realtime", WARN, f"no real-time scheduling (rtprio limit {soft}/{hard}): "
                 "heli up --rt runs at normal priority",
                 "add '@realtime - rtprio 90' and '@realtime - memlock unlimited' to "
                 "/etc/security/limits.conf and your user to the realtime group")


def check_ring(measure: Callable[[], dict]) -> Check:
    try:
        figures = measure()
    except Exception as err:  # the calibration loop did not run: say why
        return Check("calibration loop", FAIL, f"the ring did not run: {err}",
                     "check the discovery range and domain above")
    pct = figures["ring_500hz_deadline_met_pct"]
    found = (f"bare rclpy ring at 500 Hz: {pct:.2f} % of deadlines, p50 "
             f"{figures['ring_500hz_latency_p50_ms']:.2f} ms, p99 "
             f"{figures['ring_500hz_latency_p99_ms']:.2f} ms")
    if pct < RING_FAIL_PCT:
        return Check("calibration loop", FAIL, found, "the middleware alone misses deadlines "
                     "here: close what else runs, or fly with heli up --composed --rt")
    if pct < RING_WARN_PCT:
        return Check("calibration loop", WARN, found, "something else is busy; try heli up --rt")
    return Check("calibration loop", OK, found)


def check_quanser(board: str | None = None,
                  find_spec: Callable = importlib.util.find_spec) -> Check:
    """Whether Quanser's SDK is there at all; with a board, heli_doctor.board checks it."""
    if board is not None and board.partition(":")[0] == "emulated":
        return Check("rig", OK, "the emulated board needs no SDK; board emulated: below")
    try:
        sdk = find_spec("quanser.hardware") is not None
    except ModuleNotFoundError:
        sdk = False
    if not sdk:
        return Check("rig", FAIL if board else WARN, "Quanser's HIL SDK (quanser.hardware) "
                     "is not installed: the simulator works, the real rig does not",
                     "on the rig PC: install Quanser's Python HIL SDK (docs/real-rig.md)")
    if not board:
        return Check("rig", OK, "Quanser's HIL SDK is installed (heli doctor --board "
                     "q8_usb:0 opens the board)")
    return Check("rig", OK, f"Quanser's HIL SDK is installed; board {board}: below")


def check_joysticks(dev: Path = Path("/dev/input")) -> Check:
    sticks = sorted(dev.glob("js*")) if dev.is_dir() else []
    if not sticks:
        return Check("joystick", WARN, "no joystick device (/dev/input/js*)",
                     "plug in a gamepad to fly by hand, or use heli up keyboard")
    unreadable = [str(p) for p in sticks if not os.access(p, os.R_OK)]
    if unreadable:
        return Check("joystick", WARN, f"no permission to read {unreadable}",
                     "add your user to the 'input' group and log in again")
    return Check("joystick", OK, f"joystick devices {[str(p) for p in sticks]}")


def check_display(environ: Mapping[str, str] = os.environ,
                  find_library: Callable = ctypes.util.find_library) -> Check:
    if not (environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")):
        return Check("display", WARN, "no display (DISPLAY, WAYLAND_DISPLAY unset): heli "
                     "scope can only take --snapshot pictures",
                     "watch from another machine with heli foxglove, or ssh -X")
    if environ.get("DISPLAY") and not environ.get("WAYLAND_DISPLAY"):
        missing = [pkg for lib, pkg in QT_XCB_LIBRARIES.items() if find_library(lib) is None]
        if missing:
            return Check("display", WARN, f"X display {environ['DISPLAY']}, but Qt's xcb "
                         f"libraries are missing", f"sudo apt-get install {' '.join(missing)}")
    return Check("display", OK, "display " + (environ.get("WAYLAND_DISPLAY")
                                             or environ.get("DISPLAY", "")))


# -- the verb ---------------------------------------------------------------------------------

def _graph_node_names(seconds: float = 1.5) -> list[str]:
    from heli_common.runtime import PrivateContext

    with PrivateContext(executor="single_threaded") as ros:
        node = ros.node("_heli_doctor", start_parameter_services=False)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            ros.executor.spin_once(timeout_sec=0.1)
        return [n for n in node.get_node_names() if n != "_heli_doctor"]


def checks(args) -> list[Check]:
    from heli_bench import ring

    out = [check_discovery(), check_graph(_graph_node_names), check_transport(),
           check_shm(clean=args.clean_shm), check_cpus(), check_realtime()]
    if not args.no_ring:
        out.append(check_ring(lambda: ring.measure(500.0, args.ring_seconds)))
    out.append(check_quanser(args.board))
    if args.board:
        from heli_bringup.rig import default_rig_file, load_rig_file
        from heli_common.params_file import ParamsFileError
        from heli_doctor.board import board_checks

        try:
            wiring = load_rig_file(args.rig or default_rig_file()).hardware
        except ParamsFileError as err:
            out.append(Check("board", FAIL, str(err), "name a rig file with --rig FILE"))
        else:
            out += board_checks(args.board, wiring)
    out += [check_joysticks(), check_display()]
    return out


def add_arguments(parser) -> None:
    parser.add_argument("--clean-shm", action="store_true",
                        help="remove Fast DDS shared-memory files of dead processes")
    parser.add_argument("--board", metavar="TYPE:ID",
                        help="check this HIL board: SDK, open, watchdog, clock, close at 0 V "
                        "(q8_usb:0, or emulated)")
    parser.add_argument("--rig", metavar="FILE",
                        help="with --board: the rig file whose wiring to check it with "
                        "(channels, clock, rate, watchdog; default config/rig_q8usb.yaml)")
    parser.add_argument("--no-ring", action="store_true",
                        help="skip the calibration loop (a few seconds)")
    parser.add_argument("--ring-seconds", type=float, default=4.0,
                        help="seconds the calibration loop runs after its warm-up (default 4)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: every check, and those that fail")


def run(args) -> int:
    results = checks(args)
    failed = [c.name for c in results if c.status == FAIL]
    if args.json:
        from dataclasses import asdict

        from heli_common.jsonout import dumps

        print(dumps({"checks": [asdict(c) for c in results], "failed": failed}))
        return 1 if failed else 0
    width = max(len(c.name) for c in results)
    for c in results:
        print(f"{c.status:>4}  {c.name:<{width}}  {c.found}")
        if c.fix:
            print(f"{'':>4}  {'':<{width}}  fix: {c.fix}")
    print(f"\n{len(results)} checks: " + (f"{', '.join(failed)} would stop a lab run"
                                         if failed else "nothing stops a lab run"))
    sys.stdout.flush()
    return 1 if failed else 0
