"""`heli analyze`, with `--compare-sim`'s model flown by this package's engine."""

from __future__ import annotations

from heli_analysis.analyze import add_arguments  # noqa: F401 (the verb's arguments)


def run(args) -> int:
    from heli_analysis import analyze
    from heli_offline.replay import fly_from

    return analyze.run(args, fly=fly_from)
