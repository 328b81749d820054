"""The lab's Foxglove layout (layouts/heli_lab.json), generated from this module.

Each reference with the measured, estimated and true response, the elevation, the motor
voltages applied and commanded against the rig's limits, the Parameters panel and the gains
in force. Plots are on header stamps, so the layout draws a live bridge and a `heli up
--record` bag alike. The commanded voltages and limits come from a user script over
/heli/voltages; v_max is the rig file's. `python -m heli_foxglove.layout FILE` writes it; a
test checks the committed one against this module.
"""

from __future__ import annotations

import json
import sys

import foxglove.layouts as fl

from heli_common import topics
from heli_common.plot_styles import (
    LIMIT_COLOR,
    SOURCE_STYLE,
    SOURCE_TOPICS,
    TITLES,
    UNITS,
    VOLTAGE_STYLE,
    VOLTAGES_TITLE,
)

SCRIPT_TOPIC = "/foxglove_script/heli_voltages"
#: (source topic, legend, colour, dashed), in the scope's order and pens.
SOURCES = tuple((SOURCE_TOPICS[source], *pen) for source, pen in SOURCE_STYLE.items())
#: (field, title, unit, with the reference)
STATE_PLOTS = tuple((field, TITLES[field], UNITS[field], with_reference)
                    for field, with_reference in (("pitch", True), ("elevation_rate", True),
                                                  ("travel_rate", True), ("elevation", False)))

SCRIPT = """\
// heli: the commanded motor voltages of /heli/voltages, V_f = (v_s + v_d) / 2 and
// V_b = (v_s - v_d) / 2, and the rig's limits +-v_max to draw beside them.
import { Input } from "./types";

type Output = {
  header: Input<"/heli/voltages">["message"]["header"];
  v_f_cmd: number;
  v_b_cmd: number;
  v_max: number;
  v_min: number;
};

export const inputs = ["/heli/voltages"];
export const output = "%(output)s";
const V_MAX = %(v_max)r;

export default function script(event: Input<"/heli/voltages">): Output {
  const v = event.message;
  return {
    header: v.header,
    v_f_cmd: (v.v_s + v.v_d) / 2,
    v_b_cmd: (v.v_s - v.v_d) / 2,
    v_max: V_MAX,
    v_min: -V_MAX,
  };
}
"""


def _series(path: str, label: str, color: str, dashed: bool = False, *,
            step: bool = False, dotted: bool = False) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, color=color, enabled=True,
                         timestamp_method="headerStamp", line_size=1.0,
                         line_style="dotted" if dotted else "dashed" if dashed else "solid",
                         line_interpolation="step" if step else None)


def state_plot(field: str, title: str, unit: str, with_reference: bool) -> dict:
    paths = [_series(f"{topic}.{field}", label, color, dashed, step=topic == topics.REFERENCE)
             for topic, label, color, dashed in SOURCES
             if with_reference or topic != topics.REFERENCE]
    return _config(fl.PlotConfig(paths=paths, show_legend=True, legend_display="floating",
                                 y_axis_label=unit, is_synced=True), title)


def voltage_plot() -> dict:
    paths = [_series(f"{topic}.{field}", *VOLTAGE_STYLE[field]) for topic, field in (
        (topics.MEASUREMENT, "v_f"), (topics.MEASUREMENT, "v_b"),
        (SCRIPT_TOPIC, "v_f_cmd"), (SCRIPT_TOPIC, "v_b_cmd"))]
    paths += [_series(f"{SCRIPT_TOPIC}.v_max", "+v_max", LIMIT_COLOR, dotted=True),
              _series(f"{SCRIPT_TOPIC}.v_min", "-v_max", LIMIT_COLOR, dotted=True)]
    return _config(fl.PlotConfig(paths=paths, show_legend=True, legend_display="floating",
                                 y_axis_label=UNITS["v_f"], is_synced=True), VOLTAGES_TITLE)


def _config(config: fl.PlotConfig, title: str) -> dict:
    out = json.loads(config.to_json())
    out["foxglovePanelTitle"] = title
    return out


def _stack(ids: list[str], direction: str = "column"):
    """The app's mosaic tree: ids one after another, each an equal share."""
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _stack(ids[1:], direction), "direction": direction,
            "splitPercentage": round(100.0 / len(ids), 3)}


def build(v_max: float) -> dict:
    """The layout as the app's Export/Import from file… format."""
    configs = {}
    plots = []
    for i, spec in enumerate(STATE_PLOTS):
        plots.append(f"Plot!heli{i}")
        configs[plots[-1]] = state_plot(*spec)
    plots.append("Plot!helivolt")
    configs[plots[-1]] = voltage_plot()
    configs["Parameters!heli"] = {"title": "parameters (/controller, /estimator)"}
    configs["RawMessages!helictl"] = {"topicPath": topics.CONTROLLER_STATUS,
                                      "diffEnabled": False, "expansion": "all"}
    configs["RawMessages!heliest"] = {"topicPath": topics.ESTIMATOR_STATUS,
                                      "diffEnabled": False, "expansion": "all"}
    side = _stack(["Parameters!heli", "RawMessages!helictl", "RawMessages!heliest"])
    return {
        "configById": configs,
        "globalVariables": {},
        "userNodes": {"heli-voltages": {
            "name": "heli voltages",
            "sourceCode": SCRIPT % {"output": SCRIPT_TOPIC, "v_max": float(v_max)}}},
        "playbackConfig": {"speed": 1.0},
        "layout": {"first": _stack(plots), "second": side, "direction": "row",
                   "splitPercentage": 70},
    }


def text(v_max: float) -> str:
    return json.dumps(build(v_max), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    from heli_plant.model import load_rig

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m heli_foxglove.layout FILE.json", file=sys.stderr)
        return 2
    with open(argv[0], "w") as f:
        f.write(text(load_rig().params.v_max))
    return 0


if __name__ == "__main__":
    sys.exit(main())
