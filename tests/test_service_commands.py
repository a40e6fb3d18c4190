"""`stopy openapi` (the committed document matches the app), `stopy serve`, and the Docker files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from service.cli import build_parser
from service.connections import StallLimitedProtocol
from service.commands.openapi import openapi_text
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "openapi" / "openapi.json"


def test_committed_openapi_matches_the_app():
    assert COMMITTED.is_file(), "openapi/openapi.json is missing: run `stopy openapi`"
    assert json.loads(COMMITTED.read_text()) == json.loads(openapi_text()), (
        "openapi/openapi.json drifted from the app: run `stopy openapi` and commit it"
    )


def test_openapi_command_writes_the_document(tmp_path):
    from service.commands import openapi as command

    target = tmp_path / "out" / "openapi.json"
    args = build_parser().parse_args(["openapi", "-o", str(target)])
    assert args.run is command.run
    assert args.run(args) == 0
    schema = json.loads(target.read_text())
    paths = schema["paths"]
    for path in (
        "/health",
        "/v1/libraries",
        "/v1/libraries/{id}",
        "/v1/libraries/{id}/walk",
        "/v1/libraries/{id}/step",
        "/v1/libraries/{id}/weights",
    ):
        assert path in paths, path
    walk = paths["/v1/libraries/{id}/walk"]["post"]
    assert set(walk["responses"]["200"]["content"]) == {"application/json", "application/x-bvh", "application/x-ndjson"}
    body_ref = walk["requestBody"]["content"]["application/json"]["schema"]["$ref"].rsplit("/", 1)[-1]
    assert schema["components"]["schemas"][body_ref]["examples"], "the walk request carries an example"



def test_openapi_command_reports_a_failed_write_in_one_line(tmp_path, capsys):
    from service.cli import main

    (tmp_path / "taken").mkdir()
    assert main(["openapi", "-o", str(tmp_path / "taken")]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert list((tmp_path / "taken").iterdir()) == []


def test_serve_command_defaults_to_loopback(monkeypatch):
    from service.commands import serve

    calls = []
    monkeypatch.setattr("uvicorn.run", lambda app, **kwargs: calls.append((app, kwargs)))
    parser = build_parser()
    args = parser.parse_args(["serve"])
    assert (args.host, args.port) == ("127.0.0.1", 8000) and args.run is serve.run
    assert args.run(parser.parse_args(["serve", "--host", "0.0.0.0", "--port", "8123"])) == 0
    app, kwargs = calls[0]
    assert (kwargs["host"], kwargs["port"]) == ("0.0.0.0", 8123)
    assert kwargs["ws_max_size"] == app.state.settings.ws_max_size() > app.state.settings.max_body_bytes
    assert kwargs["timeout_graceful_shutdown"] == app.state.settings.shutdown_grace_s == 30
    assert kwargs["http"] is StallLimitedProtocol
    assert {"/health", "/v1/libraries/{id}/walk"} <= set(app.openapi()["paths"])


def test_serve_hands_more_workers_to_uvicorns_supervisor_on_a_factory_each_imports(monkeypatch, capsys):
    import sys

    from service.cli import main

    calls = []
    monkeypatch.setattr("os.execv", lambda path, argv: calls.append((path, argv)))
    monkeypatch.setattr("uvicorn.run", lambda app, **kwargs: calls.append(("uvicorn.run", app)))
    monkeypatch.setenv("STOPY_WORKERS", "3")
    assert main(["serve"]) == 0
    path, argv = calls[-1]
    assert path == sys.executable and argv[:5] == [sys.executable, "-m", "uvicorn", "service.app:create_app", "--factory"]
    options = dict(zip(argv[5::2], argv[6::2]))
    assert options == {"--workers": "3", "--host": "127.0.0.1", "--port": "8000", "--log-level": "info",
                       "--ws-max-size": str(Settings().ws_max_size()), "--timeout-graceful-shutdown": "30",
                       "--http": "service.connections:StallLimitedProtocol"}
    assert main(["serve", "--workers", "2", "--port", "8123"]) == 0
    assert dict(zip(calls[-1][1][5::2], calls[-1][1][6::2]))["--workers"] == "2"
    assert os.environ["STOPY_WORKERS"] == "2"  # what the workers' own settings read
    monkeypatch.setenv("STOPY_WORKERS", "0")
    assert main(["serve"]) == 2 and "STOPY_WORKERS" in capsys.readouterr().err
    for bad in ("0", "65", "two"):
        with pytest.raises(SystemExit):
            main(["serve", "--workers", bad])
        assert "--workers" in capsys.readouterr().err
    for bad in ("99999", "-1", "http"):  # (bind's own check was a traceback)
        with pytest.raises(SystemExit):
            main(["serve", "--port", bad])
        assert "--port" in capsys.readouterr().err
    assert len(calls) == 2


def test_docker_image_runs_the_service_unprivileged_with_a_healthcheck():
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    lines = [line.strip() for line in dockerfile.splitlines() if line.strip() and not line.startswith("#")]
    assert lines[0].startswith("FROM python:") and "slim" in lines[0]
    users = [line.split()[1] for line in lines if line.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    healthcheck = next(line for line in lines if line.startswith("HEALTHCHECK"))
    assert "/health" in dockerfile[dockerfile.index("HEALTHCHECK"):]
    command = json.loads([line for line in lines if line.startswith("CMD ")][-1].removeprefix("CMD "))
    assert command[:2] == ["stopy", "serve"] and command[command.index("--host") + 1] == "0.0.0.0"
    for copied in ("engine", "service", "examples", "pyproject.toml"):
        assert any(line.startswith("COPY ") and copied in line for line in lines), copied
    compose = (ROOT / "docker" / "compose.yaml").read_text()
    assert "dockerfile: docker/Dockerfile" in compose and "8000:8000" in compose
    assert healthcheck


def test_commands_refuse_a_fifo_instead_of_waiting_on_it(tmp_path, monkeypatch, capsys):
    # `stopy bvh info FIFO` waited forever for a writer; each command now says it is no regular file
    import os
    import threading
    import time

    from service.cli import main

    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    monkeypatch.setenv("STOPY_CACHE_DIR", str(tmp_path / "cache"))
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    done = threading.Event()

    def unblock():  # should a command wait on the FIFO after all, give it an end so the test fails, not hangs
        while not done.wait(3.0):
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass

    threading.Thread(target=unblock, daemon=True).start()
    try:
        for argv in (["bvh", "info", str(fifo)], ["walk", str(fifo), "-o", str(tmp_path / "w.json")],
                     ["import", str(fifo), "--id", "piped"], ["render", str(fifo), "-o", str(tmp_path / "r.png")],
                     ["import", str(tmp_path / "none.bvh"), "--id", "x", "--map", f"@{fifo}"]):
            started = time.monotonic()
            assert main(argv) == 2, argv
            assert time.monotonic() - started < 2.5, argv
            assert "not a regular file" in capsys.readouterr().err, argv
    finally:
        done.set()


def _children(pid: int) -> list[int]:
    """Worker processes of a server (multiprocessing's resource tracker left out)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and b"resource_tracker" not in cmdline:
            out.append(int(stat.parent.name))
    return sorted(out)


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _serve(tmp_path, tmp_path_factory, *options: str, log=None, **env: str):
    """`stopy serve` in a process of its own on a free port, with its own library folder and the tests' built
    `default` cache, once its /health answers: (the process, its port). `log`: a file for its stderr."""
    import socket
    import subprocess
    import sys
    import time

    import httpx2

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    environ = dict(os.environ, STOPY_LIBRARY_DIR=str(tmp_path / "libraries"),
                   STOPY_CACHE_DIR=str(tmp_path_factory.getbasetemp() / "default-library-cache"), **env)  # built
    environ.pop("STOPY_WORKERS", None)
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", *options, "--port", str(port),
                               "--log-level", "warning"], cwd=ROOT, env=environ, stderr=log)
    deadline = time.monotonic() + 120
    while True:
        if server.poll() is not None or time.monotonic() > deadline:
            server.kill()
            raise AssertionError("the server did not come up")
        try:
            if httpx2.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                return server, port
        except httpx2.HTTPError:
            time.sleep(0.1)


def test_sigterm_stops_the_server_after_the_grace_time_though_a_client_never_reads_its_answer(tmp_path, tmp_path_factory):
    """It waited for as long as such a client stayed ("Waiting for connections to close")."""
    import json
    import signal
    import socket

    from service_support import straight_course

    server, port = _serve(tmp_path, tmp_path_factory, STOPY_SHUTDOWN_GRACE_S="1")
    stuck = None
    try:
        body = json.dumps({"footsteps": straight_course(400), "fps": 120}).encode()  # ~34 MB of JSON
        stuck = socket.socket()
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stuck.connect(("127.0.0.1", port))
        stuck.sendall(b"POST /v1/libraries/default/walk HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                      b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body)
        assert stuck.recv(12).startswith(b"HTTP/1.1 200")  # the answer has begun, and is never read on
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=60) in (0, -signal.SIGTERM)  # (a hang guard: it stops about a second later)
    finally:
        if stuck is not None:
            stuck.close()
        if server.poll() is None:
            server.kill()
            server.wait()


def test_walks_still_waiting_when_the_grace_time_runs_out_are_503s_not_500s(tmp_path, tmp_path_factory):
    """uvicorn cancels them: each was a 500, with a traceback in the log."""
    import signal
    import threading
    import time

    import httpx2

    from service_support import straight_course

    log = open(tmp_path / "server.log", "w+")
    server, port = _serve(tmp_path, tmp_path_factory, log=log, STOPY_SHUTDOWN_GRACE_S="1",
                          STOPY_MAX_PARALLEL_SYNTHESIS="1")
    statuses, lock = [], threading.Lock()

    def walk():
        try:
            code = httpx2.post(f"http://127.0.0.1:{port}/v1/libraries/default/walk", timeout=60,
                               json={"footsteps": straight_course(300), "fps": 60}).status_code
        except httpx2.HTTPError:
            code = None  # closed unanswered, as the grace time allows
        with lock:
            statuses.append(code)

    threads = [threading.Thread(target=walk) for _ in range(12)]
    try:
        for thread in threads:
            thread.start()
        time.sleep(1.0)  # (all sent, one synthesised at a time)
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=60)
        for thread in threads:
            thread.join(timeout=60)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    log.seek(0)
    text = log.read()
    assert len(statuses) == 12 and 500 not in statuses and 503 in statuses, statuses
    assert "Traceback" not in text, text[-2000:]


def test_serve_with_two_workers_walks_on_both_and_they_share_imports_and_deletes(
        tmp_path, tmp_path_factory, default_library, saved_library_files):
    import signal
    import threading
    import time

    import httpx2

    from service_support import API_KEY, AUTH, straight_course

    if not Path("/proc/self/stat").exists():
        pytest.skip("needs /proc to tell the workers apart")
    server, port = _serve(tmp_path, tmp_path_factory, "--workers", "2", STOPY_API_KEY=API_KEY)
    base = f"http://127.0.0.1:{port}"
    body = {"footsteps": straight_course(8)}
    try:
        deadline = time.monotonic() + 120
        workers = _children(server.pid)
        assert len(workers) == 2, workers
        assert "numpy" not in Path(f"/proc/{server.pid}/maps").read_text(), "the supervisor loaded the engine"

        # both workers started and idle (their CPU time still), then walks on fresh connections from four clients
        # at once, until both workers have synthesised some
        before = {pid: -1.0 for pid in workers}
        while (now := {pid: _cpu_seconds(pid) for pid in workers}) != before:
            assert time.monotonic() < deadline, "the workers never settled"
            before = now
            time.sleep(0.5)
        answers, lock = [], threading.Lock()

        def client():
            for _ in range(4):
                response = httpx2.post(f"{base}/v1/libraries/default/walk", json=body, timeout=60)
                with lock:
                    answers.append((response.status_code, response.content))

        while True:
            threads = [threading.Thread(target=client) for _ in range(4)]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
            busy = {pid: _cpu_seconds(pid) - before[pid] for pid in workers}
            if all(seconds >= 0.1 for seconds in busy.values()):  # ~10 walks each
                break
            assert time.monotonic() < deadline, f"one worker never walked: CPU seconds {busy}"
        assert {status for status, _ in answers} == {200}
        assert len({content for _, content in answers}) == 1, "the workers answered the same walk differently"

        # an import through one connection is served on fresh ones (either worker); so is its delete
        multipart = [("files", (name, content, "application/octet-stream")) for name, content in saved_library_files]
        imported = httpx2.post(f"{base}/v1/libraries", data={"id": "shared"}, files=multipart, headers=AUTH, timeout=120)
        assert imported.status_code == 201, imported.text
        for _ in range(8):
            assert httpx2.post(f"{base}/v1/libraries/shared/walk", json={"footsteps": straight_course(4)},
                               timeout=60).status_code == 200
        assert httpx2.delete(f"{base}/v1/libraries/shared", headers=AUTH, timeout=30).status_code == 204
        for _ in range(8):
            assert httpx2.get(f"{base}/v1/libraries/shared", timeout=30).status_code == 404

        # a worker killed (out of memory, say) is replaced, and the walks go on
        os.kill(workers[0], signal.SIGKILL)
        while len(now := _children(server.pid)) != 2 or workers[0] in now:
            assert time.monotonic() < deadline + 60, f"the killed worker was not replaced: {now}"
            time.sleep(0.1)
        workers = now
        for _ in range(4):
            assert httpx2.post(f"{base}/v1/libraries/default/walk", json=body, timeout=60).content == answers[0][1]
    finally:
        server.terminate()
        server.wait(timeout=30)
    stopped = time.monotonic() + 10
    while any(_running(pid) for pid in workers) and time.monotonic() < stopped:
        time.sleep(0.1)
    assert not [pid for pid in workers if _running(pid)], "workers outlived the server"


def test_each_worker_synthesises_on_its_share_of_the_cores(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 8)
    assert Settings(_env_file=None).synthesis_threads() == 8
    assert Settings(_env_file=None, workers=3).synthesis_threads() == 2
    assert Settings(_env_file=None, workers=16).synthesis_threads() == 1  # at least one each
    assert Settings(_env_file=None, workers=2, max_parallel_synthesis=5).synthesis_threads() == 5  # as told
    monkeypatch.setattr("os.cpu_count", lambda: None)  # unknown: two
    assert Settings(_env_file=None).synthesis_threads() == 2


def test_a_connection_whose_client_reads_nothing_or_sends_nothing_more_is_let_go(tmp_path, tmp_path_factory):
    """An unread answer was held (in memory) as long as its client stayed: ten unread 90 MB walks took the server
    from 410 MB to 1.5 GB; a request half sent, or none on a new connection, held its connection as long."""
    import json
    import socket
    import time

    import httpx2
    import websockets.sync.client

    from service_support import straight_course

    log = open(tmp_path / "server.log", "w+")
    server, port = _serve(tmp_path, tmp_path_factory, log=log, STOPY_CLIENT_STALL_S="1")
    base = f"http://127.0.0.1:{port}"

    def connect(rcvbuf=None):
        sock = socket.socket()
        if rcvbuf:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        sock.connect(("127.0.0.1", port))
        sock.settimeout(60)  # (a hang guard: each is let go after about a second)
        return sock

    def drained(sock) -> int:
        """Bytes read until the server has closed or dropped the connection."""
        total = 0
        try:
            while chunk := sock.recv(1 << 16):
                total += len(chunk)
        except ConnectionResetError:
            pass
        return total

    try:
        with websockets.sync.client.connect(f"ws://127.0.0.1:{port}/v1/libraries/default/live") as live:
            body = json.dumps({"footsteps": straight_course(200), "fps": 120}).encode()  # ~17 MB of JSON
            unread = connect(rcvbuf=4096)
            unread.sendall(b"POST /v1/libraries/default/walk HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                           b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body)
            head = unread.recv(4096)
            assert head.startswith(b"HTTP/1.1 200"), head
            length = int(head.lower().split(b"content-length:")[1].split(b"\r\n")[0])
            half_sent, silent = connect(), connect()
            half_sent.sendall(b"POST /v1/libraries/default/walk HTTP/1.1\r\nHost: x\r\nContent-Length: 1000\r\n\r\n{")
            time.sleep(3)  # nothing read, nothing more sent
            assert drained(unread) < length / 2  # dropped: most of the answer never left
            assert drained(half_sent) == 0 and drained(silent) == 0  # closed without a word
            # a live walk idle as long is not an HTTP request: it stays
            live.send(json.dumps({"type": "start", "footsteps": straight_course(3)[:2], "fps": 30}))
            assert json.loads(live.recv(timeout=30))["type"] == "header"
        # a reader slow but steady (the answer, written whole, fills the buffer for as long as it takes) is not let go
        small = json.dumps({"footsteps": straight_course(100), "fps": 120}).encode()  # ~11 MB: past the socket buffers
        slow = connect(rcvbuf=65536)
        slow.sendall(b"POST /v1/libraries/default/walk HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                     b"Content-Length: " + str(len(small)).encode() + b"\r\n\r\n" + small)
        answer, started = b"", time.monotonic()
        while b"\r\n\r\n" not in answer or len(answer.split(b"\r\n\r\n", 1)[1]) < int(
                answer.lower().split(b"content-length:")[1].split(b"\r\n")[0]):
            chunk = slow.recv(65536)
            assert chunk, f"cut off after {len(answer)} bytes"
            answer += chunk
            time.sleep(0.02)
        assert time.monotonic() - started > 2  # (read over longer than the stall time)
        slow.close()
        # and a keep-alive connection idle between requests is uvicorn's to close (after 5 s), not the stall time's
        with httpx2.Client(base_url=base, timeout=10) as client:
            first = client.get("/health")
            time.sleep(1.5)
            again = client.get("/health")
        assert first.status_code == again.status_code == 200
        assert first.extensions["network_stream"] is not None
        assert first.extensions["network_stream"] is again.extensions["network_stream"]  # one connection
    finally:
        server.terminate()
        server.wait(timeout=60)
    log.seek(0)
    text = log.read()
    assert "read nothing of its answer for 1 s" in text and "Traceback" not in text, text
