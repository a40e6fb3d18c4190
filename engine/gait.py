"""Walking measurement: rig roles, footprints and step parameters measured on a motion."""

# This is the one measure shared by the generator, pseudo-example refinement, import and walk metrics.

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .motion import Motion
from .skeleton import Skeleton

ROLES = (
    "hips",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
)
FEET = ("left", "right")
STEP_PARAMETERS = ("forward_m", "lateral_m", "rise_m", "turn_deg")


class RigError(ValueError):
    """A rig (role -> joint name) that does not fit a skeleton."""


def other_foot(foot: str) -> str:
    if foot not in FEET:
        raise ValueError(f"foot must be 'left' or 'right', got {foot!r}")
    return "right" if foot == "left" else "left"


def rig_indices(skeleton: Skeleton, rig: Mapping[str, str], roles: Sequence[str] = ROLES) -> dict[str, int]:
    """Joint index of every role in `roles`; a missing role or joint is a RigError naming it."""
    out = {}
    for role in roles:
        if role not in rig:
            raise RigError(f"rig has no joint for role {role!r}")
        try:
            out[role] = skeleton.index(rig[role])
        except KeyError:
            raise RigError(f"rig role {role!r} names joint {rig[role]!r}, which the skeleton lacks") from None
    return out


def footprint(
    global_positions: np.ndarray, rig_indices: Mapping[str, int], foot: str, ankle_height: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ground point below the ankle (..., 3) and heading of the horizontal ankle->toe vector (...) in radians."""
    other_foot(foot)
    gp = np.asarray(global_positions, dtype=float)
    return _ground_point(gp[..., rig_indices[f"{foot}_ankle"], :], gp[..., rig_indices[f"{foot}_toe"], :], ankle_height)


@dataclass(frozen=True)
class FlatFoot:
    """A foot standing flat: the pitch (radians, up positive) of its ankle->toe-joint vector and how far its
    heel's ground point lies behind the ankle. A foot pitched toe-up beyond `toe_pitch` (at a heel strike)
    stands on its heel, and its footprint is where the ankle comes down once it rolls flat about it."""

    toe_pitch: float
    heel_behind_m: float

    def describe(self) -> dict:
        return {"toe_pitch": self.toe_pitch, "heel_behind_m": self.heel_behind_m}


def _ground_point(ankle: np.ndarray, toe: np.ndarray, ankle_height: float,
                  flat_foot: FlatFoot | None = None) -> tuple[np.ndarray, np.ndarray]:
    d = toe - ankle
    yaw = np.arctan2(d[..., 0], d[..., 2])
    position = ankle - np.array([0.0, float(ankle_height), 0.0])
    if flat_foot is not None:
        # rolled flat about the heel: heel = ankle + R(δ)·(-b, -h) in (forward, up), the ankle then lands at
        # heel + (b, h); only a toe-up foot (δ > 0) stands on its heel
        run = np.hypot(d[..., 0], d[..., 2])
        tilt = np.maximum(np.arctan2(d[..., 1], run) - flat_foot.toe_pitch, 0.0)
        b, h = flat_foot.heel_behind_m, float(ankle_height)
        ahead = b * (1.0 - np.cos(tilt)) + h * np.sin(tilt)
        down = b * np.sin(tilt) + h * np.cos(tilt) - h
        position = position + np.stack([ahead * np.sin(yaw), -down, ahead * np.cos(yaw)], axis=-1)
    return position, yaw


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) in radians wrapped to [-π, π)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def step_parameters(
    stance_pos: np.ndarray, stance_yaw: np.ndarray, landing_pos: np.ndarray, landing_yaw: np.ndarray, swing_foot: str
) -> np.ndarray:
    """[forward_m, lateral_m, rise_m, turn_deg] (..., 4) of a landing footprint in the stance footprint's frame.

    Lateral and turn are positive outward (toward the swing foot's side), so a right step is the
    mirror image of a left step with the same parameters.
    """
    other_foot(swing_foot)
    outward = 1.0 if swing_foot == "left" else -1.0
    d = np.asarray(landing_pos, dtype=float) - np.asarray(stance_pos, dtype=float)
    yaw = np.asarray(stance_yaw, dtype=float)
    s, c = np.sin(yaw), np.cos(yaw)
    forward = d[..., 0] * s + d[..., 2] * c  # along the stance heading (sin, 0, cos)
    left = d[..., 0] * c - d[..., 2] * s  # along the stance's left (cos, 0, -sin)
    turn = np.degrees(wrap_angle(np.asarray(landing_yaw, dtype=float) - yaw))
    return np.stack([forward, outward * left, d[..., 1], outward * turn], axis=-1)


def _yaw_rotate(yaw, v):
    """Vector(s) v (..., 3) turned by yaw about +Y (CCW seen from above; +Z -> +X for yaw = 90°)."""
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.asarray(v, dtype=float)
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]], axis=-1)


def step_offset(params: Mapping[str, float], foot: str) -> tuple[np.ndarray, float]:
    """Landing footprint (position (3,), yaw radians) in the stance footprint's frame for swing `foot`:
    the inverse of engine.gait.step_parameters (lateral and turn outward-positive)."""
    out = 1.0 if foot == "left" else -1.0
    other_foot(foot)  # validates the name
    p = {name: float(params.get(name, 0.0)) for name in STEP_PARAMETERS}
    return np.array([out * p["lateral_m"], p["rise_m"], p["forward_m"]]), out * np.radians(p["turn_deg"])


def step_footprints(params: Mapping[str, float], foot: str) -> list[tuple[np.ndarray, float]]:
    """Footprints i-2, i-1, i (position (3,), yaw) of the steady-state walk around one step, in the stance
    frame: i-1 at the origin facing +Z, i at `params` for the swing `foot`, i-2 where the mirrored step
    (same parameters, other foot) from it lands on i-1 — as engine.procedural's virtual walk."""
    landing = step_offset(params, foot)
    mirrored_pos, mirrored_yaw = step_offset(params, other_foot(foot))
    behind_yaw = -mirrored_yaw
    behind = -_yaw_rotate(behind_yaw, mirrored_pos)
    return [(behind, behind_yaw), (np.zeros(3), 0.0), landing]


def _matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def chain_positions(
    skeleton: Skeleton, root_positions: np.ndarray, rotations: np.ndarray, local_positions: np.ndarray,
    joints: Sequence[int],
) -> dict[int, np.ndarray]:
    """Global positions (..., 3) of `joints` only, by forward kinematics along their chains from the root.

    Measuring a step needs four joints out of ~25, so this skips every other branch of the skeleton.
    """
    needed = sorted({c for j in joints for c in skeleton.chain(int(j))})
    mats = _matrices(rotations[..., needed, :])
    grot, gpos = {}, {}
    for k, j in enumerate(needed):
        p = int(skeleton.parents[j])
        if p < 0:
            grot[j], gpos[j] = mats[..., k, :, :], root_positions
        else:
            gpos[j] = gpos[p] + np.einsum("...ij,...j->...i", grot[p], local_positions[..., j, :])
            grot[j] = grot[p] @ mats[..., k, :, :]
    return {int(j): gpos[int(j)] for j in joints}


def measure_poses(
    skeleton: Skeleton,
    root_positions: np.ndarray,
    rotations: np.ndarray,
    rig: Mapping[str, str],
    swing_foot: str,
    ankle_height: float,
    translations: np.ndarray | None = None,
    flat_foot: FlatFoot | None = None,
) -> np.ndarray:
    """Step parameters (..., 4) from poses at the first and last keytime: root (..., 2, 3), rotations (..., 2, J, 4).

    Batched form of `measure_step`: stance footprint of the other foot at pose 0, landing footprint of
    the swing foot at pose 1. `translations` (..., 2, J, 3) replaces the skeleton offsets when given; with
    `flat_foot`, a foot on its heel is measured where it rolls flat.
    """
    idx = rig_indices(skeleton, rig, [f"{f}_{r}" for f in FEET for r in ("ankle", "toe")])
    rot = np.asarray(rotations, dtype=float)
    if translations is None:
        local = np.broadcast_to(skeleton.offsets, rot.shape[:-1] + (3,))
    else:
        local = np.asarray(translations, dtype=float)
    gpos = chain_positions(skeleton, np.asarray(root_positions, dtype=float), rot, local, list(idx.values()))
    stance = other_foot(swing_foot)
    s_pos, s_yaw = _ground_point(gpos[idx[f"{stance}_ankle"]][..., 0, :], gpos[idx[f"{stance}_toe"]][..., 0, :],
                                 ankle_height, flat_foot)
    l_pos, l_yaw = _ground_point(gpos[idx[f"{swing_foot}_ankle"]][..., 1, :], gpos[idx[f"{swing_foot}_toe"]][..., 1, :],
                                 ankle_height, flat_foot)
    return step_parameters(s_pos, s_yaw, l_pos, l_yaw, swing_foot)


def measure_step(
    motion: Motion, keytimes: np.ndarray, rig: Mapping[str, str], swing_foot: str, ankle_height: float,
    flat_foot: FlatFoot | None = None,
) -> np.ndarray:
    """[forward_m, lateral_m, rise_m, turn_deg] of a step: stance foot at K0, swing foot landing at the last keytime."""
    k = np.asarray(keytimes, dtype=float)
    root, rot, trans = motion.sample(np.array([k[0], k[-1]]))
    return measure_poses(motion.skeleton, root, rot, rig, swing_foot, ankle_height, trans, flat_foot)


class WalkingStepMeasure:
    """Error measure for refinement: the step parameters a blended walking step really realises."""

    keytime_indices = (0, -1)  # poses needed: at K0 and at the last keytime
    mirror_symmetric = True  # outward-positive parameters: a mirrored step measures the same

    def __init__(self, rig: Mapping[str, str], ankle_height: float, flat_foot: FlatFoot | None = None):
        self.rig = dict(rig)
        self.ankle_height = float(ankle_height)
        self.flat_foot = flat_foot

    def __call__(
        self, skeleton: Skeleton, foot: str, root_positions: np.ndarray, rotations: np.ndarray,
        parameter_names: Sequence[str],
    ) -> np.ndarray:
        """Measured values (..., len(parameter_names)) from poses (..., 2, 3) / (..., 2, J, 4) at the keytimes."""
        full = measure_poses(skeleton, root_positions, rotations, self.rig, foot, self.ankle_height,
                             flat_foot=self.flat_foot)
        try:
            cols = [STEP_PARAMETERS.index(n) for n in parameter_names]
        except ValueError:
            raise ValueError(f"walking measure knows only {STEP_PARAMETERS}, got {list(parameter_names)}") from None
        return full[..., cols]

    def describe(self) -> dict:
        out = {"kind": "walking", "ankle_height": self.ankle_height}
        if self.flat_foot is not None:
            out["flat_foot"] = self.flat_foot.describe()
        return out


def leg_tops(skeleton, rig) -> np.ndarray:
    """The joints (one per leg) whose parent is the root and that carry a leg (its hip role, or a joint above it)."""
    tops = []
    for foot in FEET:
        j = skeleton.index(rig[f"{foot}_hip"])
        while skeleton.parents[j] > 0:
            j = skeleton.parents[j]
        tops.append(j)
    return np.array(tops)
