"""Leg IK post-process on synthetic legs: reaches targets, keeps weight-0 poses, stretches when out of reach."""

import numpy as np
import pytest

from engine import quat
from engine.footlock import (FootTarget, foot_points, lock_legs, make_legs, rise_limited_segments, smooth_lift_segments,
                             spread_ascent_segments, spread_descent_segments)
from engine.kinematics import forward_kinematics
from engine.skeleton import Skeleton

RIG = {
    "hips": "Hips", "left_hip": "LUp", "left_knee": "LLeg", "left_ankle": "LFoot", "left_toe": "LToe",
    "right_hip": "RUp", "right_knee": "RLeg", "right_ankle": "RFoot", "right_toe": "RToe",
}


def legs_skeleton() -> Skeleton:
    names = ["Hips", "LUp", "LLeg", "LFoot", "LToe", "RUp", "RLeg", "RFoot", "RToe"]
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7]
    offsets = [
        [0, 0.98, 0], [0.09, -0.05, 0], [0, -0.43, 0], [0, -0.42, 0], [0, -0.065, 0.13],
        [-0.09, -0.05, 0], [0, -0.43, 0], [0, -0.42, 0], [0, -0.065, 0.13],
    ]
    return Skeleton(names, parents, offsets, end_sites={4: [0, -0.015, 0.07], 8: [0, -0.015, 0.07]})


def walking_like_poses(n: int, seed: int = 0):
    """Hips moving forward with a swinging, bending pair of legs (knees bend about +X: forward)."""
    rng = np.random.default_rng(seed)
    sk = legs_skeleton()
    t = np.linspace(0, 1, n)
    rot = quat.identity((n, sk.joint_count))
    root = np.stack([0.02 * np.sin(6 * t), 0.86 + 0.02 * np.cos(12 * t), 1.2 * t], axis=-1)
    rot[:, 0] = quat.from_yaw(0.2 * np.sin(3 * t))
    X = np.array([1.0, 0, 0])
    for hip, knee, ph in ((1, 2, 0.0), (5, 6, np.pi)):
        rot[:, hip] = quat.from_axis_angle(X, -0.4 * np.sin(6 * t + ph) + 0.05 * rng.normal())
        rot[:, knee] = quat.from_axis_angle(X, 0.3 + 0.3 * np.sin(6 * t + ph) ** 2)
        rot[:, knee + 1] = quat.from_axis_angle(X, 0.1 * np.sin(6 * t + ph))
    return sk, root, rot


def legs_for(sk, root, rot):
    return make_legs(sk, RIG, 0.08, {"left": quat.identity(), "right": quat.identity()}, rot, root)


def test_knee_pole_is_found_forward_and_heel_below_the_ankle():
    sk, root, rot = walking_like_poses(50)
    legs = legs_for(sk, root, rot)
    for leg in legs.values():
        assert leg.pole_local[2] > 0.95  # knees point +Z
        np.testing.assert_allclose(leg.heel_local, [0, -0.08, 0])


def test_locked_ankles_reach_their_targets_with_the_requested_foot_rotation():
    sk, root, rot = walking_like_poses(80)
    legs = legs_for(sk, root, rot)
    rng = np.random.default_rng(3)
    _, gpos = forward_kinematics(sk.parents, _local(sk, root, rot), rot)
    targets = {}
    for foot, leg in legs.items():
        ankle = gpos[:, leg.ankle] + rng.uniform([-0.05, 0.0, -0.05], [0.05, 0.1, 0.05], (80, 3))
        rotation = quat.from_yaw(rng.uniform(-0.5, 0.5, 80))
        targets[foot] = FootTarget(ankle, rotation, np.ones(80))
    new_rot, missing = lock_legs(sk, legs, root, rot, targets)
    grot2, gpos2 = forward_kinematics(sk.parents, _local(sk, root, new_rot), new_rot)
    for foot, leg in legs.items():
        gap = np.linalg.norm(gpos2[:, leg.ankle] - targets[foot].ankle, axis=-1)
        np.testing.assert_allclose(gap, missing[foot], atol=1e-9)  # the report is the real gap
        assert np.mean(missing[foot] < 1e-9) > 0.9  # nearly all of these targets are within reach
        assert np.max(quat.angle_between(grot2[:, leg.ankle], targets[foot].rotation)) < 1e-6
        # the knee keeps bending forward (no hyperextension, no flipped knee)
        thigh = gpos2[:, leg.knee] - gpos2[:, leg.hip]
        shin = gpos2[:, leg.ankle] - gpos2[:, leg.knee]
        fwd = quat.mul_vec(grot2[:, leg.hip], [1.0, 0, 0])
        assert np.all(np.sum(np.cross(thigh, shin) * fwd, axis=-1) > 0)
    # everything above the legs is untouched
    np.testing.assert_array_equal(new_rot[:, 0], rot[:, 0])


def _local(sk, root, rot):
    loc = np.broadcast_to(sk.offsets, rot.shape[:2] + (3,)).copy()
    loc[:, 0] = root
    return loc


def test_zero_weight_changes_nothing_and_weights_blend_continuously():
    sk, root, rot = walking_like_poses(60)
    legs = legs_for(sk, root, rot)
    ankle, foot_rot, _ = foot_points(sk, legs["left"], root, rot)
    far = ankle + np.array([0.05, 0.03, -0.04])
    new_rot, _ = lock_legs(sk, legs, root, rot, {"left": FootTarget(far, foot_rot, np.zeros(60))})
    np.testing.assert_allclose(new_rot, rot, atol=1e-9)
    w = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, 60))
    new_rot, _ = lock_legs(sk, legs, root, rot, {"left": FootTarget(far, foot_rot, w)})
    a2, _, _ = foot_points(sk, legs["left"], root, new_rot)
    np.testing.assert_allclose(a2, ankle + w[:, None] * (far - ankle), atol=1e-9)
    speed = np.degrees(quat.angle_between(new_rot[1:], new_rot[:-1])).max()
    base = np.degrees(quat.angle_between(rot[1:], rot[:-1])).max()
    assert speed < base + 1.0  # no pop from blending the weight in


def test_unreachable_target_stretches_the_leg_and_reports_the_gap():
    sk, root, rot = walking_like_poses(10)
    legs = legs_for(sk, root, rot)
    ankle, foot_rot, _ = foot_points(sk, legs["right"], root, rot)
    goal = ankle - np.array([0.0, 0.5, 0.0])  # half a metre below: beyond a 0.85 m leg
    new_rot, missing = lock_legs(sk, legs, root, rot, {"right": FootTarget(goal, foot_rot, np.ones(10))})
    _, gpos = forward_kinematics(sk.parents, _local(sk, root, new_rot), new_rot)
    leg = legs["right"]
    hip = gpos[:, leg.hip]
    reach = np.linalg.norm(gpos[:, leg.ankle] - hip, axis=-1)
    np.testing.assert_allclose(reach, 0.85, atol=1e-6)  # straight
    direction = (goal - hip) / np.linalg.norm(goal - hip, axis=-1, keepdims=True)
    np.testing.assert_allclose((gpos[:, leg.ankle] - hip) / reach[:, None], direction, atol=1e-6)
    np.testing.assert_allclose(missing["right"], np.linalg.norm(goal - hip, axis=-1) - 0.85, atol=1e-6)


def test_foot_points_of_a_flat_foot_touch_the_ground_plane():
    sk, root, rot = walking_like_poses(5)
    rot[:] = quat.identity()
    root[:] = [0.0, 0.98, 0.0]
    legs = legs_for(sk, root, rot)
    ankle, _, pts = foot_points(sk, legs["left"], root, rot)
    np.testing.assert_allclose(ankle[:, 1], 0.08, atol=1e-12)  # hips 0.98 - 0.05 - 0.85
    np.testing.assert_allclose(pts[:, :, 1], [[0.0, 0.015, 0.0]] * 5, atol=1e-12)
    np.testing.assert_allclose(pts[0, 2], [0.09, 0.0, 0.20], atol=1e-12)


@pytest.mark.parametrize("h", [0, 1, 4, 9])
def test_smooth_lift_never_drops_below_the_requirement(h):
    rng = np.random.default_rng(h)
    req = np.where(rng.random(120) < 0.1, rng.uniform(0, 0.05, 120), 0.0)
    req[0] = 0.03  # edges too
    req[-1] = 0.02
    lift = smooth_lift_segments(req - 0.01, np.array([0, req.size]), h)
    assert np.all(lift >= np.maximum(req - 0.01, 0) - 1e-12)
    if h >= 4:
        assert np.max(np.abs(np.diff(lift, 2))) < np.max(np.abs(np.diff(np.maximum(req - 0.01, 0), 2)))


def test_segments_smooth_their_lifts_each_on_its_own_and_over_a_rising_base_come_down_with_the_need():
    rng = np.random.default_rng(3)
    req = np.where(rng.random(70) < 0.3, rng.uniform(0, 0.05, 70), 0.0)
    bounds = np.array([0, 12, 12, 45, 70])  # an empty segment too
    together = smooth_lift_segments(req, bounds, 3)
    alone = np.concatenate([smooth_lift_segments(req[a:b], np.array([0, b - a]), 3) for a, b in zip(bounds[:-1], bounds[1:])])
    np.testing.assert_allclose(together, alone, atol=1e-15)
    # a foot raised 1 cm a frame toward a ledge 0.3 m up: its need falls as fast as it rises
    base = 0.01 * np.arange(30.0)
    need = np.maximum(0.3 - base, 0.0)
    as_lift = smooth_lift_segments(need, np.array([0, 30]), 4)
    as_height = smooth_lift_segments(need, np.array([0, 30]), 4, base)
    assert np.all(as_height >= need - 1e-12) and np.all(as_lift >= need - 1e-12)
    assert np.abs(as_height - need)[:25].max() < 1e-9  # (a straight line: nothing to smooth)
    assert np.abs(as_lift - need)[8:25].min() > 0.039  # a window (4 frames, 4 cm) behind


def test_a_rise_limited_lift_starts_early_enough_and_stays_within_its_segment():
    rng = np.random.default_rng(5)
    required = np.where(rng.random(60) < 0.2, rng.random(60) * 0.3, 0.0)
    bounds = np.array([0, 17, 18, 40, 60])
    rise = 0.02
    lift = rise_limited_segments(required, bounds, rise)
    assert np.all(lift >= required - 1e-12)
    for a, b in zip(bounds[:-1], bounds[1:]):
        part, need = lift[a:b], required[a:b]
        # each frame: what some later frame of its own segment needs, less the rise to it, but no more than the
        # rise from nothing at the segment's first frame, unless the frame itself needs more
        later = np.array([max(need[i:] - rise * np.arange(b - a - i)) for i in range(b - a)])
        np.testing.assert_allclose(part, np.maximum(np.minimum(later, rise * np.arange(b - a)), need), atol=1e-12)
        assert np.all(np.diff(part)[part[1:] > need[1:]] <= rise + 1e-12)  # where it leads, it rises at the rate
    assert lift[17] == required[17]  # a segment of one frame takes nothing from the next


def test_a_lift_due_too_soon_rises_smoothly_from_its_segments_first_frame():
    bounds = np.array([0, 20, 40])
    lift = np.zeros(40)
    lift[4:7] = 0.3  # due 4 frames in: beyond a rise of 0.02 a frame
    lift[32] = 0.1  # due 12 frames into the second segment: within reach at that rise
    ramp = spread_ascent_segments(lift, bounds, 0.02)
    assert ramp[0] == 0.0 and np.all(np.diff(ramp[:5]) > 0.0) and np.diff(ramp[:3], 2)[0] > 0.0  # eases in from nothing
    np.testing.assert_allclose(ramp[4:7], 0.3)  # there when due, and held while due
    assert np.all(ramp[7:20] == 0.0)  # nothing after the last lift due too soon
    assert np.all(ramp[20:] == 0.0)  # a lift within reach is rise_limited_segments' to rise to
    # each segment on its own: the same lift a segment later ramps from that segment's first frame
    shifted = np.roll(lift, 20)
    shifted[:20] = 0.0
    np.testing.assert_allclose(spread_ascent_segments(shifted, bounds, 0.02)[20:], ramp[:20])


def test_a_lift_comes_down_over_all_the_time_left_until_the_foot_lands():
    bounds = np.array([0, 30, 50])
    lift = np.zeros(50)
    lift[5:11] = 0.25
    needed = lift > 0.0
    allowed = np.zeros(50, bool)
    allowed[:26] = True  # the foot lands after frame 25
    allowed[30:45] = True  # the second segment needs no lift
    down = spread_descent_segments(lift, needed, allowed, bounds)
    assert np.all(down[:10] == 0.0) and down[10] == pytest.approx(0.25)
    assert np.all(np.diff(down[10:26]) < 0.0) and down[25] == 0.0  # smoothly down to nothing as it lands
    assert np.diff(down[10:12])[0] > np.diff(down[16:18])[0]  # slow at first, fastest half-way
    assert np.all(down[26:] == 0.0)
