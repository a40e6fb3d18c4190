"""The `stopy` command line: builds the parser from the sub-command modules and runs one."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

# Each module in service.commands registers its own sub-command(s).
COMMAND_MODULES = [
    "bvh",
    "serve",
    "openapi",
    "importer",
    "render",
    "library",
    "walk",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stopy", description="Footstep-driven walking animation.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"service.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def show(message, *_, **__) -> None:  # a warning says what it is about, as an error does (not the engine's line)
        print(f"stopy {args.command}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        try:
            code = _run(args)
            sys.stdout.flush()  # (here, not at exit, where a reader gone was a traceback)
            return code
        except BrokenPipeError:  # the reader went (`stopy bvh info F | head`): stop quietly, as other tools do
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # (the exit's own flush would fail again)
            return 1


def _run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    try:
        return int(args.run(args) or 0)
    except ValidationError as error:
        if error.title != "Settings":  # a command's own input is reported by the command
            raise
        for item in error.errors():  # a STOPY_* variable the server would refuse too (or two that disagree)
            name = "STOPY_" + "_".join(str(part) for part in item["loc"]).upper() + ": " if item["loc"] else ""
            message = item["msg"].removeprefix("Value error, ")
            print(f"stopy {args.command}: {name}{message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
