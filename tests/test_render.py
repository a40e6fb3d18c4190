"""Contact-sheet renderer and `stopy render`: PNGs from BVH and motion JSON, footprints found, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine import quat
from engine.bvh import write_bvh
from engine.motion import Motion
from engine.procedural import generate_step, step_transform
from service.cli import main
from service.render import RenderError, detect_footprints, load_motion, render_contact_sheet

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _walk(steps=4, params=None):
    """Steps chained by hand (each placed at its stance footprint) and the footprints they land on."""
    params = params or {}
    pos, yaw, foot = np.zeros(3), 0.0, "left"
    roots, rots, prints = [], [], [("right", pos.copy())]
    for i in range(steps):
        m, _ = generate_step(params, foot, 60)
        q = quat.from_yaw(np.full(m.frame_count, yaw))
        rot = m.rotations.copy()
        rot[:, 0] = quat.mul(q, rot[:, 0])
        roots.append((quat.mul_vec(q, m.root_positions) + pos)[1 if i else 0:])
        rots.append(rot[1 if i else 0:])
        d, dy = step_transform(params, foot)
        pos, yaw = pos + quat.mul_vec(quat.from_yaw(yaw), d), yaw + dy
        prints.append((foot, pos.copy()))
        foot = "right" if foot == "left" else "left"
    return Motion(m.skeleton, 60, np.concatenate(roots), quat.unroll(np.concatenate(rots), 0)), prints


def test_detected_footprints_are_where_the_feet_stood():
    motion, prints = _walk(4)
    found = detect_footprints(motion)
    for foot, p in prints[1:-1]:  # the first and last are only partly stood on
        near = [f for f in found if f.foot == foot and np.linalg.norm(f.position[[0, 2]] - p[[0, 2]]) < 0.03]
        assert near and abs(near[0].position[1] - p[1]) < 0.01 and abs(near[0].yaw) < 0.02


def test_contact_sheet_is_a_png(tmp_path):
    motion, _ = _walk(3, {"rise_m": 0.15, "forward_m": 0.35})
    out = render_contact_sheet(motion, tmp_path / "sheet.png", figures=8, title="up")
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000


def test_cli_renders_bvh_and_motion_json(tmp_path, capsys):
    motion, prints = _walk(3)
    bvh = tmp_path / "walk.bvh"
    write_bvh(motion, bvh)
    assert main(["render", str(bvh), "-o", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").read_bytes().startswith(PNG_MAGIC)
    doc = {"fps": motion.fps, "skeleton": motion.skeleton.to_dict(), "root_positions": motion.root_positions.tolist(),
           "rotations": motion.rotations.tolist(),
           "footsteps": [{"foot": f, "position": p.tolist(), "yaw_deg": 0.0} for f, p in prints]}
    js = tmp_path / "walk.json"
    js.write_text(json.dumps(doc))
    loaded, footprints = load_motion(js)
    assert np.allclose(loaded.global_positions(), motion.global_positions(), atol=1e-9)
    assert len(footprints) == len(prints)
    assert main(["render", str(js), "-o", str(tmp_path / "b.png"), "--figures", "5"]) == 0
    assert (tmp_path / "b.png").read_bytes().startswith(PNG_MAGIC)


def test_cli_refuses_other_outputs_and_odd_course_files(tmp_path, capsys):
    from engine.bvh import write_bvh
    from engine.procedural import generate_step
    from service.cli import main

    motion, _ = generate_step({}, "left", 30)
    bvh = tmp_path / "a.bvh"
    write_bvh(motion, bvh)
    assert main(["render", str(bvh), "-o", str(tmp_path / "x.jpg")]) == 2
    assert ".png" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "none.json"), "-o", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err == f"stopy render: {tmp_path / 'none.json'}: No such file or directory\n"  # ("[Errno 2] ...")
    # a title is drawn as written (matplotlib's math text failed on it), a footprint beyond any walk is named
    assert main(["render", str(bvh), "-o", str(tmp_path / "t.png"), "--title", "$$x^_{"]) == 0
    capsys.readouterr()
    for content in ("[1, 2]", '{"footsteps": 5}', '{"footsteps": [7]}', "{",
                    '{"footsteps": [{"foot": "left", "position": [1e300, 0, 0]}]}'):
        course = tmp_path / "course.json"
        course.write_text(content)
        assert main(["render", str(bvh), "-o", str(tmp_path / "x.png"), "--footsteps", str(course)]) == 2, content
        err = capsys.readouterr().err
        assert "Traceback" not in err and ("course.json" in err or "footstep 0" in err), (content, err)


ONE_JOINT = '{"skeleton": {"joints": [{"name": "Hips", "parent": -1, "offset": [0, 0, 0]}]}, "fps": 60, ' \
            '"root_positions": %s, "rotations": %s}'


def _two_joints(name, offset, rotation, more) -> str:
    """A two-frame motion JSON of a root and one joint `name` at `offset` turned by `rotation`, `more` fields after."""
    joints = [{"name": "Hips", "parent": -1, "offset": [0, 0, 0]}, {"name": name, "parent": 0, "offset": offset}]
    return json.dumps({"skeleton": {"joints": joints}, "fps": 60, "root_positions": [[0, 1, 0], [0, 1, 0]],
                       "rotations": [[[0, 0, 0, 1], rotation]] * 2})[:-1] + more + "}"


@pytest.mark.parametrize("name, content, message", [
    ("walk.txt", "x", "expected a .bvh or .json"),
    ("walk.json", "{not json", "not valid JSON"),
    ("walk.json", "[" * 100_000 + "]" * 100_000, "walk.json: not valid JSON (the JSON is nested too deeply)"),  # (a traceback)
    ("walk.json", "[1, 2]", "no frames"),
    # a BVH's fault named its file (it was "2: ..." alone), and one frame was numpy's words about a gradient
    ("walk.bvh", "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0\n", "walk.bvh:4: "),
    ("walk.bvh", "HIERARCHY\nROOT Hips\n{\nOFFSET 0 1 0\nCHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\n"
                 "Frames: 1\nFrame Time: 0.0166667\n0 1 0\n", "walk.bvh: has 1 frame; a contact sheet draws motions of 2"),
    ("walk.json", '{"footsteps": []}', "no frames"),
    ("walk.json", '{"root_positions": [], "fps": 60}', "lacks the field"),
    # each was in matplotlib's or numpy's words (a figure size, unpacking, a gradient)
    ("walk.json", ONE_JOINT % ("[[0, null, 0], [0, 1, 0]]", "[[[0, 0, 0, 1]], [[0, 0, 0, 1]]]"), "must be finite"),
    ("walk.json", ONE_JOINT % ("[[0, 1e308, 0], [0, 1, 0]]", "[[[0, 0, 0, 1]], [[0, 0, 0, 1]]]"), "within ±"),
    ("walk.json", ONE_JOINT % ("[]", "[]"), "2 or more [x, y, z] frames"),
    ("walk.json", ONE_JOINT % ("[[0, 1, 0]]", "[[[0, 0, 0, 1]]]"), "2 or more [x, y, z] frames"),
    ("walk.json", ONE_JOINT % ("[[0, 1, 0], [0, 1, 0]]", "[[[0, 0, 1]], [[0, 0, 1]]]"), "quaternions"),
    # and these in a traceback, or in matplotlib's or numpy's words
    ("walk.json", _two_joints(None, [0, 0, 0], [0, 0, 0, 1], ""), "skeleton.joints[1].name must be a non-empty string"),
    ("walk.json", _two_joints("Spine", [1e308, 0, 0], [0, 0, 0, 1], ""), "skeleton.joints[1].offset must lie within"),
    ("walk.json", _two_joints("Spine", [0, 0], [0, 0, 0, 1], ""), "skeleton.joints[1].offset must be [x, y, z]"),
    ("walk.json", _two_joints("Spine", [0, 1, 0], [0, 0, 0, 1e308], ""), "quaternions of length near 1"),
    ("walk.json", _two_joints("Spine", [0, 1, 0], [0, 0, 0, 1], ', "footsteps": [{"foot": "left", "position": [1, 2]}]'),
     "footstep 0: position must be [x, y, z]"),
])
def test_cli_reports_bad_input(tmp_path, capsys, name, content, message):
    path = tmp_path / name
    path.write_text(content)
    assert main(["render", str(path), "-o", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err
    with pytest.raises(RenderError):
        load_motion(path)


def test_the_sheet_lies_along_the_way_a_walk_goes_even_when_it_turns_back():
    # A walk out 2.6 m and back 2.6 m ends 0.3 m to the side of its start: the start-to-end line put the
    # "along" axis across the walk, and every figure stood in one column.
    from service.render import _plane_frame

    skeleton = _walk(1)[0].skeleton
    t = np.linspace(0.0, 1.0, 200)
    out_and_back = np.stack([0.3 * t, np.zeros_like(t), 2.6 * np.sin(np.pi * t)], axis=-1)
    sideways = np.stack([1.5 * t, np.zeros_like(t), 0.05 * t], axis=-1)
    for path, expected in ((out_and_back, [0.0, 1.0]), (sideways, [1.0, 0.0]), (-sideways, [-1.0, 0.0]),
                           (np.zeros((50, 3)), [0.0, 1.0])):
        rotations = quat.identity((len(path), skeleton.joint_count))
        origin, along = _plane_frame(Motion(skeleton, 60, path, rotations))
        np.testing.assert_allclose(origin, path[0, [0, 2]])
        np.testing.assert_allclose(along, expected, atol=0.05)


def test_a_course_with_a_terrain_draws_the_ground_under_the_walk(tmp_path, capsys):
    import matplotlib.image

    motion, prints = _walk(4, {"rise_m": 0.15, "forward_m": 0.35})
    bvh = tmp_path / "up.bvh"
    write_bvh(motion, bvh)
    zs = np.arange(-1.0, 3.0, 0.05)
    # a stair under each footprint: the ground as high as the footprint standing on it
    heights = np.array([max([p[1] for _, p in prints if p[2] <= z + 0.1] + [0.0]) for z in zs])
    course = {"footsteps": [{"foot": f, "position": p.tolist(), "yaw_deg": 0.0} for f, p in prints],
              "terrain": {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.05, "heights": np.repeat(heights[:, None], 40, 1).tolist()}}}
    path = tmp_path / "course.json"
    drawn = {}
    for with_ground in (True, False):
        doc = course if with_ground else {"footsteps": course["footsteps"]}
        path.write_text(json.dumps(doc))
        out = tmp_path / f"{with_ground}.png"
        assert main(["render", str(bvh), "-o", str(out), "--footsteps", str(path)]) == 0, capsys.readouterr().err
        pixels = matplotlib.image.imread(out)[..., :3]
        drawn[with_ground] = int(np.all(np.abs(pixels - 0.9) < 0.01, axis=-1).sum())  # the ground's light grey
    assert drawn[True] > 3 * drawn[False], drawn  # (without it: the grid's and the footprints' own grey)
    course["terrain"]["heightfield"]["cell_m"] = -1
    path.write_text(json.dumps(course))
    assert main(["render", str(bvh), "-o", str(tmp_path / "x.png"), "--footsteps", str(path)]) == 2
    assert "terrain.heightfield.cell_m" in capsys.readouterr().err
