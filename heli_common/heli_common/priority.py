"""CPU scheduling: viewers below the loop, and the loop first (`heli up --rt`).

A viewer (the scope, the Foxglove bridge) lowers its priority, so a waking loop node runs
first; a viewer that falls behind only draws or sends later.

A supervisor names, in each child's environment, the real-time priority of a loop node
(RT_ENV: SCHED_FIFO, memory locked) or the niceness of a node beside it (NICE_ENV).
heli_common.entry applies them before the node imports anything, so every thread (DDS's,
numpy's) inherits them. Where the machine refuses, one line says what and how to allow it,
and the node runs with normal scheduling.
"""

from __future__ import annotations

import ctypes
import os
import resource

#: idle: SCHED_IDLE, only CPU the loop's processes leave idle; batch: SCHED_BATCH at
#: nice 10, a smaller share and no wake-up preemption of the loop; normal: as started.
POLICIES = ("idle", "batch", "normal")
BATCH_NICE = 10


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def run_below_the_loop(policy: str = "idle") -> str:
    """Apply policy to this process's threads, now and later; return what is in force.

    Where the system allows neither policy, normal priority."""
    if policy not in POLICIES:
        raise ValueError(f"priority={policy!r} must be one of {list(POLICIES)}")
    if policy == "normal":
        return "normal priority"
    kind = getattr(os, "SCHED_IDLE" if policy == "idle" else "SCHED_BATCH", None)
    try:
        if kind is None:
            raise OSError("no such scheduling policy here")
        for tid in _threads():
            os.sched_setscheduler(tid, kind, os.sched_param(0))
            if policy == "batch":
                os.setpriority(os.PRIO_PROCESS, tid, BATCH_NICE)
    except OSError:
        return "normal priority"
    return "SCHED_IDLE" if policy == "idle" else f"SCHED_BATCH, nice {BATCH_NICE}"


#: Set by a supervisor for a loop node: its SCHED_FIFO priority (1-99).
RT_ENV = "HELI_RT_PRIORITY"
#: Set by a supervisor for a node beside a real-time loop: its niceness (0-19).
NICE_ENV = "HELI_NICE"
#: mlockall(2) flags: the pages mapped now and later, each locked once touched (a
#: thread's stack is not pinned whole up front).
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
HOW_TO_ALLOW = ("allow it with `ulimit -r 99` in the starting shell, an `rtprio 99` line "
                "for your user in /etc/security/limits.d/, or CAP_SYS_NICE")


def _mlockall() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def run_in_the_loop(priority: int, setscheduler=os.sched_setscheduler,
                    lock=_mlockall) -> list[str]:
    """Run this process at SCHED_FIFO priority with its memory locked; return the refusals.

    The loop then preempts every normal process and never waits for swap. One line per
    refusal (what, the limit, how to allow it); empty when both are in force."""
    refused = []
    try:
        setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
        limit = "unlimited" if soft == resource.RLIM_INFINITY else soft
        refused.append(f"--rt: SCHED_FIFO priority {priority} refused ({err.strerror}; "
                       f"rtprio limit {limit}); {HOW_TO_ALLOW}; running with normal "
                       "scheduling")
    try:
        lock()
    except OSError as err:
        soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
        limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft} bytes"
        refused.append(f"--rt: locking the memory refused ({err.strerror}; memlock limit "
                       f"{limit}); allow it with `ulimit -l unlimited` or a `memlock "
                       "unlimited` line in /etc/security/limits.d/; running unlocked")
    return refused


def scheduling_from_environment(environ=os.environ) -> list[str]:
    """What RT_ENV or NICE_ENV ask for, applied to this process; the refusals' lines."""
    text = environ.get(RT_ENV)
    if text:
        try:
            priority = int(text)
            if not 1 <= priority <= 99:
                raise ValueError
        except ValueError:
            return [f"{RT_ENV}={text!r} must be a priority 1-99; running with normal "
                    "scheduling"]
        return run_in_the_loop(priority)
    text = environ.get(NICE_ENV)
    if text:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, int(text))
        except (ValueError, OSError) as err:
            return [f"{NICE_ENV}={text!r}: not applied ({err})"]
    return []
