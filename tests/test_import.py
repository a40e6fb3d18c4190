"""Capture import: rig recognition, contacts against hand annotations, steps, refusals, the `stopy import` CLI."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CMU_DIR, ROOT
from engine import quat
from engine.bvh import parse_bvh, write_bvh
from engine.capture import (CaptureError, recognise_rig, scaled_motion, symmetric_motion, trim_glitches, unit_scale,
                            with_toe_joints)
from engine.contacts import detect_foot_contacts
from engine.gait import FEET, footprint, rig_indices, step_parameters
from engine.importer import import_capture
from engine.library import Library
from engine.motion import Motion
from engine.segment import foot_points
from engine.skeleton import Skeleton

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
    assert recognise_rig(mb, {"left_toe": "LeftFoot"})["left_toe"] == "LeftFoot"
    with pytest.raises(CaptureError, match="no such joint"):
        recognise_rig(mb, {"left_ankle": "Nope"})
    with pytest.raises(CaptureError, match="unknown role"):
        recognise_rig(mb, {"left_elbow": "LeftLeg"})


def detected_strikes(name: str) -> dict[str, np.ndarray]:
    """Heel strikes the importer's contact stage finds in a CMU file, in the file's frame numbers."""
    m = parse_bvh(cmu_text(name))
    rig = recognise_rig(m.skeleton)
    m, rig, _ = with_toe_joints(scaled_motion(m, unit_scale(m.skeleton, None)[0]), rig)
    m, start, _ = trim_glitches(m)
    pts = foot_points(m, rig)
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
    raw, _ = symmetric_motion(scaled_motion(parse_bvh(cmu_text("35_01.bvh")), summary["scale_to_m"]))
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
    assert {e.foot for e in lib.examples} == {"left", "right"}
    assert summary["steps_merged"] + lib.examples.__len__() >= summary["steps_accepted"]


def test_stylised_clips_are_mostly_rejected_with_reasons_and_the_missing_side_mirrored(cmu_files):
    lib, summary = cmu_import(("131_01.bvh", "131_02.bvh"))
    assert summary["steps_found"] >= 15
    assert len(summary["steps_rejected"]) >= 12
    reasons = " ".join(s["reason"] for s in summary["steps_rejected"])
    assert "turning on the spot" in reasons and "lands twice" in reasons
    assert {e.foot for e in lib.examples} == {"left", "right"}
    if summary["mirrored"]:
        m = next(e for e in lib.examples if e.name in summary["mirrored"])
        orig = next(e for e in lib.examples if e.name == m.name.removesuffix(".mirrored"))
        assert m.foot != orig.foot and abs(m.params[0] - orig.params[0]) < 0.03


def motion_text(motion: Motion) -> str:
    return write_bvh(motion)


def test_refusals_say_why(cmu_files):
    base = parse_bvh(cmu_text("35_01.bvh"))
    with pytest.raises(CaptureError, match="frame"):
        import_capture([("two.bvh", motion_text(base[100:102]))], library_id="x")
    tpose = Motion(base.skeleton, base.fps, np.repeat(base.root_positions[:1], 240, 0), np.repeat(base.rotations[:1], 240, 0))
    with pytest.raises(CaptureError, match="not walking|no steady|heel strikes"):
        import_capture([("tpose.bvh", motion_text(tpose))], library_id="x")
    # A hop: a standing pose whose root bounces 12 cm three times, both feet leaving the ground together.
    stand = base[150:151]
    t = np.arange(360) / base.fps
    phase = (t % 0.6) / 0.6
    lift = np.where(phase < 0.5, 0.0, np.sin((phase - 0.5) * 2 * np.pi) * 12 / 5.644)
    root = np.repeat(stand.root_positions, 360, 0) + np.stack([0 * t, lift, t * 3], 1)
    hop = Motion(base.skeleton, base.fps, root, np.repeat(stand.rotations, 360, 0))
    with pytest.raises(CaptureError, match="hop|no steady"):
        import_capture([("hop.bvh", motion_text(hop))], library_id="x")
    renamed = cmu_text("35_01.bvh").replace("Left", "Port").replace("Right", "Starboard")
    with pytest.raises(CaptureError, match="cannot recognise the rig"):
        import_capture([("odd.bvh", renamed)], library_id="x")
    with pytest.raises(CaptureError, match="not a readable BVH"):
        import_capture([("bad.bvh", "HIERARCHY\nROOT Hips\n{\n")], library_id="x")
    with pytest.raises(CaptureError, match="another skeleton"):
        import_capture([("a.bvh", cmu_text("35_01.bvh")), ("b.bvh", cmu_text("131_01.bvh"))], library_id="x")


def run_cli(args, env_dir: Path):
    env = {"STOPY_LIBRARY_DIR": str(env_dir / "libs"), "STOPY_CACHE_DIR": str(env_dir / "cache"), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "service.cli", "import", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_import_writes_a_loadable_library_and_refuses_bad_input(cmu_files, tmp_path):
    hop_dir = tmp_path / "in"
    hop_dir.mkdir()
    two = hop_dir / "two.bvh"
    two.write_text(motion_text(parse_bvh(cmu_text("35_01.bvh"))[100:102]))
    odd = hop_dir / "odd.bvh"
    odd.write_text(cmu_text("35_01.bvh").replace("Left", "Port").replace("Right", "Starboard"))
    for args, needle in (([str(two), "--id", "two"], "frame"), ([str(odd), "--id", "odd"], "mapping"),
                         ([str(CMU_DIR / "03_01.bvh"), "--id", "rough"], "no steady walking"),
                         ([str(CMU_DIR / "35_01.bvh"), "--id", "x", "--map", "{bad"], "--map")):
        r = run_cli(args, tmp_path)
        assert r.returncode == 2, r.stderr
        assert needle in r.stderr and r.stdout == ""
        assert not (tmp_path / "libs").exists() or not any((tmp_path / "libs").iterdir())
    r = run_cli([str(CMU_DIR / "35_01.bvh"), "--id", "walk35"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "steps found" in r.stdout and "accepted" in r.stdout
    assert [p.name for p in (tmp_path / "libs").iterdir()] == ["walk35"]
    lib = Library.load(tmp_path / "libs" / "walk35", cache_dir=tmp_path / "cache")
    assert {e.foot for e in lib.examples} == {"left", "right"}
    again = run_cli([str(CMU_DIR / "35_01.bvh"), "--id", "walk35"], tmp_path)
    assert again.returncode == 2 and "already exists" in again.stderr
