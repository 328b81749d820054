"""A `heli` verb as a package registers it: an entry point in group `heli.verbs`.

The `heli` command lists every verb with its help from these objects alone and imports a
verb's module only when it runs, as ros2cli and colcon do: `heli design` never pays for
rclpy, nor `heli up` for python-control.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

#: The entry-point group of the `heli` verbs (a package's setup.py declares them).
GROUP = "heli.verbs"


@dataclass(frozen=True)
class Verb:
    """A verb: its module (`add_arguments`, `run`; with `passthrough`, `main(argv)`) and help.

    passthrough: `main(argv) -> int` takes the rest of the command line untouched (`heli
    run`)."""

    module: str
    help: str
    passthrough: bool = False

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)
