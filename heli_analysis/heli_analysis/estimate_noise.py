"""`heli estimate-noise`: each encoder's noise variance from a still segment of a run.

For the Kalman filter's `measurement_noise`. On a still rig the measured angle is the
constant true angle plus the sensor's error: each channel is detrended (a least-squares line
removed, so a slow drift of the rig or its zero is not noise) and the residual's variance is
the noise variance, printed with the quantization floor q^2/12 and as a params snippet. The
segment is the --start/--end window (s from the first measurement), or found: the longest
run of BLOCK-second blocks in which every channel is still, i.e. its fitted line moves less
than two counts plus one residual std and its residual is white (lag-1 autocorrelation below
MAX_AUTOCORRELATION; motion left in a block is smooth, autocorrelation near 1).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_plant.encoder import Encoders
from heli_plant.model import ANGLE_NAMES

#: Seconds per block of the still-segment search.
BLOCK = 0.5
#: A still segment has at least this many blocks.
MIN_BLOCKS = 2
#: Lag-1 autocorrelation of a block's detrended residual above this: the rig moves.
MAX_AUTOCORRELATION = 0.5
#: A block's fitted line may move this many counts (plus one residual std).
MAX_DRIFT_COUNTS = 2.0


class NoiseEstimateError(ValueError):
    """No segment to estimate from; the message says what to give."""


@dataclass(frozen=True)
class ChannelNoise:
    name: str
    variance: float
    std: float
    quantization_variance: float  # q^2/12
    samples: int

    @property
    def suggested(self) -> float:
        """The variance to suggest: not below q^2/12, as a still encoder may read one count."""
        return max(self.variance, self.quantization_variance)

    def as_dict(self) -> dict:
        return {"variance": self.variance, "std": self.std,
                "quantization_variance": self.quantization_variance,
                "ratio_to_quantization": self.variance / self.quantization_variance,
                "suggested": self.suggested, "samples": self.samples}


def detrend(y: np.ndarray) -> np.ndarray:
    """y minus its least-squares line over the sample index."""
    y = np.asarray(y, dtype=float)
    k = np.arange(y.size, dtype=float)
    if y.size < 3:
        return y - y.mean()
    slope, offset = np.polyfit(k, y, 1)
    return y - (slope * k + offset)


def _block_is_still(y: np.ndarray, q: float) -> bool:
    k = np.arange(y.size, dtype=float)
    slope, offset = np.polyfit(k, y, 1)
    r = y - (slope * k + offset)
    std = float(np.std(r))
    if abs(slope) * y.size > MAX_DRIFT_COUNTS * q + std:
        return False
    energy = float(np.dot(r, r))
    if energy <= (1e-6 * q) ** 2 * y.size:
        return True  # one constant count: as still as an encoder can say
    return float(np.dot(r[:-1], r[1:])) / energy < MAX_AUTOCORRELATION


def find_still_segment(t: np.ndarray, angles: dict[str, np.ndarray],
                       resolution: dict[str, float], block: float = BLOCK
                       ) -> tuple[int, int]:
    """[i0, i1) sample indices of the longest run of blocks still in every channel."""
    if t.size < 2:
        raise NoiseEstimateError("the bag has fewer than two measurements")
    dt = float(np.median(np.diff(t)))
    n = max(8, int(round(block / dt)))
    blocks = t.size // n
    still = [all(_block_is_still(angles[c][b * n:(b + 1) * n], resolution[c]) for c in angles)
             for b in range(blocks)]
    best, start = (0, 0), None
    for b, s in enumerate(still + [False]):
        if s and start is None:
            start = b
        elif not s and start is not None:
            if b - start > best[1] - best[0]:
                best = (start, b)
            start = None
    if best[1] - best[0] < MIN_BLOCKS:
        raise NoiseEstimateError(
            f"no still segment of at least {MIN_BLOCKS * block:g} s found in "
            f"{t[-1] - t[0]:.3g} s of measurements (every channel must rest); record the rig "
            "at rest (e.g. on its lower stop, motors off) or give --start and --end")
    return best[0] * n, best[1] * n


def estimate(t: np.ndarray, angles: dict[str, np.ndarray], encoders: Encoders,
             start: float | None = None, end: float | None = None
             ) -> tuple[tuple[float, float], list[ChannelNoise], bool]:
    """Return ((t_start, t_end), per-channel noise, found automatically) of a run."""
    t = np.asarray(t, dtype=float)
    rel = t - t[0]
    resolution = {c: encoders[c].resolution for c in angles}
    auto = start is None and end is None
    if auto:
        i0, i1 = find_still_segment(rel, angles, resolution)
    else:
        lo = 0.0 if start is None else float(start)
        hi = float(rel[-1]) + 1.0 if end is None else float(end)
        if not hi > lo:
            raise NoiseEstimateError(f"--start {lo:g} must be before --end {hi:g}")
        inside = np.flatnonzero((rel >= lo) & (rel < hi))
        if inside.size < 10:
            raise NoiseEstimateError(
                f"[{lo:g}, {hi:g}) s holds {inside.size} measurements (the bag has "
                f"{rel[-1]:.3g} s); need at least 10")
        i0, i1 = int(inside[0]), int(inside[-1]) + 1
    out = []
    for c, y in angles.items():
        r = detrend(y[i0:i1])
        var = float(np.sum(r ** 2) / max(1, r.size - 2))  # two parameters fitted
        out.append(ChannelNoise(c, var, math.sqrt(var), encoders[c].quantization_variance,
                                r.size))
    return (float(rel[i0]), float(rel[i1 - 1])), out, auto


def snippet(noise: list[ChannelNoise], measured: list[str]) -> str:
    by = {n.name: n for n in noise}
    values = ", ".join(f"{by[m].suggested:.4g}" for m in measured)
    return ("estimator:\n  ros__parameters:\n    method: kalman\n"
            f"    measured: [{', '.join(measured)}]\n"
            f"    measurement_noise: [{values}]   # rad^2, from heli estimate-noise")


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap / .db3 file) with /heli/measurement")
    parser.add_argument("--start", type=float, metavar="S",
                        help="still segment start, s from the first measurement")
    parser.add_argument("--end", type=float, metavar="S",
                        help="still segment end, s from the first measurement")
    parser.add_argument("--measured", nargs="+", choices=ANGLE_NAMES, default=list(ANGLE_NAMES),
                        help="channels of the snippet, in the observer's order "
                        "(default: pitch elevation travel)")
    parser.add_argument("--rig-file", metavar="YAML",
                        help="rig file for counts_per_rev (default: the installed one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from heli_analysis import analyze
    from heli_bag import bagio
    from heli_plant.model import RigConfigError, load_rig

    try:
        encoders = Encoders.of_rig(load_rig(args.rig_file))
        bag = analyze.load_run(args.bag)
        if bag.t is None or analyze.MEASUREMENT not in bag.topics:
            raise NoiseEstimateError(f"{args.bag}: no {analyze.MEASUREMENT} messages")
        angles = {c: bag.measured[c] for c in ANGLE_NAMES}
        (t0, t1), noise, auto = estimate(bag.t, angles, encoders, args.start, args.end)
    except (NoiseEstimateError, bagio.BagError, RigConfigError, FileNotFoundError) as err:
        print(f"heli estimate-noise: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"bag": str(Path(args.bag)), "segment": [t0, t1], "automatic": auto,
                          "channels": {n.name: n.as_dict() for n in noise},
                          "measurement_noise": [
                              {n.name: n for n in noise}[m].suggested for m in args.measured],
                          "measured": list(args.measured)}, indent=2))
        return 0
    print(f"still segment {t0:.3f} .. {t1:.3f} s from the first measurement "
          f"({noise[0].samples} samples, {'found' if auto else 'given'})")
    print(f"{'channel':10s} {'variance rad^2':>15s} {'std rad':>11s} {'q^2/12 rad^2':>13s} "
          f"{'var/(q^2/12)':>12s}")
    for n in noise:
        print(f"{n.name:10s} {n.variance:15.4g} {n.std:11.4g} {n.quantization_variance:13.4g} "
              f"{n.variance / n.quantization_variance:12.3g}")
    low = [n.name for n in noise if n.variance < n.quantization_variance]
    if low:
        print(f"({', '.join(low)}: below q^2/12; the snippet keeps the quantization floor)")
    print("\n" + snippet(noise, list(args.measured)))
    return 0
