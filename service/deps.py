"""Request dependencies: the app's settings, registry and synthesis threads, a library by id, and the bearer key for
writes."""

from __future__ import annotations

import hmac
from collections.abc import Callable, Coroutine
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Request, Response
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from engine.text import quoted
from service.errors import is_form
from service.registry import Registry
from service.routers.common import invalid
from service.settings import Settings
from service.synthesis import Synthesis

_bearer = HTTPBearer(auto_error=False, description="The key set in STOPY_API_KEY.")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_registry(request: Request) -> Registry:
    return request.app.state.registry


def get_synthesis(request: Request) -> Synthesis:
    """The threads a walk or step is synthesised and serialised on (not the request's own)."""
    return request.app.state.synthesis


def get_library(
    library_id: Annotated[str, Path(alias="id", description="Library id, e.g. `default`.")],
    registry: Annotated[Registry, Depends(get_registry)],
) -> tuple[str, Any]:
    library = registry.get(library_id)
    if library is None:
        failure = registry.failure(library_id)
        if failure is not None:
            raise HTTPException(404, f"library {quoted(library_id)} is not served: its folder failed to load "
                                     f"({registry.public(failure.error)})")
        raise HTTPException(404, f"library {quoted(library_id)} not found; known: {sorted(registry.ids())}")
    return library_id, library


def require_api_key(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    settings: Annotated[Settings, Depends(get_settings)],
) -> None:
    if not settings.api_key:
        raise HTTPException(403, "writes are disabled: the server has no STOPY_API_KEY configured")
    if credentials is None:
        scheme = request.headers.get("authorization", "").strip().split(" ", 1)[0]
        wanted = "'Authorization: Bearer <key>' header"
        if not scheme:
            said = f"missing {wanted}"
        elif scheme.lower() == "bearer":  # (it was told its scheme is 'Bearer', as if that were wrong)
            said = f"the Authorization header has no key after 'Bearer': send an {wanted}"
        else:
            said = f"the Authorization header's scheme is {quoted(scheme)}: send an {wanted}"
        raise HTTPException(401, said, headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(credentials.credentials.encode(), settings.api_key.encode()):
        raise HTTPException(403, "wrong API key")


class KeyFirstRoute(APIRoute):
    """A route whose POST checks the API key, then that the body is a form, before its body is read: FastAPI
    reads a form body before it solves the route's dependencies, so an upload without the key was taken in whole
    (60 MB, say) before the 401, and a malformed one got the parser's error instead."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def key_first(request: Request) -> Response:
            if request.method == "POST":
                require_api_key(request, await _bearer(request), get_settings(request))
                kind = request.headers.get("content-type", "")
                if not is_form(kind):  # (a JSON body with an id was told "id: Field required")
                    raise invalid("body", f"send a multipart/form-data body (curl -F id=mine -F files=@clip.bvh), not "
                                          f"{quoted(kind) if kind else 'one without a Content-Type'}")
            return await handler(request)

        return key_first


SettingsDep = Annotated[Settings, Depends(get_settings)]
RegistryDep = Annotated[Registry, Depends(get_registry)]
SynthesisDep = Annotated[Synthesis, Depends(get_synthesis)]
LibraryDep = Annotated[tuple[str, Any], Depends(get_library)]
