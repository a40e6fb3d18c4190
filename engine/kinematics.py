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
