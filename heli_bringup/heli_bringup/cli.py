"""The `heli` command: one entry point, a verb per job, each registered by its package.

A package declares its verbs as entry points of the group `heli.verbs`
(heli_common.verbs.Verb: the module and the one-line help), as ros2cli and colcon find
theirs. The parser lists every verb from those objects and imports only the module of
the verb that runs, so `heli design` never pays for rclpy nor `heli up` for
python-control.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import entry_points

from heli_common.command_line import RosArgsError, ros_args_dest, split_ros_args
from heli_common.verbs import GROUP, Verb


class VerbConflict(RuntimeError):
    """Two installed packages register the same verb."""


def find_verbs() -> dict[str, Verb]:
    """{verb: Verb} of every installed package, by name. Raises VerbConflict naming both
    packages when two register one name, TypeError when an entry point is no Verb."""
    verbs: dict[str, Verb] = {}
    where: dict[str, str] = {}
    for ep in entry_points(group=GROUP):
        if ep.name in verbs and ep.value != where[ep.name]:
            raise VerbConflict(f"verb {ep.name!r} is registered twice: by {where[ep.name]} "
                               f"and by {ep.value}; uninstall one of them")
        verb = ep.load()
        if not isinstance(verb, Verb):
            raise TypeError(f"entry point {ep.name} = {ep.value} of group {GROUP} is a "
                            f"{type(verb).__name__}; it must be a heli_common.verbs.Verb")
        verbs[ep.name], where[ep.name] = verb, ep.value
    return dict(sorted(verbs.items()))


def build_parser(verbs: dict[str, Verb], chosen: str | None = None) -> argparse.ArgumentParser:
    """The parser of every verb, with the arguments of `chosen` only (its module loaded)."""
    parser = argparse.ArgumentParser(
        prog="heli", description="The 3-DOF lab helicopter on ROS 2: simulate, fly, "
        "record, analyze, design and tune.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for name, verb in verbs.items():
        p = sub.add_parser(name, help=verb.help, description=verb.help)
        if name == chosen:
            p.set_defaults(_verb=verb)
            verb.load().add_arguments(p)
            parser.chosen = p
    return parser


def parse_args(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """The namespace of `heli VERB ...`; a verb that runs a node gets every `--ros-args
    ... --` section of the line as rcl reads them (heli_common.command_line.parse_args)."""
    chosen = getattr(parser, "chosen", None)
    dest = None if chosen is None else ros_args_dest(chosen)
    if dest is None or "--ros-args" not in argv:
        return parser.parse_args(argv)
    try:
        own, ros = split_ros_args(argv)
    except RosArgsError as err:
        chosen.error(str(err))
    args = parser.parse_args(own)
    setattr(args, dest, ros)
    return args


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    argv = sys.argv[1:] if argv is None else argv
    try:
        verbs = find_verbs()
    except (VerbConflict, TypeError) as err:
        print(f"heli: {err}", file=sys.stderr)
        return 2
    chosen = argv[0] if argv and argv[0] in verbs else None
    try:
        # `heli run` passes everything after the executable through untouched.
        if chosen and verbs[chosen].passthrough:
            return int(verbs[chosen].load().main(argv[1:]) or 0)
        args = parse_args(build_parser(verbs, chosen), argv)
        return int(args._verb.load().run(args) or 0)
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    sys.exit(main())
