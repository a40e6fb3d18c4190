"""`GET /health`: the server is up, which libraries it serves and which failed to load."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter

from service.deps import RegistryDep
from service.models import HealthOut
from service.payloads import ORJSONResponse

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthOut, response_class=ORJSONResponse)
def health(registry: RegistryDep) -> ORJSONResponse:
    registry.refresh(wait=False)  # folders written, broken or removed by others; not waiting on a fit in progress
    return ORJSONResponse(
        {"status": "ok", "libraries": sorted(registry.ids()),
         "failed": [{"id": f.id, "path": Path(f.path).name, "error": registry.public(f.error)} for f in registry.failures()]}
    )
