"""The bridge's parameters, declared with descriptions and ranges (the rig file's values
as defaults); the node reads them once at start. Its safety parameters (BRIDGE_FIXED)
are fixed for the run: a live change is refused (heli_common.parameters.refuse_fixed);
board_watchdog_off comes from the rig file only (rig_file_watchdog_off)."""

from __future__ import annotations

from pathlib import Path

from heli_common.parameters import descriptor as d
from heli_common.parameters import fixed
from heli_hardware.board import BoardConfig
from heli_plant.model import Rig, RigConfigError, default_rig_file

#: The board watchdog's default, s: the rig's (config/rig_q8usb.yaml).
BOARD_WATCHDOG = 0.1
#: The longest board watchdog, s: a stalled bridge leaves the motors on no longer.
BOARD_WATCHDOG_MAX = 1.0
#: The rig file's section of facts of its hardware (beside `rig:`, its dynamics).
HARDWARE_SECTION = "hardware"
#: The bridge's safety parameters: fixed for the run.
BRIDGE_FIXED = ("command_timeout", "board_watchdog", "board_watchdog_off")


def rig_file_watchdog_off(rig_file: str | None) -> bool:
    """Whether the rig file (default: default_rig_file()) says its board has no
    watchdog: `hardware: {board_watchdog_off: true}`; False when it says nothing.
    Raises RigConfigError naming the file for anything but true or false."""
    import yaml

    path = Path(rig_file) if rig_file else default_rig_file()
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise RigConfigError(f"{path}: cannot read its {HARDWARE_SECTION}: section "
                             f"({' '.join(str(err).split())})") from None
    section = data.get(HARDWARE_SECTION) if isinstance(data, dict) else None
    if section is None:
        return False
    value = section.get("board_watchdog_off", False) if isinstance(section, dict) else None
    if not isinstance(value, bool):
        raise RigConfigError(f"{path}: {HARDWARE_SECTION}: board_watchdog_off={value!r} "
                             "must be true or false")
    return value


def declare_bridge_parameters(node, rig: Rig, watchdog_off: bool) -> None:
    """The bridge's own parameters (the rig's: heli_plant.rig_parameter); watchdog_off:
    what the rig file says (rig_file_watchdog_off)."""
    p = rig.params
    node.declare_parameter("board_type", "q8_usb", d(
        "HIL board type as Quanser's SDK names it (q8_usb), or 'emulated' for the "
        "simulated rig behind an emulated board", read_only=True))
    node.declare_parameter("board_identifier", "0", d(
        "Which board of that type ('0': the first)", read_only=True))
    node.declare_parameter("encoder_channels", [0, 1, 2], d(
        "Encoder input channels of pitch, elevation, travel", read_only=True))
    node.declare_parameter("counts_per_rev", list(p.counts_per_rev), d(
        "Encoder counts per revolution of pitch, elevation, travel", read_only=True))
    node.declare_parameter("encoder_signs", [1, 1, 1], d(
        "+1 or -1 per encoder: counting direction against the angle's", read_only=True))
    # Zeroed at rest, count 0 is the lower stop: the model's, as the simulator's encoder.
    node.declare_parameter("elevation_offset", float(p.elevation_limits[0]), d(
        "Elevation (rad) at encoder count 0: the rig's lower stop (its elevation_limits_deg), "
        "where it rests when the encoders are zeroed", -1.5, 0.0, read_only=True))
    node.declare_parameter("analog_channels", [0, 1], d(
        "Analog output channels of the front and back motor", read_only=True))
    node.declare_parameter("rate_hz", 1.0 / p.sample_time, d(
        "Sample rate of the encoder task, Hz (the rig runs at 500)", 1.0, 10000.0,
        read_only=True))
    node.declare_parameter("clock", "HARDWARE_CLOCK_0", d(
        "Clock of the encoder task (quanser.hardware.Clock name), or 'software' for "
        "immediate reads timed by the OS", read_only=True))
    node.declare_parameter("v_max", float(p.v_max), d(
        "Saturation of each motor voltage, V", 0.1, 10.0, read_only=True))
    node.declare_parameter("command_timeout", 0.1, fixed(
        "No voltage for this long (s) puts 0 V on both motors until commands resume",
        0.001, 10.0))
    node.declare_parameter("fault_margin", 0.15, d(
        "Angles this far (rad) beyond the mechanical stops are an encoder fault: 0 V, "
        "latched until restart", 0.0, 3.0, read_only=True))
    node.declare_parameter("reset_encoders", True, d(
        "Zero the encoders at start (the rig at rest on its lower stop, head level)",
        read_only=True))
    node.declare_parameter("board_watchdog", BOARD_WATCHDOG, fixed(
        "Board watchdog, s: the board itself puts the motors at 0 V when the bridge "
        "misses it this long (crash, SIGKILL); 0: off, refused on a real board unless "
        "its rig file says board_watchdog_off", 0.0, BOARD_WATCHDOG_MAX))
    node.declare_parameter("board_watchdog_off", watchdog_off, fixed(
        "true: a real board may run with board_watchdog 0 (nothing then puts its "
        f"motors at 0 V if this process is killed). Taken from the rig file only "
        f"({HARDWARE_SECTION}: board_watchdog_off: true in the file rig_file names); "
        "any other value from -p or a params file is refused at start"))
    node.declare_parameter("watchdog_digital_channels", list(range(8)), d(
        "Digital outputs that go tristate when the board watchdog expires (the "
        "Q8-series resets its analog outputs to 0 V only together with these)",
        read_only=True))
    node.declare_parameter("realtime_min_subscribers", 0, d(
        "Matched readers of /heli/measurement (and a publisher of /heli/voltages) "
        "needed before the board's sample task starts; 0: start at once", 0, 100,
        integer=True, read_only=True))
    node.declare_parameter("start_timeout", 20.0, d(
        "Wall-clock seconds to wait for that graph before giving up with an error "
        "naming what did not match", 0.01, 3600.0, read_only=True))
    node.declare_parameter("rest_check", True, d(
        "Take off only with the rig at rest (and, without reset_encoders, on its lower "
        "stop, head level): the encoders are read twice before the sample task starts",
        read_only=True))
    node.declare_parameter("emulated.initial_state", [0.0] * 6, d(
        "emulated board: initial [p, p_dot, e, e_dot, travel, travel_rate]; all zero: "
        "at rest on the lower elevation stop", read_only=True))
    node.declare_parameter("emulated.v_s0", float(p.v_s0), d(
        "emulated board: true hover voltage sum of the emulated rig, V", 0.1, 20.0,
        read_only=True))
    node.declare_parameter("emulated.record", "", d(
        "emulated board: file to write what reached its outputs to, at close (JSON)",
        read_only=True))
    node.declare_parameter("executor", "events", d(
        "events | single_threaded (read from the command line at start)", read_only=True))


def board_config(get) -> BoardConfig:
    """The board's settings from the declared parameters (get(name) -> value);
    ValueError or TypeError for one that is not of its kind."""
    return BoardConfig(
        board_type=str(get("board_type")), identifier=str(get("board_identifier")),
        encoder_channels=tuple(int(c) for c in get("encoder_channels")),
        analog_channels=tuple(int(c) for c in get("analog_channels")),
        rate_hz=float(get("rate_hz")), clock=str(get("clock")),
        reset_encoders=bool(get("reset_encoders")),
        watchdog_timeout=float(get("board_watchdog")),
        watchdog_digital_channels=tuple(int(c) for c in get("watchdog_digital_channels")))


def watchdog_off_refusal(asked: bool, watchdog_off: bool, rig_file: str) -> str | None:
    """Why board_watchdog_off=asked is refused when the rig file says watchdog_off (None:
    it agrees): it is a fact of the rig, taken from the rig file only."""
    if bool(asked) == watchdog_off:
        return None
    return (f"board_watchdog_off={asked} refused: it is taken from the rig file only "
            f"({HARDWARE_SECTION}: board_watchdog_off: true in {rig_file}, which says "
            f"{str(watchdog_off).lower()}), never from -p or a params file: a board without "
            "its own watchdog is a fact of the rig, not of one run")


def watchdog_refusal(config: BoardConfig, watchdog_off: bool, rig_file: str) -> str | None:
    """Why a board watchdog of 0 s is refused on a real board whose rig file does not say
    it has none (None: allowed)."""
    if config.watchdog_timeout != 0 or config.board_type == "emulated" or watchdog_off:
        return None
    return (f"board_watchdog=0 turns the {config.board_type} board's own watchdog off: a "
            "killed bridge would leave the last voltages on the motors. Use the rig's "
            f"{BOARD_WATCHDOG:g} s (config/rig_q8usb.yaml), or, if this board has none, say "
            f"{HARDWARE_SECTION}: board_watchdog_off: true in the rig file ({rig_file})")
