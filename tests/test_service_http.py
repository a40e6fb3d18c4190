"""HTTP endpoints against the real app and the real default library: answers, formats, errors and limits."""

from __future__ import annotations

import threading
import time

import numpy as np
import orjson
import pytest

from engine.bvh import parse_bvh
from engine.steps import planted_step
from engine.walk import synthesize_walk
from service_support import client, curve_course, service_app, service_settings, straight_course  # noqa: F401 (fixtures)
from walk_support import wall_course

WALK = "/v1/libraries/default/walk"


def field_of(response) -> list[str]:
    detail = response.json()["detail"]
    assert isinstance(detail, list) and detail, detail
    return [item["field"] for item in detail]


def test_a_running_service_blends_with_one_blas_thread(service_app):
    from fastapi.testclient import TestClient
    from threadpoolctl import threadpool_info

    def blas_threads():
        return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]

    with TestClient(service_app) as running:
        assert running.get("/health").status_code == 200
        assert blas_threads() and set(blas_threads()) == {1}  # numpy's OpenBLAS and SciPy's own


# ---- health and libraries -----------------------------------------------------------------------
def test_health_lists_the_default_library(client):
    body = client.get("/health").json()
    assert body["status"] == "ok"
    assert "default" in body["libraries"]
    assert body["failed"] == []


@pytest.mark.parametrize("path", ["/health", "/v1/libraries", "/v1/libraries/default", "/v1/courses", "/"])
def test_head_answers_as_get_without_the_body(client, path):
    got, head = client.get(path), client.head(path)
    assert got.status_code == head.status_code == 200
    assert head.content == b""
    assert head.headers["content-type"] == got.headers["content-type"]
    assert int(head.headers["content-length"]) == len(got.content)


def test_head_of_an_unknown_library_or_a_post_only_route_is_the_get_error(client):
    assert client.head("/v1/libraries/nope").status_code == 404
    assert client.head(WALK).status_code == 405  # walks are POST only, as for GET


@pytest.mark.parametrize("method, path, allowed", [
    ("PUT", "/v1/libraries/default", "DELETE, GET, HEAD"),  # (said `GET`: DELETE is served there too)
    ("PUT", "/v1/libraries", "GET, HEAD, POST"),
    ("GET", WALK, "POST"),
    ("DELETE", "/health", "GET, HEAD"),
    ("POST", "/static/index.html", "GET, HEAD"),  # (the static files' own 405 had an empty Allow)
])
def test_a_method_not_allowed_names_every_method_its_path_takes(client, method, path, allowed):
    response = client.request(method, path)
    assert response.status_code == 405 and response.headers["allow"] == allowed, response.headers


def test_library_list_and_detail(client, default_library):
    listing = client.get("/v1/libraries").json()["libraries"]
    summary = next(item for item in listing if item["id"] == "default")
    assert summary["example_count"] == len(default_library.examples)
    assert [p["name"] for p in summary["parameters"]] == [p.name for p in default_library.parameters]
    for p in summary["parameters"]:
        assert p["min"] <= p["max"]

    detail = client.get("/v1/libraries/default").json()
    joints = detail["skeleton"]["joints"]
    assert len(joints) == default_library.skeleton.joint_count
    assert joints[0]["parent"] == -1 and all(0 <= j["parent"] < i for i, j in enumerate(joints) if i)
    names = {j["name"] for j in joints}
    for foot in ("left", "right"):
        assert {detail["feet"][foot]["ankle"], detail["feet"][foot]["toe"]} <= names
    assert len(detail["examples"]) == summary["example_count"]
    first = detail["examples"][0]
    assert set(first["params"]) == {p["name"] for p in summary["parameters"]}
    assert np.all(np.diff(first["keytimes_s"]) > 0)
    assert "max_error_after" in detail["interpolation"]


def test_unknown_library_is_404_naming_it(client):
    for method, path, body in [
        ("get", "/v1/libraries/nosuch", None),
        ("post", "/v1/libraries/nosuch/walk", {"footsteps": straight_course(3)}),
        ("post", "/v1/libraries/nosuch/step", {"foot": "left"}),
        ("post", "/v1/libraries/nosuch/weights", {"foot": "left"}),
    ]:
        response = client.request(method, path, json=body)
        assert response.status_code == 404, (path, response.text)
        assert "nosuch" in response.json()["detail"]
    for odd in ("%00", "a%00b", "%2e%2e", "..%5c..", "default%00"):  # no folder can hold these: unknown too
        response = client.get(f"/v1/libraries/{odd}")
        assert response.status_code == 404, (odd, response.text)
    long_id = "a" * 5000  # longer than any id may be: unknown as well (it was a 422), and not echoed whole
    for method, path in [("get", ""), ("head", ""), ("post", "/walk"), ("delete", "")]:
        response = client.request(method, f"/v1/libraries/{long_id}{path}", json={"footsteps": straight_course(3)},
                                  headers={"Authorization": f"Bearer {client.app.state.settings.api_key}"})
        assert response.status_code == 404, (method, path, response.text)
        assert method == "head" or ("a" * 50 in response.json()["detail"] and len(response.text) < 500)


# ---- walks ------------------------------------------------------------------------------------
def test_walk_json_is_the_engine_walk(client, default_library):
    course = curve_course(8)
    response = client.post(WALK, json={"footsteps": course, "fps": 50})
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("application/json")
    body = response.json()
    expected = synthesize_walk(default_library, course, fps=50)
    assert body["library"] == "default" and body["fps"] == 50
    assert body["frame_count"] == expected.motion.frame_count == len(body["root_positions"])
    rotations = np.asarray(body["rotations"])
    assert rotations.shape == (body["frame_count"], default_library.skeleton.joint_count, 4)
    np.testing.assert_allclose(np.asarray(body["root_positions"]), expected.motion.root_positions, atol=1e-9)
    np.testing.assert_allclose(rotations, expected.motion.rotations, atol=1e-9)
    assert [s["footstep"] for s in body["steps"]] == [s["footstep"] for s in expected.steps]
    assert [s["foot"] for s in body["steps"]] == [course[s["footstep"]]["foot"] for s in body["steps"]]
    assert body["steps"][-1]["footstep"] == len(course) - 1
    assert body["steps"][-1]["end_frame"] == body["frame_count"] - 1
    assert len(body["skeleton"]["joints"]) == rotations.shape[1]
    assert isinstance(body["metrics"], dict) and body["metrics"]


def test_walk_bvh_is_a_complete_file(client):
    json_body = client.post(WALK, json={"footsteps": straight_course(5)}).json()
    response = client.post(WALK, json={"footsteps": straight_course(5), "format": "bvh"})
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("application/x-bvh")
    motion = parse_bvh(response.text)
    assert motion.frame_count == json_body["frame_count"]
    assert motion.fps == pytest.approx(60)
    np.testing.assert_allclose(motion.root_positions, np.asarray(json_body["root_positions"]), atol=1e-4)


def test_walk_ndjson_lines_hold_the_same_frames(client):
    course = straight_course(6)
    json_body = client.post(WALK, json={"footsteps": course, "fps": 30}).json()
    response = client.post(WALK, json={"footsteps": course, "fps": 30, "format": "ndjson"})
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("application/x-ndjson")
    lines = [orjson.loads(line) for line in response.content.splitlines()]
    header, frames, end = lines[0], lines[1:-1], lines[-1]
    assert header["type"] == "header" and header["library"] == "default" and header["fps"] == 30
    assert len(header["skeleton"]["joints"]) == len(json_body["skeleton"]["joints"])
    assert [f["type"] for f in frames] == ["frame"] * json_body["frame_count"]
    assert [f["index"] for f in frames] == list(range(json_body["frame_count"]))
    np.testing.assert_allclose([f["root"] for f in frames], json_body["root_positions"], atol=1e-9)
    np.testing.assert_allclose([f["rotations"] for f in frames], json_body["rotations"], atol=1e-9)
    assert end["type"] == "end"
    # the same steps; durations to rounding (a batch's weights come from one matrix product, a streamed step's from its own)
    assert [{**st, "duration_s": None} for st in end["steps"]] == [{**st, "duration_s": None} for st in json_body["steps"]]
    assert [st["duration_s"] for st in end["steps"]] == pytest.approx([st["duration_s"] for st in json_body["steps"]], rel=1e-12)
    assert end["metrics"]


@pytest.mark.parametrize("fps, bumps", [(1, 0.0), (30, 0.02)])
def test_walk_ndjson_is_the_json_walk_at_any_fps_and_on_rough_ground(client, fps, bumps):
    # streamed in growing batches: at 1 fps a batch ending on a step without frames raised IndexError mid-stream,
    # and on rough ground the batches' frames differed from the whole walk's by up to 0.26 rad
    course = [{"foot": "left", "position": [0.1, 0, 0], "yaw_deg": 0}, {"foot": "right", "position": [-0.13, -0.14, 0.6], "yaw_deg": 0},
              {"foot": "left", "position": [0.18, -0.22, 1.28], "yaw_deg": 0}, {"foot": "right", "position": [-0.06, -0.2, 1.91], "yaw_deg": 0},
              {"foot": "left", "position": [0.09, -0.13, 2.53], "yaw_deg": 0}, {"foot": "right", "position": [-0.1, -0.1, 3.1], "yaw_deg": 0}]
    heights = (bumps * np.random.default_rng(4).standard_normal((100, 41))).tolist()
    body = {"footsteps": [{**f, "position": [f["position"][0], None, f["position"][2]]} for f in course] if bumps else course,
            "fps": fps, "terrain": {"heightfield": {"origin": [-1, -1], "cell_m": 0.05, "heights": heights}} if bumps else None}
    json_body = client.post(WALK, json=body).json()
    response = client.post(WALK, json={**body, "format": "ndjson"})
    assert response.status_code == 200
    lines = [orjson.loads(line) for line in response.content.splitlines()]
    assert lines[-1]["type"] == "end", lines[-1]
    frames = lines[1:-1]
    np.testing.assert_allclose([f["root"] for f in frames], json_body["root_positions"], atol=1e-9)
    np.testing.assert_allclose([f["rotations"] for f in frames], json_body["rotations"], atol=1e-9)


def test_an_ndjson_walk_that_breaks_mid_stream_says_so_without_its_internals(tmp_path, default_library, caplog):
    from fastapi.testclient import TestClient

    from service_support import make_app, make_settings

    class Breaking:  # the library, except that the second batch of steps fails inside the engine
        calls = 0

        def __getattr__(self, name):
            return getattr(default_library, name)

        def blend_steps(self, params, foot):
            Breaking.calls += 1
            if Breaking.calls > 2:  # the first step alone (one foot), then the next batch
                raise IndexError("index 7 is out of bounds for axis 0 with size 3")
            return default_library.blend_steps(params, foot)

    with TestClient(make_app(make_settings(tmp_path), Breaking())) as breaking:
        response = breaking.post(WALK, json={"footsteps": straight_course(8), "format": "ndjson"})
    lines = [orjson.loads(line) for line in response.content.splitlines()]
    assert response.status_code == 200 and lines[0]["type"] == "header" and lines[1]["type"] == "frame"
    assert lines[-1]["type"] == "error" and "frames" in lines[-1]["detail"]
    assert "IndexError" not in lines[-1]["detail"] and "axis" not in lines[-1]["detail"]
    assert "IndexError" in caplog.text  # the server's log has it


def test_walk_validation_errors_name_the_field(client):
    course = straight_course(4)
    cases = {
        "footsteps": {"footsteps": course[:2]},
        "fps": {"footsteps": course, "fps": 500},
        "format": {"footsteps": course, "format": "fbx"},
        "colour": {"footsteps": course, "colour": "red"},
        "terrain.heightfield.heights": {
            "footsteps": course,
            "terrain": {"heightfield": {"origin": [0, 0], "cell_m": 0.5, "heights": [[0, 0], [0]]}},
        },
        "foot_locking": {"footsteps": course, "foot_locking": "yes"},  # no coercion of strings
        "strict": {"footsteps": course, "strict": 1},
        "terrain.heightfield.heights[0][0]": {  # finite, but a walk over it would overflow
            "footsteps": course,
            "terrain": {"heightfield": {"origin": [0, 0], "cell_m": 1, "heights": [[1e308]]}},
        },
        "terrain.heightfield.cell_m": {  # positive, but half of it is 0 (it was a 500)
            "footsteps": course,
            "terrain": {"heightfield": {"origin": [0, 0], "cell_m": 5e-324, "heights": [[0]]}},
        },
    }
    for field, body in cases.items():
        response = client.post(WALK, json=body)
        assert response.status_code == 422, (field, response.text)
        assert any(f.startswith(field) for f in field_of(response)), (field, response.json())
    footstep_cases = {
        (1, "position[0]"): [{**course[1], "position": ["far", 0, 0]}],
        (2, "foot"): [{**course[2], "foot": "middle"}],
        (0, "position"): [{**course[0], "position": [0, 0]}],
        (3, "yaw_deg"): [{"foot": course[3]["foot"], "position": course[3]["position"]}],
        (2, "position[2]"): [{**course[2], "position": [course[2]["position"][0], 0, "1.3"]}],  # a string is no number
        (1, "yaw_deg"): [{**course[1], "yaw_deg": True}],
        (2, "position[1]"): [{**course[2], "position": [course[2]["position"][0], -2e6, course[2]["position"][2]]}],
    }
    for (index, field), replacement in footstep_cases.items():
        footsteps = course[:index] + replacement + course[index + 1 :]
        response = client.post(WALK, json={"footsteps": footsteps})
        assert response.status_code == 422, (field, response.text)
        items = response.json()["detail"]
        assert any(i["footstep"] == index and i["field"].startswith(field) for i in items), (field, items)


def test_non_finite_numbers_in_raw_json_are_422(client):
    for token in (b"NaN", b"Infinity", b"1e400"):
        raw = orjson.dumps({"footsteps": straight_course(3)}).replace(b"0.0", token, 1)
        response = client.post(WALK, content=raw, headers={"content-type": "application/json"})
        assert response.status_code == 422, token
        assert response.json()["detail"][0]["footstep"] == 0
    broken = client.post(WALK, content=b'{"footsteps": [', headers={"content-type": "application/json"})
    assert broken.status_code == 422
    item = broken.json()["detail"][0]
    assert item["field"] == "body" and item["message"].startswith("not valid JSON at character 15"), item
    # said in words, not Python's (a RecursionError, sys.set_int_max_str_digits)
    for raw, words in ((b"[" * 100_000 + b"]" * 100_000, "the JSON is nested too deeply"),
                       (b'{"footsteps": [], "fps": ' + b"9" * 5000 + b"}", "a number in the JSON has more than 4,300 digits"),
                       (b'{"footsteps": "\xff"}', "the JSON is not valid UTF-8 text (byte 15: invalid start byte)"),
                       (b"\xff\xfe{", "the JSON is not valid UTF-16-LE text (byte 2: truncated data)")):
        unreadable = client.post(WALK, content=raw, headers={"content-type": "application/json"})
        assert unreadable.status_code == 422 and unreadable.json()["detail"][0]["field"] == "body"
        assert unreadable.json()["detail"][0]["message"] == f"the body could not be read: {words}", unreadable.text
    plain = client.post(WALK, content=orjson.dumps({"footsteps": straight_course(3)}), headers={"content-type": "text/plain"})
    assert plain.status_code == 422 and "Content-Type: application/json" in plain.json()["detail"][0]["message"]


def test_engine_errors_name_the_footstep(client):
    course = straight_course(5)
    same_foot = course[:3] + [{**course[3], "foot": course[2]["foot"]}] + course[4:]
    response = client.post(WALK, json={"footsteps": same_foot})
    assert response.status_code == 422
    assert 3 in [item["footstep"] for item in response.json()["detail"]], response.json()

    far = [dict(f) for f in course]
    far[4]["position"] = [far[4]["position"][0], 0.0, far[3]["position"][2] + 25.0]
    response = client.post(WALK, json={"footsteps": far})
    assert response.status_code == 422
    assert 4 in [item["footstep"] for item in response.json()["detail"]], response.json()


def test_a_wall_no_step_clears_is_refused_naming_the_footsteps_over_it(client):
    steps, terrain = wall_course(0.8, 0.1, "take-off")
    response = client.post(WALK, json={"footsteps": steps, "terrain": terrain})
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert {item["footstep"] for item in detail} == {4, 5}, detail  # both feet pass over it
    assert all("rises 0.80 m" in item["message"] for item in detail)
    steps, terrain = wall_course(0.5, 0.1, "take-off")
    assert client.post(WALK, json={"footsteps": steps, "terrain": terrain}).status_code == 200


def test_strict_walk_refuses_out_of_domain_steps_which_are_clamped_otherwise(client):
    course = straight_course(5, stride_m=1.15)
    relaxed = client.post(WALK, json={"footsteps": course})
    assert relaxed.status_code == 200, relaxed.text
    assert any(step["clamped"] for step in relaxed.json()["steps"])
    strict = client.post(WALK, json={"footsteps": course, "strict": True})
    assert strict.status_code == 422
    assert {item["footstep"] for item in strict.json()["detail"]} & {2, 3, 4}


def test_too_many_footsteps_is_refused(client, service_settings):
    course = straight_course(service_settings.max_footsteps + 1, stride_m=0.3)
    response = client.post(WALK, json={"footsteps": course})
    assert response.status_code == 422
    assert field_of(response) == ["footsteps"]
    assert str(service_settings.max_footsteps) in response.json()["detail"][0]["message"]


def test_body_too_large_is_413_by_header_and_by_streamed_size(client, service_settings):
    padding = "x" * (service_settings.max_body_bytes + 10)
    response = client.post(WALK, content=b'{"pad": "' + padding.encode() + b'"}', headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert str(service_settings.max_body_bytes) in response.json()["detail"]

    def chunks():  # no Content-Length: the limit has to count the bytes as they arrive
        yield b'{"footsteps": [], "pad": "'
        for _ in range(service_settings.max_body_bytes // 10_000 + 2):
            yield b"y" * 10_000
        yield b'"}'

    response = client.post(WALK, content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413


def test_a_compressed_body_is_415_naming_its_encoding_and_an_identity_one_is_read(client):
    import gzip

    body = orjson.dumps({"footsteps": straight_course(3)})
    for encoding, content in (("gzip", gzip.compress(body)), ("br", body)):  # (gzip was "not valid UTF-8, byte 1")
        response = client.post(WALK, content=content, headers={"content-type": "application/json", "content-encoding": encoding})
        assert response.status_code == 415 and f"Content-Encoding '{encoding}'" in response.json()["detail"], response.text
    plain = client.post(WALK, content=body, headers={"content-type": "application/json", "content-encoding": "identity"})
    assert plain.status_code == 200, plain.text


# ---- one step, weights ---------------------------------------------------------------------------
def test_step_in_its_own_frame_and_clamping(client, default_library):
    typical = {p.name: p.typical for p in default_library.parameters}
    response = client.post("/v1/libraries/default/step", json={"foot": "right", "params": typical, "fps": 60})
    assert response.status_code == 200, response.text
    body = response.json()
    step = body["steps"][0]
    assert step["foot"] == "right" and step["clamped"] is False
    assert step["end_frame"] == body["frame_count"] - 1 == len(body["rotations"]) - 1
    expected, keytimes, _ = planted_step(default_library, typical, "right", 60)  # planted, as in a walk
    np.testing.assert_allclose(np.asarray(body["rotations"]), expected.rotations, atol=1e-9)
    np.testing.assert_allclose(body["metrics"]["keytimes_s"], keytimes, atol=1e-12)
    assert body["metrics"]["foot_locking"] is True and len(body["metrics"]["footprints"]) == 3

    raw = client.post("/v1/libraries/default/step", json={"foot": "right", "params": typical, "foot_locking": False})
    assert raw.status_code == 200, raw.text
    blend = default_library.blend(typical, "right")
    np.testing.assert_allclose(np.asarray(raw.json()["rotations"]), blend.to_motion(60).rotations, atol=1e-9)
    assert raw.json()["metrics"]["foot_locking"] is False

    forward = default_library.parameters[0]
    far = client.post("/v1/libraries/default/step", json={"foot": "left", "params": {forward.name: forward.max + 0.3}})
    assert far.status_code == 200
    assert far.json()["steps"][0]["clamped"] is True
    assert far.json()["steps"][0]["params"][forward.name] == pytest.approx(forward.max)
    assert far.json()["steps"][0]["requested"][forward.name] == pytest.approx(forward.max + 0.3)
    # beyond any step's reach, as a walk refuses it: the parameter named (as a walk names its footstep)
    for params, field in (({forward.name: forward.max + 5}, f"params.{forward.name}"), ({"turn_deg": 720.0}, "params.turn_deg"),
                          ({"forward_m": 1.3, "lateral_m": 0.6}, "params")):
        for locking in (True, False):
            refused = client.post("/v1/libraries/default/step", json={"foot": "left", "params": params, "foot_locking": locking})
            assert refused.status_code == 422 and field_of(refused) == [field], refused.text
            assert "no step anyone can take" in refused.json()["detail"][0]["message"]
    # just past a limit, the value is shown to as many digits as set it apart ("1.8 ... (from -0.3 to 1.8)" before)
    refused = client.post("/v1/libraries/default/step", json={"foot": "left", "params": {"forward_m": 1.8004}})
    assert refused.status_code == 422 and "forward_m = 1.8004 is no step" in refused.json()["detail"][0]["message"]
    footsteps = [{"foot": f, "position": [0.0, 0.0, z], "yaw_deg": 0.0} for f, z in (("left", 0), ("right", 1.3504), ("left", 2.7))]
    refused = client.post("/v1/libraries/default/walk", json={"footsteps": footsteps})
    assert refused.status_code == 422 and "footprints lie 1.3504 m apart" in refused.text, refused.text

    bvh = client.post("/v1/libraries/default/step", json={"foot": "left", "format": "bvh"})
    assert parse_bvh(bvh.text).frame_count == client.post("/v1/libraries/default/step", json={"foot": "left"}).json()["frame_count"]

    unknown = client.post("/v1/libraries/default/step", json={"foot": "left", "params": {"speed": 1.0}})
    assert unknown.status_code == 422 and field_of(unknown) == ["params.speed"]


def test_weights_name_the_examples(client, default_library):
    example = default_library.examples[0]
    params = dict(zip([p.name for p in default_library.parameters], map(float, example.params)))
    response = client.post("/v1/libraries/default/weights", json={"foot": example.foot, "params": params})
    assert response.status_code == 200, response.text
    body = response.json()
    names = {e.name for e in default_library.examples}
    assert {w["example"] for w in body["weights"]} <= names
    expected = dict(default_library.weights(params, example.foot))
    assert {w["example"]: w["weight"] for w in body["weights"]} == pytest.approx(expected)
    assert sum(w["weight"] for w in body["weights"]) == pytest.approx(1.0, abs=1e-6)
    assert client.post("/v1/libraries/default/weights", json={"foot": "up"}).status_code == 422


@pytest.mark.parametrize("params", [{"forward_m": 5.0}, {"turn_deg": 136.0}, {"forward_m": 1e308}])
def test_weights_refuse_the_parameters_no_step_can_take_as_a_step_does(client, params):
    """They were weighed at the clamped parameters, where /step refuses them."""
    answers = [client.post(f"/v1/libraries/default/{what}", json={"foot": "left", "params": params}) for what in ("step", "weights")]
    assert [a.status_code for a in answers] == [422, 422], [a.text for a in answers]
    assert answers[0].json()["detail"] == answers[1].json()["detail"]
    assert next(iter(params)) in answers[1].json()["detail"][0]["message"]


def test_the_live_path_over_plain_http_says_it_is_a_websocket(client):
    response = client.get("/v1/libraries/default/live")
    assert response.status_code == 426 and response.headers["upgrade"] == "websocket"
    assert "WebSocket" in response.json()["detail"]


def test_the_openapi_document_declares_the_415_and_the_courses_404_body(client):
    paths = client.get("/openapi.json").json()["paths"]
    for path, operation in ((p, o) for p, ops in paths.items() for m, o in ops.items() if m == "post"):
        assert "415" in operation["responses"], path
    assert "application/json" in paths["/v1/courses/{name}"]["get"]["responses"]["404"]["content"]
    assert "426" in paths["/v1/libraries/{id}/live"]["get"]["responses"]


def test_concurrent_walks_get_their_own_answers(client):
    from concurrent.futures import ThreadPoolExecutor

    courses = [straight_course(4 + i % 3, stride_m=0.55 + 0.05 * i) for i in range(6)]
    expected = [client.post(WALK, json={"footsteps": c}).json()["root_positions"] for c in courses]
    with ThreadPoolExecutor(max_workers=6) as pool:
        answers = list(pool.map(lambda c: client.post(WALK, json={"footsteps": c}), courses))
    assert [a.status_code for a in answers] == [200] * len(courses)
    for answer, roots in zip(answers, expected):
        np.testing.assert_allclose(answer.json()["root_positions"], roots, atol=1e-12)


def test_step_as_ndjson(client):
    body = client.post("/v1/libraries/default/step", json={"foot": "left"}).json()
    streamed = client.post("/v1/libraries/default/step", json={"foot": "left", "format": "ndjson"})
    lines = [orjson.loads(line) for line in streamed.content.splitlines()]
    assert lines[0]["type"] == "header" and lines[-1]["type"] == "end"
    np.testing.assert_allclose([f["rotations"] for f in lines[1:-1]], body["rotations"], atol=1e-12)
    assert lines[-1]["steps"] == body["steps"]


def test_a_walk_longer_than_max_frames_is_refused_before_any_frame(tmp_path, default_library):
    from fastapi.testclient import TestClient

    from service_support import make_app, make_settings

    settings = make_settings(tmp_path, max_frames=300)
    course = straight_course(12)
    with TestClient(make_app(settings, default_library)) as small:
        fits = small.post(WALK, json={"footsteps": course[:6], "fps": 60})
        assert fits.status_code == 200 and fits.json()["frame_count"] <= 300
        for fmt in ("json", "ndjson", "bvh"):
            refused = small.post(WALK, json={"footsteps": course, "fps": 60, "format": fmt})
            assert refused.status_code == 422, (fmt, refused.text)
            item = refused.json()["detail"][0]
            assert item["field"] == "footsteps" and "300" in item["message"] and "lower fps" in item["message"]
        with small.websocket_connect("/v1/libraries/default/live") as ws:
            ws.send_json({"type": "start", "footsteps": course[:2], "fps": 60})
            assert [ws.receive_json()["type"] for _ in range(2)] == ["header", "step"]
            answers = []
            for footstep in course[2:]:
                ws.send_json({"type": "footstep", "footstep": footstep})
                answers.append(ws.receive_json())
            kinds = [a["type"] for a in answers]
            refused = kinds.index("error")  # once the walk would pass 300 frames; the walk stays usable
            assert refused > 0 and set(kinds[:refused]) == {"step"}
            item = answers[refused]["detail"][0]  # named as the footstep-count limit is (it said field "footsteps")
            assert item["footstep"] == refused + 2 and item["field"] == "footstep" and "300" in item["message"], item
            ws.send_json({"type": "end"})
            end = ws.receive_json()
            assert end["type"] == "end" and end["metrics"]["frame_count"] <= 300


class ThreadWatchingLibrary:
    """A library that records, on every blend, the thread it runs on and how many blends run at once."""

    def __init__(self, library):
        self._library, self.threads, self.running, self.most = library, [], 0, 0
        self._lock = threading.Lock()
        self.meet: threading.Barrier | None = None  # when set, its parties' worth of next blends wait there
        self._to_meet = 0

    def __getattr__(self, name):
        return getattr(self._library, name)

    def blend_steps(self, params, foot):
        with self._lock:
            self.threads.append(threading.current_thread().name)
            self.running += 1
            self.most = max(self.most, self.running)
            meet = None
            if self.meet is not None:
                if self._to_meet == 0:
                    self._to_meet = self.meet.parties
                meet = self.meet
                self._to_meet -= 1
                if self._to_meet == 0:
                    self.meet = None  # the last to arrive: later blends do not wait
        try:
            if meet is not None:
                meet.wait()  # only as many blends as the synthesis threads can meet here
            time.sleep(0.01)  # long enough for blends of other requests to overlap, were they let
            return self._library.blend_steps(params, foot)
        finally:
            with self._lock:
                self.running -= 1


def test_every_walk_and_step_is_synthesised_on_the_synthesis_threads(tmp_path, default_library):
    """JSON, BVH and NDJSON walks, steps and live steps all run on the app's synthesis threads (never on the request
    threads or the event loop), and STOPY_MAX_PARALLEL_SYNTHESIS bounds how many run at once."""
    from concurrent.futures import ThreadPoolExecutor

    from fastapi.testclient import TestClient

    from service_support import make_app, make_settings

    app = make_app(make_settings(tmp_path, max_parallel_synthesis=2), default_library)
    watched = ThreadWatchingLibrary(default_library)
    app.state.registry.add("watched", watched)
    course = straight_course(8)
    walk = "/v1/libraries/watched/walk"
    with TestClient(app) as test_client:
        lines = test_client.post(walk, json={"footsteps": course, "format": "ndjson"}).text.splitlines()
        assert orjson.loads(lines[-1])["type"] == "end"
        assert test_client.post(walk, json={"footsteps": course, "format": "bvh"}).status_code == 200
        step = test_client.post("/v1/libraries/watched/step", json={"params": {"forward_m": 0.6}, "foot": "left"})
        assert step.status_code == 200, step.text
        with test_client.websocket_connect("/v1/libraries/watched/live") as ws:
            ws.send_json({"type": "start", "footsteps": course[:2]})
            assert ws.receive_json()["type"] == "header" and ws.receive_json()["type"] == "step"
            ws.send_json({"type": "footstep", "footstep": course[2]})
            assert ws.receive_json()["type"] == "step"
            ws.send_json({"type": "end"})
            assert ws.receive_json()["type"] == "end"
        watched.meet = threading.Barrier(2, timeout=10)  # two blends at once, or the walk fails
        with ThreadPoolExecutor(6) as clients:  # six walks at once
            answers = list(clients.map(lambda _: test_client.post(walk, json={"footsteps": course}).status_code, range(6)))
    assert answers == [200] * 6
    assert watched.threads and all(name.startswith("synthesis") for name in watched.threads), set(watched.threads)
    assert len(set(watched.threads)) <= 2 and watched.most == 2


@pytest.mark.parametrize("path", [WALK, "/v1/libraries/default/step", "/v1/libraries/default/weights"])
def test_a_request_with_no_body_is_told_so(client, path):
    response = client.post(path)  # (it was "Field required", of no field named)
    assert response.status_code == 422
    item = response.json()["detail"][0]
    assert item["field"] == "body" and item["message"].startswith("the request has no body"), item
