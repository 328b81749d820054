"""Notes a plain rule returns for its node to log: a kind and a text.

A node logs each kind from a line of its own, at the kind's level and throttle (rclpy keys
both by the line that logs). Plain Python, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Note:
    """A note: its kind (which rule said it and why) and the text to log."""

    kind: str
    text: str
