"""`heli identify`: the rig's constants fitted to a recorded run, written as a rig overlay.

Each constant with its 95 % interval and the fit's residual; `rig_file` takes the overlay. A
constant the run does not excite is refused by name, with the manoeuvre that would excite
it, and left out. Exit status 2, in one line naming what is missing, for a bag it cannot use
(unreadable, no /heli/measurement, no stretch off the stops) or a constant named in --params
that the run does not excite.
"""

from __future__ import annotations

import json
import sys
from datetime import datetime
from pathlib import Path

import numpy as np

from heli_analysis import identification as ident
from heli_analysis import tables as run_tables
from heli_analysis.progress import Progress
from heli_bag import bagio
from heli_common.topics import MEASUREMENT
from heli_plant.model import Rig, RigConfigError, default_rig_file, load_rig

#: The rows of the printed table, in order.
SHOWN = ("V_s0", "K_f", "K1", "K2", "K3")


def rig_value(rig: Rig, name: str) -> float:
    """A constant of SHOWN (or an inertia) as the rig file gives it."""
    return rig.params.v_s0 if name == "V_s0" else rig.constants()[name]


def data_of(run: run_tables.RunTables) -> ident.Data:
    """The fit's data from the samples table; BagError if the bag has no measurement."""
    s = run.tables.get("samples")
    if s is None:
        raise bagio.BagError(f"{run.bag}: lacks {MEASUREMENT} (the measured angles and "
                             "applied voltages the fit needs)")
    return ident.Data(s["t_s"], s["seq"], np.column_stack(
        [s["pitch_rad"], s["elevation_rad"], s["travel_rad"]]), s["v_s_V"], s["v_d_V"])


def identify_bag(bag, rig: Rig, wanted=None, window: float = 2.0, enabled=None
                 ) -> tuple[run_tables.RunTables, ident.Identification]:
    """Read a bag and fit it, with progress bars (enabled: None = on a terminal)."""
    with Progress("heli identify: reading", unit="msg", enabled=enabled) as bar:
        run = run_tables.read_run(bag, progress=bar.to)
    data = data_of(run)
    with Progress("heli identify: fitting", unit="constant", enabled=enabled) as bar:
        result = ident.identify(data, rig, wanted, window=window, on_evaluation=bar.step)
    return run, result


def overlay_text(result: ident.Identification, base: Path, bag: Path, rig: Rig) -> str:
    """Return a rig overlay: `base:`, `rig:` the fitted keys, the intervals as comments."""
    lines = [f"# Rig overlay: the constants heli identify fitted to {bag}",
             f"# on {datetime.now().isoformat(timespec='seconds')}, over the base rig file.",
             "# rig_file:=<this file> for the simulator, controller and estimator, or",
             "# rig_file in a params file's controller section for heli design.",
             f"#   {'constant':9s} {'value':>12s}  {'95 % interval':26s} {'rig file':>10s}"]
    for name in SHOWN:
        prior = rig_value(rig, name)
        e = result.estimates.get(name)
        if e is not None:
            lines.append(f"#   {name:9s} {e.value:12.6g}  {f'[{e.low:.6g}, {e.high:.6g}]':26s} "
                         f"{prior:10.6g}")
        else:
            lines.append(f"#   {name:9s} {'':12s}  {'not identified':26s} {prior:10.6g}")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in result.residual_rms.items())
    lines.append(f"# residual RMS (rad): {rms}; {result.windows} windows of "
                 f"{result.window:.3g} s")
    lines.append(f"base: {base.absolute()}")
    lines.append("rig:" if result.fitted else "rig: {}")
    lines += [f"  {k}: {v!r}" for k, v in result.fitted.items()]
    return "\n".join(lines) + "\n"


def table(result: ident.Identification, rig: Rig) -> str:
    lines = [f"{'constant':9s} {'estimate':>11s}  {'95 % interval':25s} {'rig file':>10s}"
             f" {'change':>8s}  unit"]
    for name in SHOWN:
        prior = rig_value(rig, name)
        e = result.estimates.get(name)
        if e is None:
            lines.append(f"{name:9s} {'':11s}  {'not identified':25s} {prior:10.6g} "
                         f"{'':8s}  {ident.UNITS[name]}")
            continue
        lines.append(f"{name:9s} {e.value:11.6g}  {f'[{e.low:.6g}, {e.high:.6g}]':25s} "
                     f"{prior:10.6g} {f'{100 * (e.value / prior - 1):+.2f} %':>8s}  {e.unit}")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in result.residual_rms.items())
    lines.append(f"fit: {result.windows} windows of {result.window:.3g} s off the stops "
                 f"({result.duration:g} s of {result.samples} samples), residual RMS (rad) "
                 f"{rms}")
    for name, why in result.refused.items():
        lines.append(f"{name}: {why}")
    return "\n".join(lines)


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap / .db3 file) of a run")
    parser.add_argument("--params", nargs="+", metavar="NAME",
                        help="constants to fit, each one the run must excite: V_s0 (or "
                        "K_f), K1, K2, K3 (or J_p, J_e, J_lambda); default: every one the "
                        "run excites")
    parser.add_argument("--rig-file", metavar="YAML",
                        help="the rig file the run was made with (default: the installed "
                        "config/helicopter.yaml); the overlay's base")
    parser.add_argument("-o", "--output", metavar="YAML", default="rig_overlay.yaml",
                        help="the rig overlay to write (default: rig_overlay.yaml)")
    parser.add_argument("--window", type=float, default=2.0, metavar="S",
                        help="length of the fit's windows, s (default 2)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    base = Path(args.rig_file) if args.rig_file else default_rig_file()
    try:
        rig = load_rig(base)
        bag, result = identify_bag(args.bag, rig, args.params, window=args.window)
    except (bagio.BagError, RigConfigError) as err:
        print(f"heli identify: {err}", file=sys.stderr)
        return 2
    except ident.IdentificationError as err:
        print(f"heli identify: {args.bag}: {err}", file=sys.stderr)
        return 2
    if not result.fitted:
        why = "; ".join(f"{k}: {v}" for k, v in result.refused.items())
        print(f"heli identify: {args.bag}: excites none of the constants: {why}",
              file=sys.stderr)
        return 2
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(overlay_text(result, base, bag.bag, rig))
    if args.json:
        print(json.dumps({**result.as_dict(), "overlay": str(out)}, indent=2))
    else:
        print(table(result, rig))
        print(f"rig overlay: {out.resolve()}")
    return 0
