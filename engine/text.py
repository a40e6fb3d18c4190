"""User text in answers: input quoted in error messages (repr'd and cut short, so an answer never repeats a huge
input), and names and titles checked to print as one line."""

from __future__ import annotations

import unicodedata

QUOTE_LIMIT = 60  # characters of a quoted value before it is cut
BIDI_CONTROLS = set("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f\u061c")  # direction controls, marks
NOT_ONE_LINE = {"Cc", "Cs", "Zl", "Zp"}  # control characters, lone surrogates, line and paragraph separators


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


def not_one_line(text: str) -> str | None:
    """What keeps `text` from being one line of printable text ("holds U+000A, U+202E"), or None: names and titles
    are printed in listings and terminals."""
    odd = sorted({c for c in text if unicodedata.category(c) in NOT_ONE_LINE or c in BIDI_CONTROLS})
    return f"holds {', '.join(f'U+{ord(c):04X}' for c in odd)}" if odd else None
