"""Keyboard teleop driven through a pseudo-terminal, as a user's terminal would drive
the real process: keys step the reference, and the terminal comes back as it was
on q, on Ctrl-C typed at the terminal (SIGINT from the tty) and on SIGTERM."""

import contextlib
import fcntl
import os
import select
import signal
import subprocess
import sys
import termios
import threading
import time

import pytest
from rclpy.node import Node

from heli_bringup import processes as procs
from heli_common import interfaces
from heli_msgs.msg import Reference

from graph import Collector, spin_until

TIMEOUT = 15.0


#: A shell's job control, as small as it gets: runs argv as the foreground job of the
#: terminal in a process group of its own (not orphaned: this parent, in another group
#: of the same session, could continue it, so Ctrl-Z stops it as under a real shell),
#: says the job's PID, passes SIGINT/SIGTERM on and exits with the job's status.
SHELL = r"""
import os, signal, sys
signal.signal(signal.SIGTTOU, signal.SIG_IGN)
pid = os.fork()
if pid == 0:
    os.setpgid(0, 0)
    os.tcsetpgrp(0, os.getpgrp())
    signal.signal(signal.SIGTTOU, signal.SIG_DFL)
    os.execv(sys.argv[1], sys.argv[1:])
try:
    os.setpgid(pid, pid)
    os.tcsetpgrp(0, pid)
except OSError:
    pass
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda n, f: os.kill(pid, n))
print(f"job {pid}", flush=True)
while True:
    _, status = os.waitpid(pid, os.WUNTRACED | os.WCONTINUED)
    if os.WIFEXITED(status):
        sys.exit(os.WEXITSTATUS(status))
    if os.WIFSIGNALED(status):
        sys.exit(128 + os.WTERMSIG(status))
"""


def start_in_terminal(processes, shell: bool = False):
    """The keyboard node with a pty as its controlling terminal (stdin/out/err); returns
    (process, master fd, slave fd). The output is collected in process.lines. With
    shell, it runs as a job under SHELL (job_pid() gives its PID)."""
    master, slave = os.openpty()
    argv = [str(procs.executable_path("heli_joystick", "keyboard")), "--ros-args"]
    if shell:
        argv = [sys.executable, "-c", SHELL, *argv]

    def controlling_terminal():
        os.setsid()
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    popen = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave,
                             preexec_fn=controlling_terminal, close_fds=True)
    proc = procs.NodeProcess("keyboard", argv, popen)
    screen = []

    def pump():
        while True:
            if select.select([master], [], [], 0.1)[0]:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    return
                screen.append(data.decode(errors="replace"))
                proc.lines[:] = "".join(screen).replace("\r", "").split("\n")
            elif popen.poll() is not None:
                return

    proc._reader = threading.Thread(target=pump, daemon=True)
    proc._reader.start()
    processes.append(proc)
    return proc, master, slave


def wait_for(predicate, timeout=TIMEOUT):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def cbreak(fd):
    lflag = termios.tcgetattr(fd)[3]
    return not lflag & termios.ICANON and not lflag & termios.ECHO


def job_pid(proc) -> int:
    assert wait_for(lambda: any(ln.startswith("job ") for ln in proc.lines)), proc.output()
    return int(next(ln for ln in proc.lines if ln.startswith("job ")).split()[1])


@contextlib.contextmanager
def keyboard_in_terminal(context, executor, processes, shell: bool = False):
    """The keyboard node in a pty, taken over (help shown, cbreak), with a listener of
    its references: yields (process, master fd, the terminal's settings before, refs).
    The caller makes it leave; then it must have exited 0 with the terminal as before."""
    listener = Node("listener", context=context)
    executor.add_node(listener)
    refs = Collector(listener, Reference, interfaces.REFERENCE, interfaces.CONTROL_QOS)
    proc, master, slave = start_in_terminal(processes, shell)
    try:
        before = termios.tcgetattr(slave)
        assert before[3] & termios.ICANON and before[3] & termios.ECHO
        assert wait_for(lambda: "heli keyboard teleop" in proc.output() and cbreak(slave)), \
            proc.output()
        assert spin_until(executor, lambda: len(refs) > 0, TIMEOUT), proc.output()
        yield proc, master, slave, before, refs
        assert proc.popen.wait(timeout=TIMEOUT) == 0, proc.output()
        assert termios.tcgetattr(slave) == before
        assert "Traceback" not in proc.output()
    finally:
        procs.stop([proc])
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("leave", ["q", "ctrl-c", "sigterm"])
def test_keys_fly_the_reference_and_the_terminal_is_restored(leave, context, executor,
                                                             processes):
    with keyboard_in_terminal(context, executor, processes) as (proc, master, _, _, refs):
        assert (refs.last.pitch, refs.last.elevation_rate) == (0.0, 0.0)

        # Two presses of the right arrow, one of up, then d and w.
        os.write(master, b"\x1b[C\x1b[C\x1b[Adw")
        assert spin_until(executor, lambda: refs.last.travel_rate != 0.0
                          and refs.last.elevation != 0.0, TIMEOUT), proc.output()
        r = refs.last
        assert (r.pitch, r.elevation_rate, r.travel_rate, r.elevation) == pytest.approx(
            (0.1, 0.1, 0.1, 0.05))
        assert wait_for(lambda: "pitch +0.10 rad" in proc.output()), proc.output()
        os.write(master, b" ")  # space: all neutral
        assert spin_until(executor, lambda: refs.last.pitch == 0.0, TIMEOUT)
        assert (refs.last.elevation_rate, refs.last.travel_rate, refs.last.elevation) == (0, 0, 0)
        os.write(master, b"\x1b[C")  # flying again when it leaves
        assert spin_until(executor, lambda: refs.last.pitch != 0.0, TIMEOUT), proc.output()

        if leave == "q":
            os.write(master, b"q")
        elif leave == "ctrl-c":
            os.write(master, b"\x03")  # the terminal turns it into SIGINT
        else:
            os.kill(proc.pid, signal.SIGTERM)
    # Its last word is the neutral reference: the rig does not fly on without it.
    assert spin_until(executor, lambda: refs.last.pitch == 0.0, TIMEOUT)
    r = refs.last
    assert (r.pitch, r.elevation_rate, r.travel_rate, r.elevation) == (0, 0, 0, 0)


def test_without_a_terminal_it_says_it_needs_one(processes):
    node = procs.start_node("heli_joystick", "keyboard")  # stdin: /dev/null
    processes.append(node)
    assert node.popen.wait(timeout=TIMEOUT) == 2
    node._reader.join(timeout=2.0)
    assert "keyboard needs a terminal on stdin" in node.output()


def stopped(pid):
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "T"


def test_ctrl_z_gives_the_terminal_back_and_fg_takes_it_again(context, executor, processes):
    with keyboard_in_terminal(context, executor, processes, shell=True) as (
            proc, master, slave, before, refs):
        pid = job_pid(proc)
        os.write(master, b"d")  # travel rate +0.1
        assert spin_until(executor, lambda: refs.last.travel_rate != 0.0, TIMEOUT), \
            proc.output()
        os.write(master, b"\x1a")  # Ctrl-Z: the terminal sends SIGTSTP
        assert wait_for(lambda: stopped(pid)), proc.output()
        assert termios.tcgetattr(slave) == before  # echo and lines back while suspended
        assert wait_for(lambda: "suspended: references held" in proc.output()), proc.output()
        assert "travel rate +0.10 rad/s" in proc.output().split("suspended")[-1]
        os.kill(pid, signal.SIGCONT)  # what `fg` sends
        assert wait_for(lambda: not stopped(pid) and cbreak(slave)), proc.output()
        os.write(master, b"d")
        assert spin_until(executor, lambda: refs.last.travel_rate == pytest.approx(0.2),
                          TIMEOUT), proc.output()
        os.write(master, b"q")
