"""What counts as a number in user input: a finite real, not a bool (an integer too large for a float is none)."""

from __future__ import annotations

import math
import numbers


def is_real(value) -> bool:
    """A finite int or float (numpy's too); False for bools, strings, None, inf, nan and ints beyond a float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False
