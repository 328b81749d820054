"""`heli report`, with a rig's run set against its model flown by this package's engine."""

from __future__ import annotations

from heli_analysis.report import add_arguments  # noqa: F401 (the verb's arguments)


def run(args) -> int:
    from heli_analysis import report
    from heli_offline.replay import fly_from

    return report.run(args, fly=fly_from)
