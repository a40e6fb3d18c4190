"""Capture import over HTTP: POST /v1/libraries with real CMU clips, refusals answered 422, nothing written."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from conftest import CMU_DIR
from service_support import AUTH, make_app, make_settings, straight_course


@pytest.fixture
def fresh(tmp_path, default_library):
    settings = make_settings(tmp_path, max_body_bytes=2_000_000)
    with TestClient(make_app(settings, default_library)) as client:
        yield client, settings


def post_clips(client, library_id, names, **fields):
    files = [("files", (n, (CMU_DIR / n).read_bytes(), "application/octet-stream")) for n in names]
    return client.post("/v1/libraries", data={"id": library_id, **fields}, files=files, headers=AUTH)


def entries(folder):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_http_import_of_real_capture_then_a_walk(fresh, cmu_files):
    client, settings = fresh
    r = post_clips(client, "cmu35", ["35_01.bvh"])
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["import"]["steps_accepted"] >= 4 and body["import"]["steps_found"] >= body["import"]["steps_accepted"]
    assert {e["foot"] for e in body["examples"]} == {"left", "right"}
    assert entries(settings.library_dir) == ["cmu35"]
    walk = client.post("/v1/libraries/cmu35/walk", json={"footsteps": straight_course(8, stride_m=0.9), "fps": 30})
    assert walk.status_code == 200, walk.text
    assert all(s["clamped"] for s in walk.json()["steps"])  # 0.9 m steps: beyond the captured 0.72 m, clamped


@pytest.mark.parametrize(
    "names, fields, needle",
    [
        (["131_01.bvh", "131_02.bvh"], {}, "turning on the spot"),
        (["03_01.bvh"], {}, "no steady walking steps"),
        (["35_01.bvh"], {"mapping": '{"left_ankle": "NoSuchJoint"}'}, "NoSuchJoint"),
        (["35_01.bvh", "03_01.bvh"], {}, "another skeleton"),
    ],
)
def test_http_import_refuses_unusable_capture_with_422(fresh, cmu_files, names, fields, needle):
    client, settings = fresh
    r = post_clips(client, "bad", names, **fields)
    assert r.status_code == 422, r.text
    assert needle in r.text
    assert entries(settings.library_dir) == []
