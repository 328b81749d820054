"""Helpers for tests that run nodes: spinning with deadlines, collecting messages; the
`heli` command run in-process."""

from __future__ import annotations

import time
from collections.abc import Callable


def spin_until(executor, predicate: Callable[[], bool], timeout: float,
               step: float = 0.01) -> bool:
    """spin_once until predicate() holds or timeout (s) passes; returns predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return predicate()
        executor.spin_once(timeout_sec=step)
    return True


class Collector:
    """Subscribes a node to a topic and keeps every message it receives."""

    def __init__(self, node, msg_type, topic, qos):
        self.messages = []
        self.sub = node.create_subscription(msg_type, topic, self.messages.append, qos)

    def __len__(self):
        return len(self.messages)

    @property
    def last(self):
        return self.messages[-1] if self.messages else None


def finish(proc, timeout: float, what: str = "heli up") -> tuple[int, str]:
    """(exit status, output) of a process started in a session of its own with its
    output piped, once it ends; past timeout s its whole session is killed and the
    test fails with what it said."""
    import os
    import signal
    import subprocess

    import pytest

    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"{what} did not end within {timeout} s:\n{out}")
    return proc.returncode, out


def spin_while_alive(executor, predicate: Callable[[], bool], timeout: float, what: str,
                     procs=()) -> None:
    """spin_until predicate() holds, failing (`what` within timeout s) if it does not,
    or at once, with its output, if one of the processes procs dies meanwhile."""
    def done():
        dead = [p for p in procs if p.poll() is not None]
        assert not dead, f"{dead[0].name} died:\n{dead[0].output()}"
        return predicate()
    assert spin_until(executor, done, timeout), f"{what} within {timeout:g} s"


def heli_here(*args, cwd=None):
    """`heli ARGS` run in this process as the command runs it (heli_bringup.cli.main),
    as a subprocess.CompletedProcess (exit status, stdout, stderr): for the verbs that
    start no node (sim, analyze, identify, export, report, design), whose process start
    is not what a test checks. An argparse refusal is its exit status, as in a shell."""
    import contextlib
    import io
    import subprocess

    from heli_bringup.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code if isinstance(exit_.code, int) else 2
    return subprocess.CompletedProcess(["heli", *argv], code, out.getvalue(), err.getvalue())
