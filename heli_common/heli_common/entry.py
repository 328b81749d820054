"""How every heli executable starts: set the process up, then import and run the node.

Set-up, in this order, before anything heavy is imported:
- the stop signals (STOP_SIGNALS) end the process with status 0 and no traceback until the
  node installs its own handlers: importing python-control and scipy takes a second, and a
  node may be stopped during it;
- one BLAS thread (OPENBLAS_NUM_THREADS=1 unless set): on matrices of at most 6x6 a thread
  pool only adds waits;
- DDS discovery on this machine only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the
  user chose a range, so a node started by hand never announces itself to the LAN;
- supervised (HELI_SUPERVISOR_PID set by heli_bringup.processes): the kernel sends SIGTERM
  when the supervisor dies, however it dies, and the node stops as on Ctrl-C (motors at 0 V,
  bag closed); a supervisor already gone at start-up ends the process;
- scheduling: the real-time priority or niceness the supervisor asks for (`heli up --rt`,
  heli_common.priority), with one line for each thing the machine refuses.
Nothing happens on import of this module; `run()` does it.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys

#: Set by a supervisor to its PID in the environment of each process it starts.
SUPERVISOR_ENV = "HELI_SUPERVISOR_PID"
#: prctl(2) option: the signal this process gets when its parent thread ends.
PR_SET_PDEATHSIG = 1

#: The signals that stop a heli process cleanly, each as SIGTERM does (here, not in
#: heli_common.runtime, which imports rclpy: this module runs before anything heavy).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)

#: The process environment every executable starts with, unless the user set it.
DEFAULT_ENVIRONMENT = {
    "OPENBLAS_NUM_THREADS": "1",
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
}


def _exit_quietly(_signum, _frame) -> None:
    os._exit(0)


class SupervisorGone(RuntimeError):
    """The supervisor that started this process is gone before the node started."""


def follow_supervisor(environ=os.environ) -> int | None:
    """Ask for SIGTERM when the supervisor (HELI_SUPERVISOR_PID) dies; return its PID or None.

    Raises SupervisorGone when the parent is no longer the supervisor (it died while this
    process started)."""
    text = environ.get(SUPERVISOR_ENV)
    if not text:
        return None
    try:
        supervisor = int(text)
    except ValueError:
        raise SupervisorGone(f"{SUPERVISOR_ENV}={text!r} must be a process ID") from None
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG): {os.strerror(err)}")
    # After prctl: a supervisor dying from now on signals us; one that died before
    # left us to another parent.
    if os.getppid() != supervisor:
        raise SupervisorGone(f"the supervisor (PID {supervisor}) that started this "
                             f"process is gone (parent now {os.getppid()})")
    return supervisor


def prepare_process() -> None:
    """The set-up above, before the node's imports."""
    for sig in STOP_SIGNALS:
        # SIG_IGN too: a shell without job control starts background jobs ignoring
        # SIGINT (nohup: SIGHUP), and the node installs its own handler regardless once
        # it runs: a node whose terminal closes stops at 0 V rather than fly on unseen.
        if signal.getsignal(sig) in (signal.default_int_handler, signal.SIG_DFL,
                                     signal.SIG_IGN):
            signal.signal(sig, _exit_quietly)
    for name, value in DEFAULT_ENVIRONMENT.items():
        os.environ.setdefault(name, value)
    try:
        follow_supervisor()
    except SupervisorGone as err:
        print(f"{os.path.basename(sys.argv[0] or 'heli')}: {err}: not starting",
              file=sys.stderr, flush=True)
        os._exit(1)
    from heli_common.priority import scheduling_from_environment

    for line in scheduling_from_environment():
        print(f"{os.path.basename(sys.argv[0] or 'heli')}: {line}", file=sys.stderr,
              flush=True)


def run(target: str) -> None:
    """Prepare the process, then call `module:function` (a node's main)."""
    prepare_process()
    module, _, function = target.partition(":")
    sys.exit(getattr(importlib.import_module(module), function or "main")())
