"""The simulator's parameters, declared with descriptions and ranges (the rig file's
values as defaults); the node reads them once at start. Its safety parameters
(SIMULATOR_FIXED) are fixed for the run: a live change is refused
(heli_common.parameters.refuse_fixed)."""

from __future__ import annotations

from heli_common.parameters import descriptor as d
from heli_common.parameters import fixed
from heli_plant.build import DEFAULTS
from heli_plant.model import Rig

#: The simulator's safety parameters: fixed for the run.
SIMULATOR_FIXED = ("command_timeout",)


def declare_simulator_parameters(node, base: Rig) -> None:
    """The simulator's own parameters (the rig's: heli_plant.rig_parameter)."""
    node.declare_parameter("v_s0", base.params.v_s0, d(
        "True hover voltage sum of the simulated rig, V (another rig: 7.0-7.7)",
        0.1, 20.0, read_only=True))
    node.declare_parameter("mode", DEFAULTS["mode"], d(
        "realtime: wall-clock timer; lockstep: wait for the answer to each sample",
        read_only=True, constraints="realtime | lockstep"))
    node.declare_parameter("rate_hz", 1.0 / base.params.sample_time, d(
        "Sample rate, Hz (the rig runs at 500)", 1.0, 10000.0, read_only=True))
    node.declare_parameter("initial_state", DEFAULTS["initial_state"], d(
        "Initial [p, p_dot, e, e_dot, travel, travel_rate] in rad, rad/s", read_only=True))
    node.declare_parameter("command_timeout", DEFAULTS["command_timeout"], fixed(
        "realtime: no voltage for this long (s) puts 0 V on both motors", 0.001, 10.0))
    node.declare_parameter("lockstep_timeout", DEFAULTS["lockstep_timeout"], d(
        "lockstep: wall-clock seconds to wait for an answer (or for the graph at start) "
        "before giving up with an error", 0.01, 3600.0))
    node.declare_parameter("lockstep_resend", DEFAULTS["lockstep_resend"], d(
        "lockstep: re-publish the waiting sample after this many wall-clock seconds "
        "without an answer (a reader that matched late gets it; readers ignore repeats)",
        0.001, 3600.0))
    node.declare_parameter("stop_at", DEFAULTS["stop_at"], d(
        "lockstep: sim time (s) of the last sample; the loop holds there, so a run "
        "ends exactly at its duration (0: run until stopped)", 0.0, 1e9, read_only=True))
    node.declare_parameter("lockstep_min_subscribers", DEFAULTS["lockstep_min_subscribers"], d(
        "lockstep: matched readers of /heli/measurement needed before sample 0",
        0, 100, integer=True, read_only=True))
    node.declare_parameter("realtime_min_subscribers", DEFAULTS["realtime_min_subscribers"], d(
        "realtime: matched readers of /heli/measurement (and a publisher of "
        "/heli/voltages) needed before sample 0; 0: start at once", 0, 100,
        integer=True, read_only=True))
    node.declare_parameter("start_timeout", DEFAULTS["start_timeout"], d(
        "realtime: wall-clock seconds to wait for that graph before giving up with an "
        "error naming what did not match", 0.01, 3600.0, read_only=True))
    node.declare_parameter("noise_std", DEFAULTS["noise_std"], d(
        "Gaussian measurement noise on pitch, elevation, travel, rad (after the encoder)",
        read_only=True))
    node.declare_parameter("noise_seed", DEFAULTS["noise_seed"], d(
        "Seed of the measurement noise", 0, 2**31 - 1, integer=True, read_only=True))
    node.declare_parameter("quantize", DEFAULTS["quantize"], d(
        "Quantize angles to the encoder counts ("
        f"{'/'.join(map(str, base.params.counts_per_rev))} per rev)", read_only=True))
    node.declare_parameter("substeps", DEFAULTS["substeps"], d(
        "RK4 steps per sample", 1, 100, integer=True, read_only=True))
    node.declare_parameter("executor", DEFAULTS["executor"], d(
        "events | single_threaded (read from the command line at start)", read_only=True))
