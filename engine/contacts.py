"""Foot contact detection on captured motion: speed and height over the local ground, with hysteresis."""

# Heel strikes (a foot coming down after a lifted swing) and toe-offs are the contact starts and ends.

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import gaussian_filter1d


@dataclass(frozen=True)
class ContactSettings:
    """Thresholds in metres and seconds, so they hold at any frame rate and scale."""

    smooth_s: float = 0.02  # gaussian smoothing of the foot points (capture noise)
    strike_speed: float = 0.65  # m/s: a moving foot counts as planted once slower than this
    lift_speed: float = 1.0  # m/s: a planted foot counts as lifted once faster than this (hysteresis)
    ground_window_s: float = 0.3  # the local ground is the lowest height within this many seconds either side
    planted_height: float = 0.05  # m above the local ground: higher than this is in the air whatever the speed
    min_contact_s: float = 0.06  # shorter contacts are noise
    min_swing_s: float = 0.04  # shorter swings are noise
    settle_speed: float = 0.25  # m/s: after a strike the ankle has settled (foot flat) once slower than this
    settle_s: float = 0.1  # ... looked for this long after the strike
    min_lift: float = 0.04  # m: a swing whose foot rises less than this (or never moves fast) is a slide


@dataclass
class FootContacts:
    """Contacts of one foot: `planted` per frame and the (start, end) frame intervals, end inclusive."""

    foot: str
    planted: np.ndarray  # (F,) bool
    intervals: list[tuple[int, int]]
    strikes: np.ndarray  # frames where a contact starts after a lifted swing (heel strikes)
    toe_offs: np.ndarray  # frames where a contact ends (last planted frame + 1)
    settled: np.ndarray  # per strike, the frame its ankle has come to rest (the foot stands flat)
    slides: list[tuple[int, int]] = field(default_factory=list)  # unlifted moves merged into contacts
    cut_short: np.ndarray | None = None  # per strike, whether the clip ended before its ankle came to rest


def smoothed(points: np.ndarray, fps: float, seconds: float) -> np.ndarray:
    """Positions (F, ..., 3) smoothed along time with a gaussian of `seconds` standard deviation."""
    sigma = seconds * fps
    if sigma <= 0.0 or points.shape[0] < 3:
        return np.asarray(points, dtype=float)
    return gaussian_filter1d(np.asarray(points, dtype=float), sigma, axis=0, mode="nearest")


def speeds(points: np.ndarray, fps: float) -> np.ndarray:
    """Speed (F, ...) of positions (F, ..., 3) by central differences."""
    if points.shape[0] < 2:
        return np.zeros(points.shape[:-1])
    return np.linalg.norm(np.gradient(points, axis=0), axis=-1) * fps


def height_over_local_ground(heights: np.ndarray, fps: float, window_s: float) -> np.ndarray:
    """Height (F, ...) above the ground under a point: the lowest height it reached within `window_s`
    before, or within `window_s` after, whichever is higher (on a step up the ground ahead counts,
    on a step down the ground behind)."""
    n = max(1, int(round(window_s * fps))) + 1
    x = np.asarray(heights, dtype=float)
    pad = [(n - 1, n - 1)] + [(0, 0)] * (x.ndim - 1)
    windows = sliding_window_view(np.pad(x, pad, mode="edge"), n, axis=0)  # (F + n - 1, ..., n)
    before = windows[: x.shape[0]].min(axis=-1)  # frames t-n+1 .. t
    after = windows[n - 1 :].min(axis=-1)  # frames t .. t+n-1
    return x - np.maximum(before, after)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) inclusive index pairs of the True runs of a 1-D boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(int))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def hysteresis(low: np.ndarray, high: np.ndarray, start: bool) -> np.ndarray:
    """State that turns on where `low` holds and off where `high` holds, keeping its value in between."""
    # Each frame's state is the last decisive frame's verdict (on=low, off=high) at or before it.
    decisive = low | high
    idx = np.where(decisive, np.arange(low.size), -1)
    last = np.maximum.accumulate(idx)
    return np.where(last >= 0, low[np.maximum(last, 0)], start)


def detect_foot_contacts(
    ankle: np.ndarray, toe: np.ndarray, fps: float, foot: str = "left", settings: ContactSettings | None = None
) -> FootContacts:
    """Contacts of one foot from its ankle and toe-tip tracks (F, 3), metres, +Y up."""
    s = settings or ContactSettings()
    F = ankle.shape[0]
    pts = smoothed(np.stack([ankle, toe], axis=1), fps, s.smooth_s)  # (F, 2, 3)
    point_speed = speeds(pts, fps)  # (F, 2)
    ankle_speed = point_speed[:, 0]  # a strike is the ankle (heel) arriving
    speed = point_speed.min(axis=1)  # the foot stays planted while heel or toe stands (rolling over the toe)
    height = height_over_local_ground(pts[..., 1], fps, s.ground_window_s).min(axis=1)
    low = height < s.planted_height
    planted = hysteresis(low & (ankle_speed < s.strike_speed), ~low | (speed > s.lift_speed), bool(low[0] and speed[0] < s.lift_speed))
    planted = _drop_short(planted, int(np.ceil(s.min_contact_s * fps)), True)
    planted = _drop_short(planted, int(np.ceil(s.min_swing_s * fps)), False)
    # Swings that never lift the foot are slides or pivots: keep the foot planted through them.
    slides = []
    for a, b in runs(~planted):
        if a == 0 or b == F - 1:
            continue
        before = [c for c in runs(planted[:a]) if c[1] == a - 1][0]
        ground = pts[before[0] : a, :, 1].min(axis=0)  # each point's lowest height in the contact before
        lift = float(np.max(pts[a : b + 1, :, 1] - ground[None, :]))
        if lift < s.min_lift or speed[a : b + 1].max() < s.lift_speed:
            planted[a : b + 1] = True
            slides.append((a, b))
    intervals = runs(planted)
    strikes = np.array([a for a, _ in intervals if a > 0], dtype=int)
    toe_offs = np.array([b + 1 for _, b in intervals if b < F - 1], dtype=int)
    settling = [_settle(ankle_speed, a, b, fps, s) for a, b in intervals if a > 0]
    settled = np.array([f for f, _ in settling], dtype=int)
    cut = np.array([c for _, c in settling], dtype=bool)
    return FootContacts(foot, planted, intervals, strikes, toe_offs, settled, slides, cut)


def _settle(ankle_speed: np.ndarray, start: int, end: int, fps: float, s: ContactSettings) -> tuple[int, bool]:
    """First frame of the contact [start, end] whose ankle is at rest; the slowest frame if none is, soon. And
    whether the clip ended before it could: no frame at rest, the clip's last frame sooner than settle_s on."""
    last = start + int(round(s.settle_s * fps))
    window = ankle_speed[start : min(end, last) + 1]
    slow = np.flatnonzero(window < s.settle_speed)
    return start + int(slow[0] if slow.size else np.argmin(window)), not slow.size and last > ankle_speed.size - 1


def _drop_short(mask: np.ndarray, min_len: int, value: bool) -> np.ndarray:
    """Flip interior runs of `value` shorter than `min_len` frames."""
    out = mask.copy()
    for a, b in runs(mask == value):
        if b - a + 1 < min_len and a > 0 and b < mask.size - 1:
            out[a : b + 1] = not value
    return out
