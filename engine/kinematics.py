"""Forward kinematics over batches of frames, and analytic two-bone inverse kinematics."""

from __future__ import annotations

import functools

import numpy as np

from . import quat
from .easing import smoothstep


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


POLE_SIDE_SIN = 0.3  # a pole closer than asin(0.3) = 17 deg to the root->target line is followed less and less ...
POLE_TURN_MAX = np.radians(120.0)  # ... and so is one the chain would turn more than this for (pole_turn)
BACKWARD_BEND_MAX = np.radians(20.0)  # a chain bent less than this away from its pole bends back through straight


def _length(v: np.ndarray) -> np.ndarray:
    return np.sqrt(quat.dot(v, v))


def two_bone_ik(
    root_pos: np.ndarray,
    mid_pos: np.ndarray,
    end_pos: np.ndarray,
    target: np.ndarray,
    pole_dir: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Global rotation deltas (root_delta, mid_delta) (..., 4) that put the chain's end on `target`.

    The middle joint bends about its current hinge (the normal of the root-mid-end plane, reversed where the
    chain bends away from `pole_dir`; for a straight chain, `cross(pole_dir, upper bone)`), so a hinge joint
    stays a hinge. With `pole_dir`, the whole chain is then twisted about the root->target axis so the middle
    joint points toward `pole_dir` (e.g. a knee forward), as far as `pole_turn` has it. Apply as: new global root
    rotation = root_delta·G_root, new global mid rotation = root_delta·mid_delta·G_mid (`two_bone_ik_local` does
    this for you).
    An unreachable target stretches the chain straight toward it.
    """
    a = np.asarray(root_pos, dtype=float)
    b = np.asarray(mid_pos, dtype=float)
    c = np.asarray(end_pos, dtype=float)
    t = np.asarray(target, dtype=float)
    upper, lower = b - a, c - b
    lu, ll = _length(upper), _length(lower)
    reach = _length(t - a)
    _, bend_wanted = two_bone_angles(lu, ll, reach)
    bend_now = np.arccos(np.clip(quat.dot(upper, lower) / np.maximum(lu * ll, 1e-12), -1.0, 1.0))

    hinge = quat.cross(upper, lower)
    straight = _length(hinge) < 1e-6 * np.maximum(lu * ll, 1e-12)
    # a straight chain bends about any axis across it: across the pole's plane where there is one
    fallback = quat.cross(upper, np.where(np.abs(quat.normalize(upper)[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    if pole_dir is not None:
        pole = np.asarray(pole_dir, dtype=float)
        across = quat.cross(pole, upper)
        fallback = np.where((_length(across) > 1e-6 * np.maximum(_length(pole) * lu, 1e-12))[..., None], across, fallback)
        # bent a little away from the pole (a knee a little past straight): bend back through straight toward it,
        # about the same hinge reversed, rather than further away and then half a turn about the target line. (Bent
        # well away, it is turned toward the pole, if at all: reversed, a pole passing its line flipped the bend.)
        backward = ~straight & (quat.dot(hinge, across) < 0.0) & (bend_now < BACKWARD_BEND_MAX)
        hinge = np.where(backward[..., None], -hinge, hinge)
        bend_now = np.where(backward, -bend_now, bend_now)
    hinge = np.where(straight[..., None], fallback, hinge)
    mid_delta = quat.from_axis_angle(quat.normalize(hinge), bend_wanted - bend_now)

    end_bent = b + quat.mul_vec(mid_delta, lower)
    root_delta = quat.between(end_bent - a, t - a)
    if pole_dir is not None:
        axis = quat.normalize(t - a)
        knee = quat.mul_vec(root_delta, upper)
        k_perp = knee - quat.dot(knee, axis)[..., None] * axis
        p_perp = pole - quat.dot(pole, axis)[..., None] * axis
        twist = np.arctan2(quat.dot(quat.cross(k_perp, p_perp), axis), quat.dot(k_perp, p_perp))
        ok = (_length(k_perp) > 1e-9) & (_length(p_perp) > 1e-9)
        off = _length(p_perp) / np.maximum(_length(pole), 1e-12)
        root_delta = quat.mul(quat.from_axis_angle(axis, pole_turn(np.where(ok, twist, 0.0), off)), root_delta)
    return root_delta, mid_delta


def pole_turn(full: np.ndarray, off: np.ndarray) -> np.ndarray:
    """How far (radians, ...) a two-bone chain turns about its root->target line toward its pole, of the `full` turn
    (in [-pi, pi]) that points its middle joint at it, the pole `off` (the sine of its angle to the line) off it.

    All of it from POLE_SIDE_SIN off the line and up to POLE_TURN_MAX, less and less nearer the line or farther
    round, and none on it or half round: there the pole names no side (passing the line it swapped sides, and the
    chain spun half round and back in a frame), and which way round is a toss-up (the turn flipped from one way to
    the other). So the chain turns continuously however its pole moves."""
    return full * smoothstep(off / POLE_SIDE_SIN) * smoothstep((np.pi - np.abs(full)) / (np.pi - POLE_TURN_MAX))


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


# Fixed vectors rotated by many frames as one matrix product: the same values as quat.mul_vec (for unit
# quaternions), faster on the (frames, 4) arrays of hot loops. q v q⁻¹ = Σ q_a q_b v_k T_abk, with the
# table T from quat itself.
_BASIS = np.eye(4)


def _rotation_table() -> np.ndarray:
    def form(q, v):  # the rotation as a homogeneous quadratic form in q: |q|² R(q/|q|) v
        n2 = float(np.dot(q, q))
        return n2 * quat.mul_vec(q / np.sqrt(n2), v)

    table = np.zeros((4, 4, 3, 3))
    for k, v in enumerate(np.eye(3)):
        for a in range(4):
            table[a, a, k] = form(_BASIS[a], v)
            for b in range(a + 1, 4):
                table[a, b, k] = table[b, a, k] = 0.5 * (form(_BASIS[a] + _BASIS[b], v) - table[a, a, k] - form(_BASIS[b], v))
    return np.round(table, 12)  # the entries are 0 and ±1


_ROTATION = _rotation_table()  # [a, b, k, i]


def _rows(x: np.ndarray, width: int) -> np.ndarray:
    # 2-D (rows, width): gathering the products is several times faster on 2-D arrays than on 3-D ones
    return x.reshape(-1, width)


_MAJOR, _MINOR = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)  # (a, b) of the 16 products q_a q_b


def _quadratic(q: np.ndarray) -> np.ndarray:
    """All products q_a q_b (rows, 16) of quaternions (rows, 4)."""
    return q[:, _MAJOR] * q[:, _MINOR]


@functools.lru_cache(maxsize=256)
def _fixed_table(vectors: bytes, count: int) -> np.ndarray:
    v = np.frombuffer(vectors, dtype=float).reshape(count, 3)
    return np.einsum("abki,pk->abpi", _ROTATION, v).reshape(16, 3 * count)


def rotate_fixed(q: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Fixed vectors (3,) or (P, 3) rotated by every quaternion of q (..., 4): (..., 3) or (..., P, 3)."""
    q = np.asarray(q, dtype=float)
    v = np.ascontiguousarray(vectors, dtype=float)
    table = _fixed_table(v.tobytes(), v.size // 3)
    return (_quadratic(_rows(q, 4)) @ table).reshape(q.shape[:-1] + v.shape)


def segment_closest(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest points (..., 3) of segments p0-p1 and q0-q1 (each (..., 3)): one on each."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = np.einsum("...k,...k->...", d1, d1), np.einsum("...k,...k->...", d2, d2)
    b, c, f = np.einsum("...k,...k->...", d1, d2), np.einsum("...k,...k->...", d1, r), np.einsum("...k,...k->...", d2, r)
    denom = a * e - b * b  # |d1|²|d2|² sin²: nothing for parallel segments
    s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / np.where(denom > 0.0, denom, 1.0), 0.0, 1.0), 0.0)
    point_q = e <= 1e-24  # q of no length: its one point
    t = np.where(point_q, 0.0, (b * s + f) / np.where(point_q, 1.0, e))
    # t outside [0, 1] (or q a point): clamp it and find s again for that point of q
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where((t != t_c) | point_q, np.clip((b * t_c - c) / np.maximum(a, 1e-24), 0.0, 1.0), s)
    return p0 + s[..., None] * d1, q0 + t_c[..., None] * d2
