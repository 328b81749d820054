"""The behaviour goldens: `heli design --json` of every config/*.yaml and a digest of each
lockstep scenario's bag as `heli sim --record` writes it, computed here and kept in
test/golden/ (test_goldens.py compares). `python test/goldens.py` writes them anew.

A bag's digest is per topic: the message count and the SHA-256 over each message's bag
stamp (8 bytes, little-endian) and its CDR bytes, in the bag's order.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"
GOLDEN = Path(__file__).resolve().parent / "golden"
DESIGN_DIR = GOLDEN / "design"
SIM_DIR = GOLDEN / "sim"


def configs() -> list[str]:
    """Every params file of config/, by name."""
    return sorted(p.name for p in CONFIG.glob("*.yaml"))


def lockstep_scenarios() -> list[str]:
    """The scenarios heli sim flies: those of config/ whose mode is lockstep."""
    from heli_common.params_file import ParamsFileError
    from heli_common.scenario import ScenarioError, load_scenario

    out = []
    for name in configs():
        try:
            scenario = load_scenario(str(CONFIG / name))
        except (ScenarioError, ParamsFileError):
            continue  # a rig file, or a params file with no scenario section
        if scenario.mode == "lockstep":
            out.append(Path(name).stem)
    return out


def _args(verb, argv: list[str]) -> argparse.Namespace:
    """argv parsed as the verb's own arguments, as `heli <verb>` parses them."""
    parser = argparse.ArgumentParser()
    verb.add_arguments(parser)
    return parser.parse_args(argv)


def design_output(config: str) -> dict:
    """{"exit": code, "stdout": text} of `heli design --json config/<config>`."""
    from heli_analysis import design

    out = io.StringIO()
    args = _args(design, [str(CONFIG / config), "--json"])
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = design.run(args)
    return {"exit": code, "stdout": out.getvalue()}


def bag_digest(bag: Path) -> dict[str, dict]:
    """{topic: {"type", "count", "sha256"}} over the bag's stamps and bytes, in order."""
    from rosbags.rosbag2 import Reader

    out: dict[str, dict] = {}
    hashes: dict = {}
    with Reader(bag) as reader:
        for conn, t, raw in reader.messages():
            entry = out.setdefault(conn.topic, {"type": conn.msgtype, "count": 0})
            h = hashes.setdefault(conn.topic, hashlib.sha256())
            h.update(int(t).to_bytes(8, "little", signed=True))
            h.update(bytes(raw))
            entry["count"] += 1
    for topic, h in hashes.items():
        out[topic]["sha256"] = h.hexdigest()
    return dict(sorted(out.items()))


def sim_digest(scenario: str) -> dict:
    """{"exit": code, "topics": bag_digest} of `heli sim <scenario> --record`."""
    from heli_offline import sim

    with tempfile.TemporaryDirectory(prefix="heli-golden-") as tmp:
        bag = Path(tmp) / "bag"
        args = _args(sim, [str(CONFIG / f"{scenario}.yaml"), "--record", str(bag), "--json"])
        with contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            code = sim.run(args)
        return {"exit": code, "topics": bag_digest(bag) if code == 0 else {}}


def design_path(config: str) -> Path:
    return DESIGN_DIR / f"{Path(config).stem}.json"


def sim_path(scenario: str) -> Path:
    return SIM_DIR / f"{scenario}.json"


def dump(value: dict) -> str:
    return json.dumps(value, indent=2, sort_keys=True) + "\n"


def main() -> int:
    DESIGN_DIR.mkdir(parents=True, exist_ok=True)
    SIM_DIR.mkdir(parents=True, exist_ok=True)
    for stale in list(DESIGN_DIR.glob("*.json")) + list(SIM_DIR.glob("*.json")):
        stale.unlink()
    for config in configs():
        design_path(config).write_text(dump(design_output(config)))
        print(f"wrote {design_path(config).relative_to(ROOT)}")
    for scenario in lockstep_scenarios():
        sim_path(scenario).write_text(dump(sim_digest(scenario)))
        print(f"wrote {sim_path(scenario).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
