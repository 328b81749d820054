"""The scope's data path in plain numpy (no Qt, no rclpy).

Thread-safe ring buffers the ROS thread fills, each one's window the drawing thread copies
out, min/max decimation, the staircase of a held reference, frame-time statistics, and the
frame period that keeps the scope within its CPU budget. Time is the samples' header stamp
in s, so the scope follows whichever clock the plant runs on.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Sequence

import numpy as np

#: A stamp this far (s) behind the newest one means a new run (a restarted simulator).
RESTART_GAP = 1.0


class RingBuffer:
    """The newest `capacity` samples (t, fields...) of one topic.

    append() is called from the ROS thread, window() from the drawing thread; one lock
    guards both, held only for an index update or one copy. Samples must come in stamp
    order: one at or before the newest is a repeat (lockstep re-publishes the sample it
    waits on) and is dropped; one more than `restart_gap` s before it starts a new run (the
    buffer is cleared first). restart_gap=None: never (references, which are re-sent up to
    their lead ahead when a reader matches late).
    """

    def __init__(self, fields: Sequence[str], capacity: int,
                 restart_gap: float | None = RESTART_GAP):
        if capacity < 2:
            raise ValueError(f"capacity={capacity} must be >= 2 samples")
        self.fields = tuple(fields)
        self.capacity = int(capacity)
        self.restart_gap = restart_gap
        self._t = np.zeros(self.capacity)
        self._y = np.zeros((self.capacity, len(self.fields)))
        self._next = 0      # index the next sample goes to
        self._count = 0
        self._lock = threading.Lock()
        self.received = 0   # samples taken (repeats not counted)
        self.repeats = 0
        self.restarts = 0

    def __len__(self) -> int:
        return self._count

    @property
    def latest(self) -> float | None:
        """Stamp of the newest sample, or None while empty."""
        with self._lock:
            return float(self._t[self._next - 1]) if self._count else None

    def append(self, t: float, values: Sequence[float]) -> bool:
        """Add one sample; False if it was dropped as a repeat."""
        with self._lock:
            if self._count:
                last = self._t[self._next - 1]
                if t <= last:
                    if self.restart_gap is None or t >= last - self.restart_gap:
                        self.repeats += 1
                        return False
                    self._next = self._count = 0
                    self.restarts += 1
            i = self._next
            self._t[i] = t
            self._y[i] = values
            self._next = (i + 1) % self.capacity
            self._count = min(self._count + 1, self.capacity)
            self.received += 1
            return True

    def clear(self) -> None:
        with self._lock:
            self._next = self._count = 0

    def window(self, t_from: float, keep_before: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Return copies (t, Y) of the samples with t >= t_from, oldest first, a column per
        field.

        keep_before: also the last one before t_from (a held value still in force at the
        edge)."""
        with self._lock:
            n, nxt = self._count, self._next
            if n < self.capacity:
                t = self._t[:n]
                i = int(np.searchsorted(t, t_from, side="left"))
                if keep_before and i > 0:
                    i -= 1
                return t[i:].copy(), self._y[i:n].copy()
            # Full: the oldest sample sits at nxt.
            t = np.concatenate((self._t[nxt:], self._t[:nxt]))
            i = int(np.searchsorted(t, t_from, side="left"))
            if keep_before and i > 0:
                i -= 1
            start = nxt + i
            if start >= n:
                return t[i:], self._y[start - n:nxt].copy()
            return t[i:], np.concatenate((self._y[start:], self._y[:nxt]))


def decimate(t: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Decimate (t, y) to at most max_points, keeping each bucket's min and max in time order.

    So a spike or the noise envelope survives; the first and last samples stay."""
    return decimate_columns(t, y[:, None], max_points)[0]


def decimate_columns(t: np.ndarray, Y: np.ndarray, max_points: int
                     ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Decimate every column of Y as decimate does, in one pass over the window."""
    n, m = t.size, Y.shape[1]
    if n <= max_points:
        return [(t, Y[:, j]) for j in range(m)]
    buckets = max(1, (max_points - 3) // 2)   # room for the first and a partial last bucket
    size = -(-n // buckets)          # ceil: every bucket but the last is full
    full = n // size
    yb = Y[:full * size].reshape(full, size, m)
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)                  # (full, m)
    base = (np.arange(full) * size)[:, None]
    pairs = np.stack((np.minimum(lo, hi) + base, np.maximum(lo, hi) + base), axis=1)
    pairs = pairs.reshape(2 * full, m)                             # each bucket in time order
    out = []
    for j in range(m):
        idx = pairs[:, j]
        head = [0] if idx[0] != 0 else []
        tail = [full * size, n - 1] if full * size < n else ([n - 1] if idx[-1] != n - 1
                                                             else [])
        idx = np.concatenate((head, idx, tail)).astype(np.intp)
        out.append((t[idx], Y[idx, j]))
    return out


def hold(t: np.ndarray, y: np.ndarray, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the staircase of a held signal: y[i] from t[i] until t[i+1], the last until t_end."""
    if t.size == 0:
        return t, y
    t_end = max(float(t_end), float(t[-1]))
    x = np.empty(2 * t.size)
    x[0::2] = t
    x[1:-1:2] = t[1:]
    x[-1] = t_end
    return x, np.repeat(y, 2)


class FrameStats:
    """The last `keep` frames: when each was done (monotonic s), its wall and drawing CPU time."""

    def __init__(self, keep: int = 600):
        self.durations: deque = deque(maxlen=keep)
        self.cpu: deque = deque(maxlen=keep)
        self.starts: deque = deque(maxlen=keep)
        self.frames = 0

    def add(self, start: float, duration: float, cpu: float = math.nan) -> None:
        self.starts.append(start)
        self.durations.append(duration)
        self.cpu.append(cpu)
        self.frames += 1

    def fps(self, span: float = 2.0, now: float | None = None) -> float:
        """Frames per second over the last `span` s (wall clock, time.monotonic)."""
        now = time.monotonic() if now is None else now
        recent = [s for s in self.starts if s >= now - span]
        if len(recent) < 2 or recent[-1] <= recent[0]:
            return 0.0
        return (len(recent) - 1) / (recent[-1] - recent[0])

    def percentile(self, q: float, cpu: bool = False) -> float:
        values = self.cpu if cpu else self.durations
        return float(np.nanpercentile(np.fromiter(values, float), q)) if values else math.nan

    def summary(self) -> str:
        if not self.durations:
            return "no frames yet"
        return (f"{self.fps():.0f} fps, frame {1e3 * self.percentile(50):.1f} ms "
                f"(p95 {1e3 * self.percentile(95):.1f}; CPU {1e3 * self.percentile(50, True):.1f})")


class FrameBudget:
    """The frame period that keeps the scope's process within `budget` of one core.

    A frame costs c s of the drawing thread's CPU (the median of the last `recent`); the
    rest of the process uses r of a core. Drawing every T s costs c / T + r, so T = max(1 /
    fps, c / (budget - r)); should r alone take the budget, the frames still get a tenth of
    it. `limited` while T is longer than 1 / fps: the scope draws fewer frames instead of
    taking CPU the loop needs.
    """

    def __init__(self, fps: float, budget: float, recent: int = 10):
        if not 0.0 < budget <= 1.0:
            raise ValueError(f"budget={budget!r} must be a share of one core in (0, 1]")
        self.base = 1.0 / fps
        self.budget = float(budget)
        self.recent = int(recent)
        self.other = 0.0        # r: the rest of the process, share of a core
        self.period = self.base

    def update(self, frame_cpu: Sequence[float]) -> float:
        """The period (s) for the frames whose CPU times (s) are given, newest last."""
        costs = [c for c in list(frame_cpu)[-self.recent:] if c == c]  # NaN: not measured
        if costs:
            room = max(self.budget - self.other, 0.1 * self.budget)
            self.period = max(self.base, float(np.median(costs)) / room)
        return self.period

    @property
    def limited(self) -> bool:
        return self.period > 1.05 * self.base

    def text(self) -> str:
        """What the status line says while limited."""
        return (f"{1.0 / self.period:.0f} of {1.0 / self.base:.0f} fps: CPU budget "
                f"{100.0 * self.budget:.0f} % of a core")


def capacity_for(window_s: float, rate_hz: float, margin: float = 1.25) -> int:
    """Ring capacity holding window_s of samples at rate_hz, with a margin."""
    return max(2, int(math.ceil(window_s * rate_hz * margin)))

