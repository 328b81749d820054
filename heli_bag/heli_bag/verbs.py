"""The `heli` verbs of heli_bag (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

bag = Verb("heli_bag.command", "repair a bag a killed recorder left (heli bag repair RUN)")
