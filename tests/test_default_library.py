"""The built-in `default` library: held-out interpolation error against the generator's true steps,
plausibility of every example and of interpolated steps, mirroring, and the BVH export read back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.bvh import read_bvh
from engine.gait import measure_step
from engine.library import Library, mirror_motion
from engine.procedural import (
    ANKLE_HEIGHT,
    DEFAULT_GRID,
    HUMANOID_RIG,
    generate_step,
    interpolation_error,
    step_checks,
)
from service import cli
from service.commands import walk as walk_command

NAMES = ("forward_m", "lateral_m", "rise_m", "turn_deg")
LO = np.array([0.3, 0.05, -0.3, -45.0])
HI = np.array([0.9, 0.35, 0.3, 45.0])
HELD_OUT = LO + (HI - LO) * np.random.default_rng(2026).random((30, 4))  # inside the domain, off the grid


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
        assert np.allclose(measure_step(e.motion, e.keytimes, HUMANOID_RIG, e.foot, ANKLE_HEIGHT), e.params, atol=1e-6)


def test_interpolated_steps_are_plausible(default_library):
    """Raw blends (before the walk's foot locking): joints stay in human range and speed; the feet stay
    near their footprints and clear of the ground within the bounds measured for this grid."""
    worst = {}
    for point in HELD_OUT:
        params = dict(zip(NAMES, point))
        for foot in ("left", "right"):
            blend = default_library.blend(params, foot)
            motion = blend.to_motion(default_library.fps)
            c = step_checks(motion, blend.keytimes - blend.keytimes[0], foot, params)
            for k, v in c.items():
                worst[k] = max(worst.get(k, -np.inf), v) if k != "knee_min_deg" and k != "swing_clearance_m" \
                    else min(worst.get(k, np.inf), v)
            got = measure_step(motion, blend.keytimes - blend.keytimes[0], HUMANOID_RIG, foot, ANKLE_HEIGHT)
            worst["realised_m"] = max(worst.get("realised_m", 0.0), float(np.abs(got[:3] - point[:3]).max()))
            worst["realised_deg"] = max(worst.get("realised_deg", 0.0), float(abs(got[3] - point[3])))
    print("interpolated-step plausibility (worst of 60):", json.dumps({k: round(v, 4) for k, v in worst.items()}))
    assert worst["knee_min_deg"] >= 0.0
    assert worst["knee_max_deg"] <= 140.0
    assert worst["max_speed_deg_s"] < 1000.0
    assert worst["swing_clearance_m"] >= INTERPOLATED_MIN_CLEARANCE
    assert worst["stance_drift_m"] < INTERPOLATED_MAX_DRIFT
    assert worst["penetration_m"] < INTERPOLATED_MAX_PENETRATION
    # The landing footprint the blend really realises (refined by pseudo-examples) is close to the request.
    assert worst["realised_m"] < 0.05 and worst["realised_deg"] < 10.0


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


def test_export_of_an_unknown_library_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "none"))
    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    assert cli.main(["library", "export", "nosuch", str(tmp_path / "out")]) == 2
    assert "nosuch" in capsys.readouterr().err


def test_second_build_takes_the_fit_from_the_cache(default_library, tmp_path_factory):
    from engine.procedural import default_library as build

    cache = tmp_path_factory.getbasetemp() / "default-library-cache"
    assert len(list(cache.glob("default-examples-*.npz"))) == 1  # generated once, then read back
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


# Bounds for raw blends, measured on this grid (3 levels per parameter): linear blending of joint
# rotations moves a planted foot by up to a few centimetres between grid points (mostly across rise);
# the walk's foot locking pins it. Tightening these needs a denser grid.
INTERPOLATED_MAX_DRIFT = 0.04
INTERPOLATED_MAX_PENETRATION = 0.05
INTERPOLATED_MIN_CLEARANCE = 0.01
