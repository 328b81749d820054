"""Pre-flight on the emulated board: `heli doctor --board` checks SDK, board, watchdog
and clock and always closes the board at 0 V; `heli rig check` decides each encoder's
sign from a person's movement by hand, writes a wrong one right into the rig file
(its comments kept), and refuses a movement too small to tell, naming it."""

from __future__ import annotations

import math
import os
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest

from heli_bringup import rig_check
from heli_bringup.rig import load_rig_file
from heli_doctor import board as doctor_board
from heli_doctor.doctor import FAIL, OK, WARN
from heli_hardware.board import BoardConfig, SdkMissing
from heli_hardware.directions import MOVEMENTS, DirectionRefused, decide
from heli_hardware.emulated import open_emulated_board
from heli_plant.encoder import Encoders
from heli_plant.model import load_rig

CONFIG = Path(__file__).resolve().parents[1] / "config"


# -- heli doctor --board ------------------------------------------------------------------

def _emulated(**kw):
    rig = load_rig()
    config = BoardConfig(rate_hz=500.0, board_type="emulated", reset_encoders=False)
    return open_emulated_board(config, rig, encoders=Encoders.of_rig(rig), **kw)


def test_the_emulated_board_passes_every_board_check_and_is_closed_at_0_V():
    boards = []

    def opener():
        boards.append(_emulated())
        return boards[-1]

    found = doctor_board.board_checks("emulated", opener=opener, seconds=0.2)
    assert [c.name for c in found] == ["board sdk", "board open", "board watchdog",
                                       "board clock", "board close"]
    assert all(c.status in (OK, WARN) for c in found), found
    assert found[3].status == OK or "--rt" in found[3].fix  # a busy host may jitter
    assert "500 Hz" in found[3].found and "period" in found[3].found
    card = boards[0].card
    assert card.closed and card.last_analog == [0.0, 0.0] and card.max_abs_written == 0.0
    assert "watchdog expired" in card.events  # it was seen expiring, then cleared


def test_a_missing_sdk_says_what_to_install_and_no_board_is_opened():
    def load(kind):
        raise SdkMissing(f"board_type={kind!r} needs ... cannot be loaded here "
                         "(OSError: libhil.so: cannot open shared object file)")
    opened = []
    found = doctor_board.board_checks("q8_usb:0", load=load, opener=lambda: opened.append(1))
    assert [c.status for c in found] == [FAIL] and not opened
    assert "libhil.so" in found[0].found
    assert "quanser" in found[0].fix and "docs/real-rig.md#what-to-install" in found[0].fix


def test_a_board_that_does_not_open_fails_with_the_sdks_reason():
    def opener():
        raise RuntimeError("cannot open HIL board 'q8_usb' '0': device not found")
    found = doctor_board.board_checks("q8_usb:0", load=lambda kind: None, opener=opener)
    assert [c.status for c in found] == [OK, FAIL]
    assert "device not found" in found[1].found and "plugged in" in found[1].fix


def test_a_watchdog_that_never_expires_fails_and_the_board_still_closes_at_0_V():
    board = _emulated()
    board.card.watchdog_is_expired = lambda: False  # a board whose watchdog does nothing
    board.write(1.0, 1.0)
    found = doctor_board.board_checks("emulated", opener=lambda: board, seconds=0.05)
    by_name = {c.name: c for c in found}
    assert by_name["board watchdog"].status == FAIL
    assert "did not expire" in by_name["board watchdog"].found
    assert by_name["board close"].status == OK
    assert board.card.closed and board.card.last_analog == [0.0, 0.0]


def test_a_clock_off_the_sample_rate_fails_and_jitter_is_measured():
    even = [k * 0.002 for k in range(101)]
    f = doctor_board.clock_figures(even, 500.0)
    assert f["period_ms"] == pytest.approx(2.0) and f["max_ms"] == pytest.approx(0.0, abs=1e-9)
    board = _emulated(realtime=False)  # virtual time: as fast as read
    ticks = iter(k * 0.0021 for k in range(10_000))  # a clock 5 % slow
    slow = doctor_board.check_clock(board, seconds=0.1, clock=lambda: next(ticks))
    assert slow.status == FAIL and "2.1000 ms" in slow.found and "rate_hz" in slow.fix
    assert doctor_board.check_close(board).status == OK


def test_the_board_is_checked_as_the_rig_file_wires_it():
    rig = load_rig_file(CONFIG / "rig_q8usb.yaml").hardware
    found = doctor_board.board_checks("emulated", {**rig, "rate_hz": 250.0}, seconds=0.1)
    assert "250 Hz" in found[3].found and found[4].status == OK, found
    assert doctor_board.board_config("q8_usb", "2", rig, 500.0).watchdog_digital_channels \
        == tuple(range(8))
    wrong = doctor_board.board_checks("emulated", {"analog_channels": [0, 0]})
    assert wrong[0].status == FAIL and "analog_channels" in wrong[0].found


def test_a_board_not_named_type_id_is_refused_with_the_form():
    found = doctor_board.board_checks("q8 usb")
    assert found[0].status == FAIL and "TYPE:ID" in found[0].found


def test_heli_doctor_board_emulated_prints_each_board_check():
    out = subprocess.run(["heli", "doctor", "--no-ring", "--board", "emulated"],
                         capture_output=True, text=True, timeout=120, env=dict(os.environ))
    for name in ("board sdk", "board open", "board watchdog", "board clock", "board close"):
        assert name in out.stdout, out.stdout + out.stderr
    assert "board" not in out.stdout.splitlines()[-1]  # none of them stops a lab run


# -- heli rig check -------------------------------------------------------------------------

RIG_FILE_TEXT = """\
# rig 3 of the lab: its hover voltage measured 2026-11-02
base: {base}
rig: {{v_s0: 6.9}}   # measured
hardware:
  board_identifier: "3"
  counts_per_rev: [4096, 4096, 8192]
  # +1: the counts grow as the model's angle grows
  encoder_signs: [1, 1, 1]
  board_watchdog: 0.1   # s
"""


def _rig_file(tmp_path, signs="[1, 1, 1]"):
    path = tmp_path / "rig3.yaml"
    path.write_text(RIG_FILE_TEXT.format(base=CONFIG / "helicopter.yaml")
                    .replace("[1, 1, 1]", signs))
    return path


def _wired(true_signs):
    """An emulated board whose encoders count with true_signs (the rig as it is
    wired), opened as heli rig check opens the rig file's board."""
    def open_board(rig_file, plant):
        rig = load_rig(rig_file.path)
        config = BoardConfig(rate_hz=500.0, board_type="emulated", reset_encoders=False)
        board = open_emulated_board(config, rig, realtime=False,
                                    encoders=Encoders.of_rig(rig, signs=true_signs))
        boards.append(board)
        return board, Encoders.of_rig(rig, signs=rig_file.hardware["encoder_signs"])
    boards = []
    return open_board, boards


def _person(boards, moves):
    """A person at the rig: at each prompt of a movement, moves that angle by hand by
    moves[angle] rad (back onto the stop before the next)."""
    said, rest = [], []

    def ask(prompt):
        said.append(prompt)
        card = boards[-1].card
        rest[:] = rest or card.state
        for m in MOVEMENTS:
            if m.prompt in prompt:
                card.move_by_hand(m.angle, moves.get(m.angle, 0.0))
                return ""
        if "at rest on its lower stop" in prompt:
            for name, i in (("pitch", 0), ("elevation", 2), ("travel", 4)):
                card.move_by_hand(name, rest[i] - card.state[i])
        return ""
    return ask, said


def test_rig_check_finds_the_elevation_encoder_counting_backwards_and_fixes_the_file(
        tmp_path):
    path = _rig_file(tmp_path)
    open_board, boards = _wired(true_signs=(1, -1, 1))
    ask, said = _person(boards, {"elevation": 0.3, "pitch": 0.35, "travel": 0.5})
    args = SimpleNamespace(rig=str(path), plant="emulated", yes=True)
    assert rig_check.run(args, open_board=open_board, ask=ask) == 0
    assert load_rig_file(path).hardware["encoder_signs"] == [1, -1, 1]
    text = path.read_text()
    # everything else as it was: comments, other keys, the list's flow style
    assert text == RIG_FILE_TEXT.format(base=CONFIG / "helicopter.yaml").replace(
        "encoder_signs: [1, 1, 1]", "encoder_signs: [1, -1, 1]")
    assert any("elevation must grow" in p for p in said)
    card = boards[0].card
    assert card.closed and card.max_abs_written == 0.0  # motors never driven


def test_rig_check_refuses_a_person_who_does_not_move_naming_the_movement(tmp_path, capsys):
    path = _rig_file(tmp_path, signs="[-1, 1, 1]")
    before = path.read_text()
    open_board, boards = _wired(true_signs=(1, 1, 1))
    ask, _ = _person(boards, {})  # nobody lifts anything
    args = SimpleNamespace(rig=str(path), plant="emulated", yes=True)
    assert rig_check.run(args, open_board=open_board, ask=ask) == 1
    out = capsys.readouterr().out
    assert "refused: elevation: encoder channel 1 moved 0.0 deg" in out, out
    assert "lift the head" in out and "unchanged" in out
    assert path.read_text() == before and boards[0].card.closed


def test_a_movement_another_encoder_saw_more_of_is_refused_as_swapped_wires():
    elevation = MOVEMENTS[0]
    with pytest.raises(DirectionRefused, match=r"channel 0 \(pitch\) moved .*swapped wires"):
        decide(elevation, (0, 0, 0), (400, 100, 0), (4096, 4096, 8192), (0, 1, 2), (1, 1, 1))
    d = decide(elevation, (0, 0, 0), (3, -300, 0), (4096, 4096, 8192), (0, 1, 2), (1, 1, 1))
    assert d.sign == -1 and d.changed and d.radians == pytest.approx(300 * 2 * math.pi / 4096)


def test_the_written_signs_are_asked_for_unless_yes_and_no_keeps_the_file(tmp_path):
    path = _rig_file(tmp_path)
    before = path.read_text()
    open_board, boards = _wired(true_signs=(-1, 1, 1))
    ask, said = _person(boards, {"elevation": 0.3, "pitch": 0.35, "travel": 0.5})
    args = SimpleNamespace(rig=str(path), plant="emulated", yes=False)
    assert rig_check.run(args, open_board=open_board, ask=ask) == 1  # "" is no
    assert any("[y/N]" in p and "[-1, 1, 1]" in p for p in said)
    assert path.read_text() == before


def test_heli_rig_check_reads_its_answers_from_stdin_and_refuses_no_movement(tmp_path):
    path = _rig_file(tmp_path)
    before = path.read_text()
    out = subprocess.run(["heli", "rig", "check", "--rig", str(path), "--plant", "emulated"],
                         input="\n" * 6, capture_output=True, text=True, timeout=60,
                         env=dict(os.environ))
    assert out.returncode == 1, out.stdout + out.stderr
    assert "refused: elevation" in out.stdout and "less than the 3 deg" in out.stdout
    assert path.read_text() == before


def test_an_identified_overlay_over_a_rig_file_flies_with_its_wiring(tmp_path):
    path = _rig_file(tmp_path, signs="[1, -1, 1]")
    overlay = tmp_path / "rig3_identified.yaml"
    overlay.write_text(f"# written by heli identify\nbase: {path}\nrig:\n  v_s0: 7.1\n")
    rig = load_rig_file(overlay)
    assert rig.hardware["encoder_signs"] == [1, -1, 1]
    assert rig.hardware["board_identifier"] == "3"
    assert load_rig(overlay).params.v_s0 == 7.1
    own = tmp_path / "own.yaml"
    own.write_text(f"base: {path}\nrig: {{}}\nhardware: {{board_identifier: '4'}}\n")
    assert load_rig_file(own).hardware["board_identifier"] == "4"
    assert load_rig_file(own).hardware["board_watchdog"] == 0.1


# -- docs/real-rig.md: every heli command in it can be typed ----------------------------------

def test_every_heli_command_of_the_rig_checklist_parses_as_typed():
    from docs_commands import heli_commands, refused

    commands = heli_commands((CONFIG.parent / "docs" / "real-rig.md").read_text())
    assert any(c.startswith("heli rig check") for c in commands), commands
    assert any("--board q8_usb:0" in c for c in commands), commands
    assert refused(commands) == []
