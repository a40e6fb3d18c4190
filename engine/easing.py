"""Easing curves over a normalised time s (clipped to [0, 1]), for blend weights that must not pop."""

from __future__ import annotations

import numpy as np


def smoothstep(s: np.ndarray) -> np.ndarray:
    """3s² − 2s³: rises from 0 to 1 with zero slope at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)
