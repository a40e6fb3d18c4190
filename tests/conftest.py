"""Shared fixtures: paths to the real CMU capture (tests skip where it is absent), the built-in library, a small saved one."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
CMU_DIR = SHARED_DATA / "cmu"
CMU_FILES = sorted(CMU_DIR.glob("*.bvh")) if CMU_DIR.is_dir() else []


@pytest.fixture
def cmu_files() -> list[Path]:
    if not CMU_FILES:
        pytest.skip("../shared/data/cmu is absent")
    return CMU_FILES


@pytest.fixture(scope="session")
def default_library(tmp_path_factory):
    """The built-in procedural `default` library, built once per test session into a temporary cache."""
    from engine.procedural import default_library as build

    cache = tmp_path_factory.getbasetemp() / "default-library-cache"
    cache.mkdir(exist_ok=True)
    return build(cache)


SMALL_GRID = {"forward_m": (0.4, 0.8), "lateral_m": (0.1, 0.25), "rise_m": (0.0,), "turn_deg": (0.0,)}


@pytest.fixture(scope="session")
def saved_library_files(tmp_path_factory) -> list[tuple[str, bytes]]:
    """A small procedural library written by Library.save, as (relative name, bytes) for a multipart upload."""
    from engine.procedural import default_library as build

    root = tmp_path_factory.mktemp("saved")
    build(root / "cache", grid=SMALL_GRID).save(root / "lib")
    folder = root / "lib"
    return [(str(p.relative_to(folder)), p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()]
