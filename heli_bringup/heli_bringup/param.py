"""`heli param get|set|list|describe|dump <node> [name] [value] [name value ...]`: a running
node's parameters through the standard rcl_interfaces services (/<node>/get_parameters,
set_parameters, set_parameters_atomically, list_parameters, describe_parameters) with
rclpy's AsyncParameterClient, so it works on any ROS 2 node, as `ros2 param`. It waits
up to WAIT_FOR_NODE s for those services to appear (a node just started), then says
which node it did not find.

`set` with several name-value pairs sends them in one set_parameters_atomically call:
all are taken or none (what switching the controller between lqr and lqr_integral
needs: `heli param set controller mode lqr_integral Q "[20, 25, 90, 30, 40]"`).

Values are YAML as in `ros2 param set`: `true`, `2.5`, `7`, `"[90, 25, 90]"`, `abc`;
a number or array of integers given for a parameter declared as double (array) is
sent as double(s), so `heli param set controller q "[90, 25, 90]"` works. A refused
set prints the node's reason and exits 1. `dump` prints every parameter as a params
file (`ros2 param dump`'s YAML), ready for --params-file or a scenario; `--json` prints
one JSON object instead of the text. The client node takes `--ros-args ... --` sections
(e.g. `--log-level`, an enclave), as a ROS tool's node does.
"""

from __future__ import annotations

import sys
from typing import Any

import yaml

from heli_common.command_line import RosArgs
from heli_common.jsonout import dumps
from heli_common.parameter_values import (
    TYPE_NAMES,
    ParamError,
    from_parameter_value,
    parse_value,
    to_parameter_value,
)

#: Seconds to wait for the node's parameter services to appear: a node just started
#: needs its start-up and discovery first (seconds on a slow, busy machine).
WAIT_FOR_NODE = 10.0
#: Seconds to wait for an answer once the services are there.
ANSWER_TIMEOUT = 5.0


class ParamClient:
    """rclpy's AsyncParameterClient to one node, from a node in a Context of its own."""

    def __init__(self, node_name: str, ros_args: list[str] | None = None):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        from rclpy.signals import SignalHandlerOptions

        self.target = node_name if node_name.startswith("/") else "/" + node_name
        self.context = Context()
        rclpy.init(args=["heli", "--ros-args", *(ros_args or [])], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("_heli_param", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.client = AsyncParameterClient(self.node, self.target)

    def wait_for_node(self, timeout: float = WAIT_FOR_NODE) -> None:
        """Until the node's parameter services are all there; ParamError naming the node
        if they are not within timeout s."""
        if not self.client.wait_for_services(timeout_sec=timeout):
            raise ParamError(f"no node {self.target} found within {timeout:g} s: its "
                             f"parameter services ({self.target}/get_parameters, ...) did not "
                             "appear (is it running, on this ROS_DOMAIN_ID?)")

    def _answer(self, what: str, future):
        self.executor.spin_until_future_complete(future, timeout_sec=ANSWER_TIMEOUT)
        if not future.done():
            future.cancel()
            raise ParamError(f"{self.target}/{what} did not answer within {ANSWER_TIMEOUT:g} s")
        return future.result()

    def list(self) -> list[str]:
        return sorted(self._answer("list_parameters",
                                   self.client.list_parameters()).result.names)

    def describe(self, names: list[str]):
        return self._answer("describe_parameters",
                            self.client.describe_parameters(names)).descriptors

    def get(self, name: str):
        return self.get_many([name])[0]

    def get_many(self, names: list[str]) -> list:
        """The ParameterValue of each name; ParamError naming the first the node lacks."""
        from rcl_interfaces.msg import ParameterType

        values = self._answer("get_parameters", self.client.get_parameters(names)).values
        if len(values) != len(names):  # a node answers nothing when one is not declared
            raise ParamError(f"{self.target} has no parameter "
                             + (repr(names[0]) if len(names) == 1 else f"among {names}"))
        for name, value in zip(names, values):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                raise ParamError(f"{self.target} has no parameter {name!r}")
        return list(values)

    def _parameters(self, pairs: list[tuple[str, Any]]):
        """rcl_interfaces/Parameter messages, each value typed as the node declared it."""
        from rcl_interfaces.msg import Parameter

        names = [name for name, _ in pairs]
        try:
            declared = [d.type or None for d in self.describe(names)]
        except ParamError:
            declared = []
        if len(declared) != len(names):
            declared = [None] * len(names)
        return [Parameter(name=name, value=to_parameter_value(value, kind))
                for (name, value), kind in zip(pairs, declared)]

    def set(self, name: str, value: Any):
        return self._answer("set_parameters", self.client.set_parameters(
            self._parameters([(name, value)]))).results[0]

    def set_atomically(self, pairs: list[tuple[str, Any]]):
        """One SetParametersResult for all pairs: every one taken, or none."""
        return self._answer("set_parameters_atomically",
                            self.client.set_parameters_atomically(
                                self._parameters(pairs))).result

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def add_arguments(parser) -> None:
    parser.add_argument("action", choices=("get", "set", "list", "describe", "dump"))
    parser.add_argument("node", help="node name, e.g. controller or /controller")
    parser.add_argument("name", nargs="?", help="parameter name (get, set, describe)")
    parser.add_argument("value", nargs="?", help="new value, YAML (set), e.g. \"[90, 25, 90]\"")
    parser.add_argument("more", nargs="*", default=[], metavar="name value",
                        help="set: more name-value pairs, all set in one atomic call "
                             "(every one taken or none)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--ros-args", dest="ros_args", action=RosArgs,
                        help="ROS arguments for this command's own client node, up to a "
                        "lone --, e.g. --log-level debug")


def _show(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def run(args) -> int:
    if args.action in ("get", "set", "describe") and not args.name:
        print(f"heli param {args.action}: name the parameter", file=sys.stderr)
        return 2
    if args.action == "set" and args.value is None:
        print("heli param set: give the new value", file=sys.stderr)
        return 2
    extra = ([args.value] if args.value is not None else []) + list(args.more)
    if args.action in ("list", "dump") and args.name is not None:
        extra.insert(0, args.name)
    if extra and args.action != "set":
        print(f"heli param {args.action}: unexpected arguments {extra}", file=sys.stderr)
        return 2
    if len(args.more) % 2:
        print(f"heli param set: {args.more[-1]!r} has no value (give name-value pairs)",
              file=sys.stderr)
        return 2
    pairs = [(args.name, args.value)] + list(zip(args.more[::2], args.more[1::2]))
    names = [name for name, _ in pairs]
    if len(set(names)) != len(names):
        print(f"heli param set: a parameter named twice in {names}", file=sys.stderr)
        return 2
    client = ParamClient(args.node, args.ros_args)
    try:
        client.wait_for_node()
        out = _act(client, args, pairs)
    except ParamError as err:
        print(f"heli param: {err}", file=sys.stderr)
        return 1
    finally:
        client.close()
    if isinstance(out, str):  # a refusal, the node's reason
        print(out, file=sys.stderr)
        return 1
    out = {"node": client.target, **out}
    print(dumps(out) if args.json else _text(args.action, out))
    return 0


def _act(client: ParamClient, args, pairs) -> dict | str:
    """What the action found, as --json prints it; a refused set's message."""
    if args.action == "list":
        return {"names": client.list()}
    if args.action == "get":
        pv = client.get(args.name)
        return {"name": args.name, "type": TYPE_NAMES.get(pv.type, pv.type),
                "value": from_parameter_value(pv)}
    if args.action == "describe":
        d = client.describe([args.name])[0]
        return {"name": args.name, "type": TYPE_NAMES.get(d.type, d.type),
                "read_only": bool(d.read_only), "description": d.description,
                "ranges": [[r.from_value, r.to_value]
                           for r in list(d.floating_point_range) or list(d.integer_range)],
                "constraints": d.additional_constraints}
    if args.action == "dump":
        names = client.list()
        return {"parameters": {n: from_parameter_value(v)
                               for n, v in zip(names, client.get_many(names))}}
    values = [(name, parse_value(text)) for name, text in pairs]
    result = client.set(*values[0]) if len(values) == 1 else client.set_atomically(values)
    if not result.successful:
        return (f"heli param: setting {client.target} {' '.join(n for n, _ in pairs)} "
                f"refused: {result.reason or '(no reason given)'}")
    return {"set": dict(values)}


def _text(action: str, out: dict) -> str:
    """out as the lines ros2 param prints."""
    if action == "list":
        return "\n".join(out["names"])
    if action == "get":
        return f"{out['type']}: {_show(out['value'])}"
    if action == "describe":
        lines = [f"{out['name']} ({out['type']}){', read only' if out['read_only'] else ''}: "
                 f"{out['description']}"]
        lines += [f"  range [{a}, {b}]" for a, b in out["ranges"]]
        if out["constraints"]:
            lines.append(f"  constraints: {out['constraints']}")
        return "\n".join(lines)
    if action == "dump":
        return yaml.safe_dump({out["node"]: {"ros__parameters": out["parameters"]}},
                              sort_keys=True).rstrip()
    return "\n".join(f"set {out['node']} {name} = {_show(value)}"
                     for name, value in out["set"].items())
