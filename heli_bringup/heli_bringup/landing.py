"""Landing the rig as a lab does at the end of a run: the references ramp the elevation
down to the lower stop (head level, no travel), then the motors go to 0 V. Plain
Python, no ROS: `heli up` on the rig publishes what `reference()` says until `landed()`
(fly_down, through its heli_bringup.probe.Probe).

The stop is where the run took off: sample 0's elevation, the rig at rest on its lower
stop (the encoders are zeroed there).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

#: rad/s: the elevation rate of the descent (from level, -0.54 rad, in 3.6 s).
LAND_RATE = 0.15
#: rad above the stop that counts as landed.
LANDED_MARGIN = 0.03
#: s the descent may take beyond what the ramp needs, before the motors are cut anyway.
LAND_SLACK = 5.0
#: s between two landing references.
PERIOD = 0.02


@dataclass(frozen=True)
class LandingReference:
    pitch: float
    elevation_rate: float
    travel_rate: float
    elevation: float


class Landing:
    """The descent from elevation e_start (rad) at time t_start (s) to the stop (rad):
    e_c(t) = max(stop, e_start - LAND_RATE (t - t_start)), e_dot_c = -LAND_RATE until
    e_c reaches the stop, p_c = 0, lambda_dot_c = 0. Each mode reads the fields it needs
    (the LQR modes the rate, the monovariable ones the elevation)."""

    def __init__(self, e_start: float, stop: float, t_start: float,
                 rate: float = LAND_RATE):
        if not rate > 0:
            raise ValueError(f"landing rate={rate!r} must be > 0 rad/s")
        self.e_start = float(e_start)
        self.stop = float(stop)
        self.t_start = float(t_start)
        self.rate = float(rate)
        #: s the ramp takes from e_start to the stop.
        self.ramp_s = max(0.0, self.e_start - self.stop) / self.rate

    def reference(self, t: float) -> LandingReference:
        elapsed = max(0.0, t - self.t_start)
        descending = elapsed < self.ramp_s
        e_c = max(self.stop, self.e_start - self.rate * elapsed)
        return LandingReference(0.0, -self.rate if descending else 0.0, 0.0, e_c)

    def landed(self, elevation: float) -> bool:
        """Whether the measured elevation (rad) is on the stop."""
        return elevation <= self.stop + LANDED_MARGIN

    def overdue(self, t: float) -> bool:
        """Whether the descent took LAND_SLACK s longer than the ramp: cut the motors."""
        return t - self.t_start > self.ramp_s + LAND_SLACK


def fly_down(landing: Landing, probe, plant_ended: Callable[[], bool],
             cut: Callable[[], bool]) -> str:
    """Publish the landing's references through probe (its newest elevation, its
    publish_reference and spin) until the rig is on the stop and the ramp is over; what
    ended it. cut(): a second signal came; plant_ended(): the bridge is gone."""
    while True:
        now = time.monotonic()
        if cut():
            return "landing cut short by a second signal: motors cut"
        if plant_ended():
            return "the bridge ended during the landing"
        if landing.landed(probe.elevation) and now - landing.t_start >= landing.ramp_s:
            return (f"landed after {now - landing.t_start:.1f} s at elevation "
                    f"{probe.elevation:.3f} rad: motors to 0 V")
        if landing.overdue(now):
            return (f"not on the stop {now - landing.t_start:.1f} s into the landing "
                    f"(elevation {probe.elevation:.3f} rad): motors cut")
        probe.publish_reference(landing.reference(now))
        probe.spin(PERIOD)
