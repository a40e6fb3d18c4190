"""The built-in adult humanoid (1.75 m, T-pose rest with identity rotations), its rig roles and foot geometry."""

from __future__ import annotations

import numpy as np

from .skeleton import Skeleton

ANKLE_HEIGHT = 0.08  # m, ankle joint above the ground when the foot stands flat
THIGH_LENGTH = 0.43
SHIN_LENGTH = 0.42
HIP_WIDTH = 0.09  # hip joint's sideways offset from the pelvis centre
HIP_DROP = 0.05  # hip joint below the Hips (root) joint
STANDING_ROOT_HEIGHT = ANKLE_HEIGHT + SHIN_LENGTH + THIGH_LENGTH + HIP_DROP

# Foot-local points (relative to the ankle, rest orientation) that can touch the ground.
HEEL_POINT = np.array([0.0, -ANKLE_HEIGHT, -0.05])
BALL_POINT = np.array([0.0, -ANKLE_HEIGHT, 0.13])  # sole below the toe joint: the heel-off pivot
TOE_JOINT = np.array([0.0, -0.065, 0.13])  # LeftToeBase offset from the ankle
TOE_TIP = np.array([0.0, -0.015, 0.07])  # toe end site offset from the toe joint

HUMANOID_RIG = {
    "hips": "Hips",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "left_toe": "LeftToeBase",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
    "right_toe": "RightToeBase",
}

# (name, parent, offset) for the left side and the centre; the right side mirrors x.
_CENTRE = [
    ("Hips", None, (0.0, STANDING_ROOT_HEIGHT, 0.0)),
    ("Spine", "Hips", (0.0, 0.10, 0.0)),
    ("Spine1", "Spine", (0.0, 0.12, 0.0)),
    ("Spine2", "Spine1", (0.0, 0.12, 0.0)),
    ("Neck", "Spine2", (0.0, 0.15, 0.0)),
    ("Head", "Neck", (0.0, 0.09, 0.0)),
]
_LEFT_ARM = [
    ("LeftShoulder", "Spine2", (0.03, 0.12, 0.0)),
    ("LeftArm", "LeftShoulder", (0.15, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (0.26, 0.0, 0.0)),
]
_LEFT_LEG = [
    ("LeftUpLeg", "Hips", (HIP_WIDTH, -HIP_DROP, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -THIGH_LENGTH, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -SHIN_LENGTH, 0.0)),
    ("LeftToeBase", "LeftFoot", tuple(TOE_JOINT)),
]
_END_SITES = {"Head": (0.0, 0.19, 0.0), "LeftHand": (0.18, 0.0, 0.0), "LeftToeBase": tuple(TOE_TIP)}


def _mirror_name(name: str) -> str:
    if name.startswith("Left"):
        return "Right" + name[4:]
    if name.startswith("Right"):
        return "Left" + name[5:]
    return name


def humanoid_skeleton() -> Skeleton:
    """22 joints (and 5 end sites), 1.75 m tall (head end site), rest = T-pose facing +Z with every local rotation identity."""
    rows = list(_CENTRE)
    for side in (_LEFT_ARM, _LEFT_LEG):
        rows += side
        rows += [(_mirror_name(n), _mirror_name(p), (-o[0], o[1], o[2])) for n, p, o in side]
    # Parents must precede children: centre, left arm, right arm, left leg, right leg.
    names = [r[0] for r in rows]
    parents = [-1 if p is None else names.index(p) for _, p, _ in rows]
    offsets = [r[2] for r in rows]
    ends = {}
    for n, o in _END_SITES.items():
        ends[names.index(n)] = o
        if n.startswith("Left"):
            ends[names.index(_mirror_name(n))] = (-o[0], o[1], o[2])
    return Skeleton(names, parents, offsets, end_sites=ends)
