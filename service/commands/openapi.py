"""`stopy openapi`: write the app's OpenAPI document (the committed copy lives in openapi/openapi.json)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from service.commands.output import cannot_write, write_output

DEFAULT_PATH = Path("openapi/openapi.json")


def openapi_text() -> str:
    """The OpenAPI document of the app as stable, indented JSON (no libraries are loaded for it)."""
    from service.app import create_app
    from service.settings import Settings

    schema = create_app(Settings(_env_file=None)).openapi()
    return json.dumps(schema, indent=2, sort_keys=False, ensure_ascii=False) + "\n"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("openapi", help="export the OpenAPI document")
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_PATH, help=f"file to write, - for stdout (default {DEFAULT_PATH})")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    text = openapi_text()
    if str(args.output) == "-":
        sys.stdout.write(text)
        return 0
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        write_output(args.output, text.encode("utf-8"))
    except OSError as error:
        return cannot_write("openapi", args.output, error)
    print(f"wrote {args.output}")
    return 0
