"""The `heli` verbs of heli_analysis (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

design = Verb("heli_analysis.design", "print the rig's constants and the designed gains")
estimate_noise = Verb("heli_analysis.estimate_noise",
                      "measurement-noise variances from a still segment of a bag")
export = Verb("heli_analysis.export",
              "a bag as tables for MATLAB, Octave and notebooks (csv, mat, parquet)")
identify = Verb("heli_analysis.identify",
                "the rig's constants (V_s0, K1, K2, K3) fitted to a recorded run")
