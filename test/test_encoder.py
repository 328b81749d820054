"""The rig's encoders (heli_plant.encoder), one model for every reader of counts:
counts and angles round-trip to within half a count, the quantization error is
uniform over a count with variance q^2/12 of the rig file's counts, the elevation
encoder reads 0 at the stop where it was zeroed, and the simulator, the Kalman filter
and noise estimation see the same numbers."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from heli_estimator.kalman import measurement_variance
from heli_plant.encoder import Encoder, Encoders
from heli_plant.model import ANGLE_NAMES, load_rig
from heli_plant.plant import SimulatedRig

RIG = load_rig()
RIG_FILE = Path(__file__).resolve().parents[1] / "config" / "helicopter.yaml"


def test_the_encoders_are_the_rig_files():
    counts = yaml.safe_load(RIG_FILE.read_text())["rig"]["counts_per_rev"]
    encoders = Encoders.of_rig(RIG)
    assert list(encoders.counts_per_rev) == counts == [4096, 4096, 8192]
    assert encoders.signs == (1, 1, 1)
    assert encoders.pitch.resolution == 2 * math.pi / 4096  # 1.53 mrad
    assert encoders.travel.resolution == 2 * math.pi / 8192  # 0.77 mrad


@pytest.mark.parametrize("sign", [1, -1])
def test_counts_and_angles_round_trip_to_within_half_a_count(sign):
    e = Encoder(4096, sign, zero=-0.54)
    for n in (-5000, -1024, -1, 0, 1, 1024, 4095, 12345):
        assert e.counts(e.angle(n)) == n
    q = e.resolution
    for a in np.linspace(-4.0, 4.0, 2001):
        assert abs(e.angle(e.counts(a)) - a) <= q / 2 + 1e-12
        assert e.quantize(a) == pytest.approx(e.angle(e.counts(a)), abs=1e-12)
    # A quarter turn is a quarter of the counts, in the encoder's own direction.
    assert e.counts(-0.54 + math.pi / 2) == sign * 1024


def test_the_quantization_variance_is_q_squared_over_12_of_the_rig_files_counts():
    counts = yaml.safe_load(RIG_FILE.read_text())["rig"]["counts_per_rev"]
    encoders = Encoders.of_rig(RIG)
    expected = tuple((2 * math.pi / n) ** 2 / 12 for n in counts)
    assert encoders.quantization_variance() == pytest.approx(expected, rel=1e-15)
    assert encoders.quantization_variance(["travel", "pitch"]) == pytest.approx(
        (expected[2], expected[0]), rel=1e-15)
    # And it is what quantization does: the error over many angles, uniform over a
    # count, has that variance (1 % for 200 000 samples: far beyond chance).
    e = encoders.pitch
    angles = np.random.default_rng(1).uniform(-0.5, 0.5, 200_000)
    error = np.array([e.quantize(a) for a in angles]) - angles
    assert np.max(np.abs(error)) <= e.resolution / 2 + 1e-12
    assert np.var(error) == pytest.approx(e.quantization_variance, rel=0.01)


def _closed_form_variance(noise_std=(0.0, 0.0, 0.0)) -> tuple[float, ...]:
    """(2 pi / counts)^2 / 12 + sigma^2 per angle, from the rig file's counts alone."""
    counts = yaml.safe_load(RIG_FILE.read_text())["rig"]["counts_per_rev"]
    return tuple((2 * math.pi / n) ** 2 / 12 + s ** 2 for n, s in zip(counts, noise_std))


def test_the_kalman_filter_takes_its_default_r_from_the_rig_files_counts():
    std = (4.43e-4, 4.43e-4, 2.21e-4)
    assert tuple(measurement_variance(RIG.params.counts_per_rev, ANGLE_NAMES)) == \
        pytest.approx(_closed_form_variance(), rel=1e-12)
    assert tuple(measurement_variance(RIG.params.counts_per_rev, ANGLE_NAMES, std)) == \
        pytest.approx(_closed_form_variance(std), rel=1e-12)
    assert tuple(measurement_variance(RIG.params.counts_per_rev, ["travel"], std)) == \
        pytest.approx(_closed_form_variance(std)[2:], rel=1e-12)


def test_the_simulated_rig_makes_the_error_its_noise_model_says():
    """A moving angle read by the simulated rig: quantization (uniform over a count,
    q^2/12) plus the white noise_std added after it, independent: the error variance is
    q^2/12 + noise_std^2 per angle, what SimulatedRig.measurement_variance (and the
    Kalman filter's default R) says; 1.5 % on 60 000 samples."""
    from heli_plant.plant import SimulatedRig

    std = (4.43e-4, 4.43e-4, 2.21e-4)
    # Rates held (V_d = 0, V_s balancing gravity): each angle sweeps some 400 counts.
    plant = SimulatedRig(RIG, [-0.3, 0.005, -0.3, 0.005, 0.0, 0.1], noise_std=std, seed=3)
    errors = []
    for _ in range(60_000):
        plant.step(6.6 * math.cos(plant.x[2]) / math.cos(plant.x[0]), 0.0)
        s = plant.sample()
        errors.append(np.array(s.angles) - np.array(s.state)[[0, 2, 4]])
    variance = np.var(np.array(errors), axis=0)
    expected = plant.measurement_variance()
    assert expected == pytest.approx(_closed_form_variance(std), rel=1e-12)
    np.testing.assert_allclose(variance, _closed_form_variance(std), rtol=0.015)


def test_the_elevation_encoder_reads_zero_at_the_stop_where_it_was_zeroed():
    # The bridge's: count 0 is elevation_offset, the bar resting on its lower stop.
    bridge = Encoders.of_rig(RIG)
    assert bridge.angles((0, 0, 0)) == (0.0, RIG.params.elevation_offset, 0.0)
    assert bridge.counts((0.0, RIG.params.elevation_offset, 0.0)) == (0, 0, 0)
    # The simulated rig's: zeroed on its own lower stop, where it comes to rest.
    stop = RIG.params.elevation_limits[0]
    sim = SimulatedRig(RIG, x0=[0.0, 0.0, stop - 0.1, 0.0, 0.0, 0.0])  # put on the stop
    assert sim.encoders.elevation.zero == stop
    assert sim.encoders.elevation.counts(sim.x[2]) == 0
    assert sim.sample().angles == (0.0, stop, 0.0)


def test_the_simulator_quantizes_on_the_encoders_counts():
    sim = SimulatedRig(RIG, x0=[0.1234, 0.0, 0.05, 0.0, 1.0, 0.0])
    stop = RIG.params.elevation_limits[0]
    for angle, e, zero, x in zip(sim.sample().angles, sim.encoders, (0.0, stop, 0.0),
                                 (0.1234, 0.05, 1.0)):
        q = 2 * math.pi / e.counts_per_rev
        assert angle == zero + round((x - zero) / q) * q  # bit for bit


def test_encoders_that_cannot_be_are_refused_by_name():
    with pytest.raises(ValueError, match=r"counts_per_rev=\[4096, 0, 8192\]"):
        Encoders.of([4096, 0, 8192])
    with pytest.raises(ValueError, match=r"counts_per_rev=\[4096, 4096\] must be three"):
        Encoders.of([4096, 4096])
    with pytest.raises(ValueError, match=r"encoder_signs=\[1, 2, 1\] must be three of 1 or -1"):
        Encoders.of_rig(RIG, signs=[1, 2, 1])
    with pytest.raises(ValueError, match="zeros"):
        Encoders.of_rig(RIG, elevation_zero=float("nan"))
    with pytest.raises(ValueError, match="sign=0 must be 1 or -1"):
        Encoder(4096, 0)
    with pytest.raises(ValueError, match="counts_per_rev=4096.5"):
        Encoder(4096.5)
    with pytest.raises(KeyError, match="'yaw' is no encoder"):
        Encoders.of_rig(RIG)["yaw"]
