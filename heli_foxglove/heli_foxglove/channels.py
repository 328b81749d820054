"""What the bridge offers a Foxglove client: channels, the QoS of each, decimation."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from heli_common import topics

#: The graph's topics, offered from the start (a client may subscribe before the
#: publishers are up). Other /heli/* topics and /joy are offered once they appear.
KNOWN_TOPICS = {
    topics.MEASUREMENT: "heli_msgs/msg/Measurement",
    topics.STATE_TRUE: "heli_msgs/msg/State",
    topics.STATE_ESTIMATE: "heli_msgs/msg/State",
    topics.REFERENCE: "heli_msgs/msg/Reference",
    topics.VOLTAGES: "heli_msgs/msg/Voltages",
    topics.CONTROLLER_STATUS: "heli_msgs/msg/ControllerStatus",
    topics.ESTIMATOR_STATUS: "heli_msgs/msg/EstimatorStatus",
}
#: Topics whose publishers keep the last message for late readers (the gains in force).
LATCHED = frozenset({topics.CONTROLLER_STATUS, topics.ESTIMATOR_STATUS})
DEFAULT_PREFIX = "/heli/"
DEFAULT_EXTRA = (topics.JOY,)
#: The loop topics whose forwarding rate a parameter `decimation.<name>` sets.
DECIMATED = {
    "measurement": topics.MEASUREMENT,
    "state_true": topics.STATE_TRUE,
    "state_estimate": topics.STATE_ESTIMATE,
    "reference": topics.REFERENCE,
    "voltages": topics.VOLTAGES,
}
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"


def offered(topic: str) -> bool:
    """Whether the bridge offers a topic it found in the graph."""
    return topic in KNOWN_TOPICS or topic.startswith(DEFAULT_PREFIX) or topic in DEFAULT_EXTRA


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Name' (imported when a client first wants it)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def schema_text(typestore, msgtype: str) -> str:
    """Return msgtype's ros2msg schema, the used types after '=' lines, as MCAP carries it."""
    text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    return text


@dataclass
class Decimator:
    """Forward message k of a topic (counted from 0 as taken) when k % every == 0."""

    every: int = 1
    count: int = 0

    def passes(self) -> bool:
        k = self.count
        self.count += 1
        return k % self.every == 0
