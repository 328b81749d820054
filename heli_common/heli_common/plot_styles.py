"""How each signal is drawn by the scope and the Foxglove layout (no ROS, no Qt)."""

from __future__ import annotations

from typing import NamedTuple

from heli_common import topics


class Pen(NamedTuple):
    label: str
    color: str
    dashed: bool = False


#: Each loop source (the scope's name for it) with the topic it comes from.
SOURCE_TOPICS = {
    "measurement": topics.MEASUREMENT,
    "state_true": topics.STATE_TRUE,
    "state_estimate": topics.STATE_ESTIMATE,
    "reference": topics.REFERENCE,
}
#: How a source is named in a legend, and its pen; drawing order: the noisy
#: measurement under the truth, the estimate, the reference.
SOURCE_STYLE = {
    "measurement": Pen("measured", "#7fb3de"),
    "state_true": Pen("truth", "#2ca02c"),
    "state_estimate": Pen("estimate", "#ff7f0e"),
    "reference": Pen("reference", "#d62728", True),
}
#: The motor voltages: applied (in the measurement) and commanded (from /heli/voltages).
VOLTAGE_STYLE = {
    "v_f": Pen("v_f applied", "#1f77b4"),
    "v_b": Pen("v_b applied", "#9467bd"),
    "v_f_cmd": Pen("v_f commanded", "#1f77b4", True),
    "v_b_cmd": Pen("v_b commanded", "#9467bd", True),
}
#: The colour of the rig's voltage limits, +-v_max.
LIMIT_COLOR = "#b00020"
VOLTAGES_TITLE = "motor voltages (applied, after saturation; dashed: commanded)"

#: Each quantity's plot title and unit.
TITLES = {
    "pitch": "pitch", "pitch_rate": "pitch rate", "elevation": "elevation",
    "elevation_rate": "elevation rate", "travel": "travel", "travel_rate": "travel rate",
}
UNITS = {
    "pitch": "rad", "pitch_rate": "rad/s", "elevation": "rad", "elevation_rate": "rad/s",
    "travel": "rad", "travel_rate": "rad/s", "v_f": "V", "v_b": "V", "v_f_cmd": "V",
    "v_b_cmd": "V",
}
