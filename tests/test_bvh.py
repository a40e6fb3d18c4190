"""BVH reader/writer: the CMU capture, odd-but-valid files, malformed files, round trips, units, CLI."""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine import quat
from engine.bvh import BVHError, BVHWarning, parse_bvh, read_bvh, write_bvh
from engine.motion import Motion
from engine.skeleton import Skeleton
from engine.units import UNITS, guess_unit
from service import cli

ROOT = Path(__file__).resolve().parents[1]

CORPUS = Path(__file__).parent / "data" / "bvh"
VALID = CORPUS / "valid"
MALFORMED = CORPUS / "malformed"


def frame_lines(path: Path) -> list[str]:
    """The non-blank lines after 'Frame Time', counted without the reader."""
    lines = path.read_bytes().decode().replace("\r\n", "\n").replace("\r", "\n").split("\n")
    start = next(i for i, line in enumerate(lines) if line.strip().lower().startswith("frame time"))
    return [line for line in lines[start + 1 :] if line.strip()]


def joint_lines(path: Path) -> list[str]:
    """Joint names from the ROOT/JOINT lines, read without the reader."""
    text = path.read_bytes().decode().replace("\r\n", "\n").replace("\r", "\n")
    words = [line.strip().split(None, 1) for line in text.split("\n")]
    return [w[1].strip().removesuffix("{").strip() for w in words if len(w) == 2 and w[0] in ("ROOT", "JOINT")]


def read_quietly(path: Path, **kw) -> Motion:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BVHWarning)
        return read_bvh(path, **kw)


def assert_same_motion(a: Motion, b: Motion, rot_tol=1e-6, pos_tol=1e-6):
    assert a.frame_count == b.frame_count
    assert a.skeleton.joint_count == b.skeleton.joint_count
    np.testing.assert_allclose(a.skeleton.offsets[1:], b.skeleton.offsets[1:], atol=pos_tol)  # (the root's is written 0)
    assert quat.angle_between(a.rotations, b.rotations).max() < rot_tol
    np.testing.assert_allclose(a.root_positions, b.root_positions, atol=pos_tol)
    np.testing.assert_allclose(a.local_positions(), b.local_positions(), atol=pos_tol)


# ---------------------------------------------------------------------------- CMU files


def test_reads_every_cmu_file(cmu_files):
    for path in cmu_files:
        rows = frame_lines(path)
        m = read_bvh(path)
        assert m.frame_count == len(rows)
        assert m.skeleton.channel_count == len(rows[0].split())
        assert list(m.skeleton.names) == joint_lines(path)
        assert m.fps == 120.0
        assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)
        # Root channels are the root position itself.
        np.testing.assert_allclose(m.root_positions[-1], [float(v) for v in rows[-1].split()[:3]])


def test_cmu_files_keep_their_per_joint_rotation_orders(cmu_files):
    seen = {}
    for path in cmu_files:
        text = path.read_text()
        declared = ["".join(w[0] for w in line.split()[2:] if w.endswith("rotation")) for line in text.splitlines() if "CHANNELS" in line]
        sk = read_bvh(path).skeleton
        seen[path.name] = [sk.rotation_order(j) for j in range(sk.joint_count)]
        assert seen[path.name] == declared
    assert {"ZYX", "ZXY"} <= set(seen.get("131_01.bvh", ["ZYX", "ZXY"]))


@pytest.mark.parametrize("order", [None, *quat.EULER_ORDERS])
def test_cmu_round_trip_in_every_order(cmu_files, order):
    for path in cmu_files:
        m = read_bvh(path)
        text = write_bvh(m, order=order)
        back = parse_bvh(text)
        assert_same_motion(m, back)
        if order is not None:
            assert {back.skeleton.rotation_order(j) for j in range(back.skeleton.joint_count)} == {order}


# ---------------------------------------------------------------------------- odd but valid


def test_base_file_values():
    m = read_bvh(VALID / "base.bvh")
    rows = np.array([[float(v) for v in line.split()] for line in frame_lines(VALID / "base.bvh")])
    assert m.skeleton.names == ("Hips", "Spine", "LeftLeg", "LeftFoot")
    assert m.fps == 30.0 and m.frame_count == 3
    np.testing.assert_allclose(m.root_positions, rows[:, :3])
    expected = [
        Rotation.from_euler("ZXY", rows[:, 3:6], degrees=True),
        Rotation.from_euler("ZXY", rows[:, 6:9], degrees=True),
        Rotation.from_euler("XYZ", rows[:, 9:12], degrees=True),
        Rotation.from_euler("YZX", rows[:, 12:15], degrees=True),
    ]
    for j, r in enumerate(expected):
        assert quat.angle_between(m.rotations[:, j], r.as_quat()).max() < 1e-9
    np.testing.assert_allclose(m.skeleton.end_sites[1], [0, 5, 0])
    np.testing.assert_allclose(m.skeleton.end_sites[3], [0, -2, 4])
    assert 2 not in m.skeleton.end_sites


SAME_AS_BASE = [
    "crlf.bvh",
    "cr_only.bvh",
    "tabs_and_spaces.bvh",
    "no_final_newline.bvh",
    "scientific.bvh",
    "blank_lines_and_trailing_space.bvh",
    "braces_on_joint_lines.bvh",
    "names_with_spaces_colons_dots.bvh",
    "frames_declared_one_more.bvh",
    "frames_declared_one_less.bvh",
]


@pytest.mark.parametrize("name", SAME_AS_BASE)
def test_odd_but_valid_file_reads_like_the_plain_one(name):
    base = read_bvh(VALID / "base.bvh")
    m = read_quietly(VALID / name)
    assert_same_motion(base, m, rot_tol=1e-9, pos_tol=1e-9)
    assert m.fps == base.fps
    assert list(m.skeleton.names) == joint_lines(VALID / name)
    assert m.skeleton.end_sites.keys() == base.skeleton.end_sites.keys()


def test_frame_values_read_exactly_as_float_does(monkeypatch):
    """The vectorised decimal reader gives the very doubles Python's float() gives."""
    import engine.bvh as bvh

    monkeypatch.setattr(bvh, "MAX_CHANNEL_VALUE", np.inf)  # the reader at every magnitude, not the sanity bound
    rng = np.random.default_rng(11)
    x = rng.normal(scale=10.0 ** rng.integers(-3, 5, 3000), size=3000)
    plain = [f"{v:.{k}f}" for v, k in zip(x, rng.integers(0, 9, x.size))]  # up to 15 digits
    plain += ["+3", "-0", ".5", "-.25", "5.", "007.250", "-0.000", "123456789012345", "0.00000000000001"]
    general = [f"{v:.6e}" for v in x[:4]] + ["0.000000000000001", "1234567890123456"]  # exponents, 16 digits

    def bvh_text(tokens):
        rows = [" ".join(tokens[i : i + 3]) for i in range(0, len(tokens), 3)]
        header = "HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n}\n"
        return header + f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.01\n" + "\n".join(rows)

    def expected(tokens):
        return np.array([float(t) for t in tokens]).reshape(-1, 3)

    assert np.array_equal(parse_bvh(bvh_text(plain + general)).root_positions, expected(plain + general))
    # Plain decimals never need the general conversion.
    monkeypatch.setattr(np, "fromstring", None)
    assert np.array_equal(parse_bvh(bvh_text(plain)).root_positions, expected(plain))


def test_names_with_spaces_colons_and_dots():
    names = read_bvh(VALID / "names_with_spaces_colons_dots.bvh").skeleton.names
    assert names == ("mixamorig:Hips", "Bip01 Neck", "Bip01 L Thigh.001", "left foot:end.R")


def test_text_argument_and_line_endings_from_memory():
    text = (VALID / "base.bvh").read_text()
    a = read_bvh(text=text)
    b = parse_bvh(text.replace("\n", "\r\n"))
    assert_same_motion(a, b, 1e-12, 1e-12)


@pytest.mark.parametrize("name", ["frames_declared_one_more.bvh", "frames_declared_one_less.bvh"])
def test_frame_count_off_by_one_warns_and_keeps_the_lines_present(name):
    with pytest.warns(BVHWarning, match=r"declares \d frames but 3 frame lines") as record:
        m = read_bvh(VALID / name)
    assert m.frame_count == len(frame_lines(VALID / name)) == 3
    assert record[0].message.line == 31


def test_per_joint_orders_three_channel_root_and_position_channels():
    path = VALID / "orders_and_position_channels.bvh"
    m = read_bvh(path)
    sk = m.skeleton
    rows = np.array([[float(v) for v in line.split()] for line in frame_lines(path)])
    assert [sk.rotation_order(j) for j in range(sk.joint_count)] == ["YXZ", "XZY", "ZYX", "ZYX", "YZX", "XYZ"]
    assert m.fps == 25.0
    # A root with rotation channels only stays at its offset.
    np.testing.assert_allclose(m.root_positions, [[1, 2, 3]] * 2)
    assert m.translations is not None
    np.testing.assert_allclose(m.translations[:, 1], rows[:, 3:6])  # A: positions before rotations
    np.testing.assert_allclose(m.translations[:, 3], rows[:, 15:18])  # C: positions after rotations
    for j in (2, 4, 5):
        np.testing.assert_allclose(m.translations[:, j], np.broadcast_to(sk.offsets[j], (2, 3)))
    columns = {0: (0, 3), 1: (6, 9), 2: (9, 12), 3: (12, 15), 4: (18, 21), 5: (21, 24)}
    for j, (a, b) in columns.items():
        r = Rotation.from_euler(sk.rotation_order(j), rows[:, a:b], degrees=True)
        assert quat.angle_between(m.rotations[:, j], r.as_quat()).max() < 1e-9
    # Forward kinematics honours the moving translations: scipy chain along the parents.
    for f in range(2):
        rot = [Rotation.from_quat(m.rotations[f, 0])]
        pos = [m.root_positions[f]]
        for j in range(1, sk.joint_count):
            p = sk.parents[j]
            pos.append(pos[p] + rot[p].apply(m.translations[f, j]))
            rot.append(rot[p] * Rotation.from_quat(m.rotations[f, j]))
        np.testing.assert_allclose(m.global_positions()[f], np.array(pos), atol=1e-9)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
def test_round_trip_with_position_channels_in_every_order(order, tmp_path):
    m = read_bvh(VALID / "orders_and_position_channels.bvh")
    out = tmp_path / "out.bvh"
    text = write_bvh(m, out, order=order)
    assert out.read_text() == text
    back = read_bvh(out)
    assert_same_motion(m, back)
    assert back.skeleton.has_position_channels(1) and back.skeleton.has_position_channels(3)
    assert not back.skeleton.has_position_channels(2)


def test_the_root_is_written_where_it_is_whether_a_reader_adds_its_offset_or_not(default_library):
    """A walk's root OFFSET was the rest pelvis height (0.98 m) beside its absolute position channels: readers
    that add the two (three.js's BVHLoader) stood the walk 0.98 m up."""
    from engine.walk import synthesize_walk
    from service_support import straight_course

    walk = synthesize_walk(default_library, straight_course(4), fps=30).motion
    sk = walk.skeleton
    offsets = sk.offsets.copy()
    offsets[0] = [0.0, 0.98, 0.0]  # a rest pose standing on the ground, as the generator's skeleton has it
    motion = Motion(Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_sites), walk.fps, walk.root_positions,
                    walk.rotations)
    text = write_bvh(motion)
    root = text.split("MOTION")[0].splitlines()
    assert root[1].startswith("ROOT") and root[3].split() == ["OFFSET", "0.000000", "0.000000", "0.000000"], root[:5]
    channels = np.array([[float(v) for v in line.split()[:3]] for line in text.split("Frame Time:")[1].splitlines()[1:]])
    np.testing.assert_allclose(channels, motion.root_positions, atol=1e-6)  # offset + channels, or channels alone
    np.testing.assert_allclose(parse_bvh(text).root_positions, motion.root_positions, atol=1e-6)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
def test_round_trip_near_gimbal_lock(order):
    sk = Skeleton(["root", "a", "b"], [-1, 0, 1], [[0, 0, 0], [0, 1, 0], [0, 1, 0]])
    rng = np.random.default_rng(7)
    angles = rng.uniform(-np.pi, np.pi, (40, 3, 3))
    angles[:20, :, 1] = np.pi / 2 - rng.uniform(0, 1e-5, (20, 3))  # middle angle at ±90°: gimbal lock
    angles[20:30, :, 1] = -np.pi / 2
    rotations = quat.from_euler(angles, order)
    m = Motion(sk, 60.0, rng.normal(size=(40, 3)), rotations)
    back = parse_bvh(write_bvh(m, order=order, precision=9))
    assert_same_motion(m, back)


def test_a_skeleton_whose_joints_are_not_depth_first_writes_its_channels_where_its_hierarchy_lists_them():
    # (a toe joint added at the end of a skeleton, as an import of feet without toes does): its MOTION columns
    # were written in the skeleton's order under a hierarchy listed depth first (a walk's joints read back 0.86 m off)
    sk = Skeleton(["root", "a", "b", "a_end", "a_tip"], [-1, 0, 0, 1, 3],
                  [[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0.5, 0], [0.3, 0, 0]], end_sites={2: [0.2, 0, 0], 4: [0, 0.1, 0]})
    rng = np.random.default_rng(3)
    m = Motion(sk, 30.0, rng.normal(size=(12, 3)), quat.normalize(rng.normal(size=(12, 5, 4))))
    back = parse_bvh(write_bvh(m, precision=9))
    assert back.skeleton.names == ("root", "a", "a_end", "a_tip", "b")
    order = [back.skeleton.names.index(n) for n in sk.names]
    np.testing.assert_allclose(back.global_positions()[:, order], m.global_positions(), atol=1e-7)


def test_precision_sets_the_decimals():
    base = read_bvh(VALID / "base.bvh")
    rng = np.random.default_rng(3)
    m = Motion(base.skeleton, 30.0, rng.normal(size=(5, 3)), quat.normalize(rng.normal(size=(5, 4, 4))))
    text = write_bvh(m, precision=2)
    rows = text.split("Frame Time:")[1].split("\n")[1:-1]
    assert all(len(v.split(".")[1]) == 2 for row in rows for v in row.split())
    back = parse_bvh(text)
    assert quat.angle_between(m.rotations, back.rotations).max() < np.deg2rad(0.02)
    assert quat.angle_between(m.rotations, back.rotations).max() > 1e-9  # something was really rounded
    assert parse_bvh(text).skeleton == base.skeleton  # offsets keep six decimals
    with pytest.raises(ValueError):
        write_bvh(m, precision=-1)
    bad = m.rotations.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="frame 3"):
        write_bvh(Motion(m.skeleton, 30.0, m.root_positions, bad))
    for name in ["two\nlines", " padded", ""]:
        sk = Skeleton([name, "b", "c", "d"], m.skeleton.parents, m.skeleton.offsets)
        with pytest.raises(ValueError, match="joint name"):
            write_bvh(Motion(sk, 30.0, m.root_positions, m.rotations))
    with pytest.raises(ValueError, match="order"):
        write_bvh(m, order="XXY")


def test_scale_multiplies_lengths_only(cmu_files):
    m = read_bvh(cmu_files[0])
    s = read_bvh(cmu_files[0], scale=0.01)
    np.testing.assert_allclose(s.skeleton.offsets, m.skeleton.offsets * 0.01)
    np.testing.assert_allclose(s.root_positions, m.root_positions * 0.01)
    np.testing.assert_allclose(s.global_positions(), m.global_positions() * 0.01, atol=1e-12)
    assert np.array_equal(s.rotations, m.rotations)
    for j, o in m.skeleton.end_sites.items():
        np.testing.assert_allclose(s.skeleton.end_sites[j], o * 0.01)
    sc = read_bvh(VALID / "orders_and_position_channels.bvh", scale=2.0)
    np.testing.assert_allclose(sc.translations, read_bvh(VALID / "orders_and_position_channels.bvh").translations * 2.0)
    with pytest.raises(ValueError):
        read_bvh(cmu_files[0], scale=0)


def test_fewer_than_three_rotation_channels_compose_in_channel_order():
    text = (VALID / "base.bvh").read_text()
    text = text.replace("CHANNELS 3 Xrotation Yrotation Zrotation", "CHANNELS 2 Yrotation Xrotation")
    text = text.replace("CHANNELS 3 Yrotation Zrotation Xrotation", "CHANNELS 1 Zrotation")
    rows = [line.split() for line in text.split("Frame Time:")[1].split("\n")[1:] if line.strip()]
    rows = [r[:9] + r[9:11] + r[12:13] for r in rows]  # drop the removed channels' values
    m = parse_bvh(text.split("Frame Time:")[0] + "Frame Time: 0.0333333\n" + "\n".join(" ".join(r) for r in rows))
    values = np.array(rows, dtype=float)
    expected_leg = Rotation.from_euler("YX", values[:, 9:11], degrees=True).as_quat()
    expected_foot = Rotation.from_euler("Z", values[:, 11:12], degrees=True).as_quat()
    assert quat.angle_between(m.rotations[:, 2], expected_leg).max() < 1e-9
    assert quat.angle_between(m.rotations[:, 3], expected_foot).max() < 1e-9
    assert m.skeleton.channel_count == 12


@pytest.mark.parametrize("fps", [120.0, 30.0, 29.97, 24.0, 1000 / 7])
def test_fps_survives_a_round_trip(fps):
    m = read_bvh(VALID / "base.bvh")
    back = parse_bvh(write_bvh(Motion(m.skeleton, fps, m.root_positions, m.rotations)))
    assert back.fps == pytest.approx(fps, rel=1e-15)


def test_legacy_code_page_names():
    text = (VALID / "base.bvh").read_text().replace("JOINT Spine", "JOINT R\u00fccken")
    m = parse_bvh(text.encode("latin-1"))
    assert m.skeleton.names[1] == "R\u00fccken"


# ---------------------------------------------------------------------------- malformed

# file -> (line to blame, start of the reason)
MALFORMED_CASES = {
    "truncated_hierarchy.bvh": (17, "truncated hierarchy: joint 'LeftLeg' is not closed"),
    "unclosed_joint_before_motion.bvh": (29, "truncated hierarchy: joint 'Hips' is not closed"),
    "extra_closing_brace.bvh": (30, "unbalanced braces"),
    "missing_opening_brace.bvh": (16, "expected '{' in joint 'LeftLeg'"),
    "offset_not_a_number.bvh": (17, "OFFSET y in joint 'LeftLeg' is not a number: 'minus2'"),
    "motion_not_a_number.bvh": (34, "not a number: '1.8.0'"),
    "motion_nan.bvh": (34, "not a finite number: 'nan'"),
    "motion_line_short.bvh": (34, "motion line has 14 values, expected 15"),
    "motion_line_long.bvh": (35, "motion line has 16 values, expected 15"),
    "motion_trailing_text.bvh": (36, "text after the 3 frames the file declares (4 values where a frame has 15)"),
    "motion_last_frame_cut.bvh": (35, "the last frame is cut short: 9 of its 15 values"),
    "frames_zero.bvh": (31, "Frames: 0"),
    "frame_time_zero.bvh": (32, "frame time must be a positive number of seconds"),
    "frame_time_negative.bvh": (32, "frame time must be a positive number of seconds"),
    "frames_far_off.bvh": (31, "declares 10 frames but 3 frame lines follow"),
    "unknown_channel.bvh": (18, "unknown channel 'Wrotation'"),
    "channel_count_too_high.bvh": (9, "CHANNELS declares 4 channels in joint 'Spine' but names 3"),
    "missing_frame_time.bvh": (32, "expected 'Frame Time:"),
    "no_hierarchy_keyword.bvh": (1, "expected HIERARCHY"),
    "frames_not_a_number.bvh": (31, "Frames: 'three' is not a whole number"),
    "frame_time_not_a_number.bvh": (32, "Frame Time: '1/30' is not a number"),
    "two_roots.bvh": (30, "more than one ROOT"),
}


def test_every_malformed_file_has_a_case():
    assert sorted(p.name for p in MALFORMED.glob("*.bvh")) == sorted(MALFORMED_CASES)


@pytest.mark.parametrize("name", sorted(MALFORMED_CASES))
def test_malformed_file_fails_with_its_line(name):
    line, reason = MALFORMED_CASES[name]
    with pytest.raises(BVHError) as info:
        read_bvh(MALFORMED / name)
    e = info.value
    assert isinstance(e, ValueError)
    assert (e.line, e.reason[: len(reason)]) == (line, reason)
    assert str(e) == f"{line}: {e.reason}"


def test_huge_files_fail_fast_at_their_line(monkeypatch):
    # 60 MB of blank lines after MOTION took 79 s (read one line at a time), 60 MB of junk in the hierarchy 57 s and
    # 3.7 GB (all of it tokenised first), one bad value at the end of 63 MB of frames 42 s (every token checked in
    # Python): the limits are made small here so that small files show each path
    import engine.bvh as bvh

    text, lines = chain_bvh(3)
    motion = lines.index("MOTION")
    monkeypatch.setattr(bvh, "MAX_BLANK_LINES", 5)
    padded = lines[:motion + 1] + [""] * 6 + lines[motion + 1:]
    with pytest.raises(BVHError, match="blank lines after MOTION") as info:
        parse_bvh("\n".join(padded) + "\n")
    assert info.value.line == motion + 7
    assert parse_bvh("\n".join(lines[:motion + 1] + [""] * 5 + lines[motion + 1:]) + "\n").frame_count == parse_bvh(text).frame_count
    monkeypatch.setattr(bvh, "MAX_HIERARCHY_BYTES", text.index("MOTION") - 1)
    with pytest.raises(BVHError, match="hierarchy runs past"):
        parse_bvh(text)
    monkeypatch.setattr(bvh, "MAX_HIERARCHY_BYTES", 8_000_000)
    monkeypatch.setattr(bvh, "BAD_NUMBER_CHUNK_BYTES", 16)  # chunk after chunk converts, then the one that does not
    head = lines[:motion + 1] + ["Frames: 6", "Frame Time: 0.0333333"]
    rows = [" ".join(["1.5e0"] * 9)] * 6
    rows[4] = rows[4][:-5] + "1.5e0x"
    with pytest.raises(BVHError, match="not a number: '1.5e0x'") as info:
        parse_bvh("\r\n".join(head + rows) + "\r\n")
    assert info.value.line == len(head) + 5


def test_a_motion_value_beyond_any_capture_is_an_error_at_its_line():
    # rotations of 1e30 degrees and positions of 1e300 were taken (and walked)
    text, lines = chain_bvh(3)
    head = lines[:lines.index("MOTION") + 1] + ["Frames: 3", "Frame Time: 0.0333333"]
    rows = [" ".join(["1.5"] * 9)] * 3
    rows[2] = " ".join(["1.5"] * 8 + ["1e30"])
    with pytest.raises(BVHError, match="beyond") as info:
        parse_bvh("\n".join(head + rows) + "\n")
    assert info.value.line == len(head) + 3
    assert parse_bvh("\n".join(head + [" ".join(["-9000000"] * 9)] * 3) + "\n").frame_count == 3  # 9e6 mm is a walk


def test_only_plain_ascii_numbers_are_read():
    # Python's int() and float() take '1_0' and other scripts' digits: 'Frame Time: 1_0' was read as 10 s, and a
    # '1_000' among the frames gave no line
    text, lines = chain_bvh(3)
    at = lines.index("MOTION")
    for line, value, needle in ((at + 3, "Frame Time: 1_0", "Frame Time: '1_0'"), (at + 2, "Frames: \u0661", "Frames: '\u0661'")):
        changed = list(lines)
        changed[line - 1] = value
        with pytest.raises(BVHError, match=needle) as info:
            parse_bvh("\n".join(changed) + "\n")
        assert info.value.line == line
    changed = lines[:-1] + [" ".join(["0"] * 8 + ["1_000"])]
    with pytest.raises(BVHError, match="not a number: '1_000'") as info:
        parse_bvh("\n".join(changed) + "\n")
    assert info.value.line == len(lines)


def test_a_channel_count_beyond_six_is_an_error_at_its_line():
    # 'CHANNELS 1e300' was read on, and its message wrote out a 301-digit count
    text, lines = chain_bvh(3)
    at = lines.index("CHANNELS 3 Zrotation Xrotation Yrotation")
    lines[at] = "CHANNELS 1e300 Zrotation Xrotation Yrotation"
    with pytest.raises(BVHError, match="must be 0 to 6") as info:
        parse_bvh("\n".join(lines) + "\n")
    assert info.value.line == at + 1 and len(str(info.value)) < 200


def test_a_hierarchy_may_start_on_the_hierarchy_line():
    # the root's name was cut from the whole line: 'ARCHY ROOT Hips'
    text = (VALID / "base.bvh").read_text()
    one_line = text.replace("HIERARCHY\nROOT ", "HIERARCHY ROOT ", 1)
    assert one_line != text
    assert parse_bvh(one_line).skeleton.names == parse_bvh(text).skeleton.names


def test_a_brace_inside_a_joint_name_is_an_error_at_its_line():
    # it was read as part of the name, and the library's save (our writer) then refused it with a traceback
    text = (VALID / "base.bvh").read_text()
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.strip().startswith("JOINT Spine"))
    with pytest.raises(BVHError) as info:
        parse_bvh(text.replace("JOINT Spine", "JOINT Sp}ine", 1))
    assert info.value.line == at + 1 and "brace" in info.value.reason


def test_an_offset_beyond_any_rig_is_an_error_at_its_line():
    from engine.bvh import MAX_OFFSET

    text, lines = chain_bvh(3)
    at = lines.index("OFFSET 0 1 0")
    lines[at] = "OFFSET 0 1e308 0"
    with pytest.raises(BVHError) as info:
        parse_bvh("\n".join(lines) + "\n")
    assert info.value.line == at + 1 and f"±{MAX_OFFSET:g}" in info.value.reason


def test_a_frame_time_beyond_any_capture_rate_is_an_error_at_its_line():
    text = (MALFORMED / "frame_time_zero.bvh").read_text()
    for odd, reason in (("1e-9", "shorter than"), ("0.00001", "shorter than"), ("1e300", "longer than"),
                        ("1e400", "positive number of seconds")):
        with pytest.raises(BVHError) as info:
            parse_bvh(re.sub(r"(Frame Time:\s*)\S+", lambda m: m.group(1) + odd, text))
        assert info.value.line == 32 and reason in info.value.reason, (odd, info.value.reason)
    assert parse_bvh(re.sub(r"(Frame Time:\s*)\S+", lambda m: m.group(1) + "0.001", text)).fps == 1000


def test_errors_in_memory_text_count_lines_across_line_endings():
    text = (MALFORMED / "motion_line_short.bvh").read_text()
    for newline in ("\r\n", "\r"):
        with pytest.raises(BVHError) as info:
            parse_bvh(text.replace("\n", newline))
        assert info.value.line == 34


def chain_bvh(depth: int) -> tuple[str, list[str]]:
    """A BVH whose joints nest `depth` deep (one chain), one frame of zeros."""
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(1, depth):
        lines += [f"JOINT J{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.0333333", " ".join(["0"] * (3 * depth))]
    return "\n".join(lines) + "\n", lines


def test_too_many_joints_are_an_error_at_their_line():
    from engine.bvh import MAX_JOINTS

    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(1, 3 * MAX_JOINTS):
        lines += [f"JOINT J{i}", "{", "OFFSET 0 1 0", "End Site", "{", "OFFSET 0 1 0", "}", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.0333333", "0 0 0"]
    with pytest.raises(BVHError) as info:
        parse_bvh("\n".join(lines) + "\n")
    assert info.value.line == lines.index(f"JOINT J{MAX_JOINTS}") + 1
    assert info.value.reason == f"more than {MAX_JOINTS} joints"


def test_joints_nested_too_deep_are_an_error_at_their_line_not_a_crash():
    from engine.bvh import MAX_DEPTH

    text, _ = chain_bvh(MAX_DEPTH)
    assert parse_bvh(text).skeleton.joint_count == MAX_DEPTH
    text, lines = chain_bvh(1500)  # beyond Python's recursion limit, within MAX_JOINTS
    with pytest.raises(BVHError) as info:
        parse_bvh(text)
    assert info.value.line == lines.index(f"JOINT J{MAX_DEPTH}") + 1
    assert info.value.reason == f"joints nested more than {MAX_DEPTH} deep"


# ---------------------------------------------------------------------------- units


def test_guess_unit_on_cmu_and_rescaled_skeletons(cmu_files):
    for path in cmu_files:
        sk = read_bvh(path).skeleton
        g = guess_unit(sk)
        expected = "cm" if path.name.startswith("03_") else "CMU unit"  # 03_01 is a cm (DAZ) export
        assert g.unit_name == expected, g.message
        assert 0.75 < g.leg_length * g.scale_to_m < 1.0
        assert expected in g.message and f"{g.leg_length:.4g}" in g.message
        assert len(g.leg_joints) == 3 and all(n in sk.names for n in g.leg_joints)
        for name in ("m", "cm", "mm", "inch"):
            other = guess_unit(sk.scaled(g.scale_to_m / UNITS[name]))
            assert other.unit_name == name, other.message
            assert other.leg_length == pytest.approx(g.leg_length * g.scale_to_m / UNITS[name])
    cmu = [p for p in cmu_files if p.name.startswith("131")][0]
    assert guess_unit(read_bvh(cmu).skeleton).scale_to_m == pytest.approx(0.05644, abs=1e-5)


def test_guess_unit_on_a_built_leg():
    # Pelvis, a helper joint on the hip (zero length), thigh 0.44 m, shin 0.42 m, ankle 0.08 m high.
    names = ["hips", "hip_helper", "thigh", "knee", "ankle", "toe", "spine"]
    parents = [-1, 0, 1, 2, 3, 4, 0]
    offsets = [[0, 0.95, 0], [0, 0, 0], [0.1, -0.05, 0], [0, -0.44, 0], [0, -0.42, 0], [0, -0.06, 0.12], [0, 0.1, 0]]
    sk = Skeleton(names, parents, offsets, end_sites={5: np.array([0.0, -0.02, 0.05])})
    g = guess_unit(sk)
    assert g.leg_joints == ("thigh", "knee", "ankle")
    assert g.leg_length == pytest.approx(0.44 + 0.42 + 0.08)
    assert (g.unit_name, g.scale_to_m) == ("m", 1.0)
    for name, per_unit in UNITS.items():
        assert guess_unit(sk.scaled(1.0 / per_unit)).unit_name == name


# ---------------------------------------------------------------------------- CLI


def stopy(*args: str) -> subprocess.CompletedProcess:
    """Run the CLI in this process (fast); the malformed-file test also runs the real executable."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def stopy_process(*args: str) -> subprocess.CompletedProcess:
    script = Path(sys.executable).with_name("stopy")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "service.cli"]
    return subprocess.run([*command, *args], capture_output=True, text=True, cwd=ROOT)


def test_cli_info_reports_true_counts(cmu_files):
    for path in cmu_files:
        res = stopy("bvh", "info", str(path))
        assert res.returncode == 0, res.stderr
        out = json.loads(res.stdout)
        rows = frame_lines(path)
        assert out["frames"] == len(rows)
        assert out["joint_names"] == joint_lines(path)
        assert out["joints"] == len(joint_lines(path))
        assert out["channels"] == len(rows[0].split())
        assert out["fps"] == pytest.approx(1.0 / float(path.read_text().split("Frame Time:")[1].split()[0]), rel=1e-4)
        assert "positions" not in out


def test_cli_info_frame_positions(cmu_files):
    path = cmu_files[-1]
    m = read_bvh(path)
    res = stopy("bvh", "info", str(path), "--frame", "17")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert list(out["positions"]) == list(m.skeleton.names)
    np.testing.assert_allclose(np.array(list(out["positions"].values())), m.global_positions()[17], atol=1e-9)
    # The root is at its channel values: the first three numbers of frame 17.
    np.testing.assert_allclose(out["positions"][m.skeleton.names[0]], [float(v) for v in frame_lines(path)[17].split()[:3]])
    res = stopy("bvh", "info", str(path), "--frame", str(m.frame_count))
    assert res.returncode == 2 and "outside" in res.stderr


@pytest.mark.parametrize("name, run", [("motion_line_short.bvh", stopy_process), ("truncated_hierarchy.bvh", stopy)])
def test_cli_malformed_file_exits_2_with_file_and_line(name, run):
    path = MALFORMED / name
    res = run("bvh", "info", str(path))
    line, reason = MALFORMED_CASES[name]
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.startswith(f"{path}:{line}: {reason}")


def test_cli_warns_on_off_by_one_and_missing_file():
    res = stopy("bvh", "info", str(VALID / "frames_declared_one_more.bvh"))
    assert res.returncode == 0 and json.loads(res.stdout)["frames"] == 3
    assert f"{VALID / 'frames_declared_one_more.bvh'}:31: declares 4 frames" in res.stderr
    res = stopy("bvh", "info", str(VALID / "does_not_exist.bvh"))
    assert res.returncode == 2 and "does_not_exist.bvh" in res.stderr
