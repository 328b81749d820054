"""A verb's `--json` output: one JSON object, strict (a NaN or infinite number is null,
numpy's numbers and arrays their Python values, a path its text)."""

from __future__ import annotations

import json
import math
from pathlib import PurePath
from typing import Any


def plain(value: Any) -> Any:
    """value with every number JSON can hold, everything else made so."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, PurePath):
        return str(value)
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(value: Any) -> str:
    """The JSON text of value (plain), indented."""
    return json.dumps(plain(value), indent=2, allow_nan=False)
