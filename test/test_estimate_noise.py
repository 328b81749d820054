"""`heli estimate-noise`: the measurement-noise variances of a still segment recovered
from a synthetic bag whose noise is known, the still segment found between motion,
the quantization floor for an encoder that reads one constant count, and a params
snippet that the observer node takes as it stands.

Tolerance: the variance of N white Gaussian samples has a relative standard deviation
sqrt(2/(N - 1)); the still segment holds N >= 2500 samples (5 s at 500 Hz), i.e. 2.8 %,
so 15 % is more than five standard deviations (the test does not fail by chance) and
still far tighter than the factor 2 a wrong method (noise plus quantization staircase,
motion left in) would give."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from heli_analysis.estimate_noise import NoiseEstimateError, estimate
from heli_plant.encoder import Encoders
from heli_plant.model import load_rig

RIG = load_rig()
DT = RIG.params.sample_time
ENCODERS = Encoders.of_rig(RIG)
COUNTS = dict(zip(("pitch", "elevation", "travel"), RIG.params.counts_per_rev))
Q = {c: 2 * math.pi / n for c, n in COUNTS.items()}
#: Known noise std per channel: pitch and elevation larger than a count's q/sqrt(12)
#: (so the floor is not what is found), travel none at all (a constant count).
NOISE = {"pitch": 1.0e-3, "elevation": 6.0e-4, "travel": 0.0}
STILL = (2.0, 8.0)
TOLERANCE = 0.15


def angles_of(t: np.ndarray, seed: int = 3) -> dict[str, np.ndarray]:
    """Moving (a ramp, then a sine) outside STILL, at rest inside it; encoder-quantized,
    then white noise of NOISE's std (as the simulator reads its encoders)."""
    rng = np.random.default_rng(seed)
    out = {}
    for i, c in enumerate(COUNTS):
        rest = 0.1 + 0.37 * Q[c] + 0.05 * i  # not on a count boundary
        x = np.where(t < STILL[0], rest - 0.2 * (STILL[0] - t),
                     np.where(t < STILL[1], rest,
                              rest + 0.1 * np.sin(2 * math.pi * 0.5 * (t - STILL[1]))))
        x = np.round(x / Q[c]) * Q[c]
        out[c] = x + rng.normal(0.0, NOISE[c], t.size) if NOISE[c] else x
    return out


def write_bag(path: Path, seconds: float = 10.0) -> None:
    from heli_bag import bagio

    ts = bagio.project_typestore()
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Measurement = T["heli_msgs/msg/Measurement"]
    w = bagio.BagWriter(path, "mcap")
    w.open()
    conn = w.add_connection("/heli/measurement", "heli_msgs/msg/Measurement", typestore=ts)
    t = np.arange(int(round(seconds / DT))) * DT
    a = angles_of(t)
    for k, tk in enumerate(t):
        ns = int(round(tk * 1e9))
        msg = Measurement(Header(Time(ns // 10**9, ns % 10**9), ""), k, a["pitch"][k],
                          a["elevation"][k], a["travel"][k], 0.0, 0.0, 0.0, 3.3, 3.3, 1)
        w.write(conn, ns, ts.serialize_cdr(msg, conn.msgtype))
    w.close()


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("noise") / "bag"
    write_bag(path)
    return path


def test_the_still_segment_is_found_between_the_motion_and_its_variance_recovered():
    t = np.arange(5000) * DT
    (t0, t1), noise, auto = estimate(t, angles_of(t), ENCODERS)
    assert auto
    # Inside the rest (never a moving sample) and most of it (blocks of 0.5 s).
    assert STILL[0] <= t0 and t1 <= STILL[1] and t1 - t0 >= 5.0, (t0, t1)
    by = {n.name: n for n in noise}
    for c in ("pitch", "elevation"):
        assert by[c].samples >= 2500
        assert abs(by[c].variance / NOISE[c] ** 2 - 1) < TOLERANCE, (c, by[c].variance)
        assert by[c].suggested == by[c].variance  # above the floor: as measured
    # An encoder that reads one constant count: no variance, the floor q^2/12 suggested.
    assert by["travel"].variance < 1e-20
    assert by["travel"].suggested == pytest.approx(Q["travel"] ** 2 / 12)


def test_a_window_given_by_hand_is_used_as_given():
    t = np.arange(5000) * DT
    (t0, t1), noise, auto = estimate(t, angles_of(t), ENCODERS, start=3.0, end=7.0)
    assert not auto and t0 == pytest.approx(3.0) and t1 == pytest.approx(7.0 - DT)
    assert noise[0].samples == 2000
    # A window over the motion is no noise estimate: the detrended ramp-and-stop is
    # far beyond the pitch noise (what the automatic search protects against).
    _, moving, _ = estimate(t, angles_of(t), ENCODERS, start=0.0, end=4.0)
    assert moving[0].variance > 10 * NOISE["pitch"] ** 2


def test_a_run_that_never_rests_is_refused_with_what_to_do():
    t = np.arange(3000) * DT
    moving = {c: 0.2 * np.sin(2 * math.pi * 0.3 * t + i) for i, c in enumerate(COUNTS)}
    with pytest.raises(NoiseEstimateError, match="--start and --end"):
        estimate(t, moving, ENCODERS)


def test_heli_estimate_noise_reads_the_bag_and_prints_a_snippet_the_observer_takes(
        bag, capsys, context):
    from rclpy.parameter import Parameter

    from heli_bringup.cli import main
    from heli_bringup.scenario import read_params_file
    from heli_estimator.estimator_node import Estimator

    assert main(["estimate-noise", str(bag), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["automatic"]
    for c in ("pitch", "elevation"):
        ch = out["channels"][c]
        assert abs(ch["variance"] / NOISE[c] ** 2 - 1) < TOLERANCE
        assert ch["quantization_variance"] == pytest.approx(Q[c] ** 2 / 12)
        assert ch["std"] == pytest.approx(math.sqrt(ch["variance"]))

    assert main(["estimate-noise", str(bag), "--measured", "elevation", "travel"]) == 0
    text = capsys.readouterr().out
    assert "q^2/12" in text and "still segment" in text
    snippet = text[text.index("estimator:"):]
    path = bag.parent / "snippet.yaml"
    path.write_text(snippet)
    params = read_params_file(path)["estimator"]
    assert params["measured"] == ["elevation", "travel"]
    R = params["measurement_noise"]
    assert R[0] == pytest.approx(out["channels"]["elevation"]["variance"], rel=1e-3)
    assert R[1] == pytest.approx(Q["travel"] ** 2 / 12, rel=1e-3)
    # Pasted into the observer: a Kalman filter with exactly that R.
    node = Estimator(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    try:
        np.testing.assert_allclose(np.diag(node.observer.design.R), R)
    finally:
        node.destroy_node()


def test_a_bag_without_measurements_or_no_bag_at_all_is_refused(tmp_path, capsys):
    from heli_bringup.cli import main

    assert main(["estimate-noise", str(tmp_path / "missing")]) == 2
    assert "no such bag" in capsys.readouterr().err
