"""Starting and stopping node processes: the executables `ros2 run` starts, found the
way it finds them (ament index prefix, then lib/<package>/<executable>), stopped by
SIGINT, then SIGKILL after a grace period. Used by `heli run`, `heli up` and tests.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from heli_common.command_line import ros_args
from heli_common.entry import SUPERVISOR_ENV
from heli_common.runs import RUN_ENV, supervisor_run_id


class ExecutableNotFound(LookupError):
    pass


def executable_path(package: str, executable: str) -> Path:
    """<prefix of package>/lib/<package>/<executable>, as ros2run resolves it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, ValueError):
        raise ExecutableNotFound(
            f"package {package!r} not found in the ament index "
            f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}); "
            "did you `source env.sh`?") from None
    base = Path(prefix) / "lib" / package
    path = base / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        found = sorted(p.name for p in base.iterdir() if os.access(p, os.X_OK)) \
            if base.is_dir() else []
        raise ExecutableNotFound(
            f"no executable {executable!r} in package {package!r} (found: {found})")
    return path


@dataclass
class NodeProcess:
    """One running node process whose output lines are prefixed with its name."""

    name: str
    argv: list[str]
    popen: subprocess.Popen
    lines: list[str] = field(default_factory=list)
    _reader: threading.Thread | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def output(self) -> str:
        """Its output so far; all of it once it has exited (the reader thread that
        collects the lines may trail the exit on a loaded machine: waited for)."""
        reader = self._reader
        if reader is not None and self.popen.poll() is not None and reader.is_alive():
            reader.join(timeout=2.0)
        return "\n".join(self.lines)


#: Run by the child before it becomes the node (same PID): the CPUs, then exec.
_ON_CPUS = ("import os, sys; os.sched_setaffinity(0, {int(c) for c in sys.argv[1].split(',')}); "
            "os.execv(sys.argv[2], sys.argv[2:])")


def start(name: str, argv: Sequence[str], env: dict | None = None,
          echo: TextIO | None = None, prefix: bool = True,
          on_line: Callable[[str, str], None] | None = None,
          cpus: set[int] | None = None) -> NodeProcess:
    """Start argv as a process; a thread collects its stdout+stderr lines (kept in
    .lines; echoed to `echo` as `[name] line` if given). `cpus`: the CPUs it may run
    on, set in the process itself before it execs argv, so every thread it starts
    inherits them.

    The process is supervised: it is told this process's PID (HELI_SUPERVISOR_PID),
    and a heli executable then stops when this process dies, however it dies
    (heli_common.entry). The kernel ties that to the thread that starts it: start
    processes from a thread that lives as long as they should (the main thread).
    It is of this supervisor's run: HELI_RUN_ID, unless env names one
    (heli_common.runs)."""
    command = list(argv)
    env = dict(os.environ if env is None else env)
    env[SUPERVISOR_ENV] = str(os.getpid())
    env.setdefault(RUN_ENV, str(supervisor_run_id()))
    if cpus:
        command = [sys.executable, "-c", _ON_CPUS, ",".join(map(str, sorted(cpus))), *command]
    popen = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env=env, text=True, bufsize=1,
                             start_new_session=True)
    proc = NodeProcess(name, list(argv), popen)

    def pump():
        for line in popen.stdout:
            line = line.rstrip("\n")
            proc.lines.append(line)
            if on_line is not None:
                on_line(name, line)
            if echo is not None:
                echo.write(f"[{name}] {line}\n" if prefix else line + "\n")
                echo.flush()

    proc._reader = threading.Thread(target=pump, name=f"out-{name}", daemon=True)
    proc._reader.start()
    return proc


def start_node(package: str, executable: str, *, name: str | None = None,
               params_files: Sequence[str] = (), params: dict | None = None,
               extra_args: Sequence[str] = (), env: dict | None = None,
               echo: TextIO | None = None, cpus: set[int] | None = None) -> NodeProcess:
    path = executable_path(package, executable)
    argv = [str(path)] + ros_args(params_files, params, name, extra_args)
    return start(name or executable, argv, env=env, echo=echo, cpus=cpus)


def stop(procs: Sequence[NodeProcess], grace: float = 5.0,
         sig: int = signal.SIGINT) -> dict[str, int]:
    """SIGINT (or sig) to each process by PID, SIGKILL to those still alive after
    `grace` s; returns exit codes by name."""
    for p in procs:
        if p.poll() is None:
            try:
                os.kill(p.pid, sig)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    codes = {}
    for p in procs:
        remaining = max(0.0, deadline - time.monotonic())
        try:
            codes[p.name] = p.popen.wait(timeout=remaining)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            codes[p.name] = p.popen.wait()
        if p._reader is not None:
            p._reader.join(timeout=2.0)
    return codes


def died_text(codes: dict[str, int], procs: Sequence[NodeProcess]) -> str:
    """How each named process ended (exit status, or the signal that killed it), with
    its last three lines of output."""
    parts = []
    for name, code in codes.items():
        how = (f"killed by {signal.Signals(-code).name}" if code < 0
               else f"exit status {code}")
        proc = next((p for p in procs if p.name == name), None)
        last = [ln for ln in (proc.lines if proc else []) if ln.strip()][-3:]
        parts.append(f"node {name!r} died ({how})" + (": " + " | ".join(last) if last else ""))
    return "; ".join(parts)


def wait_any(procs: Sequence[NodeProcess], timeout: float | None = None,
             poll: float = 0.05) -> NodeProcess | None:
    """The first process to exit within timeout, else None."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while deadline is None or time.monotonic() < deadline:
        for p in procs:
            if p.poll() is not None:
                return p
        time.sleep(poll)
    return None


def python_module_argv(module: str, *args: str) -> list[str]:
    """argv that runs `python -m module` with this interpreter."""
    return [sys.executable, "-m", module, *args]
