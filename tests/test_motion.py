"""Skeleton, Motion (sample/slice/resample) and forward kinematics against an independent scipy chain."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine import quat
from engine.bvh import read_bvh
from engine.motion import Motion
from engine.skeleton import Skeleton

VALID = Path(__file__).parent / "data" / "bvh" / "valid"


def reference_bvh(path: Path):
    """A deliberately simple, separate reading of a plain BVH file: parents, offsets, channels, frame rows."""
    names, parents, offsets, channels, stack = [], [], [], [], []
    lines = path.read_bytes().decode().replace("\r\n", "\n").replace("\r", "\n").split("\n")
    in_end_site = False
    for i, line in enumerate(lines):
        words = line.split()
        if not words:
            continue
        if words[0] in ("ROOT", "JOINT"):
            names.append(line.strip().split(None, 1)[1])
            parents.append(stack[-1] if stack else -1)
            stack.append(len(names) - 1)
        elif words[0] == "End":
            in_end_site = True
        elif words[0] == "OFFSET" and not in_end_site:
            offsets.append([float(w) for w in words[1:4]])
        elif words[0] == "CHANNELS":
            channels.append(words[2:])
        elif words[0] == "}":
            if in_end_site:
                in_end_site = False
            else:
                stack.pop()
        elif words[0] == "MOTION":
            rows = np.array([[float(w) for w in r.split()] for r in lines[i + 3 :] if r.strip()])
            return names, parents, np.array(offsets), channels, rows
    raise AssertionError("no MOTION")


def scipy_chain(parents, offsets, channels, row):
    """Global positions and rotations of one frame: scipy Rotations composed down the chain."""
    rotations, positions, column = [], [], 0
    for j, chans in enumerate(channels):
        translation = np.array(offsets[j], dtype=float)
        order, angles = "", []
        for c in chans:
            if c.endswith("position"):
                translation["XYZ".index(c[0])] = row[column]
            else:
                order += c[0]
                angles.append(row[column])
            column += 1
        local = Rotation.from_euler(order, angles, degrees=True)
        p = parents[j]
        if p < 0:
            rotations.append(local)
            positions.append(translation)
        else:
            rotations.append(rotations[p] * local)
            positions.append(positions[p] + rotations[p].apply(translation))
    return np.array(positions), np.stack([r.as_matrix() for r in rotations])


def test_forward_kinematics_matches_scipy_chain_on_cmu(cmu_files):
    for path in cmu_files:
        names, parents, offsets, channels, rows = reference_bvh(path)
        m = read_bvh(path)
        assert list(m.skeleton.names) == names
        grot, gpos = m.global_transforms()
        rng = np.random.default_rng(len(rows))
        for f in [0, 1, len(rows) // 2, len(rows) - 1, *rng.integers(0, len(rows), 3)]:
            positions, matrices = scipy_chain(parents, offsets, channels, rows[f])
            np.testing.assert_allclose(gpos[f], positions, atol=1e-9, rtol=0)
            np.testing.assert_allclose(quat.to_matrix(grot[f]), matrices, atol=1e-9, rtol=0)


def test_forward_kinematics_with_position_channels_and_own_orders():
    path = VALID / "orders_and_position_channels.bvh"
    names, parents, offsets, channels, rows = reference_bvh(path)
    m = read_bvh(path)
    for f in range(len(rows)):
        positions, matrices = scipy_chain(parents, offsets, channels, rows[f])
        np.testing.assert_allclose(m.global_positions()[f], positions, atol=1e-9)
        np.testing.assert_allclose(quat.to_matrix(m.global_transforms()[0][f]), matrices, atol=1e-9)


# ---------------------------------------------------------------------------- Motion


def random_motion(frames=11, fps=30.0, seed=0, translations=False) -> Motion:
    rng = np.random.default_rng(seed)
    sk = Skeleton(["root", "a", "b", "c"], [-1, 0, 1, 1], rng.normal(size=(4, 3)))
    rot = quat.unroll(quat.normalize(rng.normal(size=(frames, 4, 4)) * 0.2 + [0, 0, 0, 1]))
    trans = rng.normal(size=(frames, 4, 3)) if translations else None
    return Motion(sk, fps, rng.normal(size=(frames, 3)), rot, trans)


def test_basic_properties():
    m = random_motion(frames=11, fps=30.0)
    assert m.frame_count == 11
    assert m.duration == pytest.approx(10 / 30)
    assert m[:0].duration == 0.0  # it was -1/fps: "only 0 usable frames (-0.01 s)"
    np.testing.assert_allclose(m.times, np.arange(11) / 30)
    lp = m.local_positions()
    np.testing.assert_allclose(lp[:, 0], m.root_positions)
    np.testing.assert_allclose(lp[:, 1:], np.broadcast_to(m.skeleton.offsets[1:], (11, 3, 3)))
    grot, gpos = m.global_transforms()
    assert grot.shape == (11, 4, 4) and gpos.shape == (11, 4, 3)
    np.testing.assert_allclose(gpos[:, 2], gpos[:, 1] + quat.mul_vec(grot[:, 1], m.skeleton.offsets[2]))


def test_sample_at_frame_times_returns_the_frames():
    m = random_motion(translations=True)
    root, rot, trans = m.sample(m.times)
    np.testing.assert_allclose(root, m.root_positions, atol=1e-12)
    assert quat.angle_between(rot, m.rotations).max() < 1e-7
    np.testing.assert_allclose(trans, m.translations, atol=1e-12)


def test_sample_between_frames_lerps_and_slerps():
    m = random_motion(translations=True)
    t = (3 + 0.25) / m.fps
    root, rot, trans = m.sample(np.array([t]))
    np.testing.assert_allclose(root[0], 0.75 * m.root_positions[3] + 0.25 * m.root_positions[4])
    np.testing.assert_allclose(trans[0], 0.75 * m.translations[3] + 0.25 * m.translations[4])
    a, b = m.rotations[3], m.rotations[4]
    np.testing.assert_allclose(quat.angle_between(a, rot[0]), 0.25 * quat.angle_between(a, b), atol=1e-7)
    np.testing.assert_allclose(quat.angle_between(rot[0], b), 0.75 * quat.angle_between(a, b), atol=1e-7)


def test_sample_clamps_outside_the_clip():
    m = random_motion()
    root, rot, _ = m.sample(np.array([-1.0, m.duration + 5.0]))
    np.testing.assert_allclose(root, m.root_positions[[0, -1]])
    assert quat.angle_between(rot, m.rotations[[0, -1]]).max() < 1e-7


def test_slice_keeps_frames_and_fps():
    m = random_motion(translations=True)
    s = m[2:7]
    assert s.frame_count == 5 and s.fps == m.fps and s.skeleton is m.skeleton
    np.testing.assert_array_equal(s.rotations, m.rotations[2:7])
    np.testing.assert_array_equal(s.root_positions, m.root_positions[2:7])
    np.testing.assert_array_equal(s.translations, m.translations[2:7])
    np.testing.assert_array_equal(m.slice(2, 7).rotations, s.rotations)
    assert m.slice(4).frame_count == 7
    with pytest.raises(TypeError):
        m[3]


def test_resample_down_keeps_shared_frames_and_duration(cmu_files):
    m = read_bvh(cmu_files[0])[:121]  # 1 s at 120 fps
    half = m.resample(60.0)
    assert half.fps == 60.0 and half.frame_count == 61
    assert half.duration == pytest.approx(m.duration)
    np.testing.assert_allclose(half.root_positions, m.root_positions[::2], atol=1e-9)
    assert quat.angle_between(half.rotations, m.rotations[::2]).max() < 1e-6


def test_resample_up_and_back():
    m = random_motion(frames=9, fps=10.0)
    up = m.resample(40.0)
    assert up.frame_count == 33
    back = up.resample(10.0)
    np.testing.assert_allclose(back.root_positions, m.root_positions, atol=1e-9)
    assert quat.angle_between(back.rotations, m.rotations).max() < 1e-6
    # In-between frames lie on the slerp path.
    mid = up.rotations[1]
    a, b = m.rotations[0], m.rotations[1]
    np.testing.assert_allclose(quat.angle_between(a, mid), 0.25 * quat.angle_between(a, b), atol=1e-7)


def test_at_times_makes_a_motion():
    m = random_motion()
    times = np.linspace(0, m.duration, 4)
    out = m.at_times(times, fps=9.0)
    assert out.frame_count == 4 and out.fps == 9.0
    np.testing.assert_allclose(out.root_positions[[0, -1]], m.root_positions[[0, -1]])


def test_motion_rejects_inconsistent_arrays():
    m = random_motion()
    with pytest.raises(ValueError):
        Motion(m.skeleton, 30.0, m.root_positions[:-1], m.rotations)
    with pytest.raises(ValueError):
        Motion(m.skeleton, 30.0, m.root_positions, m.rotations[:, :3])
    with pytest.raises(ValueError):
        Motion(m.skeleton, 0.0, m.root_positions, m.rotations)
    with pytest.raises(ValueError):
        Motion(m.skeleton, 30.0, m.root_positions, m.rotations, np.zeros((m.frame_count, 2, 3)))


# ---------------------------------------------------------------------------- Skeleton


def test_skeleton_queries():
    sk = read_bvh(VALID / "base.bvh").skeleton
    assert sk.index("LeftFoot") == 3
    assert sk.chain(3) == [0, 2, 3]
    assert sk.children(0) == [1, 2]
    assert sk.channel_count == 15
    assert [sk.rotation_order(j) for j in range(4)] == ["ZXY", "ZXY", "XYZ", "YZX"]
    assert sk.has_position_channels(0) and not sk.has_position_channels(1)
    d = sk.to_dict()
    assert d["joints"][3] == {"name": "LeftFoot", "parent": 2, "offset": [0.0, -20.0, 0.0]}
    scaled = sk.scaled(0.5)
    np.testing.assert_allclose(scaled.offsets, sk.offsets * 0.5)
    np.testing.assert_allclose(scaled.end_sites[3], sk.end_sites[3] * 0.5)
    with pytest.raises(KeyError):
        sk.index("Nope")


def test_skeleton_rejects_bad_hierarchies():
    with pytest.raises(ValueError):
        Skeleton(["a", "b"], [-1, 1], np.zeros((2, 3)))  # parent not before child
    with pytest.raises(ValueError):
        Skeleton(["a", "a"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError):
        Skeleton(["a", "b"], [0, -1], np.zeros((2, 3)))


def test_turn_speeds_are_the_angle_between_frames_times_the_rate_whatever_the_signs():
    sk = Skeleton(("Root", "Tip"), [-1, 0], [[0, 0, 0], [0, 1, 0]])
    t = np.arange(31) / 30.0
    rot = quat.identity((31, 2))
    rot[:, 1] = quat.from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], (31, 3)), np.radians(90.0) * t)
    rot[::3, 1] *= -1.0  # the same rotations, other signs
    speeds = Motion(sk, 30.0, np.zeros((31, 3)), rot).turn_speeds()
    assert speeds.shape == (30, 2)
    np.testing.assert_allclose(speeds[:, 1], 90.0, rtol=1e-9)
    np.testing.assert_allclose(speeds[:, 0], 0.0, atol=1e-9)
