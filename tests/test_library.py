"""Step libraries: analytic reproduction, mirroring, clamp/weights API, content hash, save/load, interpolator cache."""

from __future__ import annotations

import os

import numpy as np
import pytest

from engine import library as library_module
from engine import quat
from engine.library import Example, Library, LibraryError, ParameterSpec, mirror_joint_map, mirror_motion
from engine.motion import Motion
from engine.skeleton import Skeleton
from engine.weights import CardinalWeights
from interp_toys import REACH_PARAMETERS, HandPositionMeasure, arm_skeleton, reach_examples

X = np.array([1.0, 0.0, 0.0])
SPECS = [ParameterSpec("a", "m", 0.0, 1.0, 0.5), ParameterSpec("b", "deg", -20.0, 20.0, 0.0)]


def linear_example(a: float, b: float, name: str, duration: float = 0.5) -> Example:
    """Root position and keytimes linear in (a, b); the joint's generic-time angle curve shifts with a."""
    sk = Skeleton(("Root", "Tip"), [-1, 0], [[0, 0, 0], [0, 1, 0]])
    fps = 100.0
    t = np.arange(int(round(duration * fps)) + 1) / fps
    s = t / t[-1]
    rot = quat.identity((t.size, 2))
    rot[:, 1] = quat.from_axis_angle(X, 0.2 * s + 0.01 * b)
    root = np.stack([a * s, 0.9 + 0.001 * b * np.ones_like(s), 0.2 * s], -1)
    return Example(name, "left", np.array([a, b]), np.array([0.0, 0.4 * t[-1], t[-1]]), Motion(sk, fps, root, rot))


def linear_library(**kw) -> Library:
    ex = [linear_example(a, b, f"e{i}{j}", duration=0.5 + 0.2 * a + 0.005 * b)
          for i, a in enumerate((0.0, 0.5, 1.0)) for j, b in enumerate((-20.0, 0.0, 20.0))]
    return Library.build("lin", "Linear", ex[0].motion.skeleton, ex, SPECS, mirror=False, **kw)


def test_linear_quantities_are_reproduced_exactly():
    lib = linear_library()
    p = {"a": 0.3, "b": 7.0}
    w = lib.weight_vector(p, "left")
    keys = np.stack([e.keytimes for e in lib.examples])
    step = lib.blend(p, "left", exact=True)
    np.testing.assert_allclose(step.keytimes, w @ keys, atol=1e-12)
    # a clip's duration is a linear function of the parameters here, so the blend's is that function's value
    np.testing.assert_allclose(step.keytimes[-1], 0.5 + 0.2 * 0.3 + 0.005 * 7.0, atol=1e-2)  # frame rounding
    root, _ = step.sample(step.keytimes[[0, 2]])
    np.testing.assert_allclose(root[1], [0.3, 0.9 + 0.007, 0.2], atol=1e-9)  # root end point linear in (a, b)
    assert abs(sum(x for _, x in lib.weights(p, "left")) - 1.0) < 1e-9


def test_weights_clamp_and_missing_parameters():
    lib = linear_library()
    names = [n for n, _ in lib.weights({"a": 0.5}, "left")]
    assert names == [e.name for e in lib.examples]
    np.testing.assert_allclose(dict(lib.weights({"a": 0.5}, "left"))["e11"], 1.0, atol=1e-9)  # b takes typical 0
    values, clamped = lib.clamp({"a": 1.5, "b": -3.0, "unknown": 1.0})
    assert values == {"a": 1.0, "b": -3.0} and clamped
    assert lib.clamp({"a": 0.2})[0] == {"a": 0.2, "b": 0.0} and not lib.clamp({"a": 0.2})[1]
    with pytest.raises(LibraryError, match="right"):
        lib.blend({}, "right")
    with pytest.raises(LibraryError, match="parameter a must be a number"):
        lib.weights({"a": "x"}, "left")


def test_mirroring_maps_sides_and_reflects():
    names = ["Hips", "LeftUpLeg", "RightUpLeg", "Spine", "lShldr", "rShldr", "Arm_L", "Arm_R", "Left"]
    jm = mirror_joint_map(names)
    assert [names[i] for i in jm] == ["Hips", "RightUpLeg", "LeftUpLeg", "Spine", "rShldr", "lShldr", "Arm_R", "Arm_L", "Left"]
    sk = Skeleton(("Hips", "LeftLeg", "RightLeg"), [-1, 0, 0], [[0, 0, 0], [0.1, 0, 0], [-0.1, 0, 0]])
    rot = quat.normalize(np.random.default_rng(0).normal(size=(4, 3, 4)))
    m = Motion(sk, 30, np.random.default_rng(1).normal(size=(4, 3)), rot)
    mm = mirror_motion(m)
    gp, gm = m.global_positions(), mm.global_positions()
    # the mirror's left leg is where the original's right leg was, reflected in x
    np.testing.assert_allclose(gm[:, 1], gp[:, 2] * [-1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(mirror_motion(mm).rotations, m.rotations)


def test_mirrored_foot_is_filled_automatically():
    ex = reach_examples(3)
    lib = Library.build("reach", "Reach", arm_skeleton(), ex, REACH_PARAMETERS, error_measure=None)
    assert {e.foot for e in lib.examples} == {"left", "right"} and len(lib.examples) == 18
    right = lib.blend({"target_x": 0.1, "target_z": 0.3}, "right")
    left = lib.blend({"target_x": 0.1, "target_z": 0.3}, "left")
    (_, rr), (_, rl) = right.sample([0.3]), left.sample([0.3])
    np.testing.assert_allclose(rr, rl * [1, -1, -1, 1], atol=1e-12)
    assert dict(lib.weights({"target_x": 0.35, "target_z": 0.12}, "right"))["reach_20.mirrored"] == pytest.approx(1.0)


def test_content_hash_follows_the_content():
    a, b = linear_library().content_hash(), linear_library().content_hash()
    assert a == b and len(a) == 64
    ex = [linear_example(0.0, -20.0, "x"), linear_example(1.0, -20.0, "y"), linear_example(0.0, 20.0, "z")]
    h1 = Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS, mirror=False).content_hash()
    ex[1].motion.root_positions[3, 0] += 1e-6
    assert Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS, mirror=False).content_hash() != h1


def test_bad_libraries_are_refused_with_reasons():
    ex = [linear_example(0.0, 0.0, "x"), linear_example(1.0, 0.0, "x")]
    with pytest.raises(LibraryError, match="two examples are named 'x'"):
        Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS)
    ex[1].name = "y"
    ex[1].keytimes = np.array([0.0, 0.1])
    with pytest.raises(ValueError, match="same number of keytimes"):
        Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS)
    ex[1].keytimes = np.array([0.0, 0.2, 9.0])
    with pytest.raises(ValueError, match="outside the clip"):
        Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS)
    ex[1] = linear_example(0.0, 0.0, "y")
    with pytest.raises(ValueError, match="x and y have the same parameters"):
        Library.build("t", "T", ex[0].motion.skeleton, ex, SPECS, mirror=False)


def test_cache_hit_skips_fitting_and_gives_identical_weights(tmp_path, monkeypatch):
    def build():
        return Library.build("reach", "Reach", arm_skeleton(), reach_examples(4), REACH_PARAMETERS, mirror=False,
                             error_measure=HandPositionMeasure(), cache_dir=tmp_path)

    first = build()
    assert not first.cache_hit and list(tmp_path.glob("*.npz"))
    # readable by the cache's other users (a CLI and a server run by two users): fits were the owner's alone
    assert {path.stat().st_mode & 0o777 for path in tmp_path.glob("*.npz")} == {0o644}
    assert not list(tmp_path.glob("*.tmp"))
    probe = {"target_x": 0.123, "target_z": 0.271}

    def no_fit(*a, **k):
        raise AssertionError("refitted although the cache holds this library")

    monkeypatch.setattr(CardinalWeights, "fit", no_fit)
    monkeypatch.setattr(library_module, "refine", no_fit)
    monkeypatch.setattr(library_module.GenericGrid, "__init__", no_fit)  # the grid comes from the cache too
    second = build()
    assert second.cache_hit
    assert np.array_equal(second.weight_vector(probe, "left"), first.weight_vector(probe, "left"))
    assert second.interpolation == first.interpolation
    assert len(second.pseudo_examples["left"]) == len(first.pseudo_examples["left"]) > 0
    r1, q1 = first.blend(probe, "left").sample([0.2, 0.4])
    r2, q2 = second.blend(probe, "left").sample([0.2, 0.4])
    assert np.array_equal(r1, r2) and np.array_equal(q1, q2)


def _damaged_caches(path):
    """(how, bytes) of the cache file at `path` damaged in the ways files are: cut short, emptied, a byte flipped,
    a key gone, arrays of another shape."""
    import io
    import zipfile

    assert zipfile.is_zipfile(path)  # (a cache as written, before it is damaged)
    whole = path.read_bytes()
    flipped = bytearray(whole)
    flipped[len(whole) // 2] ^= 0xFF
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}

    def npz(**values) -> bytes:
        out = io.BytesIO()
        np.savez(out, **values)
        return out.getvalue()

    yield "cut short", whole[: len(whole) // 2]
    yield "empty", b""
    yield "a byte flipped", bytes(flipped)
    yield "a key gone", npz(**{k: v for k, v in arrays.items() if not k.endswith("pseudo_points")})
    yield "another shape", npz(**{k: (v[:-1] if k.endswith("/a") else v) for k, v in arrays.items()})
    yield "not a zip", b"PK" + bytes(range(256)) * 4


def test_a_damaged_cache_file_is_fitted_again_and_written_anew(tmp_path):
    """It was a BadZipFile, EOFError or KeyError from every load (the library down for good), or, of another
    shape, a cache hit whose weights failed in a matrix product."""
    def build():
        return Library.build("reach", "Reach", arm_skeleton(), reach_examples(4), REACH_PARAMETERS, mirror=False,
                             error_measure=HandPositionMeasure(), cache_dir=tmp_path)

    first = build()
    (path,) = tmp_path.glob("*.npz")
    good = path.read_bytes()
    probe = {"target_x": 0.123, "target_z": 0.271}
    for how, damaged in _damaged_caches(path):
        path.write_bytes(damaged)
        with pytest.warns(UserWarning, match="interpolator cache"):
            again = build()
        assert not again.cache_hit, how
        np.testing.assert_allclose(again.weight_vector(probe, "left"), first.weight_vector(probe, "left"), atol=1e-12,
                                   err_msg=how)
        assert build().cache_hit, how  # written anew
        path.write_bytes(good)


def test_save_and_load_round_trip_with_cache(tmp_path, monkeypatch):
    lib = Library.build("reach", "Reach", arm_skeleton(), reach_examples(3), REACH_PARAMETERS, mirror=False,
                        error_measure=HandPositionMeasure())
    folder = lib.save(tmp_path / "reach")
    assert (folder / "library.json").is_file() and len(list((folder / "clips").glob("*.bvh"))) == 9
    cache = tmp_path / "cache"
    loaded = Library.load(folder, cache, error_measure=HandPositionMeasure())
    assert loaded.parameter_names == lib.parameter_names and len(loaded.examples) == 9
    probe = {"target_x": -0.2, "target_z": 0.2}
    np.testing.assert_allclose(loaded.weight_vector(probe, "left"), lib.weight_vector(probe, "left"), atol=1e-4)
    assert loaded.interpolation["pseudo_example_count"] > 0

    monkeypatch.setattr(CardinalWeights, "fit", lambda *a, **k: pytest.fail("refitted on the second load"))
    again = Library.load(folder, cache)  # no measure passed: the cached refinement is still used
    assert again.cache_hit
    assert np.array_equal(again.weight_vector(probe, "left"), loaded.weight_vector(probe, "left"))
    with pytest.raises(LibraryError, match="no library.json"):
        Library.load(tmp_path / "nowhere")


def test_a_library_file_that_is_no_regular_file_or_too_large_is_refused_at_once(tmp_path):
    # A FIFO as library.json held the loader (and a server's start) for ever; /dev/zero filled the memory.
    fifo, device, terminal, large = (tmp_path / name for name in ("fifo", "device", "terminal", "large"))
    for folder in (fifo, device, terminal, large):
        folder.mkdir()
    os.mkfifo(fifo / "library.json")
    (device / "library.json").symlink_to("/dev/zero")
    (terminal / "library.json").symlink_to("/dev/tty")  # (opened, it failed with ENXIO: "No such device or address")
    with open(large / "library.json", "wb") as f:
        f.truncate(library_module.MAX_LIBRARY_FILE_BYTES + 1)
    loop = tmp_path / "loop"
    loop.mkdir()
    (loop / "library.json").symlink_to(loop / "library.json")  # (a raw "[Errno 40] Too many levels ...")
    cases = [(fifo, "not a regular file"), (device, "not a regular file"), (large, "larger than"),
             (loop, "library.json: Too many levels of symbolic links")]
    if os.path.exists("/dev/tty"):
        cases.append((terminal, "not a regular file"))
    for folder, reason in cases:
        with pytest.raises(LibraryError, match=reason):
            Library.load(folder)


def test_cli_library_info_by_path_and_id(tmp_path, monkeypatch, capsys):
    from service.cli import main

    lib = Library.build("reach", "Reach", arm_skeleton(), reach_examples(3), REACH_PARAMETERS, mirror=False,
                        error_measure=HandPositionMeasure())
    folder = lib.save(tmp_path / "libs" / "reach")
    cache = tmp_path / "cache"
    fitted = Library.load(folder, cache, error_measure=HandPositionMeasure())  # refined, into the cache
    monkeypatch.setenv("STOPY_CACHE_DIR", str(cache))
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    assert main(["library", "info", str(folder)]) == 0
    text = capsys.readouterr().out
    assert "target_x [m]" in text and "examples: 9 (9 own, 0 mirrored)" in text
    assert f"pseudo-examples: {fitted.interpolation['pseudo_example_count']}" in text
    assert f"max  {fitted.interpolation['max_error_before']:.4g} -> {fitted.interpolation['max_error_after']:.4g}" in text
    assert main(["library", "info", "reach", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["interpolator_from_cache"] and out["example_count"] == 9
    assert out["max_error_after"] == fitted.interpolation["max_error_after"]
    assert main(["library", "info", "missing"]) == 2
    assert "missing" in capsys.readouterr().err
    # an id is a folder name in the library dir, never a way out of it (it looked in libs/../libs/reach)
    assert main(["library", "info", "../libs/reach"]) == 2 and "neither a library folder" in capsys.readouterr().err
    assert main(["library", "export", "../libs/reach", str(tmp_path / "out")]) == 2
    assert "library id '../libs/reach' must be" in capsys.readouterr().err
    # a malformed library.json is one line on stderr and exit status 2, never a traceback
    doc = json.loads((folder / "library.json").read_text())
    for broken, needle in (({**doc, "settings": "x"}, "settings must be an object"),
                           ("[" * 100_000 + "]" * 100_000, "nested too deeply")):
        (folder / "library.json").write_text(broken if isinstance(broken, str) else json.dumps(broken))
        for args in (["library", "info", "reach"], ["library", "export", "reach", str(tmp_path / "out")]):
            assert main(args) == 2, args
            assert needle in capsys.readouterr().err, args


def test_mirrored_grid_equals_a_resampled_one():
    from engine.blend import GenericGrid
    from engine.library import mirror_example

    ex = [linear_example(a, b, f"e{a}{b}", duration=0.5 + 0.1 * a) for a in (0.0, 1.0) for b in (-20.0, 20.0)]
    sk = Skeleton(("Hips", "LeftLeg", "RightLeg"), [-1, 0, 0], [[0, 0, 0], [0.1, 0, 0], [-0.1, 0, 0]])
    rng = np.random.default_rng(5)
    for e in ex:
        rot = quat.normalize(rng.normal(size=(e.motion.frame_count, 3, 4)) * 0.1 + [0, 0, 0, 1])
        e.motion = Motion(sk, e.motion.fps, e.motion.root_positions, rot)
    mirrors = [mirror_example(e) for e in ex]
    keys = np.stack([e.keytimes for e in ex])
    grid = GenericGrid([e.motion for e in ex], keys)
    direct = GenericGrid([m.motion for m in mirrors], keys)
    derived = grid.mirrored([m.motion for m in mirrors], mirror_joint_map(sk.names))
    np.testing.assert_array_equal(direct.generic, derived.generic)
    assert derived.poses is grid.poses  # shared with the twin, reflected when blended
    w = np.array([0.7, -0.2, 0.4, 0.1])
    everywhere = np.arange(direct.sample_count)
    for a, b in zip(direct.blended_samples(w, everywhere), derived.blended_samples(w, everywhere)):
        np.testing.assert_allclose(a, b, atol=1e-6)
    for a, b in zip(direct.keytime_examples([0, 1, 2]), derived.keytime_examples([0, 1, 2])):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_examples_whose_names_sanitise_alike_or_run_long_keep_their_own_clips(tmp_path):
    ex = reach_examples(3)[:5]
    names = ["step 1", "step_1", "Step_1", "x" * 300, "../../etc/x.bvh_23-91"]  # (the last: a client's file name)
    for e, name in zip(ex, names):
        e.name = name
    lib = Library.build("reach", "Reach", arm_skeleton(), ex, REACH_PARAMETERS, mirror=False)
    folder = lib.save(tmp_path / "reach")
    clips = sorted(p.name for p in (folder / "clips").iterdir())
    assert len(clips) == 5 and max(len(c) for c in clips) <= 120
    assert not any(c.startswith(".") for c in clips), clips  # no hidden file: the folder uploads as it is
    loaded = Library.load(folder)
    for name, e in zip(names, ex):
        mine = next(m for m in loaded.examples if m.name == name)
        np.testing.assert_allclose(mine.motion.rotations, e.motion.rotations, atol=1e-5)


def test_a_saved_library_loads_with_its_fit_from_the_cache(tmp_path, monkeypatch):
    # The fit cached when a library is built (e.g. by an import) is found again when the saved folder loads.
    cache = tmp_path / "cache"
    lib = Library.build("reach", "Reach", arm_skeleton(), reach_examples(3), REACH_PARAMETERS, mirror=False,
                        error_measure=HandPositionMeasure(), cache_dir=cache)
    folder = lib.save(tmp_path / "reach")
    monkeypatch.setattr(CardinalWeights, "fit", lambda *a, **k: pytest.fail("refitted a library just saved"))
    loaded = Library.load(folder, cache)
    assert loaded.cache_hit and loaded.content_hash() == lib.content_hash()
    probe = {"target_x": 0.05, "target_z": 0.3}
    assert np.array_equal(loaded.weight_vector(probe, "left"), lib.weight_vector(probe, "left"))


def test_a_cached_grid_that_does_not_fit_the_examples_is_rebuilt(tmp_path):
    from engine.blend import GenericGrid

    lib = Library.build("reach", "Reach", arm_skeleton(), reach_examples(3), REACH_PARAMETERS, mirror=False,
                        error_measure=None)
    grid = lib._interp("left").fast.grid
    motions = [e.motion for e in lib.examples_for("left")]
    keytimes = np.stack([e.keytimes for e in lib.examples_for("left")])
    arrays = grid.to_arrays("g/")
    again = GenericGrid.from_arrays(motions, keytimes, arrays, "g/")
    assert np.array_equal(again.poses, grid.poses) and np.array_equal(again.generic, grid.generic)
    assert GenericGrid.from_arrays(motions[:-1], keytimes[:-1], arrays, "g/") is None  # one example fewer
    assert GenericGrid.from_arrays(motions, keytimes, {**arrays, "g/common": arrays["g/common"][:, :1]}, "g/") is None
    assert GenericGrid.from_arrays(motions, keytimes, {}, "g/") is None


def test_a_saved_library_may_only_use_clips_inside_its_folder(tmp_path):
    import json
    import os

    lib = Library.build("reach", "Reach", arm_skeleton(), reach_examples(3)[:4], REACH_PARAMETERS, mirror=False)
    folder = lib.save(tmp_path / "reach")
    doc = json.loads((folder / "library.json").read_text())
    secret = tmp_path / "secret.txt"
    secret.write_text("HIERARCHY\nSECRET\n")
    os.symlink(secret, folder / "clips" / "link.bvh")
    os.mkfifo(folder / "clips" / "pipe.bvh")
    for clip, reason in (("/dev/zero", "outside"), ("../secret.txt", "outside"), ("clips/link.bvh", "outside"),
                         ("clips/pipe.bvh", "not a regular file"), ("clips/none.bvh", "missing"), (7, "file name")):
        changed = json.loads(json.dumps(doc))
        changed["examples"][0]["clip"] = clip
        (folder / "library.json").write_text(json.dumps(changed))
        with pytest.raises(LibraryError, match=reason) as info:
            Library.load(folder)
        assert "SECRET" not in str(info.value)
    (folder / "library.json").write_text(json.dumps(doc))
    clip = folder / doc["examples"][1]["clip"]
    whole = clip.read_text()
    clip.write_text(whole[:60])  # cut short: "12: truncated hierarchy ..." named no file
    with pytest.raises(LibraryError, match=f"example {doc['examples'][1]['name']}: {clip}:[0-9]+: truncated"):
        Library.load(folder)
    clip.write_text(whole)
    for key, value, reason in (("format", "stopy-library/99", "format"), ("rig", [1], "rig must be an object"),
                               ("settings", {**doc["settings"], "refine": {**doc["settings"]["refine"], "max_rounds": 1e9}},
                                "max_rounds")):
        (folder / "library.json").write_text(json.dumps({**doc, key: value}))
        with pytest.raises(LibraryError, match=reason):
            Library.load(folder)
    # Malformed fields are named by their path; these came out as a TypeError, an AttributeError, a broadcast
    # error or a RecursionError (a traceback from the CLI)
    first = {**doc["parameters"][0]}
    example = {**doc["examples"][0]}
    refine = {**doc["settings"]["refine"], "candidates_per_dimension": 4096, "newton_iterations": 100}  # 7 minutes
    for change, reason in (
        ({"parameters": [{**first, "min": "a"}] + doc["parameters"][1:]}, r"parameters\[0\]\.min must be a finite number"),
        ({"parameters": [{**first, "max": float("inf")}] + doc["parameters"][1:]}, r"parameters\[0\]\.max must be a finite"),
        ({"parameters": [{**first, "extra": 1}] + doc["parameters"][1:]}, r"parameters\[0\] must have exactly"),
        ({"settings": "x"}, "settings must be an object"),
        ({"examples": [{**example, "name": {}}] + doc["examples"][1:]}, r"examples\[0\]\.name must be a non-empty string"),
        ({"examples": [{**example, "clip": "a\0b"}] + doc["examples"][1:]}, r"examples\[0\]\.clip must be a file name"),
        ({"examples": [{**example, "keytimes_s": "0.5"}] + doc["examples"][1:]}, r"examples\[0\]\.keytimes_s"),
        ({"examples": [{**example, "params": {**example["params"], first["name"]: "far"}}] + doc["examples"][1:]},
         r"examples\[0\]\.params\."),
        ({"fps": 1e-300}, "fps must be a number of frames per second from 1"),
        ({"ankle_height": "low"}, "ankle_height must be a finite number"),
        ({"settings": {**doc["settings"], "refine": refine}}, "candidates_per_dimension"),
        ({"fps": 10**400}, "fps must be a finite number"),  # an integer no float holds (it raised OverflowError)
        ({"examples": [{**example, "keytimes_s": [0.0, False, 0.5]}] + doc["examples"][1:]}, r"keytimes_s\[1\] must be"),
        ({"examples": [{**example, "params": {**example["params"], first["name"]: None}}] + doc["examples"][1:]},
         rf"examples\[0\]\.params\.{first['name']} must be a finite number"),
        ({"parameters": []}, "parameters must be a non-empty list, got an empty list"),
        # null counts (only the pseudo-example cap may be) and a whole number past the float range came out as
        # "TypeError: '<' not supported ..." and "ufunc 'isfinite' not supported"
        *(({"settings": {**doc["settings"], "refine": {**doc["settings"]["refine"], key: None}}},
           rf"settings\.refine\.{key} must be a whole number within 0\.\.\d+, got None")
          for key in ("patience", "max_rounds", "batch", "newton_iterations", "candidates_per_dimension")),
        ({"settings": {**doc["settings"], "refine": {**doc["settings"]["refine"], "tolerance": 10**400}}},
         r"settings\.refine\.tolerance must be a finite number >= 0"),
        ({"settings": {**doc["settings"], "refine": {**doc["settings"]["refine"], "min_separation": True}}},
         r"settings\.refine\.min_separation must be a finite number >= 0, got True"),
    ):
        (folder / "library.json").write_text(json.dumps({**doc, **change}))
        with pytest.raises(LibraryError, match=reason):
            Library.load(folder)
    (folder / "library.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(LibraryError, match="nested too deeply"):
        Library.load(folder)
    (folder / "library.json").write_bytes(b'{"format": "\xff"}')
    with pytest.raises(LibraryError, match="not UTF-8 text"):
        Library.load(folder)
    # odd but valid: no settings (null), notes beside the parameters in an example's params
    noted = [{**e, "params": {**e["params"], "source": "take 3"}} for e in doc["examples"]]
    (folder / "library.json").write_text(json.dumps({**doc, "settings": None, "examples": noted}))
    assert len(Library.load(folder).examples) >= len(doc["examples"])
