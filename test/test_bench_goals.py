"""make bench's goals judged from a run's figures: met, missed by how much, or not
measured and why. Speeds are measured in make bench, never asserted here: these
figures are made up."""

import json

import pytest

from heli_bench.goals import GOALS, LOOP, Goal, judge


def test_each_goal_says_met_or_by_how_much_it_missed():
    sections = {LOOP: {"realtime_500hz_deadline_minus_ring_points": -20.9,
                       "realtime_500hz_p99_minus_ring_ms": 0.4,
                       "composed_1000hz_deadline_met_pct": 99.9,
                       "lockstep_part4_samples_per_s": 816.0},
                "heli_bench.offline": {"error": "RuntimeError: heli sim failed: [INFO] x\n"
                                                "Traceback (most recent call last):\n"
                                                "  File x\nAttributeError: no heli sim"}}
    verdicts = {v.goal.figure: v for v in judge(sections)}
    deadlines = verdicts["realtime_500hz_deadline_minus_ring_points"]
    assert deadlines.met is False and deadlines.short_by == pytest.approx(20.4)
    assert "MISSED by 20.4 points" in str(deadlines)
    assert verdicts["realtime_500hz_p99_minus_ring_ms"].met is True
    assert verdicts["realtime_500hz_p99_minus_ring_ms"].short_by == 0.0
    # exactly at the target is met
    assert verdicts["composed_1000hz_deadline_met_pct"].met is True
    lockstep = verdicts["lockstep_part4_samples_per_s"]
    assert lockstep.met is False and lockstep.short_by == pytest.approx(3 * 376 - 816)
    # a figure this run has none of, a section that failed, a section not run
    assert verdicts["realtime_1000hz_deadline_met_pct"].met is None
    assert "no figure realtime_1000hz_deadline_met_pct" in str(
        verdicts["realtime_1000hz_deadline_met_pct"])
    # a section's traceback, told in one line: its first and its last
    assert ("RuntimeError: heli sim failed: [INFO] x ... AttributeError: no heli sim"
            in str(verdicts["offline_part4_realtime_factor"]))
    assert "heli_bench.control not run" in str(verdicts["controller_callback_p99_us"])
    assert len(verdicts) == len(GOALS)
    # the JSON make bench writes
    row = json.loads(json.dumps(deadlines.as_dict()))
    assert row["met"] is False and row["target"] == -0.5 and row["value"] == -20.9


def test_a_figure_that_is_not_a_finite_number_is_not_measured():
    verdicts = judge({LOOP: {"realtime_1000hz_deadline_met_pct": float("nan"),
                             "composed_1000hz_deadline_met_pct": True}})
    by = {v.goal.figure: v for v in verdicts}
    assert by["realtime_1000hz_deadline_met_pct"].met is None
    assert by["composed_1000hz_deadline_met_pct"].met is None


def test_a_goal_with_an_unknown_comparison_is_refused_naming_it():
    with pytest.raises(ValueError, match="op='<' must be"):
        Goal(LOOP, "x", "<", 1.0, "ms", "x")


#: Goals added since bench/results.json was last written (empty once make bench has run
#: again): a goal whose figure no committed run has is never measured.
NOT_YET_IN_THE_COMMITTED_RUN: set[str] = set()


def test_every_goal_names_a_figure_of_the_committed_bench_run():
    """Each goal's figure is one that a real `make bench` wrote (bench/results.json): a
    renamed figure would leave its goal never measured."""
    from pathlib import Path

    results = json.loads((Path(__file__).parents[1] / "bench" / "results.json").read_text())
    missing = [(g.section, g.figure) for g in GOALS
               if g.figure not in results["results"].get(g.section, {})
               and g.figure not in NOT_YET_IN_THE_COMMITTED_RUN]
    assert missing == []


def test_a_missed_loop_goal_says_what_bounds_it_and_a_met_one_does_not():
    missed, met = judge({LOOP: {"realtime_1000hz_deadline_minus_ring_points": -5.0,
                                "composed_1000hz_deadline_minus_ring_points": 0.2}},
                        [g for g in GOALS if g.figure in (
                            "realtime_1000hz_deadline_minus_ring_points",
                            "composed_1000hz_deadline_minus_ring_points")])
    assert "MISSED by 3 points (at 1 kHz a sample has 1 ms" in str(missed)
    assert missed.as_dict()["bound"].startswith("at 1 kHz")
    assert str(met).endswith(": met") and "bound" not in met.as_dict()
