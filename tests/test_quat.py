"""Property tests of the quaternion algebra against its definitions and scipy's Rotation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from engine import quat

PROPERTY = settings(max_examples=60, deadline=None)  # per test, so other modules keep their own settings

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
raw4 = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 0.2)
unit = raw4.map(quat.normalize)
units = st.integers(1, 6).flatmap(lambda n: arrays(np.float64, (n, 4), elements=finite)).filter(
    lambda q: np.all(np.linalg.norm(q, axis=-1) > 0.2)
).map(quat.normalize)
vec3 = arrays(np.float64, 3, elements=st.floats(-10.0, 10.0, allow_nan=False, allow_subnormal=False))
fraction = st.floats(0.0, 1.0)
order = st.sampled_from(quat.EULER_ORDERS)


def same_rotation(a, b, tol=1e-9):
    """q and -q are the same rotation."""
    return np.all(np.abs(np.abs(np.sum(quat.normalize(a) * quat.normalize(b), axis=-1)) - 1.0) < tol)


@PROPERTY
@given(unit, unit, unit)
def test_composition_is_associative(a, b, c):
    np.testing.assert_allclose(quat.mul(quat.mul(a, b), c), quat.mul(a, quat.mul(b, c)), atol=1e-12)


@PROPERTY
@given(unit)
def test_identity_is_neutral(q):
    np.testing.assert_allclose(quat.mul(q, quat.identity()), q, atol=1e-15)
    np.testing.assert_allclose(quat.mul(quat.identity(), q), q, atol=1e-15)


@PROPERTY
@given(raw4)
def test_inverse_of_any_nonzero_quaternion(q):
    np.testing.assert_allclose(quat.mul(q, quat.inv(q)), quat.identity(), atol=1e-12)
    np.testing.assert_allclose(quat.mul(quat.inv(q), q), quat.identity(), atol=1e-12)


@PROPERTY
@given(unit, unit)
def test_product_matches_scipy_composition_b_first(a, b):
    expected = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert same_rotation(quat.mul(a, b), expected)


@PROPERTY
@given(unit, unit, vec3)
def test_rotating_vectors_matches_scipy_and_composes(a, b, v):
    np.testing.assert_allclose(quat.mul_vec(a, v), Rotation.from_quat(a).apply(v), atol=1e-12)
    np.testing.assert_allclose(quat.mul_vec(quat.mul(a, b), v), quat.mul_vec(a, quat.mul_vec(b, v)), atol=1e-11)
    assert np.linalg.norm(quat.mul_vec(a, v)) == pytest.approx(np.linalg.norm(v), abs=1e-11)
    # (v', 0) = q (v, 0) q⁻¹, straight from the definition.
    sandwich = quat.mul(quat.mul(a, np.append(v, 0.0)), quat.inv(a))
    np.testing.assert_allclose(sandwich[:3], quat.mul_vec(a, v), atol=1e-11)


def test_batched_broadcasting():
    rng = np.random.default_rng(0)
    a = quat.normalize(rng.normal(size=(3, 1, 4)))
    b = quat.normalize(rng.normal(size=(1, 5, 4)))
    assert quat.mul(a, b).shape == (3, 5, 4)
    for i in range(3):
        for j in range(5):
            np.testing.assert_allclose(quat.mul(a, b)[i, j], quat.mul(a[i, 0], b[0, j]))
    assert quat.mul_vec(a, rng.normal(size=(5, 3))).shape == (3, 5, 3)


@PROPERTY
@given(unit, unit, fraction)
def test_slerp_end_points_unit_length_and_constant_speed(a, b, t):
    np.testing.assert_allclose(quat.slerp(a, b, 0.0), a, atol=1e-12)
    assert same_rotation(quat.slerp(a, b, 1.0), b)
    q = quat.slerp(a, b, t)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    total = quat.angle_between(a, b)
    assert quat.angle_between(a, q) == pytest.approx(t * total, abs=1e-6)
    assert quat.angle_between(q, b) == pytest.approx((1 - t) * total, abs=1e-6)


@PROPERTY
@given(unit, unit, fraction)
def test_lerp_end_points_and_midpoint(a, b, t):
    np.testing.assert_allclose(quat.lerp(a, b, 0.0), a, atol=1e-12)
    assert same_rotation(quat.lerp(a, b, 1.0), b)
    assert np.linalg.norm(quat.lerp(a, b, t)) == pytest.approx(1.0, abs=1e-12)
    # By symmetry the normalised chord midpoint is the arc midpoint.
    assert same_rotation(quat.lerp(a, b, 0.5), quat.slerp(a, b, 0.5), tol=1e-9)


@PROPERTY
@given(units, st.integers(0, 2**16))
def test_slerp_is_batched_with_per_element_t(q, seed):
    rng = np.random.default_rng(seed)
    b = quat.normalize(rng.normal(size=q.shape))
    t = rng.uniform(size=q.shape[0])
    out = quat.slerp(q, b, t)
    for i in range(q.shape[0]):
        np.testing.assert_allclose(out[i], quat.slerp(q[i], b[i], t[i]), atol=1e-12)


@PROPERTY
@given(unit)
def test_log_exp_round_trip(q):
    np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-12)


@PROPERTY
@given(arrays(np.float64, 3, elements=st.floats(-1.5, 1.5, allow_nan=False)))
def test_exp_log_round_trip_within_half_turn(v):
    np.testing.assert_allclose(quat.log(quat.exp(v)), v, atol=1e-10)


@PROPERTY
@given(unit)
def test_scaled_axis_matches_scipy_rotvec(q):
    v = quat.to_scaled_axis(q)
    rotvec = Rotation.from_quat(q).as_rotvec()
    if np.linalg.norm(rotvec) < np.pi - 1e-6:  # at exactly π the axis sign is arbitrary
        np.testing.assert_allclose(v, rotvec, atol=1e-9)
    assert same_rotation(quat.from_scaled_axis(v), q)


@PROPERTY
@given(unit)
def test_axis_angle_round_trip(q):
    axis, angle = quat.to_axis_angle(q)
    assert 0.0 <= angle <= np.pi + 1e-12
    assert np.linalg.norm(axis) == pytest.approx(1.0)
    assert same_rotation(quat.from_axis_angle(axis, angle), q)
    assert angle == pytest.approx(quat.angle(q), abs=1e-9)


@PROPERTY
@given(arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi, allow_nan=False)), order)
def test_from_euler_is_intrinsic_in_channel_order(angles, o):
    assert same_rotation(quat.from_euler(angles, o), Rotation.from_euler(o, angles).as_quat())
    # Intrinsic 'ZXY' = Rz · Rx · Ry: the product of single-axis rotations in order.
    axes = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}
    product = quat.identity()
    for axis, a in zip(o, angles):
        product = quat.mul(product, quat.from_axis_angle(np.array(axes[axis], float), a))
    np.testing.assert_allclose(quat.from_euler(angles, o), product, atol=1e-12)


@PROPERTY
@given(unit, order)
def test_euler_round_trip_in_every_order(q, o):
    e = quat.to_euler(q, o)
    assert same_rotation(quat.from_euler(e, o), q, tol=1e-9)
    assert np.all(np.abs(e) <= np.pi + 1e-12)


@PROPERTY
@given(
    arrays(np.float64, 2, elements=st.floats(-np.pi, np.pi, allow_nan=False)),
    st.floats(-1e-6, 1e-6),
    st.sampled_from([1.0, -1.0]),
    order,
)
def test_euler_round_trip_near_gimbal_lock(outer, eps, side, o):
    angles = np.array([outer[0], side * np.pi / 2 + eps, outer[1]])
    q = quat.from_euler(angles, o)
    back = quat.from_euler(quat.to_euler(q, o), o)
    assert quat.angle_between(q, back) < 1e-6


@PROPERTY
@given(units, st.integers(0, 2**16))
def test_unroll_makes_sequences_continuous(q, seed):
    rng = np.random.default_rng(seed)
    path = quat.slerp(q[0], q[-1], np.linspace(0, 1, 12))  # a smooth path
    flipped = path * rng.choice([-1.0, 1.0], size=(12, 1))
    out = quat.unroll(flipped)
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) >= 0)
    np.testing.assert_allclose(np.abs(out), np.abs(flipped))
    np.testing.assert_allclose(out[0], flipped[0])
    # Along another axis of a batch.
    batch = quat.unroll(np.stack([flipped, -flipped], axis=1), axis=0)
    assert np.all(np.sum(batch[1:] * batch[:-1], axis=-1) >= 0)


@PROPERTY
@given(units, unit)
def test_align_hemisphere(q, ref):
    out = quat.align_hemisphere(q, ref)
    # (where q is at right angles to ref either sign will do: the dot product's sign is then rounding's)
    assert np.all(np.sum(out * ref, axis=-1) >= -1e-12)
    assert same_rotation(out, q)


@PROPERTY
@given(st.floats(-10.0, 10.0, allow_nan=False))
def test_yaw_round_trip(yaw):
    assert np.cos(quat.yaw_of(quat.from_yaw(yaw)) - yaw) == pytest.approx(1.0)
    # Positive yaw turns +Z toward +X (counter-clockwise seen from above, +Y up).
    v = quat.mul_vec(quat.from_yaw(np.pi / 2), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0], atol=1e-12)


@PROPERTY
@given(vec3.filter(lambda v: np.linalg.norm(v) > 1e-3), vec3.filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_between_takes_u_to_v(u, v):
    q = quat.between(u, v)
    np.testing.assert_allclose(quat.mul_vec(q, u / np.linalg.norm(u)), v / np.linalg.norm(v), atol=1e-9)
    opposite = quat.between(u, -u)
    np.testing.assert_allclose(quat.mul_vec(opposite, u), -u, atol=1e-9)


@PROPERTY
@given(vec3.filter(lambda v: np.linalg.norm(v) > 1e-3), vec3, st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.booleans())
def test_twist_angle_is_the_turn_about_the_axis_of_a_swing_twist_product(axis, across, angle, swing, negated):
    u = axis / np.linalg.norm(axis)
    side = np.cross(u, across)
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    q = quat.mul(quat.from_axis_angle(side / np.linalg.norm(side), swing), quat.from_axis_angle(u, angle))
    assert quat.twist_angle(-q if negated else q, u) == pytest.approx(angle, abs=1e-9)  # q and -q alike
    assert quat.twist_angle(quat.from_axis_angle(side / np.linalg.norm(side), swing), u) == pytest.approx(0.0, abs=1e-9)


@PROPERTY
@given(unit)
def test_matrices_rotate_vectors_as_the_quaternions_do(q):
    # (the conversions are scipy's: what is ours is the order [x, y, z, w] and the batch shapes)
    v = np.array([[0.3, -1.2, 0.5], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(v @ quat.to_matrix(q).T, quat.mul_vec(q, v), atol=1e-12)
    assert same_rotation(quat.from_matrix(quat.to_matrix(q)), q)
    batch = np.stack([q, quat.mul(q, q)] * 3).reshape(2, 3, 4)
    m = quat.to_matrix(batch)
    assert m.shape == (2, 3, 3, 3) and quat.from_matrix(m).shape == (2, 3, 4)
    np.testing.assert_allclose(m[1, 2] @ v[0], quat.mul_vec(batch[1, 2], v[0]), atol=1e-12)


def test_from_euler_rejects_unknown_orders():
    with pytest.raises(ValueError):
        quat.from_euler(np.zeros(3), "XXZ")


def test_cross_matches_numpy_and_broadcasts():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(7, 1, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(quat.cross(a, b), np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(quat.cross([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])


def test_a_broadcast_product_takes_no_more_memory_than_its_result_needs():
    # a few inputs broadcast to many products: the few-calls path (16 products a quaternion) is for small results
    import tracemalloc

    rng = np.random.default_rng(4)
    a, b = quat.normalize(rng.normal(size=(256, 1, 4))), quat.normalize(rng.normal(size=(1, 256, 4)))
    tracemalloc.start()
    out = quat.mul(a, b)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 3 * out.nbytes, (peak, out.nbytes)
    np.testing.assert_allclose(out[17, 200], quat.mul(a[17, 0], b[0, 200]), atol=1e-15)
