"""Analytic two-bone IK: the end reaches reachable targets, the middle joint stays a hinge toward the pole."""

from __future__ import annotations

import numpy as np

from engine import quat
from engine.kinematics import forward_kinematics, two_bone_ik, two_bone_ik_local


def _leg(n, rng, bend=0.3):
    """Random hip orientations with a knee bent about the thigh's local X: globals and joint positions."""
    parent = quat.normalize(rng.normal(size=(n, 4)) * [0.2, 0.2, 0.2, 1.0])
    hip_local = quat.normalize(rng.normal(size=(n, 4)) * [0.3, 0.3, 0.3, 1.0])
    knee_local = quat.from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], (n, 3)), np.full(n, bend))
    parents = np.array([-1, 0, 1, 2])
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, -0.05, 0.0], [0.0, -0.43, 0.0], [0.0, -0.42, 0.0]])
    local = np.broadcast_to(offsets, (n, 4, 3)).copy()
    rots = np.stack([parent, hip_local, knee_local, quat.identity(n)], axis=1)
    grot, gpos = forward_kinematics(parents, local, rots)
    return parents, local, rots, grot, gpos


def test_end_reaches_reachable_targets_and_knee_stays_a_hinge(monkeypatch):
    import engine.kinematics as kinematics

    full = []  # the turns toward the pole that point the knee at it, as the solve asks for them
    turn = kinematics.pole_turn
    monkeypatch.setattr(kinematics, "pole_turn", lambda twist, off: full.append(twist) or turn(twist, off))
    rng = np.random.default_rng(3)
    n = 200
    parents, local, rots, grot, gpos = _leg(n, rng)
    hip, knee, ankle = gpos[:, 1], gpos[:, 2], gpos[:, 3]
    direction = quat.normalize(rng.normal(size=(n, 4)))
    target = hip + quat.mul_vec(direction, [0.0, -1.0, 0.0]) * rng.uniform(0.2, 0.84, (n, 1))
    pole = np.broadcast_to([0.0, 0.0, 1.0], (n, 3))
    new_hip, new_knee = two_bone_ik_local(grot[:, 0], grot[:, 1], grot[:, 2], hip, knee, ankle, target, pole)
    rots2 = rots.copy()
    rots2[:, 1], rots2[:, 2] = new_hip, new_knee
    grot2, gpos2 = forward_kinematics(parents, local, rots2)
    assert np.abs(gpos2[:, 3] - target).max() < 1e-9
    axis = quat.to_scaled_axis(new_knee)
    assert np.abs(axis[:, 1:]).max() < 1e-9  # still a pure rotation about the knee's own X axis
    # The knee lies on the pole's side of the hip-target line, where the pole names one (17 deg or more off the
    # line) and the knee is turned no more than 120 deg about the line for it (pole_turn: farther, less and less).
    u = (target - hip) / np.linalg.norm(target - hip, axis=-1, keepdims=True)
    k = gpos2[:, 2] - hip
    k_perp = k - np.sum(k * u, axis=-1, keepdims=True) * u
    p_perp = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    ok = (np.linalg.norm(p_perp, axis=-1) > 0.3) & (np.abs(full[0]) <= np.radians(120.0))
    cos = np.sum(k_perp * p_perp, axis=-1) / (np.linalg.norm(k_perp, axis=-1) * np.linalg.norm(p_perp, axis=-1))
    assert ok.sum() > 0.8 * n and np.all(cos[ok] > 0.999)


def test_pole_turn_is_all_of_it_where_the_pole_names_a_side_near_and_none_on_the_line_or_half_round():
    from engine.kinematics import pole_turn

    full = np.radians(np.linspace(-180.0, 180.0, 721))
    np.testing.assert_array_equal(pole_turn(full[np.abs(full) <= np.radians(120.0)], 0.3), full[np.abs(full) <= np.radians(120.0)])
    assert np.all(pole_turn(full, 0.0) == 0.0) and pole_turn(np.pi, 1.0) == 0.0 and pole_turn(-np.pi, 1.0) == 0.0
    turned = pole_turn(full, 0.2)
    assert np.all(np.abs(turned) <= np.abs(full)) and np.all(turned * full >= 0.0)  # less of it, the same way round
    assert np.abs(np.diff(pole_turn(full, 1.0))).max() < np.radians(2.0)  # no jump, half round included


def test_the_chain_turns_continuously_as_its_pole_passes_the_target_line_or_the_far_side_of_its_bend():
    # A knee bent forward (+Z), the ankle target below the hip; the pole swept round the hip-target line 0.15 (9 deg)
    # and 0.9 off it, across the far side of the bend, and straight across the line. Followed all the way, the pole
    # turned the chain half round in one step where it crossed the line; followed less near the line only, the turn
    # toward it flipped from +180 to -180 degrees (scaled down) where it passed the far side.
    hip, knee, ankle = np.zeros(3), np.array([0.0, -0.42, 0.1]), np.array([0.0, -0.8, 0.0])
    target = np.array([0.05, -0.75, 0.05])
    line = target / np.linalg.norm(target)
    across = np.cross(line, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    angles = np.radians(np.arange(-180.0, 180.01, 0.5))
    side = quat.mul_vec(quat.from_axis_angle(np.broadcast_to(line, (angles.size, 3)), angles), across)
    through = np.linspace(-0.5, 0.5, 1001)[:, None]  # straight across the line, from one side to the other
    for pole in (np.sqrt(1.0 - 0.15**2) * line + 0.15 * side, np.sqrt(1.0 - 0.9**2) * line + 0.9 * side,
                 line + through * across):
        root_delta, mid_delta = two_bone_ik(hip, knee, ankle, np.broadcast_to(target, pole.shape), pole)
        knees = quat.mul_vec(root_delta, knee)
        steps = np.degrees(np.arccos(np.clip(np.sum(knees[1:] * knees[:-1], axis=-1) / np.sum(knees[1:] * knees[1:], axis=-1), -1, 1)))
        assert steps.max() < 2.0, steps.max()
        ends = knees + quat.mul_vec(quat.mul(root_delta, mid_delta), ankle - knee)
        assert np.abs(ends - target).max() < 1e-9


def test_unreachable_target_stretches_toward_it_and_straight_chain_bends_toward_pole():
    hip = np.zeros(3)
    knee = np.array([0.0, -0.43, 0.0])
    ankle = np.array([0.0, -0.85, 0.0])
    far = np.array([0.0, -2.0, 0.5])
    root_delta, mid_delta = two_bone_ik(hip, knee, ankle, far, np.array([0.0, 0.0, 1.0]))
    end = quat.mul_vec(root_delta, knee) + quat.mul_vec(quat.mul(root_delta, mid_delta), ankle - knee)
    assert np.allclose(end / np.linalg.norm(end), far / np.linalg.norm(far), atol=1e-6)
    near = np.array([0.0, -0.6, 0.0])
    root_delta, mid_delta = two_bone_ik(hip, knee, ankle, near, np.array([0.0, 0.0, 1.0]))
    new_knee = quat.mul_vec(root_delta, knee)
    end = new_knee + quat.mul_vec(quat.mul(root_delta, mid_delta), ankle - knee)
    assert np.allclose(end, near, atol=1e-9)
    assert new_knee[2] > 0.1  # bent forward, toward the pole


def test_a_slightly_hyperextended_knee_bends_forward_without_twisting_the_thigh():
    # Capture noise can leave a standing knee a degree or two past straight: its own hinge then points the
    # wrong way. The knee bends toward the pole about the pole's hinge instead of bending further back and
    # twisting the whole leg half a turn about the hip-target line (a 180-degree flip between frames).
    rng = np.random.default_rng(7)
    for bend in (-0.03, -0.005, 0.0, 0.005, 0.03):
        parents, local, rots, grot, gpos = _leg(1, rng, bend=bend)
        hip, knee, ankle = gpos[:, 1], gpos[:, 2], gpos[:, 3]
        pole = quat.mul_vec(grot[:, 1], [0.0, 0.0, 1.0])  # the thigh's forward
        target = hip + 0.97 * (ankle - hip)
        root_delta, _ = two_bone_ik(hip, knee, ankle, target, pole)
        assert np.degrees(quat.angle_between(root_delta, quat.identity(1))).max() < 20.0, bend
        new_hip, new_knee = two_bone_ik_local(grot[:, 0], grot[:, 1], grot[:, 2], hip, knee, ankle, target, pole)
        rots2 = rots.copy()
        rots2[:, 1], rots2[:, 2] = new_hip, new_knee
        grot2, gpos2 = forward_kinematics(parents, local, rots2)
        assert np.abs(gpos2[:, 3] - target).max() < 1e-6  # near straight, arccos keeps ~1e-8 rad
        axis = quat.to_scaled_axis(new_knee)
        assert np.abs(axis[:, 1:]).max() < 1e-9 and axis[0, 0] > 0.0  # bent forward about the knee's own X


def test_a_straight_chain_along_its_pole_still_reaches_with_unit_rotations():
    # A straight thigh pointing along the pole (a leg raised straight forward) gives no hinge across the
    # pole's plane: the chain bends about another axis across it, and the rotations stay rotations.
    hip, knee, ankle = np.array([0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.45]), np.array([0.0, 1.0, 0.9])
    for pole in ([0.0, 0.0, 1.0], [0.0, 0.0, -2.0]):
        target = np.array([0.0, 0.9, 0.5])
        root_delta, mid_delta = two_bone_ik(hip, knee, ankle, target, np.array(pole))
        np.testing.assert_allclose([np.linalg.norm(root_delta), np.linalg.norm(mid_delta)], 1.0, atol=1e-12)
        end = hip + quat.mul_vec(root_delta, knee - hip) + quat.mul_vec(quat.mul(root_delta, mid_delta), ankle - knee)
        np.testing.assert_allclose(end, target, atol=1e-9)


def test_closest_points_of_two_segments_are_on_them_and_no_farther_than_any_other_pair():
    from engine.kinematics import segment_closest

    rng = np.random.default_rng(11)
    p0, p1, q0, q1 = (rng.normal(size=(300, 3)) for _ in range(4))
    p1[:20] = p0[:20]  # segments of no length
    q1[10:30] = q0[10:30] + 1e-14 * rng.normal(size=(20, 3))
    across = np.cross(p1[40:60] - p0[40:60], rng.normal(size=(20, 3)))
    across /= np.linalg.norm(across, axis=-1, keepdims=True)
    q0[40:60], q1[40:60] = p0[40:60] + across, p1[40:60] + across  # parallel, 1 apart
    a, b = segment_closest(p0, p1, q0, q1)
    s = np.linspace(0.0, 1.0, 201)[:, None]
    for i in range(300):
        pa, qb = p0[i] + s * (p1[i] - p0[i]), q0[i] + s * (q1[i] - q0[i])
        sampled = np.linalg.norm(pa[:, None] - qb[None], axis=-1).min()
        assert np.linalg.norm(a[i] - b[i]) <= sampled + 1e-12
        # each point lies on its segment
        for x, u, v in ((a[i], p0[i], p1[i]), (b[i], q0[i], q1[i])):
            assert np.linalg.norm(x - u) + np.linalg.norm(v - x) <= np.linalg.norm(v - u) + 1e-9
    np.testing.assert_allclose(np.linalg.norm(a[40:60] - b[40:60], axis=-1), 1.0, atol=1e-9)
