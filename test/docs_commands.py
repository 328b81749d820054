"""The `heli` commands of a Markdown text's shell blocks, as a reader would type them."""

from __future__ import annotations

import shlex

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

    from heli_bringup.cli import build_parser, find_verbs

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
                build_parser(verbs, argv[0]).parse_args(argv)
        except SystemExit:
            out.append((command, err.getvalue().strip().splitlines()[-1]))
    return out
