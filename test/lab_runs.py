"""Simulated lab runs written as bags, in-process and in a second or two: the simulated
rig (heli_plant.plant.SimulatedRig, with its quantization and seeded noise) flown by
the course's elevation PID and a pitch PD on the measured angles and filtered rates,
through scripted references; the bag holds what the recorder would record of it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_plant.model import Rig
from heli_plant.plant import SimulatedRig

#: The run id of the bags written here.
RUN = 1

#: Reference segments (start s, elevation rad, pitch rad), each held until the next.
#: Hover, an elevation step up and back, pitch steps either way (the travel answers).
EXCITING = ((0.0, 0.0, 0.0), (4.0, 0.15, 0.0), (7.0, 0.0, 0.0), (10.0, 0.0, 0.12),
            (13.0, 0.0, -0.12), (16.0, 0.0, 0.0))
#: The rig held level, nothing asked of it: a hover only.
HOVER = ((0.0, 0.0, 0.0),)
#: The noise of the Part IV scenarios (sim.noise_std, rad): one encoder quantum's worth.
LAB_NOISE = (0.000443, 0.000443, 0.000221)


@dataclass
class Flight:
    """What the bag records, per sample k: the rig's sample (measurement and truth),
    the voltages answering it, and the reference segments."""

    rig: Rig
    samples: list
    answers: list[tuple[float, float]]
    segments: Sequence[tuple[float, float, float]]
    gains: dict[str, float]


def fly(rig: Rig, duration: float, segments=EXCITING, noise_std=LAB_NOISE, seed: int = 1,
        believed_v_s0: float = 6.6, x0=(0.0,) * 6) -> Flight:
    """The rig flown for `duration` s: V_s = believed_v_s0 + PID(e_c - e) (the course's
    K_ep = 15, K_ei = 5, K_ed = 12), V_d = K_pp (p_c - p) - K_pd p_dot (w0 = 2.5, zeta = 1
    for the lab's K1), on the measured angles and rates."""
    k_ep, k_ei, k_ed = 15.0, 5.0, 12.0
    K1 = 0.600551
    k_pp, k_pd = 2.5**2 / K1, 2 * 2.5 / K1
    plant = SimulatedRig(rig, x0=x0, noise_std=noise_std, seed=seed)
    dt = plant.dt
    samples, answers = [], []
    integral = 0.0
    for k in range(int(round(duration / dt)) + 1):
        s = plant.sample()
        samples.append(s)
        t = k * dt
        e_c, p_c = next((e, p) for t0, e, p in reversed(segments) if t >= t0 - 1e-12)
        err = e_c - s.angles[1]
        integral += err * dt
        v_s = believed_v_s0 + k_ep * err + k_ei * integral - k_ed * s.rates[1]
        v_d = k_pp * (p_c - s.angles[0]) - k_pd * s.rates[0]
        answers.append((v_s, v_d))
        plant.step(v_s, v_d)
    return Flight(rig, samples, answers, segments,
                  {"k_pp": k_pp, "k_pd": k_pd, "k_ep": k_ep, "k_ei": k_ei, "k_ed": k_ed,
                   "v_s_star": believed_v_s0})


def write_bag(path: Path, flight: Flight, *, truth: bool = True, estimator: bool = False,
              measurement: bool = True) -> Path:
    """The flight as a bag (MCAP): measurement, truth, voltages, the reference at each
    segment's start, the controller's status (and an estimator's, if asked: the truth
    plus 0.001 rad on pitch as its estimate)."""
    from heli_bag import bagio

    ts = bagio.project_typestore()
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Matrix = T["heli_msgs/msg/Matrix"]

    def hdr(t):
        ns = int(round(t * 1e9))
        return Header(Time(ns // 10**9, ns % 10**9), "")

    def mat(a):
        a = np.atleast_2d(np.asarray(a, float))
        return Matrix(a.shape[0], a.shape[1], a.ravel())

    topics = [("/heli/voltages", "heli_msgs/msg/Voltages"),
              ("/heli/reference", "heli_msgs/msg/Reference"),
              ("/heli/controller/status", "heli_msgs/msg/ControllerStatus")]
    if measurement:
        topics.append(("/heli/measurement", "heli_msgs/msg/Measurement"))
    if truth:
        topics.append(("/heli/state_true", "heli_msgs/msg/State"))
    if estimator:
        topics += [("/heli/state_estimate", "heli_msgs/msg/State"),
                   ("/heli/estimator/status", "heli_msgs/msg/EstimatorStatus")]
    w = bagio.BagWriter(path, "mcap")
    w.open()
    conn = {topic: w.add_connection(topic, typ, typestore=ts) for topic, typ in topics}

    def put(topic, t, msg):
        if topic in conn:
            w.write(conn[topic], int(round(t * 1e9)) + 1,
                    ts.serialize_cdr(msg, conn[topic].msgtype))

    g = flight.gains
    wn = math.sqrt(flight.rig.K1 * g["k_pp"])
    put("/heli/controller/status", 0.0, T["heli_msgs/msg/ControllerStatus"](
        hdr(0.0), "pd", "measurement", mat(np.zeros((0, 0))), mat(np.zeros((0, 0))),
        mat(np.zeros((0, 0))), mat(np.zeros((0, 0))), np.array([-wn, -wn]), np.zeros(2), 2,
        g["k_pp"], g["k_pd"], math.nan, math.nan, g["k_ep"], g["k_ei"], g["k_ed"],
        g["v_s_star"], "none", RUN, "controller", T["builtin_interfaces/msg/Time"](0, 0)))
    if estimator:
        put("/heli/estimator/status", 0.0, T["heli_msgs/msg/EstimatorStatus"](
            hdr(0.0), "luenberger", ["pitch", "elevation", "travel"],
            mat(np.arange(18.0).reshape(6, 3)), np.array([-20.0, -21.0, -22.0, -23.0, -24.0,
                                                          -25.0]),
            np.zeros(6), 6, [], mat(np.zeros((0, 0))), mat(np.zeros((0, 0)))))
    for t0, e_c, p_c in flight.segments:
        put("/heli/reference", t0, T["heli_msgs/msg/Reference"](hdr(t0), p_c, 0.0, 0.0, e_c, RUN))
    State = T["heli_msgs/msg/State"]
    for s, (v_s, v_d) in zip(flight.samples, flight.answers):
        t = s.t
        put("/heli/measurement", t, T["heli_msgs/msg/Measurement"](
            hdr(t), s.seq, *s.angles, *s.rates, s.v_f, s.v_b, RUN))
        put("/heli/state_true", t, State(hdr(t), s.seq, *s.state, RUN))
        if estimator:
            x = list(s.state)
            x[0] += 0.001
            put("/heli/state_estimate", t, State(hdr(t), s.seq, *x, RUN))
        put("/heli/voltages", t, T["heli_msgs/msg/Voltages"](hdr(t), s.seq, v_s, v_d, RUN,
                                                                 "/controller"))
    w.close()
    return path
