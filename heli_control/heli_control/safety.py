"""What stands between a control law and the motors, whoever wrote the law. No ROS.

- A state that is not finite or not one the rig can be in (StateBounds), or a law that
  raises or answers non-finite: the last good output for HOLD_SAMPLES samples, then the safe
  output (0 V on both motors: the rig sinks onto its lower stop), until good samples resume.
- A reference beyond what the rig can reach is flown at the edge of what it can
  (StateBounds.reachable).
- Each motor is clipped to +-v_max.
- A reference grown old gives way to holding the rig where it is (ReferenceAge).
- On estimates, the safe output once they fall behind the measurements (EstimateWatch).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from heli_common.notes import Note
from heli_common.runs import run_text
from heli_common.sequence import Arrival, SeqRule
from heli_control.interface import ControlLaw
from heli_plant.model import Rig
from heli_plant.plant import saturate_motors

#: (V_s, V_d) of the safe output.
SAFE_OUTPUT = (0.0, 0.0)
#: Bad samples in a row answered with the last good output before the safe output: a
#: lone bad sample does not drop the rig, a run of them does (6 ms at 500 Hz).
HOLD_SAMPLES = 3
#: The plausibility bounds' defaults: rad beyond the stops (the bridge's fault_margin),
#: and rad/s of any rate (the lab's flights stay below 1 rad/s).
ANGLE_MARGIN = 0.15
MAX_RATE = 10.0
#: s a reference may be old before the rig is held where it is (the reference node and
#: teleop send many a second).
REFERENCE_TIMEOUT = 1.0
_BIG = sys.float_info.max  # a bound that only excludes inf

#: Note kinds of SafeLaw.answer: the first bad sample of a spell (at once); the ones
#: after it (one a sample: throttle them); the one that puts 0 V on the motors (at once);
#: the first good sample after a spell (once).
BAD_SAMPLE = "bad sample"
STILL_BAD = "still bad"
SAFE_OUTPUT_NOW = "safe output"
GOOD_AGAIN = "good again"
#: Note kinds of SafeLaw.reference_notes: a reference flown at the edge of what the rig
#: can reach, its pitch or elevation beyond the stops, or a rate beyond max_rate (one a
#: sample while it is in force: throttle them).
REFERENCE_BEYOND_STOPS = "reference beyond the stops"
REFERENCE_TOO_FAST = "reference too fast"
#: Note kinds of ReferenceAge.note: the reference in force grew too old; a fresh one
#: came after that (each once a spell).
REFERENCE_TOO_OLD = "reference too old"
REFERENCE_FRESH = "reference fresh"
#: Note kinds of EstimateWatch: the first measurement of a stale spell (at once); the
#: ones after it (one a sample: throttle them); the estimate that ends the spell (once).
ESTIMATES_STALE = "estimates stale"
STILL_STALE = "still stale"
ESTIMATES_BACK = "estimates back"


@dataclass(frozen=True)
class StateBounds:
    """The states x = [p, p_dot, e, e_dot, travel, travel_rate] the rig can be in.

    Pitch and elevation within their stops widened by margin (the elevation's lower end is
    the lower stop or the encoder's zero, whichever is lower), every rate within +-max_rate,
    travel finite. A state outside is a wrong sample."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    #: The references r = [p_c, e_dot_c, lam_dot_c, e_c] the rig can fly: pitch and
    #: elevation within their stops, each rate within +-max_rate (None: any finite one).
    reach_low: tuple[float, ...] | None = None
    reach_high: tuple[float, ...] | None = None

    @classmethod
    def of_rig(cls, rig: Rig, margin: float = ANGLE_MARGIN, max_rate: float = MAX_RATE
               ) -> StateBounds:
        (p_lo, p_hi), (e_lo, e_hi) = rig.params.pitch_limits, rig.params.elevation_limits
        e_stop = min(e_lo, rig.params.elevation_offset)
        r = float(max_rate)
        return cls((p_lo - margin, -r, e_stop - margin, -r, -_BIG, -r),
                   (p_hi + margin, r, e_hi + margin, r, _BIG, r),
                   (p_lo, -r, -r, e_lo), (p_hi, r, r, e_hi))

    def reachable(self, r: Sequence[float]) -> tuple[Sequence[float], tuple[int, ...]]:
        """Clamp each field of r to the reachable set; return it and the indices that were
        beyond."""
        low, high = self.reach_low, self.reach_high
        if low is None:
            return r, ()
        beyond = tuple(i for i in range(4) if not low[i] <= r[i] <= high[i])
        if not beyond:
            return r, ()
        return tuple(min(max(r[i], low[i]), high[i]) for i in range(4)), beyond

    def violation(self, x: Sequence[float]) -> str | None:
        """None if x is within the bounds (and finite), else what is wrong."""
        low, high = self.low, self.high
        for i in range(6):
            if not low[i] <= x[i] <= high[i]:
                v = x[i]
                if not math.isfinite(v):
                    return f"state {list(x)} not finite"
                return (f"state {STATE_NAMES[i]}={v:g} outside what the rig can do "
                        f"[{low[i]:g}, {high[i]:g}]")
        return None


#: The names of the six states, and of the four reference fields, in order.
STATE_NAMES = ("pitch", "pitch_rate", "elevation", "elevation_rate", "travel", "travel_rate")
REFERENCE_NAMES = ("pitch", "elevation_rate", "travel_rate", "elevation")


class SafeLaw:
    """law.step, checked: a bad sample gets the last good output `hold` times, then SAFE_OUTPUT.

    A user's law is clipped here as the built-in one clips itself (saturate_motors); the
    built-in law (law_saturates) clips inside, where its anti-windup needs the clipped
    values, and says whether it did in `law.saturated`. A non-finite state, or one outside
    `bounds` (None: finite is enough), does not reach the law: its integrators stay where
    they are. Good samples again are answered at once. A reference beyond the reachable set
    reaches the law clamped, so no law is asked to climb through a stop.
    """

    def __init__(self, law: ControlLaw, v_max: float, *, law_saturates: bool = False,
                 bounds: StateBounds | None = None, hold: int = HOLD_SAMPLES):
        self.law = law
        self.v_max = float(v_max)
        self._law_saturates = law_saturates
        self.bounds = bounds
        self.hold = int(hold)
        #: The last good output, and bad samples in a row since.
        self.last_good = SAFE_OUTPUT
        self.bad_in_a_row = 0
        #: Whether the last output was clipped.
        self.saturated = False
        #: Samples answered with the safe output because of the state or the law, what
        #: went wrong last, and whether the last sample was one of them.
        self.failures = 0
        self.error = ""
        self.failing = False
        #: The last reference given, and the indices of its fields flown clamped.
        self.reference: Sequence[float] = ()
        self.beyond: tuple[int, ...] = ()

    def step(self, x: Sequence[float], r: Sequence[float], t_ns: int) -> tuple[float, float]:
        if self.bounds is None:
            if not all(map(math.isfinite, x)):
                return self._fail(f"state {list(x)} not finite: the law not stepped")
        else:
            wrong = self.bounds.violation(x)
            if wrong is not None:
                return self._fail(f"{wrong}: the law not stepped")
            self.reference = r
            r, self.beyond = self.bounds.reachable(r)
            if self._law_saturates:
                self.law.frozen = bool(self.beyond)
        try:
            v_s, v_d = self.law.step(x, r, t_ns)
            v_s, v_d = float(v_s), float(v_d)
        except Exception as err:
            return self._fail(f"step raised {type(err).__name__}: {err}")
        if not (math.isfinite(v_s) and math.isfinite(v_d)):
            return self._fail(f"step returned v_s={v_s}, v_d={v_d}, not finite")
        self.failing = False
        self.bad_in_a_row = 0
        if self._law_saturates:
            self.saturated = self.law.saturated
        else:
            f, b = saturate_motors(v_s, v_d, self.v_max)
            self.saturated = f != 0.5 * (v_s + v_d) or b != 0.5 * (v_s - v_d)
            v_s, v_d = f + b, f - b
        self.last_good = (v_s, v_d)
        return v_s, v_d

    def answer(self, seq: int, x: Sequence[float], r: Sequence[float], t_ns: int
               ) -> tuple[tuple[float, float], Note | None]:
        """Step the law for sample seq, with a note of a bad sample or the first good one after."""
        failing, failures = self.failing, self.failures
        out = self.step(x, r, t_ns)
        if self.failures == failures:
            return out, Note(GOOD_AGAIN, f"sample {seq}: good again, controlling") if (
                failing) else None
        text = (f"sample {seq}: {self.error}; "
                + ("holding the last good output" if self.holding else
                   "answered with 0 V on both motors")
                + f" ({self.failures} samples so far)")
        if self.bad_in_a_row == self.hold + 1:
            return out, Note(SAFE_OUTPUT_NOW, f"{text}: {self.bad_in_a_row} bad samples in a "
                                              "row, 0 V on both motors until good samples resume")
        return out, Note(STILL_BAD if failing else BAD_SAMPLE, text)

    def reference_notes(self, seq: int) -> list[Note]:
        """Notes on the last step's reference: clamped to the stops, or a rate to +-max_rate."""
        if not self.beyond:
            return []
        b, r = self.bounds, self.reference
        said = {}
        for i in self.beyond:
            kind = REFERENCE_TOO_FAST if i in (1, 2) else REFERENCE_BEYOND_STOPS
            flown = min(max(r[i], b.reach_low[i]), b.reach_high[i])
            said.setdefault(kind, []).append(
                f"{REFERENCE_NAMES[i]}={r[i]:g} flown as {flown:g} "
                f"(reachable [{b.reach_low[i]:g}, {b.reach_high[i]:g}])")
        why = {REFERENCE_BEYOND_STOPS: "beyond the rig's stops",
               REFERENCE_TOO_FAST: "faster than max_rate"}
        return [Note(kind, f"sample {seq}: a reference {why[kind]}: " + ", ".join(parts))
                for kind, parts in said.items()]

    def reset(self) -> bool:
        """law.reset(); False (and counted) when it raised. No output to hold after."""
        self.last_good, self.bad_in_a_row = SAFE_OUTPUT, 0
        try:
            self.law.reset()
        except Exception as err:
            self._fail(f"reset raised {type(err).__name__}: {err}")
            return False
        return True

    def _fail(self, why: str) -> tuple[float, float]:
        self.failures += 1
        self.error = why
        self.failing = True
        self.saturated = False
        self.beyond = ()
        self.bad_in_a_row += 1
        return self.last_good if self.bad_in_a_row <= self.hold else SAFE_OUTPUT

    @property
    def holding(self) -> bool:
        """Whether the last output was the last good one held (not the safe output)."""
        return self.failing and self.bad_in_a_row <= self.hold


class ReferenceAge:
    """The reference a law gets: the one in force, or the hold while it is too old.

    Too old: stamped more than timeout_ns before the sample (0: never). The hold has rates
    zero and pitch and elevation where the state was when the reference grew old, so a
    reference node that died neither flies the rig on its last command nor moves it (in pd
    and travel_rate the elevation reference is absolute: a neutral 0 would lift a rig held
    low). `changed`: the last check started or ended a spell."""

    def __init__(self, timeout_ns: int):
        self.timeout_ns = int(timeout_ns)
        self.too_old = False
        self.changed = False
        self.message = ""
        #: The hold of this spell; None: not holding, or no finite state seen yet.
        self.held: tuple[float, float, float, float] | None = None

    def check(self, r: Sequence[float], since_ns: int | None, t_ns: int,
              x: Sequence[float]) -> Sequence[float]:
        """Return the reference for the sample at t_ns; r is the one in force, stamped since_ns."""
        old = bool(self.timeout_ns) and since_ns is not None and (
            t_ns - since_ns > self.timeout_ns)
        self.changed = old != self.too_old
        self.too_old = old
        if not old:
            self.held = None
            return r
        if self.held is None and math.isfinite(x[0]) and math.isfinite(x[2]):
            self.held = (float(x[0]), 0.0, 0.0, float(x[2]))
        if self.changed:
            where = (f"pitch {self.held[0]:.3f} rad and elevation {self.held[3]:.3f} rad"
                     if self.held is not None else "pitch and elevation of the next finite "
                     "state")
            self.message = (f"the reference in force is {(t_ns - since_ns) * 1e-9:.3f} s old "
                            f"(> reference_timeout {self.timeout_ns * 1e-9:g} s): holding "
                            f"{where} where they are, rates 0, until a fresh one comes")
        # A state not finite is not stepped anyway: the next finite one is held.
        return self.held if self.held is not None else (r[0], 0.0, 0.0, r[3])

    def note(self, seq: int) -> Note | None:
        """Note a spell of holding starting (REFERENCE_TOO_OLD) or ending (REFERENCE_FRESH)."""
        if not self.changed:
            return None
        if self.too_old:
            return Note(REFERENCE_TOO_OLD, f"sample {seq}: {self.message}")
        return Note(REFERENCE_FRESH, f"sample {seq}: a fresh reference, following it again")


class EstimateWatch:
    """Whether the estimates have fallen behind the measurements, by the samples' stamps.

    Sim time in lockstep (the loop waits for the estimates, so they cannot fall behind and
    runs stay deterministic), the samples' wall clock in realtime. A measurement stamped
    more than timeout_ns after the newest estimate is answered with the safe output (the law
    is not stepped: its integral states stay frozen). The first measurement, and the first
    after a restart, start the clock.
    """

    def __init__(self, timeout_ns: int):
        self.timeout_ns = int(timeout_ns)
        self._seq = SeqRule()
        #: Stamp (ns) of the newest estimate answered; before the first, of the first
        #: measurement (estimates must start within the timeout of the samples).
        self.estimate_ns: int | None = None
        #: Whether the safe output is in force; measurements answered with it.
        self.stale = False
        self.stale_samples = 0

    def on_estimate(self, t_ns: int) -> bool:
        """An estimate stamped t_ns is answered; True when that ends a stale spell."""
        self.estimate_ns = t_ns
        was, self.stale = self.stale, False
        return was

    def on_measurement(self, seq: int, t_ns: int) -> bool:
        """Whether measurement seq, stamped t_ns, is to be answered with the safe output."""
        arrival = self._seq.arrival(seq)
        if arrival is Arrival.STALE:
            return False
        if arrival.starts_over or self.estimate_ns is None:
            self.estimate_ns = t_ns  # the first sample, or a restarted simulator
        self._seq.answered(seq)
        if t_ns - self.estimate_ns <= self.timeout_ns:
            return False
        self.stale_samples += 1
        self.stale = True
        return True

    def estimate(self, seq: int, t_ns: int) -> Note | None:
        """Take estimate seq, with an ESTIMATES_BACK note when it ends a stale spell."""
        if not self.on_estimate(t_ns):
            return None
        return Note(ESTIMATES_BACK, f"state estimates are back at seq {seq}: controlling "
                                    f"again ({self.stale_samples} samples answered with 0 V "
                                    "so far)")

    def measurement(self, seq: int, t_ns: int, estimate_seq: int | None
                    ) -> tuple[bool, Note | None]:
        """Take a measurement; note ESTIMATES_STALE (first of a spell) or STILL_STALE if safe
        output."""
        first = not self.stale
        if not self.on_measurement(seq, t_ns):
            return False, None
        text = (f"state estimates are stale: no estimate for "
                f"{(t_ns - self.estimate_ns) * 1e-9:.3f} s (> estimate_timeout "
                f"{self.timeout_ns * 1e-9:g} s) at measurement seq {seq}, newest "
                f"estimate seq {estimate_seq}: commanding 0 V on both motors until "
                f"estimates come ({self.stale_samples} samples so far)")
        return True, Note(ESTIMATES_STALE if first else STILL_STALE, text)


class OneController:
    """One controller per run: the one that began to answer it first flies it, others refuse.

    First by run_since, then by name. node: this controller's fully qualified name (its own
    status, or a restarted controller's of that name, is no rival)."""

    def __init__(self, node: str):
        self.node = node
        self.run = 0
        self.since_ns = 0
        #: The other controllers heard: name -> (run, since_ns).
        self.others: dict[str, tuple[int, int]] = {}

    def follow(self, run_id: int, since_ns: int) -> str | None:
        """Answer run run_id from since_ns on; return why this controller must not, or None."""
        self.run, self.since_ns = int(run_id), int(since_ns)
        return self.refusal()

    def heard(self, node: str, run_id: int, since_ns: int) -> str | None:
        """Take a status of controller `node` (run 0: none yet); return why to stop, or None."""
        if node == self.node:
            return None
        self.others[node] = (int(run_id), int(since_ns))
        return self.refusal()

    def refusal(self) -> str | None:
        """Why this controller must not answer its run: another began to before it."""
        if not self.run:
            return None
        for node, (run, since) in sorted(self.others.items()):
            if run == self.run and (since, node) < (self.since_ns, self.node):
                return (f"another controller, {node}, answers run {run_text(run)}: "
                        f"{self.node} refuses to answer it too (one controller per run; stop "
                        f"{node} first, or start this one on a ROS_DOMAIN_ID of its own)")
        return None
