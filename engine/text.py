"""User input quoted in error messages: repr'd and cut short, so an answer never repeats a huge input."""

from __future__ import annotations

QUOTE_LIMIT = 60  # characters of a quoted value before it is cut


def quoted(value, limit: int = QUOTE_LIMIT) -> str:
    """repr(value) (a string as it is written: quotes and escapes), cut to `limit` characters plus '...'."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."
