"""`heli analyze`: the lab's figures and step metrics of a recorded run, without ROS.

The bag is read with rosbags and the type definitions it carries. Figures (PNG), each drawn
when the bag has its topics:
- references.png: each reference in use with the response it asks for;
- compare.png (--compare): both runs' responses on shared axes;
- estimates.png: estimate vs measurement per state, and the truth where the bag has it;
- voltages.png: motor voltages applied (after saturation) and commanded, limits marked;
- poles.png: the controller's closed-loop poles and the observer poles, from the status;
- compare_sim.png (--compare-sim): the run's scenario flown offline beside the run's
  measurement per state, with the RMS difference (heli_analysis.compare_sim).
Metrics (printed, and metrics.json): per reference step rise time, overshoot, settling time
(2 %), steady-state error, measured on the true state where the bag has it, else on the
estimate, else on the measurement, the one used named; RMS estimation error per state. A
printed number below ZERO_BELOW is float dust and prints as 0.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heli_analysis import loop_delay, metrics
from heli_bag import bagio
from heli_common.topics import (
    CONTROLLER_STATUS,
    ESTIMATOR_STATUS,
    MEASUREMENT,
    REFERENCE,
    STATE_ESTIMATE,
    STATE_TRUE,
    VOLTAGES,
)
from heli_plant.model import ANGLE_NAMES, STATE_NAMES

TOPICS = (MEASUREMENT, STATE_TRUE, STATE_ESTIMATE, REFERENCE, VOLTAGES, CONTROLLER_STATUS,
          ESTIMATOR_STATUS)
#: Reference field -> (response signal, unit).
REFERENCES = {"pitch": ("pitch", "rad"), "elevation_rate": ("elevation_rate", "rad/s"),
              "travel_rate": ("travel_rate", "rad/s"), "elevation": ("elevation", "rad")}
#: What the step metrics are measured on, best first, and how the report names it.
SOURCES = {"truth": "true state", "estimate": "estimate", "measurement": "measurement"}
#: A printed number smaller than this (rad, rad/s, s, %: a three-thousandth of an
#: encoder count) prints as 0: it is float dust, e.g. a filtered rate decaying on a stop.
ZERO_BELOW = 5e-7

def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)

@dataclass
class Run:
    """One bag's signals as arrays, by topic; sample-aligned by seq where it has one."""

    path: Path
    label: str
    topics: set[str]
    notes: list[str]
    t: np.ndarray | None = None                     # measurement sample times
    first_ns: int | None = None                     # t[0] exactly, ns
    measured: dict[str, np.ndarray] = field(default_factory=dict)
    truth: dict[str, np.ndarray] = field(default_factory=dict)        # at t (by seq)
    estimate: dict[str, np.ndarray] = field(default_factory=dict)     # at t (by seq)
    applied: tuple[np.ndarray, np.ndarray] | None = None              # v_f, v_b at t
    commanded: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # t, v_s, v_d
    reference: dict[str, np.ndarray] = field(default_factory=dict)    # held, at t
    #: The references as received: (received ns, stamp ns, (pitch, elevation_rate,
    #: travel_rate, elevation)), on the bag's clock.
    received_references: list = field(default_factory=list)
    controller: list = field(default_factory=list)
    estimator: list = field(default_factory=list)
    #: {topic: the QoS profiles its publishers offered}, as the bag records them.
    offered_qos: dict[str, list[dict]] = field(default_factory=dict)

    def response_time(self) -> np.ndarray | None:
        return self.t

def _by_seq(messages) -> dict[int, object]:
    out: dict[int, object] = {}
    for m in messages:
        out.setdefault(int(m.seq), m)  # lockstep repeats carry the same data
    return out

def load_run(path, label: str | None = None) -> Run:
    series, notes = bagio.read_bag(path, TOPICS)
    present = {t for t, s in series.items() if s.messages}
    p = Path(path)
    run = Run(p, label or (p.parent.name if p.name == "bag" else p.name), present, notes)
    run.offered_qos = {t: s.offered_qos for t, s in series.items()}
    if MEASUREMENT in present:
        meas = _by_seq(series[MEASUREMENT].messages)
        seqs = np.array(sorted(meas))
        rows = [meas[s] for s in seqs]
        run.t = np.array([_stamp(m) for m in rows])
        run.first_ns = _stamp_ns(rows[0])
        run.measured = {name: np.array([getattr(m, name) for m in rows]) for name in STATE_NAMES}
        run.applied = (np.array([m.v_f for m in rows]), np.array([m.v_b for m in rows]))
        for topic, target in ((STATE_TRUE, run.truth), (STATE_ESTIMATE, run.estimate)):
            if topic in present:
                by = _by_seq(series[topic].messages)
                for name in STATE_NAMES:
                    target[name] = np.array([getattr(by[s], name) if s in by else np.nan
                                             for s in seqs])
    elif STATE_TRUE in present:
        truth = _by_seq(series[STATE_TRUE].messages)
        seqs = sorted(truth)
        run.t = np.array([_stamp(truth[s]) for s in seqs])
        run.truth = {n: np.array([getattr(truth[s], n) for s in seqs]) for n in STATE_NAMES}
    if VOLTAGES in present:
        v = list(_by_seq(series[VOLTAGES].messages).values())
        run.commanded = (np.array([_stamp(m) for m in v]), np.array([m.v_s for m in v]),
                         np.array([m.v_d for m in v]))
    if REFERENCE in present and run.t is not None:
        refs = series[REFERENCE].messages
        stamps = [_stamp(m) for m in refs]
        for name in REFERENCES:
            run.reference[name] = metrics.hold_reference(
                stamps, [getattr(m, name) for m in refs], run.t)
        run.received_references = [
            (int(r), _stamp_ns(m), (m.pitch, m.elevation_rate, m.travel_rate, m.elevation))
            for r, m in zip(series[REFERENCE].times, refs)]
    run.controller = series[CONTROLLER_STATUS].messages if CONTROLLER_STATUS in present else []
    run.estimator = series[ESTIMATOR_STATUS].messages if ESTIMATOR_STATUS in present else []
    if run.controller and getattr(run.controller[-1], "mode", ""):
        run.label = f"{run.label} ({run.controller[-1].mode})"
    return run

def is_rig_run(run: Run) -> bool:
    """Whether the run's plant was the rig: measurements and no true state.

    A simulator publishes the true state with every sample; a rig cannot."""
    return MEASUREMENT in run.topics and STATE_TRUE not in run.topics


def response_source(run: Run) -> str:
    """Return what the references are compared with: truth, estimate or measurement, if complete."""
    for name in ("truth", "estimate"):
        signals = getattr(run, name)
        if signals and all(np.all(np.isfinite(v)) for v in signals.values()):
            return name
    return "measurement" if run.measured else "truth"


def response_signals(run: Run) -> dict[str, np.ndarray]:
    """The signals of response_source(run), by state name."""
    source = response_source(run)
    return run.measured if source == "measurement" else getattr(run, source)

def active_references(run: Run) -> list[str]:
    return [n for n, r in run.reference.items() if np.any(r != 0.0)]

def run_metrics(run: Run) -> dict:
    out: dict = {"bag": str(run.path), "label": run.label, "steps": {},
                 "steps_on": response_source(run),
                 "estimation_rms": {}, "samples": 0 if run.t is None else int(run.t.size)}
    y = response_signals(run)
    for name in active_references(run):
        signal = REFERENCES[name][0]
        if signal in y:
            out["steps"][name] = [s.as_dict() for s in
                                  metrics.step_responses(run.t, run.reference[name], y[signal])]
    if run.estimate and run.truth:
        ok = ~np.isnan(run.estimate["pitch"]) & ~np.isnan(run.truth["pitch"])
        est = np.column_stack([run.estimate[n][ok] for n in STATE_NAMES])
        tru = np.column_stack([run.truth[n][ok] for n in STATE_NAMES])
        out["estimation_rms"] = metrics.estimation_rms(est, tru, STATE_NAMES)
    out["offered_qos"] = run.offered_qos
    out["loop_delay"] = loop_delay.of_bag(run.path)
    if run.controller:
        c = run.controller[-1]
        out["controller"] = {"mode": c.mode, "state_source": c.state_source,
                             "poles": _poles(c)}
    if run.estimator:
        e = run.estimator[-1]
        out["estimator"] = {"method": e.method, "measured": list(e.measured),
                            "poles": _poles(e)}
    return out

def _poles(status) -> list[list[float]]:
    return [[float(a), float(b)] for a, b in zip(status.poles_real, status.poles_imag)]

# -- figures ------------------------------------------------------------------------------

class Missing(Exception):
    def __init__(self, topics):
        self.topics = list(topics)

def _need(run: Run, *topics: str) -> None:
    missing = [t for t in topics if t not in run.topics]
    if missing:
        raise Missing(missing)

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt

def number(v, unit: str = "") -> str:
    """v to 3 significant digits with its unit; "—" for none, "0" below ZERO_BELOW."""
    if v is None or not np.isfinite(v):
        return "—"
    return ("0" if abs(v) < ZERO_BELOW else f"{v:.3g}") + unit


def _fmt_step(s: dict) -> str:
    return (f"rise {number(s['rise_time'], ' s')}, overshoot {number(s['overshoot_pct'], ' %')}, "
            f"settling {number(s['settling_time'], ' s')}, "
            f"sse {number(s['steady_state_error'])}")

def fig_references(run: Run, out: Path, plt) -> Path:
    _need(run, REFERENCE, MEASUREMENT)
    names = active_references(run)
    if not names:
        raise Missing([f"{REFERENCE} (all references are 0)"])
    source = response_source(run)
    y = response_signals(run)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.8 * len(names)), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        signal, unit = REFERENCES[name]
        ax.plot(run.t, run.reference[name], "k--", lw=1.2, label=f"reference {name}")
        if source != "measurement" and signal in run.measured:
            ax.plot(run.t, run.measured[signal], lw=0.8, alpha=0.5, label=f"measured {signal}")
        ax.plot(run.t, y[signal], lw=1.2, label=f"{signal}, {SOURCES[source]} "
                "(the step metrics')")
        for s in metrics.step_responses(run.t, run.reference[name], y[signal]):
            ax.axvline(s.t_step, color="0.8", lw=0.8)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"Reference and response: {run.label}")
    return _save(fig, out / "references.png", plt)

def fig_compare(a: Run, b: Run, out: Path, plt) -> Path:
    for r in (a, b):
        _need(r, REFERENCE, MEASUREMENT)
    names = sorted(set(active_references(a)) | set(active_references(b)),
                   key=list(REFERENCES).index)
    if not names:
        raise Missing([f"{REFERENCE} (all references are 0)"])
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 3 * len(names)), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        signal, unit = REFERENCES[name]
        ax.plot(a.t, a.reference[name], "k--", lw=1.2, label="reference")
        for run in (a, b):
            ax.plot(run.t, response_signals(run)[signal], lw=1.2,
                    label=f"{run.label}, {SOURCES[response_source(run)]}")
        ax.set_ylabel(f"{signal} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Step responses compared")
    return _save(fig, out / "compare.png", plt)

def fig_estimates(run: Run, out: Path, plt) -> Path:
    _need(run, STATE_ESTIMATE, MEASUREMENT)
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    truth = bool(run.truth)
    for ax, name in zip(axes.T.ravel(), STATE_NAMES):
        ax.plot(run.t, run.measured[name], lw=0.8, alpha=0.7,
                label="measured" if name in ANGLE_NAMES else "filtered derivative")
        if truth:
            ax.plot(run.t, run.truth[name], "k", lw=1.0, label="truth")
        ax.plot(run.t, run.estimate[name], "--", lw=1.2, label="estimate")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(("Estimate vs truth vs measurement: " if truth
                  else "Estimate vs measurement (no true state on a rig): ") + run.label)
    return _save(fig, out / "estimates.png", plt)

def v_max() -> float:
    try:
        from heli_plant.model import load_rig
        return float(load_rig().params.v_max)
    except Exception:  # the rig file is not installed here: the lab's limit
        return 5.0

def fig_voltages(run: Run, out: Path, plt) -> Path:
    _need(run, MEASUREMENT)
    vmax = v_max()
    v_f, v_b = run.applied
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for ax, v, name, sign in ((axes[0], v_f, "V_f", 1), (axes[1], v_b, "V_b", -1)):
        if run.commanded is not None:
            tc, vs, vd = run.commanded
            ax.plot(tc, 0.5 * (vs + sign * vd), color="0.6", lw=0.8, label=f"commanded {name}")
        ax.plot(run.t, v, lw=1.0, label=f"applied {name}")
        sat = np.abs(v) >= vmax - 1e-9
        if np.any(sat):
            ax.plot(run.t[sat], v[sat], "r.", ms=2, label=f"saturated ({sat.mean():.0%})")
        for lim in (vmax, -vmax):
            ax.axhline(lim, color="r", ls=":", lw=1)
        ax.set_ylabel(f"{name} [V]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s] (applied over the sample before)")
    fig.suptitle(f"Motor voltages, limit ±{vmax:g} V: {run.label}")
    return _save(fig, out / "voltages.png", plt)

def fig_poles(run: Run, out: Path, plt) -> Path:
    if not run.controller and not run.estimator:
        raise Missing([CONTROLLER_STATUS, ESTIMATOR_STATUS])
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for statuses, marker, what in ((run.controller, "x", "controller"),
                                   (run.estimator, "o", "observer")):
        seen = []
        for st in statuses:
            poles = _poles(st)
            if poles and poles not in seen:
                seen.append(poles)
        for i, poles in enumerate(seen):
            p = np.array(poles)
            last = i == len(seen) - 1
            ax.scatter(p[:, 0], p[:, 1], marker=marker, s=60 if last else 25,
                       alpha=1.0 if last else 0.35, facecolors="none" if marker == "o" else None,
                       edgecolors="C1" if marker == "o" else None,
                       color=None if marker == "o" else "C0",
                       label=f"{what}" + ("" if last else f" (earlier #{i + 1})"))
    ax.axvline(0, color="k", lw=0.8)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"Poles in force: {run.label}")
    return _save(fig, out / "poles.png", plt)

def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

FIGURES = (
    ("references.png", "each reference with its response", fig_references),
    ("estimates.png", "estimate vs measurement (and truth)", fig_estimates),
    ("voltages.png", "applied voltages with saturation", fig_voltages),
    ("poles.png", "pole map of controller and observer", fig_poles),
)

def analyze(bag, out_dir, compare=None, echo=print, compare_sim=None, scenario=None,
            rig_file=None, compare_sim_when: str = "asked") -> dict:
    """Write the figures into out_dir and return the metrics (also out_dir/metrics.json).

    compare_sim (a compare_sim.Fly) flies the run's scenario (`scenario`, else the one named
    like the run) offline beside it, on rig_file if given. compare_sim_when "asked": for any
    run, one that cannot be flown raising CompareError; "rig": for a rig's run only, one
    that cannot be flown listed among the skipped."""
    if compare_sim_when not in ("asked", "rig"):
        raise ValueError(f"compare_sim_when={compare_sim_when!r} must be 'asked' or 'rig'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    run = load_run(bag)
    for note in run.notes:
        echo(f"{run.path}: {note} (heli bag repair makes it whole)")
    other = load_run(compare) if compare else None
    report = {"run": run_metrics(run), "figures": [], "skipped": []}
    if other is not None:
        report["compare"] = run_metrics(other)
    jobs = [(name, what, lambda fn=fn: fn(run, out, plt)) for name, what, fn in FIGURES]
    if other is not None:
        jobs.insert(1, ("compare.png", "two runs on shared axes",
                        lambda: fig_compare(run, other, out, plt)))
    if compare_sim and (compare_sim_when == "asked" or is_rig_run(run)):
        jobs.insert(1, ("compare_sim.png", "the run against its model",
                        lambda: _compare_sim(run, report, out, plt, scenario, rig_file,
                                             compare_sim)))
    from heli_analysis.compare_sim import CompareError

    for name, what, job in jobs:
        try:
            path = job()
        except Missing as m:
            msg = f"no {name} ({what}): the bag lacks {', '.join(m.topics)}"
            report["skipped"].append(msg)
            echo(msg)
            continue
        except CompareError as err:
            if compare_sim_when == "asked":
                raise
            msg = f"no {name} ({what}): {err}"
            report["skipped"].append(msg)
            echo(msg)
            continue
        report["figures"].append(str(path))
    (out / "metrics.json").write_text(json.dumps(report, indent=2, default=_json_default))
    return report

def _compare_sim(run: Run, report: dict, out: Path, plt, scenario, rig_file, fly) -> Path:
    from heli_analysis import compare_sim
    from heli_analysis.report import find_scenario

    _need(run, MEASUREMENT)
    path = find_scenario(scenario, run.path.parent.name if run.path.name == "bag"
                         else run.path.name)
    if path is None:
        raise compare_sim.CompareError(
            f"{run.path}: no scenario named like the run; name it with --scenario")
    # t = 0 at the plant's first sample, where the scripted profile's t = 0 is too
    refs = compare_sim.on_run_axis(*zip(*run.received_references), run.first_ns) \
        if run.received_references else None
    c = compare_sim.compare(run.t, run.measured, run.truth, path, fly, rig_file, refs)
    report["compare_sim"] = c.as_dict()
    return compare_sim.figure(c, run.label, out, plt)


def compare_text(c: dict) -> str:
    """One line of the run against its model (compare_sim in metrics.json)."""
    refs = (f"its {c['recorded_references']} recorded references"
            if c.get("recorded_references") else "the scenario's references")
    return (f"run against model ({Path(c['scenario']).stem} offline from the run's "
            f"{c['initial_state_from']} through {refs}, on "
            f"{c['rig_file'] or 'the scenario rig file'}): RMS difference "
            + ", ".join(f"{k} {number(v)}" for k, v in c["rms"].items()))


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(f"not JSON: {v!r}")

def table(report: dict) -> str:
    """The metrics as a text table."""
    lines = []
    runs = [report["run"]] + ([report["compare"]] if "compare" in report else [])
    for r in runs:
        lines.append(f"{r['label']}  ({r['samples']} samples; step metrics on "
                     f"the {SOURCES[r['steps_on']]})")
        for name, steps in r["steps"].items():
            for s in steps:
                lines.append(f"  {name:15s} step {s['r_from']:+.3g} -> {s['r_to']:+.3g} "
                             f"at {s['t_step']:.3g} s: {_fmt_step(s)}")
        if not r["steps"]:
            lines.append("  no reference steps")
        if r["estimation_rms"]:
            lines.append("  estimation RMS: " + ", ".join(
                f"{k} {number(v)}" for k, v in r["estimation_rms"].items()))
        if r.get("loop_delay"):
            lines.append("  " + loop_delay.text(r["loop_delay"]))
        if r.get("offered_qos"):
            lines.append("  offered QoS: " + qos_summary(r["offered_qos"]))
    return "\n".join(lines)

def qos_summary(offered: dict[str, list[dict]]) -> str:
    """Group the topics by the reliability and durability offered (a late reader's match).

    E.g. "reliable transient_local: /heli/controller/status; reliable volatile:
    /heli/measurement, ..."."""
    groups: dict[str, list[str]] = {}
    for topic, profiles in sorted(offered.items()):
        kinds = sorted({f"{p['reliability']} {p['durability']}" for p in profiles})
        groups.setdefault(" / ".join(kinds) or "not recorded", []).append(topic)
    return "; ".join(f"{kind}: {', '.join(topics)}" for kind, topics in groups.items())


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap / .db3 file)")
    parser.add_argument("--compare", metavar="BAG", help="a second run drawn on shared axes")
    parser.add_argument("--compare-sim", action="store_true",
                        help="fly the run's scenario offline from its recorded initial "
                        "state through its recorded references and draw model and "
                        "measurement per state, with the RMS difference")
    parser.add_argument("--scenario", metavar="NAME|FILE",
                        help="with --compare-sim: the run's scenario (default: the one "
                        "named like the run's directory)")
    parser.add_argument("--rig", "--rig-file", dest="rig_file", metavar="YAML",
                        help="with --compare-sim: the model's rig file, e.g. the rig's "
                        "own or heli identify's overlay (default: the scenario's)")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="directory for the figures and metrics.json (default: "
                        "analysis-NAME here, NAME the run's: its bag directory's, or the "
                        "directory above a bag named bag)")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics as one JSON object (metrics.json's content)")


def default_output(bag) -> str:
    """Return analysis-NAME: NAME the bag directory's (of `bag`: its parent's) or the file's
    stem."""
    path = Path(bag).resolve()
    if path.is_file() and path.parent.name != "bag":
        return f"analysis-{path.stem}"
    if path.is_file():
        path = path.parent
    return f"analysis-{path.parent.name if path.name == 'bag' else path.name}"


def run(args, fly=None) -> int:
    """The verb; fly (heli_analysis.compare_sim.Fly) flies --compare-sim's model."""
    from heli_analysis.compare_sim import CompareError
    from heli_analysis.report import ReportError
    from heli_plant.model import RigConfigError

    if args.output is None:
        args.output = default_output(args.bag)
    try:
        if args.compare_sim and fly is None:
            raise CompareError("--compare-sim needs the offline engine: run it as "
                               "`heli analyze` (heli_offline registers the verb)")
        report = analyze(args.bag, args.output, args.compare,
                         compare_sim=fly if args.compare_sim else None,
                         scenario=args.scenario, rig_file=args.rig_file)
    except (bagio.BagError, FileNotFoundError, CompareError, ReportError,
            RigConfigError) as err:
        print(f"heli analyze: {err}", file=sys.stderr)
        return 2
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps(report))
        return 0
    print(table(report))
    if "compare_sim" in report:
        c = report["compare_sim"]
        print(compare_text(c))
    print(f"figures in {Path(args.output).resolve()}: "
          + ", ".join(Path(f).name for f in report["figures"]))
    return 0

