"""The goals `make bench` is held to, and how far each figure of a run is from its goal.

A goal is a figure of one section, a comparison and a target; a loop goal relative to
the ring reads the figure's difference from the bare rclpy ring of the same run
(`..._minus_ring_...`), so it says what our graph spends over the middleware on this
machine at this moment, not how fast the machine is. `judge(sections)` gives one
Verdict per goal: met, missed by how much, or not measured (and why) in this run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LOOP = "heli_bench.loop"
#: Lockstep Part IV across processes, samples/s, in the run the realtime issue was
#: filed from (2-core Xeon VM): its goal is three times that.
LOCKSTEP_FILED = 376.0


#: What bounds a loop figure (Goal.bound).
_ACROSS = (
    "each sample still makes five cross-process deliveries where the ring makes three "
    "(the controller's watch of the measurement, the estimate to the recorder), and a "
    "wake-up queues behind any runnable process on 2 cores")
_RT = (
    "with --rt the recorder runs apart, so a sample makes eight deliveries where the ring"
    " makes three; each costs the publisher a shared-memory push and a wake-up")
_KHZ = (
    "at 1 kHz a sample has 1 ms for three wake-ups across processes on 2 cores; the ring "
    "itself loses the most here")
_COMPOSED = (
    "in one process the executor runs every node's callbacks in turn on one thread, the "
    "recorder's takes and checkpoints among them")


@dataclass(frozen=True)
class Goal:
    """`section`'s `figure` `op` ('>=' or '<=') `target`, in `unit`; `bound`: what
    holds the figure back, as docs/performance.md measured it, said when it is missed."""

    section: str
    figure: str
    op: str
    target: float
    unit: str
    what: str
    bound: str = ""

    def __post_init__(self):
        if self.op not in (">=", "<="):
            raise ValueError(f"op={self.op!r} must be '>=' or '<='")


@dataclass(frozen=True)
class Verdict:
    goal: Goal
    value: float | None
    why_not: str = ""

    @property
    def met(self) -> bool | None:
        """True or False; None when the figure was not measured."""
        if self.value is None:
            return None
        if self.goal.op == ">=":
            return self.value >= self.goal.target
        return self.value <= self.goal.target

    @property
    def short_by(self) -> float | None:
        """How far the figure is on the wrong side of the target (0 when met)."""
        if self.value is None:
            return None
        gap = self.goal.target - self.value if self.goal.op == ">=" \
            else self.value - self.goal.target
        return max(gap, 0.0)

    def __str__(self) -> str:
        g = self.goal
        wanted = f"{g.op} {g.target:g} {g.unit}"
        if self.value is None:
            return f"{g.what}: not measured ({self.why_not}); goal {wanted}"
        by = "points" if g.unit == "%" else g.unit  # a difference of percentages
        state = "met" if self.met else f"MISSED by {self.short_by:.3g} {by}" \
            + (f" ({g.bound})" if g.bound else "")
        return f"{g.what}: {self.value:.4g} {g.unit}, goal {wanted}: {state}"

    def as_dict(self) -> dict:
        g = self.goal
        return {"what": g.what, "section": g.section, "figure": g.figure, "goal": g.op,
                "target": g.target, "unit": g.unit, "value": self.value, "met": self.met,
                "short_by": self.short_by, **({"why_not": self.why_not} if self.why_not else {}),
                **({"bound": g.bound} if g.bound and self.met is False else {})}


GOALS = (
    Goal(LOOP, "realtime_500hz_deadline_minus_ring_points", ">=", -0.5, "points",
         "500 Hz across processes with the recorder: deadlines within 0.5 point of the ring",
         _ACROSS),
    Goal(LOOP, "realtime_500hz_p99_minus_ring_ms", "<=", 0.5, "ms",
         "500 Hz across processes with the recorder: p99 within 0.5 ms of the ring's",
         _ACROSS),
    Goal(LOOP, "realtime_500hz_rt_deadline_minus_ring_points", ">=", -0.5, "points",
         "500 Hz with --rt: deadlines within 0.5 point of the ring with --rt", _RT),
    Goal(LOOP, "realtime_500hz_rt_p99_minus_ring_ms", "<=", 0.5, "ms",
         "500 Hz with --rt: p99 within 0.5 ms of the ring's with --rt", _RT),
    Goal(LOOP, "realtime_1000hz_deadline_minus_ring_points", ">=", -2.0, "points",
         "1 kHz across processes: deadlines within 2 points of the ring's", _KHZ),
    Goal(LOOP, "composed_1000hz_deadline_minus_ring_points", ">=", -1.0, "points",
         "1 kHz composed: deadlines within 1 point of the ring's", _COMPOSED),
    Goal(LOOP, "realtime_1000hz_deadline_met_pct", ">=", 99.0, "%",
         "1 kHz across processes: deadlines met"),
    Goal(LOOP, "realtime_500hz_with_scope_deadline_minus_plain_points", ">=", -1.0, "points",
         "500 Hz with heli scope in an X window: deadlines beside those without"),
    Goal(LOOP, "realtime_500hz_with_scope_scope_fps", ">=", 15.0, "frames/s",
         "heli scope in an X window beside the 500 Hz loop, within its CPU budget"),
    Goal(LOOP, "realtime_500hz_rt_beside_2_hogs_deadline_met_pct", ">=", 99.0, "%",
         "500 Hz with --rt beside two CPU hogs: deadlines met"),
    Goal(LOOP, "composed_1000hz_deadline_met_pct", ">=", 99.9, "%",
         "1 kHz composed: deadlines met"),
    Goal(LOOP, "lockstep_part4_samples_per_s", ">=", 3 * LOCKSTEP_FILED, "samples/s",
         f"lockstep Part IV, 4 processes (3x the {LOCKSTEP_FILED:g} of the issue's run)"),
    Goal("heli_bench.control", "controller_callback_p99_us", "<=", 100.0, "us",
         "controller callback p99, worst mode"),
    Goal("heli_bench.control", "controller_recompute_max_ms", "<=", 20.0, "ms",
         "controller gain recompute after a change, worst"),
    Goal("heli_bench.estimator", "observer_update_p99_us", "<=", 100.0, "us",
         "observer update p99"),
    Goal("heli_bench.offline", "offline_part4_realtime_factor", ">=", 50.0, "x real time",
         "heli sim part4_observer"),
    Goal("heli_bench.offline", "sweep_wall_s", "<=", 60.0, "s",
         "heli sweep, 1,001 designs"),
    Goal("heli_bench.offline", "check_one_wall_s", "<=", 2.0, "s",
         "heli check part3_lqr_integral, one design"),
    Goal("heli_bench.offline", "check_class_wall_s", "<=", 60.0, "s",
         "heli check --designs, 30 designs x 8 rigs"),
)


def _one_line(text: str) -> str:
    """A section's error as one line: its first and, for a traceback, its last."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else text
    return f"{lines[0][:100]} ... {lines[-1]}"


def judge(sections: dict[str, dict], goals=GOALS) -> list[Verdict]:
    """A Verdict per goal from `make bench`'s sections ({section: {figure: value}})."""
    out = []
    for goal in goals:
        figures = sections.get(goal.section)
        if figures is None:
            out.append(Verdict(goal, None, f"section {goal.section} not run"))
            continue
        value = figures.get(goal.figure)
        if not isinstance(value, (int, float)) or isinstance(value, bool) \
                or not math.isfinite(value):
            why = _one_line(str(figures.get("error") or f"no figure {goal.figure}"))
            out.append(Verdict(goal, None, why))
            continue
        out.append(Verdict(goal, float(value)))
    return out
