"""What stands between a control law and the motors, whoever wrote the law: the safe
output (0 V on both motors: the rig sinks onto its lower stop) for a state that is not
finite, a law that raises or answers with something not finite; each motor clipped to
+-v_max; and, on estimates, the watch that answers with the safe output once they fall
behind the measurements. Plain Python, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from heli_common.sequence import Arrival, SeqRule
from heli_control.interface import ControlLaw
from heli_plant.plant import saturate_motors

#: (V_s, V_d) of the safe output.
SAFE_OUTPUT = (0.0, 0.0)


class SafeLaw:
    """law.step, checked: (V_s, V_d) finite, each motor within +-v_max, or SAFE_OUTPUT.

    A user's law is clipped here as the built-in law clips itself (V_f, V_b =
    saturate_motors(V_s, V_d, v_max); V_s = V_f + V_b, V_d = V_f - V_b); the built-in
    law (law_saturates) clips inside, where its anti-windup needs the clipped values,
    and reports whether it did in `law.saturated`. A non-finite state does not reach the
    law: it is not stepped, its integrators stay where they are.
    """

    def __init__(self, law: ControlLaw, v_max: float, *, law_saturates: bool = False):
        self.law = law
        self.v_max = float(v_max)
        self._law_saturates = law_saturates
        #: Whether the last output was clipped.
        self.saturated = False
        #: Samples answered with the safe output because of the state or the law, what
        #: went wrong last, and whether the last sample was one of them.
        self.failures = 0
        self.error = ""
        self.failing = False

    def step(self, x: Sequence[float], r: Sequence[float], t_ns: int) -> tuple[float, float]:
        if not all(map(math.isfinite, x)):
            return self._fail(f"state {list(x)} not finite: the law not stepped")
        try:
            v_s, v_d = self.law.step(x, r, t_ns)
            v_s, v_d = float(v_s), float(v_d)
        except Exception as err:
            return self._fail(f"step raised {type(err).__name__}: {err}")
        if not (math.isfinite(v_s) and math.isfinite(v_d)):
            return self._fail(f"step returned v_s={v_s}, v_d={v_d}, not finite")
        self.failing = False
        if self._law_saturates:
            self.saturated = self.law.saturated
            return v_s, v_d
        f, b = saturate_motors(v_s, v_d, self.v_max)
        self.saturated = f != 0.5 * (v_s + v_d) or b != 0.5 * (v_s - v_d)
        return f + b, f - b

    def reset(self) -> bool:
        """law.reset(); False (and counted) when it raised."""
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
        return SAFE_OUTPUT


class EstimateWatch:
    """state_source=estimate: whether the estimates have fallen behind, by the samples'
    stamps (sim time in lockstep, where the loop waits for the estimates, so they cannot
    fall behind there and runs stay deterministic; the samples' wall clock in realtime).

    A measurement stamped more than timeout_ns after the newest estimate answered is
    answered with the safe output (the law is not stepped: its integral states stay
    frozen). The first measurement, and the first after a restart, start the clock.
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
