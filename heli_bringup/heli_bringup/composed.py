"""Several heli nodes in one process, on one executor (rclpy's composition).

    composed sim estimator controller record --ros-args --params-file config/part4_observer.yaml
    composed --staged --wait-for estimator,controller record sim --ros-args ...

Each node is the same class its own executable runs and reads its own section of the
params files (`-p node:name:=value` sets one node's parameter). One process saves the
cross-process hop of every message: `make bench` measures what it buys.

The nodes are made in the order named. With a recorder among them, the node named last
(the plant) is made once the recorder has matched every publisher its process sees on
the topics it records, and `--wait-for`'s nodes are in the graph: the bag then holds
what they send from the plant's first sample on. `--staged`: the first SIGINT closes
the plant only, the next one the rest (heli_common.runtime.run_nodes).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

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
RECORDER = "record"

#: Nodes that subscribe to /heli/measurement (the simulator waits for them in lockstep).
MEASUREMENT_READERS = {"controller", "estimator", "record", "teleop", "open_loop"}
#: s the plant waits for the recorder to match the graph; then it starts all the same.
MATCH_TIMEOUT = 30.0
POLL = 0.02


def node_class(name: str):
    module, cls = NODES[name]
    return getattr(importlib.import_module(module), cls)


def recorder_short(recorder, nodes: set[str]) -> list[str]:
    """What the recorder still lacks before the plant may start: the nodes not yet in
    its graph, then the recorded topics with publishers it has not matched."""
    from heli_record.recording import unmatched

    return (sorted(nodes - set(recorder.get_node_names()))
            + unmatched(recorder.matched(), recorder.count_publishers))


def wait_for_recorder(recorder, nodes: set[str], stop, timeout: float = MATCH_TIMEOUT) -> None:
    """Until recorder_short is empty, a stop is asked, or timeout s (then a warning)."""
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        short = recorder_short(recorder, nodes)
        if not short:
            return
        if time.monotonic() > deadline:
            print(f"composed: warning: the recorder still lacks {short} after {timeout:g} s; "
                  "the bag may miss their first messages", file=sys.stderr, flush=True)
            return
        time.sleep(POLL)


def factories(names: list[str], wait_for: set[str]) -> list:
    """One factory a node; the last waits for a recorder made before it."""
    recorder = []  # the recorder, once made

    def factory(name, last):
        cls = node_class(name)

        def make(context, stop):
            if last and recorder:
                wait_for_recorder(recorder[0], wait_for, stop)
            node = cls(context=context, stop=stop)
            if name == RECORDER:
                recorder.append(node)
            return node
        return make

    return [factory(n, i == len(names) - 1) for i, n in enumerate(names)]


def main(argv=None) -> None:
    argv = list(sys.argv if argv is None else argv)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="composed", description=__doc__.split("\n")[0])
    parser.add_argument("--staged", action="store_true",
                        help="the first SIGINT closes the last node only, the next the rest")
    parser.add_argument("--wait-for", default="", metavar="NODES",
                        help="comma-separated nodes the recorder waits for before the last "
                             "node is made")
    parser.add_argument("nodes", nargs="+", choices=sorted(NODES), metavar="NODE")
    args = parser.parse_args(argv[1:split])
    wait_for = {n for n in args.wait_for.split(",") if n}
    sys.exit(run_nodes(factories(args.nodes, wait_for), [argv[0], *argv[split:]],
                       staged=args.staged))


if __name__ == "__main__":
    main()
