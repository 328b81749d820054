"""`heli report`: one self-contained HTML page of a recorded run, to hand in.

The scenario and its configuration, the gains and poles in force, heli analyze's figures
(inlined), the metrics, the rig constants (the rig file's and those the run identifies), and
the commands that reproduce it; nothing loads from elsewhere. A rig's run is set against its
model by default (compare_sim, on --rig if given); --compare-sim asks it of a simulator's
run too, --no-compare-sim of none. The model is flown by heli_offline, which registers the
verb. RUN_DIR is a bag directory or holds one as `bag/`; the scenario is `--scenario`, else
the one named like the run, looked up in $HELI_CONFIG_PATH, each installed package's
share/<package>/config and the source tree's config/.
"""

from __future__ import annotations

import base64
import html
import os
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from heli_analysis import analyze as analysis
from heli_analysis import identification as ident
from heli_analysis import loop_delay
from heli_analysis import tables as run_tables
from heli_analysis.identify import SHOWN, data_of
from heli_analysis.progress import Progress
from heli_bag import bagio
from heli_common.params_file import ParamsFileError, node_params, read_params_file
from heli_common.topics import MEASUREMENT
from heli_plant.model import Rig, RigConfigError, load_rig

SCENARIO_SECTION = "heli_scenario"
#: Header stamps below this (ns) are sim time from 0: a lockstep run.
SIM_TIME_LIMIT_NS = 10**15
FIGURE_CAPTIONS = {name: what for name, what, _ in analysis.FIGURES}
FIGURE_CAPTIONS["compare.png"] = "two runs on shared axes"
FIGURE_CAPTIONS["compare_sim.png"] = ("the run against its model: the scenario flown "
                                      "offline from the run's initial state through its "
                                      "recorded references")

CSS = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 2rem auto;
       padding: 0 1rem; color: #222; line-height: 1.4; }
h1 { font-size: 1.6rem; } h2 { font-size: 1.25rem; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5rem 0 1rem; }
td, th { border: 1px solid #ccc; padding: 0.2rem 0.5rem; text-align: right; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
pre { background: #f6f6f6; padding: 0.6rem; overflow-x: auto; font-size: 0.85rem; }
figure { margin: 1rem 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9rem; color: #555; } .note { color: #a40; }
"""


class ReportError(ValueError):
    """A run directory the report cannot use; the message names what is missing."""


# -- finding the run and its scenario ---------------------------------------------------

def find_bag(run_dir: Path) -> Path:
    """The bag of a run directory: the directory itself, or its bag/ subdirectory."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise ReportError(f"{run_dir}: no such run directory")
    for candidate in (run_dir, run_dir / "bag"):
        if (candidate / "metadata.yaml").is_file() or any(candidate.glob("*.mcap")) \
                or any(candidate.glob("*.db3")):
            return candidate
    if run_dir.is_file() and run_dir.suffix in (".mcap", ".db3"):
        return run_dir
    runs = sorted(p.parent.name for p in run_dir.glob("*/bag"))
    if runs:
        raise ReportError(f"{run_dir} holds {len(runs)} runs ({', '.join(runs)}): name one, "
                          f"e.g. heli report {run_dir / runs[0]}")
    raise ReportError(f"{run_dir}: no bag (neither a bag directory nor one with bag/ in it)")


def config_dirs() -> list[Path]:
    """Where scenario names are looked up (see the module doc)."""
    dirs = [Path(p) for p in os.environ.get("HELI_CONFIG_PATH", "").split(os.pathsep) if p]
    try:
        from ament_index_python.packages import get_package_share_directory, get_resources

        for package in sorted(get_resources("packages")):
            dirs.append(Path(get_package_share_directory(package)) / "config")
    except Exception:  # no ament index: the source tree's config/ below
        pass
    dirs.append(Path(__file__).resolve().parents[2] / "config")
    return dirs


def find_scenario(name: str | None, label: str) -> Path | None:
    """Find the scenario file: `name` (a file or scenario name), else one named `label`, or None."""
    if name and (Path(name).suffix in (".yaml", ".yml") or os.sep in name):
        if not Path(name).is_file():
            raise ReportError(f"--scenario {name}: no such file")
        return Path(name)
    for d in config_dirs():
        candidate = d / f"{name or label}.yaml"
        if candidate.is_file() and _is_scenario(candidate):
            return candidate
    if name:
        raise ReportError(f"--scenario {name}: no scenario of that name in "
                          f"{', '.join(str(d) for d in config_dirs() if d.is_dir())}")
    return None


def _is_scenario(path: Path) -> bool:
    try:
        return SCENARIO_SECTION in read_params_file(path)
    except ParamsFileError:
        return False


def heli_commit() -> str | None:
    """The git commit of the heli source this module runs from, '+' if changed."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


# -- the page's parts -------------------------------------------------------------------

def _e(value: Any) -> str:
    return html.escape(str(value))


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, (float, np.floating)):
        return "—" if not np.isfinite(v) else f"{float(v):.{digits}g}"
    return _e(v)


def _table(header: list[str], rows: list[list[Any]], text_columns: int = 1) -> str:
    def cell(tag, i, v):
        cls = ' class="text"' if i < text_columns else ""
        return f"<{tag}{cls}>{v}</{tag}>"
    out = ["<table>", "<tr>" + "".join(cell("th", i, _e(h)) for i, h in enumerate(header))
           + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(row)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _matrix(a: np.ndarray) -> str:
    if a.size == 0:
        return "<p>—</p>"
    return _table([""] + [str(j + 1) for j in range(a.shape[1])],
                  [[str(i + 1)] + [_num(v) for v in row] for i, row in enumerate(a)])


def _poles(poles: np.ndarray) -> str:
    return ", ".join(f"{re:.4g}{im:+.4g}j" if im else f"{re:.4g}" for re, im in poles) or "—"


def scenario_section(path: Path | None, label: str) -> str:
    if path is None:
        return (f'<p class="note">Scenario not known: no scenario is named {_e(label)}; '
                "pass <code>--scenario NAME</code> to name it.</p>")
    params = read_params_file(path)
    s = params.get(SCENARIO_SECTION, {})
    rows = [["file", _e(path)], ["description", _e(s.get("description", ""))],
            ["nodes", _e(", ".join(map(str, s.get("nodes", []))))],
            ["mode", _e(s.get("mode", "lockstep"))], ["duration", _e(s.get("duration", ""))]]
    return (_table(["", ""], rows, text_columns=2)
            + f"<p>The scenario file as run:</p>\n<pre>{_e(path.read_text())}</pre>")


def gains_section(run: run_tables.RunTables) -> str:
    out = []
    for source, entries in run.designs.items():
        if not entries:
            out.append(f"<p>No {source} status in the bag.</p>")
            continue
        d = entries[-1]
        earlier = (f" ({len(entries)} designs were published during the run; the last, "
                   f"from t = {d['t_s']:.3g} s, is shown)" if len(entries) > 1 else "")
        out.append(f"<h3>{_e(source)}{_e(earlier)}</h3>")
        if source == "controller":
            rows = [["mode", _e(d["mode"])], ["state source", _e(d["state_source"])],
                    ["anti-windup", _e(d["anti_windup"])],
                    ["controllability rank", d["controllability_rank"]]]
            rows += [[k, _num(d[k])] for k in ("k_pp", "k_pd", "k_rp", "rho", "k_ep", "k_ei",
                                               "k_ed", "v_s_star_V") if np.isfinite(d[k])]
            names = ("K", "P", "Q", "R")
        else:
            rows = [["method", _e(d["method"])], ["measured", _e(", ".join(d["measured"]))],
                    ["observability rank", d["observability_rank"]],
                    ["unobservable", _e(", ".join(d["unobservable"]) or "none")]]
            names = ("L", "Q", "R")
        rows.append(["poles", _e(_poles(d["poles"]))])
        out.append(_table(["", ""], rows, text_columns=2))
        for name in names:
            if d[name].size:
                out.append(f"<p>{name}</p>" + _matrix(d[name]))
    return "\n".join(out)


def figures_section(figures: list[Path], skipped: list[str]) -> str:
    out = []
    for path in figures:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        caption = FIGURE_CAPTIONS.get(path.name, path.stem)
        out.append(f'<figure><img src="data:image/png;base64,{data}" alt="{_e(path.name)}">'
                   f"<figcaption>{_e(path.name)}: {_e(caption)}</figcaption></figure>")
    out += [f'<p class="note">{_e(s)}</p>' for s in skipped]
    return "\n".join(out)


def model_section(comparison: dict | None) -> str:
    """The RMS difference per state of the run against its model, if it was flown."""
    if comparison is None:
        return ""
    rig = comparison["rig_file"] or "the scenario's rig file"
    return (f"<p>The run against its model ({_e(analysis.compare_text(comparison))}); "
            f"model on {_e(rig)}:</p>"
            + _table(["state", "RMS difference, measured − model"],
                     [[_e(k), _num(v)] for k, v in comparison["rms"].items()]))


def metrics_section(metrics: dict) -> str:
    out = []
    rows = []
    for name, steps in metrics["steps"].items():
        for s in steps:
            rows.append([_e(name), f"{s['r_from']:+.3g} → {s['r_to']:+.3g}",
                         _num(s["t_step"]), _num(s["rise_time"]), _num(s["overshoot_pct"]),
                         _num(s["settling_time"]), _num(s["steady_state_error"])])
    if rows:
        out.append(_table(["reference", "step", "at (s)", "rise time (s)", "overshoot (%)",
                           "settling time, 2 % (s)", "steady-state error"], rows))
    else:
        out.append("<p>No reference steps in this run.</p>")
    if metrics["estimation_rms"]:
        out.append("<p>Estimation error, RMS of estimate − truth:</p>")
        out.append(_table(["state", "RMS"], [[_e(k), _num(v)] for k, v in
                                            metrics["estimation_rms"].items()]))
    return "\n".join(out)


def rig_section(rig: Rig, rig_source: str, result: ident.Identification | None,
                refusal: str | None) -> str:
    known = rig.constants()
    rows = []
    for name in SHOWN:
        value = rig.params.v_s0 if name == "V_s0" else known[name]
        row = [_e(name), _num(value, 6)]
        if result is not None:
            e = result.estimates.get(name)
            row += ([_num(e.value, 6), f"[{e.low:.6g}, {e.high:.6g}]",
                     f"{100 * (e.value / e.prior - 1):+.2f} %"] if e is not None
                    else ["not identified", "", ""])
        row.append(_e(ident.UNITS.get(name, "")))
        rows.append(row)
    header = ["constant", f"rig file ({rig_source})"]
    if result is not None:
        header += ["identified", "95 % interval", "change"]
    out = [_table(header + ["unit"], rows)]
    if result is not None:
        rms = ", ".join(f"{k} {v:.3g}" for k, v in result.residual_rms.items())
        out.append(f"<p>The lab's model regressed on the measured angles over the recorded "
                   f"voltages: {result.windows} windows of {result.window:.3g} s off the "
                   f"stops; residual RMS (rad): {_e(rms)}.</p>")
        out += [f'<p class="note">{_e(k)}: {_e(v)}</p>' for k, v in result.refused.items()]
    elif refusal:
        out.append(f'<p class="note">Not identified: {_e(refusal)}</p>')
    return "\n".join(out)


def reproduce_section(run_dir: Path, bag: Path, scenario: str | None,
                      scenario_path: Path | None, run: run_tables.RunTables, out: Path,
                      compare: str | None) -> str:
    """The commands that make this run and this page again."""
    info = dict(zip(run.tables["info"]["key"], run.tables["info"]["value"]))
    lockstep = int(info["time_origin_ns"]) < SIM_TIME_LIMIT_NS
    home = bag.parent if bag.name == "bag" else None
    figures = home / "figures" if home else Path(f"{bag}-figures")
    overlay = home / "rig_overlay.yaml" if home else Path(f"{bag}-rig_overlay.yaml")
    lines = []
    commit = heli_commit()
    if commit:
        lines.append(f"git checkout {commit.rstrip('+')}   # the heli that made this report"
                     + (" (it had local changes)" if commit.endswith("+") else ""))
    lines.append("make build && source env.sh")
    if scenario_path is not None:
        params = read_params_file(scenario_path).get(SCENARIO_SECTION, {})
        duration = float(run.tables["samples"]["t_s"][-1])
        cmd = f"heli up {scenario} --{'lockstep' if lockstep else 'realtime'}"
        if abs(duration - float(params.get("duration", 20.0))) > 1e-6:
            cmd += f" --duration {duration:g}"
        lines.append(cmd + f" --record {bag}")
    else:
        lines.append(f"# the run itself: heli up <scenario> --record {bag} (scenario unknown)")
    lines.append(f"heli analyze {bag} -o {figures}" + (f" --compare {compare}" if compare else ""))
    lines.append(f"heli identify {bag} -o {overlay}")
    lines.append(f"heli report {run_dir}" + (f" --scenario {scenario}" if scenario else "")
                 + (f" --compare {compare}" if compare else "") + f" -o {out}")
    note = ("Lockstep runs are deterministic: the same scenario gives the same bag."
            if lockstep else "A realtime run follows the wall clock: a rerun differs in "
            "its timing.")
    return f"<pre>{_e(chr(10).join(lines))}</pre>\n<p>{_e(note)}</p>"


# -- the page ---------------------------------------------------------------------------

def build_report(run_dir, out: Path, scenario: str | None = None, compare=None,
                 identify: bool = True, enabled: bool | None = None, fly=None,
                 compare_sim: bool | None = None, rig_file: str | None = None) -> dict:
    """Write the page to `out` and return what it holds.

    fly (a compare_sim.Fly) flies the model: of a rig's run when compare_sim is None, of any
    run when True, of none when False or without fly; on rig_file if given."""
    bag = find_bag(Path(run_dir))
    with Progress("heli report: reading", unit="msg", enabled=enabled) as bar:
        run = run_tables.read_run(bag, progress=bar.to)
    if "samples" not in run.tables:
        raise ReportError(f"{bag}: lacks {MEASUREMENT} (the measured response every "
                          "figure and metric needs)")
    scenario_path = find_scenario(scenario, run.label)
    params = read_params_file(scenario_path) if scenario_path else {}
    rig_file = node_params(params, "controller").get("rig_file") or \
        node_params(params, "sim").get("rig_file") or None
    rig = load_rig(rig_file)
    rig_source = Path(rig_file).name if rig_file else "helicopter.yaml"
    result, refusal = _identify(run, rig, enabled) if identify else (None, None)
    v_s0_notes = [f'<p class="note">The {who} {what} V_s0 = {_e(v)} V (the scenario\'s '
                  f"{node}.v_s0).</p>" for node, who, what in (
                      ("sim", "simulated rig's", "true"),
                      ("controller", "controller", "designed with"))
                  if (v := node_params(params, node).get("v_s0")) is not None]
    with tempfile.TemporaryDirectory(prefix="heli-report-") as tmp:
        analysis_report = analysis.analyze(
            bag, tmp, compare=compare, echo=lambda _m: None,
            compare_sim=fly if compare_sim is not False else None,
            scenario=str(scenario_path) if scenario_path else None, rig_file=rig_file,
            compare_sim_when="asked" if compare_sim else "rig")
        figures = [Path(f) for f in analysis_report["figures"]]
        figure_html = figures_section(figures, analysis_report["skipped"])
        figure_names = [f.name for f in figures]
    metrics = analysis_report["run"]
    samples = run.tables["samples"]
    info = dict(zip(run.tables["info"]["key"], run.tables["info"]["value"]))
    title = f"heli run report: {run.label}"
    summary = _table(["", ""], [
        ["bag", _e(bag.resolve())],
        ["samples", f"{samples['seq'].size} ({samples['t_s'][-1]:.3f} s)"],
        ["topics", _e(", ".join(info["topics"].split()))],
        ["missing", _e(", ".join(run.missing) or "none")],
        ["loop delay", _e(loop_delay.text(metrics["loop_delay"]) if metrics.get("loop_delay")
                          else "not recorded (a lockstep run, or a plant that said none)")],
        ["report made", _e(datetime.now().isoformat(timespec="seconds"))]], text_columns=2)
    body = [f"<h1>{_e(title)}</h1>", summary,
            "<h2>Scenario and configuration</h2>", scenario_section(scenario_path, run.label),
            "<h2>Gains and poles in force</h2>", gains_section(run),
            "<h2>Figures</h2>", figure_html,
            "<h2>Step and estimation metrics</h2>", metrics_section(metrics),
            model_section(analysis_report.get("compare_sim")),
            "<h2>Rig constants</h2>", rig_section(rig, rig_source, result, refusal),
            *v_s0_notes,
            "<h2>Reproduce</h2>", reproduce_section(
                Path(run_dir), bag, scenario or (run.label if scenario_path else None),
                scenario_path, run, out, compare)]
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(title)}</title><style>{CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return {"report": str(out), "figures": figure_names, "skipped": analysis_report["skipped"],
            "scenario": str(scenario_path) if scenario_path else None,
            "identified": sorted(result.fitted) if result else [],
            "metrics": metrics, "compare_sim": analysis_report.get("compare_sim")}


def _identify(run: run_tables.RunTables, rig: Rig, enabled: bool | None
              ) -> tuple[ident.Identification | None, str | None]:
    """The constants the run identifies, or why none."""
    try:
        with Progress("heli report: identifying", unit="constant", enabled=enabled) as bar:
            result = ident.identify(data_of(run), rig, None, on_evaluation=bar.step)
    except ident.IdentificationError as err:
        return None, str(err)
    if not result.fitted:
        return None, "; ".join(f"{k}: {v}" for k, v in result.refused.items())
    return result, None


def default_output(run_dir: Path) -> Path:
    run_dir = Path(run_dir)
    bag = find_bag(run_dir)
    if bag == run_dir:
        return run_dir.parent / f"{run_tables.label_of(bag)}-report.html"
    return run_dir / "report.html"


def add_arguments(parser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR",
                        help="a bag directory, or a run directory with bag/ in it")
    parser.add_argument("--scenario", metavar="NAME|FILE",
                        help="the scenario the run was made with (default: the one named "
                        "like the run directory, if any)")
    parser.add_argument("--compare", metavar="BAG", help="a second run drawn on shared axes")
    parser.add_argument("--no-identify", dest="identify", action="store_false",
                        help="leave out the rig constants fitted to the run")
    model = parser.add_mutually_exclusive_group()
    model.add_argument("--compare-sim", dest="compare_sim", action="store_true",
                       default=None, help="set the run against its model even if the "
                       "simulator flew it (a rig's run is, by default)")
    model.add_argument("--no-compare-sim", dest="compare_sim", action="store_false",
                       help="leave out the run against its model")
    parser.add_argument("--rig", "--rig-file", dest="rig_file", metavar="YAML",
                        help="the model's rig file, e.g. the rig's own or heli identify's "
                        "overlay (default: the scenario's)")
    parser.add_argument("-o", "--output", metavar="HTML",
                        help="the page (default: RUN_DIR/report.html; next to a bare bag "
                        "directory, <run>-report.html)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: the page, its figures, the constants "
                        "identified, the model comparison, what was left out")


def run(args, fly=None) -> int:
    """The verb; fly (heli_analysis.compare_sim.Fly) flies the run's model."""
    from heli_analysis.compare_sim import CompareError

    try:
        if args.compare_sim and fly is None:
            raise CompareError("--compare-sim needs the offline engine: run it as "
                               "`heli report` (heli_offline registers the verb)")
        out = Path(args.output) if args.output else default_output(Path(args.run_dir))
        made = build_report(args.run_dir, out, args.scenario, args.compare, args.identify,
                            fly=fly, compare_sim=args.compare_sim, rig_file=args.rig_file)
    except (ReportError, bagio.BagError, ParamsFileError, RigConfigError,
            CompareError) as err:
        print(f"heli report: {err}", file=sys.stderr)
        return 2
    if args.json:
        from heli_common.jsonout import dumps

        print(dumps({**made, "report": out.resolve()}))
        return 0
    print(f"heli report: {out.resolve()}: figures {', '.join(made['figures']) or 'none'}"
          + (f"; rig constants identified: {', '.join(made['identified'])}"
             if made["identified"] else ""))
    if made["compare_sim"]:
        print(f"  {analysis.compare_text(made['compare_sim'])}")
    for s in made["skipped"]:
        print(f"  {s}")
    return 0
