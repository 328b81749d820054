"""A `heli` verb as a package registers it: an entry point of the group `heli.verbs`,
named for the verb, pointing at a `Verb`.

The `heli` command lists every verb with its one-line help from these objects alone
and imports a verb's module only when that verb runs, as ros2cli and colcon find
theirs: `heli design` never pays for rclpy, nor `heli up` for python-control.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

#: The entry-point group of the `heli` verbs (a package's setup.py declares them).
GROUP = "heli.verbs"


@dataclass(frozen=True)
class Verb:
    """`module` holds `add_arguments(parser)` and `run(args) -> int`; with `passthrough`,
    `main(argv) -> int` takes the rest of the command line untouched (`heli run`)."""

    module: str
    help: str
    passthrough: bool = False

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)
