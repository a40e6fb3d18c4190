"""`stopy openapi` (the committed document matches the app), `stopy serve`, and the Docker files."""

from __future__ import annotations

import json
from pathlib import Path

from service.cli import build_parser
from service.commands.openapi import openapi_text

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
    assert {"/health", "/v1/libraries/{id}/walk"} <= set(app.openapi()["paths"])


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
