"""Unit quaternions [x, y, z, w] as numpy arrays, batched over any leading shape."""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def identity(shape: int | tuple[int, ...] = ()) -> np.ndarray:
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    q = np.zeros(shape + (4,))
    q[..., 3] = 1.0
    return q


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a·b (b applied first)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse; for unit quaternions this is the conjugate."""
    q = np.asarray(q, dtype=float)
    return conj(q) / np.sum(q * q, axis=-1, keepdims=True)


def normalize(q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), eps)


def mul_vec(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4): q·(v,0)·q⁻¹."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., :3]
    t = 2.0 * np.cross(u, v)
    return v + q[..., 3:] * t + np.cross(u, t)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation by `angle` radians about `axis` (normalised here)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def to_axis_angle(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis (unit, +X where undefined) and angle in [0, π]."""
    q = align_hemisphere(normalize(q), identity())
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    safe = s > 1e-12
    axis = np.where(safe[..., None], q[..., :3] / np.where(safe, s, 1.0)[..., None], [1.0, 0.0, 0.0])
    return axis, angle


def from_yaw(yaw: np.ndarray) -> np.ndarray:
    """Rotation about +Y by `yaw` radians (counter-clockwise seen from above)."""
    yaw = np.asarray(yaw, dtype=float)
    return from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], yaw.shape + (3,)), yaw)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading (radians) of the local +Z axis after rotation, projected on the ground."""
    fwd = mul_vec(q, np.array([0.0, 0.0, 1.0]))
    return np.arctan2(fwd[..., 0], fwd[..., 2])


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, π] of (possibly non-unit) quaternions."""
    q = normalize(q)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in [0, π] of the rotation taking a to b."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vector / 2 (the quaternion logarithm, imaginary part) of unit q."""
    q = normalize(q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    half = np.arctan2(s, q[..., 3])
    # half/sin(half) -> 1 as s -> 0
    scale = np.where(s > 1e-12, half / np.where(s > 1e-12, s, 1.0), 1.0)
    v = q[..., :3] * scale[..., None]
    # q = -1 is a half turn of the 4-sphere about any axis: pick +X so exp(log(q)) = q.
    return np.where(((s <= 1e-12) & (q[..., 3] < 0))[..., None], [np.pi, 0.0, 0.0], v)


def exp(v: np.ndarray) -> np.ndarray:
    """Inverse of `log`: unit quaternion from a 3-vector (half rotation vector)."""
    v = np.asarray(v, dtype=float)
    half = np.linalg.norm(v, axis=-1)
    sinc = np.where(half > 1e-12, np.sin(half) / np.where(half > 1e-12, half, 1.0), 1.0)
    return np.concatenate([v * sinc[..., None], np.cos(half)[..., None]], axis=-1)


def to_scaled_axis(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle)."""
    return 2.0 * log(align_hemisphere(q, identity()))


def from_scaled_axis(v: np.ndarray) -> np.ndarray:
    return exp(0.5 * np.asarray(v, dtype=float))


def align_hemisphere(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Flip q to -q wherever its dot product with `ref` is negative (same rotation)."""
    q = np.asarray(q, dtype=float)
    d = np.sum(q * np.asarray(ref, dtype=float), axis=-1, keepdims=True)
    return np.where(d < 0.0, -q, q)


def unroll(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Make a sequence continuous along `axis`: each element in the hemisphere of the previous."""
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    d = np.sum(q[1:] * q[:-1], axis=-1)
    # Sign of each element relative to the first = product of consecutive flips.
    signs = np.concatenate([np.ones((1,) + d.shape[1:]), np.cumprod(np.where(d < 0.0, -1.0, 1.0), axis=0)])
    return np.moveaxis(q * signs[..., None], 0, axis)


def lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation along the shorter arc."""
    a = np.asarray(a, dtype=float)
    b = align_hemisphere(b, a)
    t = np.asarray(t, dtype=float)[..., None]
    return normalize((1.0 - t) * a + t * b)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation a·(a⁻¹b)^t along the shorter arc."""
    a = np.asarray(a, dtype=float)
    b = align_hemisphere(b, a)
    t = np.asarray(t, dtype=float)[..., None]
    d = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(d)
    s = np.sin(theta)
    small = s < 1e-9
    safe_s = np.where(small, 1.0, s)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe_s)
    wb = np.where(small, t, np.sin(t * theta) / safe_s)
    return normalize(wa * a + wb * b)


def between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking direction u to direction v."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    c = np.cross(u, v)
    d = np.sum(u * v, axis=-1, keepdims=True)
    c2 = np.sum(c * c, axis=-1, keepdims=True)
    # w = 1 + cos: near-opposite directions lose it to cancellation, so there use the equal
    # |u × v|² / (1 − cos) (as (1 + cos)(1 − cos) = sin²).
    w = np.where(d >= 0.0, 1.0 + d, c2 / np.maximum(1.0 - d, 1.0))
    # Exactly opposite directions: any axis perpendicular to u.
    ortho = np.cross(u, np.where(np.abs(u[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    opposite = (d < 0.0) & (c2 < 1e-30)
    q = np.where(opposite, np.concatenate([ortho, np.zeros_like(w)], axis=-1), np.concatenate([c, w], axis=-1))
    # Not `normalize`: its floor would distort the tiny (but exact in direction) near-opposite q.
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """Quaternions from intrinsic Euler angles (radians) in `order`, e.g. 'ZXY' = Rz·Rx·Ry as in BVH."""
    angles = np.asarray(angles, dtype=float)
    order = order.upper()
    if order not in EULER_ORDERS:
        raise ValueError(f"Euler order must be one of {', '.join(EULER_ORDERS)}, got {order!r}")
    # Closed form of q_i(a)·q_j(b)·q_k(c) for the axes i, j, k of the order (much faster than
    # scipy's per-rotation loop); sigma = +1 when (i, j, k) is a cyclic permutation of XYZ.
    i, j, k = ("XYZ".index(a) for a in order)
    sigma = 1.0 if order in ("XYZ", "YZX", "ZXY") else -1.0
    # cos and sin of the half angles from one tangent of the quarter angles (tan is vectorised
    # in numpy where sin and cos are not, so this is several times faster); exact to rounding.
    t = np.tan(0.25 * angles)
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    c = (1.0 - t2) * inv
    s = (2.0 * t) * inv
    c1, c2, c3 = c[..., 0], c[..., 1], c[..., 2]
    s1, s2, s3 = s[..., 0], s[..., 1], s[..., 2]
    w, x, y, z = c1 * c2, s1 * c2, c1 * s2, sigma * s1 * s2  # q_i·q_j = w + x e_i + y e_j + z e_k
    q = np.empty(angles.shape[:-1] + (4,))
    q[..., 3] = c3 * w - s3 * z
    q[..., i] = c3 * x + sigma * s3 * y
    q[..., j] = c3 * y - sigma * s3 * x
    q[..., k] = c3 * z + s3 * w
    return q


def to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (radians) in `order` from quaternions."""
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, 4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy picks a valid solution
        e = Rotation.from_quat(flat).as_euler(order.upper())
    return e.reshape(q.shape[:-1] + (3,))


def to_matrix(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def from_matrix(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(m.shape[:-2] + (4,))
