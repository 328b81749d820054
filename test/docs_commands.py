"""The `heli` commands of a Markdown text's shell blocks, as a reader would type them."""

from __future__ import annotations

import shlex
from pathlib import Path

#: Words that end a command on a shell line.
OPERATORS = {"&", "&&", "||", "|", ";", ">", ">>", "2>", "2>&1", "<"}


def heli_commands(text: str) -> list[str]:
    """The `heli ...` commands of the shell blocks (```bash, ```sh, ```console) of a
    Markdown text: a backslash-continued line joined, a `$ ` prompt and a trailing
    comment dropped, cut at a shell operator (`&`, `|`, `;`, a redirection)."""
    out, inside, pending = [], False, ""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("```"):
            inside = stripped in ("```bash", "```sh", "```console") if not inside else False
            pending = ""
            continue
        if not inside:
            continue
        stripped = pending + stripped.removeprefix("$ ")
        if stripped.endswith("\\"):
            pending = stripped[:-1] + " "
            continue
        pending = ""
        if stripped.startswith("heli "):
            try:
                words = shlex.split(stripped, comments=True)
                cut = next((i for i, w in enumerate(words) if w in OPERATORS), len(words))
                out.append(shlex.join(words[:cut]))
            except ValueError as err:  # unbalanced quotes: the shell would refuse it too
                out.append(f"{stripped}  <{err}>")
    return out


def refused(commands: list[str]) -> list[tuple[str, str]]:
    """(command, why) of each command `heli`'s own parser refuses."""
    import contextlib
    import io

    from heli_bringup.cli import build_parser, find_verbs, parse_args

    verbs = find_verbs()
    out = []
    for command in commands:
        try:
            argv = shlex.split(command)[1:]
        except ValueError as err:
            out.append((command, str(err)))
            continue
        if not argv or argv[0] not in verbs:
            out.append((command, f"no verb {argv[0] if argv else ''!r}"))
            continue
        if verbs[argv[0]].passthrough:
            continue
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                parse_args(build_parser(verbs, argv[0]), argv)
        except SystemExit:
            out.append((command, err.getvalue().strip().splitlines()[-1]))
    return out


# -- running them -------------------------------------------------------------------------

#: Commands the doc tests do not run: (verb, a word one of its arguments holds or None,
#: why). The first rule that matches names the reason.
NOT_RUN = (
    ("up", None, "starts a node graph for seconds to minutes (test_up.py and the system "
     "tests fly it); its --record DIR gets the shared bag in its place"),
    ("demo", None, "flies every lab scenario as a node graph (test_demo.py)"),
    ("record", None, "a recorder node, until Ctrl-C (test_recorder.py)"),
    ("run", None, "a node, until Ctrl-C (test_param_cli.py runs each executable)"),
    ("foxglove", None, "a WebSocket server, until Ctrl-C (test_foxglove.py)"),
    ("scope", None, "a window, on a display (test_scope.py)"),
    ("rig", None, "a person turning the rig's joints by hand"),
    ("param", None, "a running node's parameters (test_param_cli.py starts one)"),
    ("sweep", None, "flies tens to hundreds of designs (test_sweep.py flies small grids)"),
    ("doctor", "q8_usb", "needs the rig's board"),
    ("doctor", "--clean-shm", "removes this machine's shared-memory files"),
    ("check", "--designs", "a folder of students' designs (test_grading_class.py)"),
    ("check", "--rigs", "flies a family of rigs (test_grading.py)"),
    ("check", "my_pkg.", "a package of the reader's own"),
    (None, "~/", "the reader's own files"),
    (None, "<", "a placeholder for the reader's own path"),
)

#: Files the documents assume the reader has, and the repository's file that stands in
#: (a rig file as one naming it as its base, so its own base resolves).
STAND_INS = {"my_design.yaml": "config/part3_lqr_integral.yaml",
             "design3.yaml": "config/part3_lqr_integral.yaml",
             "rig3.yaml": "config/rig_q8usb.yaml",
             "rig_overlay.yaml": "config/rig_q8usb.yaml"}
#: The namespace fields of a verb that name a run or bag it reads.
RUN_INPUTS = ("bag", "run_dir", "run", "compare")
#: Exit statuses that are a verb's answer, not a refusal: doctor's 1 reports this machine.
ANSWERS = {"doctor": (0, 1)}


def shape(command: str) -> tuple[str, ...]:
    """The verb and the options of command, its paths and values left out: two commands
    of one shape differ only in what they read and write."""
    argv = shlex.split(command)[1:]
    return (argv[0], *sorted(a for a in argv[1:] if a.startswith("-")))


def not_run(command: str) -> str | None:
    """Why the doc tests do not run command, or None when they do."""
    argv = shlex.split(command)[1:]
    for verb, word, why in NOT_RUN:
        if (verb is None or argv[:1] == [verb]) and \
                (word is None or any(word in a for a in argv[1:])):
            return why
    return None


def stand_in_inputs(argv: list[str], cwd: Path, root: Path, bag: Path) -> None:
    """Put in cwd what argv reads and a reader would have: the shared bag for a run it
    reads that is not there, a stand-in for a file of STAND_INS."""
    import shutil

    from heli_bringup.cli import build_parser, find_verbs, parse_args

    for word in argv:
        if word in STAND_INS and not (cwd / word).exists():
            source = root / STAND_INS[word]
            if "\nbase:" in "\n" + source.read_text():
                (cwd / word).write_text(f"base: {source}\nrig: {{}}\n")
            else:
                shutil.copy(source, cwd / word)
    verbs = find_verbs()
    if verbs[argv[0]].passthrough:
        return
    args = parse_args(build_parser(verbs, argv[0]), argv)
    runs = [getattr(args, name, None) for name in RUN_INPUTS]
    if argv[0] == "up":  # a run it would have recorded
        runs = [args.record]
    for run in runs:
        if isinstance(run, str) and not (cwd / run).exists():
            shutil.copytree(bag, cwd / run)


def run_in(cwd: Path, command: str, root: Path, bag: Path) -> str | None:
    """Run command (a doc's `heli ...` line) in cwd, in this process; what went wrong,
    or None. A command NOT_RUN only leaves its stand-ins."""
    import contextlib
    import io
    import os

    from heli_bringup.cli import main

    argv = [os.path.expanduser(os.path.expandvars(a.replace("$PWD", str(cwd))))
            for a in shlex.split(command)[1:]]
    stand_in_inputs(argv, cwd, root, bag)
    if not_run(command):
        return None
    out, here = io.StringIO(), os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    except Exception as err:  # noqa: BLE001 (a traceback is what the test reports)
        status = f"{type(err).__name__}: {err}"
    finally:
        os.chdir(here)
    if status in ANSWERS.get(argv[0], (0,)):
        return None
    return f"exit {status}: " + " | ".join(out.getvalue().strip().splitlines()[-3:])
