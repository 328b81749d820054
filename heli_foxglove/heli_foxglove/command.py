"""`heli foxglove`: the Foxglove bridge with convenient flags, in this process.

Run as its executable runs it; viewers only unless --allow-tuning. Then, in the Foxglove
app: Open connection, Foxglove WebSocket, ws://localhost:8765, and the layout `heli foxglove
--layout` prints the path of. Ctrl-C stops it. Extra ROS arguments go after --ros-args.
"""

from __future__ import annotations

import sys

from heli_common.command_line import RosArgs, ros_args
from heli_common.entry import run as run_node
from heli_foxglove.channels import DECIMATED

LAYOUT = "heli_lab.json"


def add_arguments(parser) -> None:
    parser.add_argument("--port", type=int, default=8765,
                        help="TCP port (default 8765; 0: any free port, logged)")
    parser.add_argument("--address", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only; "
                             "another lets anyone on that network watch the rig, and needs "
                             "--tls-cert and --tls-key or --insecure)")
    parser.add_argument("--allow-tuning", action="store_true",
                        help="let clients retune the controller and estimator (default: "
                             "viewers only, no parameters capability)")
    parser.add_argument("--insecure", action="store_true",
                        help="serve an address other than localhost without TLS")
    parser.add_argument("--tls-cert", metavar="PEM", default="",
                        help="serve wss:// with this certificate (and --tls-key)")
    parser.add_argument("--tls-key", metavar="PEM", default="",
                        help="the PKCS#8 private key of --tls-cert")
    parser.add_argument("--decimate", action="append", default=[], metavar="TOPIC=N",
                        help="forward one in N messages of a loop topic "
                             f"({', '.join(DECIMATED)}); repeat per topic")
    parser.add_argument("--use-sim-time", dest="use_sim_time",
                        action="store_true",
                        help="stamp with sim time from /clock (lockstep runs)")
    parser.add_argument("--layout", action="store_true",
                        help="print the path of the Foxglove layout file and exit")
    parser.add_argument("--ros-args", dest="ros_args", action=RosArgs,
                        help="ROS arguments for the node up to a lone -- (any number of "
                             "sections), as `ros2 run` takes them, e.g. -p take_period:=0.01")


def layout_path() -> str:
    from ament_index_python.packages import get_package_share_directory

    return f"{get_package_share_directory('heli_foxglove')}/layouts/{LAYOUT}"


def decimation(items: list[str]) -> dict[str, int]:
    """{'decimation.<topic>': N} from TOPIC=N items."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().removeprefix("/heli/")
        if not sep or name not in DECIMATED or not text.strip().isdigit() or int(text) < 1:
            raise SystemExit(f"heli foxglove: --decimate {item!r} must be TOPIC=N with TOPIC "
                             f"one of {', '.join(DECIMATED)} and N >= 1")
        out[f"decimation.{name}"] = int(text)
    return out


def argv(args) -> list[str]:
    params: dict = {"port": args.port, "address": args.address}
    params["read_only"] = not args.allow_tuning
    if args.insecure:
        params["insecure"] = True
    if args.tls_cert or args.tls_key:
        params["tls_cert"], params["tls_key"] = args.tls_cert, args.tls_key
    if args.use_sim_time:
        params["use_sim_time"] = True
    params.update(decimation(args.decimate))
    return ["foxglove", *ros_args(params=params, extra=args.ros_args)]


def run(args) -> int:
    if args.layout:
        print(layout_path())
        return 0
    sys.argv = argv(args)
    run_node("heli_foxglove.bridge:main")  # exits with the node's status
    return 0
