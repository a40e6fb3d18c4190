"""Footprints and step parameters: frames, outward-positive signs, mirror symmetry, measure on a motion."""

from __future__ import annotations

import numpy as np
import pytest

from engine import quat
from engine.gait import RigError, WalkingStepMeasure, footprint, measure_step, rig_indices, step_parameters
from engine.motion import Motion
from engine.skeleton import Skeleton

ANKLE = 0.08
NAMES = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")
RIG = {
    "hips": "Hips", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot", "left_toe": "LeftToeBase",
    "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot", "right_toe": "RightToeBase",
}


def legs() -> Skeleton:
    offsets = [[0, 0.9, 0], [0.1, 0, 0], [0, -0.4, 0], [0, -0.42, 0], [0, -0.08, 0.12],
               [-0.1, 0, 0], [0, -0.4, 0], [0, -0.42, 0], [0, -0.08, 0.12]]
    return Skeleton(NAMES, [-1, 0, 1, 2, 3, 0, 5, 6, 7], offsets)


def test_step_parameters_in_stance_frame():
    # stance at (1, 0, 2) heading 90° (facing +X): its forward is +X and its left is -Z.
    p = step_parameters(np.array([1.0, 0.0, 2.0]), np.pi / 2, np.array([1.7, 0.1, 1.8]), np.pi / 2 + 0.2, "left")
    np.testing.assert_allclose(p, [0.7, 0.2, 0.1, np.degrees(0.2)], atol=1e-12)
    q = step_parameters(np.array([1.0, 0.0, 2.0]), np.pi / 2, np.array([1.7, 0.1, 1.8]), np.pi / 2 + 0.2, "right")
    np.testing.assert_allclose(q, [0.7, -0.2, 0.1, -np.degrees(0.2)], atol=1e-12)


def test_mirror_image_has_same_parameters():
    rng = np.random.default_rng(0)
    sp, lp = rng.normal(size=(2, 5, 3))
    sy, ly = rng.uniform(-np.pi, np.pi, size=(2, 5))
    mirror = np.array([-1.0, 1.0, 1.0])
    left = step_parameters(sp, sy, lp, ly, "left")
    right = step_parameters(sp * mirror, -sy, lp * mirror, -ly, "right")
    np.testing.assert_allclose(left, right, atol=1e-9)


def test_footprint_and_measure_step():
    sk = legs()
    f = 3
    rot = quat.identity((f, sk.joint_count))
    root = np.array([[0.1, 0.82 + ANKLE, 0.0]] * f)  # right ankle at x=0, ankle height above ground
    rot[-1, 3] = quat.from_yaw(0.3)
    gp = Motion(sk, 30, root, rot).global_positions()
    idx = rig_indices(sk, RIG)
    pos, yaw = footprint(gp[0], idx, "right", ANKLE)
    np.testing.assert_allclose(pos, [0.0, 0.0, 0.0], atol=1e-12)
    assert yaw == pytest.approx(0.0)
    params = measure_step(Motion(sk, 30, root, rot), np.array([0.0, 1 / 30, 2 / 30]), RIG, "left", ANKLE)
    np.testing.assert_allclose(params, [0.0, 0.2, 0.0, np.degrees(0.3)], atol=1e-9)
    m = WalkingStepMeasure(RIG, ANKLE)
    got = m(sk, "left", root[[0, -1]], rot[[0, -1]], ["turn_deg", "lateral_m"])
    np.testing.assert_allclose(got, [np.degrees(0.3), 0.2], atol=1e-9)


def test_rig_errors_name_the_role():
    with pytest.raises(RigError, match="left_toe"):
        rig_indices(legs(), {**RIG, "left_toe": "Nope"})
    with pytest.raises(ValueError, match="foot"):
        step_parameters(np.zeros(3), 0.0, np.zeros(3), 0.0, "middle")


def test_chain_positions_match_full_forward_kinematics():
    from engine.gait import chain_positions

    sk = legs()
    rng = np.random.default_rng(4)
    rot = quat.normalize(rng.normal(size=(5, 2, sk.joint_count, 4)))
    root = rng.normal(size=(5, 2, 3))
    local = np.broadcast_to(sk.offsets, rot.shape[:-1] + (3,)).copy()
    local[..., 0, :] = root
    from engine.kinematics import forward_kinematics

    _, full = forward_kinematics(sk.parents, local, rot)
    got = chain_positions(sk, root, rot, local, [3, 8])
    np.testing.assert_allclose(got[3], full[..., 3, :], atol=1e-12)
    np.testing.assert_allclose(got[8], full[..., 8, :], atol=1e-12)
