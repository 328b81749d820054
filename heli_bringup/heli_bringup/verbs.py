"""The `heli` verbs of heli_bringup (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

run = Verb("heli_bringup.run", "run a package's executable (as `ros2 run`)", passthrough=True)
up = Verb("heli_bringup.up",
          "start a scenario's nodes (lockstep or realtime), optionally recording")
param = Verb("heli_bringup.param", "get, set or list a running node's parameters")
demo = Verb("heli_bringup.demo", "the lab's headline experiments, recorded and analyzed")
rig = Verb("heli_bringup.rig_check",
           "pre-flight of a rig file: `heli rig check` walks you through the encoders' "
           "directions by hand and writes their signs")
