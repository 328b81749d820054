"""What a plain rule has to tell: a note, its kind and its text, for the node to log.

The rules (run following, the safe law, the reference intake, the plant's commands)
return notes instead of logging; a node logs each kind from a line of its own, at the
kind's level and throttle (rclpy keys both by the line that logs). Plain Python, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Note:
    """kind: which rule said it and why (a string constant of the rule's module, which
    says how often it comes); text: what to log."""

    kind: str
    text: str
