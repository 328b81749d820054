"""The `heli` verbs of heli_offline (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

sim = Verb("heli_offline.sim",
           "a lockstep scenario offline, in one Python loop: the node graph's bag, faster")
sweep = Verb("heli_offline.sweep",
             "fly many designs of a scenario offline: metrics table, CSV/Parquet, figures")
analyze = Verb("heli_offline.analyze", "figures and step metrics of a bag")
report = Verb("heli_offline.report", "one self-contained HTML page of a run; a rig's run "
              "set against its model")
