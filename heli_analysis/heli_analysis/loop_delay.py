"""A realtime run's loop delay as its plant measured it, from the bag's metadata."""

from __future__ import annotations

import json

from heli_bag import bagio

#: The metadata key (heli_record.recording.LOOP_DELAY_KEY).
KEY = "heli.loop_delay"


def of_bag(bag) -> dict | None:
    """Return the bag's loop-delay figures, or None (lockstep, or a bag without them)."""
    text = bagio.custom_data(bag).get(KEY)
    if text is None:
        return None
    try:
        figures = json.loads(text)
    except ValueError:
        return None
    return figures if isinstance(figures, dict) else None


def text(figures: dict) -> str:
    """Say the figures in one line, e.g. 'loop delay p50 0.82 ms, p99 2.05 ms, max 4.1 ms; ...'."""
    def ms(key: str) -> str:
        v = figures.get(key)
        return "—" if v is None else f"{v * 1e3:.3g} ms"

    met = figures.get("deadline_met")
    share = "—" if met is None else f"{met * 100:.1f} %"
    return (f"loop delay p50 {ms('p50_s')}, p99 {ms('p99_s')}, max {ms('max_s')}; "
            f"{share} of {figures.get('samples', 0)} samples answered within one sample")
