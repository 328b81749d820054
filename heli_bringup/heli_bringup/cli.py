"""The `heli` command: one entry point, a verb per job.

Each verb lives in its own module with `add_arguments(parser)` and `run(args) -> int`;
they are imported only when used, so `heli design` never pays for rclpy.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# verb: (module, one-line help)
VERBS = {
    "design": ("heli_analysis.design", "print the rig's constants and the designed gains"),
    "run": ("heli_bringup.run", "run a package's executable (as `ros2 run`)"),
    "up": ("heli_bringup.up",
           "start a scenario's nodes (lockstep or realtime), optionally recording"),
    "record": ("heli_record.record", "record the heli topics to a bag (as `ros2 bag record`)"),
    "analyze": ("heli_analysis.analyze", "figures and step metrics of a bag"),
    "bag": ("heli_bag.command", "repair a bag a killed recorder left (heli bag repair RUN)"),
    "param": ("heli_bringup.param", "get, set or list a running node's parameters"),
    "demo": ("heli_bringup.demo", "the lab's headline experiments, recorded and analyzed"),
    "scope": ("heli_scope.scope", "live plots and tuning panel"),
    "doctor": ("heli_bringup.doctor",
               "check this machine for a lab run (discovery, shared memory, CPUs, real "
               "time, a calibration loop, rig SDK, joystick, display)"),
    "foxglove": ("heli_foxglove.command",
                 "Foxglove WebSocket bridge: watch and tune from the Foxglove app"),
    "estimate-noise": ("heli_analysis.estimate_noise",
                       "measurement-noise variances from a still segment of a bag"),
    "export": ("heli_analysis.export",
               "a bag as tables for MATLAB, Octave and notebooks (csv, mat, parquet)"),
    "identify": ("heli_analysis.identify",
                 "the rig's constants (V_s0, K1, K2, K3) fitted to a recorded run"),
    "report": ("heli_analysis.report", "one self-contained HTML page of a run"),
    "sim": ("heli_offline.sim",
            "a lockstep scenario offline, in one Python loop: the node graph's bag, faster"),
    "sweep": ("heli_offline.sweep",
              "fly many designs of a scenario offline: metrics table, CSV/Parquet, figures"),
    "check": ("heli_grade.check", "judge a design or a recorded run against a lab part's spec"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="heli", description="The 3-DOF lab helicopter on ROS 2: simulate, fly, "
        "record, analyze, design and tune.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for verb, (module, help_text) in VERBS.items():
        p = sub.add_parser(verb, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        _load(module).add_arguments(p)
    return parser


def _load(module: str):
    return importlib.import_module(module)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    argv = sys.argv[1:] if argv is None else argv
    # `heli run` passes everything after the executable through untouched.
    if argv[:1] == ["run"]:
        return _load("heli_bringup.run").main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(_load(args._module).run(args) or 0)
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    sys.exit(main())
