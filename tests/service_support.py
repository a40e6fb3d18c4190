"""Fixtures and courses shared by the service tests: an app on temporary folders around the session's default library."""

from __future__ import annotations

import math

import pytest

from service.app import create_app
from service.registry import Registry
from service.settings import Settings

API_KEY = "test-key-7f3a"
AUTH = {"Authorization": f"Bearer {API_KEY}"}


def straight_course(count: int, stride_m: float = 0.65, width_m: float = 0.2, first: str = "left") -> list[dict]:
    """`count` alternating footprints along +Z, left feet at +X."""
    feet = [first, "right" if first == "left" else "left"]
    course = []
    for i in range(count):
        foot = feet[i % 2]
        x = width_m / 2 if foot == "left" else -width_m / 2
        course.append({"foot": foot, "position": [x, 0.0, i * stride_m], "yaw_deg": 0.0})
    return course


def curve_course(count: int, radius_m: float = 3.0, stride_m: float = 0.6) -> list[dict]:
    """Alternating footprints around a left-hand circle."""
    course = []
    for i in range(count):
        foot = "left" if i % 2 == 0 else "right"
        angle = i * stride_m / radius_m
        r = radius_m - (0.1 if foot == "left" else -0.1)
        course.append(
            {
                "foot": foot,
                "position": [radius_m - r * math.cos(angle), 0.0, r * math.sin(angle)],
                "yaw_deg": math.degrees(angle),
            }
        )
    return course


def make_settings(root, **overrides) -> Settings:
    values = dict(
        library_dir=root / "libraries",
        cache_dir=root / "cache",
        api_key=API_KEY,
        max_footsteps=64,
        max_body_bytes=200_000,
        max_upload_bytes=20_000_000,
    )
    values.update(overrides)
    return Settings(_env_file=None, **values)


def make_app(settings: Settings, default_library):
    """An app whose built-in library is the session's (built once), other libraries from `settings`."""
    registry = Registry(settings, default_factory=lambda cache_dir: default_library)
    return create_app(settings, registry=registry)


@pytest.fixture(scope="session")
def service_settings(tmp_path_factory) -> Settings:
    return make_settings(tmp_path_factory.mktemp("service"))


@pytest.fixture(scope="session")
def service_app(service_settings, default_library):
    return make_app(service_settings, default_library)


@pytest.fixture(scope="session")
def client(service_app):
    from fastapi.testclient import TestClient

    with TestClient(service_app) as test_client:
        yield test_client
