"""The `heli` verbs of heli_foxglove (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

foxglove = Verb("heli_foxglove.command",
                "Foxglove WebSocket bridge: watch and tune from the Foxglove app")
