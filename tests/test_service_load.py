"""A real server (uvicorn on loopback) under more walks than it makes at once: /health is not kept waiting behind
them, and a walk whose client has gone before its turn is not made."""

from __future__ import annotations

import json
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx2
import pytest
import uvicorn

from service.synthesis import Synthesis
from service_support import make_app, make_settings, straight_course

MAX_FRAMES = 2000  # frames in one walk (a longer one is refused)
REQUEST_THREADS = 40  # the request thread pool's size (anyio's default), which the sync endpoints share


class GatedSynthesis(Synthesis):
    """Synthesis on one thread that starts no work until `gate` is set; counts the work it ran."""

    def __init__(self):
        super().__init__(1)
        self.gate, self.ran, self._count_lock = threading.Event(), 0, threading.Lock()
        self.order: list[str] = []  # the work run, by name, in the order it ran

    def _submit(self, work, args, kwargs, urgent=False):
        def gated(*a, **k):
            self.gate.wait(60)
            with self._count_lock:
                self.ran += 1
                self.order.append(getattr(work, "__name__", type(work).__name__))
            return work(*a, **k)

        return super()._submit(gated, args, kwargs, urgent)


@pytest.fixture
def gated_server(tmp_path, default_library):
    """(base URL, its GatedSynthesis) of a real server on a free loopback port."""
    app = make_app(make_settings(tmp_path, max_frames=MAX_FRAMES), default_library)
    config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.02)
    app.state.synthesis = synthesis = GatedSynthesis()  # (after start-up, which makes the app's own)
    port = server.servers[0].sockets[0].getsockname()[1]
    yield f"http://127.0.0.1:{port}", synthesis
    synthesis.gate.set()
    server.should_exit = True
    thread.join(timeout=20)


WALK_BODY = {"footsteps": straight_course(4), "fps": 30}


def test_health_answers_while_more_walks_than_request_threads_wait_their_turn(gated_server):
    """45 walks waiting for synthesis held the 40 request threads, and /health waited behind them (32 s with 150)."""
    base, synthesis = gated_server
    with ThreadPoolExecutor(REQUEST_THREADS + 5) as pool, httpx2.Client(base_url=base, timeout=60) as client:
        walks = [pool.submit(client.post, "/v1/libraries/default/walk", json=WALK_BODY) for _ in range(REQUEST_THREADS + 5)]
        time.sleep(0.5)  # (they have reached the server: none can be answered before the gate opens)
        with httpx2.Client(base_url=base, timeout=10) as probe:
            health = probe.get("/health")  # (a hang here times out: it was answered only once walks were)
            listing = probe.get("/v1/libraries")
        assert health.status_code == 200 and listing.status_code == 200
        assert not any(w.done() for w in walks) and synthesis.ran == 0
        synthesis.gate.set()
        assert [w.result().status_code for w in walks] == [200] * len(walks)


def test_a_walk_whose_client_went_before_its_turn_is_not_made(gated_server):
    base, synthesis = gated_server
    host, port = base.removeprefix("http://").split(":")
    body = json.dumps(WALK_BODY).encode()
    request = (f"POST /v1/libraries/default/walk HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
               f"Content-Length: {len(body)}\r\n\r\n").encode() + body
    for _ in range(5):  # sent whole, then the client goes
        with socket.create_connection((host, int(port))) as s:
            s.sendall(request)
        time.sleep(0.05)
    time.sleep(0.5)
    with httpx2.Client(base_url=base, timeout=60) as client, ThreadPoolExecutor(1) as pool:
        kept = pool.submit(client.post, "/v1/libraries/default/walk", json=WALK_BODY)
        time.sleep(0.3)
        synthesis.gate.set()
        assert kept.result().status_code == 200
    assert synthesis.ran <= 2, synthesis.ran  # the kept walk, and at most one that had started before its client went


def test_a_live_walk_goes_before_the_walks_waiting_their_turn(gated_server):
    """A live start (and each footstep) waited behind every queued walk: 12 s behind 200."""
    import websockets.sync.client

    base, synthesis = gated_server
    course = straight_course(4)
    with ThreadPoolExecutor(6) as pool, httpx2.Client(base_url=base, timeout=60) as client:
        walks = [pool.submit(client.post, "/v1/libraries/default/walk", json=WALK_BODY) for _ in range(6)]
        time.sleep(0.5)  # (one has started, five wait)
        with websockets.sync.client.connect(base.replace("http", "ws") + "/v1/libraries/default/live") as ws:
            ws.send(json.dumps({"type": "start", "footsteps": course[:2], "fps": 30}))
            time.sleep(0.3)
            synthesis.gate.set()
            assert json.loads(ws.recv(timeout=60))["type"] == "header"
        assert [w.result().status_code for w in walks] == [200] * 6
    assert synthesis.order[:2] == ["answer", "LiveWalk"], synthesis.order


def test_urgent_work_goes_first_and_the_rest_in_the_order_it_came():
    synthesis = Synthesis(1)
    gate, order = threading.Event(), []
    try:
        first = synthesis._submit(gate.wait, (60,), {})
        later = [synthesis._submit(order.append, (name,), {}, urgent) for name, urgent in
                 (("a", False), ("b", False), ("live", True), ("c", False), ("live2", True))]
        dropped = synthesis._submit(order.append, ("dropped",), {})
        assert dropped.cancel()
        gate.set()
        first.result(timeout=10)
        for future in later:
            future.result(timeout=10)
    finally:
        synthesis.shutdown()
    assert order == ["live", "live2", "a", "b", "c"]


def test_a_stream_begun_goes_on_before_the_walks_waiting_their_turn(gated_server):
    """Each of an NDJSON stream's blocks waited behind every walk queued meanwhile: the stream stalled."""
    base, synthesis = gated_server
    long_walk = {"footsteps": straight_course(40), "fps": 30, "format": "ndjson"}
    with ThreadPoolExecutor(6) as pool, httpx2.Client(base_url=base, timeout=60) as client:
        stream = pool.submit(lambda: client.post("/v1/libraries/default/walk", json=long_walk).text)
        time.sleep(0.3)
        walks = [pool.submit(client.post, "/v1/libraries/default/walk", json=WALK_BODY) for _ in range(5)]
        time.sleep(0.5)
        synthesis.gate.set()
        lines = stream.result().splitlines()
        assert json.loads(lines[-1])["type"] == "end"
        assert [w.result().status_code for w in walks] == [200] * 5
    order = synthesis.order
    blocks = [i for i, name in enumerate(order) if name == "next_block"]
    assert order[0] == "stream" and len(blocks) > 2, order
    # before each block only a walk the thread took up before the stream asked for it: one, or two when the event
    # loop is slow to pass a block on (it was all five)
    assert blocks[0] <= 3 and all(b - a <= 3 for a, b in zip(blocks, blocks[1:])), " ".join(order)


@pytest.mark.parametrize("fmt", ["json", "ndjson"])
def test_a_walk_no_one_can_take_is_refused_at_once_not_at_its_turn(gated_server, fmt):
    """The checks of a walk as a whole (feet alternating, a step no one can take, its frame count) ran on the
    synthesis thread: a bad walk waited behind every walk queued before it for its 422."""
    base, synthesis = gated_server
    repeated_foot = straight_course(4)
    repeated_foot[2]["foot"] = repeated_foot[1]["foot"]
    too_far = straight_course(4)
    too_far[3]["position"][2] += 5.0
    with ThreadPoolExecutor(2) as pool, httpx2.Client(base_url=base, timeout=60) as client:
        queued = pool.submit(client.post, "/v1/libraries/default/walk", json=WALK_BODY)
        time.sleep(0.3)
        with httpx2.Client(base_url=base, timeout=10) as probe:  # (a wait for the gate times out)
            answers = [probe.post("/v1/libraries/default/walk", json={"footsteps": footsteps, "format": fmt})
                       for footsteps in (repeated_foot, too_far)]
            long_walk = probe.post("/v1/libraries/default/walk",
                                   json={"footsteps": straight_course(60), "fps": 240, "format": fmt})
        assert [a.status_code for a in answers + [long_walk]] == [422] * 3
        assert [min(d["footstep"] for d in a.json()["detail"]) for a in answers] == [2, 3]
        assert "frames" in long_walk.json()["detail"][0]["message"]
        assert synthesis.ran == 0 and not queued.done()
        synthesis.gate.set()
        assert queued.result().status_code == 200
    assert synthesis.ran == 1
