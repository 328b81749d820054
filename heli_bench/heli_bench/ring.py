"""The baseline of every loop figure (make bench, heli doctor): a bare rclpy ring of the
loop's shape, with no work.

Three processes, as the Part IV loop: a source publishes a Measurement on a wall-clock
timer at rate_hz (as the simulator does), a relay answers each with a State (as the
estimator), a second relay answers that with a Voltages (as the controller), and the
source takes it. Same messages, same QoS profiles (heli_common.interfaces), the same
executor in a spin_once loop; no model, no law, no recorder. The source reports the
round trip from its publication of sample k to the arrival of the answer, and the
share answered before sample k+1 is due: the simulator's own deadline figure. What
the heli graph measures beyond this, the graph spends; what this loses, the machine.

    python -m heli_bench.ring source|estimate|control --rate 500 --seconds 8
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

from heli_bringup import processes

TOPICS = ("/heli_ring/measurement", "/heli_ring/state", "/heli_ring/voltages")
WARMUP_S = 3.0
SUMMARY = re.compile(r"loop latency p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
                     r"deadline met ([\d.]+)% of (\d+) samples")


def _spin(executor, stop_at: float) -> None:
    while time.monotonic() < stop_at:
        executor.spin_once(timeout_sec=0.05)


def serve(role: str, rate_hz: float, seconds: float) -> int:
    from heli_common import interfaces
    from heli_common.runtime import PrivateContext
    from heli_common.timing import LatencyHistogram
    from heli_msgs.msg import Measurement, State, Voltages

    ros = PrivateContext()
    node = ros.node(f"ring_{role}")
    executor = ros.executor
    try:
        if role == "estimate":
            out = node.create_publisher(State, TOPICS[1], interfaces.PUBLISH_QOS)
            msg = State()

            def relay_state(m):
                msg.header.stamp, msg.seq = m.header.stamp, m.seq
                out.publish(msg)
            node.create_subscription(Measurement, TOPICS[0], relay_state, interfaces.CONTROL_QOS)
            _spin(executor, time.monotonic() + seconds + 60)
            return 0
        if role == "control":
            out = node.create_publisher(Voltages, TOPICS[2], interfaces.PUBLISH_QOS)
            volts = Voltages()

            def relay_voltages(m):
                volts.header.stamp, volts.seq = m.header.stamp, m.seq
                out.publish(volts)
            node.create_subscription(State, TOPICS[1], relay_voltages, interfaces.CONTROL_QOS)
            _spin(executor, time.monotonic() + seconds + 60)
            return 0
        # the source: waits for both relays, then runs the timer
        pub = node.create_publisher(Measurement, TOPICS[0], interfaces.PUBLISH_QOS)
        sent = [0] * 4096
        latency = LatencyHistogram()
        state = {"seq": -1, "answered": -1, "first": None, "counting": False}
        sample = Measurement()
        clock = node.get_clock()

        def on_answer(m):
            if m.seq > state["answered"] and state["counting"]:
                state["answered"] = m.seq
                if state["first"] is None:
                    state["first"] = m.seq
                latency.add((clock.now().nanoseconds - sent[m.seq % len(sent)]) * 1e-9)
        node.create_subscription(Voltages, TOPICS[2], on_answer, interfaces.CONTROL_QOS)

        def tick():
            state["seq"] += 1
            k = state["seq"]
            sample.seq = k
            sent[k % len(sent)] = clock.now().nanoseconds
            pub.publish(sample)
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 or node.count_publishers(TOPICS[2]) < 1:
            if time.monotonic() > deadline:
                print("ring source: the relays did not appear within 30 s", flush=True)
                return 1
            executor.spin_once(timeout_sec=0.05)
        node.create_timer(1.0 / rate_hz, tick)
        _spin(executor, time.monotonic() + WARMUP_S)
        state["counting"] = True
        first_seq = state["seq"] + 1
        _spin(executor, time.monotonic() + seconds)
        state["counting"] = False
        samples = state["seq"] - max(first_seq, state["first"] or first_seq) + 1
        met = latency.share_below(1.0 / rate_hz) * latency.count
        print(f"ring at {rate_hz:g} Hz: loop latency {latency.summary_ms()}; deadline met "
              f"{100.0 * met / max(samples, 1):.3f}% of {samples} samples "
              f"({samples - latency.count} unanswered)", flush=True)
        return 0
    finally:
        ros.close()


def measure(rate_hz: float = 500.0, seconds: float = 8.0,
            cpus: dict[str, set[int]] | None = None, rt: int | None = None,
            tag: str | None = None) -> dict:
    """The ring at rate_hz: {ring_<rate>hz_deadline_met_pct, _latency_p50_ms, ...}
    (prefixed `tag` if given); rt: its three processes at SCHED_FIFO rt with memory
    locked, as `heli up --rt` runs the loop's nodes."""
    cpus = cpus or {}
    args = ["--rate", str(rate_hz), "--seconds", str(seconds)]
    env = None
    if rt is not None:
        from heli_common.priority import RT_ENV

        env = dict(os.environ, **{RT_ENV: str(rt)})
    procs = []
    try:
        for role in ("estimate", "control", "source"):
            argv = processes.python_module_argv("heli_bench.ring", role, *args)
            procs.append(processes.start(f"ring_{role}", argv, cpus=cpus.get(role), env=env))
        source = procs[-1]
        try:
            source.popen.wait(timeout=seconds + WARMUP_S + 60)
        except Exception:
            pass
        m = SUMMARY.search(source.output())
        if not m:
            raise RuntimeError(f"ring source said:\n{source.output()}")
    finally:
        processes.stop(procs, grace=3.0)
    refused = [ln for p in procs for ln in p.lines if "--rt:" in ln and "refused" in ln]
    tag = tag or f"ring_{rate_hz:g}hz"
    return {**({f"{tag}_rt_refused": refused[0]} if refused else {}),
            f"{tag}_latency_p50_ms": float(m.group(1)),
            f"{tag}_latency_p99_ms": float(m.group(2)),
            f"{tag}_latency_max_ms": float(m.group(3)),
            f"{tag}_deadline_met_pct": float(m.group(4))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m heli_bench.ring",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("source", "estimate", "control"))
    parser.add_argument("--rate", type=float, default=500.0)
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from heli_common.priority import scheduling_from_environment

    for line in scheduling_from_environment():  # as heli_common.entry does for a node
        print(line, file=sys.stderr, flush=True)
    return serve(args.role, args.rate, args.seconds)


if __name__ == "__main__":
    sys.exit(main())
