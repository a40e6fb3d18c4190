"""Capture import: rig recognition, contacts against hand annotations, steps, refusals, the `stopy import` CLI."""

from __future__ import annotations

import functools
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CMU_DIR, ROOT
from engine import quat
from engine.bvh import parse_bvh, write_bvh
from engine.capture import CaptureError, low_pass, partner_map, recognise_rig, scaled_motion, symmetric_motion, unit_scale, proportions_problem
from engine.contacts import detect_foot_contacts
from engine.gait import FEET, footprint, rig_indices, step_parameters
from engine.importer import import_capture, prepare_clips
from engine.library import Example, Library
from engine.motion import Motion
from engine.segment import foot_points
from engine.skeleton import POSITION_CHANNELS, Skeleton

ANNOTATIONS = json.loads((Path(__file__).parent / "data" / "cmu_contacts.json").read_text())


@functools.lru_cache(maxsize=None)
def cmu_text(name: str) -> str:
    return (CMU_DIR / name).read_text()


@functools.lru_cache(maxsize=None)
def cmu_import(names: tuple[str, ...]):
    return import_capture([(n, cmu_text(n)) for n in names], library_id="cmu-test")


def leg_skeleton(names: dict[str, str], prefix: str = "") -> Skeleton:
    """A pelvis with two legs (hip, knee, ankle, toe) named from `names` with {side} placeholders."""
    joint_names, parents, offsets = [prefix + names["hips"]], [-1], [[0, 1, 0]]
    for side, sign in (("left", 1), ("right", -1)):
        parent = 0
        for part, off in (("hip", [0.1 * sign, -0.05, 0]), ("knee", [0, -0.45, 0]), ("ankle", [0, -0.42, 0]),
                          ("toe", [0, -0.05, 0.12])):
            joint_names.append(prefix + names[part].format(**_side_words(side)))
            parents.append(parent)
            offsets.append(off)
            parent = len(joint_names) - 1
    return Skeleton(joint_names, parents, offsets)


def _side_words(side: str) -> dict:
    return {"Side": side.capitalize(), "side": side, "s": side[0], "S": side[0].upper()}


CONVENTIONS = {
    "motionbuilder": {"hips": "Hips", "hip": "{Side}UpLeg", "knee": "{Side}Leg", "ankle": "{Side}Foot", "toe": "{Side}ToeBase"},
    "3dsmax": {"hips": "Hips", "hip": "{Side}Hip", "knee": "{Side}Knee", "ankle": "{Side}Ankle", "toe": "{Side}Toe"},
    "daz": {"hips": "hip", "hip": "{s}Thigh", "knee": "{s}Shin", "ankle": "{s}Foot", "toe": "{s}Toe"},
    "daz-lower": {"hips": "hip", "hip": "{s}thigh", "knee": "{s}shin", "ankle": "{s}foot", "toe": "{s}toe"},
    "suffix": {"hips": "pelvis", "hip": "thigh_{s}", "knee": "calf_{s}", "ankle": "foot_{s}", "toe": "ball_{s}"},
    "biped": {"hips": "Bip01 Pelvis", "hip": "Bip01 {S} Thigh", "knee": "Bip01 {S} Calf", "ankle": "Bip01 {S} Foot",
              "toe": "Bip01 {S} Toe0"},
    "humanik": {"hips": "Character1_Hips", "hip": "Character1_{Side}UpLeg", "knee": "Character1_{Side}Leg",
                "ankle": "Character1_{Side}Foot", "toe": "Character1_{Side}ToeBase"},
}


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
@pytest.mark.parametrize("prefix", ["", "mixamorig:"])
def test_rig_recognised_on_naming_conventions(convention, prefix):
    names = CONVENTIONS[convention]
    rig = recognise_rig(leg_skeleton(names, prefix))
    assert rig["hips"] == prefix + names["hips"]
    for side in FEET:
        for part in ("hip", "knee", "ankle", "toe"):
            assert rig[f"{side}_{part}"] == prefix + names[part].format(**_side_words(side))


def under_a_still_root(text: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0, name: str = "World",
                       prop: bool = False) -> str:
    """BVH text with its root under a new root joint `name` that never moves, turned `yaw_deg` about +Y (after
    `pitch_deg` about +X); with `prop`, that root has a second child, a joint 'Prop' that never moves either."""
    head, motion = text.split("MOTION\n", 1)
    head = head.replace("ROOT ", f"ROOT {name}\n{{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\nJOINT ", 1)
    if prop:
        head += "JOINT Prop\n{\nOFFSET 0.5 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\nEnd Site\n{\nOFFSET 0 0.1 0\n}\n}\n"
    lines = motion.strip("\n").split("\n")
    frames = [f"0 {yaw_deg:g} {pitch_deg:g} {line}" + (" 0 0 0" if prop else "") for line in lines[2:]]
    return head + "}\nMOTION\n" + "\n".join(lines[:2] + frames) + "\n"


def test_capture_under_a_root_that_never_moves_is_rooted_at_the_body_and_must_stand_up(default_library):
    # Exporters put the body under a still "World" or "Armature": its hips' translation was lost to the blend,
    # and walks went with the hips on the floor (CMU 35_01 so: the pelvis at y = -0.02 m, joints at 10,794 deg/s).
    from engine.walk import synthesize_walk
    from service_support import straight_course

    text = write_bvh(synthesize_walk(default_library, straight_course(12), fps=60).motion)
    plain, _ = import_capture([("walk.bvh", text)], library_id="plain")
    course = straight_course(6)
    expected = synthesize_walk(plain, course, fps=60).motion
    for yaw in (0.0, 90.0):
        library, summary = import_capture([("walk.bvh", under_a_still_root(text, yaw))], library_id="rooted")
        assert library.skeleton.names == plain.skeleton.names
        assert "the root joint 'World' does not carry the body: folded into its one child 'Hips'" in summary["notes"]
        walk = synthesize_walk(library, course, fps=60).motion
        np.testing.assert_allclose(walk.root_positions, expected.root_positions, atol=1e-4)
        assert walk.root_positions[:, 1].min() > 0.85
    # under two such roots, both are folded; beside another joint, the root cannot be, and says so (both walked
    # with the pelvis on the floor)
    nested, summary = import_capture([("walk.bvh", under_a_still_root(under_a_still_root(text), name="Armature"))],
                                     library_id="nested")
    assert nested.skeleton.names == plain.skeleton.names and sum("does not carry the body" in n for n in summary["notes"]) == 2
    with pytest.raises(CaptureError, match=re.escape("walk.bvh: the body moves by joint 'Hips', under the root 'World', "
                                                     "which does not move it and has more than one child ('Hips', 'Prop')")):
        import_capture([("walk.bvh", under_a_still_root(text, prop=True))], library_id="beside")
    # turned to lie along the floor (as a Z-up file reads) it was "no heel strikes found"
    with pytest.raises(CaptureError, match=re.escape("its legs point along -Z from hip to ankle, not down (-Y): Stopy reads +Y up")):
        import_capture([("walk.bvh", under_a_still_root(text, pitch_deg=90.0))], library_id="lying")


def test_position_channels_that_hold_still_on_every_joint_import_as_the_same_skeleton(default_library):
    # Exporters that write six channels on every joint (their positions the bones' lengths, frame after frame):
    # those joints' translations were kept as captured, not averaged with the other side's, and the note said
    # they were; the library differed (its ankle height 50.9 mm against 57.2 for CMU 35_01)
    from engine.walk import synthesize_walk
    from service_support import straight_course

    walk = synthesize_walk(default_library, straight_course(12), fps=60).motion
    sk = walk.skeleton
    uneven = sk.offsets.copy()
    left = [j for j, name in enumerate(sk.names) if name.startswith("Left")]
    uneven[left] *= 1.03  # a left side 3 % longer, as captured skeletons differ by a centimetre or so
    plain = Motion(Skeleton(sk.names, sk.parents, uneven, sk.channels, sk.end_sites), walk.fps, walk.root_positions,
                   walk.rotations)
    six = tuple(POSITION_CHANNELS) + ("Zrotation", "Xrotation", "Yrotation")
    every = Motion(Skeleton(sk.names, sk.parents, uneven, [six] * sk.joint_count, sk.end_sites), walk.fps,
                   walk.root_positions, walk.rotations, np.broadcast_to(uneven, (walk.frame_count,) + uneven.shape).copy())
    every.translations[:, 0] = walk.root_positions
    texts = [write_bvh(plain), write_bvh(every)]
    assert parse_bvh(texts[1]).skeleton.has_position_channels(3)
    (a, a_summary), (b, b_summary) = (import_capture([("walk.bvh", text)], library_id=f"v{i}") for i, text in enumerate(texts))
    averaged = [n for n in a_summary["notes"] if "averaged" in n]
    assert averaged and averaged == [n for n in b_summary["notes"] if "averaged" in n]
    assert a.ankle_height == pytest.approx(b.ankle_height, abs=1e-9)
    course = straight_course(6)
    np.testing.assert_allclose(synthesize_walk(b, course).motion.root_positions, synthesize_walk(a, course).motion.root_positions,
                               atol=1e-9)


def test_a_toe_end_exported_as_a_joint_is_the_toes_tip_and_a_toe_without_one_is_noted(default_library):
    # Mixamo-style feet end in a "Toe_End" joint, not an End Site: the toe joint was taken as the foot's tip, and
    # the feet stood on it (the body 1.3 cm lower, its ankle height 44.2 mm against 57.2 for CMU 35_01)
    from engine.walk import synthesize_walk
    from service_support import straight_course

    walk = synthesize_walk(default_library, straight_course(12), fps=60).motion
    sk = walk.skeleton
    toes = [j for j in sk.end_sites if sk.names[j].endswith("ToeBase")]
    assert len(toes) == 2
    names, parents, offsets = list(sk.names), list(sk.parents), list(sk.offsets)
    channels, ends = list(sk.channels), {j: o for j, o in sk.end_sites.items() if j not in toes}
    for toe in toes:
        names.append(sk.names[toe].replace("ToeBase", "Toe_End"))
        parents.append(toe)
        offsets.append(sk.end_sites[toe])
        channels.append(("Zrotation", "Xrotation", "Yrotation"))
        ends[len(names) - 1] = np.zeros(3)
    rotations = np.concatenate([walk.rotations, quat.identity((walk.frame_count, 2))], axis=1)
    ended = Motion(Skeleton(names, parents, offsets, channels, ends), walk.fps, walk.root_positions, rotations)
    bare = Motion(Skeleton(sk.names, sk.parents, sk.offsets, sk.channels, {j: o for j, o in sk.end_sites.items() if j not in toes}),
                  walk.fps, walk.root_positions, walk.rotations)
    plain, _ = import_capture([("walk.bvh", write_bvh(walk))], library_id="plain")
    with_end, summary = import_capture([("walk.bvh", write_bvh(ended))], library_id="ended")
    assert "the left toe's one joint 'LeftToe_End' is taken as its end site" in summary["notes"]
    assert with_end.skeleton.names == plain.skeleton.names and with_end.ankle_height == pytest.approx(plain.ankle_height, abs=1e-9)
    course = straight_course(6)
    np.testing.assert_allclose(synthesize_walk(with_end, course).motion.root_positions,
                               synthesize_walk(plain, course).motion.root_positions, atol=1e-9)
    without, summary = import_capture([("walk.bvh", write_bvh(bare))], library_id="bare")
    assert any(n.startswith("the right toe 'RightToeBase' has no end site: the foot is taken to end at the toe joint")
               for n in summary["notes"]), summary["notes"]
    assert without.ankle_height < plain.ankle_height


def test_legs_mapped_to_the_other_side_are_refused_saying_so(default_library):
    # A mapping that swaps left and right (or a mirrored export) imported, and walked with crossed legs: the
    # joint named LeftFoot stood on the right footprints.
    from engine.humanoid import HUMANOID_RIG
    from engine.walk import synthesize_walk
    from service_support import straight_course

    text = write_bvh(synthesize_walk(default_library, straight_course(12), fps=60).motion)
    other = {"left": "right", "right": "left"}
    swapped = {role: HUMANOID_RIG[other[role.split("_")[0]] + role[role.index("_"):]] if role.startswith(("left", "right"))
               else joint for role, joint in HUMANOID_RIG.items()}
    with pytest.raises(CaptureError, match="its left leg \\(RightUpLeg\\) is on the body's right, as the toes point, "
                                           "in 100% of the frames: the mapping swaps left and right") as err:
        import_capture([("walk.bvh", text)], library_id="swapped", mapping=swapped)
    assert err.value.field == "mapping"
    _, summary = import_capture([("walk.bvh", text)], library_id="as-named", mapping=HUMANOID_RIG)
    assert summary["steps_accepted"] >= 4


def test_a_frame_count_off_by_one_is_a_note_of_the_import(cmu_files):
    # the reader accepts it with a warning, which the CLI printed as Python's own and the HTTP answer left out
    text = cmu_text("35_01.bvh")
    frames = int(text.split("Frames:", 1)[1].split()[0])
    off = text.replace(f"Frames: {frames}", f"Frames: {frames + 1}", 1)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # none escapes
        prep = prepare_clips([("35_01.bvh", off)])
    assert any(n.startswith("35_01.bvh:") and f"declares {frames + 1} frames" in n for n in prep.notes), prep.notes


def test_unknown_rig_needs_a_mapping_and_a_mapping_overrides():
    names = {"hips": "Root", "hip": "{Side}Femur_", "knee": "{S}_Bone2", "ankle": "{S}_Bone3", "toe": "{S}_Bone4"}
    sk = leg_skeleton(names)
    with pytest.raises(CaptureError, match="mapping"):
        recognise_rig(sk)
    mapping = {f"{s}_{p}": names[p].format(**_side_words(s)) for s in FEET for p in ("hip", "knee", "ankle", "toe")}
    rig = recognise_rig(sk, mapping)
    assert rig["left_ankle"] == "L_Bone3" and rig["hips"] == "Root"
    # An explicit role wins over recognition.
    mb = leg_skeleton(CONVENTIONS["motionbuilder"])
    assert recognise_rig(mb, {"right_toe": "RightFoot".replace("Foot", "ToeBase")})["right_toe"] == "RightToeBase"
    with pytest.raises(CaptureError, match="not below"):
        recognise_rig(mb, {"left_toe": "LeftFoot"})
    moved = recognise_rig(mb, {"left_ankle": "LeftLeg", "left_knee": "LeftUpLeg", "left_hip": "Hips"})
    assert moved["left_ankle"] == "LeftLeg" and moved["left_hip"] == "Hips"
    with pytest.raises(CaptureError, match="no such joint"):
        recognise_rig(mb, {"left_ankle": "Nope"})
    # a hip above the thigh (an ancestor, not the knee's parent): the leg IK refused it later, with a traceback
    with pytest.raises(CaptureError, match="each the parent of the next") as info:
        recognise_rig(mb, {"left_hip": "Hips"})
    assert info.value.field == "mapping"
    with pytest.raises(CaptureError, match="unknown role"):
        recognise_rig(mb, {"left_elbow": "LeftLeg"})
    # hips that do not carry both legs (an import then failed as "no steady walking steps", the hips racing)
    assert recognise_rig(mb, {"hips": "Hips"})["hips"] == "Hips"
    for joint in ("LeftFoot", "LeftUpLeg"):
        with pytest.raises(CaptureError, match="is not above both hip joints") as info:
            recognise_rig(mb, {"hips": joint})
        assert info.value.field == "mapping"


def test_legs_no_unit_makes_a_persons_are_refused_naming_the_offsets():
    skeleton = leg_skeleton(CONVENTIONS["motionbuilder"])
    metres, _ = unit_scale(skeleton, None)
    for factor in (1e6, 1e-5):  # a leg offset typed 1e6 came out "no foot ever stands still"
        with pytest.raises(CaptureError, match="check the skeleton's offsets"):
            unit_scale(skeleton.scaled(factor), None)
    assert unit_scale(skeleton.scaled(100.0), None)[0] == pytest.approx(metres / 100.0)


def test_a_title_is_one_line_of_printable_text():
    from service.settings import title_problem

    assert title_problem("Ana's walk 🚶‍♀️ (Zürich, 2026)") is None  # emoji sequences and accents are text
    assert "U+0000, U+001B" in title_problem("a\x00b\x1b[31m")
    assert "U+202E" in title_problem("abc\u202edef")
    for odd in ("\u2028", "\u2029", "\u200f", "\u061c", "\ud800"):  # separators Python splits lines at, direction marks
        assert f"U+{ord(odd):04X}" in title_problem(f"a{odd}b"), odd
    assert "201 characters" in title_problem("t" * 201)


def test_a_joint_name_that_does_not_print_as_one_line_is_refused():
    # Imported as given, it was printed in the library's detail and by `stopy bvh info` (a title was refused).
    skeleton = leg_skeleton(CONVENTIONS["motionbuilder"])
    motion = Motion(skeleton, 60.0, np.zeros((60, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (60, skeleton.joint_count, 1)))
    text = write_bvh(motion)
    for odd in ("\x01", "\u202e", "\u2028"):
        with pytest.raises(CaptureError, match=f"U\\+{ord(odd):04X}.*joint name is one line"):
            prepare_clips([("walk.bvh", text.replace("LeftUpLeg", f"Left{odd}UpLeg"))])


def test_hips_farther_apart_than_a_leg_is_long_are_refused():
    skeleton = leg_skeleton(CONVENTIONS["motionbuilder"])
    rig = recognise_rig(skeleton)
    assert proportions_problem(skeleton, rig) is None
    hip = skeleton.index("LeftUpLeg")
    offsets = skeleton.offsets.copy()
    offsets[hip, 0] = 1e6  # one leg a long way to the side
    wide = Skeleton(skeleton.names, skeleton.parents, offsets, skeleton.channels, skeleton.end_sites)
    assert "check the skeleton's offsets" in proportions_problem(wide, rig)


def test_a_clip_at_a_frame_rate_no_capture_runs_at_says_so():
    # 0.0001 s frames were all cut as pose jumps ("only 0 usable frames"); a 7 fps walk found "no foot standing"
    from engine.procedural import TYPICAL_PARAMS, generate_step

    text = write_bvh(generate_step(TYPICAL_PARAMS, "left", 60.0)[0])
    frame_time = next(line for line in text.splitlines() if line.startswith("Frame Time:"))
    for seconds, fps in ((0.0001, "10000"), (1 / 7, "7")):
        odd = text.replace(frame_time, f"Frame Time: {seconds:.6f}")
        with pytest.raises(CaptureError, match=f"clip.bvh: {fps} frames a second .*read at 20 to 1000 fps"):
            import_capture([("clip.bvh", odd)], library_id="x")


def detected_strikes(name: str) -> dict[str, np.ndarray]:
    """Heel strikes the importer's contact stage finds in a CMU file, in the file's frame numbers."""
    prep = prepare_clips([(name, cmu_text(name))])
    _, m, start = prep.clips[0]
    pts = foot_points(m, prep.rig)
    return {f: detect_foot_contacts(*pts[f], m.fps, f).strikes + start for f in FEET}


def test_heel_strikes_agree_with_hand_annotations(cmu_files):
    tolerance = 3  # frames at 120 fps
    for path in cmu_files:
        ann = ANNOTATIONS["files"][path.name]
        det = detected_strikes(path.name)
        for foot in FEET:
            d = det[foot]
            for frame in ann[foot]:
                assert d.size and np.abs(d - frame).min() <= tolerance, (path.name, foot, frame, d.tolist())
            explained = list(ann[foot]) + list(ann["uncertain"][foot])
            for frame in d:
                near = min(abs(frame - a) for a in explained) if explained else 999
                limit = tolerance if min((abs(frame - a) for a in ann[foot]), default=999) <= tolerance else 10
                assert near <= limit, f"{path.name} {foot}: strike at {frame} not in the annotations {explained}"


def test_accepted_steps_measure_the_footprints_they_came_from(cmu_files):
    lib, summary = cmu_import(("35_01.bvh",))
    assert summary["steps_found"] >= 4 and summary["steps_accepted"] >= 4
    raw = scaled_motion(parse_bvh(cmu_text("35_01.bvh")), summary["scale_to_m"])
    raw, _ = symmetric_motion(raw, partner_map(raw.skeleton, lib.rig))
    raw = low_pass(raw, summary["smooth_hz"])  # the clip as the importer measured it
    raw_g = raw.global_positions()
    idx = rig_indices(raw.skeleton, lib.rig)
    h = lib.ankle_height
    for step in summary["accepted"]:
        k0, k3 = int(step["frames"][0]), int(step["frames"][-1])
        swing = step["swing_foot"]
        stance = "right" if swing == "left" else "left"
        sp, sy = footprint(raw_g[k0], idx, stance, h)
        lp, ly = footprint(raw_g[k3], idx, swing, h)
        expected = step_parameters(sp, sy, lp, ly, swing)
        assert np.allclose(list(step["params"].values()), expected, atol=1e-3), step
    lidx = rig_indices(lib.skeleton, lib.rig)
    for e in lib.examples:
        g = e.motion.global_positions()
        stance = "right" if e.foot == "left" else "left"
        sp, sy = footprint(g[0], lidx, stance, h)
        assert np.abs(sp).max() < 1e-6 and abs(sy) < 1e-6  # normalised: stance footprint at the origin, facing +Z
        lp, ly = footprint(g[-1], lidx, e.foot, h)
        measured = step_parameters(sp, sy, lp, ly, e.foot)
        assert np.allclose(measured[[0]], e.params[:1], atol=1e-6)
        if not e.name.endswith(".mirrored"):  # all four, as measured on the clip before normalising
            assert np.allclose(measured, summary_params(summary, e.name), atol=1e-3), e.name
    assert {e.foot for e in lib.examples} == {"left", "right"}
    assert summary["steps_merged"] + lib.examples.__len__() >= summary["steps_accepted"]


def test_low_pass_removes_jitter_and_keeps_the_motion():
    # a knee swinging 30 degrees at 1 Hz, with +-4 degrees of 40 Hz jitter, random quaternion signs and a
    # root jittering by 3 mm: filtered at 10 Hz the jitter is gone and the swing stays within half a degree
    fps, n = 120.0, 360
    t = np.arange(n) / fps
    sk = Skeleton(("Hips", "Knee"), [-1, 0], [[0, 0, 0], [0, -0.45, 0]])
    clean_angle = np.radians(30.0) * np.sin(2 * np.pi * t)
    jitter = np.radians(4.0) * np.where(np.arange(n) % 3 == 0, 1.0, -0.5)
    x = np.broadcast_to([1.0, 0.0, 0.0], (n, 3))
    rot = quat.identity((n, 2))
    rot[:, 1] = quat.from_axis_angle(x, clean_angle + jitter) * np.where(np.random.default_rng(1).random(n) < 0.5, -1.0, 1.0)[:, None]
    root = np.stack([np.zeros(n), 1.0 + 0.003 * np.where(np.arange(n) % 2, 1.0, -1.0), 1.3 * t], axis=1)
    noisy = Motion(sk, fps, root, rot)
    out = low_pass(noisy, 10.0)
    clean = quat.from_axis_angle(x, clean_angle)
    inner = slice(12, n - 12)  # away from the ends, where the filter pads
    assert np.degrees(quat.angle_between(out.rotations[inner, 1], clean[inner])).max() < 0.5
    speed = np.degrees(quat.angle_between(out.rotations[1:, 1], out.rotations[:-1, 1])) * fps
    assert speed.max() < 1.15 * np.degrees(2 * np.pi * np.radians(30.0))  # the swing's own peak speed, ~190 deg/s
    assert np.abs(out.root_positions[inner, 1] - 1.0).max() < 3e-4
    np.testing.assert_allclose(np.linalg.norm(out.rotations, axis=-1), 1.0)
    assert low_pass(noisy, 60.0) is noisy and low_pass(noisy, 0.0) is noisy  # at or near Nyquist, or off: as is


def test_imported_capture_is_low_passed_by_default(cmu_files):
    lib, summary = cmu_import(("35_01.bvh",))
    legs = list(rig_indices(lib.skeleton, lib.rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee", "ankle", "toe")]).values())
    assert summary["smooth_hz"] == 10.0
    assert max(e.motion.turn_speeds()[:, legs].max() for e in lib.examples) < 1000.0  # the raw clip: feet and toes to 5,009 deg/s
    raw = prepare_clips([("35_01.bvh", cmu_text("35_01.bvh"))], smooth_hz=0).clips[0][1]
    assert raw.turn_speeds()[:, legs].max() > 4000.0
    for bad in (float("nan"), 1e-9, 1.5):  # 1e-9 Hz made the filter's matrix singular
        with pytest.raises(CaptureError, match="smooth_hz"):
            prepare_clips([("35_01.bvh", cmu_text("35_01.bvh"))], smooth_hz=bad)
    too_high = prepare_clips([("35_01.bvh", cmu_text("35_01.bvh"))], smooth_hz=60.0)  # the clip is at 120 fps
    assert any("kept as captured: 60 Hz is not below 0.45 x its 120 fps" in n for n in too_high.notes)


def test_a_steady_step_is_kept_whatever_the_cutoff(cmu_files):
    # The take-off footprint is measured where that foot last stood flat: at the stance heel strike its heel is
    # up and its jittery toe turned it by 35 degrees, so one of 35_01's steps read as following an unsteady one
    # at 8, 10 and 12 Hz (kept as captured and at 6 or 15 Hz).
    # (the fifth step ends 75-83 ms before the clip does, its foot not yet at rest: refused, see below)
    for hz in (0.0, 8.0, 10.0, 12.0):
        accepted, reasons = prepare_and_find(hz)
        assert accepted == 4 and len(reasons) == 1, (hz, reasons)
        assert re.fullmatch(r"the clip ends (75|83) ms after its closing heel strike, before the right foot comes to "
                            r"rest: its end is not known", reasons[0]), reasons


def test_a_step_the_clip_ends_before_its_foot_comes_to_rest_is_refused_at_any_frame_rate(cmu_files):
    # 35_01 taken at every 4th frame (30 fps): its last step, cut short by the clip's end, lasted 0.47 s (0.55 at
    # 120 fps) and became the library's shortest, its clamped steps all 18 % quicker
    text = cmu_text("35_01.bvh")
    head, motion = text.split("MOTION", 1)
    lines = [line for line in motion.strip().splitlines()[2:] if line.strip()]
    quarter = lines[::4]
    slow = f"{head}MOTION\nFrames: {len(quarter)}\nFrame Time: {4 / 120}\n" + "\n".join(quarter) + "\n"
    steps = {}
    for name, clip in (("120", text), ("30", slow)):
        lib, _ = import_capture([(f"{name}.bvh", clip)], library_id=name)
        own = [e for e in lib.examples if not e.is_mirror_image]
        steps[name] = sorted(float(e.keytimes[-1] - e.keytimes[0]) for e in own)
    assert len(steps["30"]) == len(steps["120"]) == 2, steps
    np.testing.assert_allclose(steps["30"], steps["120"], atol=1 / 30)


def prepare_and_find(smooth_hz: float):
    """(steps accepted, rejection reasons) of 35_01 prepared with that cutoff."""
    from engine.segment import ankle_height_from_contacts, find_steps

    prep = prepare_clips([("35_01.bvh", cmu_text("35_01.bvh"))], smooth_hz=smooth_hz)
    name, m, offset = prep.clips[0]
    points = foot_points(m, prep.rig)
    contacts = {f: detect_foot_contacts(*points[f], m.fps, f) for f in FEET}
    steps = find_steps(name, m, prep.rig, contacts, ankle_height_from_contacts(points, contacts), None, offset)
    return sum(s.reason is None for s in steps), [s.reason for s in steps if s.reason is not None]


def test_stylised_and_uneven_clips_hold_no_steady_steps_and_say_why(cmu_files):
    with pytest.raises(CaptureError) as stylised:
        import_capture([(n, cmu_text(n)) for n in ("131_01.bvh", "131_02.bvh")], library_id="x")
    message = str(stylised.value)
    assert "no steady walking steps" in message and "turning on the spot" in message and "lands twice" in message
    with pytest.raises(CaptureError, match="both feet are off the ground|hips speed up"):
        import_capture([("03_01.bvh", cmu_text("03_01.bvh"))], library_id="x")


def test_mirrors_are_exact_on_the_symmetrised_skeleton(cmu_files):
    from engine.importer import _mirrors

    from service.commands.library import summary as info

    lib, summary = cmu_import(("35_01.bvh",))
    own = [e for e in lib.examples if not e.is_mirror_image]
    # `stopy library info` counts them as the import reported them (it said "0 mirrored")
    assert info(lib)["mirrored_example_count"] == len(summary["mirrored"]) > 0
    assert info(lib)["own_example_count"] == len(own) == len(lib.examples) - len(summary["mirrored"])
    lefts = [e for e in own if e.foot == "left"]
    full = [Example(e.name, e.foot, np.array(summary_params(summary, e.name)), e.keytimes, e.motion) for e in lefts]
    mirrored = _mirrors(full, lib.rig, lib.ankle_height, partner_map(lib.skeleton, lib.rig))
    assert mirrored and all(m.foot == "right" for m in mirrored)
    for m, e in zip(mirrored, full):
        assert np.allclose(m.params[:3], e.params[:3], atol=1e-3) and abs(m.params[3] - e.params[3]) < 0.2


def summary_params(summary: dict, name: str) -> list[float]:
    return list(next(s for s in summary["accepted"] if s["name"] == name)["params"].values())


COURSES = sorted((ROOT / "examples").glob("*.json"))


@pytest.mark.skipif(not COURSES, reason="no example courses")
def test_imported_library_walks_the_example_courses_on_their_footprints(cmu_files):
    from engine.walk import synthesize_walk

    lib, _ = cmu_import(("35_01.bvh",))
    spec = {p.name: p for p in lib.parameters}
    lidx = rig_indices(lib.skeleton, lib.rig)
    for path in COURSES:
        course = json.loads(path.read_text())
        walk = synthesize_walk(lib, course["footsteps"], fps=course.get("fps", 60), foot_locking=True,
                               terrain=course.get("terrain"))
        prints = walk.metrics["footprints"]
        flat = [f for f in prints if f["flat_frames"] > 0]
        assert len(flat) >= 0.8 * (len(prints) - 2), path.name
        for f in flat:  # the standing ankle's ground point on its footprint
            assert f["horizontal_max_m"] <= 0.01, (path.name, f)
            assert f["skate_m"] <= 0.005, (path.name, f)
            assert f["vertical_max_m"] is None or f["vertical_max_m"] <= 0.01, (path.name, f)
        # Independently of the walk's own bookkeeping: in the first half of every step the stance foot
        # stands flat (imported steps hold it until the heel rises), its ankle over its footprint.
        g = walk.motion.global_positions()
        for step in walk.steps:
            fs = course["footsteps"][step["footstep"] - 1]
            a, b = step["start_frame"], step["end_frame"]
            ankle = g[a : a + max(1, (b - a + 1) // 2), lidx[f"{fs['foot']}_ankle"]]
            off = np.linalg.norm(ankle[:, [0, 2]] - np.asarray(fs["position"], dtype=float)[[0, 2]], axis=1)
            assert off.max() <= 0.01, (path.name, step["footstep"], off.max())
        for step in walk.steps:  # outside the narrow imported domain: clamped and flagged, not refused
            outside = any(not spec[n].min - 1e-9 <= step["requested"][n] <= spec[n].max + 1e-9 for n in spec)
            assert step["clamped"] == outside, (path.name, step)
            assert all(spec[n].min - 1e-9 <= step["params"][n] <= spec[n].max + 1e-9 for n in spec)


def test_imported_library_walks_terrain_without_leg_snaps(cmu_files):
    # 35_01 holds level steps of 0.71-0.73 m only: on stones and stairs every step is clamped and the locking
    # does the rest. Consecutive clamped steps can differ in pace (one double support a frame long), and the
    # landings are 10-20 cm off the blend's: the hips and knees used to turn at 1,059 and 1,780 deg/s.
    from engine.walk import synthesize_walk

    lib, _ = cmu_import(("35_01.bvh",))
    legs = list(rig_indices(lib.skeleton, lib.rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee")]).values())
    for name, bound in (("stones", 700.0), ("stairs", 1200.0)):
        course = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        walk = synthesize_walk(lib, course["footsteps"], fps=60, terrain=course.get("terrain"))
        fastest = walk.motion.turn_speeds()[:, legs].max()
        assert fastest <= bound, (name, fastest)


def test_imported_landing_heels_do_not_slide_where_footprints_lie_wider_than_the_capture(cmu_files):
    # 35_01's feet land about 0.1 m apart, and its steps end with the foot standing flat, 0.1 s or so after the heel
    # is down: the landing's move onto footprints farther apart went on with the heel on the floor (27-64 mm)
    from engine.feet import library_legs
    from engine.walk import synthesize_walk
    from walk_support import crossing_over, landing_slides

    lib, _ = cmu_import(("35_01.bvh",))
    for width, fps in ((0.15, 60), (0.25, 60), (0.25, 120)):
        walk = synthesize_walk(lib, crossing_over(-width / 2, 10, step_m=0.72), fps=fps)
        slides = landing_slides(walk, library_legs(lib))
        assert slides.max() < 0.01, (width, fps, slides)


def test_a_library_that_does_not_vary_the_width_keeps_the_pelvis_between_the_feet(cmu_files):
    # 35_01's steps land 7.5 cm apart across the way; placed on footprints in one line or 0.25 m apart, the pelvis
    # went over each standing foot in turn (11.3 and 19.1 cm from side to side, 4.1 at 0.10 m): now it is carried
    # across toward the footprints as where the default library's width is clamped
    from engine.walk import WalkSynthesizer, synthesize_walk
    from walk_support import crossing_over, pelvis_sway

    lib, _ = cmu_import(("35_01.bvh",))
    for width in (0.0, 0.25):
        footsteps = crossing_over(-width / 2, 12, step_m=0.72)
        walk = synthesize_walk(lib, footsteps, fps=60)
        assert pelvis_sway(walk) < 0.06, (width, pelvis_sway(walk))
        assert walk.metrics["footprint_horizontal_max_m"] < 0.001
        live = WalkSynthesizer(lib, fps=60)  # footstep by footstep: the same frames
        for footstep in footsteps:
            live.add(footstep)
        np.testing.assert_allclose(live.walk().motion.rotations, walk.motion.rotations, atol=1e-9)


def test_imported_library_climbs_tight_stairs_without_knee_snaps_at_joins(cmu_files):
    # 35_01's steps start as the stance foot settles, 1-59 ms before the other foot's toes leave: the
    # trailing foot's roll-off (drawing its toes out of the riser, letting go of the depth it stood in) came in
    # a frame, and its knee snapped at every join, 1,380-2,242 deg/s at 60 fps and twice that at 120
    from engine.walk import synthesize_walk
    from walk_support import stairs_course

    lib, _ = cmu_import(("35_01.bvh",))
    legs = list(rig_indices(lib.skeleton, lib.rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee")]).values())
    for tread, riser in ((0.28, 0.17), (0.32, 0.2)):
        footsteps, terrain = stairs_course(tread, riser, 10)
        for fps in (60, 120):
            walk = synthesize_walk(lib, footsteps, fps=fps, terrain=terrain)
            fastest = walk.motion.turn_speeds()[:, legs].max()
            assert fastest <= 800.0, (tread, riser, fps, fastest)


def test_imported_landings_onto_higher_footprints_come_down_without_hovering(cmu_files):
    # 35_01's steps are level: the lock raises each landing onto a higher footprint (the platform, the stairs), and
    # the swing lift, smoothed over a window, lagged its falling need: the foot hovered 4.5-8.6 cm over where it
    # lands, then came down at 1.8-3.6 m/s in the last frames
    from engine.feet import library_legs
    from engine.walk import synthesize_walk
    from walk_support import rising_landings

    lib, _ = cmu_import(("35_01.bvh",))
    for name in ("platform", "stairs", "stones"):
        course = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        for fps in (60, 120):
            walk = synthesize_walk(lib, course["footsteps"], fps=fps, terrain=course["terrain"])
            landings = rising_landings(walk, library_legs(lib))
            assert len(landings) and landings[:, 0].max() < 0.03 and landings[:, 1].max() < 1.6, (name, fps, landings)


def motion_text(motion: Motion) -> str:
    return write_bvh(motion)


def hop_motion(base: Motion) -> Motion:
    """A standing pose whose root bounces 12 cm every 0.6 s while drifting forward: both feet leave together."""
    stand = base[150:151]
    t = np.arange(360) / base.fps
    phase = (t % 0.6) / 0.6
    lift = np.where(phase < 0.5, 0.0, np.sin((phase - 0.5) * 2 * np.pi) * 12 / 5.644)
    root = np.repeat(stand.root_positions, 360, 0) + np.stack([0 * t, lift, t * 3], 1)
    return Motion(base.skeleton, base.fps, root, np.repeat(stand.rotations, 360, 0))


def test_refusals_say_why(cmu_files):
    base = parse_bvh(cmu_text("35_01.bvh"))
    with pytest.raises(CaptureError, match="frame"):
        import_capture([("two.bvh", motion_text(base[100:102]))], library_id="x")
    tpose = Motion(base.skeleton, base.fps, np.repeat(base.root_positions[:1], 240, 0), np.repeat(base.rotations[:1], 240, 0))
    with pytest.raises(CaptureError, match="not walking|no steady|heel strikes"):
        import_capture([("tpose.bvh", motion_text(tpose))], library_id="x")
    with pytest.raises(CaptureError, match="hop|jump"):
        import_capture([("hop.bvh", motion_text(hop_motion(base)))], library_id="x")
    renamed = cmu_text("35_01.bvh").replace("Left", "Port").replace("Right", "Starboard")
    with pytest.raises(CaptureError, match="cannot recognise the rig"):
        import_capture([("odd.bvh", renamed)], library_id="x")
    with pytest.raises(CaptureError, match="not a readable BVH"):
        import_capture([("bad.bvh", "HIERARCHY\nROOT Hips\n{\n")], library_id="x")
    with pytest.raises(CaptureError, match="legs are 16.3 m long"):
        import_capture([("inch.bvh", cmu_text("35_01.bvh"))], library_id="x", scale=1.0)
    _, given = import_capture([("given.bvh", cmu_text("35_01.bvh"))], library_id="x", scale=0.0254 / 0.45)
    assert "as given" in given["unit"] and given["steps_accepted"] >= 4
    with pytest.raises(CaptureError, match="another skeleton"):
        import_capture([("a.bvh", cmu_text("35_01.bvh")), ("b.bvh", cmu_text("131_01.bvh"))], library_id="x")


def run_cli(args, env_dir: Path):
    """`stopy import ...` as a real process."""
    env = {"STOPY_LIBRARY_DIR": str(env_dir / "libs"), "STOPY_CACHE_DIR": str(env_dir / "cache"), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "service.cli", "import", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_import_refuses_the_built_in_id(tmp_path, monkeypatch, capsys):
    from service.cli import main

    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    assert main(["import", str(tmp_path / "any.bvh"), "--id", "default"]) == 2
    assert "built-in" in capsys.readouterr().err and not (tmp_path / "libs").exists()
    (tmp_path / "any.bvh").write_text("HIERARCHY\n")
    (tmp_path / "libs" / "mine").mkdir(parents=True)
    for other_case, twin in (("DEFAULT", "default"), ("MINE", "mine")):  # one folder where case is not told apart
        assert main(["import", str(tmp_path / "any.bvh"), "--id", other_case]) == 2
        assert f"differs from '{twin}' only in case" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "libs").iterdir()) == ["mine"]
    # a file or a broken link where the library's folder would go is said, and left (--replace would have removed it)
    (tmp_path / "libs" / "notes").write_text("mine")
    (tmp_path / "libs" / "dang").symlink_to(tmp_path / "gone")
    for name, says in (("notes", "a file named 'notes'"), ("dang", "a broken link named 'dang'")):
        assert main(["import", str(tmp_path / "any.bvh"), "--id", name, "--replace"]) == 2
        assert says in capsys.readouterr().err
    assert (tmp_path / "libs" / "notes").read_text() == "mine" and (tmp_path / "libs" / "dang").is_symlink()


def test_a_cache_that_cannot_be_written_is_a_warning_and_the_import_and_walk_go_on(default_library, tmp_path,
                                                                                    monkeypatch, capsys):
    # a full or read-only cache folder was a traceback (OSError: No space left on device) and no library
    import errno

    import engine.library
    from engine.walk import synthesize_walk
    from service.cli import main
    from service_support import straight_course

    def full(path, **arrays):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    clip = tmp_path / "walk.bvh"
    clip.write_text(write_bvh(synthesize_walk(default_library, straight_course(12), fps=60).motion))
    course = tmp_path / "course.json"
    course.write_text(json.dumps({"footsteps": straight_course(5)}))
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(engine.library, "save_npz", full)
    for args in (["import", str(clip), "--id", "mine"], ["walk", str(course), "-o", str(tmp_path / "w.json"), "--library", "mine"]):
        assert main(args) == 0, capsys.readouterr().err
        err = capsys.readouterr().err
        assert f"stopy {args[0]}: warning: the interpolator cache" in err and "No space left on device" in err, err
        assert "Traceback" not in err and "library.py" not in err, err
    assert json.loads((tmp_path / "w.json").read_text())["frame_count"] > 100


def test_cli_import_names_a_library_folder_it_cannot_write_into(cmu_files, tmp_path, monkeypatch, capsys):
    # a file as STOPY_LIBRARY_DIR was "library 'x' already exists in ...", a folder no one can write into (under a
    # file, or /proc) a traceback
    from service.cli import main

    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    plain = tmp_path / "plain.txt"
    plain.write_text("not a folder")
    for library_dir, needle in ((plain, "is not a folder"), (plain / "libs", "cannot write into the library folder")):
        monkeypatch.setenv("STOPY_LIBRARY_DIR", str(library_dir))
        assert main(["import", str(CMU_DIR / "35_01.bvh"), "--id", "x"]) == 2
        err = capsys.readouterr().err
        assert needle in err and "STOPY_LIBRARY_DIR" in err and "Traceback" not in err, err
    assert plain.read_text() == "not a folder"


def test_cli_import_refuses_bad_input_with_exit_2_and_writes_nothing(cmu_files, tmp_path, monkeypatch, capsys):
    from service.cli import main

    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    two = tmp_path / "two.bvh"
    two.write_text(motion_text(parse_bvh(cmu_text("35_01.bvh"))[100:102]))
    odd = tmp_path / "odd.bvh"
    odd.write_text(cmu_text("35_01.bvh").replace("Left", "Port").replace("Right", "Starboard"))
    tpose = tmp_path / "tpose.bvh"
    base = parse_bvh(cmu_text("35_01.bvh"))
    tpose.write_text(motion_text(Motion(base.skeleton, base.fps, np.repeat(base.root_positions[:1], 240, 0),
                                        np.repeat(base.rotations[:1], 240, 0))))
    hop = tmp_path / "hop.bvh"
    hop.write_text(motion_text(hop_motion(base)))
    brace = tmp_path / "brace.bvh"
    brace.write_text(cmu_text("35_01.bvh").replace("JOINT LHipJoint", "JOINT LHip}Joint"))
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    for args, needle in (([str(two), "--id", "two"], "frame"), ([str(odd), "--id", "odd"], "mapping"),
                         ([str(hop), "--id", "hop"], "jump"),
                         ([str(tpose), "--id", "still"], "heel strikes"),
                         ([str(CMU_DIR / "131_01.bvh"), "--id", "styl"], "turning on the spot"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--map", "{bad"], "--map"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--smooth-hz", "-1"], "smooth_hz"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--smooth-hz", "1e308"], "smooth_hz"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--map", f"@{deep}"], "nested too deeply"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--map", '{"left_hip": "LHipJoint"}'], "parent"),
                         ([str(brace), "--id", "x"], "brace"),
                         ([str(tmp_path / "missing.bvh"), "--id", "x"], "cannot read"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "nl\n"], "library id"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "../up"], "library id"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "_under"], "the first a letter or digit"),
                         ([str(CMU_DIR / "35_01.bvh"), str(CMU_DIR / "35_01.bvh"), "--id", "x"], "given twice")):
        assert main(["import", *args]) == 2
        out, err = capsys.readouterr()
        assert needle in err and out == "", (args, err)
        assert not (tmp_path / "libs").exists() or not any((tmp_path / "libs").iterdir())


def test_cli_import_writes_a_loadable_library_that_a_running_service_serves(cmu_files, tmp_path, monkeypatch, capsys,
                                                                            default_library):
    from fastapi.testclient import TestClient

    from service_support import make_app, make_settings, straight_course

    settings = make_settings(tmp_path, library_dir=tmp_path / "libs", cache_dir=tmp_path / "cache")
    with TestClient(make_app(settings, default_library)) as client:  # started before the import
        assert client.get("/v1/libraries/walk35").status_code == 404
        r = run_cli([str(CMU_DIR / "35_01.bvh"), "--id", "walk35"], tmp_path)
        assert r.returncode == 0, r.stderr
        assert "steps found" in r.stdout and "accepted" in r.stdout
        assert [p.name for p in (tmp_path / "libs").iterdir()] == ["walk35"]
        lib = Library.load(tmp_path / "libs" / "walk35", cache_dir=tmp_path / "cache")
        assert {e.foot for e in lib.examples} == {"left", "right"}
        assert json.loads((tmp_path / "libs" / "walk35" / "import_summary.json").read_text())["steps_accepted"] >= 4
        served = client.get("/v1/libraries/walk35")  # no restart
        assert served.status_code == 200 and served.json()["example_count"] == len(lib.examples)
        walk = client.post("/v1/libraries/walk35/walk", json={"footsteps": straight_course(5, stride_m=0.72)})
        assert walk.status_code == 200, walk.text
        from service.cli import main

        monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
        monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
        assert main(["import", str(CMU_DIR / "35_01.bvh"), "--id", "walk35"]) == 2
        assert "already exists" in capsys.readouterr().err
        # the replacement from an exporter writing a legacy code page: a Latin-1 joint name kept as it reads
        latin = tmp_path / "35_01.bvh"
        latin.write_bytes(cmu_text("35_01.bvh").replace("LowerBack", "UnterRücken").encode("latin-1"))
        assert main(["import", str(latin), "--id", "walk35", "--replace"]) == 0
        assert [p.name for p in (tmp_path / "libs").iterdir()] == ["walk35"]  # no temporary folders left
        replaced = client.get("/v1/libraries/walk35")  # the replacement, reloaded
        assert replaced.status_code == 200 and "UnterRücken" in [j["name"] for j in replaced.json()["skeleton"]["joints"]]


def test_a_library_folder_written_without_replace_never_replaces_one_that_appeared_meanwhile(tmp_path):
    # `stopy import` checked for the id before the import and then swapped in its folder whatever was there by
    # then: a library the server (or another import) published meanwhile was deleted.
    from service.commands.output import write_folder

    target = tmp_path / "libs" / "racex"

    def fill(folder):
        (folder / "library.json").write_text("mine")
        target.mkdir(parents=True)  # another process publishes the same id while this one builds
        (target / "library.json").write_text("theirs")

    with pytest.raises(FileExistsError):
        write_folder(target, fill, replace=False)
    assert (target / "library.json").read_text() == "theirs"
    assert [p.name for p in target.parent.iterdir()] == ["racex"]  # the staged folder is gone
    write_folder(tmp_path / "libs" / "fresh", lambda folder: (folder / "library.json").write_text("new"), replace=False)
    assert (tmp_path / "libs" / "fresh" / "library.json").read_text() == "new"
    # replacing a plain file in the way left it behind as '.afile.old.<pid>'
    (tmp_path / "libs" / "afile").write_text("not a library")
    write_folder(tmp_path / "libs" / "afile", lambda folder: (folder / "library.json").write_text("new"))
    assert sorted(p.name for p in (tmp_path / "libs").iterdir()) == ["afile", "fresh", "racex"]


def test_a_library_folder_replaced_is_never_missing_even_to_a_crash(tmp_path, monkeypatch):
    # The replace was two renames (the old folder away, the new one in): a crash between them left the library
    # under a hidden '.<id>.old.<pid>' only, served by nothing, and a server said 404 for it in between.
    from service.commands import output

    target = tmp_path / "libs" / "swap"
    output.write_folder(target, lambda folder: (folder / "library.json").write_text("old"))

    def crash(*args):
        raise OSError("killed at a rename")  # as if the process had stopped there
    monkeypatch.setattr(output.os, "rename", crash)
    output.write_folder(target, lambda folder: (folder / "library.json").write_text("new"))
    assert (target / "library.json").read_text() == "new"
    assert [p.name for p in target.parent.iterdir()] == ["swap"]  # the old one gone with the staged folder
    (target.parent / "afile").write_text("not a library")  # a file in the way is swapped out and removed too
    output.write_folder(target.parent / "afile", lambda folder: (folder / "library.json").write_text("new"))
    assert sorted(p.name for p in target.parent.iterdir()) == ["afile", "swap"]


def test_renamed_rig_imports_the_same_steps(cmu_files):
    """Suffix-style names (Foot_l / Foot_r) and a Mixamo prefix: same rig roles, same steps, mirrors still exact."""
    import re

    _, reference = cmu_import(("35_01.bvh",))
    text = cmu_text("35_01.bvh")
    suffixed = re.sub(r"(ROOT|JOINT) Right(\S+)", r"\1 \2_r", re.sub(r"(ROOT|JOINT) Left(\S+)", r"\1 \2_l", text))
    prefixed = re.sub(r"(ROOT|JOINT) (\S+)", r"\1 mixamorig:\2", text)
    for variant, ankle in ((suffixed, "Foot_l"), (prefixed, "mixamorig:LeftFoot")):
        lib, summary = import_capture([("renamed.bvh", variant)], library_id="renamed")
        assert summary["rig"]["left_ankle"] == ankle
        assert len(summary["mirrored"]) == len(reference["mirrored"])
        got = [list(s["params"].values()) for s in summary["accepted"]]
        want = [list(s["params"].values()) for s in reference["accepted"]]
        assert np.allclose(got, want, atol=1e-9)


def test_contacts_hold_at_lower_frame_rates(cmu_files):
    """Thresholds are in metres and seconds: the same strikes at 60 and 30 fps (within one frame there)."""
    base = parse_bvh(cmu_text("35_01.bvh"))[1:]  # without the rest pose in frame 0
    ann = ANNOTATIONS["files"]["35_01.bvh"]
    for fps in (60, 30):
        _, summary = import_capture([("r.bvh", motion_text(base.resample(fps)))], library_id="r")
        ratio = 120 / fps
        for foot in FEET:
            got = (np.array(summary["clips"][0]["heel_strikes"][foot]) + 1 / ratio) * ratio  # back to file frames
            for frame in ann[foot]:
                assert np.abs(got - frame).min() <= ratio + 3, (fps, foot, frame, got)
        assert summary["steps_accepted"] >= 4


def synthetic_foot(fps: float, rng: np.random.Generator, noise_m: float):
    """A foot stepping 0.7 m every 1.1 s over ground rising and falling by up to 0.2 m, with tracking noise.

    Returns ankle (F, 3), toe tip (F, 3) and the true strike frames."""
    stance_s, swing_s = 0.7, 0.4
    grounds = np.array([0.0, 0.12, -0.08, 0.2, 0.05, 0.05])
    frames, ankle, strikes = 0, [], []
    for i, g in enumerate(grounds):
        n = int(round(stance_s * fps))
        ankle.append(np.tile([0.0, g + 0.08, 0.7 * i], (n, 1)))
        frames += n
        if i + 1 < len(grounds):
            m = int(round(swing_s * fps))
            s = (np.arange(1, m + 1) / (m + 1))
            ease = s * s * (3 - 2 * s)
            y = g + 0.08 + (grounds[i + 1] - g) * ease + 0.12 * np.sin(np.pi * s)
            ankle.append(np.stack([0 * s, y, 0.7 * (i + ease)], axis=1))
            frames += m
            strikes.append(frames)
    ankle = np.concatenate(ankle)
    toe = ankle + np.array([0.0, -0.07, 0.15])
    noise = rng.normal(0.0, noise_m, (2,) + ankle.shape)
    return ankle + noise[0], toe + noise[1], np.array(strikes)


@pytest.mark.parametrize("fps", [120, 60, 30])
def test_contacts_on_noisy_capture_over_uneven_ground(fps):
    rng = np.random.default_rng(7)
    ankle, toe, truth = synthetic_foot(fps, rng, noise_m=0.003)
    c = detect_foot_contacts(ankle, toe, fps)
    assert len(c.strikes) == len(truth)  # no noise-made contacts, none lost on the high or low ground
    assert np.abs(c.strikes - truth).max() <= max(2, round(0.02 * fps))
    assert len(c.toe_offs) == len(truth)


def test_a_capture_walked_on_straight_footprints_keeps_its_head_still(cmu_files):
    # 35_01's performer keeps the head turned ~10 deg to one side and the feet toe out 6.5 deg. Its mirrored steps
    # had the head turned to the other side, and each step's body was placed on a standing foot turned 6.5 deg off
    # the way: on footprints straight ahead the head swung 30 deg from side to side at every step, the pelvis 15.
    from engine.walk import synthesize_walk

    library, _ = cmu_import(("35_01.bvh",))
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 0.7 * i],
              "yaw_deg": 0.0} for i in range(12)]
    walk = synthesize_walk(library, steps, fps=60)
    frames = slice(walk.steps[2]["start_frame"], walk.steps[-2]["end_frame"])
    rotations = walk.motion.global_transforms()[0][frames]
    swing = {name: np.degrees(np.ptp(quat.yaw_of(rotations[:, library.skeleton.index(name)])))
             for name in ("Head", library.rig["hips"])}
    assert swing["Head"] <= 12.0 and swing[library.rig["hips"]] <= 8.0, swing


def test_a_captures_arms_swing_on_through_the_joins_of_its_steps(cmu_files):
    # Joined in place by the offset smoothing but not in speed: where two steps of 35_01 met, an arm's turning
    # speed jumped by a median 55-65 deg/s in one frame at 120 fps (109 at most), against 45 inside a step.
    from engine.walk import synthesize_walk

    library, _ = cmu_import(("35_01.bvh",))
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 0.7 * i],
              "yaw_deg": 0.0} for i in range(12)]
    walk = synthesize_walk(library, steps, fps=120)
    for arm in ("LeftArm", "RightArm"):
        q = walk.motion.rotations[:, library.skeleton.index(arm)]
        spin = np.degrees(quat.to_scaled_axis(quat.mul(q[1:], quat.inv(q[:-1])))) * walk.motion.fps  # frame t -> t+1
        jump = np.linalg.norm(np.diff(spin, axis=0), axis=-1)  # around frame t+1
        joins = np.array([s["start_frame"] for s in walk.steps[1:]])
        at_joins = np.concatenate([jump[joins - 2], jump[joins - 1]])
        assert at_joins.max() <= 60.0, (arm, np.round(at_joins))
