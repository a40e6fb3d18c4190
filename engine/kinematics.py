"""Forward kinematics over batches of frames, and analytic two-bone inverse kinematics."""

from __future__ import annotations

import numpy as np

from . import quat


def forward_kinematics(
    parents: np.ndarray, local_positions: np.ndarray, local_rotations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (..., J, 4) and positions (..., J, 3) from local ones.

    `local_positions[..., 0, :]` is the root's world position; other rows are
    translations in the parent's frame. Parents come before children.
    """
    grot = [local_rotations[..., 0, :]]
    gpos = [local_positions[..., 0, :]]
    for j in range(1, len(parents)):
        p = parents[j]
        gpos.append(quat.mul_vec(grot[p], local_positions[..., j, :]) + gpos[p])
        grot.append(quat.mul(grot[p], local_rotations[..., j, :]))
    return np.stack(grot, axis=-2), np.stack(gpos, axis=-2)


def two_bone_angles(upper: np.ndarray, lower: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interior angles of a two-bone chain by the law of cosines.

    Returns (angle at the root joint between the limb axis and the upper bone,
    bend at the middle joint = π minus the interior angle). `reach` is clipped
    to what the chain can span, so an unreachable target stretches the limb.
    """
    upper = np.asarray(upper, dtype=float)
    lower = np.asarray(lower, dtype=float)
    reach = np.clip(reach, np.abs(upper - lower) + 1e-9, upper + lower - 1e-9)
    cos_root = (upper**2 + reach**2 - lower**2) / (2.0 * upper * reach)
    cos_mid = (upper**2 + lower**2 - reach**2) / (2.0 * upper * lower)
    return np.arccos(np.clip(cos_root, -1.0, 1.0)), np.pi - np.arccos(np.clip(cos_mid, -1.0, 1.0))


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def two_bone_ik(
    root_pos: np.ndarray,
    mid_pos: np.ndarray,
    end_pos: np.ndarray,
    target: np.ndarray,
    pole_dir: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Global rotation deltas (root_delta, mid_delta) (..., 4) that put the chain's end on `target`.

    The middle joint bends about its current hinge (the normal of the root-mid-end plane; for a
    straight chain, `cross(pole_dir, upper bone)`), so a hinge joint stays a hinge. With `pole_dir`,
    the whole chain is then twisted about the root->target axis so the middle joint points toward
    `pole_dir` (e.g. a knee forward). Apply as: new global root rotation = root_delta·G_root, new
    global mid rotation = root_delta·mid_delta·G_mid (`two_bone_ik_local` does this for you).
    An unreachable target stretches the chain straight toward it.
    """
    a = np.asarray(root_pos, dtype=float)
    b = np.asarray(mid_pos, dtype=float)
    c = np.asarray(end_pos, dtype=float)
    t = np.asarray(target, dtype=float)
    upper, lower = b - a, c - b
    lu, ll = np.linalg.norm(upper, axis=-1), np.linalg.norm(lower, axis=-1)
    reach = np.linalg.norm(t - a, axis=-1)
    _, bend_wanted = two_bone_angles(lu, ll, reach)
    bend_now = np.arccos(np.clip(np.sum(upper * lower, axis=-1) / np.maximum(lu * ll, 1e-12), -1.0, 1.0))

    hinge = np.cross(upper, lower)
    straight = np.linalg.norm(hinge, axis=-1) < 1e-6 * np.maximum(lu * ll, 1e-12)
    if pole_dir is not None:
        fallback = np.cross(np.asarray(pole_dir, dtype=float), upper)
    else:
        fallback = np.cross(upper, np.where(np.abs(_unit(upper)[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    hinge = np.where(straight[..., None], fallback, hinge)
    mid_delta = quat.from_axis_angle(_unit(hinge), bend_wanted - bend_now)

    end_bent = b + quat.mul_vec(mid_delta, lower)
    root_delta = quat.between(end_bent - a, t - a)
    if pole_dir is not None:
        axis = _unit(t - a)
        knee = quat.mul_vec(root_delta, upper)
        pole = np.asarray(pole_dir, dtype=float)
        k_perp = knee - np.sum(knee * axis, axis=-1, keepdims=True) * axis
        p_perp = pole - np.sum(pole * axis, axis=-1, keepdims=True) * axis
        twist = np.arctan2(np.sum(np.cross(k_perp, p_perp) * axis, axis=-1), np.sum(k_perp * p_perp, axis=-1))
        ok = (np.linalg.norm(k_perp, axis=-1) > 1e-9) & (np.linalg.norm(p_perp, axis=-1) > 1e-9)
        root_delta = quat.mul(quat.from_axis_angle(axis, np.where(ok, twist, 0.0)), root_delta)
    return root_delta, mid_delta


def two_bone_ik_local(
    parent_rot: np.ndarray,
    root_rot: np.ndarray,
    mid_rot: np.ndarray,
    root_pos: np.ndarray,
    mid_pos: np.ndarray,
    end_pos: np.ndarray,
    target: np.ndarray,
    pole_dir: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """New local rotations (root, mid) (..., 4) from global rotations of the root's parent, root and mid joints.

    Same solve as `two_bone_ik`; the end joint's local rotation is untouched (its global one changes).
    """
    root_delta, mid_delta = two_bone_ik(root_pos, mid_pos, end_pos, target, pole_dir)
    new_root = quat.mul(root_delta, root_rot)
    new_mid = quat.mul(root_delta, quat.mul(mid_delta, mid_rot))
    return quat.mul(quat.inv(parent_rot), new_root), quat.mul(quat.inv(new_root), new_mid)
