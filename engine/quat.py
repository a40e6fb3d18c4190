"""Unit quaternions [x, y, z, w] as numpy arrays, batched over any leading shape."""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _components(x: np.ndarray) -> np.ndarray:
    """Components first (k, ...) as a view: arithmetic then runs along the batch, not over the short last axis."""
    return x.transpose(_LAST_FIRST[x.ndim])


_LAST_FIRST = [()] + [(n - 1,) + tuple(range(n - 1)) for n in range(1, 33)]  # axes of x.transpose, by ndim


def _shape(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    """np.broadcast_shapes, without its cost in the common case of equal shapes."""
    first = shapes[0]
    return first if all(s == first for s in shapes[1:]) else np.broadcast_shapes(*shapes)


def _as(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """x broadcast to `shape` (x itself when it has that shape)."""
    return x if x.shape == shape else np.broadcast_to(x, shape)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products (...) over the last axis (einsum: several times faster than a sum over it)."""
    return np.einsum("...k,...k->...", a, b)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products (..., 3) of broadcast vectors (component views: several times faster than np.cross)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ax, ay, az = _components(a)
    bx, by, bz = _components(b)
    out = np.empty(_shape(a.shape, b.shape))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def scaled(x: np.ndarray, s: np.ndarray) -> np.ndarray:
    """x (..., k) times scalars s (...) per row, C-ordered like x."""
    s = np.asarray(s, dtype=float)
    shape = _shape(x.shape[:-1], s.shape) + x.shape[-1:]
    out = np.empty(shape)
    np.multiply(_components(_as(x, shape)), s, out=_components(out))
    return out


def identity(shape: int | tuple[int, ...] = ()) -> np.ndarray:
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    q = np.zeros(shape + (4,))
    q[..., 3] = 1.0
    return q


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a·b (b applied first)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    shape = _shape(a.shape, b.shape)
    if math.prod(shape) <= 4 * SMALL_BATCH:  # the product's size, whatever the inputs broadcast from
        # few numpy calls (the products a_i b_j, then one small matrix product): call overhead rules here
        a, b = _as(a, shape).reshape(-1, 4), _as(b, shape).reshape(-1, 4)
        return ((a[:, _MAJOR] * b[:, _MINOR]) @ _PRODUCT).reshape(shape)
    return _mul_components(a, b)


def _mul_components(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = _components(a)
    bx, by, bz, bw = _components(b)
    out = np.empty(_shape(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


SMALL_BATCH = 2048  # quaternions up to which `mul` takes the few-calls path (crossover ~2,000; by 3,000 it is 8x slower)
_MAJOR, _MINOR = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)  # (i, j) of the 16 products a_i b_j
_PRODUCT = _mul_components(np.eye(4)[:, None, :], np.eye(4)[None, :, :]).reshape(16, 4)  # e_i·e_j


def conj(q: np.ndarray) -> np.ndarray:
    out = np.array(q, dtype=float)
    out[..., :3] *= -1.0
    return out


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse; for unit quaternions this is the conjugate."""
    q = np.asarray(q, dtype=float)
    out = np.empty_like(q)
    np.divide(_components(q), dot(q, q), out=_components(out))
    out[..., :3] *= -1.0
    return out


def normalize(q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    out = np.empty_like(q)
    np.divide(_components(q), np.maximum(np.sqrt(dot(q, q)), eps), out=_components(out))
    return out


def mul_vec(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4): q·(v,0)·q⁻¹ = v + w·t + u × t, t = 2u × v."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    x, y, z, w = _components(q)
    vx, vy, vz = _components(v)
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    out = np.empty(_shape(q.shape[:-1], v.shape[:-1]) + (3,))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation by `angle` radians about `axis` (normalised here)."""
    axis = np.asarray(axis, dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)
    shape = _shape(axis.shape[:-1], half.shape)
    out = np.empty(shape + (4,))
    np.multiply(_components(_as(axis, shape + (3,))), np.sin(half) / np.maximum(np.sqrt(dot(axis, axis)), 1e-12),
                out=_components(out[..., :3]))
    out[..., 3] = np.cos(half)
    return out


def to_axis_angle(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis (unit, +X where undefined) and angle in [0, π]."""
    q = align_hemisphere(normalize(q), identity())
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    safe = s > 1e-12
    axis = np.where(safe[..., None], q[..., :3] / np.where(safe, s, 1.0)[..., None], [1.0, 0.0, 0.0])
    return axis, angle


def twist_angle(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (...,) of the twist of q about the unit `axis` (...,3), in [-pi, pi]: q = swing·twist with the
    twist about `axis` and the swing about an axis across it."""
    q = np.where(q[..., 3:] < 0.0, -q, q)
    return 2.0 * np.arctan2(dot(q[..., :3], axis), q[..., 3])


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
    q = np.asarray(q, dtype=float)
    v = q[..., :3]
    return 2.0 * np.arctan2(np.sqrt(dot(v, v)), np.abs(q[..., 3]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in [0, π] of the rotation taking a to b."""
    d = np.abs(dot(normalize(a), normalize(b)))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vector / 2 (the quaternion logarithm, imaginary part) of unit q."""
    q = normalize(q)
    v = q[..., :3]
    s = np.sqrt(dot(v, v))
    half = np.arctan2(s, q[..., 3])
    # half/sin(half) -> 1 as s -> 0
    tiny = s <= 1e-12
    out = scaled(v, np.where(tiny, 1.0, half / np.where(tiny, 1.0, s)))
    # q = -1 is a half turn of the 4-sphere about any axis: pick +X so exp(log(q)) = q.
    flip = tiny & (q[..., 3] < 0)
    if np.any(flip):
        out[flip] = [np.pi, 0.0, 0.0]
    return out


def exp(v: np.ndarray) -> np.ndarray:
    """Inverse of `log`: unit quaternion from a 3-vector (half rotation vector)."""
    v = np.asarray(v, dtype=float)
    half = np.sqrt(dot(v, v))
    tiny = half <= 1e-12
    out = np.empty(v.shape[:-1] + (4,))
    np.multiply(_components(v), np.where(tiny, 1.0, np.sin(half) / np.where(tiny, 1.0, half)), out=_components(out[..., :3]))
    out[..., 3] = np.cos(half)
    return out


def to_scaled_axis(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle)."""
    return 2.0 * log(align_hemisphere(q, identity()))


def from_scaled_axis(v: np.ndarray) -> np.ndarray:
    return exp(0.5 * np.asarray(v, dtype=float))


def align_hemisphere(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Flip q to -q wherever its dot product with `ref` is negative (same rotation)."""
    q = np.asarray(q, dtype=float)
    return scaled(q, np.where(dot(q, np.asarray(ref, dtype=float)) < 0.0, -1.0, 1.0))


def unroll(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Make a sequence continuous along `axis`: each element in the hemisphere of the previous."""
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    # Element k flips when an odd number of consecutive pairs up to it point apart.
    flip = np.logical_xor.accumulate(dot(q[1:], q[:-1]) < 0.0, axis=0)
    out = q.copy()
    out[1:][flip] *= -1.0
    return np.moveaxis(out, 0, axis)


def lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation along the shorter arc."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)
    tb = np.where(dot(a, b) < 0.0, -t, t)
    return normalize(_lincomb(a, 1.0 - t, b, tb))


def _lincomb(a: np.ndarray, wa: np.ndarray, b: np.ndarray, wb: np.ndarray) -> np.ndarray:
    """wa·a + wb·b (..., k) with weights (...) per row (quaternions or vectors)."""
    shape = _shape(a.shape, b.shape, np.shape(wa) + a.shape[-1:], np.shape(wb) + b.shape[-1:])
    out = np.empty(shape)
    c = _components(out)
    np.multiply(_components(_as(a, shape)), wa, out=c)
    c += _components(_as(b, shape)) * wb
    return out


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation a·(a⁻¹b)^t along the shorter arc."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)
    d = dot(a, b)
    sign = np.where(d < 0.0, -1.0, 1.0)
    theta = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-9
    safe_s = np.where(small, 1.0, s)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe_s)
    wb = np.where(small, t, np.sin(t * theta) / safe_s) * sign
    return normalize(_lincomb(a, wa, b, wb))


def between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking direction u to direction v."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    shape = _shape(u.shape[:-1], v.shape[:-1])
    # (u × v, |u||v| + u·v), normalised: the half-way quaternion without normalising u and v first
    q = np.empty(shape + (4,))
    q[..., :3] = cross(u, v)
    d = dot(u, v)
    c2 = dot(q[..., :3], q[..., :3])
    lengths = np.sqrt(dot(u, u) * dot(v, v))
    # near-opposite directions lose |u||v| + u·v to cancellation; there use the equal
    # |u × v|² / (|u||v| − u·v) (as (|u||v| + u·v)(|u||v| − u·v) = |u × v|²)
    q[..., 3] = np.where(d >= 0.0, lengths + d, c2 / np.maximum(lengths - d, 1e-300))
    q[lengths == 0.0] = [0.0, 0.0, 0.0, 1.0]  # no direction given: no rotation
    # Exactly opposite directions: any axis perpendicular to u.
    opposite = (d < 0.0) & (c2 < 1e-30 * lengths * lengths)
    if np.any(opposite):
        uo = np.broadcast_to(u, shape + (3,))[opposite]
        q[opposite] = np.concatenate([cross(uo, np.where(np.abs(uo[..., :1]) < 0.9 * np.sqrt(dot(uo, uo))[..., None],
                                                         [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])),
                                      np.zeros(uo.shape[:-1] + (1,))], axis=-1)
    # Not `normalize`: its floor would distort the tiny (but exact in direction) near-opposite q.
    np.divide(_components(q), np.sqrt(dot(q, q)), out=_components(q))
    return q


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
