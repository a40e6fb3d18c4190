"""The course endpoints list and serve examples/*.json and refuse names outside the folder."""

from __future__ import annotations

import json

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.routers import courses
from service.settings import Settings

COURSE = {
    "footsteps": [
        {"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0},
        {"foot": "right", "position": [-0.1, 0.0, 0.6], "yaw_deg": 0},
        {"foot": "left", "position": [0.1, 0.0, 1.2], "yaw_deg": 0},
    ],
    "fps": 30,
    "terrain": {"heightfield": {"origin": [-1, -1], "cell_m": 0.5, "heights": [[0, 0], [0, 0.1]]}},
}


@pytest.fixture
def client(tmp_path):
    (tmp_path / "hill.json").write_text(json.dumps(COURSE))
    (tmp_path / "flat.json").write_text(json.dumps({"footsteps": COURSE["footsteps"]}))
    (tmp_path / "notes.json").write_text(json.dumps({"something": "else"}))
    (tmp_path / "broken.json").write_text("{not json")
    (tmp_path / "odd.json").write_text(json.dumps({"footsteps": [], "fps": "fast"}))  # no summary fits it
    app = FastAPI()
    app.include_router(courses.router)
    app.dependency_overrides[courses.courses_dir] = lambda: tmp_path
    return TestClient(app)


def test_list_names_only_usable_courses(client):
    listed = client.get("/v1/courses").json()["courses"]
    assert [c["name"] for c in listed] == ["flat", "hill"]
    hill = listed[1]
    assert hill["footstep_count"] == 3 and hill["has_terrain"] is True and hill["fps"] == 30
    assert listed[0]["has_terrain"] is False and listed[0]["fps"] is None


def test_get_returns_the_file_content(client):
    assert client.get("/v1/courses/hill").json() == COURSE


@pytest.mark.parametrize("name", ["missing", "broken", "notes", ".hill", "hill.json"])
def test_unknown_or_unusable_names_are_404(client, name):
    response = client.get(f"/v1/courses/{name}")
    assert response.status_code == 404
    assert "course" in response.json()["detail"]


def test_a_long_unknown_name_is_not_echoed_whole(client):
    response = client.get("/v1/courses/" + "x" * 5000)
    assert response.status_code == 404 and len(response.text) < 500 and "hill" in response.json()["detail"]


@pytest.mark.parametrize("name", ["..%2Fhill", "%2Fetc%2Fpasswd", "sub%2F..%2F..%2Fhill"])
def test_names_with_slashes_never_reach_a_file(client, name):
    assert client.get(f"/v1/courses/{name}").status_code == 404


def test_default_folder_is_the_repo_examples(monkeypatch):
    monkeypatch.delenv("STOPY_COURSES_DIR", raising=False)
    assert courses.courses_dir(Settings()) == courses.DEFAULT_COURSES_DIR
    assert courses.DEFAULT_COURSES_DIR.parent.joinpath("pyproject.toml").is_file()
    monkeypatch.setenv("STOPY_COURSES_DIR", "/somewhere/else")
    assert str(courses.courses_dir(Settings())) == "/somewhere/else"
