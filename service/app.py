"""The FastAPI application factory: settings, the library registry loaded at start-up, routers, error handling."""

from __future__ import annotations

import importlib
from contextlib import asynccontextmanager
from typing import AsyncIterator

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from threadpoolctl import threadpool_limits

from service.errors import BodyLimits, JsonCORS, install_error_handlers
from service.routers.live import websocket_not_found
from service.head import HeadAsGet
from service.registry import Registry
from service.routers.viewer import STATIC_DIR
from service.settings import Settings
from service.synthesis import Synthesis

# Routers, one module per resource under service.routers, each exposing `router`.
ROUTER_MODULES = ["health", "libraries", "walks", "live", "courses", "viewer"]

DESCRIPTION = """Footprints in, a natural human walk out.

Send a sequence of footprints (alternating feet) to `/v1/libraries/{id}/walk` and get pose frames
(JSON, streamed NDJSON) or a BVH file; step interactively over `WS /v1/libraries/{id}/live`.
Conventions: right-handed, +Y up, metres, seconds, yaw in degrees counter-clockwise from +Z,
quaternions `[x, y, z, w]`, local joint rotations, root translation in world."""


def create_app(settings: Settings | None = None, *, registry: Registry | None = None) -> FastAPI:
    """Build the app; libraries load when it starts (lifespan), or use a registry handed in already loaded."""
    settings = settings or Settings()
    registry = registry or Registry(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # One BLAS thread, for the whole process that serves: a step's products are too small to share out, and idle
        # BLAS threads spin on the cores the synthesis needs (bench/bench_service.py: one client's p50 30-42 ms
        # against 46-62 ms with two threads on two cores; eight clients as many walks a second). Never undone, so
        # apps of one process (tests make several) cannot undo each other's.
        import scipy.linalg  # noqa: F401  (SciPy may bring a BLAS of its own: loaded now, so the limit covers it)

        threadpool_limits(limits=1, user_api="blas")
        await run_in_threadpool(registry.load_all)
        yield
        app.state.synthesis.shutdown()

    app = FastAPI(
        title="Stopy",
        version="0.1.0",
        summary="Footstep-driven walking animation.",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.registry = registry
    app.state.synthesis = Synthesis(settings.synthesis_threads())
    app.state.live_sessions = 0  # open live walks (counted on the event loop)
    install_error_handlers(app)
    for name in ROUTER_MODULES:
        app.include_router(importlib.import_module(f"service.routers.{name}").router)
    app.router.default = websocket_not_found(app.router.not_found)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.add_middleware(
        BodyLimits,
        max_body_bytes=settings.max_body_bytes,
        max_upload_bytes=settings.max_upload_bytes,
        upload_paths={"/v1/libraries"},
    )
    if origins := settings.allowed_origins():  # pages of other origins (a game on its own dev server) may call the API
        app.add_middleware(JsonCORS, allow_origins=origins, allow_methods=["*"], allow_headers=["*"],
                           expose_headers=["*"])
    app.add_middleware(HeadAsGet)  # outermost: a HEAD request is a GET all the way through
    return app
