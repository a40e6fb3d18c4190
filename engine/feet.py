"""The feet of a walking rig: a library's legs, a foot's ground-contact points, where a standing foot's ankle
belongs, and its pitch and tilt against the ground's plane."""

from __future__ import annotations

import weakref

import numpy as np

from . import quat
from .easing import smoothstep
from .footlock import Leg, chain_transforms, make_legs
from .gait import FEET, RigError, other_foot, rig_indices
from .kinematics import rotate_fixed

HEEL_RISE_BAND_M = (0.002, 0.008)  # a standing foot turns from heel to ball pivot as its heel rises this far


_STANCE_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def walking_problem(library) -> str | None:
    """Why `library` cannot walk (no ankle height, a leg its rig does not name, a foot it has no steps of), or None."""
    if getattr(library, "ankle_height", None) is None:
        return "the library has no ankle height: walks need one"
    try:  # every joint a leg needs, named by the rig and present in the skeleton
        rig_indices(library.skeleton, library.rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee", "ankle", "toe")])
    except RigError as e:
        return f"the library cannot walk: {e}"
    examples = getattr(library, "examples", None)  # (None: steps made on demand, for either foot)
    missing = [] if examples is None else [f for f in FEET if not any(e.foot == f for e in examples)]
    if missing:  # (with mirroring off: a library of one foot's steps has no mirror images for the other)
        return f"the library cannot walk: it has no steps of the {missing[0]} foot (swinging it)"
    return None


def library_legs(library) -> dict[str, Leg]:
    """Legs of the library's rig; the flat foot and the knee direction come from one typical step per foot."""
    try:
        return _STANCE_CACHE[library]
    except (KeyError, TypeError):
        pass
    if (problem := walking_problem(library)) is not None:
        raise ValueError(problem)
    typical = {spec.name: spec.typical for spec in library.parameters}
    flat, samples = {}, []
    for swing in FEET:
        blend = library.blend(typical, swing)
        k0, k3 = blend.keytimes[0], blend.keytimes[-1]
        times = k0 + (k3 - k0) * np.linspace(0.0, 1.0, 21)
        root, rot = blend.sample(times)
        samples.append((root, rot))
        stance = other_foot(swing)
        ankle = library.skeleton.index(library.rig[f"{stance}_ankle"])
        grot, _ = chain_transforms(library.skeleton, tuple(library.skeleton.chain(ankle)), root, rot)
        flat[stance] = grot[ankle][10]  # mid-stance (the stance frame has yaw 0)
    root = np.concatenate([s[0] for s in samples])
    rot = np.concatenate([s[1] for s in samples])
    legs = make_legs(library.skeleton, library.rig, library.ankle_height, flat, rot, root)
    try:
        _STANCE_CACHE[library] = legs
    except TypeError:
        pass
    return legs


HEEL_BEHIND = 0.38  # where no heel joint exists: the heel is this fraction of the heel-ball length behind the ankle
# The sole is checked against the ground at points this far apart from the heel to the ball: a stair's nosing
# under the arch is narrower than the foot (checking the heel and the ball alone lets it through), and at 2 cm
# apart a nosing between two points still reached 2.9 mm into a sole coming down past it.
SOLE_SPACING_M = 0.015
_LEG_CONSTANTS: dict[int, tuple] = {}  # id(leg) -> (leg, skeleton, vectors, flat ball, sole): kept alive, so ids stay theirs


def _leg_constants(leg: Leg, skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot-frame vectors (5, 3) rotated together per frame (sole heel, ball, toe joint, heel below the
    ankle, +Z: the foot's heading), the sole heel and ball of the flat foot at yaw 0 from the ankle (2, 3),
    and the sole from its heel to its ball at most SOLE_SPACING_M apart (P, 3), in the foot's frame."""
    cached = _LEG_CONSTANTS.get(id(leg))
    if cached is not None and cached[0] is leg and cached[1] is skeleton:
        return cached[2:]
    heel = leg.heel_local - HEEL_BEHIND * (leg.ball_local - leg.heel_local) * np.array([1.0, 0.0, 1.0])
    vectors = np.stack([heel, leg.ball_local, skeleton.offsets[leg.toe], leg.heel_local, [0.0, 0.0, 1.0]])
    flat = quat.mul_vec(leg.flat_rotation, vectors[:2])
    pieces = max(int(np.ceil(np.linalg.norm(leg.ball_local - heel) / SOLE_SPACING_M)), 1)
    sole = heel + np.linspace(0.0, 1.0, pieces + 1)[:, None] * (leg.ball_local - heel)
    if len(_LEG_CONSTANTS) > 64:
        _LEG_CONSTANTS.clear()
    _LEG_CONSTANTS[id(leg)] = (leg, skeleton, vectors, flat, sole)
    return vectors, flat, sole


def _rotated_foot(leg: Leg, skeleton, rotation: np.ndarray, toe_rotation: np.ndarray):
    """The foot's contact points (..., P, 3) (heel, ball, toe tip) and its rotated frame vectors (..., 5, 3)."""
    vec = rotate_fixed(rotation, _leg_constants(leg, skeleton)[0])
    pts = vec[..., :2, :]
    if leg.toe_tip is not None:
        tip = vec[..., 2, :] + rotate_fixed(quat.mul(rotation, toe_rotation), leg.toe_tip)
        pts = np.concatenate([pts, tip[..., None, :]], axis=-2)
    return pts, vec


def sole_points(leg: Leg, skeleton, rotation: np.ndarray, toe_rotation: np.ndarray) -> np.ndarray:
    """Offsets from the ankle (..., P, 3) of the foot's ground-contact points: along the sole from the heel
    to the ball (at most SOLE_SPACING_M apart), then the toe tip."""
    sole = rotate_fixed(rotation, _leg_constants(leg, skeleton)[2])
    if leg.toe_tip is None:
        return sole
    tip = rotate_fixed(rotation, skeleton.offsets[leg.toe]) + rotate_fixed(quat.mul(rotation, toe_rotation), leg.toe_tip)
    return np.concatenate([sole, tip[..., None, :]], axis=-2)


def sole_heel(leg: Leg, skeleton, rotation: np.ndarray) -> np.ndarray:
    """Offset from the ankle (..., 3) of the foot's rearmost contact point (sole_points' first)."""
    return rotate_fixed(rotation, _leg_constants(leg, skeleton)[2][0])


def standing_ankle(leg: Leg, skeleton, rotation: np.ndarray, toe_rotation: np.ndarray,
                   with_toe: bool = False, slope: np.ndarray | None = None):
    """Where a standing ankle belongs (..., 3) relative to its footprint (ground point at the origin) for a
    blended step's foot rotation: its lowest contact point on the ground, over the footprint while the
    foot is flat, rolling about the fixed heel of the flat foot while the toe is up (heel strike) and about
    its fixed ball once the heel is up (each blended in smoothly as the heel or the ball rises
    HEEL_RISE_BAND_M above the other).

    `slope` (..., 2), in the same frame, makes the ground the plane y = s·(x, z) through the footprint
    (heights are then measured from it). Blends of fixed stance feet drift and sink a little; this pins the
    foot without changing how it rolls. `with_toe` also returns the ankle->toe-joint vector (..., 3).
    """
    pts, vec = _rotated_foot(leg, skeleton, rotation, toe_rotation)
    heel, sole_heel, ball = vec[..., 3, :], pts[..., 0, :], pts[..., 1, :]
    # The flat foot's heel and ball turned to the foot's heading (a rotation about +Y by the heading's
    # angle), and on a slope tilted with the foot onto the plane.
    fwd = vec[..., 4, :]
    tilt = None
    if slope is not None:
        tilt = slope_tilt(slope)
        # the heading before the foot was tilted: tilted across a slope, a foot pitched up over its ball heads
        # aside, and its ball slid 9 mm across a 20 deg slope as the heel rose
        fwd = quat.mul_vec(quat.inv(tilt), fwd)
    h = np.hypot(fwd[..., 0], fwd[..., 2])
    level = h > 0.0
    cos_y = np.where(level, fwd[..., 2] / np.where(level, h, 1.0), 1.0)[..., None]
    sin_y = np.where(level, fwd[..., 0] / np.where(level, h, 1.0), 0.0)[..., None]
    flat = _leg_constants(leg, skeleton)[1]  # (2, 3): heel, ball
    flat = np.stack([flat[:, 0] * cos_y + flat[:, 2] * sin_y, np.broadcast_to(flat[:, 1], cos_y.shape[:-1] + (2,)),
                     flat[:, 2] * cos_y - flat[:, 0] * sin_y], axis=-1)  # (..., 2, 3)
    if tilt is not None:
        flat = quat.mul_vec(tilt[..., None, :], flat)
    # Over the footprint -> a pivot as the heel (or the ball) rises above the other through HEEL_RISE_BAND_M:
    # a blend's flat foot wobbles by a fraction of a millimetre, which must not move the ankle (no switch at zero).
    lo, hi = HEEL_RISE_BAND_M
    rise = heel[..., 1] - ball[..., 1]
    if slope is not None:  # above the plane, not above the ball's level
        rise = rise - slope[..., 0] * (heel[..., 0] - ball[..., 0]) - slope[..., 1] * (heel[..., 2] - ball[..., 2])
    on_ball, on_heel = smoothstep((rise - lo) / (hi - lo)), smoothstep((-rise - lo) / (hi - lo))
    dx = on_ball * (flat[..., 1, 0] - ball[..., 0]) + on_heel * (flat[..., 0, 0] - sole_heel[..., 0])
    dz = on_ball * (flat[..., 1, 2] - ball[..., 2]) + on_heel * (flat[..., 0, 2] - sole_heel[..., 2])
    if slope is None:
        height = -pts[..., 1].min(axis=-1)
    else:  # the ankle over (dx, dz) as high as puts the lowest contact point on the plane
        sx, sz = slope[..., 0, None], slope[..., 1, None]
        height = (sx * (dx[..., None] + pts[..., 0]) + sz * (dz[..., None] + pts[..., 2]) - pts[..., 1]).max(axis=-1)
    stand = np.stack([dx, height, dz], axis=-1)
    return (stand, vec[..., 2, :]) if with_toe else stand


def slope_tilt(slope: np.ndarray) -> np.ndarray:
    """The rotations (..., 4) from +Y onto the normals of the planes y = s·(x, z) of slopes (..., 2)."""
    normal = np.stack([-slope[..., 0], np.ones(slope.shape[:-1]), -slope[..., 1]], axis=-1)
    return quat.between(np.broadcast_to([0.0, 1.0, 0.0], normal.shape), normal)


def plane_tilt(slope: np.ndarray, yaw_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For planes of slopes (k, 2) (world) and frames turned by yaw_q (k, 4): the rotations (k, 4) from +Y
    onto each plane's normal and the slopes (k, 2), both in the turned frame."""
    raw = quat.mul_vec(quat.inv(yaw_q), np.stack([slope[:, 0], np.zeros(len(slope)), slope[:, 1]], axis=-1))[:, [0, 2]]
    return slope_tilt(raw), raw


def pitch_deg(toe: np.ndarray, slope: np.ndarray | None) -> np.ndarray:
    """Angle (degrees) of ankle->toe-joint vectors (F, 3) above the ground plane of `slope` (F, 2) (level if None)."""
    if slope is None:
        return np.degrees(np.arctan2(toe[:, 1], np.hypot(toe[:, 0], toe[:, 2])))
    # against the plane's unit normal (-s_x, 1, -s_z)/|.|: the vertical offset over the run would skew it
    along_normal = (toe[:, 1] - slope[:, 0] * toe[:, 0] - slope[:, 1] * toe[:, 2]) / np.sqrt(1.0 + quat.dot(slope, slope))
    return np.degrees(np.arcsin(np.clip(along_normal / np.sqrt(quat.dot(toe, toe)), -1.0, 1.0)))
