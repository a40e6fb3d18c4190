"""On a real uvicorn server over loopback: NDJSON frames arrive while the walk is still being synthesised; live WebSocket."""

from __future__ import annotations

import socket
import threading
import time

import httpx2
import orjson
import pytest
import uvicorn

from service_support import make_app, make_settings, straight_course

HOLD_S = 0.4  # how long the held blend waits once the client has frames


class GatedLibrary:
    """The default library, except that one blend (`held_blend`, counting `blend_steps` calls) waits until
    the client has seen a frame, and then a while longer."""

    def __init__(self, library, held_blend: int) -> None:
        self._library = library
        self._held_blend = held_blend
        self.blend_calls = 0
        self.client_has_frames = threading.Event()
        self.blend_calls_at_first_frame: int | None = None
        self.released_at: float | None = None

    def __getattr__(self, name):
        return getattr(self._library, name)

    def blend_steps(self, params, foot):
        self.blend_calls += 1
        if self.blend_calls == self._held_blend:
            self.client_has_frames.wait(timeout=10)
            time.sleep(HOLD_S)
            self.released_at = time.perf_counter()
        return self._library.blend_steps(params, foot)


@pytest.fixture
def live_server(tmp_path, default_library):
    """(base url, app) for a uvicorn server on a free loopback port, stopped afterwards."""
    yield from serving(make_app(make_settings(tmp_path), default_library))


def serving(app):
    """Serve `app` with uvicorn on a free loopback port as `stopy serve` does: yields (base url, app), then stops it."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on",
                                           ws_max_size=app.state.settings.ws_max_size()))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "server did not start"
        time.sleep(0.02)
    yield f"http://127.0.0.1:{sock.getsockname()[1]}", app
    server.should_exit = True
    thread.join(timeout=10)
    sock.close()


def test_ndjson_frames_arrive_before_the_walk_is_synthesised(live_server, default_library):
    base, app = live_server
    course = straight_course(12)
    # the first step is synthesised alone, the others after it in growing batches: the second blend is held
    gated = GatedLibrary(default_library, held_blend=2)
    app.state.registry.add("gated", gated)

    arrivals: list[tuple[float, dict]] = []
    with httpx2.Client(base_url=base, timeout=30) as http:
        start = time.perf_counter()
        with http.stream("POST", "/v1/libraries/gated/walk", json={"footsteps": course, "format": "ndjson"}) as response:
            assert response.status_code == 200
            for line in response.iter_lines():
                if not line:
                    continue
                message = orjson.loads(line)
                arrivals.append((time.perf_counter(), message))
                if message["type"] == "frame" and not gated.client_has_frames.is_set():
                    gated.blend_calls_at_first_frame = gated.blend_calls
                    gated.client_has_frames.set()

    kinds = [m["type"] for _, m in arrivals]
    assert kinds[0] == "header" and kinds[-1] == "end" and set(kinds[1:-1]) == {"frame"}
    assert arrivals[0][1]["frame_count"] == kinds.count("frame")  # told before the frames come (to size buffers)
    # the first frames were on the client before the rest of the walk was blended
    assert gated.blend_calls_at_first_frame is not None and gated.blend_calls_at_first_frame <= 2 < gated.blend_calls
    assert gated.released_at is not None
    first_frame_at = next(t for t, m in arrivals if m["type"] == "frame")
    assert first_frame_at < gated.released_at <= arrivals[-1][0]
    print(
        f"\nNDJSON arrival on loopback: header {arrivals[0][0] - start:.3f} s, first frame {first_frame_at - start:.3f} s, "
        f"last line {arrivals[-1][0] - start:.3f} s ({len(arrivals)} lines; the second blend held {HOLD_S} s)"
    )


def test_live_protocol_over_a_real_websocket(live_server):
    from websockets.sync.client import connect

    base, _ = live_server
    course = straight_course(4)
    with connect(base.replace("http://", "ws://") + "/v1/libraries/default/live", open_timeout=10) as ws:
        ws.send(orjson.dumps({"type": "start", "footsteps": course[:2], "fps": 30}).decode())
        assert orjson.loads(ws.recv(timeout=30))["type"] == "header"
        assert orjson.loads(ws.recv(timeout=30))["footstep"] == 1
        ws.send(b"\x00 not json")  # a binary frame that is not a message
        assert orjson.loads(ws.recv(timeout=30))["type"] == "error"
        for index in (2, 3):
            ws.send(orjson.dumps({"type": "footstep", "footstep": course[index]}).decode())
            assert orjson.loads(ws.recv(timeout=30))["footstep"] == index
        ws.send('{"type": "end"}')
        end = orjson.loads(ws.recv(timeout=30))
        assert end["type"] == "end" and [s["footstep"] for s in end["steps"]] == [1, 2, 3]


def test_a_live_message_over_the_body_limit_is_refused_in_words_however_large_the_limit(tmp_path, default_library):
    # With STOPY_MAX_BODY_BYTES over uvicorn's own 16 MiB, a message between the two closed the connection (1009)
    # before the service read it: neither its error nor the limit set.
    from websockets.sync.client import connect

    settings = make_settings(tmp_path, max_body_bytes=9_000_000)
    for base, _ in serving(make_app(settings, default_library)):
        with connect(base.replace("http://", "ws://") + "/v1/libraries/default/live", open_timeout=10,
                     max_size=None) as ws:
            course = straight_course(3)
            ws.send(orjson.dumps({"type": "start", "footsteps": course[:2], "fps": 30, "padding": " " * 17_000_000}).decode())
            error = orjson.loads(ws.recv(timeout=30))
            assert error["type"] == "error" and "9000000 bytes" in error["detail"], error
            ws.send(orjson.dumps({"type": "start", "footsteps": course[:2], "fps": 30}).decode())
            assert orjson.loads(ws.recv(timeout=30))["type"] == "header"  # the connection stayed open


@pytest.mark.parametrize("request_kind", ["live walk", "import"])
def test_a_library_loading_for_one_client_leaves_the_others_answered(live_server, monkeypatch, request_kind):
    # A live walk or an import naming a library not loaded yet (put in the library folder by `stopy import` or
    # another worker) loaded it on the event loop: every other client waited as long (1-2 s for a small library,
    # about 36 s for one at the example cap).
    from websockets.sync.client import connect

    from service_support import AUTH

    base, app = live_server
    registry, lookup = app.state.registry, app.state.registry.get
    loading, loaded = threading.Event(), threading.Event()

    def slow_lookup(library_id):
        if library_id == "loading":
            loading.set()
            loaded.wait(timeout=20)
        return lookup(library_id)

    monkeypatch.setattr(registry, "get", slow_lookup)
    answers = []

    def open_request():
        if request_kind == "live walk":
            with connect(base.replace("http://", "ws://") + "/v1/libraries/loading/live", open_timeout=30) as ws:
                answers.append(orjson.loads(ws.recv(timeout=30)))
        else:
            answers.append(httpx2.post(base + "/v1/libraries", headers=AUTH, timeout=30, data={"id": "loading"},
                                       files={"files": ("a.bvh", b"not a bvh")}).json())

    other = threading.Thread(target=open_request)
    other.start()
    assert loading.wait(timeout=20)
    try:  # while that library loads, another client is answered
        health = httpx2.get(base + "/health", timeout=5)
        assert health.status_code == 200 and not loaded.is_set()
    finally:
        loaded.set()
        other.join(timeout=30)
    assert len(answers) == 1, answers  # and that request got its own answer: no such library, or no BVH
    assert "'loading' not found" in answers[0]["detail"] if request_kind == "live walk" else \
        "not a readable BVH file" in answers[0]["detail"][0]["message"]
