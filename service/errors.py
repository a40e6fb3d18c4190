"""Error answers: every bad input becomes a 4xx whose detail names the field, footstep or line."""

from __future__ import annotations

import logging
import sys
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import Response
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.routing import Match, Mount
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from engine.bvh import BVHError
from engine.text import quoted
from service.payloads import ORJSONResponse
from service.settings import LIBRARY_ID_PATTERN, LIBRARY_ID_RULE
from service.synthesis import ClientGone, ServerStopping

log = logging.getLogger("stopy.service")
BODY_PARSE_ERROR = "There was an error parsing the body"  # FastAPI's 400 for a body it cannot decode


def unreadable_json(error: BaseException) -> str:
    """Why a JSON text could not be read, in words rather than Python's: nested too deeply, a number with too many
    digits, or the parser's own message."""
    if isinstance(error, RecursionError):
        return "the JSON is nested too deeply"
    if isinstance(error, UnicodeDecodeError):  # (its byte order mark, or its zero bytes, said which encoding)
        return f"the JSON is not valid {error.encoding.upper()} text (byte {error.start}: {error.reason})"
    if isinstance(error, ValueError) and "integer string conversion" in str(error):
        return f"a number in the JSON has more than {sys.get_int_max_str_digits():,} digits"
    return str(error)


def split_location(loc: tuple | list) -> tuple[int | None, str]:
    """`("body", "footsteps", 2, "position", 0)` -> `(2, "position[0]")`; `("body", "fps")` -> `(None, "fps")`.

    Like the engine's walk errors: inside a footstep the field is relative to it.
    """
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    footstep = None
    if len(parts) >= 2 and parts[0] == "footsteps" and isinstance(parts[1], int):
        footstep, parts = parts[1], parts[2:]
    path = ""
    for part in parts:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return footstep, path or ("footstep" if footstep is not None else "body")


def validation_items(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pydantic errors as `{footstep, field, message}` like the engine's, plus FastAPI's usual `loc, msg, type`
    (the input itself is left out: it may be large or not JSON-able)."""
    items = []
    for error in errors:
        loc = list(error.get("loc", ()))
        footstep, field = split_location(loc)
        message = str(error.get("msg", "invalid"))
        if error.get("type") == "json_invalid":  # loc ends with the character offset, not a field
            footstep, field = None, "body"
            reason = (error.get("ctx") or {}).get("error")
            message = (f"not valid JSON at character {loc[-1]}" if loc else "not valid JSON") + (f": {reason}" if reason else "")
        elif error.get("type") == "missing" and loc == ["body"]:  # (said "Field required", of no field)
            message = "the request has no body: send a JSON object with Content-Type: application/json"
        elif error.get("type") == "model_attributes_type" and loc == ["body"]:
            message = f"{message}: send a JSON object with Content-Type: application/json"
        elif error.get("type") == "string_pattern_mismatch" and (error.get("ctx") or {}).get("pattern") == LIBRARY_ID_PATTERN:
            message = f"a library id is {LIBRARY_ID_RULE}"  # the rule in words, as the CLI says it
        elif loc[:2] == ["body", "files"] and "Expected UploadFile" in message:  # a plain field, or no filename=
            message = "must be a file: a form part with a filename (curl -F 'files=@clip.bvh')"
        items.append(
            {
                "footstep": footstep,
                "field": field,
                "message": message,
                "loc": loc,
                "msg": message,
                "type": error.get("type", "value_error"),
            }
        )
    return items


def engine_error_detail(error: Exception) -> Any:
    """The detail of an engine error: WalkError's list, BVHError's line, else the message (as one item, on the
    library: a library that cannot walk, say)."""
    errors = getattr(error, "errors", None)
    if isinstance(errors, list) and errors:
        return errors
    if hasattr(error, "reason"):
        return [{"footstep": None, "field": "files", "line": getattr(error, "line", None), "message": str(error)}]
    return [{"footstep": None, "field": "library", "message": str(error) or type(error).__name__}]


def engine_error_types() -> tuple[type[Exception], ...]:
    """ValueError (WalkError and the other engine input errors) plus BVHError."""
    return (ValueError, BVHError)


HTTP_METHODS = ("DELETE", "GET", "PATCH", "POST", "PUT")


def allowed_methods(request: Request) -> str:
    """The Allow header of a 405 (RFC 9110 §15.5.6): every method a route takes on the request's path, HEAD with GET
    (service.head answers it). The router's own named the first route's alone: `allow: GET` where DELETE is served
    too."""
    routes = [route for route in request.app.router.routes if not isinstance(route, Mount)]
    methods = {m for m in HTTP_METHODS
               if any(route.matches({**request.scope, "method": m})[0] is Match.FULL for route in routes)}
    if not methods:  # a mounted app's: the static files, which serve GET
        methods = {"GET"}
    if "GET" in methods:
        methods.add("HEAD")
    return ", ".join(sorted(methods))


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ClientGone)
    async def _gone(request: Request, error: ClientGone) -> Response:  # nobody reads it: the status says why, in logs
        return Response(status_code=499)

    @app.exception_handler(ServerStopping)
    async def _stopping(request: Request, error: ServerStopping) -> ORJSONResponse:
        return ORJSONResponse({"detail": "the server is stopping: send the request again"}, status_code=503,
                              headers={"Retry-After": "1", "Connection": "close"})

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, error: RequestValidationError) -> ORJSONResponse:
        cut = cut_short(request)
        if cut:  # its parts were read as far as they went: what is missing is the end, not a field
            item = {"footstep": None, "field": "body", "message": cut, "loc": ["body"], "msg": cut, "type": "body_unreadable"}
            return ORJSONResponse({"detail": [item]}, status_code=422)
        return ORJSONResponse({"detail": validation_items(list(error.errors()))}, status_code=422)

    @app.exception_handler(HTTPException)
    async def _http(request: Request, error: HTTPException) -> ORJSONResponse:
        if error.status_code == 400:  # a body FastAPI cannot decode (bytes that are not UTF-8), a broken multipart form
            cause = error.__cause__
            if error.detail != BODY_PARSE_ERROR:  # the form parser's own words: too many files, a part too large
                message = f"the body could not be read: {error.detail}"
                root = error
                while (root.__cause__ or root.__context__) is not None:  # what the form parser was told
                    root = root.__cause__ or root.__context__
                if root is not error and str(root) != error.detail:  # why the multipart data was invalid
                    why = "; a part's headers, its file name among them, must fit in 4 KB" if "header size" in str(root) else ""
                    message += f" ({root}{why})"
            else:
                message = BODY_PARSE_ERROR if cause is None else "the body could not be read: " + (
                    unreadable_json(cause) if isinstance(cause, (RecursionError, ValueError)) else f"{type(cause).__name__}: {cause}")
            item = {"footstep": None, "field": "body", "message": message, "loc": ["body"], "msg": message,
                    "type": "body_unreadable"}
            return ORJSONResponse({"detail": [item]}, status_code=422)
        headers = error.headers
        if error.status_code == 405:  # (the router names the methods of the first route on the path alone)
            headers = {**(headers or {}), "Allow": allowed_methods(request)}
        return ORJSONResponse({"detail": error.detail}, status_code=error.status_code, headers=headers)

    async def _engine(request: Request, error: Exception) -> ORJSONResponse:
        return ORJSONResponse({"detail": engine_error_detail(error)}, status_code=422)

    for error_type in engine_error_types():
        app.add_exception_handler(error_type, _engine)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, error: Exception) -> ORJSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return ORJSONResponse({"detail": f"internal error: {type(error).__name__}"}, status_code=500)


class JsonCORS(CORSMiddleware):
    """Starlette's CORS middleware with a refused preflight answered as every other error, `{"detail"}` in JSON
    (it was plain text), naming the setting where the origin is what it refuses."""

    def preflight_response(self, request_headers: Headers) -> Response:
        response = super().preflight_response(request_headers)
        if response.status_code != 400:
            return response
        detail = response.body.decode()  # "Disallowed CORS origin, method, ..."
        if not self.is_allowed_origin(request_headers["origin"]):
            detail += " (STOPY_CORS_ORIGINS)"
        headers = {k: v for k, v in response.headers.items() if k not in ("content-length", "content-type")}
        return ORJSONResponse({"detail": detail}, status_code=400, headers=headers)


class BodyTooLarge(HTTPException):
    def __init__(self, limit: int, setting: str) -> None:
        super().__init__(413, f"request body is larger than {limit} bytes (the limit set by {setting})")


def is_form(content_type: str) -> bool:
    """A multipart/form-data Content-Type (a media type's case is no matter)."""
    return content_type.lower().startswith("multipart/form-data")


def closing_delimiter(content_type: str) -> bytes | None:
    """The line that closes a multipart/form-data body of this Content-Type (`--boundary--`), or None."""
    lowered = content_type.lower()
    if not is_form(content_type) or "boundary=" not in lowered:
        return None
    at = lowered.index("boundary=") + len("boundary=")  # (the boundary's own case matters, the parameter's not)
    boundary = content_type[at:].split(";", 1)[0].strip().strip('"')
    return f"--{boundary}--".encode("latin-1", "replace") if boundary else None


def cut_short(request: Request) -> str | None:
    """Why a multipart body is incomplete (its closing boundary never came), or None."""
    closing = closing_delimiter(request.headers.get("content-type", ""))
    if closing is None or request.scope.get("state", {}).get("body_closed"):
        return None
    return f"the multipart body ends before its closing boundary ({closing.decode('latin-1')}): it was cut short"


class BodyLimits:
    """413 for request bodies over the limit, by Content-Length up front and by the bytes actually streamed; 415 for
    a compressed one (any Content-Encoding but identity).

    Uploads (POST to one of `upload_paths`) get their own, larger limit. Whether a multipart body's closing
    boundary came (anywhere: an epilogue may follow it) is kept in the request's state, for cut_short.
    """

    def __init__(self, app: ASGIApp, *, max_body_bytes: int, max_upload_bytes: int, upload_paths: set[str]) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.max_upload_bytes = max_upload_bytes
        self.upload_paths = upload_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if scope.get("method") == "POST" and scope.get("path", "").rstrip("/") in self.upload_paths:
            limit, setting = self.max_upload_bytes, "STOPY_MAX_UPLOAD_BYTES"
        else:
            limit, setting = self.max_body_bytes, "STOPY_MAX_BODY_BYTES"
        headers = Headers(scope=scope)
        encoding = headers.get("content-encoding", "").strip()
        if encoding.lower() not in ("", "identity"):  # (a gzip body was read as text: "not valid UTF-8, byte 1")
            detail = (f"request bodies are read as sent: Content-Encoding {quoted(encoding, 40)} is not supported; send "
                      f"it uncompressed")
            return await ORJSONResponse({"detail": detail}, status_code=415)(scope, receive, send)
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > limit:
            error = BodyTooLarge(limit, setting)
            response = ORJSONResponse({"detail": error.detail}, status_code=413, headers={"Connection": "close"})
            return await response(scope, receive, send)
        received = 0
        state = scope.setdefault("state", {})
        closing = closing_delimiter(headers.get("content-type", ""))
        seen = b""  # the end of the body so far: the closing boundary may come split across two chunks

        async def limited_receive() -> Message:
            nonlocal received, seen
            message = await receive()
            if message["type"] == "http.request":
                chunk = message.get("body", b"")
                received += len(chunk)
                if received > limit:
                    raise BodyTooLarge(limit, setting)
                if closing is not None and not state.get("body_closed"):
                    state["body_closed"] = closing in seen + chunk
                    seen = (seen + chunk)[-len(closing):]
            return message

        await self.app(scope, limited_receive, send)
