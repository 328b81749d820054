"""Rig files, one per physical rig: its constants (an overlay of config/helicopter.yaml,
as `heli identify` writes one) and, under `hardware:`, its wiring to the board (the
bridge's parameters: board, channels, encoder signs, offsets, watchdog), so that
`heli up <scenario> --plant q8_usb --rig FILE` never retypes them per scenario.

    base: helicopter.yaml        # the model's numbers; a relative path from this file
    rig:
      v_s0: 7.2                  # what differs on this rig
    hardware:
      board_identifier: "0"
      encoder_signs: [1, -1, 1]
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_common.params_file import ParamsFileError

#: The example rig file, found where scenarios are (heli_common.scenario.config_dirs).
EXAMPLE = "rig_q8usb.yaml"
HARDWARE = "hardware"


@dataclass(frozen=True)
class RigFile:
    path: Path  # absolute: every node of the run reads it as its rig_file
    hardware: dict[str, Any]  # the bridge's parameters, nested keys joined with dots


def default_rig_file() -> Path:
    """The example rig file, config/rig_q8usb.yaml, where scenarios are looked up."""
    from heli_common.scenario import config_dirs

    for d in config_dirs():
        if (d / EXAMPLE).is_file():
            return d / EXAMPLE
    raise ParamsFileError(f"no {EXAMPLE} in {[str(d) for d in config_dirs()]}; "
                          "name this rig's file with --rig FILE")


def load_rig_file(path: str | os.PathLike) -> RigFile:
    """A rig file checked: its constants load as a rig (heli_plant.model.load_rig) and
    `hardware:` is a mapping; its keys are checked by the bridge, which declares them.
    A file that cannot be used raises ParamsFileError naming the file and the key."""
    import yaml

    from heli_plant.model import RigConfigError, load_rig

    path = Path(path).resolve()
    try:
        load_rig(path)
    except RigConfigError as err:
        raise ParamsFileError(f"--rig: {err}") from None
    data = yaml.safe_load(path.read_text())
    hardware = data.get(HARDWARE)
    if not isinstance(hardware, dict) or not hardware:
        raise ParamsFileError(f"{path}: a rig file needs a mapping '{HARDWARE}:' with the "
                              "bridge's wiring (board_type, board_identifier, "
                              f"encoder_signs, ...); see config/{EXAMPLE}")
    flat: dict[str, Any] = {}
    _flatten(hardware, "", flat)
    return RigFile(path, flat)


def _flatten(d: dict, prefix: str, out: dict) -> None:
    for key, value in d.items():
        if isinstance(value, dict):
            _flatten(value, f"{prefix}{key}.", out)
        else:
            out[f"{prefix}{key}"] = value
