"""A lab part's spec: its scenario and the upper bounds a design must keep.

Read from config/specs/<part>.yaml and checked before anything flies. Every bound is "at
most", in the metric's unit:
- per reference step (`steps`, the step of `reference` at `at` s): `rise_time` (s),
  `overshoot_pct` (%), `settling_time` (s, 2 % band), `steady_state_error` (|r - y_final|),
  and for an elevation-rate step `sink_back` (rad the elevation sinks after its peak once
  the step has ended);
- per run (`run`): `saturated_s` (s a motor was at +-v_max), `time_on_stop_s` (s on a stop
  once the rig left the one it started on), `fallback_s` (s answered by the safety wrapper's
  held or safe output);
- with an estimator (`estimation`): `rms` per state of estimate - truth, from `after` s on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_plant.model import STATE_NAMES

#: The reference fields a step can be of (heli_msgs/Reference), each answered by the
#: true state of the same name.
REFERENCE_FIELDS = ("pitch", "elevation_rate", "travel_rate", "elevation")
#: Bounds of a step, and what each bounds.
STEP_BOUNDS = {"rise_time": "s from 10 % to 90 % of the step",
               "overshoot_pct": "% of the step beyond its final value",
               "settling_time": "s from the step until within 2 % of the final value",
               "steady_state_error": "|reference - final value|",
               "sink_back": "rad the elevation sinks after its peak once the step ended"}
#: Bounds of the whole run.
RUN_BOUNDS = {"saturated_s": "s a motor was at +-v_max",
              "time_on_stop_s": "s on a stop after leaving the one it started on",
              "fallback_s": "s answered by the safety wrapper's held or 0 V output"}
TOP_KEYS = ("scenario", "part", "duration", "steps", "run", "estimation")


class SpecError(ValueError):
    """A spec that cannot be used; the message names the file, the key and what is right."""


@dataclass(frozen=True)
class StepSpec:
    """The bounds on the response to the step of `reference` at `at` s."""

    reference: str
    at: float
    bounds: dict[str, float]


@dataclass(frozen=True)
class Spec:
    """A lab part's spec: its scenario, optional duration, and its bounds."""

    path: Path
    scenario: str
    part: str
    duration: float | None
    steps: tuple[StepSpec, ...]
    run: dict[str, float]
    estimation_after: float | None = None
    estimation: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.stem


def spec_dirs() -> list[Path]:
    """Return where spec names are looked up: each scenario directory's specs/, then the share."""
    from heli_common.scenario import config_dirs

    dirs = [d / "specs" for d in config_dirs()]
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("heli_grade")) / "specs")
    except Exception:  # not installed: the source tree's config/specs above
        pass
    return dirs


def find_spec(name_or_path: str) -> Path:
    """The spec file of a name (part3_lqr_integral) or a path."""
    from heli_common.scenario import find_named_file

    return find_named_file(name_or_path, spec_dirs(), "spec", SpecError)


def load_spec(name_or_path: str) -> Spec:
    """The spec of a name or file, every key and bound checked (SpecError)."""
    import yaml

    path = find_spec(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise SpecError(f"{path}: cannot read it as YAML ({' '.join(str(err).split())})"
                        ) from None
    if not isinstance(data, dict):
        raise SpecError(f"{path}: a spec is a mapping with keys {list(TOP_KEYS)}")
    _known(path, "", data, TOP_KEYS)
    scenario = data.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise SpecError(f"{path}: scenario={scenario!r} must name the scenario flown "
                        "(e.g. part3_lqr_integral)")
    duration = data.get("duration")
    if duration is not None:
        duration = _bound(path, "duration", duration)
    steps = data.get("steps") or []
    if not isinstance(steps, list):
        raise SpecError(f"{path}: steps must be a list of mappings "
                        "{reference: ..., at: ..., <bound>: ...}")
    step_specs = tuple(_step(path, i, s) for i, s in enumerate(steps))
    run = data.get("run") or {}
    if not isinstance(run, dict):
        raise SpecError(f"{path}: run must be a mapping of {list(RUN_BOUNDS)}")
    _known(path, "run.", run, tuple(RUN_BOUNDS))
    run_bounds = {k: _bound(path, f"run.{k}", v) for k, v in run.items()}
    after, rms = None, {}
    est = data.get("estimation")
    if est is not None:
        if not isinstance(est, dict):
            raise SpecError(f"{path}: estimation must be a mapping {{after: s, rms: "
                            "{state: bound}}")
        _known(path, "estimation.", est, ("after", "rms"))
        after = _bound(path, "estimation.after", est.get("after", 0.0))
        rms_values = est.get("rms") or {}
        if not isinstance(rms_values, dict) or not rms_values:
            raise SpecError(f"{path}: estimation.rms must map states {list(STATE_NAMES)} to "
                            "bounds")
        _known(path, "estimation.rms.", rms_values, STATE_NAMES)
        rms = {k: _bound(path, f"estimation.rms.{k}", v) for k, v in rms_values.items()}
    if not (step_specs or run_bounds or rms):
        raise SpecError(f"{path}: no bounds: give steps, run or estimation")
    return Spec(path, scenario, str(data.get("part", "")), duration, step_specs, run_bounds,
                after, rms)


def _step(path: Path, i: int, s: Any) -> StepSpec:
    where = f"steps[{i}]"
    if not isinstance(s, dict):
        raise SpecError(f"{path}: {where} must be a mapping {{reference: ..., at: ..., "
                        "<bound>: ...}")
    _known(path, f"{where}.", s, ("reference", "at", *STEP_BOUNDS))
    reference = s.get("reference")
    if reference not in REFERENCE_FIELDS:
        raise SpecError(f"{path}: {where}.reference={reference!r} must be one of "
                        f"{list(REFERENCE_FIELDS)}")
    at = _bound(path, f"{where}.at", s.get("at"))
    bounds = {k: _bound(path, f"{where}.{k}", v) for k, v in s.items() if k in STEP_BOUNDS}
    if not bounds:
        raise SpecError(f"{path}: {where} has no bound; give any of {list(STEP_BOUNDS)}")
    if "sink_back" in bounds and reference != "elevation_rate":
        raise SpecError(f"{path}: {where}.sink_back bounds an elevation_rate step, not a "
                        f"{reference} step")
    return StepSpec(reference, at, bounds)


def _known(path: Path, prefix: str, mapping: dict, allowed: tuple[str, ...]) -> None:
    unknown = [k for k in mapping if k not in allowed]
    if unknown:
        raise SpecError(f"{path}: unknown key {prefix}{unknown[0]}; known: {list(allowed)}")


def _bound(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise SpecError(f"{path}: {key}={value!r} must be a finite number >= 0")
    return float(value)
