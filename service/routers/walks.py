"""Synthesis endpoints: a walk from footsteps (JSON, BVH or streamed NDJSON), one step, and blend weights."""

from __future__ import annotations

import asyncio
import contextlib
import functools
from typing import Any, Iterable

from fastapi import APIRouter, Request
from fastapi.responses import Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from engine.gait import STEP_PARAMETERS
from engine.steps import planted_step, requested_params
from engine.walk import PlannedWalk, iter_walk, plan_walk, synthesize_walk
from service.deps import LibraryDep, SettingsDep, SynthesisDep
from service.models import StepRequest, WalkRequest, WeightsOut, WeightsRequest
from service.payloads import ORJSONResponse
from service import payloads
from service.routers.common import MOTION_RESPONSES, NDJSON_MEDIA, error_responses, invalid, motion_answer
from service.settings import Settings
from service.synthesis import ServerStopping, Synthesis

router = APIRouter(prefix="/v1/libraries/{id}", tags=["walks"])


def check_limits(body: WalkRequest, settings: Settings) -> None:
    problems = settings.walk_problems(body)
    if problems:
        raise invalid(*problems[0])


def check_fps(fps: float, settings: Settings) -> None:
    if (problem := settings.fps_problem(fps)) is not None:
        raise invalid("fps", problem)


def check_params(library: Any, params: dict[str, float]) -> None:
    """Unknown names are an error; the step parameters a library holds at their typical value are accepted."""
    names = [p.name for p in library.parameters]
    for name in params:
        if name not in names and name not in STEP_PARAMETERS:
            raise invalid(f"params.{name}", f"unknown parameter {name!r}; this library has {names}")


async def client_gone(request: Request) -> None:
    """Ends when the client of `request` (its body read) has closed its connection."""
    try:
        while (await request.receive())["type"] != "http.disconnect":
            pass
    except Exception:  # noqa: BLE001 (a connection that cannot be read from is as good as gone)
        return


@contextlib.contextmanager
def stopping_is_503():
    """uvicorn cancels what is left once its grace time is out: each was a 500, with a traceback in the log."""
    try:
        yield
    except asyncio.CancelledError:
        raise ServerStopping from None


async def synthesised(synthesis: Synthesis, request: Request, work, *args: Any) -> Any:
    """`work(*args)` on a synthesis thread for `request`: dropped if its client goes before its turn (ClientGone),
    a 503 if the server stops first."""
    with stopping_is_503():
        return await synthesis.run_async(work, *args, abandoned=lambda: client_gone(request))


async def planned_walk(lib: Any, body: WalkRequest, settings: Settings) -> PlannedWalk:
    """The walk's footsteps checked as a whole before it waits its turn: a bad one is a 422 at once (it came after
    every walk queued before it). On the request pool, as a thousand footsteps take 50 ms."""
    footsteps, checks = body.walk_arguments(settings.max_frames)
    with stopping_is_503():
        return await run_in_threadpool(functools.partial(plan_walk, lib, footsteps, **checks))


# The synthesis endpoints are coroutines: a request waiting for its turn at synthesis holds no thread of the request
# pool, which /health, the listings and imports share (150 walks at once kept /health waiting 32 s). What costs
# time beyond the checks (the answer's encoding) is done on the synthesis thread.
@router.post("/walk", response_class=Response, responses=MOTION_RESPONSES, summary="Walk along footsteps")
async def walk(body: WalkRequest, library: LibraryDep, settings: SettingsDep, synthesis: SynthesisDep,
               request: Request) -> Response:
    """Synthesise a walk that plants each foot on its footprint. Footsteps alternate feet; at least 3.

    `format=ndjson` streams: the first step's frames leave as soon as it is synthesised, the rest batch by batch.
    """
    library_id, lib = library
    check_limits(body, settings)
    planned = await planned_walk(lib, body, settings)  # (a bad walk is a 422 before any frame, streamed or not)
    if body.format == "ndjson":
        # it waits its turn as a walk does; then its first step's frames leave as soon as that step is synthesised,
        # the rest in growing batches, each on a synthesis thread
        def stream() -> Iterable:
            return iter_walk(lib, planned, foot_locking=body.foot_locking, first_chunk_soon=True)

        return stream_walk(library_id, lib, await synthesised(synthesis, request, stream), planned.fps, synthesis,
                           planned.frames)

    def answer() -> Response:
        result = synthesize_walk(lib, planned, foot_locking=body.foot_locking)
        return motion_answer(body.format, library_id, result.motion, result.steps, result.metrics)

    return await synthesised(synthesis, request, answer)


def stream_walk(library_id: str, lib: Any, stream: Iterable, fps: float, synthesis: Synthesis,
                frame_count: int) -> Response:
    """NDJSON: header (with the walk's frame count, known from its plan), the frames of each chunk as `iter_walk`
    yields it, then steps and metrics. Each chunk is made and written out on a synthesis thread (which is free
    again while the client reads it)."""
    steps: dict[int, dict] = {}  # by footstep: the closing chunk repeats the last step with its final end_frame
    metrics: dict[str, Any] = {}
    chunks = iter(stream)
    written = 0

    def next_block() -> tuple[bytes, int] | None:
        nonlocal written
        for chunk in chunks:
            if chunk.step is not None:
                steps[chunk.step["footstep"]] = chunk.step
            if chunk.metrics is not None:
                metrics.update(chunk.metrics)
            if count := len(chunk.root_positions):
                lines, written = payloads.frame_lines(chunk.root_positions, chunk.rotations, written), written + count
                return lines, count
        return None

    header = {"skeleton": lib.skeleton.to_dict(), "fps": float(fps), "library": library_id, "frame_count": frame_count}
    end = lambda: {"steps": list(steps.values()), "metrics": metrics}  # noqa: E731
    # (a stream begun goes before the walks waiting their turn: each of its blocks waited behind all of them)
    return StreamingResponse(payloads.ndjson_stream(header, lambda: synthesis.run_async(next_block, urgent=True), end),
                             media_type=NDJSON_MEDIA)


@router.post("/step", response_class=Response, responses=MOTION_RESPONSES, summary="One step in its own frame")
async def step(body: StepRequest, library: LibraryDep, settings: SettingsDep, synthesis: SynthesisDep,
               request: Request) -> Response:
    """One step: the stance footprint at the origin facing +Z; parameters outside the domain are clamped, those
    no step can take (as a walk refuses them) are a 422.

    By default planted as in a walk (the blend with its feet locked on the steady-state footprints);
    `foot_locking: false` gives the raw blend of the examples.
    """
    library_id, lib = library
    check_fps(body.fps, settings)
    check_params(lib, body.params)

    def answer() -> Response:
        motion, keytimes, info = planted_step(lib, body.params, body.foot, body.fps, foot_locking=body.foot_locking)
        steps = [
            {
                "footstep": 0,
                "foot": body.foot,
                "start_frame": 0,
                "end_frame": motion.frame_count - 1,
                "params": info["params"],
                "clamped": info["clamped"],
                "requested": info["requested"],
            }
        ]
        metrics = {"duration_s": info["duration_s"], "keytimes_s": keytimes, "foot_locking": body.foot_locking}
        if body.foot_locking:
            metrics["footprints"] = info["footprints"]
        return motion_answer(body.format, library_id, motion, steps, metrics)

    return await synthesised(synthesis, request, answer)


@router.post(
    "/weights",
    response_model=WeightsOut,
    response_class=ORJSONResponse,
    responses=error_responses(404, 413, 415, 422),
    summary="Example weights for step parameters",
)
def weights(body: WeightsRequest, library: LibraryDep) -> ORJSONResponse:
    """The interpolation weight of every example (names as in the library detail) at the clamped parameters;
    those no step can take are a 422, as for a step."""
    library_id, lib = library
    check_params(lib, body.params)
    params, clamped = lib.clamp(requested_params(lib, body.params)[0])
    pairs = lib.weights(params, body.foot)
    return ORJSONResponse(
        {
            "library": library_id,
            "foot": body.foot,
            "params": params,
            "clamped": bool(clamped),
            "weights": [{"example": name, "weight": float(weight)} for name, weight in pairs],
        }
    )
