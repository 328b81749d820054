"""Behaviour kept bit for bit: `heli design --json` of every params file and the bag `heli
sim` writes of every lockstep scenario (the offline engine, message for message the
lockstep graph's) against the goldens in test/golden/ (test/goldens.py; a change of
behaviour made on purpose writes them anew: `python test/goldens.py`)."""

from __future__ import annotations

import json

import goldens
import pytest


def test_every_config_and_lockstep_scenario_has_a_golden():
    design = sorted(p.name for p in goldens.DESIGN_DIR.glob("*.json"))
    sim = sorted(p.name for p in goldens.SIM_DIR.glob("*.json"))
    assert design == sorted(goldens.design_path(c).name for c in goldens.configs())
    assert sim == sorted(goldens.sim_path(s).name for s in goldens.lockstep_scenarios())
    assert sim, "no lockstep scenario found in config/"


@pytest.mark.parametrize("config", goldens.configs())
def test_design_json_is_byte_identical(config):
    golden = json.loads(goldens.design_path(config).read_text())
    assert goldens.design_output(config) == golden


@pytest.mark.parametrize("scenario", goldens.lockstep_scenarios())
def test_sim_bag_is_bit_identical(scenario):
    golden = json.loads(goldens.sim_path(scenario).read_text())
    now = goldens.sim_digest(scenario)
    assert now["exit"] == golden["exit"], f"{scenario}: heli sim exit {now['exit']}"
    assert now["topics"].keys() == golden["topics"].keys()
    differ = {topic: (now["topics"][topic], want)
              for topic, want in golden["topics"].items() if now["topics"][topic] != want}
    assert not differ, f"{scenario}: topics whose messages or stamps changed: {sorted(differ)}"
