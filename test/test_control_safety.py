"""The seam for a law of one's own, without ROS (docs/your-own-controller.md): the
built-in law is a ControlLaw; whatever law runs, the safety rules stand between it and
the motors (a state or an answer that is not finite, or a law that raises: 0 V; each
motor clipped to +-v_max as the built-in law clips); estimates that fall behind get the
safe output; and a class named by the `law` parameter is loaded, or refused saying what is
wrong."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from heli_common.plugins import PluginError
from heli_control import safety
from heli_control.design import ControllerConfig, design_controller
from heli_control.interface import ControlLaw, LawReport, describe, load_law
from heli_control.laws import Law, gains_for
from heli_control.safety import (
    HOLD_SAMPLES,
    SAFE_OUTPUT,
    EstimateWatch,
    ReferenceAge,
    SafeLaw,
    StateBounds,
)
from heli_plant.model import load_rig
from heli_plant.plant import saturate_motors

RIG = load_rig()
V_MAX = RIG.params.v_max
MS = 1_000_000
R0 = (0.0, 0.0, 0.0, 0.0)


def built_in(mode: str = "lqr_integral") -> Law:
    return Law(gains_for(design_controller(RIG, ControllerConfig.from_mapping({"mode": mode}))))


class Fixed:
    """A user's law that answers with fixed voltages (or raises)."""

    def __init__(self, v_s, v_d=0.0):
        self.answer = (v_s, v_d)
        self.steps = 0

    def step(self, x, r, t_ns):
        self.steps += 1
        if isinstance(self.answer[0], Exception):
            raise self.answer[0]
        return self.answer

    def reset(self):
        raise RuntimeError("no reset here")

    def report(self):
        return LawReport("fixed")


# -- the built-in law through the seam ---------------------------------------------------

@pytest.mark.parametrize("mode", ["pd", "travel_rate", "lqr", "lqr_integral"])
def test_the_built_in_law_is_a_control_law_and_reports_its_design(mode):
    law = built_in(mode)
    assert isinstance(law, ControlLaw)
    report = law.report()
    d = design_controller(RIG, ControllerConfig.from_mapping({"mode": mode}))
    assert report.mode == mode and report.poles == tuple(d.poles)
    assert report.V_s_star == d.V_s_star
    if d.lqr is not None:
        np.testing.assert_array_equal(report.K, d.lqr.K)
        assert math.isnan(report.K_pp)
        assert report.controllability_rank == d.lqr.controllability_rank == len(d.lqr.Q)
        assert describe(report).startswith(f"{mode}: K=")
    else:
        assert report.K is None and report.K_pp == d.pd.K_pp
        assert "elevation PID 15/5/12" in describe(report)


@pytest.mark.parametrize("mode", ["pd", "travel_rate", "lqr", "lqr_integral"])
def test_the_guard_passes_the_built_in_laws_answers_bit_for_bit(mode):
    alone, guarded = built_in(mode), SafeLaw(built_in(mode), V_MAX, law_saturates=True)
    rng = np.random.default_rng(3)
    for k in range(200):
        x = tuple(float(v) for v in rng.normal(0.0, 0.3, 6))
        r = (0.1, 0.5 if k > 50 else 0.0, 0.0, 0.0)
        assert guarded.step(x, r, k * 2 * MS) == alone.step(x, r, k * 2 * MS)
        assert guarded.saturated == alone.saturated
    assert guarded.failures == 0


# -- the safety rules ----------------------------------------------------------------------

@pytest.mark.parametrize("v_s, v_d", [(20.0, 0.0), (-20.0, 3.0), (6.0, 12.0), (9.9, 0.1)])
def test_a_users_law_is_clipped_per_motor_as_the_built_in_law_clips(v_s, v_d):
    guard = SafeLaw(Fixed(v_s, v_d), V_MAX)
    f, b = saturate_motors(v_s, v_d, V_MAX)
    assert guard.step((0.0,) * 6, R0, 0) == (f + b, f - b)
    assert guard.saturated == (abs(0.5 * (v_s + v_d)) > V_MAX or abs(0.5 * (v_s - v_d)) > V_MAX)
    assert abs(0.5 * (f + b + f - b)) <= V_MAX


@pytest.mark.parametrize("answer, words", [
    ((math.nan, 0.0), "not finite"),
    ((6.6, math.inf), "not finite"),
    ((ZeroDivisionError("division by zero"), 0.0), "raised ZeroDivisionError"),
    (("six", 0.0), "raised ValueError"),
])
def test_a_law_that_raises_or_answers_with_something_not_finite_gets_0_V(answer, words):
    guard = SafeLaw(Fixed(*answer), V_MAX)
    assert guard.step((0.0,) * 6, R0, 0) == SAFE_OUTPUT == (0.0, 0.0)
    assert guard.failures == 1 and words in guard.error and not guard.saturated
    guard.law.answer = (6.6, 0.0)  # and it flies again once it answers well
    assert guard.step((0.0,) * 6, R0, 2 * MS) == (6.6, 0.0)


@pytest.mark.parametrize("bad", [(ZeroDivisionError("division by zero"), 0.0),
                                 (math.nan, 0.0), ("six", 0.0)])
def test_a_law_that_fails_after_good_answers_is_held_three_samples_then_0_V(bad):
    """docs/your-own-controller.md: the last good output for up to three bad samples in
    a row, then 0 V until the next good answer."""
    guard = SafeLaw(Fixed(6.0, 0.5), V_MAX)
    good = guard.step((0.0,) * 6, R0, 0)
    guard.law.answer = bad
    answers = [guard.step((0.0,) * 6, R0, (1 + k) * 2 * MS) for k in range(5)]
    assert good == (6.0, 0.5) and answers == [good] * 3 + [SAFE_OUTPUT] * 2
    guard.law.answer = (6.2, 0.0)
    assert guard.step((0.0,) * 6, R0, 12 * MS) == (6.2, 0.0)


def test_a_state_that_is_not_finite_never_reaches_the_law():
    law = built_in()
    guard = SafeLaw(law, V_MAX, law_saturates=True)
    guard.step((0.0, 0.0, 0.1, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), 0)
    good = guard.step((0.0, 0.0, 0.1, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), 2 * MS)
    z = list(law.z)
    assert guard.step((0.0, math.nan, 0.1, 0.0, 0.0, 0.0), R0, 4 * MS) == good  # held
    assert law.z == z and all(map(math.isfinite, z)) and "not finite" in guard.error


BOUNDS = StateBounds.of_rig(RIG)
LEVEL = (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [
    (0.0, 0.0, 0.1, 1e9, 0.0, 0.0),  # an elevation rate of 1e9 rad/s
    (0.0, math.inf, 0.1, 0.0, 0.0, 0.0),
    (0.0, 0.0, 0.1, 0.0, math.inf, 0.0),  # travel has no stop, but is finite
    (0.0, 0.0, math.nan, 0.0, 0.0, 0.0),
    (1.5, 0.0, 0.1, 0.0, 0.0, 0.0),  # pitch 86 degrees: beyond its 32-degree stop
    (0.0, 0.0, -1.0, 0.0, 0.0, 0.0),  # below the lower elevation stop
])
@pytest.mark.parametrize("mode", ["pd", "lqr_integral"])
def test_bad_samples_hold_the_last_good_output_then_0_V_and_good_ones_fly_again(mode, bad):
    """A sample the rig cannot give (not finite, beyond the stops, a rate beyond
    max_rate) never reaches the law: the last good output for HOLD_SAMPLES samples,
    then 0 V; the integrators never take it; good samples again: the law answers, as
    if the bad ones had not come."""
    law, twin = built_in(mode), built_in(mode)
    guard = SafeLaw(law, V_MAX, law_saturates=True, bounds=BOUNDS)
    r = (0.05, 0.3, 0.0, 0.1)
    for k in range(50):
        good = guard.step(LEVEL, r, k * 2 * MS)
        assert good == twin.step(LEVEL, r, k * 2 * MS)
    answers = [guard.step(bad, r, (50 + k) * 2 * MS) for k in range(HOLD_SAMPLES + 5)]
    assert answers == [good] * HOLD_SAMPLES + [SAFE_OUTPUT] * 5
    assert guard.failures == HOLD_SAMPLES + 5 and guard.error.endswith("the law not stepped")
    assert all(map(math.isfinite, getattr(law, "z", [0.0])))
    back = guard.step(LEVEL, r, 100 * 2 * MS)
    assert back == twin.step(LEVEL, r, 100 * 2 * MS) and not guard.failing
    assert guard.bad_in_a_row == 0


def test_the_bounds_are_the_stops_widened_and_the_rate_bound():
    assert BOUNDS.violation(LEVEL) is None
    p_lo, p_hi = RIG.params.pitch_limits
    assert BOUNDS.violation((p_hi + 0.14, 0.0, 0.0, 0.0, 0.0, 0.0)) is None
    assert "pitch=" in BOUNDS.violation((p_hi + 0.16, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert BOUNDS.violation((0.0, 0.0, 0.0, 9.9, 1e6, -9.9)) is None  # travel unbounded
    said = BOUNDS.violation((0.0, 0.0, 0.0, 1e9, 0.0, 0.0))
    assert said.startswith("state elevation_rate=1e+09 outside what the rig can do")


def test_a_reset_that_raises_is_counted_not_raised():
    guard = SafeLaw(Fixed(6.6), V_MAX)
    assert guard.reset() is False and "no reset here" in guard.error


def test_estimates_that_fall_behind_the_measurements_get_the_safe_output():
    watch = EstimateWatch(timeout_ns=10 * MS)
    assert not watch.on_measurement(0, 0)  # the first sample starts the clock
    watch.on_estimate(0)
    assert [watch.on_measurement(k, 2 * k * MS) for k in range(1, 6)] == [False] * 5
    assert watch.on_measurement(6, 12 * MS) and watch.stale and watch.stale_samples == 1
    assert watch.on_measurement(6, 12 * MS)  # a repeat of it: the same answer
    assert not watch.on_measurement(3, 6 * MS)  # older: ignored
    assert watch.on_estimate(14 * MS) and not watch.stale  # back
    assert not watch.on_measurement(7, 14 * MS)


def test_a_restarted_simulator_restarts_the_estimate_clock():
    watch = EstimateWatch(timeout_ns=10 * MS)
    watch.on_measurement(0, 0)
    watch.on_estimate(0)
    assert watch.on_measurement(100, 200 * MS)
    assert not watch.on_measurement(0, 0)  # seq 0 again, its clock from 0


def test_the_guard_tells_the_first_bad_sample_the_switch_to_0_V_and_the_recovery():
    """What the node logs, note by note: the first bad sample at once, the ones after it
    as repeats (the node throttles them), the one that puts 0 V on the motors at once,
    the first good one after them once; good samples say nothing."""
    guard = SafeLaw(built_in("pd"), V_MAX, law_saturates=True, bounds=BOUNDS)
    r = (0.0, 0.0, 0.0, 0.0)
    assert guard.answer(0, LEVEL, r, 0)[1] is None
    bad = (math.nan,) * 6
    notes = [guard.answer(k, bad, r, k * 2 * MS)[1] for k in range(1, HOLD_SAMPLES + 3)]
    kinds = [n.kind for n in notes]
    assert kinds == ([safety.BAD_SAMPLE] + [safety.STILL_BAD] * (HOLD_SAMPLES - 1)
                     + [safety.SAFE_OUTPUT_NOW, safety.STILL_BAD])
    assert notes[0].text.startswith("sample 1: state [nan")
    assert "holding the last good output (1 samples so far)" in notes[0].text
    assert notes[HOLD_SAMPLES].text.endswith(
        f"{HOLD_SAMPLES + 1} bad samples in a row, 0 V on both motors until good samples "
        "resume")
    assert "answered with 0 V on both motors" in notes[-1].text
    (v_s, v_d), note = guard.answer(9, LEVEL, r, 18 * MS)
    assert note.kind == safety.GOOD_AGAIN and note.text == "sample 9: good again, controlling"
    assert guard.answer(10, LEVEL, r, 20 * MS)[1] is None


def test_a_reference_grown_old_is_told_once_and_so_is_a_fresh_one():
    age = ReferenceAge(timeout_ns=100 * MS)
    r = (0.1, 0.0, 0.0, 0.0)
    assert age.check(r, 0, 50 * MS, LEVEL) == r and age.note(25) is None
    assert age.check(r, 0, 150 * MS, LEVEL) == (0.0, 0.0, 0.0, 0.1)  # held where it is
    note = age.note(75)
    assert note.kind == safety.REFERENCE_TOO_OLD and note.text == (
        "sample 75: the reference in force is 0.150 s old (> reference_timeout 0.1 s): "
        "holding pitch 0.000 rad and elevation 0.100 rad where they are, rates 0, until a "
        "fresh one comes")
    age.check(r, 0, 152 * MS, LEVEL)
    assert age.note(76) is None  # the same spell: said once
    age.check(r, 160 * MS, 162 * MS, LEVEL)
    assert age.note(81).kind == safety.REFERENCE_FRESH


def test_a_lost_reference_holds_pitch_and_elevation_where_they_were_with_rates_zero():
    """The hold is taken from the state of the sample at which the reference grew old,
    and kept for the whole spell, however the rig moves meanwhile; a state not finite at
    that sample is not taken (the law is not stepped on it): the next finite one is."""
    age = ReferenceAge(timeout_ns=100 * MS)
    r = (0.2, 0.4, 0.3, 0.25)  # climbing, travelling, pitched
    lost = (-0.05, 0.1, -0.3, 0.2, 1.0, 0.3)
    assert age.check(r, 0, 101 * MS, lost) == (-0.05, 0.0, 0.0, -0.3)
    assert age.check(r, 0, 103 * MS, (0.1, 0.0, -0.2, 0.0, 1.1, 0.0)) == (-0.05, 0.0, 0.0, -0.3)
    assert age.check(r, 110 * MS, 111 * MS, lost) == r  # a fresh reference: followed
    bad = (math.nan,) * 6
    assert age.check(r, 110 * MS, 300 * MS, bad) == (0.2, 0.0, 0.0, 0.25)  # rates 0 at once
    assert "the next finite state" in age.note(150).text
    assert age.check(r, 110 * MS, 302 * MS, LEVEL) == (0.0, 0.0, 0.0, 0.1)
    assert age.check(r, 110 * MS, 304 * MS, lost) == (0.0, 0.0, 0.0, 0.1)


class Recording(Fixed):
    """A user's law that answers 6.6 V and keeps the references it was given."""

    def __init__(self):
        super().__init__(6.6)
        self.given = []

    def step(self, x, r, t_ns):
        self.given.append(tuple(r))
        return super().step(x, r, t_ns)


def test_a_reference_the_rig_cannot_reach_is_flown_at_the_edge_of_what_it_can():
    """Pitch and elevation within the stops of the rig's model, rates within
    +-max_rate, whatever law runs; each kind told (the node throttles them), naming the
    value asked and the one flown; a reachable reference passes untouched, silently."""
    bounds = StateBounds.of_rig(RIG, max_rate=2.0)
    guard = SafeLaw(Recording(), V_MAX, bounds=bounds)
    (p_lo, p_hi), (e_lo, e_hi) = RIG.params.pitch_limits, RIG.params.elevation_limits
    guard.step(LEVEL, (1e6, 1e300, -3.0, -1e9), 0)
    assert guard.law.given[-1] == (p_hi, 2.0, -2.0, e_lo)
    stops, fast = guard.reference_notes(7)
    assert stops.kind == safety.REFERENCE_BEYOND_STOPS and stops.text == (
        f"sample 7: a reference beyond the rig's stops: pitch=1e+06 flown as {p_hi:g} "
        f"(reachable [{p_lo:g}, {p_hi:g}]), elevation=-1e+09 flown as {e_lo:g} "
        f"(reachable [{e_lo:g}, {e_hi:g}])")
    assert fast.kind == safety.REFERENCE_TOO_FAST and fast.text.startswith(
        "sample 7: a reference faster than max_rate: elevation_rate=1e+300 flown as 2 "
        "(reachable [-2, 2]), travel_rate=-3 flown as -2")
    r = (p_lo, -2.0, 2.0, e_hi)  # at the edges: reachable
    guard.step(LEVEL, r, 2 * MS)
    assert guard.law.given[-1] == r and guard.reference_notes(8) == []


def test_a_reference_beyond_reach_does_not_wind_the_integrators():
    """The error of a reference the rig cannot fly means nothing: the integrators hold
    while it is in force, and take up again with the first reachable one."""
    law = built_in("lqr_integral")
    guard = SafeLaw(law, V_MAX, law_saturates=True, bounds=BOUNDS)
    for k in range(100):
        guard.step(LEVEL, (0.05, 0.2, 0.0, 0.0), k * 2 * MS)
    z = None
    for k in range(100, 600):  # a second of pitch 1e6 rad, then of 1e300 rad/s
        guard.step(LEVEL, (1e6, 0.0, 0.0, 0.0) if k < 350 else (0.0, 1e300, 0.0, 0.0),
                   k * 2 * MS)
        assert guard.beyond and not guard.failing
        z = z or list(law.z)  # as the last reachable one's sample left them
    guard.step(LEVEL, (0.05, 0.2, 0.0, 0.0), 600 * 2 * MS)
    assert law.z == z
    guard.step(LEVEL, (0.05, 0.2, 0.0, 0.0), 601 * 2 * MS)
    assert law.z != z  # integrating again


@pytest.mark.parametrize("mode", ["pd", "lqr_integral"])
def test_no_integrator_asks_more_than_the_whole_range_of_the_motors(mode):
    """Sixty seconds of a reachable reference the rig never follows (a rig held on its
    stop), without anti-windup: each integrator stops where its share of the voltages
    alone spans the motors' range, 2 v_max + V_s*, on the larger entry of its column."""
    law = Law(gains_for(design_controller(RIG, ControllerConfig.from_mapping(
        {"mode": mode, "anti_windup": "none"}))))
    g = law.gains
    bound = 2 * V_MAX + g.V_s_star
    for k in range(30001):
        law.step(LEVEL, (0.2, 1.0, 0.0, RIG.params.elevation_limits[1]), k * 2 * MS)
    share = np.max(np.abs(g.G * np.array(law.z)), axis=0)
    assert share == pytest.approx([bound] * g.n_integrators, rel=1e-12)


def test_stale_estimates_are_told_at_once_then_as_repeats_and_their_return_once():
    watch = EstimateWatch(timeout_ns=10 * MS)
    assert watch.measurement(0, 0, None) == (False, None)
    assert watch.estimate(0, 0) is None  # not stale: nothing to say
    safe, note = watch.measurement(6, 12 * MS, 0)
    assert safe and note.kind == safety.ESTIMATES_STALE
    assert note.text.startswith("state estimates are stale: no estimate for 0.012 s "
                                "(> estimate_timeout 0.01 s) at measurement seq 6, newest "
                                "estimate seq 0")
    safe, note = watch.measurement(7, 14 * MS, 0)
    assert safe and note.kind == safety.STILL_STALE
    note = watch.estimate(7, 14 * MS)
    assert note.kind == safety.ESTIMATES_BACK and note.text.startswith(
        "state estimates are back at seq 7: controlling again (2 samples")


# -- loading a user's law ------------------------------------------------------------------

GOOD = '''
    from heli_control.interface import LawReport

    class Hover:
        def __init__(self, rig):
            self.v = rig.V_s_star
        def step(self, x, r, t_ns):
            return self.v, 0.0
        def reset(self):
            pass
        def report(self):
            return LawReport("hover", V_s_star=self.v)

    class NoReset:
        def __init__(self, rig):
            pass
        def step(self, x, r, t_ns):
            return 0.0, 0.0
        def report(self):
            return LawReport("x")

    class TwoArgs(Hover):
        def step(self, x, r):
            return 0.0, 0.0

    class BadReport(Hover):
        def report(self):
            return {"mode": "x"}

    class BadMatrix(Hover):
        def report(self):
            return LawReport("x", K="gains")

    class Refuses:
        def __init__(self, rig):
            raise ValueError("Q must be positive")

    not_a_class = 3
'''


@pytest.fixture
def laws(tmp_path, monkeypatch):
    (tmp_path / "student_laws.py").write_text(textwrap.dedent(GOOD))
    (tmp_path / "student_broken.py").write_text("import nothing_of_that_name\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    import sys
    for name in ("student_laws", "student_broken"):
        sys.modules.pop(name, None)


def test_a_users_law_named_package_module_class_is_loaded_with_the_rig(laws):
    law = load_law("student_laws:Hover", RIG)
    assert isinstance(law, ControlLaw) and law.step((0.0,) * 6, R0, 0) == (RIG.V_s_star, 0.0)


@pytest.mark.parametrize("spec, words", [
    ("student_laws.Hover", "must name a class as package.module:Class"),
    ("student_laws:", "must name a class"),
    ("no_such_package.laws:Law", "module no_such_package.laws is not importable"),
    ("student_broken:Law", "ModuleNotFoundError: No module named 'nothing_of_that_name'"),
    ("student_laws:Nope", "has no Nope (its classes: ['BadMatrix', 'BadReport', 'Hover'"),
    ("student_laws:not_a_class", "not_a_class is a int, not a class"),
    ("student_laws:Refuses", "Refuses(rig) raised ValueError: Q must be positive"),
    ("student_laws:NoReset", "has no method reset()"),
    ("student_laws:TwoArgs", "TwoArgs.step(x, r) cannot be called as step(x, r, t_ns)"),
    ("student_laws:BadReport", "report() returned dict, not an heli_control.interface.LawReport"),
    ("student_laws:BadMatrix", "report().K='gains' must be a 2-D array"),
])
def test_a_law_that_cannot_be_used_is_refused_saying_what_is_wrong(laws, spec, words):
    with pytest.raises(PluginError) as err:
        load_law(spec, RIG)
    assert words in str(err.value), str(err.value)


def test_of_two_controllers_of_one_run_the_later_refuses_naming_the_earlier():
    """Statuses say which run each controller answers and since when: the one that
    began later refuses (said with the other's name), the earlier flies on; a status of
    its own name, of another run, or of a controller not answering yet is no rival."""
    first, second = safety.OneController("/controller"), safety.OneController("/controller2")
    assert first.follow(7, 100) is None
    assert second.heard("/controller", 7, 100) is None  # not answering a run yet
    assert second.heard("/controller2", 7, 50) is None  # its own status
    why = second.follow(7, 200)
    assert why.startswith("another controller, /controller, answers run 00000007: "
                          "/controller2 refuses to answer it too")
    assert first.heard("/controller2", 7, 200) is None  # the earlier flies on
    assert first.heard("/other", 8, 0) is None  # another run's
    late = safety.OneController("/late")
    assert late.follow(7, 300) is None  # heard nobody yet
    assert "/controller" in late.heard("/controller", 7, 100)
