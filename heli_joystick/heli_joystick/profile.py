"""Scripted reference profiles: parsing the `profile` parameter and sampling it in time.

A profile is a list of segments, one string each (docs/conventions.md):

    "<field> <kind> <t_start> <t_end> <args...>"

`field` is a heli_msgs/Reference field (pitch, elevation_rate, travel_rate, elevation);
times are in s of the node's clock (sim time from 0 in lockstep). Segments are added
up per field; a field is 0 where no segment applies. A segment applies on
[t_start, t_end); t_end may be `inf`. Kinds:

    step   VALUE                          VALUE on the interval
    ramp   V_START V_END                  linear from V_START at t_start to V_END at t_end
    sine   AMPLITUDE FREQ_HZ [PHASE_DEG]  A sin(2 pi f (t - t_start) + phase)
    hold   VALUE                          the same as step (a level held, e.g. to t_end = inf)
    square AMPLITUDE FREQ_HZ [PHASE_DEG]  +A for the first half of each period, then -A

Times are kept in integer nanoseconds, so a step edge at 7.0 s is exactly at the
sample stamped 7.0 s. Plain Python, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")

#: Each kind's argument names; an optional argument is in brackets.
KINDS: dict[str, tuple[str, ...]] = {
    "step": ("VALUE",),
    "ramp": ("V_START", "V_END"),
    "sine": ("AMPLITUDE", "FREQ_HZ", "[PHASE_DEG]"),
    "hold": ("VALUE",),
    "square": ("AMPLITUDE", "FREQ_HZ", "[PHASE_DEG]"),
}

NS = 1_000_000_000
FOREVER = None  # end_ns of a segment whose t_end is inf

EXAMPLE = "elevation_rate step 7.0 9.0 0.5"
#: The reference node's defaults: samples per s of its clock, and how far ahead (s).
RATE_HZ = 100.0
LEAD = 1.0


class ProfileError(ValueError):
    """A segment that cannot be used; the message names its index, its text and the bad field."""


def usage(kind: str) -> str:
    return f"<field> {kind} <t_start> <t_end> " + " ".join(KINDS[kind])


@dataclass(frozen=True)
class Segment:
    index: int
    text: str
    field: str
    kind: str
    start_ns: int
    end_ns: int | None
    args: tuple[float, ...]

    def applies(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns and (self.end_ns is None or t_ns < self.end_ns)

    def value(self, t_ns: int) -> float:
        """This segment's contribution at t (0 outside [t_start, t_end))."""
        if not self.applies(t_ns):
            return 0.0
        a = self.args
        if self.kind in ("step", "hold"):
            return a[0]
        since = (t_ns - self.start_ns) / NS
        if self.kind == "ramp":
            length = (self.end_ns - self.start_ns) / NS
            return a[0] + (a[1] - a[0]) * since / length
        phase_deg = a[2] if len(a) > 2 else 0.0
        if self.kind == "sine":
            return a[0] * math.sin(2 * math.pi * a[1] * since + math.radians(phase_deg))
        # square: the sign of the sine of the same argument, +A at the start of a period
        cycles = (a[1] * since + phase_deg / 360.0) % 1.0
        return a[0] if cycles < 0.5 else -a[0]


@dataclass(frozen=True)
class Profile:
    segments: tuple[Segment, ...]

    def sample_ns(self, t_ns: int) -> dict[str, float]:
        """{field: value} at t (ns): the sum of the segments of each field."""
        out = dict.fromkeys(FIELDS, 0.0)
        for s in self.segments:
            if s.applies(t_ns):
                out[s.field] += s.value(t_ns)
        return out

    def sample(self, t: float) -> dict[str, float]:
        """{field: value} at t (s)."""
        return self.sample_ns(seconds_to_ns(t))

    def breakpoints_ns(self) -> tuple[int, ...]:
        """Every segment start and finite end, sorted: where a value may jump."""
        points = {s.start_ns for s in self.segments}
        points.update(s.end_ns for s in self.segments if s.end_ns is not None)
        return tuple(sorted(points))

    @property
    def end_ns(self) -> int | None:
        """When the last segment ends (None: one runs forever)."""
        ends = [s.end_ns for s in self.segments]
        return None if any(e is None for e in ends) else max(ends)


def seconds_to_ns(t: float) -> int:
    return int(round(t * NS))


def parse_segment(index: int, text: str) -> Segment:
    """One segment from its text; ProfileError names segment and field if it is wrong."""
    where = f"profile[{index}] {text!r}"
    if not isinstance(text, str):
        raise ProfileError(f"{where}: a segment must be a string like {EXAMPLE!r}")
    tokens = text.split()
    if len(tokens) < 4:
        raise ProfileError(
            f"{where}: needs '<field> <kind> <t_start> <t_end> <args...>', "
            f"e.g. {EXAMPLE!r}; it has {len(tokens)} word(s)")
    field, kind, start_text, end_text, *arg_texts = tokens
    if field not in FIELDS:
        raise ProfileError(f"{where}: field {field!r} must be one of {list(FIELDS)}")
    if kind not in KINDS:
        raise ProfileError(f"{where}: kind {kind!r} must be one of {list(KINDS)} "
                           f"(a segment is '<field> <kind> <t_start> <t_end> <args...>')")
    start = _number(where, "t_start", start_text)
    end = math.inf if end_text.lower() in ("inf", "+inf") else _number(where, "t_end", end_text)
    if not math.isfinite(start):
        raise ProfileError(f"{where}: t_start={start_text!r} must be a finite time in s")
    if not end > start:
        raise ProfileError(f"{where}: t_end={end_text!r} must be later than "
                           f"t_start={start_text!r}")
    if kind == "ramp" and not math.isfinite(end):
        raise ProfileError(f"{where}: t_end={end_text!r}: a ramp needs a finite t_end "
                           "(it goes from V_START at t_start to V_END at t_end)")
    names = KINDS[kind]
    required = [n for n in names if not n.startswith("[")]
    if not len(required) <= len(arg_texts) <= len(names):
        count = (f"{len(required)}" if len(required) == len(names)
                 else f"{len(required)} or {len(names)}")
        raise ProfileError(
            f"{where}: {kind} takes {count} argument(s) after the times "
            f"('{usage(kind)}'); it has {len(arg_texts)}")
    args = []
    for name, value_text in zip(names, arg_texts):
        args.append(_number(where, name.strip("[]"), value_text))
    for name, value in zip(names, args):
        if not math.isfinite(value):
            raise ProfileError(f"{where}: {name.strip('[]')}={value!r} must be finite")
    if kind in ("sine", "square") and args[1] <= 0:
        raise ProfileError(f"{where}: FREQ_HZ={arg_texts[1]!r} must be > 0 (Hz)")
    return Segment(index, text, field, kind, seconds_to_ns(start),
                   FOREVER if math.isinf(end) else seconds_to_ns(end), tuple(args))


def _number(where: str, name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ProfileError(f"{where}: {name}={text!r} must be a number") from None


def parse_profile(lines: Iterable[str]) -> Profile:
    """Parse the `profile` parameter's strings; blank ones and '#' comments are skipped."""
    segments = []
    for i, text in enumerate(lines):
        if isinstance(text, str) and (not text.strip() or text.lstrip().startswith("#")):
            continue
        segments.append(parse_segment(i, text))
    if not segments:
        raise ProfileError(f"profile has no segments; give at least one, e.g. [{EXAMPLE!r}]")
    return Profile(tuple(segments))


def next_sample_ns(t_ns: int, breaks: Sequence[int], period_ns: int, origin_ns: int = 0) -> int:
    """Return the next publication time after t_ns: grid time or breakpoint, whichever first."""
    grid = origin_ns + ((t_ns - origin_ns) // period_ns + 1) * period_ns
    for b in breaks:
        if b > t_ns:
            return min(grid, b)
    return grid


def sample_times_ns(profile: Profile, after_ns: int, until_ns: int, period_ns: int,
                    origin_ns: int = 0) -> list[int]:
    """Return the publication times in (after_ns, until_ns]: the grid and every breakpoint."""
    out = []
    breaks = [origin_ns + b for b in profile.breakpoints_ns()]
    t = next_sample_ns(after_ns, breaks, period_ns, origin_ns)
    while t <= until_ns:
        out.append(t)
        t = next_sample_ns(t, breaks, period_ns, origin_ns)
    return out


class ReferenceStream:
    """The samples a scripted reference publishes, each once, in stamp order.

    At clock time now, every sample stamped up to now + lead, from the origin (sim time 0 in
    lockstep) on. Stamps lie on the grid origin + j period and on every breakpoint; a sample
    holds profile.sample_ns(stamp - origin). So the stream is a function of the profile and
    the clock times it is asked at, whatever their timing: what the reference node
    publishes, what `heli sim` feeds its controller, and what `heli up` waits for the
    recorder to hold."""

    def __init__(self, profile: Profile, period_ns: int, lead_ns: int, origin_ns: int = 0,
                 first_ns: int | None = None):
        if period_ns < 1 or lead_ns < 0:
            raise ValueError(f"period_ns={period_ns} must be >= 1 and lead_ns={lead_ns} >= 0")
        self.profile = profile
        self.period_ns = int(period_ns)
        self.lead_ns = int(lead_ns)
        self.origin_ns = int(origin_ns)
        #: Stamp of the first sample (default: the origin).
        self.first_ns = self.origin_ns if first_ns is None else int(first_ns)
        self._breaks = [self.origin_ns + b for b in profile.breakpoints_ns()]
        self.reset()

    def reset(self) -> None:
        """From the first sample again (a restarted simulator's clock went back)."""
        self._next = self.first_ns  # stamp of the next sample to give out

    def due(self, now_ns: int) -> list[tuple[int, dict[str, float]]]:
        """Return the samples not given out yet stamped at most now_ns + lead, in stamp order."""
        horizon = now_ns + self.lead_ns
        out = []
        origin, sample = self.origin_ns, self.profile.sample_ns
        while self._next <= horizon:
            t = self._next
            out.append((t, sample(t - origin)))
            self._next = next_sample_ns(t, self._breaks, self.period_ns, origin)
        return out

    def count_until(self, now_ns: int) -> int:
        """How many samples a fresh stream gives out by clock time now_ns."""
        fresh = ReferenceStream(self.profile, self.period_ns, self.lead_ns, self.origin_ns,
                                self.first_ns)
        return len(fresh.due(now_ns))


def sim_time_stream(values: Mapping[str, Any]) -> ReferenceStream:
    """Return a sim-time reference node's stream (origin 0) from its parameters.

    The node's defaults for profile, rate_hz, lead where unset; ProfileError names what is
    wrong."""
    try:
        lines = values["profile"]
    except KeyError:
        raise ProfileError(f"profile is not set: give it as a string array, e.g. "
                           f"['{EXAMPLE}']") from None
    profile = parse_profile(lines if isinstance(lines, list) else [lines])
    numbers = {}
    for name, default in (("rate_hz", RATE_HZ), ("lead", LEAD)):
        value = values.get(name, default)
        if not isinstance(value, float) or not math.isfinite(value) or value < 0:
            raise ProfileError(f"{name}={value!r} must be a finite number >= 0 written "
                               f"as a double (e.g. {default})")
        numbers[name] = value
    if numbers["rate_hz"] <= 0:
        raise ProfileError(f"rate_hz={numbers['rate_hz']!r} must be > 0")
    return ReferenceStream(profile, max(1, int(round(NS / numbers["rate_hz"]))),
                           int(round(numbers["lead"] * NS)))


def fields_of(profile: Profile) -> Sequence[str]:
    """The fields this profile drives, in Reference order."""
    used = {s.field for s in profile.segments}
    return [f for f in FIELDS if f in used]
