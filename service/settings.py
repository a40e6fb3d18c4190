"""Service settings read from `STOPY_*` environment variables (shared by the CLI and the server)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

FPS_MIN = 1
FPS_MAX = 240


class Settings(BaseSettings):
    """Where libraries live, the API key for writes, and the request limits."""

    model_config = SettingsConfigDict(env_prefix="STOPY_", extra="ignore")

    library_dir: Path = Field(Path("./var/libraries"), description="Folder holding one sub-folder per imported library.")
    cache_dir: Path = Field(Path("./var/cache"), description="Precomputed interpolators, keyed by library content.")
    api_key: str | None = Field(None, description="Bearer key for import and delete; unset = both refused.")
    max_footsteps: int = Field(1000, ge=3, description="Most footsteps accepted in one walk.")
    max_body_bytes: int = Field(4_000_000, ge=1024, description="Largest JSON request body.")
    max_upload_bytes: int = Field(64_000_000, ge=1024, description="Largest multipart import body.")
    max_terrain_cells: int = Field(1_000_000, ge=1, description="Most heightfield samples in one terrain.")
    max_frames: int = Field(
        60_000, ge=2, description="Most frames in one walk (bounds the answer: about 100 MB of JSON at 25 joints)."
    )
    max_parallel_synthesis: int = Field(
        0, ge=0, description="Walks/steps synthesised at once (CPU-bound under the GIL); 0 = one per CPU core."
    )
    fps_min: int = Field(FPS_MIN, ge=FPS_MIN, le=FPS_MAX)
    fps_max: int = Field(FPS_MAX, ge=FPS_MIN, le=FPS_MAX)
