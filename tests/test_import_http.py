"""Capture import over HTTP: POST /v1/libraries with real CMU clips, refusals answered 422, nothing written."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from conftest import CMU_DIR
from service_support import AUTH, make_app, make_settings, straight_course
from service.models import ImportReport, LibraryImported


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
    # the answer is what the OpenAPI contract says, its import report too (which the schema did not have)
    assert LibraryImported.model_validate(body).import_ is not None and set(body["import"]) == set(ImportReport.model_fields)
    assert {e["foot"] for e in body["examples"]} == {"left", "right"}
    assert entries(settings.library_dir) == ["cmu35"]
    assert body["title"] == "cmu35 (imported capture)"
    titled = post_clips(client, "titled", ["35_01.bvh"], title="Subject 35, walking")
    assert titled.status_code == 201 and titled.json()["title"] == "Subject 35, walking", titled.text
    assert client.get("/v1/libraries/titled").json()["title"] == "Subject 35, walking"
    walk = client.post("/v1/libraries/cmu35/walk", json={"footsteps": straight_course(8, stride_m=0.9), "fps": 30})
    assert walk.status_code == 200, walk.text
    assert all(s["clamped"] for s in walk.json()["steps"])  # 0.9 m steps: beyond the captured 0.72 m, clamped


def test_http_import_low_passes_the_capture_unless_told_not_to(fresh, cmu_files):
    client, settings = fresh
    smoothed = post_clips(client, "smoothed", ["35_01.bvh"]).json()["import"]
    raw = post_clips(client, "raw", ["35_01.bvh"], smooth_hz="0").json()["import"]
    assert smoothed["smooth_hz"] == 10.0 and any("low-passed at 10 Hz" in n for n in smoothed["notes"])
    assert raw["smooth_hz"] is None and not any("low-passed" in n for n in raw["notes"])
    for bad in ("-1", "0.5"):  # below 2 Hz the stride itself goes
        r = post_clips(client, "bad", ["35_01.bvh"], smooth_hz=bad)
        assert r.status_code == 422 and r.json()["detail"][0]["field"] == "smooth_hz", r.text
    assert entries(settings.library_dir) == ["raw", "smoothed"]


@pytest.mark.parametrize(
    "names, fields, needle, field",
    [
        (["131_01.bvh", "131_02.bvh"], {}, "turning on the spot", "files"),
        (["03_01.bvh"], {}, "no steady walking steps", "files"),
        (["35_01.bvh"], {"mapping": '{"left_ankle": "NoSuchJoint"}'}, "NoSuchJoint", "mapping"),  # it named files
        (["35_01.bvh"], {"mapping": '{"nose": "Head"}'}, "unknown role", "mapping"),
        (["35_01.bvh", "03_01.bvh"], {}, "another skeleton", "files"),
    ],
)
def test_http_import_refuses_unusable_capture_with_422(fresh, cmu_files, names, fields, needle, field):
    client, settings = fresh
    r = post_clips(client, "bad", names, **fields)
    assert r.status_code == 422, r.text
    assert needle in r.text and r.json()["detail"][0]["field"] == field, r.text
    assert entries(settings.library_dir) == []


def test_http_import_refuses_a_hop_a_tpose_two_frames_and_an_unknown_rig(fresh, cmu_files):
    import numpy as np

    from engine.bvh import parse_bvh, write_bvh
    from engine.motion import Motion
    from test_import import hop_motion

    client, settings = fresh
    text = (CMU_DIR / "35_01.bvh").read_text()
    base = parse_bvh(text)
    tpose = Motion(base.skeleton, base.fps, np.repeat(base.root_positions[:1], 240, 0), np.repeat(base.rotations[:1], 240, 0))
    cases = {
        "hop": (write_bvh(hop_motion(base)), "jump"),
        "tpose": (write_bvh(tpose), "heel strikes"),
        "two": (write_bvh(base[100:102]), "frame"),
        "odd": (text.replace("Left", "Port").replace("Right", "Starboard"), "mapping"),
    }
    for name, (clip, needle) in cases.items():
        r = client.post("/v1/libraries", data={"id": name}, files=[("files", (f"{name}.bvh", clip.encode(), "text/plain"))],
                        headers=AUTH)
        assert r.status_code == 422 and needle in r.text, (name, r.status_code, r.text)
    assert entries(settings.library_dir) == []
