"""`heli rig check --rig FILE [--plant q8_usb|emulated] [--yes]`: the encoders'
directions checked by hand, motors off, and written into the rig file.

The board named by the rig file's wiring is opened (0 V written, no sample task, no
voltage ever written but 0), and a person is walked through three movements
(heli_hardware.directions): lift the head, tilt the front motor up, push the arm the
positive travel way. The counts before and after each decide that encoder's sign;
the signs are written into the rig file's `hardware: encoder_signs`, the rest of the
file kept. The prompts read standard input (a line for each Enter), so a script
can answer them; `--yes` writes without asking.

Exit status 0: the signs checked (and written where they differed); 1: a movement
refused (too small to tell, or seen by another encoder), nothing written; 2: a rig
file or board that cannot be used.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from heli_bringup.rig import RigFile, default_rig_file, load_rig_file, write_encoder_signs
from heli_common.params_file import ParamsFileError

PLANTS = ("q8_usb", "emulated")


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="rig_verb", metavar="CHECK")
    sub.required = True
    check = sub.add_parser("check", help="check the encoders' directions by hand and write "
                           "their signs into the rig file",
                           description="check the encoders' directions by hand (motors "
                           "off) and write their signs into the rig file")
    check.add_argument("--rig", metavar="FILE",
                       help="the rig file (default: the example config/rig_q8usb.yaml)")
    check.add_argument("--plant", choices=PLANTS,
                       help="the board to read (default: the rig file's board_type)")
    check.add_argument("--yes", action="store_true",
                       help="write the signs without asking")


def board_for(rig_file: RigFile, plant: str | None):
    """The rig file's board opened for reading (HilBoard), with the encoders it is wired
    with; emulated: the rig file's rig behind an emulated board at rest on its stop."""
    from heli_hardware.board import BoardConfig, HilBoard
    from heli_hardware.emulated import EMULATED, open_emulated_board
    from heli_plant.encoder import Encoders
    from heli_plant.model import load_rig

    hw = rig_file.hardware
    rig = load_rig(rig_file.path)
    kind = plant or str(hw.get("board_type", "q8_usb"))
    config = BoardConfig(
        rate_hz=float(hw.get("rate_hz", 1.0 / rig.params.sample_time)), board_type=kind,
        identifier=str(hw.get("board_identifier", "0")),
        encoder_channels=tuple(int(c) for c in hw.get("encoder_channels", (0, 1, 2))),
        analog_channels=tuple(int(c) for c in hw.get("analog_channels", (0, 1))),
        reset_encoders=False)
    encoders = Encoders.of_rig(rig, counts_per_rev=hw.get("counts_per_rev"),
                               signs=hw.get("encoder_signs", (1, 1, 1)))
    if kind == EMULATED:
        board = open_emulated_board(config, rig, encoders=encoders, realtime=False)
    else:
        board = HilBoard.open_quanser(config)
    return board, encoders


def check(rig_file: RigFile, board, encoders, ask: Callable[[str], object],
          say: Callable[[str], object] = print, yes: bool = False) -> int:
    """The walk-through on an opened board, the signs written into rig_file when they
    differ (asked first unless yes); the board closed at 0 V whatever happens."""
    from heli_hardware.directions import DirectionRefused, check_directions, signs_of

    file_signs = [int(s) for s in rig_file.hardware.get("encoder_signs", (1, 1, 1))]
    say(f"heli rig check: {rig_file.path}, board {board.config.board_type} "
        f"{board.config.identifier}, encoder channels {list(board.config.encoder_channels)}")
    say("The amplifier OFF: nothing reaches the motors while you move the rig by hand.")
    try:
        board.write(0.0, 0.0)
        directions = check_directions(board.peek_counts, ask, encoders.counts_per_rev,
                                      board.config.encoder_channels, file_signs, say)
    except DirectionRefused as err:
        say(f"refused: {err}; {rig_file.path} is unchanged")
        return 1
    finally:
        for problem in board.shutdown():
            say(f"closing the board: {problem}")
    signs = signs_of(directions, file_signs)
    if signs == file_signs:
        say(f"encoder_signs {signs}: as {rig_file.path} has them, nothing to write")
        return 0
    if not yes:
        answer = str(ask(f"write encoder_signs {signs} into {rig_file.path} "
                         f"(it has {file_signs})? [y/N]") or "")
        if answer.strip().lower() not in ("y", "yes"):
            say(f"not written: {rig_file.path} keeps encoder_signs {file_signs}")
            return 1
    write_encoder_signs(rig_file.path, signs)
    say(f"encoder_signs {signs} written into {rig_file.path} (it had {file_signs})")
    return 0


def _ask(prompt: str) -> str:
    print(prompt, end=" ", flush=True)
    line = sys.stdin.readline()
    if not line:
        raise EOFError("standard input ended before the walk-through did")
    return line.rstrip("\n")


def run(args, open_board=board_for, ask: Callable[[str], object] = _ask) -> int:
    """The verb; open_board(rig_file, plant) -> (board, encoders), ask(prompt) -> the
    person's answer (a test gives its own, moving the emulated rig)."""
    from heli_hardware.board import SdkMissing

    try:
        rig_file = load_rig_file(Path(args.rig) if args.rig else default_rig_file())
        board, encoders = open_board(rig_file, args.plant)
    except (ParamsFileError, SdkMissing, ValueError) as err:
        print(f"heli rig check: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # the board did not open
        print(f"heli rig check: {err}", file=sys.stderr)
        return 2
    try:
        return check(rig_file, board, encoders, ask, yes=args.yes)
    except EOFError as err:
        print(f"heli rig check: {err}; {rig_file.path} is unchanged", file=sys.stderr)
        return 1
