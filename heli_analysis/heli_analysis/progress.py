"""Progress bars of the long verbs: tqdm on stderr, drawn only on a terminal unless asked."""

from __future__ import annotations

import sys


class Progress:
    """One tqdm bar, fed by `to(done, total)` or `step()`; a context manager."""

    def __init__(self, desc: str, unit: str = "it", total: int | None = None,
                 enabled: bool | None = None, file=None):
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False,
                         file=file if file is not None else sys.stderr,
                         disable=None if enabled is None else not enabled,
                         dynamic_ncols=True)

    def to(self, done: int, total: int | None = None) -> None:
        if total is not None and total != self._bar.total:
            self._bar.total = total
        self._bar.update(done - self._bar.n)

    def describe(self, desc: str) -> None:
        """A new label for the bar (the part of the work under way)."""
        self._bar.set_description(desc)

    def step(self, n: int = 1) -> None:
        self._bar.update(n)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
