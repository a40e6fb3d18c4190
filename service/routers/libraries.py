"""Library resources: list, detail, import from uploaded capture, delete."""

from __future__ import annotations

import errno
import json
import logging
from pathlib import Path, PurePosixPath
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, HTTPException, Request, UploadFile
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from engine.bvh import bvh_text
from engine.capture import MAX_SMOOTH_HZ, MIN_SMOOTH_HZ, SMOOTH_HZ, smooth_hz_problem
from engine.importer import import_capture
from engine.text import quoted
from service import payloads
from service.deps import KeyFirstRoute, LibraryDep, RegistryDep, require_api_key
from service.errors import unreadable_json
from service.models import LibraryDetail, LibraryImported, LibraryList
from service.payloads import ORJSONResponse
from service.registry import PublishedAway, Registry, squatter_problem
from service.settings import LIBRARY_ID_PATTERN, LIBRARY_ID_RULE, MAX_TITLE_CHARS, case_twin_problem, title_problem
from service.routers.common import error_responses, invalid

IMPORT_FIELDS = ("id", "scale", "mapping", "smooth_hz", "title")  # the import's form fields but its files
log = logging.getLogger("stopy.service")
router = APIRouter(prefix="/v1/libraries", tags=["libraries"], route_class=KeyFirstRoute)  # the import: key, then body


@router.get("", response_model=LibraryList, response_class=ORJSONResponse, summary="List libraries")
def list_libraries(registry: RegistryDep) -> ORJSONResponse:
    registry.refresh()  # libraries imported or deleted elsewhere (CLI, other workers) since the last look
    summaries = [payloads.library_summary(library_id, lib) for library_id, lib in sorted(registry.items())]
    return ORJSONResponse({"libraries": summaries})


@router.get(
    "/{id}",
    response_model=LibraryDetail,
    response_class=ORJSONResponse,
    responses=error_responses(404),
    summary="Library detail",
)
def library_detail(library: LibraryDep) -> ORJSONResponse:
    library_id, lib = library
    return ORJSONResponse(payloads.library_detail(library_id, lib))


@router.post(
    "",
    status_code=201,
    response_model=LibraryImported,
    response_class=ORJSONResponse,
    responses=error_responses(401, 403, 409, 413, 415, 422, 507),
    dependencies=[Depends(require_api_key)],
    summary="Import capture into a new library",
)
async def import_library(
    request: Request,
    registry: RegistryDep,
    id: Annotated[str, Form(description=f"The new library's id: {LIBRARY_ID_RULE}.", pattern=LIBRARY_ID_PATTERN)],
    files: Annotated[list[UploadFile], File(description="BVH clips of walking (or the files of a saved library).")],
    scale: Annotated[float | None, Form(gt=0, le=1000, allow_inf_nan=False, description="Metres per file unit.")] = None,
    mapping: Annotated[str | None, Form(description="JSON object of rig roles to joint names.")] = None,
    smooth_hz: Annotated[float | None, Form(ge=0, le=MAX_SMOOTH_HZ, allow_inf_nan=False, description=(
        f"Low-pass cutoff (Hz) for the capture's jitter before it is cut into steps, at least {MIN_SMOOTH_HZ:g}; 0 "
        f"keeps it as captured (default {SMOOTH_HZ:g})."))] = None,
    title: Annotated[str | None, Form(max_length=MAX_TITLE_CHARS, description=(
        "A human-readable title for imported capture (default: '<id> (imported capture)'); a saved library "
        "keeps the one in its library.json."))] = None,
) -> ORJSONResponse:
    """Cut uploaded walking capture (BVH) into steps and serve it as library `id`; the answer's `import` says
    which steps were kept or rejected and why. The files of a saved library (`library.json`, `clips/...`) are
    accepted as they are. The library folder is written under a temporary name and renamed when complete."""
    form = await request.form()  # (read already for the fields above: a field given twice kept its last value)
    unknown = sorted(set(form.keys()) - {*IMPORT_FIELDS, "files"})
    if unknown:  # (a misspelt option was dropped without a word, as no JSON body's is)
        raise invalid(unknown[0], f"unknown field {quoted(unknown[0])}; the fields are {', '.join(('files',) + IMPORT_FIELDS)}")
    for field in IMPORT_FIELDS:
        if len(form.getlist(field)) > 1:
            raise invalid(field, f"given {len(form.getlist(field))} times; give it once")
    if registry.is_builtin(id) or await run_in_threadpool(registry.get, id) is not None:  # (it may load: off the loop)
        raise HTTPException(409, f"library {id!r} exists already")
    if (problem := case_twin_problem(id, await run_in_threadpool(registry.taken))) is not None:
        raise HTTPException(409, problem)
    if (problem := squatter_problem(Path(registry.settings.library_dir), id)) is not None:  # (a broken link there was a 500, a file "exists already")
        raise HTTPException(409, problem)
    if (Path(registry.settings.library_dir) / id).is_dir():  # (refused once the whole upload was cut into steps)
        raise HTTPException(409, f"the library folder holds a folder named {id!r} that serves no library (empty, or "
                                 f"it failed to load: /health lists those): remove it or pick another id")
    roles = _parse_mapping(mapping)
    if title is not None and (problem := title_problem(title)) is not None:
        raise invalid("title", f"the title {problem}")
    if (problem := smooth_hz_problem(smooth_hz)) is not None:
        raise invalid("smooth_hz", problem)
    uploads = [(upload.filename or "", await upload.read()) for upload in files]
    try:
        staged = registry.temp_folder()
    except OSError as error:
        raise storage_error(registry, error) from error
    try:
        summary = await run_in_threadpool(_build_library, registry, staged, id, uploads, scale, roles, smooth_hz, title)
        library = await run_in_threadpool(_publish, registry, id, staged)
    finally:
        Registry.discard_staged(staged)
    detail = payloads.library_detail(id, library)
    if summary is not None:
        detail["import"] = summary
    return ORJSONResponse(detail, status_code=201)


@router.delete(
    "/{id}",
    status_code=204,
    response_class=Response,
    responses=error_responses(401, 403, 404, 507),
    dependencies=[Depends(require_api_key)],
    summary="Delete an imported library",
)
def delete_library(id: str, registry: RegistryDep) -> Response:
    if registry.is_builtin(id):
        raise HTTPException(403, f"the built-in library {id!r} cannot be deleted")
    try:
        removed = registry.remove(id)
    except OSError as error:
        if error.errno not in STORAGE_ERRNOS:
            raise
        log.warning("library %r could not be removed from the library folder %s: %s", id,
                    registry.settings.library_dir, error)
        raise HTTPException(507, f"the library could not be removed from the server's library folder "
                                 f"(STOPY_LIBRARY_DIR): {error.strerror or error}; it is still served") from error
    if not removed:
        raise HTTPException(404, f"library {quoted(id)} not found")
    return Response(status_code=204)


def _parse_mapping(mapping: str | None) -> dict[str, str] | None:
    if mapping is None or mapping == "":
        return None
    try:
        roles = json.loads(mapping)
    except ValueError as error:  # JSONDecodeError, or an integer past Python's digit limit
        raise invalid("mapping", f"not JSON: {unreadable_json(error)}") from error
    except RecursionError as error:
        raise invalid("mapping", "nested too deeply: expected an object of role -> joint name strings") from error
    if not isinstance(roles, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in roles.items()):
        raise invalid("mapping", "must be a JSON object of role -> joint name strings")
    return roles


def _build_library(
    registry: Registry, staged: Path, library_id: str, uploads: list[tuple[str, bytes]], scale: float | None, roles,
    smooth_hz: float | None, title: str | None = None,
) -> dict[str, Any] | None:
    """Write the library into `staged`: BVH clips through the importer (-> its summary), or a saved library's files."""
    if not uploads:
        raise invalid("files", "no files uploaded")
    for index, (name, _) in enumerate(uploads):  # before any work: a NUL ends the name in any file system
        if "\0" in name:
            raise invalid(f"files[{index}]", f"file name {name!r} holds a NUL character")
    _refuse_repeats([name for name, _ in uploads], uploads)
    if all(name.lower().endswith(".bvh") for name, _ in uploads):
        return _import_bvh(registry, staged, library_id, uploads, scale, roles,
                           SMOOTH_HZ if smooth_hz is None else smooth_hz, title)
    options = {"scale": scale, "mapping": roles, "smooth_hz": smooth_hz, "title": title}
    if given := [name for name, value in options.items() if value is not None]:  # (all of them were dropped unsaid)
        raise invalid(given[0], f"a saved library's files are served as saved (its steps already cut, scaled and "
                                f"filtered, its title in library.json): send {given[0]} with BVH capture only")
    targets = [_safe_relative(name, index) for index, (name, _) in enumerate(uploads)]
    _refuse_repeats(targets, uploads)  # the same file under two spellings ("a/b", "a\\b", "a//b")
    if PurePosixPath("library.json") not in targets:
        index = next(i for i, (name, _) in enumerate(uploads) if not name.lower().endswith(".bvh"))
        raise invalid(f"files[{index}]", f"{quoted(uploads[index][0])} is no BVH file (its name does not end in .bvh), "
                                         f"and no library.json came with it: upload either BVH capture files only, or "
                                         f"a saved library's files with its library.json at the top")
    document = uploads[targets.index(PurePosixPath("library.json"))][1]
    title = _saved_title(document)
    if title is not None and (problem := title_problem(title)) is not None:  # as an imported library's
        raise invalid("files", f"library.json: title {problem}")
    for index, ((name, content), target) in enumerate(zip(uploads, targets)):
        try:
            (staged / target).parent.mkdir(parents=True, exist_ok=True)
            (staged / target).write_bytes(content)
        except OSError as error:  # e.g. "a" and "a/b" both uploaded, or a name the file system refuses
            if error.errno in STORAGE_ERRNOS:  # (a full disk blamed the upload's file name)
                raise storage_error(registry, error) from error
            raise invalid(f"files[{index}]", f"file name {name!r} cannot be stored: {error.strerror or error}") from error
    return None


def _refuse_repeats(keys: list, uploads: list[tuple[str, bytes]]) -> None:
    """A 422 naming the first upload whose key (its name, or where it is stored) an earlier one has: the second
    would silently take the first's place."""
    seen: dict[Any, int] = {}
    for index, key in enumerate(keys):
        if key in seen:
            raise invalid(f"files[{index}]", f"file name {quoted(uploads[index][0])} was sent already, as "
                                             f"{quoted(uploads[seen[key]][0])} (files[{seen[key]}])")
        seen[key] = index


def _saved_title(document: bytes) -> str | None:
    """The title a saved library's library.json gives (None: none, or not readable: loading it will say why)."""
    try:
        doc = json.loads(document)
    except (ValueError, RecursionError):
        return None
    title = doc.get("title") if isinstance(doc, dict) else None
    return title if isinstance(title, str) else None


def _import_bvh(registry, staged, library_id, uploads, scale, roles, smooth_hz, title=None) -> dict[str, Any]:
    clips = [(name, bvh_text(content)) for name, content in uploads]
    try:
        library, summary = import_capture(
            clips, library_id=library_id, scale=scale, mapping=roles, cache_dir=registry.settings.cache_dir,
            smooth_hz=smooth_hz, title=title or None,
        )
    except ValueError as error:  # CaptureError, BVHError, RigError ...: the input is not usable walking capture
        raise invalid(getattr(error, "field", None) or "files", str(error)) from error
    try:
        library.save(staged)
    except OSError as error:
        raise storage_error(registry, error) from error
    return summary


STORAGE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO}


def storage_error(registry: Registry, error: OSError) -> HTTPException:
    """507 for a library that cannot be written into the library dir (full, read-only, not ours): the server's
    storage, not the upload, is at fault."""
    log.warning("an import could not be stored in the library folder %s: %s", registry.settings.library_dir, error)
    return HTTPException(507, f"the library could not be stored in the server's library folder (STOPY_LIBRARY_DIR): "
                              f"{error.strerror or error}; nothing was imported")


MAX_NAME_BYTES = 255  # per path component, as most file systems allow


def _safe_relative(name: str, index: int) -> PurePosixPath:
    path = PurePosixPath(name.replace("\\", "/"))
    if not name or "\0" in name or path.is_absolute() or ".." in path.parts or any(p.startswith(".") for p in path.parts):
        raise invalid(f"files[{index}]", f"file name {name!r} must be a relative path inside the library")
    if len(path.parts) > 8 or any(len(p.encode()) > MAX_NAME_BYTES for p in path.parts):
        raise invalid(f"files[{index}]", f"file name {quoted(name, 80)} is too long (at most 8 folders deep, "
                                         f"{MAX_NAME_BYTES} bytes a part)")
    return path


def _publish(registry: Registry, library_id: str, staged: Path) -> Any:
    try:
        return registry.publish(library_id, staged)
    except FileExistsError as error:
        raise HTTPException(409, f"library {library_id!r} exists already") from error
    except PublishedAway as error:  # (it was a 422 blaming the upload: "clip ... is missing")
        raise HTTPException(409, f"library {library_id!r} was deleted or replaced by another process while it loaded; "
                                 f"import it again") from error
    except OSError as error:
        if error.errno in STORAGE_ERRNOS:
            raise storage_error(registry, error) from error
        raise
    except ValueError as error:
        raise invalid("files", f"the uploaded library does not load: {registry.public(str(error))}") from error
