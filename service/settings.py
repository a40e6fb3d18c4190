"""Service settings read from `STOPY_*` environment variables (shared by the CLI and the server)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from engine.limits import MAX_FOOTSTEPS
from engine.text import against, not_one_line

FPS_MIN = 1
FPS_MAX = 240
LIBRARY_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"  # an imported library's id (a folder name)
LIBRARY_ID_RULE = "1-64 letters, digits, '_', '.' or '-', the first a letter or digit"  # the pattern, in words
MAX_TITLE_CHARS = 200  # an imported library's title
MAX_WORKERS = 64  # server processes


def case_twin_problem(library_id: str, taken) -> str | None:
    """Why `library_id` is refused when an id of `taken` differs from it in case alone (ids are folder names, and on
    a file system that does not tell case apart the two are one folder), or None."""
    twin = next((other for other in taken if other != library_id and other.lower() == library_id.lower()), None)
    if twin is None:
        return None
    return f"library id {library_id!r} differs from {twin!r} only in case (ids are folder names); choose another id"


def title_problem(title: str) -> str | None:
    """What is wrong with a library title, if anything: too long, or not one line of printable text (control
    characters, line separators, text direction controls: a title is printed in listings and terminals)."""
    if len(title) > MAX_TITLE_CHARS:
        return f"is {len(title)} characters long; at most {MAX_TITLE_CHARS}"
    if (problem := not_one_line(title)) is not None:
        return f"{problem}: a title is one line of printable text"
    return None


class Settings(BaseSettings):
    """Where libraries live, the API key for writes, and the request limits."""

    # an empty STOPY_* is unset (STOPY_LIBRARY_DIR= stored libraries in the current folder)
    model_config = SettingsConfigDict(env_prefix="STOPY_", extra="ignore", env_ignore_empty=True)

    library_dir: Path = Field(Path("./var/libraries"), description="Folder holding one sub-folder per imported library.")
    cache_dir: Path = Field(Path("./var/cache"), description="Precomputed interpolators, keyed by library content.")
    courses_dir: Path | None = Field(None, description="Folder of the example courses (unset: examples/ of the source tree).")
    api_key: str | None = Field(None, description="Bearer key for import and delete; unset = both refused.")
    max_footsteps: int = Field(MAX_FOOTSTEPS, ge=3, le=MAX_FOOTSTEPS, description="Most footsteps accepted in one walk.")
    max_body_bytes: int = Field(4_000_000, ge=1024, description="Largest JSON request body.")
    max_upload_bytes: int = Field(64_000_000, ge=1024, description="Largest multipart import body.")
    max_terrain_cells: int = Field(1_000_000, ge=1, description="Most heightfield samples in one terrain.")
    max_frames: int = Field(
        60_000, ge=2, description="Most frames in one walk (bounds the answer: about 95 MB of JSON with the 22 joints of default)."
    )
    max_live_sessions: int = Field(
        16, ge=1, description="Live (WebSocket) walks open at once in one server process: each holds its frames, up to max_frames (~46 MB)."
    )
    live_idle_s: float = Field(
        600.0, gt=0, le=86_400, description="A live (WebSocket) connection that sends no message this long is closed (code "
        "1008), and its walk's place goes to another."
    )
    shutdown_grace_s: int = Field(
        30, ge=0, le=3600, description="On SIGTERM, `stopy serve` lets requests in flight finish for this long, then "
        "closes the connections left (a client that stopped reading its answer held the server up for as long as it "
        "stayed)."
    )
    client_stall_s: float = Field(
        30.0, gt=0, le=86_400, description="An HTTP connection whose client reads nothing of its answer, or sends "
        "nothing more of its request, this long is dropped (an unread answer was held, in memory, as long as its client "
        "stayed)."
    )
    max_parallel_synthesis: int = Field(
        0, ge=0, description="Walks/steps synthesised at once in one server process (CPU-bound under the GIL); "
        "0 = the CPU cores shared out among the workers, at least one each."
    )
    workers: int = Field(
        1, ge=1, le=MAX_WORKERS, description="Server processes of `stopy serve` on one port, each with its own copy of the "
        "libraries (about 190 MB with `default`): walks are synthesised on as many cores at once."
    )
    cors_origins: str = Field(
        "", description="Web origins (comma-separated, e.g. 'http://localhost:5173'; '*' for any) whose pages may call "
        "the API and open live walks; unset: pages from the server's own origin only (and clients that are no web page)."
    )
    fps_min: int = Field(FPS_MIN, ge=FPS_MIN, le=FPS_MAX)
    fps_max: int = Field(FPS_MAX, ge=FPS_MIN, le=FPS_MAX)

    @field_validator("library_dir", "cache_dir", "courses_dir")
    @classmethod
    def _a_folder(cls, path: Path | None) -> Path | None:
        if path is not None and path.exists() and not path.is_dir():  # (it was "[Errno 17] File exists" on first use)
            raise ValueError(f"{str(path)!r} is not a folder")
        return path

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, value: str) -> str:
        for entry in (o.strip() for o in value.split(",")):
            scheme, _, rest = entry.rstrip("/").partition("://")
            if entry and entry != "*" and (scheme not in ("http", "https") or not rest or "/" in rest):
                # (an entry with a path, or no scheme, matched no page and said nothing)
                raise ValueError(f"{entry!r} is no origin: write scheme://host[:port] (e.g. 'http://localhost:5173'), "
                                 "or '*'")
        return value

    @model_validator(mode="after")
    def _fps_range(self) -> Settings:
        if self.fps_min > self.fps_max:  # every walk would be refused, "between 100 and 10"
            raise ValueError(f"STOPY_FPS_MIN ({self.fps_min}) must not exceed STOPY_FPS_MAX ({self.fps_max})")
        return self

    def allowed_origins(self) -> list[str]:
        """STOPY_CORS_ORIGINS as a list, as browsers send an Origin: lower case, no trailing slash (written
        'http://Game.Example:3000/', it matched no page)."""
        return [o.strip().rstrip("/").lower() for o in self.cors_origins.split(",") if o.strip()]

    def origin_allowed(self, origin: str | None, hosts: Sequence[str | None]) -> bool:
        """Whether a page from `origin` may open a live walk on the server reached as any of `hosts` (its Host
        header, and a proxy's X-Forwarded-Host: a page cannot set either on a WebSocket): no Origin (no web
        page), the server's own, or one of allowed_origins."""
        if origin is None:
            return True
        origin, allowed = origin.rstrip("/").lower(), self.allowed_origins()
        return "*" in allowed or origin in allowed or origin.partition("://")[2] in {h.lower() for h in hosts if h}

    def synthesis_threads(self) -> int:
        """Walks/steps one server process synthesises at once: more threads than its share of the cores only adds GIL
        contention and per-thread memory arenas."""
        return self.max_parallel_synthesis or max(1, (os.cpu_count() or 2) // self.workers)

    def ws_max_size(self) -> int:
        """The largest WebSocket message the server reads (uvicorn's `ws_max_size`): a live message over
        max_body_bytes is refused in words and the walk goes on, so it must be read first (beyond what uvicorn
        reads, the connection is closed with 1009). Twice the limit, and at least uvicorn's own 16 MiB."""
        return max(16 * 1024 * 1024, 2 * self.max_body_bytes)

    def fps_problem(self, fps: float) -> str | None:
        """Why `fps` is refused, or None."""
        if not self.fps_min <= fps <= self.fps_max:
            return f"fps must be between {self.fps_min} and {self.fps_max}, got {against(fps, self.fps_min, self.fps_max)}"
        return None

    def walk_problems(self, body, fps: float | None = None) -> list[tuple[str, str]]:
        """(field, message) for each limit a walk body (footsteps, fps, terrain: the walk request or the live start)
        is beyond, at `fps` when given instead of its own; the server (HTTP and live) and the CLI refuse the same."""
        problems = []
        if len(body.footsteps) > self.max_footsteps:
            problems.append(("footsteps", f"{len(body.footsteps)} footsteps, at most {self.max_footsteps} are accepted"))
        if (problem := self.fps_problem(body.fps if fps is None else fps)) is not None:
            problems.append(("fps", problem))
        if body.terrain is not None and body.terrain.cell_count > self.max_terrain_cells:
            problems.append(("terrain.heightfield.heights",
                             f"{body.terrain.cell_count} samples, at most {self.max_terrain_cells}"))
        return problems
