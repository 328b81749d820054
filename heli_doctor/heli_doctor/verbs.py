"""The `heli` verbs of heli_doctor (entry points of the group heli.verbs, setup.py)."""

from heli_common.verbs import Verb

doctor = Verb("heli_doctor.doctor",
              "check this machine for a lab run (discovery, shared memory, CPUs, real "
              "time, a calibration loop, the rig's SDK and --board, joystick, display)")
