"""The `heli scope` window: scrolling plots of the loop topics, and the tuning panels.

A Qt timer copies each source's window out of the ring buffers once per frame, decimates
every visible curve to at most `max_points` points and hands them to pyqtgraph. The time
axis reads seconds before the newest sample: the view stays put and the curves move, so no
axis is laid out anew. Pause (the button, or Space) freezes the picture while the buffers
fill; dragging or wheeling in a plot pauses too, so a zoom stays put; Follow resumes. A
click on a legend entry hides or shows that curve.
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from heli_scope.data import FrameBudget, FrameStats, decimate_columns, hold
from heli_scope.feed import MAX_WINDOW, ScopeFeed, ScopeStore
from heli_scope.layouts import SOURCE_FIELDS, Layout
from heli_scope.tuning import RemoteParameters, controller_status_text, estimator_status_text

MIN_WINDOW = 10.0
#: The voltage limits' lines span this many s either side of the origin.
LIMIT_SPAN = 1e7
#: How often the rates and frame times under the plots are rewritten, s.
INFO_PERIOD = 0.5

_REFUSED = "color: #b00020;"
_ACCEPTED = "color: #1b7f3b;"
_PENDING = "color: #777777;"


class _PlotArea(pg.GraphicsLayoutWidget):
    """The plots; times each paint so a frame's cost includes drawing it."""

    def __init__(self, on_paint):
        super().__init__()
        self._on_paint = on_paint

    def paintEvent(self, ev):
        start, cpu = time.perf_counter(), time.thread_time()
        result = super().paintEvent(ev)
        self._on_paint(time.perf_counter() - start, time.thread_time() - cpu)
        return result


class _Curve(pg.PlotCurveItem):
    """A curve whose bounds are worked out once, when its data are set.

    pyqtgraph works them out again (nanmin, nanmax, the pen's width) each time the view
    moves, which in a scrolling scope is every frame, several times per curve."""

    _bounds: tuple = ((None, None), (None, None))

    def setData(self, *args, **kwargs):
        if len(args) == 2:   # (x, y), as redraw() sets them; else pyqtgraph's own forms
            x, y = np.asarray(args[0], dtype=float), np.asarray(args[1], dtype=float)
            finite = y[np.isfinite(y)]
            self._bounds = ((float(x.min()), float(x.max())) if x.size else (None, None),
                            (float(finite.min()), float(finite.max())) if finite.size
                            else (None, None))
            args = (x, y)
        super().setData(*args, **kwargs)

    def dataBounds(self, ax, frac=1.0, orthoRange=None):
        return self._bounds[ax]

    def pixelPadding(self):
        return 0   # a 1-pixel pen: at most half a pixel outside the data's bounds


class TuningPanel(QtWidgets.QWidget):
    """One node's parameters, editable (Enter sends), each answer beside it, gains in force
    below."""

    def __init__(self, remote: RemoteParameters, store: ScopeStore, status_kind: str):
        super().__init__()
        self.remote = remote
        self.store = store
        self.status_kind = status_kind
        self._format = controller_status_text if status_kind == "controller" \
            else estimator_status_text
        self._seen = -1
        self._status_seen = None
        self._typed: set[str] = set()   # sent from the field, no verdict yet or refused
        self._fields: dict[str, tuple[QtWidgets.QLabel, QtWidgets.QLineEdit,
                                      QtWidgets.QLabel]] = {}
        outer = QtWidgets.QVBoxLayout(self)
        top = QtWidgets.QHBoxLayout()
        self.state = QtWidgets.QLabel(remote.state)
        self.state.setWordWrap(True)
        reread = QtWidgets.QPushButton("Re-read")
        reread.setToolTip(f"read the parameters of {remote.target} again")
        reread.clicked.connect(remote.request_refresh)
        top.addWidget(self.state, 1)
        top.addWidget(reread)
        outer.addLayout(top)
        self._grid_host = QtWidgets.QWidget()
        self.grid = QtWidgets.QGridLayout(self._grid_host)
        self.grid.setColumnStretch(1, 1)
        self.grid.setVerticalSpacing(2)
        self.grid.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        scroll = QtWidgets.QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        scroll.setWidget(self._grid_host)
        outer.addWidget(scroll, 3)
        outer.addWidget(QtWidgets.QLabel(f"in force (/heli/{status_kind}/status):"))
        self.status = QtWidgets.QPlainTextEdit()
        self.status.setReadOnly(True)
        self.status.setFont(QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.FixedFont))
        self.status.setPlainText("(no status yet)")
        outer.addWidget(self.status, 2)

    # -- what tests and users drive ------------------------------------------------------

    def field(self, name: str) -> QtWidgets.QLineEdit | None:
        entry = self._fields.get(name)
        return entry[1] if entry else None

    def reason(self, name: str) -> str:
        entry = self._fields.get(name)
        return entry[2].text() if entry else ""

    def apply(self, name: str, text: str) -> None:
        """As typing text into the field and pressing Enter."""
        edit = self.field(name)
        if edit is None:
            raise KeyError(f"{self.remote.target} shows no parameter {name!r}")
        edit.setText(text)
        self._send(name)

    def _send(self, name: str) -> None:
        edit = self.field(name)
        self._typed.add(name)
        self.remote.request_set(name, edit.text())
        edit.setModified(False)
        self._seen = -1    # show "sent" at the next refresh

    # -- refresh from the models ---------------------------------------------------------

    def refresh(self) -> None:
        if self.remote.version != self._seen:
            self._seen = self.remote.version
            self.state.setText(self.remote.state)
            rows = sorted(self.remote.rows(), key=lambda r: (r.read_only, r.name.lower()))
            if [r.name for r in rows] != list(self._fields):
                self._rebuild(rows)
            for r in rows:
                label, edit, reason = self._fields[r.name]
                label.setToolTip(r.tooltip)
                edit.setToolTip(r.tooltip)
                edit.setReadOnly(r.read_only)
                edit.setEnabled(not r.read_only)
                # What was typed stays while it is on its way or was refused (to fix);
                # else the field shows the node's value.
                if r.state == "accepted":
                    self._typed.discard(r.name)
                if not (edit.hasFocus() and edit.isModified()) and r.name not in self._typed:
                    edit.setText(r.text)
                    edit.setCursorPosition(0)
                if r.state == "refused":
                    reason.setText(f"refused: {r.reason}")
                    reason.setStyleSheet(_REFUSED)
                elif r.state == "accepted":
                    reason.setText("set")
                    reason.setStyleSheet(_ACCEPTED)
                elif r.state == "pending" or r.name in self._typed:
                    reason.setText("sent…")
                    reason.setStyleSheet(_PENDING)
                else:
                    reason.setText("")
        msg = self.store.status.get(self.status_kind)
        if msg is not None and msg is not self._status_seen:
            self._status_seen = msg
            self.status.setPlainText(self._format(msg))

    def _rebuild(self, rows) -> None:
        for label, edit, reason in self._fields.values():
            for w in (label, edit, reason):
                self.grid.removeWidget(w)
                w.deleteLater()
        self._fields = {}
        for i, r in enumerate(rows):
            label = QtWidgets.QLabel(r.name)
            edit = QtWidgets.QLineEdit(r.text)
            edit.returnPressed.connect(lambda name=r.name: self._send(name))
            reason = QtWidgets.QLabel("")
            reason.setWordWrap(True)
            reason.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
            # name and field on one line, the node's answer under them
            self.grid.addWidget(label, 2 * i, 0)
            self.grid.addWidget(edit, 2 * i, 1)
            self.grid.addWidget(reason, 2 * i + 1, 0, 1, 2)
            self._fields[r.name] = (label, edit, reason)


class ScopeWindow(QtWidgets.QMainWindow):
    def __init__(self, store: ScopeStore, feed: ScopeFeed | None, layout: Layout, *,
                 window: float = 20.0, fps: float = 25.0, max_points: int = 600,
                 v_max: float = 5.0, cpu_budget: float = 0.8):
        super().__init__()
        self.store, self.feed, self.layout_spec = store, feed, layout
        self.window_s = float(np.clip(window, MIN_WINDOW, MAX_WINDOW))
        self.max_points = int(max_points)
        self.v_max = v_max
        self.stats = FrameStats()
        self.budget = FrameBudget(fps, cpu_budget)
        self._cpu_mark: tuple[float, float, float] | None = None  # wall, process, drawing
        self.process_share = 0.0   # of a core, the whole process, over the last INFO_PERIOD
        self.was_limited = False
        self._drawn: tuple | None = None   # (now, window, visible curves) last drawn
        #: The last frame's span, s from the origin; the curves are drawn as s before
        #: its right end.
        self.shown: tuple[float, float] | None = None
        self._y_ranges: dict[int, tuple[float, float]] = {}
        self._interval = max(1, int(round(1000.0 / fps)))
        self.paused = False
        self._frame_start: float | None = None
        self._frame_cost = self._frame_cpu = 0.0
        self._last_info = 0.0
        self._last_counts: tuple[float, dict[str, int]] | None = None
        self.rates: dict[str, float] = {}
        self.setWindowTitle(f"heli scope: {layout.name}")

        self.plots = _PlotArea(self._painted)
        self.curves: list[tuple[object, pg.PlotDataItem]] = []   # (Signal, curve)
        self.limit_curves: list[tuple[pg.PlotDataItem, float]] = []
        self._plot_of: dict[int, int] = {}      # id(curve) -> panel row
        self.plot_items: list[pg.PlotItem] = []
        first = None
        for row, panel in enumerate(layout.panels):
            plot = self.plots.addPlot(row=row, col=0)
            plot.setTitle(panel.title, size="10pt")
            plot.setLabel("left", panel.unit)
            plot.getAxis("left").enableAutoSIPrefix(False)
            plot.getAxis("left").setWidth(48)
            # y grid only: a scrolling x grid repaints every frame (12 -> 16 fps here)
            plot.showGrid(x=False, y=True, alpha=0.25)
            # one row along the top: it hides less of the curves than a column
            plot.addLegend(offset=(4, 1), labelTextSize="8pt", verSpacing=-8,
                           colCount=len(panel.signals) + len(panel.limits) // 2,
                           brush=pg.mkBrush(255, 255, 255, 170))
            plot.setClipToView(False)
            # The y range is kept by redraw() (with hysteresis, so a noisy signal does
            # not re-layout the axis every frame); pyqtgraph's auto-range stays off.
            plot.disableAutoRange()
            self.plot_items.append(plot)
            vb = plot.getViewBox()
            vb.setMouseEnabled(x=True, y=True)
            vb.sigRangeChangedManually.connect(self._user_zoomed)
            if first is None:
                first = plot
            else:
                plot.setXLink(first)
            if row == len(layout.panels) - 1:
                plot.setLabel("bottom", "s before the newest sample (its t: above)")
            else:
                # x-linked: one time axis, at the bottom, is enough; each one shown is
                # laid out anew every frame as the window scrolls (~2 ms apiece)
                plot.hideAxis("bottom")
            for sig in panel.signals:
                # width 1: a wider pen costs ten times as much to draw (raster)
                pen = pg.mkPen(sig.color, width=1,
                               style=QtCore.Qt.PenStyle.DashLine if sig.dashed
                               else QtCore.Qt.PenStyle.SolidLine)
                # the curve itself, without PlotDataItem's layer over it (its setData
                # costs twice the curve's, and it is called for every curve every frame)
                curve = _Curve(name=sig.label, pen=pen, antialias=False,
                                         skipFiniteCheck=True)
                plot.addItem(curve)
                self.curves.append((sig, curve))
                self._plot_of[id(curve)] = row
            for kind, sign in panel.limits:
                value = sign * (self.v_max if kind == "v_max" else float(kind))
                curve = _Curve(pen=pg.mkPen("#b00020", width=1,
                                                      style=QtCore.Qt.PenStyle.DotLine),
                                         name=f"±{self.v_max:g} V limit" if sign > 0
                                         else None)
                plot.addItem(curve)
                # drawn once, longer than any run: the view clips it as it scrolls
                curve.setData([-LIMIT_SPAN, LIMIT_SPAN], [value, value])
                self.limit_curves.append((curve, value))
                self._plot_of[id(curve)] = row
        self.first_plot = first
        # Every curve moves every frame: a BSP index of the scene would be rebuilt each
        # time for nothing (Qt's advice for scenes of moving items).
        self.plots.scene().setItemIndexMethod(
            QtWidgets.QGraphicsScene.ItemIndexMethod.NoIndex)
        self._columns = {s: {f: i for i, f in enumerate(fields)}
                         for s, fields in SOURCE_FIELDS.items()}

        # Toolbar: pause / follow, window length, what the scope receives.
        bar = QtWidgets.QToolBar("scope")
        self.addToolBar(bar)
        self.pause_button = QtWidgets.QPushButton("Pause")
        self.pause_button.setCheckable(True)
        self.pause_button.setToolTip("freeze the plots (Space); dragging in a plot pauses too")
        self.pause_button.toggled.connect(self.set_paused)
        bar.addWidget(self.pause_button)
        QtGui.QShortcut(QtGui.QKeySequence(QtCore.Qt.Key.Key_Space), self,
                        activated=self.pause_button.toggle)
        bar.addWidget(QtWidgets.QLabel("  window "))
        self.window_box = QtWidgets.QDoubleSpinBox()
        self.window_box.setRange(MIN_WINDOW, MAX_WINDOW)
        self.window_box.setSuffix(" s")
        self.window_box.setDecimals(0)
        self.window_box.setValue(self.window_s)
        self.window_box.valueChanged.connect(lambda v: setattr(self, "window_s", float(v)))
        bar.addWidget(self.window_box)
        self.info = QtWidgets.QLabel("waiting for /heli/measurement…")
        bar.addWidget(QtWidgets.QLabel("  "))
        bar.addWidget(self.info)

        # Tuning panel.
        self.panels: dict[str, TuningPanel] = {}
        tabs = QtWidgets.QTabWidget()
        for name, remote in (feed.tuning.items() if feed is not None else ()):
            kind = "estimator" if name == "estimator" else "controller"
            panel = TuningPanel(remote, store, kind)
            self.panels[name] = panel
            tabs.addTab(panel, name)
        split = QtWidgets.QSplitter()
        split.addWidget(self.plots)
        split.addWidget(tabs)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 1)
        self.setCentralWidget(split)
        self.split = split

        self.timer = QtCore.QTimer(self)
        self.timer.setInterval(self._interval)
        self.timer.timeout.connect(self.tick)

    # -- control -----------------------------------------------------------------------

    def start(self) -> None:
        self.timer.start()

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self.pause_button.setText("Follow" if self.paused else "Pause")
        if self.pause_button.isChecked() != self.paused:
            self.pause_button.setChecked(self.paused)
        if not self.paused:
            self._drawn = None
            self._y_ranges = {}

    def _user_zoomed(self, *_):
        if not self.paused:
            self.set_paused(True)

    # -- frames ------------------------------------------------------------------------

    def tick(self) -> None:
        start, cpu = time.perf_counter(), time.thread_time()
        if not self.paused:
            self.redraw()
        now = time.monotonic()
        for panel in self.panels.values():
            panel.refresh()
        if now - self._last_info >= INFO_PERIOD:
            self._update_info(now)
        self._frame_start = start
        self._frame_cost = time.perf_counter() - start
        self._frame_cpu = time.thread_time() - cpu
        # The loop's processes share this machine: the frame rate follows the CPU
        # budget instead of taking the CPU the loop needs.
        interval = max(self._interval, int(round(1000.0 * self.budget.update(self.stats.cpu))))
        if interval != self.timer.interval():
            self.timer.setInterval(interval)
        if self.budget.limited:
            self.was_limited = True

    def _painted(self, paint_time: float, paint_cpu: float) -> None:
        if self._frame_start is not None:
            self.stats.add(time.monotonic(), self._frame_cost + paint_time,
                           self._frame_cpu + paint_cpu)
            self._frame_start = None

    def redraw(self) -> None:
        """Copy each source's window out of its ring buffer, decimate, set the curves."""
        now = self.store.now()
        if now is None:
            return
        visible = tuple(curve.isVisible() for _, curve in self.curves)
        key = (now, self.window_s, visible, self.plots.width())
        if key == self._drawn:
            return          # nothing new (a lockstep run that ended, a stalled plant)
        self._drawn = key
        origin = self.store.origin or 0.0
        t_from = now - self.window_s
        x_right, x_left = now - origin, t_from - origin
        width = max(200, int(self.first_plot.getViewBox().width()))
        points = max(50, min(self.max_points, 2 * width))  # a min and a max per pixel
        bounds: dict[int, list[float]] = {}
        by_source: dict[str, list] = {}
        for sig, curve in self.curves:
            if curve.isVisible():
                by_source.setdefault(sig.source, []).append((sig, curve))
        for source, drawn in by_source.items():
            held = drawn[0][0].held
            t, y = self.store.buffers[source].window(t_from, keep_before=held)
            # One instant for all: samples that came in after `now` was read, and
            # references (sent up to a second ahead of the plant), wait for later.
            end = int(np.searchsorted(t, now, side="right"))
            if end == 0:
                for _, curve in drawn:
                    curve.setData([], [])
                continue
            columns = [self._columns[source][sig.field] for sig, _ in drawn]
            decimated = decimate_columns(t[:end] - origin, y[:end, columns], points)
            for (_sig, curve), (td, yd) in zip(drawn, decimated):
                if held:
                    td, yd = hold(td, yd, x_right)
                    td = np.maximum(td, x_left)
                # drawn as s before the newest sample: the view never moves
                curve.setData(td - x_right, yd, skipFiniteCheck=True)
                self._extend(bounds, self._plot_of[id(curve)], yd)
        for curve, value in self.limit_curves:
            self._extend(bounds, self._plot_of[id(curve)], np.array([value]))
        # The view stays put, the curves move under it: an x range that scrolls re-lays
        # the time axis and every linked view out each frame (a third of a frame's CPU).
        self.first_plot.setXRange(-self.window_s, 0.0, padding=0)
        self.shown = (x_left, x_right)
        for row, (lo, hi) in bounds.items():
            self._fit_y(row, lo, hi)

    @staticmethod
    def _extend(bounds: dict, row: int, y: np.ndarray) -> None:
        finite = y[np.isfinite(y)]
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            old = bounds.get(row)
            bounds[row] = [lo, hi] if old is None else [min(old[0], lo), max(old[1], hi)]

    def _fit_y(self, row: int, lo: float, hi: float) -> None:
        """Show [lo, hi] with a margin; move the axis only when the data leave it or fill under
        1/3.

        Every re-layout of an axis costs a frame."""
        span = max(hi - lo, 1e-3 * max(1.0, abs(hi), abs(lo)), 1e-6)
        shown = self._y_ranges.get(row)
        if shown is not None and shown[0] <= lo and hi <= shown[1] \
                and (shown[1] - shown[0]) <= 3.0 * span:
            return
        pad = 0.15 * span
        self._y_ranges[row] = (lo - pad, hi + pad)
        self.plot_items[row].setYRange(lo - pad, hi + pad, padding=0)

    def _update_info(self, now: float) -> None:
        counts = self.store.received()
        if self._last_counts is not None:
            then, before = self._last_counts
            dt = max(now - then, 1e-6)
            self.rates = {s: (counts[s] - before[s]) / dt for s in counts}
        self._last_counts = (now, counts)
        self._last_info = now
        mark = (now, time.process_time(), time.thread_time())
        if self._cpu_mark is not None:
            dt = max(mark[0] - self._cpu_mark[0], 1e-6)
            self.process_share = (mark[1] - self._cpu_mark[1]) / dt
            self.budget.other = max(0.0, (mark[1] - self._cpu_mark[1]
                                          - (mark[2] - self._cpu_mark[2])) / dt)
        self._cpu_mark = mark
        t = self.store.now()
        parts = []
        names = {"measurement": "meas", "state_true": "truth", "state_estimate": "est",
                 "reference": "ref", "voltages": "volt"}
        for source, short in names.items():
            rate = self.rates.get(source)
            parts.append(f"{short} {rate:.0f}/s" if rate else f"{short} —")
        stamp = "" if t is None else f"t = {t - (self.store.origin or 0.0):.2f} s · "
        error = ""
        if self.feed is not None and self.feed.error is not None:
            error = f" · ROS thread stopped: {self.feed.error}"
        limited = f" · {self.budget.text()}" if self.budget.limited else ""
        self.info.setText(f"{stamp}{' · '.join(parts)} · {self.stats.summary()}{limited}"
                          f"{' · paused' if self.paused else ''}{error}")

    def closeEvent(self, ev):
        self.timer.stop()
        super().closeEvent(ev)


def configure_pyqtgraph() -> None:
    """White plots, no antialiasing (speed), before any plot exists."""
    pg.setConfigOptions(background="w", foreground="k", antialias=False)


def application() -> QtWidgets.QApplication:
    app = QtWidgets.QApplication.instance()
    return app if app is not None else QtWidgets.QApplication(["heli scope"])
