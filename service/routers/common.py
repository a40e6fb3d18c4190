"""Shared pieces of the routers: 422 details in the walk-error shape, declared responses, answer formats."""

from __future__ import annotations

from typing import Any, Mapping

from fastapi import HTTPException
from fastapi.responses import Response, StreamingResponse

from engine.bvh import write_bvh
from service import payloads
from service.models import ErrorOut, MotionOut

BVH_MEDIA = "application/x-bvh"
NDJSON_MEDIA = "application/x-ndjson"


def invalid(field: str, message: str, footstep: int | None = None) -> HTTPException:
    return HTTPException(422, [{"footstep": footstep, "field": field, "message": message}])


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    text = {
        401: "Missing bearer key.",
        403: "Wrong bearer key, no key configured, or a built-in library.",
        404: "Unknown library.",
        409: "A library with that id exists already.",
        413: "Request body or upload too large.",
        415: "A compressed request body (any `Content-Encoding` but `identity`).",
        422: "Invalid input; `detail` names the field, footstep or line.",
        503: "The server stopped before the request's turn at synthesis came (send it again).",
        507: "The library folder cannot be written (full, read-only): nothing was imported or deleted.",
    }
    return {code: {"model": ErrorOut, "description": text[code]} for code in codes}


MOTION_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "model": MotionOut,
        "description": "`format=json`: the frames; `bvh`: a BVH file; `ndjson`: header (with `frame_count`), one line per "
                       "frame, end.",
        "content": {
            "application/json": {},
            BVH_MEDIA: {"schema": {"type": "string"}},
            NDJSON_MEDIA: {"schema": {"type": "string"}},
        },
    },
    **error_responses(404, 413, 415, 422, 503),
}


def motion_answer(
    fmt: str,
    library_id: str,
    motion: Any,
    steps: list[dict],
    metrics: Mapping[str, Any],
) -> Response:
    """A finished motion in the requested format."""
    if fmt == "bvh":
        return Response(write_bvh(motion), media_type=BVH_MEDIA)
    if fmt == "ndjson":
        header = {"skeleton": motion.skeleton.to_dict(), "fps": float(motion.fps), "library": library_id,
                  "frame_count": motion.frame_count}
        chunks = [(motion.root_positions, motion.rotations)]
        lines = payloads.ndjson_lines(header, chunks, lambda: {"steps": steps, "metrics": dict(metrics)})
        return StreamingResponse(lines, media_type=NDJSON_MEDIA)
    return payloads.ORJSONResponse(payloads.motion_payload(library_id, motion, steps, metrics))
