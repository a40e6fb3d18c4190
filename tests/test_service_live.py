"""`WS /v1/libraries/{id}/live`: header after start, one step message per footstep, errors that keep the line open."""

from __future__ import annotations

import json

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from service_support import (client, curve_course, make_app, make_settings, service_app, service_settings,  # noqa: F401 (fixtures)
                             straight_course)

LIVE = "/v1/libraries/default/live"


def live_walk(client, course, fps=60):
    """Run a whole live walk; -> (header, step messages, end message)."""
    with client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": fps})
        header = ws.receive_json()
        steps = [ws.receive_json()]  # the first step lands on footstep 1: known as soon as the walk starts
        for footstep in course[2:]:
            ws.send_json({"type": "footstep", "footstep": footstep})
            steps.append(ws.receive_json())
        ws.send_json({"type": "end"})
        end = ws.receive_json()
    return header, steps, end


def test_live_walk_step_by_step(client, default_library):
    course = curve_course(7)
    header, steps, end = live_walk(client, course)
    assert header["type"] == "header" and header["fps"] == 60 and header["library"] == "default"
    assert len(header["skeleton"]["joints"]) == default_library.skeleton.joint_count
    next_frame = 0
    for index, step in enumerate(steps, start=1):
        assert step["type"] == "step" and step["footstep"] == index, step
        assert step["foot"] == course[index]["foot"]
        assert step["start_frame"] == next_frame  # frames continue without gaps or repeats
        root = np.asarray(step["root_positions"])
        rotations = np.asarray(step["rotations"])
        assert root.shape[1:] == (3,) and len(root) > 5
        assert rotations.shape == (len(root), default_library.skeleton.joint_count, 4)
        np.testing.assert_allclose(np.linalg.norm(rotations, axis=-1), 1.0, atol=1e-6)
        assert set(step["params"]) == {p.name for p in default_library.parameters}
        assert isinstance(step["clamped"], bool)
        assert step["end_frame"] == next_frame + len(root) - 1
        next_frame += len(root)
    assert end["type"] == "end" and end["metrics"]["frame_count"] == next_frame + len(end.get("root_positions", []))
    assert [s["footstep"] for s in end["steps"]] == list(range(1, len(course)))


def test_live_frames_are_the_walk_frames(client):
    """The live walk is causal, so stepping it one message at a time gives the HTTP walk's frames."""
    course = straight_course(6)
    _, steps, end = live_walk(client, course, fps=50)
    walk = client.post("/v1/libraries/default/walk", json={"footsteps": course, "fps": 50}).json()
    root = np.concatenate([np.asarray(s["root_positions"]) for s in steps] + [np.reshape(end.get("root_positions", []), (-1, 3))])
    rotations = np.concatenate([np.asarray(s["rotations"]) for s in steps] + [np.reshape(end.get("rotations", []), (-1,) + np.shape(walk["rotations"])[1:])])
    np.testing.assert_allclose(root, walk["root_positions"], atol=1e-9)
    np.testing.assert_allclose(rotations, walk["rotations"], atol=1e-9)


def test_a_second_start_begins_a_new_walk(client):
    """A `start` during a walk drops it and begins another from its own footsteps (a character set down
    elsewhere), on the same connection and place: frames from 0, as a fresh connection would get them."""
    course, other = straight_course(5), curve_course(5)
    _, fresh_steps, fresh_end = live_walk(client, other)
    with client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 60})
        ws.receive_json(), ws.receive_json()
        ws.send_json({"type": "footstep", "footstep": course[2]})
        assert ws.receive_json()["footstep"] == 2
        ws.send_json({"type": "start", "footsteps": other[:2], "fps": 60})
        assert ws.receive_json()["type"] == "header"
        steps = [ws.receive_json()]
        for footstep in other[2:]:
            ws.send_json({"type": "footstep", "footstep": footstep})
            steps.append(ws.receive_json())
        ws.send_json({"type": "end"})
        end = ws.receive_json()
    assert [s["start_frame"] for s in steps] == [s["start_frame"] for s in fresh_steps] and steps[0]["start_frame"] == 0
    np.testing.assert_allclose(np.concatenate([s["rotations"] for s in steps]), np.concatenate([s["rotations"] for s in fresh_steps]), atol=1e-12)
    assert end["metrics"]["frame_count"] == fresh_end["metrics"]["frame_count"]


@pytest.mark.parametrize("refused", [
    {"footsteps": "impossible"},  # refused by the engine: a step of 5 m
    {"fps": 1000},  # refused as a message: its fields (these kept the walk before it going)
    {"footsteps": "one"},
    {"pace": "brisk"},
])
def test_a_refused_start_drops_the_walk_before_it_too(client, refused):
    """Footsteps sent after a new start that was refused are not taken as the old walk's (they were)."""
    course = straight_course(5)
    start = {"type": "start", "footsteps": course[:2], "fps": 60}
    footsteps = {"impossible": [course[0], {**course[1], "position": [0, 0, 5]}], "one": course[:1]}
    with client.websocket_connect(LIVE) as ws:
        ws.send_json(start)
        ws.receive_json(), ws.receive_json()
        ws.send_json({"type": "footstep", "footstep": course[2]})
        assert ws.receive_json()["footstep"] == 2
        ws.send_json({**start, **refused, "footsteps": footsteps.get(refused.get("footsteps"), start["footsteps"])})
        error = ws.receive_json()
        assert error["type"] == "error", error
        ws.send_json({"type": "footstep", "footstep": course[3]})
        assert "start" in ws.receive_json()["detail"]  # no walk is open
        ws.send_json(start)
        assert ws.receive_json()["type"] == "header"


def test_a_message_of_no_known_type_is_not_repeated_back_whole(client):
    with client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "x" * 100_000})
        error = ws.receive_json()
    assert error["type"] == "error" and "'type' must be one of" in error["detail"] and len(error["detail"]) < 200


def test_a_strict_live_walk_refuses_a_clamped_footstep_and_goes_on(client):
    course = straight_course(5)
    too_long = {**course[3], "position": [course[3]["position"][0], 0.0, course[2]["position"][2] + 1.2]}
    with client.websocket_connect(LIVE) as ws:
        for strict in (False, True):
            ws.send_json({"type": "start", "footsteps": course[:2], "fps": 60, "strict": strict})
            ws.receive_json(), ws.receive_json()
            ws.send_json({"type": "footstep", "footstep": course[2]})
            assert ws.receive_json()["footstep"] == 2
            ws.send_json({"type": "footstep", "footstep": too_long})
            answer = ws.receive_json()
            if strict:
                assert answer["type"] == "error" and answer["detail"][0]["footstep"] == 3, answer
                assert "forward_m" in answer["detail"][0]["message"], answer
                ws.send_json({"type": "footstep", "footstep": course[3]})
                answer = ws.receive_json()
                assert answer["type"] == "step" and not answer["clamped"], answer
            else:
                assert answer["type"] == "step" and answer["clamped"], answer


def test_binary_messages_are_read_as_utf8_json_text_and_sized_by_their_bytes(tmp_path, default_library):
    from fastapi.testclient import TestClient

    course = straight_course(4)
    settings = make_settings(tmp_path, max_body_bytes=10_000)
    with TestClient(make_app(settings, default_library)) as test_client, test_client.websocket_connect(LIVE) as ws:
        ws.send_bytes(b"\xff" * 6_000)  # within the limit as bytes (it was said to be over it: 18,000 as text)
        assert ws.receive_json() == {"type": "error", "detail": "not JSON: the JSON is not valid UTF-8 text (byte 0: "
                                                                "invalid start byte)"}
        ws.send_bytes(b"\xff" * 10_001)
        assert "STOPY_MAX_BODY_BYTES" in ws.receive_json()["detail"]
        ws.send_bytes(json.dumps({"type": "start", "footsteps": course[:2], "fps": 60}).encode())
        assert ws.receive_json()["type"] == "header"


def test_bad_messages_get_errors_and_the_connection_stays_usable(client):
    course = straight_course(5)
    with client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "footstep", "footstep": course[2]})  # before start
        assert "start" in ws.receive_json()["detail"]
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 1000})
        assert ws.receive_json()["type"] == "error"
        ws.send_json({"type": "start", "footsteps": course[:2]})
        assert ws.receive_json()["type"] == "header"
        assert ws.receive_json()["footstep"] == 1
        ws.send_json({"type": "end"})  # too early: a walk needs three footsteps
        assert ws.receive_json()["detail"][0]["field"] == "footsteps"
        ws.send_json({"type": "footstep", "footstep": course[2]})
        assert ws.receive_json()["footstep"] == 2

        ws.send_text("this is not json")
        assert "JSON" in ws.receive_json()["detail"]
        digits = '{"type": "footstep", "footstep": ' + "1" * 5000 + "}"  # (it was "number is infinity ... double")
        for text, says in ((digits, "not JSON: a number in the JSON has more than 4,300 digits"),
                           ("[" * 100_000 + "]" * 100_000, "not JSON: the JSON is nested too deeply")):
            ws.send_text(text)
            assert ws.receive_json() == {"type": "error", "detail": says}
        for kind in ("dance", ["start"], {"a": 1}, 1, None):
            ws.send_json({"type": kind})
            error = ws.receive_json()
            assert error["type"] == "error" and "'type' must be one of" in error["detail"], (kind, error)
        ws.send_json({"type": "footstep", "footstep": {**course[3], "position": [0, 0]}})
        error = ws.receive_json()
        assert error["type"] == "error" and error["detail"][0]["field"].startswith("position")
        assert error["detail"][0]["footstep"] == 3
        ws.send_json({"type": "footstep", "footstep": {**course[3], "foot": course[2]["foot"]}})
        error = ws.receive_json()
        assert error["type"] == "error" and error["detail"][0]["footstep"] == 3, error
        for number in ("NaN", "-Infinity"):  # no JSON, but the field is named, as over HTTP (it was "not JSON ... char 63")
            ws.send_text('{"type": "footstep", "footstep": {"foot": "%s", "position": [%s, 0, 2], "yaw_deg": 0}}'
                         % (course[3]["foot"], number))
            error = ws.receive_json()
            assert error["detail"][0]["footstep"] == 3 and error["detail"][0]["field"] == "position[0]", error
            assert "finite" in error["detail"][0]["message"], error

        ws.send_json({"type": "footstep", "footstep": course[3]})  # still usable: the walk goes on
        step = ws.receive_json()
        assert step["type"] == "step" and step["footstep"] == 3
        ws.send_json({"type": "end"})
        assert ws.receive_json()["type"] == "end"


def test_unknown_library_closes_with_an_error(client):
    with client.websocket_connect("/v1/libraries/nosuch/live") as ws:
        assert "nosuch" in ws.receive_json()["detail"]
        with pytest.raises(WebSocketDisconnect):
            ws.receive_json()


def test_a_live_walk_keeps_the_servers_limits(tmp_path, default_library):
    """The terrain size, fps and body size limits of the HTTP walk hold for a live walk's messages too."""
    from fastapi.testclient import TestClient

    course = straight_course(4)
    terrain = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 1.0, "heights": [[0.0] * 3] * 3}}
    settings = make_settings(tmp_path, max_terrain_cells=4, fps_max=30)
    with TestClient(make_app(settings, default_library)) as test_client, test_client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30, "terrain": terrain})
        error = ws.receive_json()
        assert error["type"] == "error", error
        assert error["detail"][0]["field"] == "terrain.heightfield.heights" and "at most 4" in error["detail"][0]["message"]
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 50})
        error = ws.receive_json()
        assert error["type"] == "error" and error["detail"][0]["field"] == "fps", error
        tiny = {"heightfield": {"origin": [0.0, 0.0], "cell_m": 5e-324, "heights": [[0.0]]}}  # it broke the connection
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30, "terrain": tiny})
        error = ws.receive_json()
        assert error["type"] == "error" and error["detail"][0]["field"] == "terrain.heightfield.cell_m", error
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30, "padding": " " * settings.max_body_bytes})
        error = ws.receive_json()  # a message is no larger than a walk's body may be (4-16 MB were read)
        assert error["type"] == "error" and "STOPY_MAX_BODY_BYTES" in error["detail"], error
        ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
        assert ws.receive_json()["type"] == "header"


def test_an_internal_error_is_said_and_closes_the_walk(tmp_path, default_library, caplog):
    """A fault of the server's own (the input was checked) is logged, sent as an error and the socket closed with
    1011; it had dropped the connection with neither (a terrain whose cell size halved to 0 did it)."""
    from fastapi.testclient import TestClient

    class Breaking:
        def __getattr__(self, name):
            return getattr(default_library, name)

        def blend_steps(self, params, foot):
            raise IndexError("index 7 is out of bounds for axis 0 with size 3")

    with TestClient(make_app(make_settings(tmp_path), Breaking())) as test_client, test_client.websocket_connect(LIVE) as ws:
        ws.send_json({"type": "start", "footsteps": straight_course(2), "fps": 30})
        error = ws.receive_json()
        assert error["type"] == "error" and "internal error: IndexError" in str(error["detail"]), error
        assert "axis" not in str(error["detail"])
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 1011
    assert "axis 0" in caplog.text  # the server's log has it


def test_live_walks_open_at_once_are_capped_and_a_closed_one_frees_its_place(tmp_path, default_library):
    # Each open live walk holds its frames (up to STOPY_MAX_FRAMES, ~46 MB): 12 of them took 550 MB, and
    # nothing bounded how many a client could open. A connection that has not started a walk holds none.
    from fastapi.testclient import TestClient

    course = straight_course(4)
    settings = make_settings(tmp_path, max_live_sessions=2)
    with TestClient(make_app(settings, default_library)) as test_client:
        with test_client.websocket_connect(LIVE) as first, test_client.websocket_connect(LIVE) as second:
            for ws in (first, second):
                ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
                assert ws.receive_json()["type"] == "header"
            with test_client.websocket_connect(LIVE) as third:
                third.send_json({"type": "start", "footsteps": course[:2], "fps": 30})  # counted from its start
                error = third.receive_json()
                assert error["type"] == "error" and "STOPY_MAX_LIVE_SESSIONS" in error["detail"], error
                with pytest.raises(WebSocketDisconnect) as closed:
                    third.receive_json()
                assert closed.value.code == 1013
        header, steps, end = live_walk(test_client, course, fps=30)  # both closed: places again
        assert header["type"] == "header" and end["type"] == "end" and len(steps) == len(course) - 1
        # a start the engine refuses (feet that do not alternate) holds no place
        same_foot = [course[0], {**course[1], "foot": course[0]["foot"]}]
        with test_client.websocket_connect(LIVE) as refused:
            refused.send_json({"type": "start", "footsteps": same_foot, "fps": 30})
            assert refused.receive_json()["type"] == "error"
            with test_client.websocket_connect(LIVE) as first, test_client.websocket_connect(LIVE) as second:
                for ws in (first, second):
                    ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
                    assert ws.receive_json()["type"] == "header"


def test_a_live_walk_that_sends_nothing_for_the_idle_time_is_closed_and_frees_its_place(tmp_path, default_library):
    # An idle client kept its place as long as it stayed connected: 16 of them locked every other live walk out.
    from fastapi.testclient import TestClient

    course = straight_course(4)
    settings = make_settings(tmp_path, max_live_sessions=1, live_idle_s=0.3)
    with TestClient(make_app(settings, default_library)) as test_client:
        with test_client.websocket_connect(LIVE) as idle:
            idle.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
            assert [idle.receive_json()["type"] for _ in range(2)] == ["header", "step"]
            error = idle.receive_json()  # nothing more sent: the server speaks first
            assert error == {"type": "error", "detail": "no message for 0.3 s: the live walk is closed (STOPY_LIVE_IDLE_S)"}
            with pytest.raises(WebSocketDisconnect) as closed:
                idle.receive_json()
            assert closed.value.code == 1008
        header, steps, end = live_walk(test_client, course, fps=30)  # its place is free again
        assert end["type"] == "end" and len(steps) == len(course) - 1


def test_a_reply_the_client_does_not_take_lets_the_walk_go(monkeypatch):
    # A client that sends footsteps and never reads the replies kept its place for as long as it stayed
    # connected: the server waited on a full socket, so no ping timeout ever fired.
    import asyncio

    from service.routers import live

    class Unread:
        async def send_text(self, text):
            await asyncio.sleep(3600)  # the socket's buffer is full: the send never completes

    monkeypatch.setattr(live, "SEND_TIMEOUT_S", 0.05)
    with pytest.raises(live._Stalled):
        asyncio.run(live._send(Unread(), "{}"))


def test_after_its_end_a_connection_walks_again_and_holds_no_place_meanwhile(tmp_path, default_library):
    """The server closed the connection after `end`: a game ending one walk and starting the next could not."""
    from fastapi.testclient import TestClient

    course = straight_course(4)
    with TestClient(make_app(make_settings(tmp_path, max_live_sessions=1), default_library)) as test_client:
        fresh = live_walk(test_client, course, fps=30)
        with test_client.websocket_connect(LIVE) as ws:
            for _ in range(2):
                ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
                header, steps = ws.receive_json(), [ws.receive_json()]
                for footstep in course[2:]:
                    ws.send_json({"type": "footstep", "footstep": footstep})
                    steps.append(ws.receive_json())
                ws.send_json({"type": "end"})
                assert (header, steps, ws.receive_json()) == fresh
                ws.send_json({"type": "footstep", "footstep": course[2]})
                assert "start" in ws.receive_json()["detail"]  # the walk is over
                assert live_walk(test_client, course, fps=30) == fresh  # its place is free for another connection
            ws.send_json({"type": "start", "footsteps": course[:2], "fps": 30})
            assert ws.receive_json()["type"] == "header"
            ws.receive_json()
            ws.send_json({"type": "start", "footsteps": course[:2], "fps": 1000})  # refused: no walk, and no place
            assert ws.receive_json()["type"] == "error"
            assert live_walk(test_client, course, fps=30) == fresh


@pytest.mark.parametrize("path", ["/v1/libraries/default/live/", "/v1/libraries/default/walk", "/live"])
def test_a_websocket_to_a_path_that_has_none_is_a_404_naming_the_live_path(client, path):
    """It was a bare 403 from the server, as if the walk were forbidden."""
    from starlette.testclient import WebSocketDenialResponse

    with pytest.raises(WebSocketDenialResponse) as denied:
        with client.websocket_connect(path):
            pass
    assert denied.value.status_code == 404 and "/v1/libraries/{id}/live" in denied.value.json()["detail"]
    assert client.get("/nowhere").status_code == 404  # (and HTTP's not-found is as it was)


@pytest.mark.parametrize("allowed", ["", "http://Game.Example:5173/"])  # (as written by hand: it matched no page)
def test_pages_of_other_origins_reach_the_api_and_live_walks_only_when_allowed(tmp_path, default_library, allowed):
    # The API sent no CORS headers (a game served from its own dev server could not call it), while any page a
    # user opened could take the live walks.
    from fastapi.testclient import TestClient
    from starlette.testclient import WebSocketDenialResponse

    game, other = "http://game.example:5173", "http://elsewhere.example"
    with TestClient(make_app(make_settings(tmp_path, cors_origins=allowed), default_library)) as test_client:
        preflight = test_client.options("/v1/libraries/default/walk", headers={
            "Origin": game, "Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "content-type"})
        listing = test_client.get("/v1/libraries", headers={"Origin": game})
        if allowed:
            assert preflight.status_code == 200 and preflight.headers["access-control-allow-origin"] == game
            assert listing.headers["access-control-allow-origin"] == game
        else:
            assert "access-control-allow-origin" not in listing.headers
        assert "access-control-allow-origin" not in test_client.get("/v1/libraries", headers={"Origin": other}).headers
        if allowed:  # a refused preflight is an error as every other, in JSON (it was plain text), naming the
            # setting where the origin is what is refused
            refused = test_client.options("/v1/libraries/default/walk", headers={
                "Origin": other, "Access-Control-Request-Method": "POST"})
            assert refused.status_code == 400 and "STOPY_CORS_ORIGINS" in refused.json()["detail"], refused.text
            odd = test_client.options("/v1/libraries/default/walk", headers={
                "Origin": game, "Access-Control-Request-Method": "POST", "Access-Control-Request-Private-Network": "true"})
            assert odd.status_code == 400 and odd.json()["detail"] == "Disallowed CORS private-network", odd.text
        # behind a proxy that sets the Host it asks for, a page of the proxy's origin is the server's own
        proxied = "https://stopy.example.com"
        for origin, welcome in ((None, True), ("http://testserver", True), (game, bool(allowed)), (other, False),
                                (proxied, True), (proxied + ".evil", False)):
            headers = {} if origin is None else {"Origin": origin}
            if origin is not None and origin.startswith(proxied):
                headers["X-Forwarded-Host"] = "stopy.example.com"
            if welcome:
                with test_client.websocket_connect("/v1/libraries/default/live", headers=headers) as ws:
                    ws.send_json({"type": "start", "footsteps": curve_course(2)})
                    assert ws.receive_json()["type"] == "header", origin
            else:
                with pytest.raises(WebSocketDenialResponse) as denied:
                    with test_client.websocket_connect("/v1/libraries/default/live", headers=headers):
                        pass
                assert denied.value.status_code == 403 and "STOPY_CORS_ORIGINS" in denied.value.json()["detail"]


def test_a_start_after_its_library_is_deleted_is_refused(tmp_path, default_library, saved_library_files):
    # A live connection kept walking a library deleted since it opened: its next start got a header and steps.
    from fastapi.testclient import TestClient

    from service_support import AUTH, straight_course

    settings = make_settings(tmp_path)
    for name, content in saved_library_files:
        (settings.library_dir / "mine" / name).parent.mkdir(parents=True, exist_ok=True)
        (settings.library_dir / "mine" / name).write_bytes(content)
    with TestClient(make_app(settings, default_library)) as test_client:
        with test_client.websocket_connect("/v1/libraries/mine/live") as ws:
            course = straight_course(3)
            ws.send_json({"type": "start", "footsteps": course[:2]})
            first = ws.receive_json()
            assert first["type"] == "header", first
            ws.receive_json()  # the step landing on the second footstep
            ws.send_json({"type": "footstep", "footstep": course[2]})
            assert ws.receive_json()["type"] == "step"
            ws.send_json({"type": "end"})
            assert ws.receive_json()["type"] == "end"
            assert test_client.delete("/v1/libraries/mine", headers=AUTH).status_code == 204
            ws.send_json({"type": "start", "footsteps": straight_course(2)})
            reply = ws.receive_json()
            assert reply["type"] == "error" and "no longer served" in reply["detail"], reply
            with pytest.raises(WebSocketDisconnect):
                ws.receive_json()


@pytest.mark.parametrize("entry", ["http://a.example/app", "localhost:5173", "ftp://a.example"])
def test_an_origin_setting_that_is_no_origin_is_refused_at_start(tmp_path, entry):
    # An entry with a path, or without a scheme, matched no page and said nothing.
    with pytest.raises(ValueError, match="is no origin"):
        make_settings(tmp_path, cors_origins=f"http://ok.example, {entry}")
