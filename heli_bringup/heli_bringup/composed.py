"""Several heli nodes in one process, on one executor (rclpy's composition).

    composed sim estimator controller record --ros-args --params-file config/part4_observer.yaml

Each node is the same class its own executable runs and reads its own section of the
params files (`-p node:name:=value` sets one node's parameter). One process saves the
cross-process hop of every message: `make bench` measures what it buys.
"""

from __future__ import annotations

import importlib
import sys

from heli_common.runtime import run_nodes

#: node name -> (module, class)
NODES = {
    "sim": ("heli_plant.simulator", "Simulator"),
    "bridge": ("heli_hardware.bridge", "Bridge"),
    "controller": ("heli_control.controller_node", "Controller"),
    "estimator": ("heli_estimator.estimator_node", "Estimator"),
    "reference": ("heli_joystick.reference", "ScriptedReference"),
    "teleop": ("heli_joystick.teleop", "Teleop"),
    "joy": ("heli_joystick.joy", "Joystick"),
    "record": ("heli_record.recorder", "Recorder"),
    "open_loop": ("heli_control.open_loop", "OpenLoop"),
}

#: Nodes that subscribe to /heli/measurement (the simulator waits for them in lockstep).
MEASUREMENT_READERS = {"controller", "estimator", "record", "teleop", "open_loop"}


def node_classes(names: list[str]) -> list:
    unknown = [n for n in names if n not in NODES]
    if unknown or not names:
        raise SystemExit(f"composed: unknown node(s) {unknown}; choose from {sorted(NODES)}")
    return [getattr(importlib.import_module(NODES[n][0]), NODES[n][1]) for n in names]


def main(argv=None) -> None:
    argv = list(sys.argv if argv is None else argv)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names, ros_args = argv[1:split], argv[split:]
    classes = node_classes(names)
    factories = [lambda context, stop, cls=cls: cls(context=context, stop=stop)
                 for cls in classes]
    sys.exit(run_nodes(factories, [argv[0], *ros_args]))


if __name__ == "__main__":
    main()
