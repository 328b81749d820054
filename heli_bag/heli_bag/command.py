"""`heli bag repair RUN`: make a bag a killed recorder left whole where it is.

Reading a bag never does this."""

from __future__ import annotations

import sys
from pathlib import Path

from heli_bag import bagio


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    repair = sub.add_parser("repair", help="make a bag cut off mid-write whole, in place",
                            description=__doc__.splitlines()[0])
    repair.add_argument("run", metavar="RUN", help="the bag directory")
    repair.add_argument("--json", action="store_true",
                        help="print one JSON object: the bag, whether it was whole, what was done")


def run(args) -> int:
    bag = Path(args.run)
    if not bag.is_dir():
        print(f"heli bag repair: {str(bag)!r} is not a bag directory", file=sys.stderr)
        return 2
    try:
        done = bagio.repair(bag)
    except (bagio.BagError, OSError) as err:
        print(f"heli bag repair: {err}", file=sys.stderr)
        return 1
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps({"bag": bag, "whole": not done, "repaired": done}))
        return 0
    for note in done:
        print(f"{bag}: {note}")
    if not done:
        print(f"{bag}: whole; nothing to repair")
    return 0
