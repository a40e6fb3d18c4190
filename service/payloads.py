"""Answer bodies built straight from engine objects and numpy arrays, serialised by orjson (no pydantic pass)."""

from __future__ import annotations

import asyncio
import logging
from typing import Any, AsyncIterator, Awaitable, Callable, Iterable, Iterator, Mapping

import numpy as np
import orjson
from fastapi.responses import JSONResponse

log = logging.getLogger("stopy.service")
JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _fallback(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value).tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot serialise {type(value).__name__}")


def dumps(payload: Any) -> bytes:
    return orjson.dumps(payload, default=_fallback, option=JSON_OPTIONS)


class ORJSONResponse(JSONResponse):
    """JSON written by orjson; numpy arrays go in as they are."""

    def render(self, content: Any) -> bytes:
        return dumps(content)


def frames(array: np.ndarray) -> np.ndarray:
    """A C-contiguous float64 array (what orjson's numpy path needs)."""
    return np.ascontiguousarray(array, dtype=np.float64)


def library_summary(library_id: str, library: Any) -> dict[str, Any]:
    pseudo = getattr(library, "pseudo_examples", None) or []
    if isinstance(pseudo, Mapping):
        pseudo_count = sum(len(group) for group in pseudo.values())
    else:
        pseudo_count = len(pseudo)
    return {
        "id": library_id,
        "title": library.title,
        "example_count": len(library.examples),
        "pseudo_example_count": int(pseudo_count),
        "fps": float(library.fps),
        "parameters": [
            {"name": p.name, "unit": p.unit, "min": float(p.min), "max": float(p.max), "typical": float(p.typical)}
            for p in library.parameters
        ],
    }


def library_detail(library_id: str, library: Any) -> dict[str, Any]:
    names = [p.name for p in library.parameters]
    detail = library_summary(library_id, library)
    detail.update(
        skeleton=library.skeleton.to_dict(),
        feet={foot: dict(joints) for foot, joints in library.feet.items()},
        examples=[
            {
                "name": example.name,
                "foot": example.foot,
                "params": dict(zip(names, np.asarray(example.params, dtype=float).tolist())),
                "keytimes_s": np.asarray(example.keytimes, dtype=float).tolist(),
            }
            for example in library.examples
        ],
        interpolation=dict(library.interpolation or {}),
    )
    return detail


def motion_payload(library_id: str, motion: Any, steps: list[dict], metrics: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "library": library_id,
        "fps": float(motion.fps),
        "frame_count": int(motion.frame_count),
        "skeleton": motion.skeleton.to_dict(),
        "root_positions": frames(motion.root_positions),
        "rotations": frames(motion.rotations),
        "steps": steps,
        "metrics": dict(metrics),
    }


def frame_lines(root: np.ndarray, rotations: np.ndarray, first: int) -> bytes:
    """One `frame` line per frame of root (F, 3) and rotations (F, J, 4), indexed from `first`."""
    root, rotations = frames(root), frames(rotations)
    return b"".join(dumps({"type": "frame", "index": first + f, "root": root[f], "rotations": rotations[f]}) + b"\n"
                    for f in range(root.shape[0]))


def _failed_line(index: int) -> bytes:
    # the status line is gone already: say so in the stream and stop (the input was checked before the first line,
    # so this is the server's fault: logged, not shown)
    log.exception("NDJSON stream failed after %d frames", index)
    return dumps({"type": "error", "detail": f"the walk failed after {index} frames: an internal error, logged by the "
                                             f"server"}) + b"\n"


def ndjson_lines(header: Mapping[str, Any], chunks: Iterable[tuple[np.ndarray, np.ndarray]], end: Any) -> Iterator[bytes]:
    """Header line, one `frame` line per frame of each chunk as it comes, then the end line.

    `chunks` yields (root (F,3), rotations (F,J,4)); `end` is called after the last chunk for the end line.
    """
    yield dumps({"type": "header", **header}) + b"\n"
    index = 0
    try:
        for root, rotations in chunks:
            block = frame_lines(root, rotations, index)
            index += root.shape[0]
            yield block
    except Exception:
        yield _failed_line(index)
        return
    yield dumps({"type": "end", **end()}) + b"\n"


async def ndjson_stream(header: Mapping[str, Any], next_block: Callable[[], Awaitable[tuple[bytes, int] | None]],
                        end: Any) -> AsyncIterator[bytes]:
    """As `ndjson_lines`, from awaited blocks of frame lines: `next_block()` gives (lines, frame count), or None
    after the last (so the frames are made and written on other threads, and the event loop only passes them on).
    Each block is asked for as the one before arrives, so it is made while that one is sent."""
    yield dumps({"type": "header", **header}) + b"\n"
    index = 0
    coming = asyncio.ensure_future(next_block())
    try:
        while (block := await coming) is not None:
            coming = asyncio.ensure_future(next_block())
            index += block[1]
            yield block[0]
    except Exception:
        yield _failed_line(index)
        return
    finally:
        coming.cancel()  # (a client gone: a block not begun is not made)
    yield dumps({"type": "end", **end()}) + b"\n"
