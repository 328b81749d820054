"""References the rig can fly, and a lost reference holding the rig where it is, flown
offline (heli_offline's engine: the lockstep graph's run, message for message): an
adversary's absurd but finite references leave the controller able to fly the next good
ones, and a reference source that dies moves the rig nowhere, in every mode
(docs/safety.md)."""

from __future__ import annotations

import pytest

from heli_common.scenario import load_scenario
from heli_control.safety import REFERENCE_TIMEOUT
from heli_offline import engine, graph
from heli_plant.model import load_rig

DT = load_rig().params.sample_time
FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")


class Adversary:
    """The scenario's reference stream, with another process's references stamped at
    each sample within its windows ((from s, to s, reference)): later than the script's
    of the same stamp, so they are in force there."""

    def __init__(self, stream, windows):
        self.stream, self.windows = stream, windows

    def due(self, t_ns):
        out = list(self.stream.due(t_ns))
        for start, end, r in self.windows:
            if start * 1e9 <= t_ns < end * 1e9:
                out.append((t_ns, dict(zip(FIELDS, r))))
        return out


class Cut:
    """The scenario's reference stream, dead from `at` s on: nothing stamped later."""

    def __init__(self, stream, at):
        self.stream, self.at_ns = stream, at * 1e9

    def due(self, t_ns):
        return [(stamp, r) for stamp, r in self.stream.due(t_ns) if stamp < self.at_ns]


def flown(scenario: str, duration: float, stream) -> engine.Flight:
    g = graph.build(load_scenario(scenario), duration=duration)
    g.stream = stream(g.stream)
    return engine.fly(g)


def sample(t: float) -> int:
    return int(round(t / DT))


def test_absurd_references_leave_the_next_elevation_rate_step_flown():
    """Another process on the domain sends pitch 1e6 rad for half a second, 1 s in, then
    elevation_rate 1e300 rad/s for half a second (run id 0: for any run); the
    part3_lqr_integral profile's 0.5 rad/s step 5 s later is flown as without them: 1.9 s
    into it, the elevation rate is within 10 % of the clean run's."""
    absurd = [(1.0, 1.5, (1e6, 0.0, 0.0, 0.0)), (1.5, 2.0, (0.0, 1e300, 0.0, 0.0))]
    clean = flown("part3_lqr_integral", 9.0, lambda s: s)
    attacked = flown("part3_lqr_integral", 9.0, lambda s: Adversary(s, absurd))
    k = sample(8.9)
    rate, clean_rate = attacked.truth[k][3], clean.truth[k][3]
    assert clean_rate > 0.45  # the lab's step, flown
    assert rate == pytest.approx(clean_rate, rel=0.1)
    params = attacked.graph.controller.rig.params
    assert all(abs(0.5 * (s + d)) <= params.v_max and abs(0.5 * (s - d)) <= params.v_max
               for s, d in attacked.voltages)
    # The absurd ones were in force, clamped: the law flew the pitch to its stop.
    p_hi = params.pitch_limits[1]
    assert max(x[0] for x in attacked.truth[sample(1.0):sample(2.1)]) > 0.9 * p_hi


@pytest.mark.parametrize("scenario, cut", [
    ("part2_pd", 2.0),  # climbing the elevation ramp: the neutral e = 0 would lift it
    ("part2_travel_rate", 8.0),  # travelling at 0.2 rad/s
    ("part3_lqr", 17.0),  # pitched 0.2 rad
    ("part3_lqr_integral", 17.0),
])
def test_a_reference_source_that_dies_leaves_the_rig_held_where_it_was(scenario, cut):
    """The reference stops at `cut`; reference_timeout later the controller holds pitch
    and elevation at the state of that sample, rates 0, until the end: the rig stays
    where it was (the law's own overshoot and drift aside: within 0.1 rad), an absolute
    elevation settles back onto the held one, and travel slows down to rest."""
    duration = cut + REFERENCE_TIMEOUT + 5.0
    f = flown(scenario, duration, lambda s: Cut(s, cut))
    age = f.graph.controller.reference_age
    assert age.too_old and age.held is not None
    p, e_dot, travel_rate, e = age.held
    assert (e_dot, travel_rate) == (0.0, 0.0)
    # Taken from the sample at which the reference grew old: reference_timeout after
    # the last one in force (the stream's period at most before the cut).
    k = next(i for i, m in enumerate(f.measured) if (m[0], m[1]) == (p, e))
    assert cut + REFERENCE_TIMEOUT - 0.1 < k * DT <= cut + REFERENCE_TIMEOUT + DT
    after = f.truth[k:]
    assert max(abs(x[2] - e) for x in after) < 0.1, "elevation moved"
    mode = f.graph.controller.config.mode
    if mode == "travel_rate":  # the pitch serves the travel rate, which goes to 0
        assert abs(after[-1][5]) < 0.5 * abs(after[0][5])
    else:
        assert max(abs(x[0] - p) for x in after) < 0.05, "pitch moved"
    if mode in ("pd", "travel_rate"):  # the elevation reference is absolute
        assert abs(after[-1][2] - e) < 0.02
