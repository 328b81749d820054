"""The `heli` verbs of heli_record (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

record = Verb("heli_record.record", "record the heli topics to a bag (as `ros2 bag record`)")
