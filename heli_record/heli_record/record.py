"""`heli record [-o DIR] [--storage mcap|sqlite3] [--overwrite] [--use-sim-time] [TOPIC...]`:
the recorder node (`heli run heli_record record`) with convenient flags, run in this
process as its executable runs it.

Without topics it records the heli topics, any /heli/*, /joy and /parameter_events.
Ctrl-C closes the bag. Extra ROS arguments go in `--ros-args ... --` sections, as
`ros2 run` takes them.
"""

from __future__ import annotations

import sys

from heli_common.command_line import RosArgs, ros_args
from heli_common.entry import run as run_node


def add_arguments(parser) -> None:
    parser.add_argument("topics", nargs="*", help="topics to record (default: the heli set)")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="bag directory to create (default rosbag2_<date>-<time>)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    parser.add_argument("--use-sim-time", dest="use_sim_time", action="store_true",
                        help="stamp with sim time from /clock (lockstep runs), as ros2 bag "
                             "record's --use-sim-time")
    parser.add_argument("--ros-args", dest="ros_args", action=RosArgs,
                        help="ROS arguments for the node up to a lone -- (any number of "
                             "sections), as `ros2 run` takes them, e.g. -p "
                             "checkpoint_period:=0.5")


def argv(args) -> list[str]:
    params: dict = {"storage": args.storage}
    if args.output:
        params["output"] = args.output
    if args.overwrite:
        params["overwrite"] = True
    if args.use_sim_time:
        params["use_sim_time"] = True
    if args.topics:
        params["topics"] = list(args.topics)
    return ["record", *ros_args(params=params, extra=args.ros_args)]


def run(args) -> int:
    sys.argv = argv(args)
    run_node("heli_record.recorder:main")  # exits with the node's status
    return 0
