"""User input quoted in error messages: repr'd and cut short, so an answer never repeats a huge input."""

from __future__ import annotations

QUOTE_LIMIT = 60  # characters of a quoted value before it is cut


def quoted(value, limit: int = QUOTE_LIMIT) -> str:
    """repr(value) (a string as it is written: quotes and escapes), cut to `limit` characters plus '...'."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def against(value: float, *limits: float) -> str:
    """`value` to 3 significant digits, or to as many more as it takes to lie on the same side of each of `limits`
    as it does (a step 1.8004 m long is not "1.8, from -0.3 to 1.8")."""
    for digits in range(3, 17):
        text = f"{value:.{digits}g}"
        if all((float(text) > limit) == (value > limit) and (float(text) < limit) == (value < limit) for limit in limits):
            return text
    return repr(value)
