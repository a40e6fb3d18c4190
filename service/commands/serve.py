"""`stopy serve`: run the HTTP service with uvicorn on the libraries of the `STOPY_*` settings."""

from __future__ import annotations

import argparse
import os
import sys

from service.settings import MAX_WORKERS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("serve", help="run the HTTP service (built-in `default` library included)")
    parser.add_argument("--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=_port, default=8000, help="TCP port (default 8000; 0: any free one)")
    parser.add_argument("--workers", type=_worker_count, default=None,
                        help="server processes on the port (default: STOPY_WORKERS, else 1); each loads the libraries")
    parser.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    parser.set_defaults(run=run)


def _whole_number(text: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"must be between {low} and {high}, got {value}")
    return value


def _worker_count(text: str) -> int:
    return _whole_number(text, 1, MAX_WORKERS)


def _port(text: str) -> int:
    return _whole_number(text, 0, 65535)  # (bind's own check came out as a traceback)


def run(args: argparse.Namespace) -> int:
    from service.settings import Settings

    if args.workers is not None:
        os.environ["STOPY_WORKERS"] = str(args.workers)  # the workers read their settings (and share of the cores) anew
    settings = Settings()
    if settings.workers == 1:
        import uvicorn

        from service.app import create_app

        from service.connections import StallLimitedProtocol

        uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level=args.log_level, http=StallLimitedProtocol,
                    ws_max_size=settings.ws_max_size(), timeout_graceful_shutdown=settings.shutdown_grace_s)
    else:
        # uvicorn's own supervisor in place of this process (which has loaded the engine, ~70 MB): each worker
        # imports the app factory itself
        os.execv(sys.executable, [sys.executable, "-m", "uvicorn", "service.app:create_app", "--factory",
                                  "--workers", str(settings.workers), "--host", args.host, "--port", str(args.port),
                                  "--log-level", args.log_level, "--ws-max-size", str(settings.ws_max_size()),
                                  "--http", "service.connections:StallLimitedProtocol",
                                  "--timeout-graceful-shutdown", str(settings.shutdown_grace_s)])
    return 0
