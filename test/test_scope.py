"""heli scope: the data path (ring buffers, decimation, held references), the layouts,
the tuning panel's parameter client, and the window itself offscreen
(QT_QPA_PLATFORM=offscreen) against real node processes: a lockstep loop it draws, a
controller that refuses a bad Q with its reason and shows the new gains of a good
one, and a full window that keeps following a realtime plant at 500 Hz."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from heli_scope.data import FrameStats, RingBuffer, decimate, hold
from heli_scope.layouts import LAYOUTS, LayoutError, check, layout

os.environ["QT_QPA_PLATFORM"] = "offscreen"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config")


def _qt_problem() -> str | None:
    """Why Qt cannot draw offscreen here, or None. Probed in a child: a platform plugin
    that fails to load aborts the process rather than raising."""
    probe = ("from PySide6 import QtWidgets; import pyqtgraph as pg; "
             "app = QtWidgets.QApplication([]); w = pg.PlotWidget(); w.plot([0, 1], [1, 0]); "
             "w.resize(64, 48); w.show(); app.processEvents(); "
             "assert not w.grab().toImage().isNull()")
    try:
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                             timeout=30, env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    except subprocess.TimeoutExpired:
        return "the Qt offscreen probe did not finish within 30 s"
    if out.returncode == 0:
        return None
    lines = [ln for ln in (out.stderr or out.stdout).splitlines() if ln.strip()]
    return ("Qt cannot draw offscreen on this machine (its platform plugin or a system "
            "library it needs, e.g. libEGL, libfontconfig, libxkbcommon, is missing): "
            + " | ".join(lines[-3:]))


QT_PROBLEM = _qt_problem()
needs_qt = pytest.mark.skipif(QT_PROBLEM is not None, reason=QT_PROBLEM or "")


# -- the data path, plain numpy -------------------------------------------------------

def test_ring_buffer_keeps_the_newest_samples_in_stamp_order_across_the_wrap():
    buf = RingBuffer(("a", "b"), capacity=100)
    for k in range(250):
        assert buf.append(k * 0.002, (k, -k))
    assert len(buf) == 100 and buf.latest == pytest.approx(249 * 0.002)
    t, y = buf.window(0.0)
    assert t.size == 100 and np.all(np.diff(t) > 0)
    assert y[0, 0] == 150 and y[-1, 0] == 249 and np.array_equal(y[:, 1], -y[:, 0])
    t, y = buf.window(240 * 0.002 - 1e-9)          # a window inside the newer half
    assert list(y[:, 0]) == list(range(240, 250))
    t, y = buf.window(160 * 0.002 - 1e-9)          # across the physical wrap
    assert list(y[:, 0]) == list(range(160, 250))
    t, y = buf.window(240 * 0.002 + 1e-4, keep_before=True)
    assert y[0, 0] == 240                          # the value still in force at the edge


def test_a_repeated_sample_is_dropped_and_a_restarted_run_starts_afresh():
    buf = RingBuffer(("x",), capacity=50)
    for k in range(10):
        buf.append(k * 0.002, (k,))
    assert not buf.append(9 * 0.002, (99,))        # lockstep re-publishes sample 9
    assert buf.repeats == 1 and len(buf) == 10
    buf.append(20.0, (1,))
    assert buf.append(0.0, (7,))                   # far behind: a new run
    assert len(buf) == 1 and buf.restarts == 1
    refs = RingBuffer(("x",), capacity=50, restart_gap=None)
    refs.append(5.0, (1,))
    assert not refs.append(4.2, (1,))              # a reference re-sent to a late reader
    assert len(refs) == 1


def test_decimation_bounds_the_points_and_keeps_every_peak():
    rng = np.random.default_rng(3)
    t = np.arange(15000) * 0.002                   # 30 s at 500 Hz
    y = 0.01 * rng.standard_normal(t.size)
    y[7777], y[12000] = 5.0, -4.0                  # one-sample spikes
    td, yd = decimate(t, y, 1000)
    assert td.size <= 1000 and np.all(np.diff(td) >= 0)
    assert yd.max() == 5.0 and yd.min() == -4.0
    assert td[0] == t[0] and td[-1] == t[-1]
    small_t, small_y = decimate(t[:500], y[:500], 1000)
    assert np.array_equal(small_t, t[:500])
    assert np.array_equal(small_y, y[:500])


def test_a_sources_columns_decimated_at_once_keep_each_columns_own_peaks():
    from heli_scope.data import decimate_columns

    rng = np.random.default_rng(4)
    t = np.arange(14999) * 0.002                   # a partial last bucket
    Y = 0.01 * rng.standard_normal((t.size, 3))
    Y[100, 0], Y[9000, 1], Y[14998, 2] = 3.0, -2.0, 7.0
    together = decimate_columns(t, Y, 600)
    for j, (td, yd) in enumerate(together):
        alone_t, alone_y = decimate(t, Y[:, j].copy(), 600)
        assert np.array_equal(td, alone_t) and np.array_equal(yd, alone_y)
        assert td.size <= 600 and np.all(np.diff(td) >= 0)
        assert td[0] == t[0] and td[-1] == t[-1]
    assert together[0][1].max() == 3.0 and together[1][1].min() == -2.0
    assert together[2][1][-1] == 7.0


def test_a_reference_is_drawn_held_from_its_stamp_until_the_next():
    x, y = hold(np.array([0.0, 7.0, 9.0]), np.array([0.0, 0.5, 0.0]), 12.0)
    assert list(zip(x, y)) == [(0.0, 0.0), (7.0, 0.0), (7.0, 0.5), (9.0, 0.5),
                               (9.0, 0.0), (12.0, 0.0)]


def test_frame_stats_count_frames_per_second():
    stats = FrameStats()
    for k in range(31):
        stats.add(100.0 + k / 30.0, 0.010)
    assert stats.fps(span=2.0, now=101.0) == pytest.approx(30.0)
    assert stats.percentile(50) == pytest.approx(0.010)


def test_every_layout_draws_fields_the_scope_keeps():
    for lay in LAYOUTS.values():
        check(lay)
    lab = layout("lab")
    keys = {s.key for s in lab.signals()}
    for source in ("reference", "measurement", "state_estimate", "state_true"):
        for field in ("pitch", "elevation_rate", "travel_rate"):
            assert f"{source}.{field}" in keys     # each reference with its response
    assert {"measurement.v_f", "measurement.v_b"} <= keys
    assert any(p.limits for p in lab.panels)        # the saturation limits drawn
    with pytest.raises(LayoutError, match="choose one of"):
        layout("simulink")


# -- the tuning panel's client, without Qt ----------------------------------------------

def test_the_parameter_client_reads_a_node_and_brings_back_its_refusals(executor):
    """Any node's parameters through the standard services: descriptions and ranges
    read, a good value set, a bad one refused with the node's own reason."""
    from rclpy.node import Node

    from heli_common.parameters import accepted, descriptor, refused
    from heli_scope.tuning import RemoteParameters

    from graph import spin_until

    class Tuned(Node):
        def __init__(self, context):
            super().__init__("tuned", context=context)
            self.declare_parameter("omega0", 2.5, descriptor("Pitch loop w0, rad/s", 0.0, 100.0))
            self.declare_parameter("label", "lab", descriptor("A name"))
            self.add_on_set_parameters_callback(self._check)

        def _check(self, params):
            for p in params:
                if p.name == "omega0" and p.value <= 0:
                    return refused(f"omega0={p.value} must be > 0")
            return accepted()

    context = executor.context
    target = Tuned(context)
    panel_node = Node("panel", context=context)
    executor.add_node(target)
    executor.add_node(panel_node)
    remote = RemoteParameters(panel_node, "tuned")

    def spin_polling(predicate, timeout=10.0):
        def check():
            remote.poll()
            return predicate()
        return spin_until(executor, check, timeout)

    assert spin_polling(lambda: remote.row("omega0") is not None
                        and remote.row("omega0").value == 2.5
                        and remote.row("omega0").description)
    row = remote.row("omega0")
    assert row.range == "[0, 100]" and row.text == "2.5" and "w0" in row.tooltip
    remote.request_set("omega0", "4")                  # an integer typed for a double
    assert spin_polling(lambda: remote.row("omega0").state == "accepted")
    assert target.get_parameter("omega0").value == 4.0
    remote.request_set("omega0", "0")                  # in range, refused by the node
    assert spin_polling(lambda: remote.row("omega0").state == "refused")
    assert remote.row("omega0").reason == "omega0=0.0 must be > 0"
    remote.request_set("omega0", "-1")                 # out of the declared range
    assert spin_polling(lambda: remote.row("omega0").state == "refused")
    assert "out of range" in remote.row("omega0").reason
    assert target.get_parameter("omega0").value == 4.0
    remote.request_set("label", "true")                # a string stays a string
    assert spin_polling(lambda: remote.row("label").state == "accepted")
    assert target.get_parameter("label").value == "true"
    remote.request_set("nonexistent", "1")
    assert spin_polling(lambda: remote.row("nonexistent") is not None
                        and remote.row("nonexistent").state == "refused")


# -- the command ----------------------------------------------------------------------

def _heli(*args, env=None, timeout=60):
    return subprocess.run(["heli", *args], capture_output=True, text=True, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL)


def test_without_a_display_the_scope_says_so_and_exits_2():
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    out = _heli("scope", env=env, timeout=30)
    assert out.returncode == 2, out.stderr
    assert "no display" in out.stderr and "--snapshot" in out.stderr


@needs_qt
def test_a_snapshot_with_no_plant_running_is_saved_and_says_what_is_missing(tmp_path):
    png = tmp_path / "empty.png"
    env = {k: v for k, v in os.environ.items() if k != "QT_QPA_PLATFORM"}
    out = _heli("scope", "-o", str(png), "--timeout", "1.5", "--size", "900x600",
                env=env, timeout=45)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "no /heli/measurement" in out.stderr
    from PySide6 import QtGui
    image = QtGui.QImage(str(png))
    assert (image.width(), image.height()) == (900, 600)


# -- the window offscreen, against node processes ---------------------------------------

@pytest.fixture
def scope():
    """Builds a scope window offscreen (a feed thread in its own Context); closed after."""
    from heli_plant.model import load_rig
    from heli_scope import window as sw
    from heli_scope.feed import ScopeFeed, ScopeStore

    sw.configure_pyqtgraph()
    app = sw.application()
    made = []

    def make(layout_name="lab", window=20.0, prefill=None, **kwargs):
        store = ScopeStore()
        if prefill is not None:
            prefill(store)
        feed = ScopeFeed(store)
        win = sw.ScopeWindow(store, feed, layout(layout_name), window=window,
                             v_max=load_rig().params.v_max, **kwargs)
        win.resize(1400, 900)
        made.append((win, feed))
        feed.start()
        win.start()
        win.show()
        return app, win

    yield make
    for win, feed in made:
        win.timer.stop()
        win.close()
        feed.close()
        win.deleteLater()
    app.processEvents()


def pump(app, predicate, timeout: float) -> bool:
    """Run the Qt event loop until predicate() holds or timeout (s) passes."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        app.processEvents()
        time.sleep(0.005)
    return True


@needs_qt
def test_the_scope_draws_a_lockstep_run_against_the_sim_clock(scope, processes, tmp_path):
    """The Part III.3 loop (simulator in lockstep, the LQR controller, the scripted
    references): every curve of the tracking plots has data, stamped in sim time."""
    from heli_bringup.processes import start_node
    from heli_scope.scope import snapshot

    scenario = os.path.join(CONFIG, "part3_lqr_integral.yaml")
    app, win = scope("lab", window=20.0)
    processes.append(start_node("heli_control", "controller", params_files=[scenario],
                                params={"use_sim_time": True}))
    processes.append(start_node("heli_joystick", "reference", params_files=[scenario],
                                params={"use_sim_time": True}))
    processes.append(start_node("heli_plant", "sim", params_files=[scenario],
                                params={"mode": "lockstep", "lockstep_min_subscribers": 1}))
    png = tmp_path / "lockstep.png"
    # 2000 samples = 4 s of sim time; the reference node publishes 1 s ahead.
    status = snapshot(app, win, str(png), samples=2000, timeout=40.0)
    for p in processes:
        assert p.poll() is None, f"{p.name} died:\n{p.output()}"
    assert status == 0
    store = win.store
    assert store.origin == 0.0                    # lockstep: sim time from 0
    now = store.now()
    assert now >= 2000 * 0.002 - 1e-6 and now < 60.0  # sim time, not the wall clock
    drawn = {}
    for sig, curve in win.curves:
        x, y = curve.getData()      # drawn as s before the newest sample shown
        drawn[sig.key] = (x + win.shown[1], y)
    for key in ("measurement.pitch", "state_true.pitch", "reference.elevation_rate",
                "measurement.elevation_rate", "measurement.travel_rate", "measurement.v_f",
                "measurement.v_b", "voltages.v_f_cmd"):
        x, y = drawn[key]
        assert x is not None and x.size > 10, f"{key}: no data drawn"
        assert x.size <= 2 * win.max_points + 2, f"{key}: {x.size} points, not decimated"
        x_left, x_right = win.shown            # the sim time span of the last frame
        assert x_right - x_left == pytest.approx(win.window_s)
        assert x[-1] <= x_right + 1e-9 and x[0] >= x_left - 1e-9
        assert np.all(np.isfinite(y))
    # the references drawn are the profile's: 0 until the step at 7 s of sim time
    x, y = drawn["reference.elevation_rate"]
    assert np.all(y[x < 7.0] == 0.0)
    # the applied voltages stay inside the limits drawn beside them
    limits = sorted(value for _, value in win.limit_curves)
    assert limits == [-5.0, 5.0]
    assert np.all(np.abs(drawn["measurement.v_f"][1]) <= 5.0 + 1e-9)
    # the picture: non-empty, the window's size, more than a blank page
    from PySide6 import QtGui
    image = QtGui.QImage(str(png))
    assert not image.isNull() and (image.width(), image.height()) == (1400, 900)
    assert png.stat().st_size > 20_000
    # the controller tab read /controller through its parameter services
    panel = win.panels["controller"]
    assert panel.field("Q") is not None
    assert panel.field("Q").text() == "[90.0, 25.0, 90.0, 50.0, 40.0]"
    assert "mode lqr_integral" in panel.status.toPlainText()


@needs_qt
def test_a_refused_change_shows_the_controllers_reason_and_an_accepted_one_its_new_gains(
        scope, processes):
    scenario = os.path.join(CONFIG, "part3_lqr_integral.yaml")
    from heli_bringup.processes import start_node
    processes.append(start_node("heli_control", "controller", params_files=[scenario]))
    app, win = scope("tracking")
    panel = win.panels["controller"]
    assert pump(app, lambda: panel.field("Q") is not None and "K = " in
                panel.status.toPlainText(), 30.0), panel.state.text()
    gains_before = panel.status.toPlainText()

    panel.apply("Q", "[-1, 25, 90, 50, 40]")
    assert pump(app, lambda: panel.reason("Q").startswith("refused:"), 15.0), panel.reason("Q")
    assert "Q" in panel.reason("Q") and "semi-definite" in panel.reason("Q")
    assert panel.field("Q").text() == "[-1, 25, 90, 50, 40]"   # left as typed, to fix
    assert panel.status.toPlainText() == gains_before            # gains untouched

    panel.apply("zeta", "fast")
    assert pump(app, lambda: panel.reason("zeta").startswith("refused:"), 15.0)
    assert "zeta" in panel.reason("zeta")

    panel.apply("Q", "[200, 25, 90, 50, 40]")
    assert pump(app, lambda: panel.reason("Q") == "set"
                and panel.status.toPlainText() != gains_before, 15.0), panel.reason("Q")
    assert panel.field("Q").text() == "[200.0, 25.0, 90.0, 50.0, 40.0]"
    assert "K = " in panel.status.toPlainText() and "poles: " in panel.status.toPlainText()
    assert win.panels["estimator"].remote.connected is False     # no observer runs


@needs_qt
def test_a_full_30_s_window_keeps_following_a_plant_at_500_hz(scope, processes):
    """A realtime simulator at 500 Hz with the echo controller answering; the window
    full (30 s of every signal in its buffers) from the first frame on: frames keep
    coming, each shows the newest 30 s of stamps, and every curve stays decimated. How
    fast (frames/s, frame CPU, samples/s received, lag): `make bench`."""
    from heli_bench.scope import fill_window
    from heli_bringup.processes import start_node

    processes.append(start_node("heli_bench", "echo", params={"gain_pitch": 2.0}))
    processes.append(start_node("heli_plant", "sim", params={"mode": "realtime"}))
    app, win = scope("lab", window=30.0, prefill=fill_window)
    store = win.store
    prefilled = store.buffers["measurement"].received
    assert pump(app, lambda: store.buffers["measurement"].received > prefilled + 100, 60.0)
    first_live = store.now()
    frames0 = win.stats.frames
    # The picture follows the plant's stamps: a frame drawn after 2 s more of them
    # shows them, with 10 frames or more meanwhile.
    def newest_shown():
        return None if win.shown is None else win.shown[1] + (store.origin or 0.0)

    assert pump(app, lambda: win.shown is not None and newest_shown() >= first_live + 2.0
                and win.stats.frames >= frames0 + 10, 120.0), (newest_shown(), first_live,
                                                               win.stats.frames - frames0)
    for p in processes:
        assert p.poll() is None, f"{p.name} died:\n{p.output()}"
    x_left, x_right = win.shown
    assert x_right - x_left == pytest.approx(30.0)
    for sig, curve in win.curves:
        if sig.source in ("measurement", "state_true", "voltages") and curve.isVisible():
            x, _ = curve.getData()
            assert x.size <= 2 * win.max_points + 2


# -- never costing the loop -------------------------------------------------------------

def test_the_scope_reads_its_fields_from_the_cdr_bytes_as_rclpy_deserializes_them():
    """The batch path reads stamp, seq and the doubles straight from the bytes; for every
    type it draws, and header frame_ids that move the offsets, it reads what rclpy does."""
    from rclpy.serialization import serialize_message

    from heli_msgs.msg import Measurement, Reference, State, Voltages
    from heli_scope.cdr import LAYOUTS, Reader

    rng = np.random.default_rng(7)
    for cls in (Measurement, State, Reference, Voltages):
        has_seq, fields = LAYOUTS[cls.__name__]
        for frame_id in ("", "r", "rig", "rig_0001", "x" * 13):
            m = cls()
            m.header.frame_id = frame_id
            m.header.stamp.sec, m.header.stamp.nanosec = 1797320000, 123456789
            if has_seq:
                m.seq = 2**40 + 3
            values = rng.standard_normal(len(fields)).tolist()
            for f, v in zip(fields, values):
                setattr(m, f, v)
            t, seq, got = Reader(cls.__name__).read(serialize_message(m))
            assert t == 1797320000 + 123456789e-9
            assert seq == (2**40 + 3 if has_seq else None)
            assert list(got) == values, (cls.__name__, frame_id)


def test_the_frame_rate_drops_to_keep_the_scope_within_its_cpu_budget():
    from heli_scope.data import FrameBudget

    budget = FrameBudget(fps=25.0, budget=0.25)
    assert budget.update([0.004] * 10) == pytest.approx(0.04) and not budget.limited
    # 30 ms frames at 25 fps would be 75 % of a core: 120 ms apart they are 25 %
    assert budget.update([0.030] * 10) == pytest.approx(0.12) and budget.limited
    assert "8 of 25 fps: CPU budget 25 % of a core" == budget.text()
    budget.other = 0.10      # the ROS thread's share leaves 15 % for the frames
    assert budget.update([0.030] * 10) == pytest.approx(0.2)
    budget.other = 0.5       # the rest alone over budget: frames get a tenth of it
    assert budget.update([0.030] * 10) == pytest.approx(1.2)
    with pytest.raises(ValueError, match="share of one core"):
        FrameBudget(25.0, 25.0)


def test_a_missing_system_library_is_named_with_the_package_that_brings_it():
    import ctypes

    from heli_scope import qt_libraries as qt

    root = qt.qt_root()
    if root is None or not (root / "plugins" / "platforms" / "libqxcb.so").is_file():
        pytest.skip("PySide6's xcb platform plugin is not installed here")
    needed = qt.needed(root / "plugins" / "platforms" / "libqxcb.so")
    assert "libxcb-cursor.so.0" in needed and "libQt6XcbQpa.so.6" in needed
    gone = {"libxcb-cursor.so.0": "libxcb-cursor.so.0",      # not installed
            "libxkbcommon-x11.so.0": "libxcb-xkb.so.1"}      # installed, but its own dep is not

    def load(name):
        if name in gone:
            raise OSError(f"{gone[name]}: cannot open shared object file: No such file")
        return ctypes.CDLL(name)

    if qt.missing("xcb") and QT_PROBLEM is None:
        pytest.skip(f"this machine misses {qt.missing('xcb')} already")
    text = qt.problem({"DISPLAY": ":0"}, load=load)
    assert "libxcb-cursor.so.0 (libxcb-cursor0)" in text
    assert "libxcb-xkb.so.1 (libxcb-xkb1)" in text
    assert "sudo apt-get install libxcb-cursor0 libxcb-xkb1" in text and "--snapshot" in text
    assert qt.platform_of({"DISPLAY": ":0"}) == "xcb"
    assert qt.platform_of({"QT_QPA_PLATFORM": "offscreen"}) == "offscreen"
    # every library the plugin needs outside the wheel has its package named
    outside = [so for so in needed if not (root / "lib" / so).is_file()
               and not so.startswith(("libc.", "libm.", "libstdc++", "libgcc_s"))]
    assert set(outside) <= set(qt.DEBIAN_PACKAGES), set(outside) - set(qt.DEBIAN_PACKAGES)


def _xvfb(tmp_path):
    """An Xvfb server on a display it chooses; (process, DISPLAY)."""
    import shutil

    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1600x1000x24",
                             "-nolisten", "tcp"], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        pytest.skip("Xvfb did not start")
    return proc, f":{number}"


def test_in_a_real_window_the_scope_runs_below_the_loop_and_takes_its_samples_in_batches(
        processes, tmp_path):
    """`heli scope` in an X window (Xvfb) beside a realtime plant at 500 Hz: it runs at
    SCHED_IDLE, takes the measurements in batches, draws, and says what it did."""
    from heli_bringup.processes import start_node
    from heli_scope import qt_libraries as qt

    missing = qt.missing("xcb")
    if missing:
        pytest.skip(qt.problem({"DISPLAY": ":0"}))
    xvfb, display = _xvfb(tmp_path)
    try:
        processes.append(start_node("heli_bench", "echo", params={"gain_pitch": 2.0}))
        processes.append(start_node("heli_plant", "sim", params={"mode": "realtime"}))
        env = {k: v for k, v in os.environ.items() if k != "QT_QPA_PLATFORM"}
        env["DISPLAY"] = display
        scope = subprocess.Popen(["heli", "scope", "--duration", "8", "--size", "1200x800"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 env=env, stdin=subprocess.DEVNULL)
        policy = None
        deadline = time.monotonic() + 30.0
        while scope.poll() is None and time.monotonic() < deadline:
            try:
                policy = os.sched_getscheduler(scope.pid)
            except OSError:
                break
            if policy == os.SCHED_IDLE:
                break
            time.sleep(0.1)
        out, _ = scope.communicate(timeout=90)
    finally:
        xvfb.kill()
        xvfb.wait()
    assert scope.returncode == 0, out
    assert policy == os.SCHED_IDLE, out
    m = re.search(r"at SCHED_IDLE: (\d+) measurements received .*?(\d+) samples taken in "
                  r"batches\), (\d+) frames", out)
    assert m, out
    received, taken, frames = map(int, m.groups())
    assert received > 0 and taken >= received and frames > 0, out
    for p in processes:
        assert p.poll() is None, f"{p.name} died:\n{p.output()}"


def test_heli_scope_hands_its_ros_args_to_the_scopes_node_only():
    import argparse

    from heli_scope import scope
    from heli_scope.feed import READERS_NODE, ScopeFeed, ScopeStore

    parser = argparse.ArgumentParser(prog="heli scope")
    scope.add_arguments(parser)
    args = parser.parse_args(["--layout", "voltages", "--ros-args", "-p", "use_sim_time:=true",
                              "-r", "__node:=scope2"])
    feed = ScopeFeed(ScopeStore(), args=scope.feed_args(args))
    try:
        assert feed.node.get_parameter("use_sim_time").value is True
        assert feed.node.get_name() == "scope2"
        assert feed._readers.get_name() == READERS_NODE  # the hidden readers keep theirs
    finally:
        feed.close()
