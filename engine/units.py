"""Length units of a skeleton: a guess from the rest-pose leg length, with the reasoning spelled out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton import Skeleton

# Hip joint to the ground (thigh + shin + ankle height) of an adult, metres.
TYPICAL_LEG_M = 0.87

# Units seen in mocap files, metres per unit. CMU's files use inches / 0.45.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "foot": 0.3048,
    "CMU unit": 0.0254 / 0.45,
}


@dataclass(frozen=True)
class UnitGuess:
    scale_to_m: float  # multiply file lengths by this to get metres (read_bvh(..., scale=...))
    unit_name: str
    leg_length: float  # in the file's units: thigh + shin + ankle height in the rest pose
    message: str
    leg_joints: tuple[str, ...] = ()  # hip, knee, ankle joints the length was measured on


def rest_positions(skeleton: Skeleton) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Global rest positions of the joints (offsets summed, no rotation) and of the end sites."""
    pos = np.zeros((skeleton.joint_count, 3))
    for j in range(1, skeleton.joint_count):
        pos[j] = pos[skeleton.parents[j]] + skeleton.offsets[j]
    pos += skeleton.offsets[0]
    return pos, {j: pos[j] + o for j, o in skeleton.end_sites.items()}


def leg_measure(skeleton: Skeleton) -> tuple[float, tuple[str, ...]]:
    """Thigh + shin + ankle height of the leg reaching lowest in the rest pose (+Y up).

    Thigh and shin are taken as the two consecutive bones with the largest combined
    length on the chain from the root to the lowest point: in a human leg chain they
    dwarf the pelvis, foot and toe bones. Returns (length, (hip, knee, ankle) names).
    """
    pos, ends = rest_positions(skeleton)
    points = [(pos[j, 1], j, False) for j in range(skeleton.joint_count)]
    points += [(p[1], j, True) for j, p in ends.items()]
    lowest_y, leaf, is_end = min(points, key=lambda p: p[0])
    chain = skeleton.chain(leaf)
    chain_points = [pos[j] for j in chain] + ([ends[leaf]] if is_end else [])
    joints = chain + ([None] if is_end else [])
    # Collapse zero-length bones (helper joints sitting on their parent).
    kept = [0]
    for k in range(1, len(chain_points)):
        if np.linalg.norm(chain_points[k] - chain_points[kept[-1]]) > 1e-9:
            kept.append(k)
    bones = [np.linalg.norm(chain_points[b] - chain_points[a]) for a, b in zip(kept[:-1], kept[1:])]
    if len(bones) < 2:
        return float(pos[0, 1] - lowest_y), ()
    best = int(np.argmax(np.add(bones[:-1], bones[1:])))
    hip, knee, ankle = (joints[kept[best + i]] for i in range(3))
    if ankle is None:  # the lowest point itself ends the shin: no foot below the ankle
        return float(bones[best] + bones[best + 1]), (skeleton.names[hip], skeleton.names[knee])
    ankle_height = pos[ankle, 1] - lowest_y
    names = tuple(skeleton.names[j] for j in (hip, knee, ankle))
    return float(bones[best] + bones[best + 1] + ankle_height), names


def guess_unit(skeleton: Skeleton) -> UnitGuess:
    """The unit (from UNITS) that makes the leg closest to an adult's, and a message saying so."""
    leg, joints = leg_measure(skeleton)
    if not leg > 0:
        return UnitGuess(1.0, "m", leg, "no leg found in the rest pose: assumed metres", joints)
    name, scale = min(UNITS.items(), key=lambda u: abs(np.log(leg * u[1] / TYPICAL_LEG_M)))
    where = f"{'-'.join(joints)} chain plus ankle height" if len(joints) == 3 else "hips above the lowest point"
    message = (
        f"assumed the file is in {name} ({scale:.6g} m per unit): the leg ({where}) is {leg:.4g} units, "
        f"{leg * scale:.2f} m at that scale, nearest a typical adult leg of {TYPICAL_LEG_M} m; "
        f"pass another scale if that is wrong"
    )
    return UnitGuess(scale, name, leg, message, joints)
