"""The committed OpenAPI document matches the app, and `stopy openapi` writes it."""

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

