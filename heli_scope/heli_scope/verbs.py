"""The `heli` verbs of heli_scope (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

scope = Verb("heli_scope.scope", "live plots and tuning panel")
