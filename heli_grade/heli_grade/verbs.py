"""The `heli` verbs of heli_grade (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

check = Verb("heli_grade.check", "judge a design or a recorded run against a lab part's spec")
