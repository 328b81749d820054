"""Timing of a running loop: a fixed-bin latency histogram, constant memory and cost."""

from __future__ import annotations

import math


class LatencyHistogram:
    """Counts of durations in bins of `bin_s` up to `max_s`; percentiles are bin upper edges."""

    def __init__(self, bin_s: float = 10e-6, max_s: float = 0.1):
        self.bin_s = bin_s
        self.n_bins = int(math.ceil(max_s / bin_s)) + 1
        self.counts = [0] * self.n_bins
        self.count = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, seconds: float) -> None:
        i = int(seconds / self.bin_s) if seconds > 0 else 0
        self.counts[i if i < self.n_bins else self.n_bins - 1] += 1
        self.count += 1
        self.total += seconds
        if seconds > self.max:
            self.max = seconds

    def percentile(self, q: float) -> float:
        if not self.count:
            return float("nan")
        target = q / 100.0 * self.count
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= target and c:
                return min((i + 1) * self.bin_s, self.max)
        return self.max

    def share_below(self, seconds: float) -> float:
        """Fraction of durations below `seconds` (to the bin's resolution)."""
        if not self.count:
            return float("nan")
        edge = int(seconds / self.bin_s)
        return sum(self.counts[:min(edge, self.n_bins)]) / self.count

    def summary_ms(self) -> str:
        return (f"p50 {self.percentile(50) * 1e3:.3f} ms, p99 {self.percentile(99) * 1e3:.3f} ms, "
                f"max {self.max * 1e3:.3f} ms")
