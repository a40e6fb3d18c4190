"""`stopy walk`: BVH and JSON output; the BVH read back by an independent reader (bvhio) stands on the footprints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service import cli
from service.commands import walk as walk_command
from walk_support import EXAMPLES, library, load_course  # noqa: F401 (fixture)

LOAD_LIBRARY = walk_command.load_library  # the real one (the `stopy` fixture stands in the session's library)


@pytest.fixture
def stopy(monkeypatch, library):  # noqa: F811
    """Run `stopy ...` in-process with the test session's library (no second build or cache)."""
    monkeypatch.setattr(walk_command, "load_library", lambda library_id, settings=None: library)

    def run(*argv):
        return cli.main(list(argv))

    return run


def test_walk_is_a_registered_command():
    assert "walk" in cli.COMMAND_MODULES
    args = cli.build_parser().parse_args(["walk", "c.json", "-o", "o.bvh", "--fps", "30", "--library", "mine"])
    assert args.fps == 30 and args.library == "mine" and args.output == "o.bvh"


def test_bvh_ankles_stand_on_the_footprints_in_an_independent_reader(stopy, tmp_path, capsys):
    import bvhio

    course = EXAMPLES / "stairs.json"
    assert stopy("walk", str(course), "-o", str(tmp_path / "w.json")) == 0
    answer = json.loads((tmp_path / "w.json").read_text())
    assert stopy("walk", str(course), "-o", str(tmp_path / "w.bvh")) == 0
    assert "frames" in capsys.readouterr().err
    root = bvhio.readAsHierarchy(str(tmp_path / "w.bvh"))
    footsteps = load_course("stairs")["footsteps"]
    feet = {"left": root.filter("LeftFoot")[0], "right": root.filter("RightFoot")[0]}
    checked = 0
    for step in answer["steps"]:
        j = step["footstep"] - 1  # the footprint this step stands on
        a, b = step["start_frame"], step["end_frame"]
        root.loadPose(int(round(a + 0.45 * (b - a))))
        fp = footsteps[j]
        ankle = np.array(list(feet[fp["foot"]].PositionWorld))
        target = np.array(fp["position"], dtype=float)
        assert np.linalg.norm(ankle[[0, 2]] - target[[0, 2]]) <= 0.01, f"footprint {j}: ankle at {ankle}"
        assert abs(ankle[1] - 0.08 - target[1]) <= 0.01  # a flat foot's ankle 8 cm above its footprint
        checked += 1
    assert checked == len(footsteps) - 1
    assert answer["frame_count"] == len(answer["root_positions"])


def test_json_output_holds_frames_steps_and_metrics(stopy, tmp_path, capsys):
    out = tmp_path / "walk.json"
    assert stopy("walk", str(EXAMPLES / "straight.json"), "-o", str(out), "--fps", "30", "--metrics") == 0
    printed = json.loads(capsys.readouterr().out)
    answer = json.loads(out.read_text())
    assert answer["fps"] == 30 and answer["frame_count"] == len(answer["rotations"])
    assert np.array(answer["rotations"]).shape[1:] == (len(answer["skeleton"]["joints"]), 4)
    assert [s["footstep"] for s in answer["steps"]] == list(range(1, 12))
    assert printed["frame_count"] == answer["frame_count"] and printed["foot_skate_max_m"] <= 0.005


def test_invalid_course_exits_2_naming_the_footstep(stopy, tmp_path, capsys):
    course = load_course("straight")
    course["footsteps"][4]["foot"] = course["footsteps"][3]["foot"]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(course))
    assert stopy("walk", str(path), "-o", str(tmp_path / "o.bvh")) == 2
    assert "footsteps[4].foot" in capsys.readouterr().err
    assert not (tmp_path / "o.bvh").exists()
    assert stopy("walk", str(path), "-o", str(tmp_path / "o.txt")) == 2
    (tmp_path / "broken.json").write_text("{")
    assert stopy("walk", str(tmp_path / "broken.json"), "-o", str(tmp_path / "o.bvh")) == 2


def test_a_course_format_must_agree_with_the_output_file(stopy, tmp_path, capsys):
    course = load_course("straight")
    path = tmp_path / "course.json"
    for fmt, name, status in (("bvh", "o.json", 2), ("ndjson", "o.json", 2), ("json", "o.bvh", 2), ("bvh", "o.bvh", 0),
                              ("json", "o.JSON", 0)):
        path.write_text(json.dumps({**course, "format": fmt}))
        assert stopy("walk", str(path), "-o", str(tmp_path / name)) == status, (fmt, name)
        err = capsys.readouterr().err
        if status:
            assert "format" in err and name in err and not (tmp_path / name).exists(), err
    assert (tmp_path / "o.bvh").read_text().startswith("HIERARCHY")


def test_odd_course_files_exit_2_with_one_line(stopy, tmp_path, capsys, monkeypatch):
    out = str(tmp_path / "o.bvh")
    footsteps = load_course("straight")["footsteps"]
    cases = {
        "five.json": (json.dumps({"footsteps": 5}), "footsteps: Input should be a valid array"),
        "null.json": (json.dumps({"footsteps": None}), "footsteps: Input should be a valid array"),
        "text.json": (json.dumps({"footsteps": "abc"}), "footsteps: Input should be a valid array"),
        "latin.json": (b"\xff\xfe{", "cannot read course"),
        "deep.json": ("[" * 100_000 + "]" * 100_000, "deep.json: the JSON is nested too deeply"),
        "digits.json": ('{"footsteps": [], "fps": ' + "9" * 5000 + "}", "a number in the JSON has more than 4,300 digits"),
        "strict.json": (json.dumps({"footsteps": footsteps, "strict": "no"}), "strict: Input should be a valid boolean"),
        "locking.json": (json.dumps({"footsteps": footsteps, "foot_locking": "false"}), "foot_locking: Input should be a valid boolean"),
        # the HTTP body's schema: a misspelt key is an error, not quietly dropped
        "typo.json": (json.dumps({"footsteps": footsteps, "foot_lockin": False}), "foot_lockin: Extra inputs are not permitted"),
        "extra.json": (json.dumps({"footsteps": [{**footsteps[0], "heel": 1}] + footsteps[1:]}),
                       "footsteps[0].heel: Extra inputs are not permitted"),
        "far.json": (json.dumps({"footsteps": [{**footsteps[0], "position": [2e6, 0.0, 0.0]}] + footsteps[1:]}),
                     "footsteps[0].position[0]: Input should be less than or equal to 1000000"),
    }
    for name, (content, needle) in cases.items():
        path = tmp_path / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        assert stopy("walk", str(path), "-o", out) == 2, name
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, (name, err)
    course = tmp_path / "ok.json"
    course.write_text(json.dumps({"footsteps": footsteps}))
    with monkeypatch.context() as m:  # the id is checked where a library is opened
        m.setattr(walk_command, "load_library", LOAD_LIBRARY)
        for library_id in ("../elsewhere", "nl\n"):
            assert stopy("walk", str(course), "-o", out, "--library", library_id) == 2
            assert "library id" in capsys.readouterr().err
    # an endless file (it was read until memory ran out) is no regular file; a large one is read no further than
    # the server reads a body
    assert stopy("walk", "/dev/zero", "-o", out) == 2
    assert "not a regular file" in capsys.readouterr().err
    large = tmp_path / "large.json"
    large.write_bytes(b" " * 4_000_001)
    assert stopy("walk", str(large), "-o", out) == 2
    assert "larger than 4000000 bytes" in capsys.readouterr().err


def test_a_setting_the_server_would_refuse_is_one_line_naming_it(stopy, tmp_path, capsys, monkeypatch):
    # It was a pydantic traceback.
    monkeypatch.setenv("STOPY_MAX_BODY_BYTES", "10")
    assert stopy("walk", str(EXAMPLES / "straight.json"), "-o", str(tmp_path / "o.json")) == 2
    err = capsys.readouterr().err
    assert "STOPY_MAX_BODY_BYTES" in err and "1024" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    monkeypatch.delenv("STOPY_MAX_BODY_BYTES")
    (tmp_path / "a-file").write_text("")
    for setting in ("STOPY_CACHE_DIR", "STOPY_LIBRARY_DIR"):  # it was "[Errno 17] File exists: ..." from the cache
        with monkeypatch.context() as m:
            m.setenv(setting, str(tmp_path / "a-file"))
            assert stopy("walk", str(EXAMPLES / "straight.json"), "-o", str(tmp_path / "o.json")) == 2
        err = capsys.readouterr().err
        assert f"{setting}: " in err and "is not a folder" in err and len(err.strip().splitlines()) == 1, err


def test_an_empty_setting_is_unset(monkeypatch):
    # STOPY_LIBRARY_DIR= wrote libraries into the current folder, STOPY_CACHE_DIR= a 30 MB fit beside them
    from service.settings import Settings

    defaults = Settings()
    for name in ("STOPY_LIBRARY_DIR", "STOPY_CACHE_DIR", "STOPY_MAX_FRAMES", "STOPY_API_KEY"):
        monkeypatch.setenv(name, "")
    settings = Settings()
    assert (settings.library_dir, settings.cache_dir, settings.max_frames) == (defaults.library_dir, defaults.cache_dir,
                                                                               defaults.max_frames)
    assert settings.library_dir != Path("") and settings.api_key is None


def test_the_servers_limits_hold_for_the_cli_too(stopy, tmp_path, capsys, monkeypatch):
    course = tmp_path / "straight.json"
    course.write_text(json.dumps(load_course("straight")))  # 12 footsteps, about 380 frames at 60 fps
    out = tmp_path / "o.bvh"
    for env, argv, needle in (
        ({"STOPY_MAX_FOOTSTEPS": "5"}, [], "footsteps: 12 footsteps, at most 5"),
        ({"STOPY_FPS_MAX": "30"}, ["--fps", "200"], "fps: fps must be between 1 and 30, got 200"),
        ({}, ["--fps", "240.0001"], "fps: fps must be between 1 and 240, got 240.0001"),  # (it said "got 240")
        ({"STOPY_MAX_FRAMES": "100"}, [], "more than the 100 allowed"),
    ):
        with monkeypatch.context() as m:
            for key, value in env.items():
                m.setenv(key, value)
            assert stopy("walk", str(course), "-o", str(out), *argv) == 2, env
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, (env, err)
        assert not out.exists()
    assert stopy("walk", str(course), "-o", str(out)) == 0


def test_fps_on_the_command_line_stands_in_for_the_courses_own(stopy, tmp_path, capsys):
    # The course's fps was checked first: 300 was refused ("fps: Input should be less than or equal to 240")
    # though --fps 60 was given.
    course = tmp_path / "fast.json"
    course.write_text(json.dumps({**load_course("straight"), "fps": 300}))
    out = tmp_path / "o.json"
    assert stopy("walk", str(course), "-o", str(out)) == 2
    assert "fps" in capsys.readouterr().err
    assert stopy("walk", str(course), "-o", str(out), "--fps", "60") == 0, capsys.readouterr().err
    assert json.loads(out.read_text())["fps"] == 60


def test_a_failed_write_leaves_the_old_output_whole(stopy, tmp_path, capsys, monkeypatch):
    course = tmp_path / "ok.json"
    course.write_text(json.dumps(load_course("straight")))
    out = tmp_path / "walk.bvh"
    assert stopy("walk", str(course), "-o", str(out)) == 0
    before = out.read_bytes()
    capsys.readouterr()
    (tmp_path / "dir.bvh").mkdir()
    for target in (tmp_path / "missing" / "o.bvh", tmp_path / "dir.bvh"):  # no such folder; a folder in the way
        assert stopy("walk", str(course), "-o", str(target)) == 2
    err = capsys.readouterr().err
    assert err.count("cannot write") == 2 and "Traceback" not in err

    import os

    def disk_full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", disk_full)
    assert stopy("walk", str(course), "-o", str(out)) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_bytes() == before  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["ok.json", "walk.bvh", "dir.bvh"])  # no temporary left


def test_a_library_that_cannot_walk_is_one_line_naming_it(library, tmp_path, capsys, monkeypatch):  # noqa: F811
    import copy

    footless = copy.copy(library)
    footless.ankle_height = None  # (as a saved library without one: it interpolates, but cannot walk)
    monkeypatch.setattr(walk_command, "load_library", lambda library_id, settings=None: footless)
    out = tmp_path / "o.json"
    assert cli.main(["walk", str(EXAMPLES / "straight.json"), "-o", str(out), "--library", "footless"]) == 2
    err = capsys.readouterr().err
    assert "library 'footless'" in err and "ankle height" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_reader_that_goes_before_the_output_is_written_ends_the_command_quietly(tmp_path):
    # (`stopy bvh info FILE | head` ended in a BrokenPipeError traceback)
    import subprocess
    import sys

    from conftest import ROOT

    clip = ROOT / "tests" / "data" / "bvh" / "valid" / "base.bvh"
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "bvh", "info", str(clip)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # gone before anything is written
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and b"Traceback" not in err and b"BrokenPipe" not in err, err
