"""`heli scope`: live plots of the rig and a tuning panel, in one desktop window.

Each reference with its response, estimate vs measurement vs truth, motor voltages with
their limits, and the controller's and estimator's parameters (pyqtgraph on Qt 6). It never
costs the loop: it runs below the loop's priority (SCHED_IDLE), reads best effort in
batches, and draws fewer frames rather than use more than --cpu-budget of a core (the status
line says when). Without a display (no DISPLAY, WAYLAND_DISPLAY or QT_QPA_PLATFORM) it says
so and exits 2, as when a system library Qt needs is missing (named, with its Debian
package). --snapshot renders offscreen: it collects until --samples measurements came (or
--timeout s passed), saves a PNG and exits.
"""

from __future__ import annotations

import os
import sys
import time

from heli_common.command_line import RosArgs
from heli_common.priority import POLICIES, run_below_the_loop
from heli_scope.layouts import DEFAULT_LAYOUT, LAYOUTS

#: % of one core the scope may use unless told (--cpu-budget).
DEFAULT_CPU_BUDGET = 25.0
NO_DISPLAY = ("heli scope: no display to open a window on (DISPLAY, WAYLAND_DISPLAY and "
              "QT_QPA_PLATFORM are all unset). Run it in a desktop session, forward X "
              "(ssh -X), or render a picture offscreen: heli scope --snapshot scope.png")


def add_arguments(parser) -> None:
    parser.add_argument("--layout", default=DEFAULT_LAYOUT, choices=list(LAYOUTS),
                        help="what to plot: " + "; ".join(
                            f"{n}: {lay.description}" for n, lay in LAYOUTS.items())
                        + f" (default {DEFAULT_LAYOUT})")
    parser.add_argument("--window", type=float, default=20.0, metavar="S",
                        help="seconds of history on screen, 10-30 (default 20)")
    parser.add_argument("-o", "--output", "--snapshot", dest="snapshot", metavar="FILE.png",
                        help="no window: render offscreen, save a PNG there and exit "
                             "(--snapshot is the same)")
    parser.add_argument("--samples", type=int, default=1500, metavar="N",
                        help="--snapshot: measurements to collect first (default 1500)")
    parser.add_argument("--until", type=float, metavar="T",
                        help="--snapshot: collect until the plant's clock reaches T s "
                             "(from its first stamp; sim time in lockstep) instead")
    parser.add_argument("--timeout", type=float, default=15.0, metavar="S",
                        help="--snapshot: wall-clock seconds to wait at most (default 15)")
    parser.add_argument("--fps", type=float, default=25.0,
                        help="frames per second to draw at most (default 25)")
    parser.add_argument("--cpu-budget", type=float, default=DEFAULT_CPU_BUDGET,
                        metavar="PERCENT",
                        help=f"CPU of one core the scope may use, 1-100 (default "
                             f"{DEFAULT_CPU_BUDGET:g}): it "
                             "draws fewer frames rather than more, and says so")
    parser.add_argument("--priority", choices=POLICIES, default="idle",
                        help="idle (default): SCHED_IDLE, only CPU the loop leaves idle; "
                             "batch: SCHED_BATCH at nice 10; normal: as started")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="close the window after S s and print what it received and "
                             "how it drew (scripted runs, make bench)")
    parser.add_argument("--max-points", type=int, default=600, metavar="N",
                        help="points per curve at most, after min/max decimation "
                             "(default 600)")
    parser.add_argument("--controller", default="controller", metavar="NODE",
                        help="node whose parameters the controller tab tunes")
    parser.add_argument("--estimator", default="estimator", metavar="NODE",
                        help="node whose parameters the estimator tab tunes")
    parser.add_argument("--size", default="1500x950", metavar="WxH",
                        help="window size in pixels (default 1500x950)")
    parser.add_argument("--ros-args", dest="ros_args", action=RosArgs,
                        help="the rest: ROS arguments for the scope's node, as `ros2 run` "
                             "takes them, e.g. -r __node:=scope2")


def feed_args(args) -> list[str]:
    """The scope node's command line: its ROS arguments (--ros-args) alone."""
    return ["scope", "--ros-args", *args.ros_args]


def display_problem(env=os.environ) -> str | None:
    """Why no window can be opened, or None."""
    if any(env.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")):
        return None
    return NO_DISPLAY


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(
            f"heli scope: --size {text!r} must be WIDTHxHEIGHT, e.g. 1500x950") from None
    return w, h


def run(args) -> int:
    if not 10.0 <= args.window <= 30.0:
        print(f"heli scope: --window {args.window:g} must be between 10 and 30 s",
              file=sys.stderr)
        return 2
    if not 1.0 <= args.cpu_budget <= 100.0:
        print(f"heli scope: --cpu-budget {args.cpu_budget:g} must be between 1 and 100 "
              "(% of one core)", file=sys.stderr)
        return 2
    if args.snapshot:
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    else:
        problem = display_problem()
        if problem:
            print(problem, file=sys.stderr)
            return 2
    from heli_scope.qt_libraries import problem as missing_libraries

    problem = missing_libraries()
    if problem:
        print(problem, file=sys.stderr)
        return 2
    width, height = _size(args.size)
    priority = run_below_the_loop(args.priority)
    try:
        from heli_scope import window as sw
    except ImportError as err:
        print(f"heli scope: needs PySide6 and pyqtgraph (requirements.txt; `make setup`): "
              f"{err}", file=sys.stderr)
        return 2
    from heli_plant.model import load_rig
    from heli_scope.feed import ScopeFeed, ScopeStore
    from heli_scope.layouts import layout

    sw.configure_pyqtgraph()
    app = sw.application()
    store = ScopeStore()
    feed = ScopeFeed(store, tune=(args.controller, args.estimator),
                     args=feed_args(args))
    window = sw.ScopeWindow(store, feed, layout(args.layout), window=args.window,
                            fps=args.fps, max_points=args.max_points,
                            v_max=load_rig().params.v_max, cpu_budget=args.cpu_budget / 100.0)
    window.resize(width, height)
    window.split.setSizes([int(width * 0.7), width - int(width * 0.7)])
    feed.start()
    window.start()
    window.show()
    try:
        if args.snapshot:
            return snapshot(app, window, args.snapshot, samples=args.samples,
                            timeout=args.timeout, until=args.until)
        import signal
        signal.signal(signal.SIGINT, lambda *_: app.quit())
        signal.signal(signal.SIGTERM, lambda *_: app.quit())
        # Python sees the signal only when it runs: wake it up now and then.
        wake = sw.QtCore.QTimer()
        wake.timeout.connect(lambda: None)
        wake.start(200)
        started, before = time.monotonic(), window.store.buffers["measurement"].received
        if args.duration is not None:
            sw.QtCore.QTimer.singleShot(int(1000 * args.duration), app.quit)
        app.exec()
        if args.duration is not None:
            print(report(window, feed, time.monotonic() - started, priority, before))
        return 0
    finally:
        window.timer.stop()
        feed.close()


def report(window, feed, seconds: float, priority: str, before: int = 0) -> str:
    """Say what a window received and how it drew over its run; `before`: samples held at start."""
    received = window.store.buffers["measurement"].received
    budget = window.budget
    return (f"heli scope: {seconds:.1f} s at {priority}: {received} measurements received "
            f"({(received - before) / seconds:.0f}/s while the window ran; "
            f"{feed.taken} samples taken in batches), {window.stats.frames} frames, "
            f"{window.stats.summary()}, process CPU {100 * window.process_share:.0f} % of a "
            f"core; budget {100 * budget.budget:.0f} %"
            + (", frame rate lowered to keep within it" if window.was_limited else ""))


def snapshot(app, window, path: str, *, samples: int, timeout: float,
             until: float | None = None) -> int:
    """Draw until `samples` came (or the clock reached `until`) and panels read, or timeout;
    save."""
    from heli_scope.window import QtCore

    deadline = time.monotonic() + timeout
    store = window.store

    def ready() -> bool:
        if until is not None:
            now = store.now()
            got = now is not None and now - (store.origin or 0.0) >= until
        else:
            got = store.buffers["measurement"].received >= samples
        panels = all(p.remote.loaded or not p.remote.connected
                     for p in window.panels.values())
        return got and panels

    loop = QtCore.QEventLoop()
    check = QtCore.QTimer()
    check.timeout.connect(lambda: (ready() or time.monotonic() > deadline) and loop.quit())
    check.start(50)
    loop.exec()
    check.stop()
    for _ in range(3):  # the last data on screen, the panels refreshed, painted
        window.tick()
        app.processEvents()
    window.grab().save(path)
    got = store.buffers["measurement"].received
    lowered = f"; frame rate lowered to keep within {100 * window.budget.budget:.0f} % of a " \
        "core (--cpu-budget)" if window.was_limited else ""
    print(f"heli scope: {path}: {got} measurements received, {window.stats.summary()}{lowered}")
    if got == 0:
        print(f"heli scope: no /heli/measurement within {timeout:g} s (is a simulator or "
              "the bridge running, on this ROS_DOMAIN_ID?)", file=sys.stderr)
        return 1
    return 0
