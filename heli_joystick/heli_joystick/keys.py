"""Terminal keys for the keyboard teleop: decoding them and what each does. Plain Python."""

from __future__ import annotations

#: Escape sequences of the arrow keys (normal and application cursor mode).
ARROWS = {b"\x1b[A": "up", b"\x1b[B": "down", b"\x1b[C": "right", b"\x1b[D": "left",
          b"\x1bOA": "up", b"\x1bOB": "down", b"\x1bOC": "right", b"\x1bOD": "left"}

#: key -> (Reference field, direction): each press moves the field one step.
MOVES = {
    "right": ("pitch", +1), "left": ("pitch", -1),
    "up": ("elevation_rate", +1), "down": ("elevation_rate", -1),
    "d": ("travel_rate", +1), "a": ("travel_rate", -1),
    "w": ("elevation", +1), "s": ("elevation", -1),
}
NEUTRAL_KEYS = (" ", "0")
QUIT_KEYS = ("q", "Q")
HELP_KEYS = ("h", "?")

HELP = """\
heli keyboard teleop: each key press moves one reference by one step
  <- / ->   pitch            - / +
  up/down   elevation rate   + / -
  a / d     travel rate      - / +
  w / s     elevation        + / -
  space, 0  all back to neutral (0)
  h, ?      this help
  q, Ctrl-C quit (the terminal is restored)"""


class KeyDecoder:
    """Decode terminal bytes into key names ('up', 'a', ' ', ...), across split escape sequences."""

    def __init__(self) -> None:
        self._pending = b""

    def feed(self, data: bytes) -> list[str]:
        buf = self._pending + data
        self._pending = b""
        keys: list[str] = []
        i = 0
        while i < len(buf):
            if buf[i:i + 1] == b"\x1b":
                rest = buf[i:i + 3]
                if rest in ARROWS:
                    keys.append(ARROWS[rest])
                    i += 3
                    continue
                if len(rest) < 3 and any(seq.startswith(rest) for seq in ARROWS):
                    self._pending = rest  # the rest of the sequence is still to come
                    return keys
                keys.append("escape")
                i += 1
                continue
            ch = buf[i:i + 1].decode("latin-1")
            keys.append(ch)
            i += 1
        return keys


def apply_key(key: str, values: dict[str, float], steps: dict[str, float],
              limits: dict[str, float]) -> bool:
    """Move `values` for one key press (clamped to +-limit); True if it changes the reference."""
    if key in NEUTRAL_KEYS:
        for f in values:
            values[f] = 0.0
        return True
    move = MOVES.get(key)
    if move is None:
        return False
    field, sign = move
    v = values[field] + sign * steps[field]
    limit = limits[field]
    v = max(-limit, min(limit, v))
    values[field] = 0.0 if abs(v) < 1e-12 else round(v, 12)
    return True
