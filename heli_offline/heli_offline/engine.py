"""The offline engine: a lockstep run of a scenario's nodes in one Python loop, no
middleware, calling the plain objects the nodes call in the order the lockstep graph
runs them (docs/time.md). Per sample k:

1. the simulator's sample k (measurement and truth, stamped t_k);
2. the scripted reference's samples due by t_k (stamped up to t_k + lead) into the
   controller's schedule: the controller holds them all before it answers k;
3. the estimator's estimate of k (from the measured angles and the voltages applied);
4. the controller's answer to k: the law on the measurement, or on the estimate, with
   the reference in force at t_k;
5. the lockstep rule takes the answer and integrates to k+1, until the last sample.

So the run is the lockstep graph's, message for message: heli_offline.bag writes what
its recorder would.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from heli_control.interface import LawReport
from heli_estimator.interface import EstimatorReport
from heli_offline.graph import OFFLINE_RUN_ID, Graph, seconds_to_ns

#: The estimate the estimator node publishes when its estimator gave none.
NO_ESTIMATE = (math.nan,) * 6
#: How often (samples) the progress callback hears of the run.
PROGRESS_EVERY = 500


@dataclass
class Flight:
    """What a run published, per sample k = 0 .. last.

    The stamps t_k (ns), the measurement (angles, rates, v_f, v_b), the true state, the
    estimate (None: no estimator), the voltages answering k, the references as sent ((sent
    at, stamp, (pitch, elevation_rate, travel_rate, elevation))), whether the answer was
    clipped (saturated) or given by the safety wrapper (fallback), the law's demand before
    clipping (V_s, V_d; None for a law that does not say), the status reports, and the
    loop's wall time (s)."""

    graph: Graph
    t_ns: list[int]
    measured: list[tuple[float, ...]]
    truth: list[tuple[float, ...]]
    estimates: list[tuple[float, ...]] | None
    voltages: list[tuple[float, float]]
    references: list[tuple[int, int, tuple[float, float, float, float]]]
    saturated: list[bool]
    fallback: list[bool]
    demand: list[tuple[float, float]] | None
    controller_status: LawReport
    estimator_status: EstimatorReport | None
    wall_s: float

    @property
    def samples(self) -> int:
        return len(self.t_ns)

    @property
    def sim_s(self) -> float:
        return (self.t_ns[-1] - self.t_ns[0]) * 1e-9 if self.t_ns else 0.0


def fly(graph: Graph, progress: Callable[[int, int], None] | None = None) -> Flight:
    """The run of graph; progress(done, total) every PROGRESS_EVERY samples, if given."""
    plant = graph.plant
    rig = plant.rig
    loop = plant.loop(lambda: None)  # the loop's publication is this function's next turn
    ctl, est, stream = graph.controller, graph.estimator, graph.stream
    controller = "/" + ctl.name  # its node's name, on each Voltages
    total = plant.last_seq + 1
    t_list, measured, truth = [], [], []
    estimates = [] if est is not None else None
    voltages = []
    references = []
    saturated = []
    fallback = []
    guard = ctl.guard
    asks = hasattr(guard.law, "demand")
    demand = [] if asks else None
    on_estimate = ctl.state_source == "estimate"
    schedule = ctl.references
    age = ctl.reference_age
    law = ctl.guard.step
    watch = ctl.watch if on_estimate else None
    estimate = est.guard.step if est is not None else None
    controller_status = ctl.report
    estimator_status = est.report if est is not None else None
    # The controller's and estimator's states are empty at the start: as after reset().
    t0 = time.perf_counter()
    loop.start()
    while True:
        s = rig.sample()
        seq = s.seq
        t_ns = seconds_to_ns(s.t)
        t_list.append(t_ns)
        a, r = s.angles, s.rates
        measured.append(a + r + (s.v_f, s.v_b))
        truth.append(s.state)
        if stream is not None:
            for stamp, values in stream.due(t_ns):
                ref = (values["pitch"], values["elevation_rate"], values["travel_rate"],
                       values["elevation"])
                references.append((t_ns, stamp, ref))
                schedule.add(stamp, ref)
        if estimate is not None:
            x = estimate(seq, a, s.v_f, s.v_b)
            x = NO_ESTIMATE if x is None else tuple(x.tolist())
            estimates.append(x)
        if on_estimate:
            if watch.on_measurement(seq, t_ns):
                raise AssertionError("an estimate fell behind in lockstep")
            watch.on_estimate(t_ns)
            state = x
        else:
            state = (a[0], r[0], a[1], r[1], a[2], r[2])
        r = age.check(schedule.at(t_ns), schedule.in_force_ns, t_ns, state)
        v_s, v_d = law(state, r, t_ns)
        voltages.append((v_s, v_d))
        saturated.append(guard.saturated)
        fallback.append(guard.failing)
        if asks:
            demand.append(guard.law.demand)
        loop.answer(seq, OFFLINE_RUN_ID, v_s, v_d, controller)
        if loop.holding:
            break
        if progress is not None and seq % PROGRESS_EVERY == 0:
            progress(seq, total)
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(len(t_list), total)
    return Flight(graph, t_list, measured, truth, estimates, voltages, references,
                  saturated, fallback, demand, controller_status, estimator_status, wall)
