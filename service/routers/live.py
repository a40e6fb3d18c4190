"""`WS /v1/libraries/{id}/live`: interactive stepping — start with two footsteps, then one message per step."""

from __future__ import annotations

from typing import Any

import orjson
from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from service.errors import engine_error_detail, engine_error_types, validation_items
from service.models import LiveEnd, LiveFootstep, LiveStart
from service.payloads import dumps, frames
from service.settings import Settings

router = APIRouter(tags=["live"])

MESSAGES = {"start": LiveStart, "footstep": LiveFootstep, "end": LiveEnd}


class LiveWalk:
    """The footsteps received so far and the frames sent; each new footstep synthesises one more step."""

    def __init__(self, library: Any, start: LiveStart) -> None:
        self.library = library
        self.fps = start.fps
        self.foot_locking = start.foot_locking
        self.terrain = start.terrain.model_dump() if start.terrain is not None else None
        self.footsteps = [f.model_dump() for f in start.footsteps]
        self.frame_count = 0
        self.steps: list[dict] = []

    def add(self, footstep: dict) -> dict[str, Any]:
        """Synthesise the step that lands on `footstep`; raises the engine's error (nothing changes then)."""
        from engine.walk import synthesize_walk

        index = len(self.footsteps)
        window = self.footsteps[-2:] + [footstep]
        walk = synthesize_walk(
            self.library, window, fps=self.fps, foot_locking=self.foot_locking, strict=False, terrain=self.terrain
        )
        info = dict(walk.steps[-1])
        start, end = int(info["start_frame"]), int(info["end_frame"])
        # Steps share their boundary frame: the first step sends it, later ones start after it.
        first = start if index == 2 else start + 1
        root = walk.motion.root_positions[first : end + 1]
        rotations = walk.motion.rotations[first : end + 1]
        self.footsteps.append(footstep)
        message = {
            "type": "step",
            "footstep": index,
            "foot": footstep["foot"],
            "start_frame": self.frame_count,
            "end_frame": self.frame_count + len(root) - 1,
            "root_positions": frames(root),
            "rotations": frames(rotations),
            "params": info.get("params", {}),
            "clamped": bool(info.get("clamped", False)),
        }
        self.frame_count += len(root)
        self.steps.append({k: message[k] for k in ("footstep", "foot", "start_frame", "end_frame", "params", "clamped")})
        return message

    def metrics(self) -> dict[str, Any]:
        return {"step_count": len(self.steps), "frame_count": self.frame_count, "steps": self.steps}


def _error(detail: Any) -> bytes:
    return dumps({"type": "error", "detail": detail})


def parse_message(text: str) -> tuple[str, Any] | bytes:
    """(type, validated model) or the error message to send back."""
    try:
        data = orjson.loads(text)
    except orjson.JSONDecodeError as error:
        return _error(f"not JSON: {error}")
    kind = data.get("type") if isinstance(data, dict) else None
    if kind not in MESSAGES:
        return _error(f"'type' must be one of {sorted(MESSAGES)}, got {kind!r}")
    try:
        return kind, MESSAGES[kind].model_validate(data)
    except ValidationError as error:
        return _error(validation_items(error.errors()))


@router.websocket("/v1/libraries/{id}/live")
async def live(websocket: WebSocket, id: str) -> None:
    registry = websocket.app.state.registry
    settings: Settings = websocket.app.state.settings
    library = registry.get(id)
    await websocket.accept()
    if library is None:
        await websocket.send_bytes(_error(f"library {id!r} not found; known: {sorted(registry.ids())}"))
        await websocket.close(code=1008, reason="unknown library")
        return
    session: LiveWalk | None = None
    engine_errors = engine_error_types()
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            text = message.get("text")
            if text is None:
                text = (message.get("bytes") or b"").decode("utf-8", errors="replace")
            parsed = parse_message(text)
            if isinstance(parsed, bytes):
                await websocket.send_text(parsed.decode())
                continue
            kind, body = parsed
            if kind == "start":
                if not settings.fps_min <= body.fps <= settings.fps_max:
                    await websocket.send_text(_error(f"fps must be between {settings.fps_min} and {settings.fps_max}").decode())
                    continue
                session = LiveWalk(library, body)
                header = {"type": "header", "library": id, "skeleton": library.skeleton.to_dict(), "fps": float(body.fps)}
                await websocket.send_text(dumps(header).decode())
            elif session is None:
                await websocket.send_text(_error("send a 'start' message with the first two footsteps first").decode())
            elif kind == "footstep":
                if len(session.footsteps) >= settings.max_footsteps:
                    await websocket.send_text(_error(f"at most {settings.max_footsteps} footsteps per walk").decode())
                    continue
                try:
                    step = await run_in_threadpool(session.add, body.footstep.model_dump())
                except engine_errors as error:
                    await websocket.send_text(_error(engine_error_detail(error)).decode())
                    continue
                await websocket.send_text(dumps(step).decode())
            else:  # end
                await websocket.send_text(dumps({"type": "end", "metrics": session.metrics()}).decode())
                await websocket.close(code=1000)
                return
    except WebSocketDisconnect:
        return
