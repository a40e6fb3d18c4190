"""Analytic toy motion families for the interpolation tests (a planar 2-joint reach, swinging chains)."""

from __future__ import annotations

import numpy as np

from engine import quat
from engine.library import Example, ParameterSpec
from engine.motion import Motion
from engine.skeleton import Skeleton

UPPER, LOWER = 0.30, 0.25
Y = np.array([0.0, 1.0, 0.0])


def arm_skeleton() -> Skeleton:
    """Shoulder (root) -> Elbow -> Hand along +Z, rotating about +Y (a reach in the ground plane)."""
    return Skeleton(("Shoulder", "Elbow", "Hand"), [-1, 0, 1], [[0, 0, 0], [0, 0, UPPER], [0, 0, LOWER]])


def reach_angles(target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder and elbow yaw (radians) putting the hand on `target` (..., 2) = (x, z)."""
    x, z = target[..., 0], target[..., 1]
    reach = np.hypot(x, z)
    cos_elbow = (reach**2 - UPPER**2 - LOWER**2) / (2 * UPPER * LOWER)
    elbow = np.arccos(np.clip(cos_elbow, -1, 1))
    shoulder = np.arctan2(x, z) - np.arctan2(LOWER * np.sin(elbow), UPPER + LOWER * np.cos(elbow))
    return shoulder, elbow


def reach_example(target, duration: float, fps: float = 60.0, name: str = "reach") -> Example:
    """Rest -> reach the target (keytime 1) -> hold (keytime 2); the duration shifts the keytimes."""
    target = np.asarray(target, dtype=float)
    t = np.arange(int(round(duration * fps)) + 1) / fps
    k = np.array([0.0, 0.6 * t[-1], t[-1]])
    s = np.clip(t / k[1], 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    sh, el = reach_angles(target)
    rot = quat.identity((t.size, 3))
    rot[:, 0] = quat.from_axis_angle(Y, s * sh)
    rot[:, 1] = quat.from_axis_angle(Y, s * el)
    motion = Motion(arm_skeleton(), fps, np.zeros((t.size, 3)), rot)
    return Example(name=name, foot="left", params=target, keytimes=k, motion=motion)


def reach_examples(n_side: int = 4) -> list[Example]:
    """A grid of targets in a ring sector in front of the shoulder, with durations varying by target."""
    out = []
    for i, x in enumerate(np.linspace(-0.35, 0.35, n_side)):
        for j, z in enumerate(np.linspace(0.12, 0.45, n_side)):
            out.append(reach_example([x, z], 0.5 + 0.1 * i + 0.05 * j, name=f"reach_{i}{j}"))
    return out


REACH_PARAMETERS = [
    ParameterSpec("target_x", "m", -0.35, 0.35, 0.0),
    ParameterSpec("target_z", "m", 0.12, 0.45, 0.3),
]


class HandPositionMeasure:
    """Where the blended reach really puts the hand at its last keytime: (x, z)."""

    keytime_indices = (-1,)

    def __call__(self, skeleton, foot, root_positions, rotations, parameter_names):
        from engine.kinematics import forward_kinematics

        local = np.broadcast_to(skeleton.offsets, rotations.shape[:-1] + (3,)).copy()
        local[..., 0, :] = root_positions
        _, gpos = forward_kinematics(skeleton.parents, local, rotations)
        hand = gpos[..., 0, 2, :]
        return np.stack([hand[..., 0], hand[..., 2]], axis=-1)

    def describe(self):
        return {"kind": "hand_position"}


def chain_skeleton(joints: int = 6) -> Skeleton:
    names = tuple(f"J{i}" for i in range(joints))
    offsets = [[0, 0, 0]] + [[0, 0.2, 0.05]] * (joints - 1)
    return Skeleton(names, [-1] + list(range(joints - 1)), offsets)


def swing_example(params, duration: float, keytimes_frac, fps: float = 60.0, name: str = "swing", joints: int = 6):
    """A chain swinging with walking-like joint speeds; amplitudes and root travel depend on the parameters."""
    params = np.asarray(params, dtype=float)
    t = np.arange(int(round(duration * fps)) + 1) / fps
    duration = t[-1]  # the last keytime is the clip's last frame
    k = duration * np.asarray(keytimes_frac, dtype=float)
    frames = t.size
    g = np.interp(t, k, np.arange(k.size))  # the motion's structure follows its own keytimes
    phase = np.pi * g / (k.size - 1)  # half a swing cycle per step: joint speeds up to ~7 rad/s
    rot = np.empty((frames, joints, 4))
    for j in range(joints):
        axis = np.array([np.cos(j), 0.4, np.sin(j)])
        amp = 0.3 + 0.2 * params[0] + 0.1 * j / joints
        rot[:, j] = quat.from_axis_angle(axis, amp * np.sin(phase + j) + 0.2 * params[-1])
    root = np.stack([0.1 * np.sin(phase), 0.9 + 0.02 * np.cos(2 * phase), params[0] * t / duration], axis=-1)
    return Example(name=name, foot="left", params=params, keytimes=k, motion=Motion(chain_skeleton(joints), fps, root, rot))
