"""Keytimes and generic time: g_M(t) = i + (t - K_i)/(K_{i+1} - K_i) and its inverse, batched."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class KeytimeError(ValueError):
    """Keytimes that are not finite, strictly increasing, or not the same count across a library."""


def validate_keytimes(keytimes, duration: float | None = None, *, name: str = "keytimes") -> np.ndarray:
    """Keytimes as a float array (K,), K >= 2, finite, strictly increasing, inside [0, duration] if given."""
    k = np.asarray(keytimes, dtype=float)
    if k.ndim != 1 or k.size < 2:
        raise KeytimeError(f"{name} must be a list of at least 2 times, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise KeytimeError(f"{name} must be finite numbers")
    bad = np.flatnonzero(np.diff(k) <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise KeytimeError(f"{name} must be strictly increasing: K{i}={k[i]:g} >= K{i + 1}={k[i + 1]:g}")
    if duration is not None and (k[0] < -1e-9 or k[-1] > duration + 1e-9):
        raise KeytimeError(f"{name} [{k[0]:g}, {k[-1]:g}] s lie outside the clip's [0, {duration:g}] s")
    return k


def stack_keytimes(keytimes: Sequence, names: Sequence[str] | None = None) -> np.ndarray:
    """Validated keytimes of a library as (n, K); every example must have the same count."""
    names = list(names) if names is not None else [f"example {i}" for i in range(len(keytimes))]
    rows = [validate_keytimes(k, name=f"keytimes of {n}") for k, n in zip(keytimes, names)]
    if not rows:
        raise KeytimeError("no keytimes given")
    counts = {r.size for r in rows}
    if len(counts) > 1:
        first = rows[0].size
        odd = next(n for r, n in zip(rows, names) if r.size != first)
        raise KeytimeError(f"all examples need the same number of keytimes: {names[0]} has {first}, {odd} has "
                           f"{next(r.size for r in rows if r.size != first)}")
    return np.stack(rows)


def _segment(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Index i of the segment [edges_i, edges_{i+1}) holding x, clamped to the end segments (linear extrapolation)."""
    i = np.zeros(np.broadcast_shapes(x.shape, edges.shape[:-1] + (1,)), dtype=int)
    for e in range(1, edges.shape[-1] - 1):  # a few keytimes: one comparison each
        i += x >= edges[..., e, None]
    return i


def generic_time(times, keytimes) -> np.ndarray:
    """g_M(t) for times (..., T) and keytimes (..., K) broadcast over the leading axes; -> (..., T).

    Outside [K_0, K_last] the first/last segment extends linearly.
    """
    k = np.asarray(keytimes, dtype=float)
    t = np.asarray(times, dtype=float)
    i = _segment(t, k)
    k0, k1 = _bounds(k, i)
    return i + (t - k0) / (k1 - k0)


def _bounds(k: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keytimes K_i and K_{i+1} (..., T) for segment indices i (..., T) of keytimes k (..., K)."""
    if k.ndim == 1:
        return k[i], k[i + 1]
    if k.ndim == 2 and k.shape[0] == i.shape[0]:  # one row of keytimes per row of times (fancy indexing is cheap)
        rows = np.arange(k.shape[0])[:, None]
        return k[rows, i], k[rows, i + 1]
    k = np.broadcast_to(k, i.shape[:-1] + k.shape[-1:])
    return np.take_along_axis(k, i, -1), np.take_along_axis(k, i + 1, -1)


def generic_time_inverse(generic, keytimes) -> np.ndarray:
    """g_M⁻¹(g) = K_i + (g - i)(K_{i+1} - K_i), i = ⌊g⌋ clamped to the segments; generic (..., T), keytimes (..., K)."""
    k = np.asarray(keytimes, dtype=float)
    g = np.asarray(generic, dtype=float)
    g = np.broadcast_to(g, np.broadcast_shapes(g.shape, k.shape[:-1] + (1,)))
    i = np.clip(np.floor(g).astype(int), 0, k.shape[-1] - 2)
    k0, k1 = _bounds(k, i)
    return k0 + (g - i) * (k1 - k0)


def generic_grid(keytime_count: int, samples_per_interval) -> np.ndarray:
    """Generic times 0 .. K-1 with `samples_per_interval` (one int, or one per interval) uniform steps in
    each keytime interval; every keytime is on the grid."""
    counts = np.broadcast_to(np.asarray(samples_per_interval, dtype=int), (keytime_count - 1,))
    if keytime_count < 2 or np.any(counts < 1):
        raise ValueError("a generic-time grid needs >= 2 keytimes and >= 1 sample per interval")
    parts = [i + np.arange(c) / c for i, c in enumerate(counts)]
    return np.concatenate(parts + [np.array([keytime_count - 1.0])])

