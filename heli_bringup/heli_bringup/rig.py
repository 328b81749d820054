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

A file whose `base:` is itself a rig file (the overlay `heli identify --rig-file
rig3.yaml` writes) takes the base's wiring, under its own `hardware:` keys if it has
any: the identified constants fly on the same rig.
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
    `hardware:` (its own over its base's) is a mapping; its keys are checked by the
    bridge, which declares them. A file that cannot be used raises ParamsFileError
    naming the file and the key."""
    from heli_plant.model import RigConfigError, load_rig

    path = Path(path).resolve()
    try:
        load_rig(path)
    except RigConfigError as err:
        raise ParamsFileError(f"--rig: {err}") from None
    flat = _hardware(path, ())
    if not flat:
        raise ParamsFileError(f"{path}: a rig file needs a mapping '{HARDWARE}:' with the "
                              "bridge's wiring (board_type, board_identifier, "
                              f"encoder_signs, ...), or a base: that has one; see "
                              f"config/{EXAMPLE}")
    return RigFile(path, flat)


def _hardware(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    """The flattened `hardware:` of a rig file over its base's (load_rig has checked
    the chain of bases: it ends, and every file of it reads)."""
    import yaml

    data = yaml.safe_load(path.read_text())
    flat: dict[str, Any] = {}
    base = data.get("base")
    if isinstance(base, str) and base and path not in seen:
        base_path = Path(base) if Path(base).is_absolute() else path.parent / base
        flat = _hardware(base_path.resolve(), seen + (path,))
    own = data.get(HARDWARE)
    if own is not None and not isinstance(own, dict):
        raise ParamsFileError(f"{path}: '{HARDWARE}:' must be a mapping of the bridge's "
                              f"wiring, not {own!r}")
    _flatten(own or {}, "", flat)
    return flat


def _flatten(d: dict, prefix: str, out: dict) -> None:
    for key, value in d.items():
        if isinstance(value, dict):
            _flatten(value, f"{prefix}{key}.", out)
        else:
            out[f"{prefix}{key}"] = value


def write_encoder_signs(path: str | os.PathLike, signs: list[int]) -> None:
    """Set `hardware: encoder_signs:` of a rig file to signs, the rest of the file as it
    was (its comments, keys and layout: ruamel.yaml's round trip). A file whose wiring
    comes from its base gets a `hardware:` of its own holding the signs."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    yaml = YAML()  # round-trip: comments and order kept
    yaml.preserve_quotes = True
    path = Path(path)
    data = yaml.load(path.read_text())
    hardware = data.get(HARDWARE)
    if hardware is None:
        hardware = data[HARDWARE] = CommentedMap()
    current = hardware.get("encoder_signs")
    if isinstance(current, list) and len(current) == len(signs):
        for i, sign in enumerate(signs):
            current[i] = int(sign)  # in place: the list keeps its style and comment
    else:
        seq = CommentedSeq(int(s) for s in signs)
        seq.fa.set_flow_style()
        hardware["encoder_signs"] = seq
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        yaml.dump(data, f)
    os.replace(tmp, path)
