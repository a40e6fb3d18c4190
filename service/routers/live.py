"""`WS /v1/libraries/{id}/live`: interactive stepping — start with two footsteps, then one message per step."""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Any

import orjson
from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from engine.footsteps import WalkError
from engine.text import quoted
from engine.walk import WalkChunk, WalkSynthesizer
from service.errors import engine_error_detail, engine_error_types, unreadable_json, validation_items
from service.models import ErrorOut, LiveEnd, LiveFootstep, LiveStart
from service.payloads import ORJSONResponse, dumps, frames
from service.settings import Settings

router = APIRouter(tags=["live"])
log = logging.getLogger("stopy.service")

MESSAGES = {"start": LiveStart, "footstep": LiveFootstep, "end": LiveEnd}


def step_message(chunk: WalkChunk) -> dict[str, Any]:
    return {
        "type": "step",
        "footstep": chunk.footstep,
        "foot": chunk.foot,
        "start_frame": chunk.start_frame,
        "end_frame": chunk.start_frame + len(chunk.root_positions) - 1,
        "root_positions": frames(chunk.root_positions),
        "rotations": frames(chunk.rotations),
        "params": chunk.params,
        "clamped": bool(chunk.clamped),
    }


class LiveWalk:
    """One live walk: the engine's causal synthesiser, fed a footstep at a time (a bad one changes nothing)."""

    def __init__(self, library: Any, start: LiveStart, max_frames: int | None = None) -> None:
        terrain = start.terrain.model_dump() if start.terrain is not None else None
        self.synthesizer = WalkSynthesizer(library, fps=start.fps, foot_locking=start.foot_locking, strict=start.strict,
                                           terrain=terrain, max_frames=max_frames)
        self.first_steps = [c for c in (self.synthesizer.add(f.model_dump()) for f in start.footsteps) if c is not None]

    @property
    def footstep_count(self) -> int:
        return len(self.synthesizer.footsteps)

    def add(self, footstep: dict) -> dict[str, Any]:
        return step_message(self.synthesizer.add(footstep))

    def end(self) -> dict[str, Any]:
        closing = self.synthesizer.finish()
        message: dict[str, Any] = {"type": "end", "metrics": closing.metrics, "steps": self.synthesizer.steps}
        if len(closing.root_positions):  # the frame on the last heel strike
            message.update(
                start_frame=closing.start_frame,
                root_positions=frames(closing.root_positions),
                rotations=frames(closing.rotations),
            )
        return message


def _error(detail: Any) -> str:
    return dumps({"type": "error", "detail": detail}).decode()


def parse_message(text: str, next_footstep: int | None) -> tuple[str | None, Any, str | None]:
    """(type, validated model, None), or (the type it names if known, None, the error message to send back)."""
    try:
        data = orjson.loads(text)
    except orjson.JSONDecodeError:
        try:  # NaN and Infinity are no JSON, yet a walk names the field that holds one (as over HTTP)
            data = json.loads(text)
        except (ValueError, RecursionError) as why:  # (said as over HTTP: 5,000 digits were "infinity as a double")
            return None, None, _error(f"not JSON: {unreadable_json(why)}")
    kind = data.get("type") if isinstance(data, dict) else None
    if not isinstance(kind, str) or kind not in MESSAGES:
        return None, None, _error(f"'type' must be one of {sorted(MESSAGES)}, got {quoted(kind)}")
    try:
        return kind, MESSAGES[kind].model_validate_json(text), None
    except ValidationError as error:
        items = validation_items(error.errors())
        for item in items:
            if kind == "footstep" and item["loc"][:1] == ["footstep"]:  # name it like the walk does
                item["footstep"] = next_footstep
                item["field"] = item["field"].removeprefix("footstep").lstrip(".") or "footstep"
        return kind, None, _error(items)


@router.get(
    "/v1/libraries/{id}/live",
    status_code=426,
    summary="Live stepping over a WebSocket (a plain HTTP request is told to upgrade)",
    responses={426: {"model": ErrorOut, "description": "Not a WebSocket request."}},
)
def live_over_http(id: str) -> ORJSONResponse:
    """A WebSocket: send `{"type": "start", "footsteps": [f0, f1], "fps", "foot_locking", "strict", "terrain"}`,
    then `{"type": "footstep", "footstep": f}` per step, then `{"type": "end"}`; the replies are `header` and the
    step landing on f1, one `step` (its frames) per footstep, and `end` (metrics, the closing frame), after which
    another `start` may follow; a bad message gets `{"type": "error", "detail"}` and the connection stays open.
    Over plain HTTP: 426."""
    detail = (f"/v1/libraries/{id}/live is a WebSocket endpoint: connect with a WebSocket client (ws:// or wss://) "
              f"and send a 'start' message")
    return ORJSONResponse({"detail": detail}, status_code=426, headers={"Upgrade": "websocket", "Connection": "Upgrade"})


def websocket_not_found(not_found):
    """The app router's default (`not_found`: its own) with a WebSocket to a path that has none answered 404, naming
    where live walks are (the server said a bare 403, as for a walk refused)."""

    async def default(scope, receive, send) -> None:
        if scope["type"] != "websocket" or "websocket.http.response" not in scope.get("extensions", {}):
            return await not_found(scope, receive, send)
        detail = (f"no WebSocket at {quoted(scope.get('path', ''), 120)}: live walks are at "
                  f"/v1/libraries/{{id}}/live")
        await WebSocket(scope, receive, send).send_denial_response(ORJSONResponse({"detail": detail}, status_code=404))

    return default


@router.websocket("/v1/libraries/{id}/live")
async def live(websocket: WebSocket, id: str) -> None:
    registry = websocket.app.state.registry
    settings: Settings = websocket.app.state.settings
    origin = websocket.headers.get("origin")
    forwarded = (websocket.headers.get("x-forwarded-host") or "").split(",")[0].strip()  # (the first proxy's)
    if not settings.origin_allowed(origin, (websocket.headers.get("host"), forwarded)):
        # any page a user opened could take the live walks (browsers let every page open a WebSocket)
        detail = f"pages from {quoted(origin, 120)} may not open live walks here (STOPY_CORS_ORIGINS)"
        if "websocket.http.response" in websocket.scope.get("extensions", {}):
            return await websocket.send_denial_response(ORJSONResponse({"detail": detail}, status_code=403))
        return await websocket.close(code=1008, reason=detail[:120])
    library = await run_in_threadpool(registry.get, id)  # (a first use loads it: off the event loop)
    await websocket.accept()
    if library is None:
        await websocket.send_text(_error(f"library {quoted(id)} not found; known: {sorted(registry.ids())}"))
        await websocket.close(code=1008, reason="unknown library")
        return
    state = websocket.app.state
    place = _Place(state, settings.max_live_sessions)
    try:
        await _live_walk(websocket, id, library, settings, place)
    except _TooMany:
        await websocket.send_text(_error(f"{state.live_sessions} live walks are open, the most this server holds "
                                         f"(STOPY_MAX_LIVE_SESSIONS): try again later"))
        await websocket.close(code=1013, reason="too many live walks")
    except _Stalled:  # the client stopped reading its replies: its place goes to another (the app returning closes)
        pass
    except Exception as error:  # the input was checked, so this is the server's fault: logged, said, closed
        log.exception("live walk failed")
        await websocket.send_text(_error(f"internal error: {type(error).__name__}; the walk is closed"))
        await websocket.close(code=1011, reason="internal error")
    finally:
        place.release()


class _Place:
    """A live walk's place among the STOPY_MAX_LIVE_SESSIONS open at once (app.state.live_sessions, counted on
    the event loop): taken by its first start, for as long as the connection stays."""

    def __init__(self, state, limit: int) -> None:
        self.state, self.limit, self.held = state, limit, False

    def take(self) -> None:
        if not self.held:
            if self.state.live_sessions >= self.limit:
                raise _TooMany
            self.state.live_sessions += 1
            self.held = True

    def release(self) -> None:
        if self.held:
            self.state.live_sessions -= 1
            self.held = False


class _TooMany(Exception):
    """A start beyond STOPY_MAX_LIVE_SESSIONS."""


class _Stalled(Exception):
    """A reply not taken by the client within SEND_TIMEOUT_S."""


SEND_TIMEOUT_S = 10.0  # a client that leaves its replies unread this long is let go (it would hold its place forever)


async def _send(websocket: WebSocket, text: str) -> None:
    try:
        await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
    except asyncio.TimeoutError:
        raise _Stalled from None


async def _live_walk(websocket: WebSocket, id: str, library: Any, settings: Settings, place: _Place) -> None:
    """The messages of one live walk, until it ends or the client goes."""
    synthesis = websocket.app.state.synthesis
    engine_errors = engine_error_types()
    session: LiveWalk | None = None
    try:
        while True:
            try:  # (an idle client held its place for as long as it stayed: 16 of them locked out every live walk)
                message = await asyncio.wait_for(websocket.receive(), settings.live_idle_s)
            except asyncio.TimeoutError:
                await _send(websocket, _error(f"no message for {settings.live_idle_s:g} s: the live walk is closed "
                                              f"(STOPY_LIVE_IDLE_S)"))
                await websocket.close(code=1008, reason="idle")
                return
            if message["type"] == "websocket.disconnect":
                return
            text, data = message.get("text"), message.get("bytes") or b""
            if len(data) > settings.max_body_bytes or (  # (a binary one by its bytes: 2 MB of 0xff read as 6 MB)
                    text is not None and len(text) * 4 > settings.max_body_bytes
                    and len(text.encode()) > settings.max_body_bytes):
                await _send(websocket, _error(f"message is larger than {settings.max_body_bytes} bytes (the limit set "
                                              f"by STOPY_MAX_BODY_BYTES)"))
                continue
            if text is None:  # a binary message is read as UTF-8 JSON text, as over HTTP
                try:
                    text = data.decode("utf-8")
                except UnicodeDecodeError as why:
                    await _send(websocket, _error(f"not JSON: {unreadable_json(why)}"))
                    continue
            kind, body, refusal = parse_message(text, session.footstep_count if session else None)
            if kind == "start":  # another start drops the walk, even one refused (what follows is the new walk's),
                session = None  # and its place: a walk that is refused holds none
                place.release()
            if refusal is not None:
                await _send(websocket, refusal)
                continue
            try:
                if kind == "start":
                    problems = settings.walk_problems(body)
                    if problems:
                        raise WalkError([{"footstep": None, "field": f, "message": m} for f, m in problems])
                    # the library as served now: deleted since the connection opened, it walked on; replaced, the
                    # old one did
                    library = await run_in_threadpool(websocket.app.state.registry.get, id)
                    if library is None:
                        await _send(websocket, _error(f"library {quoted(id)} is no longer served (deleted since this "
                                                      f"connection opened)"))
                        await websocket.close(code=1008, reason="unknown library")
                        return
                    place.take()  # before the walk is made: two starts at once cannot both pass the limit
                    try:
                        session = await synthesis.run_async(LiveWalk, library, body, settings.max_frames, urgent=True)
                    except BaseException:
                        place.release()  # a start that failed holds no place
                        raise
                    header = {"type": "header", "library": id, "skeleton": library.skeleton.to_dict(),
                              "fps": float(body.fps)}
                    await _send(websocket, dumps(header).decode())
                    for chunk in session.first_steps:
                        await _send(websocket, dumps(step_message(chunk)).decode())
                elif session is None:
                    await _send(websocket, _error("send a 'start' message with the first two footsteps first"))
                elif kind == "footstep":
                    if session.footstep_count >= settings.max_footsteps:
                        raise WalkError([{"footstep": session.footstep_count, "field": "footstep",
                                          "message": f"at most {settings.max_footsteps} footsteps per walk"}])
                    step = await synthesis.run_async(session.add, body.footstep.model_dump(), urgent=True)
                    await _send(websocket, dumps(step).decode())
                else:  # the walk is done; the connection stays for another start, and the place is free meanwhile
                    end, session = await synthesis.run_async(session.end, urgent=True), None
                    place.release()
                    await _send(websocket, dumps(end).decode())
            except engine_errors as error:
                await _send(websocket, _error(engine_error_detail(error)))
    except WebSocketDisconnect:
        return
