"""The graph's topic names, in one place and without ROS imports, so that bag readers
and other ROS-free code name the topics the nodes use."""

MEASUREMENT = "/heli/measurement"
STATE_TRUE = "/heli/state_true"
STATE_ESTIMATE = "/heli/state_estimate"
REFERENCE = "/heli/reference"
VOLTAGES = "/heli/voltages"
CONTROLLER_STATUS = "/heli/controller/status"
ESTIMATOR_STATUS = "/heli/estimator/status"
LOOP_DELAY = "/heli/loop_delay"
JOY = "/joy"
CLOCK = "/clock"
PARAMETER_EVENTS = "/parameter_events"
