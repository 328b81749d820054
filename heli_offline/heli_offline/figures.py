"""A sweep's files and figures, drawn from the CSV alone so that `--replot` can redraw them.

sweep.csv and sweep.parquet (a row per design), sweep.json (what was swept), and:
- vs_<parameter>.png: each chosen metric against each varied parameter;
- pareto.png: two metrics against each other, the designs no other beats in both (lower is
  better; a steady-state error counts by its size) joined as the front, the lab's design
  marked.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

#: Columns every row of sweep.csv has before the parameters.
HEAD = ("design", "lab", "status", "reason", "engine")
#: Metrics drawn against each parameter, when the rows have them (and the Pareto pair).
OVERVIEW = ("rise_time", "overshoot_pct", "settling_time", "steady_state_error",
            "peak_voltage", "saturated_s", "time_on_stop_s")


def default_pareto(rows: Sequence[dict]) -> list[str]:
    """The first step's settling time against the peak voltage: speed against effort."""
    keys = _metrics(rows)
    settling = [k for k in keys if k.endswith("_settling_time")]
    return [settling[0] if settling else keys[0], "peak_voltage"]


def _metrics(rows: Sequence[dict]) -> list[str]:
    """The metric columns: numbers that are no parameter (parameters are node.name)."""
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return ["peak_voltage"]
    return [k for k, v in ok[0].items() if k not in HEAD and k != "wall_s" and "." not in k
            and isinstance(v, (int, float)) and not isinstance(v, bool)]


def pareto_front(a: Sequence[float], b: Sequence[float]) -> list[int]:
    """Return the indices of the points no other beats in both (lower is better), by increasing
    a."""
    order = sorted((i for i in range(len(a)) if math.isfinite(a[i]) and math.isfinite(b[i])),
                   key=lambda i: (a[i], b[i]))
    front, best = [], math.inf
    for i in order:
        if b[i] < best:
            front.append(i)
            best = b[i]
    return front


def save(rows: Sequence[dict], spec: dict, out: Path) -> list[Path]:
    """sweep.csv, sweep.parquet, sweep.json and the figures in out."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    frame = pd.DataFrame(list(rows))
    csv = out / "sweep.csv"
    frame.to_csv(csv, index=False)
    written = [csv]
    try:
        frame.to_parquet(out / "sweep.parquet", index=False)
        written.append(out / "sweep.parquet")
    except ImportError:  # no pyarrow: the CSV holds the same
        pass
    (out / "sweep.json").write_text(json.dumps(spec, indent=2) + "\n")
    written.append(out / "sweep.json")
    return written + draw(out)


def draw(out: Path) -> list[Path]:
    """The figures of out/sweep.csv, as sweep.json says what was swept."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    spec = json.loads((out / "sweep.json").read_text())
    frame = pd.read_csv(out / "sweep.csv")
    params = spec["parameters"]
    ok = frame[frame["status"] == "ok"]
    lab = ok[ok["lab"]]
    metrics = [c for c in ok.columns if any(c.endswith(m) or c == m for m in OVERVIEW)
               and c not in params]
    written = []
    for p in params:
        if not pd.api.types.is_numeric_dtype(ok[p]):
            continue
        cols = 3
        rows_n = max(1, math.ceil(len(metrics) / cols))
        fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 2.8 * rows_n),
                                 squeeze=False)
        for ax, m in zip(axes.ravel(), metrics):
            ax.plot(ok[p], ok[m], ".", ms=4, alpha=0.6)
            ax.plot(lab[p], lab[m], "r*", ms=12, label="lab design")
            ax.set_xlabel(p)
            ax.set_ylabel(m, fontsize=8)
            ax.grid(True, alpha=0.3)
        for ax in axes.ravel()[len(metrics):]:
            ax.axis("off")
        axes[0, 0].legend(fontsize=8)
        fig.suptitle(f"{Path(spec['scenario']).stem}: metrics against {p}")
        fig.tight_layout(rect=(0, 0, 1, 0.97))
        path = out / f"vs_{_file(p)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    ma, mb = spec["pareto"]
    if ma in ok.columns and mb in ok.columns:
        a = [abs(v) if "steady_state_error" in ma else v for v in ok[ma].tolist()]
        b = [abs(v) if "steady_state_error" in mb else v for v in ok[mb].tolist()]
        front = pareto_front(a, b)
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.plot(a, b, ".", ms=4, alpha=0.5, label="designs")
        ax.plot([a[i] for i in front], [b[i] for i in front], "k-o", ms=4, lw=1,
                label="Pareto front")
        labs = [i for i, is_lab in enumerate(ok["lab"].tolist()) if is_lab]
        ax.plot([a[i] for i in labs], [b[i] for i in labs], "r*", ms=14, label="lab design")
        ax.set_xlabel(("|%s|" if "steady_state_error" in ma else "%s") % ma)
        ax.set_ylabel(("|%s|" if "steady_state_error" in mb else "%s") % mb)
        ax.grid(True, alpha=0.3)
        ax.legend()
        ax.set_title(f"{Path(spec['scenario']).stem}: {len(ok)} designs")
        fig.tight_layout()
        path = out / "pareto.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _file(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name).strip("_")


def table(rows: Sequence[dict], params: Sequence[str], shown: Sequence[str],
          limit: int) -> str:
    """The lab's row and the first `limit` others: parameters and the chosen metrics."""
    cols = ["design"] + list(params) + [m for m in shown] + ["status"]
    picked = [r for r in rows if r["lab"]] + [r for r in rows if not r["lab"]][:limit]

    def cell(v) -> str:
        if isinstance(v, bool):
            return "lab" if v else ""
        if isinstance(v, float):
            return "—" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    text = [[cell(r.get(c, "")) if c != "design" else
             f"{r['design']}{' (lab)' if r['lab'] else ''}" for c in cols] for r in picked]
    width = [max(len(c), *(len(t[i]) for t in text)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, width))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(t, width)) for t in text]
    if len(rows) > len(picked):
        lines.append(f"... {len(rows) - len(picked)} more in sweep.csv")
    return "\n".join(lines)
