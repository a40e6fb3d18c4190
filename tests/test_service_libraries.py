"""Library import and delete (bearer key, atomic writes), a registry that survives broken library folders and
follows the library dir (imports and deletes by other workers or processes)."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from engine.humanoid import HUMANOID_RIG
from service.settings import LIBRARY_ID_RULE, Settings
from conftest import SMALL_GRID
from service_support import API_KEY, AUTH, make_app, make_settings, straight_course


@pytest.fixture
def fresh(tmp_path, default_library):
    """A client on empty temporary library and cache folders."""
    settings = make_settings(tmp_path)
    with TestClient(make_app(settings, default_library)) as test_client:
        yield test_client, settings


@pytest.fixture(scope="session")
def other_library_files(tmp_path_factory) -> list[tuple[str, bytes]]:
    """Another small library (more examples than `saved_library_files`), same form."""
    from engine.procedural import default_library as build

    root = tmp_path_factory.mktemp("other")
    build(root / "cache", grid={**SMALL_GRID, "forward_m": (0.4, 0.6, 0.8)}).save(root / "lib")
    folder = root / "lib"
    return [(str(p.relative_to(folder)), p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()]


def write_folder(folder: Path, files) -> None:
    for name, content in files:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(content)


def served_ids(client) -> list[str]:
    return [s["id"] for s in client.get("/v1/libraries").json()["libraries"]]


def upload(client, library_id, files, headers=AUTH, **fields):
    multipart = [("files", (name, content, "application/octet-stream")) for name, content in files]
    return client.post("/v1/libraries", data={"id": library_id, **fields}, files=multipart, headers=headers)


def visible_entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_import_serve_and_delete_a_library(fresh, default_library, saved_library_files):
    client, settings = fresh
    response = upload(client, "mine", saved_library_files)
    assert response.status_code == 201, response.text
    detail = response.json()
    assert detail["id"] == "mine" and detail["example_count"] > 0
    assert visible_entries(settings.library_dir) == ["mine"]  # no temporary folder left behind
    assert "mine" in [s["id"] for s in client.get("/v1/libraries").json()["libraries"]]
    walk = client.post("/v1/libraries/mine/walk", json={"footsteps": straight_course(4)})
    assert walk.status_code == 200 and walk.json()["library"] == "mine"

    assert upload(client, "mine", saved_library_files).status_code == 409
    assert upload(client, "default", saved_library_files).status_code == 409
    (settings.library_dir / "unloaded").mkdir()  # a folder this server has not loaded (yet) takes its id too
    # one folder where case is not told apart
    for other_case, twin in (("Mine", "mine"), ("DEFAULT", "default"), ("UNLOADED", "unloaded")):
        response = upload(client, other_case, saved_library_files)
        assert response.status_code == 409 and f"differs from '{twin}' only in case" in response.text, response.text
    (settings.library_dir / "unloaded").rmdir()

    with TestClient(make_app(settings, default_library)) as restarted:  # a restart serves it again
        assert "mine" in restarted.get("/health").json()["libraries"]

    twin = upload(client, "twin", saved_library_files)  # the same content: one cached interpolator for both
    assert twin.status_code == 201 and len(list(settings.cache_dir.glob("interp-*"))) == 1
    assert client.delete("/v1/libraries/twin", headers=AUTH).status_code == 204
    assert len(list(settings.cache_dir.glob("interp-*"))) == 1  # still serving "mine"
    assert client.delete("/v1/libraries/mine", headers=AUTH).status_code == 204
    assert client.get("/v1/libraries/mine").status_code == 404
    assert visible_entries(settings.library_dir) == []
    assert list(settings.cache_dir.glob("interp-*")) == []  # its fitted interpolator went with it
    assert client.delete("/v1/libraries/mine", headers=AUTH).status_code == 404


def test_writes_need_the_bearer_key(fresh, saved_library_files):
    client, _ = fresh
    assert upload(client, "x", saved_library_files, headers={}).status_code == 401
    assert upload(client, "x", saved_library_files, headers={"Authorization": "Bearer nope"}).status_code == 403
    assert client.delete("/v1/libraries/default").status_code == 401
    assert client.delete("/v1/libraries/default", headers={"Authorization": "Bearer nope"}).status_code == 403
    missing = client.delete("/v1/libraries/default")
    assert missing.json()["detail"] == "missing 'Authorization: Bearer <key>' header"
    for response in (client.delete("/v1/libraries/default", headers={"Authorization": "Basic dXNlcjpwYXNz"}),
                     upload(client, "x", saved_library_files, headers={"Authorization": "Basic dXNlcjpwYXNz"})):
        assert response.status_code == 401 and "scheme is 'Basic'" in response.json()["detail"], response.text  # not "missing"
    for header in ("Bearer", "Bearer  ", "bearer"):
        keyless = client.delete("/v1/libraries/default", headers={"Authorization": header})
        assert keyless.status_code == 401 and "no key after 'Bearer'" in keyless.json()["detail"], keyless.text
    builtin = client.delete("/v1/libraries/default", headers=AUTH)
    assert builtin.status_code == 403 and "built-in" in builtin.json()["detail"]


def test_writes_are_refused_without_a_configured_key(tmp_path, default_library, saved_library_files):
    settings = make_settings(tmp_path, api_key=None)
    with TestClient(make_app(settings, default_library)) as client:
        for headers in ({}, AUTH):
            response = upload(client, "x", saved_library_files, headers=headers)
            assert response.status_code == 403 and "STOPY_API_KEY" in response.json()["detail"]
        assert client.delete("/v1/libraries/default", headers=AUTH).status_code == 403
    assert visible_entries(settings.library_dir) == []


def test_bad_uploads_are_422_and_write_nothing(fresh, saved_library_files):
    client, settings = fresh
    digits = upload(client, "ok", saved_library_files, mapping='{"left_ankle": ' + "9" * 5000 + "}")  # past int's digit limit
    assert digits.status_code == 422 and digits.json()["detail"][0]["field"] == "mapping", digits.text
    assert "more than 4,300 digits" in digits.json()["detail"][0]["message"], digits.text
    # a saved library is served as saved: its own title, its steps cut, scaled and filtered (the options were dropped)
    for field, value in (("title", "Mine"), ("scale", "0.01"), ("mapping", '{"left_ankle": "LeftToeBase"}'), ("smooth_hz", "3")):
        given = upload(client, "ok", saved_library_files, **{field: value})
        assert given.status_code == 422 and given.json()["detail"][0]["field"] == field, given.text
        assert f"send {field} with BVH capture only" in given.json()["detail"][0]["message"], given.text
    long_title = upload(client, "ok", saved_library_files, title="t" * 201)
    assert long_title.status_code == 422 and long_title.json()["detail"][0]["field"] == "title", long_title.text
    # a field given twice (its last value was taken, silently)
    multipart = [("files", (name, content, "application/octet-stream")) for name, content in saved_library_files]
    for data, field in (({"id": ["twoa", "twob"]}, "id"), ({"id": "ok", "smooth_hz": ["4", "6"]}, "smooth_hz")):
        twice = client.post("/v1/libraries", data=data, files=multipart, headers=AUTH)
        assert twice.status_code == 422 and twice.json()["detail"][0]["field"] == field, twice.text
        assert "given 2 times" in twice.json()["detail"][0]["message"]
    misspelt = upload(client, "ok", saved_library_files, smoothhz="1")  # it was dropped, and the default used
    assert misspelt.status_code == 422 and misspelt.json()["detail"][0]["field"] == "smoothhz", misspelt.text
    assert "unknown field" in misspelt.json()["detail"][0]["message"] and "smooth_hz" in misspelt.json()["detail"][0]["message"]
    for odd, code in (("a\x00b", "U+0000"), ("two\nlines", "U+000A"), ("abc\u202edef", "U+202E")):  # stored as given before
        answer = upload(client, "ok", saved_library_files, title=odd)
        assert answer.status_code == 422 and answer.json()["detail"][0]["field"] == "title", answer.text
        assert code in answer.json()["detail"][0]["message"], answer.text
    bad_id = upload(client, "../escape", saved_library_files)
    assert bad_id.status_code == 422 and "id" in bad_id.json()["detail"][0]["field"]
    assert bad_id.json()["detail"][0]["message"] == f"a library id is {LIBRARY_ID_RULE}", bad_id.text
    traversal = upload(client, "ok", [("../../evil.json", b"{}")])
    assert traversal.status_code == 422 and traversal.json()["detail"][0]["field"] == "files[0]"
    # a file name with a NUL in it (sent as raw bytes: a client library would drop it) named the library
    body = b"".join(b'--x\r\nContent-Disposition: form-data; name="files"; filename="' + name.encode() + b'"\r\n\r\n' + content + b"\r\n"
                    for name, content in [*saved_library_files, ("clips/a\0.bvh", b"x")])
    body += b'--x\r\nContent-Disposition: form-data; name="id"\r\n\r\nok\r\n--x--\r\n'
    nul = client.post("/v1/libraries", content=body, headers={**AUTH, "content-type": "multipart/form-data; boundary=x"})
    assert nul.status_code == 422 and nul.json()["detail"][0]["field"] == f"files[{len(saved_library_files)}]", nul.text
    # BVH capture under such a name was imported whole, then refused as an unnamed example of the library
    clip = b'--x\r\nContent-Disposition: form-data; name="files"; filename="walk\0.bvh"\r\n\r\nHIERARCHY\r\n'
    clip += b'--x\r\nContent-Disposition: form-data; name="id"\r\n\r\nok\r\n--x--\r\n'
    nul_clip = client.post("/v1/libraries", content=clip, headers={**AUTH, "content-type": "multipart/form-data; boundary=x"})
    assert nul_clip.status_code == 422 and nul_clip.json()["detail"][0]["field"] == "files[0]", nul_clip.text
    assert "NUL" in nul_clip.json()["detail"][0]["message"]
    garbage = upload(client, "ok", [("library.json", b"not a library")])
    assert garbage.status_code == 422 and garbage.json()["detail"][0]["field"] == "files"
    mapping = upload(client, "ok", saved_library_files, mapping="[1, 2]")
    assert mapping.status_code == 422 and mapping.json()["detail"][0]["field"] == "mapping"
    assert upload(client, "ok", saved_library_files, scale="-1").status_code == 422
    deep = upload(client, "ok", saved_library_files, mapping="[" * 100_000 + "]" * 100_000)
    assert deep.status_code == 422 and deep.json()["detail"][0]["field"] == "mapping"
    long_name = upload(client, "ok", [("x" * 300 + ".json", b"{}")])
    assert long_name.status_code == 422 and "too long" in long_name.json()["detail"][0]["message"]
    clash = upload(client, "ok", [("library.json", b"{}"), ("a", b"{}"), ("a/b.json", b"{}")])  # a file where a folder must go
    assert clash.status_code == 422 and clash.json()["detail"][0]["field"] == "files[2]"
    nested = "HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\n" + "".join(f"JOINT J{i}\n{{\nOFFSET 0 1 0\n" for i in range(1, 2000))
    too_deep = upload(client, "ok", [("deep.bvh", nested.encode())])
    assert too_deep.status_code == 422 and "nested" in too_deep.json()["detail"][0]["message"]
    junk = upload(client, "ok", [("junk.bvh", b"\x00" * 1_000_000)])  # one huge token: quoted, not repeated
    assert junk.status_code == 422 and "HIERARCHY" in junk.text and len(junk.content) < 2_000, len(junk.content)
    long_joint = upload(client, "ok", [("long.bvh", b"HIERARCHY\nROOT " + b"J" * 100_000 + b"\n{\n")])
    assert long_joint.status_code == 422 and "characters long" in long_joint.text and len(long_joint.content) < 2_000
    mixed = upload(client, "ok", [("walk.bvh", b"HIERARCHY"), ("notes.txt", b"hello")])
    assert mixed.status_code == 422 and "library.json" in mixed.json()["detail"][0]["message"]
    no_clip = [(n, c) for n, c in saved_library_files if not n.startswith("clips/")]
    broken = upload(client, "ok", no_clip)  # library.json naming clips that were not sent
    assert broken.status_code == 422 and "clips/" in broken.json()["detail"][0]["message"]
    for response in (mixed, broken):  # the server's folders stay private
        assert str(settings.library_dir) not in response.text and ".tmp-" not in response.text, response.text
    assert visible_entries(settings.library_dir) == []


def test_upload_limit_is_413(tmp_path, default_library):
    settings = make_settings(tmp_path, max_upload_bytes=5_000)
    with TestClient(make_app(settings, default_library)) as client:
        response = upload(client, "big", [("clip.bvh", b"x" * 10_000)])
        assert response.status_code == 413
        assert "STOPY_MAX_UPLOAD_BYTES" in response.json()["detail"]
    assert visible_entries(settings.library_dir) == []


def test_a_broken_library_folder_is_reported_and_the_rest_served(tmp_path, default_library, saved_library_files):
    settings = make_settings(tmp_path)
    good = settings.library_dir / "good"
    for name, content in saved_library_files:
        (good / name).parent.mkdir(parents=True, exist_ok=True)
        (good / name).write_bytes(content)
    broken = settings.library_dir / "broken"
    broken.mkdir(parents=True)
    (broken / "library.json").write_text("{ half a library")
    # temporary folders of writes that never finished go: one of a process that has gone, one older than a day;
    # one another process (a second server, a sibling worker) is writing stays, or its import was a 500
    writer = subprocess.Popen(["sleep", "60"])
    gone = subprocess.Popen(["true"])
    gone.wait()
    from engine.cachefile import writer_tag

    here = writer_tag().partition(".")[2]  # (this host and process namespace)
    # (one from another container or host, whose process ids are not this one's, stays too: its import was removed)
    leftover, old, live, elsewhere = (settings.library_dir / name for name in (
        f".tmp-{gone.pid}.{here}-interrupted", ".tmp-interrupted", f".tmp-{writer.pid}.{here}-writing",
        f".tmp-{gone.pid}.0123456789ab-writing"))
    for folder in (leftover, old, live, elsewhere):
        folder.mkdir()
    # a link or a file left so goes too, the link's target staying (rmtree did nothing with either)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("not the server's")
    link, stray = settings.library_dir / f".tmp-{gone.pid}.{here}-link", settings.library_dir / f".tmp-{gone.pid}.{here}-x"
    link.symlink_to(outside)
    stray.write_text("half a write")
    os.utime(old, (time.time() - 2 * 86_400,) * 2)
    # so do the cache's: a fit killed as it was written left 31 MB for good
    settings.cache_dir.mkdir(parents=True, exist_ok=True)
    cut, writing = (settings.cache_dir / f".tmp-{gone.pid}.{here}-x.npz.tmp",
                    settings.cache_dir / f".tmp-{writer.pid}.{here}-y.npz.tmp")
    cut.write_bytes(b"half a fit")
    writing.write_bytes(b"a fit being written")
    with TestClient(make_app(settings, default_library)) as client:
        health = client.get("/health").json()
        assert health["status"] == "ok"
        assert sorted(health["libraries"]) == ["default", "good"]
        assert [f["id"] for f in health["failed"]] == ["broken"]
        assert health["failed"][0]["error"] and health["failed"][0]["path"] == "broken"
        assert str(settings.library_dir) not in client.get("/health").text  # where the server keeps files stays private
        assert client.get("/v1/libraries/broken").status_code == 404
        assert client.post("/v1/libraries/good/walk", json={"footsteps": straight_course(3)}).status_code == 200
        # a broken library can be deleted to clear it
        assert client.delete("/v1/libraries/broken", headers=AUTH).status_code == 204
        assert client.get("/health").json()["failed"] == []
        # folders written, broken or removed by others while the server runs show on the next look
        late = settings.library_dir / "late"
        late.mkdir()
        (late / "library.json").write_text("[]")
        copied = settings.library_dir / "copied"
        for name, content in saved_library_files:
            (copied / name).parent.mkdir(parents=True, exist_ok=True)
            (copied / name).write_bytes(content)
        health = client.get("/health").json()
        assert [f["id"] for f in health["failed"]] == ["late"] and "copied" in health["libraries"], health
        (late / "library.json").unlink()
        late.rmdir()
        assert client.get("/health").json()["failed"] == []
    writer.kill()
    assert not leftover.exists() and not old.exists() and not broken.exists()
    assert live.is_dir() and elsewhere.is_dir()
    assert not os.path.lexists(link) and not stray.exists() and (outside / "keep.txt").read_text() == "not the server's"
    assert not cut.exists() and writing.exists()


def test_a_delete_the_storage_refuses_is_a_507_and_the_library_is_served_on(tmp_path, default_library, saved_library_files,
                                                                          monkeypatch):
    # A read-only library folder made DELETE a 500 (and the library was no longer listed, though its files
    # stayed); a cache folder that cannot be written made it a 500 after the library was gone.
    import errno

    from engine import library as library_module
    from service import registry as registry_module

    settings = make_settings(tmp_path)
    write_folder(settings.library_dir / "good", saved_library_files)
    real_rename, real_unlink = os.rename, Path.unlink

    def read_only(*args):
        raise OSError(errno.EROFS, "Read-only file system")
    with TestClient(make_app(settings, default_library)) as client:
        monkeypatch.setattr(registry_module.os, "rename", read_only)
        response = client.delete("/v1/libraries/good", headers=AUTH)
        assert response.status_code == 507, response.text
        detail = response.json()["detail"]
        assert "STOPY_LIBRARY_DIR" in detail and "Read-only file system" in detail and "still served" in detail
        assert str(settings.library_dir) not in detail
        assert "good" in served_ids(client)
        assert client.post("/v1/libraries/good/walk", json={"footsteps": straight_course(3)}).status_code == 200
        monkeypatch.setattr(registry_module.os, "rename", real_rename)

        def cache_read_only(path, *args, **kwargs):
            if path.parent == settings.cache_dir:
                raise OSError(errno.EROFS, "Read-only file system")
            return real_unlink(path, *args, **kwargs)
        monkeypatch.setattr(library_module.Path, "unlink", cache_read_only)
        assert client.delete("/v1/libraries/good", headers=AUTH).status_code == 204
        assert "good" not in served_ids(client) and not (settings.library_dir / "good").exists()


def test_a_library_mended_by_hand_is_served_without_a_restart(tmp_path, default_library, saved_library_files):
    # A clip put back into a library that failed for its want was not noticed (the folder's identity was its
    # inode and its library.json's): /health said failed and walks were 404 until a restart.
    settings = make_settings(tmp_path)
    write_folder(settings.library_dir / "mended", saved_library_files)
    clip = next((settings.library_dir / "mended" / "clips").iterdir())
    content = clip.read_bytes()
    clip.unlink()
    with TestClient(make_app(settings, default_library)) as client:
        assert [f["id"] for f in client.get("/health").json()["failed"]] == ["mended"]
        clip.write_bytes(content)
        assert client.get("/health").json()["failed"] == [] and "mended" in served_ids(client)
        assert client.post("/v1/libraries/mended/walk", json={"footsteps": straight_course(3)}).status_code == 200
        clip.unlink()  # and taken away again: it fails again
        assert [f["id"] for f in client.get("/health").json()["failed"]] == ["mended"]


def test_settings_come_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("STOPY_LIBRARY_DIR", str(tmp_path / "libs"))
    monkeypatch.setenv("STOPY_API_KEY", API_KEY)
    monkeypatch.setenv("STOPY_MAX_FOOTSTEPS", "12")
    settings = Settings()
    assert settings.library_dir == tmp_path / "libs"
    assert settings.api_key == API_KEY and settings.max_footsteps == 12
    for beyond in ("2", "1001"):  # a walk needs 3 footsteps; the engine takes at most 1000
        monkeypatch.setenv("STOPY_MAX_FOOTSTEPS", beyond)
        with pytest.raises(ValueError, match="max_footsteps"):
            Settings()
    monkeypatch.setenv("STOPY_MAX_FOOTSTEPS", "12")
    monkeypatch.setenv("STOPY_FPS_MIN", "100")  # with the highest 10, every walk was refused "between 100 and 10"
    monkeypatch.setenv("STOPY_FPS_MAX", "10")
    with pytest.raises(ValueError, match="STOPY_FPS_MIN"):
        Settings()


def test_import_real_capture_over_http(fresh, cmu_files):
    client, settings = fresh
    clip = next(p for p in cmu_files if p.name == "35_01.bvh")
    # from an exporter writing a legacy code page: a joint name in Latin-1 is read as the file reads
    latin = clip.read_text().replace("LowerBack", "UnterRücken").encode("latin-1")
    response = upload(client, "cmu35", [(clip.name, latin)])
    assert response.status_code == 201, response.text
    detail = response.json()
    assert detail["id"] == "cmu35" and detail["example_count"] >= 2
    assert "UnterRücken" in [j["name"] for j in detail["skeleton"]["joints"]]
    report = detail["import"]
    assert report["steps_accepted"] >= 1 and report["clips"][0]["name"] == clip.name
    assert {e["name"] for e in detail["examples"]} == {e["name"] for e in client.get("/v1/libraries/cmu35").json()["examples"]}
    walk = client.post("/v1/libraries/cmu35/walk", json={"footsteps": straight_course(5, stride_m=0.72)})
    assert walk.status_code == 200, walk.text
    assert walk.json()["frame_count"] > 0
    assert visible_entries(settings.library_dir) == ["cmu35"]


def test_capture_that_is_not_walking_is_refused(fresh, cmu_files):
    client, settings = fresh
    clip = next(p for p in cmu_files if p.name == "35_01.bvh").read_text()
    header, _, motion = clip.partition("MOTION")
    frame_lines = motion.strip().splitlines()
    two_frames = header + "MOTION\nFrames: 2\n" + "\n".join(frame_lines[1:4]) + "\n"  # Frame Time + 2 frames
    cases = {
        "short.bvh": two_frames.encode(),  # too short to hold a step
        "broken.bvh": b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n",
        "binary.bvh": b"\xff\xfe\x00garbage",
    }
    for name, content in cases.items():
        response = upload(client, "nope", [(name, content)])
        assert response.status_code == 422, (name, response.text)
        item = response.json()["detail"][0]
        assert item["field"].startswith("files") and item["message"], item
    assert visible_entries(settings.library_dir) == []
    unknown_joint = upload(client, "nope", [("35_01.bvh", clip.encode())], mapping='{"hips": "NoSuchJoint"}')
    assert unknown_joint.status_code == 422 and "NoSuchJoint" in unknown_joint.json()["detail"][0]["message"]
    assert visible_entries(settings.library_dir) == []


def test_workers_sharing_a_library_dir_serve_each_others_imports_and_deletes(
        tmp_path, default_library, saved_library_files, other_library_files):
    settings = make_settings(tmp_path)
    with TestClient(make_app(settings, default_library)) as a, TestClient(make_app(settings, default_library)) as b:
        assert b.get("/v1/libraries/shared").status_code == 404
        imported = upload(a, "shared", saved_library_files)
        assert imported.status_code == 201, imported.text
        detail = b.get("/v1/libraries/shared")
        assert detail.status_code == 200 and detail.json()["example_count"] == imported.json()["example_count"]
        assert "shared" in served_ids(b)
        assert b.post("/v1/libraries/shared/walk", json={"footsteps": straight_course(4)}).status_code == 200
        assert upload(b, "shared", saved_library_files).status_code == 409  # the id is taken, wherever it came from

        assert a.delete("/v1/libraries/shared", headers=AUTH).status_code == 204
        assert b.get("/v1/libraries/shared").status_code == 404
        assert "shared" not in served_ids(b)

        # the same id imported again elsewhere, with other content: reloaded, not the copy seen before
        again = upload(b, "shared", other_library_files)
        assert again.status_code == 201, again.text
        assert again.json()["example_count"] != imported.json()["example_count"]
        assert a.get("/v1/libraries/shared").json()["example_count"] == again.json()["example_count"]
        assert a.delete("/v1/libraries/shared", headers=AUTH).status_code == 204
        assert visible_entries(settings.library_dir) == []

        # deleted through a worker that never looked at it: it reads the folder first
        assert upload(a, "fresh", saved_library_files).status_code == 201
        assert b.delete("/v1/libraries/fresh", headers=AUTH).status_code == 204
        assert a.get("/v1/libraries/fresh").status_code == 404
        assert b.delete("/v1/libraries/fresh", headers=AUTH).status_code == 404  # gone already: not a 500


def test_publishing_races_between_processes_are_conflicts_not_errors(tmp_path, default_library, monkeypatch):
    import errno

    from service import registry as registry_module
    from service.registry import Registry

    settings = make_settings(tmp_path)
    registry = Registry(settings, default_factory=lambda cache_dir: default_library)
    staged = registry.temp_folder()

    def taken(src, dst):  # another process renamed its own folder to this id a moment before
        raise OSError(errno.ENOTEMPTY, "Directory not empty")

    monkeypatch.setattr(registry_module.os, "rename", taken)
    with pytest.raises(FileExistsError):
        registry.publish("racy", staged)
    monkeypatch.undo()
    registry._discard(settings.library_dir / "never-there")  # a folder deleted by another process: no error


def test_a_library_being_published_is_fitted_once_and_health_does_not_wait_for_it(tmp_path, default_library,
                                                                                   saved_library_files):
    # Publishing renamed the folder into place, then fitted it without holding the load lock: a lookup meanwhile
    # saw a new folder and fitted it a second time, and /health waited for that fit (8-11 s for a large library).
    import threading
    import time

    from service.registry import Registry

    settings = make_settings(tmp_path)
    loading, go_on, loads = threading.Event(), threading.Event(), []

    def slow_load(folder, cache_dir):
        loads.append(folder.name)
        loading.set()
        go_on.wait(10)
        return default_library

    registry = Registry(settings, default_factory=lambda cache_dir: default_library, folder_loader=slow_load)
    registry.load_all()
    staged = registry.temp_folder()
    write_folder(staged, saved_library_files)
    published = {}
    thread = threading.Thread(target=lambda: published.setdefault("library", registry.publish("big", staged)))
    thread.start()
    assert loading.wait(10)
    started = time.monotonic()
    registry.refresh(wait=False)  # as /health does
    assert registry.get("big") is None and "big" not in registry.ids()  # not served before its import answers
    registry.refresh()  # as a listing does
    assert time.monotonic() - started < 5.0 and loads == ["big"]
    go_on.set()
    thread.join(10)
    assert published["library"] is default_library and registry.get("big") is default_library and loads == ["big"]
    # a folder another worker wrote, being fitted for a walk's lookup: /health answers meanwhile
    loading.clear(), go_on.clear()
    write_folder(settings.library_dir / "other", saved_library_files)
    thread = threading.Thread(target=lambda: registry.get("other"))
    thread.start()
    assert loading.wait(10)
    started = time.monotonic()
    registry.refresh(wait=False)
    assert time.monotonic() - started < 5.0 and "other" not in registry.ids()
    go_on.set()
    thread.join(10)
    assert registry.get("other") is default_library and loads == ["big", "other"]


def test_of_two_deletes_at_once_one_deletes_and_the_other_finds_nothing(tmp_path, default_library, saved_library_files,
                                                                         monkeypatch):
    # The second reloaded the folder the first had stopped serving but not yet renamed away: both answered 204.
    import threading

    from service.registry import Registry

    settings = make_settings(tmp_path)
    folder = settings.library_dir / "twice"
    for name, content in saved_library_files:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(content)
    registry = Registry(settings, default_factory=lambda cache_dir: default_library)
    registry.refresh()
    assert "twice" in registry.ids()
    deleting, go_on = threading.Event(), threading.Event()
    delete = Registry._delete

    def slow_delete(trash):  # the first delete pauses while its folder's files are removed
        deleting.set()
        go_on.wait(10)
        delete(trash)

    monkeypatch.setattr(Registry, "_delete", staticmethod(slow_delete))
    results = {}
    first = threading.Thread(target=lambda: results.setdefault("first", registry.remove("twice")))
    first.start()
    assert deleting.wait(10)
    results["second"] = registry.remove("twice")
    go_on.set()
    first.join(10)
    assert results == {"first": True, "second": False}
    assert not folder.exists() and "twice" not in registry.ids()


def test_a_folder_written_into_the_library_dir_is_served_without_restart(fresh, saved_library_files):
    client, settings = fresh
    staged = settings.library_dir.parent / "staged"
    write_folder(staged, saved_library_files)
    settings.library_dir.mkdir(parents=True, exist_ok=True)
    os.rename(staged, settings.library_dir / "late")  # as `stopy import` publishes
    assert client.get("/v1/libraries/late").status_code == 200
    assert client.post("/v1/libraries/late/walk", json={"footsteps": straight_course(3)}).status_code == 200

    bad = settings.library_dir / "bad"
    bad.mkdir()
    (bad / "library.json").write_text("{ half a library")
    missing = client.get("/v1/libraries/bad")
    assert missing.status_code == 404 and "failed to load" in missing.json()["detail"]
    assert "bad" not in served_ids(client)
    assert [f["id"] for f in client.get("/health").json()["failed"]] == ["bad"]

    write_folder(staged, saved_library_files)  # replaced by a good library under the same id
    os.rename(bad, settings.library_dir.parent / "trash")
    os.rename(staged, bad)
    assert client.get("/v1/libraries/bad").status_code == 200
    assert client.get("/health").json()["failed"] == []
    assert sorted(served_ids(client)) == ["bad", "default", "late"]


def changed_library_json(files, change) -> list[tuple[str, bytes]]:
    """The saved library's files with `change(doc)` applied to its library.json."""
    doc = json.loads(dict(files)["library.json"])
    change(doc)
    return [(n, json.dumps(doc).encode() if n == "library.json" else c) for n, c in files]


def test_a_saved_library_with_bad_settings_or_that_cannot_walk_is_refused(fresh, saved_library_files):
    client, settings = fresh

    def with_doc(change):
        return changed_library_json(saved_library_files, change)

    for key, value, needle in (("ankle_height", float("nan"), "ankle_height"), ("fps", float("nan"), "fps"),
                               ("fps", -5, "fps"), ("rig", {"left_ankle": "NoSuchJoint"}, "NoSuchJoint"),
                               ("rig", {**HUMANOID_RIG, "left_ankle": "Hips"}, "child of left_knee"),
                               ("rig", {k: v for k, v in HUMANOID_RIG.items() if k != "right_toe"}, "not right_toe"),
                               # (the summary said 10,000 fps of 60 fps clips)
                               ("fps", 10000, "fps 10000 is not the frame rate of its examples' clips (60 fps)")):
        response = upload(client, "odd", with_doc(lambda d: d.update({key: value})))
        assert response.status_code == 422, (key, value, response.text)
        assert needle in response.json()["detail"][0]["message"], response.json()
    assert visible_entries(settings.library_dir) == []

    def clip_elsewhere(doc):
        doc["examples"][0]["clip"] = "/etc/passwd"

    outside = upload(client, "odd", with_doc(clip_elsewhere))
    assert outside.status_code == 422 and "outside the library folder" in outside.text and "root:" not in outside.text

    # a grid too fine to hold is refused before it is built
    for value in (200_000, [1, 2, 10**8], "many", True):
        response = upload(client, "odd", with_doc(lambda d: d["settings"].update(samples_per_interval=value)))
        assert response.status_code == 422, (value, response.text)
        assert "samples_per_interval" in response.json()["detail"][0]["message"], response.json()
    assert visible_entries(settings.library_dir) == []

    # more examples than a library holds (each one a grid row per sample: 6,000 took 6 GB), or one count of
    # grid samples per keytime interval that is not one a keytime interval
    def many(doc):
        first = doc["examples"][0]
        doc["examples"] = [{**first, "name": f"copy{i}", "params": {**first["params"], "forward_m": 0.4 + 4e-4 * i}}
                           for i in range(1001)]

    crowded = upload(client, "odd", with_doc(many))
    assert crowded.status_code == 422 and "at most 1000 a foot" in crowded.text, crowded.text
    intervals = upload(client, "odd", with_doc(lambda d: d["settings"].update(samples_per_interval=[4, 4])))
    assert intervals.status_code == 422 and "2 numbers for 3 keytime intervals" in intervals.text, intervals.text
    assert visible_entries(settings.library_dir) == []

    # ranges past any step (they overflowed into NaN weights), settings of the wrong kind, a huge number
    for change, needle in ((lambda d: d["parameters"][0].update(min=-1e308, max=1e308), "parameters[0].min"),
                           (lambda d: d["settings"].update(mirror="yes"), "settings.mirror"),
                           (lambda d: d["settings"]["refine"].update(batch=1.5), "settings.refine.batch"),
                           (lambda d: d["settings"]["refine"].update(batch=True), "settings.refine.batch"),
                           (lambda d: d.update(title="t" * 201), "title is 201 characters"),
                           (lambda d: d.update(title="a\u202eb"), "title holds U+202E"),
                           # steps of milliseconds (5 footsteps walked in 2 frames, joints at 7,000 deg/s)
                           (lambda d: d["examples"][0].update(keytimes_s=[0.0, 0.001, 0.002, 0.003]), "at least 0.1 s"),
                           (lambda d: d["examples"][0].update(keytimes_s=[0.0, 0.2, 0.201, 0.5]), "less than a frame")):
        response = upload(client, "odd", with_doc(change))
        assert response.status_code == 422 and needle in response.text, (needle, response.text)
    document = dict(saved_library_files)["library.json"].replace(b'"fps": 60.0', b'"fps": ' + b"9" * 5000)
    assert document != dict(saved_library_files)["library.json"]
    digits = upload(client, "odd", [(n, document if n == "library.json" else c) for n, c in saved_library_files])
    assert digits.status_code == 422 and "more than 4300 digits" in digits.text, digits.text
    twice = upload(client, "odd", [*saved_library_files, ("library.json", b"{}")])
    assert twice.status_code == 422 and "sent already" in twice.text, twice.text
    clip = next(n for n, _ in saved_library_files if n.startswith("clips/"))
    respelt = upload(client, "odd", [*saved_library_files, (clip.replace("/", "//"), b"x")])
    assert respelt.status_code == 422 and "sent already" in respelt.text, respelt.text
    assert visible_entries(settings.library_dir) == []

    # Libraries that cannot walk are refused as they are uploaded, saying why, and nothing is kept (they were
    # served, and every walk on them was a 422): no ankle height, no legs (as a planar one), one foot's steps alone
    one_foot = lambda d: d.update(id="somebody-else", settings={**d["settings"], "mirror": False},  # noqa: E731
                                  examples=[e for e in d["examples"] if e["foot"] == "left"])
    planar_legless = lambda d: (d.pop("rig"), d.update(  # noqa: E731
        parameters=[p for p in d["parameters"] if p["name"] in ("forward_m", "lateral_m")]))
    for library_id, change, needle in (("footless", lambda d: d.update(ankle_height=None), "no ankle height"),
                                       ("legless", lambda d: d.pop("rig"), "rig has no joint for role 'left_hip'"),
                                       ("planar-legless", planar_legless, "rig has no joint for role 'left_hip'"),
                                       ("one-foot", one_foot, "no steps of the right foot")):
        response = upload(client, library_id, with_doc(change))
        assert response.status_code == 422 and needle in response.text, (library_id, response.text)
        assert "does not load" in response.text and "somebody-else" not in response.text, response.text
        assert client.get(f"/v1/libraries/{library_id}").status_code == 404
    assert visible_entries(settings.library_dir) == []


def test_a_step_beyond_reach_in_a_parameter_the_library_holds_fixed_names_that_parameter(fresh, saved_library_files):
    client, _ = fresh
    planar = changed_library_json(  # a library of forward and lateral steps only (as a capture of level walking)
        saved_library_files, lambda d: d.update(parameters=[p for p in d["parameters"] if p["name"] in ("forward_m", "lateral_m")]))
    assert upload(client, "small", planar).status_code == 201
    for foot_locking in (True, False):  # without locking such a value was dropped without a word (a 200)
        fine = client.post("/v1/libraries/small/step", json={"foot": "left", "params": {"rise_m": 0.1}, "foot_locking": foot_locking})
        assert fine.status_code == 200, fine.text
        assert fine.json()["steps"][0]["requested"]["rise_m"] == 0.1, fine.json()["steps"][0]
        for name, value in (("rise_m", 1.0), ("turn_deg", 150.0)):
            response = client.post("/v1/libraries/small/step", json={"foot": "left", "params": {name: value},
                                                                      "foot_locking": foot_locking})
            assert response.status_code == 422, (foot_locking, response.text)
            item = response.json()["detail"][0]
            assert item["field"] == f"params.{name}" and item["footstep"] is None, item


def test_files_sent_as_plain_fields_are_named_as_such(fresh):
    # the message was pydantic's: "Value error, Expected UploadFile, received: <class 'str'>"
    client, _ = fresh
    body = (b'--x\r\nContent-Disposition: form-data; name="id"\r\n\r\nplain\r\n'
            b'--x\r\nContent-Disposition: form-data; name="files"\r\n\r\nabc\r\n--x--\r\n')
    response = client.post("/v1/libraries", headers={**AUTH, "content-type": "multipart/form-data; boundary=x"}, content=body)
    assert response.status_code == 422, response.text
    item = response.json()["detail"][0]
    assert item["field"].startswith("files") and "a form part with a filename" in item["message"], item
    assert "UploadFile" not in response.text


def test_an_import_sent_as_json_or_a_plain_form_is_told_to_send_multipart(fresh):
    # A JSON body holding an id was told "id: Field required, files: Field required".
    client, settings = fresh
    for request in ({"json": {"id": "x", "files": []}}, {"data": {"id": "x"}}, {"content": b"id=x"}):
        response = client.post("/v1/libraries", headers=AUTH, **request)
        assert response.status_code == 422, response.text
        item = response.json()["detail"][0]
        assert item["field"] == "body" and "multipart/form-data" in item["message"], (request, item)
    assert client.post("/v1/libraries", json={"id": "x"}).status_code == 401  # the key still comes first
    body = (b'--XyZ\r\nContent-Disposition: form-data; name="id"\r\n\r\nmixed\r\n--XyZ\r\nContent-Disposition: form-data; '
            b'name="files"; filename="a.bvh"\r\n\r\nHIERARCHY\r\n--XyZ--\r\n')
    for kind in ("Multipart/Form-Data; Boundary=XyZ", "MULTIPART/FORM-DATA; boundary=XyZ"):  # a media type's case is no matter
        mixed = client.post("/v1/libraries", headers={**AUTH, "content-type": kind}, content=body)
        assert mixed.status_code == 422 and "a.bvh: not a readable BVH file" in mixed.text, (kind, mixed.text)
        cut = client.post("/v1/libraries", headers={**AUTH, "content-type": kind}, content=body[:60])
        assert "--XyZ--" in cut.json()["detail"][0]["message"], cut.text  # (its boundary's case is kept)
    assert visible_entries(settings.library_dir) == []


def test_a_multipart_upload_cut_short_says_so(fresh, tmp_path):
    # without its closing boundary, or cut inside the file, the parts read were whole but for the last: the answer
    # was "files: Field required" though a file had been sent
    client, _ = fresh
    head = (b'--XyZ\r\nContent-Disposition: form-data; name="id"\r\n\r\ncut\r\n--XyZ\r\nContent-Disposition: form-data; '
            b'name="files"; filename="a.bvh"\r\nContent-Type: application/octet-stream\r\n\r\n')
    clip = b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 1\n"
    headers = {**AUTH, "content-type": "multipart/form-data; boundary=XyZ"}
    for body in (head + clip + b"\r\n--XyZ", head + clip[:20]):
        response = client.post("/v1/libraries", headers=headers, content=body)
        assert response.status_code == 422, response.text
        item = response.json()["detail"][0]
        assert item["field"] == "body" and "cut short" in item["message"] and "--XyZ--" in item["message"], item
    whole = client.post("/v1/libraries", headers=headers, content=head + clip + b"\r\n--XyZ--\r\n")
    assert whole.status_code == 422 and "cut short" not in whole.text  # read whole: the clip's own fault is named
    # whole, with an epilogue after the closing boundary (RFC 2046 allows one), but without its id: that is named
    no_id = head.split(b"\r\n--XyZ\r\n", 1)[1]
    for epilogue in (b"", b"this body ends here\r\n" * 50):
        response = client.post("/v1/libraries", headers=headers, content=b"--XyZ\r\n" + no_id + clip + b"\r\n--XyZ--\r\n" + epilogue)
        assert response.status_code == 422 and "cut short" not in response.text, response.text
        assert response.json()["detail"][0]["field"] == "id", response.text
    assert not (fresh[1].library_dir / "cut").exists()


def test_a_broken_multipart_upload_is_a_422_naming_the_body_and_the_key_comes_first(fresh):
    # The form parser's errors were 400s with a bare string, and came before the key was looked at.
    client, settings = fresh
    many = [("files", (f"f{i}.bvh", b"x")) for i in range(1001)]
    for kwargs, needle in ((dict(files=many, data={"id": "many"}), "Too many files"),
                           (dict(files=[("files", ("a.bvh", b"x"))], data={"id": "big", "mapping": "x" * 1_100_000}),
                            "Part exceeded maximum size"),
                           (dict(content=b"--x\r\n", headers={"content-type": "multipart/form-data"}), "boundary"),
                           (dict(files=[("files", ("x" * 5000 + ".bvh", b"x"))], data={"id": "long"}), "file name")):
        headers = {**AUTH, **kwargs.pop("headers", {})}
        response = client.post("/v1/libraries", headers=headers, **kwargs)
        assert response.status_code == 422, response.text
        assert [(d["footstep"], d["field"]) for d in response.json()["detail"]] == [(None, "body")]
        assert needle in response.json()["detail"][0]["message"]
        without_key = client.post("/v1/libraries", headers={k: v for k, v in headers.items() if k != "Authorization"}, **kwargs)
        assert without_key.status_code == 401, without_key.text
    assert visible_entries(settings.library_dir) == []


def test_an_upload_without_the_key_is_refused_before_its_body_is_read(fresh):
    import asyncio

    client, _ = fresh
    reads = []

    async def receive():
        reads.append(1)
        return {"type": "http.request", "body": b"x" * 65536, "more_body": True}

    sent = []

    async def send(message):
        sent.append(message)

    for headers in ([], [(b"authorization", b"Bearer wrong")]):
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST", "scheme": "http",
                 "path": "/v1/libraries", "raw_path": b"/v1/libraries", "query_string": b"", "root_path": "",
                 "headers": [(b"content-type", b"multipart/form-data; boundary=x"), (b"host", b"test")] + headers,
                 "client": ("127.0.0.1", 1), "server": ("test", 80)}
        sent.clear()
        asyncio.run(client.app(scope, receive, send))
        assert sent[0]["status"] == (401 if not headers else 403)
    assert reads == []  # not one chunk of the (endless) body was taken in


def test_deleting_a_library_linked_into_the_library_dir_removes_the_link_and_leaves_its_target(tmp_path, default_library,
                                                                                             saved_library_files):
    # The folder was renamed to a hidden trash name and then not removed (rmtree refuses a symlink): a
    # '.tmp-...' link stayed behind in the library dir.
    from fastapi.testclient import TestClient

    target = tmp_path / "elsewhere" / "linked"
    write_folder(target, saved_library_files)
    settings = make_settings(tmp_path)
    settings.library_dir.mkdir(parents=True)
    (settings.library_dir / "linked").symlink_to(target, target_is_directory=True)
    with TestClient(make_app(settings, default_library)) as client:
        assert client.get("/v1/libraries/linked").status_code == 200
        assert client.delete("/v1/libraries/linked", headers=AUTH).status_code == 204
        assert client.get("/v1/libraries/linked").status_code == 404
    assert [p.name for p in settings.library_dir.iterdir()] == []
    assert sorted(p.name for p in target.iterdir()) == sorted({Path(name).parts[0] for name, _ in saved_library_files})


@pytest.mark.parametrize("where", ["temp folder", "saved files", "too large a file", "publish"])
def test_a_library_folder_that_cannot_be_written_is_a_507_and_leaves_nothing(fresh, saved_library_files, monkeypatch, where,
                                                                            caplog):
    """A full or read-only library folder was a 500 (or a 422 blaming the upload's file names; so was a file over
    the file system's, or the process's, largest)."""
    import errno

    from service.registry import Registry

    client, settings = fresh
    code = {"temp folder": errno.EROFS, "too large a file": errno.EFBIG}.get(where, errno.ENOSPC)

    def full(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    if where == "temp folder":
        monkeypatch.setattr(Registry, "temp_folder", full)
    elif where in ("saved files", "too large a file"):
        monkeypatch.setattr(Path, "write_bytes", full)
    else:
        monkeypatch.setattr(os, "rename", full)
    response = upload(client, "mine", saved_library_files)
    assert response.status_code == 507, response.text
    detail = response.json()["detail"]
    assert "STOPY_LIBRARY_DIR" in detail and os.strerror(code) in detail, detail
    assert str(settings.library_dir) not in detail and str(settings.library_dir) in caplog.text  # (said to the log only)
    monkeypatch.undo()
    assert visible_entries(settings.library_dir) == [] and "mine" not in served_ids(client)
    assert upload(client, "mine", saved_library_files).status_code == 201  # the same id is free


def test_an_id_taken_by_a_file_or_a_broken_link_in_the_library_dir_says_what_takes_it(fresh, saved_library_files):
    client, settings = fresh
    settings.library_dir.mkdir(parents=True, exist_ok=True)
    (settings.library_dir / "filex").write_text("notes")
    (settings.library_dir / "dang").symlink_to(settings.library_dir / "gone")
    (settings.library_dir / "hollow").mkdir()  # (refused only once the whole upload was cut into steps)
    for library_id, says in (("filex", "a file named 'filex'"), ("dang", "a broken link named 'dang'"),
                             ("hollow", "a folder named 'hollow' that serves no library")):
        response = upload(client, library_id, saved_library_files)  # (the broken link was a 500)
        assert response.status_code == 409 and says in response.json()["detail"], response.text
    assert (settings.library_dir / "filex").read_text() == "notes" and (settings.library_dir / "dang").is_symlink()
    assert list((settings.library_dir / "hollow").iterdir()) == []


def test_a_cache_folder_that_cannot_be_made_is_a_warning_and_the_server_starts(tmp_path, default_library, caplog):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the cache folder's parent would be")
    settings = make_settings(tmp_path, cache_dir=blocker / "cache")
    with caplog.at_level("WARNING", logger="stopy.service"), TestClient(make_app(settings, default_library)) as client:
        assert client.get("/health").json()["status"] == "ok"
        assert "default" in served_ids(client)
    assert any("cannot be made" in r.getMessage() and str(blocker / "cache") in r.getMessage() for r in caplog.records)


def test_an_upload_whose_name_is_not_bvh_or_a_scale_that_makes_no_person_names_what_is_wrong(fresh, default_library):
    # a BVH named .txt was "upload either BVH capture files only, or a saved library's files ...", a bad scale
    # blamed the files
    from engine.bvh import write_bvh
    from engine.walk import synthesize_walk

    client, settings = fresh
    text = write_bvh(synthesize_walk(default_library, straight_course(12), fps=60).motion).encode()
    named = upload(client, "named", [("walk.bvh", text), ("walk copy.txt", text)])
    assert named.status_code == 422
    item = named.json()["detail"][0]
    assert item["field"] == "files[1]" and "'walk copy.txt' is no BVH file (its name does not end in .bvh)" in item["message"]
    scaled = upload(client, "scaled", [("walk.bvh", text)], scale="0.01")
    assert scaled.status_code == 422
    item = scaled.json()["detail"][0]
    assert item["field"] == "scale" and "with scale 0.01 m per unit the legs are" in item["message"], item
    assert visible_entries(settings.library_dir) == []


def test_an_import_whose_folder_another_process_deletes_while_it_loads_is_a_conflict(tmp_path, default_library,
                                                                                     saved_library_files):
    """(a delete through another worker, mid-load: a 422 blaming the upload, "clip ... is missing")"""
    import shutil

    from service.app import create_app
    from service.registry import Registry, _load_folder

    def deleted_meanwhile(folder, cache_dir):
        shutil.rmtree(folder)  # as another worker's DELETE of the same id does
        return _load_folder(folder, cache_dir)

    settings = make_settings(tmp_path)
    registry = Registry(settings, default_factory=lambda cache_dir: default_library, folder_loader=deleted_meanwhile)
    with TestClient(create_app(settings, registry=registry)) as client:
        response = upload(client, "racy", saved_library_files)
        assert response.status_code == 409, response.text
        assert "deleted or replaced by another process while it loaded" in response.json()["detail"]
        assert "racy" not in served_ids(client)
