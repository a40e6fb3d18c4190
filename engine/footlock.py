"""Foot locking: a post-process that pins standing feet to their footprints and lifts swing feet over terrain."""

# Each leg is solved by analytic two-bone IK (hip-knee-ankle); the foot's global rotation is then set
# directly, so the ankle joint absorbs the change, but for a twist about the leg beyond what an ankle can take:
# the knee turns with the foot for that. Weights blend every correction in and out smoothly.

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d, maximum_filter1d

from . import quat
from .easing import smoothstep
from .gait import FEET, rig_indices
from .kinematics import rotate_fixed, two_bone_ik
from .skeleton import Skeleton

UP = np.array([0.0, 1.0, 0.0])
ANKLE_TWIST_RAD = np.radians(10.0)  # the most of a foot's twist about the leg its ankle takes (lock_legs)


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg, the knee's bend direction in the thigh frame and the foot's contact points."""

    foot: str
    hip: int
    knee: int
    ankle: int
    toe: int
    chain: tuple[int, ...]  # root ... hip, knee, ankle
    pole_local: np.ndarray  # direction the knee points, in the thigh's (hip joint's) frame
    heel_local: np.ndarray  # sole point below the ankle, in the foot's frame
    toe_tip: np.ndarray | None  # toe end-site offset in the toe's frame
    flat_pitch_deg: float = 0.0  # slope of the ankle->toe-joint line when the foot stands flat
    ball_local: np.ndarray | None = None  # sole point below the toe joint (heel-off pivot), foot frame
    flat_rotation: np.ndarray | None = None  # foot's global rotation standing flat at yaw 0


@dataclass
class FootTarget:
    """Where one foot should be, per frame: ankle position and foot global rotation, a weight and a lift.

    Weight 0 keeps the input pose, 1 reaches the target; `lift` moves the ankle on top: (F,) metres up, or
    (F, 3) an offset.
    """

    ankle: np.ndarray  # (F, 3)
    rotation: np.ndarray  # (F, 4)
    weight: np.ndarray  # (F,)
    lift: np.ndarray | None = None  # (F,) or (F, 3)
    softness: np.ndarray | None = None  # (F,) metres: soft reach near full extension (no knee snap)


def chain_transforms(
    skeleton: Skeleton, chain: tuple[int, ...], root_positions: np.ndarray, rotations: np.ndarray
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Global rotations and positions of the joints of `chain` (root first) only: cheaper than full FK."""
    grot = {chain[0]: rotations[..., chain[0], :]}
    gpos = {chain[0]: root_positions}
    for p, j in zip(chain[:-1], chain[1:]):
        gpos[j] = rotate_fixed(grot[p], skeleton.offsets[j]) + gpos[p]
        grot[j] = quat.mul(grot[p], rotations[..., j, :])
    return grot, gpos


def legs_transforms(
    skeleton: Skeleton, legs: Mapping[str, Leg], root_positions: np.ndarray, rotations: np.ndarray
) -> dict[str, tuple[dict[int, np.ndarray], dict[int, np.ndarray]]]:
    """`chain_transforms` of every leg's chain, per foot (leg by leg: stacking the legs was slower)."""
    return {foot: chain_transforms(skeleton, leg.chain, root_positions, rotations) for foot, leg in legs.items()}


def make_legs(
    skeleton: Skeleton,
    rig: Mapping[str, str],
    ankle_height: float,
    flat_foot_rotation: Mapping[str, np.ndarray],
    sample_rotations: np.ndarray | None = None,
    sample_root: np.ndarray | None = None,
) -> dict[str, Leg]:
    """Legs of a rig. `flat_foot_rotation[foot]` is the foot's global rotation when it stands flat at yaw 0
    (gives the sole point below the ankle); sample frames, when given, show which way the knee bends."""
    idx = rig_indices(skeleton, rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee", "ankle", "toe")])
    legs = {}
    for foot in FEET:
        hip, knee, ankle, toe = (idx[f"{foot}_{r}"] for r in ("hip", "knee", "ankle", "toe"))
        chain = tuple(skeleton.chain(ankle))
        if chain[-3:] != (hip, knee, ankle):
            raise ValueError(f"{foot} leg: ankle's parent must be the knee and the knee's the hip")
        pole = np.array([0.0, 0.0, 1.0])
        if sample_rotations is not None:
            root = np.zeros(sample_rotations.shape[:-2] + (3,)) if sample_root is None else sample_root
            grot, gpos = chain_transforms(skeleton, chain, root, sample_rotations)
            a, b, c = gpos[hip], gpos[knee], gpos[ankle]
            axis = quat.normalize(c - a)
            off = (b - a) - np.sum((b - a) * axis, axis=-1, keepdims=True) * axis
            local = quat.mul_vec(quat.inv(grot[hip]), off)
            weight = np.linalg.norm(off, axis=-1)
            if np.sum(weight) > 1e-6:
                pole = np.sum(local, axis=tuple(range(local.ndim - 1)))
                pole = pole / max(np.linalg.norm(pole), 1e-12)
        flat = np.asarray(flat_foot_rotation[foot], dtype=float)
        heel = quat.mul_vec(quat.inv(flat), -float(ankle_height) * UP)
        tip = skeleton.end_sites.get(toe)
        d = quat.mul_vec(flat, skeleton.offsets[toe])
        pitch = float(np.degrees(np.arctan2(d[1], np.hypot(d[0], d[2]))))
        ball = skeleton.offsets[toe] + quat.mul_vec(quat.inv(flat), -(d[1] + float(ankle_height)) * UP)
        legs[foot] = Leg(foot, hip, knee, ankle, toe, chain, pole, heel, None if tip is None else np.asarray(tip),
                         pitch, ball, flat)
    return legs


def foot_points(
    skeleton: Skeleton, leg: Leg, root_positions: np.ndarray, rotations: np.ndarray, transforms=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ankle (F, 3), foot global rotation (F, 4) and contact points (F, P, 3): heel, toe joint, toe tip.
    `transforms`, when given, is the leg's `chain_transforms` of this pose."""
    grot, gpos = transforms or chain_transforms(skeleton, leg.chain, root_positions, rotations)
    ankle, foot_rot = gpos[leg.ankle], grot[leg.ankle]
    points = ankle[..., None, :] + rotate_fixed(foot_rot, np.stack([leg.heel_local, skeleton.offsets[leg.toe]]))
    if leg.toe_tip is not None:
        tip = points[..., 1, :] + rotate_fixed(quat.mul(foot_rot, rotations[..., leg.toe, :]), leg.toe_tip)
        points = np.concatenate([points, tip[..., None, :]], axis=-2)
    return ankle, foot_rot, points


def lock_legs(
    skeleton: Skeleton,
    legs: Mapping[str, Leg],
    root_positions: np.ndarray,
    rotations: np.ndarray,
    targets: Mapping[str, FootTarget],
    transforms: Mapping[str, tuple[dict, dict]] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """New local rotations (F, J, 4) with each targeted leg solved, and per foot the distance (F,) by which
    the ankle still misses its target (non-zero only where the leg cannot reach: it is then stretched).

    `transforms[foot]`, when given, is that leg's `chain_transforms` of the input pose (saves recomputing)."""
    rotations = np.array(rotations, dtype=float)
    feet = list(targets)
    if not feet:
        return rotations, {}
    lifted = [targets[f].lift is not None for f in feet]
    softened = [targets[f].softness is not None for f in feet]
    if len(set(lifted)) > 1 or len(set(softened)) > 1:  # solve legs of different kinds apart
        missing = {}
        for foot in feet:
            rotations, m = lock_legs(skeleton, legs, root_positions, rotations, {foot: targets[foot]}, transforms)
            missing.update(m)
        return rotations, missing
    # Every leg solved in one batch: arrays (L, ...) with the legs first.
    fk = []
    for foot in feet:
        leg = legs[foot]
        if transforms is not None and foot in transforms:
            fk.append(transforms[foot])
        else:
            fk.append(chain_transforms(skeleton, leg.chain, root_positions, rotations))

    def stacked(get):  # legs first; a leg's scalar weight or lift broadcasts over the frames of the others
        values = [np.asarray(get(foot, legs[foot], grot, gpos), dtype=float) for foot, (grot, gpos) in zip(feet, fk)]
        return np.stack(values if len({v.shape for v in values}) == 1 else np.broadcast_arrays(*values))

    a = stacked(lambda f, leg, grot, gpos: gpos[leg.hip])
    b = stacked(lambda f, leg, grot, gpos: gpos[leg.knee])
    c = stacked(lambda f, leg, grot, gpos: gpos[leg.ankle])
    hip_rot = stacked(lambda f, leg, grot, gpos: grot[leg.hip])
    knee_rot = stacked(lambda f, leg, grot, gpos: grot[leg.knee])
    ankle_rot = stacked(lambda f, leg, grot, gpos: grot[leg.ankle])
    parent = stacked(lambda f, leg, grot, gpos: grot[int(skeleton.parents[leg.hip])])
    per_leg = (len(feet),) + (1,) * (a.ndim - 2)

    def constant(values):
        values = np.asarray(values, dtype=float)
        return values.reshape(per_leg + values.shape[1:])

    thigh = constant([skeleton.offsets[legs[f].knee] for f in feet])
    shin = constant([skeleton.offsets[legs[f].ankle] for f in feet])
    w = np.clip(stacked(lambda f, *_: targets[f].weight), 0.0, 1.0)
    goal = c + w[..., None] * (stacked(lambda f, *_: targets[f].ankle) - c)
    if lifted[0]:
        lift = stacked(lambda f, *_: targets[f].lift)
        goal = goal + (lift if lift.ndim == goal.ndim else lift[..., None] * UP)
    wanted = goal
    if softened[0]:
        length = np.linalg.norm(thigh, axis=-1) + np.linalg.norm(shin, axis=-1)
        goal = soft_reach(a, goal, length, stacked(lambda f, *_: targets[f].softness))
    goal_rot = quat.slerp(ankle_rot, stacked(lambda f, *_: targets[f].rotation), w)
    pole = quat.mul_vec(hip_rot, constant([legs[f].pole_local for f in feet]))
    root_delta, mid_delta = two_bone_ik(a, b, c, goal, pole)
    # the knee turns with the foot: of the foot's correction, what twists it about the leg beyond the little an
    # ankle can (ANKLE_TWIST_RAD, softly) is the hip's to make, as a turn of the solved leg about the hip-goal line
    # (turning on the spot the ankle was twisted 55 deg; a pole turned by as much made the knee flip past 90 deg)
    axis = goal - a
    axis = axis / np.maximum(np.sqrt(np.einsum("...k,...k->...", axis, axis)), 1e-12)[..., None]
    twist = quat.twist_angle(quat.mul(goal_rot, quat.inv(ankle_rot)), axis)
    hip_twist = twist - ANKLE_TWIST_RAD * np.tanh(twist / ANKLE_TWIST_RAD)
    root_delta = quat.mul(quat.from_axis_angle(axis, hip_twist), root_delta)
    new_hip = quat.mul(root_delta, hip_rot)
    new_knee = quat.mul(root_delta, quat.mul(mid_delta, knee_rot))
    hip_local = quat.mul(quat.inv(parent), new_hip)
    knee_local = quat.mul(quat.inv(new_hip), new_knee)
    ankle_local = quat.normalize(quat.mul(quat.inv(new_knee), goal_rot))
    reached = a + quat.mul_vec(new_hip, thigh) + quat.mul_vec(new_knee, shin)
    miss = reached - wanted
    gap = np.sqrt(np.einsum("...k,...k->...", miss, miss))
    missing = {}
    for i, foot in enumerate(feet):
        leg = legs[foot]
        rotations[..., leg.hip, :] = hip_local[i]
        rotations[..., leg.knee, :] = knee_local[i]
        rotations[..., leg.ankle, :] = ankle_local[i]
        missing[foot] = gap[i]
    return rotations, missing


def soft_reach(root: np.ndarray, goal: np.ndarray, length: float, softness: np.ndarray) -> np.ndarray:
    """Goals (..., 3) pulled toward `root` so a two-bone chain of `length` approaches full extension
    exponentially (within `softness` of it) instead of snapping straight: the knee never pops."""
    d_vec = goal - root
    d = np.sqrt(np.einsum("...k,...k->...", d_vec, d_vec))
    s = np.maximum(softness, 1e-9)
    start = length - s
    soft = start + s * (1.0 - np.exp(-np.maximum(d - start, 0.0) / s))
    use = (softness > 0) & (d > start)
    scale = np.where(use, soft / np.maximum(d, 1e-12), 1.0)
    return root + d_vec * scale[..., None]


def rise_limited_segments(required: np.ndarray, bounds: np.ndarray, rise_per_frame: float) -> np.ndarray:
    """A lift (F,) at least `required` (F,) that rises ahead of it by at most `rise_per_frame` a frame, from
    nothing at the first frame of each segment required[bounds[k]:bounds[k+1]]: it starts rising early enough
    for what comes, where it can. lift(t) = max(required(t), min(rise·(t - start), max over s >= t in t's
    segment of required(s) - rise·(s - t)))."""
    r = np.asarray(required, dtype=float)
    lengths = np.diff(bounds)
    if not len(r) or not len(lengths):
        return r.copy()
    # one row per segment (padded after its end): a running maximum from each row's end
    column = np.arange(int(lengths.max()))
    inside = column[None, :] < lengths[:, None]
    ramp = rise_per_frame * column
    rows = np.full(inside.shape, -np.inf)
    rows[inside] = r
    ahead = np.maximum.accumulate((rows - ramp)[:, ::-1], axis=1)[:, ::-1] + ramp
    return np.maximum(np.minimum(ahead, ramp)[inside], r)


def spread_ascent_segments(lift: np.ndarray, bounds: np.ndarray, rise_per_frame: float) -> np.ndarray:
    """Ramps (F,) toward each lift that comes too soon after its segment's first frame to be reached at
    `rise_per_frame` (lift[s] > rise·s, s counted from the segment's start): each rises to it smoothly from that
    first frame, max over such s >= t of lift(s)·smoothstep(t / s), instead of the lift jumping when it is due.
    Nothing where every lift can be reached (rise_limited_segments rises to those)."""
    r = np.asarray(lift, dtype=float)
    out = np.zeros_like(r)
    frame = np.arange(len(r))
    segment = np.searchsorted(bounds, frame, side="right") - 1
    too_soon = r > rise_per_frame * (frame - bounds[segment])
    for g in np.unique(segment[too_soon]):  # the few steps with such a lift (over an obstacle near the toes)
        a, b = bounds[g], bounds[g + 1]
        k, late = np.arange(b - a), np.flatnonzero(too_soon[a:b])
        ramps = r[a + late] * smoothstep(k[:, None] / np.maximum(late, 1))  # (frames, lifts too soon)
        out[a:b] = np.where(k[:, None] <= late, ramps, 0.0).max(axis=1)
    return out


def spread_descent_segments(lift: np.ndarray, needed: np.ndarray, allowed: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """From the last frame of each segment where a lift is `needed` (F, bool) to its last frame where one is
    `allowed` (F, bool; the foot lands after it), the lift there coming down smoothly to nothing (F,), over all
    that time instead of at once."""
    r = np.asarray(lift, dtype=float)
    frame = np.arange(len(r))
    segment = np.searchsorted(bounds, frame, side="right") - 1
    last_needed, last_allowed = np.full(len(bounds) - 1, -1), np.full(len(bounds) - 1, -1)
    np.maximum.at(last_needed, segment[needed], frame[needed])
    np.maximum.at(last_allowed, segment[allowed], frame[allowed])
    a, b = last_needed[segment], last_allowed[segment]
    down = (a >= 0) & (frame >= a) & (frame <= b) & (b > a)
    out = np.zeros_like(r)
    out[down] = r[a[down]] * (1.0 - smoothstep((frame[down] - a[down]) / (b[down] - a[down])))
    return out


def smooth_lift_segments(required: np.ndarray, bounds: np.ndarray, half_width: int,
                         base: np.ndarray | None = None) -> np.ndarray:
    """A smooth lift (F,) at least `required` (F,) everywhere, each segment required[bounds[k]:bounds[k+1]] on its
    own, all at once: a running max over ±`half_width` frames, then a Hann average over as many (an average over ±h
    of a ±h running max never drops below the centre value, so clearance is kept). With `base` (F,: the height the
    lift is added to) the running max is of the heights to clear, base + required, less the base: where the base
    rises toward what it must clear, the lift comes down with it rather than a window later (and never below what
    is required)."""
    r = np.maximum(np.asarray(required, dtype=float), 0.0)
    h = int(half_width)
    lengths = np.diff(bounds)
    if h < 1 or not np.any(r > 0) or len(lengths) == 0:
        return r.copy()
    # One row per segment, nothing beyond its end for the running max, then its edge value (as the average pads)
    # over at least h more columns: each row smooths exactly as its segment alone.
    width = int(lengths.max()) + h
    column = np.arange(width)
    inside = column[None, :] < lengths[:, None]
    rows = np.zeros((len(lengths), width))
    rows[inside] = r
    if base is None:
        peak = maximum_filter1d(rows, 2 * h + 1, axis=1, mode="constant", cval=0.0)
    else:
        heights = np.zeros_like(rows)
        heights[inside] = base
        clear = np.where(rows > 0.0, rows + heights, -np.inf)
        peak = np.maximum(maximum_filter1d(clear, 2 * h + 1, axis=1, mode="constant", cval=-np.inf) - heights, 0.0)
    last = peak[np.arange(len(lengths)), np.maximum(lengths - 1, 0)]
    peak = np.where(inside, peak, last[:, None])
    smooth = convolve1d(peak, _hann_kernel(h), axis=1, mode="nearest")
    # A segment that needs nothing stays exactly zero.
    smooth[np.max(rows, axis=1) <= 0.0] = 0.0
    # (over a base the running max no longer bounds the average from below where the base bends or at the ends)
    return smooth[inside] if base is None else np.maximum(smooth[inside], r)


@functools.cache
def _hann_kernel(half_width: int) -> np.ndarray:
    kernel = np.hanning(2 * half_width + 3)[1:-1]
    return kernel / kernel.sum()
