"""The loop from the rig back to the design, closed on the emulated board: a rig that
hovers at 10 % more than its rig file says flies part3_lqr_integral, `heli identify`
measures its hover voltage from the recording, the overlay goes to `heli design` and
to the next flight, and that flight's steps come nearer what its design predicts
than the first flight's came to its own. docs/real-rig.md's worked example, with its
profile cut to 11 s (both steps and their returns kept)."""

from __future__ import annotations

import json
import math
import os
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from heli_analysis import metrics
from heli_analysis.analyze import load_run
from heli_bringup.rig import load_rig_file
from heli_common.scenario import load_scenario
from heli_offline import engine, graph
from heli_plant.model import load_rig

import graph as test_graph

ROOT = Path(__file__).resolve().parents[1]
#: The profile the test cuts the scenario's to (both steps and their returns kept).
PROFILE = ["elevation_rate step 1.0 3.0 0.5", "pitch step 5.0 8.0 0.2"]
DURATION = 11.0
#: (reference, from s, to s, from, to): the profile's steps, each held until the next.
SEGMENTS = (("elevation_rate", 1.0, 3.0, 0.0, 0.5), ("elevation_rate", 3.0, 5.0, 0.5, 0.0),
            ("pitch", 5.0, 8.0, 0.0, 0.2), ("pitch", 8.0, DURATION, 0.2, 0.0))
CUT = f" --duration {DURATION:g} -p " + shlex.quote(
    "reference.profile:=[" + ", ".join(f"'{p}'" for p in PROFILE) + "]")


def worked_example() -> str:
    """The first bash block under docs/real-rig.md's worked example, each `heli up` cut
    to the test's profile and duration."""
    text = (ROOT / "docs" / "real-rig.md").read_text()
    section = text.split("## The loop closed: a worked example", 1)[1]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return "".join(line + CUT + "\n" if line.startswith("heli up ") else line + "\n"
                   for line in block.splitlines())


def _heli(*args, cwd=None, timeout=180, shell=False):
    command = args[0] if shell else ["heli", *args]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, env=dict(os.environ),
                            cwd=cwd, shell=shell, executable="/bin/bash" if shell else None)
    code, out = test_graph.finish(proc, timeout, str(args[0]))
    assert code == 0, f"{args}:\n{out}"
    return out


def steps_of(t, signals: dict) -> list[metrics.Step]:
    """The metrics of each of SEGMENTS' steps, t in s from the run's first sample."""
    out = []
    for name, t0, t1, r0, r1 in SEGMENTS:
        k0, k1 = np.searchsorted(t, [t0, t1])
        out.append(metrics.step_metrics(t, signals[name], r0, r1, int(k0), int(k1)))
    return out


def predicted(rig: Path, x0) -> list[metrics.Step]:
    """The steps the design promises: the scenario's controller designed on rig, flying
    rig's model (offline), from the flight's first measured state. The model's lower
    elevation stop is put where the emulated board has it, at the encoder's zero
    (elevation_offset): the flight takes off from there."""
    model = rig.with_name(rig.stem + "_model.yaml")
    upper = load_rig(rig).params.elevation_limits_deg[1]
    model.write_text(f"base: {rig}\nrig: {{elevation_limits_deg: "
                     f"[{math.degrees(x0[2])}, {upper}]}}\n")
    changes = {"sim": {"rig_file": str(model), "initial_state": list(x0)},
               "controller": {"rig_file": str(rig)}, "reference": {"profile": PROFILE}}
    flight = engine.fly(graph.build(load_scenario("part3_lqr_integral"), DURATION, changes))
    t = (np.asarray(flight.t_ns) - flight.t_ns[0]) * 1e-9
    m = np.asarray(flight.measured)
    return steps_of(t, {"pitch": m[:, 0], "elevation_rate": m[:, 4]})


def flown(bag: Path):
    run = load_run(bag)
    t = run.t - run.t[0]
    x0 = [float(run.measured[n][0]) for n in ("pitch", "pitch_rate", "elevation",
                                              "elevation_rate", "travel", "travel_rate")]
    return steps_of(t, run.measured), x0, run


def distance(a: list[metrics.Step], b: list[metrics.Step]) -> float:
    """How far two flights' steps are apart: per step, the rise-time difference in s,
    the overshoot difference in % over 100 and the final-value difference over the
    step's size, summed."""
    total = 0.0
    for x, y in zip(a, b):
        size = abs(x.r_to - x.r_from)
        total += (abs(x.rise_time - y.rise_time) + abs(x.overshoot_pct - y.overshoot_pct) / 100
                  + abs(x.y_final - y.y_final) / size)
    return total


def test_identify_design_and_fly_again_brings_the_steps_nearer_the_design(tmp_path):
    (tmp_path / "config").symlink_to(ROOT / "config")
    log = _heli("set -e\n" + worked_example(), cwd=tmp_path, timeout=420, shell=True)
    rig, overlay = tmp_path / "rig3.yaml", tmp_path / "rig3_identified.yaml"
    true_v_s0 = load_rig_file(rig).hardware["emulated.v_s0"]
    assert "V_s0" in log and "K1" in log  # heli identify's table, heli design's gains
    identified = load_rig(overlay).params.v_s0
    assert identified == pytest.approx(true_v_s0, rel=0.02), log
    assert load_rig_file(overlay).hardware == load_rig_file(rig).hardware  # the same rig

    design = tmp_path / "design3.yaml"
    redesigned = json.loads(_heli("design", str(design), "--json"))
    design.write_text(design.read_text().replace(str(overlay), str(rig)))
    first_design = json.loads(_heli("design", str(design), "--json"))
    assert redesigned["rig"]["K_f"] < first_design["rig"]["K_f"]  # weaker motors than believed
    assert redesigned["controller"]["K"] != first_design["controller"]["K"]

    first, x1, _ = flown(tmp_path / "runs" / "loop1")
    second, x2, run2 = flown(tmp_path / "runs" / "loop2")
    assert run2.controller[-1].mode == "lqr_integral"
    promised_first, promised_second = predicted(rig, x1), predicted(overlay, x2)
    before, after = distance(first, promised_first), distance(second, promised_second)
    assert after < before, (before, after, first, second)
    # the rate the elevation climbs at, most of all, as the design said it would
    held = [abs(f[0].y_final - p[0].y_final) for f, p in ((first, promised_first),
                                                           (second, promised_second))]
    assert held[1] < 0.5 * held[0], held
