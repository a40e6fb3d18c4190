"""The built-in `default` library: held-out interpolation error against the generator's true steps, plausibility of
every example and of interpolated steps (planted as a walk plants them), mirroring, and the BVH export read back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.bvh import read_bvh
from engine import quat
from engine.gait import measure_step
from engine.humanoid import BALL_POINT, HEEL_POINT
from engine.library import Library, mirror_motion
from engine.steps import planted_step
from engine.procedural import (
    ANKLE_HEIGHT,
    DEFAULT_GRID,
    FOOT_FLAT,
    HEEL_OFF,
    HUMANOID_FLAT_FOOT,
    HUMANOID_RIG,
    interpolation_error,
    step_checks,
)
from service import cli
from service.commands import walk as walk_command

NAMES = tuple(DEFAULT_GRID)  # the built-in domain: forward, lateral, rise, turn
LO = np.array([min(DEFAULT_GRID[n]) for n in NAMES])
HI = np.array([max(DEFAULT_GRID[n]) for n in NAMES])
PLANTED_MAX_DRIFT = 0.001  # required bounds: stance ankle drift over the flat phase, foot below its ground
PLANTED_MAX_PENETRATION = 0.001
FLAT_TOLERANCE_M = 0.002  # a stance foot is flat while its heel and ball are this close to the ground
HELD_OUT = LO + (HI - LO) * np.random.default_rng(2026).random((30, 4))  # inside the domain, off the grid
INTERPOLATED = np.concatenate([HELD_OUT, LO + (HI - LO) * np.random.default_rng(4).random((30, 4))])


def test_library_covers_the_domain_on_its_grid(default_library):
    lib = default_library
    assert lib.id == "default"
    assert [p.name for p in lib.parameters] == list(NAMES)
    for spec, lo, hi in zip(lib.parameters, LO, HI):
        assert spec.min <= lo and spec.max >= hi
    own = [e for e in lib.examples if e.mirror_of is None]
    assert len(own) == np.prod([len(v) for v in DEFAULT_GRID.values()])
    assert {e.foot for e in lib.examples} == {"left", "right"}
    assert lib.interpolation["max_error_after"] <= lib.interpolation["max_error_before"]


def test_held_out_blends_are_within_2cm_rms_of_the_true_steps(default_library, record_property):
    errors = interpolation_error(default_library, HELD_OUT, "left")
    rms = float(np.sqrt(np.mean(errors**2)))
    record_property("held_out_rms_m", rms)
    print(f"held-out RMS root-relative joint-position error: {rms * 100:.2f} cm (max per step {errors.max() * 100:.2f} cm)")
    assert rms <= 0.02


def test_every_example_is_plausible(default_library):
    for e in default_library.examples:
        params = dict(zip(NAMES, e.params))
        c = step_checks(e.motion, e.keytimes, e.foot, params)
        assert c["stance_drift_m"] < 0.001, (e.name, c)
        assert c["swing_clearance_m"] >= 0.03, (e.name, c)
        assert c["penetration_m"] < 0.001, (e.name, c)
        assert 0.0 <= c["knee_min_deg"] and c["knee_max_deg"] <= 140.0, (e.name, c)
        assert c["max_speed_deg_s"] < 1000.0, (e.name, c)
        assert np.allclose(measure_step(e.motion, e.keytimes, HUMANOID_RIG, e.foot, ANKLE_HEIGHT, HUMANOID_FLAT_FOOT),
                           e.params, atol=1e-6)


def _worst(rows: list[dict]) -> dict:
    lowest = {"knee_min_deg", "ankle_min_deg", "swing_clearance_m", "flat_frames"}
    return {k: (min if k in lowest else max)(r[k] for r in rows) for k in rows[0]}


def _plausibility(motion, keytimes, foot, params) -> dict:
    """engine.procedural.step_checks and the stance ankle's drift over its flat phase only (from foot flat to
    heel-off, while heel and ball are on the ground)."""
    c = step_checks(motion, keytimes, foot, params)
    grot, gpos = motion.global_transforms()
    stance = motion.skeleton.index(("Right" if foot == "left" else "Left") + "Foot")
    heel = gpos[:, stance] + quat.mul_vec(grot[:, stance], HEEL_POINT)
    ball = gpos[:, stance] + quat.mul_vec(grot[:, stance], BALL_POINT)
    span = keytimes[-1] - keytimes[0]
    phase = (motion.times >= keytimes[0] + FOOT_FLAT * span - 1e-9) & (motion.times <= keytimes[0] + HEEL_OFF * span + 1e-9)
    flat = phase & (np.maximum(heel[:, 1], ball[:, 1]) <= FLAT_TOLERANCE_M)
    ankle = gpos[flat, stance]
    c["flat_frames"] = int(flat.sum())
    c["flat_drift_m"] = float(np.linalg.norm((ankle - ankle[0])[:, [0, 2]], axis=-1).max()) if flat.any() else np.inf
    return c


def test_interpolated_steps_are_plausible_when_planted(default_library, record_property):
    """Steps at random parameter points between the examples, realised as a walk realises them (engine.steps:
    the blend planted by foot locking): the required bounds, measured by forward kinematics of the frames.
    The raw blends' figures (Library.blend(...).to_motion) are printed next to them: averaging joint
    rotations moves planted feet by centimetres, which is what the run-time correction is for."""
    raw, planted = [], []
    for point in INTERPOLATED:
        params = dict(zip(NAMES, point))
        for foot in ("left", "right"):
            blend = default_library.blend(params, foot)
            raw.append(_plausibility(blend.to_motion(default_library.fps), blend.keytimes - blend.keytimes[0], foot, params))
            motion, keytimes, info = planted_step(default_library, params, foot, default_library.fps)
            assert abs(keytimes[0]) < 1e-9 and motion.frame_count >= round(blend.duration * default_library.fps)
            c = _plausibility(motion, keytimes, foot, params)
            planted.append(c)
            assert c["flat_frames"] >= 5, (params, foot, c)
            assert c["swing_clearance_m"] >= 0.03, (params, foot, c)
            assert 0.0 <= c["knee_min_deg"] and c["knee_max_deg"] <= 140.0, (params, foot, c)
            assert c["max_speed_deg_s"] < 1000.0, (params, foot, c)
            # Foot locking holds the flat stance ankle still through the blends' sub-millimetre heel wobble
            # and keeps the rolling-off foot on the ground it pushes off from.
            assert c["flat_drift_m"] < PLANTED_MAX_DRIFT, (params, foot, c)
            assert c["penetration_m"] < PLANTED_MAX_PENETRATION, (params, foot, c)
    worst_raw, worst_planted = _worst(raw), _worst(planted)
    record_property("raw_blend_worst", worst_raw)
    record_property("planted_worst", worst_planted)
    print(f"\ninterpolated-step plausibility, worst of {len(raw)} ({len(INTERPOLATED)} points x 2 feet):")
    print(f"{'':22s} {'raw blend':>10s} {'planted':>10s}")
    for k in worst_raw:
        print(f"{k:22s} {worst_raw[k]:10.4f} {worst_planted[k]:10.4f}")
    for k in ("flat_drift_m", "penetration_m"):
        over = [sum(r[k] >= 0.001 for r in rows) for rows in (raw, planted)]
        print(f"{k:22s} >= 1 mm in {over[0]:3d} raw and {over[1]:3d} planted of {len(raw)} steps")


def test_planted_left_and_right_steps_are_mirror_images(default_library):
    for point in INTERPOLATED[:6]:
        params = dict(zip(NAMES, point))
        left, kl, _ = planted_step(default_library, params, "left", 60)
        right, kr, _ = planted_step(default_library, params, "right", 60)
        assert np.allclose(kl, kr) and left.frame_count == right.frame_count
        a = mirror_motion(left).global_positions()
        assert np.abs(a - right.global_positions()).max() < 0.001, params


def test_left_and_right_blends_are_mirror_images(default_library):
    for point in HELD_OUT[:5]:
        params = dict(zip(NAMES, point))
        left = default_library.blend(params, "left")
        right = default_library.blend(params, "right")
        assert np.allclose(left.keytimes, right.keytimes)
        a = mirror_motion(left.to_motion(60)).global_positions()
        b = right.to_motion(60).global_positions()
        assert np.abs(a - b).max() < 1e-6


def test_export_writes_clips_that_both_readers_parse_to_the_same_poses(default_library, tmp_path, monkeypatch, capsys):
    import bvhio

    monkeypatch.setattr(walk_command, "load_library", lambda library_id, settings=None: default_library)
    folder = tmp_path / "default"
    assert cli.main(["library", "export", "default", str(folder)]) == 0
    assert "clips" in capsys.readouterr().out
    doc = json.loads((folder / "library.json").read_text())
    own = {e.name: e for e in default_library.examples if e.mirror_of is None}
    assert len(doc["examples"]) == len(own)
    for entry in doc["examples"][:: max(1, len(own) // 12)]:
        example = own[entry["name"]]
        assert np.allclose(entry["keytimes_s"], example.keytimes)
        assert np.allclose([entry["params"][n] for n in NAMES], example.params)
        ours = read_bvh(folder / entry["clip"])
        truth = example.motion.global_positions()
        assert ours.frame_count == example.motion.frame_count
        assert np.abs(ours.global_positions() - truth).max() < 1e-4
        root = bvhio.readAsHierarchy(str(folder / entry["clip"]))
        joints = {j.Name: j for j, _, _ in root.layout()}
        names = example.motion.skeleton.names
        for frame in (0, ours.frame_count // 2, ours.frame_count - 1):
            root.loadPose(frame)
            theirs = np.array([list(joints[n].PositionWorld) for n in names])
            assert np.abs(theirs - truth[frame]).max() < 1e-4, (entry["name"], frame)
    reloaded = Library.load(folder)
    assert [e.name for e in reloaded.examples if e.mirror_of is None] == list(own)


def test_export_replaces_an_earlier_export_whole_and_keeps_other_folders(default_library, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(walk_command, "load_library", lambda library_id, settings=None: default_library)
    folder = tmp_path / "exported"
    assert cli.main(["library", "export", "default", str(folder)]) == 0
    stale = folder / "clips" / "left_over.bvh"
    stale.write_text("not one of this library's clips")
    assert cli.main(["library", "export", "default", str(folder)]) == 0
    assert not stale.exists() and Library.load(folder).examples
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exported"]  # nothing staged left behind
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    capsys.readouterr()
    assert cli.main(["library", "export", "default", str(other)]) == 2
    assert "not an empty folder or a library" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me"


def test_export_into_the_library_folder_is_refused_and_the_library_there_kept(default_library, tmp_path, monkeypatch,
                                                                              capsys):
    # An export onto an imported library's folder replaced it with the exported one, exit 0: the stored library
    # was gone, and the server served the export under its id.
    monkeypatch.setattr(walk_command, "load_library", lambda library_id, settings=None: default_library)
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    victim = tmp_path / "libs" / "victim"
    victim.mkdir(parents=True)
    (victim / "library.json").write_text('{"title": "mine"}')
    for target in (victim, tmp_path / "libs" / "fresh", tmp_path / "libs"):
        assert cli.main(["library", "export", "default", str(target)]) == 2
        assert "STOPY_LIBRARY_DIR" in capsys.readouterr().err
    assert (victim / "library.json").read_text() == '{"title": "mine"}'
    assert sorted(p.name for p in (tmp_path / "libs").iterdir()) == ["victim"]


def test_export_of_an_unknown_library_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "none"))
    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    assert cli.main(["library", "export", "nosuch", str(tmp_path / "out")]) == 2
    assert "nosuch" in capsys.readouterr().err


def test_second_build_takes_the_fit_from_the_cache(default_library, tmp_path_factory):
    from engine.procedural import default_library as build

    cache = tmp_path_factory.getbasetemp() / "default-library-cache"
    assert len(list(cache.glob("default-examples-*.npz"))) == 1  # generated once, then read back
    assert {path.stat().st_mode & 0o777 for path in cache.glob("*.npz")} == {0o644}  # each user of the cache reads it
    again = build(cache)
    assert again.cache_hit
    assert again.content_hash() == default_library.content_hash()  # the same examples, bit for bit
    assert again.interpolation == default_library.interpolation


def test_a_damaged_example_cache_is_regenerated(tmp_path):
    from engine.procedural import DEFAULT_FPS, cached_default_examples

    grid = {"forward_m": (0.4, 0.8), "lateral_m": (0.1,), "rise_m": (0.0,), "turn_deg": (0.0,)}
    first = cached_default_examples(tmp_path, grid, DEFAULT_FPS)
    (path,) = tmp_path.glob("default-examples-*.npz")
    path.write_bytes(b"not an npz file")
    again = cached_default_examples(tmp_path, grid, DEFAULT_FPS)
    assert [e.name for e in again] == [e.name for e in first]
    assert all(np.array_equal(a.motion.rotations, b.motion.rotations) for a, b in zip(first, again))
    assert path.read_bytes()[:2] == b"PK"  # written again


def test_the_flat_foot_of_the_walking_measure_survives_save_and_load(default_library, tmp_path_factory):
    from engine.library import LibraryError

    cache = tmp_path_factory.getbasetemp() / "default-library-cache"
    folder = default_library.save(tmp_path_factory.mktemp("exported") / "default")
    loaded = Library.load(folder, cache)
    assert loaded.flat_foot == HUMANOID_FLAT_FOOT
    assert loaded.cache_hit and loaded.content_hash() == default_library.content_hash()
    doc = json.loads((folder / "library.json").read_text())
    for bad in ({"toe_pitch": "flat"}, {"toe_pitch": 9.0, "heel_behind_m": 0.05}, [1, 2]):
        doc["settings"]["error_measure"]["flat_foot"] = bad
        (folder / "library.json").write_text(json.dumps(doc))
        with pytest.raises(LibraryError, match="flat_foot"):
            Library.load(folder, cache)
    (folder / "library.json").write_text(json.dumps({**doc, "settings": {**doc["settings"], "error_measure": "walking"}}))
    with pytest.raises(LibraryError, match="error_measure must be an object"):
        Library.load(folder, cache)
